"""mavfdi.mavlink.stream: messages to samples, the same on a live link as from a file."""

from __future__ import annotations

import numpy as np
import pytest

from mavfdi.mavlink import (LiveSource, MavEncoder, VehicleStream, esc_overrides_from_params,
                            is_vehicle_heartbeat, message_to_samples, open_link, parse_packets, read_log)
from mavfdi.vehicle import load_vehicle
from tests.support.flights import flight, hb, write_tlog
from tests.support.net import free_udp_port

VEH = load_vehicle()


def test_live_stream_and_file_give_the_same_samples(tmp_path):
    recs = flight(1.0, gyro="SCALED_IMU", gyro_hz=100, boot0_s=30.0)
    p = write_tlog(tmp_path / "l.tlog", recs)
    d = read_log(p, VEH)
    st = VehicleStream(1, 1)
    gyro_t, servo_t = [], []
    for t, pkt in recs:
        (msg,) = parse_packets(pkt)
        msg.t_wall = t
        for s in message_to_samples(msg, st):
            if type(s).__name__ == "GyroSample":
                gyro_t.append(s.t_s)
            elif type(s).__name__ == "ServoSample":
                servo_t.append(s.t_s)
    np.testing.assert_array_equal(gyro_t, d.arrays.gyro_t)
    np.testing.assert_array_equal(servo_t, d.arrays.servo_t)


def test_live_source_follows_only_vehicles():
    port = free_udp_port()
    with open_link(f"udpin:127.0.0.1:{port}") as rx, open_link(f"udpout:127.0.0.1:{port}") as tx:
        src = LiveSource(rx)
        gcs, veh = MavEncoder(255, 190), MavEncoder(3, 1)
        tx.send_bytes(hb(gcs, mav_type=6, autopilot=8))
        tx.send_bytes(hb(veh))
        for i in range(5):
            tx.send_bytes(veh.encode("ATTITUDE", time_boot_ms=1000 + 10 * i, roll=0, pitch=0, yaw=0,
                                     rollspeed=0.5, pitchspeed=0, yawspeed=0))
        got = []
        for _ in range(7):
            got += src.recv(1.0)
        assert list(src.vehicles) == [(3, 1)]
        gy = [s for sid, s in got if type(s).__name__ == "GyroSample"]
        assert len(gy) == 5 and all(sid == 3 for sid, _ in got)
        assert gy[0].omega_rad_s[0] == pytest.approx(0.5)


def test_who_is_a_vehicle():
    assert is_vehicle_heartbeat(2, 3)            # quadrotor, ArduPilot
    assert is_vehicle_heartbeat(1, 12)           # fixed wing, PX4: a vehicle, not a multirotor
    assert not is_vehicle_heartbeat(6, 8)        # ground station
    assert not is_vehicle_heartbeat(18, 3)       # onboard controller (another mavfdi)
    assert not is_vehicle_heartbeat(2, 8)        # a quad type without an autopilot


def test_mot_pwm_zero_means_rc3_and_a_nan_is_ignored():
    out, notes = esc_overrides_from_params({"MOT_PWM_MIN": 0.0, "RC3_MIN": 1100.0, "MOT_PWM_MAX": 0.0,
                                            "MOT_SPIN_MIN": float("nan")})
    assert out == {"pwm_min": 1100.0}
    assert any("RC3_MIN" in n for n in notes) and any("no RC3_MAX" in n for n in notes)
    assert any("MOT_SPIN_MIN" in n and "not finite" in n for n in notes)
