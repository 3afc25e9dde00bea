"""Tests of jaxpitch.plotting: labelled figures, atomic PNG writing, the GIF writer."""

import os

import numpy as np
import pytest

from jaxpitch import plotting as pl
from jaxpitch import presets

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
GIF_SIGNATURE = b"GIF89a"

N = 60
T = np.linspace(0.0, 0.86, N)
REL = 0.65


def _series():
    s = {"t": T}
    for k, p in enumerate(("elbow", "wrist", "hand_end", "ball_centre")):
        s[f"{p}_speed"] = (10 + 8 * k) * np.exp(-((T - 0.65) / 0.05) ** 2)
    return s


def _positions(shift=0.0):
    """A toy arm swinging in the x-z plane, (N, 3) per point [m]."""
    ang = np.linspace(-2.0, 1.0, N)
    hip = np.tile([0.0 + shift, 0.0, 0.9], (N, 1))
    sh = hip + [0.0, -0.4, 0.5]

    def arc(r):
        return sh + r * np.stack([np.sin(ang), np.zeros(N), np.cos(ang)], axis=1)

    return {"t": T, "hip": hip, "shoulder": sh, "elbow": arc(0.28), "wrist": arc(0.55), "hand_end": arc(0.74),
            "ball_centre": arc(0.70), "release_time": REL}


def _units(fig, x_unit, y_unit):
    ax = fig.axes[0]
    assert x_unit in ax.get_xlabel(), ax.get_xlabel()
    assert y_unit in ax.get_ylabel(), ax.get_ylabel()
    assert ax.get_legend() is not None


#: Smallest RGB distance (0-255 per channel) between a ball's colour and a point's grey.
MIN_COLOUR_DISTANCE = 40.0


def test_ball_colors_cover_ball_order_and_are_distinct():
    assert tuple(pl.BALL_COLORS) == presets.BALL_ORDER
    assert len(set(pl.BALL_COLORS.values())) == len(presets.BALL_ORDER)
    # no ball's colour is close to the greys of the velocity graphs' points (the basketball's grey
    # was 24 RGB units from the elbow's)
    def rgb(c):
        return np.array([int(c[k:k + 2], 16) for k in (1, 3, 5)], float)

    for ball, c in pl.BALL_COLORS.items():
        for point, st in pl.POINT_STYLES.items():
            assert np.linalg.norm(rgb(c) - rgb(st["color"])) > MIN_COLOUR_DISTANCE, (ball, point)
    # balls beyond Table 2 get colours of their own, the same in every figure
    extra = [pl._color(f"custom{k}", 0) for k in range(3)]
    assert len(set(extra)) == 3 and not set(extra) & set(pl.BALL_COLORS.values())
    assert pl._color("custom1", 5) == extra[1]


def test_time_series_plots_are_labelled_with_units():
    from matplotlib.figure import Figure

    q = np.zeros((N, 12)) + np.linspace(0, 1, N)[:, None]
    fig = pl.plot_joint_angles(T, q, REL, "Joint angle (baseball)")
    assert isinstance(fig, Figure)
    _units(fig, "[s]", "[deg]")
    assert len(fig.axes[0].get_lines()) == 7 + 1  # 7 joints + release line
    assert fig.axes[0].get_lines()[-1].get_xdata()[0] == REL
    _units(pl.plot_velocities(T, _series(), REL, "Velocity (baseball)", ball="baseball"), "[s]", "[m/s]")
    _units(pl.plot_joint_torques(T, np.ones((N, 12)), REL, "Joint torque"), "[s]", "[N m]")
    _units(pl.plot_joint_torques(T, np.ones((N, 7)), None, "Joint torque"), "[s]", "[N m]")
    with pytest.raises(ValueError, match="tau"):
        pl.plot_joint_torques(T, np.ones((N, 5)), REL, "bad")


def test_per_ball_plots_use_ball_colours_and_window():
    acc = {"baseball": np.linspace(0, 1, N), "basketball": np.linspace(1, 0, N)}
    rel = {"baseball": 0.65, "basketball": 0.66}
    fig = pl.plot_hand_acceleration(T, acc, (0.59, 0.72), rel)
    _units(fig, "[s]", "[m/s")
    ax = fig.axes[0]
    assert ax.get_xlim() == pytest.approx((0.59, 0.72))
    colours = [ln.get_color() for ln in ax.get_lines()]
    assert pl.BALL_COLORS["baseball"] in colours and pl.BALL_COLORS["basketball"] in colours
    fig = pl.plot_hand_jerk({"baseball": T, "basketball": T}, acc, None, rel)
    _units(fig, "[s]", "[m/s")
    assert "s³" in fig.axes[0].get_ylabel()
    assert fig.axes[0].get_xlim() == pytest.approx((0.65 - 0.06, 0.66 + 0.06))


def test_stick_figures_one_3d_subplot_per_ball():
    fig = pl.plot_stick_figures({"baseball": _positions(), "golf": _positions(0.1)}, n_instants=5)
    assert len(fig.axes) == 2
    for ax in fig.axes:
        assert "[m]" in ax.get_xlabel() and "[m]" in ax.get_ylabel() and "[m]" in ax.get_zlabel()
        spans = [np.diff(lim)[0] for lim in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]
        assert spans == pytest.approx([spans[0]] * 3)  # equal scaling
    with pytest.raises(ValueError, match="missing"):
        pl.plot_stick_figures({"baseball": {"hip": np.zeros((N, 3))}})


def test_save_figure_writes_png_atomically(tmp_path):
    fig = pl.plot_velocities(T, _series(), REL, "Velocity")
    out = tmp_path / "sub" / "graph2.png"
    assert pl.save_figure(fig, out) == str(out)
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE and len(data) > 1000
    assert os.listdir(out.parent) == ["graph2.png"]  # no temporary file left
    # Overwriting replaces the file in one step.
    pl.save_figure(pl.plot_joint_torques(T, np.ones((N, 7)), REL, "tau"), out)
    assert out.read_bytes()[:8] == PNG_SIGNATURE and os.listdir(out.parent) == ["graph2.png"]


def test_save_figure_failure_leaves_no_temp_file(tmp_path):
    fig = pl.plot_velocities(T, _series(), REL, "Velocity")
    with pytest.raises(ValueError):
        pl.save_figure(fig, tmp_path / "graph.not_a_format")
    assert os.listdir(tmp_path) == []


def test_animate_writes_small_gif(tmp_path):
    idx = 10
    pos = {"baseball": _positions(), "handball": _positions(0.2)}
    tf = np.linspace(0.0, 0.5, 20)
    flights = {}
    for name, d in pos.items():
        i = int(np.searchsorted(T, REL))
        p0, v0 = d["ball_centre"][i], np.array([30.0, 0.0, 0.0])
        flights[name] = (tf, p0 + tf[:, None] * v0)
    out = tmp_path / "motion.gif"
    assert pl.animate(pos, flights, out, fps=10, max_frames=idx, dpi=40) == str(out)
    data = out.read_bytes()
    assert data[:6] == GIF_SIGNATURE and len(data) > 100
    assert os.listdir(tmp_path) == ["motion.gif"]
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == idx
