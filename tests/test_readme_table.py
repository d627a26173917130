"""The README's table and docs/accuracy.md's figures are the committed results' (benchmarks/regen_table.py)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def regen():
    spec = importlib.util.spec_from_file_location("regen_table", REPO / "benchmarks" / "regen_table.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_readme_and_accuracy_doc_are_the_committed_results(regen):
    for path, old, new in regen.targets():
        assert new == old, f"{path.name}'s figures are stale: python benchmarks/regen_table.py --table-only"


def test_table_follows_the_results(regen):
    report = json.loads(regen.SOURCE.read_text(encoding="utf-8"))
    report["methods"]["adaptive-stw"]["detection_rate"] = 0.5
    table = regen.render(report)
    n = report["methods"]["adaptive-stw"]["n_core"]
    assert f"| quad, partial loss f ≤ 0.8 | {n} | 50.0 % |" in table
    assert regen.splice(f"a\n{regen.TABLE_START}\nold\n{regen.TABLE_END}\nb\n", table) == \
        f"a\n{regen.TABLE_START}\n{table}{regen.TABLE_END}\nb\n"


def test_splice_needs_both_markers(regen):
    with pytest.raises(SystemExit):
        regen.splice("no markers here", "table")
