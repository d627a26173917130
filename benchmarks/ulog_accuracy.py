"""PX4 ULog flights through `mavfdi analyze`: how fast and how exactly a motor loss is found.

    python benchmarks/ulog_accuracy.py                    # seeds 1 2, both rate pairs
    python benchmarks/ulog_accuracy.py --seeds 5 6 7 --jobs 2

Simulated PX4 logs (``simulate --out X.ulg``: vehicle_angular_velocity, actuator_motors,
vehicle_status, PX4's parameters) of a 24 s hover with an abrupt loss of f = 0, 0.3 or 0.6
on each rotor at 15 s, read back by the .ulg reader and analysed as a user would: the
simulator's default 450 quad with its vehicle file beside the log, and without it (the frame
and the hover from the log's PX4 parameters, the built-in rough model); and an "x500-like"
quad (``benchmarks/vehicles/x500-like.toml``: 2.0 kg, 0.25 m arms, other inertia and rotor
coefficients), analysed without its file: a vehicle the rough model knows nothing of.  Rate pairs: gyro 250 Hz with outputs at 250 Hz and at 10 Hz
(PX4's default logging rate for the outputs).

Prints per vehicle and rate pair: flights whose first CRITICAL names the faulted rotor with
none before the onset, the median and worst delay of that first CRITICAL, and the median and
worst |f-hat - f| of the verdict.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from mavfdi.analysis import analyze_file
from mavfdi.sim.plant import SimConfig
from mavfdi.sim.ulog import write_simulated_ulog
from mavfdi.vehicle import Vehicle, load_vehicle

X500_LIKE = Path(__file__).parent / "vehicles" / "x500-like.toml"
RATES = ((250.0, 250.0), (250.0, 10.0))
#: "+ file": analysed with the vehicle file beside the log (as the simulator writes it); else
#: without, from the log's PX4 parameters and the rough model
VEHICLES = ("quad-x-450 + file", "quad-x-450", "x500-like")
F_VALUES = (0.0, 0.3, 0.6)
ONSET_S, DURATION_S = 15.0, 24.0


def _vehicle(name: str) -> Vehicle:
    return load_vehicle(X500_LIKE if name == "x500-like" else None)


def one(case: tuple) -> dict:
    vname, gyro_hz, servo_hz, rotor, f, seed = case
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        veh = _vehicle(vname.removesuffix(" + file"))
        p = tmp / "flight.ulg"
        truth = write_simulated_ulog(p, veh, SimConfig(fault_rotor=rotor, fault_f=f, fault_onset_s=ONSET_S, seed=seed),
                                     DURATION_S, gyro_hz, servo_hz, vehicle_file=vname.endswith(" + file"))
        res = analyze_file(p)     # with X.toml beside the log when written: the vehicle file
    onset = truth["onset_s"]
    crit = [a for a in res["alerts"] if a["severity"] == "CRITICAL"]
    first = crit[0] if crit else None
    named = first is not None and first.get("rotor") == rotor and first["t_s"] >= onset
    v = res["verdict"]
    return {"vehicle": vname, "rates": (gyro_hz, servo_hz), "rotor": rotor, "f": f, "named": named,
            "delay": first["t_s"] - onset if first is not None else None,
            "f_err": abs(v["f"] - f) if v.get("rotor") == rotor and v.get("f") is not None else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--jobs", type=int, default=2)
    a = ap.parse_args(argv)
    cases = [(vn, g, s, r, f, seed) for vn in VEHICLES for g, s in RATES
             for seed in a.seeds for r in (1, 2, 3, 4) for f in F_VALUES]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.jobs) as ex:
        rows = list(ex.map(one, cases))
    print(f"PX4 ULog flights, seeds {a.seeds}, {len(rows)} flights in {time.perf_counter() - t0:.0f} s "
          f"({a.jobs} processes); loss at {ONSET_S:g} s of f = {', '.join(map(str, F_VALUES))} on each rotor")
    print(f"{'vehicle':<18} {'gyro/out Hz':>12} {'named':>8} {'delay median':>13} {'max':>7} {'|f̂-f| median':>14} {'max':>7}")
    for vn in VEHICLES:
        for g, s in RATES:
            sel = [x for x in rows if x["vehicle"] == vn and x["rates"] == (g, s)]
            d = [x["delay"] for x in sel if x["named"]]
            e = [x["f_err"] for x in sel if x["f_err"] is not None]
            print(f"{vn:<18} {f'{g:g}/{s:g}':>12} {sum(x['named'] for x in sel):>3}/{len(sel):<4} "
                  f"{statistics.median(d) if d else float('nan'):>13.3f} {max(d) if d else float('nan'):>7.3f} "
                  f"{statistics.median(e) if e else float('nan'):>14.3f} {max(e) if e else float('nan'):>7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
