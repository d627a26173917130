"""PX4 ULog files from real vehicles (tests/data/px4, with their licences): frame, rates, arming
and outputs read right, and no CRITICAL in their healthy flights."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mavfdi.analysis import analyze_file
from mavfdi.errors import LogError
from mavfdi.mavlink import read_log
from mavfdi.samples import ArmedSample
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi

DATA = Path(__file__).parent / "data" / "px4"


def _log(name: str):
    return read_log(DATA / name, load_vehicle(None))


@pytest.fixture(scope="module")
def results():
    return {p.name: analyze_file(p) for p in sorted(DATA.glob("*.ulg"))}


def test_every_real_px4_log_is_read_with_no_critical(results):
    assert len(results) == 4
    for name, r in results.items():
        assert r["kind"] == "ulg", name
        crit = [a for a in r["alerts"] if a["severity"] == "CRITICAL"]
        assert not crit, (name, crit)
        assert r["verdict"]["status"] in ("healthy", "unusable"), (name, r["verdict"])
        assert r["vehicle"]["frame"] == "quad-x" and r["vehicle"]["from"] == "log parameters", (name, r["vehicle"])


def test_control_allocation_quad_frame_rates_and_arming(results):
    r = results["px4-real-quad-83s.ulg"]
    assert r["verdict"]["status"] == "healthy"
    assert "CA_ROTOR_COUNT=4" in r["vehicle"]["detail"] and "PWM_MAIN_FUNC1..4" in r["vehicle"]["detail"]
    assert r["gyro_source"] == "sensor_combined"          # logged at 219 Hz, vehicle_angular_velocity at 50
    assert r["rates_hz"]["gyro"] == pytest.approx(220, rel=0.05)
    assert r["rates_hz"]["servo"] == pytest.approx(10, rel=0.05)
    assert r["vehicle"]["hover"] == "MPC_THR_HOVER"
    assert any("hover_thrust_estimate 0.65" in n for n in r["notes"])   # PX4's own estimate, not the 0.5 default
    d = _log("px4-real-quad-83s.ulg")
    armed = [e for e in d.arrays.events if isinstance(e, ArmedSample)]
    assert armed and armed[0].armed and not armed[-1].armed        # armed in the log, disarmed at its end
    assert d.vehicle_params["SYS_AUTOSTART"] == 4001 and d.vehicle_params["THR_MDL_FAC"] == 0
    # actuator_motors (the motors' thrust 0..1) read as 1000..2000 us, not the PWM outputs
    # (1100..1900 us here) at the same 10 Hz
    assert any(n.startswith("motor commands: actuator_motors") for n in d.notes)
    assert d.vehicle_params["PWM_MAIN_MIN1"] == 1000 and d.vehicle_params["PWM_MAIN_MAX1"] == 2000
    # the CCW pair (1, 2) works harder than the CW pair in this flight
    hover = d.arrays.servo[(d.arrays.servo[:, 0] > 1600), :4]
    assert np.median(hover[:, :2]) > np.median(hover[:, 2:]) + 80


def test_legacy_airframes_from_sys_autostart(results):
    hop = results["px4-real-quad-hop.ulg"]
    assert "SYS_AUTOSTART=4011" in hop["vehicle"]["detail"]
    assert hop["rates_hz"]["gyro"] == pytest.approx(200, rel=0.05)
    d = _log("px4-real-quad-hop.ulg")
    assert d.vehicle_params["PWM_MAIN_MIN"] == 1230           # the one value for every MAIN output
    vtol = results["px4-real-vtol-hover.ulg"]
    assert "SYS_AUTOSTART=13014" in vtol["vehicle"]["detail"]
    assert vtol["gyro_source"] == "vehicle_angular_velocity" and vtol["rates_hz"]["gyro"] == pytest.approx(404, rel=0.05)
    assert any("lift motors read on MAIN5..8" in n for n in vtol["notes"])   # MAIN1..4 drive its servos
    assert vtol["verdict"]["status"] == "healthy"


def test_uavcan_esc_commands_and_rates_too_low_for_a_verdict(results):
    r = results["px4-real-quad-can-escs.ulg"]
    assert "SYS_AUTOSTART=4006" in r["vehicle"]["detail"]
    assert any("UAVCAN ESC commands" in n for n in r["notes"])
    assert r["verdict"]["status"] == "unusable" and r["verdict"]["reason"].startswith("rates too low")
    assert "SDLOG_PROFILE" in r["verdict"]["hint"]
    d = _log("px4-real-quad-can-escs.ulg")
    pwm = d.arrays.servo[:, :4]
    assert 1400 < np.median(pwm[pwm > 1000]) < 1900          # 0..8191 commands on the 1000..2000 us scale


def test_a_file_named_ulg_that_is_not_one_is_one_clear_line(tmp_path):
    p = tmp_path / "flight.ulg"
    p.write_bytes(b"\xfe\x09" + bytes(200))
    with pytest.raises(LogError, match="not a PX4 ULog"):
        read_log(p, load_vehicle(None))
    r = run_mavfdi("analyze", str(p))
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "not a PX4 ULog" in r.stderr


def test_a_truncated_ulog_gives_what_it_can(tmp_path):
    raw = (DATA / "px4-real-quad-83s.ulg").read_bytes()
    p = tmp_path / "cut.ulg"
    p.write_bytes(raw[: len(raw) // 2])
    d = read_log(p, load_vehicle(None))
    assert len(d.arrays.gyro_t) > 1000 and len(d.arrays.servo_t) > 100
    r = run_mavfdi("analyze", str(p), "--json", str(tmp_path / "cut.json"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "cut.json").is_file()


def test_legacy_px4_sdlog2_log_is_read():
    """An excerpt (its first 14 s) of a real PX4 sdlog2 .px4log: a coaxial octocopter, IMU
    GyroX.., OUT0 Out0..7, a TIME record before each group, STAT.ArmS, SYS_AUTOSTART 12001."""
    d = read_log(DATA / "px4-legacy-octo-coax-excerpt.px4log", load_vehicle(None))
    assert d.time_source.startswith("dataflash TIME.StartTime")
    assert d.gyro_rate_hz == pytest.approx(83, rel=0.05) and d.servo_rate_hz == pytest.approx(42, rel=0.05)
    assert np.median(d.arrays.servo[d.arrays.servo[:, 0] > 1200, :8], axis=0).min() > 1300   # 8 motors flying
    armed = [e for e in d.arrays.events if isinstance(e, ArmedSample)]
    assert armed and armed[0].armed
    r = analyze_file(DATA / "px4-legacy-octo-coax-excerpt.px4log")
    assert r["vehicle"]["frame"] == "octa-quad-x" and "SYS_AUTOSTART=12001" in r["vehicle"]["detail"]
