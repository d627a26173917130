"""``mavfdi analyze``: recorded logs -> verdict, JSON, figure and batch table.

Thin: argument checks and printing here; the work is
:func:`mavfdi.analysis.analyze_file` / :func:`mavfdi.analysis.analyze_many`.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from ..alerts import rotor_speed_line, trim_spread_line
from ..analysis import (WEAK_FROM_START, analyze_many, expand_inputs, table_paths, table_verdict, verdict_line,
                        write_table)
from ..cli import app
from ..errors import MavfdiError
from ..outputs import check_writable, write_json
from ..vehicle import load_vehicle

#: A single file larger than this gets a progress bar (on a terminal).
LONG_FILE_BYTES = 2_000_000


def _plot_paths(plot: Path, paths: list[Path]) -> dict:
    """One log: exactly ``plot``.  Several: ``<plot stem>-<log stem>.png`` beside ``plot``."""
    if len(paths) == 1:
        return {paths[0]: plot}
    out, used = {}, set()
    for p in paths:
        name = f"{plot.stem}-{p.stem}"
        k, cand = 1, name
        while cand in used:
            k += 1
            cand = f"{name}-{k}"
        used.add(cand)
        out[p] = plot.with_name(cand + (plot.suffix or ".png"))
    return out


def _is_pattern(item: str) -> bool:
    p = Path(item)
    return p.is_dir() or (not p.exists() and any(ch in item for ch in "*?["))


def _fmt_counts(d: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in d.items()) or "none"


def _echo_fit(line: str) -> None:
    """One report line; on a terminal, wrapped between words to its width (continuation
    lines indented), so an 80-column console stays readable.  Piped output keeps one
    line per item, for grep."""
    if not sys.stdout.isatty():
        typer.echo(line)
        return
    import shutil
    import textwrap
    width = max(40, shutil.get_terminal_size((100, 24)).columns)
    indent = len(line) - len(line.lstrip(" "))
    typer.echo(textwrap.fill(line, width=width, subsequent_indent=" " * (indent + 4),
                             break_long_words=False, break_on_hyphens=False) if len(line) > width else line)


def _print_one(res: dict) -> None:
    echo = _echo_fit
    if res.get("error"):
        return
    v = res["verdict"]
    veh = res.get("vehicle") or {}
    echo(f"{res['source']}: {res['duration_s']:.1f} s, vehicle {veh.get('name')} ({veh.get('detail') or veh.get('from')})"
         + (f", sysid {res['sysid']}" if res.get("sysid") is not None else ""))
    echo("  " + vehicle_line(veh))
    echo(f"  verdict: {verdict_line(res)}")
    if v.get("hint"):
        echo(f"  hint: {v['hint']}")
    rates = res.get("rates_hz") or {}
    echo(f"  gyro: {res.get('gyro_source') or 'none'} at {rates.get('gyro') or 0:.1f} Hz, "
         f"servo at {rates.get('servo') or 0:.1f} Hz, {res['samples']} steps")
    echo(f"  time: {res.get('time_source')}" + (f", {res['clock_resets']} clock reset(s)"
                                                  if res.get("clock_resets") else ""))
    echo(f"  skipped: {_fmt_counts(res.get('skipped') or {})}")
    if res.get("esc_overrides"):
        echo("  ESC from log: " + ", ".join(f"{k}={val:g}" for k, val in res["esc_overrides"].items()))
    echo(f"  status steps: {_fmt_counts(res.get('status_counts') or {})}")
    ts = veh.get("trim_spread")
    if ts:
        echo("  " + trim_spread_line(ts))
    rs = veh.get("rotor_speed")
    if rs:
        echo("  " + rotor_speed_line(rs, veh.get("esc_samples") or 0))
    alerts = res.get("alerts") or []
    if alerts:
        echo(f"  alerts ({len(alerts)}):")
        for a in alerts[:8]:
            echo(f"    {a['t_s']:8.3f} s  {a['severity']:8}  {a['text']}")
        if len(alerts) > 8:
            echo(f"    ... {len(alerts) - 8} more")
    else:
        echo("  alerts: none")
    for n in res.get("notes") or []:
        if not n.startswith("ESC values from the log's MOT_*"):  # shown above
            echo(f"  note: {n}")
    _print_motors(res)


def _print_motors(res: dict) -> None:
    """The per-motor health lines (one per motor, <= 80 columns) and why there is no finding."""
    from ..health import motor_line

    rows = res.get("motors") or []
    if not rows:
        return
    mh = res.get("motor_health") or {}
    typer.echo("  motors (share of the total command in steady flight):")
    for row in rows:
        typer.echo(motor_line(row))
    if mh.get("ambiguous"):
        pair = " or ".join(map(str, mh["ambiguous"]))
        typer.echo(f"  motors: motor {pair} weak: a step that either explains; inspect both")
    if mh.get("reason"):
        _echo_fit(f"  motors: {mh['reason']}")


def vehicle_line(veh: dict) -> str:
    """What the model of the vehicle is and where it came from, in one line."""
    hover = veh.get("hover") or "?"
    if veh.get("from") == "default":
        return (f"vehicle: the log declares no frame: analysed as the built-in default {veh.get('name')} "
                f"({veh.get('frame')}, {veh.get('motors')} motors; hover from {hover}); give --vehicle FILE")
    return f"vehicle: {veh.get('frame')}, {veh.get('motors')} motors, from {veh.get('from')}; hover from {hover}"


def _print_table(results: list[dict]) -> None:
    from rich.console import Console
    from rich.table import Table

    t = Table(title=f"{len(results)} logs", show_lines=False)
    # the log's name whole on one line where it fits (up to 28 characters); the verdict folds
    name_w = min(28, max([len(r.get("source") or "") for r in results] + [3]))
    for col in ("log", "verdict", "rotor", "f", "onset s", "gyro Hz", "servo Hz", "alerts", "skipped", "motors"):
        t.add_column(col, justify="left" if col in ("log", "verdict") else "right",
                     overflow="fold" if col in ("log", "verdict") else "ellipsis",
                     min_width=name_w if col == "log" else None)
    for r in results:
        v = r.get("verdict") or {}
        rates = r.get("rates_hz") or {}
        status = table_verdict(r) or ""
        if v.get("reason") and not r.get("error"):
            status += f": {v['reason']}"
        if status == WEAK_FROM_START:    # what the single analysis's verdict line says
            st = r["start_trim"]
            status += f": motor {st['motor']} (trim f = {st['f']:.2f})"
        t.add_row(r.get("source") or "", status,
                  "" if v.get("rotor") is None else str(v["rotor"]),
                  "" if v.get("f") is None else f"{v['f']:.2f}",
                  "" if v.get("onset_s") is None else f"{v['onset_s']:.2f}",
                  "" if rates.get("gyro") is None else f"{rates['gyro']:.1f}",
                  "" if rates.get("servo") is None else f"{rates['servo']:.1f}",
                  str(len(r.get("alerts") or [])), str(sum((r.get("skipped") or {}).values())),
                  _motors_cell(r))
    Console(width=max(100, int(os.environ.get("COLUMNS", "0") or 0))).print(t)


def _motors_cell(res: dict) -> str:
    """The batch table's motor-health cell: the weak or strong motor, "ok", or "unknown"."""
    rows = res.get("motors") or []
    if not rows:
        return ""
    odd = [f"{m['motor']} {m['finding']}" for m in rows if m["finding"] in ("weak", "strong")]
    if odd:
        return ", ".join(odd)
    return "ok" if all(m["finding"] == "ok" for m in rows) else "unknown"


def _with_progress(paths, jobs, vehicle, sysid, plots, force) -> list[dict]:
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    err = Console(stderr=True)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed:.0f}/{task.total:.0f}"),
                  TimeElapsedColumn(), TimeRemainingColumn(), console=err, transient=True) as prog:
        if len(paths) == 1:
            task = prog.add_task(f"analysing {paths[0].name}", total=100)

            def fprog(x: float) -> None:
                prog.update(task, completed=100 * x)

            return analyze_many(paths, 1, vehicle, sysid=sysid, plots=plots, force=force, file_progress=fprog)
        task = prog.add_task(f"analysing {len(paths)} logs ({jobs} jobs)", total=len(paths))

        def bprog(done: int, total: int, res: dict) -> None:
            prog.update(task, completed=done)

        return analyze_many(paths, jobs, vehicle, sysid=sysid, plots=plots, force=force, progress=bprog)


@app.command("analyze")
def analyze(
    files: Annotated[list[str], typer.Argument(
        help="Logs (.tlog, dataflash .bin, PX4 .ulg), directories (every .tlog/.bin/.ulg below) or glob patterns.",
        show_default=False)],
    vehicle: Annotated[str | None, typer.Option(
        "--vehicle", help="Built-in vehicle name or TOML file. Default: X.toml beside X.tlog, else the log's "
                          "frame parameters (FRAME_CLASS/FRAME_TYPE, SERVOn_FUNCTION, MOT_*), else quad-x-450; "
                          "a file's gaps are filled from the log's parameters.")] = None,
    json_out: Annotated[Path | None, typer.Option(
        "--json", help="Write the result JSON here: an object for one log file, a list for several or a directory/glob.")] = None,
    plot: Annotated[Path | None, typer.Option(
        "--plot", help="Write the analysis figure (PNG); with several logs, OUT-<log>.png each.")] = None,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Analyse this many logs in parallel processes.")] = 1,
    table: Annotated[Path | None, typer.Option(
        "--table", help="Write the batch summary table as OUT.csv and OUT.json.")] = None,
    sysid: Annotated[int | None, typer.Option("--sysid", min=1, max=255,
                                              help="Analyse this vehicle only (multi-vehicle logs).")] = None,
    history_out: Annotated[Path | None, typer.Option(
        "--history", help="Motor health across the flights: order them by log start time, judge each motor's "
                          "share against the calibration (--vehicle CAL.toml) and the vehicle's own recent "
                          "healthy flights, write the history JSON here. With --plot the figure is the "
                          "history (one line per motor over the flights).")] = None,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing --json/--plot/--table/--history files.")] = False,
) -> None:
    """Find which rotor lost thrust, and how much, in recorded logs.

    Prints a summary per log (verdict, rotor, f, onset, gyro source, rates,
    what was skipped, detector status counts).  Exit code 0 whether or not a
    fault was found; 2 when no input was usable.

    What it resolves: a real vehicle's trim wanders in healthy flight (motor
    efficiency, CG, battery, airspeed, yaw), typically by f = +/-0.03
    (1 sigma) over ~20 s. The detector learns how far this vehicle wanders and
    names only a change faster than that, or a loss beyond it. On such vehicles,
    at 200/50, 50/25 and 25/10 Hz (gyro/servo) alike: a loss of 25 % or more
    (f <= 0.75) is named in every flight, in 0.15-0.25 s (median); 20 % in
    95-100 % of flights, in 0.2-0.35 s; 15 % in about two thirds, sometimes
    seconds later; 10 % seldom. A loss that grows over tens of seconds reads
    as drift.
    """
    if vehicle is not None:
        load_vehicle(vehicle)  # fail early, one line, on a bad vehicle
    paths, bad_inputs = expand_inputs(files)
    # Refuse before any work if an output exists (and --force was not given).
    plots = _plot_paths(plot, paths) if (plot is not None and paths and history_out is None) else {}
    outs: list[Path] = []
    if history_out is not None:
        outs.append(history_out)
        if plot is not None:
            outs.append(plot)
    if json_out is not None:
        outs.append(json_out)
    if table is not None:
        outs += list(table_paths(table))
    outs += list(plots.values())
    seen = set()
    for o in outs:
        k = os.path.abspath(o)
        if k in seen:
            raise MavfdiError(f"two outputs would both be written to {o}; choose other names")
        seen.add(k)
        check_writable(o, force)

    # A list (and the batch table view) for several inputs or any directory / glob, even if it names one log.
    batch = len(files) > 1 or len(paths) + len(bad_inputs) > 1 or any(_is_pattern(f) for f in files)
    results: list[dict] = []
    if paths:
        long_file = any(p.is_file() and p.stat().st_size > LONG_FILE_BYTES for p in paths)
        # a progress bar only on a terminal (rich is imported only then: start-up counts)
        if sys.stderr.isatty() and (batch or long_file):
            results = _with_progress(paths, jobs, vehicle, sysid, plots, force)
        else:
            results = analyze_many(paths, jobs if len(paths) > 1 else 1, vehicle, sysid=sysid, plots=plots,
                                   force=force)
    results = bad_inputs + results  # inputs that named no log (empty dir, unmatched glob) first

    usable = [r for r in results if not r.get("error")]
    for r in results:
        if r.get("error"):
            typer.echo(f"mavfdi: {'warning' if usable else 'error'}: {r['error']}", err=True)
    if batch:
        _print_table(results)
        default = [r["source"] for r in usable if (r.get("vehicle") or {}).get("from") == "default"]
        if default:
            typer.echo(f"{len(default)} log(s) declare no frame and were analysed as the built-in default vehicle "
                       f"(give --vehicle FILE): {', '.join(default[:10])}" + (" ..." if len(default) > 10 else ""))
    else:
        for r in usable:
            _print_one(r)
    if json_out is not None:
        write_json(json_out, results if batch else results[0], force=force)
        typer.echo(f"wrote {json_out}")
    if table is not None:
        c, j = write_table(table, results, force=force)
        typer.echo(f"wrote {c} and {j}")
    for r in usable:
        if r.get("plot"):
            typer.echo(f"wrote {r['plot']}")
    if not usable:
        raise typer.Exit(2)
    if history_out is not None:
        _write_history(usable, vehicle, sysid, history_out, plot, force)


def _write_history(usable: list[dict], vehicle, sysid, out: Path, plot: Path | None, force: bool) -> None:
    from ..analysis import history_vehicle
    from ..health import history, history_lines, plot_history

    veh = history_vehicle(usable, vehicle, sysid)
    hist = history(usable, veh)
    for line in history_lines(hist):
        _echo_fit(line)
    write_json(out, hist, force=force)
    typer.echo(f"wrote {out}")
    if plot is not None:
        plot_history(hist, plot, force=force)
        typer.echo(f"wrote {plot}")

