"""The live monitor: a MAVLink link in, one Detector per vehicle, alerts out on the same link.

:class:`LiveMonitor` reads a :class:`~mavfdi.mavlink.Link`, follows every
vehicle it hears (one :class:`~mavfdi.monitor.Detector` per sysid) and speaks
on the link as its own component:

* HEARTBEAT, MAV_TYPE_ONBOARD_CONTROLLER, 1 Hz, per identity;
* STATUSTEXT on every alert of a Detector (fault -> MAV_SEVERITY_CRITICAL,
  suspect / ambiguous -> WARNING, cleared -> NOTICE), text <= 50 characters;
* NAMED_VALUE_FLOAT ``FDI_F1`` .. ``FDI_Fn`` (f-hat per rotor) at ``values_hz``;
* only when asked (``request_rates_hz``): COMMAND_LONG
  MAV_CMD_SET_MESSAGE_INTERVAL for the gyro and servo messages it needs
  (paced by :class:`mavfdi.live_policy.RateRequests`);
* unless told not to (``param_requests=False``, ``--no-param-requests``):
  PARAM_REQUEST_READ, by name, for the few parameters that describe the
  vehicle (:data:`mavfdi.live_vehicle.ARDUPILOT_PARAMS` or ``PX4_PARAMS``: the
  frame, the motor outputs, the ESC map, the hover thrust) that the vehicle has
  not sent yet.  Read-only: it asks for values and never sets one.

It sends nothing else, ever: every outgoing packet goes through
:meth:`LiveMonitor._send`, which refuses any other message.

**The vehicle model.**  Each followed vehicle's detector models the vehicle
its parameters describe (PARAM_VALUE, and ArduPilot's "Frame:" STATUSTEXT),
over the user's vehicle file if one was given: without one, the frame, motor
numbering and outputs, ESC map and hover thrust come from the parameters
(:mod:`mavfdi.live_vehicle`).  A new model is applied only while the vehicle
is disarmed (a ``vehicle_model`` event says so); a frame change heard in
flight waits for the next disarm (the event says that too), and a
``SERVOn_FUNCTION`` change in flight is judged by the command checks.

**Who is a vehicle.**  A (sysid, compid) whose HEARTBEAT is a multirotor
MAV_TYPE and a real autopilot (:func:`mavfdi.mavlink.is_vehicle_heartbeat`).
Ground stations (type 6), onboard controllers (18, e.g. another mavfdi),
gimbals, cameras... never feed an observer, and neither does anything a
component sends before its first vehicle HEARTBEAT.  One component per sysid
is followed (the first heard, normally the autopilot, compid 1).  ``sysid``
restricts the monitor to one vehicle.

**Identity.**  By default each vehicle's messages go out as that vehicle's
sysid with component ``source_component`` (191, MAV_COMP_ID_ONBOARD_COMPUTER),
as a companion computer of that vehicle would.  ``source_system`` fixes one
sysid for everything instead.  On an outbound connection (udpout:, tcp:) the
monitor must speak first to be heard at all, so until a vehicle is heard it
sends its HEARTBEAT as ``source_system``, else ``sysid``, else 1.

**Blind, rates, the link's STATUSTEXT.**  What the monitor says about its
inputs and when it asks for rates is :mod:`mavfdi.live_policy`'s, shared with
the MAVProxy module: "FDI blind" (too slow, with how to fix it) and "watching
again" go on the link; a vehicle that went silent is said to the operator
only; a stream that fell is "lowered by another GCS" only when that GCS's
rate request was seen on the link.

**Link-level cap on STATUSTEXT.**  The Detector's AlertPolicy already limits
alerts; on top of that a token bucket (``statustext_burst`` packets, refilled
at ``statustext_per_s``) bounds what all vehicles together may put on the
link.  Alerts that find the bucket empty wait in a short per-vehicle queue; a
newer alert of the same kind (a refined f-hat) replaces the waiting one, so
the latest estimate goes out first when a token comes back.

Times: the Detector runs on the vehicle's clock (message fields, see
:class:`mavfdi.mavlink.VehicleStream`); everything the monitor reports about
the link (rates, ``t_wall``) is local wall-clock time.
"""

from __future__ import annotations

import math
import time
from collections import Counter

import numpy as np
from dataclasses import dataclass, field
from typing import Callable

from .alerts import Alert, start_trim_text
from .command_checks import command_pending
from .isolation import S_AMBIG, S_SUSPECT, STATUS_BY_CODE, Status
from .live_policy import (FRESH_S, MSG_ID, AlertQueue, BlindWatch, ForeignRequests, RateMeter, RateRequests,
                          TokenBucket, assess, blind_fix, blind_text, fell_text, interval_command, queue_replacing)
from .live_vehicle import (ParamRequests, StartTrimTeller, VehicleModel, describe, follow_model, model_line,
                           wanted_params)
from .jit import njit
from .mavlink import (CRC_TABLE, GYRO_PRIORITY, MSG_ID as _MSG_IDS, MSG_NAME, MULTIROTOR_TYPES, SERVO_MESSAGE,
                      Link, MavEncoder, Message, VehicleStream, encode_packet, is_vehicle_heartbeat, parse_packets)
from .mavlink.dialect import payload_decoder
from .mavlink.stream import BATTERY_MESSAGE, ESC_MESSAGES
from .mavlink.framing import (CRC_LEN, INCOMPAT_SIGNED, MAGIC_V2, SIGNATURE_LEN, V1_HEADER_LEN, V2_HEADER_LEN,
                              next_frame)
from .mavlink.clock import CLK_DECLINE, CLK_DROPPED, CLK_PLACED, CLOCK_DTYPE, clock_gyro, clock_servo, reset_reason
from .mavlink.decode import GYRO_LAYOUT, ROW_BYTES, SERVO_LAYOUT, esc_decoder, gyro_into, servo_into
from .mavlink.enums import (MAV_AUTOPILOT_INVALID, MAV_CMD_SET_MESSAGE_INTERVAL, MAV_COMP_ID_ONBOARD_COMPUTER,
                            MAV_STATE_ACTIVE, MAV_TYPE_ONBOARD_CONTROLLER)
from .mavlink.enums import MAV_SEVERITY as SEVERITY
from .jit import new_record
from .monitor import ROW_ROTOR, Detector, on_gyro, on_servo
from .monitor import warm as warm_detector
from .samples import ClockReset, GyroSample, ServoSample
from .tuning import Tuning
from .vehicle import Vehicle

#: The only messages the monitor ever sends.  COMMAND_LONG only as
#: MAV_CMD_SET_MESSAGE_INTERVAL, and only with ``request_rates_hz``;
#: PARAM_REQUEST_READ (read-only) only for the vehicle parameters, unless
#: ``param_requests`` is off.
ALLOWED_OUT = frozenset({"HEARTBEAT", "STATUSTEXT", "NAMED_VALUE_FLOAT", "COMMAND_LONG", "PARAM_REQUEST_READ"})
#: Live UDP: after the socket runs dry, wait this long before reading again, so that
#: datagrams are handled in batches (adds at most this much latency), s.
BATCH_S = 0.01
#: Live UDP: at most this many bytes / datagrams drained in one batch.
BATCH_BYTES = 1 << 18
BATCH_DATAGRAMS = 2000
#: The periodic output (:meth:`LiveMonitor.tick`: heartbeat, values, waiting alerts,
#: requests, blind checks) runs at least this often while messages stream, s.
TICK_S = 0.05
#: Live UDP: the wait between batches while every followed detector is settled (healthy,
#: a declared fault, disarmed, on the ground: nothing about to be decided), s.  Each
#: wake-up costs CPU; an alert can only follow a "suspect" status held for
#: ``Tuning.persist_s`` (0.1 s; down to persist_s / persist_rate_max on strong evidence)
#: or a pinned output held for ``cmd_pin_s``, and from the
#: first such sample on the monitor waits only BATCH_S, so its alerts are as prompt as
#: with BATCH_S throughout (the settled wait delays only the status event that starts it).
#: Never more than the shortest of those holds less one BATCH_S, so the monitor is on
#: BATCH_S batches before the sample that completes the hold arrives.
BATCH_SETTLED_S = 0.05
#: Live datagram path: messages decoded straight from their payload (the detector's
#: inputs; SYS_STATUS for the battery voltage, ~1 Hz, by the per-frame path), and
#: those that go through pymavlink (rare, and they need its checks).
_DECODERS = {_MSG_IDS[n]: payload_decoder(n) for n in GYRO_PRIORITY + (SERVO_MESSAGE, BATTERY_MESSAGE)}
_DECODERS.update({_MSG_IDS[n]: esc_decoder(n) for n in ESC_MESSAGES})     # ESC telemetry rpm (~10 Hz)
_VIA_PYMAVLINK = frozenset({_MSG_IDS["HEARTBEAT"], _MSG_IDS["PARAM_VALUE"], _MSG_IDS["STATUSTEXT"],
                            _MSG_IDS["REQUEST_DATA_STREAM"], _MSG_IDS["COMMAND_LONG"]})
#: Another system's rate requests, watched for (:class:`~mavfdi.live_policy.ForeignRequests`).
_RATE_REQUESTS = frozenset({"REQUEST_DATA_STREAM", "COMMAND_LONG"})


_SERVO_ID = _MSG_IDS[SERVO_MESSAGE]
#: Classes of the batch scanner's frames: anything (the per-frame path), the gyro message
#: in use / SERVO_OUTPUT_RAW of a followed vehicle (decoded a batch at a time).
_F_OTHER, _F_GYRO, _F_SERVO = 0, 1, 2


@njit
def _scan_batch(buf, ends, k, table, route_comp, route_gyro, route_layout, servo_id, servo_layout, frames, keep,
                boot, xyz, pwm):  # pragma: no cover - compiled
    """Frame the ``k`` datagrams in ``buf`` (datagram j ends at ``ends[j]``) with the one
    framer (:func:`~mavfdi.mavlink.framing.next_frame`, each datagram on its own).  Each
    good packet becomes a row of ``frames``: (datagram, index of its magic byte in ``buf``,
    msgid, sysid, compid, class); class 1 / 2 when ``route_comp[sysid] == compid`` and the
    message is ``route_gyro[sysid]`` / SERVO_OUTPUT_RAW, and then its payload is decoded
    into that row of ``keep``, ``boot`` and ``xyz`` / ``pwm`` (:mod:`mavfdi.mavlink.decode`);
    else class 0.  Returns (rows, rows of class 1 or 2, good packets, what the link's
    ``bad`` count grows by: a datagram's rejected candidates, or 1 for a datagram of
    garbage alone)."""
    nf = 0
    nfast = 0
    good_all = 0
    bad_link = 0
    start = 0
    cap = frames.shape[0]
    row = np.zeros(ROW_BYTES, np.uint8)
    scratch = np.zeros(1, np.uint32)
    for j in range(k):
        end = ends[j]
        sub = buf[start:end]
        n = end - start
        i = 0
        good = 0
        bad = 0
        garbage = 0
        while i < n and nf < cap:
            _st, p, mid, sysid, compid, i, b, g = next_frame(sub, i, table, 0)
            bad += b
            garbage += g
            if p < 0:
                break
            good += 1
            c = 0
            if route_comp[sysid] == compid:
                if mid == route_gyro[sysid]:
                    c = 1
                elif mid == servo_id:
                    c = 2
            if c != 0:
                # the payload, zero-padded (MAVLink 2 drops trailing zero bytes)
                hl = V2_HEADER_LEN if sub[p] == MAGIC_V2 else V1_HEADER_LEN
                plen = min(int(sub[p + 1]), ROW_BYTES)
                row[:] = 0
                for q in range(plen):
                    row[q] = sub[p + hl + q]
                if c == 1:
                    gyro_into(row, route_layout[sysid], scratch, keep, boot, xyz, nf)
                else:
                    servo_into(row, servo_layout, keep, boot, pwm, nf)
                nfast += 1
            frames[nf, 0] = j
            frames[nf, 1] = start + p
            frames[nf, 2] = mid
            frames[nf, 3] = sysid
            frames[nf, 4] = compid
            frames[nf, 5] = c
            nf += 1
        if bad > 0:
            bad_link += bad
        elif garbage > 0 and good == 0:
            bad_link += 1
        good_all += good
        start = end
    return nf, nfast, good_all, bad_link


#: Why :func:`_fast_rows` stopped.
_R_OTHER, _R_DECLINE, _R_RESET, _R_EVENT = 0, 1, 2, 3


@njit
def _hurry(st, cf, tn):  # pragma: no cover - compiled
    """Whether the detector is on its way to a decision that may raise an alert: a
    test that holds but is not yet declared (``suspect``, ``ambiguous``), or an output
    seen pinned but not yet confirmed stuck.  The monitor then handles datagrams
    every :data:`BATCH_S`, else every :data:`BATCH_SETTLED_S`."""
    if st.status == S_SUSPECT or st.status == S_AMBIG:
        return True
    return command_pending(st, cf, tn, st.t_gyro) >= 0


@njit
def _fast_rows(frames, r, nf, sysid, gyro_mid, keep, boot, xyz, pwm, hdr, clk, S, C, T, prev_status,
               steps):  # pragma: no cover - compiled
    """The batch's decoded gyro (message ``gyro_mid``) / servo rows of vehicle ``sysid`` from
    row ``r`` on, through
    its clock (:func:`~mavfdi.mavlink.clock.clock_gyro` / ``clock_servo``, the compiled
    form of its BootClock) and its detector's steps, as the per-message path does
    (VehicleStream.feed_gyro / feed_servo, then LiveMonitor._feed).  Stops at a row
    that is not such a row (``_R_OTHER``), a row the compiled clock declines
    (``_R_DECLINE``), a clock reset (``_R_RESET``: the row's clock status and time,
    the detector not yet stepped), or after a gyro step that raised an alert or left
    ``prev_status`` (``_R_EVENT``: its code and time).  Returns (row, why, code or
    clock status, t, gyro steps, a gyro sample was placed, gyro rows and servo rows
    passed, the row it stopped at excluded, :func:`_hurry`)."""
    cs_ = clk[0]
    st, cf, tn = S[0], C[0], T[0]
    n = 0
    gyro_seen = False
    r0 = r
    ng = 0
    while r < nf:
        c = frames[r, 5]
        if c == 0 or frames[r, 3] != sysid or (c == 1 and frames[r, 2] != gyro_mid):
            return r, _R_OTHER, 0, 0.0, n, gyro_seen, ng, r - r0 - ng, _hurry(st, cf, tn)
        if c == 1:
            ng += 1
        if not keep[r]:
            r += 1
            continue
        if c == 1:
            if not (math.isfinite(xyz[r, 0]) and math.isfinite(xyz[r, 1]) and math.isfinite(xyz[r, 2])):
                cs_.n_non_finite += 1
                r += 1
                continue
            cs, t, emitted = clock_gyro(cs_, hdr, boot[r])
        else:
            cs, t, emitted = clock_servo(cs_, hdr, boot[r])
        if cs == CLK_DECLINE:
            if c == 1:
                ng -= 1
            return r, _R_DECLINE, 0, 0.0, n, gyro_seen, ng, r - r0 - ng, _hurry(st, cf, tn)
        if emitted:
            if c == 1:
                ng -= 1
            return r, _R_RESET, cs, t, n, gyro_seen, ng, r - r0 - ng, _hurry(st, cf, tn)
        if cs == CLK_DROPPED:
            r += 1
            continue
        r += 1
        if c == 1:
            gyro_seen = True
            code = on_gyro(st, cf, tn, t, xyz[r - 1, 0], xyz[r - 1, 1], xyz[r - 1, 2])
            if code >= 0:
                n += 1
                steps[st.status] += 1
                if code > 0 or st.status != prev_status:
                    return r, _R_EVENT, code, t, n, gyro_seen, ng, r - r0 - ng, _hurry(st, cf, tn)
        else:
            on_servo(st, cf, tn, t, pwm[r - 1])
    return r, _R_OTHER, 0, 0.0, n, gyro_seen, ng, r - r0 - ng, _hurry(st, cf, tn)


def _payload(data: bytes, p: int) -> bytes:
    hl = V2_HEADER_LEN if data[p] == MAGIC_V2 else V1_HEADER_LEN
    return data[p + hl:p + hl + data[p + 1]]


def _frame_bytes(data: bytes, p: int) -> bytes:
    if data[p] == MAGIC_V2:
        sig = SIGNATURE_LEN if data[p + 2] & INCOMPAT_SIGNED else 0
        return data[p:p + V2_HEADER_LEN + data[p + 1] + CRC_LEN + sig]
    return data[p:p + V1_HEADER_LEN + data[p + 1] + CRC_LEN]


@dataclass
class FollowedVehicle:
    """State of one followed vehicle (one sysid)."""

    sysid: int
    compid: int
    mav_type: int
    detector: Detector
    stream: VehicleStream
    identity: tuple[int, int]
    first_seen_wall: float
    meter: RateMeter = field(default_factory=RateMeter)
    last_gyro_wall: float | None = None
    status: Status | None = None
    alerts_seen: int = 0           # index into detector.alerts
    alerts_sent: list = field(default_factory=list)  # (t_wall, Alert)
    alerts_dropped: int = 0        # waiting alerts replaced or dropped (AlertQueue)
    rates: RateRequests = field(default_factory=RateRequests)   # SET_MESSAGE_INTERVAL pacing
    watch: BlindWatch = field(default_factory=BlindWatch)       # blind / silent, as said
    autopilot: int = MAV_AUTOPILOT_INVALID                      # HEARTBEAT autopilot (the fix hint)
    last_heard_wall: float | None = None                        # anything from the vehicle, last
    status_code: int = -1          # the last step's status code
    hurry: bool = True             # a decision may be near: handle datagrams every BATCH_S
    status_steps: list = field(default_factory=lambda: [0] * len(STATUS_BY_CODE))  # steps per status code
    model: VehicleModel = field(default_factory=VehicleModel)   # the detector's vehicle, from the parameters
    param_req: ParamRequests | None = None                       # PARAM_REQUEST_READ pacing (None: off)
    model_note: str = ""           # the last word on the model, for the console
    status_steps: np.ndarray = field(default_factory=lambda: np.zeros(len(STATUS_BY_CODE), np.int64))  # per code
    clock_rec: np.ndarray = field(default_factory=lambda: new_record(CLOCK_DTYPE))  # the clock, compiled form
    clock_in_rec: bool = False     # the record holds the clock's state now (not stream.clock)
    fast_clock: bool = True        # False once its times left what the compiled clock takes
    trim: StartTrimTeller = field(default_factory=StartTrimTeller)   # the start-trim WARNING, once

    @property
    def blind(self) -> str | None:
        """Why detection is impossible now ("gyro 4 Hz", "nothing heard 3 s"), None when it is not."""
        return self.watch.why if self.watch.kind is not None else None

    def clock_to_python(self) -> None:
        """Give the clock's state back to ``stream.clock`` (before Python code uses it)."""
        if self.clock_in_rec:
            self.stream.clock.from_record(self.clock_rec)
            self.clock_in_rec = False

    def clock_to_record(self) -> bool:
        """Hand the clock's state to the compiled form; False when it cannot take it."""
        if not self.clock_in_rec:
            if not self.fast_clock or not self.stream.clock.to_record(self.clock_rec):
                self.fast_clock = False
                return False
            self.clock_in_rec = True
        return True

    @property
    def statuses(self) -> Counter:
        """Gyro steps per status name."""
        return Counter({STATUS_BY_CODE[i].value: int(n) for i, n in enumerate(self.status_steps) if n})

    def shown_status(self) -> str | None:
        """The status an operator sees: ``blind`` (with :attr:`blind`) or ``stale``
        override the detector's last status, which would otherwise stand still."""
        if self.watch.kind is not None:
            return "stale" if self.watch.kind == "silent" else "blind"
        return None if self.status is None else self.status.value

    def summary(self, now: float) -> dict:
        d = self.detector
        last = d.last
        seeing = self.blind is None
        return {
            "sysid": self.sysid, "compid": self.compid, "mav_type": self.mav_type,
            "status": self.shown_status(), "blind": self.blind,
            "rotor": (last.rotor or None) if last is not None and seeing else None,
            "f_hat": None if last is None or not seeing else [round(float(x), 4) for x in last.f_hat],
            "start_trim": d.start_trim,
            "trim_spread": d.trim_spread,
            "gyro_source": self.stream.gyro_source,
            "rates_hz": {k: round(v, 1) for k, v in sorted(self.meter.rates(now).items())},
            "alerts_sent": len(self.alerts_sent), "alerts_dropped": self.alerts_dropped,
            "gyro_samples": d.counters.gyro, "resets": d.counters.resets,
            "skipped": dict(self.stream.skipped),
            "esc_params": dict(d.counters.params_applied),
            "vehicle": {**describe(d.vehicle), "detail": self.model.detail},
        }


class LiveMonitor:
    """Follow the vehicles on ``link`` and publish FDI results on it.

    Call :meth:`poll` repeatedly (or :meth:`run`).  ``on_event(dict)`` receives
    machine-readable events: ``vehicle`` (a new vehicle), ``status`` (a status
    change), ``alert`` (an alert, with ``sent``: whether a STATUSTEXT went out
    now), ``values`` (periodic f-hat, at ``values_hz``).  ``clock`` is the wall
    clock (injectable for tests).
    """

    def __init__(self, link: Link, vehicle: Vehicle, tuning: Tuning | None = None, *,
                 sysid: int | None = None, source_system: int | None = None,
                 source_component: int = MAV_COMP_ID_ONBOARD_COMPUTER, values_hz: float = 5.0,
                 heartbeat_hz: float = 1.0, request_rates_hz: float | None = None,
                 signing_key: bytes | None = None, statustext_burst: int = 6,
                 statustext_per_s: float = 2.0, pending_max: int = 3,
                 announce: bool = False, on_event: Callable[[dict], None] | None = None,
                 clock: Callable[[], float] = time.time, param_requests: bool = True) -> None:
        if values_hz < 0 or heartbeat_hz <= 0:
            raise ValueError("values rate must be >= 0 and heartbeat rate > 0 Hz")
        if request_rates_hz is not None and not 0 < request_rates_hz <= 1000:
            raise ValueError("requested stream rate must be in (0, 1000] Hz")
        for name, v in (("sysid", sysid), ("source system", source_system)):
            if v is not None and not 1 <= v <= 255:
                raise ValueError(f"{name} must be 1..255, got {v}")
        if not 0 <= source_component <= 255:
            raise ValueError(f"source component must be 0..255, got {source_component}")
        self.link = link
        # the user's vehicle (None: the built-in default, which the parameters replace)
        self.base_vehicle = vehicle
        self.vehicle = VehicleModel(vehicle).vehicle
        self.param_requests = bool(param_requests)
        self.tuning = tuning or Tuning()
        self.sysid = sysid
        self.source_system = source_system
        self.source_component = source_component
        self.values_hz = values_hz
        self.heartbeat_hz = heartbeat_hz
        self.request_rates_hz = request_rates_hz
        self.signing_key = signing_key
        self.pending_max = pending_max
        self.on_event = on_event
        self.clock = clock
        self.announce = bool(announce)
        now = clock()
        self.t_start = now
        self.alerts = AlertQueue(statustext_burst, statustext_per_s, pending_max, now)
        self.bucket = self.alerts.bucket
        self.foreign = ForeignRequests()      # other systems' rate requests seen on the link
        self.vehicles: dict[int, FollowedVehicle] = {}
        self.ignored: Counter = Counter()     # (sysid, compid) -> messages not fed to any observer
        self.heard = RateMeter()              # all messages heard, by name
        self.heard_total: Counter = Counter()
        self.sent: Counter = Counter()        # message name -> packets sent
        self._encoders: dict[tuple[int, int], MavEncoder] = {}
        self._next_hb = now
        self._next_values = now
        self._stopped = False
        # the datagram batches: one buffer, and per frame its row and decoded inputs
        self._buf = bytearray(BATCH_BYTES)
        self._arr = np.frombuffer(self._buf, np.uint8)
        self._ends = np.zeros(BATCH_DATAGRAMS, np.int64)
        cap = BATCH_BYTES // (V1_HEADER_LEN + CRC_LEN) + 1
        self._frames = np.zeros((cap, 6), np.int64)
        self._xyz = np.zeros((cap, 3))
        self._pwm = np.zeros((cap, 16))
        self._keep = np.zeros(cap, np.bool_)
        self._boot = np.zeros(cap, np.int64)
        self._batching = False                          # datagrams came in the last read
        # the settled wait ends, with one BATCH_S to spare, before the shortest hold that
        # precedes an alert can: 0.1 s / 1.5 - 0.01 s with the defaults, so 50 ms holds
        hold = min(self.tuning.persist_s / self.tuning.persist_rate_max, self.tuning.cmd_pin_s)
        self._settled_s = max(BATCH_S, min(BATCH_SETTLED_S, hold - BATCH_S))
        self._route_comp = np.full(256, -1, np.int64)   # followed compid per sysid
        self._route_gyro = np.full(256, -1, np.int64)   # its gyro message id in use
        self._route_layout = np.zeros((256, len(GYRO_LAYOUT["HIGHRES_IMU"])), np.int64)   # and its layout
        # compile (or load) the detector and the framer now, not when the first packet arrives
        warm_detector()
        next_frame(np.zeros(1, np.uint8), 0, CRC_TABLE, 0)
        self._scan(0)
        d = Detector(self.vehicle, self.tuning, keep_history=False)
        _fast_rows(self._frames, 0, 0, 0, 0, self._keep, self._boot, self._xyz, self._pwm, 0.0,
                   new_record(CLOCK_DTYPE), d._s, d._c, d._t, -1, np.zeros(len(STATUS_BY_CODE), np.int64))

    # ------------------------------------------------------------ identity
    def _identity_for(self, sysid: int) -> tuple[int, int]:
        return (self.source_system if self.source_system is not None else sysid, self.source_component)

    def identities(self) -> list[tuple[int, int]]:
        """The (sysid, compid) pairs the monitor speaks as now."""
        ids = sorted({v.identity for v in self.vehicles.values()})
        if not ids and self.announce:
            s = self.source_system or self.sysid or 1
            ids = [(s, self.source_component)]
        return ids

    def _encoder(self, ident: tuple[int, int]) -> MavEncoder:
        enc = self._encoders.get(ident)
        if enc is None:
            enc = self._encoders[ident] = MavEncoder(ident[0], ident[1], signing_key=self.signing_key)
        return enc

    def _send(self, ident: tuple[int, int], msg_name: str, /, **fields) -> None:
        """The single exit: refuses anything but the four allowed messages."""
        if msg_name not in ALLOWED_OUT:
            raise AssertionError(f"the monitor never sends {msg_name}")
        if msg_name == "COMMAND_LONG" and (self.request_rates_hz is None
                                       or fields.get("command") != MAV_CMD_SET_MESSAGE_INTERVAL):
            raise AssertionError("the monitor sends COMMAND_LONG only as SET_MESSAGE_INTERVAL, when asked")
        if msg_name == "PARAM_REQUEST_READ" and not (self.param_requests and fields.get("param_id") in
                                                     wanted_params(None) + wanted_params(12)):
            raise AssertionError("the monitor reads only the vehicle parameters, and only with param requests on")
        self.link.send_bytes(encode_packet(self._encoder(ident), msg_name, **fields))
        self.sent[msg_name] += 1

    def _emit(self, event: dict) -> None:
        if self.on_event is not None:
            self.on_event(event)

    # --------------------------------------------------------------- input
    def process(self, msg: Message) -> None:
        """Handle one received message."""
        now = msg.t_wall
        self.heard.tick(msg.name, now)
        self.heard_total[msg.name] += 1
        key = (msg.sysid, msg.compid)
        if msg.name in _RATE_REQUESTS and key not in self.identities():
            self.foreign.note(msg.name, msg.sysid, msg.compid, msg.fields, now)   # another GCS's rate request
        if self.sysid is not None and msg.sysid != self.sysid:
            self.ignored[key] += 1
            return
        fv = self.vehicles.get(msg.sysid)
        if fv is None:
            if not (msg.name == "HEARTBEAT" and self._is_vehicle(msg.fields)):
                self.ignored[key] += 1
                return
            fv = self._follow(msg)
        if msg.compid != fv.compid:
            self.ignored[key] += 1
            return
        fv.meter.tick(msg.name, now)
        fv.last_heard_wall = now
        fv.clock_to_python()
        self._feed(fv, fv.stream.feed_message(msg), now)

    def _feed(self, fv: FollowedVehicle, samples: list, now: float) -> None:
        """Samples of one message into the vehicle's detector; status events only on change."""
        det = fv.detector
        fv.hurry = True                  # the per-message path: until the next batch says otherwise
        for smp in samples:
            if type(smp) is GyroSample:
                fv.last_gyro_wall = now
                om = smp.omega_rad_s
                code = det.feed_gyro(smp.t_s, float(om[0]), float(om[1]), float(om[2]))
                if code < 0:
                    continue
                fv.status_steps[det.status_code] += 1
                self._after_gyro_step(fv, code, smp.t_s, now)
            elif type(smp) is ServoSample:
                det.feed_servo(smp.t_s, smp.pwm_us)
            else:
                det.feed(smp)

    def process_datagram(self, data: bytes, now: float | None = None) -> int:
        """Handle one UDP datagram of one or more packets; returns how many were good
        (see :meth:`process_batch`)."""
        n = len(data)
        if n > BATCH_BYTES:
            data, n = data[:BATCH_BYTES], BATCH_BYTES   # larger than any UDP datagram
        self._buf[:n] = data
        self._ends[0] = n
        return self.process_batch(1, now)

    def process_batch(self, k: int, now: float | None = None) -> int:
        """Handle the ``k`` datagrams the link put in the batch buffer
        (:meth:`~mavfdi.mavlink.Link.recv_batch`); returns how many packets were good.

        The datagrams are framed and CRC-checked in one compiled pass, and what no
        detector needs is dropped before any decoding: other systems, components
        and message types are only counted.  The gyro and servo messages of the
        followed vehicles are decoded a batch at a time, go through the vehicle's
        clock one by one, and are fed to its detector in one compiled loop, in the
        order they arrived, stopping where a status change or an alert needs
        reporting.  Anything else takes the per-frame path (HEARTBEAT and
        PARAM_VALUE through pymavlink as :class:`Message`).
        """
        now = self.clock() if now is None else now
        nf, nfast, good, bad = self._scan(k)
        if bad:
            self.link.bad += bad
        if nf == 0:
            return good
        rows = self._frames[:nf].tolist()
        if nfast == 0:
            for _dg, p, mid, sysid, compid, _c in rows:
                self._frame(p, mid, sysid, compid, now)
            return good
        self._fast_frames(rows, nf, now)
        return good

    def _scan(self, k: int) -> tuple[int, int, int, int]:
        return _scan_batch(self._arr, self._ends, k, CRC_TABLE, self._route_comp, self._route_gyro,
                           self._route_layout, _SERVO_ID, SERVO_LAYOUT, self._frames, self._keep, self._boot,
                           self._xyz, self._pwm)

    def _fast_frames(self, rows: list, nf: int, now: float) -> None:
        r = 0
        while r < nf:
            _dg, p, mid, sysid, compid, c = rows[r]
            if c == _F_GYRO and self._route_gyro[sysid] != mid:
                c = _F_OTHER                 # the gyro source changed earlier in this batch
            if c == _F_OTHER:
                self._frame(p, mid, sysid, compid, now)
                r += 1
                continue
            fv = self.vehicles[sysid]
            st = fv.stream
            if st.t0 is None:
                st.t0 = now
            hdr = now - st.t0
            if not fv.clock_to_record():
                self._count_fast(fv, c == _F_GYRO, c == _F_SERVO, now)
                self._python_row(fv, r, c, hdr, now)
                r += 1
                continue
            det = fv.detector
            r, why, code, t, n, gyro_seen, ng, ns, hurry = _fast_rows(
                self._frames, r, nf, sysid, int(self._route_gyro[sysid]), self._keep, self._boot, self._xyz,
                self._pwm, hdr, fv.clock_rec, det._s, det._c, det._t, fv.status_code, fv.status_steps)
            fv.hurry = hurry
            if gyro_seen:
                fv.last_gyro_wall = now
            self._count_fast(fv, ng, ns, now)
            if why == _R_EVENT:
                det.steps_taken(n, code, t)
                self._after_gyro_step(fv, code, t, now)
            elif n:
                det.steps_taken(n, 0, t)
            c = rows[r][5] if r < nf else c  # the row it stopped at
            if why == _R_RESET:              # the reset first, then this row's sample (if placed)
                self._count_fast(fv, c == _F_GYRO, c == _F_SERVO, now)
                rec = fv.clock_rec[0]
                reset = ClockReset(float(rec["reset_t"]), reset_reason(int(rec["reset_back"])))
                st.note_events([reset])
                smp = [reset]
                if code == CLK_PLACED:
                    if c == _F_GYRO:
                        smp.append(GyroSample(t, self._xyz[r].copy()))
                    else:
                        smp.append(ServoSample(t, self._pwm[r].copy()))
                self._feed(fv, smp, now)
                r += 1
            elif why == _R_DECLINE:          # a time the compiled clock cannot take: BootClock's path
                self._count_fast(fv, c == _F_GYRO, c == _F_SERVO, now)
                self._python_row(fv, r, c, hdr, now)
                r += 1

    def _count_fast(self, fv: FollowedVehicle, ng: int, ns: int, now: float) -> None:
        """What the per-message path counts for ``ng`` gyro and ``ns`` servo rows (heard,
        rates, stream counts)."""
        for k, name in ((int(ng), fv.stream.gyro_source), (int(ns), SERVO_MESSAGE)):
            if k:
                self.heard.tick(name, now, k)
                self.heard_total[name] += k
                fv.meter.tick(name, now, k)
                fv.last_heard_wall = now
                fv.stream.counts[name] += k

    def _python_row(self, fv: FollowedVehicle, r: int, c: int, hdr: float, now: float) -> None:
        """One decoded fast row by the per-message path (its counts are the caller's)."""
        fv.clock_to_python()
        if self._keep[r]:
            if c == _F_GYRO:
                x, y, z = (float(v) for v in self._xyz[r])
                self._feed(fv, fv.stream.feed_gyro(hdr, int(self._boot[r]), x, y, z), now)
            else:
                self._feed(fv, fv.stream.feed_servo(hdr, int(self._boot[r]), self._pwm[r].astype(np.int64)), now)

    def _after_gyro_step(self, fv: FollowedVehicle, code: int, t: float, now: float) -> None:
        """After a gyro step: status event on change, alerts out (what _feed does)."""
        det = fv.detector
        sc = det.status_code
        if sc != fv.status_code:           # events only on change
            fv.status_code = sc
            fv.status = STATUS_BY_CODE[sc]
            self._emit({"type": "status", "t_wall": round(now, 3), "sysid": fv.sysid,
                        "t_s": round(t, 3), "status": fv.status.value,
                        "rotor": int(det.last_row[ROW_ROTOR]) or None,
                        "f_hat": [round(float(x), 4) for x in det.f_hat]})
            self._tell_start_trim(fv, now)
        if code > 0:
            self._new_alerts(fv, now)

    def _tell_start_trim(self, fv: FollowedVehicle, now: float) -> None:
        """Once the first learning has ended: a motor that was weak before the monitor
        started (the baseline learns it as normal) is said once, as a WARNING.  Not read
        on the built-in placeholder model while the vehicle's frame is still being asked
        for (a monitor that joins a hexa in flight would read a hexa through a quad):
        the model the parameters give reads its own trim."""
        if fv.model.placeholder and fv.param_req is not None:
            return      # still the placeholder model while the frame is asked for
        tr = fv.trim.news(fv.detector.start_trim)
        if tr is not None:
            self._operator(fv, "WARNING", start_trim_text(tr), now, {"type": "start_trim", **tr})

    def _new_alerts(self, fv: FollowedVehicle, now: float) -> None:
        alerts = fv.detector.alerts
        while fv.alerts_seen < len(alerts):
            self._queue_alert(fv, alerts[fv.alerts_seen], now)
            fv.alerts_seen += 1
        if len(alerts) > 1000:  # a long flight: keep the list short (we hold our own record)
            del alerts[:500]
            fv.alerts_seen -= 500

    def _route(self, sysid: int) -> None:
        """Which of this sysid's frames the batch scanner may route to the fast path."""
        fv = self.vehicles.get(sysid)
        if fv is None:
            self._route_comp[sysid] = -1
            return
        self._route_comp[sysid] = fv.compid
        src = fv.stream.gyro_source
        if src in GYRO_LAYOUT:
            self._route_gyro[sysid] = _MSG_IDS[src]
            self._route_layout[sysid] = GYRO_LAYOUT[src]
        else:
            self._route_gyro[sysid] = -1

    @staticmethod
    def _uses_clock(fv: FollowedVehicle, mid: int) -> bool:
        """Whether the per-frame path may use the vehicle's clock for message ``mid``: not
        for messages it does not decode, nor for a gyro message below the one in use."""
        if mid in _VIA_PYMAVLINK:
            return True
        if mid not in _DECODERS:
            return False
        name, src = MSG_NAME[mid], fv.stream.gyro_source
        if name in GYRO_PRIORITY and src in GYRO_PRIORITY:
            return GYRO_PRIORITY.index(name) <= GYRO_PRIORITY.index(src)
        return True

    def _frame(self, p: int, mid: int, sysid: int, compid: int, now: float) -> None:
        """One good packet of the batch buffer, at ``p``, by the per-frame path."""
        data = self._buf
        fv = self.vehicles.get(sysid)
        if fv is not None and fv.clock_in_rec and self._uses_clock(fv, mid):
            fv.clock_to_python()
        if mid in _VIA_PYMAVLINK:
            for msg in parse_packets(bytes(_frame_bytes(data, p))):
                msg.t_wall = now
                self.process(msg)
            self._route(sysid)
            return
        name = MSG_NAME.get(mid) or str(mid)
        self.heard.tick(name, now)
        self.heard_total[name] += 1
        if self.sysid is not None and sysid != self.sysid:
            self.ignored[(sysid, compid)] += 1
            return
        fv = self.vehicles.get(sysid)
        if fv is None or compid != fv.compid:
            self.ignored[(sysid, compid)] += 1
            return
        fv.meter.tick(name, now)
        fv.last_heard_wall = now
        decode = _DECODERS.get(mid)
        if decode is not None:
            self._feed(fv, fv.stream.feed_record(name, decode(_payload(data, p)), now), now)
            self._route(sysid)

    @staticmethod
    def _is_vehicle(f: dict) -> bool:
        t, a = int(f.get("type", -1)), int(f.get("autopilot", MAV_AUTOPILOT_INVALID))
        return t in MULTIROTOR_TYPES and is_vehicle_heartbeat(t, a)

    def _follow(self, msg: Message) -> FollowedVehicle:
        model = VehicleModel(self.base_vehicle)
        det = Detector(model.vehicle, self.tuning, keep_history=False)
        autopilot = int(msg.fields.get("autopilot", MAV_AUTOPILOT_INVALID))
        fv = FollowedVehicle(sysid=msg.sysid, compid=msg.compid, mav_type=int(msg.fields.get("type", -1)),
                             detector=det, stream=VehicleStream(msg.sysid, msg.compid),
                             identity=self._identity_for(msg.sysid), first_seen_wall=msg.t_wall, model=model,
                             autopilot=autopilot,
                             param_req=ParamRequests(wanted_params(autopilot)) if self.param_requests else None)
        fv.model_note = model_line(model.vehicle, model.placeholder)
        self.vehicles[msg.sysid] = fv
        self._emit({"type": "vehicle", "t_wall": round(msg.t_wall, 3), "sysid": fv.sysid, "compid": fv.compid,
                    "mav_type": fv.mav_type, "identity": list(fv.identity),
                    "model": {**describe(model.vehicle), "detail": model.detail}})
        return fv

    # -------------------------------------------------------- vehicle model
    def _request_params(self, fv: FollowedVehicle, now: float) -> None:
        """PARAM_REQUEST_READ for the vehicle parameters not heard yet (paced, a few tries each)."""
        if fv.param_req is None:
            return
        for name in fv.param_req.due(fv.stream.params, now):
            self._send(fv.identity, "PARAM_REQUEST_READ", target_system=fv.sysid, target_component=fv.compid,
                       param_id=name, param_index=-1)
        if fv.param_req.done(fv.stream.params):
            fv.param_req = None

    def _check_model(self, fv: FollowedVehicle, now: float) -> None:
        """A new vehicle model from the parameters: applied while disarmed, else announced for the next disarm."""
        found = follow_model(fv.model, fv.stream, fv.detector, self.tuning, now)
        if found is None:
            return
        ch, what, det = found
        v = ch.vehicle
        if ch.applied and not ch.same:
            fv.detector = det
            fv.alerts_seen = 0
            fv.status_code = -1
            fv.trim.new_detector()
        if ch.applied:
            fv.model_note = model_line(v, False) + (" (applied in flight: joined an armed vehicle)"
                                                    if ch.in_flight else "")
        else:
            fv.model_note = model_line(fv.detector.vehicle, False, pending=f"{v.frame}, {v.n_motors} motors")
        self._emit({"type": "vehicle_model", "t_wall": round(now, 3), "sysid": fv.sysid, "applied": ch.applied,
                    "in_flight": ch.in_flight, "rebuilt": ch.applied and not ch.same, **describe(v),
                    "detail": ch.detail, "text": fv.model_note})

    # -------------------------------------------------------------- alerts
    def _queue_alert(self, fv: FollowedVehicle, alert: Alert, now: float) -> None:
        fv.alerts_dropped += self.alerts.put(fv.sysid, alert)
        self._flush_alerts(now)
        ev = {"type": "alert", "t_wall": round(now, 3), "sysid": fv.sysid, **alert.to_json(),
              "sent": bool(fv.alerts_sent and fv.alerts_sent[-1][1] is alert)}
        self._emit(ev)

    def _flush_alerts(self, now: float) -> None:
        def send(sysid, alert):
            fv = self.vehicles[sysid]
            self._send(fv.identity, "STATUSTEXT", severity=SEVERITY[alert.severity],
                       text=alert.text[:50], id=0, chunk_seq=0)
            fv.alerts_sent.append((now, alert))
            return True

        self.alerts.flush(now, send)

    # ------------------------------------------------------------ periodic
    def tick(self, now: float | None = None) -> None:
        """Periodic output: HEARTBEAT, NAMED_VALUE_FLOAT, waiting alerts, rate requests."""
        now = self.clock() if now is None else now
        if now >= self._next_hb:
            for ident in self.identities():
                self._send(ident, "HEARTBEAT", type=MAV_TYPE_ONBOARD_CONTROLLER, autopilot=MAV_AUTOPILOT_INVALID,
                           base_mode=0, custom_mode=0, system_status=MAV_STATE_ACTIVE, mavlink_version=3)
            self._next_hb = max(self._next_hb + 1.0 / self.heartbeat_hz, now)
        self._flush_alerts(now)
        if self.values_hz > 0 and now >= self._next_values:
            self._next_values = max(self._next_values + 1.0 / self.values_hz, now)
            self._publish_values(now)
        for fv in self.vehicles.values():
            self._check_blind(fv, now)
            if self.request_rates_hz is not None:
                self._request_rates(fv, now)
            self._request_params(fv, now)
            self._check_model(fv, now)
            self._tell_start_trim(fv, now)

    def blind_reason(self, fv: FollowedVehicle, now: float) -> tuple[str | None, str | None]:
        """(kind, why) the detector cannot see this vehicle now (:func:`~mavfdi.live_policy.assess`)."""
        tn = self.tuning
        return assess(now, fv.first_seen_wall, fv.last_heard_wall, fv.stream.gyro_source, fv.meter.rates(now),
                      tn.min_gyro_hz, tn.min_servo_hz, blind=fv.watch.kind == "slow")

    def blind_hint(self, fv: FollowedVehicle) -> str:
        """How to give the detector its rates (the console and the event, not the link)."""
        if self.request_rates_hz is None:
            ask = "let mavfdi ask for them: mavfdi monitor --request-rates 50"
        else:
            ask = (f"check why the vehicle does not follow the SET_MESSAGE_INTERVAL for "
                   f"{self.request_rates_hz:g} Hz that mavfdi sends")
        return blind_fix(fv.autopilot, self.tuning.min_gyro_hz, self.tuning.min_servo_hz, ask)

    def _check_blind(self, fv: FollowedVehicle, now: float) -> None:
        """Say once per change when detection is impossible: too slow (a WARNING, on the link
        too), or nothing heard from the vehicle (to the operator only)."""
        kind, why = self.blind_reason(fv, now)
        old = fv.watch.update(kind, why, now)
        if old is False:
            return
        tn = self.tuning
        if kind == "slow":
            text = blind_text(why, tn.min_gyro_hz, tn.min_servo_hz)
            self._operator(fv, "WARNING", text, now, {"type": "blind", "blind": why, "fix": self.blind_hint(fv),
                                                       "need_hz": {"gyro": tn.min_gyro_hz, "servo": tn.min_servo_hz}})
        elif kind == "silent":
            self._operator(fv, "WARNING", f"FDI: {why} from the vehicle: link lost or vehicle silent", now,
                           {"type": "silent", "blind": why}, link=False)
        elif old == "silent":
            self._operator(fv, "NOTICE", "FDI: the vehicle is heard again", now, {"type": "silent", "blind": None},
                           link=False)
        else:
            self._operator(fv, "NOTICE", "FDI: watching again", now, {"type": "blind", "blind": None})

    def _operator(self, fv: FollowedVehicle, severity: str, text: str, now: float, event: dict,
                  link: bool = True) -> None:
        """A monitor message for the operator: an event for the console / JSON lines and,
        with ``link``, a STATUSTEXT on the link (rate-limited like alerts)."""
        if link:
            alert = Alert(fv.detector.last.t_s if fv.detector.last is not None else 0.0, severity, text,
                          fv.shown_status() or "waiting", 0, None)
            self._queue_alert(fv, alert, now)
        self._emit({"t_wall": round(now, 3), "sysid": fv.sysid, "text": text, "severity": severity, **event})

    def _publish_values(self, now: float) -> None:
        boot_ms = int((now - self.t_start) * 1000) & 0xFFFFFFFF
        for fv in self.vehicles.values():
            last = fv.detector.last
            if last is None or fv.last_gyro_wall is None or now - fv.last_gyro_wall > FRESH_S \
                    or fv.blind is not None:
                continue                    # never an f-hat that looks healthy while blind
            for i, f in enumerate(last.f_hat):
                self._send(fv.identity, "NAMED_VALUE_FLOAT", time_boot_ms=boot_ms, name=f"FDI_F{i + 1}",
                           value=float(f))
            self._emit({"type": "values", "t_wall": round(now, 3), "sysid": fv.sysid, "t_s": round(last.t_s, 3),
                        "status": last.status.value, "rotor": last.rotor or None,
                        "f_hat": [round(float(x), 4) for x in last.f_hat]})

    def wanted_messages(self, fv: FollowedVehicle) -> list[str]:
        """Gyro and servo messages to ask for (:func:`~mavfdi.live_policy.wanted_messages`)."""
        return fv.rates.wanted(fv.stream.gyro_source)

    def _request_rates(self, fv: FollowedVehicle, now: float) -> None:
        hz = float(self.request_rates_hz)
        seen = self.foreign.recent(fv.sysid, now)
        todo, news = fv.rates.due(fv.stream.gyro_source, fv.meter.rates(now), hz, now, keep_up=seen is not None)
        silent = fv.watch.kind == "silent" or self.blind_reason(fv, now)[0] == "silent"
        for n in news:
            if n.kind == "still_low":
                self._emit({"type": "rates_low", "t_wall": round(now, 3), "sysid": fv.sysid, "message": n.message,
                            "hz": round(n.rate_hz, 1), "attempts": n.attempts, "severity": "NOTICE",
                            "text": f"FDI: the vehicle still sends {n.message} at {n.rate_hz:.0f} Hz after "
                                    f"{n.attempts} requests for {hz:g} Hz"})
                continue
            kind, text, on_link = fell_text(n, seen, silent)
            if kind == "silent":
                continue                      # the blind check says it (once, to the operator only)
            ev = {"type": kind, "message": n.message, "hz": round(n.rate_hz, 1)}
            if seen is not None:
                ev["by"] = {"sysid": seen.sysid, "compid": seen.compid, "request": seen.what}
                ev["hint"] = ("MAVProxy: set streamrate -1; Mission Planner / QGroundControl: raise the "
                              "telemetry rates, or leave them to mavfdi")
            self._operator(fv, "WARNING" if on_link else "NOTICE", text, now, ev, link=on_link)
        if silent or not todo:
            return                            # a silent vehicle is not asked: it would not answer
        fv.rates.sent(todo, now, keep_up=seen is not None)
        for m in todo:
            self._send(fv.identity, "COMMAND_LONG", target_system=fv.sysid, target_component=fv.compid,
                       **interval_command(m, hz, fv.rates.requests[m] - 1))
            self._emit({"type": "request", "t_wall": round(now, 3), "sysid": fv.sysid, "message": m,
                        "hz": hz, "attempt": fv.rates.requests[m]})

    # ----------------------------------------------------------------- run
    def poll(self, timeout_s: float = 0.05) -> int:
        """Receive and process messages for up to ``timeout_s``, then do the periodic output.

        Returns the number of messages processed.  Bounded: at most 2000
        messages per call, so periodic output keeps its rate under a flood.
        """
        n = 0
        deadline = time.monotonic() + max(0.0, timeout_s)
        raw = getattr(self.link, "raw_datagrams", False)
        next_tick = time.monotonic() + TICK_S
        while n < 2000:
            remaining = deadline - time.monotonic()
            if raw:
                if self._batching and remaining > 0:
                    # Woken per datagram, a monitor at 800 messages/s spends most of its CPU
                    # waking up: after a batch, let the next datagrams gather for BATCH_S
                    # and handle them in one pass (at most BATCH_S of latency).  The socket
                    # was just drained, so it is not read again before the wait.
                    self._batching = False
                    wait = BATCH_S if any(fv.hurry for fv in self.vehicles.values()) else self._settled_s
                    time.sleep(min(wait, remaining))
                k = self.link.recv_batch(self._buf, self._ends, BATCH_DATAGRAMS)   # what is queued
                if k == 0:
                    self.link.wait_readable(max(0.0, min(remaining, 0.02)))   # wait for the next
                    k = self.link.recv_batch(self._buf, self._ends, BATCH_DATAGRAMS)
                got = k > 0
                if got:
                    self._batching = self.link.drained     # else read on at once (a flood)
                    n += self.process_batch(k)
            else:
                msg = self.link.recv(max(0.0, min(remaining, 0.02)))
                got = msg is not None
                if got:
                    self.process(msg)
                    n += 1
            if not got or time.monotonic() >= next_tick:
                next_tick = time.monotonic() + TICK_S
                self.tick()
            if remaining <= 0:
                break
        self.tick()
        return n

    def stop(self) -> None:
        """Ask :meth:`run` to return (safe from a signal handler)."""
        self._stopped = True

    def run(self, duration_s: float | None = None, stop: Callable[[], bool] | None = None,
            on_poll: Callable[["LiveMonitor"], None] | None = None) -> dict:
        """Poll until ``duration_s`` (wall clock) passes, ``stop()`` is true or
        :meth:`stop` is called.  KeyboardInterrupt ends it too.  Returns :meth:`summary`."""
        t_end = None if duration_s is None else time.monotonic() + duration_s
        try:
            while not self._stopped and not (stop is not None and stop()):
                if t_end is not None and time.monotonic() >= t_end:
                    break
                timeout = 0.05 if t_end is None else max(0.0, min(0.05, t_end - time.monotonic()))
                self.poll(timeout)
                if on_poll is not None:
                    on_poll(self)
        except KeyboardInterrupt:
            pass
        return self.summary()

    def summary(self) -> dict:
        now = self.clock()
        for fv in self.vehicles.values():
            fv.clock_to_python()
        return {
            "duration_s": round(now - self.t_start, 3),
            "vehicles": [fv.summary(now) for _, fv in sorted(self.vehicles.items())],
            "heard": dict(sorted(self.heard_total.items())),
            "heard_rates_hz": {k: round(v, 1) for k, v in sorted(self.heard.rates(now).items())},
            "ignored": {f"{s}/{c}": n for (s, c), n in sorted(self.ignored.items())},
            "sent": dict(sorted(self.sent.items())),
            "rejected_signature": getattr(self.link, "rejected", 0),
            "bad_packets": getattr(self.link, "bad", 0),
            "alerts": [{"t_wall": round(t, 3), "sysid": fv.sysid, **a.to_json()}
                       for fv in self.vehicles.values() for t, a in fv.alerts_sent],
        }


def load_signing_key(path) -> bytes:
    """The 32-byte MAVLink 2 signing key from a file.

    A file of exactly 32 bytes is the raw key (e.g. ``head -c 32 /dev/urandom``).
    Anything else is a passphrase: the file's text, surrounding whitespace
    stripped, hashed with SHA-256, exactly as MAVProxy's ``signing setup
    PASSPHRASE`` derives its key.  Raises :class:`~mavfdi.errors.MavfdiError`.
    """
    import hashlib
    from pathlib import Path

    from .errors import MavfdiError

    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise MavfdiError(f"signing key file {p} does not exist") from None
    except IsADirectoryError:
        raise MavfdiError(f"signing key file {p} is a directory") from None
    except OSError as exc:
        raise MavfdiError(f"cannot read signing key file {p}: {exc.strerror or exc}") from None
    if len(data) == 32:
        return data
    try:
        phrase = data.decode("utf-8").strip()
    except UnicodeDecodeError:
        raise MavfdiError(f"signing key file {p}: {len(data)} bytes is neither a 32-byte key "
                          "nor a UTF-8 passphrase") from None
    if not phrase:
        raise MavfdiError(f"signing key file {p} is empty")
    return hashlib.sha256(phrase.encode("utf-8")).digest()
