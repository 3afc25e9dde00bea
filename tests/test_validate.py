"""Joint loads for the validation against OBP: jaxpitch.dynamics.joint_wrench and capture.validate.

The full joint wrench is checked against two independent references: its component along each
joint's axis against the trace-form generalised forces (another algorithm), and on a static pose
against the weights' lever arms computed by hand (no recursion at all).
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import presets
from jaxpitch.balls import BALLS
from jaxpitch.capture import validate
from jaxpitch.dynamics import inverse_dynamics, joint_wrench
from jaxpitch.kinematics import chain
from jaxpitch.model import PRISMATIC, ball_pose, default_arm
from jaxpitch.motion import default_motion, derivatives

#: Relative agreement of two float64 algorithms [-] (of the largest |tau| over the motion).
ALGORITHM_RTOL = 1e-9
#: Agreement with the hand computation on a static pose [N m].
STATIC_TOL = 1e-10


@pytest.mark.parametrize("ball", ["baseball", None])
def test_joint_wrench_along_each_axis_is_that_joints_generalised_force(ball):
    arm = default_arm()
    m = default_motion(arm)
    qd, qdd = derivatives(m.q, m.dt)
    tau = np.asarray(inverse_dynamics(arm, m.q, qd, qdd, ball, method="trace"))
    c = chain(arm, m.q.T)
    for j in range(12):
        moment, force = (np.asarray(x) for x in joint_wrench(arm, m.q, qd, qdd, ball, joint=j))
        axis = np.asarray(c.axis[j]).T  # (T, 3)
        along = np.sum((force if PRISMATIC[j] else moment) * axis, axis=1)
        scale = np.abs(tau[:, j]).max()
        assert np.abs(along - tau[:, j]).max() <= ALGORITHM_RTOL * scale, (j, np.abs(along - tau[:, j]).max(), scale)


def test_elbow_moment_on_a_static_pose_is_the_lever_arm_of_the_weights():
    """Held still, the elbow carries the forearm's, hand's and ball's weights: M = sum m (c - p_elbow) x g."""
    arm = default_arm()
    q = np.zeros(12)
    q[[5, 6, 7, 8, 10]] = [0.4, 1.3, 0.9, 1.4, 0.2]
    q = jnp.asarray(np.tile(q, (4, 1)))
    zero = jnp.zeros_like(q)
    ball = BALLS["baseball"]
    moment, force = (np.asarray(x)[0] for x in joint_wrench(arm, q, zero, zero, ball, joint=8))
    c = chain(arm, q.T)
    rot, pos = np.asarray(c.rot)[..., 0], np.asarray(c.pos)[..., 0]
    g = np.asarray(presets.GRAVITY)
    elbow = pos[7]
    bodies = [(float(arm.masses[1]), pos[9] + rot[9] @ np.asarray(arm.coms[1])),
              (float(arm.masses[2]), pos[11] + rot[11] @ np.asarray(arm.coms[2])),
              (float(ball.mass), pos[11] + rot[11] @ np.asarray(ball_pose(arm, ball.radius))[:3, 3])]
    # the joint supports the weights: its force is -sum m g, its moment -sum (c - p) x m g
    expect_f = -sum(mb * g for mb, _ in bodies)
    expect_m = -sum(np.cross(cb - elbow, mb * g) for mb, cb in bodies)
    assert np.abs(force - expect_f).max() < STATIC_TOL
    assert np.abs(moment - expect_m).max() < STATIC_TOL
    assert np.linalg.norm(expect_m) > 1.0  # a pose where the check means something


def test_a_left_arm_carries_the_mirror_image_of_the_right_arms_load():
    right, left = default_arm(), default_arm(handedness="left")
    m = default_motion(right)
    qd, qdd = derivatives(m.q, m.dt)
    mr, fr = (np.asarray(x) for x in joint_wrench(right, m.q, qd, qdd, "baseball", joint=8))
    ml, fl = (np.asarray(x) for x in joint_wrench(left, m.q, qd, qdd, "baseball", joint=8))
    s = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(fl, fr * s, atol=1e-9 * np.abs(fr).max())
    np.testing.assert_allclose(ml, -mr * s, atol=1e-9 * np.abs(mr).max())


def test_joint_wrench_bad_arguments_are_named():
    arm = default_arm()
    m = default_motion(arm)
    with pytest.raises(ValueError, match="joint: expected 0..11"):
        joint_wrench(arm, m.q, m.q, m.q, joint=12)
    with pytest.raises(ValueError, match="q, qd, qdd"):
        joint_wrench(arm, m.q, m.q[:-1], m.q, joint=8)


def test_body_mass_scaling_follows_de_leva():
    arm = default_arm()
    scaled = validate.mass_scaled_arm(arm, 100.0)
    np.testing.assert_allclose(np.asarray(scaled.masses), 100.0 * np.asarray(presets.DE_LEVA_MASS_FRACTIONS))
    ratio = np.asarray(scaled.masses) / np.asarray(arm.masses)
    np.testing.assert_allclose(np.asarray(scaled.inertias), np.asarray(arm.inertias) * ratio[:, None, None])
    assert dataclasses.replace(scaled, masses=arm.masses, inertias=arm.inertias) == dataclasses.replace(arm)


def test_session_pitch_and_body_mass_from_an_obp_file_name(tmp_path):
    name = tmp_path / "001062_001830_66_186_002_FF_835.c3d"
    assert validate.session_pitch_of(name, None) == "1830_1"
    assert validate.session_pitch_of(name, "9_2") == "9_2"
    assert validate.session_pitch_of(tmp_path / "mine.c3d", None) is None
    mass, where = validate.body_mass_of(name, "1830_1")
    assert mass == pytest.approx(186 * 0.45359237) and "file name" in where


def test_the_default_motions_peak_kinetics_lie_in_obps_range(obp_dir):
    """The synthetic initial motion, with a baseball until the paper's release rule, against OBP's 411 fastballs
    (poi_metrics.csv, 5th-95th percentile), like with like (capture.validate): peak shoulder internal rotation
    and elbow varus moments and the peak shoulder internal rotation and elbow extension velocities."""
    import csv
    import math

    arm = default_arm()
    m = default_motion(arm)
    series, _ = validate._metrics(arm, m.q, float(m.dt), None)
    ours = {"shoulder_internal_rotation_moment": float(np.max(series["ir_moment"])),
            "elbow_varus_moment": float(np.max(series["varus_moment"])),
            "max_shoulder_internal_rotational_velo": math.degrees(float(np.max(series["ir_velo"]))),
            "max_elbow_extension_velo": math.degrees(float(np.max(series["elbow_ext_velo"])))}
    with open(obp_dir / "poi_metrics.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for k, v in ours.items():
        lab = np.array([float(r[k]) for r in rows if r[k] not in ("", "nan")])
        lo, hi = np.percentile(lab, [5, 95])
        assert lo <= v <= hi, (k, v, lo, hi)
