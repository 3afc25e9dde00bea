"""Reconstruct joint centres from digitised video: DLT calibration, 3-D reconstruction, a landmarks CSV.

    python -m experiments.reconstruct --control control.csv --points digitised.csv --out landmarks.csv

The path from two or more ordinary cameras to the model: each camera is calibrated
by the 11-parameter DLT from control points (:func:`jaxpitch.dlt.calibrate`), the
digitised joint centres are reconstructed in 3-D (:func:`jaxpitch.dlt.reconstruct`)
and written as an OBP-style joint-centre CSV, which ``load_motion`` /
``python -m experiments.import_capture`` / ``sweep_balls --initial-motion`` read.

Input files (CSV, one header row):

``--control``: ``camera, X, Y, Z, u, v``: one row per control point seen by a camera;
    X, Y, Z world coordinates [m] (x towards the target, z up, as the model's world
    frame), u, v image coordinates [any image unit, per camera]; >= 6 non-coplanar
    points per camera.
``--points``: ``time, camera, point, u, v``: one row per digitised joint centre per
    camera and frame; ``time`` [s] on a uniform grid, ``point`` one of hip (the hip
    opposite the throwing arm), shoulder, elbow, wrist, hand; a missing row means the
    camera does not see the point then. Every point must be seen by >= 2 cameras in
    every frame.

Bad files give one error line naming the file and the problem (exit status 2).
"""

from __future__ import annotations

import argparse
import csv
import os
import sys

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the reconstruction

import numpy as np  # noqa: E402

from jaxpitch.jobs.cli import ArgumentParser, run_guarded  # noqa: E402


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.reconstruct", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--control", required=True, metavar="FILE", help="control points: camera,X,Y,Z,u,v")
    p.add_argument("--points", required=True, metavar="FILE", help="digitised joint centres: time,camera,point,u,v")
    p.add_argument("--out", required=True, metavar="FILE", help="landmarks CSV to write (OBP columns)")
    return p.parse_args(argv)


def _rows(path, columns):
    """The rows of a CSV as dicts, after checking the header has ``columns``; CaptureError names the file."""
    from jaxpitch.capture import CaptureError

    if not os.path.isfile(path):
        raise CaptureError(f"{path}: file not found")
    with open(path, newline="", encoding="utf-8-sig") as f:
        reader = csv.DictReader(f)
        header = [h.strip() for h in (reader.fieldnames or [])]
        missing = [c for c in columns if c not in header]
        if missing:
            raise CaptureError(f"{path}: missing column(s) {', '.join(missing)} (expected {', '.join(columns)})")
        rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k is not None} for r in reader]
    if not rows:
        raise CaptureError(f"{path}: no data rows")
    return rows


def _number(path, row_no, row, name):
    from jaxpitch.capture import CaptureError

    try:
        x = float(row[name])
    except ValueError:
        raise CaptureError(f"{path}: row {row_no}: {name} = {row[name]!r} is not a number") from None
    if not np.isfinite(x):
        raise CaptureError(f"{path}: row {row_no}: {name} is not finite")
    return x


def read_control(path) -> dict:
    """camera -> (world points [m] (N, 3), image points (N, 2)) from a control-point CSV."""
    from jaxpitch.capture import CaptureError
    from jaxpitch.dlt import MIN_CALIBRATION_POINTS

    cams: dict = {}
    for i, r in enumerate(_rows(path, ("camera", "X", "Y", "Z", "u", "v")), start=2):
        w = [_number(path, i, r, c) for c in ("X", "Y", "Z")]
        uv = [_number(path, i, r, c) for c in ("u", "v")]
        cams.setdefault(r["camera"], ([], []))
        cams[r["camera"]][0].append(w)
        cams[r["camera"]][1].append(uv)
    for cam, (w, _) in cams.items():
        if len(w) < MIN_CALIBRATION_POINTS:
            raise CaptureError(f"{path}: camera {cam!r} has {len(w)} control points, the DLT needs at least "
                               f"{MIN_CALIBRATION_POINTS} (non-coplanar)")
    if len(cams) < 2:
        raise CaptureError(f"{path}: {len(cams)} camera(s) calibrated; reconstruction needs at least 2")
    return {c: (np.asarray(w), np.asarray(uv)) for c, (w, uv) in cams.items()}


def read_points(path, cameras) -> tuple:
    """(times [s] (T,), image points (V, T * 5, 2) with NaN where unseen, mask (V, T * 5)) from a digitised CSV."""
    from jaxpitch.capture import JOINT_CENTRES, CaptureError

    seen = {}
    for i, r in enumerate(_rows(path, ("time", "camera", "point", "u", "v")), start=2):
        if r["camera"] not in cameras:
            raise CaptureError(f"{path}: row {i}: camera {r['camera']!r} is not in the control file "
                               f"(calibrated: {', '.join(cameras)})")
        if r["point"] not in JOINT_CENTRES:
            raise CaptureError(f"{path}: row {i}: point {r['point']!r} is not one of {', '.join(JOINT_CENTRES)}")
        key = (r["camera"], _number(path, i, r, "time"), r["point"])
        if key in seen:
            raise CaptureError(f"{path}: row {i}: {key[2]} at t = {key[1]:g} s in camera {key[0]!r} given twice")
        seen[key] = (_number(path, i, r, "u"), _number(path, i, r, "v"))
    t = np.unique([k[1] for k in seen])
    if t.size < 2:
        raise CaptureError(f"{path}: expected at least 2 distinct times, got {t.size}")
    frame = {tt: j for j, tt in enumerate(t.tolist())}
    cams, n_p = list(cameras), len(JOINT_CENTRES)
    uv = np.full((len(cams), t.size * n_p, 2), np.nan)
    for (cam, tt, point), val in seen.items():
        uv[cams.index(cam), frame[tt] * n_p + JOINT_CENTRES.index(point)] = val
    mask = np.isfinite(uv[..., 0])
    views = mask.sum(axis=0)
    if np.any(views < 2):
        bad = np.flatnonzero(views < 2)
        first = bad[0]
        raise CaptureError(f"{path}: {bad.size} joint-centre sample(s) seen by fewer than 2 cameras, first "
                           f"{JOINT_CENTRES[first % n_p]} at t = {t[first // n_p]:g} s; every point needs 2 views")
    return t, uv, mask


def main(argv=None) -> int:
    return run_guarded("reconstruct", _run, parse_args(argv))


def _run(args) -> int:
    from jaxpitch import dlt
    from jaxpitch.capture import JOINT_CENTRES, OBP_COLUMNS
    from jaxpitch.files import atomic_write_text

    control = read_control(args.control)
    cams = list(control)
    calib = {c: dlt.calibrate(*control[c]) for c in cams}
    for c in cams:
        print(f"reconstruct: camera {c}: {len(control[c][0])} control points, RMS reprojection error "
              f"{float(calib[c].rms_residual):.3g} image units")
    t, uv, mask = read_points(args.points, cams)
    rec = dlt.reconstruct(np.stack([np.asarray(calib[c].params) for c in cams]), uv, mask)
    pts = np.asarray(rec.points).reshape(t.size, len(JOINT_CENTRES), 3)
    res = np.asarray(rec.residual)
    print(f"reconstruct: {t.size} frames x {len(JOINT_CENTRES)} joint centres from {len(cams)} cameras; "
          f"reprojection residual median {np.nanmedian(res):.3g}, max {np.nanmax(res):.3g} image units")
    header = ["time"] + [f"{OBP_COLUMNS[j]}_{c}" for j in JOINT_CENTRES for c in "xyz"]
    lines = [",".join(header)]
    for k in range(t.size):
        lines.append(",".join([repr(float(t[k]))] + [repr(float(v)) for v in pts[k].reshape(-1)]))
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    print(f"reconstruct: wrote {args.out}; import it with: python -m experiments.import_capture {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
