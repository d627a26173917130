"""The fleet snippet of docs/how-it-works.md, run as written on Dask's local distributed
cluster (two worker processes) over the shipped logs, against ``mavfdi analyze logs/ --jobs 2``."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

pytestmark = pytest.mark.e2e

REPO = Path(__file__).resolve().parents[1]
DOC = REPO / "docs" / "how-it-works.md"

pytest.importorskip("distributed", reason="dask[distributed] is in the test extras: pip install '.[test]'")


def snippet() -> str:
    text = DOC.read_text()
    section = text[text.index("## From Python: a fleet on a cluster"):]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "no python block in the fleet section"
    return m.group(1)


def test_cluster_snippet_equals_jobs_2(tmp_path):
    from mavfdi.calibration import calibrate_logs

    (tmp_path / "logs").symlink_to(REPO / "logs")
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    env.pop("MAVFDI_DEBUG", None)
    code = snippet() + "\nimport json\nPath('cluster.json').write_text(json.dumps([results, calibrated]))\n"
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]
    results, calibrated = json.loads((tmp_path / "cluster.json").read_text())
    q = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", "logs/", "--jobs", "2", "--json", "jobs2.json"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert q.returncode == 0, q.stderr
    jobs2 = json.loads((tmp_path / "jobs2.json").read_text())
    shipped = sorted(str(x.relative_to(REPO)) for x in (REPO / "logs").rglob("*.tlog"))
    assert [r["path"] for r in results] == shipped == [r["path"] for r in jobs2]
    assert results == jobs2
    assert (tmp_path / "fleet.csv").is_file() and (tmp_path / "fleet.json").is_file()
    # the calibration mapped on the cluster equals one made here (but for its date)
    here = calibrate_logs(["logs/calibration/healthy.tlog"], str(REPO / "logs/calibration/healthy.toml"))
    assert calibrated[0]["ok"] and here["ok"]
    c, h = calibrated[0]["calibration"], here["calibration"]
    assert {k: v for k, v in c.items() if k != "date"} == json.loads(json.dumps(
        {k: v for k, v in h.items() if k != "date"}))
    assert tomllib.loads((tmp_path / "fleet-vehicle.toml").read_text())["calibration"]["flight"][0]["name"] \
        == "healthy.tlog"
