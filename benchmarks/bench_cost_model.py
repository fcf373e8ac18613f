"""The bake's cost model (mie_core.atmosphere.cost) against measured bakes: per stage, the
work units, the measured seconds, the seconds the default rates predict and the rate the
bake measured (seconds per unit, to refit DEFAULT_RATES / FIXED_S from).

    python benchmarks/bench_cost_model.py [--cases mars-dust:preview,earth-clear:production]
        [--rebake]

Each case bakes with an empty stage cache, in this process (the first bake also pays the
one-time imports, which the model leaves out). ``--rebake`` then changes each knob (ground
albedo, particle amount, hematite fraction where the preset has one) and compares the
prediction for the re-bake, with the stages the cache holds at 0 s, with its time.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mie_core.atmosphere import cost  # noqa: E402
from mie_core.atmosphere.bake import bake, cached_stages  # noqa: E402
from mie_core.atmosphere.settings import resolve_settings  # noqa: E402
from mie_core.atmosphere.spec import apply_overrides, load_preset  # noqa: E402
from mie_core.lut.bundle import load_bundle  # noqa: E402

KNOBS = ({"ground_albedo": 0.35}, {"particle_amount": 2.0}, {"inclusion_fraction": 0.08})


def run(spec, settings, out, stages):
    cached, optics_cached = cached_stages(spec, settings, stages)
    predicted = cost.predict(spec, settings, cached, optics_cached)
    t0 = time.perf_counter()
    meta = load_bundle(bake(spec, settings, out, cache_dir=stages)).metadata
    return predicted, meta, time.perf_counter() - t0


def report(label, predicted, meta, wall):
    units = meta["work_units"]
    print(f"{label}: predicted {predicted['total']:.1f} s, measured {wall:.1f} s "
          f"(ratio {predicted['total'] / wall:.2f})")
    for stage in cost.COST_STAGES:
        u = units[stage]
        u = sum(u) if isinstance(u, list) else u
        t = meta["timings_s"].get(stage, 0.0)
        rate = f"{t / u:.3g} s/unit" if u else "cached"
        print(f"  {stage:26s} units {u:10.3g}  measured {t:7.2f} s  predicted "
              f"{predicted[stage]:7.2f} s  ({rate})")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cases", default="mars-dust:preview,earth-clear:preview")
    ap.add_argument("--rebake", action="store_true")
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.processor() or platform.machine()}, "
          f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; Python "
          f"{platform.python_version()}")
    with tempfile.TemporaryDirectory() as tmp:
        for i, case in enumerate(args.cases.split(",")):
            preset, tier = case.split(":")
            spec, settings = load_preset(preset), resolve_settings(tier)
            stages = Path(tmp) / f"stages-{i}"
            report(f"{preset} {tier} (empty cache)",
                   *run(spec, settings, Path(tmp) / f"b{i}", stages))
            if not args.rebake:
                continue
            for j, knob in enumerate(KNOBS):
                if "inclusion_fraction" in knob and not any(
                        isinstance(c.params.get("inclusion"), dict) for c in spec.constituents):
                    continue
                report(f"{preset} {tier} re-bake {knob}",
                       *run(apply_overrides(spec, knob), settings,
                            Path(tmp) / f"b{i}-{j}", stages))


if __name__ == "__main__":
    main()
