"""The environment of the job subprocesses that test behaviour, not numbers: XLA's quick compilation.

A job run as a subprocess pays JAX's tracing and XLA's compilation of every program it runs (the
suite's shared compile cache, tests/conftest.py, spares only programs another process compiled with
the same flags). Where a test checks what a run does (its checkpoints, a kill and a resume, its log
lines, a layout over devices) rather than the numbers of an optimum, the subprocess compiles with
XLA's backend optimisation level 0: measured on 2 cores, the kill -9 test 59 s -> 40 s and the
verbose run 32 s -> 15 s, for programs that run ~2.4x slower (an outer iteration of the kill test's
settings 0.27 s -> 0.66 s). Every run a test compares with another uses the same flags, so the
comparisons stay bitwise; the numbers users get are checked in-process and by tests/test_sweep.py's
quick run, which keep the jobs' own flags.
"""

import os

#: XLA's backend optimisation level 0: faster compilation, slower code, results equal to rounding.
QUICK_COMPILE_FLAG = "--xla_backend_optimization_level=0"


def quick_compile_env(**extra) -> dict:
    """``os.environ`` with :data:`QUICK_COMPILE_FLAG` added to ``XLA_FLAGS`` (the jobs add their own flag) and ``extra``."""
    flags = os.environ.get("XLA_FLAGS", "")
    return {**os.environ, "XLA_FLAGS": f"{flags} {QUICK_COMPILE_FLAG}".strip(), **extra}
