"""Accuracy on vehicles whose trim wanders: the simulator's "real-like" variability.

The main Monte Carlo (:mod:`mavfdi.bench`) flies a fixed trim and fast bounded gusts.
A real multirotor's trim is never still: each motor's share of the total command moves
by 0.02-0.04 within seconds, wanders by several hundredths over tens of seconds, and
differs between flights by up to ~0.07 (CG and battery moves, motor efficiency, wind,
yaw).  This section flies the simulator's ``real-like`` preset
(:data:`mavfdi.sim.plant.VARIABILITY_PRESETS`) with the detector as shipped and no
vehicle knowledge beyond the file:

* fault-free flights of :data:`HEALTHY_FLIGHT_S` at each rate pair (200/50, 50/25 and
  25/10 Hz, the last ArduCopter's default dataflash logging) on a QUAD X and a HEXA X,
  hover, moderate and (one in ten) aggressive flight: false CRITICALs (entries into
  "fault" or "ambiguous") per hour;
* abrupt losses f in :data:`RL_F_VALUES` on every rotor of both frames at each rate
  pair, onset uniform in 20-60 s (the drift has had time to show), 5 s after it:
  detected, whether the first CRITICAL names the true rotor, its delay, whether it came
  within :data:`RL_WINDOW_S` (1.5 s at 25/10 Hz, 1 s otherwise) with no CRITICAL
  before onset, and the median |f-hat - f| of the true rotor from 0.5 s after it.

Conditions are drawn per flight from its seed: gyro noise 0.002-0.01 rad/s, gusts
0.02-0.1 N m, motor lag 0-40 ms, model mismatch with probability 0.3.  Seeds are
disjoint from every other set's (offset 5 * 10^9).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .bench import _AMBIG, _FAULT, RATE_PAIRS, _map, _q, _r
from .monitor import Detector
from .samples import SampleArrays
from .sim.plant import SimConfig, simulate_flight, with_variability
from .tuning import Tuning

RL_FRAMES = ("quad-x-450", "hexa-x")
RL_F_VALUES = (0.0, 0.25, 0.5, 0.7)
HEALTHY_FLIGHT_S = 120.0
RL_WINDOW_S = {(25.0, 10.0): 1.5}
_SEED0 = 5_000_000_000


@dataclass(frozen=True)
class RealLikeScenario:
    index: int
    seed: int
    frame: str
    gyro_hz: float
    servo_hz: float
    rotor: int | None
    f: float
    onset_s: float
    duration_s: float


def make_real_like_scenarios(seed: int = 0, healthy_per_cell: int = 5, faulty_per_cell: int = 1
                             ) -> list[RealLikeScenario]:
    """Fault-free flights (``healthy_per_cell`` per frame and rate pair), then abrupt losses
    (``faulty_per_cell`` per frame, rate pair, f and rotor).  Deterministic in ``seed``."""
    from .sim.frames import frame_vehicle
    out: list[RealLikeScenario] = []
    base = _SEED0 + seed * 1_000_003
    for frame in RL_FRAMES:
        for g, s in RATE_PAIRS:
            for _ in range(healthy_per_cell):
                out.append(RealLikeScenario(len(out), base + len(out), frame, g, s, None, 1.0, 0.0,
                                            HEALTHY_FLIGHT_S))
    for frame in RL_FRAMES:
        n = frame_vehicle(frame).n_motors
        for g, s in RATE_PAIRS:
            for f in RL_F_VALUES:
                for rotor in range(1, n + 1):
                    for _ in range(faulty_per_cell):
                        k = base + len(out)
                        onset = float(np.random.default_rng(np.random.SeedSequence([k, 7])).uniform(20.0, 60.0))
                        out.append(RealLikeScenario(len(out), k, frame, g, s, rotor, f, onset, onset + 5.0))
    return out


def simulate_real_like(sc: RealLikeScenario):
    """Vehicle file and SampleArrays of one scenario."""
    from .sim.frames import frame_vehicle
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 78]))
    veh = replace(frame_vehicle(sc.frame), time_constant_s=float(rng.uniform(0.0, 0.04)))
    cfg = SimConfig(fault_rotor=sc.rotor, fault_f=sc.f if sc.rotor else 1.0, fault_onset_s=sc.onset_s,
                    gyro_noise_rad_s=float(rng.choice([0.002, 0.005, 0.01])),
                    disturbance_nm=float(rng.uniform(0.02, 0.1)),
                    manoeuvre=str(rng.choice(["hover", "moderate", "aggressive"], p=[0.45, 0.45, 0.1])),
                    mismatch=bool(rng.uniform() < 0.3), seed=sc.seed)
    r = simulate_flight(veh, with_variability(cfg, "real-like"), duration_s=sc.duration_s,
                        gyro_rate_hz=sc.gyro_hz, servo_rate_hz=sc.servo_hz)
    return veh, SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo), cfg.manoeuvre


def run_real_like_scenario(sc: RealLikeScenario) -> tuple[RealLikeScenario, dict]:
    """Simulate one flight and score the shipped detector on it."""
    veh, arrays, manoeuvre = simulate_real_like(sc)
    det = Detector(veh, Tuning()).run_arrays(arrays)
    h = det.history.arrays()
    t, st, rot = h["t_s"], h["status"], h["rotor"]
    alarm = (st == _FAULT) | (st == _AMBIG)
    rising = np.flatnonzero(alarm & ~np.r_[False, alarm[:-1]])
    pre = [float(t[i]) for i in rising if sc.rotor is None or t[i] < sc.onset_s]
    m = {"false_alarms": len(pre), "false_at_s": pre, "manoeuvre": manoeuvre,
         "clean_s": sc.onset_s if sc.rotor else sc.duration_s}
    spread = det.trim_spread
    m["trim_f_sd"] = max(spread["motor_f_sd"]) if spread else None
    if sc.rotor is not None:
        post = [i for i in rising if t[i] >= sc.onset_s]
        crit = np.flatnonzero((st == _FAULT) & (t >= sc.onset_s))
        m["detected"] = bool(post)
        m["delay_s"] = float(t[post[0]] - sc.onset_s) if post else None
        m["exact"] = bool(crit.size and rot[crit[0]] == sc.rotor)     # the first CRITICAL names it
        m["critical_delay_s"] = float(t[crit[0]] - sc.onset_s) if crit.size else None
        win = RL_WINDOW_S.get((sc.gyro_hz, sc.servo_hz), 1.0)
        m["in_window"] = bool(m["exact"] and m["critical_delay_s"] is not None
                              and m["critical_delay_s"] <= win and not pre)
        late = t >= sc.onset_s + (m["critical_delay_s"] or 0.0) + 0.5
        m["f_err"] = float(np.median(np.abs(h["f_hat"][late, sc.rotor - 1] - sc.f))) if late.any() else None
    return sc, m


def summarise_real_like(pairs) -> dict:
    healthy = [(s, m) for s, m in pairs if s.rotor is None]
    faulty = [(s, m) for s, m in pairs if s.rotor is not None]
    out: dict = {"healthy": {}, "losses": {}}
    for g, sv in RATE_PAIRS:
        key = f"{g:g}/{sv:g}"
        sel = [(s, m) for s, m in healthy if (s.gyro_hz, s.servo_hz) == (g, sv)]
        hours = sum(m["clean_s"] for _, m in sel) / 3600.0
        fa = sum(m["false_alarms"] for _, m in sel)
        out["healthy"][key] = {"flights": len(sel), "hours": _r(hours, 3), "false_criticals": fa,
                               "per_hour": _r(fa / hours if hours else None, 3),
                               "per_frame": {fr: sum(m["false_alarms"] for s, m in sel if s.frame == fr)
                                             for fr in RL_FRAMES},
                               "trim_f_sd_median": _r(_q([m["trim_f_sd"] for _, m in sel
                                                          if m["trim_f_sd"] is not None], 50))}
        for f in RL_F_VALUES:
            fs = [(s, m) for s, m in faulty if (s.gyro_hz, s.servo_hz) == (g, sv) and s.f == f]
            if not fs:
                continue
            d = [m["critical_delay_s"] for _, m in fs if m["critical_delay_s"] is not None]
            fe = [m["f_err"] for _, m in fs if m["f_err"] is not None]
            out["losses"].setdefault(key, {})[f"{f:g}"] = {
                "flights": len(fs), "detected": _r(np.mean([m["detected"] for _, m in fs])),
                "exact_first_critical": _r(np.mean([m["exact"] for _, m in fs])),
                "exact_in_window": _r(np.mean([m["in_window"] for _, m in fs])),
                "delay_median_s": _r(_q(d, 50)), "delay_max_s": _r(max(d) if d else None),
                "f_err_median": _r(_q(fe, 50)),
                "false_before_onset": sum(m["false_alarms"] for _, m in fs)}
    out["false_criticals_total"] = sum(m["false_alarms"] for _, m in pairs)
    out["false_at"] = [{"frame": s.frame, "rates": f"{s.gyro_hz:g}/{s.servo_hz:g}", "seed": s.seed,
                        "t_s": [round(x, 2) for x in m["false_at_s"]], "manoeuvre": m["manoeuvre"]}
                       for s, m in pairs if m["false_alarms"]]
    small = [m for s, m in faulty if s.f <= 0.5]
    out["f_le_0.5_exact_in_window"] = _r(np.mean([m["in_window"] for m in small]) if small else None)
    f7 = [m for s, m in faulty if s.f == 0.7]
    out["f_0.7_exact_in_window"] = _r(np.mean([m["in_window"] for m in f7]) if f7 else None)
    return out


#: Flights per frame and rate pair (fault-free, then per f and rotor) by run size: the long
#: run flies 10 fault-free hours at each rate pair.
RL_SIZES = {"quick": (2, 1), "default": (15, 1), "long": (150, 2)}


def run_real_like(seed: int = 0, healthy_per_cell: int = 5, faulty_per_cell: int = 1, jobs: int = 2,
                  progress=None) -> dict:
    """The real-like section of ``bench accuracy`` (the report's ``real_like``)."""
    scs = make_real_like_scenarios(seed, healthy_per_cell, faulty_per_cell)
    pairs = _map(run_real_like_scenario, scs, jobs, progress)
    pairs.sort(key=lambda p: p[0].index)
    out = summarise_real_like(pairs)
    out["config"] = {"frames": list(RL_FRAMES), "f_values": list(RL_F_VALUES), "flights": len(scs),
                     "healthy_per_cell": healthy_per_cell, "faulty_per_cell": faulty_per_cell,
                     "healthy_flight_s": HEALTHY_FLIGHT_S, "seed": seed, "variability": "real-like"}
    return out


def real_like_markdown(section: dict) -> str:
    """The section as Markdown tables."""
    c = section["config"]
    lines = [f"Real-like variability (wandering trim; {c['flights']} flights on {', '.join(c['frames'])}, "
             "detector as shipped):", "",
             "| rates (Hz) | fault-free hours | false CRITICALs | per hour | drift f sd (median) |",
             "|---|---|---|---|---|"]
    for key, b in section["healthy"].items():
        lines.append(f"| {key} | {b['hours']} | {b['false_criticals']} | {b['per_hour']} | {b['trim_f_sd_median']} |")
    lines += ["", "| rates (Hz) | f | flights | detected | first CRITICAL exact | exact in window, none before "
              "| delay median / max (s) | median abs(f̂ − f) |", "|---|---|---|---|---|---|---|---|"]

    def pct(x):
        return "–" if x is None else f"{100 * x:.1f} %"
    for key, per_f in section["losses"].items():
        for f, b in per_f.items():
            lines.append(f"| {key} | {f} | {b['flights']} | {pct(b['detected'])} | {pct(b['exact_first_critical'])} "
                         f"| {pct(b['exact_in_window'])} | {b['delay_median_s']} / {b['delay_max_s']} "
                         f"| {b['f_err_median']} |")
    lines += ["", f"f ≤ 0.5 named exactly in the window: {pct(section['f_le_0.5_exact_in_window'])}; "
              f"f = 0.7: {pct(section['f_0.7_exact_in_window'])}; false CRITICALs in all: "
              f"{section['false_criticals_total']}.", ""]
    return "\n".join(lines)
