"""A rotor weak before the detector started: the baseline learns the trim it
makes as "normal", so the change test cannot see it; the trim itself can
(isolation.start_trim_fit).  Through the real readers and the CLI, and live over UDP."""

import json
import signal
import subprocess
import sys
import time

import pytest

from mavfdi.analysis import analyze_file, verdict_line
from mavfdi.bench import make_scenarios, simulate
from mavfdi.monitor import Detector
from mavfdi.sim.emitter import write_simulated_log
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig
from mavfdi.tuning import Tuning
from mavfdi.vehicle import load_vehicle

from tests.support.net import free_udp_port


@pytest.mark.parametrize("frame, rotor, f", [("quad-x-450", 3, 0.5), ("quad-plus-450", 2, 0.6), ("hexa-x", 5, 0.5)])
def test_a_rotor_weak_from_take_off_is_read_from_the_trim(tmp_path, frame, rotor, f):
    v = frame_vehicle(frame) if frame.startswith("hexa") else load_vehicle(frame)
    p = tmp_path / "weak.tlog"
    write_simulated_log(p, v, SimConfig(fault_rotor=rotor, fault_f=f, fault_onset_s=0.0, seed=4,
                                        manoeuvre="moderate"), duration_s=12.0, vehicle_file=False)
    res = analyze_file(p)
    assert res["verdict"]["status"] == "healthy"          # no change since the start...
    st = res["start_trim"]
    assert st["motor"] == rotor and st["f"] == pytest.approx(f, abs=0.05)   # ...but the trim shows it
    assert f"motor {rotor} looks weak from the start" in verdict_line(res)
    assert any(f"motor {rotor} looks weak from the start" in n for n in res["notes"])


def test_healthy_vehicles_with_a_cg_offset_are_not_read_as_a_weak_rotor():
    """A CG offset makes a roll/pitch trim without yaw: the bench's 30 fault-free flights of
    a full set (30 % with a CG offset up to 2 cm, 30 % with model mismatch) name no rotor,
    while the same set's flights with a 50 % loss from take-off name theirs."""
    from dataclasses import replace
    scs = make_scenarios(11)
    healthy = [s for s in scs if s.rotor is None]
    assert sum(s.cg_offset_m != (0.0, 0.0, 0.0) for s in healthy) >= 5
    for sc in healthy:
        veh, arrays = simulate(sc)
        assert Detector(veh, Tuning()).run_arrays(arrays).start_trim == {"motor": None}, sc
    named = 0
    half = [replace(s, onset_s=0.0) for s in scs if s.rotor is not None and s.f == 0.5]
    for sc in half:
        veh, arrays = simulate(sc)
        tr = Detector(veh, Tuning()).run_arrays(arrays).start_trim
        assert tr["motor"] in (None, sc.rotor)
        named += tr["motor"] == sc.rotor
    assert named >= 0.75 * len(half)


def test_the_trim_reading_waits_for_the_first_learning_and_can_be_turned_off():
    v = load_vehicle("quad-x-450")
    from mavfdi.sim.plant import simulate_flight
    from mavfdi.samples import SampleArrays
    r = simulate_flight(v, SimConfig(fault_rotor=1, fault_f=0.5, fault_onset_s=0.0, seed=2), 6.0, 200.0, 50.0)
    arr = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    short = SampleArrays(r.gyro_t[:300], r.gyro[:300], r.servo_t[:75], r.servo[:75])   # 1.5 s: still learning
    assert Detector(v).run_arrays(short).start_trim is None
    assert Detector(v).run_arrays(arr).start_trim["motor"] == 1
    assert Detector(v, Tuning(trim_min_loss=1.0)).run_arrays(arr).start_trim == {"motor": None}


@pytest.mark.e2e
@pytest.mark.xdist_group("live-2")
def test_live_monitor_says_a_weak_rotor_from_the_start_once_over_udp(tmp_path):
    """A simulated vehicle with motor 2 at 60 % from take-off, flown in real time over UDP
    on 127.0.0.1 into `mavfdi monitor`: one WARNING says motor 2 is weak from the start
    (a STATUSTEXT the monitor sends, and a console event), and no CRITICAL follows."""
    port = free_udp_port()
    # the monitor runs until the vehicle has flown, then Ctrl-C (its summary, as at the end of
    # a --duration; 60 s is a safety net): a fixed window against the vehicle's start-up time
    # is a race on a busy machine
    mon = subprocess.Popen([sys.executable, "-m", "mavfdi", "monitor", f"udpin:127.0.0.1:{port}", "--json-lines",
                            "--duration", "60", "--no-param-requests"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(1.5)
    sim = subprocess.run([sys.executable, "-m", "mavfdi", "simulate", "--connect", f"udpout:127.0.0.1:{port}",
                          "--fault", "2:0.6@0", "--duration", "9", "--seed", "5", "--manoeuvre", "moderate"],
                         capture_output=True, text=True, timeout=60)
    assert sim.returncode == 0, sim.stderr
    mon.send_signal(signal.SIGINT)
    out, err = mon.communicate(timeout=30)
    assert mon.returncode == 0, err
    events = [json.loads(l) for l in out.splitlines() if l.startswith("{")]
    trim = [e for e in events if e.get("type") == "start_trim"]
    assert len(trim) == 1 and trim[0]["motor"] == 2 and trim[0]["f"] == pytest.approx(0.6, abs=0.06), trim
    assert trim[0]["severity"] == "WARNING" and "motor 2 weak from start" in trim[0]["text"]
    assert not [e for e in events if e.get("severity") == "CRITICAL"]


def _tlog_packets(path):
    """(log time s, raw MAVLink frame) of a .tlog (8-byte big-endian us stamp, then the frame)."""
    data, out, i = path.read_bytes(), [], 0
    while i + 8 < len(data):
        t = int.from_bytes(data[i:i + 8], "big") / 1e6
        magic, n = data[i + 8], data[i + 9]
        size = n + (12 + (13 if data[i + 10] & 1 else 0) if magic == 0xFD else 8)
        out.append((t, data[i + 8:i + 8 + size]))
        i += 8 + size
    return out


@pytest.mark.xdist_group("live-2")
def test_live_trim_waits_for_the_frame_when_the_monitor_joins_a_hexa_in_flight(tmp_path):
    """A hexa flying with motor 5 at 50 % from take-off, over real UDP into the live monitor,
    which asks for the frame; the vehicle answers only 8 s into the flight. Until then the
    monitor runs its built-in quad placeholder, and does not read the trim through it (while
    the frame is still asked for); the hexa model the parameters give, applied in flight,
    learns afresh and reads the trim once, naming motor 5 at its size.  (On these flights the
    quad placeholder's trim fit names nothing anyway: its checks reject a hexa's trim.)"""
    import socket

    from mavfdi.live import LiveMonitor
    from mavfdi.mavlink import MavEncoder, encode_packet, open_link
    from mavfdi.sim.emitter import EmitterConfig
    from mavfdi.vehicle_params import params_for_vehicle

    v = frame_vehicle("hexa-x")
    p = tmp_path / "hexa.tlog"
    write_simulated_log(p, v, SimConfig(fault_rotor=5, fault_f=0.5, fault_onset_s=0.0, seed=4, manoeuvre="moderate"),
                        EmitterConfig(send_params_at_start=False, seed=4), duration_s=18.0, vehicle_file=False)
    packets = _tlog_packets(p)
    t0 = packets[0][0]
    port = free_udp_port()
    link = open_link(f"udpin:127.0.0.1:{port}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    events = []
    mon = LiveMonitor(link, None, on_event=events.append, param_requests=True)

    def play(pkts):
        for k, (_, raw) in enumerate(pkts):
            sock.sendto(raw, ("127.0.0.1", port))
            if k % 20 == 19:
                mon.poll(0.0)
        mon.poll(0.05)

    def wait(seconds):
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            mon.poll(0.05)

    try:
        play([q for q in packets if q[0] - t0 < 8.0])
        assert not [e for e in events if e["type"] == "vehicle_model"]
        enc = MavEncoder(1, 1)
        hexa = params_for_vehicle(v)
        for i, (k, val) in enumerate(hexa.items()):
            sock.sendto(encode_packet(enc, "PARAM_VALUE", param_id=k, param_value=float(val), param_type=9,
                                      param_count=len(hexa), param_index=i), ("127.0.0.1", port))
        wait(1.6)                                  # the parameters settle (1 s), the hexa model applies
        play([q for q in packets if q[0] - t0 >= 8.0])
    finally:
        link.close()
        sock.close()
    kinds = [e["type"] for e in events]
    assert "vehicle_model" in kinds, kinds
    model = kinds.index("vehicle_model")
    assert events[model]["frame"] == "hexa-x" and events[model]["in_flight"]
    trims = [(i, e) for i, e in enumerate(events) if e["type"] == "start_trim"]
    assert len(trims) == 1 and trims[0][0] > model, trims        # none read through the quad placeholder
    assert trims[0][1]["motor"] == 5 and trims[0][1]["f"] == pytest.approx(0.5, abs=0.06), trims
