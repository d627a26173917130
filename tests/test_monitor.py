"""The Detector: live (sample by sample) and batch (compiled loop) run the same steps.

Agreement holds by construction (one compiled source); these tests check the
two drivers around it (merge order, events, counters, alerts) on a few flights
under randomly perturbed tuning, and that tuning reaches the steps by name.
"""

from dataclasses import fields, replace

import numpy as np
import pytest

from mavfdi.isolation import STATUS_CODES, Status
from mavfdi.monitor import (ROW_FIELDS, ROW_ROTOR, Detector, Step, history_columns, row_layout, row_tail,
                            row_width)
from mavfdi.samples import ArmedSample, ClockReset, ParamSample, SampleArrays
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.tuning import RANGES, Tuning, tuning_record
from mavfdi.vehicle import load_vehicle

KEYS = ROW_FIELDS


def flight(frame="quad-x-450", rates=(200.0, 50.0), duration=14.0, lag=0.02, **cfg):
    veh = replace(load_vehicle(frame), time_constant_s=lag)
    r = simulate_flight(veh, SimConfig(**cfg), duration_s=duration, gyro_rate_hz=rates[0], servo_rate_hz=rates[1])
    return veh, SampleArrays(r.gyro_t, r.gyro.copy(), r.servo_t, r.servo.copy())


def perturbed(seed: int) -> Tuning:
    """Every tuning field scaled by a seeded factor in [0.75, 1.35], kept in its range."""
    rng = np.random.default_rng(seed)
    base = Tuning()
    ch = {}
    for f in fields(Tuning):
        v = getattr(base, f.name) * rng.uniform(0.75, 1.35)
        lo, hi = RANGES.get(f.name, (0.0, np.inf))
        ch[f.name] = float(min(max(v, lo), hi))
    return base.with_(**ch)


def compare(veh, arrays, tuning=None, observer="adaptive-stw", params=None):
    live = Detector(veh, tuning, observer=observer, observer_params=params).run(arrays.iter_samples())
    batch = Detector(veh, tuning, observer=observer, observer_params=params).run_arrays(arrays)
    ref, got = live.history.arrays(), batch.history.arrays()
    assert len(got["t_s"]) == len(ref["t_s"]) > 0
    for k in KEYS:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)
    assert batch.counters.as_dict() == live.counters.as_dict()
    assert [a.to_json() for a in batch.alerts] == [a.to_json() for a in live.alerts]
    return ref, live


def codes(*names):
    return {STATUS_CODES[Status(n)] for n in names}


@pytest.mark.parametrize("seed", [11, 12])
def test_live_and_batch_agree_on_a_faulty_flight_under_perturbed_tuning(seed):
    veh, a = flight("quad-plus-450", (50.0, 25.0), fault_rotor=3, fault_f=0.4, fault_onset_s=7.0, seed=seed,
                    manoeuvre="moderate")
    ref, live = compare(veh, a, perturbed(seed))
    assert STATUS_CODES[Status.FAULT] in set(ref["status"])
    assert any(al.severity == "CRITICAL" and al.rotor == 3 for al in live.alerts)


def test_live_and_batch_agree_through_gaps_disarms_nan_resets_and_params():
    veh, a = flight(seed=4, fault_rotor=2, fault_f=0.25, fault_onset_s=12.0, duration=18.0)
    a.gyro[100:110, 1] = np.nan                                    # dropped samples
    a.servo[(a.servo_t > 3.0) & (a.servo_t < 3.3)] = 0            # PWM 0: disarmed
    keep = (a.gyro_t < 2.0) | (a.gyro_t > 2.8)                    # a gyro gap: stale
    a = SampleArrays(a.gyro_t[keep], a.gyro[keep], a.servo_t, a.servo)
    a.events = [ArmedSample(4.0, False), ArmedSample(4.5, True), ParamSample(5.0, "MOT_THST_EXPO", 0.6),
                ParamSample(5.1, "MOT_PWM_MIN", 0.0), ParamSample(5.2, "FOO", 1.0),
                ParamSample(5.3, "MOT_SPIN_MAX", 0.1), ClockReset(6.0, "test")]
    ref, live = compare(veh, a, perturbed(3))
    assert codes("disarmed", "stale", "fault") <= set(ref["status"])
    c = live.counters
    assert c.gyro_dropped_nonfinite == 10 and c.resets >= 3
    assert live.params_applied == {"MOT_THST_EXPO": 0.6}        # PWM_MIN 0 and SPIN_MAX < SPIN_MIN refused


def test_live_and_batch_agree_at_low_rate():
    veh, a = flight(rates=(8.0, 4.0), duration=6.0, seed=1)
    ref, _ = compare(veh, a)
    assert STATUS_CODES[Status.LOW_RATE] in set(ref["status"])


def test_baseline_observers_run_in_the_same_steps():
    veh, a = flight(rates=(50.0, 25.0), seed=6, fault_rotor=4, fault_f=0.5, fault_onset_s=7.0)
    lin, _ = compare(veh, a, observer="linear-eso", params={"linear_omega_o": 12.0})
    fix, _ = compare(veh, a, observer="fixed-stw", params={"fixed_L": 500.0})
    np.testing.assert_allclose(lin["k"], 24.0)                    # beta1 = 2 omega_o
    np.testing.assert_allclose(fix["l"], 550.0)                   # Levant: l = 1.1 L
    with pytest.raises(ValueError, match="unknown observer"):
        Detector(veh, observer="kalman")


def test_tuning_reaches_the_steps_by_name():
    t = perturbed(7)
    rec = tuning_record(t)
    assert rec.dtype.names == tuple(f.name for f in fields(Tuning))
    for f in fields(Tuning):
        assert rec[f.name][0] == getattr(t, f.name)


def test_clear_time_is_the_one_that_clears_a_fault():
    """A short fault (the rotor recovers): the alarm holds for clear_s after the
    residual is back under the threshold, whatever settle_s is."""
    veh, a = flight(seed=8, fault_rotor=1, fault_f=0.5, fault_onset_s=8.0, duration=16.0)
    _, b = flight(seed=8, fault_rotor=1, fault_f=1.0, fault_onset_s=8.0, duration=16.0)   # the same, healthy
    # splice: faulty from 8 s to 10 s, healthy after (the same seed flies the same gusts)
    m = a.gyro_t >= 10.0
    a.gyro[m] = b.gyro[m]
    a.servo[a.servo_t >= 10.0] = b.servo[b.servo_t >= 10.0]
    ends = {}
    for clear_s in (0.5, 2.0):
        h = Detector(veh, Tuning(clear_s=clear_s, settle_s=1.0)).run_arrays(a).history.arrays()
        alarm = np.isin(h["status"], list(codes("fault", "ambiguous")))
        assert alarm.any()
        ends[clear_s] = h["t_s"][np.flatnonzero(alarm)[-1]]
    assert ends[2.0] - ends[0.5] == pytest.approx(1.5, abs=0.3)


def test_tuning_outside_its_range_is_refused():
    with pytest.raises(ValueError, match="baseline_tau_s"):
        Tuning(baseline_tau_s=0.0)
    with pytest.raises(ValueError, match="min_loss"):
        Tuning(min_loss=1.5)


@pytest.mark.parametrize("n", [4, 6, 8, 12])
def test_history_row_layout_covers_the_row_once(n):
    """Every field of a history row has its own positions, and together they fill the row."""
    used = []
    for name in ROW_FIELDS:
        where = row_layout(n)[name]
        used += list(range(row_width(n)))[where] if isinstance(where, slice) else [where]
    assert sorted(used) == list(range(row_width(n)))
    assert row_layout(n)["f_hat"] == slice(5, row_tail(n))


def test_a_step_reads_its_row_by_name():
    veh, a = flight(fault_rotor=2, fault_f=0.5, fault_onset_s=8.0, duration=10.0, seed=3)
    det = Detector(veh).run_arrays(a)
    h = det.history.arrays()
    last = det.last
    assert last.rotor == 2 == int(det.last_row[ROW_ROTOR]) == h["rotor"][-1]
    one = history_columns(det.last_row, veh.n_motors)
    for name in ROW_FIELDS:
        assert np.array_equal(one[name], h[name][-1], equal_nan=True), name
    again = Step.from_row(det.last_row, veh.n_motors)
    assert (again.t_s, again.status, again.z, again.f_sigma) == (last.t_s, last.status, last.z, last.f_sigma)
    assert last.status.value == "fault" and last.t_s == h["t_s"][-1] and last.z == h["z"][-1]
    assert np.array_equal(last.f_hat, h["f_hat"][-1]) and np.array_equal(det.f_hat, h["f_hat"][-1])
    assert np.array_equal(last.z_axis, h["z_axis"][-1]) and last.alt_rotor == h["alt_rotor"][-1]
