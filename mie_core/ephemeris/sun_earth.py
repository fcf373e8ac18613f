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
The periodic-term tables are in :mod:`mie_core.ephemeris.spa_tables`; UTC, TT, ΔT and the
parsing of dates and time zones in :mod:`mie_core.ephemeris.time_scales`.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from mie_core.checks import check_range
from mie_core.errors import MieSkyError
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
]

_DEG = np.pi / 180.0
_SUN_RADIUS_DEG = 0.26667  # apparent solar radius used by SPA for the refraction cut-off
_EARTH_RADIUS_M = 6378140.0  # SPA's equatorial radius for the parallax terms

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
    lat = check_range("latitude", latitude_deg, -90.0, 90.0, "deg")
    lon = check_range("longitude", longitude_deg, -180.0, 360.0, "deg")
    lon = np.where(lon > 180.0, lon - 360.0, lon)
    elev = check_range("elevation", elevation_m, -11000.0, 100000.0, "m")
    if pressure_pa is None:
        pressure_pa = standard_pressure_pa(elev)
    if temperature_k is None:
        temperature_k = standard_temperature_k(elev)
    p_mbar = check_range("pressure", pressure_pa, 0.0, 500000.0, "Pa") / 100.0
    t_c = check_range("temperature", temperature_k, 1.0, 6273.0, "K") - 273.15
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

    # 3.1 Julian day, ephemeris day, centuries, millennium
    jd = julian_day(t + np.asarray(delta_ut1_s, dtype=float))
    jde = jd + dt / 86400.0
    jc = (jd - 2451545.0) / 36525.0
    jce = (jde - 2451545.0) / 36525.0
    jme = jce / 10.0

    # 3.2 heliocentric longitude, latitude, radius vector
    L = _limit360(np.degrees(_series(L_TERMS, jme)))
    B = np.degrees(_series(B_TERMS, jme))
    R = _series(R_TERMS, jme)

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
    arg = np.radians(xs @ NUT_Y.T)  # (..., 63)
    jce_ = jce[..., None]
    dpsi = np.sum((NUT_ABCD[:, 0] + NUT_ABCD[:, 1] * jce_) * np.sin(arg), axis=-1) / 36e6
    deps = np.sum((NUT_ABCD[:, 2] + NUT_ABCD[:, 3] * jce_) * np.cos(arg), axis=-1) / 36e6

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
