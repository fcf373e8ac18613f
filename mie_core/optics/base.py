"""Constituent optics: the one interface between particle optics and the precompute.

Every constituent of an atmosphere (molecules, haze, dust, rain, ozone) is reduced, before
any scattering is precomputed, to the same small set of tabulated quantities (paper,
Sec. 3 and Fig. 5):

- ``beta_sca(λ)`` and ``beta_abs(λ)`` [1/m]: scattering and absorption coefficients where the
  constituent's density profile equals 1;
- ``phase(λ, θ)`` [1/sr]: the phase function on an even grid of scattering angles θ from 0 to
  π, normalised so that its integral over the sphere is 1;
- a density profile ρ(h) (see :mod:`mie_core.density`), applied by the precompute.

How these are computed (Mie theory, a Rayleigh gas, a Henyey-Greenstein fit, measured
coefficients) is the business of a *model*. A model is a function

    model(params: dict, wavelengths: ndarray [m], theta: ndarray [rad]) -> (beta_sca, beta_abs, phase)

registered in :data:`MODELS` with the parameter names it accepts, so that presets can be
validated before anything is computed.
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

        Returns an array of shape ``(L,) + cos_theta.shape``.
        """
        theta = np.arccos(np.clip(cos_theta, -1.0, 1.0))
        t = theta / np.pi * (self.theta.size - 1)
        i0 = np.clip(np.floor(t).astype(int), 0, self.theta.size - 2)
        w = t - i0
        return self.phase[:, i0] * (1.0 - w) + self.phase[:, i0 + 1] * w


def theta_grid(samples: int) -> np.ndarray:
    """Even grid of scattering angles [rad] from 0 to π with ``samples`` points (≥ 2)."""
    if int(samples) < 2:
        raise MieSkyError(f"theta samples must be an integer >= 2, got {samples!r}")
    return np.linspace(0.0, np.pi, int(samples))


def rayleigh_phase(cos_theta: np.ndarray, depolarization: float = 0.0) -> np.ndarray:
    """Rayleigh phase function [1/sr] with depolarisation factor δ.

    With δ = 0 this is 3/(16π)(1 + cos²θ). For δ > 0 (anisotropic molecules) the
    Chandrasekhar form is used: 3/(16π) · 2/(2+γ') ... written here through
    γ = δ/(2 − δ): P = 3/(16π(1 + 2γ)) · ((1 + 3γ) + (1 − γ) cos²θ); it integrates to 1
    for every δ (Chandrasekhar 1950; Penndorf 1957).
    """
    gamma = depolarization / (2.0 - depolarization)
    c2 = np.asarray(cos_theta) ** 2
    return 3.0 / (16.0 * np.pi * (1.0 + 2.0 * gamma)) * ((1.0 + 3.0 * gamma) + (1.0 - gamma) * c2)


@dataclass(frozen=True)
class ModelSpec:
    """A constituent optics model that presets can name.

    ``function`` is ``"module:function"`` (imported when first used, so that heavy models
    cost nothing until a preset uses them) or a callable with the model signature.
    ``required`` names the parameters a preset must give; ``optional`` maps the others to
    their defaults. ``molecular`` marks Rayleigh-like (wavelength-independent phase) models.
    """

    function: str | Callable[..., Any]
    required: tuple[str, ...] = ()
    optional: dict[str, Any] = field(default_factory=dict)
    molecular: bool = False
    doc: str = ""

    def resolve(self) -> Callable[..., Any]:
        if callable(self.function):
            return self.function
        module, _, name = self.function.partition(":")
        return getattr(importlib.import_module(module), name)


def _rayleigh_power_law(params: dict, wavelengths: np.ndarray, theta: np.ndarray):
    # Bruneton's demo: β_R(λ) = k · λ[µm]^-4 (a fit to Penndorf's air), no absorption.
    lam_um = wavelengths * 1e6
    beta = params["coefficient"] * lam_um ** (-float(params["exponent"]))
    phase = np.broadcast_to(rayleigh_phase(np.cos(theta), params["depolarization"]),
                            (wavelengths.size, theta.size)).copy()
    return beta, np.zeros_like(beta), phase


def _gas_absorption(params: dict, wavelengths: np.ndarray, theta: np.ndarray):
    # A purely absorbing gas (ozone): β_abs(λ) = N σ(λ), σ from a cross-section table
    # [m², ``lambda_m,sigma_m2`` rows, linear interpolation; Bruneton's demo does the same
    # with the IUP Bremen cross-sections] and N the number density [1/m³] where ρ = 1.
    from mie_core import PRESETS_DIR
    from mie_core.spectrum import read_data_table

    path = PRESETS_DIR / "data" / params["cross_section_file"]
    if not path.is_file():
        raise MieSkyError(f"cross_section_file {params['cross_section_file']!r} not found in "
                          f"{PRESETS_DIR / 'data'}")
    table = read_data_table(path)
    sigma = np.interp(wavelengths, table[:, 0], table[:, 1])
    beta_abs = float(params["number_density"]) * sigma
    phase = np.full((wavelengths.size, theta.size), 1.0 / (4.0 * np.pi))
    return np.zeros_like(beta_abs), beta_abs, phase


#: The models a preset can name in ``optics.model``. Further models (Mie theory, parametric
#: phase functions of prior works) are added by :mod:`mie_core.constituent_models`.
MODELS: dict[str, ModelSpec] = {
    "rayleigh_power_law": ModelSpec(
        _rayleigh_power_law,
        required=("coefficient",),
        optional={"exponent": 4.0, "depolarization": 0.0},
        molecular=True,
        doc="β_sca = coefficient · (λ/µm)^-exponent [1/m]; Rayleigh phase with depolarization",
    ),
    "gas_absorption": ModelSpec(
        _gas_absorption,
        required=("cross_section_file", "number_density"),
        doc="pure absorber: β_abs = number_density [1/m³] × σ(λ) from cross_section_file "
            "(lambda_m,sigma_m2 rows in presets/data)",
    ),
}

try:  # models of the Mie core and of prior works, when present
    from mie_core.constituent_models import MODELS as _MORE_MODELS
except ImportError:  # pragma: no cover - only while that module does not exist yet
    _MORE_MODELS = {}
MODELS.update(_MORE_MODELS)


def compute_optics(name: str, model: str, params: dict, wavelengths: np.ndarray,
                   theta: np.ndarray) -> ConstituentOptics:
    """Evaluate a registered model into :class:`ConstituentOptics`.

    Parameters
    ----------
    name : str
        Constituent name (for messages and the result).
    model : str
        A key of :data:`MODELS`.
    params : dict
        Model parameters, already validated against the model's ``required``/``optional``.
    wavelengths : ndarray
        Wavelengths [m].
    theta : ndarray
        Scattering angles [rad], from :func:`theta_grid`.
    """
    spec = MODELS[model]
    full = {**spec.optional, **params}
    beta_sca, beta_abs, phase = spec.resolve()(full, np.asarray(wavelengths, float), theta)
    beta_sca = np.asarray(beta_sca, float)
    beta_abs = np.asarray(beta_abs, float)
    phase = np.asarray(phase, float)
    for label, arr in (("beta_sca", beta_sca), ("beta_abs", beta_abs), ("phase", phase)):
        if not np.all(np.isfinite(arr)) or np.any(arr < 0):
            raise MieSkyError(f"constituent {name!r} (model {model!r}) produced a non-finite "
                              f"or negative {label}; check its parameters {params}")
    return ConstituentOptics(name, np.asarray(wavelengths, float), beta_sca, beta_abs,
                             theta, phase, molecular=spec.molecular)
