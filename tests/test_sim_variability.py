"""The simulator's real-vehicle variability: the "real-like" preset against the figures of
real ArduCopter quads' healthy flights, and the default flight unchanged by it."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mavfdi.sim.plant import Plant, SimConfig, simulate_flight, with_variability
from mavfdi.vehicle import DEFAULT_VEHICLE, load_vehicle

VEH = load_vehicle(DEFAULT_VEHICLE)
#: motor-share combinations of a QUAD X: CCW minus CW (yaw), and the two diagonals' differences
COMBOS = np.array([[1, 1, -1, -1], [1, -1, -1, 1], [-1, 1, -1, 1]]) / 4.0


def _shares(seed: int, manoeuvre: str = "hover", duration: float = 60.0) -> np.ndarray:
    """Each motor's share of the total command (throttle over the motors' mean), at
    ArduCopter's default dataflash rates (RCOU 10 Hz), after the first 3 s."""
    cfg = with_variability(SimConfig(seed=seed, manoeuvre=manoeuvre), "real-like")
    r = simulate_flight(VEH, cfg, duration_s=duration, gyro_rate_hz=25.0, servo_rate_hz=10.0)
    e = VEH.esc
    thr = (r.servo[:, VEH.servo_channels] - e.pwm_min) / (e.pwm_max - e.pwm_min)
    return (thr / thr.mean(axis=1, keepdims=True))[30:]


@pytest.fixture(scope="module")
def flights() -> list[np.ndarray]:
    return [_shares(200 + s) for s in range(4)]


def _windows(sh: np.ndarray, n: int) -> list[np.ndarray]:
    return [sh[i:i + n] for i in range(0, len(sh) - n + 1, n)]


def test_real_like_share_sd_in_two_second_windows_is_a_real_quads(flights):
    # real quad, near-static hover: 0.016-0.043 in 2 s windows
    sd = np.array([np.median([w.std(axis=0) for w in _windows(sh, 20)], axis=0) for sh in flights])
    assert 0.016 <= np.median(sd) <= 0.043, sd


def test_real_like_shares_wander_over_tens_of_seconds(flights):
    # real quad: motor 4's 8 s window means went 1.016 -> 1.089 -> 1.027 (a range of 0.07)
    ranges = []
    for sh in flights:
        m8 = np.array([w.mean(axis=0) for w in _windows(sh, 80)])
        ranges.append(m8.max(axis=0) - m8.min(axis=0))
    ranges = np.array(ranges)
    assert 0.025 <= np.median(ranges) <= 0.08, ranges
    assert ranges.max() >= 0.05, ranges


def test_real_like_flight_means_differ_between_flights(flights):
    # real quad: one motor's flight-mean share 0.979, 1.058, 1.052 on three healthy flights
    means = np.array([sh.mean(axis=0) for sh in flights])
    spread = means.max(axis=0) - means.min(axis=0)
    assert 0.04 <= spread.max() <= 0.12, spread


def test_real_like_yaw_pairs_wander_more_than_roll_and_pitch(flights):
    # yaw torque is cheap to disturb: the CCW-minus-CW share moves about twice as much
    sd = np.median([(np.array([w.mean(axis=0) for w in _windows(sh, 80)]) @ COMBOS.T).std(axis=0)
                    for sh in flights], axis=0)
    assert sd[0] >= 1.5 * max(sd[1], sd[2]), sd


def test_without_variability_the_flight_is_unchanged():
    base = SimConfig(seed=3, manoeuvre="moderate")
    a = simulate_flight(VEH, base, duration_s=3.0)
    b = simulate_flight(VEH, with_variability(base, "none"), duration_s=3.0)
    assert np.array_equal(a.gyro, b.gyro) and np.array_equal(a.servo, b.servo)
    assert "variability" not in a.truth


def test_variability_is_seeded_and_independent_of_chunking():
    cfg = with_variability(SimConfig(seed=5), "real-like")
    one = Plant(VEH, cfg).step(2500)
    p = Plant(VEH, cfg)
    parts = [p.step(k) for k in (7, 1024, 300, 1169)]
    assert np.array_equal(one.omega, np.vstack([x.omega for x in parts]))
    truth = simulate_flight(VEH, cfg, duration_s=1.0).truth["variability"]
    assert len(truth["rotor_offset"]) == 4 and truth["rotor_offset_sd"] == 0.06


def test_variability_sizes_are_checked():
    with pytest.raises(ValueError, match="variability"):
        replace(SimConfig(), rotor_offset_sd=-0.1).validate(4)
    with pytest.raises(ValueError, match="one of"):
        with_variability(SimConfig(), "windy")
