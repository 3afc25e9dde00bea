"""Motion: derivative scheme, spline, resampling, the default pitch, validation."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import presets
from jaxpitch.balls import BALLS
from jaxpitch.dynamics import inverse_dynamics
from jaxpitch.model import default_arm
from jaxpitch.motion import (
    Motion, default_motion, derivatives, make_motion, natural_cubic_spline, paper_grid, resample,
)
from jaxpitch.analysis import check_events, pitch_events
from jaxpitch.release import release_index

EXACT_TOL = 1e-9  # second-order differences are exact on quadratics
SPLINE_TOL = 1e-9  # continuity of spline derivatives at the knots
RESAMPLE_TOL = 1e-6  # [rad] spline resampling of a smooth motion onto a finer grid and back
C2_HALVING_RATIO = 1.6  # halving h must shrink the acceleration steps by ~2 (a kink: <= 1)
TORQUE_FACTOR = 3.0  # "of the order": within a factor 3 of Fleisig et al. (1995)


def test_derivatives_exact_on_quadratics_and_second_order():
    t = np.linspace(0.0, 1.0, 41)
    q = 3.0 + 2.0 * t - 5.0 * t**2
    qd, qdd = derivatives(jnp.asarray(q), t[1] - t[0])
    np.testing.assert_allclose(qd, 2.0 - 10.0 * t, atol=EXACT_TOL)
    np.testing.assert_allclose(qdd, -10.0, atol=1e-7)
    errs = []
    for n in (51, 101):
        tt = np.linspace(0, 1, n)
        d1, d2 = derivatives(jnp.asarray(np.sin(3 * tt)), tt[1] - tt[0])
        errs.append((np.abs(d1 - 3 * np.cos(3 * tt)).max(), np.abs(d2 + 9 * np.sin(3 * tt)).max()))
    # halving h divides the error by ~4 (second order)
    assert errs[0][0] / errs[1][0] > 3.5 and errs[0][1] / errs[1][1] > 3.0


def test_natural_spline_is_c2_and_interpolates():
    rng = np.random.default_rng(0)
    x = np.sort(rng.uniform(0, 1, 7))
    y = rng.normal(size=7)
    v, _, _ = natural_cubic_spline(x, y, x)
    np.testing.assert_allclose(v, y, atol=SPLINE_TOL)
    eps = 1e-9
    for xi in x[1:-1]:
        left = natural_cubic_spline(x, y, [xi - eps])
        right = natural_cubic_spline(x, y, [xi + eps])
        for a, b in zip(left, right):
            np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)  # O(eps * third derivative)
    # natural end conditions
    _, _, d2 = natural_cubic_spline(x, y, x[[0, -1]])
    np.testing.assert_allclose(d2, 0.0, atol=SPLINE_TOL)


def test_tridiagonal_second_derivatives_equal_the_dense_solve():
    """The O(K) Thomas solve against the dense K x K system it replaced (de Boor ch. IV), 2 and 300 knots too."""
    from jaxpitch.motion import _natural_second_derivatives

    rng = np.random.default_rng(1)
    for k in (2, 3, 4, 300):
        x = np.cumsum(rng.uniform(0.01, 0.1, k))
        y = rng.normal(size=(k, 3))
        h = np.diff(x)
        a = np.eye(k)
        rhs = np.zeros((k, 3))
        for i in range(1, k - 1):
            a[i, i - 1], a[i, i], a[i, i + 1] = h[i - 1], 2 * (h[i - 1] + h[i]), h[i]
            rhs[i] = 6 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1])
        dense = np.linalg.solve(a, rhs)
        np.testing.assert_allclose(_natural_second_derivatives(h, y), dense, rtol=1e-12, atol=1e-9 * np.abs(dense).max())


def test_resample_round_trip():
    m = default_motion()
    fine = resample(m, np.linspace(float(m.t[0]), float(m.t[-1]), 1201))
    back = resample(fine, np.asarray(m.t))
    np.testing.assert_allclose(back.q, m.q, atol=RESAMPLE_TOL)


def test_paper_grid():
    t = paper_grid()
    assert t.size == 301
    np.testing.assert_allclose(t[1] - t[0], 0.00286687)
    np.testing.assert_allclose(t[-1], 0.860061, atol=1e-6)


def test_default_motion_is_c2_smooth():
    """The sampled acceleration's step-to-step change shrinks like h (C2), not like 1/h (a kink in qd).

    Sampled at h and h/2, a C2 motion's largest |qdd_{i+1} - qdd_i| halves; a
    kink in qd (a jump in qdd) would keep or double it.
    """
    def max_jump(n):
        m = default_motion(t=np.linspace(0.0, presets.MOTION_DURATION, n))
        _, qdd = derivatives(m.q, m.dt)
        return np.abs(np.diff(np.asarray(qdd)[4:-4], axis=0)).max(axis=0)  # interior (central differences)

    coarse, fine = max_jump(301), max_jump(601)
    moving = coarse > 1e-9
    assert np.all(coarse[moving] / fine[moving] > C2_HALVING_RATIO)


def test_default_motion_inside_human_ranges_except_layback():
    q = np.rad2deg(np.asarray(default_motion().q[:, 5:]))
    for j, (lo, hi) in enumerate(presets.JOINT_RANGES_DEG):
        assert q[:, j].min() >= lo and q[:, j].max() <= hi, f"theta{5 + j} leaves its range"
    # the layback exceeds the static 90 deg of external rotation, as in pitchers
    assert q[:, 2].max() > presets.STATIC_EXTERNAL_ROTATION_LIMIT + 60


def test_default_motion_release_speed_and_time_with_a_baseball():
    arm, ball = default_arm(), BALLS["baseball"]
    rel = release_index(arm, default_motion(arm), ball)
    assert bool(rel.valid)
    assert 30.0 <= float(rel.speed) <= 40.0
    assert abs(float(rel.time) - presets.DEFAULT_RELEASE_TIME) < 0.03  # Table 3: ~0.65 s


@pytest.fixture(scope="module")
def default_events():
    arm, ball = default_arm(), BALLS["baseball"]
    m = default_motion(arm)
    rel = release_index(arm, m, ball)
    assert bool(rel.valid)
    return pitch_events(m.t, m.q, int(rel.index), float(rel.speed))


@pytest.mark.parametrize("name", list(presets.PUBLISHED_EVENT_RANGES))
def test_default_motion_events_inside_published_ranges(default_events, name):
    """Each event of the default pitch, measured on the motion, inside its cited range (presets)."""
    lo, hi, unit, source = presets.PUBLISHED_EVENT_RANGES[name]
    v = default_events[name]
    assert lo <= v <= hi, f"{name} = {v:.4g} {unit}, published {lo:g}..{hi:g} ({source})"


def test_default_motion_event_order(default_events):
    """FC before MER before BR, with the OBP median foot-contact interval."""
    e = default_events
    assert e["fc_time"] < e["mer_time"] < e["release_time"]
    assert e["release_time"] - e["fc_time"] == pytest.approx(presets.FOOT_CONTACT_BEFORE_RELEASE, abs=presets.TIME_STEP)


def test_pitch_events_and_check_events_on_a_constructed_motion():
    """Known angles at known samples are read back; out-of-range values are flagged."""
    t = paper_grid()
    q = np.zeros((t.size, 12))
    i_br = 200
    q[:, 7] = np.deg2rad(100.0 * np.exp(-0.5 * ((t - t[i_br - 10]) / 0.02) ** 2))  # ER peak 10 samples before BR
    q[:, 8] = np.deg2rad(np.linspace(120.0, 20.0, t.size))  # elbow extends at a constant rate
    q[:, 6] = np.deg2rad(90.0)
    e = pitch_events(t, q, i_br, 33.0)
    assert e["max_shoulder_external_rotation"] == pytest.approx(100.0)
    assert e["mer_before_release"] == pytest.approx(10 * presets.TIME_STEP)
    assert e["shoulder_abduction_br"] == pytest.approx(90.0)
    assert e["max_elbow_extension_velocity"] == pytest.approx(100.0 / t[-1], rel=1e-9)
    rows = {r["name"]: r for r in check_events(e)}
    assert not rows["max_shoulder_external_rotation"]["inside"] and rows["shoulder_abduction_br"]["inside"]
    with pytest.raises(ValueError, match="release_index"):
        pitch_events(t, q, 0, 33.0)
    with pytest.raises(ValueError, match="q: expected shape"):
        pitch_events(t, q[:, :5], i_br, 33.0)


def test_default_motion_peak_torques_of_professional_order():
    """Shoulder internal-rotation torque (theta7) against Fleisig et al. (1995), like with like.

    The elbow has no varus degree of freedom, so Fleisig's elbow varus torque has no model
    counterpart and is not compared (docs/model.md, "Torques, like with like").
    """
    arm, ball = default_arm(), BALLS["baseball"]
    m = default_motion(arm)
    rel = release_index(arm, m, ball)
    held = inverse_dynamics(arm, m.q, m.qd, m.qdd, ball)
    free = inverse_dynamics(arm, m.q, m.qd, m.qdd, None)
    tau = np.where((np.arange(m.t.size) <= int(rel.index))[:, None], held, free)
    shoulder_ir = np.abs(tau[:, 7]).max()
    ref = presets.FLEISIG_SHOULDER_IR_TORQUE
    assert ref / TORQUE_FACTOR <= shoulder_ir <= ref * TORQUE_FACTOR


def test_make_motion_validation():
    t = paper_grid()
    with pytest.raises(ValueError, match="q: expected shape"):
        make_motion(t, np.zeros((300, 12)))
    with pytest.raises(ValueError, match="q: expected finite"):
        make_motion(t, np.full((301, 12), np.nan))
    with pytest.raises(ValueError, match="t: expected a uniform grid"):
        make_motion(np.r_[t[:-1], t[-1] + 0.1], np.zeros((301, 12)))
    with pytest.raises(ValueError, match="t_new"):
        resample(Motion(jnp.asarray(t), jnp.zeros((301, 12))), np.linspace(0, 2, 11))
