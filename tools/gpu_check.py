"""Check every world variant on this machine's Cycles GPU backends (issue 16 item 3).

For each GPU backend Cycles finds (OptiX, CUDA, HIP, Metal, oneAPI, from the Cycles add-on's
preferences), renders the Earth and Mars benchmark scenes (benchmarks/bench_scene.py: a
camera towards the sun over a diffuse ground plane the world lights) with each world
variant on the GPU and on the CPU, and

- compares the GPU render with the CPU render at the same seed: the mean over pixels of
  |GPU − CPU| / CPU, against the same statistic between two CPU seeds (the noise); a
  variant passes when the GPU differs from the CPU by at most 1.5 × the noise and the
  image means agree within 1 %;
- times it on the GPU (fastest of ``--rounds`` interleaved rounds, after a warm-up render
  that loads the kernels) against Blender's built-in Sky Texture on the same GPU.

Variants Cycles cannot run on a backend are reported as skipped with the reason (OSL runs
on the CPU and OptiX only). Prints a table; exit status 0 when every variant passes, 1 when
one fails, 3 when there is no GPU backend (nothing was checked).

    tools/gpu_check.sh [--resolution 320x180] [--samples 64] [--rounds 3] [--tier preview]
                       [--backend OPTIX] [--cpu-as-gpu]

``--cpu-as-gpu`` runs the whole check with the CPU in the GPU's place (every difference is
then 0): a check of this script itself on a machine without a GPU.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "tests"))

#: Cycles' GPU backends, in the order they are tried.
BACKENDS = ("OPTIX", "CUDA", "HIP", "METAL", "ONEAPI")
#: Where Cycles runs OSL shaders (of the GPU backends, OptiX only).
OSL_BACKENDS = ("OPTIX", "CPU")  # CPU: the --cpu-as-gpu self-check
#: The scenes: preset and sun elevation [°].
SCENES = (("earth-clear", 20.0), ("mars-dust", 10.0))
#: A variant passes when the GPU differs from the CPU by at most this many times the CPU's
#: own seed-to-seed difference (a GPU render is another sample sequence at worst) ...
NOISE_FACTOR = 1.5
#: ... and the image means agree within this (a wrong lookup shifts the mean; noise does not).
MAX_BIAS = 0.01
NO_GPU = 3


def gpu_backends(bpy, wanted=None) -> list[tuple[str, list[str]]]:
    """(backend, device names) of each Cycles GPU backend with at least one device here."""
    prefs = bpy.context.preferences.addons["cycles"].preferences
    found = []
    for backend in (wanted,) if wanted else BACKENDS:
        try:
            prefs.compute_device_type = backend
        except TypeError:  # not compiled into this Blender, or not this platform's
            continue
        prefs.refresh_devices()
        devices = [d for d in prefs.devices if d.type == backend]
        if devices:
            found.append((backend, [d.name for d in devices]))
    return found


def use_backend(bpy, scene, backend: str | None) -> None:
    """Render ``scene`` on ``backend``'s devices (all of them), or on the CPU for None."""
    if backend in (None, "CPU"):
        scene.cycles.device = "CPU"
        return
    prefs = bpy.context.preferences.addons["cycles"].preferences
    prefs.compute_device_type = backend
    prefs.refresh_devices()
    for d in prefs.devices:
        d.use = d.type == backend
    scene.cycles.device = "GPU"


def worlds(bpy, bundle, elevation: float) -> dict:
    """name → (function building the world, uses OSL)."""
    from bench_scene import builtin_sky, new_world
    from blender_addon.api import sun_direction
    from shader_nodes import build_world
    from shader_nodes.osl import build_osl_world
    from shader_nodes.sky_view import build_sky_view_world

    sun = sun_direction(elevation, 180.0)
    return {
        "built-in Sky Texture": (lambda: builtin_sky(bpy, elevation)[0], False),
        "sky view": (lambda: build_sky_view_world(bundle, new_world(bpy, "view"), 2.0, sun), False),
        "sky view, atlas": (lambda: build_sky_view_world(bundle, new_world(bpy, "view atlas"),
                                                         2.0, sun, atlas=True), False),
        "nodes": (lambda: build_world(bundle, new_world(bpy, "nodes"), 2.0, sun), False),
        "nodes, atlas": (lambda: build_world(bundle, new_world(bpy, "nodes atlas"), 2.0, sun,
                                             atlas=True), False),
        "OSL": (lambda: build_osl_world(bundle, new_world(bpy, "osl"), 2.0, sun), True),
    }


def mean_rel_diff(a: np.ndarray, b: np.ndarray) -> float:
    """Mean over pixels of |a − b| / b (luminance-like: the channel sum)."""
    sa, sb = a.sum(axis=-1), b.sum(axis=-1)
    keep = sb > 1e-6 * sb.max()
    return float(np.mean(np.abs(sa - sb)[keep] / sb[keep]))


def check(bpy, backend: str, args, tmp: Path) -> list[dict]:
    """Render every scene and variant on ``backend`` and the CPU. Returns the table rows."""
    from bench_scene import bench_scene
    from blender_addon.api import ensure_bundle
    from render_helpers import render_exr
    from shader_nodes.world import _ensure_oslquery

    _ensure_oslquery()
    width, height = (int(v) for v in args.resolution.split("x"))
    rows = []
    for preset, elevation in SCENES:
        bundle = ensure_bundle(preset, args.tier)
        scene = bench_scene(bpy, width, height, args.samples)
        built, skipped = {}, {}
        for name, (build, osl) in worlds(bpy, bundle, elevation).items():
            if osl and backend not in OSL_BACKENDS:
                skipped[name] = f"Cycles runs OSL on the CPU and OptiX only, not {backend}"
                continue
            scene.cycles.shading_system = osl
            built[name] = (build(), osl)

        def render(name, device, seed, label):
            world, osl = built[name]
            scene.world = world
            scene.cycles.shading_system = osl
            scene.cycles.seed = seed
            use_backend(bpy, scene, device)
            return render_exr(bpy, scene, tmp / f"{label}.exr")

        times = {name: [] for name in built}
        for rnd in range(args.rounds):  # interleaved: drifts of the GPU's clock hit all alike
            for name in built:
                if rnd == 0:
                    render(name, backend, 0, "warm")  # kernels, world importance map
                t0 = time.perf_counter()
                render(name, backend, 0, "timed")
                times[name].append(time.perf_counter() - t0)
        base = min(times["built-in Sky Texture"])
        for name in built:
            gpu = render(name, backend, 0, "gpu")
            cpu0 = render(name, None, 0, "cpu0")
            cpu1 = render(name, None, 1, "cpu1")
            diff, noise = mean_rel_diff(gpu, cpu0), mean_rel_diff(cpu1, cpu0)
            bias = float(gpu.sum() / max(cpu0.sum(), 1e-30) - 1.0)
            ok = bool(np.all(np.isfinite(gpu))) and diff <= NOISE_FACTOR * noise \
                and abs(bias) <= MAX_BIAS
            rows.append(dict(preset=preset, variant=name, time=min(times[name]),
                             ratio=min(times[name]) / base, diff=diff, noise=noise, bias=bias,
                             verdict="ok" if ok else "FAIL"))
        rows += [dict(preset=preset, variant=name, verdict=f"skipped: {why}")
                 for name, why in skipped.items()]
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolution", default="320x180")
    ap.add_argument("--samples", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--tier", default="preview")
    ap.add_argument("--backend", choices=BACKENDS, help="check this backend only")
    ap.add_argument("--cpu-as-gpu", action="store_true",
                    help="the CPU in the GPU's place: checks this script without a GPU")
    args = ap.parse_args()
    os.environ.setdefault("MIE_SKY_CACHE", tempfile.mkdtemp(prefix="gpu_check_"))
    import bpy

    found = [("CPU", ["the CPU, standing in for a GPU"])] if args.cpu_as_gpu \
        else gpu_backends(bpy, args.backend)
    if not found:
        tried = args.backend or ", ".join(BACKENDS)
        print(f"gpu_check: no Cycles GPU backend on this machine (tried {tried} in Blender "
              f"{bpy.app.version_string}): nothing checked", file=sys.stderr)
        return NO_GPU
    tmp = Path(tempfile.mkdtemp(prefix="gpu_check_out_"))
    failed = False
    for backend, devices in found:
        print(f"\n{backend}: {', '.join(devices)}; Blender {bpy.app.version_string}, "
              f"{args.resolution}, {args.samples} spp, {args.tier} tier, fastest of "
              f"{args.rounds} rounds; pass: GPU−CPU ≤ {NOISE_FACTOR}× CPU noise, "
              f"|bias| ≤ {100 * MAX_BIAS:g} %")
        print("| scene | world | GPU time (s) | ratio to built-in | GPU−CPU mean rel. diff | "
              "CPU noise (seed 0 vs 1) | mean bias | verdict |")
        print("|---|---|---|---|---|---|---|---|")
        for r in check(bpy, backend, args, tmp):
            if "time" not in r:
                print(f"| {r['preset']} | {r['variant']} | – | – | – | – | – | {r['verdict']} |")
                continue
            failed |= r["verdict"] != "ok"
            print(f"| {r['preset']} | {r['variant']} | {r['time']:.2f} | {r['ratio']:.2f}× | "
                  f"{100 * r['diff']:.2f} % | {100 * r['noise']:.2f} % | "
                  f"{100 * r['bias']:+.2f} % | {r['verdict']} |")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
