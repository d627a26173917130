"""Choose the adaptive observer's default on the design (tuning) flights only (issue 14).

    python benchmarks/candidates.py                 # 144 faulty design flights + 1 h fault-free
    python benchmarks/candidates.py --healthy 300   # ... + 10 h fault-free (false alarms)

Each candidate is a set of :class:`mavfdi.tuning.Tuning` changes for the adaptive observer.
Every design flight (:func:`mavfdi.bench.design_scenarios`, seeds from 1.6e9 and 2e9, never
part of an evaluation) is simulated once and run through every candidate and through the
linear ESO over its bandwidth omega_o, at both residual filters (0.01 and 0.05 s, the ESO's
best of the two at each noise).  For each candidate the table gives the issue's bars and
the ratio of its median delay to the linear ESO's at the same healthy f-hat noise, read
off the ESO's curve.  Writes ``benchmarks/results/candidates-design.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
from functools import partial
from pathlib import Path

import numpy as np

from mavfdi import bench
from mavfdi.tuning import Tuning

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"

#: The study's switching tuning (branch tuning-adapt): lambda so small that l's floor is in
#: eq (14)'s 8 delta^4/lambda term.
SWITCHING = {"delta": 0.01, "lam": 6.0e-9, "eta_bar_nm": 0.23, "eta_max": 3.584e-5, "eta_decay_per_s": 0.1,
             "residual_tau_s": 0.01}
#: mavfdi's default before issue 14: l = lambda/2 = 500, a rad/s dead zone, gains only grow.
CURRENT = {"delta": 0.01, "lam": 1000.0, "eta_bar_nm": 0.0, "eta_bar_sigmas": 4.0, "eta_max": 2000.0,
           "eta_decay_per_s": 0.0, "residual_tau_s": 0.05}


def floor_candidate(l0: float, base: dict = SWITCHING, **extra) -> dict:
    """``base`` with l's floor at ``l0`` rad/s^3 (lambda from eq 14's small root, the cap kept)."""
    tn = Tuning().with_(**base)
    return {**base, **bench.adaptive_with_floor(l0, tn), **extra}


def candidates() -> dict:
    c = {"current (lam 1000)": CURRENT, "switching (study, l0 13.3)": SWITCHING}
    for l0 in (9.0, 20.0, 30.0, 50.0, 100.0, 200.0, 300.0):
        c[f"floor {l0:g}"] = floor_candidate(l0)
    c["floor 200, res 0.05"] = floor_candidate(200.0, residual_tau_s=0.05)
    c["switching, dz 0.18 N m"] = {**SWITCHING, "eta_bar_nm": 0.18}
    c["switching, dz 0.30 N m"] = {**SWITCHING, "eta_bar_nm": 0.30}
    c["switching, decay 0.03/s"] = {**SWITCHING, "eta_decay_per_s": 0.03}
    for dz in (0.26, 0.28):
        c[f"switching, dz {dz:g} N m"] = {**SWITCHING, "eta_bar_nm": dz}
    c["floor 16, dz 0.27 N m"] = floor_candidate(16.0, eta_bar_nm=0.27)
    c["floor 20, dz 0.30 N m"] = floor_candidate(20.0, eta_bar_nm=0.30)
    return c


#: Seeds of the additional faulty design flights (``--more-faulty``).
MORE_FAULTY_SEED = 2_100_000_000

LINEAR_POINTS = (2.5, 4.0, 6.0, 9.0, 13.0, 20.0, 30.0, 50.0, 90.0, 200.0, 400.0, 800.0, 3000.0)


def configs(cands: dict) -> list[tuple]:
    out = [(name, "adaptive-stw", {}, ch) for name, ch in cands.items()]
    for res in (0.01, 0.05):
        for wo in LINEAR_POINTS:
            out.append((f"linear-eso:{wo:g}:{res:g}", "linear-eso", {"linear_omega_o": wo}, {"residual_tau_s": res}))
    return out


def bars(p: dict) -> dict:
    return {"detection >= 99 %": p["detection_rate"] is not None and p["detection_rate"] >= 0.99,
            "exact rotor >= 98 %": p["isolation_rate"] is not None and p["isolation_rate"] >= 0.98,
            "p95 <= 0.03": p["f_err_p95"] is not None and p["f_err_p95"] <= 0.03,
            "50/25 Hz median <= 0.15 s": p["delay_median_50_25_s"] is not None and p["delay_median_50_25_s"] <= 0.15,
            "f=0.9 detected > 75 %": p["detection_rate_f09"] is not None and p["detection_rate_f09"] > 0.75,
            "0 false alarms": p["false_alarms"] == 0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--healthy", type=int, default=30, help="fault-free 120 s design flights (300 = 10 h)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--only", nargs="*", help="candidate names to run (default: all)")
    ap.add_argument("--tag", default="design")
    ap.add_argument("--more-faulty", action="store_true",
                    help="also 144 more faulty flights crossed the same way, seeds from 2.1e9 (disjoint from "
                         "every evaluation seed below 90)")
    a = ap.parse_args()
    cands = candidates()
    if a.only:
        cands = {k: v for k, v in cands.items() if k in a.only}
    scs = bench.design_scenarios(a.healthy)
    if a.more_faulty:
        extra = [s for s in bench.design_scenarios(0)]
        scs += [bench._draw(len(scs) + i, MORE_FAULTY_SEED + i, s.frame, s.rotor, s.f, (s.gyro_hz, s.servo_hz), None, None)
                for i, s in enumerate(extra)]
    cfg = configs(cands)
    pairs = bench._map(partial(bench.run_configs, configs=cfg), scs, a.jobs,
                       lambda i, n: print(f"  {i}/{n}", flush=True) if i % 50 == 0 or i == n else None)
    lin = {}
    for res in (0.01, 0.05):
        lin[res] = [bench.curve_point(pairs, f"linear-eso:{wo:g}:{res:g}") | {"omega_o": wo} for wo in LINEAR_POINTS]
    rows = {}
    for name in cands:
        p = bench.curve_point(pairs, name)
        n = p["healthy_f_noise"]
        eso = [bench._interp_on_curve(lin[r], "healthy_f_noise", "delay_median_s", n) for r in lin]
        eso = [x for x in eso if x is not None]
        best = min(eso) if eso else None
        p["linear_delay_at_equal_noise_s"] = best
        p["delay_ratio_at_equal_noise"] = p["delay_median_s"] / best if best else None
        p["bars"] = bars(p)
        p["all_bars"] = all(p["bars"].values())
        p["changes"] = cands[name]
        rows[name] = p
    doc = {"candidates": rows, "linear_eso": {str(k): v for k, v in lin.items()},
           "flights": len(scs), "fault_free_hours": sum(s.duration_s for s in scs if s.rotor is None) / 3600,
           "set": "design (seeds from 1.6e9 and 2e9)"}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"candidates-{a.tag}.json").write_text(json.dumps(doc, indent=1, default=float))
    f = bench._fmt
    lines = [f"### Candidates for the adaptive default (design flights: {len(scs)}, "
             f"{doc['fault_free_hours']:.1f} h fault-free)", "",
             "| candidate | healthy f̂ noise | median delay (s) | ESO delay at equal noise (s) | ratio | 50/25 Hz (s) "
             "| detection | exact rotor | p95 abs(f̂ − f) | f = 0.9 detected | false alarms | l > 2 × floor (flights / time) "
             "| l peak / floor after onset | all bars |", "|---" * 14 + "|"]
    for name, p in rows.items():
        lines.append(f"| {name} | {f(p['healthy_f_noise'], 4)} | {f(p['delay_median_s'])} "
                     f"| {f(p['linear_delay_at_equal_noise_s'])} | {f(p['delay_ratio_at_equal_noise'], 2)} "
                     f"| {f(p['delay_median_50_25_s'])} | {f(p['detection_rate'], pct=True)} "
                     f"| {f(p['isolation_rate'], pct=True)} | {f(p['f_err_p95'])} | {f(p['detection_rate_f09'], pct=True)} "
                     f"| {p['false_alarms']} | {f(p['gain_raised_fraction'], pct=True)} / {f(p['gain_raised_time'], pct=True)} "
                     f"| {f(p['l_rise_median'], 1)} | {'yes' if p['all_bars'] else 'no: ' + ', '.join(k for k, v in p['bars'].items() if not v)} |")
    lines += ["", "Linear ESO on the same flights (healthy f̂ noise / median delay s):", "",
              "| ω_o (rad/s) | residual 0.01 s | residual 0.05 s |", "|---|---|---|"]
    for i, wo in enumerate(LINEAR_POINTS):
        a1, a5 = lin[0.01][i], lin[0.05][i]
        lines.append(f"| {wo:g} | {f(a1['healthy_f_noise'], 4)} / {f(a1['delay_median_s'])} "
                     f"| {f(a5['healthy_f_noise'], 4)} / {f(a5['delay_median_s'])} |")
    md = "\n".join(lines) + "\n"
    (RESULTS / f"candidates-{a.tag}.md").write_text(md)
    print(md)


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
