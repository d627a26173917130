"""mavfdi.mavproxy: the MAVProxy module.

Three layers:

* without MAVProxy: importing the module fails with one clear ImportError, and
  nothing else in mavfdi imports it;
* in-process: the module inside a small stand-in for MAVProxy's state (its real
  MPModule, MPSettings, pymavlink mavfile and graph module; only the console,
  the links' sockets and the graph window are replaced), fed a simulated
  flight faster than real time with the module's clock on the log's time;
* a real MAVProxy process from PyPI, headless (``--daemon --non-interactive``),
  with the built-in simulated vehicle as its master over UDP on 127.0.0.1 and
  a :class:`mavfdi.selftest.Hub` as a second ground station on MAVProxy's
  ``--out`` (it injects the fault through MAVProxy, as a GCS would, and sees
  what MAVProxy forwards).  MAVProxy reads no standard input in daemon mode,
  so commands go in with ``--cmd`` (run at start; ``repeat add 1 fdi status``
  from MAVProxy's misc module re-runs one every second).
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from mavfdi.mavlink import parse_packets
from mavfdi.selftest import Child, Hub, simulate_cmd
from tests.support.net import EndpointHub, free_udp_port
from mavfdi.sim import SimConfig
from mavfdi.sim.emitter import EmitterConfig, split_tlog, write_simulated_log
from mavfdi.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------ without MAVProxy
def test_import_without_mavproxy_is_one_clear_import_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "MAVProxy", None)  # "not installed"
    for name in [m for m in sys.modules if m.startswith("MAVProxy.")]:
        monkeypatch.setitem(sys.modules, name, None)      # (an earlier test in this process imported them)
    monkeypatch.delitem(sys.modules, "mavfdi.mavproxy", raising=False)
    with pytest.raises(ImportError) as exc:
        importlib.import_module("mavfdi.mavproxy")
    msg = str(exc.value)
    assert "MAVProxy is not installed" in msg and "pip install MAVProxy" in msg
    assert "module load mavfdi.mavproxy" in msg
    assert exc.value.__cause__ is None and exc.value.__suppress_context__


def test_nothing_else_in_mavfdi_imports_the_mavproxy_module():
    pat = re.compile(r"^\s*(from|import)\s+(\S*\bmavproxy\b|MAVProxy)", re.M | re.I)
    offenders = [p.relative_to(ROOT).as_posix() for p in (ROOT / "mavfdi").rglob("*.py")
                 if p.name != "mavproxy.py" and pat.search(p.read_text())]
    assert offenders == []


# -------------------------------------------------------------- in-process
# The rest needs MAVProxy (the test extra installs it); the two tests above do not.
needs_mavproxy = pytest.mark.skipif(importlib.util.find_spec("MAVProxy") is None,
                                    reason="MAVProxy is not installed (pip install '.[test]')")


def _fdi_module():
    return importlib.import_module("mavfdi.mavproxy")


class FakeConsole:
    """MAVProxy's text console, recording."""

    def __init__(self):
        self.lines: list[tuple[float, str]] = []
        self.colours: dict[str, tuple] = {}      # text -> (fg, bg) it was last written in
        self.status: dict = {}
        self.clock = lambda: 0.0

    def write(self, text, fg="black", bg="white"):
        self.lines.append((self.clock(), str(text)))
        self.colours[str(text)] = (fg, bg)

    def writeln(self, text, fg="black", bg="white"):
        self.write(text, fg, bg)

    def set_status(self, name, text="", row=0, fg="black", bg="white"):
        self.status[name] = (text, row, fg)

    def text(self) -> list[str]:
        return [s for _, s in self.lines]


def _fake_master():
    from pymavlink import mavutil

    class FakeMaster(mavutil.mavfile):
        """A real pymavlink mavfile (message store, per-sysid state) whose writes are kept."""

        def __init__(self):
            super().__init__(None, "fake", source_system=255, source_component=230)
            self.written: list[bytes] = []

        def write(self, buf):
            self.written.append(bytes(buf))

        def sent(self):
            return [m for b in self.written for m in parse_packets(b)]

    return FakeMaster()


class FakeOutput:
    def __init__(self):
        self.written: list[bytes] = []

    def write(self, buf):
        self.written.append(bytes(buf))


class FakeMPState:
    """What an MPModule uses of MAVProxy's MPState, with MAVProxy's own settings class."""

    def __init__(self, streamrate: int = 4, speech: bool = False):
        from MAVProxy.modules.lib.mp_settings import MPSetting, MPSettings

        self.console = FakeConsole()
        self.said: list[str] = []

        def say(text, priority="important"):  # MAVProxy's say_text: the console, plus speech if on
            self.said.append(text)
            self.console.writeln(text)

        self.functions = SimpleNamespace(say=say)
        self.settings = MPSettings([MPSetting("streamrate", int, streamrate, range=(-1, 500)),
                                    MPSetting("streamrate2", int, streamrate, range=(-1, 500)),
                                    MPSetting("target_system", int, 1), MPSetting("target_component", int, 0)]
                                   + ([MPSetting("speech", int, 1)] if speech else []))   # as the speech module adds
        self.status = SimpleNamespace(msgs={}, msg_count={})
        self.command_map: dict = {}
        self.completions: dict = {}
        self.public_modules: dict = {}
        self.multi_instance: dict = {}
        self.instance_count: dict = {}
        self.modules: list = []
        self.mav_outputs: list = []
        self.the_master = _fake_master()

    def master(self, target_sysid=-1):
        return self.the_master

    def module(self, name):
        return self.public_modules.get(name)

    def command(self, line: str) -> None:
        args = line.split()
        self.command_map[args[0]][0](args[1:])


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _load(mp: FakeMPState, clock: Clock):
    mod = _fdi_module()
    m = mod.FDIModule(mp, clock=clock)
    mp.console.clock = clock
    mp.modules.append((m, mod))
    return m


def _flight(tmp_path, name: str, duration: float, sysid: int = 1, seed: int = 1, rates=None, **sim):
    """(t, pymavlink message) of a simulated flight, times from 0."""
    path = tmp_path / f"{name}.tlog"
    write_simulated_log(path, load_vehicle("quad-x-450"), SimConfig(seed=seed, **sim),
                        EmitterConfig(sysid=sysid, seed=seed, rates_hz=rates or {}, send_params_at_start=True),
                        duration)
    recs = split_tlog(path.read_bytes())
    t0 = recs[0][0]
    return [(t - t0, m.raw) for t, pkt in recs for m in parse_packets(pkt)]


def _feed(mp: FakeMPState, clock: Clock, msgs, until: float | None = None):
    """Hand messages to every module as MAVProxy's link module does, idle tasks in between."""
    for t, m in msgs:
        if until is not None and t > until:
            break
        clock.t = t
        mp.the_master.post_message(m)
        for mod, _pm in mp.modules:
            if getattr(mod, "multi_vehicle", False) or m.get_srcSystem() == mp.settings.target_system:
                mod.mavlink_packet(m)
        for mod, _pm in mp.modules:
            mod.idle_task()


def _graph(mp, monkeypatch, *fields):
    """MAVProxy's real graph module with its window replaced by a recorder."""
    from MAVProxy.modules import mavproxy_graph
    from MAVProxy.modules.lib import live_graph

    class Recorder:
        def __init__(self, fields, **kw):
            self.fields = fields
            self.values: list = []

        def add_values(self, values):
            self.values.append((mp.console.clock(), list(values)))

        def is_alive(self):
            return True

        def close(self):
            pass

    monkeypatch.setattr(live_graph, "LiveGraph", Recorder)
    gm = mavproxy_graph.init(mp)
    mp.modules.append((gm, mavproxy_graph))
    gm.cmd_graph(list(fields))
    return gm.graphs[0].livegraph


@needs_mavproxy
def test_in_process_fault_is_printed_spoken_once_and_graphed(tmp_path, monkeypatch, capsys):
    msgs = _flight(tmp_path, "fault", 14.0, fault_rotor=3, fault_f=0.6, fault_onset_s=9.0)
    mp, clock = FakeMPState(streamrate=-1, speech=True), Clock()
    fdi = _load(mp, clock)
    rec = _graph(mp, monkeypatch, "FDI.f3", "FDI.fmin")
    mp.command("fdi status")
    assert "no vehicle heard yet" in capsys.readouterr().out
    _feed(mp, clock, msgs)
    lines = mp.console.lines
    assert any("FDI: following vehicle 1:1" in s for _, s in lines)
    before = [s for t, s in lines if t < 9.0 and "FDI" in s and ("motor" in s or "blind" in s)]
    assert before == []
    crit = [(t, s) for t, s in lines if t >= 9.0 and s.startswith("CRITICAL FDI: motor 3 thrust")]
    assert crit and crit[0][0] - 9.0 < 1.0, crit[:3]
    # the first CRITICAL is said (printed once by say), its refinements only printed
    assert mp.said and mp.said[0] == crit[0][1] and len(mp.said) == 1, mp.said
    assert sum(s == crit[0][1] for _, s in lines) == 1
    assert mp.console.status["FDI"][0].startswith("FDI fault m3")
    # the real graph module plotted FDI.f3: ~1 before the fault, low after it
    early = [v for t, v in rec.values if 5.0 < t < 9.0]
    late = [v for t, v in rec.values if t > 11.0]
    assert len(early) > 20 and len(late) > 20
    assert all(0.8 < v[0] < 1.2 for v in early)
    assert all(v[0] < 0.8 and v[1] == v[0] for v in late)
    # 'status FDI' and tab completion see it; nothing was sent anywhere (STATUSTEXT is off)
    assert mp.status.msgs["FDI"].rotor == 3 and "f4" in mp.status.msgs["FDI"].get_fieldnames()
    assert str(mp.status.msgs["FDI"]).startswith("FDI {f1 : ")
    assert mp.the_master.written == []
    mp.command("fdi status")
    out = capsys.readouterr().out
    assert "FDI sysid 1: fault m3" in out and "gyro HIGHRES_IMU 200 Hz" in out and "servo 50 Hz" in out
    assert fdi.delivery_errors == {}


@needs_mavproxy
def test_in_process_blind_at_4_hz_then_fdi_rates_takes_the_streams_from_mavproxy(tmp_path, capsys):
    msgs = _flight(tmp_path, "slow", 9.0, rates={"HIGHRES_IMU": 4, "SERVO_OUTPUT_RAW": 4})
    mp, clock = FakeMPState(streamrate=4), Clock()
    fdi = _load(mp, clock)
    _feed(mp, clock, msgs, until=5.0)
    blind = [s for s in mp.console.text() if "FDI blind" in s]
    assert len(blind) == 1 and blind[0].startswith("WARNING FDI blind: gyro 4 Hz, servo 4 Hz (need >=10/5 Hz); "
                                                   "to fix: set SRn_RAW_SENS >= 10 and SRn_RC_CHAN >= 5"), blind
    assert "'fdi rates 50'" in blind[0]
    assert mp.console.status["FDI"][0] == "FDI blind"
    mp.command("fdi rates 50")
    out = capsys.readouterr().out
    assert "streamrate was 4" in out and "now -1" in out
    assert mp.settings.streamrate == -1
    sent = [m for m in mp.the_master.sent() if m.name == "COMMAND_LONG"]
    assert {(m.fields["command"], m.fields["param1"], m.fields["param2"]) for m in sent} == {
        (511, 105.0, 20000.0), (511, 36.0, 20000.0)}
    assert all(m.fields["target_system"] == 1 and m.sysid == 255 for m in sent)
    # the (recorded) vehicle does not obey: asked again every 3 s, 3 times, then said so
    _feed(mp, clock, msgs[len([1 for t, _ in msgs if t <= 5.0]):])
    sent = [m for m in mp.the_master.sent() if m.name == "COMMAND_LONG"]
    assert len(sent) == 4  # 2 at 5 s + 2 at 8 s; the third attempt would be at 11 s
    # handing the rates back to MAVProxy stops the module from fighting it
    mp.settings.streamrate = 4
    clock.t += 1.0
    fdi.idle_task()
    assert any("streamrate is 4 again" in s for s in mp.console.text())
    clock.t += 10.0
    fdi.idle_task()
    assert len([m for m in mp.the_master.sent() if m.name == "COMMAND_LONG"]) == 4


@needs_mavproxy
def test_in_process_two_vehicles_one_detector_each(tmp_path):
    a = _flight(tmp_path, "a", 12.0, sysid=1, seed=1)
    b = _flight(tmp_path, "b", 12.0, sysid=2, seed=2, fault_rotor=2, fault_f=0.5, fault_onset_s=8.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    fdi = _load(mp, clock)
    _feed(mp, clock, sorted(a + b, key=lambda x: x[0]))
    assert sorted(fdi.vehicles) == [1, 2]
    alerts = [s for s in mp.console.text() if "motor" in s]
    assert all(re.match(r"sysid 2: (WARNING |CRITICAL )?FDI: ", s) and "motor 2" in s for s in alerts), alerts[:3]
    assert any(s.startswith("sysid 2: CRITICAL FDI: motor 2 thrust") for s in alerts), alerts[:3]
    assert mp.the_master.sysid_state[2].messages["FDI"].rotor == 2
    assert mp.the_master.sysid_state[1].messages["FDI"].rotor == 0
    assert mp.console.status["FDI"][0].startswith("FDI 1:healthy 2:fault m2")


@needs_mavproxy
def test_in_process_send_on_puts_statustext_on_master_and_outputs(tmp_path):
    msgs = _flight(tmp_path, "fault", 12.0, fault_rotor=1, fault_f=0.5, fault_onset_s=8.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    out = FakeOutput()
    mp.mav_outputs.append(out)
    _load(mp, clock)
    mp.command("fdi send on")
    _feed(mp, clock, msgs)
    texts = [m for m in mp.the_master.sent() if m.name == "STATUSTEXT"]
    crit = [m for m in texts if m.fields["severity"] == 2]  # MAV_SEVERITY_CRITICAL, as mavfdi monitor
    assert crit and crit[0].fields["text"].startswith("FDI: motor 1 thrust")
    assert all(m.fields["severity"] == 4 for m in texts if "suspect" in m.fields["text"])  # WARNING
    assert all(m.sysid == 255 and m.compid == 230 for m in texts)  # as MAVProxy itself
    assert [m.fields["text"] for b in out.written for m in parse_packets(b)] == [m.fields["text"] for m in texts]
    shown = [re.sub(r"^(CRITICAL|WARNING) ", "", s) for s in mp.console.text() if "FDI: " in s and "motor 1" in s]
    assert set(m.fields["text"] for m in texts) <= set(shown) and len(texts) <= len(shown)


@needs_mavproxy
def test_in_process_vehicle_command_restarts_detectors_and_reports_bad_files(tmp_path, capsys):
    msgs = _flight(tmp_path, "ok", 6.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    fdi = _load(mp, clock)
    _feed(mp, clock, msgs)
    old = fdi.vehicles[1].detector
    assert old.vehicle.esc.pwm_min == 1000.0 and fdi.vehicles[1].stream.params  # MOT_* heard
    toml = tmp_path / "mine.toml"
    toml.write_text(load_vehicle("quad-x-450").to_toml())
    mp.command(f"fdi vehicle {toml}")
    out = capsys.readouterr().out
    assert "for every vehicle" in out and "restarted the detector of sysid 1" in out
    assert fdi.vehicles[1].detector is not old
    mp.command(f"fdi vehicle {tmp_path / 'missing.toml'}")
    err = capsys.readouterr().out
    assert err.startswith("FDI: vehicle") and "no such file" in err and len(err.strip().splitlines()) == 1
    mp.command("fdi vehicle quad-x-450 300")
    assert "sysid must be 1..255" in capsys.readouterr().out
    mp.command("fdi calibrate")
    assert "not available yet" in capsys.readouterr().out
    mp.command("fdi rates fast")
    assert "rate must be a number" in capsys.readouterr().out
    mp.command("fdi")
    assert capsys.readouterr().out.startswith("usage: fdi")
    fdi.unload()
    assert "fdi" not in mp.command_map and "FDI" not in mp.status.msgs


@pytest.mark.e2e
@needs_mavproxy
def test_importing_the_module_keeps_mavproxys_pymavlink_dialect():
    # MAVProxy picks its dialect (--dialect, default "all") and protocol; mavfdi.mavlink
    # forces ardupilotmega / MAVLink 2 at import: the module must put MAVProxy's back
    code = ("import os; os.environ['MAVLINK09'] = '1'\n"
            "from pymavlink import mavutil; mavutil.set_dialect('all')\n"
            "from MAVProxy.modules.lib import mp_module\n"
            "keys = ('MAVLINK20', 'MAVLINK09', 'MAVLINK_DIALECT')\n"
            "before = [os.environ.get(k) for k in keys]\n"
            "import mavfdi.mavproxy\n"
            "assert [os.environ.get(k) for k in keys] == before, before\n"
            "print(mavutil.current_dialect, mavutil.mavlink.__name__)\n")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("MAVLINK20", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["all", "pymavlink.dialects.v10.all"]


# ------------------------------------------------------- a real MAVProxy
def _user_cache() -> str:
    return os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")


class MAVProxy:
    """``python -m MAVProxy.mavproxy`` headless, with mavfdi.mavproxy loaded; stdout read line by line
    with the arrival time of each line."""

    def __init__(self, tmp_path: Path, port: int, cmds=(), out: str | None = None, extra=()):
        cmd = [sys.executable, "-m", "MAVProxy.mavproxy", "--master", f"udpin:127.0.0.1:{port}",
               "--daemon", "--non-interactive", "--state-basedir", str(tmp_path),
               "--load-module", "mavfdi.mavproxy", *extra]
        for c in cmds:
            cmd += ["--cmd", c]
        if out is not None:
            cmd += ["--out", out]
        # HOME: no ~/.mavinit.scr of the user; the compiled-detector cache stays the user's
        env = dict(os.environ, PYTHONUNBUFFERED="1", HOME=str(tmp_path), XDG_CACHE_HOME=_user_cache(),
                   PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
        self.lines: list[tuple[float, str]] = []
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, cwd=tmp_path, env=env)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for raw in self.proc.stdout:
            self.lines.append((time.time(), raw.decode("utf-8", "replace").rstrip("\n")))

    def wait(self, pattern: str, timeout: float, after: float = 0.0):
        """(arrival time, match) of the first line after ``after`` matching ``pattern``."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            for t, s in list(self.lines):
                if t >= after:
                    m = rx.search(s)
                    if m:
                        return t, m
            if time.monotonic() > deadline or self.proc.poll() is not None:
                return None
            time.sleep(0.02)

    def text(self) -> str:
        return "\n".join(s for _, s in self.lines)

    def close(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self._reader.join(timeout=5)


def _start(tmp_path, cmds=(), out=None, duration_s=60.0):
    port = free_udp_port()
    mp = MAVProxy(tmp_path, port, cmds=cmds, out=out)
    if mp.wait(r"Waiting for heartbeat", 60.0) is None:
        mp.close()
        pytest.fail("MAVProxy did not start:\n" + mp.text())
    sim = Child(simulate_cmd(f"udpout:127.0.0.1:{port}", sysid=1, seed=3, duration_s=duration_s), "vehicle")
    return mp, sim


@pytest.mark.e2e
@pytest.mark.xdist_group("live-1")
@needs_mavproxy
def test_mavproxy_console_names_the_motor_within_1s_of_the_fault(tmp_path):
    with EndpointHub() as gcs:  # a second ground station on MAVProxy's --out
        mp, sim = _start(tmp_path, cmds=["fdi rates 100", "repeat add 1 fdi status"], out=gcs.conn_str)
        try:
            assert mp.wait(r"FDI: following vehicle 1:1", 20.0), mp.text()
            assert mp.wait(r"now -1", 1.0)  # 'fdi rates' took the streams from MAVProxy's streamrate
            # the simulator's own rates are 200 and 50 Hz: both near 100 means 'fdi rates 100' took
            # effect (the status line once a second; the rate meter needs its window to settle)
            pat = r"FDI sysid 1: healthy, f-hat .* gyro HIGHRES_IMU (\d+) Hz, servo (\d+) Hz"
            after, ok, deadline = 0.0, None, time.monotonic() + 25.0
            while time.monotonic() < deadline:
                ok = mp.wait(pat, max(0.1, deadline - time.monotonic()), after=after)
                assert ok, mp.text()
                if 60 < int(ok[1].group(1)) < 150 and 60 < int(ok[1].group(2)) < 150:
                    break
                after = ok[0] + 1e-3
            else:
                pytest.fail(f"the rates never settled near 100 Hz: {ok[1].group(0)}")
            t_ok = time.time()
            time.sleep(4.0)  # a few seconds of healthy flight
            assert gcs.addr_of(1, 1), "MAVProxy forwarded nothing of the vehicle to its --out"
            t_fault = gcs.inject_failure(1, rotor=3, f=0.6)
            hit = mp.wait(r"CRITICAL FDI: motor (\d) thrust (\d+)% \(f=([0-9.]+)\)", 5.0, after=t_fault)
            assert hit is not None, mp.text()[-3000:]
            latency = hit[0] - t_fault
            assert hit[1].group(1) == "3"
            assert latency <= 1.0, latency
            ack = gcs.wait_for(lambda h: h.msg.name == "COMMAND_ACK" and h.msg.fields["command"] == 420, 1.0)
            assert ack is not None and ack.msg.fields["result"] == 0
            time.sleep(max(0.0, t_fault + 1.1 - time.time()))
            within = [(t - t_fault, s) for t, s in mp.lines if t_fault <= t <= t_fault + 1.0
                      and s.startswith("CRITICAL FDI: motor 3 thrust")]
            print(f"fault -> MAVProxy console: first {latency * 1000:.0f} ms ({hit[1].group(0)}), "
                  f"last within 1 s {within[-1][0] * 1000:.0f} ms ({within[-1][1]})")
        finally:
            mp.close()
            sim.close()
        alarms = [s for t, s in mp.lines if t_ok <= t < t_fault and re.search(r"FDI( blind|: (motor|suspect))", s)]
        assert alarms == []
        # STATUSTEXT is off by default: nothing of FDI went to the other ground station
        assert not gcs.messages(lambda h: h.msg.name in ("STATUSTEXT", "NAMED_VALUE_FLOAT"))


@pytest.mark.e2e
@pytest.mark.xdist_group("live-1")
@needs_mavproxy
def test_mavproxy_default_streamrate_makes_fdi_say_blind(tmp_path):
    toml = tmp_path / "mine.toml"
    toml.write_text(load_vehicle("quad-x-450").to_toml())
    mp, sim = _start(tmp_path, cmds=["fdi status", f"fdi vehicle {toml}", "fdi calibrate"])
    try:
        assert mp.wait(r"FDI: no vehicle heard yet", 1.0), mp.text()
        assert mp.wait(r"FDI: vehicle model quad-x-450 .*for every vehicle", 1.0), mp.text()
        assert mp.wait(r"not available yet", 1.0)
        seen = mp.wait(r"FDI: following vehicle 1:1", 20.0)
        assert seen, mp.text()
        # the simulator starts at 200 Hz; MAVProxy's REQUEST_DATA_STREAM (4 Hz, every 15 s) slows it
        # a WARNING, said so in words (the text console has no colours), with the fix
        hit = mp.wait(r"WARNING FDI blind: gyro (\d+) Hz, servo (\d+) Hz \(need >=10/5 Hz\); to fix: set "
                      r"SRn_RAW_SENS >= 10 and SRn_RC_CHAN >= 5", 25.0, after=seen[0])
        assert hit is not None, mp.text()[-3000:]
        assert int(hit[1].group(1)) <= 5 and int(hit[1].group(2)) <= 5
        assert "'fdi rates 50' asks the vehicle for more" in mp.text()
    finally:
        mp.close()
        sim.close()


@needs_mavproxy
def test_in_process_a_motor_weak_from_take_off_is_said_once(tmp_path):
    """The module's detector learns a loss there before it started as normal; the trim it
    learned (Detector.start_trim) names the motor once on MAVProxy's console, as a WARNING,
    and nothing CRITICAL follows."""
    msgs = _flight(tmp_path, "weak", 10.0, fault_rotor=3, fault_f=0.5, fault_onset_s=0.0, manoeuvre="moderate")
    mp, clock = FakeMPState(streamrate=-1), Clock()
    _load(mp, clock)
    _feed(mp, clock, msgs)
    lines = [s for _, s in mp.console.lines]
    weak = [s for s in lines if "weak from start" in s]
    assert len(weak) == 1 and weak[0].startswith("WARNING FDI: motor 3 weak from start (trim f="), weak
    assert abs(float(weak[0].split("f=")[1].rstrip(")")) - 0.5) <= 0.05
    assert not [s for s in lines if "thrust" in s and s.startswith("FDI: motor")]
    assert mp.said == []


@needs_mavproxy
def test_monitor_and_module_say_blind_at_the_same_moment_in_the_same_words(tmp_path):
    """One policy (mavfdi.live_policy) in both hosts: the same slow flight makes ``mavfdi
    monitor`` and the MAVProxy module say blind at the same moment (the module looks every
    CHECK_S), in the same words, and say how to fix it."""
    from mavfdi.live import LiveMonitor
    from mavfdi.mavlink import message_from_pymavlink
    from tests.test_live import ScriptedLink

    msgs = _flight(tmp_path, "slow", 6.0, rates={"HIGHRES_IMU": 4, "SERVO_OUTPUT_RAW": 4})
    mp, clock = FakeMPState(streamrate=-1), Clock()
    fdi = _load(mp, clock)
    _feed(mp, clock, msgs)
    t, events, link = [0.0], [], ScriptedLink()
    mon = LiveMonitor(link, None, clock=lambda: t[0], on_event=events.append, param_requests=False)
    for tt, m in msgs:
        t[0] = tt
        mon.process(message_from_pymavlink(m, t_wall=tt))
        mon.tick(tt)
    said = [e for e in events if e.get("type") == "blind" and e["blind"]]
    shown = [(tt, s) for tt, s in mp.console.lines if "FDI blind" in s]
    assert len(said) == 1 and len(shown) == 1, (said, shown)
    assert abs(said[0]["t_wall"] - shown[0][0]) <= fdi_module().CHECK_S + 0.05
    assert shown[0][1].startswith(f"WARNING {said[0]['text']}; ")
    statustext = [m.fields["text"] for m in link.sent_messages() if m.name == "STATUSTEXT"]
    assert statustext == [said[0]["text"]]
    assert said[0]["fix"].split(", or ")[0] in shown[0][1]      # the same vehicle-side fix
    assert fdi.vehicles[1].watch.why == mon.vehicles[1].watch.why == "gyro 4 Hz, servo 4 Hz"


def fdi_module():
    return _fdi_module()


@needs_mavproxy
def test_model_line_follows_the_parameters_in_both_hosts_within_80_columns(tmp_path, capsys):
    """Until the parameters arrive both hosts say the built-in default; once they describe the
    same frame (a quad-x, as the default) the model is said to come from them, in the MAVProxy
    status and the monitor's console alike, each line within 80 columns."""
    from rich.console import Console

    from mavfdi.commands.monitor_cmd import _table
    from mavfdi.live import LiveMonitor
    from mavfdi.mavlink import message_from_pymavlink
    from tests.test_live import ScriptedLink

    msgs = _flight(tmp_path, "params", 5.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    _load(mp, clock)
    _feed(mp, clock, msgs[:50])
    mp.command("fdi status")
    early = capsys.readouterr().out
    assert "FDI sysid 1: model quad-x-450, the built-in default, until the parameters arrive" in early
    _feed(mp, clock, msgs[50:])
    mp.command("fdi status")
    out = capsys.readouterr().out
    assert "FDI sysid 1: model quad-x, 4 motors, from the vehicle's parameters" in out, out
    assert "until" not in out
    model_lines = [x for x in out.splitlines() if "model" in x]
    assert model_lines and all(len(x) <= 80 for x in model_lines), model_lines

    t, link = [0.0], ScriptedLink()
    mon = LiveMonitor(link, None, clock=lambda: t[0], param_requests=False)
    shots = []
    for i, (tt, m) in enumerate(msgs):
        t[0] = tt
        mon.process(message_from_pymavlink(m, t_wall=tt))
        mon.tick(tt)
        if i in (50, len(msgs) - 1):
            con = Console(width=80, record=True, file=open(os.devnull, "w"))
            con.print(_table(mon))
            shots.append(con.export_text())
    assert "until the parameters arrive" in shots[0]
    assert "sysid 1: model quad-x, 4 motors, from the vehicle's parameters" in shots[1], shots[1]
    assert "until" not in shots[1]
    assert all(len(x) <= 80 for s in shots for x in s.splitlines())


@needs_mavproxy
def test_console_severity_is_in_the_words_and_the_colours(tmp_path):
    """MAVProxy's text console prints no colours, so WARNING and CRITICAL differ in their
    words; on the GUI console they take the colours MAVProxy gives a vehicle's STATUSTEXT
    (CRITICAL white on red, WARNING black on orange).  Without speech the first CRITICAL is
    printed in its colours (``say`` would print it plain)."""
    msgs = _flight(tmp_path, "fault", 13.0, fault_rotor=3, fault_f=0.6, fault_onset_s=9.0)
    mp, clock = FakeMPState(streamrate=-1), Clock()
    _load(mp, clock)
    _feed(mp, clock, msgs)
    text = mp.console.text()
    crit = [s for s in text if s.startswith("CRITICAL FDI: motor 3")]
    warn = [s for s in text if s.startswith("WARNING FDI: ")]
    assert crit and warn, text
    assert {mp.console.colours[s] for s in crit} == {("white", "red")}
    assert {mp.console.colours[s] for s in warn} == {("black", "orange")}
    assert mp.said == []
    assert not [s for s in text if s.startswith("FDI: ") and ("thrust" in s or "suspect" in s)]
