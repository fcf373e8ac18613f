"""The panel's bake (issue 17): the preview tier is shown first, then replaced by the chosen
tier; a cancel or a failure keeps the preview; the panel shows the expected time before
Bake is pressed. Driven through :class:`blender_addon.operators.BakeJob`, the operator's
modal bake, in background mode (its thread bakes, the test's loop plays the timer)."""
from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.render


@pytest.fixture()
def small_production(monkeypatch):
    """A 'production' tier of a few seconds: the preview's sizes at 5 wavelengths."""
    from mie_core.atmosphere import settings

    monkeypatch.setitem(settings.TIERS, "production", dataclasses.replace(
        settings.TIERS["preview"], wavelengths_nm=(680.0, 610.0, 550.0, 490.0, 440.0)))


def _world(bpy, preset="earth-rayleigh", albedo=None):
    scene = bpy.context.scene
    world = bpy.data.worlds.new("w")
    scene.world = world
    s = world.mie_sky
    s.preset, s.tier = preset, "production"
    if albedo is not None:
        s.use_ground_albedo, s.ground_albedo = True, albedo
    return scene, world


def _run(job, timeout=300.0):
    job.start()
    t0 = time.monotonic()
    while not job.step():
        assert time.monotonic() - t0 < timeout
        time.sleep(0.02)
    return job.finish()


def _tier(path):
    from mie_core.lut.bundle import load_bundle

    return len(load_bundle(path).metadata["wavelengths_nm"])


def test_the_preview_is_built_first_then_replaced_by_the_tier(bpy_module, addon, cache_dir,
                                                              small_production, monkeypatch):
    from blender_addon import operators

    calls = []
    real = operators.bake_world

    def recording(scene, world, progress=None, bake_tier=None):
        out = real(scene, world, progress, bake_tier)
        s = world.mie_sky
        calls.append((bake_tier, world["mie_sky_bundle"], s.tier, s.stale))
        return out

    monkeypatch.setattr(operators, "bake_world", recording)
    scene, world = _world(bpy_module, albedo=0.21)
    job = operators.BakeJob(scene, world)
    assert [tier for tier, _, _, _ in job.jobs] == ["preview", "production"]
    assert _run(job) == "finished"
    preview, final = job.built
    # The world was built from the preview (the panel kept its tier, marked stale), then
    # from the production tables, which it uses now.
    assert calls == [("preview", preview, "production", True),
                     (None, final, "production", False)]
    assert _tier(preview) == 3 and _tier(final) == 5
    assert world["mie_sky_bundle"] == world.mie_sky.bundle == final
    # Baked: a second press builds at once, no preview, nothing to bake.
    again = operators.BakeJob(scene, world)
    assert not again.needs_baking


@pytest.mark.parametrize("outcome", ["cancel", "fail"])
def test_a_cancel_or_failure_keeps_the_preview(bpy_module, addon, cache_dir, small_production,
                                               monkeypatch, outcome):
    from blender_addon import operators
    from mie_core.errors import MieSkyError
    from mie_core.lut.bundle import verify_bundle

    release = threading.Event()
    real = operators.bake_locked

    def held(spec, settings, path, progress=None):
        if len(settings.wavelengths_nm) == 5:  # the production bake: hold it until told
            assert release.wait(60)
            if outcome == "fail":
                raise MieSkyError("cannot write the stage cache file: no space left on device")
        return real(spec, settings, path, progress)

    monkeypatch.setattr(operators, "bake_locked", held)
    scene, world = _world(bpy_module, albedo=0.23 if outcome == "cancel" else 0.24)
    job = operators.BakeJob(scene, world)
    job.start()
    t0 = time.monotonic()
    while not job.built:  # the preview is shown while production (held) bakes
        assert not job.step() and time.monotonic() - t0 < 120
        time.sleep(0.02)
    if outcome == "cancel":
        job.cancel()
    release.set()
    while not job.step():
        time.sleep(0.02)
    result = job.finish()
    assert result == ("cancelled" if outcome == "cancel" else
                      "cannot write the stage cache file: no space left on device")
    assert job.built == [world["mie_sky_bundle"]] and _tier(job.built[0]) == 3
    verify_bundle(Path(job.built[0]))  # the preview's tables are intact
    s = world.mie_sky
    assert s.tier == "production" and s.stale  # the panel says the asked-for sky is to come


def test_panel_shows_the_expected_time_before_bake(bpy_module, addon, cache_dir,
                                                   small_production):
    from blender_addon import operators
    from blender_addon.ui import WORLD_PT_mie_sky
    from tests.test_addon import _Layout

    # A sky no other test bakes (mars-dust at this amount and hematite fraction): nothing
    # of it is in the cache, its Mie optics included (an amount alone reuses the optics of
    # another test's mars-dust bake, and without them in the first estimate the ratio
    # below hung on the multiple scattering's share of a preview bake, about one half).
    scene, world = _world(bpy_module, "mars-dust", albedo=0.27)
    world.mie_sky.particle_amount = 0.77
    world.mie_sky.use_inclusion_fraction, world.mie_sky.inclusion_fraction = True, 0.037
    ctx = type("Ctx", (), {"world": world, "scene": scene})()

    def lines():
        log = []
        WORLD_PT_mie_sky.draw(type("P", (), {"layout": _Layout(log)})(), ctx)
        return [text for kind, text in (e for e in log if isinstance(e, tuple))
                if kind == "label" and text and text.startswith("Bake: about")]

    before = lines()
    assert len(before) == 1 and "preview first" in before[0], before
    assert _run(operators.BakeJob(scene, world)) == "finished"
    assert lines() == []  # baked: nothing to estimate
    world.mie_sky.ground_albedo = 0.31  # only multiple scattering re-runs: a shorter bake
    after = lines()
    assert len(after) == 1

    def seconds(line):
        return float(line.split("about ")[1].split(" s")[0])

    # Optics and single scattering are loaded now: the estimate leaves out their share of a
    # whole bake priced at the same rates (this machine's, measured by the bake above; the
    # first estimate had the development machine's, so under load the two differ by the
    # load: comparing them made the test fail on a busy machine).
    from blender_addon.build import bake_plan
    from blender_addon.cache import cache_dir
    from mie_core.atmosphere import cost

    plan = bake_plan(scene, world)   # the preview (new albedo) first, then the tier
    bundles = [p for p in cache_dir().iterdir() if p.is_dir()]
    whole = [cost.predict(spec, settings, rates=cost.measured_rates(bundles, spec.name))
             for _, settings, _, spec in plan]
    total = sum(w["total"] for w in whole)
    rerun = sum(w["multiple_scattering"] + w["assemble"] for w in whole)
    print("estimates [s]: whole", round(total, 2), "re-run stages", round(rerun, 2),
          "panel", after[0])
    assert seconds(after[0]) == pytest.approx(rerun, abs=0.06)   # the label rounds to 0.1 s
    # The optics and single scattering left out: well short of the whole bake. (The orders
    # ≥ 2 are 50–60 % of this small bake since J's light near the horizon is a cell mean,
    # 2026-12-24; the re-run stages were 2.96 s of 4.95 s on the CI machine.)
    assert rerun < 0.75 * total
