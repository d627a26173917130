"""Throughput of ``mavfdi analyze`` against a bare pymavlink read of the same log.

:func:`run_throughput` builds (once, cached in ``cache_dir``) simulated .tlogs
with the simulator's default streams (HIGHRES_IMU 200 Hz, SERVO_OUTPUT_RAW 50
Hz, ATTITUDE 25 Hz, HEARTBEAT and SYS_STATUS 1 Hz; moderate manoeuvres, motor
2 at f = 0.6 from 70 % of the flight): one continuous log of each length in
``minutes``, and with ``reboot`` a log of two flights of half the first length
in one file, the second after a reboot (its boot clock starts again at 0 while
the tlog time goes on).  For each log it times, side by side and interleaved,
``repeats`` times (medians):

(a) the bare pymavlink read: ``mavutil.mavlink_connection`` + ``recv_match`` of
    the messages mavfdi uses until None, in-process
    (:func:`mavfdi.mavlink.pymavlink_count`);
(b) ``mavfdi analyze LOG --json OUT`` as a fresh process, wall clock, start-up
    (imports, loading the compiled detector) included; the package is
    byte-compiled first, as ``pip install`` leaves it (without ``.pyc`` files
    every process would compile mavfdi's sources again, ~0.15 s here);
(c) :func:`mavfdi.analysis.analyze_file` in-process, after a warm-up call.

It also times the detector step alone on the first log: steps per second fed
sample by sample (the live path) and in the compiled batch loop.  Targets:
(b)/(a) <= 0.2 on 10 minutes (goal 0.1), <= 0.1 on 60 minutes; (c)/(a) <= 0.05.
Run it as ``mavfdi bench throughput`` or ``python benchmarks/throughput.py``.
"""

from __future__ import annotations

import os
import platform
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

TYPES = ["HIGHRES_IMU", "SERVO_OUTPUT_RAW", "ATTITUDE", "HEARTBEAT", "PARAM_VALUE"]
VEHICLE = "quad-x-450"


def default_cache_dir() -> Path:
    """``$XDG_CACHE_HOME/mavfdi`` (``~/.cache/mavfdi``): where the synthetic logs are kept."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mavfdi"


def _fly(minutes: float, seed: int, path: Path) -> None:
    from .sim.emitter import EmitterConfig, run_to_tlog
    from .sim.plant import Plant, SimConfig
    from .vehicle import load_vehicle
    plant = Plant(load_vehicle(VEHICLE), SimConfig(manoeuvre="moderate", fault_rotor=2, fault_f=0.6,
                                                   fault_onset_s=minutes * 60 * 0.7, seed=seed))
    run_to_tlog(plant, EmitterConfig(seed=seed), minutes * 60.0, path)


def build_log(minutes: float, cache_dir: Path, reboot: bool = False) -> Path:
    """The synthetic log (see the module docstring), built once and kept in ``cache_dir``."""
    from .mavlink import TlogWriter, tlog_records
    cache_dir.mkdir(parents=True, exist_ok=True)
    path = cache_dir / (f"throughput-{minutes:g}min-reboot.tlog" if reboot else f"throughput-{minutes:g}min.tlog")
    if path.exists():
        return path
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    if not reboot:
        _fly(minutes, 11, tmp)
    else:
        a, b = tmp.with_suffix(".a"), tmp.with_suffix(".b")
        _fly(minutes / 2, 21, a)
        _fly(minutes / 2, 22, b)
        da, db = a.read_bytes(), b.read_bytes()
        ra, rb = tlog_records(da), tlog_records(db)
        shift = ra[-1].t_us - rb[0].t_us + 2_000_000          # the second flight 2 s after the first
        with TlogWriter(tmp) as w:
            for r in ra:
                w.write(r.t_us / 1e6, da[r.packet_start:r.end])
            for r in rb:
                w.write((r.t_us + shift) / 1e6, db[r.packet_start:r.end])
        a.unlink()
        b.unlink()
    os.replace(tmp, path)
    return path


def _pymavlink_read(path: Path) -> tuple[float, int]:
    from .mavlink import pymavlink_count
    t0 = time.perf_counter()
    n = pymavlink_count(path, TYPES)
    return time.perf_counter() - t0, n


def _analyze_process(path: Path) -> float:
    from .selftest import child_env, python_cmd
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        p = subprocess.run(python_cmd("analyze", str(path), "--json", str(Path(d) / "r.json")),
                           capture_output=True, text=True, env=child_env())
        dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"mavfdi analyze failed: {p.stderr.strip()}")
    return dt


def _analyze_file(path: Path) -> tuple[float, dict]:
    from .analysis import analyze_file
    t0 = time.perf_counter()
    res = analyze_file(path)
    return time.perf_counter() - t0, res


def measure(path: Path, repeats: int) -> dict:
    """(a), (b), (c) of the module docstring on one log, interleaved; medians and ratios."""
    _analyze_file(path)                          # warm: compiled code loaded, the file in the page cache
    _analyze_process(path)
    runs: dict[str, list[float]] = {"pymavlink_read_s": [], "analyze_process_s": [], "analyze_file_s": []}
    n_msgs, res = 0, {}
    for _ in range(repeats):
        t, n_msgs = _pymavlink_read(path)
        runs["pymavlink_read_s"].append(t)
        runs["analyze_process_s"].append(_analyze_process(path))
        t, res = _analyze_file(path)
        runs["analyze_file_s"].append(t)
    med = {k: statistics.median(v) for k, v in runs.items()}
    return {"path": str(path), "bytes": path.stat().st_size, "messages_read": n_msgs, "gyro_steps": res.get("samples"),
            "verdict": (res.get("verdict") or {}).get("status"), "clock_resets": res.get("clock_resets"),
            **{k: round(v, 3) for k, v in med.items()},
            "ratio_process": round(med["analyze_process_s"] / med["pymavlink_read_s"], 4),
            "ratio_analyze_file": round(med["analyze_file_s"] / med["pymavlink_read_s"], 4),
            "runs_s": {k: [round(x, 3) for x in v] for k, v in runs.items()}}


def step_profile(path: Path) -> dict:
    """The detector step alone (reading excluded): gyro steps per second fed sample by
    sample (the live path) and in the compiled batch loop, over the same two minutes."""
    from .mavlink import read_log
    from .monitor import Detector
    from .samples import SampleArrays
    from .vehicle import load_vehicle

    data = read_log(path, load_vehicle(VEHICLE), fast=True)
    a = data.arrays
    k = min(len(a.gyro_t), 24000)
    tk = a.gyro_t[k - 1]
    part = SampleArrays(a.gyro_t[:k], a.gyro[:k], a.servo_t[a.servo_t <= tk], a.servo[a.servo_t <= tk],
                        [e for e in a.events if e.t_s <= tk])
    Detector(data.vehicle)                       # compiled code loaded before timing
    t0 = time.perf_counter()
    Detector(data.vehicle).run(part.iter_samples())
    live = k / (time.perf_counter() - t0)
    t0 = time.perf_counter()
    Detector(data.vehicle).run_arrays(part)
    batch = k / (time.perf_counter() - t0)
    return {"per_sample_steps_per_s": round(live), "batch_steps_per_s": round(batch)}


def run_throughput(minutes: float | list[float] = 10.0, repeats: int = 3, cache_dir: Path | None = None,
                   reboot: bool = True, progress=None) -> dict:
    """The measurement (see the module docstring) as a JSON-ready dict; ``progress(str)`` is told
    what is being built or timed."""
    lengths = [float(m) for m in (minutes if isinstance(minutes, (list, tuple)) else [minutes])]
    if not lengths or not all(m > 0 for m in lengths) or repeats < 1:
        raise ValueError("minutes must be > 0 and repeats >= 1")
    cache = cache_dir or default_cache_dir()
    import compileall
    compileall.compile_dir(str(Path(__file__).resolve().parent), quiet=1)   # as an install leaves it
    logs = {f"{m:g}min": (m, False) for m in lengths}
    if reboot:
        logs[f"{lengths[0]:g}min-reboot"] = (lengths[0], True)
    out = {"logs": {}, "targets": {"process_10min": 0.2, "process_60min": 0.1, "analyze_file": 0.05},
           "machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
                       "cores": os.cpu_count(), "load_avg": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}}
    for name, (m, rb) in logs.items():
        if progress:
            progress(f"{name}: building the log (once) and timing")
        out["logs"][name] = measure(build_log(m, cache, reboot=rb), repeats)
    out["detector_step"] = step_profile(build_log(lengths[0], cache))
    if hasattr(os, "getloadavg"):
        out["machine"]["load_avg_end"] = os.getloadavg()[0]   # a shared machine: the load over the run
    return out


def summary_lines(r: dict) -> list[str]:
    """One line per log: the three timings and the two ratios."""
    lines = []
    for name, x in r["logs"].items():
        lines.append(f"{name:>14}: pymavlink read {x['pymavlink_read_s']:7.2f} s | mavfdi analyze (process) "
                     f"{x['analyze_process_s']:6.2f} s = {x['ratio_process']:.3f}x | analyze_file "
                     f"{x['analyze_file_s']:6.2f} s = {x['ratio_analyze_file']:.3f}x")
    d = r["detector_step"]
    lines.append(f"detector step: {d['per_sample_steps_per_s']:,} steps/s sample by sample, "
                 f"{d['batch_steps_per_s']:,} steps/s in the batch loop")
    return lines
