"""A real-time run on 127.0.0.1: a ground station reads the MOT_* parameters,
changes a message interval, injects a motor failure and sees the controller react."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from mavfdi.mavlink import open_link
from mavfdi.sim import Plant, SimConfig
from mavfdi.sim.emitter import EmitterConfig, run_live
from mavfdi.vehicle import load_vehicle
from tests.support.net import free_udp_port

pytestmark = pytest.mark.xdist_group("live-2")   # real-time rates on the wall clock

V = load_vehicle("quad-x-450")



class Vehicle(threading.Thread):
    """The simulator on udpout:127.0.0.1:PORT, in a thread until stopped."""

    def __init__(self, port: int, sysid: int = 1, seed: int = 0):
        super().__init__(daemon=True)
        self.console: list[str] = []
        self.stop_flag = False
        self.link = open_link(f"udpout:127.0.0.1:{port}", source_system=sysid, source_component=1)
        self.plant = Plant(V, SimConfig(seed=seed))
        self.cfg = EmitterConfig(sysid=sysid, seed=seed)
        self.em = None

    def run(self):
        self.em = run_live(self.plant, self.cfg, self.link, duration_s=60.0, console=self.console.append,
                           stop=lambda: self.stop_flag)

    def close(self):
        self.stop_flag = True
        self.join(5.0)
        self.link.close()


def collect(gcs, seconds: float, sysid: int = 1) -> list:
    out, end = [], time.monotonic() + seconds
    while time.monotonic() < end:
        m = gcs.recv(0.05)
        if m is not None and m.sysid == sysid:
            out.append(m)
    return out


def wait_for(gcs, name: str, timeout: float = 3.0, sysid: int = 1, **match):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        m = gcs.recv(0.1)
        if m is not None and m.name == name and m.sysid == sysid and all(m.fields.get(k) == v for k, v in match.items()):
            return m
    raise AssertionError(f"no {name} {match} within {timeout} s")


def command(gcs, cmd: int, *params: float, target: int = 1) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    gcs.send("COMMAND_LONG", target_system=target, target_component=1, command=cmd, confirmation=0,
             param1=p[0], param2=p[1], param3=p[2], param4=p[3], param5=p[4], param6=p[5], param7=p[6])


def test_ground_station_session_params_interval_inject_failure():
    port = free_udp_port()
    gcs = open_link(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    veh = Vehicle(port)
    veh.start()
    try:
        hb = wait_for(gcs, "HEARTBEAT")
        assert hb.fields["type"] == 2 and hb.fields["autopilot"] == 3 and hb.fields["base_mode"] & 128
        # a MAVProxy-like heartbeat and an FTP message must not disturb it
        gcs.send("HEARTBEAT", type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
        gcs.send("FILE_TRANSFER_PROTOCOL", target_network=0, target_system=1, target_component=1, payload=[0] * 251)
        # parameters
        gcs.send("PARAM_REQUEST_LIST", target_system=1, target_component=1)
        got, texts = {}, []
        for m in collect(gcs, 0.5):
            if m.name == "PARAM_VALUE":
                got[m.fields["param_id"]] = m.fields["param_value"]
            elif m.name == "STATUSTEXT":
                texts.append(m.fields["text"])
        assert {k: got[k] for k in ("MOT_PWM_MIN", "MOT_PWM_MAX", "MOT_SPIN_MIN", "MOT_SPIN_MAX", "MOT_THST_EXPO")} \
            == {"MOT_PWM_MIN": 1000.0, "MOT_PWM_MAX": 2000.0, "MOT_SPIN_MIN": np.float32(0.15),
                "MOT_SPIN_MAX": np.float32(0.95), "MOT_THST_EXPO": np.float32(0.65)}
        assert (got["FRAME_CLASS"], got["FRAME_TYPE"], got["SERVO4_FUNCTION"], got["SERVO5_FUNCTION"]) == (1, 1, 36, 0)
        assert texts == ["Frame: QUAD/X"]       # ArduPilot's banner on a parameter download
        gcs.send("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="MOT_THST_EXPO", param_index=-1)
        m = wait_for(gcs, "PARAM_VALUE", param_id="MOT_THST_EXPO")
        assert abs(m.fields["param_value"] - 0.65) < 1e-6
        # message interval: HIGHRES_IMU 200 Hz -> 40 Hz
        before = sum(m.name == "HIGHRES_IMU" for m in collect(gcs, 1.0))
        command(gcs, 511, 105, 25000.0)
        ack = wait_for(gcs, "COMMAND_ACK", command=511)
        assert ack.fields["result"] == 0  # ACCEPTED
        after = sum(m.name == "HIGHRES_IMU" for m in collect(gcs, 1.0))
        assert 170 <= before <= 230, before
        assert 30 <= after <= 50, after
        # an unknown command is refused politely
        command(gcs, 31010)
        assert wait_for(gcs, "COMMAND_ACK", command=31010).fields["result"] == 3  # UNSUPPORTED
        # STATUSTEXT is shown on the vehicle's console
        gcs.send("STATUSTEXT", severity=2, text="Potential Thrust Loss (2)", id=0, chunk_seq=0)
        # inject: motor (101), OFF (1), rotor 2, keep 0.5 of its thrust (param4)
        servo_before = np.array([[m.fields[f"servo{i}_raw"] for i in range(1, 5)]
                                 for m in collect(gcs, 1.0) if m.name == "SERVO_OUTPUT_RAW"])
        command(gcs, 420, 101, 1, 2, 0.5)
        ack = wait_for(gcs, "COMMAND_ACK", command=420)
        assert ack.fields["result"] == 0
        msgs = collect(gcs, 2.5)
        servo_after = np.array([[m.fields[f"servo{i}_raw"] for i in range(1, 5)]
                                for m in msgs if m.name == "SERVO_OUTPUT_RAW"][-50:])
        att = [m for m in msgs if m.name == "ATTITUDE"][-10:]
        # the controller drives rotor 2 harder (2x Omega^2), the others about the same
        rise = servo_after.mean(axis=0) - servo_before.mean(axis=0)
        assert rise[1] > 150 and rise[1] > rise[[0, 2, 3]].max() + 120, rise
        assert max(abs(m.fields["roll"]) + abs(m.fields["pitch"]) for m in att) < np.radians(6)
        # a bad instance is denied
        command(gcs, 420, 101, 1, 7, 0.5)
        assert wait_for(gcs, "COMMAND_ACK", command=420).fields["result"] == 2  # DENIED
    finally:
        veh.close()
        gcs.close()
    assert any("Potential Thrust Loss (2)" in line and "CRITICAL" in line for line in veh.console)
    assert veh.plant.fault_rotor == 2 and veh.plant.fault_f == 0.5
    assert veh.em.injected and veh.em.injected[0]["rotor"] == 2


def test_two_vehicles_side_by_side_only_the_target_obeys():
    port = free_udp_port()
    gcs = open_link(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    a, b = Vehicle(port, sysid=1, seed=1), Vehicle(port, sysid=2, seed=2)
    a.start()
    b.start()
    try:
        wait_for(gcs, "HEARTBEAT", sysid=1)
        wait_for(gcs, "HEARTBEAT", sysid=2)
        # a udpin GCS replies to whichever vehicle it heard last, so retry as GCSs do
        for _ in range(20):
            command(gcs, 420, 101, 1, 3, 0.7, target=2)
            try:
                ack = wait_for(gcs, "COMMAND_ACK", timeout=0.3, command=420, sysid=2)
                break
            except AssertionError:
                continue
        assert ack.fields["result"] == 0
        time.sleep(0.3)
    finally:
        a.close()
        b.close()
        gcs.close()
    assert b.plant.fault_rotor == 3 and a.plant.fault_rotor is None


def test_cli_connect_streams_in_real_time():
    from mavfdi.cli import _register, main

    _register()
    port = free_udp_port()
    gcs = open_link(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    t = threading.Thread(target=lambda: _run_cli(main, port), daemon=True)
    t0 = time.monotonic()
    t.start()
    try:
        msgs = collect(gcs, 1.2, sysid=7)
        t.join(10.0)                  # the rest of the 1.5 s flight, whatever its start-up took
        msgs += collect(gcs, 0.2, sysid=7)
    finally:
        t.join(5.0)
        gcs.close()
    assert time.monotonic() - t0 >= 1.4  # real time, not faster
    names = [m.name for m in msgs]
    assert "HIGHRES_IMU" not in names
    imu = [m for m in msgs if m.name == "SCALED_IMU2"]
    # 20 Hz in real time: over the span they arrived in (the simulator's start-up is not in it)
    span = imu[-1].t_wall - imu[0].t_wall
    assert len(imu) >= 0.8 * 1.5 * 20 and span >= 1.2 and (len(imu) - 1) / span >= 0.8 * 20, (len(imu), span)
    assert all(isinstance(m.fields["xgyro"], int) for m in imu)


def _run_cli(main, port):
    try:
        main(["simulate", "--connect", f"udpout:127.0.0.1:{port}", "--duration", "1.5", "--sysid", "7",
              "--gyro-msg", "scaled2", "--rate", "SCALED_IMU2=20"])
    except SystemExit:
        pass
