"""Ball flight after release: Newton's equation with linear air friction, closed form.

The paper ("Mathematical Model" section) computes "the trajectory and the
velocity of the ball after releasing ... by Newton equation with considering
the frictional force from air in proportion to the velocity":

    m a = m g - k v,        k = ball.linear_drag [kg/s] (see jaxpitch.balls)

With tau = m / k and v_inf = g tau this has the closed-form solution

    v(t) = v_inf + (v0 - v_inf) exp(-t / tau)
    p(t) = p0 + v_inf t + tau (v0 - v_inf) (1 - exp(-t / tau)).

We evaluate it in a form that stays finite, with finite gradients, in the
vacuum limit k -> 0 (tau -> inf). With lam = k / m and x = lam t,

    v(t) = v0 exp(-x) + g t phi1(x)
    p(t) = p0 + v0 t phi1(x) + g t^2 phi2(x)
    phi1(x) = (1 - exp(-x)) / x = -expm1(-x) / x          -> 1
    phi2(x) = (x - 1 + exp(-x)) / x^2 = (x + expm1(-x)) / x^2  -> 1/2

For |x| < 0.1, phi2 is taken from its Taylor series sum_j (-x)^j / (j+2)!
(9 terms, truncation < 1e-16) and phi1 = 1 - x phi2; elsewhere from the expm1
forms (with a safe denominator inside jnp.where, so the unselected branch
never produces NaN values or gradients). At x = 0 this
is exactly the parabola p0 + v0 t + g t^2 / 2.

Target and flight time
----------------------
World x points towards the target. ``p0[0]`` is where the ball leaves the
hand, and ``target_distance`` is measured FROM p0's x: the flight ends when
x(t) = p0[0] + target_distance. When gravity has no horizontal part (the
default, ``presets.GRAVITY``) that equation has a closed form,
x(t) = v0x (1 - exp(-lam t)) / lam = d, so

    T = -log1p(-u) / lam = (d / v0x) psi(u),   u = lam d / v0x < 1,
    psi(u) = -log1p(-u) / u  (-> 1 as u -> 0, the vacuum limit; log1p keeps it exact there).

Otherwise (g_x != 0, or u >= 1: a ball that stops short) it is solved by
Newton iterations in a ``lax.fori_loop`` started from the drag-free guess
target_distance / v0x; x(t) is increasing and concave for v0x > 0 and g_x = 0,
so the iterates approach the root monotonically from below. Either way the
derivative is attached by the implicit function theorem (one Newton step with
the time held fixed), so gradients flow through neither the loop nor the branch.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.balls import Ball

__all__ = ["FlightResult", "ball_flight", "flight_state", "N_NEWTON_ITERATIONS"]

#: Newton iterations for the flight time (quadratic convergence from a guess
#: within ~10 %: 6 reach machine precision; 12 leaves a margin for heavy drag).
N_NEWTON_ITERATIONS = 12

#: |x| below which phi1, phi2 use their Taylor series.
_SERIES_THRESHOLD = 0.1
#: Number of Taylor terms of phi2: truncation 0.1^9 / 11! ~ 3e-17.
_SERIES_TERMS = 9


class FlightResult(NamedTuple):
    """Ball flight from release to the target plane x = p0[0] + target_distance.

    Attributes:
        t: (n_points,) [s], uniform times from 0 to flight_time.
        p: (n_points, 3) [m], positions at t.
        v: (n_points, 3) [m/s], velocities at t.
        flight_time: () [s].
        arrival_speed: () [m/s], |v(flight_time)|.
        arrival_point: (3,) [m], p(flight_time).
    """

    t: jax.Array
    p: jax.Array
    v: jax.Array
    flight_time: jax.Array
    arrival_speed: jax.Array
    arrival_point: jax.Array


def _phi(x):
    """phi1(x) = (1 - e^-x)/x and phi2(x) = (x - 1 + e^-x)/x^2, NaN-free at x = 0.

    For |x| < _SERIES_THRESHOLD: phi2 from its Taylor series (Horner) and
    phi1 = 1 - x phi2 (exact identity, no cancellation for small x); elsewhere
    the expm1 forms with a safe denominator in the unselected branch.
    """
    x = jnp.asarray(x)
    small = jnp.abs(x) < _SERIES_THRESHOLD
    xs = jnp.where(small, 1.0, x)
    em = jnp.expm1(-xs)
    y = -x
    phi2_series = jnp.zeros_like(x)
    for j in reversed(range(_SERIES_TERMS)):
        phi2_series = phi2_series * y + 1.0 / math.factorial(j + 2)
    phi1 = jnp.where(small, 1.0 - x * phi2_series, -em / xs)
    phi2 = jnp.where(small, phi2_series, (xs + em) / xs**2)
    return phi1, phi2


def _state(lam, p0, v0, g, t):
    """Closed-form position and velocity at times t (any shape) -> (t.shape + (3,)) each."""
    p0, v0, g = (jnp.asarray(a) for a in (p0, v0, g))
    t = jnp.asarray(t)[..., None]
    x = lam * t
    phi1, phi2 = _phi(x)
    p = p0 + v0 * t * phi1 + g * t**2 * phi2
    v = v0 * jnp.exp(-x) + g * t * phi1
    return p, v


def _flight_time(lam, p0, v0, g, distance):
    """Time at which x(t) - p0x = distance: closed form when g_x = 0, else Newton; implicit gradient."""

    def x_and_vx(lam_, v0_, g_, t):
        t = jnp.asarray(t)
        phi1, phi2 = _phi(lam_ * t)
        x = v0_[0] * t * phi1 + g_[0] * t**2 * phi2
        vx = v0_[0] * jnp.exp(-lam_ * t) + g_[0] * t * phi1
        return x, vx

    lam_c, v0_c, g_c, d_c = (jax.lax.stop_gradient(a) for a in (lam, v0, g, distance))
    tiny = jnp.finfo(jnp.result_type(v0_c)).tiny

    def body(_, t):
        x, vx = x_and_vx(lam_c, v0_c, g_c, t)
        return jnp.maximum(t - (x - d_c) / jnp.maximum(vx, tiny), 0.0)

    def newton(_):
        return jax.lax.fori_loop(0, N_NEWTON_ITERATIONS, body, d_c / v0_c[0])

    u = lam_c * d_c / jnp.maximum(v0_c[0], tiny)

    def closed(_):  # g_x = 0: x(t) = v0x (1 - e^{-lam t}) / lam (module docstring)
        us = jnp.where(u > 0, u, 0.5)  # log1p keeps full relative accuracy down to the smallest u > 0
        psi = jnp.where(u > 0, -jnp.log1p(-us) / us, 1.0)
        return d_c / v0_c[0] * psi

    t_star = jax.lax.cond((g_c[0] == 0) & (u < 1) & (v0_c[0] > 0), closed, newton, None)
    t_star = jax.lax.stop_gradient(t_star)
    # Implicit function theorem: dT = -(dx - dd) / vx at the root.
    x, vx = x_and_vx(lam, v0, g, t_star)
    return t_star - (x - distance) / jax.lax.stop_gradient(vx)


def _flight_core(mass, linear_drag, p0, v0, target_distance, gravity, n_points):
    """Pure flight computation on arrays (see ball_flight)."""
    lam = linear_drag / mass
    p0, v0, g = (jnp.asarray(a) for a in (p0, v0, gravity))
    flight_time = _flight_time(lam, p0, v0, g, target_distance)
    t = flight_time * jnp.linspace(0.0, 1.0, n_points)
    p, v = _state(lam, p0, v0, g, t)
    p_end, v_end = p[-1], v[-1]  # t[-1] == flight_time (linspace endpoint)
    return FlightResult(
        t=t,
        p=p,
        v=v,
        flight_time=flight_time,
        arrival_speed=jnp.sqrt(jnp.sum(v_end**2)),
        arrival_point=p_end,
    )


_flight_jit = jax.jit(_flight_core, static_argnames=("n_points",))
_state_jit = jax.jit(_state)


def _concrete(x):
    """x as a numpy array, or None when it is a tracer (under jit / vmap / grad)."""
    try:
        return np.asarray(x)
    except (jax.errors.TracerArrayConversionError, jax.errors.ConcretizationTypeError):
        return None


def _check_vector(name: str, x, unit: str) -> None:
    """ValueError naming the argument unless x has shape (3,) and (if concrete) is finite."""
    shape = np.shape(x)
    if shape != (3,):
        raise ValueError(f"{name}: expected shape (3,) [{unit}], got shape {shape}")
    c = _concrete(x)
    if c is not None and not np.all(np.isfinite(c)):
        raise ValueError(f"{name}: expected finite values [{unit}], got {c.tolist()}")


def flight_state(ball: Ball, p0, v0, t, *, gravity=presets.GRAVITY):
    """Closed-form position and velocity of the ball at times t.

    Args:
        ball: an unbatched Ball (uses mass [kg] and linear_drag k [kg/s]).
        p0: (3,) release position [m].
        v0: (3,) release velocity [m/s].
        t: times [s], any shape T.
        gravity: (3,) [m/s^2], default ``presets.GRAVITY``.

    Returns:
        (p, v): positions [m] and velocities [m/s], each of shape T + (3,).
        Formula: module docstring (closed form of m a = m g - k v).
    """
    lam = ball.linear_drag / ball.mass
    return _state_jit(lam, p0, v0, gravity, t)


def ball_flight(
    ball: Ball,
    p0,
    v0,
    *,
    target_distance=presets.PITCH_DISTANCE,
    n_points: int = 200,
    gravity=presets.GRAVITY,
) -> FlightResult:
    """Flight of a released ball to the target plane, with linear air friction.

    Solves m a = m g - k v in closed form (module docstring; the paper's
    "Mathematical Model": air friction proportional to velocity) until
    x(t) = p0[0] + target_distance. Pure, jit-able, vmap-able (over stacked
    balls and initial conditions) and differentiable; values are checked when
    they are concrete (not under a JAX transformation).

    Args:
        ball: an unbatched Ball (mass [kg], linear_drag k [kg/s]; k = 0 is the
            vacuum limit). vmap over a batch from ``balls.stack_balls``.
        p0: (3,) release position [m], world frame (x towards the target, z up).
        v0: (3,) release velocity [m/s]; v0[0] > 0.
        target_distance: distance [m] along +x from p0[0] to the target plane,
            default ``presets.PITCH_DISTANCE`` (18.44 m).
        n_points: number of samples of the returned trajectory (int >= 2).
        gravity: (3,) gravitational acceleration [m/s^2], default
            ``presets.GRAVITY``.

    Returns:
        FlightResult.

    Raises:
        ValueError: naming the argument, for wrong shapes, non-finite values,
        v0[0] <= 0, a non-positive mass or target distance, negative drag, or
        a target that the ball never reaches.
    """
    if not isinstance(ball, Ball):
        raise ValueError(f"ball: expected a Ball, got {type(ball).__name__}")
    if np.shape(ball.mass) != () or np.shape(ball.linear_drag) != ():
        raise ValueError(
            f"ball: expected a single Ball (scalar mass), got mass of shape {np.shape(ball.mass)}; "
            "use jax.vmap over a batch from stack_balls"
        )
    if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 2:
        raise ValueError(f"n_points: expected an int >= 2, got {n_points!r}")
    _check_vector("p0", p0, "m")
    _check_vector("v0", v0, "m/s")
    _check_vector("gravity", gravity, "m/s^2")
    if np.shape(target_distance) != ():
        raise ValueError(f"target_distance: expected a scalar [m], got shape {np.shape(target_distance)}")

    m, k, d, v0c, gc = (_concrete(a) for a in (ball.mass, ball.linear_drag, target_distance, v0, gravity))
    if m is not None and not (np.isfinite(m) and m > 0):
        raise ValueError(f"ball.mass: expected a positive finite number in kg, got {m}")
    if k is not None and not (np.isfinite(k) and k >= 0):
        raise ValueError(f"ball.linear_drag: expected a non-negative finite number in kg/s, got {k}")
    if d is not None and not (np.isfinite(d) and d > 0):
        raise ValueError(f"target_distance: expected a positive finite number in m, got {d}")
    if v0c is not None and not v0c[0] > 0:
        raise ValueError(f"v0: expected v0[0] > 0 m/s (towards the target), got v0 = {v0c.tolist()}")
    concrete = all(c is not None for c in (m, k, d, v0c, gc))
    if concrete and gc[0] == 0 and k > 0 and v0c[0] * m / k <= d:
        raise ValueError(
            f"target_distance: the ball never reaches {float(d)} m; with linear drag its x-range is "
            f"v0x m / k = {float(v0c[0] * m / k)} m"
        )

    result = _flight_jit(ball.mass, ball.linear_drag, p0, v0, target_distance, gravity, int(n_points))

    if concrete:
        p0c = np.asarray(p0, dtype=np.float64)
        reached = np.asarray(result.arrival_point)[0] - p0c[0]
        if not (np.isfinite(reached) and abs(reached - d) <= 1e-6 * max(1.0, float(d))):
            raise ValueError(
                f"target_distance: the ball does not reach {float(d)} m along +x (got {float(reached)} m)"
            )
    return result
