"""Accuracy on hexa and octa frames: partial thrust losses, as shipped.

The main Monte Carlo (:mod:`mavfdi.bench`) compares observers on quads.  This
section flies the detector as shipped (adaptive STW ESO) on the six- and
eight-rotor frames of :mod:`mavfdi.sim.frames` (ArduPilot's HEXA/X and OCTA/X
motor tables): every rotor x f in :data:`FRAME_F_VALUES` x every rate pair (quick:
one drawn rate pair, f 0.5 and 0.8), conditions drawn per flight as in the main
set (gusts, noise, lag, CG offset, model mismatch, battery sag, packet loss,
hover / moderate / aggressive), then an hour of fault-free flight split between
the frames (six minutes with ``quick``, ten hours with ``long``).

Scored as the main set scores it (:func:`mavfdi.bench.flight_metrics`):
detection (fault or ambiguous at or after onset), exact rotor (the first alarm
after onset is "fault" on the true rotor; on these frames a neighbour's column
is close to the faulty rotor's, and the first alarm is often "ambiguous", a
WARNING naming both, resolved a few tenths of a second later), and also whether
the first declared fault (the first CRITICAL) names the true rotor; delay, |f-hat - f| per step from
onset + 1 s, and false alarms (entries into fault or ambiguous) before onsets
and in the fault-free flights.  Seeds are disjoint from every other set's
(offset 3 * 10^9).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .bench import (_FAULT, HEALTHY_FLIGHT_S, MANOEUVRES, RATE_PAIRS, Scenario, _draw, _map, _q, _r,
                    flight_metrics, simulate)
from .monitor import Detector
from .tuning import Tuning

#: Frames of this section (:func:`mavfdi.sim.frames.frame_vehicle` names).
FRAME_SET = ("hexa-x", "octa-x")
#: Remaining thrust of the faulty rotor (all count towards detection: f <= 0.8).
FRAME_F_VALUES = (0.25, 0.5, 0.7, 0.8)
#: The targets for hexa and octa frames.
FRAME_TARGETS = {"detection_rate": 0.99, "isolation_rate": 0.98, "false_alarms_fault_free": 0}
FRAME_HEALTHY_FLIGHTS = 30          # x 120 s = 1 h
_SEED0 = 3_000_000_000


def make_frame_scenarios(seed: int = 0, quick: bool = False, long: bool = False) -> list[Scenario]:
    """Every rotor of every frame of :data:`FRAME_SET` x f x rate pair, then the fault-free flights."""
    from .sim.frames import frame_vehicle
    out: list[Scenario] = []
    base = _SEED0 + seed * 1_000_003          # flight k has seed base + k
    fs = (0.5, 0.8) if quick else FRAME_F_VALUES
    rate_sets = (None,) if quick else RATE_PAIRS
    for frame in FRAME_SET:
        n = frame_vehicle(frame).n_motors
        for rates in rate_sets:
            for f in fs:
                for rotor in range(1, n + 1):
                    out.append(_draw(len(out), base + len(out), frame, rotor, f, rates, None, None))
    n_healthy = 3 if quick else (10 * FRAME_HEALTHY_FLIGHTS if long else FRAME_HEALTHY_FLIGHTS)
    for i in range(n_healthy):
        b = _draw(len(out), base + len(out), FRAME_SET[i % len(FRAME_SET)], None, 1.0, None, HEALTHY_FLIGHT_S, 0.0)
        out.append(replace(b, manoeuvre=MANOEUVRES[i % 3]))
    return out


def run_frame_scenario(sc: Scenario) -> tuple[Scenario, dict]:
    """Simulate one flight of a frame preset and score the shipped detector on it."""
    veh, arrays = simulate(sc)
    hist = Detector(veh, Tuning()).run_arrays(arrays).history.arrays()
    m = flight_metrics(sc, hist)
    if sc.rotor is not None:
        # the first declared fault (CRITICAL) after onset, past any "ambiguous" (WARNING) before it
        t, st = hist["t_s"], hist["status"]
        k = np.flatnonzero((st == _FAULT) & (t >= sc.onset_s))
        m["critical_right"] = bool(k.size and hist["rotor"][k[0]] == sc.rotor)
        m["critical_delay_s"] = float(t[k[0]] - sc.onset_s) if k.size else None
    return sc, m


def summarise_frames(pairs: list[tuple[Scenario, dict]]) -> dict:
    """Overall and per frame: detection, exact rotor, delays, |f-hat - f|; false alarms."""
    def block(sel):
        d = [m["delay_s"] for _, m in sel if m["detected"]]
        fe = np.concatenate([m["f_err"] for _, m in sel]) if sel else np.zeros(0)
        return {"n": len(sel), "detection_rate": _r(np.mean([m["detected"] for _, m in sel]) if sel else None),
                "isolation_rate": _r(np.mean([m["isolated"] for _, m in sel]) if sel else None),
                "first_critical_right_rate": _r(np.mean([m["critical_right"] for _, m in sel]) if sel else None),
                "delay_median_s": _r(_q(d, 50)), "delay_p95_s": _r(_q(d, 95)),
                "critical_delay_median_s": _r(_q([m["critical_delay_s"] for _, m in sel
                                                  if m["critical_delay_s"] is not None], 50)),
                "f_err_median": _r(_q(fe, 50)), "f_err_p95": _r(_q(fe, 95))}
    faulty = [(s, m) for s, m in pairs if s.rotor is not None]
    healthy = [(s, m) for s, m in pairs if s.rotor is None]
    out = block(faulty)
    out["per_frame"] = {f: block([(s, m) for s, m in faulty if s.frame == f]) for f in FRAME_SET}
    out["false_alarms_fault_free"] = sum(m["false_alarms"] for _, m in healthy)
    out["false_alarms_before_onset"] = sum(m["false_alarms"] for _, m in faulty)
    out["fault_free_hours"] = _r(sum(m["clean_s"] for _, m in healthy) / 3600.0, 3)
    out["targets"] = dict(FRAME_TARGETS)
    out["met"] = {"detection_rate": (out["detection_rate"] or 0) >= FRAME_TARGETS["detection_rate"],
                  "isolation_rate": (out["isolation_rate"] or 0) >= FRAME_TARGETS["isolation_rate"],
                  "false_alarms_fault_free": out["false_alarms_fault_free"] == 0}
    misses = [{"frame": s.frame, "rotor": s.rotor, "f": s.f, "rates": f"{s.gyro_hz:g}/{s.servo_hz:g}",
               "manoeuvre": s.manoeuvre, "detected": m["detected"]} for s, m in faulty if not m["isolated"]]
    out["not_isolated"] = misses
    return out


def run_frame_faults(seed: int = 0, quick: bool = False, jobs: int = 2, progress=None, long: bool = False) -> dict:
    """The hexa/octa section of ``bench accuracy`` (the report's ``frame_faults``)."""
    scs = make_frame_scenarios(seed, quick, long)
    pairs = _map(run_frame_scenario, scs, jobs, progress)
    pairs.sort(key=lambda p: p[0].index)
    out = summarise_frames(pairs)
    out["config"] = {"frames": list(FRAME_SET), "f_values": [0.5, 0.8] if quick else list(FRAME_F_VALUES),
                     "flights": len(scs), "seed": seed, "quick": quick, "long": long}
    return out


def frames_markdown(section: dict) -> str:
    """The section as a Markdown table (README / docs)."""
    lines = [f"Hexa and octa frames (adaptive STW ESO as shipped; {section['config']['flights']} flights, "
             f"{section['fault_free_hours']} h fault-free):", "",
             "| frame | flights | detection | exact rotor (first alarm) | first CRITICAL right | median delay "
             "| median delay to CRITICAL | p95 abs(f̂ − f) |",
             "|---|---|---|---|---|---|---|---|"]

    def pct(x):
        return "–" if x is None else f"{100 * x:.1f} %"
    for name, b in list(section["per_frame"].items()) + [("all", section)]:
        lines.append(f"| {name} | {b['n']} | {pct(b['detection_rate'])} | {pct(b['isolation_rate'])} | "
                     f"{pct(b['first_critical_right_rate'])} | {b['delay_median_s']} s | "
                     f"{b['critical_delay_median_s']} s | {b['f_err_p95']} |")
    lines += ["", f"False alarms: {section['false_alarms_fault_free']} in the fault-free flights, "
              f"{section['false_alarms_before_onset']} before an onset.", ""]
    return "\n".join(lines)
