"""Fault cases of the entry points (issue 13): named errors and warnings, nothing silent, nothing lost.

Table-driven: every bad input goes through the real CLI (a subprocess) and must end in ONE
stderr line naming the argument, exit status 2, no traceback; warnings are one line each.
The cases fail before any compilation, so the table costs seconds.
"""

import os
import pathlib
import subprocess
import sys
import warnings

import jax
import pytest
from job_env import quick_compile_env

ROOT = pathlib.Path(__file__).resolve().parents[1]


def cli(module, *args, env=None):
    return subprocess.run([sys.executable, "-m", module, *map(str, args)], capture_output=True, text=True,
                          cwd=ROOT, timeout=300, env=env)


#: Bad arguments of the main job and the words its one error line must contain.
SWEEP_BAD_ARGUMENTS = [
    (["--ball", "../../escaped:0.2:0.05"], "the name becomes a file name"),
    (["--ball", "a/b:0.2:0.05"], "the name becomes a file name"),
    (["--ball", "heavy:-1:0.1"], "mass"),
    (["--ball", "oops"], "NAME:MASS_KG:RADIUS_M"),
    (["--initial-motion", "/nonexistent/pitch.csv"], "not found"),
    (["--max-iter", "0"], "--max-iter"),
    (["--ball", "baseball:1.0:0.10"], "'baseball' is a Table 2 ball"),
    (["--ball", "x:0.2:0.05", "--ball", "x:0.3:0.05"], "given twice"),
    (["--ball", "x:abc:0.05"], "mass and radius must be numbers"),
    (["--ball", "x:0.2:-1"], "radius"),
    (["--balls", ""], "no balls"),
    (["--balls", "golf,,cricket"], "unknown ball(s) cricket"),
    (["--pitch", "1031_2"], "--pitch: only applies to a capture"),
    (["--handedness", "left"], "--handedness: only applies to a capture"),
    (["--n-basis", "-3"], "--n-basis"),
    (["--max-outer", "x"], "--max-outer"),
    (["--batch", "0"], "--batch"),
    (["--unknown-flag"], "unrecognized arguments"),
    (["--format", "png,tiff"], "--format 'png,tiff'"),
    (["--animation", "avi"], "--animation: invalid choice"),
    (["--no-animation", "--animation", "mp4"], "give one of them"),
]


@pytest.mark.parametrize("args, needle", SWEEP_BAD_ARGUMENTS)
def test_sweep_bad_arguments(tmp_path, capsys, monkeypatch, args, needle):
    """In-process through sweep_balls.main (the CLI's code path; two cases also as real processes below)."""
    from jaxpitch.jobs import sweep_balls

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # main() installs a one-line printer
    try:
        rc = sweep_balls.main([*args, "--out", str(tmp_path / "out"), "--no-compile-cache"])
    except SystemExit as e:  # argparse errors
        rc = e.code
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2, err
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, err


def test_sweep_c3d_without_ezc3d_fails_before_optimising(tmp_path, capsys, monkeypatch):
    """--c3d with ezc3d missing: one error line naming --c3d and the install, before any work (nothing written)."""
    from jaxpitch.jobs import sweep_balls

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)
    monkeypatch.setitem(sys.modules, "ezc3d", None)  # import ezc3d now raises ImportError
    rc = sweep_balls.main(["--c3d", "--balls", "golf", "--out", str(tmp_path / "out"), "--no-compile-cache"])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1, err
    assert "--c3d" in lines[0] and "pip install ezc3d" in lines[0] and "Traceback" not in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("args, needle", [SWEEP_BAD_ARGUMENTS[0], SWEEP_BAD_ARGUMENTS[-1]])  # a check, argparse
def test_sweep_bad_arguments_real_process(tmp_path, args, needle):
    p = cli("experiments.sweep_balls", *args, "--out", tmp_path / "out", "--no-compile-cache")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr, p.stderr


def test_unusable_compile_cache_falls_back_with_one_warning(tmp_path):
    """An unwritable cache folder is optional: one warning line naming it, then the run goes on
    (here into the next error, an unknown ball, which shows that the cache did not stop it)."""
    blocked = tmp_path / "file_not_folder"
    blocked.write_text("x")
    p = cli("experiments.sweep_balls", "--compile-cache", blocked / "cache", "--balls", "cricket",
            "--out", tmp_path / "out")
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 2, p.stderr
    assert lines[0].startswith("sweep_balls: warning: --compile-cache") and "continuing without" in lines[0]
    assert "unknown ball(s) cricket" in lines[1]


def test_zero_byte_cache_entries_are_removed(tmp_path):
    from jaxpitch.jobs import sweep_balls

    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "empty-entry").write_bytes(b"")
    (cache / "good-entry").write_bytes(b"data")
    before = jax.config.jax_compilation_cache_dir
    try:
        assert sweep_balls.setup_compile_cache(str(cache))
        assert jax.config.jax_compilation_cache_dir == str(cache)
    finally:  # this worker goes on with the suite's cache (tests/conftest.py)
        jax.config.update("jax_compilation_cache_dir", before)
    assert sorted(os.listdir(cache)) == ["good-entry"]


@pytest.mark.parametrize("spec, key", [("heavy:1000:0.1", "mass"), ("big:0.5:5", "radius"), ("dense:1.0:0.02", "density")])
def test_custom_ball_outside_the_envelope_warns(spec, key):
    from jaxpitch.jobs import sweep_balls

    args = sweep_balls.parse_args(["--ball", spec])
    with pytest.warns(UserWarning, match=rf"--ball {spec.split(':')[0]}: {key} .* outside the plausible"):
        balls = sweep_balls.build_balls(args)
    assert list(balls) == [spec.split(":")[0]]


def test_custom_ball_inside_the_envelope_is_quiet():
    from jaxpitch.jobs import sweep_balls

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sweep_balls.build_balls(sweep_balls.parse_args(["--ball", "medicine:1.0:0.10"]))


def test_stale_temporaries_are_removed(tmp_path):
    """A kill -9 during an atomic write leaves '.<name>.<hex>.tmp<ext>'; the next run removes exactly those."""
    from jaxpitch.files import atomic_write_text, remove_stale_temporaries

    atomic_write_text(tmp_path / "report.md", "ok")
    (tmp_path / ".hand_jerk.0123abcd.tmp.png").write_bytes(b"half a png")
    (tmp_path / ".summary.deadbeef.tmp.json").write_text("{")
    (tmp_path / ".keep.me").write_text("not ours")
    assert remove_stale_temporaries(tmp_path) == [".hand_jerk.0123abcd.tmp.png", ".summary.deadbeef.tmp.json"]
    assert sorted(os.listdir(tmp_path)) == [".keep.me", "report.md"]


def test_outputs_of_balls_no_longer_in_the_run_are_removed(tmp_path):
    from jaxpitch import report

    per_ball = report.PER_BALL_OUTPUTS + report.PER_BALL_MODEL_FILES
    (tmp_path / "models").mkdir()
    for n in ("golf", "tennis", "basketball"):
        for pattern in per_ball:
            (tmp_path / pattern.format(n)).write_bytes(b"png")
    for name in ("hand_acceleration.png",) + report.MODEL_FILES:
        (tmp_path / name).write_bytes(b"png")
    gone = report.remove_stale_outputs(str(tmp_path), ["golf"])
    assert gone == sorted(os.path.normpath(p.format(n)) for p in per_ball for n in ("tennis", "basketball"))
    left = sorted(os.path.relpath(os.path.join(d, f), tmp_path) for d, _, fs in os.walk(tmp_path) for f in fs)
    assert left == sorted(["hand_acceleration.png", *report.MODEL_FILES, *(p.format("golf") for p in per_ball)])


# --------------------------------------------------------------------------------------------
# The library (item 4): every bad construction or call raises an error naming the field or
# argument (and the unit where there is one), never a raw broadcasting/Index/Attribute error.
# --------------------------------------------------------------------------------------------
def _library_cases():
    import dataclasses

    import numpy as np

    import jaxpitch as jp

    arm, b = jp.default_arm(), jp.BALLS["baseball"]
    m = jp.default_motion()
    z = np.zeros(12)
    t10 = np.arange(10) * 0.01
    return [
        ("Ball(mass=-1) by replace", lambda: dataclasses.replace(b, mass=-1.0), ValueError, "Ball.mass: expected a positive mass [kg]"),
        ("Ball radius zero", lambda: dataclasses.replace(b, radius=0.0), ValueError, "Ball.radius: expected a positive"),
        ("Ball NaN mass", lambda: dataclasses.replace(b, mass=float("nan")), ValueError, "Ball.mass: expected a finite mass [kg]"),
        ("Ball wrong shape", lambda: dataclasses.replace(b, inertia=np.eye(2)), ValueError, "Ball.inertia: expected inertia matrix [kg m^2] of shape (3, 3)"),
        ("Ball unknown shape", lambda: dataclasses.replace(b, shape="cube"), ValueError, "Ball.shape: expected one of"),
        ("Ball string mass", lambda: dataclasses.replace(b, mass="heavy"), TypeError, "Ball.mass: expected a number"),
        ("make_ball negative", lambda: jp.make_ball("x", -1.0, 0.05), ValueError, "mass"),
        ("ArmModel negative mass", lambda: dataclasses.replace(arm, masses=np.array([2.0, -1.0, 0.5])), ValueError, "ArmModel.masses: expected a positive segment mass [kg]"),
        ("ArmModel NaN length", lambda: dataclasses.replace(arm, dh=np.full((7, 4), np.nan)), ValueError, "ArmModel.dh: expected a finite"),
        ("ArmModel handedness", lambda: dataclasses.replace(arm, handedness="both"), ValueError, "ArmModel.handedness"),
        ("default_arm(np.float32) works, -1 does not", lambda: jp.default_arm(np.float32(-1.8)), ValueError, "stature: expected a positive finite height in m"),
        ("Motion NaN", lambda: jp.Motion(t=t10, q=np.full((10, 12), np.nan)), ValueError, "Motion.q: expected finite joint coordinates [m, rad]"),
        ("Motion wrong q", lambda: jp.Motion(t=t10, q=np.zeros((10, 11))), ValueError, "Motion.q: expected joint coordinates [m, rad] of shape (N, 12)"),
        ("Motion non-uniform t", lambda: jp.Motion(t=t10 ** 2, q=np.zeros((10, 12))), ValueError, "Motion.t: expected a uniform grid"),
        ("Motion too short", lambda: jp.Motion(t=t10[:3], q=np.zeros((3, 12))), ValueError, "Motion.t: expected a 1-D time grid [s] of at least 5"),
        ("inverse_dynamics scalar", lambda: jp.inverse_dynamics(arm, 1.0, 1.0, 1.0), ValueError, "q: expected joint values [m, rad] of shape (12,)"),
        ("inverse_dynamics shapes differ", lambda: jp.inverse_dynamics(arm, z, z[None], z), ValueError, "q, qd, qdd: expected equal shapes"),
        ("inverse_dynamics bad ball name", lambda: jp.inverse_dynamics(arm, z, z, z, "footbal"), ValueError, "ball: expected a Ball or one of the Table 2 names"),
        ("inverse_dynamics ball type", lambda: jp.inverse_dynamics(arm, z, z, z, 0.145), TypeError, "ball: expected a Ball, a Table 2 ball name or None"),
        ("inverse_dynamics ball batch", lambda: jp.inverse_dynamics(arm, z, z, z, jp.stack_balls(jp.BALLS)), ValueError, "ball: expected one Ball, got a batch"),
        ("inverse_dynamics arm", lambda: jp.inverse_dynamics("arm", z, z, z), TypeError, "arm: expected an ArmModel"),
        ("forward_kinematics wrong axis", lambda: jp.forward_kinematics(arm, np.zeros((4, 13))), ValueError, "q: expected joint values [m, rad] of shape (12,)"),
        ("optimize motion type", lambda: jp.optimize(arm, np.zeros((301, 12)), b), TypeError, "motion: expected a Motion"),
        ("optimize ball batch", lambda: jp.optimize(arm, m, jp.stack_balls(jp.BALLS)), ValueError, "ball: expected one Ball, got a batch"),
        ("optimize unknown ball", lambda: jp.optimize(arm, m, "cricket"), ValueError, "ball: expected a Ball or one of the Table 2 names"),
        ("optimize config", lambda: jp.optimize(arm, m, b, config={"max_outer": 1}), TypeError, "config: expected an OptimizeConfig"),
    ]


@pytest.mark.parametrize("case", range(len(_library_cases())), ids=[c[0] for c in _library_cases()])
def test_library_bad_inputs_raise_named_errors(case):
    _, call, kind, needle = _library_cases()[case]
    with pytest.raises(kind) as e:
        call()
    assert needle in str(e.value), str(e.value)


def test_float64_off_is_explained_not_an_assertion():
    """Without float64, the model's constructors say how to enable it (a fresh process: the config is global)."""
    code = ("import jaxpitch as jp\n"
            "for f in (jp.default_arm, jp.default_motion, lambda: jp.optimize(None, None, None)):\n"
            "    try:\n        f()\n    except Exception as e:\n        print(type(e).__name__, '|', e)\n")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120,
                       env={**os.environ, "JAX_ENABLE_X64": "0"})
    lines = p.stdout.strip().splitlines()
    assert len(lines) == 3, p.stdout + p.stderr
    for line, where in zip(lines, ("default_arm", "default_motion", "optimize")):
        assert line.startswith(f"Float64Error | {where}: jaxpitch needs float64"), line
        assert "jax.config.update('jax_enable_x64', True)" in line and "JAX_ENABLE_X64=1" in line


def test_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, capsys):
    """ENOSPC while writing: the error names the output, the earlier file is intact, no temporary is left."""
    import errno

    from jaxpitch.jobs.cli import EXIT_BAD_INPUT, run_guarded
    from jaxpitch.files import atomic_write_text, atomic_write_with

    target = tmp_path / "table3.csv"
    atomic_write_text(target, "old,complete\n")

    def full_disk(tmp):
        with open(tmp, "w") as fh:
            fh.write("half")
        raise OSError(errno.ENOSPC, "No space left on device")

    with pytest.raises(OSError) as e:
        atomic_write_with(target, full_disk)
    assert e.value.errno == errno.ENOSPC and str(target) in str(e.value) and "was not written" in str(e.value)
    assert target.read_text() == "old,complete\n" and os.listdir(tmp_path) == ["table3.csv"]
    # through a command's guard: one line naming the file, exit status 2
    rc = run_guarded("sweep_balls", lambda a: atomic_write_with(target, full_disk), None)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == EXIT_BAD_INPUT and len(err) == 1 and str(target) in err[0] and "No space left" in err[0]


# --------------------------------------------------------------------------------------------
# kill -9 of the real main job, then --resume: outputs bitwise equal to an uninterrupted run.
# --------------------------------------------------------------------------------------------
#: Small settings that still run 3 outer iterations (none converges in 100 BFGS iterations), with
#: one Table 2 ball and a custom one; an outer iteration takes ~0.7 s here (XLA's quick compilation,
#: tests/job_env.py: every run of the test alike), so a SIGKILL sent on reading the progress line
#: lands inside the next one.
KILL_ARGS = ["--balls", "golf", "--ball", "medicine:1.0:0.10", "--n-basis", "4", "--max-iter", "100",
             "--max-outer", "3", "--no-animation"]
CACHE = os.environ["JAXPITCH_CACHE_DIR"]  # the suite's compile cache (tests/conftest.py)


def _sweep(out, *extra, kill_on=None):
    """Run the main job; with ``kill_on``, SIGKILL it when a stdout line starts so (indent ignored). Returns (rc, stdout, stderr)."""
    import signal

    env = quick_compile_env(JAXPITCH_CACHE_DIR=str(CACHE), PYTHONUNBUFFERED="1")  # tests/job_env.py
    p = subprocess.Popen([sys.executable, "-m", "experiments.sweep_balls", *KILL_ARGS, *extra, "--out", str(out)],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    lines = []
    for line in p.stdout:
        lines.append(line)
        if kill_on and line.strip().startswith(kill_on):
            p.send_signal(signal.SIGKILL)
            break
    out_rest, err = p.communicate(timeout=300)
    return p.wait(), "".join(lines) + out_rest, err


def _outputs(folder):
    """What must be bitwise equal: the data files (timings taken out) and the list of files."""
    import json

    import numpy as np

    with np.load(folder / "motions.npz") as f:
        arrays = {k: (f[k].dtype.str, f[k].shape, f[k].tobytes()) for k in f.files}
    summary = json.loads((folder / "summary.json").read_text())
    summary.pop("optimisation_seconds")
    report = [ln for ln in (folder / "report.md").read_text().splitlines() if "Optimisation" not in ln]
    return dict(arrays=arrays, summary=summary, report=report, table3=(folder / "table3.csv").read_bytes(),
                files=sorted(p.name for p in folder.iterdir() if not p.name.startswith("checkpoint")))


#: On the worker of tests/test_logging.py's and tests/test_signals.py's CLI runs (its group): they run the main
#: job with XLA's quick compilation, and these settings are tests/test_signals.py's, so whichever comes first
#: fills the compile cache with the optimiser, the finite-difference check and the analysis for the others
#: (the same programs, compiled at once by two workers, were compiled twice).
@pytest.mark.xdist_group("main_job_runs")
def test_kill_9_at_a_checkpoint_then_resume_equals_an_uninterrupted_run(tmp_path):
    import csv
    import json

    ref, run = tmp_path / "uninterrupted", tmp_path / "killed"
    rc, out, err = _sweep(ref)
    # the uninterrupted run: 100 BFGS iterations reach no optimum; outputs written, the exit status says so
    assert rc == 3, err
    errors = [ln for ln in err.strip().splitlines() if ln.startswith("sweep_balls: error")]
    assert len(errors) == 1 and "did not converge" in errors[0] and "golf (max_iterations)" in errors[0], err
    with open(ref / "table3.csv") as f:
        assert [r["ball"] for r in csv.DictReader(f)] == ["golf", "medicine"]
    s = json.loads((ref / "summary.json").read_text())
    assert not s["all_converged"] and [b["outer_iterations"] for b in s["balls"].values()] == [3, 3]
    assert "Not converged: golf, medicine" in (ref / "report.md").read_text()

    # kill -9 right after the first checkpoint: nothing but the checkpoint (and no temporary) is left
    rc, out, _ = _sweep(run, kill_on="outer 1/3")
    assert rc == -9 and "outer 2/3" not in out
    assert sorted(p.name for p in run.iterdir()) == [".jaxpitch.lock", "checkpoint.npz"]  # and the folder's lock
    # resume, killed again while it writes the figures
    rc, out, _ = _sweep(run, "--resume", kill_on="analysing and plotting")
    assert rc == -9 and "resuming from" in out and "1 outer iteration(s) done" in out and "outer 2/3" in out
    (run / ".hand_jerk.0123abcd.tmp.png").write_bytes(b"half a png")  # as a kill inside a write leaves one
    # resume once more: the finished checkpoint is reused (left as it is), the outputs are written, nothing
    # stale is left
    finished = (run / "checkpoint.npz").read_bytes()
    rc, out, err = _sweep(run, "--resume")
    assert rc == 3 and "resuming from" in out and "3 outer iteration(s) done" in out and "outer 3/3" not in out, err
    assert (run / "checkpoint.npz").read_bytes() == finished
    assert not [p for p in run.iterdir() if ".tmp" in p.name]
    a, b = _outputs(ref), _outputs(run)
    for key in a:
        assert a[key] == b[key], key


# --------------------------------------------------------------------------------------------
# One run per output folder: a lock, and a manifest that bounds what a later run may remove.
# --------------------------------------------------------------------------------------------
def test_the_output_lock_refuses_a_second_holder_and_is_released(tmp_path):
    from jaxpitch.files import LOCK_NAME, OutputInUse, output_lock

    with output_lock(tmp_path / "out", "first job"):
        with pytest.raises(OutputInUse, match=r"--out .*out: in use by another run \(pid \d+, first job, started "):
            with output_lock(tmp_path / "out", "second job"):
                pass
    with output_lock(tmp_path / "out", "third job"):  # released on exit: a later run takes it
        assert "third job" in (tmp_path / "out" / LOCK_NAME).read_text()


_HOLD = """
import sys, time
from jaxpitch.files import output_lock
with output_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    time.sleep(60)
"""


#: Each job that writes a folder, with arguments that reach its lock before any optimisation.
LOCKING_JOBS = [
    ("experiments.sweep_balls", ["--quick", "--balls", "golf", "--no-compile-cache"]),
    ("experiments.robustness", ["--runs", "default", "--balls", "golf", "--devices", "1"]),
    ("experiments.ball_map", ["--quick", "--initial-motions", "default", "--no-compile-cache", "--devices", "1"]),
    ("experiments.import_capture", ["LANDMARKS"]),
]


def test_a_second_job_on_the_same_out_is_refused_in_one_line(tmp_path, obp_dir):
    """A running job holds --out: every job on the same folder exits 2 at once, naming it, writing nothing."""
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        assert holder.stdout.readline().strip() == "held"
        for module, args in LOCKING_JOBS:
            args = [str(obp_dir / "landmarks_1031.csv") if a == "LANDMARKS" else a for a in args]
            p = cli(module, *args, "--out", out)
            lines = p.stderr.strip().splitlines()
            assert p.returncode == 2 and len(lines) == 1, (module, p.stderr)
            assert "in use by another run" in lines[0] and str(out) in lines[0] and "holder" in lines[0], module
            assert sorted(os.listdir(out)) == [".jaxpitch.lock"], module  # nothing written, nothing removed
    finally:
        holder.kill()
        holder.wait()
    # the holder killed (-9): the kernel released its lock, no stale lock file blocks the next run
    from jaxpitch.files import output_lock

    with output_lock(out, "after the kill"):
        pass


def test_the_cleanup_removes_only_what_an_earlier_run_listed(tmp_path):
    from jaxpitch import report
    from jaxpitch.files import MANIFEST_NAME, read_manifest, write_manifest

    per_ball = report.PER_BALL_OUTPUTS
    for n in ("golf", "tennis", "basketball"):
        for pattern in per_ball:
            (tmp_path / pattern.format(n)).write_bytes(b"png")
    listed = [tmp_path / p.format(n) for p in per_ball for n in ("golf", "tennis")]  # basketball: another job's
    write_manifest(tmp_path, listed, "sweep_balls")
    assert read_manifest(tmp_path) == {p.format(n) for p in per_ball for n in ("golf", "tennis")}
    gone = report.remove_stale_outputs(str(tmp_path), ["golf"], listed=read_manifest(tmp_path))
    assert gone == sorted(p.format("tennis") for p in per_ball)
    assert all((tmp_path / p.format("basketball")).exists() for p in per_ball)  # never listed: never removed
    # a manifest that cannot be read lists nothing, so nothing is removed on its account
    for text in ("{", "[1, 2]", '{"files": ["../../etc/passwd", "/abs", 3]}'):
        (tmp_path / MANIFEST_NAME).write_text(text)
        assert read_manifest(tmp_path) == set()
    assert report.remove_stale_outputs(str(tmp_path), ["golf"], listed=read_manifest(tmp_path)) == []
