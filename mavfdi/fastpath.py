r"""Accelerated batch kernel: :class:`~mavfdi.monitor.Detector` over a whole :class:`~mavfdi.samples.SampleArrays`.

The pure-Python :class:`Detector` steps a few thousand gyro samples per
second, which makes the observer, not the log reader, the bottleneck of
``mavfdi analyze``.  :func:`run` is a line-by-line port of the per-sample
algorithm of ``monitor.py``, ``observer.py``, ``isolation.py`` (and the
observers of ``baselines.py``) to one numba-compiled loop: the same merge
order as :meth:`SampleArrays.iter_samples` (events, then servo, gyro before
servo on ties), the same input checks, resets, motor-lag model, implicit-Euler
observer step, baseline learning, weighted single-rotor isolation and
persistence.  It returns the same history arrays as
``Detector.history.arrays()``; :func:`alerts_from_history` replays the
:class:`~mavfdi.alerts.AlertPolicy` over the steps that can change it.
``tests/test_fastpath.py`` checks agreement with the Python Detector to 1e-9
on healthy, faulty, low-rate, stale-gap, disarm, clock-reset, MOT_* parameter
and NaN-gyro flights.

Why numba: the loop is inherently sequential (each step depends on the last),
so numpy vectorisation cannot help; numba is a well-kept accelerator already
used by the simulator and the tlog reader, needs no compiler at install time,
and ``cache=True`` keeps the compiled kernel on disk so that only the first
run pays for compilation.

Floating-point note: the observer and the isolation stage amplify rounding
differences (a 1e-16 change grows to ~1e-3 in f-hat within a few thousand
steps, through the dead zone and the discrete baseline/persistence
decisions), so agreement needs *bit-identical* arithmetic, not just the same
formulas.  The kernel follows the Python expressions' evaluation order, the
gain constants are precomputed with numpy exactly as ``ObserverGains`` writes
them, and the three small matrix products (``B @ u``, ``CW.T @ C``,
``CW.T @ r``) go through BLAS as numpy's do (numba calls scipy's OpenBLAS,
numpy its own; the test checks that they agree on this machine).

Hooking it in: ``analysis.analyze_file`` already calls :func:`run`; for ``monitor.py``, ``Detector.run_arrays(arrays)``
can call ``fastpath.run(self.vehicle, self.tuning, arrays, observer=...)``
when no custom ``observer_factory`` is set and ``keep_history`` is true, then
fill ``self.history`` / ``self.alerts`` / ``self.counters`` from the result.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .alerts import AlertPolicy
from .isolation import STATUS_BY_CODE, STATUS_CODES, Status
from .monitor import ESC_PARAMS, Step, history_columns
from .samples import ArmedSample, ClockReset, ParamSample, SampleArrays
from .tuning import Tuning
from .vehicle import Vehicle

try:
    from numba import njit
except ImportError:  # pragma: no cover - numba is a declared dependency
    def njit(*a, **k):
        return (lambda f: f) if not (a and callable(a[0])) else a[0]

#: observer kinds of the kernel
OBS_ADAPTIVE, OBS_FIXED, OBS_LINEAR = 0, 1, 2
_ESC_KEYS = ("pwm_min", "pwm_max", "spin_min", "spin_max", "thrust_expo")

_S_HEALTHY = STATUS_CODES[Status.HEALTHY]
_S_SUSPECT = STATUS_CODES[Status.SUSPECT]
_S_FAULT = STATUS_CODES[Status.FAULT]
_S_AMBIG = STATUS_CODES[Status.AMBIGUOUS]
_S_STALE = STATUS_CODES[Status.STALE]
_S_LEARNING = STATUS_CODES[Status.LEARNING]
_S_DISARMED = STATUS_CODES[Status.DISARMED]
_S_LOW_RATE = STATUS_CODES[Status.LOW_RATE]
_S_GROUND = STATUS_CODES[Status.GROUND]


@njit(cache=True)
def _thrust_u(pwm, esc, om2):
    """vehicle.pwm_to_omega2 for one motor (EscMap.pwm_to_thrust_fraction)."""
    a = (pwm - esc[0]) / (esc[1] - esc[0])
    r = (a - esc[2]) / (esc[3] - esc[2])
    if r < 0.0:
        r = 0.0
    elif r > 1.0:
        r = 1.0
    e = esc[4]
    return om2 * ((1.0 - e) * r + e * r * r)


@njit(cache=True)
def _argmax_last(x, exclude):
    """isolation._argmax_last: the largest entry, the highest index on ties."""
    best = -1
    for i in range(x.shape[0]):
        if i != exclude and (best < 0 or x[i] >= x[best]):
            best = i
    return best


@njit(cache=True)
def _cond_losses(G, g, named, out):
    """isolation.conditional_losses(G, g, named) into ``out``."""
    n = g.shape[0]
    aa = G[named, named]
    ga = g[named]
    for i in range(n):
        di = G[i, i]
        single = g[i] / (di if di > 0 else np.inf)
        ab = G[named, i]
        det = aa * di - ab * ab
        if i == named:
            out[i] = single
        elif det > 1e-9 * aa * di:
            out[i] = (aa * g[i] - ab * ga) / det
        else:
            out[i] = single


@njit(cache=True)
def _kernel(gyro_t, gyro, servo_t, servo, ev_t, ev_kind, ev_val,
            servo_idx, esc0, om2, tau_m, B, J, sigma_floor, tn,
            obs_kind, op, out, counters):
    """The Detector loop.  tn: tuning floats (see :func:`_tuning_array`); op: observer
    constants (see :func:`_observer_array`); out (N, 5 + n + 16) history rows;
    counters (5,) gyro, servo, dropped_nonfinite, dropped_order, resets.  Returns rows written."""
    n = B.shape[1]
    stale_s, min_gyro_hz, min_servo_hz = tn[0], tn[1], tn[2]
    residual_tau_s, f_tau_s, z_threshold, min_loss = tn[3], tn[4], tn[5], tn[6]
    persist_s, clear_s, ambiguity_ratio, mef = tn[7], tn[8], tn[9], tn[10]
    settle_s, learn_s, baseline_tau_s = tn[11], tn[12], tn[13]
    slow_tau_s, z_slow_threshold, f_slow_tau_s, f_change = tn[14], tn[15], tn[16], tn[17]
    warm_s, learn_gate, ground_u, ground_hold_s = tn[18], tn[19], tn[20], tn[21]
    esc = esc0.copy()
    # ---- detector state
    u_cmd = np.zeros(n)
    has_ucmd = False
    u_lag = np.zeros(n)
    has_ulag = False
    pwm_valid = False
    armed = True
    t_gyro = 0.0
    has_tg = False
    t_servo = 0.0
    has_ts = False
    g_last = 0.0
    g_has_last = False
    g_mean = 0.0
    g_has_mean = False
    s_last = 0.0
    s_has_last = False
    s_mean = 0.0
    s_has_mean = False
    gyro_prev = np.zeros(3)
    has_gprev = False
    acc_f = np.zeros(3)
    has_accf = False
    # ---- observer state
    oh = np.zeros(3)
    w = np.zeros(3)
    eta = np.zeros(3)
    eps = np.zeros(3)
    initialised = False
    # ---- isolator state (baseline kept across resets)
    baseline_ready = False
    learned_s = 0.0
    tau0 = np.zeros(3)
    act0 = np.zeros(3)
    cmd0 = np.zeros(3)
    var_d = sigma_floor * sigma_floor
    var_s = sigma_floor * sigma_floor
    t_run = 0.0
    r_f = np.zeros(3)
    r_s = np.zeros(3)
    has_rf = False
    airborne = False
    low_s = 0.0
    over_s = 0.0
    under_s = 0.0
    G = np.zeros((n, n))
    g = np.zeros(n)
    Gs = np.zeros((n, n))
    gs = np.zeros(n)
    dd = np.zeros(n)
    hh = np.zeros(n)
    dds = np.zeros(n)
    hhs = np.zeros(n)
    since_change = 0.0
    alt_rotor = -1
    has_G = False
    state = _S_LEARNING
    fault_rotor = -1
    nl = 0
    s_sum = np.zeros(3)
    s_sumsq = np.zeros(3)
    s_sum_s = np.zeros(3)
    s_sumsq_s = np.zeros(3)
    s_act = np.zeros(3)
    s_cmd = np.zeros(3)
    # scratch
    kk = np.zeros(3)
    ll = np.zeros(3)
    omega = np.zeros(3)
    f0 = np.zeros(3)
    gyro_now = np.zeros(3)
    tau_cmd = np.zeros(3)
    tau_act = np.zeros(3)
    r = np.zeros(3)
    var = np.zeros(3)
    inv_var = np.zeros(3)
    inv_var_s = np.zeros(3)
    var_w = np.zeros(3)
    rs = np.zeros(3)
    z_axis = np.zeros(3)
    C = np.zeros((3, n))
    CW = np.zeros((3, n))
    theta = np.zeros(n)
    chi2 = np.zeros(n)
    theta_s = np.zeros(n)
    chi2_s = np.zeros(n)
    th_fast = np.zeros(n)
    th_slow = np.zeros(n)
    thb = np.zeros(n)
    chb = np.zeros(n)
    f_hat = np.ones(n)
    pwm = np.zeros(n)
    t = 0.0
    z = 0.0
    f_sigma = 0.0
    res_rotor = -1
    res_alt = -1

    ng, ns, ne = gyro_t.shape[0], servo_t.shape[0], ev_t.shape[0]
    gi = 0
    si = 0
    ei = 0
    row = 0
    inf = np.inf
    while gi < ng or si < ns or ei < ne:
        tg = gyro_t[gi] if gi < ng else inf
        ts = servo_t[si] if si < ns else inf
        te = ev_t[ei] if ei < ne else inf
        kind = -1   # 0 event, 1 servo, 2 gyro
        if te <= tg and te <= ts:
            kind = 0
        elif ts < tg:
            kind = 1
        else:
            kind = 2
        do_reset = False
        if kind == 0:
            k_ev = ev_kind[ei]
            if k_ev == 0:           # ArmedSample
                new_armed = ev_val[ei, 0] != 0.0
                if armed and not new_armed:
                    do_reset = True
                armed = new_armed
            elif k_ev == 1:         # ClockReset
                do_reset = True
            else:                   # ParamSample (pre-filtered: known key, finite value)
                key = int(ev_val[ei, 0])
                val = ev_val[ei, 1]
                ok = True
                if (key == 0 or key == 1) and val <= 0.0:
                    ok = False
                if ok and esc[key] != val:
                    old = esc[key]
                    esc[key] = val
                    if esc[1] <= esc[0] or esc[3] <= esc[2]:
                        esc[key] = old
            ei += 1
        elif kind == 1:
            t = ts
            si += 1
            counters[1] += 1
            # servo_rate.tick
            if s_has_last:
                d = t - s_last
                if d > stale_s:
                    s_has_mean = False
                elif d > 0:
                    if not s_has_mean:
                        s_mean = d
                        s_has_mean = True
                    else:
                        a = min(1.0, d / 1.0)
                        s_mean += a * (d - s_mean)
            s_last = t
            s_has_last = True
            valid = True
            for i in range(n):
                p = float(servo[si - 1, servo_idx[i]])
                pwm[i] = p
                if not (math.isfinite(p) and p > esc[0] and p < 2500.0):
                    valid = False
            pwm_valid = valid
            t_servo = t
            has_ts = True
            if valid:
                for i in range(n):
                    u_cmd[i] = _thrust_u(pwm[i], esc, om2)
                has_ucmd = True
        if kind == 0:
            if do_reset:
                counters[4] += 1
                w[:] = 0.0
                eps[:] = 0.0
                eta[:] = 0.0
                initialised = False
                t_run = 0.0
                has_rf = False
                over_s = 0.0
                under_s = 0.0
                has_G = False
                since_change = 0.0
                state = _S_LEARNING
                fault_rotor = -1
                alt_rotor = -1
                nl = 0
                s_sum[:] = 0.0
                s_sumsq[:] = 0.0
                s_sum_s[:] = 0.0
                s_sumsq_s[:] = 0.0
                s_act[:] = 0.0
                s_cmd[:] = 0.0
                has_ulag = False
                has_gprev = False
                has_accf = False
                if ev_kind[ei - 1] == 1:
                    has_tg = False
                    has_ts = False
                    g_has_last = False
                    g_has_mean = False
                    s_has_last = False
                    s_has_mean = False
            continue
        if kind == 1:
            continue
        # ------------------------------------------------------------ gyro
        t = tg
        gi += 1
        fin = True
        for i in range(3):
            omega[i] = gyro[gi - 1, i]
            if not math.isfinite(omega[i]):
                fin = False
        if not fin:
            counters[2] += 1
            continue
        if has_tg and t <= t_gyro:
            counters[3] += 1
            continue
        counters[0] += 1
        if g_has_last:
            d = t - g_last
            if d > stale_s:
                g_has_mean = False
            elif d > 0:
                if not g_has_mean:
                    g_mean = d
                    g_has_mean = True
                else:
                    a = min(1.0, d / 1.0)
                    g_mean += a * (d - g_mean)
        g_last = t
        g_has_last = True
        dt = t - t_gyro if has_tg else 0.0
        t_gyro = t
        has_tg = True

        status = -1
        if dt > stale_s:
            status = _S_STALE
            g_has_mean = False
            g_last = t
            g_has_last = True
        elif (not has_ts) or t - t_servo > stale_s:
            status = _S_STALE
        elif (not armed) or (not pwm_valid) or (not has_ucmd):
            status = _S_DISARMED
        else:
            ghz = 1.0 / g_mean if (g_has_mean and g_mean != 0.0) else 0.0
            shz = 1.0 / s_mean if (s_has_mean and s_mean != 0.0) else 0.0
            if (g_has_mean and ghz < min_gyro_hz) or (s_has_mean and shz < min_servo_hz):
                status = _S_LOW_RATE
            else:
                um = 0.0
                for i in range(n):
                    um += u_cmd[i]
                um = um / n
                if um >= ground_u:
                    airborne = True
                    low_s = 0.0
                elif um < 0.5 * ground_u:
                    low_s += dt
                    if low_s >= ground_hold_s:
                        airborne = False
                else:
                    low_s = 0.0
                if not airborne:
                    status = _S_GROUND
        emit_none = False
        if status >= 0:
            if initialised or has_ulag:
                counters[4] += 1
                w[:] = 0.0
                eps[:] = 0.0
                eta[:] = 0.0
                initialised = False
                t_run = 0.0
                has_rf = False
                over_s = 0.0
                under_s = 0.0
                has_G = False
                since_change = 0.0
                state = _S_LEARNING
                fault_rotor = -1
                alt_rotor = -1
                nl = 0
                s_sum[:] = 0.0
                s_sumsq[:] = 0.0
                s_sum_s[:] = 0.0
                s_sumsq_s[:] = 0.0
                s_act[:] = 0.0
                s_cmd[:] = 0.0
                has_ulag = False
                has_gprev = False
                has_accf = False
            emit_none = True
        else:
            # motor lag on the input side
            if (not has_ulag) or dt <= 0.0:
                u_lag[:] = u_cmd
                has_ulag = True
            elif tau_m > 0:
                cm = 1.0 - math.exp(-dt / tau_m)
                for i in range(n):
                    u_lag[i] += cm * (u_cmd[i] - u_lag[i])
            else:
                u_lag[:] = u_cmd
            tau_cmd[:] = B @ u_lag              # BLAS, as numpy's B @ u (bit-identical products)
            jw0, jw1, jw2 = J[0] * omega[0], J[1] * omega[1], J[2] * omega[2]
            gyro_now[0] = omega[1] * jw2 - omega[2] * jw1
            gyro_now[1] = omega[2] * jw0 - omega[0] * jw2
            gyro_now[2] = omega[0] * jw1 - omega[1] * jw0
            for j in range(3):
                gm = gyro_now[j] if not has_gprev else 0.5 * (gyro_now[j] + gyro_prev[j])
                f0[j] = (-gm + tau_cmd[j]) / J[j]
            gyro_prev[:] = gyro_now
            has_gprev = True
            if (not initialised) or dt <= 0.0:
                w[:] = 0.0
                eps[:] = 0.0
                eta[:] = 0.0
                oh[:] = omega
                initialised = True
                status = _S_LEARNING
                emit_none = True
            else:
                h = dt
                for j in range(3):
                    ohp = oh[j]
                    e = omega[j] - oh[j] - h * (f0[j] + w[j])
                    if obs_kind == 2:       # linear ESO
                        b1, b2 = op[0, j], op[1, j]
                        ep = e / (1.0 + h * b1 + h * h * b2)
                        oh[j] = omega[j] - ep
                        w[j] = w[j] + h * b2 * ep
                        eps[j] = ep
                    else:
                        if obs_kind == 0:
                            k = eta[j] / op[0, j] + op[1, j] + op[2, j]
                            l = eta[j] / op[3, j] + op[4, j] + op[5, j] + op[6, j]
                        else:
                            k = op[0, j]
                            l = op[1, j]
                        hl = h * h * l
                        ae = abs(e)
                        sg = 1.0 if e > 0 else (-1.0 if e < 0 else 0.0)
                        if ae <= hl:
                            s = e / (hl if hl > 0 else 1.0)
                            ep = 0.0
                        else:
                            s = sg
                            hk = h * k
                            x = 0.5 * (-hk + math.sqrt(hk * hk + 4.0 * max(ae - hl, 0.0)))
                            ep = sg * x * x
                        oh[j] = omega[j] - ep
                        w[j] = w[j] + h * l * s
                        if obs_kind == 0:
                            grow = h * math.sqrt(abs(ep)) / op[7, j] if abs(ep) > op[8, j] else 0.0
                            eta[j] = min(eta[j] + grow, op[9, j])
                        eps[j] = ep
                    acc = (oh[j] - ohp) / dt
                    a = 1.0 - math.exp(-dt / max(residual_tau_s, 1e-6))
                    if not has_accf:
                        acc_f[j] = acc
                    else:
                        acc_f[j] = acc_f[j] + a * (acc - acc_f[j])
                has_accf = True
                for j in range(3):
                    tau_act[j] = J[j] * acc_f[j] + gyro_now[j]
                # ------------------------------------------------ isolator.update
                t_run += dt
                a = 1.0 - math.exp(-dt / residual_tau_s) if residual_tau_s > 0 else 1.0
                a_s = 1.0 - math.exp(-dt / slow_tau_s) if slow_tau_s > 0 else 1.0
                for j in range(3):
                    r_raw = J[j] * w[j] - tau0[j]
                    if not has_rf:
                        r_f[j] = r_raw
                        r_s[j] = r_raw
                    else:
                        r_f[j] = r_f[j] + a * (r_raw - r_f[j])
                        r_s[j] = r_s[j] + a_s * (r_raw - r_s[j])
                has_rf = True
                for j in range(3):
                    r[j] = r_f[j]
                    rs[j] = r_s[j]
                    d1 = abs(tau_act[j] - act0[j])
                    d2 = abs(tau_cmd[j] - cmd0[j])
                    td = d1 if d1 < d2 else d2
                    if math.isnan(d1) or math.isnan(d2):
                        td = np.nan
                    q = mef * td
                    var_w[j] = q * q + sigma_floor[j] * sigma_floor[j]
                    var[j] = var_d[j] + var_w[j]
                    inv_var[j] = 1.0 / var[j]
                    inv_var_s[j] = 1.0 / (var_s[j] + var_w[j])
                    z_axis[j] = abs(r[j]) / math.sqrt(var[j])
                for i in range(n):
                    num = 0.0
                    den = 0.0
                    nums = 0.0
                    dens = 0.0
                    for j in range(3):
                        C[j, i] = B[j, i] * u_lag[i]
                        CW[j, i] = C[j, i] * inv_var[j]
                        num += CW[j, i] * r[j]
                        den += CW[j, i] * C[j, i]
                        cws = C[j, i] * inv_var_s[j]
                        nums += cws * rs[j]
                        dens += cws * C[j, i]
                    num = -num
                    nums = -nums
                    if not den > 0:
                        den = inf
                    if not dens > 0:
                        dens = inf
                    theta[i] = num / den
                    chi2[i] = num * num / den if theta[i] > 0 else 0.0
                    theta_s[i] = nums / dens
                    chi2_s[i] = nums * nums / dens if theta_s[i] > 0 else 0.0
                best_f = _argmax_last(chi2, -1)
                best_s = _argmax_last(chi2_s, -1)
                z_f = math.sqrt(chi2[best_f])
                z_s = math.sqrt(chi2_s[best_s])
                af = 1.0 - math.exp(-dt / f_tau_s) if f_tau_s > 0 else 1.0
                afs = 1.0 - math.exp(-dt / f_slow_tau_s) if f_slow_tau_s > 0 else 1.0
                GCt = CW.T @ C                      # BLAS, as isolation.py's CW.T @ C
                gCt = CW.T @ r
                if not has_G:
                    for i in range(n):
                        g[i] = -gCt[i]
                        gs[i] = g[i]
                        dd[i] = CW[0, i] * C[0, i] + CW[1, i] * C[1, i]
                        hh[i] = -(CW[0, i] * r[0] + CW[1, i] * r[1])
                        dds[i] = dd[i]
                        hhs[i] = hh[i]
                        for m in range(n):
                            G[i, m] = GCt[i, m]
                            Gs[i, m] = GCt[i, m]
                else:
                    since_change += dt
                    afs2 = dt / (f_tau_s + since_change)
                    if afs2 > afs:
                        afs = afs2
                    for i in range(n):
                        gci = -gCt[i]
                        dci = CW[0, i] * C[0, i] + CW[1, i] * C[1, i]
                        hci = -(CW[0, i] * r[0] + CW[1, i] * r[1])
                        g[i] += af * (gci - g[i])
                        dd[i] += af * (dci - dd[i])
                        hh[i] += af * (hci - hh[i])
                        gs[i] += afs * (gci - gs[i])
                        dds[i] += afs * (dci - dds[i])
                        hhs[i] += afs * (hci - hhs[i])
                        for m in range(n):
                            G[i, m] += af * (GCt[i, m] - G[i, m])
                            Gs[i, m] += afs * (GCt[i, m] - Gs[i, m])
                has_G = True
                named = fault_rotor if fault_rotor >= 0 else best_f
                _cond_losses(G, g, named, th_fast)
                _cond_losses(Gs, gs, named, th_slow)
                if dd[named] > 0 and dds[named] > 0:
                    th_fast[named] = hh[named] / dd[named]
                    th_slow[named] = hhs[named] / dds[named]
                lim = f_change if since_change > 4.0 * f_tau_s else 0.5 * f_change
                if abs(th_fast[named] - th_slow[named]) > lim:
                    for i in range(n):
                        gs[i] = g[i]
                        dds[i] = dd[i]
                        hhs[i] = hh[i]
                        th_slow[i] = th_fast[i]
                        for m in range(n):
                            Gs[i, m] = G[i, m]
                    since_change = 0.0
                for i in range(n):
                    th = th_slow[i]
                    if th < -0.5:
                        th = -0.5
                    elif th > 1.0:
                        th = 1.0
                    f_hat[i] = 1.0 - th
                z = z_s if z_s > z_f else z_f
                den_best = 0.0
                for j in range(3):
                    den_best += C[j, best_f] ** 2 * inv_var[j]
                f_sigma = 1.0 / math.sqrt(den_best) if den_best > 0 else inf
                res_status = _S_LEARNING
                res_rotor = -1
                res_alt = -1
                if t_run < settle_s:
                    state = _S_LEARNING
                elif not baseline_ready:
                    nl += 1
                    for j in range(3):
                        s_sum[j] += r[j]
                        s_sumsq[j] += r[j] * r[j]
                        s_sum_s[j] += rs[j]
                        s_sumsq_s[j] += rs[j] * rs[j]
                        s_act[j] += tau_act[j]
                        s_cmd[j] += tau_cmd[j]
                    if t_run >= settle_s + learn_s and nl >= 5:
                        for j in range(3):
                            mean = s_sum[j] / nl
                            mean_s = s_sum_s[j] / nl
                            tau0[j] = mean
                            act0[j] = s_act[j] / nl
                            cmd0[j] = s_cmd[j] / nl
                            v = s_sumsq[j] / nl - mean ** 2
                            var_d[j] = v if v > 0.0 else 0.0
                            v = s_sumsq_s[j] / nl - mean_s ** 2
                            var_s[j] = v if v > 0.0 else 0.0
                            r_f[j] = r[j] - tau0[j]
                            r_s[j] = rs[j] - tau0[j]
                        baseline_ready = True
                        learned_s = 0.0
                else:
                    learned = learn_s + learned_s
                    warm = math.sqrt(warm_s / learned)
                    if not warm > 1.0:
                        warm = 1.0
                    over_f = z_f > z_threshold * warm and theta[best_f] > min_loss
                    slow_ready = t_run >= settle_s + 2.0 * slow_tau_s
                    over_sl = slow_ready and z_s > z_slow_threshold * warm and theta_s[best_s] > min_loss
                    over = over_f or over_sl
                    if over_f or not over_sl:
                        best = best_f
                        for i in range(n):
                            thb[i] = theta[i]
                            chb[i] = chi2[i]
                    else:
                        best = best_s
                        for i in range(n):
                            thb[i] = theta_s[i]
                            chb[i] = chi2_s[i]
                    second = _argmax_last(chb, best) if n > 1 else -1
                    if over:
                        over_s += dt
                        under_s = 0.0
                    else:
                        under_s += dt
                        over_s = 0.0
                    ambiguous = (second >= 0 and chb[second] >= ambiguity_ratio * chb[best]
                                 and thb[second] > min_loss)
                    prev = state
                    if over:
                        if prev == _S_FAULT or prev == _S_AMBIG:
                            pass
                        elif over_s >= persist_s:
                            state = _S_AMBIG if ambiguous else _S_FAULT
                            fault_rotor = best
                            alt_rotor = second if ambiguous else -1
                        else:
                            state = _S_SUSPECT
                    else:
                        if (prev == _S_FAULT or prev == _S_AMBIG) and under_s < clear_s:
                            pass
                        else:
                            state = _S_HEALTHY
                            fault_rotor = -1
                            alt_rotor = -1
                    if (state == _S_HEALTHY and z_f < learn_gate * z_threshold
                            and z_s < learn_gate * z_slow_threshold):
                        learned_s += dt
                        bm = 1.0 - math.exp(-dt / baseline_tau_s)
                        bv = dt / (learn_s + learned_s)
                        if not bv > bm:
                            bv = bm
                        for j in range(3):
                            tau0[j] = tau0[j] + bm * r[j]
                            act0[j] = act0[j] + bm * (tau_act[j] - act0[j])
                            cmd0[j] = cmd0[j] + bm * (tau_cmd[j] - cmd0[j])
                            var_d[j] = var_d[j] + bv * (r[j] * r[j] - var_d[j])
                            var_s[j] = var_s[j] + bv * (rs[j] * rs[j] - var_s[j])
                    res_status = state
                    if state == _S_FAULT or state == _S_AMBIG:
                        res_rotor = fault_rotor
                    elif state == _S_SUSPECT:
                        res_rotor = best
                    if state == _S_AMBIG:
                        res_alt = alt_rotor
                status = res_status
        # ------------------------------------------------------------ emit
        if obs_kind == 0:
            for j in range(3):
                kk[j] = eta[j] / op[0, j] + op[1, j] + op[2, j]
                ll[j] = eta[j] / op[3, j] + op[4, j] + op[5, j] + op[6, j]
        else:
            for j in range(3):
                kk[j] = op[0, j]
                ll[j] = op[1, j]
        o = 5 + n
        out[row, 0] = t
        out[row, 1] = status
        if emit_none:
            out[row, 2] = 0
            out[row, 3] = 0.0
            out[row, 4] = np.nan
            for i in range(n):
                out[row, 5 + i] = 1.0
            for j in range(3):
                out[row, o + 12 + j] = 0.0
            out[row, o + 15] = 0
        else:
            out[row, 2] = res_rotor + 1 if res_rotor >= 0 else 0
            out[row, 3] = z
            out[row, 4] = f_sigma
            for i in range(n):
                out[row, 5 + i] = f_hat[i]
            for j in range(3):
                out[row, o + 12 + j] = z_axis[j]
            out[row, o + 15] = res_alt + 1 if res_alt >= 0 else 0
        for j in range(3):
            out[row, o + j] = w[j]
            out[row, o + 3 + j] = kk[j]
            out[row, o + 6 + j] = ll[j]
            out[row, o + 9 + j] = eps[j]
        row += 1
    return row


def _tuning_array(tn: Tuning, ground_u: float) -> np.ndarray:
    return np.array([tn.stale_s, tn.min_gyro_hz, tn.min_servo_hz, tn.residual_tau_s, tn.f_tau_s,
                     tn.z_threshold, tn.min_loss, tn.persist_s, tn.clear_s, tn.ambiguity_ratio,
                     tn.model_error_frac, tn.settle_s, tn.learn_s, tn.baseline_tau_s,
                     tn.slow_tau_s, tn.z_slow_threshold, tn.f_slow_tau_s, tn.f_change,
                     tn.warm_s, tn.learn_gate, ground_u, tn.ground_hold_s], dtype=float)


def _observer_array(kind: str, tn: Tuning, params: dict | None) -> tuple[int, np.ndarray]:
    """Observer constants (10, 3), computed with numpy exactly as the Python classes do."""
    op = np.ones((10, 3))
    if kind == "adaptive-stw":
        g = tn.observer_gains()
        d, lam = g.delta, g.lam
        op[0] = 2 * d * lam            # eq (13): eta / (2 delta lambda)
        op[1] = 8 * d**3 / lam         #          + 8 delta^3 / lambda
        op[2] = 2 * d                  #          + 2 delta
        op[3] = 2 * lam                # eq (14): eta / (2 lambda)
        op[4] = 8 * d**4 / lam         #          + 8 delta^4 / lambda
        op[5] = lam / 2                #          + lambda / 2
        op[6] = 4 * d**2               #          + 4 delta^2
        op[7] = 2 * g.delta            # eq (12): h sqrt|eps| / (2 delta)
        op[8] = g.eta_bar
        op[9] = g.eta_max
        return OBS_ADAPTIVE, op
    from .baselines import FixedSTESO, LinearESO
    if kind == "fixed-stw":
        o = FixedSTESO(params["k"], params["l"]) if "k" in params else FixedSTESO.levant(params["fixed_L"])
        op[0], op[1] = o.k, o.l
        return OBS_FIXED, op
    if kind == "linear-eso":
        o = LinearESO(params["linear_omega_o"])
        op[0], op[1] = o.beta1, o.beta2
        return OBS_LINEAR, op
    raise ValueError(f"unknown observer {kind!r}")


def _events(events: list) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t, k, v = [], [], []
    for ev in events:
        if isinstance(ev, ArmedSample):
            t.append(ev.t_s), k.append(0), v.append((1.0 if ev.armed else 0.0, 0.0))
        elif isinstance(ev, ClockReset):
            t.append(ev.t_s), k.append(1), v.append((0.0, 0.0))
        elif isinstance(ev, ParamSample):
            key = ESC_PARAMS.get(ev.name)
            if key is None or not math.isfinite(ev.value):
                continue  # a no-op for the Detector too
            t.append(ev.t_s), k.append(2), v.append((float(_ESC_KEYS.index(key)), float(ev.value)))
        else:
            raise TypeError(f"unsupported event {type(ev).__name__}")
    return (np.array(t, dtype=float), np.array(k, dtype=np.int64),
            np.array(v, dtype=float).reshape(-1, 2))


@dataclass
class FastResult:
    """What :func:`run` returns: history arrays (as ``History.arrays()``), counters, alerts."""

    history: dict
    counters: dict
    alerts: list = field(default_factory=list)




def run(vehicle: Vehicle, tuning: Tuning | None, arrays: SampleArrays, *, observer: str = "adaptive-stw",
        params: dict | None = None, alerts: bool = True, alert_policy: AlertPolicy | None = None) -> FastResult:
    """``Detector(vehicle, tuning).run(arrays.iter_samples())`` in one compiled loop.

    ``observer``: "adaptive-stw" (default), "linear-eso" (params ``linear_omega_o``) or
    "fixed-stw" (params ``fixed_L`` or ``k``, ``l``).  Returns a :class:`FastResult`.
    """
    tn = tuning or Tuning()
    kind, op = _observer_array(observer, tn, params or {})
    n = vehicle.n_motors
    ng = len(arrays.gyro_t)
    out = np.empty((ng, 5 + n + 16))
    counters = np.zeros(5, dtype=np.int64)
    ev_t, ev_k, ev_v = _events(arrays.events)
    authority = np.abs(vehicle.B).max(axis=1) * vehicle.hover_omega2()
    sigma_floor = tn.sigma_floor_frac * authority
    e = vehicle.esc
    esc = np.array([e.pwm_min, e.pwm_max, e.spin_min, e.spin_max, e.thrust_expo], dtype=float)
    servo = np.ascontiguousarray(arrays.servo, dtype=float).reshape(len(arrays.servo_t), -1)
    rows = _kernel(np.ascontiguousarray(arrays.gyro_t, dtype=float),
                   np.ascontiguousarray(arrays.gyro, dtype=float).reshape(ng, 3),
                   np.ascontiguousarray(arrays.servo_t, dtype=float), servo,
                   ev_t, ev_k, ev_v, vehicle.servo_channels.astype(np.int64), esc,
                   float(vehicle.omega_max_rad_s ** 2), float(vehicle.time_constant_s),
                   np.ascontiguousarray(vehicle.B, dtype=float), np.ascontiguousarray(vehicle.J, dtype=float),
                   sigma_floor, _tuning_array(tn, tn.airborne_frac * vehicle.hover_omega2()), kind, op, out, counters)
    hist = history_columns(out[:rows], n)   # the kernel writes History's row layout
    cnt = dict(zip(("gyro", "servo", "gyro_dropped_nonfinite", "gyro_dropped_order", "resets"),
                   (int(c) for c in counters)))
    res = FastResult(hist, cnt)
    if alerts:
        res.alerts = alerts_from_history(hist, alert_policy)
    return res


def alerts_from_history(hist: dict, policy: AlertPolicy | None = None) -> list:
    """Replay :class:`AlertPolicy` over the steps that can change it: every suspect, fault or
    ambiguous step, and the first healthy step after each of them (all other steps are no-ops
    of ``AlertPolicy.update``)."""
    policy = policy or AlertPolicy()
    st = hist["status"]
    alarm = (st == _S_SUSPECT) | (st == _S_FAULT) | (st == _S_AMBIG)
    healthy = st == _S_HEALTHY
    idx = np.flatnonzero(alarm | healthy)
    keep = []
    pending = False
    for i in idx:
        if alarm[i]:
            keep.append(i)
            pending = True
        elif pending:
            keep.append(i)
            pending = False
    out = []
    for i in keep:
        step = Step(float(hist["t_s"][i]), STATUS_BY_CODE[st[i]], int(hist["rotor"][i]), hist["f_hat"][i],
                    hist["w"][i], hist["k"][i], hist["l"][i], hist["eps"][i], float(hist["z"][i]),
                    hist["z_axis"][i], float(hist["f_sigma"][i]), int(hist["alt_rotor"][i]))
        a = policy.update(step)
        if a is not None:
            out.append(a)
    return out
