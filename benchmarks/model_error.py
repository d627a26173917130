"""Where bench's f-hat error comes from: the vehicle file, the unmodelled thrust drift, or the method.

    python benchmarks/model_error.py                              # the 43 seeds the README quotes (~3 min)
    python benchmarks/model_error.py --seeds 62-69 --json out.json --markdown out.md

``bench accuracy``'s ``f_err_p95`` pools |f-hat - f| over every step from onset + 1 s of the
faulty flights with f <= 0.8 (:func:`mavfdi.bench.flight_metrics`).  Two things the
simulator does on purpose make that error, besides the method itself:

* **a mismatched vehicle file** (30 % of flights, :func:`mavfdi.sim.plant.true_params`:
  kT +-8 %, kQ +-15 %, thrust expo +-0.1, motor lag x 0.7-1.5).  The detector sizes a
  loss against the file's thrust curve; where the true curve bends differently, a rotor
  driven far from hover (to make up for its loss) is sized wrong.
* **battery sag without a voltage reading** (30 % of flights: a common thrust loss of
  5-15 % building up linearly over the flight, :class:`mavfdi.sim.plant.SimConfig`
  ``battery_sag``).  The detector learns it as trim before onset, but after onset it
  keeps growing, and a common scale error, times the large differential commands after
  a loss, reads as part of the loss.

Each faulty flight (f <= 0.8) of each seed's evaluation set is run four ways, the same
detector (``Tuning()``, adaptive observer) each time:

* ``bench``: as ``bench accuracy`` runs it;
* ``true file``: the detector gets the file the plant really flies
  (:func:`mavfdi.sim.plant.true_vehicle`); the flight is the same;
* ``no sag``: the same flight simulated without the battery sag (same seed, same gusts);
* ``true file, no sag``: both.

The last is what is left of the method's own error (gusts, noise, the CG offset's trim,
the sample-and-hold of the commands).  Per seed: the pooled p95 of each way, and, for
the ``bench`` way, the p95 over the flights with a matching file and no sag against the
others.  The last lines count the seeds at or under the target (p95 <= 0.03).
About 4 s a seed on 2 cores.  The default seeds are the design seeds (0, 1, 3, 5, 24, 25,
29-34, 37; 71-76, where ``z_slow_threshold`` was chosen after this was measured) and 50-69 and
77-80, used for no choice: the 43 that ``benchmarks/results/model-error.md``
and the README quote.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.bench import DETECT_F_MAX, _map, flight_metrics, make_scenarios, simulate  # noqa: E402
from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.sim.plant import SimConfig, true_vehicle  # noqa: E402
from mavfdi.tuning import Tuning  # noqa: E402

from _report import emit  # noqa: E402  (benchmarks/, the script's own folder)

DEFAULT_SEEDS = "0,1,3,5,24,25,29-34,37,50-69,71-80"
WAYS = ("bench", "true file", "no sag", "true file, no sag")
BAR = 0.03


def _f_err(sc, exact_file: bool) -> np.ndarray:
    veh, arrays = simulate(sc)
    if exact_file:
        # bench.simulate's SimConfig carries mismatch and seed, all true_params reads
        veh = true_vehicle(veh, SimConfig(mismatch=sc.mismatch, seed=sc.seed))
    return flight_metrics(sc, Detector(veh, Tuning()).run_arrays(arrays).history.arrays())["f_err"]


def run_flight(sc):
    no_sag = replace(sc, battery_sag=0.0)
    return sc, {"bench": _f_err(sc, False), "true file": _f_err(sc, True),
                "no sag": _f_err(no_sag, False), "true file, no sag": _f_err(no_sag, True)}


def _p95(parts: list[np.ndarray]) -> float | None:
    return round(float(np.percentile(np.concatenate(parts), 95)), 4) if parts else None


def seed_row(seed: int, jobs: int) -> dict:
    scs = [s for s in make_scenarios(seed) if s.rotor is not None and s.f <= DETECT_F_MAX]
    res = _map(run_flight, scs, jobs)
    exact = [e["bench"] for s, e in res if not s.mismatch and s.battery_sag == 0.0]
    other = [e["bench"] for s, e in res if s.mismatch or s.battery_sag > 0.0]
    return {"seed": seed, "flights": len(res),
            "flights_mismatched": sum(s.mismatch for s, _ in res),
            "flights_sag": sum(s.battery_sag > 0.0 for s, _ in res),
            "p95": {w: _p95([e[w] for _, e in res]) for w in WAYS},
            "bench_p95_exact_flights": _p95(exact), "bench_p95_other_flights": _p95(other)}


def summary(rows: list[dict]) -> dict:
    out = {}
    for w in WAYS:
        v = [r["p95"][w] for r in rows]
        out[w] = {"seeds_at_or_under_bar": sum(x <= BAR for x in v), "median": round(float(np.median(v)), 4),
                  "max": max(v), "worst_seed": rows[int(np.argmax(v))]["seed"]}
    return out


def parse_seeds(text: str) -> list[int]:
    """'62-69' or '0,1,3-5' -> a list of seeds."""
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            out += list(range(int(lo), int(hi) + 1)) if hi else [int(lo)]
        except ValueError:
            raise SystemExit(f"model_error: bad --seeds {text!r} (e.g. 62-69 or 0,1,3-5)") from None
    return out


def markdown(rep: dict) -> str:
    out = ["p95 of |f̂ − f| (bench's definition: faulty flights, f ≤ 0.8, per step from onset + 1 s) "
           "with the file bench gives, the file the plant really flies, and without the battery sag.", "",
           "| seed | " + " | ".join(WAYS) + " | bench: exact flights / others | flights (mismatched, sag) |",
           "|---|" + "---|" * (len(WAYS) + 2)]
    for r in rep["rows"]:
        out.append(f"| {r['seed']} | " + " | ".join(f"{r['p95'][w]:.4f}" for w in WAYS)
                   + f" | {r['bench_p95_exact_flights']:.4f} / {r['bench_p95_other_flights']:.4f} "
                   f"| {r['flights']} ({r['flights_mismatched']}, {r['flights_sag']}) |")
    out.append("")
    n = len(rep["rows"])
    for w, s in rep["summary"].items():
        out.append(f"* {w}: p95 <= {BAR} on {s['seeds_at_or_under_bar']} of {n} seeds; "
                   f"median {s['median']:.4f}, worst {s['max']:.4f} (seed {s['worst_seed']}).")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default=DEFAULT_SEEDS, help=f"bench seeds, e.g. 62-69 or 0,1,3-5 (default {DEFAULT_SEEDS})")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path)
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds)
    t0 = time.monotonic()
    rows = []
    for i, seed in enumerate(seeds):
        rows.append(seed_row(seed, a.jobs))
        print(f"seed {seed} ({i + 1}/{len(seeds)}), {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    rep = {"seeds": seeds, "bar": BAR, "rows": rows, "summary": summary(rows),
           "wall_s": round(time.monotonic() - t0, 1)}
    emit(rep, markdown(rep), a.json, a.markdown)


if __name__ == "__main__":
    main()
