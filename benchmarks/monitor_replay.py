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

Two monitors are measured in the same runs, interleaved: the shipped one, which
waits BATCH_SETTLED_S (50 ms) between batches while its detector is settled
and BATCH_S (10 ms) once a decision is near, and the same code with 10 ms
throughout.  For each, the first CRITICAL's latency is printed too: the wall
time from sending the packet of the sample that analyze raised its first
CRITICAL on to the monitor's alert event.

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


def make_flight(path: Path, rate: float, duration: float) -> tuple[list[tuple[float, bytes]], float]:
    """The flight's packets (tlog time, bytes) and the tlog time of its first gyro sample
    (the detector's t_s counts from it)."""
    write_simulated_log(path, load_vehicle("quad-x-450"),
                        SimConfig(fault_rotor=2, fault_f=0.6, fault_onset_s=25.0, seed=7),
                        EmitterConfig(rates_hz={"HIGHRES_IMU": rate, "SERVO_OUTPUT_RAW": rate}),
                        duration_s=duration, force=True)
    mlog = mavutil.mavlink_connection(str(path))
    out = []
    t_gyro0 = None
    while True:
        m = mlog.recv_msg()
        if m is None:
            break
        if t_gyro0 is None and m.get_type() == "HIGHRES_IMU":
            t_gyro0 = m._timestamp
        out.append((m._timestamp, bytes(m.get_msgbuf())))
    return out, t_gyro0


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


#: The monitor as shipped, and with its settled wait set to BATCH_S (every 10 ms throughout,
#: as before the settled wait existed): the A/B of the wake-up saving and its latency.
MONITORS = {
    "monitor": "",
    "monitor, 10 ms batches throughout": "import mavfdi.live as L; L.BATCH_SETTLED_S = L.BATCH_S; ",
}


def replay(packets, speed: float, env, bare: str | None = None, monitor: str = "monitor") -> dict:
    port = free_port()
    args = ["monitor", f"udpin:127.0.0.1:{port}", "--json-lines", "--values-rate", "0"]
    cmd = ([sys.executable, "-c", BARE[bare], str(port)] if bare else
           [sys.executable, "-c", MONITORS[monitor] + f"from mavfdi.cli import main; main({args!r})"])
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
        sent = []                                      # wall time (time.time, as the monitor's t_wall)
        w0 = time.monotonic()
        for t, buf in packets:
            lag = (t - t_log0) / speed - (time.monotonic() - w0)
            if lag > 0.002:
                time.sleep(lag)
            sock.sendto(buf, ("127.0.0.1", port))
            sent.append(time.time())
        wall = time.monotonic() - w0
        time.sleep(1.0)
        c1 = cpu_s(proc.pid)
        sock.close()
    finally:
        # the monitor stops and prints its summary on SIGTERM (SIGINT may be ignored: a
        # benchmark started in the background passes that on to its children)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)
    if bare:
        return {"cpu_s": c1 - c0, "wall_s": wall, "alerts": [], "stderr": ""}
    events = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
    alerts = [e for e in events if e.get("type") == "alert"]
    return {"cpu_s": c1 - c0, "wall_s": wall, "alerts": alerts, "stderr": err.strip()[-300:], "sent": sent}


def latency_s(alert: dict | None, sent: list[float], t_log0: float, t_sample: float | None) -> float | None:
    """Wall time from sending the packet of ``t_sample`` (tlog time: the sample analyze
    raised its first CRITICAL on) to the monitor's alert event (t_wall, to the ms), on the
    replay's own pace (the packet of tlog time t goes out t - t_log0 after the first).  Not
    from the alert's t_s: the monitor's time origin is the arrival of the vehicle's first
    record, which moves by a batch between runs."""
    if alert is None or t_sample is None:
        return None
    return alert["t_wall"] - sent[0] - (t_sample - t_log0)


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
        packets, t_gyro0 = make_flight(path, args.rate, args.duration)
        ana = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", str(path), "--json", str(Path(d) / "a.json")],
                             capture_output=True, text=True, env=env)
        res = json.loads((Path(d) / "a.json").read_text()) if ana.returncode == 0 else {"alerts": []}
        a_crit = first_critical(res["alerts"])
        t_sample = None if a_crit is None else t_gyro0 + a_crit["t_s"]
        per_msg: dict[str, list[float]] = {k: [] for k in MONITORS}
        lat: dict[str, list[float]] = {k: [] for k in MONITORS}
        crit: dict[str, list] = {k: [] for k in MONITORS}
        floors: dict[str, list[float]] = {k: [] for k in BARE}
        load0 = os.getloadavg()
        for i in range(args.runs):
            for b in BARE:
                rb = replay(packets, args.speed, env, bare=b)
                floors[b].append(1e6 * rb["cpu_s"] / len(packets))
                print(f"run {i + 1}: {b}: {floors[b][-1]:.1f} us/datagram", flush=True)
            for mon in MONITORS:
                r = replay(packets, args.speed, env, monitor=mon)
                us = 1e6 * r["cpu_s"] / len(packets)
                per_msg[mon].append(us)
                c = first_critical(r["alerts"])
                crit[mon].append(c)
                la = latency_s(c, r["sent"], packets[0][0], t_sample)
                if la is not None:
                    lat[mon].append(la)
                print(f"run {i + 1}: {mon}: {len(packets)} packets in {r['wall_s']:.1f} s, CPU {r['cpu_s']:.2f} s "
                      f"= {us:.1f} us/message; first CRITICAL {c and (c['rotor'], c['f'], c['t_s'])}, "
                      f"{'-' if la is None else f'{1e3 * la:.0f} ms'} after analyze's sample was sent", flush=True)
                if r["stderr"]:
                    print("   stderr:", r["stderr"].replace("\n", " | "))
    print()
    for mon in MONITORS:
        m = statistics.median(per_msg[mon])
        la = f"{1e3 * statistics.median(lat[mon]):.0f} ms (max {1e3 * max(lat[mon]):.0f})" if lat[mon] else "-"
        print(f"{mon}: CPU per received message at {args.rate:g}/{args.rate:g} Hz (median of {args.runs}): "
              f"{m:.1f} us (runs {', '.join(f'{x:.1f}' for x in per_msg[mon])}); first CRITICAL latency {la}")
    med = statistics.median(per_msg["monitor"])
    print(f"monitor / monitor with 10 ms batches throughout = "
          f"{med / statistics.median(per_msg['monitor, 10 ms batches throughout']):.2f}")
    for b, v in floors.items():
        f = statistics.median(v)
        print(f"{b}: {f:.1f} us/datagram (median of {args.runs}); monitor / this = {med / f:.2f}")
    print(f"load average (1, 5, 15 min) at the start {tuple(round(x, 2) for x in load0)}, "
          f"at the end {tuple(round(x, 2) for x in os.getloadavg())}")
    print(f"analyze first CRITICAL: {a_crit and (a_crit['rotor'], a_crit['f'], a_crit['t_s'])}")
    for mon in MONITORS:
        print(f"{mon} first CRITICAL: {[c and (c['rotor'], c['f'], c['t_s']) for c in crit[mon]]}")


if __name__ == "__main__":
    main()
