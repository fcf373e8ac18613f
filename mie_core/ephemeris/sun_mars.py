"""Sun position and time on Mars: the NASA GISS Mars24 algorithm.

Follows Allison & McEwen (2000), "A post-Pathfinder evaluation of areocentric solar
coordinates with improved timing recipes for Mars seasonal/diurnal climate studies",
Planet. Space Sci. 48, 215-235, with the revisions documented on the Mars24 "Algorithm and
Worked Examples" page (NASA GISS, https://www.giss.nasa.gov/tools/mars24/help/algorithm.html);
step numbers below (A-4, B-1, …) are that page's.

Conventions (astronomical, so angles are in **degrees** in the public API):

- site latitude is **planetocentric** (as in landing-site lists), north positive, −90…90;
  longitude is **east positive** (−180…360). Mars24 itself works in west longitude and wants
  planetographic latitude in its zenith formula; both conversions happen inside
  (IAU 2000 ellipsoid, a = 3396.19 km, b = 3376.20 km: the latitudes differ by up to 0.34°);
- zenith from the local (ellipsoid-normal) vertical, azimuth **from north, clockwise**;
  elevation = 90° − zenith (no refraction: Mars' thin atmosphere bends light by < 0.01°);
- ``subsolar_lon_deg`` is **east** longitude (Mars24's west-positive value is
  ``subsolar_lon_west_deg``); times of day in hours 0…24 of a Mars solar day (sol);
- instants are UTC as Unix seconds (see :func:`mie_core.ephemeris.time_scales.parse_utc`); TT − UTC from
  the leap-second table (before 1972: ΔT), as Mars24 does (A-4).

Everything is vectorised with numpy.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from mie_core.checks import check_range
from mie_core.ephemeris import sites as _sites
from mie_core.ephemeris.sun_earth import sun_direction_enu
from mie_core.ephemeris.time_scales import parse_utc, tt_minus_utc_seconds
from mie_core.errors import MieSkyError

__all__ = [
    "MarsTime",
    "MarsSunPosition",
    "mars_time",
    "mars_time_from_j2000",
    "mars_sun_position",
    "planetographic_latitude",
    "j2000_tt_days",
    "utc_from_msd",
    "utc_from_mission_sol",
    "MARS_EQUATORIAL_RADIUS_M",
    "MARS_POLAR_RADIUS_M",
    "SOL_IN_DAYS",
]

MARS_EQUATORIAL_RADIUS_M = 3396190.0  # IAU 2000 (Seidelmann et al. 2002)
MARS_POLAR_RADIUS_M = 3376200.0
SOL_IN_DAYS = 1.0274912517  # mean solar day of Mars in Earth days (C-2)
_MSD_OFFSET = 44796.0 - 0.0009626  # C-2
_MARS_YEAR_DAYS = 686.9726  # mean tropical year of Mars in days (A1997)
_MY1_START_J2000 = -16336.044  # ΔtJ2000 of Ls = 0 opening Mars Year 1 (1955-04-11, Clancy 2000)

# B-3: perturbations by Jupiter, Earth and Venus: amplitude [deg], period [Julian years],
# phase [deg].
_PBS = np.array([
    (0.0071, 2.2353, 49.409),
    (0.0057, 2.7543, 168.173),
    (0.0039, 1.1177, 191.837),
    (0.0037, 15.7866, 21.736),
    (0.0021, 2.1354, 15.704),
    (0.0020, 2.4694, 95.528),
    (0.0018, 32.8493, 49.095),
])


def j2000_tt_days(unix_s) -> np.ndarray:
    """ΔtJ2000: days of TT since 2000-01-01 12:00 TT (Allison & McEwen, A-2 to A-5).

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].

    Returns
    -------
    ndarray
        ΔtJ2000 [d] (TT).
    """
    t = np.asarray(unix_s, dtype=float)
    jd_ut = 2440587.5 + t / 86400.0
    return jd_ut - 2451545.0 + tt_minus_utc_seconds(t) / 86400.0


@dataclasses.dataclass(frozen=True)
class MarsTime:
    """Planet-wide Mars time and solar geometry (Mars24 steps B to D). Degrees and hours.

    Attributes
    ----------
    j2000_days : ndarray
        ΔtJ2000 [d of TT].
    tt_minus_utc_s : ndarray
        TT − UTC used [s].
    mean_anomaly_deg, alpha_fms_deg, pbs_deg, equation_of_centre_deg : ndarray
        Mean anomaly M, fictitious mean sun α_FMS, perturbations PBS, equation of centre ν − M
        [deg] (B-1 to B-4).
    ls_deg : ndarray
        Areocentric solar longitude L_s [deg], 0…360 (B-5).
    eot_deg : ndarray
        Equation of time [deg]; ×24/360 for hours (C-1).
    msd : ndarray
        Mars sol date [sol].
    mtc_hours : ndarray
        Coordinated Mars time (mean solar time at the prime meridian) [h], 0…24 (C-2).
    subsolar_lon_deg, subsolar_lon_west_deg : ndarray
        Subsolar east longitude [deg], 0…360, and Mars24's west-positive value (C-4).
    declination_deg : ndarray
        Planetographic solar declination δs [deg] (D-1).
    sun_distance_au : ndarray
        Heliocentric distance of Mars r [AU] (D-2).
    heliocentric_longitude_deg, heliocentric_latitude_deg : ndarray
        Of Mars [deg] (D-3, D-4).
    mars_year : ndarray
        Mars Year (Clancy et al. 2000 numbering, MY 1 began 1955-04-11).
    """

    j2000_days: np.ndarray
    tt_minus_utc_s: np.ndarray
    mean_anomaly_deg: np.ndarray
    alpha_fms_deg: np.ndarray
    pbs_deg: np.ndarray
    equation_of_centre_deg: np.ndarray
    ls_deg: np.ndarray
    eot_deg: np.ndarray
    msd: np.ndarray
    mtc_hours: np.ndarray
    subsolar_lon_deg: np.ndarray
    subsolar_lon_west_deg: np.ndarray
    declination_deg: np.ndarray
    sun_distance_au: np.ndarray
    heliocentric_longitude_deg: np.ndarray
    heliocentric_latitude_deg: np.ndarray
    mars_year: np.ndarray


def mars_time_from_j2000(j2000_days, tt_minus_utc_s=np.nan) -> MarsTime:
    """:class:`MarsTime` from ΔtJ2000, vectorised.

    Parameters
    ----------
    j2000_days : array_like
        ΔtJ2000 [d]: days of TT since J2000.0.
    tt_minus_utc_s : array_like, optional
        TT − UTC [s] used, kept in the result (NaN when unknown).

    Returns
    -------
    MarsTime
        Mars's orbital angles [deg] and the Mars sol date and clocks at those instants.
    """
    d = np.asarray(j2000_days, dtype=float)
    # B-1 mean anomaly, B-2 fictitious mean sun, B-3 perturbers
    m = 19.3871 + 0.52402073 * d
    alpha = 270.3871 + 0.524038496 * d
    amp, tau, phase = _PBS[:, 0], _PBS[:, 1], _PBS[:, 2]
    pbs = np.sum(amp * np.cos(np.radians(0.985626 * d[..., None] / tau + phase)), axis=-1)
    # B-4 equation of centre, B-5 areocentric solar longitude
    mr = np.radians(m)
    eoc = ((10.691 + 3.0e-7 * d) * np.sin(mr) + 0.623 * np.sin(2 * mr)
           + 0.050 * np.sin(3 * mr) + 0.005 * np.sin(4 * mr) + 0.0005 * np.sin(5 * mr) + pbs)
    ls = np.mod(alpha + eoc, 360.0)
    lsr = np.radians(ls)
    # C-1 equation of time [deg]
    eot = 2.861 * np.sin(2 * lsr) - 0.071 * np.sin(4 * lsr) + 0.002 * np.sin(6 * lsr) - eoc
    # C-2 Mars sol date and coordinated Mars time
    msd = (d - 4.5) / SOL_IN_DAYS + _MSD_OFFSET
    mtc = np.mod(24.0 * msd, 24.0)
    # C-4 subsolar longitude (west positive in Mars24)
    sub_w = np.mod(mtc * 15.0 + eot + 180.0, 360.0)
    # D-1 declination, D-2 heliocentric distance, D-3/D-4 heliocentric longitude/latitude
    dec = np.degrees(np.arcsin(0.42565 * np.sin(lsr))) + 0.25 * np.sin(lsr)
    r = 1.523679 * (1.00436 - 0.09309 * np.cos(mr) - 0.004336 * np.cos(2 * mr)
                    - 0.00031 * np.cos(3 * mr) - 0.00003 * np.cos(4 * mr))
    l_h = np.mod(ls + 85.061 - 0.015 * np.sin(np.radians(71.0 + 2.0 * ls)) - 5.5e-6 * d, 360.0)
    b_h = -(1.8497 - 2.23e-5 * d) * np.sin(np.radians(ls - 144.50 + 2.57e-6 * d))
    my = 1.0 + np.round((d - _MY1_START_J2000) / _MARS_YEAR_DAYS - ls / 360.0)
    shape = np.shape(d)
    b = lambda a: np.broadcast_to(np.asarray(a, dtype=float), shape)  # noqa: E731
    return MarsTime(
        j2000_days=b(d), tt_minus_utc_s=b(tt_minus_utc_s), mean_anomaly_deg=b(np.mod(m, 360)),
        alpha_fms_deg=b(np.mod(alpha, 360.0)), pbs_deg=b(pbs), equation_of_centre_deg=b(eoc),
        ls_deg=b(ls), eot_deg=b(eot), msd=b(msd), mtc_hours=b(mtc),
        subsolar_lon_deg=b(np.mod(360.0 - sub_w, 360.0)), subsolar_lon_west_deg=b(sub_w),
        declination_deg=b(dec), sun_distance_au=b(r), heliocentric_longitude_deg=b(l_h),
        heliocentric_latitude_deg=b(b_h), mars_year=b(my),
    )


def mars_time(utc) -> MarsTime:
    """:class:`MarsTime` at UTC instants.

    Parameters
    ----------
    utc : str, datetime, datetime64, float or sequence of them
        UTC instants (ISO text, datetime, datetime64 or Unix seconds [s]).

    Returns
    -------
    MarsTime
        Mars's orbital angles [deg] and the Mars sol date and clocks.
    """
    t = np.asarray(parse_utc(utc), dtype=float)
    return mars_time_from_j2000(j2000_tt_days(t), tt_minus_utc_seconds(t))


def planetographic_latitude(planetocentric_deg) -> np.ndarray:
    """Planetographic latitude from planetocentric latitude on the IAU ellipsoid.

    tan φg = (a/b)² tan φc; equal at the equator and the poles, up to 0.34° apart between.

    Parameters
    ----------
    planetocentric_deg : array_like
        Planetocentric latitude φc [deg], −90…90.

    Returns
    -------
    ndarray
        Planetographic latitude φg [deg].
    """
    phi = np.radians(np.asarray(planetocentric_deg, dtype=float))
    k = (MARS_EQUATORIAL_RADIUS_M / MARS_POLAR_RADIUS_M) ** 2
    return np.degrees(np.arctan2(k * np.sin(phi), np.cos(phi)))


@dataclasses.dataclass(frozen=True)
class MarsSunPosition(MarsTime):
    """:class:`MarsTime` plus the sun at a site. Degrees and hours.

    Attributes
    ----------
    latitude_deg, planetographic_latitude_deg : ndarray
        The site's planetocentric and planetographic latitude [deg].
    longitude_deg : ndarray
        The site's east longitude [deg].
    lmst_hours, ltst_hours : ndarray
        Local mean / true solar time [h], 0…24 (C-3, C-4).
    hour_angle_deg : ndarray
        Mars24's hour angle H = Λ − Λs [deg] (west longitudes, −180…180; positive before
        local noon).
    zenith_deg, elevation_deg, azimuth_deg : ndarray
        Zenith angle, elevation (= 90 − zenith) and azimuth (from north, clockwise) [deg].
    """

    latitude_deg: np.ndarray = None
    planetographic_latitude_deg: np.ndarray = None
    longitude_deg: np.ndarray = None
    lmst_hours: np.ndarray = None
    ltst_hours: np.ndarray = None
    hour_angle_deg: np.ndarray = None
    zenith_deg: np.ndarray = None
    elevation_deg: np.ndarray = None
    azimuth_deg: np.ndarray = None

    def direction_enu(self) -> np.ndarray:
        """Unit vectors (east, north, up) towards the sun, shape (..., 3)."""
        return sun_direction_enu(self.zenith_deg, self.azimuth_deg)


def _site_geometry(mt: MarsTime, lat_c, lon_e) -> dict:
    lat = check_range("Mars latitude", lat_c, -90.0, 90.0, "deg (planetocentric)")
    lon = check_range("Mars longitude", lon_e, -180.0, 360.0, "deg (east)")
    lon = np.mod(lon, 360.0)
    lon_w = np.mod(360.0 - lon, 360.0)
    lat_g = planetographic_latitude(lat)
    lmst = np.mod(mt.mtc_hours - lon_w / 15.0, 24.0)  # C-3
    ltst = np.mod(lmst + mt.eot_deg / 15.0, 24.0)  # C-4
    h = np.mod(lon_w - mt.subsolar_lon_west_deg + 180.0, 360.0) - 180.0  # D-5
    hr, dr, pr = np.radians(h), np.radians(mt.declination_deg), np.radians(lat_g)
    cz = np.sin(dr) * np.sin(pr) + np.cos(dr) * np.cos(pr) * np.cos(hr)
    zen = np.degrees(np.arccos(np.clip(cz, -1.0, 1.0)))  # D-6
    # azimuth from north, clockwise: the sun lies east (H > 0) before local noon
    az = np.mod(np.degrees(np.arctan2(np.sin(hr) * np.cos(dr),
                                      np.cos(pr) * np.sin(dr)
                                      - np.sin(pr) * np.cos(dr) * np.cos(hr))), 360.0)
    return dict(latitude_deg=lat, planetographic_latitude_deg=lat_g, longitude_deg=lon,
                lmst_hours=lmst, ltst_hours=ltst, hour_angle_deg=h, zenith_deg=zen,
                elevation_deg=90.0 - zen, azimuth_deg=az)


def mars_sun_position(utc, latitude_deg, longitude_deg) -> MarsSunPosition:
    """The sun seen from a site on Mars at UTC instants; everything broadcasts.

    Parameters
    ----------
    utc : str, datetime, datetime64, float or sequence of them
        UTC instants (ISO text, datetime, datetime64, Unix seconds [s]).
    latitude_deg : array_like
        Planetocentric latitude [deg], −90…90.
    longitude_deg : array_like
        East longitude [deg], −180…360.

    Returns
    -------
    MarsSunPosition
        Angles in degrees (azimuth from north, clockwise), clocks in hours.
    """
    t = np.asarray(parse_utc(utc), dtype=float)
    t, lat, lon = np.broadcast_arrays(t, np.asarray(latitude_deg, float),
                                      np.asarray(longitude_deg, float))
    mt = mars_time_from_j2000(j2000_tt_days(t), tt_minus_utc_seconds(t))
    geo = _site_geometry(mt, lat, lon)
    shape = np.shape(t)
    fields = {f.name: getattr(mt, f.name) for f in dataclasses.fields(MarsTime)}
    fields.update({k: np.broadcast_to(v, shape) for k, v in geo.items()})
    return MarsSunPosition(**fields)


#: Mars sol dates this module computes: about the Earth years −2000 to 6000 (the range of
#: the ΔT polynomials; Mars24's series are fits to recent centuries anyway).
MSD_RANGE = (-1.4e6, 1.4e6)


def utc_from_msd(msd) -> np.ndarray:
    """UTC instant of a Mars sol date (inverse of C-2 and A-1 to A-5).

    Parameters
    ----------
    msd : array_like
        Mars sol date [sol], within :data:`MSD_RANGE` (about the years −2000 to 6000).

    Returns
    -------
    ndarray
        UTC Unix seconds [s].
    """
    msd = check_range("Mars sol date", msd, MSD_RANGE[0], MSD_RANGE[1],
                      "sols (about the years −2000 to 6000)")
    d = (np.asarray(msd, dtype=float) - _MSD_OFFSET) * SOL_IN_DAYS + 4.5  # ΔtJ2000 (TT)
    tt_unix = (d + 2451545.0 - 2440587.5) * 86400.0
    t = tt_unix - 69.184
    for _ in range(3):  # TT − UTC is piecewise constant: a fixed point in two steps
        t = tt_unix - tt_minus_utc_seconds(t)
    return t


def _ltst_to_utc(sol_start_lsd, ltst_hours, lon_east_deg, clock: str) -> np.ndarray:
    """UTC of local true solar time ``ltst_hours`` on the local sol that starts at local sol
    date ``sol_start_lsd`` (integer), longitude ``lon_east_deg``; ``clock`` says whether the
    sol is counted in mean ("LMST") or true ("LTST") solar days at that longitude."""
    lon_frac = np.mod(lon_east_deg, 360.0) / 360.0
    lmst = np.asarray(ltst_hours, dtype=float)
    msd = sol_start_lsd + lmst / 24.0 - lon_frac
    for _ in range(6):
        eot_h = mars_time_from_j2000((msd - _MSD_OFFSET) * SOL_IN_DAYS + 4.5).eot_deg / 15.0
        if clock == "LTST":
            lmst = ltst_hours - eot_h  # may leave 0…24: the true sol starts off mean midnight
        else:
            lmst = np.mod(ltst_hours - eot_h, 24.0)
        msd = sol_start_lsd + lmst / 24.0 - lon_frac
    return utc_from_msd(msd)


def utc_from_mission_sol(mission: str, sol, ltst_hours, sites=None) -> np.ndarray:
    """UTC instant of a mission sol and local true solar time at its landing site.

    The sol count starts at the landing sol (numbered 0 or 1 by each mission) at the mission
    clock's longitude; missions counting in mean solar days (``sol_clock = "LMST"``) start a
    sol at local mean midnight, those counting true solar days (MER) at true midnight.

    Parameters
    ----------
    mission : str
        A Mars site name with a published sol epoch (see :mod:`mie_core.ephemeris.sites`,
        e.g. ``"Curiosity"``); matched case-insensitively.
    sol : array_like
        Mission sol number(s) [sol]; must not precede the landing sol.
    ltst_hours : array_like
        Local true solar time [h], 0 ≤ t < 24.
    sites : dict, optional
        A site mapping as returned by :func:`mie_core.ephemeris.sites.load_sites` (default:
        the shipped ``presets/sites.toml``).

    Returns
    -------
    ndarray
        UTC Unix seconds [s].

    Raises
    ------
    MieSkyError
        Unknown mission, a mission without a sol epoch, a sol before landing or a time out of
        range.
    """
    site = _sites.get_site(mission, body="mars", sites=sites)
    if site.landing_utc is None or site.landing_sol is None:
        raise MieSkyError(
            f"mission {site.name!r} has no published sol epoch in the site list; missions "
            f"with one: {', '.join(_sites.missions_with_sol_epochs(sites))}"
        )
    sol = np.asarray(sol, dtype=float)
    if not np.all(np.isfinite(sol)) or np.any(sol != np.round(sol)):
        raise MieSkyError(f"sol {sol!r} is not a whole number")
    if np.any(sol > site.landing_sol + 1.3e6):
        raise MieSkyError(f"sol {float(np.max(sol)):g} of {site.name} is beyond the year 6000; "
                          f"allowed: sol ≤ {site.landing_sol + 1.3e6:g}")
    if np.any(sol < site.landing_sol):
        first = float(np.min(sol))
        raise MieSkyError(
            f"sol {first:g} is before {site.name}'s landing on sol {site.landing_sol} "
            f"({site.landing_utc}); allowed: sol ≥ {site.landing_sol}"
        )
    ltst = check_range("LTST", ltst_hours, 0.0, 24.0, "h")
    if np.any(ltst >= 24.0):
        raise MieSkyError(f"LTST {float(np.max(ltst)):g} h is not below 24 h")
    lon = site.sol_clock_lon_east_deg
    landing = mars_time(site.landing_utc)
    lmsd = landing.msd + np.mod(lon, 360.0) / 360.0
    if site.sol_clock == "LTST":
        lmsd = lmsd + landing.eot_deg / 360.0
    sol0 = np.floor(lmsd) - site.landing_sol
    return _ltst_to_utc(sol0 + sol, ltst, lon, site.sol_clock)
