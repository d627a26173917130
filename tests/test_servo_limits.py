"""An output at a limit of its range (Tuning.persist_servo_samples, servo_limit_frac).
Between SERVO_OUTPUT_RAW samples the model runs on the last command.  When an output
sits at spin_min or spin_max the mixer's wish for it is cut off, and it can leave the
limit at any moment: the body's torque then changes with no command to explain it until
the next sample, which at 10 Hz is up to 0.1 s away."""

import numpy as np
import pytest

from mavfdi.bench import CommandScenario, Scenario, simulate_command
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
    veh, arrays, _ = simulate_command(saturating(2043000602))
    without = alarm_runs(Detector(veh, Tuning(persist_servo_samples=0.0)).run_arrays(arrays).history.arrays())
    assert len(without) == 1 and 88.8 < without[0][0] < 89.1, without
    assert alarm_runs(Detector(veh, Tuning()).run_arrays(arrays).history.arrays()) == []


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
    det = Detector(veh)
    pwm = np.zeros(16)
    for t, outs, expect in [(0.0, [1500] * 4, False), (0.1, [lo, 1500, 1500, 1500], True),
                            (0.2, [1500, 1500, hi + 5, 1500], True), (0.3, [lo + 40, 1500, 1500, hi - 40], False)]:
        pwm[veh.servo_channels] = outs
        det.feed_servo(t, pwm)
        assert det.state("servo_lim") is expect, (t, outs)


@pytest.mark.parametrize("key, bad", [("persist_servo_samples", -1.0), ("persist_servo_samples", 11.0),
                                      ("servo_limit_frac", 0.6)])
def test_limit_settings_outside_their_range_are_refused(key, bad):
    with pytest.raises(ValueError, match=key):
        Tuning(**{key: bad})
