"""Bruneton's precomputed atmospheric scattering, in numpy: optical length and single
scattering.

The tables follow Bruneton's 2017 reimplementation (``functions.glsl``): the same texture
parametrisation (:mod:`mie_core.atmosphere.parametrisation`), the same integrals. Two choices differ and make
the spectral bake cheaper without changing the result:

- The transmittance table stores the *optical length* ∫ρ_c ds [m] of each constituent c
  instead of the transmittance, because that does not depend on the wavelength: one
  geometric pass serves all N wavelengths, and T(λ) = exp(−Σ_c β_ext,c(λ) ∫ρ_c ds).
- Along a single-scattering ray the optical length from the observer to each sample point is
  accumulated along the ray itself (segment by segment, the log mean of each segment's
  end densities: :func:`log_mean`) rather than taken as a ratio of two table lookups; only
  the path to the sun uses the table.

Units: lengths in metres, β in 1/m, solar irradiance in W·m⁻²·nm⁻¹, radiance in
W·m⁻²·sr⁻¹·nm⁻¹ (before the phase function is applied: the tables hold radiance per unit
phase function, Bruneton's convention).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere.parametrisation import (TableShape, scattering_coordinates, sun_visibility,
                                                 transmittance_r_mu)
from mie_core.atmosphere.settings import BakeSettings
from mie_core.atmosphere.spec import AtmosphereSpec
from mie_core.atmosphere.workers import run_chunks
from mie_core.color.spectrum import solar_irradiance
from mie_core.lut.texture import sample_bilinear
from mie_core.ops import NUMPY
from mie_core.optics.base import ConstituentOptics, theta_grid
from mie_core.optics.registry import compute_optics


@dataclass(frozen=True)
class AtmosphereOptics:
    """Everything the precompute needs: geometry, spectra and each constituent's optics.

    ``optics[c].beta_*`` already include the constituent's ``amount``; ``densities[c]`` is
    its ρ(h) with h [m] above the ground.

    Attributes
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    shape : TableShape
        The tables' shape.
    wavelengths_nm : ndarray
        The bake's wavelengths [nm], (L,).
    solar : ndarray
        Solar spectral irradiance at the planet per wavelength [W·m⁻²·nm⁻¹], (L,).
    optics : tuple of ConstituentOptics
        Each constituent's optics, ``amount`` included.
    """

    spec: AtmosphereSpec
    shape: TableShape
    wavelengths_nm: np.ndarray
    solar: np.ndarray  # W·m⁻²·nm⁻¹ at the planet, per wavelength
    optics: tuple[ConstituentOptics, ...]

    @property
    def densities(self):
        return tuple(c.density for c in self.spec.constituents)

    @property
    def particles(self) -> tuple[ConstituentOptics, ...]:
        """The particle (non-molecular) constituents that scatter at all: each keeps its own
        single-scattering table. Pure absorbers such as ozone need none."""
        return tuple(o for o in self.optics if not o.molecular and np.any(o.beta_sca > 0))

    @property
    def beta_ext(self) -> np.ndarray:
        """(C, L) extinction coefficients [1/m] at density 1."""
        return np.array([o.beta_ext for o in self.optics])


def sun_elevation_margin(bottom_radius: float, top_radius: float) -> float:
    """Sun elevations below the scene's lowest that a bake narrowed to it still covers.

    Along a ray through the atmosphere the local vertical turns by up to the angle the ray
    subtends at the planet's centre, H / R0 for a ray from the ground (H the distance to the
    top along the horizon); multiple scattering gathers light along rays from every point,
    up to twice that (Earth 15.8°, Mars 28°).

    Parameters
    ----------
    bottom_radius : float
        Ground radius R0 [m].
    top_radius : float
        Radius of the top of the atmosphere [m].

    Returns
    -------
    float
        The margin [rad].
    """
    horizon = np.sqrt(top_radius ** 2 - bottom_radius ** 2)
    return float(2.0 * np.arctan(horizon / bottom_radius))


def table_shape(spec: AtmosphereSpec, settings: BakeSettings) -> TableShape:
    """The :class:`TableShape` of a bake of ``spec`` with ``settings``.

    Narrowed to the scene's observer altitudes and sun elevations where the settings say so:
    the r axis to a band of ρ, the μ_s axis cropped to the full axis's texels that the sun's
    lowest elevation, less :func:`sun_elevation_margin`, needs.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings (table sizes, observer altitude range, lowest sun elevation).

    Returns
    -------
    TableShape
        Radii [m], μ_s range, table sizes.
    """
    p = spec.planet
    mu_s_min = float(np.cos(p.max_sun_zenith))
    rho_range = None
    if settings.observer_altitude_range is not None:
        lo, hi = (min(max(h, 0.0), p.top_radius - p.bottom_radius)
                  for h in settings.observer_altitude_range)
        rho_lo, rho_hi = (float(np.sqrt((p.bottom_radius + h) ** 2 - p.bottom_radius ** 2))
                          for h in (lo, hi))
        if rho_hi - rho_lo < 1.0:  # a camera at one height: a band 1 m wide around it
            rho_hi = rho_lo + 1.0
        rho_range = (rho_lo, rho_hi)
    shape = TableShape(p.bottom_radius, p.top_radius, mu_s_min,
                       tuple(settings.transmittance_size), tuple(settings.scattering_size),
                       tuple(settings.irradiance_size), rho_range,
                       mu_s_horizon_weight=float(settings.mu_s_horizon_weight))
    if settings.min_sun_elevation is not None:
        lowest = settings.min_sun_elevation - sun_elevation_margin(p.bottom_radius, p.top_radius)
        if np.sin(lowest) > mu_s_min:
            n_r, n_mu, n_mu_s, n_nu = shape.scattering
            start, n = geo.crop_mu_s(shape, float(np.sin(lowest)), n_mu_s)
            shape = dataclasses.replace(shape, scattering=(n_r, n_mu, n, n_nu), mu_s_start=start)
    return shape


def build_optics(spec: AtmosphereSpec, settings: BakeSettings, optics=None) -> AtmosphereOptics:
    """Evaluate each constituent's optics model at the bake's wavelengths.

    Or use the given ``optics``, e.g. from the stage cache.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings (wavelengths, θ samples, table sizes).
    optics : sequence of ConstituentOptics, optional
        Precomputed optics to use instead of evaluating the models.

    Returns
    -------
    AtmosphereOptics
        Geometry, spectra and each constituent's optics (``amount`` included).
    """
    lam_nm = np.asarray(settings.wavelengths_nm, float)
    solar = solar_irradiance(spec.planet.solar_irradiance, lam_nm, spec.planet.sun_distance_au)
    if optics is not None:
        return AtmosphereOptics(spec, table_shape(spec, settings), lam_nm, solar, tuple(optics))
    theta = theta_grid(settings.theta_samples)
    optics = []
    for c in spec.constituents:
        o = compute_optics(c.name, c.model, c.params, lam_nm * 1e-9, theta)
        optics.append(ConstituentOptics(o.name, o.wavelengths, o.beta_sca * c.amount,
                                        o.beta_abs * c.amount, o.theta, o.phase, o.molecular))
    return AtmosphereOptics(spec, table_shape(spec, settings), lam_nm, solar, tuple(optics))


# --- transmittance (optical length) --------------------------------------------------------

def optical_length_to_top(shape: TableShape, densities, r, mu, steps: int) -> np.ndarray:
    """∫ρ_c ds from (r, μ) to the top of the atmosphere.

    Trapezoid rule with ``steps`` intervals (Bruneton's
    ComputeOpticalLengthToTopAtmosphereBoundary).

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    densities : sequence of callable
        Each constituent's density profile ρ_c(h), h [m] above the ground.
    r : array_like
        Radius [m].
    mu : array_like
        Cosine of the view zenith angle [unitless].
    steps : int
        Number of trapezoid intervals.

    Returns
    -------
    ndarray
        Optical length of each constituent [m], shape r.shape + (C,).
    """
    r = np.asarray(r, float)[..., None]
    mu = np.asarray(mu, float)[..., None]
    d = geo.distance_to_top(shape, r, mu)
    t = np.linspace(0.0, 1.0, steps + 1)
    w = np.full(steps + 1, 1.0)
    w[[0, -1]] = 0.5
    di = d * t
    ri = np.sqrt(di * di + 2.0 * r * mu * di + r * r)
    h = ri - shape.bottom_radius
    return np.stack([(rho(h) * w).sum(-1) * d[..., 0] / steps for rho in densities], axis=-1)


def compute_optical_length_table(atm: AtmosphereOptics, steps: int) -> np.ndarray:
    """Transmittance table as optical lengths.

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's geometry and densities.
    steps : int
        Number of trapezoid intervals per ray.

    Returns
    -------
    ndarray
        Optical lengths [m], shape (height, width, C).
    """
    width, height = atm.shape.transmittance
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    r, mu = transmittance_r_mu(atm.shape, u[None, :], v[:, None])
    out = np.empty((height, width, len(atm.densities)))
    rows = max(1, 2_000_000 // (width * (steps + 1)))  # bounded memory at any table size
    for i in range(0, height, rows):
        out[i:i + rows] = optical_length_to_top(atm.shape, atm.densities, r[i:i + rows],
                                                mu[i:i + rows], steps)
    return out


def transmittance_from_optical_length(optical_length: np.ndarray, beta_ext: np.ndarray):
    """T(λ) = exp(−Σ_c β_ext,c(λ) ℓ_c).

    Parameters
    ----------
    optical_length : ndarray
        Optical lengths ℓ_c [m], (..., C).
    beta_ext : ndarray
        Extinction coefficients β_ext [1/m], (C, L).

    Returns
    -------
    ndarray
        Transmittance [unitless], (..., L).
    """
    return np.exp(-(optical_length @ beta_ext))


# --- ray marching -------------------------------------------------------------------------

def ray_fractions(steps: int) -> np.ndarray:
    """Sample positions along a ray as fractions of its length, ``steps + 1`` of them.

    Denser near both ends (where rays leave or reach the ground, and where thin dense layers
    such as fog lie) than in the middle: 30 % even spacing plus 70 % smoothstep.

    Parameters
    ----------
    steps : int
        Number of segments.

    Returns
    -------
    ndarray
        Fractions in [0, 1], (steps + 1,).
    """
    t = np.linspace(0.0, 1.0, steps + 1)
    return 0.3 * t + 0.7 * t * t * (3.0 - 2.0 * t)


@dataclass
class RayMarch:
    """Samples along view rays: positions and per-segment optical lengths.

    Attributes
    ----------
    d : ndarray
        (..., S+1) distances [m].
    r : ndarray
        (..., S+1) radius [m] at the samples.
    mu : ndarray
        (..., S+1) view-zenith cosine at the samples.
    mu_s : ndarray
        (..., S+1) sun cosine at the samples.
    length : ndarray
        (..., S) segment lengths [m].
    ell : ndarray
        (..., S, C) optical length of each constituent over each segment [m] (the log
        mean of its ends' densities, :func:`log_mean`, times its length).
    rho : ndarray
        (..., S+1, C) each constituent's relative density at the samples.
    """

    d: np.ndarray
    r: np.ndarray
    mu: np.ndarray
    mu_s: np.ndarray
    length: np.ndarray
    ell: np.ndarray
    rho: np.ndarray


def march(shape: TableShape, densities, r, mu, mu_s, nu, ground, steps: int) -> RayMarch:
    """Sample the rays (r, μ, μ_s, ν) from the observer to their end.

    To the ground where ``ground`` is true, else to the top of the atmosphere.

    Parameters
    ----------
    shape : TableShape
        The tables' shape.
    densities : sequence of callable
        Each constituent's density profile ρ_c(h), h [m] above the ground.
    r : ndarray
        Radius [m], with a trailing length-1 axis.
    mu, mu_s, nu : ndarray or float
        Cosines of the view zenith, sun zenith and view–sun angles [unitless], with a
        trailing length-1 axis.
    ground : ndarray of bool
        Whether the ray hits the ground, with a trailing length-1 axis.
    steps : int
        Number of segments per ray.

    Returns
    -------
    RayMarch
        The samples and per-segment optical lengths.
    """
    d_end = np.where(ground, geo.distance_to_bottom(shape, r, mu), geo.distance_to_top(shape, r, mu))
    di = d_end * ray_fractions(steps)
    ri = np.clip(np.sqrt(di * di + 2.0 * r * mu * di + r * r), shape.bottom_radius, shape.top_radius)
    mu_i = np.clip(NUMPY.div(r * mu + di, ri), -1.0, 1.0)
    mu_s_i = np.clip((r * mu_s + di * nu) / ri, -1.0, 1.0)
    rho = np.stack([dens(ri - shape.bottom_radius) for dens in densities], axis=-1)
    length = np.diff(di, axis=-1)
    ell = log_mean(rho[..., :-1, :], rho[..., 1:, :]) * length[..., None]
    return RayMarch(di, ri, mu_i, mu_s_i, length, ell, rho)


def log_mean(a, b):
    """(a − b) / ln(a / b): the mean of a density varying exponentially between a and b.

    The values a and b are at a segment's ends (0 where either is 0, a where they are equal).

    Densities fall exponentially with altitude; the trapezoid's arithmetic mean
    overestimates such a segment's optical length by ~Δh²/(12 H²) — 1 % for haze of
    H = 1.2 km on the 400 m first segment of a production ray — the log mean is exact for
    an exponential and within the trapezoid's error for other profiles.

    Parameters
    ----------
    a, b : array_like
        Densities at the segment's ends.

    Returns
    -------
    ndarray
        The segment's mean density.
    """
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    pos = (a > 0.0) & (b > 0.0)
    la = np.log(np.where(pos, a, 1.0))
    lb = np.log(np.where(pos, b, 1.0))
    d = la - lb
    close = np.abs(d) < 1e-6
    lm = np.where(close, 0.5 * (a + b), (a - b) / np.where(close, 1.0, d))
    # Where one end is 0 (a layer's edge: fog top, ozone tent) the profile is not
    # exponential there: fall back to the trapezoid.
    return np.where(pos, lm, 0.5 * (a + b))


def segment_transmittance(ell: np.ndarray, beta_ext: np.ndarray):
    """Transmittance to each segment's start and the factor f of each segment.

    For segments with optical lengths ``ell`` (..., S, C) and β_ext (C, L): the
    transmittance from the observer to each segment's start T_a (..., S, L) and the factor
    f = (1 − e^{−Δτ})/Δτ of each segment.

    ∫_seg σ e^{−τ} ds = σ Δs · T_a · f exactly when σ is constant over the segment; using it
    instead of the trapezoid rule keeps the integral bounded by the light actually removed
    from the beam, even for segments that are optically thick (fog, dust storms): energy-
    conserving integration (Hillaire 2015). Where the integrand has a further factor g
    known at the segment's ends and middle, :func:`segment_weights` integrates it against
    the same exact e^{−τ}.

    Parameters
    ----------
    ell : ndarray
        Optical lengths [m], (..., S, C).
    beta_ext : ndarray
        Extinction coefficients [1/m], (C, L).

    Returns
    -------
    T_a : ndarray
        Transmittance from the observer to each segment's start, (..., S, L).
    f : ndarray
        (1 − e^{−Δτ})/Δτ of each segment, (..., S, L).
    """
    dtau = ell @ beta_ext
    tau_a = np.cumsum(dtau, axis=-2) - dtau
    f = np.where(dtau > 1e-6, -np.expm1(-dtau) / np.where(dtau > 1e-6, dtau, 1.0), 1.0 - 0.5 * dtau)
    return np.exp(-tau_a), f


def texel_chunks(n_texels: int, steps: int, n_lambda: int, budget: int = 4_000_000):
    """Slices over ``n_texels`` so that each chunk's arrays hold about ``budget`` values.

    The arrays are (texels × steps × wavelengths): memory stays bounded at any table size.

    Parameters
    ----------
    n_texels : int
        Number of texels.
    steps : int
        Number of ray-march segments.
    n_lambda : int
        Number of wavelengths.
    budget : int, optional
        Values per chunk.

    Returns
    -------
    list of slice
        The chunks.
    """
    size = max(1, budget // max(1, (steps + 1) * n_lambda))
    return [slice(i, min(i + size, n_texels)) for i in range(0, n_texels, size)]


# --- single scattering -------------------------------------------------------------------

def _sun_transmittance(shape, ol_c, beta_ext32, r, mu_s, sun_radius):
    """Transmittance to the sun times the visible fraction of its disc, at the samples of
    view rays.

    ``ol_c`` (C, H, W) holds the transmittance table's optical lengths constituent-major,
    ``r`` (m, 1, 1, S+1) the samples' radii, ``mu_s`` (m, A, B, S+1) the sun's cosine there
    for every (μ_s, ν) of the ray; returns (L, m, A, B, S+1) float32, wavelength-major. The
    value is exp(−β · :func:`~mie_core.lut.texture.sample_bilinear`(ℓ at
    :func:`~mie_core.atmosphere.parametrisation.transmittance_uv`)), and (L, m, A, B, S) at
    the middle of each segment (the geometric mean of its ends: exact for an
    exponential). The table's filter
    over r (its v axis) done once per sample and shared by all (μ_s, ν): only the filter
    over μ_s (u) is per sun direction.

    Why constituent- and wavelength-major: this is the bake's largest array (≈ 1.2e9
    values at the production tier) and every step over it — the lerp of the gathered
    optical lengths, the visibility, the sum along the ray — then runs over long contiguous
    rows with a per-row factor; with the C or L axis innermost (2–15 values) numpy's
    broadcasting loops were as slow as the exp itself.
    """
    n_c, height, width = ol_c.shape
    # v depends on r alone: transmittance_uv returns it at the samples' shape (m, 1, 1, S+1).
    u, v = geo.transmittance_uv(shape, r, mu_s)
    y = v[:, 0, 0, :] * height - 0.5                                        # (m, S+1)
    y0 = np.floor(y)
    fy = (y - y0).astype(np.float32)[..., None]
    y0 = y0.astype(np.intp)
    rows = (ol_c[:, np.clip(y0, 0, height - 1)] * (1 - fy)
            + ol_c[:, np.clip(y0 + 1, 0, height - 1)] * fy)                # (C, m, S+1, W)
    x = u * width - 0.5
    x0 = np.floor(x)
    fx = (x - x0).astype(np.float32)
    x0 = x0.astype(np.intp)
    n_s = r.shape[-1]
    row = (np.arange(r.shape[0])[:, None, None, None] * n_s + np.arange(n_s)) * width
    flat = rows.reshape(n_c, -1)
    ell = np.take(flat, row + np.clip(x0, 0, width - 1), axis=1)           # (C, m, A, B, S+1)
    ell1 = np.take(flat, row + np.clip(x0 + 1, 0, width - 1), axis=1)
    ell1 -= ell
    ell1 *= fx
    ell += ell1                                                             # a + (b − a) f_x
    del ell1
    t_sun = -beta_ext32.T @ ell.reshape(n_c, -1)                            # (L, N): −τ
    # exp in place: a temporary fewer over the bake's largest array (the exp is the
    # single scattering's largest single cost).
    np.exp(t_sun, out=t_sun)
    t_sun = t_sun.reshape((-1,) + mu_s.shape)
    mid = geometric_middles(t_sun)
    # The sun's disc is whole above the horizon at nearly every sample: scale only the
    # samples that see part of it (or none); a middle sees the mean of its ends' fractions.
    vis = sun_visibility(shape, r, mu_s, sun_radius)
    n_l = t_sun.shape[0]
    _scale_samples(t_sun.reshape(n_l, -1), vis.reshape(-1))
    _scale_samples(mid.reshape(n_l, -1), (0.5 * (vis[..., :-1] + vis[..., 1:])).reshape(-1))
    return t_sun, mid


def _scale_samples(flat: np.ndarray, factor: np.ndarray) -> None:
    """``flat`` (L, N) float32 times ``factor`` (N,) in [0, 1], in place: only the
    samples with a factor below 1 where they are few (a gather and scatter), all of them
    where they are many — one contiguous pass, 7× faster than the fancy index over half of
    them, and the same values (a factor of 1 is exact)."""
    part = np.flatnonzero(factor < 1.0)
    if part.size > factor.size // 8:
        flat *= factor.astype(np.float32)
    elif part.size:
        flat[:, part] *= factor[part].astype(np.float32)


def geometric_middles(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """√(v_i v_{i+1}) between successive samples along ``axis``: a quantity's value at the
    middle of each ray segment from its ends, exact where it changes exponentially along
    the segment (the sun's transmittance, J/σ_s in a thick atmosphere), in the unit of
    ``values`` (one fewer sample along ``axis``). The weights of :func:`segment_weights`
    take it as the middle value.
    """
    ax = axis % values.ndim
    head = (slice(None),) * ax + (slice(None, -1),)
    tail = (slice(None),) * ax + (slice(1, None),)
    mid = values[head] * values[tail]
    return np.sqrt(mid, out=mid)


def exponential_moments(dtau: np.ndarray):
    """M_n = ∫₀¹ xⁿ e^{−Δτ x} dx for n = 0, 1, 2 [unitless], each of ``dtau``'s shape.

    The closed forms (M₀ = (1 − e^{−Δτ})/Δτ, M₁ = (1 − e^{−Δτ}(1 + Δτ))/Δτ², M₂ =
    (2 − e^{−Δτ}(2 + 2Δτ + Δτ²))/Δτ³) cancel for small Δτ: below 0.5 the series
    Σ_j (−Δτ)^j / (j! (n + j + 1)) (16 terms, error < 0.5¹⁶/16! ≈ 1e-18) takes over.
    """
    k = np.asarray(dtau, float)
    small = k < 0.5
    ks = np.where(small, k, 0.0)
    term = np.ones_like(k)
    series = [np.zeros_like(k) for _ in range(3)]
    for j in range(16):
        for n in range(3):
            series[n] += term / (n + j + 1)
        term = term * (-ks) / (j + 1)
    kb = np.where(small, 1.0, k)
    e = np.exp(-kb)
    closed = [(1.0 - e) / kb, (1.0 - e * (1.0 + kb)) / kb ** 2,
              (2.0 - e * (2.0 + kb * (2.0 + kb))) / kb ** 3]
    return [np.where(small, a, b) for a, b in zip(series, closed)]


def segment_weights(dtau: np.ndarray):
    """Weights (w₀, w_½, w₁) of g at a segment's start, middle and end in
    ∫₀¹ e^{−Δτ x} g(x) dx ≈ w₀ g(0) + w_½ g(½) + w₁ g(1): exact for g quadratic in the
    view's optical depth x (the quadratic through the three values times the exact
    exponential: Simpson's 1/6, 2/3, 1/6 for a thin segment, nearly all on the start for a
    thick one; for Δτ above ≈ 2.7, where a quadratic's weight would be negative, exact for g
    piecewise linear between the three values instead). ``dtau`` [unitless] is the
    segment's optical depth; the weights have its shape.
    """
    k = np.asarray(dtau, float)
    m0, m1, m2 = exponential_moments(k)
    w = (m0 - 3.0 * m1 + 2.0 * m2, 4.0 * (m1 - m2), 2.0 * m2 - m1)
    # Beyond Δτ ≈ 2.7 the quadratic's far-end weight turns negative, and a sun (or J/σ_s)
    # that grows steeply along such a segment (leaving a fog layer) made the sum negative:
    # there the two linear pieces through the three values (hat functions, every weight
    # ≥ 0) take over; both put nearly all the weight on the segment's first half.
    h0, h1, _ = exponential_moments(0.5 * k)
    e = np.exp(-0.5 * k)
    hat = (0.5 * (h0 - h1), 0.5 * h1 + 0.5 * e * (h0 - h1), 0.5 * e * h1)
    negative = np.minimum(np.minimum(w[0], w[1]), w[2]) < 0.0
    return tuple(np.where(negative, b, a) for a, b in zip(w, hat))


def _ray_starts(nu: np.ndarray) -> np.ndarray:
    """Whether each texel's ν (last axis, increasing) differs from its neighbour's below:
    the texels that start a distinct ray (:func:`distinct_rays`)."""
    first = np.ones(nu.shape, bool)
    first[..., 1:] = nu[..., 1:] != nu[..., :-1]
    return first


def distinct_ray_count(nu: np.ndarray) -> int:
    """How many distinct (μ_s, ν) rays the texels' (clamped) ν, last axis increasing, hold
    (:func:`distinct_rays`): what a chunk of texel rows costs to integrate."""
    return int(np.count_nonzero(_ray_starts(nu)))


def distinct_rays(nu: np.ndarray, mu_s_axis: np.ndarray):
    """The distinct (μ_s, ν) rays of each μ row of texels, and where each texel's is.

    ``nu`` (m, A, B) holds the texels' (clamped) ν [unitless] of m μ rows, A μ_s and B ν
    texels each, increasing along B; ``mu_s_axis`` (A,) the μ_s texels' cosines. A texel
    whose ν equals its neighbour's below is the same ray (outside the band, where ν is
    clamped to its edge). Returns ``rays`` (m, A·B): each texel's index into its row's
    distinct rays, and their μ_s and ν, (m, N) each, N the largest row's count (shorter
    rows padded with their last ray, so that the rows stay one array).
    """
    n_m, n_a, n_b = nu.shape
    first = _ray_starts(nu).reshape(n_m, -1)
    rays = np.cumsum(first, axis=1) - 1                          # (m, A·B)
    count = rays[:, -1] + 1
    n_u = int(count.max())
    row, col = np.nonzero(first)
    source = np.empty((n_m, n_u), np.intp)
    source[row, rays[row, col]] = col                            # flat texel of each ray
    pad = np.arange(n_u)[None, :] >= count[:, None]
    source = np.where(pad, source[np.arange(n_m), count - 1][:, None], source)
    nu_flat = nu.reshape(n_m, -1)
    return (rays, mu_s_axis[source // n_b],
            np.take_along_axis(nu_flat, source, axis=1))


def compute_single_scattering(atm: AtmosphereOptics, optical_length: np.ndarray, steps: int,
                              progress=None):
    """Single scattering at every texel of the 4D tables.

    Both results are radiance per unit phase function [W·m⁻²·sr⁻¹·nm⁻¹ · sr], i.e.
    E_sun β_sca ∫ ρ T ds (Bruneton's ComputeSingleScattering), integrated segment by segment
    with :func:`segment_transmittance`.

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's geometry, spectra and optics.
    optical_length : ndarray
        The transmittance table as optical lengths [m] (:func:`compute_optical_length_table`).
    steps : int
        Number of ray-march segments per view ray.
    progress : callable, optional
        Called with the fraction done.

    Returns
    -------
    molecular : ndarray
        Shape (n_r, n_μ, n_μs, n_ν, L): the single scattering of all molecular
        constituents together [W·m⁻²·sr⁻¹·nm⁻¹ · sr].
    particles : list of ndarray
        One such array per constituent of ``atm.particles``.
    """
    shape = atm.shape
    r4, mu4, mu_s4, nu4, ground4 = scattering_coordinates(shape)
    n_r, n_mu, n_mu_s, n_nu = shape.scattering
    beta_ext = atm.beta_ext
    molecular_idx = [i for i, o in enumerate(atm.optics) if o.molecular]
    particle_idx = [i for i, o in enumerate(atm.optics) if any(o is p for p in atm.particles)]
    groups = [molecular_idx] + [[i] for i in particle_idx]
    present = [i for i, idx in enumerate(groups) if idx]     # the groups with constituents
    n_lambda = atm.wavelengths_nm.size
    # float32: the sums are float32 already (the sun's transmittance is), and the tables
    # end as float32 images; float64 would double the bake's largest arrays.
    outputs = [np.zeros(shape.scattering + (n_lambda,), np.float32) for _ in groups]
    beta_sca = np.array([o.beta_sca for o in atm.optics])      # (C, L)
    sun_radius = atm.spec.planet.sun_angular_radius
    # The sun path: optical lengths (one channel per constituent) are filtered, then turned
    # into spectral transmittance: fewer values to gather than a spectral table.
    ol_c = np.ascontiguousarray(np.moveaxis(optical_length, -1, 0), np.float32)   # (C, H, W)
    beta_ext32 = beta_ext.astype(np.float32)
    mu_s_axis = mu_s4[0, 0, :, 0]                          # (n_μs,)
    # The view path depends on (r, μ) only: march it once and share it over (μ_s, ν) —
    # the distinct rays of each μ row (distinct_rays; ν is clamped per (μ, μ_s)), about
    # half its texels.
    per_mu = max(1, int(4_000_000 * n_r * n_mu
                        // (distinct_ray_count(nu4) * (steps + 1) * n_lambda)))

    def chunk(kj):
        k, js = kj
        r = r4[k, js, 0, 0][:, None, None, None]        # (m, 1, 1, 1)
        mu = mu4[k, js, 0, 0][:, None, None, None]
        ground = ground4[k, js, 0, 0][:, None, None, None]
        m = march(shape, atm.densities, r, mu, 0.0, 0.0, ground, steps)
        t_view, _ = segment_transmittance(m.ell, beta_ext)      # (m, 1, 1, S, L)
        # The sun's transmittance g along a segment is exponential in the view's optical
        # depth (looking up through dust toward the sun, τ_sun falls as τ_view grows): a
        # chord between its ends overestimated it — the storm's (τ ≈ 5) single scattering
        # 4–11 % high near the sun with 50 steps. So g is also taken at each segment's middle,
        # where an exponential has the geometric mean of its ends, and integrated against
        # the exact e^{−τ_view} with segment_weights (exact for g quadratic in between).
        # Each group's weight per end and per middle depends on (r, μ) only: the
        # right-hand sides (L, m, S+1, G) and (L, m, S, G) of the sums along the ray below.
        dtau = np.moveaxis(m.ell @ beta_ext, -1, 0)[:, :, 0, 0]      # (L, m, S)
        w0, wm, w1 = segment_weights(dtau)
        sig = np.stack([np.moveaxis(((m.ell[..., groups[i]] @ beta_sca[groups[i]])
                                     * t_view)[:, 0, 0], -1, 0) for i in present], axis=-1)
        ends = np.zeros((n_lambda, r.shape[0], steps + 1, len(present)), np.float32)
        ends[:, :, :-1] += w0[..., None] * sig
        ends[:, :, 1:] += w1[..., None] * sig
        middles = (wm[..., None] * sig).astype(np.float32)
        # Only the distinct rays of each μ row: ν is clamped to the (μ, μ_s) band's edge
        # outside it, so the half of the texels that lie outside (51 % at production on
        # Earth, 54 % on Mars) repeat its two edge rays; each (μ_s, ν) ray that differs
        # from its ν neighbour below is integrated once and copied to its repeats.
        rays, mus_u, nu_u = distinct_rays(nu4[k, js], mu_s_axis)
        n_m, n_u = mus_u.shape
        # Sun cosine at every sample of every distinct ray: (m, 1, N, S+1).
        mu_s = np.clip((r * mus_u[:, None, :, None] + m.d * nu_u[:, None, :, None]) / m.r,
                       -1.0, 1.0)
        t_sun, mid = _sun_transmittance(shape, ol_c, beta_ext32, m.r, mu_s, sun_radius)
        # The sum along the ray of every group at once, as batched matrix products over
        # (λ, texel row): (L, m, N, S+1) @ (L, m, S+1, G) and the middles'.
        sums = np.matmul(t_sun.reshape(n_lambda, n_m, n_u, steps + 1), ends)
        sums += np.matmul(mid.reshape(n_lambda, n_m, n_u, steps), middles)
        # Each texel's ray, as rows of (G·L) values: (m, A, B, G, L).
        sums = sums.transpose(1, 2, 3, 0).reshape(n_m * n_u, -1)
        sums = np.take(sums, (rays + n_u * np.arange(n_m)[:, None]).ravel(), axis=0)
        sums = sums.reshape(n_m, n_mu_s, n_nu, -1, n_lambda)
        for g, i in enumerate(present):
            outputs[i][k, js] = sums[..., g, :] * atm.solar

    run_chunks(chunk, [(k, slice(j0, min(j0 + per_mu, n_mu)))
                       for k in range(n_r) for j0 in range(0, n_mu, per_mu)], progress)
    # The run time (every back end) applies the molecules' phase as Rayleigh's
    # 3/(16π)(1 + ν²) to the molecular table; real gases depolarise (δ = 0.0279 for air,
    # 0.09 for CO₂), which flattens the phase function by up to 3 % (Chandrasekhar 1950).
    # Fold the ratio of the gas's own phase function to Rayleigh's into the table at each
    # texel's ν: the product is then exact there, and the ratio is smooth between texels.
    molecular = [atm.optics[i] for i in molecular_idx if np.any(atm.optics[i].beta_sca > 0)]
    if molecular:
        weights = np.array([o.beta_sca for o in molecular])                # (M, L)

        def fold(k):   # one r row, on the workers (serial: 0.3 s of a production bake)
            nu = nu4[k]
            phase = sum(np.moveaxis(o.phase_at(nu), 0, -1) * w for o, w in zip(molecular, weights))
            outputs[0][k] *= phase / weights.sum(axis=0) / geo.rayleigh_phase(nu)[..., None]

        run_chunks(fold, range(n_r))
    # The texels beyond the band hold its edge's light: the first beyond each end refitted
    # so that the run time's ν filter reads that light on the edge (fit_nu_edge).
    valid = np.abs(nu4 - geo.nominal_scattering_coordinates(shape)[3]) < 1e-9
    for table in outputs:
        fit_nu_edge_rows(table, mu4, mu_s4, valid, ~valid)
    return outputs[0], outputs[1:]


def fit_nu_edge_rows(table, mu4, mu_s4, valid, fit):
    """:func:`~mie_core.atmosphere.parametrisation.fit_nu_edge` one r row of the 4D
    ``table`` at a time on the worker threads (each row's texels are fitted from that row
    alone; serial, the fits of a production bake took 0.5 s). In place; returns ``table``."""
    run_chunks(lambda k: geo.fit_nu_edge(table[k:k + 1], mu4[k:k + 1], mu_s4[k:k + 1],
                                         valid[k:k + 1], fit[k:k + 1]),
               range(table.shape[0]))
    return table
