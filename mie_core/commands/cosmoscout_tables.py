"""``python -m mie_core cosmoscout-tables``: CosmoScout VR CSV tables from its settings.

Reads a CosmoScout Mie settings JSON (and/or density settings JSON) and writes
``PREFIX_phase.csv``, ``PREFIX_scattering.csv``, ``PREFIX_absorption.csv`` (and
``PREFIX_density.csv``) in the original's layout, computed by our deterministic Mie
quadrature instead of the original's Monte-Carlo radius sampling.
"""
from __future__ import annotations

NAME = "cosmoscout-tables"
HELP = "write CosmoScout VR phase/scattering/absorption/density CSV tables from its JSON settings"


def add_arguments(parser) -> None:
    parser.add_argument("--mie-settings", metavar="FILE.json",
                        help="CosmoScout Mie settings (sizeModes, ior, inclusion)")
    parser.add_argument("--density-settings", metavar="FILE.json",
                        help="CosmoScout density settings (densityModes)")
    parser.add_argument("--number-density", type=float, default=1000.0,
                        help="particles per m³ (default 1000, as the original)")
    parser.add_argument("--theta-samples", type=int, default=91,
                        help="angles from 0 to 90° inclusive; the table has 2T-1 angles to "
                        "180° (default 91)")
    parser.add_argument("--radius-samples", default="auto",
                        help="radii per size mode, or 'auto' (refine until tables change by "
                        "< --tolerance; default)")
    parser.add_argument("--tolerance", type=float, default=2e-3,
                        help="--radius-samples auto: target for beta_sca/beta_abs relative to "
                        "beta_ext (default 2e-3)")
    parser.add_argument("--phase-tolerance", type=float, default=1e-2,
                        help="--radius-samples auto: target for the phase table in ∫|ΔP|dΩ "
                        "(default 1e-2)")
    parser.add_argument("--lambdas", help="comma-separated wavelengths in m (default 15 "
                        "from 360 to 830 nm)")
    parser.add_argument("--forward-peak", choices=("energy", "sample"), default="energy",
                        help="the 0° phase value: 'energy' (default) holds the forward lobe's "
                        "energy, so the linearly interpolated table integrates to 1; "
                        "'sample' is the point value P(0°), as the original generator writes")
    parser.add_argument("--phase-flattening", type=float, default=0.0,
                        help="mix the phase with the isotropic one: (1-F) P + F/(4π), F in [0, 1]")
    parser.add_argument("--altitude-samples", type=int, default=1024,
                        help="density samples (default 1024)")
    parser.add_argument("--min-altitude", type=float, default=0.0, help="m (default 0)")
    parser.add_argument("--max-altitude", type=float, default=80000.0, help="m (default 80000)")
    parser.add_argument("--output", required=True, metavar="PREFIX", help="output file prefix")


def run(args) -> int:
    import numpy as np

    from mie_core.interop import cosmoscout as cs
    from mie_core.errors import MieSkyError
    from mie_core.optics.particles import default_wavelengths, mie_bulk_optics

    if not args.mie_settings and not args.density_settings:
        raise MieSkyError("give --mie-settings FILE.json and/or --density-settings FILE.json")
    for name, value, lo, hi in (("--theta-samples", args.theta_samples, 2, 10000),
                                ("--altitude-samples", args.altitude_samples, 2, 10_000_000)):
        if not lo <= value <= hi:
            raise MieSkyError(f"{name} {value}: allowed {lo} to {hi}")
    for name, value in (("--tolerance", args.tolerance), ("--phase-tolerance", args.phase_tolerance)):
        if not (np.isfinite(value) and 1e-12 <= value <= 1.0):
            raise MieSkyError(f"{name} {value}: allowed 1e-12 to 1")
    for name, value in (("--min-altitude", args.min_altitude), ("--max-altitude", args.max_altitude)):
        if not (np.isfinite(value) and 0.0 <= value <= 1e7):
            raise MieSkyError(f"{name} {value}: allowed 0 to 1e7 m")
    from pathlib import Path

    prefix = Path(args.output)
    parent = prefix.parent if str(prefix.parent) else Path(".")
    if not parent.is_dir():
        raise MieSkyError(f"--output {args.output!r}: the folder {str(parent)!r} does not exist "
                          "or is not a folder")
    if prefix.is_dir():
        raise MieSkyError(f"--output {args.output!r} is a folder; give a file prefix, e.g. "
                          f"{str(prefix / 'haze')!r}")
    written = []
    if args.mie_settings:
        if args.lambdas:
            try:
                lam = np.array([float(v) for v in args.lambdas.split(",") if v.strip()])
            except ValueError as exc:
                raise MieSkyError(f"--lambdas must be comma-separated metres, got "
                                  f"{args.lambdas!r}") from exc
        else:
            lam = default_wavelengths()
        if lam.size == 0 or lam.size > 1000 or np.any(~np.isfinite(lam)) or np.any(lam <= 0) \
                or np.any(lam > 1e-3):
            raise MieSkyError(f"--lambdas must be wavelengths in metres (e.g. 440e-9), got "
                              f"{args.lambdas!r}")
        if not (np.isfinite(args.number_density) and args.number_density <= 1e30):
            raise MieSkyError(f"--number-density must be at most 1e30 per m³, got "
                              f"{args.number_density}")
        if not 0 <= args.phase_flattening <= 1:
            raise MieSkyError(f"--phase-flattening must be in [0, 1], got {args.phase_flattening}")
        if not (np.isfinite(args.number_density) and args.number_density >= 0):
            raise MieSkyError(f"--number-density must be >= 0 per m³, got {args.number_density}")
        rs = None
        if str(args.radius_samples) != "auto":
            try:
                rs = int(args.radius_samples)
            except ValueError as exc:
                raise MieSkyError(f"--radius-samples must be an integer >= 4 or 'auto', got "
                                  f"{args.radius_samples!r}") from exc
            if not 4 <= rs <= 4097:
                raise MieSkyError(f"--radius-samples {rs}: allowed 4 to 4097 or 'auto'")
        dist, index = cs.read_mie_settings(args.mie_settings)
        theta = cs.cosmoscout_theta(args.theta_samples)
        out = mie_bulk_optics(dist, index, args.number_density, lam, theta,
                              radius_samples=rs, tolerance=args.tolerance,
                              phase_tolerance=args.phase_tolerance,
                              forward_peak=args.forward_peak)
        phase = (1 - args.phase_flattening) * out.phase + args.phase_flattening / (4 * np.pi)
        cs.write_phase_csv(args.output + "_phase.csv", lam, theta, phase)
        cs.write_coefficient_csv(args.output + "_scattering.csv", lam, out.beta_sca, "beta_sca")
        cs.write_coefficient_csv(args.output + "_absorption.csv", lam, out.beta_abs, "beta_abs")
        written += [args.output + s for s in ("_phase.csv", "_scattering.csv", "_absorption.csv")]
        print(f"radii per mode: {out.radius_samples}")
    if args.density_settings:
        if args.altitude_samples < 2 or not args.max_altitude > args.min_altitude:
            raise MieSkyError("--altitude-samples must be >= 2 and --max-altitude > --min-altitude")
        modes = cs.read_density_settings(args.density_settings)
        h = np.linspace(args.min_altitude, args.max_altitude, args.altitude_samples)
        cs.write_density_csv(args.output + "_density.csv", cs.sample_density(modes, h))
        written.append(args.output + "_density.csv")
    for w in written:
        print(f"wrote {w}")
    return 0
