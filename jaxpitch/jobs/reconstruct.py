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
import os
import sys

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the reconstruction

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

import numpy as np  # noqa: E402

from jaxpitch.jobs.cli import (  # noqa: E402
    ArgumentParser, add_logging_options, check_out_folder, job_logger, run_guarded,
)

#: The job's lines (--quiet: none; jaxpitch.jobs.cli).
log = job_logger("reconstruct")


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.reconstruct", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--control", required=True, metavar="FILE", help="control points: camera,X,Y,Z,u,v")
    p.add_argument("--points", required=True, metavar="FILE", help="digitised joint centres: time,camera,point,u,v")
    p.add_argument("--out", required=True, metavar="FILE", help="landmarks CSV to write (OBP columns)")
    add_logging_options(p)
    return p.parse_args(argv)


def _table(path, numeric, labels) -> dict:
    """The columns of a CSV: ``numeric`` ones as finite float arrays, ``labels`` as stripped strings.

    Read by the capture readers' CSV helpers (BOM, unreadable text, non-numeric and empty
    values: a CaptureError naming the file, the column and the 0-based rows).
    """
    from jaxpitch.capture import CaptureError
    from jaxpitch.capture.filters import _check_finite
    from jaxpitch.capture.readers import _column, _read_csv, _require_rows

    if os.path.isdir(path):
        raise CaptureError(f"{path}: is a folder; expected a CSV file")
    if not os.path.isfile(path):
        raise CaptureError(f"{path}: file not found")
    header, rows = _read_csv(path)
    missing = [c for c in (*labels, *numeric) if c not in header]
    if missing:
        raise CaptureError(f"{path}: missing column(s) {', '.join(missing)} "
                           f"(expected {', '.join((*labels, *numeric))})")
    _require_rows(path, rows, f"rows of {', '.join((*labels, *numeric))}")
    cols = {c: _column(path, header, rows, c) for c in numeric}
    _check_finite(path, cols)
    for c in labels:
        k = header.index(c)
        cols[c] = np.asarray([r[k].strip() if k < len(r) else "" for r in rows])
    return cols


def read_control(path) -> dict:
    """camera -> (world points [m] (N, 3), image points (N, 2)) from a control-point CSV."""
    from jaxpitch.capture import CaptureError
    from jaxpitch.dlt import MIN_CALIBRATION_POINTS

    c = _table(path, ("X", "Y", "Z", "u", "v"), ("camera",))
    world, image = np.stack([c["X"], c["Y"], c["Z"]], axis=1), np.stack([c["u"], c["v"]], axis=1)
    cams = {}
    for cam in dict.fromkeys(c["camera"].tolist()):  # in the file's order
        sel = c["camera"] == cam
        if cam == "":
            raise CaptureError(f"{path}: data row {int(np.flatnonzero(sel)[0])} (0-based): empty camera name")
        if sel.sum() < MIN_CALIBRATION_POINTS:
            raise CaptureError(f"{path}: camera {cam!r} has {sel.sum()} control points, the DLT needs at least "
                               f"{MIN_CALIBRATION_POINTS} (non-coplanar)")
        _check_spread(path, cam, world[sel], image[sel])
        cams[cam] = (world[sel], image[sel])
    if len(cams) < 2:
        raise CaptureError(f"{path}: {len(cams)} camera(s) calibrated; reconstruction needs at least 2")
    return cams


#: Control points whose spread across their thinnest direction is below this share of the widest
#: count as coplanar (or collinear, or one point): the DLT's 11 parameters are then not determined.
FLAT_RTOL = 1e-6


def _check_spread(path, cam, world, image) -> None:
    """Raise when one camera's control points are repeated, collinear or coplanar (named by file and camera).

    Checked on the points themselves, before the calibration is compiled: the singular values of
    the centred world points give their spread along three directions, and the DLT needs all three
    and at least :data:`~jaxpitch.dlt.MIN_CALIBRATION_POINTS` distinct points. Their images must
    span the image plane: points spanning space never project onto one line or one point.
    """
    from jaxpitch.capture import CaptureError
    from jaxpitch.dlt import MIN_CALIBRATION_POINTS

    distinct = np.unique(world, axis=0).shape[0]
    if distinct < MIN_CALIBRATION_POINTS:
        raise CaptureError(f"{path}: camera {cam!r} has {world.shape[0]} control points but only {distinct} distinct "
                           f"ones; the DLT needs at least {MIN_CALIBRATION_POINTS} distinct, non-coplanar points")
    s = np.linalg.svd(world - world.mean(axis=0), compute_uv=False)
    flat = s <= FLAT_RTOL * s[0]
    if flat.any():
        shape = "collinear" if flat[1] else "coplanar"
        raise CaptureError(f"{path}: camera {cam!r}: its {world.shape[0]} control points are {shape} (spread "
                           f"{', '.join(f'{v:.3g}' for v in s)} m along their principal axes); the DLT needs points "
                           "spanning all three dimensions (e.g. a calibration frame, not a wall or a floor)")
    s = np.linalg.svd(image - image.mean(axis=0), compute_uv=False)
    if s[1] <= FLAT_RTOL * s[0]:
        raise CaptureError(f"{path}: camera {cam!r}: the image points (u, v) of its {world.shape[0]} control points "
                           f"lie {'at one point' if s[0] == 0 else 'on one line'}; points spanning space cannot, so "
                           "the u, v columns are wrong (copied or swapped)")


def read_points(path, cameras) -> tuple:
    """(times [s] (T,), image points (V, T * 5, 2) with NaN where unseen, mask (V, T * 5)) from a digitised CSV."""
    from jaxpitch.capture import JOINT_CENTRES, CaptureError
    from jaxpitch.capture.filters import _uniform_rate

    c = _table(path, ("time", "u", "v"), ("camera", "point"))
    cams, n_p = list(cameras), len(JOINT_CENTRES)
    for label, allowed, what in (("camera", cams, "is not in the control file (calibrated: "),
                                 ("point", JOINT_CENTRES, "is not one of (")):
        bad = np.flatnonzero(~np.isin(c[label], allowed))
        if bad.size:
            raise CaptureError(f"{path}: data row {bad[0]} (0-based): {label} {str(c[label][bad[0]])!r} {what}"
                               f"{', '.join(allowed)})")
    t, frame = np.unique(c["time"], return_inverse=True)
    if t.size < 2:
        raise CaptureError(f"{path}: expected at least 2 distinct times, got {t.size}")
    _uniform_rate(t, str(path))  # the landmarks CSV written from it must be importable
    view = np.asarray([cams.index(v) for v in c["camera"]])
    sample = frame * n_p + np.asarray([JOINT_CENTRES.index(p) for p in c["point"]])
    flat = view * (t.size * n_p) + sample
    uniq, count = np.unique(flat, return_counts=True)
    if np.any(count > 1):
        k = np.flatnonzero(flat == uniq[count > 1][0])[1]
        raise CaptureError(f"{path}: data row {k} (0-based): {c['point'][k]} at t = {c['time'][k]:g} s in camera "
                           f"{str(c['camera'][k])!r} given twice")
    uv = np.full((len(cams), t.size * n_p, 2), np.nan)
    uv[view, sample] = np.stack([c["u"], c["v"]], axis=1)
    mask = np.isfinite(uv[..., 0])
    views = mask.sum(axis=0)
    if np.any(views < 2):
        bad = np.flatnonzero(views < 2)
        first = bad[0]
        raise CaptureError(f"{path}: {bad.size} joint-centre sample(s) seen by fewer than 2 cameras, first "
                           f"{JOINT_CENTRES[first % n_p]} at t = {t[first // n_p]:g} s; every point needs 2 views")
    return t, uv, mask


def _check_out(args) -> None:
    """Refuse an --out that is a folder, sits in an unwritable place, or would overwrite an input."""
    if os.path.isdir(args.out):
        raise ValueError(f"--out {args.out}: is a folder; expected the landmarks CSV file to write")
    check_out_folder(os.path.dirname(os.path.abspath(args.out)), "--out")
    for option, given in (("--control", args.control), ("--points", args.points)):
        if os.path.exists(args.out) and os.path.exists(given) and os.path.samefile(args.out, given):
            raise ValueError(f"--out {args.out}: is the {option} file; writing it would overwrite the input")


def main(argv=None) -> int:
    return run_guarded("reconstruct", _run, parse_args(argv))


def _run(args) -> int:
    from jaxpitch import dlt
    from jaxpitch.capture import JOINT_CENTRES, OBP_COLUMNS, CaptureError
    from jaxpitch.files import atomic_write_text

    _check_out(args)
    control = read_control(args.control)
    cams = list(control)
    t, uv, mask = read_points(args.points, cams)  # every file read and checked before anything is compiled
    unused = [c for i, c in enumerate(cams) if not mask[i].any()]
    if unused:
        log.warning(f"{args.points}: camera(s) {', '.join(map(repr, unused))} of {args.control} have no digitised "
                    "points; calibrated but unused")
    calib = {}
    for c in cams:
        try:
            calib[c] = dlt.calibrate(*control[c])
        except ValueError as e:  # a near-degenerate set the spread check let through: name the file and camera
            raise CaptureError(f"{args.control}: camera {c!r}: {e}") from None
    for c in cams:
        log.info(f"reconstruct: camera {c}: {len(control[c][0])} control points, RMS reprojection error "
                 f"{float(calib[c].rms_residual):.3g} image units")
    rec = dlt.reconstruct(np.stack([np.asarray(calib[c].params) for c in cams]), uv, mask)
    pts = np.asarray(rec.points).reshape(t.size, len(JOINT_CENTRES), 3)
    res = np.asarray(rec.residual)
    log.info(f"reconstruct: {t.size} frames x {len(JOINT_CENTRES)} joint centres from {len(cams)} cameras; "
             f"reprojection residual median {np.nanmedian(res):.3g}, max {np.nanmax(res):.3g} image units")
    header = ["time"] + [f"{OBP_COLUMNS[j]}_{c}" for j in JOINT_CENTRES for c in "xyz"]
    lines = [",".join(header)]
    for k in range(t.size):
        lines.append(",".join([repr(float(t[k]))] + [repr(float(v)) for v in pts[k].reshape(-1)]))
    atomic_write_text(args.out, "\n".join(lines) + "\n")
    log.info(f"reconstruct: wrote {args.out}; import it with: python -m experiments.import_capture {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
