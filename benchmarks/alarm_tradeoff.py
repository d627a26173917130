"""False alarms against small-loss detection: what each slow-test setting buys and costs.

    python benchmarks/alarm_tradeoff.py --seeds 71-76                 # ~1.5 min a seed on 2 cores
    python benchmarks/alarm_tradeoff.py --seeds 81 --variants shipped,z4.5 --json out.json

Two targets pull against each other on ``bench accuracy --long``:
no false alarm in 10 fault-free hours, and a 10 % loss (f = 0.9) flagged in more than
75 % of flights.  Both are decided by the same two tests: the slow residual test
(``z_slow_threshold``) and its CUSUM (``cusum_h``).  This script puts figures on the
trade, one row per setting, on the very flights ``bench accuracy --long`` flies:

* each flight of a seed's three long sections (quads, hexa/octa, command faults) is
  simulated once, and every variant's :class:`~mavfdi.monitor.Detector` (adaptive
  observer) runs on the same samples;
* scored as bench scores them (:func:`mavfdi.bench.flight_metrics`,
  :func:`mavfdi.bench.command_flight_metrics`): false alarms in the 10 fault-free
  hours of each section and before every onset; detection and exact rotor for
  f <= 0.8 and f = 0.9 (quads, and hexa/octa f <= 0.8); the median delay (quads, all,
  and at 50/25 Hz); detection of the command faults.

The variants change thresholds only (no observer gain), so the 0.7x comparison with the
linear ESO is not what this measures.  Report on seeds that no tuning used.  The shipped
``z_slow_threshold`` = 4.25 was chosen on seeds 71-76 (raised from 4, which
the design seeds 29-34 had chosen) and weighed on 81-92: all of 71-92 are design seeds now.
"""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.bench import (DETECT_F_MAX, _map, command_flight_metrics, flight_metrics,  # noqa: E402
                          make_command_scenarios, make_scenarios, simulate, simulate_command)
from mavfdi.bench_frames import make_frame_scenarios  # noqa: E402
from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.tuning import Tuning  # noqa: E402

from _report import emit  # noqa: E402  (benchmarks/, the script's own folder)
from model_error import parse_seeds  # noqa: E402

#: name -> Tuning overrides.  "shipped" is Tuning() as it is.
VARIANTS = {
    "shipped": {},
    "z4": {"z_slow_threshold": 4.0},          # the setting before 4.25
    "z4.25": {"z_slow_threshold": 4.25},
    "z4.5": {"z_slow_threshold": 4.5},
    "z5": {"z_slow_threshold": 5.0},
    "h3.5": {"cusum_h": 3.5},
    "h4": {"cusum_h": 4.0},
    "z4.5+h4": {"z_slow_threshold": 4.5, "cusum_h": 4.0},
}
SECTIONS = ("quads", "frames", "command")


def _tunings(names):
    return {n: Tuning(**VARIANTS[n]) for n in names}


def run_flight(job, names):
    """One flight, simulated once, scored under each variant: (section, scenario, {variant: metrics})."""
    section, sc = job
    tunings = _tunings(names)
    if section == "command":
        veh, arrays, _ = simulate_command(sc)
        return section, sc, {n: command_flight_metrics(sc, Detector(veh, tn).run_arrays(arrays).history.arrays())
                             for n, tn in tunings.items()}
    veh, arrays = simulate(sc)
    out = {}
    for n, tn in tunings.items():
        m = flight_metrics(sc, Detector(veh, tn).run_arrays(arrays).history.arrays())
        m.pop("f_err", None)           # per-step arrays: not needed here, and large
        out[n] = m
    return section, sc, out


def _base(section, sc):
    return sc.base if section == "command" else sc


def _rate(xs):
    return round(float(np.mean(xs)), 4) if xs else None


def _median(xs):
    return round(float(np.median(xs)), 4) if xs else None


def seed_rows(seed: int, names, jobs: int, progress=None) -> dict:
    flights = ([("quads", s) for s in make_scenarios(seed, long=True)]
               + [("frames", s) for s in make_frame_scenarios(seed, long=True)]
               + [("command", s) for s in make_command_scenarios(seed, long=True)])
    res = _map(partial(run_flight, names=names), flights, jobs, progress)
    rows = {}
    for n in names:
        row = {}
        for sec in SECTIONS:
            sel = [(_base(s_, sc), r[n]) for s_, sc, r in res if s_ == sec]
            healthy = [m for b, m in sel if b.rotor is None]
            faulty = [(b, m) for b, m in sel if b.rotor is not None]
            row[f"{sec}_false_alarms_fault_free"] = sum(m["false_alarms"] for m in healthy)
            row[f"{sec}_false_alarms_before_onset"] = sum(m["false_alarms"] for _, m in faulty)
            row[f"{sec}_fault_free_hours"] = round(sum(m["clean_s"] for m in healthy) / 3600.0, 2)
            row[f"{sec}_alarm_flights"] = [int(b.seed) for b, m in sel if m["false_alarms"]]
            if sec == "command":
                row["command_detection_rate"] = _rate([m["detected"] for _, m in faulty])
                continue
            core = [m for b, m in faulty if b.f <= DETECT_F_MAX]
            row[f"{sec}_detection_rate"] = _rate([m["detected"] for m in core])
            row[f"{sec}_isolation_rate"] = _rate([m["isolated"] for m in core])
            row[f"{sec}_delay_median_s"] = _median([m["delay_s"] for m in core if m["detected"]])
            if sec == "quads":
                row["quads_delay_median_50_25_s"] = _median(
                    [m["delay_s"] for b, m in faulty if b.f <= DETECT_F_MAX and b.gyro_hz == 50.0 and m["detected"]])
                f9 = [m["detected"] for b, m in faulty if b.f == 0.9]
                row["f09_detected"], row["f09_flights"] = int(sum(f9)), len(f9)
        rows[n] = row
    return rows


def summary(per_seed: dict, names) -> dict:
    out = {}
    for n in names:
        rs = [per_seed[s][n] for s in per_seed]
        out[n] = {
            "false_alarms": {sec: sum(r[f"{sec}_false_alarms_fault_free"] for r in rs) for sec in SECTIONS},
            "false_alarms_before_onset": {sec: sum(r[f"{sec}_false_alarms_before_onset"] for r in rs)
                                          for sec in SECTIONS},
            "fault_free_hours": {sec: round(sum(r[f"{sec}_fault_free_hours"] for r in rs), 1) for sec in SECTIONS},
            "seeds_with_no_fault_free_alarm": sum(
                all(r[f"{sec}_false_alarms_fault_free"] == 0 for sec in SECTIONS) for r in rs),
            "f09_detected": sum(r["f09_detected"] for r in rs), "f09_flights": sum(r["f09_flights"] for r in rs),
            "quads_detection_rate_min": min(r["quads_detection_rate"] for r in rs),
            "frames_detection_rate_min": min(r["frames_detection_rate"] for r in rs),
            "quads_isolation_rate_min": min(r["quads_isolation_rate"] for r in rs),
            "command_detection_rate_min": min(r["command_detection_rate"] for r in rs),
            "quads_delay_median_s_max": max(r["quads_delay_median_s"] for r in rs),
            "quads_delay_median_50_25_s_max": max(r["quads_delay_median_50_25_s"] for r in rs),
        }
    return out


def markdown(rep: dict) -> str:
    names = rep["variants"]
    seeds = rep["seeds"]
    out = [f"Seeds {', '.join(map(str, seeds))}: each `bench accuracy --long` flight simulated once, every "
           "setting's detector on the same samples.", "",
           "| setting | changes | false alarms in the fault-free hours: quads, hexa/octa, command "
           "| before onsets | seeds with none | f = 0.9 found | min detection f <= 0.8: quads, hexa/octa, command "
           "| min exact rotor (quads) | worst median delay: quads, at 50/25 Hz (s) |",
           "|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        s = rep["summary"][n]
        fa = s["false_alarms"]
        pre = s["false_alarms_before_onset"]
        ch = ", ".join(f"{k} {v:g}" for k, v in VARIANTS[n].items()) or "-"
        out.append(f"| {n} | {ch} | {fa['quads']}, {fa['frames']}, {fa['command']} "
                   f"| {pre['quads']}, {pre['frames']}, {pre['command']} "
                   f"| {s['seeds_with_no_fault_free_alarm']} of {len(seeds)} "
                   f"| {s['f09_detected']} of {s['f09_flights']} ({100.0 * s['f09_detected'] / s['f09_flights']:.1f} %) "
                   f"| {100 * s['quads_detection_rate_min']:.1f}, {100 * s['frames_detection_rate_min']:.1f}, "
                   f"{100 * s['command_detection_rate_min']:.1f} % | {100 * s['quads_isolation_rate_min']:.1f} % "
                   f"| {s['quads_delay_median_s_max']:.3f}, {s['quads_delay_median_50_25_s_max']:.3f} |")
    hours = rep["summary"][names[0]]["fault_free_hours"]
    out += ["", f"Fault-free hours per section: quads {hours['quads']:g}, hexa/octa {hours['frames']:g}, "
            f"command {hours['command']:g}.", "", "Per seed (false alarms in the fault-free hours: quads, hexa/octa, "
            "command; f = 0.9 found):", "", "| seed | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for seed in seeds:
        cells = []
        for n in names:
            r = rep["per_seed"][str(seed)][n]
            cells.append(f"{r['quads_false_alarms_fault_free']}, {r['frames_false_alarms_fault_free']}, "
                         f"{r['command_false_alarms_fault_free']}; {r['f09_detected']}/{r['f09_flights']}")
        out.append(f"| {seed} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="71-76", help="bench seeds, e.g. 71-76 or 81,83 (default 71-76)")
    ap.add_argument("--variants", default=",".join(VARIANTS),
                    help=f"comma-separated, from: {', '.join(VARIANTS)} (default all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path)
    a = ap.parse_args()
    seeds = parse_seeds(a.seeds)
    names = [v.strip() for v in a.variants.split(",") if v.strip()]
    bad = [v for v in names if v not in VARIANTS]
    if bad or not names:
        raise SystemExit(f"alarm_tradeoff: unknown variant {', '.join(bad) or '(none)'}; "
                         f"choose from {', '.join(VARIANTS)}")
    if "shipped" in names:
        names.remove("shipped")
    names.insert(0, "shipped")
    t0 = time.monotonic()
    per_seed = {}
    for i, seed in enumerate(seeds):
        per_seed[str(seed)] = seed_rows(seed, names, a.jobs)
        print(f"seed {seed} ({i + 1}/{len(seeds)}), {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    rep = {"seeds": seeds, "variants": names, "changes": {n: VARIANTS[n] for n in names},
           "per_seed": per_seed, "summary": summary(per_seed, names), "wall_s": round(time.monotonic() - t0, 1)}
    emit(rep, markdown(rep), a.json, a.markdown)


if __name__ == "__main__":
    main()
