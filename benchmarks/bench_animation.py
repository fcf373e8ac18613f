"""Benchmark of an animated sun (issues 5 and 17): Cycles CPU time per frame of a sunset with
the sky view as a render-farm worker without the add-on renders it — blending tiles (sun keys
only), or reading the anchor frames that Bake Sun Animation writes with the sun keys
(:mod:`blender_addon.anchor_frames`: each keyed frame's anchor images as image sequences,
the anchor sun keyed on the same frames) — against the sky view re-anchored on every frame's
sun (the add-on's frame handler while rendering: :func:`blender_addon.api.reanchor_sky_view`,
timed with the render), and Blender's built-in Sky Texture for scale.

    python benchmarks/bench_animation.py [--resolution 320x180] [--samples 64] [--frames 5]

The scene is bench_render.py's (camera towards the sun, a diffuse ground plane); the sun
sinks from 20° by 0.5° a frame. Frames alternate between the worlds, so drifts of the
machine's speed hit all alike; the table gives the fastest and the median time per frame
and their ratios to the built-in's, and the noise at equal samples (σ of two renders with
different seeds, /√2, relative to the mean pixel, on the last frame). Also printed: the
anchor frames' bake time and disk size per frame.
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

BUILTIN = "built-in Sky Texture (multiple scattering)"


def main():
    from bench_scene import bench_setup

    args, width, height, bpy, bundle, tmp = bench_setup(__doc__, "bench_animation", "frames", 5)
    from bench_scene import bench_scene, builtin_sky, new_world
    from blender_addon.anchor_frames import write_anchor_frames
    from blender_addon.api import reanchor_sky_view, sun_direction
    from render_helpers import render_exr
    from shader_nodes import set_sun_direction
    from shader_nodes.sky_view import build_sky_view_world
    from shader_nodes.world import SUN_NODE

    scene = bench_scene(bpy, width, height, args.samples)
    builtin, sky = builtin_sky(bpy)
    first = sun_direction(20.0, 180.0)
    tiles = build_sky_view_world(bundle, new_world(bpy, "tiles"), altitude=2.0, sun_direction=first)
    anchored = build_sky_view_world(bundle, new_world(bpy, "anchored"), altitude=2.0,
                                    sun_direction=first)
    anchored["mie_sky_bundle"] = str(bundle.path)  # what build_sky records: re-anchoring reads it
    # The farm worker's world: the sun keyed on every frame (what Bake Sun Animation
    # writes), and the anchor frames for those keys.
    frames = list(range(1, args.frames + 1))
    suns = {k: sun_direction(20.0 - 0.5 * k, 180.0) for k in frames}
    farm = build_sky_view_world(bundle, new_world(bpy, "anchor frames"), altitude=2.0,
                                sun_direction=first)
    farm["mie_sky_bundle"] = str(bundle.path)
    node = farm.node_tree.nodes[SUN_NODE]
    for k in frames:
        for i in range(3):
            node.inputs[i].default_value = float(suns[k][i])
            node.inputs[i].keyframe_insert("default_value", frame=k)
    t0 = time.perf_counter()
    seq = write_anchor_frames(scene, farm, frames, "CACHE")
    bake_s = (time.perf_counter() - t0) / len(frames)

    def frame_builtin(k, d, elevation):
        sky.sun_elevation = math.radians(elevation)
        scene.world = builtin

    def frame_tiles(k, d, elevation):
        set_sun_direction(tiles, d)
        scene.world = tiles

    def frame_farm(k, d, elevation):
        scene.world = farm
        scene.frame_set(k)

    def frame_anchored(k, d, elevation):
        reanchor_sky_view(anchored, d)
        scene.world = anchored

    worlds = {BUILTIN: frame_builtin,
              "Sky View, tiles (no add-on on the worker, sun keys only)": frame_tiles,
              "Sky View, anchor frames (no add-on on the worker, Bake Sun Animation)": frame_farm,
              "Sky View, re-anchored per frame (add-on), re-anchor included": frame_anchored}
    for setup in worlds.values():  # warm: kernels, the sky view's tiles
        setup(1, suns[1], 19.5)
        render_exr(bpy, scene, tmp / "warm.exr")
    times = {name: [] for name in worlds}
    for k in frames:
        elevation = 20.0 - 0.5 * k
        for name, setup in worlds.items():
            t0 = time.perf_counter()
            setup(k, suns[k], elevation)
            render_exr(bpy, scene, tmp / "a.exr")
            times[name].append(time.perf_counter() - t0)
    noise = {}
    k = frames[-1]
    for name, setup in worlds.items():
        setup(k, suns[k], 20.0 - 0.5 * k)
        scene.cycles.seed = 0
        a = render_exr(bpy, scene, tmp / "a.exr")
        scene.cycles.seed = 7
        b = render_exr(bpy, scene, tmp / "b.exr")
        scene.cycles.seed = 0
        noise[name] = float(np.std(a - b) / math.sqrt(2) / max(np.mean(a), 1e-12))
    fast, med = min(times[BUILTIN]), float(np.median(times[BUILTIN]))
    print("\n| world | time per frame (s): fastest / median | ratio to built-in: fastest / median | noise at equal samples |")
    print("|---|---|---|---|")
    for name, t in times.items():
        print(f"| {name} | {min(t):.2f} / {np.median(t):.2f} | {min(t) / fast:.2f}× / "
              f"{np.median(t) / med:.2f}× | {100 * noise[name]:.2f} % |")
    print(f"\nAnchor frames: {len(seq.names)} image sequences ({', '.join(seq.names)}), "
          f"{seq.bytes() / len(frames) / 1e6:.2f} MB and {bake_s:.2f} s to write per frame "
          f"({len(frames)} frames)")


if __name__ == "__main__":
    main()
