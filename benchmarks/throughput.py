"""Throughput of ``mavfdi analyze`` against a plain pymavlink read of the same log (issue 5, part 3).

Builds (once, cached under ``benchmarks/.cache/``) a 10-minute simulated .tlog
with HIGHRES_IMU 200 Hz, SERVO_OUTPUT_RAW 50 Hz, ATTITUDE 25 Hz, HEARTBEAT and
SYS_STATUS 1 Hz (the simulator's default emitter rates), then times, side by
side in one run, each ``--repeats`` times (medians):

(a) ``mavutil.mavlink_connection(path)`` + ``recv_match(type=[...])`` until None;
(b) ``mavfdi.analysis.analyze_file(path)`` (the library call behind ``mavfdi analyze``);
(c) ``read_log(fast=True)`` + :func:`mavfdi.fastpath.run` + alert replay: what (b)
    costs once the Detector step uses the fast path;
and profiles the Detector step alone (samples/s, Python and fast path).

Prints JSON with the medians and the ratios (b)/(a) and (c)/(a); the target is <= 0.1.
Usage: ``python benchmarks/throughput.py [--minutes 10] [--repeats 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
TYPES = ["HIGHRES_IMU", "SERVO_OUTPUT_RAW", "ATTITUDE", "HEARTBEAT"]


def build_log(minutes: float) -> Path:
    from mavfdi.sim.emitter import EmitterConfig, run_to_tlog
    from mavfdi.sim.plant import Plant, SimConfig
    from mavfdi.vehicle import load_vehicle

    cache = HERE / ".cache"
    cache.mkdir(exist_ok=True)
    path = cache / f"throughput-{minutes:g}min.tlog"
    if not path.exists():
        veh = load_vehicle("quad-x-450")
        plant = Plant(veh, SimConfig(manoeuvre="moderate", fault_rotor=2, fault_f=0.6,
                                     fault_onset_s=minutes * 60 * 0.7, seed=11))
        tmp = path.with_suffix(".tmp")
        run_to_tlog(plant, EmitterConfig(seed=11), minutes * 60.0, tmp)
        os.replace(tmp, path)
    return path


def pymavlink_read(path: Path) -> int:
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(str(path))
    n = 0
    while m.recv_match(type=TYPES) is not None:
        n += 1
    m.close()
    return n


def analyze_python(path: Path) -> dict:
    from mavfdi.analysis import analyze_file
    return analyze_file(path)


def analyze_fast(path: Path) -> int:
    from mavfdi import fastpath
    from mavfdi.mavlink import read_log
    from mavfdi.tuning import Tuning
    from mavfdi.vehicle import load_vehicle

    data = read_log(path, load_vehicle("quad-x-450"), fast=True)
    res = fastpath.run(data.vehicle, Tuning(), data.arrays)
    return len(res.history["t_s"])


def timed(fn, *a, repeats: int) -> tuple[float, list[float], object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*a)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts, out


def step_profile(path: Path) -> dict:
    """Detector step alone: gyro steps per second, Python vs fast path (reading excluded)."""
    from mavfdi import fastpath
    from mavfdi.mavlink import read_log
    from mavfdi.monitor import Detector
    from mavfdi.samples import SampleArrays
    from mavfdi.vehicle import load_vehicle

    data = read_log(path, load_vehicle("quad-x-450"), fast=True)
    a = data.arrays
    k = min(len(a.gyro_t), 24000)  # two minutes of Python is enough to measure
    tk = a.gyro_t[k - 1]
    part = SampleArrays(a.gyro_t[:k], a.gyro[:k], a.servo_t[a.servo_t <= tk], a.servo[a.servo_t <= tk],
                        [e for e in a.events if e.t_s <= tk])
    t0 = time.perf_counter()
    Detector(data.vehicle).run(part.iter_samples())
    py = k / (time.perf_counter() - t0)
    fastpath.run(data.vehicle, None, part)           # compile / load the cache
    t0 = time.perf_counter()
    fastpath.run(data.vehicle, None, a, alerts=False)
    fast = len(a.gyro_t) / (time.perf_counter() - t0)
    return {"python_steps_per_s": round(py), "fastpath_steps_per_s": round(fast)}


def main(minutes: float = 10.0, repeats: int = 5) -> dict:
    path = build_log(minutes)
    analyze_fast(path)  # warm numba caches (tlog scan, kernel) before timing
    t_read, r_all, n_msgs = timed(pymavlink_read, path, repeats=repeats)
    t_fast, f_all, n_steps = timed(analyze_fast, path, repeats=repeats)
    t_an, a_all, res = timed(analyze_python, path, repeats=max(1, min(repeats, 3)))
    out = {
        "log": {"path": str(path.relative_to(HERE.parent)), "minutes": minutes, "bytes": path.stat().st_size,
                "messages_read": n_msgs, "gyro_steps": n_steps},
        "pymavlink_read_s": round(t_read, 3),
        "analyze_file_s": round(t_an, 3),
        "read_log_plus_fastpath_s": round(t_fast, 3),
        "ratio_analyze_file": round(t_an / t_read, 4),
        "ratio_with_fastpath": round(t_fast / t_read, 4),
        "target_ratio": 0.1,
        "runs_s": {"pymavlink": [round(x, 3) for x in r_all], "analyze_file": [round(x, 3) for x in a_all],
                   "fastpath": [round(x, 3) for x in f_all]},
        "detector_step": step_profile(path),
        "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
                    "cores": os.cpu_count()},
        "verdict_analyze_file": (res.get("verdict") or {}).get("status") if isinstance(res, dict) else None,
    }
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    r = main(args.minutes, args.repeats)
    print(json.dumps(r, indent=2))
    print(f"ratio analyze_file / pymavlink read = {r['ratio_analyze_file']:.3f}; "
          f"with the fast path = {r['ratio_with_fastpath']:.3f} (target <= 0.1)")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
