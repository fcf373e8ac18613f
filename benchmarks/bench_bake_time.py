"""Bake time of checkouts side by side (issue 17): production bakes with an empty stage cache,
interleaved round by round, each in its own process.

    python benchmarks/bench_bake_time.py [--roots CHECKOUT,CHECKOUT] [--presets ...]
                                         [--tier production] [--rounds 3] [--json OUT]

For every round, every checkout (``--roots``: folders holding a ``mie_core``; default this
one) and every preset, ``mie_core.atmosphere.bake.bake`` runs in a fresh Python process with
that checkout first on ``sys.path`` and a new, empty stage cache, and reports the bake's wall
time, its stages' times (``timings_s`` of the bundle), the process's user and system CPU
time and its peak RSS. Interleaving the checkouts within each round spreads this shared
machine's slow minutes over all of them; the summary prints each checkout's median per
preset. Nothing is asserted: the figures are for the README and the issue notes.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_precompute import bake_in_child  # noqa: E402


def bake_once(root: Path, preset: str, tier: str) -> dict:
    """One bake in a fresh process from the checkout ``root`` (bench_precompute's child);
    its figures."""
    with tempfile.TemporaryDirectory(prefix="mie-sky-bench-") as tmp:
        r = bake_in_child(preset, tier, Path(tmp) / "bundle", root=root)
    return {"wall_s": r["total"], "timings_s": r["timings"], "user_s": r["user_s"],
            "system_s": r["system_s"], "peak_mib": r["peak_mib"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--roots", default=str(ROOT), help="comma-separated checkouts")
    ap.add_argument("--presets", default="earth-bruneton,earth-haze,mars-dust")
    ap.add_argument("--tier", default="production")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--json", default=None, help="write every bake's figures to this file")
    args = ap.parse_args(argv)
    roots = [Path(r).resolve() for r in args.roots.split(",") if r]
    for root in roots:
        if not (root / "mie_core" / "__init__.py").is_file():
            print(f"--roots: {root} holds no mie_core package", file=sys.stderr)
            return 2
    presets = [p for p in args.presets.split(",") if p]
    print(f"bench_bake_time: {args.tier}, {args.rounds} rounds; machine: {platform.machine()} "
          f"{platform.processor() or ''}, {os.cpu_count()} cores (shared), Python "
          f"{platform.python_version()}, MIE_SKY_THREADS={os.environ.get('MIE_SKY_THREADS', '')!r}")
    rows = []
    for rnd in range(1, args.rounds + 1):
        for root in roots:
            for preset in presets:
                r = bake_once(root, preset, args.tier)
                r.update(round=rnd, root=str(root), preset=preset, tier=args.tier)
                rows.append(r)
                stages = " ".join(f"{k[:6]} {v:.2f}" for k, v in sorted(r["timings_s"].items()))
                print(f"  round {rnd} {root.name:>14s} {preset:15s} {r['wall_s']:6.2f} s  "
                      f"cpu user {r['user_s']:6.2f} sys {r['system_s']:5.2f} s  "
                      f"peak {r['peak_mib']:5.0f} MiB  [{stages}]", flush=True)
    print("\nmedian wall time [s] (system CPU [s]) per checkout and preset")
    for root in roots:
        cells = []
        for preset in presets:
            mine = [r for r in rows if r["root"] == str(root) and r["preset"] == preset]
            cells.append(f"{preset} {statistics.median(r['wall_s'] for r in mine):.1f} "
                         f"({statistics.median(r['system_s'] for r in mine):.1f})")
        print(f"  {str(root):40s} " + ", ".join(cells))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
