"""Render tests of the world shader and the sun (issue 5): Cycles CPU renders of Earth and
Mars skies agree with the numpy evaluator; the Sun lamp carries the transmitted sunlight.

References: the numpy evaluator (mie_core.runtime.evaluate) for the sky; for the sun, the spectral
model (mie_core.runtime.spectral_sky: E_sun(λ) T(λ) converted with the CIE functions), an
independent path from the RGB tables the lamp is set from; Cycles' documented radiance of
an angled Sun lamp's disc, strength / (π sin²(angle/2))."""
from __future__ import annotations

import math

import numpy as np
import pytest

from render_helpers import pixel_directions, render_exr, skip_osl_renders_on_old_bpy, tiny_panorama

pytestmark = pytest.mark.render
ALTITUDE = 200.0


@pytest.fixture(scope="module")
def _panorama_dirs(bpy_module, tmp_path_factory):
    """The tiny panorama's pixel directions (rendered once: they depend on the camera and
    the resolution only)."""
    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    tiny_panorama(bpy, bpy.context.scene)
    return pixel_directions(bpy, bpy.context.scene, tmp_path_factory.mktemp("dirs"))


@pytest.fixture
def panorama(bpy_module, _panorama_dirs):
    """A fresh tiny-panorama scene per test (other tests here read the home file, which
    removes the scene a longer-lived fixture would hold) and its pixel directions."""
    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    tiny_panorama(bpy, scene)
    return scene, _panorama_dirs


@pytest.mark.parametrize("variant", ["nodes", "osl", "sky_view", "sky_view_moved"])
@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
@pytest.mark.parametrize("elevation", [60.0, 10.0, 1.0, -4.0])
def test_sky_matches_evaluator(bpy_module, panorama, bundles, tmp_path, preset, elevation, variant):
    """Every variant within 2 % of the evaluator; "sky_view_moved" is the sky view with the
    sun moved 0.4° after the world was built (as in an animation: two tiles blended)."""
    from blender_addon.api import sun_direction
    from mie_core.runtime.evaluate import sky_rgb
    from shader_nodes import build_world, set_sun_direction
    from shader_nodes.osl import build_osl_world
    from shader_nodes.sky_view import build_sky_view_world

    if variant == "osl":
        skip_osl_renders_on_old_bpy(bpy_module)
    scene, dirs = panorama
    bundle = bundles[preset]
    sun = sun_direction(elevation, 30.0)
    build = {"osl": build_osl_world, "nodes": build_world}.get(variant, build_sky_view_world)
    scene.cycles.shading_system = variant == "osl"
    scene.world = build(bundle, altitude=ALTITUDE, sun_direction=sun, ground="lit")
    if variant == "sky_view_moved":
        sun = sun_direction(elevation - 0.4, 30.0)
        set_sun_direction(scene.world, sun)
    rendered = render_exr(bpy_module, scene, tmp_path / "sky.exr")
    if variant == "sky_view_moved":
        # Two tiles blended linearly (see test_sky_view.test_sky_view_matches_the_tables).
        from mie_core.runtime.sky_view import plan_layout
        from tests.render_helpers import tile_blend_reference

        # The world's layout (the tiles do not depend on its anchor sun).
        layout = plan_layout(bundle, ALTITUDE, "lit", sun)
        expected = tile_blend_reference(bundle, layout, dirs, sun)
    else:
        # The sky view's images blend the tables' μ_s texels and r slices by the cubic of the log, the
        # 4D worlds linearly.
        expected = sky_rgb(bundle, dirs, sun, ALTITUDE, ground="lit",
                           log_cubic=variant == "sky_view")
    keep = (np.abs(dirs[..., 2]) > math.sin(math.radians(6)))
    keep &= dirs @ sun < math.cos(math.radians(10))
    assert np.all(np.isfinite(rendered)) and rendered.min() >= 0
    rel = np.abs(rendered - expected)[keep] / np.maximum(expected[keep], 1e-12)
    assert rel.max() < 0.02, f"{variant} {preset} at {elevation}°: max relative error {rel.max():.4f}"
    below = dirs[..., 2] < -0.2
    assert expected[below].min() > 0  # the lit ground reflects sun and sky light


@pytest.mark.parametrize("variant", ["nodes", "osl", "sky_view"])
def test_sun_narrowed_bundle_renders_as_the_evaluator_says(bpy_module, panorama, tmp_path, variant):
    """A bake narrowed to suns above 40° (its μ_s axis cropped: the node, OSL and sky-view
    worlds read it through the shifted mapping) renders within 2 % of the evaluator on
    the same bundle, at 40° and 70°."""
    from blender_addon.api import sun_direction
    from mie_core.atmosphere.bake import bake
    from mie_core.lut.bundle import load_bundle
    from mie_core.runtime.evaluate import bundle_shape, sky_rgb
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from shader_nodes import build_world
    from shader_nodes.osl import build_osl_world
    from shader_nodes.sky_view import build_sky_view_world

    if variant == "osl":
        skip_osl_renders_on_old_bpy(bpy_module)
    settings = resolve_settings("preview", min_sun_elevation=math.radians(40.0))
    bundle = load_bundle(bake(load_preset("earth-haze"), settings, tmp_path / "narrow"))
    assert bundle_shape(bundle).mu_s_start > 0
    scene, dirs = panorama
    build = {"osl": build_osl_world, "nodes": build_world}.get(variant, build_sky_view_world)
    scene.cycles.shading_system = variant == "osl"
    for elevation in (40.0, 70.0):
        sun = sun_direction(elevation, 30.0)
        scene.world = build(bundle, altitude=ALTITUDE, sun_direction=sun, ground="lit")
        rendered = render_exr(bpy_module, scene, tmp_path / "sky.exr")
        expected = sky_rgb(bundle, dirs, sun, ALTITUDE, ground="lit",
                           log_cubic=variant == "sky_view")
        keep = (np.abs(dirs[..., 2]) > math.sin(math.radians(6)))
        keep &= dirs @ sun < math.cos(math.radians(10))
        rel = np.abs(rendered - expected)[keep] / np.maximum(expected[keep], 1e-12)
        assert rel.max() < 0.02, (variant, elevation, rel.max())
    scene.cycles.shading_system = False


@pytest.mark.parametrize("preset,elevation", [("earth-clear", 30.0), ("mars-dust", 5.0)])
def test_sun_lamp_carries_transmitted_sunlight(bpy_module, bundles, tmp_path, preset, elevation):
    from blender_addon.api import sun_direction
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from mie_core.runtime.spectral_sky import SpectralSky
    from shader_nodes.sun_lamp import update_sun_lamp

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    sun = sun_direction(elevation, 0.0)
    lamp = update_sun_lamp(scene, bundles[preset], sun, ALTITUDE)
    lamp_rgb = np.array(lamp.data.color) * lamp.data.energy

    spectral = SpectralSky(load_preset(preset), resolve_settings("preview"), tmp_path)
    r = spectral.shape.bottom_radius + ALTITUDE
    mu_s = math.sin(math.radians(elevation))
    normal = spectral.sun_irradiance(r, mu_s) / mu_s  # horizontal → facing the sun
    expected = spectral.rgb(normal)
    assert np.allclose(lamp_rgb, expected, rtol=0.02), (lamp_rgb, expected)
    # Its direction: the lamp shines along its local −Z, away from the sun.
    from mathutils import Vector

    bpy.context.view_layer.update()
    down = np.array(lamp.matrix_world.to_3x3() @ Vector((0, 0, -1)))
    assert np.allclose(down, -sun, atol=1e-5)

    # The disc the camera sees: radiance strength / (π sin²(angle/2)) in the lamp's colour.
    cam_data = bpy.data.cameras.new("sun cam")
    cam_data.angle = math.radians(1.5)
    cam = bpy.data.objects.new("sun cam", cam_data)
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.rotation_mode = "QUATERNION"
    cam.rotation_quaternion = Vector(sun).to_track_quat("-Z", "Y")  # cameras look along −Z
    world = bpy.data.worlds.new("black")
    world.color = (0.0, 0.0, 0.0)
    if world.node_tree is not None:  # Blender 5 worlds always have nodes
        world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.world = world
    from blender_addon.api import configure_cycles

    configure_cycles(scene, 33, 33, 4)
    scene.cycles.filter_width = 0.01
    img = render_exr(bpy, scene, tmp_path / "disc.exr")
    disc = lamp_rgb / (math.pi * math.sin(lamp.data.angle / 2) ** 2)
    assert np.allclose(img[16, 16], disc, rtol=0.02), (img[16, 16], disc)


@pytest.mark.parametrize("variant", ["nodes", "sky_view"])
@pytest.mark.parametrize("preset,elevation", [("earth-clear", 10.0), ("mars-dust", 30.0)])
def test_world_lights_a_diffuse_plane_as_the_tables_say(bpy_module, bundles, tmp_path, preset,
                                                        elevation, variant):
    """A white-ish diffuse plane lit by the world alone (no Sun lamp) shows albedo · E / π,
    E the irradiance the evaluator's sky gives a horizontal plane (summed over a Fibonacci
    lattice of 40 000 directions): within 2 % (the sky view's diffuse rays read its
    lighting image, the camera rays the sharp images)."""
    from blender_addon.api import configure_cycles, sun_direction
    from mie_core.runtime.evaluate import sky_rgb
    from shader_nodes import build_world
    from shader_nodes.sky_view import build_sky_view_world

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bundle = bundles[preset]
    sun = sun_direction(elevation, 30.0)
    build = build_sky_view_world if variant == "sky_view" else build_world
    scene.world = build(bundle, altitude=ALTITUDE, sun_direction=sun, ground="lit")
    bpy.ops.mesh.primitive_plane_add(size=100.0)
    plane = bpy.context.active_object
    material = bpy.data.materials.new("grey")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        material.use_nodes = True
    tree = material.node_tree
    tree.nodes.clear()
    diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
    albedo = 0.5
    diffuse.inputs["Color"].default_value = (albedo, albedo, albedo, 1.0)
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(diffuse.outputs[0], out.inputs["Surface"])
    plane.data.materials.append(material)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.type = "ORTHO"
    cam.location = (0.0, 0.0, 5.0)  # looking straight down (cameras look along −Z)
    scene.collection.objects.link(cam)
    scene.camera = cam
    configure_cycles(scene, 32, 32, 64)
    img = render_exr(bpy, scene, tmp_path / "plane.exr")

    k = np.arange(40000) + 0.5
    z = 1.0 - k / 40000  # the upper hemisphere, 2π / 40000 sr each
    a = np.pi * (1.0 + math.sqrt(5.0)) * k
    dirs = np.stack([np.sqrt(1 - z * z) * np.cos(a), np.sqrt(1 - z * z) * np.sin(a), z], -1)
    irradiance = (sky_rgb(bundle, dirs, sun, ALTITUDE, ground="lit",
                          log_cubic=variant == "sky_view") * z[:, None]).sum(0) * (
        2.0 * np.pi / len(z))
    expected = albedo * irradiance / np.pi
    got = img.reshape(-1, 3).mean(0)
    assert np.allclose(got, expected, rtol=0.02), (variant, got / expected - 1)


def test_a_mirror_shows_the_sharp_sky(bpy_module, bundles, tmp_path):
    """Glossy bounces see the sky as camera rays do: a perfect mirror (Glossy BSDF, white,
    roughness 0) reflecting the aureole 0.7°–4° from the sun matches the evaluator at the
    reflected directions within 2 % in the sky view. Its lighting image, which the other
    bounces read, is more than 2 % off there (checked below), so a mirror that read it
    would fail."""
    from blender_addon.api import sun_direction
    from mie_core.runtime import sky_view as sv
    from mie_core.runtime.evaluate import sky_rgb
    from shader_nodes.sky_view import build_sky_view_world

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    bundle = bundles["earth-clear"]
    sun = sun_direction(45.0, 0.0)  # due north, 45° up
    scene.world = build_sky_view_world(bundle, altitude=ALTITUDE, sun_direction=sun)
    bpy.ops.mesh.primitive_plane_add(size=200.0)
    mirror = bpy.data.materials.new("mirror")
    if bpy.app.version < (5, 0, 0):
        mirror.use_nodes = True
    tree = mirror.node_tree
    tree.nodes.clear()
    glossy = tree.nodes.new("ShaderNodeBsdfGlossy")
    glossy.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    glossy.inputs["Roughness"].default_value = 0.0
    out = tree.nodes.new("ShaderNodeOutputMaterial")
    tree.links.new(glossy.outputs[0], out.inputs["Surface"])
    bpy.context.active_object.data.materials.append(mirror)
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.angle = math.radians(8.0)
    cam.location = (0.0, -1.0, 1.0)
    cam.rotation_euler = (math.radians(45.0), 0.0, 0.0)  # north, 45° down onto the mirror
    scene.collection.objects.link(cam)
    scene.camera = cam
    from blender_addon.api import configure_cycles

    configure_cycles(scene, 32, 32, 16)
    scene.cycles.filter_width = 0.01
    dirs = pixel_directions(bpy, scene, tmp_path)  # the reflected directions
    rendered = render_exr(bpy, scene, tmp_path / "mirror.exr")
    expected = sky_rgb(bundle, dirs, sun, ALTITUDE, ground="lit", log_cubic=True)
    gamma = np.degrees(np.arccos(np.clip(dirs @ sun, -1.0, 1.0)))
    ring = (gamma > 0.7) & (gamma < 4.0)
    assert ring.sum() > 300
    rel = np.abs(rendered - expected)[ring] / expected[ring]
    assert rel.max() < 0.02, rel.max()
    layout = sv.plan_layout(bundle, ALTITUDE, "lit", sun)
    soft = sv.sky_view_rgb(bundle, layout, sv.compute_sky_view(bundle, layout, "anchor"),
                           dirs[ring], sun, lighting=True)
    assert (np.abs(soft - expected[ring]) / expected[ring]).max() > 0.02


@pytest.mark.parametrize("variant", ["nodes", "sky_view", "sky_view_moved"])
@pytest.mark.parametrize("preset", ["earth-clear", "mars-dust"])
@pytest.mark.parametrize("elevation", [30.0, 3.0])
def test_atlas_world_renders_as_the_normal_world(bpy_module, panorama, bundles, tmp_path,
                                                 preset, elevation, variant):
    """The atlas worlds (EEVEE: every table in one image) render in Cycles
    within 2 % of the normal worlds away from the sun (10°) and the horizon (6°), with one
    image instead of 5–6; "sky_view_moved": the sun moved 0.4° (the tiles)."""
    from blender_addon.api import sun_direction
    from blender_addon.world_state import world_images
    from shader_nodes import build_world, set_sun_direction
    from shader_nodes.sky_view import build_sky_view_world

    scene, dirs = panorama
    build = build_world if variant == "nodes" else build_sky_view_world
    sun = sun_direction(elevation, 30.0)
    scene.cycles.shading_system = False
    renders = []
    for atlas in (False, True):
        scene.world = build(bundles[preset], altitude=ALTITUDE, sun_direction=sun, atlas=atlas)
        if variant == "sky_view_moved":
            set_sun_direction(scene.world, sun_direction(elevation - 0.4, 30.0))
        assert (len(world_images(scene.world)) == 1) == atlas
        renders.append(render_exr(bpy_module, scene, tmp_path / f"atlas-{atlas}.exr"))
    normal, atlas = renders
    keep = (np.abs(dirs[..., 2]) > math.sin(math.radians(6)))
    keep &= dirs @ sun < math.cos(math.radians(10))
    assert np.all(np.isfinite(atlas)) and normal[keep].min() > 0
    rel = np.abs(atlas - normal)[keep] / normal[keep]
    assert rel.max() < 0.02, f"{variant} {preset} at {elevation}°: atlas off by {rel.max():.4f}"


@pytest.mark.parametrize("variant", ["nodes", "sky_view"])
def test_node_sky_renders_in_eevee(bpy_module, bundles, tmp_path, variant):
    """Smoke test: the node worlds compile and render in EEVEE in background mode (a
    shader that fails to compile renders magenta or black, a missing texture black).

    Before Blender 4.5 (measured on bpy 4.2.0; 4.5.3 renders 8 images and more) EEVEE
    Next's world shader samples at most 4 images ("Overlapping Sampler
    irradiance_atlas_tx … while merging eevee_surf_world") and our worlds use 5–13; from
    4.5 on it mipmaps their lookups (the Mars sky view 3–6× too bright on 5.0.1): every
    EEVEE world is built on one atlas image (needs_atlas), which must render and match
    Cycles."""
    from blender_addon.world_state import eevee_warning, world_images
    from shader_nodes import build_world
    from shader_nodes.sky_view import build_sky_view_world
    from shader_nodes.world import needs_atlas

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    engines = {e.identifier for e in scene.render.bl_rna.properties["engine"].enum_items}
    scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in engines else "BLENDER_EEVEE"
    atlas = needs_atlas(scene.render.engine)
    assert atlas  # every EEVEE (see needs_atlas)
    build = build_sky_view_world if variant == "sky_view" else build_world
    scene.world = build(bundles["earth-clear"], altitude=10.0,
                        sun_direction=(0.0, 0.5, math.sqrt(0.75)), atlas=atlas)
    assert len(world_images(scene.world)) == 1 if atlas else len(world_images(scene.world)) > 4
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    scene.camera = cam
    cam.rotation_euler = (math.radians(100), 0.0, 0.0)  # looking north, 10° up
    scene.render.resolution_x, scene.render.resolution_y = 32, 16
    assert eevee_warning(scene, scene.world) == ""
    scene.render.filter_size = 0.01  # each pixel along one direction, as in Cycles below
    scene.eevee.taa_render_samples = 1
    rgb = render_exr(bpy, scene, tmp_path / "eevee.exr")
    top = rgb[0].mean(axis=0)
    assert np.all(np.isfinite(rgb)) and 0.1 < top.mean() < 100, top
    assert top[2] > top[1] > top[0], f"EEVEE sky {top} is not blue (magenta = shader error)"
    if not atlas:
        return
    # The atlas world in EEVEE against the normal world in Cycles, away from the horizon
    # (the sun is outside the frame). Measured on 4.2.0: mean 0.07 %, max 1.1 %.
    from blender_addon.api import configure_cycles

    configure_cycles(scene, 32, 16, 4)
    scene.cycles.filter_width = 0.01
    dirs = pixel_directions(bpy, scene, tmp_path)
    scene.world = build(bundles["earth-clear"], altitude=10.0,
                        sun_direction=(0.0, 0.5, math.sqrt(0.75)))
    cycles = render_exr(bpy, scene, tmp_path / "cycles.exr")
    keep = dirs[..., 2] > math.sin(math.radians(6))
    assert keep.sum() > 200
    rel = np.abs(rgb - cycles)[keep] / cycles[keep]
    assert rel.mean() < 0.005 and np.percentile(rel, 99) < 0.02, (rel.mean(), rel.max())


def test_osl_sky_refuses_and_flags_missing_tables(bpy_module, bundles, tmp_path):
    skip_osl_renders_on_old_bpy(bpy_module)
    import shutil

    from mie_core.lut.bundle import load_bundle
    from mie_core.errors import BundleError
    from shader_nodes.osl import build_osl_world

    bpy_module.ops.wm.read_homefile(use_empty=True)
    scene = bpy_module.context.scene
    tiny_panorama(bpy_module, scene, 16, 8, 1)
    copy = tmp_path / "bundle"
    shutil.copytree(bundles["earth-clear"].path, copy)
    bundle = load_bundle(copy)
    scene.cycles.shading_system = True
    scene.world = build_osl_world(bundle, altitude=ALTITUDE, sun_direction=(0, 0.5, 0.866))
    (copy / "irradiance.exr").unlink()  # the file goes missing after the world was built
    img = render_exr(bpy_module, scene, tmp_path / "missing.exr")
    assert np.allclose(img.reshape(-1, 3).mean(axis=0), (1.0, 0.0, 1.0), atol=1e-3)  # magenta
    with pytest.raises(BundleError, match="irradiance.exr is missing"):
        build_osl_world(bundle, altitude=ALTITUDE)
    scene.cycles.shading_system = False


@pytest.mark.parametrize("preset", ["earth-haze", "mars-dust"])
def test_aerial_perspective_of_distant_planes(bpy_module, tmp_path, preset):
    """A grey plane 1, 10 and 50 km away takes the colour radiance-to-point predicts."""
    from mathutils import Vector

    from blender_addon.api import configure_cycles, sun_direction
    from mie_core.atmosphere.bake import bake
    from mie_core.lut.bundle import load_bundle
    from mie_core.runtime.evaluate import radiance_to_point_rgb
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from shader_nodes.aerial import build_aerial_group

    bpy = bpy_module
    bundle = load_bundle(bake(load_preset(preset), resolve_settings("preview"), tmp_path / "b"))
    sun = sun_direction(25.0, 120.0)
    grey = np.array([0.3, 0.3, 0.3])
    for distance in (1000.0, 10000.0, 50000.0):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        group = build_aerial_group(bundle, altitude=ALTITUDE, sun_direction=sun)
        view = np.array([0.0, math.cos(math.radians(3)), math.sin(math.radians(3))])
        mesh = bpy.data.meshes.new("plane")
        half = 0.05 * distance
        mesh.from_pydata([(-half, 0, -half), (half, 0, -half), (half, 0, half), (-half, 0, half)],
                         [], [(0, 1, 2, 3)])
        plane = bpy.data.objects.new("plane", mesh)
        plane.location = Vector(view * distance)
        plane.rotation_euler = (math.radians(3), 0.0, 0.0)  # face the camera
        scene.collection.objects.link(plane)
        mat = bpy.data.materials.new("grey")
        if bpy.app.version < (5, 0, 0):  # always on from 5.0
            mat.use_nodes = True
        tree = mat.node_tree
        tree.nodes.clear()
        ap = tree.nodes.new("ShaderNodeGroup")
        ap.node_tree = group
        ap.inputs["Color"].default_value = (*grey, 1.0)
        emission = tree.nodes.new("ShaderNodeEmission")
        out = tree.nodes.new("ShaderNodeOutputMaterial")
        tree.links.new(ap.outputs["Color"], emission.inputs["Color"])
        tree.links.new(emission.outputs["Emission"], out.inputs["Surface"])
        mesh.materials.append(mat)
        cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        cam.data.angle = math.radians(2.0)
        cam.data.clip_end = 1e6
        cam.rotation_mode = "QUATERNION"
        cam.rotation_quaternion = Vector(view).to_track_quat("-Z", "Y")
        scene.collection.objects.link(cam)
        scene.camera = cam
        configure_cycles(scene, 9, 9, 1)
        scene.cycles.filter_width = 0.01
        img = render_exr(bpy, scene, tmp_path / f"plane{distance:g}.exr")
        inscatter, t = radiance_to_point_rgb(bundle, view, distance, sun, ALTITUDE)
        expected = grey * t + inscatter
        assert np.allclose(img[4, 4], expected, rtol=0.02), (distance, img[4, 4], expected)
        if distance == 50000.0:
            assert np.all(t < 0.9) and np.all(inscatter > 0.02 * grey)  # it does fade


def test_sky_aov_holds_the_sky(bpy_module, bundles, tmp_path):
    """The world writes its sky to the AOV mie_sky: with nothing but sky in view the AOV
    equals the combined pass above the horizon (below it the AOV leaves out the lit ground
    and holds only the haze in front of it)."""
    import OpenEXR

    from shader_nodes import build_world
    from shader_nodes.aerial import enable_aovs

    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    tiny_panorama(bpy, scene, 16, 8, 1)
    scene.world = build_world(bundles["earth-clear"], altitude=ALTITUDE,
                              sun_direction=(0.0, 0.6, 0.8), ground="lit")
    enable_aovs(scene.view_layers[0])
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    if hasattr(settings, "media_type"):  # Blender 5: multilayer is a media type
        settings.media_type = "MULTI_LAYER_IMAGE"
    else:
        settings.file_format = "OPEN_EXR_MULTILAYER"
    scene.render.filepath = str(tmp_path / "aov.exr")
    bpy.ops.render.render(write_still=True)
    layers = {}
    with OpenEXR.File(str(tmp_path / "aov.exr")) as f:
        for part in f.parts:
            for name, ch in part.channels.items():
                layers[name] = np.asarray(ch.pixels)
    combined = next(v for k, v in layers.items() if k.endswith("Combined"))[..., :3]
    sky = next(v for k, v in layers.items() if k.endswith("mie_sky"))[..., :3]
    above = slice(0, sky.shape[0] // 2 - 1)  # EXR rows run from the top: the upper half
    assert np.allclose(sky[above], combined[above], rtol=1e-4, atol=1e-6)
    assert np.all(sky <= combined + 1e-6)  # the ground's own light is not in the AOV
