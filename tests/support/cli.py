"""The ``mavfdi`` command line run inside the test process, as a child would run it.

A command that reads and writes files gives the same exit code, standard output and
standard error here as in a ``python -m mavfdi`` child: :func:`mavfdi.cli.main` is
what the child runs, and here too its output goes to a stream that is not a terminal,
its working directory and environment are the ones given, the program is named as
``python -m mavfdi`` names it (in usage lines), and Python's warnings are
printed to its standard error under an interpreter's default filters (not collected
by pytest), so "one line on stderr" means the same in both.  What a child adds is
interpreter start-up and loading the compiled code again, 1-2 s a call, which the
tests that run a command many times do not need.

The tests about the process itself (start-up imports, the console script, signals,
live links, a terminal) still start real processes; they are marked ``e2e``.
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import types
import warnings
from pathlib import Path


@contextlib.contextmanager
def _environ(env: dict | None):
    if env is None:
        yield
        return
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


@contextlib.contextmanager
def _fresh_interpreter_warnings():
    """Warnings as a new interpreter shows them: its default filters, printed to sys.stderr."""
    with warnings.catch_warnings():
        warnings.resetwarnings()
        warnings.filterwarnings("default", category=DeprecationWarning, module="__main__")
        for cat in (DeprecationWarning, PendingDeprecationWarning, ImportWarning, ResourceWarning):
            warnings.filterwarnings("ignore", category=cat)
        warnings.showwarning = warnings._showwarning_orig
        yield


@contextlib.contextmanager
def _as_python_m_mavfdi():
    """``sys.argv[0]`` and ``__main__`` as ``python -m mavfdi`` has them: click names the
    program from them in its usage lines ("Usage: python -m mavfdi analyze ...")."""
    import mavfdi

    main = types.ModuleType("__main__")
    main.__package__ = "mavfdi"
    saved_main, saved_argv = sys.modules["__main__"], sys.argv
    sys.modules["__main__"] = main
    sys.argv = [str(Path(mavfdi.__file__).with_name("__main__.py"))]
    try:
        yield
    finally:
        sys.modules["__main__"], sys.argv = saved_main, saved_argv


def run_mavfdi(*args, cwd: str | Path | None = None, env: dict | None = None) -> subprocess.CompletedProcess:
    """``mavfdi ARGS...`` in this process: a :class:`subprocess.CompletedProcess` with the
    exit code and the text written to stdout and stderr.  ``cwd`` and ``env`` as for
    :func:`subprocess.run` (``env`` replaces the environment for the call)."""
    from mavfdi.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    old_cwd = os.getcwd()
    code = 0
    with _environ(env):
        if cwd is not None:
            os.chdir(cwd)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), _fresh_interpreter_warnings(), \
                    _as_python_m_mavfdi():
                try:
                    main(argv)
                except SystemExit as exc:      # what console_main turns into the exit code
                    if isinstance(exc.code, str):
                        err.write(exc.code + "\n")
                        code = 1
                    else:
                        code = exc.code or 0
        finally:
            os.chdir(old_cwd)
    return subprocess.CompletedProcess(["mavfdi", *argv], code, out.getvalue(), err.getvalue())
