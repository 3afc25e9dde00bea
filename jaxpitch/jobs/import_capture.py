"""Import a captured pitch (OBP joint-centre CSV, C3D markers or q CSV) and check the fit.

    python -m experiments.import_capture FILE [--pitch ID] [--out DIR] [options]
    python -m experiments.import_capture FOLDER_OR_FILE [FOLDER_OR_FILE ...] [--out DIR]

One pitch: prints the RMS fit residual per joint centre, the release time (the file's
and the paper's rule on the fitted motion) and the ball-centre and hand-end speeds at
release; writes DIR/import_fit.png: fitted versus measured joint centres (x, y, z)
over time. With --save-q also DIR/motion_q.csv (the imported motion, a q CSV).
Several pitches (a folder: its *.c3d files and joint-centre CSVs, every pitch of a
CSV without --pitch): one progress line each, then DIR/validation.csv, validation.md
and validation.png: each pitch against OBP's own poi_metrics.csv values for it
(:mod:`jaxpitch.capture.validate`). A single OBP pitch gets the same three files.
Every default the import assumed (stature, handedness, window, filter, pronation) is
printed with where it came from; suspicious frames (outliers, large residuals,
non-anatomical angles, a trunk facing away from the chest) are printed as warnings.
Errors (bad arguments, unreadable or inconsistent files): a one-line message on stderr
and exit status 2, as for ``python -m experiments.sweep_balls``. docs/capture.md.
"""

from __future__ import annotations

import argparse
import math
import pathlib
import sys
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 (see jaxpitch/__init__.py)

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

from jaxpitch.jobs.cli import (  # noqa: E402
    ArgumentParser, add_logging_options, check_out_folder, hold_output, job_logger, run_guarded,
)

#: The job's lines (--quiet: none; jaxpitch.jobs.cli).
log = job_logger("import_capture")


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="python -m experiments.import_capture",
        description="Import a captured pitch into the 12-DOF model (jaxpitch.capture.load_motion) and "
                    "report the fit.",
    )
    p.add_argument("file", metavar="FILE", nargs="+", help="joint-centre CSV (OBP landmarks), C3D marker file or "
                   "q CSV (time, theta0..theta11 in m and rad); or a folder of them, or several: each pitch is "
                   "imported and checked against OBP's poi_metrics.csv (validation.csv/.md/.png)")
    p.add_argument("--pitch", metavar="ID", default=None,
                   help="pitch id (session_pitch) in a CSV holding several pitches, e.g. 1031_2")
    p.add_argument("--out", metavar="DIR", default="results/import_capture",
                   help="folder for import_fit.png (created; default: %(default)s)")
    p.add_argument("--kind", choices=("landmarks", "c3d", "q"), default=None,
                   help="file kind (default: from the suffix and the CSV header)")
    p.add_argument("--handedness", choices=("right", "left"), default=None,
                   help="throwing hand (default: OBP p_throws beside the file / the faster hand in a C3D / right)")
    f = p.add_mutually_exclusive_group()
    f.add_argument("--filter-hz", metavar="HZ", type=float, default=None,
                   help="zero-lag 4th-order Butterworth low-pass cut-off in Hz (default: 20 Hz for joint "
                        "centres and markers, none for a q CSV)")
    f.add_argument("--no-filter", action="store_true", help="do not low-pass filter")
    p.add_argument("--window", metavar=("BEFORE", "AFTER"), nargs=2, type=float, default=None,
                   help="seconds before and after release to keep (default: the paper's window, 0.6536 s "
                        "before and 0.2065 s after, shifted inside a recording that ends sooner)")
    p.add_argument("--pronation", metavar="DEG", type=float, default=None,
                   help="forearm pronation held during the fit, deg (unobservable from joint centres; "
                        "default: OBP median at foot contact, 12.3 deg)")
    p.add_argument("--stature", metavar="M", type=float, default=None,
                   help="body height in m (default: OBP metadata.csv near the file / the height in an OBP C3D "
                        "file name / estimated from the arm lengths)")
    p.add_argument("--save-q", action="store_true", help="also write DIR/motion_q.csv")
    add_logging_options(p)
    return p


def plot_fit(report, path: pathlib.Path) -> None:
    """Fitted (dashed) versus measured (solid) joint centres, x/y/z over time."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    from jaxpitch.capture import JOINT_CENTRES  # noqa: PLC0415

    names = [k for k in JOINT_CENTRES if k in report.fitted]
    extra = 2 if report.angles else 0
    fig, axes = plt.subplots(len(names) + extra, 3, figsize=(12, 2.2 * (len(names) + extra)), sharex=True,
                             squeeze=False)
    t_rel = report.rule_release_time - report.window_start
    for r, name in enumerate(names):
        for c, axis in enumerate("xyz"):
            ax = axes[r, c]
            if name in report.measured:
                ax.plot(report.t, report.measured[name][:, c], "k-", lw=1.2, label="measured")
            ax.plot(report.t, report.fitted[name][:, c], "C1--", lw=1.2, label="fitted")
            ax.axvline(report.release_time - report.window_start, color="C2", lw=0.8, label="release (file)")
            ax.axvline(t_rel, color="C3", lw=0.8, ls=":", label="release (rule)")
            rms = report.residual_rms.get(name)
            title = f"{name} {axis} [m]" + (f"  (RMS {100 * rms:.2f} cm)" if rms is not None and c == 0 else "")
            ax.set_title(title, fontsize=9)
            if r == len(names) - 1:
                ax.set_xlabel("t [s]")
    axes[0, 0].legend(fontsize=7, loc="best")
    if report.angles:  # fitted vs OBP's own joint angles (definitions differ: docs/capture.md)
        cells = [axes[len(names) + r, c] for r in range(2) for c in range(3)]
        for ax, (name, cmp) in zip(cells, report.angles.items()):
            ax.plot(report.t, cmp["obp"], "k-", lw=1.2, label="OBP joint_angles")
            ax.plot(report.t, cmp["fitted"], "C1--", lw=1.2, label="fitted")
            ax.set_title(f"{name} [deg] (RMS diff {cmp['rms']:.1f})", fontsize=9)
            ax.set_xlabel("t [s]")
        cells[0].legend(fontsize=7, loc="best")
        for ax in cells[len(report.angles):]:
            ax.set_visible(False)
    label = pathlib.Path(report.source).name + (f", pitch {report.pitch}" if report.pitch else "")
    fig.suptitle(f"Imported capture vs the fitted 12-DOF model: {label}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _inputs(paths, pitch):
    """(file, pitch) pairs from the command line: folders expand to their C3D files and joint-centre
    CSVs (sorted; OBP's sidecars and joint-angle files are not pitches), and a joint-centre CSV with
    several pitches gives each of them unless --pitch chooses one."""
    from jaxpitch.capture import CaptureError  # noqa: PLC0415
    from jaxpitch.capture.load import _kind_of  # noqa: PLC0415
    from jaxpitch.capture.readers import pitch_ids  # noqa: PLC0415

    out = []
    for arg in paths:
        path = pathlib.Path(arg)
        if path.is_dir():
            found = []
            for f in sorted(path.iterdir()):
                if f.suffix.lower() == ".c3d":
                    found.append(f)
                elif f.suffix.lower() == ".csv":
                    try:
                        if _kind_of(f) == "landmarks":
                            found.append(f)
                    except CaptureError:
                        continue  # metadata, poi_metrics, joint angles: not a pitch
            if not found:
                raise CaptureError(f"{path}: a folder with no C3D file and no joint-centre CSV in it")
        else:
            found = [path]
        for f in found:
            ids = []
            if pitch is None and f.suffix.lower() == ".csv" and f.is_file():
                try:
                    ids = pitch_ids(f) if _kind_of(f) == "landmarks" else []
                except CaptureError:
                    ids = []  # load_motion names the problem, as for one file
            out += [(f, i) for i in ids] if len(ids) > 1 else [(f, pitch)]
    return out


def run(args) -> int:
    from jaxpitch.capture import validate  # noqa: PLC0415

    check_out_folder(args.out)  # a file or a read-only folder in the way, named (mkdir says '[Errno 17] File exists')
    filter_hz = None if args.no_filter else ("auto" if args.filter_hz is None else args.filter_hz)
    kwargs = dict(kind=args.kind, handedness=args.handedness, filter_hz=filter_hz,
                  window="auto" if args.window is None else tuple(args.window), return_fit=True)
    if args.pronation is not None:
        kwargs["pronation"] = math.radians(args.pronation)
    if args.stature is not None:
        kwargs["stature"] = args.stature
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    hold_output(out)  # one run per folder until the job ends, taken before the fit's work
    inputs = _inputs(args.file, args.pitch)
    if len(inputs) == 1:
        motion, rep = _import_one(inputs[0], kwargs, out, args.save_q)
        rows = [validate.validation_row(rep, motion)] if rep.kind != "q" and _has_obp(rep) else []
    else:
        if args.save_q:
            raise ValueError("--save-q: only with one pitch (it writes DIR/motion_q.csv)")
        rows, t0 = [], time.monotonic()
        for k, (f, pitch) in enumerate(inputs):
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", validate.CaptureWarning)
                motion, rep = _load(f, pitch, kwargs)
            rows.append(validate.validation_row(rep, motion))
            r = rows[-1]
            left = (time.monotonic() - t0) / (k + 1) * (len(inputs) - k - 1)
            log.info(f"[{k + 1}/{len(inputs)}] {f.name}" + (f" pitch {pitch}" if pitch else "")
                     + f": arm RMS {r['arm_residual_rms_cm']:.2f} cm; model / OBP: " + ", ".join(
                         f"{validate.SHORT[key]} {r[key + '_ratio']:.2f}" for key in validate.QUANTITIES)
                     + f"; {len(caught)} warning(s); ETA {left:.0f} s")
            for w in caught:
                log.warning(f"  {w.message}")
    if rows:
        csv_path, md_path = validate.write_validation(rows, out)
        validate.plot_validation(rows, out / "validation.png")
        log.info(f"validation against OBP: {csv_path}, {md_path}, {out / 'validation.png'}")
    return 0


def _has_obp(rep) -> bool:
    from jaxpitch.capture import validate  # noqa: PLC0415

    poi = validate.poi_file_near(rep.source)
    sp = validate.session_pitch_of(rep.source, rep.pitch)
    return poi is not None and sp is not None and validate.obp_row(poi, sp) is not None


def _load(f, pitch, kwargs):
    from jaxpitch import capture  # noqa: PLC0415

    return capture.load_motion(f, pitch=pitch, **kwargs)


def _import_one(item, kwargs, out, save_q):
    """One pitch, reported in full (the single-file behaviour)."""
    from jaxpitch import capture  # noqa: PLC0415

    motion, rep = _load(*item, kwargs)
    idx, ball_speed, hand_speed = capture.rule_release(rep.arm, motion)
    what = f"pitch {rep.pitch}, " if rep.pitch else ""
    filt = "unfiltered" if rep.filter_hz is None else f"low-pass {rep.filter_hz:g} Hz"
    log.info(f"file: {rep.source} ({rep.kind}, {what}{rep.handedness}-handed, stature {rep.stature:.3f} m, {filt})")
    if rep.assumed:
        log.info("assumed (value: where it came from):")
        for k, (v, src) in rep.assumed.items():
            log.info(f"  {k:13s} {v}: {src}")
    t = motion.t
    log.info(f"window: {rep.window_start:.4f} to {rep.window_start + float(t[-1]):.4f} s in the file "
             f"({t.size} samples, {float(t[-1]):.6f} s); release at {rep.release_time - rep.window_start:.4f} s in it")
    if rep.residual_rms:
        log.info("fit residual per joint centre, RMS (max) [cm]:")
        for k, v in rep.residual_rms.items():
            log.info(f"  {k:9s} {100 * v:6.2f} ({100 * rep.residual_max[k]:.2f})")
    if rep.angles:
        log.info("fitted minus OBP joint angles [deg] (RMS over the window; at FC, MER, BR) -- definitions differ "
                 "except for elbow flexion, see docs/capture.md:")
        for k, v in rep.angles.items():
            ev = ", ".join(f"{e} {d:+.1f}" for e, d in v["events"].items())
            log.info(f"  {k:30s} RMS {v['rms']:5.1f}  mean {v['mean']:+6.1f}  ({ev})")
    dt_ms = 1e3 * (rep.rule_release_time - rep.release_time)
    log.info(f"release: {rep.release_time:.4f} s ({rep.release_source}); paper's rule on the fitted motion: "
             f"{rep.rule_release_time:.4f} s ({dt_ms:+.1f} ms)")
    log.info(f"speed at release (rule): ball centre {ball_speed:.2f} m/s, hand end {hand_speed:.2f} m/s")
    png = out / "import_fit.png"
    plot_fit(rep, png)
    log.info(f"plot: {png}")
    if save_q:
        capture.save_motion_csv(out / "motion_q.csv", motion)
        log.info(f"motion: {out / 'motion_q.csv'}")
    return motion, rep


def main(argv=None) -> int:
    return run_guarded("import_capture", run, _parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
