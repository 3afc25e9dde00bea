"""Constants, errors and the fit report shared by the capture modules (see :mod:`jaxpitch.capture`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from jaxpitch import presets
from jaxpitch.model import ArmModel


#: Joint centres fitted, in order (the opposite hip, then the throwing arm).
JOINT_CENTRES = ("hip", "shoulder", "elbow", "wrist", "hand")
#: OBP landmark column prefixes of each joint centre (``<prefix>_x`` etc.).
OBP_COLUMNS = {"hip": "lead_hip", "shoulder": "shoulder_jc", "elbow": "elbow_jc", "wrist": "wrist_jc", "hand": "hand_jc"}
#: (before, after) release [s]: release 0.6536 s into the paper's 0.860061 s window (Table 3).
PAPER_WINDOW = (presets.DEFAULT_RELEASE_TIME, presets.MOTION_DURATION - presets.DEFAULT_RELEASE_TIME)
#: Default low-pass cut-off [Hz]: the one OBP used for its own processed data (README there).
DEFAULT_FILTER_HZ = 20.0
#: Forearm pronation held by the prior [rad]: OBP median at foot contact (12.3 deg).
DEFAULT_PRONATION = math.radians(presets.OBP_MEDIAN["elbow_pronation_fp"])
#: Default weights of the joint centres in the fit. The model's trunk is rigid, the
#: real one is not (OBP 1031_2: lead hip -> shoulder 0.55-0.72 m over the window,
#: as the spine and lead hip flex towards release), so the hip, which only places
#: the chain's root, gives way: the shoulder and arm points, which drive the arm's
#: dynamics, are matched first and the hip residual is then about the trunk
#: length's deviation from its median.
DEFAULT_WEIGHTS = {"hip": 0.1, "shoulder": 1.0, "elbow": 1.0, "wrist": 1.0, "hand": 1.0}
#: Weight of the trunk-facing hinge [m]: a trunk whose glove side points straight away
#: from the captured glove shoulder (cos = -1) costs as much as 1.2 m of residual, so the
#: fit keeps the anatomical branch and lets the (down-weighted) hip give way instead. Good
#: fits never reach the hinge (OBP 1031_2/1031_3: identical residuals with and without it).
FACING_WEIGHT = 1.0
#: The hinge acts once the cosine between the trunk's glove-side axis and the direction to
#: the captured glove shoulder falls below this.
FACING_MIN_COS = 0.2
#: Weights of a fit whose trunk follows the captured thorax (a file with thorax markers): the trunk's
#: rotations come from the thorax, its translations from the shoulder, and the lead hip, which a
#: rigid trunk cannot keep below a thorax that turns, flexes and tilts sideways ahead of the pelvis
#: (OBP 1729_1: 58 cm off at release), no longer pulls the trunk off the thorax: its residual is
#: reported, not fitted.
THORAX_FIT_WEIGHTS = {"hip": 0.0, "shoulder": 1.0, "elbow": 1.0, "wrist": 1.0, "hand": 1.0}
#: Weight of the thorax alignment [m/rad]: theta3, theta4 are pulled to the captured thorax's heading
#: and forward tilt, so 1 deg off costs as much as 1.7 cm of residual; with the hip unweighted
#: (THORAX_FIT_WEIGHTS) nothing else moves them, and the trunk follows the thorax.
THORAX_WEIGHT = 1.0
#: Weight of the epicondyle axis [m per unit of axis difference]: the elbow's flexion axis is pulled
#: onto the captured medial -> lateral epicondyle line (C3D RMELB -> RELB), 10 deg off costing as much
#: as 1.7 cm of residual; it fixes the humerus's rotation about its long axis when the elbow is
#: nearly straight and the wrist no longer shows it.
EPICONDYLE_WEIGHT = 0.03
#: Peak trunk rotation rate above which a fit is flagged [deg/s]: 1.5 x the fastest of OBP's 411
#: fastballs (poi_metrics.csv max_torso_rotational_velo: 848-1383 deg/s, median 1050), the margin for
#: the rigid two-rotation trunk standing in for the thorax.
TRUNK_RATE_LIMIT_DEG_S = 1.5 * 1383.0
#: Weight of the joint-limit hinges of the fit [m/rad] on theta5-8 (shoulder and elbow),
#: acting RANGE_WARNING_DEG outside presets.JOINT_RANGES_DEG: 0.1 rad beyond costs 1 cm.
LIMIT_WEIGHT = 0.1
#: Weight of the pronation prior [m/rad]: 1 rad off costs as much as 1 cm of residual.
PRONATION_PRIOR_WEIGHT = 0.01
#: Plausible segment lengths [m] (median distances); outside them the units are wrong.
PLAUSIBLE_LENGTHS = {
    ("hip", "shoulder"): (0.25, 1.0), ("shoulder", "elbow"): (0.15, 0.55),
    ("elbow", "wrist"): (0.12, 0.45), ("wrist", "hand"): (0.02, 0.25),
}
#: Share of the reachable lateral trunk offset that is used (see :func:`subject_arm`).
TRUNK_REACH_MARGIN = 0.5
#: Rab, Petuskey & Bagley (2002) Gait Posture 15:113-119: glenohumeral centre below
#: the acromion marker by this fraction of the acromion-acromion distance.
RAB_SHOULDER_FRACTION = 0.17
#: Palm half-thickness [m] (Greiner 1991, presets) + a 14 mm marker's radius: FIN -> hand centre.
HAND_MARKER_DEPTH = presets.PALM_HALF_THICKNESS + 0.007

_REVOLUTE = slice(3, 12)


class CaptureError(ValueError):
    """A capture file that cannot be imported; the message names the file and the problem."""


class CaptureWarning(UserWarning):
    """A capture that imports but looks wrong somewhere; the message names the frames."""


#: Joint centres moving faster than this between two frames are outliers [m/s]: the
#: fastest point of a pitch, the hand, reaches ~40-45 m/s (the ball leaves at 35-41).
MAX_POINT_SPEED = 80.0
#: A frame whose largest arm (shoulder, elbow, wrist, hand) fit residual exceeds this is
#: named in a warning [m] (the good OBP fits stay below ~3 cm; the hip gives way by design).
RESIDUAL_WARNING = 0.10
#: Fitted joint angles further than this outside presets.JOINT_RANGES_DEG are named in a
#: warning [deg] (pitchers exceed static ranges a little, see docs/model.md).
RANGE_WARNING_DEG = 20.0
_LIMIT_LO = np.radians([lo - RANGE_WARNING_DEG for lo, _ in presets.JOINT_RANGES_DEG[:4]])
_LIMIT_HI = np.radians([hi + RANGE_WARNING_DEG for _, hi in presets.JOINT_RANGES_DEG[:4]])
#: Plausible statures [m] for ``stature=`` (and the sidecar's value).
PLAUSIBLE_STATURE = (1.0, 2.5)


@dataclasses.dataclass(frozen=True)
class FitReport:
    """How a captured motion was imported (``load_motion(..., return_fit=True)``).

    Attributes:
      residual_rms: joint centre -> RMS distance fitted vs measured over the window [m]
        (empty for a q CSV).
      residual_max: joint centre -> largest distance over the window [m].
      release_time: release in the original file's time base [s] (the window's anchor).
      release_source: where it came from ("BR_time", "hand speed rule").
      rule_release_time: release by the paper's rule on the fitted motion, in the
        file's time base [s] (:func:`jaxpitch.release.release_index` with a baseball).
      window_start: file time of the motion's t = 0 [s].
      arm: the (subject-scaled) :class:`ArmModel` the motion is fitted to.
      hand_point: the point of frame 11 matched to the hand joint centre [m] (3,).
      t: the motion's grid [s] (N,).
      measured, fitted: joint centre -> positions on the grid, in the file's frame
        [m] (N, 3) (measured empty for a q CSV).
      source, kind, pitch, handedness, stature [m], filter_hz [Hz] (None: unfiltered),
      pronation [rad]: the inputs as resolved.
      assumed: name -> (value, where it came from) for stature, handedness,
        window, filter and pronation: "argument", "file", the sidecar file, or
        "default" / "estimated" (printed by the CLI, so no default is silent).
      warnings: the :class:`CaptureWarning` messages issued during the import.
      angles: for an OBP joint-centre file with OBP's joint-angle file beside it,
        :func:`compare_joint_angles` (fitted vs OBP angles); else None.
      thorax: the captured thorax's glove-side and long axes on the grid (N, 2, 3), right-handed
        (mirrored for a left-hander), when the file has thorax markers; else None.
    """

    residual_rms: dict
    residual_max: dict
    release_time: float
    release_source: str
    rule_release_time: float
    window_start: float
    arm: ArmModel
    hand_point: np.ndarray
    t: np.ndarray
    measured: dict
    fitted: dict
    source: str
    kind: str
    pitch: str | None
    handedness: str
    stature: float
    filter_hz: float | None
    pronation: float
    assumed: dict = dataclasses.field(default_factory=dict)
    warnings: tuple = ()
    angles: dict | None = None
    thorax: np.ndarray | None = None
