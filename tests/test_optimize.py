"""The nested optimisation on the real objective: convergence to verified stationary points, statuses, pieces."""


import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import bfgs, presets
from jaxpitch.balls import BALLS, stack_balls
from jaxpitch.model import default_arm
from jaxpitch.motion import Motion, default_motion
from jaxpitch.objective import TERM_NAMES, ObjectiveSettings, make_args, n_params, objective, terms
from jaxpitch.optimize import (
    AGREE_SIGMAS, RUNNING, OptimizeConfig, Status, check_stationary_jit, optimize, outer_init, outer_step,
    outer_terminate, result, state_from_arrays, state_to_arrays, status_name, verify_gradient,
)

#: One xdist worker runs this module, so its module-scoped fixtures and compiled programs are built once.
pytestmark = pytest.mark.xdist_group("optimize")

SPEED_MIN = 34.5  # [m/s] the release speed ends at or above 34.5 m/s (the 35 m/s penalty is soft)
NEAR = 1.10  # torques end within 10 % of (or under) their thresholds
FRESH_RTOL = 1e-9  # E kept by the optimiser vs E recomputed from the motion
WRONG_SCALE = 1.1  # a gradient with one term's share scaled by this must fail the check
VMAP_ATOL = 1e-4  # [rad] one optimum reached vmapped and alone (different rounding, the same tolerances)

#: Small enough for CI, large enough to converge: 6 B-splines per joint.
CONFIG = OptimizeConfig(objective=ObjectiveSettings(n_basis=6),
                        inner=bfgs.BFGSSettings(max_iter=1500, gtol=0.0, gtol_value=1e-6), max_outer=12)


@pytest.fixture(scope="module")
def setup():
    return default_arm(), default_motion()


@pytest.fixture(scope="module")
def baseball_result(setup):
    arm, m = setup
    # jit over optimize itself, the arm, the motion and the ball traced arguments (issue 13: the
    # motion as an argument used to raise TracerArrayConversionError)
    return jax.jit(optimize, static_argnames="config")(arm, m, BALLS["baseball"], config=CONFIG)


@pytest.mark.verification
def test_converges_to_a_verified_stationary_point(setup, baseball_result):
    arm, m = setup
    r = baseball_result
    assert status_name(r.status) == "converged" and bool(r.converged)
    k = int(r.outer_iterations)
    assert int(r.inner_status[k - 1]) == Status.CONVERGED  # the last inner loop reached the gradient tolerance
    assert float(r.change[k - 1]) < CONFIG.outer_tol  # and the outer loop a fixed point
    assert float(r.grad_norm) <= CONFIG.inner.gtol_value
    # the stationary point is real: finite differences of E (eq. 4 afresh, at the returned motion) agree
    # the report's compiled check (jaxpitch.report.analyse: tests/test_sweep.py's library test runs the same program)
    chk = check_stationary_jit(arm, Motion(t=m.t, q=r.q), BALLS["baseball"], r.weights, CONFIG.objective)
    assert float(chk.rel_grad) <= CONFIG.inner.gtol_value * 1.0001
    # each direction: autodiff within AGREE_SIGMAS of the difference's own error estimate, or both slopes
    # below the stationarity tolerance (a comparison at the noise floor would depend on the CPU's rounding)
    diff, est = np.abs(np.asarray(chk.slope_ad) - np.asarray(chk.slope_fd)), np.asarray(chk.fd_error_estimate)
    assert np.all((diff <= AGREE_SIGMAS * est) | np.asarray(chk.below_tolerance)), (diff, est)
    # the gradient itself, where the slopes dominate the noise: conclusive and in agreement
    away_diff = np.abs(np.asarray(chk.away_slope_ad) - np.asarray(chk.away_slope_fd))
    assert np.all(away_diff <= AGREE_SIGMAS * np.asarray(chk.away_error_estimate)), away_diff
    assert np.max(np.asarray(chk.away_error_estimate)) <= 1e-3 * np.max(np.abs(np.asarray(chk.away_slope_ad)))
    err = np.asarray(chk.one_sided_error)  # (direction, forward/backward, h/(h/10)): no kink there
    assert np.all(err[..., 1] <= 0.3 * err[..., 0] + 6 * float(chk.noise) / 1e-5), err
    assert bool(chk.one_sided_converge) and bool(chk.gradient_ok) and bool(chk.agrees)  # the library's verdict


@pytest.mark.verification
def test_a_wrong_gradient_is_caught(setup, baseball_result):
    """One term's share of the gradient scaled by WRONG_SCALE (E itself unchanged): the check must say so.

    The optimum's own check is test_converges_to_a_verified_stationary_point; here the torque and the
    torque-rate terms in turn (the scales are an argument, so one program serves both).
    """
    arm, m = setup
    r = baseball_result
    args = make_args(arm, Motion(t=m.t, q=r.q), BALLS["baseball"], CONFIG.objective, weights=r.weights)

    @jax.jit
    def check(scales):
        def wrong(y):  # the same value; the gradient of each W_k J_k scaled by scales[k]
            e, aux = objective(y, args)
            return e + jnp.sum((scales - 1.0) * (aux.weighted - jax.lax.stop_gradient(aux.weighted)))

        return verify_gradient(wrong, jnp.zeros(n_params(args)), jax.random.PRNGKey(0))

    for term in ("torque", "torque_rate"):
        scales = jnp.ones(len(TERM_NAMES)).at[TERM_NAMES.index(term)].set(WRONG_SCALE)
        bad = check(scales)
        assert not bool(bad.gradient_ok) and not bool(bad.agrees), term
    assert bool(check(jnp.ones(len(TERM_NAMES))).agrees)  # unscaled, the same construction passes


#: Verdicts of the check at the baseball optimum, computed in a process whose XLA is capped at an ISA.
_ISA_SCRIPT = """
import sys, json, numpy as np, jax
jax.config.update("jax_enable_x64", True)
from jaxpitch import bfgs
from jaxpitch.balls import BALLS
from jaxpitch.model import default_arm
from jaxpitch.motion import Motion, default_motion
from jaxpitch.objective import ObjectiveSettings
from jaxpitch.optimize import check_stationary_jit
d = np.load(sys.argv[1])
m = default_motion()
c = check_stationary_jit(default_arm(), Motion(t=m.t, q=d["q"]), BALLS["baseball"], d["weights"],
                         ObjectiveSettings(n_basis=6))
print(json.dumps({k: bool(getattr(c, k)) for k in ("agrees", "gradient_ok", "one_sided_converge")}))
"""


#: XLA instruction-set caps the verdict is recomputed under (each another rounding on a CPU that has more).
ISA_CAPS = ("SSE4_2", "AVX2")


def test_the_verdict_does_not_depend_on_the_cpu(setup, baseball_result, tmp_path):
    """The same point checked under XLA's ISA capped (other rounding): the same verdicts as in this process.

    One process per cap, run side by side (XLA reads its flags once per process).
    """
    import json
    import os
    import subprocess
    import sys

    arm, m = setup
    r = baseball_result
    np.savez(tmp_path / "opt.npz", q=np.asarray(r.q), weights=np.asarray(r.weights))
    flags = os.environ.get("XLA_FLAGS", "")
    procs = {isa: subprocess.Popen([sys.executable, "-c", _ISA_SCRIPT, str(tmp_path / "opt.npz")],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                   env={**os.environ, "XLA_FLAGS": f"{flags} --xla_cpu_max_isa={isa}".strip()})
             for isa in ISA_CAPS}
    here = check_stationary_jit(arm, Motion(t=m.t, q=r.q), BALLS["baseball"], r.weights, CONFIG.objective)
    for isa, p in procs.items():
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, (isa, err)
        there = json.loads(out.strip().splitlines()[-1])
        assert there == {k: bool(getattr(here, k)) for k in there} == {k: True for k in there}, isa


def test_objective_falls_and_constraints_are_met(baseball_result):
    r = baseball_result
    h0 = np.asarray(r.history[0])
    run = h0[np.isfinite(h0)]
    assert run[-1] < 0.5 * run[0]
    assert np.all(np.diff(run) <= 1e-9 * run[0])  # BFGS with Wolfe steps never goes up
    assert float(r.aux.release_speed) >= SPEED_MIN
    peak = np.asarray(r.aux.peak_torque)  # theta5..11
    assert peak[3] <= NEAR * presets.ELBOW_TORQUE_THRESHOLD
    assert np.all(peak[5:] <= NEAR * presets.WRIST_TORQUE_THRESHOLD)


def test_result_reports_everything(setup, baseball_result):
    arm, m = setup
    r = baseball_result
    k = int(r.outer_iterations)
    assert 1 <= k <= CONFIG.max_outer
    for per in (r.iterations, r.evaluations, r.inner_status):
        assert np.all(np.asarray(per[:k]) >= 0) and np.all(np.asarray(per[k:]) == -1)
    assert np.all(np.asarray(r.evaluations[:k]) >= np.asarray(r.iterations[:k]))
    for per in (r.grad_norms, r.change):
        assert np.all(np.isfinite(np.asarray(per[:k]))) and np.all(np.isnan(np.asarray(per[k:])))
    assert np.all(np.isfinite(np.asarray(r.weight_history[:k])))
    np.testing.assert_allclose(float(r.weights[0]), 1.0)
    np.testing.assert_allclose(float(r.value), float(np.sum(r.aux.weighted)), rtol=1e-12)
    # The reported E and the E the first inner loop started from are eq. (4)
    # evaluated afresh (the general path: derivatives of q, 12-joint trunk).
    vals = jax.jit(lambda q: terms(arm, Motion(t=m.t, q=q), BALLS["baseball"], CONFIG.objective).values)
    fresh = float(np.sum(r.weights * vals(r.q)))
    np.testing.assert_allclose(float(r.value), fresh, rtol=FRESH_RTOL)
    start = float(np.sum(r.weight_history[0] * vals(m.q)))
    np.testing.assert_allclose(float(r.history[0, 0]), start, rtol=FRESH_RTOL)


def test_warm_start_shortens_the_later_inner_loops(baseball_result):
    it = np.asarray(baseball_result.iterations)
    k = int(baseball_result.outer_iterations)
    assert k >= 3 and it[k - 1] < 0.1 * it[0]


def test_host_loop_of_the_pieces_equals_optimize(setup, baseball_result):
    """outer_init / outer_step / outer_terminate from Python (the sweep's way) = optimize's while_loop."""
    arm, m = setup
    ball = BALLS["baseball"]
    # arm, grid and ball traced arguments, as in baseball_result (closure constants round differently)
    step = jax.jit(lambda a, t, b, s: outer_step(a, t, b, s, CONFIG))
    s = outer_init(arm, m, ball, CONFIG)
    n = 0
    while not bool(outer_terminate(s, CONFIG)):
        s = step(arm, m.t, ball, s)
        n += 1
    r = result(s)
    assert n == int(baseball_result.outer_iterations) == int(r.outer_iterations)
    assert int(r.status) == int(baseball_result.status)
    np.testing.assert_array_equal(np.asarray(r.iterations), np.asarray(baseball_result.iterations))
    np.testing.assert_allclose(np.asarray(r.q), np.asarray(baseball_result.q), rtol=0, atol=1e-9)
    # a terminated state is left as it is
    again = step(arm, m.t, ball, s)
    for a, b in zip(jax.tree.leaves(again), jax.tree.leaves(s)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # and the state survives a round trip through plain arrays (the checkpoint's form)
    back = state_from_arrays(state_to_arrays(s), s)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(s)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="inv_hessian"):
        bad = state_to_arrays(s)
        bad["inv_hessian"] = bad["inv_hessian"][:3]
        state_from_arrays(bad, s)


def test_statuses_are_named():
    assert [status_name(s) for s in Status] == ["converged", "max_iterations", "stalled", "nonfinite"]
    assert status_name(RUNNING) == "running"
    # the inner BFGS codes map onto the same numbers
    assert (bfgs.CONVERGED, bfgs.MAX_ITERATIONS, bfgs.STALLED, bfgs.NONFINITE) == tuple(int(s) for s in Status)
    with pytest.raises(ValueError, match="outer_tol"):
        OptimizeConfig(outer_tol=0.0)


def test_vmapped_over_balls_each_member_stops_on_its_own(setup, baseball_result):
    """optimize vmapped over two balls, one of them with a NaN mass: statuses per member.

    The NaN ball is reported ``nonfinite`` (never converged) after one outer
    iteration and keeps the initial motion (the best finite iterate). The other starts
    from its optimum (baseball_result's motion: an outer fixed point, so its weights are
    the optimum's) and must be recognised as converged there and stay there, while its
    neighbour fails: a vmapped path to convergence from the initial motion is
    tests/test_sweep.py's batch test (starting there too would only lengthen this run:
    under vmap both members are computed until the last stops).
    """
    arm, m = setup
    # Ball(mass=nan) is refused at construction; a ball rebuilt by JAX (tree.map) is not checked
    good = stack_balls([BALLS["baseball"], BALLS["golf"]])
    balls = jax.tree.map(lambda x: x.at[1].set(jnp.nan) if x is good.mass else x, good)
    starts = jnp.stack([baseball_result.q, m.q])
    r = jax.jit(jax.vmap(lambda a, t, q, b: optimize(a, Motion(t=t, q=q), b, CONFIG), in_axes=(None, None, 0, 0)))(
        arm, m.t, starts, balls)
    assert [status_name(s) for s in r.status] == ["converged", "nonfinite"]
    assert [bool(c) for c in r.converged] == [True, False]
    assert int(r.outer_iterations[1]) == 1
    np.testing.assert_array_equal(np.asarray(r.q[1]), np.asarray(m.q))
    assert int(r.outer_iterations[0]) <= 2 and float(r.grad_norm[0]) <= CONFIG.inner.gtol_value
    # still the optimum, to the accuracy the tolerances determine it (rounding differs under vmap)
    np.testing.assert_allclose(np.asarray(r.q[0]), np.asarray(baseball_result.q), atol=VMAP_ATOL)
