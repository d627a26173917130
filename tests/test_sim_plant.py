"""The simulated plant: flight behaviour, determinism and the batch telemetry API."""

from __future__ import annotations

import numpy as np
import pytest

from mavfdi.sim import Plant, SimConfig, simulate_flight
from mavfdi.vehicle import PRESETS, load_vehicle

V = load_vehicle("quad-x-450")


def test_healthy_hover_holds_attitude_within_a_few_degrees():
    r = simulate_flight(V, SimConfig(seed=1), duration_s=20.0)
    tilt = np.degrees(np.abs(r.euler[:, :2])).max()
    assert tilt < 3.0  # measured ~0.8 deg with 0.05 N m gusts
    assert np.abs(r.z_m).max() < 0.2  # altitude hold
    assert np.abs(np.degrees(r.euler[:, 2])).max() < 5.0  # heading hold


def test_half_thrust_rotor_keeps_flying_and_its_pwm_is_higher():
    r = simulate_flight(V, SimConfig(fault_rotor=1, fault_f=0.5, fault_onset_s=5.0, seed=2), duration_s=20.0)
    after = r.t > 10.0
    assert np.degrees(np.abs(r.euler[after, :2])).max() < 3.0  # recovered level
    assert np.abs(r.omega[after, 2]).max() < 0.3  # yaw still controlled
    assert np.abs(r.z_m).max() < 1.0
    pwm = r.pwm_us[after].mean(axis=0)
    # rotor 1 must make 2x the Omega^2 of the others: visibly higher PWM
    assert pwm[0] > pwm[1:].max() + 150, pwm
    # the servo telemetry shows it on servo1
    s_after = r.servo_t > 10.0
    assert r.servo[s_after, 0].mean() > r.servo[s_after, 1:4].mean() + 150
    assert np.all(r.servo[:, 4:] == 0)


def test_total_loss_loses_yaw_control():
    r = simulate_flight(V, SimConfig(fault_rotor=2, fault_f=0.0, fault_onset_s=5.0, seed=3), duration_s=12.0)
    before = r.t < 5.0
    assert np.abs(r.omega[before, 2]).max() < 0.3
    assert np.abs(r.omega[r.t > 10.0, 2]).min() > 5.0  # spun up, measured ~20 rad/s
    assert np.all(np.isfinite(r.omega))


def test_chunked_stepping_equals_one_call():
    cfg = SimConfig(manoeuvre="moderate", fault_rotor=3, fault_f=0.6, fault_onset_s=2.0, seed=4)
    a = Plant(V, cfg).step(5000)
    p = Plant(V, cfg)
    parts = [p.step(n) for n in (1, 7, 300, 1024, 2000, 1668)]
    np.testing.assert_array_equal(a.omega, np.vstack([x.omega for x in parts]))
    np.testing.assert_array_equal(a.pwm_us, np.vstack([x.pwm_us for x in parts]))


def test_same_seed_same_flight_other_seed_other_gusts():
    cfg = SimConfig(seed=5)
    a = simulate_flight(V, cfg, 3.0)
    b = simulate_flight(V, cfg, 3.0)
    c = simulate_flight(V, SimConfig(seed=6), 3.0)
    np.testing.assert_array_equal(a.gyro, b.gyro)
    assert np.abs(a.gyro - c.gyro).max() > 1e-3


def test_telemetry_rates_noise_bias_and_loss():
    cfg = SimConfig(gyro_noise_rad_s=0.01, gyro_bias_rad_s=(0.02, -0.01, 0.0), disturbance_nm=0.0, seed=7)
    r = simulate_flight(V, cfg, 10.0, gyro_rate_hz=100.0, servo_rate_hz=20.0, jitter_s=0.001, loss=0.1)
    assert 850 < r.gyro_t.size < 950  # 1001 x 0.9
    assert 160 < r.servo_t.size < 200
    assert np.all(np.diff(r.gyro_t) > 0)
    err = r.gyro - r.omega[np.floor(r.gyro_t / cfg.dt_s + 1e-9).astype(int)]
    np.testing.assert_allclose(err.mean(axis=0), [0.02, -0.01, 0.0], atol=0.002)
    np.testing.assert_allclose(err.std(axis=0), 0.01, rtol=0.1)
    assert r.servo.dtype.kind == "i"


def test_disturbance_is_bounded_and_gusty():
    p = Plant(V, SimConfig(disturbance_nm=0.15, seed=8))
    d, _ = p._draw(20000)
    assert np.abs(d).max() <= 0.15
    assert d.std() > 0.03  # not negligible
    # band-limited: consecutive 1 ms samples are strongly correlated
    assert np.corrcoef(d[:-1, 0], d[1:, 0])[0, 1] > 0.99


def test_ramped_fault_and_truth():
    cfg = SimConfig(fault_rotor=4, fault_f=0.6, fault_onset_s=2.0, fault_ramp_s=2.0, seed=9)
    r = simulate_flight(V, cfg, 6.0)
    assert r.truth == {"rotor": 4, "f": 0.6, "onset_s": 2.0, "ramp_s": 2.0}
    pwm = r.pwm_us[:, 3]
    mid, end = pwm[(r.t > 2.9) & (r.t < 3.1)].mean(), pwm[r.t > 5.5].mean()
    assert pwm[r.t < 2].mean() + 20 < mid < end - 20  # a ramp, not a step


def test_mismatch_changes_plant_not_file_and_sag_is_compensated():
    cfg = SimConfig(mismatch=True, battery_sag=0.15, battery_duration_s=20.0, seed=10)
    r = simulate_flight(V, cfg, 20.0)
    tp = r.true_params
    assert tp.thrust_coeff != V.thrust_coeff and tp.thrust_expo != V.esc.thrust_expo
    assert "true" in r.truth
    assert np.abs(r.z_m).max() < 0.5  # altitude loop absorbs 15 % sag
    assert r.pwm_us[r.t > 18].mean() > r.pwm_us[(r.t > 2) & (r.t < 4)].mean() + 30


def test_aggressive_manoeuvre_is_aggressive_but_stable():
    r = simulate_flight(V, SimConfig(manoeuvre="aggressive", seed=11), 20.0)
    tilt = np.degrees(np.abs(r.euler[:, :2])).max()
    assert 12.0 < tilt < 45.0
    assert np.abs(r.omega[:, :2]).max() > 1.0


def test_bad_config_is_a_value_error():
    with pytest.raises(ValueError, match="rotor must be 1..4"):
        Plant(V, SimConfig(fault_rotor=5, fault_f=0.5))
    with pytest.raises(ValueError, match="manoeuvre"):
        Plant(V, SimConfig(manoeuvre="loop"))


# ------------------------------------------------------------------ hexa, octa, coaxial
def _frame_vehicle(preset, mass, arm, ixx, izz):
    """A realistic larger frame on the 450's rotors (kT, kQ, omega_max, lag): hover at ~570 rad/s."""
    from mavfdi.vehicle import vehicle_from_dict

    return vehicle_from_dict({
        "name": preset, "mass_kg": mass, "frame": {"preset": preset, "arm_length_m": arm},
        "inertia": {"ixx": ixx, "iyy": ixx, "izz": izz},
        "rotor": {"thrust_coeff": 1.2e-5, "torque_coeff": 2.0e-7, "omega_max_rad_s": 1100, "time_constant_s": 0.02}})


FRAMES = {
    "hexa-x": _frame_vehicle("hexa-x-ardupilot", 2.4, 0.275, 0.03, 0.055),
    "octa-x": _frame_vehicle("octa-x-ardupilot", 3.2, 0.33, 0.05, 0.09),
    "octa-quad-x": _frame_vehicle("octa-quad-x-ardupilot", 3.2, 0.25, 0.04, 0.07),
}


@pytest.mark.parametrize("name", ["hexa-x", "octa-x"])
def test_hexa_and_octa_hover_and_hold_attitude(name):
    v = FRAMES[name]
    r = simulate_flight(v, SimConfig(seed=1), duration_s=20.0)
    assert np.degrees(np.abs(r.euler[:, :2])).max() < 3.0  # measured ~0.5 deg
    assert np.abs(r.z_m).max() < 0.2
    assert np.abs(np.degrees(r.euler[:, 2])).max() < 5.0
    n = v.n_motors
    assert r.pwm_us.shape[1] == n and np.all(r.servo[:, n:] == 0) and np.all(r.servo[:, :n] > 1000)


@pytest.mark.parametrize("name", ["hexa-x", "octa-x"])
def test_hexa_and_octa_manoeuvre_and_stay_stable(name):
    r = simulate_flight(FRAMES[name], SimConfig(manoeuvre="aggressive", seed=11), 20.0)
    tilt = np.degrees(np.abs(r.euler[:, :2])).max()
    assert 12.0 < tilt < 45.0  # measured ~26 deg
    assert np.abs(r.z_m).max() < 2.5 and np.all(np.isfinite(r.omega))  # altitude targets reach 1.5 m
    r = simulate_flight(FRAMES[name], SimConfig(manoeuvre="moderate", seed=12), 20.0)
    assert np.degrees(np.abs(r.euler[:, :2])).max() < 20.0


@pytest.mark.parametrize("name", ["hexa-x", "octa-x", "octa-quad-x"])
def test_partial_fault_on_one_rotor_is_compensated(name):
    v = FRAMES[name]
    r = simulate_flight(v, SimConfig(fault_rotor=2, fault_f=0.5, fault_onset_s=5.0, seed=3), duration_s=20.0)
    after = r.t > 10.0
    assert np.degrees(np.abs(r.euler[after, :2])).max() < 3.0  # recovered level (~0.5-1.8 deg)
    assert np.abs(r.omega[after, 2]).max() < 0.3
    assert np.abs(r.z_m).max() < 1.0
    pwm = r.pwm_us[after].mean(axis=0)
    others = np.delete(pwm, 1)
    assert pwm[1] == pwm.max() and pwm[1] > others.mean() + 40, pwm  # the weak rotor works harder
    assert r.truth["rotor"] == 2


def test_mixer_factors_are_ardupilots_normalised_factors_for_n_motors():
    from mavfdi.sim.controller import mix, mixer_factors

    for name, v in FRAMES.items():
        f = mixer_factors(v)
        a = np.radians([ang for ang, _ in PRESETS[v.preset]])
        roll, pitch = np.cos(a + np.pi / 2), np.cos(a)
        np.testing.assert_allclose(f[0], 0.5 * roll / np.abs(roll).max(), atol=1e-12)
        np.testing.assert_allclose(f[1], 0.5 * pitch / np.abs(pitch).max(), atol=1e-12)
        assert set(np.abs(f[2])) == {0.5}
        out = np.zeros(v.n_motors)
        mix(0.4, 0.0, 0.0, 0.0, f, 0.2, out)
        np.testing.assert_allclose(out, 0.4)  # level: every motor the collective
        mix(0.4, 0.1, 0.0, 0.0, f, 0.2, out)
        assert (v.B @ out)[0] > 0 and abs((v.B @ out)[1]) < 1e-12  # a roll input makes roll torque only
        mix(0.4, 0.0, 0.1, 0.0, f, 0.2, out)
        assert (v.B @ out)[1] > 0 and abs((v.B @ out)[0]) < 1e-12
        mix(0.4, 0.0, 0.0, 0.1, f, 0.2, out)
        tau = v.B @ out
        assert tau[2] > 0 and np.abs(tau[:2]).max() < 1e-12


def test_vehicle_without_mass_cannot_be_simulated():
    from dataclasses import replace

    with pytest.raises(ValueError, match="needs the mass"):
        Plant(replace(V, mass_kg=None))


# ------------------------------------------------------------------ output faults, saturating mixer
def test_output_removed_goes_to_1500_then_pwm_min_and_the_motor_stops():
    r = simulate_flight(V, SimConfig(fault_rotor=2, fault_kind="output_removed", fault_onset_s=5.0,
                                     removal_hold_s=0.2, seed=1), 7.0)
    t = r.t - r.config.dt_s                       # the time each step's PWM was computed at
    hold = (t >= 5.0) & (t < 5.2 - 1e-9)
    assert np.all(r.pwm_us[hold, 1] == 1500.0) and r.pwm_us[t < 5.0 - 1e-9, 1][-1] != 1500.0
    assert np.all(r.pwm_us[t >= 5.2 - 1e-9, 1] == V.esc.pwm_min)
    assert r.u_omega2[r.t > 5.5, 1].max() < 1e3                  # stopped (lag 20 ms)
    assert np.degrees(np.abs(r.euler[r.t > 6.5, :2])).max() > 45  # out of control
    assert r.truth == {"rotor": 2, "f": None, "onset_s": 5.0, "kind": "output_removed", "hold_s": 0.2,
                       "mid_us": 1500.0}
    s = r.servo[r.servo_t >= 5.25]
    assert np.all(s[:, V.motors[1].servo - 1] == 1000)           # SERVO_OUTPUT_RAW reports it


def test_output_stuck_at_a_value_or_frozen():
    r = simulate_flight(V, SimConfig(fault_rotor=3, fault_kind="output_stuck", stuck_us=2000.0, fault_onset_s=5.0,
                                     seed=1), 6.0)
    assert np.all(r.pwm_us[r.t > 5.0005, 2] == 2000.0) and r.truth["stuck_us"] == 2000.0
    r = simulate_flight(V, SimConfig(fault_rotor=3, fault_kind="output_stuck", fault_onset_s=5.0,
                                     manoeuvre="moderate", seed=1), 8.0)
    frozen = r.pwm_us[r.t > 5.0005, 2]
    assert np.all(frozen == frozen[0]) and r.truth["stuck_us"] is None
    assert np.ptp(r.pwm_us[r.t > 5.0005, 0]) > 30                 # the others keep moving
    # in chunks, the same flight (the frozen value is latched once)
    p = Plant(V, SimConfig(fault_rotor=3, fault_kind="output_stuck", fault_onset_s=5.0, manoeuvre="moderate", seed=1))
    a = np.vstack([p.step(3000).pwm_us, p.step(5000).pwm_us])
    np.testing.assert_array_equal(a, r.pwm_us[1:])


def test_saturating_mixer_clips_each_motor():
    from mavfdi.sim.controller import mix_saturating, mixer_factors
    f = mixer_factors(V)
    out = np.zeros(4)
    assert mix_saturating(0.5, 0.0, 0.0, 0.0, f, out) == 0 and np.allclose(out, 0.5)
    assert mix_saturating(0.5, 0.0, 0.0, 2.0, f, out) != 0        # a big yaw demand saturates
    assert set(np.round(out, 6)) == {0.0, 1.0}
    r = simulate_flight(V, SimConfig(fault_rotor=4, fault_f=0.0, fault_onset_s=5.0, mixer="saturating", seed=1), 7.0)
    after = r.pwm_us[r.t > 5.5]
    assert after[:, 3].max() == 1950.0 and after.min() == 1150.0  # at the mixer's limits
    assert r.truth["mixer"] == "saturating"


def test_bad_output_fault_config_is_a_value_error():
    with pytest.raises(ValueError, match="fault kind"):
        Plant(V, SimConfig(fault_rotor=1, fault_kind="melted"))
    with pytest.raises(ValueError, match="mixer"):
        Plant(V, SimConfig(mixer="px4"))
    with pytest.raises(ValueError, match="stuck PWM"):
        Plant(V, SimConfig(fault_rotor=1, fault_kind="output_stuck", stuck_us=-5.0))


def test_true_vehicle_is_the_file_the_plant_flies():
    from dataclasses import replace

    from mavfdi.sim.plant import true_params, true_vehicle
    v = replace(V, time_constant_s=0.02)
    assert true_vehicle(v, SimConfig(seed=4)) == v          # no mismatch: the file is true
    cfg = SimConfig(mismatch=True, seed=27)
    tv, tp = true_vehicle(v, cfg), true_params(v, cfg)
    assert (tv.thrust_coeff, tv.torque_coeff, tv.esc.thrust_expo, tv.time_constant_s) == (
        tp.thrust_coeff, tp.torque_coeff, tp.thrust_expo, tp.time_constant_s)
    assert np.allclose(tv.B, Plant(v, cfg).B_true)           # no CG offset: the same B
    assert tv.motors == v.motors and tv.esc.pwm_min == v.esc.pwm_min


def test_a_mismatched_expo_is_what_sizes_a_loss_wrong():
    """The f-hat error of a mismatched file is the file's: the same flight sized against
    the plant's true coefficients (seed 27: expo 0.082 low, kT 2 % high) is several times
    closer (the attribution ``benchmarks/model_error.py`` measures over the bench)."""
    from dataclasses import replace

    from mavfdi.monitor import Detector
    from mavfdi.samples import SampleArrays
    from mavfdi.sim.plant import true_vehicle
    from mavfdi.tuning import Tuning
    v = replace(V, time_constant_s=0.02)
    cfg = SimConfig(mismatch=True, fault_rotor=2, fault_f=0.5, fault_onset_s=6.0, manoeuvre="moderate", seed=27)
    r = simulate_flight(v, cfg, 12.0, gyro_rate_hz=200.0, servo_rate_hz=50.0)
    arrays = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    err = []
    for veh in (v, true_vehicle(v, cfg)):
        h = Detector(veh, Tuning()).run_arrays(arrays).history.arrays()
        late = h["t_s"] > 7.0
        err.append(float(np.abs(h["f_hat"][late, 1] - 0.5).mean()))
    assert err[0] > 0.01 and err[1] < 0.5 * err[0], err
