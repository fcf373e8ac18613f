"""Deterministic quadrature of the SECOND scattering order at one view direction.

    L₂(x0, v) = ∫_0^{t_end} T(x0, x(t)) J₂(x(t), v) dt,
    J₂(x, v)  = Σ_c β_sca,c ρ_c(x) ∫_{4π} P_c(v·ω) L₁*(x, ω) dω,

where L₁*(x, ω) is the radiance of order 1 arriving at x from direction ω: the direct
single-scattering integral along the ray from x towards ω,
E_sun ∫ Σ_c β_sca,c ρ_c(y) P_c(ω·s) T(x, y) T_sun(y) dt', plus, for rays that reach the
ground at g (``ground=True``), the sunlight the Lambertian ground reflects there:
T(x, g) · (a/π) · E_sun · max(0, n_g·s) · T_sun(g) (a ground reflection counts as a
scattering order, as in :mod:`tests.truth.monte_carlo`; with ``ground=False`` or
``ground_albedo = 0`` both leave it out). The view ray's own ground (if it hits it) adds
nothing, as in the Monte Carlo and the project's ``sky_radiance``.

Quadratures (all composite Gauss-Legendre):

- outer: along the view ray, intervals between the crossings of coarse altitude levels,
  ``n_outer`` nodes each;
- angular: at each outer node, in the local frame (z = local vertical, x = the sun's
  azimuth), a tensor product in (θ, φ) with interval boundaries graded around the view
  direction v and the sun direction s (±``deltas``; in φ scaled by 1/sin θ), at the
  horizon θ_h (the ground/sky discontinuity of L₁*) and at most ``max_dtheta`` /
  ``max_dphi`` apart; ``n_angle`` nodes per interval; dω = sinθ dθ dφ. The two peaks of the
  integrand (the phase function's forward peak at ω = v and the aureole of L₁* at ω = s)
  are both resolved this way;
- inner: along each ray of L₁*, intervals between level crossings, the tangent point and
  the planet's shadow boundary, ``n_inner`` nodes each, optical depth from x to each node
  by whole intervals plus a Gauss-Legendre integral over the partial one; T_sun by
  :func:`tests.truth.rays.transmittance_to_top` with ``n_sun`` nodes per interval.

Units: radiance W·m⁻²·sr⁻¹·nm⁻¹ with the solar spectrum in ``atm.solar``.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from . import rays
from .cache import CACHE_DIR, cache_path, write_record
from .single_scattering import directions, view_ray

DEFAULT_DELTAS_DEG = (0.5, 1.5, 4.0, 10.0, 25.0)


def _periodic_bounds(centres, widths, max_step, start=0.0):
    """Sorted breakpoints of [start, start + 2π] with points at each centre ± width."""
    pts = [start, start + 2 * np.pi]
    for c, ws in zip(centres, widths):
        for w in ws:
            if w >= np.pi:
                continue
            for p in (c - w, c + w, c):
                pts.append(start + np.mod(p - start, 2 * np.pi))
    b = np.unique(np.array(pts))
    return _split(b, max_step)


def _split(b, max_step):
    out = [b[:1]]
    for a0, a1 in zip(b[:-1], b[1:]):
        k = max(1, int(np.ceil((a1 - a0) / max_step - 1e-12)))
        out.append(np.linspace(a0, a1, k + 1)[1:])
    b = np.concatenate(out)
    return b[np.concatenate([[True], np.diff(b) > 1e-12])]


def _composite(b, n):
    x, wq = rays.gauss_legendre01(n)
    a0, a1 = b[:-1], b[1:]
    return (a0[:, None] + (a1 - a0)[:, None] * x).ravel(), ((a1 - a0)[:, None] * wq).ravel()


def angular_quadrature(theta_v, phi_v, theta_s, theta_h, n_angle=4,
                       deltas_deg=DEFAULT_DELTAS_DEG, max_dtheta_deg=10.0, max_dphi_deg=20.0,
                       symmetric=False):
    """(θ, φ, weight) nodes over the sphere in the local frame (z up, sun at φ = 0), graded
    around (θ_v, φ_v), (θ_s, 0) and the horizon θ_h [rad]; weights include sin θ.
    ``symmetric``: the integrand is even in φ (v in the sun's vertical plane): nodes on
    φ ∈ [0, π] with doubled weights."""
    d = np.radians(np.asarray(deltas_deg, float))
    tb = [0.0, np.pi, np.pi / 2, theta_h]
    for c in (theta_v, theta_s):
        tb += list(c + d) + list(c - d) + [c]
    tb += [theta_h - np.radians(0.5), theta_h + np.radians(0.5), theta_h - np.radians(2.0),
           theta_h + np.radians(2.0)]
    tb = np.unique(np.clip(np.array(tb), 0.0, np.pi))
    tb = _split(tb, np.radians(max_dtheta_deg))
    th, wth = _composite(tb, n_angle)
    centres = [0.0, phi_v]
    widths = [d / max(np.sin(theta_s), 1e-9), d / max(np.sin(theta_v), 1e-9)]
    if symmetric:
        pts = [0.0, np.pi]
        for c, ws in zip(centres, widths):
            for w in ws:
                if w < np.pi:
                    pts += [abs(c) - w, abs(c) + w]
        pb = np.unique(np.clip(np.array(pts), 0.0, np.pi))
        pb = _split(pb, np.radians(max_dphi_deg))
        ph, wph = _composite(pb, n_angle)
        wph = 2.0 * wph
    else:
        pb = _periodic_bounds(centres, widths, np.radians(max_dphi_deg), start=-np.pi)
        ph, wph = _composite(pb, n_angle)
    T, P = np.meshgrid(th, ph, indexing="ij")
    W = (wth * np.sin(th))[:, None] * wph[None, :]
    return T.ravel(), P.ravel(), W.ravel()


class SunTable:
    """Column densities to the top of the atmosphere ℓ_c(h, μ) [m] on a fine grid, computed
    by the direct quadrature :func:`tests.truth.rays.column_to_top` (``n`` nodes per
    interval) and interpolated bilinearly in (u_h, u_μ) = (√(h/H), √((μ − μ_h)/(1 − μ_h))),
    μ_h(h) the cosine of the horizon (the square roots make ℓ smooth at the ground and at
    the horizon). Used only by the order-2 quadrature, for the ~10⁶ sun rays per view
    direction; :meth:`max_error` measures its error against the direct quadrature."""

    def __init__(self, atm, n_h: int = 257, n_mu: int = 1025, n: int = 10):
        self.atm = atm
        self.R0, self.H = atm.bottom_radius, atm.thickness
        self.n_h, self.n_mu = n_h, n_mu
        uh = np.linspace(0.0, 1.0, n_h)
        um = np.linspace(0.0, 1.0, n_mu)
        h = self.H * uh ** 2
        mu_h = self.horizon(self.R0 + h)
        # the horizon node itself: a ray grazing 1e-10 above it (finite column)
        mu = mu_h[:, None] + (1.0 - mu_h[:, None]) * np.maximum(um[None, :] ** 2, 1e-10)
        col = rays.column_to_top(atm, (self.R0 + h)[:, None], np.minimum(mu, 1.0), n)
        bad = ~np.isfinite(col)
        if bad.any():  # rounding at the horizon node: take the next node's column
            col[:, :, 0] = np.where(bad[:, :, 0], col[:, :, 1], col[:, :, 0])
        if not np.isfinite(col).all():
            raise RuntimeError("SunTable: non-finite column above the horizon")
        self.col = col

    def horizon(self, r):
        return -np.sqrt(np.maximum(1.0 - (self.R0 / np.maximum(r, self.R0)) ** 2, 0.0))

    def transmittance(self, r, mu):
        """exp(−Σ_c β_ext,c ℓ_c) from (r, μ), shape r.shape + (L,); 0 below the horizon."""
        r = np.asarray(r, float)
        mu = np.asarray(mu, float)
        h = np.clip(r - self.R0, 0.0, self.H)
        mu_h = self.horizon(self.R0 + h)
        ok = mu >= mu_h
        uh = np.sqrt(h / self.H) * (self.n_h - 1)
        um = np.sqrt(np.clip((mu - mu_h) / (1.0 - mu_h), 0.0, 1.0)) * (self.n_mu - 1)
        i = np.clip(np.floor(uh).astype(int), 0, self.n_h - 2)
        j = np.clip(np.floor(um).astype(int), 0, self.n_mu - 2)
        a, b = uh - i, um - j
        c = self.col
        col = (c[:, i, j] * (1 - a) * (1 - b) + c[:, i + 1, j] * a * (1 - b)
               + c[:, i, j + 1] * (1 - a) * b + c[:, i + 1, j + 1] * a * b)
        tau = np.einsum("c...,cl->...l", col, self.atm.beta_ext)
        return np.where(ok[..., None], np.exp(-tau), 0.0)

    def max_error(self, samples: int = 4000, seed: int = 0) -> float:
        """Largest |T_table − T_direct| over random (h, μ) (direct: 16 nodes/interval)."""
        rng = np.random.default_rng(seed)
        h = self.H * rng.random(samples) ** 2
        mu = rng.uniform(-1.0, 1.0, samples)
        direct = rays.transmittance_to_top(self.atm, self.R0 + h, mu, 16)
        return float(np.max(np.abs(self.transmittance(self.R0 + h, mu) - direct)))


def _ray_nodes(atm, r, mu, t_end, n, levels, extra):
    """Composite quadrature along R rays (r, μ) from 0 to t_end (R,), intervals between
    level crossings, tangent points and ``extra`` (R, E) distances (NaN = none), empty
    intervals dropped. Returns flat arrays over the nodes: ray index, t, weight, altitude,
    ρ (C, M) and the column densities from the ray's start to the node (C, M)."""
    R0 = atm.bottom_radius
    bounds = rays.ray_bounds(atm, r, mu, t_end, levels, extra)
    a_all, b_all = bounds[:, :-1], bounds[:, 1:]
    live = b_all > a_all                                                  # (R, B)
    ray_i, int_j = np.nonzero(live)
    a, b = a_all[live], b_all[live]                                      # (I,)
    x, wq = rays.gauss_legendre01(n)
    rr, mm = r[ray_i], mu[ray_i]
    t = a[:, None] + (b - a)[:, None] * x                                 # (I, n)
    w = (b - a)[:, None] * wq
    h = rays.radius_at(rr[:, None], mm[:, None], t) - R0
    rho = atm.rho(h)                                                      # (C, I, n)
    C = rho.shape[0]
    full = np.zeros((C,) + live.shape)
    full[:, ray_i, int_j] = (rho * w).sum(-1)
    start = (np.cumsum(full, axis=-1) - full)[:, ray_i, int_j]            # (C, I)
    ts = a[:, None, None] + (t - a[:, None])[..., None] * x               # (I, n, n)
    hs = rays.radius_at(rr[:, None, None], mm[:, None, None], ts) - R0
    part = (atm.rho(hs) * ((t - a[:, None])[..., None] * wq)).sum(-1)     # (C, I, n)
    col = start[..., None] + part
    M = t.size
    return (np.repeat(ray_i, n), t.ravel(), w.ravel(), h.ravel(), rho.reshape(C, M),
            col.reshape(C, M))


def incoming_order1(atm, x, omega, s, sun_table, ground=True, n_inner=4, levels=None):
    """L₁*(x, ω): order-1 radiance (R, L) arriving at the point x (3,) from the unit
    directions ω (R, 3), for the sun direction s; see the module docstring."""
    R0, R1 = atm.bottom_radius, atm.top_radius
    r = float(np.linalg.norm(x))
    up = x / r
    mu = np.clip(omega @ up, -1.0, 1.0)
    nu = omega @ s
    mu_s = float(up @ s)
    rr = np.full(mu.shape, r)
    t_end, hit = rays.ray_end(rr, mu, R0, R1)
    # shadow boundary along each ray (see single_scattering.shadow_crossings)
    a = 1.0 - nu * nu
    b = 2.0 * r * (mu - mu_s * nu)
    c = r * r * (1.0 - mu_s * mu_s) - R0 ** 2
    disc = b * b - 4 * a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        roots = np.stack([(-b - sq) / (2 * a), (-b + sq) / (2 * a)], axis=1)
    roots = np.where((a[:, None] > 1e-14) & (r * mu_s + roots * nu[:, None] < 0), roots, np.nan)
    lv = rays.shadow_levels(atm) if levels is None else levels
    ray_i, t, w, h, rho, col = _ray_nodes(atm, rr, mu, t_end, n_inner, lv, roots)
    r_y = R0 + h
    mu_sy = np.clip((r * mu_s + t * nu[ray_i]) / r_y, -1.0, 1.0)
    tsun = sun_table.transmittance(r_y, mu_sy)                           # (M, L)
    tview = np.exp(-(col.T @ atm.beta_ext))                              # (M, L)
    phase = atm.phase_at(nu)                                             # (C, L, R)
    src = np.einsum("cm,cl,clm->ml", rho, atm.beta_sca, phase[:, :, ray_i])
    L1 = np.zeros((mu.size, atm.wavelengths_nm.size))
    np.add.at(L1, ray_i, src * tview * tsun * w[:, None])
    L1 *= atm.solar
    if ground and atm.ground_albedo > 0 and hit.any():
        k = np.flatnonzero(hit)
        col_end = np.zeros((rho.shape[0], mu.size))
        np.add.at(col_end.T, ray_i, (rho * w).T)
        t_g = np.exp(-(col_end[:, k].T @ atm.beta_ext))                  # (k, L)
        mu_sg = np.clip((r * mu_s + t_end[k] * nu[k]) / R0, -1.0, 1.0)
        tg_sun = sun_table.transmittance(np.full(k.size, R0), mu_sg)
        L1[k] += (t_g * (atm.ground_albedo / np.pi) * np.maximum(mu_sg, 0)[:, None] * tg_sun
                  * atm.solar)
    return L1


def scattering_density(atm, x, v, s, sun_table: SunTable, *, ground: bool = True,
                       n_angle: int = 3, n_inner: int = 4, deltas_deg=DEFAULT_DELTAS_DEG,
                       max_dtheta_deg: float = 10.0, max_dphi_deg: float = 20.0,
                       chunk: int = 2000, symmetric: bool = False):
    """J₂(x, v) (L,) [W·m⁻³·sr⁻¹·nm⁻¹] = Σ_c β_sca,c ρ_c(x) ∫ P_c(v·ω) L₁*(x, ω) dω at the
    point x [m] (planet-centred) for the unit view and sun directions v and s, with the
    angular quadrature of the module doc in the local frame at x; and its number of
    directions. ``symmetric``: v lies in the sun's vertical plane (half the azimuths)."""
    r = np.linalg.norm(x)
    up = x / r
    sh = s - (s @ up) * up
    if np.linalg.norm(sh) < 1e-12:
        sh = np.array([1.0, 0.0, 0.0]) - up[0] * up
    ex = sh / np.linalg.norm(sh)
    ey = np.cross(up, ex)
    theta_s = np.arccos(np.clip(s @ up, -1, 1))
    theta_v = np.arccos(np.clip(v @ up, -1, 1))
    phi_v = np.arctan2(v @ ey, v @ ex) if theta_v > 1e-9 else 0.0
    theta_h = np.pi - np.arcsin(min(atm.bottom_radius / r, 1.0))
    th, ph, wd = angular_quadrature(theta_v, phi_v, theta_s, theta_h, n_angle, deltas_deg,
                                    max_dtheta_deg, max_dphi_deg, symmetric)
    omega = ((np.sin(th) * np.cos(ph))[:, None] * ex + (np.sin(th) * np.sin(ph))[:, None] * ey
             + np.cos(th)[:, None] * up)
    omega /= np.linalg.norm(omega, axis=1, keepdims=True)
    coef = atm.rho(np.array([r - atm.bottom_radius]))[:, 0][:, None] * atm.beta_sca  # (C, L)
    acc = np.zeros(atm.wavelengths_nm.size)
    for k in range(0, th.size, chunk):
        om = omega[k:k + chunk]
        L1 = incoming_order1(atm, x, om, s, sun_table, ground, n_inner)     # (R, L)
        acc += np.einsum("cl,clr,rl,r->l", coef, atm.phase_at(om @ v), L1, wd[k:k + chunk])
    return acc, th.size


def order2(atm, altitude_m: float, sun_zenith_deg: float, view_zenith_deg: float,
           azimuth_deg: float, *, ground: bool = True, n_outer: int = 2, n_angle: int = 3,
           n_inner: int = 4, deltas_deg=DEFAULT_DELTAS_DEG, max_dtheta_deg: float = 10.0,
           max_dphi_deg: float = 20.0, chunk: int = 2000, outer_levels=None,
           sun_table: SunTable | None = None, return_details: bool = False):
    """Second-order radiance L₂ (L,) [W·m⁻²·sr⁻¹·nm⁻¹] at the view direction (degrees; as
    :func:`tests.truth.single_scattering.single_scattering`). Node counts per interval:
    ``n_outer`` (view ray), ``n_angle`` (θ and φ), ``n_inner`` (order-1 rays); the sun's
    transmittance from a :class:`SunTable` (built if not given)."""
    t0 = time.time()
    table = SunTable(atm) if sun_table is None else sun_table
    s, v = directions(sun_zenith_deg, view_zenith_deg, azimuth_deg)
    lv = rays.shadow_levels(atm) if outer_levels is None else outer_levels
    ray = view_ray(atm, altitude_m, v[2], s[2], float(v @ s), n=n_outer, max_step=20000.0,
                   levels=lv)
    x0 = np.array([0.0, 0.0, atm.bottom_radius + altitude_m])
    J = np.zeros((ray.t.size, atm.wavelengths_nm.size))
    symmetric = abs(v[1]) < 1e-12
    n_dirs = 0
    for i, ti in enumerate(ray.t):
        J[i], n_dirs = scattering_density(atm, x0 + ti * v, v, s, table, ground=ground,
                                          n_angle=n_angle, n_inner=n_inner,
                                          deltas_deg=deltas_deg, max_dtheta_deg=max_dtheta_deg,
                                          max_dphi_deg=max_dphi_deg, chunk=chunk,
                                          symmetric=symmetric)
    L2 = (ray.weight[:, None] * np.exp(-ray.tau) * J).sum(0)
    if return_details:
        return L2, {"outer_nodes": int(ray.t.size), "directions": int(n_dirs),
                    "seconds": time.time() - t0}
    return L2


def order2_cached(atm, altitude_m: float, sun_zenith_deg: float, view_zenith_deg: float,
                  azimuth_deg: float, cache_dir: Path = CACHE_DIR) -> np.ndarray:
    """:func:`order2` with its default quadrature, kept on disk (one JSON file per
    atmosphere and direction) like the Monte Carlo's values in ``benchmarks/truth-cache``.

    Why: one quadrature takes 8–15 s on 2 cores, and the accuracy tests need seven of them
    at every run; the values depend only on the truth code and the atmosphere, both in the
    key (``atm.key`` holds the preset's content, the wavelengths and
    :data:`tests.truth.atmosphere.TRUTH_VERSION`, which is bumped whenever a change of the
    truth code changes its results). A missing value is computed and written (atomically:
    :func:`tests.truth.cache.write_record`); the quadrature itself is checked live against the
    Monte Carlo in ``tests/test_truth_monte_carlo.py``.
    """
    payload = {"order2_quadrature": atm.key,
               "dir": [float(altitude_m), float(sun_zenith_deg), float(view_zenith_deg),
                       float(azimuth_deg)]}
    path = cache_path(cache_dir, payload, prefix="o2q-")
    if path.is_file():
        return np.array(json.loads(path.read_text())["value"])
    value = order2(atm, altitude_m, sun_zenith_deg, view_zenith_deg, azimuth_deg)
    write_record(path, dict(payload, value=value.tolist()))
    return value
