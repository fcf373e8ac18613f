"""The optical-depth knob (issue 12): Mars's dust as τ at 880 nm (as Pancam and Mastcam
report it), Earth's aerosol as AOD at 550 nm; the number density follows from τ.

The check is independent of the knob's own arithmetic: the τ of the *baked* atmosphere is
the bundle's amount (metadata) × β_ext from the optics model at the reference wavelength
(the bake's own wavelengths do not include 880 nm) × the column ∫ρ ds from the ground to the
top that the bake's optical-length table holds at r = bottom, μ = 1 (its ray march), and it
is checked against a direct integral of the profile too."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mie_core.atmosphere.bake import bake
from mie_core.atmosphere.optical_depth import (REFERENCE_WAVELENGTH, particle_optical_depth,
                                               with_optical_depth)
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import apply_overrides, load_preset, save_user_preset
from mie_core.errors import PresetError
from mie_core.lut.bundle import load_bundle
from mie_core.optics.base import theta_grid
from mie_core.optics.registry import compute_optics


def baked_optical_depth(bundle, wavelength):
    """τ at ``wavelength`` of a bundle's particle constituents, from what the bake wrote."""
    from mie_core.atmosphere.parametrisation import transmittance_uv
    from mie_core.lut.texture import sample_bilinear
    from mie_core.runtime.evaluate import bundle_shape

    shape = bundle_shape(bundle)
    u, v = transmittance_uv(shape, np.array([shape.bottom_radius]), np.array([1.0]))
    column = dict(zip(bundle.metadata["images"]["optical_length"]["channels"],
                      sample_bilinear(bundle.image("optical_length"), u, v)[0]))
    tau = 0.0
    for c in bundle.metadata["spec"]["constituents"]:
        if c["model"] in ("rayleigh_gas", "rayleigh_power_law", "gas_absorption"):
            continue
        opt = compute_optics(c["name"], c["model"], c["params"], np.array([wavelength]),
                             theta_grid(8))
        tau += c["amount"] * float(opt.beta_sca[0] + opt.beta_abs[0]) * float(column[c["name"]])
    return tau


def direct_column(profile, height):
    h = np.linspace(0.0, height, 400001)
    rho = profile(h)
    return float(np.sum((rho[1:] + rho[:-1]) / 2) * (h[1] - h[0]))


@pytest.mark.parametrize("preset,tau", [("mars-dust", 0.8), ("mars-dust", 10.0),
                                        ("earth-haze", 0.25)])
def test_tau_in_is_tau_of_the_baked_atmosphere(tmp_path, preset, tau):
    spec = apply_overrides(load_preset(preset), {"optical_depth": tau})
    lam = REFERENCE_WAVELENGTH[spec.body]
    # the knob's own number, against a direct trapezoid of the profile
    height = spec.planet.top_radius - spec.planet.bottom_radius
    direct = 0.0
    for c in spec.constituents:
        if c.name in ("dust", "haze"):
            opt = compute_optics(c.name, c.model, c.params, np.array([lam]), theta_grid(8))
            direct += c.amount * float(opt.beta_sca[0] + opt.beta_abs[0]) \
                * direct_column(c.density, height)
    assert direct == pytest.approx(tau, rel=1e-4)
    # The optical-length table's trapezoid (200 steps at the preview tier: 400 m on Earth)
    # overestimates a 1.2 km haze column by (Δh/H)²/12 ≈ 0.9 %; production's 500 steps by
    # 0.15 %. The production tier's steps, on preview-sized tables, keep the test fast.
    settings = resolve_settings("preview", transmittance_steps=500)
    bundle = load_bundle(bake(spec, settings, tmp_path / "b"))
    assert baked_optical_depth(bundle, lam) == pytest.approx(tau, rel=0.005)


def test_mission_presets():
    """mars-storm and mars-clear are the paper's dust at τ 5 and 0.3 (880 nm)."""
    dust = load_preset("mars-dust")
    for name, tau in (("mars-storm", 5.0), ("mars-clear", 0.3)):
        spec = load_preset(name)
        assert particle_optical_depth(spec) == pytest.approx(tau, rel=1e-9)
        assert spec.body == "mars"
        mine, paper = (next(c for c in s.constituents if c.name == "dust") for s in (spec, dust))
        assert mine.params == paper.params and mine.density == paper.density
    # the paper's dust itself is a clear day's: τ(880 nm) ≈ 0.16
    assert 0.1 < particle_optical_depth(dust) < 0.25


def test_optical_depth_in_user_presets(tmp_path, monkeypatch):
    monkeypatch.setenv("MIE_SKY_USER_PRESETS", str(tmp_path))
    save_user_preset("dusty", "mars-dust", {"optical_depth": 2.0, "inclusion_fraction": 0.05})
    spec = load_preset("dusty")
    assert particle_optical_depth(spec) == pytest.approx(2.0, rel=1e-9)
    # τ wins over the amount knob; other knobs apply first (hematite changes β_ext)
    both = apply_overrides(load_preset("mars-dust"), {"optical_depth": 1.0, "particle_amount": 7})
    assert particle_optical_depth(both) == pytest.approx(1.0, rel=1e-9)


def test_bad_optical_depth():
    with pytest.raises(PresetError, match="optical_depth"):
        apply_overrides(load_preset("mars-dust"), {"optical_depth": -1})
    with pytest.raises(PresetError, match="no aerosol or dust"):
        apply_overrides(load_preset("earth-rayleigh"), {"optical_depth": 0.1})
    spec = with_optical_depth(load_preset("earth-clear"), 0.0)   # τ 0 switches it off
    assert particle_optical_depth(spec) == 0.0


def test_cli_option(tmp_path, capsys):
    import json

    from mie_core.cli import main

    args = ["sky", "--preset", "mars-dust", "--tier", "preview", "--altitude", "0",
            "--sun-zenith", "30", "--view-zenith", "0", "--azimuth", "0", "--json",
            "--cache", str(tmp_path)]
    assert main(args) == 0
    thin = json.loads(capsys.readouterr().out)
    assert main(args + ["--optical-depth", "3"]) == 0
    thick = json.loads(capsys.readouterr().out)
    key = next(k for k in ("transmittance", "results") if k in thin)
    assert thin != thick and key
    assert main(["bake", "--preset", "mars-dust", "--tier", "preview", "--optical-depth", "-2",
                 "-o", str(tmp_path / "x"), "-q"]) == 2


@pytest.mark.render
def test_tau_10_renders_as_the_evaluator_says(bpy_module, tmp_path):
    """The hard case: a τ = 10 storm renders finite, non-negative and within 2 % of the
    numpy evaluator (away from the horizon and the sun, as the other render tests).

    Known limit: seen from 2 m, the ground 6–20° below the horizon is irregular in the
    evaluator itself at τ = 10 (±5 % from one degree to the next, and a dark plateau within
    4° of the horizon: the aerial terms are differences of table values, and τ = 10 amplifies
    their interpolation error 60-fold over the paper's dust); the Nodes world reads the same
    tables and follows it, the Sky View's coarser resampling of the ground misses it by up
    to 10 %. So the Sky View is held to the sky above the horizon here (and on Blender
    before 4.5 the Nodes world too)."""
    from render_helpers import pixel_directions, render_exr, tiny_panorama

    from blender_addon.api import sun_direction
    from mie_core.runtime.evaluate import sky_rgb
    from shader_nodes import build_world
    from shader_nodes.sky_view import build_sky_view_world

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    tiny_panorama(bpy, scene)
    dirs = pixel_directions(bpy, scene, tmp_path)
    spec = apply_overrides(load_preset("mars-dust"), {"optical_depth": 10.0})
    bundle = load_bundle(bake(spec, resolve_settings("preview"), tmp_path / "storm"))
    for elevation in (30.0, 5.0):
        sun = sun_direction(elevation, 30.0)
        keep = (np.abs(dirs[..., 2]) > math.sin(math.radians(6)))
        keep &= dirs @ sun < math.cos(math.radians(10))
        for build in (build_sky_view_world, build_world):
            # The sky view blends the tables' μ_s texels and r slices by the cubic of the log, the Nodes
            # world linearly (the image filter).
            expected = sky_rgb(bundle, dirs, sun, 2.0, ground="lit",
                               log_cubic=build is build_sky_view_world)
            scene.world = build(bundle, altitude=2.0, sun_direction=sun, ground="lit")
            rendered = render_exr(bpy, scene, tmp_path / "sky.exr")
            assert np.all(np.isfinite(rendered)) and rendered.min() >= 0
            # Blender before 4.5: its Nodes world misses the evaluator by up to 13 % 9° below
            # the horizon here (measured on bpy 4.2.0, not on 5.0.1): sky only there too.
            sky_only = build is build_sky_view_world or bpy.app.version < (4, 5, 0)
            where = keep & (dirs[..., 2] > 0) if sky_only else keep
            rel = np.abs(rendered - expected)[where] / np.maximum(expected[where], 1e-12)
            assert rel.max() < 0.02, (build.__name__, elevation, rel.max())
            assert expected[where].min() > 0


def test_panel_knob(addon, bpy_module):
    from blender_addon.ui import optical_depth_label
    from blender_addon.world_state import overrides_of

    world = bpy_module.data.worlds.new("w")
    s = world.mie_sky
    assert "optical_depth" not in overrides_of(s)
    s.use_optical_depth, s.optical_depth = True, 2.5
    assert overrides_of(s)["optical_depth"] == pytest.approx(2.5)
    assert optical_depth_label("mars-dust") == "Dust Optical Depth τ (880 nm)"
    assert optical_depth_label("earth-haze") == "Aerosol Optical Depth (550 nm)"
