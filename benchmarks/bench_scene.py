"""The scene the render benchmarks share: a 90° camera looking towards the sun (south),
10° below the horizon, over a diffuse ground plane lit by the world (so that world sampling
matters), Cycles CPU at the given resolution and samples; and Blender's built-in Sky
Texture (Multiple Scattering, no sun disc) as the world to compare with."""
from __future__ import annotations

import argparse
import math
import os
import platform
import tempfile
from pathlib import Path


def bench_setup(doc: str, name: str, count: str, count_default: int):
    """The set-up the render benchmarks share: their options (``--resolution``,
    ``--samples``, ``--preset`` and ``--<count>``), a fresh bundle cache and output folder,
    Blender, the machine line, and the preset's production bundle. Returns ``(args, width,
    height, bpy, bundle, out_folder)``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument(f"--{count}", type=int, default=count_default)
    ap.add_argument("--preset", default="earth-bruneton")
    args = ap.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    os.environ.setdefault("MIE_SKY_CACHE", tempfile.mkdtemp(prefix=f"{name}_"))
    import bpy

    from blender_addon.api import ensure_bundle

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Blender {bpy.app.version_string}, "
          f"Cycles CPU, {width}x{height}, {args.samples} spp, {getattr(args, count)} {count}, "
          f"{args.preset} production")
    bundle = ensure_bundle(args.preset, "production")
    return args, width, height, bpy, bundle, Path(tempfile.mkdtemp(prefix=f"{name}_out_"))


def bench_scene(bpy, width: int, height: int, samples: int):
    """Empty the file and build the benchmark scene. Returns the scene."""
    from blender_addon.api import configure_cycles

    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    cam.data.angle = math.radians(90)
    cam.rotation_euler = (math.radians(80), 0.0, math.radians(180))  # towards the sun
    scene.collection.objects.link(cam)
    scene.camera = cam
    configure_cycles(scene, width, height, samples)
    bpy.ops.mesh.primitive_plane_add(size=200.0, location=(0, 0, -1.0))
    return scene


def new_world(bpy, name: str):
    """A new world with nodes (always on, and deprecated, from Blender 5.0)."""
    world = bpy.data.worlds.new(name)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    return world


def builtin_sky(bpy, elevation_deg: float = 20.0):
    """(world, Sky Texture node): the built-in sky, with the same fixed importance map as
    ours (512)."""
    world = new_world(bpy, "builtin")
    tree = world.node_tree
    sky = tree.nodes.new("ShaderNodeTexSky")
    types = [e.identifier for e in sky.bl_rna.properties["sky_type"].enum_items]
    sky.sky_type = "MULTIPLE_SCATTERING" if "MULTIPLE_SCATTERING" in types else "NISHITA"
    sky.sun_disc = False
    sky.sun_elevation = math.radians(elevation_deg)
    tree.links.new(sky.outputs["Color"], tree.nodes["Background"].inputs["Color"])
    world.cycles.sampling_method = "MANUAL"
    world.cycles.sample_map_resolution = 512
    return world, sky
