"""Motions: the time series of the 12 coordinates, their derivatives and resampling.

A :class:`Motion` holds a uniform time grid ``t`` and the coordinates ``q``;
velocities and accelerations are derived by ONE scheme, :func:`derivatives`,
which the objective uses too (so the torques it minimises are those of the
motion users see).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.checks import FieldSpec, as_float_array, check_fields, has_values, require_float64, validated_pytree
from jaxpitch.model import N_JOINTS  # the joint layout is the model's


@dataclasses.dataclass(frozen=True)
class Motion:
    """A motion on a uniform time grid (a frozen pytree).

    Attributes:
      t: sample times [s] (N,), uniform spacing, N >= 5.
      q: joint coordinates [m, rad] (N, 12); a batch of motions on one grid may
        carry leading axes (B, N, 12).

    Construction checks concrete values (finite, the grid uniform and increasing,
    the shapes): ValueError naming ``Motion.t`` or ``Motion.q``. JAX's own
    rebuilding (jit, vmap, tree.map) skips the checks (:mod:`jaxpitch.checks`).
    """

    t: jax.Array
    q: jax.Array

    def __post_init__(self):
        """Check the fields; see the class docstring."""
        check_fields(self, {"t": FieldSpec("s", (), "any", "time")})  # coerces; shape below
        object.__setattr__(self, "q", as_float_array("Motion", "q", self.q))
        t_shape, q_shape = np.shape(self.t), np.shape(self.q)
        if len(t_shape) != 1 or t_shape[0] < 5:
            raise ValueError(f"Motion.t: expected a 1-D time grid [s] of at least 5 samples, got shape {t_shape}")
        if len(q_shape) < 2 or q_shape[-2:] != (t_shape[0], N_JOINTS):
            raise ValueError(f"Motion.q: expected joint coordinates [m, rad] of shape (N, {N_JOINTS}) with "
                             f"N = len(t) = {t_shape[0]} (leading batch axes allowed), got shape {q_shape}")
        if has_values(self.t):
            check_grid(self.t, "Motion.t")
        if has_values(self.q):
            q = np.asarray(self.q)
            if not np.all(np.isfinite(q)):
                bad = np.argwhere(~np.isfinite(q))[0]
                raise ValueError(f"Motion.q: expected finite joint coordinates [m, rad], got a non-finite value "
                                 f"at index {tuple(int(i) for i in bad)} (sample, joint last)")

    @property
    def dt(self):
        """Time step [s] (the grid is uniform)."""
        return self.t[1] - self.t[0]

    @property
    def qd(self):
        """Joint velocities [m/s, rad/s] (N, 12), by :func:`derivatives`."""
        return derivatives(self.q, self.dt)[0]

    @property
    def qdd(self):
        """Joint accelerations [m/s^2, rad/s^2] (N, 12), by :func:`derivatives`."""
        return derivatives(self.q, self.dt)[1]


validated_pytree(("t", "q"), ())(Motion)


def derivatives(q, dt, axis: int = 0):
    """First and second time derivatives of samples on a uniform grid.

    Second-order finite differences: central in the interior,
    qd_i = (q_{i+1} - q_{i-1}) / 2h, qdd_i = (q_{i+1} - 2 q_i + q_{i-1}) / h^2,
    and second-order one-sided at the ends, qd_0 = (-3 q_0 + 4 q_1 - q_2) / 2h,
    qdd_0 = (2 q_0 - 5 q_1 + 4 q_2 - q_3) / h^2 (mirrored at the last sample)
    (Fornberg B. (1988) Math. Comp. 51:699-706, Table 1). Linear in q, so
    differentiable, jit-able and vmap-able.

    Args:
      q: samples with N >= 4 along ``axis``, any unit u.
      dt: time step [s] (scalar).
      axis: the time axis (0, time first, by default; -1 for time-last data).
    Returns:
      (qd [u/s], qdd [u/s^2]), each shaped like q.
    """
    q = jnp.asarray(q)
    ax = axis % q.ndim
    n = q.shape[ax]

    def sl(start, drop_end=0):  # samples start .. n - drop_end - 1 along the time axis
        return jax.lax.slice_in_dim(q, start, n - drop_end, axis=ax)

    def at(i):  # sample i (negative: from the end), keeping the axis
        return sl(i % n, n - i % n - 1)

    inner_d = (sl(2) - sl(0, 2)) / (2.0 * dt)
    first_d = (-3.0 * at(0) + 4.0 * at(1) - at(2)) / (2.0 * dt)
    last_d = (3.0 * at(-1) - 4.0 * at(-2) + at(-3)) / (2.0 * dt)
    qd = jnp.concatenate([first_d, inner_d, last_d], axis=ax)
    h2 = dt * dt
    inner_dd = (sl(2) - 2.0 * sl(1, 1) + sl(0, 2)) / h2
    first_dd = (2.0 * at(0) - 5.0 * at(1) + 4.0 * at(2) - at(3)) / h2
    last_dd = (2.0 * at(-1) - 5.0 * at(-2) + 4.0 * at(-3) - at(-4)) / h2
    qdd = jnp.concatenate([first_dd, inner_dd, last_dd], axis=ax)
    return qd, qdd


def paper_grid(start: float = 0.0) -> np.ndarray:
    """The paper's simulation grid: 301 samples, step 0.00286687 s, 0.860061 s long.

    Source: paper section 3, "Simulation Condition".
    """
    return start + presets.TIME_STEP * np.arange(presets.N_SAMPLES)


def _natural_second_derivatives(h, flat):
    """Second derivatives at the knots of the natural cubic spline (K, C), by the Thomas algorithm.

    The interior equations h_{i-1} m_{i-1} + 2 (h_{i-1} + h_i) m_i + h_i m_{i+1} = r_i with
    m_0 = m_{K-1} = 0 form a symmetric, strictly diagonally dominant tridiagonal system, so
    elimination without pivoting is stable (Golub & Van Loan 2013, section 4.3): O(K) time and
    memory instead of the dense K x K solve (vectorised over the C columns).
    """
    k = flat.shape[0]
    m = np.zeros_like(flat)
    if k < 3:
        return m
    r = 6 * ((flat[2:] - flat[1:-1]) / h[1:, None] - (flat[1:-1] - flat[:-2]) / h[:-1, None])  # (K-2, C)
    diag = 2 * (h[:-1] + h[1:])
    off = h[1:-1]  # coupling of interior unknowns i and i+1
    n = k - 2
    c = np.zeros(n)
    d = np.zeros_like(r)
    c_prev, d_prev = 0.0, np.zeros(flat.shape[1])
    for i in range(n):  # forward sweep
        lower = off[i - 1] if i > 0 else 0.0
        denom = diag[i] - lower * c_prev
        c[i] = (off[i] / denom) if i < n - 1 else 0.0
        d[i] = (r[i] - lower * d_prev) / denom
        c_prev, d_prev = c[i], d[i]
    x = np.zeros_like(r)
    x[-1] = d[-1]
    for i in range(n - 2, -1, -1):  # back substitution
        x[i] = d[i] - c[i] * x[i + 1]
    m[1:-1] = x
    return m


def natural_cubic_spline(x, y, x_new):
    """Evaluate the natural cubic spline through (x, y) at x_new (numpy; C2).

    Args:
      x: strictly increasing knots (K,), K >= 2; y: values (K, ...); x_new: (M,).
    Returns:
      (value, first derivative, second derivative) at x_new, each (M, ...).
    Source: de Boor C. (1978) A Practical Guide to Splines, ch. IV (second
    derivative form, natural end conditions). The knots' second derivatives by a
    tridiagonal solve, O(K) (:func:`_natural_second_derivatives`).
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    x_new = np.asarray(x_new, dtype=float)
    if x.ndim != 1 or x.size < 2 or np.any(np.diff(x) <= 0):
        raise ValueError(f"x: expected strictly increasing knots (K >= 2,), got {x!r}")
    k = x.size
    h = np.diff(x)
    flat = y.reshape(k, -1)
    m = _natural_second_derivatives(h, flat)  # second derivatives at the knots
    idx = np.clip(np.searchsorted(x, x_new, side="right") - 1, 0, k - 2)
    hi = h[idx][:, None]
    u = (x_new - x[idx])[:, None]
    v = (x[idx + 1] - x_new)[:, None]
    m0, m1, y0, y1 = m[idx], m[idx + 1], flat[idx], flat[idx + 1]
    val = m0 * v**3 / (6 * hi) + m1 * u**3 / (6 * hi) + (y0 / hi - m0 * hi / 6) * v + (y1 / hi - m1 * hi / 6) * u
    d1 = -m0 * v**2 / (2 * hi) + m1 * u**2 / (2 * hi) - (y0 / hi - m0 * hi / 6) + (y1 / hi - m1 * hi / 6)
    d2 = m0 * v / hi + m1 * u / hi
    shape = (x_new.size,) + y.shape[1:]
    return val.reshape(shape), d1.reshape(shape), d2.reshape(shape)


def resample(motion: Motion, t_new) -> Motion:
    """The same motion on another time grid, by a natural cubic spline (C2).

    Args:
      motion: the motion.
      t_new: new uniform grid [s] (M,), inside [t_0, t_N-1].
    Raises:
      ValueError: t_new not uniform, not increasing, or outside the motion's span.
    """
    t_old = np.asarray(motion.t)
    t_new = np.asarray(t_new, dtype=float)
    check_grid(t_new, "t_new")
    tol = 1e-9 * max(1.0, abs(t_old[-1]))
    if t_new[0] < t_old[0] - tol or t_new[-1] > t_old[-1] + tol:
        raise ValueError(
            f"t_new: expected times inside the motion's span [{t_old[0]:.6f}, {t_old[-1]:.6f}] s, "
            f"got [{t_new[0]:.6f}, {t_new[-1]:.6f}] s"
        )
    q, _, _ = natural_cubic_spline(t_old, np.asarray(motion.q), t_new)
    return Motion(t=jnp.asarray(t_new), q=jnp.asarray(q))


def check_grid(t, name: str = "t") -> None:
    """Raise ValueError unless t is a finite, increasing, uniform grid of >= 5 samples."""
    t = np.asarray(t, dtype=float)
    if t.ndim != 1 or t.size < 5:
        raise ValueError(f"{name}: expected a 1-D time grid with at least 5 samples, got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError(f"{name}: expected finite times, got non-finite values")
    dt = np.diff(t)
    if np.any(dt <= 0):
        raise ValueError(f"{name}: expected strictly increasing times")
    if np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean() + 1e-12:
        raise ValueError(f"{name}: expected a uniform grid, got steps from {dt.min():.6g} to {dt.max():.6g} s")


def make_motion(t, q) -> Motion:
    """A validated :class:`Motion` from a time grid and coordinates.

    Args: t: [s] (N,), uniform; q: [m, rad] (N, 12), finite.
    Raises: ValueError naming ``t`` or ``q`` and what was expected; Float64Error
    when JAX's float64 is off.
    """
    require_float64("make_motion")
    check_grid(t, "t")
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != N_JOINTS or q.shape[0] != np.asarray(t).size:
        raise ValueError(f"q: expected shape (N, 12) with N = len(t) = {np.asarray(t).size}, got {q.shape}")
    if not np.all(np.isfinite(q)):
        bad = np.argwhere(~np.isfinite(q))[0]
        raise ValueError(f"q: expected finite values, got a non-finite value at sample {bad[0]}, joint {bad[1]}")
    return Motion(t=jnp.asarray(np.asarray(t, dtype=float)), q=jnp.asarray(q))


def _keyframes():
    """Keyframes (time [s], value [m or deg]) per coordinate of the default pitch.

    Anchored at presets.DEFAULT_RELEASE_TIME ("br", the paper's Table 3 release
    time) with the OBP fastballs' median event intervals: foot contact FC,
    maximum external rotation MER, maximum internal rotation MIR. Values at FC
    and MER are OBP medians (presets.OBP_MEDIAN: horizontal abduction,
    abduction, external rotation, elbow flexion and pronation at FC, maximum
    external rotation, elbow flexion at MER). The shape around MER and release
    (the extra keyframes at MER - 0.05 / 0.025 / 0.01 s and BR - 0.015 /
    + 0.02 s) was tuned so that the motion itself, measured by
    :func:`jaxpitch.analysis.pitch_events` and not read off the keyframes,
    lies inside presets.PUBLISHED_EVENT_RANGES (tests/test_motion.py):
    maximum external rotation ~170 deg about 30 ms before release, elbow
    ~102 / 92 deg at FC / MER extending at ~2200 deg/s, internal rotation at
    ~4300 deg/s, abduction 95 deg at release, ball ~33 m/s. The paper's rule
    releases ~11 ms before the "br" keyframes (the ball's horizontal speed
    peaks while the wrist and elbow finish). Pelvis: stride of ~0.84 H mostly
    before FC, the hip lowering ~0.1 m; trunk: ~115 deg of axial rotation
    from closed to open, forward tilt to 40 deg at release. docs/model.md
    ("Motion") compares the events with their sources.
    """
    om = presets.OBP_MEDIAN
    br = presets.DEFAULT_RELEASE_TIME
    fc = br - presets.FOOT_CONTACT_BEFORE_RELEASE
    mer = br - presets.MER_BEFORE_RELEASE
    mir = br + presets.MIR_AFTER_RELEASE
    end = presets.MOTION_DURATION
    return {
        # pelvis (opposite hip) translation [m]
        0: ((0.0, 0.0), (0.25, 0.25), (fc, 0.80), (br, 0.98), (end, 1.06)),
        1: ((0.0, 0.0), (end, 0.0)),
        2: ((0.0, 0.95), (fc, 0.86), (br, 0.83), (end, 0.81)),
        # trunk rotation about local z (closed -95 deg -> open), peaking ~50 ms
        # before release as in the proximal-to-distal sequence, and forward tilt [deg]
        3: ((0.0, -95.0), (0.3, -92.0), (fc, -75.0), (br - 0.05, -5.0), (br, 20.0), (mir, 30.0), (end, 35.0)),
        # 40 deg at BR: inside the OBP interquartile range of torso_anterior_tilt_br
        # (27.2-44.1 deg, median 34.7); the median gives a 30.4 m/s release.
        4: ((0.0, -5.0), (fc, 0.0), (mer, 25.0), (br, 40.0), (mir, 48.0), (end, 52.0)),
        # shoulder horizontal adduction (+), abduction (+), external rotation (+) [deg]
        5: ((0.0, 20.0), (0.25, -25.0), (fc, -om["shoulder_horizontal_abduction_fp"]), (mer, -5.0), (br, 12.0), (mir, 25.0), (end, 45.0)),
        6: ((0.0, 40.0), (0.25, 70.0), (fc, om["shoulder_abduction_fp"]), (mer, 95.0), (br, 95.0), (mir, 88.0), (end, 60.0)),
        7: ((0.0, 0.0), (0.25, 20.0), (fc, om["shoulder_external_rotation_fp"]), (mer - 0.05, 140.0), (mer - 0.025, 166.0),
            (mer, om["max_shoulder_external_rotation"]), (br - 0.015, 155.0), (br, 100.0), (br + 0.02, 30.0),
            (mir + 0.01, 25.0), (mir + 0.06, 10.0), (end, 20.0)),
        # elbow flexion, pronation [deg]
        8: ((0.0, 100.0), (0.25, 75.0), (fc, om["elbow_flexion_fp"]), (mer - 0.05, 100.0), (mer - 0.01, om["elbow_flexion_mer"]),
            (br - 0.015, 37.0), (br, 25.0), (mir, 30.0), (end, 50.0)),
        9: ((0.0, 0.0), (fc, om["elbow_pronation_fp"]), (mer, 5.0), (br, 30.0), (mir, 55.0), (end, 50.0)),
        # wrist ulnar deviation, extension [deg]
        10: ((0.0, 0.0), (fc, 0.0), (mer, -5.0), (br, 10.0), (mir, 15.0), (end, 10.0)),
        11: ((0.0, 10.0), (fc, 30.0), (mer, 45.0), (br, 0.0), (mir, -30.0), (end, -30.0)),
    }


def default_motion(arm=None, t=None) -> Motion:
    """The embedded initial motion: a synthetic overhand fastball on the paper's grid.

    A natural cubic spline (C2) through the keyframes of :func:`_keyframes`,
    sampled on :func:`paper_grid` (301 samples over 0.860061 s). Angles in rad,
    translations in m. Release (by the paper's rule, :func:`jaxpitch.release.release_index`)
    falls near 0.65 s, as in Table 3.

    Args:
      arm: unused by the joint trajectories (they are anatomical angles); kept
        so a subject-specific motion can be substituted with the same call.
      t: another uniform grid inside [0, 0.860061] s (e.g. a finer one); None:
        :func:`paper_grid`.
    """
    del arm
    require_float64("default_motion")
    t = paper_grid() if t is None else np.asarray(t, dtype=float)
    check_grid(t, "t")
    q = np.zeros((t.size, N_JOINTS))
    for j, frames in _keyframes().items():
        kt, kv = np.array(frames, dtype=float).T
        val, _, _ = natural_cubic_spline(kt, kv, t)
        q[:, j] = val if j < 3 else np.deg2rad(val)
    return Motion(t=jnp.asarray(t), q=jnp.asarray(q))
