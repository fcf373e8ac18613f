"""Parametric phase functions [1/sr], each normalised to 1 over the sphere.

All take ``cos_theta`` (cosine of the scattering angle, θ = 0 forward) and broadcast their
parameters against it, so ``g`` of shape (L, 1) with ``cos_theta`` of shape (T,) gives an
(L, T) table.

- Henyey & Greenstein (1941), Astrophys. J. 93, 70 (paper eq. 4):
  P = (1 − g²) / (4π (1 + g² − 2g cos θ)^(3/2)).
- Double Henyey-Greenstein, the three-parameter form of Kattawar (1975) as written in the
  paper (eq. 5): P = α P_HG(g₁) + (1 − α) P_HG(−g₂); a positive g₂ is a backward lobe.
  (The CosmoScout VR generator evaluates P_HG(+g₂); pass ``g2`` negated to reproduce it.)
- Cornette & Shanks (1992), Appl. Opt. 31, 3152, eq. 8 (paper eq. 6, with the 1/(4π)):
  P = 3(1 − g²)(1 + cos²θ) / (8π (2 + g²)(1 + g² − 2g cos θ)^(3/2)).
- Penndorf (1957) phase function of air as used by Costa et al. (2021) (paper Table 1):
  P = 0.7629/(4π) (1 + 0.932 cos²θ).
- Rayleigh with depolarisation δ (Chandrasekhar 1950; paper eq. 2), re-exported from
  :func:`mie_core.optics.base.rayleigh_phase`.
"""
from __future__ import annotations

import numpy as np

from mie_core.errors import MieSkyError
from mie_core.optics.base import rayleigh_phase

__all__ = [
    "henyey_greenstein",
    "double_henyey_greenstein",
    "cornette_shanks",
    "penndorf_phase",
    "rayleigh_phase",
    "isotropic_phase",
]

_4PI = 4.0 * np.pi


def _g(name, g):
    g = np.asarray(g, dtype=float)
    if not np.all(np.isfinite(g)) or np.any(np.abs(g) >= 1):
        raise MieSkyError(f"asymmetry parameter {name} = {g.tolist()!r} is not allowed: it "
                          f"must satisfy -1 < {name} < 1")
    return g


def _mu(cos_theta):
    mu = np.asarray(cos_theta, dtype=float)
    if not np.all(np.isfinite(mu)) or np.any(np.abs(mu) > 1 + 1e-12):
        raise MieSkyError("cos_theta must lie in [-1, 1]")
    return np.clip(mu, -1.0, 1.0)


def isotropic_phase(cos_theta) -> np.ndarray:
    """Isotropic phase function 1/(4π) [1/sr].

    Parameters
    ----------
    cos_theta : array_like
        cos θ (dimensionless); only its shape is used.

    Returns
    -------
    ndarray
        1/(4π) [1/sr], shaped like ``cos_theta``.
    """
    return np.full(np.shape(cos_theta), 1.0 / _4PI)


def henyey_greenstein(cos_theta, g) -> np.ndarray:
    """Henyey-Greenstein phase function [1/sr] (paper eq. 4).

    Parameters
    ----------
    cos_theta : array_like
        cos θ (dimensionless), θ = 0 forward.
    g : float or array_like
        Asymmetry parameter, −1 < g < 1, broadcast with ``cos_theta``.

    Returns
    -------
    ndarray
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        cos θ outside [-1, 1] or g outside (−1, 1).
    """
    mu, g = _mu(cos_theta), _g("g", g)
    return (1 - g * g) / (_4PI * (1 + g * g - 2 * g * mu) ** 1.5)


def double_henyey_greenstein(cos_theta, g1, g2, alpha) -> np.ndarray:
    """Double Henyey-Greenstein phase function [1/sr] (paper eq. 5).

    P = α P_HG(θ, g₁) + (1 − α) P_HG(θ, −g₂).

    Parameters
    ----------
    cos_theta : array_like
        cos θ (dimensionless).
    g1 : float or array_like
        Forward-lobe asymmetry, −1 < g₁ < 1.
    g2 : float or array_like
        Backward-lobe asymmetry (positive = backward), −1 < g₂ < 1.
    alpha : float or array_like
        Weight of the forward lobe, 0 ≤ α ≤ 1.

    Returns
    -------
    ndarray
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        α outside [0, 1], or g₁, g₂ or cos θ out of range.
    """
    a = np.asarray(alpha, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a < 0) or np.any(a > 1):
        raise MieSkyError(f"double Henyey-Greenstein weight alpha = {a.tolist()!r} is not "
                          f"allowed: it must be in [0, 1]")
    return a * henyey_greenstein(cos_theta, g1) + (1 - a) * henyey_greenstein(
        cos_theta, -_g("g2", g2))


def cornette_shanks(cos_theta, g) -> np.ndarray:
    """Cornette-Shanks phase function [1/sr] (Cornette & Shanks 1992 eq. 8; paper eq. 6).

    Parameters
    ----------
    cos_theta : array_like
        cos θ (dimensionless).
    g : float or array_like
        Parameter −1 < g < 1 (tends to Rayleigh for g → 0).

    Returns
    -------
    ndarray
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        cos θ outside [-1, 1] or g outside (−1, 1).
    """
    mu, g = _mu(cos_theta), _g("g", g)
    return (3 * (1 - g * g) * (1 + mu * mu)
            / (8 * np.pi * (2 + g * g) * (1 + g * g - 2 * g * mu) ** 1.5))


def penndorf_phase(cos_theta) -> np.ndarray:
    """Penndorf's phase function of air, 0.7629/(4π)(1 + 0.932 cos²θ) [1/sr].

    As used by Costa et al. (2021) for Martian molecules (paper Table 1). It integrates
    to 0.7629 (1 + 0.932/3) = 1.00000 over the sphere (to the 4 digits given).

    Parameters
    ----------
    cos_theta : array_like
        cos θ (dimensionless).

    Returns
    -------
    ndarray
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        cos θ outside [-1, 1].
    """
    mu = _mu(cos_theta)
    return 0.7629 / _4PI * (1 + 0.932 * mu * mu)
