"""Benchmark of the Mie core: speed and accuracy, printed as a table (not a test).

    python benchmarks/bench_mie.py            # full run (~5 min on 2 cores)
    python benchmarks/bench_mie.py --quick    # fewer wavelengths and a smaller reference
    python benchmarks/bench_mie.py --tables [--repeats 5] [--root OTHER_CHECKOUT]
                                              # the presets' Mie tables: wall time and
                                              # peak memory, each run in a fresh process

Measures, on this machine and in this process:

1. one sphere, x = 1000, m = 1.33 + 1e-8i, 1024 angles: mie_core vs miepython;
2. the paper's Martian dust (15 wavelengths; 91 and 181 angles) and Earth haze:
   mie_core with the automatic radius count and fixed counts, against a brute-force
   reference (10 000 radii, even in ln r), against a Monte-Carlo sum of 10 000 random
   radii (what the CosmoScout VR generator does), and miepython on the same radii;
3. the rain drops of the rainbow (1024 angles): same, miepython timed on a subset and
   scaled (it needs ~0.6 s per drop at 1024 angles).

Accuracy columns: largest relative error over wavelengths of β_sca and β_abs, and of the
phase table the largest ∫|ΔP| dΩ (fraction of the scattered energy misplaced) and the
largest pointwise relative error (θ = 0 excluded: mie_core stores the forward-lobe energy
there, the plain sums its point value). Timings are wall-clock seconds on one process
(numpy's BLAS may use both cores of the 2-core machine).
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# --root: measure another checkout's mie_core (e.g. the code before a change)
_ROOT = sys.argv[sys.argv.index("--root") + 1] if "--root" in sys.argv[:-1] else str(ROOT)
sys.path.insert(0, _ROOT)

from mie_core.optics.mie import mie_batch, mie_sphere  # noqa: E402
from mie_core.optics.particles import (default_wavelengths, linear_phase_weights,  # noqa: E402
                                mie_bulk_optics)
from mie_core.optics.refractive_index import (ConstantIndex, MaxwellGarnettIndex,  # noqa: E402
                                       read_index_table)
from mie_core.optics.size_distribution import (OPTICS_MOMENTS, LogNormal, ModifiedGamma,  # noqa: E402
                                        Multimodal, _modes_and_fractions, modified_lognormal)

try:
    import miepython
except ImportError:  # pragma: no cover
    miepython = None


def timed(f, *a, **k):
    t = time.perf_counter()
    out = f(*a, **k)
    return out, time.perf_counter() - t


def errors(o, ref, theta):
    # θ = 0 is left out of the phase errors: mie_core stores the forward-lobe energy there
    # (particles.py), the sums below store the point value.
    wq = linear_phase_weights(theta)
    e_s = np.max(np.abs(o[0] / ref[0] - 1))
    e_a = np.max(np.abs(o[1] / ref[1] - 1))
    e_l1 = np.max(np.abs(o[2][:, 1:] - ref[2][:, 1:]) @ wq[1:])
    e_pt = np.max(np.abs(o[2][:, 1:] / ref[2][:, 1:] - 1))
    return e_s, e_a, e_l1, e_pt


def direct_sum(dist, index, lam, theta, radii_per_mode, weights_per_mode):
    """β per unit number density and P from explicit radii/weights (per mode lists)."""
    modes, fr = _modes_and_fractions(dist)
    r = np.concatenate(radii_per_mode)
    w = np.concatenate([f * wm for f, wm in zip(fr, weights_per_mode)])
    m = np.asarray(index(lam))
    L, R = lam.size, r.size
    k = 2 * np.pi / lam
    W = np.zeros((L, L * R))
    for l in range(L):
        W[l, l * R:(l + 1) * R] = w / k[l] ** 2
    res = mie_batch(np.repeat(m, R), (k[:, None] * r[None, :]).ravel(), theta, weights=W)
    area = np.pi * r * r
    csca = (res["qsca"].reshape(L, R) * area) @ w
    cabs = (res["qabs"].reshape(L, R) * area) @ w
    return csca, cabs, res["intensity_sums"] / csca[:, None]


def brute_force(dist, index, lam, theta, n=10000):
    rs, ws = [], []
    for mode in _modes_and_fractions(dist)[0]:
        lo, hi = mode.support_ln_r(OPTICS_MOMENTS)
        s = np.linspace(lo, hi, n)
        rs.append(np.exp(s))
        ws.append(np.exp(mode.log_density_ln_r(s)) * (s[1] - s[0]))
    return direct_sum(dist, index, lam, theta, rs, ws)


def monte_carlo(dist, index, lam, theta, n=10000, seed=1):
    """The CosmoScout generator's estimator: n random radii per mode (one draw here)."""
    rng = np.random.default_rng(seed)
    rs, ws = [], []
    for mode in _modes_and_fractions(dist)[0]:
        if isinstance(mode, LogNormal):
            r = np.exp(rng.normal(mode.mean_ln_r, mode.sigma_ln_r, n))
        else:
            r = rng.gamma(mode.shape, mode.scale, n)
        rs.append(r)
        ws.append(np.full(n, 1.0 / n))
    return direct_sum(dist, index, lam, theta, rs, ws)


def miepython_sum(dist, index, lam, theta, radii_per_mode, weights_per_mode, limit=None):
    """Same sum with miepython, sphere by sphere; returns (seconds, spheres done, total)."""
    mu = np.cos(theta)
    m = np.asarray(index(lam))
    r = np.concatenate(radii_per_mode)
    total = r.size * lam.size
    done = 0
    t0 = time.perf_counter()
    for l in range(lam.size):
        for ri in r:
            x = 2 * np.pi * ri / lam[l]
            miepython.efficiencies_mx(np.conj(m[l]), x)
            miepython.S1_S2(np.conj(m[l]), x, mu, norm="wiscombe")
            done += 1
            if limit and done >= limit:
                return time.perf_counter() - t0, done, total
    return time.perf_counter() - t0, done, total


def row(*cols):
    print(" | ".join(str(c) for c in cols))


def case(name, dist, index, N, lam, theta, fixed, ref_n, mp_limit):
    print(f"\n### {name}: {lam.size} wavelengths, {theta.size} angles")
    ref, t_ref = timed(brute_force, dist, index, lam, theta, ref_n)
    ref = (ref[0] * N, ref[1] * N, ref[2])
    row("method", "radii/mode", "time [s]", "β_sca err", "β_abs err", "∫|ΔP|dΩ", "max |ΔP|/P")
    row("---", "---", "---", "---", "---", "---", "---")
    row(f"brute force, even ln r (reference)", ref_n, f"{t_ref:.2f}", "-", "-", "-", "-")
    mc, t_mc = timed(monte_carlo, dist, index, lam, theta)
    mc = (mc[0] * N, mc[1] * N, mc[2])
    row("Monte Carlo 10000 random radii (CosmoScout)", 10000, f"{t_mc:.2f}",
        *[f"{e:.2e}" for e in errors(mc, ref, theta)])
    for tol, ptol in ((1e-2, 3e-2), (2e-3, 1e-2), (1e-3, 3e-3)):
        o, t = timed(mie_bulk_optics, dist, index, N, lam, theta, tolerance=tol,
                     phase_tolerance=ptol)
        row(f"mie_core auto, tolerance {tol:g} / phase {ptol:g}", o.radius_samples, f"{t:.2f}",
            *[f"{e:.2e}" for e in errors((o.beta_sca, o.beta_abs, o.phase), ref, theta)])
    for k in fixed:
        o, t = timed(mie_bulk_optics, dist, index, N, lam, theta, radius_samples=k)
        row(f"mie_core fixed", k, f"{t:.2f}",
            *[f"{e:.2e}" for e in errors((o.beta_sca, o.beta_abs, o.phase), ref, theta)])
    if miepython is not None:
        k = fixed[0]
        rs, ws = [], []
        for mode in _modes_and_fractions(dist)[0]:
            lo, hi = mode.support_ln_r(OPTICS_MOMENTS)
            s = np.linspace(lo, hi, k)
            rs.append(np.exp(s))
            ws.append(np.exp(mode.log_density_ln_r(s)))
        t, done, total = miepython_sum(dist, index, lam, theta, rs, ws, mp_limit)
        est = t * total / done
        o, t_ours = timed(mie_bulk_optics, dist, index, N, lam, theta, radius_samples=k,
                          forward_peak="sample")
        note = "" if done == total else f" (timed {done} of {total} spheres, scaled)"
        row(f"miepython, same {total} spheres{note}", k, f"{est:.1f}", "-", "-", "-", "-")
        row(f"mie_core, same spheres", k, f"{t_ours:.2f}", "-", "-", "-", "-")


#: --tables cases: the Mie tables a bake or ``cosmoscout-tables`` computes (15 wavelengths,
#: automatic radius count, default tolerances).
TABLE_CASES = {
    "mars-dust": "mars-dust preset's dust, 91 angles",
    "earth-rain": "earth-rain preset's drops (r_eff 0.1 mm), 1024 angles",
    "cosmoscout-rain": "cosmoscout-tables on a rain settings file (modifiedGamma r_eff 0.1 mm, "
                       "v_eff 0.1, n = 1.333), 181 angles",
}


def table_case(name):
    """Run one --tables case in this (fresh) process; print one JSON line of figures."""
    import json
    import resource
    import tempfile

    if name == "cosmoscout-rain":
        from mie_core.interop import cosmoscout as cs
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "rain.json"
            path.write_text(json.dumps({"sizeModes": [
                {"type": "modifiedGamma", "effectiveRadius": 1e-4, "effectiveVariance": 0.1,
                 "relativeNumberDensity": 1}], "ior": [[0, [1.333, 0.0]]]}))
            dist, index = cs.read_mie_settings(path)
        args = (dist, index, 1000.0, default_wavelengths(), cs.cosmoscout_theta(91))
    elif name == "mars-dust":
        dist = Multimodal((modified_lognormal(0.04e-6, 0.1), modified_lognormal(1.4e-6, 0.35)),
                          (1000, 1))
        index = MaxwellGarnettIndex(ConstantIndex(1.5), read_index_table(
            "hematite_refractive_index.csv"), 0.03, host_real_only=True)
        args = (dist, index, 5e9, default_wavelengths(), np.linspace(0, np.pi, 91))
    else:
        args = (ModifiedGamma(1e-4, 0.1), read_index_table("water_refractive_index.csv"),
                2000.0, default_wavelengths(), np.linspace(0, np.pi, 1024))
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss   # KiB on Linux
    t = time.perf_counter()
    out = mie_bulk_optics(*args)
    wall = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"wall_s": wall, "base_mb": base / 1024, "peak_mb": peak / 1024,
                      "radii": out.radius_samples}))


def tables(repeats, root):
    """Each --tables case ``repeats`` times, each run in a fresh process (so ru_maxrss is
    that table's own peak); prints the median wall time and the largest peak RSS."""
    import json
    import subprocess

    print(f"\n### Mie tables (code in {root}), {repeats} fresh processes per case; "
          f"load average before: {os.getloadavg()[0]:.1f}")
    row("case", "radii/mode", "median wall [s]", "min–max wall [s]", "peak RSS above start [MB]")
    row("---", "---", "---", "---", "---")
    env = dict(os.environ, PYTHONPATH=str(root))
    for name, what in TABLE_CASES.items():
        runs = []
        for _ in range(repeats):
            out = subprocess.run([sys.executable, __file__, "--table-case", name, "--root",
                                  str(root)], env=env, capture_output=True, text=True,
                                 check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
        walls = sorted(r["wall_s"] for r in runs)
        above = max(r["peak_mb"] - r["base_mb"] for r in runs)
        row(what, runs[0]["radii"], f"{float(np.median(walls)):.2f}",
            f"{walls[0]:.2f}–{walls[-1]:.2f}", f"{above:.0f}")
    print(f"load average after: {os.getloadavg()[0]:.1f} (2 cores: above 2 the machine was "
          "shared and wall times are inflated)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="3 wavelengths, 4000-radius reference")
    ap.add_argument("--tables", action="store_true",
                    help="only the presets' Mie tables: wall time and peak RSS")
    ap.add_argument("--repeats", type=int, default=5, help="--tables: runs per case")
    ap.add_argument("--root", default=str(ROOT),
                    help="--tables: the checkout whose mie_core is measured (default this one)")
    ap.add_argument("--table-case", choices=sorted(TABLE_CASES), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.table_case:
        table_case(args.table_case)
        return
    print(f"# Mie core benchmark — {platform.node()}, {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}")
    if args.tables:
        tables(args.repeats, Path(args.root).resolve())
        return
    lam = np.array([440e-9, 550e-9, 680e-9]) if args.quick else default_wavelengths()
    ref_n = 4000 if args.quick else 10000

    print("\n### one sphere, x = 1000, m = 1.33 + 1e-8i, 1024 angles")
    th = np.linspace(0, np.pi, 1024)
    r, t_ours = timed(mie_sphere, 1.33 + 1e-8j, 1000.0, th)
    t_ours = min(t_ours, timed(mie_sphere, 1.33 + 1e-8j, 1000.0, th)[1])
    row("method", "time [s]", "Q_ext", "Q_sca", "Q_back", "max |ΔS1|/max|S1|")
    row("---", "---", "---", "---", "---", "---")
    row("mie_core", f"{t_ours:.4f}", f"{float(r.qext):.10f}", f"{float(r.qsca):.10f}",
        f"{float(r.qback):.10f}", "-")
    if miepython is not None:
        (q, t_mp) = timed(miepython.efficiencies_mx, 1.33 - 1e-8j, 1000.0)
        (s, t_s) = timed(miepython.S1_S2, 1.33 - 1e-8j, 1000.0, np.cos(th), norm="wiscombe")
        d = np.max(np.abs(r.s1 - np.conj(s[0]))) / np.max(np.abs(r.s1))
        row("miepython", f"{t_mp + t_s:.4f}", f"{q[0]:.10f}", f"{q[1]:.10f}", f"{q[2]:.10f}",
            f"{d:.1e}")

    mars = Multimodal((modified_lognormal(0.04e-6, 0.1), modified_lognormal(1.4e-6, 0.35)),
                      (1000, 1))
    mars_ix = MaxwellGarnettIndex(ConstantIndex(1.5), read_index_table(
        "hematite_refractive_index.csv"), 0.03, host_real_only=True)
    for T in (91, 181):
        case("Mars dust (paper: 0.04 µm/0.1 + 1.4 µm/0.35, 1000:1, 3 % hematite, N = 5e9)",
             mars, mars_ix, 5e9, lam, np.linspace(0, np.pi, T), (129, 513), ref_n, 2000)
    haze = Multimodal((LogNormal(-16.316, 0.6), LogNormal(-13.616, 0.6)), (10000, 1))
    case("Earth haze (paper Fig. 6, n = 1.4 + 0.015i, N = 5e8)", haze,
         ConstantIndex(1.4 + 0.015j), 5e8, lam, np.linspace(0, np.pi, 181), (129, 513),
         ref_n, 2000)
    case("Rain (modified gamma r_eff 0.1 mm, v_eff 0.1, water)", ModifiedGamma(1e-4, 0.1),
         read_index_table("water_refractive_index.csv"), 1000.0, lam,
         np.linspace(0, np.pi, 1024), (257, 1025), 2000 if args.quick else 4000, 20)


if __name__ == "__main__":
    main()
