"""How far the atlas worlds (EEVEE: every table in one image,
:mod:`mie_core.lut.atlas`) render from the normal worlds, in Cycles CPU.

An equirectangular panorama (near-zero pixel filter, so each pixel looks along one
direction) of each world and its atlas twin, at suns from 60° to −4°; the relative
difference per pixel, max and mean, away from the sun (10°) and the horizon (6°), and over
the whole sky.

    python benchmarks/bench_atlas.py [--resolution 128x64] [--samples 4] [--tier preview]
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="128x64")
    ap.add_argument("--samples", type=int, default=4)
    ap.add_argument("--tier", default="preview")
    args = ap.parse_args()
    width, height = (int(v) for v in args.resolution.split("x"))
    os.environ.setdefault("MIE_SKY_CACHE", tempfile.mkdtemp(prefix="bench_atlas_"))
    import bpy

    from blender_addon.api import ensure_bundle, sun_direction
    from render_helpers import pixel_directions, render_exr, tiny_panorama
    from shader_nodes import build_world, set_sun_direction
    from shader_nodes.sky_view import build_sky_view_world

    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Blender {bpy.app.version_string}, "
          f"Cycles CPU, {width}x{height}, {args.samples} spp, {args.tier} tier")
    tmp = Path(tempfile.mkdtemp(prefix="bench_atlas_out_"))
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    tiny_panorama(bpy, scene, width, height, args.samples)
    dirs = pixel_directions(bpy, scene, tmp)
    print("\n| preset | world | sun ° | away from sun and horizon: max / mean % | whole sky: max / mean % |")
    print("|---|---|---|---|---|")
    for preset in ("earth-clear", "mars-dust"):
        bundle = ensure_bundle(preset, args.tier)
        for variant in ("sky view", "sky view, sun moved 0.4°", "nodes"):
            build = build_world if variant == "nodes" else build_sky_view_world
            for elevation in (60.0, 20.0, 3.0, -4.0):
                sun = sun_direction(elevation, 30.0)
                renders = []
                for atlas in (False, True):
                    scene.world = build(bundle, altitude=200.0, sun_direction=sun, atlas=atlas)
                    if "moved" in variant:
                        set_sun_direction(scene.world, sun_direction(elevation - 0.4, 30.0))
                    renders.append(render_exr(bpy, scene, tmp / "sky.exr"))
                normal, atlas = renders
                rel = np.abs(atlas - normal) / np.maximum(normal, 1e-12)
                keep = (np.abs(dirs[..., 2]) > math.sin(math.radians(6)))
                keep &= dirs @ sun < math.cos(math.radians(10))
                lit = normal > 1e-6 * normal.max()  # the night side of a twilight sky is ~0
                print(f"| {preset} | {variant} | {elevation:g} | {100 * rel[keep].max():.4f} / "
                      f"{100 * rel[keep].mean():.4f} | {100 * rel[lit].max():.4f} / "
                      f"{100 * rel[lit].mean():.4f} |")


if __name__ == "__main__":
    main()
