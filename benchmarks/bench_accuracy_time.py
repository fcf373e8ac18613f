"""What accuracy costs (issue 13): bake time and memory per preset and quality tier against
the error of the sky from ``python -m mie_core sky`` relative to the independent truth.

    python benchmarks/bench_accuracy_time.py                        # 4 presets × preview, production
    python benchmarks/bench_accuracy_time.py --presets mars-dust --tiers preview,production,reference
    python benchmarks/bench_accuracy_time.py --plot-only            # redraw from the JSON

Two measurements per preset and tier, each in its own process with a fresh, empty stage
cache (nothing reused):

- **time and memory**: the bake of the tier's *own* wavelengths (preview: 680, 550, 440 nm;
  production and reference: 15 from 360 to 830 nm), as the add-on bakes it
  (``bench_precompute.bake_in_child``: wall time of ``bake()``, CPU time and peak RSS of that process; on a shared
  machine the wall time grows with the load, the CPU time much less);
- **error**: ``python -m mie_core sky --tier T --wavelengths 680,550,440`` (the tier's table
  sizes, orders and steps at the truth's three wavelengths; ``bench_truth.project_radiance``)
  against the truth of ``bench_truth`` at its 68 directions: order 1 from the direct
  single-scattering integral, orders ≥ 2 from the Monte Carlo (cached in
  ``benchmarks/truth-cache``, committed: 1.7 MB, ~33 min of Monte Carlo to regenerate; same
  sampling settings, so the same cache entries). Its wall time (bake of the three
  wavelengths plus evaluation) is printed as "3-λ s".

Per direction: r(λ) = ours/truth − 1 at 680/550/440 nm; "mean" is the mean over directions
of mean_λ |r|, "max" the largest max_λ |r|; ΔE2000: both spectra → Blender RGB with
``spectral_to_rgb_weights`` for the three wavelengths → XYZ, normalised by the truth's
luminance, → CIELAB (D65) → CIEDE2000 (colour-science). Daytime: sun above the horizon
(elevations 60°, 30°, 15°, 4°, 1.2°) and view above the horizon (44 directions); twilight:
sun at 0°, −1°, −2.5°, −4° and −4.7° (22 directions, the −1°, −2.5° and −4.7° suns
chosen between the former production axis's μ_s texels, see ``bench_truth.directions``). The two 10 km rays below the horizon count in neither.
The Monte Carlo's own 1σ (target 0.3 %) is the floor under these errors.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_precompute import bake_in_child  # noqa: E402
from bench_truth import (WAVELENGTHS, build_parser, directions, project_radiance,  # noqa: E402
                         truth_values)

PRESETS = ("earth-bruneton", "earth-clear", "earth-haze", "mars-dust")
TIER_MARKERS = {"preview": "o", "production": "s", "reference": "^"}


def groups(dirs):
    """{group: [direction, ...]}: daytime (sun and view above the horizon), twilight."""
    day = [d for d in dirs if d[2] < 90.0 and d[3] < 90.0]
    twi = [d for d in dirs if d[2] >= 90.0]
    return {"all": list(dirs), "daytime": day, "twilight": twi}


def colour_setup(preset):
    from mie_core.color.colour_science import import_colour
    colour = import_colour()

    from mie_core.atmosphere.spec import load_preset
    from mie_core.color.spectrum import spectral_to_rgb_weights, xyz_to_rgb_matrix

    planet = load_preset(preset).planet
    w = spectral_to_rgb_weights(WAVELENGTHS, planet.solar_irradiance, planet.sun_distance_au)
    to_xyz = np.linalg.inv(xyz_to_rgb_matrix()) @ w  # 3 × 3: radiance samples → XYZ (/683)
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    return to_xyz, white


def metrics(preset, dirs, truth, ours):
    """Per direction: relative errors (3,), ΔE2000; then per group summaries."""
    from mie_core.color.colour_science import import_colour
    colour = import_colour()

    to_xyz, white = colour_setup(preset)
    per = {}
    for d in dirs:
        t = truth[d][0]
        o = ours[d[1:]]
        rel = o / t - 1.0
        xt, xo = to_xyz @ t, to_xyz @ o
        y = xt[1]
        de = float(colour.delta_E(colour.XYZ_to_Lab(xo / y, white),
                                  colour.XYZ_to_Lab(xt / y, white), method="CIE 2000"))
        per[d] = {"rel": rel, "mean": float(np.mean(np.abs(rel))),
                  "max": float(np.max(np.abs(rel))), "de": de,
                  "sigma": float(np.max(truth[d][1] / np.abs(t)))}
    out = {}
    for name, ds in groups(dirs).items():
        worst = max(ds, key=lambda d: per[d]["max"])
        worst_de = max(ds, key=lambda d: per[d]["de"])
        i = int(np.argmax(np.abs(per[worst]["rel"])))
        out[name] = {
            "directions": len(ds),
            "mean_rel_error": float(np.mean([per[d]["mean"] for d in ds])),
            "max_rel_error": float(max(per[d]["max"] for d in ds)),
            "mean_dE2000": float(np.mean([per[d]["de"] for d in ds])),
            "max_dE2000": float(max(per[d]["de"] for d in ds)),
            "worst_direction": worst[0], "worst_wavelength_nm": WAVELENGTHS[i],
            "worst_rel_error": float(per[worst]["rel"][i]),
            "worst_dE2000_direction": worst_de[0],
            "truth_sigma_median": float(np.median([per[d]["sigma"] for d in ds])),
            "truth_sigma_max": float(max(per[d]["sigma"] for d in ds)),
        }
    rows = [{"direction": d[0], "altitude_m": d[1], "sun_zenith_deg": d[2],
             "view_zenith_deg": d[3], "azimuth_deg": d[4], "truth": truth[d][0].tolist(),
             "truth_se": truth[d][1].tolist(), "ours": ours[d[1:]].tolist(),
             "rel_error": per[d]["rel"].tolist(), "dE2000": per[d]["de"]} for d in dirs]
    return out, rows


def pct(x):
    return f"{100 * x:.2f}" if x < 0.1 else f"{100 * x:.1f}"


def worst(g):
    return (f"{g['worst_direction']} @ {g['worst_wavelength_nm']:.0f} nm "
            f"({100 * g['worst_rel_error']:+.1f} %)")


def print_table(results, file=sys.stdout):
    print("\n| preset | tier | bake s (own λ) | CPU s | peak MiB | 3-λ s | daytime err % mean / max "
          "| daytime ΔE2000 mean / max | twilight err % mean / max | twilight ΔE2000 mean / max "
          "| worst daytime direction | worst twilight direction |", file=file)
    print("|---|---|---|---|---|---|---|---|---|---|---|---|", file=file)
    for r in results:
        d, t = r["errors"]["daytime"], r["errors"]["twilight"]
        print(f"| {r['preset']} | {r['tier']} | {r['bake_s']:.1f} | {r.get('cpu_s', float('nan')):.1f} | "
              f"{r['peak_mib']:.0f} | "
              f"{r['sky3_s']:.1f} | {pct(d['mean_rel_error'])} / {pct(d['max_rel_error'])} | "
              f"{d['mean_dE2000']:.2f} / {d['max_dE2000']:.2f} | "
              f"{pct(t['mean_rel_error'])} / {pct(t['max_rel_error'])} | "
              f"{t['mean_dE2000']:.2f} / {t['max_dE2000']:.2f} | "
              f"{worst(d)} | {worst(t)} |", file=file, flush=True)


def plot(results, path, machine):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    presets = list(dict.fromkeys(r["preset"] for r in results))
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, group in zip(axes, ("daytime", "twilight")):
        for k, preset in enumerate(presets):
            rs = sorted((r for r in results if r["preset"] == preset), key=lambda r: r["bake_s"])
            x = [r["bake_s"] for r in rs]
            c = colours[k % len(colours)]
            for key, ls, lab in (("mean_rel_error", "-", "mean"), ("max_rel_error", "--", "max")):
                y = [100 * r["errors"][group][key] for r in rs]
                ax.plot(x, y, ls, color=c, lw=1.3,
                        label=f"{preset} ({lab})")
                for xi, yi, r in zip(x, y, rs):
                    ax.plot(xi, yi, TIER_MARKERS.get(r["tier"], "x"), color=c,
                            mfc=c if key == "mean_rel_error" else "white")
        sig = [100 * r["errors"][group]["truth_sigma_median"] for r in results]
        ax.axhline(np.median(sig), color="0.6", lw=0.8, ls=":")
        ax.text(min(r["bake_s"] for r in results),
                np.median(sig) * 1.08, "truth 1σ (median)", color="0.45", fontsize=7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("bake time, own wavelengths [s] (log)")
        ax.set_title({"daytime": "daytime (sun and view above the horizon)",
                      "twilight": "twilight (sun 0° to −4.7°)"}[group], fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
    axes[0].set_ylabel("|ours / truth − 1| at 680/550/440 nm [%]")
    handles = [plt.Line2D([], [], color="k", ls="-", label="mean over directions"),
               plt.Line2D([], [], color="k", ls="--", label="max over directions and λ")]
    handles += [plt.Line2D([], [], color="k", marker=m, ls="", label=t)
                for t, m in TIER_MARKERS.items() if any(r["tier"] == t for r in results)]
    handles += [plt.Line2D([], [], color=colours[k % len(colours)], label=p)
                for k, p in enumerate(presets)]
    axes[0].legend(handles=handles, fontsize=7, loc="upper right", ncol=2)
    fig.suptitle(f"Accuracy against the truth vs bake time ({machine})", fontsize=10)
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--tiers", default="preview,production")
    ap.add_argument("--reference", default="",
                    help="comma-separated presets that also get the reference tier")
    ap.add_argument("--max-paths", type=int, default=2 ** 19,
                    help="Monte Carlo paths per wavelength at most (the committed truth "
                         "cache's setting, as bench_truth's default)")
    ap.add_argument("--json", default=str(ROOT / "out" / "accuracy_time.json"))
    ap.add_argument("--plot", default=str(ROOT / "docs" / "accuracy_time.png"))
    ap.add_argument("--plot-only", action="store_true", help="redraw table and plot from --json")
    ap.add_argument("--append", action="store_true",
                    help="keep the other presets' and tiers' results already in --json")
    args = ap.parse_args(argv)

    targs = build_parser().parse_args([])  # bench_truth's sampling settings: same cache keys
    targs.max_paths, targs.verbose = args.max_paths, True
    machine = (f"{platform.machine()}, {os.cpu_count()} cores shared with other work, "
               f"Python {platform.python_version()}, numpy {np.__version__}")
    if args.plot_only:
        data = json.loads(Path(args.json).read_text())
        print_table(data["results"])
        plot(data["results"], args.plot, data["machine"]["short"])
        print(f"wrote {args.plot}")
        return 0

    from tests.truth.atmosphere import from_preset

    dirs = directions()
    print(f"bench_accuracy_time: {len(dirs)} directions, λ {WAVELENGTHS} nm; machine: "
          f"{machine}; load average {os.getloadavg()[0]:.1f}", flush=True)
    reference = [p for p in args.reference.split(",") if p]
    results = []
    if args.append and Path(args.json).is_file():
        results += json.loads(Path(args.json).read_text())["results"]
    tmp = Path(tempfile.mkdtemp(prefix="bench_accuracy_time_"))
    t_start = time.time()
    data = {"machine": {"short": f"{os.cpu_count()} cores, Python {platform.python_version()}",
                        "description": machine, "platform": platform.platform()},
            "wavelengths_nm": WAVELENGTHS, "truth": {"target": targs.target,
                                                     "max_paths": targs.max_paths,
                                                     "seed": targs.seed},
            "results": results}
    try:
        for preset in [p for p in args.presets.split(",") if p]:
            t0 = time.time()
            truth = truth_values(from_preset(preset, WAVELENGTHS), dirs, "all", targs,
                                 Path(targs.cache_dir))
            print(f"{preset}: truth {time.time() - t0:.0f} s", flush=True)
            tiers = [t for t in args.tiers.split(",") if t]
            if preset in reference and "reference" not in tiers:
                tiers.append("reference")
            for tier in tiers:
                own = bake_in_child(preset, tier, tmp / f"{preset}-{tier}")
                shutil.rmtree(tmp / f"{preset}-{tier}", ignore_errors=True)
                shutil.rmtree(tmp / f"{preset}-{tier}-stages", ignore_errors=True)
                t1 = time.time()
                cache3 = tmp / f"{preset}-{tier}-3l-stages"
                ours = project_radiance(preset, tier, dirs, cache=cache3)
                sky3 = time.time() - t1
                shutil.rmtree(cache3, ignore_errors=True)
                errs, rows = metrics(preset, dirs, truth, ours)
                rec = {"preset": preset, "tier": tier, "bake_s": own["total"],
                       "stage_s": own["timings"], "cpu_s": own.get("cpu_s"),
                       "peak_mib": own["peak_mib"], "sky3_s": sky3,
                       "errors": errs, "rows": rows}
                results[:] = [r for r in results if (r["preset"], r["tier"]) != (preset, tier)]
                results.append(rec)
                a = errs["all"]
                print(f"  {tier}: bake {own['total']:.1f} s, {own['peak_mib']:.0f} MiB; 3-λ sky "
                      f"{sky3:.1f} s; err mean {pct(errs['daytime']['mean_rel_error'])} % "
                      f"(day) / {pct(errs['twilight']['mean_rel_error'])} % (twilight), worst "
                      f"{a['worst_direction']} {100 * a['worst_rel_error']:+.1f} %", flush=True)
                Path(args.json).parent.mkdir(parents=True, exist_ok=True)
                Path(args.json).write_text(json.dumps(data, indent=1))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print(f"\nmachine: {machine}; total {time.time() - t_start:.0f} s")
    print("bake s / peak MiB: the tier's own wavelengths (preview 3, production and reference "
          "15), fresh stage cache, own process; 3-λ s and errors: `sky --wavelengths "
          "680,550,440` at the tier's sizes, also from scratch")
    sig = [r["errors"]["all"]["truth_sigma_median"] for r in results]
    if sig:
        print(f"truth (Monte Carlo) 1σ: median {100 * np.median(sig):.2f} % of the radiance")
    print_table(results)
    data["total_s"] = time.time() - t_start
    Path(args.json).write_text(json.dumps(data, indent=1))
    plot(results, args.plot, data["machine"]["short"])
    print(f"wrote {args.json}, {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
