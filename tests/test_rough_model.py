"""A rough model (no vehicle file) raises CRITICAL only where the body
corroborates the loss, and a healthy rotor's f-hat stays out of fault territory while
another one fails.

The trim drift below is what a real ArduCopter log shows with the preset model: the
commanded roll/pitch torque moves by tenths of a N m for seconds (forward flight,
wind) while the body does not move.  Here it is made by adding a slow PWM offset to
two motors' recorded commands after the flight was simulated: the commands change,
the body (the gyro) does not.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mavfdi.monitor import Detector
from mavfdi.samples import SampleArrays
from mavfdi.sim.plant import SimConfig, simulate_flight
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi
from tests.support.flight_logs import write_bin

REPO = Path(__file__).resolve().parents[1]
ALARM = (2, 3)  # fault, ambiguous


def _drifting_commands(res, t0=20.0, ramp_s=3.0, hold_s=10.0, us=80.0):
    """The flight's servo commands with +us on motors 1 and 3 (a roll trim in an X
    frame) ramped in after t0 and held: commanded torque the body never shows."""
    servo = res.servo.copy()
    t = res.servo_t
    k = np.clip((t - t0) / ramp_s, 0.0, 1.0) * (t < t0 + ramp_s + hold_s)
    ch = res.vehicle.servo_channels
    for m in (0, 2):
        servo[:, ch[m]] = servo[:, ch[m]] + np.round(us * k).astype(servo.dtype)
    return servo


@pytest.fixture(scope="module")
def drift_flight():
    veh = load_vehicle("quad-x-450")
    res = simulate_flight(veh, SimConfig(manoeuvre="moderate", seed=5), duration_s=40.0,
                          gyro_rate_hz=50.0, servo_rate_hz=50.0)
    return veh, res, _drifting_commands(res)


def _alarms(veh, res, servo, source):
    arr = SampleArrays(res.gyro_t, res.gyro, res.servo_t, servo)
    h = Detector(replace(veh, source=source), Tuning()).run_arrays(arr).history.arrays()
    return h, np.isin(h["status"], ALARM)


def test_a_trim_drift_the_body_never_shows_is_a_fault_to_a_trusted_model_but_not_to_a_rough_one(drift_flight):
    veh, res, servo = drift_flight
    # With the user's own file the model is trusted: commands that rise with no
    # body response are what a loss in closed loop looks like, so this is flagged
    # (the check below could fail).
    _, alarm_file = _alarms(veh, res, servo, "file")
    assert alarm_file.any()
    # The same data with no vehicle file: nothing corroborates it, no fault.
    h, alarm_rough = _alarms(veh, res, servo, "default")
    assert not alarm_rough.any()
    assert (h["status"] == 0).sum() > 0.5 * len(h["status"])   # and it was judging, not blind


@pytest.mark.parametrize("rotor,f,rates,manoeuvre", [(3, 0.5, (50.0, 25.0), "moderate"),
                                                      (2, 0.7, (200.0, 50.0), "aggressive"),
                                                      (1, 0.0, (50.0, 25.0), "hover")])
def test_a_real_loss_is_still_named_and_sized_on_a_rough_model(rotor, f, rates, manoeuvre):
    veh = load_vehicle("quad-x-450")
    cfg = SimConfig(fault_rotor=rotor, fault_f=f, fault_onset_s=12.0, manoeuvre=manoeuvre, seed=21 + rotor)
    res = simulate_flight(veh, cfg, duration_s=18.0, gyro_rate_hz=rates[0], servo_rate_hz=rates[1])
    h, alarm = _alarms(veh, res, res.servo, "default")
    t = h["t_s"]
    assert not alarm[t < 12.0].any()
    first = np.flatnonzero(alarm & (t >= 12.0))
    assert first.size and t[first[0]] - 12.0 < 0.6
    assert h["status"][first[0]] == 2 and h["rotor"][first[0]] == rotor
    late = t > t[-1] - 2.0
    assert abs(np.median(h["f_hat"][late, rotor - 1]) - f) < 0.08


@pytest.mark.parametrize("rotor,f,rates", [(2, 0.25, (200.0, 50.0)), (3, 0.25, (25.0, 10.0)),
                                           (2, 0.5, (200.0, 50.0))])
def test_healthy_rotors_stay_out_of_fault_territory_while_another_fails(rotor, f, rates):
    veh = load_vehicle("quad-x-450")
    cfg = SimConfig(fault_rotor=rotor, fault_f=f, fault_onset_s=8.0, manoeuvre="hover", seed=40 + rotor)
    res = simulate_flight(veh, cfg, duration_s=16.0, gyro_rate_hz=rates[0], servo_rate_hz=rates[1])
    h, _ = _alarms(veh, res, res.servo, "file")
    late = h["t_s"] >= 8.5
    assert np.all(h["status"][late] == 2) and np.all(h["rotor"][late] == rotor)
    others = [i for i in range(4) if i != rotor - 1]
    assert h["f_hat"][late][:, others].min() >= 1.0 - Tuning().min_loss
    assert abs(np.median(h["f_hat"][late, rotor - 1]) - f) < 0.06


def test_analyze_without_a_vehicle_file_says_the_model_is_rough_and_stays_quiet(drift_flight, tmp_path):
    veh, res, servo = drift_flight
    log = write_bin(tmp_path / "drift.bin", replace(res, servo=servo), {"MOT_PWM_MIN": 1000.0, "MOT_PWM_MAX": 2000.0})
    out = tmp_path / "r.json"
    p = run_mavfdi("analyze", log, "--json", out, cwd=REPO)
    assert p.returncode == 0, p.stderr
    r = json.loads(out.read_text())
    assert r["vehicle"]["from"] == "default"
    assert r["vehicle"]["model"] == "rough"
    assert not [a for a in r["alerts"] if a["severity"] == "CRITICAL"]
    assert r["verdict"]["status"] == "healthy"
    assert "rough" in p.stdout
