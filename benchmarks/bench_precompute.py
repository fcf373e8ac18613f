"""Benchmark of the bake (issue 4): time per stage, peak memory and error against the
``reference`` tier, for Earth and Mars at each quality tier; and the error of Hillaire's
multiple-scattering approximation against the full iteration.

    python benchmarks/bench_precompute.py [--presets earth-bruneton,mars-dust] [--quick]

Each bake runs in its own process (so its peak memory is its own) without a stage cache.
Errors are over a fixed set of view directions seen from 10 m above the ground (view zenith
0–89°, five azimuths from the sun, sun zenith 20–85°), evaluated from each bundle's RGB
tables exactly as the world shader sees them: relative luminance error and CIEDE2000
(colour-science), with both colours normalised by the reference luminance of that direction.
"""
from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

CHILD = r"""
import json, resource, sys, time
sys.path.insert(0, {root!r})
from mie_core.atmosphere.bake import bake
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import load_preset
t0 = time.perf_counter()
path = bake(load_preset({preset!r}), resolve_settings({tier!r}, **{overrides!r}), {out!r},
            cache_dir={out!r} + "-stages")  # a fresh, empty stage cache: everything is computed
meta = json.load(open(str(path) + "/metadata.json"))
use = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({{"timings": meta["timings_s"], "total": time.perf_counter() - t0,
                  "peak_mib": use.ru_maxrss / 1024, "cpu_s": use.ru_utime + use.ru_stime,
                  "user_s": use.ru_utime, "system_s": use.ru_stime}}))
"""


def bake_in_child(preset, tier, out, root=ROOT, **overrides):
    """Bake ``preset`` at ``tier`` into ``out`` in a fresh process, with the code of the
    checkout ``root`` first on its path and an empty stage cache (``out`` + "-stages");
    its stage times, wall time (``total``), CPU times and peak RSS."""
    code = CHILD.format(root=str(root), preset=preset, tier=tier, out=str(out), overrides=overrides)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def directions():
    from mie_core.frames import direction_from_angles

    vz = np.radians([0, 30, 60, 75, 85, 89])
    az = np.radians([0, 45, 90, 135, 180])
    vz, az = np.meshgrid(vz, az, indexing="ij")
    return direction_from_angles(vz, az).reshape(-1, 3)


def errors(bundle, reference):
    """(mean, max) relative luminance error and (mean, max) ΔE2000 against ``reference``."""
    from mie_core.color.colour_science import import_colour
    colour = import_colour()

    from mie_core.frames import direction_from_angles
    from mie_core.runtime.evaluate import sky_rgb
    from mie_core.color.spectrum import xyz_to_rgb_matrix

    rgb_to_xyz = np.linalg.inv(xyz_to_rgb_matrix())
    dirs = directions()
    lum, de = [], []
    for sun_zenith in (20, 50, 70, 85):
        sun = direction_from_angles(np.radians(sun_zenith), 0.0)
        a = sky_rgb(bundle, dirs, sun, 10.0) @ rgb_to_xyz.T
        b = sky_rgb(reference, dirs, sun, 10.0) @ rgb_to_xyz.T
        y = b[:, 1:2]
        lum.append(np.abs(a[:, 1] - b[:, 1]) / b[:, 1])
        white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
        de.append(colour.delta_E(colour.XYZ_to_Lab(a / y, white), colour.XYZ_to_Lab(b / y, white),
                                 method="CIE 2000"))
    lum, de = np.concatenate(lum), np.concatenate(de)
    return lum.mean(), lum.max(), de.mean(), de.max()


def main():
    from mie_core.lut.bundle import load_bundle

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="earth-bruneton,mars-dust")
    ap.add_argument("--quick", action="store_true", help="skip the reference tier (errors "
                    "against production instead)")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"{__import__('os').cpu_count()} cores, Python {platform.python_version()}, "
          f"numpy {np.__version__}")
    tiers = ["preview", "production"] + ([] if args.quick else ["reference"])
    ref_tier = tiers[-1]
    tmp = Path(tempfile.mkdtemp(prefix="bench_precompute_"))
    print("\n| preset | tier | optics | transmittance | single | multiple | total (s) | peak MiB "
          f"| lum. err mean / max | ΔE2000 mean / max (vs {ref_tier}) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for preset in args.presets.split(","):
        results = {t: bake_in_child(preset, t, tmp / f"{preset}-{t}") for t in tiers}
        reference = load_bundle(tmp / f"{preset}-{ref_tier}")
        for t in tiers:
            r = results[t]
            tm = r["timings"]
            err = errors(load_bundle(tmp / f"{preset}-{t}"), reference)
            print(f"| {preset} | {t} | {tm['optics']:.1f} | {tm['transmittance']:.1f} | "
                  f"{tm['single_scattering']:.1f} | {tm['multiple_scattering']:.1f} | "
                  f"{r['total']:.1f} | {r['peak_mib']:.0f} | {100 * err[0]:.2f} % / "
                  f"{100 * err[1]:.2f} % | {err[2]:.2f} / {err[3]:.2f} |", flush=True)
    print("\nHillaire (2020) against the full iteration, production tier:")
    print("| preset | multiple-scattering time (s): full / Hillaire | lum. err mean / max | ΔE2000 mean / max |")
    print("|---|---|---|---|")
    for preset in ("earth-clear", "earth-haze", "mars-dust"):
        full = bake_in_child(preset, "production", tmp / f"{preset}-full")
        hil = bake_in_child(preset, "production", tmp / f"{preset}-hillaire",
                            multiple_scattering="hillaire")
        err = errors(load_bundle(tmp / f"{preset}-hillaire"), load_bundle(tmp / f"{preset}-full"))
        print(f"| {preset} | {full['timings']['multiple_scattering']:.1f} / "
              f"{hil['timings']['multiple_scattering']:.1f} | {100 * err[0]:.1f} % / "
              f"{100 * err[1]:.1f} % | {err[2]:.2f} / {err[3]:.2f} |", flush=True)


if __name__ == "__main__":
    main()
