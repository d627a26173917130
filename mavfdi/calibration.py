"""Calibrate a vehicle from healthy flights (``mavfdi calibrate``).

"A fault is a change" protects against trim, but it learns whatever was wrong at
take-off as the new normal.  A calibration measures, on flights the user trusts,
what the vehicle is when it is healthy, so that a later flight is sized against
that from its first seconds.  What the data can support is identified; what they
cannot is refused with a reason, never guessed.

Identified (all in the vehicle's own model: body frame FRD, u = Omega^2 from the
PWM through the vehicle's ESC map, :class:`~mavfdi.vehicle.EscMap`):

* **Per-motor static trim** (the hover-command ratio).  In steady flight (the
  detector's gates say airborne and valid, body rates under
  ``steady_rate_rad_s``) each motor's mean commanded Omega^2 over the mean of all
  motors, ``trim_i``.  On a quad the four commands are set by thrust and the
  three torques, so a rotor delivering ``f`` of its thrust needs ``1/f`` of its
  calibrated command; ``motor_thrust_i = mean(trim) / trim_i`` is the relative
  thrust per unit command (a CG offset shows here too: it is trim, not a fault).
  Its spread comes from 5 s segments within a flight and, with several flights,
  from the flights' disagreement (floored at ``trim_sigma_floor``).
* **Hover throttle**: the mean commanded thrust fraction in steady flight; with a
  mass in the base vehicle, the thrust coefficient ``kT = m g / (n u_hover)``.
* **Per-axis effectiveness scale and motor lag**: ``J w' + w x J w = s_j (B
  u_lag(tau))_j + b_j`` per axis, ``w'`` the gyro's derivative, ``u_lag`` the
  commands (held between servo samples, as the detector holds them) through a
  first-order lag ``tau``, both sides low-passed alike; fitted by
  :func:`scipy.optimize.least_squares`, the covariance from its Jacobian times
  the residual variance, inflated by the residual's autocorrelation (correlated
  samples carry less information than their number says).  A scale is kept only
  where the rates, the excitation (commanded torque about trim against one
  rotor's authority), the correlation of model and data and the relative
  uncertainty all pass (:class:`CalibrationConfig`); the scale is applied to the
  inertia (the data identify B/J, not either alone).  Closed loop, gust
  compensation biases the scale towards zero, which is why hover alone rarely
  passes the excitation test: fly a few stick inputs on each axis.
* **Trim torque**: the mean of ``J w' + w x J w - B u_lag`` in steady flight
  (what the detector's extended state holds at trim), per unit mean command, so
  that it scales with a heavier or lighter flight; and its band, from the
  motors' trim spread through B.
* **Noise and disturbance levels**: the gyro's white noise per axis (second
  differences) and the detector's own learned disturbance levels (fast and slow
  residual) over the calibration flights.

A calibrated vehicle's detector starts its baseline from the calibrated trim
(:mod:`mavfdi.isolation`), and its in-flight trim learning is held within
``band_sigmas`` of the calibrated band.

A flight is refused (one line, nothing written) when it is too short or too
still (less than ``min_steady_s`` of steady flight), when a motor's trim moves
during the flight (``max_trim_change``) or stands far from the others
(``max_trim_dev``), when flights disagree beyond ``between_flight_sigmas``, or
when the calibrated detector finds a fault in it.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable

import numpy as np

from . import __version__
from .analysis import hover_from_commands, resolve_vehicle
from .calibration_table import BAND_SIGMAS, check_calibration_table, describe, describe_line, detector_trim
from .errors import MavfdiError
from .isolation import STATUS_CODES, Status
from .mavlink import MULTIROTOR_TYPES, VehicleStream, read_log
from .mavlink.logfile import _rate_hz
from .mavlink.stream import apply_esc
from .monitor import Detector
from .outputs import check_writable, write_text
from .samples import GyroSample, SampleArrays, ServoSample
from .tuning import Tuning, check_ranges
from .vehicle import Vehicle, vehicle_from_dict

AXES = ("roll", "pitch", "yaw")
GRAVITY = 9.80665


class CalibrationError(MavfdiError):
    """The data cannot support a calibration (one line: which flight, and why)."""


_POS = (1e-9, math.inf)
#: Valid range of each :class:`CalibrationConfig` field (inclusive).
RANGES = {
    "min_steady_s": (1.0, 3600.0), "steady_rate_rad_s": (0.01, 10.0), "segment_s": (0.5, 600.0),
    "max_trim_change": (0.001, 2.0), "max_trim_dev": (0.01, 1.0), "trim_sigma_floor": (0.0, 0.5),
    "between_flight_prior": (0.0, 0.5), "between_flight_prior_n": (0.0, 100.0),
    "between_flight_sigmas": (1.0, 100.0), "band_sigmas": (0.0, 100.0), "min_gyro_hz": (1.0, 10000.0),
    "min_servo_hz": (1.0, 10000.0), "min_excitation": (0.0, 10.0), "min_corr": (0.0, 1.0),
    "max_rel_sigma": (1e-4, 10.0), "scale_range": (1.0, 100.0), "lag_max_s": (0.01, 2.0),
    "lag_min_servo_hz": (1.0, 10000.0), "max_fault_frac": (0.0, 1.0), "max_lag_sigma_s": (1e-4, 1.0), "filter_hz": _POS,
}


@dataclass(frozen=True)
class CalibrationConfig:
    """Thresholds of the calibration, with unit and reason (ranges: :data:`RANGES`)."""

    #: Steady flight needed per flight, s: the trims average gusts (~2 Hz, ~0.3 s
    #: correlation), and 8 s gives at least two 4 s segments to measure their spread.
    min_steady_s: float = 8.0
    #: Largest body rate (any axis) of a steady sample, rad/s: manoeuvres move the
    #: commands for their own sake, not for trim.
    steady_rate_rad_s: float = 0.5
    #: Length of the segments a flight's trims are compared over, s.
    segment_s: float = 4.0
    #: Largest change of one motor's trim between the first and the second half of a
    #: flight's steady samples: a motor whose trim moves by more is not in steady
    #: health.  A loss of 20 % in mid-flight moves its trim by ~0.25; gusts in
    #: simulation by ~0.005; wind and manoeuvres on a real 50 Hz ArduCopter log by up
    #: to ~0.1 (Omega^2 through a default ESC map); a crash by more than 1.
    max_trim_change: float = 0.2
    #: Largest trim of one motor away from 1 (the mean): a motor needing 30 % more
    #: Omega^2 than the mean (in PWM ~5 %, like a 25 mm propeller cut on a real quad)
    #: is a damaged or wrong propeller or a heavy CG offset, not a vehicle to calibrate
    #: from.  Real vehicles trim by up to ~20 % (yaw trim, motor tilt).
    max_trim_dev: float = 0.3
    #: Floor of a motor's flight-to-flight trim spread (1 sigma, in Omega^2 relative to
    #: the motors' mean).  Real quads move their trim between healthy flights (CG and
    #: battery placement, yaw-paired motors wandering together): one motor's mean share
    #: of the command went 0.979, 1.058, 1.052 over three flights of one ArduCopter quad
    #: (~0.06 in Omega^2 through its thrust curve), another quad's varied by 0.007.
    trim_sigma_floor: float = 0.03
    #: The flight-to-flight spread assumed before several flights measure it (1 sigma, as
    #: above), weighted as ``between_flight_prior_n`` flights' worth of disagreement: one
    #: flight cannot show how far the next one's trim will stand from it.
    between_flight_prior: float = 0.06
    between_flight_prior_n: float = 2.0
    #: Flights whose trims disagree by more than this many combined sigmas are not
    #: the same healthy vehicle.
    between_flight_sigmas: float = 5.0
    #: The in-flight trim learning of a calibrated vehicle stays within this many
    #: sigmas of the calibrated trim torque.
    band_sigmas: float = BAND_SIGMAS
    #: Effectiveness needs the gyro's derivative of a ~5 Hz response and its commands:
    #: gyro and servo rates at least these, Hz.
    min_gyro_hz: float = 20.0
    min_servo_hz: float = 10.0
    #: Excitation: the commanded torque's standard deviation about trim, as a
    #: fraction of one rotor's torque authority at hover, at least this.  Gust
    #: compensation alone is ~0.03; below it closed-loop bias dominates.
    min_excitation: float = 0.05
    #: Correlation of the fitted model torque with the body's torque at least this
    #: (real 25/10 Hz logs give < 0.3 on roll and pitch).
    min_corr: float = 0.5
    #: Largest relative 1-sigma uncertainty of a kept effectiveness scale.
    max_rel_sigma: float = 0.1
    #: A scale outside [1/x, x] of the base vehicle's is implausible (a wrong frame
    #: or motor order, not a coefficient error).
    scale_range: float = 3.0
    #: Search range of the motor lag, s.
    lag_max_s: float = 0.3
    #: The lag needs servo samples at least this often, Hz.
    lag_min_servo_hz: float = 5.0
    #: Largest 1-sigma uncertainty of a kept motor lag, s.
    max_lag_sigma_s: float = 0.01
    #: The calibrated detector run over a calibration flight may hold a fault status for
    #: at most this fraction of its judged steps: a standing fault (a loss in mid-flight,
    #: a damaged rotor) is not healthy flight; brief episodes in manoeuvres (model error
    #: on a real log) are the detector's, not the flight's, and are counted in the table.
    max_fault_frac: float = 0.1
    #: Low-pass (both sides of the fit alike) at this frequency or 0.3 of the gyro rate, Hz.
    filter_hz: float = 8.0

    def __post_init__(self):
        check_ranges(self, RANGES, "calibration config")


def share_reference(flights: list, names: list[str]) -> tuple[dict, list[str]]:
    """The motor-health reference of a calibration: each flight's motor shares in steady
    flight (:func:`mavfdi.health.flight_shares`, the measurement analyze makes), their
    mean and flight-to-flight spread (sd over the flights; 0 with one flight).  Returns
    the table keys and notes (a flight without enough steady flight, one flight only)."""
    from .health import HealthConfig, flight_shares

    rows, ses, notes = [], [], []
    for fl, name in zip(flights, names):
        fs = flight_shares(fl.vehicle, fl.arrays)
        if fs.get("share") is None:
            notes.append(f"{name}: no motor share ({fs.get('reason')})")
            continue
        rows.append([_r(x, 5) for x in fs["share"]])
        ses.append([_r(x, 5) for x in fs["share_se"]])
    if not rows:
        return {}, notes
    S = np.array(rows)
    need = HealthConfig().min_reference_flights
    if len(rows) < need:
        notes.append(f"motor shares from {len(rows)} flight{'s' if len(rows) != 1 else ''}: no flight-to-flight "
                     f"spread yet, so no motor-health finding against this calibration alone (it needs {need} "
                     "healthy flights: calibrate from more, or let analyze --history add the next ones)")
    out = {"motor_share": _r(S.mean(axis=0), 5),
           "motor_share_spread": _r(S.std(axis=0, ddof=1) if len(rows) >= 2 else np.zeros(S.shape[1]), 5),
           "motor_share_flights": rows, "motor_share_flights_se": ses}
    return out, notes


# ------------------------------------------------------------------ one flight
@dataclass
class Flight:
    """One calibration flight: samples, where they came from, and the vehicle as the
    log describes it (the base with the log's MOT_* values)."""

    name: str
    sha256: str
    arrays: SampleArrays
    vehicle: Vehicle
    kind: str = "arrays"


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def sha256_arrays(arrays: SampleArrays) -> str:
    """A hash of the samples themselves (flights recorded from a link have no file)."""
    h = hashlib.sha256()
    for a in (arrays.gyro_t, arrays.gyro, arrays.servo_t, arrays.servo):
        h.update(np.ascontiguousarray(a, dtype=float).tobytes())
    return h.hexdigest()


def read_flight(path: str | os.PathLike, base: Vehicle, sysid: int | None = None) -> Flight:
    """A .tlog / .bin flight through the readers ``analyze`` uses."""
    data = read_log(path, base, sysid=sysid)
    if data.missing:
        raise CalibrationError(f"{Path(path).name}: no {' or '.join(data.missing)} data: nothing to calibrate from")
    return Flight(Path(path).name, sha256_file(path), data.arrays, data.vehicle, data.kind)


#: How long ``calibrate --connect`` waits for the vehicle's first HEARTBEAT, s (at least).
HEARTBEAT_WAIT_S = 30.0


def record_link(connection: str, seconds: float, base: Vehicle, sysid: int | None = None,
                progress=None) -> Flight:
    """``seconds`` of a live link (the first multirotor heard, or ``sysid``) as a flight,
    counted from that vehicle's first HEARTBEAT, which it waits for up to
    max(``HEARTBEAT_WAIT_S``, ``seconds``)."""
    import time

    from .mavlink import open_link          # pymavlink, imported on first use

    if not (math.isfinite(seconds) and seconds > 0):
        raise CalibrationError(f"--seconds must be > 0, got {seconds}")
    link = open_link(connection)
    stream = None
    gt, g, st, s, ev = [], [], [], [], []
    wait_s = max(HEARTBEAT_WAIT_S, seconds)
    t_end = time.monotonic() + wait_s
    try:
        while time.monotonic() < t_end:
            msg = link.recv(min(0.1, max(0.0, t_end - time.monotonic())))
            if msg is None:
                continue
            if stream is None:
                if msg.name != "HEARTBEAT" or int(msg.fields.get("type", -1)) not in MULTIROTOR_TYPES:
                    continue
                if sysid is not None and msg.sysid != sysid:
                    continue
                stream = VehicleStream(msg.sysid, msg.compid)
                t_end = time.monotonic() + seconds          # the recording starts with the vehicle
            if msg.sysid != stream.sysid or msg.compid != stream.compid:
                continue
            for smp in stream.feed_message(msg):
                if type(smp) is GyroSample:
                    gt.append(smp.t_s)
                    g.append(np.asarray(smp.omega_rad_s, float))
                elif type(smp) is ServoSample:
                    st.append(smp.t_s)
                    s.append(np.asarray(smp.pwm_us, float))
                else:
                    ev.append(smp)
            if progress is not None and stream is not None:
                progress(1.0 - max(0.0, t_end - time.monotonic()) / seconds)
    finally:
        link.close()
    if stream is None:
        raise CalibrationError(f"{connection}: no multirotor HEARTBEAT heard in {wait_s:g} s")
    if not gt or not st:
        raise CalibrationError(f"{connection}: no {'gyro' if not gt else 'SERVO_OUTPUT_RAW'} messages in {seconds:g} s")
    arrays = SampleArrays(np.asarray(gt), np.asarray(g).reshape(-1, 3), np.asarray(st),
                          np.asarray(s).reshape(-1, 16), ev)
    veh, _, _ = apply_esc(base, stream.esc_overrides()[0])
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%SZ")
    return Flight(f"{connection}@{stamp}", sha256_arrays(arrays), arrays, veh, "link")


# ------------------------------------------------------------- series of a flight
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


# -------------------------------------------------------------------- calibrate
def _r(x, nd: int = 6):
    if isinstance(x, (list, tuple, np.ndarray)):
        return [_r(v, nd) for v in x]
    return float(f"{float(x):.{nd}g}")


def calibrate(flights: Iterable[Flight], base: Vehicle, *, config: CalibrationConfig | None = None,
              tuning: Tuning | None = None, date: str | None = None) -> tuple[Vehicle, dict]:
    """Calibrate ``base`` from healthy ``flights`` of it.  Returns the calibrated vehicle
    (``source`` "calibration", its ``calibration`` the table) and a report dict
    (the table plus notes).  Raises :class:`CalibrationError` (one line) when the
    data cannot support a calibration."""
    cfg = config or CalibrationConfig()
    tn = tuning or Tuning()
    flights = list(flights)
    if not flights:
        raise CalibrationError("no flights to calibrate from")
    n = base.n_motors
    for fl in flights:
        if fl.vehicle.n_motors != n:
            raise CalibrationError(f"{fl.name}: {fl.vehicle.n_motors} motors, the others {n}: not one vehicle")
    series = [_series(fl, tn) for fl in flights]
    trims = [_trims(se, fl.vehicle, cfg, fl.name) for se, fl in zip(series, flights)]
    weights = np.array([t["steady_s"] for t in trims])
    w = weights / weights.sum()
    T = np.array([t["trim"] for t in trims])
    trim = (w[:, None] * T).sum(axis=0)
    nf = len(flights)
    within = np.array([t["seg_sd"] / math.sqrt(t["nseg"]) for t in trims])
    # the healthy variability of a motor's trim over a few seconds of flight, pooled
    seg_rms = np.sqrt((w[:, None] * np.array([t["seg_sd"] for t in trims]) ** 2).sum(axis=0))
    if nf >= 2:
        sd_between = T.std(axis=0, ddof=1)
        trim_sigma = sd_between / math.sqrt(nf)
        for k, fl in enumerate(flights):
            others = np.delete(T, k, axis=0)
            ref = others.mean(axis=0)
            ref_sd = others.std(axis=0, ddof=1) / math.sqrt(len(others)) if len(others) >= 2 else within[k]
            # a healthy flight's trim stands from the others' by the flight-to-flight spread:
            # the others' disagreement, shrunk towards the prior (a few flights say little)
            d_o = len(others) - 1.0
            sd_o = others.std(axis=0, ddof=1) if len(others) >= 2 else np.zeros(n)
            var_b = ((d_o * sd_o ** 2 + cfg.between_flight_prior_n * cfg.between_flight_prior ** 2)
                     / max(d_o + cfg.between_flight_prior_n, 1e-9))
            tol = cfg.between_flight_sigmas * np.sqrt(within[k] ** 2 + ref_sd ** 2
                                                      + np.maximum(var_b, cfg.trim_sigma_floor ** 2))
            bad = np.abs(T[k] - ref) - tol
            i = int(np.argmax(bad))
            if bad[i] > 0:
                raise CalibrationError(
                    f"{fl.name}: motor {i + 1}'s trim {T[k, i]:.3f} disagrees with the other flights' "
                    f"{ref[i]:.3f} by {abs(T[k, i] - ref[i]):.3f} (tolerance {tol[i]:.3f}: "
                    f"{cfg.between_flight_sigmas:g} x a flight-to-flight spread of {tol[i] / cfg.between_flight_sigmas:.3f}): "
                    "not the same healthy vehicle")
    else:
        sd_between = np.zeros(n)
        trim_sigma = within[0]
    # what a healthy flight's trim may stand from the calibrated one: flight to flight
    # (the flights' disagreement shrunk towards the prior, floored), within a flight over a
    # few seconds, and the calibration's own uncertainty
    dof = nf - 1.0
    var_between = ((dof * sd_between ** 2 + cfg.between_flight_prior_n * cfg.between_flight_prior ** 2)
                   / max(dof + cfg.between_flight_prior_n, 1e-9))
    spread = np.sqrt(np.maximum(var_between, cfg.trim_sigma_floor ** 2) + seg_rms ** 2 + trim_sigma ** 2)

    # hover and thrust coefficient
    hover_thrust = float(np.dot(w, [t["hover_thrust"] for t in trims]))
    hover_sigma = float(math.sqrt(sum((wk * t["hover_sigma"]) ** 2 for wk, t in zip(w, trims))))
    if nf >= 2:
        hover_sigma = max(hover_sigma, float(np.std([t["hover_thrust"] for t in trims], ddof=1) / math.sqrt(nf)))
    ref_v = flights[0].vehicle
    identified: dict = {"hover_thrust": {"value": _r(hover_thrust), "sigma": _r(hover_sigma)},
                        "motor_trim": {"value": _r(trim), "sigma": _r(trim_sigma)}}
    not_identified: dict = {}
    new = ref_v
    u_hover = hover_thrust * ref_v.omega_max_rad_s ** 2
    if base.mass_kg is not None:
        kT = base.mass_kg * GRAVITY / (n * u_hover)
        identified["thrust_coeff"] = {"value": _r(kT), "sigma": _r(kT * hover_sigma / hover_thrust),
                                      "from": f"hover with mass_kg {base.mass_kg:g}"}
        new = replace(new, thrust_coeff=kT)
    else:
        not_identified["thrust_coeff"] = "no mass_kg in the base vehicle: the hover gives thrust, not kT"

    # effectiveness and lag
    gyro_hz = min(se.gyro_hz for se in series)
    servo_hz = min(se.servo_hz for se in series)
    prep = _prepare(series, [fl.vehicle for fl in flights], cfg)
    fit_info: dict = {}
    if not prep.y:
        for a in AXES:
            not_identified[f"{a}_effectiveness"] = "no stretch of valid flight long enough to differentiate"
        not_identified["motor_lag_s"] = "no stretch of valid flight long enough to differentiate"
    else:
        full = _fit_effectiveness(prep, [0, 1, 2], ref_v.time_constant_s, True, cfg)
        allm = np.concatenate(_model(prep, full["tau"]))
        auth = np.abs(ref_v.B).max(axis=1) * u_hover
        exc = allm.std(axis=0) / auth
        lag_axes, eff_axes, reasons = [], [], {}
        for j in range(3):
            why = []
            if full["corr"][j] < cfg.min_corr:
                why.append(f"correlation {full['corr'][j]:.2f} (need {cfg.min_corr:g})")
            if exc[j] < cfg.min_excitation:
                why.append(f"excitation too low ({exc[j]:.3f} of one rotor's authority, need {cfg.min_excitation:g})")
            if not why:
                lag_axes.append(j)
            rate = []
            if gyro_hz < cfg.min_gyro_hz:
                rate.append(f"gyro {gyro_hz:.0f} Hz")
            if servo_hz < cfg.min_servo_hz:
                rate.append(f"servo {servo_hz:.0f} Hz")
            reasons[j] = rate + why
        lag_ok = bool(lag_axes) and servo_hz >= cfg.lag_min_servo_hz
        fit = _fit_effectiveness(prep, lag_axes, full["tau"], True, cfg) if lag_ok else full
        tau_sig = fit["tau_sigma"] if fit["tau_sigma"] is not None else math.inf
        if lag_ok and tau_sig <= cfg.max_lag_sigma_s and fit["tau"] < 0.98 * cfg.lag_max_s:
            identified["motor_lag_s"] = {"value": _r(fit["tau"], 4), "sigma": _r(tau_sig, 3),
                                         "axes": [AXES[j] for j in lag_axes]}
            new = replace(new, time_constant_s=float(fit["tau"]))
            tau_use = fit["tau"]
        else:
            why = (f"servo {servo_hz:.0f} Hz (need {cfg.lag_min_servo_hz:g})" if servo_hz < cfg.lag_min_servo_hz
                   else "no axis with enough excitation and correlation" if not lag_axes
                   else "the fit cannot separate it (singular)" if not math.isfinite(tau_sig)
                   else f"uncertainty {tau_sig * 1000:.0f} ms (need <= {cfg.max_lag_sigma_s * 1000:.0f})"
                   if tau_sig > cfg.max_lag_sigma_s else f"at the search limit {cfg.lag_max_s:g} s")
            not_identified["motor_lag_s"] = why
            tau_use = ref_v.time_constant_s
        eff = _fit_effectiveness(prep, [0, 1, 2], tau_use, False, cfg)
        scales = {}
        for j in range(3):
            why = list(reasons[j])
            s, sg = eff["scale"][j], eff["sigma"][j]
            if not why and sg > cfg.max_rel_sigma * abs(s):
                why.append(f"uncertainty {100 * sg / abs(s):.0f} % (need <= {100 * cfg.max_rel_sigma:.0f} %)")
            if not why and not (1.0 / cfg.scale_range <= s <= cfg.scale_range):
                why.append(f"scale {s:.2f} implausible (frame or motor order wrong?)")
            key = f"{AXES[j]}_effectiveness"
            if why:
                not_identified[key] = ", ".join(why)
            else:
                scales[j] = s
                identified[key] = {"value": _r(s, 4), "sigma": _r(sg, 3), "corr": _r(eff["corr"][j], 3),
                                   "excitation": _r(exc[j], 3)}
        fit_info = {"rms_nm": _r([eff["rms_nm"][j] for j in range(3)], 4),
                    "corr": _r([eff["corr"][j] for j in range(3)], 3), "excitation": _r(exc, 3),
                    "autocorr_factor": _r(eff["autocorr"], 3)}
        # B/J: kT from the hover above; the fitted scales act on the inertia
        kratio = new.thrust_coeff / ref_v.thrust_coeff
        J = [ref_v.ixx, ref_v.iyy, ref_v.izz]
        ratio = [kratio, kratio, 1.0]
        J = [J[j] * (ratio[j] / scales[j] if j in scales else 1.0) for j in range(3)]
        new = replace(new, ixx=float(J[0]), iyy=float(J[1]), izz=float(J[2]))

    # trim torque, in the calibrated model; its band from the motors' spread through B
    tt = [_trim_torque(se, new, t) for se, t in zip(series, trims)]
    tnorm = (w[:, None] * np.array([x[0] for x in tt])).sum(axis=0)
    tsd = np.sqrt((w[:, None] ** 2 * np.array([x[1] for x in tt]) ** 2).sum(axis=0))
    if nf >= 2:
        tsd = np.maximum(tsd, np.array([x[0] for x in tt]).std(axis=0, ddof=1) / math.sqrt(nf))
    band = np.sqrt(((new.B * spread) ** 2).sum(axis=1) + tsd ** 2)
    h = float(np.dot(w, [t["u_mean"] for t in trims]))
    identified["trim_torque_nm"] = {"value": _r(tnorm * h), "sigma": _r(tsd * h)}
    noise = np.max([_noise(se) for se in series], axis=0)

    table: dict = {
        "date": date or _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat().replace("+00:00", "Z"),
        "mavfdi": __version__,
        "base": f"{base.name} ({base.source})",
        "steady_s": _r(sum(t["steady_s"] for t in trims), 4),
        "hover_thrust": _r(hover_thrust), "hover_thrust_sigma": _r(hover_sigma), "hover_omega2": _r(h, 8),
        "motor_trim": _r(trim), "motor_trim_sigma": _r(trim_sigma), "motor_trim_spread": _r(spread),
        "motor_thrust": _r(trim.mean() / trim), "motor_pwm_ratio": _r(np.mean([t["pwm_ratio"] for t in trims], axis=0)),
        "trim_torque_nm": _r(tnorm * h), "trim_torque_sigma_nm": _r(tsd * h), "trim_band_nm": _r(band * h),
        "band_sigmas": cfg.band_sigmas,
        "gyro_noise_rad_s": _r(noise, 4),
        "rates_hz": {"gyro": _r(gyro_hz, 4), "servo": _r(servo_hz, 4)},
    }
    cal_vehicle = replace(new, source="calibration", calibration=table, hover_thrust=(
        hover_thrust if new.mass_kg is None else new.hover_thrust))
    # the detector's own disturbance levels on these flights, and its verdict: a fault
    # against the calibration just made means the flight was not healthy
    dist, slow, fault_s = [], [], []
    for fl in flights:
        d, s, fs = _check_healthy(fl, cal_vehicle, tn, cfg)
        dist.append(d)
        slow.append(s)
        fault_s.append(fs)
    table["disturbance_nm"] = _r(np.max(dist, axis=0), 4)
    table["slow_disturbance_nm"] = _r(np.max(slow, axis=0), 4)
    table["flight"] = [{"name": fl.name, "sha256": fl.sha256, "kind": fl.kind, "steady_s": _r(t["steady_s"], 4),
                        "gyro_hz": _r(se.gyro_hz, 4), "servo_hz": _r(se.servo_hz, 4),
                        "duration_s": _r(float(se.t[-1] - se.t[0]) if len(se.t) else 0.0, 4),
                        "detector_fault_s": _r(fs, 4)}
                       for fl, t, se, fs in zip(flights, trims, series, fault_s)]
    table["identified"] = identified
    table["not_identified"] = not_identified
    shares, _ = share_reference(flights, [fl.name for fl in flights])
    table.update(shares)     # what the console says of them: calibrate_cmd.share_lines
    if fit_info:
        table["fit"] = fit_info
    return cal_vehicle, table


def _check_healthy(fl: Flight, vehicle: Vehicle, tuning: Tuning,
                   cfg: CalibrationConfig) -> tuple[np.ndarray, np.ndarray, float]:
    """Run the calibrated detector over a calibration flight: a standing fault (more than
    ``max_fault_frac`` of its judged steps) means the flight was not healthy.  Returns the
    detector's learned disturbance sigmas (fast, slow), N m, and its fault time, s."""
    veh = replace(vehicle, esc=fl.vehicle.esc)
    hover = None if veh.hover_omega2() is not None else hover_from_commands(veh, fl.arrays)
    det = Detector(veh, tuning, hover_omega2=hover)
    det.run_arrays(fl.arrays)
    h = det.history.arrays()
    fault = h["status"] == STATUS_CODES[Status.FAULT]
    judged = np.isin(h["status"], [STATUS_CODES[s] for s in (Status.HEALTHY, Status.SUSPECT, Status.FAULT,
                                                             Status.AMBIGUOUS)])
    dt = float(np.median(np.diff(h["t_s"]))) if len(h["t_s"]) > 1 else 0.0
    if fault.any() and fault.sum() > cfg.max_fault_frac * max(1, judged.sum()):
        rotors = h["rotor"][fault]
        rotor = int(np.argmax(np.bincount(rotors)))
        sel = fault & (h["rotor"] == rotor)
        t0 = float(h["t_s"][sel][0])
        f = float(np.median(h["f_hat"][sel, rotor - 1]))
        spread = det.trim_spread
        sd = spread["motor_f_sd"][rotor - 1] if spread else None
        drift = (f", beyond the trim drift this flight showed (f +/- {sd:.3f}, 1 sigma; a fault needs "
                 f"{tuning.drift_k:g} sigma more than {tuning.min_loss:g})") if sd is not None else ""
        raise CalibrationError(f"{fl.name}: not a healthy flight: against this calibration motor {rotor} "
                               f"delivers f = {f:.2f} from {t0:.1f} s ({100 * fault.sum() / judged.sum():.0f} % of "
                               f"the flight){drift}; calibrate from healthy flights only")
    return np.sqrt(det.state("var_d")), np.sqrt(det.state("var_s")), float(fault.sum() * dt)


def calibrate_arrays(arrays: list[SampleArrays], base: Vehicle, *, names: list[str] | None = None,
                     config: CalibrationConfig | None = None, tuning: Tuning | None = None,
                     date: str | None = None) -> dict:
    """The fleet face: calibrate from sample arrays (as :func:`~mavfdi.analysis.analyze_file`
    maps over files), a plain top-level function of picklable arguments returning a
    plain dict: ``{"ok", "vehicle_toml", "calibration", "error"}``."""
    names = names or [f"flight{i + 1}" for i in range(len(arrays))]
    flights = [Flight(nm, sha256_arrays(a), a, base) for nm, a in zip(names, arrays)]
    try:
        veh, table = calibrate(flights, base, config=config, tuning=tuning, date=date)
    except MavfdiError as exc:
        return {"ok": False, "vehicle_toml": None, "calibration": None, "error": str(exc)}
    return {"ok": True, "vehicle_toml": veh.to_toml(), "calibration": table, "error": None}


def calibrate_files(paths: Iterable[str | os.PathLike], base: Vehicle | str | os.PathLike | None = None, *,
                    config: CalibrationConfig | None = None, tuning: Tuning | None = None,
                    sysid: int | None = None, date: str | None = None) -> tuple[Vehicle, dict]:
    """Calibrate from .tlog / .bin files.  ``base`` as ``analyze``'s ``--vehicle``: a
    Vehicle, a built-in name or a file; None resolves it from the first log
    (:func:`~mavfdi.analysis.resolve_vehicle`)."""
    paths = [Path(p) for p in paths]
    if not paths:
        raise CalibrationError("no flights to calibrate from")
    veh, _, _ = resolve_vehicle(paths[0], base)
    if veh.calibration is not None:
        veh = replace(veh, calibration=None, source="file")
    flights = [read_flight(p, veh, sysid=sysid) for p in paths]
    return calibrate(flights, veh, config=config, tuning=tuning, date=date)


def calibrate_logs(paths: list[str | os.PathLike], vehicle: str | os.PathLike | None = None, *,
                   date: str | None = None) -> dict:
    """:func:`calibrate_files` as a fleet job maps it: one vehicle's healthy logs in, a plain
    dict out (``{"ok", "vehicle_toml", "calibration", "error"}``, as :func:`calibrate_arrays`),
    never an exception for bad data."""
    try:
        veh, table = calibrate_files(paths, vehicle, date=date)
    except MavfdiError as exc:
        return {"ok": False, "vehicle_toml": None, "calibration": None, "error": str(exc)}
    return {"ok": True, "vehicle_toml": veh.to_toml(), "calibration": table, "error": None}


def write_vehicle(path: str | os.PathLike, vehicle: Vehicle, force: bool = False) -> Path:
    """Write the calibrated vehicle file (never over a file without ``force``), checked by
    loading it back."""
    import tomllib

    p = Path(path)
    check_writable(p, force)
    text = vehicle.to_toml()
    vehicle_from_dict(tomllib.loads(text), source=str(p))      # what we write must load
    write_text(p, text, force=force)
    return p


__all__ = ["AXES", "CalibrationConfig", "CalibrationError", "Flight", "RANGES", "calibrate", "calibrate_arrays",
           "calibrate_files", "calibrate_logs", "check_calibration_table", "describe", "describe_line", "detector_trim",
           "read_flight", "record_link", "sha256_arrays", "sha256_file", "write_vehicle"]
