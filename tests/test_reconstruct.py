"""python -m experiments.reconstruct: digitised video -> joint centres, on synthetic cameras with known truth."""

import csv

import numpy as np
import pytest

from jaxpitch import dlt
from jaxpitch.capture import JOINT_CENTRES, OBP_COLUMNS
from jaxpitch.jobs import reconstruct
from jaxpitch.kinematics import forward_kinematics
from jaxpitch.model import default_arm
from jaxpitch.motion import default_motion

#: Reconstructed joint centres against the truth [m]: exact projections, so only rounding.
RECON_ATOL = 1e-8


def _camera(centre, target, f=1200.0):
    """DLT parameters of a pinhole camera at ``centre`` looking at ``target`` (K [R | -R c])."""
    c, z = np.asarray(centre, float), np.asarray(target, float) - np.asarray(centre, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    r = np.stack([x, np.cross(z, x), z])
    k = np.array([[f, 0.0, 960.0], [0.0, f, 540.0], [0.0, 0.0, 1.0]])
    return np.asarray(dlt.params_from_projection_matrix(k @ np.hstack([r, -(r @ c)[:, None]])))


CAMERAS = {"left": _camera([3.0, -6.0, 1.5], [1.0, 0.0, 1.2]), "right": _camera([4.0, 6.0, 2.0], [1.0, 0.0, 1.2]),
           "front": _camera([9.0, 0.5, 1.4], [1.0, 0.0, 1.2])}
CONTROL = np.array([[x, y, z] for x in (0.0, 2.0) for y in (-1.0, 1.0) for z in (0.0, 2.0)]
                   + [[1.0, 0.0, 1.0], [0.5, 0.3, 1.7]])


def _truth():
    arm, m = default_arm(), default_motion()
    pose = forward_kinematics(arm, m.q[::10])
    pts = {"hip": pose.hip, "shoulder": pose.shoulder, "elbow": pose.elbow, "wrist": pose.wrist, "hand": pose.hand_end}
    return np.asarray(m.t[::10]), {k: np.asarray(v) for k, v in pts.items()}


def _write(tmp_path, drop=(), control=CONTROL, cameras=CAMERAS):
    """Control and digitised CSVs; ``drop``: (camera, frame, point) rows left out (unseen)."""
    with open(tmp_path / "control.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["camera", "X", "Y", "Z", "u", "v"])
        for cam, p in cameras.items():
            for X, uv in zip(control, np.asarray(dlt.project(p, control))):
                w.writerow([cam, *(repr(float(v)) for v in X), *(repr(float(v)) for v in uv)])
    t, pts = _truth()
    with open(tmp_path / "points.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time", "camera", "point", "u", "v"])
        for cam, p in cameras.items():
            for name in JOINT_CENTRES:
                uv = np.asarray(dlt.project(p, pts[name]))
                for k, tk in enumerate(t):
                    if (cam, k, name) not in drop:
                        w.writerow([repr(float(tk)), cam, name, *(repr(float(v)) for v in uv[k])])
    return t, pts


def _run(tmp_path, capsys):
    rc = reconstruct.main(["--control", str(tmp_path / "control.csv"), "--points", str(tmp_path / "points.csv"),
                           "--out", str(tmp_path / "landmarks.csv")])
    return rc, capsys.readouterr()


def test_reconstructs_the_joint_centres_and_writes_obp_columns(tmp_path, capsys):
    t, pts = _write(tmp_path, drop={("front", 3, "wrist"), ("left", 7, "hand")})  # two samples seen twice only
    rc, out = _run(tmp_path, capsys)
    assert rc == 0, out.err
    assert "RMS reprojection error" in out.out and "import it with" in out.out
    with open(tmp_path / "landmarks.csv") as f:
        rows = list(csv.DictReader(f))
    np.testing.assert_allclose([float(r["time"]) for r in rows], t, rtol=0, atol=1e-15)
    for name in JOINT_CENTRES:
        got = np.array([[float(r[f"{OBP_COLUMNS[name]}_{c}"]) for c in "xyz"] for r in rows])
        np.testing.assert_allclose(got, pts[name], rtol=0, atol=RECON_ATOL, err_msg=name)


@pytest.mark.parametrize("case, needle", [
    ("one_camera", "1 camera(s) calibrated; reconstruction needs at least 2"),
    ("five_control_points", "has 5 control points, the DLT needs at least 6"),
    ("seen_once", "seen by fewer than 2 cameras, first wrist at t ="),
    ("unknown_camera", "camera 'top' is not in the control file"),
])
def test_bad_inputs_are_one_line_errors(tmp_path, capsys, case, needle):
    if case == "one_camera":
        _write(tmp_path, cameras={"left": CAMERAS["left"]})
    elif case == "five_control_points":
        _write(tmp_path, control=CONTROL[:5])
    elif case == "seen_once":
        _write(tmp_path, drop={("front", 2, "wrist"), ("left", 2, "wrist")})
    else:
        _write(tmp_path)
        with open(tmp_path / "points.csv", "a") as f:
            f.write("0.0,top,hip,1.0,2.0\n")
    rc, out = _run(tmp_path, capsys)
    lines = out.err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in out.err, out.err
    assert not (tmp_path / "landmarks.csv").exists()
