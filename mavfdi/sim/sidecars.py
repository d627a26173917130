"""What a simulated log is written with, whatever its format: ``X.toml`` (the vehicle file)
and ``X.truth.json`` (the fault flown, the flight's settings), refused without ``force``
when they exist.  :func:`~mavfdi.sim.emitter.write_simulated_log` (.tlog),
:func:`~mavfdi.sim.binlog.write_simulated_bin` (.bin) and
:func:`~mavfdi.sim.ulog.write_simulated_ulog` (.ulg) share them."""

from __future__ import annotations

import json
from pathlib import Path

from ..outputs import check_writable, write_json, write_text


def sidecar_paths(log: Path, base: Path, vehicle_file: bool, force: bool) -> tuple[Path, Path]:
    """``(X.toml, X.truth.json)`` beside ``base``, after checking that ``log``, the truth file
    and (with ``vehicle_file``) the vehicle file may be written."""
    toml_p, truth_p = Path(f"{base}.toml"), Path(f"{base}.truth.json")
    for q in (log, truth_p) + ((toml_p,) if vehicle_file else ()):
        check_writable(q, force)
    return toml_p, truth_p


def flight_facts(vehicle, sim_cfg, duration_s: float) -> dict:
    """The truth file's description of the flight, common to every format."""
    return {"vehicle": vehicle.name, "duration_s": duration_s, "seed": sim_cfg.seed,
            "manoeuvre": sim_cfg.manoeuvre, "gyro_noise_rad_s": sim_cfg.gyro_noise_rad_s,
            "disturbance_nm": sim_cfg.disturbance_nm}


def write_sidecars(truth: dict, vehicle, file_vehicle, toml_p: Path, truth_p: Path, vehicle_file: bool,
                   force: bool) -> dict:
    """Write the truth file and (with ``vehicle_file``) the vehicle file: ``file_vehicle``
    when given (a rough description of ``vehicle``), and then the truth records the flown
    vehicle's coefficients under ``"true_vehicle"``.  Returns ``truth``."""
    if file_vehicle is not None:
        truth["true_vehicle"] = {"thrust_coeff": vehicle.thrust_coeff, "torque_coeff": vehicle.torque_coeff,
                                 "ixx": vehicle.ixx, "iyy": vehicle.iyy, "izz": vehicle.izz,
                                 "time_constant_s": vehicle.time_constant_s}
    json.dumps(truth)  # fail before writing if something is not JSON
    write_json(truth_p, truth, force=force)
    if vehicle_file:
        write_text(toml_p, (file_vehicle or vehicle).to_toml(), force=force)
    return truth
