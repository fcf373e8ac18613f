"""Particle size distributions and the radius quadratures that average over them.

A size distribution n(r) [1/m] is a probability density of the radius r [m] (∫ n dr = 1).
Three families (Hansen & Travis 1974, "Light scattering in planetary atmospheres", Space
Sci. Rev. 16, 527, Sec. 2.1):

- :class:`LogNormal`: ln r is normal with mean ``mean_ln_r`` (ln of metres) and standard
  deviation ``sigma_ln_r``.
- :func:`modified_lognormal`: the same family given by effective radius r_eff [m] and
  effective variance v_eff: σ² = ln(1 + v_eff), μ = ln r_eff − 2.5 σ² (Hansen & Travis
  eq. 2.56–2.57; the relation CosmoScout VR uses for ``modifiedLogNormal``).
- :class:`ModifiedGamma`: n(r) ∝ r^((1−3v)/v) exp(−r/(r_eff v)) (Hansen & Travis eq. 2.56),
  i.e. a gamma density with shape (1 − 2v)/v and scale r_eff·v.

:class:`Multimodal` mixes modes by relative number density.

Quadrature. Mie averages ∫ f(r) n(r) dr are done with the trapezoid rule on even nodes
in s = ln r (nested: doubling keeps the old nodes) over the interval that holds all but
~1e-7 of the weight of n(r) r^k for the moments k = 0, 2 (cross-sections) and 4 (the
forward diffraction peak); optics use only k = 2 and 4 (:data:`OPTICS_MOMENTS`), which
drops optically negligible tiny particles. The integrand decays smoothly to ~1e-6 of its
peak at both ends, where the trapezoid rule converges like a spectral rule; it also
copes best with the unresolved Mie ripple.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mie_core.errors import MieSkyError

__all__ = [
    "LogNormal",
    "ModifiedGamma",
    "Multimodal",
    "modified_lognormal",
    "radius_quadrature",
    "ln_r_nodes",
    "OPTICS_MOMENTS",
]

#: Relative density (of ln r, weighted by r^k) below which the tails are cut off; the
#: mass left out is below ~1e-7 of every covered moment.
_TAIL = 1e-6
#: Moments (powers of r) whose tails must be covered: 0 (number), 2 (cross-sections),
#: 4 (the forward diffraction peak, i(0) ∝ x⁴ for large spheres).
_MOMENTS = (0.0, 2.0, 4.0)
#: Moments that matter for optics: cross-sections weigh by at least r² (C_sca ∝ r⁶ and
#: C_abs ∝ r³ for small spheres, ∝ r² for large ones) and the forward peak by r⁴.
OPTICS_MOMENTS = (2.0, 4.0)


def _positive(name, value, allow_zero=False):
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise MieSkyError(f"{name} must be a number, got {value!r}") from exc
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise MieSkyError(f"{name} = {value!r} is not allowed: it must be a finite number "
                          f"{'>= 0' if allow_zero else '> 0'}")
    return v


@dataclass(frozen=True)
class LogNormal:
    """Log-normal size distribution: ln r ~ Normal(mean_ln_r, sigma_ln_r²).

    Parameters
    ----------
    mean_ln_r : float
        Mean of ln(r / 1 m) (e.g. −16.316 for a median radius of 82 nm).
    sigma_ln_r : float
        Standard deviation of ln r (dimensionless), > 0.
    """

    mean_ln_r: float
    sigma_ln_r: float

    def __post_init__(self):
        try:
            mu = float(self.mean_ln_r)
        except (TypeError, ValueError) as exc:
            raise MieSkyError(f"mean_ln_r must be a number, got {self.mean_ln_r!r}") from exc
        if not math.isfinite(mu) or not (-50.0 < mu < 5.0):
            raise MieSkyError(f"mean_ln_r = {self.mean_ln_r!r} is not allowed: it is ln of "
                              f"the radius in metres and must lie in (-50, 5)")
        s = _positive("sigma_ln_r", self.sigma_ln_r)
        if s > 3:
            raise MieSkyError(f"sigma_ln_r = {s} is not allowed: it must be in (0, 3]")
        object.__setattr__(self, "mean_ln_r", mu)
        object.__setattr__(self, "sigma_ln_r", s)

    def log_density_ln_r(self, s: np.ndarray) -> np.ndarray:
        """ln of the density of s = ln r (per unit ln r).

        Parameters
        ----------
        s : ndarray
            ln r [ln m].

        Returns
        -------
        ndarray
            ln of the density per unit ln r.
        """
        z = (np.asarray(s) - self.mean_ln_r) / self.sigma_ln_r
        return -0.5 * z * z - math.log(self.sigma_ln_r * math.sqrt(2 * math.pi))

    def pdf(self, r) -> np.ndarray:
        """Number density n(r) [1/m] (normalised to 1) at radii r [m].

        Parameters
        ----------
        r : array_like
            Radii [m] (0 where r ≤ 0).

        Returns
        -------
        ndarray
            n(r) [1/m].
        """
        r = np.asarray(r, dtype=float)
        rr = np.maximum(r, 1e-300)
        return np.where(r > 0, np.exp(self.log_density_ln_r(np.log(rr))) / rr, 0.0)

    def moment(self, k: float) -> float:
        """<r^k> [m^k] (analytic: exp(kμ + k²σ²/2)).

        Parameters
        ----------
        k : float
            Order of the moment.

        Returns
        -------
        float
            <r^k> [m^k].
        """
        return math.exp(k * self.mean_ln_r + 0.5 * (k * self.sigma_ln_r) ** 2)

    @property
    def effective_radius(self) -> float:
        """r_eff = <r³>/<r²> [m]."""
        return self.moment(3) / self.moment(2)

    @property
    def effective_variance(self) -> float:
        """v_eff = <r⁴><r²>/<r³>² − 1 (dimensionless)."""
        return self.moment(4) * self.moment(2) / self.moment(3) ** 2 - 1.0

    def support_ln_r(self, moments=_MOMENTS) -> tuple[float, float]:
        """Interval of ln r outside which the tail of every r^k-weighted density (k in
        ``moments``) is below ~1e-6 of its peak (~1e-7 of the moment).

        Parameters
        ----------
        moments : sequence of float
            The orders k.

        Returns
        -------
        lo, hi : float
            The interval of ln r [ln m].
        """
        t = math.sqrt(-2 * math.log(_TAIL))
        s2 = self.sigma_ln_r ** 2
        lo = self.mean_ln_r + min(moments) * s2 - t * self.sigma_ln_r
        hi = self.mean_ln_r + max(moments) * s2 + t * self.sigma_ln_r
        return lo, hi


def modified_lognormal(effective_radius: float, effective_variance: float) -> LogNormal:
    """Log-normal distribution given by effective radius [m] and effective variance.

    σ² = ln(1 + v_eff), mean of ln r = ln r_eff − 2.5 σ² (Hansen & Travis 1974, eq. 2.57).

    Parameters
    ----------
    effective_radius : float
        r_eff = <r³>/<r²> [m], > 0.
    effective_variance : float
        v_eff (dimensionless), > 0.
    """
    r = _positive("effective_radius", effective_radius)
    v = _positive("effective_variance", effective_variance)
    if r > 0.1:
        raise MieSkyError(f"effective_radius = {r!r} m is not allowed: it must be in metres "
                          f"and below 0.1 m")
    s2 = math.log1p(v)
    return LogNormal(math.log(r) - 2.5 * s2, math.sqrt(s2))


@dataclass(frozen=True)
class ModifiedGamma:
    """Modified gamma distribution of Hansen & Travis (1974, eq. 2.56).

    n(r) = C r^((1−3v)/v) exp(−r/(r_eff v)); a gamma density with shape α = (1−2v)/v and
    scale b = r_eff v.

    Parameters
    ----------
    effective_radius : float
        r_eff [m], > 0.
    effective_variance : float
        v_eff (dimensionless), 0 < v < 0.5.
    """

    effective_radius: float
    effective_variance: float

    def __post_init__(self):
        r = _positive("effective_radius", self.effective_radius)
        v = _positive("effective_variance", self.effective_variance)
        if r > 0.1:
            raise MieSkyError(f"effective_radius = {r!r} m is not allowed: it must be in "
                              f"metres and below 0.1 m")
        if v >= 0.5:
            raise MieSkyError(f"effective_variance = {v!r} is not allowed for a modified "
                              f"gamma distribution: it must be in (0, 0.5)")
        object.__setattr__(self, "effective_radius", r)
        object.__setattr__(self, "effective_variance", v)

    @property
    def shape(self) -> float:
        """Gamma shape α = (1 − 2v)/v (dimensionless)."""
        return (1 - 2 * self.effective_variance) / self.effective_variance

    @property
    def scale(self) -> float:
        """Gamma scale b = r_eff v [m]."""
        return self.effective_radius * self.effective_variance

    def log_density_ln_r(self, s: np.ndarray) -> np.ndarray:
        """ln of the density of s = ln r: α s − e^s/b − α ln b − lnΓ(α).

        Parameters
        ----------
        s : ndarray
            ln r [ln m].

        Returns
        -------
        ndarray
            ln of the density per unit ln r.
        """
        s = np.asarray(s, dtype=float)
        a, b = self.shape, self.scale
        return a * (s - math.log(b)) - np.exp(s) / b - math.lgamma(a)

    def pdf(self, r) -> np.ndarray:
        """Number density n(r) [1/m] (normalised to 1) at radii r [m].

        Parameters
        ----------
        r : array_like
            Radii [m] (0 where r ≤ 0).

        Returns
        -------
        ndarray
            n(r) [1/m].
        """
        r = np.asarray(r, dtype=float)
        rr = np.maximum(r, 1e-300)
        return np.where(r > 0, np.exp(self.log_density_ln_r(np.log(rr))) / rr, 0.0)

    def moment(self, k: float) -> float:
        """<r^k> [m^k] = b^k Γ(α + k)/Γ(α).

        Parameters
        ----------
        k : float
            Order of the moment.

        Returns
        -------
        float
            <r^k> [m^k].
        """
        a, b = self.shape, self.scale
        return math.exp(k * math.log(b) + math.lgamma(a + k) - math.lgamma(a))

    def support_ln_r(self, moments=_MOMENTS) -> tuple[float, float]:
        """Interval of ln r outside which the tail of every r^k-weighted density (k in
        ``moments``) is below ~1e-6 of its peak (~1e-7 of the moment).

        Parameters
        ----------
        moments : sequence of float
            The orders k.

        Returns
        -------
        lo, hi : float
            The interval of ln r [ln m].
        """
        a, b = self.shape, self.scale
        # scan the log-density of ln r weighted by r^k on a generous grid
        s = np.linspace(math.log(b) - 60.0 / max(a, 0.5) - 10, math.log(b * (a + 7)) + 6, 6000)
        lo, hi = np.inf, -np.inf
        for k in moments:
            ld = self.log_density_ln_r(s) + k * s
            keep = ld > ld.max() + math.log(_TAIL)
            lo = min(lo, s[keep][0])
            hi = max(hi, s[keep][-1])
        return float(lo), float(hi)


@dataclass(frozen=True)
class Multimodal:
    """A mixture of size modes weighted by relative number density.

    Parameters
    ----------
    modes : sequence of LogNormal or ModifiedGamma
        The size modes.
    relative_number_densities : sequence of float
        Relative number density of each mode (≥ 0, not all 0); normalised internally.
    """

    modes: tuple
    relative_number_densities: tuple

    def __post_init__(self):
        modes = tuple(self.modes)
        rel = tuple(self.relative_number_densities)
        if len(modes) == 0:
            raise MieSkyError("a size distribution needs at least one size mode, got none")
        if len(rel) != len(modes):
            raise MieSkyError(f"{len(modes)} size modes but {len(rel)} relative number "
                              f"densities; give one per mode")
        rel = tuple(_positive("relative_number_density", w, allow_zero=True) for w in rel)
        if sum(rel) <= 0:
            raise MieSkyError("relative number densities of the size modes are all 0; at "
                              "least one must be > 0")
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "relative_number_densities", rel)

    @property
    def fractions(self) -> np.ndarray:
        """Number fraction of each mode (sums to 1)."""
        w = np.asarray(self.relative_number_densities, dtype=float)
        return w / w.sum()

    def pdf(self, r) -> np.ndarray:
        """Mixture number density n(r) [1/m] (normalised to 1).

        Parameters
        ----------
        r : array_like
            Radii [m].

        Returns
        -------
        ndarray
            n(r) [1/m].
        """
        return sum(f * m.pdf(r) for f, m in zip(self.fractions, self.modes))

    def moment(self, k: float) -> float:
        """<r^k> [m^k] of the mixture.

        Parameters
        ----------
        k : float
            Order of the moment.

        Returns
        -------
        float
            <r^k> [m^k].
        """
        return float(sum(f * m.moment(k) for f, m in zip(self.fractions, self.modes)))


def _modes_and_fractions(distribution):
    if isinstance(distribution, Multimodal):
        return distribution.modes, distribution.fractions
    if isinstance(distribution, (LogNormal, ModifiedGamma)):
        return (distribution,), np.ones(1)
    raise MieSkyError(f"not a size distribution: {distribution!r}")


def ln_r_nodes(mode, intervals: int, midpoints_only: bool = False, moments=_MOMENTS):
    """Even nodes s = ln r [ln m] of the trapezoid rule over a mode's support.

    The trapezoid weights are h·density (the end nodes, where the density is ~1e-6 of its
    peak, are not halved).

    Parameters
    ----------
    mode : LogNormal or ModifiedGamma
        The size mode.
    intervals : int
        Number of intervals of the rule.
    midpoints_only : bool
        Only the nodes that the rule with ``intervals`` has and the rule with
        ``intervals/2`` lacks (the nested refinement).
    moments : sequence of float
        The orders k whose r^k-weighted tails bound the support (see ``support_ln_r``).

    Returns
    -------
    s : ndarray
        The nodes ln r [ln m].
    density : ndarray
        Density of s per unit ln r.
    h : float
        Node spacing [ln m].
    """
    lo, hi = mode.support_ln_r(moments)
    h = (hi - lo) / intervals
    s = lo + h * np.arange(intervals + 1)
    if midpoints_only:
        s = s[1::2]
    return s, np.exp(mode.log_density_ln_r(s)), h


def radius_quadrature(distribution, samples: int = 256, rule: str = "trapezoid",
                      moments=_MOMENTS):
    """Radii and weights for averages over a size distribution.

    Σ_i w_i f(r_i) ≈ ∫ f(r) n(r) dr (for a :class:`Multimodal`, the number-fraction
    weighted sum over modes). The weights are not renormalised: Σ w_i falls short of 1
    by the number fraction outside the support (< 1e-7 for the default ``moments``; with
    ``moments=OPTICS_MOMENTS`` the optically negligible smallest particles are left out).

    ``rule="trapezoid"`` (default): ``samples`` even nodes in s = ln r over each mode's
    :meth:`support_ln_r`. The integrand n(r) f(r) dr = p(s) f(e^s) ds decays to ~1e-6 of
    its peak at both ends, so the trapezoid rule converges like a spectral rule for smooth
    f, and it copes best with the unresolved Mie ripple (measured: for Martian dust at
    830 nm, 1000 nodes give 2e-5 relative in <C_sca> against 3e-4 for panels of
    Gauss-Legendre). ``rule="gauss-legendre"``: panels of 16 Gauss-Legendre nodes.

    Parameters
    ----------
    distribution : LogNormal, ModifiedGamma or Multimodal
        The size distribution.
    samples : int
        Radii per mode (≥ 4).
    rule : {"trapezoid", "gauss-legendre"}
    moments : tuple of float
        Powers k of r whose r^k-weighted tails the support must cover.

    Returns
    -------
    radii : ndarray, shape (K,)
        Radii [m], ascending within each mode.
    weights : ndarray, shape (K,)
        Number-fraction weights (dimensionless).
    """
    try:
        samples = int(samples)
    except (TypeError, ValueError) as exc:
        raise MieSkyError(f"radius samples must be an integer >= 4, got {samples!r}") from exc
    if samples < 4:
        raise MieSkyError(f"radius samples must be an integer >= 4, got {samples!r}")
    if rule not in ("trapezoid", "gauss-legendre"):
        raise MieSkyError(f"quadrature rule must be 'trapezoid' or 'gauss-legendre', got "
                          f"{rule!r}")
    modes, fr = _modes_and_fractions(distribution)
    radii, weights = [], []
    for mode, f in zip(modes, fr):
        if f == 0:
            continue
        if rule == "trapezoid":
            s, dens, h = ln_r_nodes(mode, samples - 1, moments=moments)
            wt = h * dens
        else:
            npan = max(1, math.ceil(samples / 16))
            per = max(2, math.ceil(samples / npan))
            t, w = np.polynomial.legendre.leggauss(per)
            lo, hi = mode.support_ln_r(moments)
            edges = np.linspace(lo, hi, npan + 1)
            half = 0.5 * (edges[1:] - edges[:-1])
            mid = 0.5 * (edges[1:] + edges[:-1])
            s = (mid[:, None] + half[:, None] * t[None, :]).ravel()
            wt = (half[:, None] * w[None, :]).ravel() * np.exp(mode.log_density_ln_r(s))
        radii.append(np.exp(s))
        weights.append(f * wt)
    return np.concatenate(radii), np.concatenate(weights)
