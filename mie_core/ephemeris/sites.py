"""Named sites for the sun position: Earth places and Mars landing sites.

The list lives in ``presets/sites.toml`` (data only). Each site has a body (``"earth"`` or
``"mars"``), a name with aliases, latitude and longitude in **degrees** (east positive; on
Mars planetocentric latitude), an optional elevation [m], an IANA time zone (Earth) and its
source. Mars missions with a published sol epoch also carry ``landing_utc``, ``landing_sol``
and ``sol_clock`` (see :func:`mie_core.ephemeris.sun_mars.utc_from_mission_sol`).

Look-ups ignore case, spaces, hyphens and underscores; an unknown name raises
:class:`~mie_core.errors.MieSkyError` listing the names that exist.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import re
import tomllib
from pathlib import Path

from mie_core import PRESETS_DIR
from mie_core.errors import MieSkyError, PresetError

__all__ = ["Site", "DEFAULT_SITES_PATH", "load_sites", "get_site", "site_names",
           "missions_with_sol_epochs"]

DEFAULT_SITES_PATH = PRESETS_DIR / "sites.toml"
BODIES = ("earth", "mars")

_REQUIRED = {"name", "latitude_deg", "longitude_deg", "source"}
_OPTIONAL = {"aliases", "elevation_m", "tz", "landing_utc", "landing_sol", "sol_clock",
             "sol_clock_lon_east_deg", "sol_source", "note"}


@dataclasses.dataclass(frozen=True)
class Site:
    """One named site. Angles in degrees (east-positive longitude; Mars latitude
    planetocentric), elevation in metres."""

    name: str
    body: str
    latitude_deg: float
    longitude_deg: float
    source: str
    elevation_m: float | None = None
    tz: str | None = None
    aliases: tuple[str, ...] = ()
    landing_utc: str | None = None
    landing_sol: int | None = None
    sol_clock: str = "LMST"
    sol_clock_lon_east_deg: float | None = None
    sol_source: str | None = None
    note: str | None = None

    def __post_init__(self):
        if self.sol_clock_lon_east_deg is None:
            object.__setattr__(self, "sol_clock_lon_east_deg", self.longitude_deg)

    @property
    def has_sol_epoch(self) -> bool:
        return self.landing_utc is not None and self.landing_sol is not None


def _key(name: str) -> str:
    return re.sub(r"[\s_\-]+", "", str(name).casefold())


def _number(entry: dict, key: str, where: str, lo: float, hi: float) -> float:
    v = entry[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise PresetError(f"{where}: {key} = {v!r} is not a number")
    if not lo <= v <= hi:
        raise PresetError(f"{where}: {key} = {v!r} is outside {lo:g}…{hi:g}")
    return float(v)


def _parse_site(entry: dict, body: str, where: str) -> Site:
    if not isinstance(entry, dict):
        raise PresetError(f"{where}: expected a table, got {entry!r}")
    missing = _REQUIRED - entry.keys()
    if missing:
        raise PresetError(f"{where}: missing field(s) {', '.join(sorted(missing))}")
    unknown = entry.keys() - _REQUIRED - _OPTIONAL
    if unknown:
        raise PresetError(f"{where}: unknown field(s) {', '.join(sorted(unknown))}; allowed: "
                          f"{', '.join(sorted(_REQUIRED | _OPTIONAL))}")
    kw = dict(name=str(entry["name"]), body=body, source=str(entry["source"]),
              latitude_deg=_number(entry, "latitude_deg", where, -90, 90),
              longitude_deg=_number(entry, "longitude_deg", where, -180, 360))
    if "elevation_m" in entry:
        kw["elevation_m"] = _number(entry, "elevation_m", where, -11000, 30000)
    if "sol_clock_lon_east_deg" in entry:
        kw["sol_clock_lon_east_deg"] = _number(entry, "sol_clock_lon_east_deg", where, -180, 360)
    for k in ("tz", "landing_utc", "sol_source", "note"):
        if k in entry:
            kw[k] = str(entry[k])
    if "landing_sol" in entry:
        if not isinstance(entry["landing_sol"], int) or entry["landing_sol"] < 0:
            raise PresetError(f"{where}: landing_sol = {entry['landing_sol']!r} is not a "
                              "whole number ≥ 0")
        kw["landing_sol"] = entry["landing_sol"]
    if "sol_clock" in entry:
        if entry["sol_clock"] not in ("LMST", "LTST"):
            raise PresetError(f"{where}: sol_clock = {entry['sol_clock']!r}; allowed: "
                              "'LMST', 'LTST'")
        kw["sol_clock"] = entry["sol_clock"]
    aliases = entry.get("aliases", [])
    if not isinstance(aliases, list) or not all(isinstance(a, str) for a in aliases):
        raise PresetError(f"{where}: aliases = {aliases!r} is not a list of strings")
    kw["aliases"] = tuple(aliases)
    return Site(**kw)


def load_sites(path: str | Path | None = None) -> dict[str, list[Site]]:
    """Sites by body from a TOML file.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; default ``presets/sites.toml``.

    Returns
    -------
    dict of str to list of Site
        ``{"earth": [...], "mars": [...]}`` (latitudes and longitudes [deg], elevations [m]).

    Raises
    ------
    PresetError
        A malformed file.
    """
    return _load_cached(str(Path(path) if path else DEFAULT_SITES_PATH))


@functools.lru_cache(maxsize=8)
def _load_cached(path: str) -> dict[str, list[Site]]:
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise PresetError(f"site list {path!r} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"site list {path!r} is not valid TOML: {exc}") from None
    unknown = data.keys() - set(BODIES)
    if unknown:
        raise PresetError(f"site list {path!r}: unknown section(s) {', '.join(sorted(unknown))};"
                          f" allowed: {', '.join(BODIES)}")
    out: dict[str, list[Site]] = {}
    seen: dict[str, str] = {}
    for body in BODIES:
        entries = data.get(body, [])
        if not isinstance(entries, list):
            raise PresetError(f"site list {path!r}: [{body}] must be an array of tables "
                              f"([[{body}]])")
        out[body] = []
        for i, entry in enumerate(entries):
            site = _parse_site(entry, body, f"site list {path!r}, {body} #{i + 1}")
            for n in (site.name, *site.aliases):
                k = (body, _key(n))
                if k in seen:
                    raise PresetError(f"site list {path!r}: name {n!r} ({body}) is used by "
                                      f"both {seen[k]!r} and {site.name!r}")
                seen[k] = site.name
            out[body].append(site)
    return out


def site_names(body: str | None = None, sites=None) -> list[str]:
    """Names of the sites, of one body or all.

    Parameters
    ----------
    body : str, optional
        ``"earth"`` or ``"mars"``; default all.
    sites : dict, optional
        A mapping from :func:`load_sites`; default the shipped sites.

    Returns
    -------
    list of str
    """
    sites = sites if sites is not None else load_sites()
    return [s.name for b in BODIES if body in (None, b) for s in sites.get(b, [])]


def missions_with_sol_epochs(sites=None) -> list[str]:
    """Names of the Mars sites whose mission sol epoch is known.

    Parameters
    ----------
    sites : dict, optional
        A mapping from :func:`load_sites`; default the shipped sites.

    Returns
    -------
    list of str
    """
    sites = sites if sites is not None else load_sites()
    return [s.name for s in sites.get("mars", []) if s.has_sol_epoch]


def get_site(name: str, body: str | None = None, sites=None) -> Site:
    """The site called ``name`` (or one of its aliases), optionally only on ``body``.

    Parameters
    ----------
    name : str
        Site name or alias.
    body : str, optional
        ``"earth"`` or ``"mars"``; default either.
    sites : dict, optional
        A mapping from :func:`load_sites`; default the shipped sites.

    Returns
    -------
    Site
        Latitude and longitude [deg], elevation [m].

    Raises
    ------
    MieSkyError
        No such site (the message names the value and the known sites).
    """
    if body is not None and body not in BODIES:
        raise MieSkyError(f"body {body!r} is unknown; allowed: {', '.join(BODIES)}")
    sites = sites if sites is not None else load_sites()
    k = _key(name)
    for b in BODIES:
        if body not in (None, b):
            continue
        for s in sites.get(b, []):
            if k in (_key(s.name), *(_key(a) for a in s.aliases)):
                return s
    where = f" on {body.capitalize()}" if body else ""
    raise MieSkyError(f"unknown site {name!r}{where}; known sites: "
                      f"{', '.join(site_names(body, sites))}")
