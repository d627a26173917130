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

pytestmark = pytest.mark.e2e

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


SHARED_PROBE = """
import mavfdi
from mavfdi.alerts import _shown
from mavfdi.jit import LOAD_STATS, _OWN_CACHE_DIR
_shown(0.5)
print(LOAD_STATS["fast"], _OWN_CACHE_DIR, mavfdi.__file__)
"""


def test_two_copies_of_the_same_sources_share_one_compiled_cache(tmp_path):
    """A checkout and its installed copy (a fresh clone's test run has both) compiled every
    function twice, ~30 s each: numba files code under the source folder's path and checks
    it against the file's mtime.  Identical sources in two folders now share it; an edited
    copy does not take the other's code."""
    import shutil

    import mavfdi

    src = Path(mavfdi.__file__).resolve().parent
    copies = []
    for name in ("checkout", "installed", "edited"):
        shutil.copytree(src, tmp_path / name / "mavfdi", ignore=shutil.ignore_patterns("__pycache__"))
        copies.append(tmp_path / name)
    alerts = copies[2] / "mavfdi" / "alerts.py"
    alerts.write_text(alerts.read_text() + "\n# an edit\n")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "cache")

    def run(where: Path) -> tuple[int, str]:
        p = subprocess.run([sys.executable, "-c", SHARED_PROBE], cwd=tmp_path, env={**env, "PYTHONPATH": str(where)},
                           capture_output=True, text=True, timeout=300)
        assert p.returncode == 0, p.stderr
        fast, cache_dir, imported = p.stdout.split()
        assert Path(imported).parent.parent == where
        return int(fast), cache_dir

    first, dir1 = run(copies[0])
    second, dir2 = run(copies[1])
    edited, dir3 = run(copies[2])
    assert (first, second) == (0, 1)         # compiled once, then loaded by the other copy
    assert dir1 == dir2
    assert edited == 0 and dir3 != dir1      # other sources: another cache, compiled afresh
