"""Throughput of ``mavfdi analyze`` against a plain pymavlink read of the same log (issue 5, part 3).

:func:`run_throughput` builds (once, cached in ``cache_dir``) a simulated .tlog
of ``minutes`` with HIGHRES_IMU 200 Hz, SERVO_OUTPUT_RAW 50 Hz, ATTITUDE 25 Hz,
HEARTBEAT and SYS_STATUS 1 Hz (the simulator's default emitter rates), then
times, side by side in one run, each ``repeats`` times (medians):

(a) ``mavutil.mavlink_connection(path)`` + ``recv_match(type=[...])`` until None
    (:func:`mavfdi.mavlink.pymavlink_count`);
(b) ``mavfdi.analysis.analyze_file(path)`` (the library call behind ``mavfdi analyze``);
(c) ``read_log(fast=True)`` + :func:`mavfdi.fastpath.run`: what (b) costs once the
    Detector step uses the fast path;

and profiles the Detector step alone (samples/s, Python and fast path).  The
result holds the medians and the ratios (b)/(a) and (c)/(a); the target is <= 0.1.
Run it as ``mavfdi bench throughput`` or ``python benchmarks/throughput.py``.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from pathlib import Path

TYPES = ["HIGHRES_IMU", "SERVO_OUTPUT_RAW", "ATTITUDE", "HEARTBEAT"]
VEHICLE = "quad-x-450"


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/mavfdi`` (``~/.cache/mavfdi``): where the synthetic log is kept."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mavfdi"


def build_log(minutes: float, cache_dir: Path) -> Path:
    """The synthetic log of ``minutes`` (moderate manoeuvres, motor 2 at 0.6 from 70 %), built once."""
    from .sim.emitter import EmitterConfig, run_to_tlog
    from .sim.plant import Plant, SimConfig
    from .vehicle import load_vehicle

    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / f"throughput-{minutes:g}min.tlog"
    if not path.exists():
        plant = Plant(load_vehicle(VEHICLE), SimConfig(manoeuvre="moderate", fault_rotor=2, fault_f=0.6,
                                                       fault_onset_s=minutes * 60 * 0.7, seed=11))
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        run_to_tlog(plant, EmitterConfig(seed=11), minutes * 60.0, tmp)
        os.replace(tmp, path)
    return path


def _pymavlink_read(path: Path) -> int:
    from .mavlink import pymavlink_count

    return pymavlink_count(path, TYPES)


def _analyze_python(path: Path) -> dict:
    from .analysis import analyze_file

    return analyze_file(path)


def _analyze_fast(path: Path) -> int:
    from . import fastpath
    from .mavlink import read_log
    from .tuning import Tuning
    from .vehicle import load_vehicle

    data = read_log(path, load_vehicle(VEHICLE), fast=True)
    res = fastpath.run(data.vehicle, Tuning(), data.arrays)
    return len(res.history["t_s"])


def _timed(fn, *a, repeats: int) -> tuple[float, list[float], object]:
    ts, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn(*a)
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts), ts, out


def step_profile(path: Path) -> dict:
    """Detector step alone: gyro steps per second, Python vs fast path (reading excluded)."""
    from . import fastpath
    from .mavlink import read_log
    from .monitor import Detector
    from .samples import SampleArrays
    from .vehicle import load_vehicle

    data = read_log(path, load_vehicle(VEHICLE), fast=True)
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


def run_throughput(minutes: float = 10.0, repeats: int = 5, cache_dir: Path | None = None) -> dict:
    """The measurement (see the module docstring) as a JSON-ready dict."""
    if not minutes > 0 or repeats < 1:
        raise ValueError("minutes must be > 0 and repeats >= 1")
    path = build_log(minutes, cache_dir or default_cache_dir())
    _analyze_fast(path)  # warm numba caches (tlog scan, kernel) before timing
    t_read, r_all, n_msgs = _timed(_pymavlink_read, path, repeats=repeats)
    t_fast, f_all, n_steps = _timed(_analyze_fast, path, repeats=repeats)
    t_an, a_all, res = _timed(_analyze_python, path, repeats=max(1, min(repeats, 3)))
    return {
        "log": {"path": str(path), "minutes": minutes, "bytes": path.stat().st_size,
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
