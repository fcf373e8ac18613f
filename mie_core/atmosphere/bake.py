"""The bake: preset → constituent optics → tables → LUT bundle, as a graph of cached stages.

Stages and what each depends on (its content hash covers exactly these, plus the hashes
of the stages it reads):

=====================  ==========================================================
optics                 per constituent: its model and parameters, wavelengths, θ grid
                       (per unit amount: the amount scales β after loading)
transmittance          planet radii, density profiles, table size, steps (optical
                       lengths ∫ρ ds: no optics, no amounts)
single_scattering      optics, amounts, transmittance, sun (size, spectrum, distance),
                       sizes
coarse_single_...      single_scattering's inputs, the coarse grid's size: order 1 on the
                       grid of orders ≥ 2 (only with orders ≥ 2)
multiple_scattering    coarse single scattering, ground albedo, orders, quadrature
=====================  ==========================================================

So, per knob of :func:`mie_core.atmosphere.spec.apply_overrides`:

- ground albedo: only multiple scattering re-runs (order 1 on its grid is loaded: it does
  not see the ground);
- particle amount (and the optical depth, which sets the amounts): optics and
  transmittance are loaded, the scattering stages re-run (the sun's and the view's
  transmittance depend on the amounts, non-linearly);
- hematite (inclusion) fraction: the optics of the constituents with an inclusion re-run
  (the others', the gas's, are loaded), the transmittance is loaded, the scattering stages
  re-run;
- a new date or sun re-runs nothing (the tables do not depend on where the sun is).

Stage results are cached as ``.npz`` files named by their hash in ``cache_dir``: one
``optics-HASH.npz`` per constituent, one file per other stage (written atomically; a
damaged file fails zip's CRC check on load and is recomputed). The bundle is then assembled
from the stages. :mod:`mie_core.atmosphere.cost` predicts a bake's time from the same hashes.

Progress is reported through ``progress(stage, fraction)``; a callback may raise
:class:`BakeCancelled`, which leaves any existing bundle untouched (the bundle is only
written, atomically, at the end).
"""
from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import shutil
import sys
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from mie_core import __version__
from mie_core.atmosphere import cost
from mie_core.atmosphere import multiple_scattering as ms
from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere import precompute
from mie_core.atmosphere.settings import BakeSettings
from mie_core.atmosphere.spec import AtmosphereSpec
from mie_core.atmosphere.workers import bake_heap, run_chunks, thread_count
from mie_core.color.spectrum import spectral_to_rgb_weights, spectral_to_xyz_weights
from mie_core.errors import MieSkyError
from mie_core.lut.bundle import (bundle_lock, check_bundle_target, is_stale_temp,
                                 recover_bundle, verify_bundle, write_bundle)
from mie_core.lut.texture import pack_4d, sample_4d, sample_4d_log_mu_s
from mie_core.optics.base import ConstituentOptics, theta_grid
from mie_core.optics.registry import MODELS, compute_optics

ProgressFn = Callable[[str, float], None]

STAGES = ("optics", "transmittance", "single_scattering", "coarse_single_scattering",
          "multiple_scattering")


class BakeCancelled(Exception):
    """Raised by a progress callback to stop a bake."""


def _hash(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(json.dumps(p, sort_keys=True, default=list).encode())
    return h.hexdigest()[:16]


@functools.lru_cache(maxsize=1)
def code_hash() -> str:
    """Hash of the source of :mod:`mie_core`: a new version of the code never reuses tables
    cached by an older one."""
    h = hashlib.sha256()
    for path in sorted(Path(__file__).resolve().parent.parent.rglob("*.py")):
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def stage_hashes(spec: AtmosphereSpec, settings: BakeSettings) -> dict[str, str]:
    """Content hash of the inputs of each stage.

    A stage's hash includes its upstream ones, and all include :func:`code_hash`.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.

    Returns
    -------
    dict of str to str
        Stage name (:data:`STAGES`) → hash.
    """
    return _stage_keys(spec, settings)["stages"]


def optics_hashes(spec: AtmosphereSpec, settings: BakeSettings) -> list[str]:
    """Content hash of each constituent's optics per unit amount (its ``optics-HASH.npz``).

    The model and its parameters, the wavelengths and the θ grid: not the constituent's
    name (it only labels the result) nor its amount (it scales β after loading), so a new
    amount reuses the file.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.

    Returns
    -------
    list of str
        One hash per constituent of ``spec``.
    """
    return _stage_keys(spec, settings)["optics"]


def _stage_keys(spec: AtmosphereSpec, settings: BakeSettings) -> dict:
    s = settings.to_dict()
    spec_d = spec.to_dict()
    planet = dict(spec_d["planet"])
    per_constituent = [_hash("optics", code_hash(), {k: c[k] for k in ("model", "params")},
                             s["wavelengths_nm"], s["theta_samples"])
                       for c in spec_d["constituents"]]
    optics = _hash("optics", per_constituent)
    amounts = [c["amount"] for c in spec_d["constituents"]]
    geometry = {k: planet[k] for k in ("bottom_radius", "top_radius", "max_sun_zenith")}
    densities = [c["density"] for c in spec_d["constituents"]]
    transmittance = _hash("transmittance", code_hash(), geometry, densities,
                          s["transmittance_size"], s["transmittance_steps"])
    sun = {k: planet[k] for k in ("sun_angular_radius", "solar_irradiance", "sun_distance_au")}
    single = _hash("single", optics, amounts, transmittance, sun, s["scattering_size"],
                   s["mu_s_horizon_weight"],
                   s["single_scattering_steps"], s["observer_altitude_range"],
                   s["min_sun_elevation"])
    coarse = _hash("coarse_single", single, s["multiple_scattering_size"],
                   s["split_ground_interval"])
    multiple = _hash("multiple", coarse, planet["ground_albedo"], s["orders"],
                     s["geometric_tail"], s["multiple_scattering_steps"],
                     s["directions"], s["order_threshold"], s["irradiance_size"],
                     s["multiple_scattering"])
    return {"optics": per_constituent,
            "stages": {"optics": optics, "transmittance": transmittance,
                       "single_scattering": single, "coarse_single_scattering": coarse,
                       "multiple_scattering": multiple}}


def cached_stages(spec: AtmosphereSpec, settings: BakeSettings,
                  cache_dir: Path | None) -> tuple[dict[str, bool], list[bool]]:
    """Which stages a bake would load from the stage cache in ``cache_dir`` (their files
    are there; one that then fails to load is recomputed, so this is the likely case).

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.
    cache_dir : Path or None
        The stage cache folder (None: nothing is cached).

    Returns
    -------
    cached : dict of str to bool
        Stage (:data:`STAGES`) → whether its file is there (optics: every constituent's).
    optics_cached : list of bool
        Per constituent, whether its optics file is there.
    """
    keys = _stage_keys(spec, settings)

    def there(stage, key):
        return cache_dir is not None and (Path(cache_dir) / f"{stage}-{key}.npz").is_file()

    optics_cached = [there("optics", k) for k in keys["optics"]]
    cached = {stage: there(stage, key) for stage, key in keys["stages"].items()}
    cached["optics"] = all(optics_cached)
    return cached, optics_cached


class StageCache:
    """Stage results as ``STAGE-HASH.npz`` files in a folder (or nowhere, if ``None``).

    A file that fails to load for any reason (missing, truncated, not a zip, wrong keys,
    shapes or types: see ``check`` of :meth:`load`) is deleted with a one-line note on
    stderr and recomputed. ``written`` lists the files this cache wrote (a failed bake
    removes them again, see :func:`bake`). Temporary files are named
    ``.STAGE-HASH.tmp-PID-HEX.npz``; :meth:`sweep` removes those a dead process left. A bake
    saves on a background thread (:meth:`save_later`, :meth:`finish`).

    Parameters
    ----------
    folder : Path or None
        The cache folder; ``None`` caches nothing.

    Attributes
    ----------
    folder : Path or None
        The cache folder.
    written : list of Path
        The files this cache wrote.
    """

    def __init__(self, folder: Path | None):
        self.folder = Path(folder) if folder is not None else None
        self.written: list[Path] = []
        self._writer: ThreadPoolExecutor | None = None
        self._pending: list = []

    def load(self, stage: str, key: str, check: Callable[[dict], None] | None = None) -> dict | None:
        """The arrays of a cached stage result, or None.

        A file that fails to load or to pass ``check`` is deleted with a one-line note on
        stderr.

        Parameters
        ----------
        stage : str
            The stage's name.
        key : str
            The stage's content hash.
        check : callable(dict), optional
            Raises for arrays that are not what the stage gives (wrong keys, shapes or types).

        Returns
        -------
        dict or None
            Name → array, or None if there is no folder, no file, or the file was discarded.
        """
        if self.folder is None:
            return None
        path = self.folder / f"{stage}-{key}.npz"
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
            if check is not None:
                check(arrays)
            return arrays
        except Exception as exc:  # corrupt, truncated, wrong content: discard, recompute
            why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            print(f"note: discarding the cached {stage} stage {path.name} ({why[:120]}); "
                  "recomputing it", file=sys.stderr, flush=True)
            with contextlib.suppress(OSError):
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                else:
                    path.unlink()
            return None

    def save(self, stage: str, key: str, arrays: dict) -> None:
        """Write a stage result atomically as ``STAGE-HASH.npz`` (nothing without a folder).

        Parameters
        ----------
        stage : str
            The stage's name.
        key : str
            The stage's content hash.
        arrays : dict
            Name → array.

        Raises
        ------
        MieSkyError
            The folder cannot be created or the file cannot be written.
        """
        if self.folder is None:
            return
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MieSkyError(f"cannot create the stage cache {str(self.folder)!r}: "
                              f"{exc.strerror or exc}") from None
        tmp = self.folder / f".{stage}-{key}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}.npz"
        final = self.folder / f"{stage}-{key}.npz"
        try:
            np.savez(tmp, **arrays)
            os.replace(tmp, final)
            self.written.append(final)
        except OSError as exc:
            raise MieSkyError(f"cannot write the stage cache file {str(final)!r}: "
                              f"{exc.strerror or exc}") from None
        finally:
            with contextlib.suppress(OSError):
                tmp.unlink()

    def save_later(self, stage: str, key: str, arrays: dict) -> None:
        """:meth:`save` on a background thread, while the bake goes on with the next stage
        (the files are hundreds of MB at the production tier: writing them took 0.9 s of a
        bake in the calling thread). The arrays must not change until :meth:`finish`,
        which waits for every save and raises the first one's error; no stage changes its
        results in place."""
        if self.folder is None:
            return
        if self._writer is None:
            self._writer = ThreadPoolExecutor(1, thread_name_prefix="mie-sky-stage-save")
        self._pending.append(self._writer.submit(self.save, stage, key, arrays))

    def finish(self, raise_errors: bool = True) -> None:
        """Wait for the saves of :meth:`save_later`; raise the first one's error
        (:class:`MieSkyError`) unless ``raise_errors`` is False (a bake that fails anyway)."""
        pending, self._pending = self._pending, []
        errors = []
        for future in pending:
            try:
                future.result()
            except BaseException as exc:  # noqa: BLE001 - reported below, after every wait
                errors.append(exc)
        if self._writer is not None:
            self._writer.shutdown()
            self._writer = None
        if errors and raise_errors:
            raise errors[0]

    @contextlib.contextmanager
    def saves_waited(self, on_success: bool = True):
        """Within: a failure waits for the background saves (:meth:`finish`, their errors
        not masking it: no stage file left half-written behind it); success waits for them
        and raises their error, unless ``on_success`` is False (the caller waits later)."""
        try:
            yield
        except BaseException:
            self.finish(raise_errors=False)
            raise
        if on_success:
            self.finish()

    def sweep(self) -> None:
        """Remove temporary files that an interrupted (killed) bake left."""
        if self.folder is None or not self.folder.is_dir():
            return
        with contextlib.suppress(OSError):
            for tmp in self.folder.glob(".*.npz"):
                if is_stale_temp(tmp):
                    with contextlib.suppress(OSError):
                        tmp.unlink()

    def forget_written(self) -> None:
        """Delete the files this cache wrote (after a failed bake)."""
        for path in self.written:
            with contextlib.suppress(OSError):
                path.unlink()
        self.written.clear()


def _expect(arrays: dict, shapes: dict) -> None:
    """Raise ValueError unless ``arrays`` has exactly the keys of ``shapes`` with those
    shapes (None: any), as finite floating-point arrays."""
    if set(arrays) != set(shapes):
        raise ValueError(f"keys {sorted(arrays)}, expected {sorted(shapes)}")
    for k, shape in shapes.items():
        a = arrays[k]
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{k} has dtype {a.dtype}")
        if shape is not None and tuple(a.shape) != tuple(shape):
            raise ValueError(f"{k} has shape {a.shape}, expected {tuple(shape)}")
        if a.dtype.kind == "f" and not np.all(np.isfinite(a)):
            raise ValueError(f"{k} is not finite")


def _unit_optics(c, settings: BakeSettings) -> dict:
    """One constituent's optics per unit amount, as the stage's arrays."""
    o = compute_optics(c.name, c.model, c.params, np.asarray(settings.wavelengths_nm, float) * 1e-9,
                       theta_grid(settings.theta_samples))
    return {"beta_sca": o.beta_sca, "beta_abs": o.beta_abs, "phase": o.phase}


def _scaled_optics(c, settings: BakeSettings, arrays: dict) -> ConstituentOptics:
    """The constituent's optics with its amount: the same product as
    :func:`mie_core.atmosphere.precompute.build_optics` makes, so a loaded stage gives the
    very numbers a fresh one does."""
    return ConstituentOptics(c.name, np.asarray(settings.wavelengths_nm, float) * 1e-9,
                             arrays["beta_sca"] * c.amount, arrays["beta_abs"] * c.amount,
                             theta_grid(settings.theta_samples), arrays["phase"],
                             MODELS[c.model].molecular)


@bake_heap()   # the chunks' temporaries reuse their pages (workers.bake_heap: 2× faster)
def compute_stages(spec: AtmosphereSpec, settings: BakeSettings, cache_dir: Path | None = None,
                   progress: ProgressFn | None = None, _cache: StageCache | None = None,
                   _finish: bool = True) -> dict:
    """Run (or load from the cache) every stage; returns the arrays and per-stage facts.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.
    cache_dir : Path, optional
        The stage cache folder; None caches nothing.
    progress : callable(stage, fraction), optional
        Progress callback (may raise :class:`BakeCancelled`).
    _cache : StageCache, optional
        Internal: a cache to use instead of one on ``cache_dir``.
    _finish : bool, optional
        Internal: False leaves the wait for the stage files' background saves
        (:meth:`StageCache.finish`) to the caller (:func:`bake`, after the assembly).

    Returns
    -------
    dict
        Keys: ``atm`` (AtmosphereOptics), ``optical_length``, ``single_molecular``,
        ``single_particles`` (list), ``multiple`` (coarse 4D or None), ``irradiance``
        (indirect, irradiance grid), ``timings_s``, ``cached`` (stage → bool; optics: all
        constituents loaded), ``optics_cached`` (per constituent), ``hashes``,
        ``order_energy``, ``orders_run``, ``xyz_weights``.
    """
    cache = _cache if _cache is not None else StageCache(cache_dir)
    with cache.saves_waited(on_success=_finish):
        return _run_stages(spec, settings, cache, progress or (lambda stage, fraction: None))


def _run_stages(spec: AtmosphereSpec, settings: BakeSettings, cache: StageCache, report) -> dict:
    """The body of :func:`compute_stages`; the stage files are saved on ``cache``'s
    background thread (:meth:`StageCache.save_later`)."""
    cache.sweep()
    hashes = stage_hashes(spec, settings)
    timings, cached = {}, {}
    n_lam, n_c = len(settings.wavelengths_nm), len(spec.constituents)
    base = precompute.build_optics(spec, settings, optics=())
    shape = base.shape
    # The coarse grid from the atmosphere with its optics (``atm``, below): an optically
    # thick one splits its lowest r intervals (multiple_scattering.split_intervals). Once,
    # when a stage check first needs it.

    @functools.cache
    def coarse_shape():
        return ms.coarse_optics(atm, settings).shape

    expected = {
        "transmittance": lambda: {"optical_length": tuple(shape.transmittance[::-1]) + (n_c,)},
        "single_scattering": lambda: {
            "molecular": tuple(shape.scattering) + (n_lam,),
            **{f"particle_{i}": tuple(shape.scattering) + (n_lam,)
               for i in range(len(atm.particles))}},
        "coarse_single_scattering": lambda: {
            "molecular": tuple(coarse_shape().scattering) + (n_lam,),
            **{f"particle_{i}": tuple(coarse_shape().scattering) + (n_lam,)
               for i in range(len(atm.particles))}},
        "multiple_scattering": lambda: {
            "scattering": (tuple(ms.result_shape(coarse_shape(), settings).scattering) + (n_lam,))
            if settings.orders >= 2
            else (0,),
            "irradiance": tuple(settings.irradiance_size[::-1]) + (n_lam,),
            "order_energy": None, "orders_run": ()},
    }

    def load_or_compute(name, key, check, compute):
        arrays = cache.load(name, key, check)
        if arrays is not None:
            return arrays, True
        arrays = compute()
        cache.save_later(name, key, arrays)
        return arrays, False

    def stage(name, compute):
        t0 = time.perf_counter()
        report(name, 0.0)
        arrays, cached[name] = load_or_compute(name, hashes[name],
                                               lambda a: _expect(a, expected[name]()), compute)
        timings[name] = time.perf_counter() - t0
        report(name, 1.0)
        return arrays

    # Optics: one file per constituent, per unit amount (see the module's docstring).
    t0 = time.perf_counter()
    report("optics", 0.0)
    unit_shapes = {"beta_sca": (n_lam,), "beta_abs": (n_lam,),
                   "phase": (n_lam, settings.theta_samples)}
    optics, optics_cached = [], []
    for i, (c, key) in enumerate(zip(spec.constituents, optics_hashes(spec, settings))):
        arrays, hit = load_or_compute("optics", key, lambda a: _expect(a, unit_shapes),
                                      functools.partial(_unit_optics, c, settings))
        optics.append(_scaled_optics(c, settings, arrays))
        optics_cached.append(hit)
        report("optics", (i + 1) / n_c)
    cached["optics"] = all(optics_cached)
    timings["optics"] = time.perf_counter() - t0
    atm = precompute.AtmosphereOptics(spec, base.shape, base.wavelengths_nm, base.solar,
                                      tuple(optics))
    ol = stage("transmittance", lambda: {"optical_length": precompute.compute_optical_length_table(
        atm, settings.transmittance_steps)})["optical_length"]

    def single():
        mol, parts = precompute.compute_single_scattering(
            atm, ol, settings.single_scattering_steps,
            progress=lambda f: report("single_scattering", f))
        return {"molecular": mol, **{f"particle_{i}": p for i, p in enumerate(parts)}}

    n_particles = len(atm.particles)
    xyz_w = spectral_to_xyz_weights(atm.wavelengths_nm, spec.planet.solar_irradiance,
                                    spec.planet.sun_distance_au)

    if settings.orders >= 2:
        coarse = ms.coarse_optics(atm, settings)

        def coarse_single():
            mol, parts = precompute.compute_single_scattering(
                coarse, ol, settings.single_scattering_steps,
                progress=lambda f: report("coarse_single_scattering", f))
            return {"molecular": mol, **{f"particle_{i}": p for i, p in enumerate(parts)}}

        c = stage("coarse_single_scattering", coarse_single)
        single_c = (c["molecular"], [c[f"particle_{i}"] for i in range(n_particles)])

    def multiple():
        if settings.orders < 2:
            n_irr = tuple(settings.irradiance_size[::-1]) + (atm.wavelengths_nm.size,)
            return {"scattering": np.zeros((0,)), "irradiance": np.zeros(n_irr),
                    "order_energy": np.zeros(0), "orders_run": np.array(1)}
        method = (ms.compute_hillaire if settings.multiple_scattering == "hillaire"
                  else lambda *a, progress: ms.compute_multiple_scattering(*a, xyz_w[1], progress))
        res = method(coarse, ol, single_c, settings,
                     progress=lambda f: report("multiple_scattering", f))
        return {"scattering": res.scattering, "irradiance": res.irradiance,
                "order_energy": np.array(res.order_energy), "orders_run": np.array(res.orders)}

    multi = stage("multiple_scattering", multiple)
    # The full grid's single scattering after the orders ≥ 2, which need only the coarse
    # grid's: its tables (283 MiB at production on Earth) are then not held through the
    # multiple scattering's peak: the bake's peak RSS 1047 → 856 MiB (earth-bruneton,
    # production, interleaved ×2; earth-haze 1156 → 895, mars-dust 917), the same time.
    single_arrays = stage("single_scattering", single)
    parts = [single_arrays[f"particle_{i}"] for i in range(n_particles)]
    return {"atm": atm, "optical_length": ol, "single_molecular": single_arrays["molecular"],
            "single_particles": parts,
            "multiple": multi["scattering"] if multi["scattering"].size else None,
            "irradiance": multi["irradiance"], "order_energy": multi["order_energy"].tolist(),
            "orders_run": int(multi["orders_run"]), "timings_s": timings, "cached": cached,
            "optics_cached": optics_cached, "hashes": hashes, "xyz_weights": xyz_w}


LOG_CUBIC_BELOW_MU_S = 0.1    # sun elevations below 5.7°: fine_multiple_scattering's twilight blend


def fine_multiple_scattering(stages: dict, settings: BakeSettings) -> np.ndarray | None:
    """Orders ≥ 2 interpolated from the coarse grid to every texel of the full 4D grid.

    Parameters
    ----------
    stages : dict
        The result of :func:`compute_stages`.
    settings : BakeSettings
        The bake's settings (the coarse grid's size).

    Returns
    -------
    ndarray or None
        Radiance [W·m⁻²·sr⁻¹·nm⁻¹], (n_r, n_μ, n_μs, n_ν, L);
        None without orders ≥ 2.
    """
    if stages["multiple"] is None:
        return None
    atm = stages["atm"]
    coarse_shape = ms.result_shape(ms.coarse_optics(atm, settings).shape, settings)
    # Near the sun each texel at its own coordinates, outside the valid (μ, ν) band too
    # (see :func:`~mie_core.atmosphere.multiple_scattering.resampling_coordinates`).
    coords = [a.reshape(-1) for a in ms.resampling_coordinates(atm.shape)]
    n_lambda = stages["multiple"].shape[-1]
    out = np.empty((coords[0].size, n_lambda), np.float32)   # as the images: float32
    coarse = stages["multiple"].astype(np.float32)

    def chunk(sl):
        r, mu, mu_s, nu, ground = (a[sl] for a in coords)
        # Geometric in μ_s, as the coarse grid's own integration of J: its twilight falls
        # exponentially between its texels (linear overestimated it, issue 13). Where the
        # sun is low, by the monotone cubic of the log over four coarse texels (as the run
        # time blends the full grid's): the twilight's log falls ever faster as the sun
        # sinks, and the geometric blend of two texels underestimated it — the Martian
        # dust's second order at twilight 3–5 % lower than with this blend.
        uvwz = [np.asarray(u) for u in
                geo.scattering_uvwz(coarse_shape, r, mu, mu_s, nu, ground.astype(float))]
        low = mu_s < LOG_CUBIC_BELOW_MU_S
        part = out[sl]
        if not low.all():
            part[~low] = sample_4d(coarse, [u[~low] for u in uvwz], geometric_mu_s=True)
        if low.any():
            part[low] = sample_4d_log_mu_s(coarse, [u[low] for u in uvwz])

    run_chunks(chunk, precompute.texel_chunks(coords[0].size, 16, n_lambda))
    return out.reshape(atm.shape.scattering + (n_lambda,))


def phase_rgb(optics: ConstituentOptics, rgb_w: np.ndarray, solar: np.ndarray) -> np.ndarray:
    """The phase function of a particle constituent as three RGB curves.

    Each channel averages P(θ, λ) over wavelength with the weight that channel gives to
    light scattered by the constituent in sunlight (RGB weight × solar irradiance × β_sca).

    Parameters
    ----------
    optics : ConstituentOptics
        The constituent's optics.
    rgb_w : ndarray
        RGB weights per wavelength, (3, L).
    solar : ndarray
        Solar spectral irradiance [W·m⁻²·nm⁻¹], (L,).

    Returns
    -------
    ndarray
        Phase functions [1/sr], (T, 3).
    """
    w = rgb_w * (solar * optics.beta_sca)[None, :]                          # (3, L)
    norm = w.sum(axis=1, keepdims=True)
    w = np.where(norm > 0, w / np.where(norm > 0, norm, 1.0), 1.0 / w.shape[1])
    return (w @ optics.phase).T


def bake(spec: AtmosphereSpec, settings: BakeSettings, out_dir: Path,
         progress: ProgressFn | None = None, cache_dir: Path | None = None) -> Path:
    """Bake ``spec`` with ``settings`` into a LUT bundle folder ``out_dir``.

    ``out_dir`` must be new, an empty folder or a bundle of ours
    (:func:`mie_core.lut.bundle.check_bundle_target`): checked before any work. The bake
    holds the bundle's lock (:func:`mie_core.lut.bundle.bundle_lock`, the add-on's too;
    re-entrant, so a progress callback may ask for the same bundle), first recovers a
    bundle a kill left aside and sweeps stale temporary files. A bake that fails (not one
    that is cancelled) removes the stage files it wrote.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.
    out_dir : Path
        The bundle folder.
    progress : callable(stage, fraction), optional
        Progress callback; it may raise :class:`BakeCancelled`.
    cache_dir : Path, optional
        Holds the stage cache (default: ``.stages`` beside ``out_dir``).

    Returns
    -------
    Path
        The bundle path.

    Raises
    ------
    mie_core.errors.MieSkyError
        Bad input.
    BakeCancelled
        The progress callback cancels.
    """
    out_dir = Path(out_dir)
    check_bundle_target(out_dir)
    if cache_dir is None:
        cache_dir = out_dir.parent / ".stages"
    cache = StageCache(cache_dir)
    with bundle_lock(out_dir):
        recover_bundle(out_dir)
        try:
            return _bake(spec, settings, out_dir, progress, cache)
        except (BakeCancelled, KeyboardInterrupt):
            raise  # the finished stages are good: the next bake resumes from them
        except BaseException:
            cache.forget_written()
            raise


def bake_locked(spec: AtmosphereSpec, settings: BakeSettings, path: Path,
                progress: ProgressFn | None = None, cache_dir: Path | None = None) -> bool:
    """Bake ``spec`` into ``path`` unless a valid bundle is there.

    Also after waiting for another process that bakes the same bundle, under the bundle's
    lock. Thread-safe.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    settings : BakeSettings
        The bake's settings.
    path : Path
        The bundle folder.
    progress : callable(stage, fraction), optional
        Progress callback, passed to :func:`bake`.
    cache_dir : Path, optional
        The stage cache, passed to :func:`bake`.

    Returns
    -------
    bool
        Whether this call baked.
    """
    path = Path(path)
    try:
        verify_bundle(path)
        return False
    except MieSkyError:
        pass
    with bundle_lock(path):
        recover_bundle(path)  # a kill between the two renames of a replacement
        try:
            verify_bundle(path)  # baked by someone else while we waited
            return False
        except MieSkyError:
            pass
        bake(spec, settings, path, progress, cache_dir)
    return True


def _bake(spec, settings, out_dir, progress, cache) -> Path:
    # The last stages' files are still being saved while the images are assembled.
    stages = compute_stages(spec, settings, progress=progress, _cache=cache, _finish=False)
    report = progress or (lambda stage, fraction: None)
    t0 = time.perf_counter()
    with cache.saves_waited():
        report("write", 0.0)  # may cancel: the saves are still waited for
        images, extra = assemble_images(stages, settings)
    atm = stages["atm"]
    shape = atm.shape
    planet = spec.planet
    timings = dict(stages["timings_s"])
    timings["assemble"] = time.perf_counter() - t0
    # The work each stage ran (0 where it was loaded): what the cost model's rates are
    # measured from (mie_core.atmosphere.cost.measured_rates).
    units = cost.work_units(spec, settings)
    units["optics"] = [0.0 if hit else u for u, hit in zip(units["optics"],
                                                           stages["optics_cached"])]
    for name, hit in stages["cached"].items():
        if hit and name != "optics":
            units[name] = 0.0
    metadata = {
        "code_version": __version__,
        "preset": spec.name,
        "body": spec.body,
        "spec": spec.to_dict(),
        "settings": settings.to_dict(),
        "wavelengths_nm": atm.wavelengths_nm.tolist(),
        "solar_irradiance": atm.solar.tolist(),
        "rgb_weights": extra["rgb_weights"].tolist(),
        "xyz_weights": stages["xyz_weights"].tolist(),
        "sun_rgb": extra["sun_rgb"].tolist(),
        "constituents": [{"name": o.name, "molecular": o.molecular,
                          "beta_sca": o.beta_sca.tolist(), "beta_abs": o.beta_abs.tolist()}
                         for o in atm.optics],
        "particles": extra["particles"],
        "shape": shape.to_dict(),
        "sun_angular_radius": planet.sun_angular_radius,
        "ground_albedo": planet.ground_albedo,
        "stage_hashes": stages["hashes"],
        "stages_cached": stages["cached"],
        "optics_cached": stages["optics_cached"],
        "orders_run": stages["orders_run"],
        "order_energy": stages["order_energy"],
        "timings_s": timings,
        "work_units": units,
    }
    path = write_bundle(out_dir, metadata, images, threads=thread_count())
    report("done", 1.0)
    return path


def assemble_images(stages: dict, settings: BakeSettings):
    """RGB images of the bundle from the spectral stage arrays (see :mod:`mie_core.lut.bundle`).

    Parameters
    ----------
    stages : dict
        The result of :func:`compute_stages`.
    settings : BakeSettings
        The bake's settings.

    Returns
    -------
    images : dict
        Image name → channel name → array.
    extra : dict
        ``rgb_weights``, ``sun_rgb`` and ``particles`` (name and image names of each
        particle constituent) for the bundle's metadata.
    """
    atm = stages["atm"]
    planet = atm.spec.planet
    lam = atm.wavelengths_nm
    rgb_w = spectral_to_rgb_weights(lam, planet.solar_irradiance, planet.sun_distance_au)
    transmittance = precompute.transmittance_from_optical_length(stages["optical_length"],
                                                                 atm.beta_ext)
    # RGB transmittance weighted by the solar spectrum, so that sunlight × T_rgb is the RGB
    # of the transmitted sunlight.
    sun_rgb_w = rgb_w * atm.solar
    sun_rgb = sun_rgb_w.sum(axis=1)
    transmittance_rgb = np.maximum((transmittance @ sun_rgb_w.T) / sun_rgb, 0.0)
    combined = stages["single_molecular"]
    multiple = fine_multiple_scattering(stages, settings)
    if multiple is not None:
        # Bruneton's combined texture: orders ≥ 2 divided by the Rayleigh phase function,
        # which the renderer multiplies back (so one table carries both).
        _, _, _, nu, _ = ms.resampling_coordinates(atm.shape)
        multiple /= geo.rayleigh_phase(nu)[..., None].astype(np.float32)   # in place: the
        multiple += combined                                                # largest array
        combined = multiple
    # The 4D tables are float32 (as the images): their RGB by a float32 product, since a
    # float64 weight would make numpy copy the whole table to float64 first (the bake's
    # peak memory, +280 MB at the production tier).
    rgb_w32 = rgb_w.T.astype(np.float32)
    # Very red (sunset) or very blue spectra can fall outside the Rec.709 gamut, which
    # shows as a negative channel; a renderer must never see negative light, so clip them.
    images = {
        "transmittance": {"RGB": transmittance_rgb},
        "optical_length": {o.name: stages["optical_length"][..., i] for i, o in enumerate(atm.optics)},
        "scattering": {"RGB": pack_4d(np.maximum(combined @ rgb_w32, 0.0))},
        "irradiance": {"RGB": np.maximum(stages["irradiance"] @ rgb_w.T, 0.0)},
    }
    particles = []
    for i, (o, table) in enumerate(zip(atm.particles, stages["single_particles"])):
        images[f"single_{i}"] = {"RGB": pack_4d(np.maximum(table @ rgb_w32, 0.0))}
        images[f"phase_{i}"] = {"RGB": phase_rgb(o, rgb_w, atm.solar)[None, :, :]}
        particles.append({"name": o.name, "single": f"single_{i}", "phase": f"phase_{i}"})
    return images, {"rgb_weights": rgb_w, "sun_rgb": sun_rgb, "particles": particles}
