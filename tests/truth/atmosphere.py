"""The truth's description of an atmosphere, and the ONE adapter to the project.

:class:`TruthAtmosphere` is a plain frozen dataclass of numpy arrays and density callables;
everything in :mod:`tests.truth` works from it alone. :func:`from_preset` fills it from a
preset through the project's optics layer (``mie_core.spec``, ``mie_core.optics``,
``mie_core.spectrum``), exactly as ``mie_core.precompute.build_optics`` does for the bake:
β_sca and β_abs of each constituent at relative density 1 times the constituent's
``amount``, the phase table on an even θ grid, the density profile ρ(h). That is the shared
input; nothing after it (geometry, quadrature, transport) comes from the project.

All ``mie_core`` imports of the truth code are inside :func:`from_preset` (the only place
whose imports need fixing if the project's modules move).

Units: radii and altitudes [m], β [1/m], phase [1/sr], wavelengths [nm], solar irradiance
[W·m⁻²·nm⁻¹] at the planet's distance (``solar = 1`` gives radiance per unit irradiance).
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass

import numpy as np

#: Bumped whenever a change of the truth code changes its results (part of cache keys).
TRUTH_VERSION = "1"


@dataclass(frozen=True)
class TruthAtmosphere:
    """One atmosphere: C constituents at L wavelengths, phase tables on T angles.

    Attributes
    ----------
    name : str
    bottom_radius, top_radius : float
        Ground and top-of-atmosphere radii R0, R1 [m].
    ground_albedo : float
        Lambertian ground reflectance a (BRDF a/π).
    wavelengths_nm : (L,) ndarray
    solar : (L,) ndarray
        Solar spectral irradiance on a surface normal to the beam [W·m⁻²·nm⁻¹].
    names : tuple of str, length C
    beta_sca, beta_abs : (C, L) ndarray
        Scattering and absorption coefficients [1/m] where ρ_c = 1 (``amount`` included).
    theta : (T,) ndarray
        Even grid of scattering angles 0..π [rad].
    phase : (C, L, T) ndarray
        Phase functions [1/sr], ∫P dΩ = 1 (to the table's accuracy).
    densities : tuple of callables, length C
        ρ_c(h [m]) → relative density (vectorised over numpy arrays).
    breakpoints_m : (K,) ndarray
        Altitudes [m] where some ρ_c has a kink (tent peaks and feet, layer tops,
        tabulated nodes); quadratures put interval boundaries there.
    key : str
        A content hash (preset content, wavelengths, θ grid, truth version) for caches.
    """

    name: str
    bottom_radius: float
    top_radius: float
    ground_albedo: float
    wavelengths_nm: np.ndarray
    solar: np.ndarray
    names: tuple
    beta_sca: np.ndarray
    beta_abs: np.ndarray
    theta: np.ndarray
    phase: np.ndarray
    densities: tuple
    breakpoints_m: np.ndarray
    key: str = ""

    # --- derived quantities (pure numpy) --------------------------------------------------
    @property
    def beta_ext(self) -> np.ndarray:
        """(C, L) extinction coefficients [1/m] at ρ = 1."""
        return self.beta_sca + self.beta_abs

    @property
    def n_constituents(self) -> int:
        return len(self.names)

    @property
    def thickness(self) -> float:
        """Atmosphere thickness R1 − R0 [m]."""
        return self.top_radius - self.bottom_radius

    def rho(self, h) -> np.ndarray:
        """Relative densities, shape (C,) + h.shape, at altitudes h [m]."""
        h = np.asarray(h, float)
        return np.stack([np.broadcast_to(np.asarray(d(h), float), h.shape) for d in self.densities])

    def sigma(self, h, which: str = "ext") -> np.ndarray:
        """Coefficients Σ_c β_c ρ_c(h) [1/m], shape h.shape + (L,); ``which`` in
        {"ext", "sca", "abs"}."""
        beta = {"ext": self.beta_ext, "sca": self.beta_sca, "abs": self.beta_abs}[which]
        return np.einsum("c...,cl->...l", self.rho(h), beta)

    def phase_at(self, cos_theta) -> np.ndarray:
        """Phase functions [1/sr] at cos θ, linear interpolation in θ of the table (as the
        project's ``ConstituentOptics.phase_at``). Shape (C, L) + cos_theta.shape."""
        theta = np.arccos(np.clip(np.asarray(cos_theta, float), -1.0, 1.0))
        n = self.theta.size
        t = theta / np.pi * (n - 1)
        i0 = np.clip(np.floor(t).astype(int), 0, n - 2)
        w = t - i0
        return self.phase[:, :, i0] * (1.0 - w) + self.phase[:, :, i0 + 1] * w

    def phase_norm(self) -> np.ndarray:
        """(C, L) 2π∫ P(θ) sinθ dθ of the linearly interpolated tables (exact integral of the
        piecewise-linear interpolant; 1 up to the table's resolution)."""
        return 2.0 * np.pi * cell_integrals(self.theta, self.phase).sum(-1)

    def at_wavelength(self, index: int) -> "TruthAtmosphere":
        """The same atmosphere at one wavelength (L = 1)."""
        s = slice(index, index + 1)
        return dataclasses.replace(self, wavelengths_nm=self.wavelengths_nm[s], solar=self.solar[s],
                                   beta_sca=self.beta_sca[:, s], beta_abs=self.beta_abs[:, s],
                                   phase=self.phase[:, s], key=f"{self.key}@{index}")

    def replace(self, **changes) -> "TruthAtmosphere":
        """A modified copy (e.g. ``ground_albedo=0``); the cache key records the change."""
        tag = json.dumps({k: (v.tolist() if isinstance(v, np.ndarray) else repr(v))
                          for k, v in sorted(changes.items())}, sort_keys=True)
        return dataclasses.replace(self, **changes,
                                   key=hashlib.sha256((self.key + tag).encode()).hexdigest()[:20])


def cell_integrals(theta: np.ndarray, phase: np.ndarray) -> np.ndarray:
    """∫_{θk}^{θk+1} P̃(θ) sinθ dθ for each cell of the linear interpolant P̃ of ``phase``
    (..., T) on ``theta`` (T,): shape (..., T−1). Uses ∫ sin = −cos and
    ∫ (θ − a) sinθ dθ = [sinθ − θ cosθ] − a [−cosθ]."""
    a, b = theta[:-1], theta[1:]
    pa, pb = phase[..., :-1], phase[..., 1:]
    i0 = np.cos(a) - np.cos(b)
    i1 = (np.sin(b) - b * np.cos(b)) - (np.sin(a) - a * np.cos(a)) - a * i0
    return pa * i0 + (pb - pa) / (b - a) * i1


def _key(payload: dict) -> str:
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _density_breakpoints(profile, top: float) -> list[float]:
    """Kink altitudes of a ``mie_core.density.DensityProfile``-like object (duck-typed on
    its ``modes``' ``kind`` and parameters)."""
    points = []
    for m in getattr(profile, "modes", ()):
        kind = getattr(m, "kind", "")
        if kind == "tent":
            points += [m.peak_altitude - m.half_width, m.peak_altitude, m.peak_altitude + m.half_width]
        elif kind == "constant_exponential":
            points.append(m.top)
        elif kind == "tabulated":
            points += list(m.altitudes)
    return [float(p) for p in points if 0.0 < p < top]


def from_preset(name: str, wavelengths_nm=(680.0, 550.0, 440.0), theta_samples: int = 4097,
                solar: bool = True) -> TruthAtmosphere:
    """The truth's atmosphere for a project preset (name or .toml path).

    ``theta_samples`` is the phase-table resolution (default 4097: 0.044°, finer than any
    bake tier's). ``solar``: True uses the preset's solar spectrum
    (``mie_core.spectrum.solar_irradiance``) so radiances are in W·m⁻²·sr⁻¹·nm⁻¹; False sets
    E_sun = 1 (radiance per unit solar irradiance).
    """
    # The only mie_core imports of the truth code (the shared optics input).
    from mie_core.optics.registry import compute_optics
    from mie_core.optics.base import theta_grid
    from mie_core.atmosphere.spec import load_preset
    from mie_core.color.spectrum import solar_irradiance

    spec = load_preset(name)
    lam = np.asarray(wavelengths_nm, float)
    theta = theta_grid(theta_samples)
    p = spec.planet
    beta_sca, beta_abs, phase, dens, names, breaks = [], [], [], [], [], []
    thickness = p.top_radius - p.bottom_radius
    for c in spec.constituents:  # as mie_core.precompute.build_optics
        o = compute_optics(c.name, c.model, c.params, lam * 1e-9, theta)
        beta_sca.append(np.asarray(o.beta_sca, float) * c.amount)
        beta_abs.append(np.asarray(o.beta_abs, float) * c.amount)
        phase.append(np.asarray(o.phase, float))
        dens.append(c.density)
        names.append(c.name)
        breaks += _density_breakpoints(c.density, thickness)
    e_sun = (solar_irradiance(p.solar_irradiance, lam, p.sun_distance_au) if solar
             else np.ones_like(lam))
    key = _key({"spec": spec.canonical_json(), "lam": lam.tolist(), "theta": int(theta_samples),
                "solar": bool(solar), "truth": TRUTH_VERSION})
    return TruthAtmosphere(
        name=spec.name, bottom_radius=float(p.bottom_radius), top_radius=float(p.top_radius),
        ground_albedo=float(p.ground_albedo), wavelengths_nm=lam,
        solar=np.asarray(e_sun, float), names=tuple(names), beta_sca=np.array(beta_sca),
        beta_abs=np.array(beta_abs), theta=np.asarray(theta, float), phase=np.array(phase),
        densities=tuple(dens), breakpoints_m=np.array(sorted(set(breaks))), key=key)


# --- synthetic atmospheres for validation (no project code) ------------------------------

def _constant(h):
    return np.ones_like(np.asarray(h, float))


def isotropic_phase(theta: np.ndarray, n_lambda: int = 1) -> np.ndarray:
    """(L, T) table of the isotropic phase function 1/(4π)."""
    return np.full((n_lambda, theta.size), 1.0 / (4.0 * np.pi))


def rayleigh_phase(theta: np.ndarray, depolarization: float = 0.0, n_lambda: int = 1) -> np.ndarray:
    """(L, T) Rayleigh phase with depolarisation δ (Chandrasekhar 1950):
    P = 3/(16π(1+2γ)) ((1+3γ) + (1−γ) cos²θ), γ = δ/(2−δ)."""
    g = depolarization / (2.0 - depolarization)
    p = 3.0 / (16.0 * np.pi * (1.0 + 2.0 * g)) * ((1.0 + 3.0 * g) + (1.0 - g) * np.cos(theta) ** 2)
    return np.broadcast_to(p, (n_lambda, theta.size)).copy()


def henyey_greenstein_phase(theta: np.ndarray, g: float, n_lambda: int = 1) -> np.ndarray:
    """(L, T) Henyey-Greenstein phase (1−g²)/(4π(1+g²−2g cosθ)^{3/2})."""
    p = (1 - g * g) / (4 * np.pi * (1 + g * g - 2 * g * np.cos(theta)) ** 1.5)
    return np.broadcast_to(p, (n_lambda, theta.size)).copy()


def homogeneous_layer(thickness: float, beta_sca, beta_abs=0.0, phase=None, *,
                      bottom_radius: float = 1e9, ground_albedo: float = 0.0,
                      theta_samples: int = 2049, solar: float = 1.0,
                      name: str = "homogeneous") -> TruthAtmosphere:
    """One constituent of constant density (ρ = 1) between R0 and R0 + ``thickness``.

    ``beta_sca``, ``beta_abs`` [1/m] scalars or (L,); ``phase`` an (L, T) table on the even
    θ grid of ``theta_samples`` (default isotropic). A huge ``bottom_radius`` (default 1e9 m)
    approximates a plane-parallel slab.
    """
    bs = np.atleast_1d(np.asarray(beta_sca, float))
    ba = np.broadcast_to(np.atleast_1d(np.asarray(beta_abs, float)), bs.shape).copy()
    theta = np.linspace(0.0, np.pi, theta_samples)
    ph = isotropic_phase(theta, bs.size) if phase is None else np.asarray(phase, float)
    key = _key({"homog": [thickness, bs.tolist(), ba.tolist(), bottom_radius, ground_albedo,
                          solar, hashlib.sha256(ph.tobytes()).hexdigest()], "truth": TRUTH_VERSION})
    return TruthAtmosphere(
        name=name, bottom_radius=float(bottom_radius), top_radius=float(bottom_radius + thickness),
        ground_albedo=float(ground_albedo), wavelengths_nm=np.full(bs.size, 550.0),
        solar=np.full(bs.size, float(solar)), names=("layer",), beta_sca=bs[None, :],
        beta_abs=ba[None, :], theta=theta, phase=ph[None], densities=(_constant,),
        breakpoints_m=np.array([]), key=key)


__all__ = ["TruthAtmosphere", "from_preset", "homogeneous_layer", "isotropic_phase",
           "rayleigh_phase", "henyey_greenstein_phase", "cell_integrals", "TRUTH_VERSION"]
