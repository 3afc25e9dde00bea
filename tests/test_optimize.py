"""The nested optimisation on the real objective (default motion, Table 2 balls)."""

import jax
import numpy as np
import pytest

from jaxpitch import bfgs, presets
from jaxpitch.balls import BALLS
from jaxpitch.model import default_arm
from jaxpitch.motion import Motion, default_motion
from jaxpitch.objective import terms
from jaxpitch.optimize import OptimizeConfig, optimize

REDUCTION = 0.4  # the first inner loop must cut E to below 40 % of its start
SPEED_MIN = 34.5  # [m/s] issue 4: release speed ends at or above 34.5 m/s
NEAR = 1.10  # torques end within 10 % of (or under) their thresholds
FRESH_RTOL = 1e-9  # E kept by the optimiser vs E recomputed from the motion

CONFIG = OptimizeConfig(inner=bfgs.BFGSSettings(max_iter=60, gtol=0.0, gtol_rel=1e-5, ftol=1e-10), max_outer=2)


@pytest.fixture(scope="module")
def baseball_result():
    arm, m = default_arm(), default_motion()
    return jax.jit(lambda b: optimize(arm, m, b, CONFIG))(BALLS["baseball"])


def test_objective_falls_and_constraints_are_met(baseball_result):
    r = baseball_result
    h0 = np.asarray(r.history[0])
    run = h0[np.isfinite(h0)]
    assert run[-1] < REDUCTION * run[0]
    assert np.all(np.diff(run) <= 1e-9 * run[0])  # BFGS with Wolfe steps never goes up
    assert float(r.aux.release_speed) >= SPEED_MIN
    peak = np.asarray(r.aux.peak_torque)  # theta5..11
    assert peak[3] <= NEAR * presets.ELBOW_TORQUE_THRESHOLD
    assert np.all(peak[5:] <= NEAR * presets.WRIST_TORQUE_THRESHOLD)


def test_result_reports_everything(baseball_result):
    r = baseball_result
    assert int(r.outer_iterations) >= 1 and int(r.iterations) > 0 and int(r.evaluations) >= int(r.iterations)
    assert int(r.status) in bfgs.STATUS_NAMES and int(r.status) != bfgs.RUNNING
    k = int(r.outer_iterations)
    assert np.all(np.isfinite(np.asarray(r.weight_history[:k])))
    assert np.all(np.isnan(np.asarray(r.weight_history[k:])))
    np.testing.assert_allclose(float(r.weights[0]), 1.0)
    np.testing.assert_allclose(float(r.value), float(np.sum(r.aux.weighted)), rtol=1e-12)
    assert np.all(np.isfinite(np.asarray(r.q)))
    # The reported E and the E each inner loop started from are eq. (4) evaluated
    # afresh (the general path: derivatives of q, 12-joint trunk) at those motions.
    arm, m = default_arm(), default_motion()
    fresh = float(np.sum(r.weights * terms(arm, BALLS["baseball"], Motion(t=m.t, q=r.q)).values))
    np.testing.assert_allclose(float(r.value), fresh, rtol=FRESH_RTOL)
    start = float(np.sum(r.weight_history[0] * terms(arm, BALLS["baseball"], m).values))
    np.testing.assert_allclose(float(r.history[0, 0]), start, rtol=FRESH_RTOL)
