"""Session set-up: the compiled detector steps are built once, before any test runs.

On a fresh clone numba compiles the detector (~15-30 s) on first use, and
caches it on disk.  Doing that here, for this interpreter and for a child
process started outside the repository (which imports the installed copy: it
loads this one's compiled code when its sources are the same, and compiles its
own when they are not, e.g. a stale install), keeps that time out of the tests
that start the monitor or the simulator as subprocesses and wait for their output.
"""

import subprocess
import sys
import tempfile

import pytest


@pytest.fixture(scope="session", autouse=True)
def _compiled_detector():
    from mavfdi.monitor import warm
    warm()
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([sys.executable, "-c", "from mavfdi.monitor import warm; warm()"], cwd=d,
                       check=False, capture_output=True, timeout=600)
    yield
