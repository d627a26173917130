"""`bench accuracy` scores hexa and octa frames (mavfdi.bench_frames), on a few flights."""

from __future__ import annotations

from dataclasses import replace

from mavfdi.bench_frames import (FRAME_SET, frames_markdown, make_frame_scenarios, run_frame_scenario,
                                 summarise_frames)


def test_the_frame_set_covers_every_rotor_of_a_hexa_and_an_octa_with_disjoint_seeds():
    scs = make_frame_scenarios(seed=0)
    faulty = [s for s in scs if s.rotor is not None]
    assert {(s.frame, s.rotor) for s in faulty} == {("hexa-x", r) for r in range(1, 7)} | {("octa-x", r)
                                                                                        for r in range(1, 9)}
    assert sum(s.duration_s for s in scs if s.rotor is None) >= 3600.0           # the fault-free hour
    assert len({s.seed for s in scs}) == len(scs)
    assert min(s.seed for s in scs) >= 3_000_000_000                           # not the quad set's seeds


def test_a_loss_on_a_hexa_and_an_octa_is_found_named_and_sized():
    scs = [s for s in make_frame_scenarios(seed=0) if s.rotor is not None]
    picks = [next(s for s in scs if s.frame == "hexa-x" and s.rotor == 5 and s.f == 0.5 and s.gyro_hz == 200.0),
             next(s for s in scs if s.frame == "octa-x" and s.rotor == 7 and s.f == 0.25 and s.gyro_hz == 50.0)]
    picks = [replace(s, manoeuvre="moderate") for s in picks]
    healthy = replace(next(s for s in make_frame_scenarios(seed=0) if s.rotor is None), duration_s=40.0)
    pairs = [run_frame_scenario(s) for s in picks + [healthy]]
    for sc, m in pairs[:2]:
        assert m["detected"] and m["critical_right"], (sc.frame, sc.rotor, m)
        assert m["critical_delay_s"] < 1.0
        assert float(abs(m["f_err"]).mean()) < 0.06
    out = summarise_frames(pairs)
    assert out["detection_rate"] == 1.0 and out["first_critical_right_rate"] == 1.0
    assert out["false_alarms_fault_free"] == 0 and out["false_alarms_before_onset"] == 0
    assert set(out["per_frame"]) == set(FRAME_SET)
    out["config"] = {"flights": 3}
    md = frames_markdown(out)
    assert "| hexa-x | 1 |" in md and "first CRITICAL right" in md
