"""Tests of jaxpitch.plotting: labelled figures for a paper, atomic PNG/PDF/SVG writing, the animations."""

import os
import re
import warnings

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
    assert len(fig.legends) == 1 and ax.get_legend() is None  # one legend, the figure's, outside the axes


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


# --- figures for a paper: resolution, sizes, fonts, legends, units, nothing cut -------------------------

LONG = "NOT CONVERGED: max_iterations"


def _figures():
    """One figure of every kind, with the longest titles the main job gives them."""
    q = np.zeros((N, 12)) + np.linspace(0, 1, N)[:, None]
    acc = {n: np.linspace(0, 1, N) * (k + 1) for k, n in enumerate(presets.BALL_ORDER)}
    rel = {n: REL + 0.002 * k for k, n in enumerate(presets.BALL_ORDER)}
    return {
        "joint_angles": pl.plot_joint_angles(T, q, REL, f"Joint angle (Japanese baseball, {LONG})"),
        "velocity": pl.plot_velocities(T, _series(), REL, f"Velocity (American football, {LONG})", ball="baseball"),
        "joint_torque": pl.plot_joint_torques(T, np.ones((N, 12)), REL, f"Joint torque (Japanese baseball, {LONG})"),
        "hand_acceleration": pl.plot_hand_acceleration(T, acc, release_times=rel),
        "hand_jerk": pl.plot_hand_jerk(T, acc, release_times=rel),
        "figure4": pl.plot_stick_figures({n: _positions(0.05 * k) for k, n in enumerate(presets.BALL_ORDER)},
                                         title="Optimised pitching motion (NOT CONVERGED: " + ", ".join(
                                             presets.BALL_ORDER[:4]) + ")"),
    }


def _drawn(fig):
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def test_figures_are_saved_at_dpi_in_paper_sizes(tmp_path):
    from PIL import Image

    assert pl.DPI >= 200
    for name, fig in _figures().items():
        w_in, h_in = fig.get_size_inches()
        # a column (3.5 in) for the graphs, a page (7 in) for Figure 4
        assert w_in == pytest.approx(pl.PAGE_WIDTH if name == "figure4" else pl.COLUMN_WIDTH), name
        path = pl.save_figure(fig, tmp_path / f"{name}.png")
        with Image.open(path) as im:
            assert im.size == (round(w_in * pl.DPI), round(h_in * pl.DPI)), name  # not cropped, not scaled
            assert im.info["dpi"] == pytest.approx((pl.DPI, pl.DPI), abs=0.01), name
    with Image.open(tmp_path / "velocity.png") as im:
        assert im.width == 700
    with Image.open(tmp_path / "figure4.png") as im:
        assert im.width == 1400


def test_every_text_is_readable_at_the_printed_size():
    from matplotlib.text import Text

    for name, fig in _figures().items():
        _drawn(fig)
        texts = [t for t in fig.findobj(Text) if t.get_visible() and t.get_text().strip()]
        assert len(texts) > 10, name
        small = sorted({(t.get_text(), t.get_fontsize()) for t in texts if t.get_fontsize() < pl.SMALL_FONT_SIZE})
        assert small == [], (name, small[:5])
    assert pl.SMALL_FONT_SIZE >= 7.0


def test_legends_lie_outside_the_data():
    for name, fig in _figures().items():
        r = _drawn(fig)
        assert len(fig.legends) == 1, name
        leg = fig.legends[0].get_window_extent(r)
        for ax in fig.axes:
            assert ax.get_legend() is None, name
            assert not leg.overlaps(ax.get_window_extent(r)), (name, leg, ax.get_window_extent(r))


def test_every_axis_names_its_unit_in_brackets():
    unit = re.compile(r"\S.*\[[^\]]+\]$")
    for name, fig in _figures().items():
        for ax in fig.axes:
            labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel") else [])
            for label in labels:
                assert unit.match(label), (name, label)
    fig = _figures()["figure4"]
    assert [ax.get_zlabel() for ax in fig.axes] == ["z [m]"] * len(presets.BALL_ORDER)


@pytest.mark.parametrize("n_balls", [1, 2, 4, 8, 9])
def test_no_text_is_cut_off_in_figure_4(n_balls):
    names = list(presets.BALL_ORDER) + ["ninth_ball"]
    pos = {names[k]: _positions(0.05 * k) for k in range(n_balls)}
    fig = pl.plot_stick_figures(pos, title="Optimised pitching motion (NOT CONVERGED: " + ", ".join(names[:n_balls])
                                + ")")
    r = _drawn(fig)
    width, height = fig.bbox.width, fig.bbox.height
    boxes = [("figure", fig.get_tightbbox(r).transformed(fig.dpi_scale_trans))]
    boxes += [(ax.get_title(), ax.get_tightbbox(r)) for ax in fig.axes]
    for what, b in boxes:  # every axes with its tick and axis labels, the titles, the legend
        assert b.x0 >= -0.5 and b.y0 >= -0.5 and b.x1 <= width + 0.5 and b.y1 <= height + 0.5, (what, b, width, height)
    # each ball's panel is readable on its own: its tick and axis labels and its title run into no other panel's
    from matplotlib.transforms import Bbox

    labels = [Bbox.union([a.get_tightbbox(r) for a in (ax.xaxis, ax.yaxis, ax.zaxis)] + [ax.title.get_window_extent(r)])
              for ax in fig.axes]
    for i in range(len(labels)):
        for j in range(i):
            a, b = labels[i].expanded(1.0, 1.0), labels[j]
            overlap = min(a.x1, b.x1) - max(a.x0, b.x0) > 1.0 and min(a.y1, b.y1) - max(a.y0, b.y0) > 1.0
            assert not overlap, (fig.axes[i].get_title(), fig.axes[j].get_title(), labels[i], labels[j])
    for ax in fig.axes:
        assert ax.title.get_fontsize() >= pl.FONT_SIZE
        for label in ax.xaxis.get_ticklabels() + ax.yaxis.get_ticklabels() + ax.zaxis.get_ticklabels():
            assert label.get_fontsize() >= pl.SMALL_FONT_SIZE


def test_long_titles_are_wrapped_inside_the_figure():
    fig = pl.plot_joint_angles(T, np.zeros((N, 7)), REL, "Joint angle (American football, NOT CONVERGED: "
                               "max_iterations, and a long note that could never fit on one line of a column)")
    r = _drawn(fig)
    title = fig.axes[0].title
    assert "\n" in title.get_text()
    b = title.get_window_extent(r)
    assert b.x0 >= 0 and b.x1 <= fig.bbox.width


# --- colours: distinct for any number of balls -------------------------------------------------------


def test_thirty_extra_balls_get_thirty_distinct_colours(monkeypatch):
    monkeypatch.setattr(pl, "_EXTRA_ASSIGNED", {})  # as in a fresh process
    names = [f"extra_ball_{k}" for k in range(30)]
    colours = [pl.ball_color(n) for n in names]
    assert len(set(colours)) == 30
    assert colours[:len(pl.EXTRA_BALL_COLORS)] == list(pl.EXTRA_BALL_COLORS)  # Tol's colours first
    table2 = set(pl.BALL_COLORS.values())
    greys = {st["color"] for st in pl.POINT_STYLES.values()}
    assert not set(colours) & (table2 | greys)
    assert all(re.fullmatch(r"#[0-9A-F]{6}", c) for c in colours)
    assert [pl.ball_color(n) for n in names] == colours  # kept in every later figure
    assert [pl._color(n, 7) for n in names] == colours
    # the generated ones are far apart from every other ball colour, for normal and dichromat vision
    rgb = np.array([pl._hex_rgb(c) for c in colours + sorted(table2)])
    views = pl._views(rgb)  # (4, n, 3) OKLab
    d = np.linalg.norm(views[:, :, None] - views[:, None], axis=-1)
    for i in range(len(pl.EXTRA_BALL_COLORS), 30):
        others = [j for j in range(rgb.shape[0]) if j != i]
        assert d[0, i, others].min() > 0.05, (colours[i], d[0, i, others].min())  # normal vision
        assert d[:, i, others].min() > 0.03, (colours[i], d[:, i, others].min())  # every vision
    # a 9th ball beyond Table 2 in a figure gets its own colour
    fig = pl.plot_hand_acceleration(T, {n: np.ones(N) for n in list(presets.BALL_ORDER) + ["extra_ball_0"]})
    drawn = [ln.get_color() for ln in fig.axes[0].get_lines()]
    assert len(set(drawn)) == 9 and drawn[-1] == colours[0]


def test_generated_colours_never_repeat_for_many_balls(monkeypatch):
    monkeypatch.setattr(pl, "_EXTRA_ASSIGNED", {})
    colours = [pl.ball_color(f"b{k}") for k in range(300)]
    assert len(set(colours)) == 300 and not set(colours) & set(pl.BALL_COLORS.values())


# --- writing PNG, PDF, SVG -------------------------------------------------------------------------------


def test_save_figure_formats_writes_png_pdf_svg_atomically(tmp_path):
    fig = pl.plot_velocities(T, _series(), REL, "Velocity")
    out = tmp_path / "velocity_baseball.png"
    paths = pl.save_figure_formats(fig, out, formats=("svg", "PDF", "png"))
    assert paths == [str(tmp_path / f"velocity_baseball.{e}") for e in ("png", "pdf", "svg")]
    assert (tmp_path / "velocity_baseball.png").read_bytes()[:8] == PNG_SIGNATURE
    assert (tmp_path / "velocity_baseball.pdf").read_bytes()[:5] == b"%PDF-"
    svg = (tmp_path / "velocity_baseball.svg").read_text()
    assert "<svg" in svg[:1000] and "</svg>" in svg[-100:]
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(p) for p in paths)  # no temporaries
    # PNG always, the default PNG only, "png,pdf" as a string
    assert pl.save_figure_formats(pl.plot_velocities(T, _series()), tmp_path / "a.png", ("pdf",)) == [
        str(tmp_path / "a.png"), str(tmp_path / "a.pdf")]
    assert pl.save_figure_formats(pl.plot_velocities(T, _series()), tmp_path / "b.png") == [str(tmp_path / "b.png")]
    assert pl.figure_formats("png,pdf") == ("png", "pdf") and pl.figure_formats(None) == ("png",)
    with pytest.raises(ValueError, match="eps"):
        pl.figure_formats(("png", "eps"))


# --- the 3-D animation -----------------------------------------------------------------------------------


def _flights(pos):
    tf = np.linspace(0.0, 0.5, 20)
    out = {}
    for name, d in pos.items():
        i = int(np.searchsorted(T, REL))
        out[name] = (tf, d["ball_centre"][i] + tf[:, None] * np.array([36.0, 0.0, -2.0]))
    return out


@pytest.fixture
def kept_figures(monkeypatch):
    """The figures plotting closes, recorded before they are cleared."""
    kept = []
    close = pl._close

    def keep(fig):
        kept.append((fig, [(ax.name, ax._focal_length, ax.get_xlim3d(), [ln.get_data_3d() for ln in ax.lines])
                           for ax in fig.axes]))
        close(fig)

    monkeypatch.setattr(pl, "_close", keep)
    return kept


def test_animate_3d_writes_a_wide_gif_with_the_ball_in_flight(tmp_path, kept_figures):
    from PIL import Image

    pos = {"baseball": _positions(), "handball": _positions(0.2), "custom_ball": _positions(0.4)}
    flights = _flights(pos)
    out = tmp_path / "animation.gif"
    assert pl.animate_3d(pos, flights, out, max_frames=16) == [str(out)]
    assert out.read_bytes()[:6] == GIF_SIGNATURE
    assert os.listdir(tmp_path) == ["animation.gif"]
    with Image.open(out) as im:
        assert im.width >= 960 and im.width == pl.ANIMATION_WIDTH_PX
        assert im.n_frames == 16
        assert im.info["duration"] == pytest.approx(1000 / 12, abs=10)  # GIF: centiseconds
    assert out.stat().st_size < 3_000_000
    # one perspective 3-D panel per ball; the last frame shows the ball at the end of its flight, in view
    (fig, panels), = kept_figures
    assert [p[0] for p in panels] == ["3d"] * 3
    for (name, focal, xlim, lines), ball in zip(panels, pos):
        assert np.isfinite(focal), "perspective projection"
        path_line, stick, trail, ball_marker = lines[:4]
        end = flights[ball][1][-1]
        assert np.allclose(np.ravel(ball_marker), end)
        assert xlim[0] <= end[0] <= xlim[1]  # the camera widened to follow the ball
        assert np.asarray(trail).shape[1] > 10  # its flight path so far
    assert pl.ANIMATION_MAX_FRAMES <= 60


def test_animate_3d_frames_are_limited_and_default_gif_is_small(tmp_path):
    from PIL import Image

    pos = {"baseball": _positions()}
    out = pl.animate_3d(pos, _flights(pos), tmp_path / "a.gif", width_px=960)[0]
    with Image.open(out) as im:
        assert im.n_frames == pl.ANIMATION_MAX_FRAMES and im.width == 960
    held = pl.animate_3d({"baseball": {k: v for k, v in _positions().items() if k != "release_time"}}, {},
                         tmp_path / "held.gif", max_frames=5)  # no release: the ball is held throughout
    with Image.open(held[0]) as im:
        assert im.n_frames == 5


@pytest.mark.skipif(not pl.ffmpeg_available(), reason="ffmpeg is not installed (matplotlib finds no 'ffmpeg'): "
                    "the MP4 writer cannot run here")
def test_animate_3d_writes_an_mp4_when_ffmpeg_is_present(tmp_path):
    pos = {"baseball": _positions(), "golf": _positions(0.1)}
    out = tmp_path / "animation.gif"
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no warning when ffmpeg is there
        paths = pl.animate_3d(pos, _flights(pos), out, max_frames=12, mp4=True)
    assert paths == [str(out), str(tmp_path / "animation.mp4")]
    data = (tmp_path / "animation.mp4").read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 5000
    assert sorted(os.listdir(tmp_path)) == ["animation.gif", "animation.mp4"]


def test_animate_3d_without_ffmpeg_writes_the_gif_and_warns(tmp_path, monkeypatch):
    monkeypatch.setattr(pl, "ffmpeg_available", lambda: False)
    pos = {"baseball": _positions()}
    with pytest.warns(RuntimeWarning, match="ffmpeg"):
        paths = pl.animate_3d(pos, _flights(pos), tmp_path / "animation.gif", max_frames=4, mp4=True)
    assert paths == [str(tmp_path / "animation.gif")] and os.listdir(tmp_path) == ["animation.gif"]


def test_animation_mode_accepts_the_old_booleans():
    assert pl.animation_mode(True) == "gif" and pl.animation_mode(False) == "none" and pl.animation_mode(None) == "none"
    assert [pl.animation_mode(m) for m in ("gif", "MP4", "none")] == ["gif", "mp4", "none"]
    with pytest.raises(ValueError, match="avi"):
        pl.animation_mode("avi")


# --- report.write_figures: formats, animation modes, stale files ------------------------------------------


def _report(names):
    """The parts of a report.SweepReport that write_figures reads, from the toy arm."""
    import types

    series, rows, flights = {}, {}, {}
    for k, n in enumerate(names):
        p = _positions(0.1 * k)
        s = {"t": T, "release": {"time": REL}}
        s.update({f"{name}_position": p[name] for name in pl.STICK_POINTS + ("ball_centre",)})
        s.update(_series())
        s["hand_end_acceleration_norm"] = np.linspace(0, 1, N)
        s["hand_end_jerk_norm"] = np.linspace(1, 0, N)
        series[n], rows[n] = s, {"release_time": REL}
        flights[n] = _flights({n: p})[n] + (0.5, 30.0)
    return types.SimpleNamespace(
        t=T, names=list(names), series=series, rows=rows, flights=flights,
        solver={n: {"verified": True, "status": "converged"} for n in names},
        res={"q": np.zeros((len(names), N, 12))}, taus={n: np.ones((N, 12)) for n in names}, unconverged=[])


def test_write_figures_writes_every_format_and_keeps_the_boolean_animation(tmp_path):
    from jaxpitch import report

    rep = _report(["golf"])
    # 4 frames: the animation's length is test_animate_3d_frames_are_limited_and_default_gif_is_small's (60 cost ~4 s)
    files = report.write_figures(rep, str(tmp_path), animation=True, formats=("png", "pdf", "svg"), animation_frames=4)
    stems = ["joint_angles_golf", "velocity_golf", "joint_torque_golf"] + list(report.FIGURES)
    expected = [f"{s}.{e}" for s in stems for e in ("png", "pdf", "svg")] + ["animation.gif"]
    assert [os.path.basename(f) for f in files] == expected
    assert sorted(os.listdir(tmp_path)) == sorted(expected)  # every file written is returned, nothing else
    none = report.write_figures(rep, str(tmp_path / "b"), animation="none")
    assert [os.path.basename(f) for f in none] == [f"{s}.png" for s in stems]
    with pytest.raises(ValueError, match="animation"):
        report.write_figures(rep, str(tmp_path / "c"), animation="avi")


def test_stale_pdf_svg_and_mp4_are_removed(tmp_path):
    from jaxpitch import report

    old = ["joint_angles_tennis.pdf", "velocity_tennis.svg", "joint_angles_golf.pdf", "joint_angles_golf.svg",
           "hand_jerk.pdf", "figure4_stick_figures.svg", "animation.mp4", "joint_angles_golf.png"]
    for name in old:
        (tmp_path / name).write_bytes(b"x")
    # a dropped ball's PDF / SVG go whatever the formats; PNG-only run: every PDF / SVG (they hold an earlier motion)
    gone = report.remove_stale_outputs(str(tmp_path), ["golf"], formats=("png", "pdf"), animation="mp4")
    assert gone == sorted(["joint_angles_tennis.pdf", "velocity_tennis.svg", "joint_angles_golf.svg",
                           "figure4_stick_figures.svg"])
    gone = report.remove_stale_outputs(str(tmp_path), ["golf"], formats=("png",), animation="gif")
    assert gone == sorted(["joint_angles_golf.pdf", "hand_jerk.pdf", "animation.mp4"])
    assert os.listdir(tmp_path) == ["joint_angles_golf.png"]
    assert report.remove_stale_outputs(str(tmp_path), ["golf"]) == []  # without formats: dropped balls only
