"""The command-fault section of the accuracy benchmark: seeded scenarios over every
rotor, frame and kind, metrics that mean what they say, new keys only."""

import json

import numpy as np
import pytest

from mavfdi import bench, bench_suite
from mavfdi.isolation import STATUS_CODES, Status
from mavfdi.sim.frames import frame_vehicle

FAULT, HEALTHY = STATUS_CODES[Status.FAULT], STATUS_CODES[Status.HEALTHY]


def test_command_scenarios_are_seeded_and_cover_rotors_frames_and_kinds():
    a, b = bench.make_command_scenarios(0, quick=True), bench.make_command_scenarios(0, quick=True)
    assert a == b
    faulty = [s for s in a if s.kind]
    assert {s.kind for s in faulty} == set(bench.CMD_KINDS)
    for frame in bench.CMD_FRAMES:
        n = frame_vehicle(frame).n_motors
        for kind in bench.CMD_KINDS:
            assert sorted(s.base.rotor for s in faulty if s.base.frame == frame and s.kind == kind) == list(range(1, n + 1))
    assert {s.mixer for s in faulty if s.kind == "total_loss_saturating"} == {"saturating"}
    assert {s.stuck_us for s in faulty if s.kind == "output_stuck"} == {1000.0, 2000.0}
    full = bench.make_command_scenarios(0)
    healthy = [s for s in full if s.kind is None]
    assert sum(s.base.duration_s for s in healthy) >= 3600.0
    assert {s.base.manoeuvre for s in healthy} == set(bench.MANOEUVRES)
    assert {s.base.frame for s in healthy} == set(bench.CMD_FRAMES) and {s.mixer for s in healthy} == {"ardupilot",
                                                                                                        "saturating"}
    assert {(s.base.gyro_hz, s.base.servo_hz) for s in full if s.kind} == set(bench.RATE_PAIRS)
    # seeds disjoint from the thrust-fault set and the baselines' tuning flights
    other = {s.seed for s in bench.make_scenarios(0)} | {s.seed for s in bench.tuning_scenarios(0)}
    assert not {s.base.seed for s in full} & other


def test_command_metrics_on_a_synthetic_history():
    b = bench._draw(0, 1, "quad-x-450", 2, 0.0, (50.0, 25.0), 8.0, 5.0)
    sc = bench.CommandScenario(b, "total_loss")
    t = np.arange(0, 8.0, 0.02)
    st = np.full(t.size, HEALTHY)
    st[t >= 5.14] = FAULT
    rotor = np.where(st == FAULT, 2, 0)
    fh = np.ones((t.size, 4))
    fh[t >= 5.14, 1] = 0.5
    fh[t >= 5.3, 1] = 0.03
    m = bench.command_flight_metrics(sc, {"t_s": t, "status": st, "rotor": rotor, "f_hat": fh})
    assert m["detected"] and m["isolated"] and m["false_alarms"] == 0
    assert m["delay_s"] == pytest.approx(0.14, abs=0.021)
    assert m["sized"] and m["sized_s"] == pytest.approx(0.3, abs=0.021) and m["f_at_window"] == 0.03
    rotor[t >= 5.14] = 3                                                    # the wrong motor
    m = bench.command_flight_metrics(bench.CommandScenario(b, "output_stuck"),
                                     {"t_s": t, "status": st, "rotor": rotor, "f_hat": fh})
    assert m["detected"] and not m["isolated"] and "sized" not in m


def test_command_section_scores_real_flights_and_is_json():
    scs = [s for s in bench.make_command_scenarios(0, quick=True)
           if s.base.frame == "hexa-x" and s.base.rotor == 2 or s.kind is None][:len(bench.CMD_KINDS) + 1]
    pairs = [bench.run_command_scenario(s) for s in scs]
    out = bench.summarise_command(pairs)
    json.dumps(out, allow_nan=False)
    for kind in ("total_loss", "total_loss_saturating", "output_removed", "output_removed_param", "output_stuck"):
        k = out["kinds"][kind]
        assert k["n"] == 1 and k["detection_rate"] == 1.0 and k["isolation_rate"] == 1.0, (kind, k)
        assert k["named_within_1s_rate"] == 1.0
    assert out["kinds"]["total_loss"]["sized_rate"] == 1.0
    assert out["false_alarms_fault_free"] == 0 and out["n_fault_free"] == 1
    assert set(out["targets"]) == {"detection_rate", "isolation_rate", "false_alarms_fault_free"}
    md = bench.command_markdown(out)
    assert "| total_loss |" in md and "targets" in md


def test_report_keeps_the_pinned_keys_and_adds_command_faults(monkeypatch):
    monkeypatch.setattr(bench, "make_scenarios", lambda *a, **k: [bench._draw(0, 7, "quad-x-450", 1, 0.5,
                                                                               (50.0, 25.0), None, 6.0)])
    small = [s for s in bench.make_command_scenarios(0, quick=True) if s.base.rotor == 1][:2]
    monkeypatch.setattr(bench, "make_command_scenarios", lambda *a, **k: small)
    from mavfdi import bench_esc
    esc = [s for s in bench_esc.make_esc_scenarios(0, 1) if s.kind in ("thrust", "stall") and s.rotor == 1][-2:]
    monkeypatch.setattr(bench_esc, "make_esc_scenarios", lambda *a, **k: esc)
    rep = bench_suite.run_accuracy(quick=True, jobs=1, params={"linear_omega_o": 15.0, "fixed_L": 300.0,
                                                               "tuning_seeds": [], "target_noise": 0.05})
    assert {"methods", "verdict", "tuning", "config", "scenarios_example", "command_faults"} <= set(rep)
    for m in bench.METHODS:
        assert set(bench.PINNED) <= set(rep["methods"][m])
    assert "Total losses and output faults" in bench_suite.markdown(rep)
    assert rep["esc_telemetry"]["stall"]["flights"] == 1 and "ESC telemetry" in bench_suite.markdown(rep)
