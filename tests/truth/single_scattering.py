"""Single-scattering sky radiance by direct quadrature, without tables.

For an observer at x0 = (0, 0, R0 + h) looking along v, with the sun (a point source at
infinity, direction s, irradiance E_sun on a surface normal to the beam):

    L₁(λ) = E_sun(λ) ∫_0^{t_end} Σ_c β_sca,c(λ) ρ_c(h(t)) P_c(λ, ν) T(x0, x(t)) T_sun(x(t)) dt

with ν = v·s (the scattering angle is the same at every point: parallel sun rays),
T(x0, x) = exp(−Σ_c β_ext,c ∫_0^t ρ_c dt') along the view ray, T_sun(x) the transmittance
from x to the top along s (0 where the planet blocks the sun: no penumbra), t_end the
distance to the top of the atmosphere or to the ground (the ground's own reflected light is
not included, as the project's ``sky_radiance`` for rays that hit the ground), P_c the
phase table interpolated linearly in θ (molecules included: their table carries the
depolarisation). Spherical shell, no refraction.

Quadrature: composite Gauss-Legendre with ``n`` nodes per interval of
:func:`tests.truth.rays.segment_bounds` (level crossings, tangent point, density kinks,
shadow boundary, ≤ ``max_step`` long); the optical depth from the observer to each node is
the sum of the whole intervals before it plus a Gauss-Legendre integral over the part of
its own interval; T_sun by :func:`tests.truth.rays.transmittance_to_top` with ``n_sun``
nodes per interval.

Units: radiance W·m⁻²·sr⁻¹·nm⁻¹ when ``atm.solar`` is the solar spectrum [W·m⁻²·nm⁻¹]
(radiance per unit solar irradiance [1/sr] when ``atm.solar`` = 1).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import rays


def directions(sun_zenith_deg: float, view_zenith_deg: float, azimuth_deg: float):
    """(s, v) unit vectors in the observer's frame (z up, sun in the x-z plane)."""
    ts, tv, ph = np.radians([sun_zenith_deg, view_zenith_deg, azimuth_deg])
    s = np.array([np.sin(ts), 0.0, np.cos(ts)])
    v = np.array([np.sin(tv) * np.cos(ph), np.sin(tv) * np.sin(ph), np.cos(tv)])
    return s, v


@dataclass(frozen=True)
class ViewRay:
    """Quadrature of one view ray.

    t, weight : (M,) nodes [m] and Gauss-Legendre weights [m]
    h, mu_s : (M,) altitude [m] and cosine of the sun zenith at the nodes
    tau : (M, L) optical depth from the observer to the nodes
    bounds : (K+1,) interval boundaries [m]; tau_bounds (K+1, L)
    t_end : float; hits_ground : bool
    """

    t: np.ndarray
    weight: np.ndarray
    h: np.ndarray
    mu_s: np.ndarray
    tau: np.ndarray
    bounds: np.ndarray
    tau_bounds: np.ndarray
    t_end: float
    hits_ground: bool


def shadow_crossings(r0: float, mu_v: float, mu_s0: float, nu: float, t_end: float,
                     bottom_radius: float) -> np.ndarray:
    """Distances [m] along the view ray where it enters or leaves the planet's shadow
    (cylinder of radius R0 behind the planet, x·s < 0): roots of
    (1 − ν²)t² + 2r0(μ_v − μ_s0 ν)t + r0²(1 − μ_s0²) − R0² = 0."""
    a = 1.0 - nu * nu
    b = 2.0 * r0 * (mu_v - mu_s0 * nu)
    c = r0 * r0 * (1.0 - mu_s0 * mu_s0) - bottom_radius ** 2
    if a < 1e-14:
        return np.array([])
    disc = b * b - 4 * a * c
    if disc < 0:
        return np.array([])
    roots = (-b + np.array([-1.0, 1.0]) * np.sqrt(disc)) / (2 * a)
    roots = roots[(roots > 0) & (roots < t_end)]
    return roots[r0 * mu_s0 + roots * nu < 0.0]


def view_ray(atm, altitude_m: float, mu_v: float, mu_s0: float, nu: float, n: int = 8,
             max_step: float = 5000.0, levels=None) -> ViewRay:
    """The quadrature of the view ray from altitude ``altitude_m`` with cosines μ_v (view
    zenith), μ_s0 (sun zenith at the observer) and ν (view·sun); ``levels``: the altitudes
    [m] whose crossings split it (default :func:`tests.truth.rays.view_levels`)."""
    R0, R1 = atm.bottom_radius, atm.top_radius
    r0 = R0 + altitude_m
    if not (0.0 <= altitude_m <= atm.thickness):
        raise ValueError("the observer must be inside the atmosphere")
    t_end, hit = rays.ray_end(r0, mu_v, R0, R1)
    t_end, hit = float(t_end), bool(hit)
    extra = shadow_crossings(r0, mu_v, mu_s0, nu, t_end, R0)
    b = rays.segment_bounds(atm, r0, mu_v, t_end, levels=levels, extra=extra, max_step=max_step)
    x, wq = rays.gauss_legendre01(n)
    a0, a1 = b[:-1], b[1:]
    t = (a0[:, None] + (a1 - a0)[:, None] * x).ravel()
    weight = ((a1 - a0)[:, None] * wq).ravel()
    # optical depth: whole intervals before, plus a GL integral over [a_k, t] in the own one
    col_full = rays.column_on_segments(atm, r0, mu_v, a0, a1, n)            # (C, K)
    col_start = np.concatenate([np.zeros((col_full.shape[0], 1)),
                                np.cumsum(col_full, axis=1)], axis=1)       # (C, K+1)
    a_rep = np.repeat(a0, n)
    col_part = rays.column_on_segments(atm, r0, mu_v, a_rep, t, n)          # (C, M)
    col = np.repeat(col_start[:, :-1], n, axis=1) + col_part
    tau = col.T @ atm.beta_ext                                              # (M, L)
    tau_bounds = col_start.T @ atm.beta_ext
    r = rays.radius_at(r0, mu_v, t)
    mu_s = np.clip((r0 * mu_s0 + t * nu) / r, -1.0, 1.0)
    return ViewRay(t, weight, r - R0, mu_s, tau, b, tau_bounds, t_end, hit)


def single_scattering(atm, altitude_m: float, sun_zenith_deg: float, view_zenith_deg: float,
                      azimuth_deg: float, n: int = 8, n_sun: int = 8,
                      max_step: float = 5000.0, per_constituent: bool = False) -> np.ndarray:
    """Single-scattering radiance L₁ (L,) [W·m⁻²·sr⁻¹·nm⁻¹ with the solar spectrum] for the
    observer at ``altitude_m`` [m], sun zenith, view zenith and view azimuth relative to the
    sun [degrees]. ``n``: Gauss-Legendre nodes per view-ray interval; ``n_sun``: per sun-ray
    interval; ``max_step`` [m]: longest view-ray interval. ``per_constituent``: return
    (C, L) instead (each constituent's share)."""
    s, v = directions(sun_zenith_deg, view_zenith_deg, azimuth_deg)
    nu = float(v @ s)
    ray = view_ray(atm, altitude_m, v[2], s[2], nu, n, max_step)
    t_sun = rays.transmittance_to_top(atm, atm.bottom_radius + ray.h, ray.mu_s, n_sun)  # (M, L)
    phase = atm.phase_at(nu)                                                           # (C, L)
    rho = atm.rho(ray.h)                                                               # (C, M)
    # Σ over nodes of w · ρ_c · T_view · T_sun, then × β_sca,c P_c E
    common = (ray.weight[:, None] * np.exp(-ray.tau) * t_sun)                          # (M, L)
    per_c = np.einsum("cm,ml->cl", rho, common) * atm.beta_sca * phase * atm.solar
    return per_c if per_constituent else per_c.sum(0)


def single_scattering_convergence(atm, altitude_m, sun_zenith_deg, view_zenith_deg, azimuth_deg,
                                  n: int = 8, n_sun: int = 8, max_step: float = 5000.0):
    """(L at n, L at 2n): the estimate with ``n``/``n_sun`` Gauss-Legendre nodes per interval
    and with twice as many (and half the longest interval)."""
    a = single_scattering(atm, altitude_m, sun_zenith_deg, view_zenith_deg, azimuth_deg,
                          n, n_sun, max_step)
    b = single_scattering(atm, altitude_m, sun_zenith_deg, view_zenith_deg, azimuth_deg,
                          2 * n, 2 * n_sun, max_step / 2)
    return a, b
