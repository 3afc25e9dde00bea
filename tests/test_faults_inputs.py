"""Bad inputs of the file-reading jobs: one named error line, exit status 2, nothing done.

Table-driven: every empty, header-only, degenerate or missing input of ``import_capture``,
``reconstruct``, ``robustness`` and ``ball_map`` (and of the capture readers they use), and every
option given where it does not apply, goes through the real CLI (a subprocess) and must end in ONE
stderr line (warnings aside) that names the file, camera, pitch or option and what is wrong, with
exit status 2, no traceback and no output written. Every case fails before any JAX compilation (the
real processes log their compilations: none may appear); one case per job runs as a real process
(side by side), the others through the job's ``main`` in this process.
"""

import concurrent.futures
import contextlib
import csv
import io
import os
import pathlib
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import OBP

from jaxpitch.files import LOCK_NAME

ROOT = pathlib.Path(__file__).resolve().parents[1]
#: One worker runs the table: its fixture starts every selected case's process at once.
pytestmark = pytest.mark.xdist_group("faults_inputs")

#: The OBP trial the C3D cases cut short (copied into the test's folder, never into the repository).
C3D_TRIAL = "000874_001562_73_211_003_FF_918.c3d"
#: The joint centres of an OBP landmarks CSV (column prefixes) and two synthetic pitch ids.
LANDMARKS = ("lead_hip", "shoulder_jc", "elbow_jc", "wrist_jc", "hand_jc")
PITCHES = ("9_1", "9_2")

#: (id, job, arguments, words the one error line must hold, needs the OBP data). ``{in}``: the folder of
#: inputs (:func:`_write_inputs`), ``{out}``: the case's own output path, where nothing may be written
#: (a job may take its folder's lock before reading its input).
CASES = [
    # import_capture: the file
    ("capture_missing", "import_capture", ["{in}/nope.csv"], ["nope.csv", "no such file"], False),
    ("capture_empty_csv", "import_capture", ["{in}/empty.csv"], ["empty.csv", "empty file (0 bytes)"], False),
    ("capture_header_only", "import_capture", ["{in}/header_only.csv"],
     ["header_only.csv", "header only, no data rows"], False),
    ("capture_missing_column", "import_capture", ["{in}/no_hand_x.csv"],
     ["no_hand_x.csv", "missing columns hand_jc_x"], False),
    ("capture_ragged_row", "import_capture", ["{in}/ragged.csv", "--pitch", "9_1"],
     ["ragged.csv", "data row 3 (0-based)", "extra separator"], False),
    ("c3d_cut_in_header", "import_capture", ["{in}/cut_header.c3d"],
     ["cut_header.c3d", "truncated C3D file", "512-byte C3D header"], True),
    ("c3d_cut_before_data", "import_capture", ["{in}/cut_parameters.c3d"],
     ["cut_parameters.c3d", "truncated C3D file", "before its data section"], True),
    ("c3d_cut_in_data", "import_capture", ["{in}/cut_data.c3d"],
     ["cut_data.c3d", "header declares 592 frames but", "truncated"], True),
    # import_capture: the pitch, and options that do not apply to the file
    ("capture_pitch_not_in_file", "import_capture", ["{in}/landmarks.csv", "--pitch", "7_7"],
     ["landmarks.csv", "unknown pitch '7_7'", "9_1, 9_2"], False),
    ("capture_fit_options_for_q_csv", "import_capture", ["{in}/q.csv", "--stature", "1.8", "--pronation", "20"],
     ["q.csv", "pronation=", "--pronation", "stature=", "--stature", "not to a q CSV"], False),
    ("capture_out_is_a_file", "import_capture", ["{in}/q.csv", "--out", "{in}/empty.csv"],
     ["--out", "empty.csv: is a file, not a folder"], False),
    # reconstruct: the control file
    ("control_missing", "reconstruct", ["--control", "{in}/nope.csv", "--points", "{in}/points.csv"],
     ["nope.csv", "file not found"], False),
    ("control_five_points", "reconstruct", ["--control", "{in}/control_5.csv", "--points", "{in}/points.csv"],
     ["control_5.csv", "camera 'left' has 5 control points", "at least 6"], False),
    ("control_coplanar", "reconstruct", ["--control", "{in}/control_coplanar.csv", "--points", "{in}/points.csv"],
     ["control_coplanar.csv", "camera 'left'", "coplanar"], False),
    ("control_collinear", "reconstruct", ["--control", "{in}/control_collinear.csv", "--points", "{in}/points.csv"],
     ["control_collinear.csv", "camera 'left'", "collinear"], False),
    # reconstruct: the digitised points and --out
    ("points_camera_not_calibrated", "reconstruct",
     ["--control", "{in}/control.csv", "--points", "{in}/points_front.csv"],
     ["points_front.csv", "camera 'front' is not in the control file", "left, right"], False),
    ("points_time_not_uniform", "reconstruct", ["--control", "{in}/control.csv", "--points", "{in}/points_gap.csv"],
     ["points_gap.csv", "time column not uniform"], False),
    ("points_out_overwrites_input", "reconstruct",
     ["--control", "{in}/control.csv", "--points", "{in}/points.csv", "--out", "{in}/points.csv"],
     ["--out", "is the --points file"], False),
    # robustness
    ("robustness_capture_missing", "robustness", ["--runs", "capture_1031_2", "--capture", "{in}/nope.csv"],
     ["--capture", "nope.csv: file not found", "capture_1031_2"], False),
    ("robustness_capture_unused", "robustness", ["--runs", "default_initial", "--capture", "{in}/landmarks.csv"],
     ["--capture: only applies to the runs that start from a capture"], False),
    ("robustness_budget_unused", "robustness", ["--runs", "default_initial", "--max-iter", "5"],
     ["--max-iter: only applies to optimised runs"], False),
    ("robustness_capture_header_only", "robustness",
     ["--runs", "capture_1031_2_initial", "--capture", "{in}/header_only.csv"],
     ["--capture (OBP pitch 1031_2)", "header_only.csv", "header only"], False),
    # ball_map: degenerate axes, options that do not apply
    ("ball_map_masses_empty", "ball_map", ["--masses", ""], ["--masses", "at least 2 distinct"], False),
    ("ball_map_masses_lo_above_hi", "ball_map", ["--masses", "1:0.5:3"], ["--masses", "lo=1.0, hi=0.5"], False),
    ("ball_map_masses_zero_points", "ball_map", ["--masses", "0.1:1:0"], ["--masses", "n >= 2 points, got 0"], False),
    ("ball_map_radii_negative", "ball_map", ["--radii", "-0.1,0.2"],
     ["--radii", "finite positive numbers, got '-0.1,0.2'"], False),
    ("ball_map_grid_unused", "ball_map", ["--grid", "3", "--masses", "0.1,0.2", "--radii", "0.03,0.05"],
     ["--grid 3: only applies to an axis without its own list"], False),
    ("ball_map_capture_unused", "ball_map", ["--initial-motions", "default", "--capture", "{in}/landmarks.csv"],
     ["--capture: only applies to OBP pitch ids"], False),
    ("ball_map_capture_missing", "ball_map", ["--initial-motions", "default,9_1", "--capture", "{in}/nope.csv"],
     ["--capture", "nope.csv: file not found", "9_1"], False),
]
#: Options every case of a job gets (one device: no device setup), and ``--out {out}`` unless it gives its own.
COMMON = {"import_capture": [], "reconstruct": [], "robustness": ["--devices", "1"],
          "ball_map": ["--devices", "1", "--no-compile-cache"]}


def _project(P, X):
    h = X @ P[:, :3].T + P[:, 3]
    return h[:, :2] / h[:, 2:3]


def _camera(centre, target, f=1200.0):
    """A pinhole camera's 3 x 4 projection matrix (numpy: the inputs need no JAX)."""
    c = np.asarray(centre, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    r = np.stack([x, np.cross(z, x), z])
    return np.array([[f, 0.0, 960.0], [0.0, f, 540.0], [0.0, 0.0, 1.0]]) @ np.hstack([r, -(r @ c)[:, None]])


def _write_csv(path, header, rows):
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        w.writerows(rows)


def _landmark_rows(pitch, n=20, fs=240.0):
    """``n`` frames of a still arm (plausible segment lengths), one pitch."""
    still = [0.0, 0.1, 0.9, 0.0, -0.2, 1.5, 0.25, -0.25, 1.4, 0.5, -0.25, 1.4, 0.58, -0.25, 1.4]
    return [[pitch, repr(k / fs)] + [repr(v) for v in still] for k in range(n)]


def _control(path, world, cameras):
    _write_csv(path, ["camera", "X", "Y", "Z", "u", "v"],
               [[name, *X, *uv] for name, P in cameras.items() for X, uv in zip(world, _project(P, world))])


def _points(path, cameras, t, extra=()):
    joints = ("hip", "shoulder", "elbow", "wrist", "hand")
    rows = []
    for name, P in cameras.items():
        for i, joint in enumerate(joints):
            X = np.array([[1.0 + 0.1 * k, 0.05 * k + 0.1 * i, 1.0 + 0.01 * i] for k in range(len(t))])
            rows += [[tk, name, joint, *uv] for tk, uv in zip(t, _project(P, X))]
    _write_csv(path, ["time", "camera", "point", "u", "v"], rows + list(extra))


def _write_inputs(d: pathlib.Path, obp):
    """Every input of the table in ``d`` (the C3D cuts only with the OBP data)."""
    header = ["session_pitch", "time"] + [f"{j}_{c}" for j in LANDMARKS for c in "xyz"]
    (d / "empty.csv").write_bytes(b"")
    _write_csv(d / "header_only.csv", header, [])
    rows = _landmark_rows(PITCHES[0]) + _landmark_rows(PITCHES[1])
    _write_csv(d / "landmarks.csv", header, rows)
    drop = header.index("hand_jc_x")
    _write_csv(d / "no_hand_x.csv", [h for i, h in enumerate(header) if i != drop],
               [[v for i, v in enumerate(r) if i != drop] for r in rows])
    ragged = [list(r) for r in rows]
    ragged[3] += ["0.5", "0.7"]  # two values past the header: a stray separator
    _write_csv(d / "ragged.csv", header, ragged)
    _write_csv(d / "q.csv", ["time"] + [f"theta{i}" for i in range(12)],
               [[repr(k * 0.002866)] + ["0.1"] * 12 for k in range(20)])
    if obp is not None:
        data = (obp / C3D_TRIAL).read_bytes()
        for name, size in (("cut_header", 100), ("cut_parameters", 3072), ("cut_data", 3 * len(data) // 4)):
            (d / f"{name}.c3d").write_bytes(data[:size])
    cams = {"left": _camera([3.0, -6.0, 1.5], [1.0, 0.0, 1.2]), "right": _camera([4.0, 6.0, 2.0], [1.0, 0.0, 1.2])}
    frame = np.array([[x, y, z] for x in (0.0, 2.0) for y in (-1.0, 1.0) for z in (0.0, 2.0)] + [[1.0, 0.0, 1.0]])
    _control(d / "control.csv", frame, cams)
    _control(d / "control_5.csv", frame[:5], cams)
    _control(d / "control_coplanar.csv", np.array([[x, y, 0.0] for x in (0.0, 1.0, 2.0) for y in (-1.0, 1.0)]), cams)
    _control(d / "control_collinear.csv", np.array([[k, 0.5 * k, 0.2 * k] for k in range(7)], float), cams)
    t = 0.01 * np.arange(6)
    _points(d / "points.csv", cams, t)
    _points(d / "points_front.csv", cams, t, extra=[[0.0, "front", "hip", 1.0, 1.0]])
    _points(d / "points_gap.csv", cams, np.array([0.0, 0.01, 0.02, 0.035, 0.04, 0.05]))


def _argv(case, d, out):
    _, job, args, _, _ = case
    args = args + COMMON[job] + ([] if "--out" in args else ["--out", "{out}"])
    return [a.format(**{"in": d, "out": out}) for a in args]


#: The cases that also go through a real process (one per job; the others call the job's ``main``, the
#: CLI's own code path, in this process: a process start costs ~2.5 s of one core, mostly importing JAX).
REAL_PROCESS = ("capture_empty_csv", "control_coplanar", "robustness_capture_missing", "ball_map_masses_empty")


def _cli(job, argv):
    """The job's real CLI; JAX logs every compilation to stderr, so one would break the one-line check."""
    return subprocess.run([sys.executable, "-m", f"experiments.{job}", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "JAX_LOG_COMPILES": "1"})


def _in_process(job, argv):
    """The job's ``main(argv)`` here, its stderr captured: (exit status, stderr)."""
    import importlib

    main = importlib.import_module(f"jaxpitch.jobs.{job}").main
    err = io.StringIO()
    shown = warnings.showwarning  # main() installs a one-line printer
    try:
        with contextlib.redirect_stderr(err):
            try:
                rc = main(argv)
            except SystemExit as e:  # argparse errors
                rc = e.code
    finally:
        warnings.showwarning = shown
    return subprocess.CompletedProcess([job, *argv], rc, "", err.getvalue())


@pytest.fixture(scope="module")
def results(request, tmp_path_factory):
    """case id -> (CompletedProcess, its output path) for the selected cases (real processes side by side)."""
    d = tmp_path_factory.mktemp("inputs")
    obp = OBP if OBP.is_dir() else None
    _write_inputs(d, obp)
    selected = {item.callspec.params["case"][0] for item in request.session.items
                if item.module is request.module and hasattr(item, "callspec") and "case" in item.callspec.params}
    todo = [c for c in CASES if c[0] in selected and (obp is not None or not c[4])]
    outs = {c[0]: d / "out" / c[0] for c in todo}
    with concurrent.futures.ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        futures = {c[0]: pool.submit(_cli, c[1], _argv(c, d, outs[c[0]])) for c in todo if c[0] in REAL_PROCESS}
        done = {c[0]: _in_process(c[1], _argv(c, d, outs[c[0]])) for c in todo if c[0] not in REAL_PROCESS}
    done.update({k: f.result() for k, f in futures.items()})
    yield {k: (v, outs[k]) for k, v in done.items()}
    shutil.rmtree(d, ignore_errors=True)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_input_is_one_named_error_line(request, results, case):
    name, job, _, needles, needs_obp = case
    if needs_obp:
        request.getfixturevalue("obp_dir")  # skips without the shared data
    res, out = results[name]
    lines = [ln for ln in res.stderr.strip().splitlines() if ": warning: " not in ln]
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr and "Compiling" not in res.stderr, res.stderr
    assert len(lines) == 1 and lines[0].startswith(f"{job}: error: "), res.stderr
    for word in needles:
        assert word in lines[0], (word, lines[0])
    written = [f for f in out.rglob("*") if f.name != LOCK_NAME] if out.exists() else []
    assert not written, f"a run that failed wrote {written}"


def test_robustness_with_nothing_to_run_exits_2(tmp_path, capsys, monkeypatch):
    """The default capture absent and only its runs selected: an error, not exit 0 with empty tables.

    In-process: the default path is a module constant (the shared folder beside the checkout).
    """
    from jaxpitch.jobs import robustness

    monkeypatch.setattr(warnings, "showwarning", warnings.showwarning)  # main() installs a one-line printer
    monkeypatch.setattr(robustness, "CAPTURE_FILE", str(tmp_path / "absent" / "landmarks_1031.csv"))
    rc = robustness.main(["--runs", "capture_1031_2,capture_1031_3_initial", "--devices", "1",
                          "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err, err
    assert "nothing to run" in lines[0] and "absent" in lines[0] and "--capture FILE" in lines[0], err
    assert not (tmp_path / "out").exists()
