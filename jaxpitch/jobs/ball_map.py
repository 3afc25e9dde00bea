"""Which group does a ball fall in? A map over mass x radius, per initial motion (issue 16).

    python -m experiments.ball_map [--grid N] [--masses LO:HI:N|LIST] [--radii LO:HI:N|LIST]
                                   [--initial-motions default,1031_3] [--aspect A] [--quick]
                                   [--out results/ball_map] [--resume]

Every ball of the grid (spheres; with ``--aspect A > 1`` prolate spheroids of the same
equatorial grip radius and half-length A x radius, :func:`jaxpitch.ballmap.grid_balls`) is
optimised from every initial motion (``default``: jaxpitch's fastball; an OBP pitch id such
as ``1031_3`` from ``--capture``) with the main job's settings, and every initial motion is
also evaluated as it is, without optimisation. Writes, atomically: ``ball_map.csv`` (every
optimised ball: Table 3, the speed margin at release, group, status), ``ball_map_initial.csv``
(the same, not optimised), ``boundary.csv`` (the boundary radius per mass for every map and
its spread across initial motions), ``ball_map.png`` / ``ball_map_initial.png`` (the margin
as colour, its zero contour, the paper's balls; one panel per initial motion),
``boundary.png`` and ``ball_map.md``. The balls of each motion are one sweep with its
checkpoint in ``runs/<motion>/``; ``--resume`` continues an interrupted map from its last
outer iteration (a finished motion is read back, not redone). Exit status 3 when a ball did not converge (outputs written anyway;
``--allow-unconverged``, implied by ``--quick``, exits 0).
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics and the optimiser

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

import numpy as np  # noqa: E402

from jaxpitch import presets  # noqa: E402
from jaxpitch.jobs.cli import (  # noqa: E402
    ArgumentParser, add_logging_options, add_parallel_options, check_out_folder, hold_output, job_logger,
    STUDY_INDENT, progress_every_of, run_guarded, setup_parallel,
)
from jaxpitch.jobs.robustness import CAPTURE_FILE  # noqa: E402
from jaxpitch.jobs.sweep_balls import (  # noqa: E402
    EXIT_UNCONVERGED, FULL, add_budget_options, add_compile_cache_options, budget_of, config_of, setup_compile_cache,
)

#: --quick: a 2 x 2 grid with a tiny optimiser budget (a smoke test: not converged, and says so).
QUICK = dict(grid=2, n_basis=6, max_iter=3, max_outer=1)
#: The job's own lines; the sweeps' (jaxpitch.ballmap, jaxpitch.sweep, jaxpitch.bfgs) indented under them.
log = job_logger("ball_map")
INDENT = STUDY_INDENT


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.ball_map", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    lo_m, hi_m = presets.BALL_MAP_MASS_RANGE
    lo_r, hi_r = presets.BALL_MAP_RADIUS_RANGE
    p.add_argument("--grid", type=int, metavar="N", default=None,
                   help=f"points per axis of the default ranges (default {presets.BALL_MAP_GRID_POINTS}; "
                        "--masses / --radii override their axis)")
    p.add_argument("--masses", metavar="LO:HI:N|M1,M2,...",
                   help=f"ball masses [kg]: N log-spaced from LO to HI, or a comma-separated list "
                        f"(default {lo_m:g}:{hi_m:g}:N with N from --grid)")
    p.add_argument("--radii", metavar="LO:HI:N|R1,R2,...",
                   help=f"grip radii [m], as --masses (default {lo_r:g}:{hi_r:g}:N)")
    p.add_argument("--aspect", type=float, default=1.0, metavar="A",
                   help="ball shape: 1 spheres (default); A > 1 prolate spheroids, equatorial (grip) radius = the "
                        "grid radius, half-length A x radius, same mass")
    p.add_argument("--initial-motions", metavar="NAMES", default=",".join(presets.BALL_MAP_INITIAL_MOTIONS),
                   help="comma-separated initial motions: 'default' (jaxpitch's fastball) and/or OBP pitch ids in "
                        f"--capture (default {','.join(presets.BALL_MAP_INITIAL_MOTIONS)}); when the default capture "
                        "file is absent its pitches are skipped with a warning")
    p.add_argument("--capture", metavar="FILE", default=None,
                   help="OBP joint-centre CSV of the captured pitches (default ../shared/data/obp/landmarks_1031.csv); "
                        "a FILE given must exist and applies only to pitch ids in --initial-motions")
    p.add_argument("--quick", action="store_true",
                   help=f"a smoke test: a {QUICK['grid']} x {QUICK['grid']} grid (unless --masses/--radii/--grid), "
                        f"{QUICK['n_basis']} B-splines, {QUICK['max_iter']} BFGS iterations, {QUICK['max_outer']} "
                        "outer iteration (not converged; implies --allow-unconverged)")
    p.add_argument("--allow-unconverged", action="store_true",
                   help=f"exit 0 even when a ball did not converge (default: exit {EXIT_UNCONVERGED})")
    p.add_argument("--out", metavar="DIR", default=os.path.join("results", "ball_map"),
                   help="output folder (default results/ball_map/)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    add_budget_options(p)
    p.add_argument("--batch", type=int, default=1, metavar="B", help="balls vmapped together (default 1)")
    add_compile_cache_options(p)
    add_parallel_options(p)
    add_logging_options(p, progress_every=True)
    return p.parse_args(_glued(argv, ("--masses", "--radii")))


def _glued(argv, options):
    """``--masses -1:2:3`` as ``--masses=-1:2:3``.

    argparse takes a value that starts with '-' (and is not a plain number) for an option and
    answers "expected one argument"; glued to its option, :func:`parse_axis` names what is wrong.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    out, i = [], 0
    while i < len(argv):
        if argv[i] in options and i + 1 < len(argv) and re.match(r"-[\d.]", argv[i + 1]):
            out.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


def parse_axis(text: str, option: str) -> np.ndarray:
    """A grid axis from ``LO:HI:N`` (N log-spaced values) or ``V1,V2,...``; ValueError naming ``option``.

    Values must be finite and positive; a list is sorted and must hold at least 2 distinct values.
    """
    from jaxpitch.ballmap import log_grid

    text = text.strip()
    try:
        if ":" in text:
            parts = text.split(":")
            if len(parts) != 3:
                raise ValueError("expected LO:HI:N")
            return log_grid(float(parts[0]), float(parts[1]), int(parts[2]))
        vals = sorted({float(v) for v in text.split(",") if v.strip()})
    except ValueError as e:
        raise ValueError(f"{option}: expected LO:HI:N (0 < LO < HI, N >= 2) or a comma-separated list of at least "
                         f"2 positive numbers, got {text!r} ({e})") from None
    if len(vals) < 2 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise ValueError(f"{option}: expected at least 2 distinct finite positive numbers, got {text!r}")
    return np.asarray(vals)


def initial_motions(names, capture):
    """(motions, skipped): motions name -> (arm, motion, description); skipped name -> reason."""
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion

    motions, skipped = {}, {}
    for name in names:
        if name == "default":
            arm = default_arm()
            motions[name] = (arm, default_motion(arm), "jaxpitch default fastball")
        elif not os.path.isfile(capture):
            skipped[name] = f"capture file not found: {capture}"
        else:
            from jaxpitch.capture import CaptureError, load_motion

            try:
                motion, fit = load_motion(capture, pitch=name, return_fit=True)
            except CaptureError as e:  # the message names the file; say which option and pitch read it
                raise CaptureError(f"--initial-motions {name} (--capture): {e}") from None
            motions[name] = (fit.arm, motion, f"OBP pitch {name}")
    return motions, skipped


def _capture_of(args, names) -> str:
    """The capture file of the pitch ids in ``names``; ValueError for a --capture that does not apply.

    A --capture given must be used by a pitch id and, when the map also has other motions, exist
    (with only pitch ids the "none available" error follows); the default, when absent, skips
    its pitches with a warning (the shared data may not be there).
    """
    if args.capture is None:
        return os.path.normpath(CAPTURE_FILE)
    pitches = [n for n in names if n != "default"]
    if not pitches:
        raise ValueError("--capture: only applies to OBP pitch ids in --initial-motions; "
                         f"--initial-motions {','.join(names)} uses the default motion only")
    if not os.path.isfile(args.capture) and len(pitches) < len(names):
        raise FileNotFoundError(f"--capture {args.capture}: file not found (needed by --initial-motions "
                                f"{','.join(pitches)})")
    return args.capture


def main(argv=None) -> int:
    return run_guarded("ball_map", _run, parse_args(argv), indent=INDENT)


def _run(args) -> int:
    from jaxpitch import ballmap
    from jaxpitch.files import atomic_write_text, remove_stale_temporaries
    from jaxpitch.plotting import save_figure
    from jaxpitch.plotting_map import plot_ball_map, plot_boundary

    t0 = time.perf_counter()
    par = setup_parallel(args)  # before any computation: the device count is fixed at JAX's start
    mode = dict(QUICK if args.quick else dict(FULL, grid=presets.BALL_MAP_GRID_POINTS))
    if args.grid is not None:
        if args.grid < 2:
            raise ValueError(f"--grid: expected an integer >= 2 (points per axis), got {args.grid}")
        mode["grid"] = args.grid
    mode = budget_of(mode, args)
    if args.batch < 1:
        raise ValueError(f"--batch: expected a positive integer, got {args.batch}")
    if args.grid is not None and args.masses is not None and args.radii is not None:
        raise ValueError(f"--grid {args.grid}: only applies to an axis without its own list, but --masses and "
                         "--radii give both; leave --grid out")
    masses = parse_axis(args.masses, "--masses") if args.masses is not None else ballmap.log_grid(
        *presets.BALL_MAP_MASS_RANGE, mode["grid"])
    radii = parse_axis(args.radii, "--radii") if args.radii is not None else ballmap.log_grid(
        *presets.BALL_MAP_RADIUS_RANGE, mode["grid"])
    if not (math.isfinite(args.aspect) and args.aspect >= 1.0):
        raise ValueError(f"--aspect: expected a ratio >= 1 (1: spheres, > 1: prolate spheroids), got {args.aspect}")
    names = [n.strip() for n in args.initial_motions.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--initial-motions: expected at least one name ('default' or an OBP pitch id), "
                         f"got {args.initial_motions!r}")
    names = list(dict.fromkeys(names))
    capture = _capture_of(args, names)
    check_out_folder(args.out)
    if not args.no_compile_cache:
        setup_compile_cache(args.compile_cache)
    motions, skipped = initial_motions(names, capture)
    if not motions:
        raise ValueError(f"--initial-motions: none available ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})")
    for name, why in skipped.items():
        log.warning(f"--initial-motions {name}: skipped, {why} (--capture)")
    config = config_of(mode, progress_every_of(args))
    out = os.path.abspath(args.out)
    from jaxpitch.jobs.cli import set_resume_hint  # an interrupt's line names them and how to resume
    set_resume_hint(os.path.join(out, "runs", "*", "checkpoint.npz"))  # one per initial motion
    os.makedirs(out, exist_ok=True)
    hold_output(out)  # one run per folder until the job ends
    stale = remove_stale_temporaries(out)
    if stale:
        log.info(f"  removed {len(stale)} temporary file(s) an interrupted run left in {out}")
    settings = (f"{mode['n_basis']} B-splines, <= {mode['max_iter']} BFGS iterations, <= {mode['max_outer']} outer"
                + ("" if args.aspect == 1.0 else f"; prolate spheroids, aspect {args.aspect:g} (same grip radius)"))
    log.info(f"ball_map: {masses.size} masses ({masses[0]:.3g}-{masses[-1]:.3g} kg) x {radii.size} radii "
             f"({radii[0]:.3g}-{radii[-1]:.3g} m) x {len(motions)} initial motion(s) ({', '.join(motions)}); "
             f"{settings}; output {out}")
    maps, sources = {}, {}
    progress = logging.getLogger("jaxpitch.ballmap").info
    for k, (name, (arm, motion, desc)) in enumerate(motions.items(), 1):
        maps[f"{name}_initial"] = ballmap.initial_map(arm, motion, masses, radii, aspect=args.aspect,
                                                      motion_name=f"{name}_initial")
        sources[f"{name}_initial"] = desc + ", not optimised"
        log.info(f"  [{k}/{len(motions)}] {name}: {desc}, {masses.size * radii.size} balls ...")
        maps[name] = ballmap.optimised_map(arm, motion, masses, radii, config, aspect=args.aspect, motion_name=name,
                                           out_dir=os.path.join(out, "runs", name), resume=args.resume,
                                           progress=progress, batch=args.batch, devices=par.devices)
        sources[name] = desc
    if not par.is_main:  # process 0 gathered every ball and writes the outputs
        log.info(f"ball_map: process {par.process} of {par.processes} done; process 0 writes the outputs")
        return 0
    optimised = [n for n in motions]
    initial = [f"{n}_initial" for n in motions]
    ordered = {n: maps[n] for n in optimised + initial}
    table = ballmap.boundary_table(masses, radii, ordered)
    rows = [r for n in optimised for r in maps[n]]
    rows_initial = [r for n in initial for r in maps[n]]
    files = [atomic_write_text(os.path.join(out, "ball_map.csv"), ballmap.rows_csv(rows)),
             atomic_write_text(os.path.join(out, "ball_map_initial.csv"), ballmap.rows_csv(rows_initial)),
             atomic_write_text(os.path.join(out, "boundary.csv"), ballmap.boundary_csv(table))]
    shape_txt = "spheres" if args.aspect == 1.0 else f"prolate spheroids, aspect {args.aspect:g}"
    fields = {n: ballmap.margin_field(maps[n], masses.size, radii.size, converged_only=False) for n in ordered}
    conv = {n: np.isfinite(ballmap.margin_field(maps[n], masses.size, radii.size)) for n in ordered}
    limit = float(np.nanmax(np.abs(np.stack(list(fields.values())))))
    figs = [save_figure(plot_ball_map(masses, radii, {n: fields[n] for n in optimised}, conv, limit=limit,
                                      title=f"Optimised ({shape_txt})"), os.path.join(out, "ball_map.png")),
            save_figure(plot_ball_map(masses, radii, {n: fields[n] for n in initial}, conv, limit=limit,
                                      title=f"Initial motion, not optimised ({shape_txt})"),
                        os.path.join(out, "ball_map_initial.png")),
            save_figure(plot_boundary(table, optimised, initial), os.path.join(out, "boundary.png"))]
    md = ballmap.report_markdown(masses, radii, ordered, table, settings=settings, sources=sources, skipped=skipped,
                                 figures=figs)
    files += figs + [atomic_write_text(os.path.join(out, "ball_map.md"), md)]
    log.info("\n" + md)
    log.info(f"wrote {len(files)} files to {out} in {time.perf_counter() - t0:.1f} s")
    bad = [r for r in rows if r["status"] != "converged"]
    if bad:
        msg = (f"{len(bad)} of {len(rows)} balls did not converge (statuses in ball_map.csv, x in the figure, "
               "left out of the boundary)")
        if args.allow_unconverged or args.quick:
            log.warning(msg)
        else:
            log.error(msg + "; outputs written; --allow-unconverged to accept")
            return EXIT_UNCONVERGED
    out_env = sum(not r["in_envelope"] for r in rows)
    if out_env:
        log.info(f"  {out_env} of {len(rows)} balls lie outside presets.BALL_ENVELOPE (column in_envelope)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
