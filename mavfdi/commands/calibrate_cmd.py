"""``mavfdi calibrate``: healthy flights -> a calibrated vehicle file.

Thin: argument checks and printing here; the work is :mod:`mavfdi.calibration`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ..cli import app
from ..errors import MavfdiError


def _fmt_value(v) -> str:
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.4g}" for x in v) + "]"
    return f"{v:.4g}"


def print_table(table: dict, echo=typer.echo) -> None:
    """The calibration in a few lines: flights, identified values with 1-sigma, refusals."""
    for fl in table["flight"]:
        echo(f"  flight {fl['name']}: {fl['steady_s']:.1f} s steady, gyro {fl['gyro_hz']:.0f} Hz, "
             f"servo {fl['servo_hz']:.0f} Hz, sha256 {fl['sha256'][:12]}")
    for k, d in table["identified"].items():
        extra = ", ".join(f"{x} {d[x]}" for x in ("corr", "excitation", "from") if x in d)
        echo(f"  identified {k} = {_fmt_value(d['value'])} +- {_fmt_value(d['sigma'])}"
             + (f" ({extra})" if extra else ""))
    echo(f"  motor thrust per unit command (relative): {_fmt_value(table['motor_thrust'])}, "
         f"spread {_fmt_value(table['motor_trim_spread'])}")
    for k, why in table["not_identified"].items():
        echo(f"  {k.replace('_', ' ')} not identifiable: {why}")
    for line in share_lines(table):
        echo(line)


def share_lines(table: dict) -> list[str]:
    """The motor-health reference in a few lines: the shares, their flight-to-flight spread
    per motor, and, with fewer than three flights, that no history finding rests on it."""
    from ..health import HealthConfig

    rows = table.get("motor_share_flights") or []
    n_fl = len(table.get("flight") or [])
    if not rows:
        return [f"  motor shares: none measured (no flight had {HealthConfig().min_steady_s:g} s of steady "
                "flight windows): no motor-health reference"]
    out = [f"  motor shares (steady flight) over {len(rows)} of {n_fl} flight(s): "
           f"{_fmt_value(table['motor_share'])}",
           f"  flight-to-flight spread of each motor's share (1 sd): {_fmt_value(table['motor_share_spread'])}"]
    need = HealthConfig().min_reference_flights
    if len(rows) < need:
        out.append(f"  warning: {len(rows)} flight(s) cannot show how far a healthy flight's shares stand from "
                   f"the next: motor-health findings need {need} healthy flights; until then analyze reports "
                   "each motor's share and delta with finding 'unknown' (calibrate from more flights, or let "
                   "analyze --history add them)")
    return out


@app.command("calibrate")
def calibrate(
    flights: Annotated[Optional[list[Path]], typer.Argument(
        help="Healthy flights of one vehicle (.tlog, dataflash .bin or PX4 .ulg).", show_default=False)] = None,
    out: Annotated[Path, typer.Option("--out", help="Write the calibrated vehicle TOML here.")] = ...,
    vehicle: Annotated[Optional[str], typer.Option(
        "--vehicle", help="Base vehicle (built-in name or TOML file); default: as analyze resolves it "
                          "(X.toml beside the first log, else the built-in default).")] = None,
    connect: Annotated[Optional[str], typer.Option(
        "--connect", help="Record a live link instead of reading files, e.g. udpin:127.0.0.1:14551.")] = None,
    seconds: Annotated[float, typer.Option("--seconds", help="With --connect: how long to record, s, from the vehicle's first HEARTBEAT (it waits up to 30 s, or this long, for one).")] = 60.0,
    sysid: Annotated[Optional[int], typer.Option("--sysid", help="The vehicle on a multi-vehicle log or link.")] = None,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite an existing --out file.")] = False,
) -> None:
    """Calibrate a vehicle from healthy flights (trims, hover, effectiveness, lag).

    Identifies each motor's trim and the hover throttle and, where the data support
    them, per-axis effectiveness and motor lag.

    \b
    Writes the pinned vehicle TOML plus a [calibration] table (source flights and
    their sha256, each value with its 1-sigma uncertainty, fit quality, rates,
    date).  analyze, monitor and the MAVProxy module given that file size every
    motor against its calibration from take-off.  What the data cannot support is
    refused with a reason; a flight that is not healthy, too short or too still
    is an error and nothing is written.
    """
    from ..calibration import calibrate as run_calibration
    from ..calibration import calibrate_files, record_link, write_vehicle
    from ..outputs import check_writable
    from ..vehicle import load_vehicle

    check_writable(out, force)
    if connect is not None and flights:
        raise MavfdiError("give flight files or --connect, not both")
    if connect is None and not flights:
        raise MavfdiError("give one or more flight files (.tlog, .bin, .ulg) or --connect CONNECTION --seconds N")
    if connect is not None:
        base = load_vehicle(vehicle)
        if base.calibration is not None:
            from dataclasses import replace
            base = replace(base, calibration=None, source="file")
        typer.echo(f"recording {connect} for {seconds:g} s ...")
        fl = record_link(connect, seconds, base, sysid=sysid)
        veh, table = run_calibration([fl], base)
    else:
        veh, table = calibrate_files(flights, vehicle, sysid=sysid)
    write_vehicle(out, veh, force=force)
    typer.echo(f"wrote {out}: {veh.name} calibrated from {len(table['flight'])} flight(s)")
    print_table(table)
