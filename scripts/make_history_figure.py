#!/usr/bin/env python3
"""Regenerate docs/figures/motor-history.png: a motor-health history drawn by the real CLI.

One simulated quad (real-like variability, its own rotors: ``--vehicle-seed 11``), dataflash
rates (IMU 25 Hz, RCOU 10 Hz), 240 s flights, the battery placed anew each flight (a CG
offset drawn per flight, 4 mm sd): six healthy flights calibrate it, then the history is
ten healthy flights, three with motor 1 at f = 0.9 from take-off and three at f = 0.85.

    mavfdi simulate --out DIR/flightNN.bin ...       (x 20)
    mavfdi calibrate DIR/cal/*.bin --out DIR/cal.toml
    mavfdi analyze DIR/history --vehicle DIR/cal.toml --history DIR/history.json \\
        --plot docs/figures/motor-history.png

    python scripts/make_history_figure.py --force
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / "docs" / "figures"


def mavfdi(*args: str) -> str:
    r = subprocess.run([sys.executable, "-m", "mavfdi", *args], cwd=REPO, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"mavfdi {' '.join(args)}: {r.stderr.strip()}")
    return r.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--force", action="store_true", help="overwrite the existing figure")
    a = ap.parse_args(argv)
    rng = np.random.default_rng(2024)
    plan = [("cal", None)] * 6 + [("history", None)] * 10 + [("history", 0.9)] * 3 + [("history", 0.85)] * 3
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "cal").mkdir()
        (d / "history").mkdir()
        for k, (where, f) in enumerate(plan, start=1):
            cg = rng.normal(0.0, 0.004, 2)
            fault = ["--fault", f"1:{f}@0"] if f is not None else []
            mavfdi("simulate", "--out", str(d / where / f"flight{k:02d}.bin"), "--vehicle", "quad-x-450",
                   "--variability", "real-like", "--vehicle-seed", "11", "--seed", str(300 + k),
                   "--manoeuvre", "moderate", "--dataflash-rates", "--duration", "240",
                   "--cg-offset", f"{cg[0]:.4f},{cg[1]:.4f},0", "--no-vehicle-file", *fault)
        cal = d / "cal.toml"
        print(mavfdi("calibrate", *sorted(str(p) for p in (d / "cal").glob("*.bin")), "--out", str(cal),
                     "--vehicle", "quad-x-450"))
        force = ["--force"] if a.force else []
        print(mavfdi("analyze", str(d / "history"), "--vehicle", str(cal), "--history",
                     str(d / "history.json"), "--plot", str(OUT / "motor-history.png"), *force))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
