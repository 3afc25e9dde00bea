"""The main job, python -m experiments.sweep_balls, end to end in --quick mode."""

import csv
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from jaxpitch import presets

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SPEED_TOL = 1.5  # [m/s] quick-run release speeds within 1.5 m/s of the 35 m/s threshold (issue 5)
PNG = b"\x89PNG\r\n\x1a\n"
BATCH_RTOL = 1e-7  # same iterates whether the balls are vmapped or not (rounding only)


#: The CLI's persistent compilation cache for these tests (kept out of ~/.cache).
CACHE = os.path.join(ROOT, ".pytest_cache", "jaxpitch-xla")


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
    for name in ("table3.csv", "table3.md", "summary.json", "motions.npz", "report.md", "animation.gif",
                 "hand_acceleration.png", "hand_jerk.png", "figure4_stick_figures.png", "checkpoint.npz"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    for ball in presets.BALL_ORDER:
        for kind in ("joint_angles", "velocity", "joint_torque"):
            data = (out / f"{kind}_{ball}.png").read_bytes()
            assert data.startswith(PNG) and len(data) > 5000
    assert (out / "animation.gif").read_bytes().startswith(b"GIF8")
    assert not [f for f in os.listdir(out) if ".tmp" in f]  # atomic writes leave nothing behind
    assert "outer 1/1" in p.stdout  # progress per outer iteration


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
    with np.load(out / "motions.npz") as m:
        assert m["q"].shape == (8, 301, 12) and m["tau"].shape == (8, 301, 12) and m["t"].shape == (301,)
        assert np.all(np.isfinite(m["q"]))


def test_resume_continues_from_the_checkpoint(quick_run):
    out, _ = quick_run
    before = (out / "checkpoint.npz").read_bytes()
    p = run("--quick", "--resume", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "resuming from" in p.stdout and "1 outer iteration(s) done" in p.stdout
    assert "outer 1/1" not in p.stdout  # nothing left to optimise: the finished iteration is kept
    assert (out / "checkpoint.npz").read_bytes() == before
    assert (out / "table3.csv").is_file()


def test_custom_ball_and_subset(tmp_path):
    p = run("--balls", "golf", "--ball", "medicine:1.0:0.10", "--max-iter", "3", "--n-basis", "6",
            "--max-outer", "1", "--no-animation", "--out", str(tmp_path))
    assert p.returncode == 0, p.stderr
    with open(tmp_path / "table3.csv") as f:
        assert [r["ball"] for r in csv.DictReader(f)] == ["golf", "medicine"]


@pytest.mark.parametrize("args, needle", [
    (["--balls", "cricket"], "unknown ball"),
    (["--ball", "heavy:-1:0.1"], "mass"),
    (["--ball", "oops"], "NAME:MASS_KG:RADIUS_M"),
    (["--initial-motion", "/nonexistent/pitch.csv"], "not found"),
    (["--max-iter", "0"], "--max-iter"),
    (["--batch", "0"], "--batch"),
])
def test_bad_arguments_fail_in_one_line(args, needle, tmp_path):
    p = run(*args, "--out", str(tmp_path))
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in p.stderr
def test_malformed_motion_file_fails_in_one_line(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("a,b\n1,2\n")
    p = run("--initial-motion", str(bad), "--out", str(tmp_path))
    assert p.returncode != 0
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.csv" in lines[0] and "Traceback" not in p.stderr



def test_batch_size_does_not_change_the_result():
    """Balls one after another (lax.map, the CPU default) and vmapped together give the same sweep.

    This is also the test that the optimiser (outer_step: weights, BFGS, line
    search) vmaps over balls member by member, on the path the sweep runs.
    """
    from jaxpitch import bfgs
    from jaxpitch.balls import BALLS
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import OptimizeConfig
    from jaxpitch.sweep import run_sweep

    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=6),
                         inner=bfgs.BFGSSettings(max_iter=4, gtol=0.0, gtol_rel=1e-5), max_outer=1)
    balls = {n: BALLS[n] for n in ("golf", "basketball")}
    arm, m = default_arm(), default_motion()
    seq = run_sweep(arm, m, balls, cfg, progress=None, batch=1)
    vec = run_sweep(arm, m, balls, cfg, progress=None, batch=2)
    np.testing.assert_allclose(seq["q"], vec["q"], rtol=BATCH_RTOL, atol=BATCH_RTOL)
    np.testing.assert_array_equal(seq["iterations"], vec["iterations"])
    assert not np.allclose(seq["q"][0], seq["q"][1])  # the two balls really differ
    with pytest.raises(ValueError, match="batch"):
        run_sweep(arm, m, balls, cfg, progress=None, batch=0)
