"""The paper's nested optimisation (Figure 3): BFGS inner loop, weight-renewal outer loop.

Inner loop: BFGS (:mod:`jaxpitch.bfgs`) on eq. (4) under fixed weights until it
converges. Outer loop: restart from the converged motion with the weights
renewed by the same normalisation rule, until the motion stops changing
(max |delta theta| < ``outer_tol``) or ``max_outer`` is reached. Both loops are
``lax.while_loop``s, so :func:`optimize` jits and vmaps over a stacked batch of
balls (the sweep does this); a member that has converged stops changing.

To keep BFGS well scaled the inner problem minimises E / E(start of the outer
iteration); this constant factor does not move the minimiser. Every reported
value is the unscaled E of eq. (4).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpitch import bfgs
from jaxpitch.motion import Motion
from jaxpitch.objective import (
    Aux, N_TERMS, ObjectiveSettings, make_args, motion_from_y, n_params, normalise_weights, objective, terms_of_arm,
)


@dataclasses.dataclass(frozen=True)
class OptimizeConfig:
    """Settings of the nested optimisation (static, hashable).

    objective: the objective's settings; inner: BFGS settings of the inner loop;
    max_outer: outer iterations (weight renewals) at most; outer_tol: the motion
    has stopped changing when max |delta theta5..11| < outer_tol [rad];
    progress_every: when > 0, the inner BFGS prints iteration, value and
    gradient norm every so many iterations (a host callback; off by default).
    """

    objective: ObjectiveSettings = ObjectiveSettings()
    inner: bfgs.BFGSSettings = bfgs.BFGSSettings(max_iter=150, gtol=0.0, gtol_rel=1e-5, ftol=1e-10)
    max_outer: int = 4
    outer_tol: float = 1e-3
    progress_every: int = 0


class Result(NamedTuple):
    """The outcome of :func:`optimize` for one ball (leading ball axis under vmap).

    q: converged motion [m, rad] (N, 12); value: final E; aux: its terms
    (:class:`jaxpitch.objective.Aux`); weights: final W0..W4 (5,);
    status: inner BFGS status of the last outer iteration (bfgs.STATUS_NAMES);
    converged: the outer loop met outer_tol; outer_iterations; iterations and
    evaluations: totals over all inner loops; history: E per inner iteration
    per outer iteration (max_outer, max_iter + 1), NaN where not run;
    weight_history: (max_outer, 5), NaN where not run; change: max |delta theta|
    per outer iteration [rad] (max_outer,).
    """

    q: jax.Array
    value: jax.Array
    aux: Aux
    weights: jax.Array
    status: jax.Array
    converged: jax.Array
    outer_iterations: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    history: jax.Array
    weight_history: jax.Array
    change: jax.Array


def _scaled(y, args_scale):
    args, scale = args_scale
    e, aux = objective(y, args)
    return e / scale, aux


class OuterStep(NamedTuple):
    """One outer iteration: weights renewed at q, then one converged inner loop.

    q: the new motion [m, rad] (N, 12); value, aux: E and its terms there;
    weights: the renewed W0..W4 (5,); status, iterations, evaluations: of the
    inner BFGS; history: E per inner iteration (max_iter + 1,); change: max
    |delta theta| of the step [rad].
    """

    q: jax.Array
    value: jax.Array
    aux: Aux
    weights: jax.Array
    status: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    history: jax.Array
    change: jax.Array


def outer_step(arm, t, q, ball, config: OptimizeConfig = OptimizeConfig()) -> OuterStep:
    """Renew the weights at the motion (t, q) and run the inner BFGS loop to convergence.

    Args: arm; t: grid [s] (N,); q: current motion [m, rad] (N, 12); ball; config.
    The building block of :func:`optimize` and of the resumable sweep
    (:mod:`jaxpitch.sweep`), which calls it once per outer iteration.
    """
    s = config.objective
    start = Motion(t=t, q=q)
    args = make_args(arm, ball, start, s, weights=jnp.ones(N_TERMS, q.dtype))
    # The terms at y = 0 give both the renewed weights and E(0) = sum W_k J_k:
    # no separate objective evaluation (each one is another copy of the
    # dynamics for XLA to compile).
    vals = terms_of_arm(arm, ball, args.trunk, t, args.arm0).values
    w = normalise_weights(vals, t[-1] - t[0], s)
    args = dataclasses.replace(args, weights=w)
    e0 = jnp.sum(w * vals)
    y0 = jnp.zeros(n_params(args), q.dtype)
    res = bfgs.minimize(_scaled, y0, (args, e0), config.inner, has_aux=True, progress_every=config.progress_every)
    new_q = motion_from_y(res.y, args).q
    value, aux = res.value * e0, res.aux  # the best iterate's E (unscaled) and terms, as BFGS kept them
    return OuterStep(q=new_q, value=value, aux=aux, weights=w, status=res.status, iterations=res.iterations,
                     evaluations=res.evaluations, history=res.history * e0, change=jnp.max(jnp.abs(new_q - q)))


def optimize(arm, motion: Motion, ball, config: OptimizeConfig = OptimizeConfig()) -> Result:
    """Optimise theta5..theta11 of ``motion`` for ``ball`` (paper Figure 3).

    Args:
      arm: the model; motion: the initial motion (N samples); ball: one ball
        (vmap this function over a stacked batch of balls for several).
      config: :class:`OptimizeConfig`.
    Returns:
      :class:`Result`. Failures are status codes, never exceptions.
    """
    n_outer, n_hist = config.max_outer, config.inner.max_iter + 1
    dtype = motion.q.dtype

    def outer_body(state):
        k, q, _, _, _, iters, evals, hist, whist, change, _ = state
        st = outer_step(arm, motion.t, q, ball, config)
        return (
            k + 1, st.q, st.value, st.aux, st.weights, iters + st.iterations, evals + st.evaluations,
            hist.at[k].set(st.history), whist.at[k].set(st.weights), change.at[k].set(st.change), st.status,
        )

    def outer_cond(state):
        k, change = state[0], state[9]
        moved = jnp.where(k > 0, change[jnp.maximum(k - 1, 0)] >= config.outer_tol, True)
        return (k < n_outer) & moved

    shapes = jax.eval_shape(lambda: outer_step(arm, motion.t, motion.q, ball, config))
    aux0 = jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), shapes.aux)
    init = (
        jnp.asarray(0), motion.q, jnp.asarray(jnp.nan, dtype), aux0, jnp.ones(N_TERMS, dtype),
        jnp.asarray(0), jnp.asarray(0), jnp.full((n_outer, n_hist), jnp.nan, dtype),
        jnp.full((n_outer, N_TERMS), jnp.nan, dtype), jnp.full((n_outer,), jnp.nan, dtype),
        jnp.asarray(bfgs.RUNNING, shapes.status.dtype),
    )
    k, q, value, aux, w, iters, evals, hist, whist, change, status = jax.lax.while_loop(outer_cond, outer_body, init)
    converged = change[jnp.maximum(k - 1, 0)] < config.outer_tol
    return Result(q=q, value=value, aux=aux, weights=w, status=status, converged=converged,
                  outer_iterations=k, iterations=iters, evaluations=evals, history=hist,
                  weight_history=whist, change=change)
