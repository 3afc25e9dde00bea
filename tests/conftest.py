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
#: Programs that compile in at least this long [s] are kept (JAX's default, 1 s, misses most of the suite's).
CACHE_MIN_COMPILE_S = "0.2"
os.environ["JAXPITCH_CACHE_DIR"] = COMPILE_CACHE
os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = CACHE_MIN_COMPILE_S
jax.config.update("jax_compilation_cache_dir", COMPILE_CACHE)
jax.config.update("jax_persistent_cache_min_compile_time_secs", float(CACHE_MIN_COMPILE_S))

#: The shared folder beside the repository (paper and OBP capture data).
SHARED = pathlib.Path(os.environ.get("JAXPITCH_SHARED", pathlib.Path(__file__).resolve().parents[2] / "shared"))
OBP = SHARED / "data" / "obp"


@pytest.fixture
def obp_dir():
    """Path to ../shared/data/obp; skips the test when the folder is absent."""
    if not OBP.is_dir():
        pytest.skip(f"OBP capture data not found at {OBP} (set JAXPITCH_SHARED)")
    return OBP
