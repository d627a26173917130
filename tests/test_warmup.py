"""The slow test's level at take-off.  Two seconds of learning see only about two
independent values of a 1 s low-passed residual, and its spread about their own mean
misses the trim's error, which the test meets as soon as learning ends.  The level
learned must be the level flown with, or the strongest gusts of the first seconds after
learning read as a small loss."""

from dataclasses import replace

import numpy as np
import pytest

from mavfdi.bench import Scenario, simulate
from mavfdi.monitor import Detector
from mavfdi.samples import SampleArrays
from mavfdi.tuning import Tuning

from .test_cusum import alarm_runs
from .test_monitor import flight


def upto(arrays: SampleArrays, t_s: float) -> SampleArrays:
    g = arrays.gyro_t <= t_s
    s = arrays.servo_t <= t_s
    return SampleArrays(arrays.gyro_t[g], arrays.gyro[g], arrays.servo_t[s], arrays.servo[s])


def test_the_slow_level_learned_at_take_off_is_the_level_met_later():
    # eight hovers in 0.12 N m gusts: sigma of the slow residual as learned when the
    # test starts, against the running level after 40 s of healthy flight
    tn = Tuning()
    ratios = []
    for seed in range(8):
        veh, arrays = flight(seed=seed, disturbance_nm=0.12, manoeuvre="hover", duration=40.0)
        early = Detector(veh, tn).run_arrays(upto(arrays, tn.settle_s + tn.learn_s + 0.05)).state("var_s")
        late = Detector(veh, tn).run_arrays(arrays).state("var_s")
        ratios.append(np.sqrt(early / late))
    ratios = np.array(ratios)
    # the spread about the window's own mean alone reads a median of 0.5-0.65 here
    assert 0.8 <= np.median(ratios) <= 1.3, np.round(ratios, 2)
    assert ratios.min() >= 0.3, np.round(ratios, 2)


# Two fault-free hovers of bench accuracy's long sets in gusts near the top of its range,
# cut to 12 s; each raised a false alarm 3.5-5 s after learning ended when the level
# was the window's spread alone (6.4 s and 7.8 s).
HOVERS = [
    dict(seed=31000408, gyro_noise=0.002, disturbance_nm=0.1431, lag_s=0.0034, cg_offset_m=(0.0, 0.0, 0.0),
         mismatch=False),
    dict(seed=48000308, gyro_noise=0.01, disturbance_nm=0.1242, lag_s=0.0316, cg_offset_m=(-0.0094, 0.0, 0.0),
         mismatch=True),
]


def hover(kw, **changes) -> Scenario:
    sc = Scenario(index=0, frame="quad-x-450", rotor=None, f=1.0, onset_s=0.0, duration_s=12.0, gyro_hz=200.0,
                  servo_hz=50.0, manoeuvre="hover", loss=0.0, jitter_s=0.0, battery_sag=0.0, **kw)
    return replace(sc, **changes)


@pytest.mark.parametrize("kw", HOVERS, ids=[str(k["seed"]) for k in HOVERS])
def test_gusts_just_after_learning_raise_no_alarm(kw):
    veh, arrays = simulate(hover(kw))
    h = Detector(veh, Tuning()).run_arrays(arrays).history.arrays()
    assert alarm_runs(h) == []


@pytest.mark.parametrize("kw", HOVERS, ids=[str(k["seed"]) for k in HOVERS])
def test_a_loss_in_the_same_gusts_is_still_found(kw):
    # the same flights with a 30 % loss of motor 3 from 6 s, 3 s after learning ended
    veh, arrays = simulate(hover(kw, rotor=3, f=0.7, onset_s=6.0))
    runs = alarm_runs(Detector(veh, Tuning()).run_arrays(arrays).history.arrays())
    assert runs, "missed"
    start, _, motor = runs[0]
    assert motor == 3
    assert 6.0 <= start <= 6.5


def test_f_hat_is_sized_against_the_trim_of_the_whole_healthy_flight():
    # a 30 % loss of motor 2 in 0.136 N m gusts, 2.7 s after learning ended (a flight of
    # bench accuracy's long set at 25/10 Hz).  The test's trim is still mostly the mean
    # of the first learn_s, 0.03 N m off in roll; f-hat's own trim is the running mean of
    # every quiet healthy second
    sc = Scenario(index=0, seed=30000151, frame="quad-x-450", rotor=2, f=0.7, onset_s=5.693536326996607,
                  duration_s=11.693536326996607, gyro_hz=25.0, servo_hz=10.0, gyro_noise=0.01,
                  disturbance_nm=0.13618141098328282, lag_s=0.031994615027399614, manoeuvre="moderate", loss=0.0,
                  jitter_s=0.0, cg_offset_m=(0.0, 0.0, 0.0), mismatch=False, battery_sag=0.0)
    veh, arrays = simulate(sc)
    err = {}
    for gate in (0.0, Tuning().trim_f_gate):      # 0: f-hat's trim held at the first learn_s
        h = Detector(veh, Tuning(trim_f_gate=gate)).run_arrays(arrays).history.arrays()
        late = h["t_s"] >= sc.onset_s + 1.0
        err[gate] = abs(float(h["f_hat"][late, 1].mean()) - sc.f)
    assert err[Tuning().trim_f_gate] < 0.022 < err[0.0], err
