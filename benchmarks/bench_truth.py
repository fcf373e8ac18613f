"""The project's sky against an independent truth (issue 13): a table, not a test.

    python benchmarks/bench_truth.py --quick --presets mars-dust,earth-clear
    python benchmarks/bench_truth.py --presets mars-dust --orders 1        # single scattering
    python benchmarks/bench_truth.py --orders 2 --o2-quadrature            # second order
    python benchmarks/bench_truth.py --json out/bench_truth.json          # all presets

Truth (``tests/truth``, nothing of the project's precompute):

- ``--orders 1``: the direct single-scattering integral (deterministic; σ = 0, converged to
  < 1e-4, see tests/test_truth_single_scattering.py);
- ``--orders all`` (default): order 1 from that integral plus orders ≥ 2 from the Monte
  Carlo path tracer, run in batches of 2^16 paths per wavelength until the 1σ standard
  error is below ``--target`` of the total or ``--max-paths`` is reached; cached in
  ``benchmarks/truth-cache/`` (committed, so that a fresh checkout re-measures without
  ~33 min of Monte Carlo, 408 entries, 1.7 MB; key: preset content, direction, sampling settings, truth version:
  an entry of a changed preset or truth is simply not found);
- ``--orders 2``: the Monte Carlo's order 2 alone (and, with ``--o2-quadrature``, the
  deterministic order-2 quadrature at the zenith directions).

Ours: ``python -m mie_core sky --preset P --tier T ... --wavelengths 680,550,440 --json``
(with ``--orders 1`` / ``--orders 2`` for those comparisons; order 2 alone is
sky(orders 2) − sky(orders 1)), run as a subprocess with PYTHONPATH set to this
repository's root, one call per preset, tier and orders (all directions at once).

Both are the radiance of the sky without the sun's disc; for rays that hit the ground the
light scattered in front of the ground only. Units W·m⁻²·sr⁻¹·nm⁻¹.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests.truth.atmosphere import TRUTH_VERSION, from_preset  # noqa: E402
from tests.truth.cache import CACHE_DIR, cache_path, write_record  # noqa: E402
from tests.truth.monte_carlo import monte_carlo  # noqa: E402
from tests.truth.single_scattering import single_scattering  # noqa: E402

PRESETS = ("earth-bruneton", "earth-clear", "earth-haze", "mars-dust", "mars-costa",
           "mars-collienne")
WAVELENGTHS = (680.0, 550.0, 440.0)


# --- directions ------------------------------------------------------------------------------

def directions(quick: bool = False):
    """(label, altitude m, sun zenith, view zenith, azimuth) [degrees]; the same set for
    Earth and Mars (Mars: sun elevations 60°, 30°, 15°, 4°, 0°, −4°)."""
    out = []

    def add(label, h, elev, vz, az):
        out.append((label, float(h), float(90.0 - elev), float(vz), float(az)))

    main = 30.0  # sun elevation of the aureole and horizon sets
    sz = 90.0 - main
    if quick:
        add("zenith, sun 30°", 0, main, 0, 0)
        add("zenith, sun 60°", 0, 60, 0, 0)
        for off in (1, 5, 20):
            add(f"aureole {off}° above the sun (30°)", 0, main, sz - off, 0)
        add("horizon +1°, toward the sun (30°)", 0, main, 89, 0)
        add("twilight −4°, zenith", 0, -4, 0, 0)
        add("10 km, horizon −1°, away (30°)", 10000, main, 91, 180)
        return out
    add("zenith, sun 30°", 0, main, 0, 0)
    for off in (1, 2, 5, 10, 20, 45):
        add(f"aureole {off}° above the sun (30°)", 0, main, sz - off, 0)
    for off in (1, 2, 5, 10, 20):
        add(f"aureole {off}° below the sun (30°)", 0, main, sz + off, 0)
    for vz in (30, 60, 80):
        add(f"antisolar vz {vz}° (30°)", 0, main, vz, 180)
    add("side vz 60° az 90° (30°)", 0, main, 60, 90)
    for az, name in ((0, "toward"), (90, "side"), (180, "away")):
        add(f"horizon +1°, {name} (30°)", 0, main, 89, az)
    for elev in (60, 15, 4):
        s = 90.0 - elev
        add(f"zenith, sun {elev}°", 0, elev, 0, 0)
        add(f"aureole 5° above the sun ({elev}°)", 0, elev, s - 5, 0)
        add(f"aureole 20° above the sun ({elev}°)", 0, elev, max(s - 20, 0.0), 0)
        add(f"horizon +1°, toward ({elev}°)", 0, elev, 89, 0)
        add(f"horizon +1°, away ({elev}°)", 0, elev, 89, 180)
        add(f"side vz 60° az 90° ({elev}°)", 0, elev, 60, 90)
    for elev in (0, -4):
        add(f"twilight {elev}°, zenith", 0, elev, 0, 0)
        add(f"twilight {elev}°, vz 60° toward", 0, elev, 60, 0)
        add(f"twilight {elev}°, vz 60° away", 0, elev, 60, 180)
        add(f"twilight {elev}°, horizon +1° toward", 0, elev, 89, 0)
        add(f"twilight {elev}°, horizon +1° away", 0, elev, 89, 180)
    # Suns chosen between the production tier's former μ_s texels (μ_s 48: Earth's at −6.1,
    # −5.0, −4.0, −3.1, −2.2, −1.35, −0.53, 0.25, 0.96, 1.67° …, Mars's at −5.3, −4.0, −2.8,
    # −1.6, −0.4, 0.6, 1.6° …). On the present axis (μ_s 68, gathered at the horizon)
    # Earth's lie at −4.86, −4.14, −3.46, −2.81, −2.20, −1.63, −1.11, −0.65, −0.30, −0.05,
    # 0.14, 0.40, 0.76, 1.17, 1.63° …, Mars's at −4.83, −3.90, −3.02, −2.20, −1.45, −0.81,
    # −0.34, −0.05, 0.16, 0.49, 0.96, 1.53° …: the Martian −1° and −4.7° fall next to
    # texels. The directions stay as they are: the truth's cache is keyed by them.
    add("sunset 1.2°, zenith", 0, 1.2, 0, 0)
    add("sunset 1.2°, horizon +1° toward", 0, 1.2, 89, 0)
    add("sunset 1.2°, horizon +1° away", 0, 1.2, 89, 180)
    for elev in (-1, -2.5, -4.7):
        add(f"twilight {elev}°, zenith", 0, elev, 0, 0)
        add(f"twilight {elev}°, vz 60° toward", 0, elev, 60, 0)
        add(f"twilight {elev}°, vz 60° away", 0, elev, 60, 180)
        add(f"twilight {elev}°, horizon +1° toward", 0, elev, 89, 0)
    add("10 km, zenith (30°)", 10000, main, 0, 0)
    add("10 km, aureole 5° (30°)", 10000, main, sz - 5, 0)
    add("10 km, horizon +1° toward (30°)", 10000, main, 89, 0)
    add("10 km, horizon −1° toward (30°)", 10000, main, 91, 0)
    add("10 km, horizon −1° away (30°)", 10000, main, 91, 180)
    add("10 km, antisolar vz 60° (30°)", 10000, main, 60, 180)
    return out


# --- the project's values ----------------------------------------------------------------------

def project_radiance(preset, tier, dirs, orders=None, wavelengths=WAVELENGTHS, cache=None):
    """{(h, sz, vz, az): radiance (L,)} from ``python -m mie_core sky`` (one call; ``cache``:
    its stage cache folder, default the command's own)."""
    def fmt(vals):
        return ",".join(f"{v:g}" for v in sorted(set(vals)))

    cmd = [sys.executable, "-m", "mie_core", "sky", "--preset", preset, "--tier", tier,
           "--altitude", fmt(d[1] for d in dirs), "--sun-zenith", fmt(d[2] for d in dirs),
           "--view-zenith", fmt(d[3] for d in dirs), "--azimuth", fmt(d[4] for d in dirs),
           "--wavelengths", ",".join(f"{w:g}" for w in wavelengths), "--json"]
    if orders is not None:
        cmd += ["--orders", str(orders)]
    if cache is not None:
        cmd += ["--cache", str(cache)]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    if res.returncode not in (0, 1):
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
    recs = json.loads(res.stdout)
    recs = recs if isinstance(recs, list) else [recs]
    return {(r["altitude_m"], r["sun_zenith_deg"], r["view_zenith_deg"], r["azimuth_deg"]):
            np.array(r["radiance"]) for r in recs}


def project_values(preset, tier, dirs, orders):
    if orders == "2":
        a = project_radiance(preset, tier, dirs, 2)
        b = project_radiance(preset, tier, dirs, 1)
        return {k: a[k] - b[k] for k in a}
    return project_radiance(preset, tier, dirs, 1 if orders == "1" else None)


# --- the truth (cached) --------------------------------------------------------------------------

def truth_mc(atm, d, target, max_paths, seed, cache_dir: Path, batch_paths=2 ** 16):
    """Combined Monte Carlo (order 1 from the integral): dict with total, total_se, orders,
    orders_se (lists per wavelength), paths, seconds; cached on disk."""
    _, h, sz, vz, az = d
    payload = {"atm": atm.key, "dir": [h, sz, vz, az], "target": target, "max": max_paths,
               "seed": seed, "batch": batch_paths, "truth": TRUTH_VERSION}
    path = cache_path(cache_dir, payload)
    if path.is_file():
        rec = json.loads(path.read_text())
        rec["cached"] = True
        return rec
    t0 = time.time()
    n = 0
    s_tot = s_ord = v_tot = v_ord = None
    ss = None
    k = 0
    while True:
        r = monte_carlo(atm, h, sz, vz, az, paths=batch_paths, seed=seed + 1000 * k,
                        max_order=5, order1="integral", batch=2 ** 15)
        k += 1
        ms_tot = r.total - r.orders[:, 0]
        if s_tot is None:
            ss = r.orders[:, 0].copy()
            s_tot, v_tot = ms_tot * r.paths, (r.total_se * r.paths) ** 2
            s_ord, v_ord = r.orders * r.paths, (r.orders_se * r.paths) ** 2
        else:
            s_tot += ms_tot * r.paths
            v_tot += (r.total_se * r.paths) ** 2
            s_ord += r.orders * r.paths
            v_ord += (r.orders_se * r.paths) ** 2
        n += r.paths
        total = ss + s_tot / n
        se = np.sqrt(v_tot) / n
        if np.all(se <= target * np.abs(total)) or n >= max_paths:
            break
    orders = s_ord / n
    orders[:, 0] = ss
    rec = {"total": total.tolist(), "total_se": se.tolist(), "orders": orders.tolist(),
           "orders_se": (np.sqrt(v_ord) / n).tolist(), "paths": n,
           "seconds": time.time() - t0, "cached": False}
    write_record(path, rec)
    return rec


def truth_values(atm, dirs, orders, args, cache_dir):
    """{direction: (value (L,), σ (L,), info)}."""
    out = {}
    for d in dirs:
        t0 = time.time()
        if orders == "1":
            v = single_scattering(atm, *d[1:])
            out[d] = (v, np.zeros_like(v), {"seconds": time.time() - t0, "paths": 0})
            continue
        rec = truth_mc(atm, d, args.target, args.max_paths, args.seed, cache_dir)
        if orders == "2":
            val = np.array(rec["orders"])[:, 1]
            se = np.array(rec["orders_se"])[:, 1]
        else:
            val, se = np.array(rec["total"]), np.array(rec["total_se"])
        out[d] = (val, se, rec)
        if not rec.get("cached") and args.verbose:
            print(f"    MC {d[0]}: {rec['paths']} paths/λ, {rec['seconds']:.1f} s, "
                  f"σ {100 * np.max(se / np.abs(val)):.2f} %", flush=True)
    return out


# --- main ------------------------------------------------------------------------------------------

def build_parser() -> argparse.ArgumentParser:
    """The command line; ``build_parser().parse_args([])`` gives the truth's default sampling
    settings (shared with ``bench_accuracy_time.py``, so both hit the same cache)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--tiers", default="production", help="comma-separated quality tiers")
    ap.add_argument("--orders", default="all", choices=["1", "2", "all"])
    ap.add_argument("--quick", action="store_true", help="8 directions instead of 68")
    ap.add_argument("--target", type=float, default=0.003,
                    help="MC: stop when the 1σ error of the total is below this fraction")
    ap.add_argument("--max-paths", type=int, default=2 ** 19, help="MC paths per wavelength, at most")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--o2-quadrature", action="store_true",
                    help="with --orders 2: add the deterministic order-2 quadrature at the zenith")
    ap.add_argument("--cache-dir", default=str(CACHE_DIR))
    ap.add_argument("--json", default=None, help="write the rows and summaries to this file")
    ap.add_argument("--verbose", action="store_true")
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)

    presets = [p for p in args.presets.split(",") if p]
    tiers = [t for t in args.tiers.split(",") if t]
    dirs = directions(args.quick)
    cache_dir = Path(args.cache_dir)
    print(f"bench_truth: {len(dirs)} directions, orders {args.orders}, λ {WAVELENGTHS} nm; "
          f"machine: {platform.machine()} {platform.processor() or ''}, {os.cpu_count()} "
          f"cores (shared with other work), Python {platform.python_version()}")
    rows, summaries = [], []
    for preset in presets:
        t0 = time.time()
        atm = from_preset(preset, WAVELENGTHS)
        truth = truth_values(atm, dirs, args.orders, args, cache_dir)
        t_truth = time.time() - t0
        quad = {}
        if args.orders == "2" and args.o2_quadrature:
            from tests.truth.order2_quadrature import SunTable, order2
            table = SunTable(atm)
            for d in dirs:
                if d[3] == 0.0:
                    quad[d] = order2(atm, *d[1:], sun_table=table)
        for tier in tiers:
            t1 = time.time()
            ours = project_values(preset, tier, dirs, args.orders)
            t_ours = time.time() - t1
            errs = []
            print(f"\n{preset} / {tier} (orders {args.orders}; truth {t_truth:.0f} s, "
                  f"ours {t_ours:.0f} s)")
            print(f"  {'direction':44s} {'λ':>4s} {'truth':>11s} {'±σ':>8s} {'ours':>11s} "
                  f"{'rel.err':>8s} {'err/σ':>6s}")
            for d in dirs:
                val, se, info = truth[d]
                o = ours[d[1:]]
                for i, lam in enumerate(WAVELENGTHS):
                    rel = o[i] / val[i] - 1.0 if val[i] != 0 else float("nan")
                    zs = f"{(o[i] - val[i]) / se[i]:6.1f}" if se[i] > 0 else "     -"
                    extra = ""
                    if d in quad:
                        extra = f"  quad {quad[d][i]:.5g}"
                    print(f"  {d[0]:44s} {lam:4.0f} {val[i]:11.5g} {se[i]:8.2g} {o[i]:11.5g} "
                          f"{100 * rel:+7.2f}% {zs}{extra}")
                    rows.append({"preset": preset, "tier": tier, "orders": args.orders,
                                 "direction": d[0], "altitude_m": d[1], "sun_zenith_deg": d[2],
                                 "view_zenith_deg": d[3], "azimuth_deg": d[4],
                                 "wavelength_nm": lam, "truth": float(val[i]),
                                 "truth_se": float(se[i]), "ours": float(o[i]),
                                 "rel_error": float(rel),
                                 "quadrature": float(quad[d][i]) if d in quad else None,
                                 "mc_paths": int(info.get("paths", 0))})
                    errs.append((abs(rel), d[0], lam, rel))
            a = np.array([e[0] for e in errs])
            worst = max(errs, key=lambda e: e[0])
            summ = {"preset": preset, "tier": tier, "orders": args.orders,
                    "mean_abs_rel_error": float(np.nanmean(a)),
                    "max_abs_rel_error": float(np.nanmax(a)), "worst_direction": worst[1],
                    "worst_wavelength_nm": worst[2], "worst_rel_error": float(worst[3]),
                    "directions": len(dirs)}
            summaries.append(summ)
    print("\nsummary (|relative error| over directions × 680/550/440 nm)")
    print(f"  {'preset':16s} {'tier':11s} {'orders':6s} {'mean':>7s} {'max':>7s}  worst")
    for s in summaries:
        print(f"  {s['preset']:16s} {s['tier']:11s} {s['orders']:6s} "
              f"{100 * s['mean_abs_rel_error']:6.2f}% {100 * s['max_abs_rel_error']:6.2f}%  "
              f"{s['worst_direction']} @ {s['worst_wavelength_nm']:.0f} nm "
              f"({100 * s['worst_rel_error']:+.2f} %)")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"machine": {
            "platform": platform.platform(), "cpus": os.cpu_count()},
            "wavelengths_nm": WAVELENGTHS, "rows": rows, "summaries": summaries}, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
