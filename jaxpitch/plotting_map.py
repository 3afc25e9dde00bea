"""Figures of the ball map (issue 16): the margin over mass x radius, and the boundary radius.

Matplotlib only, never imported by the core; the style, sizes and saving of
:mod:`jaxpitch.plotting` (:data:`~jaxpitch.plotting.DPI` 200, text sizes, Agg canvas per
figure, :func:`~jaxpitch.plotting.save_figure` writes atomically).
"""

from __future__ import annotations

import numpy as np

from jaxpitch.plotting import COLUMN_WIDTH, PAGE_WIDTH, SMALL_FONT_SIZE, _figure, _styled, _ticks, _wrap

__all__ = ["MARGIN_LABEL", "paper_ball_points", "plot_ball_map", "plot_boundary"]

#: Colour-bar label of the margin.
MARGIN_LABEL = "Speed margin at release, v_ball - v_hand end [m/s]"
#: Diverging colour map: blue = Group I (hand end faster), red = Group II (ball faster).
CMAP = "RdBu_r"


def paper_ball_points() -> dict:
    """The paper's 8 balls (Table 2) as name -> (mass [kg], grip radius [m]); the football's is b."""
    from jaxpitch.balls import BALLS

    return {n: (float(b.mass), float(b.radius)) for n, b in BALLS.items()}


#: Label offsets [pt] of the paper's balls that would overlap a neighbour's label (default (3, 2)).
_LABEL_OFFSET = {"japanese_baseball": (3, -7), "american_football": (-4, -8), "handball": (3, 3)}


def _short(name):
    """A short label for a Table 2 ball."""
    return {"japanese_baseball": "J. baseball", "american_football": "A. football"}.get(name, name.replace("_", " "))


#: Tick values of the log axes: masses [kg] and radii [m] (plain numbers; no minor labels).
MASS_TICKS = (0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
RADIUS_TICKS = (0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2)


def _log_ticks(ax, y_ticks=RADIUS_TICKS):
    """Plain-number ticks on the log mass (x) and radius (y) axes, within the current limits."""
    from matplotlib.ticker import FixedLocator, NullFormatter, StrMethodFormatter

    for axis, ticks, (lo, hi) in ((ax.xaxis, MASS_TICKS, ax.get_xlim()), (ax.yaxis, y_ticks, ax.get_ylim())):
        axis.set_major_locator(FixedLocator([v for v in ticks if lo <= v <= hi]))
        axis.set_major_formatter(StrMethodFormatter("{x:g}"))
        axis.set_minor_formatter(NullFormatter())
    _ticks(ax)


def _edges(v):
    """Cell edges of log-spaced centres ``v`` (geometric midpoints, ends mirrored)."""
    lv = np.log(np.asarray(v, dtype=float))
    mid = 0.5 * (lv[1:] + lv[:-1])
    return np.exp(np.concatenate([[2 * lv[0] - mid[0]], mid, [2 * lv[-1] - mid[-1]]]))


def _plot_ball_map(masses, radii, margins: dict, converged: dict | None = None, *, title="Ball map",
                   paper_balls: dict | None = None, limit: float | None = None):
    masses = np.asarray(masses, dtype=float)
    radii = np.asarray(radii, dtype=float)
    labels = list(margins)
    if not labels:
        raise ValueError("margins: expected at least one map (label -> (M, R) array)")
    fields = {k: np.asarray(v, dtype=float) for k, v in margins.items()}
    for k, f in fields.items():
        if f.shape != (masses.size, radii.size):
            raise ValueError(f"margins[{k!r}]: expected shape {(masses.size, radii.size)} (masses, radii), got {f.shape}")
    finite = np.concatenate([f[np.isfinite(f)] for f in fields.values()])
    vmax = float(limit) if limit is not None else (float(np.max(np.abs(finite))) if finite.size else 1.0)
    vmax = max(vmax, 1e-6)
    n = len(labels)
    width = COLUMN_WIDTH if n == 1 else PAGE_WIDTH
    fig = _figure(figsize=(width, 3.0 if n == 1 else 3.2))
    axes = fig.subplots(1, n, sharey=True, squeeze=False)[0]
    from matplotlib.colors import Normalize

    norm = Normalize(-vmax, vmax)
    mesh = None
    paper = paper_ball_points() if paper_balls is None else paper_balls
    for ax, label in zip(axes, labels):
        f = fields[label]
        ok = np.ones_like(f, bool) if converged is None or label not in converged else np.asarray(converged[label], bool)
        # radius on x, mass on y would hide the boundary r*(m); mass on x, radius on y as boundary.png
        mesh = ax.pcolormesh(_edges(masses), _edges(radii), np.ma.masked_invalid(f).T, cmap=CMAP, norm=norm,
                             shading="flat")
        good = np.ma.masked_where(~ok | ~np.isfinite(f), f)
        if good.count() >= 4 and np.nanmin(good) < 0 < np.nanmax(good):
            # traced in (log m, log r), so the line crosses each mass where boundary.csv's r* lies
            import contourpy

            gen = contourpy.contour_generator(np.log(masses), np.log(radii), good.T)
            for line in gen.lines(0.0):
                ax.plot(np.exp(line[:, 0]), np.exp(line[:, 1]), "-", color="k", linewidth=1.2)
        bad = np.argwhere(~ok)
        if bad.size:
            ax.plot(masses[bad[:, 0]], radii[bad[:, 1]], "x", color="k", markersize=4, mew=0.9,
                    label="not converged")
        for name, (m, r) in paper.items():
            ax.plot(m, r, "D" if name == "american_football" else "o", mfc="white", mec="k", markersize=3.5, mew=0.8)
            ax.annotate(_short(name), (m, r), xytext=_LABEL_OFFSET.get(name, (3, 2)), textcoords="offset points",
                        fontsize=SMALL_FONT_SIZE - 1.5)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(_edges(masses)[[0, -1]])
        ax.set_ylim(_edges(radii)[[0, -1]])
        ax.set_xlabel("Ball mass [kg]")
        ax.set_title(_wrap(label, width / n))
        _log_ticks(ax)
        if bad.size:
            ax.legend(loc="lower right", fontsize=SMALL_FONT_SIZE - 1)
    axes[0].set_ylabel("Ball (grip) radius [m]")
    cb = fig.colorbar(mesh, ax=list(axes), shrink=0.95, pad=0.02)
    cb.set_label(_wrap(MARGIN_LABEL, 2.6), fontsize=SMALL_FONT_SIZE)
    cb.ax.tick_params(labelsize=SMALL_FONT_SIZE)
    fig.suptitle(_wrap(title, width))
    fig.supxlabel(_wrap("black line: margin = 0 (Group I / II boundary, converged balls); o: Table 2 balls "
                        "(diamond: the football, at its grip radius); x: not converged", width),
                  fontsize=SMALL_FONT_SIZE - 1)
    return fig


def plot_ball_map(masses, radii, margins: dict, converged: dict | None = None, *, title="Ball map",
                  paper_balls: dict | None = None, limit: float | None = None):
    """The release margin over mass x radius, one panel per initial motion.

    Colour: v_ball - v_hand_end at release [m/s] (diverging, symmetric about 0, shared by the
    panels); black line: its zero contour (drawn through converged balls only), the Group
    I / II boundary; x: balls that did not converge (coloured, but not used for the
    contour); o: the paper's 8 balls (Table 2; the football at its grip radius b).

    Args:
      masses: (M,) [kg], log-spaced; radii: (R,) [m], log-spaced.
      margins: dict panel label -> (M, R) margins [m/s] (NaN: no value).
      converged: dict label -> (M, R) bool, or None (every ball counts as converged).
      title: figure title; paper_balls: name -> (mass [kg], radius [m]), default Table 2's;
      limit: colour range +-limit [m/s], default the largest |margin|.
    Returns:
      matplotlib Figure (save with :func:`jaxpitch.plotting.save_figure`).
    """
    return _styled(_plot_ball_map)(masses, radii, margins, converged, title=title, paper_balls=paper_balls,
                                   limit=limit)


def _plot_boundary(table: list, optimised: list, initial: list, title):
    fig = _figure(figsize=(COLUMN_WIDTH, 3.0))
    ax = fig.add_subplot(1, 1, 1)
    m = np.array([r["mass_kg"] for r in table])
    colours = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9")
    for k, label in enumerate(optimised):
        r = np.array([row[f"r_boundary_{label}_m"] for row in table])
        ax.plot(m, r, "-o", color=colours[k % len(colours)], label=f"{label} (optimised)")
        ini = f"{label}_initial"
        if ini in initial:
            ri = np.array([row[f"r_boundary_{ini}_m"] for row in table])
            ax.plot(m, ri, "--s", color=colours[k % len(colours)], mfc="white", label=f"{label} initial (not optimised)")
    lo = np.array([r["r_boundary_min_m"] for r in table])
    hi = np.array([r["r_boundary_max_m"] for r in table])
    if len(optimised) > 1 and np.any(np.isfinite(lo)):
        ax.fill_between(m, lo, hi, color="0.8", alpha=0.6, lw=0, label="spread across initial motions")
    for name, (bm, br) in paper_ball_points().items():
        ax.plot(bm, br, "k.", markersize=3)
        ax.annotate(_short(name), (bm, br), xytext=_LABEL_OFFSET.get(name, (2, 2)), textcoords="offset points",
                    fontsize=SMALL_FONT_SIZE - 1.5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("Ball mass [kg]")
    ax.set_ylabel("Boundary radius r* [m]")
    ax.set_title(_wrap(title, COLUMN_WIDTH))
    ax.grid(alpha=0.3, which="both")
    _log_ticks(ax)
    ax.legend(fontsize=SMALL_FONT_SIZE - 1, loc="best")
    return fig


def plot_boundary(table: list, optimised, initial=(), *, title="Boundary radius (margin = 0) against mass"):
    """The boundary radius r*(m) [m] per initial motion, optimised (solid) and not (dashed), with the spread.

    Args:
      table: :func:`jaxpitch.ballmap.boundary_table` rows; optimised: labels of the optimised
        maps; initial: labels of the not-optimised maps (``<motion>_initial``). Masses without a
        crossing are gaps. The paper's 8 balls are dots, for reference.
    Returns:
      matplotlib Figure.
    """
    return _styled(_plot_boundary)(table, list(optimised), list(initial), title)
