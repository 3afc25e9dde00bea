"""How robust is the paper's grouping of balls? The 8-ball labels over a grid of settings.

    python -m experiments.robustness [--out results/robustness] [--runs NAMES] [--balls NAMES]

For every run of the grid (:data:`GRID`: the default motion with the main
job's settings, a short budget, 30 B-splines, and both captured OBP pitches as
the initial motion; plus each initial motion WITHOUT optimisation, which
separates the labels that geometry gives from those that adaptation gives)
and every "end of hand" point (:data:`jaxpitch.presets.HAND_END_POINTS`:
metacarpal heads, palm centre, fingertip), the balls are labelled by the
margin rule (:func:`jaxpitch.analysis.group_balls`, the default) and, for
comparison, by the rate rule. Writes ``robustness.csv`` (one row per run,
hand-end point and ball) and ``robustness.md`` (per ball its label in every
run and how often it agrees with the paper), atomically. Each optimisation run
keeps its own checkpoint under ``runs/<run>/``, so an interrupted study
resumes where it stopped (finished runs are not redone). ``--verbose`` / ``--quiet`` /
``--progress-every N`` and ``--devices`` (default all: the balls queued to every core) /
``--processes`` as for ``python -m experiments.sweep_balls``.
"""

from __future__ import annotations

import csv
import io
import logging
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics and the optimiser

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

import numpy as np  # noqa: E402

from jaxpitch.jobs.cli import (  # noqa: E402
    STUDY_INDENT, job_logger, progress_every_of, run_guarded,
)
from jaxpitch.jobs.grid import (  # noqa: E402
    OBP_DIR, budget_text, load_initial, start_study, study_parser, with_budget_overrides,
)
from jaxpitch.jobs.sweep_balls import FULL, config_of  # noqa: E402
from jaxpitch import presets  # noqa: E402

#: Where the captured pitches are read from (never copied into the repository): the shared OBP folder.
CAPTURE_FILE = os.path.join(OBP_DIR, "landmarks_1031.csv")

#: The main job's settings (sweep_balls.FULL) and the variations.
#: name -> (initial motion: "default" or an OBP pitch id, settings dict or None = no optimisation).
GRID = {
    "default_initial": ("default", None),
    "default": ("default", FULL),
    "short_budget": ("default", dict(FULL, max_iter=300, max_outer=3)),
    "basis_30": ("default", dict(FULL, n_basis=30)),
    "capture_1031_2_initial": ("1031_2", None),
    "capture_1031_2": ("1031_2", FULL),
    "capture_1031_3_initial": ("1031_3", None),
    "capture_1031_3": ("1031_3", FULL),
}
#: The job's own lines; the sweeps' (jaxpitch.sweep, jaxpitch.bfgs) are indented under them (:data:`INDENT`).
log = job_logger("robustness")
INDENT = STUDY_INDENT


#: The study's own input option (--capture) and its add_argument keywords.
CAPTURE_OPTION = dict(metavar="FILE", default=None,
                      help="OBP joint-centre CSV of the captured runs (default ../shared/data/obp/landmarks_1031.csv; "
                           "when that default is absent its runs are skipped with a warning; a FILE given must exist "
                           "and applies only to runs that start from a capture)")


def parse_args(argv=None):
    return study_parser("robustness", __doc__, GRID, {"--capture": CAPTURE_OPTION}).parse_args(argv)


def _labels(arm, t, qs, names, balls):
    """Per hand-end point: Table 3 rows and labels (margin and rate rules) of motions qs (B, N, 12)."""
    from jaxpitch import analysis
    from jaxpitch.model import scale_arm
    from jaxpitch.motion import Motion

    out = {}
    for point, frac in presets.HAND_END_POINTS.items():
        arm_h = scale_arm(arm, hand_end=frac * float(arm.stature))
        rows = {}
        for i, n in enumerate(names):
            s = analysis.kinematic_series(arm_h, Motion(t=t, q=qs[i]), balls[n])
            rows[n] = analysis.table3_row(s["t"], s, s["release"])
        out[point] = (rows, analysis.group_balls_explained(rows), analysis.group_balls(rows, rule="rate"))
    return out


def _capture_of(args, runs):
    """(capture file, skipped run -> reason) for the selected runs; ValueError for options that do not apply.

    A --capture given must exist and be used by a run; the default capture, when absent, skips
    its runs (the shared data may not be there). Refuses the optimiser's options when no run is
    optimised, and a selection left with nothing to run.
    """
    optimised = [r for r in runs if GRID[r][1] is not None]
    if not optimised:
        given = [f"--{k.replace('_', '-')}" for k in ("max_iter", "max_outer", "n_basis", "progress_every")
                 if getattr(args, k, None) is not None]
        if given:
            raise ValueError(f"{', '.join(given)}: only applies to optimised runs; --runs {','.join(runs)} "
                             "evaluates the initial motions without optimisation")
    captured = [r for r in runs if GRID[r][0] != "default"]
    if args.capture is not None:
        if not captured:
            raise ValueError(f"--capture: only applies to the runs that start from a capture "
                             f"({', '.join(r for r in GRID if GRID[r][0] != 'default')}); --runs {','.join(runs)} "
                             "uses the default motion only")
        if not os.path.isfile(args.capture):
            what = "is a folder, not a file" if os.path.isdir(args.capture) else "file not found"
            raise FileNotFoundError(f"--capture {args.capture}: {what} (needed by the runs "
                                    f"{', '.join(captured)})")
        return args.capture, {}
    capture = os.path.normpath(CAPTURE_FILE)
    if not captured or os.path.isfile(capture):
        return capture, {}
    skipped = {r: f"capture file not found: {capture}" for r in captured}
    if len(skipped) == len(runs):
        raise FileNotFoundError(f"nothing to run: --runs {','.join(runs)} all start from the default capture "
                                f"{capture}, which is not there; give --capture FILE or other --runs")
    return capture, skipped


def main(argv=None) -> int:
    return run_guarded("robustness", _run, parse_args(argv), indent=INDENT)


def _run(args) -> int:
    from jaxpitch.files import atomic_write_text
    from jaxpitch.optimize import status_name
    from jaxpitch.sweep import run_sweep

    par, runs, names, balls, out, (capture, skipped) = start_study(args, GRID, _capture_of)
    cache = {}
    for source in dict.fromkeys(GRID[r][0] for r in runs if r not in skipped):
        load_initial(source, cache, file=capture)  # every capture read and fitted before the first optimisation
    log.info(f"robustness: {len(runs)} runs x {len(presets.HAND_END_POINTS)} hand-end points x {len(names)} balls; output {out}")
    t0 = time.perf_counter()
    results = {}
    for k, run in enumerate(runs, 1):
        source, settings = GRID[run]
        if run in skipped:
            log.warning(f"[{k}/{len(runs)}] {run}: skipped, {skipped[run]}")
            continue
        arm, motion, desc = load_initial(source, cache, file=capture)
        if settings is None:
            qs = np.broadcast_to(np.asarray(motion.q), (len(names),) + motion.q.shape)
            status = ["not optimised"] * len(names)
            settings_txt = "no optimisation"
        else:
            s = with_budget_overrides(settings, args)
            config = config_of(s, progress_every_of(args))
            settings_txt = budget_text(s)
            log.info(f"  [{k}/{len(runs)}] {run}: {desc}, {settings_txt} ...")
            res = run_sweep(arm, motion, balls, config, out_dir=os.path.join(out, "runs", run), resume=True,
                            progress=logging.getLogger("jaxpitch.sweep").info, devices=par.devices)
            qs = res["q"]
            status = [status_name(v) for v in res["status"]]
        if not par.is_main:  # process 0 holds every ball (gathered) and labels them
            continue
        labels = _labels(arm, motion.t, qs, names, balls)
        results[run] = dict(source=desc, settings=settings_txt, status=status, labels=labels)
        fing = labels["fingertip"][1]
        log.info(f"  [{k}/{len(runs)}] {run} ({time.perf_counter() - t0:.0f} s): "
                 + ", ".join(f"{n} {fing[n][0]}" for n in names))

    if not par.is_main:  # process 0 writes the tables
        log.info(f"robustness: process {par.process} of {par.processes} done; process 0 writes the outputs")
        return 0
    csv_text, md_text = _tables(runs, names, results, skipped)
    atomic_write_text(os.path.join(out, "robustness.csv"), csv_text)
    atomic_write_text(os.path.join(out, "robustness.md"), md_text)
    log.info(f"\n{md_text}\nwrote robustness.csv and robustness.md to {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _tables(runs, names, results, skipped):
    from jaxpitch import analysis

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["run", "initial_motion", "settings", "hand_end", "ball", "status", "label", "paper", "agree",
                "release_margin_mps", "margin_window_min_mps", "margin_window_max_mps", "hand_ball_rate_mps2",
                "rate_rule_label", "reason"])
    done = [r for r in runs if r in results]
    for run in done:
        r = results[run]
        for point, (rows, expl, rate) in r["labels"].items():
            for i, n in enumerate(names):
                lab, why = expl[n]
                row = rows[n]
                w.writerow([run, r["source"], r["settings"], point, n, r["status"][i], lab,
                            analysis.PAPER_GROUPS.get(n, ""), lab == analysis.PAPER_GROUPS.get(n),
                            f"{row['release_margin']:.4f}", f"{row['margin_window_min']:.4f}",
                            f"{row['margin_window_max']:.4f}", f"{row['hand_ball_rate']:.4g}", rate[n], why])
    md = ["# Robustness of the grouping", "",
          "Labels by the margin rule (ball-centre minus hand-end speed at release, docs/model.md \"Grouping\"); "
          "`*` marks a run whose optimisation did not converge for that ball. Runs:", ""]
    for run in runs:
        if run in results:
            md.append(f"- `{run}`: {results[run]['source']}, {results[run]['settings']}")
        else:
            md.append(f"- `{run}`: skipped, {skipped.get(run, 'not run')}")
    for point in presets.HAND_END_POINTS:
        md += ["", f"## Hand end at the {point.replace('_', ' ')}", "",
               "| ball | paper | " + " | ".join(done) + " | agree |", "|---" * (len(done) + 3) + "|"]
        for i, n in enumerate(names):
            cells, agree = [], 0
            for run in done:
                r = results[run]
                lab = r["labels"][point][1][n][0]
                agree += lab == analysis.PAPER_GROUPS.get(n)
                star = "*" if r["status"][i] not in ("converged", "not optimised") else ""
                cells.append(lab + star)
            md.append(f"| {n} | {analysis.PAPER_GROUPS.get(n, '-')} | " + " | ".join(cells) + f" | {agree}/{len(done)} |")
        totals = [sum(results[run]["labels"][point][1][n][0] == analysis.PAPER_GROUPS.get(n) for n in names)
                  for run in done]
        md.append("| **balls agreeing** | | " + " | ".join(f"{v}/{len(names)}" for v in totals) + " | |")
    md += ["", "## Rate rule (Table 3's bottom row with acceleration-phase overtaking), fingertip", "",
           "| ball | paper | " + " | ".join(done) + " |", "|---" * (len(done) + 2) + "|"]
    for n in names:
        md.append(f"| {n} | {analysis.PAPER_GROUPS.get(n, '-')} | "
                  + " | ".join(results[run]["labels"]["fingertip"][2][n] for run in done) + " |")
    return buf.getvalue(), "\n".join(md) + "\n"


if __name__ == "__main__":
    sys.exit(main())
