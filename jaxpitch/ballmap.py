"""The ball map: which group a ball falls in over a grid of mass x radius (issue 16).

Every ball of a grid of spheres (or prolate spheroids of one aspect ratio, :func:`grid_balls`)
is optimised from one initial motion through :func:`jaxpitch.sweep.run_sweep` (the same
compiled outer step as the main job; nothing new is optimised here), every ball of the grid
in one sweep with its checkpoint in ``<out_dir>/checkpoint.npz``: an interrupted map loses at
most the outer iteration in progress, and a rerun with ``resume=True`` continues from it (a
finished map is read back without optimising). One sweep rather than one per mass row: the
balls that need the most outer iterations (a few per map) then overlap, on every device, instead
of each row waiting for its slowest ball while the other devices idle. The
same grid evaluated on the initial motion itself, without optimisation
(:func:`initial_map`), shows what the hand/ball geometry alone gives.

Per ball a row holds the quantities of the paper's Table 3
(:func:`jaxpitch.analysis.table3_row`), the speed margin at release v_ball - v_hand_end
[m/s] and its group (:func:`jaxpitch.analysis.group_balls`, the margin rule of
docs/model.md "Grouping"), and the solver status. A ball that did not converge keeps its
status in its row; :func:`margin_field` and :func:`boundary_radius` leave it out.

The boundary radius r*(m) of a mass row is where the margin crosses zero along radius
(:func:`boundary_radius`): linear interpolation of the margin in log(radius) between the two
grid radii that bracket the first sign change from negative (Group I) to positive (Group II),
over the converged balls of the row. Its spread across initial motions is
:func:`boundary_table`'s ``spread``.

File I/O (checkpoints through :mod:`jaxpitch.sweep`, outputs through :mod:`jaxpitch.files`);
never imported by the core.
"""

from __future__ import annotations

import csv
import io
import logging
import math
import os
import time

import numpy as np

from jaxpitch import analysis
from jaxpitch.balls import make_ball, outside_envelope
from jaxpitch.log import format_seconds
from jaxpitch.motion import Motion
from jaxpitch.optimize import OptimizeConfig, status_name

__all__ = [
    "CSV_COLUMNS", "NOT_OPTIMISED", "ball_name", "boundary_radius", "boundary_table", "grid_balls",
    "initial_map", "log_grid", "margin_field", "optimised_map", "rows_csv", "boundary_csv", "report_markdown",
]

#: Default destination of the progress lines (INFO; jaxpitch.log lists the loggers).
logger = logging.getLogger(__name__)

#: Status of a ball evaluated on the initial motion without optimisation.
NOT_OPTIMISED = "not optimised"

#: Columns of ball_map.csv / ball_map_initial.csv (units in the names; Table 3 keys as in
#: :data:`jaxpitch.analysis.TABLE3_KEYS`, speeds [m/s], times [s], rate [m/s^2]).
CSV_COLUMNS = (
    ("motion", "mass_index", "radius_index", "ball", "mass_kg", "radius_m", "half_length_m", "aspect",
     "density_kg_m3", "in_envelope", "status", "converged", "outer_iterations", "rel_grad_norm", "objective")
    + analysis.TABLE3_KEYS
    + ("release_margin_mps", "margin_window_min_mps", "margin_window_max_mps", "group", "group_reason")
)


def log_grid(lo: float, hi: float, n: int) -> np.ndarray:
    """``n`` log-spaced values from ``lo`` to ``hi`` (both included), e.g. masses [kg] or radii [m].

    Raises:
      ValueError: ``lo``/``hi`` not finite and positive, ``hi <= lo``, or ``n < 2``.
    """
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ValueError(f"expected 0 < lo < hi (finite), got lo={lo!r}, hi={hi!r}")
    if int(n) != n or n < 2:
        raise ValueError(f"expected n >= 2 points, got {n!r}")
    return np.geomspace(float(lo), float(hi), int(n))


def ball_name(i: int, j: int, mass: float, radius: float) -> str:
    """The name of grid ball (i, j): indices and values, e.g. ``m3_r5_142g_36.3mm`` (mass [kg], radius [m])."""
    return f"m{i}_r{j}_{mass * 1e3:.0f}g_{radius * 1e3:.1f}mm"


def grid_balls(masses, radii, aspect: float = 1.0) -> dict:
    """The balls of the grid, mass-major: dict name -> Ball (:func:`ball_name`).

    A sphere of mass m and radius r for ``aspect == 1``; otherwise a prolate spheroid with the
    SAME equatorial (grip) radius b = r and half-length a = aspect * r along its long axis (the
    ball frame's y axis, across the fingers), mass m (so density m / (4/3 pi a b^2) falls as
    1/aspect). The grip radius sets how far the ball centre sits off the palm (docs/model.md,
    "Ball in the hand"), which is what decides the group for spheres, so keeping it fixed
    isolates what elongation changes (inertia and drag coefficient,
    ``presets.DEFAULT_FOOTBALL_DRAG_COEFFICIENT`` for spheroids, as :func:`make_ball`).

    Args:
      masses: (M,) [kg]; radii: (R,) [m], grip radii; aspect: a / b >= 1 [-].
    Returns:
      dict of M*R balls, ordered by mass then radius.
    Raises:
      ValueError: an aspect below 1 or not finite, or a ball make_ball refuses (naming the field).
    """
    aspect = float(aspect)
    if not (math.isfinite(aspect) and aspect >= 1.0):
        raise ValueError(f"aspect: expected a ratio >= 1 (1: spheres, > 1: prolate spheroids), got {aspect!r}")
    out = {}
    for i, m in enumerate(np.asarray(masses, dtype=float)):
        for j, r in enumerate(np.asarray(radii, dtype=float)):
            name = ball_name(i, j, float(m), float(r))
            if aspect == 1.0:
                out[name] = make_ball(name, float(m), float(r))
            else:
                out[name] = make_ball(name, float(m), float(r), shape="spheroid", half_length=aspect * float(r))
    return out


def _rows(motion_name, arm, t, qs, balls, masses, radii, aspect, solver):
    """Per ball (mass-major) the CSV row: geometry, solver fields, Table 3, margin and group."""
    names = list(balls)
    tables = {}
    for k, n in enumerate(names):
        s = analysis.kinematic_series(arm, Motion(t=t, q=qs[k]), balls[n])
        tables[n] = analysis.table3_row(s["t"], s, s["release"])
    groups = analysis.group_balls_explained(tables)
    rows = []
    n_r = len(radii)
    for k, n in enumerate(names):
        b, tab = balls[n], tables[n]
        row = {"motion": motion_name, "mass_index": k // n_r, "radius_index": k % n_r, "ball": n,
               "mass_kg": float(masses[k // n_r]), "radius_m": float(radii[k % n_r]),
               "half_length_m": float(np.asarray(b.half_lengths)[1]), "aspect": float(aspect),
               "density_kg_m3": float(b.density), "in_envelope": not outside_envelope(b), **solver[k]}
        row.update({key: tab[key] for key in analysis.TABLE3_KEYS})
        row["release_margin_mps"] = tab["release_margin"]
        row["margin_window_min_mps"] = tab["margin_window_min"]
        row["margin_window_max_mps"] = tab["margin_window_max"]
        row["group"], row["group_reason"] = groups[n]
        rows.append(row)
    return rows


def initial_map(arm, motion: Motion, masses, radii, *, aspect: float = 1.0, motion_name: str = "default") -> list:
    """Rows of the grid evaluated on ``motion`` itself, without optimisation (what geometry alone gives).

    Args:
      arm: the model the motion belongs to; motion: the initial motion, t [s] (N,), q [m, rad] (N, 12);
      masses (M,) [kg], radii (R,) [m], aspect [-]: the grid (:func:`grid_balls`); motion_name: a label.
    Returns:
      list of M*R row dicts (:data:`CSV_COLUMNS`), status :data:`NOT_OPTIMISED`.
    """
    balls = grid_balls(masses, radii, aspect)
    qs = np.broadcast_to(np.asarray(motion.q), (len(balls),) + tuple(motion.q.shape))
    solver = [dict(status=NOT_OPTIMISED, converged=False, outer_iterations=0, rel_grad_norm=math.nan,
                   objective=math.nan)] * len(balls)
    return _rows(motion_name, arm, motion.t, qs, balls, masses, radii, aspect, solver)


def optimised_map(arm, motion: Motion, masses, radii, config: OptimizeConfig = OptimizeConfig(), *,
                  aspect: float = 1.0, motion_name: str = "default", out_dir=None, resume: bool = False,
                  progress=logger.info, batch: int = 1, devices=None) -> list:
    """Rows of the grid, every ball optimised from ``motion`` by one :func:`jaxpitch.sweep.run_sweep`.

    The sweep's checkpoint is ``out_dir/checkpoint.npz`` (atomic, after every outer iteration).
    With ``resume`` the map continues from its last outer iteration (a finished map is read back
    without optimising); the results equal an uninterrupted run's.

    Args:
      arm, motion: the model and the initial motion (t [s] (N,), q [m, rad] (N, 12));
      masses (M,) [kg], radii (R,) [m], aspect [-]: the grid (:func:`grid_balls`);
      config: the optimiser's settings; motion_name: a label for the rows and the last progress line;
      out_dir: folder of the checkpoint, or None for none; resume: continue from it;
      progress: callable taking each line (the sweep's, then one line for the map), or None;
      batch: balls vmapped together; devices: the devices (or their count) the balls are
        sharded over (both as for :func:`jaxpitch.sweep.run_sweep`: dealt round-robin, so every
        device gets balls of every mass).
    Returns:
      list of M*R row dicts (:data:`CSV_COLUMNS`), with each ball's sweep status.
    """
    from jaxpitch.sweep import run_sweep

    masses = np.asarray(masses, dtype=float)
    radii = np.asarray(radii, dtype=float)
    balls = grid_balls(masses, radii, aspect)
    t0 = time.perf_counter()
    res = run_sweep(arm, motion, balls, config, out_dir=out_dir, resume=resume, progress=progress, batch=batch,
                    devices=devices)
    solver = [dict(status=status_name(res["status"][k]), converged=bool(res["converged"][k]),
                   outer_iterations=int(res["outer_iterations"][k]), rel_grad_norm=float(res["grad_norm"][k]),
                   objective=float(res["value"][k])) for k in range(len(balls))]
    rows = _rows(motion_name, arm, motion.t, res["q"], balls, masses, radii, aspect, solver)
    if progress:
        progress(f"{motion_name}: {len(balls)} balls ({len(masses)} masses x {len(radii)} radii) done, "
                 f"{sum(s['converged'] for s in solver)}/{len(balls)} converged, "
                 f"{format_seconds(time.perf_counter() - t0)}")
    return rows


def margin_field(rows: list, n_masses: int, n_radii: int, *, converged_only: bool = True) -> np.ndarray:
    """The release margin [m/s] as an (M, R) array from a map's rows; NaN where a ball did not converge.

    Args:
      rows: rows of one map (:func:`optimised_map` / :func:`initial_map`); n_masses, n_radii: M, R.
      converged_only: NaN for rows whose status is neither ``converged`` nor :data:`NOT_OPTIMISED`.
    """
    out = np.full((n_masses, n_radii), np.nan)
    for r in rows:
        if not converged_only or r["status"] in ("converged", NOT_OPTIMISED):
            out[int(r["mass_index"]), int(r["radius_index"])] = float(r["release_margin_mps"])
    return out


def boundary_radius(radii, margin, *, brackets: bool = False) -> tuple:
    """Where a margin crosses zero along radius: r* [m] by linear interpolation in log(radius).

    The crossing is the first sign change from a negative margin (Group I) to a non-negative
    one (Group II) between neighbouring finite values, with increasing radius; NaN entries
    (unconverged balls) are skipped, so a crossing may bracket them. For a margin linear in
    log(r) the result is exact.

    Args:
      radii: (R,) increasing [m]; margin: (R,) or (M, R) [m/s], NaN where not available.
      brackets: also return the bracketing radii and the margin's jump across them.
    Returns:
      (r_star, n_crossings, status): r_star [m] () or (M,), NaN where there is no crossing;
      n_crossings: sign changes in either direction (int, () or (M,)), more than 1 says the
      margin is not monotonic there; status: per row "crossing", "all Group I" (margin < 0
      everywhere), "all Group II", "crossing down only" or "too few points" (fewer than 2
      finite values). With ``brackets``, a 4th item: (r_lo [m], r_hi [m], jump [m/s]), the grid
      radii around the crossing and margin(r_hi) - margin(r_lo) (NaN without a crossing). A
      jump much larger than the margin's change between other neighbours says the margin is
      not smooth there (e.g. the optimum changes branch): r* is then known only to the bracket.
    """
    radii = np.asarray(radii, dtype=float)
    m = np.asarray(margin, dtype=float)
    single = m.ndim == 1
    m = np.atleast_2d(m)
    if m.shape[1] != radii.size or np.any(np.diff(radii) <= 0):
        raise ValueError(f"radii: expected {m.shape[1]} increasing radii [m], got {radii.tolist()}")
    r_star = np.full(m.shape[0], np.nan)
    n_cross = np.zeros(m.shape[0], dtype=int)
    lo, hi, jump = (np.full(m.shape[0], np.nan) for _ in range(3))
    status = []
    x = np.log(radii)
    for k, row in enumerate(m):
        ok = np.isfinite(row)
        xs, ys = x[ok], row[ok]
        if xs.size < 2:
            status.append("too few points")
            continue
        neg = ys < 0
        changes = np.nonzero(neg[:-1] != neg[1:])[0]
        n_cross[k] = changes.size
        up = [c for c in changes if neg[c] and not neg[c + 1]]
        if up:
            c = up[0]
            frac = (0.0 - ys[c]) / (ys[c + 1] - ys[c])
            r_star[k] = float(np.exp(xs[c] + frac * (xs[c + 1] - xs[c])))
            lo[k], hi[k], jump[k] = np.exp(xs[c]), np.exp(xs[c + 1]), ys[c + 1] - ys[c]
            status.append("crossing")
        else:
            status.append("all Group I" if np.all(neg) else "all Group II" if not np.any(neg) else "crossing down only")
    if single:
        out = (float(r_star[0]), int(n_cross[0]), status[0])
        return out + ((float(lo[0]), float(hi[0]), float(jump[0])),) if brackets else out
    return (r_star, n_cross, status) + (((lo, hi, jump),) if brackets else ())


def boundary_table(masses, radii, maps: dict) -> list:
    """The boundary radius per mass for every map, and its spread across the optimised maps.

    Args:
      masses (M,) [kg], radii (R,) [m]: the grid; maps: dict label -> rows, labels
        ``<motion>`` (optimised) and ``<motion>_initial`` (not optimised).
    Returns:
      list of M dicts: ``mass_kg``; per map ``r_boundary_<label>_m`` [m] (NaN: no crossing),
      ``status_<label>``, ``crossings_<label>``, the bracketing grid radii ``r_lo_<label>_m``,
      ``r_hi_<label>_m`` [m] and the margin's ``jump_<label>_mps`` across them [m/s]
      (:func:`boundary_radius`); ``r_boundary_min_m``, ``r_boundary_max_m``,
      ``spread_m`` (max - min over the optimised maps with a crossing), ``n_motions``.
    """
    masses = np.asarray(masses, dtype=float)
    out = [{"mass_kg": float(m)} for m in masses]
    optimised = []
    for label, rows in maps.items():
        r_star, n_cross, status, (lo, hi, jump) = boundary_radius(
            radii, margin_field(rows, masses.size, len(radii)), brackets=True)
        if not label.endswith("_initial"):
            optimised.append(r_star)
        for k in range(masses.size):
            out[k][f"r_boundary_{label}_m"] = float(r_star[k])
            out[k][f"status_{label}"] = status[k]
            out[k][f"crossings_{label}"] = int(n_cross[k])
            out[k][f"r_lo_{label}_m"] = float(lo[k])
            out[k][f"r_hi_{label}_m"] = float(hi[k])
            out[k][f"jump_{label}_mps"] = float(jump[k])
    for k in range(masses.size):
        vals = [float(r[k]) for r in optimised if np.isfinite(r[k])]
        out[k]["n_motions"] = len(vals)
        out[k]["r_boundary_min_m"] = min(vals) if vals else math.nan
        out[k]["r_boundary_max_m"] = max(vals) if vals else math.nan
        out[k]["spread_m"] = (max(vals) - min(vals)) if vals else math.nan
    return out


def _fmt(v):
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v))
    if isinstance(v, (float, np.floating)):
        return "nan" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def rows_csv(rows: list) -> str:
    """ball_map.csv's text: one line per ball (:data:`CSV_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow([_fmt(r[c]) for c in CSV_COLUMNS])
    return buf.getvalue()


def boundary_csv(table: list) -> str:
    """boundary.csv's text: one line per mass (:func:`boundary_table`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    keys = list(table[0]) if table else ["mass_kg"]
    w.writerow(keys)
    for r in table:
        w.writerow([_fmt(r[k]) for k in keys])
    return buf.getvalue()


def report_markdown(masses, radii, maps: dict, table: list, *, settings: str = "", sources: dict | None = None,
                    skipped: dict | None = None, figures=()) -> str:
    """ball_map.md: the runs and their statuses, the boundary table, the balls that did not converge."""
    md = ["# Ball map: group over mass x radius", "",
          f"Grid: {len(masses)} masses {masses[0]:.3g}-{masses[-1]:.3g} kg x {len(radii)} radii "
          f"{radii[0] * 100:.2f}-{radii[-1] * 100:.2f} cm (log-spaced). Settings: {settings}. Label: margin rule "
          f"(v_ball - v_hand_end at release; |margin| <= {analysis.MARGIN_TOL:g} m/s is boundary). "
          "Boundary radius: zero of the margin along radius, linear in log(radius), converged balls only.", ""]
    md += ["## Runs", "", "| map | initial motion | balls | converged | statuses | Group I / boundary / II | outside envelope |",
           "|---|---|---|---|---|---|---|"]
    for label, rows in maps.items():
        counts = {}
        for r in rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        g = [sum(r["group"] == x for r in rows) for x in ("I", "boundary", "II")]
        conv = sum(r["status"] == "converged" for r in rows)
        md.append(f"| {label} | {(sources or {}).get(label, '')} | {len(rows)} | "
                  f"{'-' if label.endswith('_initial') else conv} | "
                  + ", ".join(f"{k} {v}" for k, v in counts.items())
                  + f" | {g[0]} / {g[1]} / {g[2]} | {sum(not r['in_envelope'] for r in rows)} |")
    for label, why in (skipped or {}).items():
        md.append(f"| {label} | skipped: {why} | 0 | - | - | - | - |")
    labels = list(maps)
    md += ["", "## Boundary radius [cm] per mass", "",
           "| mass [kg] | " + " | ".join(labels) + " | min-max (optimised) | spread |",
           "|---" * (len(labels) + 3) + "|"]
    for r in table:
        cells = []
        for label in labels:
            v = r[f"r_boundary_{label}_m"]
            cells.append(f"{v * 100:.2f}" if np.isfinite(v) else r[f"status_{label}"])
        mm = (f"{r['r_boundary_min_m'] * 100:.2f}-{r['r_boundary_max_m'] * 100:.2f}"
              if np.isfinite(r["r_boundary_min_m"]) else "-")
        sp = f"{r['spread_m'] * 100:.2f}" if np.isfinite(r["spread_m"]) else "-"
        md.append(f"| {r['mass_kg']:.3g} | " + " | ".join(cells) + f" | {mm} | {sp} |")
    md += ["", "Margin jump across the crossing's bracket [m/s] (margin at the first Group II radius minus at the "
           "last Group I radius), beside the median |change| between neighbouring radii of the whole map: a jump "
           "many times the median says the margin is not smooth there (the optimum changes branch) and r* is "
           "known only to the bracket (one grid step, a factor "
           f"{radii[1] / radii[0]:.3g} in radius).", "",
           "| mass [kg] | " + " | ".join(labels) + " |", "|---" * (len(labels) + 1) + "|"]
    for r in table:
        cells = []
        for label in labels:
            j = r[f"jump_{label}_mps"]
            cells.append(f"{j:.2f} ({r[f'r_lo_{label}_m'] * 100:.2f}-{r[f'r_hi_{label}_m'] * 100:.2f} cm)"
                         if np.isfinite(j) else "-")
        md.append(f"| {r['mass_kg']:.3g} | " + " | ".join(cells) + " |")
    med = []
    for label, rows in maps.items():
        f = margin_field(rows, len(masses), len(radii))
        d = np.abs(np.diff(f, axis=1))
        med.append(f"{np.nanmedian(d):.2f}" if np.any(np.isfinite(d)) else "-")
    md.append("| median \\|change\\| | " + " | ".join(med) + " |")
    bad = [r for rows in maps.values() for r in rows if r["status"] not in ("converged", NOT_OPTIMISED)]
    md += ["", "## Balls that did not converge (left out of the boundary, marked x in the figure)", ""]
    md += [f"- {r['motion']}: {r['ball']} ({r['mass_kg']:.3g} kg, {r['radius_m'] * 100:.2f} cm): {r['status']}, "
           f"relative gradient {r['rel_grad_norm']:.1e}, margin {r['release_margin_mps']:+.2f} m/s" for r in bad] or ["none"]
    if figures:
        md += ["", "## Figures", ""] + [f"![{os.path.basename(f)}]({os.path.basename(f)})" for f in figures]
    return "\n".join(md) + "\n"
