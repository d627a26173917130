"""Compile time of the detector's compiled steps, their load time from the cache, and the
detector's speed per step.

* cold: a fresh process with an empty numba cache (``NUMBA_CACHE_DIR``, a new temporary
  directory) runs :func:`mavfdi.monitor.warm`, which compiles every entry point: what
  the first run after an install pays (wall clock of the call, and the CPU time of the
  whole process, which a shared machine's other load disturbs less);
* warm: a fresh process on the cache the cold run left, the same call: what every later
  command pays;
* steps: a two-minute simulated flight (quad-x-450, moderate manoeuvres, 200 Hz gyro,
  50 Hz servo, motor 2 at f = 0.6 from 70 s) through the detector sample by sample (the
  live path) and in the compiled batch loop, in this process, steps per second.

Each figure is the median of ``--repeats`` runs (cold and warm interleaved).
Usage: ``python benchmarks/compile_time.py [--repeats 3] [--no-steps] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

_CHILD = ("import time; t0 = time.perf_counter(); import mavfdi.monitor as m; t1 = time.perf_counter(); "
          "w = m.warm(); print(t1 - t0, w)")


def _child(cache_dir: str) -> tuple[float, float, float]:
    """(import s, warm() s, the child's CPU s) of one fresh process on ``cache_dir``."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir, PYTHONPATH=str(REPO))
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    p = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True, env=env, cwd=REPO)
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(p.stderr.strip()[-2000:])
    imp, warm = (float(x) for x in p.stdout.split()[-2:])
    return imp, warm, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def step_speed(repeats: int) -> dict:
    sys.path.insert(0, str(REPO))
    from mavfdi.monitor import Detector
    from mavfdi.samples import SampleArrays
    from mavfdi.sim.plant import SimConfig, simulate_flight
    from mavfdi.vehicle import load_vehicle
    veh = load_vehicle("quad-x-450")
    r = simulate_flight(veh, SimConfig(manoeuvre="moderate", fault_rotor=2, fault_f=0.6, fault_onset_s=70.0,
                                       seed=11), 120.0, 200.0, 50.0)
    a = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    Detector(veh).run_arrays(a)                      # compiled code loaded before timing
    live, batch = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        Detector(veh).run(a.iter_samples())
        live.append(len(a.gyro_t) / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        Detector(veh).run_arrays(a)
        batch.append(len(a.gyro_t) / (time.perf_counter() - t0))
    return {"per_sample_steps_per_s": round(statistics.median(live)),
            "batch_steps_per_s": round(statistics.median(batch)),
            "runs": {"per_sample": [round(x) for x in live], "batch": [round(x) for x in batch]}}


def main(repeats: int, steps: bool = True) -> dict:
    cold, cold_cpu, warm, imports = [], [], [], []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory(prefix="mavfdi-numba-") as d:
            _, c, cpu = _child(d)
            cold.append(c)
            cold_cpu.append(cpu)
            imp, w, _ = _child(d)
            warm.append(w)
            imports.append(imp)
    return {"cold_compile_s": round(statistics.median(cold), 2),
            "cold_process_cpu_s": round(statistics.median(cold_cpu), 2),
            "warm_load_s": round(statistics.median(warm), 3),
            "import_monitor_s": round(statistics.median(imports), 3),
            "runs": {"cold": [round(x, 2) for x in cold], "cold_cpu": [round(x, 2) for x in cold_cpu],
                     "warm": [round(x, 3) for x in warm]},
            "steps": step_speed(repeats) if steps else None,
            "machine": {"python": platform.python_version(), "cores": os.cpu_count(),
                        "load_avg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the result here")
    ap.add_argument("--no-steps", action="store_true", help="compile and load times only")
    args = ap.parse_args()
    r = main(args.repeats, steps=not args.no_steps)
    s = r["steps"]
    print(f"compile (empty cache): {r['cold_compile_s']:.1f} s median of {r['runs']['cold']} "
          f"(the whole process's CPU: {r['cold_process_cpu_s']:.1f} s); "
          f"load from the cache: {r['warm_load_s']:.3f} s; import mavfdi.monitor: {r['import_monitor_s']:.3f} s")
    if s:
        print(f"detector step: {s['per_sample_steps_per_s']:,} steps/s sample by sample, "
              f"{s['batch_steps_per_s']:,} steps/s in the batch loop (medians of {args.repeats})")
    print(f"load average {r['machine']['load_avg']:.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
