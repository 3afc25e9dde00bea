"""Kinematic analysis of a pitching motion: speed series, the paper's Table 3, the grouping.

Pure numpy / jax on plain arrays (no plotting, no file I/O), so the results of
any optimiser can be analysed. Paper = "Simulation analysis of the influenced
motion from ball mass and shape in baseball pitching" (``../shared/seed/``),
sections 4-5: Table 3 and the classification into Group (I), Group (II) and
their boundary.

Table 3 and its sign convention
-------------------------------
Table 3 lists, per ball, the maximum speed of the elbow, the wrist and the end
of the hand with the time of each maximum, the ball speed at release with the
release time, the time difference ``dt = t(hand max) - t(release)`` [s] and a
bottom row [m/s^2]. Recomputing that bottom row from the printed rows (all
seven columns agree to < 0.1 %, see ``tests/test_analysis.py``) gives

    hand_ball_rate = (v_ball,release - v_hand,max) / (t_hand,max - t_release)

e.g. the first printed column: (34.88 - 36.48) / 0.0057 = -280.7. Note the
order of the speeds: writing the numerator as v_hand,max - v_ball,release (as
the paper's prose and our brief do) gives the opposite sign of every printed
value. We follow the printed numbers, so a NEGATIVE rate means that the hand
end peaks faster than the ball leaves (small balls, Group I) and a POSITIVE
rate that the ball leaves faster than the hand end ever moves (large balls,
Group II): exactly the paper's "negative -> (I), positive -> (II)".

Column assignment of the printed Table 3: readings R2 and R1
--------------------------------------------------------------
The text of Table 3 in the seed has 8 ball headers but only 7 value columns:
the "Baseball" header sits over the unit column. Two readings are possible:

* R2 (:data:`PAPER_TABLE3_R2`, the default everywhere): the basketball column
  is lost and the 7 columns are baseball .. American football. Evidence: a
  table converter that cuts rows to the header's cell count drops the LAST
  cell; the bottom row then orders by radius; golf has the unique hand peak
  (39.33 m/s) the text singles out; every Group II ball releases late; and
  our handball lands on R2's handball column (hand 29.6 vs 29.3 m/s, dt
  0.0143 vs 0.0143 s). Softball is +187.7 there (the Group II sign of the rate).
* R1 (:data:`PAPER_TABLE3_R1`): the baseball column is lost and the columns are
  golf .. basketball. Then the rate's sign matches the paper's overtaking
  statements and softball is -231.6.

Neither reading is certain; both are kept and the reports compare with both.

Grouping rules (``group_balls(rows, rule=...)``)
-----------------------------------------------
``rule="margin"`` (the default; docs/model.md, "Grouping"): the paper
describes the hand end being slower than the ball near release for big balls
and faster for small ones. The MARGIN at release, ``v_ball - v_hand_end`` at
the release sample [m/s] (:func:`release_margins`), decides: > +MARGIN_TOL ->
Group II, < -MARGIN_TOL -> Group I; "boundary" when |margin| <= MARGIN_TOL.
The margin's range over MARGIN_WINDOW before release is reported beside it
(and the reason says when the speeds cross inside it) but does not relabel:
near release the margin moves by 1-3 m/s per sample for every ball, so a
window test would call nearly all of them boundary. This is the paper's
"overtaking at release"; the old "at any sample
of the acceleration phase" reading fires for every ball on a brief crossing
30-50 ms before release, so it is kept only as a diagnostic
(:func:`ball_faster_intervals`).

``rule="sign"`` (the paper's own criterion, Discussion: "the coincidence
between the sign on the value in the bottom line in Table 3 and the above
classification"): the sign of the bottom row alone, negative -> I, positive ->
II (with ``dt <= 0`` the sign of ``v_ball,release - v_hand,max``, as below);
"boundary" only when no sign can be formed. The paper's softball, its boundary
ball, has a sign in both readings, so this rule cannot give it "boundary".

``rule="rate"`` (for comparison, and for the paper's own rows, which have no
margins): two criteria per ball,

1. the SIGN criterion: the sign of the bottom row of Table 3 (negative -> I,
   positive -> II). When the row has the speeds and ``dt <= 0`` (the hand peaks
   at or before release; never in the paper), the rate's sign no longer tells
   which point is faster, so the sign of ``v_ball,release - v_hand,max`` is used
   (identical to the rate's sign whenever dt > 0).
2. the OVERTAKING criterion (when the row has an ``overtaking`` entry): whether
   the ball centre moves faster than the hand end at some sample of the
   acceleration phase (:func:`overtaking`): True -> II, False -> I.

A ball is ``"boundary"`` when (a) the two criteria disagree, or (b) its
|rate| is below ``boundary_tol`` times the median |rate| of all the balls
given, or (c) no sign can be formed. The bottom row divides by 1-4 samples of
2.87 ms, so its sign flips when the hand peak crosses release by one sample;
it is reported beside the margin, not used for the default labels.

What the rate rule reproduces on the paper's own numbers: with R1 and the
paper's overtaking statements, softball gets "I", not "boundary"; with R2,
softball's +187.7 and the paper's "no overtaking in softball" disagree, and
rule (a) gives "boundary": all of PAPER_GROUPS (basketball, whose column is
lost there, assumed positive with overtaking). The tests show both outcomes.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.kinematics import point_kinematics
from jaxpitch.model import ARM
from jaxpitch.motion import Motion, derivatives
from jaxpitch.release import release_index

__all__ = [
    "BOUNDARY_TOL", "MARGIN_TOL", "MARGIN_WINDOW", "OVERTAKING_SPEED_TOL", "PAPER_GROUPS", "PAPER_OVERTAKING",
    "PAPER_TABLE3", "PAPER_TABLE3_COLUMNS", "PAPER_TABLE3_R1", "PAPER_TABLE3_R2", "PAPER_TABLE3_SHIFTED",
    "POINTS", "RULES", "TABLE3_KEYS", "TABLE3_MERIT_COLUMNS", "TABLE3_MERIT_TOL", "TIME_TOL",
    "acceleration_phase", "ball_faster_intervals", "branch_distances", "branch_labels", "check_events",
    "compare_groups", "group_agreement", "group_balls", "group_balls_explained", "kinematic_series",
    "motion_distance", "overtaking", "pitch_events", "release_margins", "table3_errors", "table3_merit",
    "table3_row", "table3_text",
]

#: Key points of :func:`kinematic_series` (positions, velocities, speeds).
POINTS = ("hip", "shoulder", "elbow", "wrist", "hand_end", "ball_centre")

#: Two times closer than this are equal [s] (the grids here have steps >= 1e-4 s).
TIME_TOL = 1e-9
#: The ball counts as faster than the hand end only by more than this [m/s], so
#: that ties (equal speeds to rounding) are not counted as overtaking.
OVERTAKING_SPEED_TOL = 0.01
#: Default of ``group_balls(boundary_tol=...)``: a rate whose magnitude is below
#: this fraction of the median |rate| of all balls is "boundary" [-]. The
#: paper's smallest |rate| is 0.47 of the median (basketball, 132.1 of 280.7),
#: so 0.2 labels none of the paper's balls by magnitude alone.
BOUNDARY_TOL = 0.2

#: Half-width of the release-margin window: the margin's sign is also read over
#: the samples in [t_release - MARGIN_WINDOW, t_release] [s] (3 samples of the
#: paper's 2.87 ms grid before release, plus the release sample).
MARGIN_WINDOW = 0.0087
#: Release margins |v_ball - v_hand_end| at or below this are "boundary" [m/s]:
#: near release the two speeds change by 0.3-1.5 m/s per 2.87 ms sample
#: (docs/model.md, "Grouping"), so a smaller margin is not a measured sign.
MARGIN_TOL = 0.25
#: The grouping rules of :func:`group_balls` (module docstring).
RULES = ("margin", "rate", "sign")

#: Row keys of :func:`table3_row` that correspond to the rows of Table 3.
TABLE3_KEYS = (
    "elbow_max_speed", "elbow_max_time", "wrist_max_speed", "wrist_max_time",
    "hand_max_speed", "hand_max_time", "ball_release_speed", "release_time",
    "hand_minus_release_time", "hand_ball_rate",
)

#: The paper's classification (section 5, "Discussion").
PAPER_GROUPS = {
    "baseball": "I", "golf": "I", "tennis": "I", "japanese_baseball": "I",
    "softball": "boundary", "handball": "II", "american_football": "II", "basketball": "II",
}

#: Overtaking (ball faster than hand end in the acceleration phase) as the paper's
#: text states it (section 4): seen in handball, American football, basketball
#: (Graphs 4-6), not in baseball (Graph 2, the contrast), golf, Japanese
#: baseball, softball. Tennis is not mentioned (absent here).
PAPER_OVERTAKING = {
    "baseball": False, "golf": False, "japanese_baseball": False, "softball": False,
    "handball": True, "american_football": True, "basketball": True,
}

#: The 7 value columns of the paper's Table 3 in printed order, as printed:
#: (elbow max [m/s], its time [s], wrist max [m/s], its time [s], hand-end max
#: [m/s], its time [s], ball speed at release [m/s], release time [s],
#: t(hand max) - t(release) [s], bottom row [m/s^2]). The second column's wrist
#: time is printed "0.66479", not a sample of the 0.00286687 s grid (likely
#: 0.6479, as in the third column); kept as printed.
PAPER_TABLE3_COLUMNS = (
    (13.32, 0.6163, 24.76, 0.6507, 36.48, 0.6593, 34.88, 0.6536, 0.0057, -280.7),
    (13.70, 0.6163, 25.23, 0.66479, 39.33, 0.6564, 34.92, 0.6536, 0.0028, -1575.0),
    (13.48, 0.6163, 24.43, 0.6479, 37.09, 0.6593, 34.99, 0.6536, 0.0057, -368.4),
    (13.65, 0.6192, 24.69, 0.6507, 36.31, 0.6593, 34.99, 0.6536, 0.0057, -231.6),
    (13.62, 0.6192, 24.47, 0.6507, 33.94, 0.6593, 35.01, 0.6536, 0.0057, 187.7),
    (13.08, 0.6221, 24.43, 0.6565, 29.32, 0.6708, 35.40, 0.6565, 0.0143, 425.2),
    (12.57, 0.6192, 24.33, 0.6565, 33.15, 0.6708, 34.67, 0.6593, 0.0115, 132.1),
)


def _paper_rows(names):
    return {n: dict(zip(TABLE3_KEYS, col)) for n, col in zip(names, PAPER_TABLE3_COLUMNS)}


#: The paper's Table 3, reading R2 (module docstring; the default): the columns
#: are baseball .. American football, basketball's column lost. Keys as
#: :func:`table3_row`.
PAPER_TABLE3_R2 = _paper_rows(presets.BALL_ORDER[:-1])

#: The paper's Table 3, reading R1: the same columns as golf .. basketball, the
#: baseball column lost (its header sits over the unit column).
PAPER_TABLE3_R1 = _paper_rows(presets.BALL_ORDER[1:])

#: Former names: reading A = R1, reading B = R2.
PAPER_TABLE3 = PAPER_TABLE3_R1
PAPER_TABLE3_SHIFTED = PAPER_TABLE3_R2


# --------------------------------------------------------------------------
# Series
# --------------------------------------------------------------------------
@jax.jit
def _series_core(arm, motion, ball):
    """Point kinematics (held ball) and the release, in one compiled program."""
    qd, qdd = derivatives(motion.q, motion.dt)
    pk = point_kinematics(arm, motion.q, qd, qdd, ball)
    rel = release_index(arm, motion, ball)
    jerk = derivatives(pk.acceleration["hand_end"], motion.dt)[0]
    return pk, rel, jerk


def kinematic_series(arm, motion: Motion, ball) -> dict:
    """Positions, velocities, speeds, hand-end acceleration and jerk, and the release.

    The ball is held over the whole grid (its centre is the point of the hand
    where the ball sits; after release this is where a held ball would be).
    Velocities and the hand-end acceleration are those of
    :func:`jaxpitch.kinematics.point_kinematics` with ``qd, qdd`` from
    :func:`jaxpitch.motion.derivatives` (v = J qd, a = J qdd + dJ/dt qd). The
    jerk is the first derivative of that acceleration by the same
    finite-difference scheme, ``derivatives(acceleration, dt)[0]`` (central
    second-order inside, one-sided second-order at the ends).

    Args:
      arm: :class:`jaxpitch.model.ArmModel`.
      motion: :class:`jaxpitch.motion.Motion`, grid t [s] (N,), q [m, rad] (N, 12).
      ball: :class:`jaxpitch.balls.Ball` (unbatched).
    Returns:
      dict of numpy arrays: ``t`` [s] (N,), ``dt`` [s] (); for each p in
      :data:`POINTS`: ``p_position`` [m] (N, 3), ``p_velocity`` [m/s] (N, 3),
      ``p_speed`` [m/s] (N,); ``hand_end_acceleration`` [m/s^2] (N, 3),
      ``hand_end_jerk`` [m/s^3] (N, 3), their norms
      ``hand_end_acceleration_norm``, ``hand_end_jerk_norm`` (N,); ``release``:
      dict from :func:`jaxpitch.release.release_index` with ``index`` (int),
      ``valid`` (bool), ``time`` [s], ``speed`` [m/s], ``horizontal_speed``
      [m/s], ``position`` [m] (3,), ``velocity`` [m/s] (3,).
    """
    pk, rel, jerk = _series_core(arm, motion, ball)  # one compile for every ball (labels are not traced)
    out = {"t": np.asarray(motion.t, dtype=float), "dt": float(motion.dt)}
    for p in POINTS:
        out[f"{p}_position"] = np.asarray(pk.position[p], dtype=float)
        out[f"{p}_velocity"] = np.asarray(pk.velocity[p], dtype=float)
        out[f"{p}_speed"] = np.linalg.norm(out[f"{p}_velocity"], axis=-1)
    out["hand_end_acceleration"] = np.asarray(pk.acceleration["hand_end"], dtype=float)
    out["hand_end_jerk"] = np.asarray(jerk, dtype=float)
    out["hand_end_acceleration_norm"] = np.linalg.norm(out["hand_end_acceleration"], axis=-1)
    out["hand_end_jerk_norm"] = np.linalg.norm(out["hand_end_jerk"], axis=-1)
    out["release"] = {
        "index": int(rel.index), "valid": bool(rel.valid), "time": float(rel.time),
        "speed": float(rel.speed), "horizontal_speed": float(rel.horizontal_speed),
        "position": np.asarray(rel.position, dtype=float), "velocity": np.asarray(rel.velocity, dtype=float),
    }
    return out


def _release_info(t, series, release):
    """(index, time [s], ball speed [m/s]) of a release given as dict or Release."""
    t = np.asarray(t, dtype=float)
    get = release.get if isinstance(release, dict) else (lambda k, d=None: getattr(release, k, d))
    idx = get("index")
    time = get("time")
    if idx is None:
        if time is None:
            raise ValueError("release: expected an 'index' or a 'time'")
        idx = int(np.argmin(np.abs(t - float(time))))
    idx = int(np.asarray(idx))
    if not 0 <= idx < t.size:
        raise ValueError(f"release: index {idx} outside the grid of {t.size} samples")
    time = float(t[idx]) if time is None else float(np.asarray(time))
    speed = get("speed")
    if speed is None:
        if "ball_centre_speed" not in series:
            raise ValueError("release: expected a 'speed', or series['ball_centre_speed']")
        speed = series["ball_centre_speed"][idx]
    return idx, time, float(np.asarray(speed))


# --------------------------------------------------------------------------
# Overtaking
# --------------------------------------------------------------------------
def acceleration_phase(series, release) -> tuple[int, int]:
    """First and last sample (inclusive) of the acceleration phase.

    The acceleration phase ends at release; it starts at the last minimum of
    the ball speed before release, i.e. it is the run of samples, ending at
    release, over which the (held) ball speed rises monotonically.

    Args:
      series: dict with ``ball_centre_speed`` [m/s] (N,) (and ``t`` [s] (N,)).
      release: dict / Release with ``index`` (or ``time``).
    Returns:
      (i0, i1) sample indices, i1 = release index.
    """
    speed = np.asarray(series["ball_centre_speed"], dtype=float)
    t = series.get("t", np.arange(speed.size, dtype=float))
    i1, _, _ = _release_info(t, series, release)
    i0 = i1
    while i0 > 0 and speed[i0 - 1] < speed[i0]:
        i0 -= 1
    return i0, i1


def ball_faster_intervals(series, release, speed_tol: float = OVERTAKING_SPEED_TOL) -> list:
    """Time intervals of the acceleration phase where the ball is faster than the hand end.

    Args:
      series: dict with ``t`` [s] (N,), ``ball_centre_speed`` and ``hand_end_speed`` [m/s] (N,).
      release: dict / Release with ``index`` (or ``time``).
      speed_tol: margin [m/s] by which the ball must be faster.
    Returns:
      list of (t_start, t_end) [s], the first and last sample of each run of
      samples (within :func:`acceleration_phase`) with
      v_ball > v_hand_end + speed_tol; empty when there is none.
    """
    t = np.asarray(series["t"], dtype=float)
    i0, i1 = acceleration_phase(series, release)
    faster = (np.asarray(series["ball_centre_speed"]) - np.asarray(series["hand_end_speed"]) > speed_tol)[i0:i1 + 1]
    out, start = [], None
    for k, f in enumerate(faster):
        if f and start is None:
            start = k
        if start is not None and (not f or k == faster.size - 1):
            end = k if f else k - 1
            out.append((float(t[i0 + start]), float(t[i0 + end])))
            start = None
    return out


def overtaking(series, release, speed_tol: float = OVERTAKING_SPEED_TOL) -> bool:
    """Whether the ball moves faster than the hand end somewhere in the acceleration phase.

    The paper's "overtaking phenomenon between the hand velocity and the ball
    velocity in the acceleration phase" (Graphs 4-6). See
    :func:`ball_faster_intervals` for the intervals and the arguments.
    """
    return bool(ball_faster_intervals(series, release, speed_tol))


def release_margins(series, release, window: float = MARGIN_WINDOW) -> dict:
    """The ball-centre minus hand-end speed margin at release and just before it.

    Args:
      series: dict with ``t`` [s] (N,), ``ball_centre_speed`` and ``hand_end_speed`` [m/s] (N,).
      release: dict / Release with ``index`` (or ``time``).
      window: look-back [s]: the samples with t_release - window <= t <= t_release.
    Returns:
      dict: ``release_margin`` = v_ball - v_hand_end at the release sample [m/s]
      (> 0: the ball is faster, the paper's overtaking at release);
      ``margin_window_min`` / ``margin_window_max`` over the window [m/s];
      ``margin_window`` the window [s].
    Raises:
      ValueError: a negative window, or speed series not shaped like t.
    """
    if not window >= 0:
        raise ValueError(f"window: expected a look-back >= 0 s, got {window}")
    t = np.asarray(series["t"], dtype=float)
    vb = np.asarray(series["ball_centre_speed"], dtype=float)
    vh = np.asarray(series["hand_end_speed"], dtype=float)
    for name, v in (("ball_centre_speed", vb), ("hand_end_speed", vh)):
        if v.shape != t.shape:
            raise ValueError(f"series[{name!r}]: expected shape {t.shape} like t, got {v.shape}")
    idx, t_rel, _ = _release_info(t, series, release)
    margin = vb - vh
    inside = (t >= t_rel - window - TIME_TOL) & (np.arange(t.size) <= idx)
    return {"release_margin": float(margin[idx]), "margin_window_min": float(margin[inside].min()),
            "margin_window_max": float(margin[inside].max()), "margin_window": float(window)}


# --------------------------------------------------------------------------
# Pitch events (published ranges)
# --------------------------------------------------------------------------
def pitch_events(t, q, release_index: int, release_speed: float) -> dict:
    """Event kinematics of a pitch, as the published ranges define them.

    Events: ball release BR (the given sample, e.g. the paper's rule), maximum
    shoulder external rotation MER (the maximum of theta7 before BR), foot
    contact FC = BR - presets.FOOT_CONTACT_BEFORE_RELEASE (the model has no
    legs; the OBP median interval). Velocities by :func:`jaxpitch.motion.derivatives`.

    Args:
      t: sample times [s] (N,); q: joint coordinates [m, rad] (N, 12);
      release_index: the release sample; release_speed: ball speed there [m/s].
    Returns:
      dict (keys of presets.PUBLISHED_EVENT_RANGES, degrees and deg/s):
      ``max_shoulder_external_rotation``, ``shoulder_abduction_br``,
      ``elbow_flexion_fc``, ``elbow_flexion_mer``, ``max_elbow_extension_velocity``
      (largest extension rate from FC to BR + MIR interval),
      ``max_shoulder_internal_rotation_velocity`` (from MER to BR + 0.1 s),
      ``release_speed`` [m/s], ``mer_before_release`` [s]; and the event times
      ``fc_time``, ``mer_time``, ``release_time`` [s].
    """
    t = np.asarray(t, dtype=float)
    q = np.asarray(q, dtype=float)
    if q.shape != (t.size, 12):
        raise ValueError(f"q: expected shape ({t.size}, 12) like t, got {q.shape}")
    i_br = int(release_index)
    if not 0 < i_br < t.size:
        raise ValueError(f"release_index: expected a sample inside the grid (1..{t.size - 1}), got {i_br}")
    dt = float(t[1] - t[0])
    deg = np.degrees(q[:, 5:])
    vel = np.degrees(np.asarray(derivatives(q[:, 5:], dt)[0]))
    i_mer = int(np.argmax(deg[: i_br + 1, 2]))
    i_fc = int(np.clip(np.rint(i_br - presets.FOOT_CONTACT_BEFORE_RELEASE / dt), 0, t.size - 1))
    i_mir = int(min(t.size, i_br + round(presets.MIR_AFTER_RELEASE / dt) + 1))
    i_end = int(min(t.size, i_br + round(0.1 / dt) + 1))
    return {
        "max_shoulder_external_rotation": float(deg[i_mer, 2]),
        "shoulder_abduction_br": float(deg[i_br, 1]),
        "elbow_flexion_fc": float(deg[i_fc, 3]),
        "elbow_flexion_mer": float(deg[i_mer, 3]),
        "max_elbow_extension_velocity": float(-vel[i_fc:i_mir, 3].min()),
        "max_shoulder_internal_rotation_velocity": float(-vel[i_mer:i_end, 2].min()),
        "release_speed": float(release_speed),
        "mer_before_release": float(t[i_br] - t[i_mer]),
        "fc_time": float(t[i_fc]), "mer_time": float(t[i_mer]), "release_time": float(t[i_br]),
    }


def check_events(events: dict, ranges: dict | None = None) -> list:
    """Compare event kinematics with published ranges.

    Args:
      events: from :func:`pitch_events`.
      ranges: name -> (low, high, unit, source); default presets.PUBLISHED_EVENT_RANGES.
    Returns:
      list of dicts (name, value, low, high, unit, inside, source), in the order of ``ranges``.
    """
    ranges = presets.PUBLISHED_EVENT_RANGES if ranges is None else ranges
    out = []
    for name, (lo, hi, unit, source) in ranges.items():
        v = float(events[name])
        out.append({"name": name, "value": v, "low": lo, "high": hi, "unit": unit,
                    "inside": bool(lo <= v <= hi), "source": source})
    return out


# --------------------------------------------------------------------------
# Table 3
# --------------------------------------------------------------------------
def table3_row(t, series, release, time_tol: float = TIME_TOL) -> dict:
    """One column of the paper's Table 3 from speed series and the release.

    Maxima are taken over the whole grid, at grid samples (as the paper's
    times are). The bottom row follows the printed numbers (module docstring):
    ``hand_ball_rate = (ball_release_speed - hand_max_speed) /
    hand_minus_release_time``. When the time difference is zero (|dt| <=
    ``time_tol``: the hand end peaks at the release sample) the quotient is
    undefined: ``hand_ball_rate`` is NaN and ``rate_defined`` False; the sign
    of ``hand_minus_ball_speed`` still tells which point is faster (and
    :func:`group_balls` uses it). The paper never has dt = 0.

    Args:
      t: sample times [s] (N,).
      series: dict with ``elbow_speed``, ``wrist_speed``, ``hand_end_speed``
        [m/s] (N,), optionally ``ball_centre_speed`` [m/s] (N,) (as from
        :func:`kinematic_series`).
      release: dict / :class:`jaxpitch.release.Release` with ``index`` (or
        ``time``) and ``speed`` [m/s] (else read from ``ball_centre_speed``).
      time_tol: times closer than this are equal [s].
    Returns:
      dict: ``elbow_max_speed`` [m/s], ``elbow_max_time`` [s], ``wrist_max_*``,
      ``hand_max_*`` (hand end), ``ball_release_speed`` [m/s], ``release_time``
      [s], ``hand_minus_release_time`` [s], ``hand_ball_rate`` [m/s^2],
      ``rate_defined`` (bool), ``hand_minus_ball_speed`` = v_hand,max -
      v_ball,release [m/s]; with ``ball_centre_speed`` also ``overtaking``
      (bool) and ``ball_faster_intervals`` (list of (t0, t1) [s]) of the
      acceleration phase, and the margins of :func:`release_margins`.
    """
    t = np.asarray(t, dtype=float)
    idx, t_rel, v_rel = _release_info(t, series, release)
    row = {}
    for name, key in (("elbow", "elbow_speed"), ("wrist", "wrist_speed"), ("hand", "hand_end_speed")):
        s = np.asarray(series[key], dtype=float)
        if s.shape != t.shape:
            raise ValueError(f"series[{key!r}]: expected shape {t.shape} like t, got {s.shape}")
        i = int(np.argmax(s))
        row[f"{name}_max_speed"] = float(s[i])
        row[f"{name}_max_time"] = float(t[i])
    row["ball_release_speed"] = v_rel
    row["release_time"] = t_rel
    dt = row["hand_max_time"] - t_rel
    defined = abs(dt) > time_tol
    row["hand_minus_release_time"] = dt if defined else 0.0
    row["hand_minus_ball_speed"] = row["hand_max_speed"] - v_rel
    row["hand_ball_rate"] = (v_rel - row["hand_max_speed"]) / dt if defined else math.nan
    row["rate_defined"] = bool(defined)
    if "ball_centre_speed" in series:
        s = dict(series, t=t)
        intervals = ball_faster_intervals(s, {"index": idx})
        row["overtaking"] = bool(intervals)
        row["ball_faster_intervals"] = intervals
        if "hand_end_speed" in series:
            row.update(release_margins(s, {"index": idx}))
    return row


# --------------------------------------------------------------------------
# Grouping
# --------------------------------------------------------------------------
def _sign_value(row):
    """The value whose sign is the sign criterion (module docstring), and its source."""
    rate = row.get("hand_ball_rate", math.nan)
    rate = math.nan if rate is None else float(rate)
    dt = row.get("hand_minus_release_time")
    if math.isfinite(rate) and (dt is None or dt > 0):
        return rate, "rate"
    if "ball_release_speed" in row and "hand_max_speed" in row:
        return float(row["ball_release_speed"]) - float(row["hand_max_speed"]), "speed difference"
    return rate, "rate"


def _margin_label(name, row, margin_tol):
    for key in ("release_margin", "margin_window_min", "margin_window_max"):
        if key not in row or row[key] is None or not math.isfinite(float(row[key])):
            raise ValueError(f"rows[{name!r}]: rule 'margin' needs a finite {key!r} "
                             "(table3_row with ball_centre_speed and hand_end_speed)")
    m, lo, hi = float(row["release_margin"]), float(row["margin_window_min"]), float(row["margin_window_max"])
    reason = f"margin at release {m:+.2f} m/s (window {lo:+.2f}..{hi:+.2f})"
    if abs(m) <= margin_tol:
        return "boundary", reason + f"; |margin| <= {margin_tol:g} m/s"
    if lo < -margin_tol and hi > margin_tol:
        reason += "; the speeds cross inside the window"
    return ("II", reason + " -> ball faster -> II") if m > 0 else ("I", reason + " -> hand faster -> I")


def _sign_label(row):
    value, source = _sign_value(row)
    if not math.isfinite(value) or value == 0.0:
        return "boundary", f"no sign: {source} is {value}"
    return ("II", f"{source} {value:+.4g} -> II") if value > 0 else ("I", f"{source} {value:+.4g} -> I")


def _rate_label(row, scale, boundary_tol):
    value, source = _sign_value(row)
    if not math.isfinite(value) or value == 0.0:
        return "boundary", f"no sign: {source} is {value}"
    by_sign = "II" if value > 0 else "I"
    reason = f"{source} {value:+.4g} -> {by_sign}"
    over = row.get("overtaking")
    if over is not None:
        by_over = "II" if over else "I"
        reason += f"; overtaking {bool(over)} -> {by_over}"
        if by_over != by_sign:
            return "boundary", reason + "; criteria disagree"
    rate = row.get("hand_ball_rate")
    if source == "rate" and math.isfinite(scale) and abs(float(rate)) < boundary_tol * scale:
        return "boundary", reason + f"; |rate| < {boundary_tol:g} x median |rate| {scale:.4g}"
    return by_sign, reason


def group_balls_explained(rows: dict, boundary_tol: float = BOUNDARY_TOL, rule: str = "margin",
                          margin_tol: float = MARGIN_TOL) -> dict:
    """:func:`group_balls` with the reason of each label.

    Returns:
      dict name -> (label, reason), label "I" | "II" | "boundary", reason a
      short text naming the criteria that decided.
    """
    if rule not in RULES:
        raise ValueError(f"rule: expected one of {RULES}, got {rule!r}")
    if boundary_tol < 0:
        raise ValueError(f"boundary_tol: expected >= 0, got {boundary_tol}")
    if not margin_tol >= 0:
        raise ValueError(f"margin_tol: expected >= 0 m/s, got {margin_tol}")
    if rule == "margin":
        return {name: _margin_label(name, row, margin_tol) for name, row in rows.items()}
    if rule == "sign":
        return {name: _sign_label(row) for name, row in rows.items()}
    rates = [abs(float(r["hand_ball_rate"])) for r in rows.values()
             if r.get("hand_ball_rate") is not None and math.isfinite(float(r["hand_ball_rate"]))]
    scale = float(np.median(rates)) if rates else math.nan
    return {name: _rate_label(row, scale, boundary_tol) for name, row in rows.items()}


def group_balls(rows: dict, boundary_tol: float = BOUNDARY_TOL, rule: str = "margin",
                margin_tol: float = MARGIN_TOL) -> dict:
    """Classify balls into the paper's Group "I", Group "II" or their "boundary".

    Rules (module docstring): ``"margin"`` (default): the sign of
    v_ball - v_hand_end at release (> 0 -> II), "boundary" when its magnitude
    is <= ``margin_tol`` [m/s] (the margin's range over MARGIN_WINDOW before
    release is reported in the reason). ``"sign"``: the paper's own criterion,
    the sign of Table 3's bottom row alone (> 0 -> II), "boundary" only when no
    sign exists. ``"rate"``: the sign of Table 3's bottom row and, where a row has
    ``overtaking``, the acceleration-phase overtaking (True -> II); "boundary"
    when the two disagree, when |rate| < ``boundary_tol`` x median |rate| over
    all rows, or when no sign exists.

    Args:
      rows: dict name -> row as from :func:`table3_row` (rule "margin":
        ``release_margin``, ``margin_window_min/max`` [m/s]; rule "rate": at
        least ``hand_ball_rate`` [m/s^2], optionally ``overtaking``,
        ``hand_minus_release_time``, ``ball_release_speed``, ``hand_max_speed``).
      boundary_tol: relative magnitude below which a rate is "boundary" [-] (rule "rate").
      rule: "margin" or "rate".
      margin_tol: margin [m/s] at or below which a ball is "boundary" (rule "margin").
    Returns:
      dict name -> "I" | "II" | "boundary".
    Raises:
      ValueError: an unknown rule, a negative tolerance, or (rule "margin") a
      row without its margins, naming the row and the field.
    """
    return {n: lab for n, (lab, _) in group_balls_explained(rows, boundary_tol, rule, margin_tol).items()}


def compare_groups(ours: dict, paper: dict = PAPER_GROUPS) -> list:
    """Side-by-side labels: list of dicts (ball, ours, paper, agree), in presets.BALL_ORDER.

    A ball present in only one of the two has None for the other and agree False.
    """
    names = [n for n in presets.BALL_ORDER if n in ours or n in paper]
    names += [n for n in list(ours) + list(paper) if n not in names]
    names = list(dict.fromkeys(names))
    return [{"ball": n, "ours": ours.get(n), "paper": paper.get(n),
             "agree": ours.get(n) is not None and ours.get(n) == paper.get(n)} for n in names]


def group_agreement(ours: dict, paper: dict = PAPER_GROUPS) -> tuple[int, int]:
    """How many of ``ours``' labels agree with the paper's: (agreeing, compared).

    Compared are the balls labelled in both (a custom ball, without a paper group, is not counted).
    """
    both = [n for n in ours if paper.get(n) is not None and ours[n] is not None]
    return sum(1 for n in both if ours[n] == paper[n]), len(both)


# --------------------------------------------------------------------------
# Table 3 against the paper, as a figure of merit
# --------------------------------------------------------------------------
#: Columns of Table 3 compared with the paper as relative errors (:func:`table3_merit`): the three
#: peak speeds [m/s], the ball's release speed [m/s] and the release time [s, from the start of the
#: paper's 0.860 s grid, so its relative error is small by construction].
TABLE3_MERIT_COLUMNS = ("elbow_max_speed", "wrist_max_speed", "hand_max_speed", "ball_release_speed", "release_time")
#: A column of a ball is "within" the paper when |ours / paper - 1| <= this [-] [ours: the
#: project's goal for Table 3, README "Table 3"].
TABLE3_MERIT_TOL = 0.10


def table3_errors(rows: dict, paper: dict = PAPER_TABLE3_R2, columns=TABLE3_MERIT_COLUMNS) -> dict:
    """Relative error of each ball's Table 3 row against the paper's: ours / paper - 1.

    Args:
      rows: dict name -> row (:func:`table3_row`; at least ``columns``).
      paper: dict name -> paper row (:data:`PAPER_TABLE3_R2` or :data:`PAPER_TABLE3_R1`).
      columns: the keys compared (default :data:`TABLE3_MERIT_COLUMNS`).
    Returns:
      dict name -> {column: relative error [-]}, for the balls of ``rows`` that ``paper`` has, in
      ``rows``' order; a column missing or non-finite on either side is None.
    """
    out = {}
    for n, row in rows.items():
        if n not in paper:
            continue
        errs = {}
        for c in columns:
            ours, ref = row.get(c), paper[n].get(c)
            ok = ours is not None and ref is not None and math.isfinite(float(ours)) and math.isfinite(float(ref)) \
                and float(ref) != 0.0
            errs[c] = float(ours) / float(ref) - 1.0 if ok else None
        out[n] = errs
    return out


def table3_merit(rows: dict, paper: dict = PAPER_TABLE3_R2, columns=TABLE3_MERIT_COLUMNS,
                 tol: float = TABLE3_MERIT_TOL) -> dict:
    """Table 3 against one reading of the paper: relative errors and, per column, the count within ``tol``.

    Args: rows, paper, columns: as :func:`table3_errors`; tol: |relative error| counted as within [-].
    Returns:
      dict: ``errors`` (:func:`table3_errors`), ``within`` (column -> number of balls with
      |error| <= tol), ``compared`` (column -> number of balls with an error), ``tolerance`` (tol).
    """
    if not tol >= 0:
        raise ValueError(f"tol: expected a relative tolerance >= 0, got {tol}")
    errors = table3_errors(rows, paper, columns)
    within = {c: sum(1 for e in errors.values() if e[c] is not None and abs(e[c]) <= tol) for c in columns}
    compared = {c: sum(1 for e in errors.values() if e[c] is not None) for c in columns}
    return {"errors": errors, "within": within, "compared": compared, "tolerance": float(tol)}


# --------------------------------------------------------------------------
# Branches: distances between motions, and the label of each optimum
# --------------------------------------------------------------------------
def motion_distance(q_a, q_b):
    """RMS and largest distance of two motions over the arm's coordinates theta5..theta11 and all samples.

    Pure jax.numpy: jit-able and vmappable (``jax.vmap(motion_distance, (0, None))`` gives every
    motion of a batch against one). Angles are not wrapped (the joints' ranges are narrower than 2 pi).

    Args:
      q_a, q_b: joint coordinates [m, rad] (N, 12) on one grid.
    Returns:
      (rms, max): () arrays [rad], sqrt(mean over samples and the 7 coordinates of (q_a - q_b)^2) and
      max |q_a - q_b| over the same.
    Raises:
      ValueError: the shapes differ or are not (N, 12).
    """
    q_a, q_b = jnp.asarray(q_a), jnp.asarray(q_b)
    if q_a.shape != q_b.shape or q_a.ndim != 2 or q_a.shape[-1] != 12:
        raise ValueError(f"q_a, q_b: expected two (N, 12) motions on one grid, got {q_a.shape} and {q_b.shape}")
    d = q_a[:, ARM] - q_b[:, ARM]
    return jnp.sqrt(jnp.mean(d * d)), jnp.max(jnp.abs(d))


@jax.jit
def _distances(q_optima, q_initial, ref):
    from_initial = jax.vmap(motion_distance, (0, None))(q_optima, q_initial)
    pairwise = jax.vmap(lambda a: jax.vmap(motion_distance, (None, 0))(a, q_optima))(q_optima)
    return from_initial, (pairwise[0][:, ref], pairwise[1][:, ref]), pairwise[0]


def branch_distances(q_optima, q_initial, reference: int = 0) -> dict:
    """Every optimum's distance from the initial motion and from the reference ball's optimum.

    Args:
      q_optima: the optima [m, rad] (B, N, 12); q_initial: the initial motion [m, rad] (N, 12);
      reference: index of the reference ball in ``q_optima`` (0 <= reference < B).
    Returns:
      dict of numpy arrays [rad] (:func:`motion_distance` over theta5..theta11 and all samples):
      ``rms_from_initial``, ``max_from_initial``, ``rms_from_reference``, ``max_from_reference``
      (B,), and ``pairwise_rms`` (B, B), the RMS distance of every pair of optima.
    """
    q_optima = np.asarray(q_optima, dtype=float)
    q_initial = np.asarray(q_initial, dtype=float)
    if q_optima.ndim != 3 or q_optima.shape[1:] != q_initial.shape:
        raise ValueError(f"q_optima: expected (B, N, 12) on q_initial's grid {q_initial.shape}, got {q_optima.shape}")
    if not 0 <= int(reference) < q_optima.shape[0]:
        raise ValueError(f"reference: expected an index in 0..{q_optima.shape[0] - 1}, got {reference}")
    (ri, mi), (rr, mr), pair = jax.device_get(_distances(q_optima, q_initial, int(reference)))
    return {"rms_from_initial": np.asarray(ri), "max_from_initial": np.asarray(mi),
            "rms_from_reference": np.asarray(rr), "max_from_reference": np.asarray(mr),
            "pairwise_rms": np.asarray(pair)}


def _branch_name(k: int) -> str:
    """The k-th branch label: A, B, ..., Z, then A1, B1, ..."""
    return chr(ord("A") + k % 26) + (str(k // 26) if k >= 26 else "")


def branch_labels(pairwise_rms, reference: int = 0, threshold: float = presets.BRANCH_RMS_THRESHOLD) -> list:
    """A branch label per optimum, by leader clustering of their RMS distances (docs/model.md, "Branches").

    The reference optimum leads branch "A". The others, in order, join the first branch (in the order
    the branches were opened) whose leader is within ``threshold`` [rad] RMS of them, else open the
    next branch ("B", "C", ...) and lead it. So every optimum within ``threshold`` of the reference's
    is "A", and a non-finite distance never joins a branch.

    Args:
      pairwise_rms: RMS distances of every pair of optima [rad] (B, B) (:func:`branch_distances`).
      reference: index of the reference optimum; threshold: the largest RMS distance to a leader [rad]
        (default presets.BRANCH_RMS_THRESHOLD).
    Returns:
      list of B labels.
    """
    d = np.asarray(pairwise_rms, dtype=float)
    if d.ndim != 2 or d.shape[0] != d.shape[1] or d.shape[0] == 0:
        raise ValueError(f"pairwise_rms: expected a square (B, B) matrix, got {d.shape}")
    if not 0 <= int(reference) < d.shape[0]:
        raise ValueError(f"reference: expected an index in 0..{d.shape[0] - 1}, got {reference}")
    if not threshold >= 0:
        raise ValueError(f"threshold: expected an RMS distance >= 0 rad, got {threshold}")
    leaders, labels = [int(reference)], [None] * d.shape[0]
    labels[int(reference)] = _branch_name(0)
    for i in range(d.shape[0]):
        if labels[i] is not None:
            continue
        k = next((k for k, j in enumerate(leaders) if np.isfinite(d[i, j]) and d[i, j] <= threshold), None)
        if k is None:
            k = len(leaders)
            leaders.append(i)
        labels[i] = _branch_name(k)
    return labels


_TABLE3_LABELS = (
    ("elbow_max_speed", "elbow max [m/s]", "{:.2f}"), ("elbow_max_time", "  time [s]", "{:.4f}"),
    ("wrist_max_speed", "wrist max [m/s]", "{:.2f}"), ("wrist_max_time", "  time [s]", "{:.4f}"),
    ("hand_max_speed", "hand max [m/s]", "{:.2f}"), ("hand_max_time", "  time [s]", "{:.4f}"),
    ("ball_release_speed", "ball release [m/s]", "{:.2f}"), ("release_time", "  time [s]", "{:.4f}"),
    ("hand_minus_release_time", "t_hand - t_rel [s]", "{:.4f}"),
    ("hand_ball_rate", "rate [m/s^2]", "{:.1f}"),
    ("release_margin", "v_ball-v_hand [m/s]", "{:+.2f}"),
)


def table3_text(rows: dict, paper: dict | None = PAPER_TABLE3_R2) -> str:
    """Table 3 as plain text: ours per ball, and the paper's value beside it where known.

    Args:
      rows: dict name -> row (:func:`table3_row`), columns in that order.
      paper: dict name -> paper row (default :data:`PAPER_TABLE3_R2`), or None.
    Returns:
      the table, one line per quantity; cells "ours (paper)" or "ours (-)".
    """
    names = list(rows)
    width = 20
    lines = ["".ljust(20) + "".join(n[:width - 1].rjust(width) for n in names)]
    for key, label, fmt in _TABLE3_LABELS:
        cells = []
        for n in names:
            val = rows[n].get(key, math.nan)
            cell = fmt.format(val)
            if paper is not None:
                pv = paper.get(n, {}).get(key)
                cell += " (" + ("-" if pv is None else fmt.format(pv)) + ")"
            cells.append(cell.rjust(width))
        lines.append(label.ljust(20) + "".join(cells))
    return "\n".join(lines)
