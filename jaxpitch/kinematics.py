"""Forward kinematics of the 12-DOF arm: world transforms, joint twists, key points.

The core works on structure-of-arrays data with time last (a rotation is
``(3, 3, T)``, a point ``(3, T)``) and walks the chain with one ``lax.scan``
over the 12 joints: on this CPU that compiles to a far smaller program than a
Python loop over joints and is ~3x faster for value + gradient. Public functions
take ``q`` as ``(12,)`` or ``(T, 12)`` and return time-first arrays.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import model as _model
from jaxpitch.balls import as_ball
from jaxpitch.model import ArmModel

# Mirror in the world x-z plane (left-handed thrower): S = diag(1, -1, 1).
_MIRROR = (1.0, -1.0, 1.0)


def skew(w):
    """Cross-product matrix [w]x of a vector (3,) -> (3, 3); time-last (3, T) -> (3, 3, T)."""
    zero = jnp.zeros_like(w[0])
    return jnp.stack([
        jnp.stack([zero, -w[2], w[1]]),
        jnp.stack([w[2], zero, -w[0]]),
        jnp.stack([-w[1], w[0], zero]),
    ])


def mm(a, b):
    """Matrix product of time-last stacks: (i, j, T) x (j, k, T) -> (i, k, T).

    Written as broadcast-multiply-sum, which XLA fuses on the CPU better than a
    batched dot with the batch axis last.
    """
    return jnp.sum(a[:, :, None, ...] * b[None, :, :, ...], axis=1)


def mv(a, v):
    """Matrix-vector product of time-last stacks: (i, j, T) x (j, T) -> (i, T)."""
    return jnp.sum(a * v[None, :, ...], axis=1)


class Chain(NamedTuple):
    """World kinematics of every joint, time last (internal representation).

    rot: world rotation of frames 0..11 (12, 3, 3, T).
    pos: world origin of frames 0..11 [m] (12, 3, T).
    axis: unit joint axis of theta_i in the world (12, 3, T).
    axis_point: a point on joint i's axis: the origin of frame i-1 [m] (12, 3, T).
    """

    rot: jax.Array
    pos: jax.Array
    axis: jax.Array
    axis_point: jax.Array


def chain(arm: ArmModel, q_t: jax.Array) -> Chain:
    """Walk the right-handed chain for q given time-last (12, T) [m, rad].

    A_i = M_i(q_i) F_i with M_i a rotation about (revolute) or translation along
    (prismatic) the unit axis a_i of frame i-1 (Rodrigues' formula), T_i = T_{i-1} A_i.
    """
    dtype = q_t.dtype
    n_t = q_t.shape[1]
    fixed = _model.fixed_transforms(arm).astype(dtype)
    axes = jnp.asarray(_model.AXES, dtype=dtype)
    pris = jnp.asarray(_model.PRISMATIC, dtype=dtype)
    eye = jnp.eye(3, dtype=dtype)

    def joint(carry, x):
        r_prev, p_prev = carry
        a, is_pris, f, qi = x
        k = skew(a)
        ang = qi * (1.0 - is_pris)
        rot_m = eye[:, :, None] + jnp.sin(ang) * k[:, :, None] + (1.0 - jnp.cos(ang)) * (k @ k)[:, :, None]
        w = r_prev @ a if r_prev.ndim == 2 else jnp.einsum("ijt,j->it", r_prev, a)
        r_pm = mm(r_prev, rot_m)  # R_{i-1} M_i
        r_new = jnp.einsum("ijt,jk->ikt", r_pm, f[:3, :3])
        p_new = p_prev + w * (qi * is_pris) + jnp.einsum("ijt,j->it", r_pm, f[:3, 3])
        return (r_new, p_new), (r_new, p_new, w, p_prev)

    r0 = jnp.broadcast_to(eye[:, :, None], (3, 3, n_t))
    p0 = jnp.zeros((3, n_t), dtype=dtype)
    _, (rot, pos, axis, axis_point) = jax.lax.scan(joint, (r0, p0), (axes, pris, fixed, q_t))
    return Chain(rot, pos, axis, axis_point)


def as_coordinates(x, name: str = "q", unit: str = "m, rad"):
    """``x`` as a float JAX array of shape (12,), (T, 12) or (..., T, 12).

    Lists and integer arrays become floats. Raises ValueError naming the argument,
    its unit and the shapes accepted for anything else (a scalar, a wrong last axis).
    """
    if not hasattr(x, "shape"):
        try:
            x = np.asarray(x, dtype=float)
        except (TypeError, ValueError):
            raise TypeError(f"{name}: expected an array [{unit}] of shape (12,) or (T, 12), got {x!r}") from None
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(float)
    n = _model.N_JOINTS
    if x.ndim == 0 or x.shape[-1] != n:
        raise ValueError(f"{name}: expected joint values [{unit}] of shape ({n},) or (T, {n}) (leading batch axes "
                         f"are mapped over), got shape {tuple(x.shape)}")
    return x


def check_arm(arm, name: str = "arm") -> ArmModel:
    """``arm`` if it is an :class:`ArmModel`, else TypeError naming the argument."""
    if not isinstance(arm, ArmModel):
        raise TypeError(f"{name}: expected an ArmModel (jaxpitch.default_arm()), got {type(arm).__name__}")
    return arm


def _as_time_last(q):
    """(12,) or (T, 12) -> ((12, T), had_time_axis)."""
    q = jnp.asarray(q)
    if q.ndim == 1:
        return q[:, None], False
    return q.T, True


class Pose(NamedTuple):
    """World pose of the arm, time first (leading T axis absent for a single q).

    transforms: T_0..T_11 (..., 12, 4, 4); hip: opposite hip, the local frame's
    origin; shoulder, elbow, wrist: joint centres; hand_end: middle fingertip;
    ball_centre: centre of the held ball (None without a ball); all [m] (..., 3).
    """

    transforms: jax.Array
    hip: jax.Array
    shoulder: jax.Array
    elbow: jax.Array
    wrist: jax.Array
    hand_end: jax.Array
    ball_centre: jax.Array | None


def _points_time_last(arm: ArmModel, c: Chain, ball=None):
    """Key points (3, T) from a chain (right-handed)."""
    r11, p11 = c.rot[11], c.pos[11]
    hand_end = p11 + jnp.einsum("ijt,j->it", r11, arm.hand_end)
    centre = None
    if ball is not None:
        local = arm.grip_point + ball.radius * arm.palm_normal
        centre = p11 + jnp.einsum("ijt,j->it", r11, local)
    return dict(hip=c.pos[2], shoulder=c.pos[4], elbow=c.pos[7], wrist=c.pos[11], hand_end=hand_end, ball_centre=centre)


def forward_kinematics(arm: ArmModel, q, ball=None) -> Pose:
    """World transforms T_0..T_11 and key points for one or many poses.

    Args:
      arm: the model.
      q: joint coordinates [m, rad] (12,) or (T, 12).
      ball: optional :class:`jaxpitch.balls.Ball`; gives ``ball_centre``.
    Returns:
      :class:`Pose`, time first. A left-handed arm is mirrored in the world
      x-z plane (T' = S T S, S = diag(1, -1, 1)). Leading batch axes of q,
      (B, T, 12), are mapped over and lead every output.
    Raises:
      ValueError / TypeError naming ``q``, ``arm`` or ``ball``.
    """
    arm = check_arm(arm)
    ball = as_ball(ball, allow_none=True, single=True)
    q = as_coordinates(q)
    if q.ndim > 2:
        return jax.vmap(lambda qq: forward_kinematics(arm, qq, ball))(q)
    q_t, timed = _as_time_last(q)
    c = chain(arm, q_t)
    pts = _points_time_last(arm, c, ball)
    rot, pos = c.rot, c.pos
    s = jnp.asarray(_MIRROR, dtype=q_t.dtype)
    if arm.mirrored:
        rot = rot * s[None, :, None, None] * s[None, None, :, None]
        pos = pos * s[None, :, None]
        pts = {k: (None if v is None else v * s[:, None]) for k, v in pts.items()}
    n_t = q_t.shape[1]
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=q_t.dtype)[None, None, :, None], (12, 1, 4, n_t))
    tf = jnp.concatenate([jnp.concatenate([rot, pos[:, :, None, :]], axis=2), bottom], axis=1)
    tf = jnp.moveaxis(tf, -1, 0)  # (T, 12, 4, 4)
    out = {k: (None if v is None else v.T) for k, v in pts.items()}
    if not timed:
        tf = tf[0]
        out = {k: (None if v is None else v[0]) for k, v in out.items()}
    return Pose(transforms=tf, **out)


POINT_NAMES = ("hip", "shoulder", "elbow", "wrist", "hand_end", "ball_centre")


class PointMotion(NamedTuple):
    """Position [m], velocity [m/s] and acceleration [m/s^2] of the key points.

    Each field is a dict name -> array (..., 3) with the names of POINT_NAMES
    (``ball_centre`` only with a ball).
    """

    position: dict
    velocity: dict
    acceleration: dict


def point_kinematics(arm: ArmModel, q, qd, qdd, ball=None) -> PointMotion:
    """Positions, velocities and accelerations of the key points from (q, qd, qdd).

    Args:
      q: [m, rad], qd: [m/s, rad/s], qdd: [m/s^2, rad/s^2], each (12,) or (T, 12)
        (equal shapes; leading batch axes are mapped over by forward_kinematics).
    Velocity v = J qd and acceleration a = J qdd + (dJ/dt) qd, computed exactly by
    nested forward-mode differentiation (jax.jvp) of the forward kinematics.
    """
    q, qd, qdd = as_coordinates(q), as_coordinates(qd, "qd", "m/s, rad/s"), as_coordinates(qdd, "qdd", "m/s^2, rad/s^2")
    if not q.shape == qd.shape == qdd.shape:
        raise ValueError(f"q, qd, qdd: expected equal shapes, got {q.shape}, {qd.shape}, {qdd.shape}")

    def points(qq):
        pose = forward_kinematics(arm, qq, ball)
        return {k: getattr(pose, k) for k in POINT_NAMES if getattr(pose, k) is not None}

    def pos_vel(qq, vv):
        return jax.jvp(points, (qq,), (vv,))

    (p, v), (_, a) = jax.jvp(pos_vel, (q, qd), (qd, qdd))
    return PointMotion(position=p, velocity=v, acceleration=a)
