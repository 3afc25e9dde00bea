"""What the grid studies share (``robustness``, ``ablation``): run names, budget overrides, initial motions.

A grid study optimises the balls under several named runs, each with its own initial motion and
settings, one folder ``runs/<run>/`` per run (its :mod:`jaxpitch.sweep` checkpoint). These helpers
parse ``--runs`` / ``--balls`` lists, apply the ``--max-iter`` / ``--max-outer`` / ``--n-basis``
overrides to a run's settings, and read (and fit, once per study) each initial motion: the embedded
default fastball, an OBP joint-centre CSV pitch or a C3D file, through
:func:`jaxpitch.capture.load_motion`, as the main job's ``--initial-motion`` does.
"""

from __future__ import annotations

import os
from typing import NamedTuple

#: The optimiser's budget keys a grid study's command line may override (``--max-iter`` ...).
BUDGET_OVERRIDES = ("max_iter", "max_outer", "n_basis")
#: The OBP data folder beside the checkout: this file is jaxpitch/jobs/grid.py, three folders up is the
#: checkout, and shared/ sits beside it (never copied into the repository).
OBP_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))),
                       os.pardir, "shared", "data", "obp")


def names_of(text: str, known, what: str) -> list:
    """The comma-separated names of ``text``, each one of ``known``, in order, without repeats.

    Raises ValueError naming the option ``--<what>`` for an empty list or an unknown name.
    """
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise ValueError(f"--{what}: expected at least one name, got {text!r}")
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"--{what}: unknown {', '.join(unknown)}; known: {', '.join(known)}")
    return list(dict.fromkeys(names))


def check_budget_overrides(args) -> None:
    """ValueError naming ``--max-iter`` / ``--max-outer`` / ``--n-basis`` when one is given below 1."""
    for k in BUDGET_OVERRIDES:
        v = getattr(args, k, None)
        if v is not None and v < 1:
            raise ValueError(f"--{k.replace('_', '-')}: expected a positive integer, got {v}")


def with_budget_overrides(settings: dict, args) -> dict:
    """A copy of a run's settings (``n_basis``, ``max_iter``, ``max_outer``) with the overrides given in ``args``."""
    s = dict(settings)
    for k in BUDGET_OVERRIDES:
        if getattr(args, k, None) is not None:
            s[k] = getattr(args, k)
    return s


def budget_text(s: dict) -> str:
    """``15 B-splines, <= 3000 BFGS iterations, <= 12 outer`` for a run's settings."""
    return f"{s['n_basis']} B-splines, <= {s['max_iter']} BFGS iterations, <= {s['max_outer']} outer"


def load_initial(source: str, cache: dict, *, file: str | None = None, option: str = "--capture"):
    """(arm, motion, description) of an initial motion, read and fitted once per ``cache``.

    Args:
      source: ``"default"`` (the embedded fastball, :func:`jaxpitch.motion.default_motion`), an OBP
        pitch id in the joint-centre CSV ``file`` (``"1031_2"``), or ``"c3d"`` (the C3D file ``file``).
      cache: source key -> result, shared by a study's runs.
      file: the capture file (landmarks CSV or C3D); option: the command-line option that named it,
        for the error messages.
    Raises:
      FileNotFoundError naming ``option`` when ``file`` is not there; CaptureError (a ValueError)
      naming ``option`` and the pitch when the capture cannot be read or fitted.
    """
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion

    key = source if source != "c3d" else f"c3d:{file}"
    if key in cache:
        return cache[key]
    if source == "default":
        arm = default_arm()
        cache[key] = (arm, default_motion(arm), "jaxpitch default fastball")
        return cache[key]
    from jaxpitch.capture import CaptureError, load_motion

    if not os.path.isfile(file):
        raise FileNotFoundError(f"{option} {file}: file not found")
    what = f"C3D pitch {os.path.basename(file)}" if source == "c3d" else f"OBP pitch {source}"
    try:
        motion, fit = load_motion(file, pitch=None if source == "c3d" else source, return_fit=True)
    except CaptureError as e:  # the message names the file; say which option and pitch read it
        raise CaptureError(f"{option} ({what}): {e}") from None
    cache[key] = (fit.arm, motion, what)
    return cache[key]


class Study(NamedTuple):
    """What :func:`start_study` set up: the parallel layout, the selection, and the output folder."""

    par: object  # jaxpitch.jobs.cli.Parallel
    runs: list  # the selected runs of the grid, in the grid's order of --runs
    names: list  # the balls
    balls: dict  # name -> Ball
    out: str  # the output folder, absolute (made, and locked for this job)
    inputs: object  # what ``check_inputs(args, runs)`` returned


def start_study(args, grid, check_inputs) -> Study:
    """The start every grid study shares, in this order, before any computation.

    Devices and processes (:func:`jaxpitch.jobs.cli.setup_parallel`), ``--runs`` among ``grid``'s
    names and ``--balls`` among Table 2's (default all, presets.BALL_ORDER), the budget overrides,
    the study's own inputs (``check_inputs(args, runs)``, e.g. the capture files), the output
    folder (``--out``: writable, made, its lock held until the job ends), and the resume hint: every
    run keeps its checkpoint in ``runs/<run>/checkpoint.npz`` and rerunning the command resumes it.
    """
    from jaxpitch import presets
    from jaxpitch.balls import BALLS
    from jaxpitch.jobs.cli import check_out_folder, hold_output, set_resume_hint, setup_parallel

    par = setup_parallel(args)  # before any computation: the device count is fixed at JAX's start
    runs = names_of(args.runs, list(grid), "runs") if args.runs is not None else list(grid)
    names = names_of(args.balls, list(BALLS), "balls") if args.balls is not None else list(presets.BALL_ORDER)
    check_budget_overrides(args)
    inputs = check_inputs(args, runs)
    check_out_folder(args.out)
    out = os.path.abspath(args.out)
    set_resume_hint(os.path.join(out, "runs", "*", "checkpoint.npz"), flag=None)  # every run resumes by itself
    os.makedirs(out, exist_ok=True)
    hold_output(out)  # one run per folder until the job ends
    return Study(par=par, runs=runs, names=names, balls={n: BALLS[n] for n in names}, out=out, inputs=inputs)


def study_parser(job: str, description: str, grid, inputs: dict | None = None):
    """The command line of a grid study ``python -m experiments.<job>``.

    ``--out`` (default ``results/<job>/``), ``--runs`` (names of ``grid``), ``--balls``, the study's
    own input options (``inputs``: option -> ``add_argument``'s keywords), ``--max-iter`` / ``--max-outer`` / ``--n-basis``
    (overrides of every optimised run's budget), the logging options and ``--devices`` / ``--processes``.
    """
    import argparse

    from jaxpitch import presets
    from jaxpitch.jobs.cli import ArgumentParser, add_logging_options, add_parallel_options

    p = ArgumentParser(prog=f"python -m experiments.{job}", description=description,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", metavar="DIR", default=os.path.join("results", job),
                   help=f"output folder (default results/{job}/)")
    p.add_argument("--runs", metavar="NAMES", help=f"comma-separated subset of the grid (default all: {','.join(grid)})")
    p.add_argument("--balls", metavar="NAMES",
                   help=f"comma-separated subset of the Table 2 balls (default all: {','.join(presets.BALL_ORDER)})")
    for option, kw in (inputs or {}).items():
        p.add_argument(option, **kw)
    p.add_argument("--max-iter", type=int, metavar="N", help="override every optimised run's BFGS iterations per inner loop")
    p.add_argument("--max-outer", type=int, metavar="N", help="override every optimised run's outer iterations")
    p.add_argument("--n-basis", type=int, metavar="K", help="override every optimised run's B-splines per joint")
    add_logging_options(p, progress_every=True)
    add_parallel_options(p)
    return p
