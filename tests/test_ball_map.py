"""The ball map (jaxpitch.ballmap, python -m experiments.ball_map): grid, boundary, resume, figures, CLI errors.

Optimiser settings are the job's --quick (a 2 x 2 grid, 6 B-splines, 3 BFGS iterations, 1 outer
iteration: nothing converges, which the statuses must say). They equal tests/test_robustness.py's
TINY settings on 2 balls, so the module shares that module's xdist worker and its compiled
optimiser step (one compile for both modules).
"""

import math
import os
import struct
import subprocess
import sys

import numpy as np
import pytest

from jaxpitch import ballmap
from jaxpitch.jobs import ball_map as job

#: Same worker as tests/test_robustness.py: the same compiled sweep step (module docstring).
pytestmark = pytest.mark.xdist_group("robustness")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PNG = b"\x89PNG\r\n\x1a\n"
#: Boundary radius of a margin exactly linear in log(radius): recovered to rounding [-] (relative).
EXACT_RTOL = 1e-12
#: A 2 x 2 grid spanning the default ranges' ends [kg], [m].
MASSES = np.array([0.05, 0.6])
RADII = np.array([0.025, 0.11])


class _Killed(Exception):
    pass


def _quick_config():
    from jaxpitch.jobs.sweep_balls import config_of

    return config_of(job.QUICK)


@pytest.fixture(scope="module")
def inputs():
    from jaxpitch.model import default_arm
    from jaxpitch.motion import default_motion

    arm = default_arm()
    return arm, default_motion(arm), _quick_config()


@pytest.fixture(scope="module")
def full_map(inputs, tmp_path_factory):
    """The 2 x 2 map run without interruption (compiles the sweep step once for the module)."""
    arm, motion, cfg = inputs
    out = tmp_path_factory.mktemp("ballmap_full")
    return ballmap.optimised_map(arm, motion, MASSES, RADII, cfg, out_dir=out, progress=None)


# --------------------------------------------------------------------------- boundary interpolation


def _synthetic(masses, radii, r0, slope=12.0):
    """margin = slope * log(r / r0(m)) [m/s]: zero exactly at r = r0(m)."""
    return slope * np.log(radii[None, :] / r0(masses)[:, None])


def _rows_of(field, status="converged"):
    return [dict(mass_index=i, radius_index=j, status=status, release_margin_mps=float(field[i, j]))
            for i in range(field.shape[0]) for j in range(field.shape[1])]


def test_boundary_radius_recovers_a_known_zero_contour():
    masses = ballmap.log_grid(0.04, 0.7, 6)
    radii = ballmap.log_grid(0.02, 0.12, 8)
    r0 = lambda m: 0.05 * (m / 0.14) ** 0.3  # noqa: E731 - between 0.034 and 0.081 m: inside the grid
    field = _synthetic(masses, radii, r0)
    r_star, n_cross, status = ballmap.boundary_radius(radii, field)
    np.testing.assert_allclose(r_star, r0(masses), rtol=EXACT_RTOL)
    assert list(n_cross) == [1] * 6 and status == ["crossing"] * 6
    *_, (lo, hi, jump) = ballmap.boundary_radius(radii, field, brackets=True)
    assert np.all((lo < r0(masses)) & (r0(masses) < hi))
    np.testing.assert_allclose(hi / lo, radii[1] / radii[0], rtol=EXACT_RTOL)  # neighbouring grid radii
    np.testing.assert_allclose(jump, 12.0 * np.log(hi / lo), rtol=EXACT_RTOL)
    # an unconverged ball (NaN) next to the crossing is skipped; linear in log r the answer is unchanged
    holed = field.copy()
    j = int(np.searchsorted(radii, r0(masses[2])))
    holed[2, j] = np.nan
    np.testing.assert_allclose(ballmap.boundary_radius(radii, holed[2])[0], r0(masses[2]), rtol=EXACT_RTOL)
    # no crossing: NaN and why; a margin that crosses twice is counted
    assert ballmap.boundary_radius(radii, -np.ones(8))[2] == "all Group I"
    r, _, st = ballmap.boundary_radius(radii, np.ones(8))
    assert math.isnan(r) and st == "all Group II"
    assert ballmap.boundary_radius(radii, np.array([-1, 1, -1, 1, 1, 1, 1, 1.0]))[1] == 3
    assert ballmap.boundary_radius(radii, np.full(8, np.nan))[2] == "too few points"
    with pytest.raises(ValueError, match="radii"):
        ballmap.boundary_radius(radii[::-1], field[0])


def test_boundary_table_spread_across_motions():
    masses = ballmap.log_grid(0.04, 0.7, 4)
    radii = ballmap.log_grid(0.02, 0.12, 8)
    a = lambda m: 0.04 + 0.0 * m  # noqa: E731
    b = lambda m: 0.07 + 0.0 * m  # noqa: E731
    maps = {"one": _rows_of(_synthetic(masses, radii, a)), "two": _rows_of(_synthetic(masses, radii, b)),
            "one_initial": _rows_of(_synthetic(masses, radii, b), status=ballmap.NOT_OPTIMISED)}
    # an unconverged ball is left out: with every ball of motion "two" unconverged, only "one" counts
    table = ballmap.boundary_table(masses, radii, maps)
    for r in table:
        np.testing.assert_allclose([r["r_boundary_one_m"], r["r_boundary_two_m"], r["r_boundary_one_initial_m"]],
                                   [0.04, 0.07, 0.07], rtol=EXACT_RTOL)
        np.testing.assert_allclose(r["spread_m"], 0.03, rtol=1e-10)
        assert r["n_motions"] == 2  # the not-optimised map is not part of the spread
    maps["two"] = _rows_of(_synthetic(masses, radii, b), status="max_iterations")
    table = ballmap.boundary_table(masses, radii, maps)
    assert all(math.isnan(r["r_boundary_two_m"]) and r["spread_m"] == 0.0 and r["n_motions"] == 1 for r in table)


# --------------------------------------------------------------------------- balls


def test_grid_balls_spheres_and_same_grip_radius_spheroids():
    sph = ballmap.grid_balls(MASSES, RADII)
    pro = ballmap.grid_balls(MASSES, RADII, aspect=1.5)
    assert list(sph) == list(pro) and len(sph) == 4 and list(sph)[1].startswith("m0_r1_")
    for (n, s), p in zip(sph.items(), pro.values()):
        assert s.shape == "sphere" and p.shape == "spheroid"
        assert float(p.radius) == float(s.radius) and float(p.mass) == float(s.mass)
        np.testing.assert_allclose(np.asarray(p.half_lengths), float(s.radius) * np.array([1, 1.5, 1]), rtol=1e-15)
        np.testing.assert_allclose(float(p.density), float(s.density) / 1.5, rtol=1e-12)  # same mass, 1.5x volume
    with pytest.raises(ValueError, match="aspect"):
        ballmap.grid_balls(MASSES, RADII, aspect=0.5)


# --------------------------------------------------------------------------- the maps


def test_initial_map_margin_grows_with_radius(inputs):
    """Geometry alone: a bigger ball sits further off the palm, so its centre moves faster (docs/model.md)."""
    arm, motion, _ = inputs
    rows = ballmap.initial_map(arm, motion, MASSES, RADII)
    assert [r["status"] for r in rows] == [ballmap.NOT_OPTIMISED] * 4
    field = ballmap.margin_field(rows, 2, 2)
    assert np.all(np.isfinite(field)) and np.all(field[:, 1] > field[:, 0])
    # the held ball does not load the kinematics: mass changes nothing before optimisation
    np.testing.assert_allclose(field[0], field[1], rtol=0, atol=1e-12)
    assert {r["group"] for r in rows} <= {"I", "II", "boundary"}


def test_unconverged_balls_keep_their_status_and_leave_the_boundary(full_map):
    assert [r["status"] for r in full_map] == ["max_iterations"] * 4  # 3 BFGS iterations: not converged
    assert not any(r["converged"] for r in full_map)
    assert np.all(np.isnan(ballmap.margin_field(full_map, 2, 2)))  # never used as converged
    assert np.all(np.isfinite(ballmap.margin_field(full_map, 2, 2, converged_only=False)))
    text = ballmap.rows_csv(full_map)
    header = text.splitlines()[0].split(",")
    assert header == list(ballmap.CSV_COLUMNS) and len(text.splitlines()) == 5
    assert "release_margin_mps" in header and "ball_release_speed" in header and "group" in header


def test_resume_after_interruption_equals_an_uninterrupted_map(inputs, full_map, tmp_path):
    """Interrupted after its outer iteration's checkpoint, resumed: the rows of the uninterrupted map, nothing redone.

    The map is one sweep (jaxpitch.sweep.run_sweep), so a resume part-way through is the sweep's
    (tests/test_sweep.py, and through the CLI tests/test_faults.py's kill -9 test); here the map's
    own part: its checkpoint folder, and rows rebuilt from a checkpoint equal to those of a run.
    """
    arm, motion, cfg = inputs

    def kill_after_first(line):
        if line.startswith("outer 1/1"):
            raise _Killed(line)

    with pytest.raises(_Killed):
        ballmap.optimised_map(arm, motion, MASSES, RADII, cfg, out_dir=tmp_path, progress=kill_after_first)
    assert sorted(os.listdir(tmp_path)) == ["checkpoint.npz"]
    lines = []
    again = ballmap.optimised_map(arm, motion, MASSES, RADII, cfg, out_dir=tmp_path, resume=True,
                                  progress=lines.append)
    assert lines[0].startswith("resuming from") and "1 outer iteration(s) done" in lines[0]
    assert not [ln for ln in lines if ln.startswith("outer ")]  # nothing optimised again
    assert lines[-1].startswith("default: 4 balls (2 masses x 2 radii) done, 0/4 converged")
    assert len(again) == len(full_map)
    for a, b in zip(again, full_map):
        for k in ballmap.CSV_COLUMNS:
            if isinstance(b[k], float) and math.isnan(b[k]):
                assert math.isnan(a[k]), k
            else:
                assert a[k] == b[k], (k, a["ball"])


# --------------------------------------------------------------------------- figures and the CLI


def _png_size(path):
    data = open(path, "rb").read(24)
    assert data.startswith(PNG)
    return struct.unpack(">II", data[16:24])


def test_map_figures_are_written(tmp_path):
    from jaxpitch.plotting import DPI, PAGE_WIDTH, save_figure
    from jaxpitch.plotting_map import plot_ball_map, plot_boundary

    masses = ballmap.log_grid(0.04, 0.7, 4)
    radii = ballmap.log_grid(0.02, 0.12, 5)
    f1 = _synthetic(masses, radii, lambda m: 0.04 + 0 * m)
    f2 = _synthetic(masses, radii, lambda m: 0.07 + 0 * m)
    conv = np.ones_like(f1, bool)
    conv[1, 2] = False
    path = save_figure(plot_ball_map(masses, radii, {"default": f1, "1031_3": f2}, {"default": conv}),
                       tmp_path / "ball_map.png")
    assert _png_size(path)[0] == round(PAGE_WIDTH * DPI)  # two panels: a page wide, 200 dpi
    table = ballmap.boundary_table(masses, radii, {"default": _rows_of(f1), "1031_3": _rows_of(f2)})
    path = save_figure(plot_boundary(table, ["default", "1031_3"]), tmp_path / "boundary.png")
    assert os.path.getsize(path) > 5000
    with pytest.raises(ValueError, match="margins"):
        plot_ball_map(masses, radii, {"default": f1.T})


def test_quick_cli_writes_every_output(tmp_path, full_map, capsys):
    rc = job.main(["--quick", "--initial-motions", "default", "--no-compile-cache", "--out", str(tmp_path)])
    captured = capsys.readouterr()
    assert rc == 0, captured.err
    for name in ("ball_map.csv", "ball_map_initial.csv", "boundary.csv", "ball_map.png", "ball_map_initial.png",
                 "boundary.png", "ball_map.md"):
        assert (tmp_path / name).is_file() and (tmp_path / name).stat().st_size > 0, name
    assert (tmp_path / "runs" / "default" / "checkpoint.npz").is_file()
    assert "4 of 4 balls did not converge" in captured.err and "default: 4 balls (2 masses x 2 radii) done" in captured.out
    md = (tmp_path / "ball_map.md").read_text()
    assert "max_iterations 4" in md and "not optimised 4" in md and "## Boundary radius" in md
    assert not [f for f in os.listdir(tmp_path) if ".tmp" in f]


@pytest.mark.parametrize("argv, message", [
    (["--radii", "0.05"], "--radii: expected at least 2"),
    (["--masses", "0.1:0.05:3"], "--masses: expected LO:HI:N"),
    (["--aspect", "0.5"], "--aspect: expected a ratio >= 1"),
    (["--grid", "1"], "--grid: expected an integer >= 2"),
    (["--initial-motions", " , "], "--initial-motions: expected at least one name"),
    (["--initial-motions", "1031_3", "--capture", "/nonexistent/x.csv"], "--initial-motions: none available"),
])
def test_bad_arguments_one_line_error(tmp_path, capsys, argv, message):
    rc = job.main(argv + ["--no-compile-cache", "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err
    assert err.count("\n") == 1 and err.startswith("ball_map: error:") and message in err


def test_bad_masses_through_the_real_cli(tmp_path):
    p = subprocess.run([sys.executable, "-m", "experiments.ball_map", "--masses", "0.1:abc:3", "--no-compile-cache",
                        "--out", str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2 and len(lines) == 1, p.stderr
    assert lines[0].startswith("ball_map: error: --masses") and "Traceback" not in p.stderr
