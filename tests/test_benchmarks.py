"""The benchmark harness runs end to end (tiny configuration) and writes a well-formed report.

Only the structure is checked: every section present, every figure with a
finite median / min / max (or a "skipped: reason"), goals with a verdict, the
files written atomically. Times and memory sizes are never asserted (they are
the benchmark's output, not a property of the code). The tiny run takes about
40 s on 2 cores, most of it XLA compilation (it runs with XLA's backend
optimisation level 0 to keep that short).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import subprocess
import sys

import pytest

#: One xdist worker runs this module, so its module-scoped fixtures and compiled programs are built once.
pytestmark = pytest.mark.xdist_group("benchmarks")

ROOT = pathlib.Path(__file__).resolve().parents[1]

EXPECTED = {
    "dynamics": {"trace_value", "trace_value_and_grad", "rnea_value", "rnea_value_and_grad", "arm_value",
                 "arm_value_and_grad"},
    "objective": {"value_and_grad_1_ball", "value_and_grad_1_ball_in_loop", "value_and_grad_2_balls_vmapped"},
    "optimizer": {"bfgs_1_ball_to_convergence", "bfgs_iteration_1_ball", "bfgs_2_balls_vmapped_to_convergence",
                  "bfgs_iteration_2_balls_vmapped", "sweep_total_including_compile", "sweep_compile",
                  "sweep_run_excluding_compile"},
    "scaling": {"value_and_grad_21_steps", "value_and_grad_41_steps", "value_and_grad_1_balls",
                "value_and_grad_2_balls"},
    "peers": {"pinocchio_rnea_loop", "pinocchio_rnea_derivatives_loop", "pinocchio_rnea_plus_derivatives_loop",
              "pinocchio_rnea_batched_cpp", "mujoco_inverse_loop", "scipy_bfgs_1_ball", "optax_lbfgs_1_ball",
              "scipy_bfgs_sweep"},
    "memory": {"value_and_grad_21_steps_memory", "value_and_grad_41_steps_memory", "value_and_grad_2_balls_process"},
    "casadi": {"casadi_value_and_grad_1_ball", "casadi_value_and_grad_1_ball_codegen", "ipopt_exact_1_ball",
               "ipopt_lbfgs_1_ball", "ipopt_exact_2_balls", "ipopt_lbfgs_2_balls"},
}
#: Goals: 8 of speed, 2 of memory, 3 of the CasADi peer.
N_GOALS = 13


def _finite(x):
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


@pytest.fixture(scope="module")
def tiny_report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    env = dict(os.environ)
    env.pop("XLA_FLAGS", None)  # let --tiny choose its fast-compile flags
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--tiny", "--out", str(out)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, f"harness failed:\n{proc.stdout[-4000:]}\n{proc.stderr[-4000:]}"
    return out, json.loads((out / "latest.json").read_text()), proc.stdout


def test_files_written(tiny_report):
    out, report, stdout = tiny_report
    assert sorted(p.name for p in out.iterdir()) == ["latest.json", "latest.md"]  # no temp files left
    md = (out / "latest.md").read_text()
    assert "## Goals" in md and "| figure | median |" in md
    assert "MET" in stdout


def test_schema_and_finite_figures(tiny_report):
    _, report, _ = tiny_report
    assert report["schema"] == 1
    assert report["config"]["name"] == "tiny"
    m = report["machine"]
    assert m["cpu"] and m["cores"] >= 1 and m["jax"] and m["x64"] is True
    assert set(report["sections"]) == set(EXPECTED)
    for sec, names in EXPECTED.items():
        s = report["sections"][sec]
        assert "error" not in s, f"{sec}: {s.get('error')}\n{s.get('traceback')}"
        assert set(s["figures"]) == names, sec
        mem = s["memory"]  # every section: this process's RSS high-water mark (device stats where available)
        assert _finite(mem["peak_rss_mb"]) and mem["peak_rss_mb"] > 0 and mem["peak_rss_grew_mb"] >= 0, (sec, mem)
        for name, f in s["figures"].items():
            if "skipped" in f:
                assert f["skipped"].startswith("skipped: ") and len(f["skipped"]) > len("skipped: "), (sec, name)
                continue
            if sec == "memory":  # bytes, not times
                keys = [k for k in f if k.endswith("_bytes") or k.endswith("_mb")]
                assert keys and all(_finite(f[k]) and f[k] >= 0 for k in keys), (name, f)
                continue
            for k in ("median_s", "min_s", "max_s"):
                assert _finite(f[k]) and f[k] >= 0, (sec, name, k, f.get(k))
            assert f["min_s"] <= f["median_s"] <= f["max_s"], (sec, name)
            assert isinstance(f["repeats"], int) and f["repeats"] >= 1, (sec, name)
            if "compile_s" in f:
                assert _finite(f["compile_s"]), (sec, name)
        for k, v in s["derived"].items():
            vals = v.values() if isinstance(v, dict) else [v]
            assert all(_finite(x) for x in vals), (sec, k, v)


def test_peer_sanity_and_optimiser_values(tiny_report):
    _, report, _ = tiny_report
    peers = report["sections"]["peers"]["figures"]
    for name in ("pinocchio_rnea_loop", "mujoco_inverse_loop"):
        if "skipped" not in peers[name]:
            assert peers[name]["agrees"] is True, (name, peers[name]["max_rel_err_vs_jaxpitch"])
    for name in ("scipy_bfgs_1_ball", "optax_lbfgs_1_ball"):
        f = peers[name]
        if "skipped" not in f:
            assert isinstance(f["reached"], bool) and _finite(f["final_value"]) and _finite(f["our_value"])
    sweep = report["sections"]["optimizer"]["figures"]["sweep_total_including_compile"]
    assert sweep["balls"] == 2 and all(_finite(v) for v in sweep["values"].values())


def test_goals_reported(tiny_report):
    _, report, _ = tiny_report
    goals = report["goals"]
    assert len(goals) == N_GOALS
    for g in goals:
        assert g["goal"] and _finite(g["target"]), g
        if g["met"] is None:  # only a goal whose peer is not installed (an optional extra) goes unmeasured
            assert g["note"].startswith("skipped: ") and g["measured"] is None, g
        else:  # every section ran, so every other goal is measured
            assert g["met"] in (True, False) and _finite(g["measured"]) and _finite(g["ratio"]), g


def test_memory_figures(tiny_report):
    """Residual bytes grow with the steps; the fit is of those figures; the batch process reports its own peak."""
    _, report, _ = tiny_report
    s = report["sections"]["memory"]
    temp = {f["steps"]: f["temp_bytes"] for n, f in s["figures"].items() if n.endswith("_steps_memory")}
    assert temp[41] > temp[21] > 0
    fit = s["derived"]["temp_vs_steps_fit"]
    assert fit["bytes_per_step"] == pytest.approx((temp[41] - temp[21]) / 20, rel=1e-9)
    proc = s["figures"]["value_and_grad_2_balls_process"]
    assert proc["balls"] == 2 and proc["peak_rss_mb"] >= proc["peak_rss_after_setup_mb"] > 0
    assert proc["temp_bytes"] > 0


def test_casadi_peer_section(tiny_report):
    """The CasADi objective agrees with ours (checked in depth by tests/test_casadi_peer.py), or is skipped."""
    _, report, _ = tiny_report
    f = report["sections"]["casadi"]["figures"]
    one = f["casadi_value_and_grad_1_ball"]
    if "skipped" in one:
        assert "casadi" in one["skipped"]
        return
    assert one["agrees"] is True and one["max_rel_err_E"] <= 1e-9, one
    for h in ("exact", "lbfgs"):
        g = f[f"ipopt_{h}_1_ball"]
        assert isinstance(g["reached"], bool) and _finite(g["ratio_vs_ours"]) and g["hessian"] == h


def test_linear_fit_matches_the_figures(tiny_report):
    import numpy as np

    _, report, _ = tiny_report
    s = report["sections"]["scaling"]
    steps = [f["steps"] for n, f in s["figures"].items() if n.endswith("_steps")]
    t = [f["median_s"] for n, f in s["figures"].items() if n.endswith("_steps")]
    b, a = np.polyfit(steps, t, 1)
    fit = s["derived"]["steps_fit"]
    assert fit["slope_s"] == pytest.approx(b, rel=1e-6) and fit["intercept_s"] == pytest.approx(a, rel=1e-6, abs=1e-12)


def test_cli_rejects_unknown_section():
    proc = subprocess.run([sys.executable, "-m", "benchmarks", "--only", "nonsense"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown section" in proc.stderr
