"""``mavfdi selftest``: the loopback self-test over real UDP (see :mod:`mavfdi.selftest`)."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from ..cli import app
from ..errors import MavfdiError


@app.command("selftest")
def selftest(
    rotor: Annotated[int, typer.Option("--rotor", help="Motor to fail (1-based).")] = 3,
    f: Annotated[float, typer.Option("--f", help="Remaining thrust fraction of that motor.")] = 0.6,
    healthy: Annotated[float, typer.Option("--healthy", help="Healthy flight before the fault, s (>= 5).")] = 8.0,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the simulated flight.")] = 1,
    json_out: Annotated[bool, typer.Option("--json", metavar="", help="Print the result as one JSON object too.")] = False,
) -> None:
    """Fly the simulated vehicle against the monitor on 127.0.0.1 and check its alert.

    Starts the simulated vehicle and the monitor as separate processes on 127.0.0.1,
    injects a motor fault over MAVLink and checks the monitor's STATUSTEXT.

    PASS (exit 0) when no alert came during the healthy phase and, within 1 s of
    the fault, the monitor sent a CRITICAL STATUSTEXT naming the motor with
    |f - f_true| <= 0.05; FAIL (exit 1) otherwise, with the figures.
    """
    from ..selftest import run_selftest

    if not 5.0 <= healthy <= 20.0:
        raise MavfdiError("--healthy must be 5..20 s (the detector learns for ~3 s)")
    if not 1 <= rotor <= 4:
        raise MavfdiError("--rotor must be 1..4 (the built-in quad)")
    if not 0.0 <= f <= 0.85:
        raise MavfdiError("--f must be 0..0.85 (smaller losses are below the detection floor)")
    res = run_selftest(rotor=rotor, f_true=f, healthy_s=healthy, seed=seed, log=typer.echo)
    for line in res.lines():
        typer.echo(line)
    if json_out:
        typer.echo(json.dumps(res.to_json(), default=str))
    raise typer.Exit(0 if res.passed else 1)
