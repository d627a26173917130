"""ESC telemetry: what measured rotor speed buys (a section of ``bench accuracy``).

On the same simulated flights (QUAD X 450, 200/50 Hz, ESC telemetry at 10 Hz, moderate
manoeuvres), with a vehicle file whose ``thrust_expo`` is off from the plant's by 0.1
(alternately high and low):

* losses f in :data:`ESC_F_VALUES` on every rotor, onset uniform in 10-20 s, 8 s after
  it: the per-step |f-hat - f| of the true rotor from onset + 1 s, median and p95, with
  ESC telemetry (the gain of :mod:`mavfdi.rpm_checks`, ``rpm_mode`` 1), with the
  measured Omega^2 held between reports (``rpm_mode`` 2), and without telemetry (the
  command's thrust curve only);
* stalled motors on every rotor: the time from the first ESC report below
  ``rpm_stall_frac`` of the motor's speed before onset (its rpm "at zero") to the
  CRITICAL naming it ("motor N not spinning");
* damaged propellers p in :data:`PROP_VALUES` on every rotor: reported "unloaded"
  (the WARNING naming the motor), and when;
* fault-free flights (file right and off by 0.1, hover / moderate / aggressive):
  false ESC telemetry alerts.

Seeds are their own (offset 7 * 10^9), never used to choose a threshold: the checks'
thresholds (``Tuning.rpm_*``) were set on a handful of seed-3 flights (hover to
aggressive, propellers at p 0.5 and 0.8, the file's expo right and off by 0.1), where a
healthy motor's speed ratio stayed within 1.6 % of the others' median (the unloaded
threshold is 3 %) and p = 0.5 read 4-6 % fast.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .bench import _map, _q, _r
from .monitor import Detector
from .samples import SampleArrays
from .sim.plant import SimConfig, simulate_flight
from .tuning import Tuning

ESC_F_VALUES = (0.25, 0.5, 0.7)
PROP_VALUES = (0.4, 0.5, 0.6)
EXPO_ERROR = 0.1
ESC_HZ = 10.0
_SEED0 = 7_000_000_000


@dataclass(frozen=True)
class EscScenario:
    index: int
    seed: int
    kind: str          # "thrust" | "stall" | "prop" | "healthy"
    rotor: int | None
    f: float
    onset_s: float
    duration_s: float
    expo_error: float
    manoeuvre: str = "moderate"
    esc_hz: float = ESC_HZ


def make_esc_scenarios(seed: int = 0, per_cell: int = 1) -> list[EscScenario]:
    out: list[EscScenario] = []
    base = _SEED0 + seed * 1_000_003

    def add(kind, rotor, f, manoeuvre="moderate", expo=None, healthy_s=60.0):
        k = base + len(out)
        onset = float(np.random.default_rng(np.random.SeedSequence([k, 7])).uniform(10.0, 20.0))
        err = expo if expo is not None else (EXPO_ERROR if len(out) % 2 == 0 else -EXPO_ERROR)
        dur = healthy_s if kind == "healthy" else onset + 8.0
        out.append(EscScenario(len(out), k, kind, rotor, f, onset if rotor else 0.0, dur, err, manoeuvre))

    for _ in range(per_cell):
        for f in ESC_F_VALUES:
            for rotor in range(1, 5):
                add("thrust", rotor, f)
        for rotor in range(1, 5):
            add("stall", rotor, 0.0)
        for p in PROP_VALUES:
            for rotor in range(1, 5):
                add("prop", rotor, p)
        for man in ("hover", "moderate", "aggressive"):
            for err in (0.0, EXPO_ERROR, -EXPO_ERROR):
                add("healthy", None, 1.0, man, err)
    return out


def _flight(sc: EscScenario):
    from .vehicle import load_vehicle
    veh = load_vehicle("quad-x-450")
    true_expo = 0.55
    plant_veh = veh.with_esc(thrust_expo=true_expo)
    file_veh = veh.with_esc(thrust_expo=true_expo + sc.expo_error)
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 78]))
    cfg = SimConfig(fault_rotor=sc.rotor, fault_f=sc.f if sc.rotor else 1.0, fault_onset_s=sc.onset_s,
                    fault_kind=sc.kind if sc.kind in ("stall", "prop") else "thrust",
                    gyro_noise_rad_s=float(rng.choice([0.002, 0.005, 0.01])),
                    disturbance_nm=float(rng.uniform(0.02, 0.1)), manoeuvre=sc.manoeuvre, seed=sc.seed)
    r = simulate_flight(plant_veh, cfg, duration_s=sc.duration_s, gyro_rate_hz=200.0, servo_rate_hz=50.0,
                        esc_rate_hz=sc.esc_hz)
    return file_veh, r


def run_esc_scenario(sc: EscScenario) -> tuple[EscScenario, dict]:
    veh, r = _flight(sc)
    with_esc = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, esc_t=r.esc_t, esc_rpm=r.esc_rpm)
    without = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    m: dict = {}
    if sc.kind == "thrust":
        for name, arrays, mode in (("esc", with_esc, 1.0), ("hold", with_esc, 2.0), ("command", without, 1.0)):
            det = Detector(veh, Tuning().with_(rpm_mode=mode)).run_arrays(arrays)
            h = det.history.arrays()
            late = h["t_s"] >= sc.onset_s + 1.0
            m[name] = np.abs(h["f_hat"][late, sc.rotor - 1] - sc.f).tolist()
        return sc, m
    det = Detector(veh, Tuning()).run_arrays(with_esc)
    texts = [(a.t_s, a.severity, a.text) for a in det.alerts]
    esc_alerts = [x for x in texts if "not spinning" in x[2] or "unloaded" in x[2] or "for its command" in x[2]]
    m["rotor_speed"] = det.rotor_speed
    if sc.kind == "healthy":
        m["false"] = len(esc_alerts)
        m["false_texts"] = [x[2] for x in esc_alerts]
        return sc, m
    ch = veh.motors[sc.rotor - 1].servo - 1
    before = r.esc_rpm[r.esc_t < sc.onset_s, ch]
    ref = float(np.median(before[-20:])) if before.size else np.nan
    if sc.kind == "stall":
        after = np.flatnonzero((r.esc_t >= sc.onset_s) & (r.esc_rpm[:, ch] < Tuning().rpm_stall_frac * ref))
        t_zero = float(r.esc_t[after[0]]) if after.size else None
        named = [t for t, sev, tx in texts if sev == "CRITICAL" and f"motor {sc.rotor} not spinning" in tx]
        m["t_zero_s"] = t_zero
        m["latency_s"] = (named[0] - t_zero) if named and t_zero is not None else None
        m["from_onset_s"] = (named[0] - sc.onset_s) if named else None
        m["wrong"] = sum(1 for x in esc_alerts if f"motor {sc.rotor} " not in x[2] and x[1] == "CRITICAL")
    else:
        named = [t for t, sev, tx in texts if f"motor {sc.rotor} unloaded" in tx]
        m["unloaded"] = bool(named)
        m["delay_s"] = (named[0] - sc.onset_s) if named else None
        m["wrong"] = sum(1 for x in esc_alerts if f"motor {sc.rotor} " not in x[2])
    return sc, m


def summarise_esc(pairs) -> dict:
    out: dict = {}
    errs = {k: [] for k in ("esc", "hold", "command")}
    per_f: dict = {}
    for s, m in pairs:
        if s.kind != "thrust":
            continue
        for k in errs:
            errs[k] += m[k]
            per_f.setdefault(f"{s.f:g}", {}).setdefault(k, []).extend(m[k])
    out["f_err"] = {k: {"median": _r(_q(v, 50)), "p95": _r(_q(v, 95)), "steps": len(v)} for k, v in errs.items()}
    c95, e95 = out["f_err"]["command"]["p95"], out["f_err"]["esc"]["p95"]
    out["p95_reduction"] = _r(1.0 - e95 / c95) if c95 and e95 is not None else None
    out["f_err_per_f"] = {f: {k: {"median": _r(_q(v, 50)), "p95": _r(_q(v, 95))} for k, v in d.items()}
                          for f, d in per_f.items()}
    st = [m for s, m in pairs if s.kind == "stall"]
    lat = [m["latency_s"] for m in st if m["latency_s"] is not None]
    out["stall"] = {"flights": len(st), "named": sum(1 for m in st if m["latency_s"] is not None),
                    "latency_median_s": _r(_q(lat, 50)), "latency_max_s": _r(max(lat) if lat else None),
                    "from_onset_max_s": _r(max([m["from_onset_s"] for m in st if m["from_onset_s"] is not None],
                                               default=None)),
                    "wrong_motor": sum(m["wrong"] for m in st)}
    pr = [(s, m) for s, m in pairs if s.kind == "prop"]
    out["prop"] = {f"{p:g}": {"flights": len(sel),
                              "unloaded": _r(float(np.mean([m["unloaded"] for m in sel]))) if sel else None,
                              "delay_median_s": _r(_q([m["delay_s"] for m in sel if m["delay_s"] is not None], 50))}
                   for p in PROP_VALUES for sel in [[m for s, m in pr if s.f == p]]}
    out["prop_wrong_motor"] = sum(m["wrong"] for _, m in pr)
    hl = [(s, m) for s, m in pairs if s.kind == "healthy"]
    out["healthy"] = {"flights": len(hl), "hours": _r(sum(s.duration_s for s, _ in hl) / 3600.0, 3),
                      "false_alerts": sum(m["false"] for _, m in hl),
                      "false_texts": sorted({t for _, m in hl for t in m["false_texts"]})}
    rs = {tuple(m["rotor_speed"]) for s, m in pairs if "rotor_speed" in m}
    out["rotor_speed_seen"] = [list(x) for x in sorted(rs)]
    out["targets"] = {"p95_30pct_lower": bool(out["p95_reduction"] is not None and out["p95_reduction"] >= 0.3),
                      "stall_within_0.3_s": bool(lat and len(lat) == len(st) and max(lat) <= 0.3),
                      "prop_0.5_unloaded": bool(out["prop"].get("0.5", {}).get("unloaded") == 1.0)}
    return out


#: Flights per cell by run size
ESC_SIZES = {"quick": 1, "default": 2, "long": 5}


def run_esc_telemetry(seed: int = 0, per_cell: int = 2, jobs: int = 2, progress=None, esc_hz: float = ESC_HZ,
                      kinds: tuple[str, ...] | None = None) -> dict:
    """The ``esc_telemetry`` section of ``bench accuracy`` (``esc_hz``, ``kinds``: for studies)."""
    scs = [replace(s, esc_hz=esc_hz) for s in make_esc_scenarios(seed, per_cell) if kinds is None or s.kind in kinds]
    pairs = _map(run_esc_scenario, scs, jobs, progress)
    pairs.sort(key=lambda p: p[0].index)
    out = summarise_esc(pairs)
    out["config"] = {"vehicle": "quad-x-450", "rates_hz": "200/50", "esc_hz": esc_hz, "expo_error": EXPO_ERROR,
                     "f_values": list(ESC_F_VALUES), "prop_values": list(PROP_VALUES), "flights": len(scs),
                     "per_cell": per_cell, "seed": seed,
                     "f_err": "per step, true rotor, from onset + 1 s"}
    return out


def esc_markdown(section: dict) -> str:
    fe = section["f_err"]
    lines = [f"ESC telemetry (QUAD X, 200/50 Hz, ESC at {section['config']['esc_hz']:g} Hz, vehicle file's "
             f"thrust_expo off by {section['config']['expo_error']:g}; {section['config']['flights']} flights):", "",
             "| rotor speed from | abs(f̂ − f) median | p95 |", "|---|---|---|"]
    for k, lab in (("esc", "ESC telemetry (gain)"), ("hold", "ESC telemetry (held Omega^2)"),
                   ("command", "command only")):
        lines.append(f"| {lab} | {fe[k]['median']} | {fe[k]['p95']} |")
    s = section["stall"]
    lines += ["", f"p95 lower by {100 * (section['p95_reduction'] or 0):.0f} % with telemetry. Stalls: "
              f"{s['named']}/{s['flights']} named, rpm at zero -> CRITICAL median {s['latency_median_s']} s, "
              f"max {s['latency_max_s']} s. Damaged propellers reported unloaded: "
              + ", ".join(f"p = {p}: {100 * (b['unloaded'] or 0):.0f} %" for p, b in section["prop"].items())
              + f". False ESC alerts in {section['healthy']['hours']} h fault-free: "
              f"{section['healthy']['false_alerts']}.", ""]
    return "\n".join(lines)

