"""Regenerate the committed accuracy results and the README table.

    python benchmarks/regen_table.py            # quick + full (1 h fault-free), ~ minutes on 2 cores
    python benchmarks/regen_table.py --quick    # quick only

Writes ``benchmarks/results/accuracy-{quick,full}.{json,md}`` (overwriting) through
``mavfdi bench accuracy``; the README's table is ``accuracy-full.md`` (or the quick one).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mavfdi.cli import main

RESULTS = Path(__file__).resolve().parent / "results"


def run(kind: str, jobs: int) -> None:
    args = ["bench", "accuracy", "--jobs", str(jobs), "--force",
            "--json", str(RESULTS / f"accuracy-{kind}.json"), "--markdown", str(RESULTS / f"accuracy-{kind}.md")]
    if kind != "full":
        args.insert(2, f"--{kind}")
    try:
        main(args)
    except SystemExit as exc:
        if exc.code:
            raise


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the quick run")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args()
    RESULTS.mkdir(exist_ok=True)
    run("quick", a.jobs)
    if not a.quick:
        run("full", a.jobs)
