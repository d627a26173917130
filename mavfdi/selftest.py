"""``mavfdi selftest``: the whole chain on loopback, over real UDP, in separate processes.

Topology (all on 127.0.0.1; nothing listens on another interface)::

      simulated vehicle  --udpout-->  +-------------------------+  <--udpout--  mavfdi monitor
      (python -m mavfdi               |  Hub (this process)     |               (python -m mavfdi
       simulate)          <---------  |  udp 127.0.0.1:<port 0> |  --------->    monitor --json-lines)
                                      |  forwards every datagram|
                                      |  to every other peer,   |
                                      |  keeps a parsed copy    |
                                      +-------------------------+
                                          ^ injects MAV_CMD_INJECT_FAILURE (as a GCS, 255/190)

The :class:`Hub` is a minimal MAVLink router, like mavlink-router or MAVProxy
with several ``--out``: it binds one UDP socket on 127.0.0.1 with port 0 (the
kernel picks a free port, so there is no probe-then-bind race), learns each
peer from the first datagram it sends, and forwards every datagram to all
other peers.  Both child processes connect *out* to it, so neither needs a
port of its own; the monitor speaks first (its HEARTBEAT) because its
connection is outbound.  The selftest hears everything both send, with the
arrival time, and judges only what crossed the link -- not the monitor's own
console output.

Scenario: wait until the monitor publishes f-hat (it hears the vehicle), fly
``healthy_s`` healthy (the detector learns for ~3 s), then send
MAV_CMD_INJECT_FAILURE (param1 101 motor, param2 5 SLOW, param3 rotor,
param4 remaining fraction) to the vehicle.  PASS when

* the monitor sent no STATUSTEXT before the injection, and
* within ``window_s`` (1 s) of sending the command, it sent a CRITICAL
  STATUSTEXT naming the right motor, and the latest such CRITICAL in that
  window has ``|f - f_true| <= tol_f`` (the text carries f to 2 decimals).

Latency is measured from the moment the selftest *sent* the command, so it
includes the link and the vehicle's command handling (conservative).
"""

from __future__ import annotations

import os
import platform
import re
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from .mavlink import MavEncoder, Message, parse_packets
from .mavlink.enums import (FAILURE_TYPE_SLOW, FAILURE_UNIT_SYSTEM_MOTOR, MAV_CMD_INJECT_FAILURE,
                            MAV_COMP_ID_AUTOPILOT1, MAV_COMP_ID_ONBOARD_COMPUTER, MAV_RESULT_ACCEPTED,
                            MAV_SEVERITY)

#: The hub's receive buffer, bytes (what a stalled hub thread can fall behind by).
HUB_RCVBUF = 4 << 20
#: SO_TIMESTAMPNS where its number is known: the socket module's, or Linux's generic
#: socket options (35; the socket module does not name it).  None: arrival is this
#: thread's time.time().
_SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", None)
if _SO_TIMESTAMPNS is None and sys.platform.startswith("linux") and platform.machine().lower() in (
        "x86_64", "amd64", "i386", "i686", "aarch64", "arm64", "armv7l", "armv6l", "riscv64", "ppc64le", "s390x"):
    _SO_TIMESTAMPNS = 35
#: struct timespec, as SO_TIMESTAMPNS delivers it (two native longs), and room for it.
_TIMESPEC = struct.Struct("@ll")
_TS_ANC_SIZE = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0
#: The ground station identity the selftest injects the fault as (sysid, compid).
GCS_IDENTITY = (255, 190)
_TEXT_RE = re.compile(r"motor (\d+)\D.*\(f=([0-9.]+)\)")
_MOTOR_RE = re.compile(r"motor (\d+)\b")


@dataclass
class Heard:
    """One message the hub received: arrival time (Unix time; the kernel's receive stamp
    where it gives one), sender address, message."""

    t: float
    addr: tuple
    msg: Message


class Hub:
    """A minimal MAVLink UDP router on ``host`` (127.0.0.1 by default), for the selftest.

    Every datagram from a peer is forwarded to every other known peer; a copy
    is parsed (:meth:`parse`) and kept in :attr:`heard`.  Bounded: at most
    ``max_keep`` parsed messages are kept.
    """

    def __init__(self, host: str = "127.0.0.1", max_keep: int = 500_000) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        # This thread shares its process (and the GIL) with whatever runs the hub: a
        # test runner's garbage collection or a loaded machine can stall it.  The
        # default receive buffer (256 datagrams here, ~0.3 s of two vehicles) then
        # overflowed, the kernel dropped what the vehicles sent, and the monitor saw
        # a data gap and started learning again, mid-test.  4 MiB (the kernel clamps
        # it to net.core.rmem_max) holds seconds.
        try:
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, HUB_RCVBUF)
        except OSError:
            pass
        # Arrival times from the kernel (SO_TIMESTAMPNS, Linux), not from this thread's
        # clock once it gets to the datagram: a stall must not make an alert late.
        self._kernel_time = False
        if _SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self._kernel_time = True
            except OSError:
                pass
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self.host = host
        self.port = self.sock.getsockname()[1]
        self.max_keep = max_keep
        self.peers: list[tuple] = []
        self.heard: list[Heard] = []
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.gcs = MavEncoder(*GCS_IDENTITY)

    # ------------------------------------------------------------ thread
    def start(self) -> "Hub":
        self._thread = threading.Thread(target=self._loop, name="mavfdi-hub", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        while not self._stop.is_set():
            r, _, _ = select.select([self.sock], [], [], 0.05)
            if not r:
                continue
            for _ in range(1000):  # bounded burst per wake-up
                try:
                    data, addr, t = self._recv()
                except (BlockingIOError, InterruptedError):
                    break
                except OSError:
                    break
                self._take(data, addr, t)

    def _recv(self) -> tuple[bytes, tuple, float]:
        """One datagram, its sender and its arrival time (the kernel's where it tells)."""
        if not self._kernel_time:
            data, addr = self.sock.recvfrom(65535)
            return data, addr, time.time()
        data, anc, _flags, addr = self.sock.recvmsg(65535, _TS_ANC_SIZE)
        now = time.time()
        for level, kind, raw in anc:
            if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= _TIMESPEC.size:
                sec, nsec = _TIMESPEC.unpack_from(raw)
                t = sec + nsec * 1e-9
                if now - 3600.0 < t <= now + 0.01:      # a stamp on the clock time.time() reads
                    return data, addr, t
        return data, addr, now

    def parse(self, data: bytes) -> list[Message]:
        """The messages in one datagram."""
        return parse_packets(data)

    def forward_to(self, addr: tuple) -> list[tuple]:
        """The peers a datagram from ``addr`` goes to (every other one); call with the lock held."""
        return [p for p in self.peers if p != addr]

    def _take(self, data: bytes, addr: tuple, t: float) -> None:
        with self.lock:
            if addr not in self.peers:
                self.peers.append(addr)
            others = self.forward_to(addr)
        for p in others:
            try:
                self.sock.sendto(data, p)
            except OSError:
                pass
        msgs = self.parse(data)
        with self.lock:
            for m in msgs:
                m.t_wall = t
                if len(self.heard) < self.max_keep:
                    self.heard.append(Heard(t, addr, m))

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self.sock.close()

    def __enter__(self) -> "Hub":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ queries
    @property
    def conn_str(self) -> str:
        """What a child process passes to connect to the hub."""
        return f"udpout:{self.host}:{self.port}"

    def messages(self, pred: Callable[[Heard], bool] | None = None) -> list[Heard]:
        with self.lock:
            items = list(self.heard)
        return items if pred is None else [h for h in items if pred(h)]

    def addr_of(self, sysid: int, compid: int) -> tuple | None:
        """Address of the peer that sent as (sysid, compid), if heard."""
        for h in self.messages():
            if h.msg.sysid == sysid and h.msg.compid == compid:
                return h.addr
        return None

    def wait_for(self, pred: Callable[[Heard], bool], timeout_s: float, poll_s: float = 0.02) -> Heard | None:
        """The first heard message matching ``pred``, waiting up to ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            items = self.messages()
            for h in items[seen:]:
                if pred(h):
                    return h
            seen = len(items)
            if time.monotonic() >= deadline:
                return None
            time.sleep(poll_s)

    def send(self, data: bytes, addr: tuple | None = None) -> None:
        """Send a packet to one peer, or to all."""
        with self.lock:
            targets = [addr] if addr is not None else list(self.peers)
        for p in targets:
            self.sock.sendto(data, p)

    def inject_failure(self, sysid: int, rotor: int, f: float, compid: int = MAV_COMP_ID_AUTOPILOT1,
                       failure_type: int = FAILURE_TYPE_SLOW) -> float:
        """Send MAV_CMD_INJECT_FAILURE to the vehicle as a GCS; returns the send time."""
        pkt = self.gcs.encode("COMMAND_LONG", target_system=sysid, target_component=compid,
                              command=MAV_CMD_INJECT_FAILURE, confirmation=0,
                              param1=float(FAILURE_UNIT_SYSTEM_MOTOR),
                              param2=float(failure_type), param3=float(rotor), param4=float(f),
                              param5=0.0, param6=0.0, param7=0.0)
        addr = self.addr_of(sysid, compid)
        t = time.time()
        self.send(pkt, addr)
        return t


# ---------------------------------------------------------------- processes
#: The folder this mavfdi package was imported from (site-packages, or a checkout).
PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def python_cmd(*args: str) -> list[str]:
    """``python -m mavfdi ARGS`` with this interpreter, run with :func:`child_env`.

    ``-P`` keeps the working directory off the child's ``sys.path``.  Without it a child
    started in a checkout of the project (the README's first run: ``pip install . &&
    mavfdi selftest`` in the clone) imports the checkout's ``mavfdi``, not the installed
    one the parent runs.  The compiled-code cache is per source file, so that child
    compiled the detector again (~16 s) inside the 12 s start-up timeout, was killed
    before it could cache anything, and every selftest in that folder failed."""
    return [sys.executable, "-P", "-m", "mavfdi", *args]


def _site_dirs() -> set[Path]:
    import site
    import sysconfig
    dirs = [*site.getsitepackages(), site.getusersitepackages(),
            sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]]
    return {Path(d).resolve() for d in dirs if d}


def child_env(base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for :func:`python_cmd`: ``base`` (default ``os.environ``), unbuffered,
    and, when this mavfdi was not imported from an installed location (a test run or
    ``python -m mavfdi`` in a checkout), its folder first on ``PYTHONPATH``, so that the
    child runs the same package as the parent."""
    env = dict(os.environ if base is None else base, PYTHONUNBUFFERED="1")
    if PACKAGE_ROOT not in _site_dirs():
        env["PYTHONPATH"] = os.pathsep.join(x for x in (str(PACKAGE_ROOT), env.get("PYTHONPATH", "")) if x)
    return env


def simulate_cmd(conn: str, sysid: int = 1, seed: int = 1, duration_s: float | None = None,
                 signing_key_file: str | None = None, extra: tuple[str, ...] = ()) -> list[str]:
    """``python -m mavfdi simulate --connect CONN ...``: the built-in simulated vehicle on ``conn``.

    ``duration_s`` defaults to 60 s (simulate's own default is 30 s), a safety net
    so that a killed test or selftest leaves no vehicle running for long.
    """
    cmd = python_cmd("simulate", "--connect", conn, "--sysid", str(sysid), "--seed", str(seed))
    if signing_key_file is not None:
        cmd += ["--signing-key", signing_key_file]
    cmd += ["--duration", f"{60.0 if duration_s is None else duration_s:g}"]
    return cmd + list(extra)


def monitor_cmd(conn: str, sysid: int | None = None, duration_s: float | None = None,
                extra: tuple[str, ...] = ()) -> list[str]:
    cmd = python_cmd("monitor", conn, "--json-lines")
    if sysid is not None:
        cmd += ["--sysid", str(sysid)]
    if duration_s is not None:
        cmd += ["--duration", f"{duration_s:g}"]
    return cmd + list(extra)


class Child:
    """A child process with its stdout and stderr in temporary files (no pipe can fill up)."""

    def __init__(self, cmd: list[str], name: str) -> None:
        self.name = name
        self.cmd = cmd
        self.out = tempfile.TemporaryFile(mode="w+b")
        self.err = tempfile.TemporaryFile(mode="w+b")
        env = child_env()
        # SIGINT stops a child cleanly (its summary), so the child must not inherit it ignored,
        # as it is under a shell's background job (`mavfdi selftest &`, nohup)
        reset = (lambda: signal.signal(signal.SIGINT, signal.SIG_DFL)) if os.name == "posix" else None
        self.proc = subprocess.Popen(cmd, stdout=self.out, stderr=self.err, stdin=subprocess.DEVNULL, env=env,
                                     preexec_fn=reset)

    def alive(self) -> bool:
        return self.proc.poll() is None

    def stop(self, sig: int = signal.SIGINT, timeout_s: float = 5.0) -> int:
        """Ask it to stop (SIGINT: the monitor prints its summary), kill if it hangs."""
        if self.proc.poll() is None:
            try:
                self.proc.send_signal(sig)
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        return self.proc.returncode

    def output(self) -> tuple[str, str]:
        res = []
        for f in (self.out, self.err):
            f.seek(0)
            res.append(f.read().decode("utf-8", "replace"))
        return res[0], res[1]

    def close(self) -> None:
        self.stop()
        self.out.close()
        self.err.close()


# -------------------------------------------------------------------- judge
@dataclass
class SelftestResult:
    passed: bool
    reason: str
    rotor: int
    f_true: float
    healthy_s: float = 0.0
    alerts_before_fault: list = field(default_factory=list)   # texts
    first_critical_latency_s: float | None = None
    latest_critical_latency_s: float | None = None
    latest_critical_text: str | None = None
    f_reported: float | None = None
    rotor_reported: int | None = None
    ack_latency_s: float | None = None
    total_s: float = 0.0
    criticals: list = field(default_factory=list)   # (latency s, text)

    def lines(self) -> list[str]:
        out = [f"selftest: {'PASS' if self.passed else 'FAIL'}: {self.reason}",
               f"  fault injected: motor {self.rotor} f = {self.f_true:.2f} after {self.healthy_s:.1f} s healthy",
               f"  alerts during the healthy phase: {len(self.alerts_before_fault)}"
               + (f" ({'; '.join(self.alerts_before_fault[:3])})" if self.alerts_before_fault else "")]
        if self.ack_latency_s is not None:
            out.append(f"  COMMAND_ACK from the vehicle after {self.ack_latency_s * 1000:.0f} ms")
        for lat, text in self.criticals:
            out.append(f"  CRITICAL after {lat:.3f} s: {text}")
        if self.f_reported is not None:
            out.append(f"  latest CRITICAL within 1 s: motor {self.rotor_reported}, f = {self.f_reported:.2f}, "
                       f"|f - f_true| = {abs(self.f_reported - self.f_true):.3f}, "
                       f"latency {self.latest_critical_latency_s:.3f} s (first {self.first_critical_latency_s:.3f} s)")
        out.append(f"  total time {self.total_s:.1f} s")
        return out

    def to_json(self) -> dict:
        return {k: v for k, v in self.__dict__.items()}


def judge(statustexts: list[tuple[float, int, str]], t_fault: float, rotor: int, f_true: float,
          window_s: float = 1.0, tol_f: float = 0.05) -> dict:
    """Judge the monitor's STATUSTEXTs ``[(arrival time, severity, text)]`` against the truth.

    Returns a dict of SelftestResult fields (passed, reason, ...).
    """
    before = [t for (ta, _s, t) in statustexts if ta < t_fault]
    crit = [(ta - t_fault, t) for (ta, s, t) in statustexts
            if s <= MAV_SEVERITY["CRITICAL"] and t_fault <= ta <= t_fault + window_s]
    res: dict = {"alerts_before_fault": before, "criticals": crit}
    if before:
        return {**res, "passed": False, "reason": f"{len(before)} alert(s) during the healthy phase"}
    if not crit:
        return {**res, "passed": False, "reason": f"no CRITICAL STATUSTEXT within {window_s:g} s of the fault"}
    # every CRITICAL must name the faulty motor: a first one on the wrong motor is a wrong
    # alarm however right the later ones are
    for lat_i, text_i in crit:
        named = _MOTOR_RE.search(text_i)
        if named is not None and int(named.group(1)) != rotor:
            return {**res, "passed": False,
                    "reason": f"a CRITICAL {lat_i:.2f} s after the fault named motor {named.group(1)} "
                              f"({text_i!r}); the fault is on motor {rotor}"}
    lat, text = crit[-1]
    res.update(first_critical_latency_s=crit[0][0], latest_critical_latency_s=lat, latest_critical_text=text)
    m = _TEXT_RE.search(text)
    if m is None:
        return {**res, "passed": False, "reason": f"CRITICAL text names no motor and f: {text!r}"}
    r, f = int(m.group(1)), float(m.group(2))
    res.update(rotor_reported=r, f_reported=f)
    if r != rotor:
        return {**res, "passed": False, "reason": f"named motor {r}, the fault is on motor {rotor}"}
    if abs(f - f_true) > tol_f + 1e-9:
        return {**res, "passed": False, "reason": f"|f - f_true| = {abs(f - f_true):.3f} > {tol_f}"}
    return {**res, "passed": True,
            "reason": f"motor {r} f = {f:.2f} (true {f_true:.2f}) {lat:.2f} s after the fault"}


def statustexts_from(hub: Hub, compid: int = MAV_COMP_ID_ONBOARD_COMPUTER) -> list[tuple[float, int, str]]:
    """(arrival time, severity, text) of every STATUSTEXT the monitor component sent."""
    return [(h.t, int(h.msg.fields.get("severity", MAV_SEVERITY["INFO"])), str(h.msg.fields.get("text", "")))
            for h in hub.messages(lambda h: h.msg.name == "STATUSTEXT" and h.msg.compid == compid)]


def _warm_compiled_code() -> None:
    """Compile (or, with a warm cache, load) the detector's and the simulator's steps here,
    once, before the children start.  On a cold cache (the first run after an install) the
    monitor child would otherwise spend ~16 s of the start-up timeout compiling, beside the
    simulator compiling its own, and the run failed with "no message from the monitor".
    The compiled code is cached, so the children then load it in ~0.1 s; the notice
    "compiling the detector" shows here, where the user sees it."""
    from .jit import warm_up
    from .live import LiveMonitor
    from .monitor import warm
    from .sim.plant import Plant, SimConfig
    from .vehicle import load_vehicle
    vehicle = load_vehicle("quad-x-450")
    # one stage at a time, each said while it compiles: the detector, then the monitor child's
    # own start-up (the framer, decoder and clock of its datagram path: these alone took the
    # child ~13 s on a cold cache), then the simulator
    warm()
    warm_up(lambda: LiveMonitor(_NoLink(), vehicle, values_hz=0, clock=lambda: 0.0),
            "the monitor's datagram path")
    warm_up(lambda: Plant(vehicle, SimConfig(seed=0)).step(1), "the simulated vehicle")


class _NoLink:
    """What a :class:`~mavfdi.live.LiveMonitor` touches of its link while it is built."""

    raw_datagrams = True
    bad = 0

    def send_bytes(self, b) -> None:
        pass


def run_selftest(rotor: int = 3, f_true: float = 0.6, healthy_s: float = 8.0, window_s: float = 1.0,
                 tol_f: float = 0.05, seed: int = 1, startup_timeout_s: float = 12.0,
                 log: Callable[[str], None] | None = None) -> SelftestResult:
    """Run the loopback self-test (see the module docstring); never raises for a failed check."""
    say = log or (lambda s: None)
    t0 = time.monotonic()
    _warm_compiled_code()
    hub = Hub().start()
    sim = mon = None
    base = {"rotor": rotor, "f_true": f_true}
    try:
        sim = Child(simulate_cmd(hub.conn_str, sysid=1, seed=seed), "vehicle")
        # --duration: a safety net, so that a killed selftest cannot leave a monitor running
        mon = Child(monitor_cmd(hub.conn_str, sysid=1, duration_s=startup_timeout_s + healthy_s + 15.0), "monitor")
        say(f"hub on udp 127.0.0.1:{hub.port}; started the simulated vehicle and the monitor")
        # the monitor publishes f-hat once it follows the vehicle
        first = hub.wait_for(lambda h: h.msg.name == "NAMED_VALUE_FLOAT"
                             and h.msg.compid == MAV_COMP_ID_ONBOARD_COMPUTER,
                             startup_timeout_s)
        if first is None:
            why = _startup_problem(hub, sim, mon)
            return SelftestResult(passed=False, reason=why, total_s=time.monotonic() - t0, **base)
        say(f"monitor follows the vehicle; {healthy_s:g} s healthy flight")
        t_end = time.monotonic() + healthy_s
        while (left := t_end - time.monotonic()) > 0:        # progress, every 2 s
            time.sleep(min(2.0, left))
            if t_end - time.monotonic() > 0.5:
                say(f"  healthy flight {healthy_s - (t_end - time.monotonic()):.0f} of {healthy_s:g} s")
        if not (sim.alive() and mon.alive()):
            return SelftestResult(passed=False, reason=_startup_problem(hub, sim, mon),
                                  total_s=time.monotonic() - t0, **base)
        t_fault = hub.inject_failure(1, rotor, f_true)
        say(f"injected MAV_CMD_INJECT_FAILURE: motor {rotor} keeps {f_true:.2f}")
        ack = hub.wait_for(lambda h: h.msg.name == "COMMAND_ACK" and h.msg.sysid == 1
                           and h.msg.fields.get("command") == MAV_CMD_INJECT_FAILURE and h.t >= t_fault, 1.0)
        time.sleep(max(0.0, t_fault + window_s + 0.2 - time.time()))
        verdict = judge(statustexts_from(hub), t_fault, rotor, f_true, window_s, tol_f)
        res = SelftestResult(healthy_s=t_fault - first.t, **base, **verdict)
        if ack is None:
            res.reason += " (no COMMAND_ACK from the vehicle)"
        elif ack.msg.fields.get("result") != MAV_RESULT_ACCEPTED:
            res.passed = False
            res.reason = f"the vehicle refused MAV_CMD_INJECT_FAILURE (result {ack.msg.fields.get('result')})"
        else:
            res.ack_latency_s = ack.t - t_fault
        res.total_s = time.monotonic() - t0
        return res
    finally:
        for c in (mon, sim):
            if c is not None:
                c.close()
        hub.close()


def _startup_problem(hub: Hub, sim: Child | None, mon: Child | None) -> str:
    for c in (sim, mon):
        if c is not None and not c.alive():
            err = c.output()[1].strip().splitlines()
            return f"the {c.name} exited with code {c.proc.returncode}: {err[-1] if err else 'no output'}"
    names = {(h.msg.sysid, h.msg.compid) for h in hub.messages()}
    if not any(c == MAV_COMP_ID_AUTOPILOT1 for _, c in names):
        return "no message from the simulated vehicle reached the hub"
    if not any(c == MAV_COMP_ID_ONBOARD_COMPUTER for _, c in names):
        return "no message from the monitor reached the hub"
    return "the monitor never published f-hat (it does not follow the vehicle)"


__all__ = ["Child", "Heard", "Hub", "SelftestResult", "judge", "monitor_cmd", "run_selftest", "simulate_cmd",
           "statustexts_from"]
