"""Vehicle model: presets against the paper and ArduPilot, the ESC map, TOML loading."""

import math
import re

import numpy as np
import pytest

from mavfdi.errors import VehicleError
from mavfdi.vehicle import BUILTIN_VEHICLES, EscMap, load_vehicle, vehicle_from_dict

D, B1, B2 = 0.5, 54.2e-6, 1.1e-6  # Table 1: arm, lift and anti-torque coefficients


def test_paper_B_is_the_printed_matrix():
    B = load_vehicle("paper").B
    printed = np.array([[0, -D * B1, 0, D * B1],
                        [-D * B1, 0, D * B1, 0],
                        [-B2, B2, -B2, B2]])
    np.testing.assert_allclose(B, printed, rtol=1e-12, atol=1e-18)


def test_paper_x_B_is_section_2_3_matrix():
    B = load_vehicle("paper-x").B
    a = D * B1 / math.sqrt(2)
    printed = np.array([[a, a, -a, -a], [-a, a, a, -a], [-B2, B2, -B2, B2]])
    np.testing.assert_allclose(B, printed, rtol=1e-9, atol=1e-15)


# ArduPilot AP_MotorsMatrix: add_motor(i, angle_deg, yaw_factor): roll factor cos(angle+90),
# pitch factor cos(angle); CCW yaw factor +1.  Positive roll input = right side down,
# which the left motors (positive roll factor) produce: roll torque sign = roll factor sign.
ARDUPILOT = {
    "quad-x-450": [(45, +1), (-135, +1), (-45, -1), (135, -1)],
    "quad-plus-450": [(90, +1), (-90, +1), (0, -1), (180, -1)],
}


@pytest.mark.parametrize("name", sorted(ARDUPILOT))
def test_ardupilot_signs_and_numbering(name):
    v = load_vehicle(name)
    B = v.B
    for i, (angle, yaw) in enumerate(ARDUPILOT[name]):
        roll_f = math.cos(math.radians(angle + 90))
        pitch_f = math.cos(math.radians(angle))
        assert np.sign(round(B[0, i], 12)) == np.sign(round(roll_f, 9)), (name, i)
        assert np.sign(round(B[1, i], 12)) == np.sign(round(pitch_f, 9)), (name, i)
        assert np.sign(B[2, i]) == yaw, (name, i)
        # magnitudes follow the arm geometry
        assert abs(B[0, i]) == pytest.approx(abs(roll_f) * v.arm_length_m * v.thrust_coeff, abs=1e-15)
        assert v.motors[i].servo == i + 1


def ardupilot_forward(thrust, esc: EscMap):
    """ArduPilot thrust_to_actuator + output scaling, written out independently."""
    e = esc.thrust_expo
    act = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * thrust)) / (2.0 * e)
    out = esc.spin_min + (esc.spin_max - esc.spin_min) * act
    return esc.pwm_min + (esc.pwm_max - esc.pwm_min) * out


@pytest.mark.parametrize("expo", [0.65, 0.3, 0.9])
def test_pwm_to_omega2_round_trips_ardupilot_forward(expo):
    v = load_vehicle("quad-x-450").with_esc(thrust_expo=expo, pwm_min=1100, pwm_max=1940)
    for thrust in np.linspace(0.0, 1.0, 41):
        pwm = ardupilot_forward(thrust, v.esc)
        omega2 = v.pwm_to_omega2(np.array([pwm]))[0]
        assert omega2 / v.omega_max_rad_s**2 == pytest.approx(thrust, abs=1e-9)
    # below spin_min and above spin_max clamp
    assert v.pwm_to_omega2(np.array([1000.0]))[0] == 0.0
    assert v.pwm_to_omega2(np.array([2000.0]))[0] == pytest.approx(v.omega_max_rad_s**2)


@pytest.mark.parametrize("name", BUILTIN_VEHICLES)
def test_builtin_round_trips_through_toml(name, tmp_path):
    v = load_vehicle(name)
    p = tmp_path / "v.toml"
    p.write_text(v.to_toml())
    w = load_vehicle(p)
    np.testing.assert_allclose(w.B, v.B, rtol=1e-12)
    np.testing.assert_allclose(w.J, v.J)
    assert w.esc == v.esc and w.time_constant_s == v.time_constant_s
    assert [m.servo for m in w.motors] == [m.servo for m in v.motors]


GOOD = """
name = "t"
[frame]
preset = "quad-x-ardupilot"
arm_length_m = 0.25
[inertia]
ixx = 0.0165
iyy = 0.0165
izz = 0.029
[rotor]
thrust_coeff = 1.2e-5
torque_coeff = 2.0e-7
omega_max_rad_s = 1100
time_constant_s = 0.02
[esc]
pwm_min = 1000
pwm_max = 2000
spin_min = 0.15
spin_max = 0.95
thrust_expo = 0.65
"""


@pytest.mark.parametrize("old,new,key", [
    ("thrust_coeff = 1.2e-5", "thrust_coeff = -1.2e-5", "rotor.thrust_coeff"),
    ("ixx = 0.0165", "ixx = \"heavy\"", "inertia.ixx"),
    ("preset = \"quad-x-ardupilot\"", "preset = \"quad-h\"", "frame.preset"),
    ("pwm_max = 2000", "pwm_max = 900", "esc.pwm_max"),
    ("arm_length_m = 0.25", "", "frame.arm_length_m"),
    ("[inertia]\nixx = 0.0165\niyy = 0.0165\nizz = 0.029", "", "[inertia]"),
])
def test_bad_vehicle_file_names_the_key(tmp_path, old, new, key):
    assert old in GOOD
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(old, new))
    with pytest.raises(VehicleError, match=re.escape(key)) as info:
        load_vehicle(p)
    assert "\n" not in str(info.value)


def test_explicit_motors_and_servo_mapping():
    data = {
        "frame": {"motor": [
            {"x_m": 0.177, "y_m": 0.177, "spin": "ccw", "servo": 5},
            {"x_m": -0.177, "y_m": -0.177, "spin": "ccw", "servo": 6},
            {"x_m": 0.177, "y_m": -0.177, "spin": "cw", "servo": 7},
            {"x_m": -0.177, "y_m": 0.177, "spin": "cw", "servo": 8},
        ]},
        "inertia": {"ixx": 0.01, "iyy": 0.01, "izz": 0.02},
        "rotor": {"thrust_coeff": 1e-5, "torque_coeff": 1e-7, "omega_max_rad_s": 1000},
    }
    v = vehicle_from_dict(data)
    assert list(v.servo_channels) == [4, 5, 6, 7]
    np.testing.assert_allclose(v.B[:, 0], [-0.177e-5, 0.177e-5, 1e-7])
    bad = {**data, "frame": {"motor": data["frame"]["motor"][:3]}}
    with pytest.raises(VehicleError, match="frame.motor"):
        vehicle_from_dict(bad)


def test_missing_and_directory_vehicle(tmp_path):
    with pytest.raises(VehicleError, match="no such file"):
        load_vehicle(tmp_path / "nope.toml")
    with pytest.raises(VehicleError, match="directory"):
        load_vehicle(tmp_path)
    (tmp_path / "x.toml").write_text("name = [")
    with pytest.raises(VehicleError, match="not valid TOML"):
        load_vehicle(tmp_path / "x.toml")


def test_cli_rejects_a_bad_vehicle_file_in_one_line(tmp_path):
    import subprocess
    import sys

    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("izz = 0.029", "izz = -1"))
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    proc = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", str(log), "--vehicle", str(p)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "inertia.izz" in err[0] and "Traceback" not in proc.stderr
