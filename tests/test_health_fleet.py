"""The fleet snippet of docs/motor-health.md, run as written on Dask's local distributed
cluster (two worker processes), against ``mavfdi analyze flights --history --jobs 2``."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.cli import run_mavfdi

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[1]

pytest.importorskip("distributed", reason="dask[distributed] is in the test extras: pip install '.[test]'")


def snippet() -> str:
    text = (REPO / "docs" / "motor-health.md").read_text()
    section = text[text.index("## A fleet on a cluster"):]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no python block in the fleet section"
    return m.group(1)


def test_history_snippet_equals_jobs_2(tmp_path):
    (tmp_path / "flights").mkdir()
    (tmp_path / "cal").mkdir()
    common = ["--vehicle-seed", "6", "--dataflash-rates", "--duration", "30", "--no-vehicle-file"]
    for k in range(7):
        where = "cal" if k < 3 else "flights"
        fault = ["--fault", "2:0.8@0"] if k == 6 else []
        r = run_mavfdi("simulate", "--out", str(tmp_path / where / f"flight{k}.bin"), "--seed", str(70 + k),
                       *common, *fault)
        assert r.returncode == 0, r.stderr
    r = run_mavfdi("calibrate", *sorted(str(p) for p in (tmp_path / "cal").glob("*.bin")), "--out",
                   str(tmp_path / "cal.toml"), "--vehicle", "quad-x-450")
    assert r.returncode == 0, r.stderr
    r = run_mavfdi("analyze", "flights", "--vehicle", "cal.toml", "--history", "jobs2.json", "--jobs", "2",
                   cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.run([sys.executable, "-c", snippet()], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    cluster = json.loads((tmp_path / "history.json").read_text())
    jobs2 = json.loads((tmp_path / "jobs2.json").read_text())
    assert cluster == jobs2
    assert [f["flagged_motor"] for f in cluster["flights"]] == [None, None, None, 2]
