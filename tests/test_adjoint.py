"""The hand-written reverse sweep of the arm pass (dynamics._arm_adjoint, a jax.custom_vjp)
against JAX's reverse mode of the same forward pass and against central finite differences."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from compiled import objective_value_and_grad

from jaxpitch import dynamics
from jaxpitch.balls import BALLS, stack_balls
from jaxpitch.model import default_arm
from jaxpitch.motion import default_motion
from jaxpitch.objective import make_args, n_params, objective

#: adjoint vs autodiff VJP, max |difference| / max |autodiff| per input (issue 17: 1e-9)
VJP_RTOL = 1e-9
#: adjoint VJP vs Richardson-extrapolated central differences along random directions, relative
FD_RTOL = 1e-9
#: jvp of the VJP (a Hessian-vector product) vs central differences of the VJP, relative to its max
HVP_FD_RTOL = 1e-7
#: gradient w.r.t. the ball's mass and a trunk-motion scale (the autodiff fallback) vs central differences
FALLBACK_FD_RTOL = 1e-8
#: the objective's value and gradient through the adjoint vs through autodiff, relative
OBJECTIVE_RTOL = 1e-9

pytestmark = pytest.mark.xdist_group("adjoint")

N_T = 9  # samples: a short random trajectory is enough for the algebra
OUTPUTS = ("tau_free", "tau_ball", "ball_position", "ball_velocity")


def _states(seed):
    rng = np.random.default_rng(seed)
    return tuple(jnp.asarray(rng.normal(size=(12, N_T)) * s) for s in (1.5, 6.0, 60.0))


def _arm(gradient):
    def f(trunk, qa, qda, qdda, ball):
        return dynamics.arm_newton_euler(default_arm(), trunk, qa, qda, qdda, ball, gradient=gradient)
    return f


def _vjp(gradient):
    def f(trunk, qa, qda, qdda, ball, ct):
        _, pull = jax.vjp(lambda a, b, c: _arm(gradient)(trunk, a, b, c, ball), qa, qda, qdda)
        return pull(ct)
    return jax.jit(f)


_VJP = {g: _vjp(g) for g in ("adjoint", "autodiff")}
_TRUNK = jax.jit(lambda q, qd, qdd: dynamics.trunk_motion(default_arm(), q, qd, qdd))


def _cotangent(out, rng, which):
    """Random cotangents of one output (the others zero), or of every output (which = 'all')."""
    return dynamics.ArmForces(*(jnp.asarray(rng.normal(size=x.shape)) if which in ("all", name) else jnp.zeros_like(x)
                                for name, x in zip(OUTPUTS, out)))


@pytest.mark.parametrize("ball_name", [None, "baseball", "basketball"])
@pytest.mark.parametrize("seed", [0, 1])
def test_adjoint_equals_autodiff_for_every_output(ball_name, seed):
    ball = None if ball_name is None else BALLS[ball_name]
    q, qd, qdd = _states(seed)
    trunk = _TRUNK(q, qd, qdd)
    out = dynamics.arm_newton_euler(default_arm(), trunk, q[5:], qd[5:], qdd[5:], ball)
    rng = np.random.default_rng(100 + seed)
    for which in OUTPUTS + ("all",):
        ct = _cotangent(out, rng, which)
        got = _VJP["adjoint"](trunk, q[5:], qd[5:], qdd[5:], ball, ct)
        ref = _VJP["autodiff"](trunk, q[5:], qd[5:], qdd[5:], ball, ct)
        for g, r in zip(got, ref):
            scale = float(jnp.max(jnp.abs(r)))
            assert float(jnp.max(jnp.abs(g - r))) <= VJP_RTOL * scale + 1e-300, (which, scale)


@pytest.mark.parametrize("ball_name", [None, "softball"])
def test_adjoint_against_central_differences(ball_name):
    """<ct, J d> by Richardson-extrapolated central differences equals <adjoint(ct), d>."""
    ball = None if ball_name is None else BALLS[ball_name]
    q, qd, qdd = _states(3)
    trunk = _TRUNK(q, qd, qdd)
    x0 = jnp.stack([q[5:], qd[5:], qdd[5:]])
    fwd = jax.jit(lambda x: dynamics.arm_newton_euler(default_arm(), trunk, x[0], x[1], x[2], ball))
    rng = np.random.default_rng(4)
    ct = _cotangent(fwd(x0), rng, "all")
    grad = jnp.stack(_VJP["adjoint"](trunk, x0[0], x0[1], x0[2], ball, ct))
    pair = lambda x: sum(float(jnp.vdot(c, o)) for c, o in zip(ct, fwd(x)))  # noqa: E731
    for _ in range(3):
        d = jnp.asarray(rng.normal(size=x0.shape)) * jnp.asarray([1.0, 4.0, 40.0])[:, None, None]
        cd = lambda h: (pair(x0 + h * d) - pair(x0 - h * d)) / (2 * h)  # noqa: E731
        fd = (4 * cd(5e-4) - cd(1e-3)) / 3  # error O(h^4); rounding ~1e-16 |pair| / h
        assert abs(float(jnp.vdot(grad, d)) - fd) <= FD_RTOL * abs(fd)


def _richardson(f, h):
    """Central difference of a scalar or array function at 0 with Richardson extrapolation (error O(h^4))."""
    cd = lambda k: (f(k) - f(-k)) / (2 * k)  # noqa: E731
    return (4 * cd(h / 2) - cd(h)) / 3


def test_forward_over_reverse_and_context_fallback():
    """Hessian-vector products (jvp of the VJP, as in jax.hessian) work through the custom VJP; with the
    ball's mass or the trunk motion differentiated too, the pass falls back to JAX's reverse mode."""
    ball = BALLS["baseball"]
    q, qd, qdd = _states(5)
    trunk = _TRUNK(q, qd, qdd)
    x = jnp.stack([q[5:], qd[5:], qdd[5:]])
    rng = np.random.default_rng(8)
    ct = _cotangent(dynamics.arm_newton_euler(default_arm(), trunk, x[0], x[1], x[2], ball), rng, "all")
    d = jnp.asarray(rng.normal(size=x.shape)) * jnp.asarray([1.0, 4.0, 40.0])[:, None, None]
    vjp = lambda z: jnp.stack(_VJP["adjoint"](trunk, z[0], z[1], z[2], ball, ct))  # noqa: E731
    hvp = jax.jit(lambda z: jax.jvp(vjp, (z,), (d,))[1])(x)
    fd = _richardson(lambda h: vjp(x + h * d), 1e-3)
    assert float(jnp.max(jnp.abs(hvp - fd))) <= HVP_FD_RTOL * float(jnp.max(jnp.abs(hvp)))

    def loss(p):  # p = (ball mass [kg], trunk acceleration scale): the context, perturbed
        o = _arm("adjoint")(trunk._replace(aw=trunk.aw * p[1]), x[0], x[1], x[2], dataclasses.replace(ball, mass=p[0]))
        return sum(jnp.vdot(c, v) for c, v in zip(ct, o))

    p0 = jnp.asarray([ball.mass, 1.0])
    grad = jax.jit(jax.grad(loss))(p0)
    value = jax.jit(loss)
    for k in range(2):
        e = jnp.zeros(2).at[k].set(1.0)
        fd_k = _richardson(lambda h: float(value(p0 + h * e)), 1e-3)
        assert abs(float(grad[k]) - fd_k) <= FALLBACK_FD_RTOL * abs(fd_k)
    with pytest.raises(TypeError, match="forward-mode"):
        jax.jvp(lambda z: _arm("adjoint")(trunk, z[0], z[1], z[2], ball).tau_free, (x,), (x,))
    with pytest.raises(ValueError, match="gradient"):
        dynamics.arm_newton_euler(default_arm(), trunk, x[0], x[1], x[2], ball, gradient="fd")


def test_vmap_over_balls():
    """The VJP vmapped over the 8 stacked balls equals the unbatched autodiff VJP of each ball."""
    q, qd, qdd = _states(0)
    trunk = _TRUNK(q, qd, qdd)
    x = (q[5:], qd[5:], qdd[5:])
    rng = np.random.default_rng(9)
    ct = _cotangent(dynamics.arm_newton_euler(default_arm(), trunk, *x, BALLS["baseball"]), rng, "all")
    batched = jax.jit(jax.vmap(lambda b: _VJP["adjoint"](trunk, *x, b, ct)))(stack_balls(list(BALLS.values())))
    for k, ball in enumerate(BALLS.values()):
        for got, ref in zip(batched, _VJP["autodiff"](trunk, *x, ball, ct)):
            assert float(jnp.max(jnp.abs(got[k] - ref))) <= VJP_RTOL * float(jnp.max(jnp.abs(ref)))


def test_objective_value_and_gradient_unchanged():
    """The objective through the adjoint equals the objective through autodiff, at several y."""
    arm, motion = default_arm(), default_motion()
    args = make_args(arm, motion, BALLS["baseball"])

    def vg(gradient):
        def e(y, a):
            old = dynamics.ARM_PASS_GRADIENT
            dynamics.ARM_PASS_GRADIENT = gradient  # read at trace time
            try:
                return objective(y, a)[0]
            finally:
                dynamics.ARM_PASS_GRADIENT = old
        return jax.jit(jax.value_and_grad(e))

    # the adjoint is the default arm pass: tests/compiled.py's program (tests/test_objective.py's too)
    assert dynamics.ARM_PASS_GRADIENT == "adjoint"
    fns = {"autodiff": vg("autodiff"), "adjoint": objective_value_and_grad}
    rng = np.random.default_rng(7)
    for s in (0.0, 0.01, 0.05):
        y = jnp.asarray(rng.normal(size=n_params(args))) * s
        (v0, g0), (v1, g1) = fns["autodiff"](y, args), fns["adjoint"](y, args)
        assert abs(float(v1 - v0)) <= OBJECTIVE_RTOL * abs(float(v0))
        assert float(jnp.max(jnp.abs(g1 - g0))) <= OBJECTIVE_RTOL * float(jnp.max(jnp.abs(g0)))
