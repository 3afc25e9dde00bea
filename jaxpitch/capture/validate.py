"""An imported pitch against what the lab measured for it: OBP's points of interest, like with like.

For each imported pitch, the five quantities OBP's ``poi_metrics.csv`` reports for it
(``data_dictionary.csv``), computed on the fitted model the way OBP defines them:

- ``max_torso_rotational_velo``, "peak torso axial rotation (Z) velocity": the trunk's
  angular velocity (frame 4: theta3 about the vertical, theta4 about the glove-side axis)
  projected on its own long axis z4, peak in the pitching direction [deg/s]. Beside it
  ``capture_torso_velo``: the same from the captured thorax's own axes (its markers), so a
  reader sees what is the model's and what is the data's;
- ``max_shoulder_internal_rotational_velo``: the humerus's angular velocity relative to the
  thorax (frame 7 minus frame 4) about the humerus's long axis (elbow -> shoulder), peak in
  internal rotation [deg/s];
- ``max_elbow_extension_velo``: the peak of -d theta8/dt (elbow extension) [deg/s];
- ``shoulder_internal_rotation_moment``: the net moment the trunk exerts on the arm
  (forearm, hand and ball included) about the shoulder centre, projected on the humerus's
  long axis, peak in internal rotation [N m] (:func:`jaxpitch.dynamics.joint_wrench`,
  joint 7);
- ``elbow_varus_moment``: the net moment the upper arm exerts on the forearm, hand and ball
  about the elbow centre, projected on the varus axis (normal to the forearm, in the plane
  of humerus and forearm: the elbow flexion axis x the forearm's long axis), peak in varus
  [N m]: the model has no varus coordinate, so this is a constraint moment of its elbow.

Inverse dynamics with a baseball held until the paper's release rule on the fitted motion
(:func:`jaxpitch.release.release_index`) and gone after; the arm's masses and inertias are
the model's (the paper's Table 1, not scaled to the pitcher's body mass). All computed on
the right-handed fit (a left-hander's motion is mirrored, which leaves every quantity's
magnitude and sense unchanged). Peaks over the whole window (release 0.6536 s into
0.860 s).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import kinematics
from jaxpitch.balls import BALLS
from jaxpitch.capture.common import CaptureWarning  # noqa: F401  (the jobs catch it by this name)
from jaxpitch.dynamics import inverse_dynamics, joint_wrench
from jaxpitch.motion import Motion, derivatives
from jaxpitch.release import release_index

#: OBP column -> (our name, unit, goal as the largest accepted |ratio - 1|) (issue goals).
QUANTITIES = {
    "max_torso_rotational_velo": ("torso rotation velocity", "deg/s", 0.25),
    "max_shoulder_internal_rotational_velo": ("shoulder internal rotation velocity", "deg/s", 0.25),
    "max_elbow_extension_velo": ("elbow extension velocity", "deg/s", 0.10),
    "shoulder_internal_rotation_moment": ("shoulder internal rotation moment", "N m", 0.30),
    "elbow_varus_moment": ("elbow varus moment", "N m", 0.30),
}


#: Short labels of the quantities for progress lines.
SHORT = {"max_torso_rotational_velo": "torso velo", "max_shoulder_internal_rotational_velo": "IR velo",
         "max_elbow_extension_velo": "elbow ext velo", "shoulder_internal_rotation_moment": "IR moment",
         "elbow_varus_moment": "varus moment"}
#: The two moments, also reported with the arm scaled to the pitcher's body mass (:func:`mass_scaled_arm`).
MOMENTS = ("shoulder_internal_rotation_moment", "elbow_varus_moment")


def _omega(c, qd_t, upto: int):
    """World angular velocity (3, T) [rad/s] of frame ``upto``: sum of w_i qd_i, revolute i <= upto."""
    w = c.axis[3:upto + 1]  # joints 3.. are revolute
    return jnp.einsum("ikt,it->kt", w, qd_t[3:upto + 1])


@jax.jit
def _metrics(arm, q, dt, thorax_z):
    arm = dataclasses.replace(arm, handedness="right")
    ball = BALLS["baseball"]
    motion = Motion(t=dt * jnp.arange(q.shape[0]), q=q)
    qd, qdd = derivatives(q, dt)
    c = kinematics.chain(arm, q.T)
    w4, w7 = _omega(c, qd.T, 4), _omega(c, qd.T, 7)
    z4 = c.rot[4][:, 2]
    torso = jnp.sum(w4 * z4, axis=0)
    prox = c.pos[4] - c.pos[7]  # elbow -> shoulder
    prox = prox / jnp.linalg.norm(prox, axis=0)
    ir_velo = jnp.sum((w7 - w4) * prox, axis=0)
    ext = -qd[:, 8]
    rel = release_index(arm, motion, ball).index
    held = (jnp.arange(q.shape[0]) <= rel)[:, None]
    m7h, _ = joint_wrench(arm, q, qd, qdd, ball, joint=7)
    m7f, _ = joint_wrench(arm, q, qd, qdd, None, joint=7)
    m8h, _ = joint_wrench(arm, q, qd, qdd, ball, joint=8)
    m8f, _ = joint_wrench(arm, q, qd, qdd, None, joint=8)
    m7, m8 = jnp.where(held, m7h, m7f), jnp.where(held, m8h, m8f)
    ir_moment = jnp.sum(m7 * prox.T, axis=1)
    fore = c.pos[7] - c.pos[11]  # wrist -> elbow
    fore = -fore / jnp.linalg.norm(fore, axis=0)  # elbow -> wrist (distal)
    varus = jnp.cross(c.axis[8], fore, axis=0)
    varus = varus / jnp.linalg.norm(varus, axis=0)
    # the sense: positive varus turns the forearm the way internal rotation turns the humerus
    # (at 90 deg flexion the varus axis is the humerus's long axis, proximal)
    flexed = jnp.abs(jnp.sum(prox * fore, axis=0)) < 0.7
    sense = jnp.sign(jnp.sum(jnp.where(flexed, jnp.sum(varus * prox, axis=0), 0.0)))
    varus_moment = jnp.sum(m8 * (sense * varus).T, axis=1)
    tau = jnp.where(held, inverse_dynamics(arm, q, qd, qdd, ball, method="rnea"),
                    inverse_dynamics(arm, q, qd, qdd, None, method="rnea"))
    series = {"torso_velo": torso, "ir_velo": ir_velo, "elbow_ext_velo": ext, "ir_moment": ir_moment,
              "varus_moment": varus_moment, "tau7": tau[:, 7], "ir_euler": -qd[:, 7],
              "theta34_rate": jnp.abs(qd[:, 3:5]).max(axis=1)}
    # the captured thorax's own axial velocity: omega . z from its axes' rates (y' and z')
    if thorax_z is not None:
        y, z = thorax_z[:, 0], thorax_z[:, 1]
        x = jnp.cross(y, z)
        yd, _ = derivatives(y, dt)
        # d y / dt = omega x y, so omega . z = -(d y / dt) . x for an orthonormal frame x = y x z
        series["capture_torso_velo"] = -jnp.sum(yd * x, axis=1)
    return series, rel


def mass_scaled_arm(arm, body_mass: float):
    """The arm with each segment's mass and inertia tensor scaled to de Leva's fraction of ``body_mass``.

    Args: arm (lengths already the subject's); body_mass [kg]. de Leva (1996) Table 4 male
    fractions (``presets.DE_LEVA_MASS_FRACTIONS``); inertias scale with the mass (same shape).
    """
    from jaxpitch import presets  # noqa: PLC0415

    frac = jnp.asarray(presets.DE_LEVA_MASS_FRACTIONS, arm.masses.dtype)
    ratio = frac * float(body_mass) / arm.masses
    return dataclasses.replace(arm, masses=arm.masses * ratio, inertias=arm.inertias * ratio[:, None, None])


def body_mass_of(path, session_pitch: str | None) -> tuple[float | None, str | None]:
    """A pitcher's body mass [kg] and where it came from: OBP ``metadata.csv`` (``session_mass_kg``)
    near the file, else the weight in an OBP C3D file name (``USER_SESSION_HEIGHTin_WEIGHTlb_...``)."""
    from jaxpitch.capture.readers import _sidecar  # noqa: PLC0415

    value, where = _sidecar(pathlib.Path(path), "metadata.csv", session_pitch, "session_mass_kg")
    try:
        if value is not None and float(value) > 0:
            return float(value), f"sidecar {where}"
    except ValueError:
        pass
    parts = pathlib.Path(path).name.split("_")
    if len(parts) > 3 and parts[3].isdigit():
        return int(parts[3]) * 0.45359237, "the OBP file name (weight in lb)"
    return None, None


def pitch_metrics(report, motion: Motion, thorax=None) -> dict:
    """OBP's five points of interest computed on one imported pitch (module docstring).

    Args:
      report: the :class:`jaxpitch.capture.FitReport` of ``load_motion(..., return_fit=True)``.
      motion: its motion (T, 12) on the paper's grid.
      thorax: the captured thorax axes on the same grid (T, 2, 3) (``report.thorax``), or None.
    Returns:
      dict: OBP column -> peak value [deg/s or N m] (signed: the sense OBP reports positive),
      "capture_torso_velo" (None without a thorax), "release_index", "peak_trunk_rate" [deg/s]
      (the largest |theta3|, |theta4| rate) and "series" (name -> (T,) numpy, SI units).
    """
    thorax = getattr(report, "thorax", None) if thorax is None else thorax
    th = None if thorax is None else jnp.asarray(thorax)
    series, rel = _metrics(report.arm, jnp.asarray(motion.q), float(motion.dt), th)
    series = {k: np.asarray(v) for k, v in series.items()}
    deg = math.degrees
    out = {
        "max_torso_rotational_velo": deg(series["torso_velo"].max()),
        "max_shoulder_internal_rotational_velo": deg(series["ir_velo"].max()),
        "max_elbow_extension_velo": deg(series["elbow_ext_velo"].max()),
        "shoulder_internal_rotation_moment": float(series["ir_moment"].max()),
        "elbow_varus_moment": float(series["varus_moment"].max()),
        "capture_torso_velo": deg(series["capture_torso_velo"].max()) if "capture_torso_velo" in series else None,
        "peak_trunk_rate": deg(series["theta34_rate"].max()),
        "release_index": int(rel),
        "series": series,
    }
    mass, _ = body_mass_of(report.source, session_pitch_of(report.source, report.pitch))
    if mass is not None:  # the same motion with the arm's masses at the pitcher's body mass
        scaled, _ = _metrics(mass_scaled_arm(report.arm, mass), jnp.asarray(motion.q), float(motion.dt), th)
        out["body_mass"] = mass
        out["shoulder_internal_rotation_moment_mass_scaled"] = float(np.asarray(scaled["ir_moment"]).max())
        out["elbow_varus_moment_mass_scaled"] = float(np.asarray(scaled["varus_moment"]).max())
    return out


def obp_row(poi_file, session_pitch: str) -> dict | None:
    """OBP's ``poi_metrics.csv`` row of one pitch (column -> float where numeric), or None."""
    path = pathlib.Path(poi_file)
    with open(path, newline="", encoding="utf-8-sig") as f:
        for row in csv.DictReader(f):
            if row.get("session_pitch") == session_pitch:
                out = {}
                for k, v in row.items():
                    try:
                        out[k] = float(v)
                    except (TypeError, ValueError):
                        out[k] = v
                return out
    return None


def session_pitch_of(path, pitch: str | None) -> str | None:
    """The ``session_pitch`` of an OBP file: the pitch id of a joint-centre CSV, or
    ``<session>_1`` from an OBP C3D file name (``USER_SESSION_...``)."""
    if pitch:
        return str(pitch)
    parts = pathlib.Path(path).name.split("_")
    if len(parts) > 2 and parts[0].isdigit() and parts[1].isdigit():
        return f"{int(parts[1])}_1"
    return None


def poi_file_near(path) -> pathlib.Path | None:
    """OBP's ``poi_metrics.csv`` beside a capture file or in OBP's layout (as the sidecars are found)."""
    from jaxpitch.capture.readers import _sidecar_files  # noqa: PLC0415

    for f in _sidecar_files(pathlib.Path(path), "poi_metrics.csv"):
        if f.is_file():
            return f
    return None


#: Columns of validation.csv, in order (docs/capture.md "Validation against OBP").
CSV_COLUMNS = (
    "source", "session_pitch", "handedness", "arm_residual_rms_cm", "arm_residual_max_cm", "hip_residual_rms_cm",
    "release_s", "peak_trunk_rate_deg_s", "max_trunk_step_deg", "capture_torso_velo", "body_mass_kg",
) + tuple(f"{k}_{s}" for k in QUANTITIES for s in ("model", "obp", "ratio")) + tuple(
    f"{k}_{s}" for k in MOMENTS for s in ("mass_scaled", "mass_scaled_ratio"))


def validation_row(report, motion: Motion) -> dict:
    """One pitch's row of validation.csv: residuals, release, trunk rates and the five OBP quantities.

    Ratios are model / OBP for the same ``session_pitch`` (NaN when OBP has no row for it).
    """
    met = pitch_metrics(report, motion)
    arm = [k for k in ("shoulder", "elbow", "wrist", "hand") if k in report.residual_rms]
    q = np.asarray(motion.q)
    sp = session_pitch_of(report.source, report.pitch)
    poi = poi_file_near(report.source)
    obp = obp_row(poi, sp) if poi is not None and sp is not None else None
    row = {
        "source": pathlib.Path(report.source).name, "session_pitch": sp or "", "handedness": report.handedness,
        "arm_residual_rms_cm": 100 * max(report.residual_rms[k] for k in arm) if arm else float("nan"),
        "arm_residual_max_cm": 100 * max(report.residual_max[k] for k in arm) if arm else float("nan"),
        "hip_residual_rms_cm": 100 * report.residual_rms.get("hip", float("nan")),
        "release_s": float(motion.t[met["release_index"]]),
        "peak_trunk_rate_deg_s": met["peak_trunk_rate"],
        "max_trunk_step_deg": float(np.degrees(np.abs(np.diff(q[:, 3:5], axis=0)).max())),
        "capture_torso_velo": float("nan") if met["capture_torso_velo"] is None else met["capture_torso_velo"],
        "body_mass_kg": met.get("body_mass", float("nan")),
    }
    for k in QUANTITIES:
        ref = float(obp[k]) if obp is not None and isinstance(obp.get(k), float) else float("nan")
        row[f"{k}_model"], row[f"{k}_obp"] = met[k], ref
        row[f"{k}_ratio"] = met[k] / ref if ref == ref and ref != 0 else float("nan")
    for k in MOMENTS:
        v = met.get(f"{k}_mass_scaled", float("nan"))
        row[f"{k}_mass_scaled"] = v
        row[f"{k}_mass_scaled_ratio"] = v / row[f"{k}_obp"] if row[f"{k}_obp"] == row[f"{k}_obp"] else float("nan")
    return row


def write_validation(rows: list, out) -> tuple[pathlib.Path, pathlib.Path]:
    """validation.csv and validation.md in ``out`` (atomically), one row per pitch."""
    from jaxpitch.files import atomic_write_text  # noqa: PLC0415

    out = pathlib.Path(out)
    csv_path, md_path = out / "validation.csv", out / "validation.md"

    def fmt(v):
        return f"{v:.6g}" if isinstance(v, float) else str(v)

    lines = [",".join(CSV_COLUMNS)] + [",".join(fmt(r[c]) for c in CSV_COLUMNS) for r in rows]
    atomic_write_text(csv_path, "\n".join(lines) + "\n")
    md = ["# Imported pitches against OBP's own numbers for the same pitch", "",
          "Model value / OBP value (`poi_metrics.csv`, joined on `session_pitch`); how each is computed: "
          "docs/capture.md, \"Validation against OBP\". Goals: " + ", ".join(
              f"{name} within +-{100 * g:.0f} %" for name, _, g in QUANTITIES.values()) + ".", ""]
    head = ["pitch", "hand", "arm RMS [cm]", "hip RMS [cm]", "trunk step [deg]", "capture torso / OBP"]
    head += [f"{name} [{unit}]" for name, unit, _ in QUANTITIES.values()]
    md += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["session_pitch"] or r["source"], r["handedness"][0].upper(), f"{r['arm_residual_rms_cm']:.2f}",
                 f"{r['hip_residual_rms_cm']:.1f}", f"{r['max_trunk_step_deg']:.1f}",
                 f"{r['capture_torso_velo'] / r['max_torso_rotational_velo_obp']:.2f}"
                 if r["max_torso_rotational_velo_obp"] == r["max_torso_rotational_velo_obp"] else "-"]
        for k, (_, _, goal) in QUANTITIES.items():
            m, o, ratio = r[f"{k}_model"], r[f"{k}_obp"], r[f"{k}_ratio"]
            ok = "" if ratio != ratio else (" ok" if abs(ratio - 1) <= goal else " **out**")
            cell = f"{m:.0f} / {o:.0f} = {ratio:.2f}{ok}" if ratio == ratio else f"{m:.0f} / -"
            if k in MOMENTS and r[f"{k}_mass_scaled_ratio"] == r[f"{k}_mass_scaled_ratio"]:
                cell += f" (body mass: {r[f'{k}_mass_scaled_ratio']:.2f})"
            cells.append(cell)
        md.append("| " + " | ".join(cells) + " |")
    md += ["", "Within the goal, per quantity: " + ", ".join(
        f"{name} {sum(abs(r[f'{k}_ratio'] - 1) <= g for r in rows if r[f'{k}_ratio'] == r[f'{k}_ratio'])}/"
        f"{sum(r[f'{k}_ratio'] == r[f'{k}_ratio'] for r in rows)}" for k, (name, _, g) in QUANTITIES.items()) + ".",
        "", "(body mass: ...) is the same motion with the arm's segment masses and inertias scaled to the pitcher's "
        "body mass (de Leva 1996 fractions; `body_mass_kg`), the model's own being the paper's Table 1 (a ~70 kg "
        "thrower): " + ", ".join(
            f"{QUANTITIES[k][0]} {sum(abs(r[f'{k}_mass_scaled_ratio'] - 1) <= QUANTITIES[k][2] for r in rows)}/"
            f"{sum(r[f'{k}_mass_scaled_ratio'] == r[f'{k}_mass_scaled_ratio'] for r in rows)} within the goal"
            for k in MOMENTS) + "."]
    atomic_write_text(md_path, "\n".join(md) + "\n")
    return csv_path, md_path


def plot_validation(rows: list, path) -> None:
    """Model / OBP ratio of each quantity per pitch, with the goal bands (one PNG)."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, len(QUANTITIES), figsize=(3.0 * len(QUANTITIES), 0.32 * len(rows) + 1.6),
                             sharey=True, squeeze=False)
    labels = [(r["session_pitch"] or r["source"]) + f" ({r['handedness'][0].upper()})" for r in rows]
    y = np.arange(len(rows))
    for ax, (k, (name, unit, goal)) in zip(axes[0], QUANTITIES.items()):
        ratio = np.array([r[f"{k}_ratio"] for r in rows], float)
        ax.axvspan(1 - goal, 1 + goal, color="0.9", label=f"goal +-{100 * goal:.0f} %")
        ax.axvline(1.0, color="0.5", lw=0.8)
        inside = np.abs(ratio - 1) <= goal
        ax.plot(ratio[inside], y[inside], "o", color="C0", ms=5)
        ax.plot(ratio[~inside], y[~inside], "o", color="C3", ms=5)
        ax.set_title(f"{name}\n[{unit}], model / OBP", fontsize=8)
        ax.set_xlabel("ratio [-]", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0, 0].set_yticks(y, labels)
    axes[0, 0].invert_yaxis()
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.suptitle("Imported pitches against OBP's own measurements of the same pitch", fontsize=10)
    fig.tight_layout()
    from jaxpitch.files import atomic_write_with  # noqa: PLC0415

    atomic_write_with(path, lambda tmp: fig.savefig(tmp, dpi=110, format="png"), ".png")
    plt.close(fig)
