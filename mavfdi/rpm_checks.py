"""Measured rotor speed (ESC telemetry): the model's input, and command-versus-speed checks.

Where the vehicle reports each motor's speed (ArduPilot's ESC_TELEMETRY_x_TO_y or
dataflash ESC, PX4's esc_status: :class:`~mavfdi.samples.EscSample`, mechanical rpm
by output channel), the detector uses it in two ways.

**The model's input.**  Without it, u = Omega^2 comes from the PWM through the
vehicle file's thrust curve (``thrust_expo``, the PWM range, Omega_max), the largest
single source of error in the size of a loss.  With it, each motor's commanded
u is corrected by a gain learned from its speed: g = u_meas / u_cmd, where u_meas =
(rpm 2 pi / 60)^2 and u_cmd is the command's Omega^2 through the same motor lag the
model applies, each low-passed over ``Tuning.rpm_gain_tau_s`` (1 s) at the reports
(the ratio of the means: the mean of the ratio is biased by their fluctuations), and the model runs on
g u_cmd (``Tuning.rpm_mode`` 1).  Telemetry comes at 3-10 Hz while the gyro steps at
25-400 Hz: the gain keeps the command's timing (the model's motor lag on every
servo sample) and takes from the telemetry only what it measures well, the level;
holding the last measured Omega^2 between reports (``rpm_mode`` 2) adds the
telemetry's age (up to 0.1 s at 10 Hz, more than the motor's time constant) as a lag
the model does not have.  ``benchmarks/esc_telemetry.py`` measures both.  A motor's
rpm is *fresh* while newer than the larger of ``rpm_fresh_s`` (0.3 s) and
``rpm_fresh_intervals`` (3) of its own telemetry interval; a motor whose rpm is stale
or absent runs on its command as before, and so does one whose gain lies outside
``rpm_gain_min`` .. ``rpm_gain_max`` (0.25-4: its rpm off by more than a factor 2, a
wrong unit rather than a correction, such as eRPM not divided by the pole pairs).  A fresh report below the not-spinning
threshold is taken as it is (u = u_meas, about 0): a stopped motor gives no thrust,
and the check below names it.

**The checks** (each needs armed, a usable servo sample no older than ``stale_s``,
and fresh rpm; "commanded above idle" is an actuator fraction of at least
``rpm_cmd_min_frac``, 0.1 of the way from MOT_SPIN_MIN to MOT_SPIN_MAX, so an idling,
disarmed or landed vehicle is never judged):

* **not spinning** -- ``rpm_stall_n`` (2) fresh reports in a row below
  ``rpm_stall_frac`` (15 %) of the speed the command gives (vehicle file's curve,
  motor lag): a command-level fault (:data:`~mavfdi.command_checks.CC_NOT_SPINNING`),
  CRITICAL at once, ``FDI: motor 2 not spinning (command 1650 us, 0 rpm)``; at 10 Hz
  telemetry within about 0.1 s of the first report at zero.  Two reports, not one:
  ArduPilot sends 0 rpm for an ESC whose rpm is briefly missing while its other
  telemetry is fresh.
* **unloaded** -- its speed ratio (rpm / the speed its command gives, low-passed over
  ``rpm_ratio_tau_s``) above the other motors' median by ``rpm_unloaded_frac`` (3 %)
  for ``rpm_unloaded_s`` (3 s) while airborne: a propeller damaged or lost unloads
  its motor, which spins faster for the same command (the thrust curve's own error
  is common to all motors, so the comparison is against the others).  WARNING
  ``FDI: motor 3 unloaded: 9% fast, prop damaged?``.
* **far from its command** -- the ratio off 1 by more than ``rpm_mismatch_frac``
  (20 %) and off the others' median by half that, for ``rpm_mismatch_s`` (2 s) while
  airborne: WARNING ``FDI: motor 2 spins 25% slow for its command``.

Each warning once per motor and kind until disarm or a clock reset.  All of it is
compiled (:mod:`mavfdi.jit`) over the fields of :data:`STATE_FIELDS` in the
detector's state record: :func:`rpm_on_esc` on every ESC sample,
:func:`rpm_servo` on every servo sample, :func:`rpm_step` on every gyro step.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import NMAX, njit

#: rpm -> rad/s
RPM_TO_RAD_S = 2.0 * math.pi / 60.0

_VN = ("f8", (NMAX,))
_IN = ("i8", (NMAX,))
#: ESC telemetry state (n-vectors padded to NMAX, motors in the vehicle's order).
STATE_FIELDS = [
    # last report per motor: rpm, time, has one, the telemetry's mean interval (s); any report ever
    ("rp_rpm", *_VN), ("rp_t", *_VN), ("rp_has", *_IN), ("rp_iv", *_VN), ("rp_any", "b1"),
    # the gain u_meas / u_cmd (the ratio of their low-passed values, which fluctuations of
    # either do not bias as the mean of the ratio would), has one, time of its last update
    ("rp_gain", *_VN), ("rp_ghas", *_IN), ("rp_gt", *_VN), ("rp_gm", *_VN), ("rp_gc", *_VN),
    # the command's Omega^2 through the motor lag (no gain), and whether there is one
    ("rp_uc", *_VN), ("rp_uc_has", "b1"),
    # the last servo sample's PWM (us) and actuator fraction per motor
    ("rp_pwm", *_VN), ("rp_act", *_VN),
    # reports in a row below the not-spinning threshold while commanded above idle
    ("rp_low", *_IN),
    # speed ratio rpm / expected (low-passed rpm over low-passed expected); has one; time of
    # its last update
    ("rp_ratio", *_VN), ("rp_rhas", *_IN), ("rp_rt", *_VN), ("rp_rm", *_VN), ("rp_re", *_VN),
    # seconds the mismatch / unloaded conditions have held; warned (bit 1 mismatch, 2 unloaded)
    ("rp_mis_s", *_VN), ("rp_unl_s", *_VN), ("rp_warned", *_IN),
    # a warning to send: its alert code (0 none), motor (1-based), value
    ("rp_al_code", "i8"), ("rp_al_rotor", "i8"), ("rp_al_f", "f8"),
    # this step's model input per motor, and whether it came from the telemetry (0/1);
    # steps that ran with rpm, per motor, and steps counted
    ("rp_uin", *_VN), ("rp_src", *_IN), ("rp_n_rpm", *_VN), ("rp_n", "f8"),
]


@njit
def rpm_init(st):
    """A new detector: no telemetry heard."""
    for i in range(NMAX):
        st.rp_has[i] = 0
        st.rp_ghas[i] = 0
        st.rp_gain[i] = 1.0
        st.rp_iv[i] = 0.0
        st.rp_n_rpm[i] = 0.0
        st.rp_src[i] = 0
        st.rp_uin[i] = 0.0
        st.rp_pwm[i] = 0.0
        st.rp_act[i] = -1.0
    st.rp_n = 0.0
    st.rp_any = False
    rpm_reset(st)


@njit
def rpm_reset(st):
    """Disarm or clock reset: forget the checks' evidence and warnings (the learned gains
    stay: they are the motors', not the flight's)."""
    for i in range(NMAX):
        st.rp_low[i] = 0
        st.rp_rhas[i] = 0
        st.rp_mis_s[i] = 0.0
        st.rp_unl_s[i] = 0.0
        st.rp_warned[i] = 0
    st.rp_uc_has = False
    st.rp_al_code = 0


@njit
def rpm_clock_reset(st):
    """A clock reset: the reports' times are on the old clock."""
    for i in range(NMAX):
        st.rp_has[i] = 0
    rpm_reset(st)


@njit
def rpm_fresh(st, tn, t, i):
    """Motor ``i``'s rpm is fresh at ``t``."""
    if st.rp_has[i] == 0:
        return False
    lim = max(tn.rpm_fresh_s, tn.rpm_fresh_intervals * st.rp_iv[i])
    return t - st.rp_t[i] <= lim and t >= st.rp_t[i] - 1e-9


@njit
def _expected_rpm(st, i):
    return math.sqrt(max(st.rp_uc[i], 0.0)) / RPM_TO_RAD_S


@njit
def rpm_commanded(st, tn, i):
    """Motor ``i`` is commanded above idle (a usable servo sample, armed)."""
    return st.armed and st.pwm_valid and st.rp_act[i] >= tn.rpm_cmd_min_frac


@njit
def rpm_servo(st, cf, tn, pwm_all, act_of):
    """A servo sample: keep each motor's PWM and actuator fraction (``act_of[i]``)."""
    for i in range(cf.n):
        st.rp_pwm[i] = float(pwm_all[cf.servo_idx[i]])
        st.rp_act[i] = act_of[i]


@njit
def rpm_on_esc(st, cf, tn, t, rpm_all):
    """An ESC sample at ``t``: ``rpm_all`` (16,) mechanical rpm by output channel, NaN =
    not in this sample.  Updates each reported motor's rpm, gain, ratio and stall count."""
    n = cf.n
    servo_ok = st.has_ts and t - st.t_servo <= tn.stale_s
    for i in range(n):
        r = float(rpm_all[cf.servo_idx[i]])
        if not math.isfinite(r) or r < 0.0:
            continue
        st.rp_any = True
        if st.rp_has[i] != 0:
            dt = t - st.rp_t[i]
            if dt > 0.0:
                st.rp_iv[i] = dt if st.rp_iv[i] <= 0.0 else st.rp_iv[i] + 0.2 * (min(dt, 2.0) - st.rp_iv[i])
        else:
            dt = 0.0
        st.rp_rpm[i] = r
        st.rp_t[i] = t
        st.rp_has[i] = 1
        judged = servo_ok and st.rp_uc_has and rpm_commanded(st, tn, i)
        if not judged:
            st.rp_low[i] = 0
            continue
        er = _expected_rpm(st, i)
        if er <= 0.0:
            st.rp_low[i] = 0
            continue
        # against the speed the command gives on this vehicle: the model's, times the other
        # motors' common scale when that is known (a model with another Omega_max)
        mg = _median_gain(st, n, i) if n >= 3 else np.nan
        scale = math.sqrt(mg) if mg == mg and mg > 0.0 and not tn.rpm_gain_min <= mg <= tn.rpm_gain_max else 1.0
        if r < tn.rpm_stall_frac * er * scale:
            st.rp_low[i] += 1
            continue                           # a stopped motor teaches no gain
        st.rp_low[i] = 0
        # the gain u_meas / u_cmd (both through the motor's lag)
        um = (r * RPM_TO_RAD_S) ** 2
        if st.rp_ghas[i] == 0:
            st.rp_gm[i] = um
            st.rp_gc[i] = st.rp_uc[i]
            st.rp_ghas[i] = 1
        else:
            a = min(1.0, max(t - st.rp_gt[i], 0.0) / tn.rpm_gain_tau_s)
            st.rp_gm[i] += a * (um - st.rp_gm[i])
            st.rp_gc[i] += a * (st.rp_uc[i] - st.rp_gc[i])
        st.rp_gain[i] = st.rp_gm[i] / st.rp_gc[i] if st.rp_gc[i] > 0.0 else np.nan
        st.rp_gt[i] = t
        # the speed ratio for the slower checks, while airborne
        if st.airborne:
            if st.rp_rhas[i] == 0:
                st.rp_rm[i] = r
                st.rp_re[i] = er
                st.rp_rhas[i] = 1
            else:
                a = min(1.0, max(t - st.rp_rt[i], 0.0) / tn.rpm_ratio_tau_s)
                st.rp_rm[i] += a * (r - st.rp_rm[i])
                st.rp_re[i] += a * (er - st.rp_re[i])
            st.rp_ratio[i] = st.rp_rm[i] / st.rp_re[i]
            st.rp_rt[i] = t


@njit
def rpm_not_spinning(st, cf, tn, t, i):
    """Motor ``i`` is commanded above idle and its fresh rpm says it does not spin."""
    return (st.rp_low[i] >= tn.rpm_stall_n and rpm_fresh(st, tn, t, i) and rpm_commanded(st, tn, i)
            and st.has_ts and t - st.t_servo <= tn.stale_s)


@njit
def _median_except(x, have, n, i):
    """Median of ``x[j]`` over the motors j != ``i`` with ``have[j]`` and a value (NaN with none)."""
    buf = np.empty(n)
    k = 0
    for j in range(n):
        if j != i and have[j] != 0 and x[j] == x[j]:
            v = x[j]
            m = k
            while m > 0 and buf[m - 1] > v:
                buf[m] = buf[m - 1]
                m -= 1
            buf[m] = v
            k += 1
    if k == 0:
        return np.nan
    h = k // 2
    return buf[h] if k % 2 else 0.5 * (buf[h - 1] + buf[h])


@njit
def _median_others(st, n, i):
    """Median of the other motors' speed ratios (NaN with none)."""
    return _median_except(st.rp_ratio, st.rp_rhas, n, i)


@njit
def _median_gain(st, n, i):
    """Median of the gains of the motors other than ``i`` (all with ``i`` = -1) that have
    one (NaN with none): the vehicle's common speed scale against its model."""
    return _median_except(st.rp_gain, st.rp_ghas, n, i)


@njit
def rpm_step(st, cf, tn, t, dt, a_unloaded, a_mismatch):
    """One gyro step: the lagged command, each motor's model input (``rp_uin``, from the
    telemetry where fresh: ``rp_src``) and the slower checks' timers; queues a warning
    (``rp_al_code`` = ``a_unloaded`` / ``a_mismatch``) when one is due."""
    n = cf.n
    if not st.rp_any:                      # no telemetry heard: every motor on its command
        for i in range(n):
            st.rp_uin[i] = st.u_cmd[i]
            st.rp_src[i] = 0
        return
    if not st.has_ucmd:
        return
    if not st.rp_uc_has or dt <= 0.0 or dt > tn.stale_s or not cf.tau_m > 0:
        for i in range(n):
            st.rp_uc[i] = st.u_cmd[i]
        st.rp_uc_has = True
    else:
        cm = 1.0 - math.exp(-dt / cf.tau_m)
        for i in range(n):
            st.rp_uc[i] += cm * (st.u_cmd[i] - st.rp_uc[i])
    mode = int(tn.rpm_mode)
    # the vehicle's common scale: a model whose rotor speeds are not the vehicle's (no vehicle
    # file: the default's Omega_max) has every gain off by one factor, which is no correction:
    # then each motor takes its gain relative to the others' median (the speed differences
    # between motors only)
    med = _median_gain(st, n, -1) if n >= 3 else np.nan
    common = 1.0
    if med == med and not tn.rpm_gain_min <= med <= tn.rpm_gain_max:
        common = med
    for i in range(n):
        st.rp_uin[i] = st.u_cmd[i]
        st.rp_src[i] = 0
        if mode == 0 or not rpm_fresh(st, tn, t, i):
            continue
        g = st.rp_gain[i] / common
        if st.rp_low[i] > 0 or mode == 2:
            st.rp_uin[i] = (st.rp_rpm[i] * RPM_TO_RAD_S) ** 2 / common
            st.rp_src[i] = 2 if mode == 2 else 3   # 2: held as measured, 3: a stopped motor
        elif st.rp_ghas[i] != 0 and tn.rpm_gain_min <= g <= tn.rpm_gain_max:
            # (a gain outside its bounds is no correction but a wrong unit, e.g. eRPM not
            # divided by the pole pairs: the command is used, the checks still see the speed)
            st.rp_uin[i] = st.u_cmd[i] * g
            st.rp_src[i] = 1
    # the slower checks (airborne, armed, fresh, commanded above idle)
    if not (st.armed and st.airborne and st.has_ts and t - st.t_servo <= tn.stale_s):
        for i in range(n):
            st.rp_mis_s[i] = 0.0
            st.rp_unl_s[i] = 0.0
        return
    for i in range(n):
        ok = st.rp_rhas[i] != 0 and rpm_fresh(st, tn, t, i) and rpm_commanded(st, tn, i)
        if not ok:
            st.rp_mis_s[i] = 0.0
            st.rp_unl_s[i] = 0.0
            continue
        ri = st.rp_ratio[i]
        med = _median_others(st, n, i) if n >= 3 else np.nan
        rel = ri / med - 1.0 if med == med and med > 0 else np.nan
        # (a motor 2 x off the others is a wrong unit on its ESC, not a propeller)
        if rel == rel and tn.rpm_unloaded_frac < rel < 1.0:
            st.rp_unl_s[i] += dt
        else:
            st.rp_unl_s[i] = 0.0
        # far from what the command gives on this vehicle: the model's speed, times the others'
        # common scale when the model's rotor speeds are not the vehicle's
        ref = 1.0
        if med == med and med > 0 and not 0.5 <= med <= 2.0:
            ref = med
        far = abs(ri / ref - 1.0) > tn.rpm_mismatch_frac and (rel != rel or abs(rel) > 0.5 * tn.rpm_mismatch_frac)
        far = far and (rel != rel or -0.5 < rel < 1.0)
        if far:
            st.rp_mis_s[i] += dt
        else:
            st.rp_mis_s[i] = 0.0
        if st.rp_al_code != 0:
            continue
        if st.rp_unl_s[i] >= tn.rpm_unloaded_s and (st.rp_warned[i] & 2) == 0:
            st.rp_warned[i] |= 2
            st.rp_al_code = a_unloaded
            st.rp_al_rotor = i + 1
            st.rp_al_f = rel
        elif st.rp_mis_s[i] >= tn.rpm_mismatch_s and (st.rp_warned[i] & 1) == 0:
            st.rp_warned[i] |= 1
            st.rp_al_code = a_mismatch
            st.rp_al_rotor = i + 1
            st.rp_al_f = ri / ref - 1.0


@njit
def rpm_count(st, cf):
    """Count one running step's input source per motor (for the report)."""
    st.rp_n += 1.0
    for i in range(cf.n):
        if st.rp_src[i] != 0:
            st.rp_n_rpm[i] += 1.0
