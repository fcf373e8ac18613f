"""Re-bake after a knob change (issue 17): each of the artist's knobs re-runs only the
stages it changes, and the bundle re-baked from the cache equals one baked from scratch —
so a reused stage is never silently wrong."""
from __future__ import annotations

import numpy as np
import pytest

from mie_core.atmosphere.bake import bake, compute_stages
from mie_core.atmosphere.precompute import build_optics
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import apply_overrides, load_preset
from mie_core.lut.bundle import load_bundle

# Preview tier, smaller tables: seconds per bake, every stage still there (orders ≥ 2).
TINY = dict(transmittance_size=(64, 16), scattering_size=(6, 32, 8, 6),
            multiple_scattering_size=(4, 16, 8, 4), irradiance_size=(16, 6), directions=(8, 12),
            theta_samples=256)

# What each knob re-runs: (stage → loaded from the cache), and per constituent of
# mars-dust (the gas, the dust) whether its optics were loaded.
KNOBS = {
    "ground_albedo": ({"ground_albedo": 0.35},
                      {"optics": True, "transmittance": True, "single_scattering": True,
                       "coarse_single_scattering": True, "multiple_scattering": False},
                      [True, True]),
    "particle_amount": ({"particle_amount": 2.5},
                        {"optics": True, "transmittance": True, "single_scattering": False,
                         "coarse_single_scattering": False, "multiple_scattering": False},
                        [True, True]),
    "inclusion_fraction": ({"inclusion_fraction": 0.08},
                           {"optics": False, "transmittance": True,
                            "single_scattering": False, "coarse_single_scattering": False,
                            "multiple_scattering": False},
                           [True, False]),
}


def _assert_same_bundle(a, b):
    """Every image channel within 1e-6 of the channel's peak; the optics in the metadata."""
    assert a.images.keys() == b.images.keys()
    for name in a.images:
        assert a.images[name].keys() == b.images[name].keys(), name
        for ch in a.images[name]:
            x, y = a.images[name][ch], b.images[name][ch]
            scale = max(float(np.max(np.abs(y))), 1e-30)
            assert np.max(np.abs(x - y)) <= 1e-6 * scale, (name, ch)
    for ca, cb in zip(a.metadata["constituents"], b.metadata["constituents"], strict=True):
        assert ca["name"] == cb["name"]
        np.testing.assert_allclose(ca["beta_sca"], cb["beta_sca"], rtol=1e-12)
        np.testing.assert_allclose(ca["beta_abs"], cb["beta_abs"], rtol=1e-12)
    np.testing.assert_allclose(a.metadata["order_energy"], b.metadata["order_energy"], rtol=1e-6)


@pytest.mark.parametrize("knob", sorted(KNOBS))
def test_a_knob_change_reuses_what_it_can_and_matches_a_fresh_bake(tmp_path, knob):
    overrides, expected, optics_loaded = KNOBS[knob]
    settings = resolve_settings("preview", **TINY)
    base = load_preset("mars-dust")
    changed = apply_overrides(base, overrides)
    stages = tmp_path / "stages"
    first = compute_stages(base, settings, stages)
    assert not any(first["cached"].values())
    # The re-bake: through the same stage cache, as the panel's bake does.
    rebaked = load_bundle(bake(changed, settings, tmp_path / "rebaked", cache_dir=stages))
    assert rebaked.metadata["stages_cached"] == expected
    assert rebaked.metadata["optics_cached"] == optics_loaded
    # The work the cost model learns from: none where a stage was loaded.
    units = rebaked.metadata["work_units"]
    assert units["transmittance"] == 0 and units["multiple_scattering"] > 0
    assert [u == 0 for u in units["optics"]] == [True, optics_loaded[1]]
    fresh = load_bundle(bake(changed, settings, tmp_path / "fresh", cache_dir=tmp_path / "empty"))
    assert not any(fresh.metadata["stages_cached"].values())
    _assert_same_bundle(rebaked, fresh)
    # The knob did change the sky (the comparison above is not of two copies of the base).
    plain = load_bundle(bake(base, settings, tmp_path / "plain", cache_dir=stages))
    assert all(plain.metadata["stages_cached"].values())
    assert not np.allclose(plain.images["irradiance"]["RGB"], fresh.images["irradiance"]["RGB"],
                           rtol=1e-3)


def test_an_amount_reuses_the_optics_per_unit_amount(tmp_path):
    """Optics cached at one amount, loaded at another, are that amount's β exactly."""
    settings = resolve_settings("preview", **TINY)
    base = load_preset("mars-dust")
    compute_stages(base, settings, tmp_path)
    for amount in (0.0, 7.0):
        spec = apply_overrides(base, {"particle_amount": amount})
        loaded = compute_stages(spec, settings, tmp_path)
        assert loaded["optics_cached"] == [True, True]
        for got, ref in zip(loaded["atm"].optics, build_optics(spec, settings).optics, strict=True):
            np.testing.assert_array_equal(got.beta_sca, ref.beta_sca)
            np.testing.assert_array_equal(got.beta_abs, ref.beta_abs)
            np.testing.assert_array_equal(got.phase, ref.phase)
            np.testing.assert_array_equal(got.theta, ref.theta)
