"""Set-up for the whole test run: the compiled detector steps are built once, before any test runs.

On a fresh clone numba compiles the detector (~15-30 s) on first use, and
caches it on disk.  Doing that here, for this interpreter and for a child
process started outside the repository (which imports the installed copy: it
loads this one's compiled code when its sources are the same, and compiles its
own when they are not, e.g. a stale install), keeps that time out of the tests
that start the monitor or the simulator as subprocesses and wait for their output.

With pytest-xdist (pyproject.toml: ``-n auto --dist loadgroup``) each worker runs
this; they take turns (a lock file in the directory their temporary directories
share), so on a cold cache one worker compiles and the others load what it cached,
and only the first starts the child.

The tests marked ``xdist_group("live-1")`` or ``("live-2")`` have wall-clock windows
on real UDP (alerts within 1 s, rates per second, start-up timeouts): each group
runs one test at a time, so at most two run side by side.  They mostly wait, so
``-n auto`` here is one worker more than there are cores, and the CPU-bound tests
keep the cores busy meanwhile.  The tests that start processes (``e2e``), the longest
ones, are handed out first, so that none of them is left to run alone at the end.
"""

import contextlib
import fcntl
import os
import subprocess
import sys
import tempfile

import pytest


@pytest.hookimpl(optionalhook=True)
def pytest_xdist_auto_num_workers(config):
    """``-n auto``: one worker per core and one more; a single core gets one worker.
    PYTEST_XDIST_AUTO_NUM_WORKERS, when set, is xdist's to read."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cores + 1 if cores > 1 else 1


def pytest_collection_modifyitems(config, items):
    if os.environ.get("PYTEST_XDIST_WORKER"):        # every worker sorts alike: same collection
        items.sort(key=lambda item: item.get_closest_marker("e2e") is None)


@contextlib.contextmanager
def _one_worker_at_a_time(tmp_path_factory):
    """Yields True in the first worker to get here (or without xdist), False in the others."""
    if not os.environ.get("PYTEST_XDIST_WORKER"):
        yield True
        return
    shared = tmp_path_factory.getbasetemp().parent
    with open(shared / "compiled-detector.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            done = shared / "compiled-detector.done"
            first = not done.exists()
            yield first
            done.touch()
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


@pytest.fixture(scope="session", autouse=True)
def _compiled_detector(tmp_path_factory):
    from mavfdi.monitor import warm
    with _one_worker_at_a_time(tmp_path_factory) as first:
        warm()
        if first:
            with tempfile.TemporaryDirectory() as d:
                subprocess.run([sys.executable, "-c", "from mavfdi.monitor import warm; warm()"], cwd=d,
                               check=False, capture_output=True, timeout=600)
    yield
