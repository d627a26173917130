"""The ``mavfdi`` command line: thin typer commands over the library.

Each command lives in :mod:`mavfdi.commands` and registers itself here.  Any
:class:`~mavfdi.errors.MavfdiError` becomes one line on stderr and exit code 2;
an unexpected exception is a bug, reported in one line with exit code 3 (set
``MAVFDI_DEBUG=1`` for the traceback).
"""

from __future__ import annotations

import importlib
import os
import sys

import typer
from typer.core import TyperCommand, TyperGroup

from .errors import MavfdiError


def _plain_help(opt):
    if opt is not None:
        opt.metavar = ""      # --help is a flag: no "<bool>" beside it
    return opt


class _Command(TyperCommand):
    def get_help_option(self, ctx):
        return _plain_help(super().get_help_option(ctx))


class _Group(TyperGroup):
    def get_help_option(self, ctx):
        return _plain_help(super().get_help_option(ctx))


app = typer.Typer(
    name="mavfdi",
    help="Detect and size rotor thrust loss from MAVLink gyro and motor-command telemetry.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    cls=_Group,
)


@app.callback()
def _root() -> None:
    """Detect and size rotor thrust loss from MAVLink gyro and motor-command telemetry.

    Attach to a live link (monitor), analyse recorded .tlog/.bin logs (analyze),
    calibrate a vehicle from healthy flights (calibrate), simulate a vehicle
    (simulate), check the whole chain on loopback (selftest), or reproduce the
    paper (paper).
    """


def _register() -> None:
    # Each module adds its commands to ``app`` on import (in this order in --help).
    for mod in ("paper_cmd", "simulate_cmd", "analyze_cmd", "calibrate_cmd", "monitor_cmd", "selftest_cmd", "bench_cmd"):
        importlib.import_module(f"mavfdi.commands.{mod}")
    _plain_help_everywhere(app)


def _plain_help_everywhere(t: typer.Typer) -> None:
    for c in t.registered_commands:
        c.cls = _Command
    for g in t.registered_groups:
        g.typer_instance.info.cls = _Group
        _plain_help_everywhere(g.typer_instance)


def main(argv: list[str] | None = None) -> None:
    """Console-script entry point."""
    _register()
    try:
        app(args=argv, standalone_mode=True)
    except MavfdiError as exc:
        typer.echo(f"mavfdi: error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("mavfdi: interrupted", err=True)
        sys.exit(130)
    except Exception as exc:  # a bug: still one line unless debugging
        if os.environ.get("MAVFDI_DEBUG"):
            raise
        typer.echo(f"mavfdi: internal error: {type(exc).__name__}: {exc} (set MAVFDI_DEBUG=1 for details)", err=True)
        sys.exit(3)
