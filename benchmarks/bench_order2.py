"""The second order's radiance against the deterministic quadrature, with and without the
ground's reflection (issue 13): which of its two sources is wrong.

    python benchmarks/bench_order2.py                       # mars-dust, production, 5 directions
    python benchmarks/bench_order2.py --preset earth-clear --tier reference

The second order has two sources: light the sky scattered once (the sky part) and sunlight
the ground reflected (a ground reflection counts as an order, in the bake as in the truth).
For each direction this prints ours/truth − 1 of the second order with the ground (the
preset's albedo) and without it (albedo 0, in both), and each side's ground share
(with − without)/with, at 680, 550 and 440 nm. Ours: ``SpectralSky`` with 2 orders and no
geometric tail, minus the same with 1 order (``python -m mie_core sky --orders 2`` minus
``--orders 1``); the truth: ``tests.truth.order2_quadrature.order2`` (``ground=True`` /
``False``), which agrees with the Monte Carlo's order 2 within ~1σ at the Martian horizon.
A table, not a test (~2 min a preset).

Measured 2026-12-23 (mars-dust, production): the sky part of the second order is low where
the view is near the horizon — horizon +1° toward a sun 60° high −16/−17/−17 %, away from a
sun 15° high −21/−23/−20 %, away from a sun 4° high −11/−12/−10 %; the zenith (sun 30°)
−4 %, 60° from the zenith at 90° azimuth (sun 15°) −0.2…−0.9 % — while the ground part is
within a few per cent (ground share 49–56 % against ours 54–61 % toward the 60° sun), so
the ground's light *hides* about half of the horizon's deficit. `earth-clear`: horizon +1°
toward a sun 60° high sky part −9.0/−6.9/−3.9 %, with the ground −2.2/−2.9/−2.2 %; the
other four directions −0.9…−2.8 % with the ground (+2.8 % at 440 nm away from the 4° sun),
the zenith −2.8 % (its ground share 53/35/18 %, ours within 0.2 point of it). The
reference tier's worst Martian direction is at the horizon as well (bench_accuracy_time,
−8.5 %), and larger tables, steps and quadratures did not move it (issue 13's notes).
What it is, as far as measured: the sky
part of J at near-horizontal directions, where the dust's forward peak (a few degrees wide)
straddles the sky/ground discontinuity of the incident light, which falls inside the cells
of the sun-centred quadrature (``benchmarks/bench_density.py``: J at its own nodes −5…−15 %
at 0.3° elevation at the ground), and the view-ray lookup of J between nodes across it.
"""
from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

WAVELENGTHS = (680.0, 550.0, 440.0)
#: (label, altitude m, sun zenith, view zenith, azimuth from the sun) [degrees]
DIRECTIONS = [
    ("horizon +1°, toward (sun 60°)", 0.0, 30.0, 89.0, 0.0),
    ("horizon +1°, away (sun 15°)", 0.0, 75.0, 89.0, 180.0),
    ("horizon +1°, away (sun 4°)", 0.0, 86.0, 89.0, 180.0),
    ("zenith (sun 30°)", 0.0, 60.0, 0.0, 0.0),
    ("vz 60°, az 90° (sun 15°)", 0.0, 75.0, 60.0, 90.0),
]


def ours_order2(preset: str, tier: str, albedo: float | None):
    """{label: second-order radiance (L,)} from the bake (``albedo`` None: the preset's)."""
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import apply_overrides, load_preset
    from mie_core.runtime.spectral_sky import SpectralSky

    spec = load_preset(preset)
    if albedo is not None:
        spec = apply_overrides(spec, {"ground_albedo": albedo})
    two = SpectralSky(spec, resolve_settings(tier, wavelengths_nm=WAVELENGTHS, orders=2,
                                             geometric_tail=False, order_threshold=0.0))
    one = SpectralSky(spec, resolve_settings(tier, wavelengths_nm=WAVELENGTHS, orders=1))
    out = {}
    for label, h, sz, vz, az in DIRECTIONS:
        sz, vz, az = np.radians([sz, vz, az])
        mu, mu_s = np.cos(vz), np.cos(sz)
        nu = mu * mu_s + np.sin(vz) * np.sin(sz) * np.cos(az)
        r = two.shape.bottom_radius + h
        out[label] = two.sky_radiance(r, mu, mu_s, nu) - one.sky_radiance(r, mu, mu_s, nu)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="mars-dust")
    ap.add_argument("--tier", default="production")
    args = ap.parse_args(argv)
    from mie_core.atmosphere.spec import load_preset
    from tests.truth.atmosphere import from_preset
    from tests.truth.order2_quadrature import SunTable, order2

    print(f"# bench_order2: {args.preset}, {args.tier}; {platform.node()}, "
          f"{platform.machine()}, Python {platform.python_version()}")
    albedo = load_preset(args.preset).planet.ground_albedo
    with_ground = ours_order2(args.preset, args.tier, None)
    without = ours_order2(args.preset, args.tier, 0.0)
    atm = from_preset(args.preset, WAVELENGTHS)
    table = SunTable(atm)

    def fmt(v):
        return " ".join(f"{100 * x:+6.1f}" for x in v)

    print(f"ground albedo {albedo:g}; ours/truth − 1 and ground shares in % at "
          f"{', '.join(f'{w:g}' for w in WAVELENGTHS)} nm")
    print("direction | with ground | sky part (albedo 0) | ground share: truth | ours | s")
    print("---|---|---|---|---|---")
    for label, h, sz, vz, az in DIRECTIONS:
        t0 = time.perf_counter()
        q_g = order2(atm, h, sz, vz, az, ground=True, sun_table=table)
        q_0 = order2(atm, h, sz, vz, az, ground=False, sun_table=table)
        a, b = with_ground[label], without[label]
        print(f"{label} | {fmt(a / q_g - 1)} | {fmt(b / q_0 - 1)} | {fmt((q_g - q_0) / q_g)} | "
              f"{fmt((a - b) / a)} | {time.perf_counter() - t0:.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
