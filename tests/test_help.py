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


def _all_commands():
    """Every command and subcommand: (words after mavfdi, click command)."""
    import typer

    from mavfdi.cli import _register, app

    _register()
    out = []

    def walk(cmd, path):
        out.append((path, cmd))
        for name, sub in sorted(getattr(cmd, "commands", {}).items()):
            walk(sub, path + (name,))

    walk(typer.main.get_command(app), ())
    return out


_BOX = re.compile(r"[│╭╮╰╯─┃━┏┓┗┛]")
_WORD = re.compile(r"[A-Za-z][A-Za-z0-9_']*")


_COMMANDS = _all_commands()


@pytest.mark.parametrize("path, cmd", _COMMANDS, ids=[" ".join(p) or "mavfdi" for p, _ in _COMMANDS])
def test_every_help_renders_what_was_written_within_80_columns(path, cmd):
    """Rendered at 80 columns: no line wider, no "%%" (nothing %-formats these strings), every
    "[...]" of the written help still there (rich took "[calibration]" for markup and dropped
    it), and no word broken across lines: each line starts and ends with a whole word."""
    r = run_mavfdi(*path, "--help", env=dict(os.environ, COLUMNS="80"))
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert all(len(line.rstrip()) <= 80 for line in out.splitlines()), out
    assert "%%" not in out, out
    assert "…" not in out, out                   # a word too long for its column, cut
    raw = [cmd.help or ""] + [getattr(p, "help", None) or "" for p in cmd.params]
    flat = " ".join(_BOX.sub(" ", out).split())
    for text in raw:
        for tag in re.findall(r"\[[^\]\s]*\]", text):
            assert tag in flat, (tag, out)
    # the words a line may start or end with: those of the written help, the parameters'
    # names, metavars and defaults, and typer's own
    subs = getattr(cmd, "commands", {}).values()     # a group lists its commands' short help
    vocab = set(_WORD.findall(" ".join(raw + [c.help or "" for c in subs])))
    for p in cmd.params:
        vocab |= set(_WORD.findall(" ".join(list(p.opts) + list(p.secondary_opts) + [str(p.name),
                                                  str(getattr(p, "metavar", "") or ""), str(p.default),
                                                  str(getattr(p, "type", ""))])))
    vocab |= set(_WORD.findall("Usage python mavfdi m OPTIONS COMMAND ARGS Options Arguments Commands Show this "
                               "message and exit help default required list Path path float int str text choice "
                               + " ".join(path) + " " + " ".join(getattr(cmd, "commands", {}))))
    vocab |= {w.lower() for w in vocab} | {w.capitalize() for w in vocab}
    for line in _BOX.sub(" ", out).splitlines():
        words = _WORD.findall(line)
        for w in words[:1] + words[-1:]:
            assert w in vocab, (w, line)
