"""Implicit sensitivities of an optimum (jaxpitch.sensitivity) against central differences of re-optimised runs.

The reference is independent of the implicit function theorem: for p +- h (h = 1 % and 0.5 % of
the parameter) the inner problem is solved again, to a relative gradient of POLISH_TOL, and the
outputs there are differenced. The re-optimisation error is then negligible: the outputs move by
|dg/dy| |y - y*| with |y - y*| <= |grad E| / lambda_min ~ 1e-12 |E| / 4 rad, against steps
h |dy*/dp| ~ 1e-3 rad, i.e. a relative error ~1e-6 of the difference (the tolerance (gradient
tolerance) / (lambda_min * step) of the design). What remains is the truncation of the central
difference, O(h^2): measured 1e-5 to 0.3 of the derivative at 1 % (largest for small derivatives of
a strongly curved optimum path). Richardson extrapolation of the two steps removes it to O(h^4), and
the implicit derivative must agree with that to RICHARDSON_RTOL.
"""

import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpitch import bfgs
from jaxpitch import sensitivity as S
from jaxpitch.balls import BALLS, make_ball
from jaxpitch.model import default_arm
from jaxpitch.motion import Motion, default_motion
from jaxpitch.objective import ObjectiveSettings, make_args, motion_from_y, n_params, objective
from jaxpitch.optimize import REL_GRAD_TOL

pytestmark = pytest.mark.xdist_group("sensitivity")

#: A small problem: 4 B-splines per joint (28 parameters), the default motion and grid.
SETTINGS = ObjectiveSettings(n_basis=4)
#: BFGS to a relative gradient of 1e-8, then Newton steps (the exact Hessian) to POLISH_TOL [1/rad]:
#: BFGS alone stalls at ~1e-9 on rounding of its line search; Newton reaches ~1e-13.
BFGS_TOL = 1e-8
POLISH_TOL = 1e-11
#: Relative steps of the central differences (1 %, the brief's, and half of it for the extrapolation).
STEPS = (0.01, 0.005)
#: Implicit vs Richardson-extrapolated central differences of re-optimised runs, relative to
#: max(|implicit|, floor). The re-optimisation error is ~1e-6 of a difference (module docstring);
#: the 1 % central difference itself is off by up to 32 % (small derivatives of a strongly curved
#: optimum path: d release_margin / d forearm_mass = 0.050 vs 0.034), and that error shrinks as h^2
#: (it falls 4x from 1 % to 0.5 %), so it is truncation. Extrapolated, the largest remainder measured
#: is 6.4e-3 (O(h^4) of that curvature); 2e-2 leaves a factor 3 and still fails for any error of a
#: formula (a missing term, a wrong sign or unit changes a derivative by O(1)).
RICHARDSON_RTOL = 2e-2
#: Floor of the relative comparisons: derivatives whose elasticity |p / g| |dg/dp| is below this are
#: compared absolutely at that level (a near-zero derivative has no relative error to speak of).
ELASTICITY_FLOOR = 1e-4
#: Parameters differenced: the two the brief names, and one of the arm's segments.
CHECKED = ("ball_mass", "ball_radius", "forearm_mass")
#: ball_with / arm_with against their references [-]: the same arithmetic or make_ball's quadrature,
#: exact for a sphere (polynomial integrand), so equal to rounding.
BALL_RTOL = 1e-12


@pytest.fixture(scope="module")
def problem():
    """An optimum of eq. (4) under the paper's weights of the initial motion (held fixed), polished by Newton."""
    arm, motion, ball = default_arm(), default_motion(), BALLS["baseball"]
    args = make_args(arm, motion, ball, SETTINGS)
    w = args.weights
    n = n_params(SETTINGS, motion.t.shape[0])

    def scaled(y, a):
        e, aux = objective(y, a[0])
        return e / a[1], aux

    def solve(a):  # E at the initial motion (the scale) inside the program: evaluated eagerly it costs ~5 s
        e0 = objective(jnp.zeros(n), a)[0]
        return bfgs.minimize(scaled, jnp.zeros(n), (a, e0), bfgs.BFGSSettings(
            max_iter=2000, gtol=0.0, gtol_value=BFGS_TOL), has_aux=True)

    res = jax.jit(solve)(args)
    assert int(res.status) in (bfgs.CONVERGED, bfgs.LINESEARCH_FAILED), int(res.status)
    q = motion_from_y(res.y, args).q
    sens = jax.jit(lambda arm, q, ball, w, y, tol, cond: S.sensitivities(
        arm, Motion(t=motion.t, q=q), ball, w, SETTINGS, y, rel_grad_tol=tol, max_condition=cond))

    def run(arm_p, ball_p, y, tol=S.STATIONARY_SLACK * REL_GRAD_TOL, cond=S.MAX_CONDITION):
        return sens(arm_p, q, ball_p, w, y, tol, cond)

    def reoptimise(arm_p, ball_p, y):
        """Newton's method on the inner problem from y to POLISH_TOL (the stationary point near y)."""
        for _ in range(8):
            s = run(arm_p, ball_p, y)
            if float(s.rel_grad) <= POLISH_TOL:
                return s, y
            y = y + s.newton_step
        raise AssertionError(f"Newton did not reach {POLISH_TOL:g}: rel. gradient {float(s.rel_grad):.2g}")

    s0, y0 = reoptimise(arm, ball, jnp.zeros(n))
    return dict(arm=arm, motion=motion, ball=ball, w=w, q=q, n=n, run=run, reoptimise=reoptimise, s0=s0, y0=y0)


def _perturbed(arm, ball, p):
    return S.arm_with(arm, jnp.asarray(p[3:6]), p[6], p[7], p[8]), S.ball_with(ball, p[0], p[1], p[2])


def test_implicit_derivatives_match_central_differences_of_reoptimised_runs(problem):
    arm, ball, s0, y0 = problem["arm"], problem["ball"], problem["s0"], problem["y0"]
    assert S.status_name(s0.status) == "ok"
    lam_min, cond = float(s0.hessian_min_eig), float(s0.hessian_condition)
    assert lam_min > 0 and 1.0 < cond <= S.MAX_CONDITION
    p0 = np.asarray(s0.parameters)
    g0 = np.asarray(s0.values)
    t_start = time.perf_counter()
    checks = []
    for name in CHECKED:
        j = S.PARAMETER_NAMES.index(name)
        imp = np.asarray(s0.jacobian[:, j])
        diffs = []
        for rel in STEPS:
            h = rel * p0[j]
            vals = []
            for sign in (1.0, -1.0):
                p = p0.copy()
                p[j] += sign * h
                # start from the implicit prediction (saves Newton steps; the stationary point found does not
                # depend on the start, and POLISH_TOL certifies it)
                s, _ = problem["reoptimise"](*_perturbed(arm, ball, p), y0 + s0.dy_dp[:, j] * sign * h)
                assert S.status_name(s.status) == "ok"
                vals.append(np.asarray(s.values))
            diffs.append((vals[0] - vals[1]) / (2 * h))
        d1, d2 = diffs
        rich = (4 * d2 - d1) / 3  # Richardson: the O(h^2) terms cancel
        floor = ELASTICITY_FLOOR * np.abs(g0) / p0[j]
        scale = np.maximum(np.abs(imp), floor)
        print(f"\n{name}: implicit, central 1 %, Richardson; (1 % - implicit), (Richardson - implicit), (1 % - 0.5 %)")
        for k, out in enumerate(S.OUTPUT_NAMES):
            rel = [(d1[k] - imp[k]) / scale[k], (rich[k] - imp[k]) / scale[k], (d1[k] - d2[k]) / scale[k]]
            print(f"  {out:22s} {imp[k]: .6e} {d1[k]: .6e} {rich[k]: .6e}  " + " ".join(f"{r: .1e}" for r in rel))
        checks.append((name, imp, d1, d2, rich, scale))
    for name, imp, d1, d2, rich, scale in checks:
        # every output, the peak torques too: their argmax stayed on one sample over +-1 % here (their
        # differences shrink as h^2 like the others'); a tie would show as a failure, not pass silently
        np.testing.assert_array_less(np.abs(rich - imp), RICHARDSON_RTOL * scale, err_msg=name)
    print(f"re-optimised runs: {time.perf_counter() - t_start:.1f} s")
    # the drag coefficient enters only the flight, which eq. (4) does not hold
    assert np.all(np.asarray(s0.jacobian[:, S.PARAMETER_NAMES.index("ball_drag_coefficient")]) == 0.0)


def test_non_stationary_or_ill_conditioned_points_give_a_status_not_a_number(problem):
    arm, ball, s0, y0, run = problem["arm"], problem["ball"], problem["s0"], problem["y0"], problem["run"]
    # the optimum moved by 0.05 rad along one coefficient: the gradient is far from 0
    s = run(arm, ball, y0.at[3].add(0.05))
    assert S.status_name(s.status) == "not_stationary" and float(s.rel_grad) > 1e-4
    assert np.all(np.isnan(np.asarray(s.jacobian))) and np.all(np.isnan(np.asarray(s.dy_dp)))
    assert np.all(np.isfinite(np.asarray(s.values)))  # the outputs themselves are still reported
    # the same optimum, with a condition limit below its condition number
    s = run(arm, ball, y0, cond=0.5 * float(s0.hessian_condition))
    assert S.status_name(s.status) == "ill_conditioned" and np.all(np.isnan(np.asarray(s.jacobian)))
    # a non-finite input is NONFINITE, never a number
    s = run(arm, ball, y0.at[0].set(jnp.nan))
    assert S.status_name(s.status) == "nonfinite" and np.all(np.isnan(np.asarray(s.jacobian)))
    assert S.status_name(99) == "unknown(99)"


def test_parameter_functions_reproduce_the_models():
    """ball_with and arm_with at the model's own parameters give the model; a sphere's scaling is make_ball's."""
    arm, ball = default_arm(), BALLS["tennis"]
    p = np.asarray(S.parameters_of(arm, ball))
    a2, b2 = _perturbed(arm, ball, p)
    for f in ("dh", "coms", "masses", "inertias", "grip_point", "hand_end", "trunk_offset"):
        np.testing.assert_allclose(getattr(a2, f), getattr(arm, f), rtol=BALL_RTOL, atol=1e-15, err_msg=f)
    for f in ("mass", "radius", "inertia", "volume", "density", "linear_drag", "half_lengths"):
        np.testing.assert_allclose(getattr(b2, f), getattr(ball, f), rtol=BALL_RTOL, err_msg=f)
    # a sphere 10 % larger and 20 % heavier: the geometric scaling against make_ball's quadrature
    scaled = S.ball_with(ball, 1.2 * ball.mass, 1.1 * ball.radius, 0.3)
    ref = make_ball("ref", 1.2 * float(ball.mass), 1.1 * float(ball.radius), drag_coefficient=0.3)
    for f in ("inertia", "volume", "density", "linear_drag", "half_lengths"):
        np.testing.assert_allclose(getattr(scaled, f), getattr(ref, f), rtol=BALL_RTOL, atol=1e-18, err_msg=f)
    # a segment's mass scales its inertia; a length moves the D-H row
    a3 = S.arm_with(arm, arm.masses * jnp.asarray([1.0, 2.0, 1.0]), p[6], 1.1 * p[7], p[8])
    np.testing.assert_allclose(a3.inertias[1], 2.0 * arm.inertias[1], rtol=BALL_RTOL)
    np.testing.assert_allclose(-a3.dh[4, 2], 1.1 * p[7], rtol=BALL_RTOL)
    assert S.Sensitivities.parameter_names == S.PARAMETER_NAMES and len(S.OUTPUT_UNITS) == len(S.OUTPUT_NAMES)
