"""load_motion: read, filter, scale, fit and window a captured pitch (see :mod:`jaxpitch.capture`).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import kinematics, presets
from jaxpitch.capture.common import (
    CaptureError, CaptureWarning, DEFAULT_FILTER_HZ, DEFAULT_PRONATION, FitReport, JOINT_CENTRES,
    OBP_COLUMNS, PAPER_WINDOW, PLAUSIBLE_STATURE, RANGE_WARNING_DEG, RESIDUAL_WARNING, THORAX_FIT_WEIGHTS,
    TRUNK_RATE_LIMIT_DEG_S, _REVOLUTE,
)
from jaxpitch.capture.filters import _ranges, lowpass, release_by_rule
from jaxpitch.capture.fit import _frames_rh, fit_joint_centres, model_points
from jaxpitch.capture.readers import _check_jumps, _column, _read_c3d, _read_csv, _read_landmarks, _read_q, thorax_axes
from jaxpitch.capture.scaling import subject_arm
from jaxpitch.model import ArmModel, default_arm
from jaxpitch.motion import Motion, natural_cubic_spline


# ---------------------------------------------------------------------------
# load_motion
# ---------------------------------------------------------------------------
def _kind_of(path: pathlib.Path) -> str:
    if path.suffix.lower() == ".c3d":
        return "c3d"
    if path.suffix.lower() in (".csv", ".txt"):
        if path.stat().st_size == 0:
            raise CaptureError(f"{path}: empty file (0 bytes)")
        try:
            with open(path, newline="", encoding="utf-8-sig") as f:
                header = [h.strip() for h in next(csv.reader(f), [])]
        except (UnicodeDecodeError, csv.Error) as e:
            raise CaptureError(f"{path}: not a readable text CSV ({e})") from None
        if "theta0" in header:
            return "q"
        if any(h.endswith("_angle_x") for h in header) and not any(h.endswith("_jc_x") for h in header):
            raise CaptureError(f"{path}: this is an OBP joint-angle file (columns like shoulder_angle_x, in deg), "
                               "not joint centres; import the joint-centre file (OBP full_sig/landmarks.csv) instead")
        if any(h.startswith(p) for h in header for p in OBP_COLUMNS.values()):
            return "landmarks"
        cols = ", ".join(p + "_x" for p in OBP_COLUMNS.values())
        raise CaptureError(f"{path}: neither a joint-centre CSV (columns {cols}, ...) "
                           "nor a q CSV (columns time, theta0..theta11)")
    raise CaptureError(f"{path}: unknown file type {path.suffix!r} (expected .csv or .c3d, or pass kind= (CLI: --kind))")


def _grid_window(path, where, t0, fs, n, release, window, shift=False):
    """Times of the output grid in the file's time base, and its start [s].

    With ``shift`` a window that overruns one end of the recording is moved
    inside it (release then falls later / earlier in the window); without, or
    when the recording is shorter than the window, CaptureError ("too short").
    """
    try:
        before, after = (float(w) for w in window)
    except (TypeError, ValueError):
        raise CaptureError(f"{path}: window: expected (before, after) in s or 'auto', got {window!r}") from None
    if not (before >= 0 and after >= 0 and before + after > 0):
        raise CaptureError(f"{path}: window: expected (before, after) >= 0 s around release, got {window!r}")
    n_out = int(round((before + after) / presets.TIME_STEP)) + 1
    length = presets.TIME_STEP * (n_out - 1)
    start = release - before
    t_end = t0 + (n - 1) / fs
    tol = 1e-6
    if shift and length <= t_end - t0 + tol:
        start = min(max(start, t0), t_end - length)
    t_abs = start + presets.TIME_STEP * np.arange(n_out)
    if t_abs[0] < t0 - tol or t_abs[-1] > t_end + tol:
        raise CaptureError(
            f"{path}: too short{where}: the window [release - {before:.4f}, release + {after:.4f}] s = "
            f"[{t_abs[0]:.4f}, {t_abs[-1]:.4f}] s ({n_out} samples, release {release:.4f} s) is not inside the "
            f"recording [{t0:.4f}, {t_end:.4f}] s ({n} samples at {fs:.4g} Hz); pass a smaller window=(before, after) (CLI: --window BEFORE AFTER)")
    return np.clip(t_abs, t0, t_end), start


def _spline_window(t_src, values, t_new):
    """Natural cubic spline of values (N, ...) at t_new, using only the samples around t_new."""
    lo = max(int(np.searchsorted(t_src, t_new[0])) - 12, 0)
    hi = min(int(np.searchsorted(t_src, t_new[-1])) + 12, t_src.size)
    v, _, _ = natural_cubic_spline(t_src[lo:hi], values[lo:hi], t_new)
    return v


@jax.jit
def _rule_release_jit(arm, motion):
    """(release index, ball-centre speed, hand-end speed) by the paper's rule (jitted)."""
    from jaxpitch.balls import BALLS  # noqa: PLC0415
    from jaxpitch.motion import derivatives  # noqa: PLC0415
    from jaxpitch.release import release_index  # noqa: PLC0415

    rel = release_index(arm, motion, BALLS["baseball"])
    qd, qdd = derivatives(motion.q, motion.dt)
    v = kinematics.point_kinematics(arm, motion.q, qd, qdd).velocity["hand_end"]
    return rel.index, rel.speed, jnp.linalg.norm(v[rel.index])


def rule_release(arm: ArmModel, motion: Motion) -> tuple[int, float, float]:
    """Release on a model motion by the paper's rule, with a baseball in the hand.

    Returns (sample index, ball-centre speed [m/s], hand-end speed [m/s]) at
    release (:func:`jaxpitch.release.release_index`).
    """
    idx, ball, hand = _rule_release_jit(arm, motion)
    return int(idx), float(ball), float(hand)


def load_motion(path, *, pitch=None, arm: ArmModel | None = None, kind: str | None = None,
                handedness: str | None = None, filter_hz: Any = "auto", window: Any = "auto",
                pronation: float | None = None, weights: dict | None = None, return_fit: bool = False,
                stature: float | None = None):
    """Import a captured pitch as a :class:`Motion` on the paper's time step.

    Args:
      path: the file (see the module docstring for the three kinds).
      pitch: pitch id (``session_pitch``) in a joint-centre CSV holding several.
      arm: the model to fit to (used as is, no scaling); None: the subject arm of
        :func:`subject_arm` (lengths from the data, stature from the sidecar
        files or the C3D file name when available).
      kind: "landmarks", "c3d" or "q"; None: from the suffix and the CSV header.
      handedness: "right" / "left"; None: ``arm.handedness`` if an arm is given,
        else OBP's ``p_throws`` (poi_metrics.csv beside the file) / the faster
        hand in a C3D file / right.
      filter_hz: low-pass cut-off [Hz] (:func:`lowpass`), None for no filter;
        "auto": 20 Hz for joint centres and markers, none for a q CSV.
      window: (before, after) release [s]; "auto": the paper's (0.6536, 0.206461)
        for captures; for a q CSV "auto" keeps the whole file (t shifted to 0).
      pronation: forearm pronation held by the prior [rad] (unobservable);
        None: ``DEFAULT_PRONATION`` (OBP median at foot contact). Fitting only:
        refused for a q CSV, which is not fitted.
      weights: joint centre -> weight in the fit; None: ``DEFAULT_WEIGHTS``
        (hip 0.1, the others 1). Refused for a q CSV.
      return_fit: also return a :class:`FitReport`.
      stature: body height [m] of the subject; None: the sidecar / file name,
        else estimated from the arm lengths (the report says which). Refused
        for a q CSV (its arm is ``arm`` or the default one, not scaled).
    Returns:
      the Motion (t from 0, step ``presets.TIME_STEP``; 301 samples for the
      paper's window), or (Motion, FitReport).
    Raises:
      CaptureError (a ValueError) naming the file and the problem; ImportError
      when a C3D file is read without ezc3d.
    Warns:
      CaptureWarning naming the frames: joint centres jumping faster than
      MAX_POINT_SPEED, fit residuals above RESIDUAL_WARNING, fitted shoulder or
      elbow angles more than RANGE_WARNING_DEG outside the joint ranges, a trunk
      facing away from the captured chest, or a handedness that disagrees with
      the data.
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CaptureWarning)
        out = _load_motion(path, pitch=pitch, arm=arm, kind=kind, handedness=handedness, filter_hz=filter_hz,
                           window=window, pronation=pronation, weights=weights, return_fit=return_fit,
                           stature=stature)
    messages = []
    for w in caught:  # re-issue to the caller's filters, and keep the capture ones for the report
        if issubclass(w.category, CaptureWarning):
            messages.append(str(w.message))
        warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    if return_fit:
        motion, report = out
        return motion, dataclasses.replace(report, warnings=tuple(messages))
    return out


#: Model angle -> (coordinate, OBP joint-angle column, sign): OBP's conventions (its
#: README): shoulder x = horizontal abduction (+), y = elevation, z = external rotation,
#: elbow x = flexion. Definitions differ (OBP: thorax-relative Euler angles; the model:
#: D-H angles relative to its rigid hip-to-shoulder trunk, which has no lateral tilt), so
#: only elbow flexion is the same quantity; docs/capture.md has the measured differences.
JOINT_ANGLE_MAP = {
    "shoulder_horizontal_adduction": (5, "shoulder_angle_x", -1.0),
    "shoulder_abduction": (6, "shoulder_angle_y", 1.0),
    "shoulder_external_rotation": (7, "shoulder_angle_z", 1.0),
    "elbow_flexion": (8, "elbow_angle_x", 1.0),
}
_EVENT_COLUMNS = {"FC": "fp_10_time", "MER": "MER_time", "BR": "BR_time"}


def _joint_angle_file(path: pathlib.Path):
    """OBP's joint-angle file for a joint-centre file (``landmarks*.csv`` -> ``joint_angles*.csv``), or None."""
    name = path.name.replace("landmarks", "joint_angles")
    for f in (path.parent / name, path.parent / "joint_angles.csv"):
        if f != path and f.is_file():
            return f
    return None


def compare_joint_angles(path, pitch, t_file, q) -> dict | None:
    """Fitted shoulder and elbow angles against OBP's own joint-angle file [deg].

    Args:
      path: OBP joint-angle CSV (columns session_pitch, time, shoulder_angle_*, elbow_angle_x, events).
      pitch: its session_pitch; t_file: the fitted motion's times in the file's time base [s] (N,);
      q: fitted coordinates (N, 12) [m, rad] (right-handed chain).
    Returns:
      None when the pitch or the columns are missing; else name (JOINT_ANGLE_MAP) ->
      dict(rms, mean: fitted - OBP over the window [deg]; events: event -> fitted - OBP at
      FC, MER, BR [deg]; t [s], fitted, obp [deg] (N,) for plotting).
    """
    header, rows = _read_csv(path)
    need = ["session_pitch", "time"] + [c for _, c, _ in JOINT_ANGLE_MAP.values()]
    if any(c not in header for c in need):
        return None
    ip = header.index("session_pitch")
    rows = [r for r in rows if r[ip].strip() == str(pitch)]
    if len(rows) < 5:
        return None
    t = _column(path, header, rows, "time")
    t_file = np.asarray(t_file, dtype=float)
    inside = (t_file >= t[0]) & (t_file <= t[-1])
    events = {e: float(_column(path, header, rows, c)[0]) for e, c in _EVENT_COLUMNS.items() if c in header}
    deg = np.degrees(np.asarray(q, dtype=float))
    out = {}
    for name, (j, col, sign) in JOINT_ANGLE_MAP.items():
        obp = sign * np.interp(t_file, t, _column(path, header, rows, col))
        d = (deg[:, j] - obp)[inside]
        out[name] = {
            "rms": float(np.sqrt(np.mean(d**2))), "mean": float(np.mean(d)),
            "events": {e: float(np.interp(te, t_file, deg[:, j] - obp)) for e, te in events.items()
                       if t_file[0] <= te <= t_file[-1]},
            "t": t_file, "fitted": deg[:, j], "obp": obp,
        }
    return out


def _finite_option(path, name, value, cli):
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise CaptureError(f"{path}: {name}: expected a number, got {value!r} (CLI: {cli})") from None
    if not math.isfinite(v):
        raise CaptureError(f"{path}: {name}: expected a finite number, got {value!r} (CLI: {cli})")
    return v


def _load_motion(path, *, pitch, arm, kind, handedness, filter_hz, window, pronation, weights, return_fit, stature):
    path = pathlib.Path(path)
    if path.is_dir():
        raise CaptureError(f"{path}: is a folder; expected a capture file (joint-centre CSV, C3D or q CSV)")
    if not path.is_file():
        raise CaptureError(f"{path}: no such file")
    if handedness not in (None, "right", "left"):
        raise CaptureError(f"{path}: handedness: expected 'right' or 'left', got {handedness!r}")
    if handedness is None and arm is not None:
        handedness = arm.handedness
    kind = kind or _kind_of(path)
    if kind not in ("landmarks", "c3d", "q"):
        raise CaptureError(f"{path}: kind: expected 'landmarks', 'c3d' or 'q', got {kind!r}")
    if pitch is not None and kind != "landmarks":
        raise CaptureError(f"{path}: pitch={pitch!r} only selects a pitch in a joint-centre CSV, not in a {kind} file")
    if kind == "q":  # a q CSV is used as it is: the options of the fit would be ignored
        fit_only = [(name, cli) for name, value, cli in (("pronation", pronation, "--pronation"),
                                                          ("stature", stature, "--stature"),
                                                          ("weights", weights, None)) if value is not None]
        if fit_only:
            names = ", ".join(f"{n}=" + (f" (CLI: {c})" if c else "") for n, c in fit_only)
            raise CaptureError(f"{path}: {names}: only applies to a fitted capture (joint-centre CSV or C3D), "
                               "not to a q CSV, which holds the coordinates themselves")
    if filter_hz not in ("auto", None) and not (isinstance(filter_hz, (int, float)) and math.isfinite(filter_hz)
                                                 and filter_hz > 0):
        raise CaptureError(f"{path}: filter_hz: expected a positive cut-off in Hz, None or 'auto', got {filter_hz!r} "
                           "(CLI: --filter-hz HZ or --no-filter)")
    pronation = DEFAULT_PRONATION if pronation is None else _finite_option(path, "pronation", pronation,
                                                                              "--pronation DEG")
    if window != "auto":
        try:
            w = tuple(float(x) for x in window)
        except (TypeError, ValueError):
            raise CaptureError(f"{path}: window: expected (before, after) in s or 'auto', got {window!r} "
                               "(CLI: --window BEFORE AFTER)") from None
        if len(w) != 2 or not all(math.isfinite(x) for x in w):
            raise CaptureError(f"{path}: window: expected two finite times (before, after) in s, got {window!r} "
                               "(CLI: --window BEFORE AFTER)")
    if stature is not None:
        stature = _finite_option(path, "stature", stature, "--stature M")
        if not PLAUSIBLE_STATURE[0] <= stature <= PLAUSIBLE_STATURE[1]:
            raise CaptureError(f"{path}: stature: expected a body height in metres within {PLAUSIBLE_STATURE}, "
                               f"got {stature:g} (CLI: --stature M)")
    if kind == "q":
        return _load_q(path, arm, handedness, filter_hz, window, return_fit)
    cap = _read_landmarks(path, pitch, handedness) if kind == "landmarks" else _read_c3d(path, handedness)
    where = f" (pitch {cap.pitch})" if cap.pitch else ""
    n = next(iter(cap.points.values())).shape[0]
    t_src = cap.t0 + np.arange(n) / cap.fs
    _check_jumps(path, cap.points, cap.fs, where)
    assumed = {"handedness": (cap.handedness, cap.sources.get("handedness", "argument"))}
    if stature is not None:
        cap = dataclasses.replace(cap, stature=stature)
        assumed["stature"] = (stature, "argument")
    elif cap.stature is not None:
        assumed["stature"] = (cap.stature, cap.sources.get("stature", "file"))
    fhz = DEFAULT_FILTER_HZ if filter_hz == "auto" else filter_hz
    if fhz and not fhz < 0.5 * cap.fs:
        raise CaptureError(f"{path}: filter_hz {fhz:g} Hz is not below the Nyquist frequency {0.5 * cap.fs:g} Hz")
    pts = {k: (lowpass(v, cap.fs, fhz) if fhz else v) for k, v in cap.points.items()}
    release, source = cap.release, cap.release_source
    if release is None:
        release, source = float(t_src[release_by_rule(t_src, pts["hand"])]), "hand speed rule"
    win = PAPER_WINDOW if window == "auto" else window
    t_abs, start = _grid_window(path, where, cap.t0, cap.fs, n, release, win, shift=window == "auto")
    series = dict(pts) if cap.facing is None else {**pts, "facing": cap.facing}
    if cap.thorax is not None:
        th = lowpass(cap.thorax.reshape(n, 9), cap.fs, fhz).reshape(n, 3, 3) if fhz else cap.thorax
        series.update({f"thorax{j}": th[:, j] for j in range(3)})
    if cap.epicondyles is not None:
        series["epicondyles"] = lowpass(cap.epicondyles, cap.fs, fhz) if fhz else cap.epicondyles
    stacked = _spline_window(t_src, np.stack(list(series.values()), axis=1), t_abs)  # one spline solve
    names = list(series)
    meas = {k: stacked[:, i] for i, k in enumerate(names) if k in JOINT_CENTRES}
    thorax = (thorax_axes(np.stack([stacked[:, names.index(f"thorax{j}")] for j in range(3)], axis=1))
              if cap.thorax is not None else None)
    if arm is None:
        fit_arm, hand_point = subject_arm(meas, cap.stature, cap.handedness, thorax=thorax)
        if "stature" not in assumed:
            assumed["stature"] = (float(fit_arm.stature), "estimated from the upper arm + forearm (de Leva ratios); "
                                  "pass stature= (CLI: --stature M) if known")
    else:
        fit_arm = dataclasses.replace(arm, handedness=cap.handedness)
        wh = float(np.median(np.linalg.norm(meas["hand"] - meas["wrist"], axis=-1)))
        axis = np.asarray(arm.hand_end) / np.linalg.norm(np.asarray(arm.hand_end))
        hand_point = wh * axis
    stack = np.stack([meas[k] for k in JOINT_CENTRES], axis=1)
    facing = stacked[:, names.index("facing")] if cap.facing is not None else None
    if weights is None and thorax is not None:
        weights = THORAX_FIT_WEIGHTS
    epicondyles = None
    if cap.epicondyles is not None:  # its part normal to the humerus: the model's elbow axis has no carrying angle
        e, hum = stacked[:, names.index("epicondyles")], meas["elbow"] - meas["shoulder"]
        hum = hum / np.linalg.norm(hum, axis=-1, keepdims=True)
        epicondyles = e - np.sum(e * hum, axis=-1, keepdims=True) * hum
    q, _ = fit_joint_centres(fit_arm, hand_point, stack, pronation=pronation, weights=weights, facing=facing,
                             thorax=thorax, epicondyles=epicondyles)
    t = presets.TIME_STEP * np.arange(t_abs.size)
    motion = Motion(t=jnp.asarray(t), q=jnp.asarray(q))
    _check_fit(path, where, fit_arm, hand_point, q, stack, t, facing)
    assumed["window"] = (tuple(PAPER_WINDOW) if window == "auto" else tuple(window),
                         "default: the paper's (0.6536 s before, 0.2065 s after release)" if window == "auto"
                         else "argument")
    assumed["filter_hz"] = (fhz, "default: OBP's own 20 Hz" if filter_hz == "auto" else "argument")
    assumed["pronation_deg"] = (math.degrees(pronation), "default: OBP median at foot contact"
                                if pronation == DEFAULT_PRONATION else "argument")
    if not return_fit:
        return motion
    flip = np.array([1.0, -1.0, 1.0]) if cap.handedness == "left" else np.ones(3)
    measured = {k: v * flip for k, v in meas.items()}
    fitted = model_points(fit_arm, hand_point, q)
    angle_file = _joint_angle_file(path) if kind == "landmarks" else None
    err = {k: np.linalg.norm(fitted[k] - measured[k], axis=-1) for k in JOINT_CENTRES}
    idx, _, _ = rule_release(fit_arm, motion)
    report = FitReport(
        residual_rms={k: float(np.sqrt(np.mean(e**2))) for k, e in err.items()},
        residual_max={k: float(e.max()) for k, e in err.items()},
        release_time=float(release), release_source=source, rule_release_time=float(start + t[idx]),
        window_start=float(start), arm=fit_arm, hand_point=np.asarray(hand_point), t=t,
        measured=measured, fitted=fitted, source=str(path), kind=kind, pitch=cap.pitch,
        handedness=cap.handedness, stature=float(fit_arm.stature), filter_hz=fhz, pronation=float(pronation),
        assumed=assumed,
        angles=(compare_joint_angles(angle_file, cap.pitch, t_abs, q)
                if angle_file is not None and cap.pitch is not None and cap.handedness == "right" else None),
        thorax=thorax,
    )
    return motion, report


def _check_fit(path, where, arm, hand_point, q, meas, t, facing):
    """Warn about frames with large residuals, non-anatomical angles, or a trunk facing away."""
    fitted = model_points(dataclasses.replace(arm, handedness="right"), hand_point, q)
    # the arm's joint centres (the hip gives way by design: DEFAULT_WEIGHTS, module docstring)
    err = np.stack([np.linalg.norm(fitted[k] - meas[:, i], axis=-1) for i, k in enumerate(JOINT_CENTRES)
                    if k != "hip"], axis=1)
    bad = np.nonzero(err.max(axis=1) > RESIDUAL_WARNING)[0]
    if bad.size:
        warnings.warn(f"{path}{where}: arm fit residual above {100 * RESIDUAL_WARNING:g} cm at frames {_ranges(bad)} "
                      f"of the window (0-based; up to {100 * err.max():.1f} cm): the model cannot follow the data "
                      "there (outlier, marker swap or a trunk posture the rigid 2-DOF trunk cannot take)",
                      CaptureWarning, stacklevel=4)
    deg = np.degrees(np.asarray(q)[:, 5:9])
    names = ("shoulder horizontal adduction", "shoulder abduction", "shoulder external rotation", "elbow flexion")
    for j, name in enumerate(names):
        lo, hi = presets.JOINT_RANGES_DEG[j]
        out = np.nonzero((deg[:, j] < lo - RANGE_WARNING_DEG) | (deg[:, j] > hi + RANGE_WARNING_DEG))[0]
        if out.size:
            warnings.warn(f"{path}{where}: fitted {name} outside its range ({lo:g} to {hi:g} deg, "
                          f"+-{RANGE_WARNING_DEG:g}) at frames {_ranges(out)} of the window (0-based; "
                          f"{deg[:, j].min():.0f} to {deg[:, j].max():.0f} deg): not an anatomical fit",
                          CaptureWarning, stacklevel=4)
    rates = np.abs(np.gradient(np.degrees(np.asarray(q)[:, 3:5]), np.asarray(t), axis=0))  # theta3, theta4
    fast = np.nonzero(rates.max(axis=1) > TRUNK_RATE_LIMIT_DEG_S)[0]
    if fast.size:
        warnings.warn(f"{path}{where}: fitted trunk rotation rate up to {rates.max():.0f} deg/s at frames "
                      f"{_ranges(fast)} of the window (0-based), above {TRUNK_RATE_LIMIT_DEG_S:.0f} deg/s (1.5 x the "
                      "fastest torso rotation of OBP's 411 fastballs): the fit hops between trunk branches there, "
                      "and the trunk's rates and the arm's kinetics are not a pitcher's", CaptureWarning, stacklevel=4)
    if facing is not None:  # the trunk's left (+y) axis should point to the glove side
        ys = np.asarray(jax.vmap(lambda qq: _frames_rh(arm, qq)[0][4][:, 1])(jnp.asarray(q)))
        to_glove = facing - meas[:, 1]
        cos = np.sum(ys * to_glove, axis=-1) / (np.linalg.norm(to_glove, axis=-1) + 1e-12)
        away = np.nonzero(cos < 0.0)[0]
        if away.size:
            warnings.warn(f"{path}{where}: the fitted trunk faces away from the captured chest (its glove side "
                          f"points away from the glove shoulder) at frames {_ranges(away)} of the window "
                          "(0-based): the fit took the mirrored trunk branch; the motion is not anatomical there",
                          CaptureWarning, stacklevel=4)


def _load_q(path, arm, handedness, filter_hz, window, return_fit):
    t0, fs, q = _read_q(path)
    n = q.shape[0]
    t_src = t0 + np.arange(n) / fs
    q[:, _REVOLUTE] = np.unwrap(q[:, _REVOLUTE], axis=0)  # angles stored wrapped to (-pi, pi]
    if filter_hz not in ("auto", None):
        if not filter_hz < 0.5 * fs:
            raise CaptureError(f"{path}: filter_hz {filter_hz:g} Hz is not below the Nyquist frequency {0.5 * fs:g} Hz")
        q = lowpass(q, fs, filter_hz)
    arm = arm or default_arm()
    if handedness is not None:
        arm = dataclasses.replace(arm, handedness=handedness)
    if window == "auto":
        n_out = int(math.floor((t_src[-1] - t_src[0]) / presets.TIME_STEP + 1e-6)) + 1
        t_abs = t_src[0] + presets.TIME_STEP * np.arange(n_out)
        start, release, source = float(t_src[0]), None, "hand speed rule"
    else:
        m0 = Motion(t=jnp.asarray(t_src - t0), q=jnp.asarray(q))
        idx, _, _ = rule_release(arm, m0)
        release, source = float(t_src[idx]), "hand speed rule"
        t_abs, start = _grid_window(path, "", t0, fs, n, release, window)
    if t_abs.size < 5:
        raise CaptureError(f"{path}: too short: {t_abs.size} samples on the {presets.TIME_STEP} s grid (need 5)")
    qn = _spline_window(t_src, q, np.clip(t_abs, t_src[0], t_src[-1]))
    t = presets.TIME_STEP * np.arange(t_abs.size)
    motion = Motion(t=jnp.asarray(t), q=jnp.asarray(qn))
    if not return_fit:
        return motion
    idx, _, _ = rule_release(arm, motion)
    hand_point = np.asarray(arm.hand_end)
    report = FitReport(
        residual_rms={}, residual_max={}, release_time=float(start + t[idx]) if release is None else release,
        release_source=source, rule_release_time=float(start + t[idx]), window_start=float(start), arm=arm,
        hand_point=hand_point, t=t, measured={}, fitted=model_points(arm, hand_point, qn), source=str(path),
        kind="q", pitch=None, handedness=arm.handedness, stature=float(arm.stature),
        filter_hz=None if filter_hz == "auto" else filter_hz, pronation=float("nan"),
    )
    return motion, report
