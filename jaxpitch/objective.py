"""The objective of the paper's eq. (4) and its weight-normalisation rule.

    E = W0 int sum_{i=5..11} tau_i^2 dt + W1 int sum (dtau_i/dt)^2 dt
        + W2 P_speed + W3 P_range + W4 P_torque

``objective(y, args) -> (E, aux)`` has the form that our BFGS, optax and scipy
all accept. ``y`` moves the 7 arm joints theta5..theta11 away from the initial
motion; theta0..theta4 (pelvis and trunk) stay as in the initial motion.

Parameterisations (``ObjectiveSettings.parameterization``):

- ``"bspline"`` (default): Theta(t) = Theta_init(t) + B(t) c, with K uniform
  cubic B-splines per joint whose supports lie inside the window, so the
  displacement is exactly zero on the first and last 4 samples. y = c (7 K,).
- ``"samples"``: the paper's per-sample form, y = the displacement of every
  sample except the first and last ``n_fixed_end`` = 4 (7 (N - 2 n_fixed_end),).

Held fixed at the window ends: theta5..11 and their velocity (and, for the
B-splines, acceleration) at the first and last samples, exactly under the
finite-difference scheme of :func:`jaxpitch.motion.derivatives`. The window starts in the
take-back and ends in the follow-through, where the arm joins the rest of the
body's captured motion (the paper recombines the optimised arm with the
original whole-body motion), so the ends must match it.

Penalties (C2 squared hinges :func:`hinge2`, onset widths s = presets.PENALTY_ONSET;
h_s(x) ~ max(0, x)^2):
- P_speed = h_s(v_thr - v_release) [(m/s)^2], v_thr = 35 m/s;
- P_range = int sum_i (h_s(theta_i - hi_i) + h_s(lo_i - theta_i)) dt
  [rad^2 s] with presets.JOINT_RANGES_DEG (AAOS; pitchers' layback allowed);
- P_torque = int sum_i (h_s(tau_i - thr_i) + h_s(-tau_i - thr_i)) dt [N^2 m^2 s] with
  50 N m for the elbow joints theta8, theta9 and 10 N m for the wrist joints theta10, theta11.

Torques: Newton-Euler with the ball held until the continuous-time release t*
(the paper's rule, :func:`jaxpitch.release.smooth_release`) and gone after it;
each time integral switches from the held to the free integrand at t*
(:func:`_split_integral`). The torque rate of each phase is that phase's own
derivative; the step at release (the ball leaving the hand) is not a rate and
is not penalised. E is C1 in y everywhere (no |x|, max or argmax in a
differentiated path; tests/test_objective.py checks it with finite differences).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.dynamics import TrunkMotion, arm_newton_euler, trunk_motion
from jaxpitch.balls import Ball
from jaxpitch.model import ARM, COORDINATE_NAMES, N_ARM, ArmModel  # the joint layout is the model's
from jaxpitch.motion import Motion, derivatives
from jaxpitch.release import SmoothRelease, ball_path, smooth_release

#: Per-joint torque thresholds of P_torque for theta5..theta11 [N m]; inf = no
#: threshold (shoulder). Elbow (theta8 flexion, theta9 pronation): 50 N m;
#: wrist (theta10, theta11): 10 N m (paper, section 3).
TORQUE_THRESHOLDS = (
    np.inf, np.inf, np.inf,
    presets.ELBOW_TORQUE_THRESHOLD, presets.ELBOW_TORQUE_THRESHOLD,
    presets.WRIST_TORQUE_THRESHOLD, presets.WRIST_TORQUE_THRESHOLD,
)
#: The terms of eq. (4), in the order of Terms.values, the weights W0..W4 and every output.
TERM_NAMES = ("torque", "torque_rate", "release_speed", "joint_range", "joint_torque")
N_TERMS = len(TERM_NAMES)
#: Names of the optimised coordinates (theta5..theta11), the order of peak_torque.
ARM_COORDINATES = COORDINATE_NAMES[ARM]


@dataclasses.dataclass(frozen=True)
class ObjectiveSettings:
    """Static settings of the objective (hashable; no array leaves).

    parameterization: "bspline" or "samples"; n_basis: B-splines per joint (K);
    n_fixed_end: samples held at each end for "samples" (under the
    finite-difference scheme 3 hold q and qd, 4 also qdd; default 4).
    zero_penalty_scale: the unit violation a zero penalty is normalised by (see
    :func:`normalise_weights`): (release speed [m/s], joint range [deg], torque [N m]).
    penalty_onset: onset widths of the penalties' C2 hinges (:func:`hinge2`):
    (release speed [m/s], joint angle [deg], torque [N m]); zeros give the plain
    C1 max(0, x)^2.
    """

    parameterization: str = "bspline"
    n_basis: int = 15
    n_fixed_end: int = 4
    zero_penalty_scale: tuple = (1.0, 1.0, 1.0)
    penalty_onset: tuple = presets.PENALTY_ONSET

    def __post_init__(self):
        if self.parameterization not in ("bspline", "samples"):
            raise ValueError(f"parameterization: expected 'bspline' or 'samples', got {self.parameterization!r}")
        if self.n_basis < 1 or self.n_fixed_end < 1:
            raise ValueError(f"n_basis >= 1 and n_fixed_end >= 1 expected, got {self.n_basis}, {self.n_fixed_end}")


#: Samples at each end of the window where the B-spline displacement is exactly 0:
#: four, the width of the one-sided stencils of motion.derivatives, so q, qd and
#: qdd at both ends are exactly those of the initial motion.
BSPLINE_CLEAR_SAMPLES = 4


def bspline_basis(t, n_basis: int) -> np.ndarray:
    """K uniform cubic B-splines, zero on the first and last 4 samples (N, K).

    The splines span [t_3, t_{N-4}] (BSPLINE_CLEAR_SAMPLES); knot spacing
    h = span / (K + 3); basis k is centred at t_3 + (k + 2) h with support 4 h,
    so every spline and its first two derivatives vanish at the span's ends
    (de Boor 1978, ch. IX, the uniform cubic B-spline).
    """
    xp = np if isinstance(t, (np.ndarray, list, tuple)) else jnp  # numpy in, numpy out; traced t works too
    t = xp.asarray(t)
    c = BSPLINE_CLEAR_SAMPLES - 1
    span = t[-1 - c] - t[c]
    h = span / (n_basis + 3)
    centres = t[c] + h * (xp.arange(n_basis) + 2)
    u = xp.abs((t[:, None] - centres[None, :]) / h)
    inner = (4.0 - 6.0 * u**2 + 3.0 * u**3) / 6.0
    outer = (2.0 - u) ** 3 / 6.0
    return xp.where(u < 1.0, inner, xp.where(u < 2.0, outer, 0.0))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ObjectiveArgs:
    """Everything the objective needs besides y (a pytree; vmap over ``ball``).

    arm, ball: the model; t: grid [s] (N,); q0: initial motion [m, rad] (N, 12);
    basis: (N, K) B-splines or None; weights: W0..W4 (5,); settings: static.
    Precomputed from the initial motion by :func:`make_args` (y never moves
    them): trunk: the motion of frame 4 (:class:`jaxpitch.dynamics.TrunkMotion`);
    arm0: theta5..11 and their first two derivatives, time last (7, 3, N)
    [rad, rad/s, rad/s^2]; basis_t: the B-splines and their derivatives by the
    same finite differences, (K, 3 N) [1, 1/s, 1/s^2] (derivative order
    major, time minor: the layout in which y's map and its transpose need no
    copies), or None.
    """

    arm: ArmModel
    ball: Ball
    t: jax.Array
    q0: jax.Array
    basis: jax.Array
    weights: jax.Array
    trunk: TrunkMotion
    arm0: jax.Array
    basis_t: jax.Array
    settings: ObjectiveSettings = dataclasses.field(metadata=dict(static=True))


def n_params(args_or_settings, n_samples: int | None = None) -> int:
    """Length of y for these settings."""
    s = getattr(args_or_settings, "settings", args_or_settings)
    if s.parameterization == "bspline":
        return N_ARM * s.n_basis
    n = n_samples if n_samples is not None else args_or_settings.t.shape[0]
    return N_ARM * (n - 2 * s.n_fixed_end)


def motion_from_y(y, args: ObjectiveArgs) -> Motion:
    """The motion that y describes: the initial motion with theta5..11 displaced."""
    s = args.settings
    if s.parameterization == "bspline":
        disp = args.basis @ jnp.reshape(y, (s.n_basis, N_ARM))
    else:
        k = s.n_fixed_end
        inner = jnp.reshape(y, (args.t.shape[0] - 2 * k, N_ARM))
        disp = jnp.pad(inner, ((k, k), (0, 0)))
    return Motion(t=args.t, q=args.q0.at[:, ARM].add(disp))


def arm_motion(y, args: ObjectiveArgs):
    """theta5..11 of the motion y describes and their derivatives, time last (7, 3, N).

    Axis 1: angle [rad], velocity [rad/s], acceleration [rad/s^2], by the scheme
    of :func:`jaxpitch.motion.derivatives` (for the B-splines through the
    precomputed derivatives of the basis, which is the same linear map).
    """
    s = args.settings
    if s.parameterization == "bspline":
        coef = jnp.reshape(y, (s.n_basis, N_ARM))
        return args.arm0 + jnp.reshape(coef.T @ args.basis_t, args.arm0.shape)
    k = s.n_fixed_end
    inner = jnp.reshape(y, (args.t.shape[0] - 2 * k, N_ARM))
    qa = args.arm0[:, 0] + jnp.pad(inner.T, ((0, 0), (k, k)))
    qda, qdda = derivatives(qa, args.t[1] - args.t[0], axis=-1)
    return jnp.stack([qa, qda, qdda], axis=1)


class Terms(NamedTuple):
    """The five unweighted terms of eq. (4) and what they were computed from."""

    values: jax.Array  # (5,): J0 [N^2 m^2 s], J1 [N^2 m^2 / s], J2 [(m/s)^2], J3 [rad^2 s], J4 [N^2 m^2 s]
    tau: jax.Array  # (N, 12) torques, held before and at release, free after (the release sample: its held share)
    release_index: jax.Array  # the paper's release sample
    release_speed: jax.Array  # [m/s] at the continuous-time release t*
    release_time: jax.Array  # t* [s]
    peak_torque: jax.Array  # (7,) max |tau_i| for theta5..11 [N m]


def continuous_release(arm, motion: Motion, ball) -> SmoothRelease:
    """The release in continuous time for a motion (:func:`jaxpitch.release.smooth_release`).

    Args: arm; motion; ball: the held ball.
    Returns: :class:`jaxpitch.release.SmoothRelease` (the paper's sample, t* [s],
    the ball's velocity [m/s] and speed [m/s] at t*).
    """
    _, vel = ball_path(arm, motion, ball)
    return smooth_release(motion.t, vel.T)


def _split_integral(held, free, t_rel, t, dt):
    """int_0^T f dt with f = held before t_rel and free after, both linear between samples.

    = trapezoid(free) + int_{t_0}^{t_rel} (held - free) dt, the second integral
    exact for the piecewise-linear interpolant of held - free, so the result is
    C1 in t_rel (its derivative is held(t_rel) - free(t_rel)) and C1 in the samples.

    Args: held, free: integrands at the samples (N,); t_rel: release time [s] ();
    t: grid [s] (N,); dt: step [s].
    """
    n = t.shape[0]
    d = held - free
    x = jnp.clip((t_rel - t[0]) / dt, 0.0, n - 1.0)
    j = jnp.clip(jnp.floor(jax.lax.stop_gradient(x)), 0, n - 2).astype(jnp.int32)
    u = x - j
    k = jnp.arange(n)
    full = jnp.where(k < j, 1.0, 0.0) * 0.5 * (d + jnp.roll(d, -1))  # segments [t_k, t_k+1] before t_j
    d_j, d_j1 = d[j], d[j + 1]
    part = d_j * u + 0.5 * (d_j1 - d_j) * u**2
    return jnp.trapezoid(free, dx=dt, axis=-1) + dt * (jnp.sum(full) + part)


def hinge2(x, s: float = 0.0):
    """The penalty shape: a squared hinge with a cubic onset of width s >= 0 (same unit as x).

    s = 0: max(0, x)^2, C1 (its curvature jumps from 0 to 2 at x = 0).
    s > 0: x^3 / (3 s) for 0 <= x < s, x^2 - s x + s^2 / 3 for x >= s, 0 below 0:
    value, slope and curvature (2 x / s, then 2) are continuous, so the penalty is
    C2 and differs from max(0, x)^2 by at most s x (presets.PENALTY_ONSET).
    """
    xp = jnp.where(x > 0, x, 0.0)
    if s == 0.0:
        return xp**2
    return jnp.where(xp < s, xp**3 / (3 * s), xp**2 - s * xp + s**2 / 3)


def _limited_rows(thresholds: np.ndarray):
    """The joints with a finite torque threshold, as a slice when they are contiguous (else an index array).

    A slice's reverse mode is a pad that XLA fuses; an index array is a gather, whose transpose XLA:CPU
    runs as a scatter loop (a profile of the sweep showed four such loops per value + gradient).
    """
    idx = np.flatnonzero(np.isfinite(thresholds))
    if idx.size and np.all(np.diff(idx) == 1):
        return slice(int(idx[0]), int(idx[-1]) + 1)
    return idx


def terms(arm, motion: Motion, ball, settings: "ObjectiveSettings | None" = None) -> Terms:
    """The five terms of eq. (4) for one motion and one ball (unweighted)."""
    return terms_of_arm(arm, *_trunk_and_arm(arm, motion), ball, settings)


def _trunk_and_arm(arm, motion: Motion):
    """What the arm pass needs from a motion: (trunk motion, t, theta5..11 with derivatives (7, 3, N))."""
    qd, qdd = derivatives(motion.q, motion.t[1] - motion.t[0])
    trunk = trunk_motion(arm, motion.q.T, qd.T, qdd.T)
    return trunk, motion.t, jnp.stack([motion.q.T[ARM], qd.T[ARM], qdd.T[ARM]], axis=1)


def terms_of_arm(arm, trunk: TrunkMotion, t, qa, ball, settings: "ObjectiveSettings | None" = None) -> Terms:
    """The five terms of eq. (4) from the trunk motion and the arm joints (unweighted).

    Args: arm; trunk: :func:`jaxpitch.dynamics.trunk_motion`; t: grid [s]
    (N,); qa: theta5..11, their velocities and accelerations, time last (7, 3, N)
    (:func:`arm_motion`); ball: the held ball; settings: :class:`ObjectiveSettings`
    (the penalty shape; default if None). The objective's hot path: one Newton-Euler pass over
    the arm gives both torque series and the ball's path.

    Every term is C1 in the motion: the release time t* is continuous-time and C1
    (:func:`jaxpitch.release.smooth_release`); the torque terms integrate the
    held-ball integrand up to t* and the free one after it
    (:func:`_split_integral`); the penalties are C2 squared hinges
    (:func:`hinge2`) with no |x|.
    """
    dt = t[1] - t[0]
    out = arm_newton_euler(arm, trunk, qa[:, 0], qa[:, 1], qa[:, 2], ball)
    # The torques and the ball's velocity are materialised once for every term that reads them: without
    # the barrier XLA fuses their ~100 operations per sample into each consumer and computes them again
    # there (without it the value + gradient compiled 15-25 % and ran ~5 % slower; benchmarks/README.md).
    tau_free, tau_ball, ball_velocity = jax.lax.optimization_barrier((out.tau_free, out.tau_ball, out.ball_velocity))
    out = out._replace(tau_free=tau_free, tau_ball=tau_ball, ball_velocity=ball_velocity)
    rel = smooth_release(t, out.ball_velocity)
    free, held = out.tau_free[ARM], out.tau_free[ARM] + out.tau_ball[ARM]
    r_free = derivatives(out.tau_free[ARM], dt, axis=-1)[0]
    r_held = r_free + derivatives(out.tau_ball[ARM], dt, axis=-1)[0]

    s = ObjectiveSettings() if settings is None else settings
    on_speed, on_deg, on_tau = s.penalty_onset
    on_deg = float(np.deg2rad(on_deg))
    thr = np.asarray(TORQUE_THRESHOLDS)
    rows = _limited_rows(thr)

    def over(tau):  # sum over the limited joints of the squared excess of |tau| over its threshold
        th, lim = thr[rows][:, None], tau[rows]
        return jnp.sum(hinge2(lim - th, on_tau) + hinge2(-lim - th, on_tau), axis=0)

    j0 = _split_integral(jnp.sum(held**2, axis=0), jnp.sum(free**2, axis=0), rel.time, t, dt)
    j1 = _split_integral(jnp.sum(r_held**2, axis=0), jnp.sum(r_free**2, axis=0), rel.time, t, dt)
    j2 = hinge2(presets.RELEASE_SPEED_THRESHOLD - rel.speed, on_speed)
    lo, hi = np.deg2rad(np.asarray(presets.JOINT_RANGES_DEG)).T
    th = qa[:, 0]
    j3 = jnp.trapezoid(jnp.sum(hinge2(th - hi[:, None], on_deg) + hinge2(lo[:, None] - th, on_deg), axis=0), dx=dt)
    j4 = _split_integral(over(held), over(free), rel.time, t, dt)
    w = (t <= rel.time).astype(t.dtype)  # for the reports: the ball held at the samples up to t*
    tau = (out.tau_free + w * out.tau_ball).T
    return Terms(
        values=jnp.stack([j0, j1, j2, j3, j4]), tau=tau, release_index=rel.index, release_speed=rel.speed,
        release_time=rel.time, peak_torque=jnp.max(jnp.abs(jax.lax.stop_gradient(tau[:, ARM])), axis=0),
    )


def normalise_weights(values, duration, settings: ObjectiveSettings = ObjectiveSettings()):
    """Weights W0..W4 by the paper's rule from the unweighted terms of a motion (5,).

    W0 = 1 and v0 = J0; then W_k = r_k v0 / J_k so that the weighted terms stand
    v0 : W1 J1 : W2 J2 : W3 J3 : W4 J4 = 1 : 1 : 1 : 3 : 2 (presets.WEIGHT_RATIOS).

    A penalty that is zero at that motion has no ratio to match. We then give it
    the weight a unit violation would get: J_k is replaced by the value of a
    1 m/s release-speed shortfall, of 1 deg outside a range over the whole
    window, or of 1 N m over a threshold over the whole window
    (``settings.zero_penalty_scale``), so the weight stays finite and a new
    violation of that size costs as much as the rule intends. The same floor
    applies when J_k is positive but smaller than that unit value.

    Args: values: J0..J4 (5,); duration: window length [s].
    """
    v0 = values[0]
    sp, deg, nm = settings.zero_penalty_scale
    tiny = 1e-30  # J0, J1 are positive for any real motion; this only guards the division
    floor = jnp.stack([jnp.asarray(tiny), jnp.asarray(tiny), jnp.asarray(sp**2), np.deg2rad(deg) ** 2 * duration, nm**2 * duration])
    ratios = jnp.asarray(presets.WEIGHT_RATIOS)
    w = ratios * v0 / jnp.maximum(values, floor)
    return w.at[0].set(1.0)


class Aux(NamedTuple):
    """Everything an objective evaluation reports besides E."""

    terms: jax.Array  # (5,) unweighted J0..J4
    weighted: jax.Array  # (5,) W_k J_k
    release_index: jax.Array  # the paper's release sample
    release_speed: jax.Array  # [m/s] at t*
    release_time: jax.Array  # t* [s]
    peak_torque: jax.Array  # (7,) [N m]


def objective(y, args: ObjectiveArgs):
    """E(y) of eq. (4) and the per-term report: ``(E, Aux)``.

    Args:
      y: parameters (see :func:`n_params`), float64.
      args: :class:`ObjectiveArgs`.
    """
    tr = terms_of_arm(args.arm, args.trunk, args.t, arm_motion(y, args), args.ball, args.settings)
    return _weighed(tr, args.weights)


def objective_renewing(y, args: ObjectiveArgs, renew):
    """:func:`objective`, but where ``renew``, with the weights renewed at y by the paper's rule: ``(E, Aux)``.

    The weights are then :func:`normalise_weights` of this y's terms, held constant for the
    derivative (so E and its gradient are those of :func:`objective` with those weights): one
    evaluation both renews the weights of an outer iteration and starts its BFGS loop
    (:mod:`jaxpitch.optimize`). The weights used are ``normalise_weights(aux.terms, ...)``.

    Args: y: parameters (n,); args: :class:`ObjectiveArgs` (its weights apply where not renew);
    renew: () bool (may be traced).
    """
    tr = terms_of_arm(args.arm, args.trunk, args.t, arm_motion(y, args), args.ball, args.settings)
    renewed = jax.lax.stop_gradient(normalise_weights(tr.values, args.t[-1] - args.t[0], args.settings))
    return _weighed(tr, jnp.where(renew, renewed, args.weights))


def _weighed(tr: Terms, weights):
    """``(E, Aux)`` of the terms ``tr`` under ``weights`` (5,): E = sum W_k J_k, eq. (4)."""
    weighted = weights * tr.values
    aux = Aux(terms=tr.values, weighted=weighted, release_index=tr.release_index,
              release_speed=tr.release_speed, release_time=tr.release_time, peak_torque=tr.peak_torque)
    return jnp.sum(weighted), aux


def make_args(arm, motion: Motion, ball, settings: ObjectiveSettings = ObjectiveSettings(), weights=None) -> ObjectiveArgs:
    """ObjectiveArgs for an initial motion; weights by :func:`normalise_weights` if None.

    Also computes what y never moves: the trunk's motion (theta0..4) and the
    initial arm joints with their derivatives, and the B-splines' derivatives.
    One compiled program (:func:`_precompute`, jitted: run op by op it took
    ~13 s on first use and 0.8 s after), inlined when called under a trace.
    """
    args = _precompute(arm, motion, ball, settings, weights is None)
    return args if weights is None else dataclasses.replace(args, weights=jnp.asarray(weights))


@functools.partial(jax.jit, static_argnames=("settings", "with_weights"))
def _precompute(arm, motion: Motion, ball, settings: ObjectiveSettings, with_weights: bool) -> ObjectiveArgs:
    """The body of :func:`make_args` (weights by the paper's rule when ``with_weights``, else ones)."""
    trunk, _, arm0 = _trunk_and_arm(arm, motion)
    basis = basis_t = None
    if settings.parameterization == "bspline":
        basis = jnp.asarray(bspline_basis(motion.t, settings.n_basis), dtype=motion.q.dtype)
        bd, bdd = derivatives(basis, motion.t[1] - motion.t[0])
        basis_t = jnp.concatenate([basis.T, bd.T, bdd.T], axis=1)
    weights = jnp.ones(N_TERMS, dtype=motion.q.dtype)
    if with_weights:
        vals = terms_of_arm(arm, trunk, motion.t, arm0, ball, settings).values
        weights = normalise_weights(vals, motion.t[-1] - motion.t[0], settings)
    return ObjectiveArgs(arm=arm, ball=ball, t=motion.t, q0=motion.q, basis=basis, weights=weights, trunk=trunk,
                         arm0=arm0, basis_t=basis_t, settings=settings)
