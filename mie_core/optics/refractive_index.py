"""Complex refractive indices m(λ) = n + ik: constant, tabulated, and mixed.

Wavelengths in metres; n and k dimensionless, k ≥ 0 absorbs (Bohren & Huffman 1983
convention, as in :mod:`mie_core.optics.mie`).

- :class:`ConstantIndex`: one value at every wavelength.
- :class:`TabulatedIndex`: measured n(λ), k(λ) interpolated linearly in λ (as the
  CosmoScout VR generator does). Outside the table it raises, unless ``extrapolate`` is
  ``"clamp"`` (CosmoScout's behaviour: the end values).
- :func:`maxwell_garnett`: effective index of a host with spherical inclusions
  (Maxwell Garnett 1904; Bohren & Huffman 1983 eq. 8.50):
  ε_eff = ε_h (ε_i + 2ε_h + 2f(ε_i − ε_h)) / (ε_i + 2ε_h − f(ε_i − ε_h)), ε = m².
- :func:`read_index_table`: a CSV file of ``lambda_m,n,k`` rows (``#`` comment lines
  allowed), such as the tables in ``presets/data``.
"""
from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mie_core import PRESETS_DIR
from mie_core.errors import MieSkyError

__all__ = [
    "ConstantIndex",
    "TabulatedIndex",
    "MaxwellGarnettIndex",
    "maxwell_garnett",
    "read_index_table",
    "data_dir",
    "find_data_file",
]


def data_dir() -> Path:
    """The shipped measured-data folder ``presets/data`` beside the package."""
    return PRESETS_DIR / "data"


def find_data_file(name: str | Path) -> Path:
    """Path of a data file: as given if it exists, else looked up in ``presets/data``.

    Parameters
    ----------
    name : str or Path
        A path, or the name of a file in ``presets/data``.

    Returns
    -------
    Path
        The file found.

    Raises
    ------
    MieSkyError
        Neither exists (the message lists the available CSV files).
    """
    p = Path(name)
    if p.is_file():
        return p
    q = data_dir() / p.name
    if q.is_file():
        return q
    avail = sorted(f.name for f in data_dir().glob("*.csv")) if data_dir().is_dir() else []
    raise MieSkyError(f"data file {str(name)!r} not found (looked in the current folder and "
                      f"in {data_dir()}); available: {', '.join(avail) or 'none'}")


def _complex(value, what="refractive index") -> complex:
    try:
        if isinstance(value, (list, tuple)) and len(value) == 2:
            c = complex(float(value[0]), float(value[1]))
        else:
            c = complex(value)
    except (TypeError, ValueError) as exc:
        raise MieSkyError(f"{what} must be a complex number n+ik or a pair [n, k], got "
                          f"{value!r}") from exc
    if not (np.isfinite(c.real) and np.isfinite(c.imag)) or c.real <= 0 or c.imag < 0:
        raise MieSkyError(f"{what} {value!r} is not allowed: n must be finite and > 0 and "
                          f"k finite and >= 0")
    return c


def _wavelengths(lam) -> np.ndarray:
    lam = np.atleast_1d(np.asarray(lam, dtype=float))
    if not np.all(np.isfinite(lam)) or np.any(lam <= 0):
        raise MieSkyError(f"wavelengths must be finite and > 0 [m], got {lam!r}")
    return lam


@dataclass(frozen=True)
class ConstantIndex:
    """Wavelength-independent refractive index m = n + ik (dimensionless).

    Parameters
    ----------
    m : complex, number or pair [n, k]
        The index, n finite and > 0, k finite and ≥ 0 (dimensionless).
    """

    m: complex

    def __post_init__(self):
        object.__setattr__(self, "m", _complex(self.m))

    def __call__(self, wavelengths) -> np.ndarray:
        """m at the wavelengths [m] (complex array).

        Parameters
        ----------
        wavelengths : array_like
            Wavelengths [m], finite and > 0.

        Returns
        -------
        ndarray, complex
            m (dimensionless), one per wavelength.
        """
        return np.full(_wavelengths(wavelengths).shape, self.m, dtype=complex)


@dataclass(frozen=True)
class TabulatedIndex:
    """Refractive index from a table, linearly interpolated in wavelength.

    Parameters
    ----------
    wavelengths : array_like
        Strictly increasing table wavelengths [m].
    n, k : array_like
        Real and imaginary parts (dimensionless, n > 0, k ≥ 0).
    extrapolate : {"error", "clamp"}
        Outside the table: raise :class:`MieSkyError` (default) or use the end values.
    name : str
        Shown in error messages.
    """

    wavelengths: np.ndarray
    n: np.ndarray
    k: np.ndarray
    extrapolate: str = "error"
    name: str = "refractive index table"

    def __post_init__(self):
        lam = np.asarray(self.wavelengths, dtype=float)
        n = np.asarray(self.n, dtype=float)
        k = np.asarray(self.k, dtype=float)
        if lam.ndim != 1 or lam.size == 0 or n.shape != lam.shape or k.shape != lam.shape:
            raise MieSkyError(f"{self.name}: wavelengths, n and k must be 1-D lists of the "
                              f"same non-zero length")
        if lam.size > 1 and np.any(np.diff(lam) <= 0):
            raise MieSkyError(f"{self.name}: wavelengths must be strictly increasing")
        if not (np.all(np.isfinite(n)) and np.all(np.isfinite(k)) and np.all(n > 0)
                and np.all(k >= 0)):
            raise MieSkyError(f"{self.name}: n must be finite and > 0 and k finite and >= 0")
        if self.extrapolate not in ("error", "clamp"):
            raise MieSkyError(f"extrapolate must be 'error' or 'clamp', got "
                              f"{self.extrapolate!r}")
        object.__setattr__(self, "wavelengths", lam)
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "k", k)

    def __call__(self, wavelengths) -> np.ndarray:
        """m at the wavelengths [m] (complex array), linear in λ."""
        lam = _wavelengths(wavelengths)
        lo, hi = self.wavelengths[0], self.wavelengths[-1]
        if self.extrapolate == "error":
            out = (lam < lo * (1 - 1e-9)) | (lam > hi * (1 + 1e-9))
            if np.any(out):
                raise MieSkyError(f"wavelength {lam[out][0]:.6g} m is outside the "
                                  f"{self.name} ({lo:.6g} to {hi:.6g} m)")
        return (np.interp(lam, self.wavelengths, self.n)
                + 1j * np.interp(lam, self.wavelengths, self.k))


def maxwell_garnett(host, inclusion, fraction):
    """Maxwell Garnett effective refractive index of a host with spherical inclusions.

    ε_eff = ε_h (ε_i + 2ε_h + 2f(ε_i − ε_h)) / (ε_i + 2ε_h − f(ε_i − ε_h)), ε = m²
    (Bohren & Huffman 1983, eq. 8.50).

    Parameters
    ----------
    host, inclusion : complex or array_like
        Refractive indices of host (matrix) and inclusion material (dimensionless).
    fraction : float
        Volume fraction of the inclusions, 0 ≤ f ≤ 1.

    Returns
    -------
    complex ndarray
        Effective index: the root of ε_eff with positive real part (n > 0), its imaginary
        part clamped at 0 from below (for passive materials Im ε_eff ≥ 0, so a negative k
        can only be rounding). At f = 0 it is the host's index, at f = 1 the inclusion's.

    Examples
    --------
    >>> complex(maxwell_garnett(1.5, 2.9 + 0.5j, 0.0))
    (1.5+0j)
    """
    f = float(fraction)
    if not np.isfinite(f) or f < 0 or f > 1:
        raise MieSkyError(f"inclusion volume fraction {fraction!r} is not allowed: it must "
                          f"be in [0, 1]")
    host = np.asarray(host, dtype=complex)
    inclusion = np.asarray(inclusion, dtype=complex)
    if f == 0.0:
        return np.broadcast_arrays(host, inclusion)[0].copy()
    if f == 1.0:
        return np.broadcast_arrays(inclusion, host)[0].copy()
    eh = host ** 2
    ei = inclusion ** 2
    eff = eh * (ei + 2 * eh + 2 * f * (ei - eh)) / (ei + 2 * eh - f * (ei - eh))
    # The principal root has Re ≥ 0: the physical branch (n > 0). Flipping the whole root
    # to make Im ≥ 0 (as before) turned a rounding-level Im < 0 into n = −1.5.
    m = np.sqrt(eff)
    return m.real + 1j * np.maximum(m.imag, 0.0)


@dataclass(frozen=True)
class MaxwellGarnettIndex:
    """Host index with an inclusion mixed by :func:`maxwell_garnett`, both of λ [m].

    Parameters
    ----------
    host, inclusion : callable
        Refractive indices m(λ) of the host and of the inclusion (λ [m], dimensionless m).
    fraction : float
        Volume fraction of the inclusion (validated by :func:`maxwell_garnett`).
    host_real_only : bool
        Use only the real part of the host (as the CosmoScout VR generator does when an
        inclusion is present).
    """

    host: object
    inclusion: object
    fraction: float
    host_real_only: bool = False

    def __post_init__(self):
        maxwell_garnett(1.5, 1.5, self.fraction)  # validates the fraction

    def __call__(self, wavelengths) -> np.ndarray:
        """Effective m at the wavelengths [m] (complex array).

        Parameters
        ----------
        wavelengths : array_like
            Wavelengths [m].

        Returns
        -------
        ndarray, complex
            Effective m (dimensionless).
        """
        h = self.host(wavelengths)
        if self.host_real_only:
            h = h.real + 0j
        return maxwell_garnett(h, self.inclusion(wavelengths), self.fraction)


def read_index_table(path, extrapolate: str = "error") -> TabulatedIndex:
    """Read a ``lambda_m,n,k`` CSV table (``#`` comments and a header row allowed).

    Parameters
    ----------
    path : str or Path
        File, or a name in ``presets/data``.
    extrapolate : {"error", "clamp"}
        See :class:`TabulatedIndex`.

    Returns
    -------
    TabulatedIndex
        The table.

    Raises
    ------
    MieSkyError
        File not found, a malformed row, or no rows.
    """
    p = find_data_file(path)
    rows = []
    with open(p, newline="") as fh:
        for row in csv.reader(line for line in fh if not line.lstrip().startswith("#")):
            if not row:
                continue
            try:
                rows.append([float(v) for v in row[:3]])
            except ValueError:
                if rows:  # a non-numeric row after data: malformed
                    raise MieSkyError(f"{p}: bad row {row!r}; expected lambda_m,n,k")
                continue  # header
    if not rows or any(len(r) < 3 for r in rows):
        raise MieSkyError(f"{p}: no lambda_m,n,k rows found")
    a = np.asarray(rows)
    return TabulatedIndex(a[:, 0], a[:, 1], a[:, 2], extrapolate=extrapolate, name=p.name)
