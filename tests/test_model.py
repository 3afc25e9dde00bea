"""Tests of the arm model: Table 1 constants, D-H geometry, joint senses."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import model, presets
from jaxpitch.balls import BALLS
from jaxpitch.kinematics import forward_kinematics
from jaxpitch.model import ball_pose, default_arm, pseudo_inertia

GEOM_TOL = 1e-12  # [m] exact geometry at the zero pose
TABLE_TOL = 1e-15  # relative, constants carried over unchanged
SENSE_STEP = 1e-3  # [rad] small joint step used to read a joint's positive sense


def test_table1_masses_and_inertia_invariants():
    arm = default_arm()
    np.testing.assert_allclose(arm.masses, [presets.HUMERUS_MASS, presets.FOREARM_MASS, presets.HAND_MASS], rtol=TABLE_TOL)
    for inertia, entries in zip(arm.inertias, [presets.HUMERUS_INERTIA, presets.FOREARM_INERTIA, presets.HAND_INERTIA]):
        xx, yy, zz, xy, yz, xz = entries
        table = np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])
        # A rotation into the D-H frame keeps eigenvalues, trace and symmetry.
        np.testing.assert_allclose(np.linalg.eigvalsh(np.asarray(inertia)), np.linalg.eigvalsh(table), rtol=1e-12)
        np.testing.assert_allclose(inertia, np.asarray(inertia).T, atol=0)
    # Frame 11 is the Table-1 segment frame itself: the hand tensor is unchanged.
    xx, yy, zz, xy, yz, xz = presets.HAND_INERTIA
    np.testing.assert_allclose(arm.inertias[2], [[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]], rtol=TABLE_TOL)


def test_zero_pose_geometry_matches_segment_lengths():
    arm = default_arm()
    p = forward_kinematics(arm, jnp.zeros(12))
    lu, lf = presets.UPPER_ARM_LENGTH, presets.FOREARM_LENGTH
    np.testing.assert_allclose(p.hip, 0.0, atol=GEOM_TOL)
    np.testing.assert_allclose(p.shoulder, arm.trunk_offset, atol=GEOM_TOL)
    np.testing.assert_allclose(p.elbow, p.shoulder + np.array([0, 0, -lu]), atol=GEOM_TOL)
    np.testing.assert_allclose(p.wrist, p.elbow + np.array([0, 0, -lf]), atol=GEOM_TOL)
    hand = presets.HAND_END_FRACTION_OF_STATURE * presets.DE_LEVA_STATURE
    np.testing.assert_allclose(p.hand_end, p.wrist + np.array([0, 0, -hand]), atol=GEOM_TOL)
    # Right thrower: throwing shoulder on the right (-y), above the opposite hip.
    assert p.shoulder[1] < 0 and p.shoulder[2] > 0


def test_stature_scales_lengths():
    a, b = default_arm(), default_arm(stature=2 * presets.DE_LEVA_STATURE)
    pa, pb = forward_kinematics(a, jnp.zeros(12)), forward_kinematics(b, jnp.zeros(12))
    np.testing.assert_allclose(pb.hand_end, 2 * pa.hand_end, rtol=1e-12)


def _moved(joint, angle, base=None):
    arm = default_arm()
    q0 = jnp.zeros(12) if base is None else jnp.asarray(base, dtype=float)
    p0 = forward_kinematics(arm, q0)
    p1 = forward_kinematics(arm, q0.at[joint].add(angle))
    return p0, p1


def test_joint_senses_are_the_documented_anatomical_ones():
    h = np.pi / 2
    # theta6 abduction: the elbow goes out to the side (-y for a right arm).
    p0, p1 = _moved(6, SENSE_STEP)
    assert p1.elbow[1] < p0.elbow[1]
    # theta5 horizontal adduction, arm abducted 90 deg: the elbow comes forwards (+x).
    p0, p1 = _moved(5, SENSE_STEP, base=[0] * 6 + [h] + [0] * 5)
    assert p1.elbow[0] > p0.elbow[0]
    # theta7 external rotation, arm abducted and elbow flexed 90 deg (forearm
    # forwards): the wrist goes up (layback direction).
    p0, p1 = _moved(7, SENSE_STEP, base=[0] * 6 + [h, 0, h, 0, 0, 0])
    assert p1.wrist[2] > p0.wrist[2]
    # theta8 flexion from the hanging arm: the wrist goes forwards.
    p0, p1 = _moved(8, SENSE_STEP)
    assert p1.wrist[0] > p0.wrist[0]
    # theta9 pronation: thumb side (-y) turns forwards, palm normal turns medially.
    arm = default_arm()
    r0 = forward_kinematics(arm, jnp.zeros(12)).transforms[11][:3, :3]
    r1 = forward_kinematics(arm, jnp.zeros(12).at[9].set(SENSE_STEP)).transforms[11][:3, :3]
    n0, n1 = r0 @ arm.palm_normal, r1 @ arm.palm_normal
    assert n0[0] > 0.999 and n1[1] > n0[1]
    # theta10 ulnar deviation: hand end goes to the little-finger side (+y).
    p0, p1 = _moved(10, SENSE_STEP)
    assert p1.hand_end[1] > p0.hand_end[1]
    # theta11 extension: hand end goes backwards (dorsal, -x).
    p0, p1 = _moved(11, SENSE_STEP)
    assert p1.hand_end[0] < p0.hand_end[0]


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="stature"):
        default_arm(stature=-1.0)
    with pytest.raises(ValueError, match="stature"):
        default_arm(stature=float("nan"))
    with pytest.raises(ValueError, match="handedness"):
        default_arm(handedness="both")


def test_ball_centre_is_one_radius_off_the_palm():
    arm = default_arm()
    for ball in BALLS.values():
        a_b = np.asarray(ball_pose(arm, ball.radius))
        offset = a_b[:3, 3] - np.asarray(arm.grip_point)
        np.testing.assert_allclose(offset, float(ball.radius) * np.asarray(arm.palm_normal), atol=GEOM_TOL)
        np.testing.assert_allclose(a_b[:3, :3] @ a_b[:3, :3].T, np.eye(3), atol=1e-14)


def test_pseudo_inertia_reproduces_mass_moments():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(2000, 3)) * [0.05, 0.02, 0.01] + [0.1, -0.02, 0.03]
    m = np.full(len(pts), 1.0 / len(pts))
    com = (m[:, None] * pts).sum(0)
    d = pts - com
    inertia = sum(mi * (di @ di * np.eye(3) - np.outer(di, di)) for mi, di in zip(m, d))
    j = pseudo_inertia(jnp.asarray(1.0), jnp.asarray(com), jnp.asarray(inertia))
    hom = np.hstack([pts, np.ones((len(pts), 1))])
    np.testing.assert_allclose(j, (m[:, None, None] * hom[:, :, None] * hom[:, None, :]).sum(0), rtol=1e-12, atol=1e-15)


def test_the_joint_layout_is_read_from_the_model():
    """No module but model.py types the trunk/arm split or the joint count (issue 14).

    A scan for the literals a retyped layout shows up as: slices and ranges at 5 and 12, reshapes
    to 7 columns, (n, 7) / (n, 5) shapes. jaxpitch/capture/'s staged fit (joint subsets per stage) is the
    documented exception (docs/architecture.md, "The layout").
    """
    import pathlib
    import re

    root = pathlib.Path(__file__).resolve().parents[1]
    pattern = re.compile(r"slice\(5|\[:5\]|\[5:\]|\[5:12\]|range\(5, 12\)|range\(7\)|, 7\)\)|\(n_b, [57]\)|"
                         r"jnp\.arange\(12\)|N_JOINTS = 12")
    offenders = []
    for path in sorted([*root.glob("jaxpitch/**/*.py"), *root.glob("experiments/*.py")]):
        if path.name == "model.py" or path.parent.name == "capture":
            continue
        for i, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#")[0]
            if pattern.search(code) and '"""' not in code:
                offenders.append(f"{path.name}:{i}: {line.strip()}")
    assert not offenders, "\n".join(offenders)
    assert model.N_TRUNK + model.N_ARM == model.N_JOINTS == len(model.JOINT_NAMES) == len(model.PRISMATIC)
    assert model.ARM == slice(model.N_TRUNK, model.N_JOINTS)
