"""docs/outputs.md documents every key and column the jobs write.

The keys are taken from the real writers (report.analyse, report.summary, report.write_data,
report.write_figures, optimize.state_to_arrays, robustness._tables) on a small report, so a key
added to an output without a line in docs/outputs.md fails here. To keep it cheap (about 10 s) the
report is of the default motion, unoptimised (optimize.outer_init: the state a sweep starts from),
with the two expensive numerical parts of analyse replaced by stand-ins of the same structure: the
finite-difference check (optimize.check_stationary_jit) and the torques (report._torques_one). Everything
else analyse does (kinematics, Table 3, grouping, events, flights) and every writer run for real.
"""

import json
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "outputs.md")


def _section(title_part: str) -> str:
    """The text of docs/outputs.md's '## ' section whose heading contains ``title_part``."""
    with open(DOC, encoding="utf-8") as f:
        text = f.read()
    parts = re.split(r"^## ", text, flags=re.M)
    hits = [p for p in parts[1:] if title_part in p.splitlines()[0]]
    assert len(hits) == 1, f"docs/outputs.md: expected one '## ' section with {title_part!r} in its heading"
    return hits[0]


def _undocumented(keys, section: str) -> list:
    return sorted(k for k in set(keys) if f"`{k}`" not in section)


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    """A small report of two balls, written by report.write_data and write_figures (no animation)."""
    from jaxpitch import bfgs, report
    from jaxpitch.balls import BALLS, stack_balls
    from jaxpitch.jobs.sweep_balls import FULL
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion
    from jaxpitch.objective import ObjectiveSettings
    from jaxpitch.optimize import OptimizeConfig, StationarityCheck, outer_init, result

    arm, motion = default_arm(), default_motion()
    balls = {n: BALLS[n] for n in ("golf", "basketball")}
    cfg = OptimizeConfig(objective=ObjectiveSettings(n_basis=6), inner=bfgs.BFGSSettings(max_iter=2), max_outer=2)
    state = jax.device_get(jax.vmap(lambda b: outer_init(arm, motion, b, cfg))(stack_balls(list(balls.values()))))
    done = state._replace(k=np.ones_like(state.k), status=np.zeros_like(state.status),  # as if one outer iteration ran
                          iterations=np.ones_like(state.iterations), evaluations=np.ones_like(state.evaluations),
                          inner_status=np.zeros_like(state.inner_status), change=np.zeros_like(state.change))
    r = jax.vmap(result)(done)  # run_sweep's output, assembled as run_sweep does
    res = {k: np.asarray(v) for k, v in r._asdict().items() if k != "aux"}
    res.update({k: np.asarray(v) for k, v in r.aux._asdict().items()})
    res["names"] = list(balls)

    def check_stand_in(arm, motion, ball, weights, settings):
        z, n_dir = jnp.zeros((), motion.q.dtype), 3  # the gradient and 2 random directions
        per_dir, yes = jnp.zeros(n_dir), jnp.array(True)
        return StationarityCheck(value=z, rel_grad=z, slope_ad=per_dir, slope_fd=per_dir, fd_error=z,
                                 fd_error_estimate=per_dir, noise=z, below_tolerance=jnp.ones(n_dir, bool),
                                 one_sided_error=jnp.zeros((n_dir, 2, 2)), one_sided_converge=yes,
                                 away_slope_ad=per_dir, away_slope_fd=per_dir, away_error_estimate=per_dir,
                                 gradient_ok=yes, agrees=yes)

    mp = pytest.MonkeyPatch()
    mp.setattr(report, "check_stationary_jit", check_stand_in)
    mp.setattr(report, "_torques_one", lambda arm, t, q, ball, settings: jnp.zeros_like(q))
    try:
        rep = report.analyse(arm, motion, balls, res, cfg, source="docs test", settings=dict(FULL))
    finally:
        mp.undo()
    out = tmp_path_factory.mktemp("outputs")
    files = (report.write_data(rep, str(out)) + report.write_models(rep, str(out))
             + report.write_figures(rep, str(out), animation=False))
    return rep, out, files, state


def test_every_motions_npz_key_is_documented(written):
    _, out, _, _ = written
    with np.load(out / "motions.npz") as f:
        keys = f.files
    assert "q" in keys and "ball_path" in keys
    assert _undocumented(keys, _section("motions.npz")) == []


def _json_keys(d, under_balls=False):
    """Every key of a summary.json object, at any depth; under ``balls`` the ball names themselves are data."""
    keys = set()
    for k, v in d.items():
        if not under_balls:
            keys.add(k)
        if isinstance(v, dict):
            keys |= _json_keys(v, under_balls=(k == "balls" and not under_balls))
    return keys


def test_every_summary_json_key_is_documented(written):
    _, out, _, _ = written
    s = json.loads((out / "summary.json").read_text())
    keys = _json_keys(s)
    for must in ("settings", "balls", "n_basis", "fd_check", "agrees", "events", "published", "torque", "theta5"):
        assert must in keys, must  # the walk reached every level
    assert _undocumented(keys, _section("summary.json")) == []


def test_every_table3_column_is_documented_with_its_unit(written):
    from jaxpitch import report

    _, out, _, _ = written
    section = _section("table3.csv")
    header = (out / "table3.csv").read_text().splitlines()[0].split(",")
    assert _undocumented(header, section) == []
    units = dict(report.TABLE3_COLUMNS)
    for line in section.splitlines():
        m = re.match(r"\| `(\w+)` \| ([^|]+) \|", line)
        if m and m.group(1) in units:
            assert m.group(2).strip() == units[m.group(1)], line


def test_every_file_written_is_documented(written):
    from jaxpitch import report

    rep, _, files, _ = written
    with open(DOC, encoding="utf-8") as f:
        doc = f.read()
    _, out, _, _ = written
    names = {os.path.relpath(p, out) for p in files} | {"animation.gif", "report.md", "checkpoint.npz"}
    generic = set()
    for n in names:
        for ball in rep.names:  # golf -> <ball> where it is a name of its own: markers_golf.csv, models/golf.mot
            n = re.sub(rf"(?<=[/_]){re.escape(ball)}(?=[._])|^{re.escape(ball)}(?=[._])", "<ball>", n)
        generic.add(n)
    generic |= {p.format("<ball>") for p in report.PER_BALL_OUTPUTS + report.OPTIONAL_PER_BALL_OUTPUTS
                + report.PER_BALL_MODEL_FILES}
    assert "markers_<ball>.trc" in generic and "models/<ball>.mot" in generic and "models/arm.osim" in generic
    assert _undocumented(generic, doc) == []


def test_marker_files_are_documented(written):
    from jaxpitch import markers

    _, out, _, _ = written
    section = _section("Marker files")
    csv_header = (out / "markers_golf.csv").read_text().splitlines()[0].split(",")
    assert csv_header[0] == "time_s" and "`time_s`" in section
    assert all(c.rsplit("_", 2)[0] in markers.MARKER_NAMES for c in csv_header[1:])
    assert _undocumented(list(markers.MARKER_NAMES) + ["<marker>_x_m", "<marker>_y_m", "<marker>_z_m"], section) == []
    trc_keys = (out / "markers_golf.trc").read_text().splitlines()[1].split("\t")
    assert _undocumented(trc_keys, section) == []


def test_every_report_md_section_is_documented(written):
    from jaxpitch import report

    rep, _, _, _ = written
    headings = [ln[3:].split(" (")[0] for ln in report.report_markdown(rep, []).splitlines() if ln.startswith("## ")]
    assert "Solver" in headings
    assert _undocumented(headings, _section("report.md")) == []


def test_every_checkpoint_key_is_documented(written):
    from jaxpitch.optimize import state_to_arrays

    _, _, _, state = written
    keys = list(state_to_arrays(state)) + ["fingerprint"]  # what run_sweep saves (jaxpitch/sweep.py)
    assert _undocumented(keys, _section("checkpoint.npz")) == []


def test_every_robustness_csv_column_is_documented():
    from jaxpitch.jobs.robustness import _tables

    csv_text, _ = _tables([], [], {}, {})
    assert _undocumented(csv_text.splitlines()[0].split(","), _section("robustness")) == []


def test_every_ball_map_column_is_documented():
    from jaxpitch import ballmap

    cols = [c for c in ballmap.CSV_COLUMNS if c not in ballmap.analysis.TABLE3_KEYS]  # Table 3's keys: its section
    assert _undocumented(cols, _section("ball map")) == []
    rows = [dict(motion="default", mass_index=0, radius_index=j, converged=True, status="converged",
                 release_margin_mps=m) for j, m in enumerate((-1.0, 1.0))]
    table = ballmap.boundary_table([0.1], [0.03, 0.05], {"default": rows, "default_initial": rows})
    keys = ballmap.boundary_csv(table).splitlines()[0].split(",")
    generic = {re.sub(r"_default(_initial)?(?=_|$)", "_<label>", k) for k in keys}  # per map -> <label>
    assert "r_boundary_<label>_m" in generic and "spread_m" in generic
    assert _undocumented(generic, _section("ball map")) == []


def test_report_shows_both_grouping_rules_with_counts_and_table3_merit_and_branches(written):
    from jaxpitch import analysis, report

    rep, out, _, _ = written
    md = report.report_markdown(rep, [])
    grouping = md.split("## Grouping", 1)[1].split("\n## ", 1)[0]
    header = next(ln for ln in grouping.splitlines() if ln.startswith("| ball |"))
    assert header.index("paper's criterion (sign)") < header.index("margin rule")  # the paper's criterion first
    sign = {n: analysis.group_balls(rep.rows, rule="sign")[n] for n in rep.names}
    n_sign = sum(sign[n] == analysis.PAPER_GROUPS[n] for n in rep.names)  # by hand: golf I, basketball II
    n_margin = sum(rep.groups[n][0] == analysis.PAPER_GROUPS[n] for n in rep.names)
    assert (f"{n_sign} of 2 balls by the paper's criterion (sign), {n_margin} of 2 by the margin rule") in grouping
    merit = md.split("## Table 3 against the paper", 1)[1].split("\n## ", 1)[0]
    assert "Reading R2" in merit and "Reading R1" in merit and merit.count("| within 10 % |") == 2
    s = json.loads((out / "summary.json").read_text())
    assert s["grouping_agreement"]["sign"] == {"agree": n_sign, "compared": 2}
    assert s["grouping_agreement"]["margin"] == {"agree": n_margin, "compared": 2}
    # the fixture's motions are the initial motion itself: distance 0, every ball on branch A; golf leads it
    assert s["branch_reference"] == "golf"
    for n in rep.names:
        b = s["balls"][n]
        assert b["branch"] == "A" and b["distance_from_initial_rms_rad"] == 0.0
        assert b["group_sign_rule"] == sign[n]
    assert "## Branches" in md and "2 of 2 balls on branch A" in md
    lines = report.console_summary(rep)
    assert any(ln.startswith("branches (") for ln in lines)
    assert any(f"{n_sign}/2 by the paper's criterion, {n_margin}/2 by the margin rule" in ln for ln in lines)


def test_every_ablation_csv_column_is_documented():
    from jaxpitch.jobs.ablation import CSV_COLUMNS, _tables

    csv_text, _ = _tables([], {}, {})
    keys = csv_text.splitlines()[0].split(",")
    assert keys == list(CSV_COLUMNS)
    assert _undocumented(keys, _section("ablation")) == []
