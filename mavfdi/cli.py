"""The ``mavfdi`` command line: thin typer commands over the library.

Each command lives in :mod:`mavfdi.commands` and registers itself here.  Any
:class:`~mavfdi.errors.MavfdiError` becomes one line on stderr and exit code 2;
an unexpected exception is a bug, reported in one line with exit code 3 (set
``MAVFDI_DEBUG=1`` for the traceback).
"""

from __future__ import annotations

import contextlib
import importlib
import inspect
import os
import sys

import typer
from typer.core import TyperCommand, TyperGroup

from .errors import MavfdiError


def _plain_help(opt):
    if opt is not None:
        opt.metavar = ""      # --help is a flag: no "<bool>" beside it
    return opt


def _as_written(text: str | None, reflow: bool) -> str | None:
    """Help text as its author wrote it, for typer's rich help: ``[...]`` (a TOML table,
    an optional argument) escaped so rich does not take it for markup and drop it; with
    ``reflow``, each paragraph's line breaks joined (rich then wraps it to the terminal
    instead of breaking a long source line short), except a ``\\b`` paragraph's, whose
    lines stand as written (click's convention)."""
    if not text:
        return text
    from rich.markup import escape

    if reflow:
        paras = []
        for para in inspect.cleandoc(text).partition("\f")[0].split("\n\n"):
            if para.startswith("\b"):
                paras.append(para[1:].strip("\n"))
            else:
                paras.append(" ".join(para.split()))
        text = "\n\n".join(paras)
    return escape(text)


@contextlib.contextmanager
def _written_help(cmd):
    """``cmd``'s help and its parameters' help as written (:func:`_as_written`) while its
    help is formatted."""
    saved = (cmd.help, [getattr(p, "help", None) for p in cmd.params])
    cmd.help = _as_written(cmd.help, reflow=True)
    for p in cmd.params:
        if getattr(p, "help", None):
            p.help = _as_written(p.help, reflow=False)
    try:
        yield
    finally:
        cmd.help = saved[0]
        for p, h in zip(cmd.params, saved[1]):
            if h is not None:
                p.help = h


class _Command(TyperCommand):
    def get_help_option(self, ctx):
        return _plain_help(super().get_help_option(ctx))

    def format_help(self, ctx, formatter):
        with _written_help(self):
            return super().format_help(ctx, formatter)


class _Group(TyperGroup):
    def get_help_option(self, ctx):
        return _plain_help(super().get_help_option(ctx))

    def format_help(self, ctx, formatter):
        with _written_help(self):
            return super().format_help(ctx, formatter)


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

    Attach to a live link (monitor), analyse recorded .tlog/.bin/.ulg logs (analyze),
    calibrate a vehicle from healthy flights (calibrate), simulate a vehicle
    (simulate), check the whole chain on loopback (selftest), or reproduce the
    paper (paper).
    """


#: command name -> the module that adds it to ``app`` on import (in this order in --help)
COMMAND_MODULES = {"paper": "paper_cmd", "simulate": "simulate_cmd", "analyze": "analyze_cmd",
                   "calibrate": "calibrate_cmd", "monitor": "monitor_cmd", "selftest": "selftest_cmd", "bench": "bench_cmd"}


def _register(only: str | None = None) -> None:
    """Import the command modules: all of them, or with ``only`` just that command's
    (a command's start-up then pays for no other command's imports)."""
    mods = [COMMAND_MODULES[only]] if only in COMMAND_MODULES else COMMAND_MODULES.values()
    for mod in mods:
        importlib.import_module(f"mavfdi.commands.{mod}")
    _plain_help_everywhere(app)


def _command_in(argv: list[str]) -> str | None:
    """The command a command line names (its first word; the root takes no options
    but --help), or None: then every command is registered, for the root's help and
    its "no such command" message."""
    first = next((a for a in argv if not a.startswith("-")), None)
    return first if first in COMMAND_MODULES and argv and argv[0] == first else None


def _plain_help_everywhere(t: typer.Typer) -> None:
    for c in t.registered_commands:
        c.cls = _Command
    for g in t.registered_groups:
        g.typer_instance.info.cls = _Group
        _plain_help_everywhere(g.typer_instance)


def main(argv: list[str] | None = None) -> None:
    """Run one command (``argv``, default the process's); ends with SystemExit, as a
    command line does.  :func:`console_main` is the process's entry point."""
    _register(_command_in(sys.argv[1:] if argv is None else list(argv)))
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


def console_main() -> None:
    """The ``mavfdi`` command and ``python -m mavfdi``: :func:`main`, then out of the
    process without the interpreter's teardown.  By then every output is written and
    closed and every worker pool joined; what is left is freeing the analysis's arrays
    and unloading numba, which took 0.25-0.35 s after a 60-minute log (a tenth of
    ``mavfdi analyze``'s time) and does nothing for the user.  Standard output and
    error are flushed first; the exit code is main's."""
    code = 0
    try:
        main()
    except SystemExit as exc:
        if isinstance(exc.code, str):
            sys.stderr.write(exc.code + "\n")
            code = 1
        else:
            code = exc.code or 0
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):   # a closed pipe: nothing more can reach it
            pass
    os._exit(code)
