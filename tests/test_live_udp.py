"""``mavfdi monitor`` as a real process against simulated vehicles over real UDP on 127.0.0.1.

Every test routes through a :class:`tests.support.net.RecordingHub` (the
selftest's port-0 UDP router, in the test process): the simulated vehicles and
the monitor connect out to it, and it keeps everything each of them sent, with
arrival times and raw bytes.
"""

from __future__ import annotations

import json
import re
import signal
import time

import pytest

from mavfdi.mavlink import MavEncoder, parse_packets
from mavfdi.selftest import Child, monitor_cmd, simulate_cmd
from tests.support.net import RecordingHub, free_udp_port

pytestmark = [pytest.mark.e2e, pytest.mark.xdist_group("live-2")]

#: what the monitor may send without --request-rates (PARAM_REQUEST_READ: read-only, the vehicle parameters)
ALLOWED = {"HEARTBEAT", "STATUSTEXT", "NAMED_VALUE_FLOAT", "PARAM_REQUEST_READ"}
TEXT_RE = re.compile(r"motor (\d+)\D.*\(f=([0-9.]+)\)")


def _wait_nvf(hub, sysids, timeout=15.0):
    """Wait until the monitor publishes f-hat as each of ``sysids`` (component 191)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = {h.msg.sysid for h in hub.messages(lambda h: h.msg.name == "NAMED_VALUE_FLOAT")}
        if set(sysids) <= got:
            return True
        time.sleep(0.1)
    return False


def _monitor_capture(hub, mon_addr):
    """Every packet the monitor sent, from the raw datagrams (nothing may be unparseable)."""
    with hub.lock:
        raw = list(hub.raw.get(mon_addr, []))
    msgs = []
    for d in raw:
        got = parse_packets(d)
        assert got, f"a datagram from the monitor did not parse: {d[:20].hex()}"
        msgs += got
    return raw, msgs


def _json_lines(child):
    out, _ = child.output()
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


def _children(*children):
    for c in children:
        c.close()


def test_two_vehicles_own_pipelines_fault_on_one_and_capture_of_everything_sent():
    with RecordingHub() as hub:
        v1 = Child(simulate_cmd(hub.conn_str, sysid=1, seed=1), "vehicle 1")
        v2 = Child(simulate_cmd(hub.conn_str, sysid=2, seed=2), "vehicle 2")
        mon = Child(monitor_cmd(hub.conn_str, duration_s=40), "monitor")
        try:
            assert _wait_nvf(hub, {1, 2}), mon.output()[1]
            time.sleep(5.0)                          # learning (~3 s) + margin, both healthy
            t_fault = hub.inject_failure(2, rotor=3, f=0.6)
            time.sleep(2.0)
            mon.stop(signal.SIGINT)
            assert mon.proc.returncode == 0, mon.output()[1]
            mon_addr = hub.addr_of(1, 191)
            assert mon_addr is not None and mon_addr == hub.addr_of(2, 191)

            # -- security: a capture of everything the monitor sent in the run
            raw, msgs = _monitor_capture(hub, mon_addr)
            names = {m.name for m in msgs}
            assert names <= ALLOWED, names            # no COMMAND_LONG without --request-rates
            from mavfdi.live_vehicle import ARDUPILOT_PARAMS
            reads = [m for m in msgs if m.name == "PARAM_REQUEST_READ"]
            assert {str(m.fields["param_id"]).rstrip("\x00") for m in reads} <= set(ARDUPILOT_PARAMS)
            assert all(m.fields["target_system"] == m.sysid and m.fields["target_component"] == 1 for m in reads)
            assert {m.compid for m in msgs} == {191}
            assert {m.sysid for m in msgs} == {1, 2}   # speaks as each followed vehicle's companion
            assert all(m.fields["type"] == 18 for m in msgs if m.name == "HEARTBEAT")

            # -- alerts: only vehicle 2, CRITICAL on motor 3 within 1 s, f-hat within 0.05
            st = [h for h in hub.messages(lambda h: h.msg.name == "STATUSTEXT" and h.msg.compid == 191)]
            assert [h for h in st if h.t < t_fault] == []          # nothing during the healthy phase
            assert {h.msg.sysid for h in st} == {2}
            crit = [h for h in st if h.msg.fields["severity"] == 2 and h.t <= t_fault + 1.0]
            # on failure: each alert's time from the injection, and vehicle 2's status changes
            # (a "stale" or "learning" after the healthy phase is a gap in what reached the monitor)
            assert crit, ([(round(h.t - t_fault, 3), h.msg.fields["text"]) for h in st],
                          [(round(e["t_wall"] - t_fault, 3), e["status"]) for e in _json_lines(mon)
                           if e.get("type") == "status" and e.get("sysid") == 2])
            m = TEXT_RE.search(crit[-1].msg.fields["text"])
            assert int(m.group(1)) == 3
            assert abs(float(m.group(2)) - 0.6) <= 0.05 + 1e-9   # the text carries 2 decimals
            assert all(len(h.msg.fields["text"]) <= 50 for h in st)

            # -- values: FDI_F1..FDI_F4 for both, at ~5 Hz; vehicle 2's f3 near 0.6 at the end
            nvf = [h for h in hub.messages(lambda h: h.msg.name == "NAMED_VALUE_FLOAT")]
            for sysid in (1, 2):
                mine = [h for h in nvf if h.msg.sysid == sysid]
                assert {h.msg.fields["name"] for h in mine} == {"FDI_F1", "FDI_F2", "FDI_F3", "FDI_F4"}
                f3 = [h for h in mine if h.msg.fields["name"] == "FDI_F3"]
                span = f3[-1].t - f3[0].t
                assert 4.0 <= (len(f3) - 1) / span <= 6.0
            last = {(h.msg.sysid, h.msg.fields["name"]): h.msg.fields["value"] for h in nvf}
            assert abs(last[(2, "FDI_F3")] - 0.6) <= 0.05
            # vehicle 1 is judged by its status (healthy, no STATUSTEXT, above); its f-hat of a healthy
            # rotor is not a verdict and wanders in gusts (0.87 seen on rotor 4), so only sanity here
            assert all(0.0 <= last[(1, f"FDI_F{i}")] <= 1.5 for i in range(1, 5)), last

            # -- the monitor's own JSON lines agree and end in a summary (SIGINT: clean exit)
            lines = _json_lines(mon)
            assert lines[-1]["type"] == "summary"
            vs = {v["sysid"]: v for v in lines[-1]["vehicles"]}
            assert vs[2]["status"] == "fault" and vs[2]["rotor"] == 3
            assert vs[1]["status"] == "healthy"
            assert lines[-1]["sent"].get("COMMAND_LONG", 0) == 0
        finally:
            _children(mon, v1, v2)


def test_sysid_restriction_and_request_rates_send_only_set_message_interval():
    with RecordingHub() as hub:
        v1 = Child(simulate_cmd(hub.conn_str, sysid=1, seed=3), "vehicle 1")
        v2 = Child(simulate_cmd(hub.conn_str, sysid=2, seed=4), "vehicle 2")
        mon = Child(monitor_cmd(hub.conn_str, sysid=2, duration_s=30, extra=("--request-rates", "100")), "monitor")
        try:
            assert _wait_nvf(hub, {2}), mon.output()[1]
            time.sleep(4.0)
            mon.stop(signal.SIGINT)
            assert mon.proc.returncode == 0
            mon_addr = hub.addr_of(2, 191)
            raw, msgs = _monitor_capture(hub, mon_addr)
            assert {m.name for m in msgs} <= ALLOWED | {"COMMAND_LONG"}
            cmds = [m for m in msgs if m.name == "COMMAND_LONG"]
            assert cmds, "asked for rates, sent no SET_MESSAGE_INTERVAL"
            for c in cmds:
                f = c.fields
                assert f["command"] == 511 and f["target_system"] == 2 and f["target_component"] == 1
                assert int(f["param1"]) in (105, 36)           # HIGHRES_IMU, SERVO_OUTPUT_RAW
                assert f["param2"] == pytest.approx(10_000)    # 100 Hz
            assert {m.sysid for m in msgs} == {2}              # never speaks for vehicle 1
            # the vehicle honoured it: HIGHRES_IMU from sysid 2 now at ~100 Hz (was 200)
            now = time.time()
            imu = hub.messages(lambda h: h.msg.name == "HIGHRES_IMU" and h.msg.sysid == 2 and h.t > now - 2.5)
            assert 70 <= len(imu) / 2.0 <= 130
            lines = _json_lines(mon)
            assert [v["sysid"] for v in lines[-1]["vehicles"]] == [2]
            assert lines[-1]["ignored"].get("1/1", 0) > 100
        finally:
            _children(mon, v1, v2)


def test_signing_signed_input_followed_unsigned_and_wrong_key_dropped(tmp_path):
    key_file = tmp_path / "mav.key"
    key_file.write_text("mavfdi test passphrase\n")   # a passphrase, SHA-256 as MAVProxy
    wrong = tmp_path / "wrong.key"
    wrong.write_bytes(bytes(range(32)))
    from mavfdi.live import load_signing_key
    key = load_signing_key(key_file)
    with RecordingHub(signing_key=key) as hub:
        v1 = Child(simulate_cmd(hub.conn_str, sysid=1, seed=5, signing_key_file=str(key_file)), "signed vehicle")
        v2 = Child(simulate_cmd(hub.conn_str, sysid=2, seed=6, signing_key_file=str(wrong)), "wrong-key vehicle")
        mon = Child(monitor_cmd(hub.conn_str, duration_s=30,
                                extra=("--signing-key", str(key_file), "--require-signing")), "monitor")
        unsigned = MavEncoder(3, 1)
        try:
            assert _wait_nvf(hub, {1}), mon.output()[1]
            for _ in range(20):   # an unsigned quad (sysid 3) talking on the same link
                hub.send(unsigned.encode("HEARTBEAT", type=2, autopilot=3, base_mode=128, custom_mode=0,
                                         system_status=4, mavlink_version=3), hub.addr_of(1, 191))
                time.sleep(0.05)
            time.sleep(1.0)
            mon.stop(signal.SIGINT)
            mon_addr = hub.addr_of(1, 191)
            raw, msgs = _monitor_capture(hub, mon_addr)
            signed = [m for d in raw for m in parse_packets(d, signing_key=key, require_signing=True)]
            assert len(signed) == len(msgs) > 0        # everything it sent carries a valid signature
            assert {m.sysid for m in msgs} == {1}      # followed only the correctly signed vehicle
            lines = _json_lines(mon)
            s = lines[-1]
            assert [v["sysid"] for v in s["vehicles"]] == [1]
            assert s["rejected_signature"] > 100       # vehicle 2 (wrong key) and 3 (unsigned)
        finally:
            _children(mon, v1, v2)


def test_mavproxy_style_monitor_listens_and_answers_on_udpin():
    """The README's attach path: the vehicle (as MAVProxy's --out would) sends to the
    monitor's udpin port; the monitor answers on the same link, so the vehicle's console
    shows its STATUSTEXT, and the alert names the faulted motor."""
    port = free_udp_port()
    # the monitor runs until the vehicle has flown, then Ctrl-C (its summary; 60 s is a safety
    # net): a fixed --duration 16 against the vehicle's start-up and its fault at 9 s is a race
    # on a busy machine
    mon = Child(monitor_cmd(f"udpin:127.0.0.1:{port}", duration_s=60.0), "monitor")
    time.sleep(1.0)
    sim = Child(simulate_cmd(f"udpout:127.0.0.1:{port}", sysid=1, seed=3,
                             extra=("--fault", "3:0.6@9", "--duration", "15")), "vehicle")
    try:
        assert sim.proc.wait(timeout=60) == 0
        assert mon.stop(signal.SIGINT) == 0, mon.output()[1]
        events = _json_lines(mon)
        crit = [e for e in events if e.get("type") == "alert" and e.get("severity") == "CRITICAL"]
        assert crit, events[-5:]
        m = TEXT_RE.search(crit[-1]["text"])
        assert m and int(m.group(1)) == 3 and abs(float(m.group(2)) - 0.6) <= 0.05
        # nothing during the healthy phase: the first alert of any kind comes with the
        # fault, about 9 s into a flight whose first f-hat values came at its start
        alerts = [e for e in events if e.get("type") == "alert"]
        first_values = min(e["t_s"] for e in events if e.get("type") == "values")
        assert alerts[0]["t_s"] - first_values > 6.0, (first_values, alerts[:2])
        assert crit[0]["t_s"] - alerts[0]["t_s"] < 0.5
        sim_out = "\n".join(sim.output())
        assert "FDI: motor 3" in sim_out      # the vehicle heard the monitor's STATUSTEXT
    finally:
        _children(sim, mon)
