"""Validation figures: the paper's results reproduced from the shipped code (issue 12).

    python benchmarks/figures.py [--out docs/validation] [--skip-renders]

writes ``docs/validation/*.png`` and ``docs/validation/README.md`` (each figure next to the
statement of Schneegans et al. it checks). Everything is computed each run from the presets
and the code: the optics models, bakes at the preview tier (more wavelengths where colour
matters) through the stage cache, the numpy evaluator and the spectral sky, and for the
full-sky pictures the ``render`` command (Cycles CPU, the paper's tone mapping).

Needs matplotlib and colour-science's plotting (``pip install -e '.[docs]'``); the compute_*
functions need neither, and ``tests/test_paper_facts.py`` pins the facts they show.
"""
from __future__ import annotations

import argparse
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mie_core.atmosphere.bake import bake  # noqa: E402
from mie_core.atmosphere.settings import resolve_settings  # noqa: E402
from mie_core.atmosphere.spec import apply_overrides, load_preset  # noqa: E402
from mie_core.lut.bundle import load_bundle  # noqa: E402
from mie_core.optics.base import theta_grid  # noqa: E402
from mie_core.optics.models import build_distribution  # noqa: E402
from mie_core.optics.refractive_index import maxwell_garnett, read_index_table  # noqa: E402
from mie_core.optics.registry import compute_optics  # noqa: E402
from mie_core.frames import direction_from_angles  # noqa: E402
from mie_core.runtime.evaluate import sky_rgb  # noqa: E402

MARS_MODELS = ("mars-dust", "mars-collienne", "mars-costa")
#: Linear Rec. 709 (Blender's scene-linear) to CIE 1931 XYZ, D65.
RGB_TO_XYZ = np.array([[0.4124564, 0.3575761, 0.1804375],
                       [0.2126729, 0.7151522, 0.0721750],
                       [0.0193339, 0.1191920, 0.9503041]])
#: Wavelengths [nm] of the colour bakes: more than the preview tier's 3, in the tables' range.
COLOUR_WAVELENGTHS = (680.0, 630.0, 580.0, 550.0, 510.0, 470.0, 440.0, 410.0)
OUT_BUNDLES = ROOT / "out" / "figures"


def bundle_for(preset: str, overrides: dict | None = None, wavelengths=None, tag: str = ""):
    """A preview-tier bake of ``preset`` (cached by its stages' hashes)."""
    os.environ.setdefault("MIE_SKY_CACHE", str(ROOT / "out" / "cache"))
    spec = apply_overrides(load_preset(preset), overrides)
    settings = resolve_settings("preview", **({"wavelengths_nm": tuple(wavelengths)}
                                              if wavelengths else {}))
    out = OUT_BUNDLES / f"{preset}{tag}"
    return load_bundle(bake(spec, settings, out))


def sun_dir(elevation_deg: float, azimuth_deg: float = 180.0) -> np.ndarray:
    return direction_from_angles(math.radians(90.0 - elevation_deg), math.radians(azimuth_deg))


def constituent(preset: str, name: str):
    return next(c for c in load_preset(preset).constituents if c.name == name)


# --- optics (paper Figs. 3, 4, 6, 8, 9) -------------------------------------------------

def compute_refractive_indices(lam_nm=np.linspace(300, 1000, 141), fraction=0.03):
    """Hematite's n, k and the paper's mixture (feldspar n = 1.5 + 3 % hematite, Maxwell-
    Garnett with the host's real part, as the original)."""
    hem = read_index_table("hematite_refractive_index.csv")(lam_nm * 1e-9)
    mix = maxwell_garnett(np.full(lam_nm.shape, 1.5 + 0j), hem, fraction)
    return lam_nm, hem, mix


def compute_size_distributions(r=np.logspace(-9, -4.5, 400)):
    """Number distributions dN/d ln r (normalised) of Earth's haze and Mars's dust."""
    out = {}
    for preset, name in (("earth-haze", "haze"), ("mars-dust", "dust")):
        dist = build_distribution(constituent(preset, name).params["size_modes"])
        out[f"{preset} {name}"] = r * dist.pdf(r)
    return r, out


def compute_phase(preset: str, name: str, wavelengths_nm, samples: int = 3601):
    """Phase function P(θ) [1/sr] of a constituent at the wavelengths, θ in degrees."""
    c = constituent(preset, name)
    theta = theta_grid(samples)
    opt = compute_optics(c.name, c.model, c.params, np.asarray(wavelengths_nm) * 1e-9, theta)
    return np.degrees(theta), opt.phase


# --- the Pathfinder-style profile (Fig. 11) --------------------------------------------

def compute_pathfinder_profile(bundle, samples: int = 361):
    """Sun at 75° elevation, its azimuth such that the north-zenith-south great circle
    passes 6° from it; luminance along that circle against the angle from the northern
    horizon (0–180°), normalised to a mean of 1."""
    az = math.degrees(math.asin(math.sin(math.radians(6.0)) / math.cos(math.radians(75.0))))
    sun = direction_from_angles(math.radians(15.0), math.radians(az))
    t = np.radians(np.linspace(0.5, 179.5, samples))
    dirs = np.stack([np.zeros_like(t), np.cos(t), np.sin(t)], -1)
    y = sky_rgb(bundle, dirs, sun, 0.0) @ RGB_TO_XYZ[1]
    return np.degrees(t), y / np.mean(y)


# --- chromaticity (Fig. 12) -------------------------------------------------------------

def dome_directions(step_deg: float = 3.0):
    """Directions over the upper hemisphere and their solid-angle weights."""
    zen = np.radians(np.arange(step_deg / 2, 90.0, step_deg))
    az = np.radians(np.arange(0.0, 360.0, step_deg))
    z, a = np.meshgrid(zen, az, indexing="ij")
    return direction_from_angles(z, a).reshape(-1, 3), np.sin(z).ravel()


def mean_sky_xy(bundle, elevation_deg: float, sun_radius_deg: float = 1.0):
    """CIE 1931 xy of the sky's mean radiance over the dome, the sun's disc (and 1° about
    it) left out."""
    dirs, w = dome_directions()
    sun = sun_dir(elevation_deg)
    keep = dirs @ sun < math.cos(math.radians(sun_radius_deg))
    xyz = (w[keep, None] * sky_rgb(bundle, dirs[keep], sun, 0.0)).sum(0) @ RGB_TO_XYZ.T
    return xyz[:2] / xyz.sum()


def compute_chromaticities(elevations=(0.0, 45.0, 90.0)):
    return {p: [mean_sky_xy(bundle_for(p, wavelengths=COLOUR_WAVELENGTHS, tag="-colour"), e)
                for e in elevations] for p in MARS_MODELS}


def compute_hematite_sweep(fractions=(0.0, 0.02, 0.04, 0.06, 0.08, 0.10), elevation=45.0):
    return [mean_sky_xy(bundle_for("mars-dust", {"inclusion_fraction": f},
                                   COLOUR_WAVELENGTHS, f"-hematite-{f:.2f}"), elevation)
            for f in fractions]


# --- the blue sunset and the rainbow --------------------------------------------------

def compute_sunset_blue_ratio(bundle, elevation_deg: float = 4.0,
                              angles_deg=np.array([1.0, 2.0, 5.0, 10.0, 20.0, 40.0, 90.0])):
    """B/R of the sky at angles from the sun along the almucantar just above it."""
    sun = sun_dir(elevation_deg, 0.0)
    el = math.radians(elevation_deg + 0.0)
    # points on the sky at angle a from the sun, straight up from it (then along the dome)
    dirs = np.stack([direction_from_angles(math.pi / 2 - el - math.radians(a), 0.0)
                     if elevation_deg + a <= 90 else
                     direction_from_angles(math.radians(a) - (math.pi / 2 - el), math.pi)
                     for a in angles_deg])
    rgb = sky_rgb(bundle, dirs, sun, 0.0)
    return angles_deg, rgb[:, 2] / rgb[:, 0]


def compute_rainbow(sun_elevation_deg: float = 10.0, angles=np.linspace(30.0, 60.0, 301)):
    """Spectral radiance of ``earth-rain`` at 680, 550 and 440 nm against the angle from the
    antisolar point, looking up through it (the spectral sky, preview tables)."""
    from mie_core.runtime.spectral_sky import SpectralSky

    os.environ.setdefault("MIE_SKY_CACHE", str(ROOT / "out" / "cache"))
    spec = load_preset("earth-rain")
    sky = SpectralSky(spec, resolve_settings("preview"), Path(os.environ["MIE_SKY_CACHE"]) / "stages")
    e = math.radians(sun_elevation_deg)
    view_el = np.radians(angles) - e        # straight above the antisolar point
    mu = np.sin(view_el)
    mu_s = np.full_like(mu, math.sin(e))
    nu = -np.cos(np.radians(angles))        # cos of the scattering angle (180° − angle)
    r = np.full_like(mu, spec.planet.bottom_radius + 2.0)
    return angles, sky.sky_radiance(r, mu, mu_s, nu), sky.atm.wavelengths_nm


def bow_angle(angles, radiance, lo=38.0, hi=45.0):
    """Angle from the antisolar point [deg] of the primary bow's maximum per wavelength."""
    band = (angles >= lo) & (angles <= hi)
    return angles[band][np.argmax(radiance[band], axis=0)]


# --- plots --------------------------------------------------------------------------------

def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def fig_optics(out: Path) -> list[str]:
    plt = _plt()
    lam, hem, mix = compute_refractive_indices()
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(lam, hem.real, label="hematite n"); ax[0].plot(lam, mix.real, label="3 % mixture n")
    ax[0].set_xlabel("wavelength [nm]"); ax[0].legend(); ax[0].set_title("real part n")
    ax[1].semilogy(lam, hem.imag, label="hematite k"); ax[1].semilogy(lam, mix.imag, label="3 % mixture k")
    ax[1].set_xlabel("wavelength [nm]"); ax[1].legend(); ax[1].set_title("imaginary part k")
    fig.tight_layout(); fig.savefig(out / "refractive_index.png", dpi=110); plt.close(fig)

    r, dists = compute_size_distributions()
    fig, ax = plt.subplots(figsize=(6, 3.6))
    for label, d in dists.items():
        ax.loglog(r * 1e6, d / d.max(), label=label)
    ax.set_ylim(1e-8, 2); ax.set_xlabel("radius [µm]"); ax.set_ylabel("dN/d ln r (max 1)")
    ax.legend(); fig.tight_layout(); fig.savefig(out / "size_distributions.png", dpi=110); plt.close(fig)

    wl = (440.0, 550.0, 680.0)
    curves = [("earth-haze haze", *compute_phase("earth-haze", "haze", [550.0])),
              ("earth-rain rain", *compute_phase("earth-rain", "rain", [550.0]))]
    th, dust = compute_phase("mars-dust", "dust", wl)
    _, costa = compute_phase("mars-costa", "aerosols", wl)
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for a, xmax in zip(ax, (180, 20)):
        for label, t, p in curves:
            a.semilogy(t, p[0], label=f"{label} 550 nm")
        for i, w in enumerate(wl):
            a.semilogy(th, dust[i], label=f"mars-dust (Mie) {w:.0f} nm")
            a.semilogy(th, costa[i], "--", label=f"Costa DHG {w:.0f} nm")
        a.set_xlim(0, xmax); a.set_xlabel("scattering angle [deg]"); a.set_ylabel("P [1/sr]")
    ax[0].legend(fontsize=7); fig.tight_layout()
    fig.savefig(out / "phase_functions.png", dpi=110); plt.close(fig)
    return ["refractive_index.png", "size_distributions.png", "phase_functions.png"]


def fig_pathfinder(out: Path) -> list[str]:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for p in MARS_MODELS:
        t, y = compute_pathfinder_profile(bundle_for(p))
        ax.semilogy(t, y, label=p)
    ax.set_xlabel("angle from the northern horizon [deg]")
    ax.set_ylabel("luminance / mean"); ax.legend(); ax.set_title("sun 75° high, circle 6° from it")
    fig.tight_layout(); fig.savefig(out / "pathfinder_profile.png", dpi=110); plt.close(fig)
    return ["pathfinder_profile.png"]


def fig_chromaticity(out: Path) -> list[str]:
    plt = _plt()
    from colour.plotting import plot_chromaticity_diagram_CIE1931

    chroma = compute_chromaticities()
    fractions = (0.0, 0.02, 0.04, 0.06, 0.08, 0.10)
    sweep = np.array(compute_hematite_sweep(fractions))
    fig, ax = plot_chromaticity_diagram_CIE1931(show=False, title=False)
    for p, xy in chroma.items():
        xy = np.array(xy)
        ax.plot(xy[:, 0], xy[:, 1], "o-", label=f"{p} (sun 0°, 45°, 90°)")
    ax.plot(sweep[:, 0], sweep[:, 1], "s-k", label="mars-dust hematite 0–10 % (sun 45°)")
    ax.annotate("0 %", sweep[0]); ax.annotate("10 %", sweep[-1])
    ax.set_xlim(0.25, 0.55); ax.set_ylim(0.25, 0.45); ax.legend(fontsize=7)
    fig.savefig(out / "chromaticity.png", dpi=110); plt.close(fig)
    return ["chromaticity.png"]


def fig_rainbow(out: Path) -> list[str]:
    plt = _plt()
    angles, rad, wl = compute_rainbow()
    fig, ax = plt.subplots(figsize=(7, 3.8))
    for i, w in enumerate(wl):
        ax.plot(angles, rad[:, i] / rad[:, i].max(), label=f"{w:.0f} nm",
                color={680.0: "r", 550.0: "g", 440.0: "b"}.get(float(w), None))
    ax.set_xlabel("angle from the antisolar point [deg]"); ax.set_ylabel("radiance (max 1)")
    ax.set_title("earth-rain, sun 10° high"); ax.legend()
    fig.tight_layout(); fig.savefig(out / "rainbow.png", dpi=110); plt.close(fig)
    return ["rainbow.png"]


def fig_fisheye(out: Path, elevations=(90.0, 45.0, 10.0, 2.0), size: int = 192) -> list[str]:
    plt = _plt()
    tiles = out / "fisheye"
    tiles.mkdir(exist_ok=True)
    names = []
    for p in MARS_MODELS + ("earth-clear",):
        for e in elevations:
            f = tiles / f"{p}-{e:.0f}.png"
            subprocess.run([sys.executable, "-m", "blender_addon", "render", "--preset", p,
                            "--sun-elevation", str(e), "--sun-azimuth", "90", "--camera",
                            "fisheye", "--tonemap", "paper", "--resolution", f"{size}x{size}",
                            "--samples", "8", "-o", str(f)], check=True, cwd=ROOT,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            names.append((p, e, f))
    rows = MARS_MODELS + ("earth-clear",)
    fig, ax = plt.subplots(len(rows), len(elevations), figsize=(2.2 * len(elevations), 2.3 * len(rows)))
    for p, e, f in names:
        a = ax[rows.index(p), elevations.index(e)]
        a.imshow(plt.imread(f)); a.set_xticks([]); a.set_yticks([])
        a.set_title(f"{p}, sun {e:.0f}°", fontsize=8)
    fig.tight_layout(); fig.savefig(out / "fisheye.png", dpi=100); plt.close(fig)
    return ["fisheye.png"]


BUILTIN_CHILD = r"""
import math, sys
import numpy as np
import bpy
sys.path.insert(0, {root!r})
sys.path.insert(0, {root!r} + "/benchmarks")
from bench_scene import builtin_sky
from blender_addon import api
from mie_core.lut.bundle import read_exr
bpy.ops.wm.read_homefile(use_empty=True)
scene = bpy.context.scene
scene.world, sky = builtin_sky(bpy, {elevation!r})
sky.sun_rotation = math.radians({azimuth!r})  # measured: 90° puts the sun where our azimuth 90° (east) is
api.add_fisheye_camera(scene)
api.configure_cycles(scene, {size!r}, {size!r}, 8)
exr = {out!r} + ".linear.exr"
api.render_still(scene, exr)
rgb = read_exr(exr).get("RGBA")[..., :3]
n = rgb.shape[0]
y, x = np.mgrid[0:n, 0:n]
dome = (x - n / 2 + 0.5) ** 2 + (y - n / 2 + 0.5) ** 2 < (n / 2) ** 2
lum = float(np.mean(rgb[dome] @ np.array([0.2126, 0.7152, 0.0722])))
ev = math.log2(0.3 / max(lum, 1e-12))  # the paper's constant: the sky's mean to 0.3
print(ev)
"""


def fig_builtin(out: Path, elevations=(90.0, 45.0, 10.0, 2.0), size: int = 192) -> list[str]:
    """`earth-clear` next to Blender's built-in Sky Texture (multiple scattering, or Nishita
    before 4.5) at the same suns: fisheye renders, each exposed so that its own mean sky
    luminance maps to 0.3 (the paper's tone mapping), as in :func:`fig_fisheye`."""
    import os

    from blender_addon.render import paper_tonemap
    from mie_core.lut.bundle import read_exr

    plt = _plt()
    tiles = out / "fisheye"
    tiles.mkdir(exist_ok=True)
    fig, ax = plt.subplots(2, len(elevations), figsize=(2.2 * len(elevations), 4.6))
    for k, e in enumerate(elevations):
        ours = tiles / f"earth-clear-{e:.0f}.png"
        if not ours.exists():
            subprocess.run([sys.executable, "-m", "blender_addon", "render", "--preset",
                            "earth-clear", "--sun-elevation", str(e), "--sun-azimuth", "90",
                            "--camera", "fisheye", "--tonemap", "paper", "--resolution",
                            f"{size}x{size}", "--samples", "8", "-o", str(ours)], check=True,
                           cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        base = str(tiles / f"builtin-{e:.0f}")
        code = BUILTIN_CHILD.format(root=str(ROOT), elevation=e, azimuth=90.0, size=size, out=base)
        res = subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT,
                             capture_output=True, text=True)
        ev = float(res.stdout.strip().splitlines()[-1])
        rgb = read_exr(base + ".linear.exr").get("RGBA")[..., :3]
        os.remove(base + ".linear.exr")
        builtin = paper_tonemap(rgb, ev)[::-1]  # EXR rows bottom first
        plt.imsave(base + ".png", builtin)
        for row, (img, name) in enumerate(((plt.imread(ours), "Mie Sky earth-clear"),
                                           (builtin, "Blender Sky Texture"))):
            a = ax[row, k]
            a.imshow(img); a.set_xticks([]); a.set_yticks([])
            a.set_title(f"{name}, sun {e:.0f}°", fontsize=7)
    fig.tight_layout(); fig.savefig(out / "earth_vs_builtin.png", dpi=100); plt.close(fig)
    return ["earth_vs_builtin.png"]


STATEMENTS = {
    "refractive_index.png": "Figs. 3–4: hematite absorbs strongly in the blue and weakly in "
    "the red; 3 % of it mixed into feldspar (n = 1.5) by Maxwell-Garnett gives a k that falls "
    "by orders of magnitude from blue to red, which makes the dust red.",
    "size_distributions.png": "Figs. 6, 8: Earth's haze is bimodal log-normal (modes near "
    "0.08 and 1.1 µm); Mars's dust is bimodal modified log-normal (r_eff 0.04 and 1.4 µm, "
    "1000 : 1 by number).",
    "phase_functions.png": "Fig. 9: Mie dust has a much sharper forward peak than Costa's "
    "double Henyey-Greenstein, strongest in the blue (440 nm) — the origin of the blue glow "
    "around the sun; rain drops show the rainbow (~138°) and glory features; log scale over "
    "0–180° and zoomed on 0–20°.",
    "pathfinder_profile.png": "Fig. 11: along the great circle through the zenith passing 6° "
    "from a sun 75° high, the Mie dust gives a sharp peak near the sun, as Pathfinder measured; "
    "Collienne's Cornette-Shanks and Costa's DHG are flatter.",
    "chromaticity.png": "Fig. 12: mean sky chromaticity (whole dome, without the sun's disc) "
    "at sun elevations 0°, 45°, 90°; with more hematite the sky gets redder (x grows; 'without "
    "hematite, the Martian sky would be grey').",
    "rainbow.png": "Rainbow (`earth-rain`): the primary bow near 42° from the antisolar "
    "point with its red outside its blue, Alexander's dark band, and the secondary bow near "
    "51° with the order reversed.",
    "earth_vs_builtin.png": "Fig. 13's comparison on Earth: `earth-clear` (Rayleigh gas with "
    "depolarisation, ozone, Mie haze) next to Blender's built-in Sky Texture (Rayleigh and Mie "
    "by Nishita's model, multiple scattering where the Blender has it) at the same suns, each "
    "exposed for its own mean sky; the Mie haze brightens and whitens the aureole and the "
    "horizon.",
    "fisheye.png": "Fig. 13: full-sky fisheye renders (the paper's tone mapping: linear × "
    "constant, γ 1/2.2) of the three Mars models and Earth at several sun elevations; the Mie "
    "dust shows the bright, bluish aureole and reddish sky away from the sun.",
}


def write_readme(out: Path, figures: list[str], timings: dict) -> None:
    lines = ["# Validation figures", "",
             "Made by `python benchmarks/figures.py` from the current code (preview-tier bakes, "
             f"colour bakes with {len(COLOUR_WAVELENGTHS)} wavelengths; the numpy evaluator, "
             "the spectral sky and the `render` command). Each figure with the statement of "
             "Schneegans et al. it checks; `tests/test_paper_facts.py` pins the qualitative "
             "facts.", ""]
    for f in figures:
        lines += [f"## {f}", "", STATEMENTS.get(f, ""), "", f"![{f}]({f})", ""]
    lines += ["Timings [s]: " + ", ".join(f"{k} {v:.0f}" for k, v in timings.items()), ""]
    (out / "README.md").write_text("\n".join(lines), encoding="utf-8")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs" / "validation"))
    ap.add_argument("--skip-renders", action="store_true", help="no Cycles fisheye renders")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figures, timings = [], {}
    steps = [fig_optics, fig_pathfinder, fig_chromaticity, fig_rainbow]
    if not args.skip_renders:
        steps += [fig_fisheye, fig_builtin]
    for step in steps:
        t0 = time.perf_counter()
        figures += step(out)
        timings[step.__name__] = time.perf_counter() - t0
        print(f"{step.__name__}: {timings[step.__name__]:.1f} s", flush=True)
    write_readme(out, figures, timings)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
