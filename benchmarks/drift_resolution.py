"""What the detector resolves on vehicles whose trim wanders: the smallest abrupt loss it
names, and how fast, at each gyro/servo rate pair.

    python benchmarks/drift_resolution.py                 # seeds 9 and 10, f 0.7-0.9
    python benchmarks/drift_resolution.py --seeds 11 12 --f 0.8 0.85

The simulator's real-like variability (:mod:`mavfdi.bench_reallike`), quad and hexa, one
abrupt loss per rotor, frame, rate pair and f for each seed, onset in 20-60 s.  Prints per
rate pair and f: how many flights the first CRITICAL names the true rotor, and the median
and 90th percentile of its delay.  About a minute per seed on 2 cores.
"""

from __future__ import annotations

import argparse

import numpy as np

from mavfdi import bench_reallike as rl
from mavfdi.bench import RATE_PAIRS, _map


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[9, 10])
    ap.add_argument("--f", type=float, nargs="+", default=[0.7, 0.75, 0.8, 0.85, 0.9])
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    rl.RL_F_VALUES = tuple(a.f)
    scs = [s for seed in a.seeds for s in rl.make_real_like_scenarios(seed, 0, 1)]
    pairs = _map(rl.run_real_like_scenario, scs, a.jobs, None)
    print(f"real-like variability, seeds {a.seeds}: first CRITICAL on the true rotor, delay median / p90")
    print(f"{'f':>5} " + " ".join(f"{g:g}/{s:g} Hz".rjust(26) for g, s in RATE_PAIRS))
    for f in a.f:
        cells = []
        for g, s in RATE_PAIRS:
            sel = [m for sc, m in pairs if (sc.gyro_hz, sc.servo_hz) == (g, s) and sc.f == f]
            d = [m["critical_delay_s"] for m in sel if m["exact"]]
            rate = np.mean([m["exact"] for m in sel]) if sel else float("nan")
            cell = f"{100 * rate:5.1f} % of {len(sel)}"
            if d:
                cell += f", {np.median(d):.2f} / {np.percentile(d, 90):.2f} s"
            cells.append(cell.rjust(26))
        print(f"{f:5.2f} " + " ".join(cells))


if __name__ == "__main__":
    main()
