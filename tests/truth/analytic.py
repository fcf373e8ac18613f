"""Closed-form and published reference results for the validation tests (no project code).

- :func:`chandrasekhar_h`: Chandrasekhar's H-function for isotropic scattering with
  single-scattering albedo ϖ, from its closed-form integral representation
  H(μ) = exp[−(μ/π) ∫_0^{π/2} ln(1 − ϖ θ cot θ) / (cos²θ + μ² sin²θ) dθ]
  (Chandrasekhar 1950, *Radiative Transfer*, Ch. V; the representation Kawabata & Limaye
  2011, Astrophys. Space Sci. 332, 365, evaluate by Gauss-Legendre quadrature), here with
  2000 nodes. Cross-checks: :func:`chandrasekhar_h_iterative` (the nonlinear integral
  equation 1/H(μ) = √(1 − ϖ) + (ϖ/2) ∫_0^1 μ' H(μ')/(μ + μ') dμ', ϖ < 1), the exact zeroth
  moment ∫_0^1 H dμ = (2/ϖ)(1 − √(1 − ϖ)), and the tabulated conservative value
  H(1) = 2.9078 (ϖ = 1; Chandrasekhar 1950, table of H for isotropic scattering).
- :func:`semi_infinite_reflection`: the diffusely reflected radiance of a semi-infinite,
  plane-parallel, isotropically scattering medium (Chandrasekhar 1950):
  I(μ; μ0) = E ϖ/(4π) · μ0/(μ + μ0) · H(μ) H(μ0), for a beam of irradiance E (on a surface
  normal to it) incident at μ0 (Chandrasekhar writes πF = E: I = (ϖF/4) μ0/(μ+μ0) H H).
- :func:`semi_infinite_plane_albedo`: A(μ0) = 1 − √(1 − ϖ) H(μ0).
- :func:`slab_single_scattering_up`: single scattering seen from the bottom of a
  homogeneous plane-parallel slab looking up at μ > 0 with the sun at μ0 > 0:
  L = E β_s P(θ) e^{−τ0/μ0} ∫_0^{H/μ} exp(−β_e t (1 − μ/μ0)) dt.
"""
from __future__ import annotations

import numpy as np

#: Tabulated H(1) for conservative isotropic scattering (Chandrasekhar 1950).
H1_CONSERVATIVE = 2.9078


def chandrasekhar_h(mu, albedo: float, nodes: int = 2000):
    """H(μ) for isotropic scattering, albedo 0 < ϖ ≤ 1, by the integral representation."""
    x, wq = np.polynomial.legendre.leggauss(nodes)
    th = (x + 1.0) * np.pi / 4.0
    wt = wq * np.pi / 4.0
    f = np.log(1.0 - albedo * th / np.tan(th))
    mu = np.asarray(mu, float)
    denom = np.cos(th) ** 2 + mu[..., None] ** 2 * np.sin(th) ** 2
    return np.exp(-(mu / np.pi) * (f * wt / denom).sum(-1))


def chandrasekhar_h_iterative(mu, albedo: float, nodes: int = 200, tol: float = 1e-13):
    """H(μ) for ϖ < 1 by fixed-point iteration of the nonlinear integral equation (for ϖ = 1
    that form has spurious solutions; use :func:`chandrasekhar_h`)."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    # nodes clustered towards μ = 0, where H has a μ ln μ term: μ = u²
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    m, wm = u * u, 2.0 * u * wu
    root = np.sqrt(max(1.0 - albedo, 0.0))
    H = np.ones_like(m)
    for _ in range(10000):
        integral = (wm * m * H / (m[:, None] + m[None, :])).sum(1)
        H_new = 1.0 / (root + 0.5 * albedo * integral)
        if np.max(np.abs(H_new - H)) < tol:
            H = H_new
            break
        H = H_new
    mu = np.asarray(mu, float)
    integral = (wm * m * H / (mu[..., None] + m)).sum(-1)
    return 1.0 / (root + 0.5 * albedo * integral)


def h_moment0(albedo: float, nodes: int = 200) -> float:
    """∫_0^1 H(μ) dμ by quadrature (to compare with (2/ϖ)(1 − √(1 − ϖ)))."""
    x, w = np.polynomial.legendre.leggauss(nodes)
    u, wu = 0.5 * (x + 1.0), 0.5 * w
    return float((2.0 * u * wu * chandrasekhar_h(u * u, albedo)).sum())


def semi_infinite_reflection(mu, mu0, albedo: float, irradiance: float = 1.0):
    """Reflected radiance of a semi-infinite isotropic medium (see the module docstring)."""
    return (irradiance * albedo / (4.0 * np.pi) * mu0 / (mu + mu0)
            * chandrasekhar_h(mu, albedo) * chandrasekhar_h(mu0, albedo))


def semi_infinite_plane_albedo(mu0, albedo: float):
    """Plane albedo 1 − √(1 − ϖ) H(μ0) of a semi-infinite isotropic medium."""
    return 1.0 - np.sqrt(1.0 - albedo) * chandrasekhar_h(mu0, albedo)


def slab_single_scattering_up(irradiance, beta_s, beta_e, phase_value, thickness, mu, mu0):
    """Single scattering at the bottom of a homogeneous slab looking up (μ, μ0 > 0)."""
    k = beta_e * (1.0 - mu / mu0)
    length = thickness / mu
    integral = length if abs(k) < 1e-300 else -np.expm1(-k * length) / k
    return irradiance * beta_s * phase_value * np.exp(-beta_e * thickness / mu0) * integral
