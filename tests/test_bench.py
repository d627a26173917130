"""The accuracy benchmark: scenarios are seeded, metrics mean what they say, the JSON is pinned."""

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from mavfdi import bench
from mavfdi.cli import _register, app
from mavfdi.isolation import STATUS_CODES, Status

PARAMS = {"linear_omega_o": 15.0, "fixed_L": 300.0}


def test_scenarios_are_seeded_and_cover_the_grid():
    a, b = bench.make_scenarios(0, quick=True), bench.make_scenarios(0, quick=True)
    assert a == b
    faulty = [s for s in a if s.rotor]
    assert {s.f for s in faulty} == set(bench.F_VALUES)
    assert {s.rotor for s in faulty} == {1, 2, 3, 4}
    assert {(s.gyro_hz, s.servo_hz) for s in faulty} == set(bench.RATE_PAIRS)
    assert all(5.0 <= s.onset_s <= 10.0 for s in faulty)
    assert all(s.rotor is None and s.duration_s == 120.0 for s in a if s not in faulty)
    full = bench.make_scenarios(0)
    assert sum(s.duration_s for s in full if s.rotor is None) >= 3600.0
    assert {s.frame for s in full if s.rotor} == set(bench.FRAMES)
    # tuning seeds never overlap the evaluation seeds
    assert not {s.seed for s in bench.tuning_scenarios(0)} & {s.seed for s in full}


def test_flight_metrics_on_a_synthetic_history():
    sc = bench.Scenario(0, 1, "quad-x-450", 3, 0.5, 5.0, 8.0, 50.0, 25.0, 0.005, 0.05, 0.0, "hover",
                        0.0, 0.0, (0.0, 0.0, 0.0), False, 0.0)
    t = np.arange(0, 8.0, 0.02)
    st = np.full(t.size, STATUS_CODES[Status.HEALTHY])
    st[(t >= 2.0) & (t < 2.1)] = STATUS_CODES[Status.FAULT]      # a false alarm before onset
    st[t >= 5.2] = STATUS_CODES[Status.FAULT]                    # detection 0.2 s after onset
    rotor = np.where(st == STATUS_CODES[Status.FAULT], 3, 0)
    fh = np.ones((t.size, 4))
    fh[t >= 5.0, 2] = 0.52
    m = bench.flight_metrics(sc, {"t_s": t, "status": st, "rotor": rotor, "f_hat": fh})
    assert m["false_alarms"] == 1
    assert m["detected"] and m["isolated"]
    assert m["delay_s"] == pytest.approx(0.2, abs=0.021)
    assert np.allclose(m["f_err"], 0.02) and m["f_err"].size == np.count_nonzero(t >= 6.0)


def test_each_method_detects_a_large_loss_on_the_same_flight():
    sc = bench._draw(0, 12345, "quad-x-450", 2, 0.25, (50.0, 25.0), None, 6.0)
    _, res = bench.run_scenario(sc, PARAMS)
    for m in bench.METHODS:
        assert res[m]["detected"], m
        assert res[m]["isolated"], m
        assert 0.0 <= res[m]["delay_s"] < 2.0
        assert res[m]["false_alarms"] == 0


def test_summary_has_the_pinned_keys_and_rates_in_unit_interval():
    scs = [bench._draw(0, 7, "quad-x-450", 1, 0.5, (50.0, 25.0), None, 6.0),
           bench._draw(1, 8, "quad-plus-450", 4, 0.9, (25.0, 10.0), None, 6.0),
           bench._draw(2, 9, None, None, 1.0, (50.0, 25.0), 20.0, 0.0)]
    pairs = [bench.run_scenario(s, PARAMS) for s in scs]
    methods = {m: bench.summarise(pairs, m) for m in bench.METHODS}
    for m in bench.METHODS:
        s = methods[m]
        assert set(bench.PINNED) <= set(s)
        for k in ("detection_rate", "isolation_rate"):
            assert 0.0 <= s[k] <= 1.0
        assert s["false_alarms_per_hour"] >= 0.0
        assert s["n_core"] == 1 and s["n_fault_free"] == 1
        assert 0.0 < s["healthy_f_noise"] < 0.5
    json.dumps({"methods": methods}, allow_nan=False)
    assert set(bench.verdict(methods)) == {"linear-eso", "fixed-stw"}


def test_bench_cli_refuses_to_overwrite(tmp_path):
    _register()
    out = tmp_path / "a.json"
    out.write_text("{}")
    r = CliRunner().invoke(app, ["bench", "accuracy", "--quick", "--json", str(out)])
    assert r.exit_code != 0
    assert out.read_text() == "{}"


def test_scenario_metrics_are_those_of_the_live_detector():
    """run_scenario (compiled batch loop) scores what a Detector fed sample by sample sees."""
    from mavfdi.monitor import Detector
    sc = bench._draw(0, 4242, "quad-plus-450", 3, 0.5, (50.0, 25.0), None, 6.0)
    _, fast = bench.run_scenario(sc, PARAMS)
    veh, arrays = bench.simulate(sc)
    for m in bench.METHODS:
        det = Detector(veh, observer=m, observer_params=PARAMS).run(arrays.iter_samples())
        slow = bench.flight_metrics(sc, det.history.arrays())
        assert fast[m]["detected"] and fast[m]["delay_s"] == slow["delay_s"]
        np.testing.assert_array_equal(fast[m]["f_err"], slow["f_err"])


# ------------------------------------------------------------------ issue 14: split, curves
def test_design_and_tuning_seeds_never_meet_the_evaluation_seeds():
    design = {s.seed for s in bench.design_scenarios()}
    tuning = {s.seed for s in bench.tuning_scenarios(0)}
    assert len(design) == 144 + 300 and not design & tuning
    for seed in range(4):
        ev = {s.seed for s in bench.make_scenarios(seed, long=True)}
        assert not ev & design and not ev & tuning
    assert sum(s.duration_s for s in bench.tuning_scenarios(0)) == 3600.0


def test_adaptive_floor_sweep_keeps_the_other_constants():
    from mavfdi.tuning import Tuning
    base = Tuning()
    top = base.observer_gains().l(np.full(3, base.eta_max))[0]
    for l0 in bench.CURVE_POINTS["adaptive-stw"]:
        tn = base.with_(**bench.adaptive_with_floor(l0))
        g = tn.observer_gains()
        assert g.l(np.zeros(3))[0] == pytest.approx(l0, rel=1e-6)
        assert g.l(np.full(3, tn.eta_max))[0] == pytest.approx(top, rel=1e-6)
        assert (tn.delta, tn.eta_bar_nm, tn.eta_decay_per_s) == (base.delta, base.eta_bar_nm, base.eta_decay_per_s)
    with pytest.raises(ValueError):
        bench.adaptive_with_floor(1e-6)


def test_curves_on_a_few_flights_and_the_report():
    scs = [bench._draw(0, 31, "quad-x-450", 1, 0.25, (50.0, 25.0), None, 6.0),
           bench._draw(1, 32, "quad-plus-450", 2, 0.5, (200.0, 50.0), None, 6.0),
           bench._draw(2, 33, None, None, 1.0, (50.0, 25.0), 20.0, 0.0)]
    points = {"linear-eso": (5.0, 50.0, 400.0), "adaptive-stw": (8.0, 13.3)}
    configs = bench.curve_configs(points)
    assert [c[0] for c in configs] == ["linear-eso:5", "linear-eso:50", "linear-eso:400", "adaptive-stw:8",
                                       "adaptive-stw:13.3", "adaptive-stw:default"]
    pairs = [bench.run_configs(s, configs) for s in scs]
    rows = [bench.curve_point(pairs, c[0]) for c in configs]
    for r in rows:
        assert 0 < r["healthy_f_noise"] < 0.5 and 0 < r["delay_median_s"] < 2.0 and r["detection_rate"] == 1.0
    # the adaptive observer's gains rose in no fault-free flight here; the linear ESO has none to raise
    assert rows[-1]["gain_raised_fraction"] == 0.0 and rows[0]["gain_raised_fraction"] is None
    # delay falls with the linear ESO's bandwidth.  (Its healthy f-hat noise no longer grows with
    # it: since the second-loss cap (isolation.cap_second_losses) every rotor but the best-fitting
    # one shows at most min_loss / 2 of loss in healthy flight, and on the fault-free flight here
    # the noise is 0.026 at omega_o = 5, 0.020 at 50 and 400.)
    assert rows[0]["delay_median_s"] > rows[1]["delay_median_s"] > rows[2]["delay_median_s"]
    assert rows[0]["healthy_f_noise"] != rows[2]["healthy_f_noise"]
    lin = [dict(r, parameter=p) for r, p in zip(rows[:3], points["linear-eso"])]
    mid = 0.5 * (lin[0]["healthy_f_noise"] + lin[1]["healthy_f_noise"])
    d = bench._interp_on_curve(lin, "healthy_f_noise", "delay_median_s", mid)
    assert min(lin[0]["delay_median_s"], lin[1]["delay_median_s"]) <= d <= max(lin[0]["delay_median_s"],
                                                                               lin[1]["delay_median_s"])
    assert bench._interp_on_curve(lin, "healthy_f_noise", "delay_median_s", 10.0) is None


def test_curves_markdown_and_figure(tmp_path):
    row = {"parameter": "1", "healthy_f_noise": 0.03, "delay_median_s": 0.3, "delay_median_50_25_s": 0.3,
           "delay_median_f08_s": 0.5, "detection_rate": 1.0, "isolation_rate": 1.0, "f_err_p95": 0.03,
           "false_alarms": 0, "fault_free_hours": 1.0, "detection_rate_f09": 0.8, "gain_raised_fraction": None}
    report = {"curves": {"linear-eso": [row, dict(row, parameter="2", healthy_f_noise=0.05, delay_median_s=0.15)],
                         "adaptive-stw": [dict(row, gain_raised_fraction=0.1)]},
              "adaptive_default": dict(row, delay_median_s=0.15, gain_raised_fraction=0.1),
              "comparison": {"adaptive_noise": 0.03, "adaptive_delay_s": 0.15, "linear_delay_at_equal_noise_s": 0.3,
                             "linear_noise_at_equal_delay": 0.05, "delay_ratio_at_equal_noise": 0.5,
                             "noise_ratio_at_equal_delay": 0.6},
              "config": {"set": "evaluation", "seed": 0, "flights": 3, "fault_free_hours": 1.0}}
    md = bench.curves_markdown(report)
    assert "ratio 0.50" in md and "**linear-eso**" in md and "| default |" in md
    png = tmp_path / "c.png"
    bench.plot_curves(report, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(Exception, match="exists"):
        bench.plot_curves(report, png)


def test_summary_comparison_and_adaptive_parameter():
    m = {"adaptive-stw": {"healthy_f_noise": 0.03, "delay_median_s": 0.15},
         "linear-eso": {"healthy_f_noise": 0.031, "delay_median_s": 0.3},
         "fixed-stw": {"healthy_f_noise": None, "delay_median_s": 0.4}}
    c = bench.comparison(m)
    assert c["linear-eso"]["delay_ratio"] == 0.5 and c["linear-eso"]["noise_equal_within_5pct"] is True
    assert c["fixed-stw"]["noise_ratio"] is None
    p = bench.adaptive_parameter()
    assert set(("delta", "lambda", "eta_bar")) <= set(p) and p["l_floor"] < 20 and p["l_max"] > 2000


def test_bench_curves_cli_refuses_to_overwrite(tmp_path):
    _register()
    out = tmp_path / "c.json"
    out.write_text("{}")
    r = CliRunner().invoke(app, ["bench", "curves", "--quick", "--json", str(out)])
    assert r.exit_code != 0
    assert out.read_text() == "{}"
