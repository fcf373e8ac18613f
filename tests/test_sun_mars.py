"""Tests of mie_core.ephemeris.sun_mars (Mars24) and of the Mars side of ``python -m mie_core sun``.

References:
- NASA GISS Mars24 "Algorithm and Worked Examples" page
  (https://www.giss.nasa.gov/tools/mars24/help/algorithm.html), worked examples A
  (2000-01-06 00:00:00 UTC, prime meridian) and B (2004-01-03 13:46:31 UTC, Spirit's planned
  site 184.702° W, 14.640° S), to the digits published there (5 decimals).
- marstime (test-only; a Python port of Mars24, Allison & McEwen 2000), compared within 0.05°
  on a spread of dates and sites. marstime's leap-second table ends in 2012 and its azimuth
  uses the latitude in radians without conversion, so it is fed our ΔtJ2000 and radians.
"""
from __future__ import annotations

import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from mie_core.ephemeris import sites as st
from mie_core.ephemeris import sun_mars as sm
from mie_core.errors import MieSkyError
from mie_core.ephemeris.time_scales import parse_utc

# --- Mars24 worked examples ---------------------------------------------------------------

# (field, published value, tolerance): half a unit in the last published digit; one unit
# where our value (computed with the page's own constants) sits just past the half unit.
EXAMPLE_A = [
    ("j2000_days", 4.500743, 5e-7),             # A-5 ΔtJ2000
    ("mean_anomaly_deg", 21.74558, 5e-6),       # B-1 M
    ("alpha_fms_deg", 272.74566, 5e-6),         # B-2 αFMS
    ("pbs_deg", 0.00142, 5e-6),                 # B-3 PBS
    ("equation_of_centre_deg", 4.44193, 5e-6),  # B-4 ν − M
    ("ls_deg", 277.18758, 1e-5),                # B-5 L_s (we get 277.1875894)
    ("eot_deg", -5.18774, 1e-5),                # C-1 EOT (we get −5.1877459)
    ("msd", 44795.99976, 5e-6),                 # C-2 MSD
    ("mtc_hours", 23.99425, 5e-6),              # C-2 MTC
    ("mars_year", 24.0, 0.0),
]
EXAMPLE_B = [
    ("j2000_days", 1463.07471, 5e-6),
    ("mean_anomaly_deg", 66.06858, 5e-6),
    ("alpha_fms_deg", 317.09457, 5e-6),
    ("pbs_deg", 0.01614, 5e-6),
    ("equation_of_centre_deg", 10.22959, 5e-6),
    ("ls_deg", 327.32416, 5e-6),
    ("eot_deg", -12.77553, 5e-6),
    ("mtc_hours", 13.16537, 5e-6),
    ("lmst_hours", 0.85190, 5e-6),              # C-3 at 184.702° W
    ("ltst_hours", 0.00020, 5e-6),              # C-4 at 184.702° W
]


@pytest.mark.parametrize("field,value,tol", EXAMPLE_A, ids=[r[0] for r in EXAMPLE_A])
def test_mars24_worked_example_a(field, value, tol):
    # Source: Mars24 algorithm page, worked example A (2000-01-06 00:00:00 UTC; TT − UTC
    # 64.184 s). Independent ports quote the same digits (e.g. MSD 44795.99976, L_s 277.18758).
    p = sm.mars_sun_position("2000-01-06T00:00:00", 0.0, 0.0)
    assert abs(float(getattr(p, field)) - value) <= tol, (field, float(getattr(p, field)))


def test_mars24_worked_example_a_times_of_day():
    # Mars24 page, example A: LMST 23:59:39, LTST 23:38:54 at the prime meridian.
    p = sm.mars_sun_position("2000-01-06T00:00:00", 0.0, 0.0)
    hms = lambda h: (int(h), int(h * 60 % 60), int(round(h * 3600 % 60)))  # noqa: E731
    assert hms(float(p.lmst_hours)) == (23, 59, 39)
    assert hms(float(p.ltst_hours)) == (23, 38, 54)
    # D-1 declination and D-2 distance by the page's formulas; a port's test suite quotes
    # −25.2282 for δs (to 1e-3), the page's D-2 formula gives r = 1.39358 AU.
    assert float(p.declination_deg) == pytest.approx(-25.2282, abs=1e-4)
    assert float(p.sun_distance_au) == pytest.approx(1.39358, abs=1e-5)


@pytest.mark.parametrize("field,value,tol", EXAMPLE_B, ids=[r[0] for r in EXAMPLE_B])
def test_mars24_worked_example_b(field, value, tol):
    # Source: Mars24 algorithm page, worked example B (2004-01-03 13:46:31 UTC, millis
    # 1073137591000; TT − UTC 64.184 s; 184.702° W = 175.298° E, Spirit's planned site).
    p = sm.mars_sun_position("2004-01-03T13:46:31", -14.640, 175.298)
    assert abs(float(getattr(p, field)) - value) <= tol, (field, float(getattr(p, field)))


# --- marstime, a spread of cases --------------------------------------------------------------

# (label, UTC, planetocentric lat, east lon)
CASES = [
    ("viking1-landing", "1976-07-20T11:53:06", 22.27, 312.05),
    ("pathfinder", "1997-07-04T16:56:55", 19.13, 326.78),
    ("leap-day-2000", "2000-02-29T12:00:00", -45.0, 10.0),
    ("leap-day-2024", "2024-02-29T00:00:00", 45.0, 200.0),
    ("dateline-180", "2010-05-01T00:00:00", 0.0, 180.0),
    ("dateline-minus-180", "2010-05-01T00:00:00", 0.0, -180.0),
    ("antimeridian-west", "2010-05-01T06:00:00", 30.0, 179.9),
    ("north-polar-summer", "2008-07-15T00:00:00", 85.0, 234.25),   # Ls ≈ 90: polar day
    ("south-polar-winter", "2008-07-15T12:00:00", -85.0, 0.0),     # polar night
    ("south-polar-summer", "2005-10-30T00:00:00", -80.0, 90.0),    # Ls ≈ 270
    ("north-pole", "2016-03-01T00:00:00", 90.0, 0.0),
    ("south-pole", "2016-03-01T00:00:00", -90.0, 0.0),
    ("curiosity", "2015-05-31T12:00:00", -4.5895, 137.4417),
    ("insight", "2019-06-01T03:00:00", 4.502, 135.623),
    ("perseverance", "2021-02-18T20:55:00", 18.4447, 77.4508),
    ("zhurong", "2022-01-01T00:00:00", 25.066, 109.925),
    ("future-2035", "2035-01-01T00:00:00", -30.0, 300.0),
    ("past-1955", "1955-04-11T12:00:00", 10.0, 45.0),
]


def _circ(a, b, period=360.0):
    return abs((a - b + period / 2) % period - period / 2)


@pytest.mark.parametrize("label,utc,lat,lon", CASES, ids=[c[0] for c in CASES])
def test_agrees_with_marstime(label, utc, lat, lon):
    mt = pytest.importorskip("marstime")
    p = sm.mars_sun_position(utc, lat, lon)
    d = float(p.j2000_days)
    lon_w = (360.0 - lon) % 360.0
    lat_g = float(sm.planetographic_latitude(lat))
    tol = 0.05  # degrees; hours: 0.05° of Mars rotation
    tol_h = tol / 15.0
    assert _circ(float(p.ls_deg), float(mt.Mars_Ls(d))) < tol
    assert abs(float(p.msd) - float(mt.Mars_Solar_Date(d))) < tol / 360.0
    assert _circ(float(p.mtc_hours), float(mt.Coordinated_Mars_Time(d)), 24) < tol_h
    assert _circ(float(p.lmst_hours), float(mt.Local_Mean_Solar_Time(lon_w, d)), 24) < tol_h
    assert _circ(float(p.ltst_hours), float(mt.Local_True_Solar_Time(lon_w, d)), 24) < tol_h
    assert _circ(float(p.subsolar_lon_west_deg), float(mt.subsolar_longitude(d))) < tol
    assert _circ(float(p.subsolar_lon_deg), (360.0 - float(mt.subsolar_longitude(d)))) < tol
    assert abs(float(p.declination_deg) - float(mt.solar_declination(mt.Mars_Ls(d)))) < tol
    assert abs(float(p.sun_distance_au) - float(mt.heliocentric_distance(d))) < 1e-4
    assert abs(float(p.eot_deg) - float(mt.equation_of_time(d))) < tol
    assert abs(float(p.zenith_deg) - float(mt.solar_zenith(lon_w, lat_g, d))) < tol
    if abs(lat) < 90:
        az = float(mt.solar_azimuth(lon_w, np.radians(lat_g), d))
        assert _circ(float(p.azimuth_deg), az) < tol


def test_polar_day_and_night_over_a_sol():
    # Near northern summer solstice (Ls ≈ 99, 2008-07-15): the sun never sets at 85° N and
    # never rises at 85° S during one sol.
    t0 = parse_utc("2008-07-15T00:00:00")
    t = t0 + np.linspace(0, 88775.244, 97)
    north = sm.mars_sun_position(t, 85.0, 0.0)
    south = sm.mars_sun_position(t, -85.0, 0.0)
    assert 80 < float(north.ls_deg[0]) < 110
    assert np.all(north.elevation_deg > 0) and np.all(south.elevation_deg < 0)


def test_vectorised_and_broadcast():
    t = parse_utc(np.arange("2020-01", "2022-01", dtype="datetime64[D]"))
    p = sm.mars_sun_position(t[:, None], np.array([-30.0, 0.0, 30.0]), 137.0)
    assert p.zenith_deg.shape == (t.size, 3) and p.ls_deg.shape == (t.size, 3)
    one = sm.mars_sun_position(t[10], 30.0, 137.0)
    assert float(one.zenith_deg) == pytest.approx(p.zenith_deg[10, 2], abs=1e-10)
    v = p.direction_enu()
    assert v.shape == (t.size, 3, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1.0)


def test_subsolar_point_has_the_sun_overhead_at_noon():
    p = sm.mars_sun_position("2021-06-01T00:00:00", 0.0, 0.0)
    sub = sm.mars_sun_position("2021-06-01T00:00:00", float(p.declination_deg),
                               float(p.subsolar_lon_deg))
    # the sub-solar point: declination is planetographic, our input planetocentric
    assert float(sub.zenith_deg) < 0.35
    assert _circ(float(sub.ltst_hours), 12.0, 24) < 1e-9


def test_planetographic_latitude():
    # Mars24 / IAU 2000 ellipsoid: equal at 0 and ±90, up to ~0.34° apart in between.
    g = sm.planetographic_latitude(np.array([-90.0, 0.0, 45.0, 90.0]))
    np.testing.assert_allclose(g[[0, 1, 3]], [-90.0, 0.0, 90.0], atol=1e-12)
    diff = sm.planetographic_latitude(np.linspace(-90, 90, 721)) - np.linspace(-90, 90, 721)
    assert 0.33 < np.max(diff) < 0.35


def test_utc_from_msd_roundtrip():
    t = parse_utc(np.array(["1976-07-20T11:53:06", "2000-01-06T00:00:00", "2030-01-01T00:00"],
                           dtype="datetime64[s]"))
    back = sm.utc_from_msd(sm.mars_time(t).msd)
    np.testing.assert_allclose(back, t, atol=1e-3)


# --- mission sols -------------------------------------------------------------------------

def test_spirit_sol_1_began_at_mars24_example_b():
    # Mars24 example B: LTST 00:00:00 at Spirit's planned site, 2004-01-03 13:46:31 UTC,
    # the start of Spirit's sol 1 (the landing sol, 2004-01-04).
    t = float(sm.utc_from_mission_sol("Spirit", 1, 0.0))
    assert abs(t - float(parse_utc("2004-01-03T13:46:31"))) < 2.0


def test_viking_1_landed_on_msd_36455():
    # Wikipedia "Timekeeping on Mars": Viking 1 landed on MSD 36455.
    assert int(np.floor(float(sm.mars_time("1976-07-20T11:53:06").msd))) == 36455


@pytest.mark.parametrize("mission", st.missions_with_sol_epochs())
def test_mission_sol_roundtrip(mission):
    site = st.get_site(mission, body="mars")
    sols = np.array([site.landing_sol, site.landing_sol + 1, 1000])
    for ltst in (0.25, 12.0, 17.5, 23.75):
        t = sm.utc_from_mission_sol(mission, sols, ltst)
        p = sm.mars_sun_position(t, site.latitude_deg, site.sol_clock_lon_east_deg)
        np.testing.assert_allclose(p.ltst_hours, ltst, atol=1e-6)
        assert np.all(np.diff(t) > 0)
    # the landing instant falls in the landing sol: its LTST on that sol is the landing's
    land = sm.mars_sun_position(site.landing_utc, site.latitude_deg, site.sol_clock_lon_east_deg)
    t = float(sm.utc_from_mission_sol(mission, site.landing_sol, float(land.ltst_hours)))
    assert abs(t - float(parse_utc(site.landing_utc))) < 5.0


def test_curiosity_sol_1000_at_1730():
    t = float(sm.utc_from_mission_sol("curiosity", 1000, 17.5))
    p = sm.mars_sun_position(t, -4.5895, 137.4417)
    assert float(p.ltst_hours) == pytest.approx(17.5, abs=1e-6)
    # sol 1000 fell on 2015-05-30/31 (UTC); the late afternoon sun is low in the west
    assert float(parse_utc("2015-05-30")) < t < float(parse_utc("2015-06-01"))
    assert 0 < float(p.elevation_deg) < 20 and 240 < float(p.azimuth_deg) < 300


def test_sol_errors():
    with pytest.raises(MieSkyError, match="sol 0 is before Spirit's landing on sol 1"):
        sm.utc_from_mission_sol("Spirit", 0, 12.0)
    with pytest.raises(MieSkyError, match="sol -5"):
        sm.utc_from_mission_sol("Curiosity", -5, 12.0)
    with pytest.raises(MieSkyError, match="Zhurong.*no published sol epoch"):
        sm.utc_from_mission_sol("Zhurong", 10, 12.0)
    with pytest.raises(MieSkyError, match="unknown site 'Beagle 3'"):
        sm.utc_from_mission_sol("Beagle 3", 10, 12.0)
    with pytest.raises(MieSkyError, match="LTST 24"):
        sm.utc_from_mission_sol("Curiosity", 10, 24.0)


def test_bad_site_values():
    with pytest.raises(MieSkyError, match="latitude 91"):
        sm.mars_sun_position("2020-01-01T00:00", 91.0, 0.0)
    with pytest.raises(MieSkyError, match="longitude 361"):
        sm.mars_sun_position("2020-01-01T00:00", 0.0, 361.0)
    with pytest.raises(MieSkyError, match="ISO 8601"):
        sm.mars_sun_position("2020-02-30T00:00", 0.0, 0.0)


# --- CLI ------------------------------------------------------------------------------------

def _cli(argv):
    from mie_core.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(argv)
    return rc, json.loads(buf.getvalue()) if rc == 0 else None


def test_cli_mars_utc_example_a():
    rc, d = _cli(["sun", "--body", "mars", "--utc", "2000-01-06T00:00:00", "--lat", "0",
                  "--lon", "0", "--json"])
    assert rc == 0
    for key in ("zenith_deg", "azimuth_deg", "elevation_deg", "ls_deg", "msd", "mtc_hours",
                "lmst_hours", "ltst_hours", "declination_deg", "subsolar_lon_deg",
                "sun_distance_au"):
        assert isinstance(d[key], float), key
    assert d["ls_deg"] == pytest.approx(277.18758, abs=1e-5)
    assert d["msd"] == pytest.approx(44795.99976, abs=5e-6)
    assert d["mtc_hours"] == pytest.approx(23.99425, abs=5e-6)


def test_cli_mars_mission_sol():
    rc, d = _cli(["sun", "--body", "mars", "--sol", "1000", "--ltst", "17:30", "--mission",
                  "Curiosity", "--json"])
    assert rc == 0 and d["mission"] == "Curiosity" and d["sol"] == 1000
    assert d["ltst_hours"] == pytest.approx(17.5, abs=1e-6)
    rc, d2 = _cli(["sun", "--site", "gale", "--sol", "1000", "--ltst", "17:30:00", "--json"])
    assert d2["utc"] == d["utc"]


def test_cli_mars_errors(capsys):
    from mie_core.cli import main

    assert main(["sun", "--body", "mars", "--sol", "0", "--ltst", "12:00", "--mission",
                 "Opportunity", "--json"]) == 2
    assert "sol 0 is before Opportunity's landing" in capsys.readouterr().err
    assert main(["sun", "--body", "mars", "--sol", "3", "--ltst", "25:00", "--mission",
                 "InSight"]) == 2
    assert "25:00" in capsys.readouterr().err
    assert main(["sun", "--body", "mars", "--sol", "3", "--mission", "InSight"]) == 2
    assert "--ltst" in capsys.readouterr().err
