"""Branch distances and labels of optima, Table 3's relative error against the paper, the sign rule.

All on constructed motions and rows (no optimisation): analysis.motion_distance, branch_distances,
branch_labels, table3_errors / table3_merit, group_balls(rule="sign"), group_agreement.
"""

import math

import jax
import numpy as np
import pytest

from jaxpitch import analysis as an
from jaxpitch import presets

N = 301  # samples of the paper's grid


def _motion(seed=0):
    return np.random.default_rng(seed).normal(scale=0.5, size=(N, 12))


def test_motion_distance_of_a_motion_to_itself_is_zero():
    q = _motion()
    rms, mx = an.motion_distance(q, q)
    assert float(rms) == 0.0 and float(mx) == 0.0


def test_constant_offset_of_the_arm_coordinates_gives_that_rms_and_max():
    q = _motion()
    q2 = q.copy()
    q2[:, 5:12] += 0.1  # theta5..theta11
    rms, mx = an.motion_distance(q2, q)
    assert float(rms) == pytest.approx(0.1, rel=1e-12)
    assert float(mx) == pytest.approx(0.1, rel=1e-12)


def test_trunk_coordinates_do_not_count_and_a_spike_sets_the_max():
    q = _motion()
    q2 = q.copy()
    q2[:, :5] += 3.0  # theta0..theta4: the trunk, not the arm
    assert float(an.motion_distance(q2, q)[0]) == 0.0
    q2[100, 8] += 0.7  # one sample of one arm joint
    rms, mx = an.motion_distance(q2, q)
    assert float(mx) == pytest.approx(0.7, rel=1e-12)
    assert float(rms) == pytest.approx(0.7 / math.sqrt(7 * N), rel=1e-12)  # hand computation: one of 7 N entries


def test_motion_distance_vmaps_and_rejects_mismatched_shapes():
    q = np.stack([_motion(s) for s in range(3)])
    rms, mx = jax.vmap(an.motion_distance, (0, None))(q, q[0])
    for i in range(3):
        r, m = an.motion_distance(q[i], q[0])
        assert float(rms[i]) == pytest.approx(float(r), rel=1e-12) and float(mx[i]) == pytest.approx(float(m))
    with pytest.raises(ValueError, match="q_a, q_b"):
        an.motion_distance(q[0], q[0][:-1])


def _optima(offsets, base=None):
    """Optima = a base motion with a constant offset [rad] on theta5..11 each: their RMS distances are |a - b|."""
    base = _motion() if base is None else base
    out = np.stack([base.copy() for _ in offsets])
    for i, o in enumerate(offsets):
        out[i, :, 5:12] += o
    return out, base


def test_branch_distances_from_initial_and_reference():
    q, base = _optima([0.3, 0.1, 1.0])
    d = an.branch_distances(q, base, reference=1)
    np.testing.assert_allclose(d["rms_from_initial"], [0.3, 0.1, 1.0], rtol=1e-12)
    np.testing.assert_allclose(d["max_from_initial"], [0.3, 0.1, 1.0], rtol=1e-12)
    np.testing.assert_allclose(d["rms_from_reference"], [0.2, 0.0, 0.9], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d["max_from_reference"], [0.2, 0.0, 0.9], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(d["pairwise_rms"], d["pairwise_rms"].T)
    with pytest.raises(ValueError, match="reference"):
        an.branch_distances(q, base, reference=3)


def test_branch_labels_on_constructed_optima():
    # reference 0; +0.1 within 0.4 -> A; +1.0 opens B; +1.1 is 0.1 from B's leader -> B;
    # +0.5 is 0.5 from A's leader and from B's -> C; +0.45 is 0.45 from A, 0.05 from C's leader -> C
    q, base = _optima([0.0, 0.1, 1.0, 1.1, 0.5, 0.45])
    d = an.branch_distances(q, base, reference=0)
    assert an.branch_labels(d["pairwise_rms"], 0) == ["A", "A", "B", "B", "C", "C"]
    assert presets.BRANCH_RMS_THRESHOLD == 0.4  # the rule above is written for this threshold
    # the reference leads A wherever it is; a larger threshold merges
    assert an.branch_labels(d["pairwise_rms"], 2) == ["B", "B", "A", "A", "C", "C"]
    assert an.branch_labels(d["pairwise_rms"], 0, threshold=2.0) == ["A"] * 6
    # a non-finite distance never joins a branch
    p = d["pairwise_rms"].copy()
    p[1, :] = p[:, 1] = np.nan
    assert an.branch_labels(p, 0)[1] == "B"
    with pytest.raises(ValueError, match="threshold"):
        an.branch_labels(d["pairwise_rms"], 0, threshold=-1.0)


def test_table3_relative_error_against_a_hand_computation():
    rows = {
        "baseball": {"elbow_max_speed": 14.0, "wrist_max_speed": 29.712, "hand_max_speed": 36.48,
                     "ball_release_speed": 30.0, "release_time": 0.6279},
        "golf": {"elbow_max_speed": 16.44, "wrist_max_speed": 25.23, "hand_max_speed": 37.0,
                 "ball_release_speed": 34.92, "release_time": math.nan},
        "basketball": {"elbow_max_speed": 12.0, "wrist_max_speed": 24.0, "hand_max_speed": 30.0,
                       "ball_release_speed": 34.0, "release_time": 0.65},
        "custom": {"elbow_max_speed": 1.0},
    }
    m = an.table3_merit(rows, an.PAPER_TABLE3_R2)
    assert list(m["errors"]) == ["baseball", "golf"]  # R2 has no basketball column; no custom ball
    e = m["errors"]["baseball"]
    assert e["elbow_max_speed"] == pytest.approx(0.68 / 13.32)  # 14.0 / 13.32 - 1 = +5.1 %
    assert e["wrist_max_speed"] == pytest.approx(0.2)  # 29.712 = 1.2 x 24.76
    assert e["hand_max_speed"] == pytest.approx(0.0, abs=1e-15)
    assert e["ball_release_speed"] == pytest.approx(-4.88 / 34.88)  # -14.0 %
    assert e["release_time"] == pytest.approx(-0.0257 / 0.6536)
    g = m["errors"]["golf"]
    assert g["elbow_max_speed"] == pytest.approx(0.2)  # 16.44 = 1.2 x 13.70
    assert g["hand_max_speed"] == pytest.approx(-2.33 / 39.33)
    assert g["release_time"] is None  # not finite: not compared
    assert m["within"] == {"elbow_max_speed": 1, "wrist_max_speed": 1, "hand_max_speed": 2,
                           "ball_release_speed": 1, "release_time": 1}
    assert m["compared"]["release_time"] == 1 and m["compared"]["elbow_max_speed"] == 2
    # reading R1 has basketball and golf (another column), no baseball
    r1 = an.table3_merit(rows, an.PAPER_TABLE3_R1)
    assert list(r1["errors"]) == ["golf", "basketball"]
    assert r1["errors"]["basketball"]["elbow_max_speed"] == pytest.approx(12.0 / 12.57 - 1.0)
    assert r1["errors"]["golf"]["elbow_max_speed"] == pytest.approx(16.44 / 13.32 - 1.0)
    with pytest.raises(ValueError, match="tol"):
        an.table3_merit(rows, tol=-0.1)


def test_sign_rule_is_the_bottom_row_sign_alone():
    rows = {
        "a": {"hand_ball_rate": -300.0, "hand_minus_release_time": 0.0057, "overtaking": True},
        "b": {"hand_ball_rate": 120.0, "hand_minus_release_time": 0.0057, "overtaking": False},
        "c": {"hand_ball_rate": math.nan, "hand_minus_release_time": 0.0, "ball_release_speed": 35.0,
              "hand_max_speed": 34.0},  # dt = 0: the speed difference's sign
        "d": {"hand_ball_rate": -5.0, "hand_minus_release_time": 0.0057},  # small: still a sign
        "e": {"hand_ball_rate": math.nan},
    }
    assert an.group_balls(rows, rule="sign") == {"a": "I", "b": "II", "c": "II", "d": "I", "e": "boundary"}
    assert an.group_balls(rows, rule="rate")["a"] == "boundary"  # the rate rule weighs overtaking: they differ


def test_group_agreement_on_the_papers_own_rows():
    ours = an.group_balls(an.PAPER_TABLE3_R2, rule="sign")
    assert ours["softball"] == "II"  # +187.7 in reading R2; the paper says boundary
    assert an.group_agreement(ours) == (6, 7)
    assert an.group_agreement({**ours, "custom": "I"}) == (6, 7)  # no paper group: not compared
    assert an.group_agreement({"baseball": "II"}) == (0, 1)
