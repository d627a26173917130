"""Motor history over a fleet's worth of logs: time per log with ``analyze --jobs N --history``,
and the same history through the Dask snippet of docs/motor-health.md.

    python benchmarks/motor_history_fleet.py                  # 200 logs, 2 jobs
    python benchmarks/motor_history_fleet.py --logs 50 --jobs 1 2

Writes ``--logs`` simulated dataflash .bin flights of one quad (real-like variability, its
own rotors, 120 s each, IMU 25 Hz / RCOU 10 Hz; every 10th from take-off with one rotor at
f = 0.85) in a temporary directory, calibrates from three healthy ones (``calibrate``), then
times ``mavfdi analyze DIR --vehicle cal.toml --history h.json --jobs N`` (a child process,
wall clock, median of ``--repeat`` runs) and runs the Dask snippet (two local worker
processes) over the same directory: the two histories must be equal.  Prints seconds per
log, the flagged flights, and whether the histories agree.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def snippet() -> str:
    text = (REPO / "docs" / "motor-health.md").read_text()
    section = text[text.index("## A fleet on a cluster"):]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    return m.group(1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--logs", type=int, default=200)
    ap.add_argument("--jobs", type=int, nargs="+", default=[2])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--no-dask", action="store_true")
    a = ap.parse_args()
    sys.path.insert(0, str(REPO))
    from mavfdi.sim.binlog import write_simulated_bin
    from mavfdi.sim.plant import SimConfig, with_variability
    from mavfdi.vehicle import load_vehicle

    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    v = load_vehicle("quad-x-450")
    rng = np.random.default_rng(77)
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "flights").mkdir()
        (d / "cal").mkdir()
        t0 = time.perf_counter()
        for k in range(a.logs + 3):
            where = "cal" if k < 3 else "flights"
            rotor = (k // 10) % 4 + 1 if (k >= 3 and k % 10 == 9) else None
            cg = (float(rng.normal(0, 0.002)), float(rng.normal(0, 0.002)), 0.0)
            cfg = with_variability(SimConfig(seed=9000 + k, vehicle_seed=21, manoeuvre="moderate", cg_offset_m=cg,
                                             fault_rotor=rotor, fault_f=0.85 if rotor else 1.0), "real-like")
            write_simulated_bin(d / where / f"flight{k:04d}.bin", v, cfg, a.duration, 25.0, 10.0,
                                vehicle_file=False)
        sim_s = time.perf_counter() - t0
        cal = subprocess.run([sys.executable, "-m", "mavfdi", "calibrate", *sorted(str(p) for p in (d / "cal").glob("*.bin")),
                              "--out", str(d / "cal.toml"), "--vehicle", "quad-x-450"],
                             cwd=d, env=env, capture_output=True, text=True)
        if cal.returncode != 0:
            sys.exit(cal.stderr)
        print(f"motor history fleet: {a.logs} dataflash logs of {a.duration:g} s (simulated in {sim_s:.0f} s), "
              f"machine {platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}")
        hist = None
        for jobs in a.jobs:
            walls = []
            for rep in range(a.repeat):
                out = d / f"h-{jobs}-{rep}.json"
                t = time.perf_counter()
                r = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", "flights", "--vehicle", "cal.toml",
                                    "--history", str(out), "--jobs", str(jobs)], cwd=d, env=env,
                                   capture_output=True, text=True)
                walls.append(time.perf_counter() - t)
                if r.returncode != 0:
                    sys.exit(r.stderr[-2000:])
                hist = json.loads(out.read_text())
            w = statistics.median(walls)
            print(f"  analyze --jobs {jobs} --history: {w:.0f} s wall (median of {a.repeat}), "
                  f"{w / a.logs:.2f} s per log")
        flagged = [(f["source"], f["flagged_motor"], f["finding"]) for f in hist["flights"] if f["flagged_motor"]]
        truth = [f"flight{k:04d}.bin" for k in range(3, a.logs + 3) if k % 10 == 9]
        print(f"  flagged {len(flagged)} of {len(hist['flights'])}: {flagged[:8]}{' ...' if len(flagged) > 8 else ''}")
        print(f"  damaged flights {len(truth)}, flagged among them {sum(1 for s, _, _ in flagged if s in truth)}")
        if not a.no_dask:
            code = snippet() + "\nimport json\nPath('dask.json').write_text(json.dumps(hist))\n"
            t = time.perf_counter()
            r = subprocess.run([sys.executable, "-c", code], cwd=d, env=env, capture_output=True, text=True)
            w = time.perf_counter() - t
            if r.returncode != 0:
                sys.exit(r.stderr[-3000:])
            dask_hist = json.loads((d / "dask.json").read_text())
            same = dask_hist == hist
            print(f"  Dask snippet (2 local workers): {w:.0f} s wall, {w / a.logs:.2f} s per log; "
                  f"history {'equal to' if same else 'DIFFERENT from'} analyze --history's")
            if not same:
                sys.exit(1)


if __name__ == "__main__":
    main()
