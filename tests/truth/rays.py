"""Ray geometry in a spherical shell and optical-depth quadratures (the truth's own; no
tables, no project code).

A ray starts at radius r [m] with direction cosine μ to the local vertical; at distance t
its radius is r(t) = √(r² + 2rμt + t²) (law of cosines). Column densities
ℓ_c = ∫ρ_c(h(t)) dt [m] are integrated by composite Gauss-Legendre quadrature:

- along view rays (one ray at a time) in t, with interval boundaries where the ray crosses
  a fine set of altitude levels (so every interval spans a small change of every ρ), at the
  tangent point, at density kinks, at the planet's shadow boundary and at most
  ``max_step`` apart;
- along rays to the top of the atmosphere (sun and shadow rays, many at once) in the
  variable w = √(ρ − p), with ρ the radius and p = r√(1−μ²) the ray's impact parameter:
  then ρ = p + w² and ds = 2ρ/√(2p + w²) dw, which is smooth through the tangent point
  (no square-root singularity) and makes an exponential density a Gaussian in w.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np


@lru_cache(maxsize=64)
def gauss_legendre01(n: int):
    """Gauss-Legendre nodes and weights on [0, 1] (n points, exact for degree 2n − 1)."""
    x, w = np.polynomial.legendre.leggauss(int(n))
    return 0.5 * (x + 1.0), 0.5 * w


def radius_at(r, mu, t):
    """Radius [m] at distance t along the ray (r, μ): √(r² + 2rμt + t²)."""
    return np.sqrt(np.maximum(r * r + 2.0 * r * mu * t + t * t, 0.0))


def distance_to_top(r, mu, top_radius):
    """Distance [m] from radius r ≤ R1 along μ to the sphere R1 (outgoing root)."""
    disc = np.maximum(r * r * (mu * mu - 1.0) + top_radius * top_radius, 0.0)
    return np.maximum(-r * mu + np.sqrt(disc), 0.0)


def distance_to_ground(r, mu, bottom_radius):
    """Distance [m] to the sphere R0 along μ, or +inf where the ray misses it."""
    r = np.asarray(r, float)
    mu = np.asarray(mu, float)
    disc = r * r * (mu * mu - 1.0) + bottom_radius * bottom_radius
    hit = (mu < 0.0) & (disc >= 0.0)
    d = -r * mu - np.sqrt(np.maximum(disc, 0.0))
    return np.where(hit, np.maximum(d, 0.0), np.inf)


def ray_end(r, mu, bottom_radius, top_radius):
    """(distance to where the ray leaves the atmosphere [m], hits_ground flag)."""
    dg = distance_to_ground(r, mu, bottom_radius)
    hit = np.isfinite(dg)
    return np.where(hit, dg, distance_to_top(r, mu, top_radius)), hit


def view_levels(atm) -> np.ndarray:
    """Altitude levels [m] that split view rays: 100 m steps below 2 km, 250 m to 10 km,
    1 km to 30 km, 2.5 km above, plus the density kinks; within (0, H)."""
    H = atm.thickness
    lv = np.concatenate([np.arange(100.0, 2000.0, 100.0), np.arange(2000.0, 10000.0, 250.0),
                         np.arange(10000.0, 30000.0, 1000.0), np.arange(30000.0, H, 2500.0),
                         np.asarray(atm.breakpoints_m, float)])
    return np.unique(lv[(lv > 0.0) & (lv < H)])


def shadow_levels(atm) -> np.ndarray:
    """Altitude levels [m] that split rays to the top (coarser: the w variable already
    adapts to the exponential): the density kinks plus a geometric set."""
    H = atm.thickness
    lv = np.concatenate([[250.0, 750.0, 1500.0, 3000.0, 6000.0, 10000.0, 16000.0, 25000.0,
                          40000.0, 60000.0], np.asarray(atm.breakpoints_m, float)])
    return np.unique(lv[(lv > 0.0) & (lv < H)])


def column_to_top(atm, r, mu, n: int = 8, levels=None) -> np.ndarray:
    """Column densities ℓ_c = ∫ρ_c ds [m] from (r, μ) to the top of the atmosphere, shape
    (C,) + r.shape; rays that hit the ground get +inf (the planet blocks them).

    Quadrature in w = √(ρ − p) (see the module docstring): ℓ = ∫_{w0}^{w1} f dw, plus
    2∫_0^{w0} f dw for a downward ray that first descends to its tangent point, with
    f(w) = ρ_c(p + w² − R0) · 2(p + w²)/√(2p + w²), w0 = √(r − p), w1 = √(R1 − p);
    Gauss-Legendre with ``n`` nodes on each interval between the ``levels`` (altitudes).
    """
    R0, R1 = atm.bottom_radius, atm.top_radius
    r = np.asarray(r, float)
    mu = np.clip(np.asarray(mu, float), -1.0, 1.0)
    shape = np.broadcast_shapes(r.shape, mu.shape)
    r = np.broadcast_to(r, shape).ravel()
    mu = np.broadcast_to(mu, shape).ravel()
    C = atm.n_constituents
    out = np.full((C, r.size), np.inf)
    blocked = np.isfinite(distance_to_ground(r, mu, R0))
    ok = ~blocked
    if not ok.any():
        return out.reshape((C,) + shape)
    rr, mm = r[ok], mu[ok]
    sin_t = np.sqrt(np.maximum(1.0 - mm * mm, 0.0))
    p = rr * sin_t
    r_minus_p = rr * mm * mm / (1.0 + sin_t)            # r − p without cancellation
    w0 = np.sqrt(np.maximum(r_minus_p, 0.0))
    w1 = np.sqrt(np.maximum(R1 - p, 0.0))
    lv = shadow_levels(atm) if levels is None else np.asarray(levels, float)
    w_lv = np.sqrt(np.maximum(R0 + lv[None, :] - p[:, None], 0.0))  # (N, K) increasing in K
    x, wq = gauss_legendre01(n)

    def integrate(wa, wb, p, w_lv):
        bounds = np.concatenate([wa[:, None], np.clip(w_lv, wa[:, None], wb[:, None]),
                                 wb[:, None]], axis=1)                # (N, K+2), sorted
        a, b = bounds[:, :-1], bounds[:, 1:]
        w = a[..., None] + (b - a)[..., None] * x                      # (N, K+1, n)
        weight = (b - a)[..., None] * wq
        rad = p[:, None, None] + w * w
        jac = 2.0 * rad / np.sqrt(2.0 * p[:, None, None] + w * w)
        h = rad - R0
        return np.stack([(np.asarray(d(h)) * jac * weight).sum(axis=(1, 2))
                         for d in atm.densities])                      # (C, N)

    col = integrate(w0, w1, p, w_lv)
    down = np.flatnonzero(mm < 0.0)
    if down.size:
        col[:, down] += 2.0 * integrate(np.zeros(down.size), w0[down], p[down], w_lv[down])
    out[:, np.flatnonzero(ok)] = col
    return out.reshape((C,) + shape)


def transmittance_to_top(atm, r, mu, n: int = 8) -> np.ndarray:
    """exp(−Σ_c β_ext,c ℓ_c) from (r, μ) to the top, shape r.shape + (L,); 0 where the
    planet blocks the ray (used with μ = μ_s for the sun: a point source, no penumbra)."""
    col = column_to_top(atm, r, mu, n)
    col = np.moveaxis(col, 0, -1)                                      # (..., C)
    with np.errstate(invalid="ignore"):
        tau = np.where(np.isfinite(col).all(-1, keepdims=True),
                       np.nan_to_num(col, posinf=0.0) @ atm.beta_ext, np.inf)
    return np.exp(-tau)


def segment_bounds(atm, r, mu, t_end, levels=None, extra=(), max_step=None) -> np.ndarray:
    """Sorted interval boundaries [m] in [0, t_end] for one ray (r, μ): 0, t_end, the
    crossings of the altitude ``levels`` (default :func:`view_levels`), the tangent point,
    ``extra`` distances, and even splits at most ``max_step`` apart."""
    R0 = atm.bottom_radius
    lv = view_levels(atm) if levels is None else np.asarray(levels, float)
    rl = R0 + lv
    disc = r * r * (mu * mu - 1.0) + rl * rl
    good = disc >= 0.0
    sq = np.sqrt(disc[good])
    cand = [np.array([0.0, t_end]), -r * mu - sq, -r * mu + sq, np.array([-r * mu]),
            np.asarray(extra, float)]
    b = np.concatenate(cand)
    b = b[np.isfinite(b) & (b >= 0.0) & (b <= t_end)]
    b = np.unique(b)
    if max_step:
        pieces = [b[:1]]
        for a0, a1 in zip(b[:-1], b[1:]):
            k = max(1, int(np.ceil((a1 - a0) / max_step)))
            pieces.append(np.linspace(a0, a1, k + 1)[1:])
        b = np.concatenate(pieces)
    # drop slivers that only add rounding
    keep = np.concatenate([[True], np.diff(b) > 1e-9 * max(t_end, 1.0)])
    b = b[keep]
    b[-1] = t_end
    return b


def column_on_segments(atm, r, mu, a, b, n: int) -> np.ndarray:
    """∫_a^b ρ_c dt along the ray (r, μ) for arrays of intervals [a, b] (same shape) by
    n-point Gauss-Legendre each: shape (C,) + a.shape."""
    x, wq = gauss_legendre01(n)
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    t = a[..., None] + (b - a)[..., None] * x
    h = radius_at(r, mu, t) - atm.bottom_radius
    wt = (b - a)[..., None] * wq
    return np.stack([(np.asarray(d(h)) * wt).sum(-1) for d in atm.densities])


def ray_bounds(atm, r, mu, t_end, levels=None, extra=None) -> np.ndarray:
    """Vectorised interval boundaries for R rays (r, μ) on [0, t_end] (arrays (R,)): the
    crossings of the altitude ``levels`` (default :func:`shadow_levels`), the tangent
    point and ``extra`` (R, E) distances (NaN = none), sorted along axis 1; candidates
    outside [0, t_end] collapse onto t_end (empty intervals). Shape (R, B + 1)."""
    R0 = atm.bottom_radius
    r = np.asarray(r, float)
    mu = np.asarray(mu, float)
    t_end = np.asarray(t_end, float)
    lv = shadow_levels(atm) if levels is None else np.asarray(levels, float)
    rl = R0 + lv
    disc = r[:, None] ** 2 * (mu[:, None] ** 2 - 1.0) + rl[None, :] ** 2
    sq = np.sqrt(np.maximum(disc, 0.0))
    ok = disc >= 0
    rm = -(r * mu)[:, None]
    parts = [np.zeros((r.size, 1)), t_end[:, None], np.where(ok, rm - sq, np.nan),
             np.where(ok, rm + sq, np.nan), rm]
    if extra is not None:
        parts.append(np.asarray(extra, float))
    cand = np.concatenate(parts, axis=1)
    cand = np.where(np.isfinite(cand) & (cand >= 0) & (cand <= t_end[:, None]), cand,
                    t_end[:, None])
    return np.sort(cand, axis=1)
