"""Vehicle model: presets against the paper and ArduPilot, the ESC map, TOML loading, the vehicle from
autopilot parameters (ArduPilot, PX4) and back."""

import math
import re
import tomllib

import numpy as np
import pytest

from mavfdi.errors import VehicleError
from mavfdi.vehicle import ARDUPILOT_FRAMES, BUILTIN_VEHICLES, PRESETS, EscMap, load_vehicle, vehicle_from_dict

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
    from tests.support.cli import run_mavfdi

    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace("izz = 0.029", "izz = -1"))
    log = tmp_path / "x.tlog"
    log.write_bytes(b"")
    proc = run_mavfdi("analyze", log, "--vehicle", p)
    assert proc.returncode == 2
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and "inertia.izz" in err[0] and "Traceback" not in proc.stderr


# ------------------------------------------------------------------ ArduPilot frames
# The add_motors tables of ArduPilot's AP_MotorsMatrix.cpp as printed there:
# (FRAME_CLASS, FRAME_TYPE) -> per motor (angle_deg, yaw_factor), or for Y6 the raw
# (roll_factor, pitch_factor, yaw_factor).  CW = -1, CCW = +1.
CW, CCW = -1.0, 1.0
AP_TABLES = {
    (1, 0): [(90, CCW), (-90, CCW), (0, CW), (180, CW)],
    (1, 1): [(45, CCW), (-135, CCW), (-45, CW), (135, CW)],
    (1, 2): [(45, 0.7981), (-135, 1.0), (-45, -0.7981), (135, -1.0)],
    (1, 3): [(45, CW), (-135, CW), (-45, CCW), (135, CCW)],
    (1, 6): [(90, CW), (-90, CW), (0, CCW), (180, CCW)],
    (1, 12): [(135, CW), (45, CCW), (-135, CCW), (-45, CW)],
    (1, 13): [(45, CCW), (-45, CW), (-135, CCW), (135, CW)],
    (1, 14): [(45, CCW), (135, CW), (-135, CCW), (-45, CW)],
    (1, 18): [(135, CCW), (45, CW), (-135, CW), (-45, CCW)],
    (2, 0): [(0, CW), (180, CCW), (-120, CW), (60, CCW), (-60, CCW), (120, CW)],
    (2, 1): [(90, CW), (-90, CCW), (-30, CW), (150, CCW), (30, CCW), (-150, CW)],
    (2, 13): [(30, CCW), (-30, CW), (-90, CCW), (-150, CW), (150, CCW), (90, CW)],
    (2, 14): [(30, CCW), (90, CW), (150, CCW), (-150, CW), (-90, CCW), (-30, CW)],
    (3, 0): [(0, CW), (180, CW), (45, CCW), (135, CCW), (-45, CCW), (-135, CCW), (-90, CW), (90, CW)],
    (3, 1): [(22.5, CW), (-157.5, CW), (67.5, CCW), (157.5, CCW), (-22.5, CCW), (-112.5, CCW), (-67.5, CW),
             (112.5, CW)],
    (3, 13): [(22.5, CCW), (-22.5, CW), (-67.5, CCW), (-112.5, CW), (-157.5, CCW), (157.5, CW), (112.5, CCW),
              (67.5, CW)],
    (3, 14): [(22.5, CCW), (67.5, CW), (112.5, CCW), (157.5, CW), (-157.5, CCW), (-112.5, CW), (-67.5, CCW),
              (-22.5, CW)],
    (4, 0): [(0, CCW), (-90, CW), (180, CCW), (90, CW), (-90, CCW), (0, CW), (90, CCW), (180, CW)],
    (4, 1): [(45, CCW), (-45, CW), (-135, CCW), (135, CW), (-45, CCW), (45, CW), (135, CCW), (-135, CW)],
    (4, 2): [(45, 0.7981), (-45, -0.7981), (-135, 1.0), (135, -1.0), (-45, 0.7981), (45, -0.7981), (135, 1.0),
             (-135, -1.0)],
    (4, 3): [(45, CW), (-45, CCW), (-135, CW), (135, CCW), (-45, CW), (45, CCW), (135, CW), (-135, CCW)],
    (4, 12): [(135, CW), (45, CCW), (-135, CCW), (-45, CW), (135, CCW), (45, CW), (-135, CW), (-45, CCW)],
    (4, 14): [(45, CCW), (45, CW), (135, CW), (135, CCW), (-135, CCW), (-135, CW), (-45, CW), (-45, CCW)],
    (4, 18): [(135, CCW), (45, CW), (-135, CW), (-45, CCW), (135, CW), (45, CCW), (-135, CCW), (-45, CW)],
    (12, 0): [(0, CCW), (0, CW), (60, CW), (60, CCW), (120, CCW), (120, CW), (180, CW), (180, CCW),
              (-120, CCW), (-120, CW), (-60, CW), (-60, CCW)],
    (12, 1): [(30, CCW), (30, CW), (90, CW), (90, CCW), (150, CCW), (150, CW), (-150, CW), (-150, CCW),
              (-90, CCW), (-90, CW), (-30, CW), (-30, CCW)],
    (14, 0): [(0, CCW), (36, CW), (72, CCW), (108, CW), (144, CCW), (180, CW), (-144, CCW), (-108, CW),
              (-72, CCW), (-36, CW)],
    (14, 1): [(18, CCW), (54, CW), (90, CCW), (126, CW), (162, CCW), (-162, CW), (-126, CCW), (-90, CW),
              (-54, CCW), (-18, CW)],
}
AP_RAW = {  # setup_y6_matrix (MotorDefRaw: roll, pitch, yaw)
    (5, 0): [(-1.0, 0.666, CCW), (1.0, 0.666, CW), (1.0, 0.666, CCW), (0.0, -1.333, CW), (-1.0, 0.666, CW),
             (0.0, -1.333, CCW)],
    (5, 10): [(-1.0, 0.5, CW), (-1.0, 0.5, CCW), (0.0, -1.0, CW), (0.0, -1.0, CCW), (1.0, 0.5, CW),
              (1.0, 0.5, CCW)],
    (5, 11): [(0.0, -1.0, CCW), (-1.0, 0.5, CCW), (1.0, 0.5, CCW), (0.0, -1.0, CW), (-1.0, 0.5, CW),
              (1.0, 0.5, CW)],
}
FRAME_NAMES = {(1, 0): "quad-plus", (1, 1): "quad-x", (1, 2): "quad-v", (1, 3): "quad-h", (2, 1): "hexa-x",
               (2, 0): "hexa-plus", (2, 14): "hexa-x", (3, 1): "octa-x", (3, 0): "octa-plus",
               (4, 1): "octa-quad-x", (4, 0): "octa-quad-plus", (5, 0): "y6a", (5, 10): "y6b"}


def ap_factors(key):
    """ArduPilot's roll/pitch/yaw factors, normalised as normalise_rpy_factors does (max |.| = 0.5)."""
    if key in AP_RAW:
        f = np.array(AP_RAW[key], dtype=float).T
    else:
        a = np.radians([m[0] for m in AP_TABLES[key]])
        f = np.array([np.cos(a + np.pi / 2), np.cos(a), [m[1] for m in AP_TABLES[key]]])
    f[np.abs(f) < 1e-9] = 0.0
    return 0.5 * f / np.abs(f).max(axis=1, keepdims=True)


def normalised_B(v):
    B = v.B.copy()
    B[np.abs(B) < 1e-12 * np.abs(B).max()] = 0.0
    return 0.5 * B / np.abs(B).max(axis=1, keepdims=True)


@pytest.mark.parametrize("key", sorted({**AP_TABLES, **AP_RAW}))
def test_ardupilot_frame_B_matches_the_motor_matrix_table(key):
    from mavfdi.vehicle_params import vehicle_from_params

    v, notes = vehicle_from_params({"FRAME_CLASS": key[0], "FRAME_TYPE": key[1]})
    ref = ap_factors(key)
    n = ref.shape[1]
    assert v.n_motors == n and v.source == "log parameters", notes
    assert v.preset == ARDUPILOT_FRAMES[key] and key in ARDUPILOT_FRAMES
    assert [m.servo for m in v.motors] == list(range(1, n + 1))  # motor i on output i
    Bn = normalised_B(v)
    # roll and pitch: ArduPilot's factors exactly (positions from the angles; Y6 raw factors
    # are not to one scale across roll and pitch, so only their ratios within a row are compared)
    np.testing.assert_allclose(Bn[0], ref[0], atol=2e-3, err_msg=str(key))
    np.testing.assert_allclose(Bn[1], ref[1], atol=2e-3, err_msg=str(key))
    # yaw: the spin is the sign of the yaw factor (CCW = +1 = +kQ); magnitudes stay physical
    assert list(np.sign(v.B[2])) == list(np.sign(ref[2])), key
    np.testing.assert_allclose(np.abs(v.B[2]), v.torque_coeff)
    if key in FRAME_NAMES:
        assert v.frame == FRAME_NAMES[key]
    # the same table through its preset
    w = vehicle_from_dict({**tomllib.loads(GOOD), "frame": {"preset": v.preset, "arm_length_m": 0.3}})
    np.testing.assert_allclose(normalised_B(w), Bn, atol=1e-12)


def test_quad_x_and_plus_numbering_is_ardupilots():
    from mavfdi.vehicle_params import vehicle_from_params

    x, _ = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1})
    # 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW
    assert [(np.sign(m.x_m), np.sign(m.y_m), m.spin) for m in x.motors] == [
        (1, 1, "ccw"), (-1, -1, "ccw"), (1, -1, "cw"), (-1, 1, "cw")]
    p, _ = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 0})
    # 1 right CCW, 2 left CCW, 3 front CW, 4 rear CW
    assert [(round(m.x_m, 9), np.sign(m.y_m), m.spin) for m in p.motors] == [
        (0.0, 1, "ccw"), (0.0, -1, "ccw"), (0.225, 0, "cw"), (-0.225, 0, "cw")]
    np.testing.assert_allclose(x.B, load_vehicle("quad-x-450").B)


def test_coaxial_frames_share_positions_with_opposite_spin():
    from mavfdi.vehicle_params import vehicle_from_params

    for key in [(4, 1), (5, 0), (5, 10), (12, 1)]:
        v, _ = vehicle_from_params({"FRAME_CLASS": key[0], "FRAME_TYPE": key[1]})
        pos = {}
        for i, m in enumerate(v.motors):
            pos.setdefault((round(m.x_m, 9), round(m.y_m, 9)), []).append(i)
        assert all(len(ix) == 2 for ix in pos.values()), key
        for i, j in pos.values():  # roll/pitch columns equal, yaw opposite
            np.testing.assert_allclose(v.B[:2, i], v.B[:2, j])
            assert v.B[2, i] == -v.B[2, j]


def test_y6_types_other_than_y6b_y6f_are_y6a():
    from mavfdi.vehicle_params import vehicle_from_params

    a, _ = vehicle_from_params({"FRAME_CLASS": 5, "FRAME_TYPE": 1})
    assert a.preset == "y6a-ardupilot" and a.frame == "y6a"


def test_frame_from_3x_param_and_message():
    from mavfdi.vehicle_params import frame_from_message, vehicle_from_params

    assert frame_from_message("Frame: HEXA/X") == (2, 1)
    assert frame_from_message("Frame: OCTA_QUAD") == (4, None)
    assert frame_from_message("Frame: DECA/X/CW_X") == (14, 1)
    assert frame_from_message("Frame: Y6/default") == (5, 0)
    assert frame_from_message("APM:Copter V3.3") is None
    v, notes = vehicle_from_params({"FRAME": 0}, messages=["APM:Copter V3.3 (d6053245)", "Frame: HEXA"])
    assert v.preset == "hexa-plus-ardupilot", notes
    v, notes = vehicle_from_params({"FRAME": 1})
    assert v.preset == "quad-x-ardupilot" and any("assumed QUAD" in n for n in notes)
    v, notes = vehicle_from_params({}, messages=["Frame: OCTA/PLUS"])
    assert v.preset == "octa-plus-ardupilot" and v.source == "log parameters"
    # parameters win over a disagreeing message, and say so
    v, notes = vehicle_from_params({"FRAME_CLASS": 2, "FRAME_TYPE": 1}, messages=["Frame: QUAD/X"])
    assert v.frame == "hexa-x" and any("parameters win" in n for n in notes)


def test_unsupported_frame_keeps_the_default_and_says_so():
    from mavfdi.vehicle_params import vehicle_from_params

    v, notes = vehicle_from_params({"FRAME_CLASS": 7, "FRAME_TYPE": 0})  # tricopter
    assert v.source == "default" and v.frame == "quad-x"
    assert any(n.startswith("frame: unsupported: TRI/PLUS") for n in notes)


# ------------------------------------------------------------------ outputs
def test_servo_function_remaps_outputs():
    from mavfdi.vehicle_params import vehicle_from_params

    p = {"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 0, "SERVO2_FUNCTION": 0,
         "SERVO5_FUNCTION": 34, "SERVO6_FUNCTION": 33, "SERVO7_FUNCTION": 36, "SERVO8_FUNCTION": 35}
    v, notes = vehicle_from_params(p)
    assert [m.servo for m in v.motors] == [6, 5, 8, 7], notes
    # motors 9..12 are 82..85; a hexa on outputs 9..14 (SERVO_OUTPUT_RAW carries 16)
    p = {"FRAME_CLASS": 2, "FRAME_TYPE": 1, **{f"SERVO{8 + k}_FUNCTION": 32 + k for k in range(1, 7)}}
    for k in range(1, 7):
        p[f"SERVO{k}_FUNCTION"] = 0
    v, _ = vehicle_from_params(p)
    assert [m.servo for m in v.motors] == [9, 10, 11, 12, 13, 14]
    p = {"FRAME_CLASS": 12, "FRAME_TYPE": 1, **{f"SERVO{k}_FUNCTION": 32 + k for k in range(1, 9)},
         **{f"SERVO{8 + k}_FUNCTION": 81 + k for k in range(1, 5)}}
    v, _ = vehicle_from_params(p)
    assert [m.servo for m in v.motors] == list(range(1, 13))


def test_servo_function_unassigned_duplicate_and_unreadable_outputs():
    from mavfdi.vehicle_params import vehicle_from_params

    # motor 4 unassigned, output 4 free: ArduPilot gives it output 4
    v, _ = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34,
                                "SERVO3_FUNCTION": 35})
    assert [m.servo for m in v.motors] == [1, 2, 3, 4]
    # motor 1 on two outputs: the lowest
    v, notes = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 33, "SERVO9_FUNCTION": 33,
                                    "SERVO2_FUNCTION": 34, "SERVO3_FUNCTION": 35, "SERVO4_FUNCTION": 36})
    assert [m.servo for m in v.motors] == [1, 2, 3, 4] and any("outputs [1, 9]" in n for n in notes)
    # motor 4 has no output and output 4 is a servo: the map is not used
    v, notes = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34,
                                    "SERVO3_FUNCTION": 35, "SERVO4_FUNCTION": 1})
    assert [m.servo for m in v.motors] == [1, 2, 3, 4] and any("not using SERVOn_FUNCTION" in n for n in notes)
    # a motor beyond output 16 is not readable from SERVO_OUTPUT_RAW
    v, notes = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 33, "SERVO2_FUNCTION": 34,
                                    "SERVO3_FUNCTION": 35, "SERVO4_FUNCTION": 0, "SERVO17_FUNCTION": 36})
    assert [m.servo for m in v.motors] == [1, 2, 3, 4] and any("beyond the 16" in n for n in notes)


def test_file_wins_and_servo_function_follows_the_geometry_into_the_files_numbering():
    from mavfdi.vehicle_params import vehicle_from_params

    paper = load_vehicle("paper")  # 1 rear, 2 right, 3 front, 4 left; ArduPilot QUAD +: 1 right 2 left 3 front 4 rear
    p = {"FRAME_CLASS": 1, "FRAME_TYPE": 0, "SERVO1_FUNCTION": 34, "SERVO2_FUNCTION": 33, "SERVO3_FUNCTION": 35,
         "SERVO4_FUNCTION": 36}
    v, notes = vehicle_from_params(p, base=paper)
    assert v.source == "file" and v.name == "paper" and v.mass_kg == 2.5
    np.testing.assert_allclose(v.B, paper.B)  # geometry and numbering: the file's
    # ArduPilot motor 1 (right) on output 2 = paper motor 2, motor 2 (left) on output 1 = paper motor 4
    assert [m.servo for m in v.motors] == [4, 2, 3, 1], notes
    assert any("numbers the motors differently" in n for n in notes)
    # a file that gives its servo channels keeps them
    data = tomllib.loads(GOOD)
    data["frame"]["servo"] = [5, 6, 7, 8]
    f = vehicle_from_dict(data, "f.toml")
    v, notes = vehicle_from_params({"FRAME_CLASS": 1, "FRAME_TYPE": 1, "SERVO1_FUNCTION": 33}, base=f)
    assert [m.servo for m in v.motors] == [5, 6, 7, 8]
    # a file whose frame is not the log's is kept, loudly
    v, notes = vehicle_from_params({"FRAME_CLASS": 2, "FRAME_TYPE": 1}, base=paper)
    assert v.n_motors == 4 and v.source == "file" and any("CONFLICT" in n for n in notes)


# ------------------------------------------------------------------ ESC, hover, battery
def test_mot_params_with_rc3_fallback_and_the_file_keeps_its_physics():
    from mavfdi.vehicle_params import vehicle_from_params

    f = load_vehicle("quad-x-450")
    p = {"MOT_PWM_MIN": 0, "MOT_PWM_MAX": 0, "RC3_MIN": 1100, "RC3_MAX": 1900, "MOT_SPIN_MIN": 0.1,
         "MOT_SPIN_MAX": 0.9, "MOT_THST_EXPO": 0.5, "MOT_THST_HOVER": 0.3}
    v, notes = vehicle_from_params(p, base=f)
    assert (v.esc.pwm_min, v.esc.pwm_max, v.esc.spin_min, v.esc.spin_max, v.esc.thrust_expo) == \
        (1100, 1900, 0.1, 0.9, 0.5)
    assert v.mass_kg == 1.6 and v.hover_thrust == 0.3 and v.hover_omega2() == f.hover_omega2()
    assert (v.ixx, v.thrust_coeff, v.time_constant_s) == (f.ixx, f.thrust_coeff, f.time_constant_s)
    # MOT_PWM_MIN = 0 without RC3_MIN keeps the file's; an inconsistent set is not applied
    v, notes = vehicle_from_params({"MOT_PWM_MIN": 0}, base=f)
    assert v.esc == f.esc and any("no RC3_MIN" in n for n in notes)
    v, notes = vehicle_from_params({"MOT_SPIN_MIN": 0.9, "MOT_SPIN_MAX": 0.2}, base=f)
    assert v.esc == f.esc and any("inconsistent" in n for n in notes)
    v, notes = vehicle_from_params({"MOT_THST_EXPO": float("nan")}, base=f)
    assert v.esc == f.esc and any("not finite" in n for n in notes)


def test_mass_none_hover_from_mot_thst_hover_else_unknown(tmp_path):
    from mavfdi.vehicle_params import vehicle_from_params

    p = tmp_path / "nomass.toml"
    p.write_text(GOOD)  # GOOD gives no mass_kg
    v = load_vehicle(p)
    assert v.mass_kg is None and v.hover_omega2() is None and v.hover_source is None
    w, notes = vehicle_from_params({"MOT_THST_HOVER": 0.25}, base=v)
    assert w.hover_source == "hover thrust"
    assert w.hover_omega2() == pytest.approx(0.25 * 1100.0**2)
    # from the log alone: the default vehicle's 1.6 kg is never carried over
    w, notes = vehicle_from_params({"FRAME_CLASS": 2, "FRAME_TYPE": 1})
    assert w.mass_kg is None and w.hover_omega2() is None
    assert any("not assumed" in n for n in notes) and any("judged from the data" in n for n in notes)
    # files that give mass: unchanged
    q = load_vehicle("quad-x-450")
    assert q.hover_omega2() == 1.6 * 9.80665 / (4 * 1.2e-5) and q.hover_source == "mass"
    # a MOT_THST_HOVER that is no thrust fraction is not used; one at ArduPilot's clamp is flagged
    w, notes = vehicle_from_params({"MOT_THST_HOVER": 1.5}, base=v)
    assert w.hover_thrust is None and any("ignored" in n for n in notes)
    w, notes = vehicle_from_params({"MOT_THST_HOVER": 0.125}, base=v)
    assert w.hover_thrust == 0.125 and any("maybe clamped" in n for n in notes)
    from mavfdi.vehicle_params import params_for_vehicle
    light = vehicle_from_dict({**tomllib.loads(GOOD), "mass_kg": 0.3})
    assert params_for_vehicle(light)["MOT_THST_HOVER"] == 0.125
    # mass and MOT_THST_HOVER that disagree are pointed out
    w, notes = vehicle_from_params({"MOT_THST_HOVER": 0.6}, base=q)
    assert any("disagree" in n for n in notes)
    with pytest.raises(ValueError, match="mass"):
        from mavfdi.sim import Plant
        Plant(v)


def ardupilot_forward_compensated(thrust, esc: EscMap, volts):
    """ArduPilot apply_thrust_curve_and_volt_scaling + spin range + PWM, written out independently."""
    e = esc.thrust_expo
    vmin = max(esc.batt_voltage_min, 0.6 * esc.batt_voltage_max)
    v = min(max(volts, vmin), esc.batt_voltage_max) / esc.batt_voltage_max
    lift_max = v * (1 - e) + e * v * v
    ratio = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * lift_max * thrust)) / (2.0 * e)
    act = min(max(ratio / v, 0.0), 1.0)
    out = esc.spin_min + (esc.spin_max - esc.spin_min) * act
    return esc.pwm_min + (esc.pwm_max - esc.pwm_min) * out, lift_max


@pytest.mark.parametrize("volts", [16.8, 15.5, 14.0])
def test_battery_compensated_thrust_map_inverts_ardupilot(volts):
    from mavfdi.vehicle_params import vehicle_from_params

    v, notes = vehicle_from_params({"MOT_BAT_VOLT_MAX": 16.8, "MOT_BAT_VOLT_MIN": 13.2},
                                   base=load_vehicle("quad-x-450"))
    assert v.esc.battery_compensation and any("battery compensation on" in n for n in notes)
    for thrust in np.linspace(0.05, 0.9, 18):
        pwm, lift_max = ardupilot_forward_compensated(thrust, v.esc, volts)
        # ArduPilot's demand T is relative to lift_max: physically T * lift_max of full-voltage thrust
        got = v.pwm_to_omega2(np.array([pwm]), voltage=volts)[0] / v.omega_max_rad_s**2
        assert got == pytest.approx(thrust * lift_max, abs=1e-9)
    assert v.esc.lift_max(volts) == pytest.approx(ardupilot_forward_compensated(0.5, v.esc, volts)[1])
    # no voltage: the plain map (full battery); compensation off: the voltage changes nothing
    pwm = np.array([1500.0])
    assert v.pwm_to_omega2(pwm)[0] == load_vehicle("quad-x-450").pwm_to_omega2(pwm)[0]
    assert load_vehicle("quad-x-450").pwm_to_omega2(pwm, voltage=volts)[0] == v.pwm_to_omega2(pwm)[0]
    # the keys read back as written
    w = vehicle_from_dict(tomllib.loads(v.to_toml()))
    assert (w.esc.batt_voltage_max, w.esc.batt_voltage_min) == (16.8, 13.2)


# ------------------------------------------------------------------ PX4
PX4_QUAD_X = {  # PX4 quad X: rotor 0 front-right CCW, 1 rear-left CCW, 2 front-left CW, 3 rear-right CW
    "CA_ROTOR_COUNT": 4,
    "CA_ROTOR0_PX": 0.15, "CA_ROTOR0_PY": 0.15, "CA_ROTOR0_KM": 0.05,
    "CA_ROTOR1_PX": -0.15, "CA_ROTOR1_PY": -0.15, "CA_ROTOR1_KM": 0.05,
    "CA_ROTOR2_PX": 0.15, "CA_ROTOR2_PY": -0.15, "CA_ROTOR2_KM": -0.05,
    "CA_ROTOR3_PX": -0.15, "CA_ROTOR3_PY": 0.15, "CA_ROTOR3_KM": -0.05,
    "PWM_MAIN_FUNC1": 103, "PWM_MAIN_FUNC2": 104, "PWM_MAIN_FUNC3": 101, "PWM_MAIN_FUNC4": 102,
    "PWM_MAIN_MIN1": 1100, "PWM_MAIN_MIN2": 1100, "PWM_MAIN_MIN3": 1100, "PWM_MAIN_MIN4": 1100,
    "PWM_MAIN_MAX1": 1950, "PWM_MAIN_MAX2": 1950, "PWM_MAIN_MAX3": 1950, "PWM_MAIN_MAX4": 1950,
    "THR_MDL_FAC": 0.3, "MPC_THR_HOVER": 0.42,
}


def test_px4_control_allocation_params():
    from mavfdi.vehicle_params import vehicle_from_params

    v, notes = vehicle_from_params(PX4_QUAD_X)
    assert v.source == "log parameters" and v.frame == "quad-x" and v.n_motors == 4, notes
    # the layout and spins of CA_ROTORi_*, at the vehicle's arm length (PX4 normalises the
    # positions, and many vehicles keep unit values): here the default vehicle's 0.225 m
    a = 0.225 / np.sqrt(2)
    assert [(m.x_m, m.y_m, m.spin) for m in v.motors] == [
        (pytest.approx(a), pytest.approx(a), "ccw"), (pytest.approx(-a), pytest.approx(-a), "ccw"),
        (pytest.approx(a), pytest.approx(-a), "cw"), (pytest.approx(-a), pytest.approx(a), "cw")]
    assert any("scaled to the default vehicle's arm of 0.225 m" in n and "mean arm of 0.212 m" in n for n in notes)
    unit = {**PX4_QUAD_X, **{f"CA_ROTOR{i}_{c}": (1.0 if PX4_QUAD_X[f"CA_ROTOR{i}_{c}"] > 0 else -1.0)
                             for i in range(4) for c in ("PX", "PY")}}
    same = vehicle_from_params(unit)[0].motors                   # unit values: the same vehicle
    assert [(m.x_m, m.y_m, m.spin, m.servo) for m in same] == [
        (pytest.approx(m.x_m), pytest.approx(m.y_m), m.spin, m.servo) for m in v.motors]
    assert [m.servo for m in v.motors] == [3, 4, 1, 2]  # PWM_MAIN_FUNC3 = 101 = motor 1
    e = v.esc
    assert (e.pwm_min, e.pwm_max, e.spin_min, e.spin_max, e.thrust_expo) == (1100, 1950, 0.0, 1.0, 0.3)
    assert v.torque_coeff == pytest.approx(0.05 * v.thrust_coeff)  # |KM| = kQ / kT
    assert v.hover_thrust == 0.42 and v.mass_kg is None
    # PX4's model, written out: thrust = (1 - f) s + f s^2, s linear between MIN and MAX
    s = (1500 - 1100) / 850
    assert v.pwm_to_omega2(np.array([1500.0]))[0] / v.omega_max_rad_s**2 == pytest.approx(0.7 * s + 0.3 * s * s)
    # PX4 gives an unassigned motor no output
    partial = {k: val for k, val in PX4_QUAD_X.items() if k != "PWM_MAIN_FUNC4"}
    v, notes = vehicle_from_params(partial)
    assert [m.servo for m in v.motors] == [1, 2, 3, 4] and any("motor 2 no output" in n for n in notes)
    # incomplete geometry is not used
    bad = {k: val for k, val in PX4_QUAD_X.items() if k != "CA_ROTOR2_KM"}
    v, notes = vehicle_from_params(bad)
    assert v.source == "default" and any("CA_ROTOR2_KM missing" in n for n in notes)


# ------------------------------------------------------------------ back to parameters
@pytest.mark.parametrize("preset", sorted(set(ARDUPILOT_FRAMES.values()) | {"paper-plus", "paper-x", "quad-x-px4"}))
def test_params_for_vehicle_round_trips(preset):
    from mavfdi.vehicle_params import params_for_vehicle, vehicle_from_params

    n = len(PRESETS[preset])
    data = {**tomllib.loads(GOOD), "mass_kg": 0.45 * n, "frame": {"preset": preset, "arm_length_m": 0.3}}
    v = vehicle_from_dict(data)  # hover thrust ~0.3, inside ArduPilot's MOT_THST_HOVER limits
    p = params_for_vehicle(v)
    assert "FRAME_CLASS" in p and sum(1 for k in p if k.endswith("_FUNCTION") and p[k]) == v.n_motors
    assert p["MOT_THST_HOVER"] == pytest.approx(v.hover_omega2() / v.omega_max_rad_s**2)
    w, notes = vehicle_from_params(p)
    if preset in ARDUPILOT_FRAMES.values():
        assert ARDUPILOT_FRAMES[(int(p["FRAME_CLASS"]), int(p["FRAME_TYPE"]))] == preset
    # the same effectiveness per output channel (the default arm length, so compare directions)
    col = {m.servo: normalised_B(v)[:, i] for i, m in enumerate(v.motors)}
    col_w = {m.servo: normalised_B(w)[:, i] for i, m in enumerate(w.motors)}
    assert col.keys() == col_w.keys()
    for ch in col:
        np.testing.assert_allclose(col_w[ch], col[ch], atol=1e-9, err_msg=f"{preset} output {ch}")
    assert w.hover_omega2() == pytest.approx(v.hover_omega2())


def test_params_for_a_custom_layout_has_no_frame_class():
    from mavfdi.vehicle_params import params_for_vehicle

    data = {"frame": {"motor": [{"x_m": 0.2, "y_m": 0.0, "spin": "cw"}, {"x_m": 0.0, "y_m": 0.3, "spin": "ccw"},
                                {"x_m": -0.2, "y_m": 0.0, "spin": "cw"}, {"x_m": 0.0, "y_m": -0.3, "spin": "ccw"},
                                {"x_m": 0.1, "y_m": 0.1, "spin": "cw"}]},
            "inertia": {"ixx": 0.01, "iyy": 0.01, "izz": 0.02},
            "rotor": {"thrust_coeff": 1e-5, "torque_coeff": 1e-7, "omega_max_rad_s": 1000}}
    v = vehicle_from_dict(data)
    assert v.frame == "custom"
    p = params_for_vehicle(v)
    assert "FRAME_CLASS" not in p and [p[f"SERVO{k}_FUNCTION"] for k in range(1, 6)] == [33, 34, 35, 36, 37]
    assert "MOT_THST_HOVER" not in p  # no mass, no hover thrust


def test_a_vehicle_without_mass_runs_the_detector_and_says_where_its_hover_came_from(tmp_path):
    """No mass is assumed: the detector takes the hover from MOT_THST_HOVER, the data, or
    ArduPilot's default hover throttle, and says which."""
    from dataclasses import replace

    from mavfdi.monitor import Detector

    v = vehicle_from_dict(tomllib.loads(GOOD))
    det = Detector(v)
    assert det.vehicle.mass_kg is None and det.hover_source == "default hover throttle"
    assert det.hover_omega2 == pytest.approx(0.35 * v.omega_max_rad_s ** 2)
    assert Detector(v, hover_omega2=1.0e5).hover_source == "flight data"
    d = Detector(replace(v, hover_thrust=0.3))
    assert d.hover_source == "MOT_THST_HOVER" and d.hover_omega2 == pytest.approx(0.3 * v.omega_max_rad_s ** 2)


# ------------------------------------------------------------------ file keys, source, frame name
@pytest.mark.parametrize("old,new,message", [
    ("time_constant_s = 0.02", "time_const_s = 0.02",
     "unknown key 'rotor.time_const_s' (did you mean 'rotor.time_constant_s'?)"),
    ("[esc]", "[ESC]", "unknown table [ESC] (did you mean [esc]?)"),
    ('name = "t"', 'nmae = "t"', "unknown key 'nmae' (did you mean 'name'?)"),
    ('name = "t"', 'name = "t"\ntime_constant_s = 0.02',
     "unknown key 'time_constant_s' (did you mean 'rotor.time_constant_s'?)"),
    ("[inertia]", "time_constant_s = 0.02\n[inertia]",
     "unknown key 'frame.time_constant_s' (did you mean 'rotor.time_constant_s'?)"),
    ("preset = ", "prest = ", "unknown key 'frame.prest' (did you mean 'frame.preset'?)"),
    ("[rotor]", "[rotors]", "unknown table [rotors] (did you mean [rotor]?)"),
    ("pwm_min = 1000", "colour = 1", "unknown key 'esc.colour'; valid keys in [esc]: pwm_min"),
])
def test_unknown_key_is_an_error_with_the_closest_valid_key(tmp_path, old, new, message):
    assert old in GOOD
    p = tmp_path / "bad.toml"
    p.write_text(GOOD.replace(old, new, 1))
    with pytest.raises(VehicleError) as info:
        load_vehicle(p)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_unknown_motor_key_names_the_entry():
    data = {**tomllib.loads(GOOD), "frame": {"motor": [
        {"x_m": 0.1, "y_m": 0.1, "spin": "ccw"}, {"x_m": -0.1, "y_m": -0.1, "spin": "ccw"},
        {"x_m": 0.1, "y_m": -0.1, "spin": "cw", "sevro": 3}, {"x_m": -0.1, "y_m": 0.1, "spin": "cw"}]}}
    with pytest.raises(VehicleError, match=re.escape("'frame.motor[2].sevro' (did you mean 'frame.motor[2].servo'?)")):
        vehicle_from_dict(data)


def test_unknown_preset_suggests_the_ardupilot_one():
    data = {**tomllib.loads(GOOD), "frame": {"preset": "hexa-x", "arm_length_m": 0.3}}
    with pytest.raises(VehicleError, match="did you mean 'hexa-x-ardupilot'"):
        vehicle_from_dict(data)


def test_source_and_frame_name():
    assert load_vehicle(None).source == "default" and load_vehicle("quad-x-450").source == "file"
    assert load_vehicle(None).frame == "quad-x" and load_vehicle("paper").frame == "quad-plus"
    assert load_vehicle("paper-x").frame == "quad-x"
    # a V frame's motors are an X layout; the written file keeps the declared name
    data = {**tomllib.loads(GOOD), "frame": {"preset": "quad-v-ardupilot", "arm_length_m": 0.25}}
    v = vehicle_from_dict(data)
    assert v.frame == "quad-v"
    w = vehicle_from_dict(tomllib.loads(v.to_toml()))
    assert w.frame == "quad-v" and w.preset is None
    # an explicit-motor file is recognised from its geometry
    assert vehicle_from_dict(tomllib.loads(load_vehicle("quad-x-450").to_toml())).frame == "quad-x"


def test_to_toml_of_the_builtins_is_unchanged_by_the_new_keys():
    text = load_vehicle("quad-x-450").to_toml()
    assert "batt_voltage" not in text and "\nname = " not in text.split("[frame]")[1]
    assert text.startswith('name = "quad-x-450"\nmass_kg = 1.6\n\n[frame]\n# derived from preset')
    v = vehicle_from_dict(tomllib.loads(GOOD))
    assert "mass_kg" not in v.to_toml() and vehicle_from_dict(tomllib.loads(v.to_toml())).mass_kg is None


def test_is_vehicle_param():
    from mavfdi.vehicle_params import is_vehicle_param

    for name in ("FRAME_CLASS", "FRAME", "SERVO12_FUNCTION", "MOT_THST_HOVER", "MOT_BAT_VOLT_MAX", "RC3_MIN",
                 "CA_ROTOR3_KM", "PWM_MAIN_FUNC2", "THR_MDL_FAC", "MPC_THR_HOVER"):
        assert is_vehicle_param(name), name
    for name in ("RC1_MIN", "SERVO1_MIN", "ATC_RAT_RLL_P", "FRAMES"):
        assert not is_vehicle_param(name), name


@pytest.mark.parametrize("auto,frame,n", [(4001, "quad-x", 4), (4011, "quad-x", 4), (5001, "quad-plus", 4),
                                          (6001, "hexa-x", 6), (7001, "hexa-plus", 6), (8001, "octa-x", 8),
                                          (10016, "quad-x", 4), (12001, "octa-quad-x", 8)])
def test_px4_airframes_before_control_allocation(auto, frame, n):
    from mavfdi.vehicle_params import vehicle_from_params

    v, notes = vehicle_from_params({"SYS_AUTOSTART": auto, "MAV_TYPE": 2, "PWM_MAIN_MIN": 1075.0,
                                    "PWM_MAIN_MAX": 1950.0, "PWM_MAIN_MIN1": -1.0, "RC3_MIN": 990.0})
    assert v.source == "log parameters" and v.frame == frame and v.n_motors == n, notes
    assert [m.servo for m in v.motors] == list(range(1, n + 1))       # the legacy mixer: motor i on MAIN i
    assert (v.esc.pwm_min, v.esc.pwm_max) == (1075.0, 1950.0)          # -1 = unset: PWM_MAIN_MIN, not RC3_MIN


def test_px4_standard_vtol_is_its_lift_quad_and_other_vtols_are_not_modelled():
    from mavfdi.vehicle_params import vehicle_from_params

    v, _ = vehicle_from_params({"SYS_AUTOSTART": 13014, "MAV_TYPE": 22})
    assert v.frame == "quad-x" and v.source == "log parameters"
    v, notes = vehicle_from_params({"SYS_AUTOSTART": 13200, "MAV_TYPE": 20})
    assert v.source == "default" and any("not modelled" in n for n in notes)
