"""The vehicle's boot clock mapped onto one monotonic time line per vehicle component.

Pure (numpy only).  Two forms of the same rules:

* :class:`BootClock` takes one record at a time (the live path, and the
  reference the tests hold the other form to);
* :func:`assemble` applies them to whole arrays of a log's records, one clock
  epoch (the stretch between two resets) after the other.

A test (``tests/test_mavlink_clock.py``) checks that both give identical times,
drops and resets, record by record, on clean, rebooting and fuzzed logs.

Input times are the vehicle's boot clock (message fields, microseconds);
``hdr_s`` is the record's reception time (tlog header / wall clock) relative to
the log's first record and is used only to anchor each clock epoch and to judge
the servo stream's uint32 wrap.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..samples import ClockReset

RESET_BACK_US = 500_000  # a clock going back more than this is a reset (reboot)
RESET_GAP_S = 1.0  # gap inserted after a reset: > 0.5 s, so downstream sees stale data
SERVO_WAIT_S = 2.0  # servo waits this long (header time) for a gyro clock reference
SERVO_AHEAD_US = 1_000_000  # servo may not run ahead of the gyro clock by more than this
_U32 = 1 << 32
_U31 = 1 << 31
#: Boot times at or beyond this (about 285 years in us) are a corrupt field; the
#: array form then computes with Python ints, as :class:`BootClock` does, so that
#: nothing overflows int64 or loses precision as a float.
_EXACT_LIMIT = 1 << 53


def reset_reason(back_us: int) -> str:
    return f"vehicle clock went back {back_us / 1e6:.3f} s (reboot or reset)"


class BootClock:
    """One monotonic output clock for one vehicle component, fed one record at a time.

    Output time of a sample = ``anchor_out + (boot_us - anchor_boot_us) / 1e6``
    within an epoch.  The first epoch is anchored at the header time of its
    first sample; a reset (any stream going back more than 0.5 s: a reboot, a
    restarted time_boot_ms) starts a new epoch anchored at
    ``max(header time, last output + 1 s)``, emits a :class:`ClockReset`, and so
    keeps output times increasing with a gap longer than the stale limit.

    Within a stream (gyro, servo) a sample at or before the previous one is an
    out-of-order or duplicated record and is dropped (counted).

    SERVO_OUTPUT_RAW.time_usec is uint32 (wraps every 71.6 min).  It is unwrapped
    against the latest gyro time (same boot clock): ``k = round((gyro - raw) /
    2^32)``.  A servo sample before the epoch's first gyro sample waits (is
    dropped) for up to 2 s of header time; after that the servo stream carries
    the clock alone and unwraps against itself.  A servo time more than 1 s
    ahead of the gyro clock (allowing for header time elapsed) is dropped.
    """

    def __init__(self, servo_wraps: bool = True) -> None:
        self.servo_wraps = servo_wraps
        self.skipped: Counter = Counter()
        self.last_out: float | None = None
        self.n_resets = 0
        self._pending_reason: str | None = None
        self._pending_back = 0
        self._new_epoch_state()

    def _new_epoch_state(self) -> None:
        self.anchor_boot: int | None = None
        self.anchor_out: float = 0.0
        self.boot_max: int | None = None
        self.last_gyro: int | None = None
        self.last_servo: int | None = None
        self.gyro_ref: int | None = None
        self.gyro_ref_hdr: float = 0.0
        self.servo_first_hdr: float | None = None
        self.servo_alone = False
        self.servo_k = 0
        self.servo_last_raw: int | None = None

    def _reset(self, boot_us: int) -> None:
        self._pending_back = self.boot_max - boot_us
        self._pending_reason = reset_reason(self._pending_back)
        self.n_resets += 1
        self._new_epoch_state()

    def _place(self, hdr_s: float, boot_us: int, stream: str, out: list) -> float | None:
        """Common part: reset check, anchoring, per-stream order, output time."""
        if self.boot_max is not None and boot_us < self.boot_max - RESET_BACK_US:
            self._reset(boot_us)
        if self.anchor_boot is None:
            if self.last_out is None:
                self.anchor_out = hdr_s
            else:
                self.anchor_out = max(hdr_s, self.last_out + RESET_GAP_S)
            self.anchor_boot = boot_us
            self.boot_max = boot_us
            if self._pending_reason is not None:
                out.append(ClockReset(self.anchor_out, self._pending_reason))
                self._pending_reason = None
        last = self.last_gyro if stream == "gyro" else self.last_servo
        if last is not None and boot_us <= last:
            self.skipped["out_of_order"] += 1
            return None
        if stream == "gyro":
            self.last_gyro = boot_us
            self.gyro_ref = boot_us
            self.gyro_ref_hdr = hdr_s
        else:
            self.last_servo = boot_us
        if boot_us > self.boot_max:
            self.boot_max = boot_us
        t = self.anchor_out + (boot_us - self.anchor_boot) / 1e6
        if self.last_out is None or t > self.last_out:
            self.last_out = t
        return t

    def gyro(self, hdr_s: float, boot_us: int, out: list) -> float | None:
        """Output time of a gyro sample, or None if dropped; a :class:`ClockReset` may go to ``out``."""
        return self._place(hdr_s, boot_us, "gyro", out)

    def servo(self, hdr_s: float, raw_us: int, out: list) -> float | None:
        """Output time of a servo sample (``raw_us``: time_usec as sent), or None if dropped."""
        if not self.servo_wraps:
            return self._place(hdr_s, raw_us, "servo", out)
        if self.gyro_ref is not None:
            k = (self.gyro_ref - raw_us + _U31) // _U32
            value = raw_us + k * _U32
            if value - self.gyro_ref > (hdr_s - self.gyro_ref_hdr) * 1e6 + SERVO_AHEAD_US:
                self.skipped["servo_ahead_of_gyro"] += 1
                return None
            if self.boot_max is not None and value < self.boot_max - RESET_BACK_US:
                self._reset(value)  # the servo saw the reboot first: wait for the gyro
            else:
                return self._place(hdr_s, value, "servo", out)
        if not self.servo_alone:
            if self.servo_first_hdr is None:
                self.servo_first_hdr = hdr_s
            if hdr_s - self.servo_first_hdr <= SERVO_WAIT_S:
                self.skipped["servo_waiting_for_gyro_clock"] += 1
                return None
            self.servo_alone = True
        if self.servo_last_raw is not None and raw_us < self.servo_last_raw - _U31:
            self.servo_k += 1
        self.servo_last_raw = raw_us
        return self._place(hdr_s, raw_us + self.servo_k * _U32, "servo", out)

    def event_time(self, hdr_s: float) -> float:
        """Time for an untimed message (HEARTBEAT, PARAM_VALUE): the latest output time."""
        return hdr_s if self.last_out is None else self.last_out

    def to_record(self, rec: np.ndarray) -> bool:
        """Copy this clock's state into a :data:`CLOCK_DTYPE` record; False (nothing
        copied) when a state time is too large for the compiled form."""
        for v in [getattr(self, a) for a in _STATE_INTS] + [self._pending_back]:
            if v is not None and not -_SAFE < v < _SAFE:
                return False
        r = rec[0]
        r["servo_wraps"] = self.servo_wraps
        for flag, a in (("has_last_out", "last_out"), ("has_anchor", "anchor_boot"), ("has_bmax", "boot_max"),
                        ("has_lg", "last_gyro"), ("has_ls", "last_servo"), ("has_gref", "gyro_ref"),
                        ("has_sfh", "servo_first_hdr"), ("has_slr", "servo_last_raw")):
            v = getattr(self, a)
            r[flag] = v is not None
            r[a] = 0 if v is None else v
        r["anchor_out"] = self.anchor_out
        r["gyro_ref_hdr"] = self.gyro_ref_hdr
        r["servo_alone"] = self.servo_alone
        r["servo_k"] = self.servo_k
        r["n_resets"] = self.n_resets
        r["pending"] = self._pending_reason is not None
        r["pending_back"] = self._pending_back
        for f, k in CLOCK_COUNTERS:
            r[f] = self.skipped.get(k, 0)
        return True

    def from_record(self, rec: np.ndarray) -> None:
        """Take the state back from a record :meth:`to_record` filled (and the compiled steps ran on)."""
        r = rec[0]
        for flag, a in (("has_last_out", "last_out"), ("has_sfh", "servo_first_hdr")):
            setattr(self, a, float(r[a]) if r[flag] else None)
        for flag, a in (("has_anchor", "anchor_boot"), ("has_bmax", "boot_max"), ("has_lg", "last_gyro"),
                        ("has_ls", "last_servo"), ("has_gref", "gyro_ref"), ("has_slr", "servo_last_raw")):
            setattr(self, a, int(r[a]) if r[flag] else None)
        self.anchor_out = float(r["anchor_out"])
        self.gyro_ref_hdr = float(r["gyro_ref_hdr"])
        self.servo_alone = bool(r["servo_alone"])
        self.servo_k = int(r["servo_k"])
        self.n_resets = int(r["n_resets"])
        self._pending_back = int(r["pending_back"])
        self._pending_reason = reset_reason(self._pending_back) if r["pending"] else None
        for f, k in CLOCK_COUNTERS:
            if int(r[f]):
                self.skipped[k] = int(r[f])


# ============================================================== the array form
@dataclass
class ClockTrace:
    """What :func:`assemble` makes of a log's records.

    ``gyro_keep`` / ``servo_keep`` (bool, one per input row) mark the samples
    kept; ``gyro_t`` / ``servo_t`` are their output times, s.  ``resets`` holds
    each emitted :class:`ClockReset` with the ``ofs`` of the record that emitted
    it.  ``out_ofs`` / ``last_out`` give the output clock's latest time after
    each kept sample, in record order (for timing events between samples).
    """

    gyro_keep: np.ndarray
    gyro_t: np.ndarray
    servo_keep: np.ndarray
    servo_t: np.ndarray
    resets: list
    out_ofs: np.ndarray
    last_out: np.ndarray
    skipped: Counter
    n_resets: int

    def last_out_before(self, ofs: int) -> float | None:
        """The output clock's latest time before the record at ``ofs`` (None: no sample yet)."""
        j = int(np.searchsorted(self.out_ofs, ofs)) - 1
        return None if j < 0 else float(self.last_out[j])


def _prev_max(x: np.ndarray, low) -> np.ndarray:
    """``out[i] = max(x[:i])`` (``low`` for i = 0)."""
    out = np.empty_like(x)
    if len(x):
        out[0] = low
        out[1:] = np.maximum.accumulate(x)[:-1]
    return out


def _bool(x) -> np.ndarray:
    return np.asarray(x, dtype=bool)


@dataclass
class _Epoch:
    end: int                 # index (window-local) of the record that resets the clock, or the window size
    placed: np.ndarray       # records that reach the clock (not waiting, not ahead)
    value: np.ndarray        # their boot time (servo: unwrapped)
    accepted: np.ndarray     # placed and in order within their stream
    counts: tuple            # (out_of_order, servo_ahead_of_gyro, servo_waiting_for_gyro_clock)
    back_us: int | None      # how far the clock went back at ``end``
    forced_next: int | None  # the value the next epoch starts with (a servo carrying the clock alone)


def _first(mask: np.ndarray) -> int:
    """Index of the first True, len(mask) if none."""
    i = int(np.argmax(mask))
    return i if mask[i] else len(mask)


def _epoch(is_s: np.ndarray, hdr: np.ndarray, val: np.ndarray, forced, wraps: bool) -> _Epoch:
    """One clock epoch from the first record of the arrays, up to the first reset.

    ``forced`` is None for a fresh epoch; otherwise record 0 is a servo sample that
    reset the clock while the servo carried it alone, placed with boot time
    ``forced`` (as :meth:`BootClock.servo` does).  Every quantity below at record i
    depends on records 0..i only, so a window of the log gives exact results for
    the records before its first reset.
    """
    n = len(val)
    j = np.arange(n)
    is_g = ~is_s
    g0 = _first(is_g)  # the epoch's first gyro record: it is kept and starts the gyro reference
    low = val.min() - 1 if forced is None else min(val.min(), forced) - 1
    # gyro: the latest gyro reference is the running maximum (kept samples strictly increase)
    gmax_prev = _prev_max(np.where(is_g, val, low), low)
    g_acc = is_g & ((j == g0) | _bool(val > gmax_prev))
    value = val.copy()
    placed = is_g.copy()
    rules = is_s.copy()  # servo records still to place by the servo rules
    if forced is not None:
        value[0] = forced
        placed[0] = True
        rules[0] = False
    ahead_i = waiting_i = alone_i = j[:0]
    if not wraps:
        placed |= rules
    else:
        withg = rules & (j > g0)
        if withg.any():  # unwrapped against the latest gyro time; dropped when too far ahead
            last_acc = np.maximum.accumulate(np.where(g_acc, j, -1))
            i = j[withg]
            ri = last_acc[i - 1]
            ref = gmax_prev[i]
            raw = val[i]
            v = raw + ((ref - raw + _U31) // _U32) * _U32
            ah = _bool((v - ref) > (hdr[i] - hdr[ri]) * 1e6 + SERVO_AHEAD_US)
            value[i] = v
            placed[i] = ~ah
            ahead_i = i[ah]
        pre = rules & (j < g0)
        if pre.any():  # before the epoch's first gyro: wait 2 s, then carry the clock alone
            i = j[pre]
            a0 = _first((hdr[i] - hdr[i[0]]) > SERVO_WAIT_S)
            waiting_i, alone_i = i[:a0], i[a0:]
            if len(alone_i):
                raw = val[alone_i]
                inc = np.zeros(len(alone_i), np.int64)
                inc[1:] = _bool(raw[1:] < raw[:-1] - _U31)
                value[alone_i] = raw + np.cumsum(inc) * _U32
                placed[alone_i] = True
    # the first placed record more than 0.5 s behind everything placed before it resets the clock
    # (before the first placed record bm_prev is below every value: no reset there)
    low2 = min(value.min(), low) - 1
    bm_prev = _prev_max(np.where(placed, value, low2), low2)
    reset = placed & _bool(value < bm_prev - RESET_BACK_US)
    end = _first(reset)
    # servo order within the epoch (the forced record counts)
    ps = (placed & is_s)[:end]
    vs = value[:end]
    smax_prev = _prev_max(np.where(ps, vs, low2), low2)
    s_acc = ps & ((j[:end] == _first(ps)) | _bool(vs > smax_prev))
    g_acc = g_acc[:end]
    accepted = g_acc | s_acc
    counts = (int(np.count_nonzero(is_g[:end]) - np.count_nonzero(g_acc) + np.count_nonzero(ps)
                  - np.count_nonzero(s_acc)),
              int(np.count_nonzero(ahead_i < end)), int(np.count_nonzero(waiting_i < end)))
    back = forced_next = None
    if end < n:
        back = bm_prev[end] - value[end]
        forced_next = value[end] if alone_i.size and np.any(alone_i == end) else None
    return _Epoch(end, placed[:end], vs, accepted, counts, back, forced_next)


def assemble(g_ofs, g_hdr, g_boot, s_ofs, s_hdr, s_raw, *, servo_wraps: bool = True) -> ClockTrace:
    """:class:`BootClock` applied to a log's gyro and servo records as arrays.

    Inputs, one row per record: ``*_ofs`` the record's position in the file
    (int, gives the order), ``*_hdr`` its reception time (s, relative to the
    log's first record), ``g_boot`` the gyro boot time (us) and ``s_raw`` the
    servo time_usec as sent.  The log is cut into clock epochs: each epoch is
    computed with array operations over a window of records that holds its
    end.  The first window is the whole log (a clean log is one pass); after
    an epoch the next window is four times its length (at least 32 records)
    and grows x4 until it holds the next reset.  So a log with a reboot costs
    about two passes, and a clock that resets every few records (two
    autopilots on one sysid/compid) computes small windows, though at some
    50 us of numpy overhead per epoch.  Identical results to feeding the
    records one by one, in file order, to a :class:`BootClock`.
    """
    ng = len(g_ofs)
    ofs = np.concatenate((np.asarray(g_ofs, np.int64), np.asarray(s_ofs, np.int64)))
    order = np.argsort(ofs, kind="stable")
    ofs = ofs[order]
    is_s = order >= ng
    hdr = np.concatenate((np.asarray(g_hdr, np.float64), np.asarray(s_hdr, np.float64)))[order]
    val = np.concatenate((np.asarray(g_boot, np.int64), np.asarray(s_raw, np.int64)))[order]
    n = len(val)
    if n and (val.min() <= -_EXACT_LIMIT or val.max() >= _EXACT_LIMIT):
        val = np.array(val.tolist(), dtype=object)
    t = np.zeros(n)
    kept = np.zeros(n, bool)
    skipped: Counter = Counter()
    resets: list = []
    last_out: float | None = None
    pending: str | None = None
    n_resets = 0
    e, forced = 0, None
    w = max(n, 1)
    while e < n:
        while True:
            stop = min(n, e + w)
            ep = _epoch(is_s[e:stop], hdr[e:stop], val[e:stop], forced, servo_wraps)
            if ep.end < stop - e or stop == n:
                break
            w *= 4
        if ep.placed.any():
            a = int(np.argmax(ep.placed))
            h = float(hdr[e + a])
            anchor_out = h if last_out is None else max(h, last_out + RESET_GAP_S)
            if pending is not None:
                resets.append((int(ofs[e + a]), ClockReset(anchor_out, pending)))
                pending = None
            idx = np.nonzero(ep.accepted)[0]
            ts = anchor_out + np.asarray((ep.value[idx] - ep.value[a]) / 1e6, dtype=np.float64)
            t[e + idx] = ts
            kept[e + idx] = True
            if len(ts):
                m = float(ts.max())
                last_out = m if last_out is None or m > last_out else last_out
        for key, c in zip(("out_of_order", "servo_ahead_of_gyro", "servo_waiting_for_gyro_clock"), ep.counts):
            if c:
                skipped[key] += c
        if ep.back_us is not None:
            n_resets += 1
            pending = reset_reason(ep.back_us)
        e, forced = e + ep.end, ep.forced_next
        w = max(32, 4 * ep.end)
    inv = np.empty(n, np.int64)
    inv[order] = np.arange(n)
    g_keep, s_keep = kept[inv[:ng]], kept[inv[ng:]]
    out_ofs = ofs[kept]
    lo = np.maximum.accumulate(t[kept]) if kept.any() else np.zeros(0)
    return ClockTrace(gyro_keep=g_keep, gyro_t=t[inv[:ng]][g_keep], servo_keep=s_keep,
                      servo_t=t[inv[ng:]][s_keep], resets=resets, out_ofs=out_ofs, last_out=lo,
                      skipped=skipped, n_resets=n_resets)


# ============================================================ the compiled form
# The live monitor's fast path runs the same rules as :class:`BootClock` in compiled
# code, over a record holding the same state (:meth:`BootClock.to_record` /
# :meth:`BootClock.from_record` move it between the two).  Python ints never overflow;
# int64 does, and a float converts exactly only below 2**53: the compiled step
# therefore declines (returns CLK_DECLINE, state untouched) any record whose times
# reach 2**53 us (285 years, a corrupt field), and the caller takes BootClock's path
# for it.  ``tests/test_mavlink_clock.py`` holds the two forms to each other record
# by record.
from ..jit import record_dtype  # noqa: E402
from .framing import _njit  # noqa: E402

CLOCK_DTYPE = record_dtype([
    ("servo_wraps", np.bool_), ("has_last_out", np.bool_), ("last_out", np.float64),
    ("n_resets", np.int64), ("pending", np.bool_), ("pending_back", np.int64),
    ("has_anchor", np.bool_), ("anchor_boot", np.int64), ("anchor_out", np.float64),
    ("has_bmax", np.bool_), ("boot_max", np.int64),
    ("has_lg", np.bool_), ("last_gyro", np.int64), ("has_ls", np.bool_), ("last_servo", np.int64),
    ("has_gref", np.bool_), ("gyro_ref", np.int64), ("gyro_ref_hdr", np.float64),
    ("has_sfh", np.bool_), ("servo_first_hdr", np.float64), ("servo_alone", np.bool_), ("servo_k", np.int64),
    ("has_slr", np.bool_), ("servo_last_raw", np.int64),
    ("n_out_of_order", np.int64), ("n_servo_ahead", np.int64), ("n_servo_waiting", np.int64),
    ("n_non_finite", np.int64), ("reset_t", np.float64), ("reset_back", np.int64),
])
#: the record's counters and their BootClock.skipped keys
CLOCK_COUNTERS = (("n_out_of_order", "out_of_order"), ("n_servo_ahead", "servo_ahead_of_gyro"),
                  ("n_servo_waiting", "servo_waiting_for_gyro_clock"), ("n_non_finite", "non_finite_gyro"))
CLK_DECLINE, CLK_DROPPED, CLK_PLACED = -2, -1, 0
_SAFE = 1 << 53
_STATE_INTS = ("anchor_boot", "boot_max", "last_gyro", "last_servo", "gyro_ref", "servo_last_raw")




@_njit(cache=True)
def _clk_new_epoch(c):  # pragma: no cover - compiled
    c.has_anchor = False
    c.anchor_out = 0.0
    c.has_bmax = False
    c.has_lg = False
    c.has_ls = False
    c.has_gref = False
    c.gyro_ref_hdr = 0.0
    c.has_sfh = False
    c.servo_alone = False
    c.servo_k = 0
    c.has_slr = False


@_njit(cache=True)
def _clk_reset(c, boot_us):  # pragma: no cover - compiled
    c.pending = True
    c.pending_back = c.boot_max - boot_us
    c.n_resets += 1
    _clk_new_epoch(c)


@_njit(cache=True)
def _clk_place(c, hdr_s, boot_us, gyro):  # pragma: no cover - compiled
    """BootClock._place: (CLK_DROPPED or CLK_PLACED, t, emitted: a ClockReset was
    emitted, at ``c.reset_t``, before this record)."""
    emitted = False
    if c.has_bmax and boot_us < c.boot_max - RESET_BACK_US:
        _clk_reset(c, boot_us)
    if not c.has_anchor:
        if not c.has_last_out:
            c.anchor_out = hdr_s
        else:
            c.anchor_out = max(hdr_s, c.last_out + RESET_GAP_S)
        c.has_anchor = True
        c.anchor_boot = boot_us
        c.has_bmax = True
        c.boot_max = boot_us
        if c.pending:
            c.reset_t = c.anchor_out
            c.reset_back = c.pending_back
            c.pending = False
            emitted = True
    has_last = c.has_lg if gyro else c.has_ls
    last = c.last_gyro if gyro else c.last_servo
    if has_last and boot_us <= last:
        c.n_out_of_order += 1
        return CLK_DROPPED, -1.0, emitted
    if gyro:
        c.has_lg = True
        c.last_gyro = boot_us
        c.has_gref = True
        c.gyro_ref = boot_us
        c.gyro_ref_hdr = hdr_s
    else:
        c.has_ls = True
        c.last_servo = boot_us
    if boot_us > c.boot_max:
        c.boot_max = boot_us
    t = c.anchor_out + (boot_us - c.anchor_boot) / 1e6
    if not c.has_last_out or t > c.last_out:
        c.has_last_out = True
        c.last_out = t
    return CLK_PLACED, t, emitted


@_njit(cache=True)
def clock_gyro(c, hdr_s, boot_us):  # pragma: no cover - compiled
    """BootClock.gyro on a record: (status, t, emitted); status CLK_DECLINE leaves the state as it was."""
    if not -_SAFE < boot_us < _SAFE:
        return CLK_DECLINE, -1.0, False
    return _clk_place(c, hdr_s, boot_us, True)


@_njit(cache=True)
def clock_servo(c, hdr_s, raw_us):  # pragma: no cover - compiled
    """BootClock.servo on a record (see :func:`clock_gyro`)."""
    if not -_SAFE < raw_us < _SAFE:
        return CLK_DECLINE, -1.0, False
    if not c.servo_wraps:
        return _clk_place(c, hdr_s, raw_us, False)
    if c.has_gref:
        k = (c.gyro_ref - raw_us + _U31) // _U32
        value = raw_us + k * _U32
        if not -_SAFE < value < _SAFE:
            return CLK_DECLINE, -1.0, False
        if value - c.gyro_ref > (hdr_s - c.gyro_ref_hdr) * 1e6 + SERVO_AHEAD_US:
            c.n_servo_ahead += 1
            return CLK_DROPPED, -1.0, False
        if c.has_bmax and value < c.boot_max - RESET_BACK_US:
            _clk_reset(c, value)  # the servo saw the reboot first: wait for the gyro
        else:
            return _clk_place(c, hdr_s, value, False)
    if not c.servo_alone:
        if not c.has_sfh:
            c.has_sfh = True
            c.servo_first_hdr = hdr_s
        if hdr_s - c.servo_first_hdr <= SERVO_WAIT_S:
            c.n_servo_waiting += 1
            return CLK_DROPPED, -1.0, False
        c.servo_alone = True
    k2 = c.servo_k
    if c.has_slr and raw_us < c.servo_last_raw - _U31:
        k2 += 1
    value = raw_us + k2 * _U32
    if not -_SAFE < value < _SAFE:
        return CLK_DECLINE, -1.0, False
    c.servo_k = k2
    c.has_slr = True
    c.servo_last_raw = raw_us
    return _clk_place(c, hdr_s, value, False)
