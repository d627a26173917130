"""``mavfdi analyze`` end to end against a bare pymavlink read of the same logs.

The measurement is :func:`mavfdi.throughput.run_throughput` (also ``mavfdi bench
throughput``): a continuous 10-minute and 60-minute log and a 10-minute log with a
mid-flight reboot, each timed as (a) a bare pymavlink read, (b) ``mavfdi analyze`` as
a fresh process, (c) ``analyze_file`` in-process, side by side; the logs are kept
under ``benchmarks/.cache/``.
Usage: ``python benchmarks/throughput.py [--minutes 10 60] [--repeats 3] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mavfdi.throughput import run_throughput, summary_lines  # noqa: E402


def main(minutes=(10.0, 60.0), repeats: int = 3) -> dict:
    return run_throughput(list(minutes), repeats, cache_dir=HERE / ".cache",
                          progress=lambda s: print(s, file=sys.stderr, flush=True))


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, nargs="+", default=[10.0, 60.0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    r = main(args.minutes, args.repeats)
    print("\n".join(summary_lines(r)))
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
