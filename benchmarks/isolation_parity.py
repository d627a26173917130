"""Bit-exact parity of the detector against a recorded reference.

Flies a varied set of simulated flights (quad X and +, hexa, octa, coaxial octa-quad, the rough default
model, a calibrated vehicle; step losses, slow ramps, a total loss, command faults,
real-like variability, 25/10 Hz rates, packet loss and jitter, fault-free flights)
through :class:`mavfdi.monitor.Detector` and records, per flight, every alert (time,
motor, severity, text, f), the final f-hat and z, and SHA-256 digests of the input
arrays, of the whole per-step history and of the final state record.  Floats are
stored as ``float.hex`` so that equality is bit-for-bit.  Some flights also run
sample by sample (the live path) and must match the batch path exactly; one runs the
isolation stage alone (:class:`mavfdi.isolation.Isolator`) on synthetic residuals.

A refactoring of the compiled steps that is meant to leave behaviour unchanged is
checked by ``python benchmarks/isolation_parity.py`` (compares with the reference,
exit 1 on any difference); ``--write`` records a new reference.  The reference is
``benchmarks/results/isolation-parity.json``.  Takes about a minute on 2 cores once
the compiled code is cached.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))

from mavfdi.monitor import Detector  # noqa: E402
from mavfdi.samples import ParamSample, SampleArrays  # noqa: E402
from mavfdi.sim.frames import frame_vehicle  # noqa: E402
from mavfdi.sim.plant import SimConfig, simulate_flight, with_variability  # noqa: E402
from mavfdi.tuning import Tuning  # noqa: E402
from mavfdi.vehicle import load_vehicle, vehicle_from_dict  # noqa: E402

REFERENCE = HERE / "results" / "isolation-parity.json"

#: name -> (vehicle spec, SimConfig fields, duration s, gyro Hz, servo Hz, jitter s, loss,
#: variability preset or None, also run sample by sample)
FLIGHTS = {
    "quad-x healthy hover": ("quad-x-450", {}, 40.0, 200.0, 50.0, 0.0, 0.0, None, True),
    "quad-x m2 f0.6 moderate": ("quad-x-450", dict(fault_rotor=2, fault_f=0.6, fault_onset_s=20.0,
                                                   manoeuvre="moderate"), 40.0, 200.0, 50.0, 0.0, 0.0, None, True),
    "quad-x m3 ramp to 0.8": ("quad-x-450", dict(fault_rotor=3, fault_f=0.8, fault_onset_s=15.0, fault_ramp_s=12.0),
                              50.0, 200.0, 50.0, 0.0, 0.0, None, False),
    "quad-x m1 total loss aggressive": ("quad-x-450", dict(fault_rotor=1, fault_f=0.0, fault_onset_s=18.0,
                                                           manoeuvre="aggressive"), 24.0, 200.0, 50.0, 0.0, 0.0,
                                        None, True),
    "quad-x real-like healthy": ("quad-x-450", dict(manoeuvre="moderate"), 60.0, 200.0, 50.0, 0.0, 0.0,
                                 "real-like", False),
    "quad-x real-like m4 f0.75": ("quad-x-450", dict(fault_rotor=4, fault_f=0.75, fault_onset_s=30.0), 45.0,
                                  200.0, 50.0, 0.0, 0.0, "real-like", False),
    "quad-x 25/10 Hz m2 f0.5": ("quad-x-450", dict(fault_rotor=2, fault_f=0.5, fault_onset_s=20.0,
                                                   manoeuvre="moderate"), 35.0, 25.0, 10.0, 0.0, 0.0, None, True),
    "quad-x 25/10 Hz real-like healthy": ("quad-x-450", dict(manoeuvre="moderate"), 60.0, 25.0, 10.0, 0.0, 0.0,
                                          "real-like", False),
    "quad-x loss+jitter m1 f0.6": ("quad-x-450", dict(fault_rotor=1, fault_f=0.6, fault_onset_s=20.0,
                                                      manoeuvre="aggressive"), 35.0, 200.0, 50.0, 0.002, 0.05,
                                   None, True),
    "quad-x sag cg mismatch m2 ramp 0.7": ("quad-x-450", dict(fault_rotor=2, fault_f=0.7, fault_onset_s=20.0,
                                                              fault_ramp_s=5.0, battery_sag=0.1,
                                                              battery_duration_s=40.0, mismatch=True,
                                                              cg_offset_m=(0.006, -0.004, 0.0)),
                                           40.0, 100.0, 50.0, 0.0, 0.0, None, False),
    "default (rough) real-like m1 f0.6": (None, dict(fault_rotor=1, fault_f=0.6, fault_onset_s=25.0,
                                                     manoeuvre="moderate"), 40.0, 200.0, 50.0, 0.0, 0.0,
                                          "real-like", True),
    "default (rough) healthy moderate": (None, dict(manoeuvre="moderate"), 40.0, 200.0, 50.0, 0.0, 0.0, None, False),
    "quad-plus m3 f0.7": ("quad-plus-450", dict(fault_rotor=3, fault_f=0.7, fault_onset_s=20.0), 35.0, 200.0, 50.0,
                          0.0, 0.0, None, False),
    "hexa-x m4 f0.5 moderate": ("hexa-x", dict(fault_rotor=4, fault_f=0.5, fault_onset_s=20.0, manoeuvre="moderate"),
                                35.0, 200.0, 50.0, 0.0, 0.0, None, False),
    "hexa-x real-like healthy aggressive": ("hexa-x", dict(manoeuvre="aggressive"), 40.0, 200.0, 50.0, 0.0, 0.0,
                                            "real-like", False),
    "octa-x 25/10 Hz m6 f0.7": ("octa-x", dict(fault_rotor=6, fault_f=0.7, fault_onset_s=20.0), 35.0, 25.0, 10.0,
                                0.0, 0.0, None, False),
    "octa-x m2 ramp to 0.6 moderate": ("octa-x", dict(fault_rotor=2, fault_f=0.6, fault_onset_s=15.0,
                                                      fault_ramp_s=8.0, manoeuvre="moderate"), 35.0, 200.0, 50.0,
                                       0.0, 0.0, None, False),
    "octa-quad-x real-like m3 f0.6 (coaxial: ambiguous)": ("octa-quad-x", dict(fault_rotor=3, fault_f=0.6,
                                                                              fault_onset_s=20.0), 35.0, 200.0,
                                                           50.0, 0.0, 0.0, "real-like", True),
    "octa-quad-x real-like m2 total loss": ("octa-quad-x", dict(fault_rotor=2, fault_f=0.0, fault_onset_s=20.0,
                                                                manoeuvre="moderate"), 30.0, 200.0, 50.0, 0.0, 0.0,
                                            "real-like", False),
    "quad-x m2 output removed (param)": ("quad-x-450", dict(fault_rotor=2, fault_f=0.0, fault_onset_s=20.0,
                                                            fault_kind="output_removed"), 30.0, 200.0, 50.0, 0.0,
                                         0.0, None, True),
    "quad-x m3 output stuck": ("quad-x-450", dict(fault_rotor=3, fault_f=0.0, fault_onset_s=20.0,
                                                  fault_kind="output_stuck", manoeuvre="moderate"), 30.0, 200.0,
                               50.0, 0.0, 0.0, None, False),
    "quad-x m4 output removed saturating": ("quad-x-450", dict(fault_rotor=4, fault_f=0.0, fault_onset_s=20.0,
                                                               fault_kind="output_removed", mixer="saturating"),
                                            30.0, 25.0, 10.0, 0.0, 0.0, None, False),
}


def _hex(x) -> str:
    return float(x).hex()


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _vehicle(spec):
    return load_vehicle(None) if spec is None else frame_vehicle(spec)


def _fly(vehicle, cfg_kw, duration, gyro_hz, servo_hz, jitter, loss, variability, seed):
    cfg = SimConfig(seed=seed, **cfg_kw)
    if variability:
        cfg = with_variability(cfg, variability)
    r = simulate_flight(vehicle, cfg, duration_s=duration, gyro_rate_hz=gyro_hz, servo_rate_hz=servo_hz,
                        jitter_s=jitter, loss=loss)
    a = SampleArrays(r.gyro_t, r.gyro, r.servo_t, r.servo)
    if cfg.fault_kind == "output_removed" and cfg.mixer == "ardupilot":
        # the parameter stream shows the reassignment
        a.events = [ParamSample(cfg.fault_onset_s, f"SERVO{vehicle.motors[cfg.fault_rotor - 1].servo}_FUNCTION",
                                1.0)]
    return a


def _record(det: Detector, a: SampleArrays) -> dict:
    h = det.history.arrays()
    rows = np.column_stack([h["t_s"], h["status"], h["rotor"], h["z"], h["f_sigma"], h["f_hat"], h["w"], h["k"],
                            h["l"], h["eps"], h["z_axis"], h["alt_rotor"]])
    last = det.last
    return {
        "input_sha256": _digest(a.gyro_t, a.gyro, a.servo_t, a.servo),
        "steps": int(det.n_steps),
        "alerts": [[_hex(x.t_s), x.rotor, x.severity, x.text, None if x.f is None else _hex(x.f),
                    None if x.pwm_us is None else _hex(x.pwm_us)] for x in det.alerts],
        "final_status": last.status.value if last else None,
        "final_f_hat": [_hex(v) for v in last.f_hat] if last else None,
        "final_z": _hex(last.z) if last else None,
        "history_sha256": _digest(rows),
        "state_sha256": _digest(det._s),
        "start_trim": det.start_trim,
        "trim_spread": det.trim_spread,
    }


def _calibrated_flights(out: dict, live: bool) -> None:
    """A vehicle calibrated from two healthy flights, then a loss on it."""
    from mavfdi.calibration import calibrate_arrays
    base = load_vehicle("quad-x-450")
    cg = dict(cg_offset_m=(0.004, -0.003, 0.0))
    flights = [_fly(base, dict(cg, manoeuvre="moderate"), 25.0, 100.0, 50.0, 0.0, 0.0, None, 901 + k)
               for k in range(2)]
    cal = calibrate_arrays(flights, base, names=["c1", "c2"], date="2025-01-01T00:00:00Z")
    veh = vehicle_from_dict(tomllib.loads(cal["vehicle_toml"]), source="calibrated")
    out["calibration vehicle_toml sha256"] = hashlib.sha256(cal["vehicle_toml"].encode()).hexdigest()
    a = _fly(veh, dict(cg, fault_rotor=3, fault_f=0.7, fault_onset_s=20.0), 35.0, 200.0, 50.0, 0.0, 0.0, None, 903)
    out["calibrated quad-x m3 f0.7"] = _run(veh, a, live)


def _run(veh, a: SampleArrays, live: bool) -> dict:
    det = Detector(veh).run_arrays(a)
    rec = _record(det, a)
    if live:
        d2 = Detector(veh).run(a.iter_samples())
        rec_live = _record(d2, a)
        if rec_live != rec:
            rec["live_differs_from_batch"] = True
    return rec


def _isolator_only() -> dict:
    """The isolation stage alone on synthetic residuals with a slow offset and a loss."""
    from mavfdi.isolation import Isolator
    veh = load_vehicle("quad-x-450")
    iso = Isolator(veh, Tuning())
    u_h = veh.hover_omega2()
    rng = np.random.default_rng(5)
    out = []
    for k in range(200 * 40):
        u = np.full(4, u_h) * (1.0 + 0.05 * np.sin(0.002 * k + np.arange(4)))
        if k > 200 * 25:
            u[1] *= 1.1
        col = veh.B[:, 1] * u[1]
        jw = veh.B @ np.zeros(4) + rng.normal(0, 0.02, 3) - (0.3 * col if k > 200 * 25 else 0.0)
        res = iso.update(0.005, jw, u, veh.B @ u, rng.normal(0, 0.05, 3))
        if k % 50 == 0:
            out.append([res.status.value, res.rotor, res.alt_rotor, _hex(res.z), [_hex(v) for v in res.f_hat],
                        _hex(res.f_sigma)])
    return {"trace_sha256": hashlib.sha256(json.dumps(out).encode()).hexdigest(), "last": out[-1],
            "state_sha256": _digest(iso._s)}


#: Each flight of FLIGHTS is flown with this many seeds (the first also sample by sample when
#: the flight asks for it).
SEEDS_PER_FLIGHT = 3


def run() -> dict:
    out: dict = {}
    for k, (base, (spec, kw, dur, g, s, jit, loss, var, live)) in enumerate(FLIGHTS.items()):
        for rep in range(SEEDS_PER_FLIGHT):
            name = f"{base} #{rep + 1}"
            veh = _vehicle(spec)
            if spec == "quad-x-450" and kw.get("fault_kind", "thrust") == "thrust":
                veh = replace(veh, time_constant_s=0.03)      # a lag the vehicle file and the plant share
            a = _fly(veh, kw, dur, g, s, jit, loss, var, 101 + k + 1000 * rep)
            t0 = time.perf_counter()
            out[name] = _run(veh, a, live and rep == 0)
            print(f"{name:>40}: {out[name]['steps']:6d} steps, {len(out[name]['alerts']):3d} alerts, "
                  f"{time.perf_counter() - t0:5.1f} s", file=sys.stderr, flush=True)
    _calibrated_flights(out, live=True)
    out["isolator alone"] = _isolator_only()
    return out


def compare(ref: dict, now: dict) -> list[str]:
    diffs = []
    for k in sorted(set(ref) | set(now)):
        if k not in now or k not in ref:
            diffs.append(f"{k}: only in {'reference' if k in ref else 'this run'}")
        elif ref[k] != now[k]:
            if isinstance(ref[k], dict):
                bad = [f for f in sorted(set(ref[k]) | set(now[k])) if ref[k].get(f) != now[k].get(f)]
                diffs.append(f"{k}: differs in {', '.join(bad)}")
            else:
                diffs.append(f"{k}: differs")
        elif isinstance(now[k], dict) and now[k].get("live_differs_from_batch"):
            diffs.append(f"{k}: the live path differs from the batch path")
    return diffs


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true", help="record this run as the reference")
    ap.add_argument("--reference", default=str(REFERENCE))
    args = ap.parse_args()
    t0 = time.perf_counter()
    now = run()
    ref_path = Path(args.reference)
    if args.write:
        ref_path.parent.mkdir(parents=True, exist_ok=True)
        ref_path.write_text(json.dumps(now, indent=1, sort_keys=True) + "\n")
        print(f"reference written: {ref_path} ({len(now)} entries, {time.perf_counter() - t0:.0f} s)")
        sys.exit(0)
    ref = json.loads(ref_path.read_text())
    diffs = compare(ref, json.loads(json.dumps(now)))
    n_alerts = sum(len(v.get("alerts", [])) for v in now.values() if isinstance(v, dict))
    if diffs:
        print("DIFFERENT from the reference:\n  " + "\n  ".join(diffs))
        sys.exit(1)
    print(f"identical to the reference: {len(now)} entries, {n_alerts} alerts, every history, final state "
          f"and estimate bit for bit ({time.perf_counter() - t0:.0f} s)")
