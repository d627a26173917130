"""The detector against a vehicle whose trim wanders: drift is learned and allowed for,
an abrupt loss is still named at once."""

from __future__ import annotations

import numpy as np
import pytest

from mavfdi.isolation import STATUS_CODES, Status
from mavfdi.monitor import Detector
from mavfdi.samples import SampleArrays
from mavfdi.sim.plant import N_SERVO, Plant, SimConfig, simulate_flight, with_variability
from mavfdi.tuning import Tuning
from mavfdi.vehicle import DEFAULT_VEHICLE, load_vehicle

VEH = load_vehicle(DEFAULT_VEHICLE)
ALARM = (STATUS_CODES[Status.FAULT], STATUS_CODES[Status.AMBIGUOUS])


def _sample(veh, recs, gyro_hz: float, servo_hz: float, seed: int) -> SampleArrays:
    """Telemetry of the plant's steps as simulate_flight samples it (zero-order hold)."""
    t = np.concatenate([r.t for r in recs])
    omega = np.vstack([r.omega for r in recs])
    pwm = np.vstack([r.pwm_us for r in recs])
    rng = np.random.default_rng(seed)
    gt = np.arange(1, int(t[-1] * gyro_hz) + 1) / gyro_hz
    st = np.arange(1, int(t[-1] * servo_hz) + 1) / servo_hz
    gi = np.clip(np.searchsorted(t, gt + 1e-9, side="right") - 1, 0, len(t) - 1)
    si = np.clip(np.searchsorted(t, st + 1e-9, side="right") - 1, 0, len(t) - 1)
    servo = np.zeros((len(st), N_SERVO), dtype=np.int64)
    servo[:, veh.servo_channels] = pwm[si].astype(np.int64)
    return SampleArrays(gt, omega[gi] + rng.normal(0.0, 0.005, (len(gt), 3)), st, servo)


def _alarms(arrays, tuning=None):
    h = Detector(VEH, tuning or Tuning()).run_arrays(arrays).history.arrays()
    a = np.isin(h["status"], ALARM)
    on = a & ~np.r_[False, a[:-1]]
    return h["t_s"][on], h["rotor"][on]


@pytest.mark.parametrize("rates", [(50.0, 25.0), (25.0, 10.0)])
def test_a_slow_5_percent_drift_never_alarms_and_a_30_percent_step_does_on_the_same_flight(rates):
    cfg = with_variability(SimConfig(seed=11, disturbance_nm=0.05), "real-like")
    plant = Plant(VEH, cfg)
    recs = [plant.advance_to(10.0)]
    plant.set_fault(1, 0.95, onset_s=10.0, ramp_s=40.0)       # motor 1 loses 5 % over 40 s
    recs.append(plant.advance_to(70.0))
    plant.set_fault(1, 0.65, onset_s=70.0)                    # then 30 % more at once
    recs.append(plant.advance_to(78.0))
    t, rotor = _alarms(_sample(VEH, recs, *rates, seed=1))
    assert len(t) and t[0] >= 70.0, t                          # nothing during the drift
    assert rotor[0] == 1 and t[0] - 70.0 <= (1.5 if rates[1] < 20 else 1.0), (t, rotor)


def test_the_detector_learns_how_far_the_vehicle_wanders():
    def spread(variability: str) -> dict:
        cfg = with_variability(SimConfig(seed=21, disturbance_nm=0.05), variability)
        r = simulate_flight(VEH, cfg, duration_s=150.0, gyro_rate_hz=50.0, servo_rate_hz=25.0)
        det = Detector(VEH, Tuning()).run_arrays(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo))
        return det.trim_spread

    steady, wandering = spread("none"), spread("real-like")
    assert steady["prior_weight"] < 0.5 and wandering["prior_weight"] < 0.5
    # the prior (0.029 on this quad) gives way to what each vehicle does
    assert max(steady["motor_f_sd"]) < 0.8 * min(wandering["motor_f_sd"]), (steady, wandering)
    assert wandering["time_scale_s"] is not None and 3.0 < wandering["time_scale_s"] < 120.0


def test_without_the_drift_allowance_a_wandering_trim_alarms():
    # the allowance is what keeps this healthy real-like flight quiet (the test can fail)
    cfg = with_variability(SimConfig(seed=31, disturbance_nm=0.05), "real-like")
    r = simulate_flight(VEH, cfg, duration_s=90.0, gyro_rate_hz=50.0, servo_rate_hz=25.0)
    arrays = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    off = Tuning(drift_k=0.0, drift_k_fast=0.0, drift_prior_frac=0.0, drift_prior_yaw_frac=0.0)
    assert len(_alarms(arrays, off)[0]) > 0
    assert len(_alarms(arrays)[0]) == 0


def _real_like_flights(seeds, duration=80.0, rates=(25.0, 10.0)):
    out = []
    for k, seed in enumerate(seeds):
        cfg = with_variability(SimConfig(seed=seed, manoeuvre="hover" if k % 2 == 0 else "moderate"), "real-like")
        r = simulate_flight(VEH, cfg, duration_s=duration, gyro_rate_hz=rates[0], servo_rate_hz=rates[1])
        out.append(SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo))
    return out


def test_calibrate_accepts_healthy_flights_whose_trim_wanders_and_its_vehicle_stays_quiet():
    import tomllib

    from mavfdi.calibration import calibrate_arrays
    from mavfdi.vehicle import vehicle_from_dict

    flights = _real_like_flights(range(41, 45))
    for k, a in enumerate(flights):                       # one flight alone is enough to calibrate
        res = calibrate_arrays([a], VEH, names=[f"h{k}"])
        assert res["ok"], res["error"]
    res = calibrate_arrays(flights[:3], VEH, names=["h0", "h1", "h2"])
    assert res["ok"], res["error"]
    spread = np.asarray(res["calibration"]["identified"]["motor_trim"].get("spread")
                        or tomllib.loads(res["vehicle_toml"])["calibration"]["motor_trim_spread"])
    assert (spread >= 0.03).all(), spread                 # flight to flight, not one flight's trim
    cal = vehicle_from_dict(tomllib.loads(res["vehicle_toml"]), "calibrated.toml")
    assert len(_alarms_with(cal, flights[3])) == 0


def _alarms_with(veh, arrays):
    h = Detector(veh, Tuning()).run_arrays(arrays).history.arrays()
    a = np.isin(h["status"], ALARM)
    return h["t_s"][a & ~np.r_[False, a[:-1]]]
