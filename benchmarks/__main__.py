"""The benchmark harness: every benchmark in one run, written to results/latest.{json,md}.

    python -m benchmarks [--tiny] [--out DIR] [--only dynamics,objective,optimizer,scaling,peers,memory,casadi]

Sections (all float64 on the default device, after warm-up; each figure is the
median, min and max over repeats, with the first call's trace + compile time
reported apart as ``compile_s``):

1. dynamics:  inverse dynamics over a 301-step trajectory, value and
   value + gradient, trace form, Newton-Euler and the objective's arm pass
   (bench_dynamics.run).
2. objective: the objective's value + gradient for 1 ball and for 8 balls
   vmapped; the per-ball cost ratio.
3. optimizer: our BFGS to convergence and per iteration for 1 and 8 balls; the
   full 8-ball sweep (jaxpitch.sweep.run_sweep, default OptimizeConfig, default
   motion) with its JIT compile time apart.
4. scaling:   value + gradient for 151-1201 time steps and for 1-64 balls,
   time per step and per ball, a linear fit of time vs steps.
5. peers:     Pinocchio RNEA (+ derivatives), MuJoCo mj_inverse, SciPy BFGS
   and optax L-BFGS to our BFGS's value, SciPy BFGS doing the whole sweep.
6. memory:    XLA's memory analysis of the value + gradient program at each
   step count of section 4 (reverse-mode residuals: bytes per step), and the
   peak RSS of a separate process running 64 stacked balls' value + gradient.
   Every section also records this process's peak / current RSS and, where the
   backend reports them, the device's memory stats.
7. casadi:    the same objective rebuilt in CasADi (bench_casadi.py), checked
   equal to ours, its value + gradient time, and IPOPT (exact Hessian and
   L-BFGS) timed to our converged value, construction included.

The goals are printed with the measured ratio and MET / NOT MET; they are
reported, never asserted. ``--tiny`` is a seconds-long smoke configuration
(tiny trajectories, 2 balls, 3 BFGS iterations, 1 outer iteration, 1-3
repeats) whose times mean nothing; it also sets XLA's backend optimisation
level to 0 (faster compilation, slower code) unless XLA_FLAGS is set.
"""

from __future__ import annotations

import argparse
import os
import sys

SECTIONS = ("dynamics", "objective", "optimizer", "scaling", "peers", "memory", "casadi")
#: The order the sections run in (the report keeps SECTIONS' order): scaling and memory right after
#: objective, so they reuse the programs section 2 compiled (memory those of scaling); casadi after the
#: optimizer (it needs our BFGS's values); the optimizer's sweep, which clears JAX's caches so that each
#: repeat includes its compilation, runs after every section ("sweep", part of the optimizer section),
#: so no section compiles again what an earlier one had compiled.
RUN_ORDER = ("dynamics", "objective", "scaling", "memory", "optimizer", "peers", "casadi", "sweep")
TINY_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--tiny", action="store_true", help="seconds-long smoke configuration (times meaningless)")
    p.add_argument("--out", default=os.path.join(os.path.dirname(os.path.abspath(__file__)), "results"),
                   help="output folder for latest.json and latest.md (default benchmarks/results)")
    p.add_argument("--only", default=",".join(SECTIONS),
                   help=f"comma-separated sections to run (default all: {','.join(SECTIONS)})")
    a = p.parse_args(argv)
    a.only = [s.strip() for s in a.only.replace(" ", ",").split(",") if s.strip()]
    bad = [s for s in a.only if s not in SECTIONS]
    if bad:
        p.error(f"--only: unknown section(s) {bad}; expected some of {list(SECTIONS)}")
    return a


if __name__ == "__main__":
    _ARGS = parse_args()
    if _ARGS.tiny and "XLA_FLAGS" not in os.environ and "jax" not in sys.modules:
        os.environ["XLA_FLAGS"] = TINY_XLA_FLAGS  # before JAX starts: compile fast, run slow
    if "numpy" not in sys.modules:
        # SciPy's BFGS does 105 x 105 matrix products: multithreaded OpenBLAS only
        # contends with XLA's threads on a small machine (measured: 35 ms instead
        # of 8 ms per SciPy iteration on 2 shared cores), so the peers get one thread.
        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        os.environ.setdefault("MKL_NUM_THREADS", "1")

import dataclasses  # noqa: E402
import datetime  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # entry point: float64 everywhere

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # the main job's XLA flags (unless XLA_FLAGS names them): measure what users run

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax import monitoring  # noqa: E402

from benchmarks import bench_casadi, bench_dynamics, bench_peers  # noqa: E402
from benchmarks import bench_scaling as bs  # noqa: E402
from benchmarks.timing import compiled_memory, machine, measure, memory_fields, peak_rss_of, stats_of  # noqa: E402
from jaxpitch import bfgs  # noqa: E402
from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.objective import ObjectiveSettings, n_params, objective  # noqa: E402
from jaxpitch.optimize import OptimizeConfig, status_name  # noqa: E402
from jaxpitch.sweep import run_sweep  # noqa: E402

SCHEMA = 1

# --------------------------------------------------------------------------
# Compile time as JAX reports it (trace, lowering, XLA compile), summed.
# --------------------------------------------------------------------------
_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
_compile_log: list = []


def _on_event(name, secs, **_):
    if name in _COMPILE_EVENTS:
        _compile_log.append(secs)


monitoring.register_event_duration_secs_listener(_on_event)


# --------------------------------------------------------------------------
# Configurations
# --------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Config:
    """What each section runs (full: the numbers of the README; tiny: a smoke test)."""

    name: str = "full"
    dyn_steps: int = 301
    dyn_repeats: int = 50
    obj_steps: int | None = None  # None: the default motion (301 samples)
    obj_repeats: int = 100
    n_balls: int = 8
    optimize: OptimizeConfig = OptimizeConfig()
    bfgs_repeats: int = 5
    bfgs_batch_repeats: int = 2
    sweep_repeats: int = 3
    scaling_steps: tuple = (151, 301, 601, 1201)
    scaling_batches: tuple = (1, 8, 32, 64)
    scaling_repeats: int = 50
    peer_repeats: int = 20
    opt_repeats: int = 3
    scipy_sweep: bool = True
    memory_balls: int = 64  # the stacked balls of the separate process (the 64-ball map's peak RSS)
    casadi_repeats: int = 20
    casadi_max_iter: int = 20000  # IPOPT's iteration limit (L-BFGS needs more than our 3000; the wall limits bind)
    casadi_codegen: bool = True  # also CasADi's C code generation (gcc) for value + gradient and L-BFGS
    casadi_batch: bool = True  # IPOPT also on every ball (sequentially), not only the first
    casadi_max_wall_s: float = 150.0  # IPOPT's wall-time limit, 1 ball (the exact Hessian: ~1-3 s per iteration here)
    casadi_batch_wall_s: float = 60.0  # the same per ball of the batch (L-BFGS only; the exact batch needs ball 1 reached)
    memory_overlap: bool = False  # start the batch-memory process at the beginning, concurrently (tiny: its time is moot)


FULL = Config()
TINY = Config(
    name="tiny", dyn_steps=31, dyn_repeats=2, obj_steps=41, obj_repeats=2, n_balls=2,
    optimize=OptimizeConfig(objective=ObjectiveSettings(n_basis=6),
                            inner=bfgs.BFGSSettings(max_iter=3, gtol=0.0, gtol_rel=1e-5, ftol=1e-10), max_outer=1),
    bfgs_repeats=1, bfgs_batch_repeats=1, sweep_repeats=1, scaling_steps=(21, 41), scaling_batches=(1, 2),
    scaling_repeats=2, peer_repeats=2, opt_repeats=1, memory_balls=2, casadi_repeats=2, casadi_max_iter=3,
    casadi_codegen=False, casadi_batch=False, memory_overlap=True,
)


class Context:
    """Inputs shared by the sections (built once) and results one section passes to another."""

    def __init__(self, cfg: Config):
        self.cfg = cfg
        self.names = [bs.BALL_NAMES[i % len(bs.BALL_NAMES)] for i in range(cfg.n_balls)]
        self.motion = bs.motion_with_steps(cfg.obj_steps)
        self.settings = cfg.optimize.objective
        self._args = None
        self.our_bfgs_1 = None  # (scaled value, run_s) of our BFGS on one ball
        self.sweep = None
        self.ours_to_convergence = None  # for casadi: E(0) and E*/E(0) per ball, times to E* with compile
        self.optimizer_figures = None
        self.batch_process = None  # the memory section's subprocess, when started early (tiny: overlapped)

    @property
    def args(self):
        if self._args is None:
            self._args = bs.setup_args(self.names, self.motion, self.settings)
        return self._args


# --------------------------------------------------------------------------
# Section 3: our BFGS and the sweep
# --------------------------------------------------------------------------
def _scaled(y, a_e0):
    a, e0 = a_e0
    e, aux = objective(y, a)
    return e / e0, aux


@functools.partial(jax.jit, static_argnames="settings")
def minimize_1(args, e0, settings):
    """Our BFGS from y = 0 on E / E(0) for one ball."""
    return bfgs.minimize(_scaled, jnp.zeros(n_params(args)), (args, e0), settings, has_aux=True)


@functools.partial(jax.jit, static_argnames="settings")
def minimize_batch(args, e0, settings):
    """The same, vmapped over stacked args (a leading ball axis)."""
    return jax.vmap(lambda a, e: bfgs.minimize(_scaled, jnp.zeros(n_params(a)), (a, e), settings, has_aux=True))(args, e0)


def measure_out(fn, *args, repeats: int, warmup: int = 0):
    """timing.measure that also returns the output of the last call: (stats, output)."""
    return measure(fn, *args, repeats=repeats, warmup=warmup, return_output=True)


def _per(stats: dict, n: int) -> dict:
    return {k: stats[k] / max(n, 1) for k in ("median_s", "min_s", "max_s")} | {"repeats": stats["repeats"]}


def section_optimizer(ctx: Context) -> dict:
    cfg, args = ctx.cfg, ctx.args
    settings = cfg.optimize.inner
    y0 = jnp.zeros(n_params(args[0]))
    e0 = [float(bs.value_and_grad_1(y0, a)[0]) for a in args]
    figs = {}

    fn1 = functools.partial(minimize_1, settings=settings)
    st1, r1 = measure_out(fn1, args[0], e0[0], repeats=cfg.bfgs_repeats, warmup=1)
    it1 = int(r1.iterations)
    figs["bfgs_1_ball_to_convergence"] = {**st1, "iterations": it1, "evaluations": int(r1.evaluations),
                                          "scaled_value": float(r1.value), "status": bfgs.STATUS_NAMES[int(r1.status)]}
    figs["bfgs_iteration_1_ball"] = {**_per(st1, it1), "evaluations_per_iteration": int(r1.evaluations) / max(it1, 1),
                                     "note": "run time to convergence / iterations"}
    ctx.our_bfgs_1 = (float(r1.value), st1["median_s"], it1)

    b = len(args)
    stacked, e0b = bs.stack_args(args), jnp.asarray(e0)
    fnb = functools.partial(minimize_batch, settings=settings)
    stb, rb = measure_out(fnb, stacked, e0b, repeats=cfg.bfgs_batch_repeats)
    itb = int(np.max(rb.iterations))
    figs[f"bfgs_{b}_balls_vmapped_to_convergence"] = {
        **stb, "iterations_max": itb, "iterations": [int(i) for i in rb.iterations],
        "scaled_values": dict(zip(ctx.names, map(float, rb.value)))}
    figs[f"bfgs_iteration_{b}_balls_vmapped"] = {**_per(stb, itb),
                                                 "note": "run time to convergence / iterations of the slowest member"}
    ctx.ours_to_convergence = {"e0": e0, "scaled": [float(v) for v in rb.value], "time_1": st1["compile_s"],
                               "time_batch": stb["compile_s"], "scaled_1": float(r1.value)}

    ctx.optimizer_figures = figs
    return {"title": "Our BFGS and the full sweep", "figures": figs,
            "derived": {f"bfgs_iteration_cost_ratio_{b}_vs_1": figs[f"bfgs_iteration_{b}_balls_vmapped"]["median_s"]
                        / figs["bfgs_iteration_1_ball"]["median_s"]}}


def section_sweep(ctx: Context) -> dict:
    """The optimizer section's full sweep (run after every other section; its figures join section 3's)."""
    cfg = ctx.cfg
    figs = {}
    # The full sweep to true convergence (every ball's status is reported). The
    # compiled outer step is cached across calls, so each repeat clears JAX's
    # caches first: every repeat includes its compilation; JAX's own compile
    # events give it apart.
    arm = default_arm()
    balls = {n: BALLS[n] for n in ctx.names}
    totals, compiles, runs = [], [], []
    for _ in range(cfg.sweep_repeats):
        jax.clear_caches()
        _compile_log.clear()
        t0 = time.perf_counter()
        res = run_sweep(arm, ctx.motion, balls, cfg.optimize, progress=None)
        totals.append(time.perf_counter() - t0)
        compiles.append(sum(_compile_log))
        runs.append(totals[-1] - compiles[-1])
    sweep = {"balls": len(balls), "steps": int(ctx.motion.t.shape[0]), "converged": int(np.sum(res["converged"])),
             "statuses": dict(zip(ctx.names, map(status_name, res["status"]))),
             "outer_iterations": dict(zip(ctx.names, map(int, res["outer_iterations"]))),
             "iterations": dict(zip(ctx.names, (int(np.sum(np.maximum(i, 0))) for i in res["iterations"]))),
             "values": dict(zip(ctx.names, map(float, res["value"])))}
    figs["sweep_total_including_compile"] = {**stats_of(totals), **sweep}
    figs["sweep_compile"] = {**stats_of(compiles),
                             "note": "JAX trace + lowering + XLA compile events during run_sweep (jax.monitoring)"}
    figs["sweep_run_excluding_compile"] = stats_of(runs)
    ctx.sweep = figs
    return {"figures": figs}


# --------------------------------------------------------------------------
# The other sections
# --------------------------------------------------------------------------
def section_dynamics(ctx: Context) -> dict:
    c = ctx.cfg
    figs = bench_dynamics.run(c.dyn_steps, c.dyn_repeats)
    for f in figs.values():
        f["steps"] = c.dyn_steps
    return {"title": f"Inverse dynamics over a ({c.dyn_steps}, 12) trajectory, held baseball", "figures": figs,
            "derived": {"rnea_vs_trace_value_and_grad": figs["rnea_value_and_grad"]["median_s"]
                        / figs["trace_value_and_grad"]["median_s"],
                        "arm_vs_rnea_value_and_grad": figs["arm_value_and_grad"]["median_s"]
                        / figs["rnea_value_and_grad"]["median_s"]}}


def section_objective(ctx: Context) -> dict:
    c = ctx.cfg
    r = bs.run_objective(c.obj_repeats, c.n_balls, c.obj_steps, ctx.settings)
    derived = r.pop("derived")
    return {"title": f"Objective value + gradient, 1 ball and {c.n_balls} balls vmapped", "figures": r,
            "derived": derived}


def section_scaling(ctx: Context) -> dict:
    c = ctx.cfg
    r = bs.run_scaling(c.scaling_steps, c.scaling_batches, c.scaling_repeats, ctx.settings, batch_steps=c.obj_steps)
    derived = r.pop("derived")
    return {"title": "Objective value + gradient vs time steps (1 ball) and vs batch size", "figures": r,
            "derived": derived}


def section_peers(ctx: Context) -> dict:
    c = ctx.cfg
    figs = {**bench_peers.run_pinocchio(ctx.motion, c.peer_repeats), **bench_peers.run_mujoco(ctx.motion, c.peer_repeats)}
    if ctx.our_bfgs_1 is None:  # section 3 not run: our value is still needed
        y0 = jnp.zeros(n_params(ctx.args[0]))
        r1 = minimize_1(ctx.args[0], float(bs.value_and_grad_1(y0, ctx.args[0])[0]), settings=c.optimize.inner)
        ctx.our_bfgs_1 = (float(r1.value), float("nan"), int(r1.iterations))
    our_value = ctx.our_bfgs_1[0]
    inner = c.optimize.inner
    figs["scipy_bfgs_1_ball"] = bench_peers.run_scipy_bfgs(ctx.args[0], our_value, inner.max_iter, inner.gtol_rel,
                                                           c.opt_repeats)
    figs["optax_lbfgs_1_ball"] = bench_peers.run_optax_lbfgs(ctx.args[0], our_value, inner.max_iter, inner.gtol_rel,
                                                             c.opt_repeats)
    if c.scipy_sweep:
        try:
            r = bench_peers.scipy_sweep(ctx.motion, ctx.names, c.optimize)
            figs["scipy_bfgs_sweep"] = {**stats_of([r["total_s"]]), **r}  # vs ours: _compare_sweeps
        except ImportError as e:
            figs["scipy_bfgs_sweep"] = {"skipped": f"skipped: scipy not importable ({e})"}
    return {"title": "Peers: Pinocchio, MuJoCo, SciPy BFGS, optax L-BFGS", "figures": figs, "derived": {}}


def _bytes_fit(steps, nbytes) -> dict:
    """Least-squares bytes = a + b steps, R^2 and log-log slope."""
    x, y = np.asarray(steps, float), np.asarray(nbytes, float)
    b, a = np.polyfit(x, y, 1)
    pred = a + b * x
    ss_res, ss_tot = float(np.sum((y - pred) ** 2)), float(np.sum((y - y.mean()) ** 2))
    return dict(intercept_bytes=float(a), bytes_per_step=float(b), r2=1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
                loglog_slope=float(np.polyfit(np.log(x), np.log(y), 1)[0]),
                max_rel_residual=float(np.max(np.abs(y - pred) / y)))


_BATCH_PROCESS = """
import time
import jax
jax.config.update("jax_enable_x64", True)
from jaxpitch.jobs.compile_flags import prefer_fast_compile
prefer_fast_compile()
import jax.numpy as jnp
from benchmarks import bench_scaling as bs
from benchmarks.timing import compiled_memory, peak_rss_mb
from jaxpitch.balls import BALLS
from jaxpitch.model import default_arm
from jaxpitch.objective import ObjectiveSettings, make_args
motion, settings = bs.motion_with_steps({steps}), ObjectiveSettings(n_basis={n_basis})
# unit weights: the memory does not depend on them, and the paper's rule would compile one more program
args = [make_args(default_arm(), motion, BALLS[n], settings, weights=jnp.ones(5))
        for n in bs.BALL_NAMES[:min({balls}, len(bs.BALL_NAMES))]]
rss_setup = peak_rss_mb()
ys, stacked = bs.batch_inputs(args, {balls})
t0 = time.perf_counter()
jax.block_until_ready(bs.value_and_grad_batch(ys, stacked))
first = time.perf_counter() - t0
for _ in range(3):
    jax.block_until_ready(bs.value_and_grad_batch(ys, stacked))
_RESULT = dict(balls={balls}, steps=int(stacked.t.shape[1]), peak_rss_after_setup_mb=rss_setup, first_call_s=first,
               **compiled_memory(bs.value_and_grad_batch, ys, stacked))
"""


def _batch_code(ctx: Context) -> str:
    return _BATCH_PROCESS.format(balls=ctx.cfg.memory_balls, steps=int(ctx.motion.t.shape[0]),
                                 n_basis=ctx.settings.n_basis)


def _start_batch_process(ctx: Context):
    """Start the batch process now (Popen, its own peak RSS); collect it with _finish_batch_process."""
    import threading

    box = {}
    th = threading.Thread(target=lambda: box.update(r=_run_catching(_batch_code(ctx))), daemon=True)
    th.start()
    return th, box


def _run_catching(code):
    try:
        return peak_rss_of(code)
    except Exception as e:  # noqa: BLE001  (re-raised in the memory section)
        return e


def _finish_batch_process(handle):
    th, box = handle
    th.join()
    r = box["r"]
    if isinstance(r, Exception):
        raise r
    return r


def section_memory(ctx: Context) -> dict:
    """Reverse-mode memory of value + gradient vs steps (XLA's analysis), and a B-ball process's peak RSS."""
    c = ctx.cfg
    figs, temps = {}, []
    for n in c.scaling_steps:  # the programs section 4 compiled: lower().compile() hits JAX's cache
        (a,) = bs.setup_args(["baseball"], bs.motion_with_steps(n), ctx.settings)
        mem = compiled_memory(bs.value_and_grad_1, bs.sample_y(a), a)
        figs[f"value_and_grad_{n}_steps_memory"] = {**mem, "steps": int(n),
                                                    "temp_bytes_per_step": mem["temp_bytes"] / n}
        temps.append(mem["temp_bytes"])
    b = c.memory_balls
    steps = int(ctx.motion.t.shape[0])
    if ctx.batch_process is not None:  # started at the beginning of the run (tiny: overlapped with the sections)
        r = _finish_batch_process(ctx.batch_process)
        overlap = "; ran concurrently with the other sections (its wall time means nothing)"
    else:
        r = peak_rss_of(_batch_code(ctx))
        overlap = ""
    figs[f"value_and_grad_{b}_balls_process"] = {
        **r, "note": f"a separate Python process: {b} stacked balls' value + gradient vmapped ({steps} steps), "
                     f"compiled and run 4 times; peak RSS = its getrusage high-water mark{overlap}"}
    derived = {"temp_vs_steps_fit": _bytes_fit(c.scaling_steps, temps) if len(temps) >= 2 else {},
               f"peak_rss_mb_{b}_balls": r["peak_rss_mb"]}
    return {"title": "Memory: reverse-mode residuals vs steps, peak RSS of a batch process", "figures": figs,
            "derived": derived}


def section_casadi(ctx: Context) -> dict:
    c = ctx.cfg
    if ctx.ours_to_convergence is None:  # section 3 not run: our values and times are still needed
        section_optimizer_bfgs_only(ctx)
    figs, derived = bench_casadi.run(ctx.args, ctx.names, ctx.ours_to_convergence, vg_jax=bs.value_and_grad_1,
                                     repeats=c.casadi_repeats, max_iter=c.casadi_max_iter, jit=c.casadi_codegen,
                                     batch=c.casadi_batch, max_wall_s=c.casadi_max_wall_s,
                                     batch_wall_s=c.casadi_batch_wall_s, log=print)
    return {"title": "Peer: the objective in CasADi, IPOPT to our converged value", "figures": figs,
            "derived": derived}


def section_optimizer_bfgs_only(ctx: Context):
    """Our BFGS to convergence, 1 ball and all balls, compile included (for casadi when section 3 is not run)."""
    settings = ctx.cfg.optimize.inner
    args = ctx.args
    y0 = jnp.zeros(n_params(args[0]))
    e0 = [float(bs.value_and_grad_1(y0, a)[0]) for a in args]
    st1, r1 = measure_out(functools.partial(minimize_1, settings=settings), args[0], e0[0], repeats=1)
    stb, rb = measure_out(functools.partial(minimize_batch, settings=settings), bs.stack_args(args), jnp.asarray(e0),
                          repeats=1)
    ctx.ours_to_convergence = {"e0": e0, "scaled": [float(v) for v in rb.value], "time_1": st1["compile_s"],
                               "time_batch": stb["compile_s"], "scaled_1": float(r1.value)}


def _compare_sweeps(sections: dict):
    """SciPy's sweep values relative to ours (peers' figure), once both sweeps have run."""
    ours = sections.get("optimizer", {}).get("figures", {}).get("sweep_total_including_compile", {}).get("values")
    sp = sections.get("peers", {}).get("figures", {}).get("scipy_bfgs_sweep", {})
    if ours and "values" in sp:
        sp["values_rel_diff_vs_ours"] = {n: (sp["values"][n] - ours[n]) / abs(ours[n]) for n in ours}


RUNNERS = {"dynamics": section_dynamics, "objective": section_objective, "optimizer": section_optimizer,
           "scaling": section_scaling, "peers": section_peers, "memory": section_memory, "casadi": section_casadi,
           "sweep": section_sweep}


# --------------------------------------------------------------------------
# Goals
# --------------------------------------------------------------------------
def _fig(sections, sec, name, key="median_s"):
    f = sections.get(sec, {}).get("figures", {}).get(name)
    if not f or "skipped" in f or key not in f:
        return None
    return f[key]


def goals(sections: dict, cfg: Config) -> list[dict]:
    """Each goal: text, measured, target, ratio = measured / target, met (None: not measured)."""
    out = []

    def add(goal, measured, target, sense, unit="", note=""):
        if measured is None or not math.isfinite(measured):
            out.append(dict(goal=goal, measured=None, target=target, ratio=None, met=None, unit=unit,
                            note=note or "not measured in this run"))
            return
        met = measured <= target if sense == "<=" else measured >= target
        out.append(dict(goal=goal, measured=measured, target=target, ratio=measured / target, met=bool(met),
                        unit=unit, note=note))

    t1 = _fig(sections, "objective", "value_and_grad_1_ball")
    tb = _fig(sections, "objective", f"value_and_grad_{cfg.n_balls}_balls_vmapped")
    add("objective value+gradient, 1 ball <= 1 ms", None if t1 is None else 1e3 * t1, 1.0, "<=", "ms")
    t_loop = _fig(sections, "objective", "value_and_grad_1_ball_in_loop")
    add("objective value+gradient inside a compiled loop (what the optimiser pays), 1 ball <= 0.3 ms (issue 17)",
        None if t_loop is None else 1e3 * t_loop, 0.3, "<=", "ms")
    pin_both = _fig(sections, "peers", "pinocchio_rnea_plus_derivatives_loop")
    pin_der = _fig(sections, "peers", "pinocchio_rnea_derivatives_loop")
    pin_skip = sections.get("peers", {}).get("figures", {}).get("pinocchio_rnea_plus_derivatives_loop", {}).get("skipped")
    add("objective value+gradient, 1 ball, faster than Pinocchio RNEA + RNEA derivatives (Python loop, same steps):"
        " t_ours / t_pinocchio < 1",
        None if (t1 is None or pin_both is None) else t1 / pin_both, 1.0, "<=", "x",
        note=pin_skip if pin_both is None and pin_skip else
        ("" if (t1 is None or pin_der is None) else f"vs computeRNEADerivatives alone (it returns tau too): "
                                                    f"{t1 / pin_der:.2f} x"))
    add("objective value+gradient inside a compiled loop, 1 ball, <= 0.25 x Pinocchio RNEA + RNEA derivatives "
        "(Python loop, same steps, same run; issue 17)",
        None if (t_loop is None or pin_both is None) else t_loop / pin_both, 0.25, "<=", "x",
        note=pin_skip if pin_both is None and pin_skip else "")
    add(f"{cfg.n_balls} balls vmapped <= 4 x one ball: t_{cfg.n_balls} / t_1",
        None if (t1 is None or tb is None) else tb / t1, 4.0, "<=", "x")
    sw = _fig(sections, "optimizer", "sweep_total_including_compile")
    add(f"full {cfg.n_balls}-ball sweep <= 60 s including compilation", sw, 60.0, "<=", "s")
    sp = _fig(sections, "peers", "scipy_bfgs_sweep")
    note = ""
    f = sections.get("peers", {}).get("figures", {}).get("scipy_bfgs_sweep", {})
    if "values_rel_diff_vs_ours" in f:
        d = f["values_rel_diff_vs_ours"]
        note = (f"SciPy final E vs ours, relative: {min(d.values()):+.2e} to {max(d.values()):+.2e} "
                f"(negative: SciPy lower)")
    sw_run = _fig(sections, "optimizer", "sweep_run_excluding_compile")
    if sp is not None and sw_run:
        note = (note + "; " if note else "") + (f"against our run time without compile (SciPy's time has no "
                                                f"compile either): {sp / sw_run:.2f} x")
    add(f"full {cfg.n_balls}-ball sweep >= 5 x faster than SciPy BFGS doing the same sweep: t_scipy / t_ours",
        None if (sw is None or sp is None) else sp / sw, 5.0, ">=", "x", note)
    fit = sections.get("scaling", {}).get("derived", {}).get("steps_fit")
    if fit:
        ok = fit["loglog_slope"] <= 1.1 and fit["r2"] >= 0.99
        out.append(dict(goal="cost linear in time steps: log-log slope of t vs steps <= 1.1 and affine-fit R^2 >= 0.99",
                        measured=fit["loglog_slope"], target=1.1, ratio=fit["loglog_slope"] / 1.1, met=bool(ok), unit="",
                        note=f"R^2 {fit['r2']:.4f}, worst residual {100 * fit['max_rel_residual']:.1f} %, "
                             f"intercept {1e3 * fit['intercept_s']:.3f} ms, {1e6 * fit['slope_s']:.3f} us/step"))
    else:
        add("cost linear in time steps", None, 1.1, "<=")

    # memory (section 6)
    mem = sections.get("memory", {})
    mfit = mem.get("derived", {}).get("temp_vs_steps_fit")
    if mfit:
        ok = mfit["loglog_slope"] <= 1.1 and mfit["r2"] >= 0.99
        out.append(dict(goal="reverse-mode memory (XLA temp buffers of value + gradient) linear in steps: log-log slope "
                             "<= 1.1 and affine-fit R^2 >= 0.99",
                        measured=mfit["loglog_slope"], target=1.1, ratio=mfit["loglog_slope"] / 1.1, met=bool(ok),
                        unit="", note=f"R^2 {mfit['r2']:.6f}, {mfit['bytes_per_step'] / 1024:.1f} KiB/step, "
                                      f"intercept {mfit['intercept_bytes'] / 2**20:.2f} MiB"))
    else:
        add("reverse-mode memory linear in steps", None, 1.1, "<=")
    b = cfg.memory_balls
    add(f"peak RSS of a process running {b} stacked balls' value + gradient <= 2 GB",
        _fig(sections, "memory", f"value_and_grad_{b}_balls_process", "peak_rss_mb"), 2048.0, "<=", "MiB")

    # casadi (section 7)
    cf = sections.get("casadi", {}).get("figures", {})
    eq = cf.get("casadi_value_and_grad_1_ball", {})
    add("the CasADi objective equals ours at random y: max relative difference of E <= 1e-9",
        eq.get("max_rel_err_E"), 1e-9, "<=", "", note=eq.get("skipped", ""))
    for label, n in (("1_ball", 1), (f"{cfg.n_balls}_balls", cfg.n_balls)):
        figs = {h: cf.get(f"ipopt_{h}_{label}", {}) for h in ("exact", "lbfgs")}
        got = {h: f for h, f in figs.items() if "skipped" not in f and f.get("ratio_vs_ours") is not None}
        goal = (f"ours >= 5 x faster than IPOPT to our converged E (within 1e-6), {n} ball{'s' if n > 1 else ''}, "
                "compile included on both sides: t_ipopt / t_ours (the faster of exact Hessian and L-BFGS)")
        if not got:
            skips = [f["skipped"] for f in figs.values() if "skipped" in f]
            add(goal, None, 5.0, ">=", "x", note=skips[0] if skips else "")
            continue
        reached = {h: f for h, f in got.items() if f["reached"]}
        pool = reached or got
        best = min(pool, key=lambda h: pool[h]["ratio_vs_ours"])
        parts = [f"{h}: {f['ratio_vs_ours']:.3g} x ({'reached' if f['reached'] else 'never reached E*: time to its stop'}"
                 f", {_time(f['median_s'])} vs ours {_time(f['our_time_incl_compile_s'])})" for h, f in got.items()]
        parts += [f"{h}: {f['skipped']}" for h, f in figs.items() if "skipped" in f]
        if not reached:
            parts.append("no variant reached E*: the ratio is a lower bound")
        add(goal, pool[best]["ratio_vs_ours"], 5.0, ">=", "x", note="; ".join(parts))
    return out


# --------------------------------------------------------------------------
# Output
# --------------------------------------------------------------------------
def _clean(x):
    """JSON-safe copy: numpy scalars to Python, non-finite floats to None."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def _atomic_write(path, text: str):
    d = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=d, prefix=".tmp-", suffix=os.path.basename(path))
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _ms(x):
    return "" if x is None else f"{1e3 * x:.3f}"


def _time(x):
    """Seconds as ms below 10 s, else s."""
    if x is None:
        return ""
    return f"{1e3 * x:.3f} ms" if x < 10 else f"{x:.2f} s"


def _extra(f: dict) -> str:
    keys = ("steps", "balls", "iterations", "iterations_max", "evaluations", "status", "hlo_lines", "per_step_s",
            "per_ball_s", "reached", "measures", "final_value", "our_value", "iterations_to_reach", "total_s",
            "max_rel_err_vs_jaxpitch", "agrees", "converged", "evaluations_per_iteration", "max_rel_err_E",
            "max_rel_err_grad", "hessian", "codegen", "our_time_incl_compile_s", "ratio_vs_ours", "note")
    parts = []
    for k in keys:
        if k not in f:
            continue
        v = f[k]
        if k in ("per_step_s", "per_ball_s"):
            v = f"{1e6 * v:.2f} us" if v < 1e-3 else f"{1e3 * v:.3f} ms"
        elif k == "total_s":
            v = _time(v)
        elif isinstance(v, float):
            v = f"{v:.6g}"
        elif isinstance(v, list):
            v = "/".join(map(str, v))
        parts.append(f"{k}: {v}")
    return "; ".join(parts)


def _mem_extra(f: dict) -> str:
    parts = []
    for k, v in f.items():
        if k.endswith("_bytes") or k == "temp_bytes_per_step":
            parts.append(f"{k}: {v / 2**20:.3f} MiB" if v >= 2**20 else f"{k}: {v / 1024:.1f} KiB")
        elif k.endswith("_mb"):
            parts.append(f"{k}: {v:.0f} MiB")
        elif k in ("steps", "balls", "note") or k.endswith("_s"):
            parts.append(f"{k}: {v:.3g}" if isinstance(v, float) else f"{k}: {v}")
    return "; ".join(parts)


def markdown(report: dict) -> str:
    m, c = report["machine"], report["config"]
    lines = [f"# Benchmark results ({c['name']} configuration)", "",
             f"- machine: {m['cpu']}, {m['cores']} cores, JAX {m['jax']}, device {m['device']}, x64 {m['x64']}",
             f"- started {report['started']}, wall time {report['wall_s']:.1f} s",
             f"- XLA_FLAGS: `{report['xla_flags'] or '(none)'}`; OPENBLAS_NUM_THREADS: "
             f"`{report['openblas_num_threads'] or '(unset)'}`",
             f"- commit {report['git'].get('commit', '')[:10]}"
             + (" (jaxpitch/ has uncommitted changes)" if report["git"].get("jaxpitch_dirty") else ""),
             f"- objective: {c['optimize']['objective']['n_basis']} B-splines per joint, "
             f"{report['sections'].get('objective', {}).get('figures', {}).get('value_and_grad_1_ball', {}).get('steps', '?')}"
             " steps",
             "- each figure: median (min - max) over the repeats after warm-up; compile = first call "
             "(trace + XLA compile + one run), apart", ""]
    for sec, s in report["sections"].items():
        lines += [f"## {sec}: {s.get('title', '')}", ""]
        if "error" in s:
            lines += [f"**error**: `{s['error']}`", ""]
            continue
        lines += ["| figure | median | min | max | repeats | compile | details |", "|---|---|---|---|---|---|---|"]
        for name, f in s["figures"].items():
            if "skipped" in f:
                lines.append(f"| {name} | {f['skipped']} | | | | | |")
                continue
            if "median_s" not in f:  # a memory figure: bytes, no times
                lines.append(f"| {name} | | | | | | {_mem_extra(f)} |")
                continue
            comp = f"{f['compile_s']:.2f} s" if f.get("compile_s") is not None else ""
            lines.append(f"| {name} | {_time(f['median_s'])} | {_time(f['min_s'])} | {_time(f['max_s'])} | "
                         f"{f['repeats']} | {comp} | {_extra(f)} |")
        if s.get("derived"):
            lines += ["", "Derived: " + json.dumps(s["derived"], sort_keys=True)]
        if s.get("memory"):
            mm = s["memory"]
            lines += ["", f"Memory (this process): peak RSS {mm['peak_rss_mb']:.0f} MiB after the section "
                          f"(+{mm['peak_rss_grew_mb']:.0f} MiB), RSS {mm['rss_before_mb'] or 0:.0f} -> "
                          f"{mm['rss_after_mb'] or 0:.0f} MiB; device: {mm['device_memory']}"]
        lines.append("")
    lines += ["## Goals (reported, not asserted)", "", "| goal | measured | target | ratio | result | note |",
              "|---|---|---|---|---|---|"]
    for g in report["goals"]:
        res = "not measured" if g["met"] is None else ("MET" if g["met"] else "NOT MET")
        meas = "" if g["measured"] is None else f"{g['measured']:.4g} {g['unit']}".strip()
        ratio = "" if g["ratio"] is None else f"{g['ratio']:.3g}"
        lines.append(f"| {g['goal']} | {meas} | {g['target']} {g['unit']} | {ratio} | {res} | {g['note']} |")
    return "\n".join(lines) + "\n"


def _git_state() -> dict:
    """Commit of the checkout and whether jaxpitch/ has uncommitted changes (read-only git calls)."""
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "jaxpitch"], cwd=root, capture_output=True,
                               text=True, timeout=10)
        return {"commit": head.stdout.strip(), "jaxpitch_dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError) as e:
        return {"commit": "", "jaxpitch_dirty": None, "error": str(e)}


def run(cfg: Config, only=SECTIONS, out_dir=None, log=print) -> dict:
    """Run the sections in ``only``; returns the report (and writes it when ``out_dir`` is given)."""
    t_start = time.perf_counter()
    ctx = Context(cfg)
    report = {"schema": SCHEMA, "config": _clean(dataclasses.asdict(cfg)),
              "machine": machine(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
              "openblas_num_threads": os.environ.get("OPENBLAS_NUM_THREADS", ""), "git": _git_state(),
              "started": datetime.datetime.now().isoformat(timespec="seconds"), "sections": {}}
    if "memory" in only and cfg.memory_overlap:
        ctx.batch_process = _start_batch_process(ctx)
    for sec in RUN_ORDER:
        if (sec if sec != "sweep" else "optimizer") not in only:
            continue
        if sec == "sweep":
            if "error" in report["sections"].get("optimizer", {}):
                continue
            t0 = time.perf_counter()
            log("[benchmarks] optimizer: the full sweep ...")
            try:
                sw = RUNNERS[sec](ctx)
                report["sections"]["optimizer"]["figures"].update(sw["figures"])
            except Exception as e:  # as for a section: the error goes into the optimizer section
                report["sections"]["optimizer"].update(error=f"{type(e).__name__}: {e}", traceback=traceback.format_exc())
                log(traceback.format_exc())
            dt_sweep = time.perf_counter() - t0
            report["sections"]["optimizer"]["wall_s"] += dt_sweep
            report["sections"]["optimizer"]["memory"]["peak_rss_mb_after_sweep"] = memory_fields()["peak_rss_mb"]
            log(f"[benchmarks] optimizer: the full sweep done in {dt_sweep:.1f} s")
            continue
        t0 = time.perf_counter()
        mem0 = memory_fields()
        log(f"[benchmarks] {sec} ...")
        try:
            report["sections"][sec] = RUNNERS[sec](ctx)
        except Exception as e:  # keep the other sections; the error is in the report and the exit code
            report["sections"][sec] = {"title": sec, "error": f"{type(e).__name__}: {e}",
                                       "traceback": traceback.format_exc(), "figures": {}}
            log(traceback.format_exc())
        report["sections"][sec]["wall_s"] = time.perf_counter() - t0
        mem1 = memory_fields()
        report["sections"][sec]["memory"] = {  # this process: RSS before / after, high-water mark after
            "rss_before_mb": mem0["rss_mb"], "rss_after_mb": mem1["rss_mb"], "peak_rss_mb": mem1["peak_rss_mb"],
            "peak_rss_grew_mb": mem1["peak_rss_mb"] - mem0["peak_rss_mb"], "device_memory": mem1["device_memory"]}
        log(f"[benchmarks] {sec} done in {report['sections'][sec]['wall_s']:.1f} s "
            f"(peak RSS {mem1['peak_rss_mb']:.0f} MiB)")
    report["sections"] = {k: report["sections"][k] for k in SECTIONS if k in report["sections"]}
    _compare_sweeps(report["sections"])
    report["goals"] = goals(report["sections"], cfg)
    report["wall_s"] = time.perf_counter() - t_start
    report = _clean(report)
    if out_dir is not None:
        os.makedirs(out_dir, exist_ok=True)
        _atomic_write(os.path.join(out_dir, "latest.json"), json.dumps(report, indent=1, allow_nan=False) + "\n")
        _atomic_write(os.path.join(out_dir, "latest.md"), markdown(report))
    return report


def print_goals(report: dict, log=print):
    log(f"machine: {report['machine']}")
    for g in report["goals"]:
        res = "not measured" if g["met"] is None else ("MET" if g["met"] else "NOT MET")
        meas = "-" if g["measured"] is None else f"{g['measured']:.4g} {g['unit']}".strip()
        ratio = "-" if g["ratio"] is None else f"{g['ratio']:.3g}"
        log(f"  [{res:>12s}] {g['goal']}: measured {meas}, target {g['target']} {g['unit']}, ratio {ratio}"
            + (f" ({g['note']})" if g["note"] else ""))


def main(args) -> int:
    cfg = TINY if args.tiny else FULL
    report = run(cfg, args.only, args.out)
    print_goals(report)
    print(f"wrote {os.path.join(args.out, 'latest.json')} and latest.md ({report['wall_s']:.1f} s)")
    return 1 if any("error" in s for s in report["sections"].values()) else 0


if __name__ == "__main__":
    sys.exit(main(_ARGS))
