"""``python -m mie_core sun``: where the sun is, on Earth (NREL SPA) or on Mars (Mars24).

Examples::

    python -m mie_core sun --body earth --utc 2003-10-17T19:30:30 --lat 39.742476 \\
        --lon -105.1786 --elevation 1830.14 --pressure 82000 --temperature 284.15 --json
    python -m mie_core sun --site Brocken --time 2024-10-06T17:40 --json   # local time, DST
    python -m mie_core sun --body mars --utc 2000-01-06T00:00:00 --lat 0 --lon 0 --json
    python -m mie_core sun --body mars --mission Curiosity --sol 1000 --ltst 17:30 --json

Angles are degrees: azimuth from north, clockwise; latitude north positive, longitude east
positive (Mars: planetocentric latitude). Pressure in Pa, temperature in K, elevation in m.
"""
from __future__ import annotations

import argparse

NAME = "sun"
HELP = "Sun position for a date, time and place on Earth (NREL SPA) or Mars (Mars24)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the ``sun`` subcommand."""
    parser.add_argument("--body", choices=("earth", "mars"), default=None,
                        help="planet (default: the site's body, else earth)")
    parser.add_argument("--utc", help="UTC instant, ISO 8601, e.g. 2003-10-17T19:30:30")
    parser.add_argument("--time", help="local clock time, ISO 8601, in --tz (Earth only)")
    parser.add_argument("--tz", help="time zone of --time: UTC, an offset (+05:30, -7) or an "
                        "IANA name (Europe/Berlin); default the site's zone")
    parser.add_argument("--lat", type=float, help="latitude [deg], north positive "
                        "(Mars: planetocentric)")
    parser.add_argument("--lon", type=float, help="longitude [deg], east positive")
    parser.add_argument("--elevation", type=float, help="elevation [m] (Earth; sets the "
                        "default pressure and temperature)")
    parser.add_argument("--site", help="named site from presets/sites.toml (sets body, "
                        "lat, lon, elevation, time zone)")
    parser.add_argument("--sol", type=int, help="mission sol number (Mars, with --ltst)")
    parser.add_argument("--ltst", help="local true solar time on that sol, HH:MM[:SS]")
    parser.add_argument("--mission", help="Mars mission for --sol (default: --site)")
    parser.add_argument("--pressure", type=float, help="air pressure [Pa] for refraction "
                        "(Earth; default standard atmosphere at the elevation)")
    parser.add_argument("--temperature", type=float, help="air temperature [K] for "
                        "refraction (Earth; default standard atmosphere at the elevation)")
    parser.add_argument("--delta-t", type=float, dest="delta_t",
                        help="ΔT = TT − UT [s] (Earth; default from the built-in table)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _parse_ltst(text: str) -> float:
    from mie_core.errors import MieSkyError

    parts = str(text).strip().split(":")
    try:
        if len(parts) == 1:
            hours = float(parts[0])
        elif len(parts) in (2, 3):
            h, m = int(parts[0]), int(parts[1])
            s = float(parts[2]) if len(parts) == 3 else 0.0
            if not (0 <= m < 60 and 0 <= s < 60):
                raise ValueError
            hours = h + m / 60.0 + s / 3600.0
        else:
            raise ValueError
    except ValueError:
        raise MieSkyError(f"--ltst {text!r} is not a time of day HH:MM[:SS] or decimal "
                          "hours") from None
    if not 0.0 <= hours < 24.0:
        raise MieSkyError(f"--ltst {text!r} is outside 00:00…23:59:59")
    return hours


def _iso(unix_s: float) -> str:
    import datetime as dt

    t = dt.datetime(1970, 1, 1, tzinfo=dt.timezone.utc) + dt.timedelta(seconds=float(unix_s))
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def compute(args: argparse.Namespace) -> dict:
    """The result of the ``sun`` subcommand as a dict of plain numbers and strings."""
    from mie_core.ephemeris import sites as _sites
    from mie_core.ephemeris import sun_earth, sun_mars, time_scales
    from mie_core.errors import MieSkyError

    site = None
    body = args.body
    if args.site:
        site = _sites.get_site(args.site, body=body)
        body = body or site.body
    if args.mission and not args.site:
        site = _sites.get_site(args.mission, body="mars")
    body = body or ("mars" if (args.sol is not None or args.mission) else "earth")
    lat = args.lat if args.lat is not None else (site.latitude_deg if site else None)
    lon = args.lon if args.lon is not None else (site.longitude_deg if site else None)
    if lat is None or lon is None:
        raise MieSkyError("give --lat and --lon (degrees) or --site NAME")
    out: dict = {"body": body, "latitude_deg": float(lat), "longitude_deg": float(lon)}
    if site is not None:
        out["site"] = site.name

    if body == "earth":
        if args.sol is not None or args.ltst or args.mission:
            raise MieSkyError("--sol, --ltst and --mission are for --body mars")
        if args.utc and args.time:
            raise MieSkyError("give either --utc or --time (with --tz), not both")
        elev = args.elevation if args.elevation is not None else (
            site.elevation_m if site and site.elevation_m is not None else 0.0)
        if args.utc:
            t = time_scales.parse_utc(args.utc)
        elif args.time:
            tz = args.tz or (site.tz if site else None)
            if tz is None:
                raise MieSkyError("--time needs --tz (or a --site with a time zone)")
            t = time_scales.local_to_utc(args.time, tz)
            out["tz"] = str(tz)
        else:
            raise MieSkyError("give the time: --utc ISO or --time ISO with --tz")
        p = sun_earth.spa(t, lat, lon, elev, args.pressure, args.temperature, args.delta_t)
        out.update(
            utc=_iso(t), elevation_m=float(elev),
            zenith_deg=float(p.zenith_deg), azimuth_deg=float(p.azimuth_deg),
            elevation_deg=float(p.elevation_deg),
            zenith_geometric_deg=float(p.zenith_geometric_deg),
            refraction_deg=float(p.refraction_deg),
            declination_deg=float(p.declination_deg),
            right_ascension_deg=float(p.right_ascension_deg),
            hour_angle_deg=float(p.hour_angle_deg),
            equation_of_time_min=float(p.equation_of_time_min),
            sun_distance_au=float(p.earth_sun_distance_au),
            julian_day=float(p.julian_day), delta_t_s=float(p.delta_t_s),
            direction_enu=[float(v) for v in p.direction_enu()],
        )
        return out

    # Mars
    if args.time or args.tz or args.pressure is not None or args.temperature is not None:
        raise MieSkyError("--time/--tz/--pressure/--temperature are for --body earth; on Mars "
                          "give --utc or --sol with --ltst")
    if args.sol is not None or args.ltst:
        if args.utc:
            raise MieSkyError("give either --utc or --sol with --ltst, not both")
        if args.sol is None or not args.ltst:
            raise MieSkyError("--sol and --ltst go together (e.g. --sol 1000 --ltst 17:30)")
        mission = args.mission or (site.name if site else None)
        if mission is None:
            raise MieSkyError("--sol needs --mission NAME (or --site of a landing site)")
        t = float(sun_mars.utc_from_mission_sol(mission, args.sol, _parse_ltst(args.ltst)))
        out.update(mission=_sites.get_site(mission, body="mars").name, sol=args.sol)
    elif args.utc:
        t = float(time_scales.parse_utc(args.utc))
    else:
        raise MieSkyError("give the time: --utc ISO, or --sol N --ltst HH:MM --mission NAME")
    p = sun_mars.mars_sun_position(t, lat, lon)
    out.update(
        utc=_iso(t), zenith_deg=float(p.zenith_deg), azimuth_deg=float(p.azimuth_deg),
        elevation_deg=float(p.elevation_deg), ls_deg=float(p.ls_deg), msd=float(p.msd),
        mtc_hours=float(p.mtc_hours), lmst_hours=float(p.lmst_hours),
        ltst_hours=float(p.ltst_hours), declination_deg=float(p.declination_deg),
        subsolar_lon_deg=float(p.subsolar_lon_deg),
        subsolar_lon_west_deg=float(p.subsolar_lon_west_deg),
        sun_distance_au=float(p.sun_distance_au), eot_deg=float(p.eot_deg),
        equation_of_centre_deg=float(p.equation_of_centre_deg),
        planetographic_latitude_deg=float(p.planetographic_latitude_deg),
        mars_year=int(p.mars_year), j2000_days=float(p.j2000_days),
        direction_enu=[float(v) for v in p.direction_enu()],
    )
    return out


def run(args: argparse.Namespace) -> int:
    """Compute and print; returns 0."""
    import json

    out = compute(args)
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k}: {v}")
    return 0
