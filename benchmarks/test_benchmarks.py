"""The benchmarks as pytest items: ``python -m pytest -m benchmark`` runs each script with its
defaults (the figures the README quotes) and prints what it measured.

Marked ``benchmark``, so the normal suite (``addopts = -m 'not benchmark'``) deselects them.
Each item fails only when its script does: a crash, or the script's own verdict (the fuzz
benchmark exits 1 on a crash of the analysis, the soak on an alert or no detector steps).
Together they take about 30 minutes on 2 cores.  They are one xdist group, so the suite's
worker processes (pyproject.toml) run them one at a time, as the figures were measured.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = [pytest.mark.benchmark, pytest.mark.xdist_group("benchmark")]

REPO = Path(__file__).resolve().parents[1]


def run(*args: str, timeout_s: float) -> str:
    r = subprocess.run([sys.executable, *args], cwd=REPO, capture_output=True, text=True, timeout=timeout_s)
    print(r.stdout)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    return r.stdout


def test_throughput(tmp_path):
    js = tmp_path / "t.json"
    run("benchmarks/throughput.py", "--json", str(js), timeout_s=3600)
    res = json.loads(js.read_text())
    assert set(res["logs"]) == {"10min", "60min", "10min-reboot"}
    assert res["logs"]["10min"]["ratio_process"] <= res["targets"]["process_10min"]
    assert res["logs"]["60min"]["ratio_process"] <= res["targets"]["process_60min"]
    assert all(x["ratio_analyze_file"] <= res["targets"]["analyze_file"] for x in res["logs"].values())


def test_accuracy_quick(tmp_path):
    out = tmp_path / "quick.json"
    run("-m", "mavfdi", "bench", "accuracy", "--quick", "--json", str(out), timeout_s=1800)
    rep = json.loads(out.read_text())
    a = rep["methods"]["adaptive-stw"]
    # what the README promises of the quick set: every loss f <= 0.7 named on the right rotor,
    # no false alarm, and none on the vehicles whose trim wanders
    for f in ("0", "0.25", "0.5", "0.7"):
        assert a["per_f"][f]["isolation_rate"] == 1.0, (f, a["per_f"][f])
    assert a["false_alarms_fault_free"] == 0 and rep["command_faults"]["false_alarms_fault_free"] == 0
    assert rep["real_like"]["false_criticals_total"] == 0, rep["real_like"]["false_at"]
    assert rep["real_like"]["f_le_0.5_exact_in_window"] == 1.0


def test_fuzz():
    out = run("benchmarks/fuzz.py", timeout_s=3600)
    assert "crashes (uncaught exceptions, bad reports or multi-line errors): 0" in out


def test_live_load():
    out = run("benchmarks/live_load.py", timeout_s=600)
    assert "vehicles followed: [1, 2, 3, 4, 5]" in out


def test_soak():
    run("benchmarks/soak.py", timeout_s=1200)


def test_observer_curves(tmp_path):
    js = tmp_path / "c.json"
    run("benchmarks/observer_curves.py", "--json", str(js), timeout_s=1800)
    res = json.loads(js.read_text())
    assert {r["observer"] for r in res["rows"]} == {"adaptive-stw", "linear-eso", "fixed-stw"}
    assert sum(r["shipped"] for r in res["rows"]) == 1
    assert all(r["delay_median_s"] is not None for r in res["rows"])


def test_model_error(tmp_path):
    js = tmp_path / "m.json"
    run("benchmarks/model_error.py", "--json", str(js), timeout_s=1800)
    res = json.loads(js.read_text())
    assert len(res["rows"]) == len(res["seeds"]) > 0
    assert set(res["summary"]) == {"bench", "true file", "no sag", "true file, no sag"}
    assert all(0.0 < x < 1.0 for r in res["rows"] for x in r["p95"].values())


def test_alarm_tradeoff(tmp_path):
    js = tmp_path / "a.json"
    run("benchmarks/alarm_tradeoff.py", "--seeds", "81", "--variants", "shipped,z4.5", "--json", str(js),
        timeout_s=1800)
    res = json.loads(js.read_text())
    assert res["variants"] == ["shipped", "z4.5"]
    for s in res["summary"].values():
        assert s["fault_free_hours"] == {"quads": 10.0, "frames": 10.0, "command": 10.0}
        assert s["f09_flights"] == 24 and 0 <= s["f09_detected"] <= 24


def test_drift_resolution():
    out = run("benchmarks/drift_resolution.py", "--seeds", "9", timeout_s=900)
    # a 25 % loss is named on every vehicle whose trim wanders, at every rate pair
    row = next(line for line in out.splitlines() if line.strip().startswith("0.75"))
    assert row.count("100.0 %") == 3, row


def test_isolation_parity():
    out = run("benchmarks/isolation_parity.py", timeout_s=1800)
    assert "identical to the reference" in out


def test_compile_time(tmp_path):
    js = tmp_path / "c.json"
    run("benchmarks/compile_time.py", "--repeats", "1", "--json", str(js), timeout_s=1800)
    res = json.loads(js.read_text())
    assert res["cold_compile_s"] > 0 and res["steps"]["batch_steps_per_s"] > 0


def test_motor_history_quick(tmp_path):
    js = tmp_path / "h.json"
    run("benchmarks/motor_history.py", "--quick", "--json", str(js), timeout_s=900)
    res = json.loads(js.read_text())["results"]
    for frame, n in (("quad-x-450", 4), ("hexa-x", 6)):
        r = res[frame]
        assert r["det"]["0.75"]["n"] == n and r["det_cal"]["0.75"]["n"] == n
        assert r["cal_self_flagged"] == 0          # the calibration's own flights, against it


def test_start_trim(tmp_path):
    js = tmp_path / "s.json"
    run("benchmarks/start_trim.py", "--seeds", "300", "--healthy", "4", "--json", str(js), timeout_s=900)
    rows = json.loads(js.read_text())["table"]
    assert len(rows) == 4 and all(r["healthy"]["n"] == 4 for r in rows)
    assert all(r["0.5"]["wrong"] == 0 for r in rows)


def test_cut_props_cli(tmp_path):
    js = tmp_path / "c.json"
    run("benchmarks/cut_props_cli.py", "--vehicles", "240", "--json", str(js), timeout_s=1200)
    (v,) = json.loads(js.read_text())["vehicles"]
    assert v["good_flagged"] == 0 and v["25 mm"]["motor1_weak"] >= 5
