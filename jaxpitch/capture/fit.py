"""Inverse kinematics: the 12-DOF chain fitted to joint centres, Levenberg-Marquardt with staged starts (JAX).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import kinematics
from jaxpitch.capture.common import (
    DEFAULT_PRONATION, DEFAULT_WEIGHTS, FACING_MIN_COS, FACING_WEIGHT, JOINT_CENTRES, LIMIT_WEIGHT,
    EPICONDYLE_WEIGHT, PRONATION_PRIOR_WEIGHT, THORAX_WEIGHT, _LIMIT_HI, _LIMIT_LO, _REVOLUTE,
)
from jaxpitch.capture.scaling import trunk_rotations
from jaxpitch.model import PRISMATIC, ArmModel


# ---------------------------------------------------------------------------
# Inverse kinematics (JAX)
# ---------------------------------------------------------------------------
def _frames_rh(arm, q):
    """World rotations, origins, joint axes and axis points of frames 0..11 for one q (12,).

    :func:`jaxpitch.kinematics.chain` (right-handed) on a single pose: rot (12, 3, 3),
    pos (12, 3), the world axis w_i of joint i (12, 3) and the origin of frame i-1 on it
    (12, 3).
    """
    c = kinematics.chain(arm, q[:, None])
    return c.rot[..., 0], c.pos[..., 0], c.axis[..., 0], c.axis_point[..., 0]


#: Last joint that moves each joint centre (hip: theta2, shoulder: theta4, elbow: theta7, wrist, hand: theta11).
_LAST_JOINT = (2, 4, 7, 11, 11)
_DEPENDS = np.array([[1.0 if i <= last else 0.0 for i in range(12)] for last in _LAST_JOINT])


def _points_rh(arm, hand_point, q):
    """Right-handed hip, shoulder, elbow, wrist, hand point (5, 3) for one q (12,)."""
    rot, pos, _, _ = _frames_rh(arm, q)
    return jnp.stack([pos[2], pos[4], pos[7], pos[11], pos[11] + rot[11] @ hand_point])


def _points_and_jacobian(arm, hand_point, q):
    """Joint centres (5, 3) and their Jacobian d p / d q (5, 3, 12), geometrically.

    Joint i moves along / rotates about its world axis w_i through the origin
    o_i of frame i-1: column i of a point p is w_i (prismatic) or w_i x (p - o_i)
    (revolute), zero for points proximal to the joint.
    """
    rot, pos, w, o = _frames_rh(arm, q)
    pts = jnp.stack([pos[2], pos[4], pos[7], pos[11], pos[11] + rot[11] @ hand_point])
    pris = jnp.asarray(PRISMATIC, q.dtype)[None, :, None]
    cols = pris * w[None] + (1.0 - pris) * jnp.cross(w[None], pts[:, None, :] - o[None])  # (5, 12, 3)
    jac = cols * jnp.asarray(_DEPENDS, q.dtype)[:, :, None]
    return pts, jnp.swapaxes(jac, 1, 2)


def _trunk_y(arm, q):
    """The trunk's lateral (+y, glove-side) axis in the world (3,) for one q (12,)."""
    return _frames_rh(arm, q)[0][4][:, 1]


def _elbow_axis(arm, q):
    """The world axis of the elbow's flexion joint (theta8) (3,) for one q (12,)."""
    return _frames_rh(arm, q)[2][8]


def _wrap_angle(x):
    return jnp.arctan2(jnp.sin(x), jnp.cos(x))


def _lm(arm, hand_point, meas, wpts, pron, mask, q0, n_iter, facing=None, thorax=None, elbow=None):
    """Levenberg-Marquardt on one frame: min |w (p(q) - meas)|^2 + (w_p (q9 - pron))^2 [+ facing, thorax, elbow].

    With ``thorax`` (theta3, theta4 of the captured thorax (2,), :func:`trunk_rotations`, and a
    flag (3,): [theta3, theta4, 1], or zeros), the residual also holds THORAX_WEIGHT (theta3 -
    theta3_thorax, theta4 - theta4_thorax), wrapped: the trunk's two rotations follow the thorax
    and the translations place the shoulder. With ``elbow`` (the unit medial -> lateral
    epicondyle axis times the model's sense of theta8's axis (3,), or zeros), EPICONDYLE_WEIGHT
    (w8(q) - elbow) sets the humerus's rotation about its long axis from the epicondyles, which
    the joint centres leave ill-determined when the elbow is nearly straight.

    With ``facing`` (a unit vector towards the captured glove shoulder, or zeros),
    hinges at the joint limits of theta5-8 (LIMIT_WEIGHT, RANGE_WARNING_DEG outside the
    ranges) keep the arm anatomical where the data allow it; the residual also holds
    FACING_WEIGHT min(y_trunk(q) . facing - FACING_MIN_COS, 0):
    a hinge that leaves every fit whose trunk faces the captured glove side alone and
    pushes one that turns away back onto the anatomical trunk branch (the joint centres
    alone cannot tell the branches apart near theta4 = 0).

    Only coordinates with mask = 1 move. Marquardt's scaling of the damping;
    a step is accepted when the cost falls (mu / 3), else rejected (mu x 4).
    One residual + Jacobian evaluation per iteration (at the trial point).
    Returns (q, cost).
    """
    prior_row = jnp.zeros(12, q0.dtype).at[9].set(PRONATION_PRIOR_WEIGHT)
    eye = jnp.eye(12, dtype=q0.dtype)
    if facing is None:
        facing = jnp.zeros(3, q0.dtype)
    wf = FACING_WEIGHT * (jnp.linalg.norm(facing) > 0)
    if thorax is None:
        thorax = jnp.zeros(3, q0.dtype)
    if elbow is None:
        elbow = jnp.zeros(3, q0.dtype)
    wt = THORAX_WEIGHT * thorax[2]
    we = EPICONDYLE_WEIGHT * (jnp.linalg.norm(elbow) > 0)
    trunk_rows = wt * jnp.zeros((2, 12), q0.dtype).at[0, 3].set(1.0).at[1, 4].set(1.0)

    def evaluate(q):
        p, jp = _points_and_jacobian(arm, hand_point, q)
        cos = jnp.dot(_trunk_y(arm, q), facing)
        dcos = jax.grad(lambda qq: jnp.dot(_trunk_y(arm, qq), facing))(q)  # (12,)
        away = cos < FACING_MIN_COS  # a hinge: no pull at all while the trunk faces the captured side
        rf = wf * jnp.where(away, cos - FACING_MIN_COS, 0.0)
        below, above = q[5:9] < _LIMIT_LO, q[5:9] > _LIMIT_HI  # joint limits (+- RANGE_WARNING_DEG), hinged
        rl = LIMIT_WEIGHT * (jnp.where(below, q[5:9] - _LIMIT_LO, 0.0) + jnp.where(above, q[5:9] - _LIMIT_HI, 0.0))
        jl = LIMIT_WEIGHT * jnp.zeros((4, 12), q.dtype).at[jnp.arange(4), jnp.arange(5, 9)].set(
            jnp.where(below | above, 1.0, 0.0))
        rt = wt * _wrap_angle(q[3:5] - thorax[:2])
        re = we * (_elbow_axis(arm, q) - elbow)
        je = we * jax.jacfwd(lambda qq: _elbow_axis(arm, qq))(q)  # (3, 12)
        r = jnp.concatenate([((p - meas) * wpts[:, None]).reshape(-1), (PRONATION_PRIOR_WEIGHT * (q[9] - pron))[None],
                             rf[None], rl, rt, re])
        jac = jnp.concatenate([(jp * wpts[:, None, None]).reshape(15, 12), prior_row[None],
                               (wf * jnp.where(away, dcos, 0.0))[None], jl, trunk_rows, je], axis=0)
        jac = jac * mask[None, :]
        return 0.5 * jnp.dot(r, r), jac.T @ jac, jac.T @ r

    def body(_, s):
        q, mu, cost, h, g, qt = s
        ct, ht, gt = evaluate(qt)
        ok = ct < cost
        q, cost = jnp.where(ok, qt, q), jnp.where(ok, ct, cost)
        h, g = jnp.where(ok, ht, h), jnp.where(ok, gt, g)
        mu = jnp.where(ok, mu / 3.0, mu * 4.0)
        a = h + mu * (jnp.diag(jnp.diag(h)) + 1e-9 * eye) + jnp.diag(1.0 - mask)
        return q, mu, cost, h, g, q - jnp.linalg.solve(a, g) * mask

    c0, h0, g0 = evaluate(q0)
    mu0 = jnp.asarray(1e-3, q0.dtype)
    a0 = h0 + mu0 * (jnp.diag(jnp.diag(h0)) + 1e-9 * eye) + jnp.diag(1.0 - mask)
    state = (q0, mu0, c0, h0, g0, q0 - jnp.linalg.solve(a0, g0) * mask)
    q, _, cost, _, _, _ = jax.lax.fori_loop(0, n_iter, body, state)
    return q, cost


# Anatomical ranges, used only to choose between equally good branches [rad]:
# trunk tilt, horizontal adduction, abduction >= 0, elbow flexion >= 0, wrist.
_RANGES = {4: (-1.6, 1.6), 5: (-2.6, 2.6), 6: (0.0, math.pi), 8: (0.0, 2.9), 10: (-1.2, 1.2), 11: (-1.7, 1.7)}


def _range_penalty(q):
    p = 0.0
    for i, (lo, hi) in _RANGES.items():
        p = p + jnp.maximum(lo - q[i], 0.0) ** 2 + jnp.maximum(q[i] - hi, 0.0) ** 2
    return p


def _wrap(q):
    return q.at[3:].set(jnp.mod(q[3:] + jnp.pi, 2 * jnp.pi) - jnp.pi)


def _stage_tables():
    """Multi-start stages of the first frame (numpy, float64).

    Each stage: which joint centres count (5,), which coordinates move (12,),
    which are reset from the start grid (12,), the start grid (K, 12) (K = 192,
    shorter grids repeated) and whether the trunk-facing rule breaks ties.
    1: trunk (hip, shoulder; theta3 x theta4 starts); 2: arm (+ elbow, wrist;
    theta5-8); 3: wrist (+ hand; theta10, theta11); 4: everything, from the best.
    """
    k = 192

    def grid(cols, *axes):
        mesh = np.meshgrid(*axes, indexing="ij")
        g = np.zeros((mesh[0].size, 12))
        for c, m in zip(cols, mesh):
            g[:, c] = m.ravel()
        return np.resize(g, (k, 12))

    def sel(idx):
        v = np.zeros(12)
        v[list(idx)] = 1.0
        return v

    stages = [
        ([1, 1, 0, 0, 0], sel(range(5)), sel([3, 4]),
         grid([3, 4], np.linspace(-np.pi, np.pi, 8, endpoint=False), [-0.7, 0.0, 0.7]), 1.0),
        ([1, 1, 1, 1, 0], sel(range(5, 9)), sel(range(5, 9)),
         grid([5, 6, 7, 8], [-1.8, -0.6, 0.6, 1.8], [0.4, 1.2, 2.0, 2.8], [-2.4, -0.8, 0.8, 2.4], [0.4, 1.5, 2.5]), 0.0),
        ([1, 1, 1, 1, 1], sel([10, 11]), sel([10, 11]), grid([10, 11], [-0.6, 0.0, 0.6], [-1.0, 0.0, 1.0]), 0.0),
        ([1, 1, 1, 1, 1], np.ones(12), np.zeros(12), np.zeros((k, 12)), 0.0),
    ]
    return tuple(np.array([s[i] for s in stages], dtype=float) for i in range(5))


_STAGES = _stage_tables()


def _first_frame(arm, hand_point, meas, weights, pron, facing, thorax, elbow):
    """Multi-start fit of one frame (vmapped), in the stages of :func:`_stage_tables`."""
    dtype = meas.dtype
    wpts, masks, resets, grids, facing_w = (jnp.asarray(a, dtype) for a in _STAGES)
    wpts = wpts * weights[None]
    lm = jax.vmap(lambda *a: _lm(*a[:-2], thorax=a[-2], elbow=a[-1]),
                  in_axes=(None, None, None, None, None, None, 0, None, None, None, None))
    q_init = jnp.zeros(12, dtype).at[:3].set(meas[0]).at[9].set(pron)

    def stage(i, q):
        starts = jnp.where(resets[i][None] > 0, grids[i], q[None])
        qs, cs = lm(arm, hand_point, meas, wpts[i], pron, masks[i], starts, 40, None, thorax, elbow)
        trunk_y = jax.vmap(lambda qq: _frames_rh(arm, qq)[0][4][:, 1])(qs)
        secondary = jax.vmap(_range_penalty)(qs) - facing_w[i] * (trunk_y @ facing)
        cmin = jnp.min(cs)
        tie = cs <= cmin + 1e-7 + 1e-3 * cmin  # equally good branches: the rule decides
        return qs[jnp.argmin(jnp.where(tie, secondary, jnp.inf))]

    return _wrap(jax.lax.fori_loop(0, 4, stage, q_init))


@jax.jit
def _fit_sequence(arm, hand_point, meas, weights, pron, facing, has_facing, thorax, elbow):
    """IK of every frame (N, 5, 3) -> (q (N, 12), cost (N,)), continuous in time.

    Frame 0 by the vmapped multi-start; then a ``lax.scan`` warm-starts each
    frame from the linear extrapolation of the two before, so the solution
    follows one branch. 10 LM iterations per frame converge (on OBP 1031_2 the
    summed cost changes by < 1e-10 m^2 from 10 to 20 iterations, so no
    further polish is done).
    """
    ones_m = jnp.ones(12, meas.dtype)
    q0 = _first_frame(arm, hand_point, meas[0], weights, pron, facing[0], thorax[0], elbow[0])

    def step(carry, xs):
        m, f, th, el = xs
        q1, q2 = carry
        q, cost = _lm(arm, hand_point, m, weights, pron, ones_m, 2.0 * q1 - q2, 10, f * has_facing, th, el)
        return (q, q1), (q, cost)

    _, out = jax.lax.scan(step, (q0, q0), (meas, facing, thorax, elbow))
    return out


def fit_joint_centres(arm: ArmModel, hand_point, points, *, pronation: float = DEFAULT_PRONATION,
                      weights=None, facing=None, thorax=None, epicondyles=None) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares inverse kinematics of the 12-DOF chain to joint centres.

    Minimises, frame by frame, sum_j (w_j |p_j(q) - m_j|)^2 + (0.01 m/rad (q9 - pronation))^2
    (see the module docstring for what is identifiable).

    Args:
      arm: the model (its handedness is ignored: points must be right-handed,
        i.e. mirrored for a left-hander).
      hand_point: the point of frame 11 matched to the hand centre [m] (3,).
      points: (N, 5, 3) [m] hip, shoulder, elbow, wrist, hand per frame.
      pronation: theta9 held by the prior [rad] (unobservable, see module doc).
      weights: joint centre -> weight (missing ones: 1); None: ``DEFAULT_WEIGHTS``.
      facing: the captured glove-side (opposite) shoulder, (N, 3) per frame [m]:
        the trunk's left (+y) axis is pulled weakly towards it in every frame
        (FACING_WEIGHT), which keeps the fit on the anatomical trunk branch; or
        one point (3,) used only to choose the branch at frame 0; None: world
        +x at frame 0 (the glove side leads towards the target early in the pitch).
      thorax: the captured thorax's glove-side and long axes per frame (N, 2, 3), unit vectors
        (:func:`jaxpitch.capture.readers.thorax_axes`): theta3, theta4 follow the closest heading
        and forward tilt (:func:`jaxpitch.capture.scaling.trunk_rotations`, ``THORAX_WEIGHT``);
        None: the trunk is placed by the hip and shoulder alone.
      epicondyles: the medial -> lateral epicondyle direction per frame (N, 3) (right-handed):
        the elbow's flexion axis is pulled onto it (``EPICONDYLE_WEIGHT``); None: not used.
    Returns:
      (q (N, 12) [m, rad] with revolute angles unwrapped (continuous in time),
      cost per frame (N,) [m^2]).
    """
    dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
    pts = jnp.asarray(points, dtype=dtype)
    if pts.ndim != 3 or pts.shape[1:] != (5, 3) or pts.shape[0] < 1:
        raise ValueError(f"points: expected shape (N, 5, 3), got {pts.shape}")
    w = DEFAULT_WEIGHTS if weights is None else {**{k: 1.0 for k in JOINT_CENTRES}, **weights}
    unknown = set(w) - set(JOINT_CENTRES)
    if unknown:
        raise ValueError(f"weights: unknown joint centres {sorted(unknown)}; expected {JOINT_CENTRES}")
    wv = jnp.asarray([float(w[k]) for k in JOINT_CENTRES], dtype)
    arm_r = jax.tree_util.tree_map(lambda x: jnp.asarray(x, dtype), dataclasses.replace(arm, handedness="right"))
    if facing is None:
        u = jnp.broadcast_to(jnp.array([1.0, 0.0, 0.0], dtype), (pts.shape[0], 3))
        has = jnp.asarray(0.0, dtype)
    else:
        f = jnp.asarray(facing, dtype)
        f = jnp.broadcast_to(f, (pts.shape[0], 3)) if f.ndim == 1 else f
        u = f - pts[:, 1]
        u = u / jnp.linalg.norm(u, axis=-1, keepdims=True)
        has = jnp.asarray(1.0 if f.ndim == 2 and np.asarray(facing).ndim == 2 else 0.0, dtype)
    n = pts.shape[0]
    th = np.zeros((n, 3))
    if thorax is not None:
        if np.shape(thorax) != (n, 2, 3):
            raise ValueError(f"thorax: expected shape ({n}, 2, 3) (per frame the unit glove-side and long axes), "
                             f"got {np.shape(thorax)}")
        th[:, :2], th[:, 2] = trunk_rotations(np.asarray(thorax, float)), 1.0
    el = np.zeros((n, 3))
    if epicondyles is not None:
        e = np.asarray(epicondyles, float)
        if e.shape != (n, 3):
            raise ValueError(f"epicondyles: expected shape ({n}, 3) (per frame the medial -> lateral direction), "
                             f"got {e.shape}")
        el = elbow_axis_sense(arm_r) * e / np.linalg.norm(e, axis=-1, keepdims=True)
    q, cost = _fit_sequence(arm_r, jnp.asarray(hand_point, dtype), pts, wv, jnp.asarray(pronation, dtype), u, has,
                            jnp.asarray(th, dtype), jnp.asarray(el, dtype))
    q = np.array(q)
    q[:, _REVOLUTE] = np.unwrap(q[:, _REVOLUTE], axis=0)
    return q, np.asarray(cost)


def elbow_axis_sense(arm: ArmModel) -> float:
    """+1 if the model's theta8 axis points medial -> lateral (towards the lateral epicondyle), else -1.

    For a right arm with the elbow flexed the lateral side is humerus (distal) x forearm (distal);
    the model's D-H axis of theta8 has a fixed sense along it, read here at 90 deg elbow flexion.
    """
    q = jnp.zeros(12).at[8].set(jnp.pi / 2).at[6].set(0.3)
    rot, pos, w, _ = _frames_rh(arm, q)
    humerus, fore = pos[7] - pos[4], pos[11] - pos[7]
    return float(jnp.sign(jnp.dot(w[8], jnp.cross(humerus, fore))))


def model_points(arm: ArmModel, hand_point, q) -> dict:
    """Joint centre -> (N, 3) [m] of the model at q (N, 12), mirrored for a left arm."""
    out = _model_points_jit(arm, jnp.asarray(hand_point), jnp.asarray(q))
    return {k: np.asarray(v) for k, v in out.items()}


@jax.jit
def _model_points_jit(arm, hand_point, q):
    pose = kinematics.forward_kinematics(arm, q)
    r11 = pose.transforms[:, 11, :3, :3]
    hp = jnp.asarray(hand_point, r11.dtype)
    if arm.mirrored:  # T' = S T S: the local point maps through S too
        hp = hp * jnp.array([1.0, -1.0, 1.0], r11.dtype)
    hand = pose.wrist + jnp.einsum("tij,j->ti", r11, hp)
    return {"hip": pose.hip, "shoulder": pose.shoulder, "elbow": pose.elbow, "wrist": pose.wrist, "hand": hand}
