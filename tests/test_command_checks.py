"""Command-level checks: an output removed, stuck or frozen is named, a healthy
aggressive flight raises nothing, and the parameter path takes SERVOn_FUNCTION.

The must-show flights go through real log files: a dataflash .bin (tests/flight_logs.py
writes it) and a .tlog from the simulator's MAVLink emitter, each motor of a quad and
a hexa.
"""

from dataclasses import fields, replace

import numpy as np
import pytest

from tests.support.flight_logs import alarms_before, bin_flight, first_alarm, tlog_flight
from mavfdi.alerts import A_OUTPUT_FROZEN, A_OUTPUT_REMOVED, A_OUTPUT_STUCK, MAX_TEXT, make_alert
from mavfdi.command_checks import is_motor_function, output_of_param
from mavfdi.isolation import STATUS_BY_CODE, STATUS_CODES, Status
from mavfdi.monitor import EV_ESC_PARAM, EV_OUTPUT_FUNCTION, Detector, param_event
from mavfdi.samples import ArmedSample, ParamSample, SampleArrays
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.tuning import RANGES, Tuning
from mavfdi.vehicle_params import AP_MOTOR_FUNCTIONS

from .support.flights import NO_DRIFT

FAULT = STATUS_CODES[Status.FAULT]
QUAD, HEXA = frame_vehicle("quad-x-450"), frame_vehicle("hexa-x")
ONSET = 6.0
OUTPUT_TEXTS = ("output removed", "output stuck", "output frozen")


def arrays(res):
    return SampleArrays(res.gyro_t, res.gyro.copy(), res.servo_t, res.servo.copy())


def command_alerts(det):
    return [a for a in det.alerts if any(k in a.text for k in OUTPUT_TEXTS)]


# ------------------------------------------------------------------ parameters
def test_motor_functions_are_ardupilots():
    assert {v for v in range(0, 200) if is_motor_function(float(v))} == set(AP_MOTOR_FUNCTIONS)
    assert not is_motor_function(float("nan"))
    assert output_of_param("SERVO3_FUNCTION") == 2 and output_of_param("servo16_function") == 15
    assert output_of_param("SERVO17_FUNCTION") is None and output_of_param("SERVO3_MIN") is None
    assert param_event("MOT_PWM_MIN") == (EV_ESC_PARAM, 0)
    assert param_event("SERVO3_FUNCTION") == (EV_OUTPUT_FUNCTION, 2)
    assert param_event("RC3_MIN") is None


def test_set_param_takes_servo_function_of_motor_outputs_only():
    det = Detector(QUAD)
    assert det.set_param("SERVO3_FUNCTION", 1.0)            # motor 3's output, away from a motor
    assert not det.set_param("SERVO3_FUNCTION", 1.0)        # no change
    assert det.set_param("SERVO3_FUNCTION", 35.0)           # back to a motor
    assert not det.set_param("SERVO3_FUNCTION", 36.0)       # still a motor function
    assert not det.set_param("SERVO9_FUNCTION", 1.0)        # drives no motor of this vehicle
    assert not det.set_param("SERVO17_FUNCTION", 1.0)
    assert det.params_applied == {"SERVO3_FUNCTION": 35.0}
    assert det.state("cc_gone")[2] == 0


def test_reassignment_names_the_motor_at_once_live_and_batch_alike():
    """ParamSample(t, "SERVO3_FUNCTION", 1.0) through feed and run_arrays: the same history and
    alerts, a CRITICAL 'motor 3 output removed' at the next gyro step."""
    res = simulate_flight(QUAD, SimConfig(fault_rotor=3, fault_kind="output_removed", fault_onset_s=ONSET, seed=5),
                          10.0, 200.0, 50.0)
    a = arrays(res)
    a.events = [ParamSample(ONSET, "SERVO3_FUNCTION", 1.0), ParamSample(ONSET, "SERVO9_FUNCTION", 1.0)]
    live = Detector(QUAD).run(a.iter_samples())
    batch = Detector(QUAD).run_arrays(a)
    ref, got = live.history.arrays(), batch.history.arrays()
    for k in ("t_s", "status", "rotor", "f_hat", "z"):
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    assert [x.to_json() for x in batch.alerts] == [x.to_json() for x in live.alerts]
    crit = [x for x in live.alerts if x.t_s >= ONSET and x.severity == "CRITICAL"]
    assert crit[0].text == "FDI: motor 3 output removed" and crit[0].rotor == 3
    assert crit[0].t_s - ONSET <= 0.006 and crit[0].f is None
    assert first_alarm(ref, ONSET)[1:] == (FAULT, 3)
    assert alarms_before(ref, ONSET) == 0


def test_reassignment_while_disarmed_raises_when_armed_and_clears_when_restored():
    res = simulate_flight(QUAD, SimConfig(seed=6), 12.0, 200.0, 50.0)
    a = arrays(res)
    a.events = [ArmedSample(5.0, False), ParamSample(5.5, "SERVO2_FUNCTION", 0.0), ArmedSample(6.0, True),
                ParamSample(8.0, "SERVO2_FUNCTION", 34.0)]
    det = Detector(QUAD).run_arrays(a)
    h = det.history.arrays()
    disarmed = (h["t_s"] > 5.0) & (h["t_s"] < 6.0)
    assert not np.any(h["status"][disarmed] == FAULT)        # a configuration change, not yet a fault
    armed = (h["t_s"] > 6.0) & (h["t_s"] < 8.0)
    assert np.all(h["status"][armed] == FAULT) and np.all(h["rotor"][armed] == 2)
    texts = [(round(x.t_s, 2), x.text) for x in det.alerts]
    assert (6.0, "FDI: motor 2 output removed") in texts
    assert any(t >= 8.0 and txt == "FDI: cleared, motors nominal" for t, txt in texts)
    assert not np.any(h["status"][h["t_s"] > 8.1] == FAULT)


# ------------------------------------------------- the must-show flights (.bin and .tlog)
def _named_within(det, onset, rotor, limit_s):
    h = det.history.arrays()
    fa = first_alarm(h, onset)
    assert fa is not None, "never named"
    dt, status, named = fa
    assert (status, named) == (FAULT, rotor), f"first alarm {STATUS_BY_CODE[status].value} rotor {named}"
    assert dt <= limit_s, dt
    assert alarms_before(h, onset) == 0
    crit = [x for x in det.alerts if x.t_s >= onset and x.severity == "CRITICAL"]
    assert crit and crit[0].rotor == rotor and any(k in crit[0].text for k in OUTPUT_TEXTS), crit[:1]
    return dt


KINDS = {"removed": dict(fault_kind="output_removed"),
         "stuck-1000": dict(fault_kind="output_stuck", stuck_us=1000.0),
         "stuck-2000": dict(fault_kind="output_stuck", stuck_us=2000.0)}


@pytest.mark.parametrize("fmt", ["bin", "tlog"])
@pytest.mark.parametrize("kind", list(KINDS))
@pytest.mark.parametrize("frame", ["quad-x-450", "hexa-x"])
def test_output_removed_or_stuck_is_named_within_1s_for_every_motor(tmp_path, frame, kind, fmt):
    v = frame_vehicle(frame)
    worst = 0.0
    for rotor in range(1, v.n_motors + 1):
        cfg = SimConfig(fault_rotor=rotor, fault_onset_s=ONSET, seed=100 + rotor, manoeuvre="moderate", **KINDS[kind])
        if fmt == "bin":
            events = [(ONSET, f"SERVO{v.motors[rotor - 1].servo}_FUNCTION", 1.0)] if kind == "removed" else []
            d, onset = bin_flight(tmp_path, v, cfg, 10.0, events=events, name=f"m{rotor}.bin")
        else:
            d, onset, truth = tlog_flight(tmp_path, v, cfg, 10.0, name=f"m{rotor}.tlog")
            assert truth["kind"] == cfg.fault_kind
        det = Detector(d.vehicle).run_arrays(d.arrays)
        worst = max(worst, _named_within(det, onset, rotor, 1.0))
    print(f"{frame} {kind} {fmt}: worst latency {worst:.3f} s")    # measured: 0.13 s stuck, 0.33 s removed


def test_tlog_of_a_removal_carries_the_servo_function_parameter(tmp_path):
    from mavfdi.mavlink import parse_packets
    from mavfdi.sim.emitter import split_tlog
    cfg = SimConfig(fault_rotor=2, fault_kind="output_removed", fault_onset_s=3.0, seed=1)
    tlog_flight(tmp_path, QUAD, cfg, 5.0)
    msgs = [(t, m) for t, pkt in split_tlog((tmp_path / "f.tlog").read_bytes()) for m in parse_packets(pkt)]
    t0 = msgs[0][0]
    # after the parameters at the start (SERVO1..16_FUNCTION), one PARAM_VALUE at the removal
    sv = [(t, m.fields) for t, m in msgs if m.name == "PARAM_VALUE" and "SERVO" in str(m.fields["param_id"])
          and t > t0]
    assert len(sv) == 1 and str(sv[0][1]["param_id"]).rstrip("\x00") == "SERVO2_FUNCTION"
    assert sv[0][1]["param_value"] == 1.0
    assert sv[0][0] - t0 == pytest.approx(3.0, abs=0.05)


@pytest.mark.parametrize("frame", ["quad-x-450", "hexa-x"])
def test_frozen_output_is_named_in_a_manoeuvring_flight(frame):
    """Frozen at its value while the others move: named, the motor right, within 1.5 s
    (measured at most 1.17 s at 200/50 Hz and 1.24 s at 25/10 Hz, where ten samples take 1 s)."""
    v = frame_vehicle(frame)
    for rotor in range(1, v.n_motors + 1):
        res = simulate_flight(v, SimConfig(fault_rotor=rotor, fault_kind="output_stuck", fault_onset_s=ONSET,
                                           seed=rotor, manoeuvre="moderate"), 9.0, 200.0, 50.0)
        det = Detector(v).run_arrays(arrays(res))
        _named_within(det, ONSET, rotor, 1.5)
        assert "output frozen at" in command_alerts(det)[0].text


# ------------------------------------------------------------------ healthy flights
@pytest.mark.parametrize("frame", ["quad-x-450", "hexa-x", "octa-x"])
@pytest.mark.parametrize("mixer", ["ardupilot", "saturating"])
def test_healthy_aggressive_flight_raises_no_command_alarm(frame, mixer):
    v = frame_vehicle(frame)
    for seed, rates in ((21, (200.0, 50.0)), (22, (25.0, 10.0))):
        res = simulate_flight(v, SimConfig(seed=seed, manoeuvre="aggressive", mixer=mixer), 60.0, *rates)
        det = Detector(v).run_arrays(arrays(res))
        assert command_alerts(det) == []
        assert not np.any(det.history.arrays()["status"] == FAULT)
        if mixer == "saturating":   # the flight idles motors at the mixer's floor (MOT_SPIN_MIN)
            assert res.pwm_us.min() <= 1151


def test_idle_motors_of_a_flip_and_saturation_of_a_climb_are_not_stuck():
    """The mixer's own limits (MOT_SPIN_MIN 1150 us, MOT_SPIN_MAX 1950 us) held for a second
    while airborne are saturation, not a stuck output."""
    res = simulate_flight(QUAD, SimConfig(seed=3), 12.0, 200.0, 50.0)
    a = arrays(res)
    flip = (a.servo_t > 6.0) & (a.servo_t < 7.0)
    a.servo[np.ix_(flip, [0, 2])] = 1150                 # two motors idle, two saturated: a flip
    a.servo[np.ix_(flip, [1, 3])] = 1950
    climb = (a.servo_t > 8.0) & (a.servo_t < 9.5)
    a.servo[np.ix_(climb, [0, 1, 2, 3])] = 1950           # every motor saturated: a climb
    det = Detector(QUAD).run_arrays(a)
    assert command_alerts(det) == []


def test_one_output_at_pwm_min_is_a_stopped_motor_not_a_disarm():
    """At MOT_PWM_MIN: stopped, and pinned.  (Far below it, 0 or 900 us, is a bad value and reads
    'disarmed': tests/test_bad_values.py.)"""
    res = simulate_flight(QUAD, SimConfig(seed=4), 10.0, 200.0, 50.0)
    a = arrays(res)
    a.servo[a.servo_t > 6.0, 1] = 1000
    a.servo[a.servo_t > 8.0, :4] = 1000                   # then all of them: disarmed (motors stopped)
    det = Detector(QUAD).run_arrays(a)
    h = det.history.arrays()
    one = (h["t_s"] > 6.3) & (h["t_s"] < 8.0)
    assert np.all(h["status"][one] == FAULT) and np.all(h["rotor"][one] == 2)
    assert np.all(h["status"][h["t_s"] > 8.1] == STATUS_CODES[Status.DISARMED])
    assert command_alerts(det)[0].text == "FDI: motor 2 output stuck at 1000 us"
    assert command_alerts(det)[0].pwm_us == 1000.0


def _stuck_for_0_3_s_then_recovered() -> SampleArrays:
    """Motor 3's output stuck at 1000 us at 6.0 s for 0.3 s, then the mixer's again; 200 Hz
    gyro with 0.005 rad/s noise, 50 Hz servo."""
    from mavfdi.sim.plant import Plant
    p = Plant(QUAD, SimConfig(fault_rotor=3, fault_kind="output_stuck", stuck_us=1000.0, fault_onset_s=6.0, seed=7))
    a = p.step(6300)
    p.set_output_fault(None)
    b = p.step(7700)
    t = np.r_[a.t, b.t]
    om, pwm = np.vstack([a.omega, b.omega]), np.vstack([a.pwm_us, b.pwm_us])
    rng = np.random.default_rng(0)
    gi, si = np.arange(4, t.size, 5), np.arange(19, t.size, 20)
    servo = np.zeros((si.size, 16))
    servo[:, QUAD.servo_channels] = pwm[si]
    return SampleArrays(t[gi], om[gi] + rng.normal(0, 0.005, (gi.size, 3)), t[si], servo)


def test_a_stuck_output_that_recovers_clears_after_cmd_clear_s():
    """Stuck at 1000 us for 0.3 s, then the mixer's again (a loose connector): the alarm names
    the motor, holds while the output is pinned, and clears cmd_clear_s after it recovered."""
    det = Detector(QUAD).run_arrays(_stuck_for_0_3_s_then_recovered())
    h = det.history.arrays()
    assert first_alarm(h, 6.0)[1:] == (FAULT, 3) and first_alarm(h, 6.0)[0] < 0.2
    tn = Tuning()
    cleared = [x for x in det.alerts if x.text == "FDI: cleared, motors nominal"]
    assert cleared and 6.3 + tn.cmd_clear_s <= cleared[0].t_s < 6.3 + tn.cmd_clear_s + 0.1, det.alerts
    assert [x.text for x in det.alerts if x.severity == "CRITICAL"] == ["FDI: motor 3 output stuck at 1000 us"]


def test_a_thrust_suspect_that_a_pinned_output_explains_is_not_cleared_meanwhile():
    """A faster observer (lambda 2000) sees the stuck output's lost thrust before the servo
    sample that shows the pin: "suspect motor 3".  That sample then explains the residual,
    but the motor is not "nominal": the output's own check decides, and its CRITICAL is
    the next alert, not a "cleared".  (The trim-drift allowance off: with it the suspect
    comes after the pin, and there is nothing to clear.)"""
    tn = Tuning(lam=2000.0, delta=0.005, eta_bar_sigmas=5.0, **NO_DRIFT)
    det = Detector(QUAD, tn).run_arrays(_stuck_for_0_3_s_then_recovered())
    texts = [x.text for x in det.alerts]
    assert texts[:2] == ["FDI: suspect motor 3", "FDI: motor 3 output stuck at 1000 us"], det.alerts
    assert texts[2:] == ["FDI: cleared, motors nominal"] and det.alerts[2].t_s > 6.3 + tn.cmd_clear_s


def test_no_pinned_check_where_the_mixer_reaches_the_output_limit():
    """MOT_SPIN_MIN = 0: a flying mixer idles at MOT_PWM_MIN itself; pinned and idle are the same PWM."""
    v = QUAD.with_esc(spin_min=0.0)
    res = simulate_flight(v, SimConfig(seed=8), 10.0, 200.0, 50.0)
    a = arrays(res)
    a.servo[a.servo_t > 6.0, 1] = 1000
    det = Detector(v).run_arrays(a)
    assert not any("stuck" in x.text for x in det.alerts)


# ------------------------------------------------------------------ texts and tuning
def test_command_alert_texts():
    texts = {A_OUTPUT_REMOVED: "FDI: motor 12 output removed", A_OUTPUT_STUCK: "FDI: motor 12 output stuck at 1000 us",
             A_OUTPUT_FROZEN: "FDI: motor 12 output frozen at 1523 us"}
    for code, want in texts.items():
        al = make_alert(code, 1.0, STATUS_CODES[Status.FAULT], 12, 0, 1000.0 if code != A_OUTPUT_FROZEN else 1523.4)
        assert al.text == want and len(al.text) <= MAX_TEXT and al.severity == "CRITICAL" and al.f is None
        assert al.to_json()["rotor"] == 12
    assert make_alert(A_OUTPUT_STUCK, 1.0, 2, 2, 0, 1000.0).to_json()["pwm_us"] == 1000.0
    assert "pwm_us" not in make_alert(A_OUTPUT_REMOVED, 1.0, 2, 2, 0, 1500.0).to_json()


def test_every_new_tuning_field_has_a_range():
    new = [f.name for f in fields(Tuning) if f.name.startswith("cmd_")] + ["total_loss_theta", "ambiguity_margin_z"]
    assert len(new) == 13
    for name in new:
        assert name in RANGES, name
        lo, hi = RANGES[name]
        with pytest.raises(ValueError, match=name):
            Tuning().with_(**{name: hi * 2 + 1 if np.isfinite(hi) else -1.0})


def test_an_output_that_only_hovers_within_a_count_is_not_frozen():
    """A controller output that wanders by one count (1482/1483 us, as one did by chance in
    an aggressive flight) while the others move is alive; the same output repeating one
    value exactly is frozen.  The tolerance is the same integer (cmd_frozen_tol_us 0.5)."""
    res = simulate_flight(QUAD, SimConfig(seed=6, manoeuvre="moderate"), 12.0, 200.0, 50.0)
    hold = (res.servo_t > 6.0) & (res.servo_t < 7.5)
    wander = arrays(res)
    wander.servo[hold, 3] = 1482 + (np.arange(hold.sum()) % 2)
    moved = np.ptp(wander.servo[hold, :3], axis=0)
    assert moved.min() >= Tuning().cmd_frozen_move_us, moved      # the others do move
    assert command_alerts(Detector(QUAD).run_arrays(wander)) == []
    still = arrays(res)
    still.servo[hold, 3] = 1482
    texts = [a.text for a in command_alerts(Detector(QUAD).run_arrays(still))]
    assert texts and texts[0] == "FDI: motor 4 output frozen at 1482 us", texts
    # the previous tolerance, one count either side, called the wandering output frozen
    assert command_alerts(Detector(QUAD, Tuning(cmd_frozen_tol_us=2.0)).run_arrays(wander))


def test_an_output_held_a_few_us_inside_the_computed_ceiling_is_saturated_not_frozen():
    """The autopilot's own ceiling can sit a few us off the one computed from the parameters
    (ArduCopter 3.3 held a motor at 1853 us, 1855 computed, for 11 s after a crash): an output
    still at 2 us inside it is at the limit; 10 us inside it is inside the range, and frozen."""
    e = QUAD.esc
    ceil = e.pwm_min + e.spin_max * (e.pwm_max - e.pwm_min)
    res = simulate_flight(QUAD, SimConfig(seed=6, manoeuvre="moderate"), 12.0, 200.0, 50.0)
    hold = (res.servo_t > 6.0) & (res.servo_t < 8.0)
    texts = {}
    for inside_us in (2, 10):
        a = arrays(res)
        a.servo[hold, 1] = ceil - inside_us
        texts[inside_us] = [x.text for x in command_alerts(Detector(QUAD).run_arrays(a))]
    assert texts[2] == [], texts
    assert texts[10] and texts[10][0] == f"FDI: motor 2 output frozen at {round(ceil - 10)} us", texts
