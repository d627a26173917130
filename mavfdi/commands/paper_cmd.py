"""``mavfdi paper``: reproduce the paper's section 3."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ..cli import app
from ..errors import MavfdiError
from ..outputs import check_writable, write_json
from ..paper import CASES, run_case
from ..report import plot_paper_case
from ..tuning import Tuning
from ..vehicle import load_vehicle

FIGS = {
    "case1": {"errors": 2, "gains": 3, "residuals": 4, "f": 5},
    "case2": {"errors": "2b", "gains": "3b", "residuals": "4b", "f": 6},
    "case3": {"errors": "2c", "gains": "3c", "residuals": "4c", "f": "6b"},
}


@app.command("paper")
def paper(
    out: Annotated[Path, typer.Option("--out", help="Directory for paper.json and the PNG figures.")] = Path("paper-out"),
    seed: Annotated[int, typer.Option(help="Seed of the random disturbance |dM_i| < 0.15 N m.")] = 1,
    rate_hz: Annotated[float, typer.Option("--rate", help="Gyro sample rate, Hz.")] = 1000.0,
    paper_gains: Annotated[bool, typer.Option(
        "--paper-gains", metavar="", help="Use the paper's printed observer (delta = 0.01, lambda = 10, gains that only "
        "grow, a dead zone of 4 gyro-noise sigmas) instead of mavfdi's. Its eq (14) then keeps l near lambda/2 = "
        "5 rad/s^3, the most w can move per second, and the adaptation hardly raises it, so the 20 % loss of "
        "case 1 takes ~1.5 s to detect instead of ~0.11 s.")] = False,
    no_plots: Annotated[bool, typer.Option("--no-plots", metavar="", help="Write paper.json only.")] = False,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing files in --out.")] = False,
) -> None:
    """Reproduce section 3 of Gong et al. 2020 on the Table 1 vehicle, open loop.

    \b
    Case 1: rotor 1 keeps f1 = 0.8 of its thrust from t = 4 s (paper Figs 2-5).
    Case 2: rotor 2 keeps f2 = 0.5 from t = 4 s (paper Fig 6).
    Case 3: rotor 1 is lost entirely (f1 = 0) from t = 4 s.

    Each runs 10 s with omega0 = (0.4, 0.4, 0.3) rad/s, all rotors at hover
    speed, no controller, and a seeded band-limited disturbance bounded by
    0.15 N m per axis.  Writes OUT/paper.json ({"cases": [{name, rotor, f_true,
    f_est, others_est, detect_delay_s}, ...]}, f_est averaged over the last 2 s)
    and PNG figures in the paper's layout (each marks the fault onset), and
    prints a table.
    """
    if rate_hz < 10 or rate_hz > 10000:
        raise MavfdiError("--rate must be between 10 and 10000 Hz")
    if out.exists() and not out.is_dir():
        raise MavfdiError(f"--out {out} exists and is not a directory")
    out.mkdir(parents=True, exist_ok=True)
    check_writable(out / "paper.json", force)
    tuning = Tuning().paper_gains() if paper_gains else Tuning()
    vehicle = load_vehicle("paper")
    records = []
    typer.echo(f"{'case':6} {'rotor':>5} {'f_true':>6} {'f_est':>6} {'others_est':>22} {'delay_s':>8}")
    for case in CASES:
        res = run_case(case, vehicle=vehicle, tuning=tuning, seed=seed, rate_hz=rate_hz)
        rec = res["record"]
        records.append(rec)
        delay = "none" if rec["detect_delay_s"] is None else f"{rec['detect_delay_s']:.3f}"
        others = ", ".join(f"{x:.3f}" for x in rec["others_est"])
        typer.echo(f"{rec['name']:6} {rec['rotor']:5d} {rec['f_true']:6.2f} {rec['f_est']:6.3f} {others:>22} {delay:>8}")
        if not no_plots:
            plot_paper_case(res, out, FIGS[case.name], tuning.z_threshold, force=force)
    doc = {
        "cases": records,
        "vehicle": vehicle.name,
        "seed": seed,
        "rate_hz": rate_hz,
        "tuning": {"delta": tuning.delta, "lam": tuning.lam, "eta_bar": tuning.eta_bar,
                   "eta_bar_nm": tuning.eta_bar_nm, "dead_zone_rad_s": [float(x) for x in tuning.dead_zone(vehicle.J)],
                   "eta_max": tuning.eta_max, "eta_decay_per_s": tuning.eta_decay_per_s,
                   "paper_gains": paper_gains},
    }
    write_json(out / "paper.json", doc, force=force)
    typer.echo(f"wrote {out / 'paper.json'}" + ("" if no_plots else " and figures"))
