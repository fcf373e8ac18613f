"""The local frame and the one map from angles to a direction vector.

Every direction in Mie Sky (the sun, view rays, the world's axes in Blender) is a unit
vector in the observer's local frame: **x east, y north, z up** (Blender's world axes
with north along +Y). Angles are a zenith angle from +z and an azimuth from north (+y)
towards east (+x), i.e. clockwise seen from above. The ephemerides
(:func:`mie_core.ephemeris.sun_earth.sun_direction_enu`), the run-time evaluator and the
add-on's sun all go through :func:`direction_from_angles`.

Part of the foundation: imports numpy only, importable from every layer.
"""
from __future__ import annotations

import numpy as np

__all__ = ["direction_from_angles"]


def direction_from_angles(zenith_rad, azimuth_rad) -> np.ndarray:
    """Unit vector(s) in the local frame (x east, y north, z up) for a zenith angle and an
    azimuth.

    Parameters
    ----------
    zenith_rad : array_like
        Zenith angle [rad] from the local vertical (+z); above π/2 the vector points below
        the horizon.
    azimuth_rad : array_like
        Azimuth [rad] from north (+y) towards east (+x), clockwise seen from above.

    Returns
    -------
    ndarray
        Shape ``broadcast(zenith_rad, azimuth_rad).shape + (3,)``, ``(3,)`` for scalars:
        (sin θ sin φ, sin θ cos φ, cos θ) [unitless].

    Examples
    --------
    >>> direction_from_angles(np.pi / 2, np.pi / 2).round(12) + 0.0  # horizon, due east
    array([1., 0., 0.])
    >>> direction_from_angles([0.0, np.pi / 2], [0.0, 0.0]).round(12) + 0.0  # zenith, north
    array([[0., 0., 1.],
           [0., 1., 0.]])
    """
    zenith_rad, azimuth_rad = np.broadcast_arrays(np.asarray(zenith_rad, float),
                                                  np.asarray(azimuth_rad, float))
    sz = np.sin(zenith_rad)
    return np.stack([sz * np.sin(azimuth_rad), sz * np.cos(azimuth_rad), np.cos(zenith_rad)], -1)
