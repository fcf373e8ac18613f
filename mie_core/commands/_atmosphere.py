"""What the ``bake`` and ``sky`` subcommands share: the atmosphere and the settings from
their common options (``--preset``, ``--optical-depth``, ``--tier``, ``--wavelengths``,
``--orders``, ``--multiple-scattering``). Not a subcommand (its name starts with ``_``)."""
from __future__ import annotations


def spec_and_settings(args):
    """The preset (with the optical-depth override) and the resolved settings of ``args``.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed options; ``optical_depth`` is the column optical depth τ [unitless],
        ``wavelengths`` comma-separated wavelengths [nm].

    Returns
    -------
    tuple of (AtmosphereSpec, Settings)
    """
    from mie_core.atmosphere.settings import parse_wavelengths, resolve_settings
    from mie_core.atmosphere.spec import apply_overrides, load_preset

    spec = load_preset(args.preset)
    if args.optical_depth is not None:
        spec = apply_overrides(spec, {"optical_depth": args.optical_depth})
    wavelengths = parse_wavelengths(args.wavelengths) if args.wavelengths else None
    tail = False if getattr(args, "no_geometric_tail", False) else None   # None: the tier's
    settings = resolve_settings(args.tier, wavelengths_nm=wavelengths, orders=args.orders,
                                multiple_scattering=args.multiple_scattering,
                                geometric_tail=tail)
    return spec, settings
