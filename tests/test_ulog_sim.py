"""Simulated PX4 ULog flights through the .ulg reader and the detector: the loss named and
sized, at PX4's rates, and measured rotor speed from esc_status."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavfdi.analysis import analyze_file
from mavfdi.sim.plant import SimConfig
from mavfdi.sim.ulog import write_simulated_ulog
from mavfdi.vehicle import load_vehicle

VEH = load_vehicle(None)


def _flight(tmp_path, gyro_hz, servo_hz, seed, **fault):
    p = tmp_path / "f.ulg"
    truth = write_simulated_ulog(p, VEH, SimConfig(seed=seed, **fault), 20.0, gyro_hz, servo_hz, vehicle_file=False)
    return p, truth


@pytest.mark.parametrize("gyro_hz,servo_hz,rotor,f,within_s", [(250.0, 250.0, 3, 0.6, 0.2), (250.0, 10.0, 1, 0.3, 1.5)])
def test_a_loss_in_a_px4_log_is_named_at_once_and_sized(tmp_path, gyro_hz, servo_hz, rotor, f, within_s):
    p, truth = _flight(tmp_path, gyro_hz, servo_hz, 21, fault_rotor=rotor, fault_f=f, fault_onset_s=12.0)
    r = analyze_file(p)                       # no vehicle file: the frame from CA_ROTOR_*, PWM_MAIN_FUNCn
    assert r["kind"] == "ulg" and r["vehicle"]["from"] == "log parameters"
    crit = [a for a in r["alerts"] if a["severity"] == "CRITICAL"]
    assert crit and crit[0]["rotor"] == rotor
    assert 0.0 <= crit[0]["t_s"] - truth["onset_s"] <= within_s
    assert r["verdict"]["rotor"] == rotor and abs(r["verdict"]["f"] - f) <= 0.03


def test_a_stalled_motor_in_a_px4_log_is_named_from_esc_status(tmp_path):
    p = tmp_path / "stall.ulg"
    truth = write_simulated_ulog(p, VEH, SimConfig(seed=4, fault_rotor=2, fault_f=0.0, fault_onset_s=12.0,
                                                   fault_kind="stall"),
                                 20.0, 250.0, 50.0, vehicle_file=False, esc_hz=10.0)
    r = analyze_file(p)
    assert r["vehicle"]["rotor_speed"] == ["ESC telemetry"] * 4
    stall = [a for a in r["alerts"] if "not spinning" in a["text"]]
    assert stall and stall[0]["rotor"] == 2 and stall[0]["severity"] == "CRITICAL"
    assert 0.0 <= stall[0]["t_s"] - truth["onset_s"] <= 0.3


def test_esc_telemetry_of_a_vehicle_the_model_does_not_know(tmp_path):
    """A 2 kg quad with other rotors, analysed without its file: its ESC rpm is not the
    default model's, by one factor on every motor.  No check fires in healthy flight, and a
    stall is still named against the other motors' speeds."""
    veh = load_vehicle(Path(__file__).resolve().parents[1] / "benchmarks" / "vehicles" / "x500-like.toml")
    ok = tmp_path / "ok.ulg"
    write_simulated_ulog(ok, veh, SimConfig(seed=8, manoeuvre="moderate"), 20.0, 250.0, 50.0, vehicle_file=False,
                         esc_hz=10.0)
    r = analyze_file(ok)
    assert r["vehicle"]["rotor_speed"] == ["ESC telemetry"] * 4
    assert not [a for a in r["alerts"] if a["severity"] in ("WARNING", "CRITICAL")], r["alerts"]
    st = tmp_path / "stall.ulg"
    truth = write_simulated_ulog(st, veh, SimConfig(seed=8, fault_rotor=3, fault_f=0.0, fault_onset_s=12.0,
                                                    fault_kind="stall"), 20.0, 250.0, 50.0, vehicle_file=False,
                                 esc_hz=10.0)
    r = analyze_file(st)
    stall = [a for a in r["alerts"] if "not spinning" in a["text"]]
    assert stall and stall[0]["rotor"] == 3 and 0.0 <= stall[0]["t_s"] - truth["onset_s"] <= 0.3
