"""numba in one place: the decorator of every per-sample step, and the records the steps run over.

Each per-sample step of the detector (validity gates, motor lag, observer,
isolation, persistence, alert policy) is written once, as a function compiled
by numba over explicit state.  State and constants are numpy *records*
(structured scalars) whose fields are read by name in the compiled code, so
a tuning value reaches the step as ``tn.z_threshold``, never by position.

Why numba: the loop is sequential (each step depends on the last), so numpy
cannot vectorise it; numba needs no compiler at install time, and
``cache=True`` keeps the machine code on disk so that only the first run of a
fresh install pays for compilation (see :func:`warm_up`).  Arithmetic follows
numpy's error model (x / 0 is inf, not an exception) and no fast-math, so
results are deterministic.

**The cache.**  numba checks a cached function against its own source file
only, not against the functions it calls in other modules, so an edited
``isolation.py`` would leave ``monitor.py``'s cached step stale.  The cache
therefore lives in a directory named after a hash of every package source
that holds compiled code (``~/.cache/mavfdi/numba-<hash>``, or
``$XDG_CACHE_HOME``; ``NUMBA_CACHE_DIR`` set by the user wins): any change
to them starts a fresh cache, and an unchanged version shares it.  Inside it a
function is filed by its package-relative folder and its file's contents, not by
where the copy lives, so a checkout and its installed copy compile once between them.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import threading
import time
from pathlib import Path
from typing import Callable, Iterable

import numpy as np
import numba
from numba import njit as _njit


def _compiled_sources() -> tuple[str, dict[str, str]]:
    """The hash that names the cache directory (numba's version and every package source
    that holds compiled code), and each such source's own digest by package-relative path
    (the stamp of its functions' entries: :func:`_shared_location`).  One read per file."""
    h = hashlib.sha1(numba.__version__.encode())
    digests = {}
    for p in sorted(_PKG.rglob("*.py")):
        b = p.read_bytes()
        if b"njit" in b:
            rel = p.relative_to(_PKG).as_posix()
            h.update(rel.encode())
            h.update(b)
            digests[rel] = hashlib.sha1(b).hexdigest()
    return h.hexdigest()[:16], digests


def _set_cache_dir(keep: int = 8) -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "mavfdi"
    name, digests = _compiled_sources()
    d = base / f"numba-{name}"
    try:
        d.mkdir(parents=True, exist_ok=True)
        if not os.access(d, os.W_OK):
            return
        old = sorted((p for p in base.glob("numba-*") if p != d), key=lambda p: p.stat().st_mtime)
        for p in old[:max(0, len(old) - (keep - 1))]:
            shutil.rmtree(p, ignore_errors=True)
    except OSError:
        return          # no writable home: numba's default (beside the sources)
    numba.config.CACHE_DIR = str(d)
    global _OWN_CACHE_DIR, _SOURCE_DIGESTS
    _OWN_CACHE_DIR, _SOURCE_DIGESTS = d, digests


#: The content-named cache directory this module chose (None: the user's NUMBA_CACHE_DIR,
#: or no writable home), and the digests of the sources it was named after.
_OWN_CACHE_DIR: Path | None = None
_SOURCE_DIGESTS: dict[str, str] = {}
_PKG = Path(__file__).resolve().parent
_set_cache_dir()

#: Largest number of motors a vehicle may have (ArduPilot's dodeca-hexa has 12).
NMAX = 12


# ------------------------------------------------------------ loading cached code
# Before numba loads a function from its disk cache it "refreshes" its target
# context: it imports and registers every typing and lowering module it has
# (numpy, linalg and thus scipy, random, typed containers, unicode...), about
# 0.4 s of a command's start-up.  Those registries are what *compiling* needs;
# cached machine code needs only what it links against: the runtime (NRT, set
# up by ``rtsys.initialize``), the C support functions and math symbols (registered when
# numba and its CPU context are set up), and the hash secret when the code
# hashes (registered by importing ``numba.cpython.hashing``).  So a cached
# function of mavfdi is loaded with just that; a cache miss (a first run, an
# edited source) is compiled by numba as usual, and numba's compiler then does
# its full refresh itself.  Anything unexpected (another numba whose cache
# format differs) takes numba's own path.
try:
    from numba.core.caching import FunctionCache as _FunctionCache
    from numba.core.runtime import rtsys as _rtsys
    _LOAD_FAST = all(hasattr(_FunctionCache, a) for a in ("_index_key", "_guard_against_spurious_io_errors"))
except ImportError:  # pragma: no cover - a numba without these internals
    _FunctionCache, _rtsys, _LOAD_FAST = object, None, False

#: Loads done without numba's full refresh / with it (for tests and the benchmark).
LOAD_STATS = {"fast": 0, "full": 0}


def _object_code(data) -> bytes | None:
    """The machine code in a cache entry (numba 0.5x-0.6x layout), or None."""
    try:
        name, kind, (obj, _bitcode) = data[0]
    except (TypeError, ValueError, IndexError):
        return None
    return obj if kind == "object" and isinstance(obj, bytes) else None


class _FastLoadCache(_FunctionCache):  # type: ignore[misc, valid-type]
    """numba's disk cache of one function, loaded without the compile-time refresh (see above)."""

    def load_overload(self, sig, target_context):
        if not self._enabled:
            return None
        with self._guard_against_spurious_io_errors():
            key = self._index_key(sig, target_context.codegen())
            data = self._cache_file.load(key)
            if data is None:
                return None                      # a miss: numba compiles, with its full set-up
            obj = _object_code(data)
            if obj is None:
                LOAD_STATS["full"] += 1
                target_context.refresh()
            else:
                _rtsys.initialize(target_context)
                if b"_numba_hashsecret_" in obj:
                    import numba.cpython.hashing  # noqa: F401 - registers the hash secret symbols
                LOAD_STATS["fast"] += 1
            return self._impl.rebuild(target_context, data)
        return None


def loads_fast(dispatcher):
    """Make a ``cache=True`` numba dispatcher load its cached code the fast way (see above),
    from the cache every copy of these sources shares (below)."""
    _shared_location(dispatcher)
    if _LOAD_FAST and type(getattr(dispatcher, "_cache", None)) is _FunctionCache:
        dispatcher._cache.__class__ = _FastLoadCache
    return dispatcher


# ------------------------------------------------------------ one cache for every copy
# numba files a cached function under a hash of its source file's folder and checks
# it against the file's mtime, so two copies of one mavfdi (a checkout and its
# installed copy, or a reinstall) compiled it twice: ~30 s each on 2 cores, twice in
# a fresh clone's test run.  In the content-named directory (see the module's
# docstring) a function is filed under its package-relative folder instead and
# stamped with its file's contents, so identical sources share one compiled copy.
# The entry's key is numba's own: the signature, the target, and the bytecode.
try:
    from numba.core.caching import IndexDataCacheFile as _IndexDataCacheFile
except ImportError:  # pragma: no cover - a numba without it: numba's own locations
    _IndexDataCacheFile = None


def _shared_location(dispatcher) -> None:
    cache = getattr(dispatcher, "_cache", None)
    if _OWN_CACHE_DIR is None or _IndexDataCacheFile is None or not isinstance(cache, _FunctionCache):
        return
    try:
        rel = Path(dispatcher.py_func.__code__.co_filename).resolve().relative_to(_PKG)
        digest = _SOURCE_DIGESTS.get(rel.as_posix())
        if digest is None:
            return                               # not a source the directory was named after
        folder = _OWN_CACHE_DIR / ("mavfdi-" + "-".join(rel.parent.parts) if rel.parent.parts else "mavfdi")
        folder.mkdir(parents=True, exist_ok=True)
        cache_file = _IndexDataCacheFile(cache_path=str(folder), filename_base=cache._impl.filename_base,
                                         source_stamp=("mavfdi", rel.as_posix(), digest))
    except (AttributeError, ValueError, OSError):
        return                                   # not a package file, or no room: numba's own
    cache._cache_path = str(folder)
    cache._cache_file = cache_file


def njit(fn):
    """Compile ``fn`` with the project's settings (cached on disk, numpy error model)."""
    return loads_fast(_njit(cache=True, error_model="numpy")(fn))


def njit_part(fn):
    """Compile ``fn`` as one part of a larger compiled step: numba inlines it into the
    step that calls it (``inline="always"``, at numba's IR level), so a step split into
    readable parts runs as one function, without a call per part and sample."""
    return loads_fast(_njit(cache=True, error_model="numpy", inline="always")(fn))


def record_dtype(*field_lists: Iterable[tuple]) -> np.dtype:
    """One aligned record dtype from lists of ``(name, dtype[, shape])`` fields."""
    fields: list[tuple] = []
    seen: set[str] = set()
    for fl in field_lists:
        for f in fl:
            if f[0] in seen:
                raise ValueError(f"record field {f[0]!r} defined twice")
            seen.add(f[0])
            fields.append(f)
    return np.dtype(fields, align=True)


def new_record(dtype: np.dtype, values: dict | None = None) -> np.ndarray:
    """A one-element array of ``dtype``, zeroed, with ``values`` set by field name."""
    r = np.zeros(1, dtype)
    for k, v in (values or {}).items():
        if k not in dtype.names:
            raise KeyError(f"no field {k!r} in the record")
        r[k][0] = v
    return r


#: What the notice says a cold compile takes: ``mavfdi selftest``'s three stages (detector,
#: the monitor's datagram path, the simulated vehicle) took 40 + 16 + 10 s on a 2-core
#: machine shared with other work (load average 5-7), 79 + 20 + 11 s under a heavier load.
COLD_COMPILE = "about a minute on 2 cores (two if busy)"
#: While compiling, how often the notice says how long it has been, s.
PROGRESS_EVERY_S = 10.0
_explained = False          # the first notice of a process says why; the next ones only what


def warm_up(compile_fn: Callable[[], None], what: str = "the detector", notice_after_s: float = 1.0,
            stream=None, every_s: float = PROGRESS_EVERY_S) -> float:
    """Run ``compile_fn`` (which triggers compilation); if it takes longer than
    ``notice_after_s`` (a cold cache: the first run after an install), say so on
    ``stream`` (stderr) while it works: what it compiles and what that takes, how long
    it has been every ``every_s``, and when it is done.  Returns the seconds it took."""
    stream = stream or sys.stderr
    t0 = time.perf_counter()
    done = threading.Event()
    said = []

    def notice() -> None:
        global _explained
        if done.wait(notice_after_s):
            return
        said.append(True)
        print(f"mavfdi: compiling {what}...", file=stream, flush=True)     # each line fits 80 columns
        if not _explained:
            print(f"mavfdi:   only on the first run: {COLD_COMPILE}", file=stream, flush=True)
        _explained = True
        while not done.wait(every_s):
            print(f"mavfdi:   still compiling {what}: {time.perf_counter() - t0:.0f} s", file=stream, flush=True)

    th = threading.Thread(target=notice, daemon=True)
    th.start()
    try:
        compile_fn()
    finally:
        done.set()
        th.join(1.0)
    took = time.perf_counter() - t0
    if said:
        print(f"mavfdi: compiled {what} in {took:.0f} s; cached for the next runs", file=stream, flush=True)
    return took
