"""Benchmark of an animated sun (issue 5): Cycles CPU time per frame of a sunset with the
sky view blending tiles (a render-farm worker without the add-on) against the sky view
re-anchored on every frame's sun (the add-on's frame handler while rendering:
:func:`blender_addon.api.reanchor_sky_view`, timed with the render), and Blender's built-in
Sky Texture for scale.

    python benchmarks/bench_animation.py [--resolution 320x180] [--samples 64] [--frames 5]

The scene is bench_render.py's (camera towards the sun, a diffuse ground plane); the sun
sinks from 20° by 0.5° a frame. Frames alternate between the worlds, so drifts of the
machine's speed hit all alike; the table gives the mean time per frame.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main():
    from bench_scene import bench_setup

    args, width, height, bpy, bundle, tmp = bench_setup(__doc__, "bench_animation", "frames", 5)
    from bench_scene import bench_scene, builtin_sky, new_world
    from blender_addon.api import reanchor_sky_view, sun_direction
    from render_helpers import render_exr
    from shader_nodes import set_sun_direction
    from shader_nodes.sky_view import build_sky_view_world

    scene = bench_scene(bpy, width, height, args.samples)
    builtin, sky = builtin_sky(bpy)
    first = sun_direction(20.0, 180.0)
    tiles = build_sky_view_world(bundle, new_world(bpy, "tiles"), altitude=2.0, sun_direction=first)
    anchored = build_sky_view_world(bundle, new_world(bpy, "anchored"), altitude=2.0,
                                    sun_direction=first)

    def frame_builtin(d, elevation):
        sky.sun_elevation = math.radians(elevation)
        scene.world = builtin

    def frame_tiles(d, elevation):
        set_sun_direction(tiles, d)
        scene.world = tiles

    def frame_anchored(d, elevation):
        reanchor_sky_view(anchored, d)
        scene.world = anchored

    worlds = {"built-in Sky Texture (multiple scattering)": frame_builtin,
              "Sky View, tiles (no add-on on the worker)": frame_tiles,
              "Sky View, re-anchored per frame (add-on), re-anchor included": frame_anchored}
    for setup in worlds.values():  # warm: kernels, the sky view's tiles
        setup(first, 20.0)
        render_exr(bpy, scene, tmp / "warm.exr")
    times = {name: [] for name in worlds}
    for k in range(1, args.frames + 1):
        elevation = 20.0 - 0.5 * k
        d = sun_direction(elevation, 180.0)
        for name, setup in worlds.items():
            t0 = time.perf_counter()
            setup(d, elevation)
            render_exr(bpy, scene, tmp / "a.exr")
            times[name].append(time.perf_counter() - t0)
    base = sum(times["built-in Sky Texture (multiple scattering)"]) / args.frames
    print("\n| world | time per frame (s) | ratio to built-in |")
    print("|---|---|---|")
    for name, t in times.items():
        mean = sum(t) / len(t)
        print(f"| {name} | {mean:.2f} | {mean / base:.2f}× |")


if __name__ == "__main__":
    main()
