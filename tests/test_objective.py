"""Objective of eq. (4): parameterisations, weights rule, penalties, gradient."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compiled import objective_value_and_grad

from jaxpitch import presets
from jaxpitch.balls import BALLS
from jaxpitch.model import default_arm
from jaxpitch.motion import Motion, default_motion, derivatives
from jaxpitch.objective import (
    ObjectiveSettings, bspline_basis, continuous_release, make_args, motion_from_y, n_params, normalise_weights,
    objective, objective_renewing, terms,
)

RATIO_RTOL = 1e-9
GRAD_RTOL = 1e-5  # central differences with a 1e-4 step on a smooth objective
#: objective_renewing against objective with the same weights given: the same arithmetic in another
#: program (XLA may fuse it otherwise), relative to |E| and to max |grad E|.
RENEW_RTOL = 1e-12

#: One xdist worker runs this module, so the shared compiled functions below are built once.
pytestmark = pytest.mark.xdist_group("objective")

# Compiled once per input structure and shared by this module's tests: an eager call, or a jit of a
# closure over args, compiles the objective anew in every test (the suite is compile-bound).
_terms = jax.jit(terms)
_value = jax.jit(lambda y, args: objective(y, args)[0])
_value_and_grad = objective_value_and_grad  # tests/compiled.py: tests/test_adjoint.py runs it too
_release = jax.jit(lambda y, arm, ball, args: continuous_release(arm, motion_from_y(y, args), ball))
_release_time_grad = jax.jit(jax.grad(
    lambda y, arm, ball, args: continuous_release(arm, motion_from_y(y, args), ball).time))


@pytest.fixture(scope="module")
def setup():
    arm, m, ball = default_arm(), default_motion(), BALLS["baseball"]
    return arm, m, ball, make_args(arm, m, ball)


def test_bspline_basis_vanishes_with_two_derivatives_at_the_ends():
    t = np.linspace(0, 0.86, 301)
    b = bspline_basis(t, 12)
    d1, d2 = derivatives(jnp.asarray(b), t[1] - t[0])
    for arr in (b, d1, d2):
        np.testing.assert_allclose(np.asarray(arr)[[0, -1]], 0.0, atol=1e-30)  # held (up to rounding of the knot positions)
    # partition of unity in the middle of the window (away from the dropped end splines)
    h = (t[-4] - t[3]) / 15
    mid = (t > t[3] + 3 * h) & (t < t[-4] - 3 * h)
    np.testing.assert_allclose(b[mid].sum(1), 1.0, atol=1e-12)


@pytest.mark.parametrize("param", ["bspline", "samples"])
def test_zero_parameters_give_the_initial_motion_and_ends_are_held(param, setup):
    arm, m, ball, _ = setup
    args = make_args(arm, m, ball, ObjectiveSettings(parameterization=param, n_basis=10))
    np.testing.assert_allclose(motion_from_y(jnp.zeros(n_params(args)), args).q, m.q, atol=0)
    y = jnp.asarray(np.random.default_rng(0).normal(size=n_params(args)))
    q = motion_from_y(y, args).q
    np.testing.assert_allclose(q[:, :5], m.q[:, :5], atol=0)  # theta0..4 untouched
    qd = derivatives(q, m.dt)[0]
    for k in (0, -1):  # q and qd of the arm at both ends as in the initial motion
        np.testing.assert_allclose(q[k, 5:], m.q[k, 5:], atol=1e-12)
        np.testing.assert_allclose(qd[k, 5:], m.qd[k, 5:], atol=1e-8)


def test_weights_put_the_terms_in_the_papers_ratio(setup):
    arm, m, ball, args = setup
    vals = _terms(arm, m, ball).values
    weighted = args.weights * vals
    v0 = vals[0]
    for k, r in enumerate(presets.WEIGHT_RATIOS):
        if vals[k] > 0 and k != 3:
            np.testing.assert_allclose(weighted[k], r * v0, rtol=RATIO_RTOL)
    assert float(args.weights[0]) == 1.0


def test_zero_penalty_gets_the_unit_violation_weight(setup):
    arm, m, ball, _ = setup
    vals = _terms(arm, m, ball).values
    assert float(vals[3]) == 0.0  # the default motion is inside the joint ranges
    duration = float(m.t[-1] - m.t[0])
    w = normalise_weights(vals, duration)
    unit = np.deg2rad(1.0) ** 2 * duration  # 1 deg outside a range over the whole window
    np.testing.assert_allclose(w[3], presets.WEIGHT_RATIOS[3] * vals[0] / unit, rtol=RATIO_RTOL)
    assert np.all(np.isfinite(np.asarray(w)))


def test_penalties_respond_to_violations(setup):
    arm, m, ball, _ = setup
    base = _terms(arm, m, ball).values
    # push the elbow past 150 deg of flexion for the whole window: P_range grows
    q = m.q.at[:, 8].set(np.deg2rad(160.0))
    over = _terms(arm, Motion(m.t, q), ball).values
    x, on = np.deg2rad(10.0), np.deg2rad(presets.PENALTY_ONSET[1])  # 10 deg over, in the hinge's quadratic part
    expect = (x**2 - on * x + on**2 / 3) * float(m.t[-1] - m.t[0])
    np.testing.assert_allclose(over[3], expect, rtol=1e-6)
    # a heavier ball needs more torque: the torque penalty grows
    heavy = dataclasses.replace(ball, mass=ball.mass * 4)
    assert _terms(arm, m, heavy).values[4] > base[4]


def test_objective_gradient_against_finite_differences(setup):
    _, _, _, args = setup
    y0 = jnp.asarray(np.random.default_rng(1).normal(size=n_params(args))) * 0.01
    _, g = _value_and_grad(y0, args)
    e = lambda y: _value(y, args)  # noqa: E731
    rng = np.random.default_rng(2)
    for _ in range(3):
        d = jnp.asarray(rng.normal(size=y0.shape)) * 1e-4
        cd = lambda h: (e(y0 + h * d) - e(y0 - h * d)) / (2 * h)  # noqa: E731
        fd = (4 * cd(0.5) - cd(1.0)) / 3  # Richardson: central difference to O(h^4)
        assert abs(float(jnp.dot(g, d)) - float(fd)) <= GRAD_RTOL * abs(float(fd))


_renewing_value_and_grad = jax.jit(jax.value_and_grad(lambda y, args, renew: objective_renewing(y, args, renew),
                                                     has_aux=True))


def test_renewing_objective_is_the_objective_at_the_weights_renewed_there(setup):
    """renew: E and its gradient are objective's with normalise_weights of this y's terms, held constant.

    A gradient through the renewed weights (no stop_gradient) would differ: the weights depend on y.
    """
    _, m, _, args = setup
    y = jnp.asarray(np.random.default_rng(3).normal(size=n_params(args))) * 0.01
    ones = dataclasses.replace(args, weights=jnp.ones_like(args.weights))
    (e_r, aux_r), g_r = _renewing_value_and_grad(y, ones, jnp.asarray(True))
    w = normalise_weights(aux_r.terms, float(m.t[-1] - m.t[0]))
    assert not np.allclose(np.asarray(w), 1.0)  # the weights were renewed, not those given
    e, g = _value_and_grad(y, dataclasses.replace(args, weights=w))
    np.testing.assert_allclose(float(e_r), float(e), rtol=RENEW_RTOL)
    np.testing.assert_allclose(np.asarray(g_r), np.asarray(g), rtol=0, atol=RENEW_RTOL * float(jnp.max(jnp.abs(g))))
    np.testing.assert_allclose(np.asarray(aux_r.weighted), np.asarray(w * aux_r.terms), rtol=RENEW_RTOL)
    # renew False: the weights given
    (e_k, _), g_k = _renewing_value_and_grad(y, args, jnp.asarray(False))
    e, g = _value_and_grad(y, args)
    np.testing.assert_allclose(float(e_k), float(e), rtol=RENEW_RTOL)
    np.testing.assert_allclose(np.asarray(g_k), np.asarray(g), rtol=0, atol=RENEW_RTOL * float(jnp.max(jnp.abs(g))))


def test_bad_settings_raise():
    with pytest.raises(ValueError, match="parameterization"):
        ObjectiveSettings(parameterization="fourier")


def _release_moving_direction(arm, ball, args, samples=3.0):
    """A unit direction in y that moves t* fastest, and the step that moves it by ~``samples`` samples."""
    gt = _release_time_grad(jnp.zeros(n_params(args)), arm, ball, args)
    norm = float(jnp.linalg.norm(gt))
    return gt / norm, samples * float(args.t[1] - args.t[0]) / norm


def test_objective_is_continuous_where_the_release_sample_changes(setup):
    """Along a path on which the paper's release sample moves, E has no jump there."""
    arm, m, ball, args = setup
    d, s_max = _release_moving_direction(arm, ball, args)  # a path on which t* moves ~3 samples
    idx = lambda s: _release(s * d, arm, ball, args)[0]  # noqa: E731
    e = lambda s: _value(s * d, args)  # noqa: E731
    steps = np.linspace(0.0, s_max, 61)
    ids = np.array([int(idx(s)) for s in steps])
    switch = np.flatnonzero(np.diff(ids) != 0)
    assert switch.size > 0, "the path must cross a change of release sample"
    for k in switch[:3]:
        # bisect to the crossing, then compare E just before and after it
        a, b = steps[k], steps[k + 1]
        for _ in range(40):
            mid = 0.5 * (a + b)
            a, b = (mid, b) if int(idx(mid)) == ids[k] else (a, mid)
        jump = abs(float(e(b)) - float(e(a)))
        assert jump <= 1e-6 * abs(float(e(a))), f"E jumps by {jump} at the release change"


# ---------------------------------------------------------------- C1 everywhere (issue 10)
#: autodiff vs central differences along a unit direction, relative to |E|
C1_RTOL = 1e-6
#: one-sided differences at h and h/10 must approach the autodiff slope: the
#: error at h/10 below this fraction of the error at h (plus rounding)
ONE_SIDED_RATIO = 0.3


def _check_c1(e, y0, g, dirs, scale):
    """Autodiff = central differences, and both one-sided differences converge to it as h -> 0."""
    for d in dirs:
        d = d / jnp.linalg.norm(d)
        ad = float(g @ d)
        cd = (float(e(y0 + 1e-5 * d)) - float(e(y0 - 1e-5 * d))) / 2e-5
        assert abs(cd - ad) <= C1_RTOL * scale, (cd, ad)
        for sign in (1.0, -1.0):
            errs = []
            for h in (1e-3, 1e-4):
                fd = sign * (float(e(y0 + sign * h * d)) - float(e(y0))) / h
                errs.append(abs(fd - ad))
            # a kink would leave a one-sided difference off by a constant, not O(h)
            assert errs[1] <= ONE_SIDED_RATIO * errs[0] + 1e-9 * scale, (sign, errs, ad)


def test_objective_is_c1_at_the_initial_motion(setup):
    _, _, _, args = setup
    e = lambda y: _value(y, args)  # noqa: E731
    y0 = jnp.zeros(n_params(args))
    value, g = _value_and_grad(y0, args)
    rng = np.random.default_rng(3)
    _check_c1(e, y0, g, [g] + [jnp.asarray(rng.normal(size=y0.shape)) for _ in range(2)], abs(float(value)))


def test_objective_is_c1_where_the_release_falls_on_a_sample(setup):
    """Move along a path until t* sits exactly on a sample: E stays C1 there (the old |delta| kink)."""
    arm, m, ball, args = setup
    d, s_max = _release_moving_direction(arm, ball, args)
    rel = lambda s: _release(s * d, arm, ball, args)  # noqa: E731
    dt = float(m.dt)
    offset = lambda s: (float(rel(s).time) - float(m.t[0])) / dt  # noqa: E731  t* in samples
    s_grid = np.linspace(0.0, s_max, 81)
    u = np.array([offset(s) for s in s_grid])
    k = np.flatnonzero(np.floor(u[1:]) != np.floor(u[:-1]))
    assert k.size > 0, "the path must carry t* across a sample"
    a, b = s_grid[k[0]], s_grid[k[0] + 1]
    target = np.floor(u[k[0] + 1]) if u[k[0] + 1] > u[k[0]] else np.floor(u[k[0]])
    for _ in range(60):  # bisect to t* = t_target
        mid = 0.5 * (a + b)
        a, b = (mid, b) if (offset(mid) - target) * (offset(a) - target) > 0 else (a, mid)
    s_star = 0.5 * (a + b)
    assert abs(offset(s_star) - target) < 1e-9
    y0 = s_star * d
    value, gs = _value_and_grad(y0, args)
    e = lambda y: _value(y, args)  # noqa: E731
    rng = np.random.default_rng(4)
    _check_c1(e, y0, gs, [gs, d] + [jnp.asarray(rng.normal(size=y0.shape)) for _ in range(2)], abs(float(value)))


def test_penalty_shape_is_c2_with_the_documented_onset():
    from jaxpitch.objective import hinge2

    s = 0.5
    f = lambda x: hinge2(x, s)  # noqa: E731
    d1, d2 = jax.grad(f), jax.grad(jax.grad(f))
    for x0 in (0.0, s):  # the two joins
        for fn in (f, d1, d2):
            assert abs(float(fn(x0 - 1e-9)) - float(fn(x0 + 1e-9))) < 1e-6
    np.testing.assert_allclose(float(f(2.0)), 4.0 - s * 2.0 + s**2 / 3, rtol=1e-14)
    np.testing.assert_allclose(float(f(-1.0)), 0.0)
    np.testing.assert_allclose(float(hinge2(3.0)), 9.0)  # s = 0: the plain squared hinge
    assert abs(float(f(2.0)) - 4.0) <= s * 2.0  # within s x of max(0, x)^2


def test_split_integral_against_closed_form():
    """int held before t_r + int free after, for linear integrands; its t_r-derivative is held - free at t_r."""
    from jaxpitch.objective import _split_integral

    t = jnp.linspace(0.0, 1.0, 11)
    dt = t[1] - t[0]
    held, free = 2.0 + 3.0 * t, 1.0 - t
    for tr in (0.0, 0.3, 0.35, 0.999, 1.0):
        exact = (2 * tr + 1.5 * tr**2) + ((1.0 - 0.5) - (tr - 0.5 * tr**2))
        np.testing.assert_allclose(float(_split_integral(held, free, tr, t, dt)), exact, rtol=1e-12)
    slope = jax.grad(lambda tr: _split_integral(held, free, tr, t, dt))(0.35)
    np.testing.assert_allclose(float(slope), (2 + 3 * 0.35) - (1 - 0.35), rtol=1e-12)
