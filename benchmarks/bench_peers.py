"""Peers measured in the same run: Pinocchio, MuJoCo, SciPy BFGS and optax L-BFGS.

    python -m benchmarks.bench_peers [--repeats 20]

* Pinocchio (pip ``pin``): ``pinocchio.rnea`` and
  ``pinocchio.computeRNEADerivatives`` on the exported URDF (held baseball),
  looped in Python over the samples of the default motion (what a user would
  write), and ``pinocchio.rneaInParallel`` on the whole (12, T) batch, the pure
  C++ loop. Sanity: Pinocchio's tau equals jaxpitch's Newton-Euler tau.
* MuJoCo: ``mj_inverse`` on the exported MJCF, looped over the samples; sanity
  against jaxpitch with MuJoCo's balanced humerus inertia (see
  :mod:`jaxpitch.export`).
* SciPy BFGS and optax L-BFGS on the inner problem of the optimisation (one
  ball, fixed weights, objective scaled by its starting value), with the jitted
  JAX value and gradient; reported: time to reach the value our BFGS reaches
  (within ``REACH_RTOL``), or their final value if they never reach it.
* SciPy BFGS doing the whole nested sweep (outer weight renewal as in
  :func:`jaxpitch.optimize.outer_step`), ball after ball, for the sweep goal.

A peer that is not installed is reported as ``{"skipped": reason}``. JAX
compile time of the functions the peers call is excluded from their times.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
import time

if "numpy" not in sys.modules:  # one BLAS thread for SciPy (see benchmarks/__main__.py)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # entry point: float64

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import bench_scaling as bs  # noqa: E402
from benchmarks.timing import machine, measure, stats_of  # noqa: E402
from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.dynamics import inverse_dynamics  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.motion import Motion, derivatives  # noqa: E402
from jaxpitch.objective import make_args, motion_from_y, n_params, normalise_weights  # noqa: E402
from jaxpitch.optimize import OptimizeConfig  # noqa: E402

#: A peer "reaches" our value v when its scaled objective is <= v + REACH_RTOL |v|.
REACH_RTOL = 1e-5
#: Pinocchio / MuJoCo tau must match ours to this, relative to max |tau| (tests/test_export.py).
PIN_RTOL = 1e-9
MJ_RTOL = 1e-7


def measure_py(fn, repeats: int = 20, warmup: int = 2) -> dict:
    """Run-time statistics of a plain Python callable [s] (nothing to compile)."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "repeats": repeats}


def trajectory(motion: Motion):
    """(q, qd, qdd) of a motion as C-contiguous numpy (T, 12), by jaxpitch's derivative scheme."""
    qd, qdd = derivatives(motion.q, motion.dt)
    return tuple(np.ascontiguousarray(np.asarray(x, dtype=float)) for x in (motion.q, qd, qdd))


_tau_rnea = jax.jit(lambda arm, q, qd, qdd, ball: inverse_dynamics(arm, q, qd, qdd, ball, method="rnea"))


def _rel_err(actual, expected) -> float:
    return float(np.max(np.abs(np.asarray(actual) - np.asarray(expected))) / np.max(np.abs(expected)))


# --------------------------------------------------------------------------
# Pinocchio
# --------------------------------------------------------------------------
def run_pinocchio(motion: Motion, repeats: int = 20, ball_name: str = "baseball") -> dict:
    """Pinocchio RNEA and its derivatives over the motion's samples; {figure: stats or skipped}."""
    try:
        import pinocchio as pin
    except ImportError as e:
        reason = f"skipped: pinocchio not importable ({e}); pip install pin"
        return {k: {"skipped": reason} for k in ("pinocchio_rnea_loop", "pinocchio_rnea_derivatives_loop",
                                                 "pinocchio_rnea_plus_derivatives_loop", "pinocchio_rnea_batched_cpp")}
    from jaxpitch.export import export_urdf

    arm, ball = default_arm(), BALLS[ball_name]
    q, qd, qdd = trajectory(motion)
    n_t = q.shape[0]
    with tempfile.TemporaryDirectory() as d:
        path = export_urdf(arm, f"{d}/arm.urdf", ball, tiny_mass=0, tiny_inertia=0)
        model = pin.buildModelFromUrdf(str(path))
    data = model.createData()
    tau_ours = np.asarray(_tau_rnea(arm, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd), ball))
    tau_pin = np.stack([np.array(pin.rnea(model, data, q[i], qd[i], qdd[i])) for i in range(n_t)])
    err = _rel_err(tau_pin, tau_ours)
    sanity = dict(steps=n_t, max_rel_err_vs_jaxpitch=err, agrees=bool(err <= PIN_RTOL), pinocchio=pin.__version__)

    def rnea_loop():
        for i in range(n_t):
            pin.rnea(model, data, q[i], qd[i], qdd[i])

    def deriv_loop():
        for i in range(n_t):
            pin.computeRNEADerivatives(model, data, q[i], qd[i], qdd[i])

    def both_loop():
        for i in range(n_t):
            pin.rnea(model, data, q[i], qd[i], qdd[i])
            pin.computeRNEADerivatives(model, data, q[i], qd[i], qdd[i])

    out = {
        "pinocchio_rnea_loop": {**measure_py(rnea_loop, repeats), **sanity},
        "pinocchio_rnea_derivatives_loop": {**measure_py(deriv_loop, repeats), "steps": n_t,
                                            "note": "computeRNEADerivatives also returns tau"},
        "pinocchio_rnea_plus_derivatives_loop": {**measure_py(both_loop, repeats), "steps": n_t},
    }
    if hasattr(pin, "rneaInParallel") and hasattr(pin, "ModelPool"):
        pool = pin.ModelPool(model, 1)
        qf, qdf, qddf = (np.asfortranarray(x.T) for x in (q, qd, qdd))
        tau_b = np.asarray(pin.rneaInParallel(1, pool, qf, qdf, qddf))
        out["pinocchio_rnea_batched_cpp"] = {
            **measure_py(lambda: pin.rneaInParallel(1, pool, qf, qdf, qddf), repeats), "steps": n_t, "threads": 1,
            "max_rel_err_vs_jaxpitch": _rel_err(tau_b.T, tau_ours),
            "note": "pinocchio.rneaInParallel on the (12, T) batch: the C++ loop without per-sample Python calls; "
                    "no batched call exists for the derivatives",
        }
    else:
        out["pinocchio_rnea_batched_cpp"] = {"skipped": "skipped: this pinocchio has no rneaInParallel"}
    return out


# --------------------------------------------------------------------------
# MuJoCo
# --------------------------------------------------------------------------
def run_mujoco(motion: Motion, repeats: int = 20, ball_name: str = "baseball") -> dict:
    """mj_inverse over the motion's samples on the exported MJCF; {figure: stats or skipped}."""
    try:
        import mujoco
    except ImportError as e:
        return {"mujoco_inverse_loop": {"skipped": f"skipped: mujoco not importable ({e}); pip install mujoco"}}
    from jaxpitch.export import export_mjcf

    arm, ball = default_arm(), BALLS[ball_name]
    q, qd, qdd = trajectory(motion)
    n_t = q.shape[0]
    with tempfile.TemporaryDirectory() as d:
        path = export_mjcf(arm, f"{d}/arm.xml", ball, tiny_mass=1e-14, tiny_inertia=1e-14, joint_limits=False)  # rigid-body ID only
        m = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(m)
    # MuJoCo balances the humerus inertia (export.py): compare with that arm.
    inertias = []
    for name in ("humerus", "forearm", "hand"):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        w, x, y, z = np.asarray(m.body_iquat[bid]) / np.linalg.norm(m.body_iquat[bid])
        r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        inertias.append(r @ np.diag(m.body_inertia[bid]) @ r.T)
    arm_bal = dataclasses.replace(arm, inertias=jnp.asarray(np.stack(inertias)))
    tau_ours = np.asarray(_tau_rnea(arm_bal, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd), ball))
    tau_mj = np.zeros_like(q)
    for i in range(n_t):
        data.qpos[:], data.qvel[:], data.qacc[:] = q[i], qd[i], qdd[i]
        mujoco.mj_inverse(m, data)
        tau_mj[i] = data.qfrc_inverse
    err = _rel_err(tau_mj, tau_ours)

    def loop():
        for i in range(n_t):
            data.qpos[:], data.qvel[:], data.qacc[:] = q[i], qd[i], qdd[i]
            mujoco.mj_inverse(m, data)

    return {"mujoco_inverse_loop": {**measure_py(loop, repeats), "steps": n_t, "mujoco": mujoco.__version__,
                                    "max_rel_err_vs_jaxpitch": err, "agrees": bool(err <= MJ_RTOL),
                                    "note": "compared with jaxpitch using MuJoCo's balanced humerus inertia"}}


# --------------------------------------------------------------------------
# Optimisers on the inner problem
# --------------------------------------------------------------------------
def _first_reach(trace, target):
    """(time, value) of the first (time, value) pair of trace with value <= target, or None."""
    for t, v in trace:
        if v <= target:
            return t, v
    return None


def _reach_summary(runs, target, our_value):
    """Figure of peer runs: each run is (trace [(t, value)], total_s, iterations, evaluations, final)."""
    hits = [_first_reach(tr, target) for tr, *_ in runs]
    reached = all(h is not None for h in hits)
    final = float(runs[-1][4])
    if reached:
        fig = stats_of(h[0] for h in hits)
        what = "time to reach our BFGS value"
    else:
        fig = stats_of(r[1] for r in runs)
        what = "never reached our BFGS value: time to its own stop, at its final value"
    fig.update(reached=reached, measures=what, our_value=float(our_value), target=float(target), final_value=final,
               iterations=int(runs[-1][2]), evaluations=int(runs[-1][3]),
               total_s=statistics.median(r[1] for r in runs))
    if reached:
        fig["iterations_to_reach"] = next(i + 1 for i, (_, v) in enumerate(runs[-1][0]) if v <= target)
    return fig


def run_scipy_bfgs(args, our_value: float, max_iter: int, gtol_rel: float, repeats: int = 3) -> dict:
    """SciPy BFGS on E(y) / E(0) with the jitted JAX value and gradient (1 ball)."""
    try:
        import scipy.optimize as so
    except ImportError as e:
        return {"skipped": f"skipped: scipy not importable ({e})"}
    y0 = np.zeros(n_params(args))
    e0, g0 = (np.asarray(x) for x in bs.value_and_grad_1(jnp.asarray(y0), args))
    e0 = float(e0)
    gtol = gtol_rel * float(np.max(np.abs(g0))) / e0
    target = our_value + REACH_RTOL * abs(our_value)
    runs = []
    for _ in range(repeats):
        count, trace = [0], []

        def fun(y):
            count[0] += 1
            v, g = bs.value_and_grad_1(jnp.asarray(y), args)
            return float(v) / e0, np.asarray(g) / e0

        t0 = time.perf_counter()

        def cb(intermediate_result):
            trace.append((time.perf_counter() - t0, float(intermediate_result.fun)))

        r = so.minimize(fun, y0, jac=True, method="BFGS", callback=cb, options=dict(maxiter=max_iter, gtol=gtol))
        runs.append((trace, time.perf_counter() - t0, int(r.nit), count[0], float(r.fun)))
    fig = _reach_summary(runs, target, our_value)
    fig["status"] = str(r.message)
    return fig


def _optax_solver(n_y: int, max_iter: int):
    """optax L-BFGS (zoom line search) in one lax.while_loop, recording E per iteration.

    ``n_iter`` (at most ``max_iter``) is a traced argument, so runs of
    different lengths share one compilation.
    """
    import optax
    from optax import tree_utils as otu

    opt = optax.lbfgs()

    @jax.jit
    def solve(args, e0, gtol, n_iter):
        f = lambda yy: bs._loss(yy, args) / e0  # noqa: E731
        vgs = optax.value_and_grad_from_state(f)

        def body(c):
            y, st, k, hist = c
            v, g = vgs(y, state=st)
            u, st = opt.update(g, st, y, value=v, grad=g, value_fn=f)
            y = optax.apply_updates(y, u)
            return y, st, k + 1, hist.at[k].set(otu.tree_get(st, "value"))

        def cond(c):
            _, st, k, _ = c
            g = otu.tree_get(st, "grad")
            return (k < n_iter) & ((k == 0) | (jnp.max(jnp.abs(g)) > gtol))

        y0 = jnp.zeros(n_y)
        hist0 = jnp.full((max_iter,), jnp.nan)
        y, st, k, hist = jax.lax.while_loop(cond, body, (y0, opt.init(y0), jnp.asarray(0), hist0))
        return y, k, hist, f(y)

    return solve


def run_optax_lbfgs(args, our_value: float, max_iter: int, gtol_rel: float, repeats: int = 3) -> dict:
    """optax L-BFGS on E(y) / E(0), stopping at the same relative gradient tolerance (1 ball).

    The solver runs once to convergence recording E per iteration; the time to
    reach our value is then the time of a run cut at the first iteration that
    reaches it (same compiled program, so no per-iteration Python overhead).
    """
    try:
        solve = _optax_solver(n_params(args), max_iter)
    except ImportError as e:
        return {"skipped": f"skipped: optax not importable ({e})"}
    n_y = n_params(args)
    e0, g0 = bs.value_and_grad_1(jnp.zeros(n_y), args)
    gtol = gtol_rel * float(jnp.max(jnp.abs(g0))) / float(e0)
    target = our_value + REACH_RTOL * abs(our_value)
    full = measure(solve, args, e0, gtol, max_iter, repeats=repeats, warmup=0)
    _, k, hist, final = solve(args, e0, gtol, max_iter)
    k, hist = int(k), np.asarray(hist)[: int(k)]
    hit = np.flatnonzero(hist <= target)
    fig = dict(reached=bool(hit.size), our_value=float(our_value), target=float(target), final_value=float(final),
               iterations=k, total_s=full["median_s"], compile_s=full["compile_s"])
    if hit.size:
        k_hit = int(hit[0]) + 1
        cut = measure(solve, args, e0, gtol, k_hit, repeats=repeats, warmup=0)
        fig.update({kk: cut[kk] for kk in ("median_s", "min_s", "max_s", "repeats")},
                   measures="time to reach our BFGS value", iterations_to_reach=k_hit)
    else:
        fig.update({kk: full[kk] for kk in ("median_s", "min_s", "max_s", "repeats")},
                   measures="never reached our BFGS value: time to its own stop, at its final value")
    return fig


# --------------------------------------------------------------------------
# SciPy doing the whole nested sweep
# --------------------------------------------------------------------------
def scipy_sweep(motion: Motion, names, config: OptimizeConfig = OptimizeConfig(), warmup: bool = True) -> dict:
    """The nested optimisation of jaxpitch.optimize (weight renewal, inner BFGS) with SciPy BFGS inside.

    Ball after ball (SciPy is sequential), same rule, tolerances and limits as
    :func:`jaxpitch.optimize.outer_step`: weights renewed at the current motion,
    E scaled by its value there, inner gtol = gtol_rel * |g0|_inf or the relative
    gradient gtol_value (by a callback), outer stop when max |delta theta| <
    outer_tol. No warm start (SciPy's BFGS takes no initial inverse Hessian).
    Returns per-ball final E and timings.
    """
    import scipy.optimize as so

    arm, s, inner = default_arm(), config.objective, config.inner
    duration = motion.t[-1] - motion.t[0]
    if warmup:  # compile the eager helper ops once, outside the timing
        scipy_sweep(motion, list(names)[:1], dataclasses.replace(
            config, inner=dataclasses.replace(inner, max_iter=1), max_outer=1), warmup=False)
    values, iters, evals, outers, per_ball = {}, {}, {}, {}, {}
    t_all = time.perf_counter()
    for name in names:
        t_ball = time.perf_counter()
        ball = BALLS[name]
        q = motion.q
        it = ev = k = 0
        for k in range(1, config.max_outer + 1):
            start = Motion(t=motion.t, q=q)
            w = normalise_weights(bs._term_values(arm, ball, start), duration, s)
            args = make_args(arm, start, ball, s, weights=w)
            y0 = np.zeros(n_params(args))
            e0, g0 = bs.value_and_grad_1(jnp.asarray(y0), args)
            e0 = float(e0)
            count = [0]
            last = {}

            def fun(y, args=args, e0=e0, count=count, last=last):
                count[0] += 1
                v, g = bs.value_and_grad_1(jnp.asarray(y), args)
                last.update(x=np.array(y), f=float(v) / e0, g=np.asarray(g) / e0)
                return last["f"], last["g"]

            def stationary(intermediate_result):  # SciPy passes its OptimizeResult only to a callback whose sole
                # parameter has this name (a second parameter, even with a default, made it pass the bare x)
                # our relative-gradient test (BFGSSettings.gtol_value): SciPy has none, so stop it here
                if inner.gtol_value > 0 and np.array_equal(last.get("x"), intermediate_result.x) and \
                        np.max(np.abs(last["g"])) <= inner.gtol_value * abs(last["f"]):
                    raise StopIteration

            gtol = max(inner.gtol, inner.gtol_rel * float(jnp.max(jnp.abs(g0)))) / e0
            r = so.minimize(fun, y0, jac=True, method="BFGS", callback=stationary,
                            options=dict(maxiter=inner.max_iter, gtol=gtol))
            it, ev = it + int(r.nit), ev + count[0]
            new_q = motion_from_y(jnp.asarray(r.x), args).q
            change = float(jnp.max(jnp.abs(new_q - q)))
            q = new_q
            values[name] = float(r.fun) * e0
            if change < config.outer_tol:
                break
        iters[name], evals[name], outers[name] = it, ev, k
        per_ball[name] = time.perf_counter() - t_ball
    return dict(total_s=time.perf_counter() - t_all, values=values, iterations=iters, evaluations=evals,
                outer_iterations=outers, seconds_per_ball=per_ball)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--repeats", type=int, default=20, help="timed repetitions of the Pinocchio / MuJoCo loops")
    a = p.parse_args(argv)
    m = bs.motion_with_steps(None)
    print(f"machine: {machine()}")
    for name, st in {**run_pinocchio(m, a.repeats), **run_mujoco(m, a.repeats)}.items():
        if "skipped" in st:
            print(f"  {name:40s} {st['skipped']}")
        else:
            print(f"  {name:40s} {1e3 * st['median_s']:.3f} ms ({1e3 * st['min_s']:.3f}-{1e3 * st['max_s']:.3f})")


if __name__ == "__main__":
    main()
