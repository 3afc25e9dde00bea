"""The objective's value + gradient: one ball, a vmapped batch of balls, and its scaling.

    python -m benchmarks.bench_scaling [--steps 151 301 601 1201] [--batches 1 8 32 64] [--repeats 30]

Float64, the default arm and motion, the default ObjectiveSettings (B-splines),
weights normalised per ball at the initial motion, a small random y per ball.
Every figure is median / min / max over ``repeats`` calls after warm-up, with
the first call (trace + compile + one run) reported apart as ``compile_s``.

Helpers shared with :mod:`benchmarks.__main__` and :mod:`benchmarks.bench_peers`:
:func:`setup_args`, :func:`stack_args`, :data:`value_and_grad_1`,
:data:`value_and_grad_batch`. A ball's name and shape are labels outside its
pytree structure, so one compilation serves all balls and ObjectiveArgs of
different balls stack directly (bench_optimize.py instead strips the ball from
the args and vmaps the stacked balls separately; both run the same computation).
"""

from __future__ import annotations

import argparse
import json

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the objective

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.timing import fmt_ms, machine, measure  # noqa: E402
from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.motion import Motion, default_motion, resample  # noqa: E402
from jaxpitch.objective import ObjectiveSettings, make_args, n_params, normalise_weights, objective, terms  # noqa: E402

BALL_NAMES = tuple(BALLS)


@jax.jit
def _term_values(arm, ball, motion):
    return terms(arm, motion, ball).values


def motion_with_steps(steps: int | None) -> Motion:
    """The default motion, or that motion resampled to ``steps`` samples over the same window."""
    m = default_motion()
    if steps is None or steps == m.t.shape[0]:
        return m
    t = np.asarray(m.t)
    return resample(m, np.linspace(t[0], t[-1], steps))


def setup_args(names=BALL_NAMES, motion: Motion | None = None, settings: ObjectiveSettings = ObjectiveSettings()):
    """ObjectiveArgs per ball (weights by the paper's rule at ``motion``).

    Same as :func:`jaxpitch.objective.make_args` with ``weights=None``, but the
    terms are evaluated by one jitted function instead of eagerly (eager is
    ~3 s per ball on this CPU).
    """
    arm = default_arm()
    motion = default_motion() if motion is None else motion
    out = []
    for n in names:
        ball = BALLS[n]
        w = normalise_weights(_term_values(arm, ball, motion), motion.t[-1] - motion.t[0], settings)
        out.append(make_args(arm, motion, ball, settings, weights=w))
    return out


def stack_args(args_list):
    """Stack ObjectiveArgs of balls along a new leading axis."""
    return jax.tree.map(lambda *x: jnp.stack(x), *args_list)


def sample_y(args, seed: int = 0, scale: float = 0.01):
    """A small random parameter vector (so different members do different work)."""
    return jnp.asarray(np.random.default_rng(seed).normal(size=n_params(args)) * scale)


def _loss(y, args):
    return objective(y, args)[0]


#: E and dE/dy for one ball: (y (n,), ObjectiveArgs) -> (E, grad (n,)).
value_and_grad_1 = jax.jit(jax.value_and_grad(_loss))
#: The same, vmapped: (Y (B, n), stacked ObjectiveArgs) -> (E (B,), grad (B, n)).
value_and_grad_batch = jax.jit(jax.vmap(jax.value_and_grad(_loss)))
#: Evaluations per call of :func:`value_and_grad_in_loop`.
IN_LOOP_EVALUATIONS = 50


@jax.jit
def value_and_grad_in_loop(y, args):
    """``IN_LOOP_EVALUATIONS`` value + gradient evaluations in one compiled ``lax.fori_loop``: what an
    evaluation costs inside the optimiser's loop, with no Python dispatch per call. Each evaluation
    starts from the previous point moved by 1e-12 of its gradient (so none can be hoisted) and keeps
    the aux (as BFGS does); returns the summed values and the last point."""

    def body(_, carry):
        point, total = carry
        (e, aux), g = jax.value_and_grad(objective, has_aux=True)(point, args)
        return point - 1e-12 * g, total + e + 0.0 * jnp.sum(aux.peak_torque)

    return jax.lax.fori_loop(0, IN_LOOP_EVALUATIONS, body, (y, jnp.zeros((), y.dtype)))


def hlo_lines(fn, *args) -> int:
    """Line count of the optimised HLO of a jitted ``fn`` (cached executable: no recompilation)."""
    return len(fn.lower(*args).compile().as_text().splitlines())


def batch_inputs(args_list, batch: int):
    """Y (B, n) and stacked args for ``batch`` members, cycling through ``args_list``."""
    members = [args_list[i % len(args_list)] for i in range(batch)]
    ys = jnp.stack([sample_y(a, seed=i) for i, a in enumerate(members)])
    return ys, stack_args(members)


def run_objective(repeats: int = 50, n_balls: int = 8, steps: int | None = None,
                  settings: ObjectiveSettings = ObjectiveSettings(), hlo: bool = True) -> dict:
    """Section 2: value + gradient for one ball and for ``n_balls`` vmapped; {figure: stats}."""
    motion = motion_with_steps(steps)
    names = [BALL_NAMES[i % len(BALL_NAMES)] for i in range(n_balls)]
    args = setup_args(names[: len(BALL_NAMES)], motion, settings)
    y1 = sample_y(args[0])
    one = measure(value_and_grad_1, y1, args[0], repeats=repeats)
    loop = measure(value_and_grad_in_loop, y1, args[0], repeats=max(1, repeats // 5), warmup=2)
    loop.update({k: loop[k] / IN_LOOP_EVALUATIONS for k in ("median_s", "min_s", "max_s")},
                evaluations_per_call=IN_LOOP_EVALUATIONS, note="per evaluation, inside one compiled loop")
    ys, stacked = batch_inputs(args, n_balls)
    many = measure(value_and_grad_batch, ys, stacked, repeats=repeats)
    n_t = int(motion.t.shape[0])
    one.update(steps=n_t, balls=1, n_params=int(y1.size))
    many.update(steps=n_t, balls=n_balls, n_params=int(y1.size), per_ball_s=many["median_s"] / n_balls)
    if hlo:
        one["hlo_lines"] = hlo_lines(value_and_grad_1, y1, args[0])
        many["hlo_lines"] = hlo_lines(value_and_grad_batch, ys, stacked)
    return {
        "value_and_grad_1_ball": one,
        "value_and_grad_1_ball_in_loop": loop,
        f"value_and_grad_{n_balls}_balls_vmapped": many,
        "derived": {
            f"cost_ratio_{n_balls}_vs_1": many["median_s"] / one["median_s"],
            f"per_ball_cost_ratio_{n_balls}_vs_1": many["median_s"] / n_balls / one["median_s"],
        },
    }


def linear_fit(x, t) -> dict:
    """Least-squares t = a + b x, its R^2 and worst relative residual; log-log slope of t vs x."""
    x, t = np.asarray(x, float), np.asarray(t, float)
    b, a = np.polyfit(x, t, 1)
    pred = a + b * x
    ss_res, ss_tot = float(np.sum((t - pred) ** 2)), float(np.sum((t - t.mean()) ** 2))
    slope = float(np.polyfit(np.log(x), np.log(t), 1)[0])
    return dict(intercept_s=float(a), slope_s=float(b), r2=1.0 - ss_res / ss_tot if ss_tot > 0 else 1.0,
                max_rel_residual=float(np.max(np.abs(t - pred) / t)), loglog_slope=slope)


def run_scaling(steps=(151, 301, 601, 1201), batches=(1, 8, 32, 64), repeats: int = 30,
                settings: ObjectiveSettings = ObjectiveSettings(), batch_steps: int | None = None) -> dict:
    """Section 4: value + gradient vs time steps (one ball) and vs batch size (vmapped).

    A batch of 1 is the unbatched function (as in section 2); larger batches
    repeat the 8 balls. Returns {figure: stats, "derived": {...}}.
    """
    out, per_step = {}, []
    for n in steps:
        (a,) = setup_args(["baseball"], motion_with_steps(n), settings)
        st = measure(value_and_grad_1, sample_y(a), a, repeats=repeats)
        st.update(steps=int(n), per_step_s=st["median_s"] / n)
        out[f"value_and_grad_{n}_steps"] = st
        per_step.append(st["median_s"])
    args = setup_args(BALL_NAMES, motion_with_steps(batch_steps), settings)
    per_ball = []
    for b in batches:
        if b == 1:
            st = measure(value_and_grad_1, sample_y(args[0]), args[0], repeats=repeats)
        else:
            st = measure(value_and_grad_batch, *batch_inputs(args, b), repeats=repeats)
        st.update(balls=int(b), per_ball_s=st["median_s"] / b)
        out[f"value_and_grad_{b}_balls"] = st
        per_ball.append(st["median_s"] / b)
    derived = {"steps_fit": linear_fit(steps, per_step) if len(steps) >= 2 else {}}
    derived["per_ball_ratio_largest_vs_1"] = per_ball[-1] / per_ball[0]
    return {**out, "derived": derived}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, nargs="+", default=[151, 301, 601, 1201], help="time-step counts")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 8, 32, 64], help="batch sizes (balls)")
    p.add_argument("--repeats", type=int, default=30, help="timed repetitions (default 30)")
    p.add_argument("--json", action="store_true", help="print the raw numbers as JSON")
    a = p.parse_args(argv)
    res = {"objective": run_objective(a.repeats), "scaling": run_scaling(a.steps, a.batches, a.repeats)}
    print(f"machine: {machine()}")
    for sec, figs in res.items():
        print(sec)
        for name, st in figs.items():
            if name != "derived":
                print(f"  {name:36s} {fmt_ms(st)}   compile {st['compile_s']:.2f} s")
        print(f"  derived: {figs['derived']}")
    if a.json:
        print(json.dumps({"machine": machine(), "results": res}, indent=1))
    return res


if __name__ == "__main__":
    main()
