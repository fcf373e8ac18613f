"""The second order's scattering density J against the truth's, point by point (issue 13).

    python benchmarks/bench_density.py                      # mars-dust, production sizes
    python benchmarks/bench_density.py --preset earth-clear --tier preview

Where the second order's radiance differs from the truth (``bench_truth.py --orders 2``),
this separates the two steps of the bake: J itself, or its integral along the view rays.
The bake's J₂ (``multiple_scattering.compute_multiple_scattering``, captured as it is
handed to the view-ray integral) is read at its own nodes — a coarse r and μ_s texel and a
node (θ', ψ) of the sun-centred quadrature, so no interpolation is involved — and compared
with the truth's J₂ = Σ_c β_sca,c ρ_c ∫ P_c(v·ω) L₁*(x, ω) dω at the same point and
direction (``tests/truth/order2_quadrature``: its angular quadrature graded around the view
and the sun and split at the horizon, L₁* by direct integrals along each ray, ground
reflection included). Prints ours/truth − 1 per wavelength (680, 550, 440 nm); a table,
not a test. Measured 2026-12-21 (mars-dust, production, the quadrature of then): within
−2.3…+2.6 % at the nodes checked, except near-horizontal directions at the ground
(elevation 0.3°: −5/−9/−15 %), where the ground/sky discontinuity of L₁* falls inside
cells of the sun-centred quadrature, under the dust's forward peak. 2026-12-25 (24 t ×
48 ψ, coarse μ_s 32; other nodes): −1.1…+3.8 %, the largest 11.8° from a sun 14.2° high
(440 nm), 3.9° above the horizon +0.1 % at the ground and +2.9 % at 27.8 km.
"""
from __future__ import annotations

import argparse
import platform
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

WAVELENGTHS = (680.0, 550.0, 440.0)
# (r texel, μ_s texel, t node, ψ node) of the production tier's coarse grid (8 r × 32 μ_s)
# and quadrature (24 t × 48 ψ): two suns (their elevations are printed), near them, far
# from them, above the ground, and a direction along the horizon.
NODES = [(0, 12, 10, 17), (0, 12, 16, 17), (0, 12, 20, 17), (1, 12, 10, 17), (0, 12, 16, 0),
         (0, 12, 16, 9), (0, 16, 3, 17), (0, 16, 5, 17), (0, 16, 8, 17), (0, 16, 8, 9),
         (4, 16, 8, 9), (0, 16, 12, 17)]


def captured_density(preset: str, tier: str):
    """The bake's J₂ (n_r, n_μs, n_t, ψ ∈ [0, π], L) [W·m⁻³·sr⁻¹·nm⁻¹], its t nodes, the
    quadrature's azimuth count, r [m] and μ_s texels, from a bake with an empty stage
    cache."""
    from mie_core.atmosphere import multiple_scattering as ms
    from mie_core.atmosphere.bake import compute_stages
    from mie_core.atmosphere.settings import resolve_settings
    from mie_core.atmosphere.spec import load_preset

    captured = {}
    integrate = ms._integrate_density

    def spy(atm, J, j_r, t_nodes, n_psi, r4, mu4, mu_s4, nu4, ground4, steps, **kw):
        if not captured:   # the first call is order 2's; J at its own radii j_r
            captured.update(J=J.copy(), t=t_nodes.copy(), n_psi=n_psi, r=j_r.copy(),
                            mu_s=mu_s4[0, 0, :, 0].copy())
        return integrate(atm, J, j_r, t_nodes, n_psi, r4, mu4, mu_s4, nu4, ground4, steps,
                         **kw)

    ms._integrate_density = spy
    cache = tempfile.mkdtemp()
    try:
        compute_stages(load_preset(preset), resolve_settings(
            tier, wavelengths_nm=WAVELENGTHS, orders=2, order_threshold=0.0), cache)
    finally:
        ms._integrate_density = integrate
        shutil.rmtree(cache, ignore_errors=True)
    return captured


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="mars-dust")
    ap.add_argument("--tier", default="production")
    args = ap.parse_args(argv)
    from mie_core.atmosphere.multiple_scattering import theta_of_t
    from tests.truth.atmosphere import from_preset
    from tests.truth.order2_quadrature import SunTable, scattering_density

    print(f"bench_density: {args.preset}, {args.tier}; machine: {platform.machine()}, "
          f"Python {platform.python_version()}")
    cap = captured_density(args.preset, args.tier)
    J, t, rr, mus, n_psi = cap["J"], cap["t"], cap["r"], cap["mu_s"], cap["n_psi"]
    atm = from_preset(args.preset, WAVELENGTHS)
    table = SunTable(atm)
    print("  h km  sun elev  θ' deg  ψ deg  view elev   ours/truth − 1 (680, 550, 440 nm)")
    for i_r, i_s, k_t, j_p in NODES:
        if i_r >= J.shape[0] or i_s >= J.shape[1] or k_t >= J.shape[2] or j_p >= n_psi:
            continue
        theta_s = np.arccos(mus[i_s])
        theta_p = float(theta_of_t(t[k_t]))
        psi = (j_p + 0.5) * 2.0 * np.pi / n_psi
        # The sun-frame axes of multiple_scattering.sun_frame_directions.
        s = np.array([np.sin(theta_s), 0.0, np.cos(theta_s)])
        e1 = np.array([np.cos(theta_s), 0.0, -np.sin(theta_s)])
        v = np.cos(theta_p) * s + np.sin(theta_p) * (np.cos(psi) * e1 + np.sin(psi) * np.cross(s, e1))
        truth, _ = scattering_density(atm, np.array([0.0, 0.0, rr[i_r]]), v, s, table)
        # J holds ψ ∈ [0, π]: ψ_j and ψ_{n−1−j} are mirror images
        err = J[i_r, i_s, k_t, min(j_p, n_psi - 1 - j_p)] / truth - 1.0
        print(f"{(rr[i_r] - atm.bottom_radius) / 1e3:6.2f} {90 - np.degrees(theta_s):9.1f} "
              f"{np.degrees(theta_p):7.1f} {np.degrees(psi):6.1f} "
              f"{90 - np.degrees(np.arccos(v[2])):10.1f}   "
              + " ".join(f"{100 * e:+6.2f} %" for e in err))


if __name__ == "__main__":
    main()
