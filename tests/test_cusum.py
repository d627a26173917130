"""The slow test's CUSUM (Tuning.cusum_h): a 10 % loss in strong gusts sits at 2-3 sigma
of the slow residual, under z_slow_threshold most of the time; the CUSUM adds up what lies
over its drift.  One simulated hover in 0.12 N m gusts, flown faulty and healthy."""

import numpy as np
import pytest

from mavfdi.monitor import Detector
from mavfdi.tuning import Tuning

from .support.flights import STEADY_TRIM
from .test_monitor import codes, flight

# a 10 % loss is within a real vehicle's trim drift: on this fixed-trim flight the detector is
# told the vehicle holds its trim (the drift it still learns is the gusts' own)
TUNING = Tuning(**STEADY_TRIM)

ONSET = 12.0                   # the slow test's level has settled (tests/test_warmup.py)
RECOVER = ONSET + 7.0
KW = dict(seed=3, disturbance_nm=0.12, manoeuvre="hover", fault_onset_s=ONSET, duration=26.0)


def alarm_runs(h: dict) -> list[tuple[float, float, int]]:
    """(start s, end s, motor) of each fault/ambiguous run."""
    alarm = np.isin(h["status"], list(codes("fault", "ambiguous")))
    idx = np.flatnonzero(alarm)
    if not len(idx):
        return []
    starts = idx[np.r_[True, np.diff(idx) > 1]]
    ends = idx[np.r_[np.diff(idx) > 1, True]]
    return [(float(h["t_s"][s]), float(h["t_s"][e]), int(h["rotor"][s])) for s, e in zip(starts, ends)]


@pytest.fixture(scope="module")
def flights():
    veh, faulty = flight(fault_rotor=2, fault_f=0.9, **KW)
    _, healthy = flight(fault_rotor=2, fault_f=1.0, **KW)     # the same gusts, no loss
    return veh, faulty, healthy


def test_the_cusum_finds_a_ten_percent_loss_that_the_slow_test_misses(flights):
    veh, faulty, _ = flights
    without = Detector(veh, Tuning(cusum_h=0.0, **STEADY_TRIM)).run_arrays(faulty).history.arrays()
    assert alarm_runs(without) == []                  # the fast and slow tests alone: missed
    h = Detector(veh, TUNING).run_arrays(faulty).history.arrays()
    runs = alarm_runs(h)
    assert len(runs) == 1, runs                       # one alarm, held to the end of the flight
    start, end, motor = runs[0]
    assert motor == 2
    assert ONSET < start < ONSET + 5.0
    assert end == pytest.approx(h["t_s"][-1])
    # sized as the loss it is, half a second after the alarm
    i = np.searchsorted(h["t_s"], start + 0.5)
    assert 0.85 <= h["f_hat"][i, 1] <= 0.97
    # the history's z is in the fast test's units: the CUSUM over its line reads z > z_threshold
    j = np.searchsorted(h["t_s"], start)
    assert h["z"][j] >= Tuning().z_threshold


def test_the_cusum_raises_nothing_on_the_same_flight_without_the_loss(flights):
    veh, _, healthy = flights
    h = Detector(veh, TUNING).run_arrays(healthy).history.arrays()
    assert alarm_runs(h) == []


def test_a_loss_the_cusum_declared_clears_when_the_rotor_recovers(flights):
    veh, faulty, healthy = flights
    a = faulty.__class__(faulty.gyro_t, faulty.gyro.copy(), faulty.servo_t, faulty.servo.copy())
    m = a.gyro_t >= RECOVER                          # the rotor recovers
    a.gyro[m] = healthy.gyro[m]
    a.servo[a.servo_t >= RECOVER] = healthy.servo[healthy.servo_t >= RECOVER]
    runs = alarm_runs(Detector(veh, TUNING).run_arrays(a).history.arrays())
    assert len(runs) == 1, runs                       # cleared once, not raised again
    start, end, motor = runs[0]
    assert motor == 2 and start < RECOVER
    # the CUSUM falls from its cap to its threshold at its drift, then clear_s
    tn = Tuning()
    bound = (tn.cusum_cap - 1.0) * tn.cusum_h / tn.cusum_k * tn.slow_tau_s + 2.0 * tn.slow_tau_s + tn.clear_s
    assert RECOVER < end < RECOVER + bound


@pytest.mark.parametrize("key, bad", [("cusum_k", 0.0), ("cusum_cap", 0.5), ("cusum_h", -1.0)])
def test_cusum_settings_outside_their_range_are_refused(key, bad):
    with pytest.raises(ValueError, match=key):
        Tuning(**{key: bad})
