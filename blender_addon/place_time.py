"""Place and time → sun direction, without bpy (used by the properties, the animation
handler, the sun-path bake and the scripting API).

Earth: NREL SPA (:mod:`mie_core.ephemeris.sun_earth`) from a local clock time in a time zone.
Mars: Mars24 (:mod:`mie_core.ephemeris.sun_mars`) from a mission sol and local true solar time (LTST)
at the observer, a Mars Sol Date and LTST, or a UTC instant.

Angles in the public functions are **degrees** (azimuth from north, clockwise); the world's
axes are x east, y north, z up, rotated by an optional north offset.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import math

import numpy as np

from mie_core.ephemeris import sites as _sites
from mie_core.ephemeris.sun_earth import spa
from mie_core.ephemeris.sun_mars import mars_sun_position, utc_from_mission_sol, utc_from_msd
from mie_core.ephemeris.time_scales import local_to_utc, parse_tz
from mie_core.errors import MieSkyError
from mie_core.frames import direction_from_angles

BODIES = ("earth", "mars")
#: Mars time modes: a mission's sol, a Mars Sol Date, or a UTC instant (Earth clock).
MARS_MODES = ("SOL", "MSD", "UTC")
_SOL_SECONDS = 88775.244147  # mean Mars solar day [s]


@dataclasses.dataclass
class PlaceTime:
    """Everything the sun position depends on. Degrees, metres and hours.

    Earth (and Mars in ``mars_mode="UTC"``): ``year``, ``month``, ``day`` and ``hours``
    (clock time of day, may run past 24 or below 0 into neighbouring days) in ``tz`` (see
    :func:`mie_core.ephemeris.time_scales.parse_tz`; on Mars the clock is an Earth clock).
    Mars: ``mars_mode="SOL"``: ``sol`` of ``mission`` and ``ltst_hours`` (local true solar
    time at the observer; past 24 rolls into the next sol); ``"MSD"``: ``sol`` is a Mars
    Sol Date.
    """

    body: str = "earth"
    latitude_deg: float = 0.0
    longitude_deg: float = 0.0
    elevation_m: float = 0.0
    year: int = 2024
    month: int = 6
    day: int = 21
    hours: float = 12.0
    tz: str = "UTC"
    mars_mode: str = "SOL"
    mission: str = "Curiosity"
    sol: int = 100
    ltst_hours: float = 12.0
    north_offset_deg: float = 0.0
    site_name: str = ""  # the named site this place came from ("" = custom)


@dataclasses.dataclass
class SunInfo:
    """The sun at a place and time: angles in degrees, the UTC instant (Unix seconds) and,
    on Mars, the local true solar time and solar longitude L_s."""

    elevation_deg: float
    azimuth_deg: float
    utc_unix: float
    ltst_hours: float | None = None
    ls_deg: float | None = None

    @property
    def utc_text(self) -> str:
        t = _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc) + _dt.timedelta(seconds=self.utc_unix)
        return t.strftime("%Y-%m-%d %H:%M:%S UTC")


def _local_datetime(p: PlaceTime) -> _dt.datetime:
    try:
        base = _dt.datetime(int(p.year), int(p.month), int(p.day))
    except ValueError as exc:
        raise MieSkyError(f"date {p.year:04d}-{p.month:02d}-{p.day:02d} is not a valid date: "
                          f"{exc}") from None
    if not math.isfinite(p.hours):
        raise MieSkyError(f"time of day {p.hours!r} h is not a number")
    return base + _dt.timedelta(hours=float(p.hours))


def utc_of_clock(p: PlaceTime, strict: bool = True) -> float:
    """Unix seconds of the clock time ``p`` (date + hours in ``p.tz``).

    ``strict`` raises for a local time skipped by a daylight-saving change; otherwise (for
    animation, where a key may run through the gap) the offset before the change is used.
    """

    local = _local_datetime(p)
    try:
        return float(local_to_utc(local, p.tz))
    except MieSkyError:
        if strict:
            raise
        zone = parse_tz(p.tz)
        return local.replace(tzinfo=zone).timestamp()


def _mars_utc(p: PlaceTime) -> float:

    if p.mars_mode == "UTC":
        return utc_of_clock(p, strict=False)
    if p.mars_mode not in MARS_MODES:
        raise MieSkyError(f"Mars time mode {p.mars_mode!r} is unknown; allowed: "
                          f"{', '.join(MARS_MODES)}")
    if not math.isfinite(p.ltst_hours):
        raise MieSkyError(f"local true solar time {p.ltst_hours!r} h is not a number")
    roll = math.floor(p.ltst_hours / 24.0)
    sol, ltst = int(p.sol) + roll, p.ltst_hours - 24.0 * roll
    if p.mars_mode == "SOL":
        site = _sites.get_site(p.mission, body="mars")
        same_place = (abs(site.latitude_deg - p.latitude_deg) < 1e-9
                      and abs(site.longitude_deg - p.longitude_deg) < 1e-9)
        t = float(utc_from_mission_sol(site.name, sol, ltst))
        if same_place:
            return t
    else:
        # the sol starting at local mean midnight of Mars Sol Date `sol` at this longitude
        t = float(utc_from_msd(sol + ltst / 24.0 - (p.longitude_deg % 360.0) / 360.0))
    # Newton steps on the observer's LTST (24 h of LTST per mean sol, up to ±40 min of
    # equation of time): converges to the microsecond in three steps.
    for _ in range(4):
        now = float(mars_sun_position(t, p.latitude_deg, p.longitude_deg).ltst_hours)
        diff = (ltst - now + 12.0) % 24.0 - 12.0
        t += diff / 24.0 * _SOL_SECONDS
    return t


def sun_info(p: PlaceTime, strict: bool = True) -> SunInfo:
    """The sun at place and time ``p`` (raises :class:`MieSkyError` naming a bad value)."""
    if p.body not in BODIES:
        raise MieSkyError(f"body {p.body!r} is unknown; allowed: {', '.join(BODIES)}")
    if not -90.0 <= p.latitude_deg <= 90.0:
        raise MieSkyError(f"latitude {p.latitude_deg:g}° is outside −90…90°")
    if p.body == "earth":

        t = utc_of_clock(p, strict)
        elev = min(max(p.elevation_m, -6500.0), 8000.0)  # SPA's allowed range
        pos = spa(t, p.latitude_deg, ((p.longitude_deg + 180.0) % 360.0) - 180.0, elev)
        return SunInfo(float(pos.elevation_deg), float(pos.azimuth_deg), t)

    t = _mars_utc(p)
    pos = mars_sun_position(t, p.latitude_deg, p.longitude_deg)
    return SunInfo(float(pos.elevation_deg), float(pos.azimuth_deg), t,
                   float(pos.ltst_hours), float(pos.ls_deg))


def direction(elevation_deg: float, azimuth_deg: float, north_offset_deg: float = 0.0) -> np.ndarray:
    """Unit vector to the sun in world axes (x east, y north, z up) from elevation and
    azimuth (degrees, from north, clockwise); ``north_offset_deg`` turns north from +Y
    towards −X (counter-clockwise seen from above, like Blender's Sun Position add-on)."""
    return direction_from_angles(math.radians(90.0 - elevation_deg),
                                 math.radians(azimuth_deg - north_offset_deg))


def lamp_rotation(d) -> tuple[float, float, float]:
    """XYZ Euler angles [rad] of a Sun lamp that shines along −``d`` (its −Z axis points
    away from the sun)."""
    x, y, z = (float(v) for v in d)
    zenith = math.acos(max(-1.0, min(1.0, z)))
    azimuth = math.atan2(x, y)
    return (zenith, 0.0, math.pi - azimuth)
