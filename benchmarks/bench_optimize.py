"""The inner optimisation on the real objective: ours (1 and 8 balls) vs SciPy BFGS and optax L-BFGS.

    python -m benchmarks.bench_optimize [--max-iter 150] [--n-basis 30]

One inner loop (fixed weights) from the default motion, B-spline
parameterisation, objective scaled by its starting value. Reports time to
convergence (compile apart), time per iteration, iterations, evaluations and
the final objective of each solver, so values are compared at equal work.
Speed is reported here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the optimiser

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.timing import machine  # noqa: E402
from jaxpitch import bfgs  # noqa: E402
from jaxpitch.balls import BALLS, stack_balls  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.motion import default_motion  # noqa: E402
from jaxpitch.objective import ObjectiveSettings, make_args, n_params, objective  # noqa: E402


def _scaled(y, a):
    args, e0 = a
    e, aux = objective(y, args)
    return e / e0, aux


def setup(n_basis: int, names):
    arm, m = default_arm(), default_motion()
    s = ObjectiveSettings(n_basis=n_basis)
    args = [make_args(arm, m, BALLS[n], s) for n in names]
    e0 = [objective(jnp.zeros(n_params(a)), a)[0] for a in args]
    return args, e0


def timed(fn, *a):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn(*a))
    return out, first - (time.perf_counter() - t0), time.perf_counter() - t0


def run(max_iter: int = 150, n_basis: int = 30) -> dict:
    """All solvers on the same problem; returns {solver: stats}."""
    settings = bfgs.BFGSSettings(max_iter=max_iter, gtol=0.0, gtol_rel=1e-5, ftol=1e-10)
    res = {}
    (args1,), (e01,) = setup(n_basis, ["baseball"])
    n_y = n_params(args1)
    y0 = jnp.zeros(n_y)
    one = jax.jit(lambda a: bfgs.minimize(_scaled, y0, a, settings, has_aux=True))
    out, compile_s, run_s = timed(one, (args1, e01))
    it = int(out.iterations)
    res["jaxpitch BFGS, 1 ball"] = dict(compile_s=compile_s, run_s=run_s, iterations=it, evaluations=int(out.evaluations),
                                        per_iteration_s=run_s / max(it, 1), value=float(out.value),
                                        status=bfgs.STATUS_NAMES[int(out.status)])

    names = list(BALLS)
    args8, e08 = setup(n_basis, names)
    batch = jax.tree.map(lambda *x: jnp.stack(x), *[(dataclass_noball(a), e) for a, e in zip(args8, e08)])
    balls = stack_balls([BALLS[n] for n in names])
    eight = jax.jit(jax.vmap(lambda a, b: bfgs.minimize(_scaled, y0, (with_ball(a[0], b), a[1]), settings, has_aux=True)))
    out8, compile8, run8 = timed(eight, batch, balls)
    it8 = int(np.max(out8.iterations))
    res["jaxpitch BFGS, 8 balls vmapped"] = dict(
        compile_s=compile8, run_s=run8, iterations=it8, evaluations=int(np.sum(out8.evaluations)),
        per_iteration_s=run8 / max(it8, 1), value=float(out8.value[0]),
        values=dict(zip(names, map(float, out8.value))), cost_ratio_8_vs_1=run8 / run_s)

    # SciPy BFGS with the jitted JAX value and gradient.
    try:
        import scipy.optimize as so

        vg = jax.jit(jax.value_and_grad(lambda y: _scaled(y, (args1, e01))[0]))
        jax.block_until_ready(vg(y0))
        count = [0]

        def fun(y):
            count[0] += 1
            v, g = vg(jnp.asarray(y))
            return float(v), np.asarray(g)

        t0 = time.perf_counter()
        sr = so.minimize(fun, np.zeros(n_y), jac=True, method="BFGS", options=dict(maxiter=max_iter, gtol=1e-5))
        dt = time.perf_counter() - t0
        res["scipy BFGS (jitted JAX gradient)"] = dict(run_s=dt, iterations=int(sr.nit), evaluations=count[0],
                                                       per_iteration_s=dt / max(sr.nit, 1), value=float(sr.fun),
                                                       status=str(sr.message))
    except ImportError:
        res["scipy BFGS (jitted JAX gradient)"] = dict(skipped="scipy not installed")

    # optax L-BFGS with its zoom line search, in a lax.while_loop.
    import optax

    opt = optax.lbfgs()
    f = lambda y: _scaled(y, (args1, e01))[0]  # noqa: E731
    vgs = optax.value_and_grad_from_state(f)

    def solve(y):
        def body(c):
            y, st, k = c
            v, g = vgs(y, state=st)
            u, st = opt.update(g, st, y, value=v, grad=g, value_fn=f)
            return optax.apply_updates(y, u), st, k + 1

        def cond(c):
            y, st, k = c
            g = optax.tree_utils.tree_get(st, "grad")
            return (k < max_iter) & ((k == 0) | (optax.tree_utils.tree_norm(g) > 1e-7))

        y, st, k = jax.lax.while_loop(cond, body, (y, opt.init(y), 0))
        return y, k

    solve = jax.jit(solve)
    (yo, ko), compile_o, run_o = timed(solve, y0)
    res["optax L-BFGS"] = dict(compile_s=compile_o, run_s=run_o, iterations=int(ko), per_iteration_s=run_o / max(int(ko), 1),
                               value=float(f(yo)))
    return res


def dataclass_noball(a):
    """ObjectiveArgs without the ball (balls are vmapped separately: static names differ)."""
    import dataclasses

    return dataclasses.replace(a, ball=None)


def with_ball(a, b):
    import dataclasses

    return dataclasses.replace(a, ball=b)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--max-iter", type=int, default=150, help="iterations at most for every solver (default 150)")
    p.add_argument("--n-basis", type=int, default=30, help="B-splines per joint (default 30)")
    a = p.parse_args(argv)
    res = run(a.max_iter, a.n_basis)
    print(f"machine: {machine()}")
    print(f"inner optimisation, default motion, {a.n_basis} B-splines per joint, objective scaled to 1 at the start")
    for name, st in res.items():
        if "skipped" in st:
            print(f"  {name:36s} skipped: {st['skipped']}")
            continue
        comp = f"compile {st['compile_s']:.1f} s, " if "compile_s" in st else ""
        print(f"  {name:36s} {comp}run {st['run_s']:.2f} s, {st['iterations']} it "
              f"({1e3 * st['per_iteration_s']:.1f} ms/it), final scaled E {st['value']:.5f}")
    return res


if __name__ == "__main__":
    main()
