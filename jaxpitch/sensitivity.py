"""Sensitivities of an optimum to the ball and the arm, by implicit differentiation.

At an optimum y* of the inner problem (eq. 4 under fixed weights W0..W4) the
gradient vanishes, ``grad_y E(y*, p) = 0``, with p the physical parameters
(:data:`PARAMETER_NAMES`: ball mass, radius, drag coefficient; humerus, forearm
and hand masses; upper-arm, forearm and hand lengths). Where the Hessian
H = d^2E/dy^2 is positive definite, the implicit function theorem (e.g.
Nocedal & Wright 2006, section A.2; Blondel et al. 2022, "Efficient and modular
implicit differentiation", eq. 2) gives the optimum as a C1 function y*(p) with

    dy*/dp = -H^{-1} d(grad_y E)/dp,

and an output g(y, p) of the optimum (:data:`OUTPUT_NAMES`) changes as

    dg/dp = dg/dp|_y + dg/dy dy*/dp.

For E* itself the second term vanishes (dE/dy = 0: the envelope theorem).

What is held fixed. The weights W0..W4 of the last inner loop (the outer
loop's renewal of the weights is not differentiated: these are sensitivities of
the inner problem, the minimiser of eq. (4) under the converged weights); the
time grid; the trunk and pelvis joints theta0..theta4 (the optimiser never
moves them; their effect on the arm's torques, through the trunk's motion,
is recomputed for every p by :func:`jaxpitch.objective.make_args`); and the
B-spline subspace. The outer loop's renewal of the initial motion does not
enter: each outer iteration restarts at the previous optimum, but the motions
it can reach, initial motion + span of the B-splines, are the same set, so
the inner optimum does not depend on where in that set it starts.

The parameters enter through pure functions of p, so they are differentiable
(:func:`ball_with`, :func:`arm_with`):

- the ball is scaled geometrically from the given one: radius r -> all
  half-lengths by r / r0, volume by (r / r0)^3, inertia by (m / m0) (r / r0)^2
  (exact for a uniform sphere, I = 2/5 m r^2, and for any uniform solid scaled
  alike), the drag k = 0.5 rho Cd pi r^2 v_ref
  (:func:`jaxpitch.balls.linear_drag_coefficient`). The drag coefficient
  enters only the flight, which eq. (4) does not contain: its columns are 0;
- a segment mass scales that segment's inertia tensor in proportion (the same
  geometry, another density); a segment length is :func:`jaxpitch.model.scale_arm`
  (D-H length, centre of mass, grip point and hand end move with it, inertia
  tensors stay).

Outputs (:data:`OUTPUT_NAMES`), each the C1 quantity the code uses:

- ``release_margin``: ball speed minus hand-end speed at the continuous
  release t* (:func:`jaxpitch.release.smooth_release`): both velocities are
  the release's C2 spline quasi-interpolants at t*. This is not Table 3's
  ``release_margin`` (at the release *sample*, piecewise constant in the
  motion); near release the margin moves by 1-3 m/s per sample, so the two
  differ by up to that;
- ``release_speed``, ``release_time``: |V(t*)| and t* of the objective;
- ``objective``: E* under the fixed weights;
- ``peak_torque_theta5..11``: max over the samples of |tau_i| with the
  ball held up to t* (``objective.Terms.tau``, the definition of
  ``peak_torque``); differentiable where one sample holds the maximum, not at
  a tie between two samples or where the peak sits at the release sample
  (the held/free switch there is a step), where its derivative is one-sided.

The Hessian is exact: one ``jax.linearize`` of (grad_y E, g) at (y, p), applied
to the n_y + 9 unit directions (forward over reverse; n_y = 7 n_basis), gives H,
the mixed derivatives d(grad_y E)/dp and dg/d(y, p) in one program; H^{-1} is
applied through its symmetric eigendecomposition. It is checked: a point that
is not stationary, a Hessian that is not positive definite or is worse
conditioned than ``max_condition``, or a non-finite value is a status
(:class:`SensitivityStatus`) with NaN derivatives, never a silent number.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpitch import presets
from jaxpitch.balls import Ball, linear_drag_coefficient
from jaxpitch.kinematics import forward_kinematics
from jaxpitch.model import ARM, ArmModel, scale_arm
from jaxpitch.motion import Motion, derivatives
from jaxpitch.objective import (
    ARM_COORDINATES, ObjectiveSettings, arm_motion, make_args, motion_from_y, n_params, terms_of_arm,
)
from jaxpitch.optimize import REL_GRAD_TOL, check_inputs
from jaxpitch.release import spline_at

__all__ = [
    "MAX_CONDITION", "OUTPUT_NAMES", "OUTPUT_UNITS", "PARAMETER_NAMES", "PARAMETER_UNITS", "STATIONARY_SLACK",
    "SensitivityStatus", "Sensitivities", "arm_with", "ball_with", "outputs", "parameters_of", "sensitivities",
    "status_name",
]

#: The parameters p, in the order of the Jacobian's columns, and their units.
PARAMETER_NAMES = ("ball_mass", "ball_radius", "ball_drag_coefficient", "humerus_mass", "forearm_mass", "hand_mass",
                   "upper_arm_length", "forearm_length", "hand_length")
PARAMETER_UNITS = ("kg", "m", "-", "kg", "kg", "kg", "m", "m", "m")
#: The outputs g, in the order of the Jacobian's rows, and their units.
OUTPUT_NAMES = ("release_margin", "release_speed", "release_time", "objective") + tuple(
    f"peak_torque_{c}" for c in ARM_COORDINATES)
OUTPUT_UNITS = ("m/s", "m/s", "s", "N^2 m^2 s") + ("N m",) * len(ARM_COORDINATES)

#: The point must be stationary to the optimiser's own tolerance (optimize.REL_GRAD_TOL), with this factor
#: for the rounding of the gradient recomputed at the returned motion (a converged ball sits just below 1e-6).
STATIONARY_SLACK = 1.01
#: Largest accepted condition number lambda_max / lambda_min of H. The solve loses about log10(cond)
#: digits of float64's 16: at 1e10 the derivatives keep ~6 digits, more than any use here needs.
MAX_CONDITION = 1e10


class SensitivityStatus(enum.IntEnum):
    """Whether the derivatives of :class:`Sensitivities` are valid.

    OK: stationary, H positive definite and conditioned better than ``max_condition``;
    NOT_STATIONARY: ||grad E||_inf / |E| above the tolerance (the implicit function
    theorem needs grad E = 0); NOT_POSITIVE_DEFINITE: H has an eigenvalue <= 0 (a
    saddle or a flat direction: y*(p) need not exist or be unique); ILL_CONDITIONED:
    lambda_max / lambda_min above ``max_condition``; NONFINITE: a NaN or inf anywhere.
    """

    OK = 0
    NOT_STATIONARY = 1
    NOT_POSITIVE_DEFINITE = 2
    ILL_CONDITIONED = 3
    NONFINITE = 4


def status_name(code) -> str:
    """The name of a status code (``"ok"``, ``"not_stationary"``, ...)."""
    try:
        return SensitivityStatus(int(code)).name.lower()
    except ValueError:
        return f"unknown({int(code)})"


class Sensitivities(NamedTuple):
    """Derivatives of an optimum's outputs by its physical parameters (:func:`sensitivities`).

    jacobian: total dg/dp at the optimum y*(p) (n_out, n_par) [unit of g / unit of p],
    NaN unless status is OK; partial: dg/dp at fixed y (n_out, n_par), the part
    that does not move the motion; values: g at the optimum (n_out,); parameters:
    p there (n_par,); dy_dp: dy*/dp (n_y, n_par) [rad / unit of p], NaN unless OK;
    newton_step: -H^{-1} grad_y E (n_y,) [rad] (the Newton step, N&W 2006 eq. 2.15):
    to first order the distance from y to the exact stationary point, so it sizes the
    error of taking the derivatives at y; y + newton_step is a Newton iteration
    (NaN unless H is positive definite); rel_grad: ||grad E||_inf / |E| [1/rad] ();
    hessian_min_eig, hessian_max_eig: extreme eigenvalues of H [N^2 m^2 s / rad^2] ();
    hessian_condition: lambda_max / lambda_min (inf when lambda_min <= 0) (); status: a
    :class:`SensitivityStatus` (). Names and units: the class attributes
    ``output_names``, ``output_units``, ``parameter_names``, ``parameter_units``.
    """

    jacobian: jax.Array
    partial: jax.Array
    values: jax.Array
    parameters: jax.Array
    dy_dp: jax.Array
    newton_step: jax.Array
    rel_grad: jax.Array
    hessian_min_eig: jax.Array
    hessian_max_eig: jax.Array
    hessian_condition: jax.Array
    status: jax.Array

    output_names = OUTPUT_NAMES
    output_units = OUTPUT_UNITS
    parameter_names = PARAMETER_NAMES
    parameter_units = PARAMETER_UNITS


def parameters_of(arm: ArmModel, ball: Ball) -> jax.Array:
    """The parameter vector p (9,) of an arm and a ball, in :data:`PARAMETER_NAMES`' order and units.

    Lengths: upper arm = D-H d of joint 7, forearm = -d of joint 9, hand = |hand centre of mass| /
    presets.HAND_COM_FRACTION (the inverse of :func:`jaxpitch.model.scale_arm`'s definitions).
    """
    hand = jnp.linalg.norm(arm.coms[2]) / presets.HAND_COM_FRACTION
    return jnp.stack([jnp.asarray(ball.mass), jnp.asarray(ball.radius), jnp.asarray(ball.drag_coefficient),
                      *arm.masses, arm.dh[2, 2], -arm.dh[4, 2], hand])


def ball_with(ball: Ball, mass, radius, drag_coefficient) -> Ball:
    """``ball`` with a new mass [kg], grip radius [m] and drag coefficient [-], scaled geometrically (pure).

    Every length scales by s = radius / ball.radius (half-lengths; volume by s^3), the inertia by
    (mass / ball.mass) s^2 (a uniform solid scaled alike: for a sphere I = 2/5 m r^2 exactly, the
    value of :func:`jaxpitch.balls.make_ball`), the density by (mass / ball.mass) / s^3, the linear
    drag is :func:`jaxpitch.balls.linear_drag_coefficient` of the new Cd and radius. Labels kept.
    """
    s = radius / ball.radius
    k = mass / ball.mass
    return Ball(mass=mass, half_lengths=ball.half_lengths * s, radius=radius, volume=ball.volume * s**3,
                density=ball.density * k / s**3, inertia=ball.inertia * (k * s**2),
                drag_coefficient=drag_coefficient, linear_drag=linear_drag_coefficient(drag_coefficient, radius),
                name=ball.name, shape=ball.shape)


def arm_with(arm: ArmModel, masses, upper_arm, forearm, hand) -> ArmModel:
    """``arm`` with segment masses [kg] (3,) and lengths [m] (pure).

    A segment's inertia tensor scales with its mass (same geometry, another density); the lengths
    are :func:`jaxpitch.model.scale_arm` (which keeps the inertia tensors).
    """
    inertias = arm.inertias * (masses / arm.masses)[:, None, None]
    arm = dataclasses.replace(arm, masses=masses, inertias=inertias)
    return scale_arm(arm, upper_arm=upper_arm, forearm=forearm, hand=hand)


def _model(p, arm: ArmModel, ball: Ball):
    """(arm, ball) at parameters p (9,)."""
    return arm_with(arm, p[3:6], p[6], p[7], p[8]), ball_with(ball, p[0], p[1], p[2])


def _energy_and_outputs(y, p, arm, ball, args):
    """(E, g) at displacement y of the B-spline parameters and parameters p: g as :data:`OUTPUT_NAMES` (n_out,).

    ``args``: :func:`jaxpitch.objective.make_args` of the base motion with the weights; its
    precomputed trunk motion (frame 4, from theta0..4 and the trunk offset) and arm joints do not
    depend on p, so only its arm and ball are replaced.
    """
    arm_p, ball_p = _model(p, arm, ball)
    args = dataclasses.replace(args, arm=arm_p, ball=ball_p)
    tr = terms_of_arm(arm_p, args.trunk, args.t, arm_motion(y, args), ball_p, args.settings)
    e = jnp.sum(args.weights * tr.values)
    # hand-end velocity by forward-mode differentiation of the forward kinematics (as point_kinematics)
    q = motion_from_y(y, args).q
    qd, _ = derivatives(q, args.t[1] - args.t[0])
    _, v_hand = jax.jvp(lambda qq: forward_kinematics(arm_p, qq).hand_end, (q,), (qd,))
    vh = spline_at(args.t, v_hand.T, tr.release_time)  # at t*, on smooth_release's spline
    margin = tr.release_speed - jnp.sqrt(jnp.sum(vh**2) + 1e-30)
    peak = jnp.max(jnp.abs(tr.tau[:, ARM]), axis=0)  # objective.Terms.peak_torque without its stop_gradient
    g = jnp.concatenate([jnp.stack([margin, tr.release_speed, tr.release_time, e]), peak])
    return e, g


def outputs(arm, motion: Motion, ball, weights, settings: ObjectiveSettings = ObjectiveSettings(), y=None):
    """The outputs g (:data:`OUTPUT_NAMES`, :data:`OUTPUT_UNITS`) of the motion ``motion`` displaced by y (n_out,).

    Args: arm; motion: base motion (N samples); ball; weights: W0..W4 (5,); settings; y: B-spline
    displacement (7 n_basis,) [rad] (zeros if None). The numbers :func:`sensitivities` differentiates.
    """
    arm, motion, ball = check_inputs(arm, motion, ball, "outputs")
    n = n_params(settings, motion.t.shape[0])
    y = jnp.zeros(n, motion.q.dtype) if y is None else jnp.asarray(y, motion.q.dtype)
    args = make_args(arm, motion, ball, settings, weights=jnp.asarray(weights, motion.q.dtype))
    return _energy_and_outputs(y, parameters_of(arm, ball).astype(y.dtype), arm, ball, args)[1]


def sensitivities(arm, motion: Motion, ball, weights, settings: ObjectiveSettings = ObjectiveSettings(), y=None, *,
                  rel_grad_tol: float = STATIONARY_SLACK * REL_GRAD_TOL,
                  max_condition: float = MAX_CONDITION) -> Sensitivities:
    """d(outputs)/d(parameters) at an optimum of eq. (4), by the implicit function theorem (module docstring).

    Args:
      arm: the model (one :class:`~jaxpitch.model.ArmModel`).
      motion: the optimum's motion, e.g. ``Motion(t, result.q)`` of :func:`jaxpitch.optimize.optimize`
        (then y = 0), or the base motion that ``y`` displaces (N samples).
      ball: one :class:`~jaxpitch.balls.Ball` or a Table 2 name; vmap over a stacked batch.
      weights: W0..W4 (5,) held fixed (``result.weights``: the last inner loop's).
      settings: the objective's settings (the optimisation's, for the same B-spline subspace).
      y: B-spline displacement of the optimum from ``motion`` (7 n_basis,) [rad]; zeros if None.
      rel_grad_tol: the largest ||grad E||_inf / |E| [1/rad] accepted as stationary.
      max_condition: the largest accepted condition number of H [-].
    Returns:
      :class:`Sensitivities`; failures are its ``status``, never exceptions. Jit- and vmap-able.
    Cost: one linearisation of (grad_y E, g) at (y, p), applied to the n_y + 9 unit directions
    (forward over reverse: the exact Hessian H, the mixed derivatives d(grad_y E)/dp and dg/d(y, p)
    in one program), and a symmetric eigendecomposition of H.
    """
    arm, motion, ball = check_inputs(arm, motion, ball, "sensitivities")
    dtype = motion.q.dtype
    n = n_params(settings, motion.t.shape[0])
    y = jnp.zeros(n, dtype) if y is None else jnp.asarray(y, dtype)
    p = parameters_of(arm, ball).astype(dtype)
    args = make_args(arm, motion, ball, settings, weights=jnp.asarray(weights, dtype))
    n_p = p.shape[0]

    def grad_and_outputs(yy, pp):
        (e, g), grad = jax.value_and_grad(lambda a: _energy_and_outputs(a, pp, arm, ball, args), has_aux=True)(yy)
        return grad, g, e

    (grad, g, e), lin = jax.linearize(grad_and_outputs, y, p)
    eye = jnp.eye(n + n_p, dtype=dtype)
    d_grad, d_g, _ = jax.vmap(lin, out_axes=(1, 1, 0))(eye[:, :n], eye[:, n:])  # columns: the n + 9 directions
    h, cross = d_grad[:, :n], d_grad[:, n:]  # d2E/dy2 (n, n), d2E/dy dp (n, 9)
    g_y, g_p = d_g[:, :n], d_g[:, n:]  # (n_out, n), (n_out, 9)

    h = 0.5 * (h + h.T)
    lam, vec = jnp.linalg.eigh(h)
    lam_min, lam_max = lam[0], lam[-1]
    pd = lam_min > 0
    cond = jnp.where(pd, lam_max / jnp.where(pd, lam_min, 1.0), jnp.inf)
    inv_lam = jnp.where(lam > 0, 1.0 / jnp.where(lam > 0, lam, 1.0), 0.0)
    solve = lambda b: -(vec * inv_lam) @ (vec.T @ b)  # noqa: E731  -H^{-1} b by the eigendecomposition
    dy = solve(cross)
    jac = g_p + g_y @ dy
    rel_grad = jnp.max(jnp.abs(grad)) / jnp.maximum(jnp.abs(e), 1e-300)

    finite = (jnp.isfinite(e) & jnp.all(jnp.isfinite(grad)) & jnp.all(jnp.isfinite(d_grad))
              & jnp.all(jnp.isfinite(d_g)) & jnp.all(jnp.isfinite(g)))
    status = jnp.where(~finite, SensitivityStatus.NONFINITE,
                       jnp.where(~(rel_grad <= rel_grad_tol), SensitivityStatus.NOT_STATIONARY,
                                 jnp.where(~pd, SensitivityStatus.NOT_POSITIVE_DEFINITE,
                                           jnp.where(~(cond <= max_condition), SensitivityStatus.ILL_CONDITIONED,
                                                     SensitivityStatus.OK)))).astype(jnp.int32)
    ok = status == SensitivityStatus.OK
    nan = jnp.asarray(jnp.nan, dtype)
    return Sensitivities(jacobian=jnp.where(ok, jac, nan), partial=g_p, values=g, parameters=p,
                         dy_dp=jnp.where(ok, dy, nan), newton_step=jnp.where(pd, solve(grad), nan),
                         rel_grad=rel_grad, hessian_min_eig=lam_min, hessian_max_eig=lam_max,
                         hessian_condition=cond, status=status)
