"""What decides the optimum? The 8 balls under a grid of single changes against the default configuration.

    python -m experiments.ablation [--out results/ablation] [--runs NAMES] [--balls NAMES] [--obp DIR]

Every run of the grid (:data:`GRID`, docs/model.md "Ablations": each row changes ONE thing against
the main job's default, ``sweep_balls.FULL`` on the embedded fastball) optimises the balls and is
analysed as the main job analyses its run (:func:`jaxpitch.report.analyse`, without the
sensitivities): per ball its status, the finite-difference verdict on its stationarity, its branch
label and distances from the initial motion and from the reference ball's optimum, its pitch events
against the published ranges, Table 3's relative error per column against the paper in both readings
(R2, R1) and its group by the paper's sign criterion and by the margin rule. Writes
``ablation.csv`` (one row per run and ball) and ``ablation.md`` (a summary line per run), atomically,
after every run. Each run keeps its optimiser checkpoint under ``runs/<run>/checkpoint.npz`` and,
once analysed, its result in ``runs/<run>/result.json`` (keyed by everything the result depends on),
so an interrupted study resumes where it stopped and a finished run is never redone, not even its
analysis. ``--verbose`` / ``--quiet`` / ``--progress-every N`` and ``--devices`` (default all: the
balls queued to every core) / ``--processes`` as for ``python -m experiments.sweep_balls``.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import logging
import os
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics and the optimiser

from jaxpitch.jobs.compile_flags import prefer_fast_compile  # noqa: E402

prefer_fast_compile()  # before the first computation: XLA reads its flags once

from jaxpitch.jobs.cli import (  # noqa: E402
    STUDY_INDENT, job_logger, progress_every_of, run_guarded,
)
from jaxpitch.jobs.grid import (  # noqa: E402
    OBP_DIR, budget_text, load_initial, start_study, study_parser, with_budget_overrides,
)
from jaxpitch.jobs.sweep_balls import FULL, config_of  # noqa: E402
from jaxpitch import presets  # noqa: E402

#: The default floor of a zero penalty's weight (``ObjectiveSettings.zero_penalty_scale``): a unit
#: violation of 1 m/s release-speed shortfall, 1 deg outside a range, 1 N m over a threshold [ours].
DEFAULT_FLOOR = (1.0, 1.0, 1.0)
#: A floor so large that the weight it gives, W_k = r_k J0 / floor_k (objective.normalise_weights), is
#: zero to rounding: 1e12 m/s, deg or N m make floor_k >= 1e20 in the term's units, so W_k J_k / E
#: <= r_k J_k / floor_k < 1e-16 for any J_k a pitch reaches (J2 <= 35^2 (m/s)^2, J3 <= 10 rad^2 s,
#: J4 <= 1e4 N^2 m^2 s). The weight-ratio rule has no setting to set W_k to 0 itself.
ZERO_WEIGHT_FLOOR = 1e12
#: The twelve OBP C3D pitchers (files under the OBP folder: ``--obp``); the run is ``c3d_<session>``.
C3D_PITCHES = (
    "000874_001562_73_211_003_FF_918.c3d",
    "c3d/001002_003132_72_216_001_FF_924.c3d", "c3d/001003_001729_79_233_002_FF_906.c3d",
    "c3d/001005_002655_71_208_001_FF_848.c3d", "c3d/001017_001759_71_175_001_FF_839.c3d",
    "c3d/001027_001782_72_215_002_FF_738.c3d", "c3d/001062_001830_66_186_002_FF_835.c3d",
    "c3d/001068_001845_75_204_002_FF_875.c3d", "c3d/001466_002653_75_170_001_FF_909.c3d",
    "c3d/001539_003035_69_204_002_FF_869.c3d", "c3d/001540_002989_71_185_001_FF_805.c3d",
    "c3d/001547_002889_73_245_001_FF_795.c3d",
)
#: The OBP joint-centre file of the two captured pitches 1031_2 and 1031_3 (under ``--obp``).
LANDMARKS = "landmarks_1031.csv"


@dataclasses.dataclass(frozen=True)
class Ablation:
    """One row of the grid: what it changes against the default and where its number comes from.

    initial: ``"default"`` (the embedded fastball), an OBP pitch id of :data:`LANDMARKS`, or ``"c3d"``;
    file: the capture file relative to the OBP folder (None for the default motion);
    floor: ``ObjectiveSettings.zero_penalty_scale`` (release speed [m/s], joint angle [deg], torque [N m]);
    change: what differs from the default, in words; source: the source of its number.
    """

    change: str
    source: str
    initial: str = "default"
    file: str | None = None
    floor: tuple = DEFAULT_FLOOR


def _c3d_runs() -> dict:
    return {f"c3d_{os.path.basename(f).split('_')[0]}": Ablation(
        change=f"initial motion: OBP C3D pitch {os.path.basename(f)} (fitted to its subject's arm)",
        source="OpenBiomechanics Project, Driveline Baseball (../shared/data/obp/LICENSE-DATA.md)",
        initial="c3d", file=f) for f in C3D_PITCHES}


#: The grid: run name -> :class:`Ablation`. Every row but ``default`` changes one thing.
GRID = {
    "default": Ablation(change="none: the main job's default (sweep_balls.FULL, the embedded fastball)",
                        source="docs/model.md"),
    "w2_zero": Ablation(change="W2 = 0 (no release-speed penalty)", floor=(ZERO_WEIGHT_FLOOR, 1.0, 1.0),
                        source=f"the weight floor at {ZERO_WEIGHT_FLOOR:g} m/s (no weight-ratio setting)"),
    "w3_zero": Ablation(change="W3 = 0 (no joint-range penalty)", floor=(1.0, ZERO_WEIGHT_FLOOR, 1.0),
                        source=f"the weight floor at {ZERO_WEIGHT_FLOOR:g} deg (no weight-ratio setting)"),
    "w4_zero": Ablation(change="W4 = 0 (no joint-torque penalty)", floor=(1.0, 1.0, ZERO_WEIGHT_FLOOR),
                        source=f"the weight floor at {ZERO_WEIGHT_FLOOR:g} N m (no weight-ratio setting)"),
    "floor_x0.1": Ablation(change="zero-term weight floor / 10: 0.1 m/s, 0.1 deg, 0.1 N m", floor=(0.1, 0.1, 0.1),
                           source="ours: the default floor 1 m/s, 1 deg, 1 N m scaled by 1/10"),
    "floor_x10": Ablation(change="zero-term weight floor x 10: 10 m/s, 10 deg, 10 N m", floor=(10.0, 10.0, 10.0),
                          source="ours: the default floor 1 m/s, 1 deg, 1 N m scaled by 10"),
    "capture_1031_2": Ablation(change="initial motion: OBP pitch 1031_2 (joint centres, fitted)", initial="1031_2",
                               file=LANDMARKS, source="OpenBiomechanics Project, landmarks_1031.csv"),
    "capture_1031_3": Ablation(change="initial motion: OBP pitch 1031_3 (joint centres, fitted)", initial="1031_3",
                               file=LANDMARKS, source="OpenBiomechanics Project, landmarks_1031.csv"),
    **_c3d_runs(),
}
#: Changes the project's issue asks for that need a library setting that does not exist yet; listed in
#: ablation.md so the table says what it does not measure.
NOT_AVAILABLE = (
    ("torque thresholds counted only while the ball is held, and doubled",
     "objective.TORQUE_THRESHOLDS and the held/free split are module constants, no ObjectiveSettings field"),
    ("the literal medical (AAOS) joint ranges against the widened ones",
     "presets.JOINT_RANGES_DEG is read by the objective as a constant, no ObjectiveSettings field"),
    ("the zero-term weight floor against holding the previous weight",
     "objective.normalise_weights has the floor only; the floor's size is varied instead (floor_x0.1, floor_x10)"),
    ("local against global search", "optimize has no search option"),
)
#: Version of result.json's content; a new version recomputes every run's analysis (not its optimisation).
RESULT_FORMAT = 1
RESULT = "result.json"
#: The job's own lines; the sweeps' (jaxpitch.sweep, jaxpitch.bfgs) are indented under them.
log = job_logger("ablation")
INDENT = STUDY_INDENT
#: Table 3 columns compared with the paper (analysis.TABLE3_MERIT_COLUMNS) and their short names.
MERIT_SHORT = {"elbow_max_speed": "elbow", "wrist_max_speed": "wrist", "hand_max_speed": "hand",
               "ball_release_speed": "speed", "release_time": "t_rel"}
READINGS = ("R2", "R1")


#: The study's own input option (--obp) and its add_argument keywords.
OBP_OPTION = dict(metavar="DIR", default=None,
                  help="the OBP data folder of the captured initial motions (default ../shared/data/obp beside the "
                       "checkout; when that default is absent its runs are skipped with a warning; a DIR given "
                       "must exist)")


def parse_args(argv=None):
    return study_parser("ablation", __doc__, GRID, {"--obp": OBP_OPTION}).parse_args(argv)


def _capture_files(args, runs):
    """(OBP folder, skipped run -> reason): a run whose capture file is missing is skipped.

    A ``--obp`` given must be a folder; with the default folder absent its runs are skipped with a
    warning. A selection left with nothing to run is an error.
    """
    folder = os.path.normpath(args.obp if args.obp is not None else OBP_DIR)
    captured = [r for r in runs if GRID[r].file is not None]
    if args.obp is not None:
        if not captured:
            raise ValueError(f"--obp: only applies to the runs that start from a capture; --runs {','.join(runs)} "
                             "uses the default motion only")
        if not os.path.isdir(args.obp):
            raise FileNotFoundError(f"--obp {args.obp}: not a folder")
    skipped = {r: f"capture file not found: {os.path.join(folder, GRID[r].file)}" for r in captured
               if not os.path.isfile(os.path.join(folder, GRID[r].file))}
    if skipped and len(skipped) == len(runs):
        raise FileNotFoundError(f"nothing to run: --runs {','.join(runs)} all start from captures that are not "
                                f"there ({next(iter(skipped.values()))}); give --obp DIR or other --runs")
    return folder, skipped


def _config(run: str, settings: dict, args):
    """The optimiser's settings of a run: the main job's (sweep_balls.config_of) with the run's floor."""
    config = config_of(settings, progress_every_of(args))
    objective = dataclasses.replace(config.objective, zero_penalty_scale=tuple(float(v) for v in GRID[run].floor))
    return dataclasses.replace(config, objective=objective)


def _key(run: str, names, settings: dict, folder: str) -> str:
    """16 hex digits of a SHA-256 of everything a run's result depends on (but the library's code)."""
    spec = dataclasses.asdict(GRID[run])
    if spec["file"] is not None:
        path = os.path.join(folder, spec["file"])
        spec["file"] = [os.path.abspath(path), os.path.getsize(path)]
    text = json.dumps([RESULT_FORMAT, run, spec, list(names), sorted(settings.items())], sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _cached(path: str, key: str):
    """The result stored at ``path`` when its key is ``key``, else None (absent, unreadable, other inputs)."""
    try:
        with open(path, encoding="utf-8") as f:
            entry = json.load(f)
    except (OSError, ValueError):
        return None
    return entry if isinstance(entry, dict) and entry.get("key") == key else None


def _ball_entries(rep, res) -> dict:
    """Per ball, the numbers of one run's analysis (:func:`jaxpitch.report.analyse`) that the tables show."""
    from jaxpitch import report

    merits = report.table3_merits(rep.rows)
    out = {}
    for i, n in enumerate(rep.names):
        s, b = rep.solver[n], rep.branch[n]
        checks = rep.event_checks[n]
        out[n] = {
            "status": s["status"], "converged": s["converged"], "fd_agrees": s["fd_check"]["agrees"],
            "verified": s["verified"], "objective": float(res["value"][i]),
            "release_speed_mps": float(rep.rows[n]["ball_release_speed"]),
            "branch": b["label"], **{k + "_rad": b[k] for k in ("rms_from_initial", "max_from_initial",
                                                                 "rms_from_reference", "max_from_reference")},
            "events_inside": sum(c["inside"] for c in checks), "events_compared": len(checks),
            "events_outside": [c["name"] for c in checks if not c["inside"]],
            "table3_error": {r: merits[r]["errors"].get(n) for r in READINGS},
            "sign_label": rep.sign_groups[n][0], "margin_label": rep.groups[n][0],
        }
    return out


def main(argv=None) -> int:
    return run_guarded("ablation", _run, parse_args(argv), indent=INDENT)


def _run(args) -> int:
    from jaxpitch import report
    from jaxpitch.files import atomic_write_json, atomic_write_text
    from jaxpitch.sweep import run_sweep

    par, runs, names, balls, out, (folder, skipped) = start_study(args, GRID, _capture_files)
    settings = with_budget_overrides(FULL, args)
    todo = [r for r in runs if r not in skipped]
    log.info(f"ablation: {len(todo)} runs x {len(names)} balls ({budget_text(settings)}); output {out}")
    t0, spent, cache, results = time.perf_counter(), [], {}, {}
    for k, run in enumerate(runs, 1):
        head = f"  [{k}/{len(runs)}] {run}"
        if run in skipped:
            log.warning(f"[{k}/{len(runs)}] {run}: skipped, {skipped[run]}")
            continue
        spec, run_dir = GRID[run], os.path.join(out, "runs", run)
        key = _key(run, names, settings, folder)
        cached = _cached(os.path.join(run_dir, RESULT), key) if par.is_main else None
        if cached is not None and par.processes == 1:
            results[run] = cached
            log.info(f"{head}: done earlier, reused ({os.path.join(run_dir, RESULT)})")
            continue
        t_run = time.perf_counter()
        file = None if spec.file is None else os.path.join(folder, spec.file)
        arm, motion, desc = load_initial(spec.initial, cache, file=file, option="--obp")
        config = _config(run, settings, args)
        log.info(f"{head}: {spec.change}; {desc} ...")
        res = run_sweep(arm, motion, balls, config, out_dir=run_dir, resume=True,
                        progress=logging.getLogger("jaxpitch.sweep").info, devices=par.devices)
        if not par.is_main:  # process 0 holds every ball (gathered) and analyses them
            continue
        if cached is None:
            rep = report.analyse(arm, motion, balls, res, config, source=desc, settings=settings, progress=None,
                                 sensitivity=False)
            cached = dict(key=key, run=run, change=spec.change, source=spec.source, initial_motion=desc,
                          settings=budget_text(settings), floor=list(spec.floor), balls=_ball_entries(rep, res))
            atomic_write_json(os.path.join(run_dir, RESULT), cached)
        results[run] = cached
        spent.append(time.perf_counter() - t_run)
        left = sum(1 for r in runs[k:] if r not in skipped)
        b = cached["balls"]
        log.info(f"{head} ({spent[-1]:.0f} s, total {time.perf_counter() - t0:.0f} s"
                 + (f", ETA ~{left * sum(spent) / len(spent):.0f} s at this pace" if left else "") + "): "
                 + f"converged {sum(v['converged'] for v in b.values())}/{len(b)}, branches "
                 + _branch_counts(b))
        csv_text, md_text = _tables(runs, results, skipped)  # after every run: a partial study has its tables
        atomic_write_text(os.path.join(out, "ablation.csv"), csv_text)
        atomic_write_text(os.path.join(out, "ablation.md"), md_text)

    if not par.is_main:  # process 0 writes the tables
        log.info(f"ablation: process {par.process} of {par.processes} done; process 0 writes the outputs")
        return 0
    csv_text, md_text = _tables(runs, results, skipped)
    atomic_write_text(os.path.join(out, "ablation.csv"), csv_text)
    atomic_write_text(os.path.join(out, "ablation.md"), md_text)
    log.info(f"\n{md_text}\nwrote ablation.csv and ablation.md to {out} in {time.perf_counter() - t0:.1f} s")
    return 0


def _branch_counts(balls: dict) -> str:
    """``A 5, B 3``: how many balls of a run end on each branch."""
    labels = [v["branch"] for v in balls.values()]
    return ", ".join(f"{lab} {labels.count(lab)}" for lab in dict.fromkeys(sorted(labels)))


def _num(v, fmt: str) -> str:
    return "" if v is None else fmt.format(v)


#: ablation.csv's columns (docs/outputs.md, "The ablation job").
CSV_COLUMNS = (["run", "change", "initial_motion", "settings", "ball", "status", "converged", "fd_agrees",
                "verified", "objective", "release_speed_mps", "branch", "rms_from_initial_rad",
                "max_from_initial_rad", "rms_from_reference_rad", "max_from_reference_rad", "events_inside",
                "events_compared", "events_outside"]
               + [f"{r.lower()}_error_{short}" for r in READINGS for short in MERIT_SHORT.values()]
               + ["sign_label", "margin_label", "paper_group"])


def _within(balls: dict, reading: str, column: str) -> str:
    """``k/n``: the balls whose Table 3 ``column`` is within analysis.TABLE3_MERIT_TOL of the paper's."""
    from jaxpitch import analysis

    errs = [e[column] for e in (v["table3_error"][reading] for v in balls.values()) if e and e.get(column) is not None]
    return f"{sum(abs(e) <= analysis.TABLE3_MERIT_TOL for e in errs)}/{len(errs)}"


def _agreement(balls: dict, key: str) -> str:
    from jaxpitch import analysis

    k, n = analysis.group_agreement({b: v[key] for b, v in balls.items()})
    return f"{k}/{n}"


def _tables(runs, results, skipped):
    """ablation.csv and ablation.md texts from the runs' stored results (``result.json`` dicts)."""
    from jaxpitch import analysis

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    done = [r for r in runs if r in results]
    for run in done:
        r = results[run]
        for n, v in r["balls"].items():
            errs = [_num((v["table3_error"][rd] or {}).get(c), "{:.4f}") for rd in READINGS for c in MERIT_SHORT]
            w.writerow([run, r["change"], r["initial_motion"], r["settings"], n, v["status"], v["converged"],
                        v["fd_agrees"], v["verified"], _num(v["objective"], "{:.6g}"),
                        _num(v["release_speed_mps"], "{:.3f}"), v["branch"],
                        *(_num(v[k], "{:.4f}") for k in ("rms_from_initial_rad", "max_from_initial_rad",
                                                          "rms_from_reference_rad", "max_from_reference_rad")),
                        v["events_inside"], v["events_compared"], ";".join(v["events_outside"]), *errs,
                        v["sign_label"], v["margin_label"], analysis.PAPER_GROUPS.get(n, "")])
    tol = f"{100 * analysis.TABLE3_MERIT_TOL:g} %"
    md = ["# Ablations: what decides the optimum", "",
          "Each run changes one thing against the default (docs/model.md, \"Ablations\"). Columns: balls converged "
          "(and verified by finite differences); branch labels (docs/model.md \"Branches\", reference "
          f"{presets.BRANCH_REFERENCE_BALL}); RMS distance of the optima from the initial motion over theta5..11 "
          "[rad, min-max]; pitch events inside the published ranges (all balls, and the reference ball); "
          f"Table 3 columns within {tol} of the paper, reading R2 (R1 in one cell: elbow/wrist/hand/release "
          "speed); groups agreeing with the paper by its sign criterion and by the margin rule.", "",
          "| run | converged (verified) | branches | from initial [rad] | events in range | "
          f"{presets.BRANCH_REFERENCE_BALL} events | R2 elbow | R2 wrist | R2 hand | R2 release speed | "
          "R2 release time | R1 e/w/h/v | grouping sign | grouping margin |", "|---" * 14 + "|"]
    for run in done:
        b = results[run]["balls"]
        rms = [v["rms_from_initial_rad"] for v in b.values() if v["rms_from_initial_rad"] is not None]
        ref = b.get(presets.BRANCH_REFERENCE_BALL)
        r1 = "/".join(_within(b, "R1", c).split("/")[0] for c in list(MERIT_SHORT)[:4])
        md.append(f"| `{run}` | {sum(v['converged'] for v in b.values())}/{len(b)} "
                  f"({sum(bool(v['verified']) for v in b.values())}) | {_branch_counts(b)} | "
                  + (f"{min(rms):.2f}-{max(rms):.2f}" if rms else "-") + " | "
                  f"{sum(v['events_inside'] for v in b.values())}/{sum(v['events_compared'] for v in b.values())} | "
                  + (f"{ref['events_inside']}/{ref['events_compared']}" if ref else "-") + " | "
                  + " | ".join(_within(b, "R2", c) for c in MERIT_SHORT)
                  + f" | {r1} | {_agreement(b, 'sign_label')} | {_agreement(b, 'margin_label')} |")
    md += ["", "Runs:", ""]
    for run in runs:
        spec = GRID[run]
        if run in results:
            md.append(f"- `{run}`: {spec.change} ({spec.source}); {results[run]['initial_motion']}, "
                      f"{results[run]['settings']}")
        else:
            md.append(f"- `{run}`: {spec.change}: skipped, {skipped.get(run, 'not run')}")
    md += ["", "Not yet available (the library has no setting for the change):", ""]
    md += [f"- {what}: {why}" for what, why in NOT_AVAILABLE]
    return buf.getvalue(), "\n".join(md) + "\n"


if __name__ == "__main__":
    sys.exit(main())
