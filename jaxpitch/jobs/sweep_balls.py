"""The paper's experiment: optimise the same initial pitch for the 8 balls of Table 2.

    python -m experiments.sweep_balls [--quick] [--out results/sweep_balls]

Optimises the initial motion (default: jaxpitch's embedded fastball; or an
imported capture) for every ball in one compiled program, then
writes into the output folder (each file atomically): table3.csv/.md,
summary.json, motions.npz, the figures (graphs 1-15, Figure 4), an animation and
report.md. Progress is printed per outer iteration (with the time and an ETA), the
compilation with its duration; ``--verbose`` adds debug lines and the inner BFGS loop
(``--progress-every N``), ``--quiet`` prints only warnings and errors. ``--resume``
continues an interrupted run from its last finished outer iteration. Compiled programs are
kept in a persistent cache (``--compile-cache``, default
``$JAXPITCH_CACHE_DIR`` or ``~/.cache/jaxpitch/xla``), so a rerun with the same
settings skips most of the compilation.
"""

from __future__ import annotations

import argparse
import glob
import logging
import os
import re
import sys
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics and the optimiser

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

from jaxpitch.jobs.cli import (  # noqa: E402
    ArgumentParser, add_logging_options, add_parallel_options, hold_output, job_logger, progress_every_of,
    run_guarded, set_resume_hint, setup_parallel,
)
from jaxpitch import bfgs, presets  # noqa: E402
from jaxpitch.plotting import ANIMATION_MAX_FRAMES, ANIMATION_MODES, figure_formats  # noqa: E402

QUICK = dict(n_basis=12, max_iter=15, max_outer=1)
#: --quick's animation: frames at most (the full run's: plotting.ANIMATION_MAX_FRAMES; ~0.15 s a frame for 8 balls).
QUICK_ANIMATION_FRAMES = 15
FULL = dict(n_basis=15, max_iter=3000, max_outer=12)
#: Exit status when a ball did not reach a verified stationary point (without --allow-unconverged).
EXIT_UNCONVERGED = 3
#: Ball names become file names (joint_angles_<name>.png, ...): letters, digits, _ . - only.
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
#: The job's own lines (the library's: jaxpitch.sweep, jaxpitch.report, jaxpitch.bfgs; jaxpitch.log).
log = job_logger("sweep_balls")


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.sweep_balls", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--initial-motion", metavar="FILE",
                   help="initial motion from a capture file (OBP joint-centre CSV, C3D, or a CSV of theta0..theta11) "
                        "instead of the embedded default fastball")
    p.add_argument("--pitch", metavar="ID", help="pitch id inside --initial-motion when it holds several (e.g. 1031_2)")
    p.add_argument("--handedness", choices=("right", "left"),
                   help="throwing hand of the --initial-motion capture (default: its sidecar, else detected from the data)")
    p.add_argument("--stature", type=float, metavar="M",
                   help="body height [m] of the --initial-motion subject (default: its sidecar / file name / estimated)")
    p.add_argument("--balls", metavar="NAMES",
                   help=f"comma-separated subset of the Table 2 balls (default all: {','.join(presets.BALL_ORDER)})")
    p.add_argument("--ball", metavar="NAME:MASS_KG:RADIUS_M", action="append", default=[],
                   help="add a custom sphere, e.g. --ball medicine:1.0:0.10 (repeatable)")
    p.add_argument("--quick", action="store_true",
                   help=f"a short run (under a minute, not converged; implies --allow-unconverged): "
                        f"{QUICK['n_basis']} splines per joint, {QUICK['max_iter']} BFGS iterations, "
                        f"{QUICK['max_outer']} outer iteration, a {QUICK_ANIMATION_FRAMES}-frame animation")
    p.add_argument("--allow-unconverged", action="store_true",
                   help=f"exit 0 even when a ball did not converge (default: exit {EXIT_UNCONVERGED} with a one-line "
                        "reason; the outputs are written either way, with every ball's status)")
    p.add_argument("--out", metavar="DIR", default=os.path.join("results", "sweep_balls"),
                   help="output folder (default results/sweep_balls/)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    add_budget_options(p)
    p.add_argument("--animation", choices=ANIMATION_MODES, default=None,
                   help="the 3-D animation: gif (default), mp4 (and the GIF; needs ffmpeg, else a warning) or none")
    p.add_argument("--no-animation", action="store_true", help="the same as --animation none")
    p.add_argument("--format", default="png", metavar="FMT[,FMT]",
                   help="figure formats, comma-separated among png, pdf, svg (PNG at 200 dpi is always written)")
    p.add_argument("--no-sensitivity", action="store_true",
                   help="skip the sensitivities through each optimum (summary.json 'sensitivity': skipped; its "
                        "program is the largest the analysis compiles)")
    p.add_argument("--c3d", action="store_true",
                   help="also write the model's markers as markers_<ball>.c3d (needs ezc3d: pip install ezc3d)")
    add_compile_cache_options(p)
    p.add_argument("--batch", type=int, default=1, metavar="B",
                   help="balls vmapped together (default 1: one after another, as fast on a CPU and quicker to compile; "
                        "the number of balls on an accelerator)")
    add_logging_options(p, progress_every=True)
    add_parallel_options(p)
    return p.parse_args(argv)


def build_balls(args) -> dict:
    """The balls to sweep: a Table 2 subset plus custom spheres (ValueError on bad input)."""
    from jaxpitch.balls import BALLS, make_ball

    if args.balls is not None:
        names = [n.strip() for n in args.balls.split(",") if n.strip()]
        if not names:
            raise ValueError(f"--balls: expected comma-separated ball names, got {args.balls!r} (no balls)")
        unknown = [n for n in names if n not in BALLS]
        if unknown:
            raise ValueError(f"--balls: unknown ball(s) {', '.join(unknown)}; known: {', '.join(BALLS)}")
        balls = {n: BALLS[n] for n in names}
    else:
        balls = dict(BALLS) if not args.ball else {}
    for spec in args.ball:
        parts = spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"--ball: expected NAME:MASS_KG:RADIUS_M, got {spec!r}")
        name, mass, radius = parts
        if not SAFE_NAME.fullmatch(name) or ".." in name:
            raise ValueError(f"--ball {spec!r}: the name becomes a file name; use letters, digits, _ . - "
                             "(up to 64, starting with a letter or digit)")
        if name in BALLS:
            raise ValueError(f"--ball {spec!r}: {name!r} is a Table 2 ball, compared with the paper's; "
                             f"give the custom ball another name (e.g. {name}_custom)")
        if name in balls:
            raise ValueError(f"--ball {spec!r}: a ball named {name!r} is given twice")
        try:
            mass_f, radius_f = float(mass), float(radius)
        except ValueError:
            raise ValueError(f"--ball {spec!r}: mass and radius must be numbers (kg, m)") from None
        balls[name] = make_ball(name, mass_f, radius_f)
        _warn_envelope(name, balls[name])
    if not balls:
        raise ValueError("no balls to sweep")
    return balls


def _warn_envelope(name, ball):
    """Warn when a custom ball lies outside presets.BALL_ENVELOPE (:func:`jaxpitch.balls.outside_envelope`)."""
    from jaxpitch.balls import outside_envelope

    for key, value, unit, (lo, hi) in outside_envelope(ball):
        warnings.warn(f"--ball {name}: {key} {value:.4g} {unit} is outside the plausible {lo:g}-{hi:g} {unit} "
                      "(presets.BALL_ENVELOPE, about 2x the span of Table 2); the results may be far outside "
                      "what a human arm can do", UserWarning, stacklevel=2)


#: The optimiser's budget a job's command line may override: its options are --max-outer, --max-iter, --n-basis.
BUDGET_KEYS = ("max_outer", "max_iter", "n_basis")


def add_budget_options(p) -> None:
    """``--max-outer``, ``--max-iter`` and ``--n-basis`` (applied to a job's mode by :func:`budget_of`)."""
    p.add_argument("--max-outer", type=int, metavar="N", help="outer iterations (weight renewals) at most")
    p.add_argument("--max-iter", type=int, metavar="N", help="BFGS iterations per inner loop at most")
    p.add_argument("--n-basis", type=int, metavar="K", help="cubic B-splines per joint")


def budget_of(mode: dict, args) -> dict:
    """``mode`` with the budget options given on the command line; ValueError naming one below 1."""
    mode = dict(mode)
    for k in BUDGET_KEYS:
        v = getattr(args, k)
        if v is not None:
            if v < 1:
                raise ValueError(f"--{k.replace('_', '-')}: expected a positive integer, got {v}")
            mode[k] = v
    return mode


def add_compile_cache_options(p) -> None:
    """``--compile-cache DIR`` and ``--no-compile-cache`` (used with :func:`setup_compile_cache`)."""
    p.add_argument("--compile-cache", metavar="DIR", default=os.environ.get(
                       "JAXPITCH_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "jaxpitch", "xla")),
                   help="persistent cache of compiled programs (default $JAXPITCH_CACHE_DIR or ~/.cache/jaxpitch/xla)")
    p.add_argument("--no-compile-cache", action="store_true", help="compile everything afresh, cache nothing")


def setup_compile_cache(folder):
    """Use ``folder`` as JAX's persistent compile cache, or warn in one line and go on without it."""
    try:
        os.makedirs(folder, exist_ok=True)
        probe = os.path.join(folder, f".probe-{os.getpid()}")
        with open(probe, "wb") as f:
            f.write(b"ok")
        os.remove(probe)
        for entry in glob.glob(os.path.join(folder, "*")):  # 0-byte entries a full disk left behind
            if os.path.isfile(entry) and os.path.getsize(entry) == 0:
                os.remove(entry)
    except OSError as e:
        warnings.warn(f"--compile-cache {folder}: not usable ({e.strerror or e}); continuing without a compile "
                      "cache (every run compiles afresh)", UserWarning, stacklevel=2)
        return False
    jax.config.update("jax_compilation_cache_dir", folder)
    return True


def initial_motion(args, arm):
    """The default motion or the imported capture (errors name the file)."""
    from jaxpitch.motion import default_motion

    if not args.initial_motion:
        for opt in ("pitch", "handedness", "stature"):
            if getattr(args, opt) is not None:
                raise ValueError(f"--{opt}: only applies to a capture; give it with --initial-motion FILE")
        return default_motion(arm), arm, "jaxpitch default fastball (docs/model.md)"
    if not os.path.exists(args.initial_motion):
        raise ValueError(f"--initial-motion: file not found: {args.initial_motion}")
    from jaxpitch.capture import load_motion

    motion, fit = load_motion(args.initial_motion, pitch=args.pitch, handedness=args.handedness,
                              stature=args.stature, return_fit=True)
    for k, (v, src) in fit.assumed.items():
        log.info(f"  capture {k}: {v} ({src})")
    return motion, fit.arm, f"{args.initial_motion}" + (f" pitch {args.pitch}" if args.pitch else "")


def config_of(mode: dict, progress_every: int = 0):
    """The optimiser's settings for a job's ``mode`` (``n_basis``, ``max_iter``, ``max_outer``, as FULL).

    Converged = relative gradient below optimize.REL_GRAD_TOL (no other inner stopping test).
    progress_every: the inner BFGS progress lines (0: off; never changes the results).
    """
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import REL_GRAD_TOL, OptimizeConfig

    return OptimizeConfig(objective=ObjectiveSettings(n_basis=mode["n_basis"]),
                          inner=bfgs.BFGSSettings(max_iter=mode["max_iter"], gtol=0.0, gtol_value=REL_GRAD_TOL),
                          max_outer=mode["max_outer"], progress_every=progress_every)


def main(argv=None) -> int:
    return run_guarded("sweep_balls", _run, parse_args(argv))


def _run(args) -> int:
    from jaxpitch import report
    from jaxpitch.model import default_arm
    from jaxpitch.optimize import REL_GRAD_TOL
    from jaxpitch.sweep import CHECKPOINT, devices_used, run_sweep

    par = setup_parallel(args)  # first: the device count and the processes are fixed before any computation
    t_start = time.perf_counter()
    if not args.no_compile_cache:
        # JAX's persistent compilation cache: programs that took > 1 s to compile are
        # stored on disk and reused by later runs with the same settings (optional).
        setup_compile_cache(args.compile_cache)
    try:
        formats = figure_formats(args.format)
    except ValueError as e:
        raise ValueError(f"--format {args.format!r}: {e}") from None
    if args.no_animation and args.animation not in (None, "none"):
        raise ValueError(f"--no-animation and --animation {args.animation}: give one of them")
    animation = "none" if args.no_animation else (args.animation or "gif")
    if args.c3d:
        from jaxpitch.markers import require_ezc3d

        try:
            require_ezc3d()  # before the optimisation, not after it
        except ImportError as e:
            raise ValueError(f"--c3d: {e}") from None
    balls = build_balls(args)
    arm = default_arm()
    motion, arm, source = initial_motion(args, arm)
    if args.batch < 1:
        raise ValueError(f"--batch: expected a positive integer, got {args.batch}")
    mode = budget_of(QUICK if args.quick else FULL, args)
    config = config_of(mode, progress_every_of(args))
    allow_unconverged = args.allow_unconverged or args.quick
    out = os.path.abspath(args.out)
    set_resume_hint(os.path.join(out, CHECKPOINT))  # an interrupt's line names it and the command that resumes
    os.makedirs(out, exist_ok=True)
    hold_output(out)  # one run per folder until the job ends (process 0; the others never write it)
    from jaxpitch.files import remove_stale_temporaries

    stale = remove_stale_temporaries(out) if par.is_main else []
    if stale:
        log.info(f"  removed {len(stale)} temporary file(s) an interrupted run left in {out}")
    log.info(f"sweep_balls: {len(balls)} balls ({', '.join(balls)}), initial motion: {source}")
    log.info(f"  {mode['n_basis']} B-splines per joint, <= {mode['max_iter']} BFGS iterations per inner loop, "
          f"<= {mode['max_outer']} outer iterations; converged = relative gradient < {REL_GRAD_TOL:g} /rad "
          f"and motion change < {config.outer_tol:g} rad; output {out}")
    if par.devices is not None or par.processes > 1:
        how = "queued to" if par.processes == 1 else "sharded over"
        log.info(f"  balls {how} {par.describe()}")
    log.debug(f"  {config}; compile cache: {'off' if args.no_compile_cache else args.compile_cache}")
    res = run_sweep(arm, motion, balls, config, out_dir=out, resume=args.resume, batch=args.batch,
                    progress=logging.getLogger("jaxpitch.sweep").info, devices=par.devices)
    t_opt = time.perf_counter() - t_start
    log.info(f"  optimised in {t_opt:.1f} s")
    if not par.is_main:  # the results are gathered on process 0, which writes every output
        log.info(f"  process {par.process} of {par.processes}: done; process 0 writes the outputs")
        return 0
    report_log = logging.getLogger("jaxpitch.report").info
    used = devices_used(len(balls), args.batch, par.devices)
    kind = jax.local_devices()[0].platform
    where = par.describe() if par.processes > 1 else f"{used} {kind} device{'s' if used > 1 else ''}"
    rep = report.analyse(arm, motion, balls, res, config, source=source, settings=mode, optimisation_seconds=t_opt,
                         progress=report_log, sensitivity=not args.no_sensitivity, platform=where)
    for n, f in rep.flags.items():
        log.warning(f"{n}: " + "; ".join(f) + " (outside physical ranges)")
    frames = QUICK_ANIMATION_FRAMES if args.quick else ANIMATION_MAX_FRAMES
    files = report.write_all(rep, out, animation=animation, formats=formats, c3d=args.c3d,
                             progress=report_log, animation_frames=frames)
    _, md_text = report.table3_files(rep.names, rep.rows)
    names, solver, unconverged = rep.names, rep.solver, rep.unconverged

    log.info("")
    log.info(md_text)
    for line in report.console_summary(rep):
        log.info(line)
    log.info(f"\nwrote {len(files)} files to {out} in {time.perf_counter() - t_start:.1f} s")
    if unconverged:
        msg = (f"{len(unconverged)} of {len(names)} balls did not converge: "
               + ", ".join(f"{n} ({solver[n]['status']})" for n in unconverged))
        if allow_unconverged:
            log.warning(msg)
        else:
            log.error(f"{msg} (outputs written; --allow-unconverged to accept)")
            return EXIT_UNCONVERGED
    return 0


if __name__ == "__main__":
    sys.exit(main())
