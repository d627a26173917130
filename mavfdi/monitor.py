"""The one orchestrator: samples in, per-step status and alerts out, one per vehicle.

:class:`Detector` follows one vehicle.  It holds the last rotor command, runs
the motor-lag model on the input side (so lag is never mistaken for a fault),
checks that the data are fresh, armed and fast enough, steps the observer on
every gyro sample, hands the extended state to the isolation stage and the
result to the alert policy.

Every per-sample step is written once, as a compiled function over explicit
state (:mod:`mavfdi.jit`): :func:`on_servo`, :func:`on_gyro` (validity gates,
motor lag, :func:`~mavfdi.observer.observer_update`,
:func:`~mavfdi.isolation.isolation_update`, :func:`~mavfdi.alerts.alert_update`),
:func:`on_armed`, :func:`on_clock_reset` and :func:`on_param`.  The live
Detector calls them sample by sample (:meth:`Detector.feed`); the batch runner
:func:`run_batch` loops over the same functions in compiled code
(:meth:`Detector.run_arrays`).  Agreement between live and batch therefore
holds by construction.

Input validity (each gives a status, never a fault):

* gyro NaN/inf: the sample is dropped and counted;
* a gap in gyro or servo data longer than ``stale_s``, a clock reset (reboot,
  time going backwards): ``stale``, the observer resets;
* PWM non-finite, >= ``pwm_invalid_us`` (65535) or more than
  ``cmd_stopped_band_us`` below ``pwm_min`` (0, 900 us: no command) on any
  motor, every motor at/below ``pwm_min``, or HEARTBEAT disarmed:
  ``disarmed``, the observer resets.  *Some* motors at ``pwm_min`` while
  others fly is not a disarm (ArduPilot stops all motors together): those
  motors are commanded nothing (Omega^2 = 0), and the command checks look at
  them;
* gyro or servo rate below ``min_gyro_hz`` / ``min_servo_hz``: ``low_rate``;
* mean commanded thrust below ``airborne_frac`` of the hover thrust the
  vehicle file implies, until it first exceeds it, and again once it stays
  below ``landed_frac`` of that for ``ground_hold_s``: ``on_ground`` (armed,
  idling or taking off: the ground holds the vehicle, so nothing is learned or
  tested), the observer resets.

Command-level checks (:mod:`mavfdi.command_checks`): a motor output reassigned
away from a motor function (a ``SERVOn_FUNCTION`` parameter, event kind
:data:`EV_OUTPUT_FUNCTION`), pinned at its limit or frozen while the others
move.  Measured on every servo sample, decided on every step; a standing one
makes the step's status ``fault`` naming the motor, with its own alert, and
the isolation defers to it; an output just seen pinned holds an isolation
fault as ``suspect`` on its motor until its check decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from types import MappingProxyType

import numpy as np

from . import alerts as _al
from . import command_checks as _cc
from . import isolation as _iso
from . import observer as _obs
from . import rpm_checks as _rpm
from .alerts import (A_NONE, A_RPM_MISMATCH, A_SUSPECT, A_UNLOADED, RPM_WARNINGS, Alert, alert_init, alert_update,
                     command_alert_update, make_alert)
from .baselines import levant_gains
from .command_checks import (CC_NONE, CC_NOT_SPINNING, command_forget, command_function, command_init, command_pending, command_reset,
                             command_servo, command_update, output_of_param)
from .isolation import (S_AMBIG, S_DISARMED, S_FAULT, S_GROUND, S_HEALTHY, S_LEARNING, S_LOW_RATE, S_STALE,
                        S_SUSPECT, STATUS_BY_CODE, STATUS_CODES, Status, direct_residual_update, drift_spread,
                        isolation_config, isolation_init, isolation_reset, isolation_update)
from .jit import NMAX, new_record, njit, record_dtype, warm_up
from .observer import (OBSERVER_KINDS, ObserverGains, fixed_config, linear_config, observer_clear,
                       observer_gain_k, observer_gain_l, observer_start, observer_update)
from .rpm_checks import rpm_clock_reset, rpm_count, rpm_init, rpm_on_esc, rpm_reset, rpm_servo, rpm_step
from .samples import (ArmedSample, BatterySample, ClockReset, EscSample, GyroSample, ParamSample, Sample,
                      SampleArrays, ServoSample)
from .tuning import Tuning, tuning_record
from .vehicle import Vehicle, load_vehicle

#: MOT_* parameter -> EscMap field, in the order of the state's ``esc`` vector
ESC_PARAMS = {
    "MOT_PWM_MIN": "pwm_min",
    "MOT_PWM_MAX": "pwm_max",
    "MOT_SPIN_MIN": "spin_min",
    "MOT_SPIN_MAX": "spin_max",
    "MOT_THST_EXPO": "thrust_expo",
}
_ESC_KEYS = tuple(ESC_PARAMS.values())
ESC_INDEX = {name: i for i, name in enumerate(ESC_PARAMS)}
#: MOT_BAT_VOLT_* parameter -> EscMap field, in the order of the state's ``batt_par`` vector
BATT_PARAMS = {"MOT_BAT_VOLT_MAX": "batt_voltage_max", "MOT_BAT_VOLT_MIN": "batt_voltage_min"}
BATT_INDEX = {name: i for i, name in enumerate(BATT_PARAMS)}

#: Event kinds of :func:`run_batch`: HEARTBEAT armed (value 0/1), clock reset, an
#: ESC parameter (key = ESC_INDEX, value), an output's function (key = output
#: 0-based, value = SERVOn_FUNCTION), a battery voltage (value V), a battery
#: compensation parameter (key = BATT_INDEX, value V).
EV_ARMED, EV_CLOCK_RESET, EV_ESC_PARAM, EV_OUTPUT_FUNCTION, EV_BATTERY, EV_BATT_PARAM = 0, 1, 2, 3, 4, 5


def param_event(name: str) -> tuple[int, int] | None:
    """(event kind, key) of a parameter the compiled steps use, None for any other:
    MOT_* -> (EV_ESC_PARAM, its ESC_INDEX), MOT_BAT_VOLT_MAX/MIN -> (EV_BATT_PARAM,
    its BATT_INDEX), SERVOn_FUNCTION (n = 1..16) -> (EV_OUTPUT_FUNCTION, n - 1).
    The one place both the live Detector and the batch runner read parameter names."""
    key = ESC_INDEX.get(name)
    if key is not None:
        return EV_ESC_PARAM, key
    key = BATT_INDEX.get(name)
    if key is not None:
        return EV_BATT_PARAM, key
    out = output_of_param(name)
    if out is not None:
        return EV_OUTPUT_FUNCTION, out
    return None


# ------------------------------------------------------------------- history rows
# One step is one history row of floats (``row_width(n)`` of them), written by the
# compiled step (:func:`_write_row`) and read by name everywhere else
# (:func:`row_layout`, :func:`history_columns`, :meth:`Step.from_row`).  The layout:
#
#   t_s status rotor z f_sigma | f_hat (n) | w k l eps z_axis (3 each) | alt_rotor
#
# Fields before f_hat sit at fixed positions (ROW_*); the fields after it at
# ``row_tail(n)`` plus their TAIL_* offset.  rotor and alt_rotor are 1-based, 0 = none.
ROW_T, ROW_STATUS, ROW_ROTOR, ROW_Z, ROW_F_SIGMA, ROW_F_HAT = 0, 1, 2, 3, 4, 5
TAIL_W, TAIL_K, TAIL_L, TAIL_EPS, TAIL_Z_AXIS, TAIL_ALT = 0, 3, 6, 9, 12, 15
ROW_FIXED = ROW_F_HAT + TAIL_ALT + 1        # every field but f_hat: 5 + 16

#: the alert rows of :func:`run_batch`: (t, alert code, status, rotor, alt, f)
AL_T, AL_CODE, AL_STATUS, AL_ROTOR, AL_ALT, AL_F = range(6)
AL_WIDTH = 6


def row_width(n: int) -> int:
    """Floats in a history row of an ``n``-motor vehicle."""
    return ROW_FIXED + n


def row_tail(n: int) -> int:
    """Where the fields after f_hat start in the row of an ``n``-motor vehicle."""
    return ROW_F_HAT + n


@lru_cache(maxsize=None)
def row_layout(n: int) -> MappingProxyType:
    """Every field of a history row of an ``n``-motor vehicle by name: its index (scalar
    fields) or slice (vectors), ``row[..., row_layout(n)["rotor"]]``."""
    o = row_tail(n)
    return MappingProxyType({
        "t_s": ROW_T, "status": ROW_STATUS, "rotor": ROW_ROTOR, "z": ROW_Z, "f_sigma": ROW_F_SIGMA,
        "f_hat": slice(ROW_F_HAT, o), "w": slice(o + TAIL_W, o + TAIL_W + 3),
        "k": slice(o + TAIL_K, o + TAIL_K + 3), "l": slice(o + TAIL_L, o + TAIL_L + 3),
        "eps": slice(o + TAIL_EPS, o + TAIL_EPS + 3), "z_axis": slice(o + TAIL_Z_AXIS, o + TAIL_Z_AXIS + 3),
        "alt_rotor": o + TAIL_ALT})


#: history_columns' names, in row order, and those held as integers
ROW_FIELDS = ("t_s", "status", "rotor", "z", "f_sigma", "f_hat", "w", "k", "l", "eps", "z_axis", "alt_rotor")
_INT_FIELDS = ("status", "rotor", "alt_rotor")


# ------------------------------------------------------------------- records
_V3 = ("f8", (3,))
_VN = ("f8", (NMAX,))
#: Storage for the servo intervals whose median is the nominal interval (the most
#: ``Tuning.servo_typical_n`` may ask for).
SERVO_IV_MAX = 32

#: The orchestrator's own state; the record also holds the observer's,
#: isolation's and alert policy's fields.
STATE_FIELDS = [
    ("u_cmd", *_VN), ("has_ucmd", "b1"), ("u_lag", *_VN), ("has_ulag", "b1"), ("pwm_valid", "b1"),
    ("armed", "b1"), ("t_gyro", "f8"), ("has_tg", "b1"), ("t_servo", "f8"), ("has_ts", "b1"),
    # each motor's actuator fraction at the last servo sample, has one; whether that
    # sample came on a big step (servo_swing_frac) and had an output at a limit
    ("act_prev", *_VN), ("has_act_prev", "b1"), ("step_prev", "b1"), ("lim_prev", "b1"),
    # rate meters: last time, has last, mean interval, has mean
    ("g_meter", "f8", (4,)), ("s_meter", "f8", (4,)),
    # the last servo intervals (ring, SERVO_IV_MAX), how many were pushed, and the stream's
    # nominal interval (servo_nominal_dt: their median, which lost samples do not stretch; 0
    # while unknown)
    ("s_iv", "f8", (SERVO_IV_MAX,)), ("s_iv_n", "i8"), ("s_nom", "f8"),
    ("gyro_prev", *_V3), ("has_gprev", "b1"), ("acc_f", *_V3), ("has_accf", "b1"),
    ("airborne", "b1"), ("low_s", "f8"),
    ("esc", "f8", (5,)),     # pwm_min, pwm_max, spin_min, spin_max, thrust_expo (MOT_* may change them)
    # battery: MOT_BAT_VOLT_MAX, MOT_BAT_VOLT_MIN (V; the parameters may change them), the last
    # good voltage (V), its time, has one, voltages used
    ("batt_par", "f8", (2,)), ("batt_volts", "f8"), ("t_batt", "f8"), ("has_batt", "b1"), ("n_batt", "i8"),
    # counters: gyro steps, servo samples, gyro dropped non-finite / out of order, observer resets
    ("n_gyro", "i8"), ("n_servo", "i8"), ("n_nonfinite", "i8"), ("n_order", "i8"), ("n_resets", "i8"),
    ("status", "i8"),
    # scratch of one step
    ("omega", *_V3), ("f0", *_V3), ("gyro_now", *_V3), ("tau_cmd", *_V3), ("tau_act", *_V3), ("jw", *_V3),
    # the last step, as a history row (row_width(n) of it used)
    ("row", "f8", (ROW_FIXED + NMAX,)),
]
#: The orchestrator's constants: output index of each motor, Omega_max^2
#: (rad/s)^2, motor time constant s, inertia (3,) kg m^2, airborne gate (mean
#: Omega^2), the ESC map at start, MOT_BAT_VOLT_MAX / MIN at start (V; ArduPilot's
#: battery voltage compensation is on when max > 0 and min < max).  The record
#: also holds the observer's and isolation's constants.
CONFIG_FIELDS = [("servo_idx", "i8", (NMAX,)), ("om2", "f8"), ("tau_m", "f8"), ("J", *_V3), ("ground_u", "f8"),
                 ("esc0", "f8", (5,)), ("batt0", "f8", (2,))]

STATE_DTYPE = record_dtype(STATE_FIELDS, _obs.STATE_FIELDS, _iso.STATE_FIELDS, _al.STATE_FIELDS, _cc.STATE_FIELDS,
                           _rpm.STATE_FIELDS)
CONFIG_DTYPE = record_dtype(CONFIG_FIELDS, _obs.CONFIG_FIELDS, _iso.CONFIG_FIELDS)


def observer_config(tuning: Tuning, observer: str = "adaptive-stw", params: dict | None = None) -> dict:
    """Observer constants for ``observer``: "adaptive-stw" (the paper's, from the
    tuning), "linear-eso" (params ``linear_omega_o``) or "fixed-stw" (params
    ``fixed_L`` for Levant's gains, or ``k`` and ``l``)."""
    params = params or {}
    if observer == "adaptive-stw":
        return tuning.observer_gains().config()
    if observer == "linear-eso":
        return linear_config(params["linear_omega_o"])
    if observer == "fixed-stw":
        k, l = (params["k"], params["l"]) if "k" in params else levant_gains(params["fixed_L"])  # noqa: E741
        return fixed_config(k, l)
    raise ValueError(f"unknown observer {observer!r} (one of {', '.join(OBSERVER_KINDS)})")


def hover_of(vehicle: Vehicle, tuning: Tuning, hover_omega2: float | None = None) -> tuple[float, str]:
    """Omega^2 per rotor in hover, (rad/s)^2, and where it came from: the vehicle
    file's mass, the log's MOT_THST_HOVER (``vehicle.hover_thrust``), the data
    (``hover_omega2``, e.g. the commands of a recorded flight), or, failing all,
    ArduPilot's default hover throttle (``Tuning.hover_thrust_default``)."""
    h = vehicle.hover_omega2()
    if h is not None:
        return h, ("mass" if vehicle.mass_kg is not None else
                   "calibration" if vehicle.calibration is not None else "MOT_THST_HOVER")
    if hover_omega2 is not None and hover_omega2 > 0:
        return float(hover_omega2), "flight data"
    return tuning.hover_thrust_default * vehicle.omega_max_rad_s ** 2, "default hover throttle"


def detector_config(vehicle: Vehicle, tuning: Tuning, observer: str = "adaptive-stw",
                    params: dict | None = None, hover_omega2: float | None = None) -> np.ndarray:
    """The constant record of a detector of ``vehicle`` (see :data:`CONFIG_FIELDS`);
    ``hover_omega2`` is the hover Omega^2 when the vehicle gives none (see :func:`hover_of`)."""
    n = vehicle.n_motors
    idx = np.zeros(NMAX, dtype=np.int64)
    idx[:n] = vehicle.servo_channels
    e = vehicle.esc
    hover, _ = hover_of(vehicle, tuning, hover_omega2)
    vals = {"servo_idx": idx, "om2": vehicle.omega_max_rad_s ** 2, "tau_m": vehicle.time_constant_s,
            "J": vehicle.J, "ground_u": tuning.airborne_frac * hover,
            "esc0": [getattr(e, k) for k in _ESC_KEYS],
            "batt0": [e.batt_voltage_max, e.batt_voltage_min]}
    vals.update(isolation_config(vehicle, tuning, hover))
    vals.update(observer_config(tuning, observer, params))
    return new_record(CONFIG_DTYPE, vals)


# ------------------------------------------------------------- compiled steps
@njit
def esc_actuator(pwm, esc):
    """The actuator fraction of a PWM, unclipped: ((pwm - pwm_min) / (pwm_max - pwm_min)
    - spin_min) / (spin_max - spin_min); 0 at spin_min, 1 at spin_max."""
    a = (pwm - esc[0]) / (esc[1] - esc[0])
    return (a - esc[2]) / (esc[3] - esc[2])


@njit
def thrust_omega2(pwm, esc, om2, v):
    """ESC map (ArduPilot's MOT_THST_EXPO, inverted): PWM us -> Omega^2 (rad/s)^2.

    a = (pwm - pwm_min) / (pwm_max - pwm_min); r = clip((a - spin_min) /
    (spin_max - spin_min), 0, 1) v; Omega^2 = om2 ((1 - expo) r + expo r^2).
    ``v`` = V / MOT_BAT_VOLT_MAX with ArduPilot's battery voltage compensation
    (the motors see the battery: :class:`~mavfdi.vehicle.EscMap`), 1.0 without."""
    r = min(max(esc_actuator(pwm, esc), 0.0), 1.0) * v
    e = esc[4]
    return om2 * ((1.0 - e) * r + e * r * r)


@njit
def _meter_reset(m):
    m[1] = 0.0
    m[3] = 0.0


@njit
def _meter_tick(m, t, max_gap_s, tau_s):
    """Sample rate over the recent past: EWMA of the interval (time constant tau_s).
    An interval longer than ``max_gap_s`` is a gap (stale), not a rate: start again."""
    if m[1] != 0.0:
        dt = t - m[0]
        if dt > max_gap_s:
            m[3] = 0.0
        elif dt > 0:
            if m[3] == 0.0:
                m[2] = dt
                m[3] = 1.0
            else:
                m[2] += min(1.0, dt / tau_s) * (dt - m[2])
    m[0] = t
    m[1] = 1.0


@njit
def _servo_meter_reset(st):
    """Forget the servo stream's rate and its nominal interval."""
    _meter_reset(st.s_meter)
    st.s_iv_n = 0
    st.s_nom = 0.0


@njit
def _servo_interval_push(st, t, max_gap_s):
    """Keep the interval since the last servo sample (before :func:`_meter_tick` moves its
    time on); a stale gap starts the record again, as it starts the meter."""
    m = st.s_meter
    if m[1] == 0.0:
        return
    dt = t - m[0]
    if dt > max_gap_s:
        st.s_iv_n = 0
    elif dt > 0:
        st.s_iv[st.s_iv_n % SERVO_IV_MAX] = dt
        st.s_iv_n += 1


@njit
def servo_nominal_dt(st, tn):
    """The servo stream's nominal interval: the median of its last ``servo_typical_n``
    intervals; with fewer than 3, the rate meter's mean interval (0 while it has none).
    The mean weighs each interval by its length, so one lost sample at 10 Hz moves it by
    a third (0.1 -> 0.13 s); the median ignores a lost sample and follows a real rate
    change within half the window."""
    k = min(st.s_iv_n, int(tn.servo_typical_n), SERVO_IV_MAX)
    if k < 3:
        return st.s_meter[2] if st.s_meter[3] != 0.0 else 0.0
    buf = np.empty(k)
    for i in range(k):                 # the newest k, in order (insertion sort: k <= 32)
        x = st.s_iv[(st.s_iv_n - 1 - i) % SERVO_IV_MAX]
        j = i
        while j > 0 and buf[j - 1] > x:
            buf[j] = buf[j - 1]
            j -= 1
        buf[j] = x
    h = k // 2
    return buf[h] if k % 2 else 0.5 * (buf[h - 1] + buf[h])


@njit
def _meter_low(m, min_hz):
    """True when the meter has a rate and it is below ``min_hz``."""
    return m[3] != 0.0 and (m[2] <= 0.0 or 1.0 / m[2] < min_hz)


@njit
def detector_init(st, cf):
    """A new detector (armed until a HEARTBEAT says otherwise)."""
    observer_clear(st)
    isolation_init(st, cf)
    alert_init(st)
    command_init(st)
    rpm_init(st)
    for i in range(5):
        st.esc[i] = cf.esc0[i]
    st.batt_par[0] = cf.batt0[0]
    st.batt_par[1] = cf.batt0[1]
    st.has_batt = False
    st.armed = True
    st.has_ucmd = st.has_ulag = st.pwm_valid = False
    st.has_tg = st.has_ts = st.has_gprev = st.has_accf = st.airborne = False
    _meter_reset(st.g_meter)
    _servo_meter_reset(st)
    st.low_s = 0.0
    st.status = S_LEARNING


@njit
def detector_reset(st):
    """After a gap, disarm, reboot or landing: the observer and isolation start
    again (a learned baseline is kept)."""
    st.n_resets += 1
    observer_clear(st)
    isolation_reset(st)
    st.has_ulag = False
    st.has_gprev = False
    st.has_act_prev = False      # a step from before the gap is no swing
    st.step_prev = False
    st.lim_prev = False
    st.has_accf = False


@njit
def battery_compensated(st):
    """ArduPilot's battery voltage compensation is on: MOT_BAT_VOLT_MAX > 0 and MIN < MAX."""
    return st.batt_par[0] > 0.0 and st.batt_par[1] < st.batt_par[0]


@njit
def battery_ratio(st, tn, t):
    """The thrust map's voltage ratio at ``t``: with compensation on, the last good
    voltage / MOT_BAT_VOLT_MAX while it is at most ``battery_stale_s`` old, else 1.0
    (the battery taken to be at MOT_BAT_VOLT_MAX, as without compensation)."""
    if st.has_batt and battery_compensated(st) and t - st.t_batt <= tn.battery_stale_s:
        return st.batt_volts / st.batt_par[0]
    return 1.0


@njit
def on_battery(st, cf, tn, t, volts):
    """A battery voltage (V) at ``t``; True if the thrust map will use it.  Only with
    ArduPilot's compensation on (:func:`battery_compensated`); a non-finite,
    non-positive or implausible voltage (V / MOT_BAT_VOLT_MAX outside
    battery_ratio_min..max, e.g. SYS_STATUS's 65.535 V "unknown") is ignored and the
    last good one held."""
    if not battery_compensated(st) or not math.isfinite(volts) or volts <= 0.0:
        return False
    r = volts / st.batt_par[0]
    if r < tn.battery_ratio_min or r > tn.battery_ratio_max:
        return False
    st.batt_volts = volts
    st.t_batt = t
    st.has_batt = True
    st.n_batt += 1
    return True


@njit
def on_servo(st, cf, tn, t, pwm_all):
    """A SERVO_OUTPUT_RAW (or RCOU) sample: ``pwm_all`` outputs 1..16 in us."""
    n = cf.n
    st.n_servo += 1
    _servo_interval_push(st, t, tn.stale_s)
    _meter_tick(st.s_meter, t, tn.stale_s, tn.rate_tau_s)
    st.s_nom = servo_nominal_dt(st, tn)       # once per servo sample, not per gyro step
    # Motors stopped (disarmed): every output at or below pwm_min; no command at
    # all: an impossible value (65535, NaN, 0 or anything well below pwm_min: MOT_SAFE_DISARM's
    # 0, a corrupt value) on any.  Armed ArduPilot idles at pwm_min + spin_arm *
    # range, above pwm_min, and stops all motors together: one output at pwm_min
    # while others fly is a motor commanded nothing (Omega^2 = 0), for the command
    # checks to judge.
    valid = True
    flying = False
    for i in range(n):
        p = float(pwm_all[cf.servo_idx[i]])
        if not (math.isfinite(p) and p < tn.pwm_invalid_us and p >= st.esc[0] - tn.cmd_stopped_band_us):
            valid = False
        elif p > st.esc[0]:
            flying = True
    valid = valid and flying
    st.pwm_valid = valid
    # an output at a limit of its range (spin_min, spin_max): the mixer's wish for it is
    # cut off, and the next sample may move it by any amount.  A swinging mixer counts
    # too (servo_swing_frac): the step into the sample before was big, or this step
    # is big and the sample before had an output at a limit.  Between samples the body
    # follows commands the model does not see, by as much as such steps.
    at_lim = False
    big = False
    for i in range(n):
        r = esc_actuator(float(pwm_all[cf.servo_idx[i]]), st.esc)
        if r <= tn.servo_limit_frac or r >= 1.0 - tn.servo_limit_frac:
            at_lim = True
        if st.has_act_prev and abs(r - st.act_prev[i]) >= tn.servo_swing_frac:
            big = True
        st.act_prev[i] = r
    rpm_servo(st, cf, tn, pwm_all, st.act_prev)
    lim = at_lim or st.step_prev or (big and st.lim_prev)
    st.lim_prev = at_lim
    st.step_prev = big
    st.has_act_prev = True
    st.servo_lim = lim
    st.t_servo = t
    st.has_ts = True
    if valid:
        v = battery_ratio(st, tn, t)
        for i in range(n):
            st.u_cmd[i] = thrust_omega2(float(pwm_all[cf.servo_idx[i]]), st.esc, cf.om2, v)
        st.has_ucmd = True
    command_servo(st, cf, tn, t, pwm_all)


@njit
def on_esc(st, cf, tn, t, rpm_all):
    """An ESC telemetry sample: ``rpm_all`` mechanical rpm of outputs 1..16 (NaN = not in
    this sample); see :mod:`mavfdi.rpm_checks`."""
    rpm_on_esc(st, cf, tn, t, rpm_all)


@njit
def on_armed(st, armed):
    if st.armed and not armed:
        detector_reset(st)
        command_reset(st)
        rpm_reset(st)
    st.armed = armed


@njit
def on_output_function(st, cf, output, value):
    """A SERVOn_FUNCTION parameter (``output`` 0-based, ``value`` the function); True
    if it changed whether one of the vehicle's motors has a motor function."""
    return command_function(st, cf, output, value)


@njit
def on_clock_reset(st):
    detector_reset(st)
    command_reset(st)
    rpm_clock_reset(st)
    st.has_batt = False          # its time is on the old clock: wait for the next voltage
    st.has_tg = False
    st.has_ts = False
    _meter_reset(st.g_meter)
    _servo_meter_reset(st)


@njit
def on_param(st, key, value):
    """A MOT_* parameter (``key`` its ESC_INDEX) changes the ESC map; True if applied.
    0 for MOT_PWM_MIN/MAX means "use RC3_MIN/MAX" (the reader resolves that)."""
    if not math.isfinite(value) or ((key == 0 or key == 1) and value <= 0.0) or st.esc[key] == value:
        return False
    old = st.esc[key]
    st.esc[key] = value
    if st.esc[1] <= st.esc[0] or st.esc[3] <= st.esc[2]:
        st.esc[key] = old
        return False
    return True


@njit
def on_batt_param(st, key, value):
    """MOT_BAT_VOLT_MAX (``key`` 0) or MOT_BAT_VOLT_MIN (1), V; True if applied.  A
    voltage heard before keeps counting (it is a voltage, not a ratio)."""
    if not math.isfinite(value) or value < 0.0 or st.batt_par[key] == value:
        return False
    st.batt_par[key] = value
    return True


@njit
def _gate(st, cf, tn, t, dt):
    """Validity gates: the status code that stops this step, or -1 to run it."""
    if dt > tn.stale_s:
        _meter_reset(st.g_meter)
        _meter_tick(st.g_meter, t, tn.stale_s, tn.rate_tau_s)
        return S_STALE
    if not st.has_ts or t - st.t_servo > tn.stale_s:
        return S_STALE
    if not st.armed or not st.pwm_valid or not st.has_ucmd:
        return S_DISARMED
    if _meter_low(st.g_meter, tn.min_gyro_hz) or _meter_low(st.s_meter, tn.min_servo_hz):
        return S_LOW_RATE
    # Hysteresis: airborne from airborne_frac of hover thrust up, back on the
    # ground only after ground_hold_s below landed_frac of that: an aggressive
    # manoeuvre idles every motor for a moment.
    n = cf.n
    um = 0.0
    for i in range(n):
        um += st.u_cmd[i]
    um /= n
    if um >= cf.ground_u:
        st.airborne = True
        st.low_s = 0.0
    elif um < tn.landed_frac * cf.ground_u:
        st.low_s += dt
        if st.low_s >= tn.ground_hold_s:
            st.airborne = False
    else:
        st.low_s = 0.0
    return -1 if st.airborne else S_GROUND


@njit
def _write_row(st, cf, status, running):
    """The step as a history row (layout of :func:`history_columns`)."""
    n = cf.n
    row = st.row
    o = ROW_F_HAT + n                   # row_tail(n)
    row[ROW_T] = st.t_gyro
    row[ROW_STATUS] = status
    if running:
        row[ROW_ROTOR] = st.res_rotor + 1 if st.res_rotor >= 0 else 0
        row[ROW_Z] = st.z
        row[ROW_F_SIGMA] = st.f_sigma
        for i in range(n):
            row[ROW_F_HAT + i] = st.f_hat[i]
        for j in range(3):
            row[o + TAIL_Z_AXIS + j] = st.z_axis[j]
        row[o + TAIL_ALT] = st.res_alt + 1 if st.res_alt >= 0 else 0
    else:
        row[ROW_ROTOR] = 0
        row[ROW_Z] = 0.0
        row[ROW_F_SIGMA] = np.nan
        for i in range(n):
            row[ROW_F_HAT + i] = 1.0
        for j in range(3):
            row[o + TAIL_Z_AXIS + j] = 0.0
        row[o + TAIL_ALT] = 0
    for j in range(3):
        row[o + TAIL_W + j] = st.w[j]
        row[o + TAIL_K + j] = observer_gain_k(st, cf, j)
        row[o + TAIL_L + j] = observer_gain_l(st, cf, j)
        row[o + TAIL_EPS + j] = st.eps[j]


@njit
def on_gyro(st, cf, tn, t, wx, wy, wz):
    """A gyro sample at ``t`` s, body rates FRD rad/s.  Runs one detector step and
    writes it to ``st.row``; returns the alert code of the step (0: none), or -1
    when the sample was dropped (non-finite, out of order: no step).  An ESC telemetry
    warning (:mod:`mavfdi.rpm_checks`) goes out on a step that has no other alert."""
    code = _on_gyro(st, cf, tn, t, wx, wy, wz)
    if code == A_NONE and st.rp_al_code != 0:
        code = st.rp_al_code
        st.rp_al_code = 0
    return code


@njit
def _on_gyro(st, cf, tn, t, wx, wy, wz):
    """:func:`on_gyro` short of the ESC telemetry warnings."""
    if not (math.isfinite(wx) and math.isfinite(wy) and math.isfinite(wz)):
        st.n_nonfinite += 1
        return -1
    if st.has_tg and t <= st.t_gyro:
        st.n_order += 1
        return -1
    st.n_gyro += 1
    _meter_tick(st.g_meter, t, tn.stale_s, tn.rate_tau_s)
    dt = t - st.t_gyro if st.has_tg else 0.0
    st.t_gyro = t
    st.has_tg = True
    rpm_step(st, cf, tn, t, dt, A_UNLOADED, A_RPM_MISMATCH)     # each motor's input: rp_uin
    omega = st.omega
    omega[0] = wx
    omega[1] = wy
    omega[2] = wz

    status = _gate(st, cf, tn, t, dt)
    running = False
    if status >= 0:
        if st.obs_init or st.has_ulag:
            detector_reset(st)
    else:
        n = cf.n
        # Motor lag on the input side: exact first-order step over dt (ZOH input).  The
        # input is the command's Omega^2, corrected by ESC telemetry where it is fresh
        # (rp_uin, mavfdi.rpm_checks); a speed held as measured is not lagged again.
        if not st.has_ulag or dt <= 0.0 or not cf.tau_m > 0:
            for i in range(n):
                st.u_lag[i] = st.rp_uin[i]
            st.has_ulag = True
        else:
            cm = 1.0 - math.exp(-dt / cf.tau_m)
            for i in range(n):
                if st.rp_src[i] >= 2:
                    st.u_lag[i] = st.rp_uin[i]
                else:
                    st.u_lag[i] += cm * (st.rp_uin[i] - st.u_lag[i])
        rpm_count(st, cf)
        J = cf.J
        for j in range(3):
            tc = 0.0
            for i in range(n):
                tc += cf.B[j, i] * st.u_lag[i]
            st.tau_cmd[j] = tc                                      # B u, N m
        gn = st.gyro_now                                            # omega x J omega
        gn[0] = omega[1] * J[2] * omega[2] - omega[2] * J[1] * omega[1]
        gn[1] = omega[2] * J[0] * omega[0] - omega[0] * J[2] * omega[2]
        gn[2] = omega[0] * J[1] * omega[1] - omega[1] * J[0] * omega[0]
        # eq (10)'s model part over the step, trapezoidal in the gyroscopic term
        # (second order; matters when rates are large and samples sparse).
        for j in range(3):
            gm = 0.5 * (gn[j] + st.gyro_prev[j]) if st.has_gprev else gn[j]
            st.f0[j] = (-gm + st.tau_cmd[j]) / J[j]
            st.gyro_prev[j] = gn[j]
        st.has_gprev = True
        if not st.obs_init or dt <= 0.0:
            observer_start(st, omega, False)
            status = S_LEARNING
        else:
            oh0, oh1, oh2 = st.oh[0], st.oh[1], st.oh[2]
            observer_update(st, cf, dt, omega, st.f0)
            # The body's actual torque J omega' + omega x J omega, from the rate
            # estimate's derivative, low-passed like the residual (see isolation).
            a = 1.0 - math.exp(-dt / max(tn.residual_tau_s, 1e-6))
            for j in range(3):
                acc = (st.oh[j] - (oh0 if j == 0 else (oh1 if j == 1 else oh2))) / dt
                st.acc_f[j] = st.acc_f[j] + a * (acc - st.acc_f[j]) if st.has_accf else acc
                st.tau_act[j] = J[j] * st.acc_f[j] + gn[j]
                st.jw[j] = J[j] * st.w[j]                           # eq (21): J w
            st.has_accf = True
            direct_residual_update(st, cf, tn, dt, J, omega, st.f0, st.u_lag)
            st.iso_defer = st.armed and st.cc_kind != CC_NONE     # a standing command fault decides
            # stale against the stream's nominal interval: against the mean, which lost
            # samples stretch, a 10 Hz stream with 5 % loss held only commands 0.23 s old,
            # and a fault was declared on evidence gathered over a 0.18-0.22 s old command
            st.servo_gap = (tn.servo_gap_factor > 0 and st.s_nom > 0.0
                          and t - st.t_servo > tn.servo_gap_factor * st.s_nom)
            st.servo_dt = st.s_meter[2] if st.s_meter[3] != 0.0 else 0.0
            st.servo_t = st.t_servo
            isolation_update(st, cf, tn, dt, st.jw, st.u_lag, st.tau_cmd, st.tau_act)
            status = st.res_status
            running = True
    if status == S_STALE:
        command_forget(st)
    # A standing command fault (command_checks) is the step's verdict: fault, its motor.
    if command_update(st, cf, tn, t) and status != S_STALE and status != S_DISARMED:
        status = S_FAULT
        st.status = status
        _write_row(st, cf, status, running)
        st.row[ROW_STATUS] = S_FAULT
        st.row[ROW_ROTOR] = st.cc_rotor + 1
        st.row[ROW_F_HAT + cf.n + TAIL_ALT] = 0
        rpm_now = int(round(st.rp_rpm[st.cc_rotor])) if st.cc_kind == CC_NOT_SPINNING else 0
        return command_alert_update(st, t, st.cc_kind, st.cc_rotor + 1, st.cc_value, rpm_now)
    if status == S_FAULT or status == S_AMBIG:
        pend = command_pending(st, cf, tn, t)
        if pend >= 0:        # an output just seen pinned: its check decides, not the stale model
            status = S_SUSPECT
            st.status = status
            _write_row(st, cf, status, running)
            st.row[ROW_STATUS] = S_SUSPECT
            st.row[ROW_ROTOR] = pend + 1
            st.row[ROW_F_HAT + cf.n + TAIL_ALT] = 0
            return alert_update(st, tn, t, status, pend + 1, 0, st.row[ROW_F_HAT + pend])
    st.status = status
    _write_row(st, cf, status, running)
    if status == S_HEALTHY and st.al_kind == A_SUSPECT and command_pending(st, cf, tn, t) >= 0:
        # A thrust suspect that an output just seen pinned now explains is not "cleared,
        # motors nominal": the servo sample showing the pin has moved the residual into
        # the model, and the output's own check decides (stuck, or nothing once it moves).
        return A_NONE
    rotor = int(st.row[ROW_ROTOR])
    f = st.row[ROW_F_HAT + rotor - 1] if rotor > 0 else 1.0
    return alert_update(st, tn, t, status, rotor, int(st.row[ROW_F_HAT + cf.n + TAIL_ALT]), f)


@njit
def run_batch(S, C, T, gyro_t, gyro, servo_t, servo, ev_t, ev_kind, ev_val, out, alerts_out, esc_t, esc_rpm):
    """Feed a whole log through the same steps, in the order of
    :meth:`SampleArrays.iter_samples` (events first on ties, then ESC telemetry
    ``esc_t`` / ``esc_rpm``, then gyro before servo).  Events (EV_*): kind 0 armed (value 0/1), 1 clock reset, 2 ESC parameter
    (key, value), 3 output function (output 0-based, SERVOn_FUNCTION), 4 battery
    voltage (V), 5 battery compensation parameter (key, value V).  Writes one history row per step into ``out`` and one
    (t, alert code, status, rotor, alt, f) row per alert into ``alerts_out``;
    returns (rows, alerts) counts (alerts may exceed ``alerts_out``'s length:
    then the caller runs again with a larger buffer)."""
    st, cf, tn = S[0], C[0], T[0]
    width = ROW_FIXED + cf.n
    ng, ns, ne, nk = gyro_t.shape[0], servo_t.shape[0], ev_t.shape[0], esc_t.shape[0]
    gi = si = ei = ki = 0
    rows = 0
    nal = 0
    inf = np.inf
    while gi < ng or si < ns or ei < ne or ki < nk:
        tg = gyro_t[gi] if gi < ng else inf
        ts = servo_t[si] if si < ns else inf
        te = ev_t[ei] if ei < ne else inf
        tk = esc_t[ki] if ki < nk else inf
        if te <= tg and te <= ts and te <= tk:
            k = ev_kind[ei]
            if k == EV_ARMED:
                on_armed(st, ev_val[ei, 0] != 0.0)
            elif k == EV_CLOCK_RESET:
                on_clock_reset(st)
            elif k == EV_ESC_PARAM:
                on_param(st, int(ev_val[ei, 0]), ev_val[ei, 1])
            elif k == EV_BATTERY:
                on_battery(st, cf, tn, te, ev_val[ei, 0])
            elif k == EV_BATT_PARAM:
                on_batt_param(st, int(ev_val[ei, 0]), ev_val[ei, 1])
            else:
                on_output_function(st, cf, int(ev_val[ei, 0]), ev_val[ei, 1])
            ei += 1
        elif tk <= tg and tk <= ts:
            on_esc(st, cf, tn, tk, esc_rpm[ki])
            ki += 1
        elif ts < tg:
            on_servo(st, cf, tn, ts, servo[si])
            si += 1
        else:
            code = on_gyro(st, cf, tn, tg, gyro[gi, 0], gyro[gi, 1], gyro[gi, 2])
            gi += 1
            if code < 0:
                continue
            for c in range(width):
                out[rows, c] = st.row[c]
            rows += 1
            if code > 0:
                if nal < alerts_out.shape[0]:
                    warn = code == A_UNLOADED or code == A_RPM_MISMATCH
                    alerts_out[nal, AL_T] = tg
                    alerts_out[nal, AL_CODE] = code
                    alerts_out[nal, AL_STATUS] = st.status
                    alerts_out[nal, AL_ROTOR] = st.rp_al_rotor if warn else st.al_rotor
                    alerts_out[nal, AL_ALT] = 0 if warn else st.al_alt
                    alerts_out[nal, AL_F] = st.rp_al_f if warn else st.al_f
                nal += 1
    return rows, nal


@njit
def _init(S, C):
    detector_init(S[0], C[0])


@njit
def _gyro(S, C, T, t, wx, wy, wz):
    return on_gyro(S[0], C[0], T[0], t, wx, wy, wz)


@njit
def _servo(S, C, T, t, pwm):
    on_servo(S[0], C[0], T[0], t, pwm)


@njit
def _armed(S, armed):
    on_armed(S[0], armed)


@njit
def _esc(S, C, T, t, rpm):
    on_esc(S[0], C[0], T[0], t, rpm)


@njit
def _clock_reset(S):
    on_clock_reset(S[0])


@njit
def _param(S, key, value):
    return on_param(S[0], key, value)


@njit
def _output_function(S, C, output, value):
    return on_output_function(S[0], C[0], output, value)


@njit
def _battery(S, C, T, t, volts):
    return on_battery(S[0], C[0], T[0], t, volts)


@njit
def _batt_param(S, key, value):
    return on_batt_param(S[0], key, value)


def compile_steps(S: np.ndarray, C: np.ndarray, T: np.ndarray) -> None:
    """Call every compiled entry point once on a copy of ``S`` (with the argument
    types of real use), so that compilation, or loading it from the cache,
    happens here and not in the middle of a flight."""
    s = S.copy()
    _init(s, C)
    _servo(s, C, T, 0.0, np.zeros(16))
    _esc(s, C, T, 0.005, np.zeros(16))
    _gyro(s, C, T, 0.01, 0.0, 0.0, 0.0)
    _armed(s, True)
    _param(s, 0, 1000.0)
    _output_function(s, C, 0, 33.0)
    _battery(s, C, T, 0.02, 16.0)
    _batt_param(s, 0, 16.8)
    _clock_reset(s)
    run_batch(s, C, T, np.zeros(1), np.zeros((1, 3)), np.zeros(1), np.zeros((1, 16)), np.zeros(0),
              np.zeros(0, dtype=np.int64), np.zeros((0, 2)), np.zeros((1, ROW_FIXED + NMAX)), np.zeros((1, AL_WIDTH)),
              np.zeros(1), np.zeros((1, 16)))


_compiled = False


def warm() -> float:
    """Compile (or load from the cache) every detector step now; returns the seconds
    it took.  A fresh install compiles once (~15-30 s), later runs load in ~0.4 s."""
    tn = Tuning()
    S = new_record(STATE_DTYPE)
    return warm_up(lambda: compile_steps(S, detector_config(load_vehicle("quad-x-450"), tn), tuning_record(tn)))


def _ensure_compiled(S, C, T) -> None:
    """Make sure the steps are compiled before a Detector runs.  With a warm cache only
    ``_init`` is loaded here and each other entry point loads (~20 ms) on its first
    call, so a batch run loads just the batch loop; a cold cache (``_init`` had to be
    compiled) compiles every step now, with the notice, not in the middle of a flight.
    The live monitor loads them all at its start (:func:`warm`)."""
    global _compiled
    if not _compiled:
        def load() -> None:
            _init(S.copy(), C)
            stats = getattr(_init, "stats", None)          # None: numba's JIT disabled
            if stats is None or any(stats.cache_misses.values()):
                compile_steps(S, C, T)
        warm_up(load)
        _compiled = True


# --------------------------------------------------------------- Python face
@dataclass
class Step:
    """What one gyro sample produced (arrays are copies; safe to keep)."""

    t_s: float
    status: Status
    rotor: int            # 1-based, 0 = none
    f_hat: np.ndarray     # (n,), 1 = healthy
    w: np.ndarray         # (3,) rad/s^2, extended state
    k: np.ndarray         # (3,) eq (13)
    l: np.ndarray         # (3,) eq (14)
    eps: np.ndarray       # (3,) rad/s
    z: float              # the strongest test, in sigmas of the fast test's scale (z_threshold = its line)
    z_axis: np.ndarray    # (3,) per-axis normalised residual
    f_sigma: float        # 1-sigma uncertainty of the faulty rotor's f-hat
    alt_rotor: int = 0    # 1-based second candidate when ambiguous

    @staticmethod
    def from_row(row: np.ndarray, n: int) -> "Step":
        t, st, rot, fh, w, k, l, eps, z, za, fs, alt = _step_fields(n)  # noqa: E741
        return Step(float(row[t]), STATUS_BY_CODE[int(row[st])], int(row[rot]), row[fh].copy(), row[w].copy(),
                    row[k].copy(), row[l].copy(), row[eps].copy(), float(row[z]), row[za].copy(), float(row[fs]),
                    int(row[alt]))


@lru_cache(maxsize=None)
def _step_fields(n: int) -> tuple:
    """The row positions of :class:`Step`'s fields, in its order (from :func:`row_layout`)."""
    c = row_layout(n)
    return tuple(c[name] for name in ("t_s", "status", "rotor", "f_hat", "w", "k", "l", "eps", "z", "z_axis",
                                      "f_sigma", "alt_rotor"))


class History:
    """Per-step rows of a whole run, grown in chunks (for reports and plots)."""

    def __init__(self, n_motors: int):
        self.n = n_motors
        self.width = row_width(n_motors)
        self._rows: list[np.ndarray] = []
        self._buf = np.empty((4096, self.width))
        self._i = 0

    def append_row(self, row: np.ndarray) -> None:
        if self._i == len(self._buf):
            self._rows.append(self._buf)
            self._buf = np.empty_like(self._buf)
            self._i = 0
        self._buf[self._i] = row[:self.width]
        self._i += 1

    def extend(self, rows: np.ndarray) -> None:
        if self._i:
            self._rows.append(self._buf[:self._i])
            self._buf = np.empty_like(self._buf)
            self._i = 0
        self._rows.append(rows)

    def __len__(self) -> int:
        return sum(len(r) for r in self._rows) + self._i

    def arrays(self) -> dict[str, np.ndarray]:
        """Column arrays: t_s, status (codes), rotor, z, f_sigma, f_hat (N,n), w, k, l, eps, z_axis (N,3)."""
        parts = self._rows + ([self._buf[: self._i]] if self._i else [])
        if len(parts) == 1:
            a = parts[0]       # one block (a whole log run at once): no copy of what may be 100s of MB
        else:
            a = np.concatenate(parts) if parts else np.empty((0, self.width))
        return history_columns(a, self.n)


def history_columns(a: np.ndarray, n: int) -> dict[str, np.ndarray]:
    """Split history rows (N, row_width(n)), the layout the steps write, into columns by
    name (:data:`ROW_FIELDS`); one row (row_width(n),) gives one value per field."""
    layout = row_layout(n)
    out = {}
    for name in ROW_FIELDS:
        v = a[..., layout[name]]
        out[name] = v.astype(int) if name in _INT_FIELDS else v
    return out


@dataclass
class Counters:
    gyro: int = 0
    servo: int = 0
    gyro_dropped_nonfinite: int = 0
    gyro_dropped_order: int = 0
    resets: int = 0
    params_applied: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"gyro": self.gyro, "servo": self.servo, "gyro_dropped_nonfinite": self.gyro_dropped_nonfinite,
                "gyro_dropped_order": self.gyro_dropped_order, "resets": self.resets}


def _events(events: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Event samples -> (t, kind, values) arrays for :func:`run_batch`."""
    t, k, v = [], [], []
    for ev in events:
        if isinstance(ev, ArmedSample):
            t.append(ev.t_s), k.append(EV_ARMED), v.append((1.0 if ev.armed else 0.0, 0.0))
        elif isinstance(ev, ClockReset):
            t.append(ev.t_s), k.append(EV_CLOCK_RESET), v.append((0.0, 0.0))
        elif isinstance(ev, BatterySample):
            t.append(ev.t_s), k.append(EV_BATTERY), v.append((float(ev.volts), 0.0))
        elif isinstance(ev, ParamSample):
            kk = param_event(ev.name)
            if kk is None:
                continue  # not a parameter the detector uses
            t.append(ev.t_s), k.append(kk[0]), v.append((float(kk[1]), float(ev.value)))
        else:
            raise TypeError(f"unsupported event {type(ev).__name__}")
    return (np.array(t, dtype=float), np.array(k, dtype=np.int64), np.array(v, dtype=float).reshape(-1, 2))


class Detector:
    """Follow one vehicle: feed it :data:`~mavfdi.samples.Sample` objects in time order.

    ``feed`` returns a :class:`Step` for each gyro sample (None otherwise);
    ``feed_gyro`` / ``feed_servo`` are the allocation-free forms the live
    monitor uses.  ``alerts`` collects :class:`~mavfdi.alerts.Alert` on status
    changes; ``history`` (when ``keep_history``) keeps every step for reports.
    ``run_arrays`` runs a whole log in compiled code, with the same steps.

    ``observer``: "adaptive-stw" (the paper's, default), or a baseline of
    :mod:`mavfdi.baselines`: "linear-eso" (``observer_params``
    ``linear_omega_o``) or "fixed-stw" (``fixed_L``, or ``k`` and ``l``).
    """

    def __init__(self, vehicle: Vehicle, tuning: Tuning | None = None, *, keep_history: bool = True,
                 observer: str = "adaptive-stw", observer_params: dict | None = None,
                 hover_omega2: float | None = None):
        self.vehicle = vehicle
        self.tuning = tuning or Tuning()
        self.n = vehicle.n_motors
        self._observer = (observer, observer_params)
        self.hover_omega2, self.hover_source = hover_of(vehicle, self.tuning, hover_omega2)
        self._c = detector_config(vehicle, self.tuning, observer, observer_params, hover_omega2)
        self._t = tuning_record(self.tuning)
        self._s = new_record(STATE_DTYPE)
        _ensure_compiled(self._s, self._c, self._t)
        _init(self._s, self._c)
        self._row = self._s["row"][0]          # a view: the last step's row
        self.alerts: list[Alert] = []
        self.history = History(self.n) if keep_history else None
        self.params_applied: dict[str, float] = {}
        self.n_steps = 0

    # ------------------------------------------------------------ state
    @property
    def status(self) -> Status:
        return STATUS_BY_CODE[int(self._s["status"][0])]

    @property
    def status_code(self) -> int:
        return int(self._s["status"][0])

    @property
    def last(self) -> Step | None:
        """The last step (None before the first)."""
        return Step.from_row(self._row, self.n) if self.n_steps else None

    @property
    def last_row(self) -> np.ndarray:
        """The last step's history row (a view: copy to keep)."""
        return self._row

    @property
    def f_hat(self) -> np.ndarray:
        """The last step's f-hat (n,), a view: copy to keep."""
        return self._row[row_layout(self.n)["f_hat"]]

    @property
    def start_trim(self) -> dict | None:
        """The trim learned at the start read as a loss that was already there
        (:func:`mavfdi.isolation.start_trim_fit`): ``None`` until the first learning
        ends; then ``{"motor": None}`` or the motor (1-based) and its f from the roll/pitch
        trim and from the yaw trim."""
        s = self._s[0]
        if not bool(s["trim_done"]):
            return None
        i = int(s["trim_rotor"])
        if i < 0:
            return {"motor": None}
        return {"motor": i + 1, "f": round(1.0 - float(s["trim_theta"]), 3),
                "f_yaw": round(1.0 - float(s["trim_theta_yaw"]), 3)}

    @property
    def trim_spread(self) -> dict | None:
        """How far this vehicle's trim wandered in healthy flight, as the detector learned it
        (:func:`mavfdi.isolation.drift_update`): per motor the 1-sigma of f that drift
        explains at the mean rotor input the trim was learned at, its time scale (s, None
        when it cannot be read), the healthy flight it was learned from (s) and the weight
        the prior still has (0-1).  None before the first learning ends."""
        s = self._s[0]
        if not bool(s["baseline_ready"]):
            return None
        tn = self.tuning
        var_t, var_dt = s["var_t"].copy(), s["var_dt"].copy()
        sd = drift_spread(self.vehicle.B, float(s["um0"]), var_t, s["var_s"] + self._c[0]["sigma_floor"] ** 2)
        learned = float(s["drift_s"])
        taus = []
        for j in range(2):          # roll and pitch: the axes a rotor's loss reads on most
            ratio = var_dt[j] / (2.0 * var_t[j]) if var_t[j] > 0 else 1.0
            if 0.0 < ratio < 0.95:
                taus.append(-tn.drift_lag_s / np.log(1.0 - ratio))
        return {"motor_f_sd": [round(float(x), 3) for x in sd[:self.n]],
                "time_scale_s": round(float(np.median(taus)), 1) if taus and learned > tn.drift_tau_s else None,
                "learned_s": round(learned, 1),
                "prior_weight": round(tn.drift_prior_s / (tn.drift_prior_s + learned), 2)
                if tn.drift_prior_s > 0 else 0.0}

    @property
    def counters(self) -> Counters:
        s = self._s[0]
        return Counters(int(s["n_gyro"]), int(s["n_servo"]), int(s["n_nonfinite"]), int(s["n_order"]),
                        int(s["n_resets"]), dict(self.params_applied))

    def state(self, name: str):
        """A field of the compiled state record (copy), for tests and studies."""
        v = self._s[name][0]
        return v.copy() if isinstance(v, np.ndarray) else v.item()

    # ----------------------------------------------------------- inputs
    def set_param(self, name: str, value: float) -> bool:
        """Apply a parameter the steps use: MOT_* (True if it changed the ESC map;
        MOT_BAT_VOLT_MAX/MIN switch the battery voltage compensation),
        MOT_THST_HOVER (the hover thrust of a vehicle whose file gives no mass) or
        SERVOn_FUNCTION (True if it moved one of the vehicle's motor outputs away
        from, or back to, a motor function)."""
        if name == "MOT_THST_HOVER":
            return self._set_hover(value)
        kk = param_event(name)
        if kk is None:
            return False
        kind, key = kk
        if kind == EV_OUTPUT_FUNCTION:
            if not _output_function(self._s, self._c, key, float(value)):
                return False
        elif kind == EV_BATT_PARAM:
            if not _batt_param(self._s, key, float(value)):
                return False
            self.vehicle = self.vehicle.with_esc(**{BATT_PARAMS[name]: float(value)})
        else:
            if not _param(self._s, key, float(value)):
                return False
            self.vehicle = self.vehicle.with_esc(**{ESC_PARAMS[name]: float(value)})
        self.params_applied[name] = float(value)
        return True

    def _set_hover(self, value: float) -> bool:
        """MOT_THST_HOVER: the airborne gate and sigma floor follow, unless the mass is known."""
        if (not (math.isfinite(value) and 0.0 < value < 1.0) or self.vehicle.mass_kg is not None
                or self.vehicle.calibration is not None):     # a calibration measured its own hover
            return False
        if self.vehicle.hover_thrust == value:
            return False
        from dataclasses import replace
        self.vehicle = replace(self.vehicle, hover_thrust=float(value))
        self.hover_omega2, self.hover_source = hover_of(self.vehicle, self.tuning)
        fresh = detector_config(self.vehicle, self.tuning, *self._observer)
        for k in ("ground_u", "sigma_floor"):
            self._c[k][0] = fresh[k][0]
        self.params_applied["MOT_THST_HOVER"] = float(value)
        return True

    def feed_gyro(self, t_s: float, wx: float, wy: float, wz: float) -> int:
        """One gyro sample (FRD rad/s).  Returns the step's alert code (0 none, -1
        dropped); the alert itself is appended to ``alerts``."""
        code = _gyro(self._s, self._c, self._t, t_s, wx, wy, wz)
        if code < 0:
            return code
        self.n_steps += 1
        if self.history is not None:
            self.history.append_row(self._row)
        if code > 0:
            self._alert(code, t_s)
        return code

    def feed_servo(self, t_s: float, pwm_us: np.ndarray) -> None:
        """One servo sample: outputs 1..16 (us), float array (16,)."""
        _servo(self._s, self._c, self._t, t_s, pwm_us)

    def feed_esc(self, t_s: float, rpm: np.ndarray) -> None:
        """One ESC telemetry sample: mechanical rpm of outputs 1..16, float array (16,), NaN =
        not reported."""
        _esc(self._s, self._c, self._t, float(t_s), np.asarray(rpm, dtype=float))

    @property
    def rotor_speed(self) -> list[str]:
        """Per motor (in motor order) what its u came from over the steps run so far:
        "ESC telemetry" (fresh rpm in most of them) or "command" (the thrust curve)."""
        s = self._s[0]
        n_steps = float(s["rp_n"])
        used = s["rp_n_rpm"][:self.n]
        return ["ESC telemetry" if n_steps > 0 and u > 0.5 * n_steps else "command" for u in used]

    @property
    def rpm_gain(self) -> list[float | None]:
        """Per motor the gain u_meas / u_cmd learned from its ESC telemetry (None before any)."""
        s = self._s[0]
        return [float(g) if h and np.isfinite(g) else None for g, h in zip(s["rp_gain"][:self.n], s["rp_ghas"][:self.n])]

    @property
    def esc_telemetry_heard(self) -> bool:
        """Whether any ESC telemetry of this vehicle's motors has come."""
        return bool(self._s["rp_any"][0])

    def feed_battery(self, t_s: float, volts: float) -> bool:
        """One battery voltage (V); True if the thrust map uses it (see :func:`on_battery`)."""
        return bool(_battery(self._s, self._c, self._t, float(t_s), float(volts)))

    @property
    def battery_compensation(self) -> bool:
        """True when the thrust map takes the battery voltage (MOT_BAT_VOLT_MAX/MIN set)."""
        vmax, vmin = self._s["batt_par"][0]
        return bool(vmax > 0.0 and vmin < vmax)

    @property
    def battery_voltages_used(self) -> int:
        """How many battery voltages the thrust map has taken so far."""
        return int(self._s["n_batt"][0])

    def steps_taken(self, n: int, code: int, t_s: float) -> None:
        """Account for ``n`` gyro steps that compiled code ran on this detector's state
        (the live monitor's batches, through the same step functions), the last at
        ``t_s`` with alert code ``code``: what :meth:`feed_gyro` does after each step.
        Only for a detector without a history."""
        self.n_steps += n
        if code > 0:
            self._alert(code, t_s)

    def _alert(self, code: int, t_s: float) -> None:
        s = self._s[0]
        if code in RPM_WARNINGS:
            self.alerts.append(make_alert(code, t_s, s["status"], int(s["rp_al_rotor"]), 0, s["rp_al_f"]))
            return
        self.alerts.append(make_alert(code, t_s, s["status"], int(s["al_rotor"]), int(s["al_alt"]), s["al_f"]))

    def feed(self, sample: Sample) -> Step | None:
        if isinstance(sample, GyroSample):
            om = sample.omega_rad_s
            if self.feed_gyro(float(sample.t_s), float(om[0]), float(om[1]), float(om[2])) < 0:
                return None
            return Step.from_row(self._row, self.n)
        if isinstance(sample, ServoSample):
            self.feed_servo(float(sample.t_s), np.asarray(sample.pwm_us, dtype=float))
        elif isinstance(sample, EscSample):
            self.feed_esc(sample.t_s, sample.rpm)
        elif isinstance(sample, ArmedSample):
            _armed(self._s, bool(sample.armed))
        elif isinstance(sample, ParamSample):
            self.set_param(sample.name, sample.value)
        elif isinstance(sample, BatterySample):
            self.feed_battery(sample.t_s, sample.volts)
        elif isinstance(sample, ClockReset):
            _clock_reset(self._s)
        return None

    def run(self, samples) -> "Detector":
        """Feed a whole iterable of samples, one by one; returns self."""
        for s in samples:
            self.feed(s)
        return self

    def run_arrays(self, arrays: SampleArrays) -> "Detector":
        """Feed a whole log at once, in compiled code (the same steps as :meth:`feed`,
        in the order of :meth:`SampleArrays.iter_samples`); returns self."""
        if self.history is None:
            raise ValueError("run_arrays keeps the history: make the Detector with keep_history=True")
        ng = len(arrays.gyro_t)
        out = np.empty((ng, row_width(self.n)))
        hov = [e.value for e in arrays.events if isinstance(e, ParamSample) and e.name == "MOT_THST_HOVER"]
        if hov:
            self._set_hover(hov[0])      # a log states it once, at its start
        ev_t, ev_k, ev_v = _events(arrays.events)
        gyro_t = np.ascontiguousarray(arrays.gyro_t, dtype=float)
        gyro = np.ascontiguousarray(arrays.gyro, dtype=float).reshape(ng, 3)
        servo_t = np.ascontiguousarray(arrays.servo_t, dtype=float)
        servo = np.ascontiguousarray(arrays.servo, dtype=float).reshape(len(servo_t), 16)
        esc_t = np.ascontiguousarray(getattr(arrays, "esc_t", np.zeros(0)), dtype=float)
        esc_rpm = np.ascontiguousarray(getattr(arrays, "esc_rpm", np.zeros((0, 16))), dtype=float).reshape(-1, 16)
        cap = 256
        while True:
            snapshot = self._s.copy()
            al = np.empty((cap, AL_WIDTH))
            rows, nal = run_batch(self._s, self._c, self._t, gyro_t, gyro, servo_t, servo, ev_t, ev_k, ev_v,
                                  out, al, esc_t, esc_rpm)
            if nal <= cap:
                break
            self._s[:] = snapshot          # more alerts than room: run again with room for all
            cap = nal
        self.n_steps += rows
        self.history.extend(out[:rows])
        self.alerts.extend(make_alert(int(a[AL_CODE]), float(a[AL_T]), int(a[AL_STATUS]), int(a[AL_ROTOR]),
                                      int(a[AL_ALT]), a[AL_F]) for a in al[:nal])
        return self
