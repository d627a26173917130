"""``mavfdi bench``: the accuracy benchmark against the baselines, and the throughput measurement.

Thin: the work is :func:`mavfdi.bench_suite.run_accuracy` / :func:`mavfdi.bench_suite.markdown` and
:func:`mavfdi.throughput.run_throughput`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from ..cli import app
from ..errors import MavfdiError
from ..outputs import check_writable, write_json, write_text

bench_app = typer.Typer(help="Benchmarks: accuracy against baselines (Monte Carlo over the simulator), throughput.",
                        no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("accuracy")
def accuracy(
    quick: Annotated[bool, typer.Option("--quick", metavar="", help="Smaller subset (< 5 min on 2 cores).")] = False,
    long: Annotated[bool, typer.Option("--long", metavar="", help="10 h of fault-free flight instead of 1 h.")] = False,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the pinned JSON here.")] = None,
    markdown_out: Annotated[Path | None, typer.Option("--markdown", help="Write the report as Markdown here.")] = None,
    seed: Annotated[int, typer.Option(help="Seed of the evaluation set.")] = 0,
    jobs: Annotated[int, typer.Option("--jobs", "-j", min=1, help="Worker processes.")] = 2,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite existing outputs.")] = False,
    real_like: Annotated[bool, typer.Option(
        "--real-like/--no-real-like", metavar="",
        help="Also fly vehicles whose trim wanders as real ones do (the simulator's real-like variability): "
             "false CRITICALs per hour at 200/50, 50/25 and 25/10 Hz, and abrupt losses f = 0-0.7 on every "
             "rotor of a quad and a hexa (10 fault-free hours per rate pair with --long).")] = True,
) -> None:
    """Seeded Monte Carlo: adaptive STW ESO vs linear ESO vs fixed-gain STW ESO, same isolation stage."""
    from ..bench_suite import markdown, run_accuracy

    if quick and long:
        raise MavfdiError("--quick and --long exclude each other")
    for p in (json_out, markdown_out):
        if p is not None:
            check_writable(p, force)

    def progress(i: int, n: int) -> None:
        if i == n or i % 10 == 0:
            typer.echo(f"  {i}/{n} flights", err=True)

    report = run_accuracy(quick=quick, long=long, seed=seed, jobs=jobs, progress=progress, real_like=real_like)
    md = markdown(report)
    typer.echo(md)
    if json_out is not None:
        write_json(json_out, report, force)
        typer.echo(f"wrote {json_out}", err=True)
    if markdown_out is not None:
        write_text(markdown_out, md, force)
        typer.echo(f"wrote {markdown_out}", err=True)


@bench_app.command("throughput")
def throughput(
    minutes: Annotated[list[float] | None, typer.Option(
        "--minutes", help="Length of a synthetic log, min (repeat for several, e.g. --minutes 10 --minutes 60).")] = None,
    repeats: Annotated[int, typer.Option(help="Repetitions (medians are reported).")] = 3,
    reboot: Annotated[bool, typer.Option("--reboot/--no-reboot",
                                         help="Also time a log of the first length with a mid-flight reboot.")] = True,
    cache_dir: Annotated[Path | None, typer.Option(
        "--cache-dir", help="Where the synthetic logs are kept (default ~/.cache/mavfdi).")] = None,
    json_out: Annotated[Path | None, typer.Option("--json", help="Write the figures here.")] = None,
    force: Annotated[bool, typer.Option("--force", metavar="", help="Overwrite an existing --json.")] = False,
) -> None:
    """Time `mavfdi analyze` (as a process, and in-process) against a bare pymavlink read of the same logs."""
    from ..throughput import run_throughput, summary_lines

    minutes = minutes or [10.0]
    if not all(m > 0 for m in minutes) or repeats < 1:
        raise MavfdiError("--minutes must be > 0 and --repeats >= 1")
    if json_out is not None:
        check_writable(json_out, force)
    r = run_throughput(minutes=minutes, repeats=repeats, cache_dir=cache_dir, reboot=reboot,
                       progress=lambda s: typer.echo(s, err=True))
    for line in summary_lines(r):
        typer.echo(line)
    if json_out is not None:
        write_json(json_out, r, force=force)
        typer.echo(f"wrote {json_out}")
