"""What a live host does about its link, in one place: blind detection, rate requests, the
messages it needs and the STATUSTEXT queue.

Both live hosts use it: the monitor (:mod:`mavfdi.live`, ``mavfdi monitor``) and the MAVProxy
module (:mod:`mavfdi.mavproxy`).  Nothing here touches a link: the hosts measure rates
(:class:`RateMeter`), hand over what they heard, and send what this module says to send, each
its own way (the monitor on its own link, the module through MAVProxy's master).

**Blind.**  :func:`assess` says whether the detector can see a vehicle: ``slow`` when the gyro
message in use is below ``Tuning.min_gyro_hz`` or SERVO_OUTPUT_RAW below ``min_servo_hz`` (or
either is missing), ``silent`` when nothing at all has come from the vehicle for
:data:`FRESH_S` (link lost, or the vehicle stopped sending).  No verdict before the rate
window (:data:`RATE_WINDOW_S`) has filled; back from ``slow`` only above
:data:`SEEING_MARGIN` times the minimum.  :class:`BlindWatch` holds a new state for
:data:`BLIND_HOLD_S` before it is said, so one slow second says nothing.  ``slow`` is a
WARNING the hosts may put on the link (:func:`blind_text`, at most 50 characters) with the
fix for the console (:func:`blind_fix`); ``silent`` is said to the operator only: a
STATUSTEXT to a vehicle that does not answer helps nobody.

**Rate requests.**  :class:`RateRequests` (only when the user asked for a rate): a
MAV_CMD_SET_MESSAGE_INTERVAL for each wanted message (:func:`wanted_messages`) below
:data:`REACHED_FRACTION` of the rate; again after :data:`REQUEST_RETRY_S`, backing off by
doubling up to :data:`REQUEST_BACKOFF_MAX_S`, and after :data:`REQUEST_ATTEMPTS` requests in a
row without the rate it is said once.  A stream that reached the rate and fell is asked for
again at once.  Who lowered it is said only from what was seen: a REQUEST_DATA_STREAM or a
SET_MESSAGE_INTERVAL from another system on the link (:class:`ForeignRequests`) within
:data:`FOREIGN_RECENT_S` makes it "lowered by another GCS"; a vehicle that went silent is
"silent", not lowered; otherwise the vehicle itself sends less and no cause is claimed.

**STATUSTEXT queue.**  :class:`AlertQueue`: a token bucket over everything a host puts on the
link, and per vehicle a short queue of what waits for a token, where a newer alert of the same
kind (a refined f-hat) replaces the waiting one.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Callable, Hashable

from .alerts import Alert
from .mavlink import MSG_ID as _MSG_IDS, SERVO_MESSAGE
from .mavlink.enums import MAV_CMD_SET_MESSAGE_INTERVAL

#: Gyro / servo message ids for SET_MESSAGE_INTERVAL (common.xml).
MSG_ID = {m: _MSG_IDS[m] for m in ("HIGHRES_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "RAW_IMU",
                                   SERVO_MESSAGE)}
#: Rates are measured over this window (wall clock), s; no blind verdict before it has filled.
RATE_WINDOW_S = 2.0
#: Nothing from the vehicle (or, for f-hat, no gyro) for this long: silent / stale, s.
FRESH_S = 1.0
#: A new blind state (blind, silent, seeing again) holds this long before it is said, s.
BLIND_HOLD_S = 1.0
#: Back from blind only above this multiple of the minimum rate (hysteresis).
SEEING_MARGIN = 1.2
#: Rate requests: a stream has the rate above this fraction of it.
REACHED_FRACTION = 0.7
#: Rate requests: first retry after this, then doubling up to the maximum, s.
REQUEST_RETRY_S = 3.0
REQUEST_BACKOFF_MAX_S = 30.0
#: Requests in a row without the rate before the host says so (once; it keeps asking).
REQUEST_ATTEMPTS = 3
#: Another system's rate request this recent explains a stream that fell, s.
FOREIGN_RECENT_S = 30.0
#: HEARTBEAT autopilot values.
AUTOPILOT_ARDUPILOT, AUTOPILOT_PX4 = 3, 12
#: REQUEST_DATA_STREAM stream ids that carry what the detector needs (ALL, RAW_SENSORS, RC_CHANNELS, EXTRA1).
_STREAMS = {0: "all streams", 1: "RAW_SENSORS", 3: "RC_CHANNELS", 10: "EXTRA1"}
_NAME_BY_ID = {v: k for k, v in _MSG_IDS.items()}


# ------------------------------------------------------------------ measuring
class RateMeter:
    """Messages per second per name over the last ``window_s`` (wall clock).

    Counts go into whole-second buckets, so a tick is a dict increment (the
    monitor ticks twice per received message); a rate is the count of the
    buckets inside the window over the time they cover.
    """

    def __init__(self, window_s: float = RATE_WINDOW_S) -> None:
        self.window_s = window_s
        self._n = max(1, int(math.ceil(window_s)))
        self._buckets: dict[str, list] = {}     # name -> [counts per second (ring), last second]

    def tick(self, name: str, now: float, k: int = 1) -> None:
        sec = int(now)
        b = self._buckets.get(name)
        if b is None:
            b = self._buckets[name] = [[0] * (self._n + 1), sec]
        if sec != b[1]:
            self._advance(b, sec)
        b[0][sec % (self._n + 1)] += k

    def _advance(self, b: list, sec: int) -> None:
        ring, last = b
        for s in range(last + 1, min(sec, last + self._n + 1) + 1):
            ring[s % (self._n + 1)] = 0
        b[1] = sec

    def rates(self, now: float) -> dict[str, float]:
        sec = int(now)
        out = {}
        for name, b in self._buckets.items():
            if sec > b[1]:
                self._advance(b, sec)
            ring = b[0]
            # the whole seconds of the window plus the part of the current one
            span = self._n + (now - sec)
            out[name] = sum(ring) / span if span > 0 else 0.0
        return out

    def rate(self, name: str, now: float) -> float:
        return self.rates(now).get(name, 0.0)


# ---------------------------------------------------------------------- blind
def assess(now: float, first_seen: float, last_heard: float | None, gyro_source: str | None,
           rates: dict[str, float], min_gyro_hz: float, min_servo_hz: float,
           blind: bool = False) -> tuple[str | None, str | None]:
    """(kind, why) of a vehicle now: (None, None) when the detector can see it, ``("slow",
    "gyro 4 Hz, servo 4 Hz")`` when a stream is too slow or missing, ``("silent", "nothing
    heard 3 s")`` when the vehicle sent nothing for :data:`FRESH_S`.  ``blind``: the vehicle
    is blind now (then the rates must clear :data:`SEEING_MARGIN` times the minimum)."""
    if last_heard is not None and now - last_heard > FRESH_S:
        return "silent", f"nothing heard {now - last_heard:.0f} s"
    if now - first_seen < RATE_WINDOW_S:
        return None, None                   # the rate window is not full yet
    margin = SEEING_MARGIN if blind else 1.0
    short = []
    if gyro_source is None:
        short.append("no gyro message")
    else:
        g = rates.get(gyro_source, 0.0)
        if g < min_gyro_hz * margin:
            short.append(f"gyro {g:.0f} Hz")
    s = rates.get(SERVO_MESSAGE, 0.0)
    if s < min_servo_hz * margin:
        short.append(f"servo {s:.0f} Hz" if s > 0 else f"no {SERVO_MESSAGE}")
    return ("slow", ", ".join(short)) if short else (None, None)


@dataclass
class BlindWatch:
    """One vehicle's blind state as said to the operator: ``kind`` None (seeing), ``"slow"``
    or ``"silent"``, and ``why``.  :meth:`update` returns the previous kind when the state
    changes now (a new state held :data:`BLIND_HOLD_S`), else ``False``."""

    kind: str | None = None
    why: str | None = None
    _cand: tuple | None = None       # (kind, since) of a state not yet held long enough

    @property
    def blind(self) -> bool:
        return self.kind is not None

    def update(self, kind: str | None, why: str | None, now: float):
        if kind == self.kind:
            self._cand = None
            if kind is not None:
                self.why = why           # still blind: keep the reason current, say nothing
            return False
        if self._cand is None or self._cand[0] != kind:
            self._cand = (kind, now)
        if now - self._cand[1] < BLIND_HOLD_S:
            return False
        self._cand = None
        old = self.kind
        self.kind, self.why = kind, why
        return old


def blind_text(why: str, min_gyro_hz: float, min_servo_hz: float) -> str:
    """The blind WARNING as it goes on the link (STATUSTEXT: at most 50 characters)."""
    return f"FDI blind: {why} (need >={min_gyro_hz:g}/{min_servo_hz:g} Hz)"[:50]


def blind_fix(autopilot: int | None, min_gyro_hz: float, min_servo_hz: float, ask: str) -> str:
    """How to give the detector its rates, for the vehicle's autopilot (HEARTBEAT
    ``autopilot``), ending with the host's own way (``ask``)."""
    g, s = f"{min_gyro_hz:g}", f"{min_servo_hz:g}"
    if autopilot == AUTOPILOT_PX4:
        veh = (f"on PX4 'mavlink stream -d DEV -s HIGHRES_IMU -r {g}' and '-s SERVO_OUTPUT_RAW_0 -r {s}' "
               "(NSH, or etc/extras.txt), or")
    else:
        veh = (f"set SRn_RAW_SENS >= {g} and SRn_RC_CHAN >= {s} for this link's port (n: 0 = USB, "
               "1 = TELEM1...; MAVn_ on newer ArduPilot; a GCS's stream rate overrides them), or")
    return f"to fix: {veh} {ask}"


# ------------------------------------------------------------- rate requests
def wanted_messages(gyro_source: str | None, asked_highres: bool) -> list[str]:
    """Gyro and servo messages to ask for: the IMU message in use (HIGHRES_IMU when only
    ATTITUDE or nothing is heard; SCALED_IMU too once HIGHRES_IMU was asked for in vain),
    SERVO_OUTPUT_RAW."""
    if gyro_source in MSG_ID and gyro_source != SERVO_MESSAGE:
        gyro = [gyro_source]
    else:
        gyro = ["HIGHRES_IMU"] + (["SCALED_IMU"] if asked_highres else [])
    return gyro + [SERVO_MESSAGE]


def interval_command(name: str, hz: float, attempt: int) -> dict:
    """The MAV_CMD_SET_MESSAGE_INTERVAL fields (COMMAND_LONG, less the target) for ``name`` at ``hz``."""
    return {"command": MAV_CMD_SET_MESSAGE_INTERVAL, "confirmation": min(int(attempt), 255),
            "param1": float(MSG_ID[name]), "param2": float(round(1e6 / hz)), "param3": 0.0, "param4": 0.0,
            "param5": 0.0, "param6": 0.0, "param7": 0.0}


@dataclass
class RateNews:
    """What :meth:`RateRequests.due` found: ``kind`` ``"fell"`` (a stream that had the rate
    fell below it) or ``"still_low"`` (:data:`REQUEST_ATTEMPTS` requests and not there)."""

    kind: str
    message: str
    rate_hz: float
    attempts: int = 0


@dataclass
class RateRequests:
    """One vehicle's SET_MESSAGE_INTERVAL pacing (see the module docstring)."""

    requests: Counter = field(default_factory=Counter)    # message -> requests since it had the rate
    reached: set = field(default_factory=set)             # messages that have the rate now
    said_low: set = field(default_factory=set)            # "still low" said (until reached)
    falling: dict = field(default_factory=dict)           # message -> when it fell below the rate
    last_wall: float = -1e9
    gap_s: float = REQUEST_RETRY_S       # from the last request to the next
    wait_s: float = REQUEST_RETRY_S      # the gap after the next request (doubles)

    def reset(self) -> None:
        """A new rate asked for: start again."""
        self.requests.clear()
        self.reached.clear()
        self.said_low.clear()
        self.falling.clear()
        self.last_wall = -1e9
        self.gap_s = self.wait_s = REQUEST_RETRY_S

    def wanted(self, gyro_source: str | None) -> list[str]:
        return wanted_messages(gyro_source, self.requests["HIGHRES_IMU"] >= 1)

    def due(self, gyro_source: str | None, rates: dict[str, float], hz: float, now: float,
            keep_up: bool = False) -> tuple[list[str], list[RateNews]]:
        """(messages to ask for now, news).  ``keep_up``: someone keeps lowering the rates
        (another system's requests seen): ask again every second, no backoff.  The caller
        sends the requests and then calls :meth:`sent`."""
        todo, news = [], []
        for m in self.wanted(gyro_source):
            r = rates.get(m, 0.0)
            if r >= REACHED_FRACTION * hz:
                self.falling.pop(m, None)
                if m not in self.reached:
                    self.reached.add(m)
                    self.requests[m] = 0
                    self.said_low.discard(m)
                    self.gap_s = self.wait_s = REQUEST_RETRY_S   # reached: the backoff starts again
                continue
            if m in self.reached:                        # it had the rate, and fell
                if m not in self.falling:
                    self.falling[m] = now
                    self.last_wall = -1e9                # ask again now
                elif now - self.falling[m] >= FRESH_S:   # said once it is clear whether the vehicle went silent
                    del self.falling[m]
                    self.reached.discard(m)
                    news.append(RateNews("fell", m, r))
            elif self.requests[m] >= REQUEST_ATTEMPTS and m not in self.said_low:
                self.said_low.add(m)
                news.append(RateNews("still_low", m, r, self.requests[m]))
            todo.append(m)
        if not todo or now - self.last_wall < (1.0 if keep_up else self.gap_s):
            return [], news
        return todo, news

    def sent(self, names: list[str], now: float, keep_up: bool = False) -> None:
        self.last_wall = now
        if keep_up:
            self.gap_s = self.wait_s = REQUEST_RETRY_S
        else:
            self.gap_s, self.wait_s = self.wait_s, min(2.0 * self.wait_s, REQUEST_BACKOFF_MAX_S)
        for m in names:
            self.requests[m] += 1


@dataclass
class SeenRequest:
    """A rate request another system sent to a vehicle."""

    t: float
    sysid: int
    compid: int
    what: str


class ForeignRequests:
    """Rate requests from other systems seen on the link (REQUEST_DATA_STREAM, and
    COMMAND_LONG MAV_CMD_SET_MESSAGE_INTERVAL for a message the detector needs), by
    target sysid; a request from the target's own sysid is not another system's."""

    def __init__(self) -> None:
        self.last: dict[int, SeenRequest] = {}
        self.count: Counter = Counter()

    def note(self, name: str, sysid: int, compid: int, fields: dict, now: float) -> bool:
        """A message heard from (``sysid``, ``compid``), which the host checked is not itself;
        True when it was a rate request for a vehicle."""
        if name == "REQUEST_DATA_STREAM":
            sid = int(fields.get("req_stream_id", -1))
            if sid not in _STREAMS:
                return False
            what = (f"REQUEST_DATA_STREAM {_STREAMS[sid]} at {int(fields.get('req_message_rate', 0))} Hz"
                    + ("" if int(fields.get("start_stop", 1)) else " (stop)"))
        elif name == "COMMAND_LONG" and int(fields.get("command", -1)) == MAV_CMD_SET_MESSAGE_INTERVAL:
            mid = int(fields.get("param1", -1))
            if mid not in MSG_ID.values():
                return False
            us = float(fields.get("param2", 0.0))
            rate = "off" if us < 0 else ("default" if us == 0 else f"{1e6 / us:.0f} Hz")
            what = f"SET_MESSAGE_INTERVAL {_NAME_BY_ID.get(mid, mid)} {rate}"
        else:
            return False
        target = int(fields.get("target_system", 0))
        if target == sysid:
            return False             # the vehicle's own system (itself, its companions): not another GCS
        self.last[target] = SeenRequest(now, sysid, compid, what)
        self.count[target] += 1
        return True

    def recent(self, target: int, now: float, within_s: float = FOREIGN_RECENT_S) -> SeenRequest | None:
        """The last request for vehicle ``target`` (or for every system, target 0) within ``within_s``."""
        got = [r for r in (self.last.get(target), self.last.get(0)) if r is not None and now - r.t <= within_s]
        return max(got, key=lambda r: r.t) if got else None


def fell_text(news: RateNews, seen: SeenRequest | None, silent: bool) -> tuple[str, str, bool]:
    """(event type, text, whether it goes on the link) for a stream that fell: lowered by
    another GCS only when its request was seen; silent when the vehicle sends nothing."""
    if silent:
        return "silent", f"FDI: nothing heard from the vehicle ({news.message} stopped): link lost or vehicle silent", \
            False
    if seen is not None:
        return "rates_lowered", f"FDI: rates lowered by another GCS (sysid {seen.sysid})", True
    return "rates_fell", (f"FDI: the vehicle now sends {news.message} at {news.rate_hz:.0f} Hz "
                          "(no other system's rate request seen on this link); asking again"), False


# ------------------------------------------------------------ STATUSTEXT queue
def queue_replacing(q: deque, alert: Alert, pending_max: int) -> int:
    """Put ``alert`` in the queue of alerts waiting for a STATUSTEXT token: a newer alert
    of the same kind (a refined estimate) replaces the waiting one, and past
    ``pending_max`` the oldest non-CRITICAL goes.  Returns how many were dropped."""
    dropped = 0
    for i, old in enumerate(q):
        if (old.severity, old.rotor, old.status) == (alert.severity, alert.rotor, alert.status):
            del q[i]
            dropped += 1
            break
    q.append(alert)
    while len(q) > pending_max:
        drop = next((i for i, a in enumerate(q) if a.severity != "CRITICAL"), 0)
        del q[drop]
        dropped += 1
    return dropped


class TokenBucket:
    """``capacity`` tokens, refilled at ``rate_per_s``; ``take(now)`` spends one if there is one."""

    def __init__(self, capacity: float, rate_per_s: float, now: float) -> None:
        self.capacity = float(capacity)
        self.rate = float(rate_per_s)
        self.tokens = float(capacity)
        self.t = now

    def _refill(self, now: float) -> None:
        if now > self.t:
            self.tokens = min(self.capacity, self.tokens + (now - self.t) * self.rate)
        self.t = max(self.t, now)

    def available(self, now: float) -> bool:
        self._refill(now)
        return self.tokens >= 1.0

    def take(self, now: float) -> bool:
        self._refill(now)
        if self.tokens >= 1.0:
            self.tokens -= 1.0
            return True
        return False


class AlertQueue:
    """STATUSTEXT out of a host: ``burst`` at once, then ``per_s``, over every vehicle; per
    vehicle (any key) at most ``pending_max`` waiting (:func:`queue_replacing`)."""

    def __init__(self, burst: int = 6, per_s: float = 2.0, pending_max: int = 3, now: float = 0.0) -> None:
        self.bucket = TokenBucket(burst, per_s, now)
        self.pending_max = pending_max
        self.queues: dict[Hashable, deque] = {}
        self.dropped: Counter = Counter()

    def pending(self, key: Hashable) -> deque:
        q = self.queues.get(key)
        if q is None:
            q = self.queues[key] = deque()
        return q

    def put(self, key: Hashable, alert: Alert) -> int:
        """Queue ``alert`` for vehicle ``key``; returns how many waiting alerts it dropped."""
        n = queue_replacing(self.pending(key), alert, self.pending_max)
        self.dropped[key] += n
        return n

    def flush(self, now: float, send: Callable[[Hashable, Alert], bool]) -> int:
        """Send what waits while tokens last; ``send(key, alert)`` returns False when it
        cannot send now (the alert stays first in its queue).  Returns how many went."""
        n = 0
        for key, q in self.queues.items():
            while q and self.bucket.available(now):
                if not send(key, q[0]):
                    break
                q.popleft()
                self.bucket.take(now)
                n += 1
        return n


__all__ = ["AlertQueue", "BLIND_HOLD_S", "BlindWatch", "FRESH_S", "ForeignRequests", "MSG_ID", "RateMeter",
           "RateNews", "RateRequests", "TokenBucket", "assess", "blind_fix", "blind_text", "fell_text",
           "interval_command", "queue_replacing", "wanted_messages"]
