"""Damage present from take-off, found with a calibrated vehicle.

    python benchmarks/calibration.py                 # the whole grid (~3 min on 2 cores)
    python benchmarks/calibration.py --json out.json

For each frame (quad X and quad +, the built-in 450 quads) and each rate pair
(gyro/servo 200/50, 50/25, 25/10 Hz):

1. the vehicle flies with its CG off centre (x +4 mm, y -3 mm); the vehicle file
   it is calibrated from is rough: thrust coefficient 15 % high, torque
   coefficient 15 % low (``mavfdi simulate --rough 0.15``);
2. it is calibrated on ONE healthy 30 s flight (gentle manoeuvres, seed A);
3. other flights of the same vehicle (other seeds, 15 s, hover) carry rotor
   1..4 at f = 0.7, 0.75, 0.8 from t = 0: "named" means a fault status on the
   right rotor with abs(f-hat - f) <= 0.05 within 10 s of the start (the time
   is printed), and the flight's verdict names that rotor;
4. f = 0.9 from t = 0, each rotor: "warned" means a WARNING or CRITICAL naming
   that rotor within 10 s and none naming another;
5. healthy flights (30 s: hover, gentle manoeuvres, stronger gusts): "quiet"
   means no alert at all.

The same flights analysed with the rough file alone (no calibration) are
counted too: with "a fault is a change" a damage from take-off is learned as
the new normal.  Sample flights come from the simulator directly (no MAVLink),
through the same detector as ``mavfdi analyze``.  The exit code is 1 when a
must-show criterion fails.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mavfdi.calibration import Flight, calibrate, sha256_arrays  # noqa: E402
from mavfdi.isolation import STATUS_CODES, Status  # noqa: E402
from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.samples import SampleArrays  # noqa: E402
from mavfdi.sim import SimConfig, simulate_flight  # noqa: E402
from mavfdi.vehicle import load_vehicle  # noqa: E402

FRAMES = ("quad-x-450", "quad-plus-450")
RATES = ((200.0, 50.0), (50.0, 25.0), (25.0, 10.0))
F_NAMED = (0.7, 0.75, 0.8)
F_WARN = 0.9
CG = (0.004, -0.003, 0.0)
ROUGH = 0.15
WITHIN_S = 10.0
F_TOL = 0.05
FAULT = STATUS_CODES[Status.FAULT]


def fly(vehicle, rates, seed, duration, **kw) -> SampleArrays:
    cfg = SimConfig(cg_offset_m=CG, seed=seed, fault_onset_s=0.0, **kw)
    r = simulate_flight(vehicle, cfg, duration, rates[0], rates[1])
    return SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)


def detect(vehicle, arrays):
    det = Detector(vehicle)
    det.run_arrays(arrays)
    return det.history.arrays(), det.alerts


def named(hist, rotor, f) -> tuple[bool, float | None, float | None]:
    """(named within WITHIN_S with abs(df) <= F_TOL and verdict right, time, f-hat at WITHIN_S)."""
    st, t = hist["status"], hist["t_s"]
    fault = st == FAULT
    ok = fault & (hist["rotor"] == rotor) & (np.abs(hist["f_hat"][:, rotor - 1] - f) <= F_TOL) & (t <= WITHIN_S)
    t_named = float(t[ok][0]) if ok.any() else None
    verdict = int(np.argmax(np.bincount(hist["rotor"][fault]))) if fault.any() else None
    k = int(np.searchsorted(t, WITHIN_S))
    f10 = float(hist["f_hat"][min(k, len(t) - 1), rotor - 1])
    return t_named is not None and verdict == rotor, t_named, f10


def warned(alerts, rotor) -> bool:
    mine = [a for a in alerts if a.severity in ("WARNING", "CRITICAL") and f"motor {rotor}" in a.text]
    other = [a for a in alerts if a.severity in ("WARNING", "CRITICAL") and f"motor {rotor}" not in a.text]
    return bool(mine) and mine[0].t_s <= WITHIN_S and not other


def run_cell(frame: str, rates, seed: int) -> dict:
    true = load_vehicle(frame)
    rough = replace(true, thrust_coeff=true.thrust_coeff * (1 + ROUGH), torque_coeff=true.torque_coeff * (1 - ROUGH),
                    name=f"{frame}-rough")
    t0 = time.perf_counter()
    cal_arr = fly(true, rates, seed, 30.0, manoeuvre="moderate")
    cal, table = calibrate([Flight("calibration", sha256_arrays(cal_arr), cal_arr, rough)], rough)
    t_cal = time.perf_counter() - t0
    rows = {"frame": frame, "gyro_hz": rates[0], "servo_hz": rates[1], "calibrate_s": round(t_cal, 2),
            "kT_error": round(cal.thrust_coeff / true.thrust_coeff - 1, 4),
            "identified": sorted(table["identified"]), "not_identified": table["not_identified"]}
    named_n, named_t, df10, rough_named = 0, [], [], 0
    k = 0
    for rotor in range(1, true.n_motors + 1):
        for f in F_NAMED:
            k += 1
            arr = fly(true, rates, seed + 1000 + k, 15.0, fault_rotor=rotor, fault_f=f)
            h, _ = detect(cal, arr)
            ok, tn, f10 = named(h, rotor, f)
            named_n += ok
            named_t.append(tn if tn is not None else np.inf)
            df10.append(abs(f10 - f))
            h, _ = detect(rough, arr)
            rough_named += named(h, rotor, f)[0]
    warn_n, rough_warn = 0, 0
    for rotor in range(1, true.n_motors + 1):
        arr = fly(true, rates, seed + 2000 + rotor, 15.0, fault_rotor=rotor, fault_f=F_WARN)
        warn_n += warned(detect(cal, arr)[1], rotor)
        rough_warn += warned(detect(rough, arr)[1], rotor)
    quiet_n, healthy = 0, [dict(manoeuvre="hover"), dict(manoeuvre="moderate"), dict(manoeuvre="hover",
                                                                                    disturbance_nm=0.1)]
    for i, kw in enumerate(healthy):
        arr = fly(true, rates, seed + 3000 + i, 30.0, **kw)
        quiet_n += not detect(cal, arr)[1]
    n = true.n_motors * len(F_NAMED)
    rows.update({"named": named_n, "named_of": n, "named_max_s": round(max(named_t), 3),
                 "df_at_10s_max": round(max(df10), 4), "warned": warn_n, "warned_of": true.n_motors,
                 "quiet": quiet_n, "quiet_of": len(healthy), "rough_named": rough_named,
                 "rough_warned": rough_warn})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    t0 = time.perf_counter()
    cells = [run_cell(fr, rt, args.seed * 10_000 + 100 * i + 10 * j)
             for i, fr in enumerate(FRAMES) for j, rt in enumerate(RATES)]
    print("| frame | gyro/servo Hz | named f 0.7-0.8 (<= 10 s, abs df <= 0.05) | latest named, s | "
          "max abs df at 10 s | f 0.9 warned | healthy quiet | rough file alone: named, warned | kT error after |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c in cells:
        print(f"| {c['frame']} | {c['gyro_hz']:g}/{c['servo_hz']:g} | {c['named']}/{c['named_of']} | "
              f"{c['named_max_s']:.2f} | {c['df_at_10s_max']:.3f} | {c['warned']}/{c['warned_of']} | "
              f"{c['quiet']}/{c['quiet_of']} | {c['rough_named']}, {c['rough_warned']} | {100 * c['kT_error']:+.1f} % |")
    print()
    for c in cells:
        print(f"{c['frame']} {c['gyro_hz']:g}/{c['servo_hz']:g} Hz: identified {', '.join(c['identified'])}; "
              f"refused: " + "; ".join(f"{k}: {v}" for k, v in c["not_identified"].items()))
    print(f"\n{len(cells)} calibrations, {sum(c['named_of'] + c['warned_of'] + c['quiet_of'] for c in cells)} "
          f"test flights in {time.perf_counter() - t0:.0f} s (shared 2-core machine: an upper bound)")
    if args.json:
        args.json.write_text(json.dumps({"seed": args.seed, "cells": cells}, indent=1) + "\n")
    ok = all(c["named"] == c["named_of"] and c["named_max_s"] <= WITHIN_S and c["warned"] == c["warned_of"]
             and c["quiet"] == c["quiet_of"] for c in cells)
    print("must-show:", "PASS" if ok else "FAIL")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
