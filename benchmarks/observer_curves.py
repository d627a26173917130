"""Noise-delay curves of the three observers over their free parameter.

    python benchmarks/observer_curves.py                       # bench's full set, seed 6
    python benchmarks/observer_curves.py --seed 9 --quick --markdown out.md --json out.json

Each flight of ``bench accuracy``'s evaluation set (:func:`mavfdi.bench.make_scenarios`)
is simulated once and run through the same detector (the shipped isolation stage,
``Tuning()``) with each observer setting:

* adaptive STW ESO (the paper's, eqs 10-14) over lambda (``Tuning.lam``; l's floor is
  lambda / 2), the shipped 1000 among them;
* linear ESO over its bandwidth omega_o;
* fixed-gain STW ESO over Levant's scale L.

Per setting: median detection delay (f <= 0.8, bench's definition), detection rate,
f = 0.9 detected, false alarms, and two healthy-noise figures over the "healthy"
steps of the fault-free flights: bench's ``healthy_f_noise`` (std of every rotor's
f-hat about its per-flight mean) and the leading rotor's (std of the lowest f-hat,
which :func:`mavfdi.isolation.cap_second_losses` never caps), plus the 99.9th
percentile of the healthy test statistic z.  The last lines say, for each noise
figure, the shortest linear-ESO delay among the settings within 5 % of the shipped
adaptive observer's noise, and the ratio of the two delays (the target: <= 0.7).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from mavfdi.bench import _HEALTHY, DETECT_F_MAX, _map, flight_metrics, make_scenarios, simulate  # noqa: E402
from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.tuning import Tuning  # noqa: E402

from _report import emit  # noqa: E402  (benchmarks/, the script's own folder)

SHIPPED = Tuning().lam
SETTINGS = ([("adaptive-stw", "lam", x) for x in (125.0, 250.0, 500.0, SHIPPED, 2000.0, 4000.0)]
            + [("linear-eso", "linear_omega_o", x) for x in (8.0, 18.0, 40.0, 60.0, 90.0, 135.0, 200.0, 300.0)]
            + [("fixed-stw", "fixed_L", x) for x in (30.0, 300.0, 3000.0, 20000.0)])


def run_flight(sc):
    veh, arrays = simulate(sc)
    out = []
    for method, key, x in SETTINGS:
        tuning = Tuning(lam=x) if key == "lam" else Tuning()
        params = {} if key == "lam" else {key: x}
        h = Detector(veh, tuning, observer=method, observer_params=params).run_arrays(arrays).history.arrays()
        m = flight_metrics(sc, h)
        m.pop("f_err", None)
        if sc.rotor is None:
            ok = h["status"] == _HEALTHY
            lead = h["f_hat"][ok].min(axis=1)
            m["lead_ss"] = float(((lead - lead.mean()) ** 2).sum()) if lead.size > 1 else 0.0
            m["lead_n"] = int(lead.size) if lead.size > 1 else 0
            z = h["z"][ok]
            m["z"] = z[np.isfinite(z)]
        out.append(m)
    return sc, out


def curves(seed: int, quick: bool, jobs: int) -> dict:
    scs = make_scenarios(seed, quick=quick)
    t0 = time.monotonic()
    res = _map(run_flight, scs, jobs, progress=lambda i, n: (i % 20 == 0 or i == n) and print(
        f"{i}/{n} flights, {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True))
    rows = []
    for k, (method, key, x) in enumerate(SETTINGS):
        core = [m[k] for s, m in res if s.rotor is not None and s.f <= DETECT_F_MAX]
        f09 = [m[k]["detected"] for s, m in res if s.rotor is not None and s.f == 0.9]
        hl = [m[k] for s, m in res if s.rotor is None]
        delays = [m["delay_s"] for m in core if m["detected"]]
        z = np.concatenate([m["z"] for m in hl])
        rows.append({
            "observer": method, "parameter": key, "value": x, "shipped": key == "lam" and x == SHIPPED,
            "delay_median_s": round(float(np.median(delays)), 4) if delays else None,
            "detection_rate": round(len(delays) / len(core), 4),
            "f09_detected": round(float(np.mean(f09)), 4) if f09 else None,
            "false_alarms": int(sum(m[k]["false_alarms"] for _s, m in res)),
            "healthy_f_noise": round(math.sqrt(sum(m["noise_ss"] for m in hl) / sum(m["noise_n"] for m in hl)), 5),
            "lead_f_noise": round(math.sqrt(sum(m["lead_ss"] for m in hl) / sum(m["lead_n"] for m in hl)), 5),
            "z_p999": round(float(np.percentile(z, 99.9)), 3),
        })
    ship = next(r for r in rows if r["shipped"])
    verdicts = {}
    for noise in ("healthy_f_noise", "lead_f_noise"):
        near = [r for r in rows if r["observer"] == "linear-eso" and abs(r[noise] / ship[noise] - 1) <= 0.05
                and r["delay_median_s"] is not None]
        best = min(near, key=lambda r: r["delay_median_s"]) if near else None
        verdicts[noise] = {
            "linear_settings_within_5pct": [r["value"] for r in near],
            "best_linear_omega_o": best and best["value"], "best_linear_delay_s": best and best["delay_median_s"],
            "adaptive_delay_s": ship["delay_median_s"],
            "ratio": round(ship["delay_median_s"] / best["delay_median_s"], 3) if best else None,
        }
    return {"seed": seed, "quick": quick, "flights": len(scs), "rows": rows, "equal_noise": verdicts,
            "target_ratio": 0.7}


def markdown(rep: dict) -> str:
    out = [f"Noise-delay curves, `bench accuracy` {'quick' if rep['quick'] else 'full'} set, seed {rep['seed']} "
           f"({rep['flights']} flights), shipped isolation stage.", "",
           "| observer | parameter | median delay (f ≤ 0.8) | detected | f = 0.9 detected | false alarms "
           "| healthy f̂ noise (all rotors) | leading rotor's f̂ noise | healthy z, 99.9 % |",
           "|---|---|---|---|---|---|---|---|---|"]
    for r in rep["rows"]:
        name = f"{r['parameter']} = {r['value']:g}" + (" (shipped)" if r["shipped"] else "")
        out.append(f"| {r['observer']} | {name} | {r['delay_median_s']:.3f} s | {100 * r['detection_rate']:.1f} % "
                   f"| {100 * r['f09_detected']:.1f} % | {r['false_alarms']} | {r['healthy_f_noise']:.4f} "
                   f"| {r['lead_f_noise']:.4f} | {r['z_p999']:.2f} |")
    out.append("")
    for noise, v in rep["equal_noise"].items():
        out.append(f"* {noise}: linear-ESO settings within 5 % of the shipped adaptive observer's noise: "
                   f"omega_o = {', '.join(f'{x:g}' for x in v['linear_settings_within_5pct']) or 'none'}; "
                   f"the fastest of them ({v['best_linear_omega_o']:g} rad/s) {v['best_linear_delay_s']:.3f} s "
                   f"against {v['adaptive_delay_s']:.3f} s: ratio {v['ratio']:.2f} (target <= {rep['target_ratio']})."
                   if v["ratio"] is not None else f"* {noise}: no linear-ESO setting within 5 %.")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=6, help="seed of bench's evaluation set")
    ap.add_argument("--quick", action="store_true", help="bench's quick set (80 flights)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--markdown", type=Path)
    a = ap.parse_args()
    rep = curves(a.seed, a.quick, a.jobs)
    emit(rep, markdown(rep), a.json, a.markdown)


if __name__ == "__main__":
    main()
