"""Interoperability with CosmoScout VR's csp-atmospheres scattering-table generator.

Formats (docs/ARCHITECTURE.md, "Interoperability with CosmoScout VR"; CosmoScout VR's
``plugins/csp-atmospheres/scattering-table-generator``):

- Mie settings JSON: ``sizeModes`` (``logNormal`` with ``mean``/``sigma`` of ln r in
  metres; ``modifiedLogNormal`` and ``modifiedGamma`` with ``effectiveRadius`` [m] and
  ``effectiveVariance``; ``gamma`` with ``shape`` and ``scale`` [m]; each with
  ``relativeNumberDensity``), ``ior`` a list of
  ``[wavelength_m, [n, k]]`` (one entry = constant, CosmoScout writes wavelength 0
  then), optional ``inclusion`` ``{fraction, ior}``. As in the original, with an
  inclusion only the host's real part is used (Maxwell-Garnett), and indices are
  interpolated linearly in λ and clamped outside the table.
- Density settings JSON: ``densityModes`` of ``exponential`` (exp(−h/H)),
  ``doubleExponential`` (exp(1 − exp(h/H))) with ``scaleHeight`` [m], ``tent``
  (max(0, 1 − |h − h₀|/w)) with ``peakAltitude``/``width`` [m], each with
  ``relativeNumberDensity``; the profile is Σ rel_i f_i / Σ rel_i.
- CSV tables: ``PREFIX_phase.csv`` header ``lambda,θ₀,θ₁,...`` (degrees, even from 0 to
  180), one row per wavelength [m] with P [1/sr] normalised to 1 over the sphere;
  ``PREFIX_scattering.csv`` ``lambda,beta_sca`` and ``PREFIX_absorption.csv``
  ``lambda,beta_abs`` [1/m]; ``PREFIX_density.csv`` header ``density`` then one value
  per evenly spaced altitude. Numbers are written as the shortest round-trip decimal
  (as the original's ``std::format("{}")``).
"""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from mie_core.errors import MieSkyError

__all__ = [
    "read_mie_settings",
    "mie_settings_to_params",
    "read_density_settings",
    "sample_density",
    "write_phase_csv",
    "write_coefficient_csv",
    "write_density_csv",
    "read_tables",
    "tables_model",
    "cosmoscout_theta",
]


def _load_json(path) -> dict:
    p = Path(path)
    try:
        with open(p, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError as exc:
        raise MieSkyError(f"settings file {str(p)!r} not found") from exc
    except json.JSONDecodeError as exc:
        raise MieSkyError(f"{p}: not valid JSON ({exc})") from exc
    except UnicodeDecodeError:
        raise MieSkyError(f"{p}: not a text file (JSON is UTF-8 text)") from None
    except IsADirectoryError:
        raise MieSkyError(f"settings file {str(p)!r} is a folder, not a JSON file") from None
    except OSError as exc:
        raise MieSkyError(f"settings file {str(p)!r} cannot be read: {exc.strerror or exc}") from None
    if not isinstance(data, dict):
        raise MieSkyError(f"{p}: expected a JSON object at the top level")
    return data


def _ior_table(entries, where):
    """A CosmoScout ``ior`` list -> callable m(λ) (linear, clamped, like the original)."""
    from mie_core.optics.refractive_index import ConstantIndex, TabulatedIndex
    if not isinstance(entries, list) or len(entries) == 0:
        raise MieSkyError(f"{where}: 'ior' must be a non-empty list of [wavelength_m, [n, k]]")
    try:
        rows = sorted((float(e[0]), float(e[1][0]), float(e[1][1])) for e in entries)
    except (TypeError, ValueError, IndexError) as exc:
        raise MieSkyError(f"{where}: 'ior' entries must be [wavelength_m, [n, k]]") from exc
    if len(rows) == 1:
        return ConstantIndex(complex(rows[0][1], rows[0][2]))
    a = np.asarray(rows)
    return TabulatedIndex(a[:, 0], a[:, 1], a[:, 2], extrapolate="clamp", name=where)


def read_mie_settings(path):
    """Read a CosmoScout Mie settings JSON.

    Parameters
    ----------
    path : str or Path
        The settings file.

    Returns
    -------
    distribution : Multimodal
        Size distribution (radii in metres).
    index : callable
        m(λ [m]) -> complex ndarray.

    Raises
    ------
    MieSkyError
        A malformed file: no size modes, an unsupported or incomplete mode, a bad ``ior``
        or ``inclusion``.
    """
    from mie_core.optics.refractive_index import MaxwellGarnettIndex
    from mie_core.optics.size_distribution import LogNormal, ModifiedGamma, Multimodal, \
        modified_lognormal
    data = _load_json(path)
    where = str(path)
    modes_in = data.get("sizeModes")
    if not isinstance(modes_in, list) or not modes_in:
        raise MieSkyError(f"{where}: 'sizeModes' must be a non-empty list")
    modes, rel = [], []
    for i, m in enumerate(modes_in):
        try:
            kind = m["type"]
            if kind == "logNormal":
                modes.append(LogNormal(m["mean"], m["sigma"]))
            elif kind == "modifiedLogNormal":
                modes.append(modified_lognormal(m["effectiveRadius"], m["effectiveVariance"]))
            elif kind == "modifiedGamma":
                modes.append(ModifiedGamma(m["effectiveRadius"], m["effectiveVariance"]))
            elif kind == "gamma":
                # gamma(shape α, scale b) is the modified gamma with v = 1/(α + 2),
                # r_eff = b (α + 2) (Hansen & Travis 1974 eq. 2.56)
                a, b = float(m["shape"]), float(m["scale"])
                if not (a > 0 and b > 0):
                    raise MieSkyError(f"{where}: sizeModes[{i}] gamma needs shape > 0 and "
                                      f"scale > 0 [m]")
                modes.append(ModifiedGamma(b * (a + 2), 1.0 / (a + 2)))
            else:
                raise MieSkyError(f"{where}: sizeModes[{i}].type {kind!r} is not supported "
                                  f"(logNormal, modifiedLogNormal, modifiedGamma, gamma)")
            rel.append(m["relativeNumberDensity"])
        except (KeyError, TypeError) as exc:
            raise MieSkyError(f"{where}: sizeModes[{i}] lacks {exc}") from exc
    dist = Multimodal(tuple(modes), tuple(rel))
    index = _ior_table(data.get("ior"), where)
    if "inclusion" in data:
        inc = data["inclusion"]
        try:
            index = MaxwellGarnettIndex(index, _ior_table(inc["ior"], where + " inclusion"),
                                        float(inc["fraction"]), host_real_only=True)
        except (KeyError, TypeError) as exc:
            raise MieSkyError(f"{where}: 'inclusion' needs 'fraction' and 'ior'") from exc
    return dist, index


def mie_settings_to_params(path) -> dict:
    """The ``mie`` model parameters (a preset's optics table) equivalent to a settings file.

    Index tables are not written to files: a constant index becomes ``[n, k]``; tabulated
    ones are reported in an error with the advice to save them as a CSV in presets/data.

    Parameters
    ----------
    path : str or Path
        The CosmoScout Mie settings JSON.

    Returns
    -------
    dict
        ``size_modes`` and ``refractive_index`` of the ``mie`` model.

    Raises
    ------
    MieSkyError
        A tabulated ``ior``.
    """
    data = _load_json(path)
    names = {"logNormal": ("lognormal", "mean", "sigma", "mean_ln_r", "sigma_ln_r"),
             "modifiedLogNormal": ("modified_lognormal", "effectiveRadius",
                                   "effectiveVariance", "effective_radius",
                                   "effective_variance"),
             "modifiedGamma": ("modified_gamma", "effectiveRadius", "effectiveVariance",
                               "effective_radius", "effective_variance")}
    modes = []
    for m in data.get("sizeModes", []):
        t, a, b, na, nb = names[m["type"]]
        modes.append({"type": t, na: m[a], nb: m[b],
                      "relative_number_density": m["relativeNumberDensity"]})
    ior = data["ior"]
    if len(ior) != 1:
        raise MieSkyError(f"{path}: tabulated 'ior' must be saved as a lambda_m,n,k CSV in "
                          f"presets/data and named in refractive_index")
    return {"size_modes": modes, "refractive_index": list(ior[0][1])}


def read_density_settings(path) -> list[dict]:
    """Read a CosmoScout density settings JSON.

    Parameters
    ----------
    path : str or Path
        The settings file.

    Returns
    -------
    list of dict
        Its ``densityModes``, checked.

    Raises
    ------
    MieSkyError
        No modes, an unknown type, a missing key, or a scale height or width not > 0 [m].
    """
    data = _load_json(path)
    modes = data.get("densityModes")
    if not isinstance(modes, list) or not modes:
        raise MieSkyError(f"{path}: 'densityModes' must be a non-empty list")
    need = {"exponential": ("scaleHeight",), "doubleExponential": ("scaleHeight",),
            "tent": ("peakAltitude", "width")}
    for i, m in enumerate(modes):
        if not isinstance(m, dict) or m.get("type") not in need:
            raise MieSkyError(f"{path}: densityModes[{i}].type must be one of "
                              f"{', '.join(need)}")
        for k in need[m["type"]] + ("relativeNumberDensity",):
            if k not in m:
                raise MieSkyError(f"{path}: densityModes[{i}] ({m['type']}) lacks {k!r}")
        if m["type"] != "tent" and not float(m["scaleHeight"]) > 0:
            raise MieSkyError(f"{path}: densityModes[{i}].scaleHeight must be > 0 [m]")
        if m["type"] == "tent" and not float(m["width"]) > 0:
            raise MieSkyError(f"{path}: densityModes[{i}].width must be > 0 [m]")
    return modes


def sample_density(modes, altitudes) -> np.ndarray:
    """Relative density Σ rel_i f_i(h) / Σ rel_i at altitudes h [m] (dimensionless).

    Parameters
    ----------
    modes : list of dict
        CosmoScout density modes (as :func:`read_density_settings` returns them).
    altitudes : array_like
        Altitudes h [m].

    Returns
    -------
    ndarray
        Relative density (dimensionless).

    Raises
    ------
    MieSkyError
        The relative number densities sum to 0.
    """
    h = np.asarray(altitudes, dtype=float)
    total = np.zeros_like(h)
    wsum = 0.0
    for m in modes:
        w = float(m["relativeNumberDensity"])
        if m["type"] == "exponential":
            f = np.exp(-h / float(m["scaleHeight"]))
        elif m["type"] == "doubleExponential":
            f = np.exp(1.0 - np.exp(h / float(m["scaleHeight"])))
        else:
            f = np.maximum(0.0, 1.0 - np.abs((h - float(m["peakAltitude"])) / float(m["width"])))
        total += w * f
        wsum += w
    if wsum <= 0:
        raise MieSkyError("density modes: relative number densities sum to 0")
    return total / wsum


def cosmoscout_theta(theta_samples: int) -> np.ndarray:
    """CosmoScout's angle grid [rad]: ``theta_samples`` from 0 to 90° → 2T − 1 to 180°.

    Parameters
    ----------
    theta_samples : int
        T, the angles from 0 to 90°, ≥ 2.

    Returns
    -------
    ndarray, shape (2T − 1,)
        Scattering angles [rad], 0 to π.

    Raises
    ------
    MieSkyError
        T < 2.
    """
    t = int(theta_samples)
    if t < 2:
        raise MieSkyError(f"theta samples must be >= 2 (angles from 0 to 90°), got {t}")
    return np.linspace(0.0, np.pi, 2 * t - 1)


def _fmt(v: float) -> str:
    return repr(float(v))


def write_phase_csv(path, wavelengths, theta, phase) -> None:
    """Write ``lambda,θ_deg...`` rows (header in degrees).

    Parameters
    ----------
    path : str or Path
        The CSV file.
    wavelengths : array_like, shape (L,)
        λ [m].
    theta : array_like, shape (T,)
        Scattering angles θ [rad].
    phase : array_like, shape (L, T)
        P [1/sr] at θ.
    """
    th_deg = np.degrees(np.asarray(theta, dtype=float))
    n = th_deg.size
    header = ["lambda"] + [_fmt(180.0 * t / (n - 1)) for t in range(n)]
    with open(path, "w", newline="") as fh:
        fh.write(",".join(header) + "\n")
        for lam, row in zip(np.atleast_1d(wavelengths), np.atleast_2d(phase)):
            fh.write(",".join([_fmt(lam)] + [_fmt(p) for p in row]) + "\n")


def write_coefficient_csv(path, wavelengths, values, name) -> None:
    """Write ``lambda,<name>`` rows.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    wavelengths : array_like, shape (L,)
        λ [m].
    values : array_like, shape (L,)
        The coefficient [1/m].
    name : str
        The column name.
    """
    with open(path, "w", newline="") as fh:
        fh.write(f"lambda,{name}\n")
        for lam, v in zip(np.atleast_1d(wavelengths), np.atleast_1d(values)):
            fh.write(f"{_fmt(lam)},{_fmt(v)}\n")


def write_density_csv(path, densities) -> None:
    """Write ``density`` then one value per altitude.

    Parameters
    ----------
    path : str or Path
        The CSV file.
    densities : array_like
        Relative densities (dimensionless), one per altitude.
    """
    with open(path, "w", newline="") as fh:
        fh.write("density\n")
        for d in np.atleast_1d(densities):
            fh.write(_fmt(d) + "\n")


def _read_csv(path):
    p = Path(path)
    try:
        with open(p, newline="") as fh:
            rows = [r for r in csv.reader(fh) if r and not r[0].startswith("#")]
    except FileNotFoundError as exc:
        raise MieSkyError(f"CosmoScout table {str(p)!r} not found") from exc
    if len(rows) < 2:
        raise MieSkyError(f"{p}: needs a header row and at least one data row")
    try:
        data = np.asarray([[float(v) for v in r] for r in rows[1:]])
    except ValueError as exc:
        raise MieSkyError(f"{p}: non-numeric value ({exc})") from exc
    return rows[0], data


def read_tables(prefix):
    """Read PREFIX_phase.csv, PREFIX_scattering.csv, PREFIX_absorption.csv.

    Parameters
    ----------
    prefix : str or Path
        The common prefix of the files (also looked up in ``presets/data``).

    Returns
    -------
    wavelengths : ndarray, shape (L,)
        Wavelengths [m].
    theta : ndarray, shape (T,)
        Scattering angles [rad].
    phase : ndarray, shape (L, T)
        Phase function [1/sr].
    beta_sca, beta_abs : ndarray, shape (L,)
        Scattering and absorption coefficients [1/m].

    Raises
    ------
    MieSkyError
        A file missing or malformed, or tables that list different wavelengths.
    """
    from mie_core.optics.refractive_index import data_dir
    pre = str(prefix)
    if not Path(pre + "_phase.csv").is_file() and (data_dir() / Path(pre).name).parent.is_dir():
        cand = data_dir() / Path(pre).name
        if Path(str(cand) + "_phase.csv").is_file():
            pre = str(cand)
    head, ph = _read_csv(pre + "_phase.csv")
    try:
        theta = np.radians([float(v) for v in head[1:]])
    except ValueError as exc:
        raise MieSkyError(f"{pre}_phase.csv: header must be lambda,angles in degrees") from exc
    _, sca = _read_csv(pre + "_scattering.csv")
    _, absn = _read_csv(pre + "_absorption.csv")
    lam = ph[:, 0]
    if sca.shape[0] != lam.size or absn.shape[0] != lam.size or not (
            np.allclose(sca[:, 0], lam) and np.allclose(absn[:, 0], lam)):
        raise MieSkyError(f"{pre}: phase, scattering and absorption tables must list the "
                          f"same wavelengths")
    if ph.shape[1] != theta.size + 1:
        raise MieSkyError(f"{pre}_phase.csv: rows must have one value per header angle")
    return lam, theta, ph[:, 1:], sca[:, 1], absn[:, 1]


def tables_model(params, wavelengths, theta):
    """Model ``cosmoscout_tables``: tables interpolated linearly in λ (no extrapolation
    beyond 1e-9 relative) and θ, the phase renormalised to 1 over the sphere.

    Parameters
    ----------
    params : dict
        The preset's parameters: ``prefix`` (see :func:`read_tables`).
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
        Wavelengths outside the tables.
    """
    from mie_core.optics.particles import phase_integral
    lam0, th0, ph0, bs0, ba0 = read_tables(params["prefix"])
    lam = np.atleast_1d(np.asarray(wavelengths, dtype=float))
    order = np.argsort(lam0)
    lam0, ph0, bs0, ba0 = lam0[order], ph0[order], bs0[order], ba0[order]
    if lam0.size > 1 and (np.any(lam < lam0[0] * (1 - 1e-9)) or np.any(lam > lam0[-1] * (1 + 1e-9))):
        raise MieSkyError(f"wavelengths {lam.min():.4g}..{lam.max():.4g} m lie outside the "
                          f"CosmoScout tables' {lam0[0]:.4g}..{lam0[-1]:.4g} m")
    if lam0.size == 1:
        bs = np.full(lam.size, bs0[0])
        ba = np.full(lam.size, ba0[0])
        rows = np.repeat(ph0, lam.size, axis=0)
    else:
        bs = np.interp(lam, lam0, bs0)
        ba = np.interp(lam, lam0, ba0)
        rows = np.stack([np.interp(lam, lam0, ph0[:, j]) for j in range(th0.size)], axis=1)
    phase = np.stack([np.interp(theta, th0, r) for r in rows])
    norm = phase_integral(theta, phase)
    return bs, ba, phase / norm[:, None]
