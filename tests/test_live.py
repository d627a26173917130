"""LiveMonitor in-process (a scripted link) and the ``mavfdi monitor`` CLI's one-line errors."""

from __future__ import annotations

import hashlib
import subprocess
import sys

import pytest

from mavfdi.alerts import Alert
from mavfdi.errors import MavfdiError
from mavfdi.live import ALLOWED_OUT, LiveMonitor, TokenBucket, load_signing_key
from mavfdi.mavlink import MavEncoder, encode_packet, parse_packets
from mavfdi.vehicle import load_vehicle
from tests.support.cli import run_mavfdi
from tests.support.net import free_udp_port
from tests.support.procs import read_until


class ScriptedLink:
    """A Link stand-in: ``recv`` pops queued Messages, ``send_bytes`` records what was sent."""

    def __init__(self, msgs=()):
        self.queue = list(msgs)
        self.out: list[bytes] = []
        self.conn_str = "scripted"
        self.rejected = 0
        self.bad = 0

    def recv(self, timeout_s):
        return self.queue.pop(0) if self.queue else None

    def send_bytes(self, data):
        self.out.append(bytes(data))

    def sent_messages(self):
        return [m for d in self.out for m in parse_packets(d)]


def _msgs(enc: MavEncoder, name: str, t: float, **fields):
    (m,) = parse_packets(enc.encode(name, **fields))
    m.t_wall = t
    return m


def _heartbeat(sysid, compid, mav_type, autopilot, t):
    return _msgs(MavEncoder(sysid, compid), "HEARTBEAT", t, type=mav_type, autopilot=autopilot,
                 base_mode=128, custom_mode=0, system_status=4, mavlink_version=3)


def _imu(sysid, compid, t_boot, t):
    return _msgs(MavEncoder(sysid, compid), "HIGHRES_IMU", t, time_usec=int(t_boot * 1e6), xacc=0, yacc=0,
                 zacc=-9.8, xgyro=0.0, ygyro=0.0, zgyro=0.0, xmag=0, ymag=0, zmag=0, abs_pressure=0,
                 diff_pressure=0, pressure_alt=0, temperature=0, fields_updated=0x1FFF, id=0)


def test_only_multirotor_vehicle_heartbeats_start_a_pipeline():
    # a GCS (6), an onboard controller (18, e.g. another mavfdi), a gimbal (26) and a quad
    # whose autopilot is INVALID (8) are never followed; the quad with ArduPilot (3) is.
    msgs = [_heartbeat(255, 190, 6, 8, 0.0), _heartbeat(1, 191, 18, 8, 0.0), _heartbeat(1, 154, 26, 8, 0.0),
            _heartbeat(7, 1, 2, 8, 0.0), _heartbeat(1, 1, 2, 3, 0.0)]
    mon = LiveMonitor(ScriptedLink(msgs), load_vehicle("quad-x-450"), clock=lambda: 0.0)
    for m in list(mon.link.queue):
        mon.process(m)
    assert sorted(mon.vehicles) == [1]
    assert mon.vehicles[1].compid == 1
    assert set(mon.ignored) == {(255, 190), (1, 191), (1, 154), (7, 1)}


def test_gyro_from_a_non_vehicle_component_never_reaches_an_observer():
    msgs = [_heartbeat(1, 1, 2, 3, 0.0)] + [_imu(1, 191, 0.01 * i, 0.01 * i) for i in range(1, 50)]
    mon = LiveMonitor(ScriptedLink(msgs), load_vehicle("quad-x-450"), clock=lambda: 0.0)
    for m in list(mon.link.queue):
        mon.process(m)
    assert mon.vehicles[1].detector.counters.gyro == 0   # every IMU came from compid 191
    assert mon.ignored[(1, 191)] == 49


def test_sysid_restriction_ignores_other_vehicles():
    msgs = [_heartbeat(1, 1, 2, 3, 0.0), _heartbeat(2, 1, 2, 3, 0.0)]
    mon = LiveMonitor(ScriptedLink(msgs), load_vehicle("quad-x-450"), sysid=2, clock=lambda: 0.0)
    for m in list(mon.link.queue):
        mon.process(m)
    assert sorted(mon.vehicles) == [2]


def test_send_refuses_anything_but_the_four_messages():
    link = ScriptedLink()
    mon = LiveMonitor(link, load_vehicle("quad-x-450"), clock=lambda: 0.0)
    for name, fields in (("COMMAND_LONG", dict(target_system=1, target_component=1, command=400, confirmation=0,
                                               param1=1, param2=0, param3=0, param4=0, param5=0, param6=0,
                                               param7=0)),
                         ("PARAM_SET", dict(target_system=1, target_component=1, param_id="MOT_SPIN_MIN",
                                            param_value=0.2, param_type=9))):
        with pytest.raises(AssertionError):
            mon._send((1, 191), name, **fields)
    # even SET_MESSAGE_INTERVAL is refused unless rates were asked for
    with pytest.raises(AssertionError):
        mon._send((1, 191), "COMMAND_LONG", target_system=1, target_component=1, command=511, confirmation=0,
                  param1=105, param2=5000, param3=0, param4=0, param5=0, param6=0, param7=0)
    assert link.out == []


def test_heartbeat_identity_and_rate():
    # identity = the followed vehicle's sysid, component 191, MAV_TYPE_ONBOARD_CONTROLLER, 1 Hz
    t = [0.0]
    link = ScriptedLink([_heartbeat(4, 1, 2, 3, 0.0)])
    mon = LiveMonitor(link, load_vehicle("quad-x-450"), clock=lambda: t[0])
    mon.process(link.queue.pop(0))
    for i in range(101):          # 10 s in 0.1 s ticks
        t[0] = 0.1 * i
        mon.tick(t[0])
    hb = [m for m in link.sent_messages() if m.name == "HEARTBEAT"]
    assert len(hb) == 11          # t = 0, 1, ..., 10
    assert {(m.sysid, m.compid) for m in hb} == {(4, 191)}
    assert {m.fields["type"] for m in hb} == {18}


def test_statustext_link_cap_under_flapping_alerts():
    # 100 alerts in 1 s (a flapping status that got past the AlertPolicy): the bucket lets
    # the burst (6) out, then 2/s; the latest waiting alert of a kind replaces older ones.
    t = [0.0]
    link = ScriptedLink([_heartbeat(1, 1, 2, 3, 0.0)])
    mon = LiveMonitor(link, load_vehicle("quad-x-450"), clock=lambda: t[0])
    mon.process(link.queue.pop(0))
    fv = mon.vehicles[1]
    for i in range(100):
        t[0] = 0.01 * i
        crit = i % 2 == 0
        a = Alert(t[0], "CRITICAL" if crit else "NOTICE", f"FDI: motor 3 thrust {i}% (f=0.{i:02d})" if crit
                  else "FDI: cleared, motors nominal", "fault" if crit else "healthy", 3 if crit else 0,
                  0.5 if crit else None)
        mon._queue_alert(fv, a, t[0])
    for i in range(100, 300):     # 2 more seconds
        t[0] = 0.01 * i
        mon.tick(t[0])
    st = [m for m in link.sent_messages() if m.name == "STATUSTEXT"]
    assert 6 <= len(st) <= 6 + 2 * 3 + 1
    assert len(st) < 20
    assert {m.fields["severity"] for m in st} <= {2, 5}


def test_token_bucket():
    b = TokenBucket(2, 1.0, now=0.0)
    assert b.take(0.0) and b.take(0.0) and not b.take(0.0)
    assert not b.take(0.5)
    assert b.take(1.0)


def test_named_value_float_encodes_name_field():
    enc = MavEncoder(1, 191)
    (m,) = parse_packets(encode_packet(enc, "NAMED_VALUE_FLOAT", time_boot_ms=5, name="FDI_F3", value=0.61))
    assert m.fields["name"] == "FDI_F3"
    assert m.fields["value"] == pytest.approx(0.61)


def test_allowed_out_is_exactly_the_documented_set():
    assert ALLOWED_OUT == {"HEARTBEAT", "STATUSTEXT", "NAMED_VALUE_FLOAT", "COMMAND_LONG", "PARAM_REQUEST_READ"}


def test_signing_key_raw_and_passphrase(tmp_path):
    raw = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(raw)
    assert load_signing_key(tmp_path / "raw.key") == raw
    (tmp_path / "phrase.txt").write_text("correct horse battery staple\n")
    assert load_signing_key(tmp_path / "phrase.txt") == hashlib.sha256(b"correct horse battery staple").digest()
    (tmp_path / "empty").write_bytes(b"")
    with pytest.raises(MavfdiError, match="empty"):
        load_signing_key(tmp_path / "empty")
    with pytest.raises(MavfdiError, match="does not exist"):
        load_signing_key(tmp_path / "nope")


def _cli(*args):
    return run_mavfdi("monitor", *args)


@pytest.mark.parametrize("conn, expect", [
    ("udpin:127.0.0.1", "expected udpin:HOST:PORT"),
    ("udpin:127.0.0.1:99999", "port 1..65535"),
    ("bogus:thing:1", "unknown kind"),
    ("/dev/does-not-exist-mavfdi", "no such serial device"),
])
def test_bad_connection_is_one_line(conn, expect):
    r = _cli(conn, "--duration", "1")
    assert r.returncode == 2
    assert expect in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("holder", ["monitor", "plain"])
def test_a_udp_port_already_in_use_is_one_line_and_exit_2(holder):
    """A second monitor on a port another program listens on: pymavlink's SO_REUSEADDR let it
    bind beside the first and hear nothing, exit 0.  Now one line, exit 2.  The holder is a
    real listening socket: a first monitor's (pymavlink, SO_REUSEADDR) or a plain one."""
    import socket

    from mavfdi.mavlink import open_link

    port = free_udp_port()
    conn = f"udpin:127.0.0.1:{port}"
    if holder == "monitor":
        held = open_link(conn)
    else:
        held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        held.bind(("127.0.0.1", port))
    try:
        r = _cli(conn, "--duration", "1")
    finally:
        held.close()
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stderr.strip() == f"mavfdi: error: {conn}: port already in use by another program"
    # and once it is free again the same port opens
    open_link(conn).close()


def test_bad_vehicle_file_is_one_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("this is [ not toml")
    r = _cli("udpin:127.0.0.1:14999", "--vehicle", str(bad), "--duration", "1")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_require_signing_needs_a_key():
    r = _cli("udpin:127.0.0.1:14998", "--require-signing", "--duration", "1")
    assert r.returncode == 2 and "--signing-key" in r.stderr


@pytest.mark.e2e
@pytest.mark.xdist_group("live-2")
@pytest.mark.parametrize("ignored", [False, True], ids=["sigint-default", "sigint-ignored-at-start"])
def test_sigint_exits_cleanly_with_a_summary(ignored):
    """Ctrl-C (or kill -INT) stops the monitor with its summary.  ``ignored``: started as a
    script's background job is, with SIGINT ignored, which the monitor inherited and kept
    (it then ran out its --duration; CI run as a background job failed on it)."""
    import signal
    import time

    # what the monitor compiles at its start, compiled (or loaded) first by a process that
    # imports mavfdi as the monitor will: the signal is meant for its main loop, and on a
    # cold cache the start takes ~15-45 s
    subprocess.run([sys.executable, "-c", "from mavfdi.selftest import _warm_compiled_code; _warm_compiled_code()"],
                   check=True, capture_output=True, timeout=300)
    port = free_udp_port()
    start = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if ignored else (
        lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    p = subprocess.Popen([sys.executable, "-m", "mavfdi", "monitor", f"udpin:127.0.0.1:{port}", "--duration", "20"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=start)
    # sent once the monitor says it runs (its handler is set by then), plus a second to be in
    # its loop: a fixed wait from the start missed it when a busy machine slowed the start-up
    head = read_until(p, "Ctrl-C to stop", timeout_s=60.0)
    time.sleep(1.0)
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=10)
    out = head + out
    assert p.returncode == 0, err
    assert "monitored" in out and "no vehicle heard" in out
    assert "Traceback" not in err


@pytest.mark.e2e
@pytest.mark.xdist_group("live-1")
def test_monitor_in_a_pipe_prints_a_stamped_line_per_event_and_the_alert_within_1_s():
    """Run as a service (``mavfdi monitor ... | cat``: stdout a pipe, not a terminal) the monitor
    prints one stamped line per event as it happens.  The simulated vehicle flies over real UDP
    on 127.0.0.1; its fault is injected (MAV_CMD_INJECT_FAILURE) at a known wall time.  The
    CRITICAL line's own stamp is within 1 s of that time, and the line was in the pipe within
    1 s of it too (flushed as it happened, not at the end)."""
    import signal
    import threading
    import time
    from datetime import datetime

    from mavfdi.selftest import Child, child_env, python_cmd, simulate_cmd
    from tests.support.net import RecordingHub

    with RecordingHub() as hub:
        sim = Child(simulate_cmd(hub.conn_str, sysid=1, seed=4, duration_s=60), "vehicle")
        mon = subprocess.Popen(python_cmd("monitor", hub.conn_str, "--sysid", "1", "--duration", "60"),
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env())
        lines: list[tuple[float, str]] = []           # (wall time it was read, line)

        def read():
            for line in mon.stdout:
                lines.append((time.time(), line.rstrip("\n")))

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        try:
            # healthy and learned: the monitor's own "status healthy" line, then a few seconds
            deadline = time.monotonic() + 90.0
            while not any("status healthy" in x for _, x in lines) and time.monotonic() < deadline:
                assert mon.poll() is None, mon.stderr.read()
                time.sleep(0.05)
            assert any("status healthy" in x for _, x in lines), lines
            time.sleep(3.0)
            t_fault = hub.inject_failure(1, rotor=3, f=0.6)
            deadline = time.monotonic() + 5.0
            while not any("CRITICAL: FDI: motor 3" in x for _, x in lines) and time.monotonic() < deadline:
                time.sleep(0.02)
        finally:
            if mon.poll() is None:
                mon.send_signal(signal.SIGINT)
            try:
                mon.wait(timeout=20)
            except subprocess.TimeoutExpired:
                mon.kill()
            reader.join(timeout=5)
            sim.close()
    texts = [x for _, x in lines]
    # every line but the summary is stamped, ISO 8601 UTC to the millisecond
    stamped = [x for x in texts if x[:4].isdigit() and x[10:11] == "T" and x[23:25] == "Z "]
    assert any("heard" in x for x in stamped), texts

    def stamp(x):
        return datetime.fromisoformat(x[:23] + "+00:00").timestamp()

    crit = [(t, x) for t, x in lines if "CRITICAL: FDI: motor 3" in x]
    assert crit, texts
    t_read, first = crit[0]
    latency = stamp(first) - t_fault
    assert -0.005 <= latency <= 1.0, (latency, first)          # its stamp: after the fault, within 1 s
    assert t_read - t_fault <= 1.0, (t_read - t_fault, first)   # and already in the pipe by then
    assert not [x for x in stamped if "CRITICAL" in x and stamp(x) < t_fault], texts
    assert mon.returncode == 0
    print(f"fault -> CRITICAL line: stamp {latency * 1000:.0f} ms, in the pipe {(t_read - t_fault) * 1000:.0f} ms")
