"""Test configuration: float64 everywhere (the dynamics and the optimiser need it).

This is one of the two places jax.config is set (the other: entry points in
experiments/ and benchmarks/).
"""

import os
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

# The entry points' XLA flags (faster compilation, same results to rounding; see the module), so the
# suite runs the programs users run; set before the first computation. Subprocesses inherit XLA_FLAGS.
prefer_fast_compile()

import atexit  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

import pytest  # noqa: E402

#: One persistent XLA compile cache per test run, shared by both xdist workers and by every job run
#: as a subprocess (they read JAXPITCH_CACHE_DIR): a program that several processes compile (make_args,
#: the analysis and the finite-difference check of the jobs, the optimiser steps of the CLI tests) is
#: compiled once. It starts empty in every run (the first process to import this file makes it, the
#: workers it starts inherit it, it is removed at exit), so a developer's rerun costs what a clean
#: clone's run costs. Only time changes: a cached executable is the one XLA compiled.
CACHE_ENV = "JAXPITCH_TEST_COMPILE_CACHE"
if os.environ.get(CACHE_ENV):
    COMPILE_CACHE = os.environ[CACHE_ENV]
else:
    COMPILE_CACHE = os.environ[CACHE_ENV] = tempfile.mkdtemp(prefix="jaxpitch-test-xla-")
    atexit.register(shutil.rmtree, COMPILE_CACHE, ignore_errors=True)
#: Programs that compile in at least this long [s] are kept: all of them. JAX's default (1 s) misses most of
#: the suite's programs, and 0.2 s missed the ~100 small ones (eager operations, mostly 10-50 ms each) that
#: every job subprocess and every worker compiles again: measured on 2 cores, a warm rerun of
#: test_objective/analysis/release/kinematics 30-36 s -> 20 s of CPU, a warm main-job process 17.4 -> 15.0 s.
CACHE_MIN_COMPILE_S = "0"
os.environ["JAXPITCH_CACHE_DIR"] = COMPILE_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = CACHE_MIN_COMPILE_S
jax.config.update("jax_compilation_cache_dir", COMPILE_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", float(CACHE_MIN_COMPILE_S))


def _atomic_cache_writes():
    """JAX writes a cache entry in place (no eviction: no lock), so a worker reading a program the other is
    writing could read it half-written (JAX then warns and compiles). The workers write each entry to a
    temporary file renamed into place instead; nothing else about the cache changes."""
    try:
        from jax._src import lru_cache
    except ImportError:  # another JAX: its own writes
        return
    put = getattr(lru_cache.LRUCache, "put", None)
    if put is None:
        return

    def atomic_put(self, key, value):
        if getattr(self, "eviction_enabled", True) or not key:
            return put(self, key, value)
        path = self.path / f"{key}{lru_cache._CACHE_SUFFIX}"
        if path.exists():
            return None
        tmp = self.path / f".{key}.{os.getpid()}.tmp"
        tmp.write_bytes(value)
        os.replace(tmp, path)
        return None

    lru_cache.LRUCache.put = atomic_put


_atomic_cache_writes()

#: The shared folder beside the repository (paper and OBP capture data).
SHARED = pathlib.Path(os.environ.get("JAXPITCH_SHARED", pathlib.Path(__file__).resolve().parents[2] / "shared"))
OBP = SHARED / "data" / "obp"


@pytest.fixture
def obp_dir():
    """Path to ../shared/data/obp; skips the test when the folder is absent."""
    if not OBP.is_dir():
        pytest.skip(f"OBP capture data not found at {OBP} (set JAXPITCH_SHARED)")
    return OBP
