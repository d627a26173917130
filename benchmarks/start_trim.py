"""The start-trim reading (a rotor weak from take-off, read without a calibration) on
vehicles whose trim varies as real ones do.

    python benchmarks/start_trim.py                 # held-out seeds 300-303
    python benchmarks/start_trim.py --seeds 0 1     # design seeds
    python benchmarks/start_trim.py --json out.json

Each flight is a new vehicle with the real-like variability (``simulate --variability
real-like``: its own per-rotor efficiency offsets, drifting efficiencies and trim torques,
an airspeed trim) and a CG offset drawn per flight (``--cg-sd`` m in x and y), flown in the
moderate manoeuvre for ``--duration`` s.  Quad X and hexa X, at 200/50 and 25/10 Hz
gyro/servo.  Per seed: every rotor at f = 0.5 and 0.75 from take-off, and ``--healthy``
healthy flights.  Counted from the detector's ``start_trim`` (what ``mavfdi analyze``
reports as "motor N weak from start"): the damaged rotor read, its size (median
abs(f_read - f)), another rotor read, and healthy flights read as a weak rotor.  The
detector runs on the simulator's samples directly (no MAVLink), with the built-in vehicle
file of the frame, which the real-like vehicle differs from by its own rotors and CG.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from _report import map_jobs  # noqa: E402  (benchmarks/, the script's own folder)
from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.samples import SampleArrays  # noqa: E402
from mavfdi.sim.frames import frame_vehicle  # noqa: E402
from mavfdi.sim.plant import SimConfig, simulate_flight, with_variability  # noqa: E402

FRAMES = ("quad-x-450", "hexa-x")
RATES = ((200.0, 50.0), (25.0, 10.0))
F_VALUES = (0.5, 0.75)


def _fly(job) -> dict:
    frame, rates, seed, k, rotor, f, duration, cg_sd = job
    v = frame_vehicle(frame)
    rng = np.random.default_rng([seed, k, 77])
    cg = (float(rng.normal(0, cg_sd)), float(rng.normal(0, cg_sd)), 0.0)
    cfg = with_variability(SimConfig(seed=300_000 + 1000 * seed + k, manoeuvre="moderate", cg_offset_m=cg,
                                     fault_rotor=rotor, fault_f=f if rotor else 1.0, fault_onset_s=0.0),
                           "real-like")
    r = simulate_flight(v, cfg, duration, rates[0], rates[1])
    det = Detector(v)
    det.run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo))
    st = det.start_trim or {}
    return {"frame": frame, "rates": f"{rates[0]:g}/{rates[1]:g}", "seed": seed, "rotor": rotor, "f": f,
            "read_motor": st.get("motor"), "read_f": st.get("f")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[300, 301, 302, 303],
                    help="default 300-303: held out, never used for a choice")
    ap.add_argument("--duration", type=float, default=30.0, help="flight length, s")
    ap.add_argument("--cg-sd", type=float, default=0.004, help="per-flight CG offset, 1 sigma in x and y, m")
    ap.add_argument("--healthy", type=int, default=12, help="healthy flights per seed, frame and rates")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", help="write the figures here")
    a = ap.parse_args()
    jobs = []
    for frame in FRAMES:
        n = frame_vehicle(frame).n_motors
        for rates in RATES:
            for seed in a.seeds:
                k = 0
                for f in F_VALUES:
                    for rotor in range(1, n + 1):
                        jobs.append((frame, rates, seed, k, rotor, f, a.duration, a.cg_sd))
                        k += 1
                for _ in range(a.healthy):
                    jobs.append((frame, rates, seed, k, None, 1.0, a.duration, a.cg_sd))
                    k += 1
    t0 = time.perf_counter()
    res = map_jobs(_fly, jobs, a.jobs)
    wall = time.perf_counter() - t0
    print(f"start-trim reading, real-like variability, CG sd {1000 * a.cg_sd:g} mm per flight, {a.duration:g} s "
          f"flights, seeds {' '.join(map(str, a.seeds))}")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}; "
          f"{len(jobs)} flights in {wall:.0f} s ({a.jobs} processes)")
    table = []
    for frame in FRAMES:
        for rates in RATES:
            rk = f"{rates[0]:g}/{rates[1]:g}"
            mine = [r for r in res if r["frame"] == frame and r["rates"] == rk]
            row = {"frame": frame, "rates": rk}
            for f in F_VALUES:
                d = [r for r in mine if r["rotor"] is not None and r["f"] == f]
                hit = [r for r in d if r["read_motor"] == r["rotor"]]
                wrong = [r for r in d if r["read_motor"] not in (None, r["rotor"])]
                err = [abs(r["read_f"] - r["f"]) for r in hit if r["read_f"] is not None]
                row[str(f)] = {"n": len(d), "read": len(hit), "wrong": len(wrong),
                               "median_abs_df": round(float(np.median(err)), 3) if err else None}
            h = [r for r in mine if r["rotor"] is None]
            row["healthy"] = {"n": len(h), "read_weak": sum(1 for r in h if r["read_motor"] is not None)}
            table.append(row)
            parts = [f"f = {f}: read {row[str(f)]['read']}/{row[str(f)]['n']} "
                     f"({100 * row[str(f)]['read'] / max(row[str(f)]['n'], 1):.0f} %), wrong motor "
                     f"{row[str(f)]['wrong']}, median abs(df) {row[str(f)]['median_abs_df']}" for f in F_VALUES]
            print(f"{frame} {rk} Hz: " + "; ".join(parts) +
                  f"; healthy read as weak {row['healthy']['read_weak']}/{row['healthy']['n']}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"seeds": a.seeds, "duration_s": a.duration, "cg_sd_m": a.cg_sd, "table": table}, fh, indent=1)


if __name__ == "__main__":
    main()
