"""Session set-up: the compiled detector steps are built once, before any test runs.

On a fresh clone numba compiles the detector (~15-30 s) on first use, and
caches it on disk.  Doing that here, for this interpreter and for a child
process started outside the repository (which imports the installed copy: it
loads this one's compiled code when its sources are the same, and compiles its
own when they are not, e.g. a stale install), keeps that time out of the tests
that start the monitor or the simulator as subprocesses and wait for their output.

With pytest-xdist each worker runs this; they take turns (a lock file in the
directory their temporary directories share), so on a cold cache one worker
compiles and the others load what it cached, rather than all compiling at once.
"""

import contextlib
import fcntl
import os
import subprocess
import sys
import tempfile

import pytest


@contextlib.contextmanager
def _one_worker_at_a_time(tmp_path_factory):
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield
        return
    lock = tmp_path_factory.getbasetemp().parent / "compiled-detector.lock"
    with open(lock, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture(scope="session", autouse=True)
def _compiled_detector(tmp_path_factory):
    from mavfdi.monitor import warm
    with _one_worker_at_a_time(tmp_path_factory):
        warm()
        with tempfile.TemporaryDirectory() as d:
            subprocess.run([sys.executable, "-c", "from mavfdi.monitor import warm; warm()"], cwd=d,
                           check=False, capture_output=True, timeout=600)
    yield
