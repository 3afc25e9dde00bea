"""The paper's nested optimisation (Figure 3): BFGS inner loop, weight-renewal outer loop.

Inner loop: BFGS (:mod:`jaxpitch.bfgs`) on eq. (4) under fixed weights until it
reaches a stationary point (relative gradient ``||grad E||_inf / |E|`` below
``inner.gtol_value`` [1/rad]). Outer loop: restart from that motion with the
weights renewed by the same normalisation rule, until an inner loop converges
*and* the motion it returns differs from its start by less than ``outer_tol``
[rad] (a fixed point of the renewal), or ``max_outer`` is reached.

The outer loop is written optimistix-style as pure pieces on an
:class:`OuterState`: :func:`outer_init`, :func:`outer_step` (a no-op once the
state is done, so a batch under vmap stops member by member) and
:func:`outer_terminate`. :func:`optimize` drives them in one
``lax.while_loop``; the resumable sweep (:mod:`jaxpitch.sweep`) calls the same
:func:`outer_step` once per outer iteration from Python, so both share one
convergence test.

Each inner problem minimises E / E(start of the outer iteration) (a constant
factor that does not move the minimiser) in the B-spline displacement y from the
current motion. The parameter space is the same in every outer iteration, so
BFGS starts from the previous inner loop's inverse Hessian, rescaled by the
ratio of the two scale factors (``warm_start``; N&W 2006 section 6.1 on the
choice of H_0); the first outer iteration starts from I (N&W eq. 6.20).
Every reported value is the unscaled E of eq. (4).
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import bfgs
from jaxpitch.balls import as_ball
from jaxpitch.checks import require_float64
from jaxpitch.kinematics import check_arm
from jaxpitch.motion import Motion
from jaxpitch.objective import (
    Aux, N_TERMS, ObjectiveSettings, make_args, motion_from_y, n_params, normalise_weights, objective, objective_renewing,
)

#: Relative gradient ||grad E||_inf / |E| [1/rad] below which an inner loop has
#: reached a stationary point (docs/model.md, "Convergence", has the evidence):
#: moving any one B-spline coefficient by 0.01 rad (0.6 deg) then changes E by
#: less than 1e-7 of its value to first order, and every run of the default
#: sweep reaches it before rounding stops the line search (at 1e-7 to 1e-11).
REL_GRAD_TOL = 1e-6
#: Outer-loop tolerance on max |delta theta5..11| between the start and the end
#: of an outer iteration [rad] (0.057 deg).
OUTER_TOL = 1e-3


class Status(enum.IntEnum):
    """Why a run stopped (:attr:`Result.status`).

    CONVERGED: the last inner loop reached a stationary point and the outer loop
    a fixed point; MAX_ITERATIONS: a budget ran out first (inner iterations or
    outer iterations); STALLED: the last inner loop's line search found no
    acceptable step above the gradient tolerance (not a stationary point);
    NONFINITE: a non-finite value or gradient (the best finite iterate is kept).
    """

    CONVERGED = 0
    MAX_ITERATIONS = 1
    STALLED = 2
    NONFINITE = 3


#: Status of a member that is still iterating (never in a :class:`Result`).
RUNNING = -1
STATUS_NAMES = {RUNNING: "running", **{int(s): s.name.lower() for s in Status}}


def status_name(code) -> str:
    """The name of a status code (``"converged"``, ...)."""
    return STATUS_NAMES.get(int(code), f"unknown({int(code)})")


@dataclasses.dataclass(frozen=True)
class OptimizeConfig:
    """Settings of the nested optimisation (static, hashable).

    objective: the objective's settings; inner: BFGS settings of the inner loop
    (the default converges on the relative gradient alone); max_outer: outer
    iterations (weight renewals) at most; outer_tol: the motion has stopped
    changing when max |delta theta5..11| < outer_tol [rad]; warm_start: begin
    each inner loop after the first from the previous one's inverse Hessian;
    progress_every: when > 0, the inner BFGS logs iteration, value (E / E at
    the start of the outer iteration) and gradient norm every so many
    iterations (INFO on the ``jaxpitch.bfgs`` logger, from a host callback; 0,
    the default: off, no callback compiled in). It never changes the iterates
    (bitwise), costs a host callback per evaluation while on (about 1.5x the
    time on 2 CPU cores), and checkpoints of :mod:`jaxpitch.sweep` ignore it.
    """

    objective: ObjectiveSettings = ObjectiveSettings()
    inner: bfgs.BFGSSettings = bfgs.BFGSSettings(max_iter=3000, gtol=0.0, gtol_value=REL_GRAD_TOL)
    max_outer: int = 12
    outer_tol: float = OUTER_TOL
    warm_start: bool = True
    progress_every: int = 0

    def __post_init__(self):
        if self.max_outer < 1 or self.inner.max_iter < 1:
            raise ValueError(f"max_outer and inner.max_iter must be >= 1, got {self.max_outer}, {self.inner.max_iter}")
        if not self.outer_tol > 0:
            raise ValueError(f"outer_tol: expected a positive angle [rad], got {self.outer_tol}")
        if isinstance(self.progress_every, bool) or not isinstance(self.progress_every, int) or self.progress_every < 0:
            raise ValueError(f"progress_every: expected an integer >= 0 (0: off), got {self.progress_every!r}")


class OuterState(NamedTuple):
    """State of the outer loop for one ball (a leading ball axis under vmap).

    k: outer iterations done (); q: current motion = the best finite iterate
    [m, rad] (N, 12); value: E there under ``weights`` (); aux: its terms
    (:class:`jaxpitch.objective.Aux`); weights: W0..W4 of the last inner loop
    (5,); inv_hessian: the last inner loop's inverse Hessian (n, n); scale: that
    loop's E at its start (its objective was E / scale) (); status: RUNNING or a
    :class:`Status` (); per outer iteration (max_outer,), -1 / NaN where not run:
    inner_status, iterations, evaluations, grad_norm (relative gradient at the
    inner loop's end [1/rad]), change (max |delta theta| [rad]); history: E per
    inner iteration (max_outer, max_iter + 1); weight_history: (max_outer, 5).
    """

    k: jax.Array
    q: jax.Array
    value: jax.Array
    aux: Aux
    weights: jax.Array
    inv_hessian: jax.Array
    scale: jax.Array
    status: jax.Array
    inner_status: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    grad_norm: jax.Array
    change: jax.Array
    history: jax.Array
    weight_history: jax.Array


class Result(NamedTuple):
    """The outcome of :func:`optimize` for one ball (leading ball axis under vmap).

    q: the returned motion (the best finite iterate) [m, rad] (N, 12); value: E
    of eq. (4) there, under ``weights`` (); aux: its terms; weights: W0..W4 of
    the last inner loop (5,); status: a :class:`Status` (); converged: status ==
    CONVERGED (); grad_norm: final relative gradient ||grad E||_inf / |E|
    [1/rad] (); outer_iterations (); per outer iteration (max_outer,), -1 / NaN
    where not run: inner_status, iterations, evaluations, grad_norms, change
    [rad]; history: E per inner iteration (max_outer, max_iter + 1);
    weight_history (max_outer, 5).
    """

    q: jax.Array
    value: jax.Array
    aux: Aux
    weights: jax.Array
    status: jax.Array
    converged: jax.Array
    grad_norm: jax.Array
    outer_iterations: jax.Array
    inner_status: jax.Array
    iterations: jax.Array
    evaluations: jax.Array
    grad_norms: jax.Array
    change: jax.Array
    history: jax.Array
    weight_history: jax.Array


def _scaled(y, args_carried):
    """E(y) / scale and the Aux, for BFGS: ``args_carried = (args, (weights, scale, renew))``.

    With renew (the inner loop's first evaluation, at y = 0): the weights renewed at y by the
    paper's rule and scale = E itself (so the value is 1), both held constant for the gradient
    (:func:`jaxpitch.objective.objective_renewing`); :func:`_renewed` then carries them to every
    later evaluation.
    """
    args, (weights, scale, renew) = args_carried
    e, aux = objective_renewing(y, dataclasses.replace(args, weights=weights), renew)
    return e / jnp.where(renew, jax.lax.stop_gradient(e), scale), aux


def _renewed(aux, duration, settings: ObjectiveSettings):
    """The ``(weights, scale, renew)`` that :func:`_scaled`'s renewing evaluation used, from its aux."""
    w = normalise_weights(aux.terms, duration, settings)
    return w, jnp.sum(aux.weighted), jnp.zeros((), bool)


def outer_init(arm, motion: Motion, ball, config: OptimizeConfig = OptimizeConfig()) -> OuterState:
    """The outer loop's state before its first iteration (no evaluation of E).

    Args: arm; motion: the initial motion (N samples); ball; config.
    """
    dtype = motion.q.dtype
    n_outer, n_hist = config.max_outer, config.inner.max_iter + 1
    n = n_params(config.objective, motion.t.shape[0])
    aux_shape = jax.eval_shape(lambda: objective(jnp.zeros(n, dtype), make_args(arm, motion, ball, config.objective,
                                                                                  jnp.ones(N_TERMS, dtype)))[1])
    nan = lambda *s: jnp.full(s, jnp.nan, dtype)  # noqa: E731
    minus1 = lambda *s: jnp.full(s, -1, jnp.int32)  # noqa: E731
    return OuterState(
        k=jnp.zeros((), jnp.int32), q=motion.q, value=nan(), aux=jax.tree.map(lambda a: jnp.zeros(a.shape, a.dtype), aux_shape),
        weights=jnp.ones(N_TERMS, dtype), inv_hessian=jnp.eye(n, dtype=dtype), scale=jnp.ones((), dtype),
        status=jnp.asarray(RUNNING, jnp.int32), inner_status=minus1(n_outer), iterations=minus1(n_outer),
        evaluations=minus1(n_outer), grad_norm=nan(n_outer), change=nan(n_outer), history=nan(n_outer, n_hist),
        weight_history=nan(n_outer, N_TERMS),
    )


def outer_terminate(state: OuterState, config: OptimizeConfig = OptimizeConfig()) -> jax.Array:
    """Whether the outer loop has stopped (() bool; per member under vmap)."""
    del config
    return state.status != RUNNING


def outer_step(arm, t, ball, state: OuterState, config: OptimizeConfig = OptimizeConfig(),
               ball_labels: tuple | None = None) -> OuterState:
    """One outer iteration: renew the weights at ``state.q`` and run the inner BFGS loop.

    A no-op for a state that has terminated (per member, with ``jnp.where``), so
    a batch stops changing member by member.

    Args: arm; t: grid [s] (N,); ball; state: :class:`OuterState`; config;
    ball_labels: only with ``config.progress_every > 0``: names the ball in the
    inner BFGS progress lines (``ball golf outer 2: bfgs iter ...``), a static
    tuple of (mass [kg], name) pairs; the line names the ball by its mass,
    which the program holds anyway (a new per-ball value would change the
    compiled arithmetic). None: ``outer 2: bfgs iter ...``.
    Returns: the next :class:`OuterState`; its status is CONVERGED when the
    inner loop converged and moved the motion by less than ``outer_tol``;
    NONFINITE, or MAX_ITERATIONS / STALLED (from the inner loop's status) when
    this was the last allowed outer iteration; else RUNNING.
    """
    # lax.cond skips the inner loop of a finished member when unbatched (the sweep's
    # default lax.map); under vmap it becomes a select and both sides run.
    return jax.lax.cond(outer_terminate(state, config), lambda st: st,
                        lambda st: _outer_iteration(arm, t, ball, st, config, ball_labels), state)


def _outer_iteration(arm, t, ball, state: OuterState, config: OptimizeConfig, ball_labels=None) -> OuterState:
    """:func:`outer_step` for a state that is still running."""
    s = config.objective
    q, k = state.q, state.k
    args = make_args(arm, Motion(t=t, q=q), ball, s, weights=jnp.ones(N_TERMS, q.dtype))
    n = n_params(args)
    warm = (k > 0) & config.warm_start & jnp.all(jnp.isfinite(state.inv_hessian))

    # BFGS's first evaluation (y = 0) renews the weights from its own terms and gives E(0) = sum W_k J_k,
    # the scale of this loop's E: no separate evaluation of the terms (one copy of the objective in the
    # compiled program: the sweep's compile ~1 s shorter). A warm H is rescaled by E(0) / the previous
    # scale, as H of E/e0 = (e0 / scale) H of E/scale.
    def renew(aux, _carried):
        w, e0, off = _renewed(aux, t[-1] - t[0], s)
        return (w, e0, off), jnp.where(warm, e0 / state.scale, 1.0)

    tag = None
    if config.progress_every > 0:  # static: names the inner progress lines; k + 1 is computed anyway
        tag = ({} if ball_labels is None else {"ball": (ball.mass, tuple(ball_labels))}) | {"outer": k + 1}
    unrenewed = (jnp.ones(N_TERMS, q.dtype), jnp.ones((), q.dtype), jnp.ones((), bool))
    res = bfgs.minimize(_scaled, jnp.zeros(n, q.dtype), args, config.inner, has_aux=True,
                        progress_every=config.progress_every, inv_hessian0=jnp.where(warm, state.inv_hessian,
                                                                                     jnp.eye(n, dtype=q.dtype)),
                        inv_hessian0_valid=warm, progress_tag=tag, carried=unrenewed, renew=renew)
    w, e0, _ = res.carried
    new_q = motion_from_y(res.y, args).q
    change = jnp.max(jnp.abs(new_q - q))
    rel_grad = res.grad_norm / jnp.where(res.value != 0, jnp.abs(res.value), 1.0)
    inner = jnp.asarray(res.status, jnp.int32)  # bfgs codes: same numbers as Status
    last = k + 1 >= config.max_outer
    converged = (inner == Status.CONVERGED) & (change < config.outer_tol)
    fail = jnp.where(inner == Status.CONVERGED, Status.MAX_ITERATIONS, inner)
    status = jnp.where(converged, Status.CONVERGED,
                       jnp.where(inner == Status.NONFINITE, Status.NONFINITE, jnp.where(last, fail, RUNNING)))
    new = OuterState(
        k=k + 1, q=new_q, value=res.value * e0, aux=res.aux, weights=w, inv_hessian=res.inv_hessian, scale=e0,
        status=status.astype(jnp.int32), inner_status=state.inner_status.at[k].set(inner),
        iterations=state.iterations.at[k].set(res.iterations), evaluations=state.evaluations.at[k].set(res.evaluations),
        grad_norm=state.grad_norm.at[k].set(rel_grad), change=state.change.at[k].set(change),
        history=state.history.at[k].set(res.history * e0), weight_history=state.weight_history.at[k].set(w),
    )
    return new


def result(state: OuterState) -> Result:
    """The :class:`Result` of a terminated :class:`OuterState` (a still-running state reads MAX_ITERATIONS)."""
    status = jnp.where(state.status == RUNNING, Status.MAX_ITERATIONS, state.status).astype(jnp.int32)
    last = jnp.maximum(state.k - 1, 0)
    return Result(
        q=state.q, value=state.value, aux=state.aux, weights=state.weights, status=status,
        converged=status == Status.CONVERGED,
        grad_norm=jnp.take_along_axis(state.grad_norm, last[..., None], axis=-1)[..., 0],
        outer_iterations=state.k, inner_status=state.inner_status, iterations=state.iterations,
        evaluations=state.evaluations, grad_norms=state.grad_norm, change=state.change, history=state.history,
        weight_history=state.weight_history,
    )


def optimize(arm, motion: Motion, ball, config: OptimizeConfig = OptimizeConfig()) -> Result:
    """Optimise theta5..theta11 of ``motion`` for ``ball`` (paper Figure 3).

    Args:
      arm: the model (:class:`~jaxpitch.model.ArmModel`, one arm).
      motion: the initial motion, one :class:`~jaxpitch.motion.Motion` with q (N, 12).
      ball: one :class:`~jaxpitch.balls.Ball` or a Table 2 name ("baseball");
        vmap this function over a stacked batch of balls (or of motions) for several.
      config: :class:`OptimizeConfig`.
    Returns:
      :class:`Result`. Failures of the optimisation are status codes, never exceptions.
    Raises:
      TypeError / ValueError naming the argument for wrong types or shapes (checked
      before any work; jit- and vmap-safe), Float64Error when JAX's float64 is off.
    """
    arm, motion, ball = check_inputs(arm, motion, ball, "optimize")
    if not isinstance(config, OptimizeConfig):
        raise TypeError(f"config: expected an OptimizeConfig, got {type(config).__name__}")
    state = jax.lax.while_loop(lambda s: ~outer_terminate(s, config),
                               lambda s: outer_step(arm, motion.t, ball, s, config),
                               outer_init(arm, motion, ball, config))
    return result(state)


def check_inputs(arm, motion, ball, where: str):
    """(arm, motion, ball) checked for :func:`optimize` and :func:`check_stationary`.

    A ball name becomes its Ball; one arm, one motion (q of shape (N, 12)) and one
    ball are required (vmap for batches); float64 must be on.
    """
    require_float64(where)
    arm = check_arm(arm)
    if not isinstance(motion, Motion):
        raise TypeError(f"motion: expected a Motion (jaxpitch.make_motion(t, q)), got {type(motion).__name__}")
    if jnp.ndim(motion.q) != 2:
        raise ValueError(f"motion.q: expected one motion of shape (N, 12) [m, rad], got shape {jnp.shape(motion.q)}; "
                         "map over a batch of motions with jax.vmap")
    if jnp.ndim(arm.stature) != 0:
        raise ValueError(f"arm: expected one ArmModel, got a batch {jnp.shape(arm.stature)}; map with jax.vmap")
    return arm, motion, as_ball(ball, single=True)


class StationarityCheck(NamedTuple):
    """Autodiff gradient against central finite differences at a returned motion (:func:`check_stationary`).

    Every slope is dE/ds / |E| along a unit direction [1/rad]; the verdict
    compares differences with error estimates, never with a fixed tolerance at
    the noise floor, so it does not depend on the CPU's rounding.

    value: E there (); rel_grad: ||grad E||_inf / |E| by autodiff [1/rad] ();
    slope_ad, slope_fd: the slopes by autodiff and by Richardson-extrapolated
    central differences (n_dir,) [1/rad], the first direction the unit gradient,
    the others random; fd_error: max |slope_ad - slope_fd| [1/rad] ();
    fd_error_estimate: (n_dir,) [1/rad] the finite difference's own error
    estimate (truncation |D(h/2) - D(h)| / 3 plus rounding 2 noise / h);
    noise: () the rounding noise of E / |E|, measured from fourth differences
    of E at :data:`NOISE_STEP` spacing (floored at machine epsilon);
    below_tolerance: (n_dir,) bool, both slopes within ``REL_GRAD_TOL``;
    one_sided_error: (n_dir, 2, 2) |forward or backward difference - slope_ad|
    / |E| at steps h and h/10 (axis 1: forward, backward; axis 2: h, h/10),
    which shrink ~10x for a C1 objective and stay put at a kink;
    one_sided_converge: () bool, they shrink (:data:`ONE_SIDED_RATIO`, above
    their rounding floor); away_slope_ad, away_slope_fd, away_error_estimate:
    (n_dir,) [1/rad] the same comparison at a point :data:`AWAY_STEP` rad from
    the motion, where the slopes stand far above the noise; gradient_ok: ()
    bool, there they agree within :data:`AGREE_SIGMAS` estimates and the
    estimates are below :data:`CONCLUSIVE` of the largest slope (so a wrong
    gradient cannot hide in the noise); agrees: () bool, at the motion every
    direction agrees within :data:`AGREE_SIGMAS` estimates or has both slopes
    below the tolerance, the one-sided differences converge, and gradient_ok.
    """

    value: jax.Array
    rel_grad: jax.Array
    slope_ad: jax.Array
    slope_fd: jax.Array
    fd_error: jax.Array
    fd_error_estimate: jax.Array
    noise: jax.Array
    below_tolerance: jax.Array
    one_sided_error: jax.Array
    one_sided_converge: jax.Array
    away_slope_ad: jax.Array
    away_slope_fd: jax.Array
    away_error_estimate: jax.Array
    gradient_ok: jax.Array
    agrees: jax.Array


#: Central-difference step of :func:`check_stationary` [rad] (and h/2 for the extrapolation).
FD_STEP = 1e-4
#: Autodiff and finite differences agree when they differ by at most this many error estimates
#: (the estimate bounds the truncation and is about one standard deviation of the rounding).
AGREE_SIGMAS = 4.0
#: One-sided differences at h/10 must be this much closer to the autodiff slope than at h
#: (0.1 for a smooth function; a kink leaves them where they are), above their rounding floor.
ONE_SIDED_RATIO = 0.3
#: Spacing of the samples of E whose fourth differences measure its rounding noise [rad]: small
#: enough that what a fourth difference leaves of a smooth E, E''''(4 s)^4, is far below eps |E|.
NOISE_STEP = 1e-8
#: Distance from the motion of the point where the gradient's correctness is checked [rad]
#: (along a random unit direction), where the slopes stand far above the rounding noise.
AWAY_STEP = 0.05
#: There the finite difference must be conclusive: its error estimate below this fraction of the largest slope.
CONCLUSIVE = 1e-3


#: Offsets of the central differences, in units of the step h: +-h, +-h/2, +-h/10.
_FD_OFFSETS = (1.0, 0.5, 0.1)
#: Offsets of the noise samples, in units of :data:`NOISE_STEP`.
_NOISE_OFFSETS = tuple(range(-4, 5))


def _judge(value, grad, dirs, fd_values, noise_values, step, tol):
    """The comparison at one point from the evaluations :func:`verify_gradient` made there.

    Args: value: e(y) (); grad: (n,); dirs: (n_dir, n) unit directions; fd_values: (n_dir, 2, 3)
    e at y + s h_j d (s = +1, -1; h_j = h, h/2, h/10); noise_values: (n_noise, 9) e along the noise
    directions at :data:`NOISE_STEP` spacing; step: h [rad]; tol [1/rad].
    Returns (slope_ad, slope_fd, estimate, noise, one_sided_error, converge, below), slopes per |e|.
    """
    scale = jnp.abs(value)
    hs = step * jnp.asarray(_FD_OFFSETS, value.dtype)
    plus, minus = fd_values[:, 0], fd_values[:, 1]
    cd = (plus - minus) / (2 * hs)  # (n_dir, 3): D(h), D(h/2), D(h/10)
    slope_fd = (4 * cd[:, 1] - cd[:, 0]) / 3 / scale  # Richardson's extrapolation of D(h/2) and D(h)
    trunc = jnp.abs(cd[:, 1] - cd[:, 0]) / 3 / scale  # the error of D(h/2): bounds the extrapolation's
    s = noise_values  # a fourth difference removes every cubic: what remains is rounding, variance 70 sigma^2
    d4 = s[:, :-4] - 4 * s[:, 1:-3] + 6 * s[:, 2:-2] - 4 * s[:, 3:-1] + s[:, 4:]
    noise = jnp.maximum(jnp.sqrt(jnp.mean(d4 ** 2) / 70.0), jnp.finfo(value.dtype).eps * scale) / scale
    est = trunc + 2.0 * noise / step  # Richardson's combination amplifies the rounding of E by ~2 / h
    slope_ad = dirs @ grad / scale
    one_sided = jnp.stack([(plus - value) / hs, (value - minus) / hs], axis=1)[..., jnp.asarray([0, 2])] / scale
    one_sided_error = jnp.abs(one_sided - slope_ad[:, None, None])
    floor = AGREE_SIGMAS * 1.5 * noise / (step / 10)  # the rounding of a one-sided difference at h/10
    converge = jnp.all(one_sided_error[..., 1] <= ONE_SIDED_RATIO * one_sided_error[..., 0] + floor)
    below = (jnp.abs(slope_ad) <= tol) & (jnp.abs(slope_fd) <= tol)
    return slope_ad, slope_fd, est, noise, one_sided_error, converge, below


def verify_gradient(e, y0, key, *, n_random: int = 2, step: float = FD_STEP,
                    tol: float = REL_GRAD_TOL) -> StationarityCheck:
    """Compare autodiff slopes of a scalar ``e(y)`` with finite differences at ``y0`` and at a point away from it.

    The machine-independent core of :func:`check_stationary`, for any differentiable ``e`` (the
    tests give it a deliberately wrong gradient). At ``y0`` and at ``y1`` = ``y0`` +
    :data:`AWAY_STEP` along a random unit vector, along the unit gradient and ``n_random``
    random unit vectors (``n_random`` >= 1), the autodiff slope is compared with the
    Richardson-extrapolated central difference (4 D(h/2) - D(h)) / 3 and its error estimate:
    the truncation |D(h/2) - D(h)| / 3 plus the rounding 2 sigma / h, sigma the noise of e
    measured there (RMS fourth difference of 9 samples :data:`NOISE_STEP` apart along the random
    directions, / sqrt(70); at least machine epsilon |e|). e is traced twice, once for its value
    and once for its gradient: every evaluation point goes through one ``lax.map``.

    Args: e: y (n,) -> scalar; y0: (n,) [rad]; key: a PRNG key; n_random; step: h [rad];
    tol: the stationarity tolerance of both slopes [1/rad]. Returns a :class:`StationarityCheck`.
    """
    if n_random < 1:
        raise ValueError(f"n_random: expected at least 1 random direction (the noise is measured along them), "
                         f"got {n_random}")
    n = y0.shape[0]
    k_dirs, k_away, k_away_dirs = jax.random.split(key, 3)

    def unit(v):
        return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-300)

    points = jnp.stack([y0, y0 + AWAY_STEP * unit(jax.random.normal(k_away, (n,), y0.dtype))])  # here, away
    values, grads = jax.vmap(jax.value_and_grad(e))(points)  # one trace of the gradient
    dirs = jnp.stack([unit(jnp.concatenate([unit(g)[None], jax.random.normal(k, (n_random, n), y0.dtype)]))
                      for g, k in zip(grads, (k_dirs, k_away_dirs))])  # (2 points, n_dir, n)
    hs = step * jnp.asarray(_FD_OFFSETS, y0.dtype)
    signs = jnp.asarray([1.0, -1.0], y0.dtype)
    fd_points = (points[:, None, None, None, :]
                 + signs[None, None, :, None, None] * hs[None, None, None, :, None] * dirs[:, :, None, None, :])
    ks = NOISE_STEP * jnp.asarray(_NOISE_OFFSETS, y0.dtype)
    noise_points = points[:, None, None, :] + ks[None, None, :, None] * dirs[:, 1:, None, :]
    flat = jnp.concatenate([fd_points.reshape(-1, n), noise_points.reshape(-1, n)])
    evaluated = jax.lax.map(e, flat)
    n_fd = fd_points.size // n
    fd_values = evaluated[:n_fd].reshape(fd_points.shape[:-1])
    noise_values = evaluated[n_fd:].reshape(noise_points.shape[:-1])

    here = _judge(values[0], grads[0], dirs[0], fd_values[0], noise_values[0], step, tol)
    away = _judge(values[1], grads[1], dirs[1], fd_values[1], noise_values[1], step, tol)
    slope_ad, slope_fd, est, noise, one_sided_error, converge, below = here
    a_ad, a_fd, a_est = away[:3]
    diff = jnp.abs(slope_ad - slope_fd)
    gradient_ok = (jnp.all(jnp.abs(a_ad - a_fd) <= AGREE_SIGMAS * a_est)
                   & jnp.all(a_est <= CONCLUSIVE * jnp.max(jnp.abs(a_ad))))
    agrees = jnp.all((diff <= AGREE_SIGMAS * est) | below) & converge & gradient_ok
    return StationarityCheck(value=values[0], rel_grad=jnp.max(jnp.abs(grads[0])) / jnp.abs(values[0]),
                             slope_ad=slope_ad, slope_fd=slope_fd, fd_error=jnp.max(diff), fd_error_estimate=est,
                             noise=noise, below_tolerance=below, one_sided_error=one_sided_error,
                             one_sided_converge=converge, away_slope_ad=a_ad, away_slope_fd=a_fd,
                             away_error_estimate=a_est, gradient_ok=gradient_ok, agrees=agrees)


def check_stationary(arm, motion: Motion, ball, weights, settings: ObjectiveSettings = ObjectiveSettings(),
                     n_random: int = 2, seed: int = 0, step: float = FD_STEP) -> StationarityCheck:
    """Check a returned motion is a stationary point of eq. (4): autodiff and finite differences agree.

    E is evaluated with the given weights around ``motion`` (y = 0) and judged by
    :func:`verify_gradient`: along the unit gradient and ``n_random`` random unit
    directions, dE/ds by autodiff against (4 D(h/2) - D(h)) / 3, D(h) = (E(h) -
    E(-h)) / (2 h), h = step, within the difference's own error estimate
    (truncation and the measured rounding of E), slopes both below ``REL_GRAD_TOL``
    counting as stationary; the gradient's correctness is checked at a point away
    from the optimum, where the slopes dominate the noise. A motion is verified
    stationary when rel_grad is below the tolerance and ``agrees``.

    Args: arm; motion: the returned motion; ball; weights: W0..W4 (5,) of its
    inner loop; settings; n_random; seed; step [rad]. Inputs are checked as by
    :func:`optimize` (a ball may be given by its Table 2 name).
    """
    arm, motion, ball = check_inputs(arm, motion, ball, "check_stationary")
    args = make_args(arm, motion, ball, settings, weights=weights)
    y0 = jnp.zeros(n_params(args), motion.q.dtype)
    return verify_gradient(lambda y: objective(y, args)[0], y0, jax.random.PRNGKey(seed), n_random=n_random,
                           step=step)


#: :func:`check_stationary` compiled once per (settings, n_random, seed, step) and grid size, for any arm,
#: motion, ball (a Ball, not a name) and weights passed as arguments: the sweep's report checks its balls one
#: after another with it, and through the persistent compile cache a later run with the same settings
#: reuses the program.
check_stationary_jit = jax.jit(check_stationary, static_argnames=("settings", "n_random", "seed", "step"))


def state_to_arrays(state: OuterState) -> dict:
    """An OuterState (batched or not) as a flat dict of numpy arrays (for checkpoints)."""
    d = {}
    for name, val in state._asdict().items():
        if name == "aux":
            for an, av in val._asdict().items():
                d[f"aux.{an}"] = np.asarray(av)
        else:
            d[name] = np.asarray(val)
    return d


def state_from_arrays(d, like: OuterState) -> OuterState:
    """The inverse of :func:`state_to_arrays`, checked against the shapes and dtypes of ``like``.

    Raises ValueError naming the first field that is missing or of the wrong shape.
    """
    flat = state_to_arrays(like)
    for k, ref in flat.items():
        if k not in d:
            raise ValueError(f"field {k!r} missing")
        if np.shape(d[k]) != ref.shape:
            raise ValueError(f"field {k!r}: expected shape {ref.shape}, got {np.shape(d[k])}")
    aux = like.aux._make(jnp.asarray(d[f"aux.{an}"], dtype=getattr(like.aux, an).dtype) for an in like.aux._fields)
    fields = {n: (aux if n == "aux" else jnp.asarray(d[n], dtype=getattr(like, n).dtype)) for n in like._fields}
    return OuterState(**fields)
