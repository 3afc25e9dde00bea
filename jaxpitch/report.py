"""The main job's outputs as a library: what a finished sweep means, and every file it writes.

File I/O and plotting; never imported by the core. ``python -m experiments.sweep_balls``
is argument parsing, progress and exit codes around these two calls::

    res = jaxpitch.sweep.run_sweep(arm, motion, balls, config)
    rep = jaxpitch.report.analyse(arm, motion, balls, res, config, source="my pitch")
    files = jaxpitch.report.write_all(rep, "results/my_sweep")

:func:`analyse` checks every returned motion against finite differences
(:func:`jaxpitch.optimize.check_stationary`), computes the implicit sensitivities of the verified
optima (:mod:`jaxpitch.sensitivity`), the torques, Table 3 and its relative error against the paper in
both readings, the grouping (the paper's sign criterion, the margin rule and the rate rule), the
branch of each optimum (its distances from the initial motion and from the baseball's optimum), the
pitch events against published ranges, the ball flights and the plausibility flags; :func:`write_all` writes ``table3.csv/.md``,
``summary.json``, ``motions.npz``, the model's markers per ball (``markers_<ball>.csv``,
``markers_<ball>.trc``; ``markers_<ball>.c3d`` with ``c3d=True``: :mod:`jaxpitch.markers`),
the figures, ``animation.gif`` and ``report.md``, each atomically (an interrupted run
leaves the earlier file or none, never half of one). Every file is described in
docs/outputs.md.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import glob
import io
import logging
import os
import types

import jax
import numpy as np

from jaxpitch import analysis, markers, plotting, presets
from jaxpitch.files import atomic_save_npz, atomic_write_json, atomic_write_text, read_manifest, write_manifest
from jaxpitch.flight import ball_flight
from jaxpitch.model import ARM, JOINT_INDEX, N_TRUNK
from jaxpitch.motion import Motion, derivatives
from jaxpitch.objective import ARM_COORDINATES, TERM_NAMES, terms
from jaxpitch.optimize import REL_GRAD_TOL, OptimizeConfig, check_stationary_jit, status_name
from jaxpitch.sensitivity import (
    OUTPUT_NAMES, OUTPUT_UNITS, PARAMETER_NAMES, PARAMETER_UNITS, STATIONARY_SLACK, sensitivities,
)
from jaxpitch.sensitivity import status_name as sensitivity_status_name

#: Per-ball outputs of every run, to remove those of balls no longer in a run that reuses the folder.
PER_BALL_OUTPUTS = ("joint_angles_{}.png", "velocity_{}.png", "joint_torque_{}.png", "markers_{}.csv",
                    "markers_{}.trc")
#: Per-ball outputs written only when asked (``write_all(..., c3d=True)``).
OPTIONAL_PER_BALL_OUTPUTS = ("markers_{}.c3d",)
#: Per-ball figures in the formats written only when asked (``write_all(..., formats=("png", "pdf", "svg"))``).
OPTIONAL_PER_BALL_FIGURES = tuple(f"{kind}_{{}}.{ext}" for ext in ("pdf", "svg")
                                  for kind in ("joint_angles", "velocity", "joint_torque"))
#: Figures of all balls together, without suffix (written as .png, and .pdf / .svg when asked).
FIGURES = ("hand_acceleration", "hand_jerk", "figure4_stick_figures")
#: Columns of table3.csv / table3.md and their units.
TABLE3_COLUMNS = (
    ("elbow_max_speed", "m/s"), ("elbow_max_time", "s"), ("wrist_max_speed", "m/s"), ("wrist_max_time", "s"),
    ("hand_max_speed", "m/s"), ("hand_max_time", "s"), ("ball_release_speed", "m/s"), ("release_time", "s"),
    ("hand_minus_release_time", "s"), ("hand_ball_rate", "m/s^2"), ("release_margin", "m/s"),
)
#: Columns of peak_torque (theta5..11) summed up in report.md as elbow and wrist.
_ELBOW = [JOINT_INDEX[n] - N_TRUNK for n in ("elbow_flexion", "forearm_pronation")]
_WRIST = [JOINT_INDEX[n] - N_TRUNK for n in ("wrist_ulnar_deviation", "wrist_extension")]


@dataclasses.dataclass
class SweepReport:
    """Everything the outputs are made of (host data; see :func:`analyse`).

    names: balls in order; t: grid [s] (N,); res: :func:`jaxpitch.sweep.run_sweep`'s dict;
    solver: per ball, status and the finite-difference check (summary.json's fields);
    series: :func:`jaxpitch.analysis.kinematic_series` per ball; rows: Table 3 rows;
    taus: joint torques [N, N m] (N, 12) per ball; flights: (t [s], path [m], flight time [s],
    arrival speed [m/s]) per ball that reaches the target; groups / rate_groups: (label,
    reason) per ball; event_checks: events against published ranges; comparison: ours vs the
    paper's groups; flags: plausibility findings per ball; source, settings, config,
    optimisation_seconds, platform: what produced it; arm (:class:`jaxpitch.model.ArmModel`)
    and balls (name -> :class:`jaxpitch.balls.Ball`): the model, for the marker files
    (:func:`jaxpitch.markers.markers_from_report`; None / empty in a report built by hand);
    sensitivity: per ball, summary.json's ``sensitivity`` object (:func:`sensitivity_entries`);
    sign_groups: (label, reason) per ball by the paper's own criterion (the sign of Table 3's bottom
    row, ``analysis.group_balls(rule="sign")``); branch: per ball, :func:`branch_entries`' dict (label
    and distances [rad]); branch_reference: the ball whose optimum leads branch "A".
    """

    names: list
    t: np.ndarray
    res: dict
    solver: dict
    series: dict
    rows: dict
    taus: dict
    flights: dict
    groups: dict
    rate_groups: dict
    event_checks: dict
    comparison: list
    flags: dict
    config: OptimizeConfig
    source: str = ""
    settings: dict = dataclasses.field(default_factory=dict)
    optimisation_seconds: float | None = None
    platform: str = ""
    arm: object = None
    balls: dict = dataclasses.field(default_factory=dict)
    sensitivity: dict = dataclasses.field(default_factory=dict)
    sign_groups: dict = dataclasses.field(default_factory=dict)
    branch: dict = dataclasses.field(default_factory=dict)
    branch_reference: str = ""

    @property
    def unconverged(self) -> list:
        """Balls whose motion is not a verified stationary point."""
        return [n for n in self.names if not self.solver[n]["verified"]]


def _solver_entry(res, i, chk, config) -> dict:
    """summary.json's solver fields of ball i, with the finite-difference check ``chk``."""
    st = status_name(res["status"][i])
    k = int(res["outer_iterations"][i])
    fd_ok = bool(chk.agrees[i])
    return {
        "status": st, "converged": st == "converged", "verified": st == "converged" and fd_ok,
        "outer_iterations": k, "iterations": int(np.sum(np.maximum(res["iterations"][i], 0))),
        "evaluations": int(np.sum(np.maximum(res["evaluations"][i], 0))),
        "iterations_per_outer": [int(v) for v in res["iterations"][i][:k]],
        "evaluations_per_outer": [int(v) for v in res["evaluations"][i][:k]],
        "inner_status_per_outer": [status_name(v) for v in res["inner_status"][i][:k]],
        "rel_grad_norm": float(res["grad_norm"][i]), "rel_grad_tolerance": REL_GRAD_TOL,
        "change_per_outer_rad": [float(v) for v in res["change"][i][:k]],
        "last_change_rad": float(res["change"][i][k - 1]) if k else None, "outer_tolerance_rad": config.outer_tol,
        "fd_check": {"rel_grad_autodiff": float(chk.rel_grad[i]), "slope_autodiff": [float(v) for v in chk.slope_ad[i]],
                     "slope_finite_difference": [float(v) for v in chk.slope_fd[i]],
                     "max_abs_difference": float(chk.fd_error[i]),
                     "error_estimate": [float(v) for v in chk.fd_error_estimate[i]],
                     "rounding_noise": float(chk.noise[i]),
                     "below_tolerance": [bool(v) for v in chk.below_tolerance[i]],
                     "one_sided_error_h_and_h_over_10": [[[float(v) for v in side] for side in d]
                                                         for d in chk.one_sided_error[i]],
                     "one_sided_converge": bool(chk.one_sided_converge[i]),
                     "away_slope_autodiff": [float(v) for v in chk.away_slope_ad[i]],
                     "away_slope_finite_difference": [float(v) for v in chk.away_slope_fd[i]],
                     "away_error_estimate": [float(v) for v in chk.away_error_estimate[i]],
                     "gradient_ok": bool(chk.gradient_ok[i]), "agrees": fd_ok},
    }


def _plausibility(names, rows, taus) -> dict:
    """Release speeds and arm torques outside physical ranges (presets.PLAUSIBLE_*), per ball."""
    flags = {}
    for n in names:
        f = []
        speed = float(rows[n]["ball_release_speed"])
        if speed > presets.PLAUSIBLE_RELEASE_SPEED:
            f.append(f"release speed {speed:.1f} m/s > {presets.PLAUSIBLE_RELEASE_SPEED:g}")
        peak = float(np.max(np.abs(taus[n][:, ARM])))
        if peak > presets.PLAUSIBLE_JOINT_TORQUE:
            f.append(f"peak arm joint torque {peak:.0f} N m > {presets.PLAUSIBLE_JOINT_TORQUE:g}")
        if f:
            flags[n] = f
    return flags


def _sensitivity_entry(s) -> dict:
    """summary.json's ``sensitivity`` object of one ball from its Sensitivities (None: skipped, every number null)."""
    status = "skipped" if s is None else sensitivity_status_name(s.status)
    if s is None:
        nan = np.nan
        s = types.SimpleNamespace(rel_grad=nan, hessian_condition=nan, hessian_min_eig=nan, hessian_max_eig=nan,
                                  parameters=np.full(len(PARAMETER_NAMES), nan), values=np.full(len(OUTPUT_NAMES), nan),
                                  jacobian=np.full((len(OUTPUT_NAMES), len(PARAMETER_NAMES)), nan))
    jac = np.asarray(s.jacobian, dtype=float)
    return {
        "status": status, "rel_grad_norm": float(s.rel_grad), "hessian_condition": float(s.hessian_condition),
        "hessian_min_eigenvalue": float(s.hessian_min_eig), "hessian_max_eigenvalue": float(s.hessian_max_eig),
        "parameters": {p: float(s.parameters[j]) for j, p in enumerate(PARAMETER_NAMES)},
        "parameter_units": dict(zip(PARAMETER_NAMES, PARAMETER_UNITS)),
        "outputs": {o: float(s.values[k]) for k, o in enumerate(OUTPUT_NAMES)},
        "output_units": dict(zip(OUTPUT_NAMES, OUTPUT_UNITS)),
        "derivatives": {o: {p: float(jac[k, j]) for j, p in enumerate(PARAMETER_NAMES)}
                        for k, o in enumerate(OUTPUT_NAMES)},
    }


# One ball per call, jitted once per module, as optimize.check_stationary_jit: every array an argument (a
# closure over the model would be constant-folded by XLA and traced anew by every analyse), so one compiled
# program serves any number of balls, every call and, through the persistent compile cache, every run with
# the same settings and grid. Balls one after another cost no more than vmapped on a CPU (benchmarks/README.md).
@functools.partial(jax.jit, static_argnames="settings")
def _torques_one(arm, t, q, ball, settings):
    """The joint torques [N, N m] (N, 12) of one ball's motion (held before release, free after: eq. 1-3)."""
    return terms(arm, Motion(t=t, q=q), ball, settings).tau


@functools.partial(jax.jit, static_argnames="settings")
def _sensitivities_one(arm, t, q, ball, weights, settings):
    """:func:`jaxpitch.sensitivity.sensitivities` of one ball's optimum."""
    return sensitivities(arm, Motion(t=t, q=q), ball, weights, settings)


def _stacked(outs: list):
    """Per-ball results (pytrees) fetched and stacked on a leading ball axis."""
    return jax.tree.map(lambda *x: np.stack(x), *jax.device_get(outs))


def sensitivity_entries(arm, motion: Motion, balls: list, res: dict, config: OptimizeConfig, solver: dict) -> dict:
    """Per ball, the implicit sensitivities of its optimum for summary.json (:func:`jaxpitch.sensitivity.sensitivities`).

    Computed, one ball after another by one compiled program, for the balls whose motion is a
    verified stationary point
    (``solver[name]["verified"]``) with a relative gradient within the sensitivities' tolerance;
    the others get status ``"skipped"`` and nulls (no derivative of a point that is not an optimum).
    The weights are the last inner loop's, held fixed (docs/model.md, "Sensitivities").

    Args: arm, motion (the grid), config: the sweep's; balls: the Balls in ``res["names"]``' order;
    res: :func:`jaxpitch.sweep.run_sweep`'s dict; solver: :func:`_solver_entry` per ball.
    """
    names = list(res["names"])
    grad = np.asarray(res["grad_norm"], dtype=float)
    todo = [i for i, n in enumerate(names) if solver[n]["verified"] and np.isfinite(grad[i])
            and grad[i] <= STATIONARY_SLACK * REL_GRAD_TOL]
    q, w = np.asarray(res["q"]), np.asarray(res["weights"])
    found = {names[i]: jax.device_get(_sensitivities_one(arm, motion.t, q[i], balls[i], w[i], config.objective))
             for i in todo}
    return {n: _sensitivity_entry(found.get(n)) for n in names}


def branch_reference(names) -> str:
    """The ball whose optimum leads branch "A": presets.BRANCH_REFERENCE_BALL if in ``names``, else the first."""
    names = list(names)
    return presets.BRANCH_REFERENCE_BALL if presets.BRANCH_REFERENCE_BALL in names else names[0]


def branch_entries(names, q_optima, q_initial, reference: str) -> dict:
    """Per ball, its optimum's branch label and distances (:func:`jaxpitch.analysis.branch_distances`).

    Args: names: the balls, in the order of ``q_optima`` [m, rad] (B, N, 12); q_initial: the initial
    motion [m, rad] (N, 12); reference: the ball leading branch "A" (one of ``names``).
    Returns: name -> dict ``label`` (:func:`jaxpitch.analysis.branch_labels`, threshold
    presets.BRANCH_RMS_THRESHOLD), ``rms_from_initial``, ``max_from_initial``, ``rms_from_reference``,
    ``max_from_reference`` [rad] over theta5..theta11 and all samples.
    """
    names = list(names)
    ref = names.index(reference)
    d = analysis.branch_distances(q_optima, q_initial, ref)
    labels = analysis.branch_labels(d["pairwise_rms"], ref)
    keys = ("rms_from_initial", "max_from_initial", "rms_from_reference", "max_from_reference")
    return {n: {"label": labels[i], **{k: float(d[k][i]) for k in keys}} for i, n in enumerate(names)}


def analyse(arm, motion: Motion, balls: dict, res: dict, config: OptimizeConfig, *, source: str = "",
            settings: dict | None = None, optimisation_seconds: float | None = None,
            progress=logging.getLogger(__name__).info, sensitivity: bool = True,
            platform: str | None = None) -> SweepReport:
    """What a finished sweep means: checks, torques, Table 3, groups, events, flights, flags.

    Args:
      arm, motion, balls, config: the sweep's inputs; res: :func:`jaxpitch.sweep.run_sweep`'s output.
      source, settings, optimisation_seconds: recorded in summary.json and report.md.
      progress: callable taking one line per stage (the solver table included), or None for
        none; default: INFO on the ``jaxpitch.report`` logger.
      sensitivity: compute the implicit sensitivities of the verified optima (:func:`sensitivity_entries`;
        one compiled program for every ball, the largest compile of the analysis); False: every
        ball's ``sensitivity`` is ``"skipped"``.
      platform: where the optimisation ran, for report.md (``"2 cpu devices"``); default: the
        platform of JAX's first device.
    """
    say = progress or (lambda _s: None)
    names = list(res["names"])
    say("checking stationarity by finite differences...")
    ball_list = [balls[n] for n in names]
    q_all, w_all = np.asarray(res["q"]), np.asarray(res["weights"])
    chk = _stacked([check_stationary_jit(arm, Motion(t=motion.t, q=q_all[i]), b, w_all[i], config.objective)
                    for i, b in enumerate(ball_list)])
    solver = {n: _solver_entry(res, i, chk, config) for i, n in enumerate(names)}
    say("solver (relative gradient ||dE/dy||_inf/|E| [1/rad]; dq: motion change of the last outer iteration [rad]):")
    for n in names:
        b = solver[n]
        say(f"  {n:18s} {b['status']:15s} outer {b['outer_iterations']:2d}  BFGS iterations {b['iterations']:5d}  "
            f"rel. gradient {b['rel_grad_norm']:.1e}  dq {b['last_change_rad']:.1e}  "
            f"finite differences {'agree' if b['fd_check']['agrees'] else 'DISAGREE'}")
    sens = {}
    if sensitivity:
        say("sensitivities by implicit differentiation at the verified optima...")
        sens = sensitivity_entries(arm, motion, ball_list, res, config, solver)
    say("analysing and plotting...")
    # torques of every motion (held before release, free after)
    taus = {n: np.asarray(_torques_one(arm, motion.t, q_all[i], ball_list[i], config.objective))
            for i, n in enumerate(names)}
    series, rows, flights = {}, {}, {}
    for i, n in enumerate(names):
        s = analysis.kinematic_series(arm, Motion(t=motion.t, q=res["q"][i]), balls[n])
        series[n] = s
        rows[n] = analysis.table3_row(s["t"], s, s["release"])
        rel = s["release"]
        try:
            fl = ball_flight(balls[n], np.asarray(rel["position"]), np.asarray(rel["velocity"]))
            flights[n] = (np.asarray(fl.t), np.asarray(fl.p), float(fl.flight_time), float(fl.arrival_speed))
        except ValueError as e:
            say(f"{n}: no ball flight ({e})")
    t = np.asarray(motion.t)
    groups = analysis.group_balls_explained(rows)  # the margin rule (docs/model.md, "Grouping")
    rate_groups = analysis.group_balls_explained(rows, rule="rate")  # the former rule, for comparison
    sign_groups = analysis.group_balls_explained(rows, rule="sign")  # the paper's own criterion
    reference = branch_reference(names)
    branch = branch_entries(names, q_all, np.asarray(motion.q), reference)
    labels = {n: g[0] for n, g in groups.items()}
    event_checks = {n: analysis.check_events(analysis.pitch_events(
        t, res["q"][i], series[n]["release"]["index"], series[n]["release"]["speed"])) for i, n in enumerate(names)}
    comparison = [r for r in analysis.compare_groups(labels) if r["ball"] in names]
    return SweepReport(names=names, t=t, res=res, solver=solver, series=series, rows=rows, taus=taus,
                       flights=flights, groups=groups, rate_groups=rate_groups, event_checks=event_checks,
                       comparison=comparison, flags=_plausibility(names, rows, taus), config=config, source=source,
                       settings=dict(settings or {}), optimisation_seconds=optimisation_seconds,
                       platform=platform or jax.devices()[0].platform, arm=arm, balls={n: balls[n] for n in names},
                       sensitivity=sens, sign_groups=sign_groups, branch=branch, branch_reference=reference)


def table3_files(names, rows) -> tuple[str, str]:
    """table3.csv and table3.md texts: one row per ball, the columns of :data:`TABLE3_COLUMNS`."""
    keys = [k for k, _ in TABLE3_COLUMNS]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["ball"] + keys)
    for n in names:
        w.writerow([n] + [f"{float(rows[n][k]):.6g}" for k in keys])
    md = ["| ball | " + " | ".join(f"{k} [{u}]" for k, u in TABLE3_COLUMNS) + " |", "|---" * (len(keys) + 1) + "|"]
    for n in names:
        md.append(f"| {n} | " + " | ".join(f"{float(rows[n][k]):.4g}" for k in keys) + " |")
    return buf.getvalue(), "\n".join(md) + "\n"


#: The paper's Table 3 in its two readings (jaxpitch.analysis, "Column assignment"), R2 first.
READINGS = (("R2", analysis.PAPER_TABLE3_R2), ("R1", analysis.PAPER_TABLE3_R1))


def table3_merits(rows: dict) -> dict:
    """:func:`jaxpitch.analysis.table3_merit` of ``rows`` against each reading: reading -> merit."""
    return {reading: analysis.table3_merit(rows, paper) for reading, paper in READINGS}


def _sign_groups(rep: SweepReport) -> dict:
    """(label, reason) per ball by the paper's criterion (computed from the rows in a report built without it)."""
    return rep.sign_groups or analysis.group_balls_explained(rep.rows, rule="sign")


def _group_labels(rep: SweepReport) -> dict:
    """rule -> {ball: label}: the paper's criterion (sign), the margin rule, the rate rule."""
    return {"sign": {n: g[0] for n, g in _sign_groups(rep).items()},
            "margin": {n: g[0] for n, g in rep.groups.items()},
            "rate": {n: g[0] for n, g in rep.rate_groups.items()}}


def summary(rep: SweepReport) -> dict:
    """summary.json: settings, statuses, the FD check, terms, weights, torques, groups, events, flight."""
    res, rows = rep.res, rep.rows
    out = {"source": rep.source, "settings": {**rep.settings, "rel_grad_tolerance": REL_GRAD_TOL,
                                              "outer_tolerance_rad": rep.config.outer_tol},
           "optimisation_seconds": rep.optimisation_seconds,
           "all_converged": all(rep.solver[n]["verified"] for n in rep.names),
           "branch_reference": rep.branch_reference or None, "branch_threshold_rad": presets.BRANCH_RMS_THRESHOLD,
           "branches": [{"label": lab, "balls": [n for n in rep.names if rep.branch[n]["label"] == lab]}
                        for lab in dict.fromkeys(rep.branch[n]["label"] for n in rep.names if n in rep.branch)],
           "grouping_agreement": {rule: dict(zip(("agree", "compared"), analysis.group_agreement(labels)))
                                  for rule, labels in _group_labels(rep).items()},
           "table3_merit": {"tolerance": analysis.TABLE3_MERIT_TOL,
                            **{reading: {k: m[k] for k in ("within", "compared")}
                               for reading, m in table3_merits(rep.rows).items()}},
           "balls": {}}
    merits = table3_merits(rep.rows)
    for i, n in enumerate(rep.names):
        g = rep.groups[n]
        b = rep.branch.get(n, {})
        out["balls"][n] = {
            **rep.solver[n],
            "objective": float(res["value"][i]),
            "terms": dict(zip(TERM_NAMES, res["terms"][i])),
            "weights": list(res["weights"][i]), "peak_torque_Nm": dict(zip(ARM_COORDINATES, res["peak_torque"][i])),
            "release_speed_mps": float(rows[n]["ball_release_speed"]), "release_time_s": float(rows[n]["release_time"]),
            "group": g[0],
            "group_reason": g[1],
            "release_margin_mps": float(rows[n]["release_margin"]),
            "margin_window_mps": [float(rows[n]["margin_window_min"]), float(rows[n]["margin_window_max"])],
            "group_rate_rule": rep.rate_groups[n][0], "group_rate_rule_reason": rep.rate_groups[n][1],
            "group_sign_rule": _sign_groups(rep)[n][0], "group_sign_rule_reason": _sign_groups(rep)[n][1],
            "table3_relative_error": {reading: m["errors"].get(n) for reading, m in merits.items()},
            "branch": b.get("label"),
            "distance_from_initial_rms_rad": b.get("rms_from_initial"),
            "distance_from_initial_max_rad": b.get("max_from_initial"),
            "distance_from_reference_rms_rad": b.get("rms_from_reference"),
            "distance_from_reference_max_rad": b.get("max_from_reference"),
            "events": {c["name"]: {"value": c["value"], "published": [c["low"], c["high"]], "unit": c["unit"],
                                   "inside": c["inside"]} for c in rep.event_checks[n]},
            "paper_group": analysis.PAPER_GROUPS.get(n),
            "flight_time_s": rep.flights[n][2] if n in rep.flights else None,
            "arrival_speed_mps": rep.flights[n][3] if n in rep.flights else None,
            "sensitivity": rep.sensitivity.get(n) or _sensitivity_entry(None),
        }
    return out


def write_markers(rep: SweepReport, out: str, *, c3d: bool = False) -> list:
    """Per ball, the model's markers (:func:`jaxpitch.markers.markers_from_report`) in ``out``.

    ``markers_<ball>.csv`` (m, s) and ``markers_<ball>.trc`` (mm, world frame, z up) always,
    ``markers_<ball>.c3d`` (mm) only with ``c3d=True`` (needs ezc3d: ImportError otherwise);
    returns their paths, ball by ball.
    """
    if c3d:
        markers.require_ezc3d()  # before any file is written
    files = []
    for n in rep.names:
        m = markers.markers_from_report(rep, n)
        files.append(markers.write_markers_csv(os.path.join(out, f"markers_{n}.csv"), m["t"], m))
        files.append(markers.write_trc(os.path.join(out, f"markers_{n}.trc"), m["t"], m))
        if c3d:
            files.append(markers.write_c3d(os.path.join(out, f"markers_{n}.c3d"), m["t"], m))
    return files


def write_data(rep: SweepReport, out: str, *, c3d: bool = False) -> list:
    """table3.csv, table3.md, motions.npz, summary.json and the marker files in ``out``; returns their paths.

    The marker files: :func:`write_markers` (``c3d=True`` adds ``markers_<ball>.c3d``).
    """
    if c3d:
        markers.require_ezc3d()  # an ImportError before any file is written
    csv_text, md_text = table3_files(rep.names, rep.rows)
    t, res, names = rep.t, rep.res, rep.names
    qd = np.stack([np.asarray(derivatives(res["q"][i], float(t[1] - t[0]))[0]) for i in range(len(names))])
    n_fl = max((f[1].shape[0] for f in rep.flights.values()), default=1)
    paths = np.full((len(names), n_fl, 3), np.nan)
    for i, n in enumerate(names):
        if n in rep.flights:
            paths[i, : rep.flights[n][1].shape[0]] = rep.flights[n][1]
    return [
        atomic_write_text(os.path.join(out, "table3.csv"), csv_text),
        atomic_write_text(os.path.join(out, "table3.md"), md_text),
        atomic_save_npz(os.path.join(out, "motions.npz"), names=np.asarray(names), t=t, q=res["q"], qd=qd,
                        tau=np.stack([rep.taus[n] for n in names]), ball_path=paths,
                        ball_centre=np.stack([rep.series[n]["ball_centre_position"] for n in names]),
                        hand_end=np.stack([rep.series[n]["hand_end_position"] for n in names])),
        atomic_write_json(os.path.join(out, "summary.json"), summary(rep)),
    ] + write_markers(rep, out, c3d=c3d)


#: The model files, in the ``models/`` subfolder: once per run, and per ball.
MODEL_FILES = ("models/arm.urdf", "models/arm.xml", "models/arm.osim")
PER_BALL_MODEL_FILES = ("models/arm_{}.osim", "models/{}.mot", "models/{}_tau.sto")


def write_models(rep: SweepReport, out: str) -> list:
    """The arm for OpenSim, MuJoCo and URDF tools, and every ball's motion for OpenSim, in ``out/models``.

    ``arm.urdf`` and ``arm.xml`` (MJCF, keyframe ``initial`` at the first sample of the
    motion) and ``arm.osim``: the arm without a ball (the released phase;
    :mod:`jaxpitch.export`, :mod:`jaxpitch.export_osim`). Per ball: ``arm_<ball>.osim``
    (the ball welded to the hand: the held phase), ``<ball>.mot`` (the optimised
    coordinates, OpenSim's header, [m] and [deg]) and ``<ball>_tau.sto`` (jaxpitch's joint
    forces [N] and moments [N m]: with the held ball up to release, without it after).
    OpenSim's inverse dynamics of ``<ball>.mot`` on ``arm_<ball>.osim`` reproduces the .sto
    up to release, on ``arm.osim`` after it (tests/test_export_osim.py). Returns the paths.
    """
    from jaxpitch import export, export_osim

    if rep.arm is None:
        raise ValueError("rep.arm: expected the ArmModel (a report from report.analyse), got None")
    folder = os.path.join(out, "models")
    os.makedirs(folder, exist_ok=True)
    q0 = np.asarray(rep.res["q"][0][0])
    files = [export.export_urdf(rep.arm, os.path.join(folder, "arm.urdf")),
             export.export_mjcf(rep.arm, os.path.join(folder, "arm.xml"), q0=q0),
             export_osim.export_osim(rep.arm, os.path.join(folder, "arm.osim"))]
    for i, n in enumerate(rep.names):
        files.append(export_osim.export_osim(rep.arm, os.path.join(folder, f"arm_{n}.osim"), rep.balls[n]))
        files.append(export_osim.write_mot(os.path.join(folder, f"{n}.mot"), rep.t, rep.res["q"][i],
                                           name=f"jaxpitch {n}"))
        files.append(export_osim.write_sto(os.path.join(folder, f"{n}_tau.sto"), rep.t, rep.taus[n],
                                           name=f"jaxpitch {n} inverse dynamics"))
    return [os.fspath(f) for f in files]


def write_figures(rep: SweepReport, out: str, *, animation="gif", formats=("png",),
                  animation_frames: int = plotting.ANIMATION_MAX_FRAMES) -> list:
    """Graphs 1-15 per ball, hand acceleration and jerk, Figure 4 and the animation; returns every path written.

    Args:
      rep: from :func:`analyse`; out: the output folder.
      animation: "gif" (``animation.gif``, :func:`jaxpitch.plotting.animate_3d`), "mp4" (the GIF
        and ``animation.mp4``; without ffmpeg the GIF only and a RuntimeWarning), "none";
        True / False mean "gif" / "none".
      formats: figure formats among ``plotting.FIGURE_FORMATS`` ("png", "pdf", "svg"; PNG always):
        every figure is written in each, ``<figure>.png``, ``<figure>.pdf``, ``<figure>.svg``.
      animation_frames: the animation's frames at most (``plotting.animate_3d``'s ``max_frames``).
    """
    mode = plotting.animation_mode(animation)
    formats = plotting.figure_formats(formats)
    t, names, series = rep.t, rep.names, rep.series
    figs = []

    def save(fig, name):
        figs.extend(plotting.save_figure_formats(fig, os.path.join(out, f"{name}.png"), formats))

    for i, n in enumerate(names):
        rt = float(rep.rows[n]["release_time"])
        verified = rep.solver[n]["verified"]
        label = plotting.ball_label(n) + ("" if verified else f", NOT CONVERGED: {rep.solver[n]['status']}")
        for kind, fig in (
            ("joint_angles", plotting.plot_joint_angles(t, rep.res["q"][i], rt, f"Joint angle ({label})")),
            ("velocity", plotting.plot_velocities(t, series[n], rt, f"Velocity ({label})", ball=n)),
            ("joint_torque", plotting.plot_joint_torques(t, rep.taus[n], rt, f"Joint torque ({label})")),
        ):
            save(fig, f"{kind}_{n}")
    rts = {n: float(rep.rows[n]["release_time"]) for n in names}
    save(plotting.plot_hand_acceleration(t, {n: series[n]["hand_end_acceleration_norm"] for n in names},
                                         release_times=rts), "hand_acceleration")
    save(plotting.plot_hand_jerk(t, {n: series[n]["hand_end_jerk_norm"] for n in names}, release_times=rts),
         "hand_jerk")
    unconverged = rep.unconverged
    fig4_title = ("Converged pitching motion" if not unconverged else
                  f"Optimised pitching motion (NOT CONVERGED: {', '.join(unconverged)})")
    save(plotting.plot_stick_figures({n: series[n] for n in names}, t=t,
                                     window=(min(rts.values()) - 0.2, max(rts.values()) + 0.1), title=fig4_title),
         "figure4_stick_figures")
    if mode != "none":
        figs.extend(plotting.animate_3d({n: series[n] for n in names},
                                        {n: (f[0], f[1]) for n, f in rep.flights.items()},
                                        os.path.join(out, "animation.gif"), mp4=mode == "mp4",
                                        max_frames=animation_frames))
    return figs


#: report.md's sensitivity columns: (output, its label, scale to the printed unit).
_SENSITIVITY_COLUMNS = (("release_margin", "margin [m/s]", 1.0), ("release_time", "t* [ms]", 1e3),
                        ("peak_torque_theta8", "peak elbow flexion torque [N m]", 1.0))


def _sensitivity_lines(rep: SweepReport) -> list:
    """report.md's "Sensitivities" section: the change of each output for +1 % ball mass and radius."""
    lines = ["", "## Sensitivities", "",
             "Implicit differentiation at each verified optimum (the implicit function theorem on the inner problem's "
             "stationarity, exact Hessian; the weights W0..W4 of the last inner loop held fixed: docs/model.md, "
             "\"Sensitivities\"): the change of each output for +1 % of the ball's mass (m) and of its radius (r), "
             "to first order. t* and the margin are the continuous release's (C1), not the release sample's; "
             "every derivative, by every parameter, is in summary.json.", ""]
    head = ["ball", "status", "cond(H)"]
    for _, label, _ in _SENSITIVITY_COLUMNS:
        head += [f"{label} +1 % m", f"{label} +1 % r"]
    head += ["E* [%] +1 % m", "E* [%] +1 % r"]
    lines += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for n in rep.names:
        s = rep.sensitivity.get(n) or _sensitivity_entry(None)
        d, par, out = s["derivatives"], s["parameters"], s["outputs"]

        def change(o, p, scale=1.0):
            v = d[o][p]
            return "-" if v is None or par[p] is None or not np.isfinite(v) else f"{0.01 * par[p] * v * scale:+.3g}"

        cells = [n, s["status"], "-" if s["hessian_condition"] is None or not np.isfinite(s["hessian_condition"])
                 else f"{s['hessian_condition']:.2g}"]
        for o, _, scale in _SENSITIVITY_COLUMNS:
            cells += [change(o, "ball_mass", scale), change(o, "ball_radius", scale)]
        e = out["objective"]
        scale = 100.0 / e if e else float("nan")
        cells += [change("objective", "ball_mass", scale), change("objective", "ball_radius", scale)]
        lines.append("| " + " | ".join(cells) + " |")
    if any((rep.sensitivity.get(n) or {}).get("status", "skipped") != "ok" for n in rep.names):
        lines += ["", "`skipped`: not a verified stationary point (no derivative of a point that is not an optimum); "
                  "`not_positive_definite` / `ill_conditioned`: the Hessian does not determine the optimum's motion "
                  "(jaxpitch.sensitivity.SensitivityStatus)."]
    return lines


_MERIT_LABELS = {"elbow_max_speed": "elbow max", "wrist_max_speed": "wrist max", "hand_max_speed": "hand max",
                 "ball_release_speed": "ball release speed", "release_time": "release time"}


def _pct(v) -> str:
    return "-" if v is None else f"{100.0 * v:+.1f}"


def _table3_merit_lines(rows: dict) -> list:
    """report.md's "Table 3 against the paper": relative errors per column in both readings, counts within 10 %."""
    tol = analysis.TABLE3_MERIT_TOL
    cols = analysis.TABLE3_MERIT_COLUMNS
    lines = ["", "## Table 3 against the paper", "",
             f"Relative error ours / paper - 1 [%] per ball and column (analysis.table3_merit); the last row counts "
             f"the balls within {100 * tol:g} % of the paper (analysis.TABLE3_MERIT_TOL). The release time is "
             "counted from the start of the grid, so its relative error is small by construction."]
    for reading, paper in READINGS:
        m = analysis.table3_merit(rows, paper)
        which = "baseball .. American football" if reading == "R2" else "golf .. basketball"
        lines += ["", f"Reading {reading} ({which}):", "",
                  "| ball | " + " | ".join(f"{_MERIT_LABELS.get(c, c)} [%]" for c in cols) + " |",
                  "|---" * (len(cols) + 1) + "|"]
        lines += [f"| {n} | " + " | ".join(_pct(e[c]) for c in cols) + " |" for n, e in m["errors"].items()]
        lines.append(f"| within {100 * tol:g} % | " + " | ".join(f"{m['within'][c]}/{m['compared'][c]}" for c in cols)
                     + " |")
    return lines


def _grouping_lines(rep: SweepReport) -> list:
    """report.md's "Grouping": the paper's criterion first, the margin rule beside it, each with its count."""
    labels = _group_labels(rep)
    signs = _sign_groups(rep)
    n_sign, of_sign = analysis.group_agreement(labels["sign"])
    n_margin, of_margin = analysis.group_agreement(labels["margin"])
    n_rate, of_rate = analysis.group_agreement(labels["rate"])
    lines = ["", "## Grouping", "",
             "The paper's criterion (Discussion): the sign of Table 3's bottom row, negative -> I, positive -> II "
             "(analysis.group_balls, rule \"sign\"). Beside it the margin rule, the default label elsewhere: the "
             f"sign of v_ball - v_hand_end at release (boundary within +-{analysis.MARGIN_TOL:g} m/s), and, for "
             "comparison, the rate rule (the bottom row's sign with acceleration-phase overtaking).", "",
             "| ball | paper | paper's criterion (sign) | agree | margin rule | agree | reason (margin) | rate rule |",
             "|---|---|---|---|---|---|---|---|"]
    for n in rep.names:
        paper = analysis.PAPER_GROUPS.get(n)

        def agree(lab):
            return "-" if paper is None else ("yes" if lab == paper else "no")

        lines.append(f"| {n} | {paper or '-'} | {signs[n][0]} | {agree(signs[n][0])} | {rep.groups[n][0]} | "
                     f"{agree(rep.groups[n][0])} | {rep.groups[n][1]} | {rep.rate_groups[n][0]} |")
    lines += ["", f"Agreement with the paper's groups: {n_sign} of {of_sign} balls by the paper's criterion (sign), "
              f"{n_margin} of {of_margin} by the margin rule ({n_rate} of {of_rate} by the rate rule)."]
    return lines


def _branch_lines(rep: SweepReport) -> list:
    """report.md's "Branches": per ball its label and its optimum's distances from the initial motion and the reference."""
    if not rep.branch:
        return []
    ref = rep.branch_reference
    tol = presets.BRANCH_RMS_THRESHOLD
    on_a = [n for n in rep.names if rep.branch[n]["label"] == "A"]
    lines = ["", "## Branches", "",
             "Distance of each ball's optimum over theta5..theta11 and all samples (analysis.branch_distances; RMS "
             f"and largest |difference| [rad]) from the initial motion and from the optimum of {ref}, the reference. "
             f"Label (analysis.branch_labels; docs/model.md, \"Branches\"): {ref}'s optimum leads branch A; each other "
             f"optimum joins the first branch whose leader is within {tol:g} rad RMS of it "
             "(presets.BRANCH_RMS_THRESHOLD), else leads the next (B, C, ...).", "",
             f"| ball | branch | RMS from initial [rad] | max from initial [rad] | RMS from {ref} [rad] | "
             f"max from {ref} [rad] | abduction at release [deg] |", "|---|---|---|---|---|---|---|"]
    for n in rep.names:
        b = rep.branch[n]
        abd = next((c["value"] for c in rep.event_checks.get(n, []) if c["name"] == "shoulder_abduction_br"), None)
        lines.append(f"| {n} | {b['label']} | {b['rms_from_initial']:.3f} | {b['max_from_initial']:.3f} | "
                     f"{b['rms_from_reference']:.3f} | {b['max_from_reference']:.3f} | "
                     f"{'-' if abd is None else f'{abd:.1f}'} |")
    lines += ["", f"{len(on_a)} of {len(rep.names)} balls on branch A ({', '.join(on_a)}); "
              f"{len(dict.fromkeys(rep.branch[n]['label'] for n in rep.names))} branch(es) in all."]
    return lines


def console_summary(rep: SweepReport) -> list:
    """The main job's closing lines after Table 3: grouping against the paper, Table 3's merit, the branches."""
    signs = _sign_groups(rep)
    lines = ["grouping (paper's criterion = sign of Table 3's bottom row; margin rule; paper):"]
    for n in rep.names:
        paper = analysis.PAPER_GROUPS.get(n)
        sign, margin = signs[n][0], rep.groups[n][0]
        verdict = "-" if paper is None else ("agree" if margin == paper else "DIFFER")
        lines.append(f"  {n:18s} sign {sign:9s} margin {margin:9s} paper {str(paper or '-'):9s} {verdict} (margin)")
    counts = {rule: analysis.group_agreement(labels) for rule, labels in _group_labels(rep).items()}
    lines.append(f"  agree with the paper: {counts['sign'][0]}/{counts['sign'][1]} by the paper's criterion, "
                 f"{counts['margin'][0]}/{counts['margin'][1]} by the margin rule")
    tol = analysis.TABLE3_MERIT_TOL
    for reading, m in table3_merits(rep.rows).items():
        lines.append(f"Table 3 within {100 * tol:g} % of the paper ({reading}): " + ", ".join(
            f"{_MERIT_LABELS.get(c, c)} {m['within'][c]}/{m['compared'][c]}" for c in analysis.TABLE3_MERIT_COLUMNS))
    if rep.branch:
        ref = rep.branch_reference
        lines.append(f"branches (theta5..11 over all samples, RMS / max [rad]; A = within "
                     f"{presets.BRANCH_RMS_THRESHOLD:g} rad RMS of {ref}'s optimum):")
        for n in rep.names:
            b = rep.branch[n]
            lines.append(f"  {n:18s} {b['label']:3s} from initial {b['rms_from_initial']:.3f} / "
                         f"{b['max_from_initial']:.3f}  from {ref} {b['rms_from_reference']:.3f} / "
                         f"{b['max_from_reference']:.3f}")
    return lines


def report_markdown(rep: SweepReport, figures) -> str:
    """report.md: Table 3 against both readings, grouping, solver, events, plausibility, figures."""
    names, rows, res = rep.names, rep.rows, rep.res
    opt = "" if rep.optimisation_seconds is None else f" Optimisation {rep.optimisation_seconds:.1f} s on {rep.platform}."
    lines = [f"# Ball sweep: optimised pitching motions for {len(names)} balls", "",
             f"Initial motion: {rep.source}. Settings: {rep.settings}.{opt}", "",
             "## Table 3 (ours, with the paper's value in brackets: reading R2, baseball .. American football)", "",
             "```", analysis.table3_text(rows), "```", "",
             "The same, with the paper's values in reading R1 (golf .. basketball; docs/model.md, \"Table 3\"):", "",
             "```", analysis.table3_text(rows, paper=analysis.PAPER_TABLE3_R1), "```"]
    caveat = ("Differences from the paper can come from a different initial motion (a synthetic fastball or "
              "another pitcher, not the paper's captured professional), our penalty shapes (C2 squared hinges) and "
              "weight floors, the B-spline parameterisation, the optimisation budget (--quick runs are not converged) "
              "and which of several neighbouring local optima the optimiser reaches (the objective is nonconvex: "
              "different rounding, e.g. --batch, can end a ball in another one; docs/model.md, Convergence; "
              "\"Branches\" below says which). The model is not tuned to force the paper's answer.")
    lines += _table3_merit_lines(rows) + _grouping_lines(rep) + ["", caveat] + _branch_lines(rep)
    lines += ["", "## Solver", "",
              f"Converged means: the last inner BFGS loop ended at a relative gradient ||dE/dy||_inf / |E| below "
              f"{REL_GRAD_TOL:g} per rad and the outer loop's last motion change max |d theta| was below "
              f"{rep.config.outer_tol:g} rad; 'FD' says whether central finite differences of E along the gradient and "
              "two random directions agree with autodiff there, within their own error estimate (truncation and the "
              "measured rounding of E; both slopes below the tolerance count as stationary), and the gradient is right "
              "at a point 0.05 rad away, where the slopes dominate the noise.", "",
              "| ball | status | outer | BFGS iterations | rel. gradient [1/rad] | last change [rad] | FD | E | "
              "release speed [m/s] | peak elbow [N m] | peak wrist [N m] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, n in enumerate(names):
        b = rep.solver[n]
        pk = np.asarray(res["peak_torque"][i])
        lines.append(f"| {n} | {b['status']} | {b['outer_iterations']} | {b['iterations']} | {b['rel_grad_norm']:.2g} | "
                     f"{b['last_change_rad']:.2g} | {'agree' if b['fd_check']['agrees'] else 'DISAGREE'} | "
                     f"{float(res['value'][i]):.4g} | {float(rows[n]['ball_release_speed']):.2f} | "
                     f"{max(pk[_ELBOW]):.1f} | {max(pk[_WRIST]):.1f} |")
    if rep.unconverged:
        lines += ["", f"**Not converged: {', '.join(rep.unconverged)}.** Their motions are where the budget stopped, "
                  "not optima; read their rows of Table 3 and their figures with that in mind."]
    lines += _sensitivity_lines(rep)
    checks = rep.event_checks
    lines += ["", "## Pitch events against published ranges", "",
              "Measured on each optimised motion (analysis.pitch_events; FC = release - 0.158 s); "
              "`out` marks a value outside its published range (sources in presets.PUBLISHED_EVENT_RANGES "
              "and docs/model.md).", "",
              "| ball | " + " | ".join(f"{c['name']} [{c['unit']}] ({c['low']:g}-{c['high']:g})"
                                      for c in checks[names[0]]) + " |",
              "|---" * (len(checks[names[0]]) + 1) + "|"]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{c['value']:.4g}" + ("" if c["inside"] else " out")
                                               for c in checks[n]) + " |")
    lines += ["", "## Plausibility", ""]
    if rep.flags:
        lines += [f"- **{n}**: " + "; ".join(f) + " (outside physical ranges: presets.PLAUSIBLE_*)"
                  for n, f in rep.flags.items()]
    else:
        lines.append(f"Every ball's release speed is below {presets.PLAUSIBLE_RELEASE_SPEED:g} m/s and every arm "
                     f"joint torque below {presets.PLAUSIBLE_JOINT_TORQUE:g} N m.")
    shown = [os.path.basename(f) for f in figures if f.endswith((".png", ".gif"))]
    other = [os.path.basename(f) for f in figures if not f.endswith((".png", ".gif"))]
    lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in shown]
    if other:  # PDF, SVG and MP4 files: linked, not embedded
        lines += ["", "Also written: " + ", ".join(f"[{f}]({f})" for f in other) + "."]
    return "\n".join(lines) + "\n"


def remove_stale_outputs(out, names, *, c3d: bool | None = None, formats=None, animation=None,
                         listed: set | None = None) -> list:
    """Remove per-ball outputs an earlier run left in ``out``; returns their names.

    Those of :data:`PER_BALL_OUTPUTS`, :data:`OPTIONAL_PER_BALL_OUTPUTS`, :data:`OPTIONAL_PER_BALL_FIGURES`
    and :data:`PER_BALL_MODEL_FILES` of balls not in ``names`` (paths relative to ``out``); with
    ``c3d=False`` (a run that wrote no C3D files) every ``markers_<ball>.c3d``, since one of a
    ball still in the run holds an earlier motion. With ``formats`` (the figure formats the run
    wrote), every ``.pdf`` / ``.svg`` figure of a format not among them, per ball and of
    :data:`FIGURES`, for the same reason; with ``animation="gif"`` (a run that wrote a new GIF
    and no MP4), ``animation.mp4``. With ``listed`` (the relative paths an earlier run's manifest
    listed, :func:`jaxpitch.files.read_manifest`), only those: a file no run of the main job
    wrote (the user's, another job's) is never removed.
    """
    patterns = PER_BALL_OUTPUTS + OPTIONAL_PER_BALL_OUTPUTS + OPTIONAL_PER_BALL_FIGURES + PER_BALL_MODEL_FILES
    keep = {os.path.normpath(pattern.format(n)) for pattern in patterns for n in names}
    if c3d is False:
        keep -= {pattern.format(n) for pattern in OPTIONAL_PER_BALL_OUTPUTS for n in names}
    extra = []
    if formats is not None:
        dropped = {"pdf", "svg"} - set(plotting.figure_formats(formats))
        keep -= {p.format(n) for p in OPTIONAL_PER_BALL_FIGURES for n in names if p.rsplit(".", 1)[1] in dropped}
        extra += [f"{f}.{ext}" for f in FIGURES for ext in sorted(dropped)]
    if animation is not None and plotting.animation_mode(animation) == "gif":
        extra.append("animation.mp4")
    gone = []
    for pattern in patterns:
        for path in glob.glob(os.path.join(out, pattern.format("*"))):
            rel = os.path.relpath(path, out)
            if rel not in keep and (listed is None or rel in listed):
                os.remove(path)
                gone.append(rel)
    for rel in extra:
        if (listed is None or rel in listed) and os.path.isfile(os.path.join(out, rel)):
            os.remove(os.path.join(out, rel))
            gone.append(rel)
    return sorted(gone)


def write_all(rep: SweepReport, out_dir, *, animation="gif", formats=("png",), c3d: bool = False,
              progress=logging.getLogger(__name__).info, animation_frames: int = plotting.ANIMATION_MAX_FRAMES) -> list:
    """Every output of the main job in ``out_dir`` (created); returns the paths written.

    Args:
      rep: from :func:`analyse`; out_dir: the output folder.
      animation: "gif" (animation.gif), "mp4" (animation.gif and animation.mp4, needs ffmpeg:
        without it the GIF only and a RuntimeWarning) or "none"; True / False = "gif" / "none"
        (:func:`write_figures`).
      formats: figure formats, among "png", "pdf", "svg" (PNG always; :func:`write_figures`).
      c3d: also write ``markers_<ball>.c3d`` (needs ezc3d; off by default, so that the
        outputs do not depend on what is installed).
      progress: callable taking one line of text (default: the ``jaxpitch.report`` logger), or None.
      animation_frames: the animation's frames at most (:func:`write_figures`).
    Per-ball outputs of balls no longer in the run, and C3D files, PDF / SVG figures and
    animation.mp4 that this run did not write (they would hold an earlier motion), are
    removed (one progress line says which), but only those an earlier run listed in the folder's
    ``manifest.json``, which this run writes last (:func:`jaxpitch.files.write_manifest`).
    docs/outputs.md describes every file.
    """
    out = os.path.abspath(os.fspath(out_dir))
    os.makedirs(out, exist_ok=True)
    listed = read_manifest(out)  # what an earlier run wrote: the only files it may remove
    files = write_data(rep, out, c3d=c3d) + write_models(rep, out)
    figs = write_figures(rep, out, animation=animation, formats=formats, animation_frames=animation_frames)
    if plotting.animation_mode(animation) != "none":  # what was written: "mp4" may have fallen back to the GIF
        animation = "mp4" if any(f.endswith(".mp4") for f in figs) else "gif"
    stale = remove_stale_outputs(out, rep.names, c3d=c3d, formats=formats, animation=animation, listed=listed)
    if stale and progress:
        progress(f"removed {len(stale)} file(s) an earlier run left (balls not in this run, or C3D, PDF, SVG or "
                 f"MP4 files this run did not write): {', '.join(stale)}")
    files += figs
    files.append(atomic_write_text(os.path.join(out, "report.md"), report_markdown(rep, figs)))
    files.append(write_manifest(out, files, "sweep_balls"))
    return files
