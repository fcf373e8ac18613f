"""Column optical depth τ of a preset's particles, and the knob that sets it.

Mars scientists and previs teams give the dust load as the vertical optical depth τ of the
whole column, as Pancam (Spirit, Opportunity) and Mastcam (Curiosity) report it near
880 nm: typically 0.3–1, in storms 2–10 (Lemmon et al. 2015). Earth's aerosol load is given
as the aerosol optical depth (AOD) at 550 nm. For a constituent with extinction β_ext(λ)
where ρ = 1 (at its ``number_density``), ``amount`` a and density profile ρ(h),

    τ(λ) = a · β_ext(λ) · ∫₀^{H_top} ρ(h) dh,

and the preset's particles (every constituent but the molecules and pure absorbers such as
ozone: those the *Aerosol / Dust Amount* knob scales too) add up. :func:`with_optical_depth`
scales all their amounts by one factor so that their τ at the body's reference wavelength
(:data:`REFERENCE_WAVELENGTH`) is the one asked for: exact for the preset's own particles,
their size distribution, refractive index and profile (the number density follows from τ).
"""
from __future__ import annotations

import dataclasses
import functools
import json

import numpy as np

from mie_core.errors import MieSkyError, PresetError
from mie_core.optics.base import theta_grid
from mie_core.optics.registry import MODELS, compute_optics

__all__ = ["REFERENCE_WAVELENGTH", "reference_wavelength", "is_particle", "column_integral",
           "extinction", "particle_optical_depth", "with_optical_depth"]

#: The wavelength [m] the optical-depth knob is given at, per body: 880 nm on Mars (Pancam
#: and Mastcam's solar filters), 550 nm on Earth (the usual AOD).
REFERENCE_WAVELENGTH = {"mars": 880e-9, "earth": 550e-9}


def reference_wavelength(body: str) -> float:
    """:data:`REFERENCE_WAVELENGTH` of ``body`` [m].

    Parameters
    ----------
    body : str
        The body (``"earth"``, ``"mars"``).

    Returns
    -------
    float
        Wavelength [m].

    Raises
    ------
    PresetError
        An unknown body.
    """
    try:
        return REFERENCE_WAVELENGTH[body]
    except KeyError:
        raise PresetError(f"no optical-depth wavelength for body {body!r}; known: "
                          f"{', '.join(REFERENCE_WAVELENGTH)}") from None


def is_particle(constituent) -> bool:
    """Whether the optical-depth (and amount) knob scales this constituent: not the
    molecules, not a pure absorbing gas.

    Parameters
    ----------
    constituent : Constituent
        A constituent of a spec.

    Returns
    -------
    bool
    """
    return not MODELS[constituent.model].molecular and constituent.model != "gas_absorption"


def column_integral(profile, height: float, intervals: int = 20000) -> float:
    """∫₀^height ρ(h) dh [m] by composite Simpson on ``intervals`` (even) intervals.

    For the presets' smooth profiles (scale heights ≥ 100 m over ≤ 100 km) the relative
    error is < 1e-9.

    Parameters
    ----------
    profile : callable
        ρ(h) (unitless) of altitudes h [m], e.g. a ``DensityProfile``.
    height : float
        Upper limit [m].
    intervals : int
        Number of intervals (an odd number is raised by one).

    Returns
    -------
    float
        The column integral [m].
    """
    n = intervals + intervals % 2
    h = np.linspace(0.0, float(height), n + 1)
    w = np.ones(n + 1)
    w[1:-1:2], w[2:-1:2] = 4.0, 2.0
    return float(np.sum(w * profile(h)) * (h[1] - h[0]) / 3.0)


@functools.lru_cache(maxsize=64)
def _extinction(name: str, model: str, params_json: str, wavelength: float) -> float:
    params = json.loads(params_json)
    optics = compute_optics(name, model, params, np.array([wavelength]), theta_grid(16))
    return float(optics.beta_sca[0] + optics.beta_abs[0])


def extinction(constituent, wavelength: float) -> float:
    """β_ext = β_sca + β_abs [1/m] of a constituent where ρ = 1, amount 1, at one
    wavelength [m] (from its optics model; cached by its parameters).

    Parameters
    ----------
    constituent : Constituent
        A constituent of a spec.
    wavelength : float
        Wavelength [m].

    Returns
    -------
    float
        β_ext [1/m].

    Raises
    ------
    PresetError
        The optics model cannot give the extinction at that wavelength.
    """
    try:
        return _extinction(constituent.name, constituent.model,
                           json.dumps(constituent.params, sort_keys=True, default=list),
                           float(wavelength))
    except MieSkyError as exc:
        raise PresetError(f"optical depth at {wavelength * 1e9:.0f} nm: constituent "
                          f"{constituent.name!r} cannot give its extinction there: {exc}") from None


def particle_optical_depth(spec, wavelength: float | None = None) -> float:
    """Vertical optical depth of ``spec``'s particles from the ground to the top of the
    atmosphere.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    wavelength : float, optional
        Wavelength [m] (default: the body's :data:`REFERENCE_WAVELENGTH`).

    Returns
    -------
    float
        Optical depth τ (dimensionless).
    """
    lam = reference_wavelength(spec.body) if wavelength is None else float(wavelength)
    height = spec.planet.top_radius - spec.planet.bottom_radius
    return float(sum(c.amount * extinction(c, lam) * column_integral(c.density, height)
                     for c in spec.constituents if is_particle(c) and c.amount > 0))


def with_optical_depth(spec, tau: float, wavelength: float | None = None):
    """A copy of ``spec`` whose particles' amounts are scaled by one factor so that their
    vertical optical depth at ``wavelength`` is ``tau``.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    tau : float
        The optical depth τ wanted (dimensionless), finite and ≥ 0.
    wavelength : float, optional
        Wavelength [m] (default: the body's reference).

    Returns
    -------
    AtmosphereSpec
        The copy.

    Raises
    ------
    PresetError
        τ < 0 (or not finite), or the preset has no particles to scale.
    """
    tau = float(tau)
    if not np.isfinite(tau) or tau < 0:
        raise PresetError(f"preset {spec.name!r}: optical depth {tau!r} is not allowed: "
                          f"it must be finite and >= 0")
    base = particle_optical_depth(spec, wavelength)
    if not base > 0:
        raise PresetError(f"preset {spec.name!r} has no aerosol or dust whose optical depth "
                          f"could be set (every particle constituent has amount 0 or none "
                          f"exists)")
    factor = tau / base
    constituents = tuple(dataclasses.replace(c, amount=c.amount * factor) if is_particle(c)
                         else c for c in spec.constituents)
    return dataclasses.replace(spec, constituents=constituents)
