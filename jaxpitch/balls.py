"""Balls: mass, dimensions, inertia and air drag of the eight balls of the paper.

Each ball is a rigid body of uniform density, as in the paper's "Mathematical
Model" section. Table 2 of the paper (``presets.TABLE2``) gives mass, radius,
volume, density and the principal moments of inertia; here the volume, density
and inertia follow from mass and dimensions by NUMERICAL integration over the
solid (Gauss-Legendre quadrature over thin discs of a solid of revolution):

    V      = int pi r(s)^2 ds
    I_axis = rho int pi r(s)^4 / 2 ds                 (discs about their axis)
    I_perp = rho int pi r(s)^2 (r(s)^2 / 4 + s^2) ds  (discs about a diameter,
                                                       parallel-axis theorem)

with s the coordinate along the axis of revolution, which is the ball frame's
y axis (Table 2 gives the football's Hyy as its smaller moment, so its long
axis is y). For the spheres this reproduces Table 2 to better than 0.1 % and
the closed form 2/5 m r^2 to rounding error (r(s)^2 is a polynomial, so the
quadrature is exact).

American football
-----------------
Table 2 gives half-length a = 14.30 cm, equatorial radius b = 8.50 cm, volume
2733.0 cm^3, density 0.1555 g/cm^3, Hxx = Hzz = 1.4867e-3 and Hyy = 1.0849e-3
kg m^2 for m = 425 g. A prolate spheroid with these semi-axes has volume
4/3 pi a b^2 = 4327.8 cm^3 (+58 %), so Table 2 did not use a spheroid. We use
the profile family

    r(s) = b (1 - (s/a)^2)^n,    |s| <= a

(n = 1/2 is the spheroid; larger n gives the pointed ends of a football) and
fit n to Table 2's volume: n = 1.8371. With the mass of Table 2 this solid has

    ==========  ============  ==============  ===========  ============
    quantity    spheroid      fitted solid    Table 2      fitted/Table
    ==========  ============  ==============  ===========  ============
    V [cm^3]    4327.8        2733.0          2733.0       1.000
    Hyy (axis)  1.2283e-3     1.1354e-3       1.0849e-3    1.047
    Hxx = Hzz   2.3523e-3     1.4075e-3       1.4867e-3    0.947
    ==========  ============  ==============  ===========  ============

(inertia in kg m^2; :func:`football_report` recomputes these numbers). No
member of the family matches both of Table 2's moments: the fitted solid is
5 % off, outside the 0.5 % we accept. ``BALLS["american_football"]`` therefore
uses Table 2's inertia, volume and density as printed (its volume and density
agree with the fitted solid anyway); ``make_ball(..., shape="football")``
builds the fitted solid for custom footballs.

Air drag
--------
The paper computes the flight with air friction proportional to the velocity,
F = -k v. Each ball's k [kg/s] matches quadratic drag at the reference speed
v_ref = ``presets.LINEAR_DRAG_REFERENCE_SPEED`` (35 m/s, the paper's release
speed threshold):

    k = 0.5 rho Cd A v_ref,    A = pi radius^2 (football: pi b^2, nose first)

with rho = ``presets.AIR_DENSITY`` and Cd from ``presets.DRAG_COEFFICIENTS``
(sources there).

Pytrees and batches
-------------------
:class:`Ball` is a frozen dataclass pytree. Its array leaves have the same
shapes for every ball (``half_lengths`` is (3,) for spheres too), so balls
stack into a batch with :func:`stack_balls` and can be vmapped. ``name`` and
``shape`` are labels, not part of the pytree's structure: every ball has the
same structure, so one compilation serves all balls (``jax.jit`` traces once for
the 8 balls of Table 2) and ``jax.tree.map(lambda *x: jnp.stack(x), *balls)``
stacks any balls. The physics never reads them (the shape has already made the
inertia). A Ball that JAX rebuilds from leaves (the output of ``jit``,
``tree.map``, ``grad``) carries ``name=None, shape=None``; :func:`stack_balls`
keeps the tuples of names and shapes on the batch it builds.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Callable, Iterable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from jaxpitch import presets
from jaxpitch.checks import FieldSpec, check_fields, validated_pytree

__all__ = [
    "Ball",
    "BALLS",
    "as_ball",
    "FOOTBALL_PROFILE_EXPONENT",
    "SHAPES",
    "ball_names",
    "fit_profile_exponent",
    "football_report",
    "linear_drag_coefficient",
    "make_ball",
    "revolution_integrals",
    "stack_balls",
]

#: Shapes a ball may have: a sphere, a prolate (or oblate) spheroid, and the
#: football-like solid r(s) = b (1 - (s/a)^2)^n.
SHAPES = ("sphere", "spheroid", "football")

#: Number of Gauss-Legendre nodes along the axis of revolution. Exact for the
#: sphere and spheroid (polynomial integrands); for the football profile the
#: endpoint behaviour (1 - u)^(2n) with 2n ~ 3.7 converges to ~1e-12.
N_QUADRATURE_NODES = 128


@dataclasses.dataclass(frozen=True, eq=False)
class Ball:
    """A ball: rigid body of uniform density, in its own frame (long axis y).

    Attributes:
        mass: () [kg].
        half_lengths: (3,) [m], half-extent along the ball frame's x, y, z
            axes; a sphere has (r, r, r), the football (b, a, b).
        radius: () [m], grip radius: distance from the ball centre to the palm
            surface when gripped (sphere radius; football minor radius b).
        volume: () [m^3].
        density: () [kg/m^3].
        inertia: (3, 3) [kg m^2], about the centre, in the ball frame.
        drag_coefficient: () [-], Cd on the frontal area pi radius^2.
        linear_drag: () [kg/s], k of the air friction F = -k v.
        name: label, the ball's name (a tuple of names for a batch); None on a
            Ball rebuilt by JAX. Not part of the pytree structure.
        shape: label, one of :data:`SHAPES` (a tuple for a batch); None as name.

    A batch made by :func:`stack_balls` has a leading axis on every leaf.
    """

    mass: jax.Array
    half_lengths: jax.Array
    radius: jax.Array
    volume: jax.Array
    density: jax.Array
    inertia: jax.Array
    drag_coefficient: jax.Array
    linear_drag: jax.Array
    name: str | tuple[str, ...] | None = "ball"
    shape: str | tuple[str, ...] | None = "sphere"

    def __post_init__(self):
        """Check every field (see :mod:`jaxpitch.checks`): ValueError naming ``Ball.<field>`` and its unit."""
        batch = check_fields(self, _FIELD_SPECS)
        n = batch[0] if batch else None
        for label, value, allowed in (("name", self.name, None), ("shape", self.shape, SHAPES)):
            if value is None:
                continue
            items = value if isinstance(value, tuple) else (value,)
            if not all(isinstance(v, str) for v in items):
                raise TypeError(f"Ball.{label}: expected a string (a tuple of strings for a batch), got {value!r}")
            if allowed is not None and any(v not in allowed for v in items):
                raise ValueError(f"Ball.shape: expected one of {SHAPES}, got {value!r}")
            if isinstance(value, tuple) and (len(batch) != 1 or len(value) != n):
                raise ValueError(f"Ball.{label}: a tuple of {len(value)} labels needs fields with one batch axis "
                                 f"of that length, got batch axes {batch}")

    @property
    def frontal_area(self) -> jax.Array:
        """Frontal area pi radius^2 [m^2] used for the drag."""
        return math.pi * self.radius**2

    @property
    def drag_time_constant(self) -> jax.Array:
        """tau = m / k [s] of the linear-drag flight (inf for k = 0)."""
        return self.mass / self.linear_drag


_DATA_FIELDS = (
    "mass",
    "half_lengths",
    "radius",
    "volume",
    "density",
    "inertia",
    "drag_coefficient",
    "linear_drag",
)
#: What each field must hold (one ball; a batch adds a leading axis to all alike).
_FIELD_SPECS = {
    "mass": FieldSpec("kg", (), "positive", "mass"),
    "half_lengths": FieldSpec("m", (3,), "positive", "half-length"),
    "radius": FieldSpec("m", (), "positive", "grip radius"),
    "volume": FieldSpec("m^3", (), "positive", "volume"),
    "density": FieldSpec("kg/m^3", (), "positive", "density"),
    "inertia": FieldSpec("kg m^2", (3, 3), "any", "inertia matrix"),
    "drag_coefficient": FieldSpec("-", (), "non-negative", "drag coefficient"),
    "linear_drag": FieldSpec("kg/s", (), "non-negative", "linear drag coefficient"),
}
validated_pytree(_DATA_FIELDS, (), ("name", "shape"))(Ball)


# --------------------------------------------------------------------------
# Numerical integration over a solid of revolution
# --------------------------------------------------------------------------
def revolution_integrals(
    radius_squared: Callable[[np.ndarray], np.ndarray],
    half_length: float,
    n_nodes: int = N_QUADRATURE_NODES,
) -> tuple[float, float, float]:
    """Volume and unit-density moments of a solid of revolution, by quadrature.

    The solid spans s in [-half_length, half_length] along its axis with
    cross-section radius r(s); it is sliced into discs integrated with
    Gauss-Legendre quadrature (numpy.polynomial.legendre.leggauss). A disc of
    radius r and thickness ds has moments pi r^4 / 2 ds about the axis and
    pi r^2 (r^2 / 4 + s^2) ds about a perpendicular axis through the solid's
    centre (thin-disc moments + parallel-axis theorem; e.g. Goldstein,
    Classical Mechanics, ch. 5).

    Args:
        radius_squared: r(s)^2 [m^2] as a function of s [m] (numpy, vectorised).
        half_length: half-length of the solid along its axis [m].
        n_nodes: number of quadrature nodes.

    Returns:
        (volume [m^3], I_axis / rho [m^5], I_perp / rho [m^5]): multiply the
        moments by the density [kg/m^3] to get kg m^2.
    """
    u, w = _gauss_legendre(int(n_nodes))
    s = half_length * u
    ws = half_length * w
    r2 = np.clip(np.asarray(radius_squared(s), dtype=np.float64), 0.0, None)
    volume = float(np.sum(ws * math.pi * r2))
    i_axis = float(np.sum(ws * math.pi * r2**2 / 2.0))
    i_perp = float(np.sum(ws * math.pi * r2 * (r2 / 4.0 + s**2)))
    return volume, i_axis, i_perp


@functools.lru_cache(maxsize=8)
def _gauss_legendre(n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """``numpy.polynomial.legendre.leggauss(n_nodes)``, computed once per node count (read-only arrays).

    Its eigenvalue problem costs ~5-20 ms for 128 nodes, and the football's profile fit
    (:func:`fit_profile_exponent`, at import) evaluates :func:`revolution_integrals` ~110 times:
    0.5-2.5 s of every process that imports jaxpitch, for the same nodes each time.
    """
    u, w = np.polynomial.legendre.leggauss(n_nodes)
    u.flags.writeable = w.flags.writeable = False
    return u, w


def _radius_squared(shape: str, radius: float, half_length: float, exponent: float) -> Callable:
    """r(s)^2 [m^2] of the given shape (sphere, spheroid, football profile)."""
    if shape == "sphere":
        return lambda s: radius**2 - s**2
    if shape == "spheroid":
        return lambda s: radius**2 * (1.0 - (s / half_length) ** 2)
    # football: r = b (1 - (s/a)^2)^n
    return lambda s: radius**2 * np.clip(1.0 - (s / half_length) ** 2, 0.0, None) ** (2.0 * exponent)


def fit_profile_exponent(volume: float, half_length: float, radius: float) -> float:
    """Exponent n of r(s) = b (1 - (s/a)^2)^n whose solid has the given volume.

    Solved by bisection on the quadrature volume, which decreases monotonically
    with n from 2 pi a b^2 (n = 0, cylinder) towards 0.

    Args:
        volume: target volume [m^3], below the cylinder's 2 pi a b^2.
        half_length: a [m].
        radius: b [m].

    Returns:
        n [-].
    """

    def vol(n):
        return revolution_integrals(_radius_squared("football", radius, half_length, n), half_length)[0]

    lo, hi = 1e-6, 1.0
    if not 0.0 < volume < vol(lo):
        raise ValueError(f"volume: expected a value in (0, {vol(lo)}) m^3 for this profile, got {volume}")
    while vol(hi) > volume:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if vol(mid) > volume:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


_FB_MASS, (_FB_HALF_LENGTH, _FB_RADIUS), _FB_VOLUME, _FB_DENSITY, _FB_INERTIA = presets.TABLE2["american_football"]

#: Exponent n of the football profile fitted to Table 2's volume (~1.837).
FOOTBALL_PROFILE_EXPONENT = fit_profile_exponent(_FB_VOLUME, _FB_HALF_LENGTH, _FB_RADIUS)


# --------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------
def linear_drag_coefficient(drag_coefficient, radius, *, air_density=presets.AIR_DENSITY,
                            reference_speed=presets.LINEAR_DRAG_REFERENCE_SPEED):
    """Linear air-friction coefficient k = 0.5 rho Cd pi r^2 v_ref [kg/s].

    Matches the quadratic drag 0.5 rho Cd A v^2 at v = v_ref (module docstring).

    Args:
        drag_coefficient: Cd [-].
        radius: frontal radius [m] (football: equatorial radius b).
        air_density: rho [kg/m^3], default ``presets.AIR_DENSITY``.
        reference_speed: v_ref [m/s], default ``presets.LINEAR_DRAG_REFERENCE_SPEED``.

    Returns:
        k [kg/s].
    """
    return 0.5 * air_density * drag_coefficient * math.pi * radius**2 * reference_speed


def _check_positive(field: str, value, unit: str, *, allow_zero: bool = False) -> float:
    """Return value as a float; ValueError naming the field unless positive and finite."""
    kind = "non-negative" if allow_zero else "positive"
    bad = value is None or isinstance(value, bool)
    if not bad:
        try:
            x = float(value)
        except (TypeError, ValueError):
            bad = True
        else:
            bad = not math.isfinite(x) or x < 0.0 or (x == 0.0 and not allow_zero)
    if bad:
        raise ValueError(f"{field}: expected a {kind} finite number in {unit}, got {value!r}")
    return x


def _ball(name, shape, mass, half_lengths, radius, volume, density, inertia, cd):
    """Assemble a Ball with float64 numpy leaves."""
    f = lambda x: np.asarray(x, dtype=np.float64)  # noqa: E731
    return Ball(
        mass=f(mass),
        half_lengths=f(half_lengths),
        radius=f(radius),
        volume=f(volume),
        density=f(density),
        inertia=f(inertia),
        drag_coefficient=f(cd),
        linear_drag=f(linear_drag_coefficient(cd, radius)),
        name=name,
        shape=shape,
    )


def make_ball(
    name: str,
    mass: float,
    radius: float,
    *,
    shape: str = "sphere",
    half_length: float | None = None,
    drag_coefficient: float | None = None,
    profile_exponent: float | None = None,
) -> Ball:
    """A custom ball of uniform density from its mass and dimensions.

    Volume, density and inertia come from the quadrature of
    :func:`revolution_integrals`; the axis of revolution is the ball's y axis.

    Args:
        name: the ball's name (non-empty str).
        mass: [kg], positive.
        radius: [m], sphere radius, or equatorial (grip) radius b of a
            spheroid / football.
        shape: "sphere", "spheroid" or "football" (profile b (1 - (s/a)^2)^n).
        half_length: a [m] along the y axis; required for spheroid / football,
            not allowed for a sphere.
        drag_coefficient: Cd [-], non-negative; default
            ``presets.DEFAULT_SPHERE_DRAG_COEFFICIENT`` (sphere) or
            ``presets.DEFAULT_FOOTBALL_DRAG_COEFFICIENT``.
        profile_exponent: n of the football profile [-]; default
            :data:`FOOTBALL_PROFILE_EXPONENT` (fitted to Table 2's volume).

    Returns:
        Ball.

    Raises:
        ValueError: naming the field, for a missing, non-finite or
        non-positive value, an unknown shape or an empty name.
    """
    if not isinstance(name, str) or not name:
        raise ValueError(f"name: expected a non-empty string, got {name!r}")
    if shape not in SHAPES:
        raise ValueError(f"shape: expected one of {SHAPES}, got {shape!r}")
    m = _check_positive("mass", mass, "kg")
    b = _check_positive("radius", radius, "m")
    if shape == "sphere":
        if half_length is not None:
            raise ValueError(f"half_length: only for a spheroid or football, got {half_length!r} for a sphere")
        a = b
    else:
        a = _check_positive("half_length", half_length, "m")
    if drag_coefficient is None:
        drag_coefficient = (
            presets.DEFAULT_SPHERE_DRAG_COEFFICIENT if shape == "sphere" else presets.DEFAULT_FOOTBALL_DRAG_COEFFICIENT
        )
    cd = _check_positive("drag_coefficient", drag_coefficient, "(dimensionless)", allow_zero=True)
    if shape == "football":
        n = FOOTBALL_PROFILE_EXPONENT if profile_exponent is None else _check_positive(
            "profile_exponent", profile_exponent, "(dimensionless)")
    else:
        if profile_exponent is not None:
            raise ValueError(f"profile_exponent: only for shape='football', got {profile_exponent!r}")
        n = 0.5
    volume, i_axis, i_perp = revolution_integrals(_radius_squared(shape, b, a, n), a)
    density = m / volume
    inertia = density * np.diag([i_perp, i_axis, i_perp])
    return _ball(name, shape, m, (b, a, b), b, volume, density, inertia, cd)


def _table2_ball(name: str) -> Ball:
    """The Ball of Table 2's row ``name`` (football: Table 2's values as printed)."""
    mass, radius, volume, density, inertia = presets.TABLE2[name]
    cd = presets.DRAG_COEFFICIENTS[name]
    if name == "american_football":
        a, b = radius
        # The fitted solid misses Table 2's moments by ~5 % (module docstring),
        # so the ball uses Table 2's volume, density and inertia as printed.
        return _ball(name, "football", mass, (b, a, b), b, volume, density, np.diag(inertia), cd)
    return make_ball(name, mass, radius, shape="sphere", drag_coefficient=cd)


#: The eight balls of Table 2, in ``presets.BALL_ORDER``.
BALLS: dict[str, Ball] = {name: _table2_ball(name) for name in presets.BALL_ORDER}


def as_ball(ball, argument: str = "ball", *, allow_none: bool = False, single: bool = False) -> Ball | None:
    """A :class:`Ball` from a Ball or the name of a Table 2 ball (``"baseball"``).

    Args:
      ball: a Ball, a key of :data:`BALLS`, or None where ``allow_none``.
      argument: the argument's name for the error message.
      single: refuse a stacked batch of balls (the function takes one; vmap it).
    Raises:
      ValueError: an unknown name (the known ones are listed), a batch where one
      ball is expected; TypeError: anything else.
    """
    if ball is None and allow_none:
        return None
    if isinstance(ball, Ball):
        if single and np.ndim(ball.mass) != 0:
            raise ValueError(f"{argument}: expected one Ball, got a batch of {np.shape(ball.mass)}; map over a "
                             f"batch with jax.vmap (or use jaxpitch.sweep.run_sweep)")
        return ball
    if isinstance(ball, str):
        if ball not in BALLS:
            raise ValueError(f"{argument}: expected a Ball or one of the Table 2 names {', '.join(BALLS)}, got {ball!r}")
        return BALLS[ball]
    allowed = "a Ball, a Table 2 ball name" + (" or None" if allow_none else "")
    raise TypeError(f"{argument}: expected {allowed}, got {type(ball).__name__}")


def football_report() -> dict:
    """Volume and inertia of the spheroid and the fitted football vs Table 2.

    Returns:
        dict with keys "half_length" [m], "radius" [m], "mass" [kg],
        "profile_exponent" [-], and "spheroid", "fitted", "table2", each a dict
        {"volume" [m^3], "density" [kg/m^3], "inertia_axis" (Hyy) [kg m^2],
        "inertia_perp" (Hxx = Hzz) [kg m^2]}; "spheroid" and "fitted" also have
        "relative_error" (dict of (value - Table 2) / Table 2 per quantity).
    """
    m, a, b = _FB_MASS, _FB_HALF_LENGTH, _FB_RADIUS
    table = {
        "volume": _FB_VOLUME,
        "density": _FB_DENSITY,
        "inertia_axis": _FB_INERTIA[1],
        "inertia_perp": _FB_INERTIA[0],
    }
    out = {"half_length": a, "radius": b, "mass": m, "profile_exponent": FOOTBALL_PROFILE_EXPONENT, "table2": table}
    for key, shape in (("spheroid", "spheroid"), ("fitted", "football")):
        ball = make_ball(key, m, b, shape=shape, half_length=a)
        vals = {
            "volume": float(ball.volume),
            "density": float(ball.density),
            "inertia_axis": float(ball.inertia[1, 1]),
            "inertia_perp": float(ball.inertia[0, 0]),
        }
        vals["relative_error"] = {k: (vals[k] - table[k]) / table[k] for k in table}
        out[key] = vals
    return out


# --------------------------------------------------------------------------
# Batches
# --------------------------------------------------------------------------
def outside_envelope(ball: Ball) -> list:
    """What of ``ball`` lies outside the plausible balls, ``presets.BALL_ENVELOPE`` (about 2x Table 2's span).

    Returns:
      a list of (quantity, value, unit, (low, high)) for its mass [kg], grip radius [m] and
      density [kg/m^3] outside their ranges; empty for a plausible ball.
    """
    out = []
    for key, value, unit in (("mass", ball.mass, "kg"), ("radius", ball.radius, "m"),
                             ("density", ball.density, "kg/m^3")):
        lo, hi = presets.BALL_ENVELOPE[key]
        if not lo <= float(value) <= hi:
            out.append((key, float(value), unit, (lo, hi)))
    return out


def stack_balls(balls: Iterable[Ball] | Mapping[str, Ball]) -> Ball:
    """Stack balls into one batched Ball (leading axis = ball).

    Args:
        balls: Balls (or a dict of them, in its order), each unbatched.

    Returns:
        Ball whose leaves have a leading axis of length len(balls) (jnp arrays)
        and whose ``name`` / ``shape`` are tuples of the balls' names / shapes.
    """
    if isinstance(balls, Mapping):
        balls = balls.values()
    balls = list(balls)
    if not balls:
        raise ValueError("balls: expected at least one Ball, got none")
    for b in balls:
        if not isinstance(b, Ball):
            raise ValueError(f"balls: expected Ball objects, got {type(b).__name__}")
    leaves = {f: _stack([getattr(b, f) for b in balls]) for f in _DATA_FIELDS}
    return Ball(**leaves, name=tuple(b.name for b in balls), shape=tuple(b.shape for b in balls))


def _stack(values):
    """``jnp.stack`` of ``values``; stacked by numpy when none is traced (no compiled program per field and count)."""
    if any(isinstance(v, jax.core.Tracer) for v in values):
        return jnp.stack([jnp.asarray(v) for v in values])
    return jnp.asarray(np.stack([np.asarray(v) for v in values]))


def ball_names(balls: Ball | Iterable[Ball] | Mapping[str, Ball]) -> tuple[str, ...]:
    """Names of a batch made by :func:`stack_balls`, of a list or dict of Balls, or of one Ball."""
    if isinstance(balls, Ball):
        return balls.name if isinstance(balls.name, tuple) else (balls.name,)
    if isinstance(balls, Mapping):
        balls = balls.values()
    return tuple(b.name for b in balls)
