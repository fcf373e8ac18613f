"""The run-time sky, written once for the numpy evaluator and the world shader.

:func:`sky_radiance` is what the world shader computes: the formulas of
:mod:`mie_core.atmosphere.parametrisation` plus texture lookups, through an ``ops`` back end. With
:class:`mie_core.ops.NumpyOps` (as :func:`sky_rgb` uses it) it is the numpy evaluator,
the reference the renders are tested against; :mod:`shader_nodes` runs the same function
with a back end whose values are shader-node sockets. Texture filtering is the one part
done differently (Cycles' Image Texture nodes vs :mod:`mie_core.lut.texture`, which reproduces
them).

Directions are unit vectors in the observer's frame (x east, y north, z up; Blender's world
axes). Radiance is in Blender RGB units (see :mod:`mie_core.color.spectrum`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere.parametrisation import TableShape
from mie_core.errors import MieSkyError
from mie_core.frames import direction_from_angles  # noqa: F401  (its home; kept importable here)
from mie_core.lut.bundle import Bundle
from mie_core.lut.texture import axis_index, blend_r_slices, cubic_stencil
from mie_core.ops import NumpyOps

#: Ground modes of :func:`sky_radiance`: "lit" shades rays that hit the planet with the sun
#: and sky light reflected by a Lambertian ground of the preset's albedo; "transparent" gives
#: them the light scattered between the observer and the ground only (for scenes with their
#: own terrain).
GROUND_MODES = ("lit", "transparent")


@dataclass(frozen=True)
class SkyModel:
    """The constants of a bundle that the run-time formulas need."""

    shape: TableShape
    particles: tuple  # (single image name, phase image name, theta samples) per particle
    ground_albedo: float
    sun_rgb: tuple  # RGB solar irradiance at the top of the atmosphere [Blender W/m²]
    sun_angular_radius: float

    def table_names(self) -> list[str]:
        """The bundle images the run-time sky reads."""
        names = ["scattering", "transmittance", "irradiance"]
        for single, phase, _ in self.particles:
            names += [single, phase]
        return names

    @classmethod
    def from_bundle(cls, bundle: Bundle) -> "SkyModel":
        m = bundle.metadata
        particles = tuple((p["single"], p["phase"], bundle.image(p["phase"]).shape[1])
                          for p in m.get("particles", []))
        return cls(bundle_shape(bundle), particles, float(m.get("ground_albedo", 0.0)),
                   tuple(m["sun_rgb"]), float(m["sun_angular_radius"]))


def bundle_shape(bundle: Bundle) -> TableShape:
    """The :class:`TableShape` recorded in a bundle's metadata.

    Parameters
    ----------
    bundle : Bundle
        A loaded LUT bundle.

    Returns
    -------
    TableShape
        Radii [m], μ_s range, table sizes.
    """
    return TableShape.from_dict(bundle.metadata["shape"])


def observer_radius(shape: TableShape, altitude: float) -> float:
    """Radius of an observer above the ground (any height ≥ 0; above the top of the atmosphere
    the sky is seen from space).

    Parameters
    ----------
    shape : TableShape
        The tables' shape (the planet's radius).
    altitude : float
        Observer altitude above the ground [m].

    Returns
    -------
    float
        Radius [m].
    """
    if not np.isfinite(altitude) or altitude < 0:
        raise MieSkyError(f"observer altitude {altitude!r} m: allowed a finite height >= 0 m")
    return shape.bottom_radius + float(altitude)


def lookup_4d(ops, shape: TableShape, name: str, r, mu, mu_s, nu, hits,
              log_cubic: bool = False):
    """A 2D-packed 4D table at rays (r, μ, μ_s, ν): four filtered lookups blended in ν and r
    (see :func:`mie_core.atmosphere.parametrisation.packed_scattering_coords`).

    With ``log_cubic`` (numpy only: ``ops`` must have ``cblend_log_cubic``) the four μ_s
    texels around the sun, and the four r slices around the observer, are blended by the
    monotone cubic of the log (:func:`mie_core.lut.texture.log_cubic_blend`; for one
    observer the r slices texel by texel first, into one slice kept in ``ops``: 8 lookups
    instead of 4, fewer on a μ_s texel).
    μ_s: the twilight sky falls exponentially, and ever faster, as the sun sinks, and the
    image filter's linear blend overestimated it between the texels (Earth's zenith 5.5°
    after sunset +23 %, 60° away from the sun +52 %, against the direct single-scattering
    integral; this −0.3 % and −3 %). r: the light falls exponentially with altitude too,
    and Bruneton's r axis (uniform in ρ = √(r² − R²)) spaces its texels ever wider upwards
    (earth-clear's production tier: 0, 0.36, 1.4, 3.2 … 8.9, 12.9 … km): against the same integral,
    single scattering from 10 / 20 / 40 km linear +1.4 / +4.5 / +10 % (Earth), +0.4 / +5.2
    / +68 % (Mars); this within 0.4 % (Earth) and 0.6 / 0.4 / 2.8 % (Mars) (issue 13;
    linear below the top slice: :func:`mie_core.lut.texture.blend_r_slices`). The
    sky view's images and the spectral reference are made this way; the 4D node and OSL
    worlds keep the filter's linear blends.

    Parameters
    ----------
    ops : Ops
        The arithmetic back end.
    shape : TableShape
        The tables' shape.
    name : str
        The image's name in the bundle.
    r : ops value
        Radius [m].
    mu, mu_s, nu : ops value
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].
    hits : ops value
        1 where the ray hits the ground, else 0.
    log_cubic : bool, optional
        Blend μ_s and r by the monotone cubic of the log (numpy only).

    Returns
    -------
    ops colour
        The table's RGB value (radiance per unit phase function, Blender units).
    """
    uvwz = geo.scattering_uvwz(shape, r, mu, mu_s, nu, hits, ops)
    if not log_cubic:
        return _lookup_packed(ops, shape, name, uvwz)
    if not hasattr(ops, "cblend_log_cubic"):
        raise MieSkyError(f"{type(ops).__name__} has no log-cubic blend: "
                          "log_cubic needs the numpy back end")
    u_nu, u_mu_s, u_mu, u_r = uvwz
    u0, u1, f_nu, _, _, _ = geo.packed_scattering_coords(shape, uvwz, ops)
    n_r, n_mu, n_mu_s, n_nu = shape.scattering

    def r_slice(image, i_r, rows):
        """The μ_s cubic on r slice ``i_r`` of ``image`` (``rows`` slices; two ν tiles per
        μ_s texel)."""
        v = (i_r + u_mu) / rows

        def at(c):
            du = (c - u_mu_s) / n_nu
            return ops.cblend(ops.texture(image, u0 + du, v), ops.texture(image, u1 + du, v),
                              f_nu)
        coords, f = cubic_stencil(u_mu_s, n_mu_s)
        if not np.any(f):
            return at(coords[1])
        return ops.cblend_log_cubic(*[at(c) for c in coords], f)

    i_r, f_r = axis_index(u_r, n_r)
    if not np.any(f_r):
        return r_slice(name, i_r, n_r)
    if np.ndim(f_r) == 0 and hasattr(ops, "textures"):
        # One observer (the sky view, sky_rgb): its four slices blended texel by texel
        # once, then filtered as one slice — a quarter of the lookups, and within 0.01 % of
        # blending the four slices' filtered values (the direct integral's error at 0.5–40
        # km unchanged).
        return r_slice(_observer_slice(ops, shape, name, int(i_r), float(f_r)), 0, 1)
    return blend_r_slices([r_slice(name, np.clip(i_r + k, 0, n_r - 1), n_r)
                           for k in (-1, 0, 1, 2)], i_r, f_r, n_r)


def _observer_slice(ops, shape: TableShape, name: str, i_r: int, f_r: float) -> str:
    """The name of the one-slice image of 4D table ``name`` at r weight ``f_r`` above
    slice ``i_r``: the four slices around blended by :func:`~mie_core.lut.texture
    .blend_r_slices`, texel by texel, made once per observer and kept in ``ops.textures``."""
    key = f"{name}@r{i_r}+{f_r!r}"
    if key not in ops.textures:
        n_r, n_mu = shape.scattering[:2]
        image = np.asarray(ops.textures[name])
        slices = [image[k * n_mu:(k + 1) * n_mu] for k in np.clip(i_r + np.arange(-1, 3), 0, n_r - 1)]
        grid = slices[0].shape[:2]
        ops.textures[key] = blend_r_slices(slices, np.full(grid, i_r), np.full(grid, f_r), n_r)
    return key


def _lookup_packed(ops, shape: TableShape, name: str, uvwz):
    """:func:`lookup_4d` (linear) at texture coordinates ``uvwz``."""
    u0, u1, f_nu, v0, v1, f_r = geo.packed_scattering_coords(shape, uvwz, ops)

    blend = ops.cblend

    # An observer exactly on an r slice (e.g. on the ground) needs that slice only: with a
    # constant radius the blend weight is a number, and two lookups suffice.
    if isinstance(f_r, (int, float)) and f_r in (0.0, 1.0):
        v = v0 if f_r == 0.0 else v1
        return blend(ops.texture(name, u0, v), ops.texture(name, u1, v), f_nu)
    lo = blend(ops.texture(name, u0, v0), ops.texture(name, u1, v0), f_nu)
    hi = blend(ops.texture(name, u0, v1), ops.texture(name, u1, v1), f_nu)
    return blend(lo, hi, f_r)


def transmittance_to_top(ops, shape: TableShape, r, mu):
    """RGB transmittance from (r, μ) to the top of the atmosphere (table lookup).

    Parameters
    ----------
    ops : Ops
        The arithmetic back end.
    shape : TableShape
        The tables' shape.
    r : ops value
        Radius [m].
    mu : ops value
        Cosine of the view zenith angle [unitless].

    Returns
    -------
    ops colour
        Transmittance [unitless].
    """
    u, v = geo.transmittance_uv(shape, r, mu, ops)
    return ops.texture("transmittance", u, v)


def sky_radiance(model: SkyModel, ops, r: float, mu, mu_s, nu, ground: str = "lit",
                 log_cubic: bool = False):
    """Radiance arriving at an observer from view rays.

    Molecular and multiple scattering × Rayleigh phase, each particle constituent's single
    scattering × its tabulated phase function, and for rays that hit the planet
    (``ground="lit"``) the light reflected by the ground. An observer above the atmosphere is
    moved along each ray to where it enters the atmosphere (Bruneton's GetSkyRadiance); rays
    that miss the atmosphere get 0.

    Parameters
    ----------
    model : SkyModel
        The bundle's tables and constants.
    ops : Ops
        The arithmetic back end.
    r : float
        Observer radius [m] (a number).
    mu, mu_s, nu : ops value
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].
    ground : str, optional
        One of :data:`GROUND_MODES`.
    log_cubic : bool, optional
        Blend the 4D tables' μ_s texels and r slices by the monotone cubic of the log
        (numpy only; see :func:`lookup_4d`).

    Returns
    -------
    ops colour
        RGB radiance (Blender units), without the sun's disc.
    """
    if ground not in GROUND_MODES:
        raise MieSkyError(f"ground mode {ground!r}: allowed {', '.join(GROUND_MODES)}")
    shape = model.shape
    R1 = shape.top_radius
    visible = 1.0
    if r > R1:
        r_mu = r * mu
        disc = r_mu * r_mu - r * r + R1 * R1
        d_in = -r_mu - ops.sqrt(disc)
        visible = (1.0 - ops.less(disc, 0.0)) * (1.0 - ops.less(d_in, 0.0))
        d_in = ops.maximum(d_in, 0.0)
        mu = ops.clamp(ops.div(r_mu + d_in, R1), -1.0, 1.0)
        mu_s = ops.clamp(ops.div(r * mu_s + d_in * nu, R1), -1.0, 1.0)
        r = R1
    hits = geo.ray_hits_ground(shape, r, mu, ops)
    color = _inscatter(model, ops, r, mu, mu_s, nu, hits, log_cubic)
    if ground == "lit" and model.ground_albedo > 0:
        ground_color = ops.cadd(color, ground_light(model, ops, r, mu, mu_s, nu))
        # Only rays that hit the planet need the ground's light; the node back end makes this
        # a Mix Shader, whose unused branch Cycles does not evaluate.
        color = ops.branch(hits, color, ground_color)
    return ops.cscale(color, visible) if not isinstance(visible, float) else color


def ground_light(model: SkyModel, ops, r, mu, mu_s, nu):
    """Light reflected by the Lambertian ground where the rays (r, μ) hit it, as it reaches the
    observer: (sun + sky irradiance at the ground point) × albedo/π × the transmittance
    observer → ground (Bruneton's GetSkyRadiance… ground shading in his demo).

    Parameters
    ----------
    model : SkyModel
        The bundle's tables and constants.
    ops : Ops
        The arithmetic back end.
    r : ops value
        Observer radius [m].
    mu, mu_s, nu : ops value
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].

    Returns
    -------
    ops colour
        RGB radiance (Blender units); meaningful where the rays hit the ground.
    """
    from mie_core.atmosphere.parametrisation import irradiance_uv

    shape = model.shape
    R0 = shape.bottom_radius
    d = geo.distance_to_bottom(shape, r, mu, ops)
    mu_s_g = ops.clamp(ops.div(r * mu_s + d * nu, R0), -1.0, 1.0)
    mu_g = ops.clamp(ops.div(r * mu + d, R0), -1.0, 1.0)
    # Transmittance observer → ground from the reversed rays (Bruneton's GetTransmittance).
    t_view = ops.cmin(ops.cdiv(transmittance_to_top(ops, shape, R0, -1.0 * mu_g),
                               transmittance_to_top(ops, shape, r, -1.0 * mu)), 1.0)
    sun = ops.cscale(ops.cmul(ops.constant_color(model.sun_rgb),
                              transmittance_to_top(ops, shape, R0, mu_s_g)),
                     ops.maximum(mu_s_g, 0.0))
    u, v = irradiance_uv(shape, R0, mu_s_g, ops)
    light = ops.cadd(sun, ops.texture("irradiance", u, v))
    return ops.cscale(ops.cmul(t_view, light), model.ground_albedo / np.pi)


def particle_phase(ops, phase: str, samples: int, theta):
    """A particle constituent's RGB phase function from its 1 × ``samples`` table over [0, π]
    (full angular resolution).

    Parameters
    ----------
    ops : Ops
        The arithmetic back end.
    phase : str
        The phase image's name in the bundle.
    samples : int
        The table's width.
    theta : ops value
        Scattering angle [rad].

    Returns
    -------
    ops colour
        Phase function [1/sr].
    """
    return ops.texture(phase, geo.tex_coord(theta / np.pi, samples), 0.5)


def _inscatter(model: SkyModel, ops, r, mu, mu_s, nu, hits, log_cubic=False):
    """Light scattered towards an observer at r along (μ, μ_s, ν), up to the ray's end."""
    shape = model.shape
    color = ops.cscale(lookup_4d(ops, shape, "scattering", r, mu, mu_s, nu, hits,
                                 log_cubic), geo.rayleigh_phase(nu, ops))
    if model.particles:
        theta = ops.arccos(nu)
        for single, phase, samples in model.particles:
            p = particle_phase(ops, phase, samples, theta)
            color = ops.cadd(color, ops.cmul(
                lookup_4d(ops, shape, single, r, mu, mu_s, nu, hits, log_cubic), p))
    return color


def aerial_perspective(model: SkyModel, ops, r: float, mu, mu_s, nu, d):
    """(in-scattered radiance, transmittance) between an observer inside the atmosphere and the
    point at distance ``d`` along the view ray: Bruneton's GetSkyRadianceToPoint, the
    difference of two table lookups, S(x) − T(x, p) S(p), and the ratio of two transmittance
    lookups.

    Parameters
    ----------
    model : SkyModel
        The bundle's tables and constants.
    ops : Ops
        The arithmetic back end.
    r : float
        Observer radius [m] (a number).
    mu, mu_s, nu : ops value
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].
    d : ops value
        Distance to the point [m].

    Returns
    -------
    tuple of ops colour
        RGB in-scattered radiance (Blender units) and transmittance [unitless].
    """
    shape = model.shape
    R0, R1 = shape.bottom_radius, shape.top_radius
    r = min(r, R1)
    hits = geo.ray_hits_ground(shape, r, mu, ops)
    r_p = ops.clamp(ops.sqrt(d * d + 2.0 * r * mu * d + r * r), R0, R1)
    mu_p = ops.clamp(ops.div(r * mu + d, r_p), -1.0, 1.0)
    mu_s_p = ops.clamp(ops.div(r * mu_s + d * nu, r_p), -1.0, 1.0)
    t_sky = ops.cdiv(transmittance_to_top(ops, shape, r, mu),
                     transmittance_to_top(ops, shape, r_p, mu_p))
    t_ground = ops.cdiv(transmittance_to_top(ops, shape, r_p, -1.0 * mu_p),
                        transmittance_to_top(ops, shape, r, -1.0 * mu))
    t = ops.cmin(ops.cadd(ops.cscale(t_ground, hits), ops.cscale(t_sky, 1.0 - hits)), 1.0)
    s0 = _inscatter(model, ops, r, mu, mu_s, nu, hits)
    s1 = _inscatter(model, ops, r_p, mu_p, mu_s_p, nu, hits)
    inscatter = ops.cmax(ops.cadd(s0, ops.cscale(ops.cmul(t, s1), -1.0)), 0.0)
    return inscatter, t


def radiance_to_point_rgb(bundle: Bundle, view_dirs, distance, sun_dir, altitude: float = 0.0):
    """(in-scattered radiance, transmittance) between the observer and points along view rays: a
    surface of radiance L there is seen as L × transmittance + in-scattered radiance (aerial
    perspective).

    Parameters
    ----------
    bundle : Bundle
        A loaded LUT bundle.
    view_dirs : array_like, shape (..., 3)
        Unit view directions (x east, y north, z up).
    distance : array_like
        Distance to the points [m].
    sun_dir : array_like, shape (3,)
        Unit direction towards the sun.
    altitude : float, optional
        Observer altitude above the ground [m].

    Returns
    -------
    tuple of ndarray, shape (..., 3) each
        RGB in-scattered radiance (Blender units) and transmittance [unitless].
    """
    model, ops, r, mu, mu_s, nu = _rays(bundle, view_dirs, sun_dir, altitude)
    d = np.broadcast_to(np.asarray(distance, float), mu.shape)
    return aerial_perspective(model, ops, r, mu, mu_s, nu, d)


def _rays(bundle: Bundle, view_dirs, sun_dir, altitude):
    """The model, a numpy back end on the bundle's tables, and (r, μ, μ_s, ν) of the rays."""
    model = SkyModel.from_bundle(bundle)
    ops = NumpyOps({n: bundle.image(n) for n in model.table_names()})
    v = np.asarray(view_dirs, float)
    s = np.asarray(sun_dir, float)
    mu = v[..., 2]
    return (model, ops, observer_radius(model.shape, altitude), mu, np.full_like(mu, s[2]),
            np.clip(v @ s, -1.0, 1.0))


def sky_rgb(bundle: Bundle, view_dirs, sun_dir, altitude: float = 0.0,
            ground: str = "lit", log_cubic: bool = False) -> np.ndarray:
    """Sky radiance (RGB, Blender units) seen along ``view_dirs`` (..., 3).

    Parameters
    ----------
    bundle : Bundle
        A loaded LUT bundle.
    view_dirs : array_like, shape (..., 3)
        Unit view directions (x east, y north, z up).
    sun_dir : array_like, shape (3,)
        Unit direction towards the sun.
    altitude : float
        Observer altitude above the ground [m].
    ground : str
        One of :data:`GROUND_MODES`.
    log_cubic : bool
        Blend the μ_s texels and r slices by the monotone cubic of the log, as the sky
        view's images are made (see :func:`lookup_4d`); False: linearly, as the 4D node
        world does.

    Returns
    -------
    ndarray, shape (..., 3)
        Radiance without the sun's disc (the sun is a lamp).
    """
    model, ops, r, mu, mu_s, nu = _rays(bundle, view_dirs, sun_dir, altitude)
    return sky_radiance(model, ops, r, mu, mu_s, nu, ground, log_cubic)


def sun_irradiance_rgb(bundle: Bundle, sun_dir, altitude: float = 0.0) -> np.ndarray:
    """RGB irradiance of the sun's disc on a surface facing the sun at the observer: the solar
    irradiance times the transmittance to the top of the atmosphere and the fraction of the
    disc above the horizon. This is the Sun lamp's colour × strength.

    Parameters
    ----------
    bundle : Bundle
        A loaded LUT bundle.
    sun_dir : array_like, shape (3,)
        Unit direction towards the sun.
    altitude : float, optional
        Observer altitude above the ground [m].

    Returns
    -------
    ndarray, shape (3,)
        Irradiance [Blender W/m²].
    """
    from mie_core.atmosphere.parametrisation import sun_visibility

    model = SkyModel.from_bundle(bundle)
    shape = model.shape
    r = observer_radius(shape, altitude)
    mu_s = float(np.clip(np.asarray(sun_dir, float)[2], -1.0, 1.0))
    ops = NumpyOps({"transmittance": bundle.image("transmittance")})
    # Above the atmosphere only the planet's shadow matters (grazing paths through the
    # atmosphere from space are not attenuated here).
    t = 1.0 if r > shape.top_radius else transmittance_to_top(ops, shape, r, np.array(mu_s))
    return np.asarray(model.sun_rgb) * t * float(sun_visibility(shape, r, mu_s,
                                                                 model.sun_angular_radius))

