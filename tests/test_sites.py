"""Tests of mie_core.ephemeris.sites and presets/sites.toml.

References: the landing-site list required by issue 6 (Viking 1 and 2, Pathfinder, Spirit,
Opportunity, Phoenix, Curiosity, InSight, Perseverance, Zhurong); IANA zone names checked with
the standard library's zoneinfo.
"""
from __future__ import annotations

import zoneinfo

import pytest

from mie_core.ephemeris import sites as st
from mie_core.errors import MieSkyError, PresetError

LANDERS = ["Viking 1", "Viking 2", "Pathfinder", "Spirit", "Opportunity", "Phoenix",
           "Curiosity", "InSight", "Perseverance", "Zhurong"]


def test_all_required_mars_landing_sites_present_with_sources():
    names = st.site_names("mars")
    for lander in LANDERS:
        assert lander in names
        site = st.get_site(lander, body="mars")
        assert site.source.strip() and site.body == "mars"
        assert -90 <= site.latitude_deg <= 90 and -180 <= site.longitude_deg <= 360


def test_earth_sites_have_valid_time_zones_and_sources():
    earth = st.load_sites()["earth"]
    assert len(earth) >= 5
    for site in earth:
        assert site.source.strip()
        zoneinfo.ZoneInfo(site.tz)  # raises if the name is not an IANA zone
        assert site.elevation_m is not None


def test_mission_sol_epochs():
    missions = st.missions_with_sol_epochs()
    assert {"Viking 1", "Viking 2", "Pathfinder", "Spirit", "Opportunity", "Phoenix",
            "Curiosity", "InSight", "Perseverance"} <= set(missions)
    assert "Zhurong" not in missions  # no published epoch
    for m in missions:
        site = st.get_site(m)
        assert site.sol_clock in ("LMST", "LTST") and site.sol_source
    assert st.get_site("Spirit").sol_clock_lon_east_deg == pytest.approx(175.298)
    assert st.get_site("Curiosity").sol_clock_lon_east_deg == st.get_site("Curiosity").longitude_deg


@pytest.mark.parametrize("alias,name", [("gale", "Curiosity"), ("MSL", "Curiosity"),
                                        ("mer-a", "Spirit"), ("MER_B", "Opportunity"),
                                        ("jezero crater", "Perseverance"), ("golden", "Golden (NREL SRRL)"),
                                        ("tromso", "Tromsø"), ("BROCKEN", "Brocken")])
def test_lookup_by_alias_case_and_punctuation(alias, name):
    assert st.get_site(alias).name == name


def test_unknown_site_names_the_value_and_the_choices():
    with pytest.raises(MieSkyError, match=r"unknown site 'Atlantis'.*Curiosity"):
        st.get_site("Atlantis")
    with pytest.raises(MieSkyError, match="unknown site 'Curiosity' on Earth"):
        st.get_site("Curiosity", body="earth")
    with pytest.raises(MieSkyError, match="body 'venus'"):
        st.get_site("Curiosity", body="venus")


@pytest.mark.parametrize("text,match", [
    ('[[mars]]\nname = "X"\nlatitude_deg = 95\nlongitude_deg = 0\nsource = "s"\n', "latitude_deg = 95"),
    ('[[mars]]\nname = "X"\nlatitude_deg = 5\nsource = "s"\n', "missing field"),
    ('[[mars]]\nname = "X"\nlatitude_deg = 5\nlongitude_deg = 0\nsource = "s"\ncolour = 1\n', "unknown field"),
    ('[[venus]]\nname = "X"\n', "unknown section"),
    ('[[mars]]\nname = "X"\nlatitude_deg = 5\nlongitude_deg = 0\nsource = "s"\nsol_clock = "UTC"\n', "sol_clock"),
    ('[[earth]]\nname = "A"\nlatitude_deg = 5\nlongitude_deg = 0\nsource = "s"\n'
     '[[earth]]\nname = "a"\nlatitude_deg = 5\nlongitude_deg = 0\nsource = "s"\n', "used by both"),
    ('not = [valid', "not valid TOML"),
])
def test_malformed_site_files(tmp_path, text, match):
    path = tmp_path / "sites.toml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(PresetError, match=match):
        st.load_sites(path)


def test_missing_file(tmp_path):
    with pytest.raises(PresetError, match="does not exist"):
        st.load_sites(tmp_path / "nope.toml")


def test_custom_site_file_used_for_missions(tmp_path):
    from mie_core.ephemeris import sun_mars

    path = tmp_path / "sites.toml"
    path.write_text('[[mars]]\nname = "Test lander"\nlatitude_deg = 0\nlongitude_deg = 0\n'
                    'source = "test"\nlanding_utc = "2000-01-06T12:00:00"\nlanding_sol = 0\n',
                    encoding="utf-8")
    sites = st.load_sites(path)
    t = float(sun_mars.utc_from_mission_sol("test lander", 0, 12.0, sites=sites))
    p = sun_mars.mars_sun_position(t, 0.0, 0.0)
    assert float(p.ltst_hours) == pytest.approx(12.0, abs=1e-6)
