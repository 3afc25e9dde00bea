"""Tests of jaxpitch.flight: closed-form linear-drag flight, vacuum limit, gradients."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from jaxpitch import presets
from jaxpitch.balls import BALLS, stack_balls
from jaxpitch.flight import ball_flight, flight_state

#: Closed form vs solve_ivp (rtol 1e-10) [m] and [m/s].
ODE_ATOL_POSITION = 1e-7
ODE_ATOL_VELOCITY = 1e-7
#: Vacuum limit vs the parabola [m] (rounding only).
VACUUM_ATOL = 1e-12
#: x(flight_time) vs the target plane [m].
TARGET_ATOL = 1e-9
#: Analytic gradients vs finite differences [relative].
FD_RTOL = 1e-6

P0 = np.array([1.5, -0.3, 1.8])  # release point [m]
V0 = np.array([35.0, 0.5, -1.0])  # release velocity [m/s]
G = np.asarray(presets.GRAVITY)


def _with_drag(ball, k):
    return dataclasses.replace(ball, linear_drag=np.asarray(k, dtype=np.float64))


def _ode_solution(m, k, p0, v0, t_eval):
    def rhs(_, y):
        return np.concatenate([y[3:], G - k / m * y[3:]])

    sol = solve_ivp(rhs, (0.0, t_eval[-1]), np.concatenate([p0, v0]), t_eval=t_eval, rtol=1e-10, atol=1e-12,
                    method="DOP853")
    assert sol.success
    return sol.y[:3].T, sol.y[3:].T


@pytest.mark.parametrize("name, k_scale", [("baseball", 1.0), ("basketball", 1.0), ("handball", 2.0)])
def test_closed_form_matches_numerical_integration(name, k_scale):
    ball = _with_drag(BALLS[name], k_scale * float(BALLS[name].linear_drag))
    res = ball_flight(ball, P0, V0)
    p_ref, v_ref = _ode_solution(float(ball.mass), float(ball.linear_drag), P0, V0, np.asarray(res.t))
    np.testing.assert_allclose(res.p, p_ref, atol=ODE_ATOL_POSITION, rtol=0)
    np.testing.assert_allclose(res.v, v_ref, atol=ODE_ATOL_VELOCITY, rtol=0)
    # Drag matters here (so the comparison tests the drag term), e.g. > 1 cm.
    p_vac = P0 + V0 * np.asarray(res.t)[:, None] + 0.5 * G * np.asarray(res.t)[:, None] ** 2
    assert np.max(np.abs(p_vac - p_ref)) > 1e-2


def test_flight_state_across_series_threshold():
    # lam t crosses 0.1, where phi1/phi2 switch from series to expm1 forms.
    ball = BALLS["basketball"]
    lam = float(ball.linear_drag / ball.mass)
    t = np.linspace(0.0, 0.3 / lam, 61)
    p, v = flight_state(ball, P0, V0, t)
    p_ref, v_ref = _ode_solution(float(ball.mass), float(ball.linear_drag), P0, V0, t)
    np.testing.assert_allclose(p, p_ref, atol=ODE_ATOL_POSITION, rtol=0)
    np.testing.assert_allclose(v, v_ref, atol=ODE_ATOL_VELOCITY, rtol=0)


@pytest.mark.parametrize("k, atol", [(0.0, VACUUM_ATOL), (1e-14, 1e-10)])
def test_vacuum_limit_is_the_parabola(k, atol):
    # k = 1e-14 kg/s: the true drag effect is ~ v0 (k/m) t^2 ~ 1e-12 m, so
    # agreement within 1e-10 shows the k -> 0 limit is continuous.
    ball = _with_drag(BALLS["baseball"], k)
    res = ball_flight(ball, P0, V0)
    t = np.asarray(res.t)[:, None]
    np.testing.assert_allclose(res.p, P0 + V0 * t + 0.5 * G * t**2, atol=atol, rtol=0)
    np.testing.assert_allclose(res.v, V0 + G * t, atol=atol, rtol=0)
    np.testing.assert_allclose(res.flight_time, presets.PITCH_DISTANCE / V0[0], rtol=1e-12)


def _outputs(k, p0, v0):
    ball = _with_drag(BALLS["baseball"], 0.0)
    ball = dataclasses.replace(ball, linear_drag=k)
    r = ball_flight(ball, p0, v0)
    return jnp.concatenate([r.arrival_point, jnp.stack([r.flight_time, r.arrival_speed]), r.p[100]])


#: Reverse-mode Jacobian (what jax.grad and the optimisers use), jitted once.
_jacobian = jax.jit(jax.jacrev(_outputs, argnums=(0, 1, 2)))


@pytest.mark.parametrize("k0", [0.0, 0.03])
def test_gradient_finite_and_matches_finite_differences(k0):
    k0 = jnp.asarray(k0)
    jac_k, jac_p0, jac_v0 = _jacobian(k0, jnp.asarray(P0), jnp.asarray(V0))
    for j in (jac_k, jac_p0, jac_v0):
        assert np.all(np.isfinite(j))
    # Finite differences in k: one-sided second order (k >= 0 is required).
    h = 1e-5
    f = [np.asarray(_outputs(k0 + i * h, P0, V0)) for i in range(3)]
    fd = (-3 * f[0] + 4 * f[1] - f[2]) / (2 * h)
    np.testing.assert_allclose(jac_k, fd, rtol=FD_RTOL, atol=1e-9)
    # Central differences in v0[0] and p0[2].
    e = np.eye(3)
    fd_v = (np.asarray(_outputs(k0, P0, V0 + h * e[0])) - np.asarray(_outputs(k0, P0, V0 - h * e[0]))) / (2 * h)
    np.testing.assert_allclose(jac_v0[:, 0], fd_v, rtol=FD_RTOL, atol=1e-9)
    fd_p = (np.asarray(_outputs(k0, P0 + h * e[2], V0)) - np.asarray(_outputs(k0, P0 - h * e[2], V0))) / (2 * h)
    np.testing.assert_allclose(jac_p0[:, 2], fd_p, rtol=FD_RTOL, atol=1e-9)


def test_gradient_at_zero_drag_matches_series():
    # d p(t) / d lam at lam = 0 and fixed t: -v0 t^2 / 2 - g t^3 / 6.
    t = 0.4
    ball = _with_drag(BALLS["baseball"], 0.0)
    m = float(ball.mass)
    dp_dk = jax.jacfwd(lambda k: flight_state(dataclasses.replace(ball, linear_drag=k), P0, V0, t)[0])(0.0)
    np.testing.assert_allclose(dp_dk, (-V0 * t**2 / 2 - G * t**3 / 6) / m, rtol=1e-12)


@pytest.mark.parametrize("name", presets.BALL_ORDER)
def test_flight_time_and_arrival_consistent(name):
    res = ball_flight(BALLS[name], P0, V0)
    T = float(res.flight_time)
    p_T, v_T = flight_state(BALLS[name], P0, V0, T)
    np.testing.assert_allclose(p_T[0], P0[0] + presets.PITCH_DISTANCE, atol=TARGET_ATOL, rtol=0)
    np.testing.assert_allclose(res.arrival_point, p_T, atol=1e-12, rtol=0)
    np.testing.assert_allclose(res.arrival_speed, np.linalg.norm(v_T), rtol=1e-12)
    np.testing.assert_allclose(res.p[-1], res.arrival_point, atol=1e-12, rtol=0)
    np.testing.assert_allclose([res.t[0], res.t[-1]], [0.0, T], atol=1e-15)
    assert res.t.shape == (200,) and res.p.shape == (200, 3) and res.v.shape == (200, 3)
    # Drag slows the ball: longer than the vacuum time, slower than at release.
    assert T > presets.PITCH_DISTANCE / V0[0]
    assert res.arrival_speed < np.linalg.norm(V0 + G * T) + 1e-9


def test_baseball_at_35_mps_reaches_plate_in_about_half_a_second():
    res = ball_flight(BALLS["baseball"], P0, np.array([35.0, 0.0, 0.0]))
    assert 0.50 < float(res.flight_time) < 0.56
    assert 30.0 < float(res.arrival_speed) < 35.0
    assert -1.6 < float(res.arrival_point[2] - P0[2]) < -1.3  # drop ~ g T^2 / 2


def test_jit_and_vmap_over_balls_and_initial_conditions():
    batch = stack_balls(BALLS)
    f = jax.jit(jax.vmap(lambda b: ball_flight(b, P0, V0)))
    res = f(batch)
    assert res.p.shape == (len(BALLS), 200, 3)
    for i, name in enumerate(presets.BALL_ORDER):
        single = ball_flight(BALLS[name], P0, V0)
        np.testing.assert_allclose(res.flight_time[i], single.flight_time, rtol=1e-12)
        np.testing.assert_allclose(res.p[i], single.p, atol=1e-12, rtol=0)
    v0s = jnp.stack([V0, V0 * 0.8, V0 * 1.2])
    res_v = jax.vmap(lambda v: ball_flight(BALLS["tennis"], P0, v))(v0s)
    for i in range(3):
        single = ball_flight(BALLS["tennis"], P0, np.asarray(v0s[i]))
        np.testing.assert_allclose(res_v.arrival_point[i], single.arrival_point, atol=1e-12, rtol=0)
    assert float(res_v.flight_time[1]) > float(res_v.flight_time[0]) > float(res_v.flight_time[2])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(p0=np.zeros(2)), r"p0: expected shape \(3,\)"),
        (dict(v0=np.array([-1.0, 0.0, 0.0])), r"v0: expected v0\[0\] > 0"),
        (dict(v0=np.array([0.0, 0.0, 5.0])), r"v0: expected v0\[0\] > 0"),
        (dict(v0=np.array([30.0, np.nan, 0.0])), r"v0: expected finite"),
        (dict(gravity=(0.0, np.inf, -9.81)), r"gravity: expected finite"),
        (dict(target_distance=-1.0), r"target_distance: expected a positive"),
        (dict(target_distance=1e4), r"target_distance: the ball never reaches"),
        (dict(n_points=1), r"n_points: expected an int >= 2"),
    ],
)
def test_ball_flight_errors_name_the_argument(kwargs, match):
    args = dict(p0=P0, v0=V0)
    args.update(kwargs)
    p0, v0 = args.pop("p0"), args.pop("v0")
    with pytest.raises(ValueError, match=match):
        ball_flight(BALLS["baseball"], p0, v0, **args)


def test_ball_flight_rejects_a_batch_and_negative_drag():
    with pytest.raises(ValueError, match=r"ball: expected a single Ball"):
        ball_flight(stack_balls(BALLS), P0, V0)
    with pytest.raises(ValueError, match=r"Ball.linear_drag: expected a non-negative"):  # at construction
        _with_drag(BALLS["golf"], -0.01)
    # a Ball rebuilt by JAX (tree.map skips the constructor's checks) is still caught by ball_flight
    golf = BALLS["golf"]
    negative = jax.tree.map(lambda x: -x if x is golf.linear_drag else x, golf)
    with pytest.raises(ValueError, match=r"ball.linear_drag: expected a non-negative"):
        ball_flight(negative, P0, V0)


@pytest.mark.parametrize("name", ["golf", "basketball"])
def test_closed_form_flight_time_equals_newton(name):
    """g_x = 0 takes the closed form T = -log1p(-lam d / v0x) / lam; a g_x of 1e-30 forces the Newton path."""
    from jaxpitch.flight import _flight_time

    ball = BALLS[name]
    lam = float(ball.linear_drag / ball.mass)
    g_newton = G + np.array([1e-30, 0.0, 0.0])
    t_closed = float(_flight_time(lam, P0, V0, G, presets.PITCH_DISTANCE))
    t_newton = float(_flight_time(lam, P0, V0, g_newton, presets.PITCH_DISTANCE))
    np.testing.assert_allclose(t_closed, -np.log1p(-lam * presets.PITCH_DISTANCE / V0[0]) / lam, rtol=1e-14)
    np.testing.assert_allclose(t_closed, t_newton, rtol=1e-13)
    # the implicit gradient is the same on both paths
    grads = [jax.grad(lambda v: _flight_time(lam, P0, v, g, presets.PITCH_DISTANCE))(V0) for g in (G, g_newton)]
    np.testing.assert_allclose(grads[0], grads[1], rtol=1e-12)
    # vacuum limit: T = d / v0x exactly
    np.testing.assert_allclose(float(_flight_time(0.0, P0, V0, G, presets.PITCH_DISTANCE)), presets.PITCH_DISTANCE / V0[0],
                               rtol=1e-15)
