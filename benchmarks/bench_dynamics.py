"""Inverse dynamics over a (301, 12) trajectory: value, and a scalar loss with its gradient.

    python -m benchmarks.bench_dynamics [--steps 301] [--repeats 50]

The 12-joint algorithms (trace-form Lagrange, recursive Newton-Euler) and the
objective's arm pass (Newton-Euler over the 7 arm joints on a precomputed trunk
motion, with the ball's path), float64, a held baseball. Prints median (min-max) over repeats after warm-up, with compile time
apart, and the machine. Speed is reported here, never asserted in tests.
"""

from __future__ import annotations

import argparse
import json

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.timing import fmt_ms, machine, measure  # noqa: E402
from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.dynamics import arm_newton_euler, inverse_dynamics, trunk_motion  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402


def run(steps: int = 301, repeats: int = 50) -> dict:
    """Benchmark the three algorithms; returns {name: measure() stats}.

    trace / rnea: the 12-joint algorithms (``inverse_dynamics``); arm: the
    objective's hot path, ``arm_newton_euler`` over joints 5..11 with the trunk
    motion precomputed (as ``objective.make_args`` does), which also returns the
    ball's path; its loss adds the ball's velocity so that part is timed too.
    """
    arm, ball = default_arm(), BALLS["baseball"]
    rng = np.random.default_rng(0)
    q, qd, qdd = (jnp.asarray(rng.normal(size=(steps, 12)) * s) for s in (1.0, 5.0, 50.0))
    out = {}
    for method in ("trace", "rnea"):
        value = jax.jit(lambda a, b, c, m=method: inverse_dynamics(arm, a, b, c, ball, method=m))

        def loss(a, b, c, m=method):
            tau = inverse_dynamics(arm, a, b, c, ball, method=m)
            return jnp.sum(tau[:, 5:] ** 2)

        vg = jax.jit(jax.value_and_grad(loss, argnums=(0, 1, 2)))
        out[f"{method}_value"] = measure(value, q, qd, qdd, repeats=repeats)
        out[f"{method}_value_and_grad"] = measure(vg, q, qd, qdd, repeats=repeats)
        hlo = vg.lower(q, qd, qdd).compile().as_text()
        out[f"{method}_value_and_grad"]["hlo_lines"] = len(hlo.splitlines())

    trunk = trunk_motion(arm, q.T, qd.T, qdd.T)
    qa, qda, qdda = q.T[5:], qd.T[5:], qdd.T[5:]
    arm_value = jax.jit(lambda a, b, c: arm_newton_euler(arm, trunk, a, b, c, ball))

    def arm_loss(a, b, c):
        o = arm_newton_euler(arm, trunk, a, b, c, ball)
        return jnp.sum((o.tau_free[5:] + o.tau_ball[5:]) ** 2) + jnp.sum(o.ball_velocity**2)

    arm_vg = jax.jit(jax.value_and_grad(arm_loss, argnums=(0, 1, 2)))
    out["arm_value"] = measure(arm_value, qa, qda, qdda, repeats=repeats)
    out["arm_value_and_grad"] = measure(arm_vg, qa, qda, qdda, repeats=repeats)
    out["arm_value_and_grad"]["hlo_lines"] = len(arm_vg.lower(qa, qda, qdda).compile().as_text().splitlines())
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--steps", type=int, default=301, help="time samples of the trajectory (default 301)")
    p.add_argument("--repeats", type=int, default=50, help="timed repetitions (default 50)")
    p.add_argument("--json", action="store_true", help="print the raw numbers as JSON")
    a = p.parse_args(argv)
    res = run(a.steps, a.repeats)
    print(f"machine: {machine()}")
    print(f"inverse dynamics, ({a.steps}, 12) trajectory, float64, held baseball")
    for name, st in res.items():
        print(f"  {name:24s} {fmt_ms(st)}   compile {st['compile_s']:.2f} s")
    if a.json:
        print(json.dumps({"machine": machine(), "results": res}, indent=1))


if __name__ == "__main__":
    main()
