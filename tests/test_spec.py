"""Preset validation: typos and bad values fail with the file, the key and what is allowed."""
from __future__ import annotations

import pytest

from mie_core.errors import PresetError
from mie_core.atmosphere.spec import PRESETS_DIR, list_presets, load_preset

GOOD = (PRESETS_DIR / "earth-rayleigh.toml").read_text()


def _write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def test_shipped_presets_load():
    assert "earth-rayleigh" in list_presets()
    for name in list_presets():
        spec = load_preset(name)
        assert spec.constituents


def test_unknown_key_names_file_key_and_allowed(tmp_path):
    path = _write(tmp_path, GOOD.replace("scale_height = 8000.0", "scale_heigth = 8000.0"))
    with pytest.raises(PresetError) as err:
        load_preset(path)
    msg = str(err.value)
    assert str(path) in msg and "'scale_heigth'" in msg and "scale_height" in msg


def test_negative_scale_height(tmp_path):
    path = _write(tmp_path, GOOD.replace("scale_height = 8000.0", "scale_height = -8000.0"))
    with pytest.raises(PresetError, match=r"scale_height = -8000.0 is out of range; allowed: >= 1.0"):
        load_preset(path)


def test_missing_field(tmp_path):
    path = _write(tmp_path, GOOD.replace("top_radius = 6420000.0\n", ""))
    with pytest.raises(PresetError, match=r"missing key 'top_radius' in \[planet\]; required keys: "
                                          r"bottom_radius, top_radius"):
        load_preset(path)


def test_unknown_model_lists_models(tmp_path):
    path = _write(tmp_path, GOOD.replace('"rayleigh_power_law"', '"rayleigh_powerlaw"'))
    with pytest.raises(PresetError, match=r"optics.model = 'rayleigh_powerlaw' is not known; "
                                          r"allowed: .*rayleigh_power_law"):
        load_preset(path)


def test_top_below_bottom(tmp_path):
    path = _write(tmp_path, GOOD.replace("top_radius = 6420000.0", "top_radius = 6300000.0"))
    with pytest.raises(PresetError, match="must be greater than planet.bottom_radius"):
        load_preset(path)


def test_albedo_range_and_toml_syntax(tmp_path):
    with pytest.raises(PresetError, match=r"ground_albedo = -0.1 is out of range; allowed: >= 0"):
        load_preset(_write(tmp_path, GOOD.replace("ground_albedo = 0.1", "ground_albedo = -0.1")))
    with pytest.raises(PresetError, match="not valid TOML"):
        load_preset(_write(tmp_path, GOOD + "\n[planet\n"))


def test_unknown_preset_lists_available():
    with pytest.raises(PresetError, match=r"unknown preset 'earth-rayleig'; available presets: .*earth-rayleigh"):
        load_preset("earth-rayleig")


def test_user_presets_save_list_and_load(tmp_path, monkeypatch):
    """A user preset is a base preset plus knobs in a small TOML file: it lists after the
    shipped presets and loads as the base with the knobs applied (apply_overrides), under
    its own name; user presets can build on user presets."""
    import dataclasses

    from mie_core.errors import PresetError
    from mie_core.atmosphere.spec import apply_overrides, list_presets, load_preset, save_user_preset

    monkeypatch.setenv("MIE_SKY_USER_PRESETS", str(tmp_path))
    knobs = {"particle_amount": 2.5, "inclusion_fraction": 0.05}
    path = save_user_preset("dusty-mars", "mars-dust", knobs)
    assert path == tmp_path / "dusty-mars.toml" and list_presets()[-1] == "dusty-mars"
    spec = load_preset("dusty-mars")
    expected = apply_overrides(load_preset("mars-dust"), knobs)
    assert dataclasses.replace(spec, name="mars-dust", description=expected.description) == expected
    save_user_preset("dustier", "dusty-mars", {"particle_amount": 2.0})
    amounts = [c.amount for c in load_preset("dustier").constituents]
    assert amounts == [c.amount for c in apply_overrides(expected, {"particle_amount": 2.0}).constituents]

    with pytest.raises(PresetError, match="exists"):
        save_user_preset("dusty-mars", "mars-dust")
    save_user_preset("dusty-mars", "mars-dust", {"ground_albedo": 0.1}, overwrite=True)
    assert load_preset("dusty-mars").planet.ground_albedo == pytest.approx(0.1)
    with pytest.raises(PresetError, match="allowed lower-case letters"):
        save_user_preset("Dusty Mars!", "mars-dust")
    with pytest.raises(PresetError, match="shipped preset"):
        save_user_preset("earth-clear", "earth-haze")
    with pytest.raises(PresetError, match="unknown knob 'amount'"):
        save_user_preset("x", "mars-dust", {"amount": 2})
    assert not (tmp_path / "x.toml").exists() and not list(tmp_path.glob(".*"))
    (tmp_path / "broken.toml").write_text('name = "broken"\nbase = "mars-dust"\n'
                                          '[overrides]\nparticle_amount = -1\n')
    with pytest.raises(PresetError, match=r"broken.toml.*particle_amount"):
        load_preset("broken")
    (tmp_path / "loop.toml").write_text('name = "loop"\nbase = "loop"\n')
    with pytest.raises(PresetError, match="nest deeper"):
        load_preset("loop")


def test_user_presets_need_a_folder(monkeypatch):
    from mie_core.errors import PresetError
    from mie_core.atmosphere.spec import save_user_preset, set_user_presets_dir

    monkeypatch.delenv("MIE_SKY_USER_PRESETS", raising=False)
    set_user_presets_dir(None)
    with pytest.raises(PresetError, match="no folder for user presets"):
        save_user_preset("mine", "earth-clear")
