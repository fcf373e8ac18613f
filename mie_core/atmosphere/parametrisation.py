"""Bruneton's parametrisation of the precomputed tables, written once for two back ends.

The functions here map the physical coordinates of a view ray — radius r [m], cosine of the
view zenith angle μ, cosine of the sun zenith angle μ_s, cosine of the view–sun angle ν —
to texture coordinates in [0, 1], following Bruneton's 2017 reference implementation
(``functions.glsl``, including the post-2020 μ_s mapping with no horizon clamp).

Each function takes an ``ops`` argument that supplies the arithmetic that plain operators
cannot express (square root, min/max, comparisons, selection). :data:`NUMPY` evaluates them
on arrays; :mod:`shader_nodes` passes an ops object whose values are shader-node sockets, so
the world node tree is built from exactly the same formulas as the numpy evaluator. Both back
ends use *safe* operations (square root of a negative is 0, division by 0 is 0), which is
what Blender's Math node does, so the two agree everywhere, also exactly at the horizon.

Units: radii and distances in metres; cosines and texture coordinates unitless.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


class NumpyOps:
    """The numpy back end: safe operations on float arrays.

    Colours are arrays whose last axis has 3 channels; ``textures`` maps an image name to an
    (H, W, 3) table sampled like Cycles' Image Texture node (see :mod:`mie_core.texture`).
    """

    def __init__(self, textures=None):
        self.textures = textures or {}

    @staticmethod
    def sqrt(x):
        return np.sqrt(np.maximum(x, 0.0))

    @staticmethod
    def div(a, b):
        b = np.asarray(b, dtype=float)
        safe = np.where(b == 0.0, 1.0, b)
        return np.where(b == 0.0, 0.0, np.asarray(a, dtype=float) / safe)

    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    floor = staticmethod(np.floor)

    @staticmethod
    def clamp(x, lo, hi):
        return np.minimum(np.maximum(x, lo), hi)

    @staticmethod
    def less(a, b):
        """1.0 where a < b, else 0.0."""
        return (np.asarray(a) < np.asarray(b)).astype(float)

    @staticmethod
    def select(cond, a, b):
        """a where cond (a 0/1 float) is 1, else b."""
        return np.where(np.asarray(cond) > 0.5, a, b)

    @staticmethod
    def arccos(x):
        return np.arccos(np.clip(x, -1.0, 1.0))

    # colours ------------------------------------------------------------------------------
    def texture(self, name, u, v):
        """Filtered lookup of image ``name`` at (u, v)."""
        from mie_core.texture import sample_bilinear

        return sample_bilinear(self.textures[name], u, v)

    @staticmethod
    def cscale(c, s):
        """Colour times scalar."""
        return c * (s[..., None] if isinstance(s, np.ndarray) else s)

    @staticmethod
    def cadd(a, b):
        return a + b

    @staticmethod
    def cblend(a, b, f):
        """a (1 − f) + b f, per channel."""
        f = f[..., None] if isinstance(f, np.ndarray) else f
        return a * (1.0 - f) + b * f

    @staticmethod
    def cmul(a, b):
        return a * b

    @staticmethod
    def cmuladd(a, b, c):
        """a · b + c, per channel."""
        return a * b + c

    @staticmethod
    def cdiv(a, b):
        """Per-channel a / b, 0 where b is 0 (Blender's Vector Math Divide)."""
        return NumpyOps.div(a, b)

    @staticmethod
    def cmin(a, value):
        return np.minimum(a, value)

    @staticmethod
    def cmax(a, value):
        return np.maximum(a, value)

    @staticmethod
    def constant_color(rgb):
        return np.asarray(rgb, float)

    @staticmethod
    def branch(cond, if_false, if_true):
        """Colour ``if_true`` where cond (0/1) is 1, else ``if_false``."""
        return np.where(np.asarray(cond)[..., None] > 0.5, if_true, if_false)


NUMPY = NumpyOps()


@dataclass(frozen=True)
class TableShape:
    """Sizes of the tables (texels) and the atmosphere bounds they are laid over.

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
        that band (:mod:`mie_core.settings`: ``observer_altitude_range``).
    mu_s_start : float
        Where the 4D tables' μ_s axis starts on the full axis's unit coordinate (0 = the
        whole range down to μ_s,min). A bake for a sun that stays high drops the full axis's
        texels below the sun's lowest elevation (:func:`crop_mu_s`); the texels it keeps are
        the full bake's own, so it holds the same values there.
    """

    bottom_radius: float
    top_radius: float
    mu_s_min: float
    transmittance: tuple[int, int]
    scattering: tuple[int, int, int, int]
    irradiance: tuple[int, int]
    rho_range: tuple[float, float] | None = None
    mu_s_start: float = 0.0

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
    """Map x in [0, 1] to the texture coordinate between the centres of the first and last
    texels of a table of ``size`` texels (Bruneton's GetTextureCoordFromUnitRange)."""
    return 0.5 / size + x * (1.0 - 1.0 / size)


def unit_range(u, size):
    """Inverse of :func:`tex_coord`."""
    return (u - 0.5 / size) / (1.0 - 1.0 / size)


def distance_to_top(shape: TableShape, r, mu, ops=NUMPY):
    """Distance [m] from radius r along a ray of cosine μ to the top of the atmosphere."""
    disc = r * r * (mu * mu - 1.0) + shape.top_radius ** 2
    return ops.maximum(-r * mu + ops.sqrt(disc), 0.0)


def distance_to_bottom(shape: TableShape, r, mu, ops=NUMPY):
    """Distance [m] from radius r along a ray of cosine μ to the ground sphere."""
    disc = r * r * (mu * mu - 1.0) + shape.bottom_radius ** 2
    return ops.maximum(-r * mu - ops.sqrt(disc), 0.0)


def ray_hits_ground(shape: TableShape, r, mu, ops=NUMPY):
    """1.0 where the ray (r, μ) hits the ground, else 0.0."""
    disc = r * r * (mu * mu - 1.0) + shape.bottom_radius ** 2
    return ops.less(mu, 0.0) * (1.0 - ops.less(disc, 0.0))


def transmittance_uv(shape: TableShape, r, mu, ops=NUMPY):
    """Texture coordinates (u over μ, v over r) of the transmittance table."""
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
    """
    n_r, n_mu, n_mu_s, _ = shape.scattering
    R0 = shape.bottom_radius
    rho = ops.sqrt(r * r - R0 * R0)
    rho_lo, rho_hi = shape.rho_bounds
    u_r = tex_coord(ops.clamp((rho - rho_lo) / (rho_hi - rho_lo), 0.0, 1.0), n_r)
    u_mu = view_mu_coord(shape, r, mu, hits_ground, n_mu, ops)
    u_mu_s = tex_coord(mu_s_unit(shape, mu_s, ops), n_mu_s)
    u_nu = (nu + 1.0) * 0.5
    return u_nu, u_mu_s, u_mu, u_r


def view_mu_coord(shape: TableShape, r, mu, hits_ground, n_mu: int, ops=NUMPY):
    """Texture coordinate over μ of a table with ``n_mu`` texels (half of them for rays that
    hit the ground, the lower half), for rays (r, μ) inside the atmosphere.

    The coordinate is the distance to the ray's end rescaled between its extremes (Bruneton
    2017, GetScatteringTextureUvwzFromRMuMuSNu): dense near the horizon, where the sky
    changes fastest, and each half maps onto its own texel centres, so the filter never
    blends a ground ray with a sky ray.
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
    # Ray to the top of the atmosphere: d in [R1 − r, ρ + H].
    d_sky = -r_mu + ops.sqrt(disc + H * H)
    d_min_s = R1 - r
    x_s = ops.div(d_sky - d_min_s, rho + H - d_min_s)
    u_mu_sky = 0.5 + 0.5 * tex_coord(x_s, n_mu / 2)
    return ops.select(hits_ground, u_mu_ground, u_mu_sky)


def mu_from_view_coord(shape: TableShape, r, u_mu, n_mu: int):
    """Inverse of :func:`view_mu_coord` (numpy): (μ, hits_ground) at coordinates ``u_mu``
    for observers at radius ``r`` [m] (broadcast together)."""
    R0, R1, H = shape.bottom_radius, shape.top_radius, shape.horizon_length
    r, u_mu = np.broadcast_arrays(np.asarray(r, float), np.asarray(u_mu, float))
    rho = np.sqrt(np.maximum(r * r - R0 * R0, 0.0))
    ground = u_mu < 0.5
    # Ground half: d from r − R0 to ρ.
    d_min, d_max = r - R0, rho
    d = d_min + (d_max - d_min) * unit_range(np.abs(1.0 - 2.0 * u_mu), n_mu / 2)
    mu_g = np.where(d == 0.0, -1.0, NUMPY.div(-(rho * rho + d * d), 2.0 * r * d))
    # Sky half: d from R1 − r to ρ + H.
    d_min, d_max = R1 - r, rho + H
    d = d_min + (d_max - d_min) * unit_range(np.abs(2.0 * u_mu - 1.0), n_mu / 2)
    mu_s = np.where(d == 0.0, 1.0, NUMPY.div(H * H - rho * rho - d * d, 2.0 * r * d))
    return np.clip(np.where(ground, mu_g, mu_s), -1.0, 1.0), ground


def mu_s_unit(shape: TableShape, mu_s, ops=NUMPY):
    """The sun-zenith cosine μ_s mapped to [0, 1]: the distance to the top from the ground
    along μ_s, rescaled so that μ_s,min maps to 0 (Bruneton's reference mapping since 2020,
    without a horizon clamp); on a cropped axis (``shape.mu_s_start`` > 0) the part from
    there to 1, suns below it clamped to 0."""
    R0, R1 = shape.bottom_radius, shape.top_radius
    d = distance_to_top(shape, R0, mu_s, ops)
    d_min, d_max = R1 - R0, shape.horizon_length
    a = (d - d_min) / (d_max - d_min)
    D = float(distance_to_top(shape, R0, shape.mu_s_min))
    A = (D - d_min) / (d_max - d_min)
    x = ops.div(ops.maximum(1.0 - a / A, 0.0), 1.0 + a)
    x0 = shape.mu_s_start
    if x0 == 0.0:
        return x
    return ops.maximum((x - x0) * (1.0 / (1.0 - x0)), 0.0)


def mu_s_from_unit(shape: TableShape, x):
    """Inverse of :func:`mu_s_unit` (numpy) for x in [0, 1]."""
    R0, R1, H = shape.bottom_radius, shape.top_radius, shape.horizon_length
    x = shape.mu_s_start + np.asarray(x, float) * (1.0 - shape.mu_s_start)
    d_min, d_max = R1 - R0, H
    D = float(distance_to_top(shape, R0, shape.mu_s_min))
    A = (D - d_min) / (d_max - d_min)
    a = (A - x * A) / (1.0 + x * A)
    d = d_min + np.minimum(a, A) * (d_max - d_min)
    return np.clip(np.where(d == 0.0, 1.0, (H * H - d * d) / (2.0 * R0 * d)), -1.0, 1.0)


def crop_mu_s(shape: TableShape, mu_s_lo: float, n_mu_s: int) -> tuple[float, int]:
    """(mu_s_start, texels) of a μ_s axis of ``n_mu_s`` texels over the whole range (that
    of ``shape`` with ``mu_s_start`` 0) cropped to cover suns of zenith cosine ≥ ``mu_s_lo``:
    the full axis's texels from the last one at or below ``mu_s_lo`` up, at least 2."""
    full = replace(shape, mu_s_start=0.0)
    x = float(mu_s_unit(full, np.asarray(mu_s_lo, float)))
    k = min(int(np.floor(x * (n_mu_s - 1) + 1e-9)), n_mu_s - 2)
    return k / (n_mu_s - 1), n_mu_s - k


def rayleigh_phase(nu, ops=NUMPY):
    """Rayleigh phase function 3/(16π)(1 + ν²) [1/sr] (depolarisation is folded into the
    tables where it matters)."""
    return 3.0 / (16.0 * np.pi) * (1.0 + nu * nu)


def packed_scattering_coords(shape: TableShape, uvwz, ops=NUMPY):
    """Where a 4D lookup falls in the 2D-packed scattering image.

    The 4D table (r, μ, μ_s, ν) is stored as a 2D image of ν·μ_s columns (ν-major) by
    r·μ rows (r-major): tile (i_ν, i_r) holds the μ_s × μ slice. Texel-centred coordinates
    keep bilinear filtering inside a tile, so the image filter interpolates μ_s and μ and
    the caller blends two ν tiles and two r tiles by hand (four lookups).

    Returns ``(u0, u1, f_nu, v0, v1, f_r)``: image u for the lower/upper ν tile and the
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
