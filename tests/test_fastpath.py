"""The numba fast path reproduces the Python Detector step for step (to 1e-9)."""

from dataclasses import replace

import numpy as np
import pytest

from mavfdi import fastpath
from mavfdi.baselines import FixedSTESO, LinearESO
from mavfdi.isolation import STATUS_CODES, Status
from mavfdi.monitor import Detector
from mavfdi.samples import ArmedSample, ClockReset, ParamSample, SampleArrays
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.vehicle import load_vehicle

KEYS = ("t_s", "status", "rotor", "z", "f_sigma", "f_hat", "w", "k", "l", "eps", "z_axis", "alt_rotor")


def flight(frame="quad-x-450", rates=(200.0, 50.0), duration=14.0, lag=0.02, **cfg):
    veh = replace(load_vehicle(frame), time_constant_s=lag)
    r = simulate_flight(veh, SimConfig(**cfg), duration_s=duration, gyro_rate_hz=rates[0], servo_rate_hz=rates[1],
                        jitter_s=cfg.pop("jitter", 0.0) if False else 0.0)
    return veh, SampleArrays(r.gyro_t, r.gyro.copy(), r.servo_t, r.servo.copy())


def compare(veh, arrays, observer="adaptive-stw", params=None, factory=None):
    det = Detector(veh, observer_factory=factory).run(arrays.iter_samples())
    ref = det.history.arrays()
    fast = fastpath.run(veh, None, arrays, observer=observer, params=params)
    got = fast.history
    assert len(got["t_s"]) == len(ref["t_s"]) > 0
    for k in KEYS:
        np.testing.assert_allclose(got[k], ref[k], rtol=0, atol=1e-9, equal_nan=True, err_msg=k)
    c = det.counters
    assert fast.counters == {"gyro": c.gyro, "servo": c.servo, "gyro_dropped_nonfinite": c.gyro_dropped_nonfinite,
                             "gyro_dropped_order": c.gyro_dropped_order, "resets": c.resets}
    assert [a.to_json() for a in fast.alerts] == [a.to_json() for a in det.alerts]
    return ref


def codes(*names):
    return {STATUS_CODES[Status(n)] for n in names}


def test_healthy_flight_manoeuvring():
    veh, a = flight(manoeuvre="aggressive", seed=3, disturbance_nm=0.1)
    ref = compare(veh, a)
    assert codes("healthy") <= set(ref["status"])


@pytest.mark.parametrize("frame,rates", [("quad-x-450", (50.0, 25.0)), ("quad-plus-450", (25.0, 10.0))])
def test_faulty_flight(frame, rates):
    veh, a = flight(frame, rates, fault_rotor=3, fault_f=0.4, fault_onset_s=7.0, seed=5, manoeuvre="moderate")
    ref = compare(veh, a)
    assert STATUS_CODES[Status.FAULT] in set(ref["status"])


def test_low_rate_and_stale_gap():
    veh, a = flight(rates=(8.0, 4.0), duration=6.0, seed=1)
    ref = compare(veh, a)
    assert STATUS_CODES[Status.LOW_RATE] in set(ref["status"])
    veh, a = flight(seed=2, fault_rotor=1, fault_f=0.5, fault_onset_s=10.0)
    keep = (a.gyro_t < 5.0) | (a.gyro_t > 6.0)                    # a 1 s gyro gap
    a = SampleArrays(a.gyro_t[keep], a.gyro[keep], a.servo_t, a.servo)
    ref = compare(veh, a)
    assert STATUS_CODES[Status.STALE] in set(ref["status"])


def test_disarm_pwm_zero_nan_gyro_clock_reset_and_params():
    veh, a = flight(seed=4, fault_rotor=2, fault_f=0.3, fault_onset_s=11.0, duration=16.0)
    a.gyro[100:110, 1] = np.nan                                    # dropped samples
    a.servo[(a.servo_t > 3.0) & (a.servo_t < 3.3)] = 0            # PWM 0: disarmed
    a.events = [ArmedSample(4.0, False), ArmedSample(4.5, True), ParamSample(5.0, "MOT_THST_EXPO", 0.6),
                ParamSample(5.1, "MOT_PWM_MIN", 0.0), ParamSample(5.2, "FOO", 1.0),
                ParamSample(5.3, "MOT_SPIN_MAX", 0.1), ClockReset(6.0, "test")]
    ref = compare(veh, a)
    assert codes("disarmed", "stale", "fault") <= set(ref["status"])


def test_baseline_observers_in_the_same_kernel():
    veh, a = flight(rates=(50.0, 25.0), seed=6, fault_rotor=4, fault_f=0.5, fault_onset_s=7.0)
    compare(veh, a, "linear-eso", {"linear_omega_o": 12.0}, lambda tn: LinearESO(12.0))
    compare(veh, a, "fixed-stw", {"fixed_L": 500.0}, lambda tn: FixedSTESO.levant(500.0))
