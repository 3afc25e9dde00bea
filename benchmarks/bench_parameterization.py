"""Evidence for the default parameterisation: per-sample vs cubic B-splines (one inner loop).

    python -m benchmarks.bench_parameterization [--max-iter 150]

Same initial motion, ball (baseball) and weights (set at the initial motion), so
the final E values are comparable. Reports final E, iterations, evaluations,
run time, and the roughness of the arm torques (RMS of d2 tau / dt2 over the
window) and release speed of the result.
"""

from __future__ import annotations

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)  # entry point: float64

import jax.numpy as jnp  # noqa: E402

from jaxpitch import bfgs  # noqa: E402
from jaxpitch.balls import BALLS  # noqa: E402
from jaxpitch.model import default_arm  # noqa: E402
from jaxpitch.motion import default_motion, derivatives  # noqa: E402
from jaxpitch.objective import ObjectiveSettings, make_args, motion_from_y, n_params, objective, terms  # noqa: E402


def _scaled(y, a):
    args, e0 = a
    e, aux = objective(y, args)
    return e / e0, aux


def run(max_iter: int = 150, variants=(("bspline", 15), ("bspline", 30), ("bspline", 60), ("samples", 0))) -> list:
    arm, m, ball = default_arm(), default_motion(), BALLS["baseball"]
    weights = make_args(arm, m, ball).weights  # the same weights for every variant
    settings = bfgs.BFGSSettings(max_iter=max_iter, gtol=0.0, gtol_rel=1e-5, ftol=1e-10)
    out = []
    for param, k in variants:
        s = ObjectiveSettings(parameterization=param, n_basis=max(k, 1))
        args = make_args(arm, m, ball, s, weights=weights)
        y0 = jnp.zeros(n_params(args))
        e0 = objective(y0, args)[0]
        f = jax.jit(lambda a, y0=y0: bfgs.minimize(_scaled, y0, a, settings, has_aux=True))
        jax.block_until_ready(f((args, e0)))
        t0 = time.perf_counter()
        r = jax.block_until_ready(f((args, e0)))
        dt = time.perf_counter() - t0
        mo = motion_from_y(r.y, args)
        tr = terms(arm, mo, ball)
        d2 = derivatives(derivatives(tr.tau[:, 5:], m.dt)[0], m.dt)[0]
        out.append(dict(parameterization=param, n_basis=k if param == "bspline" else None, n_params=int(y0.size),
                        E=float(r.value * e0), E0=float(e0), iterations=int(r.iterations),
                        evaluations=int(r.evaluations), run_s=dt, status=bfgs.STATUS_NAMES[int(r.status)],
                        torque_roughness=float(jnp.sqrt(jnp.mean(d2**2))), release_speed=float(tr.release_speed)))
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--max-iter", type=int, default=150)
    a = p.parse_args(argv)
    rows = run(a.max_iter)
    print("| parameterisation | parameters | final E (E0) | iterations | evaluations | run [s] | status | RMS d2tau/dt2 [N m/s^2] | release [m/s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        name = f"B-spline K={r['n_basis']}" if r["n_basis"] else "per sample"
        print(f"| {name} | {r['n_params']} | {r['E']:.4g} ({r['E0']:.4g}) | {r['iterations']} | {r['evaluations']} | "
              f"{r['run_s']:.2f} | {r['status']} | {r['torque_roughness']:.4g} | {r['release_speed']:.2f} |")
    return rows


if __name__ == "__main__":
    main()
