"""Throughput of ``mavfdi analyze`` against a plain pymavlink read of the same log (issue 5, part 3).

The measurement is :func:`mavfdi.throughput.run_throughput` (also ``mavfdi bench
throughput``); this script keeps the synthetic log under ``benchmarks/.cache/``
and prints / writes the JSON.  The target ratio is <= 0.1.
Usage: ``python benchmarks/throughput.py [--minutes 10] [--repeats 5] [--json FILE]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mavfdi.throughput import run_throughput  # noqa: E402


def main(minutes: float = 10.0, repeats: int = 5) -> dict:
    r = run_throughput(minutes, repeats, cache_dir=HERE / ".cache")
    r["log"]["path"] = str(Path(r["log"]["path"]).relative_to(HERE.parent))
    return r


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="also write the result here")
    args = ap.parse_args()
    r = main(args.minutes, args.repeats)
    print(json.dumps(r, indent=2))
    print(f"ratio analyze_file / pymavlink read = {r['ratio_analyze_file']:.3f}; "
          f"with the fast path = {r['ratio_with_fastpath']:.3f} (target <= 0.1)")
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2) + "\n")
