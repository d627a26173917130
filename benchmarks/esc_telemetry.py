"""ESC telemetry: |f-hat - f| with and without measured rotor speed (vehicle file's thrust_expo
off by 0.1), stall-to-CRITICAL latency, damaged propellers reported unloaded, false alerts.

    PYTHONPATH=$PWD python benchmarks/esc_telemetry.py [--per-cell N] [--jobs J] [--seed S] [--esc-hz HZ]
        [--kinds thrust,stall,prop,healthy]

Prints the section ``mavfdi bench accuracy`` includes as ``esc_telemetry`` (JSON, then Markdown).
"""

import argparse
import json

from mavfdi.bench_esc import esc_markdown, run_esc_telemetry

ap = argparse.ArgumentParser()
ap.add_argument("--per-cell", type=int, default=1)
ap.add_argument("--jobs", type=int, default=2)
ap.add_argument("--seed", type=int, default=0)
ap.add_argument("--esc-hz", type=float, default=10.0, help="ESC telemetry rate (PX4's esc_status: 3-10 Hz)")
ap.add_argument("--kinds", default=None, help="comma-separated: thrust,stall,prop,healthy (default all)")
a = ap.parse_args()
sec = run_esc_telemetry(a.seed, a.per_cell, a.jobs, esc_hz=a.esc_hz,
                        kinds=tuple(a.kinds.split(",")) if a.kinds else None)
print(json.dumps(sec, indent=1))
print(esc_markdown(sec))
