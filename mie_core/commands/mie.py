"""``python -m mie_core mie``: Mie results for one sphere.

Output with ``--json`` (one object)::

    {"m": [n, k], "x": x, "qext": ..., "qsca": ..., "qabs": ..., "qback": ..., "g": ...,
     "angles_deg": [θ...], "s1": [[re, im], ...], "s2": [[re, im], ...],
     "intensity": [(|S1|²+|S2|²)/2, ...]}

Conventions of Bohren & Huffman (1983): m = n + ik with k ≥ 0 absorbing, S1/S2
dimensionless with Re S(0°) = x² Q_ext/4, Q_back = 4|S1(180°)|²/x².
"""
from __future__ import annotations

import argparse
import re

NAME = "mie"
#: At most this many scattering angles in one call.
MAX_ANGLES = 10000
HELP = "Mie efficiencies, asymmetry and amplitudes S1, S2 of one sphere"


_NUM = r"(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
#: n, or n+kj / n-kj with both numbers written out ("1.5+j" is not read as 1.5+1j).
_COMPLEX = re.compile(rf"\+?({_NUM})(?:([+-]{_NUM})[ij])?")


def _complex(text: str) -> complex:
    match = _COMPLEX.fullmatch(str(text).replace(" ", ""))
    if not match:
        raise argparse.ArgumentTypeError(
            f"refractive index {text!r} is not a complex number like 1.33+1e-8j "
            "(n, or n+kj with both numbers written out)")
    return complex(float(match.group(1)), float(match.group(2) or 0.0))


def add_arguments(parser) -> None:
    parser.add_argument("--m", type=_complex, required=True,
                        help="relative refractive index n+kj, k >= 0 absorbs (e.g. 1.33+1e-8j)")
    parser.add_argument("--x", type=float, required=True, help="size parameter 2πr/λ")
    parser.add_argument("--angles", default="0,90,180",
                        help="comma-separated scattering angles in degrees (default 0,90,180)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    import json

    import numpy as np

    from mie_core.errors import MieSkyError
    from mie_core.optics.mie import mie_sphere

    try:
        angles = [float(a) for a in str(args.angles).split(",") if a.strip()]
    except ValueError as exc:
        raise MieSkyError(f"--angles must be comma-separated degrees, got {args.angles!r}") from exc
    if not angles:
        raise MieSkyError("--angles needs at least one angle in degrees")
    if any(not (0 <= a <= 180) for a in angles):
        raise MieSkyError(f"--angles must lie in [0, 180] degrees, got {args.angles!r}")
    if len(angles) > MAX_ANGLES:
        raise MieSkyError(f"--angles: {len(angles)} angles; at most {MAX_ANGLES}")
    r = mie_sphere(args.m, args.x, np.radians(angles))
    values = [r.qext, r.qsca, r.qabs, r.qback, r.g, r.s1, r.s2]
    if not all(np.all(np.isfinite(v)) for v in values):
        raise MieSkyError(f"m = {args.m}, x = {args.x:g}: the Mie series did not give finite "
                          "results (outside its numerical range)")
    s1, s2 = r.s1, r.s2
    out = {
        "m": [args.m.real, args.m.imag], "x": args.x,
        "qext": float(r.qext), "qsca": float(r.qsca), "qabs": float(r.qabs),
        "qback": float(r.qback), "g": float(r.g),
        "angles_deg": angles,
        "s1": [[float(v.real), float(v.imag)] for v in s1],
        "s2": [[float(v.real), float(v.imag)] for v in s2],
        "intensity": [float(v) for v in r.intensity],
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(f"m = {args.m}, x = {args.x:g}")
    for k in ("qext", "qsca", "qabs", "qback", "g"):
        print(f"{k:6s} = {out[k]:.10g}")
    print(f"{'angle':>8s} {'S1':>40s} {'S2':>40s}")
    for a, p, q in zip(angles, s1, s2):
        print(f"{a:8.3f} {p.real:19.10e}{p.imag:+19.10e}j {q.real:19.10e}{q.imag:+19.10e}j")
    return 0
