"""``python -m mie_core sky``: spectral sky radiance, transmittance and irradiance for view
rays, from the (cached) bake of a preset."""
from __future__ import annotations

import itertools
import json

NAME = "sky"
#: At most this many view rays (altitudes × sun zeniths × view zeniths × azimuths) in a call.
MAX_COMBINATIONS = 100_000
HELP = "sky radiance, transmittance and irradiance for view rays (bakes or reuses the cache)"


def add_arguments(parser) -> None:
    from mie_core.atmosphere.settings import DEFAULT_TIER, TIERS
    from mie_core.atmosphere.spec import DEFAULT_PRESET

    parser.add_argument("--preset", default=DEFAULT_PRESET, help="preset name or .toml path")
    for opt, unit in (("--altitude", "observer altitude above the ground, m"),
                      ("--sun-zenith", "sun zenith angle, degrees"),
                      ("--view-zenith", "view zenith angle, degrees"),
                      ("--azimuth", "view azimuth relative to the sun, degrees")):
        parser.add_argument(opt, required=True,
                            help=f"{unit}; one value or a comma-separated list (all combinations)")
    parser.add_argument("--tier", default=DEFAULT_TIER, choices=list(TIERS))
    parser.add_argument("--multiple-scattering", default=None, choices=["bruneton", "hillaire"],
                        help="orders >= 2: full iteration (bruneton) or Hillaire 2020's isotropic "
                             "approximation (default: the tier's)")
    parser.add_argument("--orders", type=int, default=None, help="scattering orders computed one by one")
    parser.add_argument("--no-geometric-tail", action="store_true",
                        help="only the orders asked for: without the geometric tail that otherwise adds "
                             "the orders beyond them (from 3 orders on)")
    parser.add_argument("--wavelengths", default=None, help="comma-separated nm, e.g. 680,550,440")
    parser.add_argument("--cache", default=None,
                        help="stage cache folder (default: $MIE_SKY_CACHE/stages or out/cache)")
    parser.add_argument("--optical-depth", type=float, default=None, metavar="TAU",
                        help="vertical optical depth of the preset's dust or aerosol: at 880 nm "
                             "on Mars (as Pancam/Mastcam report it), at 550 nm on Earth (AOD); "
                             "the number density follows from it (default: the preset's)")
    parser.add_argument("--json", action="store_true", help="print JSON (the only output format)")


def _values(option: str, text: str, low: float, high: float):
    from mie_core.errors import MieSkyError

    try:
        values = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise MieSkyError(f"{option} {text!r}: expected a number or a comma-separated list") from None
    if not values:
        raise MieSkyError(f"{option} {text!r}: no value given")
    if len(values) > MAX_COMBINATIONS:
        raise MieSkyError(f"{option}: {len(values)} values; at most {MAX_COMBINATIONS}")
    for v in values:
        if not low <= v <= high:
            raise MieSkyError(f"{option} {v:g} is out of range; allowed {low:g} to {high:g}")
    return values


def run(args) -> int:
    import math
    import os
    from pathlib import Path

    import numpy as np

    from mie_core.commands._atmosphere import spec_and_settings
    from mie_core.errors import MieSkyError
    from mie_core.runtime.spectral_sky import SpectralSky

    altitudes = _values("--altitude", args.altitude, 0.0, 1e9)
    sun_z = _values("--sun-zenith", args.sun_zenith, 0.0, 180.0)
    view_z = _values("--view-zenith", args.view_zenith, 0.0, 180.0)
    azimuths = _values("--azimuth", args.azimuth, -360.0, 360.0)
    n = len(altitudes) * len(sun_z) * len(view_z) * len(azimuths)
    if n > MAX_COMBINATIONS:
        raise MieSkyError(f"{n} combinations of --altitude, --sun-zenith, --view-zenith and "
                          f"--azimuth: at most {MAX_COMBINATIONS}")
    spec, settings = spec_and_settings(args)
    cache = Path(args.cache or (Path(os.environ["MIE_SKY_CACHE"]) / "stages"
                                if os.environ.get("MIE_SKY_CACHE") else "out/cache"))
    if cache.exists() and not cache.is_dir():
        raise MieSkyError(f"--cache {str(cache)!r} is not a folder")
    sky = SpectralSky(spec, settings, cache)
    R0 = spec.planet.bottom_radius
    combos = list(itertools.product(altitudes, sun_z, view_z, azimuths))
    h, sz, vz, az = (np.array(c, float) for c in zip(*combos))
    r = R0 + h
    mu, mu_s = np.cos(np.radians(vz)), np.cos(np.radians(sz))
    nu = mu * mu_s + np.sin(np.radians(vz)) * np.sin(np.radians(sz)) * np.cos(np.radians(az))
    radiance = sky.sky_radiance(r, mu, mu_s, nu)
    trans = sky.transmittance(r, mu)
    e_sun = sky.sun_irradiance(r, mu_s)
    e_sky = sky.sky_irradiance(r, mu_s)
    rgb = sky.rgb(radiance)
    lum = sky.luminance(radiance)
    records = [{
        "altitude_m": combos[i][0], "sun_zenith_deg": combos[i][1],
        "view_zenith_deg": combos[i][2], "azimuth_deg": combos[i][3],
        "wavelengths_nm": list(settings.wavelengths_nm),
        "radiance": radiance[i].tolist(), "transmittance": trans[i].tolist(),
        "sun_irradiance": e_sun[i].tolist(), "sky_irradiance": e_sky[i].tolist(),
        "rgb": rgb[i].tolist(), "luminance": float(lum[i]),
    } for i in range(len(combos))]
    finite = all(math.isfinite(x) for rec in records
                 for key in ("radiance", "transmittance", "sun_irradiance", "sky_irradiance", "rgb")
                 for x in rec[key]) and all(math.isfinite(rec["luminance"]) for rec in records)
    if not finite:
        raise MieSkyError("the sky came out non-finite for these inputs (the preset's numbers "
                          "are outside what the model can compute)")
    out = records[0] if len(records) == 1 else records
    print(json.dumps(out, indent=1, allow_nan=False))
    return 0
