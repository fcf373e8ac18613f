"""Helpers for render tests: tiny Cycles CPU renders read back as float arrays, and the
exact view direction of every pixel (rendered from a world that emits its direction), so
rendered pixels can be compared with the numpy evaluator at the same directions."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from mie_core.lut.bundle import read_exr


def direction_world(bpy):
    """A world whose colour is the view direction (Texture Coordinate → Generated)."""
    world = bpy.data.worlds.new("directions")
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) from 5.0
        world.use_nodes = True
    tree = world.node_tree
    tree.nodes.clear()
    coords = tree.nodes.new("ShaderNodeTexCoord")
    background = tree.nodes.new("ShaderNodeBackground")
    output = tree.nodes.new("ShaderNodeOutputWorld")
    tree.links.new(coords.outputs["Generated"], background.inputs["Color"])
    tree.links.new(background.outputs["Background"], output.inputs["Surface"])
    return world


def render_exr(bpy, scene, path: Path) -> np.ndarray:
    """Render the scene to a 32-bit EXR and return its RGB as an (H, W, 3) array, row 0 at
    the top of the image."""
    from blender_addon.api import render_still

    scene.view_settings.view_transform = "Standard"
    scene.view_settings.exposure = 0.0
    render_still(scene, path)
    channels = read_exr(path)
    rgba = channels.get("RGBA", channels.get("RGB"))
    return rgba[::-1, :, :3]  # read_exr puts row 0 at the bottom


def tiny_panorama(bpy, scene, width=64, height=32, samples=4):
    """A 64 × 32 equirectangular Cycles CPU set-up with a near-zero pixel filter, so every
    sample of a pixel looks along (almost) the same direction."""
    from blender_addon.api import add_panorama_camera, configure_cycles

    add_panorama_camera(scene)
    configure_cycles(scene, width, height, samples)
    scene.cycles.filter_width = 0.01


def pixel_directions(bpy, scene, tmp_path: Path) -> np.ndarray:
    """Unit view direction of every pixel of the scene's camera, (H, W, 3)."""
    world = scene.world
    scene.world = direction_world(bpy)
    d = render_exr(bpy, scene, tmp_path / "directions.exr")
    scene.world = world
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def skip_osl_renders_on_old_bpy(bpy) -> None:
    """bpy 4.2's Python module segfaults in Cycles' render call for an OSL world (measured
    here with bpy 4.2.0; 5.0.1 renders it): skip OSL renders there rather than crash the run."""
    import pytest

    if bpy.app.version < (4, 4, 0):
        pytest.skip(f"bpy {bpy.app.version_string}: Cycles segfaults rendering OSL in the module")


def tile_blend_reference(bundle, layout, view_dirs, sun, ground: str = "lit") -> np.ndarray:
    """What a sky view shows at a sun off its anchor, from the evaluator: the renderer
    blends the two tiles around the sun linearly (``sky_view.tile_blend``), each tile the
    evaluator's light at its own μ_s (the tables' μ_s texels blended by the cubic of the
    log, as the tiles are made) for the rays' own μ and ν. The sky view may differ from
    this only by resampling the tiles over (μ, ν)."""
    from mie_core.ops import NUMPY, NumpyOps
    from mie_core.runtime import sky_view as sv
    from mie_core.runtime.evaluate import SkyModel, sky_radiance

    model = SkyModel.from_bundle(bundle)
    ops = NumpyOps({n: bundle.image(n) for n in model.table_names()})
    v, s = np.asarray(view_dirs, float), np.asarray(sun, float)
    mu, nu = v[..., 2], np.clip(v @ s, -1.0, 1.0)
    i, f = sv.tile_blend(layout, NUMPY, float(s[2]))
    tiles = layout.tile_mu_s()[int(i):int(i) + 2]
    a, b = (sky_radiance(model, ops, layout.radius, mu, np.full_like(mu, m), nu, ground, True)
            for m in tiles)
    return a * (1.0 - f) + b * f
