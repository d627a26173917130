"""Live load benchmark: rates, flood, latency on UDP loopback.

    python benchmarks/live_load.py                 # 10 s, flood on
    python benchmarks/live_load.py --duration 20 --flood-hz 10000

One sender thread plays, in real time, on 127.0.0.1 only:

* vehicle sysid 1: HIGHRES_IMU 400 Hz + SERVO_OUTPUT_RAW 400 Hz (simulated
  hover, motor 2 at 50 % from ``--onset`` s), armed HEARTBEAT 1 Hz;
* vehicles sysid 2..5: HIGHRES_IMU 50 Hz + SERVO_OUTPUT_RAW 50 Hz each;
* with ``--flood-hz``: that many unrelated messages per second (SYS_STATUS
  from a GCS, sysid 250) plus ``--malformed-hz`` datagrams of random bytes,
  on the same port.

The monitor (:class:`mavfdi.live.LiveMonitor` on ``udpin:127.0.0.1:PORT``)
runs in the main thread.  Figures: messages sent / heard, detector steps per
vehicle against gyro samples sent (rates held), and the latency from the
wall time the fault-onset sample was sent to the first CRITICAL STATUSTEXT
naming motor 2 received back by the sender.  All loops are bounded by
``--duration``.  Also printed: the kernel's count of datagrams dropped on
the monitor's socket (``/proc/net/udp``, receive buffer full), its SO_RCVBUF,
and the corrupt packets the link counted.  The 10-minute memory soak is
``benchmarks/soak.py``.

The sender is a thread of this process, so it shares the interpreter (GIL)
and the CPU with the monitor: figures on a loaded machine are a lower bound.
"""

from __future__ import annotations

import argparse
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.live import LiveMonitor  # noqa: E402
from mavfdi.mavlink import MavEncoder, open_link, parse_packets  # noqa: E402
from mavfdi.sim.plant import SimConfig, simulate_flight  # noqa: E402
from mavfdi.vehicle import load_vehicle  # noqa: E402
from tests.support import fuzz  # noqa: E402
from tests.support.net import free_udp_port  # noqa: E402



def udp_socket_stats(port: int) -> dict | None:
    """rx_queue (bytes) and drops of the IPv4 UDP socket bound to ``port`` (Linux /proc/net/udp)."""
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return None
    for line in lines:
        f = line.split()
        if f[1].endswith(f":{port:04X}"):
            return {"rx_queue": int(f[4].split(":")[1], 16), "drops": int(f[-1])}
    return None


def _schedule(veh, duration_s: float, onset_s: float, main_hz: float, other_hz: float, n_other: int):
    """Sorted (t_s, sysid, packet) of the whole run, pre-encoded; and the onset index."""
    out = []
    for sysid in range(1, 2 + n_other):
        hz = main_hz if sysid == 1 else other_hz
        cfg = SimConfig(seed=sysid, fault_rotor=2 if sysid == 1 else None, fault_f=0.5, fault_onset_s=onset_s)
        sim = simulate_flight(veh, cfg, duration_s, hz, hz)
        enc = MavEncoder(sysid, 1)
        for r in fuzz.sim_records(sim).records:
            out.append((r.t_s, sysid, enc.encode(r.name, **r.fields)))
    out.sort(key=lambda x: (x[0], x[1]))
    return out


def run_load(duration_s: float = 10.0, onset_s: float = 6.0, main_hz: float = 400.0, other_hz: float = 50.0,
             n_other: int = 4, flood_hz: float = 10_000.0, malformed_hz: float = 100.0, seed: int = 0) -> dict:
    veh = load_vehicle(None)
    sched = _schedule(veh, duration_s, onset_s, main_hz, other_hz, n_other)
    n_gyro_main = sum(1 for t, s, p in sched if s == 1 and p[7] == 105)
    port = free_udp_port()
    link = open_link(f"udpin:127.0.0.1:{port}")
    mon = LiveMonitor(link, veh, values_hz=5.0)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.settimeout(0.0)
    dest = ("127.0.0.1", port)
    gcs = MavEncoder(250, 190)
    flood_pkt = gcs.encode("SYS_STATUS", onboard_control_sensors_present=0, onboard_control_sensors_enabled=0,
                           onboard_control_sensors_health=0, load=0, voltage_battery=12000, current_battery=0,
                           battery_remaining=50, drop_rate_comm=0, errors_comm=0, errors_count1=0,
                           errors_count2=0, errors_count3=0, errors_count4=0)
    rng = np.random.default_rng(seed)
    junk = [rng.bytes(int(rng.integers(1, 300))) for _ in range(64)]
    stats = {"sent": 0, "flood": 0, "malformed": 0, "late_s_max": 0.0, "t_onset_wall": None,
             "statustext": [], "crit_wall": None}
    done = threading.Event()

    def sender():
        t0 = time.perf_counter()
        wall0 = time.time()
        i = 0
        n_flood = n_bad = 0
        while not done.is_set():
            now = time.perf_counter() - t0
            if now > duration_s + 0.5:
                break
            while i < len(sched) and sched[i][0] <= now:
                t_s, sysid, pkt = sched[i]
                tx.sendto(pkt, dest)
                stats["late_s_max"] = max(stats["late_s_max"], now - t_s)
                if sysid == 1 and stats["t_onset_wall"] is None and t_s >= onset_s:
                    stats["t_onset_wall"] = wall0 + now
                i += 1
            while flood_hz and n_flood < now * flood_hz:
                tx.sendto(flood_pkt, dest)
                n_flood += 1
            while malformed_hz and n_bad < now * malformed_hz:
                tx.sendto(junk[n_bad % len(junk)], dest)
                n_bad += 1
            try:  # what the monitor sent back
                while True:
                    data, _ = tx.recvfrom(65536)
                    for m in parse_packets(data):
                        if m.name == "STATUSTEXT":
                            stats["statustext"].append((time.time(), m.fields.get("severity"), m.fields.get("text")))
                            if (stats["crit_wall"] is None and m.fields.get("severity", 9) <= 2
                                    and "motor 2" in str(m.fields.get("text"))):
                                stats["crit_wall"] = time.time()
            except (BlockingIOError, socket.timeout):
                pass
            time.sleep(0.0005)
        stats["sent"] = i
        stats["flood"] = n_flood
        stats["malformed"] = n_bad

    th = threading.Thread(target=sender, daemon=True)
    cpu0 = time.process_time()
    th.start()
    summary = mon.run(duration_s + 1.0)
    done.set()
    th.join(5.0)
    cpu = time.process_time() - cpu0
    kstats = udp_socket_stats(port)
    rcvbuf = link._conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    link.close()
    tx.close()
    steps = {v["sysid"]: v["gyro_samples"] for v in summary["vehicles"]}
    lat = None
    if stats["crit_wall"] is not None and stats["t_onset_wall"] is not None:
        lat = stats["crit_wall"] - stats["t_onset_wall"]
    return {"duration_s": duration_s, "gyro_sent_main": n_gyro_main, "steps": steps,
            "vehicles": sorted(steps), "sent": stats["sent"], "flood": stats["flood"],
            "malformed": stats["malformed"], "sender_late_s_max": stats["late_s_max"],
            "latency_s": lat, "statustext": stats["statustext"], "heard": summary["heard"],
            "ignored": summary["ignored"], "sent_by_monitor": summary["sent"],
            "bad_packets": summary.get("bad_packets"), "cpu_s": cpu, "rcvbuf": rcvbuf,
            "kernel_drops": None if kstats is None else kstats["drops"],
            "other_gyro_sent": sum(1 for t, s, p in sched if s != 1 and p[7] == 105) // max(1, n_other)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--onset", type=float, default=6.0)
    ap.add_argument("--flood-hz", type=float, default=10_000.0)
    ap.add_argument("--malformed-hz", type=float, default=100.0)
    a = ap.parse_args(argv)
    r = run_load(a.duration, a.onset, flood_hz=a.flood_hz, malformed_hz=a.malformed_hz)
    print(f"live load: {r['duration_s']:.0f} s on 127.0.0.1, vehicle 1 at 400/400 Hz + 4 vehicles at 50/50 Hz, "
          f"flood {a.flood_hz:.0f} msg/s + {a.malformed_hz:.0f} malformed datagrams/s")
    print(f"  sent: {r['sent']} vehicle packets, {r['flood']} flood, {r['malformed']} malformed; "
          f"sender max lateness {1000 * r['sender_late_s_max']:.1f} ms")
    print(f"  vehicles followed: {r['vehicles']}")
    print(f"  detector steps: vehicle 1 {r['steps'].get(1, 0)} of {r['gyro_sent_main']} gyro samples sent "
          f"({100 * r['steps'].get(1, 0) / max(1, r['gyro_sent_main']):.1f} %); others "
          + ", ".join(f"{s}: {n}/{r['other_gyro_sent']}" for s, n in sorted(r['steps'].items()) if s != 1))
    print(f"  monitor CPU {r['cpu_s']:.1f} s over {r['duration_s'] + 1:.0f} s wall (sender thread included); "
          f"sent {r['sent_by_monitor']}")
    total = r["sent"] + r["flood"] + r["malformed"]
    print(f"  heard {sum(r['heard'].values())} good messages of {r['sent'] + r['flood']} good sent; "
          f"corrupt/garbage packets counted {r['bad_packets']}; kernel drops "
          f"{r['kernel_drops']} of {total} datagrams (SO_RCVBUF {r['rcvbuf']} B)")
    lat = r["latency_s"]
    print("  latency fault onset -> CRITICAL STATUSTEXT motor 2: "
          + ("not received" if lat is None else f"{1000 * lat:.0f} ms"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
