"""Tests of experiments/ablation.py: a tiny grid writes well-formed tables, resumes by run, fails cleanly.

The tiny grid is two runs of the same settings (the default and a twin of it), so the optimiser, the
kinematics and the analysis compile once; the finite-difference check and the torques of
report.analyse (the two largest compiles of the analysis, ~40 s on 2 cores) are replaced by
stand-ins of the same structure, as in tests/test_outputs_doc.py: what is tested is the runner
(grid, resume, tables), not those numbers (tests/test_optimize.py, tests/test_sweep.py).
"""

import contextlib
import csv
import io
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxpitch import analysis, presets, report
from jaxpitch.jobs import ablation

#: One xdist worker runs this module, so its module-scoped fixtures and compiled programs are built once.
pytestmark = pytest.mark.xdist_group("ablation")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BALLS = ["golf", "basketball"]
TINY = ["--balls", ",".join(BALLS), "--max-iter", "3", "--max-outer", "1", "--n-basis", "6"]
TWIN = ablation.Ablation(change="none: the default again (a second row for the runner's tests)", source="tests")


def _fd_stand_in(shapes={}):  # noqa: B006 - the shapes of the real check, traced once per module
    real = report.check_stationary_jit

    def check(arm, motion, ball, weights, settings):
        if settings not in shapes:
            shapes[settings] = jax.eval_shape(real, arm, motion, ball, weights, settings)
        return jax.tree.map(lambda s: np.ones(s.shape, s.dtype), shapes[settings])  # agrees, below tolerance
    return check


def _run(argv):
    """(exit status, stdout) of the job in this process."""
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = ablation.main(argv)
    return rc, buf.getvalue()


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny grid run as ``--runs default`` (interrupted after its first row), then ``--runs default,twin``."""
    out = tmp_path_factory.mktemp("ablation")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ablation, "GRID", {"default": ablation.GRID["default"], "twin": TWIN})
        mp.setattr(report, "check_stationary_jit", _fd_stand_in())
        mp.setattr(report, "_torques_one", lambda arm, t, q, ball, settings: np.zeros_like(q))
        first = _run(TINY + ["--runs", "default", "--out", str(out)])
        stamp = os.path.getmtime(out / "runs" / "default" / ablation.RESULT)
        second = _run(TINY + ["--runs", "default,twin", "--out", str(out)])
    return out, first, second, stamp


def test_tiny_grid_writes_well_formed_tables(tiny):
    out, first, second, _ = tiny
    assert first[0] == 0 and second[0] == 0
    with open(out / "ablation.csv", newline="") as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == ablation.CSV_COLUMNS
        rows = list(reader)
    assert [(r["run"], r["ball"]) for r in rows] == [(run, b) for run in ("default", "twin") for b in BALLS]
    for r in rows:
        assert r["status"] == "max_iterations" and r["converged"] == "False" and r["fd_agrees"] == "True"
        assert r["branch"] == "A"  # two balls of one default motion after 3 BFGS iterations: one branch
        assert 0 < float(r["rms_from_initial_rad"]) <= float(r["max_from_initial_rad"])
        assert 0 <= int(r["events_inside"]) <= int(r["events_compared"]) == len(presets.PUBLISHED_EVENT_RANGES)
        assert len([e for e in r["events_outside"].split(";") if e]) == int(r["events_compared"]) - int(r["events_inside"])
        for reading, paper in (("r2", analysis.PAPER_TABLE3_R2), ("r1", analysis.PAPER_TABLE3_R1)):
            cells = [r[f"{reading}_error_{c}"] for c in ablation.MERIT_SHORT.values()]  # empty: a ball the reading lacks
            assert all(abs(float(v)) < 2 for v in cells) if r["ball"] in paper else cells == [""] * len(cells)
        assert r["sign_label"] in ("I", "II", "boundary") and r["margin_label"] in ("I", "II", "boundary")
        assert r["paper_group"] == analysis.PAPER_GROUPS[r["ball"]]
    twin = {(r["ball"], c): r[c] for r in rows if r["run"] == "twin" for c in ablation.CSV_COLUMNS[5:]}
    assert twin == {(r["ball"], c): r[c] for r in rows if r["run"] == "default" for c in ablation.CSV_COLUMNS[5:]}
    md = (out / "ablation.md").read_text()
    assert md.count("| `default` | 0/2 (0) | A 2 |") == 1 and md.count("| `twin` | 0/2 (0) | A 2 |") == 1
    assert "Not yet available" in md and all(what in md for what, _ in ablation.NOT_AVAILABLE)


def test_an_interrupted_study_resumes_with_only_the_missing_row(tiny):
    out, first, second, stamp = tiny
    assert "[1/1] default: none" in first[1]  # computed the first time
    assert "[1/2] default: done earlier, reused" in second[1] and "compiling" not in second[1].split("[2/2]")[0]
    assert "[2/2] twin: none" in second[1]  # only the missing row computed
    assert os.path.getmtime(out / "runs" / "default" / ablation.RESULT) == stamp  # not rewritten


def test_a_result_of_other_inputs_is_not_reused(tiny, tmp_path):
    out, *_ = tiny
    path = str(out / "runs" / "default" / ablation.RESULT)
    settings = ablation.with_budget_overrides(ablation.FULL, type("A", (), dict(max_iter=3, max_outer=1, n_basis=6)))
    key = ablation._key("default", BALLS, settings, ablation.OBP_DIR)
    assert ablation._cached(path, key)["run"] == "default"
    assert ablation._cached(path, ablation._key("default", BALLS[:1], settings, ablation.OBP_DIR)) is None
    assert ablation._cached(path, ablation._key("default", BALLS, dict(settings, max_iter=4), ablation.OBP_DIR)) is None
    bad = tmp_path / "result.json"
    bad.write_text("{not json")
    assert ablation._cached(str(bad), key) is None


def test_bad_runs_name_through_the_cli_is_one_line_with_exit_2(tmp_path):
    p = subprocess.run([sys.executable, "-m", "experiments.ablation", "--runs", "default,nope", "--out", str(tmp_path)],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert p.stderr.startswith("ablation: error: --runs: unknown nope; known: default,")
    assert p.stderr.count("\n") == 1 and "Traceback" not in p.stderr
    assert not os.path.exists(tmp_path / "ablation.csv")


def test_every_row_changes_one_thing_against_the_default():
    base = ablation.GRID["default"]
    assert base.initial == "default" and base.floor == ablation.DEFAULT_FLOOR
    for name, row in ablation.GRID.items():
        if name == "default":
            continue
        changed = [row.initial != "default", row.floor != ablation.DEFAULT_FLOOR]
        assert sum(changed) == 1, name
        assert row.change and row.source
    zero = [n for n in ablation.GRID if n.endswith("_zero")]
    assert zero == ["w2_zero", "w3_zero", "w4_zero"]
    assert len([n for n in ablation.GRID if n.startswith("c3d_")]) == 12


@pytest.mark.parametrize("argv, message", [
    (["--runs", ""], "--runs: expected at least one name"),
    (["--balls", "golf,moon"], "--balls: unknown moon"),
    (["--max-outer", "0"], "--max-outer: expected a positive integer"),
    (["--runs", "capture_1031_2", "--obp", "/nonexistent"], "--obp /nonexistent: not a folder"),
    (["--runs", "default,w4_zero", "--obp", "."], "--obp: only applies to the runs that start from a capture"),
    # the only runs asked for need captures that are not there: nothing valid to do is an error, not empty tables
    (["--runs", "c3d_000874", "--obp", "{tmp}"], "nothing to run: --runs c3d_000874 all start from captures"),
])
def test_bad_arguments_one_line_error(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    rc = ablation.main(argv + ["--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err and err.count("\n") == 1
    assert not os.path.exists(tmp_path / "out")
