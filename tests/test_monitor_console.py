"""``mavfdi monitor`` as an operator sees it: the 80-column console, and never silently blind.

Real processes on 127.0.0.1: the built-in simulated vehicle (``mavfdi simulate
--connect``), the monitor, and for the ground-station case a real MAVProxy
from PyPI with its default stream rate, which re-sends REQUEST_DATA_STREAM at
4 Hz every 15 s and so lowers whatever rates the monitor asked for.
"""

from __future__ import annotations

import json
import os
import pty
import re
import select
import signal
import subprocess
import sys
import time

import pytest

from tests.support.net import free_udp_port as free_port

pytestmark = [pytest.mark.e2e, pytest.mark.xdist_group("live-1")]

ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]|\x1b[()][A-Za-z0-9]|\x1b[=>]")


def simulate(port: int, *extra: str, duration: float = 14.0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mavfdi", "simulate", "--connect", f"udpout:127.0.0.1:{port}",
                             "--duration", str(duration), "--seed", "3", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_console_fits_80_columns_and_shows_alerts_while_it_runs():
    port = free_port()
    master, slave = pty.openpty()
    env = dict(os.environ, COLUMNS="80", LINES="40", TERM="xterm")
    # the monitor runs until the vehicle has flown, then Ctrl-C (its summary, as at the end of a
    # --duration; 60 s is a safety net): a fixed --duration 13 ended it before the fault at the
    # vehicle's 8 s when a busy machine slowed the vehicle's start-up, and its clock, which does
    # not catch up after a stall
    mon = subprocess.Popen([sys.executable, "-m", "mavfdi", "monitor", f"udpin:127.0.0.1:{port}", "--duration", "60"],
                           stdout=slave, stderr=slave, stdin=subprocess.DEVNULL, env=env, close_fds=True)
    os.close(slave)
    time.sleep(1.5)
    sim = simulate(port, "--fault", "3:0.5@8", duration=14.0)
    out = b""
    stopped = False
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        if not stopped and sim.poll() is not None:
            mon.send_signal(signal.SIGINT)
            stopped = True
        r, _, _ = select.select([master], [], [], 0.2)
        if r:
            try:
                chunk = os.read(master, 65536)
            except OSError:
                break
            if not chunk:
                break
            out += chunk
        elif mon.poll() is not None:
            break
    mon.wait(timeout=30)
    sim.wait(timeout=30)
    os.close(master)
    text = ANSI.sub("", out.decode("utf-8", "replace"))
    lines = [ln for part in text.split("\n") for ln in part.split("\r")]
    assert max(len(ln.rstrip()) for ln in lines) <= 80, max(lines, key=len)
    live, _, summary = text.partition("monitored ")
    assert summary, text[-2000:]
    # while it ran: the table's header, and the CRITICAL naming the motor under it
    assert "status" in live and "sys" in live
    assert re.search(r"CRIT FDI: motor 3", live), live[-3000:]
    assert "aler\u2026" not in text


def _json_monitor(port: int, *extra: str, duration: float) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "mavfdi", "monitor", f"udpin:127.0.0.1:{port}", "--json-lines",
                             "--duration", str(duration), *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _events(proc) -> list[dict]:
    out, _ = proc.communicate(timeout=120)
    return [json.loads(x) for x in out.splitlines() if x.startswith("{")]


def test_ground_station_default_rates_make_the_monitor_say_blind_and_show_no_f_hat():
    port = free_port()
    mon = _json_monitor(port, "--values-rate", "5", duration=12.0)
    time.sleep(1.5)
    sim = simulate(port, "--rate", "HIGHRES_IMU=4", "--rate", "SERVO_OUTPUT_RAW=4", duration=11.0)
    ev = _events(mon)
    sim_out, _ = sim.communicate(timeout=30)
    blind = [e for e in ev if e.get("type") == "blind" and e.get("blind")]
    assert blind, ev
    # the first second's rate can read high (the simulator catches up after its start-up)
    assert re.fullmatch(r"gyro [0-9] Hz(, servo [0-9] Hz)?", blind[0]["blind"]) and blind[0]["severity"] == "WARNING"
    # the operator was told on the link, once
    assert sim_out.count("FDI blind: gyro") == 1, sim_out
    # no periodic f-hat while blind, and the summary says blind, with no f-hat
    assert not [e for e in ev if e.get("type") == "values" and e["t_wall"] > blind[0]["t_wall"]]
    veh = [e for e in ev if e.get("type") == "summary"][0]["vehicles"][0]
    assert veh["status"] == "blind" and veh["f_hat"] is None


mavproxy = pytest.importorskip("MAVProxy", reason="MAVProxy (test extra) not installed")


def test_behind_mavproxy_default_streamrate_the_fault_is_named_or_blindness_was_said_first(tmp_path):
    """The README's recipe: vehicle -> MAVProxy (default streamrate 4, re-sent every 15 s) -> monitor
    with --request-rates 50.  A fault at 45 s is named within 1.5 s, or a WARNING (blind) reached the
    operator before it.  MAVProxy's own REQUEST_DATA_STREAM never reaches its --out, so the monitor
    does not blame another GCS: it asks again."""
    p_master, p_out = free_port(), free_port()
    env = dict(os.environ, HOME=str(tmp_path), PYTHONUNBUFFERED="1",   # no ~/.mavinit.scr of the user
               XDG_CACHE_HOME=os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"))
    mp = subprocess.Popen([sys.executable, "-m", "MAVProxy.mavproxy", "--master", f"udpin:127.0.0.1:{p_master}",
                           "--out", f"udpout:127.0.0.1:{p_out}", "--daemon", "--non-interactive",
                           "--state-basedir", str(tmp_path)], stdout=subprocess.DEVNULL,
                          stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL, cwd=tmp_path, env=env)
    try:
        mon = _json_monitor(p_out, "--request-rates", "50", duration=60.0)   # past the fault after a slow start
        time.sleep(2.0)
        sim = simulate(p_master, "--fault", "3:0.5@45", duration=51.0)
        ev = _events(mon)
        sim.communicate(timeout=30)
    finally:
        mp.terminate()
        mp.wait(timeout=20)
    # 45 s of the simulator's flight: from its first message (its start-up took 5-9 s here, which
    # a time taken at its launch counted as detection delay)
    t_fault = next(e["t_wall"] for e in ev if e.get("type") == "vehicle") + 45.0
    named = [e for e in ev if e.get("type") == "alert" and e.get("severity") == "CRITICAL" and e.get("rotor") == 3]
    warned = [e for e in ev if e.get("type") in ("blind", "rates_lowered") and e.get("severity") == "WARNING"
              and e["t_wall"] < t_fault]
    assert (named and named[0]["t_wall"] - t_fault <= 1.5) or warned, ev[-20:]
    # MAVProxy lowers the rates every 15 s: the monitor noticed and kept asking
    assert [e for e in ev if e.get("type") == "request"]
