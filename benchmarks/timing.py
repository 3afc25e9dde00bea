"""Timing helpers of the benchmark harness: compile apart, warm-up, medians, device named."""

from __future__ import annotations

import os
import platform
import statistics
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
