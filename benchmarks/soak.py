"""Memory soak: a healthy simulated vehicle against a LiveMonitor for 10 minutes.

    python benchmarks/soak.py                      # 600 s, samples every 30 s
    python benchmarks/soak.py --duration 60 --sample-every 10 --no-tracemalloc

The vehicle is ``python -m mavfdi simulate --connect udpout:127.0.0.1:PORT``
in a child process (HIGHRES_IMU and SERVO_OUTPUT_RAW at ``--gyro-hz`` /
``--servo-hz``, healthy hover), so the RSS measured is the monitor's alone.
The monitor (:class:`mavfdi.live.LiveMonitor` on ``udpin:127.0.0.1:PORT``)
runs in this process.  Every ``--sample-every`` s it records VmRSS (from
/proc/self/status) and, with tracemalloc on, the Python heap traced and the
top growth by line against the snapshot taken after warm-up.

Prints RSS at start / after warm-up / end, the slope after warm-up (least
squares, kB/min), detector steps, alerts (must be 0: healthy flight).  Exit
code 1 if an alert was raised or no steps were processed.  Loopback only; all
loops are bounded by ``--duration``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.live import LiveMonitor  # noqa: E402
from mavfdi.mavlink import open_link  # noqa: E402
from mavfdi.vehicle import load_vehicle  # noqa: E402
from tests.support.net import free_udp_port  # noqa: E402


def rss_kb(pid: int | str = "self") -> int:
    """VmRSS of a process, kB (Linux /proc)."""
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    raise RuntimeError("no VmRSS in /proc status")



def slope_kb_per_min(samples: list[dict]) -> float | None:
    """Least-squares slope of RSS (kB) against time (min)."""
    if len(samples) < 2:
        return None
    ts = [s["t_s"] / 60.0 for s in samples]
    ys = [s["rss_kb"] for s in samples]
    mt, my = sum(ts) / len(ts), sum(ys) / len(ys)
    den = sum((t - mt) ** 2 for t in ts)
    if den == 0:
        return None
    return sum((t - mt) * (y - my) for t, y in zip(ts, ys)) / den


def soak(duration_s: float = 600.0, sample_s: float = 30.0, warmup_s: float | None = None,
         gyro_hz: float = 400.0, servo_hz: float = 400.0, use_tracemalloc: bool = True,
         log=print) -> dict:
    """Run the soak; returns the figures (see the module docstring)."""
    warmup_s = sample_s if warmup_s is None else warmup_s
    veh = load_vehicle(None)
    port = free_udp_port()
    rss_start = rss_kb()
    link = open_link(f"udpin:127.0.0.1:{port}")
    mon = LiveMonitor(link, veh, values_hz=5.0)
    cmd = [sys.executable, "-m", "mavfdi", "simulate", "--connect", f"udpout:127.0.0.1:{port}",
           "--duration", f"{duration_s + 20:g}", "--rate", f"HIGHRES_IMU={gyro_hz:g}",
           "--rate", f"SERVO_OUTPUT_RAW={servo_hz:g}"]
    sim = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if use_tracemalloc:
        tracemalloc.start(1)
    samples: list[dict] = []
    state = {"t0": time.monotonic(), "next": time.monotonic() + sample_s, "base": None, "top": []}

    def sample(m: LiveMonitor) -> None:
        now = time.monotonic()
        if now < state["next"]:
            return
        state["next"] += sample_s
        t = now - state["t0"]
        steps = sum(fv.detector.counters.gyro for fv in m.vehicles.values())
        s = {"t_s": round(t, 1), "rss_kb": rss_kb(), "steps": steps}
        if use_tracemalloc:
            snap = tracemalloc.take_snapshot().filter_traces(
                (tracemalloc.Filter(False, tracemalloc.__file__), tracemalloc.Filter(False, "<unknown>")))
            s["traced_kb"] = round(tracemalloc.get_traced_memory()[0] / 1024, 1)
            if state["base"] is None and t >= warmup_s - 1e-6:
                state["base"] = snap
            elif state["base"] is not None:
                top = snap.compare_to(state["base"], "lineno")[:3]
                state["top"] = [f"{st.traceback[0].filename.rsplit('/', 1)[-1]}:{st.traceback[0].lineno} "
                                f"{st.size_diff / 1024:+.1f} kB ({st.count_diff:+d} blocks)" for st in top]
                s["top_growth"] = state["top"]
        samples.append(s)
        log(f"  t={t:6.1f} s  RSS {s['rss_kb']} kB  steps {steps}"
            + (f"  traced {s['traced_kb']} kB" if use_tracemalloc else "")
            + (f"  top growth: {'; '.join(state['top'])}" if s.get("top_growth") else ""))

    try:
        summary = mon.run(duration_s, on_poll=sample)
    finally:
        link.close()
        if sim.poll() is None:
            sim.terminate()
        try:
            sim_out = sim.communicate(timeout=10)[0]
        except subprocess.TimeoutExpired:
            sim.kill()
            sim_out = sim.communicate()[0]
        if use_tracemalloc:
            tracemalloc.stop()
    rss_end = rss_kb()
    warm = [s for s in samples if s["t_s"] >= warmup_s - 1e-6]
    steps = {v["sysid"]: v["gyro_samples"] for v in summary["vehicles"]}
    return {
        "duration_s": duration_s, "gyro_hz": gyro_hz, "servo_hz": servo_hz, "tracemalloc": use_tracemalloc,
        "rss_start_kb": rss_start, "rss_warm_kb": warm[0]["rss_kb"] if warm else None, "rss_end_kb": rss_end,
        "rss_max_kb": max([s["rss_kb"] for s in samples] + [rss_end]),
        "slope_kb_per_min": slope_kb_per_min(warm), "samples": samples,
        "steps": steps, "statuses": {v["sysid"]: v.get("status") for v in summary["vehicles"]},
        "alerts": summary["alerts"], "heard": summary["heard"], "sent_by_monitor": summary["sent"],
        "bad_packets": summary.get("bad_packets"),
        "sim_statustext": [ln for ln in (sim_out or "").splitlines() if "STATUSTEXT" in ln or "motor" in ln],
        "top_growth": state["top"],
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--sample-every", type=float, default=30.0)
    ap.add_argument("--gyro-hz", type=float, default=400.0)
    ap.add_argument("--servo-hz", type=float, default=400.0)
    ap.add_argument("--no-tracemalloc", action="store_true")
    ap.add_argument("--json", type=Path, help="also write the figures here")
    a = ap.parse_args(argv)
    print(f"soak: {a.duration:.0f} s on 127.0.0.1, healthy simulated vehicle (child process) at "
          f"HIGHRES_IMU {a.gyro_hz:g} Hz + SERVO_OUTPUT_RAW {a.servo_hz:g} Hz, LiveMonitor in pid {os.getpid()}"
          f", tracemalloc {'off' if a.no_tracemalloc else 'on'}", flush=True)
    r = soak(a.duration, a.sample_every, gyro_hz=a.gyro_hz, servo_hz=a.servo_hz,
             use_tracemalloc=not a.no_tracemalloc, log=lambda s: print(s, flush=True))
    sl = r["slope_kb_per_min"]
    print(f"  RSS start {r['rss_start_kb']} kB, after warm-up ({a.sample_every:g} s) {r['rss_warm_kb']} kB, "
          f"end {r['rss_end_kb']} kB, max {r['rss_max_kb']} kB")
    print("  RSS slope after warm-up: " + ("n/a" if sl is None else f"{sl:+.1f} kB/min"))
    print(f"  detector steps: {r['steps']} (gyro samples expected ~{a.gyro_hz * a.duration:.0f})")
    print(f"  status: {r['statuses']}; alerts: {len(r['alerts'])}; monitor sent {r['sent_by_monitor']}; "
          f"bad packets {r['bad_packets']}")
    if r["top_growth"]:
        print("  tracemalloc top growth since warm-up: " + "; ".join(r["top_growth"]))
    if a.json:
        a.json.write_text(json.dumps(r, indent=1) + "\n")
    return 0 if (not r["alerts"] and sum(r["steps"].values()) > 0) else 1


if __name__ == "__main__":
    raise SystemExit(main())
