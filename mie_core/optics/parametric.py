"""Extinction models of prior works: Ångström turbidity, Costa et al.'s anomalous
diffraction plus turbidity scattering, and helpers for manual per-wavelength values.

- Ångström (1929) turbidity as used by Bruneton (2017, demo.cc) and CosmoScout VR's
  ``angstrom`` mode: β_ext(λ) = β (λ/1 µm)^(−α) / H [1/m], with β the Ångström
  turbidity coefficient (an optical depth at 1 µm), H the scale height [m];
  β_sca = ω β_ext, β_abs = (1 − ω) β_ext with ω the single-scattering albedo.
- Anomalous diffraction (van de Hulst 1957, *Light Scattering by Small Particles*,
  §11.22, eq. for absorbing spheres), with ρ = 2x(n − 1) and tan β = k/(n − 1):
  Q_ext = 2 − 4 e^(−ρ tan β) (cos β/ρ) sin(ρ − β) − 4 e^(−ρ tan β) (cos β/ρ)² cos(ρ − 2β)
  + 4 (cos β/ρ)² cos 2β.
- Costa et al. (2021) turbidity scattering (after Preetham et al. 1999, Appendix A.3):
  β_sca(λ) = 0.434 c π (2π/λ)^(ν−2) κ(λ), c = (0.65 T − 0.65)·1e-16, with turbidity T,
  Junge exponent ν and the wavelength-dependent factor κ; β_abs = β_ext − β_sca with
  β_ext = N π r² Q_ext(ADA).

Sign of k in Costa's ADA: the original implementation (CosmoScout VR ``hulst`` mode)
evaluates tan β = −k/(n − 1), i.e. enters m = n + ik into van de Hulst's formula written for
m = n − ik; the numbers of the paper's Table 1 (β_abs = [24.36, 12.90, 7.852]·1e-6 1/m)
come out only that way. ``absorption_sign="costa"`` reproduces it (default of the
``costa`` model, to match the prior work); ``"physical"`` uses van de Hulst's formula as
published, which damps the interference term as an absorbing sphere must.
"""
from __future__ import annotations

import numpy as np

from mie_core.errors import MieSkyError

__all__ = [
    "angstrom_extinction",
    "anomalous_diffraction_qext",
    "costa_turbidity_scattering",
    "costa_optics",
    "per_wavelength",
]


def per_wavelength(name: str, value, wavelengths) -> np.ndarray:
    """A parameter given as a scalar, one value per wavelength, or a table.

    Parameters
    ----------
    name : str
        Parameter name (for messages).
    value : float, list of float, or dict
        A scalar (same at every wavelength), a list with one value per wavelength, or
        ``{"wavelengths": [m...], "values": [...]}`` interpolated linearly (no
        extrapolation).
    wavelengths : ndarray, shape (L,)
        Wavelengths [m].

    Returns
    -------
    ndarray, shape (L,)
    """
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    if isinstance(value, dict):
        try:
            wl = np.asarray(value["wavelengths"], dtype=float)
            vals = np.asarray(value["values"], dtype=float)
        except (KeyError, TypeError, ValueError) as exc:
            raise MieSkyError(f"{name}: a table needs 'wavelengths' [m] and 'values' lists "
                              f"of numbers, got {value!r}") from exc
        if wl.shape != vals.shape or wl.ndim != 1 or wl.size < 1 or np.any(np.diff(wl) <= 0):
            raise MieSkyError(f"{name}: table wavelengths must increase and match values")
        if np.any(lam < wl[0] * (1 - 1e-9)) or np.any(lam > wl[-1] * (1 + 1e-9)):
            raise MieSkyError(f"{name}: wavelengths {lam.min():.4g}..{lam.max():.4g} m lie "
                              f"outside its table {wl[0]:.4g}..{wl[-1]:.4g} m")
        out = np.interp(lam, wl, vals)
    else:
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError) as exc:
            raise MieSkyError(f"{name} must be a number or a list of numbers, got "
                              f"{value!r}") from exc
        if arr.ndim == 0 or arr.size == 1:
            out = np.full(lam.shape, float(arr.ravel()[0]))
        elif arr.ndim == 1 and arr.size == lam.size:
            out = arr.astype(float)
        else:
            raise MieSkyError(f"{name} has {arr.size} values but there are {lam.size} "
                              f"wavelengths; give one value or one per wavelength")
    if not np.all(np.isfinite(out)):
        raise MieSkyError(f"{name} must be finite, got {out.tolist()!r}")
    return out


def angstrom_extinction(wavelengths, alpha, beta, scale_height, single_scattering_albedo):
    """Ångström turbidity: β_ext = β (λ/µm)^(−α)/H; split by albedo ω.

    Parameters
    ----------
    wavelengths : array_like
        Wavelengths [m].
    alpha : float
        Ångström exponent (dimensionless).
    beta : float
        Ångström turbidity coefficient (optical depth at 1 µm, dimensionless), ≥ 0.
    scale_height : float
        Scale height H [m], > 0.
    single_scattering_albedo : float
        ω in [0, 1].

    Returns
    -------
    beta_sca, beta_abs : ndarray [1/m]
    """
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    H, w, b = float(scale_height), float(single_scattering_albedo), float(beta)
    if not np.isfinite(H) or H <= 0:
        raise MieSkyError(f"scale_height = {scale_height!r} must be > 0 [m]")
    if not np.isfinite(w) or not 0 <= w <= 1:
        raise MieSkyError(f"single_scattering_albedo = {single_scattering_albedo!r} must "
                          f"be in [0, 1]")
    if not np.isfinite(b) or b < 0:
        raise MieSkyError(f"Ångström beta = {beta!r} must be >= 0")
    ext = b * (lam * 1e6) ** (-float(alpha)) / H
    return w * ext, (1 - w) * ext


def anomalous_diffraction_qext(x, n, k=0.0, absorption_sign: str = "physical"):
    """Extinction efficiency by van de Hulst's anomalous diffraction approximation.

    Parameters
    ----------
    x : float or array_like
        Size parameter 2πr/λ (dimensionless), > 0.
    n, k : float or array_like
        Real part (> 1) and imaginary part (≥ 0) of the refractive index.
    absorption_sign : {"physical", "costa"}
        ``"physical"``: tan β = k/(n − 1) (van de Hulst); ``"costa"``: tan β = −k/(n − 1)
        as in the original implementation (see module notes).

    Returns
    -------
    ndarray
        Q_ext (dimensionless).
    """
    x = np.asarray(x, dtype=float)
    n = np.asarray(n, dtype=float)
    k = np.asarray(k, dtype=float)
    if np.any(~np.isfinite(x)) or np.any(x <= 0):
        raise MieSkyError("anomalous diffraction: size parameter must be > 0")
    if np.any(~np.isfinite(n)) or np.any(n <= 1):
        raise MieSkyError(f"anomalous diffraction needs a real refractive index part n > 1, "
                          f"got {n.tolist()!r}")
    if np.any(~np.isfinite(k)) or np.any(k < 0):
        raise MieSkyError(f"imaginary refractive index part k must be >= 0, got {k.tolist()!r}")
    if absorption_sign not in ("physical", "costa"):
        raise MieSkyError(f"absorption_sign must be 'physical' or 'costa', got "
                          f"{absorption_sign!r}")
    rho = 2 * x * (n - 1)
    tanb = (k if absorption_sign == "physical" else -k) / (n - 1)
    b = np.arctan(tanb)
    cb = np.cos(b) / rho
    damp = np.exp(-rho * tanb)
    return (2 - 4 * damp * cb * np.sin(rho - b) - 4 * damp * cb ** 2 * np.cos(rho - 2 * b)
            + 4 * cb ** 2 * np.cos(2 * b))


def costa_turbidity_scattering(wavelengths, turbidity, kappa, junge_exponent=4.0):
    """Costa et al. (2021) turbidity-based scattering coefficient β_sca [1/m].

    β_sca = 0.434 c π (2π/λ)^(ν−2) κ with c = (0.65 T − 0.65)·1e-16.

    Parameters
    ----------
    wavelengths : array_like
        Wavelengths [m].
    turbidity : float
        Turbidity T (dimensionless, ≥ 1).
    kappa : float or array_like
        κ per wavelength (dimensionless).
    junge_exponent : float
        ν (dimensionless).
    """
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    T = float(turbidity)
    if not np.isfinite(T) or T < 1:
        raise MieSkyError(f"turbidity = {turbidity!r} must be >= 1")
    c = (0.65 * T - 0.65) * 1e-16
    return 0.434 * c * np.pi * (2 * np.pi / lam) ** (float(junge_exponent) - 2) * np.asarray(kappa, float)


def costa_optics(wavelengths, turbidity, kappa, radius, n, k, number_density,
                 junge_exponent=4.0, absorption_sign="costa"):
    """β_sca [1/m] by :func:`costa_turbidity_scattering`, β_abs = β_ext(ADA) − β_sca.

    Parameters
    ----------
    wavelengths : array_like
        Wavelengths [m].
    turbidity, kappa, junge_exponent
        See :func:`costa_turbidity_scattering`.
    radius : float
        Particle radius for the ADA extinction [m].
    n, k : float or array_like
        Refractive index parts per wavelength.
    number_density : float
        Particles per m³ [1/m³].
    absorption_sign : {"costa", "physical"}
        See :func:`anomalous_diffraction_qext`.

    Returns
    -------
    beta_sca, beta_abs : ndarray [1/m]
        ``beta_abs`` may come out negative for some parameters (the paper notes this
        fragility); callers decide what to do with it.
    """
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    r, N = float(radius), float(number_density)
    if not np.isfinite(r) or r <= 0:
        raise MieSkyError(f"radius = {radius!r} must be > 0 [m]")
    if not np.isfinite(N) or N < 0:
        raise MieSkyError(f"number_density = {number_density!r} must be >= 0 [1/m³]")
    q = anomalous_diffraction_qext(2 * np.pi * r / lam, n, k, absorption_sign)
    ext = q * np.pi * r * r * N
    sca = costa_turbidity_scattering(lam, turbidity, kappa, junge_exponent)
    return sca, ext - sca
