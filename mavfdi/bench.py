"""Accuracy benchmark: a seeded Monte Carlo over the simulator, three observers on the same data.

Every simulated flight is run once through :func:`mavfdi.sim.plant.simulate_flight`
and then through :class:`~mavfdi.monitor.Detector` three times, with the
adaptive super-twisting ESO (the method), a linear ESO (Gao 2003) and a
fixed-gain super-twisting ESO (:mod:`mavfdi.baselines`).  All three use the
same isolation stage, tuning and thresholds (:class:`~mavfdi.tuning.Tuning`
defaults); only the observer differs.

Scenarios
---------
Faulty flights cross rotors 1-4, f in {0, 0.25, 0.5, 0.7, 0.8, 0.9} and the
gyro/servo rate pairs 200/50, 50/25, 25/10 Hz (the full run also crosses the
QUAD X and QUAD + frames); everything else is drawn per flight from its seed:
onset uniform in [5, 10] s (the detector needs 3 s to learn), gyro noise in
{0.002, 0.005, 0.01} rad/s, disturbance bound uniform 0.02-0.15 N m, motor lag
uniform 0-40 ms (plant and vehicle file alike), manoeuvre hover / moderate /
aggressive, and each with probability 0.3: 5 % packet loss with 2 ms jitter,
a CG offset (up to 2 cm), file mismatch (the simulator's ``mismatch``:
kT +/- 8 %, kQ +/- 15 %, expo +/- 0.1, lag x 0.7-1.5) and battery sag
(5-15 % over the flight).  Fault-free flights (f = 1) are 120 s each, drawn the
same way: 30 of them (1 h), 300 with ``long`` (10 h), 8 with ``quick``.

Metrics (per method)
--------------------
* ``detection_rate``: faulty flights with f <= 0.8 that show a "fault" or
  "ambiguous" status at or after onset, over all faulty flights with f <= 0.8.
* ``isolation_rate``: of the same flights (not only the detected ones), those
  whose first alarm after onset is "fault" naming the true rotor.
* ``delay_*``: first "fault"/"ambiguous" status minus onset, s, over the
  detected f <= 0.8 flights; also per rate pair.
* ``f_err_*``: |f-hat - f| of the true rotor **per step**, pooled over all steps
  from onset + 1 s to the end of every f <= 0.8 flight (detected or not).
* ``false_alarms_per_hour``: alarm episodes (entries into "fault" or
  "ambiguous") in fault-free flights plus those before onset in faulty ones,
  per hour of that flight time.
* ``healthy_f_noise``: std of f-hat (every rotor, about its per-flight mean)
  over the "healthy" steps of the fault-free flights: the noise half of the
  noise/speed trade.

Total losses and output faults
------------------------------
:func:`run_command_faults` (the report's ``command_faults``) flies every rotor of
a QUAD X, a QUAD +, a hexa-x and an octa-x (:mod:`mavfdi.sim.frames`) through
each of :data:`CMD_KINDS` at each rate pair, conditions drawn as above: a
total loss under ArduPilot's mixer and under a saturating one; an output
removed the way ``SERVOn_FUNCTION`` does it (1500 us, then MOT_PWM_MIN), seen
in the PWM only or with the parameter in the stream; an output stuck at 1000
or 2000 us; an output frozen at its value.  Then 1 h fault-free over the same
frames, both mixers, hover, moderate and aggressive.  Scored with the detector
as shipped (adaptive STW ESO): detection, exact motor (the first alarm after
onset is "fault" on it), delay, named within 1 s, and for total losses f-hat
<= 0.05 within 0.5 s; false alarms in the fault-free hour and before onsets.

Hexa and octa frames
--------------------
:func:`mavfdi.bench_frames.run_frame_faults` (the report's ``frame_faults``) flies
partial losses on every rotor of a hexa-x and an octa-x at each rate pair, and an
hour fault-free over both, with the detector as shipped.

Baseline tuning (honest)
------------------------
:func:`tune_baselines` runs *tuning* flights (healthy, seeds disjoint from the
evaluation's) and picks the linear ESO's bandwidth omega_o and the fixed STW's
Levant scale L: the fastest setting whose healthy f-hat noise is within
``MATCH_TOL`` (2 %) of the adaptive observer's on those flights.  The evaluation
then compares detection delay and accuracy at equal healthy noise, each baseline at
its own best setting.  Noise is not always monotone in the setting: an observer too
slow to follow the body is noisy again at the bottom of its range, and on some
flights a baseline's noise has a hump in the middle.  So :func:`match_noise` scans a
log-spaced grid and bisects where the fastest match ends.  If no setting is as quiet,
the quietest is used and the report says so.  The linear ESO's range
(:data:`LINEAR_RANGE`) starts where it could still detect in time, so that a setting
too slow to follow the body, quiet on six flights by chance, cannot stand in for its
best.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from functools import partial
from multiprocessing import get_context

import numpy as np

from .isolation import STATUS_CODES, Status
from .monitor import Detector
from .samples import SampleArrays
from .sim.plant import SimConfig, simulate_flight
from .tuning import Tuning

METHODS = ("adaptive-stw", "linear-eso", "fixed-stw")
RATE_PAIRS = ((200.0, 50.0), (50.0, 25.0), (25.0, 10.0))
F_VALUES = (0.0, 0.25, 0.5, 0.7, 0.8, 0.9)
FRAMES = ("quad-x-450", "quad-plus-450")
NOISES = (0.002, 0.005, 0.01)
MANOEUVRES = ("hover", "moderate", "aggressive")
HEALTHY_FLIGHT_S = 120.0
FAULT_AFTER_S = 6.0          # flight continues this long after onset
F_ERR_FROM_S = 1.0           # |f-hat - f| counted from onset + this
DETECT_F_MAX = 0.8
PINNED = ("detection_rate", "isolation_rate", "delay_median_s", "delay_p95_s",
          "f_err_median", "f_err_p95", "false_alarms_per_hour")

_FAULT = STATUS_CODES[Status.FAULT]
_AMBIG = STATUS_CODES[Status.AMBIGUOUS]
_HEALTHY = STATUS_CODES[Status.HEALTHY]

#: Search ranges of the baselines' one free parameter (:func:`match_noise`).  The linear
#: ESO's starts at 8 rad/s: a slower one lags a loss by more than 1/omega_o, 0.125 s, before
#: the isolation stage adds its own, and so cannot be anyone's best setting.  From 2 rad/s,
#: seed 73's six tuning flights "matched" at 2.1 rad/s alone (every setting from 2.5 up was
#: 3-36 % noisier than the target): on the evaluation flights that setting was 9 % noisier
#: than the adaptive observer and took 0.69 s, and the verdict said "beats".
LINEAR_RANGE = (8.0, 200.0)      # omega_o, rad/s
FIXED_RANGE = (1.0, 20000.0)     # L, rad/s^3 (k = 1.5 sqrt L, l = 1.1 L)


@dataclass(frozen=True)
class Scenario:
    """One simulated flight; rotor None = fault-free.  SI units."""

    index: int
    seed: int
    frame: str
    rotor: int | None
    f: float
    onset_s: float
    duration_s: float
    gyro_hz: float
    servo_hz: float
    gyro_noise: float
    disturbance_nm: float
    lag_s: float
    manoeuvre: str
    loss: float
    jitter_s: float
    cg_offset_m: tuple[float, float, float]
    mismatch: bool
    battery_sag: float


def _draw(index: int, seed: int, frame: str | None, rotor, f, rates, duration_s, onset_s) -> Scenario:
    rng = np.random.default_rng(np.random.SeedSequence([seed, 77]))
    frame = frame or FRAMES[int(rng.integers(2))]
    if rates is None:
        rates = RATE_PAIRS[int(rng.integers(3))]
    if onset_s is None:
        onset_s = float(rng.uniform(5.0, 10.0))
    if duration_s is None:
        duration_s = onset_s + FAULT_AFTER_S
    lossy = rng.uniform() < 0.3
    cg = rng.uniform() < 0.3
    cg_off = tuple(float(x) for x in rng.uniform(-0.02, 0.02, 2)) + (0.0,) if cg else (0.0, 0.0, 0.0)
    mismatch = bool(rng.uniform() < 0.3)
    sag = float(rng.uniform(0.05, 0.15)) if rng.uniform() < 0.3 else 0.0
    return Scenario(index=index, seed=seed, frame=frame, rotor=rotor, f=float(f), onset_s=float(onset_s),
                    duration_s=float(duration_s), gyro_hz=rates[0], servo_hz=rates[1],
                    gyro_noise=float(NOISES[int(rng.integers(3))]),
                    disturbance_nm=float(rng.uniform(0.02, 0.15)), lag_s=float(rng.uniform(0.0, 0.04)),
                    manoeuvre=MANOEUVRES[int(rng.integers(3))], loss=0.05 if lossy else 0.0,
                    jitter_s=0.002 if lossy else 0.0, cg_offset_m=cg_off, mismatch=mismatch, battery_sag=sag)


def make_scenarios(seed: int = 0, quick: bool = False, long: bool = False) -> list[Scenario]:
    """The evaluation set: faulty flights crossed over rotor x f x rate pair (x frame unless quick),
    then the fault-free flights.  Deterministic in ``seed``."""
    out: list[Scenario] = []
    frames = (None,) if quick else FRAMES
    k = 0
    for frame in frames:
        for rates in RATE_PAIRS:
            for f in F_VALUES:
                for rotor in (1, 2, 3, 4):
                    out.append(_draw(len(out), seed * 1_000_003 + k, frame, rotor, f, rates, None, None))
                    k += 1
    n_healthy = 8 if quick else (300 if long else 30)
    for _ in range(n_healthy):
        out.append(_draw(len(out), seed * 1_000_003 + k, None, None, 1.0, None, HEALTHY_FLIGHT_S, 0.0))
        k += 1
    return out


def tuning_scenarios(seed: int = 0, n: int = 6, duration_s: float = 30.0) -> list[Scenario]:
    """Healthy tuning flights, seeds disjoint from :func:`make_scenarios` (offset 10^9), one per
    rate pair in turn."""
    return [_draw(i, 1_000_000_000 + seed * 1009 + i, None, None, 1.0, RATE_PAIRS[i % 3], duration_s, 0.0)
            for i in range(n)]


# ------------------------------------------------------------------ running
def simulate(sc: Scenario):
    """Vehicle (as the detector knows it) and SampleArrays of one scenario (its frame a
    built-in vehicle or a frame preset, :func:`mavfdi.sim.frames.frame_vehicle`)."""
    from .sim.frames import frame_vehicle
    veh = replace(frame_vehicle(sc.frame), time_constant_s=sc.lag_s)
    cfg = SimConfig(fault_rotor=sc.rotor, fault_f=sc.f if sc.rotor else 1.0, fault_onset_s=sc.onset_s,
                    gyro_noise_rad_s=sc.gyro_noise, disturbance_nm=sc.disturbance_nm,
                    cg_offset_m=sc.cg_offset_m, battery_sag=sc.battery_sag,
                    battery_duration_s=sc.duration_s, mismatch=sc.mismatch, manoeuvre=sc.manoeuvre,
                    seed=sc.seed)
    r = simulate_flight(veh, cfg, duration_s=sc.duration_s, gyro_rate_hz=sc.gyro_hz,
                        servo_rate_hz=sc.servo_hz, jitter_s=sc.jitter_s, loss=sc.loss)
    return veh, SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)


def _false_alarms(t: np.ndarray, st: np.ndarray, onset_s: float | None, duration_s: float) -> tuple[dict, np.ndarray]:
    """Alarm episodes (entries into fault/ambiguous) before ``onset_s`` (the whole flight
    when None) and the clean flight time they count over; also the per-step alarm mask."""
    alarm = (st == _FAULT) | (st == _AMBIG)
    rising = alarm & ~np.r_[False, alarm[:-1]]
    pre = t < onset_s if onset_s is not None else np.ones(t.shape, bool)
    return ({"false_alarms": int(np.count_nonzero(rising & pre)),
             "clean_s": float(onset_s if onset_s is not None else duration_s)}, alarm)


def flight_metrics(sc: Scenario, hist: dict) -> dict:
    """Per-flight outcome from a Detector history (see the module docstring for definitions)."""
    t, st = hist["t_s"], hist["status"]
    faulty = sc.rotor is not None
    out, alarm = _false_alarms(t, st, sc.onset_s if faulty else None, sc.duration_s)
    if faulty:
        post = np.flatnonzero(alarm & (t >= sc.onset_s))
        out["detected"] = bool(post.size)
        if post.size:
            i = post[0]
            out["delay_s"] = float(t[i] - sc.onset_s)
            out["isolated"] = bool(st[i] == _FAULT and hist["rotor"][i] == sc.rotor)
        else:
            out["delay_s"] = None
            out["isolated"] = False
        late = t >= sc.onset_s + F_ERR_FROM_S
        out["f_err"] = np.abs(hist["f_hat"][late, sc.rotor - 1] - sc.f)
    else:
        h = st == _HEALTHY
        fh = hist["f_hat"][h]
        if fh.shape[0] > 1:
            dev = fh - fh.mean(axis=0)
            out["noise_ss"] = float((dev * dev).sum())
            out["noise_n"] = int(dev.size)
        else:
            out["noise_ss"], out["noise_n"] = 0.0, 0
    return out


def run_scenario(sc: Scenario, params: dict, methods=METHODS) -> tuple[Scenario, dict]:
    """Simulate once, run every method on the same samples; returns (scenario, {method: metrics}).

    Every method is the same :class:`Detector` (compiled batch loop) with its
    observer: the adaptive one, or a baseline with its tuned ``params``.
    """
    veh, arrays = simulate(sc)
    res = {}
    for m in methods:
        det = Detector(veh, Tuning(), observer=m, observer_params=params).run_arrays(arrays)
        res[m] = flight_metrics(sc, det.history.arrays())
    return sc, res


def _map(fn, items, jobs: int, progress=None):
    out = []
    if jobs <= 1:
        for i, x in enumerate(items):
            out.append(fn(x))
            if progress:
                progress(i + 1, len(items))
        return out
    with get_context("fork" if os.name == "posix" else "spawn").Pool(jobs) as pool:
        for i, r in enumerate(pool.imap_unordered(fn, items, chunksize=1)):
            out.append(r)
            if progress:
                progress(i + 1, len(items))
    return out


def healthy_noise(results: list[dict], method: str) -> float:
    ss = sum(r[method].get("noise_ss", 0.0) for r in results)
    n = sum(r[method].get("noise_n", 0) for r in results)
    return math.sqrt(ss / n) if n else float("nan")


#: Log-spaced settings of a baseline scanned for the fastest one that matches the noise
#: target (a baseline's noise is not always monotone in its setting).
TUNE_GRID = 9
#: halvings of the log interval in which the fastest match ends (a ninth of the log range:
#: 5 give 1-2 % in the setting)
MATCH_ITERATIONS = 5
#: "equal noise": within this share above the adaptive observer's (the verdict allows 5 %)
MATCH_TOL = 0.02


def match_noise(noise, lo: float, hi: float, target: float, iterations: int = MATCH_ITERATIONS,
                grid: int = TUNE_GRID, tol: float = MATCH_TOL) -> tuple[float, float, str]:
    """The fastest setting in [lo, hi] whose noise(p) is at most ``target`` x (1 + ``tol``):
    (p, noise(p), note).  Each baseline keeps its own best setting at equal noise, and a
    faster observer is the better one at equal noise.

    Noise does not always grow with the setting.  An observer too slow to follow the body is
    noisy again at the bottom of its range (seed 43's tuning flights). On seed 45's flights
    the linear ESO was quieter than the target up to 6.3 rad/s, noisier in the middle, and
    within 0.3 % of it from 136 rad/s up. A bisection over the whole range can take any of
    these crossings. So ``grid`` log-spaced settings are scanned, and the bisection runs
    (``iterations`` halvings, in log) in the interval where the fastest match ends.  If no
    setting matches, the quietest is used and the note says so."""
    a, b = math.log(lo), math.log(hi)
    pts = [math.exp(a + (b - a) * k / (grid - 1)) for k in range(grid)]
    pts[0], pts[-1] = lo, hi
    scan = [noise(p) for p in pts]
    limit = target * (1.0 + tol)
    ok = [k for k in range(grid) if scan[k] <= limit]
    if not ok:
        k = min(range(grid), key=lambda i: scan[i])
        return pts[k], scan[k], ("quietest setting, noisier than the target" if k > 0 else "at lower bound (noisier)")
    k = ok[-1]
    note = "" if ok == list(range(len(ok))) else "fastest of the settings that match (noise is not monotone)"
    if k == grid - 1:
        return hi, scan[k], (note + "; " if note else "") + "at upper bound"
    best = (pts[k], scan[k])
    a, b = math.log(pts[k]), math.log(pts[k + 1])
    for _ in range(iterations):
        mid = 0.5 * (a + b)
        nm = noise(math.exp(mid))
        if nm > limit:
            b = mid
        else:
            a = mid
            best = (math.exp(mid), nm)
    return best[0], best[1], note


def tune_baselines(seed: int = 0, jobs: int = 2, iterations: int = MATCH_ITERATIONS, n_flights: int = 6,
                   grid: int = TUNE_GRID) -> dict:
    """Match each baseline's healthy f-hat noise to the adaptive observer's on tuning flights.

    The fastest omega_o in :data:`LINEAR_RANGE` and L in :data:`FIXED_RANGE` whose noise is
    within :data:`MATCH_TOL` of the target (:func:`match_noise`).  Returns the parameters, the
    noises reached and the target.
    """
    scs = tuning_scenarios(seed, n_flights)
    base = _map(partial(run_scenario, params={}, methods=("adaptive-stw",)), scs, jobs)
    target = healthy_noise([r for _, r in base], "adaptive-stw")
    out = {"target_noise": target, "tuning_seeds": [s.seed for s in scs],
           "criterion": "the fastest setting whose healthy f-hat noise is within match_tolerance of "
                        "adaptive-stw's on the tuning flights", "match_tolerance": MATCH_TOL}
    for method, key, (lo, hi) in (("linear-eso", "linear_omega_o", LINEAR_RANGE),
                                  ("fixed-stw", "fixed_L", FIXED_RANGE)):
        def noise(p):
            rs = _map(partial(run_scenario, params={key: p}, methods=(method,)), scs, jobs)
            return healthy_noise([r for _, r in rs], method)
        p, n_p, note = match_noise(noise, lo, hi, target, iterations, grid)
        out[key], out[method + "_noise"] = p, n_p
        if note:
            out[method + "_note"] = note
    return out


# ------------------------------------------------------------------ summary
def _q(x, p):
    return float(np.percentile(x, p)) if len(x) else None


def _r(x, nd=4):
    return None if x is None or (isinstance(x, float) and not math.isfinite(x)) else round(float(x), nd)


def summarise(pairs: list[tuple[Scenario, dict]], method: str) -> dict:
    """Pinned metrics plus per-f, per-rate, noise and counts for one method."""
    faulty = [(s, r[method]) for s, r in pairs if s.rotor is not None]
    core = [(s, m) for s, m in faulty if s.f <= DETECT_F_MAX]
    healthy = [(s, r[method]) for s, r in pairs if s.rotor is None]
    delays = [m["delay_s"] for _, m in core if m["detected"]]
    ferr = np.concatenate([m["f_err"] for _, m in core]) if core else np.zeros(0)
    fa = sum(m["false_alarms"] for _, m in faulty + healthy)
    hours = sum(m["clean_s"] for _, m in faulty + healthy) / 3600.0
    out = {
        "detection_rate": _r(np.mean([m["detected"] for _, m in core]) if core else None),
        "isolation_rate": _r(np.mean([m["isolated"] for _, m in core]) if core else None),
        "delay_median_s": _r(_q(delays, 50)), "delay_p95_s": _r(_q(delays, 95)),
        "f_err_median": _r(_q(ferr, 50)), "f_err_p95": _r(_q(ferr, 95)),
        "false_alarms_per_hour": _r(fa / hours if hours else None, 3),
        "healthy_f_noise": _r(healthy_noise([{method: m} for _, m in healthy], method), 5),
        "false_alarms_fault_free": sum(m["false_alarms"] for _, m in healthy),
        "fault_free_hours": _r(sum(m["clean_s"] for _, m in healthy) / 3600.0, 3),
        "n_faulty": len(faulty), "n_core": len(core), "n_fault_free": len(healthy),
    }
    per_f = {}
    for f in F_VALUES:
        sel = [m for s, m in faulty if s.f == f]
        if sel:
            d = [m["delay_s"] for m in sel if m["detected"]]
            fe = np.concatenate([m["f_err"] for m in sel])
            per_f[f"{f:g}"] = {"n": len(sel), "detection_rate": _r(np.mean([m["detected"] for m in sel])),
                               "isolation_rate": _r(np.mean([m["isolated"] for m in sel])),
                               "delay_median_s": _r(_q(d, 50)), "f_err_median": _r(_q(fe, 50)),
                               "f_err_p95": _r(_q(fe, 95))}
    out["per_f"] = per_f
    per_rate = {}
    for g, sv in RATE_PAIRS:
        sel = [m for s, m in core if s.gyro_hz == g]
        if sel:
            d = [m["delay_s"] for m in sel if m["detected"]]
            per_rate[f"{g:g}/{sv:g}"] = {"n": len(sel), "detection_rate": _r(np.mean([m["detected"] for m in sel])),
                                         "delay_median_s": _r(_q(d, 50)), "delay_p95_s": _r(_q(d, 95))}
    out["per_rate"] = per_rate
    return out


def verdict(methods: dict) -> dict:
    """Does the adaptive observer beat both baselines on the noise/speed trade?

    "Beats" = healthy f-hat noise no higher (within 5 %) *and* median delay
    no longer (within 0.01 s) than each baseline's, with at least one strictly better.
    """
    a = methods["adaptive-stw"]
    out = {}
    for b in ("linear-eso", "fixed-stw"):
        m = methods[b]
        if None in (a["delay_median_s"], m["delay_median_s"]) or not all(
                isinstance(x, float) for x in (a["healthy_f_noise"], m["healthy_f_noise"])):
            out[b] = "undecided (missing data)"
            continue
        quieter = a["healthy_f_noise"] <= 1.05 * m["healthy_f_noise"]
        faster = a["delay_median_s"] <= m["delay_median_s"] + 0.01
        strictly = (a["healthy_f_noise"] < 0.95 * m["healthy_f_noise"]) or (
            a["delay_median_s"] < m["delay_median_s"] - 0.01)
        out[b] = "beats" if (quieter and faster and strictly) else (
            "ties" if quieter and faster else "does not beat")
    return out


def _fmt(x, nd=3, pct=False):
    if x is None:
        return "n/a"
    return f"{100 * x:.1f} %" if pct else f"{x:.{nd}f}"


def _markdown(report: dict) -> str:
    """The README table (and per-f / per-rate tables, the tuning, the verdict and the command
    faults' section); :func:`mavfdi.bench_suite.markdown` adds the other sections."""
    M = report["methods"]
    c = report["config"]
    lines = [f"### Accuracy benchmark ({'quick' if c['quick'] else ('long' if c['long'] else 'full')} run, "
             f"seed {c['seed']}, {c['flights']} flights, {M['adaptive-stw']['fault_free_hours']} h fault-free)", "",
             "| method | detection (f ≤ 0.8) | correct rotor | delay median / p95 (s) | delay median at 50/25 Hz (s) "
             "| abs(f̂ − f) median / p95 | false alarms / h | healthy f̂ noise (std) | parameter |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name in METHODS:
        m = M[name]
        r50 = m["per_rate"].get("50/25", {}).get("delay_median_s")
        par = ", ".join(f"{k} = {v}" for k, v in m["parameter"].items())
        lines.append(f"| {name} | {_fmt(m['detection_rate'], pct=True)} | {_fmt(m['isolation_rate'], pct=True)} "
                     f"| {_fmt(m['delay_median_s'])} / {_fmt(m['delay_p95_s'])} | {_fmt(r50)} "
                     f"| {_fmt(m['f_err_median'])} / {_fmt(m['f_err_p95'])} | {_fmt(m['false_alarms_per_hour'], 2)} "
                     f"| {_fmt(m['healthy_f_noise'], 4)} | {par} |")
    lines += ["", "Detection rate / median delay (s) per f:", "",
              "| f | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS)]
    for f in M["adaptive-stw"]["per_f"]:
        cells = []
        for name in METHODS:
            p = M[name]["per_f"][f]
            cells.append(f"{_fmt(p['detection_rate'], pct=True)} / {_fmt(p['delay_median_s'])}")
        lines.append(f"| {f} | " + " | ".join(cells) + " |")
    lines += ["", "Median delay (s) per gyro/servo rate (f ≤ 0.8):", "",
              "| rates (Hz) | " + " | ".join(METHODS) + " |", "|---|" + "---|" * len(METHODS)]
    for rp in M["adaptive-stw"]["per_rate"]:
        lines.append(f"| {rp} | " + " | ".join(_fmt(M[n]["per_rate"][rp]["delay_median_s"]) for n in METHODS) + " |")
    tu = report["tuning"]
    lines += ["", f"Baselines tuned on {len(tu['tuning_seeds'])} separate healthy tuning flights, each at its "
              + (f"fastest setting whose healthy f̂ noise is within {_fmt(100 * tu['match_tolerance'], 0)} % of "
                 if "match_tolerance" in tu else "setting whose healthy f̂ noise equals ")
              + f"the adaptive observer's ({_fmt(tu['target_noise'], 4)}): linear ESO ω_o = "
              f"{_fmt(tu['linear_omega_o'], 2)} rad/s (noise {_fmt(tu.get('linear-eso_noise'), 4)}"
              + (f", {tu['linear-eso_note']}" if tu.get("linear-eso_note") else "") + "), fixed STW "
              f"L = {_fmt(tu['fixed_L'], 1)} (noise {_fmt(tu.get('fixed-stw_noise'), 4)}"
              + (f", {tu['fixed-stw_note']}" if tu.get("fixed-stw_note") else "") + ").", ""]
    v = report["verdict"]
    lines.append("**Noise/speed verdict:** the adaptive observer "
                 + "; ".join(f"{res} the {b}" for b, res in v.items())
                 + " (beats = no more healthy f̂ noise and no longer median delay, one of them strictly).")
    if "command_faults" in report:
        lines += ["", command_markdown(report["command_faults"]).rstrip("\n")]
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------ total losses and output faults
#: Frames of the command-fault set (quads are built-in vehicles, the others :mod:`mavfdi.sim.frames`).
CMD_FRAMES = ("quad-x-450", "quad-plus-450", "hexa-x", "octa-x")
#: Scenario kinds: a total loss (f = 0) flown by ArduPilot's mixer and by a saturating one; an
#: output removed as SERVOn_FUNCTION does it, seen in the PWM only or with the parameter in the
#: stream; an output stuck at 1000 or 2000 us; an output frozen at its value.
CMD_KINDS = ("total_loss", "total_loss_saturating", "output_removed", "output_removed_param",
             "output_stuck", "output_frozen")
#: The targets for total losses and output removals.
CMD_TARGETS = {"detection_rate": 0.99, "isolation_rate": 0.98, "false_alarms_fault_free": 0}
CMD_NAMED_WITHIN_S = 1.0       # output faults: named within this
CMD_SIZED_WITHIN_S = 0.5       # total losses: f-hat <= CMD_SIZED_F within this
CMD_SIZED_F = 0.05
CMD_HEALTHY_FLIGHTS = 30       # x 120 s = 1 h fault-free, every frame, both mixers, all manoeuvres


@dataclass(frozen=True)
class CommandScenario:
    """One flight of the command-fault set: the drawn conditions of :class:`Scenario`
    (``base``; its ``rotor`` None when fault-free), the kind, the mixer and, for a
    stuck output, its PWM."""

    base: Scenario
    kind: str | None          # one of CMD_KINDS, None = fault-free
    mixer: str = "ardupilot"
    stuck_us: float | None = None


def make_command_scenarios(seed: int = 0, quick: bool = False, long: bool = False) -> list[CommandScenario]:
    """Every rotor of every frame of :data:`CMD_FRAMES` x every kind x rate pair (quick: one
    drawn rate pair per flight, fewer fault-free flights), then the fault-free hour (10 h
    with ``long``): frames, mixers and manoeuvres in turn.  Seeds disjoint from
    :func:`make_scenarios`'s."""
    from .sim.frames import frame_vehicle
    out: list[CommandScenario] = []
    k = 0
    base_seed = 2_000_000_000 + seed * 1_000_003
    rate_sets = (None,) if quick else RATE_PAIRS
    for frame in CMD_FRAMES:
        n = frame_vehicle(frame).n_motors
        for rates in rate_sets:
            for kind in CMD_KINDS:
                for rotor in range(1, n + 1):
                    b = _draw(len(out), base_seed + k, frame, rotor, 0.0, rates, None, None)
                    stuck = (1000.0 if rotor % 2 else 2000.0) if kind == "output_stuck" else None
                    mixer = "saturating" if kind == "total_loss_saturating" else "ardupilot"
                    out.append(CommandScenario(b, kind, mixer, stuck))
                    k += 1
    n_healthy = 8 if quick else (10 * CMD_HEALTHY_FLIGHTS if long else CMD_HEALTHY_FLIGHTS)
    for i in range(n_healthy):
        b = _draw(len(out), base_seed + k, CMD_FRAMES[i % len(CMD_FRAMES)], None, 1.0, None,
                  HEALTHY_FLIGHT_S, 0.0)
        b = replace(b, manoeuvre=MANOEUVRES[i % 3])
        out.append(CommandScenario(b, None, "saturating" if (i // 3) % 2 else "ardupilot"))
        k += 1
    return out


def simulate_command(sc: CommandScenario):
    """Vehicle (as the detector knows it), SampleArrays and truth of one command-fault flight."""
    from .samples import ParamSample
    from .sim.frames import frame_vehicle
    b = sc.base
    veh = replace(frame_vehicle(b.frame), time_constant_s=b.lag_s)
    kind = sc.kind or "thrust"
    plant_kind = {"total_loss": "thrust", "total_loss_saturating": "thrust", "output_removed": "output_removed",
                  "output_removed_param": "output_removed", "output_stuck": "output_stuck",
                  "output_frozen": "output_stuck", "thrust": "thrust"}[kind]
    cfg = SimConfig(fault_rotor=b.rotor, fault_f=0.0 if b.rotor else 1.0, fault_onset_s=b.onset_s,
                    fault_kind=plant_kind, stuck_us=sc.stuck_us, mixer=sc.mixer,
                    gyro_noise_rad_s=b.gyro_noise, disturbance_nm=b.disturbance_nm, cg_offset_m=b.cg_offset_m,
                    battery_sag=b.battery_sag, battery_duration_s=b.duration_s, mismatch=b.mismatch,
                    manoeuvre=b.manoeuvre, seed=b.seed)
    r = simulate_flight(veh, cfg, duration_s=b.duration_s, gyro_rate_hz=b.gyro_hz, servo_rate_hz=b.servo_hz,
                        jitter_s=b.jitter_s, loss=b.loss)
    arrays = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    if kind == "output_removed_param":     # the parameter stream shows the reassignment
        arrays.events = [ParamSample(b.onset_s, f"SERVO{veh.motors[b.rotor - 1].servo}_FUNCTION", 1.0)]
    return veh, arrays, r.truth


def command_flight_metrics(sc: CommandScenario, hist: dict) -> dict:
    """Per-flight outcome: false alarms before onset (or in the whole fault-free flight);
    detected (any fault/ambiguous at or after onset), named (the first is "fault" on the
    true rotor), delay; for total losses whether f-hat of the named rotor reached
    CMD_SIZED_F within CMD_SIZED_WITHIN_S, and f-hat at that time."""
    b = sc.base
    t, st = hist["t_s"], hist["status"]
    faulty = sc.kind is not None
    out, alarm = _false_alarms(t, st, b.onset_s if faulty else None, b.duration_s)
    if not faulty:
        return out
    post = np.flatnonzero(alarm & (t >= b.onset_s))
    out["detected"] = bool(post.size)
    out["delay_s"] = float(t[post[0]] - b.onset_s) if post.size else None
    out["isolated"] = bool(post.size and st[post[0]] == _FAULT and hist["rotor"][post[0]] == b.rotor)
    if sc.kind.startswith("total_loss"):
        named = (st == _FAULT) & (hist["rotor"] == b.rotor)
        fh = hist["f_hat"][:, b.rotor - 1]
        win = (t >= b.onset_s) & (t <= b.onset_s + CMD_SIZED_WITHIN_S)
        ok = np.flatnonzero(win & named & (fh <= CMD_SIZED_F))
        out["sized"] = bool(ok.size)
        out["sized_s"] = float(t[ok[0]] - b.onset_s) if ok.size else None
        at = np.flatnonzero((t >= b.onset_s + CMD_SIZED_WITHIN_S) & named)
        out["f_at_window"] = float(fh[at[0]]) if at.size else None
    return out


def run_command_scenario(sc: CommandScenario) -> tuple[CommandScenario, dict]:
    """Simulate and run the detector as shipped (adaptive STW ESO, default tuning)."""
    veh, arrays, _ = simulate_command(sc)
    det = Detector(veh, Tuning()).run_arrays(arrays)
    return sc, command_flight_metrics(sc, det.history.arrays())


def summarise_command(pairs: list[tuple[CommandScenario, dict]]) -> dict:
    """Per kind (and per kind x frame): detection, exact motor, delays, named within
    CMD_NAMED_WITHIN_S, total losses sized; false alarms over the fault-free hour and
    before onsets; the targets and whether each is met (total losses and removals)."""
    def block(sel):
        d = [m["delay_s"] for _, m in sel if m["detected"]]
        o = {"n": len(sel), "detection_rate": _r(np.mean([m["detected"] for _, m in sel])),
             "isolation_rate": _r(np.mean([m["isolated"] for _, m in sel])),
             "delay_median_s": _r(_q(d, 50)), "delay_p95_s": _r(_q(d, 95)), "delay_max_s": _r(max(d) if d else None),
             "named_within_1s_rate": _r(np.mean([m["isolated"] and m["delay_s"] <= CMD_NAMED_WITHIN_S
                                                 for _, m in sel]))}
        if sel and all("sized" in m for _, m in sel):
            s = [m["sized_s"] for _, m in sel if m["sized"]]
            fw = [m["f_at_window"] for _, m in sel if m["f_at_window"] is not None]
            o.update({"sized_rate": _r(np.mean([m["sized"] for _, m in sel])), "sized_median_s": _r(_q(s, 50)),
                      "sized_p95_s": _r(_q(s, 95)), "f_at_0_5s_median": _r(_q(fw, 50)),
                      "f_at_0_5s_p95": _r(_q(fw, 95))})
        return o
    faulty = [(s, m) for s, m in pairs if s.kind is not None]
    healthy = [(s, m) for s, m in pairs if s.kind is None]
    kinds = {}
    for kind in CMD_KINDS:
        sel = [(s, m) for s, m in faulty if s.kind == kind]
        if sel:
            kinds[kind] = block(sel)
            kinds[kind]["per_frame"] = {f: block([(s, m) for s, m in sel if s.base.frame == f])
                                        for f in CMD_FRAMES if any(s.base.frame == f for s, _ in sel)}
    core = [(s, m) for s, m in faulty if s.kind.startswith("total_loss") or s.kind.startswith("output_removed")]
    fa_free = sum(m["false_alarms"] for _, m in healthy)
    fa_pre = sum(m["false_alarms"] for _, m in faulty)
    out = {"kinds": kinds, "total_losses_and_removals": block(core) if core else {},
           "false_alarms_fault_free": fa_free, "false_alarms_before_onset": fa_pre,
           "fault_free_hours": _r(sum(m["clean_s"] for _, m in healthy) / 3600.0, 3),
           "fault_free_manoeuvres": sorted({s.base.manoeuvre for s, _ in healthy}),
           "fault_free_frames": sorted({s.base.frame for s, _ in healthy}),
           "n_faulty": len(faulty), "n_fault_free": len(healthy), "targets": dict(CMD_TARGETS)}
    c = out["total_losses_and_removals"]
    out["targets_met"] = bool(c and c["detection_rate"] >= CMD_TARGETS["detection_rate"]
                              and c["isolation_rate"] >= CMD_TARGETS["isolation_rate"]
                              and fa_free <= CMD_TARGETS["false_alarms_fault_free"])
    return out


def run_command_faults(seed: int = 0, quick: bool = False, jobs: int = 2, progress=None,
                       long: bool = False) -> dict:
    """The command-fault set through the detector as shipped; the report's
    ``command_faults`` section."""
    t0 = time.perf_counter()
    scs = make_command_scenarios(seed, quick, long)
    pairs = _map(run_command_scenario, scs, jobs, progress)
    pairs.sort(key=lambda p: p[0].base.index)
    out = summarise_command(pairs)
    out["config"] = {"frames": list(CMD_FRAMES), "kinds": list(CMD_KINDS), "flights": len(scs),
                     "named_within_s": CMD_NAMED_WITHIN_S, "sized": f"f-hat <= {CMD_SIZED_F} within "
                     f"{CMD_SIZED_WITHIN_S} s, named", "method": "adaptive-stw, default tuning",
                     "wall_s": round(time.perf_counter() - t0, 1)}
    return out


def command_markdown(section: dict) -> str:
    """The command-fault table of the report."""
    lines = [f"### Total losses and output faults ({section['n_faulty']} flights, "
             f"{section['fault_free_hours']} h fault-free on {', '.join(section['fault_free_frames'])})", "",
             "| kind | n | detected | exact motor | delay median / p95 / max (s) | named ≤ 1 s | f̂ ≤ 0.05 ≤ 0.5 s |",
             "|---|---|---|---|---|---|---|"]
    for kind, m in section["kinds"].items():
        sized = _fmt(m.get("sized_rate"), pct=True) if "sized_rate" in m else "—"
        lines.append(f"| {kind} | {m['n']} | {_fmt(m['detection_rate'], pct=True)} | "
                     f"{_fmt(m['isolation_rate'], pct=True)} | {_fmt(m['delay_median_s'])} / {_fmt(m['delay_p95_s'])} "
                     f"/ {_fmt(m['delay_max_s'])} | {_fmt(m['named_within_1s_rate'], pct=True)} | {sized} |")
    c = section["total_losses_and_removals"]
    lines += ["", f"Total losses and removals: detected {_fmt(c.get('detection_rate'), pct=True)}, exact motor "
              f"{_fmt(c.get('isolation_rate'), pct=True)}; false alarms {section['false_alarms_fault_free']} in the "
              f"fault-free flights ({', '.join(section['fault_free_manoeuvres'])}), "
              f"{section['false_alarms_before_onset']} before onsets; targets "
              f"{'met' if section['targets_met'] else 'NOT met'}."]
    return "\n".join(lines) + "\n"
