"""Filtering and checks of captured samples, numpy only (see :mod:`jaxpitch.capture`).
"""

from __future__ import annotations

import math

import numpy as np

from jaxpitch.capture.common import CaptureError, PLAUSIBLE_LENGTHS
from jaxpitch.release import release_from_path


# ---------------------------------------------------------------------------
# Filtering and small helpers (numpy)
# ---------------------------------------------------------------------------
def lowpass(x, fs: float, cutoff: float) -> np.ndarray:
    """Zero-lag 4th-order Butterworth low-pass of samples along axis 0 (numpy).

    A 2nd-order Butterworth section (bilinear transform) run forwards and
    backwards; the cut-off is corrected for the two passes, so the combined
    response is -3 dB at ``cutoff`` (Winter D.A. 2009, Biomechanics and Motor
    Control of Human Movement, 4th ed., section 3.4.4.3: C = (2^(1/2) - 1)^(1/4)
    = 0.802). Ends: odd reflection over ``3 * ceil(fs / cutoff)`` samples and
    steady-state initial conditions, as ``scipy.signal.filtfilt(padtype="odd")``.

    Args: x: samples (N, ...); fs: sampling rate [Hz]; cutoff [Hz], < fs / 2.
    """
    x = np.asarray(x, dtype=float)
    if not 0 < cutoff < 0.5 * fs:
        raise ValueError(f"cutoff: expected 0 < cutoff < fs/2 = {0.5 * fs:g} Hz, got {cutoff!r}")
    b, a = butter2_coefficients(fs, cutoff)
    n = x.shape[0]
    pad = min(n - 1, 3 * int(math.ceil(fs / cutoff)))
    ext = np.concatenate([2 * x[0] - x[pad:0:-1], x, 2 * x[-1] - x[-2:-pad - 2:-1]], axis=0)
    y = _biquad(b, a, ext)
    y = _biquad(b, a, y[::-1])[::-1]
    return y[pad:pad + n]


def butter2_coefficients(fs: float, cutoff: float):
    """(b, a) of the 2nd-order Butterworth low-pass used by :func:`lowpass` (pass-corrected)."""
    correction = (2.0 ** 0.5 - 1.0) ** 0.25  # two passes (Winter 2009)
    k = math.tan(math.pi * cutoff / fs) / correction
    s2 = math.sqrt(2.0)
    den = 1.0 + s2 * k + k * k
    b0 = k * k / den
    return np.array([b0, 2 * b0, b0]), np.array([1.0, 2 * (k * k - 1) / den, (1 - s2 * k + k * k) / den])


def _biquad(b, a, x):
    """Direct-form-II-transposed biquad along axis 0, steady-state start at x[0]."""
    z1 = (b[1] + b[2] - a[1] - a[2]) * x[0]
    z2 = (b[2] - a[2]) * x[0]
    y = np.empty_like(x)
    for i in range(x.shape[0]):
        xi = x[i]
        yi = b[0] * xi + z1
        z1 = b[1] * xi - a[1] * yi + z2
        z2 = b[2] * xi - a[2] * yi
        y[i] = yi
    return y


def _ranges(idx) -> str:
    """Compact frame list: [3,4,5,9] -> '3-5, 9' (at most 6 ranges)."""
    idx = sorted(int(i) for i in idx)
    out, start, prev = [], idx[0], idx[0]
    for i in idx[1:] + [None]:
        if i is not None and i == prev + 1:
            prev = i
            continue
        out.append(f"{start}" if start == prev else f"{start}-{prev}")
        if i is not None:
            start = prev = i
    return ", ".join(out[:6]) + (f", ... ({len(out)} gaps)" if len(out) > 6 else "")


def _uniform_rate(t, where: str):
    """(t0, fs) of a time column rounded to a few decimals; error if not uniform."""
    t = np.asarray(t, dtype=float)
    if t.size < 2 or np.any(np.diff(t) <= 0):
        bad = int(np.argmax(np.diff(t) <= 0)) if t.size >= 2 else 0
        raise CaptureError(f"{where}: time column not strictly increasing (at row {bad + 1})")
    fs = (t.size - 1) / (t[-1] - t[0])
    dev = np.abs(t - (t[0] + np.arange(t.size) / fs))
    if dev.max() > 0.3 / fs:
        bad = int(np.argmax(dev))
        raise CaptureError(f"{where}: time column not uniform (frames dropped?): sample {bad} at "
                           f"{t[bad]:.4f} s, {dev.max() * 1e3:.2f} ms off a {fs:.2f} Hz grid")
    return float(t[0]), float(fs)


def _check_finite(path, columns: dict, frame_offset=0, extra=""):
    """Raise on NaN / missing values: name the column and the frames."""
    for name, col in columns.items():
        bad = ~np.isfinite(np.asarray(col, dtype=float))
        if bad.ndim > 1:
            bad = bad.any(axis=tuple(range(1, bad.ndim)))
        if bad.any():
            frames = np.nonzero(bad)[0] + frame_offset
            raise CaptureError(f"{path}: NaN or empty values in {name}{extra} at frames {_ranges(frames)} (0-based) "
                               f"({bad.sum()} of {bad.size}); gaps are not filled in, fill or trim them first")


def _check_lengths(path, pts: dict, unit_hint: str = ""):
    """Median segment lengths; raise when they are implausible for metres (e.g. mm)."""
    med = {}
    for (a, b) in PLAUSIBLE_LENGTHS:
        med[(a, b)] = float(np.median(np.linalg.norm(pts[b] - pts[a], axis=-1)))
    bad = [(k, v) for k, v in med.items() if not PLAUSIBLE_LENGTHS[k][0] <= v <= PLAUSIBLE_LENGTHS[k][1]]
    if bad:
        desc = ", ".join(f"{a}->{b} {v:.4g}" for (a, b), v in med.items())
        hint = ""
        if all(PLAUSIBLE_LENGTHS[k][0] <= v / 1000 <= PLAUSIBLE_LENGTHS[k][1] for k, v in med.items()):
            hint = "; the joint centres look like millimetres, convert them to metres"
        elif all(PLAUSIBLE_LENGTHS[k][0] <= v / 100 <= PLAUSIBLE_LENGTHS[k][1] for k, v in med.items()):
            hint = "; the joint centres look like centimetres, convert them to metres"
        raise CaptureError(f"{path}: implausible segment lengths for metres (medians: {desc}){hint}{unit_hint}")
    return med


def release_by_rule(t, point) -> int:
    """The paper's release rule on a sampled point: index of the release sample.

    Among samples whose vertical velocity is downward (v_z < 0), the one with the
    largest horizontal speed (paper, "Mathematical Model";
    :func:`jaxpitch.release.release_from_path`); velocities by central
    differences (numpy.gradient) of the measured point. On the OBP pitches 1031_2 and 1031_3
    this lies 6-8 ms before the files' BR_time.
    """
    t, point = np.asarray(t, dtype=float), np.asarray(point, dtype=float)
    v = np.gradient(point, t, axis=0)
    return int(release_from_path(t, point, v).index)  # the rule itself: jaxpitch.release
