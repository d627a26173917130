"""Regenerate the noise-delay curves of every observer (issue 14).

    python benchmarks/curves.py              # evaluation set (seed 0, full), ~2 min on 2 cores
    python benchmarks/curves.py --design     # the design flights the default tuning was chosen on
    python benchmarks/curves.py --quick      # the quick evaluation set

Prints the tables and writes ``benchmarks/results/curves-{full,quick,design}.{json,md}`` and
``docs/figures/curves-{full,quick,design}.png`` (overwriting) through ``mavfdi bench curves``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mavfdi.cli import main

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
FIGURES = ROOT / "docs" / "figures"

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the quick evaluation set")
    ap.add_argument("--design", action="store_true", help="the design flights, not the evaluation set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    kind = "design" if a.design else ("quick" if a.quick else "full")
    args = ["bench", "curves", "--jobs", str(a.jobs), "--seed", str(a.seed), "--force",
            "--json", str(RESULTS / f"curves-{kind}.json"), "--markdown", str(RESULTS / f"curves-{kind}.md"),
            "--plot", str(FIGURES / f"curves-{kind}.png")]
    if a.quick:
        args.insert(2, "--quick")
    if a.design:
        args.insert(2, "--design")
    try:
        main(args)
    except SystemExit as exc:
        if exc.code:
            raise
