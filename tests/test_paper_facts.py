"""The qualitative facts of the paper that ``benchmarks/figures.py`` shows (issue 12),
computed from the code at the preview tier with few directions."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import figures  # noqa: E402  (its compute_* functions need no matplotlib)


def _bundle(tmp_path, preset, overrides=None):
    from mie_core.atmosphere.bake import bake
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import apply_overrides, load_preset
    from mie_core.lut.bundle import load_bundle

    spec = apply_overrides(load_preset(preset), overrides)
    settings = resolve_settings("preview", wavelengths_nm=(680.0, 580.0, 510.0, 440.0))
    return load_bundle(bake(spec, settings, tmp_path / f"{preset}-{len(str(overrides))}"
                                                      f"-{hash(str(overrides)) & 0xffff}"))


def test_sky_x_grows_with_hematite(cache_dir, tmp_path):
    """Fig. 12: 'without hematite, the Martian sky would be grey'; more hematite, redder."""
    xs = [figures.mean_sky_xy(_bundle(tmp_path, "mars-dust", {"inclusion_fraction": f}), 45.0)[0]
          for f in (0.0, 0.03, 0.10)]
    assert xs[0] < xs[1] < xs[2], xs


def test_blue_near_the_sun_red_away_at_sunset(bundles):
    """The blue glow: at a 4° sun, B > R within 2° of the sun and B < R 20° and more away."""
    angles, b_over_r = figures.compute_sunset_blue_ratio(bundles["mars-dust"], 4.0)
    assert np.all(b_over_r[angles <= 2.0] > 1.0), b_over_r
    assert np.all(b_over_r[angles >= 20.0] < 1.0), b_over_r


def test_mie_dust_forward_peak_sharper_than_costa():
    """Fig. 9/11: the Mie dust's forward peak is far sharper than Costa's DHG, bluest in blue."""
    theta, dust = figures.compute_phase("mars-dust", "dust", [440.0, 680.0], samples=721)
    _, costa = figures.compute_phase("mars-costa", "aerosols", [440.0, 680.0], samples=721)
    assert dust[0, 0] > 3 * costa[0, 0] and dust[0, 0] > dust[1, 0]


def test_primary_bow_red_outside_blue(cache_dir):
    angles, radiance, wl = figures.compute_rainbow(angles=np.linspace(36.0, 46.0, 101))
    bow = figures.bow_angle(angles, radiance)
    red, blue = bow[np.argmax(wl)], bow[np.argmin(wl)]
    assert 40.0 < red < 43.5 and blue < red, (red, blue)


def test_pathfinder_peak_near_the_sun(bundles):
    """Fig. 11: the profile peaks within a few degrees of where it passes the sun (75° from
    the northern horizon: the sun is 75° high, 23.8° east of north)."""
    t, y = figures.compute_pathfinder_profile(bundles["mars-dust"], samples=181)
    assert abs(t[np.argmax(y)] - 75.0) < 5.0 and y.max() > 3 * np.median(y)
