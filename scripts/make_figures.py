#!/usr/bin/env python3
"""Regenerate docs/figures/: the analysis figure of every shipped log and the 12 paper figures.

Runs the real command line, exactly as a user would:

    mavfdi analyze logs/X.tlog --plot docs/figures/analyze-X.png
    mavfdi paper --out docs/figures/paper

so the figures in the docs are what the tool writes.  ``--force`` replaces
existing figures (without it, an existing figure stops the run, as the CLI does).

    python scripts/make_figures.py --force
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "figures"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="overwrite existing figures")
    args = ap.parse_args(argv)
    force = ["--force"] if args.force else []
    OUT.mkdir(parents=True, exist_ok=True)
    mavfdi = [sys.executable, "-m", "mavfdi"]
    for log in sorted((REPO / "logs").glob("*.tlog")):
        subprocess.run([*mavfdi, "analyze", str(log), "--plot", str(OUT / f"analyze-{log.stem}.png"), *force],
                       check=True, stdout=subprocess.DEVNULL)
    (OUT / "paper").mkdir(exist_ok=True)
    subprocess.run([*mavfdi, "paper", "--out", str(OUT / "paper"), *force], check=True, stdout=subprocess.DEVNULL)
    for p in sorted(OUT.rglob("*.png")):
        print(f"{p.relative_to(REPO)}  {p.stat().st_size / 1000:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
