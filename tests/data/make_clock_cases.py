"""Write the clock cases in tests/data/clock/: small logs with reboots and clock trouble, and what
``read_log`` makes of them (``*.expected.json``).

    python tests/data/make_clock_cases.py            # rewrite logs and expected outputs
    python tests/data/make_clock_cases.py --check    # exit 1 if the outputs differ from the files

The expected outputs in the repository were computed by the per-record
assembler (every record through the live clock, one at a time) before the
array assembler replaced it; ``tests/test_mavlink_clock.py`` checks that
``read_log`` still gives exactly them.  Rewrite them only for a deliberate
change of the clock's rules.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO))

from tests.support.clock_cases import DIR, cases, summary, write_cases  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the files instead of writing")
    a = ap.parse_args(argv)
    if a.check:
        bad = [p.name for p in cases() if summary(p) != json.loads((DIR / f"{p.stem}.expected.json").read_text())]
        print("differ: " + ", ".join(bad) if bad else "all clock cases as expected")
        return 1 if bad else 0
    for p in write_cases():
        (DIR / f"{p.stem}.expected.json").write_text(json.dumps(summary(p)) + "\n")
        print(f"wrote {p.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
