"""Ball release by the paper's rule, and the ball's state at release.

Paper ("Mathematical Model"): the ball is released when its velocity in the hand
has a downward vertical component and its horizontal speed is largest.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from jaxpitch.kinematics import point_kinematics
from jaxpitch.motion import Motion, derivatives


class Release(NamedTuple):
    """The release sample and the held ball's state there.

    index: release sample (int32 ()); valid: whether any sample had a downward
    ball velocity (else index is the sample of largest horizontal speed overall);
    time [s]; position [m] (3,); velocity [m/s] (3,); speed [m/s] ();
    horizontal_speed [m/s] ().
    """

    index: jax.Array
    valid: jax.Array
    time: jax.Array
    position: jax.Array
    velocity: jax.Array
    speed: jax.Array
    horizontal_speed: jax.Array


def ball_path(arm, motion: Motion, ball):
    """Centre position [m] and velocity [m/s] (N, 3) of the ball held in the hand."""
    qd, qdd = derivatives(motion.q, motion.dt)
    pk = point_kinematics(arm, motion.q, qd, qdd, ball)
    return pk.position["ball_centre"], pk.velocity["ball_centre"]


def release_index(arm, motion: Motion, ball) -> Release:
    """The paper's release rule on a sampled motion.

    Among the samples where the held ball's vertical velocity points down
    (v_z < 0), the one where its horizontal speed sqrt(v_x^2 + v_y^2) is largest.
    If no sample moves down, the sample of largest horizontal speed, with
    ``valid = False``.

    Under jit and vmap this is an argmax over a masked array: no Python
    branching, one index per member. Under grad the index is piecewise constant
    (its derivative is zero almost everywhere and is not propagated); the state
    at the chosen index (speed, velocity, position) is differentiated normally,
    so d(speed)/d(motion) is the derivative at a fixed release sample.
    """
    pos, vel = ball_path(arm, motion, ball)
    return release_from_path(motion.t, pos, vel)


def _rule_index(vel):
    """The paper's rule on sampled velocities vel [m/s] (N, 3): (sample index, any downward sample, horizontal speed (N,))."""
    horiz = jnp.sqrt(vel[:, 0] ** 2 + vel[:, 1] ** 2 + 1e-30)
    down = vel[:, 2] < 0
    valid = jnp.any(down)
    score = jnp.where(down | ~valid, jax.lax.stop_gradient(horiz), -jnp.inf)
    return jnp.argmax(score), valid, horiz


def release_from_path(t, pos, vel) -> Release:
    """The release rule applied to a ball path: t [s] (N,), pos [m] and vel [m/s] (N, 3).

    See :func:`release_index`; exposed so callers that already have the path
    (the objective) do not compute it twice.
    """
    idx, valid, horiz = _rule_index(vel)
    v = vel[idx]
    return Release(
        index=idx, valid=valid, time=t[idx], position=pos[idx], velocity=v,
        speed=jnp.sqrt(jnp.sum(v**2) + 1e-30), horizontal_speed=horiz[idx],
    )


# --- the release in continuous time (the objective's, C1 in the motion) -----------------------------

#: Newton iterations for the stationary point of the horizontal speed and for the
#: zero of the vertical velocity (each started at a sample, kept inside its bracket).
_NEWTON_STEPS = 8
#: Width of the coarse centre of :func:`smooth_release` [m/s]: samples whose
#: horizontal speed is lower than the best downward one by several times this
#: get no weight.
CENTRE_WIDTH = 0.25
#: Points of the fine grid (over the 5-sample bracket) of the soft argmax of the horizontal speed.
_PEAK_GRID = 121
#: Width of the soft argmax of the horizontal speed and of the blend between two
#: separate peaks of nearly equal height [m/s] (see :func:`smooth_release`):
#: 0.02 m/s, ~0.06 % of a 35 m/s release.
PEAK_TIE_WIDTH = 0.02
#: Width of the smooth maximum between the horizontal-speed peak and the start of the
#: downward motion, as a fraction of the time step (see :func:`smooth_release`).
SMOOTH_MAX_WIDTH = 0.125


class SmoothRelease(NamedTuple):
    """The release in continuous time (:func:`smooth_release`).

    index: the paper's release sample (int ()); time: t* [s] (); velocity: the ball
    centre's velocity at t* [m/s] (3,); speed: |velocity| [m/s] (); peak_time: the
    stationary point of the horizontal speed near the sample [s] (); descent_time:
    where the vertical velocity turns downward near it [s] (), or -inf when it is
    downward throughout the bracket.
    """

    index: jax.Array
    time: jax.Array
    velocity: jax.Array
    speed: jax.Array
    peak_time: jax.Array
    descent_time: jax.Array


def _quasi_interpolant(v):
    """Control points of the uniform cubic B-spline quasi-interpolant of samples v (..., n).

    c_j = (-v_{j-1} + 8 v_j - v_{j+1}) / 6 reproduces cubics, so the spline
    s(t) = sum_j c_j B((t - t_j)/dt) is C2 in t and within O(dt^4) of a smooth
    sampled function (de Boor 1978, ch. XII, quasi-interpolants). The two end
    samples are extended linearly.
    """
    lo = 2.0 * v[..., :1] - v[..., 1:2]
    hi = 2.0 * v[..., -1:] - v[..., -2:-1]
    vp = jnp.concatenate([lo, v, hi], axis=-1)
    return (-vp[..., :-2] + 8.0 * vp[..., 1:-1] - vp[..., 2:]) / 6.0


def _spline_eval(c, u):
    """Value and first two derivatives (in units of the step) of the B-spline with controls c (..., n) at u.

    u: position in samples from the first control (float ()); the segment is
    floor(u) (a piecewise-constant choice; the spline is C2, so the value and
    both derivatives are continuous where it changes).
    """
    n = c.shape[-1]
    j = jnp.clip(jnp.floor(jax.lax.stop_gradient(u)), 1, n - 3).astype(jnp.int32)
    s = u - j
    cw = jax.lax.dynamic_slice_in_dim(c, j - 1, 4, axis=-1)
    b = jnp.stack([(1 - s) ** 3, 3 * s**3 - 6 * s**2 + 4, -3 * s**3 + 3 * s**2 + 3 * s + 1, s**3]) / 6.0
    db = jnp.stack([-3 * (1 - s) ** 2, 9 * s**2 - 12 * s, -9 * s**2 + 6 * s + 3, 3 * s**2]) / 6.0
    ddb = jnp.stack([6 * (1 - s), 18 * s - 12, -18 * s + 6, 6 * s]) / 6.0
    return cw @ b, cw @ db, cw @ ddb


def spline_at(t, series_t, time):
    """The C2 spline of a sampled series at a continuous time: the one :func:`smooth_release` uses.

    Args:
      t: uniform sample times [s] (N,); series_t: samples, time last (..., N) (e.g. a velocity
        [m/s] (3, N)); time: where [s] (), clipped to the samples' interior [t_1, t_{N-3}] as in
        :func:`smooth_release`.
    Returns:
      the spline's value there (...,) (:func:`_quasi_interpolant`, de Boor 1978).
    """
    u = jnp.clip((time - t[0]) / (t[1] - t[0]), 1.0, t.shape[0] - 3.0)  # in samples
    return _spline_eval(_quasi_interpolant(series_t), u)[0]


def smooth_release(t, vel_t) -> SmoothRelease:
    """The paper's release rule in continuous time, continuously differentiable in the motion.

    The rule (:func:`release_from_path`) picks the sample of largest horizontal
    speed among the downward ones. Here the ball velocity is replaced by its C2
    cubic-spline quasi-interpolant V(t) (:func:`_quasi_interpolant`) and

    - c: a coarse, smooth centre: the mean sample position weighted by
      softmax(H_j / CENTRE_WIDTH + log sigmoid(-V_z,j / CENTRE_WIDTH)) over all
      samples (H = |V_xy|, [m/s]): near the rule's sample, never tied to it;
    - t_p: the peak of H over [c - 4, c + 3] samples, as a soft argmax: the
      mean of a fine grid of that bracket weighted by softmax(H / PEAK_TIE_WIDTH).
      On one peak this is its stationary point to a small fraction of a
      sample; where H has two humps of nearly equal height (measured at a
      basketball optimum: humps 1.6 samples apart, the rule's sample
      218 <-> 219, t* jumping 4.6 ms and E 8170 -> 16626 within 1e-8 rad,
      with the former Newton-from-the-rule's-sample) it blends them instead of
      jumping;
    - t_d: the zero of V_z in [c - 4, c + 1], where the ball starts to move
      down (-inf if there is none there);
    - t* = t_d + w softplus((t_p - t_d) / w), w = SMOOTH_MAX_WIDTH dt: a smooth
      max(t_p, t_d), i.e. the peak of the horizontal speed while the ball moves
      down, or the start of the downward motion if the speed still rises there
      (the paper's rule with its corners rounded).

    Nothing here depends on the discrete sample, so t*, V(t*) and |V(t*)| are
    C1 in the motion everywhere (the Newton iterations for t_d run on
    stop-gradient values and one last differentiated Newton step gives the
    implicit-function derivative; the soft argmax is differentiated directly).
    ``index`` reports the rule's own sample.

    Args: t: grid [s] (N,); vel_t: ball-centre velocity, time last [m/s] (3, N).
    Returns: :class:`SmoothRelease`.
    """
    n = t.shape[0]
    dt = t[1] - t[0]
    i, _, horiz = _rule_index(vel_t.T)
    c = _quasi_interpolant(vel_t)  # (3, n): control j sits on sample j
    logits = horiz / CENTRE_WIDTH + jax.nn.log_sigmoid(-vel_t[2] / CENTRE_WIDTH)
    centre = jnp.sum(jax.nn.softmax(logits) * jnp.arange(n, dtype=vel_t.dtype))
    centre = jnp.clip(centre, 5.0, n - 5.0)

    def spline(u):
        return _spline_eval(c, jnp.clip(u, 1.0, n - 3.0))

    grid = centre + jnp.linspace(-4.0, 3.0, _PEAK_GRID, dtype=vel_t.dtype)
    vg = jax.vmap(lambda u: spline(u)[0])(grid)  # (G, 3)
    hg = jnp.sqrt(vg[:, 0] ** 2 + vg[:, 1] ** 2 + 1e-30)
    up = jnp.sum(jax.nn.softmax(hg / PEAK_TIE_WIDTH) * grid)

    def vz(u):
        v, dv, _ = spline(u)
        return v[2], dv[2]

    def newton(f, u0, lo, hi):
        def body(_, u):
            g, dg = f(u)
            ok = jnp.isfinite(g) & jnp.isfinite(dg) & (dg != 0)
            step = jnp.clip(jnp.where(ok, g / jnp.where(ok, dg, 1.0), 0.0), -1.0, 1.0)
            return jnp.clip(u - step, lo, hi)

        # unrolled: 8 scalar steps, cheaper as straight-line code than as an XLA loop (~2 % of a value + gradient)
        u = jax.lax.fori_loop(0, _NEWTON_STEPS, body, jax.lax.stop_gradient(u0), unroll=True)
        return jax.lax.stop_gradient(u)

    # where V_z turns downward: V_z = 0 inside [c - 4, c + 1]
    ud0 = newton(vz, centre, centre - 4.0, centre + 1.0)
    g0, dg0 = vz(ud0)
    found = jnp.abs(g0) <= 1e-9 * (1.0 + jnp.abs(vz(centre)[0]))
    ok = found & (dg0 != 0)
    ud = ud0 - jnp.where(ok, g0 / jnp.where(ok, dg0, 1.0), 0.0)  # the differentiated Newton step
    width = SMOOTH_MAX_WIDTH
    x = (up - ud) / width
    smooth = ud + width * jnp.where(found, jnp.logaddexp(0.0, jnp.where(found, x, 0.0)), 0.0)
    us = jnp.where(found, smooth, up)
    v_star = spline(us)[0]
    return SmoothRelease(
        index=i, time=t[0] + us * dt, velocity=v_star, speed=jnp.sqrt(jnp.sum(v_star**2) + 1e-30),
        peak_time=t[0] + up * dt, descent_time=jnp.where(found, t[0] + ud * dt, -jnp.inf),
    )
