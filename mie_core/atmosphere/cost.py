"""How long a bake will take: a cost model from measured stage timings.

Each stage's time is modelled as a fixed time (:data:`FIXED_S`) plus its *work units* (what
its loops run over: texels × integration steps × wavelengths …, :func:`work_units`) times a
rate in seconds per unit. The rates start from :data:`DEFAULT_RATES`, measured on the development machine, and are
refined by the bakes this machine has already done: every bundle's ``metadata.json`` holds
its stages' ``timings_s`` and the ``work_units`` each stage ran (0 where it was loaded from
the stage cache), so :func:`measured_rates` gives this machine's own seconds per unit — from
earlier bakes of the same preset where there are some (a preset's Mie optics cost what its
particle sizes make them cost), else from all of them. A stage loaded from the cache costs
nothing (the caller says which are, e.g. :func:`mie_core.atmosphere.bake.cached_stages`).

Units, per stage (C constituents, L wavelengths, G scattering groups = the molecules plus
each scattering particle constituent):

=========================  =================================================================
optics                     L × θ samples per Mie constituent computed (the other models are
                           closed forms or tables: 0)
transmittance              texels × (steps + 1) × C
single_scattering          4D texels × (steps + 1) × (G·L + C)
coarse_single_scattering   the same on the grid of orders ≥ 2
multiple_scattering        L × (coarse texels × (orders − 1) × directions + steps ×
                           (coarse texels × max(orders − 2, 1) + result grid texels))
assemble                   4D texels × G × L (colour weighting, packing, writing)
=========================  =================================================================

Why this form: within a stage the loops are vectorised over exactly these axes, so the
time is close to proportional to their product at a given machine; the rates differ by
stage (and the multiple-scattering rate by method). Accuracy, measured: see
``benchmarks/bench_cost_model.py``.
"""
from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np

from mie_core.atmosphere import multiple_scattering as ms
from mie_core.atmosphere import precompute
from mie_core.atmosphere.settings import BakeSettings
from mie_core.atmosphere.spec import AtmosphereSpec
from mie_core.optics.registry import MODELS

__all__ = ["COST_STAGES", "DEFAULT_RATES", "FIXED_S", "work_units", "predict", "measured_rates"]

#: The stages the model prices, in the bake's order (the bake's stages plus writing).
COST_STAGES = ("optics", "transmittance", "single_scattering", "coarse_single_scattering",
               "multiple_scattering", "assemble")

#: Seconds per work unit and fixed seconds per stage run (set-up, per-call overheads: they
#: dominate the preview tier), fitted through production bakes of earth-bruneton,
#: earth-haze and mars-dust and a preview bake of earth-clear with an empty stage cache on
#: the development machine (2 cores, load about 1.7, Python 3.11.7, numpy 1.26; the bakes'
#: own ``timings_s`` and ``work_units``; refitted 2026-12-22 after the single scattering's
#: wavelength-major sun transmittance and the bake's heap settings):
#: ``benchmarks/bench_cost_model.py`` prints the figures. Hillaire's approximation was not
#: measured: priced as Bruneton's iteration until this machine's own Hillaire bakes refine
#: it (:func:`measured_rates` keeps them apart).
DEFAULT_RATES = {
    "optics": 6.5e-5,
    "transmittance": 2.0e-8,
    "single_scattering": 1.85e-9,
    "coarse_single_scattering": 1.7e-9,
    "multiple_scattering": 5.9e-10,
    "multiple_scattering:hillaire": 5.9e-10,
    "assemble": 3.0e-8,
}
FIXED_S = {
    "optics": 0.35,
    "transmittance": 0.01,
    "single_scattering": 0.35,
    "coarse_single_scattering": 0.05,
    "multiple_scattering": 0.2,
    "assemble": 0.08,
}


def _texels(shape) -> int:
    return int(np.prod(shape))


def work_units(spec: AtmosphereSpec, settings: BakeSettings) -> dict:
    """The work units of each stage of a bake of ``spec`` with ``settings``, all run.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.

    Returns
    -------
    dict
        Stage (:data:`COST_STAGES`) → units; ``optics`` is a list, one entry per
        constituent of ``spec``.
    """
    n_lam, n_c = len(settings.wavelengths_nm), len(spec.constituents)
    base = precompute.build_optics(spec, settings, optics=())
    # A particle constituent keeps its own single-scattering table unless its amount is 0 or
    # it is a pure absorber (the bake's ``particles``); its optics are computed either way.
    groups = 1 + sum(1 for c in spec.constituents
                     if not MODELS[c.model].molecular and c.amount > 0
                     and c.model != "gas_absorption")
    fine = _texels(base.shape.scattering)
    units = {
        "optics": [float(n_lam * settings.theta_samples) if c.model == "mie" else 0.0
                   for c in spec.constituents],
        "transmittance": float(_texels(settings.transmittance_size)
                               * (settings.transmittance_steps + 1) * n_c),
        "single_scattering": float(fine * (settings.single_scattering_steps + 1)
                                   * (groups * n_lam + n_c)),
        "coarse_single_scattering": 0.0,
        "multiple_scattering": 0.0,
        "assemble": float(fine * groups * n_lam),
    }
    if settings.orders >= 2:
        # ``base`` has no optics, so an optically thick atmosphere's extra work
        # (multiple_scattering.optically_thick: its thick lowest r intervals split, twice
        # the view-ray steps) is not counted here: the dust storm's first production bake
        # runs ~65 % above this estimate (53 s against the 32 s it took before that work);
        # once it has baked, measured_rates prefers the preset's own rates, which hold it.
        coarse_atm = ms.coarse_optics(base, settings)
        coarse_shape = coarse_atm.shape
        coarse = _texels(coarse_shape.scattering)
        units["coarse_single_scattering"] = float(
            coarse * (settings.single_scattering_steps + 1) * (groups * n_lam + n_c))
        # The orders themselves only at their r rows (ms.density_rows: fewer on a grid
        # doubled for a split lowest interval).
        n_r = coarse_shape.scattering[0]
        coarse *= ms.density_rows(coarse_atm, settings).size / n_r
        # J of each order over the directions; view-ray integrals of J: each order's own
        # radiance but the last's (order 2's where it is the last) and the sum's, once, on
        # the result grid.
        result = _texels(ms.result_shape(ms.coarse_optics(base, settings).shape,
                                         settings).scattering)
        n_delta = max(settings.orders - 2, 1)
        units["multiple_scattering"] = float(n_lam * (
            coarse * (settings.orders - 1) * int(np.prod(settings.directions))
            + settings.multiple_scattering_steps * (coarse * n_delta + result)))
    return units


def _rate_key(stage: str, settings: BakeSettings) -> str:
    if stage == "multiple_scattering" and settings.multiple_scattering == "hillaire":
        return "multiple_scattering:hillaire"
    return stage


def predict(spec: AtmosphereSpec, settings: BakeSettings, cached: dict | None = None,
            optics_cached: list | None = None, rates: dict | None = None) -> dict:
    """Predicted seconds of each stage of a bake; 0 for the stages loaded from the cache.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.
    cached : dict, optional
        Stage → whether it would be loaded from the stage cache (default: none is).
    optics_cached : list of bool, optional
        Per constituent, whether its optics would be loaded (default: ``cached["optics"]``).
    rates : dict, optional
        Seconds per unit by stage (:func:`measured_rates`); missing ones from
        :data:`DEFAULT_RATES`.

    Returns
    -------
    dict
        Stage (:data:`COST_STAGES`) → seconds [s], and ``total``.
    """
    cached = dict(cached or {})
    units = work_units(spec, settings)
    rate = {**DEFAULT_RATES, **(rates or {})}
    if optics_cached is None:
        optics_cached = [bool(cached.get("optics"))] * len(units["optics"])
    out = {}
    for stage in COST_STAGES:
        if stage == "optics":
            u = sum(x for x, hit in zip(units["optics"], optics_cached, strict=True) if not hit)
        else:
            u = 0.0 if cached.get(stage) else units[stage]
        out[stage] = FIXED_S[stage] + u * rate[_rate_key(stage, settings)] if u else 0.0
    out["total"] = sum(out[s] for s in COST_STAGES)
    return out


def measured_rates(bundles, preset: str | None = None, recent: int = 8) -> dict:
    """This machine's seconds per unit, from the timings of bundles it baked.

    Parameters
    ----------
    bundles : iterable of Path
        Bundle folders (each with a ``metadata.json``); unreadable ones and bundles
        written before the metadata held ``work_units`` are skipped.
    preset : str, optional
        Prefer bakes of this preset: where it has a measurement of a stage, only those count.
    recent : int
        The median of at most this many most recent measurements per stage.

    Returns
    -------
    dict
        Rate key (as :data:`DEFAULT_RATES`) → seconds per unit; stages without a
        measurement are left out.
    """
    samples: dict[str, list] = {}
    for folder in bundles:
        path = Path(folder) / "metadata.json"
        try:
            meta = json.loads(path.read_text())
            mtime = path.stat().st_mtime
            units, timings = meta["work_units"], meta["timings_s"]
            method = meta["settings"]["multiple_scattering"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        for stage in COST_STAGES:
            u = units.get(stage)
            u = sum(u) if isinstance(u, list) else u
            t = timings.get(stage)
            if not u or t is None or not np.isfinite(t) or t < 0:
                continue  # loaded from the cache, or not run: says nothing about the rate
            key = ("multiple_scattering:hillaire"
                   if stage == "multiple_scattering" and method == "hillaire" else stage)
            # Less the fixed time, but never below a quarter of the measured one (noise).
            rate = max(t - FIXED_S[stage], 0.25 * t) / u
            samples.setdefault(key, []).append((meta.get("preset") == preset, mtime, rate))
    rates = {}
    for key, rows in samples.items():
        same = [r for r in rows if r[0]]
        rows = sorted(same or rows, key=lambda r: r[1])[-recent:]
        rates[key] = statistics.median(r[2] for r in rows)
    return rates
