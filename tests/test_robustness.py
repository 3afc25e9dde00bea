"""Tests of experiments/robustness.py: a tiny grid writes well-formed tables; bad arguments fail cleanly."""

import csv
import os

import pytest

from jaxpitch.jobs import robustness
from jaxpitch import presets

#: One xdist worker runs this module, so its module-scoped fixtures and compiled programs are built once.
pytestmark = pytest.mark.xdist_group("robustness")

TINY = ["--runs", "default_initial,short_budget", "--balls", "golf,basketball",
        "--max-iter", "3", "--max-outer", "1", "--n-basis", "6"]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robustness")
    rc = robustness.main(TINY + ["--out", str(out)])
    return rc, out


def test_tiny_grid_writes_well_formed_tables(tiny_run):
    rc, out = tiny_run
    assert rc == 0
    with open(out / "robustness.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    points = list(presets.HAND_END_POINTS)
    assert len(rows) == 2 * len(points) * 2  # runs x hand-end points x balls
    assert {(r["run"], r["hand_end"], r["ball"]) for r in rows} == {
        (run, p, b) for run in ("default_initial", "short_budget") for p in points for b in ("golf", "basketball")}
    for r in rows:
        assert r["label"] in ("I", "II", "boundary") and r["rate_rule_label"] in ("I", "II", "boundary")
        assert r["agree"] == str(r["label"] == r["paper"])
        assert float(r["margin_window_min_mps"]) <= float(r["release_margin_mps"]) <= float(r["margin_window_max_mps"])
    assert {r["status"] for r in rows if r["run"] == "default_initial"} == {"not optimised"}
    md = (out / "robustness.md").read_text()
    for p in points:
        assert f"## Hand end at the {p.replace('_', ' ')}" in md
    assert md.count("| **balls agreeing** |") == len(points)
    assert "| golf | I |" in md and "| basketball | II |" in md


def test_initial_labels_do_not_depend_on_the_ball_position_only(tiny_run):
    """The hand-end point moves the hand speed, never the ball speed: margins differ, ball speeds agree."""
    _, out = tiny_run
    with open(out / "robustness.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["run"] == "default_initial" and r["ball"] == "golf"]
    margins = {r["hand_end"]: float(r["release_margin_mps"]) for r in rows}
    # the fingertip moves faster than the metacarpal heads, which move faster than the palm centre
    assert margins["fingertip"] < margins["metacarpal_heads"] < margins["palm_centre"]


def test_rerun_reuses_finished_runs(tiny_run, capsys):
    rc, out = tiny_run
    mtime = os.path.getmtime(out / "runs" / "short_budget" / "checkpoint.npz")
    assert robustness.main(TINY + ["--out", str(out)]) == 0
    assert os.path.getmtime(out / "runs" / "short_budget" / "checkpoint.npz") == mtime  # nothing redone


@pytest.mark.parametrize("argv, message", [
    (["--runs", "nope"], "--runs: unknown nope"),
    (["--runs", ""], "--runs: expected at least one name"),
    (["--balls", "golf,moon"], "--balls: unknown moon"),
    (["--max-iter", "0"], "--max-iter: expected a positive integer"),
    (["--processes", "2", "--process-id", "0"], "--processes 2: needs --coordinator HOST:PORT"),  # the jobs' --devices
    # the only runs asked for need a capture that is not there: nothing valid to do is an error, not empty tables
    (["--runs", "capture_1031_2", "--capture", "/nonexistent/x.csv"], "--capture /nonexistent/x.csv: file not found"),
])
def test_bad_arguments_one_line_error(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.delenv("JAX_COORDINATOR_ADDRESS", raising=False)  # --processes would take it as --coordinator
    rc = robustness.main(argv + ["--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err and err.count("\n") == 1


def test_the_default_capture_is_the_shared_obp_file(obp_dir):
    """The default --capture points at ../shared beside the checkout (it pointed inside it once the job
    moved to jaxpitch/jobs/, and every capture run was then skipped as 'file not found')."""
    assert os.path.samefile(robustness.CAPTURE_FILE, obp_dir / "landmarks_1031.csv")
