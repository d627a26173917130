"""What ``mavfdi calibrate`` measures in a flight: the series of steady flight, the per-axis
effectiveness scale and motor lag (a least-squares fit), the motors' trims, the trim torque
and the noise levels.  :mod:`mavfdi.calibration` puts them together; the method is
described there."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from .analysis import hover_from_commands
from .calibration_config import CalibrationConfig, CalibrationError
from .calibration_flights import Flight
from .isolation import STATUS_CODES, Status
from .mavlink.logfile import _rate_hz
from .monitor import Detector
from .tuning import Tuning
from .vehicle import Vehicle

_RUNNING = None


def _running_codes() -> list[int]:
    return [STATUS_CODES[s] for s in (Status.HEALTHY, Status.SUSPECT, Status.FAULT, Status.AMBIGUOUS,
                                      Status.LEARNING)]


@dataclass
class _Series:
    """A flight's detector steps while airborne and valid, on the gyro's time line."""

    t: np.ndarray        # (N,) s
    omega: np.ndarray    # (N, 3) rad/s
    pwm: np.ndarray      # (N, n) us, held from the last servo sample
    ok: np.ndarray       # (N,) bool: the detector was running (airborne, valid)
    gyro_hz: float
    servo_hz: float
    hover_omega2: float | None


def _series(fl: Flight, tuning: Tuning) -> _Series:
    veh, arr = fl.vehicle, fl.arrays
    hover = None if veh.hover_omega2() is not None else hover_from_commands(veh, arr)
    det = Detector(replace(veh, calibration=None), tuning, hover_omega2=hover)
    det.run_arrays(arr)
    h = det.history.arrays()
    t = h["t_s"]
    gi = np.searchsorted(arr.gyro_t, t)
    gi = np.clip(gi, 0, len(arr.gyro_t) - 1)
    omega = np.asarray(arr.gyro, float)[gi]
    si = np.searchsorted(arr.servo_t, t, side="right") - 1
    has = si >= 0
    pwm = np.asarray(arr.servo, float)[np.clip(si, 0, None)][:, veh.servo_channels]
    ok = np.isin(h["status"], _running_codes()) & has
    return _Series(t, omega, pwm, ok, _rate_hz(arr.gyro_t), _rate_hz(arr.servo_t), det.hover_omega2)


def _runs(ok: np.ndarray, t: np.ndarray, min_len: int = 16) -> list[slice]:
    """Contiguous stretches of ``ok`` without gaps longer than 3 median intervals."""
    if len(t) < 2:
        return []
    dt = np.diff(t)
    med = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    brk = np.r_[True, ~ok[1:] | ~ok[:-1] | (dt > 3 * med)]
    out = []
    start = None
    for i in range(len(t)):
        if not ok[i]:
            if start is not None and i - start >= min_len:
                out.append(slice(start, i))
            start = None
            continue
        if start is None or brk[i]:
            if start is not None and i - start >= min_len:
                out.append(slice(start, i))
            start = i
    if start is not None and len(t) - start >= min_len:
        out.append(slice(start, len(t)))
    return out


def _lowpass(x: np.ndarray, fs: float, fc: float) -> np.ndarray:
    from scipy.signal import butter, filtfilt
    wn = min(fc / (0.5 * fs), 0.95)
    b, a = butter(2, wn)
    return filtfilt(b, a, x, axis=0, padlen=min(9, len(x) - 1))


def _lag(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    """First-order lag (exact for inputs held over each step) of ``x`` (N, k), started at rest on x[0]."""
    from scipy.signal import lfilter
    if tau <= 1e-6:
        return x
    a = math.exp(-dt / tau)
    return lfilter([1.0 - a], [1.0, -a], x, axis=0, zi=a * x[:1])[0]


def _body_torque(J: np.ndarray, omega: np.ndarray, t: np.ndarray) -> np.ndarray:
    """J w' + w x J w, N m, (N, 3) (w' by central differences)."""
    acc = np.gradient(omega, t, axis=0)
    Jw = omega * J
    return acc * J + np.cross(omega, Jw)


@dataclass
class _Prepared:
    """The pooled fit data of all flights: per run, body torque and commanded torque."""

    y: list          # per run (N, 3) body torque, low-passed
    m_cmd: list      # per run (N, 3) B u (not lagged, not filtered)
    dt: list         # per run, s
    fs_fc: list      # per run (fs, fc)


def _prepare(series: list[_Series], vehicles: list[Vehicle], cfg: CalibrationConfig) -> _Prepared:
    p = _Prepared([], [], [], [])
    for se, veh in zip(series, vehicles):
        u = veh.pwm_to_omega2(se.pwm)
        B = veh.B
        for r in _runs(se.ok, se.t):
            t = se.t[r]
            dt = float(np.median(np.diff(t)))
            fs = 1.0 / dt
            fc = min(cfg.filter_hz, 0.3 * fs)
            y = _lowpass(_body_torque(veh.J, se.omega[r], t), fs, fc)
            p.y.append(y)
            p.m_cmd.append(u[r] @ B.T)
            p.dt.append(dt)
            p.fs_fc.append((fs, fc))
    return p


def _model(p: _Prepared, tau: float) -> list:
    return [_lowpass(_lag(m, dt, tau), fs, fc) for m, dt, (fs, fc) in zip(p.m_cmd, p.dt, p.fs_fc)]


def _autocorr_factor(r: np.ndarray, max_lag: int = 200) -> float:
    """1 + 2 sum of the residual's autocorrelation up to its first negative value:
    how many samples count as one independent one."""
    r = r - r.mean()
    v = float(np.dot(r, r))
    if v <= 0 or len(r) < 4:
        return 1.0
    s = 0.0
    for k in range(1, min(max_lag, len(r) // 4)):
        rho = float(np.dot(r[:-k], r[k:])) / v
        if rho <= 0:
            break
        s += rho
    return 1.0 + 2.0 * s


def _fit_effectiveness(p: _Prepared, axes: list[int], tau0: float, fit_lag: bool, cfg: CalibrationConfig) -> dict:
    """least_squares of y_j = s_j m_j(tau) + b_j over the chosen axes."""
    from scipy.optimize import least_squares

    y = np.concatenate(p.y)
    na = len(axes)
    sig = np.array([max(float(np.std(y[:, j])), 1e-12) for j in axes])

    def unpack(x):
        return x[:na], x[na:2 * na], (x[2 * na] if fit_lag else tau0)

    def resid(x):
        s, b, tau = unpack(x)
        m = np.concatenate(_model(p, tau))
        return ((y[:, axes] - m[:, axes] * s - b) / sig).ravel(order="F")

    x0 = np.r_[np.ones(na), np.zeros(na)] if not fit_lag else np.r_[np.ones(na), np.zeros(na), max(tau0, 0.02)]
    lo = np.r_[np.full(na, 1.0 / cfg.scale_range / 3), np.full(na, -np.inf)]
    hi = np.r_[np.full(na, cfg.scale_range * 3), np.full(na, np.inf)]
    if fit_lag:
        lo, hi = np.r_[lo, 0.0], np.r_[hi, cfg.lag_max_s]
    for _ in range(2):       # weights from the first fit's residual level, then again
        sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac")
        r = sol.fun.reshape(na, -1)
        sig = sig * np.maximum(r.std(axis=1), 1e-9)
        x0 = sol.x
    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac")
    r = sol.fun.reshape(na, -1)
    dof = max(1, r.size - len(sol.x))
    infl = max(_autocorr_factor(r[k]) for k in range(na))
    Jm = sol.jac
    try:
        cov = np.linalg.inv(Jm.T @ Jm) * (float(np.sum(sol.fun ** 2)) / dof) * infl
    except np.linalg.LinAlgError:
        cov = np.full((len(sol.x), len(sol.x)), np.inf)
    s, b, tau = unpack(sol.x)
    m = np.concatenate(_model(p, tau))
    out = {"scale": {}, "sigma": {}, "corr": {}, "rms_nm": {}, "tau": float(tau),
           "tau_sigma": float(math.sqrt(max(cov[-1, -1], 0.0))) if fit_lag else None, "autocorr": infl}
    for k, j in enumerate(axes):
        pred = m[:, j] * s[k] + b[k]
        c = np.corrcoef(y[:, j], pred)[0, 1] if np.std(pred) > 0 and np.std(y[:, j]) > 0 else 0.0
        out["scale"][j] = float(s[k])
        out["sigma"][j] = float(math.sqrt(max(cov[k, k], 0.0)))
        out["corr"][j] = float(c) if math.isfinite(c) else 0.0
        out["rms_nm"][j] = float(np.std(y[:, j] - pred))
    return out


# ----------------------------------------------------------------- trims
def _trims(se: _Series, veh: Vehicle, cfg: CalibrationConfig, name: str) -> dict:
    """Steady-flight trims of one flight, per segment and over the flight."""
    steady = se.ok & (np.max(np.abs(se.omega), axis=1) < cfg.steady_rate_rad_s)
    e = veh.esc
    steady &= np.all((se.pwm > e.pwm_min) & (se.pwm < e.pwm_max - 0.01 * (e.pwm_max - e.pwm_min)), axis=1)
    dt = np.diff(se.t, prepend=se.t[0])
    med = float(np.median(dt[dt > 0])) if np.any(dt > 0) else 0.0
    steady_s = float(np.count_nonzero(steady) * med)
    flying_s = float(np.count_nonzero(se.ok) * med)
    if steady_s < cfg.min_steady_s:
        if flying_s < 0.5:
            what = "never flew: no armed, airborne flight with valid commands (too still to calibrate from)"
        elif flying_s < cfg.min_steady_s:
            what = f"too short: {flying_s:.1f} s of airborne flight, need {cfg.min_steady_s:g} s of steady flight"
        else:
            what = (f"too little steady flight: {steady_s:.1f} s with body rates under {cfg.steady_rate_rad_s:g} "
                    f"rad/s of {flying_s:.1f} s airborne, need {cfg.min_steady_s:g} s (hover between manoeuvres)")
        raise CalibrationError(f"{name}: {what}")
    u = veh.pwm_to_omega2(se.pwm)
    idx = np.flatnonzero(steady)
    # segments of segment_s of steady time each
    seg_id = np.floor(np.cumsum(np.full(len(idx), med)) / cfg.segment_s).astype(int)
    nseg = int(seg_id.max()) + 1
    if nseg >= 2 and np.count_nonzero(seg_id == nseg - 1) * med < 0.5 * cfg.segment_s:
        seg_id[seg_id == nseg - 1] = nseg - 2    # a short last piece joins the one before
        nseg -= 1
    us = u[idx]
    ubar = us.mean(axis=0)
    trim = ubar / ubar.mean()
    seg = np.array([us[seg_id == k].mean(axis=0) for k in range(nseg)])
    seg_trim = seg / seg.mean(axis=1, keepdims=True)
    seg_sd = seg_trim.std(axis=0, ddof=1) if nseg >= 2 else np.zeros(len(trim))
    pwm_ratio = se.pwm[idx].mean(axis=0) / se.pwm[idx].mean()
    half = len(idx) // 2
    h1, h2 = us[:half].mean(axis=0), us[half:].mean(axis=0)
    t1, t2 = h1 / h1.mean(), h2 / h2.mean()
    worst = int(np.argmax(np.abs(t2 - t1)))
    if abs(t2[worst] - t1[worst]) > cfg.max_trim_change:
        raise CalibrationError(
            f"{name}: motor {worst + 1}'s trim moves during the flight ({t1[worst]:.3f} in the first half of its "
            f"steady flight, {t2[worst]:.3f} in the second, limit +-{cfg.max_trim_change:g}): not a steady "
            "healthy flight")
    dev = np.abs(trim - 1.0)
    worst = int(np.argmax(dev))
    if dev[worst] > cfg.max_trim_dev:
        raise CalibrationError(
            f"{name}: motor {worst + 1} needs {100 * (trim[worst] - 1):+.0f} % of the mean command in steady "
            f"flight (limit {100 * cfg.max_trim_dev:.0f} %): a damaged or wrong propeller, a weak motor or a "
            "heavy CG offset; calibrate from a flight you trust")
    hover_frac = ubar.mean() / veh.omega_max_rad_s ** 2
    seg_hover = seg.mean(axis=1) / veh.omega_max_rad_s ** 2
    return {"steady": steady, "steady_s": steady_s, "trim": trim, "seg_sd": seg_sd, "nseg": nseg,
            "seg_id": seg_id, "idx": idx, "pwm_ratio": pwm_ratio, "u_mean": float(ubar.mean()),
            "hover_thrust": float(hover_frac),
            "hover_sigma": float(seg_hover.std(ddof=1) / math.sqrt(nseg)) if nseg >= 2 else 0.0}


def _trim_torque(se: _Series, veh: Vehicle, tr: dict) -> tuple[np.ndarray, np.ndarray]:
    """Mean of J w' + w x J w - B u_lag per unit mean command over the steady samples
    (the detector's trim at calibration), and its segment-to-segment sd of the mean."""
    u = veh.pwm_to_omega2(se.pwm)
    tau_m = veh.time_constant_s
    res = np.zeros((len(se.t), 3))
    for r in _runs(se.ok, se.t, min_len=4):
        t = se.t[r]
        dt = float(np.median(np.diff(t)))
        ul = _lag(u[r], dt, tau_m)
        res[r] = _body_torque(veh.J, se.omega[r], t) - ul @ veh.B.T
    idx, sid, n = tr["idx"], tr["seg_id"], tr["nseg"]
    um = u[idx].mean(axis=1)
    tn = res[idx].mean(axis=0) / um.mean()
    seg = np.array([res[idx][sid == k].mean(axis=0) / um[sid == k].mean() for k in range(n)])
    sd = seg.std(axis=0, ddof=1) / math.sqrt(n) if n >= 2 else np.zeros(3)
    return tn, sd


def _noise(se: _Series) -> np.ndarray:
    """Gyro white noise per axis, rad/s: robust sd of second differences / sqrt(6)."""
    parts = [np.diff(se.omega[r], n=2, axis=0) for r in _runs(se.ok, se.t)]
    if not parts:
        return np.zeros(3)
    d2 = np.concatenate(parts)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    return 1.4826 * mad / math.sqrt(6.0)
