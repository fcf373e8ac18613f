"""The bake's cost model (mie_core.atmosphere.cost): its arithmetic, and rates measured
from this machine's bundles."""
from __future__ import annotations

import json

import pytest

from mie_core.atmosphere import cost
from mie_core.atmosphere.bake import STAGES
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset


def test_cached_stages_cost_nothing_and_more_wavelengths_cost_more():
    spec, settings = load_preset("mars-dust"), resolve_settings("production")
    full = cost.predict(spec, settings)
    assert all(full[s] > 0 for s in cost.COST_STAGES)
    assert full["total"] == pytest.approx(sum(full[s] for s in cost.COST_STAGES))
    loaded = cost.predict(spec, settings, {s: True for s in STAGES})
    assert all(loaded[s] == 0 for s in STAGES) and loaded["total"] == loaded["assemble"] > 0
    albedo = cost.predict(spec, settings, {s: s != "multiple_scattering" for s in STAGES})
    assert albedo["total"] == pytest.approx(albedo["multiple_scattering"] + albedo["assemble"])
    # Only the dust's optics re-run: the gas's cost nothing anyway (a closed form).
    assert cost.predict(spec, settings, optics_cached=[True, False])["optics"] == full["optics"]
    assert cost.predict(spec, settings, optics_cached=[False, True])["optics"] == 0
    more = cost.predict(spec, resolve_settings("production", wavelengths_nm=tuple(
        380.0 + 15.0 * i for i in range(30))))
    assert more["total"] > 1.5 * full["total"]
    assert more["transmittance"] == full["transmittance"]  # optical lengths: no wavelength


def test_measured_rates_prefer_the_preset_and_skip_cached_stages(tmp_path):
    def bundle(name, preset, seconds, units):
        (tmp_path / name).mkdir()
        (tmp_path / name / "metadata.json").write_text(json.dumps({
            "preset": preset, "settings": {"multiple_scattering": "bruneton"},
            "timings_s": {"single_scattering": seconds, "transmittance": 0.01},
            "work_units": {"single_scattering": units, "transmittance": 0.0,
                           "optics": [0.0, 0.0]}}))
        return tmp_path / name

    fixed = cost.FIXED_S["single_scattering"]
    a = bundle("a", "mars-dust", fixed + 10.0, 1e9)
    b = bundle("b", "earth-clear", fixed + 40.0, 1e9)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "metadata.json").write_text("{not json")
    rates = cost.measured_rates([a, b, tmp_path / "broken", tmp_path / "missing"], "mars-dust")
    assert rates == {"single_scattering": pytest.approx(1e-8)}  # transmittance was loaded
    assert cost.measured_rates([a, b], "other")["single_scattering"] == pytest.approx(2.5e-8)
    spec, settings = load_preset("mars-dust"), resolve_settings("preview")
    slow = cost.predict(spec, settings, rates={"single_scattering": 1e-6})
    assert slow["single_scattering"] > cost.predict(spec, settings)["single_scattering"]
