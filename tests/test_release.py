"""The release rule: an independent re-evaluation, jit/vmap/grad behaviour."""

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch.balls import BALLS, stack_balls
from jaxpitch.kinematics import forward_kinematics
from jaxpitch.model import default_arm
from jaxpitch.motion import default_motion
from jaxpitch.release import release_index

SPEED_RTOL = 0.01  # two differentiation schemes on a 2.9 ms grid


def test_rule_matches_a_brute_force_evaluation():
    arm, m = default_arm(), default_motion()
    for name in ("baseball", "golf", "basketball"):
        ball = BALLS[name]
        pos = np.asarray(forward_kinematics(arm, m.q, ball).ball_centre)
        vel = np.gradient(pos, float(m.dt), axis=0)  # independent: FD of FK positions
        best, best_speed = None, -1.0
        for i in range(len(vel)):  # plain loop over samples, the rule as worded
            if vel[i, 2] < 0 and np.hypot(vel[i, 0], vel[i, 1]) > best_speed:
                best, best_speed = i, np.hypot(vel[i, 0], vel[i, 1])
        rel = release_index(arm, m, ball)
        assert abs(int(rel.index) - best) <= 1
        np.testing.assert_allclose(float(rel.horizontal_speed), best_speed, rtol=SPEED_RTOL)


def test_release_under_jit_vmap_and_grad():
    arm, m = default_arm(), default_motion()
    balls = stack_balls(BALLS)
    batched = jax.jit(jax.vmap(lambda b: release_index(arm, m, b)))(balls)
    for k, ball in enumerate(BALLS.values()):
        one = release_index(arm, m, ball)
        assert int(batched.index[k]) == int(one.index)
        np.testing.assert_allclose(batched.speed[k], one.speed, rtol=1e-12)
    # grad: finite, and equal to the derivative at the fixed release sample
    ball = BALLS["baseball"]
    g = jax.grad(lambda q: release_index(arm, m.__class__(m.t, q), ball).speed)(m.q)
    assert np.all(np.isfinite(np.asarray(g)))
    d = jnp.asarray(np.random.default_rng(0).normal(size=m.q.shape)) * 1e-7
    f = lambda q: float(release_index(arm, m.__class__(m.t, q), ball).speed)  # noqa: E731
    fd = (f(m.q + d) - f(m.q - d)) / 2
    np.testing.assert_allclose(float(jnp.sum(g * d)), fd, rtol=1e-4)


def test_no_downward_sample_is_reported_invalid():
    arm, m = default_arm(), default_motion()
    # Raise the whole body steadily: the ball never moves down.
    q = m.q.at[:, 2].add(jnp.asarray(np.asarray(m.t)) * 200.0)
    rel = release_index(arm, m.__class__(m.t, q), BALLS["baseball"])
    assert not bool(rel.valid)


# ------------------------------------------------------------ the release in continuous time
PEAK_ATOL = 1e-6  # [s] peak and descent times of smooth paths, O(dt^4) interpolation error
PEAK_SHIFT_ATOL = 5e-3  # d t*/d shift - 1: the interpolant's sub-sample error, periodic in the shift (seen: 1.6e-3)
SMOOTH_SPEED_RTOL = 2e-5  # speed at t*: the quasi-interpolant's O((dt / width)^4) = 1.1e-5 error on a 50 ms Gaussian


def _path(t, tp, td):
    """A ball path whose horizontal speed peaks at tp and whose vertical velocity turns down at td."""
    vx = 30.0 * jnp.exp(-(((t - tp) / 0.05) ** 2))
    vy = 0.1 * vx
    vz = -600.0 * (t - td)
    return jnp.stack([vx, vy, vz])


def test_smooth_release_finds_the_peak_and_the_descent():
    from jaxpitch.release import SMOOTH_MAX_WIDTH, smooth_release

    t = jnp.linspace(0.0, 0.86, 301)
    dt = float(t[1] - t[0])
    # the peak well inside the downward motion: t* = the peak of the horizontal speed
    r = jax.jit(smooth_release)(t, _path(t, 0.6331, 0.6300))
    assert abs(float(r.peak_time) - 0.6331) < PEAK_ATOL and abs(float(r.descent_time) - 0.6300) < PEAK_ATOL
    assert abs(float(r.time) - 0.6331) < PEAK_ATOL
    vx = 30.0 * np.exp(-(((float(r.time) - 0.6331) / 0.05) ** 2))
    vz = -600.0 * (float(r.time) - 0.63)
    # a descent more than 4 samples before the release sample is outside the bracket: no constraint
    far = jax.jit(smooth_release)(t, _path(t, 0.6331, 0.6200))
    assert float(far.descent_time) == -np.inf and abs(float(far.time) - 0.6331) < PEAK_ATOL
    np.testing.assert_allclose(float(r.speed), np.sqrt(1.01 * vx**2 + vz**2), rtol=SMOOTH_SPEED_RTOL)
    # the speed still rising when the ball starts down: t* = the start of the descent (+ the rounding)
    r = jax.jit(smooth_release)(t, _path(t, 0.6200, 0.6331))
    w = SMOOTH_MAX_WIDTH * dt
    assert 0.6331 <= float(r.time) <= 0.6331 + w * np.log(2) + PEAK_ATOL


def test_smooth_release_time_is_differentiable_across_samples():
    """t* of a path moved in time is C1 (its derivative by autodiff = finite differences), on and off samples."""
    from jaxpitch.release import smooth_release

    t = jnp.linspace(0.0, 0.86, 301)
    dt = float(t[1] - t[0])
    f = jax.jit(lambda s: smooth_release(t, _path(t, 0.62 + s, 0.61 + s)).time)
    g = jax.jit(jax.grad(lambda s: smooth_release(t, _path(t, 0.62 + s, 0.61 + s)).time))
    for s in (0.0, float(t[216]) - 0.62, 0.4 * dt):  # off a sample, exactly on one, between
        fd = (float(f(s + 1e-7)) - float(f(s - 1e-7))) / 2e-7
        # the peak moves with the path, up to the interpolant's sub-sample error (periodic in s, O(dt^4))
        np.testing.assert_allclose(float(g(s)), 1.0, atol=PEAK_SHIFT_ATOL)
        np.testing.assert_allclose(fd, float(g(s)), atol=1e-5)
