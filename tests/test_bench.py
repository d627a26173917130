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


def test_noise_matching_finds_the_crossing_of_a_monotone_curve():
    """noise grows with the parameter: the setting where it reaches the target x (1 + tol),
    found by bisecting the grid interval it lies in; no note."""
    calls = []

    def noise(p):
        calls.append(p)
        return 0.01 * p ** 0.5

    p, n, note = bench.match_noise(noise, 1.0, 10000.0, 0.2, iterations=10, tol=0.02)
    assert note == "" and abs(p - 416.16) / 416.16 < 0.01 and n <= 0.2 * 1.02, (p, n)
    assert len(calls) == bench.TUNE_GRID + 10       # the grid, then one per halving
    # the same curve with no tolerance: the exact crossing
    p, n, _ = bench.match_noise(noise, 1.0, 10000.0, 0.2, iterations=10, tol=0.0)
    assert abs(p - 400.0) / 400.0 < 0.01 and n <= 0.2


def test_noise_matching_takes_the_upper_branch_when_the_lowest_setting_is_noisy():
    """An observer too slow to follow the body is noisy again at the bottom of its range
    (seed 43's tuning flights: the linear ESO at omega_o = 2 rad/s was noisier than the
    target, and the old search then took that slowest setting, a 0.72 s median delay)."""
    import math

    def noise(p):                               # minimum 0.01 at p = 100, log-parabola
        return 0.01 + 0.004 * (math.log10(p) - 2.0) ** 2

    p, n, note = bench.match_noise(noise, 1.0, 10000.0, 0.014, iterations=12, tol=0.0)
    assert abs(p - 1000.0) / 1000.0 < 0.02 and n <= 0.014, (p, n)
    assert note == "fastest of the settings that match (noise is not monotone)"
    # a target below the curve's minimum: the quietest setting, said so
    p, n, note = bench.match_noise(noise, 1.0, 10000.0, 0.005)
    assert abs(math.log10(p) - 2.0) < 0.3 and note == "quietest setting, noisier than the target"


def test_noise_matching_takes_the_fastest_match_past_a_hump():
    """Seed 45's tuning flights (the linear ESO, omega_o 2-200 rad/s): quieter than the
    target up to 6.3 rad/s, up to 7 % noisier at 14 rad/s, within 0.3 % of it from 136
    rad/s up.  The old bisection took 6.56 rad/s, a 0.335 s median delay against the
    adaptive observer's 0.157 s: a comparison with a baseline at its worst, not its best."""
    import math

    curve = [(2.0, 0.02297), (2.94, 0.02457), (4.31, 0.0261), (6.32, 0.02723), (9.28, 0.02827),
             (13.63, 0.02935), (20.0, 0.02909), (29.36, 0.02861), (43.09, 0.02817), (63.25, 0.02784),
             (92.83, 0.02761), (136.26, 0.02755), (200.0, 0.02747)]
    xs = np.log([c[0] for c in curve])
    ys = [c[1] for c in curve]

    def noise(p):
        return float(np.interp(math.log(p), xs, ys))

    target = 0.0274
    p, n, note = bench.match_noise(noise, 2.0, 200.0, target)
    assert p == 200.0 and n <= target * (1 + bench.MATCH_TOL)
    assert "fastest of the settings" in note and "at upper bound" in note
    # with no tolerance nothing above 6.3 rad/s matches: the slow crossing, the fastest there is
    p, n, note = bench.match_noise(noise, 2.0, 200.0, target, tol=0.0)
    assert 6.0 < p < 7.0 and n <= target


def test_noise_matching_never_takes_a_linear_eso_too_slow_to_detect():
    """Seed 73's tuning flights: the linear ESO at 2 rad/s was within 0.3 % of the target
    noise, and every setting from 2.5 rad/s up was 3-36 % noisier.  Searched from 2 rad/s,
    the match was 2.1 rad/s, which took 0.69 s on the evaluation flights, and the verdict
    said the adaptive observer beats it.  Over LINEAR_RANGE the quietest setting stands
    instead, and the note says it is noisier than the target."""
    import math

    curve = [(2.0, 0.02881), (2.5, 0.03082), (3.56, 0.0352), (6.3, 0.03904), (11.2, 0.0338),
             (20.0, 0.03128), (35.6, 0.03017), (63.0, 0.0302), (112.0, 0.03001), (150.0, 0.02985),
             (200.0, 0.0297)]
    xs = np.log([c[0] for c in curve])
    ys = [c[1] for c in curve]

    def noise(p):
        return float(np.interp(math.log(p), xs, ys))

    target = 0.02873
    p, _n, _note = bench.match_noise(noise, 2.0, 200.0, target)
    assert p < 2.5                                   # the old range's trap
    p, n, note = bench.match_noise(noise, *bench.LINEAR_RANGE, target)
    assert p == bench.LINEAR_RANGE[1] and n == 0.0297
    assert note == "quietest setting, noisier than the target"
