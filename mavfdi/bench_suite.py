"""The whole accuracy benchmark (``mavfdi bench accuracy``): every section of the report.

:func:`run_accuracy` runs the observers' comparison and the command-fault set
(:mod:`mavfdi.bench`), the hexa and octa frames (:mod:`mavfdi.bench_frames`) and the
real-like vehicles (:mod:`mavfdi.bench_reallike`), and returns the pinned JSON;
:func:`markdown` renders it.  The sections build on :mod:`mavfdi.bench`'s scenarios
and scoring; this module is the only one that puts them together.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict
from functools import partial

from . import bench
from .bench import (F_VALUES, HEALTHY_FLIGHT_S, MATCH_ITERATIONS, METHODS, RATE_PAIRS, TUNE_GRID, _map, _r,
                    run_command_faults, run_scenario, summarise, tune_baselines, verdict)
from .bench_frames import frames_markdown, run_frame_faults
from .bench_esc import ESC_SIZES, esc_markdown, run_esc_telemetry
from .bench_reallike import RL_SIZES, real_like_markdown, run_real_like
from .tuning import Tuning


def run_accuracy(quick: bool = False, long: bool = False, seed: int = 0, jobs: int = 2,
                 progress=None, params: dict | None = None, real_like: bool = True) -> dict:
    """The whole benchmark: tune the baselines, run the evaluation set, summarise (pinned JSON)."""
    t0 = time.perf_counter()
    tuned = params or tune_baselines(seed, jobs, iterations=3 if quick else MATCH_ITERATIONS,
                                     grid=5 if quick else TUNE_GRID)
    scs = bench.make_scenarios(seed, quick, long)
    pairs = _map(partial(run_scenario, params=tuned), scs, jobs, progress)
    pairs.sort(key=lambda p: p[0].index)
    methods = {m: summarise(pairs, m) for m in METHODS}
    methods["linear-eso"]["parameter"] = {"omega_o_rad_s": _r(tuned["linear_omega_o"], 3)}
    methods["fixed-stw"]["parameter"] = {"L": _r(tuned["fixed_L"], 2),
                                         "k": _r(1.5 * math.sqrt(tuned["fixed_L"]), 3),
                                         "l": _r(1.1 * tuned["fixed_L"], 2)}
    tn = Tuning()
    methods["adaptive-stw"]["parameter"] = {"delta": tn.delta, "lambda": tn.lam, "eta_bar": tn.eta_bar}
    command_faults = run_command_faults(seed, quick, jobs, progress, long)
    frame_faults = run_frame_faults(seed, quick, jobs, progress, long)
    extra = {}
    if real_like:
        h, f = RL_SIZES["quick" if quick else ("long" if long else "default")]
        extra["real_like"] = run_real_like(seed, h, f, jobs, progress)
    extra["esc_telemetry"] = run_esc_telemetry(seed, ESC_SIZES["quick" if quick else ("long" if long else "default")],
                                               jobs, progress)
    return {
        **extra,
        "command_faults": command_faults,
        "frame_faults": frame_faults,
        "methods": methods,
        "verdict": verdict(methods),
        "tuning": {k: (_r(v, 6) if isinstance(v, float) else v) for k, v in tuned.items()},
        "config": {"quick": quick, "long": long, "seed": seed, "jobs": jobs, "flights": len(scs),
                   "f_values": list(F_VALUES), "rate_pairs": [f"{g:g}/{s:g}" for g, s in RATE_PAIRS],
                   "healthy_flight_s": HEALTHY_FLIGHT_S, "f_err": "per step, true rotor, from onset + 1 s, f <= 0.8",
                   "detection": "fault or ambiguous status at or after onset, f <= 0.8",
                   "wall_s": round(time.perf_counter() - t0, 1)},
        "scenarios_example": asdict(scs[0]),
    }


def markdown(report: dict) -> str:
    """The report as Markdown: the observers' table, then each section."""
    md = bench._markdown(report)
    if "frame_faults" in report:
        md += "\n" + frames_markdown(report["frame_faults"]).rstrip("\n") + "\n"
    if "real_like" in report:
        md = md.rstrip("\n") + "\n\n" + real_like_markdown(report["real_like"])
    if "esc_telemetry" in report:
        md = md.rstrip("\n") + "\n\n" + esc_markdown(report["esc_telemetry"])
    return md
