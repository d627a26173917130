"""Fuzz benchmark: seeded mutations of logs through analyze, with figures.

    python benchmarks/fuzz.py                      # defaults below
    python benchmarks/fuzz.py --short 3000 --per-log 20 --seed 7

Three parts:

1. ``--short`` seeded random mutations (1..3 of tests/support/fuzz.py's MUTATIONS each) of
   a short simulated log (4.5 s, 50/25 Hz, motor 2 at 70 % from 3.2 s), plus
   truncation at every record boundary of it;
2. ``--per-log`` seeded mutations of each full log in ``logs/``;
3. a few corrupt records (bad CRC) in each faulted log of ``logs/``: is the
   fault still found (rotor, f within 0.05 of the truth) and are the corrupt
   packets counted as skipped?

Prints: mutations run, outcomes (report / one-line error / crash), crashes,
errors that only wrap an internal exception, wrong-rotor verdicts, faults still
found, corrupt packets skipped.  Exit code 1 if anything crashed.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.analysis import resolve_vehicle  # noqa: E402
from mavfdi.vehicle import load_vehicle  # noqa: E402
from tests.support import fuzz  # noqa: E402


class Tally:
    def __init__(self) -> None:
        self.n = 0
        self.kinds: Counter = Counter()
        self.ops: Counter = Counter()
        self.crashes: list = []
        self.masked: list = []
        self.wrong: list = []
        self.found = 0
        self.t = 0.0

    def add(self, out: fuzz.Outcome, what: str, truth_rotor: int | None, ops=()) -> None:
        self.n += 1
        self.kinds[out.kind] += 1
        self.ops.update(ops)
        if out.kind not in ("report", "error"):
            self.crashes.append((what, out.kind, out.message))
        if out.masked:
            self.masked.append((what, out.message))
        r = out.rotor
        if r is not None and r != truth_rotor:
            self.wrong.append((what, r))
        if r is not None and r == truth_rotor:
            self.found += 1


def _truth(log: Path) -> dict:
    p = log.with_suffix(".truth.json")
    return json.loads(p.read_text()) if p.is_file() else {}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", type=int, default=1500, help="random mutations of the short simulated log")
    ap.add_argument("--per-log", type=int, default=8, help="random mutations of each full log in logs/")
    ap.add_argument("--corrupt", type=int, nargs="*", default=[3, 10, 30], help="corrupt-record counts")
    ap.add_argument("--seed", type=int, default=0, help="first seed")
    ap.add_argument("--logs", type=Path, default=REPO / "logs")
    args = ap.parse_args(argv)
    veh = load_vehicle(None)
    tally = Tally()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        m_path = tmp / "m.tlog"
        short = fuzz.sim_tlog(tmp / "short.tlog", veh, 4.5, gyro_hz=50, servo_hz=25, fault_rotor=2,
                              fault_f=0.7, fault_onset_s=3.2, seed=11).read_bytes()
        for k, cut in fuzz.truncations(short):
            m_path.write_bytes(cut)
            tally.add(fuzz.run_analyze(m_path, veh), f"short cut@{k}", 2, ("truncate_boundary",))
        n_trunc = tally.n
        for seed in range(args.seed, args.seed + args.short):
            m = fuzz.mutate(short, seed)
            m_path.write_bytes(m.data)
            tally.add(fuzz.run_analyze(m_path, veh), f"short seed {seed} {m.ops}", 2, m.ops)
        t_short = time.perf_counter() - t_start

        logs = sorted(args.logs.glob("*.tlog")) if args.logs.is_dir() else []
        for log in logs:
            data = log.read_bytes()
            v, _ = resolve_vehicle(log, None)
            truth = _truth(log).get("rotor")
            for seed in range(args.seed, args.seed + args.per_log):
                m = fuzz.mutate(data, 100_000 + seed)
                m_path.write_bytes(m.data)
                tally.add(fuzz.run_analyze(m_path, v), f"{log.name} seed {seed} {m.ops}", truth, m.ops)

        corrupt_rows = []
        for log in logs:
            tr = _truth(log)
            if tr.get("rotor") is None:
                continue
            v, _ = resolve_vehicle(log, None)
            clean = fuzz.run_analyze(log, v)
            if clean.rotor != tr["rotor"]:  # e.g. default-rates: too slow to judge even when clean
                print(f"  (corrupt-record check skips {log.name}: the clean log gives no verdict on motor {tr['rotor']})")
                continue
            for i, n_bad in enumerate(args.corrupt):
                bad, _ = fuzz.corrupt_records(log.read_bytes(), n_bad, np.random.default_rng(i))
                m_path.write_bytes(bad)
                out = fuzz.run_analyze(m_path, v)
                res = out.result or {}
                verd = res.get("verdict") or {}
                ok = verd.get("rotor") == tr["rotor"] and verd.get("f") is not None and abs(verd["f"] - tr["f"]) < 0.05
                skipped = (res.get("skipped") or {}).get("bad_crc", 0)
                corrupt_rows.append((log.name, n_bad, verd.get("rotor"), verd.get("f"), ok, skipped))
    elapsed = time.perf_counter() - t_start

    print(f"fuzz benchmark: {tally.n} mutations in {elapsed:.1f} s "
          f"({n_trunc} truncations at every record boundary + {args.short} random on the short log "
          f"in {t_short:.1f} s; {args.per_log} on each of {len(logs)} logs in logs/)")
    print(f"  outcomes: {dict(tally.kinds)}")
    print(f"  mutation ops applied: {dict(sorted(tally.ops.items()))}")
    print(f"  crashes (uncaught exceptions, bad reports or multi-line errors): {len(tally.crashes)}")
    for c in tally.crashes[:10]:
        print(f"    {c}")
    print(f"  one-line errors that wrap an internal exception (log lost to a bug): {len(tally.masked)}")
    for c in tally.masked[:10]:
        print(f"    {c}")
    print(f"  verdicts naming the true rotor despite the damage: {tally.found}")
    print(f"  verdicts naming a wrong rotor: {len(tally.wrong)}")
    for c in tally.wrong[:10]:
        print(f"    {c}")
    if corrupt_rows:
        found = sum(r[4] for r in corrupt_rows)
        counted = sum(r[1] == r[5] for r in corrupt_rows)
        print(f"  a few corrupt records: fault still found (rotor, |f - truth| < 0.05) in {found}/{len(corrupt_rows)}, "
              f"corrupt packets skipped and counted exactly in {counted}/{len(corrupt_rows)}")
        for name, n_bad, rotor, f, ok, sk in corrupt_rows:
            print(f"    {name}: {n_bad} corrupt -> motor {rotor} f={f} {'ok' if ok else 'MISSED'}, bad_crc skipped {sk}")
    return 1 if tally.crashes else 0


if __name__ == "__main__":
    raise SystemExit(main())
