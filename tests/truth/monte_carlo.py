"""Monte Carlo reference for all scattering orders: backward path tracing in a spherical
shell, vectorised over paths, one wavelength at a time.

Estimator (radiance arriving at the observer x0 from the view direction v):

- The first vertex x1 on the view ray is either *forced* (default: sampled along the view
  ray with a pdf ∝ σ_t(t) e^{−τ(0,t)}, from a piecewise-linear interpolant τ̃ of the
  optical depth between the view-ray quadrature nodes; the weight
  σ_s(t) e^{−τ(0,t)} / p̃(t) uses the exact τ(0,t) (quadrature), so the estimator stays
  unbiased), or found by *delta tracking* like every later free path (``first="delta"``).
- Free paths: delta tracking (Woodcock) with a majorant σ̄ ≥ σ_t valid along the rest of
  the current ray: σ̄ = max σ_t(h) over the altitudes the ray still reaches (from its
  lowest altitude up: the tangent point, the ground, or the start for upward rays); a
  tentative collision at t ~ Exp(σ̄) is real with probability σ_t/σ̄ (the majorant is
  re-derived at every tentative collision, which is allowed because each step is a fresh
  exponential with a bound valid on the remaining ray). A path that leaves through the top
  ends (the point sun is never hit by chance); one that reaches the ground makes a ground
  vertex. Optionally (``force_collisions=True``) free paths that would leave through the
  top get a forced collision instead (the same truncated sampling as the first vertex, on
  the ray's own quadrature; the weight carries 1 − e^{−τ_end}): less variance per path but
  more time per path, a net loss in the cases measured, hence off by default.
- Absorption: at a real collision the weight is multiplied by the single-scattering albedo
  ω = σ_s/σ_t (no absorption events).
- Next-event estimation at every vertex k (order k):
  medium: w · E_sun · P_mix(d·s) · T_sun(x), P_mix = Σ_c (σ_s,c/σ_s) P_c;
  ground: w · E_sun · (a/π) · max(0, n·s) · T_sun(x);
  T_sun = exp(−τ) to the top along s by quadrature (:func:`tests.truth.rays.
  transmittance_to_top`), 0 where the planet blocks the sun (point source: no penumbra).
  With ``order1="integral"`` the NEE of vertex 1 is skipped and order 1 is the direct
  single-scattering integral (:mod:`tests.truth.single_scattering`) instead.
- New directions: medium: the constituent c is chosen with probability σ_s,c ρ_c / σ_s;
  cos θ is drawn by inverse CDF from c's own phase table (cells of the θ grid, each cell's
  probability = the exact integral of the linearly interpolated table over it, cos θ
  uniform inside the cell), the azimuth uniformly; the weight is multiplied by
  P_mix(θ)/q_mix(θ), q_mix = Σ_c (σ_s,c/σ_s) q_c the pdf actually sampled (one-sample
  mixture over constituents, unbiased for any cell resolution). Ground: cosine-weighted
  hemisphere (Lambertian), weight × a.
- Russian roulette below ``rr_weight`` from order ``rr_order`` on (unbiased).
- Orders: a vertex's order is the number of scattering events (ground reflections
  included) on the path to it; contributions go to orders 1..``max_order`` separately and
  to a remainder (orders > max_order). With ``remainder=False`` paths stop at max_order.

The standard error (1σ) of every estimate is the sample standard deviation of the
per-path contributions over √N.

Units: radiance W·m⁻²·sr⁻¹·nm⁻¹ with the solar spectrum in ``atm.solar`` (per unit
irradiance otherwise); lengths m.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import rays
from .atmosphere import cell_integrals
from .single_scattering import directions, single_scattering, view_ray


# --- one wavelength's medium -----------------------------------------------------------------

class Medium:
    """Coefficients, majorant and phase samplers of a one-wavelength atmosphere."""

    def __init__(self, atm, majorant_points: int = 8001):
        if atm.wavelengths_nm.size != 1:
            raise ValueError("Medium takes a one-wavelength atmosphere (atm.at_wavelength(i))")
        self.atm = atm
        self.R0, self.R1 = atm.bottom_radius, atm.top_radius
        self.beta_sca = atm.beta_sca[:, 0]
        self.beta_ext = atm.beta_ext[:, 0]
        self.solar = float(atm.solar[0])
        self.albedo = float(atm.ground_albedo)
        # majorant: suffix maximum over altitude cells of max(σ_t at both cell ends)
        H = atm.thickness
        grid = np.unique(np.concatenate([np.linspace(0.0, H, majorant_points),
                                         np.asarray(atm.breakpoints_m, float)]))
        st = self.beta_ext @ atm.rho(grid)
        cell = np.maximum(st[:-1], st[1:])
        self._maj_grid = grid
        self._maj = np.maximum.accumulate(cell[::-1])[::-1] * (1.0 + 1e-9)
        # phase samplers
        th = atm.theta
        self.theta = th
        self.dtheta = th[1] - th[0]
        P = atm.phase[:, 0, :]                                       # (C, T)
        self.P = P
        mass = 2.0 * np.pi * cell_integrals(th, P)                   # (C, T-1)
        self.norm = mass.sum(1)                                      # Z_c
        dmu = np.cos(th[:-1]) - np.cos(th[1:])
        self.dmu = dmu
        self.q = np.where(self.norm[:, None] > 0,
                          mass / (2.0 * np.pi * dmu) / np.maximum(self.norm[:, None], 1e-300),
                          0.0)                                       # normalised pdf per cell
        self.cdf = np.cumsum(mass, 1) / np.maximum(self.norm[:, None], 1e-300)

    def majorant(self, h_min):
        k = np.clip(np.searchsorted(self._maj_grid, h_min, side="right") - 1, 0, self._maj.size - 1)
        return self._maj[k]

    def sigma(self, h):
        """(σ_t, σ_s per constituent (C, n)) at altitudes h."""
        rho = self.atm.rho(h)
        return self.beta_ext @ rho, self.beta_sca[:, None] * rho

    def phase(self, cos_theta):
        """(C, n) interpolated phase values [1/sr]."""
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
        t = theta / self.dtheta
        i0 = np.clip(np.floor(t).astype(int), 0, self.theta.size - 2)
        w = t - i0
        return self.P[:, i0] * (1.0 - w) + self.P[:, i0 + 1] * w

    def pdf(self, cos_theta):
        """(C, n) solid-angle pdf of each constituent's sampler at cos θ."""
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
        k = np.clip(np.floor(theta / self.dtheta).astype(int), 0, self.theta.size - 2)
        return self.q[:, k]

    def sample_cos(self, c, rng):
        """cos θ for constituents c (n,) by inverse CDF of their tables."""
        n = c.size
        u = rng.random(n)
        k = np.empty(n, int)
        for ci in np.unique(c):
            m = c == ci
            k[m] = np.searchsorted(self.cdf[ci], u[m], side="right")
        k = np.clip(k, 0, self.theta.size - 2)
        mu_hi = np.cos(self.theta[k])
        return mu_hi - rng.random(n) * self.dmu[k]

    def sun_transmittance(self, r, mu_s, n):
        return rays.transmittance_to_top(self.atm, r, mu_s, n)[..., 0]


def _rotate(d, cos_t, phi):
    """Directions at angle acos(cos_t) from the unit vectors d (n, 3), azimuth phi."""
    a = np.where(np.abs(d[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    e1 = np.cross(a, d)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(d, e1)
    sin_t = np.sqrt(np.maximum(1.0 - cos_t * cos_t, 0.0))
    out = (cos_t[:, None] * d + (sin_t * np.cos(phi))[:, None] * e1
           + (sin_t * np.sin(phi))[:, None] * e2)
    return out / np.linalg.norm(out, axis=1, keepdims=True)


# --- results ---------------------------------------------------------------------------------

@dataclass
class MCResult:
    """Monte Carlo radiance and its 1σ standard errors.

    total, total_se : (L,)
    orders, orders_se : (L, max_order + 1): orders 1..max_order, then the remainder
        (orders > max_order; 0 when ``remainder=False``). With ``order1="integral"``
        orders[:, 0] is the direct single-scattering integral (se 0).
    """

    wavelengths_nm: np.ndarray
    total: np.ndarray
    total_se: np.ndarray
    orders: np.ndarray
    orders_se: np.ndarray
    paths: int
    seconds: float
    order1: str
    info: dict = field(default_factory=dict)

    def summary(self) -> str:
        lines = [f"MC {self.paths} paths/λ, {self.seconds:.1f} s, order 1 from {self.order1}"]
        for i, lam in enumerate(self.wavelengths_nm):
            parts = " ".join(f"o{k + 1}={self.orders[i, k]:.4g}±{self.orders_se[i, k]:.2g}"
                             for k in range(self.orders.shape[1] - 1))
            lines.append(f"  {lam:.0f} nm: total {self.total[i]:.5g} ± {self.total_se[i]:.2g} "
                         f"({100 * self.total_se[i] / max(abs(self.total[i]), 1e-300):.2f} %) "
                         f"{parts} rest={self.orders[i, -1]:.3g}±{self.orders_se[i, -1]:.2g}")
        return "\n".join(lines)


# --- the tracer ------------------------------------------------------------------------------

class _Tracer:
    def __init__(self, med: Medium, sun, max_order, remainder, skip_order1, n_sun, rr_weight,
                 rr_order, ground_surface, force=True):
        self.m = med
        self.force = force
        self.forced = 0
        self.s = np.asarray(sun, float)
        self.K = max_order + 1
        self.remainder = remainder
        self.skip1 = skip_order1
        self.n_sun = n_sun
        self.rr_weight = rr_weight
        self.rr_order = rr_order
        self.ground_surface = ground_surface
        self.flight_steps = 0
        self.vertices = 0

    def _bin(self, order):
        return np.minimum(order, self.K) - 1

    def flight(self, pos, d, w, order, idx, rng, first=False):
        """Delta tracking from pos along d; returns the (medium, ground) vertices reached as
        (pos, d, w, order, idx) tuples (order incremented)."""
        m = self.m
        med_out, gnd_out = [], []
        if self.force and not first and pos.shape[0]:
            # rays that leave through the top: a collision is forced before the top
            r = np.linalg.norm(pos, axis=1)
            mu = np.clip(np.einsum("ij,ij->i", pos, d) / r, -1.0, 1.0)
            t_b, hit = rays.ray_end(r, mu, m.R0, m.R1)
            top = ~hit
            if top.any():
                self.forced += int(top.sum())
                pn, fac = _forced_segment(m, pos[top], d[top], t_b[top], rng)
                med_out.append((pn, d[top], w[top] * fac, order[top] + 1, idx[top]))
                pos, d, w, order, idx = pos[hit], d[hit], w[hit], order[hit], idx[hit]
        while pos.shape[0]:
            self.flight_steps += pos.shape[0]
            r = np.linalg.norm(pos, axis=1)
            mu = np.clip(np.einsum("ij,ij->i", pos, d) / r, -1.0, 1.0)
            t_b, hit = rays.ray_end(r, mu, m.R0, m.R1)
            sin_t = np.sqrt(np.maximum(1.0 - mu * mu, 0.0))
            h_min = np.where(mu >= 0.0, r - m.R0, np.where(hit, 0.0, r * sin_t - m.R0))
            maj = m.majorant(np.maximum(h_min, 0.0))
            dt = -np.log1p(-rng.random(r.size)) / maj
            out = dt >= t_b
            # boundary: ground vertex or escape
            g = out & hit
            if g.any() and (not first or self.ground_surface):
                pg = pos[g] + t_b[g, None] * d[g]
                pg *= (m.R0 / np.linalg.norm(pg, axis=1))[:, None]
                gnd_out.append((pg, d[g], w[g], order[g] + 1, idx[g]))
            stay = ~out
            pos = pos[stay] + dt[stay, None] * d[stay]
            d, w, order, idx, maj = d[stay], w[stay], order[stay], idx[stay], maj[stay]
            h = np.linalg.norm(pos, axis=1) - m.R0
            sig_t, sig_s = m.sigma(h)
            if np.any(sig_t > maj * (1 + 1e-7)):
                raise RuntimeError("majorant violated")
            real = rng.random(h.size) * maj < sig_t
            if real.any():
                ss = sig_s[:, real].sum(0)
                med_out.append((pos[real], d[real], w[real] * ss / sig_t[real],
                                order[real] + 1, idx[real]))
            keep = ~real
            pos, d, w, order, idx = pos[keep], d[keep], w[keep], order[keep], idx[keep]
        cat = lambda lst, k: (np.concatenate([x[k] for x in lst]) if lst else
                              (np.zeros((0, 3)) if k < 2 else np.zeros(0, int if k > 2 else float)))
        med = tuple(cat(med_out, k) for k in range(5))
        gnd = tuple(cat(gnd_out, k) for k in range(5))
        return med, gnd

    def medium_vertex(self, acc, pos, d, w, order, idx, rng):
        m = self.m
        self.vertices += pos.shape[0]
        r = np.linalg.norm(pos, axis=1)
        h = r - m.R0
        _, sig_s = m.sigma(h)
        ss = sig_s.sum(0)
        frac = sig_s / np.where(ss > 0, ss, 1.0)                          # (C, n)
        nee = ~(self.skip1 & (order == 1))
        if nee.any():
            mu_s = np.clip(pos[nee] @ self.s / r[nee], -1.0, 1.0)
            tsun = m.sun_transmittance(r[nee], mu_s, self.n_sun)
            pm = (frac[:, nee] * m.phase(d[nee] @ self.s)).sum(0)
            np.add.at(acc, (idx[nee], self._bin(order[nee])), w[nee] * m.solar * pm * tsun)
        # new direction: constituent by σ_s fraction, cos θ from its table
        cum = np.cumsum(frac, 0)
        c = (rng.random(h.size)[None, :] > cum).sum(0)
        c = np.minimum(c, frac.shape[0] - 1)
        cos_t = m.sample_cos(c, rng)
        phi = rng.random(h.size) * 2.0 * np.pi
        w = w * (frac * m.phase(cos_t)).sum(0) / (frac * m.pdf(cos_t)).sum(0)
        return pos, _rotate(d, cos_t, phi), w, order, idx

    def ground_vertex(self, acc, pos, d, w, order, idx, rng):
        m = self.m
        self.vertices += pos.shape[0]
        nrm = pos / m.R0
        mu_s = nrm @ self.s
        lit = mu_s > 0
        if lit.any() and m.albedo > 0:
            tsun = m.sun_transmittance(np.full(lit.sum(), m.R0), mu_s[lit], self.n_sun)
            np.add.at(acc, (idx[lit], self._bin(order[lit])),
                      w[lit] * m.solar * (m.albedo / np.pi) * mu_s[lit] * tsun)
        u = rng.random(pos.shape[0])
        cos_t = np.sqrt(1.0 - u)                                           # pdf cos/π
        phi = rng.random(pos.shape[0]) * 2.0 * np.pi
        new = _rotate(nrm, cos_t, phi)
        pos = pos * (1.0 + 1e-12)                                          # off the surface
        return pos, new, w * m.albedo, order, idx

    def run(self, acc, med, gnd, rng):
        """Process vertices until all paths end."""
        while med[0].shape[0] or gnd[0].shape[0]:
            nxt = []
            for kind, v in (("m", med), ("g", gnd)):
                if not v[0].shape[0]:
                    continue
                pos, d, w, order, idx = v
                if kind == "m":
                    pos, d, w, order, idx = self.medium_vertex(acc, pos, d, w, order, idx, rng)
                else:
                    pos, d, w, order, idx = self.ground_vertex(acc, pos, d, w, order, idx, rng)
                alive = w > 0
                if not self.remainder:
                    alive &= order < self.K - 1
                # Russian roulette
                rr = alive & (order >= self.rr_order) & (w < self.rr_weight)
                if rr.any():
                    survive = rng.random(rr.sum()) * self.rr_weight < w[rr]
                    wr = w[rr]
                    wr = np.where(survive, self.rr_weight, 0.0)
                    w = w.copy()
                    w[rr] = wr
                    alive &= w > 0
                nxt.append((pos[alive], d[alive], w[alive], order[alive], idx[alive]))
            if not nxt:
                break
            cat = [np.concatenate([x[k] for x in nxt]) for k in range(5)]
            med, gnd = self.flight(*cat, rng)


def _stats(acc_sum, acc_sq, n):
    mean = acc_sum / n
    var = np.maximum(acc_sq / n - mean * mean, 0.0)
    return mean, np.sqrt(var / max(n - 1, 1))


def monte_carlo(atm, altitude_m: float, sun_zenith_deg: float, view_zenith_deg: float,
                azimuth_deg: float, *, paths: int = 2 ** 17, seed: int = 0, max_order: int = 5,
                remainder: bool = True, order1: str = "integral", first: str = "forced",
                batch: int = 2 ** 15, n_sun: int = 8, rr_weight: float = 0.05,
                rr_order: int = 2, wavelengths=None, ss_kwargs=None,
                force_collisions: bool = False) -> MCResult:
    """Monte Carlo sky radiance for the observer at ``altitude_m`` [m], sun zenith, view
    zenith and view azimuth relative to the sun [degrees].

    paths : paths per wavelength; seed : RNG seed (one stream per wavelength);
    max_order : orders reported separately (then the remainder, unless ``remainder=False``);
    order1 : "integral" (order 1 from :func:`single_scattering`) or "nee" (from the MC);
    first : "forced" (first vertex forced onto the view ray) or "delta" (delta tracking);
    force_collisions : later segments that would leave through the top get a forced
        collision (weight × escape-free probability) instead of delta tracking;
    n_sun : Gauss-Legendre nodes per interval of the sun-ray quadrature;
    wavelengths : indices into ``atm.wavelengths_nm`` (default all).
    Ground hit by the view ray itself: its reflected light is excluded (as the project's
    ``sky_radiance``); only the light scattered before the ground counts.
    """
    t_start = time.time()
    s, v = directions(sun_zenith_deg, view_zenith_deg, azimuth_deg)
    R0 = atm.bottom_radius
    r0 = R0 + altitude_m
    lam_idx = list(range(atm.wavelengths_nm.size)) if wavelengths is None else list(wavelengths)
    K = max_order + 1
    ss = None
    if order1 == "integral":
        ss = single_scattering(atm, altitude_m, sun_zenith_deg, view_zenith_deg, azimuth_deg,
                               **(ss_kwargs or {}))
    ray = view_ray(atm, altitude_m, v[2], s[2], float(v @ s)) if first == "forced" else None
    orders = np.zeros((len(lam_idx), K))
    orders_se = np.zeros_like(orders)
    total = np.zeros(len(lam_idx))
    total_se = np.zeros_like(total)
    info = {"flight_steps": 0, "vertices": 0}
    for j, li in enumerate(lam_idx):
        med1 = Medium(atm.at_wavelength(li))
        rng = np.random.default_rng([seed, li])
        tracer = _Tracer(med1, s, max_order, remainder, order1 == "integral", n_sun,
                         rr_weight, rr_order, ground_surface=False, force=force_collisions)
        s1 = np.zeros(K)
        s2 = np.zeros(K)
        t1 = t2 = 0.0
        done = 0
        while done < paths:
            n = min(batch, paths - done)
            acc = np.zeros((n, K))
            idx = np.arange(n)
            if first == "forced":
                pos, w = _forced_first(med1, ray, li, r0, v, n, rng)
                ok = w > 0
                medv = (pos[ok], np.broadcast_to(v, (ok.sum(), 3)).copy(), w[ok],
                        np.ones(ok.sum(), int), idx[ok])
                gndv = tuple(np.zeros((0, 3)) if k < 2 else np.zeros(0, int if k > 2 else float)
                             for k in range(5))
            else:
                pos = np.broadcast_to(np.array([0.0, 0.0, r0]), (n, 3)).copy()
                d = np.broadcast_to(v, (n, 3)).copy()
                medv, gndv = tracer.flight(pos, d, np.ones(n), np.zeros(n, int), idx, rng,
                                           first=True)
            tracer.run(acc, medv, gndv, rng)
            s1 += acc.sum(0)
            s2 += (acc * acc).sum(0)
            tot = acc.sum(1)
            t1 += tot.sum()
            t2 += (tot * tot).sum()
            done += n
        mean, se = _stats(s1, s2, paths)
        tmean, tse = _stats(t1, t2, paths)
        if ss is not None:
            mean[0], se[0] = ss[li], 0.0
            tmean += ss[li]
        orders[j], orders_se[j], total[j], total_se[j] = mean, se, tmean, tse
        info["flight_steps"] += tracer.flight_steps
        info["vertices"] += tracer.vertices
        info["forced"] = info.get("forced", 0) + tracer.forced
    return MCResult(atm.wavelengths_nm[lam_idx], total, total_se, orders, orders_se, paths,
                    time.time() - t_start, order1, info)


def _forced_segment(med: Medium, pos, d, t_end, rng, n: int = 8):
    """A collision forced onto each ray (pos, d) before it leaves the atmosphere at t_end:
    t is drawn with pdf p̃(t) = τ̃'(t) e^{−τ̃(t)} / (1 − e^{−τ̃_end}), τ̃ piecewise linear
    between the optical depths at the ray's interval bounds (:func:`tests.truth.rays.
    ray_bounds`, Gauss-Legendre ``n`` nodes per interval). Returns the new positions and
    the weight factors σ_s(t) e^{−τ(t)} / p̃(t) (τ(t) by quadrature to t), which account for
    the escape probability, the transmittance and the single-scattering albedo."""
    atm = med.atm
    r = np.linalg.norm(pos, axis=1)
    mu = np.clip(np.einsum("ij,ij->i", pos, d) / r, -1.0, 1.0)
    b = rays.ray_bounds(atm, r, mu, t_end)                                  # (R, B+1)
    lo, hi = b[:, :-1], b[:, 1:]
    col = rays.column_on_segments(atm, r[:, None, None], mu[:, None, None], lo, hi, n)
    tau_i = np.einsum("crb,c->rb", col, med.beta_ext)
    tau_b = np.concatenate([np.zeros((r.size, 1)), np.cumsum(tau_i, axis=1)], axis=1)
    tau_end = tau_b[:, -1]
    esc = -np.expm1(-tau_end)                                               # 1 − e^{−τ_end}
    tau_s = -np.log1p(-rng.random(r.size) * esc)
    j = np.minimum((tau_b[:, 1:] < tau_s[:, None]).sum(1), lo.shape[1] - 1)
    k = np.arange(r.size)
    a_j, b_j = lo[k, j], hi[k, j]
    slope = (tau_b[k, j + 1] - tau_b[k, j]) / np.where(b_j > a_j, b_j - a_j, np.inf)
    t = np.clip(a_j + (tau_s - tau_b[k, j]) / np.where(slope > 0, slope, np.inf), a_j, b_j)
    tau_t = tau_b[k, j] + med.beta_ext @ rays.column_on_segments(atm, r[:, None], mu[:, None],
                                                                 a_j, t, n)
    pdf = slope * np.exp(-tau_s) / np.where(esc > 0, esc, 1.0)
    new = pos + t[:, None] * d
    _, sig_s = med.sigma(np.linalg.norm(new, axis=1) - med.R0)
    fac = np.where(pdf > 0, sig_s.sum(0) * np.exp(-tau_t) / np.where(pdf > 0, pdf, 1.0), 0.0)
    return new, fac


def _forced_first(med: Medium, ray, li, r0, v, n, rng):
    """First vertices on the view ray with pdf p̃(t) ∝ τ̃'(t) e^{−τ̃(t)} on [0, t_end] (τ̃ the
    piecewise-linear interpolant of τ through the ray's quadrature nodes and bounds) and
    weights σ_s(t) e^{−τ(0,t)} / p̃(t) with the exact τ(0, t)."""
    atm = med.atm
    tg = np.concatenate([ray.bounds, ray.t])
    taug = np.concatenate([ray.tau_bounds[:, li], ray.tau[:, li]])
    order = np.argsort(tg, kind="stable")
    tg, taug = tg[order], taug[order]
    keep = np.concatenate([[True], np.diff(tg) > 0])
    tg, taug = tg[keep], np.maximum.accumulate(taug[keep])
    tau_end = taug[-1]
    if tau_end <= 0:
        return np.zeros((n, 3)), np.zeros(n)
    u = rng.random(n)
    tau_s = -np.log1p(-u * (-np.expm1(-tau_end)))                          # τ* on [0, τ_end]
    j = np.clip(np.searchsorted(taug, tau_s, side="right") - 1, 0, tg.size - 2)
    slope = (taug[j + 1] - taug[j]) / (tg[j + 1] - tg[j])
    t = tg[j] + (tau_s - taug[j]) / np.where(slope > 0, slope, np.inf)
    t = np.clip(t, tg[j], tg[j + 1])
    pdf = slope * np.exp(-tau_s) / (-np.expm1(-tau_end))
    mu_v = v[2]
    col = rays.column_on_segments(atm, r0, mu_v, tg[j], t, 8)              # (C, n)
    tau_exact = taug[j] + med.beta_ext @ col
    pos = np.array([0.0, 0.0, r0])[None, :] + t[:, None] * v[None, :]
    h = np.linalg.norm(pos, axis=1) - atm.bottom_radius
    _, sig_s = med.sigma(h)
    w = np.where(pdf > 0, sig_s.sum(0) * np.exp(-tau_exact) / np.where(pdf > 0, pdf, 1.0), 0.0)
    return pos, w


def monte_carlo_flux(atm, altitude_m: float, sun_zenith_deg: float, downward_looking: bool, *,
                     paths: int = 2 ** 16, seed: int = 0, batch: int = 2 ** 15, n_sun: int = 8,
                     rr_weight: float = 0.05, max_order: int = 5, wavelength: int = 0,
                     force_collisions: bool = False):
    """Hemispherical diffuse flux [W·m⁻²·nm⁻¹] through a horizontal surface at
    ``altitude_m``: π × the mean radiance over view directions drawn cosine-weighted
    around the downward (``downward_looking``: the upward flux, including the light the
    ground reflects, seen directly) or the upward vertical (the downward diffuse flux, the
    direct sun excluded). Delta tracking from the observer. Returns (flux, 1σ)."""
    s, _ = directions(sun_zenith_deg, 0.0, 0.0)
    med1 = Medium(atm.at_wavelength(wavelength))
    rng = np.random.default_rng([seed, wavelength, 7])
    r0 = atm.bottom_radius + altitude_m
    tracer = _Tracer(med1, s, max_order, True, False, n_sun, rr_weight, 2, ground_surface=True,
                     force=force_collisions)
    t1 = t2 = 0.0
    done = 0
    while done < paths:
        n = min(batch, paths - done)
        u = rng.random(n)
        cos_t = np.sqrt(1.0 - u)
        phi = rng.random(n) * 2 * np.pi
        up = np.array([[0.0, 0.0, -1.0 if downward_looking else 1.0]])
        d = _rotate(np.repeat(up, n, 0), cos_t, phi)
        pos = np.broadcast_to(np.array([0.0, 0.0, r0]), (n, 3)).copy()
        if downward_looking and altitude_m >= atm.thickness:
            pos *= 1.0 - 1e-13
        acc = np.zeros((n, max_order + 1))
        medv, gndv = tracer.flight(pos, d, np.ones(n), np.zeros(n, int), np.arange(n), rng,
                                   first=True)
        tracer.run(acc, medv, gndv, rng)
        tot = acc.sum(1) * np.pi
        t1 += tot.sum()
        t2 += (tot * tot).sum()
        done += n
    mean, se = _stats(t1, t2, paths)
    return float(mean), float(se)
