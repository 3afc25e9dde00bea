"""Inverse dynamics of the arm: trace-form Lagrange (paper eqs. 1-3) and Newton-Euler.

Both algorithms compute the 12 generalised forces tau [N (theta0-2), N m
(theta3-11)] that produce a motion (q, qd, qdd), with the ball held (before
release: pass ``ball``) or gone (after release: ``ball=None``). Gravity acts
along ``presets.GRAVITY``. They share only the forward kinematics: the trace
form works with 4x4 transforms and pseudo-inertia matrices, the Newton-Euler
form with 6-D spatial vectors and spatial inertias. Each is the other's test
oracle. The objective's hot path, :func:`arm_newton_euler`, is the same
Newton-Euler recursion over the 7 arm joints only, on a trunk motion computed
once (:func:`trunk_motion`), written for XLA's CPU backend (see its docstring
and benchmarks/README.md); both full algorithms are its test oracles. Its
reverse mode is hand-written (:func:`_arm_adjoint`, a ``jax.custom_vjp``: the
analytical derivatives of RNEA of Carpentier & Mansard 2018 contracted with the
cotangents, one more vectorised pass instead of JAX's transposes of the frame
scan); tests/test_adjoint.py checks it against JAX's reverse mode and finite
differences. ``gradient="autodiff"`` (or :data:`ARM_PASS_GRADIENT`) selects JAX's
own reverse mode, which also has a forward mode (``jax.jvp``).

Trace form, derivation (paper eqs. 1-3 regrouped, nothing dropped). With the
world generator of joint k, G_k = T_{k-1} Xi_k T_{k-1}^{-1} (Xi_k the 4x4
generator of M_k), one has dT_n/dq_k = G_k T_n and d2T_n/dq_k dq_l = G_l G_k T_n
(l <= k) or G_k G_l T_n (l > k). Summing eq. (1)'s second-order terms over k, l:

    sum_k dT_n/dq_k qdd_k + sum_kl d2T_n/dq_k dq_l qd_k qd_l
        = [sum_{k<=n} (G_k qdd_k + [V_{k-1}, G_k qd_k]) + V_n V_n] T_n = T_n'',

V_k = sum_{l<=k} G_l qd_l. Each trace tr(X J U_i^T) with U_i = G_i T_n is the
Frobenius product <G_i, X J T_n^T>, and the gravity term m g^T U_i r =
<G_i, g e4^T J T_n^T>. So

    tau_i = sum_{bodies j on frames n_j >= i} < G_i, (T_nj'' - g e4^T) J_j T_nj^T >_F,

O(n) per sample instead of eq. (1)'s O(n^3) double sums. Tests also check it
against a literal evaluation of eqs. (1)-(3) with autodiff derivatives of T_n.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.balls import as_ball
from jaxpitch.kinematics import Chain, _as_time_last, as_coordinates, chain, check_arm, mm, mv, skew
from jaxpitch.model import BODY_FRAMES, N_ARM, N_JOINTS, N_TRUNK, TRUNK, ArmModel, ball_pose, body_pseudo_inertias

_FRAMES = np.asarray(BODY_FRAMES)  # numpy: no device array at import (XLA's flags are read at the first one)


def _joint_twists(c: Chain):
    """World twists (w, v) (12, 3, T) of every joint: G_k = [[w^, v], [0, 0]].

    Revolute: w = axis, v = p x axis (p a point on the axis); prismatic: w = 0,
    v = axis. Prismatic joints are theta0-theta2.
    """
    pris = jnp.asarray([1.0, 1.0, 1.0] + [0.0] * 9, dtype=c.axis.dtype)[:, None, None]
    w = c.axis * (1.0 - pris)
    v = jnp.where(pris > 0, c.axis, jnp.cross(c.axis_point, c.axis, axis=1))
    return w, v


def _generator(w, v):
    """4x4 generator [[w^, v], [0, 0]] from a twist, time last: (3, T) -> (4, 4, T)."""
    top = jnp.concatenate([skew(w), v[:, None, :]], axis=1)
    return jnp.concatenate([top, jnp.zeros_like(top[:1])], axis=0)


def _gravity(dtype, gravity):
    return jnp.asarray(presets.GRAVITY if gravity is None else gravity, dtype=dtype)


def trace_form_time_last(arm: ArmModel, q_t, qd_t, qdd_t, ball=None, gravity=None):
    """Trace-form Lagrange inverse dynamics, time last: (12, T) -> tau (12, T).

    Args:
      q_t [m, rad], qd_t [m/s, rad/s], qdd_t [m/s^2, rad/s^2]: (12, T).
      ball: held ball or None (released).
      gravity: (3,) [m/s^2]; default presets.GRAVITY.
    Source: paper eqs. (1)-(3) (Uicker/Kahn trace form, Paul 1981 ch. 6),
    regrouped as in the module docstring.
    """
    dtype = q_t.dtype
    c = chain(arm, q_t)
    w, v = _joint_twists(c)
    gen = jax.vmap(_generator, in_axes=(0, 0))(w, v)  # (12, 4, 4, T)
    gen_d = gen * qd_t[:, None, None, :]
    vel = jnp.cumsum(gen_d, axis=0)  # V_k
    vel_prev = jnp.concatenate([jnp.zeros_like(vel[:1]), vel[:-1]], axis=0)
    bracket = jax.vmap(lambda a, b: mm(a, b) - mm(b, a))(vel_prev, gen_d)
    acc_lin = jnp.cumsum(gen * qdd_t[:, None, None, :] + bracket, axis=0)
    js = body_pseudo_inertias(arm, ball).astype(dtype)  # (3, 4, 4)
    g = _gravity(dtype, gravity)
    g_e4 = jnp.zeros((4, 4), dtype=dtype).at[:3, 3].set(g)[:, :, None]
    n_t = q_t.shape[1]
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=dtype)[None, :, None], (1, 4, n_t))
    ws = []
    for b, n in enumerate(BODY_FRAMES):  # 3 bodies, static
        tn = jnp.concatenate([jnp.concatenate([c.rot[n], c.pos[n][:, None, :]], axis=1), bottom], axis=0)
        vn = vel[n]
        tdd = mm(acc_lin[n] + mm(vn, vn), tn)
        jt = jnp.einsum("ij,kjt->ikt", js[b], tn)  # J T^T
        ws.append(mm(tdd - g_e4, jt))
    ws = jnp.stack(ws)  # (3, 4, 4, T)
    # S_i = sum over bodies with frame >= i (suffix sums over the chain).
    mask = (jnp.arange(N_JOINTS)[:, None] <= _FRAMES[None, :]).astype(dtype)  # (12, 3)
    s = jnp.einsum("ib,bklt->iklt", mask, ws)
    return jnp.sum(gen * s, axis=(1, 2))


def _cross_motion(w1, v1, w2, v2):
    """Spatial motion cross product (w1, v1) x (w2, v2) (Featherstone 2008, eq. 2.31)."""
    return jnp.cross(w1, w2, axis=0), jnp.cross(w1, v2, axis=0) + jnp.cross(v1, w2, axis=0)


def _forward_pass(sw, sv, qd_t, qdd_t, g):
    """Spatial velocity and acceleration of every frame of a serial chain (world-origin Plucker).

    v_i = v_{i-1} + S_i qd_i, a_i = a_{i-1} + S_i qdd_i + v_i x S_i qd_i with
    a_{-1} = (0, -g) (Featherstone 2008 Table 5.1, section 5.3): cumulative sums
    over the joints. Args: joint twists sw, sv (J, 3, T); qd_t, qdd_t (J, T);
    g (3,) [m/s^2]. Returns (w, v, aw, av), each (J, 3, T).
    """
    dw, dv = sw * qd_t[:, None, :], sv * qd_t[:, None, :]
    vw, vv = jnp.cumsum(dw, axis=0), jnp.cumsum(dv, axis=0)
    cw, cv = jax.vmap(_cross_motion)(vw, vv, dw, dv)
    aw = jnp.cumsum(sw * qdd_t[:, None, :] + cw, axis=0)
    av = jnp.cumsum(sv * qdd_t[:, None, :] + cv, axis=0) - g[None, :, None]
    return vw, vv, aw, av


def _body_spatial_forces(arm: ArmModel, q_t, qd_t, qdd_t, ball=None, gravity=None):
    """Each body's spatial force f = I a + v x* I v at the world origin (RNEA's forward half).

    Args as :func:`trace_form_time_last`. Returns (chain, twists (sw, sv) (12, 3, T), body
    frames (B,), moments n (B, 3, T) [N m] and forces f (B, 3, T) [N]) with gravity in a
    (a_{-1} = (0, -g)), so f is what the joints must transmit to body b.
    """
    dtype = q_t.dtype
    c = chain(arm, q_t)
    sw, sv = _joint_twists(c)  # (12, 3, T)
    vw, vv, aw, av = _forward_pass(sw, sv, qd_t, qdd_t, _gravity(dtype, gravity))

    # Bodies as (frame, mass, centre of mass, inertia about it), each in its own
    # frame: the three segments and, held, the ball as a fourth body on frame 11
    # (no pseudo-inertias here, so the trace form's J composition is checked too).
    bodies = [(n, arm.masses[b], arm.coms[b], arm.inertias[b]) for b, n in enumerate(BODY_FRAMES)]
    if ball is not None:
        a_b = ball_pose(arm, ball.radius)
        bodies.append((11, ball.mass, a_b[:3, 3], a_b[:3, :3] @ ball.inertia @ a_b[:3, :3].T))
    forces_n, forces_f = [], []
    for n, m, com_local, i_com_local in bodies:
        m = jnp.asarray(m, dtype=dtype)
        r = c.rot[n]
        com = c.pos[n] + jnp.einsum("ijt,j->it", r, com_local)  # (3, T)
        i_com = mm(jnp.einsum("ijt,jk->ikt", r, i_com_local), jnp.swapaxes(r, 0, 1))
        # Spatial inertia at the origin: I_o = [[I_c + m c^ c^T, m c^], [m c^T, m 1]].
        ch = skew(com)
        i_rot = i_com + m * mm(ch, jnp.swapaxes(ch, 0, 1))

        def apply(w_, v_, i_rot=i_rot, com=com, m=m):
            return mv(i_rot, w_) + m * jnp.cross(com, v_, axis=0), m * (v_ - jnp.cross(com, w_, axis=0))

        n_a, f_a = apply(aw[n], av[n])
        n_v, f_v = apply(vw[n], vv[n])
        # f = I a + v x* (I v) (Featherstone eq. 2.32: v x* f = (w x n + v x f, w x f)).
        forces_n.append(n_a + jnp.cross(vw[n], n_v, axis=0) + jnp.cross(vv[n], f_v, axis=0))
        forces_f.append(f_a + jnp.cross(vw[n], f_v, axis=0))
    frames = np.asarray([b[0] for b in bodies])
    return c, (sw, sv), frames, jnp.stack(forces_n), jnp.stack(forces_f)


def _newton_euler_bodies(arm: ArmModel, q_t, qd_t, qdd_t, ball=None, gravity=None):
    """Recursive Newton-Euler per body: the generalised forces of each body (B, 12, T).

    Args as :func:`trace_form_time_last`. Spatial vectors in Plucker coordinates
    at the world origin (Featherstone R. (2008) Rigid Body Dynamics Algorithms,
    Table 5.1 RNEA, with ground coordinates as in section 5.3): forward pass
    v_i = v_{i-1} + S_i qd_i, a_i = a_{i-1} + S_i qdd_i + v_i x S_i qd_i with
    a_{-1} = (0, -g) for gravity; body force f = I a + v x* I v; backward pass
    f_i = sum of the forces of the bodies beyond joint i, tau_i = S_i^T f_i.
    On a serial chain each recursion is a cumulative sum over the joints.
    """
    c, (sw, sv), frames, forces_n, forces_f = _body_spatial_forces(arm, q_t, qd_t, qdd_t, ball, gravity)
    dtype = q_t.dtype
    mask = jnp.asarray(np.arange(N_JOINTS)[:, None] <= frames[None, :], dtype)  # joint i carries body b
    # Generalised force of each body's spatial force on each joint: (bodies, 12, T).
    per_body = jnp.einsum("bkt,ikt->bit", forces_n, sw) + jnp.einsum("bkt,ikt->bit", forces_f, sv)
    return per_body * mask.T[:, :, None]


def newton_euler_time_last(arm: ArmModel, q_t, qd_t, qdd_t, ball=None, gravity=None):
    """Recursive Newton-Euler inverse dynamics in world coordinates, time last.

    Args as :func:`trace_form_time_last`; see :func:`_newton_euler_bodies`.
    """
    return jnp.sum(_newton_euler_bodies(arm, q_t, qd_t, qdd_t, ball, gravity), axis=0)


def joint_wrench(arm: ArmModel, q, qd, qdd, ball=None, *, joint: int, gravity=None):
    """The force and moment transmitted through a joint to the bodies beyond it (Newton-Euler).

    The net load the proximal segment exerts on the distal ones (muscles, ligaments and joint
    contact together), as a lab's inverse dynamics reports a "joint moment": RNEA's backward
    pass before the projection on the joint's axis (Featherstone 2008, Table 5.1). The moment
    is taken about the joint's centre, the origin of frame ``joint - 1`` (the shoulder for
    joints 5-7, the elbow for joint 8, the wrist for joints 9-11); its component along the
    joint's own axis is that joint's generalised force, the other two are the constraint
    moments the model's joint carries (e.g. the elbow's varus-valgus moment).

    Args:
      arm: the model (right- or left-handed: the load is mirrored with the arm).
      q, qd, qdd: (T, 12) [m, rad], [m/s, rad/s], [m/s^2, rad/s^2].
      ball: held ball (before release), a Table 2 name, or None.
      joint: 0..11 (static).
      gravity: (3,) [m/s^2], default presets.GRAVITY.
    Returns:
      (moment (T, 3) [N m] about the joint centre, force (T, 3) [N]), in the world frame.
    """
    arm = check_arm(arm)
    ball = as_ball(ball, allow_none=True, single=True)
    if not 0 <= int(joint) < N_JOINTS:
        raise ValueError(f"joint: expected 0..{N_JOINTS - 1}, got {joint!r}")
    q, qd, qdd = as_coordinates(q), as_coordinates(qd, "qd", "m/s, rad/s"), as_coordinates(qdd, "qdd", "m/s^2, rad/s^2")
    if q.ndim != 2 or not q.shape == qd.shape == qdd.shape:
        raise ValueError(f"q, qd, qdd: expected equal shapes (T, 12), got {q.shape}, {qd.shape}, {qdd.shape}")
    # chain() walks the right-handed arm; a left-handed one is its mirror image with the same q
    c, _, frames, n, f = _body_spatial_forces(arm, q.T, qd.T, qdd.T, ball, gravity)
    beyond = jnp.asarray(frames >= int(joint), n.dtype)[:, None, None]
    n_o, f_o = jnp.sum(n * beyond, axis=0), jnp.sum(f * beyond, axis=0)  # at the world origin (3, T)
    centre = c.axis_point[int(joint)]  # origin of frame joint - 1 (3, T)
    moment = n_o - jnp.cross(centre, f_o, axis=0)  # n_P = n_O - p x f
    if arm.mirrored:  # S = diag(1, -1, 1): forces mirror as vectors, moments as pseudo-vectors
        s = jnp.asarray([1.0, -1.0, 1.0], n.dtype)[:, None]
        moment, f_o = -s * moment, s * f_o
    return moment.T, f_o.T


class TrunkMotion(NamedTuple):
    """The motion of frame 4 (the shoulder, before the arm joints) from theta0..theta4, time last.

    rot: world rotation of frame 4 (3, 3, T); pos: its origin [m] (3, T);
    w [rad/s], v [m/s]: its spatial velocity in Plucker coordinates at the
    world origin (3, T) each; aw [rad/s^2], av [m/s^2]: its spatial acceleration
    there with gravity folded in (a_{-1} = (0, -g), Featherstone 2008 sec. 5.3)
    (3, T) each; twist_w, twist_v: world twists of joints 0..4 (5, 3, T) each.

    The trunk joints carry no mass (paper, Table 1), so they enter the arm's
    dynamics only through this motion; the objective keeps theta0..4 fixed and
    computes this once per initial motion (:func:`trunk_motion`).
    """

    rot: jax.Array
    pos: jax.Array
    w: jax.Array
    v: jax.Array
    aw: jax.Array
    av: jax.Array
    twist_w: jax.Array
    twist_v: jax.Array


def trunk_motion(arm: ArmModel, q_t, qd_t, qdd_t, gravity=None) -> TrunkMotion:
    """Frame 4's pose, spatial velocity and acceleration from the trunk joints, time last.

    Args: q_t [m, rad], qd_t, qdd_t: (12, T) (only rows 0..4 matter);
    gravity: (3,) [m/s^2], default presets.GRAVITY.
    Source: the forward pass of Featherstone (2008) Table 5.1 over joints 0..4.
    """
    c = chain(arm, q_t)
    sw, sv = _joint_twists(c)
    sw, sv = sw[TRUNK], sv[TRUNK]
    w, v, aw, av = _forward_pass(sw, sv, qd_t[TRUNK], qdd_t[TRUNK], _gravity(q_t.dtype, gravity))
    last = N_TRUNK - 1  # frame 4 carries the shoulder
    return TrunkMotion(rot=c.rot[last], pos=c.pos[last], w=w[last], v=v[last], aw=aw[last], av=av[last],
                       twist_w=sw, twist_v=sv)


class ArmForces(NamedTuple):
    """What one arm pass returns, time last.

    tau_free: generalised forces of the segments alone [N, N m] (12, T);
    tau_ball: the held ball's own share (tau_held = tau_free + tau_ball)
    (12, T), zero without a ball; ball_position [m], ball_velocity [m/s]: the
    ball centre in the right-handed world (3, T) (zero without a ball; a
    left arm's outputs are the mirror image, y negated).
    """

    tau_free: jax.Array
    tau_ball: jax.Array
    ball_position: jax.Array
    ball_velocity: jax.Array


# The arm pass works on vectors as 3-tuples of arrays (one array per component,
# shaped (7, T) or (T,)): cross and dot products are then purely elementwise, and
# their reverse-mode transposes need no pads of sliced components (measured
# ~1.4x faster for value + gradient than (..., 3, T) arrays; benchmarks/README.md).


def _cross(a, b):
    """Cross product of two 3-tuples of arrays."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a, b):
    """Dot product of two 3-tuples of arrays."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _add(*vs):
    """Sum of 3-tuples of arrays."""
    return tuple(sum(c[1:], c[0]) for c in zip(*vs))


def _sub(a, b):
    """Difference of two 3-tuples of arrays."""
    return tuple(x - y for x, y in zip(a, b))


def _scale(k, a):
    """A 3-tuple of arrays times a scalar or a broadcastable array."""
    return tuple(k * x for x in a)


def _rows(a):
    """A (3, ...) array as a 3-tuple."""
    return (a[0], a[1], a[2])


def _rot_apply(cols, x):
    """R x with R given by its three columns (3-tuples) and x a 3-tuple."""
    return tuple(cols[0][i] * x[0] + cols[1][i] * x[1] + cols[2][i] * x[2] for i in range(3))


def _rot_apply_t(cols, x):
    """R^T x with R given by its three columns."""
    return (_dot(cols[0], x), _dot(cols[1], x), _dot(cols[2], x))


def _inertia_apply(mass, com, cols, inertia_local, w, v):
    """World-origin spatial inertia times a motion (w, v): (I_c w + m c x u, m u) with u = v - c x w.

    Args as :func:`_body_forces` (com: the centres [m] in the world, 3-tuple of (B, T)).
    Returns the force (n [N m], f [N]), 3-tuples of (B, T) (Featherstone 2008 eq. 2.63 moved to the origin).
    """

    def inertia(x):
        local = _rot_apply_t(cols, x)
        local = tuple(inertia_local[i][0] * local[0] + inertia_local[i][1] * local[1] + inertia_local[i][2] * local[2]
                      for i in range(3))
        return _rot_apply(cols, local)

    u = _sub(v, _cross(com, w))
    return _add(inertia(w), _scale(mass, _cross(com, u))), _scale(mass, u)


def _body_forces(mass, com_local, inertia_local, cols, pos, w, v, aw, av):
    """World spatial forces f = I a + v x* I v of a set of bodies at the world origin, and their centres.

    Args (one entry per body along the first axis of every component):
      mass [kg] (B, 1); com_local [m]: 3-tuple of (B, 1) in each body's frame;
      inertia_local [kg m^2]: 3x3 nested tuple of (B, 1), about the centre, in
      the body's frame; cols: the frames' rotations by columns (3 3-tuples of
      (B, T)); pos [m], (w [rad/s], v [m/s]), (aw [rad/s^2], av [m/s^2]): the
      frames' origins, spatial velocities and accelerations (3-tuples of (B, T)).
    Returns: (moment n [N m], force f [N], centre c [m], momentum h = I v (moment [N m s], force [N s])),
    3-tuples of (B, T).
    With u = v - c x w (the velocity of the point at the centre c), I_o (w, v)
    = (I_c w + m c x u, m u) (Featherstone 2008 eq. 2.63 moved to the origin),
    I_c = R I_local R^T; v x* (n, f) = (w x n + v x f, w x f) (eq. 2.32).
    """
    com = _add(pos, _rot_apply(cols, com_local))
    n_a, f_a = _inertia_apply(mass, com, cols, inertia_local, aw, av)
    n_v, f_v = _inertia_apply(mass, com, cols, inertia_local, w, v)
    return _add(n_a, _cross(w, n_v), _cross(v, f_v)), _add(f_a, _cross(w, f_v)), com, (n_v, f_v)


#: Rows of the 7 arm frames (5..11) that carry the bodies (humerus, forearm, hand; the ball on the hand's).
_BODY_ROWS = tuple(n - N_TRUNK for n in BODY_FRAMES)
#: How :func:`arm_newton_euler` is differentiated by default in reverse mode: "adjoint" (the
#: hand-written reverse sweep, :func:`_arm_adjoint`) or "autodiff" (JAX's transposes of the forward).
ARM_PASS_GRADIENT = "adjoint"
_GRADIENTS = ("adjoint", "autodiff")


def _matrix_rows(mat, xs):
    """mat @ x for each (R, T) array of the list xs, as one product (components side by side).

    The sums over the bodies beyond each joint are a product with a small 0/1 matrix: one library
    call for all the components of a step (summing rows explicitly, or a reverse cumulative sum,
    was measured slower: XLA's fusions then recompute their producers for every row).
    """
    if len(xs) == 1:
        return [mat @ xs[0]]
    n_t = xs[0].shape[-1]
    out = mat @ jnp.concatenate(xs, axis=-1)
    return [out[:, k * n_t:(k + 1) * n_t] for k in range(len(xs))]


def _prefix(xs):
    """Cumulative sums over the 7 arm joints (rows) of each (7, T) array of xs: row i = sum_{j <= i} x_j.

    ``jnp.cumsum`` (one fused reduce-window each): as fast as the product with a triangular matrix
    over the concatenated components it replaced, with no concatenation (benchmarks/README.md).
    """
    return [jnp.cumsum(x, axis=0) for x in xs]


def _beyond(xs, body_rows):
    """Sums over the bodies beyond each arm joint: (B, T) -> (7, T) for each array of xs,
    row i = sum of x_b over the bodies with body_rows[b] >= i (the joints that carry them)."""
    carries = jnp.asarray([[float(i <= r) for r in body_rows] for i in range(N_ARM)], dtype=xs[0].dtype)
    return _matrix_rows(carries, list(xs))


class _ArmResiduals(NamedTuple):
    """What the adjoint of the arm pass reads from its forward pass, time last (3-tuples of arrays).

    sw, sv: joint twists (7, T); w, v, aw, av: spatial velocities and accelerations of frames 5..11
    (7, T); n_sum, f_sum: segment forces beyond each arm joint (7, T); tw, tv: trunk twists (5, T);
    per body (humerus, forearm, hand[, ball]): mass (B, 1), inertia_local (3x3 of (B, 1)), cols
    (3 3-tuples of (B, T)), com (B, T), force (n, f) (B, T) and momentum h = I v (B, T);
    ball_velocity: the ball centre's velocity (3-tuple of (T,)) or None without a ball.
    """

    sw: tuple
    sv: tuple
    w: tuple
    v: tuple
    aw: tuple
    av: tuple
    n_sum: tuple
    f_sum: tuple
    tw: tuple
    tv: tuple
    mass: jax.Array
    inertia_local: tuple
    cols: tuple
    com: tuple
    force: tuple
    momentum: tuple
    ball_velocity: tuple | None


def _arm_pass(arm: ArmModel, trunk: TrunkMotion, qa_t, qda_t, qdda_t, ball=None):
    """The forward pass of :func:`arm_newton_euler`: (:class:`ArmForces`, :class:`_ArmResiduals`)."""
    dtype = qa_t.dtype
    dh = arm.dh.astype(dtype)
    phi = qa_t + dh[:, 3:4]

    def joint(frame, x):  # frame: columns x, y, z of the rotation and the origin (4, 3, T)
        c, s, a, ca, sa, d = x
        fx, fy, fz, fp = frame[0], frame[1], frame[2], frame[3]
        x1 = c * fx + s * fy
        y1 = c * fy - s * fx
        new = jnp.stack([x1, ca * y1 + sa * fz, ca * fz - sa * y1, fp + d * fz + a * x1])
        return new, new

    start = jnp.concatenate([jnp.moveaxis(trunk.rot, 1, 0), trunk.pos[None]])  # frame 4 by columns
    xs = (jnp.cos(phi), jnp.sin(phi), dh[:, 0], jnp.cos(dh[:, 1]), jnp.sin(dh[:, 1]), dh[:, 2])
    _, after = jax.lax.scan(joint, start, xs)  # frames 5..11 (7, 4, 3, T)
    before = jnp.concatenate([start[None], after[:-1]])  # frames 4..10: joint i turns about z of frame i-1
    frame = [tuple(_rows(after[:, k].swapaxes(0, 1))) for k in range(4)]  # 3-tuples of (7, T)
    sw = _rows(before[:, 2].swapaxes(0, 1))  # joint twists: axis and moment at the world origin
    sv = _cross(_rows(before[:, 3].swapaxes(0, 1)), sw)

    def chain_sum(starts, increments):  # start + cumulative sums over the joints, for 6 components at once
        sums = _prefix([c for inc in increments for c in inc])
        return [tuple(s0 + c for s0, c in zip(_rows(st), sums[3 * k:3 * k + 3])) for k, st in enumerate(starts)]

    dw, dv = _scale(qda_t, sw), _scale(qda_t, sv)
    w, v = chain_sum((trunk.w, trunk.v), (dw, dv))
    aw, av = chain_sum((trunk.aw, trunk.av), (_add(_scale(qdda_t, sw), _cross(w, dw)),
                                              _add(_scale(qdda_t, sv), _cross(w, dv), _cross(v, dw))))

    # Bodies: humerus, forearm, hand on frames 7, 9, 11 (rows 2, 4, 6), and the ball on 11.
    rows = list(_BODY_ROWS)
    masses, coms, inertias = arm.masses, arm.coms, arm.inertias
    if ball is not None:
        a_b = ball_pose(arm, ball.radius)
        rows = rows + [6]
        masses = jnp.concatenate([masses, jnp.reshape(ball.mass, (1,))])
        coms = jnp.concatenate([coms, a_b[None, :3, 3]])
        inertias = jnp.concatenate([inertias, (a_b[:3, :3] @ ball.inertia @ a_b[:3, :3].T)[None]])
    masses, coms, inertias = (x.astype(dtype) for x in (masses, coms, inertias))
    idx = jnp.asarray(rows)
    pick = lambda vec: tuple(c[idx] for c in vec)  # noqa: E731
    mass_b = masses[:, None]
    inertia_b = tuple(tuple(inertias[:, i, j, None] for j in range(3)) for i in range(3))
    cols_b = [pick(c) for c in frame[:3]]
    n_f, f_f, com, h = _body_forces(
        mass_b, tuple(coms[:, i, None] for i in range(3)), inertia_b, cols_b, pick(frame[3]), pick(w), pick(v),
        pick(aw), pick(av))
    sums = _beyond([c[:3] for c in n_f + f_f], _BODY_ROWS)
    n_sum, f_sum = tuple(sums[:3]), tuple(sums[3:])
    tw, tv = _rows(trunk.twist_w.swapaxes(0, 1)), _rows(trunk.twist_v.swapaxes(0, 1))  # (5, T) each

    def project(n, f, n_trunk, f_trunk):  # generalised forces of joints 0..4 and 5..11 (12, T)
        return jnp.concatenate([_dot(tw, n_trunk) + _dot(tv, f_trunk), _dot(sw, n) + _dot(sv, f)])

    first = lambda vec: tuple(c[0] for c in vec)  # noqa: E731  (joint 5 carries every segment)
    tau_free = project(n_sum, f_sum, first(n_sum), first(f_sum))
    res = dict(sw=sw, sv=sv, w=w, v=v, aw=aw, av=av, n_sum=n_sum, f_sum=f_sum, tw=tw, tv=tv, mass=mass_b,
               inertia_local=inertia_b, cols=tuple(cols_b), com=com, force=(n_f, f_f), momentum=h)
    if ball is None:
        zero = jnp.zeros((3, qa_t.shape[1]), dtype)
        return ArmForces(tau_free, jnp.zeros_like(tau_free), zero, zero), _ArmResiduals(**res, ball_velocity=None)
    ball_row = lambda vec: tuple(c[3] for c in vec)  # noqa: E731
    nb, fb, cb = ball_row(n_f), ball_row(f_f), ball_row(com)
    tau_ball = project(nb, fb, nb, fb)
    hand = lambda vec: tuple(c[6] for c in vec)  # noqa: E731
    ball_velocity = _add(hand(v), _cross(hand(w), cb))  # point velocity v + w x c (world-origin twist)
    return (ArmForces(tau_free, tau_ball, jnp.stack(cb), jnp.stack(ball_velocity)),
            _ArmResiduals(**res, ball_velocity=ball_velocity))


def _motion_cross(a, b):
    """Spatial motion cross product a x b of motions given as (w, v) pairs of 3-tuples (Featherstone eq. 2.31)."""
    return _cross(a[0], b[0]), _add(_cross(a[0], b[1]), _cross(a[1], b[0]))


def _force_cross(m, f):
    """Spatial force cross product m x* f: (w x n + v x f, w x f) for m = (w, v), f = (n, f) (eq. 2.32)."""
    return _add(_cross(m[0], f[0]), _cross(m[1], f[1])), _cross(m[0], f[1])


def _pair(m, f):
    """The scalar product of a motion (w, v) and a force (n, f): w . n + v . f."""
    return _dot(m[0], f[0]) + _dot(m[1], f[1])


def _arm_adjoint(res: _ArmResiduals, ct: ArmForces, has_ball: bool):
    """Reverse sweep of the arm pass: the cotangents (q_bar, qd_bar, qdd_bar) (7, T) of theta5..11.

    Args: res: :func:`_arm_pass`'s residuals; ct: the outputs' cotangents (an :class:`ArmForces`
    whose fields may be None for zero cotangents); has_ball: whether the ball was held.

    The analytical derivatives of recursive Newton-Euler in world (ground) coordinates
    (Carpentier & Mansard 2018, "Analytical derivatives of rigid body dynamics algorithms",
    RSS; Featherstone 2008 sec. 5.3), contracted with the cotangents so that nothing of size
    joints x joints is formed. With S_i the twist of arm joint i, (v_i, a_i) the spatial velocity
    and acceleration of body i (gravity in a), body b on frame k_b with world-origin inertia I_b,
    force f_b = I_b a_b + v_b x* I_b v_b and h_b = I_b v_b, the loss is
    L = sum_b Lambda_b . f_b + ball terms, with Lambda_k = sum_trunk taub_j S_j + sum_{j<=k} taub_j S_j
    (one Lambda per cotangent set: segments, ball). Moving joint i transports everything beyond
    it rigidly by S_i (under which each S_k . F_k beyond i is invariant), and changes the
    velocities and accelerations beyond it by dv = -u_i, da = -S_i x a_i - u_i x (v_b - v_i),
    u_i = S_i x v_i (so dv_k/dq_i = S_i x (v_k - v_i), da_k/dq_i = S_i x (a_k - a_i) - u_i x (v_k - v_i)).
    With suffix sums over the bodies beyond joint i, G_i = sum I_b Lambda_b and
    M_i = sum (v_b x* I_b Lambda_b - Lambda_b x* h_b - I_b (v_b x Lambda_b)), and F_i the forces beyond i:

      qdd_bar_i = S_i . G_i
      qd_bar_i  = S_i . (M_i + f_v) - 2 u_i . G_i
      q_bar_i   = -(S_i x Lambda_i) . F_i - (S_i x a_i - u_i x v_i) . G_i - u_i . (M_i + f_v)
                  + S_i . f_p + w_i . (vb x vbar)

    where the held ball's position cotangent pbar and velocity cotangent vbar at its centre c
    enter as the forces f_p = (c x pbar, pbar), f_v = (c x vbar, vbar) and vb = v + w x c is the
    ball's velocity (``.`` pairs a motion with a force). Vectorised over the joints and time like
    the forward pass: prefix and suffix sums are small products with triangular matrices.
    """
    dtype = res.sw[0].dtype
    n_t = res.sw[0].shape[-1]
    s = (res.sw, res.sv)
    vel = (res.w, res.v)
    acc = (res.aw, res.av)

    # Lambda_i = sum over the trunk joints and the arm joints j <= i of taub_j S_j, per cotangent set: the
    # trunk's sum plus a cumulative sum over the arm joints, per component (one fused reduction each). It
    # was one product with the (7, 12) matrix [ones | lower triangle] of the 12 products concatenated:
    # their concatenation alone cost more than these sums (value + gradient 0.62-0.68 -> 0.57-0.60 ms).
    def lam(tau_bars):
        out = []
        for tb in tau_bars:
            trunk_tb, arm_tb = tb[:N_TRUNK], tb[N_TRUNK:]
            comps = [jnp.sum(trunk_tb * t, axis=0) + jnp.cumsum(arm_tb * a, axis=0)
                     for t, a in zip(res.tw + res.tv, res.sw + res.sv)]
            out.append((tuple(comps[:3]), tuple(comps[3:])))
        return out

    tau_free_bar = ct.tau_free
    if tau_free_bar is None:
        tau_free_bar = jnp.zeros((N_JOINTS, n_t), dtype)
    use_ball = has_ball and (ct.tau_ball is not None)
    lams = lam([tau_free_bar, ct.tau_ball] if use_ball else [tau_free_bar])
    lam_free = lams[0]
    rows = list(_BODY_ROWS)
    lam_rows = lambda m, r: tuple(tuple(c[jnp.asarray(r)] for c in part) for part in m)  # noqa: E731
    lam_b = lam_rows(lam_free, rows)
    if use_ball:
        lam_ball = lams[1]
        lam_b = tuple(tuple(jnp.concatenate([a, b]) for a, b in zip(pa, pb))
                      for pa, pb in zip(lam_b, lam_rows(lam_ball, [6])))
    n_bodies = len(rows) + (1 if use_ball else 0)
    mass, inertia_local = res.mass[:n_bodies], tuple(tuple(x[:n_bodies] for x in r) for r in res.inertia_local)
    cols = tuple(tuple(x[:n_bodies] for x in c) for c in res.cols)
    com = tuple(x[:n_bodies] for x in res.com)
    mom = tuple(tuple(x[:n_bodies] for x in part) for part in res.momentum)
    body_rows = jnp.asarray(rows + ([6] if use_ball else []))
    vel_b = tuple(tuple(c[body_rows] for c in part) for part in vel)

    def inertia(m):
        return _inertia_apply(mass, com, cols, inertia_local, m[0], m[1])

    g_b = inertia(lam_b)
    r_b = inertia(_motion_cross(vel_b, lam_b))
    p_b, q_b = _force_cross(vel_b, g_b), _force_cross(lam_b, mom)
    m_b = tuple(_sub(_sub(p, q), r) for p, q, r in zip(p_b, q_b, r_b))
    beyond_rows = _BODY_ROWS + ((6,) if use_ball else ())
    sums = _beyond([c for f in (g_b, m_b) for part in f for c in part], beyond_rows)  # G_i, M_i at once
    g_sum, m_sum = (tuple(sums[0:3]), tuple(sums[3:6])), (tuple(sums[6:9]), tuple(sums[9:12]))

    u = _motion_cross(s, vel)
    sxl = _motion_cross(s, lam_free)
    q_bar = -_pair(sxl, (res.n_sum, res.f_sum))
    if use_ball:  # the ball's force is beyond every arm joint
        f_ball = tuple(tuple(c[3] for c in part) for part in res.force)
        q_bar = q_bar - _pair(_motion_cross(s, lam_ball), f_ball)
    q_bar = q_bar - _pair(_motion_cross(s, acc), g_sum) + _pair(_motion_cross(u, vel), g_sum)
    m_tot = m_sum
    if has_ball and (ct.ball_velocity is not None or ct.ball_position is not None):
        c_ball = tuple(x[3] for x in res.com)
        if ct.ball_velocity is not None:
            vbar = _rows(ct.ball_velocity)
            f_v = (_cross(c_ball, vbar), vbar)
            m_tot = tuple(_add(a, b) for a, b in zip(m_sum, f_v))
            q_bar = q_bar + _dot(res.sw, _cross(res.ball_velocity, vbar))
        if ct.ball_position is not None:
            pbar = _rows(ct.ball_position)
            q_bar = q_bar + _pair(s, (_cross(c_ball, pbar), pbar))
    q_bar = q_bar - _pair(u, m_tot)
    qd_bar = _pair(s, m_tot) - 2.0 * _pair(u, g_sum)
    qdd_bar = _pair(s, g_sum)
    return q_bar, qd_bar, qdd_bar


def _instantiate(x):
    """A cotangent with symbolic zeros replaced by zero arrays."""
    from jax.custom_derivatives import SymbolicZero

    return jax.tree.map(lambda z: jnp.zeros(z.shape, z.dtype) if isinstance(z, SymbolicZero) else z, x,
                        is_leaf=lambda z: isinstance(z, SymbolicZero))


@functools.partial(jax.custom_vjp, nondiff_argnums=(0,))
def _arm_pass_adjoint(ctx_tree, qa_t, qda_t, qdda_t, *ctx_leaves):
    """:func:`_arm_pass`'s outputs with the hand-written reverse sweep as their VJP (``ctx``: arm, trunk, ball)."""
    arm, trunk, ball = jax.tree.unflatten(ctx_tree, ctx_leaves)
    return _arm_pass(arm, trunk, qa_t, qda_t, qdda_t, ball)[0]


def _arm_pass_fwd(ctx_tree, qa_t, qda_t, qdda_t, *ctx_leaves):
    values = [x.value for x in (qa_t, qda_t, qdda_t) + ctx_leaves]
    arm, trunk, ball = jax.tree.unflatten(ctx_tree, values[3:])
    if any(x.perturbed for x in ctx_leaves):
        # The model, the trunk motion or the ball is differentiated too (e.g. a sensitivity to a ball's
        # mass): JAX's own reverse mode of the same forward pass, which covers every input.
        def f(*xs):
            a, t, b = jax.tree.unflatten(ctx_tree, xs[3:])
            return _arm_pass(a, t, xs[0], xs[1], xs[2], b)[0]

        out, vjp = jax.vjp(f, *values)
        return out, (None, vjp)
    out, res = _arm_pass(arm, trunk, *values[:3], ball)
    return out, (res, None)


def _arm_pass_bwd(ctx_tree, saved, ct):
    res, vjp = saved
    if vjp is not None:
        return tuple(vjp(_instantiate(ct)))
    from jax.custom_derivatives import SymbolicZero

    ct = ArmForces(*(None if isinstance(x, SymbolicZero) else x for x in ct))
    has_ball = res.ball_velocity is not None
    q_bar, qd_bar, qdd_bar = _arm_adjoint(res, ct, has_ball)
    return (q_bar, qd_bar, qdd_bar) + (None,) * ctx_tree.num_leaves


_arm_pass_adjoint.defvjp(_arm_pass_fwd, _arm_pass_bwd, symbolic_zeros=True)


def arm_newton_euler(arm: ArmModel, trunk: TrunkMotion, qa_t, qda_t, qdda_t, ball=None, *,
                     gradient: str | None = None) -> ArmForces:
    """Newton-Euler over the 7 arm joints on a given trunk motion, with the ball's path, time last.

    The objective's hot path. One ``lax.scan`` over joints 5..11 walks the
    frames (rotation by columns, updated elementwise: a rotation about local z
    with the precomputed cosine and sine, then the fixed D-H twist about x);
    everything else is vectorised over the joints: the velocities and
    accelerations are cumulative sums on the serial chain (Featherstone 2008
    Table 5.1, world coordinates as in :func:`newton_euler_time_last`), then
    the segment and ball forces, their sums beyond each joint and the
    projections on the joint twists, for all 12 joints. Checked against
    :func:`newton_euler_time_last` and the trace form in tests.

    Reverse mode (``gradient``, default :data:`ARM_PASS_GRADIENT`): "adjoint" differentiates
    theta5..11 with the hand-written reverse sweep :func:`_arm_adjoint` (analytical RNEA
    derivatives, Carpentier & Mansard 2018) as a ``jax.custom_vjp``; when the model, the trunk
    motion or the ball is differentiated as well, it falls back to JAX's own reverse mode for
    all inputs. A ``custom_vjp`` has no forward mode: ``jax.jvp``/``jacfwd`` of this function
    need ``gradient="autodiff"`` (JAX's transposes of the same forward pass; forward-over-reverse,
    e.g. ``jax.hessian``, works either way).

    Args:
      arm: the model; trunk: :func:`trunk_motion` of the same samples.
      qa_t [rad], qda_t [rad/s], qdda_t [rad/s^2]: theta5..11 (7, T).
      ball: the held ball or None.
      gradient: "adjoint", "autodiff" or None (:data:`ARM_PASS_GRADIENT`).
    Returns: :class:`ArmForces`.
    """
    gradient = ARM_PASS_GRADIENT if gradient is None else gradient
    if gradient not in _GRADIENTS:
        raise ValueError(f"gradient: expected one of {_GRADIENTS}, got {gradient!r}")
    if gradient == "autodiff":
        return _arm_pass(arm, trunk, qa_t, qda_t, qdda_t, ball)[0]
    leaves, tree = jax.tree.flatten((arm, trunk, ball))
    return _arm_pass_adjoint(tree, qa_t, qda_t, qdda_t, *leaves)


_METHODS = {"trace": trace_form_time_last, "rnea": newton_euler_time_last}


def inverse_dynamics(arm: ArmModel, q, qd, qdd, ball=None, *, method: str = "trace", gravity=None):
    """Generalised forces tau [N for theta0-2, N m for theta3-11] of a motion.

    Args:
      arm: the model.
      q: joint coordinates [m, rad] (12,) or (T, 12).
      qd: joint velocities [m/s, rad/s], same shape.
      qdd: joint accelerations [m/s^2, rad/s^2], same shape.
      ball: the held ball (before release), a Table 2 name ("baseball"), or
        None (after release). One ball: vmap for a batch of balls.
      method: "trace" (paper eqs. 1-3, default of this function) or "rnea"
        (recursive Newton-Euler, Featherstone 2008).
      gravity: (3,) [m/s^2], default presets.GRAVITY.
    Returns:
      tau, same shape as q. A left-handed arm (mirror image, same q) has the
      same tau as the right-handed one: mirroring preserves the Lagrangian.
      Leading batch axes (B, T, 12) are mapped over.
    Raises:
      ValueError / TypeError naming the argument (q, qd, qdd, ball, arm, method).
    """
    if method not in _METHODS:
        raise ValueError(f"method: expected one of {sorted(_METHODS)}, got {method!r}")
    arm = check_arm(arm)
    ball = as_ball(ball, allow_none=True, single=True)
    q, qd, qdd = as_coordinates(q), as_coordinates(qd, "qd", "m/s, rad/s"), as_coordinates(qdd, "qdd", "m/s^2, rad/s^2")
    if not q.shape == qd.shape == qdd.shape:
        raise ValueError(f"q, qd, qdd: expected equal shapes (12,) or (T, 12), got {q.shape}, {qd.shape}, {qdd.shape}")
    if q.ndim > 2:
        return jax.vmap(lambda a, b, c: inverse_dynamics(arm, a, b, c, ball, method=method, gravity=gravity))(q, qd, qdd)
    q_t, timed = _as_time_last(q)
    qd_t, _ = _as_time_last(qd)
    qdd_t, _ = _as_time_last(qdd)
    if not (q_t.shape == qd_t.shape == qdd_t.shape) or q_t.shape[0] != 12:
        raise ValueError(
            f"q, qd, qdd: expected equal shapes (12,) or (T, 12), got {jnp.shape(q)}, {jnp.shape(qd)}, {jnp.shape(qdd)}"
        )
    tau = _METHODS[method](arm, q_t, qd_t, qdd_t, ball, gravity)
    return tau.T if timed else tau[:, 0]


def mass_matrix(arm: ArmModel, q, ball=None, *, method: str = "trace"):
    """Joint-space mass matrix M(q) (12, 12) [kg, kg m, kg m^2] at one pose q (12,).

    tau is linear in qdd with slope M (no gravity, zero velocity), so M is its
    Jacobian with respect to qdd.
    """
    q = as_coordinates(q)
    if q.ndim != 1:
        raise ValueError(f"q: expected one pose of shape (12,) [m, rad], got shape {q.shape}")
    zero = jnp.zeros_like(q)
    f = lambda a: inverse_dynamics(arm, q, zero, a, ball, method=method, gravity=jnp.zeros(3, dtype=q.dtype))  # noqa: E731
    return jax.jacfwd(f)(zero)


def energy(arm: ArmModel, q, qd, ball=None, gravity=None):
    """Kinetic and potential energy (T_kin, V) [J] of the segments (and held ball).

    T_kin = sum_j 1/2 tr(dT_j/dt J_j dT_j/dt^T), V = -sum_j g^T T_j J_j e4
    (paper's pseudo-inertia form). Args (12,) or (T, 12). Used as a test
    reference (energy balance tau . qd = dE/dt).
    """
    arm, ball = check_arm(arm), as_ball(ball, allow_none=True, single=True)
    q, qd = as_coordinates(q), as_coordinates(qd, "qd", "m/s, rad/s")
    if q.shape != qd.shape or q.ndim > 2:
        raise ValueError(f"q, qd: expected equal shapes (12,) or (T, 12), got {q.shape}, {qd.shape}")
    q_t, timed = _as_time_last(q)
    qd_t, _ = _as_time_last(qd)
    dtype = q_t.dtype

    def tf(qq):
        c = chain(arm, qq)
        n_t = qq.shape[1]
        bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], dtype=dtype)[None, :, None], (1, 4, n_t))
        return jnp.stack([
            jnp.concatenate([jnp.concatenate([c.rot[n], c.pos[n][:, None, :]], axis=1), bottom], axis=0)
            for n in BODY_FRAMES
        ])

    t, td = jax.jvp(tf, (q_t,), (qd_t,))
    js = body_pseudo_inertias(arm, ball).astype(dtype)
    kin = 0.5 * jnp.einsum("bijt,bjk,bikt->t", td, js, td)
    g = jnp.concatenate([_gravity(dtype, gravity), jnp.zeros(1, dtype=dtype)])
    pot = -jnp.einsum("i,bijt,bj->t", g, t, js[:, :, 3])
    return (kin, pot) if timed else (kin[0], pot[0])
