"""``python -m mie_core bake``: bake a preset into a LUT bundle folder."""
from __future__ import annotations

import json
import sys

NAME = "bake"
HELP = "bake a preset's tables into a LUT bundle folder (EXR tables + metadata.json)"


def add_arguments(parser) -> None:
    from mie_core.atmosphere.settings import DEFAULT_TIER, TIERS
    from mie_core.atmosphere.spec import DEFAULT_PRESET

    parser.add_argument("--preset", default=DEFAULT_PRESET,
                        help=f"preset name in presets/ or path to a .toml file (default {DEFAULT_PRESET})")
    parser.add_argument("--output", "-o", default=None,
                        help="bundle folder to write: a new or empty folder, or an existing bundle "
                             "(default: out/bundles/PRESET-TIER)")
    parser.add_argument("--tier", default=DEFAULT_TIER, choices=list(TIERS),
                        help=f"quality tier (default {DEFAULT_TIER})")
    parser.add_argument("--wavelengths", default=None,
                        help="comma-separated wavelengths in nm, e.g. 680,550,440 (default: the tier's)")
    parser.add_argument("--multiple-scattering", default=None, choices=["bruneton", "hillaire"],
                        help="orders >= 2: full iteration (bruneton) or Hillaire 2020's isotropic "
                             "approximation (default: the tier's)")
    parser.add_argument("--orders", type=int, default=None,
                        help="scattering orders computed one by one (default: the tier's)")
    parser.add_argument("--no-geometric-tail", action="store_true",
                        help="only the orders asked for: without the geometric tail that otherwise adds "
                             "the orders beyond them (from 3 orders on)")
    parser.add_argument("--optical-depth", type=float, default=None, metavar="TAU",
                        help="vertical optical depth of the preset's dust or aerosol: at 880 nm "
                             "on Mars (as Pancam/Mastcam report it), at 550 nm on Earth (AOD); "
                             "the number density follows from it (default: the preset's)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    parser.add_argument("--quiet", "-q", action="store_true", help="no progress on stderr")


def run(args) -> int:
    from pathlib import Path

    from mie_core.atmosphere.bake import bake
    from mie_core.atmosphere.spec import safe_name
    from mie_core.commands._atmosphere import spec_and_settings

    spec, settings = spec_and_settings(args)
    # The default folder is built from the (validated, and once more sanitised) name; a given
    # one must be new, empty or a bundle of ours (checked before any work, in bake()).
    out = Path(args.output or f"out/bundles/{safe_name(spec.name)}-{args.tier}")

    def progress(stage, fraction):
        if not args.quiet:
            print(f"\r{stage:<20s} {fraction * 100:5.1f} %", end="", file=sys.stderr, flush=True)

    path = bake(spec, settings, out, progress)
    if not args.quiet:
        print(file=sys.stderr)
    from mie_core.lut.bundle import read_metadata

    meta = read_metadata(path)
    if args.json:
        print(json.dumps({"bundle": str(path), "preset": spec.name, "tier": args.tier,
                          "timings_s": meta["timings_s"], "stage_hashes": meta["stage_hashes"]},
                         indent=1))
    else:
        print(f"wrote {path}")
    return 0
