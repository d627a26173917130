"""``mavfdi analyze`` start-up: a fresh process imports what the command needs and
loads the cached compiled code without numba's compile-time set-up, and reports
exactly what the library reports in-process."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from mavfdi.analysis import analyze_file

REPO = Path(__file__).resolve().parents[1]
LOGS = sorted((REPO / "logs").glob("*.tlog"))

PROBE = """
import json, sys
from mavfdi import cli
try:
    cli.main(["analyze", sys.argv[1], "--json", sys.argv[2], "--force"])
except SystemExit as e:
    code = e.code
from mavfdi.jit import LOAD_STATS
print(json.dumps({
    "code": code,
    "pymavlink": sorted(m for m in sys.modules if m.split(".")[0] == "pymavlink"),
    "commands": sorted(m for m in sys.modules if m.startswith("mavfdi.commands.")),
    "loads": LOAD_STATS,
    "numba_compile_setup": "numba.np.linalg" in sys.modules,
}))
"""


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))


def _probe(log: Path, out: Path) -> dict:
    p = subprocess.run([sys.executable, "-c", PROBE, str(log), str(out)], env=_env(), capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.splitlines()[-1])


def test_analyze_imports_only_its_command_and_loads_compiled_code_directly(tmp_path):
    log = REPO / "logs" / "rotor2-0.5.tlog"
    _probe(log, tmp_path / "warm.json")           # a cold cache compiles here (with numba's full set-up)
    r = _probe(log, tmp_path / "r.json")
    assert r["code"] in (None, 0)
    assert r["pymavlink"] == []                    # a .tlog is read without pymavlink
    assert r["commands"] == ["mavfdi.commands.analyze_cmd"]
    assert r["loads"]["fast"] >= 3 and r["loads"]["full"] == 0
    assert not r["numba_compile_setup"]            # numba's typing/lowering registries never loaded
    assert json.loads((tmp_path / "r.json").read_text())["verdict"]["rotor"] == 2


@pytest.mark.parametrize("log", LOGS, ids=[p.stem for p in LOGS])
def test_the_process_reports_what_the_library_reports(log, tmp_path):
    out = tmp_path / "r.json"
    p = subprocess.run([sys.executable, "-m", "mavfdi", "analyze", str(log), "--json", str(out)], env=_env(),
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert json.loads(out.read_text()) == json.loads(json.dumps(analyze_file(log)))


def test_root_help_still_lists_every_command():
    p = subprocess.run([sys.executable, "-m", "mavfdi", "--help"], env=dict(_env(), COLUMNS="120"),
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    for cmd in ("paper", "simulate", "analyze", "monitor", "selftest", "bench"):
        assert f" {cmd} " in p.stdout, p.stdout
    bad = subprocess.run([sys.executable, "-m", "mavfdi", "nosuch"], env=_env(), capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode != 0 and "nosuch" in bad.stderr
