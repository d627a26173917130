"""An output at a limit of its range, or a swinging mixer (Tuning.persist_servo_samples,
servo_limit_frac, servo_swing_frac, limit_waive_ratio).  Between SERVO_OUTPUT_RAW samples
the model runs on the last command.  When an output sits at spin_min or spin_max the
mixer's wish for it is cut off, and it can leave the limit at any moment; when the
outputs swing by a third of their range from sample to sample, the commands between two
samples differ from both by as much.  The body's torque then changes with no command to
explain it until the next sample, which at 10 Hz is up to 0.1 s away."""

import numpy as np
import pytest

from mavfdi.bench import CommandScenario, Scenario, make_command_scenarios, simulate_command
from mavfdi.monitor import Detector
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

from .test_cusum import alarm_runs


def saturating(seed: int, **kw) -> CommandScenario:
    """An aggressive quad + flight of bench accuracy's command-fault set, flown with the plain
    saturating mixer at 25/10 Hz with 5 % of the messages lost."""
    base = dict(index=0, seed=seed, frame="quad-plus-450", rotor=None, f=1.0, onset_s=0.0, duration_s=120.0,
                gyro_hz=25.0, servo_hz=10.0, gyro_noise=0.002, disturbance_nm=0.0292, lag_s=0.0036,
                manoeuvre="aggressive", loss=0.05, jitter_s=0.002, cg_offset_m=(0.0, 0.0, 0.0), mismatch=False,
                battery_sag=0.0)
    base.update(kw)
    return CommandScenario(Scenario(**base), "total_loss_saturating" if base["rotor"] else None, "saturating")


def test_an_output_leaving_its_limit_between_samples_is_not_a_loss():
    # fault-free: at 88.86 s motor 2 leaves spin_min while the last sample (88.80 s) still
    # shows motors 1 and 2 there; the roll torque jumps by 0.15-0.2 N m for the 0.04 s until
    # the next sample, and the fast test reads z 8
    # (the 89.0 s sample is lost too; the gap check held only a command over 0.23 s old
    # when it counted in the rate meter's mean interval, servo_typical_n = 0, as it did
    # when the rule was made; counted in the nominal interval it holds this alarm alone)
    veh, arrays, _ = simulate_command(saturating(2043000602))
    runs = {k: alarm_runs(Detector(veh, Tuning(**kw)).run_arrays(arrays).history.arrays()) for k, kw in {
        "without": dict(persist_servo_samples=0.0, servo_typical_n=0.0),
        "rule": dict(servo_typical_n=0.0), "gap": dict(persist_servo_samples=0.0), "shipped": {}}.items()}
    assert len(runs["without"]) == 1 and 88.8 < runs["without"][0][0] < 89.1, runs
    assert runs["rule"] == runs["gap"] == runs["shipped"] == [], runs


@pytest.mark.parametrize("rotor", [1, 3])
def test_a_total_loss_under_the_saturating_mixer_is_still_found_promptly(rotor):
    # the mixer drives rotors to their limits after a total loss: the rule must not hold
    # the loss itself back by more than a servo interval
    veh, arrays, _ = simulate_command(saturating(2043000100 + rotor, rotor=rotor, f=0.0, onset_s=7.0,
                                                 duration_s=13.0))
    delays = []
    for tn in (Tuning(persist_servo_samples=0.0), Tuning()):
        runs = alarm_runs(Detector(veh, tn).run_arrays(arrays).history.arrays())
        assert runs and runs[0][2] == rotor, runs
        delays.append(runs[0][0] - 7.0)
    assert 0.0 <= delays[1] <= delays[0] + 0.1 and delays[1] < 0.5, delays


def test_the_detector_marks_a_servo_sample_with_an_output_at_a_limit():
    veh = load_vehicle("quad-x-450")
    esc = veh.esc
    lo = esc.pwm_min + (esc.pwm_max - esc.pwm_min) * esc.spin_min
    hi = esc.pwm_min + (esc.pwm_max - esc.pwm_min) * esc.spin_max
    det = Detector(veh, Tuning(servo_swing_frac=2.0))        # the limits alone
    pwm = np.zeros(16)
    for t, outs, expect in [(0.0, [1500] * 4, False), (0.1, [lo, 1500, 1500, 1500], True),
                            (0.2, [1500, 1500, hi + 5, 1500], True), (0.3, [lo + 40, 1500, 1500, hi - 40], False)]:
        pwm[veh.servo_channels] = outs
        det.feed_servo(t, pwm)
        assert det.state("servo_lim") is expect, (t, outs)


def test_the_detector_marks_a_swinging_mixer_but_not_one_step_from_steady_flight():
    veh = load_vehicle("quad-x-450")
    esc = veh.esc
    span = (esc.pwm_max - esc.pwm_min) * (esc.spin_max - esc.spin_min)
    lo = esc.pwm_min + (esc.pwm_max - esc.pwm_min) * esc.spin_min
    step = 0.35 * span                                        # over servo_swing_frac = 0.3
    det = Detector(veh)
    pwm = np.zeros(16)
    for t, outs, expect in [
            (0.0, [1500] * 4, False),
            (0.1, [1500] * 4, False),
            (0.2, [1500 + step, 1500, 1500 - step, 1500], False),   # one big step: a correction
            (0.3, [1500, 1500, 1500, 1500], True),                  # the step into 0.2 was big
            (0.4, [1500, 1500, 1500, 1500], True),                  # the step into 0.3 was too
            (0.5, [1500, 1500, 1500, 1500], False),                 # steady again
            (0.6, [1500, 1500, 1500, lo], True),                    # at a limit
            (0.7, [1500, 1500, 1500, lo + step], True),             # a big step off the limit
            (0.8, [1500, 1500, 1500, lo + step + 10], True),        # the step before was big
            (0.9, [1500, 1500, 1500, lo + step + 20], False)]:
        pwm[veh.servo_channels] = outs
        det.feed_servo(t, pwm)
        assert det.state("servo_lim") is expect, (t, outs)


@pytest.mark.parametrize("fs, t_alarm", [(2052000569, 12.36), (2061000584, 21.36)])
def test_a_swinging_mixer_between_samples_is_not_a_loss(fs, t_alarm):
    # fault-free aggressive quad + flights with the saturating mixer at 25/10 Hz: the outputs
    # swing by 0.3-0.45 of their range from one 10 Hz sample to the next (one had been at
    # spin_min), and the model's held command left a pitch residual of z 9-10 for one sample
    sc = next(s for s in make_command_scenarios((fs - 2_000_000_000) // 1_000_000, False, True)
              if s.base.seed == fs)
    assert sc.kind is None and sc.mixer == "saturating" and sc.base.servo_hz == 10.0
    # (as the rule was made: the gap check in the rate meter's mean interval; counted in the
    # nominal interval it holds 2052000569 alone, whose 12.4 s sample is lost, not 2061000584)
    veh, arrays, _ = simulate_command(sc)
    without = alarm_runs(Detector(veh, Tuning(servo_swing_frac=2.0, servo_typical_n=0.0)).run_arrays(arrays)
                         .history.arrays())
    assert len(without) == 1 and abs(without[0][0] - t_alarm) < 0.1, without
    assert alarm_runs(Detector(veh, Tuning(servo_typical_n=0.0)).run_arrays(arrays).history.arrays()) == []
    assert alarm_runs(Detector(veh, Tuning()).run_arrays(arrays).history.arrays()) == []


def test_overwhelming_evidence_is_not_held_by_the_limit_rule():
    # the total loss of motor 1 in the aggressive saturating flight: the mixer swings as it
    # corrects, and without the waiver the loss waits two more 10 Hz samples
    veh, arrays, _ = simulate_command(saturating(2043000101, rotor=1, f=0.0, onset_s=7.0, duration_s=13.0))
    delays = [alarm_runs(Detector(veh, tn).run_arrays(arrays).history.arrays())[0][0] - 7.0
              for tn in (Tuning(), Tuning(limit_waive_ratio=100.0))]
    assert delays[0] < 0.2 and delays[1] > delays[0] + 0.1, delays


@pytest.mark.parametrize("key, bad", [("persist_servo_samples", -1.0), ("persist_servo_samples", 11.0),
                                      ("servo_limit_frac", 0.6), ("servo_swing_frac", 0.0),
                                      ("limit_waive_ratio", 0.5)])
def test_limit_settings_outside_their_range_are_refused(key, bad):
    with pytest.raises(ValueError, match=key):
        Tuning(**{key: bad})
