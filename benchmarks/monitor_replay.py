"""Monitor CPU per message: a recorded flight replayed over UDP into the real ``mavfdi monitor``.

    python benchmarks/monitor_replay.py                  # 40 s flight, 400 Hz gyro + 400 Hz servo
    python benchmarks/monitor_replay.py --runs 5 --speed 2

A simulated flight (HIGHRES_IMU and SERVO_OUTPUT_RAW at ``--rate`` Hz each,
armed HEARTBEAT 1 Hz, rotor 2 at f = 0.6 from 25 s) is written as a .tlog.
Each run starts ``mavfdi monitor udpin:127.0.0.1:PORT --json-lines`` as a
separate process, waits until it is idle, reads its CPU time (user + system,
/proc/PID/stat), replays every packet of the tlog to it over UDP on
127.0.0.1 paced by the tlog's timestamps (``--speed`` times real time), reads
its CPU time again and stops it.  The figure is the monitor's CPU over the
replay divided by the packets sent: microseconds of monitor CPU per received
message, start-up excluded.  The medians of ``--runs`` runs are printed.

The same tlog also goes through ``mavfdi analyze``; the first CRITICAL of the
monitor and of the analysis are printed side by side (motor, f, time since
the first gyro sample), as the live/batch agreement check.

In the same runs, interleaved, the same replay goes to two bare Python
receivers measured the same way, as the floor of this machine: one blocking
``recv`` per datagram, and one that drains the socket and sleeps 10 ms (the
monitor's batching, doing nothing with the data).  Their ratio to the
monitor's figure is printed with the load average.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pymavlink import mavutil  # noqa: E402 - outside the package: the benchmark reads the tlog itself

from mavfdi.sim.emitter import EmitterConfig, write_simulated_log  # noqa: E402
from mavfdi.sim.plant import SimConfig  # noqa: E402
from mavfdi.vehicle import load_vehicle  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / TICK          # utime + stime


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_flight(path: Path, rate: float, duration: float) -> list[tuple[float, bytes]]:
    write_simulated_log(path, load_vehicle("quad-x-450"),
                        SimConfig(fault_rotor=2, fault_f=0.6, fault_onset_s=25.0, seed=7),
                        EmitterConfig(rates_hz={"HIGHRES_IMU": rate, "SERVO_OUTPUT_RAW": rate}),
                        duration_s=duration, force=True)
    mlog = mavutil.mavlink_connection(str(path))
    out = []
    while True:
        m = mlog.recv_msg()
        if m is None:
            break
        out.append((m._timestamp, bytes(m.get_msgbuf())))
    return out


def first_critical(alerts: list[dict]) -> dict | None:
    return next((a for a in alerts if a.get("severity") == "CRITICAL"), None)


#: The floors: bare receivers of the same datagrams (argv: port).
BARE = {
    "bare recv (blocking, per datagram)":
        "import socket, sys\n"
        "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', int(sys.argv[1])))\n"
        "while True:\n    s.recv(65535)\n",
    "bare recv (drain, sleep 10 ms)":
        "import socket, sys, time\n"
        "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', int(sys.argv[1])))\n"
        "s.setblocking(False); buf = bytearray(65535)\n"
        "while True:\n    try:\n        while True:\n            s.recv_into(buf)\n"
        "    except BlockingIOError:\n        time.sleep(0.01)\n",
}


def replay(packets, speed: float, env, bare: str | None = None) -> dict:
    port = free_port()
    cmd = ([sys.executable, "-c", BARE[bare], str(port)] if bare else
           [sys.executable, "-m", "mavfdi", "monitor", f"udpin:127.0.0.1:{port}", "--json-lines", "--values-rate", "0"])
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        # idle: start-up done when the CPU time stops growing
        last = -1.0
        for _ in range(200):
            time.sleep(0.25)
            c = cpu_s(proc.pid)
            if c == last:
                break
            last = c
        c0 = cpu_s(proc.pid)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        t_log0 = packets[0][0]
        w0 = time.monotonic()
        for t, buf in packets:
            lag = (t - t_log0) / speed - (time.monotonic() - w0)
            if lag > 0.002:
                time.sleep(lag)
            sock.sendto(buf, ("127.0.0.1", port))
        wall = time.monotonic() - w0
        time.sleep(1.0)
        c1 = cpu_s(proc.pid)
        sock.close()
    finally:
        proc.send_signal(signal.SIGTERM if bare else signal.SIGINT)   # the monitor prints its summary on SIGINT
        out, err = proc.communicate(timeout=30)
    if bare:
        return {"cpu_s": c1 - c0, "wall_s": wall, "alerts": [], "stderr": ""}
    events = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
    alerts = [e for e in events if e.get("type") == "alert"]
    return {"cpu_s": c1 - c0, "wall_s": wall, "alerts": alerts, "stderr": err.strip()[-300:]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=400.0, help="gyro and servo rate, Hz")
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--speed", type=float, default=1.0, help="replay speed (x real time)")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    env = {**os.environ, "PYTHONPATH": str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "flight.tlog"
        packets = make_flight(path, args.rate, args.duration)
        ana = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", str(path), "--json", str(Path(d) / "a.json")],
                             capture_output=True, text=True, env=env)
        res = json.loads((Path(d) / "a.json").read_text()) if ana.returncode == 0 else {"alerts": []}
        a_crit = first_critical(res["alerts"])
        per_msg, crit = [], []
        floors: dict[str, list[float]] = {k: [] for k in BARE}
        load0 = os.getloadavg()
        for i in range(args.runs):
            for b in BARE:
                rb = replay(packets, args.speed, env, bare=b)
                floors[b].append(1e6 * rb["cpu_s"] / len(packets))
                print(f"run {i + 1}: {b}: {floors[b][-1]:.1f} us/datagram", flush=True)
            r = replay(packets, args.speed, env)
            us = 1e6 * r["cpu_s"] / len(packets)
            per_msg.append(us)
            c = first_critical(r["alerts"])
            crit.append(c)
            print(f"run {i + 1}: {len(packets)} packets in {r['wall_s']:.1f} s, monitor CPU {r['cpu_s']:.2f} s "
                  f"= {us:.1f} us/message; first CRITICAL {c and (c['rotor'], c['f'], c['t_s'])}", flush=True)
            if r["stderr"]:
                print("   stderr:", r["stderr"].replace("\n", " | "))
    med = statistics.median(per_msg)
    print(f"\nmonitor CPU per received message at {args.rate:g}/{args.rate:g} Hz "
          f"(median of {args.runs}): {med:.1f} us (runs {', '.join(f'{x:.1f}' for x in per_msg)})")
    for b, v in floors.items():
        f = statistics.median(v)
        print(f"{b}: {f:.1f} us/datagram (median of {args.runs}); monitor / this = {med / f:.2f}")
    print(f"load average (1, 5, 15 min) at the start {tuple(round(x, 2) for x in load0)}, "
          f"at the end {tuple(round(x, 2) for x in os.getloadavg())}")
    print(f"analyze first CRITICAL: {a_crit and (a_crit['rotor'], a_crit['f'], a_crit['t_s'])}")
    print(f"monitor first CRITICAL: {[c and (c['rotor'], c['f'], c['t_s']) for c in crit]}")


if __name__ == "__main__":
    main()
