"""Tests of jaxpitch.balls: Table 2 balls, quadrature, football fit, make_ball, batches."""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import beta

from jaxpitch import balls, presets
from jaxpitch.balls import BALLS, Ball, make_ball, stack_balls

#: Agreement with Table 2 (printed to 4-5 significant figures) [relative].
TABLE2_RTOL = 5e-3
#: Quadrature vs closed forms for polynomial integrands (exact up to rounding).
QUADRATURE_RTOL = 1e-8

SPHERES = [n for n in presets.BALL_ORDER if n != "american_football"]


def test_balls_in_table2_order():
    assert tuple(BALLS) == presets.BALL_ORDER
    assert all(isinstance(b, Ball) and b.name == n for n, b in BALLS.items())


@pytest.mark.parametrize("name", SPHERES)
def test_sphere_matches_table2(name):
    mass, radius, volume, density, inertia = presets.TABLE2[name]
    b = BALLS[name]
    assert b.shape == "sphere"
    assert float(b.mass) == mass
    np.testing.assert_allclose(b.half_lengths, [radius] * 3, rtol=0)
    assert float(b.radius) == radius
    np.testing.assert_allclose(float(b.volume), volume, rtol=TABLE2_RTOL)
    np.testing.assert_allclose(float(b.density), density, rtol=TABLE2_RTOL)
    np.testing.assert_allclose(np.diag(b.inertia), inertia, rtol=TABLE2_RTOL)
    assert b.inertia.shape == (3, 3)
    np.testing.assert_array_equal(b.inertia - np.diag(np.diag(b.inertia)), 0.0)


@pytest.mark.parametrize("name", SPHERES)
def test_sphere_quadrature_matches_closed_form(name):
    b = BALLS[name]
    m, r = float(b.mass), float(b.radius)
    np.testing.assert_allclose(np.diag(b.inertia), [0.4 * m * r**2] * 3, rtol=QUADRATURE_RTOL)
    np.testing.assert_allclose(float(b.volume), 4.0 / 3.0 * math.pi * r**3, rtol=QUADRATURE_RTOL)
    np.testing.assert_allclose(float(b.density), m / (4.0 / 3.0 * math.pi * r**3), rtol=QUADRATURE_RTOL)


def test_spheroid_quadrature_matches_closed_form():
    m, a, b = 0.425, 0.143, 0.085
    s = make_ball("spheroid", m, b, shape="spheroid", half_length=a)
    np.testing.assert_allclose(float(s.volume), 4.0 / 3.0 * math.pi * a * b**2, rtol=QUADRATURE_RTOL)
    # Solid ellipsoid: I_axis = 2/5 m b^2, I_perp = 1/5 m (a^2 + b^2).
    np.testing.assert_allclose(
        np.diag(s.inertia), [m * (a**2 + b**2) / 5, 2 * m * b**2 / 5, m * (a**2 + b**2) / 5], rtol=QUADRATURE_RTOL
    )
    np.testing.assert_allclose(s.half_lengths, [b, a, b], rtol=0)


@pytest.mark.parametrize("n", [0.75, 1.0, balls.FOOTBALL_PROFILE_EXPONENT, 3.0])
def test_power_profile_quadrature_matches_beta_functions(n):
    # r = b (1 - u^2)^n, u = s/a: int_{-1}^{1} (1-u^2)^p du = B(1/2, p+1),
    # int u^2 (1-u^2)^p du = B(3/2, p+1). The endpoint factor (1-u)^(2n) is
    # not smooth for non-integer 2n, so Gauss-Legendre converges algebraically
    # (~N^-(4n+2)); with 128 nodes it is well inside QUADRATURE_RTOL.
    a, b = 0.143, 0.085
    vol, i_axis, i_perp = balls.revolution_integrals(lambda s: b**2 * (1 - (s / a) ** 2) ** (2 * n), a)
    np.testing.assert_allclose(vol, math.pi * b**2 * a * beta(0.5, 2 * n + 1), rtol=QUADRATURE_RTOL)
    np.testing.assert_allclose(i_axis, 0.5 * math.pi * b**4 * a * beta(0.5, 4 * n + 1), rtol=QUADRATURE_RTOL)
    i_perp_exact = math.pi * (b**4 * a * beta(0.5, 4 * n + 1) / 4 + b**2 * a**3 * beta(1.5, 2 * n + 1))
    np.testing.assert_allclose(i_perp, i_perp_exact, rtol=QUADRATURE_RTOL)


def test_football_report_numbers():
    rep = balls.football_report()
    t = rep["table2"]
    assert (rep["half_length"], rep["radius"], rep["mass"]) == (0.1430, 0.0850, 0.425)
    # Spheroid: 4/3 pi a b^2 = 4327.8 cm^3, far from Table 2's 2733.0 cm^3.
    np.testing.assert_allclose(rep["spheroid"]["volume"], 4327.75e-6, rtol=1e-5)
    assert rep["spheroid"]["relative_error"]["volume"] > 0.5
    # Fitted profile reproduces the volume (and so the density) ...
    assert 1.5 < rep["profile_exponent"] < 2.2
    np.testing.assert_allclose(rep["fitted"]["volume"], t["volume"], rtol=1e-9)
    np.testing.assert_allclose(rep["fitted"]["density"], t["density"], rtol=TABLE2_RTOL)
    # ... and comes within 10 % of both moments, but not within 0.5 % (hence
    # BALLS uses Table 2's inertia); the axis moment is the smaller one.
    for key in ("inertia_axis", "inertia_perp"):
        err = abs(rep["fitted"]["relative_error"][key])
        assert TABLE2_RTOL < err < 0.10, (key, err)
        assert abs(rep["fitted"]["relative_error"][key]) < abs(rep["spheroid"]["relative_error"][key])
    assert rep["fitted"]["inertia_axis"] < rep["fitted"]["inertia_perp"]


def test_football_ball_uses_table2():
    mass, (a, b), volume, density, inertia = presets.TABLE2["american_football"]
    fb = BALLS["american_football"]
    assert fb.shape == "football"
    np.testing.assert_array_equal(fb.half_lengths, [b, a, b])
    assert float(fb.radius) == b
    assert (float(fb.mass), float(fb.volume), float(fb.density)) == (mass, volume, density)
    np.testing.assert_array_equal(fb.inertia, np.diag(inertia))
    assert fb.inertia[1, 1] < fb.inertia[0, 0]  # long axis = y


@pytest.mark.parametrize("name", presets.BALL_ORDER)
def test_linear_drag_matches_quadratic_drag_at_reference_speed(name):
    b = BALLS[name]
    v = presets.LINEAR_DRAG_REFERENCE_SPEED
    quadratic = 0.5 * presets.AIR_DENSITY * presets.DRAG_COEFFICIENTS[name] * math.pi * float(b.radius) ** 2 * v**2
    np.testing.assert_allclose(float(b.linear_drag) * v, quadratic, rtol=1e-12)
    assert float(b.drag_coefficient) == presets.DRAG_COEFFICIENTS[name]
    assert 0.0 < float(b.linear_drag) < 1.0
    np.testing.assert_allclose(float(b.drag_time_constant), float(b.mass) / float(b.linear_drag))


def test_make_ball_reproduces_table_ball_and_football_solid():
    ref = BALLS["baseball"]
    b = make_ball("baseball", 0.1418, 0.0363, drag_coefficient=presets.DRAG_COEFFICIENTS["baseball"])
    for f in dataclasses.fields(Ball):
        np.testing.assert_array_equal(getattr(b, f.name), getattr(ref, f.name))
    fb = make_ball("fb", 0.425, 0.085, shape="football", half_length=0.143)
    np.testing.assert_allclose(float(fb.volume), 2733.0e-6, rtol=1e-9)
    assert float(fb.drag_coefficient) == presets.DEFAULT_FOOTBALL_DRAG_COEFFICIENT
    assert float(make_ball("s", 0.1, 0.03).drag_coefficient) == presets.DEFAULT_SPHERE_DRAG_COEFFICIENT


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(mass=-0.1), r"mass: expected a positive finite number in kg, got -0\.1"),
        (dict(mass=0.0), r"mass: .*got 0\.0"),
        (dict(mass=float("nan")), r"mass: .*got nan"),
        (dict(mass=None), r"mass: .*got None"),
        (dict(radius=float("inf")), r"radius: expected a positive finite number in m, got inf"),
        (dict(radius=-1), r"radius: .*got -1"),
        (dict(shape="football"), r"half_length: .*got None"),
        (dict(shape="spheroid", half_length=-0.2), r"half_length: .*got -0\.2"),
        (dict(half_length=0.1), r"half_length: only for a spheroid"),
        (dict(shape="cube"), r"shape: expected one of"),
        (dict(drag_coefficient=-0.3), r"drag_coefficient: expected a non-negative finite number"),
        (dict(name=""), r"name: expected a non-empty string"),
        (dict(shape="football", half_length=0.14, profile_exponent=0.0), r"profile_exponent: .*got 0\.0"),
    ],
)
def test_make_ball_errors_name_the_field(kwargs, match):
    args = dict(name="x", mass=0.1, radius=0.03)
    args.update(kwargs)
    name, mass, radius = args.pop("name"), args.pop("mass"), args.pop("radius")
    with pytest.raises(ValueError, match=match):
        make_ball(name, mass, radius, **args)


def test_ball_is_pytree_and_jit_traces_leaves():
    b = BALLS["golf"]
    leaves = jax.tree.leaves(b)
    assert len(leaves) == 8
    f = jax.jit(lambda ball: ball.mass * ball.radius**2)
    np.testing.assert_allclose(f(b), float(b.mass) * float(b.radius) ** 2, rtol=1e-14)
    g = jax.grad(lambda ball: ball.mass * ball.radius**2)(b)
    np.testing.assert_allclose(g.mass, float(b.radius) ** 2, rtol=1e-14)


def test_stack_balls_and_vmap():
    batch = balls.stack_balls(BALLS)
    n = len(presets.BALL_ORDER)
    assert balls.ball_names(batch) == presets.BALL_ORDER == balls.ball_names(BALLS)
    assert batch.mass.shape == (n,)
    assert batch.half_lengths.shape == (n, 3)
    assert batch.inertia.shape == (n, 3, 3)
    assert batch.shape[presets.BALL_ORDER.index("american_football")] == "football"
    trace = jax.vmap(lambda b: jnp.trace(b.inertia) / b.mass)(batch)
    expected = [np.trace(BALLS[k].inertia) / float(BALLS[k].mass) for k in presets.BALL_ORDER]
    np.testing.assert_allclose(trace, expected, rtol=1e-14)
    # The tree.map idiom works for balls with equal metadata.
    b1, b2 = make_ball("x", 0.1, 0.03), make_ball("x", 0.2, 0.04)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), b1, b2)
    np.testing.assert_allclose(stacked.mass, [0.1, 0.2])
    with pytest.raises(ValueError, match="balls"):
        balls.stack_balls([])


def test_one_compilation_serves_every_ball():
    """Names and shapes are labels outside the pytree structure: jit traces once for the 8 balls."""
    import jax

    traces = []

    @jax.jit
    def f(ball):
        traces.append(1)
        return ball.mass * ball.radius

    for b in BALLS.values():
        f(b)
    assert len(traces) == 1
    # balls of different names and shapes stack by tree.map too; JAX's rebuilt Ball carries no label
    stacked = jax.tree.map(lambda *x: jax.numpy.stack(x), *BALLS.values())
    assert stacked.mass.shape == (8,) and stacked.name is None
    assert stack_balls(BALLS).name == tuple(BALLS)  # stack_balls keeps the labels
