"""Bulk optics of a particle population by Mie theory.

For N particles per m³ with size distribution n(r) and refractive index m(λ)
(Hansen & Travis 1974, Sec. 2; paper eq. 1):

    β_sca(λ) = N ∫ π r² Q_sca(x, m) n(r) dr,   β_abs(λ) = N ∫ π r² Q_abs n(r) dr  [1/m]
    P(θ, λ)  = ∫ i(θ; x, m) n(r) dr / (k² ∫ C_sca n(r) dr)                       [1/sr]

with x = k r, k = 2π/λ, i = (|S1|² + |S2|²)/2 and C_sca = π r² Q_sca; P integrates to 1
over the sphere because ∫ i dΩ = k² C_sca for every radius. The radius integrals use the
trapezoid rule on even ln r nodes of :func:`mie_core.optics.size_distribution.ln_r_nodes`
(nested, so the automatic refinement reuses every radius computed); all radii of all
modes and all wavelengths go through :func:`mie_core.optics.mie.mie_batch` at once.

The forward peak. A table on an even θ grid interpolated linearly (what the shader
does) cannot hold the diffraction peak of large particles: for a 0.1 mm drop it is
~0.05° wide, narrower than the first cell even at 1024 samples, and carries about half
the scattered energy; for Martian dust on a 1° grid the linear interpolant overshoots the
convex forward lobe by ~1 %. With ``forward_peak="energy"`` (default) the forward lobe
[0, θ_c] (θ_c ≈ 60/x_eff, at least one cell, see :func:`_peak_region`) is integrated
separately with Gauss-Legendre nodes inside every cell (when the lobe spans fewer than
~20 cells, x_eff Δθ > 0.05; wider lobes are resolved as they are), and only the value
tabulated at
θ = 0 is changed, so that the linear interpolant over [0, θ_c] holds exactly that energy.
Every other sample is the exact P(θ_i). The table then integrates to 1 (test: within
0.1 % for every preset), and the peak itself is represented by its energy, not its
height. ``forward_peak="sample"`` keeps the exact point value at 0.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mie_core.errors import MieSkyError
from mie_core.optics.mie import AngularFunctions, mie_batch
from mie_core.optics.size_distribution import OPTICS_MOMENTS, _modes_and_fractions, ln_r_nodes

__all__ = [
    "BulkOptics",
    "mie_bulk_optics",
    "phase_integral",
    "linear_phase_weights",
    "default_wavelengths",
]


def default_wavelengths() -> np.ndarray:
    """The paper's 15 wavelengths, evenly spaced from 360 to 830 nm [m].

    Computed as CosmoScout VR does, λ_i = 360 nm + (830 nm − 360 nm)·i/14, so that the
    written CSV wavelengths match the original's digit for digit.
    """
    return np.array([0.36e-6 + (0.83e-6 - 0.36e-6) * i / 14.0 for i in range(15)])


@dataclass(frozen=True)
class BulkOptics:
    """Result of :func:`mie_bulk_optics`.

    Attributes
    ----------
    wavelengths : ndarray, shape (L,)
        Wavelengths [m].
    theta : ndarray, shape (T,)
        Scattering angles [rad].
    beta_sca, beta_abs : ndarray, shape (L,)
        Scattering and absorption coefficients [1/m].
    phase : ndarray, shape (L, T)
        Phase function [1/sr].
    g : ndarray, shape (L,)
        Asymmetry parameter (dimensionless, from the series, exact in θ).
    radii : ndarray, shape (K,)
        The quadrature radii used [m].
    radius_samples : int
        Radii per mode used (the last grid).
    """

    wavelengths: np.ndarray
    theta: np.ndarray
    beta_sca: np.ndarray
    beta_abs: np.ndarray
    phase: np.ndarray
    g: np.ndarray
    radii: np.ndarray
    radius_samples: int


def linear_phase_weights(theta: np.ndarray) -> np.ndarray:
    """Weights w_i with Σ w_i P_i = ∫ P̃ dΩ for P̃ linear in θ between samples [sr].

    Exact for the piecewise-linear interpolant in θ (with the sin θ of dΩ = 2π sin θ dθ):
    over [a, b] with h = b − a, ∫ (b−θ)/h sin θ dθ and ∫ (θ−a)/h sin θ dθ in closed form.

    Parameters
    ----------
    theta : ndarray, shape (T,)
        Scattering angles [rad], increasing.

    Returns
    -------
    ndarray, shape (T,)
        Weights w_i [sr].
    """
    th = np.asarray(theta, dtype=float)
    a, b = th[:-1], th[1:]
    h = b - a
    # ∫_a^b sinθ dθ = cos a − cos b;  ∫_a^b θ sinθ dθ = [sinθ − θ cosθ]_a^b
    i0 = np.cos(a) - np.cos(b)
    i1 = (np.sin(b) - b * np.cos(b)) - (np.sin(a) - a * np.cos(a))
    wr = (i1 - a * i0) / h          # weight of the right node
    wl = i0 - wr                    # weight of the left node
    w = np.zeros_like(th)
    w[:-1] += wl
    w[1:] += wr
    return 2 * np.pi * w


def phase_integral(theta, phase) -> np.ndarray:
    """∫ P dΩ of a tabulated phase function interpolated linearly in θ (dimensionless).

    Parameters
    ----------
    theta : array_like, shape (T,)
        Scattering angles [rad], increasing from 0 to π.
    phase : array_like, shape (..., T)
        Phase function [1/sr].

    Returns
    -------
    ndarray, shape (...)
        ∫ P dΩ (dimensionless).
    """
    return np.asarray(phase) @ linear_phase_weights(theta)


def _peak_region(theta: np.ndarray, x_eff: float, x_max: float):
    """Cells [0, θ_c] integrated separately, and Gauss-Legendre nodes/weights in them.

    θ_c covers the forward lobe and the diffraction rings that the even grid cannot
    follow: θ_c ≈ 60/x_eff rad (x_eff the size parameter of the effective radius at the
    longest wavelength; measured for rain at 1024 samples: 4/x_eff leaves 0.6 % of the
    energy misplaced, 40/x_eff 0.1 %, 80/x_eff and more ≤ 0.09 %), at least one cell and
    at most 30° or 64 cells.
    The first cell gets ``1.5 x_max Δθ + 8`` Gauss-Legendre nodes, the others
    ``0.75 x_max Δθ + 6`` (x_max: size parameter of the r⁴-weighted mean radius at the
    shortest wavelength; diffraction rings have a period of about π/x in θ, so that is
    ~2.4 nodes per ring). Measured against twice as many nodes: the energy in [0, θ_c]
    within 7e-12 of the scattered energy for rain, a near-monodisperse drop population
    (σ_ln r = 0.01) and an absorbing one (v_eff 0.02); half as many again leave 2e-7.
    """
    d = theta[1] - theta[0]
    tc = float(np.clip(60.0 / max(x_eff, 1e-9), d, np.radians(30.0)))
    cells = max(1, min(theta.size - 1, 64, int(np.ceil(tc / d - 1e-9))))
    ths, wts = [], []
    for c in range(cells):
        per = int(np.clip(np.ceil((1.5 if c == 0 else 0.75) * x_max * d) + (8 if c == 0 else 6),
                          6, 1024))
        t, w = np.polynomial.legendre.leggauss(per)
        th = theta[c] + 0.5 * d * (t + 1)
        ths.append(th)
        wts.append(0.5 * d * w * 2 * np.pi * np.sin(th))
    return cells, np.concatenate(ths), np.concatenate(wts)


class _Accumulator:
    """Running trapezoid sums over nested ln r grids of every mode (see module notes).

    For each mode the sums Σ p(s_i) f(r_i) over all nodes so far are kept for
    f = C_sca, C_abs, g C_sca and the intensity i(θ)/k²; doubling the grid adds only the
    new midpoints, so an adaptive refinement costs no more than its final grid.
    """

    def __init__(self, dist, index_fn, lam, theta, forward_peak):
        self.modes, self.fractions = _modes_and_fractions(dist)
        self.lam = lam
        self.m = np.asarray(index_fn(lam), dtype=complex)
        self.k = 2 * np.pi / lam
        self.theta = theta
        self.theta_all = theta
        self.sub = None
        L, nm = lam.size, len(self.modes)
        self.h = np.zeros(nm)
        self.csca = np.zeros((nm, L))
        self.cabs = np.zeros((nm, L))
        self.gcsca = np.zeros((nm, L))
        self.forward_peak = forward_peak
        self.inten = None
        self.radii = []
        self._r_eff = dist.moment(3) / dist.moment(2)

    def add(self, intervals: int, midpoints_only: bool):
        L = self.lam.size
        rs, ws, owner = [], [], []
        for j, mode in enumerate(self.modes):
            s, dens, h = ln_r_nodes(mode, intervals, midpoints_only, OPTICS_MOMENTS)
            rs.append(np.exp(s))
            ws.append(dens)
            owner.append(np.full(s.size, j))
            self.h[j] = h
        r = np.concatenate(rs)
        w = np.concatenate(ws)
        own = np.concatenate(owner)
        self.radii.append(r)
        R = r.size
        X = (self.k[:, None] * r[None, :]).ravel()
        if self.inten is None:
            x_eff = 2 * np.pi * self._r_eff / self.lam.max()
            d = self.theta[1] - self.theta[0]
            # a lobe wider than ~20 cells (x_eff Δθ < 0.05) is resolved by the grid itself
            if self.forward_peak == "energy" and self.theta.size >= 3 and x_eff * d > 0.05:
                # the largest sphere of the final grid is the largest of the first
                # sizes that shape the forward lobe: r_eff (its width) and the
                # r⁴-weighted mean radius (the rings the first cells must resolve)
                r4 = max(md.moment(5) / md.moment(4) for md in self.modes)
                cells, sub_th, sub_w = _peak_region(self.theta, x_eff,
                                                    float(self.k.max() * r4))
                self.theta_all = np.concatenate([self.theta, sub_th])
                self.sub = (cells, sub_w)
            self.inten = np.zeros((len(self.modes), L, self.theta_all.size))
            # the angular functions at theta_all, shared by every level; in float32, as
            # the radius quadrature's tolerance (2e-3) is far above their rounding (~1e-6,
            # mie module notes)
            self.angular = AngularFunctions(self.theta_all, single=True)
        M = np.repeat(self.m, R)
        nm = len(self.modes)
        # row (mode j, wavelength l) sums p(s) i / k² over that mode's radii at λ_l
        W = np.zeros((nm * L, L * R))
        for l in range(L):
            for j in range(nm):
                sel = own == j
                W[j * L + l, l * R:(l + 1) * R] = np.where(sel, w, 0.0) / self.k[l] ** 2
        res = mie_batch(M, X, self.theta_all, weights=W, angular=self.angular)
        area = np.pi * r * r
        qsca = res["qsca"].reshape(L, R)
        qabs = res["qabs"].reshape(L, R)
        gq = res["g"].reshape(L, R)
        for j in range(nm):
            wj = np.where(own == j, w, 0.0)
            self.csca[j] += (qsca * area) @ wj
            self.cabs[j] += (qabs * area) @ wj
            self.gcsca[j] += (qsca * area * gq) @ wj
        self.inten += res["intensity_sums"].reshape(nm, L, -1)

    def result(self, number_density):
        f = (self.fractions * self.h)[:, None]   # trapezoid: h Σ p(s_i) f(r_i)
        csca = (f * self.csca).sum(0)
        cabs = (f * self.cabs).sum(0)
        g = (f * self.gcsca).sum(0) / np.where(csca > 0, csca, 1.0)
        inten = (f[:, :, None] * self.inten).sum(0)
        with np.errstate(invalid="ignore", divide="ignore"):
            P = inten / csca[:, None]
        P = np.where(np.isfinite(P), P, 0.0)
        T = self.theta.size
        phase = P[:, :T].copy()
        if self.sub is not None:
            cells, sub_w = self.sub
            e_exact = P[:, T:] @ sub_w            # exact energy in [0, θ_c]
            wl = linear_phase_weights(self.theta[:cells + 1])
            e_rest = phase[:, 1:cells + 1] @ wl[1:]
            phase[:, 0] = np.maximum((e_exact - e_rest) / wl[0], 0.0)
        return number_density * csca, number_density * cabs, phase, g


def mie_bulk_optics(distribution, index, number_density: float, wavelengths=None,
                    theta=None, radius_samples: int | None = None, tolerance: float = 2e-3,
                    phase_tolerance: float = 1e-2, forward_peak: str = "energy",
                    max_radius_samples: int = 4097) -> BulkOptics:
    """β_sca, β_abs [1/m] and P(θ, λ) [1/sr] of a particle population by Mie theory.

    Parameters
    ----------
    distribution : LogNormal, ModifiedGamma or Multimodal
        Size distribution (radii in metres).
    index : callable
        ``index(wavelengths [m]) -> complex ndarray`` (see :mod:`mie_core.optics.refractive_index`).
    number_density : float
        Particles per m³ [1/m³] (at relative density 1).
    wavelengths : array_like, optional
        Wavelengths [m]; default :func:`default_wavelengths`.
    theta : array_like, optional
        Even grid of scattering angles [rad] from 0 to π; default 1024 samples.
    radius_samples : int, optional
        Radii per size mode. None: start at 32 and double until β_sca, β_abs change by
        less than ``tolerance`` (relative) and the phase table by less than ``tolerance``
        in ∫|ΔP| dΩ, up to ``max_radius_samples``.
    tolerance : float
        Relative accuracy target of the automatic radius count.
    forward_peak : {"energy", "sample"}
        How the first θ cell holds the diffraction peak (module notes).
    max_radius_samples : int
        Cap for the automatic radius count.

    Returns
    -------
    BulkOptics
    """
    lam = default_wavelengths() if wavelengths is None else np.atleast_1d(
        np.asarray(wavelengths, dtype=float))
    if lam.size == 0 or not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise MieSkyError(f"wavelengths must be a non-empty list of numbers > 0 [m], got "
                          f"{lam!r}")
    th = np.linspace(0, np.pi, 1024) if theta is None else np.asarray(theta, dtype=float)
    if th.ndim != 1 or th.size < 2 or abs(th[0]) > 1e-12 or abs(th[-1] - np.pi) > 1e-9:
        raise MieSkyError("theta must be an even grid from 0 to π with at least 2 samples")
    N = float(number_density)
    if not np.isfinite(N) or N < 0:
        raise MieSkyError(f"number_density = {number_density!r} is not allowed: it must be "
                          f">= 0 [1/m³]")
    if forward_peak not in ("energy", "sample"):
        raise MieSkyError(f"forward_peak must be 'energy' or 'sample', got {forward_peak!r}")
    acc = _Accumulator(distribution, index, lam, th, forward_peak)
    if radius_samples is not None:
        n = int(radius_samples)
        if n < 4:
            raise MieSkyError(f"radius_samples must be an integer >= 4, got {radius_samples!r}")
        acc.add(n - 1, False)
        bs, ba, ph, g = acc.result(N)
        return BulkOptics(lam, th, bs, ba, ph, g, np.concatenate(acc.radii), n)
    wq = linear_phase_weights(th)
    intervals = 32
    acc.add(intervals, False)
    prev = acc.result(N)
    while True:
        intervals *= 2
        acc.add(intervals, True)
        cur = acc.result(N)
        ext = np.maximum(cur[0] + cur[1], 1e-300)
        d_beta = max(np.max(np.abs(cur[0] - prev[0]) / ext),
                     np.max(np.abs(cur[1] - prev[1]) / ext))
        d_phase = np.max(np.abs(cur[2] - prev[2]) @ wq)
        if (d_beta < tolerance and d_phase < phase_tolerance) or \
                intervals + 1 >= max_radius_samples:
            break
        prev = cur
    bs, ba, ph, g = cur
    return BulkOptics(lam, th, bs, ba, ph, g, np.concatenate(acc.radii), intervals + 1)
