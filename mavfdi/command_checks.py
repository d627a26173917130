"""Command-level checks: a motor whose *command* is gone, stuck or frozen.

The observer compares the body's motion with the commanded thrust, so a motor
that stops because its command stops (an output reassigned away from a motor
function, an output pinned at 1000 us, an output frozen) is, to the model, a
healthy motor doing what it is told.  These checks look at the commands
themselves, each on evidence a healthy ArduPilot mixer never produces in flight,
and each raises a CRITICAL naming the motor:

* **removed** -- ``SERVOn_FUNCTION`` of a motor's output is set to a function
  that is not a motor (33..40, 82..85), e.g. 1 (RC passthrough): seen in the
  parameter stream or the log (a PARAM_VALUE / PARM), it is a fact, not a
  guess, so it raises at once while armed (a reassignment while disarmed
  raises when the vehicle arms).  ArduPilot then sends the output to the
  passthrough value (1500 us) and soon to 1000 us: the motor stops.
* **stuck** -- an output at its limit (beyond ``cmd_pin_frac`` of the way from
  the mixer's MOT_SPIN_MIN / MOT_SPIN_MAX to MOT_PWM_MIN / MOT_PWM_MAX, so at
  or below 1075 us or at or above 1975 us with ArduPilot's defaults) for
  ``cmd_pin_s`` and ``cmd_min_samples`` samples while the vehicle is airborne
  and at least half of the motors are not pinned.  A flying ArduPilot mixer
  keeps every motor in [spin_min, spin_max]: an idle motor in a flip sits at
  1150 us, a saturated one in a climb at 1950 us, neither is pinned.  The
  side is not checked when the mixer's limit is within ``cmd_pin_gap_us`` of
  the output's (MOT_SPIN_MIN = 0: idle and pinned are the same PWM).
* **frozen** -- an output that has not moved by more than
  ``cmd_frozen_tol_us`` (0.5 us: the same integer PWM) for ``cmd_frozen_s`` (and ``cmd_frozen_samples``), strictly
  inside the mixer's range (more than ``cmd_frozen_edge_us`` from its limits), while *every* other motor moved by at least
  ``cmd_frozen_move_us`` and the vehicle is airborne.  Outputs are sums of the
  collective, roll, pitch and yaw demands; one holding still while all others
  move means its command no longer reaches it.  Every other motor: in a pure
  roll or pitch the motors on that axis stay still *together*; a motor
  saturated at the mixer's limit is not frozen (that is the climb, or a loss).

* **not spinning** -- the motor's ESC telemetry says it does not turn while it is
  commanded above idle (:func:`mavfdi.rpm_checks.rpm_not_spinning`): measured, so
  it ranks above the others.

A standing command fault overrides the detector's status (``fault``, the
motor), makes the thrust isolation defer (nothing declared, held or learned
meanwhile), and has its own alert (:data:`~mavfdi.alerts.A_OUTPUT_REMOVED`,
``A_OUTPUT_STUCK``, ``A_OUTPUT_FROZEN``).  It holds until disarm or a clock
reset; a stuck or frozen one also clears after its condition has been absent
for ``cmd_clear_s`` while airborne, a removed one when its output's
SERVOn_FUNCTION is a motor function again.

An output seen pinned but not yet confirmed (:func:`command_pending`) holds a
thrust-fault verdict of the isolation as ``suspect`` on that motor: until the
servo sample showing the pinned output arrives, the model runs on the old
command, and the residual that makes would otherwise name a neighbour.

Measurement happens on every servo sample (:func:`command_servo`), the
decision on every detector step (:func:`command_update`), both compiled,
over the fields of :data:`STATE_FIELDS` in the detector's state record.  An
output at MOT_PWM_MIN (within ``cmd_stopped_band_us``) while the others fly is
a motor commanded nothing (Omega^2 = 0), and pinned; all motors at or below
MOT_PWM_MIN, or an impossible value on any (0 = no pulse, 900 us, 65535),
mean "disarmed" as before: a corrupt value never raises a fault.
"""

from __future__ import annotations

import re

import numpy as np

from .jit import NMAX, njit
from .rpm_checks import rpm_not_spinning

#: kinds of a command fault (``cc_kind``), in rising priority
CC_NONE, CC_FROZEN, CC_STUCK, CC_REMOVED, CC_NOT_SPINNING = 0, 1, 2, 3, 4

_SERVO_FUNCTION = re.compile(r"^SERVO(\d+)_FUNCTION$")
N_OUTPUTS = 16


def output_of_param(name: str) -> int | None:
    """0-based output index of a ``SERVOn_FUNCTION`` parameter (n = 1..16), else None."""
    m = _SERVO_FUNCTION.match(name.upper())
    if m is None:
        return None
    k = int(m.group(1))
    return k - 1 if 1 <= k <= N_OUTPUTS else None


_VN = ("f8", (NMAX,))
#: Command-check state (n-vectors padded to NMAX, motors in the vehicle's order).
STATE_FIELDS = [
    # output function per motor: reassigned away from a motor function, and the value
    # (0/1 integers: numba records hold no boolean arrays)
    ("cc_gone", "i8", (NMAX,)), ("cc_fn", *_VN),
    # the last servo sample's PWM per motor (us), and whether there is one
    ("cc_pwm", *_VN), ("cc_has_pwm", "b1"),
    # pinned: since when (s), samples in a row, side (-1 min, +1 max)
    ("cc_pin_t", *_VN), ("cc_pin_n", "i8", (NMAX,)), ("cc_pin_dir", "i8", (NMAX,)),
    # frozen: reference value (us), since when (s), samples, has reference; the other
    # motors' range (min, max) since then, row i for motor i
    ("cc_ref", *_VN), ("cc_ref_t", *_VN), ("cc_ref_n", "i8", (NMAX,)), ("cc_has_ref", "i8", (NMAX,)),
    ("cc_lo", "f8", (NMAX, NMAX)), ("cc_hi", "f8", (NMAX, NMAX)),
    # the standing command fault: kind (CC_*), motor (0-based, -1 none), PWM (us),
    # since when, how long its condition has been absent; the last step's time
    ("cc_kind", "i8"), ("cc_rotor", "i8"), ("cc_value", "f8"), ("cc_t", "f8"), ("cc_absent_s", "f8"),
    ("cc_t_last", "f8"), ("cc_has_t", "b1"),
]


@njit
def is_motor_function(value):
    """An ArduPilot SERVOn_FUNCTION value that drives a motor: k_motor1..8 = 33..40,
    k_motor9..12 = 82..85 (:data:`mavfdi.vehicle_params.AP_MOTOR_FUNCTIONS`)."""
    v = int(value) if value == value and abs(value) < 1e9 else -1
    return (33 <= v <= 40) or (82 <= v <= 85)


@njit
def command_init(st):
    """A new detector: every output a motor output, nothing measured."""
    for i in range(NMAX):
        st.cc_gone[i] = 0
        st.cc_fn[i] = 0.0
    command_reset(st)


@njit
def command_reset(st):
    """Disarm or clock reset: forget the measurements and the standing fault (a
    reassigned output stays reassigned: that is configuration)."""
    command_forget(st)
    st.cc_has_pwm = False
    st.cc_kind = CC_NONE
    st.cc_rotor = -1
    st.cc_value = 0.0
    st.cc_absent_s = 0.0
    st.cc_has_t = False


@njit
def command_forget(st):
    """Start the pinned and frozen measurements again (ground, stale data)."""
    for i in range(NMAX):
        st.cc_pin_n[i] = 0
        st.cc_pin_dir[i] = 0
        st.cc_has_ref[i] = 0
        st.cc_ref_n[i] = 0


@njit
def command_function(st, cf, output, value):
    """A SERVOn_FUNCTION parameter: output ``output`` (0-based) now has function
    ``value``.  Returns True when the output drives one of the vehicle's motors
    and that motor's state changed (reassigned away from, or back to, a motor)."""
    changed = False
    for i in range(cf.n):
        if cf.servo_idx[i] == output:
            gone = 0 if is_motor_function(value) else 1
            if gone != st.cc_gone[i] or (gone == 1 and st.cc_fn[i] != value):
                changed = True
            st.cc_gone[i] = gone
            st.cc_fn[i] = value
    return changed


@njit
def _limits(st, tn):
    """(pinned-low threshold, pinned-high threshold, mixer floor, mixer ceiling), us;
    a threshold is NaN when its side is not checked (cmd_pin_gap_us)."""
    lo_out, hi_out = st.esc[0], st.esc[1]
    rng = hi_out - lo_out
    floor = lo_out + st.esc[2] * rng
    ceil = lo_out + st.esc[3] * rng
    lo_thr = lo_out + tn.cmd_pin_frac * (floor - lo_out) if floor - lo_out >= tn.cmd_pin_gap_us else np.nan
    hi_thr = hi_out - tn.cmd_pin_frac * (hi_out - ceil) if hi_out - ceil >= tn.cmd_pin_gap_us else np.nan
    return lo_thr, hi_thr, floor, ceil


@njit
def command_servo(st, cf, tn, t, pwm_all):
    """Measure one servo sample (outputs 1..16, us) for the pinned and frozen checks.
    Called by ``on_servo`` after its validity test; measures only while armed and
    airborne (the gate's hysteresis), with a usable sample (finite, below
    pwm_invalid_us, not far below MOT_PWM_MIN: see ``on_servo``)."""
    n = cf.n
    ok = st.armed and st.airborne and st.pwm_valid       # on_servo's validity: a command on every motor
    if not ok:
        command_forget(st)
        st.cc_has_pwm = False
        return
    lo_thr, hi_thr, floor, ceil = _limits(st, tn)
    margin = tn.cmd_frozen_edge_us
    for i in range(n):
        p = float(pwm_all[cf.servo_idx[i]])
        st.cc_pwm[i] = p
        # pinned at a limit
        d = 0
        if lo_thr == lo_thr and p <= lo_thr:
            d = -1
        elif hi_thr == hi_thr and p >= hi_thr:
            d = 1
        if d == 0:
            st.cc_pin_n[i] = 0
            st.cc_pin_dir[i] = 0
        elif st.cc_pin_n[i] > 0 and st.cc_pin_dir[i] == d:
            st.cc_pin_n[i] += 1
        else:
            st.cc_pin_n[i] = 1
            st.cc_pin_dir[i] = d
            st.cc_pin_t[i] = t
        # frozen: a new reference when it moved, or left the mixer's interior
        inside = p > floor + margin and p < ceil - margin
        if not inside or st.cc_has_ref[i] == 0 or abs(p - st.cc_ref[i]) > tn.cmd_frozen_tol_us:
            st.cc_has_ref[i] = 1 if inside else 0
            st.cc_ref[i] = p
            st.cc_ref_t[i] = t
            st.cc_ref_n[i] = 1
            for j in range(n):
                q = float(pwm_all[cf.servo_idx[j]])
                st.cc_lo[i, j] = q
                st.cc_hi[i, j] = q
        else:
            st.cc_ref_n[i] += 1
            for j in range(n):
                q = float(pwm_all[cf.servo_idx[j]])
                if q < st.cc_lo[i, j]:
                    st.cc_lo[i, j] = q
                if q > st.cc_hi[i, j]:
                    st.cc_hi[i, j] = q
    st.cc_has_pwm = True


@njit
def _condition(st, cf, tn, t, i):
    """The command fault motor ``i`` shows now: (CC_* kind, PWM us)."""
    n = cf.n
    if rpm_not_spinning(st, cf, tn, t, i):
        return CC_NOT_SPINNING, st.rp_pwm[i]
    if st.cc_gone[i] != 0:
        return CC_REMOVED, st.cc_pwm[i] if st.cc_has_pwm else -1.0
    # pinned and frozen need fresh servo data while airborne (a stale sample says nothing new)
    if not (st.airborne and st.cc_has_pwm and st.has_ts and t - st.t_servo <= tn.stale_s):
        return CC_NONE, 0.0
    if st.cc_pin_n[i] >= tn.cmd_min_samples and t - st.cc_pin_t[i] >= tn.cmd_pin_s:
        pinned = 0
        for j in range(n):
            if st.cc_pin_n[j] > 0:
                pinned += 1
        if 2 * pinned <= n:           # the others are not (at least half fly)
            return CC_STUCK, st.cc_pwm[i]
    if st.cc_has_ref[i] != 0 and st.cc_ref_n[i] >= tn.cmd_frozen_samples and t - st.cc_ref_t[i] >= tn.cmd_frozen_s:
        moved = n > 1
        for j in range(n):
            if j != i and st.cc_hi[i, j] - st.cc_lo[i, j] < tn.cmd_frozen_move_us:
                moved = False
        if moved:
            return CC_FROZEN, st.cc_ref[i]
    return CC_NONE, 0.0


@njit
def command_pending(st, cf, tn, t):
    """The motor (0-based) of an output seen pinned but not yet confirmed stuck, or -1.
    A pinned output explains the residual it makes (the servo sample that shows it
    arrives up to a sample period late, so the model runs on the old command
    meanwhile): the thrust-fault isolation waits for the command check to decide
    rather than name the rotor that the stale command makes look weak."""
    if not (st.armed and st.airborne and st.cc_has_pwm and st.has_ts and t - st.t_servo <= tn.stale_s):
        return -1
    n = cf.n
    pinned = 0
    first = -1
    for j in range(n):
        if st.cc_pin_n[j] > 0:
            pinned += 1
            if first < 0:
                first = j
    return first if 2 * pinned <= n else -1


@njit
def command_update(st, cf, tn, t):
    """One detector step: decide the standing command fault.  Returns True when one
    stands (``cc_kind``, ``cc_rotor``, ``cc_value``) and the vehicle is armed."""
    dt = t - st.cc_t_last if st.cc_has_t else 0.0
    st.cc_t_last = t
    st.cc_has_t = True
    if not st.armed:
        return False
    n = cf.n
    if st.cc_kind != CC_NONE:
        r = st.cc_rotor
        k, v = _condition(st, cf, tn, t, r)
        if k != CC_NONE:
            st.cc_absent_s = 0.0
            st.cc_kind = k                # e.g. frozen at 1500 us, then stuck at 1000 us
            st.cc_value = v
            return True
        if st.cc_kind == CC_REMOVED:      # SERVOn_FUNCTION is a motor function again
            st.cc_kind = CC_NONE
            st.cc_rotor = -1
            return False
        if st.airborne:
            st.cc_absent_s += dt
        if st.cc_absent_s < tn.cmd_clear_s:
            return True
        st.cc_kind = CC_NONE
        st.cc_rotor = -1
    best, best_k, best_v = -1, CC_NONE, 0.0
    for i in range(n):
        k, v = _condition(st, cf, tn, t, i)
        if k > best_k:
            best, best_k, best_v = i, k, v
    if best < 0:
        return False
    st.cc_kind = best_k
    st.cc_rotor = best
    st.cc_value = best_v
    st.cc_t = t
    st.cc_absent_s = 0.0
    return True
