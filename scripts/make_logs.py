#!/usr/bin/env python3
"""Regenerate the sample logs in logs/ byte for byte.

Every random stream is seeded and tlog timestamps are simulated time from a
fixed epoch (mavfdi.sim.emitter.TLOG_EPOCH_S), so running this again gives the
same bytes.  ``--check`` regenerates into a temporary directory and compares.

    python scripts/make_logs.py            # rewrite logs/*.tlog, *.toml, *.truth.json
    python scripts/make_logs.py --check    # exit 1 if logs/ differs from what this makes
"""

from __future__ import annotations

import argparse
import filecmp
import sys
import tempfile
from pathlib import Path

from mavfdi.sim import SimConfig
from mavfdi.sim.emitter import EmitterConfig, write_simulated_log
from mavfdi.vehicle import load_vehicle

ONSET_S = 12.0
DURATION_S = 25.0

#: name -> (SimConfig kwargs, EmitterConfig kwargs, duration)
LOGS = {
    "healthy-hover": (dict(seed=101), dict(), DURATION_S),
    "rotor1-0.8": (dict(fault_rotor=1, fault_f=0.8, fault_onset_s=ONSET_S, seed=102), dict(), DURATION_S),
    "rotor2-0.5": (dict(fault_rotor=2, fault_f=0.5, fault_onset_s=ONSET_S, seed=103), dict(), DURATION_S),
    "healthy-aggressive": (dict(manoeuvre="aggressive", seed=104), dict(), DURATION_S),
    # a ground station's default streams: SCALED_IMU, SERVO_OUTPUT_RAW and ATTITUDE at 4 Hz
    "default-rates": (dict(fault_rotor=3, fault_f=0.6, fault_onset_s=ONSET_S, seed=105),
                      dict(gyro_msg="scaled", rates_hz={"SCALED_IMU": 4.0, "SERVO_OUTPUT_RAW": 4.0, "ATTITUDE": 4.0},
                           jitter_s=0.01), 30.0),
}


#: The calibration example (logs/calibration/): a healthy flight and a damaged-prop flight of one
#: quad whose CG is a few mm off centre, both with the rough vehicle file a user starts from
#: (thrust coefficient 15 % high, torque coefficient 15 % low), at 50/25 Hz telemetry.
CAL_DIR = "calibration"
CAL_DATE = "2024-01-01T00:00:00Z"
CAL_SIM = dict(cg_offset_m=(0.004, -0.003, 0.0))
CAL_RATES = {"HIGHRES_IMU": 50.0, "SERVO_OUTPUT_RAW": 25.0}
CAL_ROUGH = 0.15


def make_calibration(outdir: Path) -> list[Path]:
    """logs/calibration/: healthy.tlog (+ its rough .toml and truth), quad-calibrated.toml
    (``mavfdi calibrate healthy.tlog``), damaged-prop.tlog (rotor 2 at f = 0.75 from take-off,
    + rough .toml and truth) and damaged-prop.json (``mavfdi analyze damaged-prop.tlog
    --vehicle quad-calibrated.toml``, run from logs/)."""
    import json
    import os
    from dataclasses import replace

    from mavfdi.analysis import analyze_file
    from mavfdi.calibration import calibrate_files, write_vehicle

    d = outdir / CAL_DIR
    d.mkdir(parents=True, exist_ok=True)
    true = load_vehicle("quad-x-450")
    rough = replace(true, thrust_coeff=true.thrust_coeff * (1 + CAL_ROUGH), torque_coeff=true.torque_coeff * (1 - CAL_ROUGH))
    flights = {"healthy": (dict(manoeuvre="moderate", seed=106), 30.0),
               "damaged-prop": (dict(fault_rotor=2, fault_f=0.75, fault_onset_s=0.0, seed=107), 20.0)}
    files = []
    for name, (kw, duration) in flights.items():
        cfg = SimConfig(**CAL_SIM, **kw)
        ecfg = EmitterConfig(seed=cfg.seed, send_params_at_start=True, rates_hz=CAL_RATES)
        write_simulated_log(d / f"{name}.tlog", true, cfg, ecfg, duration, force=True, file_vehicle=rough)
        files += [d / f"{name}.tlog", d / f"{name}.toml", d / f"{name}.truth.json"]
    cwd = os.getcwd()
    os.chdir(outdir)      # paths in the files as run from logs/
    try:
        veh, _ = calibrate_files([f"{CAL_DIR}/healthy.tlog"], f"{CAL_DIR}/healthy.toml", date=CAL_DATE)
        write_vehicle(f"{CAL_DIR}/quad-calibrated.toml", veh, force=True)
        res = analyze_file(f"{CAL_DIR}/damaged-prop.tlog", f"{CAL_DIR}/quad-calibrated.toml")
        (d / "damaged-prop.json").write_text(json.dumps(res, indent=1, allow_nan=False) + "\n")
    finally:
        os.chdir(cwd)
    v = res["verdict"]
    print(f"{d}/damaged-prop.tlog with quad-calibrated.toml: rotor={v['rotor']} f={v['f']} onset_s={v['onset_s']}")
    return files + [d / "quad-calibrated.toml", d / "damaged-prop.json"]


def make(outdir: Path) -> list[Path]:
    vehicle = load_vehicle("quad-x-450")
    files = []
    for name, (sim_kw, em_kw, duration) in LOGS.items():
        cfg = SimConfig(**sim_kw)
        ecfg = EmitterConfig(seed=cfg.seed, send_params_at_start=True, **em_kw)
        path = outdir / f"{name}.tlog"
        truth = write_simulated_log(path, vehicle, cfg, ecfg, duration, force=True)
        files += [path, outdir / f"{name}.toml", outdir / f"{name}.truth.json"]
        size = path.stat().st_size
        print(f"{path}  {size / 1e3:7.1f} kB  rotor={truth['rotor']} f={truth['f']} onset_s={truth['onset_s']}")
    return files + make_calibration(outdir)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare logs/ with a fresh regeneration")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "logs")
    args = ap.parse_args()
    if not args.check:
        args.out.mkdir(parents=True, exist_ok=True)
        make(args.out)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        bad = [str(p.relative_to(tmp)) for p in make(Path(tmp))
               if not (args.out / p.relative_to(tmp)).exists()
               or not filecmp.cmp(p, args.out / p.relative_to(tmp), shallow=False)]
    if bad:
        print("differs: " + ", ".join(bad), file=sys.stderr)
        return 1
    print("logs/ is reproduced byte for byte")
    return 0


if __name__ == "__main__":
    sys.exit(main())
