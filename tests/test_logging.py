"""Logging and progress (issue item 6): the library logs and never prints; the jobs' --verbose / --quiet /
--progress-every; the compile and ETA lines; the inner BFGS progress changes no result and costs nothing when off."""

import ast
import logging
import os
import pathlib
import subprocess
import sys
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from job_env import quick_compile_env

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "jaxpitch"
#: The CLI's persistent compilation cache for the tests (tests/test_sweep.py's).
CACHE = os.environ["JAXPITCH_CACHE_DIR"]  # the suite's compile cache (tests/conftest.py)
#: One xdist worker runs this module, so its compiled sweep step is built once; the group also holds the main
#: job's quick-compiled CLI runs of tests/test_faults.py and tests/test_signals.py, whose finite-difference check
#: and analysis are this module's CLI runs' programs (compiled once, then read from the compile cache).
pytestmark = pytest.mark.xdist_group("main_job_runs")


def _library_files():
    return sorted(p for p in PACKAGE.rglob("*.py") if "jobs" not in p.relative_to(PACKAGE).parts)


# ------------------------------------------------------------------------------ the library never prints
def test_no_print_in_the_library():
    """No ``print`` (call or reference, e.g. ``progress=print``) in jaxpitch/ outside jaxpitch/jobs/."""
    found = []
    for path in _library_files():
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Name) and node.id == "print":
                found.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not found, found


def test_the_library_configures_no_handler():
    """Loggers named by module under ``jaxpitch`` with one NullHandler; no basicConfig/handlers in the library."""
    import jaxpitch.log  # noqa: F401 - the NullHandler is installed on import
    from jaxpitch import bfgs, report, sweep

    assert [type(h) for h in logging.getLogger("jaxpitch").handlers] == [logging.NullHandler]
    assert (sweep.logger.name, bfgs.logger.name) == ("jaxpitch.sweep", "jaxpitch.bfgs")
    assert report.analyse.__kwdefaults__["progress"].__self__.name == "jaxpitch.report"
    configuring = {"basicConfig", "addHandler", "setLevel", "dictConfig", "fileConfig", "captureWarnings"}
    for path in _library_files():
        if path.name == "log.py":  # the NullHandler
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
                assert node.func.attr not in configuring, f"{path.relative_to(ROOT)}:{node.lineno}"


def test_format_seconds_and_progress_every_check():
    from jaxpitch.log import format_seconds
    from jaxpitch.optimize import OptimizeConfig

    assert [format_seconds(s) for s in (0.042, 12.34, 250.0, 9000.0)] == ["0.04 s", "12.3 s", "4.2 min", "2.5 h"]
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="progress_every"):
            OptimizeConfig(progress_every=bad)


def test_no_callback_is_compiled_in_when_progress_is_off():
    """progress_every is static: 0 compiles no host callback; > 0 does."""
    from jaxpitch.bfgs import BFGSSettings, minimize

    def rosen(y, _args):
        return (1 - y[0]) ** 2 + 100 * (y[1] - y[0] ** 2) ** 2

    def hlo(every):
        f = jax.jit(lambda y: minimize(rosen, y, None, BFGSSettings(max_iter=6), progress_every=every))
        return f.lower(jnp.array([-1.2, 1.0])).as_text()

    assert "callback" not in hlo(0) and "callback" in hlo(2)


def test_bfgs_progress_lines_go_to_the_bfgs_logger(caplog):
    from jaxpitch.bfgs import BFGSSettings, minimize

    def rosen(y, _args):
        return (1 - y[0]) ** 2 + 100 * (y[1] - y[0] ** 2) ** 2

    caplog.set_level(logging.INFO, logger="jaxpitch")
    res = jax.jit(lambda y: minimize(rosen, y, None, BFGSSettings(max_iter=6), progress_every=2,
                                     progress_tag={"run": 7}))(jnp.array([-1.2, 1.0]))
    jax.effects_barrier()
    lines = [r.getMessage() for r in caplog.records if r.name == "jaxpitch.bfgs"]
    assert int(res.iterations) == 6
    assert [int(ln.split()[4]) for ln in lines] == [0, 2, 4] and all(ln.startswith("run 7: bfgs iter") for ln in lines)


def test_the_fingerprint_ignores_progress_every():
    """A run with --progress-every resumes the checkpoint of one without (and back)."""
    import dataclasses

    from jaxpitch.balls import BALLS
    from jaxpitch.motion import default_motion
    from jaxpitch.optimize import OptimizeConfig
    from jaxpitch.sweep import fingerprint

    from jaxpitch.model import default_arm

    arm, m, cfg = default_arm(), default_motion(), OptimizeConfig()
    key = fingerprint(arm, ["golf"], m, cfg, BALLS["golf"])
    assert fingerprint(arm, ["golf"], m, dataclasses.replace(cfg, progress_every=5), BALLS["golf"]) == key
    assert fingerprint(arm, ["golf"], m, dataclasses.replace(cfg, max_outer=3), BALLS["golf"]) != key


def test_the_fingerprint_covers_every_input():
    """The arm, each ball's fields, the motion, the names and the settings each change it (a resume is refused)."""
    import dataclasses

    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import Motion, default_motion
    from jaxpitch.optimize import OptimizeConfig
    from jaxpitch.sweep import fingerprint

    arm, m, cfg, ball = default_arm(), default_motion(), OptimizeConfig(), BALLS["golf"]
    key = fingerprint(arm, ["golf"], m, cfg, ball)
    assert fingerprint(default_arm(), ["golf"], default_motion(), OptimizeConfig(), BALLS["golf"]) == key
    changed = {
        "stature": fingerprint(default_arm(stature=1.60), ["golf"], m, cfg, ball),
        "ball mass": fingerprint(arm, ["golf"], m, cfg, dataclasses.replace(ball, mass=0.05)),
        "ball": fingerprint(arm, ["golf"], m, cfg, BALLS["baseball"]),
        "name": fingerprint(arm, ["golf2"], m, cfg, ball),
        "motion": fingerprint(arm, ["golf"], Motion(t=m.t, q=m.q.at[10, 6].add(1e-9)), cfg, ball),
        "settings": fingerprint(arm, ["golf"], m, dataclasses.replace(cfg, outer_tol=2e-3), ball),
    }
    assert all(v != key for v in changed.values()), [k for k, v in changed.items() if v == key]


# ------------------------------------------------------------------------------ run_sweep through logging
def _tiny(progress_every=0):
    """One ball, 4 B-splines, 5 BFGS iterations, 2 outer iterations: seconds once compiled."""
    from jaxpitch import bfgs
    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import OptimizeConfig

    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=4),
                         inner=bfgs.BFGSSettings(max_iter=5, gtol=0.0, gtol_value=1e-6), max_outer=2,
                         progress_every=progress_every)
    return default_arm(), default_motion(), {"golf": BALLS["golf"]}, cfg


class _Compiles:
    """Counts XLA compilations (jax.monitoring) of functions whose name contains ``name``."""

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self, name):
        self.name, self.count = name, 0

    def __call__(self, event, duration, **kw):
        if event == self.EVENT and self.name in str(kw.get("fun_name", "")):
            self.count += 1

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self)


@pytest.fixture(scope="module")
def logged_sweeps():
    """The tiny sweep without and with inner progress, each run twice: (records, results) per run."""
    from jaxpitch.sweep import run_sweep

    out = {}
    handler = _Records()
    lg = logging.getLogger("jaxpitch")
    lg.addHandler(handler)
    old = lg.level
    lg.setLevel(logging.DEBUG)
    try:
        for every in (0, 2):
            arm, m, balls, cfg = _tiny(every)
            for run in (1, 2):
                handler.records = []
                with _Compiles("_sweep_step") as compiles:
                    res = run_sweep(arm, m, balls, cfg)
                jax.effects_barrier()
                out[every, run] = (handler.records, res, compiles.count)
    finally:
        lg.removeHandler(handler)
        lg.setLevel(old)
    return out


class _Records(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.records = []

    def emit(self, record):
        self.records.append((record.name, record.levelno, record.getMessage()))


def test_run_sweep_logs_compile_outer_and_eta_lines(logged_sweeps):
    records, _, compiles = logged_sweeps[0, 1]
    lines = [msg for name, level, msg in records if name == "jaxpitch.sweep" and level == logging.INFO]
    assert lines[0] == "compiling the optimiser (once per settings)..."
    assert lines[1].startswith("compiled the optimiser in ") and "XLA" in lines[1], lines
    assert lines[2].startswith("outer 1/2: 0/1 done") and lines[2].endswith("(1 more outer iteration at most)")
    took, eta = lines[2].split("; ")[-1].split(" (total ")[0], lines[2].split("ETA <= ")[1].split(" (")[0]
    assert took == eta  # one outer iteration left, at most as long as the last one
    assert lines[3].startswith("outer 2/2: 1/1 done") and "(total " in lines[3] and "ETA" not in lines[3]
    assert len(lines) == 4
    assert not [r for r in records if r[0] == "jaxpitch.bfgs"]  # off by default
    assert compiles == 1  # compiled once, ahead of time, and that program ran both outer iterations


def test_a_second_sweep_reuses_the_compiled_step(logged_sweeps):
    records, _, compiles = logged_sweeps[0, 2]
    assert compiles == 0
    assert not [msg for _, _, msg in records if "compil" in msg]
    assert [msg.split(":")[0] for _, level, msg in records if level == logging.INFO] == ["outer 1/2", "outer 2/2"]


def test_inner_progress_is_logged_and_changes_no_result(logged_sweeps):
    records, with_progress, _ = logged_sweeps[2, 1]
    _, without, _ = logged_sweeps[0, 1]
    inner = [msg for name, _, msg in records if name == "jaxpitch.bfgs"]
    assert [ln.split(": bfgs iter")[0] for ln in inner] == ["ball golf outer 1"] * 3 + ["ball golf outer 2"] * 3
    assert [int(ln.split()[6]) for ln in inner] == [0, 2, 4] * 2
    for k in ("q", "value", "status", "iterations", "evaluations", "history", "grad_norms", "weights"):
        np.testing.assert_array_equal(with_progress[k], without[k], err_msg=k)  # bitwise


def test_progress_callables_still_receive_the_lines(logged_sweeps, caplog):
    """progress=callable gets the lines instead of the logger; progress=None silences everything."""
    from jaxpitch.sweep import run_sweep

    arm, m, balls, cfg = _tiny()
    caplog.set_level(logging.DEBUG, logger="jaxpitch")
    lines = []
    run_sweep(arm, m, balls, cfg, progress=lines.append)
    assert [ln.split(":")[0] for ln in lines] == ["outer 1/2", "outer 2/2"]  # compiled already: no compile lines
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]
    run_sweep(arm, m, balls, cfg, progress=None)
    assert not [r for r in caplog.records if r.levelno >= logging.INFO]


# ------------------------------------------------------------------------------ the jobs' options
def _cli(*args):
    # the log lines are tested, not the optimum: XLA's quick compilation (tests/job_env.py)
    env = quick_compile_env(JAXPITCH_CACHE_DIR=str(CACHE), PYTHONUNBUFFERED="1")
    return subprocess.run([sys.executable, "-m", "experiments.sweep_balls", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600, env=env)


@pytest.fixture(scope="module")
def verbose_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("verbose")
    p = _cli("--quick", "--balls", "golf", "--max-iter", "5", "--n-basis", "4", "--max-outer", "2", "--no-animation",
             "--out", out, "--progress-every", "2", "--verbose")
    assert p.returncode == 0, p.stderr
    return out, p


def test_verbose_prints_the_inner_lines_compile_and_eta(verbose_run):
    _, p = verbose_run
    out = p.stdout.splitlines()
    assert "  compiling the optimiser (once per settings)..." in out
    assert any(ln.startswith("  compiled the optimiser in ") for ln in out), p.stdout
    inner = [ln for ln in out if ": bfgs iter" in ln]
    assert inner and all(ln.startswith("    ball golf outer ") for ln in inner), p.stdout
    assert [int(ln.split()[6]) for ln in inner] == [0, 2, 4] * 2
    assert any(ln.startswith("  outer 1/2: ") and "ETA <= " in ln for ln in out), p.stdout
    assert any(ln.startswith("  checkpoint written: ") for ln in out)  # a DEBUG line
    assert "analysing and plotting..." in p.stdout and "wrote " in p.stdout
    # warnings and errors stay on stderr, one line each
    assert "sweep_balls: warning: 1 of 1 balls did not converge" in p.stderr and "bfgs iter" not in p.stderr


def test_quiet_prints_no_progress(verbose_run):
    """--quiet: nothing on stdout, warnings on stderr; it resumes the verbose run's checkpoint (progress ignored)."""
    out, _ = verbose_run
    before = (out / "checkpoint.npz").read_bytes()
    p = _cli("--quick", "--balls", "golf", "--max-iter", "5", "--n-basis", "4", "--max-outer", "2", "--no-animation",
             "--out", out, "--resume", "--quiet")
    assert p.returncode == 0 and p.stdout == "", p.stdout
    assert "sweep_balls: warning: 1 of 1 balls did not converge" in p.stderr
    assert (out / "checkpoint.npz").read_bytes() == before  # resumed (same fingerprint), nothing redone


@pytest.mark.parametrize("argv", [["--quiet"], ["--verbose"], []])
def test_the_jobs_logging_is_undone(tmp_path, capsys, monkeypatch, argv):
    """main() installs its handler and one-line warnings for the run and removes the handler after it.

    The run here stops at its input (a motion file that is not one, exit status 2): the same
    ``job_logging`` context ends a finished run (the CLI runs above, in their own processes).
    """
    from jaxpitch.jobs import sweep_balls

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # main() installs a one-line printer
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    rc = sweep_balls.main([*argv, "--initial-motion", str(bad), "--out", str(tmp_path / "out"), "--no-compile-cache"])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("sweep_balls: error: ") and "bad.csv" in err, err
    lg = logging.getLogger("jaxpitch")
    assert [type(h) for h in lg.handlers] == [logging.NullHandler] and lg.propagate and lg.level == logging.NOTSET


def test_robustness_quiet(tmp_path, capsys):
    from jaxpitch.jobs import robustness

    rc = robustness.main(["--runs", "default_initial", "--balls", "golf", "--out", str(tmp_path), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 0 and cap.out == "" and (tmp_path / "robustness.md").is_file()
    rc = robustness.main(["--runs", "default_initial", "--balls", "golf", "--out", str(tmp_path)])
    assert rc == 0 and capsys.readouterr().out.startswith("robustness: 1 runs")


@pytest.mark.parametrize("job, args, needle", [
    ("sweep_balls", ["--progress-every", "-1"], "--progress-every: expected an integer >= 0"),
    ("sweep_balls", ["--progress-every", "two"], "--progress-every: expected an integer >= 0"),
    ("sweep_balls", ["--verbose", "--quiet"], "not allowed with argument"),
    ("robustness", ["--progress-every", "-1"], "--progress-every: expected an integer >= 0"),
    ("import_capture", ["x.csv", "-v", "-q"], "not allowed with argument"),
])
def test_bad_logging_options_are_one_line_errors(tmp_path, capsys, job, args, needle):
    import importlib

    main = importlib.import_module(f"jaxpitch.jobs.{job}").main
    with pytest.raises(SystemExit) as e:
        main([*args, "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert e.value.code == 2 and err.count("\n") == 1 and needle in err and err.startswith(f"{job}: error: "), err
