"""The ball sweep: one compiled program per outer iteration for all balls, resumable.

The outer loop of Figure 3 runs here in Python, one jitted
:func:`jaxpitch.optimize.outer_step` per outer iteration over all balls at once,
so that progress can be shown and a checkpoint written after each one: an
interrupted sweep resumes from its last finished outer iteration. Inside each
step everything (inner BFGS, line search, dynamics) is one compiled program.

Inside that program the balls go through ``lax.map`` in groups of ``batch``
that are vmapped together. On 2 CPU cores ``batch=1`` (one ball after another)
and ``batch=8`` run the 8-ball sweep equally fast (7.5 s each; a vmapped
evaluation costs about as much per ball as a single one), and ``batch=1``
compiles the smaller program, so it is the default (benchmarks/README.md,
findings 6-7). On an accelerator, where a batch costs little more than one
ball, ``batch=len(balls)`` vmaps them all.
File I/O only through :mod:`jaxpitch.files`; never imported by the core.
"""

from __future__ import annotations

import hashlib
import os

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import bfgs
from jaxpitch.balls import stack_balls
from jaxpitch.files import atomic_save_npz
from jaxpitch.motion import Motion
from jaxpitch.optimize import OptimizeConfig, outer_step

CHECKPOINT = "checkpoint.npz"


def fingerprint(names, motion: Motion, config: OptimizeConfig, balls) -> str:
    """A hash of everything a checkpoint depends on (balls, motion, settings)."""
    h = hashlib.sha256()
    h.update(repr((tuple(names), config)).encode())
    h.update(np.asarray(motion.t).tobytes())
    h.update(np.asarray(motion.q).tobytes())
    for leaf in jax.tree.leaves(balls):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:16]


def run_sweep(arm, motion: Motion, balls: dict, config: OptimizeConfig = OptimizeConfig(), *,
              out_dir=None, resume: bool = False, progress=print, batch: int = 1) -> dict:
    """Optimise ``motion`` for every ball of ``balls`` together; returns numpy arrays per ball.

    Args:
      arm: the model; motion: the shared initial motion; balls: dict name -> Ball.
      config: optimisation settings (``max_outer`` outer iterations at most).
      out_dir: folder for ``checkpoint.npz`` (written atomically after every
        outer iteration), or None for no checkpoint.
      resume: continue from ``out_dir/checkpoint.npz`` if it matches these inputs.
      progress: callable taking one line of text per outer iteration, or None.
      batch: balls vmapped together (>= 1); groups run one after another
        (``lax.map``). Results do not depend on it beyond rounding.
    Returns:
      dict with ``names`` and, leading axis = ball: ``q`` (B, N, 12), ``value``,
      ``terms``, ``weighted``, ``weights``, ``release_index``, ``release_speed``,
      ``peak_torque`` (B, 7), ``status``, ``converged``, ``outer_iterations``,
      ``iterations``, ``evaluations``, ``history`` (B, max_outer, max_iter + 1),
      ``weight_history`` (B, max_outer, 5), ``change`` (B, max_outer).
    """
    if not (isinstance(batch, int) and batch >= 1):
        raise ValueError(f"batch: expected an integer >= 1 (balls vmapped together), got {batch!r}")
    names = list(balls)
    stacked = stack_balls([balls[n] for n in names])
    n_b, n_outer, n_hist = len(names), config.max_outer, config.inner.max_iter + 1
    key = fingerprint(names, motion, config, stacked)
    path = None if out_dir is None else os.path.join(os.fspath(out_dir), CHECKPOINT)
    st = None
    if resume and path is not None and os.path.exists(path):
        with np.load(path) as f:
            if str(f["fingerprint"]) == key:
                st = {k: f[k] for k in f.files}
                if progress:
                    progress(f"resuming from {path}: {int(st['k'])} outer iteration(s) done")
            elif progress:
                progress(f"checkpoint {path} is for other inputs; starting afresh")
    if st is None:
        nan = np.nan
        st = dict(
            k=np.asarray(0), q=np.repeat(np.asarray(motion.q)[None], n_b, 0), converged=np.zeros(n_b, bool),
            value=np.full(n_b, nan), terms=np.full((n_b, 5), nan), weighted=np.full((n_b, 5), nan),
            weights=np.full((n_b, 5), nan), release_index=np.zeros(n_b, int), release_speed=np.full(n_b, nan),
            peak_torque=np.full((n_b, 7), nan), status=np.full(n_b, bfgs.RUNNING), outer_iterations=np.zeros(n_b, int),
            iterations=np.zeros(n_b, int), evaluations=np.zeros(n_b, int),
            history=np.full((n_b, n_outer, n_hist), nan), weight_history=np.full((n_b, n_outer, 5), nan),
            change=np.full((n_b, n_outer), nan),
        )
    t = motion.t
    one = lambda qb: outer_step(arm, t, qb[0], qb[1], config)  # noqa: E731
    step = jax.jit(lambda qs, bs: jax.lax.map(one, (qs, bs), batch_size=batch if batch > 1 else None))
    while int(st["k"]) < n_outer and not st["converged"].all():
        k = int(st["k"])
        res = jax.device_get(step(jnp.asarray(st["q"]), stacked))
        live = ~st["converged"]  # members that converged earlier stop changing
        sel = lambda new, old: np.where(live.reshape((-1,) + (1,) * (np.ndim(old) - 1)), new, old)  # noqa: E731
        st["q"] = sel(res.q, st["q"])
        for name, val in (("value", res.value), ("terms", res.aux.terms), ("weighted", res.aux.weighted),
                          ("weights", res.weights), ("release_index", res.aux.release_index),
                          ("release_speed", res.aux.release_speed), ("peak_torque", res.aux.peak_torque),
                          ("status", res.status)):
            st[name] = sel(np.asarray(val), st[name])
        st["iterations"] = st["iterations"] + np.where(live, res.iterations, 0)
        st["evaluations"] = st["evaluations"] + np.where(live, res.evaluations, 0)
        st["outer_iterations"] = st["outer_iterations"] + live.astype(int)
        st["history"][live, k] = res.history[live]
        st["weight_history"][live, k] = res.weights[live]
        st["change"][live, k] = res.change[live]
        st["converged"] = st["converged"] | (live & (res.change < config.outer_tol))
        st["k"] = np.asarray(k + 1)
        if path is not None:
            atomic_save_npz(path, fingerprint=np.asarray(key), **st)
        if progress:
            vals = ", ".join(f"{n} {v:.4g}" for n, v in zip(names, st["value"]))
            progress(f"outer {k + 1}/{n_outer}: {int(st['converged'].sum())}/{n_b} balls converged; "
                     f"inner iterations {int(res.iterations[live].sum()) if live.any() else 0}; E: {vals}")
    out = {k: v for k, v in st.items() if k != "k"}
    out["names"] = names
    return out
