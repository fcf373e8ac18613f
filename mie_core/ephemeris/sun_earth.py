"""Sun position on Earth: the NREL Solar Position Algorithm (SPA).

Implements Reda, I. & Andreas, A. (2004, revised 2008), "Solar position algorithm for solar
radiation applications", Solar Energy 76, 577-589; NREL/TP-560-34302. Stated uncertainty
±0.0003° for the years −2000 to 6000 (given ΔT).

Conventions (astronomical, so angles are in **degrees** throughout the public API):

- latitude in degrees, north positive, −90…90; longitude in degrees, **east positive**
  (−180…360 accepted; values above 180 are wrapped);
- zenith angle θ from the local vertical; azimuth Φ **from north, clockwise** (east = 90°).
  SPA's intermediate "astronomers' azimuth" Γ runs from south; it is converted here;
- elevation above the WGS-84-ish ellipsoid in metres; pressure in pascals; temperature in
  kelvin (SI); ΔT = TT − UT in seconds;
- instants are UTC, held as float seconds since 1970-01-01T00:00:00 UTC ("Unix seconds",
  leap seconds not counted, the usual convention for UTC Julian days).

Everything is vectorised with numpy: every argument of :func:`spa` broadcasts.
The periodic-term tables below are numerical data from the report's Table A4.2 (VSOP87 Earth
terms, Bretagnon & Francou 1988) and Table A4.3 (nutation terms, Meeus 1998), as tabulated in
the report (transcription cross-checked against pvlib's, which follows the same tables).
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import re
from typing import Any

import numpy as np

from mie_core.errors import MieSkyError

__all__ = [
    "SolarPosition",
    "spa",
    "sun_position",
    "sun_direction_enu",
    "delta_t_seconds",
    "tt_minus_utc_seconds",
    "parse_tz",
    "parse_utc",
    "local_to_utc",
    "julian_day",
    "standard_pressure_pa",
    "standard_temperature_k",
]

# --- Table A4.2: Earth periodic terms (A, B [rad], C [rad / Julian millennium]) -----------
_L0 = np.array([
    (175347046, 0, 0),
    (3341656, 4.6692568, 6283.07585),
    (34894, 4.6261, 12566.1517),
    (3497, 2.7441, 5753.3849),
    (3418, 2.8289, 3.5231),
    (3136, 3.6277, 77713.7715),
    (2676, 4.4181, 7860.4194),
    (2343, 6.1352, 3930.2097),
    (1324, 0.7425, 11506.7698),
    (1273, 2.0371, 529.691),
    (1199, 1.1096, 1577.3435),
    (990, 5.233, 5884.927),
    (902, 2.045, 26.298),
    (857, 3.508, 398.149),
    (780, 1.179, 5223.694),
    (753, 2.533, 5507.553),
    (505, 4.583, 18849.228),
    (492, 4.205, 775.523),
    (357, 2.92, 0.067),
    (317, 5.849, 11790.629),
    (284, 1.899, 796.298),
    (271, 0.315, 10977.079),
    (243, 0.345, 5486.778),
    (206, 4.806, 2544.314),
    (205, 1.869, 5573.143),
    (202, 2.458, 6069.777),
    (156, 0.833, 213.299),
    (132, 3.411, 2942.463),
    (126, 1.083, 20.775),
    (115, 0.645, 0.98),
    (103, 0.636, 4694.003),
    (102, 0.976, 15720.839),
    (102, 4.267, 7.114),
    (99, 6.21, 2146.17),
    (98, 0.68, 155.42),
    (86, 5.98, 161000.69),
    (85, 1.3, 6275.96),
    (85, 3.67, 71430.7),
    (80, 1.81, 17260.15),
    (79, 3.04, 12036.46),
    (75, 1.76, 5088.63),
    (74, 3.5, 3154.69),
    (74, 4.68, 801.82),
    (70, 0.83, 9437.76),
    (62, 3.98, 8827.39),
    (61, 1.82, 7084.9),
    (57, 2.78, 6286.6),
    (56, 4.39, 14143.5),
    (56, 3.47, 6279.55),
    (52, 0.19, 12139.55),
    (52, 1.33, 1748.02),
    (51, 0.28, 5856.48),
    (49, 0.49, 1194.45),
    (41, 5.37, 8429.24),
    (41, 2.4, 19651.05),
    (39, 6.17, 10447.39),
    (37, 6.04, 10213.29),
    (37, 2.57, 1059.38),
    (36, 1.71, 2352.87),
    (36, 1.78, 6812.77),
    (33, 0.59, 17789.85),
    (30, 0.44, 83996.85),
    (30, 2.74, 1349.87),
    (25, 3.16, 4690.48),
], dtype=float)

_L1 = np.array([
    (628331966747, 0, 0),
    (206059, 2.678235, 6283.07585),
    (4303, 2.6351, 12566.1517),
    (425, 1.59, 3.523),
    (119, 5.796, 26.298),
    (109, 2.966, 1577.344),
    (93, 2.59, 18849.23),
    (72, 1.14, 529.69),
    (68, 1.87, 398.15),
    (67, 4.41, 5507.55),
    (59, 2.89, 5223.69),
    (56, 2.17, 155.42),
    (45, 0.4, 796.3),
    (36, 0.47, 775.52),
    (29, 2.65, 7.11),
    (21, 5.34, 0.98),
    (19, 1.85, 5486.78),
    (19, 4.97, 213.3),
    (17, 2.99, 6275.96),
    (16, 0.03, 2544.31),
    (16, 1.43, 2146.17),
    (15, 1.21, 10977.08),
    (12, 2.83, 1748.02),
    (12, 3.26, 5088.63),
    (12, 5.27, 1194.45),
    (12, 2.08, 4694),
    (11, 0.77, 553.57),
    (10, 1.3, 6286.6),
    (10, 4.24, 1349.87),
    (9, 2.7, 242.73),
    (9, 5.64, 951.72),
    (8, 5.3, 2352.87),
    (6, 2.65, 9437.76),
    (6, 4.67, 4690.48),
], dtype=float)

_L2 = np.array([
    (52919, 0, 0),
    (8720, 1.0721, 6283.0758),
    (309, 0.867, 12566.152),
    (27, 0.05, 3.52),
    (16, 5.19, 26.3),
    (16, 3.68, 155.42),
    (10, 0.76, 18849.23),
    (9, 2.06, 77713.77),
    (7, 0.83, 775.52),
    (5, 4.66, 1577.34),
    (4, 1.03, 7.11),
    (4, 3.44, 5573.14),
    (3, 5.14, 796.3),
    (3, 6.05, 5507.55),
    (3, 1.19, 242.73),
    (3, 6.12, 529.69),
    (3, 0.31, 398.15),
    (3, 2.28, 553.57),
    (2, 4.38, 5223.69),
    (2, 3.75, 0.98),
], dtype=float)

_L3 = np.array([
    (289, 5.844, 6283.076),
    (35, 0, 0),
    (17, 5.49, 12566.15),
    (3, 5.2, 155.42),
    (1, 4.72, 3.52),
    (1, 5.3, 18849.23),
    (1, 5.97, 242.73),
], dtype=float)

_L4 = np.array([
    (114, 3.142, 0),
    (8, 4.13, 6283.08),
    (1, 3.84, 12566.15),
], dtype=float)

_L5 = np.array([
    (1, 3.14, 0),
], dtype=float)

_B0 = np.array([
    (280, 3.199, 84334.662),
    (102, 5.422, 5507.553),
    (80, 3.88, 5223.69),
    (44, 3.7, 2352.87),
    (32, 4, 1577.34),
], dtype=float)

_B1 = np.array([
    (9, 3.9, 5507.55),
    (6, 1.73, 5223.69),
], dtype=float)

_R0 = np.array([
    (100013989, 0, 0),
    (1670700, 3.0984635, 6283.07585),
    (13956, 3.05525, 12566.1517),
    (3084, 5.1985, 77713.7715),
    (1628, 1.1739, 5753.3849),
    (1576, 2.8469, 7860.4194),
    (925, 5.453, 11506.77),
    (542, 4.564, 3930.21),
    (472, 3.661, 5884.927),
    (346, 0.964, 5507.553),
    (329, 5.9, 5223.694),
    (307, 0.299, 5573.143),
    (243, 4.273, 11790.629),
    (212, 5.847, 1577.344),
    (186, 5.022, 10977.079),
    (175, 3.012, 18849.228),
    (110, 5.055, 5486.778),
    (98, 0.89, 6069.78),
    (86, 5.69, 15720.84),
    (86, 1.27, 161000.69),
    (65, 0.27, 17260.15),
    (63, 0.92, 529.69),
    (57, 2.01, 83996.85),
    (56, 5.24, 71430.7),
    (49, 3.25, 2544.31),
    (47, 2.58, 775.52),
    (45, 5.54, 9437.76),
    (43, 6.01, 6275.96),
    (39, 5.36, 4694),
    (38, 2.39, 8827.39),
    (37, 0.83, 19651.05),
    (37, 4.9, 12139.55),
    (36, 1.67, 12036.46),
    (35, 1.84, 2942.46),
    (33, 0.24, 7084.9),
    (32, 0.18, 5088.63),
    (32, 1.78, 398.15),
    (28, 1.21, 6286.6),
    (28, 1.9, 6279.55),
    (26, 4.59, 10447.39),
], dtype=float)

_R1 = np.array([
    (103019, 1.10749, 6283.07585),
    (1721, 1.0644, 12566.1517),
    (702, 3.142, 0),
    (32, 1.02, 18849.23),
    (31, 2.84, 5507.55),
    (25, 1.32, 5223.69),
    (18, 1.42, 1577.34),
    (10, 5.91, 10977.08),
    (9, 1.42, 6275.96),
    (9, 0.27, 5486.78),
], dtype=float)

_R2 = np.array([
    (4359, 5.7846, 6283.0758),
    (124, 5.579, 12566.152),
    (12, 3.14, 0),
    (9, 3.63, 77713.77),
    (6, 1.87, 5573.14),
    (3, 5.47, 18849.23),
], dtype=float)

_R3 = np.array([
    (145, 4.273, 6283.076),
    (7, 3.92, 12566.15),
], dtype=float)

_R4 = np.array([
    (4, 2.56, 6283.08),
], dtype=float)

# --- Table A4.3: nutation, multipliers Y0..Y4 of X0..X4 and coefficients a, b, c, d ----------
_NUT_Y = np.array([
    (0, 0, 0, 0, 1),
    (-2, 0, 0, 2, 2),
    (0, 0, 0, 2, 2),
    (0, 0, 0, 0, 2),
    (0, 1, 0, 0, 0),
    (0, 0, 1, 0, 0),
    (-2, 1, 0, 2, 2),
    (0, 0, 0, 2, 1),
    (0, 0, 1, 2, 2),
    (-2, -1, 0, 2, 2),
    (-2, 0, 1, 0, 0),
    (-2, 0, 0, 2, 1),
    (0, 0, -1, 2, 2),
    (2, 0, 0, 0, 0),
    (0, 0, 1, 0, 1),
    (2, 0, -1, 2, 2),
    (0, 0, -1, 0, 1),
    (0, 0, 1, 2, 1),
    (-2, 0, 2, 0, 0),
    (0, 0, -2, 2, 1),
    (2, 0, 0, 2, 2),
    (0, 0, 2, 2, 2),
    (0, 0, 2, 0, 0),
    (-2, 0, 1, 2, 2),
    (0, 0, 0, 2, 0),
    (-2, 0, 0, 2, 0),
    (0, 0, -1, 2, 1),
    (0, 2, 0, 0, 0),
    (2, 0, -1, 0, 1),
    (-2, 2, 0, 2, 2),
    (0, 1, 0, 0, 1),
    (-2, 0, 1, 0, 1),
    (0, -1, 0, 0, 1),
    (0, 0, 2, -2, 0),
    (2, 0, -1, 2, 1),
    (2, 0, 1, 2, 2),
    (0, 1, 0, 2, 2),
    (-2, 1, 1, 0, 0),
    (0, -1, 0, 2, 2),
    (2, 0, 0, 2, 1),
    (2, 0, 1, 0, 0),
    (-2, 0, 2, 2, 2),
    (-2, 0, 1, 2, 1),
    (2, 0, -2, 0, 1),
    (2, 0, 0, 0, 1),
    (0, -1, 1, 0, 0),
    (-2, -1, 0, 2, 1),
    (-2, 0, 0, 0, 1),
    (0, 0, 2, 2, 1),
    (-2, 0, 2, 0, 1),
    (-2, 1, 0, 2, 1),
    (0, 0, 1, -2, 0),
    (-1, 0, 1, 0, 0),
    (-2, 1, 0, 0, 0),
    (1, 0, 0, 0, 0),
    (0, 0, 1, 2, 0),
    (0, 0, -2, 2, 2),
    (-1, -1, 1, 0, 0),
    (0, 1, 1, 0, 0),
    (0, -1, 1, 2, 2),
    (2, -1, -1, 2, 2),
    (0, 0, 3, 2, 2),
    (2, -1, 0, 2, 2),
], dtype=float)

_NUT_ABCD = np.array([
    (-171996, -174.2, 92025, 8.9),
    (-13187, -1.6, 5736, -3.1),
    (-2274, -0.2, 977, -0.5),
    (2062, 0.2, -895, 0.5),
    (1426, -3.4, 54, -0.1),
    (712, 0.1, -7, 0),
    (-517, 1.2, 224, -0.6),
    (-386, -0.4, 200, 0),
    (-301, 0, 129, -0.1),
    (217, -0.5, -95, 0.3),
    (-158, 0, 0, 0),
    (129, 0.1, -70, 0),
    (123, 0, -53, 0),
    (63, 0, 0, 0),
    (63, 0.1, -33, 0),
    (-59, 0, 26, 0),
    (-58, -0.1, 32, 0),
    (-51, 0, 27, 0),
    (48, 0, 0, 0),
    (46, 0, -24, 0),
    (-38, 0, 16, 0),
    (-31, 0, 13, 0),
    (29, 0, 0, 0),
    (29, 0, -12, 0),
    (26, 0, 0, 0),
    (-22, 0, 0, 0),
    (21, 0, -10, 0),
    (17, -0.1, 0, 0),
    (16, 0, -8, 0),
    (-16, 0.1, 7, 0),
    (-15, 0, 9, 0),
    (-13, 0, 7, 0),
    (-12, 0, 6, 0),
    (11, 0, 0, 0),
    (-10, 0, 5, 0),
    (-8, 0, 3, 0),
    (7, 0, -3, 0),
    (-7, 0, 0, 0),
    (-7, 0, 3, 0),
    (-7, 0, 3, 0),
    (6, 0, 0, 0),
    (6, 0, -3, 0),
    (6, 0, -3, 0),
    (-6, 0, 3, 0),
    (-6, 0, 3, 0),
    (5, 0, 0, 0),
    (-5, 0, 3, 0),
    (-5, 0, 3, 0),
    (-5, 0, 3, 0),
    (4, 0, 0, 0),
    (4, 0, 0, 0),
    (4, 0, 0, 0),
    (-4, 0, 0, 0),
    (-4, 0, 0, 0),
    (-4, 0, 0, 0),
    (3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
    (-3, 0, 0, 0),
], dtype=float)

_L_TERMS = (_L0, _L1, _L2, _L3, _L4, _L5)
_B_TERMS = (_B0, _B1)
_R_TERMS = (_R0, _R1, _R2, _R3, _R4)

_DEG = np.pi / 180.0
_SUN_RADIUS_DEG = 0.26667  # apparent solar radius used by SPA for the refraction cut-off
_EARTH_RADIUS_M = 6378140.0  # SPA's equatorial radius for the parallax terms

# --- time --------------------------------------------------------------------------------

# TAI − UTC [s] from each date on (IERS Bulletin C); TT − UTC = TAI − UTC + 32.184 s.
_LEAP_SECONDS = (
    ("1972-01-01", 10), ("1972-07-01", 11), ("1973-01-01", 12), ("1974-01-01", 13),
    ("1975-01-01", 14), ("1976-01-01", 15), ("1977-01-01", 16), ("1978-01-01", 17),
    ("1979-01-01", 18), ("1980-01-01", 19), ("1981-07-01", 20), ("1982-07-01", 21),
    ("1983-07-01", 22), ("1985-07-01", 23), ("1988-01-01", 24), ("1990-01-01", 25),
    ("1991-01-01", 26), ("1992-07-01", 27), ("1993-07-01", 28), ("1994-07-01", 29),
    ("1996-01-01", 30), ("1997-07-01", 31), ("1999-01-01", 32), ("2006-01-01", 33),
    ("2009-01-01", 34), ("2012-07-01", 35), ("2015-07-01", 36), ("2017-01-01", 37),
)
_LEAP_UNIX = np.array(
    [np.datetime64(d, "s").astype(np.int64) for d, _ in _LEAP_SECONDS], dtype=float
)
_LEAP_TAI = np.array([n for _, n in _LEAP_SECONDS], dtype=float)
_UNIX_1972 = _LEAP_UNIX[0]
#: Last date (decimal year) for which the leap-second table stands in for observed ΔT.
_DELTA_T_TABLE_END_YEAR = 2025.0
_DELTA_T_AT_TABLE_END = 69.2  # s, observed ΔT at 2025.0 (IERS), used to anchor extrapolation


def _decimal_year(unix_s: np.ndarray) -> np.ndarray:
    """Decimal year (Julian years of 365.25 d counted from J2000.0) of Unix seconds."""
    return 2000.0 + (np.asarray(unix_s, dtype=float) / 86400.0 + 2440587.5 - 2451545.0) / 365.25


def tt_minus_utc_seconds(unix_s) -> np.ndarray:
    """TT − UTC in seconds at the given UTC instants (Unix seconds).

    From 1972 on: 32.184 s + TAI − UTC from the leap-second table (constant after the last
    leap second, 2017-01-01: 69.184 s, as Mars24 does). Before 1972, where UTC had no whole
    leap seconds, ΔT from :func:`delta_t_seconds` is returned.
    """
    t = np.asarray(unix_s, dtype=float)
    idx = np.searchsorted(_LEAP_UNIX, t, side="right") - 1
    table = 32.184 + _LEAP_TAI[np.clip(idx, 0, None)]
    return np.where(t < _UNIX_1972, _delta_t_polynomial(_decimal_year(t)), table)


def _delta_t_polynomial(y: np.ndarray) -> np.ndarray:
    """ΔT [s] by the Espenak & Meeus (2006, NASA eclipse web site) polynomials, −2000…3000."""
    y = np.asarray(y, dtype=float)
    u = (y - 1820.0) / 100.0
    out = -20.0 + 32.0 * u**2  # long-term parabola (Morrison & Stephenson 2004)
    t = y - 1900.0
    out = np.where((y >= 1900) & (y < 1920),
                   -2.79 + 1.494119 * t - 0.0598939 * t**2 + 0.0061966 * t**3
                   - 0.000197 * t**4, out)
    t = y - 1920.0
    out = np.where((y >= 1920) & (y < 1941),
                   21.20 + 0.84493 * t - 0.076100 * t**2 + 0.0020936 * t**3, out)
    t = y - 1950.0
    out = np.where((y >= 1941) & (y < 1961),
                   29.07 + 0.407 * t - t**2 / 233.0 + t**3 / 2547.0, out)
    t = y - 1975.0
    out = np.where((y >= 1961) & (y < 1986),
                   45.45 + 1.067 * t - t**2 / 260.0 - t**3 / 718.0, out)
    t = y - 2000.0
    out = np.where((y >= 1986) & (y < 2005),
                   63.86 + 0.3345 * t - 0.060374 * t**2 + 0.0017275 * t**3
                   + 0.000651814 * t**4 + 0.00002373599 * t**5, out)
    out = np.where((y >= 2005) & (y < 2050), 62.92 + 0.32217 * t + 0.005589 * t**2, out)
    out = np.where((y >= 2050) & (y < 2150),
                   -20.0 + 32.0 * ((y - 1820.0) / 100.0) ** 2 - 0.5628 * (2150.0 - y), out)
    return out


def delta_t_seconds(unix_s) -> np.ndarray:
    """ΔT = TT − UT1 in seconds, at UTC instants given as Unix seconds.

    - before 1972: Espenak & Meeus polynomials (fits to the observed ΔT, 1900–1972 to ~1 s);
    - 1972 to 2025.0: 32.184 s + TAI − UTC from the leap-second table, which IERS keeps
      within 0.9 s of ΔT (|UT1 − UTC| < 0.9 s);
    - after 2025.0: extrapolated from the observed 69.2 s at 2025.0 with the curvature of the
      long-term parabola −20 + 32·((y − 1820)/100)² (Morrison & Stephenson 2004). Future ΔT is
      a prediction: by 2100 it is uncertain by tens of seconds (about 0.1° of hour angle).

    Pass an explicit ``delta_t_s`` to :func:`spa` where a measured value is known.
    """
    t = np.asarray(unix_s, dtype=float)
    y = _decimal_year(t)
    u = lambda yy: -20.0 + 32.0 * ((yy - 1820.0) / 100.0) ** 2  # noqa: E731
    future = _DELTA_T_AT_TABLE_END + u(y) - u(_DELTA_T_TABLE_END_YEAR)
    out = np.where(y < _DELTA_T_TABLE_END_YEAR, tt_minus_utc_seconds(t), future)
    return np.where(t < _UNIX_1972, _delta_t_polynomial(y), out)


def julian_day(unix_s) -> np.ndarray:
    """Julian day (UT) of UTC instants given as Unix seconds: 2440587.5 + s / 86400."""
    return 2440587.5 + np.asarray(unix_s, dtype=float) / 86400.0


_OFFSET_RE = re.compile(r"^(?:UTC|GMT)?\s*([+-])(\d{1,2})(?::?(\d{2}))?$", re.IGNORECASE)


def parse_tz(tz) -> _dt.tzinfo:
    """A :class:`datetime.tzinfo` from ``tz``.

    Accepted: ``None``/``"UTC"``/``"Z"`` (UTC); a fixed offset as hours (``-7``, ``5.5``) or as
    text (``"+05:30"``, ``"-07"``, ``"UTC+1"``); an IANA zone name (``"Europe/Berlin"``) through
    the standard library's :mod:`zoneinfo`, daylight saving time included. Anything else
    raises :class:`~mie_core.errors.MieSkyError`.
    """
    if tz is None or isinstance(tz, _dt.tzinfo):
        return tz or _dt.timezone.utc
    if isinstance(tz, (int, float, np.integer, np.floating)) and not isinstance(tz, bool):
        hours = float(tz)
        if not -18.0 <= hours <= 18.0:
            raise MieSkyError(f"time-zone offset {tz!r} h is outside −18…+18 hours")
        return _dt.timezone(_dt.timedelta(hours=hours))
    if not isinstance(tz, str) or not tz.strip():
        raise MieSkyError(f"time zone {tz!r} is not a string or an offset in hours")
    name = tz.strip()
    if name.upper() in ("UTC", "Z", "GMT", "UT"):
        return _dt.timezone.utc
    m = _OFFSET_RE.match(name)
    if m:
        sign = -1 if m.group(1) == "-" else 1
        hh, mm = int(m.group(2)), int(m.group(3) or 0)
        if hh > 18 or mm > 59:
            raise MieSkyError(f"time-zone offset {tz!r} is outside −18:00…+18:00")
        return _dt.timezone(sign * _dt.timedelta(hours=hh, minutes=mm))
    try:
        float(name)
    except ValueError:
        pass
    else:
        return parse_tz(float(name))
    import zoneinfo

    try:
        return zoneinfo.ZoneInfo(name)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError, OSError) as exc:
        raise MieSkyError(
            f"unknown time zone {tz!r}: use 'UTC', a fixed offset such as '+05:30' or -7 "
            "(hours), or an IANA zone name such as 'Europe/Berlin'"
        ) from exc


def _parse_datetime_text(text: str, what: str) -> _dt.datetime:
    s = text.strip()
    if s.endswith(("Z", "z")):
        s = s[:-1] + "+00:00"
    try:
        return _dt.datetime.fromisoformat(s)
    except ValueError:
        raise MieSkyError(
            f"{what} {text!r} is not an ISO 8601 date-time; expected e.g. "
            "'2003-10-17T19:30:30' (optionally with fractional seconds and 'Z' or '+HH:MM')"
        ) from None


def _datetime_to_unix(d: _dt.datetime) -> float:
    """Unix seconds of an aware datetime (exact to the microsecond)."""
    delta = d - _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
    return delta.days * 86400.0 + delta.seconds + delta.microseconds * 1e-6


def local_to_utc(local, tz=None, fold: int = 0) -> np.ndarray:
    """Unix seconds (UTC) of local clock times in time zone ``tz`` (see :func:`parse_tz`).

    ``local``: a naive :class:`datetime.datetime`, ISO text, or a sequence/array of either
    (numpy ``datetime64`` values are read as local clock readings). Aware datetimes or text
    with an explicit offset keep their own offset. For IANA zones daylight saving time is
    applied; a clock time that does not exist (skipped by a spring-forward transition)
    raises :class:`MieSkyError`; one that occurs twice (autumn) takes the first occurrence
    (daylight time) for ``fold=0`` and the second for ``fold=1``.
    """
    zone = parse_tz(tz)
    fixed = isinstance(zone, _dt.timezone)
    if isinstance(local, np.ndarray) and np.issubdtype(local.dtype, np.datetime64):
        secs = local.astype("datetime64[us]").astype(np.int64) * 1e-6
        if fixed:
            return secs - zone.utcoffset(None).total_seconds()
        local = [d.item() for d in local.astype("datetime64[us]").ravel()]
        return local_to_utc(local, zone, fold).reshape(secs.shape)
    scalar = isinstance(local, (str, _dt.datetime, np.datetime64))
    items = [local] if scalar else list(local)
    out = np.empty(len(items))
    for i, item in enumerate(items):
        if isinstance(item, np.datetime64):
            item = item.astype("datetime64[us]").item()
        if isinstance(item, str):
            item = _parse_datetime_text(item, "local time")
        if not isinstance(item, _dt.datetime):
            raise MieSkyError(f"local time {item!r} is not a date-time")
        if item.tzinfo is not None:
            out[i] = _datetime_to_unix(item)
            continue
        aware = item.replace(tzinfo=zone, fold=fold)
        if not fixed:
            back = aware.astimezone(_dt.timezone.utc).astimezone(zone)
            if back.replace(tzinfo=None) != item:
                raise MieSkyError(
                    f"local time {item.isoformat()} does not exist in time zone {zone.key!r} "
                    "(skipped by a daylight-saving transition); choose a time outside the gap"
                )
        out[i] = _datetime_to_unix(aware)
    return out[0] if scalar else out


def parse_utc(when) -> np.ndarray:
    """Unix seconds from UTC instants.

    ``when``: ISO text (``"2003-10-17T19:30:30"``, a trailing ``Z`` or offset allowed), a
    :class:`datetime.datetime` (naive = UTC), numpy ``datetime64`` (UTC), a number (already
    Unix seconds), or a sequence/array of these. Malformed text raises :class:`MieSkyError`.
    """
    if isinstance(when, np.ndarray):
        if np.issubdtype(when.dtype, np.datetime64):
            return when.astype("datetime64[us]").astype(np.int64) * 1e-6
        if np.issubdtype(when.dtype, np.number):
            return when.astype(float)
        return np.array([parse_utc(w) for w in when.ravel()]).reshape(when.shape)
    if isinstance(when, (int, float, np.integer, np.floating)) and not isinstance(when, bool):
        return float(when)
    if isinstance(when, np.datetime64):
        return when.astype("datetime64[us]").astype(np.int64) * 1e-6
    if isinstance(when, str):
        when = _parse_datetime_text(when, "UTC time")
    if isinstance(when, _dt.datetime):
        if when.tzinfo is None:
            when = when.replace(tzinfo=_dt.timezone.utc)
        return _datetime_to_unix(when)
    if isinstance(when, _dt.date):
        return _datetime_to_unix(_dt.datetime(when.year, when.month, when.day,
                                              tzinfo=_dt.timezone.utc))
    try:
        items = list(when)
    except TypeError:
        raise MieSkyError(f"UTC time {when!r} is not a date-time, text or Unix seconds") from None
    return np.array([parse_utc(w) for w in items], dtype=float)


# --- atmosphere defaults -----------------------------------------------------------------

def standard_pressure_pa(elevation_m) -> np.ndarray:
    """ICAO standard-atmosphere pressure [Pa] at ``elevation_m`` [m] (troposphere formula)."""
    h = np.asarray(elevation_m, dtype=float)
    return 101325.0 * np.power(np.clip(1.0 - 2.25577e-5 * h, 1e-6, None), 5.25588)


def standard_temperature_k(elevation_m) -> np.ndarray:
    """ICAO standard-atmosphere temperature [K] at ``elevation_m`` [m], floored at 216.65 K."""
    h = np.asarray(elevation_m, dtype=float)
    return np.maximum(288.15 - 0.0065 * h, 216.65)


# --- the algorithm -----------------------------------------------------------------------

def _series(terms_by_power, jme: np.ndarray) -> np.ndarray:
    """Σ_i JME^i Σ_k A cos(B + C·JME) / 1e8 (rad), vectorised over JME."""
    total = np.zeros_like(jme)
    x = jme[..., None]
    for power, tab in enumerate(terms_by_power):
        s = np.sum(tab[:, 0] * np.cos(tab[:, 1] + tab[:, 2] * x), axis=-1)
        total = total + s * jme**power
    return total / 1e8


def _limit360(deg: np.ndarray) -> np.ndarray:
    return np.mod(deg, 360.0)


@dataclasses.dataclass(frozen=True)
class SolarPosition:
    """Result of :func:`spa`. All angles in **degrees**, arrays broadcast from the inputs.

    Attributes:
        zenith_deg: apparent (refracted) topocentric zenith angle θ.
        azimuth_deg: topocentric azimuth Φ, from north, clockwise (east = 90°).
        elevation_deg: apparent (refracted) topocentric elevation e = 90° − θ.
        zenith_geometric_deg / elevation_geometric_deg: the same without refraction.
        refraction_deg: refraction correction Δe added to the elevation (0 below the cut-off).
        incidence_deg: incidence angle on a surface of the given slope and azimuth rotation.
        right_ascension_deg, declination_deg: topocentric α′, δ′.
        hour_angle_deg: topocentric local hour angle H′ (west positive, 0…360).
        geocentric_right_ascension_deg, geocentric_declination_deg: α, δ.
        earth_sun_distance_au: R, astronomical units.
        equation_of_time_min: E, minutes (apparent minus mean solar time).
        julian_day: JD (UT); delta_t_s: ΔT used [s].
        intermediates: the report's intermediate values (L, B, R, Δψ, Δε, ε, ν, …) by name.
    """

    zenith_deg: np.ndarray
    azimuth_deg: np.ndarray
    elevation_deg: np.ndarray
    zenith_geometric_deg: np.ndarray
    elevation_geometric_deg: np.ndarray
    refraction_deg: np.ndarray
    incidence_deg: np.ndarray
    right_ascension_deg: np.ndarray
    declination_deg: np.ndarray
    hour_angle_deg: np.ndarray
    geocentric_right_ascension_deg: np.ndarray
    geocentric_declination_deg: np.ndarray
    earth_sun_distance_au: np.ndarray
    equation_of_time_min: np.ndarray
    julian_day: np.ndarray
    delta_t_s: np.ndarray
    intermediates: dict = dataclasses.field(repr=False, default_factory=dict)

    def direction_enu(self) -> np.ndarray:
        """Unit vectors (east, north, up) towards the apparent sun, shape (..., 3)."""
        return sun_direction_enu(self.zenith_deg, self.azimuth_deg)


def _check_range(name: str, value, lo: float, hi: float, unit: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    bad = ~((arr >= lo) & (arr <= hi))
    if np.any(bad):
        first = arr[bad].ravel()[0] if arr.ndim else float(arr)
        raise MieSkyError(f"{name} {first:g} {unit} is outside the allowed {lo:g}…{hi:g} {unit}")
    return arr


def spa(
    unix_s,
    latitude_deg,
    longitude_deg,
    elevation_m=0.0,
    pressure_pa=None,
    temperature_k=None,
    delta_t_s=None,
    *,
    delta_ut1_s=0.0,
    slope_deg=0.0,
    azimuth_rotation_deg=0.0,
    atmos_refract_deg=0.5667,
) -> SolarPosition:
    """Topocentric sun position by NREL's SPA (Reda & Andreas 2008), vectorised.

    Args:
        unix_s: UTC instants as Unix seconds (see :func:`parse_utc`), any shape.
        latitude_deg: geodetic latitude [deg], north positive, −90…90.
        longitude_deg: longitude [deg], east positive, −180…360.
        elevation_m: observer elevation [m], −11000…100000.
        pressure_pa: local air pressure [Pa]; default the standard atmosphere at elevation_m.
        temperature_k: local air temperature [K]; default the standard atmosphere at
            elevation_m.
        delta_t_s: ΔT = TT − UT [s]; default :func:`delta_t_seconds`.
        delta_ut1_s: UT1 − UTC [s] (|·| < 1), default 0.
        slope_deg: surface slope [deg] from horizontal, for ``incidence_deg``.
        azimuth_rotation_deg: surface azimuth rotation γ [deg], measured **from south**,
            eastward negative, as in the report (for ``incidence_deg`` only).
        atmos_refract_deg: refraction at sunrise/sunset [deg] for the refraction cut-off.

    Returns:
        :class:`SolarPosition` (degrees; azimuth from north, clockwise).

    Raises:
        MieSkyError: latitude, longitude, elevation, pressure, temperature or the year out of
            range.
    """
    t = np.asarray(unix_s, dtype=float)
    lat = _check_range("latitude", latitude_deg, -90.0, 90.0, "deg")
    lon = _check_range("longitude", longitude_deg, -180.0, 360.0, "deg")
    lon = np.where(lon > 180.0, lon - 360.0, lon)
    elev = _check_range("elevation", elevation_m, -11000.0, 100000.0, "m")
    if pressure_pa is None:
        pressure_pa = standard_pressure_pa(elev)
    if temperature_k is None:
        temperature_k = standard_temperature_k(elev)
    p_mbar = _check_range("pressure", pressure_pa, 0.0, 500000.0, "Pa") / 100.0
    t_c = _check_range("temperature", temperature_k, 1.0, 6273.0, "K") - 273.15
    year = _decimal_year(t)
    _check_range("year", year, -2000.0, 6000.0, "")
    if delta_t_s is None:
        delta_t_s = delta_t_seconds(t)
    dt = _check_range("delta_t", delta_t_s, -8000.0, 8000.0, "s")

    # 3.1 Julian day, ephemeris day, centuries, millennium
    jd = julian_day(t + np.asarray(delta_ut1_s, dtype=float))
    jde = jd + dt / 86400.0
    jc = (jd - 2451545.0) / 36525.0
    jce = (jde - 2451545.0) / 36525.0
    jme = jce / 10.0

    # 3.2 heliocentric longitude, latitude, radius vector
    L = _limit360(np.degrees(_series(_L_TERMS, jme)))
    B = np.degrees(_series(_B_TERMS, jme))
    R = _series(_R_TERMS, jme)

    # 3.3 geocentric
    theta = _limit360(L + 180.0)
    beta = -B

    # 3.4 nutation
    x0 = 297.85036 + 445267.111480 * jce - 0.0019142 * jce**2 + jce**3 / 189474.0
    x1 = 357.52772 + 35999.050340 * jce - 0.0001603 * jce**2 - jce**3 / 300000.0
    x2 = 134.96298 + 477198.867398 * jce + 0.0086972 * jce**2 + jce**3 / 56250.0
    x3 = 93.27191 + 483202.017538 * jce - 0.0036825 * jce**2 + jce**3 / 327270.0
    x4 = 125.04452 - 1934.136261 * jce + 0.0020708 * jce**2 + jce**3 / 450000.0
    xs = np.stack(np.broadcast_arrays(x0, x1, x2, x3, x4), axis=-1)  # (..., 5)
    arg = np.radians(xs @ _NUT_Y.T)  # (..., 63)
    jce_ = jce[..., None]
    dpsi = np.sum((_NUT_ABCD[:, 0] + _NUT_ABCD[:, 1] * jce_) * np.sin(arg), axis=-1) / 36e6
    deps = np.sum((_NUT_ABCD[:, 2] + _NUT_ABCD[:, 3] * jce_) * np.cos(arg), axis=-1) / 36e6

    # 3.5 true obliquity of the ecliptic
    u = jme / 10.0
    eps0 = (84381.448 + u * (-4680.93 + u * (-1.55 + u * (1999.25 + u * (-51.38 + u * (
        -249.67 + u * (-39.05 + u * (7.12 + u * (27.87 + u * (5.79 + u * 2.45))))))))))
    eps = eps0 / 3600.0 + deps

    # 3.6-3.7 aberration, apparent sun longitude
    dtau = -20.4898 / (3600.0 * R)
    lam = theta + dpsi + dtau

    # 3.8 apparent sidereal time at Greenwich
    nu0 = _limit360(280.46061837 + 360.98564736629 * (jd - 2451545.0)
                    + 0.000387933 * jc**2 - jc**3 / 38710000.0)
    nu = nu0 + dpsi * np.cos(np.radians(eps))

    # 3.9-3.10 geocentric right ascension and declination
    lam_r, eps_r, beta_r = np.radians(lam), np.radians(eps), np.radians(beta)
    alpha = _limit360(np.degrees(np.arctan2(
        np.sin(lam_r) * np.cos(eps_r) - np.tan(beta_r) * np.sin(eps_r), np.cos(lam_r))))
    delta = np.degrees(np.arcsin(
        np.sin(beta_r) * np.cos(eps_r) + np.cos(beta_r) * np.sin(eps_r) * np.sin(lam_r)))

    # 3.11 observer local hour angle (west positive)
    H = _limit360(nu + lon - alpha)

    # 3.12 topocentric right ascension and declination (parallax)
    xi = np.radians(8.794 / (3600.0 * R))
    lat_r = np.radians(lat)
    uu = np.arctan(0.99664719 * np.tan(lat_r))
    x = np.cos(uu) + elev / _EARTH_RADIUS_M * np.cos(lat_r)
    y = 0.99664719 * np.sin(uu) + elev / _EARTH_RADIUS_M * np.sin(lat_r)
    H_r, delta_r = np.radians(H), np.radians(delta)
    denom = np.cos(delta_r) - x * np.sin(xi) * np.cos(H_r)
    dalpha_r = np.arctan2(-x * np.sin(xi) * np.sin(H_r), denom)
    delta_p_r = np.arctan2((np.sin(delta_r) - y * np.sin(xi)) * np.cos(dalpha_r), denom)
    alpha_p = alpha + np.degrees(dalpha_r)

    # 3.13 topocentric local hour angle
    Hp = H - np.degrees(dalpha_r)
    Hp_r = np.radians(Hp)

    # 3.14 topocentric zenith angle, with refraction
    e0 = np.degrees(np.arcsin(np.clip(
        np.sin(lat_r) * np.sin(delta_p_r) + np.cos(lat_r) * np.cos(delta_p_r) * np.cos(Hp_r),
        -1.0, 1.0)))
    de = (p_mbar / 1010.0) * (283.0 / (273.0 + t_c)) * 1.02 / (
        60.0 * np.tan(np.radians(e0 + 10.3 / (e0 + 5.11))))
    de = np.where(e0 >= -1.0 * (_SUN_RADIUS_DEG + np.asarray(atmos_refract_deg)), de, 0.0)
    e = e0 + de
    zen = 90.0 - e

    # 3.15 topocentric azimuth: Γ from south (astronomers'), Φ from north
    gamma = _limit360(np.degrees(np.arctan2(
        np.sin(Hp_r), np.cos(Hp_r) * np.sin(lat_r) - np.tan(delta_p_r) * np.cos(lat_r))))
    phi = _limit360(gamma + 180.0)

    # 3.16 incidence angle on a surface
    slope_r = np.radians(np.asarray(slope_deg, dtype=float))
    inc = np.degrees(np.arccos(np.clip(
        np.cos(np.radians(zen)) * np.cos(slope_r) + np.sin(slope_r) * np.sin(np.radians(zen))
        * np.cos(np.radians(gamma - np.asarray(azimuth_rotation_deg, dtype=float))),
        -1.0, 1.0)))

    # A.1 equation of time
    m = _limit360(280.4664567 + jme * (360007.6982779 + jme * (0.03032028 + jme * (
        1.0 / 49931.0 + jme * (-1.0 / 15300.0 + jme * (-1.0 / 2000000.0))))))
    eot = np.mod((m - 0.0057183 - alpha + dpsi * np.cos(eps_r)) * 4.0 + 720.0, 1440.0) - 720.0

    shape = np.broadcast(zen, phi).shape
    b = lambda a: np.broadcast_to(np.asarray(a, dtype=float), shape)  # noqa: E731
    inter = dict(jd=jd, jde=jde, jc=jc, jce=jce, jme=jme, L=L, B=B, R=R, theta=theta,
                 beta=beta, x0=x0, x1=x1, x2=x2, x3=x3, x4=x4, delta_psi=dpsi,
                 delta_epsilon=deps, epsilon0=eps0, epsilon=eps, delta_tau=dtau, lamda=lam,
                 nu0=nu0, nu=nu, alpha=alpha, delta=delta, H=H, xi=np.degrees(xi),
                 delta_alpha=np.degrees(dalpha_r), alpha_prime=alpha_p,
                 delta_prime=np.degrees(delta_p_r), H_prime=Hp, e0=e0, delta_e=de, e=e,
                 theta_zenith=zen, Gamma=gamma, Phi=phi, I=inc, M=m, E=eot)
    return SolarPosition(
        zenith_deg=b(zen), azimuth_deg=b(phi), elevation_deg=b(e),
        zenith_geometric_deg=b(90.0 - e0), elevation_geometric_deg=b(e0),
        refraction_deg=b(de), incidence_deg=b(inc),
        right_ascension_deg=b(_limit360(alpha_p)), declination_deg=b(np.degrees(delta_p_r)),
        hour_angle_deg=b(_limit360(Hp)), geocentric_right_ascension_deg=b(alpha),
        geocentric_declination_deg=b(delta), earth_sun_distance_au=b(R),
        equation_of_time_min=b(eot), julian_day=b(jd), delta_t_s=b(dt), intermediates=inter,
    )


def sun_position(
    when,
    latitude_deg,
    longitude_deg,
    elevation_m=0.0,
    *,
    tz=None,
    fold: int = 0,
    pressure_pa=None,
    temperature_k=None,
    delta_t_s=None,
    **kwargs: Any,
) -> SolarPosition:
    """Sun position on Earth from a date and time (see :func:`spa` for the angles, in degrees).

    ``when`` is UTC (ISO text, datetime, numpy datetime64 or Unix seconds, any sequence of
    them) when ``tz`` is None; with ``tz`` (``"UTC"``, a fixed offset such as ``-7`` hours or
    ``"+05:30"``, or an IANA zone such as ``"America/Denver"``) it is local clock time there,
    daylight saving time included (see :func:`local_to_utc` for gaps and repeated hours).
    Further keyword arguments go to :func:`spa`.
    """
    if tz is None:
        t = parse_utc(when)
    else:
        t = local_to_utc(when, tz, fold)
    return spa(t, latitude_deg, longitude_deg, elevation_m, pressure_pa, temperature_k,
               delta_t_s, **kwargs)


def sun_direction_enu(zenith_deg, azimuth_deg) -> np.ndarray:
    """Unit vector(s) towards the sun in local (east, north, up) coordinates.

    Args:
        zenith_deg: zenith angle [deg] from the local vertical.
        azimuth_deg: azimuth [deg] from north, clockwise (east = 90°).

    Returns:
        ndarray of shape ``broadcast(zenith, azimuth).shape + (3,)``; ``(3,)`` for scalars.
    """
    z = np.radians(np.asarray(zenith_deg, dtype=float))
    a = np.radians(np.asarray(azimuth_deg, dtype=float))
    z, a = np.broadcast_arrays(z, a)
    s = np.sin(z)
    return np.stack([s * np.sin(a), s * np.cos(a), np.cos(z)], axis=-1)
