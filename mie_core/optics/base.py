"""Constituent optics: the one interface between particle optics and the precompute.

Every constituent of an atmosphere (molecules, haze, dust, rain, ozone) is reduced, before
any scattering is precomputed, to the same small set of tabulated quantities (paper,
Sec. 3 and Fig. 5):

- ``beta_sca(λ)`` and ``beta_abs(λ)`` [1/m]: scattering and absorption coefficients where the
  constituent's density profile equals 1;
- ``phase(λ, θ)`` [1/sr]: the phase function on an even grid of scattering angles θ from 0 to
  π, normalised so that its integral over the sphere is 1;
- a density profile ρ(h) (see :mod:`mie_core.atmosphere.density`), applied by the precompute.

How these are computed (Mie theory, a Rayleigh gas, a Henyey-Greenstein fit, measured
coefficients) is the business of a *model*. A model is a function

    model(params: dict, wavelengths: ndarray [m], theta: ndarray [rad]) -> (beta_sca, beta_abs, phase)

described by a :class:`ModelSpec` with the parameter names it accepts, so that presets can
be validated before anything is computed. The models are in :mod:`mie_core.optics.models`,
the table of them that presets name (``MODELS``) and :func:`compute_optics` in
:mod:`mie_core.optics.registry`. This module imports no other module of the package but
:mod:`mie_core.errors`: the models import it, and it never imports them.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from mie_core.errors import MieSkyError


@dataclass(frozen=True)
class ConstituentOptics:
    """Tabulated optics of one constituent.

    Attributes
    ----------
    name : str
        The constituent's name in its preset (e.g. ``"molecules"``).
    wavelengths : ndarray, shape (L,)
        Wavelengths [m].
    beta_sca, beta_abs : ndarray, shape (L,)
        Scattering and absorption coefficients [1/m] at relative density 1.
    theta : ndarray, shape (T,)
        Scattering angles [rad], evenly spaced from 0 to π inclusive.
    phase : ndarray, shape (L, T)
        Phase function [1/sr], ∫ phase dΩ = 1 for every wavelength.
    molecular : bool
        True for Rayleigh-like constituents whose phase function does not depend on the
        wavelength; their single scattering is stored with the multiple scattering, as in
        Bruneton's reference. Particle constituents keep single scattering apart so that
        the full-resolution phase function is applied at render time.
    """

    name: str
    wavelengths: np.ndarray
    beta_sca: np.ndarray
    beta_abs: np.ndarray
    theta: np.ndarray
    phase: np.ndarray
    molecular: bool = False

    @property
    def beta_ext(self) -> np.ndarray:
        """Extinction coefficient β_sca + β_abs [1/m]."""
        return self.beta_sca + self.beta_abs

    def phase_at(self, cos_theta: np.ndarray) -> np.ndarray:
        """Phase function [1/sr] at cos θ, linearly interpolated in θ.

        Parameters
        ----------
        cos_theta : ndarray
            Cosines of the scattering angles (clipped to [-1, 1]).

        Returns
        -------
        ndarray, shape (L,) + cos_theta.shape
            Phase function [1/sr].
        """
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
        t = theta / np.pi * (self.theta.size - 1)
        i0 = np.clip(np.floor(t).astype(int), 0, self.theta.size - 2)
        w = t - i0
        return self.phase[:, i0] * (1.0 - w) + self.phase[:, i0 + 1] * w


def theta_grid(samples: int) -> np.ndarray:
    """Even grid of scattering angles [rad] from 0 to π with ``samples`` points (≥ 2).

    Parameters
    ----------
    samples : int
        Number of angles, ≥ 2.

    Returns
    -------
    ndarray, shape (samples,)
        Scattering angles [rad], 0 to π inclusive.

    Raises
    ------
    MieSkyError
        ``samples`` < 2.

    Examples
    --------
    >>> [round(float(t), 6) for t in theta_grid(3)]
    [0.0, 1.570796, 3.141593]
    """
    if int(samples) < 2:
        raise MieSkyError(f"theta samples must be an integer >= 2, got {samples!r}")
    return np.linspace(0.0, np.pi, int(samples))


def rayleigh_phase(cos_theta, depolarization: float = 0.0):
    """Rayleigh phase function [1/sr] with depolarisation factor δ: the one home of it.

    With δ = 0 this is 3/(16π)(1 + cos²θ). For δ > 0 (anisotropic molecules) the
    Chandrasekhar form is used: 3/(16π) · 2/(2+γ') ... written here through
    γ = δ/(2 − δ): P = 3/(16π(1 + 2γ)) · ((1 + 3γ) + (1 − γ) cos²θ); it integrates to 1
    for every δ (Chandrasekhar 1950; Penndorf 1957).

    Parameters
    ----------
    cos_theta : float, sequence, ndarray or ops value
        Cosine of the scattering angle: a number, a sequence, an array or a value of an ops
        back end (:mod:`mie_core.ops`: shader-node sockets, OSL expressions): only + and ×
        are used.
    depolarization : float, optional
        Depolarisation factor δ (dimensionless), default 0.

    Returns
    -------
    float, ndarray or ops value
        Phase function [1/sr], of the type of ``cos_theta`` (an array for a sequence).

    Examples
    --------
    >>> print(f"{rayleigh_phase(1.0):.6f} {rayleigh_phase(0.0):.6f}")  # 3/(8π), 3/(16π)
    0.119366 0.059683
    >>> print(f"{rayleigh_phase(0.0, depolarization=0.0279):.6f}")  # air: flatter
    0.060504
    """
    if isinstance(cos_theta, (list, tuple)):
        cos_theta = np.asarray(cos_theta, dtype=float)
    c2 = cos_theta * cos_theta
    if np.ndim(depolarization) == 0 and depolarization == 0.0:
        return 3.0 / (16.0 * np.pi) * (1.0 + c2)
    gamma = depolarization / (2.0 - depolarization)
    return 3.0 / (16.0 * np.pi * (1.0 + 2.0 * gamma)) * ((1.0 + 3.0 * gamma) + (1.0 - gamma) * c2)


@dataclass(frozen=True)
class ModelSpec:
    """A constituent optics model that presets can name.

    Attributes
    ----------
    function : str or callable
        ``"module:function"`` (imported when first used, so that heavy models cost nothing
        until a preset uses them) or a callable with the model signature.
    required : tuple of str
        The parameters a preset must give.
    optional : dict
        The other parameters, mapped to their defaults.
    molecular : bool
        Marks Rayleigh-like (wavelength-independent phase) models.
    doc : str
        A description of the model.
    """

    function: str | Callable[..., Any]
    required: tuple[str, ...] = ()
    optional: dict[str, Any] = field(default_factory=dict)
    molecular: bool = False
    doc: str = ""

    def resolve(self) -> Callable[..., Any]:
        """The model function, imported from ``"module:function"`` if need be."""
        if callable(self.function):
            return self.function
        module, _, name = self.function.partition(":")
        return getattr(importlib.import_module(module), name)
