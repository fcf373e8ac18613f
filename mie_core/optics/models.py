"""Constituent optics models of the Mie core and of prior works.

Each model is ``model(params, wavelengths [m], theta [rad]) -> (beta_sca [1/m] (L,),
beta_abs [1/m] (L,), phase [1/sr] (L, T))`` at relative density 1; ``params`` arrive with
the optional defaults merged. Per-wavelength parameters accept a number, a list with one
value per wavelength, or ``{wavelengths = [m...], values = [...]}`` (linear
interpolation, see :func:`mie_core.optics.parametric.per_wavelength`).

Models: ``rayleigh_power_law``, ``gas_absorption``, ``mie``, ``rayleigh_gas``, ``henyey_greenstein``, ``double_henyey_greenstein``,
``cornette_shanks``, ``angstrom``, ``costa``, ``manual``, ``cosmoscout_tables``. Each
is registered in :data:`MODELS` with a :class:`~mie_core.optics.base.ModelSpec`; presets
look them up through :mod:`mie_core.optics.registry`.
"""
from __future__ import annotations

import numpy as np

from mie_core import PRESETS_DIR
from mie_core.color.spectrum import read_data_table
from mie_core.errors import MieSkyError
from mie_core.optics import phase_functions as pf
from mie_core.optics.base import ModelSpec, rayleigh_phase
from mie_core.optics.gas import rayleigh_gas_optics
from mie_core.optics.parametric import angstrom_extinction, costa_optics, per_wavelength
from mie_core.optics.particles import mie_bulk_optics
from mie_core.optics.phase_functions import (cornette_shanks, double_henyey_greenstein,
                                             henyey_greenstein)
from mie_core.optics.refractive_index import (ConstantIndex, MaxwellGarnettIndex,
                                              read_index_table)
from mie_core.optics.size_distribution import (LogNormal, ModifiedGamma, Multimodal,
                                               modified_lognormal)

__all__ = ["MODELS", "build_distribution", "build_index", "mie_model"]


# ------------------------------------------------------------------------------------------
# helpers used by the mie model
# ------------------------------------------------------------------------------------------

def _mode(spec: dict, i: int):
    if not isinstance(spec, dict):
        raise MieSkyError(f"size_modes[{i}] must be a table with a 'type', got {spec!r}")
    kind = spec.get("type")
    allowed = {"lognormal": ("mean_ln_r", "sigma_ln_r"),
               "modified_lognormal": ("effective_radius", "effective_variance"),
               "modified_gamma": ("effective_radius", "effective_variance")}
    if kind not in allowed:
        raise MieSkyError(f"size_modes[{i}].type = {kind!r} is not known; use one of "
                          f"{', '.join(allowed)}")
    extra = set(spec) - set(allowed[kind]) - {"type", "relative_number_density"}
    if extra:
        raise MieSkyError(f"size_modes[{i}] ({kind}) has unknown keys {sorted(extra)}; "
                          f"allowed: {', '.join(allowed[kind])}, relative_number_density")
    missing = [k for k in allowed[kind] if k not in spec]
    if missing:
        raise MieSkyError(f"size_modes[{i}] ({kind}) lacks {', '.join(missing)}")
    a, b = (spec[k] for k in allowed[kind])
    if kind == "lognormal":
        return LogNormal(a, b)
    if kind == "modified_lognormal":
        return modified_lognormal(a, b)
    return ModifiedGamma(a, b)


def build_distribution(size_modes):
    """A :class:`~mie_core.optics.size_distribution.Multimodal` from a preset's ``size_modes``.

    Parameters
    ----------
    size_modes : list of dict, or dict
        The size modes (one dict is one mode). Each entry: ``{type = "lognormal",
        mean_ln_r, sigma_ln_r}`` (ln of r in metres) or ``{type = "modified_lognormal" |
        "modified_gamma", effective_radius [m], effective_variance}``, with optional
        ``relative_number_density`` (default 1).

    Returns
    -------
    Multimodal
        The mixture of the modes.

    Raises
    ------
    MieSkyError
        An empty or malformed list, or a mode lacking a parameter.
    """
    if isinstance(size_modes, dict):
        size_modes = [size_modes]
    if not isinstance(size_modes, (list, tuple)) or len(size_modes) == 0:
        raise MieSkyError("size_modes must be a non-empty list of size modes; got "
                          f"{size_modes!r}")
    modes = [_mode(s, i) for i, s in enumerate(size_modes)]
    rel = [s.get("relative_number_density", 1.0) for s in size_modes]
    return Multimodal(tuple(modes), tuple(rel))


def _index_source(value, what):
    """ConstantIndex for [n, k] / complex / number, TabulatedIndex for a data file name."""
    if isinstance(value, str):
        return read_index_table(value)
    if isinstance(value, dict) and "file" in value:
        return read_index_table(value["file"], extrapolate=value.get("extrapolate", "error"))
    if isinstance(value, (list, tuple)) and len(value) == 2:
        return ConstantIndex(value)
    if isinstance(value, (int, float, complex)):
        return ConstantIndex(value)
    raise MieSkyError(f"{what} must be [n, k], a number, or the name of a lambda_m,n,k "
                      f"table in presets/data, got {value!r}")


def build_index(params: dict):
    """m(λ) from ``refractive_index`` and optional ``inclusion = {index|file, fraction}``.

    Parameters
    ----------
    params : dict
        The model's parameters: ``refractive_index`` ([n, k], a number, or the name of a
        data file) and optional ``inclusion``. ``inclusion.host_real_only`` (default false)
        uses only the host's real part, as CosmoScout VR does when an inclusion is present.

    Returns
    -------
    ConstantIndex, TabulatedIndex or MaxwellGarnettIndex
        The refractive index m(λ) (dimensionless).

    Raises
    ------
    MieSkyError
        ``refractive_index`` missing, or a malformed ``inclusion``.
    """
    if "refractive_index" not in params:
        raise MieSkyError("the mie model needs refractive_index ([n, k] or a data file name)")
    host = _index_source(params["refractive_index"], "refractive_index")
    inc = params.get("inclusion")
    if inc in (None, {}, False):
        return host
    if not isinstance(inc, dict) or "fraction" not in inc or not (
            "index" in inc or "file" in inc):
        raise MieSkyError("inclusion must be {fraction = f, index = [n, k]} or "
                          f"{{fraction = f, file = 'name.csv'}}, got {inc!r}")
    src = _index_source(inc["file"] if "file" in inc else inc["index"], "inclusion")
    return MaxwellGarnettIndex(host, src, float(inc["fraction"]),
                               bool(inc.get("host_real_only", False)))


# ------------------------------------------------------------------------------------------
# models
# ------------------------------------------------------------------------------------------

def mie_model(params: dict, wavelengths: np.ndarray, theta: np.ndarray):
    """Constituent model ``"mie"``: :func:`~mie_core.optics.particles.mie_bulk_optics` of
    the preset's size distribution and refractive index.

    Parameters
    ----------
    params : dict
        The preset's parameters: ``size_modes`` (see :func:`build_distribution`),
        ``refractive_index`` and ``inclusion`` (see :func:`build_index`),
        ``number_density`` and the optional ``radius_samples``, ``tolerance``,
        ``phase_tolerance``, ``forward_peak`` and ``phase_flattening`` (in [0, 1]).
    wavelengths : ndarray, shape (L,)
        Wavelengths [m].
    theta : ndarray, shape (T,)
        Scattering angles [rad].

    Returns
    -------
    beta_sca, beta_abs : ndarray, shape (L,)
        Scattering and absorption coefficients [1/m].
    phase : ndarray, shape (L, T)
        Phase function [1/sr].

    Raises
    ------
    MieSkyError
        ``phase_flattening`` outside [0, 1], or an invalid parameter.
    """
    dist = build_distribution(params["size_modes"])
    index = build_index(params)
    rs = params.get("radius_samples")
    out = mie_bulk_optics(dist, index, params["number_density"], wavelengths, theta,
                          radius_samples=None if rs in (None, "auto") else int(rs),
                          tolerance=float(params.get("tolerance", 2e-3)),
                          phase_tolerance=float(params.get("phase_tolerance", 1e-2)),
                          forward_peak=params.get("forward_peak", "energy"))
    flat = float(params.get("phase_flattening", 0.0))
    if not 0 <= flat <= 1:
        raise MieSkyError(f"phase_flattening = {flat!r} must be in [0, 1]")
    phase = (1 - flat) * out.phase + flat / (4 * np.pi)
    return out.beta_sca, out.beta_abs, phase


def _coeffs(params, wavelengths, names=("beta_sca", "beta_abs")):
    out = []
    for n in names:
        v = per_wavelength(n, params[n], wavelengths)
        if np.any(v < 0):
            raise MieSkyError(f"{n} must be >= 0 [1/m], got {v.tolist()!r}")
        out.append(v)
    return out


def _table(p, L, T):
    return np.broadcast_to(p, (L, T)).copy()


def _rayleigh_gas(params, wavelengths, theta):
    nm1 = params.get("refractivity")
    if nm1 is not None:
        nm1 = per_wavelength("refractivity", nm1, wavelengths)
    return rayleigh_gas_optics(wavelengths, theta, params["number_density"], nm1,
                               params["depolarization"], params.get("phase_depolarization"),
                               params["phase"])


def _hg(params, wavelengths, theta):
    bs, ba = _coeffs(params, wavelengths)
    g = per_wavelength("g", params["g"], wavelengths)
    return bs, ba, henyey_greenstein(np.cos(theta)[None, :], g[:, None])


def _dhg(params, wavelengths, theta):
    bs, ba = _coeffs(params, wavelengths)
    g1 = per_wavelength("g1", params["g1"], wavelengths)[:, None]
    g2 = per_wavelength("g2", params["g2"], wavelengths)[:, None]
    a = per_wavelength("alpha", params["alpha"], wavelengths)[:, None]
    return bs, ba, double_henyey_greenstein(np.cos(theta)[None, :], g1, g2, a)


def _cs(params, wavelengths, theta):
    bs, ba = _coeffs(params, wavelengths)
    g = per_wavelength("g", params["g"], wavelengths)
    return bs, ba, cornette_shanks(np.cos(theta)[None, :], g[:, None])


def _phase_by_name(params, wavelengths, theta):
    """Phase table for the angstrom/costa/manual models: their ``phase`` parameter."""
    kind = params.get("phase", "isotropic")
    mu = np.cos(theta)[None, :]
    L = wavelengths.size

    def pw(name):
        if name not in params:
            raise MieSkyError(f"phase {kind!r} needs the parameter {name!r}")
        return per_wavelength(name, params[name], wavelengths)[:, None]

    if kind == "isotropic":
        return _table(pf.isotropic_phase(mu), L, theta.size)
    if kind == "rayleigh":
        return _table(pf.rayleigh_phase(mu, float(params.get("depolarization", 0.0))), L,
                      theta.size)
    if kind == "penndorf":
        return _table(pf.penndorf_phase(mu), L, theta.size)
    if kind == "henyey_greenstein":
        return pf.henyey_greenstein(mu, pw("g"))
    if kind == "cornette_shanks":
        return pf.cornette_shanks(mu, pw("g"))
    if kind == "double_henyey_greenstein":
        return pf.double_henyey_greenstein(mu, pw("g1"), pw("g2"), pw("alpha"))
    raise MieSkyError(f"phase {kind!r} is not known; use isotropic, rayleigh, penndorf, "
                      f"henyey_greenstein, cornette_shanks or double_henyey_greenstein")


def _angstrom(params, wavelengths, theta):
    bs, ba = angstrom_extinction(wavelengths, params["alpha"], params["beta"],
                                 params["scale_height"], params["single_scattering_albedo"])
    return bs, ba, _phase_by_name(params, wavelengths, theta)


def _costa(params, wavelengths, theta):
    kappa = per_wavelength("kappa", params["kappa"], wavelengths)
    n = per_wavelength("n", params["n"], wavelengths)
    k = per_wavelength("k", params["k"], wavelengths)
    bs, ba = costa_optics(wavelengths, params["turbidity"], kappa, params["radius"], n, k,
                          params["number_density"], params["junge_exponent"],
                          params["absorption_sign"])
    if np.any(ba < 0):
        bad = wavelengths[ba < 0][0]
        raise MieSkyError(f"costa model gives negative absorption at {bad * 1e9:.0f} nm "
                          f"(β_ext from anomalous diffraction < β_sca from turbidity); "
                          f"lower the turbidity or raise number_density/radius (the paper "
                          f"used turbidity 1.01)")
    return bs, ba, _phase_by_name(params, wavelengths, theta)


def _manual(params, wavelengths, theta):
    bs, ba = _coeffs(params, wavelengths)
    return bs, ba, _phase_by_name(params, wavelengths, theta)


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

    path = PRESETS_DIR / "data" / params["cross_section_file"]
    if not path.is_file():
        raise MieSkyError(f"cross_section_file {params['cross_section_file']!r} not found in "
                          f"{PRESETS_DIR / 'data'}")
    table = read_data_table(path)
    sigma = np.interp(wavelengths, table[:, 0], table[:, 1])
    beta_abs = float(params["number_density"]) * sigma
    phase = np.full((wavelengths.size, theta.size), 1.0 / (4.0 * np.pi))
    return np.zeros_like(beta_abs), beta_abs, phase


_PHASE_DOC = ("phase: isotropic (default) | rayleigh (depolarization) | penndorf | "
              "henyey_greenstein (g) | cornette_shanks (g) | double_henyey_greenstein "
              "(g1, g2, alpha)")

#: Every model a preset can name in ``optics.model`` (looked up through
#: :data:`mie_core.optics.registry.MODELS`).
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
    "mie": ModelSpec(
        mie_model,
        required=("size_modes", "refractive_index", "number_density"),
        optional={"inclusion": None, "radius_samples": "auto", "tolerance": 2e-3, "phase_tolerance": 1e-2,
                  "forward_peak": "energy", "phase_flattening": 0.0},
        doc="Mie theory for a size distribution. size_modes: list of {type = 'lognormal', "
            "mean_ln_r (ln of r in m), sigma_ln_r} or {type = 'modified_lognormal' | "
            "'modified_gamma', effective_radius [m], effective_variance}, each with "
            "relative_number_density (default 1); refractive_index: [n, k] or a "
            "lambda_m,n,k CSV in presets/data (e.g. 'water_refractive_index.csv'); "
            "inclusion: {fraction, index = [n, k] | file = '...csv', host_real_only} mixed "
            "by Maxwell-Garnett; number_density [1/m³]; radius_samples: radii per mode or "
            "'auto' (nested trapezoid in ln r refined until β changes < tolerance relative to "
            "β_ext and P < phase_tolerance in ∫|ΔP|dΩ); "
            "forward_peak: 'energy' (first cells hold the exact forward-lobe energy) or "
            "'sample'; phase_flattening in [0, 1] mixes in the isotropic phase.",
    ),
    "rayleigh_gas": ModelSpec(
        _rayleigh_gas,
        required=("number_density",),
        optional={"depolarization": 0.0, "refractivity": None,
                  "phase_depolarization": None, "phase": "rayleigh"},
        molecular=True,
        doc="Rayleigh gas: β = N·24π³/(N²λ⁴)((n²−1)/(n²+2))²(6+3δ)/(6−7δ). number_density "
            "[1/m³]; depolarization δ; refractivity n−1 at that density (number, per "
            "wavelength list or table; default Penndorf's standard air); "
            "phase_depolarization (default δ); phase 'rayleigh' or 'penndorf'.",
    ),
    "henyey_greenstein": ModelSpec(
        _hg, required=("beta_sca", "g"), optional={"beta_abs": 0.0},
        doc="Henyey-Greenstein phase with g; beta_sca, beta_abs [1/m] (number or one per "
            "wavelength or table).",
    ),
    "double_henyey_greenstein": ModelSpec(
        _dhg, required=("beta_sca", "g1", "g2", "alpha"), optional={"beta_abs": 0.0},
        doc="α·HG(g1) + (1−α)·HG(−g2) (paper eq. 5; g2 > 0 is a backward lobe); "
            "beta_sca, beta_abs [1/m]; g1, g2, alpha per wavelength or one.",
    ),
    "cornette_shanks": ModelSpec(
        _cs, required=("beta_sca", "g"), optional={"beta_abs": 0.0},
        doc="Cornette-Shanks phase with g (paper eq. 6); beta_sca, beta_abs [1/m].",
    ),
    "angstrom": ModelSpec(
        _angstrom, required=("beta",),
        optional={"alpha": 0.0, "scale_height": 1200.0, "single_scattering_albedo": 0.9,
                  "phase": "cornette_shanks", "g": 0.8},
        doc="Ångström turbidity: β_ext = beta·(λ/µm)^−alpha / scale_height [1/m], split "
            "by single_scattering_albedo; " + _PHASE_DOC + " (default Cornette-Shanks "
            "g = 0.8, Bruneton's demo).",
    ),
    "costa": ModelSpec(
        _costa, required=("kappa",),
        optional={"turbidity": 1.01, "junge_exponent": 4.0, "radius": 1.6e-6,
                  "n": 1.52, "k": [0.013, 0.006, 0.001], "number_density": 2e6,
                  "absorption_sign": "costa", "phase": "double_henyey_greenstein",
                  "g1": [0.67, 0.4, 0.03], "g2": 0.094, "alpha": 0.743},
        doc="Costa et al. 2021: β_sca = 0.434c π(2π/λ)^(ν−2) κ with c = (0.65T−0.65)1e-16 "
            "(turbidity T, junge_exponent ν, kappa κ), β_abs = N πr² Q_ext(ADA) − β_sca "
            "(radius [m], n, k, number_density [1/m³], absorption_sign 'costa' as the "
            "original code or 'physical'); " + _PHASE_DOC + " (defaults: the paper's "
            "Table 1 for 440/550/680 nm).",
    ),
    "manual": ModelSpec(
        _manual, required=("beta_sca",), optional={"beta_abs": 0.0, "phase": "isotropic"},
        doc="Given beta_sca, beta_abs [1/m] (number, per wavelength, or table); "
            + _PHASE_DOC + ".",
    ),
    "cosmoscout_tables": ModelSpec(
        # resolved when first used: the reader of CosmoScout's files lives in the interop
        # layer above (a model by name, not an import: see docs/ARCHITECTURE.md)
        "mie_core.interop.cosmoscout:tables_model", required=("prefix",), optional={},
        doc="Import CosmoScout VR CSV tables PREFIX_phase.csv, PREFIX_scattering.csv, "
            "PREFIX_absorption.csv (path, or a name in presets/data); interpolated "
            "linearly in λ and θ, phase renormalised to 1.",
    ),
}
