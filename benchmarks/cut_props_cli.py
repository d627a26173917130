"""Propellers cut before take-off, found through the real CLI: calibrate from six healthy
dataflash logs, then `mavfdi analyze LOG --vehicle CAL.toml --json` on each flight.

    python benchmarks/cut_props_cli.py                       # vehicles 240-242
    python benchmarks/cut_props_cli.py --vehicles 250 251 --duration 240

Each vehicle is one simulated quad X with its own rotors (``--vehicle-seed``), the real-like
variability and the battery moved anew each flight (``--cg-sd``), logged at ArduCopter's
default dataflash rates (IMU 25 Hz, RCOU 10 Hz), no vehicle file (as users start).  Six
healthy flights (three hovers, three in the moderate manoeuvre) are the calibration; then six
flights each with motor 1 at f = 0.72, 0.85, 0.95 and 0.98 from take-off, alternating hover
and moderate (about a 25, 20, 10 and 5 mm cut of a real 10-inch propeller, read from a real
quad's throttle shares through ArduCopter's default thrust curve).  Counted from each
analysis's ``motors``: motor 1 "weak", any other motor "weak" or "strong" (a wrong motor),
and the calibration's own flights flagged.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CUTS = (("25 mm", 0.72), ("20 mm", 0.85), ("10 mm", 0.95), ("5 mm", 0.98))


def mavfdi(*args: str) -> None:
    r = subprocess.run([sys.executable, "-m", "mavfdi", *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"mavfdi {' '.join(args[:2])}: {r.stderr.strip() or r.stdout[-500:]}")


def flagged(js_path: Path) -> list[tuple[int, str]]:
    js = json.loads(js_path.read_text())
    return [(m["motor"], m["finding"]) for m in js["motors"] if m["finding"] in ("weak", "strong")]


def run_vehicle(vseed: int, duration: float, cg_sd: float, d: Path) -> dict:
    rng = np.random.default_rng([vseed, 41])

    def sim(path: Path, seed: int, manoeuvre: str, fault: str | None = None) -> None:
        cg = rng.normal(0.0, cg_sd, 2)
        mavfdi("simulate", "--out", str(path), "--vehicle", "quad-x-450", "--variability", "real-like",
               "--vehicle-seed", str(vseed), "--seed", str(seed), "--manoeuvre", manoeuvre, "--dataflash-rates",
               "--duration", f"{duration:g}", "--cg-offset", f"{cg[0]:.4f},{cg[1]:.4f},0", "--no-vehicle-file",
               *(["--fault", fault] if fault else []))

    good = []
    for k in range(6):
        p = d / f"v{vseed}-good{k}.bin"
        sim(p, 1000 * vseed + k, "hover" if k < 3 else "moderate")
        good.append(p)
    cal = d / f"v{vseed}-cal.toml"
    mavfdi("calibrate", *map(str, good), "--out", str(cal))
    out = {"vehicle": vseed, "good_flagged": 0}
    for p in good:
        js = p.with_suffix(".json")
        mavfdi("analyze", str(p), "--vehicle", str(cal), "--json", str(js))
        out["good_flagged"] += bool(flagged(js))
    k = 100
    for name, f in CUTS:
        row = {"n": 0, "motor1_weak": 0, "wrong": 0}
        for j in range(6):
            p = d / f"v{vseed}-{name.replace(' ', '')}-{j}.bin"
            sim(p, 1000 * vseed + k, "hover" if j % 2 == 0 else "moderate", f"1:{f}@0")
            k += 1
            js = p.with_suffix(".json")
            mavfdi("analyze", str(p), "--vehicle", str(cal), "--json", str(js))
            fl = flagged(js)
            row["n"] += 1
            row["motor1_weak"] += (1, "weak") in fl
            row["wrong"] += any(m != 1 for m, _ in fl)
        out[name] = row
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, nargs="+", default=[240, 241, 242])
    ap.add_argument("--duration", type=float, default=100.0, help="flight length, s")
    ap.add_argument("--cg-sd", type=float, default=0.004, help="per-flight CG offset, 1 sigma in x and y, m")
    ap.add_argument("--json", help="write the counts here")
    a = ap.parse_args()
    t0 = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for vs in a.vehicles:
            r = run_vehicle(vs, a.duration, a.cg_sd, Path(tmp))
            rows.append(r)
            cells = ", ".join(f"{name} {r[name]['motor1_weak']}/{r[name]['n']} (wrong {r[name]['wrong']})"
                              for name, _ in CUTS)
            print(f"vehicle {vs}: good flights flagged {r['good_flagged']}/6; motor 1 weak: {cells}", flush=True)
    print(f"{len(a.vehicles)} vehicles, {a.duration:g} s flights, CG sd {1000 * a.cg_sd:g} mm, "
          f"{time.perf_counter() - t0:.0f} s on {os.cpu_count()} cores")
    for name, _ in CUTS:
        hit = sum(r[name]["motor1_weak"] for r in rows)
        n = sum(r[name]["n"] for r in rows)
        wrong = sum(r[name]["wrong"] for r in rows)
        print(f"  {name}: motor 1 weak in {hit} of {n}, a wrong motor in {wrong}")
    print(f"  good flights flagged: {sum(r['good_flagged'] for r in rows)} of {6 * len(rows)}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"duration_s": a.duration, "cg_sd_m": a.cg_sd, "vehicles": rows}, fh, indent=1)


if __name__ == "__main__":
    main()
