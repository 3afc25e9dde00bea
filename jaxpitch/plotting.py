"""Paper-style figures of pitching motions: Graphs 1-15, Figure 4 and an animated GIF.

Matplotlib only, never imported by the core modules. Every figure is a
:class:`matplotlib.figure.Figure` with an Agg canvas attached explicitly (the
Agg backend is selected per figure inside the functions: the global backend and
pyplot's state are left alone, so nothing accumulates and it works headless).
Axes carry units, one colour per ball is used everywhere (:data:`BALL_COLORS`)
and the release is marked with a vertical line.

Inputs are plain arrays; a "positions dict" is a dict point name -> (N, 3) [m]
with the names of :data:`STICK_POINTS` (``hip``, ``shoulder``, ``elbow``,
``wrist``, ``hand_end``, optionally ``ball_centre``), or the dict returned by
:func:`jaxpitch.analysis.kinematic_series` (keys ``<name>_position``).
"""

from __future__ import annotations

import os

import numpy as np

from jaxpitch import presets
from jaxpitch.files import atomic_write_with
from jaxpitch.model import ARM, JOINT_NAMES, N_ARM, N_JOINTS, N_TRUNK

__all__ = [
    "ARM_JOINTS", "BALL_COLORS", "DEFAULT_BALL_COLOR", "EXTRA_BALL_COLORS", "JOINT_COLORS", "POINT_STYLES", "STICK_POINTS",
    "animate", "ball_label", "plot_hand_acceleration", "plot_hand_jerk", "plot_joint_angles",
    "plot_joint_torques", "plot_stick_figures", "plot_velocities", "save_figure",
]

#: One colour per ball, keyed by presets.BALL_ORDER: the Okabe-Ito palette
#: (Okabe M., Ito K. (2008) Color Universal Design) without its yellow, which is
#: too faint on white, plus Tol's wine as the eighth colour (a grey would match
#: the elbow's and wrist's greys of the velocity graphs).
BALL_COLORS = dict(zip(presets.BALL_ORDER, (
    "#0072B2",  # baseball: blue
    "#E69F00",  # golf: orange
    "#009E73",  # tennis: bluish green
    "#56B4E9",  # japanese_baseball: sky blue
    "#CC79A7",  # softball: reddish purple
    "#D55E00",  # handball: vermillion
    "#000000",  # american_football: black
    "#882255",  # basketball: wine (Tol 2021, muted)
)))
#: Colours of balls outside Table 2, in the order they come: the rest of Paul Tol's colour-blind
#: safe "muted" scheme (Tol P. (2021) Colour Schemes, SRON/EPS/TN/09-002), none of them in
#: BALL_COLORS; past these the cycle repeats.
EXTRA_BALL_COLORS = ("#332288", "#117733", "#999933", "#CC6677", "#AA4499", "#44AA99", "#DDCC77", "#88CCEE")

#: Arm joints theta5..theta11 (indices into q and tau).
ARM_JOINTS = tuple(range(N_TRUNK, N_JOINTS))
#: Colours of the 7 arm joints (the Okabe-Ito colours without yellow).
JOINT_COLORS = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9", "#000000")
#: Styles of the points of the velocity graphs: shades of grey and dashes, so
#: that the ball, drawn solid in its colour from BALL_COLORS, never clashes.
POINT_STYLES = {
    "elbow": dict(color="#9A9A9A", linestyle=":", linewidth=1.6),
    "wrist": dict(color="#5A5A5A", linestyle="-.", linewidth=1.4),
    "hand_end": dict(color="#1A1A1A", linestyle="--", linewidth=1.4),
}
#: Colour of the ball in the velocity graphs when no ball name is given.
DEFAULT_BALL_COLOR = "#D55E00"
#: Chain of the stick figure, proximal to distal.
STICK_POINTS = ("hip", "shoulder", "elbow", "wrist", "hand_end")

#: Release line of the single-motion graphs (solid grey; the per-ball graphs
#: use a dashed line in the ball's colour).
_RELEASE_STYLE = dict(linestyle="-", linewidth=1.0, alpha=0.8)
_BALL_RELEASE_STYLE = dict(linestyle="--", linewidth=1.0, alpha=0.7)


def ball_label(name: str) -> str:
    """Display name of a ball: "japanese_baseball" -> "Japanese baseball"."""
    return name.replace("_", " ").capitalize()


#: Colours given to balls outside Table 2 so far, so a ball keeps its colour in every figure.
_EXTRA_ASSIGNED: dict = {}


def _color(name: str, i: int = 0) -> str:
    """Colour of a ball: its Table 2 colour, else the next of EXTRA_BALL_COLORS on first sight (kept after).

    ``i`` (its position among the plotted balls) is unused; kept for the callers' signature.
    """
    del i
    if name in BALL_COLORS:
        return BALL_COLORS[name]
    if name not in _EXTRA_ASSIGNED:
        _EXTRA_ASSIGNED[name] = EXTRA_BALL_COLORS[len(_EXTRA_ASSIGNED) % len(EXTRA_BALL_COLORS)]
    return _EXTRA_ASSIGNED[name]


def _figure(figsize=(6.4, 4.0), dpi=100, layout="constrained"):
    """A new Figure with an Agg canvas (no pyplot, global backend untouched)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, dpi=dpi, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def _mark_release(ax, release_time, color="0.55", label="release"):
    """Vertical line at the release time [s]."""
    if release_time is not None and np.isfinite(release_time):
        ax.axvline(float(release_time), color=color, label=label, **_RELEASE_STYLE)


def _finish_time_axes(ax, release_time, ylabel, title, **legend):
    """Release line, labels with units, title, grid and legend of a time-series plot."""
    _mark_release(ax, release_time)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(**legend)


def _arm_columns(a, what):
    """(N, 12) or (N, 7) -> the 7 arm columns (N, 7)."""
    a = np.asarray(a, dtype=float)
    if a.ndim != 2 or a.shape[1] not in (N_ARM, N_JOINTS):
        raise ValueError(f"{what}: expected shape (N, {N_JOINTS}) or (N, {N_ARM}), got {a.shape}")
    return a[:, ARM] if a.shape[1] == N_JOINTS else a


def _joint_legend(i):
    return f"θ{i} {JOINT_NAMES[i].replace('_', ' ')}"


def plot_joint_angles(t, q, release_time=None, title="Joint angles"):
    """Graph 1: joint angles theta5..theta11 [deg] against time.

    Args:
      t: times [s] (N,).
      q: joint coordinates [m, rad] (N, 12), or the arm joints only [rad] (N, 7).
      release_time: release [s] (vertical line), or None.
      title: axes title.
    Returns:
      matplotlib Figure.
    """
    t = np.asarray(t, dtype=float)
    arm = np.rad2deg(_arm_columns(q, "q"))
    fig = _figure()
    ax = fig.add_subplot()
    for k, i in enumerate(ARM_JOINTS):
        ax.plot(t, arm[:, k], color=JOINT_COLORS[k], label=_joint_legend(i))
    _finish_time_axes(ax, release_time, "Joint angle [deg]", title, fontsize="x-small", loc="best")
    return fig


def plot_velocities(t, series, release_time=None, title="Velocity", ball=None):
    """Graphs 2, 4-6: speed of the elbow, wrist, hand end and ball [m/s] against time.

    The ball is drawn (in its colour when ``ball`` is given) up to the release;
    after it the held-ball point is not the ball, so it is omitted.

    Args:
      t: times [s] (N,).
      series: dict with ``elbow_speed``, ``wrist_speed``, ``hand_end_speed``,
        ``ball_centre_speed`` [m/s] (N,) (e.g. :func:`jaxpitch.analysis.kinematic_series`).
      release_time: release [s], or None (then the ball is drawn throughout).
      title: axes title.
      ball: ball name for the ball's colour, or None.
    Returns:
      matplotlib Figure.
    """
    t = np.asarray(t, dtype=float)
    fig = _figure()
    ax = fig.add_subplot()
    for p, label in (("elbow", "elbow"), ("wrist", "wrist"), ("hand_end", "end of hand")):
        ax.plot(t, np.asarray(series[f"{p}_speed"]), label=label, **POINT_STYLES[p])
    if "ball_centre_speed" in series:
        s = np.asarray(series["ball_centre_speed"], dtype=float)
        keep = t <= float(release_time) + 1e-12 if release_time is not None else np.ones_like(t, bool)
        color = _color(ball) if ball is not None else DEFAULT_BALL_COLOR
        ax.plot(t[keep], s[keep], color=color, linewidth=2.2, label="ball (until release)")
    _finish_time_axes(ax, release_time, "Speed [m/s]", title, fontsize="small", loc="upper left")
    return fig


def plot_joint_torques(t, tau, release_time=None, title="Joint torque"):
    """Graphs 3, 7-13: joint torques tau5..tau11 [N m] against time.

    Args:
      t: times [s] (N,).
      tau: generalised forces [N, N m] (N, 12), or the arm joints only [N m] (N, 7).
      release_time: release [s], or None.
      title: axes title.
    Returns:
      matplotlib Figure.
    """
    t = np.asarray(t, dtype=float)
    arm = _arm_columns(tau, "tau")
    fig = _figure()
    ax = fig.add_subplot()
    for k, i in enumerate(ARM_JOINTS):
        ax.plot(t, arm[:, k], color=JOINT_COLORS[k], label=f"τ{i} {JOINT_NAMES[i].replace('_', ' ')}")
    ax.axhline(0.0, color="0.6", linewidth=0.6)
    _finish_time_axes(ax, release_time, "Joint torque [N m]", title, fontsize="x-small", loc="best")
    return fig


def _per_ball(t, values, window, release_times, ylabel, title):
    """Shared body of the Graph 14 / 15 plots: one curve per ball in a time window."""
    release_times = release_times or {}
    if window is None:
        rel = [float(v) for v in release_times.values()]
        window = (min(rel) - 0.06, max(rel) + 0.06) if rel else None
    fig = _figure()
    ax = fig.add_subplot()
    for i, (name, y) in enumerate(values.items()):
        tt = np.asarray(t[name] if isinstance(t, dict) else t, dtype=float)
        y = np.asarray(y, dtype=float)
        keep = np.ones_like(tt, bool) if window is None else (tt >= window[0] - 1e-12) & (tt <= window[1] + 1e-12)
        c = _color(name, i)
        ax.plot(tt[keep], y[keep], color=c, label=ball_label(name))
        if name in release_times:
            ax.axvline(float(release_times[name]), color=c, **_BALL_RELEASE_STYLE)
    if window is not None:
        ax.set_xlim(*window)
    ax.set_xlabel("Time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title + (" (dashed: release)" if release_times else ""))
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small", loc="best")
    return fig


def plot_hand_acceleration(t, acc_norms, window=None, release_times=None, title="Acceleration for a hand"):
    """Graph 14: norm of the hand-end acceleration [m/s^2] of every ball on one plot.

    Args:
      t: times [s] (N,), shared, or dict ball -> (N_b,).
      acc_norms: dict ball -> |a_hand_end| [m/s^2] (N,).
      window: (t0, t1) [s] shown (acceleration phase to follow-through), or None
        for (earliest release - 0.06, latest release + 0.06) s.
      release_times: dict ball -> release [s] (dashed line in the ball's colour).
      title: axes title.
    Returns:
      matplotlib Figure.
    """
    return _per_ball(t, acc_norms, window, release_times, "Hand-end acceleration [m/s²]", title)


def plot_hand_jerk(t, jerk_norms, window=None, release_times=None, title="Jerk for a hand"):
    """Graph 15: norm of the hand-end jerk [m/s^3] of every ball on one plot.

    Args: as :func:`plot_hand_acceleration`, with jerk_norms: dict ball -> |j| [m/s^3] (N,).
    Returns: matplotlib Figure.
    """
    return _per_ball(t, jerk_norms, window, release_times, "Hand-end jerk [m/s³]", title)


def _points(d):
    """Positions dict (plain or kinematic_series) -> dict name -> (N, 3) [m]."""
    out = {}
    for name in STICK_POINTS + ("ball_centre",):
        for key in (name, f"{name}_position"):
            if key in d and d[key] is not None:
                out[name] = np.asarray(d[key], dtype=float)
                break
    missing = [n for n in STICK_POINTS if n not in out]
    if missing:
        raise ValueError(f"positions: missing points {missing}; expected keys {STICK_POINTS} (or '<name>_position')")
    return out


def _equal_limits(ax, pts, margin=0.05):
    """Equal scaling of a 3-D axes around the points (M, 3) [m]."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, half = (lo + hi) / 2, (hi - lo).max() / 2 + margin
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_stick_figures(positions, n_instants=12, window=None, t=None, elev=12.0, azim=-140.0,
                       title="Optimised pitching motion"):
    """Figure 4: 3-D stick figures (hip-shoulder-elbow-wrist-hand end) with the hand trajectory.

    One subplot per ball; the stick figures at ``n_instants`` evenly spaced
    samples (lighter = earlier) in the ball's colour, the whole hand-end
    trajectory as a black curve; equal axis scaling, viewed from behind and to
    the side of the thrower (world x towards the target).

    Args:
      positions: dict ball -> positions dict (module docstring), each (N, 3) [m].
      n_instants: number of instants drawn per ball.
      window: (t0, t1) [s] of the instants (needs ``t``), or None for all samples.
      t: times [s] (N,), or None (then taken from a kinematic_series ``t`` or sample numbers).
      elev, azim: view angles [deg].
      title: figure title.
    Returns:
      matplotlib Figure.
    """
    names = list(positions)
    ncol = min(4, len(names))
    nrow = -(-len(names) // ncol)
    fig = _figure(figsize=(3.2 * ncol, 3.4 * nrow))
    for k, name in enumerate(names):
        d = positions[name]
        pts = _points(d)
        n = pts["hip"].shape[0]
        tt = np.asarray(t if t is not None else d.get("t", np.arange(n)), dtype=float)
        sel = np.arange(n) if window is None else np.flatnonzero((tt >= window[0]) & (tt <= window[1]))
        idx = sel[np.linspace(0, sel.size - 1, max(1, min(n_instants, sel.size))).round().astype(int)]
        ax = fig.add_subplot(nrow, ncol, k + 1, projection="3d")
        c = _color(name, k)
        for j, i in enumerate(idx):
            chain = np.stack([pts[p][i] for p in STICK_POINTS])
            alpha = 0.25 + 0.75 * (j + 1) / idx.size
            ax.plot(chain[:, 0], chain[:, 1], chain[:, 2], "-o", color=c, alpha=alpha, markersize=2, linewidth=1.2)
        hand = pts["hand_end"]
        ax.plot(hand[:, 0], hand[:, 1], hand[:, 2], color="black", linewidth=0.9, label="hand trajectory")
        _equal_limits(ax, np.concatenate([pts[p] for p in STICK_POINTS]))
        ax.view_init(elev=elev, azim=azim)
        ax.set_xlabel("x [m]", fontsize="small", labelpad=-6)
        ax.set_ylabel("y [m]", fontsize="small", labelpad=-6)
        ax.zaxis.set_rotate_label(False)
        ax.set_zlabel("z [m]", fontsize="small", labelpad=-6)
        ax.tick_params(labelsize="xx-small", pad=-2)
        ax.set_title(ball_label(name), color=c if c != "#000000" else "black")
    fig.suptitle(title)
    return fig


def save_figure(fig, path) -> str:
    """Write a figure atomically (temporary file in the same folder, then os.replace) and close it.

    Args:
      fig: matplotlib Figure.
      path: output file; the format comes from its suffix (png, pdf, svg, ...).
    Returns:
      the path written (str).
    """
    ext = os.path.splitext(os.fspath(path))[1]
    fmt = ext.lstrip(".").lower() or "png"
    try:
        return atomic_write_with(path, lambda tmp: fig.savefig(tmp, format=fmt), ext)
    finally:
        _close(fig)


def _close(fig):
    """Release a figure (and pyplot's reference, if pyplot manages it)."""
    if getattr(fig.canvas, "manager", None) is not None:
        import matplotlib.pyplot as plt

        plt.close(fig)
    fig.clear()


def animate(motions_points, flights, path, fps=20, max_frames=120, dpi=60, release_times=None) -> str:
    """Write an animated GIF of the motions with each ball in flight after release.

    Side view (world x-z plane, x towards the target), one panel per ball: the
    stick figure hip-shoulder-elbow-wrist-hand end, the ball held until release,
    then the ball on its flight path (its trail dotted). All balls share one
    clock; frames are at most ``max_frames`` uniform instants (positions
    interpolated linearly in time), from the start of the motions to the end of
    the longest motion, or later while a ball is still in flight inside its
    panel. The static background (axes, ticks, labels) is drawn once on the
    Agg canvas and each frame only redraws the moving artists (blitting); the
    frames are written with Pillow, the library behind
    matplotlib.animation.PillowWriter (whose full redraw per frame took ~1 s a
    frame for 8 panels; this takes ~3 s for 120 frames). The GIF is written
    atomically.

    Args:
      motions_points: dict ball -> positions dict (module docstring) with also
        ``t`` [s] (N,) and the release as ``release`` (dict with ``time`` [s])
        or ``release_time`` [s] (a kinematic_series dict has both ``t`` and ``release``).
      flights: dict ball -> (t_flight [s] (M,) from the release, p [m] (M, 3));
        a ball without an entry is drawn held throughout.
      path: output .gif file.
      fps: frames per second of the GIF.
      max_frames: maximum number of frames.
      dpi: resolution [dots per inch].
      release_times: optional dict ball -> release [s], overriding the dicts.
    Returns:
      the path written (str).
    """
    names = list(motions_points)
    release_times = dict(release_times or {})
    data = {}
    for name in names:
        d = motions_points[name]
        pts = _points(d)
        tt = np.asarray(d["t"], dtype=float)
        if name in release_times:
            t_rel = float(release_times[name])
        elif "release_time" in d:
            t_rel = float(d["release_time"])
        elif isinstance(d.get("release"), dict):
            t_rel = float(d["release"]["time"])
        else:
            t_rel = np.inf
        ft, fp = (None, None)
        if name in flights and np.isfinite(t_rel):
            ft, fp = (np.asarray(a, dtype=float) for a in flights[name])
        data[name] = (tt, pts, t_rel, ft, fp)
    ncol = min(4, len(names))
    nrow = -(-len(names) // ncol)
    limits = {}
    for name in names:
        arm = np.concatenate([data[name][1][p] for p in STICK_POINTS])
        lo, hi = arm.min(axis=0), arm.max(axis=0)
        limits[name] = ((lo[0] - 0.3, hi[0] + 1.5), (min(lo[2], 0.0) - 0.1, hi[2] + 0.4))

    def shown_until(name):
        """End of the motion, or of the flight while the ball is still inside its panel."""
        tt, _, t_rel, ft, fp = data[name]
        if ft is None:
            return tt[-1]
        (x0, x1), (z0, z1) = limits[name]
        inside = (fp[:, 0] >= x0) & (fp[:, 0] <= x1) & (fp[:, 2] >= z0) & (fp[:, 2] <= z1)
        out = np.flatnonzero(~inside)
        t_out = ft[out[0]] if out.size else ft[-1]
        return max(tt[-1], t_rel + t_out)

    t0 = min(v[0][0] for v in data.values())
    t1 = max(shown_until(n) for n in names)
    frames = np.linspace(t0, t1, int(max(2, max_frames)))

    def interp(tq, ts, ys):
        return np.stack([np.interp(tq, ts, ys[:, j]) for j in range(ys.shape[1])], axis=-1)

    aspect = max((z[1] - z[0]) / (x[1] - x[0]) for x, z in limits.values())
    panel_w = 2.8
    fig = _figure(figsize=(panel_w * ncol, (panel_w * aspect + 0.7) * nrow), dpi=dpi, layout="compressed")
    artists = {}
    for k, name in enumerate(names):
        tt, pts, t_rel, ft, fp = data[name]
        ax = fig.add_subplot(nrow, ncol, k + 1)
        ax.set_xlim(*limits[name][0])
        ax.set_ylim(*limits[name][1])
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]", fontsize="x-small")
        ax.set_ylabel("z [m]", fontsize="x-small")
        ax.tick_params(labelsize="xx-small")
        c = _color(name, k)
        ax.set_title(ball_label(name), fontsize="small", color=c if c != "#000000" else "black")
        (stick,) = ax.plot([], [], "-o", color=c, markersize=2, linewidth=1.5)
        (ballm,) = ax.plot([], [], "o", color=c, markeredgecolor="black", markersize=5)
        (trail,) = ax.plot([], [], ":", color=c, linewidth=1.0)
        artists[name] = (stick, ballm, trail)
    clock = fig.text(0.01, 0.01, "", fontsize="x-small")

    def update(f):
        tq = frames[f]
        out = [clock]
        clock.set_text(f"t = {tq:.3f} s")
        for name in names:
            tt, pts, t_rel, ft, fp = data[name]
            stick, ballm, trail = artists[name]
            chain = np.stack([interp(tq, tt, pts[p]) for p in STICK_POINTS])
            stick.set_data(chain[:, 0], chain[:, 2])
            if ft is not None and tq > t_rel:
                s = min(tq - t_rel, ft[-1])
                b = interp(s, ft, fp)
                seen = ft <= s
                trail.set_data(np.append(fp[seen, 0], b[0]), np.append(fp[seen, 2], b[2]))
            else:
                b = interp(tq, tt, pts["ball_centre"]) if "ball_centre" in pts else chain[-1]
                trail.set_data([], [])
            ballm.set_data([b[0]], [b[2]])
            out += [stick, ballm, trail]
        return out

    def write(tmp):
        from PIL import Image

        canvas = fig.canvas
        for name in names:  # empty artists for the static background
            for a in artists[name]:
                a.set_data([], [])
        clock.set_text("")
        canvas.draw()
        fig.set_layout_engine("none")  # keep the layout of the first draw
        background = canvas.copy_from_bbox(fig.bbox)
        images = []
        for f in range(frames.size):
            canvas.restore_region(background)
            for a in update(f):
                a.axes.draw_artist(a) if a.axes is not None else fig.draw_artist(a)
            rgba = np.asarray(canvas.buffer_rgba())
            images.append(Image.fromarray(rgba[..., :3].copy()).quantize(colors=64, dither=Image.Dither.NONE))
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(1, round(1000 / fps)), loop=0)

    try:
        return atomic_write_with(path, write, ".gif")
    finally:
        _close(fig)
