"""Subject scaling: the arm's segment lengths from measured joint centres (see :mod:`jaxpitch.capture`).
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.capture.common import TRUNK_REACH_MARGIN
from jaxpitch.model import ArmModel, default_arm, scale_arm


# ---------------------------------------------------------------------------
# Subject arm
# ---------------------------------------------------------------------------
def trunk_rotations(thorax: np.ndarray) -> np.ndarray:
    """The trunk's rotations (theta3, theta4) (N, 2) [rad] closest to a captured thorax's axes.

    The model's trunk turns by theta3 about the vertical, then tilts by theta4 about its
    glove-side axis (Rz(theta3) Ry(theta4): docs/model.md), so its glove-side axis stays
    horizontal: theta3 is the heading of the thorax's glove-side axis projected on the floor,
    theta4 the tilt of its long axis in the trunk's sagittal plane. Args: thorax (N, 2, 3), the
    unit glove-side and long axes (:func:`jaxpitch.capture.readers.thorax_axes`).
    """
    y, z = thorax[:, 0], thorax[:, 1]
    yaw = np.unwrap(np.arctan2(-y[:, 0], y[:, 1]))
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
    tilt = np.arctan2(np.sum(z[:, :2] * fwd, axis=-1), z[:, 2])
    return np.stack([yaw, tilt], axis=1)


def _rz_ry(a, b):
    ca, sa, cb, sb = np.cos(a), np.sin(a), np.cos(b), np.sin(b)
    zero = np.zeros_like(a)
    rz = np.stack([np.stack([ca, -sa, zero], -1), np.stack([sa, ca, zero], -1), np.stack([zero, zero, zero + 1], -1)], -2)
    ry = np.stack([np.stack([cb, zero, sb], -1), np.stack([zero, zero + 1, zero], -1), np.stack([-sb, zero, cb], -1)], -2)
    return rz @ ry


def subject_arm(points: dict, stature: float | None = None, handedness: str = "right",
                thorax: np.ndarray | None = None) -> tuple[ArmModel, np.ndarray]:
    """Arm scaled to measured joint centres, and the hand point in frame 11.

    Args:
      points: joint centre -> (N, 3) [m], right-handed (mirrored if need be).
      stature: body height [m] (hand length, hand end, masses unchanged: Table 1);
        None: estimated from the measured upper arm + forearm with de Leva's ratios.
    Returns:
      (arm, hand_point). Upper arm and forearm: the median shoulder-elbow and
      elbow-wrist distances. Trunk offset: length = median hip-shoulder distance,
      direction that of the model (lateral -y, vertical +z in the trunk frame),
      except that the 2-DOF trunk (theta3 about z, then theta4 about y) only reaches
      shoulder heights above the hip up to sqrt(|o|^2 - o_y^2): when a measured
      height exceeds that, the lateral part o_y is reduced to
      ``TRUNK_REACH_MARGIN`` of the largest value that reaches every frame (real
      trunks also tilt sideways, which the model cannot). Hand point: on the
      hand's long axis (frame 11 x) at the median wrist-hand distance.

      With ``thorax`` (N, 2, 3), the captured thorax's axes, the trunk follows the thorax in the
      fit, so the trunk offset is instead the median of the captured hip -> shoulder vector in
      the trunk frame of :func:`trunk_rotations` (the lead hip's place below a thorax turned
      ahead of the pelvis is then matched on average; no reach limit applies).
    """
    med = lambda a, b: float(np.median(np.linalg.norm(points[b] - points[a], axis=-1)))  # noqa: E731
    upper, fore, trunk, hand = med("shoulder", "elbow"), med("elbow", "wrist"), med("hip", "shoulder"), med("wrist", "hand")
    if stature is None:
        stature = presets.DE_LEVA_STATURE * (upper + fore) / (presets.UPPER_ARM_LENGTH + presets.FOREARM_LENGTH)
    base = default_arm(float(stature), "right")
    o = np.asarray(base.trunk_offset) * trunk / np.linalg.norm(np.asarray(base.trunk_offset))
    height = float(np.max(points["shoulder"][:, 2] - points["hip"][:, 2]))
    reach = math.sqrt(max(trunk**2 - height**2, 0.0))
    if abs(o[1]) > TRUNK_REACH_MARGIN * reach:
        o[1] = -TRUNK_REACH_MARGIN * reach
        o[2] = math.sqrt(trunk**2 - o[1] ** 2 - o[0] ** 2)
    if thorax is not None:
        ab = trunk_rotations(np.asarray(thorax))
        local = np.einsum("nji,nj->ni", _rz_ry(ab[:, 0], ab[:, 1]), points["shoulder"] - points["hip"])
        o = np.median(local, axis=0)
    arm = scale_arm(base, upper_arm=upper, forearm=fore, trunk_offset=jnp.asarray(o))
    axis = np.asarray(base.hand_end) / np.linalg.norm(np.asarray(base.hand_end))
    arm = dataclasses.replace(arm, handedness=handedness)
    return arm, hand * axis
