"""Every command's ``--help`` as a user reads it (the CLI in this process, :mod:`tests.support.cli`;
test_startup reads the root's from a real process)."""

import functools
import os
import re
from pathlib import Path

import pytest

from tests.support.cli import run_mavfdi

COMMANDS = ("analyze", "bench", "monitor", "paper", "selftest", "simulate")


@functools.cache
def _help(*args: str) -> str:
    """The text, once per command line: every test here only reads it."""
    proc = run_mavfdi(*args, "--help", env=dict(os.environ, COLUMNS="120"))
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.parametrize("cmd", COMMANDS)
def test_plain_flags_show_no_value_type(cmd):
    # typer >= 0.29 prints "<bool>" after a bool flag unless it is declared with metavar="";
    # a user reads that as "--force takes a value".  (--help's own row comes from typer.)
    out = _help(cmd)
    flags = re.findall(r"(--[a-z][a-z-]*)\s+<bool>", out)
    assert [f for f in flags if f != "--help"] == [], out



@pytest.mark.parametrize("cmd", COMMANDS)
def test_help_names_no_file_users_do_not_have(cmd):
    """Every document a help text names ships with the repository, and none points outside it."""
    out = " ".join(_help(cmd).split())                      # help wraps long names across lines
    assert "../" not in out, out
    root = Path(__file__).resolve().parents[1]
    for name in re.findall(r"[\w./-]+\.md\b", out):
        assert (root / name).is_file() or (root / "docs" / Path(name).name).is_file(), (name, out)
