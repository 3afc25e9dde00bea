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

Penalties (smooth squared hinges, so the gradient is continuous):
- P_speed = max(0, v_thr - v_release)^2 [(m/s)^2], v_thr = 35 m/s;
- P_range = int sum_i (max(0, theta_i - hi_i)^2 + max(0, lo_i - theta_i)^2) dt
  [rad^2 s] with presets.JOINT_RANGES_DEG (AAOS; pitchers' layback allowed);
- P_torque = int sum_i max(0, |tau_i| - thr_i)^2 dt [N^2 m^2 s] with 50 N m for
  the elbow joints theta8, theta9 and 10 N m for the wrist joints theta10, theta11.

Torques: Newton-Euler with the ball held up to and including the release sample
(paper's rule, :mod:`jaxpitch.release`) and gone after it. The torque rate of
each phase is that phase's own derivative; the step at release (the ball leaving
the hand) is not a rate and is not penalised.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.dynamics import TrunkMotion, arm_newton_euler, trunk_motion
from jaxpitch.motion import Motion, derivatives
from jaxpitch.release import ball_path, release_from_path

ARM = slice(5, 12)
N_TERMS = 5
#: Per-joint torque thresholds of P_torque for theta5..theta11 [N m]; inf = no
#: threshold (shoulder). Elbow (theta8 flexion, theta9 pronation): 50 N m;
#: wrist (theta10, theta11): 10 N m (paper, section 3).
TORQUE_THRESHOLDS = (
    np.inf, np.inf, np.inf,
    presets.ELBOW_TORQUE_THRESHOLD, presets.ELBOW_TORQUE_THRESHOLD,
    presets.WRIST_TORQUE_THRESHOLD, presets.WRIST_TORQUE_THRESHOLD,
)
TERM_NAMES = ("torque", "torque_rate", "release_speed", "joint_range", "joint_torque")


@dataclasses.dataclass(frozen=True)
class ObjectiveSettings:
    """Static settings of the objective (hashable; no array leaves).

    parameterization: "bspline" or "samples"; n_basis: B-splines per joint (K);
    n_fixed_end: samples held at each end for "samples" (under the
    finite-difference scheme 3 hold q and qd, 4 also qdd; default 4).
    zero_penalty_scale: the unit violation a zero penalty is normalised by (see
    :func:`normalise_weights`): (release speed [m/s], joint range [deg], torque [N m]).
    """

    parameterization: str = "bspline"
    n_basis: int = 15
    n_fixed_end: int = 4
    zero_penalty_scale: tuple = (1.0, 1.0, 1.0)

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
    t = np.asarray(t, dtype=float)
    c = BSPLINE_CLEAR_SAMPLES - 1
    span = t[-1 - c] - t[c]
    h = span / (n_basis + 3)
    centres = t[c] + h * (np.arange(n_basis) + 2)
    u = np.abs((t[:, None] - centres[None, :]) / h)
    inner = (4.0 - 6.0 * u**2 + 3.0 * u**3) / 6.0
    outer = (2.0 - u) ** 3 / 6.0
    return np.where(u < 1.0, inner, np.where(u < 2.0, outer, 0.0))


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

    arm: object
    ball: object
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
        return 7 * s.n_basis
    n = n_samples if n_samples is not None else args_or_settings.t.shape[0]
    return 7 * (n - 2 * s.n_fixed_end)


def motion_from_y(y, args: ObjectiveArgs) -> Motion:
    """The motion that y describes: the initial motion with theta5..11 displaced."""
    s = args.settings
    if s.parameterization == "bspline":
        disp = args.basis @ jnp.reshape(y, (s.n_basis, 7))
    else:
        k = s.n_fixed_end
        inner = jnp.reshape(y, (args.t.shape[0] - 2 * k, 7))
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
        coef = jnp.reshape(y, (s.n_basis, 7))
        return args.arm0 + jnp.reshape(coef.T @ args.basis_t, args.arm0.shape)
    k = s.n_fixed_end
    inner = jnp.reshape(y, (args.t.shape[0] - 2 * k, 7))
    qa = args.arm0[:, 0] + jnp.pad(inner.T, ((0, 0), (k, k)))
    qda, qdda = derivatives(qa, args.t[1] - args.t[0], axis=-1)
    return jnp.stack([qa, qda, qdda], axis=1)


class Terms(NamedTuple):
    """The five unweighted terms of eq. (4) and what they were computed from."""

    values: jax.Array  # (5,): J0 [N^2 m^2 s], J1 [N^2 m^2 / s], J2 [(m/s)^2], J3 [rad^2 s], J4 [N^2 m^2 s]
    tau: jax.Array  # (N, 12) torques, held before and at release, free after (the release sample: its held share)
    release_index: jax.Array
    release_speed: jax.Array  # [m/s]
    peak_torque: jax.Array  # (7,) max |tau_i| for theta5..11 [N m]


def _trapezoid(f, dt):
    """Trapezoidal integral over the last axis of samples f (..., N) with step dt."""
    return dt * (jnp.sum(f, axis=-1) - 0.5 * (f[..., 0] + f[..., -1]))


def continuous_release(arm, motion: Motion, ball):
    """Release sample, the held share of that sample and the release speed, continuous in the motion.

    The paper's rule picks a sample (:func:`jaxpitch.release.release_index`);
    as the motion changes, the pick jumps to a neighbour and E would jump with
    it (the held/free torque switch and the release speed move by one sample),
    which no line search can cross. A parabola through the horizontal speed at
    the picked sample and its neighbours places the release at t* = t_i +
    delta dt (|delta| <= 1/2, the peak of the parabola); sample i then carries
    the ball for the fraction delta + 1/2 of its torque, and the release speed
    is the ball speed interpolated linearly at t*. When the pick moves from i
    to i + 1 (equal horizontal speeds there) both sides give t* = t_i + dt/2,
    the same torque shares and the same speed, so E is continuous (except
    where the pick is clipped at the edge of the downward-moving samples).

    Args: arm; motion; ball: the held ball.
    Returns: (index (), held fraction of that sample (), release speed [m/s] ()).
    """
    pos, vel = ball_path(arm, motion, ball)
    return _continuous_release_path(motion.t, pos.T, vel.T)


def _continuous_release_path(t, pos_t, vel_t):
    """:func:`continuous_release` from a ball path, time last: pos [m], vel [m/s] (3, N)."""
    rel = release_from_path(t, pos_t.T, vel_t.T)
    n = vel_t.shape[1]
    i = rel.index
    lo, hi = jnp.maximum(i - 1, 0), jnp.minimum(i + 1, n - 1)
    horiz = jnp.sqrt(vel_t[0] ** 2 + vel_t[1] ** 2 + 1e-30)
    speed = jnp.sqrt(jnp.sum(vel_t**2, axis=0) + 1e-30)
    sm, s0, sp = horiz[lo], horiz[i], horiz[hi]
    curv = sm - 2.0 * s0 + sp
    safe = jnp.where(curv < -1e-12, curv, -1.0)
    delta = jnp.where(curv < -1e-12, jnp.clip(0.5 * (sm - sp) / safe, -0.5, 0.5), 0.0)
    # speed at t*: linear between sample i and the neighbour on t*'s side, so both
    # picks give 0.5 (v_i + v_i+1) where the pick changes (exactly continuous)
    v_star = (1.0 - jnp.abs(delta)) * speed[i] + jnp.abs(delta) * jnp.where(delta >= 0, speed[hi], speed[lo])
    return i, delta + 0.5, v_star


def terms(arm, ball, motion: Motion) -> Terms:
    """The five terms of eq. (4) for one motion and one ball (unweighted)."""
    return terms_of_arm(arm, ball, *_trunk_and_arm(arm, motion))


def _trunk_and_arm(arm, motion: Motion):
    """What the arm pass needs from a motion: (trunk motion, t, theta5..11 with derivatives (7, 3, N))."""
    qd, qdd = derivatives(motion.q, motion.t[1] - motion.t[0])
    trunk = trunk_motion(arm, motion.q.T, qd.T, qdd.T)
    return trunk, motion.t, jnp.stack([motion.q.T[ARM], qd.T[ARM], qdd.T[ARM]], axis=1)


def terms_of_arm(arm, ball, trunk: TrunkMotion, t, qa) -> Terms:
    """The five terms of eq. (4) from the trunk motion and the arm joints (unweighted).

    Args: arm; ball; trunk: :func:`jaxpitch.dynamics.trunk_motion`; t: grid [s]
    (N,); qa: theta5..11, their velocities and accelerations, time last (7, 3, N)
    (:func:`arm_motion`). The objective's hot path: one Newton-Euler pass over
    the arm gives both torque series and the ball's path.
    """
    dt = t[1] - t[0]
    out = arm_newton_euler(arm, trunk, qa[:, 0], qa[:, 1], qa[:, 2], ball)
    idx, frac, v_rel = _continuous_release_path(t, out.ball_position, out.ball_velocity)
    n = jnp.arange(t.shape[0])
    w = jnp.where(n < idx, 1.0, jnp.where(n == idx, frac, 0.0))  # share of the held ball (N,)
    t_arm = out.tau_free[ARM] + w * out.tau_ball[ARM]
    r_arm = derivatives(out.tau_free[ARM], dt, axis=-1)[0] + w * derivatives(out.tau_ball[ARM], dt, axis=-1)[0]

    j0 = _trapezoid(jnp.sum(t_arm**2, axis=0), dt)
    j1 = _trapezoid(jnp.sum(r_arm**2, axis=0), dt)
    j2 = jnp.maximum(presets.RELEASE_SPEED_THRESHOLD - v_rel, 0.0) ** 2
    lo, hi = np.deg2rad(np.asarray(presets.JOINT_RANGES_DEG)).T
    th = qa[:, 0]
    j3 = _trapezoid(jnp.sum(jnp.maximum(th - hi[:, None], 0.0) ** 2 + jnp.maximum(lo[:, None] - th, 0.0) ** 2, axis=0), dt)
    thr = np.asarray(TORQUE_THRESHOLDS)
    limited = np.isfinite(thr)
    over = jnp.maximum(jnp.abs(t_arm[limited]) - thr[limited][:, None], 0.0)
    j4 = _trapezoid(jnp.sum(over**2, axis=0), dt)
    tau = (out.tau_free + w * out.tau_ball).T
    return Terms(
        values=jnp.stack([j0, j1, j2, j3, j4]), tau=tau, release_index=idx, release_speed=v_rel,
        peak_torque=jnp.max(jnp.abs(t_arm), axis=1),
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
    release_index: jax.Array
    release_speed: jax.Array  # [m/s]
    peak_torque: jax.Array  # (7,) [N m]


def objective(y, args: ObjectiveArgs):
    """E(y) of eq. (4) and the per-term report: ``(E, Aux)``.

    Args:
      y: parameters (see :func:`n_params`), float64.
      args: :class:`ObjectiveArgs`.
    """
    tr = terms_of_arm(args.arm, args.ball, args.trunk, args.t, arm_motion(y, args))
    weighted = args.weights * tr.values
    aux = Aux(terms=tr.values, weighted=weighted, release_index=tr.release_index,
              release_speed=tr.release_speed, peak_torque=tr.peak_torque)
    return jnp.sum(weighted), aux


def make_args(arm, ball, motion: Motion, settings: ObjectiveSettings = ObjectiveSettings(), weights=None) -> ObjectiveArgs:
    """ObjectiveArgs for an initial motion; weights by :func:`normalise_weights` if None.

    Also computes what y never moves: the trunk's motion (theta0..4) and the
    initial arm joints with their derivatives, and the B-splines' derivatives.
    """
    trunk, _, arm0 = _trunk_and_arm(arm, motion)
    basis = basis_t = None
    if settings.parameterization == "bspline":
        basis = jnp.asarray(bspline_basis(np.asarray(motion.t), settings.n_basis), dtype=motion.q.dtype)
        bd, bdd = derivatives(basis, motion.t[1] - motion.t[0])
        basis_t = jnp.concatenate([basis.T, bd.T, bdd.T], axis=1)
    args = ObjectiveArgs(arm=arm, ball=ball, t=motion.t, q0=motion.q, basis=basis,
                         weights=jnp.ones(N_TERMS, dtype=motion.q.dtype), trunk=trunk, arm0=arm0,
                         basis_t=basis_t, settings=settings)
    if weights is None:
        vals = terms_of_arm(arm, ball, trunk, motion.t, arm0).values
        weights = normalise_weights(vals, motion.t[-1] - motion.t[0], settings)
    return dataclasses.replace(args, weights=jnp.asarray(weights))
