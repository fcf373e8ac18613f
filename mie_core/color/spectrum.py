"""Solar spectrum and the conversion of spectral radiance to Blender's RGB.

Blender's scene-linear working space is linear Rec.709 (sRGB primaries, D65 white). A
spectral radiance sampled at N wavelengths is turned into RGB as Bruneton's demo does: the
radiance is assumed to be the solar spectrum times a smooth factor that is interpolated
linearly between the sampled wavelengths (and held constant beyond them), and is integrated
against the CIE 1931 2° colour-matching functions (colour-science) at 1 nm. That is linear in
the N samples, so it reduces to a 3 × N matrix.

Units. Spectral radiance L(λ) in W·m⁻²·sr⁻¹·nm⁻¹ gives luminance Y = 683 lm/W ·
∫ L(λ) ȳ(λ) dλ in cd/m². Blender's RGB is that colour divided by 683 (so Y_Blender is the
radiance of the same luminance at 555 nm, in W·m⁻²·sr⁻¹; Blender's Sun lamp strength is
then an irradiance in W/m²). A clear daytime sky is about 5–15 in these units, the sun about
100–150 W/m²: a daylight scene wants a film exposure of about −6 EV.
"""
from __future__ import annotations

import functools

import numpy as np

from mie_core import PRESETS_DIR
from mie_core.errors import MieSkyError

#: Maximum luminous efficacy [lm/W].
K_M = 683.0


@functools.lru_cache(maxsize=8)
def _solar_table(filename: str) -> tuple[np.ndarray, np.ndarray]:
    path = PRESETS_DIR / "data" / filename
    data = read_data_table(path)
    return data[:, 0], data[:, 1]


def read_data_table(path) -> np.ndarray:
    """Numbers of a ``presets/data`` CSV: ``#`` comment lines, one header row, then rows.

    Parameters
    ----------
    path : str or Path
        The CSV file.

    Returns
    -------
    ndarray, shape (rows, columns)
        The numbers, in the units the file's header names.
    """
    lines = [line for line in path.read_text(encoding="utf-8").splitlines()
             if line.strip() and not line.startswith("#")]
    return np.array([[float(v) for v in line.split(",")] for line in lines[1:]], ndmin=2)


def solar_irradiance(source, wavelengths_nm: np.ndarray, distance_au: float = 1.0) -> np.ndarray:
    """Extraterrestrial solar spectral irradiance at the given wavelengths.

    Parameters
    ----------
    source : str or float
        A data file name in ``presets/data`` (10 nm bins, value of the bin that starts at λ,
        interpolated linearly between bin starts) or a constant [W·m⁻²·nm⁻¹].
    wavelengths_nm : array_like
        Wavelengths [nm].
    distance_au : float, optional
        Sun distance [AU]; the irradiance is scaled by 1/distance_au².

    Returns
    -------
    ndarray
        Spectral irradiance [W·m⁻²·nm⁻¹].
    """
    wavelengths_nm = np.asarray(wavelengths_nm, dtype=float)
    if isinstance(source, str):
        lam, value = _solar_table(source)
        if wavelengths_nm.min() < lam[0] or wavelengths_nm.max() > lam[-1] + 10.0:
            raise MieSkyError(f"wavelengths {wavelengths_nm.min():g}–{wavelengths_nm.max():g} nm "
                              f"are outside the solar spectrum {source!r} "
                              f"({lam[0]:g}–{lam[-1] + 10:g} nm)")
        e = np.interp(wavelengths_nm, lam, value)
    else:
        e = np.full(wavelengths_nm.shape, float(source))
    return e / distance_au ** 2


#: colour-science's CIE 1931 2° colour-matching functions and its XYZ → sRGB matrix, as
#: shipped data (``presets/data``): importing colour-science costs 1–2.5 s (SciPy, and its
#: plotting package where Matplotlib is installed) — most of a preview bake's 2–2.8 s and of
#: every CLI call — for two constant tables. tests/test_colour_data.py checks both against
#: the library, value for value.
CMFS_FILE = "cie1931_2deg_cmfs.csv"
XYZ_TO_RGB_FILE = "srgb_xyz_to_rgb_matrix.csv"


def _data_table(name: str, columns: int) -> np.ndarray:
    """:func:`read_data_table` of a shipped colour table, with ``columns`` columns."""
    path = PRESETS_DIR / "data" / name
    try:
        table = read_data_table(path)
        if table.shape[1] != columns:
            raise ValueError(f"expected {columns} columns, found shape {table.shape}")
    except (OSError, ValueError) as exc:
        raise MieSkyError(f"cannot read the colour data {path}: {exc} (it ships with Mie Sky "
                          "in presets/data; reinstall or restore it)") from exc
    return table


@functools.lru_cache(maxsize=1)
def _cmfs():
    """(wavelengths [nm] (W,), x̄ ȳ z̄ (W, 3)): the CIE 1931 2° observer at 1 nm."""
    table = _data_table(CMFS_FILE, 4)
    return table[:, 0], table[:, 1:]


@functools.lru_cache(maxsize=1)
def _xyz_to_rgb():
    return _data_table(XYZ_TO_RGB_FILE, 3)


def xyz_to_rgb_matrix() -> np.ndarray:
    """CIE XYZ → linear Rec.709/sRGB (Blender's scene-linear default), colour-science's
    ``RGB_COLOURSPACES["sRGB"].matrix_XYZ_to_RGB`` (shipped, see :data:`CMFS_FILE`)."""
    return _xyz_to_rgb().copy()


def spectral_to_xyz_weights(wavelengths_nm, solar_source, distance_au: float = 1.0) -> np.ndarray:
    """3 × N matrix W with XYZ [cd/m²] = W · L for radiance samples L [W·m⁻²·sr⁻¹·nm⁻¹].

    The spectrum between samples is E_sun(λ)·f(λ) with f linear in λ between the samples
    L_i/E_sun(λ_i) and constant outside them (Bruneton's demo makes the same assumption).

    Parameters
    ----------
    wavelengths_nm : array_like, shape (N,)
        Sample wavelengths [nm].
    solar_source : str or float
        The solar spectrum (see :func:`solar_irradiance`).
    distance_au : float, optional
        Sun distance [AU].

    Returns
    -------
    ndarray, shape (3, N)
        W [cd·m⁻² per W·m⁻²·sr⁻¹·nm⁻¹].
    """
    lam = np.asarray(wavelengths_nm, dtype=float)
    order = np.argsort(lam)
    lam_cmf, cmf = _cmfs()
    e_full = solar_irradiance(solar_source, lam_cmf, distance_au)
    e_samples = solar_irradiance(solar_source, lam, distance_au)
    weights = np.zeros((3, lam.size))
    for k, i in enumerate(order):
        hat = np.zeros(lam.size)
        hat[k] = 1.0
        f = np.interp(lam_cmf, lam[order], hat)  # hat function of sample i (constant beyond ends)
        weights[:, i] = K_M * (cmf * (e_full * f)[:, None]).sum(axis=0) / e_samples[i]
    return weights


def spectral_to_rgb_weights(wavelengths_nm, solar_source, distance_au: float = 1.0) -> np.ndarray:
    """3 × N matrix taking radiance samples to Blender RGB (XYZ/683 in linear Rec.709).

    Parameters
    ----------
    wavelengths_nm : array_like, shape (N,)
        Sample wavelengths [nm].
    solar_source : str or float
        The solar spectrum (see :func:`solar_irradiance`).
    distance_au : float, optional
        Sun distance [AU].

    Returns
    -------
    ndarray, shape (3, N)
        Weights from radiance [W·m⁻²·sr⁻¹·nm⁻¹] to Blender RGB radiance (XYZ [cd/m²] / 683,
        in linear Rec. 709).
    """
    return xyz_to_rgb_matrix() @ spectral_to_xyz_weights(wavelengths_nm, solar_source,
                                                         distance_au) / K_M


def luminance(xyz_weights: np.ndarray, radiance: np.ndarray) -> np.ndarray:
    """Luminance of spectral radiance samples.

    Parameters
    ----------
    xyz_weights : ndarray, shape (3, N)
        From :func:`spectral_to_xyz_weights`.
    radiance : array_like, shape (..., N)
        Spectral radiance [W·m⁻²·sr⁻¹·nm⁻¹] (last axis = wavelengths).

    Returns
    -------
    ndarray, shape (...)
        Luminance [cd/m²].
    """
    return radiance @ xyz_weights[1]
