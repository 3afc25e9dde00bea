"""The CasADi peer: the same objective (eq. 4) built in CasADi from the model's numbers, solved by IPOPT.

    python -m benchmarks.bench_casadi [--repeats 20] [--jit]      (the harness: python -m benchmarks --only casadi)

What is rebuilt, and from what. Nothing here calls JAX to evaluate the
objective: the CasADi expression is built from numbers read out of the model's
pytrees as numpy (the D-H table, segment masses, centres and inertias, the
ball's mass, inertia and pose A_B from ``grip_point``/``palm_normal``/``ball_axes``),
and from what :func:`jaxpitch.objective.make_args` precomputes and y never moves
(the trunk motion of frame 4, the initial arm joints with their derivatives,
the B-spline basis with its derivatives, the weights). The structure:

* one SX kernel per time sample: the Newton-Euler pass over the 7 arm joints on
  the trunk's motion (:func:`jaxpitch.dynamics.arm_newton_euler`: frames by the
  D-H rule, velocities and accelerations as cumulative sums, segment and ball
  spatial forces, their sums beyond each joint, projections on the joint axes),
  giving tau_free, tau_ball (theta5..11) and the ball centre's velocity;
* ``kernel.map(N)`` over the samples inside an MX graph that does the rest,
  vectorised: the B-spline map of y, the finite-difference torque rates (the
  scheme of :func:`jaxpitch.motion.derivatives` as a sparse matrix), the C1
  continuous release of :func:`jaxpitch.release.smooth_release` (quasi-interpolant
  controls as a sparse matrix, the soft centre, the 121-point soft argmax of the
  horizontal speed, the descent Newton solve, the smooth max), the split
  integrals at t* (:func:`jaxpitch.objective._split_integral`), the C2 hinge
  penalties and the weighted sum.

Where SX/MX differ from ours, and how it is handled:

* the spline segment ``floor(u)`` and dynamic slices (``c[j-1:j+3]``, ``d[j]``):
  an 11-control window around floor(centre) picked by a one-hot matrix
  (comparisons, zero derivative, like the stop-gradient floor), and the spline
  written as the sum of the cubic B-spline kernel over the window, which equals
  the 4-term segment formula (same value, same derivatives);
* the Newton iterations for the descent time: the same 8 iterations, unrolled
  (no while loop), under ``casadi.no_grad`` like our ``stop_gradient``, then the
  same one differentiated Newton step (the implicit derivative);
* the ``isfinite`` guards of ours are dropped (only the ``dg != 0`` guard is kept:
  every value is finite on a real motion).

Figures: the equality check (relative difference of E at random y, against
``objective(y, args)``), value + gradient time of the CasADi function
(virtual machine; with ``--jit`` also C code generated and compiled by gcc),
and IPOPT (exact Hessian and L-BFGS) on the inner problem, timed to our
converged value E* (:func:`run`, :func:`ipopt_to_target`; benchmarks/README.md section 7).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

#: Spline controls in the release's window: floor(centre) - 5 .. floor(centre) + 5 cover every segment that
#: the peak grid [c - 4, c + 3] and the Newton bracket [c - 4, c + 1] can use (release.smooth_release).
_N_WINDOW = 11


def available() -> str | None:
    """None when casadi imports, else the 'skipped: ...' reason."""
    try:
        import casadi  # noqa: F401
    except ImportError as e:
        return f"skipped: casadi not importable ({e}); pip install casadi (or the 'casadi' extra)"
    return None


def _np(x):
    return np.asarray(x, dtype=float)


def _fd_matrices(n: int, dt: float):
    """The derivative scheme of jaxpitch.motion.derivatives as two (n, n) matrices (qd = D1 q, qdd = D2 q)."""
    d1 = np.zeros((n, n))
    d2 = np.zeros((n, n))
    for i in range(1, n - 1):
        d1[i, i - 1], d1[i, i + 1] = -1.0 / (2 * dt), 1.0 / (2 * dt)
        d2[i, i - 1], d2[i, i], d2[i, i + 1] = 1 / dt**2, -2 / dt**2, 1 / dt**2
    d1[0, :3] = np.array([-3.0, 4.0, -1.0]) / (2 * dt)
    d1[-1, -3:] = np.array([1.0, -4.0, 3.0]) / (2 * dt)
    d2[0, :4] = np.array([2.0, -5.0, 4.0, -1.0]) / dt**2
    d2[-1, -4:] = np.array([-1.0, 4.0, -5.0, 2.0]) / dt**2
    return d1, d2


def _quasi_matrix(n: int):
    """Controls of jaxpitch.release._quasi_interpolant as an (n, n) matrix: c = Q v (ends extended linearly)."""
    ext = np.zeros((n + 2, n))
    ext[1:-1] = np.eye(n)
    ext[0, 0], ext[0, 1] = 2.0, -1.0
    ext[-1, -1], ext[-1, -2] = 2.0, -1.0
    return (-ext[:-2] + 8.0 * ext[1:-1] - ext[2:]) / 6.0


def model_data(args) -> dict:
    """The numbers the CasADi objective is built from, read out of ObjectiveArgs as numpy."""
    from jaxpitch import presets
    from jaxpitch.model import BODY_FRAMES, N_TRUNK
    from jaxpitch.objective import TORQUE_THRESHOLDS

    arm, ball, s = args.arm, args.ball, args.settings
    if s.parameterization != "bspline":
        raise ValueError("the CasADi peer rebuilds the B-spline parameterisation only")
    tr = args.trunk
    rot = _np(tr.rot)  # (3, 3, T): rot[:, k] is column k
    trunk = np.concatenate([rot[:, 0], rot[:, 1], rot[:, 2], _np(tr.pos), _np(tr.w), _np(tr.v), _np(tr.aw),
                            _np(tr.av)])  # (24, T)
    centre = _np(arm.grip_point) + float(ball.radius) * _np(arm.palm_normal)  # A_B of model.ball_pose
    rb = _np(arm.ball_axes)
    return dict(
        t=_np(args.t), dh=_np(arm.dh), masses=_np(arm.masses), coms=_np(arm.coms), inertias=_np(arm.inertias),
        body_rows=[f - N_TRUNK for f in BODY_FRAMES], trunk=trunk, arm0=_np(args.arm0), basis_t=_np(args.basis_t),
        n_basis=s.n_basis, onset=tuple(float(x) for x in s.penalty_onset),
        ball=np.concatenate([[float(ball.mass)], centre, (rb @ _np(ball.inertia) @ rb.T).ravel()]),
        weights=_np(args.weights), thresholds=np.asarray(TORQUE_THRESHOLDS, dtype=float),
        ranges=np.deg2rad(np.asarray(presets.JOINT_RANGES_DEG, dtype=float)),
        release_threshold=float(presets.RELEASE_SPEED_THRESHOLD),
    )


def _arm_kernel(d):
    """SX Function of one sample: (q, qd, qdd (7 each), trunk (24), ball (13)) -> (tau_free 7, tau_ball 7, v_ball 3)."""
    import casadi as ca

    q, qd, qdd = ca.SX.sym("q", 7), ca.SX.sym("qd", 7), ca.SX.sym("qdd", 7)
    tr, bp = ca.SX.sym("trunk", 24), ca.SX.sym("ball", 13)
    fx, fy, fz, fp = tr[0:3], tr[3:6], tr[6:9], tr[9:12]
    w0, v0, aw0, av0 = tr[12:15], tr[15:18], tr[18:21], tr[21:24]
    before, after = [], []
    for i in range(7):
        a, al, dd, off = (float(x) for x in d["dh"][i])
        c, s = ca.cos(q[i] + off), ca.sin(q[i] + off)
        cal, sal = np.cos(al), np.sin(al)
        before.append((fx, fy, fz, fp))
        x1 = c * fx + s * fy
        y1 = c * fy - s * fx
        fx, fy, fz, fp = x1, cal * y1 + sal * fz, cal * fz - sal * y1, fp + dd * fz + a * x1
        after.append((fx, fy, fz, fp))
    sw = [b[2] for b in before]
    sv = [ca.cross(b[3], b[2]) for b in before]
    w, v, aw, av = [], [], [], []
    cw, cv, caw, cav = w0, v0, aw0, av0
    for i in range(7):
        dw, dv = qd[i] * sw[i], qd[i] * sv[i]
        cw, cv = cw + dw, cv + dv
        caw = caw + qdd[i] * sw[i] + ca.cross(cw, dw)
        cav = cav + qdd[i] * sv[i] + ca.cross(cw, dv) + ca.cross(cv, dw)
        w.append(cw), v.append(cv), aw.append(caw), av.append(cav)

    def body(row, mass, com_local, inertia_local):
        fxr, fyr, fzr, pos = after[row]
        rot = ca.horzcat(fxr, fyr, fzr)
        com = pos + ca.mtimes(rot, com_local)

        def inertia(x):
            return ca.mtimes(rot, ca.mtimes(inertia_local, ca.mtimes(rot.T, x)))

        u_a, u_v = av[row] - ca.cross(com, aw[row]), v[row] - ca.cross(com, w[row])
        n_a, f_a = inertia(aw[row]) + mass * ca.cross(com, u_a), mass * u_a
        n_v, f_v = inertia(w[row]) + mass * ca.cross(com, u_v), mass * u_v
        return (n_a + ca.cross(w[row], n_v) + ca.cross(v[row], f_v), f_a + ca.cross(w[row], f_v), com)

    segs = [body(r, float(d["masses"][k]), ca.DM(d["coms"][k]), ca.DM(d["inertias"][k]))
            for k, r in enumerate(d["body_rows"])]
    nb, fb, cb = body(6, bp[0], bp[1:4], ca.reshape(bp[4:13], 3, 3).T)
    frames = [r + 5 for r in d["body_rows"]]
    tau_free, tau_ball = [], []
    for i in range(7):
        carried = [k for k, f in enumerate(frames) if 5 + i <= f]
        n_sum = sum((segs[k][0] for k in carried[1:]), segs[carried[0]][0])
        f_sum = sum((segs[k][1] for k in carried[1:]), segs[carried[0]][1])
        tau_free.append(ca.dot(sw[i], n_sum) + ca.dot(sv[i], f_sum))
        tau_ball.append(ca.dot(sw[i], nb) + ca.dot(sv[i], fb))
    v_ball = v[6] + ca.cross(w[6], cb)
    return ca.Function("arm_pass", [q, qd, qdd, tr, bp], [ca.vertcat(*tau_free), ca.vertcat(*tau_ball), v_ball])


def _hinge2(x, s):
    import casadi as ca

    xp = ca.if_else(x > 0, x, 0)
    if s == 0.0:
        return xp**2
    return ca.if_else(xp < s, xp**3 / (3 * s), xp**2 - s * xp + s**2 / 3)


def _softplus(x):
    import casadi as ca

    return ca.fmax(x, 0) + ca.log1p(ca.exp(-ca.fabs(x)))


def _softmax(z):
    import casadi as ca

    e = ca.exp(z - ca.no_grad(ca.mmax(z)))
    return e / ca.sum1(e)


def _release_function(n: int, dt: float, t0: float):
    """MX Function vel (3, N) -> (t* [s], speed at t* [m/s]): jaxpitch.release.smooth_release rebuilt.

    A Function of its own so that ``no_grad`` (a non-inlined call that re-evaluates its
    argument's graph) re-evaluates the release's few operations only, not the arm pass.
    """
    import casadi as ca
    from jaxpitch import release as rl

    vel = ca.MX.sym("vel", 3, n)
    vx, vy, vz = vel[0, :], vel[1, :], vel[2, :]
    horiz = ca.sqrt(vx**2 + vy**2 + 1e-30)
    cw = rl.CENTRE_WIDTH
    logits = horiz / cw - _softplus(vz / cw)  # log_sigmoid(-vz / w) = -softplus(vz / w)
    centre = ca.dot(_softmax(logits.T), ca.DM(np.arange(n, dtype=float)))
    centre = ca.fmin(ca.fmax(centre, 5.0), n - 5.0)
    ctrl = ca.mtimes(vel, ca.sparsify(ca.DM(_quasi_matrix(n).T)))  # (3, N): control j on sample j
    base = ca.floor(ca.no_grad(centre)) - 5.0
    kk = ca.DM(np.repeat(np.arange(n, dtype=float)[:, None], _N_WINDOW, axis=1))
    mm = ca.DM(np.repeat(np.arange(_N_WINDOW, dtype=float)[None, :], n, axis=0))
    onehot = kk == base + mm  # (N, 11); comparisons carry no derivative
    win = ca.mtimes(ctrl, onehot)  # (3, 11)

    def spline(u):  # value and first derivative (per step) at a column of points u (G, 1) -> (G, 3) each
        g = u.shape[0]
        uc = ca.fmin(ca.fmax(u, 1.0), n - 3.0) - base
        x = ca.repmat(uc, 1, _N_WINDOW) - ca.DM(np.repeat(np.arange(_N_WINDOW, dtype=float)[None, :], g, axis=0))
        a = ca.fabs(x)
        b = ca.if_else(a < 1, (4 - 6 * a**2 + 3 * a**3) / 6, ca.if_else(a < 2, (2 - a) ** 3 / 6, 0))
        db = ca.if_else(a < 1, (-12 * x + 9 * x * a) / 6, ca.if_else(a < 2, -3 * ca.sign(x) * (2 - a) ** 2 / 6, 0))
        return ca.mtimes(b, win.T), ca.mtimes(db, win.T)

    grid = centre + ca.DM(np.linspace(-4.0, 3.0, rl._PEAK_GRID))
    vg, _ = spline(grid)
    hg = ca.sqrt(vg[:, 0] ** 2 + vg[:, 1] ** 2 + 1e-30)
    up = ca.dot(_softmax(hg / rl.PEAK_TIE_WIDTH), grid)

    def vzf(u):
        v_, dv_ = spline(u)
        return v_[0, 2], dv_[0, 2]

    u, lo, hi = ca.no_grad(centre), centre - 4.0, centre + 1.0
    for _ in range(rl._NEWTON_STEPS):  # unrolled: the fixed count of ours
        g, dg = vzf(u)
        ok = dg != 0
        step = ca.fmin(ca.fmax(ca.if_else(ok, g / ca.if_else(ok, dg, 1.0), 0.0), -1.0), 1.0)
        u = ca.fmin(ca.fmax(u - step, lo), hi)
    ud0 = ca.no_grad(u)
    g0, dg0 = vzf(ud0)
    found = ca.fabs(g0) <= 1e-9 * (1.0 + ca.fabs(vzf(centre)[0]))
    ok = ca.logic_and(found, dg0 != 0)
    ud = ud0 - ca.if_else(ok, g0 / ca.if_else(ok, dg0, 1.0), 0.0)
    width = rl.SMOOTH_MAX_WIDTH
    xs = (up - ud) / width
    smooth = ud + width * ca.if_else(found, _softplus(ca.if_else(found, xs, 0.0)), 0.0)
    us = ca.if_else(found, smooth, up)
    v_star, _ = spline(us)
    speed = ca.sqrt(ca.sumsqr(v_star) + 1e-30)
    t_rel = t0 + us * dt

    return ca.Function("smooth_release", [vel], [t_rel, speed])


def build(d: dict):
    """CasADi objective E(y, p) (MX), p = (ball mass, ball centre (3), ball inertia (9), weights (5)).

    Returns (Function E(y, p) -> (E, terms (5), t* [s], release speed [m/s]), n_y); p: :func:`p_of`.
    """
    import casadi as ca
    t = d["t"]
    n = t.shape[0]
    dt = float(t[1] - t[0])
    k_b = d["n_basis"]
    y, p = ca.MX.sym("y", 7 * k_b), ca.MX.sym("p", 18)
    coef = ca.reshape(y, 7, k_b)  # coef[j, k] = y[7 k + j] (our reshape (K, 7), transposed)
    bt = d["basis_t"]  # (K, 3 N)
    arm0 = d["arm0"]  # (7, 3, N)
    qs = [ca.DM(arm0[:, k, :]) + ca.mtimes(coef, ca.DM(bt[:, k * n:(k + 1) * n])) for k in range(3)]  # (7, N) each
    kern = _arm_kernel(d)
    mapped = kern.map(n, "serial")
    tau_free, tau_ball, vel = mapped(qs[0], qs[1], qs[2], ca.DM(d["trunk"]), ca.repmat(p[0:13], 1, n))
    d1, _ = _fd_matrices(n, dt)
    d1t = ca.sparsify(ca.DM(d1.T))
    r_free = ca.mtimes(tau_free, d1t)
    r_held = r_free + ca.mtimes(tau_ball, d1t)
    held = tau_free + tau_ball

    t_rel, speed = _release_function(n, dt, float(t[0]))(vel)

    # ---- the terms (jaxpitch.objective.terms_of_arm) ----
    def trapz(f):  # f: (1, N)
        return dt * (ca.sum2(f) - 0.5 * (f[0, 0] + f[0, n - 1]))

    karr = ca.DM(np.arange(n, dtype=float)).T  # (1, N)
    kseg = ca.DM(np.arange(n - 1, dtype=float)).T

    def split(h, f):
        dd = h - f
        x = ca.fmin(ca.fmax((t_rel - float(t[0])) / dt, 0.0), n - 1.0)
        j = ca.fmin(ca.fmax(ca.floor(x), 0.0), n - 2.0)  # floor: zero derivative
        uu = x - j
        full = ca.sum2((kseg < j) * 0.5 * (dd[0, 0:n - 1] + dd[0, 1:n]))
        dj = ca.sum2(dd * (karr == j))
        dj1 = ca.sum2(dd * (karr == j + 1))
        return trapz(f) + dt * (full + dj * uu + 0.5 * (dj1 - dj) * uu**2)

    on_speed, on_deg, on_tau = d["onset"]
    on_deg = float(np.deg2rad(on_deg))
    thr = d["thresholds"]
    lim = [i for i in range(7) if np.isfinite(thr[i])]

    def over(tau):
        return sum(_hinge2(tau[i, :] - thr[i], on_tau) + _hinge2(-tau[i, :] - thr[i], on_tau) for i in lim)

    j0 = split(ca.sum1(held**2), ca.sum1(tau_free**2))
    j1 = split(ca.sum1(r_held**2), ca.sum1(r_free**2))
    j2 = _hinge2(d["release_threshold"] - speed, on_speed)
    lo_r, hi_r = d["ranges"].T
    th = qs[0]
    j3 = trapz(sum(_hinge2(th[i, :] - hi_r[i], on_deg) + _hinge2(lo_r[i] - th[i, :], on_deg) for i in range(7)))
    j4 = split(over(held), over(tau_free))
    terms = ca.vertcat(j0, j1, j2, j3, j4)
    e = ca.dot(p[13:18], terms)
    fn = ca.Function("E", [y, p], [e, terms, t_rel, speed], ["y", "p"], ["E", "terms", "t_rel", "speed"])
    return fn, 7 * k_b


def p_of(d: dict, weights=None) -> np.ndarray:
    """The parameter vector of :func:`build` for one ball's data (and optionally other weights)."""
    w = d["weights"] if weights is None else np.asarray(weights, dtype=float)
    return np.concatenate([d["ball"], w])


def same_fixed_data(d: dict, other: dict) -> bool:
    """Whether two balls' data share everything build() bakes in (all but the ball and the weights)."""
    keys = ("t", "dh", "masses", "coms", "inertias", "trunk", "arm0", "basis_t")
    return all(np.array_equal(d[k], other[k]) for k in keys) and d["onset"] == other["onset"]


# --------------------------------------------------------------------------
# Figures
# --------------------------------------------------------------------------
def _stats(times):
    times = list(times)
    return {"median_s": statistics.median(times), "min_s": min(times), "max_s": max(times), "repeats": len(times)}


def equality(fn, d, args, n_points: int = 4, scale: float = 0.01, seed: int = 0, vg_jax=None, p=None) -> dict:
    """Max relative difference of E (and of the gradient, relative to its max) at random y: CasADi vs ours."""
    import casadi as ca
    import jax
    import jax.numpy as jnp

    from jaxpitch.objective import n_params, objective

    vg = vg_jax if vg_jax is not None else jax.jit(jax.value_and_grad(lambda yy, a: objective(yy, a)[0]))
    yy = ca.MX.sym("y", fn.size1_in(0))
    pp = ca.MX.sym("p", fn.size1_in(1))
    e_sym = fn(yy, pp)[0]
    g_fn = ca.Function("g", [yy, pp], [ca.gradient(e_sym, yy)])
    rng = np.random.default_rng(seed)
    p = p_of(d) if p is None else p
    e_err = g_err = 0.0
    for k in range(n_points):
        y = rng.normal(size=n_params(args)) * (scale if k else 0.0)
        e_c = float(fn(y, p)[0])
        g_c = np.asarray(g_fn(y, p)).ravel()
        e_j, g_j = vg(jnp.asarray(y), args)
        e_j, g_j = float(e_j), np.asarray(g_j)
        e_err = max(e_err, abs(e_c - e_j) / abs(e_j))
        g_err = max(g_err, float(np.max(np.abs(g_c - g_j)) / np.max(np.abs(g_j))))
    return {"max_rel_err_E": e_err, "max_rel_err_grad": g_err, "points": n_points, "scale": scale}


def _jit_options(name: str) -> dict:
    """CasADi's C code generation + gcc -O1 (its compile), the compiler's files in a fresh temp folder.

    nlpsol writes its generated C file into the working directory whatever the options say
    (CasADi 3.8), so constructions with these options run inside :func:`_in_folder` of the same folder.
    """
    import tempfile

    d = tempfile.mkdtemp(prefix="jaxpitch-casadi-")
    return {"jit": True, "compiler": "shell", "jit_name": f"jit_{name}", "jit_temp_suffix": True,
            "jit_options": {"flags": ["-O1"], "verbose": False, "directory": d + os.sep}}


class _in_folder:
    """Run a block with the working directory set to the jit options' temp folder (if any), then back."""

    def __init__(self, opts: dict):
        self.folder = opts.get("jit_options", {}).get("directory")

    def __enter__(self):
        self.old = os.getcwd()
        if self.folder:
            os.chdir(self.folder)

    def __exit__(self, *exc):
        os.chdir(self.old)


def value_and_grad_function(fn, jit: bool = False):
    """CasADi Function (y, p) -> (E, dE/dy); ``jit``: C code generated and compiled (gcc -O1)."""
    import casadi as ca

    yy = ca.MX.sym("y", fn.size1_in(0))
    pp = ca.MX.sym("p", fn.size1_in(1))
    e = fn(yy, pp)[0]
    opts = _jit_options("vg") if jit else {}
    with _in_folder(opts):
        return ca.Function("vg", [yy, pp], [e, ca.gradient(e, yy)], opts)


def time_value_and_grad(vg, y, p, repeats: int = 20, warmup: int = 2) -> dict:
    t0 = time.perf_counter()
    vg(y, p)
    first = time.perf_counter() - t0
    for _ in range(warmup):
        vg(y, p)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        vg(y, p)
        times.append(time.perf_counter() - t0)
    return {**_stats(times), "first_call_s": first}


class _Recorder:
    """IPOPT iteration callback: (wall time, objective) per iteration; stops once the target is reached."""

    def __init__(self, nx, target):
        import casadi as ca

        recorder = self

        class CB(ca.Callback):
            def __init__(self):
                ca.Callback.__init__(self)
                self.construct("rec", {})

            def get_n_in(self):
                return ca.nlpsol_n_out()

            def get_n_out(self):
                return 1

            def get_name_in(self, i):
                return ca.nlpsol_out(i)

            def get_name_out(self, i):
                return "ret"

            def get_sparsity_in(self, i):
                name = ca.nlpsol_out(i)
                if name == "f":
                    return ca.Sparsity.scalar()
                if name in ("x", "lam_x"):
                    return ca.Sparsity.dense(nx)
                if name == "p" or name == "lam_p":
                    return ca.Sparsity.dense(recorder.np_)
                return ca.Sparsity(0, 0)

            def eval(self, arg):
                f = float(arg[ca.nlpsol_out().index("f")])
                recorder.trace.append((time.perf_counter() - recorder.t0, f))
                return [1 if (recorder.stop and f <= recorder.target) else 0]

        self.target, self.trace, self.t0, self.stop, self.np_ = target, [], time.perf_counter(), True, None
        self._cls = CB

    def make(self, np_):
        self.np_ = np_
        self.cb = self._cls()
        return self.cb


def ipopt_to_target(fn, p, e0: float, target_scaled: float, exact: bool, max_iter: int = 3000,
                    stop_at_target: bool = True, jit: bool = False, reuse=None, max_wall_s: float = 1e20) -> dict:
    """IPOPT from y = 0 on E / E0: construction time (its compile), time per iteration, time to reach the target."""
    import casadi as ca

    if reuse is not None:  # the same NLP for another ball (p differs): no new construction
        solver, rec = reuse
        rec.target, rec.trace, rec.stop = target_scaled, [], stop_at_target
        return _solve(solver, rec, fn, p, e0, target_scaled, 0.0)
    rec = _Recorder(fn.size1_in(0), target_scaled)
    rec.stop = stop_at_target
    yy = ca.MX.sym("y", fn.size1_in(0))
    pp = ca.MX.sym("p", fn.size1_in(1) + 1)
    e = fn(yy, pp[:-1])[0] * pp[-1]
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": max_iter, "ipopt.tol": 1e-12,
            "ipopt.sb": "yes", "ipopt.max_wall_time": float(max_wall_s),
            "iteration_callback": rec.make(fn.size1_in(1) + 1)}
    if not exact:
        opts["ipopt.hessian_approximation"] = "limited-memory"
    if jit:
        opts.update(_jit_options("nlp"))
    t0 = time.perf_counter()
    with _in_folder(opts):
        solver = ca.nlpsol("ipopt", "ipopt", {"x": yy, "p": pp, "f": e}, opts)
    return _solve(solver, rec, fn, p, e0, target_scaled, time.perf_counter() - t0)


def _solve(solver, rec, fn, p, e0, target_scaled, build_s):
    rec.t0 = time.perf_counter()
    sol = solver(x0=np.zeros(fn.size1_in(0)), p=np.concatenate([p, [1.0 / e0]]))
    solve_s = time.perf_counter() - rec.t0
    st = solver.stats()
    hit = next((tt for tt, f in rec.trace if f <= target_scaled), None)
    return {"construct_s": build_s, "solve_s": solve_s, "iterations": int(st.get("iter_count", len(rec.trace))),
            "status": str(st.get("return_status")), "final_scaled": float(sol["f"]),
            "reached": hit is not None, "time_to_target_s": None if hit is None else build_s + hit,
            "solve_to_target_s": hit, "_solver": (solver, rec)}


#: The CasADi objective must equal ours to this (relative, E) at random y.
EQUAL_RTOL = 1e-9
#: "Reaching our E*": an iterate with E <= E* (1 + REACH_RTOL).
REACH_RTOL = 1e-6


def _ipopt_figure(runs, construct_s, our_scaled, our_s, label, codegen):
    """Figure of IPOPT runs over balls (one construction): time to every ball's target, construction included."""
    reached = all(r["reached"] for r in runs)
    solve = sum(r["solve_to_target_s"] if r["reached"] else r["solve_s"] for r in runs)
    total = construct_s + solve
    fig = {**_stats([total]), "compile_s": construct_s, "reached": reached, "balls": len(runs),
           "measures": ("time to reach our E* (1 + 1e-6), construction included" if reached else
                        "not every ball reached our E*: time to IPOPT's own stop, construction included"),
           "iterations": [r["iterations"] for r in runs], "status": "/".join(sorted({r["status"] for r in runs})),
           "reached_per_ball": [r["reached"] for r in runs], "statuses": [r["status"] for r in runs],
           "solve_s_per_ball": [r["solve_to_target_s"] if r["reached"] else r["solve_s"] for r in runs],
           "final_value": [r["final_scaled"] for r in runs], "our_value": list(our_scaled),
           "our_time_incl_compile_s": our_s, "ratio_vs_ours": total / our_s if our_s else None,
           "hessian": label, "codegen": codegen,
           "stopped_by_wall_limit": any("Wall" in r["status"] or "CPU" in r["status"] for r in runs)}
    return fig


def run(args_list, names, ours: dict, vg_jax=None, *, repeats: int = 20, max_iter: int = 3000, jit: bool = True,
        batch: bool = True, max_wall_s: float = 1e20, batch_wall_s: float = 1e20, log=print) -> tuple[dict, dict]:
    """The casadi section: ({figure: stats or skipped}, derived).

    max_wall_s: IPOPT's wall-time limit for the 1-ball runs, batch_wall_s: per ball of the batch runs.
    ours: {"e0": [E(0) per ball], "scaled": [our converged E*/E(0) per ball],
    "time_1": our 1-ball time to E* with compile, "time_batch": the same for all balls};
    vg_jax: a jitted (y, args) -> (E, grad) of ours for the equality check (None: one is compiled).
    """
    reason = available()
    keys = ["casadi_value_and_grad_1_ball", "casadi_value_and_grad_1_ball_codegen", "ipopt_exact_1_ball",
            "ipopt_lbfgs_1_ball", f"ipopt_exact_{len(names)}_balls", f"ipopt_lbfgs_{len(names)}_balls"]
    if reason:
        return {k: {"skipped": reason} for k in keys}, {}
    data = [model_data(a) for a in args_list]
    if not all(same_fixed_data(data[0], dd) for dd in data[1:]):
        raise ValueError("the balls' ObjectiveArgs differ in more than the ball and the weights")
    t0 = time.perf_counter()
    fn, n_y = build(data[0])
    build_s = time.perf_counter() - t0
    eq = equality(fn, data[0], args_list[0], vg_jax=vg_jax)
    figs = {}
    y0, p0 = np.zeros(n_y), p_of(data[0])
    t0 = time.perf_counter()
    vg = value_and_grad_function(fn)
    st = time_value_and_grad(vg, y0, p0, repeats)
    figs["casadi_value_and_grad_1_ball"] = {**st, "compile_s": build_s + time.perf_counter() - t0 - st["median_s"]
                                            * st["repeats"], **eq, "agrees": bool(eq["max_rel_err_E"] <= EQUAL_RTOL),
                                            "steps": int(data[0]["t"].shape[0]), "n_params": n_y,
                                            "note": "CasADi virtual machine (no C code); compile = SX/MX construction"}
    if jit:
        t0 = time.perf_counter()
        vgj = value_and_grad_function(fn, jit=True)
        cg = time.perf_counter() - t0
        figs["casadi_value_and_grad_1_ball_codegen"] = {**time_value_and_grad(vgj, y0, p0, repeats),
                                                        "compile_s": build_s + cg,
                                                        "note": "C code generated by CasADi, gcc -O1"}
    else:
        figs["casadi_value_and_grad_1_ball_codegen"] = {"skipped": "skipped: no C code generation in this configuration"}
    e0 = ours["e0"]
    targets = [v * (1 + REACH_RTOL) for v in ours["scaled"]]
    ps = [p_of(dd) for dd in data]
    for exact, lab in ((True, "exact"), (False, "lbfgs")):
        log(f"[casadi] IPOPT {lab}, 1 ball ...")
        t0 = time.perf_counter()
        cg = jit and not exact  # the exact Hessian's C code is ~130 MB (gcc: minutes, GBs): virtual machine
        r1 = ipopt_to_target(fn, ps[0], e0[0], targets[0], exact=exact, max_iter=max_iter, jit=cg,
                             max_wall_s=max_wall_s)
        figs[f"ipopt_{lab}_1_ball"] = _ipopt_figure([r1], build_s + r1["construct_s"], ours["scaled"][:1],
                                                  ours["time_1"], lab, cg)
        if not batch:
            figs[f"ipopt_{lab}_{len(names)}_balls"] = {"skipped": "skipped: one ball only in this configuration"}
            continue
        if exact and not r1["reached"]:  # ~1-3 s per exact-Hessian iteration here: the batch is out of reach
            figs[f"ipopt_{lab}_{len(names)}_balls"] = {
                "skipped": f"skipped: IPOPT ({lab}) did not reach E* for the first ball within its limits "
                           f"({r1['iterations']} iterations, {r1['solve_s']:.0f} s, {r1['status']})"}
            continue
        log(f"[casadi] IPOPT {lab}, {len(names)} balls ...")
        runs, construct = [], None
        for k in range(len(names)):
            r = ipopt_to_target(fn, ps[k], e0[k], targets[k], exact=exact, max_iter=max_iter, jit=cg,
                                reuse=runs[0]["_solver"] if runs else None, max_wall_s=batch_wall_s)
            construct = r["construct_s"] if construct is None else construct
            runs.append(r)
        figs[f"ipopt_{lab}_{len(names)}_balls"] = _ipopt_figure(runs, build_s + construct, ours["scaled"],
                                                              ours["time_batch"], lab, cg)
    for f in figs.values():
        f.pop("_solver", None)
    derived = {k: f["ratio_vs_ours"] for k, f in figs.items() if f.get("ratio_vs_ours") is not None}
    derived["equality_max_rel_err_E"] = eq["max_rel_err_E"]
    return figs, derived


def main(argv=None):
    import jax

    jax.config.update("jax_enable_x64", True)  # entry point: float64
    from benchmarks import bench_scaling as bs

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--jit", action="store_true")
    a = ap.parse_args(argv)
    args = bs.setup_args(("baseball",), bs.motion_with_steps(None))[0]
    d = model_data(args)
    t0 = time.perf_counter()
    fn, n_y = build(d)
    print(f"build {time.perf_counter() - t0:.2f} s")
    print("equality", equality(fn, d, args))
    vg = value_and_grad_function(fn, jit=a.jit)
    print("value+grad", time_value_and_grad(vg, np.zeros(n_y), p_of(d), a.repeats))


if __name__ == "__main__":
    main()
