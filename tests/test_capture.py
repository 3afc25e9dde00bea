"""Tests of jaxpitch.capture (load_motion) and experiments/import_capture.py.

Real data are read from ../shared/data/obp (the ``obp_dir`` fixture skips when it is
absent); synthetic files are written to tmp_path. All fits share one compiled IK
(301 samples), so the file runs in well under a minute on a 2-core CPU.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import subprocess
import sys
import warnings

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import capture, presets
from jaxpitch.kinematics import forward_kinematics
from jaxpitch.model import default_arm, scale_arm
from jaxpitch.motion import Motion, derivatives

#: Joint-centre positions recovered from exact synthetic data [m].
POSITION_TOL = 1e-6
#: Identifiable coordinates theta0-8 recovered from exact synthetic data [m, rad].
ANGLE_TOL = 1e-5
#: Largest change of a revolute angle between two samples of a pitch [rad] (no 2 pi jumps).
STEP_TOL = 0.5
#: Real captures: RMS residual of the shoulder, elbow, wrist and hand [m] (the brief's 2 cm).
ARM_RMS_TOL = 0.02
#: The trunk's rotations against the captured thorax's heading and forward tilt [deg] (THORAX_WEIGHT).
THORAX_TOL_DEG = 1.0
#: The unfitted hip of a thorax-led fit [m]: the lead hip's distance below a thorax that turns ahead of the
#: pelvis (OBP: 9-21 cm RMS); more means the trunk offset does not belong to the data.
THORAX_HIP_RMS_TOL = 0.25
#: Peak elbow extension velocity of an imported OBP pitch against OBP's own value for it (goal: within 10 %).
ELBOW_EXTENSION_RTOL = 0.10
#: The captured thorax's own peak axial velocity against OBP's torso rotation velocity for the pitch [-]:
#: the same segment and definition, so only filtering and marker placement differ (measured 0.93-1.07).
CAPTURE_TORSO_RTOL = 0.10
#: The model trunk's torso rotation velocity against OBP's (the issue's goal, 25 %), where it is reached.
TORSO_RTOL = 0.25
#: Shoulder internal rotation and elbow varus moments against OBP's, the arm at the pitcher's body mass
#: (the issue's goal, 30 %).
MOMENT_RTOL = 0.30
#: Release by the paper's rule vs the file's BR_time [s].
RELEASE_TOL = 0.020
#: [deg] max external rotation of a pitch and of its mirror image fitted as left-handed
MIRROR_ER_TOL_DEG = 2.0
#: [m] throwing shoulder glove-side of the lead hip at release in the constructed lean (issue 12: 0.07-0.11 m)
LEAN_AT_RELEASE = 0.09
#: [deg] fitted vs OBP joint angles on 1031_2 (docs/capture.md): elbow flexion RMS over the window
ELBOW_FLEXION_RMS_TOL_DEG = 5.0
#: [deg] external rotation, elbow flexion and horizontal adduction at MER / release
SHOULDER_EVENT_TOL_DEG = 10.0
#: [deg] abduction at release: the model's trunk has no lateral tilt, so abduction takes it (measured +27)
ABDUCTION_TILT_TOL_DEG = 35.0

FS = 360.0
BR = 0.8  # release time written into the synthetic files [s]
HAND_DIST = 0.07  # wrist -> hand joint centre in the synthetic files [m]
LANDMARK_COLS = [capture.OBP_COLUMNS[j] for j in capture.JOINT_CENTRES]


# ---------------------------------------------------------------------------
# Synthetic pitch: smooth sinusoids around a cocked-arm pose
# ---------------------------------------------------------------------------
def true_q(t):
    """A smooth 'pitch' (T, 12) [m, rad]: arm abducted ~90 deg, elbow flexed; the trunk
    rotation crosses 180 deg (so the angle must be unwrapped), external rotation
    swings over 200 deg. theta4 stays in 0.2-0.7 rad: theta4 = 0 is the trunk's
    singular pose (shoulder at its highest above the hip, where d(shoulder)/d theta3
    and d(shoulder)/d theta4 are parallel), in which theta3/theta4 are ill-conditioned."""
    t = np.asarray(t, dtype=float)[:, None]
    mean = np.array([0.3, -0.2, 0.9, 1.6, 0.45, 0.2, 1.57, 0.9, 1.5, 0.4, 0.1, 0.2])
    amp = np.array([0.6, 0.1, 0.1, 1.8, 0.25, 0.5, 0.35, 1.8, 0.7, 0.5, 0.2, 0.4])
    freq = np.array([0.4, 0.7, 0.9, 0.5, 0.8, 0.9, 1.1, 1.3, 1.2, 1.0, 1.4, 1.6])
    phase = np.array([0.0, 0.3, 1.0, -0.4, 0.2, 0.5, 0.9, -1.0, 0.4, 0.0, 0.7, 1.1])
    return mean + amp * np.sin(2 * np.pi * freq * t + phase)


def joint_centres(arm, q, hand_dist=HAND_DIST):
    """Hip, shoulder, elbow, wrist, hand point (on the hand's long axis) and the glove-side
    shoulder (0.4 m along the trunk's +y) (T, 3) each; a left arm is mirrored by hand here
    (y -> -y of the right-handed points), independently of the core's mirroring."""
    right = dataclasses.replace(arm, handedness="right")
    pose = forward_kinematics(right, jnp.asarray(q))
    tf = np.asarray(pose.transforms)
    axis = np.asarray(arm.hand_end) / np.linalg.norm(np.asarray(arm.hand_end))
    hand = np.asarray(pose.wrist) + np.einsum("tij,j->ti", tf[:, 11, :3, :3], hand_dist * axis)
    pts = {"hip": np.asarray(pose.hip), "shoulder": np.asarray(pose.shoulder), "elbow": np.asarray(pose.elbow),
           "wrist": np.asarray(pose.wrist), "hand": hand,
           "glove_shoulder": np.asarray(pose.shoulder) + 0.4 * tf[:, 4, :3, 1]}
    if arm.mirrored:
        pts = {k: v * np.array([1.0, -1.0, 1.0]) for k, v in pts.items()}
    return pts


def write_landmarks(path, pitches, br=BR):
    """An OBP-style joint-centre CSV; pitches: id -> (t (N,), joint centre -> (N, 3))."""
    names = list(capture.JOINT_CENTRES) + ["glove_shoulder"]
    cols = ["session_pitch", "time"] + [f"{c}_{a}" for c in LANDMARK_COLS + ["glove_shoulder_jc"] for a in "xyz"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(cols + ["BR_time"])
        for pid, (t, pts) in pitches.items():
            for i, ti in enumerate(t):
                row = [pid, f"{ti:.10f}"]
                for j in names:
                    row += [f"{v:.10f}" for v in pts[j][i]]
                w.writerow(row + [f"{br:.4f}"])
    return path


@pytest.fixture(scope="module")
def synthetic():
    """Truth sampled at 360 Hz over 1.2 s (the window around BR = 0.8 s fits)."""
    t = np.arange(int(1.2 * FS) + 1) / FS
    return t, true_q(t)


def _csv_rows(path):
    with open(path, newline="") as f:
        return list(csv.reader(f))


def _write_rows(path, rows):
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(rows)
    return path


# ---------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("handedness", ["right", "left"])
def test_synthetic_round_trip_recovers_identifiable_q(tmp_path, synthetic, handedness):
    """FK of a known motion -> OBP CSV -> load_motion -> the same joint centres and theta0-8.

    Identifiable from 5 joint centres: theta0-2 (hip), theta3-4 (shoulder, given the
    rigid trunk), theta5-6 (elbow), theta7-8 (wrist), and only the DIRECTION of the
    hand from theta9-11: pronation is held at the prior, theta10-11 then place the hand.
    """
    t, q = synthetic
    arm = default_arm(handedness=handedness)
    path = write_landmarks(tmp_path / "syn.csv", {"s_1": (t, joint_centres(arm, q))})
    motion, rep = capture.load_motion(path, arm=arm, filter_hz=None, return_fit=True)
    assert motion.t.shape == (presets.N_SAMPLES,)
    np.testing.assert_allclose(np.asarray(motion.t), presets.TIME_STEP * np.arange(presets.N_SAMPLES), atol=1e-12)
    assert rep.release_time == pytest.approx(BR) and rep.release_source == "BR_time"
    assert rep.window_start == pytest.approx(BR - presets.DEFAULT_RELEASE_TIME)
    assert rep.handedness == handedness
    for k in capture.JOINT_CENTRES:
        assert rep.residual_max[k] < POSITION_TOL, (k, rep.residual_max[k])
    q_fit = np.asarray(motion.q)
    q_ref = true_q(rep.window_start + np.asarray(motion.t))
    np.testing.assert_allclose(q_fit[:, :9], q_ref[:, :9], atol=ANGLE_TOL)
    np.testing.assert_allclose(q_fit[:, 9], capture.DEFAULT_PRONATION, atol=1e-6)
    # the trunk turns through +-180 deg: the fit must follow it without 2 pi jumps
    assert np.max(np.abs(q_ref[:, 3])) > math.pi
    assert np.max(np.abs(np.diff(q_fit[:, 3:], axis=0))) < STEP_TOL
    # the fitted motion reproduces the measured joint centres through the core's FK
    pts = joint_centres(arm, q_fit)
    for k in capture.JOINT_CENTRES:
        np.testing.assert_allclose(pts[k], rep.measured[k], atol=POSITION_TOL)


def test_subject_arm_and_sidecars_left_handed(tmp_path, synthetic):
    """arm=None: lengths from the data, stature from metadata.csv, handedness from poi_metrics.csv."""
    t, q = synthetic
    arm = default_arm(handedness="left")
    path = write_landmarks(tmp_path / "lefty.csv", {"9_1": (t, joint_centres(arm, q))})
    (tmp_path / "metadata.csv").write_text("session_pitch,session_height_m\n9_1,1.80\n")
    (tmp_path / "poi_metrics.csv").write_text("session_pitch,p_throws\n9_1,L\n")
    motion, rep = capture.load_motion(path, filter_hz=None, return_fit=True)
    assert rep.handedness == "left" and rep.arm.handedness == "left"
    assert rep.stature == pytest.approx(1.80)
    assert float(rep.arm.dh[2, 2]) == pytest.approx(presets.UPPER_ARM_LENGTH, abs=1e-6)
    assert -float(rep.arm.dh[4, 2]) == pytest.approx(presets.FOREARM_LENGTH, abs=1e-6)
    assert float(jnp.linalg.norm(rep.arm.trunk_offset)) == pytest.approx(float(jnp.linalg.norm(arm.trunk_offset)), abs=1e-6)
    # exact data and exact lengths: the (re-directed) trunk still reaches every shoulder
    for k in capture.JOINT_CENTRES:
        assert rep.residual_max[k] < 10 * POSITION_TOL, (k, rep.residual_max[k])
    # measured points are reported in the file's (left-handed) frame
    np.testing.assert_allclose(rep.measured["hand"], joint_centres(arm, true_q(rep.window_start + rep.t))["hand"],
                               atol=POSITION_TOL)


def test_fit_geometry_matches_core_kinematics():
    """The fit's unrolled chain and geometric Jacobian equal forward_kinematics and jax.jacfwd."""
    import jax

    arm = scale_arm(default_arm(), upper_arm=0.33, forearm=0.29)
    hp = jnp.array([0.06, 0.0, 0.0])
    qs = jnp.asarray(np.random.default_rng(0).normal(size=(4, 12)))
    p, jac = jax.jit(jax.vmap(lambda q: capture.fit._points_and_jacobian(arm, hp, q)))(qs)
    pose = jax.jit(lambda q: forward_kinematics(arm, q))(qs)
    hand = pose.wrist + jnp.einsum("tij,j->ti", pose.transforms[:, 11, :3, :3], hp)
    ref = jnp.stack([pose.hip, pose.shoulder, pose.elbow, pose.wrist, hand], axis=1)
    np.testing.assert_allclose(np.asarray(p), np.asarray(ref), atol=1e-12)
    ref_jac = jax.jit(jax.vmap(jax.jacfwd(lambda q: capture.fit._points_rh(arm, hp, q))))(qs)
    np.testing.assert_allclose(np.asarray(jac), np.asarray(ref_jac), atol=1e-12)


def test_q_csv_round_trip(tmp_path, synthetic):
    """save_motion_csv -> load_motion(kind q) gives the motion back (window 'auto' keeps the file)."""
    t_grid = presets.TIME_STEP * np.arange(presets.N_SAMPLES)
    motion = Motion(t=jnp.asarray(t_grid), q=jnp.asarray(true_q(t_grid)))
    path = tmp_path / "motion.csv"
    capture.save_motion_csv(path, motion)
    back = capture.load_motion(path)
    np.testing.assert_allclose(np.asarray(back.t), t_grid, atol=1e-12)
    np.testing.assert_allclose(np.asarray(back.q), np.asarray(motion.q), atol=1e-10)
    # angles stored wrapped to (-pi, pi] come back continuous
    q_wrapped = np.asarray(motion.q).copy()
    q_wrapped[:, 3:] = np.mod(q_wrapped[:, 3:] + np.pi, 2 * np.pi) - np.pi
    assert np.max(np.abs(np.diff(q_wrapped[:, 3]))) > np.pi  # the file has a 2 pi jump
    capture.save_motion_csv(path, Motion(t=motion.t, q=jnp.asarray(q_wrapped)))
    np.testing.assert_allclose(np.asarray(capture.load_motion(path).q), np.asarray(motion.q), atol=1e-10)


def test_scale_arm_sets_lengths():
    arm = default_arm()
    s = scale_arm(arm, upper_arm=0.35, forearm=0.30, hand=0.1, trunk_offset=0.7, hand_end=0.2)
    pose = forward_kinematics(s, jnp.zeros(12))
    assert float(jnp.linalg.norm(pose.elbow - pose.shoulder)) == pytest.approx(0.35, abs=1e-12)
    assert float(jnp.linalg.norm(pose.wrist - pose.elbow)) == pytest.approx(0.30, abs=1e-12)
    assert float(jnp.linalg.norm(pose.shoulder - pose.hip)) == pytest.approx(0.7, abs=1e-12)
    assert float(jnp.linalg.norm(pose.hand_end - pose.wrist)) == pytest.approx(0.2, abs=1e-12)
    # centres of mass scale with their segment (humerus COM 0.4228 L proximal of the elbow)
    assert float(jnp.linalg.norm(s.coms[0])) == pytest.approx(float(jnp.linalg.norm(arm.coms[0])) * 0.35 / 0.2817, rel=1e-9)
    assert float(jnp.linalg.norm(s.coms[2])) == pytest.approx(presets.HAND_COM_FRACTION * 0.1, rel=1e-9)
    np.testing.assert_allclose(np.asarray(s.masses), np.asarray(arm.masses))
    with pytest.raises(ValueError, match="upper_arm"):
        scale_arm(arm, upper_arm=-0.3)


def test_lowpass_is_zero_lag_and_minus_3db_at_cutoff():
    """The numpy filter equals scipy's filtfilt of the same section, and halves power at the cut-off."""
    fs, fc = 360.0, 20.0
    t = np.arange(2000) / fs
    x = np.sin(2 * np.pi * fc * t)
    y = capture.lowpass(x, fs, fc)
    mid = slice(500, 1490)  # 55 whole periods of 18 samples
    gain = 2 * abs(np.sum(y[mid] * np.exp(-2j * np.pi * fc * t[mid]))) / y[mid].size
    assert gain == pytest.approx(1 / math.sqrt(2), abs=1e-3)
    slow = np.sin(2 * np.pi * 2.0 * t)
    np.testing.assert_allclose(capture.lowpass(slow, fs, fc)[mid], slow[mid], atol=2e-3)  # zero lag
    signal = pytest.importorskip("scipy.signal")
    b, a = capture.butter2_coefficients(fs, fc)
    rng = np.random.default_rng(0)
    z = np.cumsum(rng.normal(size=(700, 3)), axis=0)
    pad = 3 * math.ceil(fs / fc)
    np.testing.assert_allclose(capture.lowpass(z, fs, fc), signal.filtfilt(b, a, z, axis=0, padtype="odd", padlen=pad),
                               atol=1e-9)


# ---------------------------------------------------------------------------
# Real data
# ---------------------------------------------------------------------------
def _assert_trunk_follows_the_thorax(motion, rep):
    """With thorax markers the trunk's rotations are the thorax's heading and forward tilt, and the hip is
    not fitted (its residual is the rigid trunk's distance from a pelvis that turns behind the thorax)."""
    assert rep.thorax is not None
    target = capture.scaling.trunk_rotations(rep.thorax)
    off = np.degrees(np.abs(np.angle(np.exp(1j * (np.asarray(motion.q)[:, 3:5] - target)))))
    assert off.max() < THORAX_TOL_DEG, off.max()
    assert rep.residual_rms["hip"] < THORAX_HIP_RMS_TOL


@pytest.mark.parametrize("pitch", ["1031_2", "1031_3"])
def test_obp_landmarks_import(obp_dir, pitch):
    motion, rep = capture.load_motion(obp_dir / "landmarks_1031.csv", pitch=pitch, return_fit=True)
    assert motion.q.shape == (presets.N_SAMPLES, 12)
    assert rep.stature == pytest.approx(1.9304) and rep.handedness == "right"
    for k in ("shoulder", "elbow", "wrist", "hand"):
        assert rep.residual_rms[k] < ARM_RMS_TOL, (k, rep.residual_rms)
    _assert_trunk_follows_the_thorax(motion, rep)
    from jaxpitch.capture import validate  # the joint-centre format against OBP's values for the pitch, as the C3D

    r = validate.validation_row(rep, motion)
    assert abs(r["capture_torso_velo"] / r["max_torso_rotational_velo_obp"] - 1) <= CAPTURE_TORSO_RTOL, r
    assert abs(r["max_torso_rotational_velo_ratio"] - 1) <= TORSO_RTOL, r
    assert abs(r["max_elbow_extension_velo_ratio"] - 1) <= ELBOW_EXTENSION_RTOL, r
    assert all(abs(r[f"{k}_mass_scaled_ratio"] - 1) <= MOMENT_RTOL for k in validate.MOMENTS), r
    # release: the file's BR_time anchors the window; the paper's rule on the fit agrees
    assert rep.release_source == "BR_time"
    assert abs(rep.rule_release_time - rep.release_time) < RELEASE_TOL
    assert rep.window_start <= rep.release_time <= rep.window_start + presets.MOTION_DURATION
    assert np.max(np.abs(np.diff(np.asarray(motion.q)[:, 3:], axis=0))) < STEP_TOL


def test_obp_explicit_window_too_long_raises(obp_dir):
    """An explicit window is never shifted: 1031_2 ends 0.186 s after release."""
    with pytest.raises(capture.CaptureError, match="too short"):
        capture.load_motion(obp_dir / "landmarks_1031.csv", pitch="1031_2", window=capture.PAPER_WINDOW)


def test_c3d_import(obp_dir):
    pytest.importorskip("ezc3d")
    path = obp_dir / "000874_001562_73_211_003_FF_918.c3d"
    motion, rep = capture.load_motion(path, return_fit=True)
    assert motion.q.shape == (presets.N_SAMPLES, 12)
    assert rep.release_source == "hand speed rule"
    assert rep.stature == pytest.approx(73 * 0.0254)  # from the OBP file name
    for k in ("shoulder", "elbow", "wrist", "hand"):
        assert rep.residual_rms[k] < ARM_RMS_TOL, (k, rep.residual_rms)
    _assert_trunk_follows_the_thorax(motion, rep)
    assert abs(rep.rule_release_time - rep.release_time) < RELEASE_TOL
    # plausible segments for a 1.85 m pitcher
    assert 0.25 < float(rep.arm.dh[2, 2]) < 0.45 and 0.2 < -float(rep.arm.dh[4, 2]) < 0.35


# ---------------------------------------------------------------------------
# Bad files
# ---------------------------------------------------------------------------
@pytest.fixture
def good_csv(tmp_path, synthetic):
    t, q = synthetic
    return write_landmarks(tmp_path / "good.csv", {"s_1": (t, joint_centres(default_arm(), q))})


def _raises(path, *needles, **kw):
    with pytest.raises(capture.CaptureError) as e:
        capture.load_motion(path, **kw)
    msg = str(e.value)
    assert path.name in msg, msg
    for n in needles:
        assert n in msg, (n, msg)
    assert "\n" not in msg
    return msg


def test_missing_file(tmp_path):
    _raises(tmp_path / "nope.csv", "no such file")


def test_missing_columns(tmp_path, good_csv):
    rows = _csv_rows(good_csv)
    drop = [rows[0].index("elbow_jc_y"), rows[0].index("hand_jc_z")]
    rows = [[c for i, c in enumerate(r) if i not in drop] for r in rows]
    _raises(_write_rows(tmp_path / "cols.csv", rows), "missing columns", "elbow_jc_y", "hand_jc_z")


def test_nan_gap_named(tmp_path, good_csv):
    rows = _csv_rows(good_csv)
    col = rows[0].index("elbow_jc_y")
    for i in range(10, 15):
        rows[1 + i][col] = ""
    rows[1 + 40][col] = "nan"
    _raises(_write_rows(tmp_path / "gap.csv", rows), "elbow_jc_y", "10-14, 40", "not filled")


def test_millimetres_detected(tmp_path, good_csv):
    rows = _csv_rows(good_csv)
    pos = [i for i, h in enumerate(rows[0]) if h.endswith(("_x", "_y", "_z"))]
    for r in rows[1:]:
        for i in pos:
            r[i] = repr(1000 * float(r[i]))
    _raises(_write_rows(tmp_path / "mm.csv", rows), "implausible segment lengths", "millimetres")


def test_too_short(tmp_path, synthetic):
    t, q = synthetic
    n = int(0.5 * FS)  # 0.5 s < the 0.86 s window
    path = write_landmarks(tmp_path / "short.csv", {"s_1": (t[:n], joint_centres(default_arm(), q[:n]))}, br=0.3)
    _raises(path, "too short")


def test_pitch_selection(tmp_path, synthetic):
    t, q = synthetic
    pts = joint_centres(default_arm(), q)
    path = write_landmarks(tmp_path / "two.csv", {"a_1": (t, pts), "a_2": (t, pts)})
    _raises(path, "unknown pitch", "'b_7'", "a_1, a_2", pitch="b_7")
    _raises(path, "2 pitches", "a_1, a_2", "pitch=")


def test_bad_q_csv(tmp_path):
    t = presets.TIME_STEP * np.arange(50)
    q = true_q(t)
    header = ["time"] + [f"theta{i}" for i in range(12)]
    rows = [header] + [[repr(float(a))] + [repr(float(v)) for v in b] for a, b in zip(t, q)]
    _raises(_write_rows(tmp_path / "q_missing.csv", [[c for j, c in enumerate(r) if j != 6] for r in rows]),
            "missing columns", "theta5")
    deg = [header] + [[r[0]] + r[1:4] + [repr(math.degrees(float(v))) for v in r[4:]] for r in rows[1:]]
    _raises(_write_rows(tmp_path / "q_deg.csv", deg), "degrees")
    rows[1 + 3][3] = ""  # theta2 of frame 3 (0-based)
    _raises(_write_rows(tmp_path / "q_nan.csv", rows), "theta2", "frames 3 (0-based)")


def test_unknown_kind(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("a,b\n1,2\n")
    _raises(path, "neither a joint-centre CSV")
    other = tmp_path / "x.trc"
    other.write_text("")
    _raises(other, "unknown file type")


def test_c3d_without_ezc3d(tmp_path, monkeypatch):
    path = tmp_path / "t.c3d"
    path.write_bytes(b"\0" * 512)
    monkeypatch.setitem(sys.modules, "ezc3d", None)  # import ezc3d -> ImportError
    with pytest.raises(ImportError, match=r'pip install "jaxpitch\[c3d\]"'):
        capture.load_motion(path)


def test_c3d_missing_marker_and_gap(tmp_path, obp_dir):
    """C3D files written with ezc3d from the OBP trial, with a marker removed / a gap."""
    ezc3d = pytest.importorskip("ezc3d")
    src = ezc3d.c3d(str(obp_dir / "000874_001562_73_211_003_FF_918.c3d"))
    labels = list(src["parameters"]["POINT"]["LABELS"]["value"])
    pts = np.asarray(src["data"]["points"])

    def write(name, labels_out, data):
        c = ezc3d.c3d()
        c["parameters"]["POINT"]["RATE"]["value"] = [360.0]
        c["parameters"]["POINT"]["LABELS"]["value"] = labels_out
        c["parameters"]["POINT"]["UNITS"]["value"] = ["m"]
        c["data"]["points"] = data
        out = tmp_path / name
        c.write(str(out))
        return out

    keep = [i for i, lab in enumerate(labels) if lab != "RMELB"]
    _raises(write("nomelb.c3d", [labels[i] for i in keep], pts[:, keep]), "missing markers", "RMELB")
    gap = pts.copy()
    gap[:3, labels.index("RWRA"), 100:104] = np.nan
    _raises(write("gap.c3d", labels, gap), "marker RWRA", "100-103")
    wrong = write("units.c3d", labels, pts)  # metres, but the file says mm
    c = ezc3d.c3d(str(wrong))
    c["parameters"]["POINT"]["UNITS"]["value"] = ["mm"]
    c.write(str(wrong))
    _raises(wrong, "implausible segment lengths", "POINT:UNITS says 'mm'")


def test_c3d_subject_prefixed_labels_import_and_two_subjects_are_named(tmp_path, obp_dir):
    """``Name:RSHO`` and ``Skeleton_001_RSHO`` read as RSHO; a file with two subjects' markers names both."""
    ezc3d = pytest.importorskip("ezc3d")
    from jaxpitch.capture.readers import _read_c3d

    src_path = obp_dir / "000874_001562_73_211_003_FF_918.c3d"
    src = ezc3d.c3d(str(src_path))
    labels = list(src["parameters"]["POINT"]["LABELS"]["value"])
    plain = _read_c3d(src_path, None)

    def relabelled(name, new_labels):
        c = ezc3d.c3d(str(src_path))
        c["parameters"]["POINT"]["LABELS"]["value"] = new_labels
        out = tmp_path / name
        c.write(str(out))
        return out

    for name, prefix in (("colon.c3d", "Pitcher 7:"), ("skeleton.c3d", "Skeleton_001_")):
        got = _read_c3d(relabelled(name, [prefix + lab for lab in labels]), None)
        assert got.handedness == plain.handedness and set(got.points) == set(plain.points), name
        for k, v in plain.points.items():
            np.testing.assert_array_equal(got.points[k], v, err_msg=f"{name} {k}")
    two = [("A:" if i % 2 else "B:") + lab for i, lab in enumerate(labels)]
    _raises(relabelled("two.c3d", two), "2 subjects", "'A'", "'B'")


def test_a_trunk_that_hops_between_branches_is_named(obp_dir, tmp_path):
    """A fit whose trunk turns faster than any of OBP's 411 fastballs warns with the file and the frames.

    OBP 1031_3 without its thorax columns: the trunk is placed by the hip and shoulder alone and turns at
    2,193 deg/s; with them (the file as OBP wrote it) it follows the thorax and stays below the bound.
    """
    rows = _csv_rows(obp_dir / "landmarks_1031.csv")
    keep = [i for i, h in enumerate(rows[0]) if not h.startswith("thorax_")]
    bare = _write_rows(tmp_path / "no_thorax.csv", [[r[i] for i in keep] for r in rows])
    with pytest.warns(capture.CaptureWarning, match=r"no_thorax.csv \(pitch 1031_3\).*trunk rotation rate up to "
                                                    r"\d+ deg/s at frames [\d, -]+ of the window.*above 2074 deg/s"):
        capture.load_motion(bare, pitch="1031_3")
    with warnings.catch_warnings():
        warnings.simplefilter("error", capture.CaptureWarning)
        capture.load_motion(obp_dir / "landmarks_1031.csv", pitch="1031_3")


def test_every_obp_c3d_pitch_imports_as_that_pitchers_pitch(obp_dir):
    """All twelve pitchers' fastballs in ../shared/data/obp (seven right-, four left-handed in c3d/), each against
    OBP's own poi_metrics.csv values for the same pitch (capture.validate: like with like, docs/capture.md).

    Asserted where the model reaches the goal: arm residuals, a trunk within the rate bound, the captured
    thorax's own axial velocity (so the thorax and its definition are OBP's), elbow extension, and the two
    moments with the arm at the pitcher's body mass. The goals it misses (the model trunk's torso velocity on
    two pitches, shoulder internal rotation velocity) are in the validation table with their ratios.
    """
    pytest.importorskip("ezc3d")
    from jaxpitch.capture import validate

    files = sorted((obp_dir / "c3d").glob("*.c3d")) + sorted(obp_dir.glob("*.c3d"))
    if len(files) < 2:
        pytest.skip(f"the OBP C3D pitches are not in {obp_dir / 'c3d'}")
    rows = []
    for path in files:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", capture.CaptureWarning)
            motion, rep = capture.load_motion(path, return_fit=True)
        assert not [w for w in caught if "trunk rotation rate" in str(w.message)], path.name
        assert motion.q.shape == (presets.N_SAMPLES, 12), path.name
        for k in ("shoulder", "elbow", "wrist", "hand"):
            assert rep.residual_rms[k] < ARM_RMS_TOL, (path.name, k, rep.residual_rms)
        _assert_trunk_follows_the_thorax(motion, rep)
        rows.append(validate.validation_row(rep, motion) | {"hand": rep.handedness})
    assert [r["hand"] for r in rows].count("left") >= 4, rows  # the left-handers are detected, mirrored and fitted
    for r in rows:
        name = r["source"]
        assert r["peak_trunk_rate_deg_s"] < capture.common.TRUNK_RATE_LIMIT_DEG_S, name
        assert abs(r["capture_torso_velo"] / r["max_torso_rotational_velo_obp"] - 1) <= CAPTURE_TORSO_RTOL, name
        assert abs(r["max_elbow_extension_velo_ratio"] - 1) <= ELBOW_EXTENSION_RTOL, (name, r)
        for k in validate.MOMENTS:
            assert abs(r[f"{k}_mass_scaled_ratio"] - 1) <= MOMENT_RTOL, (name, k, r[f"{k}_mass_scaled_ratio"])
            assert r[f"{k}_ratio"] < r[f"{k}_mass_scaled_ratio"]  # every OBP pitcher is heavier than Table 1's arm


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------
def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "experiments.import_capture", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=120)


def test_cli_bad_file_one_line_error(tmp_path, good_csv):
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    rows = _csv_rows(good_csv)
    rows = [[c for i, c in enumerate(r) if i != rows[0].index("wrist_jc_x")] for r in rows]
    bad = _write_rows(tmp_path / "bad.csv", rows)
    res = _cli(bad, "--out", tmp_path / "out", cwd=root)
    assert res.returncode != 0
    err = res.stderr.strip()
    assert "Traceback" not in res.stderr and len(err.splitlines()) == 1, res.stderr
    assert "bad.csv" in err and "wrist_jc_x" in err
    helped = _cli("--help", cwd=root)
    assert helped.returncode == 0
    for opt in ("--pitch", "--out", "--kind", "--handedness", "--filter-hz", "--no-filter", "--window", "--pronation",
                "--save-q"):
        assert opt in helped.stdout


def test_cli_prints_fit_and_writes_plot(tmp_path, good_csv, capsys):
    """The CLI's happy path, in-process (reuses the compiled fit; the error path runs as a subprocess above)."""
    from jaxpitch.jobs import import_capture

    out = tmp_path / "out"
    assert import_capture.main([str(good_csv), "--out", str(out), "--no-filter", "--save-q"]) == 0
    stdout = capsys.readouterr().out
    for needle in ("residual", "hip", "hand", "release: 0.8000 s (BR_time)", "speed at release", "import_fit.png"):
        assert needle in stdout, (needle, stdout)
    png = out / "import_fit.png"
    assert png.is_file() and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capture.load_motion(out / "motion_q.csv").q.shape == (presets.N_SAMPLES, 12)


def test_cli_imports_every_pitch_of_a_folder_with_progress_and_a_validation_table(tmp_path, good_csv, capsys):
    """A folder: each joint-centre CSV's every pitch (not its sidecars), one progress line each, validation.csv
    with one row per pitch; an OBP-less pitch gets NaN ratios, not an invented reference. An empty folder
    is one named error."""
    import csv as csv_module

    from jaxpitch.jobs import import_capture

    folder = tmp_path / "captures"
    folder.mkdir()
    rows = _csv_rows(good_csv)
    _write_rows(folder / "two.csv", rows + [["s_2"] + r[1:] for r in rows[1:]])
    (folder / "metadata.csv").write_text("session_pitch,session_mass_kg\ns_1,80\n")  # a sidecar, not a pitch
    out = tmp_path / "out"
    assert import_capture.main([str(folder), "--out", str(out), "--no-filter"]) == 0
    stdout = capsys.readouterr().out
    assert "[1/2] two.csv pitch" in stdout and "[2/2] two.csv pitch s_2" in stdout and "ETA" in stdout, stdout
    with open(out / "validation.csv", newline="") as f:
        table = list(csv_module.DictReader(f))
    assert [r["session_pitch"] for r in table] == [rows[1][0], "s_2"]
    assert all(r["max_elbow_extension_velo_ratio"] == "nan" for r in table)
    assert (out / "validation.md").is_file() and (out / "validation.png").read_bytes()[:4] == b"\x89PNG"
    empty = tmp_path / "nothing"
    empty.mkdir()
    with pytest.raises(capture.CaptureError, match="nothing: a folder with no C3D file and no joint-centre CSV"):
        import_capture.run(import_capture._parser().parse_args([str(empty), "--out", str(tmp_path / "o2")]))


# ---------------------------------------------------------------------------
# Nothing silent (issue 12): named errors and warnings
# ---------------------------------------------------------------------------
def test_bom_prefixed_csv_is_read(tmp_path, good_csv):
    """Excel's "CSV UTF-8" starts with a byte-order mark: still valid CSV."""
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + good_csv.read_bytes())
    m_bom = capture.load_motion(bom, filter_hz=None)
    m = capture.load_motion(good_csv, filter_hz=None)
    np.testing.assert_array_equal(np.asarray(m_bom.q), np.asarray(m.q))


def test_joint_angle_file_named(tmp_path):
    path = tmp_path / "joint_angles.csv"
    path.write_text("session_pitch,time,shoulder_angle_x,shoulder_angle_y,elbow_angle_x\n1_1,0.0,1,2,3\n")
    _raises(path, "OBP joint-angle file", "landmarks")


def test_rows_ending_before_release_named(tmp_path, good_csv):
    rows = _csv_rows(good_csv)
    it = rows[0].index("time")
    cut = [rows[0]] + [r for r in rows[1:] if float(r[it]) < BR - 0.1]  # the recording stops before BR_time
    path = _write_rows(tmp_path / "cut.csv", cut)
    _raises(path, "BR_time 0.8000 s is outside the recorded rows", "truncated", filter_hz=None)


def test_spike_is_warned_with_its_frames(tmp_path, good_csv):
    rows = _csv_rows(good_csv)
    ix = rows[0].index("wrist_jc_x")
    rows[101][ix] = str(float(rows[101][ix]) + 5.0)  # frame 100 (0-based) 5 m off
    path = _write_rows(tmp_path / "spike.csv", rows)
    with pytest.warns(capture.CaptureWarning, match=r"wrist jumps at frames 99-101"):
        _, rep = capture.load_motion(path, filter_hz=None, return_fit=True)
    assert any("wrist jumps" in w for w in rep.warnings)


@pytest.mark.parametrize("kw, needle", [
    (dict(pronation=math.nan), "pronation: expected a finite number"),
    (dict(pronation=math.inf), "pronation: expected a finite number"),
    (dict(stature=math.nan), "stature: expected a finite number"),
    (dict(stature=180.0), "stature: expected a body height in metres"),
    (dict(window=(math.inf, 0.2)), "window: expected two finite times"),
    (dict(filter_hz=math.nan), "filter_hz: expected a positive cut-off"),
])
def test_non_finite_options_rejected(good_csv, kw, needle):
    _raises(good_csv, needle, "CLI: --", **kw)


def test_defaults_are_reported_with_their_source(good_csv):
    _, rep = capture.load_motion(good_csv, filter_hz=None, stature=1.8, return_fit=True)
    assert rep.assumed["stature"] == (1.8, "argument")
    assert rep.assumed["window"][1].startswith("default")
    assert rep.assumed["pronation_deg"][1].startswith("default")
    assert rep.assumed["handedness"][1] != ""


def test_sidecars_found_in_the_obp_repository_layout(tmp_path, synthetic):
    """data/full_sig/landmarks.csv with data/metadata.csv and data/poi/poi_metrics.csv (OBP's repository)."""
    t, q = synthetic
    (tmp_path / "full_sig").mkdir()
    (tmp_path / "poi").mkdir()
    path = write_landmarks(tmp_path / "full_sig" / "landmarks.csv", {"9_1": (t, joint_centres(default_arm(), q))})
    (tmp_path / "metadata.csv").write_text("session_pitch,session_height_m\n9_1,1.80\n")
    (tmp_path / "poi" / "poi_metrics.csv").write_text("session_pitch,p_throws\n9_1,R\n")
    _, rep = capture.load_motion(path, filter_hz=None, return_fit=True)
    assert rep.stature == pytest.approx(1.80) and "metadata.csv" in rep.assumed["stature"][1]
    assert "poi_metrics.csv" in rep.assumed["handedness"][1]


def _obp_rows(obp_dir, pitch):
    with open(obp_dir / "landmarks_1031.csv", newline="") as f:
        rows = list(csv.reader(f))
    return [rows[0]] + [r for r in rows[1:] if r[0] == pitch]


def test_handedness_detected_from_the_data_without_sidecars(tmp_path, obp_dir):
    """1031_2 copied away from its sidecars is detected right-handed; mirrored (y -> -y), left-handed,
    and the mirrored fit has the same layback (the issue: 52 deg instead of 128 when taken as right)."""
    rows = _obp_rows(obp_dir, "1031_2")
    plain = _write_rows(tmp_path / "right.csv", rows)
    ys = [i for i, h in enumerate(rows[0]) if h.endswith("_y")]
    mirrored = [rows[0]] + [[(str(-float(c)) if i in ys and c not in ("", "NA") else c) for i, c in enumerate(r)]
                            for r in rows[1:]]
    left = _write_rows(tmp_path / "left.csv", mirrored)
    m_r, rep_r = capture.load_motion(plain, return_fit=True)
    m_l, rep_l = capture.load_motion(left, return_fit=True)
    assert rep_r.handedness == "right" and rep_r.assumed["handedness"][1].startswith("detected")
    assert rep_l.handedness == "left" and rep_l.assumed["handedness"][1].startswith("detected")
    er_r, er_l = (np.degrees(np.asarray(m.q)[:, 7]).max() for m in (m_r, m_l))
    assert er_l == pytest.approx(er_r, abs=MIRROR_ER_TOL_DEG)
    assert "stature" in rep_r.assumed and rep_r.assumed["stature"][1].startswith("estimated")


def test_truncated_c3d_named(tmp_path, obp_dir):
    pytest.importorskip("ezc3d")
    src = next(obp_dir.glob("*.c3d"))
    data = src.read_bytes()
    cut = tmp_path / src.name
    cut.write_bytes(data[: 3 * len(data) // 4])
    _raises(cut, "header declares 592 frames but 442 were read", "truncated")


def test_cli_errors_exit_2_in_cli_terms(tmp_path, good_csv):
    import pathlib

    root = pathlib.Path(__file__).resolve().parents[1]
    two = _write_rows(tmp_path / "two.csv", _csv_rows(good_csv) + [["s_2"] + r[1:] for r in _csv_rows(good_csv)[1:]])
    for args, needle in (((two, "--pitch", "s_9"), "'s_9'"), ((good_csv, "--pronation", "nan"), "--pronation DEG"),
                         ((good_csv, "--window", "1"), "--window"), ((good_csv, "--stature", "x"), "--stature")):
        res = _cli(*args, "--out", tmp_path / "o", cwd=root)
        err = res.stderr.strip()
        assert res.returncode == 2, (args, res.stderr)
        assert "Traceback" not in res.stderr and len(err.splitlines()) == 1 and needle in err, (args, err)


def test_glove_side_lean_fits_on_the_forward_trunk_branch(tmp_path, obp_dir):
    """1031_2 with the throwing arm moved across the lead hip (shoulder 0.09 m glove-side of it at release):
    without the facing hinge the fit flipped onto the mirrored trunk branch (trunk facing away from the
    chest, horizontal adduction up to 463 deg); now the trunk keeps facing the captured glove shoulder."""
    rows = _obp_rows(obp_dir, "1031_2")
    h = rows[0]
    t = np.array([float(r[h.index("time")]) for r in rows[1:]])
    i = int(np.argmin(np.abs(t - float(rows[1][h.index("BR_time")]))))
    shift = LEAN_AT_RELEASE - (float(rows[1 + i][h.index("shoulder_jc_y")]) - float(rows[1 + i][h.index("lead_hip_y")]))
    for r in rows[1:]:
        for name in ("shoulder_jc_y", "elbow_jc_y", "wrist_jc_y", "hand_jc_y"):
            k = h.index(name)
            r[k] = str(float(r[k]) + shift)
    path = _write_rows(tmp_path / "lean.csv", rows)
    for side in ("metadata.csv", "poi_metrics.csv"):
        (tmp_path / side).write_bytes((obp_dir / side).read_bytes())
    motion, rep = capture.load_motion(path, return_fit=True)
    assert not [w for w in rep.warnings if "faces away" in w or "outside its range" in w], rep.warnings
    hadd = np.degrees(np.asarray(motion.q)[:, 5])
    lo, hi = presets.JOINT_RANGES_DEG[0]
    assert lo - capture.RANGE_WARNING_DEG <= hadd.min() and hadd.max() <= hi + capture.RANGE_WARNING_DEG
    for k in ("shoulder", "elbow", "wrist", "hand"):
        assert rep.residual_rms[k] < ARM_RMS_TOL, (k, rep.residual_rms[k])


def test_fitted_angles_against_obp_joint_angles(obp_dir):
    """1031_2: the fit against OBP's own joint angles, within the tolerances of docs/capture.md.

    Elbow flexion is the same quantity in both (RMS over the window); the shoulder angles differ by
    definition (OBP: thorax Euler angles; the model: D-H angles on a rigid trunk without lateral
    tilt), so they are compared at MER and release, where the trunk faces the target."""
    _, rep = capture.load_motion(obp_dir / "landmarks_1031.csv", pitch="1031_2", return_fit=True)
    a = rep.angles
    assert a is not None and set(a) == set(capture.JOINT_ANGLE_MAP)
    assert a["elbow_flexion"]["rms"] < ELBOW_FLEXION_RMS_TOL_DEG
    for e in ("MER", "BR"):
        assert abs(a["shoulder_external_rotation"]["events"][e]) < SHOULDER_EVENT_TOL_DEG
        assert abs(a["elbow_flexion"]["events"][e]) < SHOULDER_EVENT_TOL_DEG
    assert abs(a["shoulder_horizontal_adduction"]["events"]["BR"]) < SHOULDER_EVENT_TOL_DEG
    # abduction absorbs the trunk's lateral tilt, which the model's trunk cannot take: larger, one-signed
    assert 0.0 < a["shoulder_abduction"]["events"]["BR"] < ABDUCTION_TILT_TOL_DEG


def test_fit_joint_limits_pull_a_hyperextended_elbow_back(monkeypatch):
    """One frame whose joint centres say elbow flexion -45 deg (hyperextended past 0 - 20 deg):
    the fit's limit hinge pulls it back towards the limit; without it (LIMIT_WEIGHT = 0) the fit
    reproduces -45 deg."""
    import jax

    arm = dataclasses.replace(default_arm(), handedness="right")
    hand_point = jnp.asarray(arm.hand_end) * (HAND_DIST / float(jnp.linalg.norm(arm.hand_end)))
    q_true = jnp.zeros(12).at[2].set(0.9).at[6].set(math.radians(90.0)).at[8].set(math.radians(-45.0))
    q_true = q_true.at[9].set(capture.DEFAULT_PRONATION)
    meas = capture.fit._points_rh(arm, hand_point, q_true)
    weights = jnp.ones(5)

    def fit():
        lm = jax.jit(lambda q0: capture.fit._lm(arm, hand_point, meas, weights, capture.DEFAULT_PRONATION,
                                            jnp.ones(12), q0, 60))
        return math.degrees(float(lm(q_true)[0][8]))

    with_limits = fit()
    monkeypatch.setattr(capture.fit, "LIMIT_WEIGHT", 0.0)  # the module whose global the fit reads
    without = fit()
    assert without == pytest.approx(-45.0, abs=0.1)
    assert with_limits > -45.0 + 1.0
