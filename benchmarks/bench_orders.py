"""Each scattering order of the bake against the Monte Carlo's own order (issue 13).

    python benchmarks/bench_orders.py                                  # earth-haze, production
    python benchmarks/bench_orders.py --preset mars-dust --orders 4 \\
        --directions "horizon +1°, away (15°);zenith, sun 30°"
    python benchmarks/bench_orders.py --set multiple_scattering_steps=48 --set directions=[32,64]

Where ``bench_truth.py`` shows an error in the whole sky, this tells which order makes it and
whether it compounds from order to order. Ours: the sky baked with orders 1…K and no
geometric tail (``geometric_tail=False``, ``order_threshold=0``), order k the difference of
the bakes with k and k − 1 orders; the orders beyond K the default bake's sky minus the
K-order one. The truth: the Monte Carlo of ``bench_truth.py`` (``truth_mc``, the same
directions, seed and cache, so its cached paths are reused), whose ``orders`` hold orders
1…5 separately (order 1 its direct integral) and the rest. ``--set KEY=VALUE`` overrides a
bake setting (VALUE as JSON) to see what a resolution changes; ``--preset`` also takes a
.toml path (a modified preset: its truth is then computed, minutes per direction). Prints
ours/truth − 1 with the truth's 1σ per order and wavelength (680, 550, 440 nm); a table,
not a test. Measured 2026-12-25 (earth-haze, production, 440 nm): antisolar 80° with the
sun 30° high, orders 2–5 −1.9, −4.3, −5.1, −6.6 % — each order ≥ 2 loses near the horizon
and the next inherits it.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

DEFAULT_DIRECTIONS = ("zenith, sun 30°", "antisolar vz 80° (30°)", "horizon +1°, side (30°)",
                      "horizon +1°, away (60°)", "side vz 60° az 90° (15°)")


def _override(text: str):
    key, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"--set {text!r}: expected KEY=VALUE (VALUE as JSON)")
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"--set {text!r}: VALUE is not JSON ({exc})") from exc
    return key, tuple(parsed) if isinstance(parsed, list) else parsed


def main(argv=None) -> int:
    from bench_truth import WAVELENGTHS, build_parser, directions, truth_mc
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset
    from mie_core.errors import MieSkyError
    from mie_core.runtime.spectral_sky import SpectralSky
    from tests.truth.atmosphere import from_preset

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="earth-haze")
    ap.add_argument("--tier", default="production")
    ap.add_argument("--orders", type=int, default=3, choices=range(2, 6),
                    help="orders compared one by one (the Monte Carlo keeps 5)")
    ap.add_argument("--directions", default=";".join(DEFAULT_DIRECTIONS),
                    help="';'-separated labels of bench_truth.py's directions")
    ap.add_argument("--set", dest="overrides", action="append", type=_override, default=[],
                    metavar="KEY=VALUE", help="a bake setting (VALUE as JSON), repeatable")
    args = ap.parse_args(argv)
    truth_args = build_parser().parse_args([])
    overrides = dict(args.overrides)

    labels = [s.strip() for s in args.directions.split(";") if s.strip()]
    known = {d[0]: d for d in directions()}
    unknown = [s for s in labels if s not in known]
    if unknown:
        ap.error(f"unknown directions {unknown}; bench_truth.py's are: {sorted(known)}")
    print(f"bench_orders: {args.preset}, {args.tier}, orders 1–{args.orders}, overrides "
          f"{overrides or 'none'}; machine: {platform.machine()}, Python {platform.python_version()}")
    spec = load_preset(args.preset)
    atm = from_preset(args.preset, WAVELENGTHS)
    r0 = spec.planet.bottom_radius
    try:
        settings = {k: resolve_settings(args.tier, wavelengths_nm=WAVELENGTHS, orders=k,
                                        geometric_tail=False, order_threshold=0.0, **overrides)
                    for k in range(1, args.orders + 1)}
        settings[0] = resolve_settings(args.tier, wavelengths_nm=WAVELENGTHS, **overrides)
    except MieSkyError as exc:
        ap.error(str(exc))
    cache = tempfile.mkdtemp(prefix="mie-sky-orders-")
    skies = {k: SpectralSky(spec, settings[k], cache) for k in range(1, args.orders + 1)}
    full = SpectralSky(spec, settings[0], cache)
    for label in labels:
        d = known[label]
        _, h, sz, vz, az = d
        rec = truth_mc(atm, d, truth_args.target, truth_args.max_paths, truth_args.seed,
                       Path(truth_args.cache_dir))
        mc, mc_se = np.array(rec["orders"]), np.array(rec["orders_se"])
        mu, mu_s = math.cos(math.radians(vz)), math.cos(math.radians(sz))
        nu = mu * mu_s + math.sin(math.radians(vz)) * math.sin(math.radians(sz)) * math.cos(
            math.radians(az))
        point = (np.array([r0 + h]), np.array([mu]), np.array([mu_s]), np.array([nu]))
        sky = {k: s.sky_radiance(*point)[0] for k, s in skies.items()}
        print(label)
        for k in range(1, args.orders + 1):
            ours = sky[k] - (sky[k - 1] if k > 1 else 0.0)
            print(f"  order {k}:      " + "  ".join(
                f"{100 * (ours[i] / mc[i, k - 1] - 1):+7.2f} ± {100 * mc_se[i, k - 1] / mc[i, k - 1]:.2f} %"
                for i in range(len(WAVELENGTHS))))
        rest = full.sky_radiance(*point)[0] - sky[args.orders]
        rest_mc = mc[:, args.orders:].sum(axis=1)
        rest_se = np.sqrt((mc_se[:, args.orders:] ** 2).sum(axis=1))
        print(f"  orders > {args.orders}: " + "  ".join(
            f"{100 * (rest[i] / rest_mc[i] - 1):+7.2f} ± {100 * rest_se[i] / rest_mc[i]:.2f} %"
            for i in range(len(WAVELENGTHS))))
        total = np.array(rec["total"])
        print("  all orders:  " + "  ".join(
            f"{100 * (full.sky_radiance(*point)[0][i] / total[i] - 1):+7.2f} %"
            for i in range(len(WAVELENGTHS))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
