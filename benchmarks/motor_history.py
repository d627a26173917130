"""Motor health across flights: a rotor damaged before take-off, found against the vehicle's
own history of healthy flights.

    python benchmarks/motor_history.py                      # held-out vehicles 216-231
    python benchmarks/motor_history.py --seeds 0 1 2 3      # the design vehicles
    python benchmarks/motor_history.py --quick              # one vehicle per frame, a smoke run
    python benchmarks/motor_history.py --cache c.pkl        # keep the flights; judge again later

Each seed is one simulated vehicle (its own rotors: ``SimConfig.vehicle_seed``) with the
real-like variability (``simulate --variability real-like``), flown at dataflash rates
(gyro 25 Hz, servo 10 Hz) in the moderate manoeuvre: 20 healthy flights, each with its
battery placed anew (a CG offset drawn per flight, ``--cg-sd`` m in x and y), then one
flight per rotor and f (0.75, 0.85, 0.9, 0.95) with that rotor at f from take-off.  The
first ``--cal`` healthy flights are the calibration.  Every flight is judged three ways:

* history: against the calibration and the vehicle's own earlier unflagged flights (a
  healthy flight flagged is a false alarm; each damaged flight after all 20);
* calibration alone, as ``mavfdi analyze --vehicle CAL.toml`` judges one flight (and the
  calibration's own flights against it);
* ceiling: against the vehicle's mean over its 20 healthy flights and the frame's true
  flight-to-flight spread (over all its vehicles), with the same thresholds: what a
  flight's shares can tell at best.

Quad X and hexa X.  Prints: the healthy flight-to-flight spread (per-motor sd of the
flight share, and the largest range over a block of 8 flights; in Omega^2 share, and in
throttle share, (PWM - min) / range over the motors' mean, the unit of the real figures:
real quads show up to ~0.08 there; on the 450 quad an Omega^2 share moves about 2.1 times a
throttle share), and per mode the false-alarm rate and per frame and f how often the
damaged motor is flagged weak, another motor flagged, and the median f the flagged motor
is sized at.  The measurement is the one ``mavfdi analyze`` makes
(:func:`mavfdi.health.flight_shares` on the flight's samples, :func:`mavfdi.health.judge`,
:func:`mavfdi.health.history`).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from _report import map_jobs  # noqa: E402  (benchmarks/, the script's own folder)

from mavfdi.health import HealthConfig, Pool, Signatures, flight_shares, history, judge
from mavfdi.samples import SampleArrays
from mavfdi.sim.frames import frame_vehicle
from mavfdi.sim.plant import SimConfig, simulate_flight, with_variability

FRAMES = ("quad-x-450", "hexa-x")
F_VALUES = (0.75, 0.85, 0.9, 0.95)
N_HEALTHY = 20


def _fly(args) -> dict:
    frame, vseed, k, rotor, f, duration, cg_sd, gyro_hz, servo_hz = args
    v = frame_vehicle(frame)
    rng = np.random.default_rng([vseed, k, 99])
    cg = (float(rng.normal(0, cg_sd)), float(rng.normal(0, cg_sd)), 0.0)
    cfg = SimConfig(seed=100_000 + 1000 * vseed + k, manoeuvre="moderate", cg_offset_m=cg, vehicle_seed=vseed,
                    fault_rotor=rotor, fault_f=f if rotor else 1.0, fault_onset_s=0.0)
    cfg = with_variability(cfg, "real-like")
    r = simulate_flight(v, cfg, duration, gyro_hz, servo_hz)
    fs = flight_shares(v, SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo, []))
    # the throttle share (tests/test_sim_variability.py's, and the real figures'): (PWM - min) / range
    e = v.esc
    thr = (r.servo[:, v.servo_channels] - e.pwm_min) / (e.pwm_max - e.pwm_min)
    thr_share = (thr / thr.mean(axis=1, keepdims=True))[int(3 * servo_hz):].mean(axis=0)
    return {"frame": frame, "vseed": vseed, "k": k, "rotor": rotor, "f": f, "shares": fs,
            "throttle_share": thr_share.tolist(), "duration": duration, "cg_sd": cg_sd,
            "rates": f"{gyro_hz:g}/{servo_hz:g}"}


def _result(fl: dict) -> dict:
    return {"source": f"flight{fl['k']:03d}", "path": f"{fl['frame']}/{fl['vseed']}/flight{fl['k']:03d}",
            "motor_shares": fl["shares"]}


def _count(det: dict, key: str, x: dict, flagged, finding, thrust_f) -> None:
    d = det.setdefault(key, {"n": 0, "hit": 0, "wrong": 0, "f": []})
    d["n"] += 1
    if flagged == x["rotor"] and finding == "weak":
        d["hit"] += 1
        d["f"].append(thrust_f)
    elif flagged is not None:
        d["wrong"] += 1


def true_spread(flights: list[dict]) -> np.ndarray:
    """The frame's flight-to-flight covariance of the shares, from every vehicle's healthy
    flights about that vehicle's own mean (what the judge estimates from a few flights)."""
    D, nv = [], 0
    for vs in sorted({x["vseed"] for x in flights}):
        S = np.array([x["shares"]["share"] for x in flights if x["vseed"] == vs and x["rotor"] is None])
        D.append(S - S.mean(axis=0))
        nv += 1
    D = np.vstack(D)
    return D.T @ D / max(len(D) - nv, 1)


def evaluate(flights: list[dict], n_cal: int, cfg: HealthConfig) -> dict:
    """False alarms and detections of one frame's vehicles, three ways: the history (each
    flight against the calibration and the earlier unflagged flights), the calibration alone
    (as ``mavfdi analyze --vehicle CAL.toml`` judges one flight), and the ceiling (the
    vehicle's mean over all its healthy flights and the frame's true spread: what a flight's
    shares can tell at best, with these thresholds)."""
    out = {"healthy": 0, "healthy_flagged": 0, "cal_healthy": 0, "cal_healthy_flagged": 0, "cal_self": 0,
           "cal_self_flagged": 0,
           "spread_sd": [], "range8": [], "thr_sd": [], "thr_range8": [], "det": {}, "det_cal": {},
           "det_ceiling": {}, "ceiling_healthy_flagged": 0}
    by_v: dict = {}
    for fl in flights:
        by_v.setdefault(fl["vseed"], []).append(fl)
    C_true = true_spread(flights)
    for vs, fls in sorted(by_v.items()):
        frame = fls[0]["frame"]
        v = frame_vehicle(frame)
        sig = Signatures(v)
        healthy = sorted([x for x in fls if x["rotor"] is None], key=lambda x: x["k"])
        S = np.array([x["shares"]["share"] for x in healthy])
        out["spread_sd"].append(S.std(axis=0, ddof=1).tolist())
        out["range8"].append(float(max((S[i:i + 8].max(0) - S[i:i + 8].min(0)).max() for i in range(0, len(S) - 7, 8))))
        T = np.array([x["throttle_share"] for x in healthy])
        out["thr_sd"].append(T.std(axis=0, ddof=1).tolist())
        out["thr_range8"].append(float(max((T[i:i + 8].max(0) - T[i:i + 8].min(0)).max()
                                           for i in range(0, len(T) - 7, 8))))
        cal = healthy[:n_cal]
        veh = replace(v, calibration={"motor_share_flights": [x["shares"]["share"] for x in cal],
                                      "motor_share_flights_se": [x["shares"]["share_se"] for x in cal],
                                      "flight": [{"name": f"cal{x['k']}"} for x in cal]})
        cal_pool = Pool(np.array([x["shares"]["share"] for x in cal]), np.array([x["shares"]["share_se"] for x in cal]))
        base = [_result(x) for x in healthy[n_cal:]]
        h = history(base, veh, cfg)
        out["healthy"] += len(h["flights"])
        out["healthy_flagged"] += sum(1 for f in h["flights"] if f["flagged_motor"] is not None)
        for x in cal:        # the calibration's own flights, judged against it (as a user re-checks them)
            j = judge(np.array(x["shares"]["share"]), np.array(x["shares"]["share_se"]), cal_pool, sig, cfg)
            out["cal_self"] += 1
            out["cal_self_flagged"] += j["candidate"] is not None
        for x in healthy[n_cal:]:
            j = judge(np.array(x["shares"]["share"]), np.array(x["shares"]["share_se"]), cal_pool, sig, cfg)
            out["cal_healthy"] += 1
            out["cal_healthy_flagged"] += j["candidate"] is not None
        # the ceiling: leave-one-out for the healthy flights
        for k, x in enumerate(healthy):
            rest = np.delete(S, k, axis=0)
            jc = _ceiling_judge(x, rest, C_true, sig, cfg)
            out["ceiling_healthy_flagged"] += jc["candidate"] is not None
        for x in fls:
            if x["rotor"] is None:
                continue
            hh = history(base + [_result(x)], veh, cfg)
            last = hh["flights"][-1]
            _count(out["det"], str(x["f"]), x, last["flagged_motor"], last["finding"],
                   last["motors"][x["rotor"] - 1]["thrust_f"])
            j = judge(np.array(x["shares"]["share"]), np.array(x["shares"]["share_se"]), cal_pool, sig, cfg)
            _count(out["det_cal"], str(x["f"]), x, j["candidate"],
                   j["finding"][j["candidate"] - 1] if j["candidate"] else None, j["thrust_f"][x["rotor"] - 1])
            jc = _ceiling_judge(x, S, C_true, sig, cfg)
            _count(out["det_ceiling"], str(x["f"]), x, jc["candidate"],
                   jc["finding"][jc["candidate"] - 1] if jc["candidate"] else None, jc["thrust_f"][x["rotor"] - 1])
    out["ceiling_healthy"] = sum(1 for x in flights if x["rotor"] is None)
    return out


def _ceiling_judge(x: dict, S: np.ndarray, C_true: np.ndarray, sig: Signatures, cfg: HealthConfig) -> dict:
    """``judge`` with the frame's true spread in place of the estimated one, against the
    vehicle's mean as if it were known (the reference's own error left out)."""
    ref = Pool(S.mean(axis=0)[None, :], np.zeros((1, S.shape[1])))
    return judge(np.array(x["shares"]["share"]), np.array(x["shares"]["share_se"]), ref, sig,
                 replace(cfg, min_reference_flights=1), spread=C_true)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=list(range(216, 232)),
                    help="vehicles (default 216-231: held out, never used for a choice; 0-7 are the design "
                         "seeds; 100-107 and 200-215 were held out for earlier versions of the test)")
    ap.add_argument("--frames", nargs="+", default=list(FRAMES))
    ap.add_argument("--duration", type=float, default=240.0, help="flight length, s")
    ap.add_argument("--cg-sd", type=float, default=0.004, help="per-flight CG offset, 1 sigma in x and y, m")
    ap.add_argument("--cal", type=int, default=6, help="healthy flights in the calibration")
    ap.add_argument("--rates", default="25/10", help="gyro/servo Hz")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="one vehicle per frame, 60 s flights")
    ap.add_argument("--json", help="write the figures here")
    ap.add_argument("--cache", help="keep the measured flights in this pickle (re-judge without simulating)")
    a = ap.parse_args()
    if a.quick:
        a.seeds, a.duration = a.seeds[:1], 60.0
    g_hz, s_hz = (float(x) for x in a.rates.split("/"))
    jobs = []
    for frame in a.frames:
        n = frame_vehicle(frame).n_motors
        for vs in a.seeds:
            jobs += [(frame, vs, k, None, 1.0, a.duration, a.cg_sd, g_hz, s_hz) for k in range(N_HEALTHY)]
            k = N_HEALTHY
            for f in F_VALUES:
                for rotor in range(1, n + 1):
                    jobs.append((frame, vs, k, rotor, f, a.duration, a.cg_sd, g_hz, s_hz))
                    k += 1
    t0 = time.perf_counter()
    loaded = bool(a.cache and os.path.exists(a.cache))
    if loaded:
        import pickle
        with open(a.cache, "rb") as fh:
            flights = pickle.load(fh)
        a.seeds = sorted({f["vseed"] for f in flights})      # what the cache holds, not the flags
        if "duration" in flights[0]:
            a.duration, a.cg_sd, a.rates = flights[0]["duration"], flights[0]["cg_sd"], flights[0]["rates"]
        a.frames = [fr for fr in a.frames if any(f["frame"] == fr for f in flights)]
    else:
        flights = map_jobs(_fly, jobs, a.jobs)
    sim_s = time.perf_counter() - t0
    if a.cache and not os.path.exists(a.cache):
        import pickle
        with open(a.cache, "wb") as fh:
            pickle.dump(flights, fh)
    bad = [f for f in flights if f["shares"]["share"] is None]
    if bad:
        print(f"{len(bad)} flights without a share: {bad[0]['shares'].get('reason')}")
        flights = [f for f in flights if f["shares"]["share"] is not None]
    cfg = HealthConfig()
    print(f"motor history, {len(a.seeds)} vehicle(s) per frame (seeds {a.seeds[0]}..{a.seeds[-1]}), "
          f"{N_HEALTHY} healthy flights each ({a.cal} as calibration), {a.duration:g} s flights, "
          f"{a.rates} Hz, real-like variability, CG sd {1000 * a.cg_sd:g} mm per flight")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, python {sys.version.split()[0]}; "
          + (f"{len(flights)} flights from the cache {a.cache}" if loaded else
             f"{len(jobs)} flights simulated and measured in {sim_s:.0f} s ({a.jobs} processes)"))
    allres = {}
    for frame in a.frames:
        res = evaluate([f for f in flights if f["frame"] == frame], a.cal, cfg)
        allres[frame] = res
        sd = np.array(res["spread_sd"])
        print(f"\n{frame}: healthy flight-to-flight spread of a motor's share: sd {sd.min():.3f}-{sd.max():.3f} "
              f"(median {np.median(sd):.3f}); largest range over 8 flights (Omega^2 share) {np.median(res['range8']):.3f} median, "
              f"{max(res['range8']):.3f} max")
        td = np.array(res["thr_sd"])
        print(f"  in throttle share ((PWM - min) / range, as the real figures): sd {td.min():.3f}-{td.max():.3f} "
              f"(median {np.median(td):.3f}); range over 8 flights {np.median(res['thr_range8']):.3f} median, "
              f"{max(res['thr_range8']):.3f} max (real quad: up to ~0.08)")
        for title, det, nfa, nh in (
                ("history (calibration + earlier flights)", res["det"], res["healthy_flagged"], res["healthy"]),
                (f"calibration alone ({a.cal} flights, as analyze --vehicle CAL.toml)", res["det_cal"],
                 res["cal_healthy_flagged"], res["cal_healthy"]),
                ("ceiling (true spread, known mean)", res["det_ceiling"], res["ceiling_healthy_flagged"],
                 res["ceiling_healthy"])):
            print(f"  {title}: healthy flights flagged {nfa} of {nh} ({100 * nfa / max(nh, 1):.1f} %)"
                  + (f"; the calibration's own flights flagged {res['cal_self_flagged']} of {res['cal_self']}"
                     if det is res["det_cal"] else ""))
            for f, d in sorted(det.items()):
                med = f"{np.median(d['f']):.2f}" if d["f"] else "-"
                print(f"    f = {f}: damaged motor flagged weak {d['hit']} of {d['n']} ({100 * d['hit'] / d['n']:.0f} %), "
                      f"another motor flagged {d['wrong']}, median f of the flagged {med}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"seeds": a.seeds, "duration_s": a.duration, "cg_sd_m": a.cg_sd, "rates": a.rates,
                       "results": allres}, fh, indent=1)


if __name__ == "__main__":
    main()
