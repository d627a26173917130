"""The ``[calibration]`` table of a vehicle file: its keys, its check, and what it means.

``mavfdi calibrate`` (:mod:`mavfdi.calibration`) writes the table; the vehicle file's
reader (:mod:`mavfdi.vehicle`) checks it, the isolation stage starts from its trim
(:func:`detector_trim`) and the reports describe it (:func:`describe`,
:func:`describe_line`).  This module needs nothing of the calibration itself, so that
reading a calibrated vehicle does not import it.
"""

from __future__ import annotations

import datetime as _dt
import math

import numpy as np

from .errors import VehicleError

#: The in-flight trim learning of a calibrated vehicle stays within this many sigmas of the
#: calibrated trim torque, unless the table says otherwise (``band_sigmas``;
#: :attr:`mavfdi.calibration.CalibrationConfig.band_sigmas` writes it).
BAND_SIGMAS = 3.0

#: Keys of the ``[calibration]`` table of a vehicle file.
TABLE_KEYS = ("date", "mavfdi", "base", "flight", "steady_s", "hover_thrust", "hover_thrust_sigma", "hover_omega2",
              "motor_trim", "motor_trim_sigma", "motor_trim_spread", "motor_thrust", "motor_pwm_ratio",
              "trim_torque_nm", "trim_torque_sigma_nm", "trim_band_nm", "band_sigmas", "gyro_noise_rad_s",
              "disturbance_nm", "slow_disturbance_nm", "rates_hz", "identified", "not_identified", "fit",
              "motor_share", "motor_share_spread", "motor_share_flights", "motor_share_flights_se")
_REQUIRED = ("date", "flight", "hover_omega2", "motor_trim", "trim_torque_nm", "trim_band_nm")


def _vec(tbl: dict, key: str, n: int, where: str, nonneg: bool = False) -> list[float]:
    v = tbl[key]
    if (not isinstance(v, list) or len(v) != n
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
            or (nonneg and any(x < 0 for x in v))):
        raise VehicleError(f"{where} key 'calibration.{key}' must be a list of {n} finite"
                           f"{' non-negative' if nonneg else ''} numbers")
    return [float(x) for x in v]


def check_calibration_table(tbl: dict, source: str, n_motors: int) -> dict:
    """Validate a vehicle file's ``[calibration]`` table; returns it (a plain dict)."""
    import difflib

    where = f"vehicle {source}:"
    for k in tbl:
        if k not in TABLE_KEYS:
            hit = difflib.get_close_matches(k, TABLE_KEYS, n=1, cutoff=0.6)
            hint = f" (did you mean 'calibration.{hit[0]}'?)" if hit else ""
            raise VehicleError(f"{where} unknown key 'calibration.{k}'{hint}")
    for k in _REQUIRED:
        if k not in tbl:
            raise VehicleError(f"{where} key 'calibration.{k}' is missing")
    if not isinstance(tbl["date"], (str, _dt.datetime)):
        raise VehicleError(f"{where} key 'calibration.date' must be a date string")
    fl = tbl["flight"]
    if not isinstance(fl, list) or not fl or not all(isinstance(f, dict) and isinstance(f.get("name"), str)
                                                     and isinstance(f.get("sha256"), str) for f in fl):
        raise VehicleError(f"{where} [[calibration.flight]] needs one or more tables with name and sha256")
    h = tbl["hover_omega2"]
    if isinstance(h, bool) or not isinstance(h, (int, float)) or not math.isfinite(h) or h <= 0:
        raise VehicleError(f"{where} key 'calibration.hover_omega2' must be a number > 0")
    if "hover_thrust" in tbl:
        ht = tbl["hover_thrust"]
        if isinstance(ht, bool) or not isinstance(ht, (int, float)) or not 0 < ht < 1:
            raise VehicleError(f"{where} key 'calibration.hover_thrust' must be a number in (0, 1)")
    _vec(tbl, "motor_trim", n_motors, where, nonneg=True)
    _vec(tbl, "trim_torque_nm", 3, where)
    _vec(tbl, "trim_band_nm", 3, where, nonneg=True)
    _check_shares(tbl, where, n_motors)
    if "band_sigmas" in tbl:
        b = tbl["band_sigmas"]
        if isinstance(b, bool) or not isinstance(b, (int, float)) or not 0 <= b <= 100:
            raise VehicleError(f"{where} key 'calibration.band_sigmas' must be a number in [0, 100]")
    if isinstance(tbl["date"], _dt.datetime):
        tbl = dict(tbl, date=tbl["date"].isoformat())
    return tbl


def _check_shares(tbl: dict, where: str, n: int) -> None:
    """The motor-health reference (:mod:`mavfdi.health`), when the table has one."""
    for k in ("motor_share", "motor_share_spread"):
        if k in tbl:
            _vec(tbl, k, n, where, nonneg=True)
    for k in ("motor_share_flights", "motor_share_flights_se"):
        if k in tbl:
            v = tbl[k]
            if not isinstance(v, list) or not v or not all(
                    isinstance(r, list) and len(r) == n and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                               and math.isfinite(x) and x >= 0 for x in r) for r in v):
                raise VehicleError(f"{where} key 'calibration.{k}' must be a list of lists of {n} finite "
                                   "non-negative numbers (one per flight)")
    if "motor_share_flights_se" in tbl and len(tbl["motor_share_flights_se"]) != len(tbl.get("motor_share_flights", [])):
        raise VehicleError(f"{where} key 'calibration.motor_share_flights_se' must have one row per "
                           "motor_share_flights row")


def detector_trim(cal: dict) -> tuple[np.ndarray, np.ndarray]:
    """(trim torque, band half-width) per unit mean rotor input, N m/(rad/s)^2: what the
    isolation stage of a calibrated vehicle starts from and stays within."""
    h = float(cal["hover_omega2"])
    k = float(cal.get("band_sigmas", BAND_SIGMAS))
    return (np.asarray(cal["trim_torque_nm"], float) / h, k * np.asarray(cal["trim_band_nm"], float) / h)


def describe(vehicle) -> dict | None:
    """What the report says about a calibrated vehicle (a :class:`~mavfdi.vehicle.Vehicle`): date,
    flights, what was identified."""
    cal = vehicle.calibration
    if cal is None:
        return None
    return {"date": str(cal.get("date")), "flights": [f["name"] for f in cal["flight"]],
            "identified": sorted((cal.get("identified") or {}).keys()),
            "not_identified": sorted((cal.get("not_identified") or {}).keys())}


def describe_line(vehicle) -> str | None:
    """"calibrated 2025-01-02 from a.tlog, b.tlog" for a calibrated vehicle, else None."""
    cal = vehicle.calibration
    if cal is None:
        return None
    names = [f["name"] for f in cal["flight"]]
    shown = ", ".join(names[:3]) + (f" and {len(names) - 3} more" if len(names) > 3 else "")
    return f"calibrated {str(cal.get('date'))[:10]} from {shown}"
