"""Checks of input values shared by the layers (each raises :class:`~mie_core.errors.MieSkyError`
with the name, the value and what is allowed: the CLI prints it as one line)."""
from __future__ import annotations

import numpy as np

from mie_core.errors import MieSkyError

__all__ = ["check_range"]


def check_range(name: str, value, lo: float, hi: float, unit: str) -> np.ndarray:
    """``value`` as a float array, if every element lies in [lo, hi] (NaN does not).

    Parameters
    ----------
    name : str
        What the value is, named in the error.
    value : array_like
        The value(s), in ``unit``.
    lo, hi : float
        The allowed range, inclusive, in ``unit``.
    unit : str
        The unit, named in the error.

    Returns
    -------
    ndarray
        ``value`` as float.

    Raises
    ------
    MieSkyError
        An element outside [lo, hi] or NaN (the message names the first).

    Examples
    --------
    >>> float(check_range("latitude", 45.0, -90.0, 90.0, "deg"))
    45.0
    >>> check_range("latitude", [10, 95], -90.0, 90.0, "deg")
    Traceback (most recent call last):
    ...
    mie_core.errors.MieSkyError: latitude 95 deg is outside the allowed -90…90 deg
    """
    arr = np.asarray(value, dtype=float)
    bad = ~((arr >= lo) & (arr <= hi))
    if np.any(bad):
        first = arr[bad].ravel()[0] if arr.ndim else float(arr)
        raise MieSkyError(f"{name} {first:g} {unit} is outside the allowed {lo:g}…{hi:g} {unit}")
    return arr
