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

Everything is vectorised with numpy: every argument of :func:`spa` broadcasts. :func:`spa`
checks its inputs and chains one function per section of the report (:func:`julian_times`,
:func:`heliocentric_position`, … :func:`equation_of_time`), each returning its named
intermediates, so that each step can be called and tested on its own (as pvlib's).
The periodic-term tables are in :mod:`mie_core.ephemeris.spa_tables`; UTC, TT, ΔT and the
parsing of dates and time zones in :mod:`mie_core.ephemeris.time_scales`.
"""
from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np

from mie_core.checks import check_range
from mie_core.errors import MieSkyError
from mie_core.frames import direction_from_angles
from mie_core.ephemeris.spa_tables import B_TERMS, L_TERMS, NUT_ABCD, NUT_Y, R_TERMS
from mie_core.ephemeris.time_scales import (decimal_year, delta_t_seconds, julian_day, local_to_utc,
                                            parse_utc)

__all__ = [
    "SolarPosition",
    "spa",
    "sun_position",
    "sun_direction_enu",
    "standard_pressure_pa",
    "standard_temperature_k",
    # the per-section steps of the report, and their named intermediates
    "julian_times",
    "heliocentric_position",
    "geocentric_position",
    "nutation",
    "true_obliquity",
    "aberration_correction",
    "apparent_sun_longitude",
    "apparent_sidereal_time",
    "geocentric_sun_coordinates",
    "local_hour_angle",
    "topocentric_sun_coordinates",
    "topocentric_elevation_angle",
    "refraction_correction",
    "topocentric_zenith_angle",
    "topocentric_azimuth_angle",
    "incidence_angle",
    "equation_of_time",
    "JulianTimes",
    "HeliocentricPosition",
    "GeocentricPosition",
    "Nutation",
    "Obliquity",
    "SiderealTime",
    "EquatorialPosition",
    "TopocentricPosition",
    "TopocentricZenith",
    "TopocentricAzimuth",
    "EquationOfTime",
]

_DEG = np.pi / 180.0
_SUN_RADIUS_DEG = 0.26667  # apparent solar radius used by SPA for the refraction cut-off
_EARTH_RADIUS_M = 6378140.0  # SPA's equatorial radius for the parallax terms

# --- atmosphere defaults -----------------------------------------------------------------

def standard_pressure_pa(elevation_m) -> np.ndarray:
    """ICAO standard-atmosphere pressure (troposphere formula).

    Parameters
    ----------
    elevation_m : array_like
        Elevation [m].

    Returns
    -------
    ndarray
        Pressure [Pa].
    """
    h = np.asarray(elevation_m, dtype=float)
    return 101325.0 * np.power(np.clip(1.0 - 2.25577e-5 * h, 1e-6, None), 5.25588)


def standard_temperature_k(elevation_m) -> np.ndarray:
    """ICAO standard-atmosphere temperature, floored at 216.65 K.

    Parameters
    ----------
    elevation_m : array_like
        Elevation [m].

    Returns
    -------
    ndarray
        Temperature [K].
    """
    h = np.asarray(elevation_m, dtype=float)
    return np.maximum(288.15 - 0.0065 * h, 216.65)


# --- the algorithm, one function per section of the report ---------------------------------
#
# Each step takes and returns arrays in the report's units (degrees, AU, days) and returns its
# named intermediates (a NamedTuple, field names as in :attr:`SolarPosition.intermediates`), as
# pvlib's ``solarposition``/``spa`` per-step functions do; :func:`spa` chains them. The one
# exception is δ′, which :func:`topocentric_sun_coordinates` also returns in radians
# (``delta_prime_rad``) and the two steps after it take, so that no degrees → radians round
# trip changes the last bit of the zenith or the azimuth.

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


class JulianTimes(NamedTuple):
    """Section 3.1: Julian day and its derived times."""

    jd: np.ndarray
    """Julian day JD (UT) [d]."""
    jde: np.ndarray
    """Julian ephemeris day JDE (TT) [d]."""
    jc: np.ndarray
    """Julian century JC since J2000.0 (UT)."""
    jce: np.ndarray
    """Julian ephemeris century JCE (TT)."""
    jme: np.ndarray
    """Julian ephemeris millennium JME (TT)."""


class HeliocentricPosition(NamedTuple):
    """Section 3.2: the Earth's heliocentric position."""

    L: np.ndarray
    """Heliocentric longitude L [deg], 0…360."""
    B: np.ndarray
    """Heliocentric latitude B [deg]."""
    R: np.ndarray
    """Earth radius vector R [AU]."""


class GeocentricPosition(NamedTuple):
    """Section 3.3: the sun's geocentric ecliptic position."""

    theta: np.ndarray
    """Geocentric longitude Θ [deg], 0…360."""
    beta: np.ndarray
    """Geocentric latitude β [deg]."""


class Nutation(NamedTuple):
    """Section 3.4: nutation in longitude and obliquity."""

    x0: np.ndarray
    """Mean elongation of the moon from the sun X0 [deg]."""
    x1: np.ndarray
    """Mean anomaly of the sun X1 [deg]."""
    x2: np.ndarray
    """Mean anomaly of the moon X2 [deg]."""
    x3: np.ndarray
    """Moon's argument of latitude X3 [deg]."""
    x4: np.ndarray
    """Longitude of the ascending node of the moon's orbit X4 [deg]."""
    delta_psi: np.ndarray
    """Nutation in longitude Δψ [deg]."""
    delta_epsilon: np.ndarray
    """Nutation in obliquity Δε [deg]."""


class Obliquity(NamedTuple):
    """Section 3.5: obliquity of the ecliptic."""

    epsilon0: np.ndarray
    """Mean obliquity ε0 [arcsec]."""
    epsilon: np.ndarray
    """True obliquity ε [deg]."""


class SiderealTime(NamedTuple):
    """Section 3.8: sidereal time at Greenwich."""

    nu0: np.ndarray
    """Mean sidereal time ν0 [deg], 0…360."""
    nu: np.ndarray
    """Apparent sidereal time ν [deg]."""


class EquatorialPosition(NamedTuple):
    """Sections 3.9-3.10: the sun's geocentric equatorial position."""

    alpha: np.ndarray
    """Geocentric right ascension α [deg], 0…360."""
    delta: np.ndarray
    """Geocentric declination δ [deg]."""


class TopocentricPosition(NamedTuple):
    """Sections 3.12-3.13: parallax and the sun's topocentric equatorial position."""

    xi: np.ndarray
    """Equatorial horizontal parallax of the sun ξ [deg]."""
    delta_alpha: np.ndarray
    """Parallax in the sun's right ascension Δα [deg]."""
    alpha_prime: np.ndarray
    """Topocentric right ascension α′ [deg] (not wrapped to 0…360)."""
    delta_prime: np.ndarray
    """Topocentric declination δ′ [deg]."""
    H_prime: np.ndarray
    """Topocentric local hour angle H′ [deg] (not wrapped to 0…360)."""
    delta_prime_rad: np.ndarray
    """δ′ [rad], as computed (what the later steps take)."""


class TopocentricZenith(NamedTuple):
    """Section 3.14: the refracted elevation and zenith angle."""

    e: np.ndarray
    """Topocentric elevation angle e = e0 + Δe [deg]."""
    theta_zenith: np.ndarray
    """Topocentric zenith angle θ = 90° − e [deg]."""


class TopocentricAzimuth(NamedTuple):
    """Section 3.15: the topocentric azimuth."""

    Gamma: np.ndarray
    """Astronomers' azimuth Γ [deg], from south, westward, 0…360."""
    Phi: np.ndarray
    """Azimuth Φ [deg], from north, clockwise (east = 90°), 0…360."""


class EquationOfTime(NamedTuple):
    """Appendix A.1: the equation of time."""

    M: np.ndarray
    """Sun's mean longitude M [deg], 0…360."""
    E: np.ndarray
    """Equation of time E [min], apparent minus mean solar time, −720…720."""


def julian_times(unix_s, delta_t_s, delta_ut1_s=0.0) -> JulianTimes:
    """Julian day, ephemeris day, century and millennium (Reda & Andreas, section 3.1).

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].
    delta_t_s : array_like
        ΔT = TT − UT [s].
    delta_ut1_s : array_like, optional
        UT1 − UTC [s], default 0.

    Returns
    -------
    JulianTimes
        JD and JDE [d], JC and JCE [Julian centuries], JME [Julian millennia].
    """
    t = np.asarray(unix_s, dtype=float)
    jd = julian_day(t + np.asarray(delta_ut1_s, dtype=float))
    jde = jd + np.asarray(delta_t_s, dtype=float) / 86400.0
    jc = (jd - 2451545.0) / 36525.0
    jce = (jde - 2451545.0) / 36525.0
    jme = jce / 10.0
    return JulianTimes(jd, jde, jc, jce, jme)


def heliocentric_position(jme) -> HeliocentricPosition:
    """The Earth's heliocentric longitude, latitude and radius vector (section 3.2).

    Parameters
    ----------
    jme : array_like
        Julian ephemeris millennium JME.

    Returns
    -------
    HeliocentricPosition
        L [deg] (0…360), B [deg], R [AU], from the VSOP87 periodic terms of
        :mod:`mie_core.ephemeris.spa_tables`.
    """
    jme = np.asarray(jme, dtype=float)
    L = _limit360(np.degrees(_series(L_TERMS, jme)))
    B = np.degrees(_series(B_TERMS, jme))
    R = _series(R_TERMS, jme)
    return HeliocentricPosition(L, B, R)


def geocentric_position(L, B) -> GeocentricPosition:
    """The sun's geocentric longitude and latitude (section 3.3).

    Parameters
    ----------
    L, B : array_like
        Heliocentric longitude and latitude [deg].

    Returns
    -------
    GeocentricPosition
        Θ = L + 180° [deg] (0…360) and β = −B [deg].
    """
    theta = _limit360(np.asarray(L, dtype=float) + 180.0)
    beta = -np.asarray(B, dtype=float)
    return GeocentricPosition(theta, beta)


def nutation(jce) -> Nutation:
    """Nutation in longitude and obliquity (section 3.4).

    Parameters
    ----------
    jce : array_like
        Julian ephemeris century JCE.

    Returns
    -------
    Nutation
        The five fundamental arguments X0…X4 [deg] and Δψ, Δε [deg], from the 63 periodic
        terms of :mod:`mie_core.ephemeris.spa_tables`.
    """
    jce = np.asarray(jce, dtype=float)
    x0 = 297.85036 + 445267.111480 * jce - 0.0019142 * jce**2 + jce**3 / 189474.0
    x1 = 357.52772 + 35999.050340 * jce - 0.0001603 * jce**2 - jce**3 / 300000.0
    x2 = 134.96298 + 477198.867398 * jce + 0.0086972 * jce**2 + jce**3 / 56250.0
    x3 = 93.27191 + 483202.017538 * jce - 0.0036825 * jce**2 + jce**3 / 327270.0
    x4 = 125.04452 - 1934.136261 * jce + 0.0020708 * jce**2 + jce**3 / 450000.0
    xs = np.stack(np.broadcast_arrays(x0, x1, x2, x3, x4), axis=-1)  # (..., 5)
    arg = np.radians(xs @ NUT_Y.T)  # (..., 63)
    jce_ = jce[..., None]
    dpsi = np.sum((NUT_ABCD[:, 0] + NUT_ABCD[:, 1] * jce_) * np.sin(arg), axis=-1) / 36e6
    deps = np.sum((NUT_ABCD[:, 2] + NUT_ABCD[:, 3] * jce_) * np.cos(arg), axis=-1) / 36e6
    return Nutation(x0, x1, x2, x3, x4, dpsi, deps)


def true_obliquity(jme, delta_epsilon) -> Obliquity:
    """Mean and true obliquity of the ecliptic (section 3.5).

    Parameters
    ----------
    jme : array_like
        Julian ephemeris millennium JME.
    delta_epsilon : array_like
        Nutation in obliquity Δε [deg].

    Returns
    -------
    Obliquity
        ε0 [arcsec] (Laskar's polynomial) and ε = ε0/3600 + Δε [deg].
    """
    u = np.asarray(jme, dtype=float) / 10.0
    eps0 = (84381.448 + u * (-4680.93 + u * (-1.55 + u * (1999.25 + u * (-51.38 + u * (
        -249.67 + u * (-39.05 + u * (7.12 + u * (27.87 + u * (5.79 + u * 2.45))))))))))
    eps = eps0 / 3600.0 + delta_epsilon
    return Obliquity(eps0, eps)


def aberration_correction(R) -> np.ndarray:
    """Aberration correction Δτ [deg] (section 3.6).

    Parameters
    ----------
    R : array_like
        Earth radius vector [AU].

    Returns
    -------
    ndarray
        Δτ = −20.4898″ / R, in degrees.
    """
    return -20.4898 / (3600.0 * np.asarray(R, dtype=float))


def apparent_sun_longitude(theta, delta_psi, delta_tau) -> np.ndarray:
    """Apparent sun longitude λ [deg] (section 3.7).

    Parameters
    ----------
    theta : array_like
        Geocentric longitude Θ [deg].
    delta_psi : array_like
        Nutation in longitude Δψ [deg].
    delta_tau : array_like
        Aberration correction Δτ [deg].

    Returns
    -------
    ndarray
        λ = Θ + Δψ + Δτ [deg].
    """
    return np.asarray(theta, dtype=float) + delta_psi + delta_tau


def apparent_sidereal_time(jd, jc, delta_psi, epsilon) -> SiderealTime:
    """Mean and apparent sidereal time at Greenwich (section 3.8).

    Parameters
    ----------
    jd : array_like
        Julian day JD (UT) [d].
    jc : array_like
        Julian century JC (UT).
    delta_psi : array_like
        Nutation in longitude Δψ [deg].
    epsilon : array_like
        True obliquity ε [deg].

    Returns
    -------
    SiderealTime
        ν0 [deg] (0…360) and ν = ν0 + Δψ cos ε [deg].
    """
    jd = np.asarray(jd, dtype=float)
    jc = np.asarray(jc, dtype=float)
    nu0 = _limit360(280.46061837 + 360.98564736629 * (jd - 2451545.0)
                    + 0.000387933 * jc**2 - jc**3 / 38710000.0)
    nu = nu0 + delta_psi * np.cos(np.radians(epsilon))
    return SiderealTime(nu0, nu)


def geocentric_sun_coordinates(lamda, epsilon, beta) -> EquatorialPosition:
    """Geocentric right ascension and declination of the sun (sections 3.9-3.10).

    Parameters
    ----------
    lamda : array_like
        Apparent sun longitude λ [deg].
    epsilon : array_like
        True obliquity ε [deg].
    beta : array_like
        Geocentric latitude β [deg].

    Returns
    -------
    EquatorialPosition
        α [deg] (0…360) and δ [deg].
    """
    lam_r, eps_r, beta_r = np.radians(lamda), np.radians(epsilon), np.radians(beta)
    alpha = _limit360(np.degrees(np.arctan2(
        np.sin(lam_r) * np.cos(eps_r) - np.tan(beta_r) * np.sin(eps_r), np.cos(lam_r))))
    delta = np.degrees(np.arcsin(
        np.sin(beta_r) * np.cos(eps_r) + np.cos(beta_r) * np.sin(eps_r) * np.sin(lam_r)))
    return EquatorialPosition(alpha, delta)


def local_hour_angle(nu, longitude_deg, alpha) -> np.ndarray:
    """Observer local hour angle H [deg], west positive, 0…360 (section 3.11).

    Parameters
    ----------
    nu : array_like
        Apparent sidereal time at Greenwich ν [deg].
    longitude_deg : array_like
        Observer longitude [deg], east positive.
    alpha : array_like
        Geocentric right ascension α [deg].

    Returns
    -------
    ndarray
        H = ν + longitude − α [deg], 0…360.
    """
    return _limit360(np.asarray(nu, dtype=float) + longitude_deg - alpha)


def topocentric_sun_coordinates(R, latitude_deg, elevation_m, H, alpha,
                                delta) -> TopocentricPosition:
    """Parallax and the topocentric right ascension, declination and hour angle
    (sections 3.12-3.13).

    Parameters
    ----------
    R : array_like
        Earth radius vector [AU].
    latitude_deg : array_like
        Geodetic latitude [deg], north positive.
    elevation_m : array_like
        Observer elevation [m].
    H : array_like
        Observer local hour angle [deg].
    alpha, delta : array_like
        Geocentric right ascension and declination [deg].

    Returns
    -------
    TopocentricPosition
        ξ, Δα, α′, δ′, H′ [deg] and δ′ [rad].
    """
    xi = np.radians(8.794 / (3600.0 * np.asarray(R, dtype=float)))
    lat_r = np.radians(latitude_deg)
    uu = np.arctan(0.99664719 * np.tan(lat_r))
    x = np.cos(uu) + elevation_m / _EARTH_RADIUS_M * np.cos(lat_r)
    y = 0.99664719 * np.sin(uu) + elevation_m / _EARTH_RADIUS_M * np.sin(lat_r)
    H_r, delta_r = np.radians(H), np.radians(delta)
    denom = np.cos(delta_r) - x * np.sin(xi) * np.cos(H_r)
    dalpha_r = np.arctan2(-x * np.sin(xi) * np.sin(H_r), denom)
    delta_p_r = np.arctan2((np.sin(delta_r) - y * np.sin(xi)) * np.cos(dalpha_r), denom)
    alpha_p = alpha + np.degrees(dalpha_r)
    Hp = H - np.degrees(dalpha_r)
    return TopocentricPosition(np.degrees(xi), np.degrees(dalpha_r), alpha_p,
                               np.degrees(delta_p_r), Hp, delta_p_r)


def topocentric_elevation_angle(latitude_deg, delta_prime_rad, H_prime) -> np.ndarray:
    """Topocentric elevation angle e0 [deg] without refraction (section 3.14).

    Parameters
    ----------
    latitude_deg : array_like
        Geodetic latitude [deg].
    delta_prime_rad : array_like
        Topocentric declination δ′ [**rad**] (``TopocentricPosition.delta_prime_rad``).
    H_prime : array_like
        Topocentric local hour angle H′ [deg].

    Returns
    -------
    ndarray
        e0 [deg], −90…90.
    """
    lat_r = np.radians(latitude_deg)
    Hp_r = np.radians(H_prime)
    return np.degrees(np.arcsin(np.clip(
        np.sin(lat_r) * np.sin(delta_prime_rad)
        + np.cos(lat_r) * np.cos(delta_prime_rad) * np.cos(Hp_r), -1.0, 1.0)))


def refraction_correction(e0, pressure_pa, temperature_k,
                          atmos_refract_deg=0.5667) -> np.ndarray:
    """Atmospheric refraction correction Δe [deg] (section 3.14).

    Parameters
    ----------
    e0 : array_like
        Topocentric elevation angle without refraction [deg].
    pressure_pa : array_like
        Local air pressure [Pa].
    temperature_k : array_like
        Local air temperature [K].
    atmos_refract_deg : array_like, optional
        Refraction at sunrise/sunset [deg]; below e0 = −(0.26667° + this) Δe is 0.

    Returns
    -------
    ndarray
        Δe [deg], added to e0.
    """
    p_mbar = np.asarray(pressure_pa, dtype=float) / 100.0
    t_c = np.asarray(temperature_k, dtype=float) - 273.15
    de = (p_mbar / 1010.0) * (283.0 / (273.0 + t_c)) * 1.02 / (
        60.0 * np.tan(np.radians(e0 + 10.3 / (e0 + 5.11))))
    return np.where(e0 >= -1.0 * (_SUN_RADIUS_DEG + np.asarray(atmos_refract_deg)), de, 0.0)


def topocentric_zenith_angle(e0, delta_e) -> TopocentricZenith:
    """Refracted topocentric elevation and zenith angle (section 3.14).

    Parameters
    ----------
    e0 : array_like
        Elevation angle without refraction [deg].
    delta_e : array_like
        Refraction correction [deg].

    Returns
    -------
    TopocentricZenith
        e = e0 + Δe [deg] and θ = 90° − e [deg].
    """
    e = e0 + delta_e
    return TopocentricZenith(e, 90.0 - e)


def topocentric_azimuth_angle(latitude_deg, delta_prime_rad, H_prime) -> TopocentricAzimuth:
    """Topocentric azimuth, astronomers' (from south) and from north (section 3.15).

    Parameters
    ----------
    latitude_deg : array_like
        Geodetic latitude [deg].
    delta_prime_rad : array_like
        Topocentric declination δ′ [**rad**] (``TopocentricPosition.delta_prime_rad``).
    H_prime : array_like
        Topocentric local hour angle H′ [deg].

    Returns
    -------
    TopocentricAzimuth
        Γ [deg] from south, westward, and Φ = Γ + 180° [deg] from north, clockwise; both
        0…360.
    """
    lat_r = np.radians(latitude_deg)
    Hp_r = np.radians(H_prime)
    gamma = _limit360(np.degrees(np.arctan2(
        np.sin(Hp_r), np.cos(Hp_r) * np.sin(lat_r) - np.tan(delta_prime_rad) * np.cos(lat_r))))
    return TopocentricAzimuth(gamma, _limit360(gamma + 180.0))


def incidence_angle(theta_zenith, Gamma, slope_deg=0.0,
                    azimuth_rotation_deg=0.0) -> np.ndarray:
    """Incidence angle I [deg] of the sun on a tilted surface (section 3.16).

    Parameters
    ----------
    theta_zenith : array_like
        Topocentric zenith angle [deg].
    Gamma : array_like
        Astronomers' azimuth Γ [deg], from south.
    slope_deg : array_like, optional
        Surface slope from horizontal ω [deg].
    azimuth_rotation_deg : array_like, optional
        Surface azimuth rotation γ [deg], from south, eastward negative.

    Returns
    -------
    ndarray
        I [deg], 0…180.
    """
    slope_r = np.radians(np.asarray(slope_deg, dtype=float))
    return np.degrees(np.arccos(np.clip(
        np.cos(np.radians(theta_zenith)) * np.cos(slope_r)
        + np.sin(slope_r) * np.sin(np.radians(theta_zenith))
        * np.cos(np.radians(Gamma - np.asarray(azimuth_rotation_deg, dtype=float))),
        -1.0, 1.0)))


def equation_of_time(jme, alpha, delta_psi, epsilon) -> EquationOfTime:
    """The sun's mean longitude and the equation of time (appendix A.1).

    Parameters
    ----------
    jme : array_like
        Julian ephemeris millennium JME.
    alpha : array_like
        Geocentric right ascension α [deg].
    delta_psi : array_like
        Nutation in longitude Δψ [deg].
    epsilon : array_like
        True obliquity ε [deg].

    Returns
    -------
    EquationOfTime
        M [deg] (0…360) and E [min] (−720…720).
    """
    jme = np.asarray(jme, dtype=float)
    m = _limit360(280.4664567 + jme * (360007.6982779 + jme * (0.03032028 + jme * (
        1.0 / 49931.0 + jme * (-1.0 / 15300.0 + jme * (-1.0 / 2000000.0))))))
    eot = np.mod((m - 0.0057183 - alpha + delta_psi * np.cos(np.radians(epsilon))) * 4.0
                 + 720.0, 1440.0) - 720.0
    return EquationOfTime(m, eot)


@dataclasses.dataclass(frozen=True)
class SolarPosition:
    """Result of :func:`spa`. All angles in **degrees**, arrays broadcast from the inputs.

    Attributes
    ----------
    zenith_deg : ndarray
        Apparent (refracted) topocentric zenith angle θ [deg].
    azimuth_deg : ndarray
        Topocentric azimuth Φ [deg], from north, clockwise (east = 90°).
    elevation_deg : ndarray
        Apparent (refracted) topocentric elevation e = 90° − θ [deg].
    zenith_geometric_deg, elevation_geometric_deg : ndarray
        The same without refraction [deg].
    refraction_deg : ndarray
        Refraction correction Δe [deg] added to the elevation (0 below the cut-off).
    incidence_deg : ndarray
        Incidence angle [deg] on a surface of the given slope and azimuth rotation.
    right_ascension_deg, declination_deg : ndarray
        Topocentric α′, δ′ [deg].
    hour_angle_deg : ndarray
        Topocentric local hour angle H′ [deg] (west positive, 0…360).
    geocentric_right_ascension_deg, geocentric_declination_deg : ndarray
        Geocentric α, δ [deg].
    earth_sun_distance_au : ndarray
        R [AU].
    equation_of_time_min : ndarray
        E [min] (apparent minus mean solar time).
    julian_day : ndarray
        JD (UT) [d].
    delta_t_s : ndarray
        ΔT used [s].
    intermediates : dict
        The report's intermediate values (L, B, R, Δψ, Δε, ε, ν, …) by name: the fields of
        the per-section steps' results (:class:`JulianTimes` … :class:`EquationOfTime`),
        plus ``delta_tau``, ``lamda``, ``H``, ``e0``, ``delta_e`` and ``I``.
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

    Checks the inputs and chains the per-section steps (:func:`julian_times` …
    :func:`equation_of_time`).

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s] (see :func:`parse_utc`), any shape.
    latitude_deg : array_like
        Geodetic latitude [deg], north positive, −90…90.
    longitude_deg : array_like
        Longitude [deg], east positive, −180…360.
    elevation_m : array_like, optional
        Observer elevation [m], −11000…100000.
    pressure_pa : array_like, optional
        Local air pressure [Pa]; default the standard atmosphere at ``elevation_m``.
    temperature_k : array_like, optional
        Local air temperature [K]; default the standard atmosphere at ``elevation_m``.
    delta_t_s : array_like, optional
        ΔT = TT − UT [s]; default :func:`delta_t_seconds`.
    delta_ut1_s : array_like, optional
        UT1 − UTC [s] (|·| < 1), default 0.
    slope_deg : array_like, optional
        Surface slope [deg] from horizontal, for ``incidence_deg``.
    azimuth_rotation_deg : array_like, optional
        Surface azimuth rotation γ [deg], measured **from south**, eastward negative, as in
        the report (for ``incidence_deg`` only).
    atmos_refract_deg : array_like, optional
        Refraction at sunrise/sunset [deg] for the refraction cut-off.

    Returns
    -------
    SolarPosition
        Angles in degrees; azimuth from north, clockwise.

    Raises
    ------
    MieSkyError
        Latitude, longitude, elevation, pressure, temperature, ΔT or the year out of range.
    """
    t = np.asarray(unix_s, dtype=float)
    lat = check_range("latitude", latitude_deg, -90.0, 90.0, "deg")
    lon = check_range("longitude", longitude_deg, -180.0, 360.0, "deg")
    lon = np.where(lon > 180.0, lon - 360.0, lon)
    elev = check_range("elevation", elevation_m, -11000.0, 100000.0, "m")
    if pressure_pa is None:
        pressure_pa = standard_pressure_pa(elev)
    if temperature_k is None:
        temperature_k = standard_temperature_k(elev)
    p_pa = check_range("pressure", pressure_pa, 0.0, 500000.0, "Pa")
    t_k = check_range("temperature", temperature_k, 1.0, 6273.0, "K")
    year = decimal_year(t)
    check_range("year", year, -2000.0, 6000.0, "")
    if delta_t_s is None:
        delta_t_s = delta_t_seconds(t)
        bad = ~(np.abs(np.asarray(delta_t_s, float)) <= 8000.0)
        if np.any(bad):  # the date, not a ΔT the user gave: say so
            year = float(np.asarray(decimal_year(t), float)[bad].ravel()[0]) \
                if np.ndim(t) else float(decimal_year(t))
            raise MieSkyError(f"year {year:.0f} is outside the dates NREL SPA computes with "
                              f"its ΔT model (ΔT {float(np.asarray(delta_t_s)[bad].ravel()[0]):.0f} s, "
                              "allowed ±8000 s: about the years 245 to 3400); pass delta_t_s "
                              "(--delta-t) for an earlier or later date")
    dt = check_range("delta_t", delta_t_s, -8000.0, 8000.0, "s")

    jt = julian_times(t, dt, delta_ut1_s)                                     # 3.1
    helio = heliocentric_position(jt.jme)                                     # 3.2
    geo = geocentric_position(helio.L, helio.B)                               # 3.3
    nut = nutation(jt.jce)                                                    # 3.4
    obl = true_obliquity(jt.jme, nut.delta_epsilon)                           # 3.5
    dtau = aberration_correction(helio.R)                                     # 3.6
    lam = apparent_sun_longitude(geo.theta, nut.delta_psi, dtau)              # 3.7
    sid = apparent_sidereal_time(jt.jd, jt.jc, nut.delta_psi, obl.epsilon)    # 3.8
    eq = geocentric_sun_coordinates(lam, obl.epsilon, geo.beta)               # 3.9-3.10
    H = local_hour_angle(sid.nu, lon, eq.alpha)                               # 3.11
    topo = topocentric_sun_coordinates(helio.R, lat, elev, H, eq.alpha, eq.delta)  # 3.12-13
    e0 = topocentric_elevation_angle(lat, topo.delta_prime_rad, topo.H_prime)  # 3.14
    de = refraction_correction(e0, p_pa, t_k, atmos_refract_deg)
    zen = topocentric_zenith_angle(e0, de)
    az = topocentric_azimuth_angle(lat, topo.delta_prime_rad, topo.H_prime)   # 3.15
    inc = incidence_angle(zen.theta_zenith, az.Gamma, slope_deg, azimuth_rotation_deg)  # 3.16
    eot = equation_of_time(jt.jme, eq.alpha, nut.delta_psi, obl.epsilon)      # A.1

    inter = dict(**jt._asdict(), **helio._asdict(), **geo._asdict(), **nut._asdict(),
                 **obl._asdict(), delta_tau=dtau, lamda=lam, **sid._asdict(), **eq._asdict(),
                 H=H, **topo._asdict(), e0=e0, delta_e=de, e=zen.e,
                 theta_zenith=zen.theta_zenith, **az._asdict(), I=inc, **eot._asdict())
    del inter["delta_prime_rad"]
    shape = np.broadcast(zen.theta_zenith, az.Phi).shape
    b = lambda a: np.broadcast_to(np.asarray(a, dtype=float), shape)  # noqa: E731
    return SolarPosition(
        zenith_deg=b(zen.theta_zenith), azimuth_deg=b(az.Phi), elevation_deg=b(zen.e),
        zenith_geometric_deg=b(90.0 - e0), elevation_geometric_deg=b(e0),
        refraction_deg=b(de), incidence_deg=b(inc),
        right_ascension_deg=b(_limit360(topo.alpha_prime)),
        declination_deg=b(topo.delta_prime), hour_angle_deg=b(_limit360(topo.H_prime)),
        geocentric_right_ascension_deg=b(eq.alpha), geocentric_declination_deg=b(eq.delta),
        earth_sun_distance_au=b(helio.R), equation_of_time_min=b(eot.E),
        julian_day=b(jt.jd), delta_t_s=b(dt), intermediates=inter,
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

    Parameters
    ----------
    when : str, datetime, datetime64, float or sequence of them
        UTC (ISO text, datetime, numpy datetime64 or Unix seconds [s]) when ``tz`` is None;
        with ``tz`` local clock time there, daylight saving time included (see
        :func:`local_to_utc` for gaps and repeated hours).
    latitude_deg, longitude_deg : array_like
        Geodetic latitude and east longitude [deg].
    elevation_m : array_like, optional
        Observer elevation [m].
    tz : optional
        ``"UTC"``, a fixed offset such as ``-7`` hours or ``"+05:30"``, or an IANA zone such as
        ``"America/Denver"``.
    fold : int, optional
        0 or 1: which of a repeated hour's two occurrences.
    pressure_pa : array_like, optional
        Air pressure [Pa].
    temperature_k : array_like, optional
        Air temperature [K].
    delta_t_s : array_like, optional
        ΔT [s].
    **kwargs
        Further keyword arguments of :func:`spa`.

    Returns
    -------
    SolarPosition
        Angles in degrees; azimuth from north, clockwise.
    """
    if tz is None:
        t = parse_utc(when)
    else:
        t = local_to_utc(when, tz, fold)
    return spa(t, latitude_deg, longitude_deg, elevation_m, pressure_pa, temperature_k,
               delta_t_s, **kwargs)


def sun_direction_enu(zenith_deg, azimuth_deg) -> np.ndarray:
    """Unit vector(s) towards the sun in local (east, north, up) coordinates, from angles in
    degrees (:func:`mie_core.frames.direction_from_angles`, which takes radians).

    Parameters
    ----------
    zenith_deg : array_like
        Zenith angle [deg] from the local vertical.
    azimuth_deg : array_like
        Azimuth [deg] from north, clockwise (east = 90°).

    Returns
    -------
    ndarray
        Shape ``broadcast(zenith, azimuth).shape + (3,)``; ``(3,)`` for scalars [unitless].
    """
    return direction_from_angles(np.radians(np.asarray(zenith_deg, dtype=float)),
                                 np.radians(np.asarray(azimuth_deg, dtype=float)))
