"""The vehicle from the log and from the stream, for a user with no vehicle file.

Logs are written in the real formats (dataflash ``.bin`` through
:mod:`mavfdi.sim.binlog`, ``.tlog`` through the simulator's MAVLink emitter),
each carrying the frame's ArduPilot parameters (FRAME_CLASS / FRAME_TYPE,
SERVOn_FUNCTION, MOT_*, MOT_THST_HOVER) and the "Frame:" text, and are
analysed by the real CLI (in this process, :mod:`tests.support.cli`) with no
``--vehicle`` and no ``X.toml`` beside them.
The live monitor runs as a process against the simulator over UDP on 127.0.0.1.
"""

from __future__ import annotations

import json
import math
import signal
import time

import numpy as np
import pytest

from mavfdi.analysis import vehicle_from_log
from mavfdi.mavlink import MavEncoder, encode_packet, open_link, read_log
from mavfdi.mavlink.stream import PARAMS_KEPT
from mavfdi.selftest import Child, monitor_cmd, simulate_cmd
from mavfdi.sim.binlog import write_simulated_bin
from mavfdi.sim.emitter import EmitterConfig, write_simulated_log
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig
from mavfdi.vehicle import load_vehicle
from mavfdi.vehicle_params import is_vehicle_param
from tests.support.cli import run_mavfdi
from tests.support.net import RecordingHub, free_udp_port

#: preset -> the report's frame name (CW_X, DJI_X and BF_X renumber X: same frame)
FRAMES = {
    "quad-x-ardupilot": "quad-x", "quad-plus-ardupilot": "quad-plus", "quad-h-ardupilot": "quad-h",
    "quad-v-ardupilot": "quad-v", "hexa-x-ardupilot": "hexa-x", "hexa-plus-ardupilot": "hexa-plus",
    "hexa-cw-x-ardupilot": "hexa-x", "octa-x-ardupilot": "octa-x", "octa-plus-ardupilot": "octa-plus",
    "octa-quad-x-ardupilot": "octa-quad-x", "y6b-ardupilot": "y6b", "y6a-ardupilot": "y6a",
}


def run_cli(*args):
    return run_mavfdi(*args)


def _unit(v):
    r = max(math.hypot(m.x_m, m.y_m) for m in v.motors)
    return [(round(m.x_m / r, 6), round(m.y_m / r, 6), m.spin, m.servo) for m in v.motors]


def test_readers_keep_what_vehicle_params_reads():
    assert all(is_vehicle_param(k) for k in PARAMS_KEPT)
    for k in ("FRAME", "FRAME_CLASS", "FRAME_TYPE", "SERVO1_FUNCTION", "SERVO16_FUNCTION", "MOT_THST_HOVER",
              "MOT_BAT_VOLT_MAX", "MOT_BAT_VOLT_MIN", "RC3_MIN", "CA_ROTOR_COUNT", "CA_ROTOR7_KM",
              "PWM_MAIN_FUNC8", "PWM_MAIN_MIN1", "PWM_MAIN_MAX16", "THR_MDL_FAC"):
        assert k in PARAMS_KEPT, k


@pytest.fixture(scope="module")
def frame_logs(tmp_path_factory):
    """Every frame as a .bin and a .tlog without a vehicle file (two through the CLI, the rest
    through the same writers in-process), analysed by one ``mavfdi analyze DIR --json``."""
    d = tmp_path_factory.mktemp("frames")
    for fmt in ("bin", "tlog"):
        r = run_cli("simulate", "--out", d / f"hexa-x-ardupilot.{fmt}", "--vehicle", "hexa-x-ardupilot",
                    "--duration", "6", "--no-vehicle-file", "--seed", "3")
        assert r.returncode == 0, r.stderr
        assert "hexa-x, 6 motors" in r.stdout and not (d / "hexa-x-ardupilot.toml").exists()
        (d / "hexa-x-ardupilot.truth.json").rename(d / f"hexa-{fmt}.truth.json")
    for i, preset in enumerate(FRAMES):
        if preset == "hexa-x-ardupilot":
            continue
        v = frame_vehicle(preset)
        cfg = SimConfig(seed=10 + i)
        write_simulated_bin(d / f"{preset}.bin", v, cfg, 6.0, vehicle_file=False)
        (d / f"{preset}.truth.json").unlink()
        write_simulated_log(d / f"{preset}.tlog", v, cfg, EmitterConfig(send_params_at_start=True, seed=i), 6.0,
                            vehicle_file=False)
    out = d / "all.json"
    r = run_cli("analyze", d, "--json", out)
    assert r.returncode == 0, r.stderr
    assert "analysed as the built-in default" not in r.stdout
    return d, {x["source"]: x for x in json.loads(out.read_text())}


@pytest.mark.xdist_group("frame_logs")
@pytest.mark.parametrize("fmt", ["bin", "tlog"])
@pytest.mark.parametrize("preset", list(FRAMES))
def test_frame_motors_and_numbering_from_the_log(frame_logs, preset, fmt):
    d, results = frame_logs
    res = results[f"{preset}.{fmt}"]
    flown = frame_vehicle(preset)
    veh = res["vehicle"]
    assert (veh["frame"], veh["motors"], veh["from"]) == (FRAMES[preset], flown.n_motors, "log parameters"), veh
    assert veh["detail"].startswith("FRAME_CLASS=") and f"SERVO1..{flown.n_motors}_FUNCTION" in veh["detail"]
    assert veh["hover"] == "MOT_THST_HOVER" and "MOT_THST_HOVER=" in veh["detail"]
    assert res["verdict"]["status"] in ("healthy", "unusable")
    # the numbering too: the same motors, spins and outputs as the vehicle flown (at the default arm)
    data = read_log(d / f"{preset}.{fmt}", load_vehicle(None))
    got, src, _, _ = vehicle_from_log(load_vehicle(None), "default", "", data.vehicle_params, data.frame_texts)
    assert src == "log parameters" and got.mass_kg is None
    assert _unit(got) == _unit(flown)
    np.testing.assert_allclose(got.B / np.abs(got.B).max(axis=1, keepdims=True),
                               flown.B / np.abs(flown.B).max(axis=1, keepdims=True), atol=1e-9)


@pytest.mark.parametrize("fmt", ["bin", "tlog"])
def test_hexa_fault_on_motor_5_named_without_a_vehicle_file(tmp_path, fmt):
    p = tmp_path / f"h.{fmt}"
    r = run_cli("simulate", "--out", p, "--vehicle", "hexa-x", "--fault", "5:0.5@8", "--duration", "16",
                "--seed", "5", "--no-vehicle-file")
    assert r.returncode == 0, r.stderr
    truth = json.loads((tmp_path / "h.truth.json").read_text())
    out = tmp_path / "h.json"
    r = run_cli("analyze", p, "--json", out)
    assert r.returncode == 0, r.stderr
    res = json.loads(out.read_text())
    assert res["vehicle"]["from"] == "log parameters" and res["vehicle"]["motors"] == 6
    v = res["verdict"]
    assert v["rotor"] == 5 and abs(v["f"] - 0.5) <= 0.08, v
    assert truth["onset_s"] <= v["onset_s"] <= truth["onset_s"] + 1.0, (v, truth)
    assert not [a for a in res["alerts"] if a["t_s"] < truth["onset_s"]]
    assert "vehicle: hexa-x, 6 motors, from log parameters; hover from MOT_THST_HOVER" in r.stdout


@pytest.mark.parametrize("fmt", ["bin", "tlog"])
def test_hexa_output_5_removed_in_flight_is_named_from_the_parameter(tmp_path, fmt):
    p = tmp_path / f"r.{fmt}"
    r = run_cli("simulate", "--out", p, "--vehicle", "hexa-x", "--remove-output", "5@8", "--duration", "11",
                "--seed", "6", "--no-vehicle-file")
    assert r.returncode == 0, r.stderr
    assert "motor 5's output removed" in r.stdout
    truth = json.loads((tmp_path / "r.truth.json").read_text())
    data = read_log(p, load_vehicle(None))
    assert [(round(e.t_s, 2), e.name, e.value) for e in data.arrays.events
            if getattr(e, "name", "") == "SERVO5_FUNCTION"][-1] == (pytest.approx(truth["onset_s"], abs=0.05),
                                                                     "SERVO5_FUNCTION", 1.0)
    out = tmp_path / "r.json"
    assert run_cli("analyze", p, "--json", out).returncode == 0
    res = json.loads(out.read_text())
    first = [a for a in res["alerts"] if a["severity"] == "CRITICAL"][0]
    assert first["text"] == "FDI: motor 5 output removed" and first["t_s"] - truth["onset_s"] <= 1.0, first
    assert res["vehicle"]["motors"] == 6 and not [a for a in res["alerts"] if a["t_s"] < truth["onset_s"]]


def test_a_log_without_frame_parameters_says_it_used_the_default_and_assumes_no_mass(tmp_path):
    p = tmp_path / "bare.tlog"
    write_simulated_log(p, load_vehicle("quad-x-450"), SimConfig(seed=7),
                        EmitterConfig(send_params_at_start=False, seed=7), 12.0, vehicle_file=False)
    out = tmp_path / "bare.json"
    r = run_cli("analyze", p, "--json", out)
    assert r.returncode == 0, r.stderr
    veh = json.loads(out.read_text())["vehicle"]
    assert veh["from"] == "default" and veh["frame"] == "quad-x" and veh["motors"] == 4
    assert veh["hover"] in ("flight data", "default hover throttle")      # never the default's 1.6 kg
    assert "declares no frame" in veh["detail"]
    assert "vehicle: the log declares no frame: analysed as the built-in default quad-x-450" in r.stdout


def test_a_vehicle_file_keeps_its_frame_and_the_log_fills_its_gaps(tmp_path):
    p = tmp_path / "f.bin"
    write_simulated_bin(p, frame_vehicle("hexa-x"), SimConfig(seed=8), 8.0, vehicle_file=False)
    toml = tmp_path / "mine.toml"          # no mass, no servo channels, no [esc]
    toml.write_text('name = "mine"\n[frame]\npreset = "hexa-x-ardupilot"\narm_length_m = 0.275\n'
                    "[inertia]\nixx = 0.03\niyy = 0.03\nizz = 0.055\n"
                    "[rotor]\nthrust_coeff = 1.2e-5\ntorque_coeff = 2.0e-7\nomega_max_rad_s = 1100\n")
    out = tmp_path / "f.json"
    r = run_cli("analyze", p, "--vehicle", toml, "--json", out)
    assert r.returncode == 0, r.stderr
    veh = json.loads(out.read_text())["vehicle"]
    assert (veh["name"], veh["from"], veh["frame"], veh["motors"], veh["hover"]) == \
        ("mine", "file", "hexa-x", 6, "MOT_THST_HOVER")
    assert veh["detail"].startswith(f"--vehicle {toml}; from the log: SERVO1..6_FUNCTION, ESC MOT_PWM_MIN/MAX")
    assert "MOT_THST_HOVER=" in veh["detail"]
    # a file that disagrees with the log's frame is kept, and the notes say so
    r = run_cli("analyze", p, "--vehicle", "quad-x-450", "--json", out, "--force")
    res = json.loads(out.read_text())
    assert res["vehicle"]["motors"] == 4 and any("CONFLICT" in n for n in res["notes"])
    # and outputs 5-6, which fly the hexa's motors 5 and 6, are not dropped without a word
    assert any(n.startswith("outputs [5, 6] carry motor-like PWM") for n in res["notes"]), res["notes"]
    assert "note: outputs [5, 6] carry motor-like PWM" in r.stdout


# ------------------------------------------------------------------------- live
def _lines(child):
    out, _ = child.output()
    return [json.loads(x) for x in out.splitlines() if x.startswith("{")]


@pytest.mark.e2e
@pytest.mark.xdist_group("live-2")
@pytest.mark.parametrize("requests", [True, False])
def test_monitor_takes_the_hexa_frame_by_param_request_read_and_sends_none_when_told(requests):
    with RecordingHub() as hub:
        sim = Child(simulate_cmd(hub.conn_str, sysid=1, seed=9, duration_s=60, extra=("--vehicle", "hexa-x")),
                    "vehicle")
        extra = () if requests else ("--no-param-requests",)
        mon = Child(monitor_cmd(hub.conn_str, duration_s=60, extra=extra), "monitor")
        try:
            deadline = time.monotonic() + 25
            got = None
            while time.monotonic() < deadline and got is None:
                time.sleep(0.5)
                got = next((e for e in _lines(mon) if e.get("type") == "vehicle_model"), None)
                if not requests and hub.messages(lambda h: h.msg.name == "NAMED_VALUE_FLOAT" and h.msg.compid == 191):
                    time.sleep(4.0)      # publishing for a while: it had every chance to ask
                    break
            # the new model's detector has estimated (on a loaded machine that can take a while)
            while requests and got is not None and time.monotonic() < deadline + 15 and not any(
                    e.get("type") == "values" and len(e.get("f_hat") or ()) == 6 for e in _lines(mon)):
                time.sleep(0.5)
            mon.stop(signal.SIGINT)
            reads = hub.messages(lambda h: h.msg.name == "PARAM_REQUEST_READ")
            lines = _lines(mon)
            model = lines[-1]["vehicles"][0]["vehicle"]
            if requests:
                assert got is not None, mon.output()
                assert (got["frame"], got["motors"], got["from"], got["applied"]) == \
                    ("hexa-x", 6, "log parameters", True)
                assert got["detail"].startswith("FRAME_CLASS=2 FRAME_TYPE=1 (hexa-x), SERVO1..6_FUNCTION")
                names = {str(h.msg.fields["param_id"]).rstrip("\x00") for h in reads}
                assert {"FRAME_CLASS", "FRAME_TYPE", "SERVO5_FUNCTION", "MOT_THST_HOVER"} <= names
                assert {(h.msg.sysid, h.msg.compid) for h in reads} == {(1, 191)}
                assert (model["frame"], model["motors"]) == ("hexa-x", 6)
                assert len(lines[-1]["vehicles"][0]["f_hat"]) == 6
            else:
                assert reads == [] and got is None
                assert lines[-1]["sent"].get("PARAM_REQUEST_READ", 0) == 0
                assert (model["frame"], model["from"]) == ("quad-x", "default")
        finally:
            mon.close()
            sim.close()


@pytest.mark.xdist_group("live-2")
def test_monitor_rebuilds_while_disarmed_and_keeps_the_model_in_flight():
    """A vehicle speaking over a real UDP socket: the first parameters replace the placeholder
    default; a frame change in flight waits for the disarm; SERVOn_FUNCTION in flight is no new model."""
    from mavfdi.live import LiveMonitor
    from mavfdi.mavlink.enums import MAV_AUTOPILOT_ARDUPILOTMEGA, MAV_MODE_FLAG_SAFETY_ARMED, MAV_TYPE_HEXAROTOR
    from mavfdi.vehicle_params import params_for_vehicle

    import socket
    port = free_udp_port()
    link = open_link(f"udpin:127.0.0.1:{port}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = MavEncoder(1, 1)
    events = []
    mon = LiveMonitor(link, None, on_event=events.append, param_requests=False)

    def send(name, **f):
        sock.sendto(encode_packet(enc, name, **f), ("127.0.0.1", port))

    def hb(armed):
        send("HEARTBEAT", type=MAV_TYPE_HEXAROTOR, autopilot=MAV_AUTOPILOT_ARDUPILOTMEGA,
             base_mode=MAV_MODE_FLAG_SAFETY_ARMED if armed else 0, custom_mode=0, system_status=4)

    def params(p):
        for i, (k, v) in enumerate(p.items()):
            send("PARAM_VALUE", param_id=k, param_value=float(v), param_type=9, param_count=len(p), param_index=i)

    def run(seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            mon.poll(0.05)

    def models():
        return [e for e in events if e["type"] == "vehicle_model"]

    try:
        hb(True)
        run(0.3)
        quad = params_for_vehicle(load_vehicle("quad-plus-450"))
        params(quad)
        run(1.6)                                          # settles (1 s), then applied: it was the placeholder
        (m,) = models()
        assert (m["frame"], m["applied"], m["in_flight"]) == ("quad-plus", True, True)
        fv = mon.vehicles[1]
        assert fv.detector.vehicle.frame == "quad-plus"
        params({"SERVO2_FUNCTION": 1.0})                  # an output removed in flight: the command checks'
        run(1.6)
        assert len(models()) == 1 and fv.detector.vehicle.frame == "quad-plus"
        hexa = params_for_vehicle(frame_vehicle("hexa-x"))
        params(hexa)                                      # a new frame in flight: announced, not applied
        run(1.6)
        assert len(models()) == 2 and models()[-1]["applied"] is False and models()[-1]["frame"] == "hexa-x"
        assert "applies at the next disarm" in models()[-1]["text"] and fv.detector.n == 4
        run(1.2)
        assert len(models()) == 2                         # said once
        hb(False)                                         # disarmed: now
        run(0.5)
        assert len(models()) == 3 and models()[-1]["applied"] is True and models()[-1]["in_flight"] is False
        assert fv.detector.n == 6 and fv.detector.vehicle.frame == "hexa-x"
        assert mon.sent.get("PARAM_REQUEST_READ", 0) == 0
    finally:
        sock.close()
        link.close()


def test_mavproxy_module_uses_the_parameters_mavproxy_holds(tmp_path):
    pytest.importorskip("MAVProxy")
    from mavfdi.sim.emitter import split_tlog
    from mavfdi.mavlink import parse_packets
    from mavfdi.vehicle_params import params_for_vehicle
    from tests.test_mavproxy import Clock, FakeMPState, _feed, _load

    v = frame_vehicle("hexa-x")
    path = tmp_path / "h.tlog"
    write_simulated_log(path, v, SimConfig(seed=11), EmitterConfig(send_params_at_start=False, seed=11), 6.0,
                        vehicle_file=False)
    recs = split_tlog(path.read_bytes())
    msgs = [(t - recs[0][0], m.raw) for t, pkt in recs for m in parse_packets(pkt)]
    mp, clock = FakeMPState(streamrate=-1), Clock()
    mp.mav_param_by_sysid = {(1, 1): dict(params_for_vehicle(v))}   # what MAVProxy's download left
    fdi = _load(mp, clock)
    _feed(mp, clock, msgs)
    fv = fdi.vehicles[1]
    assert fv.detector.n == 6 and fv.detector.vehicle.frame == "hexa-x"
    assert any("FDI: vehicle model hexa-x, 6 motors, from log parameters" in s for _, s in mp.console.lines)
