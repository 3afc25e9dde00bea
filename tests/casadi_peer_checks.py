"""(Run by tests/test_casadi_peer.py in a process of its own.) The CasADi peer of the benchmarks (benchmarks/bench_casadi.py) computes our objective.

The CasADi expression is built from the model's numbers (D-H table, inertias,
ball pose, precomputed trunk motion and B-spline basis), not from JAX; it must
give E (eq. 4) equal to ``jaxpitch.objective.objective`` at random y, for two
balls, and the same gradient. The test can fail: one weight or one D-H length
changed by a small amount must break the equality. Skips when casadi (the
optional extra ``casadi``) is absent. A small grid (41 steps, 6 B-splines per
joint) keeps it to one compilation of ours and a few seconds.
"""

from __future__ import annotations

import importlib.util
import pathlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

casadi = pytest.importorskip("casadi", reason="casadi not installed (optional extra 'casadi': pip install casadi)")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.motion import default_motion, resample  # noqa: E402
from jaxpitch.objective import ObjectiveSettings, make_args, n_params, objective  # noqa: E402

#: E from CasADi vs ours, relative (the harness's figure at 301 steps: ~1e-14).
E_RTOL = 1e-9
#: Gradient, max |difference| relative to max |gradient| (rounding through the soft argmax of the release).
GRAD_RTOL = 1e-8
#: A perturbation that must show: 1e-6 relative on W0 (the torque term, always a large share of E),
#: 1e-4 m on one D-H length.
PERTURB_W = 1e-6
PERTURB_DH = 1e-4


def _load_peer():
    spec = importlib.util.spec_from_file_location("bench_casadi", ROOT / "benchmarks" / "bench_casadi.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def setup():
    peer = _load_peer()
    m = default_motion()
    t = np.asarray(m.t)
    motion = resample(m, np.linspace(t[0], t[-1], 41))
    settings = ObjectiveSettings(n_basis=6)
    arm = default_arm()
    args = [make_args(arm, motion, BALLS[n], settings) for n in ("baseball", "basketball")]
    data = [peer.model_data(a) for a in args]
    fn, n_y = peer.build(data[0])
    vg = jax.jit(jax.value_and_grad(objective, has_aux=True))  # one compilation: E, aux and the gradient
    return peer, args, data, fn, n_y, vg


def _casadi_grad(fn):
    y = casadi.MX.sym("y", fn.size1_in(0))
    p = casadi.MX.sym("p", fn.size1_in(1))
    return casadi.Function("g", [y, p], [casadi.gradient(fn(y, p)[0], y)])


def test_equal_to_ours_at_random_y(setup):
    peer, args, data, fn, n_y, vg = setup
    assert n_y == n_params(args[0])
    assert peer.same_fixed_data(data[0], data[1])  # one CasADi function serves both balls
    grad = _casadi_grad(fn)
    rng = np.random.default_rng(7)
    for k, (a, d) in enumerate(zip(args, data)):
        p = peer.p_of(d)
        for j, scale in enumerate((0.0, 0.01, 0.03, 0.1)):
            y = rng.normal(size=n_y) * scale
            (e_ours, _), g_ours = vg(jnp.asarray(y), a)
            e_ours, g_ours = float(e_ours), np.asarray(g_ours)
            e_ca = float(fn(y, p)[0])
            assert abs(e_ca - e_ours) <= E_RTOL * abs(e_ours), (k, j, e_ca, float(e_ours))
            g_ca = np.asarray(grad(y, p)).ravel()
            assert np.max(np.abs(g_ca - g_ours)) <= GRAD_RTOL * np.max(np.abs(g_ours)), (k, j)


def test_a_changed_weight_or_length_breaks_equality(setup):
    peer, args, data, fn, n_y, vg = setup
    y = np.random.default_rng(3).normal(size=n_y) * 0.01
    e_ours = float(vg(jnp.asarray(y), args[0])[0][0])
    w = data[0]["weights"].copy()
    w[0] *= 1 + PERTURB_W
    e_w = float(fn(y, peer.p_of(data[0], weights=w))[0])
    assert abs(e_w - e_ours) > E_RTOL * abs(e_ours), (e_w, e_ours)
    d = dict(data[0], dh=data[0]["dh"].copy())
    d["dh"][2, 2] += PERTURB_DH  # d of joint 7: the upper arm's length
    fn_dh, _ = peer.build(d)
    e_dh = float(fn_dh(y, peer.p_of(d))[0])
    assert abs(e_dh - e_ours) > E_RTOL * abs(e_ours), (e_dh, e_ours)


def test_release_time_and_speed_match(setup):
    """t* and the release speed, the quantities of the soft release rebuilt in CasADi, match ours."""
    peer, args, data, fn, n_y, vg = setup
    y = np.random.default_rng(5).normal(size=n_y) * 0.02
    (_, aux), _ = vg(jnp.asarray(y), args[0])
    out = fn(y, peer.p_of(data[0]))
    assert float(out[2]) == pytest.approx(float(aux.release_time), rel=1e-12, abs=1e-12)
    assert float(out[3]) == pytest.approx(float(aux.release_speed), rel=1e-10)
    np.testing.assert_allclose(np.asarray(out[1]).ravel(), np.asarray(aux.terms), rtol=1e-9, atol=1e-12)
