"""Tests of mie_core.ephemeris.sun_earth (NREL SPA) and of the Earth side of ``python -m mie_core sun``.

References:
- Reda & Andreas (2008), NREL/TP-560-34302, Table A5.1 (the report's worked example:
  2003-10-17 12:30:30 local time, UTC−7, Golden CO) — pinned to the digits published there.
- pvlib.solarposition.get_solarposition(method='nrel_numpy') (pvlib ≥ 0.11, an independent
  implementation of the same SPA), test-only: agreement within 0.01° on a spread of cases.
- IANA time-zone rules through the standard library's zoneinfo (tzdata).
"""
from __future__ import annotations

import datetime as dt
import io
import json
from contextlib import redirect_stdout

import numpy as np
import pytest

from mie_core.ephemeris import sun_earth as se
from mie_core.ephemeris import time_scales as ts
from mie_core.errors import MieSkyError

# --- the report's worked example -----------------------------------------------------------

EXAMPLE = dict(latitude_deg=39.742476, longitude_deg=-105.1786, elevation_m=1830.14,
               pressure_pa=82000.0, temperature_k=284.15, delta_t_s=67.0,
               slope_deg=30.0, azimuth_rotation_deg=-10.0)


@pytest.fixture(scope="module")
def example():
    return se.sun_position("2003-10-17T12:30:30", tz=-7, **EXAMPLE)


# Reda & Andreas (2008) Table A5.1: name, published value, tolerance (half a unit in the
# last published digit, or the digits where the report's own rounding is coarser).
TABLE_A51 = [
    ("jd", 2452930.312847, 5e-7),
    ("L", 24.0182616917, 5e-10),
    ("B", -0.0001011219, 5e-11),
    ("R", 0.9965422974, 5e-11),
    ("theta", 204.0182616917, 5e-10),
    ("beta", 0.0001011219, 5e-11),
    ("delta_psi", -0.00399840, 5e-9),
    ("delta_epsilon", 0.00166657, 5e-9),
    ("epsilon", 23.440465, 5e-7),
    ("lamda", 204.0085519281, 5e-10),
    ("alpha", 202.22741, 5e-6),
    ("delta", -9.31434, 5e-6),
    ("H", 11.105900, 5e-6),
    ("xi", 0.002451, 5e-7),
    ("delta_alpha", -0.000369, 5e-7),
    ("alpha_prime", 202.22704, 5e-6),
    ("delta_prime", -9.316179, 5e-7),
    ("H_prime", 11.10629, 5e-5),
    ("e0", 39.872046, 5e-7),
    ("delta_e", 0.016332, 5e-7),
    ("e", 39.888378, 5e-7),
    ("theta_zenith", 50.11162, 5e-6),
    ("Gamma", 14.34024, 5e-6),
    ("Phi", 194.34024, 5e-6),
    ("I", 25.18700, 5e-6),
]


@pytest.mark.parametrize("name,value,tol", TABLE_A51, ids=[r[0] for r in TABLE_A51])
def test_reda_andreas_table_a51(example, name, value, tol):
    # Source: Reda & Andreas (2008) NREL/TP-560-34302, Table A5.1; tolerance half a unit
    # of the last published digit (H' is published to 5 decimals but differs by 2e-5 from
    # the report's own α' and H − Δα; pvlib's test suite holds it to 4 decimals too).
    got = float(example.intermediates[name])
    assert abs(got - value) <= tol, (name, got, value)



# --- Table A5.1 step by step: each per-section function of sun_earth on its own ---------------

# (section, step function, its arguments by intermediate name, the name of a plain-array
# result); the named-tuple results give their fields' names.
SPA_STEPS = [
    ("3.1", se.julian_times, ("unix_s", "delta_t_s"), None),
    ("3.2", se.heliocentric_position, ("jme",), None),
    ("3.3", se.geocentric_position, ("L", "B"), None),
    ("3.4", se.nutation, ("jce",), None),
    ("3.5", se.true_obliquity, ("jme", "delta_epsilon"), None),
    ("3.6", se.aberration_correction, ("R",), "delta_tau"),
    ("3.7", se.apparent_sun_longitude, ("theta", "delta_psi", "delta_tau"), "lamda"),
    ("3.8", se.apparent_sidereal_time, ("jd", "jc", "delta_psi", "epsilon"), None),
    ("3.9-3.10", se.geocentric_sun_coordinates, ("lamda", "epsilon", "beta"), None),
    ("3.11", se.local_hour_angle, ("nu", "longitude_deg", "alpha"), "H"),
    ("3.12-3.13", se.topocentric_sun_coordinates,
     ("R", "latitude_deg", "elevation_m", "H", "alpha", "delta"), None),
    ("3.14-e0", se.topocentric_elevation_angle,
     ("latitude_deg", "delta_prime_rad", "H_prime"), "e0"),
    ("3.14-refraction", se.refraction_correction,
     ("e0", "pressure_pa", "temperature_k"), "delta_e"),
    ("3.14-zenith", se.topocentric_zenith_angle, ("e0", "delta_e"), None),
    ("3.15", se.topocentric_azimuth_angle, ("latitude_deg", "delta_prime_rad", "H_prime"), None),
    ("3.16", se.incidence_angle,
     ("theta_zenith", "Gamma", "slope_deg", "azimuth_rotation_deg"), "I"),
    ("A.1", se.equation_of_time, ("jme", "alpha", "delta_psi", "epsilon"), None),
]
PUBLISHED = {name: (value, tol) for name, value, tol in TABLE_A51}


def _example_inputs():
    return dict(unix_s=ts.local_to_utc("2003-10-17T12:30:30", -7),
                **{k: v for k, v in EXAMPLE.items()})


def _run_step(fn, argnames, result_name, values):
    out = fn(*(values[a] for a in argnames))
    return out._asdict() if hasattr(out, "_asdict") else {result_name: out}


@pytest.fixture(scope="module")
def chained_steps():
    """Every intermediate, each step called by itself on the previous steps' results."""
    values = _example_inputs()
    for _, fn, argnames, result_name in SPA_STEPS:
        values.update(_run_step(fn, argnames, result_name, values))
    return values


def test_table_a51_steps_cover_the_table(chained_steps):
    assert {name for name, _, _ in TABLE_A51} <= set(chained_steps)


@pytest.mark.parametrize("section,fn,argnames,result_name", SPA_STEPS,
                         ids=[s[0] for s in SPA_STEPS])
def test_table_a51_step_by_step(chained_steps, example, section, fn, argnames, result_name):
    # Source: Reda & Andreas (2008) NREL/TP-560-34302, Table A5.1, as above. Each step's
    # outputs on the previous steps' outputs; spa is this chain and nothing else (its
    # intermediates are the steps' results, bit for bit).
    outputs = _run_step(fn, argnames, result_name, chained_steps)
    for name, got in outputs.items():
        if name in PUBLISHED:
            value, tol = PUBLISHED[name]
            assert abs(float(got) - value) <= tol, (section, name, float(got), value)
        if name in example.intermediates:
            assert float(got) == float(example.intermediates[name]), (section, name)


def _published_inputs(argnames, chained):
    """The step's inputs: the published value where Table A5.1 gives one (δ′ also in
    radians), else ours; and the published rounding of each."""
    values, tols = {}, {}
    for a in argnames:
        key = "delta_prime" if a == "delta_prime_rad" else a
        if key in PUBLISHED:
            value, tol = PUBLISHED[key]
            if a == "delta_prime_rad":
                value, tol = np.radians(value), np.radians(tol)
            values[a], tols[a] = value, tol
        else:
            values[a] = chained[a]
    return values, tols


# The table publishes none of the outputs of 3.6 (Δτ), 3.8 (ν0, ν) and A.1 (M, E); 3.1's input
# is the clock time, not a table value.
STEPS_WITH_PUBLISHED_OUTPUTS = [s for s in SPA_STEPS if s[0] not in ("3.1", "3.6", "3.8", "A.1")]


@pytest.mark.parametrize("section,fn,argnames,result_name", STEPS_WITH_PUBLISHED_OUTPUTS,
                         ids=[s[0] for s in STEPS_WITH_PUBLISHED_OUTPUTS])
def test_table_a51_each_step_from_published_inputs(chained_steps, section, fn, argnames,
                                                   result_name):
    # Source: Reda & Andreas (2008) Table A5.1. Each step alone, fed the table's own values
    # of its inputs, gives the table's values of its outputs, within half a unit of the last
    # published digit plus what the rounding of the published inputs moves them (first
    # order: each input moved by its own half unit, the moves added).
    values, tols = _published_inputs(argnames, chained_steps)
    outputs = _run_step(fn, argnames, result_name, values)
    slack = {name: 0.0 for name in outputs}
    for a, tol in tols.items():
        moves = [_run_step(fn, argnames, result_name, dict(values, **{a: values[a] + d}))
                 for d in (-tol, tol)]
        for name in outputs:
            slack[name] += max(abs(float(m[name]) - float(outputs[name])) for m in moves)
    checked = 0
    for name, got in outputs.items():
        if name in PUBLISHED:
            value, tol = PUBLISHED[name]
            assert abs(float(got) - value) <= tol + slack[name], (section, name, slack[name])
            checked += 1
    assert checked


def test_example_public_fields(example):
    # Source: Reda & Andreas (2008) Table A5.1 (zenith 50.11162, azimuth 194.34024,
    # incidence 25.18700); spa_tester.c output quotes 50.111622, 194.340241, 25.187000.
    assert float(example.zenith_deg) == pytest.approx(50.111622, abs=1e-6)
    assert float(example.azimuth_deg) == pytest.approx(194.340241, abs=1e-6)
    assert float(example.incidence_deg) == pytest.approx(25.187000, abs=1e-6)
    assert float(example.elevation_deg) == pytest.approx(90 - 50.111622, abs=1e-6)
    # equation of time, NREL spa_tester.c output: 14.641503 minutes
    assert float(example.equation_of_time_min) == pytest.approx(14.641503, abs=2e-5)


def test_example_same_from_utc_text_and_datetime():
    a = se.sun_position("2003-10-17T19:30:30Z", **EXAMPLE)
    b = se.sun_position(dt.datetime(2003, 10, 17, 19, 30, 30), **EXAMPLE)
    c = se.sun_position("2003-10-17T12:30:30-07:00", **EXAMPLE)
    d = se.sun_position("2003-10-17T12:30:30", tz="-07:00", **EXAMPLE)
    for p in (b, c, d):
        assert float(p.zenith_deg) == float(a.zenith_deg)
        assert float(p.azimuth_deg) == float(a.azimuth_deg)


# --- pvlib, a spread of cases ----------------------------------------------------------------

# (label, UTC, lat, lon, elevation m)
CASES = [
    ("golden-example", "2003-10-17T19:30:30", 39.742476, -105.1786, 1830.14),
    ("tromso-midnight-sun", "2024-06-20T22:00:00", 69.6496, 18.956, 10.0),
    ("tromso-polar-night-noon", "2024-12-21T11:00:00", 69.6496, 18.956, 10.0),
    ("north-pole-june", "2021-06-21T12:00:00", 90.0, 0.0, 0.0),
    ("south-pole-december", "2021-12-21T06:00:00", -90.0, 0.0, 2835.0),
    ("south-pole-winter", "2021-06-21T06:00:00", -90.0, 0.0, 2835.0),
    ("leap-day-2024", "2024-02-29T12:00:00", 48.8566, 2.3522, 35.0),
    ("leap-day-2000", "2000-02-29T23:59:59", -33.8688, 151.2093, 58.0),
    ("leap-day-1972", "1972-02-29T06:00:00", 35.6762, 139.6503, 40.0),
    ("dateline-east", "2019-03-01T00:00:00", -16.5, 179.999, 5.0),
    ("dateline-west", "2019-03-01T00:00:00", -16.5, -179.999, 5.0),
    ("apia", "2011-12-31T00:30:00", -13.8333, -171.7667, 2.0),
    ("sydney-summer", "2023-01-15T02:00:00", -33.8688, 151.2093, 58.0),
    ("cape-town", "1999-07-01T10:00:00", -33.9249, 18.4241, 20.0),
    ("quito-equinox", "2025-03-20T17:00:00", -0.1807, -78.4678, 2850.0),
    ("everest", "2020-05-27T04:00:00", 27.9881, 86.925, 8848.86),
    ("denver-dst-start", "2024-03-10T09:00:00", 39.7392, -104.9903, 1609.0),
    ("berlin-dst-end", "2024-10-27T00:30:00", 52.52, 13.405, 34.0),
    ("berlin-dst-end-2", "2024-10-27T01:30:00", 52.52, 13.405, 34.0),
    ("year-1950", "1950-01-01T12:00:00", 51.4769, -0.0005, 46.0),
    ("year-1975", "1975-07-15T15:00:00", 40.7128, -74.006, 10.0),
    ("year-2050", "2050-06-21T12:00:00", 23.44, 0.0, 0.0),
    ("year-2100", "2100-12-31T23:00:00", -45.0, 170.0, 100.0),
    ("sunrise-horizon", "2024-03-20T06:07:00", 0.0, 0.0, 0.0),
    ("below-horizon-cutoff", "2024-03-20T18:12:00", 0.0, 0.0, 0.0),
]


def _pvlib(times_utc, lat, lon, elev, pressure_pa, temperature_c, delta_t):
    pvlib_sp = pytest.importorskip("pvlib.solarposition")
    import pandas as pd

    idx = pd.DatetimeIndex(np.atleast_1d(np.asarray(times_utc, dtype="datetime64[ns]")),
                           tz="UTC")
    return pvlib_sp.get_solarposition(idx, lat, lon, altitude=elev, pressure=pressure_pa,
                                      method="nrel_numpy", temperature=temperature_c,
                                      delta_t=delta_t)


def _azdiff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("label,utc,lat,lon,elev", CASES, ids=[c[0] for c in CASES])
def test_agrees_with_pvlib(label, utc, lat, lon, elev):
    # Reference: pvlib get_solarposition(method='nrel_numpy'); same ΔT, pressure and
    # temperature given to both (the standard atmosphere at the elevation).
    t = ts.parse_utc(utc)
    dtt = float(ts.delta_t_seconds(t))
    p_pa = float(se.standard_pressure_pa(elev))
    t_k = float(se.standard_temperature_k(elev))
    ours = se.spa(t, lat, lon, elev, p_pa, t_k, dtt)
    ref = _pvlib([np.datetime64(utc)], lat, lon, elev, p_pa, t_k - 273.15, dtt)
    assert abs(float(ours.zenith_deg) - ref["apparent_zenith"].iloc[0]) < 0.01
    assert abs(float(ours.zenith_geometric_deg) - ref["zenith"].iloc[0]) < 0.01
    assert abs(float(ours.elevation_deg) - ref["apparent_elevation"].iloc[0]) < 0.01
    if abs(lat) < 90:  # at the poles azimuth degenerates to the hour angle's sign convention
        assert _azdiff(float(ours.azimuth_deg), ref["azimuth"].iloc[0]) < 0.01


def test_polar_day_and_night_whole_day():
    # Tromsø: midnight sun on 21 June (above the horizon all day), polar night on 21 December
    # (below all day); hourly, against pvlib.
    lat, lon = 69.6496, 18.956
    for day, sign in (("2024-06-21", 1), ("2024-12-21", -1)):
        times = np.datetime64(day + "T00:00") + np.arange(24) * np.timedelta64(1, "h")
        ours = se.spa(ts.parse_utc(times), lat, lon, 10.0, 101325.0, 283.15, 69.0)
        assert np.all(sign * ours.elevation_deg > 0)
        ref = _pvlib(times, lat, lon, 10.0, 101325.0, 10.0, 69.0)
        assert np.max(np.abs(ours.zenith_deg - ref["apparent_zenith"].values)) < 0.01
        assert np.max(_azdiff(ours.azimuth_deg, ref["azimuth"].values)) < 0.01


def test_hourly_year_vectorised_against_pvlib():
    # 8760 hourly positions at Golden, 2023, against pvlib; also checks the broadcasting.
    times = np.datetime64("2023-01-01T00:00") + np.arange(8760) * np.timedelta64(1, "h")
    ours = se.spa(ts.parse_utc(times), 39.742476, -105.1786, 1830.14, 82000.0, 284.15, 69.2)
    ref = _pvlib(times, 39.742476, -105.1786, 1830.14, 82000.0, 11.0, 69.2)
    assert ours.zenith_deg.shape == (8760,)
    assert np.max(np.abs(ours.zenith_deg - ref["apparent_zenith"].values)) < 0.01
    assert np.max(_azdiff(ours.azimuth_deg, ref["azimuth"].values)) < 0.01


def test_broadcasting_times_by_sites():
    times = ts.parse_utc(np.array(["2024-06-21T12:00", "2024-12-21T12:00"],
                                  dtype="datetime64[s]"))[:, None]
    lats = np.array([-60.0, 0.0, 60.0])
    p = se.spa(times, lats, 0.0)
    assert p.zenith_deg.shape == (2, 3)
    one = se.spa(times[1, 0], 60.0, 0.0)
    assert float(one.zenith_deg) == pytest.approx(p.zenith_deg[1, 2], abs=1e-12)


# --- ΔT -------------------------------------------------------------------------------------

def test_delta_t_matches_pvlib_polynomials_before_1972():
    # pvlib.spa.calculate_deltat implements the same Espenak & Meeus polynomials.
    spa = pytest.importorskip("pvlib.spa")
    for year in (1950, 1955, 1960, 1965, 1971):
        t = ts.parse_utc(f"{year}-07-01T00:00:00")
        ref = float(spa.calculate_deltat(np.array(year), np.array(7)))
        assert float(ts.delta_t_seconds(t)) == pytest.approx(ref, abs=0.05)


@pytest.mark.parametrize("utc,observed", [
    # Observed ΔT, IERS / USNO (Astronomical Almanac tables), seconds.
    ("1950-01-01", 29.15), ("1970-01-01", 40.18), ("1980-01-01", 50.54),
    ("1990-01-01", 56.86), ("2000-01-01", 63.83), ("2010-01-01", 66.07),
    ("2020-01-01", 69.36),
])
def test_delta_t_near_observed(utc, observed):
    assert float(ts.delta_t_seconds(ts.parse_utc(utc))) == pytest.approx(observed, abs=1.0)


def test_delta_t_covers_1950_to_2100_smoothly():
    t = ts.parse_utc(np.arange("1950-01", "2101-01", dtype="datetime64[M]"))
    d = ts.delta_t_seconds(t)
    assert np.all(np.isfinite(d))
    assert np.all((d > 25) & (d < 300))
    assert np.max(np.abs(np.diff(d))) < 1.5  # no jumps larger than a leap second


def test_tt_minus_utc_leap_seconds():
    assert float(ts.tt_minus_utc_seconds(ts.parse_utc("2000-01-06T00:00"))) == 64.184
    assert float(ts.tt_minus_utc_seconds(ts.parse_utc("2016-12-31T23:59:59"))) == 68.184
    assert float(ts.tt_minus_utc_seconds(ts.parse_utc("2017-01-01T00:00:00"))) == 69.184


# --- time zones and daylight saving time ----------------------------------------------------

def _utc(unix):
    return dt.datetime.fromtimestamp(float(unix), tz=dt.timezone.utc).replace(tzinfo=None)


def test_fixed_offsets():
    assert _utc(ts.local_to_utc("2003-10-17T12:30:30", -7)) == dt.datetime(2003, 10, 17, 19, 30, 30)
    assert _utc(ts.local_to_utc("2024-01-01T05:30", "+05:30")) == dt.datetime(2024, 1, 1, 0, 0)
    assert _utc(ts.local_to_utc("2024-01-01T00:00", "UTC")) == dt.datetime(2024, 1, 1)
    assert _utc(ts.local_to_utc("2024-01-01T01:00", "UTC+1")) == dt.datetime(2024, 1, 1)


def test_iana_zones_with_dst():
    # zoneinfo rules: Denver MST −7 / MDT −6; Sydney AEDT +11 in January; Berlin CEST +2.
    assert _utc(ts.local_to_utc("2024-01-15T12:00", "America/Denver")) == dt.datetime(2024, 1, 15, 19)
    assert _utc(ts.local_to_utc("2024-07-15T12:00", "America/Denver")) == dt.datetime(2024, 7, 15, 18)
    assert _utc(ts.local_to_utc("2024-01-15T12:00", "Australia/Sydney")) == dt.datetime(2024, 1, 15, 1)
    assert _utc(ts.local_to_utc("2024-10-06T17:40", "Europe/Berlin")) == dt.datetime(2024, 10, 6, 15, 40)


def test_dst_gap_and_repeated_hour():
    # 2024-03-31 02:30 does not exist in Berlin; 2024-10-27 02:30 happens twice.
    with pytest.raises(MieSkyError, match="does not exist"):
        ts.local_to_utc("2024-03-31T02:30", "Europe/Berlin")
    assert _utc(ts.local_to_utc("2024-10-27T02:30", "Europe/Berlin")) == dt.datetime(2024, 10, 27, 0, 30)
    assert _utc(ts.local_to_utc("2024-10-27T02:30", "Europe/Berlin", fold=1)) == dt.datetime(2024, 10, 27, 1, 30)
    # America/Denver spring forward 2024-03-10 02:00 → 03:00
    with pytest.raises(MieSkyError, match="2024-03-10T02:30"):
        ts.local_to_utc("2024-03-10T02:30", "America/Denver")
    a = ts.local_to_utc("2024-03-10T01:59", "America/Denver")
    b = ts.local_to_utc("2024-03-10T03:00", "America/Denver")
    assert b - a == 60.0


def test_samoa_skipped_its_day_on_the_dateline():
    # Samoa moved across the date line: 2011-12-30 never happened in Apia (zoneinfo).
    with pytest.raises(MieSkyError, match="does not exist"):
        ts.local_to_utc("2011-12-30T12:00", "Pacific/Apia")
    a = ts.local_to_utc("2011-12-29T23:00", "Pacific/Apia")
    b = ts.local_to_utc("2011-12-31T00:00", "Pacific/Apia")
    assert b - a == 3600.0


def test_local_time_sun_position_across_dst_matches_utc():
    # The same instant given as Denver local time (with DST) and as UTC gives the same sun.
    local = se.sun_position(["2024-03-10T01:30", "2024-03-10T03:30"], 39.74, -104.99,
                            tz="America/Denver")
    utc = se.sun_position(["2024-03-10T08:30", "2024-03-10T09:30"], 39.74, -104.99)
    np.testing.assert_array_equal(local.zenith_deg, utc.zenith_deg)


def test_vectorised_local_times_with_iana_zone():
    local = np.datetime64("2024-01-01T00:00") + np.arange(24 * 366) * np.timedelta64(1, "h")
    local = local[local != np.datetime64("2024-03-31T02:00")]  # the Berlin spring gap
    t = ts.local_to_utc(local, "Europe/Berlin")
    assert t.shape == local.shape
    assert np.all(np.diff(t) > 0)


# --- refraction defaults --------------------------------------------------------------------

def test_default_atmosphere_from_elevation():
    assert float(se.standard_pressure_pa(0.0)) == pytest.approx(101325.0)
    assert float(se.standard_pressure_pa(1830.14)) == pytest.approx(81340, rel=2e-3)
    assert float(se.standard_temperature_k(1830.14)) == pytest.approx(276.25, abs=0.01)
    # defaults used when pressure/temperature are not given: refraction close to 820 mbar/11 °C
    p = se.spa(ts.parse_utc("2003-10-17T19:30:30"), 39.742476, -105.1786, 1830.14,
               delta_t_s=67.0)
    assert float(p.refraction_deg) == pytest.approx(0.016332, abs=5e-4)
    sea = se.spa(ts.parse_utc("2003-10-17T19:30:30"), 39.742476, -105.1786, 0.0, delta_t_s=67.0)
    assert float(sea.refraction_deg) > float(p.refraction_deg)


def test_no_refraction_below_cutoff():
    # SPA applies refraction only while the geometric elevation is above −0.8334°.
    p = se.spa(ts.parse_utc("2024-12-21T11:00"), 80.0, 0.0)
    assert float(p.refraction_deg) == 0.0
    assert float(p.zenith_deg) == float(p.zenith_geometric_deg)


# --- direction vector -----------------------------------------------------------------------

def test_sun_direction_enu():
    np.testing.assert_allclose(se.sun_direction_enu(0.0, 123.0), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(se.sun_direction_enu(90.0, 90.0), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(se.sun_direction_enu(90.0, 180.0), [0, -1, 0], atol=1e-15)
    v = se.sun_direction_enu(np.array([10.0, 50.0, 120.0]), np.array([0.0, 200.0, 359.0]))
    assert v.shape == (3, 3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=-1), 1.0)
    assert se.sun_direction_enu(45.0, 45.0).shape == (3,)


# --- bad input ------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs,match", [
    (dict(latitude_deg=91.0), "latitude 91"),
    (dict(latitude_deg=-90.5), "latitude -90.5"),
    (dict(longitude_deg=400.0), "longitude 400"),
    (dict(elevation_m=-20000.0), "elevation -20000"),
    (dict(pressure_pa=-5.0), "pressure -5"),
    (dict(temperature_k=0.0), "temperature 0"),
])
def test_bad_site_values(kwargs, match):
    args = dict(latitude_deg=10.0, longitude_deg=10.0)
    args.update(kwargs)
    lat, lon = args.pop("latitude_deg"), args.pop("longitude_deg")
    with pytest.raises(MieSkyError, match=match):
        se.spa(0.0, lat, lon, **args)


@pytest.mark.parametrize("tz", ["Mars/Olympus_Mons", "+25:00", "", "Europe/Berlinn"])
def test_unknown_time_zone(tz):
    with pytest.raises(MieSkyError, match="time zone|offset"):
        ts.local_to_utc("2024-01-01T00:00", tz)


@pytest.mark.parametrize("text", ["2024-13-01T00:00", "yesterday", "2024-02-30T12:00",
                                  "2023-02-29"])
def test_malformed_times(text):
    with pytest.raises(MieSkyError, match="ISO 8601"):
        ts.parse_utc(text)


# --- CLI ------------------------------------------------------------------------------------

def _cli(argv):
    from mie_core.cli import main

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(argv)
    return rc, buf.getvalue()


def test_cli_earth_example():
    rc, out = _cli(["sun", "--body", "earth", "--utc", "2003-10-17T19:30:30", "--lat",
                    "39.742476", "--lon", "-105.1786", "--elevation", "1830.14", "--pressure",
                    "82000", "--temperature", "284.15", "--delta-t", "67", "--json"])
    assert rc == 0
    d = json.loads(out)
    assert d["zenith_deg"] == pytest.approx(50.11162, abs=5e-6)
    assert d["azimuth_deg"] == pytest.approx(194.34024, abs=5e-6)
    assert d["elevation_deg"] == pytest.approx(90 - 50.11162, abs=5e-6)


def test_cli_site_local_time():
    rc, out = _cli(["sun", "--site", "Brocken", "--time", "2024-10-06T17:40", "--json"])
    d = json.loads(out)
    assert rc == 0 and d["utc"] == "2024-10-06T15:40:00.000Z" and d["body"] == "earth"
    assert 0 < d["elevation_deg"] < 15 and 180 < d["azimuth_deg"] < 270


def test_cli_bad_input_is_one_line(capsys):
    from mie_core.cli import main

    assert main(["sun", "--lat", "91", "--lon", "0", "--utc", "2020-01-01T00:00"]) == 2
    err = capsys.readouterr().err
    assert "latitude 91" in err and "Traceback" not in err
    assert main(["sun", "--site", "Atlantis", "--utc", "2020-01-01T00:00"]) == 2
    assert "Atlantis" in capsys.readouterr().err
    assert main(["sun", "--lat", "1", "--lon", "1", "--time", "2020-01-01T00:00",
                 "--tz", "Nowhere/Land"]) == 2
    assert "Nowhere/Land" in capsys.readouterr().err
