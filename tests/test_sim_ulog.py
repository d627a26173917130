"""The simulator's PX4 ULog (.ulg) files, read back by PX4's own parser (pyulog).

The expected layouts below are PX4's (PX4 1.15/1.16 logs of real vehicles), padding
included, written out here so that the writer's layout rules are checked against them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from pyulog import ULog

from mavfdi.mavlink import parse_packets
from mavfdi.sim import SimConfig, simulate_flight
from mavfdi.sim.emitter import EmitterConfig, split_tlog, write_simulated_log
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.ulog import (BOOT0_S, PREARM_S, ULogWriter, layout, px4_formats, px4_params, ulog_bytes,
                             write_simulated_ulog)
from mavfdi.vehicle import load_vehicle
from mavfdi.vehicle_params import vehicle_from_params
from tests.support.cli import run_mavfdi

PX4_LAYOUTS = {
    "vehicle_angular_velocity": "uint64_t timestamp;uint64_t timestamp_sample;float[3] xyz;float[3] xyz_derivative",
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
                       "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2;"
                       "uint32_t accelerometer_integral_dt;uint8_t accelerometer_clipping;uint8_t gyro_clipping;"
                       "uint8_t accel_calibration_count;uint8_t gyro_calibration_count",
    "actuator_outputs": "uint64_t timestamp;uint32_t noutputs;float[16] output;uint8_t[4] _padding0",
    "actuator_motors": "uint64_t timestamp;uint64_t timestamp_sample;float[12] control;uint16_t reversible_flags;"
                       "uint8_t[6] _padding0",
    "vehicle_status": "uint64_t timestamp;uint64_t armed_time;uint64_t takeoff_time;uint64_t nav_state_timestamp;"
                      "uint32_t valid_nav_states_mask;uint32_t can_set_nav_states_mask;"
                      "uint16_t failure_detector_status;uint8_t arming_state;uint8_t latest_arming_reason;"
                      "uint8_t latest_disarming_reason;uint8_t nav_state_user_intention;uint8_t nav_state;"
                      "uint8_t executor_in_charge;uint8_t hil_state;uint8_t vehicle_type;bool failsafe;"
                      "bool failsafe_and_user_took_over;uint8_t failsafe_defer_state;bool gcs_connection_lost;"
                      "uint8_t gcs_connection_lost_counter;bool high_latency_data_link_lost;bool is_vtol;"
                      "bool is_vtol_tailsitter;bool in_transition_mode;bool in_transition_to_fw;"
                      "uint8_t system_type;uint8_t system_id;uint8_t component_id;bool safety_button_available;"
                      "bool safety_off;bool power_input_valid;bool usb_connected;bool open_drone_id_system_present;"
                      "bool open_drone_id_system_healthy;bool parachute_system_present;"
                      "bool parachute_system_healthy;bool rc_calibration_in_progress;bool calibration_enabled;"
                      "bool pre_flight_checks_pass;uint8_t[6] _padding0",
    "actuator_armed": "uint64_t timestamp;bool armed;bool prearmed;bool ready_to_arm;bool lockdown;"
                      "bool manual_lockdown;bool force_failsafe;bool in_esc_calibration_mode;uint8_t[1] _padding0",
    "vehicle_land_detected": "uint64_t timestamp;bool freefall;bool ground_contact;bool maybe_landed;bool landed;"
                             "bool in_ground_effect;bool in_descend;bool has_low_throttle;bool vertical_movement;"
                             "bool horizontal_movement;bool rotational_movement;"
                             "bool close_to_ground_or_skipped_check;bool at_rest;uint8_t[4] _padding0",
    "esc_report": "uint64_t timestamp;uint32_t esc_errorcount;int32_t esc_rpm;float esc_voltage;float esc_current;"
                  "float esc_temperature;uint16_t failures;uint8_t esc_address;uint8_t esc_cmdcount;"
                  "uint8_t esc_state;uint8_t actuator_function;int8_t esc_power;uint8_t[5] _padding0",
    "esc_status": "uint64_t timestamp;uint16_t counter;uint8_t esc_count;uint8_t esc_connectiontype;"
                  "uint8_t esc_online_flags;uint8_t esc_armed_flags;uint8_t[2] _padding0;esc_report[8] esc",
}
BATTERY_FIELDS = ("voltage_v", "current_a", "remaining", "discharged_mah", "cell_count", "connected")


def _fields(spec: str) -> list[tuple[str, int, str]]:
    out = []
    for item in spec.split(";"):
        typ, name = item.split()
        base, _, n = typ.partition("[")
        out.append((base, int(n.rstrip("]")) if n else 0, name))
    return out


def read_ulog(path, capsys) -> ULog:
    """pyulog's reading of ``path``, which must print nothing (its warnings) and find no corruption."""
    capsys.readouterr()
    u = ULog(str(path))
    printed = capsys.readouterr()
    assert printed.out == "" and printed.err == "", printed
    assert not u.file_corruption
    return u


def _data(u: ULog, name: str, multi_id: int = 0) -> dict:
    return next(d for d in u.data_list if d.name == name and d.multi_id == multi_id).data


def _rotor_rpm(res, every: int = 20):
    """Rotor speeds, rpm, from the plant's Omega^2 at every ``every``-th gyro sample."""
    t = res.gyro_t[::every]
    k = np.clip(np.floor(t / res.config.dt_s + 1e-9).astype(int), 0, len(res.t) - 1)
    return t, np.sqrt(res.u_omega2[k]) * 60.0 / (2.0 * np.pi)


@pytest.fixture(scope="module")
def flight():
    veh = load_vehicle("quad-x-450")
    cfg = SimConfig(seed=11, manoeuvre="moderate", fault_rotor=3, fault_f=0.6, fault_onset_s=1.0)
    return simulate_flight(veh, cfg, 2.0, 200.0, 50.0)


@pytest.fixture(scope="module")
def flight_ulg(flight, tmp_path_factory):
    p = tmp_path_factory.mktemp("ulg") / "flight.ulg"
    p.write_bytes(ulog_bytes(flight, rotor_rpm=_rotor_rpm(flight)))
    return p


# ------------------------------------------------------------------ the writer
def test_layout_pads_as_px4():
    """Padding fields where the C layout needs them, named _paddingN, and the size logged
    without the padding at the end (PX4's o_size_no_padding)."""
    fmt = layout("actuator_outputs", "uint64_t timestamp;uint32_t noutputs;float[16] output")
    assert [f.spec for f in fmt.fields][-1] == "uint8_t[4] _padding0"
    assert (fmt.size, fmt.size_logged) == (80, 76)
    rep = layout("esc_report", PX4_LAYOUTS["esc_report"].rsplit(";", 1)[0])
    st = layout("esc_status", PX4_LAYOUTS["esc_status"].replace("uint8_t[2] _padding0;", ""), {"esc_report": rep})
    assert st.spec == "esc_status:" + PX4_LAYOUTS["esc_status"] + ";"
    assert (st.size, st.size_logged) == (16 + 8 * 40, 16 + 8 * 40)
    with pytest.raises(ValueError, match="unknown type"):
        layout("x", "uint64_t timestamp;nothing[2] y")


def test_writer_reads_back_nested_and_multi_instance(tmp_path, capsys):
    w = ULogWriter(start_us=5_000_000)
    px4_formats(w, ["esc_status", "battery_status"])
    w.add_info("sys_name", "PX4")
    w.add_info("ver_sw_release", 0x010F00FF, "uint32_t")
    w.add_parameter("MOT_POLE_COUNT", 14)
    w.add_parameter("THR_MDL_FAC", 0.3)
    esc = [{"esc_rpm": 1000 * (i + 1), "esc_voltage": 15.5, "esc_temperature": 30.0 + i} for i in range(4)]
    for k in range(3):
        w.add_message("esc_status", timestamp=5_000_000 + 100_000 * k, counter=k, esc_count=4, esc=esc)
    for inst, volts in ((0, 16.1), (1, 12.2)):
        r = w.records("battery_status", 4)
        r["timestamp"] = 5_000_000 + 200_000 * np.arange(4) + inst
        r["voltage_v"] = volts - 0.1 * np.arange(4)
        r["id"] = inst + 1
        w.add_data("battery_status", r, multi_id=inst)
    w.add_logging(5_100_000, "[commander] Armed by external command")
    w.add_parameter_change(5_300_000, "THR_MDL_FAC", 0.4)
    p = w.write(tmp_path / "w.ulg")
    u = read_ulog(p, capsys)
    assert u.start_timestamp == 5_000_000
    assert u.msg_info_dict["sys_name"] == "PX4" and u.msg_info_dict["ver_sw_release"] == 0x010F00FF
    assert u.initial_parameters["MOT_POLE_COUNT"] == 14 and isinstance(u.initial_parameters["MOT_POLE_COUNT"], int)
    assert u.initial_parameters["THR_MDL_FAC"] == pytest.approx(0.3)
    assert [(n, v) for _, n, v in u.changed_parameters] == [("THR_MDL_FAC", pytest.approx(0.4))]
    assert [m.message for m in u.logged_messages] == ["[commander] Armed by external command"]
    for name in ("esc_status", "esc_report"):
        assert u.message_formats[name].fields == _fields(PX4_LAYOUTS[name])
    d = _data(u, "esc_status")
    assert d["counter"].tolist() == [0, 1, 2]
    for i in range(8):
        assert d[f"esc[{i}].esc_rpm"].tolist() == [1000 * (i + 1) if i < 4 else 0] * 3
    assert d["esc[3].esc_temperature"].tolist() == [33.0] * 3
    assert d["esc[0].esc_voltage"].dtype == np.float32 and d["esc[0].esc_rpm"].dtype == np.int32
    for inst, volts in ((0, 16.1), (1, 12.2)):
        b = _data(u, "battery_status", inst)
        np.testing.assert_array_equal(b["voltage_v"], np.float32(volts - 0.1 * np.arange(4)))
        assert set(b["id"].tolist()) == {inst + 1}


def test_writer_refuses_what_ulog_cannot_hold():
    w = ULogWriter()
    w.add_format("no_time", "float x")
    with pytest.raises(ValueError, match="timestamp"):
        w.add_message("no_time", x=1.0)
    with pytest.raises(ValueError, match="int32_t or float"):
        w.add_parameter("FLAG", True)
    with pytest.raises(ValueError, match="int32_t"):
        w.add_parameter("BIG", 2**31)
    with pytest.raises(ValueError, match="no format"):
        w.records("nothing", 1)


# ------------------------------------------------------------ a simulated flight
def test_flight_topics_have_px4_fields_and_types(flight_ulg, capsys):
    u = read_ulog(flight_ulg, capsys)
    topics = {(d.name, d.multi_id) for d in u.data_list}
    assert topics == {("vehicle_angular_velocity", 0), ("sensor_combined", 0), ("actuator_outputs", 0),
                      ("actuator_outputs", 1), ("actuator_motors", 0), ("vehicle_status", 0),
                      ("actuator_armed", 0), ("vehicle_land_detected", 0), ("battery_status", 0),
                      ("esc_status", 0)}
    for name, spec in PX4_LAYOUTS.items():
        assert u.message_formats[name].fields == _fields(spec), name
    bat = [f[2] for f in u.message_formats["battery_status"].fields]
    assert all(f in bat for f in BATTERY_FIELDS)
    assert u.msg_info_dict["sys_name"] == "PX4"
    for d in u.data_list:     # timestamps on the boot clock, in us, never going back
        ts = d.data["timestamp"].astype(np.int64)
        assert np.all(np.diff(ts) >= 0), d.name
        assert ts[0] >= u.start_timestamp


def test_gyro_is_the_simulators_samples(flight, flight_ulg, capsys):
    u = read_ulog(flight_ulg, capsys)
    av = _data(u, "vehicle_angular_velocity")
    sc = _data(u, "sensor_combined")
    want_us = np.round((flight.gyro_t + BOOT0_S) * 1e6).astype(np.uint64)
    np.testing.assert_array_equal(av["timestamp_sample"], want_us)
    np.testing.assert_array_equal(sc["timestamp"], want_us)
    for i in range(3):
        np.testing.assert_array_equal(av[f"xyz[{i}]"], flight.gyro[:, i].astype(np.float32))
        np.testing.assert_array_equal(sc[f"gyro_rad[{i}]"], flight.gyro[:, i].astype(np.float32))
    # hovering: the accelerometer holds the vehicle up against gravity (FRD, -z)
    assert np.median(sc["accelerometer_m_s2[2]"]) == pytest.approx(-9.81, abs=0.5)
    assert set(sc["gyro_integral_dt"].tolist()) == {5000}


def test_outputs_equal_the_tlogs_servo_output_raw(tmp_path, capsys):
    veh = load_vehicle("quad-x-450")

    def cfg():
        return SimConfig(seed=5, manoeuvre="aggressive", fault_rotor=1, fault_f=0.5, fault_onset_s=0.8)

    write_simulated_log(tmp_path / "a.tlog", veh, cfg(), EmitterConfig(seed=5, send_params_at_start=True), 1.5)
    truth = write_simulated_ulog(tmp_path / "b.ulg", veh, cfg(), 1.5, 200.0, 50.0)
    msgs = parse_packets(b"".join(p for _, p in split_tlog((tmp_path / "a.tlog").read_bytes())))
    s = [m for m in msgs if m.name == "SERVO_OUTPUT_RAW"]
    u = read_ulog(tmp_path / "b.ulg", capsys)
    out = _data(u, "actuator_outputs")
    assert len(s) == len(out["timestamp"]) == truth["messages"]["actuator_outputs"] == 76
    np.testing.assert_array_equal(out["timestamp"], [m.fields["time_usec"] for m in s])
    for ch in range(16):
        np.testing.assert_array_equal(out[f"output[{ch}]"], [m.fields[f"servo{ch + 1}_raw"] for m in s])
    assert set(out["noutputs"].tolist()) == {8}
    # actuator_motors: each motor's thrust 0..1 from its output, NaN past the motors
    mot = _data(u, "actuator_motors")
    pwm = np.array([[m.fields[f"servo{mo.servo}_raw"] for mo in veh.motors] for m in s], dtype=float)
    want = veh.esc.pwm_to_thrust_fraction(pwm)
    for i in range(4):
        np.testing.assert_allclose(mot[f"control[{i}]"], want[:, i], rtol=1e-6)
    assert all(np.isnan(mot[f"control[{i}]"]).all() for i in range(4, 12))
    assert truth["onset_s"] == pytest.approx(0.8)       # from the flight's start, as in a .tlog


@pytest.mark.parametrize("name, autostart, mav_type", [("quad-x-450", 4001, 2), ("hexa-x", 6001, 13),
                                                         ("octa-x", 8001, 14), ("quad-plus-450", 0, 2)])
def test_params_describe_the_vehicle(name, autostart, mav_type, tmp_path, capsys):
    veh = frame_vehicle(name)
    res = simulate_flight(veh, SimConfig(seed=2), 0.3, 100.0, 20.0)
    (tmp_path / "p.ulg").write_bytes(ulog_bytes(res))
    p = read_ulog(tmp_path / "p.ulg", capsys).initial_parameters
    assert p == pytest.approx(px4_params(veh))
    assert (p["SYS_AUTOSTART"], p["MAV_TYPE"], p["CA_AIRFRAME"], p["CA_ROTOR_COUNT"]) == \
        (autostart, mav_type, 0, veh.n_motors)
    for k in ("SYS_AUTOSTART", "MAV_TYPE", "CA_ROTOR_COUNT", "PWM_MAIN_FUNC1", "PWM_MAIN_MIN1", "BAT1_N_CELLS"):
        assert isinstance(p[k], int), k
    for i, m in enumerate(veh.motors):
        assert (p[f"CA_ROTOR{i}_PX"], p[f"CA_ROTOR{i}_PY"]) == (pytest.approx(m.x_m), pytest.approx(m.y_m))
        assert (p[f"CA_ROTOR{i}_KM"] > 0) == (m.spin == "ccw")     # PX4: KM > 0 for a CCW rotor
        assert p[f"CA_ROTOR{i}_KM"] == pytest.approx((1 if m.spin == "ccw" else -1) * veh.torque_coeff
                                                      / veh.thrust_coeff)
        assert p[f"PWM_MAIN_FUNC{m.servo}"] == 101 + i
    assert p["THR_MDL_FAC"] == pytest.approx(veh.esc.thrust_expo)
    assert p["MPC_THR_HOVER"] == pytest.approx(veh.hover_omega2() / veh.omega_max_rad_s ** 2, rel=1e-6)
    # mavfdi's PX4 parameter reading gives the vehicle back: geometry, spins, outputs, ESC map
    # (the layout: PX4 normalises CA_ROTORi_PX/PY, so the reader keeps their shape at the
    # vehicle's arm length, here the default vehicle's)
    back, _notes = vehicle_from_params(p, None)
    k = np.mean([np.hypot(m.x_m, m.y_m) for m in back.motors]) / np.mean([np.hypot(m.x_m, m.y_m) for m in veh.motors])
    assert [(round(m.x_m, 5), round(m.y_m, 5), m.spin, m.servo) for m in back.motors] == \
        [(round(m.x_m * k, 5), round(m.y_m * k, 5), m.spin, m.servo) for m in veh.motors]
    pwm = np.linspace(1000, 2000, 41)
    np.testing.assert_allclose(back.esc.pwm_to_thrust_fraction(pwm), veh.esc.pwm_to_thrust_fraction(pwm),
                               atol=1e-6)


def test_arming_times(flight, flight_ulg, capsys):
    u = read_ulog(flight_ulg, capsys)
    start, arm = round((BOOT0_S - PREARM_S) * 1e6), round(BOOT0_S * 1e6)
    assert u.start_timestamp == start
    vs, aa, ld = (_data(u, t) for t in ("vehicle_status", "actuator_armed", "vehicle_land_detected"))
    ts = vs["timestamp"].astype(np.int64)
    assert ts[0] == start and arm in ts.tolist()
    np.testing.assert_array_equal(vs["arming_state"], np.where(ts >= arm, 2, 1))
    np.testing.assert_array_equal(vs["armed_time"], np.where(ts >= arm, arm, 0))
    np.testing.assert_array_equal(aa["armed"], (aa["timestamp"] >= arm).astype(np.int8))
    np.testing.assert_array_equal(ld["landed"], (ld["timestamp"] < arm).astype(np.int8))
    assert np.all(np.diff(ts[ts >= arm]) <= 500_000)     # 2 Hz
    assert _data(u, "vehicle_angular_velocity")["timestamp"][0] == arm    # the flight starts at arming
    assert any(m.timestamp == arm and "Armed" in m.message for m in u.logged_messages)


def test_esc_status_carries_the_rotor_speeds(flight, flight_ulg, capsys):
    u = read_ulog(flight_ulg, capsys)
    t, rpm = _rotor_rpm(flight)
    d = _data(u, "esc_status")
    np.testing.assert_array_equal(d["timestamp"], np.round((t + BOOT0_S) * 1e6).astype(np.uint64))
    assert set(d["esc_count"].tolist()) == {4}
    for i in range(8):
        want = np.round(rpm[:, i]).astype(np.int32) if i < 4 else np.zeros(len(t), np.int32)
        np.testing.assert_array_equal(d[f"esc[{i}].esc_rpm"], want)
    assert 3000 < np.median(rpm) < 8000   # ~570 rad/s in hover
    assert d["esc[1].actuator_function"][0] == 102
    with pytest.raises(ValueError, match="rpm"):
        ulog_bytes(flight, rotor_rpm=(t, rpm[:, :3]))


def test_esc_status_absent_without_rotor_speeds(flight, tmp_path, capsys):
    (tmp_path / "n.ulg").write_bytes(ulog_bytes(flight, sensor_combined=False))
    u = read_ulog(tmp_path / "n.ulg", capsys)
    names = {d.name for d in u.data_list}
    assert "esc_status" not in names and "sensor_combined" not in names


def test_output_removal_is_a_parameter_set_in_flight(tmp_path, capsys):
    veh = load_vehicle("quad-x-450")
    res = simulate_flight(veh, SimConfig(seed=3, fault_rotor=2, fault_kind="output_removed", fault_onset_s=0.5),
                          1.0, 100.0, 20.0)
    (tmp_path / "r.ulg").write_bytes(ulog_bytes(res))
    u = read_ulog(tmp_path / "r.ulg", capsys)
    assert u.initial_parameters["PWM_MAIN_FUNC2"] == 102
    assert [(n, v) for _, n, v in u.changed_parameters] == [("PWM_MAIN_FUNC2", 0)]


# ------------------------------------------------------------------ the command
def test_simulate_writes_ulg_through_the_cli(tmp_path, capsys):
    out = tmp_path / "cli.ulg"
    args = ("simulate", "--out", out, "--duration", "1.5", "--seed", "7", "--vehicle", "hexa-x",
            "--fault", "4:0.5@1", "--rate", "HIGHRES_IMU=100", "--rate", "SERVO_OUTPUT_RAW=20")
    r = run_mavfdi(*args)
    assert r.returncode == 0, r.stderr
    assert "wrote" in r.stdout and "hexa-x" in r.stdout
    truth = json.loads((tmp_path / "cli.truth.json").read_text())
    assert (truth["rotor"], truth["f"], truth["onset_s"]) == (4, 0.5, pytest.approx(1.0))
    assert (tmp_path / "cli.toml").exists()
    u = read_ulog(out, capsys)
    assert len(_data(u, "vehicle_angular_velocity")["timestamp"]) == 151
    assert len(_data(u, "actuator_outputs")["timestamp"]) == 31
    assert u.initial_parameters["SYS_AUTOSTART"] == 6001
    # the same seed flies the same flight
    res = simulate_flight(frame_vehicle("hexa-x"), SimConfig(seed=7, fault_rotor=4, fault_f=0.5, fault_onset_s=1.0),
                          1.5, 100.0, 20.0)
    np.testing.assert_array_equal(_data(u, "vehicle_angular_velocity")["xyz[2]"], res.gyro[:, 2].astype(np.float32))
    before = out.read_bytes()
    again = run_mavfdi(*args)
    assert again.returncode != 0 and "exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1
    assert out.read_bytes() == before
    assert run_mavfdi(*args, "--force").returncode == 0


def test_simulate_refuses_other_suffixes(tmp_path):
    r = run_mavfdi("simulate", "--out", tmp_path / "x.log", "--duration", "1")
    assert r.returncode != 0 and ".ulg" in r.stderr and not (tmp_path / "x.log").exists()


def test_jitter_loss_and_a_rate_off(tmp_path, capsys):
    """Jittered, lossy samples keep their order; a topic with no samples is not in the log."""
    veh = load_vehicle("quad-x-450")
    res = simulate_flight(veh, SimConfig(seed=9), 1.0, 250.0, 0.0, jitter_s=0.001, loss=0.2)
    (tmp_path / "j.ulg").write_bytes(ulog_bytes(res))
    u = read_ulog(tmp_path / "j.ulg", capsys)
    names = {d.name for d in u.data_list}
    assert "actuator_motors" not in names and ("actuator_outputs", 0) not in {(d.name, d.multi_id)
                                                                              for d in u.data_list}
    av = _data(u, "vehicle_angular_velocity")
    assert len(av["timestamp"]) == len(res.gyro_t) < 251
    np.testing.assert_array_equal(av["timestamp"], np.round((res.gyro_t + BOOT0_S) * 1e6).astype(np.uint64))
    assert np.all(np.diff(av["timestamp"].astype(np.int64)) > 0)
