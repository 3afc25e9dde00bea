"""The paper's experiment: optimise the same initial pitch for the 8 balls of Table 2.

    python -m experiments.sweep_balls [--quick] [--out results/sweep_balls]

Optimises the initial motion (default: jaxpitch's embedded fastball; or an
imported capture) for every ball in one compiled program, then
writes into the output folder (each file atomically): table3.csv/.md,
summary.json, motions.npz, the figures (graphs 1-15, Figure 4), an animation and
report.md. Progress is printed per outer iteration; ``--resume`` continues an
interrupted run from its last finished outer iteration. Compiled programs are
kept in a persistent cache (``--compile-cache``, default
``$JAXPITCH_CACHE_DIR`` or ``~/.cache/jaxpitch/xla``), so a rerun with the same
settings skips most of the compilation.
"""

from __future__ import annotations

import argparse
import csv
import glob
import io
import os
import re
import sys
import time
import warnings

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64 for the dynamics and the optimiser

import numpy as np  # noqa: E402

from experiments.cli import ArgumentParser, run_guarded  # noqa: E402
from jaxpitch import bfgs, presets  # noqa: E402
from jaxpitch.model import ARM, JOINT_INDEX, N_TRUNK  # noqa: E402
from jaxpitch.objective import ARM_COORDINATES, TERM_NAMES  # noqa: E402

#: Columns of peak_torque (theta5..11) summed up in report.md as elbow and wrist.
_ELBOW = [JOINT_INDEX[n] - N_TRUNK for n in ("elbow_flexion", "forearm_pronation")]
_WRIST = [JOINT_INDEX[n] - N_TRUNK for n in ("wrist_ulnar_deviation", "wrist_extension")]

QUICK = dict(n_basis=12, max_iter=15, max_outer=1)
FULL = dict(n_basis=15, max_iter=3000, max_outer=12)
#: Exit status when a ball did not reach a verified stationary point (without --allow-unconverged).
EXIT_UNCONVERGED = 3
#: Ball names become file names (joint_angles_<name>.png, ...): letters, digits, _ . - only.
SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
#: Per-ball outputs, to remove those of balls no longer in a run that reuses the folder.
PER_BALL_OUTPUTS = ("joint_angles_{}.png", "velocity_{}.png", "joint_torque_{}.png")


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.sweep_balls", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--initial-motion", metavar="FILE",
                   help="initial motion from a capture file (OBP joint-centre CSV, C3D, or a CSV of theta0..theta11) "
                        "instead of the embedded default fastball")
    p.add_argument("--pitch", metavar="ID", help="pitch id inside --initial-motion when it holds several (e.g. 1031_2)")
    p.add_argument("--handedness", choices=("right", "left"),
                   help="throwing hand of the --initial-motion capture (default: its sidecar, else detected from the data)")
    p.add_argument("--stature", type=float, metavar="M",
                   help="body height [m] of the --initial-motion subject (default: its sidecar / file name / estimated)")
    p.add_argument("--balls", metavar="NAMES",
                   help=f"comma-separated subset of the Table 2 balls (default all: {','.join(presets.BALL_ORDER)})")
    p.add_argument("--ball", metavar="NAME:MASS_KG:RADIUS_M", action="append", default=[],
                   help="add a custom sphere, e.g. --ball medicine:1.0:0.10 (repeatable)")
    p.add_argument("--quick", action="store_true",
                   help=f"a short run (under a minute, not converged; implies --allow-unconverged): "
                        f"{QUICK['n_basis']} splines per joint, {QUICK['max_iter']} BFGS iterations, "
                        f"{QUICK['max_outer']} outer iteration")
    p.add_argument("--allow-unconverged", action="store_true",
                   help=f"exit 0 even when a ball did not converge (default: exit {EXIT_UNCONVERGED} with a one-line "
                        "reason; the outputs are written either way, with every ball's status)")
    p.add_argument("--out", metavar="DIR", default=os.path.join("results", "sweep_balls"),
                   help="output folder (default results/sweep_balls/)")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoint in --out")
    p.add_argument("--max-outer", type=int, metavar="N", help="outer iterations (weight renewals) at most")
    p.add_argument("--max-iter", type=int, metavar="N", help="BFGS iterations per inner loop at most")
    p.add_argument("--n-basis", type=int, metavar="K", help="cubic B-splines per joint")
    p.add_argument("--no-animation", action="store_true", help="skip the GIF animation")
    p.add_argument("--compile-cache", metavar="DIR", default=os.environ.get(
                       "JAXPITCH_CACHE_DIR", os.path.join(os.path.expanduser("~"), ".cache", "jaxpitch", "xla")),
                   help="persistent cache of compiled programs (default $JAXPITCH_CACHE_DIR or ~/.cache/jaxpitch/xla)")
    p.add_argument("--no-compile-cache", action="store_true", help="compile everything afresh, cache nothing")
    p.add_argument("--batch", type=int, default=1, metavar="B",
                   help="balls vmapped together (default 1: one after another, as fast on a CPU and quicker to compile; "
                        "the number of balls on an accelerator)")
    return p.parse_args(argv)


def build_balls(args) -> dict:
    """The balls to sweep: a Table 2 subset plus custom spheres (ValueError on bad input)."""
    from jaxpitch.balls import BALLS, make_ball

    if args.balls is not None:
        names = [n.strip() for n in args.balls.split(",") if n.strip()]
        if not names:
            raise ValueError(f"--balls: expected comma-separated ball names, got {args.balls!r} (no balls)")
        unknown = [n for n in names if n not in BALLS]
        if unknown:
            raise ValueError(f"--balls: unknown ball(s) {', '.join(unknown)}; known: {', '.join(BALLS)}")
        balls = {n: BALLS[n] for n in names}
    else:
        balls = dict(BALLS) if not args.ball else {}
    for spec in args.ball:
        parts = spec.split(":")
        if len(parts) != 3:
            raise ValueError(f"--ball: expected NAME:MASS_KG:RADIUS_M, got {spec!r}")
        name, mass, radius = parts
        if not SAFE_NAME.fullmatch(name) or ".." in name:
            raise ValueError(f"--ball {spec!r}: the name becomes a file name; use letters, digits, _ . - "
                             "(up to 64, starting with a letter or digit)")
        if name in BALLS:
            raise ValueError(f"--ball {spec!r}: {name!r} is a Table 2 ball, compared with the paper's; "
                             f"give the custom ball another name (e.g. {name}_custom)")
        if name in balls:
            raise ValueError(f"--ball {spec!r}: a ball named {name!r} is given twice")
        try:
            mass_f, radius_f = float(mass), float(radius)
        except ValueError:
            raise ValueError(f"--ball {spec!r}: mass and radius must be numbers (kg, m)") from None
        balls[name] = make_ball(name, mass_f, radius_f)
        _warn_envelope(name, mass_f, radius_f)
    if not balls:
        raise ValueError("no balls to sweep")
    return balls


def _warn_envelope(name, mass, radius):
    """Warn when a custom sphere lies outside presets.BALL_ENVELOPE (mass, radius, density)."""
    import math

    density = mass / (4.0 / 3.0 * math.pi * radius**3)
    for key, value, unit in (("mass", mass, "kg"), ("radius", radius, "m"), ("density", density, "kg/m^3")):
        lo, hi = presets.BALL_ENVELOPE[key]
        if not lo <= value <= hi:
            warnings.warn(f"--ball {name}: {key} {value:.4g} {unit} is outside the plausible {lo:g}-{hi:g} {unit} "
                          "(presets.BALL_ENVELOPE, about 2x the span of Table 2); the results may be far outside "
                          "what a human arm can do", UserWarning, stacklevel=2)


def _setup_compile_cache(folder):
    """Use ``folder`` as JAX's persistent compile cache, or warn in one line and go on without it."""
    try:
        os.makedirs(folder, exist_ok=True)
        probe = os.path.join(folder, f".probe-{os.getpid()}")
        with open(probe, "wb") as f:
            f.write(b"ok")
        os.remove(probe)
        for entry in glob.glob(os.path.join(folder, "*")):  # 0-byte entries a full disk left behind
            if os.path.isfile(entry) and os.path.getsize(entry) == 0:
                os.remove(entry)
    except OSError as e:
        warnings.warn(f"--compile-cache {folder}: not usable ({e.strerror or e}); continuing without a compile "
                      "cache (every run compiles afresh)", UserWarning, stacklevel=2)
        return False
    jax.config.update("jax_compilation_cache_dir", folder)
    return True


def _remove_stale_outputs(out, names) -> list:
    """Remove per-ball figures of balls not in ``names`` left by an earlier run in ``out``."""
    keep = {pattern.format(n) for pattern in PER_BALL_OUTPUTS for n in names}
    gone = []
    for pattern in PER_BALL_OUTPUTS:
        for path in glob.glob(os.path.join(out, pattern.format("*"))):
            if os.path.basename(path) not in keep:
                os.remove(path)
                gone.append(os.path.basename(path))
    return sorted(gone)


def initial_motion(args, arm):
    """The default motion or the imported capture (errors name the file)."""
    from jaxpitch.motion import default_motion

    if not args.initial_motion:
        for opt in ("pitch", "handedness", "stature"):
            if getattr(args, opt) is not None:
                raise ValueError(f"--{opt}: only applies to a capture; give it with --initial-motion FILE")
        return default_motion(arm), arm, "jaxpitch default fastball (docs/model.md)"
    if not os.path.exists(args.initial_motion):
        raise ValueError(f"--initial-motion: file not found: {args.initial_motion}")
    from jaxpitch.capture import load_motion

    motion, fit = load_motion(args.initial_motion, pitch=args.pitch, handedness=args.handedness,
                              stature=args.stature, return_fit=True)
    for k, (v, src) in fit.assumed.items():
        print(f"  capture {k}: {v} ({src})")
    return motion, fit.arm, f"{args.initial_motion}" + (f" pitch {args.pitch}" if args.pitch else "")


def _table3_files(out, names, rows):
    keys = ["elbow_max_speed", "elbow_max_time", "wrist_max_speed", "wrist_max_time", "hand_max_speed",
            "hand_max_time", "ball_release_speed", "release_time", "hand_minus_release_time", "hand_ball_rate",
            "release_margin"]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(["ball"] + keys)
    for n in names:
        w.writerow([n] + [f"{float(rows[n][k]):.6g}" for k in keys])
    units = ["m/s", "s", "m/s", "s", "m/s", "s", "m/s", "s", "s", "m/s^2", "m/s"]
    md = ["| ball | " + " | ".join(f"{k} [{u}]" for k, u in zip(keys, units)) + " |",
          "|---" * (len(keys) + 1) + "|"]
    for n in names:
        md.append(f"| {n} | " + " | ".join(f"{float(rows[n][k]):.4g}" for k in keys) + " |")
    return buf.getvalue(), "\n".join(md) + "\n"


def main(argv=None) -> int:
    return run_guarded("sweep_balls", _run, parse_args(argv))


def _run(args) -> int:
    from jaxpitch import analysis, plotting
    from jaxpitch.balls import stack_balls
    from jaxpitch.files import atomic_save_npz, atomic_write_json, atomic_write_text
    from jaxpitch.flight import ball_flight
    from jaxpitch.model import default_arm
    from jaxpitch.motion import Motion, derivatives
    from jaxpitch.objective import ObjectiveSettings, terms
    from jaxpitch.optimize import REL_GRAD_TOL, OptimizeConfig, check_stationary, status_name
    from jaxpitch.sweep import run_sweep

    t_start = time.perf_counter()
    if not args.no_compile_cache:
        # JAX's persistent compilation cache: programs that took > 1 s to compile are
        # stored on disk and reused by later runs with the same settings (optional).
        _setup_compile_cache(args.compile_cache)
    balls = build_balls(args)
    arm = default_arm()
    motion, arm, source = initial_motion(args, arm)
    mode = dict(QUICK if args.quick else FULL)
    if args.batch < 1:
        raise ValueError(f"--batch: expected a positive integer, got {args.batch}")
    for k in ("max_outer", "max_iter", "n_basis"):
        v = getattr(args, k)
        if v is not None:
            if v < 1:
                raise ValueError(f"--{k.replace('_', '-')}: expected a positive integer, got {v}")
            mode[k] = v
    config = OptimizeConfig(
        objective=ObjectiveSettings(n_basis=mode["n_basis"]),
        inner=bfgs.BFGSSettings(max_iter=mode["max_iter"], gtol=0.0, gtol_value=REL_GRAD_TOL),
        max_outer=mode["max_outer"],
    )
    allow_unconverged = args.allow_unconverged or args.quick
    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    from jaxpitch.files import remove_stale_temporaries

    stale = remove_stale_temporaries(out)
    if stale:
        print(f"  removed {len(stale)} temporary file(s) an interrupted run left in {out}")
    print(f"sweep_balls: {len(balls)} balls ({', '.join(balls)}), initial motion: {source}")
    print(f"  {mode['n_basis']} B-splines per joint, <= {mode['max_iter']} BFGS iterations per inner loop, "
          f"<= {mode['max_outer']} outer iterations; converged = relative gradient < {REL_GRAD_TOL:g} /rad "
          f"and motion change < {config.outer_tol:g} rad; output {out}")
    print("  compiling the optimiser (once per settings)...", flush=True)
    res = run_sweep(arm, motion, balls, config, out_dir=out, resume=args.resume, batch=args.batch,
                    progress=lambda s: print("  " + s, flush=True))
    names = res["names"]
    t_opt = time.perf_counter() - t_start
    print(f"  optimised in {t_opt:.1f} s; checking stationarity by finite differences...", flush=True)
    stacked = stack_balls([balls[n] for n in names])
    chk = jax.device_get(jax.jit(jax.vmap(lambda q, b, w: check_stationary(
        arm, Motion(t=motion.t, q=q), b, w, config.objective)))(res["q"], stacked, res["weights"]))
    solver = {}
    for i, n in enumerate(names):
        st = status_name(res["status"][i])
        k = int(res["outer_iterations"][i])
        fd_ok = bool(chk.agrees[i])
        solver[n] = {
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
                         "max_abs_difference": float(chk.fd_error[i]), "agrees": fd_ok,
                         "one_sided_error_h_and_h_over_10": [[[float(v) for v in side] for side in d]
                                                             for d in chk.one_sided_error[i]],
                         "one_sided_converge": bool(chk.one_sided_converge[i])},
        }
    print("  solver (relative gradient ||dE/dy||_inf/|E| [1/rad]; dq: motion change of the last outer iteration [rad]):")
    for n in names:
        b = solver[n]
        print(f"    {n:18s} {b['status']:15s} outer {b['outer_iterations']:2d}  BFGS iterations {b['iterations']:5d}  "
              f"rel. gradient {b['rel_grad_norm']:.1e}  dq {b['last_change_rad']:.1e}  "
              f"finite differences {'agree' if b['fd_check']['agrees'] else 'DISAGREE'}")
    print("  analysing and plotting...", flush=True)

    series, rows, flights = {}, {}, {}
    # torques of every converged motion (held before release, free after), one vmapped call
    tau_all = jax.jit(jax.vmap(lambda q, b: terms(arm, b, Motion(t=motion.t, q=q), config.objective).tau))(
        res["q"], stacked)
    taus = {n: np.asarray(tau_all[i]) for i, n in enumerate(names)}
    for i, n in enumerate(names):
        m = Motion(t=motion.t, q=res["q"][i])
        s = analysis.kinematic_series(arm, m, balls[n])
        series[n] = s
        rows[n] = analysis.table3_row(s["t"], s, s["release"])
        rel = s["release"]
        try:
            fl = ball_flight(balls[n], np.asarray(rel["position"]), np.asarray(rel["velocity"]))
            flights[n] = (np.asarray(fl.t), np.asarray(fl.p), float(fl.flight_time), float(fl.arrival_speed))
        except ValueError as e:
            print(f"  {n}: no ball flight ({e})")
    t = np.asarray(motion.t)
    groups = analysis.group_balls_explained(rows)  # the margin rule (docs/model.md, "Grouping")
    rate_groups = analysis.group_balls_explained(rows, rule="rate")  # the former rule, for comparison
    labels = {n: g[0] for n, g in groups.items()}
    events = {n: analysis.pitch_events(t, res["q"][i], series[n]["release"]["index"], series[n]["release"]["speed"])
              for i, n in enumerate(names)}
    event_checks = {n: analysis.check_events(events[n]) for n in names}
    comparison = [r for r in analysis.compare_groups(labels) if r["ball"] in names]

    # --- data files
    csv_text, md_text = _table3_files(out, names, rows)
    atomic_write_text(os.path.join(out, "table3.csv"), csv_text)
    atomic_write_text(os.path.join(out, "table3.md"), md_text)
    qd = np.stack([np.asarray(derivatives(res["q"][i], float(t[1] - t[0]))[0]) for i in range(len(names))])
    n_fl = max((f[1].shape[0] for f in flights.values()), default=1)
    paths = np.full((len(names), n_fl, 3), np.nan)
    for i, n in enumerate(names):
        if n in flights:
            paths[i, : flights[n][1].shape[0]] = flights[n][1]
    atomic_save_npz(os.path.join(out, "motions.npz"), names=np.asarray(names), t=t, q=res["q"], qd=qd,
                    tau=np.stack([taus[n] for n in names]), ball_path=paths,
                    ball_centre=np.stack([series[n]["ball_centre_position"] for n in names]),
                    hand_end=np.stack([series[n]["hand_end_position"] for n in names]))
    summary = {"source": source, "settings": {**mode, "rel_grad_tolerance": REL_GRAD_TOL,
                                              "outer_tolerance_rad": config.outer_tol},
               "optimisation_seconds": t_opt, "all_converged": all(solver[n]["verified"] for n in names), "balls": {}}
    for i, n in enumerate(names):
        g = groups[n]
        summary["balls"][n] = {
            **solver[n],
            "objective": float(res["value"][i]),
            "terms": dict(zip(TERM_NAMES, res["terms"][i])),
            "weights": list(res["weights"][i]), "peak_torque_Nm": dict(zip(ARM_COORDINATES, res["peak_torque"][i])),
            "release_speed_mps": float(rows[n]["ball_release_speed"]), "release_time_s": float(rows[n]["release_time"]),
            "group": g[0],
            "group_reason": g[1],
            "release_margin_mps": float(rows[n]["release_margin"]),
            "margin_window_mps": [float(rows[n]["margin_window_min"]), float(rows[n]["margin_window_max"])],
            "group_rate_rule": rate_groups[n][0], "group_rate_rule_reason": rate_groups[n][1],
            "events": {c["name"]: {"value": c["value"], "published": [c["low"], c["high"]], "unit": c["unit"],
                                   "inside": c["inside"]} for c in event_checks[n]},
            "paper_group": analysis.PAPER_GROUPS.get(n),
            "flight_time_s": flights[n][2] if n in flights else None,
            "arrival_speed_mps": flights[n][3] if n in flights else None,
        }
    atomic_write_json(os.path.join(out, "summary.json"), summary)

    # --- figures
    figs = []
    for n in names:
        rt = float(rows[n]["release_time"])
        label = plotting.ball_label(n) + ("" if solver[n]["verified"] else f", NOT CONVERGED: {solver[n]['status']}")
        for kind, fig in (
            ("joint_angles", plotting.plot_joint_angles(t, res["q"][names.index(n)], rt, f"Joint angle ({label})")),
            ("velocity", plotting.plot_velocities(t, series[n], rt, f"Velocity ({label})", ball=n)),
            ("joint_torque", plotting.plot_joint_torques(t, taus[n], rt, f"Joint torque ({label})")),
        ):
            figs.append(plotting.save_figure(fig, os.path.join(out, f"{kind}_{n}.png")))
    rts = {n: float(rows[n]["release_time"]) for n in names}
    figs.append(plotting.save_figure(plotting.plot_hand_acceleration(
        t, {n: series[n]["hand_end_acceleration_norm"] for n in names}, release_times=rts), os.path.join(out, "hand_acceleration.png")))
    figs.append(plotting.save_figure(plotting.plot_hand_jerk(
        t, {n: series[n]["hand_end_jerk_norm"] for n in names}, release_times=rts), os.path.join(out, "hand_jerk.png")))
    unconverged = [n for n in names if not solver[n]["verified"]]
    fig4_title = ("Converged pitching motion" if not unconverged else
                  f"Optimised pitching motion (NOT CONVERGED: {', '.join(unconverged)})")
    figs.append(plotting.save_figure(plotting.plot_stick_figures(
        {n: series[n] for n in names}, t=t, window=(min(rts.values()) - 0.2, max(rts.values()) + 0.1),
        title=fig4_title),
        os.path.join(out, "figure4_stick_figures.png")))
    if not args.no_animation:
        figs.append(plotting.animate({n: series[n] for n in names},
                                     {n: (flights[n][0], flights[n][1]) for n in flights},
                                     os.path.join(out, "animation.gif")))

    # --- report
    lines = [f"# Ball sweep: optimised pitching motions for {len(names)} balls", "",
             f"Initial motion: {source}. Settings: {mode}. Optimisation {t_opt:.1f} s on {jax.devices()[0].platform}.", "",
             "## Table 3 (ours, with the paper's value in brackets: reading R2, baseball .. American football)", "",
             "```", analysis.table3_text(rows), "```", "",
             "The same, with the paper's values in reading R1 (golf .. basketball; docs/model.md, \"Table 3\"):", "",
             "```", analysis.table3_text(rows, paper=analysis.PAPER_TABLE3_R1), "```", "", "## Grouping", "",
             f"Margin rule: the sign of v_ball - v_hand_end at release (boundary within +-{analysis.MARGIN_TOL:g} m/s); "
             "the rate rule (sign of Table 3's bottom row with acceleration-phase overtaking) beside it for comparison.", "",
             "| ball | ours (margin) | paper | agree | reason | rate rule |", "|---|---|---|---|---|---|"]
    for r in comparison:
        lines.append(f"| {r['ball']} | {r['ours']} | {r['paper'] or '-'} | {'yes' if r['agree'] else 'no'} | "
                     f"{groups[r['ball']][1]} | {rate_groups[r['ball']][0]} |")
    n_agree = sum(1 for r in comparison if r["agree"])
    caveat = ("Differences from the paper can come from a different initial motion (a synthetic fastball or "
              "another pitcher, not the paper's captured professional), our penalty shapes (C2 squared hinges) and "
              "weight floors, the B-spline parameterisation, the optimisation budget (--quick runs are not converged) "
              "and which of several neighbouring local optima the optimiser reaches (the objective is nonconvex: "
              "different rounding, e.g. --batch, can end a ball in another one; docs/model.md, Convergence). "
              "The model is not tuned to force the paper's answer.")
    lead = (f"All {n_agree} balls fall in the paper's group." if n_agree == len(comparison) else
            f"{n_agree} of {len(comparison)} balls fall in the paper's group.")
    lines += ["", lead + " " + caveat, "",
              "## Solver", "",
              f"Converged means: the last inner BFGS loop ended at a relative gradient ||dE/dy||_inf / |E| below "
              f"{REL_GRAD_TOL:g} per rad and the outer loop's last motion change max |d theta| was below "
              f"{config.outer_tol:g} rad; 'FD' says whether central finite differences of E along the gradient and "
              "two random directions agree with autodiff there.", "",
              "| ball | status | outer | BFGS iterations | rel. gradient [1/rad] | last change [rad] | FD | E | "
              "release speed [m/s] | peak elbow [N m] | peak wrist [N m] |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for i, n in enumerate(names):
        b = summary["balls"][n]
        pk = res["peak_torque"][i]
        lines.append(f"| {n} | {b['status']} | {b['outer_iterations']} | {b['iterations']} | {b['rel_grad_norm']:.2g} | "
                     f"{b['last_change_rad']:.2g} | {'agree' if b['fd_check']['agrees'] else 'DISAGREE'} | "
                     f"{b['objective']:.4g} | {b['release_speed_mps']:.2f} | {max(pk[_ELBOW]):.1f} | "
                     f"{max(pk[_WRIST]):.1f} |")
    if unconverged:
        lines += ["", f"**Not converged: {', '.join(unconverged)}.** Their motions are where the budget stopped, "
                  "not optima; read their rows of Table 3 and their figures with that in mind."]
    lines += ["", "## Pitch events against published ranges", "",
              "Measured on each optimised motion (analysis.pitch_events; FC = release - 0.158 s); "
              "`out` marks a value outside its published range (sources in presets.PUBLISHED_EVENT_RANGES "
              "and docs/model.md).", "",
              "| ball | " + " | ".join(f"{c['name']} [{c['unit']}] ({c['low']:g}-{c['high']:g})"
                                      for c in event_checks[names[0]]) + " |",
              "|---" * (len(event_checks[names[0]]) + 1) + "|"]
    for n in names:
        lines.append(f"| {n} | " + " | ".join(f"{c['value']:.4g}" + ("" if c["inside"] else " out")
                                               for c in event_checks[n]) + " |")
    flags = {}
    for n in names:
        f = []
        if summary["balls"][n]["release_speed_mps"] > presets.PLAUSIBLE_RELEASE_SPEED:
            f.append(f"release speed {summary['balls'][n]['release_speed_mps']:.1f} m/s > "
                     f"{presets.PLAUSIBLE_RELEASE_SPEED:g}")
        peak = float(np.max(np.abs(taus[n][:, ARM])))
        if peak > presets.PLAUSIBLE_JOINT_TORQUE:
            f.append(f"peak arm joint torque {peak:.0f} N m > {presets.PLAUSIBLE_JOINT_TORQUE:g}")
        if f:
            flags[n] = f
    lines += ["", "## Plausibility", ""]
    if flags:
        lines += [f"- **{n}**: " + "; ".join(f) + " (outside physical ranges: presets.PLAUSIBLE_*)"
                  for n, f in flags.items()]
    else:
        lines.append(f"Every ball's release speed is below {presets.PLAUSIBLE_RELEASE_SPEED:g} m/s and every arm "
                     f"joint torque below {presets.PLAUSIBLE_JOINT_TORQUE:g} N m.")
    for n, f in flags.items():
        print(f"sweep_balls: warning: {n}: " + "; ".join(f) + " (outside physical ranges)", file=sys.stderr)
    stale_figs = _remove_stale_outputs(out, names)
    if stale_figs:
        print(f"  removed {len(stale_figs)} figure(s) of balls not in this run: {', '.join(stale_figs)}")
    lines += ["", "## Figures", ""]
    for f in figs:
        lines.append(f"![{os.path.basename(f)}]({os.path.basename(f)})")
    atomic_write_text(os.path.join(out, "report.md"), "\n".join(lines) + "\n")

    print()
    print(md_text)
    print("grouping (ours vs paper):")
    for r in comparison:
        print(f"  {r['ball']:18s} {r['ours']:9s} paper {str(r['paper'] or '-'):9s} {'agree' if r['agree'] else 'DIFFER'}")
    print(f"\nwrote {len(figs) + 5} files to {out} in {time.perf_counter() - t_start:.1f} s")
    if unconverged:
        msg = (f"{len(unconverged)} of {len(names)} balls did not converge: "
               + ", ".join(f"{n} ({solver[n]['status']})" for n in unconverged))
        if allow_unconverged:
            print(f"sweep_balls: warning: {msg}", file=sys.stderr)
        else:
            print(f"sweep_balls: error: {msg} (outputs written; --allow-unconverged to accept)", file=sys.stderr)
            return EXIT_UNCONVERGED
    return 0


if __name__ == "__main__":
    sys.exit(main())
