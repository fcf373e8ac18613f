"""Bake settings: wavelengths, table resolutions, sample counts, scattering orders.

Every resolution is a setting, not a constant (the paper raised the transmittance table to
1024 × 512 and ν to 64 for Martian dust). Quality tiers bundle them; ``production`` is the
default. Any field can be overridden on top of a tier with :func:`resolve_settings`.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mie_core.errors import MieSkyError

MULTIPLE_SCATTERING_METHODS = ("bruneton", "hillaire")

#: The paper's default: 15 evenly spaced wavelengths from 360 to 830 nm (following [EK10]).
PAPER_WAVELENGTHS_NM = tuple(float(w) for w in np.linspace(360.0, 830.0, 15))


@dataclass(frozen=True)
class BakeSettings:
    """What a bake computes and at which resolution.

    Attributes
    ----------
    wavelengths_nm : tuple of float
        Wavelengths of the spectral precompute [nm].
    transmittance_size : (int, int)
        Transmittance table (μ, r) texels.
    scattering_size : (int, int, int, int)
        Scattering tables (r, μ, μ_s, ν) texels; μ even.
    mu_s_horizon_weight : float
        Weight (≥ 0) of the scattering tables' μ_s texels gathered at the horizon
        (:func:`~mie_core.atmosphere.parametrisation.mu_s_unit`); 0: none.
    irradiance_size : (int, int)
        Ground irradiance table (μ_s, r) texels.
    theta_samples : int
        Phase-function samples from 0 to π.
    orders : int
        Scattering orders computed one by one (1 = single scattering only).
    geometric_tail : bool
        Add the orders beyond ``orders`` as the geometric continuation of the last one
        (:func:`mie_core.atmosphere.multiple_scattering.compute_multiple_scattering`); needs
        ``orders`` >= 3, ignored below.
    transmittance_steps, single_scattering_steps : int
        Integration steps along a ray for optical length and single scattering.
    multiple_scattering_size : (int, int, int, int)
        (r, μ, μ_s, ν) texels of the coarser grid on which orders ≥ 2 are computed (they are
        smooth) before being interpolated to ``scattering_size``.
    multiple_scattering_steps : int
        Integration steps along a ray for orders ≥ 2.
    split_ground_interval : bool
        Where a constituent's density falls by more than e within the lowest r interval of
        that grid (Earth's haze), also compute the orders ≥ 2 at the midpoints of the lowest
        intervals that layer lives in, and of those more than half an optical depth thick
        (a dust storm) (:func:`mie_core.atmosphere.multiple_scattering.split_intervals`).
    directions : (int, int)
        Sphere quadrature for the scattering density: Gauss-Legendre nodes in μ and even
        steps in azimuth.
    order_threshold : float
        Stop iterating orders early when an order adds less than this fraction of the
        luminance accumulated so far (0 = always run ``orders``).
    observer_altitude_range : (float, float) or None
        Lowest and highest observer altitude [m] the scene needs: the 4D tables' r axis then
        covers just that band (the multiple-scattering grid still covers every altitude).
        None: the whole atmosphere (needed for aerial perspective to distant points).
    min_sun_elevation : float or None
        Lowest sun elevation the scene needs [rad]: the μ_s axis then starts 10° below it
        instead of at the planet's ``max_sun_zenith``. None: the whole range.
    multiple_scattering : str
        ``"bruneton"``: iterate the orders with the tabulated phase functions;
        ``"hillaire"``: Hillaire's (2020) approximation of all orders ≥ 2 by isotropic
        scattering of a 2D table of the second order times 1/(1 − f_ms), far cheaper.
    """

    wavelengths_nm: tuple[float, ...] = PAPER_WAVELENGTHS_NM
    transmittance_size: tuple[int, int] = (256, 64)
    # μ 96 × μ_s 64 rather than 128 × 48 (the same texels, the same cost): the sky near
    # sunset changes fastest with the sun, and against the direct single-scattering
    # integral (68 directions, 3 λ) the Martian twilight's mean error fell 2.33 → 0.93 %
    # (1° above the horizon away from a setting sun −35.8 → −8.0 %), Earth's 1.32 → 1.04 %,
    # the daytime sky unchanged (0.09 → 0.10 %, 0.18 → 0.20 %) (issue 13).
    # ν 24 rather than 16: orders ≥ 2 keep their phase in the table, and directions in the
    # sun's vertical plane lie on the (μ, ν) band's edge, between a texel inside and one
    # extrapolated outside — 24° apart towards the antisolar side with 16 texels
    # (:func:`~mie_core.atmosphere.parametrisation.nu_unit`). The Martian second order 1°
    # above the horizon away from a sun 15° high was −14.5 % (ν 64: −3.2 %) against the
    # Monte Carlo. All orders (bench_accuracy_time, 68 directions), daytime mean / max %:
    # earth-bruneton 0.34 / 1.59 → 0.26 / 0.98, earth-clear 0.42 / 2.33 → 0.31 / 1.44,
    # earth-haze 0.53 / 2.93 → 0.43 / 2.71, mars-dust 1.21 / 7.53 → 1.12 / 6.06, mars-costa
    # 0.40 / 2.26 → 0.24 / 1.35, mars-collienne 0.36 / 1.88 → 0.24 / 1.13; twilight means
    # 0.07–0.22 point lower. μ 64 × ν 24 (the same texels as 96 × 16) scored alike there
    # but doubled the single scattering's error on the horizon towards a setting sun (a
    # scan of suns −6° … +5°, Earth 0.66 → 1.07 %; μ 80: 2.1 %), so μ stays 96: the bake
    # +30–40 % (earth-bruneton 24.9 / 32.0 → 35.3 / 40.5 s interleaved; issue 13).
    # μ_s 68 with the axis's horizon term (``mu_s_horizon_weight`` 0.1,
    # :func:`~mie_core.atmosphere.parametrisation.mu_s_unit`) rather than 64 without: the
    # texels 0.2–0.26° apart within half a degree of the horizon instead of 0.55°, where a
    # setting sun's single scattering changes fastest (issue 13). All orders against the
    # Monte Carlo (bench_truth, 68 directions, 3 λ): the sun on the horizon, 1° above the
    # horizon towards it, earth-haze −2.48 → −0.82 %, mars-dust −2.11 → −0.97 % (its single
    # scattering −1.5 → −0.2 %; away from the sun −8.9 → +0.6 %); twilight means earth-haze
    # 0.83 → 0.65 %, mars-dust 1.39 → 1.32 %; the daytime unchanged (0.29 / 1.87,
    # 0.64 / 3.39 → 0.63 / 3.39 %). The orders ≥ 2's coarse grid keeps the plain axis (with
    # the term its 32 texels left the day: mars-dust daytime 0.64 / 3.39 → 0.68 / 3.75 %).
    scattering_size: tuple[int, int, int, int] = (16, 96, 68, 24)
    mu_s_horizon_weight: float = 0.1
    irradiance_size: tuple[int, int] = (64, 16)
    theta_samples: int = 1024
    orders: int = 5
    geometric_tail: bool = True
    transmittance_steps: int = 500
    single_scattering_steps: int = 50
    # The orders ≥ 2's coarse grid μ_s 32 rather than 24 and J's quadrature 48 azimuths
    # rather than 36 (issue 13, bench_accuracy_time against the Monte Carlo, all orders):
    # the Martian twilight falls fast with the sun between coarse μ_s texels 2° apart
    # (with the J lookup also refined where the sun is low, multiple_scattering
    # ._mu_s_levels), and the horizon away from a high sun lies between J's azimuths.
    # Daytime mean / max, twilight mean %: mars-dust 1.12 / 6.06, 3.82 → 0.92 / 4.06, 2.06;
    # earth-bruneton 0.26 / 0.98, 1.12 → 0.24 / 2.15, 0.99 (the max: 1° above the horizon
    # away from a sun 1.2° high, where Earth's order 2 is 5–6 % too bright against the
    # order-2 quadrature and the coarser μ_s had hidden it).
    multiple_scattering_size: tuple[int, int, int, int] = (8, 64, 32, 16)
    multiple_scattering_steps: int = 24
    # Measured against the Monte Carlo (issue 13): production's Earth daytime maxima 1.25 /
    # 1.64 / 3.41 → 0.87 / 0.94 / 2.15 % (earth-bruneton, -clear, -haze). Not in the
    # preview tier, whose coarse 6 r put the lowest interval at 0–3.2 km (Martian dust of
    # H = 3.2 km splits there too): mixed, earth-clear's max 4.85 → 5.22 %, mars-collienne's
    # 4.17 → 5.00 %, earth-haze's 7.12 → 6.39 %, for 5 more coarse r texels.
    split_ground_interval: bool = True
    directions: tuple[int, int] = (24, 48)
    order_threshold: float = 1e-4
    multiple_scattering: str = "bruneton"
    observer_altitude_range: tuple[float, float] | None = None
    min_sun_elevation: float | None = None

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


TIERS: dict[str, BakeSettings] = {
    # Fast enough to bake while an artist watches; 3 wavelengths (680, 550, 440 nm). μ 40 ×
    # μ_s 26 rather than 64 × 16 (the same texels): all orders against the truth (68
    # directions, benchmarks/bench_accuracy_time.py), the twilight means 5.9–14.8 → 2.1–8.4 %
    # (earth-clear 9.0 → 5.3, mars-dust 14.8 → 8.4), the daytime means +0.00 … +0.19 point
    # (issue 13). μ_s 28 with production's horizon term rather than 26 without: daytime mean
    # / max, twilight mean % earth-haze 1.07 / 6.70, 4.99 → 1.01 / 3.66, 5.25; earth-clear
    # 0.66 / 4.65, 4.23 → 0.64 / 3.09, 4.09; mars-dust 1.91 / 6.56, 3.32 → 1.92 / 6.55, 3.05.
    "preview": BakeSettings(
        wavelengths_nm=(680.0, 550.0, 440.0), transmittance_size=(128, 32),
        scattering_size=(8, 40, 28, 16), irradiance_size=(32, 8), theta_samples=512,
        orders=4, transmittance_steps=200, single_scattering_steps=32,
        multiple_scattering_size=(6, 32, 12, 8), multiple_scattering_steps=16,
        split_ground_interval=False, directions=(12, 16)),
    "production": BakeSettings(),
    # The paper's sizes (transmittance 1024 × 512, r 16, ν 64), more steps, orders and a
    # finer grid and quadrature for the higher orders; μ 96 × μ_s 64 instead of the
    # paper's 128 × 32 (the same texels): the Martian twilight's single scattering 3.39 →
    # 0.56 % mean, its worst −59.6 → 7.6 %, the daytime's 0.06 → 0.07 % (issue 13). The
    # orders ≥ 2's coarse μ_s 32, as production's (it was 24, finer than no tier): all
    # orders against the Monte Carlo, mars-dust's twilight mean 1.97 → 1.57 %, daytime
    # 0.63 → 0.64 % (μ_s 48: 1.52 and 0.53 %, for a 15-λ bake of 342 s instead of 151 s).
    # μ_s 68 with production's horizon term: twilight means mars-dust 1.57 → 1.45 %,
    # earth-haze 0.54 → 0.41 %, the daytime's unchanged (0.64 / 3.94 → 3.95, 0.20 / 1.25 →
    # 1.28 %).
    "reference": BakeSettings(
        transmittance_size=(1024, 512), scattering_size=(16, 96, 68, 64),
        irradiance_size=(128, 32), theta_samples=2048, orders=8,
        transmittance_steps=1000, single_scattering_steps=100,
        multiple_scattering_size=(16, 96, 32, 32), multiple_scattering_steps=48,
        directions=(32, 48), order_threshold=0.0),
}
DEFAULT_TIER = "production"


#: Bounds on the work one bake may ask for (a clear error above them, instead of minutes
#: of work that end in a MemoryError): at most MAX_WAVELENGTHS wavelengths, spectral
#: 4D tables of at most MAX_SPECTRAL_TEXELS values (texels × wavelengths; the reference
#: tier has 6.3e7), 2D tables of at most MAX_TABLE_TEXELS texels, and per axis, order and
#: step count the limits below.
MAX_WAVELENGTHS = 64
MAX_SPECTRAL_TEXELS = 2.5e8
MAX_TABLE_TEXELS = 4 * 1024 * 1024
MAX_AXIS = 4096
MAX_ORDERS = 50
MAX_STEPS = 10000
MAX_THETA_SAMPLES = 65536


def resolve_settings(tier: str = DEFAULT_TIER, **overrides) -> BakeSettings:
    """The settings of ``tier`` with ``overrides`` (field=value) applied and validated.

    Parameters
    ----------
    tier : str
        A quality tier, a key of ``TIERS``.
    **overrides
        :class:`BakeSettings` fields and their values (None: keep the tier's).

    Returns
    -------
    BakeSettings
        The validated settings.

    Raises
    ------
    MieSkyError
        For an unknown tier or field, or a value out of range (named in the message).
    """
    if tier not in TIERS:
        raise MieSkyError(f"unknown quality tier {tier!r}; allowed: {', '.join(TIERS)}")
    fields = {f.name for f in dataclasses.fields(BakeSettings)}
    for key in overrides:
        if key not in fields:
            raise MieSkyError(f"unknown bake setting {key!r}; allowed: {', '.join(sorted(fields))}")
    s = dataclasses.replace(TIERS[tier], **{k: v for k, v in overrides.items() if v is not None})
    validate_settings(s)
    return s


def _positive_ints(name, values, minimum):
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
            raise MieSkyError(f"bake setting {name} = {values!r}: each entry must be an integer "
                              f">= {minimum}")


def validate_settings(s: BakeSettings) -> None:
    """Raise :class:`MieSkyError` naming the first bad field of ``s``.

    Parameters
    ----------
    s : BakeSettings
        The settings to check.

    Raises
    ------
    MieSkyError
        A field out of range (the first, named in the message).
    """
    lam = s.wavelengths_nm
    if len(lam) < 1 or any(not np.isfinite(w) or w < 360.0 or w > 830.0 for w in lam):
        raise MieSkyError(f"wavelengths_nm = {list(lam)}: give at least one wavelength, each "
                          f"within 360–830 nm (the range of the solar and CIE tables)")
    if len(set(lam)) != len(lam):
        raise MieSkyError(f"wavelengths_nm = {list(lam)} has duplicates")
    if len(lam) > MAX_WAVELENGTHS:
        raise MieSkyError(f"{len(lam)} wavelengths: at most {MAX_WAVELENGTHS} (the reference "
                          f"tier has {len(TIERS['reference'].wavelengths_nm)})")
    _positive_ints("transmittance_size", s.transmittance_size, 2)
    _positive_ints("scattering_size", s.scattering_size, 2)
    _positive_ints("irradiance_size", s.irradiance_size, 2)
    if len(s.transmittance_size) != 2 or len(s.irradiance_size) != 2 or len(s.scattering_size) != 4:
        raise MieSkyError("table sizes: transmittance and irradiance take 2 numbers, "
                          "scattering 4 (r, mu, mu_s, nu)")
    if s.scattering_size[1] % 2:
        raise MieSkyError(f"scattering_size mu = {s.scattering_size[1]} must be even "
                          f"(half the μ axis is for rays that hit the ground)")
    m = s.mu_s_horizon_weight
    if isinstance(m, bool) or not isinstance(m, (int, float)) or not np.isfinite(m) \
            or not 0.0 <= m <= 10.0:
        raise MieSkyError(f"bake setting mu_s_horizon_weight = {m!r}: must be a number "
                          f"within 0–10 (0: no texels gathered at the horizon)")
    _positive_ints("multiple_scattering_size", s.multiple_scattering_size, 2)
    if len(s.multiple_scattering_size) != 4 or s.multiple_scattering_size[1] % 2:
        raise MieSkyError(f"multiple_scattering_size = {s.multiple_scattering_size}: 4 sizes "
                          f"(r, mu, mu_s, nu) with mu even")
    _positive_ints("multiple_scattering_steps", (s.multiple_scattering_steps,), 2)
    _positive_ints("directions", s.directions, 2)
    if s.multiple_scattering not in MULTIPLE_SCATTERING_METHODS:
        raise MieSkyError(f"multiple_scattering = {s.multiple_scattering!r}: allowed "
                          f"{', '.join(MULTIPLE_SCATTERING_METHODS)}")
    if s.observer_altitude_range is not None:
        lo, hi = s.observer_altitude_range
        if not (np.isfinite(lo) and np.isfinite(hi) and 0.0 <= lo <= hi):
            raise MieSkyError(f"observer_altitude_range = {s.observer_altitude_range}: need "
                              f"0 <= lowest <= highest altitude, in metres")
    if s.min_sun_elevation is not None and not -np.pi / 2 <= s.min_sun_elevation <= np.pi / 2:
        raise MieSkyError(f"min_sun_elevation = {s.min_sun_elevation}: allowed −π/2 to π/2 rad")
    if not (0.0 <= s.order_threshold < 1.0):
        raise MieSkyError(f"order_threshold = {s.order_threshold}: allowed 0 <= threshold < 1")
    _positive_ints("theta_samples", (s.theta_samples,), 2)
    _positive_ints("orders", (s.orders,), 1)
    for name in ("geometric_tail", "split_ground_interval"):
        if not isinstance(getattr(s, name), (bool, np.bool_)):
            raise MieSkyError(f"{name} = {getattr(s, name)!r}: allowed True or False")
    _positive_ints("transmittance_steps", (s.transmittance_steps,), 2)
    _positive_ints("single_scattering_steps", (s.single_scattering_steps,), 2)
    _check_bounds(s)


def _check_bounds(s: BakeSettings) -> None:
    import math

    limits = {"orders": (s.orders, MAX_ORDERS), "theta_samples": (s.theta_samples, MAX_THETA_SAMPLES),
              "transmittance_steps": (s.transmittance_steps, MAX_STEPS),
              "single_scattering_steps": (s.single_scattering_steps, MAX_STEPS),
              "multiple_scattering_steps": (s.multiple_scattering_steps, MAX_STEPS)}
    for name, (value, limit) in limits.items():
        if value > limit:
            raise MieSkyError(f"bake setting {name} = {value}: at most {limit}")
    for name in ("transmittance_size", "scattering_size", "irradiance_size",
                 "multiple_scattering_size", "directions"):
        sizes = getattr(s, name)
        if max(sizes) > MAX_AXIS:
            raise MieSkyError(f"bake setting {name} = {tuple(sizes)}: at most {MAX_AXIS} per axis")
    for name in ("transmittance_size", "irradiance_size", "directions"):
        if math.prod(getattr(s, name)) > MAX_TABLE_TEXELS:
            raise MieSkyError(f"bake setting {name} = {tuple(getattr(s, name))}: at most "
                              f"{MAX_TABLE_TEXELS} texels")
    n_lam = len(s.wavelengths_nm)
    for name in ("scattering_size", "multiple_scattering_size"):
        n = math.prod(getattr(s, name)) * n_lam
        if n > MAX_SPECTRAL_TEXELS:
            raise MieSkyError(f"bake setting {name} = {tuple(getattr(s, name))} at {n_lam} "
                              f"wavelengths is {n:.3g} values: at most {MAX_SPECTRAL_TEXELS:.3g} "
                              "(fewer wavelengths or smaller tables)")


def parse_wavelengths(text: str) -> tuple[float, ...]:
    """Parse ``"680,550,440"`` [nm] (CLI form) into a tuple; clear error on bad input.

    Parameters
    ----------
    text : str
        Comma-separated wavelengths [nm].

    Returns
    -------
    tuple of float
        Wavelengths [nm].

    Raises
    ------
    MieSkyError
        Non-numeric input, no wavelengths, or more than ``MAX_WAVELENGTHS``.
    """
    try:
        values = tuple(float(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise MieSkyError(f"--wavelengths {text!r}: expected comma-separated numbers in nm, "
                          f"e.g. 680,550,440") from None
    if not values:
        raise MieSkyError(f"--wavelengths {text!r}: no wavelengths given")
    if len(values) > MAX_WAVELENGTHS:
        raise MieSkyError(f"--wavelengths: {len(values)} wavelengths; at most {MAX_WAVELENGTHS}")
    return values
