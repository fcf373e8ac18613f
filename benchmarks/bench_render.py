"""Benchmark of the world shader (issue 5): Cycles CPU render time and noise at equal
resolution and samples for Blender's built-in Sky Texture (Multiple Scattering), our node
sky, our OSL sky and our sky view, in one run, as ratios to the built-in; plus the cost of
Cycles' automatic world importance map against our fixed one.

The worlds: the node sky with the observer at 2 m (four lookups per 4D table) and exactly on
an r slice of the tables (0 m: two lookups, what a 3D table sliced at that altitude would
need); the sky view (:mod:`mie_core.runtime.sky_view`: the sky pre-sliced at the camera's altitude)
for the sun it was built for (anchor images: one lookup per image) and with the sun moved
0.5° after building (an animation's frames: two tiles blended); the sky view and the node
sky on one atlas image (what EEVEE gets: :mod:`mie_core.lut.atlas`).

    python benchmarks/bench_render.py [--resolution 320x180] [--samples 64] [--rounds 5]

All worlds render in one scene (camera towards the sun, 20° up; a diffuse ground plane lit by
the world), round after round, so that drifts of the machine's speed (±15 % between runs
here) hit every world alike; the table gives the fastest and the median round. Noise: two
renders with different seeds; σ(a − b)/√2 relative to the mean pixel value.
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

    args, width, height, bpy, bundle, tmp = bench_setup(__doc__, "bench_render", "rounds", 5)
    from bench_scene import bench_scene, builtin_sky, new_world
    from blender_addon.api import sun_direction
    from render_helpers import render_exr
    from shader_nodes import build_world, set_sun_direction
    from shader_nodes.osl import build_osl_world
    from shader_nodes.sky_view import build_sky_view_world
    from shader_nodes.world import _ensure_oslquery

    sun = sun_direction(20.0, 180.0)

    scene = bench_scene(bpy, width, height, args.samples)

    def new(name):
        return new_world(bpy, name)

    def builtin():
        return builtin_sky(bpy, 20.0)[0]

    def moved(world):
        set_sun_direction(world, sun_direction(20.5, 180.0))
        return world

    _ensure_oslquery()
    worlds = {
        BUILTIN: (builtin(), False),
        "Mie Sky nodes (observer at 2 m: 4 lookups per 4D table)":
            (build_world(bundle, new("nodes"), altitude=2.0, sun_direction=sun), False),
        "Mie Sky nodes, observer on a table slice (0 m: 2 lookups per 4D table)":
            (build_world(bundle, new("slice"), altitude=0.0, sun_direction=sun), False),
        "Mie Sky OSL": (None, True),  # built last: it needs the OSL shading system on
        "Mie Sky View at 2 m, its own sun (lighting rays: 1 lookup; camera rays: anchor images)":
            (build_sky_view_world(bundle, new("view"), altitude=2.0, sun_direction=sun), False),
        "Mie Sky View at 2 m, sun moved 0.5° (animation: 2 tiles per image)":
            (moved(build_sky_view_world(bundle, new("moved"), altitude=2.0, sun_direction=sun)), False),
        "Mie Sky View at 2 m, its own sun, atlas (EEVEE: one image)":
            (build_sky_view_world(bundle, new("view atlas"), altitude=2.0, sun_direction=sun,
                                  atlas=True), False),
        "Mie Sky nodes at 2 m, atlas (EEVEE: one image)":
            (build_world(bundle, new("nodes atlas"), altitude=2.0, sun_direction=sun,
                         atlas=True), False),
    }
    scene.cycles.shading_system = True
    worlds["Mie Sky OSL"] = (build_osl_world(bundle, new("osl"), altitude=2.0, sun_direction=sun), True)
    times = {name: [] for name in worlds}
    for rnd in range(args.rounds):
        for name, (world, osl) in worlds.items():
            scene.cycles.shading_system = osl
            scene.world = world
            if rnd == 0:
                render_exr(bpy, scene, tmp / "warm.exr")  # kernel load, world map build
            t0 = time.perf_counter()
            render_exr(bpy, scene, tmp / "a.exr")
            times[name].append(time.perf_counter() - t0)
    noise = {}
    for name, (world, osl) in worlds.items():
        scene.cycles.shading_system = osl
        scene.world = world
        scene.cycles.seed = 0
        a = render_exr(bpy, scene, tmp / "a.exr")
        scene.cycles.seed = 7
        b = render_exr(bpy, scene, tmp / "b.exr")
        scene.cycles.seed = 0
        noise[name] = float(np.std(a - b) / math.sqrt(2) / max(np.mean(a), 1e-12))
    base = min(times[BUILTIN])
    print("\n| world | render time (s): fastest / median | ratio to built-in (fastest) | noise at equal samples |")
    print("|---|---|---|---|")
    for name, t in times.items():
        print(f"| {name} | {min(t):.2f} / {np.median(t):.2f} | {min(t) / base:.2f}× | {100 * noise[name]:.2f} % |")

    print("\nWorld importance map (Mie Sky nodes):")
    print("| map | render time (s) |")
    print("|---|---|")
    scene.cycles.shading_system = False
    world = worlds["Mie Sky nodes (observer at 2 m: 4 lookups per 4D table)"][0]
    scene.world = world
    for label, mode in (("automatic", "AUTOMATIC"), ("manual 512", "MANUAL")):
        world.cycles.sampling_method = mode
        render_exr(bpy, scene, tmp / "warm.exr")
        t0 = time.perf_counter()
        render_exr(bpy, scene, tmp / "a.exr")
        print(f"| {label} | {time.perf_counter() - t0:.2f} |")


if __name__ == "__main__":
    main()
