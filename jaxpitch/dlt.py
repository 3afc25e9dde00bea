"""Direct Linear Transformation (DLT): camera calibration and 3-D reconstruction.

The 11-parameter DLT of Abdel-Aziz and Karara maps a world point
``(X, Y, Z)`` [m] to image coordinates ``(u, v)`` (pixels or any image unit)::

    u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)
    v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)

i.e. a pinhole projection matrix ``P = [[L1 L2 L3 L4], [L5 L6 L7 L8],
[L9 L10 L11 1]]`` normalised so that ``P[2, 3] = 1`` (which requires the world
origin not to lie on the camera's principal plane, the usual DLT assumption).

Functions
---------
- :func:`calibrate`: the 11 parameters of one camera from >= 6 non-coplanar
  control points (linear least squares, 2N x 11 system) [AK].
- :func:`project`: world points -> image points with given parameters [AK].
- :func:`reconstruct`: 3-D points from two or more calibrated views (linear
  least squares, 2V x 3 system per point, vmapped over the points) [AK], [H].
- :func:`camera_from_dlt`: the projection centre (camera position) [AK].
- :func:`projection_matrix` / :func:`params_from_projection_matrix`: convert
  between the 11 parameters and a 3 x 4 projection matrix.

From files: ``python -m experiments.reconstruct`` (:mod:`jaxpitch.jobs.reconstruct`) calibrates
each camera from a control-point CSV, reconstructs digitised joint centres and writes the
joint-centre CSV that :func:`jaxpitch.capture.load_motion` imports.

All functions take numpy or jax arrays and return jax arrays; they are written
with ``jax.numpy`` and can be wrapped in ``jax.jit`` / ``jax.vmap``. Input
checks that only need shapes (static under tracing) always run and raise
``ValueError``; checks that need values (finiteness, rank deficiency, number of
views) run only on concrete (non-traced) inputs. Under ``jit`` a degenerate
calibration returns NaN parameters instead of raising.

Sources
-------
- [AK] Abdel-Aziz Y.I., Karara H.M. (1971) Direct linear transformation from
  comparator coordinates into object space coordinates in close-range
  photogrammetry. Proc. ASP/UI Symposium on Close-Range Photogrammetry,
  pp. 1-18. The DLT equations, the calibration system and the object-space
  reconstruction system.
- [H] Hatze H. (1988) High-precision three-dimensional photogrammetric
  calibration and object space reconstruction using a modified DLT-approach.
  J. Biomech. 21(7):533-538. The reconstruction system in the form used here
  (eqs. for the object-space coordinates from n >= 2 cameras).
- [Ha] Hartley R.I. (1997) In defense of the eight-point algorithm. IEEE TPAMI
  19(6):580-593. Data normalisation for conditioning (here only the variant
  that leaves the least-squares solution of [AK] unchanged, see
  :func:`calibrate`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

#: Minimum number of control points for calibration (11 unknowns, 2 equations
#: per point -> 6 points) [AK].
MIN_CALIBRATION_POINTS = 6
#: Minimum number of views for reconstruction (3 unknowns, 2 equations per
#: view) [AK].
MIN_VIEWS = 2
#: Relative singular-value threshold (smallest / largest singular value of the
#: normalised 2N x 11 calibration matrix) below which the control points are
#: declared degenerate (coplanar, collinear, repeated ...). Coplanar points give
#: an exact three-dimensional null space, i.e. a ratio at round-off level
#: (~1e-16); a usable calibration frame gives ~1e-3 .. 1e-1. Without
#: jax_enable_x64 (float32) the threshold used is raised to 1000 * eps (~1e-4).
RANK_RTOL = 1e-9


def _rank_rtol(dtype) -> float:
    return max(RANK_RTOL, 1e3 * float(jnp.finfo(dtype).eps))

__all__ = [
    "DLTResult",
    "Reconstruction",
    "calibrate",
    "project",
    "reconstruct",
    "camera_from_dlt",
    "projection_matrix",
    "params_from_projection_matrix",
    "MIN_CALIBRATION_POINTS",
    "MIN_VIEWS",
    "RANK_RTOL",
]


class DLTResult(NamedTuple):
    """Result of :func:`calibrate`.

    Attributes:
        params: (11,) DLT parameters L1..L11 [AK].
        rms_residual: () root-mean-square reprojection error of the control
            points, ``sqrt(mean_i |project(params, X_i) - x_i|^2)`` (Euclidean
            distance per point) [image units].
        residuals: (N, 2) reprojection residuals ``project(params, X) - x``
            [image units].
    """

    params: jax.Array
    rms_residual: jax.Array
    residuals: jax.Array


class Reconstruction(NamedTuple):
    """Result of :func:`reconstruct`.

    Attributes:
        points: (M, 3) reconstructed world points [m]; NaN where a point is
            seen by fewer than 2 views.
        residual: (M,) per point RMS over the views that see it of the
            Euclidean reprojection error [image units]; NaN where fewer than 2
            views.
        n_views: (M,) number of views that see each point (int).
    """

    points: jax.Array
    residual: jax.Array
    n_views: jax.Array


# --------------------------------------------------------------------------
# Input handling (Python level; never inside the jitted cores)
# --------------------------------------------------------------------------
def _float_dtype():
    """float64 when jax_enable_x64 is on, else float32."""
    return jnp.result_type(float)


def _is_traced(*xs) -> bool:
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _as_array(x, name: str) -> jax.Array:
    try:
        return jnp.asarray(x, dtype=_float_dtype())
    except (TypeError, ValueError) as err:
        raise ValueError(f"{name}: expected a numeric array, got {type(x).__name__} ({err})") from None


def _check_finite(x: jax.Array, name: str, where=None) -> None:
    """Raise ValueError if (the selected entries of) a concrete array are not finite."""
    if _is_traced(x, where):
        return
    a = np.asarray(x)
    bad = ~np.isfinite(a)
    if where is not None:
        bad &= np.asarray(where)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name}: expected finite values, got {int(bad.sum())} non-finite entries (first at index {idx})"
        )


def _check_params(params, name: str = "params") -> jax.Array:
    p = _as_array(params, name)
    if p.shape != (11,):
        raise ValueError(f"{name}: expected shape (11,) (DLT parameters L1..L11), got {p.shape}")
    _check_finite(p, name)
    return p


def _check_points(x, name: str, dim: int, min_n: int = 1) -> jax.Array:
    a = _as_array(x, name)
    if a.ndim != 2 or a.shape[1] != dim or a.shape[0] < min_n:
        raise ValueError(f"{name}: expected shape (N, {dim}) with N >= {min_n}, got {a.shape}")
    _check_finite(a, name)
    return a


# --------------------------------------------------------------------------
# Parameter <-> projection matrix
# --------------------------------------------------------------------------
def _pmatrix(params: jax.Array) -> jax.Array:
    return jnp.append(params, jnp.ones((), params.dtype)).reshape(3, 4)


def projection_matrix(params) -> jax.Array:
    """The 3 x 4 projection matrix of a set of DLT parameters.

    Args:
        params: (11,) DLT parameters L1..L11 [AK].

    Returns:
        (3, 4) matrix ``[[L1 L2 L3 L4], [L5 L6 L7 L8], [L9 L10 L11 1]]`` that
        maps homogeneous world points [m] to homogeneous image points [AK].
    """
    return _pmatrix(_check_params(params))


def params_from_projection_matrix(P) -> jax.Array:
    """The 11 DLT parameters of a 3 x 4 projection matrix (e.g. ``K [R | t]``).

    Args:
        P: (3, 4) projection matrix (world [m] -> image units), defined up to
            scale; ``P[2, 3]`` must be non-zero (world origin not on the
            principal plane).

    Returns:
        (11,) parameters ``(P / P[2, 3]).ravel()[:11]`` [AK].
    """
    P = _as_array(P, "P")
    if P.shape != (3, 4):
        raise ValueError(f"P: expected shape (3, 4) (projection matrix), got {P.shape}")
    _check_finite(P, "P")
    if not _is_traced(P) and float(P[2, 3]) == 0.0:
        raise ValueError("P: expected P[2, 3] != 0 (world origin on the principal plane cannot be normalised)")
    return (P / P[2, 3]).reshape(-1)[:11]


# --------------------------------------------------------------------------
# Projection
# --------------------------------------------------------------------------
@jax.jit
def _project_core(params: jax.Array, world: jax.Array) -> jax.Array:
    P = _pmatrix(params)
    h = world @ P[:, :3].T + P[:, 3]
    return h[:, :2] / h[:, 2:3]


def project(params, world_points) -> jax.Array:
    """Project world points into the image with the DLT equations.

    ``u = (L1 X + L2 Y + L3 Z + L4) / (L9 X + L10 Y + L11 Z + 1)``,
    ``v = (L5 X + L6 Y + L7 Z + L8) / (L9 X + L10 Y + L11 Z + 1)`` [AK].

    Args:
        params: (11,) DLT parameters L1..L11.
        world_points: (N, 3) world coordinates [m].

    Returns:
        (N, 2) image coordinates [image units of the calibration].
    """
    p = _check_params(params)
    x = _check_points(world_points, "world_points", 3)
    return _project_core(p, x)


# --------------------------------------------------------------------------
# Calibration
# --------------------------------------------------------------------------
def _safe_inv(d: jax.Array) -> jax.Array:
    return jnp.where(d > 0, 1.0 / jnp.where(d > 0, d, 1.0), 1.0)


@jax.jit
def _calibrate_core(world: jax.Array, image: jax.Array):
    n = world.shape[0]
    # Conditioning [Ha], restricted to transformations that leave the [AK]
    # solution unchanged: isotropic scaling of the world about its origin (a
    # linear re-parametrisation of L; the normalising denominator at the world
    # origin stays 1) and a similarity of the image (translation + isotropic
    # scale), which multiplies every algebraic residual by the same constant.
    sw = math.sqrt(3.0) * _safe_inv(jnp.mean(jnp.linalg.norm(world, axis=1)))
    c = jnp.mean(image, axis=0)
    si = math.sqrt(2.0) * _safe_inv(jnp.mean(jnp.linalg.norm(image - c, axis=1)))
    xw = world * sw
    ui = (image - c) * si
    u, v = ui[:, 0:1], ui[:, 1:2]
    one = jnp.ones((n, 1), world.dtype)
    zero = jnp.zeros((n, 4), world.dtype)
    # [AK]: per point two rows of the 2N x 11 system A L = b
    #   [X Y Z 1 0 0 0 0 -uX -uY -uZ] L = u
    #   [0 0 0 0 X Y Z 1 -vX -vY -vZ] L = v
    rows_u = jnp.concatenate([xw, one, zero, -u * xw], axis=1)
    rows_v = jnp.concatenate([zero, xw, one, -v * xw], axis=1)
    A = jnp.stack([rows_u, rows_v], axis=1).reshape(2 * n, 11)
    b = ui.reshape(2 * n)
    U, S, Vt = jnp.linalg.svd(A, full_matrices=False)
    ratio = S[-1] / S[0]
    Ln = Vt.T @ ((U.T @ b) / S)
    # Undo the normalisation, P = T_img^-1 P_n T_world with T_world =
    # diag(sw, sw, sw, 1), T_img^-1 = [[1/si, 0, c_u], [0, 1/si, c_v], [0, 0, 1]];
    # P[2, 3] stays 1.
    Pn = _pmatrix(Ln)
    P = jnp.stack([Pn[0] / si + c[0] * Pn[2], Pn[1] / si + c[1] * Pn[2], Pn[2]])
    P = P * jnp.append(jnp.full((3,), sw), 1.0)
    L = (P / P[2, 3]).reshape(-1)[:11]
    L = jnp.where(ratio >= _rank_rtol(world.dtype), L, jnp.nan)
    residuals = _project_core(L, world) - image
    rms = jnp.sqrt(jnp.mean(jnp.sum(residuals**2, axis=1)))
    return DLTResult(L, rms, residuals), ratio


def calibrate(world_points, image_points) -> DLTResult:
    """Calibrate one camera: the 11 DLT parameters from control points.

    Solves the 2N x 11 linear least-squares system of Abdel-Aziz & Karara
    (1971) [AK], two rows per control point::

        [X Y Z 1 0 0 0 0 -uX -uY -uZ] L = u
        [0 0 0 0 X Y Z 1 -vX -vY -vZ] L = v

    by SVD. Before solving, world coordinates are scaled isotropically about
    the world origin and image coordinates by a similarity (centroid to 0, mean
    distance sqrt(2)) for conditioning [Ha]; both are exact
    re-parametrisations, so the result is the least-squares solution of [AK]
    itself.

    Args:
        world_points: (N, 3) control-point coordinates [m], N >= 6, not
            coplanar.
        image_points: (N, 2) their measured image coordinates [pixels or any
            image unit].

    Returns:
        :class:`DLTResult` (params (11,), rms_residual () [image units],
        residuals (N, 2) [image units]).

    Raises:
        ValueError: wrong shapes, N < 6, non-finite values, or degenerate
            (coplanar / collinear / repeated) control points, i.e. a
            normalised system with smallest / largest singular value below
            :data:`RANK_RTOL`. Under ``jit``/``vmap`` only the shape checks
            run; a degenerate calibration then returns NaN parameters.
    """
    world = _check_points(world_points, "world_points", 3, MIN_CALIBRATION_POINTS)
    image = _check_points(image_points, "image_points", 2, MIN_CALIBRATION_POINTS)
    if image.shape[0] != world.shape[0]:
        raise ValueError(
            f"image_points: expected shape ({world.shape[0]}, 2) to match world_points {world.shape}, got {image.shape}"
        )
    result, ratio = _calibrate_core(world, image)
    tol = _rank_rtol(world.dtype)
    if not _is_traced(ratio) and not float(ratio) >= tol:
        raise ValueError(
            "world_points: the control points are degenerate (coplanar, collinear or repeated): the "
            f"calibration system is rank deficient (singular-value ratio {float(ratio):.3g} < {tol:g}); "
            "the 11-parameter DLT needs >= 6 non-coplanar points"
        )
    return result


# --------------------------------------------------------------------------
# Camera position
# --------------------------------------------------------------------------
@jax.jit
def _camera_core(params: jax.Array) -> jax.Array:
    P = _pmatrix(params)
    return -jnp.linalg.solve(P[:, :3], P[:, 3])


def camera_from_dlt(params) -> jax.Array:
    """The camera position (projection centre) of a set of DLT parameters.

    Solves ``[[L1 L2 L3], [L5 L6 L7], [L9 L10 L11]] x0 = -[L4, L8, 1]`` [AK]:
    the projection centre is the null vector of P, the point where both DLT
    numerators and the denominator vanish.

    Args:
        params: (11,) DLT parameters L1..L11.

    Returns:
        (3,) camera centre in world coordinates [m].
    """
    return _camera_core(_check_params(params))


# --------------------------------------------------------------------------
# Reconstruction
# --------------------------------------------------------------------------
def _reconstruct_one(P: jax.Array, uv: jax.Array, w: jax.Array):
    """One point from V views: P (V, 3, 4), uv (V, 2), w (V,) in {0, 1}."""
    u, v = uv[:, 0:1], uv[:, 1:2]
    # [AK], [H]: per view j two rows of the 2V x 3 system
    #   (L1 - u L9) X + (L2 - u L10) Y + (L3 - u L11) Z = u - L4
    #   (L5 - v L9) X + (L6 - v L10) Y + (L7 - v L11) Z = v - L8
    A_u = P[:, 0, :3] - u * P[:, 2, :3]
    A_v = P[:, 1, :3] - v * P[:, 2, :3]
    b_u = uv[:, 0] * P[:, 2, 3] - P[:, 0, 3]
    b_v = uv[:, 1] * P[:, 2, 3] - P[:, 1, 3]
    A = jnp.concatenate([A_u * w[:, None], A_v * w[:, None]], axis=0)
    b = jnp.concatenate([b_u * w, b_v * w], axis=0)
    x = jnp.linalg.lstsq(A, b)[0]
    n = jnp.sum(w > 0)
    h = jnp.einsum("vij,j->vi", P[:, :, :3], x) + P[:, :, 3]
    err2 = jnp.sum((h[:, :2] / h[:, 2:3] - uv) ** 2, axis=1)
    res = jnp.sqrt(jnp.sum(w * err2) / jnp.maximum(n, 1))
    ok = n >= MIN_VIEWS
    return jnp.where(ok, x, jnp.nan), jnp.where(ok, res, jnp.nan), n


@jax.jit
def _reconstruct_core(params: jax.Array, uv: jax.Array, w: jax.Array):
    P = jax.vmap(_pmatrix)(params)
    uv = jnp.where(w[..., None] > 0, uv, 0.0)  # occluded entries may be NaN
    pts, res, n = jax.vmap(_reconstruct_one, in_axes=(None, 1, 1))(P, uv, w)
    return Reconstruction(pts, res, n)


def reconstruct(params_list, image_points_list, mask=None) -> Reconstruction:
    """Reconstruct 3-D points from their images in two or more calibrated views.

    Per point, solves the 2V x 3 linear least-squares system [AK], [H]::

        (L1 - u L9) X + (L2 - u L10) Y + (L3 - u L11) Z = u - L4
        (L5 - v L9) X + (L6 - v L10) Y + (L7 - v L11) Z = v - L8

    (two rows per view that sees the point; rows of unseen views get weight 0),
    vmapped over the points.

    Args:
        params_list: (V, 11) DLT parameters of the V >= 2 views (or a sequence
            of V (11,) arrays).
        image_points_list: (V, M, 2) image coordinates of the M points in each
            view [image units of each view's calibration] (or a sequence of V
            (M, 2) arrays). Entries masked out may be NaN.
        mask: optional (V, M) visibility, True / 1 where view v sees point m
            (weight 1), False / 0 where not (weight 0). Default: all visible.

    Returns:
        :class:`Reconstruction` (points (M, 3) [m], residual (M,) [image
        units], n_views (M,)). Points seen by fewer than 2 views are NaN.

    Raises:
        ValueError: wrong shapes, V < 2, non-finite parameters or visible
            image points, or a mask with values other than 0/1 (value checks
            only on concrete inputs, not under ``jit``/``vmap``).
    """
    params = _as_array(params_list, "params_list")
    if params.ndim != 2 or params.shape[1] != 11 or params.shape[0] < MIN_VIEWS:
        raise ValueError(
            f"params_list: expected shape (V, 11) with V >= {MIN_VIEWS} views, got {params.shape}"
        )
    n_view = params.shape[0]
    _check_finite(params, "params_list")
    uv = _as_array(image_points_list, "image_points_list")
    if uv.ndim != 3 or uv.shape[0] != n_view or uv.shape[2] != 2 or uv.shape[1] < 1:
        raise ValueError(
            f"image_points_list: expected shape (V, M, 2) with V = {n_view} (from params_list) and M >= 1, "
            f"got {uv.shape}"
        )
    if mask is None:
        w = jnp.ones(uv.shape[:2], uv.dtype)
        _check_finite(uv, "image_points_list")
    else:
        m = jnp.asarray(mask)
        if m.shape != uv.shape[:2]:
            raise ValueError(f"mask: expected shape (V, M) = {uv.shape[:2]}, got {m.shape}")
        if not _is_traced(m):
            mv = np.asarray(m)
            if not np.all((mv == 0) | (mv == 1)):
                raise ValueError("mask: expected boolean or 0/1 values (visibility per view and point)")
            _check_finite(uv, "image_points_list", where=np.broadcast_to(mv.astype(bool)[..., None], uv.shape))
        w = (m != 0).astype(uv.dtype)
    return _reconstruct_core(params, uv, w)
