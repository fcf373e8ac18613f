"""Rayleigh scattering by gas molecules, with depolarisation, and the refractive index of air.

Scattering coefficient (paper eq. 3; Bucholtz 1995, Appl. Opt. 34, 2765, eqs. 2–3):

    β_sca(λ) = N σ(λ),  σ(λ) = 24π³/(N² λ⁴) ((n² − 1)/(n² + 2))² F_K(δ),
    F_K(δ) = (6 + 3δ)/(6 − 7δ)  (King correction factor),

with N the number density [1/m³], λ [m], n the real refractive index of the gas at that
number density and δ the depolarisation factor. (The CosmoScout VR generator writes
(n² + 2)² ≈ 9, i.e. 8π³/3 (n² − 1)²/(N λ⁴) F_K; the difference is 2(n² − 1)/3 ≈ 4e-4
relative for air at sea level.) Phase function: Rayleigh with δ (paper eq. 2) or
Penndorf's.

Air index: Penndorf (1957), J. Opt. Soc. Am. 47, 176, eq. 2 (Edlén 1953) for standard air
at 15 °C and 101325 Pa, σ = 1/λ in µm⁻¹:
(n − 1)·10⁸ = 6432.8 + 2 949 810/(146 − σ²) + 25 540/(41 − σ²).
The table ``presets/data/penndorf_standard_air.csv`` (his Table I, 360–830 nm) holds
the same numbers rounded to 1e-8.
"""
from __future__ import annotations

import csv

import numpy as np

from mie_core.errors import MieSkyError
from mie_core.optics.base import rayleigh_phase
from mie_core.optics.phase_functions import penndorf_phase
from mie_core.optics.refractive_index import find_data_file

__all__ = [
    "king_factor",
    "penndorf_refractivity",
    "penndorf_table",
    "rayleigh_cross_section",
    "rayleigh_gas_optics",
    "LOSCHMIDT_15C",
]

#: Number density of standard air at 15 °C and 101325 Pa [1/m³] (the paper's N for Earth).
LOSCHMIDT_15C = 2.68731e25


def _wl(wavelengths):
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise MieSkyError(f"wavelengths must be finite and > 0 [m], got {lam!r}")
    return lam


def _depol(delta):
    d = float(delta)
    if not np.isfinite(d) or d < 0 or d >= 6 / 7:
        raise MieSkyError(f"depolarization = {delta!r} is not allowed: it must be in "
                          f"[0, 6/7) (typical 0.0279 for air, 0.09 for CO₂)")
    return d


def king_factor(depolarization: float) -> float:
    """King correction factor F_K = (6 + 3δ)/(6 − 7δ) (dimensionless).

    Parameters
    ----------
    depolarization : float
        Depolarisation factor δ (dimensionless), in [0, 6/7).

    Returns
    -------
    float
        F_K (dimensionless).

    Raises
    ------
    MieSkyError
        δ outside [0, 6/7) or not finite.
    """
    d = _depol(depolarization)
    return (6 + 3 * d) / (6 - 7 * d)


def penndorf_refractivity(wavelengths) -> np.ndarray:
    """n − 1 of standard air (15 °C, 101325 Pa) by Penndorf's eq. 2 (dimensionless).

    Parameters
    ----------
    wavelengths : array_like
        Vacuum wavelengths [m], valid about 0.2–20 µm.

    Returns
    -------
    ndarray
        n − 1 (dimensionless).
    """
    lam = _wl(wavelengths)
    s2 = (1e-6 / lam) ** 2  # σ² in µm⁻²
    return (6432.8 + 2949810.0 / (146.0 - s2) + 25540.0 / (41.0 - s2)) * 1e-8


def penndorf_table():
    """Penndorf's Table I/III rows.

    Returns
    -------
    wavelengths, refractivity, beta_sca : ndarray
        λ [m], n − 1 (dimensionless) and β_sca at 0 °C [1/m].
    """
    p = find_data_file("penndorf_standard_air.csv")
    rows = []
    with open(p, newline="") as fh:
        for row in csv.reader(line for line in fh if not line.startswith("#")):
            try:
                rows.append([float(v) for v in row])
            except ValueError:
                continue
    a = np.asarray(rows)
    return a[:, 0], a[:, 1] * 1e-8, a[:, 2]


def rayleigh_cross_section(wavelengths, refractivity, number_density,
                           depolarization=0.0) -> np.ndarray:
    """Rayleigh scattering cross-section per molecule σ(λ) [m²] (paper eq. 3).

    Parameters
    ----------
    wavelengths : array_like
        Wavelengths [m].
    refractivity : float or array_like
        n − 1 of the gas at ``number_density`` (dimensionless), per wavelength or one.
    number_density : float
        Molecules per m³ at which ``refractivity`` holds [1/m³].
    depolarization : float
        δ (dimensionless).

    Returns
    -------
    ndarray
        σ(λ) [m²].

    Raises
    ------
    MieSkyError
        ``number_density`` not > 0, or n − 1 outside (0, 1].
    """
    lam = _wl(wavelengths)
    nm1 = np.broadcast_to(np.asarray(refractivity, dtype=float), lam.shape)
    N = float(number_density)
    if not np.isfinite(N) or N <= 0:
        raise MieSkyError(f"number_density = {number_density!r} is not allowed: it must "
                          f"be > 0 [1/m³]")
    if not np.all(np.isfinite(nm1)) or np.any(nm1 <= 0) or np.any(nm1 > 1):
        raise MieSkyError(f"gas refractivity n - 1 = {nm1.tolist()!r} is not allowed: it "
                          f"must be in (0, 1]")
    n2 = (1 + nm1) ** 2
    return (24 * np.pi ** 3 / (N ** 2 * lam ** 4) * ((n2 - 1) / (n2 + 2)) ** 2
            * king_factor(depolarization))


def rayleigh_gas_optics(wavelengths, theta, number_density, refractivity=None,
                        depolarization=0.0, phase_depolarization=None, phase="rayleigh"):
    """Bulk optics of a Rayleigh gas at number density N.

    Parameters
    ----------
    wavelengths : array_like, shape (L,)
        Wavelengths [m].
    theta : array_like, shape (T,)
        Scattering angles [rad].
    number_density : float
        Molecules per m³ [1/m³].
    refractivity : float, array_like or None
        n − 1 at ``number_density``; None = Penndorf's standard air (eq. 2).
    depolarization : float
        δ for the King factor of the cross-section.
    phase_depolarization : float, optional
        δ of the phase function (default: ``depolarization``).
    phase : {"rayleigh", "penndorf"}
        Phase function.

    Returns
    -------
    beta_sca : ndarray, shape (L,)
        Scattering coefficient [1/m].
    beta_abs : ndarray, shape (L,)
        Absorption coefficient [1/m] (zeros).
    phase : ndarray, shape (L, T)
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        An unknown ``phase``, or a value out of range.
    """
    lam = _wl(wavelengths)
    nm1 = penndorf_refractivity(lam) if refractivity is None else refractivity
    sigma = rayleigh_cross_section(lam, nm1, number_density, depolarization)
    beta = sigma * float(number_density)
    mu = np.cos(np.asarray(theta, dtype=float))
    if phase == "rayleigh":
        d = depolarization if phase_depolarization is None else phase_depolarization
        p = rayleigh_phase(mu, _depol(d))
    elif phase == "penndorf":
        p = penndorf_phase(mu)
    else:
        raise MieSkyError(f"gas phase function {phase!r} is not known; use 'rayleigh' or "
                          f"'penndorf'")
    return beta, np.zeros_like(beta), np.broadcast_to(p, (lam.size, mu.size)).copy()
