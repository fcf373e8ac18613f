"""Time scales and civil time: the one home of date and time parsing in Mie Sky.

UTC instants are float seconds since 1970-01-01T00:00:00 UTC ("Unix seconds", leap seconds
not counted). TT − UTC from the leap-second table (IERS Bulletin C), ΔT = TT − UT from the
observed table and the Espenak-Meeus polynomials, Julian days, time zones (fixed offsets and
IANA names, daylight saving time included), local clock time → UTC, and ISO 8601 text (or
datetime, datetime64, Unix seconds) → UTC (:func:`parse_utc`). Used by the sun on Earth
(:mod:`mie_core.ephemeris.sun_earth`) and on Mars (:mod:`mie_core.ephemeris.sun_mars`),
the command line and the Blender add-on.
"""
from __future__ import annotations

import datetime as _dt
import re

import numpy as np

from mie_core.errors import MieSkyError

__all__ = ["decimal_year", "tt_minus_utc_seconds", "delta_t_seconds", "julian_day", "parse_tz",
           "parse_datetime", "local_clock_time", "local_to_utc", "parse_utc"]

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


def decimal_year(unix_s: np.ndarray) -> np.ndarray:
    """Decimal year (Julian years of 365.25 d counted from J2000.0).

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].

    Returns
    -------
    ndarray
        The year [a], e.g. 2000.0 at J2000.0.
    """
    return 2000.0 + (np.asarray(unix_s, dtype=float) / 86400.0 + 2440587.5 - 2451545.0) / 365.25


def tt_minus_utc_seconds(unix_s) -> np.ndarray:
    """TT − UTC at UTC instants.

    From 1972 on: 32.184 s + TAI − UTC from the leap-second table (constant after the last
    leap second, 2017-01-01: 69.184 s, as Mars24 does). Before 1972, where UTC had no whole
    leap seconds, ΔT from :func:`delta_t_seconds` is returned.

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].

    Returns
    -------
    ndarray
        TT − UTC [s].
    """
    t = np.asarray(unix_s, dtype=float)
    idx = np.searchsorted(_LEAP_UNIX, t, side="right") - 1
    table = 32.184 + _LEAP_TAI[np.clip(idx, 0, None)]
    return np.where(t < _UNIX_1972, _delta_t_polynomial(decimal_year(t)), table)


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
    """ΔT = TT − UT1 at UTC instants.

    - before 1972: Espenak & Meeus polynomials (fits to the observed ΔT, 1900–1972 to ~1 s);
    - 1972 to 2025.0: 32.184 s + TAI − UTC from the leap-second table, which IERS keeps
      within 0.9 s of ΔT (|UT1 − UTC| < 0.9 s);
    - after 2025.0: extrapolated from the observed 69.2 s at 2025.0 with the curvature of the
      long-term parabola −20 + 32·((y − 1820)/100)² (Morrison & Stephenson 2004). Future ΔT is
      a prediction: by 2100 it is uncertain by tens of seconds (about 0.1° of hour angle).

    Pass an explicit ``delta_t_s`` to :func:`spa` where a measured value is known.

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].

    Returns
    -------
    ndarray
        ΔT [s].
    """
    t = np.asarray(unix_s, dtype=float)
    y = decimal_year(t)
    u = lambda yy: -20.0 + 32.0 * ((yy - 1820.0) / 100.0) ** 2  # noqa: E731
    future = _DELTA_T_AT_TABLE_END + u(y) - u(_DELTA_T_TABLE_END_YEAR)
    out = np.where(y < _DELTA_T_TABLE_END_YEAR, tt_minus_utc_seconds(t), future)
    return np.where(t < _UNIX_1972, _delta_t_polynomial(y), out)


def julian_day(unix_s) -> np.ndarray:
    """Julian day (UT) of UTC instants: 2440587.5 + s / 86400.

    Parameters
    ----------
    unix_s : array_like
        UTC instants as Unix seconds [s].

    Returns
    -------
    ndarray
        JD [d].

    Examples
    --------
    >>> print(julian_day(parse_utc("2000-01-01T12:00:00")))  # J2000.0
    2451545.0
    """
    return 2440587.5 + np.asarray(unix_s, dtype=float) / 86400.0


_OFFSET_RE = re.compile(r"^(?:UTC|GMT)?\s*([+-])(\d{1,2})(?::?(\d{2}))?$", re.IGNORECASE)


def parse_tz(tz) -> _dt.tzinfo:
    """A :class:`datetime.tzinfo` from a time-zone specification.

    Parameters
    ----------
    tz : None, str or float
        ``None``/``"UTC"``/``"Z"`` (UTC); a fixed offset as hours [h] (``-7``, ``5.5``) or as
        text (``"+05:30"``, ``"-07"``, ``"UTC+1"``); an IANA zone name (``"Europe/Berlin"``)
        through the standard library's :mod:`zoneinfo`, daylight saving time included.

    Returns
    -------
    datetime.tzinfo

    Raises
    ------
    MieSkyError
        Anything else.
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


def parse_datetime(text: str, what: str = "time") -> _dt.datetime:
    """A :class:`datetime.datetime` from ISO 8601 text.

    Parameters
    ----------
    text : str
        ISO 8601 date and time; a trailing ``Z`` is UTC; naive without an offset.
    what : str, optional
        What the value is, named in the error.

    Returns
    -------
    datetime.datetime

    Raises
    ------
    MieSkyError
        Malformed text.

    Examples
    --------
    >>> parse_datetime("2003-10-17T19:30:30Z")
    datetime.datetime(2003, 10, 17, 19, 30, 30, tzinfo=datetime.timezone.utc)
    """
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


def local_clock_time(time, tz=None) -> _dt.datetime:
    """The naive local clock time in a time zone.

    Parameters
    ----------
    time : str, datetime.datetime or datetime.date
        ISO text (see :func:`parse_datetime`), a datetime or a date (noon); an aware time (or
        text with an offset) is converted to the local clock of ``tz``, a naive one is that
        clock.
    tz : optional
        Time zone (see :func:`parse_tz`); default UTC.

    Returns
    -------
    datetime.datetime
        Naive local clock time.

    Examples
    --------
    >>> local_clock_time("2024-06-21T19:30Z", "+02:00")
    datetime.datetime(2024, 6, 21, 21, 30)
    """
    if isinstance(time, str):
        time = parse_datetime(time, "time")
    elif isinstance(time, _dt.date) and not isinstance(time, _dt.datetime):
        time = _dt.datetime(time.year, time.month, time.day, 12)
    if not isinstance(time, _dt.datetime):
        raise MieSkyError(f"time {time!r} is not a date-time (ISO text or datetime)")
    if time.tzinfo is not None:
        time = time.astimezone(parse_tz(tz)).replace(tzinfo=None)
    return time


def _datetime_to_unix(d: _dt.datetime) -> float:
    """Unix seconds of an aware datetime (exact to the microsecond)."""
    delta = d - _dt.datetime(1970, 1, 1, tzinfo=_dt.timezone.utc)
    return delta.days * 86400.0 + delta.seconds + delta.microseconds * 1e-6


def local_to_utc(local, tz=None, fold: int = 0) -> np.ndarray:
    """UTC instants of local clock times in a time zone.

    For IANA zones daylight saving time is applied; a clock time that does not exist (skipped
    by a spring-forward transition) raises :class:`MieSkyError`; one that occurs twice
    (autumn) takes the first occurrence (daylight time) for ``fold=0`` and the second for
    ``fold=1``.

    Parameters
    ----------
    local : datetime.datetime, str, datetime64 or sequence of them
        Naive local clock times or ISO text (numpy ``datetime64`` values are read as local
        clock readings). Aware datetimes or text with an explicit offset keep their own
        offset.
    tz : optional
        Time zone (see :func:`parse_tz`); default UTC.
    fold : int, optional
        0 or 1: which of a repeated hour's two occurrences.

    Returns
    -------
    ndarray
        UTC Unix seconds [s], the shape of ``local``.

    Raises
    ------
    MieSkyError
        Malformed text, an unknown zone or a clock time that does not exist there.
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
            item = parse_datetime(item, "local time")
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

    Parameters
    ----------
    when : str, datetime.datetime, datetime64, float or sequence of them
        ISO text (``"2003-10-17T19:30:30"``, a trailing ``Z`` or offset allowed), a
        :class:`datetime.datetime` (naive = UTC), numpy ``datetime64`` (UTC), a number (already
        Unix seconds [s]), or a sequence/array of these.

    Returns
    -------
    ndarray
        UTC Unix seconds [s].

    Raises
    ------
    MieSkyError
        Malformed text.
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
        when = parse_datetime(when, "UTC time")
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
