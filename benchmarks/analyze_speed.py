"""``mavfdi analyze`` end to end against a bare pymavlink read of the same log.

    python benchmarks/analyze_speed.py                 # 10-min, 60-min and reboot logs, 3 repeats
    python benchmarks/analyze_speed.py --no-60 --repeats 5

Logs (built once, cached under ``benchmarks/.cache/``): the simulator's
default streams (HIGHRES_IMU 200 Hz, SERVO_OUTPUT_RAW 50 Hz, ATTITUDE 25 Hz,
HEARTBEAT and SYS_STATUS 1 Hz), a moderate manoeuvre flight with a fault at
70 % of its length:

* ``10min``: 10 minutes, continuous;
* ``60min``: 60 minutes, continuous;
* ``reboot``: two 5-minute flights in one file, the second after a reboot
  (its boot clock starts again from 0 while the tlog time goes on).

For each log, side by side in one run, ``--repeats`` times (medians):

(a) the bare pymavlink read: ``mavutil.mavlink_connection`` + ``recv_match``
    of the messages mavfdi uses until None, timed in-process;
(b) ``mavfdi analyze LOG --json OUT`` as a fresh process, wall clock,
    start-up (imports, loading the compiled detector) included;
(c) ``mavfdi.analysis.analyze_file(LOG)`` in-process, after one warm-up call.

Targets (issue 9): (b)/(a) <= 0.2 on 10 minutes (goal 0.1), <= 0.1 on 60
minutes; (c)/(a) <= 0.05.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
sys.path.insert(0, str(REPO))

TYPES = ["HIGHRES_IMU", "SERVO_OUTPUT_RAW", "ATTITUDE", "HEARTBEAT", "PARAM_VALUE"]


def _fly(minutes: float, seed: int, path: Path) -> None:
    from mavfdi.sim.emitter import EmitterConfig, run_to_tlog
    from mavfdi.sim.plant import Plant, SimConfig
    from mavfdi.vehicle import load_vehicle
    plant = Plant(load_vehicle("quad-x-450"), SimConfig(manoeuvre="moderate", fault_rotor=2, fault_f=0.6,
                                                       fault_onset_s=minutes * 60 * 0.7, seed=seed))
    run_to_tlog(plant, EmitterConfig(seed=seed), minutes * 60.0, path)


def build_logs(with_60: bool) -> dict[str, Path]:
    from mavfdi.mavlink import tlog_records, TlogWriter
    cache = HERE / ".cache"
    cache.mkdir(exist_ok=True)
    logs = {"10min": cache / "speed-10min.tlog", "reboot": cache / "speed-reboot.tlog"}
    if with_60:
        logs["60min"] = cache / "speed-60min.tlog"
    for name, path in logs.items():
        if path.exists():
            continue
        print(f"building {path.name} (once) ...", file=sys.stderr, flush=True)
        tmp = path.with_suffix(".tmp")
        if name == "reboot":
            a, b = cache / "reboot-a.tmp", cache / "reboot-b.tmp"
            _fly(5.0, 21, a)
            _fly(5.0, 22, b)
            da, db = a.read_bytes(), b.read_bytes()
            ra, rb = tlog_records(da), tlog_records(db)
            shift = ra[-1].t_us - rb[0].t_us + 2_000_000        # the second flight 2 s after the first ends
            with TlogWriter(tmp) as w:
                for r in ra:
                    w.write(r.t_us / 1e6, da[r.packet_start:r.end])
                for r in rb:
                    w.write((r.t_us + shift) / 1e6, db[r.packet_start:r.end])
            a.unlink()
            b.unlink()
        else:
            _fly(float(name.removesuffix("min")), 11, tmp)
        os.replace(tmp, path)
    return logs


def pymavlink_read(path: Path) -> float:
    from pymavlink import mavutil
    t0 = time.perf_counter()
    m = mavutil.mavlink_connection(str(path))
    while m.recv_match(type=TYPES) is not None:
        pass
    m.close()
    return time.perf_counter() - t0


def analyze_process(path: Path) -> float:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        p = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", str(path), "--json", str(Path(d) / "r.json")],
                           capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if p.returncode != 0:
            raise SystemExit(f"mavfdi analyze failed: {p.stderr.strip()}")
    return dt


def analyze_inprocess(path: Path) -> float:
    from mavfdi.analysis import analyze_file
    t0 = time.perf_counter()
    analyze_file(path)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-60", action="store_true", help="skip the 60-minute log")
    ap.add_argument("--json", help="also write the figures here")
    args = ap.parse_args()
    logs = build_logs(not args.no_60)
    from mavfdi.analysis import analyze_file
    out = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
                       "cores": os.cpu_count()}, "repeats": args.repeats, "logs": {}}
    for name, path in logs.items():
        analyze_file(path)                       # warm: compiled code loaded, file in the page cache
        analyze_process(path)
        runs = {"pymavlink_read_s": [], "analyze_process_s": [], "analyze_file_s": []}
        for _ in range(args.repeats):           # interleaved, so load changes hit all three alike
            runs["pymavlink_read_s"].append(pymavlink_read(path))
            runs["analyze_process_s"].append(analyze_process(path))
            runs["analyze_file_s"].append(analyze_inprocess(path))
        med = {k: statistics.median(v) for k, v in runs.items()}
        res = {**{k: round(v, 3) for k, v in med.items()},
               "ratio_process": round(med["analyze_process_s"] / med["pymavlink_read_s"], 4),
               "ratio_in_process": round(med["analyze_file_s"] / med["pymavlink_read_s"], 4),
               "bytes": path.stat().st_size, "runs": {k: [round(x, 3) for x in v] for k, v in runs.items()}}
        out["logs"][name] = res
        print(f"{name:>7}: pymavlink read {med['pymavlink_read_s']:7.2f} s | mavfdi analyze (process) "
              f"{med['analyze_process_s']:6.2f} s = {res['ratio_process']:.3f}x | analyze_file "
              f"{med['analyze_file_s']:6.2f} s = {res['ratio_in_process']:.3f}x", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
