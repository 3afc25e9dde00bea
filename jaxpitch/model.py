"""The 12-DOF throwing-arm model of the paper (section 2, Figure 2, Table 1).

An :class:`ArmModel` is a frozen pytree of constants: the joint structure (static),
the Denavit-Hartenberg table of the 7 arm joints, the trunk offset and the three
rigid segments (humerus on frame 7, forearm on frame 9, hand on frame 11). Physics
functions take it as their first argument (``f(arm, q, ...)``); nothing here
holds state.

Joint chain (``A_i = M_i(theta_i) F_i``, ``T_i = A_0 A_1 ... A_i``):

==== ========================================== ===========================
 i    motion ``M_i``                             fixed part ``F_i``
==== ========================================== ===========================
 0    translation along world x by theta0 [m]    identity
 1    translation along world y by theta1 [m]    identity
 2    translation along world z by theta2 [m]    identity
 3    rotation about local z by theta3 [rad]     identity
 4    rotation about local y by theta4 [rad]     trunk offset (hip -> shoulder)
 5-11 rotation about local z by theta_i          D-H: Rz(off) Tz(d) Tx(a) Rx(alpha)
==== ========================================== ===========================

The origin of frames 0-3 is the hip joint on the side opposite the throwing arm
(paper, "Mathematical Model"); frames 4-6 sit at the shoulder, 7-8 at the elbow,
9-11 at the wrist. Zero pose (right hand): trunk upright facing +x, arm hanging,
elbow straight, palm facing +x (forwards). Positive directions: theta5 horizontal
adduction, theta6 abduction, theta7 external rotation, theta8 elbow flexion,
theta9 pronation, theta10 ulnar deviation, theta11 wrist extension (the signs of
the OpenBiomechanics conventions where they overlap). See docs/model.md.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.checks import FieldSpec, check_fields, require_float64, validated_pytree

N_JOINTS = 12
#: Joints 0-4 move the shoulder (3 translations, 2 trunk rotations); joints 5-11 are the
#: arm's D-H joints, the ones the optimiser moves. Every module reads the split from here.
N_TRUNK = 5
N_ARM = N_JOINTS - N_TRUNK
TRUNK = slice(0, N_TRUNK)
ARM = slice(N_TRUNK, N_JOINTS)
#: Frames carrying the humerus, forearm and hand (paper eq. 1: T_7, T_9, T_11).
BODY_FRAMES = (7, 9, 11)
BODY_NAMES = ("humerus", "forearm", "hand")
#: Joint names, index = position in q.
JOINT_NAMES = (
    "pelvis_tx", "pelvis_ty", "pelvis_tz", "trunk_rot_z", "trunk_rot_y",
    "shoulder_horizontal_adduction", "shoulder_abduction", "shoulder_external_rotation",
    "elbow_flexion", "forearm_pronation", "wrist_ulnar_deviation", "wrist_extension",
)
#: Index of each joint in q, by name.
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
#: Coordinate names theta0..theta11 (file columns, exported joint names).
COORDINATE_NAMES = tuple(f"theta{i}" for i in range(N_JOINTS))
#: 1 for prismatic joints (theta0-theta2), 0 for revolute ones.
PRISMATIC = (1, 1, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0)
#: Joint axis of M_i in frame i-1 (before the motion): world x, y, z for the
#: translations, local z and y for theta3, theta4, local z for the D-H joints.
AXES = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 1), (0, 1, 0)) + ((0, 0, 1),) * 7

# Denavit-Hartenberg angles of joints 5..11 (offset, alpha) [rad]. They were
# chosen so that at the zero pose the joint axes are, in the trunk frame
# (x forwards, y left, z up, right arm): 5 +z, 6 -x, 7 -z (humerus, distal),
# 8 -y, 9 +z (forearm, proximal), 10 +x, 11 +y, and frame 11 has x distal along
# the hand, z normal to the palm (the frame of Table 1's hand tensor).
_H = math.pi / 2
DH_OFFSET = (_H, 0.0, _H, 0.0, _H, _H, math.pi)
DH_ALPHA = (-_H, -_H, -_H, -_H, _H, _H, _H)


def _segment_frame_in_world_zero_pose() -> np.ndarray:
    """Rotation of the Table-1 segment frame at the zero pose (columns x, y, z).

    x along the segment pointing distally (world -z when the arm hangs), z
    anterior (normal to the palm, world +x), y = z cross x (world +y). The
    minimum-moment axis of the forearm and hand tensors (Hxx) is then their long
    axis, as for slender segments; see docs/model.md for the humerus.
    """
    return np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _inertia_matrix(entries) -> np.ndarray:
    """3x3 symmetric inertia matrix from (Hxx, Hyy, Hzz, Hxy, Hyz, Hxz) [kg m^2]."""
    xx, yy, zz, xy, yz, xz = entries
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], dtype=float)


@dataclasses.dataclass(frozen=True)
class ArmModel:
    """Constants of the 12-DOF arm: geometry, D-H table, segments (a frozen pytree).

    Attributes:
      trunk_offset: opposite hip -> throwing shoulder in frame 4 before the
        D-H joints [m] (3,).
      dh: Denavit-Hartenberg rows of joints 5..11: (a [m], alpha [rad], d [m],
        theta offset [rad]) (7, 4); standard D-H, A = Rz(theta + off) Tz(d)
        Tx(a) Rx(alpha) (Spong, Hutchinson & Vidyasagar 2006, eq. 3.10).
      masses: humerus, forearm, hand [kg] (3,) (paper Table 1).
      coms: centre of mass of each segment in its frame 7, 9, 11 [m] (3, 3).
      inertias: inertia matrix about the centre of mass in frames 7, 9, 11
        [kg m^2] (3, 3, 3) (Table 1 rotated from the segment frame).
      hand_end: hand end point (middle fingertip) in frame 11 [m] (3,).
      grip_point: point on the palm surface under the ball centre, frame 11 [m] (3,).
      palm_normal: unit outward normal of the palm in frame 11 (3,).
      ball_axes: rotation from the ball frame to frame 11 (3, 3).
      stature: body height the lengths are scaled to [m] ().
      handedness: "right" or "left" (static); a left arm is the mirror image of
        the right one in the world x-z plane, with the same q.
    """

    trunk_offset: jax.Array
    dh: jax.Array
    masses: jax.Array
    coms: jax.Array
    inertias: jax.Array
    hand_end: jax.Array
    grip_point: jax.Array
    palm_normal: jax.Array
    ball_axes: jax.Array
    stature: jax.Array
    handedness: str = dataclasses.field(default="right", metadata=dict(static=True))

    def __post_init__(self):
        """Check every field (see :mod:`jaxpitch.checks`): ValueError naming ``ArmModel.<field>`` and its unit."""
        check_fields(self, _ARM_FIELD_SPECS)
        if self.handedness not in ("right", "left"):
            raise ValueError(f"ArmModel.handedness: expected 'right' or 'left', got {self.handedness!r}")

    @property
    def mirrored(self) -> bool:
        """True for a left-handed thrower (outputs mirrored in the x-z plane)."""
        return self.handedness == "left"


#: What each field of :class:`ArmModel` must hold (one arm; a batch adds leading axes alike).
_ARM_FIELD_SPECS = {
    "trunk_offset": FieldSpec("m", (3,), "any", "hip-to-shoulder offset"),
    "dh": FieldSpec("m, rad", (N_ARM, 4), "any", "Denavit-Hartenberg table (a, alpha, d, offset)"),
    "masses": FieldSpec("kg", (len(BODY_FRAMES),), "positive", "segment mass"),
    "coms": FieldSpec("m", (len(BODY_FRAMES), 3), "any", "centre of mass"),
    "inertias": FieldSpec("kg m^2", (len(BODY_FRAMES), 3, 3), "any", "inertia matrix"),
    "hand_end": FieldSpec("m", (3,), "any", "hand end point"),
    "grip_point": FieldSpec("m", (3,), "any", "grip point"),
    "palm_normal": FieldSpec("-", (3,), "any", "palm normal"),
    "ball_axes": FieldSpec("-", (3, 3), "any", "ball-frame rotation"),
    "stature": FieldSpec("m", (), "positive", "stature"),
}
validated_pytree(tuple(_ARM_FIELD_SPECS), ("handedness",))(ArmModel)


def dh_transform(a, alpha, d, theta):
    """Standard D-H link transform Rz(theta) Tz(d) Tx(a) Rx(alpha) (4, 4).

    Args: a [m], alpha [rad], d [m], theta [rad] (scalars).
    Source: Spong, Hutchinson & Vidyasagar (2006) Robot Modeling and Control, eq. 3.10.
    """
    ct, st, ca, sa = jnp.cos(theta), jnp.sin(theta), jnp.cos(alpha), jnp.sin(alpha)
    zero, one = jnp.zeros_like(ct), jnp.ones_like(ct)
    return jnp.stack([
        jnp.stack([ct, -st * ca, st * sa, a * ct]),
        jnp.stack([st, ct * ca, -ct * sa, a * st]),
        jnp.stack([zero, sa, ca, d * one]),
        jnp.stack([zero, zero, zero, one]),
    ])


def fixed_transforms(arm: ArmModel) -> jax.Array:
    """The fixed parts F_i of the 12 joint transforms A_i = M_i(q_i) F_i (12, 4, 4).

    Differentiable in the model's lengths (so a subject scaling can be fitted).
    """
    eye = jnp.eye(4, dtype=arm.dh.dtype)
    trunk = eye.at[:3, 3].set(arm.trunk_offset)
    dh = jax.vmap(dh_transform)(arm.dh[:, 0], arm.dh[:, 1], arm.dh[:, 2], arm.dh[:, 3])
    return jnp.concatenate([jnp.broadcast_to(eye, (4, 4, 4)), trunk[None], dh], axis=0)


def _zero_pose_rotations(dh: np.ndarray) -> list[np.ndarray]:
    """World rotation of frames 4..11 at the zero pose (numpy float64, construction only).

    The rotation part of :func:`dh_transform`, Rz(theta) Rx(alpha), in numpy so
    that it is float64 whatever JAX's settings.
    """
    rots = [np.eye(3)]
    for _a, alpha, _d, off in dh:
        ct, st, ca, sa = math.cos(off), math.sin(off), math.cos(alpha), math.sin(alpha)
        rots.append(rots[-1] @ np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]]))
    return rots  # index 0 -> frame 4, index k -> frame 4 + k


def default_arm(stature: float = presets.DE_LEVA_STATURE, handedness: str = "right") -> ArmModel:
    """The paper's arm: Table 1 masses and inertias, de Leva lengths scaled to ``stature``.

    Args:
      stature: body height [m]; segment lengths scale with stature / 1.741 m
        (de Leva 1996 reference male) and the trunk with Drillis & Contini's
        fractions of stature. Masses and inertias stay those of Table 1.
      handedness: "right" (default) or "left" (mirror image, same q).
    Raises:
      ValueError: non-positive or non-finite stature, unknown handedness.
      jaxpitch.checks.Float64Error: JAX's float64 is off (the message says how to enable it).
    """
    require_float64("default_arm")
    try:
        ok = np.ndim(stature) == 0 and not isinstance(stature, (bool, np.bool_, str)) and math.isfinite(float(stature))
    except (TypeError, ValueError):
        ok = False
    if not ok or float(stature) <= 0:
        raise ValueError(f"stature: expected a positive finite height in m, got {stature!r}")
    stature = float(stature)
    if handedness not in ("right", "left"):
        raise ValueError(f"handedness: expected 'right' or 'left', got {handedness!r}")
    s = stature / presets.DE_LEVA_STATURE
    lu, lf, lh = presets.UPPER_ARM_LENGTH * s, presets.FOREARM_LENGTH * s, presets.HAND_LENGTH * s
    # D-H rows (a, alpha, d, offset). The humerus runs along z6 (distal) so
    # d7 = +L_upper; the forearm along z8, which points proximally, so d9 = -L_fore.
    d = (0.0, 0.0, lu, 0.0, -lf, 0.0, 0.0)
    dh = np.array([(0.0, al, di, off) for al, di, off in zip(DH_ALPHA, d, DH_OFFSET)])
    # Opposite (left) hip -> right shoulder, trunk frame x forwards, y left, z up.
    lateral = -(presets.SHOULDER_WIDTH_FRACTION + presets.HIP_WIDTH_FRACTION) / 2 * stature
    vertical = (presets.SHOULDER_HEIGHT_FRACTION - presets.HIP_HEIGHT_FRACTION) * stature
    trunk_offset = np.array([0.0, lateral, vertical])

    rots = _zero_pose_rotations(dh)
    seg_world = _segment_frame_in_world_zero_pose()
    down = np.array([0.0, 0.0, -1.0])  # distal direction of every segment at zero pose
    table = (
        (presets.HUMERUS_MASS, presets.HUMERUS_INERTIA, 7, lu, presets.UPPER_ARM_COM_FRACTION),
        (presets.FOREARM_MASS, presets.FOREARM_INERTIA, 9, lf, presets.FOREARM_COM_FRACTION),
        (presets.HAND_MASS, presets.HAND_INERTIA, 11, lh, presets.HAND_COM_FRACTION),
    )
    masses, coms, inertias = [], [], []
    for mass, entries, frame, length, frac in table:
        r = rots[frame - 4]
        # Frames 7 and 9 sit at the distal joint of their segment; frame 11 at the wrist
        # (the hand's proximal end).
        com_world = down * (frac - 1.0) * length if frame in (7, 9) else down * frac * length
        # All zero-pose angles are multiples of 90 deg: the alignment is a signed
        # permutation, snapped to exact integers to keep Table 1 digits exact.
        seg_in_frame = np.round(r.T @ seg_world)
        assert np.allclose(seg_in_frame, r.T @ seg_world, atol=1e-12)
        masses.append(mass)
        coms.append(r.T @ com_world)
        inertias.append(seg_in_frame @ _inertia_matrix(entries) @ seg_in_frame.T)
    r11 = rots[7]
    hand_end = r11.T @ (down * presets.HAND_END_FRACTION_OF_STATURE * stature)
    palm_normal = r11.T @ np.array([1.0, 0.0, 0.0])
    grip_point = r11.T @ (down * presets.BALL_GRIP_FRACTION * lh) + palm_normal * presets.PALM_HALF_THICKNESS
    # Ball frame: its y axis (an American football's long axis, Table 2) along the
    # hand's radial-ulnar axis (world y at zero pose), across the fingers as in a
    # spiral grip; x along the hand, z along the palm normal.
    ball_axes = r11.T @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    f = lambda x: jnp.asarray(np.asarray(x, dtype=float))  # noqa: E731
    return ArmModel(
        trunk_offset=f(trunk_offset), dh=f(dh), masses=f(masses), coms=f(coms),
        inertias=f(inertias), hand_end=f(hand_end), grip_point=f(grip_point),
        palm_normal=f(palm_normal), ball_axes=f(ball_axes), stature=f(stature),
        handedness=handedness,
    )


def pseudo_inertia(mass, com, inertia):
    """4x4 pseudo-inertia matrix J = int [r;1][r;1]^T dm of a rigid body (4, 4).

    Args:
      mass: [kg] (); com: centre of mass in the body frame [m] (3,);
      inertia: inertia matrix about the centre of mass [kg m^2] (3, 3).
    Source: the J_i of the paper's eqs. (1)-(3); Paul R.P. (1981) Robot
    Manipulators, ch. 6: Sigma = tr(I_c)/2 * 1 - I_c + m c c^T.
    """
    sigma = 0.5 * jnp.trace(inertia) * jnp.eye(3, dtype=inertia.dtype) - inertia + mass * jnp.outer(com, com)
    top = jnp.concatenate([sigma, (mass * com)[:, None]], axis=1)
    bottom = jnp.concatenate([mass * com, jnp.reshape(mass, (1,))])[None, :]
    return jnp.concatenate([top, bottom], axis=0)


def ball_pose(arm: ArmModel, radius) -> jax.Array:
    """A_B: ball frame -> frame 11 (4, 4); the centre sits one radius off the palm.

    Args: radius: ball radius across the palm [m] ().
    The paper explains the hand/ball speed overtaking of large balls by this
    hand-to-centre distance ("Results"), so it grows with the radius.
    """
    centre = arm.grip_point + radius * arm.palm_normal
    top = jnp.concatenate([arm.ball_axes, centre[:, None]], axis=1)
    return jnp.concatenate([top, jnp.array([[0.0, 0.0, 0.0, 1.0]], dtype=top.dtype)], axis=0)


def body_pseudo_inertias(arm: ArmModel, ball=None) -> jax.Array:
    """Pseudo-inertias of the bodies on frames 7, 9, 11 (3, 4, 4) [kg, kg m, kg m^2].

    With a ball (held, before release) the hand's J gains A_B J_ball A_B^T (the
    ball's pseudo-inertia carried into frame 11, eq. 1's J_11 term).
    """
    js = jax.vmap(pseudo_inertia)(arm.masses, arm.coms, arm.inertias)
    if ball is not None:
        a_b = ball_pose(arm, ball.radius)
        zero = jnp.zeros(3, dtype=js.dtype)
        j_ball = a_b @ pseudo_inertia(ball.mass, zero, ball.inertia) @ a_b.T
        js = js.at[2].add(j_ball)
    return js


def scale_arm(arm: ArmModel, *, upper_arm=None, forearm=None, hand=None, trunk_offset=None, hand_end=None) -> ArmModel:
    """The arm with subject-specific segment lengths (pure; returns a new ArmModel).

    Each length given replaces the model's and moves every point that lies on the
    segment in proportion; masses and inertia tensors are left as they are (the
    paper's Table 1 values).

    Args:
      arm: the model to scale.
      upper_arm: shoulder -> elbow joint centre [m]: sets the D-H d of joint 7
        (+L) and scales the humerus centre of mass in frame 7.
      forearm: elbow -> wrist joint centre [m]: sets the D-H d of joint 9 (-L)
        and scales the forearm centre of mass in frame 9.
      hand: wrist -> 3rd metacarpal head [m] (de Leva's hand length): scales the
        hand centre of mass, the along-hand part of the grip point (its palm
        offset is kept) and, unless ``hand_end`` is given, the hand end point.
      trunk_offset: opposite hip -> throwing shoulder in the trunk frame [m]:
        a 3-vector replaces it, a scalar rescales it to that length.
      hand_end: wrist -> middle fingertip distance [m]: rescales the hand end point.
    Raises:
      ValueError: a non-positive or non-finite length (checked for concrete values).
    """
    def check(name, value):
        if value is None or isinstance(value, jax.core.Tracer):
            return
        v = np.asarray(value, dtype=float)
        if not np.all(np.isfinite(v)) or (v.ndim == 0 and v <= 0):
            raise ValueError(f"{name}: expected a positive finite length in m, got {value!r}")

    for name, value in (("upper_arm", upper_arm), ("forearm", forearm), ("hand", hand),
                        ("trunk_offset", trunk_offset), ("hand_end", hand_end)):
        check(name, value)
    dh, coms = arm.dh, arm.coms
    grip, hand_end_pt, offset = arm.grip_point, arm.hand_end, arm.trunk_offset
    if upper_arm is not None:
        ratio = upper_arm / dh[2, 2]
        dh = dh.at[2, 2].set(upper_arm)
        coms = coms.at[0].multiply(ratio)
    if forearm is not None:
        ratio = forearm / -dh[4, 2]
        dh = dh.at[4, 2].set(-forearm)
        coms = coms.at[1].multiply(ratio)
    if hand is not None:
        old = jnp.linalg.norm(coms[2]) / presets.HAND_COM_FRACTION
        ratio = hand / old
        coms = coms.at[2].multiply(ratio)
        normal_part = jnp.dot(grip, arm.palm_normal) * arm.palm_normal
        grip = normal_part + (grip - normal_part) * ratio
        if hand_end is None:
            hand_end_pt = hand_end_pt * ratio
    if hand_end is not None:
        hand_end_pt = hand_end_pt * (hand_end / jnp.linalg.norm(hand_end_pt))
    if trunk_offset is not None:
        t_off = jnp.asarray(trunk_offset, dtype=offset.dtype)
        offset = t_off if t_off.ndim == 1 else offset * (t_off / jnp.linalg.norm(offset))
    return dataclasses.replace(arm, dh=dh, coms=coms, grip_point=grip, hand_end=hand_end_pt, trunk_offset=offset)
