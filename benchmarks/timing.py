"""Timing helpers of the benchmark harness: compile apart, warm-up, medians, device named."""

from __future__ import annotations

import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

import jax


def machine() -> dict:
    """CPU model, core count, JAX version and default device of this run."""
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    dev = jax.devices()[0]
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "jax": jax.__version__,
        "device": f"{dev.platform}:{getattr(dev, 'device_kind', '')}",
        "x64": bool(jax.config.jax_enable_x64),
    }


def stats_of(times) -> dict:
    """Median, min and max [s] and the count of a list of durations."""
    times = list(times)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "repeats": len(times)}


def measure(fn, *args, repeats: int = 50, warmup: int = 10, return_output: bool = False):
    """Compile time and run-time statistics of a jitted ``fn(*args)`` [s].

    The first call (tracing + XLA compilation + one run) is reported as
    ``compile_s``; then ``warmup`` untimed calls (10 by default: on this VM the first few
    calls after a compilation ran up to 2x slower); then ``repeats`` timed calls,
    each ended by ``jax.block_until_ready``. With ``return_output`` returns
    ``(stats, output of the last call)``.
    """
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    for _ in range(warmup):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    stats = {"compile_s": compile_s, **stats_of(times)}
    return (stats, out) if return_output else stats


def fmt_ms(stats: dict) -> str:
    """'median (min-max) ms' of a measure() result."""
    return f"{1e3 * stats['median_s']:.3f} ms ({1e3 * stats['min_s']:.3f}-{1e3 * stats['max_s']:.3f})"


# --------------------------------------------------------------------------
# Memory
# --------------------------------------------------------------------------
def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MiB].

    Linux: VmHWM of /proc/self/status, the high-water mark of this process's own address space.
    Not getrusage's ru_maxrss: Linux carries that over fork and execve, so a child started by a
    big parent reports the parent's peak (measured: a 64-ball child "peaked" at exactly the
    harness's 999 MiB). Elsewhere: ru_maxrss.
    """
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 if sys.platform != "darwin" else kb / 2**20


def current_rss_mb() -> float | None:
    """Resident memory of this process now [MiB] (/proc/self/statm), or None where it is not readable."""
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return None


def device_memory() -> dict | None:
    """The default device's allocator statistics [bytes] (``Device.memory_stats``), None where JAX has none (CPU)."""
    try:
        st = jax.devices()[0].memory_stats()
    except Exception:  # noqa: BLE001  (backends without memory stats raise or return None)
        return None
    if not st:
        return None
    keys = ("bytes_in_use", "peak_bytes_in_use", "bytes_limit")
    return {k: int(st[k]) for k in keys if k in st}


def memory_fields() -> dict:
    """The memory fields every section carries: host peak and current RSS [MiB], device stats where available."""
    out = {"peak_rss_mb": peak_rss_mb(), "rss_mb": current_rss_mb()}
    dev = device_memory()
    out["device_memory"] = dev if dev is not None else "none: this backend reports no memory stats (CPU)"
    return out


def compiled_memory(jitted, *args) -> dict:
    """XLA's memory analysis of a jitted function's compiled program for these arguments [bytes].

    ``jitted.lower(*args).compile()`` hits JAX's compilation cache when the
    function was already called with arguments of these shapes (no second compile).
    temp: the buffers XLA allocates during the call (for a value + gradient: the
    reverse-mode residuals and the work arrays); argument / output: the inputs and results.
    """
    ma = jitted.lower(*args).compile().memory_analysis()
    if ma is None:
        return {"note": "no memory analysis on this backend"}
    keys = ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes", "alias_size_in_bytes",
            "generated_code_size_in_bytes")
    return {k.replace("_size_in_bytes", "_bytes"): int(getattr(ma, k)) for k in keys if hasattr(ma, k)}


def peak_rss_of(code: str, timeout: float = 600, env: dict | None = None) -> dict:
    """Run ``code`` in a fresh Python process (the repository's root as cwd) and return what it printed last.

    ``code`` must set ``_RESULT`` (a dict); the child prints it as JSON with its own peak RSS
    (:func:`peak_rss_mb`: VmHWM, its own address space, so nothing of this process counts) as
    ``peak_rss_mb``, and ``wall_s`` is added here.
    """
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    wrapped = (code + "\nimport json as _j\nfrom benchmarks.timing import peak_rss_mb as _peak\n"
               "print(_j.dumps({**_RESULT, 'peak_rss_mb': _peak()}))\n")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", wrapped], cwd=root, capture_output=True, text=True, timeout=timeout,
                          env=env)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"memory subprocess failed ({proc.returncode}):\n{proc.stderr[-3000:]}")
    return {**json.loads(proc.stdout.strip().splitlines()[-1]), "wall_s": wall}
