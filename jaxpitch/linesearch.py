"""Strong Wolfe line search (bracketing + secant zoom) written with ``lax.while_loop``.

The search looks for a step length ``alpha > 0`` along a direction ``p`` from
``y`` such that, with ``phi(alpha) = f(y + alpha p)``, the strong Wolfe
conditions hold (Nocedal & Wright, *Numerical Optimization*, 2nd ed., 2006,
eq. 3.7a-3.7b):

    phi(alpha)        <= phi(0) + c1 * alpha * phi'(0)      (sufficient decrease, 3.7a)
    |phi'(alpha)|     <= c2 * |phi'(0)|                     (strong curvature,    3.7b)

with ``0 < c1 < c2 < 1``.

Algorithm
---------
- Bracketing phase: N&W Algorithm 3.5 ("Line Search Algorithm"). Trial steps
  grow geometrically, ``alpha_{i+1} = min(2 alpha_i, max_step)``, until either a
  step satisfies (3.7a)+(3.7b) or an interval known to contain such steps is
  found, which is handed to the zoom phase.
- Zoom phase: N&W Algorithm 3.6 ("zoom"). The invariants of the bracket
  ``(alpha_lo, alpha_hi)`` are those of N&W p.61. The trial step inside the
  bracket is the *secant* step on the directional derivative ``phi'``,

      alpha_j = alpha_lo - phi'(alpha_lo) (alpha_hi - alpha_lo) / (phi'(alpha_hi) - phi'(alpha_lo)),

  i.e. the minimiser of the quadratic interpolating ``phi'`` linearly between
  the two bracket ends (N&W section 3.5, "Interpolation"; the secant method is
  N&W eq. 11.24 applied to ``phi'(alpha) = 0``). It is safeguarded by
  bisection, ``alpha_j = (alpha_lo + alpha_hi) / 2``, whenever it is not finite
  or falls outside the inner part ``[a + 0.1 w, b - 0.1 w]`` of the bracket
  ``[a, b]`` of width ``w`` (the safeguard of N&W p.61: "alpha_j should not be
  too close to the end points"), and also right after a secant step that
  failed to halve the bracket (so the width at least halves every two steps;
  a guard against the one-sided stagnation of regula falsi).

Every trial costs one evaluation of value and gradient. A trial whose value
or gradient is not finite is treated as one that violates sufficient
decrease, so the search backs off into the finite region instead of
propagating NaN.

The implementation is a single ``lax.while_loop`` with a two-phase state
machine, so it can be ``jit``-ed and ``vmap``-ed (under ``vmap`` each member
keeps its own phase; JAX masks members whose loop condition is false).
"""

from __future__ import annotations

from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
from jax import lax

__all__ = ["LineSearchResult", "SearchConsts", "line_search", "search_finished", "search_result", "search_start",
           "search_trial", "search_update", "strong_wolfe_search", "value_and_grad_with_aux"]

#: Fraction of the bracket width kept free at each end for the secant step.
_INNER = 0.1
#: Factor by which trial steps grow in the bracketing phase (N&W Alg. 3.5).
_EXPAND = 2.0


class LineSearchResult(NamedTuple):
    """Outcome of :func:`line_search` (all fields are arrays; batched under vmap).

    Attributes:
        alpha: () accepted step length. On failure: the best step found that
            satisfies sufficient decrease (3.7a) with a finite value and
            gradient, or 0.0 if there is none.
        value: () ``f(y + alpha p)``.
        grad: (n,) gradient at ``y + alpha p``.
        aux: auxiliary output of ``fn`` at ``y + alpha p`` (``None`` without aux).
        n_evals: () int, number of value+gradient evaluations made by the
            search (including the one at ``alpha = 0`` when :func:`line_search`
            had to compute it itself).
        success: () bool, True iff ``alpha`` satisfies the strong Wolfe
            conditions (N&W 3.7).
        nonfinite: () bool, True iff some trial step gave a non-finite value
            or gradient.
        slope0: () ``phi'(0) = grad(y) . p``.
        slope: () ``phi'(alpha) = grad(y + alpha p) . p``.
    """

    alpha: jax.Array
    value: jax.Array
    grad: jax.Array
    aux: Any
    n_evals: jax.Array
    success: jax.Array
    nonfinite: jax.Array
    slope0: jax.Array
    slope: jax.Array


class _State(NamedTuple):
    i: jax.Array  # number of trials evaluated
    zoom: jax.Array  # bool, phase: False = bracketing (Alg. 3.5), True = zoom (Alg. 3.6)
    done: jax.Array
    success: jax.Array
    nonfinite: jax.Array
    force_bisect: jax.Array
    alpha: jax.Array  # next bracketing trial
    a_prev: jax.Array  # previous bracketing trial alpha_{i-1} and its phi, phi'
    f_prev: jax.Array
    d_prev: jax.Array
    a_lo: jax.Array  # zoom bracket (N&W Alg. 3.6)
    f_lo: jax.Array
    d_lo: jax.Array
    a_hi: jax.Array
    f_hi: jax.Array
    d_hi: jax.Array
    a_best: jax.Array  # accepted step (on success) / best sufficient-decrease step
    f_best: jax.Array
    g_best: jax.Array
    aux_best: Any
    d_best: jax.Array


def value_and_grad_with_aux(fn: Callable, has_aux: bool = False) -> Callable:
    """Wrap ``fn(y, args)`` into ``vg(y, args) -> ((value, aux), grad)``.

    Args:
        fn: objective ``fn(y, args) -> scalar`` or, with ``has_aux``,
            ``fn(y, args) -> (scalar, aux)``; ``y`` has shape (n,).
        has_aux: whether ``fn`` returns ``(value, aux)``.

    Returns:
        A function returning ``((value (), aux), grad (n,))``; ``aux`` is
        ``None`` when ``has_aux`` is False.
    """
    if has_aux:
        return jax.value_and_grad(fn, has_aux=True)

    def fn_aux(y, args):
        return fn(y, args), None

    return jax.value_and_grad(fn_aux, has_aux=True)


def _safe_div(num, den):
    """num / den, with 0/0-style cases mapped to NaN without NaN gradients (double-where)."""
    ok = jnp.isfinite(den) & (den != 0)
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), jnp.nan)


class SearchConsts(NamedTuple):
    """What stays fixed during one line search: the direction and phi at alpha = 0.

    p: (n,) direction; f0: () phi(0); dphi0: () phi'(0) = grad(y) . p;
    max_step: () alpha_max.
    """

    p: jax.Array
    f0: jax.Array
    dphi0: jax.Array
    max_step: jax.Array


def search_start(
    p: jax.Array,
    value0: jax.Array,
    grad0: jax.Array,
    aux0: Any,
    alpha0: jax.Array | float = 1.0,
    *,
    max_step: float = 1e10,
    active: jax.Array | bool = True,
) -> tuple[_State, SearchConsts]:
    """The state of a strong Wolfe search before its first trial (no evaluation).

    ``done`` is already True when the search cannot start: ``active`` is False,
    phi(0) or phi'(0) is not finite, or p is not a descent direction.
    Args as :func:`strong_wolfe_search`.
    """
    dtype = grad0.dtype
    f0 = jnp.asarray(value0, dtype)
    dphi0 = jnp.vdot(grad0, p)
    ok0 = (
        jnp.asarray(active)
        & jnp.isfinite(f0)
        & jnp.all(jnp.isfinite(grad0))
        & jnp.all(jnp.isfinite(p))
        & jnp.isfinite(dphi0)
        & (dphi0 < 0)
    )
    max_step = jnp.asarray(max_step, dtype)
    alpha_init = jnp.asarray(alpha0, dtype)
    alpha_init = jnp.where(jnp.isfinite(alpha_init) & (alpha_init > 0), alpha_init, 1.0)
    alpha_init = jnp.minimum(alpha_init, max_step)
    zero = jnp.zeros((), dtype)
    false = jnp.zeros((), bool)
    state = _State(
        i=jnp.zeros((), jnp.int32), zoom=false, done=~ok0, success=false, nonfinite=false, force_bisect=false,
        alpha=alpha_init, a_prev=zero, f_prev=f0, d_prev=dphi0, a_lo=zero, f_lo=f0, d_lo=dphi0,
        a_hi=zero, f_hi=f0, d_hi=dphi0, a_best=zero, f_best=f0, g_best=grad0, aux_best=aux0, d_best=dphi0,
    )
    return state, SearchConsts(p=p, f0=f0, dphi0=dphi0, max_step=max_step)


def _zoom_choice(s: _State):
    """The zoom phase's trial, whether it is the secant step, and the bracket width: (trial, use_secant, width)."""
    a, b = jnp.minimum(s.a_lo, s.a_hi), jnp.maximum(s.a_lo, s.a_hi)
    width = b - a
    # Secant step on phi' between the bracket ends (see module docstring).
    secant = s.a_lo - s.d_lo * _safe_div(s.a_hi - s.a_lo, s.d_hi - s.d_lo)
    inner = jnp.isfinite(secant) & (secant >= a + _INNER * width) & (secant <= b - _INNER * width)
    use_secant = inner & (~s.force_bisect)
    return jnp.where(use_secant, secant, 0.5 * (s.a_lo + s.a_hi)), use_secant, width


def search_trial(s: _State) -> jax.Array:
    """The next trial step: the bracketing step, or the safeguarded secant step in the zoom phase."""
    return jnp.where(s.zoom, _zoom_choice(s)[0], s.alpha)


def search_update(s: _State, c: SearchConsts, trial, f, aux, g, *, c1: float = 1e-4, c2: float = 0.9) -> _State:
    """The search state after evaluating phi at ``trial``: value f, gradient g (n,), aux.

    One step of N&W Algorithms 3.5 (bracketing) and 3.6 (zoom), see the module docstring.
    """
    dtype = c.f0.dtype
    f0, dphi0, max_step = c.f0, c.dphi0, c.max_step
    curv_tol = -c2 * dphi0  # c2 |phi'(0)|
    eps = jnp.finfo(dtype).eps
    _, use_secant, width = _zoom_choice(s)  # how this trial was chosen (search_trial)

    f = jnp.asarray(f, dtype)
    d = jnp.vdot(g, c.p)
    finite = jnp.isfinite(f) & jnp.all(jnp.isfinite(g)) & jnp.isfinite(d)
    f = jnp.where(finite, f, jnp.inf)
    d = jnp.where(finite, d, jnp.nan)

    armijo_fail = (~finite) | (f > f0 + c1 * trial * dphi0)  # violates N&W 3.7a
    curv_ok = finite & (jnp.abs(d) <= curv_tol)  # N&W 3.7b

    # ---- bracketing phase, N&W Algorithm 3.5 -----------------------------
    b_zoom1 = armijo_fail | ((s.i > 0) & (f >= s.f_prev))  # zoom(alpha_{i-1}, alpha_i)
    b_accept = (~b_zoom1) & curv_ok
    b_zoom2 = (~b_zoom1) & (~curv_ok) & (d >= 0)  # zoom(alpha_i, alpha_{i-1})
    b_extend = ~(b_zoom1 | b_accept | b_zoom2)
    b_fail = b_extend & (trial >= max_step)  # reached alpha_max without a bracket

    # ---- zoom phase, N&W Algorithm 3.6 -----------------------------------
    z_hi = armijo_fail | (f >= s.f_lo)  # alpha_hi <- alpha_j
    z_accept = (~z_hi) & curv_ok
    z_swap = (~z_hi) & (~curv_ok) & (d * (s.a_hi - s.a_lo) >= 0)  # alpha_hi <- alpha_lo
    # otherwise (and also after a swap): alpha_lo <- alpha_j

    zoom = s.zoom
    accept = jnp.where(zoom, z_accept, b_accept)

    # New bracket.
    # bracketing -> zoom(prev, trial) | zoom(trial, prev); zoom -> update.
    lo_from_trial = jnp.where(zoom, (~z_hi) & (~z_accept), b_zoom2)
    lo_from_prev = (~zoom) & b_zoom1
    a_lo = jnp.where(lo_from_trial, trial, jnp.where(lo_from_prev, s.a_prev, s.a_lo))
    f_lo = jnp.where(lo_from_trial, f, jnp.where(lo_from_prev, s.f_prev, s.f_lo))
    d_lo = jnp.where(lo_from_trial, d, jnp.where(lo_from_prev, s.d_prev, s.d_lo))

    hi_from_trial = jnp.where(zoom, z_hi, b_zoom1)
    hi_from_prev = (~zoom) & b_zoom2
    hi_from_lo = zoom & z_swap
    a_hi = jnp.where(
        hi_from_trial, trial, jnp.where(hi_from_prev, s.a_prev, jnp.where(hi_from_lo, s.a_lo, s.a_hi))
    )
    f_hi = jnp.where(
        hi_from_trial, f, jnp.where(hi_from_prev, s.f_prev, jnp.where(hi_from_lo, s.f_lo, s.f_hi))
    )
    d_hi = jnp.where(
        hi_from_trial, d, jnp.where(hi_from_prev, s.d_prev, jnp.where(hi_from_lo, s.d_lo, s.d_hi))
    )

    new_zoom = zoom | b_zoom1 | b_zoom2
    new_width = jnp.abs(a_hi - a_lo)
    # Bisect next when a secant step failed to halve the bracket.
    force_bisect = zoom & use_secant & (new_width > 0.5 * width)
    # Bracket collapsed to rounding level: no acceptable point representable.
    collapsed = new_zoom & (~accept) & (new_width <= 10.0 * eps * jnp.maximum(jnp.abs(a_hi), jnp.abs(a_lo)))
    fail = jnp.where(zoom, collapsed, b_fail | collapsed)

    # Best step so far: the accepted one, else the lowest finite step with
    # sufficient decrease.
    improves = (~armijo_fail) & (f < s.f_best)
    take = accept | (improves & (~s.success))
    a_best = jnp.where(take, trial, s.a_best)
    f_best = jnp.where(take, f, s.f_best)
    g_best = jnp.where(take, g, s.g_best)
    d_best = jnp.where(take, d, s.d_best)
    aux_best = jax.tree_util.tree_map(lambda u, v: jnp.where(take, u, v), aux, s.aux_best)

    return _State(
        i=s.i + 1,
        zoom=new_zoom,
        done=accept | fail,
        success=accept,
        nonfinite=s.nonfinite | (~finite),
        force_bisect=force_bisect,
        alpha=jnp.where(b_extend, jnp.minimum(_EXPAND * trial, max_step), s.alpha),
        a_prev=jnp.where(b_extend, trial, s.a_prev),
        f_prev=jnp.where(b_extend, f, s.f_prev),
        d_prev=jnp.where(b_extend, d, s.d_prev),
        a_lo=a_lo,
        f_lo=f_lo,
        d_lo=d_lo,
        a_hi=a_hi,
        f_hi=f_hi,
        d_hi=d_hi,
        a_best=a_best,
        f_best=f_best,
        g_best=g_best,
        aux_best=aux_best,
        d_best=d_best,
    )


def search_finished(s: _State, max_iter: int) -> jax.Array:
    """Whether the search has stopped: accepted, failed, or ``max_iter`` trials made."""
    return s.done | (s.i >= max_iter)


def search_result(s: _State, c: SearchConsts) -> LineSearchResult:
    """The :class:`LineSearchResult` of a finished search."""
    return LineSearchResult(
        alpha=s.a_best, value=s.f_best, grad=s.g_best, aux=s.aux_best, n_evals=s.i, success=s.success,
        nonfinite=s.nonfinite, slope0=c.dphi0, slope=s.d_best,
    )


def strong_wolfe_search(
    value_and_grad: Callable,
    y: jax.Array,
    p: jax.Array,
    args: Any,
    value0: jax.Array,
    grad0: jax.Array,
    aux0: Any,
    alpha0: jax.Array | float = 1.0,
    *,
    c1: float = 1e-4,
    c2: float = 0.9,
    max_iter: int = 30,
    max_step: float = 1e10,
    active: jax.Array | bool = True,
) -> LineSearchResult:
    """Strong Wolfe line search (N&W Alg. 3.5 + 3.6, secant zoom) given the values at alpha=0.

    One ``lax.while_loop`` over :func:`search_trial`, one evaluation and
    :func:`search_update` (the pieces a solver can also drive one evaluation
    at a time, as :func:`jaxpitch.bfgs.minimize` does).

    Args:
        value_and_grad: ``vg(y, args) -> ((value (), aux), grad (n,))``, see
            :func:`value_and_grad_with_aux`.
        y: (n,) starting point.
        p: (n,) search direction; must be a descent direction
            (``grad0 . p < 0``), otherwise the search fails at once with no
            evaluation.
        args: extra argument passed through to the objective.
        value0: () ``f(y)``.
        grad0: (n,) gradient at ``y``.
        aux0: aux of ``fn`` at ``y`` (returned when no step is accepted).
        alpha0: () first trial step length (N&W section 3.5 recommends 1 for
            (quasi-)Newton directions); clipped to ``(0, max_step]``.
        c1: sufficient-decrease constant of N&W eq. 3.7a.
        c2: curvature constant of N&W eq. 3.7b (0.9 for quasi-Newton, N&W p.62).
        max_iter: maximum number of trial evaluations (static).
        max_step: largest step length ``alpha_max`` of N&W Alg. 3.5.
        active: () bool; when False the search makes no evaluation and
            returns ``alpha = 0`` with ``success=False`` (used by BFGS for
            members of a batch that have already terminated).

    Returns:
        :class:`LineSearchResult`.
    """
    state, consts = search_start(p, value0, grad0, aux0, alpha0, max_step=max_step, active=active)

    def body(s: _State) -> _State:
        trial = search_trial(s)
        (f, aux), g = value_and_grad(y + trial * p, args)
        return search_update(s, consts, trial, f, aux, g, c1=c1, c2=c2)

    s = lax.while_loop(lambda s: ~search_finished(s, max_iter), body, state)
    return search_result(s, consts)


def line_search(
    fn: Callable,
    y: jax.Array,
    p: jax.Array,
    args: Any = None,
    *,
    alpha0: jax.Array | float = 1.0,
    c1: float = 1e-4,
    c2: float = 0.9,
    max_iter: int = 30,
    max_step: float = 1e10,
    has_aux: bool = False,
    value: jax.Array | None = None,
    grad: jax.Array | None = None,
    aux: Any = None,
) -> LineSearchResult:
    """Strong Wolfe line search for ``fn`` from ``y`` along ``p`` (N&W Alg. 3.5 + 3.6).

    Jit-able and vmap-able (e.g. ``jax.vmap(lambda p: line_search(fn, y, p))``).
    See the module docstring for the algorithm and its sources.

    Args:
        fn: objective ``fn(y, args) -> scalar`` (or ``(scalar, aux)`` with
            ``has_aux``); ``y`` has shape (n,).
        y: (n,) float starting point.
        p: (n,) search direction. A direction that is not a descent direction
            (``grad(y) . p >= 0``) makes the search fail (``success=False``,
            ``alpha=0``).
        args: extra argument passed to ``fn``.
        alpha0: first trial step (default 1, N&W section 3.5).
        c1, c2: Wolfe constants, ``0 < c1 < c2 < 1`` (N&W eq. 3.7).
        max_iter: maximum number of trial evaluations (static).
        max_step: largest step ``alpha_max`` (N&W Alg. 3.5).
        has_aux: whether ``fn`` returns ``(value, aux)``.
        value, grad, aux: optionally ``f(y)``, its gradient (n,) and aux, to
            save one evaluation; when ``value`` or ``grad`` is None they are
            computed here (and counted in ``n_evals``).

    Returns:
        :class:`LineSearchResult`.
    """
    y = jnp.asarray(y)
    if not jnp.issubdtype(y.dtype, jnp.floating):
        y = y.astype(jnp.result_type(float))
    p = jnp.asarray(p, y.dtype)
    vg = value_and_grad_with_aux(fn, has_aux)
    extra = 0
    if value is None or grad is None:
        (value, aux), grad = vg(y, args)
        extra = 1
    res = strong_wolfe_search(
        vg, y, p, args, value, grad, aux, alpha0, c1=c1, c2=c2, max_iter=max_iter, max_step=max_step
    )
    return res._replace(n_evals=res.n_evals + extra)
