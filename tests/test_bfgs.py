"""Tests of the BFGS minimiser (jaxpitch.bfgs) against scipy.optimize.minimize(method="BFGS")."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

from jaxpitch import bfgs
from jaxpitch.bfgs import (
    CONVERGED,
    LINESEARCH_FAILED,
    MAX_ITERATIONS,
    NONFINITE,
    STATUS_NAMES,
    BFGSSettings,
    minimize,
)

#: Max-abs distance between our minimiser and scipy's.
X_TOL = 1e-5
#: Our iteration count must lie within this factor of scipy's ``nit``.
NIT_FACTOR = 3.0
#: Gradient tolerance (inf-norm) given to both solvers.
GTOL = 1e-6
#: Slack for rounding in the Wolfe inequalities, relative to max(1, |f_k|).
WOLFE_RTOL = 1e-12
#: Agreement between vmapped and separate solves (batched and unbatched XLA
#: kernels round differently; Rosenbrock's valley amplifies it along the path).
VMAP_RTOL = 1e-10
#: Absolute agreement of the value histories of vmapped and separate solves.
VMAP_HIST_ATOL = 1e-7

#: How close to the NaN boundary the non-finite problem must get.
BOUNDARY_TOL = 1e-4

SETTINGS = BFGSSettings(gtol=GTOL)


# ---------------------------------------------------------------- problems
def rosen(y, args):
    return jnp.sum(100.0 * (y[1:] - y[:-1] ** 2) ** 2 + (1.0 - y[:-1]) ** 2)


def beale(y, args):
    x1, x2 = y[0], y[1]
    return (1.5 - x1 + x1 * x2) ** 2 + (2.25 - x1 + x1 * x2**2) ** 2 + (2.625 - x1 + x1 * x2**3) ** 2


def quadratic(y, args):
    A, b = args
    return 0.5 * jnp.vdot(y, A @ y) - jnp.vdot(b, y)


def _spd(n, seed):
    rng = np.random.default_rng(seed)
    M = rng.standard_normal((n, n))
    return M @ M.T / n + 0.1 * np.eye(n), rng.standard_normal(n)


_A, _B = _spd(12, 0)
PROBLEMS = {
    "rosen2": (rosen, np.array([-1.2, 1.0]), None, np.ones(2)),
    "rosen20": (rosen, np.tile([-1.2, 1.0], 10), None, np.ones(20)),
    "beale": (beale, np.array([1.0, 1.0]), None, np.array([3.0, 0.5])),
    "quadratic": (quadratic, np.zeros(12), (jnp.asarray(_A), jnp.asarray(_B)), np.linalg.solve(_A, _B)),
}


@functools.lru_cache(maxsize=None)
def solver(name):
    """Jitted ``(y0, args) -> BFGSResult`` for a problem (compiled once per shape)."""
    fn = PROBLEMS[name][0]
    return jax.jit(lambda y, args: minimize(fn, y, args, SETTINGS))


@functools.lru_cache(maxsize=None)
def solved(name):
    """Our result and scipy's for a problem."""
    fn, y0, args, _ = PROBLEMS[name]
    res = solver(name)(jnp.asarray(y0), args)
    vg = jax.jit(jax.value_and_grad(fn))

    def fun(x):
        v, g = vg(jnp.asarray(x), args)
        return float(v), np.asarray(g)

    ref = scipy.optimize.minimize(fun, y0, jac=True, method="BFGS", options={"gtol": GTOL, "maxiter": 1000})
    return res, ref


# ---------------------------------------------------------------- vs scipy
@pytest.mark.parametrize("name", list(PROBLEMS))
def test_matches_scipy(name):
    res, ref = solved(name)
    x_star = PROBLEMS[name][3]
    assert int(res.status) == CONVERGED, STATUS_NAMES[int(res.status)]
    assert float(res.grad_norm) <= GTOL
    np.testing.assert_allclose(np.asarray(res.y), x_star, atol=X_TOL)
    np.testing.assert_allclose(np.asarray(res.y), ref.x, atol=X_TOL)
    nit = int(res.iterations)
    assert ref.nit / NIT_FACTOR <= nit <= NIT_FACTOR * ref.nit, (nit, ref.nit)
    assert int(res.evaluations) >= nit + 1
    print(f"{name}: ours nit={nit} nev={int(res.evaluations)}; scipy nit={ref.nit} nfev={ref.nfev}")


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_wolfe_at_every_accepted_step(name):
    """Sufficient decrease (N&W 3.7a) and strong curvature (3.7b) at each recorded step."""
    res, _ = solved(name)
    k = int(res.iterations)
    f = np.asarray(res.history)
    alpha = np.asarray(res.alphas)
    d0, da = np.asarray(res.slopes).T
    assert np.all(np.isfinite(f[: k + 1])) and np.all(np.isnan(f[k + 1 :]))
    assert np.all(np.isnan(alpha[k:])) and np.all(np.isnan(d0[k:]))
    assert np.all(alpha[:k] > 0)
    assert np.all(d0[:k] < 0), "every direction is a descent direction"
    slack = WOLFE_RTOL * np.maximum(1.0, np.abs(f[:k]))
    assert np.all(f[1 : k + 1] <= f[:k] + SETTINGS.c1 * alpha[:k] * d0[:k] + slack)
    assert np.all(np.abs(da[:k]) <= SETTINGS.c2 * np.abs(d0[:k]) * (1 + 1e-12))
    np.testing.assert_allclose(float(res.value), f[k])


# ---------------------------------------------------------------- vmap
def _member(tree, i):
    return jax.tree_util.tree_map(lambda a: a[i], tree)


def test_vmap_over_starts_equals_separate_solves():
    y0s = jnp.array([[-1.2, 1.0], [0.5, 0.5], [1.0, 1.0], [2.0, 2.0], [-0.5, 2.0]])
    single = functools.partial(solver("rosen2"), args=None)
    batch = jax.jit(jax.vmap(lambda y: minimize(rosen, y, None, SETTINGS)))(y0s)
    iters = set()
    for i in range(y0s.shape[0]):
        r = single(y0s[i])
        b = _member(batch, i)
        assert int(b.status) == int(r.status) == CONVERGED
        assert int(b.iterations) == int(r.iterations)
        assert int(b.evaluations) == int(r.evaluations)
        np.testing.assert_allclose(np.asarray(b.y), np.asarray(r.y), rtol=VMAP_RTOL, atol=1e-14)
        np.testing.assert_allclose(np.asarray(b.history), np.asarray(r.history), atol=VMAP_HIST_ATOL, equal_nan=True)
        iters.add(int(r.iterations))
    assert len(iters) > 2, "the members must need different numbers of iterations"
    assert 0 in iters  # (1, 1) is the minimiser: converged at init


def test_vmap_over_args_equals_separate_solves():
    A = jnp.asarray(_A)
    bs = jnp.asarray(np.random.default_rng(3).standard_normal((3, _A.shape[0])))
    y0 = jnp.zeros(_A.shape[0])
    def single(b):
        return solver("quadratic")(y0, (A, b))

    batch = jax.jit(jax.vmap(lambda b: minimize(quadratic, y0, (A, b), SETTINGS)))(bs)
    for i in range(bs.shape[0]):
        r = single(bs[i])
        b = _member(batch, i)
        assert int(b.iterations) == int(r.iterations)
        assert int(b.evaluations) == int(r.evaluations)
        np.testing.assert_allclose(np.asarray(b.y), np.asarray(r.y), rtol=VMAP_RTOL, atol=1e-14)
        np.testing.assert_allclose(np.asarray(b.y), np.linalg.solve(_A, np.asarray(bs[i])), atol=X_TOL)


def test_step_is_noop_after_termination_under_vmap():
    """Drive vmap(step) by hand: a member that terminated never changes again."""
    y0s = jnp.array([[-1.2, 1.0], [0.9, 0.8], [1.0, 1.0]])
    init = jax.jit(jax.vmap(lambda y: bfgs.init(rosen, y, None, SETTINGS)))
    step = jax.jit(jax.vmap(lambda s: bfgs.step(rosen, s, None, SETTINGS)))
    term = jax.jit(jax.vmap(lambda s: bfgs.terminate(s, SETTINGS)))
    state = init(y0s)
    frozen = {}
    for _ in range(60):
        done = np.asarray(term(state))
        for i in np.flatnonzero(done):
            frozen.setdefault(int(i), _member(state, int(i)))
        if done.all():
            break
        state = step(state)
    assert np.asarray(term(state)).all()
    assert len(frozen) == 3
    for i, snap in frozen.items():
        now = _member(state, i)
        for a, b in zip(jax.tree_util.tree_leaves(now), jax.tree_util.tree_leaves(snap)):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # one more step on an all-terminated batch changes nothing
    again = step(state)
    for a, b in zip(jax.tree_util.tree_leaves(again), jax.tree_util.tree_leaves(state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ---------------------------------------------------------------- failures
def nan_beyond_one(y, args):
    """sum((y - 2)^2) for y[0] < 1; NaN for y[0] > 1 (0 * log of a negative number)."""
    return jnp.sum((y - 2.0) ** 2) + 0.0 * jnp.log(1.0 - y[0])


def test_nonfinite_along_path_returns_best_finite_iterate():
    res = jax.jit(lambda y: minimize(nan_beyond_one, y, None, SETTINGS))(jnp.zeros(3))
    assert int(res.status) in (NONFINITE, LINESEARCH_FAILED), STATUS_NAMES[int(res.status)]
    y = np.asarray(res.y)
    assert np.all(np.isfinite(y)) and y[0] < 1.0
    assert np.isfinite(float(res.value))
    np.testing.assert_allclose(float(res.value), float(nan_beyond_one(jnp.asarray(y), None)))
    k = int(res.iterations)
    hist = np.asarray(res.history)
    assert np.all(np.isfinite(hist[: k + 1])) and np.all(np.diff(hist[: k + 1]) < 0)
    np.testing.assert_allclose(float(res.value), hist[k])
    # the path heads for (2, 2, 2) and stops at the NaN boundary y[0] -> 1
    assert k >= 1 and float(res.value) < hist[0]
    assert y[0] > 1.0 - BOUNDARY_TOL


def test_nonfinite_start():
    y0 = jnp.array([2.0, 0.0])  # log(1 - 2) = NaN
    res = jax.jit(lambda y: minimize(nan_beyond_one, y, None, SETTINGS))(y0)
    assert int(res.status) == NONFINITE
    assert int(res.iterations) == 0 and int(res.evaluations) == 1
    np.testing.assert_array_equal(np.asarray(res.y), np.asarray(y0))


#: A short run (6 iterations) that prints every 2 iterations; shared by two tests.
short_run = jax.jit(lambda y: minimize(rosen, y, None, BFGSSettings(max_iter=6), progress_every=2))


def test_max_iterations():
    res = short_run(jnp.array([-1.2, 1.0]))
    assert int(res.status) == MAX_ITERATIONS
    assert int(res.iterations) == 6
    assert res.history.shape == (7,) and np.all(np.isfinite(np.asarray(res.history)))
    assert res.alphas.shape == (6,) and np.all(np.isfinite(np.asarray(res.alphas)))


# ---------------------------------------------------------------- aux, pytree, progress
def rosen_aux(y, args):
    v = rosen(y, args)
    return v, {"copy": y, "value": v}


def test_has_aux_returns_aux_of_best_iterate():
    res = jax.jit(lambda y: minimize(rosen_aux, y, None, SETTINGS, has_aux=True))(jnp.array([-1.2, 1.0]))
    assert int(res.status) == CONVERGED
    np.testing.assert_array_equal(np.asarray(res.aux["copy"]), np.asarray(res.y))
    assert float(res.aux["value"]) == float(res.value)


def test_has_aux_nonfinite_keeps_aux_of_best_iterate():
    def fn(y, args):
        v = nan_beyond_one(y, args)
        return v, y * 1.0

    res = jax.jit(lambda y: minimize(fn, y, None, SETTINGS, has_aux=True))(jnp.zeros(2))
    assert int(res.status) in (NONFINITE, LINESEARCH_FAILED)
    np.testing.assert_array_equal(np.asarray(res.aux), np.asarray(res.y))


def test_pytree_start_and_settings_hashable():
    def fn(tree, args):
        return rosen(jnp.concatenate([tree["a"], tree["b"]]), args)

    y0 = {"a": jnp.array([-1.2]), "b": jnp.array([1.0])}
    solve = jax.jit(minimize, static_argnames=("fn", "settings", "has_aux", "progress_every"))
    res = solve(fn, y0, None, SETTINGS)
    ref, _ = solved("rosen2")
    assert set(res.y) == {"a", "b"}
    np.testing.assert_allclose(np.asarray(res.y["a"]), np.asarray(ref.y[:1]), rtol=1e-12)
    assert int(res.iterations) == int(ref.iterations)
    assert hash(SETTINGS) == hash(BFGSSettings(gtol=GTOL))
    assert jax.tree_util.tree_leaves(SETTINGS) == []


def test_progress_printing(caplog):
    """progress_every: one line per N iterations, through the jaxpitch.bfgs logger (the library never prints)."""
    import logging

    caplog.set_level(logging.INFO, logger="jaxpitch.bfgs")
    res = short_run(jnp.array([-1.2, 1.0]))
    jax.effects_barrier()
    lines = [r.getMessage() for r in caplog.records if r.name == "jaxpitch.bfgs"]
    assert int(res.iterations) == 6
    assert [int(ln.split()[2]) for ln in lines] == [0, 2, 4]


def test_unbounded_problem_reports_linesearch_failure():
    """f = -sum(y): the line search runs out of trials; finite y, LINESEARCH_FAILED."""

    def linear(y, args):
        return -jnp.sum(y)

    res = jax.jit(lambda y: minimize(linear, y, None, SETTINGS))(jnp.zeros(3))
    assert int(res.status) == LINESEARCH_FAILED, STATUS_NAMES[int(res.status)]
    assert np.all(np.isfinite(np.asarray(res.y))) and float(res.value) < 0.0
    assert int(res.evaluations) == 1 + SETTINGS.ls_max_iter


def test_ftol_stops_early_and_is_not_called_converged():
    """The relative-decrease test stops the run as STALLED: stopping to change is no stationary point."""
    full, _ = solved("rosen2")
    settings = BFGSSettings(gtol=GTOL, ftol=1e-6)
    res = jax.jit(lambda y: minimize(rosen, y, None, settings))(jnp.array([-1.2, 1.0]))
    assert int(res.status) == bfgs.STALLED and STATUS_NAMES[int(res.status)] == "stalled"
    assert float(res.grad_norm) > GTOL
    assert int(res.iterations) < int(full.iterations)
    k = int(res.iterations)
    f_k, f_prev = float(res.history[k]), float(res.history[k - 1])
    assert f_prev - f_k <= settings.ftol * max(abs(f_prev), abs(f_k), 1.0)


# ------------------------------------------------ one evaluation per loop step
def _reference(fn, y0, args, settings):
    """BFGS as init + a while loop of whole iterations (step), the textbook layout."""
    state = bfgs.init(fn, y0, args, settings)
    return jax.lax.while_loop(lambda s: ~bfgs.terminate(s, settings), lambda s: bfgs.step(fn, s, args, settings), state)


def nan_wall(y, args):
    """Rosenbrock with a NaN wall at y[0] > 0.5 (line searches meet non-finite values)."""
    return rosen(y, args) + 0.0 * jnp.log(0.5 - y[0])


@pytest.mark.parametrize("name", ["rosen2", "rosen20", "nan_wall", "unbounded", "max_iter"])
def test_minimize_takes_the_iterations_of_init_and_step(name):
    """minimize (one evaluation per loop step) = init + whole iterations, evaluation for evaluation."""
    settings = SETTINGS
    if name == "nan_wall":
        fn, y0, args = nan_wall, np.array([-1.2, 1.0]), None
    elif name == "unbounded":
        fn, y0, args = (lambda y, a: -jnp.sum(y)), np.zeros(3), None
    elif name == "max_iter":
        fn, y0, args = rosen, np.array([-1.2, 1.0]), None
        settings = BFGSSettings(gtol=GTOL, max_iter=7)
    else:
        fn, y0, args, _ = PROBLEMS[name]
    y0 = jnp.asarray(y0)
    ours = jax.jit(lambda y: minimize(fn, y, args, settings))(y0)
    ref = jax.jit(lambda y: _reference(fn, y, args, settings))(y0)
    assert int(ours.iterations) == int(ref.iterations) and int(ours.evaluations) == int(ref.evaluations)
    status_ref = int(ref.status) if int(ref.status) != bfgs.RUNNING else MAX_ITERATIONS
    assert int(ours.status) == status_ref
    # The same arithmetic compiled in another loop layout: rounding differs as
    # between batched and unbatched kernels, so the vmap tolerances apply.
    np.testing.assert_allclose(np.asarray(ours.y), np.asarray(ref.y), rtol=VMAP_RTOL, atol=VMAP_RTOL)
    np.testing.assert_allclose(np.asarray(ours.history), np.asarray(ref.history), rtol=0, atol=VMAP_HIST_ATOL)


def test_relative_gradient_tolerance():
    """gtol_value: converged when ||g||_inf <= gtol_value |f|, and only then."""
    settings = BFGSSettings(gtol=0.0, gtol_value=1e-8, max_iter=500)
    shifted = lambda y, a: rosen(y, a) + 2.0  # noqa: E731  (f* = 2, so the test is relative to 2)
    res = jax.jit(lambda y: minimize(shifted, y, None, settings))(jnp.array([-1.2, 1.0]))
    assert int(res.status) == CONVERGED
    assert float(res.grad_norm) <= 1e-8 * abs(float(res.value))
    looser = jax.jit(lambda y: minimize(shifted, y, None, BFGSSettings(gtol=0.0, gtol_value=1e-4, max_iter=500)))(
        jnp.array([-1.2, 1.0]))
    assert int(looser.iterations) < int(res.iterations)  # the tolerance is what stopped it
    assert float(looser.grad_norm) > 1e-8 * abs(float(looser.value))


def test_warm_start_from_an_inverse_hessian():
    """Starting from the inverse Hessian of a solved neighbour takes fewer iterations to the same minimum."""
    settings = BFGSSettings(gtol=1e-10, max_iter=500)
    fn, y0, args, _ = PROBLEMS["rosen20"]
    cold = jax.jit(lambda y: minimize(fn, y, args, settings))(jnp.asarray(y0))
    start = jnp.asarray(cold.y) + 1e-3  # a nearby start, as in the next outer iteration
    again = jax.jit(lambda y: minimize(fn, y, args, settings))(start)
    warm = jax.jit(lambda y, h: minimize(fn, y, args, settings, inv_hessian0=h))(start, cold.inv_hessian)
    assert int(warm.status) == CONVERGED == int(again.status)
    assert int(warm.iterations) < int(again.iterations)
    np.testing.assert_allclose(np.asarray(warm.y), np.asarray(cold.y), atol=1e-6)
    # an identity marked as no estimate is the cold start exactly
    flag = jax.jit(lambda y: minimize(fn, y, args, settings, inv_hessian0=jnp.eye(y.shape[0]),
                                      inv_hessian0_valid=False))(start)
    assert int(flag.iterations) == int(again.iterations)
    np.testing.assert_array_equal(np.asarray(flag.y), np.asarray(again.y))


def _renewed_rosen(y, args_carried):
    """c * rosen(y), where renew: c = 1 / (1 + rosen(y)) at this y, held constant for the gradient."""
    _, (c, renew) = args_carried
    r = rosen(y, None)
    return jnp.where(renew, jax.lax.stop_gradient(1.0 / (1.0 + r)), c) * r, r


#: H_0 factor returned by the renewal in the test below.
RENEW_FACTOR = 2.0


def test_renewed_arguments_after_the_first_evaluation():
    """renew: the run equals one started with the renewed arguments and H_0 scaled, and reports them.

    Without the renewal the carried c = 0 makes f = 0 and y0 stationary: the run would stop at once.
    """
    settings = BFGSSettings(gtol=1e-9, max_iter=300)
    y0 = jnp.array([-1.2, 1.0])
    h0 = 0.01 * jnp.eye(2)

    def renew(aux, _carried):
        return (1.0 / (1.0 + aux), jnp.zeros((), bool)), RENEW_FACTOR

    res = jax.jit(lambda y: minimize(_renewed_rosen, y, None, settings, has_aux=True, inv_hessian0=h0,
                                     carried=(jnp.zeros(()), jnp.ones((), bool)), renew=renew))(y0)
    c = 1.0 / (1.0 + float(rosen(y0, None)))
    ref = jax.jit(lambda y: minimize(lambda v, a: _renewed_rosen(v, (a, (c, False))), y, None, settings,
                                     has_aux=True, inv_hessian0=RENEW_FACTOR * h0))(y0)
    assert int(res.status) == CONVERGED == int(ref.status)
    assert int(res.iterations) == int(ref.iterations) > 10
    assert int(res.evaluations) == int(ref.evaluations)
    np.testing.assert_allclose(np.asarray(res.y), np.ones(2), atol=1e-6)
    np.testing.assert_allclose(np.asarray(res.y), np.asarray(ref.y), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(res.history), np.asarray(ref.history), rtol=1e-12,
                               atol=1e-12 * float(ref.history[0]))  # the last values are ~1e-14
    np.testing.assert_allclose(float(res.carried[0]), c, rtol=1e-15)
    assert not bool(res.carried[1])
    assert ref.carried is None  # nothing renewed, nothing reported


def test_the_objective_is_traced_once():
    """minimize traces fn once (its loop's shapes and its body share the trace): compile time, not a result."""
    traces = []

    def counted(y, args):
        traces.append(1)  # runs at trace time only
        return rosen(y, args)

    res = jax.jit(lambda y: minimize(counted, y, None, BFGSSettings(max_iter=5)))(jnp.array([-1.2, 1.0]))
    assert int(res.iterations) == 5
    assert len(traces) == 1
