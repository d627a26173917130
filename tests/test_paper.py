"""`mavfdi paper` reproduces section 3 within the bounds below, through the real CLI
(in this process, :mod:`tests.support.cli`)."""

import json

import pytest

from tests.support.cli import run_mavfdi

pytestmark = pytest.mark.xdist_group("paper")   # one worker: paper_out is built once


@pytest.fixture(scope="module")
def paper_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    proc = run_mavfdi("paper", "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out, proc


def test_paper_json_meets_the_bounds(paper_out):
    out, _ = paper_out
    doc = json.loads((out / "paper.json").read_text())
    cases = {c["name"]: c for c in doc["cases"]}
    assert set(cases) == {"case1", "case2", "case3"}
    c1, c2, c3 = cases["case1"], cases["case2"], cases["case3"]
    assert (c1["rotor"], c1["f_true"]) == (1, 0.8) and (c2["rotor"], c2["f_true"]) == (2, 0.5)
    assert c1["f_est"] == pytest.approx(0.80, abs=0.02)
    assert all(abs(x - 1.0) <= 0.05 for x in c1["others_est"]) and len(c1["others_est"]) == 3
    assert c2["f_est"] == pytest.approx(0.50, abs=0.02)
    assert c3["f_est"] <= 0.05
    for c in cases.values():
        assert c["detect_delay_s"] is not None and 0 < c["detect_delay_s"] <= 0.3
        assert c["alarm_before_onset"] is False
        assert c["rotor_named"] == c["rotor"]


def test_paper_writes_figures_and_refuses_to_overwrite(paper_out):
    out, proc = paper_out
    pngs = sorted(p.name for p in out.glob("*.png"))
    assert "case1_fig5_f.png" in pngs and "case2_fig6_f.png" in pngs and len(pngs) == 12
    assert all((out / p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "case1" in proc.stdout and "f_est" in proc.stdout
    again = run_mavfdi("paper", "--out", out, "--no-plots")
    assert again.returncode == 2
    assert "exists" in again.stderr and "Traceback" not in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1


def test_paper_help_explains_the_cases():
    proc = run_mavfdi("paper", "--help")
    assert proc.returncode == 0
    for s in ("Case 1", "f1 = 0.8", "Case 2", "f2 = 0.5", "Case 3", "0.15 N m"):
        assert s in proc.stdout
