"""The add-on in Blender (bpy module, background mode): registers, bakes through its
operator, places the sun from a place and a time (Earth and Mars) without re-baking, gives
clear errors, draws its panel in every mode, and unregisters without leaving anything."""
from __future__ import annotations

import math

import numpy as np
import pytest

pytestmark = pytest.mark.render

_HANDLER_KINDS = ("frame_change_pre", "frame_change_post", "render_pre", "render_post",
                  "save_pre", "save_post", "load_post", "depsgraph_update_post")



def _sun_node(world):
    node = world.node_tree.nodes["Mie Sky Sun"]
    return np.array([node.inputs[i].default_value for i in range(3)])


def _enu(zenith_deg, azimuth_deg):
    z, a = math.radians(zenith_deg), math.radians(azimuth_deg)
    return np.array([math.sin(z) * math.sin(a), math.sin(z) * math.cos(a), math.cos(z)])


def test_register_and_unregister_leave_nothing(bpy_module):
    import blender_addon

    bpy = bpy_module
    before = set(dir(bpy.types))
    handlers = {k: len(getattr(bpy.app.handlers, k)) for k in _HANDLER_KINDS}
    ops = ("mie_sky_bake", "mie_sky_bake_sun_animation", "mie_sky_clear_sun_animation",
           "mie_sky_make_portable")
    for _ in range(3):  # re-registering in one session works and adds nothing twice
        blender_addon.register()
        assert hasattr(bpy.types.World, "mie_sky")
        assert hasattr(bpy.types, "WORLD_PT_mie_sky")
        assert all(op in dir(bpy.ops.world) for op in ops)
        assert len(bpy.app.handlers.frame_change_pre) == handlers["frame_change_pre"] + 1
        assert len(bpy.app.handlers.render_pre) == handlers["render_pre"] + 1
        assert len(bpy.app.handlers.save_pre) == handlers["save_pre"] + 1
        blender_addon.unregister()
        assert not hasattr(bpy.types.World, "mie_sky")
        assert not hasattr(bpy.types, "WORLD_PT_mie_sky")
        assert not any(op in dir(bpy.ops.world) for op in ops)
        assert {k: len(getattr(bpy.app.handlers, k)) for k in _HANDLER_KINDS} == handlers
    assert set(dir(bpy.types)) == before
    from blender_addon import handlers as h

    assert not any(bpy.app.timers.is_registered(f) for f in
                   (h.mie_sky_frame_change, h.mie_sky_render_pre, h.mie_sky_save_pre))


def test_bake_operator_builds_world_and_sun_moves_without_rebake(bpy_module, addon, cache_dir):
    bpy = bpy_module
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("w")
    s = scene.world.mie_sky
    s.preset = "earth-rayleigh"
    s.tier = "preview"
    s.sun_elevation = math.radians(10)
    assert s.stale
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    world = scene.world
    assert not world.mie_sky.stale and world.mie_sky.bundle
    groups = [n for n in world.node_tree.nodes if n.type == "GROUP"]
    assert groups and groups[0].node_tree.name.startswith("Mie Sky")
    assert all(n.type != "SCRIPT" for n in groups[0].node_tree.nodes)  # built-in nodes only
    bundles = sorted(p.name for p in cache_dir.iterdir())

    world.mie_sky.sun_elevation = math.radians(45)
    z = _sun_node(world)[2]
    assert z == pytest.approx(math.sin(math.radians(45)), abs=1e-6)
    assert not world.mie_sky.stale  # moving the sun needs no bake
    assert sorted(p.name for p in cache_dir.iterdir()) == bundles

    world.mie_sky.altitude = 100.0
    assert world.mie_sky.stale  # the observer altitude is built into the node group


def test_undo_of_property_change(bpy_module, addon):
    bpy = bpy_module
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("w")
    scene.world.mie_sky.sun_elevation = math.radians(20)
    bpy.ops.ed.undo_push(message="set")
    scene.world.mie_sky.sun_elevation = math.radians(70)
    bpy.ops.ed.undo_push(message="change")
    bpy.ops.ed.undo()
    assert bpy.context.scene.world.mie_sky.sun_elevation == pytest.approx(math.radians(20))


def test_earth_place_and_time_in_panel_matches_spa(bpy_module, addon, cache_dir):
    """The SPA worked example (Golden, 2003-10-17 12:30:30 at UTC−7) set through the
    panel's properties gives the report's sun; changing the time moves it with no bake."""
    bpy = bpy_module
    from mie_core.ephemeris.sun_earth import sun_position

    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("w")
    s = scene.world.mie_sky
    s.preset, s.tier = "earth-rayleigh", "preview"
    s.sun_source = "PLACE_TIME"
    s.body = "earth"
    s.site = "Golden (NREL SRRL)"
    assert math.degrees(s.latitude) == pytest.approx(39.742476, abs=1e-5)
    assert s.elevation == pytest.approx(1830.14, abs=1e-3)
    assert s.timezone == "America/Denver"
    s.year, s.month, s.day = 2003, 10, 17
    s.timezone = "-7"
    s.time_of_day = 12.5 + 30 / 3600
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    world = scene.world
    assert not s.stale
    # Reda & Andreas (2008), table A5.1: zenith 50.11162°, azimuth 194.34024°; the report
    # uses 820 mbar, 11 °C and ΔT = 67 s, the panel standard air at 1830 m and modelled ΔT
    # (0.0003° apart), so 1e-5 (0.0006°) here
    np.testing.assert_allclose(_sun_node(world), _enu(50.11162, 194.34024), atol=1e-5)
    assert "194.34" in s.sun_status and not s.sun_error
    group = next(n.node_tree for n in world.node_tree.nodes if n.type == "GROUP")
    assert group["mie_sky_altitude"] == pytest.approx(1830.14, abs=1e-2)  # site elevation

    bundles = sorted(p.name for p in cache_dir.iterdir())
    s.time_of_day = 16.75
    s.timezone = "America/Denver"  # MDT on 17 October: UTC−6
    pos = sun_position("2003-10-17T16:45:00", 39.742476, -105.1786, 1830.14,
                       tz="America/Denver")
    np.testing.assert_allclose(_sun_node(world), pos.direction_enu(), atol=2e-5)
    assert not s.stale
    assert sorted(p.name for p in cache_dir.iterdir()) == bundles
    # the Sun lamp follows: its −Z axis points away from the sun
    lamp = scene.objects["Mie Sky Sun Lamp"]
    up = np.array(lamp.rotation_euler.to_matrix() @ __import__("mathutils").Vector((0, 0, 1)))
    np.testing.assert_allclose(up, pos.direction_enu(), atol=2e-5)

    s.latitude = math.radians(40.0)  # typing a latitude leaves the named site
    assert s.site == "CUSTOM" and s.site_name == ""
    s.elevation = 0.0
    assert s.stale  # the observer altitude changed


def test_mars_mission_sol_and_local_solar_time(bpy_module, addon):
    """Curiosity's sol 1000 at 17:30 LTST: the sun the panel computes is Mars24's at the
    UTC that mie_core.ephemeris.sun_mars gives for that sol and time; a custom place keeps the LTST."""
    bpy = bpy_module
    from mie_core.ephemeris.sun_mars import mars_sun_position, utc_from_mission_sol

    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("w")
    world = scene.world
    s = world.mie_sky
    s.tier = "preview"
    s.sun_source = "PLACE_TIME"
    s.body = "mars"
    assert s.site == "Curiosity" and s.mission == "Curiosity"
    s.mars_mode = "SOL"
    s.sol, s.ltst = 1000, 17.5
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    t = float(utc_from_mission_sol("Curiosity", 1000, 17.5))
    pos = mars_sun_position(t, -4.5895, 137.4417)
    np.testing.assert_allclose(_sun_node(world), pos.direction_enu(), atol=1e-6)
    assert "LTST 17:30" in s.sun_status
    group = next(n.node_tree for n in world.node_tree.nodes if n.type == "GROUP")
    assert group["mie_sky_altitude"] == 0.0  # Gale is below the model's ground: on the ground

    s.site = "CUSTOM"
    s.longitude = math.radians(150.0)
    from blender_addon.api import sun_info

    _, _, info = sun_info(world)
    assert info.ltst_hours == pytest.approx(17.5, abs=1e-6)
    assert abs(info.utc_unix - t) < 0.6 * 88775  # within the same sol
    s.ltst = 30.0  # past 24 h: 06:00 of the next sol
    _, _, info2 = sun_info(world)
    assert info2.ltst_hours == pytest.approx(6.0, abs=1e-6)
    assert 0.4 * 88775 < info2.utc_unix - info.utc_unix < 0.6 * 88775
    s.mars_mode = "MSD"
    s.sol = 52000
    _, _, info3 = sun_info(world)
    assert info3.ltst_hours == pytest.approx(6.0, abs=1e-6)


def test_api_setup_sky_with_site_and_time(bpy_module, addon):
    bpy = bpy_module
    from blender_addon import api
    from mie_core.ephemeris.sun_earth import sun_position
    from mie_core.ephemeris.sun_mars import mars_sun_position, utc_from_mission_sol

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", site="Brocken",
                          time="2024-06-21T21:15")  # local time in the site's zone (CEST)
    s = world.mie_sky
    assert (s.sun_source, s.site_name, s.timezone) == ("PLACE_TIME", "Brocken", "Europe/Berlin")
    assert (s.year, s.month, s.day) == (2024, 6, 21) and s.time_of_day == pytest.approx(21.25)
    pos = sun_position("2024-06-21T19:15:00Z", 51.7991, 10.6156, 1141.2)
    np.testing.assert_allclose(_sun_node(world), pos.direction_enu(), atol=2e-6)
    assert not s.stale

    world = api.setup_sky(scene, "earth-rayleigh", "preview", site="Perseverance", sol=500,
                          ltst_hours=7.25)
    t = float(utc_from_mission_sol("Perseverance", 500, 7.25))
    np.testing.assert_allclose(_sun_node(world), mars_sun_position(t, 18.4447, 77.4508)
                               .direction_enu(), atol=1e-6)
    assert (world.mie_sky.body, world.mie_sky.mission_name) == ("mars", "Perseverance")

    # the old positional arguments still work (manual sun)
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 12.0, 90.0, 0.0, None)
    assert world.mie_sky.sun_source == "MANUAL"
    np.testing.assert_allclose(_sun_node(world), api.sun_direction(12.0, 90.0), atol=1e-6)


@pytest.mark.parametrize("kwargs, words", [
    (dict(site="Brocken", time="2024-06-21T21:15", tz="Mars/Olympus"), ["Mars/Olympus"]),
    (dict(site="Brocken", time="2023-02-30T12:00"), ["2023-02-30"]),
    (dict(site="Atlantis", time="2024-06-21T12:00"), ["Atlantis"]),
    (dict(time="2024-06-21T12:00"), ["place"]),
    (dict(site="Curiosity", sol=-5), ["sol -5"]),
    (dict(site="Zhurong", sol=10), ["mission"]),
    (dict(latitude_deg=95.0, longitude_deg=0.0, time="2024-06-21T12:00"), ["95"]),
])
def test_api_errors_name_the_bad_value_and_keep_the_sky(bpy_module, addon, kwargs, words):
    from blender_addon import api
    from mie_core.errors import MieSkyError

    scene = bpy_module.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0)
    before = _sun_node(world)
    with pytest.raises(MieSkyError) as err:
        api.setup_sky(scene, "earth-rayleigh", "preview", **kwargs)
    for w in words:
        assert w in str(err.value)
    assert scene.world == world
    np.testing.assert_array_equal(_sun_node(world), before)


def test_panel_property_errors_are_shown_not_raised(bpy_module, addon):
    from blender_addon import api

    scene = bpy_module.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", site="Greenwich",
                          time="2024-03-20T12:00")
    before = _sun_node(world)
    world.mie_sky.timezone = "Europe/Atlantis"
    assert world.mie_sky.sun_error and "Europe/Atlantis" in world.mie_sky.sun_status
    np.testing.assert_array_equal(_sun_node(world), before)  # the last good sun stays
    with pytest.raises(RuntimeError, match="Europe/Atlantis"):  # the operator's error report
        bpy_module.ops.world.mie_sky_bake()
    np.testing.assert_array_equal(_sun_node(world), before)
    world.mie_sky.timezone = "Europe/London"
    assert not world.mie_sky.sun_error


def test_properties_have_tooltips_and_angles_in_radians(bpy_module, addon):
    bpy = bpy_module
    rna = bpy.types.World.bl_rna.properties["mie_sky"].fixed_type.bl_rna
    for prop in rna.properties:
        if prop.identifier in ("rna_type", "name") or prop.is_hidden:
            continue
        assert prop.description, f"{prop.identifier} has no tooltip"
    for name in ("sun_elevation", "sun_azimuth", "north_offset", "latitude", "longitude"):
        p = rna.properties[name]
        assert p.subtype == "ANGLE" and p.unit == "ROTATION", name
    for name in ("altitude", "elevation"):
        assert "metres" in rna.properties[name].description
    for name in ("time_of_day", "ltst"):
        assert "hours" in rna.properties[name].description


class _Layout:
    """A stand-in for UILayout that checks every drawn property exists."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = self.use_property_decorate = False
        self.scale_y = 1.0

    def _child(self, *a, **k):
        return _Layout(self.log)

    row = column = box = split = _child

    def prop(self, data, name, **kw):
        assert name in data.bl_rna.properties, name
        self.log.append(name)

    def label(self, **kw):
        self.log.append(("label", kw.get("text")))

    def operator(self, idname, **kw):
        mod, op = idname.split(".")
        assert op in dir(getattr(__import__("bpy").ops, mod)), idname
        self.log.append(idname)
        return type("Op", (), {})()


def test_panel_draws_in_every_mode(bpy_module, addon):
    bpy = bpy_module
    from blender_addon import api
    from blender_addon.ui import WORLD_PT_mie_sky

    scene = bpy.context.scene
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0)
    ctx = type("Ctx", (), {"world": world, "scene": scene})()
    drawn = {}
    for source, body, mode in [("MANUAL", "earth", "SOL"), ("PLACE_TIME", "earth", "SOL"),
                               ("PLACE_TIME", "mars", "SOL"), ("PLACE_TIME", "mars", "MSD"),
                               ("PLACE_TIME", "mars", "UTC")]:
        s = world.mie_sky
        s.sun_source, s.body, s.mars_mode = source, body, mode
        log = []
        panel = type("P", (), {"layout": _Layout(log)})()
        WORLD_PT_mie_sky.draw(panel, ctx)
        WORLD_PT_mie_sky.draw_header(panel, ctx)
        drawn[(source, body, mode)] = log
    assert "sun_elevation" in drawn[("MANUAL", "earth", "SOL")]
    assert {"site", "time_of_day", "timezone"} <= set(drawn[("PLACE_TIME", "earth", "SOL")])
    assert {"mission", "sol", "ltst"} <= set(drawn[("PLACE_TIME", "mars", "SOL")])
    assert "mission" not in drawn[("PLACE_TIME", "mars", "MSD")]
    assert "timezone" in drawn[("PLACE_TIME", "mars", "UTC")]
    assert "world.mie_sky_bake" in drawn[("MANUAL", "earth", "SOL")]


@pytest.mark.parametrize("variant", ["nodes", "osl", "sky_view"])
def test_setup_sky_variants_ground_and_aerial_perspective(bpy_module, addon, variant):
    """The API builds either shader variant, the chosen ground mode and, on request, the
    aerial perspective in every material (with its AOVs)."""
    from blender_addon import api
    from shader_nodes.aerial import AERIAL_GROUP, AOVS

    bpy = bpy_module
    scene = bpy.context.scene
    mat = bpy.data.materials.new("m")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    mesh = bpy.data.meshes.new("cube")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [(0, 1, 2)])
    mesh.materials.append(mat)
    scene.collection.objects.link(bpy.data.objects.new("cube", mesh))
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 90.0, variant=variant,
                          ground="transparent", aerial_perspective=True)
    nodes = world.node_tree.nodes
    if variant == "osl":
        assert any(n.type == "SCRIPT" for n in nodes) and scene.cycles.shading_system
    else:
        group = next(n for n in nodes if n.type == "GROUP").node_tree
        assert group["mie_sky_ground"] == "transparent"
    assert world.mie_sky.sky_variant == variant.upper() and world.mie_sky.ground == "TRANSPARENT"
    assert any(n.type == "GROUP" and n.node_tree.name == AERIAL_GROUP for n in mat.node_tree.nodes)
    assert {a.name for a in scene.view_layers[0].aovs} >= set(AOVS)
    # Moving the sun moves the aerial perspective's sun as well.
    api.set_sun(world, 45.0, 90.0)
    z = bpy.data.node_groups[AERIAL_GROUP].nodes["Mie Sky Sun"].inputs[2].default_value
    assert z == pytest.approx(math.sin(math.radians(45.0)), abs=1e-6)
    with pytest.raises(Exception, match="sky variant 'glsl'"):
        api.setup_sky(scene, "earth-rayleigh", "preview", variant="glsl")
    if variant == "sky_view":  # from space: a clear error, and the world is left as it was
        before = [n.name for n in world.node_tree.nodes]
        with pytest.raises(Exception, match="the sky view needs an observer inside"):
            api.setup_sky(scene, "earth-rayleigh", "preview", altitude_m=500_000.0,
                          variant="sky_view")
        assert [n.name for n in world.node_tree.nodes] == before
        assert world.mie_sky.altitude == 0.0


def test_artist_knobs_rebake_only_what_they_change(bpy_module, addon, cache_dir):
    """Overrides change the bake (a new bundle) and reach the tables: more dust, a brighter
    ground; a bad knob is refused before anything changes."""
    from blender_addon import api
    from mie_core.lut.bundle import load_bundle

    bpy = bpy_module
    scene = bpy.context.scene
    base = api.setup_sky(scene, "mars-dust", "preview", 30.0, 0.0)
    plain = load_bundle(base.mie_sky.bundle)
    world = api.setup_sky(scene, "mars-dust", "preview", 30.0, 0.0,
                          overrides={"particle_amount": 3.0, "ground_albedo": 0.4})
    dusty = load_bundle(world.mie_sky.bundle)
    assert dusty.path != plain.path
    assert world.mie_sky.particle_amount == pytest.approx(3.0) and world.mie_sky.use_ground_albedo
    dust = lambda b: next(c for c in b.metadata["constituents"] if c["name"] == "dust")
    assert np.allclose(np.array(dust(dusty)["beta_sca"]), 3.0 * np.array(dust(plain)["beta_sca"]))
    assert dusty.metadata["ground_albedo"] == pytest.approx(0.4)
    # Optical lengths do not depend on amounts, the optics are cached per unit amount: only
    # the scattering re-ran.
    assert dusty.metadata["stages_cached"] == {"optics": True, "transmittance": True,
                                               "single_scattering": False,
                                               "coarse_single_scattering": False,
                                               "multiple_scattering": False}
    with pytest.raises(Exception, match="ground_albedo = 1.5 is out of range"):
        api.setup_sky(scene, "mars-dust", "preview", overrides={"ground_albedo": 1.5})
    assert scene.world.mie_sky.bundle == str(dusty.path)  # the last good sky stays


def test_panel_knobs_save_as_a_user_preset(bpy_module, addon, cache_dir, tmp_path, monkeypatch):
    """Save as Preset writes the preset with its knobs as a data file, lists it in the
    panel's presets, switches the world to it with the knobs reset, and bakes the same
    atmosphere the knobs gave (the same dust optics)."""
    from blender_addon import api
    from blender_addon.properties import _preset_items
    from mie_core.lut.bundle import load_bundle

    monkeypatch.setenv("MIE_SKY_USER_PRESETS", str(tmp_path / "presets"))
    bpy = bpy_module
    scene = bpy.context.scene
    world = api.setup_sky(scene, "mars-dust", "preview", 30.0, 0.0,
                          overrides={"particle_amount": 3.0})
    knobbed = load_bundle(world.mie_sky.bundle)
    assert bpy.ops.world.mie_sky_save_preset(name="dusty-mars", description="Dusty") == {"FINISHED"}
    assert (tmp_path / "presets" / "dusty-mars.toml").is_file()
    items = {i[0]: i[2] for i in _preset_items(world.mie_sky, bpy.context)}
    assert items["dusty-mars"].startswith("Dusty")
    s = world.mie_sky
    assert s.preset == "dusty-mars" and s.particle_amount == 1.0 and s.stale
    assert bpy.ops.world.mie_sky_bake() == {"FINISHED"}
    saved = load_bundle(s.bundle)
    dust = lambda b: next(c for c in b.metadata["constituents"] if c["name"] == "dust")
    assert np.allclose(dust(saved)["beta_sca"], dust(knobbed)["beta_sca"])
    # a second save under the same name is refused unless asked to overwrite
    with pytest.raises(RuntimeError, match="exists"):
        bpy.ops.world.mie_sky_save_preset(name="dusty-mars")
    assert bpy.ops.world.mie_sky_save_preset(name="dusty-mars", overwrite=True) == {"FINISHED"}


def test_camera_height_adds_to_the_observer_altitude(bpy_module, addon, tmp_path):
    """With Add Camera Height the sky is built for the camera's z; moving the camera makes
    the next render re-bake for the new height."""
    from blender_addon import api
    from blender_addon.world_state import needs_bake

    bpy = bpy_module
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.location = (0.0, 0.0, 1500.0)
    bpy.context.view_layer.update()
    world = api.setup_sky(scene, "earth-rayleigh", "preview", 20.0, 0.0, altitude_m=10.0,
                          use_camera_height=True)
    group = next(n.node_tree for n in world.node_tree.nodes if n.type == "GROUP")
    assert group["mie_sky_altitude"] == pytest.approx(1510.0)
    assert not needs_bake(world)
    cam.location.z = 3000.0
    bpy.context.view_layer.update()
    assert needs_bake(world)
