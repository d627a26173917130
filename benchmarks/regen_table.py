"""Regenerate the committed accuracy results, the README's table and docs/accuracy.md's figures.

    python benchmarks/regen_table.py                # measure quick + full (~3 min on 2 cores), then the table
    python benchmarks/regen_table.py --quick        # measure the quick set only, then the table
    python benchmarks/regen_table.py --table-only   # measure nothing: the table from the committed results
    python benchmarks/regen_table.py --check        # exit 1 if the README's table is not the committed results'

Measuring writes ``benchmarks/results/accuracy-{quick,full}.{json,md}`` (overwriting) through
``mavfdi bench accuracy`` (seed 0).  The README's table is rendered from ``accuracy-full.json``
and written between its two marker lines ``TABLE_START`` and ``TABLE_END``; docs/accuracy.md
gets ``accuracy-full.md`` as it is between its own ``DOC_START`` and ``DOC_END``.  Nothing else
in either file changes.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
README = REPO / "README.md"
DOC = REPO / "docs" / "accuracy.md"
SOURCE = RESULTS / "accuracy-full.json"
SOURCE_MD = RESULTS / "accuracy-full.md"
TABLE_START = "<!-- accuracy-table:start (written by benchmarks/regen_table.py) -->"
TABLE_END = "<!-- accuracy-table:end -->"
DOC_START = "<!-- accuracy-full:start (benchmarks/results/accuracy-full.md, written by benchmarks/regen_table.py) -->"
DOC_END = "<!-- accuracy-full:end -->"
RATES = ("200/50", "50/25", "25/10")


def run(kind: str, jobs: int) -> None:
    sys.path.insert(0, str(REPO))
    from mavfdi.cli import main
    args = ["bench", "accuracy", "--jobs", str(jobs), "--force",
            "--json", str(RESULTS / f"accuracy-{kind}.json"), "--markdown", str(RESULTS / f"accuracy-{kind}.md")]
    if kind != "full":
        args.insert(2, f"--{kind}")
    try:
        main(args)
    except SystemExit as exc:
        if exc.code:
            raise


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def _s(x: float | None) -> str:
    return "—" if x is None else f"{x:.3f}"


def render(report: dict) -> str:
    """The README's table (and the two lines under it) from a ``bench accuracy`` report."""
    cfg = report["config"]
    ad = report["methods"]["adaptive-stw"]
    per_rate = " · ".join(_s(ad["per_rate"][r]["delay_median_s"]) for r in RATES)
    rows = ["| case | flights | detected | right rotor | median delay (s) | p95 abs(f̂ − f) | false alarms, fault-free |",
            "|---|---|---|---|---|---|---|",
            f"| quad, partial loss f ≤ 0.8 | {ad['n_core']} | {_pct(ad['detection_rate'])} "
            f"| {_pct(ad['isolation_rate'])} | {per_rate} | {ad['f_err_p95']:.3f} "
            f"| {ad['false_alarms_fault_free']} in {ad['fault_free_hours']:g} h |"]
    small = [ad["per_f"][f] for f in ("0.8", "0.9")]
    rows.append("| quad, f = 0.8 · 0.9 only | " + " | ".join(
        " · ".join(fmt(b) for b in small) for fmt in (
            lambda b: str(b["n"]), lambda b: _pct(b["detection_rate"]), lambda b: _pct(b["isolation_rate"]),
            lambda b: _s(b["delay_median_s"]))) + " | | |")
    fr = report.get("frame_faults")
    if fr:
        rows.append(f"| hexa and octa, partial loss f ≤ 0.8 | {fr['n']} | {_pct(fr['detection_rate'])} "
                    f"| {_pct(fr['isolation_rate'])} | {_s(fr['delay_median_s'])} | {fr['f_err_p95']:.3f} "
                    f"| {fr['false_alarms_fault_free']} in {fr['fault_free_hours']:g} h |")
    cf = report.get("command_faults")
    if cf:
        t = cf["total_losses_and_removals"]
        rows.append(f"| total loss or output removed (4 frames) | {t['n']} | {_pct(t['detection_rate'])} "
                    f"| {_pct(t['isolation_rate'])} | {_s(t['delay_median_s'])} | "
                    f"| {cf['false_alarms_fault_free']} in {cf['fault_free_hours']:g} h |")
        for kind, label in (("output_stuck", "output stuck at 1000/2000 µs"), ("output_frozen", "output frozen")):
            k = cf["kinds"][kind]
            rows.append(f"| {label} | {k['n']} | {_pct(k['detection_rate'])} | {_pct(k['isolation_rate'])} "
                        f"| {_s(k['delay_median_s'])} | | |")
    rl = report.get("real_like")
    if rl:
        for r in RATES:
            cells = [b for f, b in sorted(rl["losses"][r].items(), key=lambda kv: float(kv[0]))]
            n = sum(b["flights"] for b in cells)
            det = sum(b["detected"] * b["flights"] for b in cells) / n
            exact = sum(b["exact_in_window"] * b["flights"] for b in cells) / n
            meds = [b["delay_median_s"] for b in cells if b["delay_median_s"] is not None]
            h = rl["healthy"][r]
            f_max = max(float(f) for f in rl["losses"][r])
            rows.append(f"| wandering trim, {r} Hz, f ≤ {f_max:g} | {n} | {_pct(det)} | {_pct(exact)} "
                        f"| {min(meds):.2f}–{max(meds):.2f} (per f) | "
                        f"| {h['false_criticals']} in {h['hours']:g} h |")
    v = report.get("verdict", {})
    lin, fix = report["methods"].get("linear-eso"), report["methods"].get("fixed-stw")
    lines = [*rows, ""]
    lines.append(f"Simulated flights of `mavfdi bench accuracy` seed {cfg['seed']} (a design seed: see "
                 f"[docs/accuracy.md](docs/accuracy.md#design-seeds-and-held-out-seeds)). The first row's "
                 f"delays are at 200/50 · 50/25 · 25/10 Hz gyro/servo, the other rows' over all three; the wandering-trim rows are a quad and a "
                 f"hexa whose trim drifts as a real one's does, \"right rotor\" there meaning the first "
                 f"CRITICAL names it within 1 s (1.5 s at 25/10 Hz) with none before.")
    if lin and fix:
        lines += ["", f"The same quad flights through two other observers, each at its fastest setting with the same "
                      f"healthy noise: linear ESO median {_s(lin['delay_median_s'])} s, fixed-gain super-twisting "
                      f"{_s(fix['delay_median_s'])} s, against {_s(ad['delay_median_s'])} s (the adaptive observer "
                      f"{v.get('linear-eso', '?')} the linear ESO and {v.get('fixed-stw', '?')} the fixed-gain one)."]
    return "\n".join(lines) + "\n"


def splice(text: str, block: str, start: str = TABLE_START, end: str = TABLE_END) -> str:
    """``text`` with what lies between its ``start`` and ``end`` lines replaced by ``block``."""
    if text.count(start) != 1 or text.count(end) != 1:
        raise SystemExit(f"needs exactly one '{start}' line and one '{end}' line")
    head, rest = text.split(start, 1)
    _, tail = rest.split(end, 1)
    return f"{head}{start}\n{block}{end}{tail}"


def table_from_results() -> str:
    return render(json.loads(SOURCE.read_text(encoding="utf-8")))


def targets() -> list[tuple[Path, str, str]]:
    """Each file the results are written into, with its text as it is and as it should be."""
    out = []
    for path, block, start, end in ((README, table_from_results(), TABLE_START, TABLE_END),
                                    (DOC, SOURCE_MD.read_text(encoding="utf-8"), DOC_START, DOC_END)):
        old = path.read_text(encoding="utf-8")
        out.append((path, old, splice(old, block, start, end)))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="measure the quick set only")
    ap.add_argument("--table-only", action="store_true", help="measure nothing; rewrite the figures from the committed results")
    ap.add_argument("--check", action="store_true", help="exit 1 if the README's or docs/accuracy.md's figures differ from the results'")
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    if not (a.table_only or a.check):
        RESULTS.mkdir(exist_ok=True)
        run("quick", a.jobs)
        if not a.quick:
            run("full", a.jobs)
    stale = 0
    for path, old, new in targets():
        name = path.relative_to(REPO)
        if a.check:
            if new != old:
                stale += 1
                print(f"{name}: figures differ from benchmarks/results/accuracy-full.*; "
                      "run python benchmarks/regen_table.py --table-only", file=sys.stderr)
            continue
        if new != old:
            path.write_text(new, encoding="utf-8")
        print(f"{name}: figures from benchmarks/results/accuracy-full.*{'' if new != old else ' (unchanged)'}")
    return 1 if stale else 0


if __name__ == "__main__":
    raise SystemExit(main())
