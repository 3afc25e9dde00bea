"""Readers of captured pitches: OBP joint-centre CSV, C3D markers, q CSV (see :mod:`jaxpitch.capture`).

Each returns a ``_Capture`` (right-handed after mirroring).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
import re
import warnings

import numpy as np

from jaxpitch.capture.common import (
    CaptureError, CaptureWarning, HAND_MARKER_DEPTH, JOINT_CENTRES, MAX_POINT_SPEED, OBP_COLUMNS,
    RAB_SHOULDER_FRACTION,
)
from jaxpitch.capture.filters import _check_finite, _check_lengths, _ranges, _uniform_rate
from jaxpitch.motion import Motion


# ---------------------------------------------------------------------------
# Readers: each returns a _Capture (right-handed after mirroring)
# ---------------------------------------------------------------------------
@dataclasses.dataclass
class _Capture:
    t0: float
    fs: float
    points: dict            # name -> (N, 3) [m], right-handed (mirrored if left)
    release: float | None   # file time [s]
    release_source: str | None
    stature: float | None
    handedness: str
    pitch: str | None
    facing: np.ndarray | None = None  # opposite shoulder (N, 3), right-handed: trunk branch choice only
    sources: dict = dataclasses.field(default_factory=dict)  # where stature / handedness came from
    thorax: np.ndarray | None = None  # (N, 3, 3) [m] thorax_points: proximal, distal, throwing-side point
    epicondyles: np.ndarray | None = None  # (N, 3) [m] medial -> lateral epicondyle vector, right-handed


def _read_csv(path):
    try:
        with open(path, newline="", encoding="utf-8-sig") as f:  # a BOM (Excel "CSV UTF-8") is valid CSV
            reader = csv.reader(f)
            try:
                header = [h.strip() for h in next(reader)]
            except StopIteration:
                raise CaptureError(f"{path}: empty file (no header row)") from None
            rows = [r for r in reader if r and any(c.strip() for c in r)]
    except (UnicodeDecodeError, csv.Error) as e:
        raise CaptureError(f"{path}: not a readable text CSV ({e})") from None
    for k, r in enumerate(rows):  # values past the header have no column: the row is shifted or merged
        if len(r) > len(header) and any(c.strip() for c in r[len(header):]):
            raise CaptureError(f"{path}: data row {k} (0-based) has {len(r)} values, the header {len(header)} "
                               "columns: a misplaced or extra separator")
    return header, rows


def _require_rows(path, rows, what):
    """Raise when a CSV holds its header only: ``what`` says what one row should be."""
    if not rows:
        raise CaptureError(f"{path}: header only, no data rows (expected {what})")


def _column(path, header, rows, name, where=""):
    i = header.index(name)
    out = np.empty(len(rows))
    for k, r in enumerate(rows):
        s = r[i].strip() if i < len(r) else ""
        if s == "" or s.lower() in ("nan", "na", "null"):
            out[k] = np.nan
            continue
        try:
            out[k] = float(s)
        except ValueError:
            raise CaptureError(f"{path}: non-numeric value {s!r} in column {name}{where} at frame {k} (0-based)") from None
    return out


def _sidecar_files(path: pathlib.Path, filename: str):
    """Where a sidecar may live: beside the file, or in OBP's repository layout
    (``baseball_pitching/data/metadata.csv``, ``data/poi/poi_metrics.csv`` beside
    ``data/full_sig/landmarks.csv``)."""
    here, up = path.parent, path.parent.parent
    return [here / filename, up / filename, up / "poi" / filename, here / "poi" / filename]


def _sidecar(path: pathlib.Path, filename: str, pitch: str | None, column: str):
    """(value, file) from metadata.csv / poi_metrics.csv near the file; (None, None) if absent."""
    if pitch is None:
        return None, None
    for f in _sidecar_files(path, filename):
        if not f.is_file():
            continue
        with open(f, newline="", encoding="utf-8-sig") as fh:
            for row in csv.DictReader(fh):
                if row.get("session_pitch") == pitch and row.get(column, "") != "":
                    return row[column], f
    return None, None


def _handedness_from_data(shoulder, glove_shoulder, hand, fs, i):
    """'right' / 'left' from the data at frame i: a right-hander's throwing shoulder is on the
    right of the throw, i.e. (shoulder - glove shoulder) . (f x z) > 0 with f the horizontal
    direction of the hand's velocity (z up). Mirroring the lab (y -> -y) flips the sign."""
    v = (hand[min(i + 1, hand.shape[0] - 1)] - hand[max(i - 1, 0)]) * fs
    f = np.array([v[0], v[1], 0.0])
    right = np.array([f[1], -f[0], 0.0])
    return "right" if float(np.dot(shoulder[i] - glove_shoulder[i], right)) > 0 else "left"


def _check_jumps(path, pts: dict, fs: float, where: str = ""):
    """Warn (CaptureWarning) about frames where a joint centre jumps faster than MAX_POINT_SPEED."""
    out = []
    for name, x in pts.items():
        speed = np.linalg.norm(np.diff(x, axis=0), axis=-1) * fs
        bad = np.nonzero(speed > MAX_POINT_SPEED)[0]
        if bad.size:
            frames = np.unique(np.concatenate([bad, bad + 1]))
            msg = (f"{path}{where}: {name} jumps at frames {_ranges(frames)} (0-based; up to {speed.max():.0f} m/s "
                   f"between frames, more than the {MAX_POINT_SPEED:g} m/s any point of a pitch reaches): "
                   "an outlier or a marker swap; check or remove those frames")
            warnings.warn(msg, CaptureWarning, stacklevel=3)
            out.append(msg)
    return out


def pitch_ids(path) -> list:
    """The ``session_pitch`` ids of a joint-centre CSV, in file order ([] without that column)."""
    header, rows = _read_csv(pathlib.Path(path))
    if "session_pitch" not in header:
        return []
    ip = header.index("session_pitch")
    return list(dict.fromkeys(r[ip].strip() for r in rows if ip < len(r) and r[ip].strip()))


def _read_landmarks(path: pathlib.Path, pitch, handedness):
    header, rows = _read_csv(path)
    required = ["time"] + [f"{OBP_COLUMNS[j]}_{c}" for j in JOINT_CENTRES for c in "xyz"]
    missing = [c for c in required if c not in header]
    if missing and any(h.endswith("_angle_x") for h in header):
        raise CaptureError(f"{path}: this is an OBP joint-angle file (columns like shoulder_angle_x, in deg), not "
                           "joint centres; import the joint-centre file (OBP full_sig/landmarks.csv) instead")
    if missing:
        raise CaptureError(f"{path}: missing columns {', '.join(missing)}")
    _require_rows(path, rows, "one row per frame")
    where = ""
    if "session_pitch" in header:
        ip = header.index("session_pitch")
        cells = [r[ip].strip() if ip < len(r) else "" for r in rows]
        if "" in cells:
            raise CaptureError(f"{path}: empty session_pitch at data row {cells.index('')} (0-based); every row "
                               "names its pitch")
        ids = list(dict.fromkeys(cells))
        if pitch is None:
            if len(ids) > 1:
                raise CaptureError(f"{path}: holds {len(ids)} pitches ({', '.join(ids)}); choose one with pitch= (CLI: --pitch ID)")
            pitch = ids[0] if ids else None
        elif str(pitch) not in ids:
            raise CaptureError(f"{path}: unknown pitch {pitch!r}; available: {', '.join(ids)}")
        pitch = None if pitch is None else str(pitch)
        rows = [r for r, c in zip(rows, cells) if c == pitch]
        where = f" (pitch {pitch})"
    elif pitch is not None:
        raise CaptureError(f"{path}: no session_pitch column, so no pitch {pitch!r} to select (the file holds one pitch)")
    if len(rows) < 5:
        raise CaptureError(f"{path}: too short: {len(rows)} samples{where}")
    t = _column(path, header, rows, "time", where)
    _check_finite(path, {"time": t}, extra=where)
    t0, fs = _uniform_rate(t, f"{path}{where}")
    pts = {}
    for j in JOINT_CENTRES:
        cols = {f"{OBP_COLUMNS[j]}_{c}": _column(path, header, rows, f"{OBP_COLUMNS[j]}_{c}", where) for c in "xyz"}
        _check_finite(path, cols, extra=where)
        pts[j] = np.stack(list(cols.values()), axis=1)
    _check_lengths(path, pts)
    release, source = None, None
    t_end = t0 + (t.size - 1) / fs
    if "BR_time" in header:
        br = _column(path, header, rows, "BR_time", where)
        br = br[np.isfinite(br)]
        if br.size:
            release, source = float(br[0]), "BR_time"
            if not t0 - 0.5 / fs <= release <= t_end + 0.5 / fs:
                raise CaptureError(f"{path}{where}: BR_time {release:.4f} s is outside the recorded rows "
                                   f"[{t0:.4f}, {t_end:.4f}] s: the file is truncated (its rows end before the "
                                   "release) or the event belongs to another recording")
    facing = None
    if all(f"glove_shoulder_jc_{c}" in header for c in "xyz"):
        g = np.stack([_column(path, header, rows, f"glove_shoulder_jc_{c}", where) for c in "xyz"], axis=1)
        facing = g if np.all(np.isfinite(g)) else None
    thorax = None
    names = ("thorax_prox", "thorax_dist", "thorax_ap")
    if all(f"{n}_{c}" in header for n in names for c in "xyz"):
        th = np.stack([np.stack([_column(path, header, rows, f"{n}_{c}", where) for c in "xyz"], axis=1)
                       for n in names], axis=1)
        thorax = th if np.all(np.isfinite(th)) else None
    if thorax is not None and facing is not None:
        # OBP's thorax_ap lies 0.1 m from thorax_prox along the thorax's medio-lateral axis; which side is
        # a convention, so it is turned to the throwing side (away from the glove shoulder) here.
        lateral = thorax[:, 2] - thorax[:, 0]
        if np.median(np.sum(lateral * (pts["shoulder"] - facing), axis=-1)) < 0:
            thorax = thorax.copy()
            thorax[:, 2] = thorax[:, 0] - lateral
    stature, stature_file = _sidecar(path, "metadata.csv", pitch, "session_height_m")
    try:
        stature = float(stature) if stature is not None else None
    except ValueError:
        raise CaptureError(f"{stature_file}: session_height_m {stature!r} of pitch {pitch} "
                           "is not a number") from None
    sources = {"stature": f"sidecar {stature_file}" if stature is not None else None}
    throws, throws_file = _sidecar(path, "poi_metrics.csv", pitch, "p_throws")
    sidecar_hand = None if throws is None else ("left" if throws.strip().upper().startswith("L") else "right")
    i_rel = int(np.clip(round((release - t0) * fs), 0, t.size - 1)) if release is not None else t.size // 2
    data_hand = None if facing is None else _handedness_from_data(pts["shoulder"], facing, pts["hand"], fs, i_rel)
    side = "the throwing shoulder is on the {} of the throw at release"
    if handedness is not None:
        sources["handedness"] = "argument"
        if data_hand is not None and data_hand != handedness:
            warnings.warn(f"{path}{where}: handedness {handedness!r} given, but the data say {data_hand!r} "
                          f"({side.format('right' if data_hand == 'right' else 'left')})", CaptureWarning, stacklevel=3)
    elif sidecar_hand is not None:
        handedness, sources["handedness"] = sidecar_hand, f"sidecar {throws_file} (p_throws)"
        if data_hand is not None and data_hand != sidecar_hand:
            warnings.warn(f"{path}{where}: {throws_file} says p_throws {throws!r}, but the data say {data_hand!r} "
                          f"({side.format('right' if data_hand == 'right' else 'left')}); using the sidecar, "
                          "pass handedness= (CLI: --handedness) to decide", CaptureWarning, stacklevel=3)
    elif data_hand is not None:
        handedness, sources["handedness"] = data_hand, "detected: " + side.format(
            "right" if data_hand == "right" else "left")
    else:
        handedness, sources["handedness"] = "right", "default (no sidecar, no glove shoulder to detect it)"
    if handedness == "left":
        pts = {k: v * np.array([1.0, -1.0, 1.0]) for k, v in pts.items()}
        facing = None if facing is None else facing * np.array([1.0, -1.0, 1.0])
        thorax = None if thorax is None else thorax * np.array([1.0, -1.0, 1.0])
    return _Capture(t0, fs, pts, release, source, stature, handedness, pitch, facing, sources, thorax)


def _import_ezc3d():
    try:
        import ezc3d  # noqa: PLC0415
    except ImportError:
        raise ImportError('reading C3D files needs ezc3d: pip install "jaxpitch[c3d]"') from None
    return ezc3d


#: The Plug-in-Gait upper-body markers the C3D reader uses (both sides: the thrower's side is detected).
USED_MARKERS = tuple(s + n for s in "RL" for n in ("SHO", "ELB", "MELB", "WRA", "WRB", "FIN")) + (
    "C7", "CLAV", "T10", "STRN", "LASI", "RASI", "LPSI", "RPSI", "SACR")
#: What may stand between a subject's prefix and a marker name (``Name:RSHO``, ``Skeleton_001_RSHO``).
_LABEL_SEPARATORS = ":_ -."


def _split_label(label: str):
    """(subject, marker) of a C3D point label: ``Skeleton_001_RSHO`` -> ("Skeleton_001", "RSHO").

    A label that is, or ends in a separator and, one of :data:`USED_MARKERS` (the longest such
    name) gives its prefix as the subject ("" for none); any other label gives (None, label after
    the last ':').
    """
    lab = label.strip()
    for name in sorted(USED_MARKERS, key=len, reverse=True):
        if lab == name:
            return "", name
        if len(lab) > len(name) and lab.endswith(name) and lab[-len(name) - 1] in _LABEL_SEPARATORS:
            return lab[:-len(name)].rstrip(_LABEL_SEPARATORS), name
    return None, lab.split(":")[-1].strip()


def marker_labels(path, labels) -> list:
    """The C3D point labels without their subject prefix; one subject only.

    Vicon and other writers prefix every label with the subject (``Name:RSHO``) or a skeleton name
    (``Skeleton_001_RSHO``). A file whose used markers carry two or more prefixes holds several
    subjects, and which one throws cannot be told: a :class:`CaptureError` names them. So does a
    marker that appears twice for one subject.
    """
    split = [_split_label(str(lab)) for lab in labels]
    subjects = sorted({s for s, _ in split if s is not None})
    if len(subjects) > 1:
        shown = ", ".join(repr(s) if s else "(no prefix)" for s in subjects)
        raise CaptureError(f"{path}: the markers belong to {len(subjects)} subjects ({shown}); keep one subject's "
                           "markers in the file (which of them throws cannot be told)")
    names = [n for _, n in split]
    twice = sorted({n for (s, n) in split if s is not None and names.count(n) > 1})
    if twice:
        raise CaptureError(f"{path}: marker(s) {', '.join(twice)} appear more than once in POINT:LABELS")
    return names


def _marker_getter(path, labels, pts):
    """name -> (N, 3) marker positions; gaps (NaN, or exactly 0,0,0) raise."""
    def get(names):
        missing = [n for n in names if n not in labels]
        if missing:
            raise CaptureError(f"{path}: missing markers {', '.join(missing)} (the file has: {', '.join(labels)})")
        out = {}
        for n in names:
            x = pts[:, labels.index(n), :].copy()
            x[np.all(x == 0.0, axis=1)] = np.nan  # C3D writers mark gaps with zeros too
            _check_finite(path, {f"marker {n}": x})
            out[n] = x
        return out
    return get


def c3d_joint_centres(markers: dict) -> dict:
    """Joint centres [m] (N, 3) of a RIGHT-handed thrower from Plug-in-Gait markers.

    (A left-hander's markers are mirrored and relabelled L <-> R before this.)

    - shoulder: below the acromion marker RSHO by 17 % of the acromion-acromion
      distance |RSHO - LSHO|, along the thorax's long axis
      (mid(C7, CLAV) - mid(T10, STRN)): Rab, Petuskey & Bagley (2002) Gait Posture
      15:113-119 (their constant-offset glenohumeral centre).
    - elbow: midpoint of the lateral and medial epicondyle markers RELB, RMELB;
      wrist: midpoint of the radial and ulnar styloid markers RWRA, RWRB
      (Wu et al. 2005, J. Biomech. 38:981-992, ISB recommendation).
    - hand: the FIN marker (dorsum, near the 3rd metacarpal head) moved towards
      the palm by half the hand's thickness plus the marker radius
      (``HAND_MARKER_DEPTH``), normal to the plane of RWRA, RWRB, RFIN.
    - hip (opposite, left): Harrington et al. (2007) J. Biomech. 40:595-602
      regression in the ISB pelvis frame (origin mid-ASIS, z to RASI, x anterior
      from mid-PSIS (or SACR) to mid-ASIS, y up): (-0.24 PD - 9.9 mm,
      -0.30 PW - 10.9 mm, -(0.33 PW + 7.3 mm)), PW = |RASI - LASI|,
      PD = |mid-ASIS - mid-PSIS|.
    """
    m = markers
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    up = unit(0.5 * (m["C7"] + m["CLAV"]) - 0.5 * (m["T10"] + m["STRN"]))
    width = np.linalg.norm(m["RSHO"] - m["LSHO"], axis=-1, keepdims=True)
    shoulder = m["RSHO"] - RAB_SHOULDER_FRACTION * width * up
    elbow = 0.5 * (m["RELB"] + m["RMELB"])
    wrist = 0.5 * (m["RWRA"] + m["RWRB"])
    radial, distal = m["RWRA"] - m["RWRB"], m["RFIN"] - wrist
    palmar = unit(np.cross(radial, distal))
    hand = m["RFIN"] + HAND_MARKER_DEPTH * palmar
    back = 0.5 * (m["LPSI"] + m["RPSI"]) if "LPSI" in m else m["SACR"]
    mid_asis = 0.5 * (m["LASI"] + m["RASI"])
    z = unit(m["RASI"] - m["LASI"])
    depth_vec = mid_asis - back
    x = unit(depth_vec - np.sum(depth_vec * z, axis=-1, keepdims=True) * z)
    y = np.cross(z, x)
    pw = np.linalg.norm(m["RASI"] - m["LASI"], axis=-1, keepdims=True)
    pd = np.linalg.norm(depth_vec, axis=-1, keepdims=True)
    hip = mid_asis + (-0.24 * pd - 0.0099) * x + (-0.30 * pw - 0.0109) * y - (0.33 * pw + 0.0073) * z
    return {"hip": hip, "shoulder": shoulder, "elbow": elbow, "wrist": wrist, "hand": hand}


def c3d_thorax(markers: dict) -> np.ndarray:
    """The thorax's three points (N, 3, 3) [m] of a RIGHT-handed thrower from Plug-in-Gait markers.

    Proximal mid(C7, CLAV), distal mid(T10, STRN) (ISB: Wu et al. 2005, J. Biomech. 38:981-992,
    with CLAV for IJ, STRN for PX and T10 for T8, as Plug-in-Gait places them), and a point 0.1 m
    from the proximal one along the thorax's medio-lateral axis towards the throwing (right) side,
    normal to the plane of C7, CLAV and the distal point: the same three points as OBP's
    ``thorax_prox``, ``thorax_dist`` and ``thorax_ap`` columns (see :func:`thorax_axes`).
    """
    m = markers
    prox, dist = 0.5 * (m["C7"] + m["CLAV"]), 0.5 * (m["T10"] + m["STRN"])
    right = np.cross(m["CLAV"] - m["C7"], prox - dist)  # forward x up = right, in a right-handed world
    right = right / np.linalg.norm(right, axis=-1, keepdims=True)
    return np.stack([prox, dist, prox + 0.1 * right], axis=1)


def thorax_axes(thorax: np.ndarray) -> np.ndarray:
    """The thorax's glove-side (+y) and long (+z, up) axes (N, 2, 3) from its three points (N, 3, 3).

    The model's trunk frame has x forwards, y to the glove side, z up (docs/model.md); the
    thorax's: z from the distal to the proximal point, y from the throwing-side point to the
    proximal one, made normal to z (ISB thorax, Wu et al. 2005, with its z renamed y).
    """
    prox, dist, side = thorax[:, 0], thorax[:, 1], thorax[:, 2]
    z = prox - dist
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    y = prox - side
    y = y - np.sum(y * z, axis=-1, keepdims=True) * z
    y = y / np.linalg.norm(y, axis=-1, keepdims=True)
    return np.stack([y, z], axis=1)


def _c3d_declared_frames(path: pathlib.Path):
    """Frame count in a C3D file's own header (words 4-5: first and last frame), or None.

    Read from the bytes (C3D.org, "The C3D File Format User Guide", header section):
    byte 0 = first parameter block; the parameter section's byte 3 = processor type
    (84 Intel, 85 DEC: little-endian; 86 MIPS: big-endian). A last frame of 65535
    means "see the parameters" (long files): None then.
    """
    try:
        with open(path, "rb") as f:
            head = f.read(512)
            f.seek(max(head[0] - 1, 0) * 512 + 3)
            proc = f.read(1)
    except OSError:
        return None
    if len(head) < 10 or not proc:
        return None
    order = "big" if proc[0] == 86 else "little"
    first = int.from_bytes(head[6:8], order)
    last = int.from_bytes(head[8:10], order)
    if last == 0xFFFF or last < first:
        return None
    return last - first + 1


def _check_c3d_size(path: pathlib.Path):
    """Raise when a C3D file ends before its data section starts (a truncated copy).

    ezc3d's messages for such files ("Could not read the processor type", "The format is not
    standard ...") name neither the cause nor the place. From the bytes (C3D.org, "The C3D File
    Format User Guide", header section): the 512-byte header, the parameter section from block
    ``byte 0`` on (its byte 3: the processor type, 86 = MIPS, big-endian), the data section from
    block ``word 9`` on. A file cut inside its data is read by ezc3d and named by the frame count
    check after it (:func:`_c3d_declared_frames`).
    """
    size = path.stat().st_size
    if size == 0:
        raise CaptureError(f"{path}: empty file (0 bytes)")
    if size < 512:
        raise CaptureError(f"{path}: truncated C3D file: {size} bytes, shorter than the 512-byte C3D header")
    with open(path, "rb") as f:
        head = f.read(512)
        param = (max(head[0], 1) - 1) * 512
        f.seek(param + 3)
        proc = f.read(1)
    if head[1] != 0x50:
        raise CaptureError(f"{path}: not a C3D file (byte 2 is {head[1]:#04x}, a C3D header has 0x50)")
    if size < param + 512 or not proc:
        raise CaptureError(f"{path}: truncated C3D file: {size} bytes, ending inside its parameter section "
                           f"(from byte {param})")
    data = (max(int.from_bytes(head[16:18], "big" if proc[0] == 86 else "little"), 1) - 1) * 512
    if size < data:
        raise CaptureError(f"{path}: truncated C3D file: {size} bytes, ending before its data section "
                           f"(from byte {data}, by its header)")


def _read_c3d(path: pathlib.Path, handedness):
    ezc3d = _import_ezc3d()
    _check_c3d_size(path)
    try:
        c = ezc3d.c3d(str(path))
    except Exception as e:  # ezc3d raises RuntimeError / IOError on bad files
        raise CaptureError(f"{path}: not a readable C3D file ({e})") from None
    try:
        par = c["parameters"]["POINT"]
        raw_labels = list(par["LABELS"]["value"])
        fs = float(np.asarray(par["RATE"]["value"]).ravel()[0])
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise CaptureError(f"{path}: no usable POINT parameters ({type(e).__name__} {e}); a C3D marker file "
                           "holds POINT:LABELS and POINT:RATE") from None
    if not (math.isfinite(fs) and fs > 0):
        raise CaptureError(f"{path}: POINT:RATE {fs!r}: expected a positive frame rate in Hz")
    if not raw_labels:
        raise CaptureError(f"{path}: no markers (POINT:LABELS is empty); expected the Plug-in-Gait upper-body markers")
    labels = marker_labels(path, raw_labels)
    units = (par.get("UNITS", {}).get("value") or ["m"])[0].strip().lower()
    scale = {"m": 1.0, "mm": 1e-3, "cm": 1e-2}.get(units)
    if scale is None:
        raise CaptureError(f"{path}: unknown POINT:UNITS {units!r} (expected m, cm or mm)")
    pts = np.transpose(np.asarray(c["data"]["points"][:3], dtype=float), (2, 1, 0)) * scale  # (N, M, 3)
    declared = _c3d_declared_frames(path)  # ezc3d rewrites its header to the frames it could read
    if declared is not None and declared != pts.shape[0]:
        raise CaptureError(f"{path}: the header declares {declared} frames but {pts.shape[0]} were read: "
                           "the file is truncated or damaged")
    if pts.shape[0] < 5:
        raise CaptureError(f"{path}: too short: {pts.shape[0]} frames")
    get = _marker_getter(path, labels, pts)
    sources = {"handedness": "argument"}
    if handedness is None:  # the faster hand throws
        if "RFIN" in labels and "LFIN" in labels:
            speed = {s: np.nanmax(np.linalg.norm(np.diff(pts[:, labels.index(s + "FIN")], axis=0), axis=1)) for s in "RL"}
            handedness = "left" if speed["L"] > speed["R"] else "right"
            sources["handedness"] = "detected: the faster FIN marker"
        else:
            handedness = "right"
            sources["handedness"] = "default (no RFIN/LFIN pair to detect it)"
    arm = ["SHO", "ELB", "MELB", "WRA", "WRB", "FIN"]
    side = "R" if handedness == "right" else "L"
    other = "L" if side == "R" else "R"
    names = [side + n for n in arm] + [other + "SHO", "C7", "CLAV", "T10", "STRN", "LASI", "RASI"]
    names += ["LPSI", "RPSI"] if ("LPSI" in labels and "RPSI" in labels) or "SACR" not in labels else ["SACR"]
    raw = get(names)
    if handedness == "left":  # mirror y and relabel so the thrower looks right-handed
        flip = np.array([1.0, -1.0, 1.0])
        swap = {"L": "R", "R": "L"}
        raw = {(swap[n[0]] + n[1:] if n[0] in swap else n): v * flip for n, v in raw.items()}
    jc = c3d_joint_centres(raw)
    _check_lengths(path, jc, unit_hint=f" (POINT:UNITS says {units!r})")
    stature = None
    mm = re.match(r"^\d+_\d+_(\d+)_(\d+)_", path.name)  # OBP: USER_SESSION_HEIGHTin_WEIGHTlb_...
    if mm:
        stature = int(mm.group(1)) * 0.0254
        sources["stature"] = "the OBP file name (height in inches)"
    return _Capture(0.0, fs, jc, None, None, stature, handedness, None, raw["LSHO"], sources, c3d_thorax(raw),
                    raw["RELB"] - raw["RMELB"])


def _read_q(path: pathlib.Path):
    header, rows = _read_csv(path)
    required = ["time"] + [f"theta{i}" for i in range(12)]
    missing = [c for c in required if c not in header]
    if missing:
        raise CaptureError(f"{path}: missing columns {', '.join(missing)} "
                           "(a q CSV has time [s], theta0-2 [m], theta3-11 [rad])")
    _require_rows(path, rows, "one row per sample: time, theta0..theta11")
    cols = {c: _column(path, header, rows, c) for c in required}
    _check_finite(path, cols)
    if len(rows) < 5:
        raise CaptureError(f"{path}: too short: {len(rows)} samples (need at least 5)")
    t0, fs = _uniform_rate(cols["time"], str(path))
    q = np.stack([cols[f"theta{i}"] for i in range(12)], axis=1)
    if np.abs(q[:, :3]).max() > 50.0:
        raise CaptureError(f"{path}: theta0-2 up to {np.abs(q[:, :3]).max():.4g}: translations look like mm, expected m")
    if np.abs(q[:, 3:]).max() > 4 * math.pi:
        raise CaptureError(f"{path}: theta3-11 up to {np.abs(q[:, 3:]).max():.4g}: angles look like degrees, expected rad")
    return t0, fs, q


def save_motion_csv(path, motion: Motion) -> None:
    """Write a motion as a q CSV (time [s], theta0-2 [m], theta3-11 [rad]) readable by load_motion."""
    t, q = np.asarray(motion.t), np.asarray(motion.q)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time"] + [f"theta{i}" for i in range(12)])
        for ti, qi in zip(t, q):
            w.writerow([repr(float(ti))] + [repr(float(v)) for v in qi])
