"""Bruneton's parametrisation of the precomputed tables: the one home of the table layout.

The forward maps take the physical coordinates of a view ray — radius r [m], cosine of the
view zenith angle μ, cosine of the sun zenith angle μ_s, cosine of the view–sun angle ν —
to texture coordinates in [0, 1], following Bruneton's 2017 reference implementation
(``functions.glsl``, including the post-2020 μ_s mapping with no horizon clamp): the
transmittance table (:func:`transmittance_uv`), the 4D scattering tables
(:func:`scattering_uvwz`, :func:`packed_scattering_coords`) and the ground irradiance table
(:func:`irradiance_uv`). The inverse maps give the physical coordinates at every texel
centre, which is where the bake evaluates the integrals (:func:`transmittance_r_mu`,
:func:`scattering_coordinates`, :func:`irradiance_coordinates`, :func:`mu_from_view_coord`,
:func:`mu_s_from_unit`); :func:`sun_visibility` is the fraction of the sun's disc above the
horizon that both the bake and the evaluator apply.

The forward maps take an ``ops`` argument that supplies the arithmetic that plain operators
cannot express (square root, min/max, comparisons, selection; :mod:`mie_core.ops`).
:data:`~mie_core.ops.NUMPY` evaluates them on arrays; :mod:`shader_nodes` passes an ops
object whose values are shader-node sockets, so the world node tree is built from exactly
the same formulas as the numpy evaluator. Both back
ends use *safe* operations (square root of a negative is 0, division by 0 is 0), which is
what Blender's Math node does, so the two agree everywhere, also exactly at the horizon.

Units: radii and distances in metres; cosines and texture coordinates unitless.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from mie_core.ops import NUMPY
from mie_core.optics.base import rayleigh_phase as _rayleigh_phase


@dataclass(frozen=True)
class TableShape:
    """Sizes of the tables (texels) and the atmosphere bounds they are laid over.

    Attributes
    ----------
    bottom_radius, top_radius : float
        Radii of the ground and the top of the atmosphere [m].
    mu_s_min : float
        Cosine of the largest sun zenith angle covered.
    transmittance : (int, int)
        (width over μ, height over r) of the transmittance table.
    scattering : (int, int, int, int)
        (r, μ, μ_s, ν) sizes of the 4D scattering tables; μ must be even (half of it for
        rays that hit the ground).
    irradiance : (int, int)
        (width over μ_s, height over r) of the ground irradiance table.
    rho_range : (float, float) or None
        Range of ρ = √(r² − R0²) [m] that the 4D tables' r axis covers; None = the whole
        atmosphere (0 to H). A bake for cameras that stay within an altitude band covers just
        that band (:mod:`mie_core.atmosphere.settings`: ``observer_altitude_range``).
    mu_s_start : float
        Where the 4D tables' μ_s axis starts on the full axis's unit coordinate (0 = the
        whole range down to μ_s,min). A bake for a sun that stays high drops the full axis's
        texels below the sun's lowest elevation (:func:`crop_mu_s`); the texels it keeps are
        the full bake's own, so it holds the same values there.
    mu_s_horizon_weight : float
        Weight of the μ_s axis's horizon term (:func:`mu_s_unit`): the share of texels
        gathered within a few tenths of a degree of the horizon, where a setting sun's
        single scattering changes fastest. 0 (the orders ≥ 2's coarse grid, and bundles
        written before the term existed): none.
    """

    bottom_radius: float
    top_radius: float
    mu_s_min: float
    transmittance: tuple[int, int]
    scattering: tuple[int, int, int, int]
    irradiance: tuple[int, int]
    rho_range: tuple[float, float] | None = None
    mu_s_start: float = 0.0
    mu_s_horizon_weight: float = 0.0

    def to_dict(self) -> dict:
        """The fields as JSON values (a bundle's and a sky view's metadata)."""
        d = asdict(self)
        for k in ("transmittance", "scattering", "irradiance"):
            d[k] = list(d[k])
        d["rho_range"] = list(self.rho_range) if self.rho_range else None
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "TableShape":
        """The shape :meth:`to_dict` wrote; metadata written before a field existed takes
        its default (``mu_s_start``, ``mu_s_horizon_weight``: 0)."""
        rho = d.get("rho_range")
        return cls(float(d["bottom_radius"]), float(d["top_radius"]), float(d["mu_s_min"]),
                   tuple(d["transmittance"]), tuple(d["scattering"]), tuple(d["irradiance"]),
                   tuple(rho) if rho else None, float(d.get("mu_s_start", 0.0)),
                   float(d.get("mu_s_horizon_weight", 0.0)))

    @property
    def rho_bounds(self) -> tuple[float, float]:
        """(ρ_min, ρ_max) [m] of the 4D tables' r axis."""
        return tuple(self.rho_range) if self.rho_range is not None else (0.0, self.horizon_length)

    @property
    def horizon_length(self) -> float:
        """H = √(top² − bottom²): distance to the top of the atmosphere along the horizon
        from the ground [m]."""
        return float(np.sqrt(self.top_radius ** 2 - self.bottom_radius ** 2))


def tex_coord(x, size):
    """Map x in [0, 1] to a texel-centred texture coordinate.

    The coordinate lies between the centres of the first and last texels of a table of
    ``size`` texels (Bruneton's GetTextureCoordFromUnitRange).

    Parameters
    ----------
    x : float or array_like
        Position on the unit range [0, 1].
    size : int
        Number of texels of the table's axis.

    Returns
    -------
    float or ndarray
        The texture coordinate, from 0.5/size to 1 − 0.5/size.

    Examples
    --------
    >>> tex_coord(0.0, 4), tex_coord(1.0, 4), unit_range(tex_coord(0.3, 4), 4)
    (0.125, 0.875, 0.3)
    """
    return 0.5 / size + x * (1.0 - 1.0 / size)


def unit_range(u, size):
    """Inverse of :func:`tex_coord`.

    Parameters
    ----------
    u : float or array_like
        Texture coordinate.
    size : int
        Number of texels of the table's axis.

    Returns
    -------
    float or ndarray
        The position x on the unit range [0, 1].
    """
    return (u - 0.5 / size) / (1.0 - 1.0 / size)


def distance_to_top(shape: TableShape, r, mu, ops=NUMPY):
    """Distance from radius r along a ray of cosine μ to the top of the atmosphere.

    Parameters
    ----------
    shape : TableShape
        The tables' shape (the radius of the top of the atmosphere).
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the ray's zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        Distance [m].
    """
    disc = r * r * (mu * mu - 1.0) + shape.top_radius ** 2
    return ops.maximum(-r * mu + ops.sqrt(disc), 0.0)


def distance_to_bottom(shape: TableShape, r, mu, ops=NUMPY):
    """Distance from radius r along a ray of cosine μ to the ground sphere.

    Parameters
    ----------
    shape : TableShape
        The tables' shape (the ground radius).
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the ray's zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        Distance [m].
    """
    disc = r * r * (mu * mu - 1.0) + shape.bottom_radius ** 2
    return ops.maximum(-r * mu - ops.sqrt(disc), 0.0)


def ray_hits_ground(shape: TableShape, r, mu, ops=NUMPY):
    """Whether the ray (r, μ) hits the ground.

    Parameters
    ----------
    shape : TableShape
        The tables' shape (the ground radius).
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the ray's zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        1.0 where the ray (r, μ) hits the ground, else 0.0.
    """
    disc = r * r * (mu * mu - 1.0) + shape.bottom_radius ** 2
    return ops.less(mu, 0.0) * (1.0 - ops.less(disc, 0.0))


def transmittance_uv(shape: TableShape, r, mu, ops=NUMPY):
    """Texture coordinates of the transmittance table.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the view zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    (ops value, ops value)
        (u over μ, v over r).
    """
    width, height = shape.transmittance
    H = shape.horizon_length
    rho = ops.sqrt(r * r - shape.bottom_radius ** 2)
    d = distance_to_top(shape, r, mu, ops)
    d_min = shape.top_radius - r
    d_max = rho + H
    x_mu = ops.div(d - d_min, d_max - d_min)
    x_r = rho / H
    return tex_coord(x_mu, width), tex_coord(x_r, height)


def scattering_uvwz(shape: TableShape, r, mu, mu_s, nu, hits_ground, ops=NUMPY):
    """Texture coordinates (u_ν, u_μs, u_μ, u_r) of the 4D scattering tables.

    ``hits_ground`` is a 0/1 value from :func:`ray_hits_ground`; rays that hit the ground
    use the lower half of the μ axis, rays that do not the upper half, so the table is
    sharp at the horizon (Bruneton 2017, "Precomputation", scattering texture mapping).

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    r : ops value
        Radius [m].
    mu, mu_s, nu : ops value
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].
    hits_ground : ops value
        1 where the ray hits the ground, else 0 (from :func:`ray_hits_ground`).
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    tuple of ops value
        (u_ν, u_μs, u_μ, u_r).
    """
    n_r, n_mu, n_mu_s, _ = shape.scattering
    R0 = shape.bottom_radius
    rho = ops.sqrt(r * r - R0 * R0)
    rho_lo, rho_hi = shape.rho_bounds
    u_r = tex_coord(ops.clamp((rho - rho_lo) / (rho_hi - rho_lo), 0.0, 1.0), n_r)
    u_mu = view_mu_coord(shape, r, mu, hits_ground, n_mu, ops)
    u_mu_s = tex_coord(mu_s_unit(shape, mu_s, ops), n_mu_s)
    return nu_unit(nu, ops), u_mu_s, u_mu, u_r


def nu_unit(nu, ops=NUMPY):
    """The scattering-angle cosine ν mapped to the table's [0, 1] axis.

    u = 1 − √(θ/π), θ = arccos ν, so that the texels crowd towards the sun (θ = 0), where
    orders ≥ 2 of forward-peaked particles (Martian dust, haze) keep a sharp aureole; linear
    in ν (Bruneton's mapping) put the first texel 29° (16 texels) to 44° (8) from the sun and
    smeared that aureole over the sky. With 16 texels they lie 0.8°, 3.2°, 7.2°, 12.8° …
    from the sun. (Its inverse is :func:`nu_from_unit`.)

    Parameters
    ----------
    nu : ops value
        Cosine of the view–sun angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        The axis coordinate u in [0, 1].
    """
    return 1.0 - ops.sqrt(ops.arccos(nu) * (1.0 / np.pi))


def nu_from_unit(u):
    """Inverse of :func:`nu_unit` (numpy): ν at axis coordinate u in [0, 1].

    Parameters
    ----------
    u : float or array_like
        Axis coordinate in [0, 1].

    Returns
    -------
    ndarray
        Cosine ν of the view–sun angle [unitless].
    """
    return np.cos(np.pi * (1.0 - np.asarray(u, float)) ** 2)


#: Weight of the zenith angle against Bruneton's distance mapping in the sky half of the μ
#: axis: see :func:`view_mu_coord`.
MU_ANGLE_WEIGHT = 1.0


def view_mu_coord(shape: TableShape, r, mu, hits_ground, n_mu: int, ops=NUMPY):
    """Texture coordinate over μ of a table with ``n_mu`` texels.

    Half of the texels are for rays that hit the ground (the lower half); the map is for
    rays (r, μ) inside the atmosphere. The coordinate is the distance to the ray's end
    rescaled between its extremes (Bruneton 2017, GetScatteringTextureUvwzFromRMuMuSNu):
    dense near the horizon, where the sky changes fastest, and each half maps onto its own
    texel centres, so the filter never blends a ground ray with a sky ray.

    In the sky half the distance alone puts the upper sky — zenith to 40° from it, seen
    from the ground — into one texel of 64 (the distance to the top hardly changes there),
    where orders ≥ 2 still vary (90° from a Martian sun 30° high they were 12 % too
    bright); so the coordinate is (x_d + k θ/θ_h)/(1 + k), x_d Bruneton's, θ the view
    zenith angle, θ_h the horizon's and k = :data:`MU_ANGLE_WEIGHT`: texels every ~6°
    from the zenith, still dense at the horizon.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the view zenith angle [unitless].
    hits_ground : ops value
        1 where the ray hits the ground, else 0.
    n_mu : int
        Number of texels over μ.
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        The texture coordinate over μ.
    """
    R0, R1 = shape.bottom_radius, shape.top_radius
    H = shape.horizon_length
    rho = ops.sqrt(r * r - R0 * R0)
    r_mu = r * mu
    disc = r_mu * r_mu - r * r + R0 * R0
    # Ray to the ground: distance d in [r − R0, ρ].
    d_ground = -r_mu - ops.sqrt(disc)
    d_min_g = r - R0
    x_g = ops.div(d_ground - d_min_g, rho - d_min_g)
    u_mu_ground = 0.5 - 0.5 * tex_coord(x_g, n_mu / 2)
    # Ray to the top of the atmosphere: d in [R1 − r, ρ + H], plus the zenith angle's
    # share (see MU_ANGLE_WEIGHT).
    d_sky = -r_mu + ops.sqrt(disc + H * H)
    d_min_s = R1 - r
    x_s = ops.div(d_sky - d_min_s, rho + H - d_min_s)
    theta_h = ops.arccos(ops.clamp(ops.div(-rho, r), -1.0, 1.0))
    x_angle = ops.clamp(ops.div(ops.arccos(ops.clamp(mu, -1.0, 1.0)), theta_h), 0.0, 1.0)
    x_s = (x_s + MU_ANGLE_WEIGHT * x_angle) * (1.0 / (1.0 + MU_ANGLE_WEIGHT))
    u_mu_sky = 0.5 + 0.5 * tex_coord(x_s, n_mu / 2)
    return ops.select(hits_ground, u_mu_ground, u_mu_sky)


def mu_from_view_coord(shape: TableShape, r, u_mu, n_mu: int):
    """Inverse of :func:`view_mu_coord` (numpy).

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    r : float or array_like
        Observer radius [m] (broadcast together with ``u_mu``).
    u_mu : float or array_like
        Texture coordinates over μ.
    n_mu : int
        Number of texels over μ.

    Returns
    -------
    mu : ndarray
        Cosine of the view zenith angle [unitless].
    hits_ground : ndarray of bool
        Whether the ray hits the ground.
    """
    R0, R1, H = shape.bottom_radius, shape.top_radius, shape.horizon_length
    r, u_mu = np.broadcast_arrays(np.asarray(r, float), np.asarray(u_mu, float))
    rho = np.sqrt(np.maximum(r * r - R0 * R0, 0.0))
    ground = u_mu < 0.5
    # Ground half: d from r − R0 to ρ.
    d_min, d_max = r - R0, rho
    d = d_min + (d_max - d_min) * unit_range(np.abs(1.0 - 2.0 * u_mu), n_mu / 2)
    mu_g = np.where(d == 0.0, -1.0, NUMPY.div(-(rho * rho + d * d), 2.0 * r * d))
    # Sky half: the coordinate falls monotonically from the zenith (μ = 1) to the horizon
    # (μ = −ρ/r); no closed form with the angle term, so bisect (60 halvings: round-off).
    lo = np.clip(-NUMPY.div(rho, r), -1.0, 1.0)
    hi = np.ones_like(lo)
    target = np.where(ground, 0.75, u_mu)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        below = view_mu_coord(shape, r, mid, 0.0, n_mu) > target     # mid is too low
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    mu_s = 0.5 * (lo + hi)
    return np.clip(np.where(ground, mu_g, mu_s), -1.0, 1.0), ground


#: Weight of the daytime term of the μ_s axis against Bruneton's distance mapping: see
#: :func:`mu_s_unit`.
MU_S_DAY_WEIGHT = 0.5

#: Half width w [rad] of the μ_s axis's horizon term: half of its texels lie within ±w of
#: the horizon (:func:`mu_s_unit`).
MU_S_HORIZON_WIDTH = float(np.radians(0.5))


def _horizon_term(e, w: float, ops=NUMPY):
    """e / (|e| + w): odd, increasing, its slope w / (|e| + w)² peaked at the horizon."""
    return ops.div(e, ops.maximum(e, e * -1.0) + w)


def _mu_s_distance_unit(shape: TableShape, mu_s, ops=NUMPY):
    """Bruneton's μ_s mapping (his reference since 2020, without a horizon clamp): the
    distance to the top from the ground along μ_s, rescaled so that μ_s,min maps to 0."""
    R0, R1 = shape.bottom_radius, shape.top_radius
    d = distance_to_top(shape, R0, mu_s, ops)
    d_min, d_max = R1 - R0, shape.horizon_length
    a = (d - d_min) / (d_max - d_min)
    D = float(distance_to_top(shape, R0, shape.mu_s_min))
    A = (D - d_min) / (d_max - d_min)
    return ops.div(ops.maximum(1.0 - a / A, 0.0), 1.0 + a)


def mu_s_unit(shape: TableShape, mu_s, ops=NUMPY):
    """The sun-zenith cosine μ_s mapped to [0, 1] (μ_s,min → 0, the zenith → 1).

    On a cropped axis (``shape.mu_s_start`` > 0) the part from there to 1, suns below it
    clamped to 0.

    Bruneton's distance mapping, which gives most texels to twilight (where the sky
    changes fastest with the sun), plus a daytime term linear in the sun's zenith angle
    θ_s, zero at and below the horizon: x = (x_B + k · max(1 − θ_s/90°, 0)) / (1 + k).
    Bruneton's mapping alone leaves the last interval 35° (32 texels) to 47° (16) wide, and
    near the zenith the μ_s axis is what resolves the aureole of orders ≥ 2 (at the zenith
    the angle from the sun *is* the sun's zenith angle): a high sun's aureole was
    interpolated over that interval, and the Martian zenith sky came out up to 2.5× too
    bright. Below the horizon the axis is Bruneton's, compressed by 1 + k (k =
    :data:`MU_S_DAY_WEIGHT`), so twilight keeps its shape on the texels.

    With ``shape.mu_s_horizon_weight`` m > 0 (the full grid of the 4D tables) a horizon
    term in the sun's elevation e is added, h(e) = e / (|e| + w) rescaled to 0 at μ_s,min
    and m at the zenith (w = :data:`MU_S_HORIZON_WIDTH`), and the sum divided by 1 + k + m.
    A setting sun's single scattering changes fastest with the sun: at the ground the
    sunlight's path grazes the planet, and ln L is strongly curved in μ_s within a few
    tenths of a degree of the horizon. With production's 64 texels 0.55° apart there the
    run time's log-cubic blend left the sky 1° above the horizon towards a sun on the
    horizon −2.5 % (``earth-haze``, 680 nm) and away from it −23 % (440 nm) against the
    direct single-scattering integral, −8.9 % on Mars; with m = 0.1 and 68 texels (0.2–0.26°
    apart there, twilight's 0.7° and the day's unchanged) −0.8 %, +6.6 % and +0.6 %.

    Parameters
    ----------
    shape : TableShape
        The tables' shape (μ_s,min, ``mu_s_start``, ``mu_s_horizon_weight``).
    mu_s : ops value
        Cosine of the sun zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        The axis coordinate x in [0, 1].
    """
    k, m = MU_S_DAY_WEIGHT, shape.mu_s_horizon_weight
    day = ops.maximum(1.0 - ops.arccos(mu_s) * (2.0 / np.pi), 0.0)
    x = _mu_s_distance_unit(shape, mu_s, ops) + day * k
    if m > 0.0:
        # The horizon term, 0 at μ_s,min and m at the zenith, on the sun's elevation e.
        w = MU_S_HORIZON_WIDTH
        lo = float(_horizon_term(np.pi / 2 - float(np.arccos(shape.mu_s_min)), w))
        hi = float(_horizon_term(np.pi / 2, w))
        e = (np.pi / 2) - ops.arccos(mu_s)
        x = x + (_horizon_term(e, w, ops) - lo) * (m / (hi - lo))
    x = x * (1.0 / (1.0 + k + m))
    x0 = shape.mu_s_start
    if x0 == 0.0:
        return x
    return ops.maximum((x - x0) * (1.0 / (1.0 - x0)), 0.0)


def mu_s_from_unit(shape: TableShape, x):
    """Inverse of :func:`mu_s_unit` (numpy) for x in [0, 1].

    By interpolation on a dense monotonic table of the forward map (the blend has no
    closed-form inverse).

    Parameters
    ----------
    shape : TableShape
        The tables' shape (μ_s,min and ``mu_s_start``).
    x : float or array_like
        Axis coordinate in [0, 1].

    Returns
    -------
    ndarray
        Cosine μ_s of the sun zenith angle [unitless].
    """
    x = shape.mu_s_start + np.asarray(x, float) * (1.0 - shape.mu_s_start)
    theta_max = float(np.arccos(shape.mu_s_min))
    grid = np.linspace(theta_max, 0.0, 4001)
    full = replace(shape, mu_s_start=0.0)
    theta = np.interp(x, mu_s_unit(full, np.cos(grid)), grid)
    # Two Newton steps on the forward map bring the table's inverse to round-off (texels
    # must be exact: the sun-narrowed bake and the sky view's tiles sit on them).
    for _ in range(2):
        h = 1e-7
        lo, hi = np.maximum(theta - h, 0.0), np.minimum(theta + h, theta_max)
        slope = (mu_s_unit(full, np.cos(hi)) - mu_s_unit(full, np.cos(lo))) / (hi - lo)
        step = (mu_s_unit(full, np.cos(theta)) - x) / np.where(slope == 0.0, -1.0, slope)
        theta = np.clip(theta - np.where(slope == 0.0, 0.0, step), 0.0, theta_max)
    return np.clip(np.cos(theta), -1.0, 1.0)


def crop_mu_s(shape: TableShape, mu_s_lo: float, n_mu_s: int) -> tuple[float, int]:
    """A μ_s axis cropped to cover suns of zenith cosine ≥ ``mu_s_lo``.

    The axis of ``n_mu_s`` texels over the whole range (that of ``shape`` with
    ``mu_s_start`` 0) keeps the full axis's texels from the last one at or below
    ``mu_s_lo`` up, at least 2.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    mu_s_lo : float
        Lowest sun-zenith cosine to cover [unitless].
    n_mu_s : int
        Number of texels of the full axis.

    Returns
    -------
    (float, int)
        (mu_s_start, texels).
    """
    full = replace(shape, mu_s_start=0.0)
    x = float(mu_s_unit(full, np.asarray(mu_s_lo, float)))
    k = min(int(np.floor(x * (n_mu_s - 1) + 1e-9)), n_mu_s - 2)
    return k / (n_mu_s - 1), n_mu_s - k


def rayleigh_phase(nu, ops=NUMPY):
    """The molecular phase function 3/(16π)(1 + ν²) at the tables' ν.

    In the signature of the functions here: :func:`mie_core.optics.base.rayleigh_phase`
    with no depolarisation (it is folded into the tables where it matters).

    Parameters
    ----------
    nu : ops value
        Cosine of the view–sun angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    ops value
        The phase function [1/sr].
    """
    return _rayleigh_phase(nu)


def packed_scattering_coords(shape: TableShape, uvwz, ops=NUMPY):
    """Where a 4D lookup falls in the 2D-packed scattering image.

    The 4D table (r, μ, μ_s, ν) is stored as a 2D image of ν·μ_s columns (ν-major) by
    r·μ rows (r-major): tile (i_ν, i_r) holds the μ_s × μ slice. Texel-centred coordinates
    keep bilinear filtering inside a tile, so the image filter interpolates μ_s and μ and
    the caller blends two ν tiles and two r tiles by hand (four lookups).

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    uvwz : tuple of ops value
        (u_ν, u_μs, u_μ, u_r) from :func:`scattering_uvwz`.
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    tuple of ops value
        ``(u0, u1, f_nu, v0, v1, f_r)``: image u for the lower/upper ν tile and the
        blend weight towards the upper one, likewise v for r.
    """
    n_r, _, _, n_nu = shape.scattering
    u_nu, u_mu_s, u_mu, u_r = uvwz
    x_nu = u_nu * (n_nu - 1)
    i_nu = ops.clamp(ops.floor(x_nu), 0.0, n_nu - 2)
    f_nu = x_nu - i_nu
    x_r = unit_range(u_r, n_r) * (n_r - 1)
    i_r = ops.clamp(ops.floor(x_r), 0.0, n_r - 2)
    f_r = ops.clamp(x_r - i_r, 0.0, 1.0)
    u0 = (i_nu + u_mu_s) / n_nu
    v0 = (i_r + u_mu) / n_r
    return u0, u0 + 1.0 / n_nu, f_nu, v0, v0 + 1.0 / n_r, f_r


# --- ground irradiance table ----------------------------------------------------------

def irradiance_uv(shape: TableShape, r, mu_s, ops=NUMPY):
    """Texture coordinates of the irradiance table.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    r : ops value
        Radius [m].
    mu_s : ops value
        Cosine of the sun zenith angle [unitless].
    ops : Ops, optional
        The arithmetic back end (:data:`~mie_core.ops.NUMPY` by default).

    Returns
    -------
    (ops value, ops value)
        (u over μ_s, v over r).
    """
    width, height = shape.irradiance
    x_r = (r - shape.bottom_radius) / (shape.top_radius - shape.bottom_radius)
    return tex_coord(mu_s * 0.5 + 0.5, width), tex_coord(x_r, height)


def irradiance_coordinates(shape: TableShape):
    """(r, μ_s) at the irradiance table's texel centres.

    Bruneton's GetRMuSFromIrradianceTextureUv: both axes linear.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.

    Returns
    -------
    r, mu_s : ndarray
        Radius [m] and sun-zenith cosine [unitless], each (n_r, n_μs).
    """
    width, height = shape.irradiance
    x_mu_s = unit_range((np.arange(width) + 0.5) / width, width)
    x_r = unit_range((np.arange(height) + 0.5) / height, height)
    r = shape.bottom_radius + x_r * (shape.top_radius - shape.bottom_radius)
    return np.broadcast_arrays(r[:, None], (2.0 * x_mu_s - 1.0)[None, :])


# --- inverse maps (texel centre → physical coordinates) ---------------------------------

def transmittance_r_mu(shape: TableShape, u, v):
    """(r, μ) at transmittance-table coordinates (u, v).

    Bruneton's GetRMuFromTransmittanceTextureUv.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    u, v : float or array_like
        Texture coordinates (u over μ, v over r).

    Returns
    -------
    r : ndarray
        Radius [m].
    mu : ndarray
        Cosine of the view zenith angle [unitless].
    """
    width, height = shape.transmittance
    x_mu, x_r = unit_range(u, width), unit_range(v, height)
    H = shape.horizon_length
    rho = H * x_r
    r = np.sqrt(rho * rho + shape.bottom_radius ** 2)
    d_min = shape.top_radius - r
    d_max = rho + H
    d = d_min + x_mu * (d_max - d_min)
    mu = np.where(d == 0.0, 1.0, NUMPY.div(H * H - rho * rho - d * d, 2.0 * r * d))
    return r, np.clip(mu, -1.0, 1.0)


def nominal_scattering_coordinates(shape: TableShape):
    """(r, μ, μ_s, ν, hits_ground) of the texel centres *without* the (μ, ν) band clamp.

    Outside cos(θ_v + θ_s) ≤ ν ≤ cos(θ_v − θ_s) these are no direction at all; they are
    where a texel lies in texture space, which is what a table resampled from another
    (the full grid's orders ≥ 2 from the coarse grid) needs: at these coordinates the
    coarse grid's filter gives a smooth extension of its values beyond the band, so the
    resampled table's own filter reproduces the coarse one everywhere, on the band's edge
    too. Sampled at the clamped ν instead, a texel outside the band holds a direction
    farther from the sun, and the forward-peaked second order of Martian dust came out
    9–17 % low 5° above the sun (issue 13).

    Parameters
    ----------
    shape : TableShape
        The tables' shape.

    Returns
    -------
    r, mu, mu_s, nu, hits_ground : ndarray
        As :func:`scattering_coordinates`, ν the axis's own value, each (n_r, n_μ, n_μs, n_ν).
    """
    n_r, n_mu, n_mu_s, n_nu = shape.scattering
    R0 = shape.bottom_radius
    u_r = (np.arange(n_r) + 0.5) / n_r
    u_mu = (np.arange(n_mu) + 0.5) / n_mu
    u_mu_s = (np.arange(n_mu_s) + 0.5) / n_mu_s
    u_nu = np.arange(n_nu) / (n_nu - 1)  # ν samples include both ends

    rho_lo, rho_hi = shape.rho_bounds
    rho = rho_lo + (rho_hi - rho_lo) * unit_range(u_r, n_r)
    r = np.sqrt(rho * rho + R0 * R0)
    mu, ground = mu_from_view_coord(shape, r[:, None], u_mu[None, :], n_mu)  # (n_r, n_μ)
    ground = ground[0]
    mu_s = mu_s_from_unit(shape, unit_range(u_mu_s, n_mu_s))
    nu = np.clip(nu_from_unit(u_nu), -1.0, 1.0)

    r4 = np.broadcast_to(r[:, None, None, None], (n_r, n_mu, n_mu_s, n_nu))
    mu4 = np.broadcast_to(mu[:, :, None, None], r4.shape)
    mu_s4 = np.broadcast_to(mu_s[None, None, :, None], r4.shape)
    nu4 = np.broadcast_to(nu[None, None, None, :], r4.shape)
    ground4 = np.broadcast_to(ground[None, :, None, None], r4.shape)
    return r4, mu4, mu_s4, nu4, ground4


def scattering_coordinates(shape: TableShape):
    """(r, μ, μ_s, ν, hits_ground) at every texel centre of the 4D tables.

    Bruneton's GetRMuMuSNuFromScatteringTextureFragCoord: the texel centres of
    :func:`nominal_scattering_coordinates` with ν clamped into its valid band.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.

    Returns
    -------
    r, mu, mu_s, nu, hits_ground : ndarray
        Radius [m], cosines of the view zenith, sun zenith and view–sun angles
        [unitless] and whether the ray hits the ground, each of shape
        (n_r, n_μ, n_μs, n_ν).
    """
    r4, mu4, mu_s4, nu4, ground4 = nominal_scattering_coordinates(shape)
    # ν is limited by μ and μ_s: cos(θ_v + θ_s) ≤ ν ≤ cos(θ_v − θ_s).
    s = np.sqrt((1.0 - mu4 ** 2) * (1.0 - mu_s4 ** 2))
    return r4, mu4, mu_s4, np.clip(nu4, mu4 * mu_s4 - s, mu4 * mu_s4 + s), ground4


# --- the sun's disc at the horizon -------------------------------------------------------

def sun_visibility(shape: TableShape, r, mu_s, sun_angular_radius: float):
    """Fraction of the sun's disc above the horizon seen from radius r.

    Bruneton's smoothstep approximation in GetTransmittanceToSun.

    Parameters
    ----------
    shape : TableShape
        The tables' shape (the ground radius).
    r : float or array_like
        Radius [m].
    mu_s : float or array_like
        Cosine of the sun zenith angle [unitless].
    sun_angular_radius : float
        Apparent angular radius of the sun's disc [rad].

    Returns
    -------
    ndarray
        The visible fraction in [0, 1].
    """
    sin_h = shape.bottom_radius / r
    cos_h = -np.sqrt(np.maximum(1.0 - sin_h * sin_h, 0.0))
    e = sin_h * sun_angular_radius
    x = np.clip((mu_s - cos_h + e) / (2.0 * e), 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


#: The smallest share of a ν texel interval, inside the band, that :func:`fit_nu_edge`
#: extrapolates over: closer to the edge the lookup reads mostly the inside texel anyway,
#: and a secant over a sliver would amplify the edge value's own error.
NU_EDGE_MIN_SHARE = 0.25


def fit_nu_edge(table, mu4, mu_s4, valid, fit):
    """The first texel beyond each end of the valid ν band, set so that the filter reads the
    band edge's own value on the edge.

    A texel outside the (μ, ν) band holds the light of the band's edge (the clamped ν: the
    view in the sun's vertical plane). The lookup on the edge, between the last texel
    inside (u_in) and that one (u_out), then blends the edge's value with the inside
    texel's: where the light changes much across the interval (ν texels 15° apart near the
    antisolar point, u = 1 − √(θ/π)), it missed the edge's value by the blend — the
    Martian second order 9 % low on the horizon 1° up, away from a 4° sun, where the
    texels themselves were within 2.7 %. Near the edge the light is linear in ν (ν − ν_edge
    ∝ ψ², ψ the azimuth from the sun's vertical plane, and the light is even in ψ), so the
    outside texel gets the line through the inside texel and the edge, evaluated at u_out
    (held ≥ 0; the secant over at least :data:`NU_EDGE_MIN_SHARE` of the interval).

    Parameters
    ----------
    table : ndarray
        (n_r, n_μ, n_μs, n_ν, L) values, any unit; the outside texels hold their band
        edge's value.
    mu4, mu_s4 : ndarray
        (n_r, n_μ, n_μs, n_ν) the texels' μ and μ_s [unitless].
    valid : ndarray of bool
        (n_r, n_μ, n_μs, n_ν): texels inside the band.
    fit : ndarray of bool
        (n_r, n_μ, n_μs, n_ν): the outside texels that may be replaced (holding their
        edge's value).

    Returns
    -------
    ndarray
        ``table`` with those texels replaced (in place).
    """
    n_nu = table.shape[3]
    u = np.arange(n_nu) / (n_nu - 1)
    th_v = np.arccos(np.clip(mu4[..., 0], -1.0, 1.0))
    th_s = np.arccos(np.clip(mu_s4[..., 0], -1.0, 1.0))
    th_far = np.minimum(th_v + th_s, 2.0 * np.pi - th_v - th_s)
    u_far, u_near = nu_unit(np.cos(th_far)), nu_unit(np.cos(np.abs(th_v - th_s)))
    has = valid.any(axis=-1)
    first = np.argmax(valid, axis=-1)
    last = n_nu - 1 - np.argmax(valid[..., ::-1], axis=-1)
    for k_in, step, u_edge in ((first, -1, u_far), (last, 1, u_near)):
        k_out = k_in + step
        ok = has & (k_out >= 0) & (k_out < n_nu)
        k_out = np.clip(k_out, 0, n_nu - 1)
        ok &= np.take_along_axis(fit, k_out[..., None], axis=-1)[..., 0]
        if not ok.any():
            continue
        r_in = np.take_along_axis(table, k_in[..., None, None], axis=3)[..., 0, :]
        r_edge = np.take_along_axis(table, k_out[..., None, None], axis=3)[..., 0, :]
        span = np.where(ok, u[k_out] - u[k_in], 1.0)
        share = np.clip((u_edge - u[k_in]) / span, NU_EDGE_MIN_SHARE, 1.0)
        value = np.maximum(r_in + (r_edge - r_in) / share[..., None], 0.0)
        idx = np.nonzero(ok)
        table[idx + (k_out[idx],)] = value[idx]
    return table
