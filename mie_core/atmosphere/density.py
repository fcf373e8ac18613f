"""Density profiles ρ(h): relative number density of a constituent against altitude.

A profile is a sum of weighted modes; each mode is a function of the altitude h [m] above
the planet's surface. The constituent's β_sca and β_abs are given where ρ = 1, so ρ only
shapes the vertical distribution (paper, Sec. 3: "ρ(h) is sampled at evenly spaced
altitudes").
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mie_core.errors import MieSkyError


@dataclass(frozen=True)
class DensityMode:
    """One term of a density profile; call it with altitudes h [m] for its ρ(h) (unitless).

    Attributes
    ----------
    kind : str
        ``exponential`` ρ = exp(−h/H); ``double_exponential`` ρ = exp(1 − exp(h/H)) (Mars
        dust, CosmoScout's "doubleExponential"); ``tent`` ρ = max(0, 1 − |h − peak|/half_width)
        (Bruneton's ozone layer: peak 25 km, half width 15 km; CosmoScout's ``width``); ``constant_exponential`` ρ = 1 below ``top`` and
        exp(−(h − top)/H) above (a fog layer); ``tabulated`` linear interpolation of
        ``values`` at ``altitudes`` [m], 0 outside.
    weight : float
        Multiplies the mode.
    scale_height, peak_altitude, half_width, top : float
        Lengths [m], as the kind needs.
    altitudes, values : tuple of float
        The ``tabulated`` kind's altitudes [m] and densities (unitless).
    """

    kind: str
    weight: float = 1.0
    scale_height: float = 0.0
    peak_altitude: float = 0.0
    half_width: float = 0.0
    top: float = 0.0
    altitudes: tuple = ()
    values: tuple = ()

    def __call__(self, h):
        h = np.asarray(h, dtype=float)
        if self.kind == "exponential":
            rho = np.exp(-h / self.scale_height)
        elif self.kind == "double_exponential":
            rho = np.exp(1.0 - np.exp(np.minimum(h / self.scale_height, 50.0)))
        elif self.kind == "tent":
            rho = np.maximum(0.0, 1.0 - np.abs(h - self.peak_altitude) / self.half_width)
        elif self.kind == "constant_exponential":
            rho = np.exp(-np.maximum(h - self.top, 0.0) / self.scale_height)
        elif self.kind == "tabulated":
            rho = np.interp(h, self.altitudes, self.values, left=0.0, right=0.0)
        else:  # validated by the spec loader; kept for direct callers
            raise MieSkyError(f"unknown density kind {self.kind!r}; allowed: {sorted(KINDS)}")
        return self.weight * rho


#: Parameters each kind of mode needs (the spec loader validates presets against these).
KINDS = {
    "exponential": ("scale_height",),
    "double_exponential": ("scale_height",),
    "tent": ("peak_altitude", "half_width"),
    "constant_exponential": ("top", "scale_height"),
    "tabulated": ("altitudes", "values"),
}


@dataclass(frozen=True)
class DensityProfile:
    """Sum of :class:`DensityMode` terms; call it with altitudes [m] for ρ(h) (unitless).

    The sum is floored at 0.

    Attributes
    ----------
    modes : tuple of DensityMode
        The terms.
    """

    modes: tuple[DensityMode, ...]

    def __call__(self, h):
        h = np.asarray(h, dtype=float)
        total = np.zeros_like(h)
        for mode in self.modes:
            total = total + mode(h)
        return np.maximum(total, 0.0)
