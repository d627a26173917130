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

The work is split by job: :mod:`.calibration_config` (the settings), :mod:`.calibration_flights`
(a flight from a log or a live link), :mod:`.calibration_fit` (what is measured in a flight),
:mod:`.calibration_table` (the vehicle file's ``[calibration]`` table) and this module (the
calibration itself: the checks, the flights put together, the vehicle file written).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Iterable

import numpy as np

from . import __version__
from .analysis import hover_from_commands, resolve_vehicle
from .calibration_table import check_calibration_table, describe, describe_line, detector_trim  # noqa: F401
from .errors import MavfdiError
from .isolation import STATUS_CODES, Status
from .monitor import Detector
from .outputs import check_writable, write_text
from .samples import SampleArrays
from .tuning import Tuning
from .vehicle import Vehicle, vehicle_from_dict

from .calibration_config import AXES, GRAVITY, RANGES, CalibrationConfig, CalibrationError  # noqa: F401
from .calibration_fit import _fit_effectiveness, _model, _noise, _prepare, _series, _trim_torque, _trims
from .calibration_flights import Flight, read_flight, record_link, sha256_arrays, sha256_file  # noqa: F401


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
