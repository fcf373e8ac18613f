"""Benchmark of the world shader (issue 5): Cycles CPU render time and noise at equal
resolution and samples for Blender's built-in Sky Texture (Multiple Scattering), our node
sky and our OSL sky, in one run, as ratios to the built-in; plus the cost of Cycles'
automatic world importance map against our fixed one, and of slicing the 4D table at the
camera altitude: an observer exactly on an r slice of the table (the ground, 0 m) needs 2
lookups per 4D table instead of 4 (2 m); the sky view (:mod:`mie_core.sky_view`) slices
the sky at the camera's altitude and needs one lookup per image for the shot's sun.

    python benchmarks/bench_render.py [--resolution 320x180] [--samples 16] [--repeats 3]

Noise: two renders with different seeds; σ(a − b)/√2 relative to the mean pixel value.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--samples", type=int, default=16)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--preset", default="earth-bruneton")
    args = ap.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    os.environ.setdefault("MIE_SKY_CACHE", tempfile.mkdtemp(prefix="bench_render_"))
    import bpy

    from blender_addon.api import configure_cycles, ensure_bundle, sun_direction
    from render_helpers import render_exr
    from shader_nodes import build_world
    from shader_nodes.osl import build_osl_world
    from shader_nodes.sky_view import build_sky_view_world
    from shader_nodes.world import _ensure_oslquery, set_sun_direction

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Blender {bpy.app.version_string}, "
          f"Cycles CPU, {width}x{height}, {args.samples} spp, best of {args.repeats}")
    bundle = ensure_bundle(args.preset, "production")
    sun = sun_direction(20.0, 180.0)
    tmp = Path(tempfile.mkdtemp(prefix="bench_render_out_"))

    def scene_with(world_builder, osl=False, importance="MANUAL"):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        cam.data.angle = math.radians(90)
        cam.rotation_euler = (math.radians(80), 0.0, math.radians(180))  # towards the sun
        scene.collection.objects.link(cam)
        scene.camera = cam
        configure_cycles(scene, width, height, args.samples)
        scene.cycles.shading_system = osl
        scene.world = world_builder()
        scene.world.cycles.sampling_method = importance
        if importance == "MANUAL":
            scene.world.cycles.sample_map_resolution = 512
        # Something to light, so that world sampling matters: a diffuse ground plane.
        bpy.ops.mesh.primitive_plane_add(size=200.0, location=(0, 0, -1.0))
        return scene

    def builtin():
        world = bpy.data.worlds.new("builtin")
        tree = world.node_tree
        if bpy.app.version < (5, 0, 0):
            world.use_nodes = True
            tree = world.node_tree
        sky = tree.nodes.new("ShaderNodeTexSky")
        types = [e.identifier for e in sky.bl_rna.properties["sky_type"].enum_items]
        sky.sky_type = "MULTIPLE_SCATTERING" if "MULTIPLE_SCATTERING" in types else "NISHITA"
        sky.sun_disc = False
        sky.sun_elevation = math.radians(20.0)
        tree.links.new(sky.outputs["Color"], tree.nodes["Background"].inputs["Color"])
        return world

    variants = {
        "built-in Sky Texture (multiple scattering)": (builtin, False),
        "Mie Sky nodes": (lambda: build_world(bundle, altitude=2.0, sun_direction=sun), False),
        "Mie Sky nodes, observer on a table slice (0 m: 2 lookups per 4D table)":
            (lambda: build_world(bundle, altitude=0.0, sun_direction=sun), False),
        "Mie Sky OSL": (lambda: build_osl_world(bundle, altitude=2.0, sun_direction=sun), True),
        "Mie Sky View (sky pre-sliced at 2 m; sun at its anchor: 1 lookup per image)":
            (lambda: build_sky_view_world(bundle, altitude=2.0, sun_direction=sun), False),
        "Mie Sky View, sun moved 0.5° off its anchor (2 lookups per image)":
            (lambda: moved(build_sky_view_world(bundle, altitude=2.0, sun_direction=sun)), False),
    }

    def moved(world):
        set_sun_direction(world, sun_direction(20.5, 180.0))
        return world

    _ensure_oslquery()
    results = {}
    for name, (builder, osl) in variants.items():
        scene = scene_with(builder, osl)
        render_exr(bpy, scene, tmp / "warm.exr")  # kernel load, world map build
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            a = render_exr(bpy, scene, tmp / "a.exr")
            times.append(time.perf_counter() - t0)
        scene.cycles.seed = 7
        b = render_exr(bpy, scene, tmp / "b.exr")
        noise = float(np.std(a - b) / math.sqrt(2) / max(np.mean(a), 1e-12))
        results[name] = (min(times), noise)
    base = results["built-in Sky Texture (multiple scattering)"][0]
    print("\n| world | render time (s) | ratio to built-in | noise at equal samples |")
    print("|---|---|---|---|")
    for name, (t, noise) in results.items():
        print(f"| {name} | {t:.2f} | {t / base:.2f}× | {100 * noise:.2f} % |")

    print("\nWorld importance map (Mie Sky nodes):")
    print("| map | render time (s) |")
    print("|---|---|")
    for label, mode in (("automatic", "AUTOMATIC"), ("manual 512", "MANUAL")):
        scene = scene_with(lambda: build_world(bundle, altitude=2.0, sun_direction=sun), False, mode)
        render_exr(bpy, scene, tmp / "warm.exr")
        t0 = time.perf_counter()
        render_exr(bpy, scene, tmp / "a.exr")
        print(f"| {label} | {time.perf_counter() - t0:.2f} |")


if __name__ == "__main__":
    main()
