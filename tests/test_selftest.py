"""``mavfdi selftest`` end to end (real processes, real UDP on 127.0.0.1), and its judge."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavfdi.selftest import child_env, judge, python_cmd

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.e2e
@pytest.mark.xdist_group("live-1")
def test_selftest_passes_end_to_end_in_under_30_s():
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "mavfdi", "selftest"], capture_output=True, text=True, timeout=60)
    elapsed = time.monotonic() - t0
    assert r.returncode == 0, r.stdout + r.stderr
    assert "selftest: PASS" in r.stdout
    assert "alerts during the healthy phase: 0" in r.stdout
    m = re.search(r"latest CRITICAL within 1 s: motor (\d), f = ([0-9.]+), \|f - f_true\| = ([0-9.]+), "
                  r"latency ([0-9.]+) s", r.stdout)
    assert m, r.stdout
    assert int(m.group(1)) == 3
    assert float(m.group(3)) <= 0.05
    assert float(m.group(4)) <= 1.0
    assert elapsed < 30.0
    print(r.stdout)   # the figures, with pytest -s


@pytest.mark.e2e
def test_selftest_passes_on_a_cold_cache_the_first_run_after_an_install(tmp_path):
    """The README's first command as a new user runs it: the installed console script, in
    the clone, on an empty cache.  The detector and the simulator compile first (about a
    minute on 2 cores, two when they are busy), and the monitor child must still be heard within the start-up timeout.  In the
    clone, a child's ``python -m mavfdi`` found the clone's package before the installed
    one, compiled it again, and every run there failed (:func:`mavfdi.selftest.python_cmd`)."""
    script = Path(sys.executable).with_name("mavfdi")
    assert script.exists(), f"no console script beside {sys.executable}: install the project first"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("PYTHONPATH", None)
    r = subprocess.run([str(script), "selftest"], capture_output=True, text=True, timeout=180, env=env,
                       cwd=REPO)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "selftest: PASS" in r.stdout
    assert "compiling the detector" in r.stderr
    assert any((tmp_path / "mavfdi").iterdir())          # the cache the children loaded from


def test_judge_uses_the_latest_critical_within_the_window():
    t0 = 100.0
    texts = [(t0 + 0.3, 2, "FDI: motor 3 thrust 81% (f=0.81)"), (t0 + 0.8, 2, "FDI: motor 3 thrust 61% (f=0.61)"),
             (t0 + 1.5, 2, "FDI: motor 3 thrust 60% (f=0.60)")]
    v = judge(texts, t0, rotor=3, f_true=0.6)
    assert v["passed"] and v["f_reported"] == 0.61 and abs(v["latest_critical_latency_s"] - 0.8) < 1e-9


def test_judge_fails_on_a_healthy_phase_alert_wrong_motor_or_late_estimate():
    t0 = 100.0
    assert not judge([(t0 - 2, 4, "FDI: suspect motor 1 (f=0.85)"), (t0 + 0.5, 2, "FDI: motor 3 thrust 60% (f=0.60)")],
                     t0, 3, 0.6)["passed"]
    assert not judge([(t0 + 0.5, 2, "FDI: motor 2 thrust 60% (f=0.60)")], t0, 3, 0.6)["passed"]
    assert not judge([(t0 + 0.5, 2, "FDI: motor 3 thrust 70% (f=0.70)")], t0, 3, 0.6)["passed"]
    assert not judge([(t0 + 1.2, 2, "FDI: motor 3 thrust 60% (f=0.60)")], t0, 3, 0.6)["passed"]
    assert not judge([(t0 + 0.5, 4, "FDI: motor 3 or 1 thrust 60% (ambiguous)")], t0, 3, 0.6)["passed"]
    # a first CRITICAL on the wrong motor fails, however right the latest one is
    wrong_first = judge([(t0 + 0.1, 2, "FDI: motor 1 losing thrust"), (t0 + 0.5, 2, "FDI: motor 3 thrust 60% (f=0.60)")],
                        t0, 3, 0.6)
    assert not wrong_first["passed"] and "named motor 1" in wrong_first["reason"]


def test_selftest_binds_only_loopback():
    """The selftest's router and the children's sockets are on 127.0.0.1."""
    from mavfdi.mavlink import open_link
    from mavfdi.selftest import Hub

    hub = Hub()
    try:
        assert hub.sock.getsockname()[0] == "127.0.0.1"
        assert hub.conn_str.startswith("udpout:127.0.0.1:")
        link = open_link(hub.conn_str, 1, 191)   # what the vehicle and the monitor open
        try:
            link.send("HEARTBEAT", type=18, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
            assert link._conn.port.getsockname()[0] == "127.0.0.1"
        finally:
            link.close()
    finally:
        hub.close()


@pytest.mark.e2e
def test_children_run_this_mavfdi_not_one_in_the_working_directory(tmp_path):
    """A ``mavfdi`` package in the working directory (a checkout) must not stand in for the
    one the parent runs: the selftest's children run the parent's package."""
    import mavfdi
    shadow = tmp_path / "mavfdi"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("")
    (shadow / "__main__.py").write_text("print('the shadow package')\nraise SystemExit(3)\n")
    old = subprocess.run([sys.executable, "-m", "mavfdi", "--help"], cwd=tmp_path, capture_output=True,
                         text=True, env=child_env(), timeout=60)
    assert old.returncode == 3 and "shadow" in old.stdout     # what a plain -m child ran
    r = subprocess.run(python_cmd("--help"), cwd=tmp_path, capture_output=True, text=True, env=child_env(),
                       timeout=60)
    assert r.returncode == 0 and "shadow" not in r.stdout and "selftest" in r.stdout, r.stdout + r.stderr
    where = subprocess.run([*python_cmd()[:2], "-c", "import mavfdi; print(mavfdi.__file__)"], cwd=tmp_path,
                           capture_output=True, text=True, env=child_env(), timeout=60)
    assert Path(where.stdout.strip()).resolve() == Path(mavfdi.__file__).resolve()


@pytest.mark.xdist_group("live-1")
def test_hub_loses_nothing_and_keeps_arrival_times_while_its_thread_is_stalled():
    """The hub's thread shares the GIL with whatever runs it.  A CI run's test process
    stalled it; with the default receive buffer (~200 datagrams) the kernel dropped what
    the vehicles sent, and the monitor saw a data gap mid-test.  1.5 s of two vehicles'
    traffic (~800 datagrams/s) must survive a stall, and keep its arrival times."""
    import socket

    from mavfdi.mavlink import MavEncoder
    from mavfdi.selftest import Hub

    enc = MavEncoder(1, 1)
    with Hub() as hub:
        tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            dest = ("127.0.0.1", hub.port)
            tx.sendto(enc.encode("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=0,
                                 system_status=4), dest)
            assert hub.wait_for(lambda h: h.msg.name == "HEARTBEAT", 2.0)
            n, sent_at = 1200, []
            with hub.lock:                                   # the stall: the hub cannot take any
                t0 = time.time()
                for i in range(n):
                    tx.sendto(enc.encode("HEARTBEAT", type=2, autopilot=3, base_mode=0, custom_mode=i + 1,
                                         system_status=4), dest)
                    sent_at.append(time.time())
                    if i % 100 == 99:
                        time.sleep(0.1)
                stalled_s = time.time() - t0
            deadline = time.monotonic() + 5.0
            numbered = lambda h: h.msg.fields["custom_mode"] > 0      # noqa: E731
            while len(hub.messages(numbered)) < n and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            tx.close()
        got = hub.messages(numbered)
    assert stalled_s > 1.0
    assert len(got) == n                                     # none dropped
    if hub._kernel_time:                                     # Linux: the kernel's receive stamps
        late = max(h.t - sent_at[int(h.msg.fields["custom_mode"]) - 1] for h in got)
        assert late < 0.05, late                             # not the time the thread got to it


def test_a_cold_compile_says_what_it_compiles_how_long_it_takes_and_keeps_saying_it():
    """The first run compiles for a minute or more: the notice says so (it promised "~20 s"
    and then said nothing for 39 s), says how long it has been while it works, and when it
    is done; a second stage says only what it compiles."""
    import io
    import time

    from mavfdi import jit

    out = io.StringIO()
    jit._explained = False
    took = jit.warm_up(lambda: time.sleep(3.0), "the detector", notice_after_s=0.2, stream=out, every_s=0.5)
    jit.warm_up(lambda: time.sleep(1.0), "the simulated vehicle", notice_after_s=0.2, stream=out, every_s=5.0)
    jit.warm_up(lambda: None, "nothing", notice_after_s=0.2, stream=out)      # warm: silent
    lines = out.getvalue().splitlines()
    assert lines[:2] == ["mavfdi: compiling the detector...", f"mavfdi:   only on the first run: {jit.COLD_COMPILE}"]
    assert "~20 s" not in out.getvalue()
    assert [x for x in lines if x.startswith("mavfdi:   still compiling the detector: ")], lines
    assert f"mavfdi: compiled the detector in {took:.0f} s; cached for the next runs" in lines
    assert "mavfdi: compiling the simulated vehicle..." in lines
    assert lines.count(f"mavfdi:   only on the first run: {jit.COLD_COMPILE}") == 1
    assert not [x for x in lines if "nothing" in x]
    # a terminal's 80 columns, with the longest stage name and a slow machine's figures
    longest = "the monitor's datagram path"
    assert all(len(x) <= 80 for x in lines + [f"mavfdi: compiled {longest} in 999 s; cached for the next runs",
                                              f"mavfdi:   still compiling {longest}: 999 s"])


def test_the_simulator_caches_its_compiled_code_where_the_selftest_warms_it(tmp_path):
    """The selftest compiles the simulator's functions first, in its own process, so that
    the simulator child only loads them.  Imported on its own (as ``mavfdi simulate``
    imports it) the simulator put that cache beside its sources instead, so a first run's
    child compiled them again inside the start-up timeout ("no message from the simulated
    vehicle")."""
    code = ("import mavfdi.sim.controller as c, mavfdi.sim.plant as p\n"
            "from numba.core.registry import CPUDispatcher\n"
            "fns = [f for m in (c, p) for f in vars(m).values() if isinstance(f, CPUDispatcher)]\n"
            "print(len(fns)); [print(f._cache._cache_path) for f in fns]\n")
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    env.pop("NUMBA_CACHE_DIR", None)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    n, *paths = r.stdout.split("\n")
    paths = [x for x in paths if x]
    assert int(n) >= 5 and len(paths) == int(n)
    assert all(Path(x).is_relative_to(tmp_path / "mavfdi") for x in paths), paths
