"""The main job, python -m experiments.sweep_balls, end to end in --quick mode."""

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxpitch import presets, report
from jaxpitch.objective import TERM_NAMES

#: One xdist worker runs this module, so its module-scoped fixtures and compiled programs are built once.
pytestmark = pytest.mark.xdist_group("sweep")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEED_TOL = 1.5  # [m/s] quick-run release speeds within 1.5 m/s of the 35 m/s threshold (issue 5)
PNG = b"\x89PNG\r\n\x1a\n"


#: The CLI's persistent compilation cache for these tests (kept out of ~/.cache).
CACHE = os.environ["JAXPITCH_CACHE_DIR"]  # the suite's compile cache (tests/conftest.py)


def run(*args, cwd=ROOT, timeout=600):
    env = {**os.environ, "JAXPITCH_CACHE_DIR": CACHE}
    return subprocess.run([sys.executable, "-m", "experiments.sweep_balls", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=timeout, env=env)


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    p = run("--quick", "--out", str(out))
    assert p.returncode == 0, p.stderr
    return out, p


def test_compiled_programs_are_cached(quick_run):
    assert os.path.isdir(CACHE) and os.listdir(CACHE)  # the optimiser's program was stored for reruns


def test_quick_run_writes_every_output(quick_run):
    out, p = quick_run
    assert "did not converge" in p.stderr and "warning" in p.stderr  # --quick implies --allow-unconverged
    for name in ("table3.csv", "table3.md", "summary.json", "motions.npz", "report.md", "animation.gif",
                 "hand_acceleration.png", "hand_jerk.png", "figure4_stick_figures.png", "checkpoint.npz"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for ball in presets.BALL_ORDER:
        for kind in ("joint_angles", "velocity", "joint_torque"):
            data = (out / f"{kind}_{ball}.png").read_bytes()
            assert data.startswith(PNG) and len(data) > 5000
        # the model's markers for overlay (jaxpitch.markers); C3D only with write_all(..., c3d=True)
        assert (out / f"markers_{ball}.csv").read_text().startswith("time_s,hip_x_m,hip_y_m,hip_z_m,")
        assert (out / f"markers_{ball}.trc").read_text().startswith("PathFileType\t4\t(X/Y/Z)\t")
        assert not (out / f"markers_{ball}.c3d").exists()
        # OpenSim: the model holding the ball, the coordinates and jaxpitch's joint moments (jaxpitch.export_osim)
        assert (out / "models" / f"arm_{ball}.osim").read_text().startswith("<?xml")
        assert (out / "models" / f"{ball}.mot").read_text().startswith(f"jaxpitch {ball}\nversion=1\n")
        assert "theta11_moment" in (out / "models" / f"{ball}_tau.sto").read_text()
    for name in report.MODEL_FILES:  # the arm alone, for OpenSim, MuJoCo and URDF tools
        assert (out / name).is_file() and (out / name).stat().st_size > 1000, name
    assert (out / "animation.gif").read_bytes().startswith(b"GIF8")
    assert not [f for f in os.listdir(out) if ".tmp" in f]  # atomic writes leave nothing behind
    assert "outer 1/1" in p.stdout  # progress per outer iteration
    # the default --devices all: the balls queued to one device per core (at most one per ball), said where it ran
    from jaxpitch.jobs.cli import cpu_cores

    n = min(cpu_cores(), len(presets.BALL_ORDER))
    where = f"{n} cpu device{'s' if n > 1 else ''}"
    assert f" s on {where}." in (out / "report.md").read_text()
    assert (f"balls queued to {n} devices (cpu)" in p.stdout) == (n > 1), p.stdout


def test_table3_has_eight_rows_and_release_speeds_near_35(quick_run):
    out, _ = quick_run
    with open(out / "table3.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["ball"] for r in rows] == list(presets.BALL_ORDER)
    for col in ("elbow_max_speed", "elbow_max_time", "wrist_max_speed", "wrist_max_time", "hand_max_speed",
                "hand_max_time", "ball_release_speed", "release_time", "hand_minus_release_time", "hand_ball_rate"):
        assert col in rows[0]
    for r in rows:
        assert abs(float(r["ball_release_speed"]) - presets.RELEASE_SPEED_THRESHOLD) <= SPEED_TOL, r["ball"]


def test_summary_and_motions(quick_run):
    out, _ = quick_run
    s = json.loads((out / "summary.json").read_text())
    assert set(s["balls"]) == set(presets.BALL_ORDER)
    for b in s["balls"].values():
        assert b["group"] in ("I", "II", "boundary")
        assert b["iterations"] > 0 and set(b["terms"]) == {"torque", "torque_rate", "release_speed", "joint_range", "joint_torque"}
        # --quick stops on its budget: reported as such, never as converged
        assert b["status"] == "max_iterations" and not b["converged"] and not b["verified"]
        assert b["rel_grad_norm"] > b["rel_grad_tolerance"] and len(b["iterations_per_outer"]) == 1
        assert b["fd_check"]["agrees"]  # the gradient is right even where it is not small
    with np.load(out / "motions.npz") as m:
        assert m["q"].shape == (8, 301, 12) and m["tau"].shape == (8, 301, 12) and m["t"].shape == (301,)
        assert np.all(np.isfinite(m["q"]))


# A custom ball, a subset, an unconverged run (exit status 3) and --resume of an interrupted and of a finished
# run through the CLI: tests/test_faults.py's kill -9 test.


def test_malformed_motion_file_fails_in_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    p = run("--initial-motion", str(bad), "--out", str(tmp_path))
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.csv" in lines[0] and "Traceback" not in p.stderr



def _small_sweep_inputs(max_iter=1500, max_outer=12):
    from jaxpitch import bfgs
    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import OptimizeConfig

    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=6),
                         inner=bfgs.BFGSSettings(max_iter=max_iter, gtol=0.0, gtol_value=1e-6), max_outer=max_outer)
    balls = {n: BALLS[n] for n in ("golf", "basketball")}
    return default_arm(), default_motion(), balls, cfg


@pytest.fixture(scope="module")
def small_sweep():
    """The small sweep to convergence, balls one after another: shared by the batch, resume and report tests."""
    from jaxpitch.sweep import run_sweep

    arm, m, balls, cfg = _small_sweep_inputs()
    return (arm, m, balls, cfg), run_sweep(arm, m, balls, cfg, progress=None, batch=1)


def test_batch_size_does_not_change_the_statuses(small_sweep):
    """Balls one after another (lax.map, the CPU default) and vmapped together, run to convergence.

    Both batchings converge, with the same statuses, to verified stationary
    points. Their motions need not agree: the objective has neighbouring local
    minima and the different rounding of a vmapped program can send a long BFGS
    path into another one (measured on this problem: up to 2.3 rad apart; on
    the default sweep golf and the Japanese baseball, docs/model.md
    "Convergence"). That the optimiser vmaps member by member is
    tests/test_optimize.py's vmapped test.
    """
    from jaxpitch.sweep import run_sweep

    (arm, m, balls, cfg), seq = small_sweep
    vec = run_sweep(arm, m, balls, cfg, progress=None, batch=2)
    assert list(seq["status"]) == list(vec["status"]) == [0, 0]  # both converged, both ways
    assert np.all(seq["grad_norm"] <= cfg.inner.gtol_value) and np.all(vec["grad_norm"] <= cfg.inner.gtol_value)
    assert not np.allclose(seq["q"][0], seq["q"][1])  # the two balls really differ
    with pytest.raises(ValueError, match="batch"):
        run_sweep(arm, m, balls, cfg, progress=None, batch=0)


class _Killed(Exception):
    pass


def test_resume_an_unfinished_sweep_equals_an_uninterrupted_one(tmp_path, small_sweep):
    """A sweep stopped after its first outer iteration (checkpoint written), resumed: bitwise the same result."""
    from jaxpitch.sweep import run_sweep

    (arm, m, balls, cfg), full = small_sweep  # the compiled step is reused

    def kill_after_first(line):
        if line.startswith("outer 1/"):
            raise _Killed(line)

    with pytest.raises(_Killed):
        run_sweep(arm, m, balls, cfg, out_dir=tmp_path, progress=kill_after_first)
    lines = []
    again = run_sweep(arm, m, balls, cfg, out_dir=tmp_path, resume=True, progress=lines.append)
    assert "1 outer iteration(s) done" in lines[0] and lines[1].startswith("outer 2/")
    for k in ("q", "status", "iterations", "evaluations", "change", "grad_norms", "history", "weights"):
        np.testing.assert_array_equal(again[k], full[k], err_msg=k)
    # a corrupt checkpoint is named and set aside, not a raw zipfile error; the run starts afresh
    (tmp_path / "checkpoint.npz").write_bytes(b"PK\x03\x04 truncated")
    def stop_at_once(line):  # the checkpoint is dealt with before any work: stop there
        lines.append(line)
        raise _Killed(line)

    lines = []
    with pytest.raises(_Killed):
        run_sweep(arm, m, balls, cfg, out_dir=tmp_path, resume=True, progress=stop_at_once)
    assert "cannot be read" in lines[0] and "checkpoint.corrupt.npz" in lines[0] and "afresh" in lines[0]
    assert (tmp_path / "checkpoint.corrupt.npz").read_bytes().endswith(b"truncated")
    assert not (tmp_path / "checkpoint.npz").exists()
    with pytest.raises(_Killed):  # a checkpoint again, to be kept below
        run_sweep(arm, m, balls, cfg, out_dir=tmp_path, progress=kill_after_first)
    # a checkpoint of other inputs (here the balls in another order) is kept under its fingerprint
    other = dict(reversed(list(balls.items())))
    before = (tmp_path / "checkpoint.npz").read_bytes()
    lines = []
    with pytest.raises(_Killed):
        run_sweep(arm, m, other, cfg, out_dir=tmp_path, resume=True, progress=stop_at_once)
    assert "is for other inputs" in lines[0]
    kept = [f for f in os.listdir(tmp_path) if f.startswith("checkpoint.") and f not in
            ("checkpoint.npz", "checkpoint.corrupt.npz")]
    assert len(kept) == 1 and (tmp_path / kept[0]).read_bytes() == before
    # another arm is other inputs too: the first arm's optimum is never returned for it
    from jaxpitch.model import default_arm

    with pytest.raises(_Killed):
        run_sweep(arm, m, balls, cfg, out_dir=tmp_path, progress=kill_after_first)
    lines = []
    with pytest.raises(_Killed):
        run_sweep(default_arm(stature=1.60), m, balls, cfg, out_dir=tmp_path, resume=True, progress=stop_at_once)
    assert "is for other inputs" in lines[0]


@pytest.mark.verification
def test_the_outputs_are_a_library_call(tmp_path, small_sweep):
    """jaxpitch.report.analyse + write_all give a Python user the CLI's outputs (no CLI involved)."""
    (arm, m, balls, cfg), res = small_sweep
    lines = []
    # sensitivity=False: their program is the analysis' largest compile (~20 s); tests/test_sensitivity.py
    # checks them, the fresh-clone main job writes them (docs/outputs.md), here they are "skipped"
    rep = report.analyse(arm, m, balls, res, cfg, source="test", settings={"n_basis": 6}, progress=lines.append,
                         sensitivity=False)
    assert lines[0].startswith("checking stationarity") and any("finite differences agree" in ln for ln in lines)
    assert rep.names == ["golf", "basketball"] and rep.unconverged == []
    files = report.write_all(rep, tmp_path, animation=False)
    names = sorted(os.path.relpath(f, tmp_path) for f in files)
    assert names == sorted(["table3.csv", "table3.md", "motions.npz", "summary.json", "report.md", "manifest.json",
                            "hand_acceleration.png", "hand_jerk.png", "figure4_stick_figures.png", *report.MODEL_FILES]
                           + [p.format(n) for p in report.PER_BALL_OUTPUTS + report.PER_BALL_MODEL_FILES
                              for n in ("golf", "basketball")])
    for n in ("golf", "basketball"):  # the marker files are per-ball outputs; no C3D unless asked for
        assert f"markers_{n}.csv" in names and f"markers_{n}.trc" in names and f"markers_{n}.c3d" not in names
    on_disk = sorted(os.path.relpath(os.path.join(d, f), tmp_path) for d, _, fs in os.walk(tmp_path) for f in fs)
    assert on_disk == names  # nothing else, no temporaries
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["all_converged"] and s["balls"]["golf"]["fd_check"]["agrees"]
    assert s["balls"]["golf"]["status"] == "converged" and set(s["balls"]["golf"]["terms"]) == set(TERM_NAMES)
    assert s["balls"]["golf"]["sensitivity"]["status"] == "skipped"  # asked for none
    md = (tmp_path / "report.md").read_text()
    for section in ("## Table 3", "## Grouping", "## Solver", "## Pitch events", "## Plausibility", "## Figures"):
        assert section in md
    with open(tmp_path / "table3.csv") as f:
        assert [r["ball"] for r in csv.DictReader(f)] == ["golf", "basketball"]
