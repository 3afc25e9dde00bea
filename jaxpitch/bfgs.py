"""BFGS quasi-Newton minimiser, jit-able and vmap-able, driven by one ``lax.while_loop``.

Method (Nocedal & Wright, *Numerical Optimization*, 2nd ed., 2006):

- Iteration: N&W Algorithm 6.1 (BFGS method). Search direction
  ``p_k = -H_k grad f_k`` (N&W eq. 6.18), step ``y_{k+1} = y_k + alpha_k p_k``
  with ``alpha_k`` from a strong Wolfe line search (N&W Alg. 3.5 + 3.6 with a
  secant zoom, :mod:`jaxpitch.linesearch`; constants c1, c2 of eq. 3.7).
- Inverse-Hessian update, N&W eq. 6.17:

      H_{k+1} = (I - rho s y^T) H_k (I - rho y s^T) + rho s s^T,   rho = 1 / (y^T s)   (eq. 6.14)

  with ``s = y_{k+1} - y_k`` and ``y = grad f_{k+1} - grad f_k`` (eq. 6.5),
  evaluated in the expanded form
  ``H - rho (s (Hy)^T + (Hy) s^T) + (rho^2 y^T H y + rho) s s^T``.
- Initial inverse Hessian: ``H_0 = I`` for the first direction, rescaled
  before the first update to ``H_0 = (y^T s)/(y^T y) I`` (N&W eq. 6.20).
- Curvature guard: the update is skipped when
  ``y^T s <= curvature_eps * ||s|| ||y||`` (the curvature condition (6.7)
  fails numerically), so ``H`` stays symmetric positive definite (N&W
  section 6.1, "skip the update"). If rounding ever makes ``p_k`` not a
  descent direction, ``H`` is reset to the identity for that step.
- Initial trial step of the line search: ``alpha = 1`` (N&W section 3.5:
  "for quasi-Newton methods the step alpha_0 = 1 should always be used"),
  except for the first iteration, where ``H_0 = I`` is not scaled and
  ``alpha = min(1, 1/||grad f_0||_2)`` (a unit-length first step, as in
  scipy's BFGS).

Termination (per member): ``||grad f_k||_inf <= max(gtol, gtol_rel ||grad f_0||_inf,
gtol_value |f_k|)`` (CONVERGED: a stationary point; ``gtol_value`` is the relative
gradient of Dennis & Schnabel 1996, section 7.2, with typical |y| = 1 and typical
f = f); optional relative decrease
``(f_k - f_{k+1}) <= ftol max(|f_k|, |f_{k+1}|, 1)`` (STALLED: it stopped
changing, which is not a stationary point; disabled with ``ftol=0``); ``max_iter``
iterations (MAX_ITERATIONS); a failed line search (STALLED, or NONFINITE when the
search met non-finite values); a non-finite starting value/gradient (NONFINITE).
Only the gradient test gives CONVERGED. Failures are reported through ``status``,
never raised.

The line search only accepts finite points with sufficient decrease, so the
iterates are finite and their values decrease monotonically: the current
iterate is always the best finite iterate. When a line search fails it still
moves to the best finite sufficient-decrease point it found (if any) before
stopping.

Usage::

    res = jax.jit(lambda y0: minimize(fn, y0, args))(y0)
    batch = jax.jit(jax.vmap(lambda y0: minimize(fn, y0, args)))(Y0)   # (B, n)
"""

from __future__ import annotations

import dataclasses
import functools
import logging
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax
from jax.flatten_util import ravel_pytree

from jaxpitch import log as _log_convention  # noqa: F401 - the jaxpitch logger's NullHandler
from jaxpitch.linesearch import (
    search_finished, search_result, search_start, search_trial, search_update, strong_wolfe_search,
    value_and_grad_with_aux,
)

__all__ = [
    "RUNNING",
    "CONVERGED",
    "MAX_ITERATIONS",
    "LINESEARCH_FAILED",
    "STALLED",
    "NONFINITE",
    "STATUS_NAMES",
    "BFGSSettings",
    "BFGSState",
    "BFGSResult",
    "init",
    "step",
    "terminate",
    "minimize",
]

#: Internal status of a member that is still iterating (never in a BFGSResult).
RUNNING = -1
#: Gradient (or, if enabled, relative decrease) tolerance reached.
CONVERGED = 0
#: ``max_iter`` iterations done without convergence.
MAX_ITERATIONS = 1
#: No progress above the gradient tolerance: the line search found no strong Wolfe
#: step (finite values throughout), or the ``ftol`` decrease test stopped it.
STALLED = 2
#: The former name of STALLED.
LINESEARCH_FAILED = STALLED
#: Non-finite value or gradient at the start or met by a failed line search.
NONFINITE = 3

STATUS_NAMES = {
    RUNNING: "running",
    CONVERGED: "converged",
    MAX_ITERATIONS: "max_iterations",
    STALLED: "stalled",
    NONFINITE: "nonfinite",
}


@dataclasses.dataclass(frozen=True)
class BFGSSettings:
    """Settings of :func:`minimize` (frozen; a pytree with no leaves, every field static).

    Attributes:
        max_iter: maximum number of BFGS iterations (also the length - 1 of
            ``BFGSResult.history``).
        gtol: absolute tolerance on ``||grad f||_inf``.
        gtol_rel: relative tolerance: converged when
            ``||grad f_k||_inf <= max(gtol, gtol_rel * ||grad f_0||_inf, ...)``.
        gtol_value: tolerance on the relative gradient: converged when
            ``||grad f_k||_inf <= gtol_value * |f_k|`` (or one of the above).
        ftol: relative-decrease tolerance
            ``f_k - f_{k+1} <= ftol * max(|f_k|, |f_{k+1}|, 1)`` ends the run as
            STALLED (never CONVERGED); 0 disables it.
        c1: sufficient-decrease constant (N&W eq. 3.7a).
        c2: curvature constant (N&W eq. 3.7b; 0.9 for quasi-Newton, N&W p.62).
        ls_max_iter: maximum evaluations per line search.
        max_step: largest step length ``alpha_max`` along ``p_k`` (N&W Alg. 3.5).
        curvature_eps: skip the BFGS update when
            ``y^T s <= curvature_eps * ||s|| * ||y||``.
    """

    max_iter: int = 200
    gtol: float = 1e-6
    gtol_rel: float = 0.0
    gtol_value: float = 0.0
    ftol: float = 0.0
    c1: float = 1e-4
    c2: float = 0.9
    ls_max_iter: int = 30
    max_step: float = 1e10
    curvature_eps: float = 1e-10


jax.tree_util.register_dataclass(
    BFGSSettings, data_fields=[], meta_fields=[f.name for f in dataclasses.fields(BFGSSettings)]
)


class BFGSState(NamedTuple):
    """State of the BFGS iteration (all arrays; a leading batch axis under vmap).

    Attributes:
        y: (n,) current (= best finite) iterate.
        value: () f(y).
        grad: (n,) gradient at y.
        aux: aux of fn at y (None without aux).
        inv_hessian: (n, n) inverse-Hessian approximation H_k (N&W eq. 6.17).
        h_scaled: () bool, whether H has been initialised by eq. 6.20.
        iterations: () int, accepted steps so far.
        evaluations: () int, value+gradient evaluations so far.
        status: () int, RUNNING (-1) or a final status code.
        gtol: () effective gradient tolerance.
        history: (max_iter+1,) value per iteration (index 0 = start), NaN after the end.
        alphas: (max_iter,) accepted step length per iteration, NaN after the end.
        slopes: (max_iter, 2) ``(phi'(0), phi'(alpha))`` of each accepted step.
    """

    y: jax.Array
    value: jax.Array
    grad: jax.Array
    aux: Any
    inv_hessian: jax.Array
    h_scaled: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    status: jax.Array
    gtol: jax.Array
    history: jax.Array
    alphas: jax.Array
    slopes: jax.Array


class BFGSResult(NamedTuple):
    """Result of :func:`minimize` (a leading batch axis on every field under vmap).

    Attributes:
        y: (n,) (or the pytree of ``y0``) best finite iterate.
        value: () f(y).
        grad_norm: () ``||grad f(y)||_inf``.
        iterations: () int, number of accepted steps.
        evaluations: () int, value+gradient evaluations, line searches included.
        status: () int, one of CONVERGED, MAX_ITERATIONS, LINESEARCH_FAILED, NONFINITE.
        aux: aux of fn at y (None without aux).
        history: (max_iter+1,) value per iteration (index 0 = start), NaN after the end.
        grad: (n,) gradient at y (flat).
        inv_hessian: (n, n) the final inverse-Hessian approximation (to warm-start a
            related problem, ``minimize(..., inv_hessian0=...)``).
        alphas: (max_iter,) accepted step lengths, NaN after the end.
        slopes: (max_iter, 2) ``(phi'(0), phi'(alpha))`` of each accepted step,
            NaN after the end (to check the strong Wolfe conditions).
        carried: the renewed ``carried`` of ``minimize(..., renew=...)``; None without.
    """

    y: Any
    value: jax.Array
    grad_norm: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    status: jax.Array
    aux: Any
    history: jax.Array
    grad: jax.Array
    alphas: jax.Array
    slopes: jax.Array
    inv_hessian: jax.Array
    carried: Any = None


def _gtol(gtol, value, settings: BFGSSettings):
    """The gradient tolerance at a point of value f: max(gtol (absolute and initial-relative), gtol_value |f|)."""
    if settings.gtol_value > 0:
        return jnp.maximum(gtol, settings.gtol_value * jnp.abs(value))
    return gtol


def _inf_norm(g):
    return jnp.max(jnp.abs(g)) if g.size else jnp.zeros((), g.dtype)


def _all_finite(*xs):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in xs]))


def init(fn: Callable, y0: jax.Array, args: Any, settings: BFGSSettings, *, has_aux: bool = False) -> BFGSState:
    """Evaluate fn at ``y0`` and build the initial :class:`BFGSState` (H_0 = I).

    Args:
        fn: ``fn(y, args) -> scalar`` (or ``(scalar, aux)`` with ``has_aux``).
        y0: (n,) float starting point.
        args: extra argument of fn.
        settings: :class:`BFGSSettings`.
        has_aux: whether fn returns ``(value, aux)``.

    Returns:
        :class:`BFGSState`; its status is NONFINITE when f(y0) or its
        gradient is not finite, CONVERGED when ``y0`` already meets gtol,
        MAX_ITERATIONS when ``max_iter == 0``, else RUNNING.
    """
    y0 = _as_float(y0)
    (f0, aux0), g0 = value_and_grad_with_aux(fn, has_aux)(y0, args)
    return _initial_state(y0, f0, aux0, g0, settings)


def _as_float(y0):
    y0 = jnp.asarray(y0)
    if not jnp.issubdtype(y0.dtype, jnp.floating):
        y0 = y0.astype(jnp.result_type(float))
    return y0


def _initial_state(y0, f0, aux0, g0, settings: BFGSSettings, inv_hessian0=None, inv_hessian0_valid=True) -> BFGSState:
    """:func:`init` given f, aux and the gradient at y0 (one evaluation counted); H_0 = inv_hessian0 or I."""
    dtype = y0.dtype
    n = y0.shape[0]
    f0 = jnp.asarray(f0, dtype)
    gnorm = _inf_norm(g0)
    gtol = jnp.maximum(jnp.asarray(settings.gtol, dtype), settings.gtol_rel * gnorm)
    finite = jnp.isfinite(f0) & jnp.all(jnp.isfinite(g0))
    status = jnp.where(
        ~finite,
        NONFINITE,
        jnp.where(gnorm <= _gtol(gtol, f0, settings), CONVERGED, MAX_ITERATIONS if settings.max_iter <= 0 else RUNNING),
    ).astype(jnp.int32)
    m = settings.max_iter
    return BFGSState(
        y=y0,
        value=f0,
        grad=g0,
        aux=aux0,
        inv_hessian=jnp.eye(n, dtype=dtype) if inv_hessian0 is None else jnp.asarray(inv_hessian0, dtype),
        h_scaled=jnp.asarray(inv_hessian0_valid, bool) if inv_hessian0 is not None else jnp.zeros((), bool),
        iterations=jnp.zeros((), jnp.int32),
        evaluations=jnp.ones((), jnp.int32),
        status=status,
        gtol=jnp.where(jnp.isfinite(gtol), gtol, settings.gtol).astype(dtype),
        history=jnp.full((m + 1,), jnp.nan, dtype).at[0].set(f0),
        alphas=jnp.full((m,), jnp.nan, dtype),
        slopes=jnp.full((m, 2), jnp.nan, dtype),
    )


def _bfgs_update(H, s, yv, h_scaled, curvature_eps):
    """Inverse-Hessian BFGS update, N&W eq. 6.17 (+ eq. 6.20 scaling before the first one).

    Args:
        H: (n, n) current inverse Hessian approximation.
        s: (n,) step ``y_{k+1} - y_k``.
        yv: (n,) gradient change ``grad_{k+1} - grad_k``.
        h_scaled: () bool, whether eq. 6.20 was already applied.
        curvature_eps: relative curvature guard.

    Returns:
        ``(H_new (n, n), h_scaled_new (), updated ())``; ``H`` is returned
        unchanged when ``s^T y <= curvature_eps ||s|| ||y||``.
    """
    sy = jnp.vdot(s, yv)
    yy = jnp.vdot(yv, yv)
    ok = jnp.isfinite(sy) & (sy > curvature_eps * jnp.linalg.norm(s) * jnp.linalg.norm(yv)) & (yy > 0)
    ok = ok & _all_finite(s, yv)
    sy_safe = jnp.where(ok, sy, 1.0)
    yy_safe = jnp.where(ok, yy, 1.0)
    # N&W eq. 6.20: H_0 = (y^T s / y^T y) I before the first update.
    gamma = sy_safe / yy_safe
    H0 = jnp.where(h_scaled, H, gamma * jnp.eye(H.shape[0], dtype=H.dtype))
    rho = 1.0 / sy_safe  # N&W eq. 6.14
    Hy = H0 @ yv
    yHy = jnp.vdot(yv, Hy)
    H_new = H0 - rho * (jnp.outer(s, Hy) + jnp.outer(Hy, s)) + (rho * rho * yHy + rho) * jnp.outer(s, s)
    H_new = 0.5 * (H_new + H_new.T)  # keep exactly symmetric
    ok = ok & jnp.all(jnp.isfinite(H_new))
    return jnp.where(ok, H_new, H), h_scaled | ok, ok


def _direction(state: BFGSState):
    """Direction and first trial step of the next iteration: (state with H, p (n,), alpha0 ()).

    p = -H grad (N&W eq. 6.18); if rounding destroyed positive definiteness
    (p not a descent direction) H is reset to I. alpha0 = 1 (N&W sec. 3.5),
    or a unit-length step while H is still the unscaled identity.
    """
    dtype = state.y.dtype
    g, H = state.grad, state.inv_hessian
    p = -(H @ g)  # N&W eq. 6.18
    dphi0 = jnp.vdot(g, p)
    descent = jnp.isfinite(dphi0) & (dphi0 < 0) & jnp.all(jnp.isfinite(p))
    H = jnp.where(descent, H, jnp.eye(H.shape[0], dtype=dtype))
    h_scaled = state.h_scaled & descent
    p = jnp.where(descent, p, -g)
    gnorm2 = jnp.linalg.norm(g)
    first_alpha = jnp.minimum(1.0, 1.0 / jnp.where(gnorm2 > 0, gnorm2, 1.0))
    alpha0 = jnp.where(h_scaled, 1.0, first_alpha).astype(dtype)
    return state._replace(inv_hessian=H, h_scaled=h_scaled), p, alpha0


def _finish(state: BFGSState, p, ls, settings: BFGSSettings) -> BFGSState:
    """The state after a finished line search ``ls`` along p: the step, the H update (eq. 6.17), the status."""
    g, H, h_scaled = state.grad, state.inv_hessian, state.h_scaled
    s = ls.alpha * p
    y_new = state.y + s
    moved = (ls.alpha > 0) & jnp.all(jnp.isfinite(y_new))
    y_new = jnp.where(moved, y_new, state.y)
    f_new = jnp.where(moved, ls.value, state.value)
    g_new = jnp.where(moved, ls.grad, g)
    aux_new = jax.tree_util.tree_map(lambda u, v: jnp.where(moved, u, v), ls.aux, state.aux)

    H_new, h_scaled_new, _ = _bfgs_update(H, s, g_new - g, h_scaled, settings.curvature_eps)
    H_new = jnp.where(ls.success, H_new, H)
    h_scaled_new = jnp.where(ls.success, h_scaled_new, h_scaled)

    k = state.iterations
    k_new = k + moved.astype(jnp.int32)
    gnorm = _inf_norm(g_new)
    converged = moved & (gnorm <= _gtol(state.gtol, f_new, settings))
    stopped = jnp.zeros((), bool)
    if settings.ftol > 0:
        scale = jnp.maximum(jnp.maximum(jnp.abs(state.value), jnp.abs(f_new)), 1.0)
        stopped = moved & (state.value - f_new <= settings.ftol * scale)
    failed_status = jnp.where(ls.nonfinite, NONFINITE, STALLED)
    status = jnp.where(
        ~ls.success,
        failed_status,
        jnp.where(converged, CONVERGED, jnp.where(stopped, STALLED,
                                                  jnp.where(k_new >= settings.max_iter, MAX_ITERATIONS, RUNNING))),
    ).astype(jnp.int32)
    # A converged point reached by a failed search still counts as converged.
    status = jnp.where(converged, CONVERGED, status).astype(jnp.int32)

    return BFGSState(
        y=y_new,
        value=f_new,
        grad=g_new,
        aux=aux_new,
        inv_hessian=H_new,
        h_scaled=h_scaled_new,
        iterations=k_new,
        evaluations=state.evaluations + ls.n_evals,
        status=status,
        gtol=state.gtol,
        # One entry written in place (an unmoved step writes the entry back): a select over the whole
        # history per evaluation was a copy of each array.
        history=state.history.at[k + 1].set(jnp.where(moved, f_new, state.history[k + 1])),
        alphas=state.alphas.at[k].set(jnp.where(moved, ls.alpha, state.alphas[k])),
        slopes=state.slopes.at[k].set(jnp.where(moved, jnp.stack([ls.slope0, ls.slope]), state.slopes[k])),
    )


def step(fn: Callable, state: BFGSState, args: Any, settings: BFGSSettings, *, has_aux: bool = False) -> BFGSState:
    """One BFGS iteration (N&W Algorithm 6.1) with its whole line search; a no-op for a terminated state.

    Args:
        fn: ``fn(y, args) -> scalar`` (or ``(scalar, aux)`` with ``has_aux``).
        state: :class:`BFGSState` with y of shape (n,).
        args: extra argument of fn.
        settings: :class:`BFGSSettings`.
        has_aux: whether fn returns ``(value, aux)``.

    Returns:
        The next :class:`BFGSState`. When ``terminate(state, settings)`` is
        True the input state is returned unchanged (per member, with
        ``jnp.where``), so a batch under vmap stops changing member by member.
        :func:`minimize` takes the same iterations one evaluation at a time.
    """
    active = ~terminate(state, settings)
    start, p, alpha0 = _direction(state)
    ls = strong_wolfe_search(
        value_and_grad_with_aux(fn, has_aux), start.y, p, args, start.value, start.grad, start.aux, alpha0,
        c1=settings.c1, c2=settings.c2, max_iter=settings.ls_max_iter, max_step=settings.max_step, active=active,
    )
    new = _finish(start, p, ls, settings)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), new, state)


class _Flat(NamedTuple):
    """State of :func:`minimize`'s loop: BFGS plus the line search in progress.

    started: whether f(y0) has been evaluated; bfgs: the BFGS state (its H
    already reset by :func:`_direction` for the current search); search,
    consts: the current line search (:mod:`jaxpitch.linesearch`); carried: the
    renewable part of fn's arguments (``minimize(..., renew=...)``; None without).
    """

    started: jax.Array
    bfgs: BFGSState
    search: Any
    consts: Any
    carried: Any = None


def _start_search(state: BFGSState, settings: BFGSSettings):
    """Begin the next iteration's line search (no evaluation); finish it at once if it cannot start."""
    active = ~terminate(state, settings)
    state, p, alpha0 = _direction(state)
    search, consts = search_start(p, state.value, state.grad, state.aux, alpha0, max_step=settings.max_step,
                                  active=active)
    # A search that cannot start (p not a descent direction, non-finite values)
    # ends the iteration with no evaluation, as in :func:`step`.
    stuck = active & search.done
    state = lax.cond(stuck, lambda st: _finish(st, p, search_result(search, consts), settings), lambda st: st, state)
    return state, search, consts


def _flat_step(vg, fs: _Flat, args, settings: BFGSSettings, progress_every: int, inv_hessian0=None,
               inv_hessian0_valid=True, progress_tag=None, renew=None) -> _Flat:
    """One evaluation: f(y0) first, then one line-search trial; an iteration ends when its search does.

    With ``renew`` (:func:`minimize`), fn's arguments are ``(args, fs.carried)`` and the first
    evaluation's aux renews ``carried`` and scales H_0.
    """
    if progress_every > 0:  # static: with progress_every == 0 no callback is compiled in
        # Operands: values the loop carries anyway, no new arithmetic, and no device-side test: the
        # host decides what to log. The iterates are then bitwise those without progress (tested in
        # tests/test_logging.py); a lax.cond on a predicate, or a new per-ball value, changed XLA's
        # fusion and the rounding.
        names, values, labels = _split_tag(progress_tag)
        b = fs.bfgs
        jax.debug.callback(functools.partial(_log_progress, every=progress_every, max_iter=settings.max_iter,
                                             tag_names=names, tag_labels=labels),
                           fs.started, fs.search.i, b.iterations, b.value, b.grad, b.status, *values)
    trial = search_trial(fs.search)
    point = jnp.where(fs.started, fs.bfgs.y + trial * fs.consts.p, fs.bfgs.y)
    (f, aux), g = vg(point, args if renew is None else (args, fs.carried))

    # Only the branch taken runs (a select under vmap): building the first state, finishing an
    # iteration (the H update) and starting the next search were each computed on every
    # evaluation and then selected: ~0.2 ms of small kernels per evaluation of a one-ball
    # minimize on 2 CPU cores (benchmarks/README.md).
    def first(_):
        carried, h0 = fs.carried, inv_hessian0
        if renew is not None:
            carried, factor = renew(aux, fs.carried)
            h0 = None if h0 is None else h0 * factor
        return (*_start_search(_initial_state(fs.bfgs.y, f, aux, g, settings, h0, inv_hessian0_valid), settings),
                carried)

    def trial_made(_):
        search = search_update(fs.search, fs.consts, trial, f, aux, g, c1=settings.c1, c2=settings.c2)

        def ended(_):
            return (*_start_search(_finish(fs.bfgs, fs.consts.p, search_result(search, fs.consts), settings),
                                   settings), fs.carried)

        return lax.cond(search_finished(search, settings.ls_max_iter), ended,
                        lambda _: (fs.bfgs, search, fs.consts, fs.carried), None)

    state, search, consts, carried = lax.cond(fs.started, trial_made, first, None)
    return _Flat(started=jnp.ones((), bool), bfgs=state, search=search, consts=consts, carried=carried)


def terminate(state: BFGSState, settings: BFGSSettings) -> jax.Array:
    """Whether the iteration has stopped: () bool (per member under vmap).

    Args:
        state: :class:`BFGSState`.
        settings: :class:`BFGSSettings`.

    Returns:
        True when a final status has been set or ``max_iter`` is reached.
    """
    return (state.status != RUNNING) | (state.iterations >= settings.max_iter)


#: The logger of the progress lines (INFO), written only when ``progress_every > 0``.
logger = logging.getLogger(__name__)


def _split_tag(progress_tag):
    """(names, values, labels) of a ``progress_tag`` (see :func:`minimize`); labels: (value, text) pairs or None."""
    names, values, labels = [], [], []
    for name, v in (progress_tag or {}).items():
        value, table = v if isinstance(v, tuple) else (v, None)
        names.append(name)
        values.append(value)
        labels.append(None if table is None else tuple(table))
    return tuple(names), values, tuple(labels)


def _tag_text(name, value, table):
    """``name value``, or the text ``table`` gives for the value (``ball golf``)."""
    value = np.asarray(value).item()
    if table is not None:
        for key, text in table:
            if key == value:
                return f"{name} {text}"
    return f"{name} {value:.6g}" if isinstance(value, float) else f"{name} {value}"


def _log_progress(started, trials, k, value, grad, status, *tag_values, every, max_iter, tag_names, tag_labels):
    """Host side of the progress callback (called at every evaluation, from the loop's state).

    Logs one INFO line on ``jaxpitch.bfgs`` when an iteration has just begun its line search
    (no trial evaluated yet), is still running, and its number is a multiple of ``every``.
    """
    k = int(k)
    if bool(started) and int(trials) == 0 and int(status) == RUNNING and k < max_iter and k % every == 0:
        where = " ".join(_tag_text(*a) for a in zip(tag_names, tag_values, tag_labels))
        gnorm = float(np.max(np.abs(np.asarray(grad)))) if np.size(grad) else 0.0
        logger.info(f"{where + ': ' if where else ''}bfgs iter {k:5d}  f = {float(value): .10e}  "
                    f"|g|_inf = {gnorm:.3e}")


def minimize(
    fn: Callable,
    y0: Any,
    args: Any = None,
    settings: BFGSSettings = BFGSSettings(),
    has_aux: bool = False,
    progress_every: int = 0,
    inv_hessian0: jax.Array | None = None,
    inv_hessian0_valid: jax.Array | bool = True,
    progress_tag: dict | None = None,
    carried: Any = None,
    renew: Callable | None = None,
) -> BFGSResult:
    """Minimise ``fn(y, args)`` with BFGS (N&W Alg. 6.1) in one ``lax.while_loop``.

    Each step of the loop makes exactly one evaluation of value and gradient
    (f(y0) first, then one line-search trial; the BFGS update runs in the step
    whose trial ends a search). The iterates are those of :func:`init` plus
    repeated :func:`step` (tested), but the objective appears once in the
    compiled program, and under vmap no member waits for another member's line
    search: the loop runs as many steps as the member with most evaluations.

    Jit-able and vmap-able; ``fn``, ``settings``, ``has_aux`` and
    ``progress_every`` are static.

    Args:
        fn: objective ``fn(y, args) -> scalar`` or, with ``has_aux``,
            ``fn(y, args) -> (scalar, aux)``.
        y0: (n,) float starting point, or any pytree of arrays (flattened
            with ``jax.flatten_util.ravel_pytree``; ``y`` of the result has the
            same structure).
        args: extra argument of fn (any pytree; may be batched under vmap).
        settings: :class:`BFGSSettings`.
        has_aux: whether fn returns ``(value, aux)``.
        progress_every: when > 0, log iteration, value and gradient norm
            every ``progress_every`` iterations (INFO on the ``jaxpitch.bfgs``
            logger, from a ``jax.debug.callback``; ``logging.basicConfig(level=
            logging.INFO)`` shows them). 0: off, and no callback is compiled in.
            Static; the iterates do not depend on it.
        inv_hessian0: (n, n) symmetric positive definite H_0 (a warm start, e.g.
            the ``inv_hessian`` of a related earlier run), or None for I
            rescaled by N&W eq. 6.20 after the first step. It is used as
            given: the first trial step is then alpha = 1.
        inv_hessian0_valid: () bool (may be traced): whether ``inv_hessian0``
            is an estimate; if False it must be I and is treated as the
            unscaled identity (eq. 6.20 and the unit-length first step apply).
        progress_tag: names each progress line: a dict of name -> scalar (may
            be traced), or name -> (scalar, labels) with ``labels`` a tuple of
            (value, text) pairs saying what to write for a value; e.g.
            ``{"ball": (mass, ((0.04592, "golf"),)), "outer": k}`` writes
            ``ball golf outer 2: bfgs iter ...``. None: ``bfgs iter ...``. Pass
            values the program computes anyway (a counter, a leaf of ``args``):
            new arithmetic for a tag can change XLA's fusion, and with it the
            rounding of the iterates.
        carried, renew: a part of fn's arguments that its first evaluation
            renews (the paper's weight renewal, which needs the terms at y0,
            :mod:`jaxpitch.optimize`). With ``renew`` (static), fn is called as
            ``fn(y, (args, carried))``: the first evaluation with ``carried`` as
            given, then ``carried, factor = renew(aux0, carried)`` is the
            ``carried`` of every later evaluation and H_0 is
            ``factor * inv_hessian0``. fn must make that first evaluation equal
            to its value at the renewed ``carried`` (f0 and its gradient belong
            to the problem minimised). One copy of fn in the program serves
            both; the result's ``carried`` is the renewed one.

    Returns:
        :class:`BFGSResult` with the best finite iterate and its status.
    """
    y0_flat, unravel = ravel_pytree(y0)
    y0_flat = _as_float(y0_flat)

    def flat_fn(y, a):
        return fn(unravel(y), a)

    # Jitted so that its trace is cached: the loop's shapes below and the loop's body trace it with the same
    # inputs, once (it was traced twice: the sweep step's trace 1.24 -> 0.86 s, its fusions 464 -> 443; the
    # inner call is inlined by XLA, whose fusion then differs slightly: the iterates at the rounding level).
    vg = jax.jit(value_and_grad_with_aux(flat_fn, has_aux))
    # The loop's state before any evaluation: shapes from one abstract evaluation.
    (f_s, aux_s), g_s = jax.eval_shape(vg, y0_flat, args if renew is None else (args, carried))
    zeros = lambda s: jnp.zeros(s.shape, s.dtype)  # noqa: E731
    blank = _initial_state(y0_flat, zeros(f_s), jax.tree_util.tree_map(zeros, aux_s), zeros(g_s), settings,
                           inv_hessian0, inv_hessian0_valid)
    search, consts = search_start(jnp.zeros_like(y0_flat), blank.value, blank.grad, blank.aux, 1.0,
                                  max_step=settings.max_step, active=False)
    fs = _Flat(started=jnp.zeros((), bool), bfgs=blank, search=search, consts=consts,
               carried=None if renew is None else carried)

    def cond(s: _Flat):
        return (~s.started) | (~terminate(s.bfgs, settings))

    fs = lax.while_loop(cond, lambda s: _flat_step(vg, s, args, settings, progress_every, inv_hessian0,
                                                   inv_hessian0_valid, progress_tag, renew), fs)
    state = fs.bfgs
    status = jnp.where(state.status == RUNNING, MAX_ITERATIONS, state.status).astype(jnp.int32)
    return BFGSResult(
        y=unravel(state.y),
        value=state.value,
        grad_norm=_inf_norm(state.grad),
        iterations=state.iterations,
        evaluations=state.evaluations,
        status=status,
        aux=state.aux,
        history=state.history,
        grad=state.grad,
        alphas=state.alphas,
        slopes=state.slopes,
        inv_hessian=state.inv_hessian,
        carried=fs.carried,
    )
