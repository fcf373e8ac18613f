"""Benchmark: a year of hourly sun positions (8760 values), vectorised, Earth and Mars.

Run:  python benchmarks/bench_sun.py [--repeat N]

Prints the best wall time of N runs for NREL SPA (mie_core.ephemeris.sun_earth.spa) and Mars24
(mie_core.ephemeris.sun_mars.mars_sun_position), with the machine noted (CPU count, numpy, Python).
With pvlib installed it also times pvlib's SPA (method 'nrel_numpy') on the same input and
prints the largest deviation from it.
"""
from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from mie_core.ephemeris import sun_earth, sun_mars, time_scales  # noqa: E402


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args(argv)

    times = np.datetime64("2023-01-01T00:00") + np.arange(8760) * np.timedelta64(1, "h")
    unix = time_scales.parse_utc(times)
    lat, lon, elev = 39.742476, -105.1786, 1830.14

    print(f"machine: {platform.machine()} {platform.processor() or ''}, "
          f"{os.cpu_count()} cores; Python {platform.python_version()}, numpy {np.__version__}")
    t_e = _best(lambda: sun_earth.spa(unix, lat, lon, elev, 82000.0, 284.15, 69.2), args.repeat)
    print(f"earth (NREL SPA): 8760 hourly positions in {t_e * 1e3:.1f} ms "
          f"({t_e / 8760 * 1e6:.2f} µs each)")
    t_m = _best(lambda: sun_mars.mars_sun_position(unix, -4.5895, 137.4417), args.repeat)
    print(f"mars (Mars24):    8760 hourly positions in {t_m * 1e3:.1f} ms "
          f"({t_m / 8760 * 1e6:.2f} µs each)")
    try:
        import pandas as pd
        from pvlib import solarposition
    except ImportError:
        return 0
    idx = pd.DatetimeIndex(times.astype("datetime64[ns]"), tz="UTC")
    ref = None

    def _pv():
        nonlocal ref
        ref = solarposition.get_solarposition(idx, lat, lon, altitude=elev, pressure=82000.0,
                                              method="nrel_numpy", temperature=11.0,
                                              delta_t=69.2)

    t_p = _best(_pv, args.repeat)
    ours = sun_earth.spa(unix, lat, lon, elev, 82000.0, 284.15, 69.2)
    dz = np.max(np.abs(ours.zenith_deg - ref["apparent_zenith"].values))
    da = np.max(np.abs((ours.azimuth_deg - ref["azimuth"].values + 180) % 360 - 180))
    print(f"pvlib nrel_numpy: 8760 hourly positions in {t_p * 1e3:.1f} ms; "
          f"max |Δzenith| {dz:.2e}°, max |Δazimuth| {da:.2e}°")
    return 0


if __name__ == "__main__":
    sys.exit(main())
