"""Import captured pitches: joint-centre CSV, C3D markers or q CSV -> :class:`Motion`.

File I/O and fitting; the core never imports this package. Its modules, one concern each:
:mod:`~jaxpitch.capture.common` (constants, errors, the fit report), :mod:`~jaxpitch.capture.filters`
(low-pass filter, sample checks), :mod:`~jaxpitch.capture.readers` (the three file kinds),
:mod:`~jaxpitch.capture.scaling` (subject scaling), :mod:`~jaxpitch.capture.fit` (inverse
kinematics, on :func:`jaxpitch.kinematics.chain`), :mod:`~jaxpitch.capture.load` (:func:`load_motion`)
and :mod:`~jaxpitch.capture.validate` (an import against OBP's own values for the pitch).
The constants are re-exported here to be read; each module binds its own copy, so an
experiment that changes one (``LIMIT_WEIGHT``) sets it in the module that uses it
(``jaxpitch.capture.fit``). One entry point,
:func:`load_motion`, reads three kinds of file:

``"landmarks"``
    An OpenBiomechanics-style joint-centre CSV (like ``landmarks_1031.csv``):
    columns ``time`` [s], ``lead_hip_{x,y,z}`` (the hip opposite the throwing
    arm), ``shoulder_jc_*``, ``elbow_jc_*``, ``wrist_jc_*``, ``hand_jc_*`` of the
    throwing arm [m]; optional ``session_pitch`` (several pitches in one file)
    and ``BR_time`` (ball release [s]). Stature and handedness are read from
    ``metadata.csv`` (``session_height_m``) and ``poi_metrics.csv``
    (``p_throws``) beside the file when present.
``"c3d"``
    A C3D marker file (through ``ezc3d``, optional: ``pip install "jaxpitch[c3d]"``)
    with the Plug-in-Gait upper-body markers; joint centres are built from the
    markers as documented in :func:`c3d_joint_centres`.
``"q"``
    A plain CSV of the model's coordinates: ``time`` [s] and ``theta0`` ..
    ``theta11`` (theta0-2 in m, theta3-11 in rad, as in docs/model.md), e.g.
    written by :func:`save_motion_csv`. No fitting.

Pipeline for joint centres (landmarks, C3D):

1. Read, validate (missing columns / markers, NaN gaps, units, time grid);
   nothing is filled in or guessed silently: bad files raise :class:`CaptureError`
   naming the file and the problem.
2. Left-handed throwers are mirrored in the world x-z plane (y -> -y), fitted
   with the right-handed chain, and returned with a left-handed arm (same q,
   docs/model.md).
3. Zero-lag low-pass filter of every coordinate: 2nd-order Butterworth run
   forwards and backwards (a 4th-order zero-lag filter, Winter 2009 section 3.4.4),
   cut-off corrected for the double pass so the overall -3 dB point is
   ``filter_hz``; numpy only (:func:`lowpass`). Default 20 Hz, OBP's own cut-off.
4. Release: the file's ``BR_time`` when present, else the paper's rule on the
   filtered hand point (:func:`release_by_rule`; C3D files store no events).
   The window ``[release - before, release + after]`` (default the paper's:
   release 0.6536 s into a 0.860061 s window, Table 3) is resampled by a natural
   cubic spline onto the paper's time step (301 samples, t from 0). With the
   default ``window="auto"`` a recording that ends (or starts) inside the window
   shifts the window into it, so release falls later (earlier) than 0.6536 s:
   both OBP fastballs end 0.19 s after BR_time, and release lands at 0.674 s
   (1031_2) and 0.668 s (1031_3). An explicit ``window=(before, after)`` is
   never shifted; a recording shorter than the window is an error.
5. Subject arm: :func:`subject_arm` scales the upper arm, forearm and trunk
   offset to the median measured distances (and the hand to stature).
   Stature: ``metadata.csv`` beside an OBP CSV, the height in an OBP C3D file
   name, else estimated from the arm lengths (de Leva's ratios).
6. Inverse kinematics of all 12 coordinates, frame by frame
   (:func:`fit_joint_centres`): damped Gauss-Newton (Levenberg-Marquardt) with
   the geometric Jacobian, jitted; a vmapped multi-start (192 starts, in stages
   trunk / arm / wrist / all) for the first frame, then a ``lax.scan`` that warm
   starts each frame from the extrapolation of the previous two. Angles are
   continuous in time (unwrapped). With thorax markers (C3D C7, CLAV, T10,
   STRN; OBP's thorax_prox/dist/ap) theta3, theta4 follow the thorax's heading
   and forward tilt (``THORAX_WEIGHT``) and the hip is not fitted; with the
   epicondyles (C3D) the elbow axis is pulled onto them (``EPICONDYLE_WEIGHT``).
   Without a thorax, a trunk-facing hinge keeps every frame on the anatomical
   trunk branch (``FACING_WEIGHT``; :func:`_lm`). docs/capture.md.
7. Checks: joint centres jumping faster than ``MAX_POINT_SPEED``, arm residuals
   above ``RESIDUAL_WARNING``, angles outside the joint ranges, a trunk facing
   away from the chest: :class:`CaptureWarning` naming the frames. Every
   assumed default is in ``FitReport.assumed``; docs/capture.md has it all.

What joint centres identify: hip -> theta0-2; shoulder -> theta3, theta4
(given the rigid trunk offset); elbow -> theta5, theta6; wrist -> theta7,
theta8; hand point -> only the hand's direction, i.e. 2 of theta9-11. The
rotation of the hand about its own long axis is unobservable, so forearm
pronation theta9 is held by a weak prior at ``pronation`` (default: the OBP
median pronation at foot contact, ``presets.OBP_MEDIAN``); theta10 and theta11
then put the hand point in place. Pass another ``pronation`` if you know better.
theta3/theta4 become ill-conditioned near theta4 = 0 (with the trunk offset in
the y-z plane that is the highest shoulder position above the hip, where the
shoulder's derivatives by theta3 and theta4 are parallel); :func:`subject_arm`
keeps measured shoulders away from it.

Residuals: the model's trunk is rigid, a pitcher's is not (OBP 1031_2: lead hip
-> throwing shoulder 0.55-0.72 m over the window, shortest just after release
as spine and lead hip flex). With the default ``weights`` (hip 0.1) the
shoulder, elbow, wrist and hand are matched to ~1 cm RMS and the hip takes the
trunk's change of length (~5 cm RMS, ~13 cm at worst); with ``weights={"hip": 1}``
hip and shoulder share it (~2.5 cm RMS each).
"""

from __future__ import annotations

from jaxpitch.capture.common import (  # noqa: F401
    JOINT_CENTRES, OBP_COLUMNS, PAPER_WINDOW, DEFAULT_FILTER_HZ, DEFAULT_PRONATION, DEFAULT_WEIGHTS,
    FACING_WEIGHT, FACING_MIN_COS, LIMIT_WEIGHT, PRONATION_PRIOR_WEIGHT, PLAUSIBLE_LENGTHS,
    THORAX_WEIGHT, THORAX_FIT_WEIGHTS, EPICONDYLE_WEIGHT, TRUNK_RATE_LIMIT_DEG_S,
    TRUNK_REACH_MARGIN, RAB_SHOULDER_FRACTION, HAND_MARKER_DEPTH, CaptureError, CaptureWarning,
    MAX_POINT_SPEED, RESIDUAL_WARNING, RANGE_WARNING_DEG, PLAUSIBLE_STATURE, FitReport,
)
from jaxpitch.capture.filters import (  # noqa: F401
    lowpass, butter2_coefficients, release_by_rule,
)
from jaxpitch.capture.readers import (  # noqa: F401
    c3d_joint_centres, c3d_thorax, thorax_axes, save_motion_csv,
)
from jaxpitch.capture.scaling import (  # noqa: F401
    subject_arm, trunk_rotations,
)
from jaxpitch.capture.fit import (  # noqa: F401
    fit_joint_centres, model_points,
)
from jaxpitch.capture.load import (  # noqa: F401
    rule_release, load_motion, JOINT_ANGLE_MAP, compare_joint_angles,
)

__all__ = [
    "CaptureError", "CaptureWarning", "DEFAULT_FILTER_HZ", "EPICONDYLE_WEIGHT", "THORAX_FIT_WEIGHTS",
    "THORAX_WEIGHT", "TRUNK_RATE_LIMIT_DEG_S", "c3d_thorax", "thorax_axes", "trunk_rotations", "DEFAULT_PRONATION", "DEFAULT_WEIGHTS",
    "FACING_MIN_COS", "FACING_WEIGHT", "FitReport", "HAND_MARKER_DEPTH", "JOINT_ANGLE_MAP", "JOINT_CENTRES",
    "LIMIT_WEIGHT", "MAX_POINT_SPEED", "OBP_COLUMNS", "PAPER_WINDOW", "PLAUSIBLE_LENGTHS",
    "PLAUSIBLE_STATURE", "PRONATION_PRIOR_WEIGHT", "RAB_SHOULDER_FRACTION", "RANGE_WARNING_DEG",
    "RESIDUAL_WARNING", "TRUNK_REACH_MARGIN", "butter2_coefficients", "c3d_joint_centres",
    "compare_joint_angles", "fit_joint_centres", "load_motion", "lowpass", "model_points",
    "release_by_rule", "rule_release", "save_motion_csv", "subject_arm",
]
