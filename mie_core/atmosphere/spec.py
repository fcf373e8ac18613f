"""Atmosphere specs: the validated content of a preset file.

A preset is a TOML file in ``presets/`` (data only, never executed). It describes the
planet and each constituent: the optics model that gives β_sca(λ), β_abs(λ) and P(θ, λ)
(see :mod:`mie_core.optics.base`) and the density profile ρ(h) (see :mod:`mie_core.atmosphere.density`).
Loading validates everything before any computation, and every error names the file, the
key and what is allowed.

Units: lengths in metres, angles in radians, solar irradiance in W·m⁻²·nm⁻¹.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mie_core import PRESETS_DIR
from mie_core.atmosphere.density import KINDS, DensityMode, DensityProfile
from mie_core.errors import PresetError
from mie_core.optics.registry import MODELS

#: The preset used when none is named.
DEFAULT_PRESET = "earth-clear"

_TOP_KEYS = {"name": str, "description": str, "body": str, "planet": dict, "constituents": list}
_TOP_REQUIRED = ("name", "body", "planet", "constituents")
_BODIES = ("earth", "mars")
_PLANET_KEYS = {
    "bottom_radius": None, "top_radius": None, "ground_albedo": 0.1,
    "sun_angular_radius": 0.004675, "solar_irradiance": "solar_irradiance_astm_g173_etr_binned.csv",
    "sun_distance_au": 1.0, "max_sun_zenith": math.radians(102.0),
}
_CONSTITUENT_KEYS = ("name", "optics", "density", "amount")

#: Preset and constituent names: identifiers (they name folders, files and EXR channels).
NAME_PATTERN = r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}"
_NAME_HELP = "letters, digits, '-' and '_' (starting with a letter or digit, at most 64)"

#: Admissible ranges of the planet's numbers (a planet, not a star or a pebble; the tables
#: and the bake are sized for these).
BOTTOM_RADIUS_M = (1.0e5, 1.0e8)
ATMOSPHERE_THICKNESS_M = (1.0e2, 2.0e6)
SUN_DISTANCE_AU = (0.01, 1000.0)
LENGTH_MAX_M = 1.0e7       # scale heights, layer tops, tabulated altitudes
LENGTH_MIN_M = 1.0         # scale heights and half widths (a smaller one has no texel)
WEIGHT_MAX = 1.0e12        # density mode weights and tabulated values
AMOUNT_MAX = 1.0e12


def check_name(name, where: str, what: str = "name") -> str:
    """``name`` if it is an identifier (:data:`NAME_PATTERN`), else :class:`PresetError`.

    Parameters
    ----------
    name : str
        The name to check.
    where : str
        Where it comes from, named in the error.
    what : str
        What it names, named in the error.

    Returns
    -------
    str
        ``name``.

    Raises
    ------
    PresetError
        Not an identifier.
    """
    import re

    if not isinstance(name, str) or not re.fullmatch(NAME_PATTERN, name):
        raise PresetError(f"{where}: {what} = {name!r} is not allowed; allowed: {_NAME_HELP}")
    return name


def safe_name(name) -> str:
    """A file-name-safe form of ``name``.

    Characters outside letters, digits, '-' and '_' are replaced by '_', at most 64 (the
    cache paths are built from this and a content hash, never from raw text).

    Parameters
    ----------
    name : object
        The name (converted with ``str``).

    Returns
    -------
    str
        The safe form (``"preset"`` if nothing is left).
    """
    import re

    text = re.sub(r"[^A-Za-z0-9_-]", "_", str(name))[:64].lstrip("-_")
    return text or "preset"


def _check_finite_params(value, where: str, key: str) -> None:
    """Every number in an optics model's parameters is finite (recursively)."""
    if isinstance(value, dict):
        for k, v in value.items():
            _check_finite_params(v, where, f"{key}.{k}")
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _check_finite_params(v, where, f"{key}[{i}]")
    elif isinstance(value, float) and not math.isfinite(value):
        raise PresetError(f"{where}: {key} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class Planet:
    """The planet and its sun.

    Attributes
    ----------
    bottom_radius, top_radius : float
        Radii of the ground and of the top of the atmosphere [m].
    ground_albedo : float
        Lambertian ground reflectance in [0, 1].
    sun_angular_radius : float
        Apparent angular radius of the sun's disc [rad].
    solar_irradiance : str or float
        Extraterrestrial solar spectral irradiance at 1 AU: a data file in
        ``presets/data`` (``lambda_nm,value`` rows, W·m⁻²·nm⁻¹) or a constant.
    sun_distance_au : float
        Sun distance [AU]; the irradiance scales with its inverse square.
    max_sun_zenith : float
        Largest sun zenith angle the tables cover [rad] (Bruneton's μ_s,min = cos of it).
    """

    bottom_radius: float
    top_radius: float
    ground_albedo: float = 0.1
    sun_angular_radius: float = 0.004675
    solar_irradiance: Any = "solar_irradiance_astm_g173_etr_binned.csv"
    sun_distance_au: float = 1.0
    max_sun_zenith: float = math.radians(102.0)


@dataclass(frozen=True)
class Constituent:
    """One constituent: optics model name and parameters, density profile, amount.

    Attributes
    ----------
    name : str
        The constituent's name in its preset.
    model : str
        The optics model's name (a key of ``MODELS``).
    params : dict
        The model's parameters.
    density : DensityProfile
        The density profile ρ(h).
    amount : float
        Scales β_sca and β_abs (1 = as the model gives them); 0 switches the constituent
        off without removing it from the preset.
    """

    name: str
    model: str
    params: dict
    density: DensityProfile
    amount: float = 1.0


@dataclass(frozen=True)
class AtmosphereSpec:
    """A whole atmosphere as loaded from a preset.

    Attributes
    ----------
    name : str
        The preset's name.
    body : str
        The body (``"earth"``, ``"mars"``).
    planet : Planet
        The planet and its sun.
    constituents : tuple of Constituent
        The constituents.
    description : str
        A description.
    source : str
        The file it was loaded from (not compared).
    """

    name: str
    body: str
    planet: Planet
    constituents: tuple[Constituent, ...]
    description: str = ""
    source: str = field(default="", compare=False)

    def to_dict(self) -> dict:
        """Plain-data form (for hashing and the bundle metadata); no file paths."""
        d = asdict(self)
        d.pop("source")
        return d

    def canonical_json(self) -> str:
        """Deterministic JSON of :meth:`to_dict` (sorted keys), the input of content hashes."""
        return json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), default=list)


#: Folder of the user's own presets when ``$MIE_SKY_USER_PRESETS`` is not set (the add-on
#: points it at its user directory; :func:`set_user_presets_dir`).
_USER_PRESETS_DIR: Path | None = None
#: Allowed user preset names: what a file name and a Blender enum identifier can both hold.
_USER_NAME = "lower-case letters, digits, '-' and '_', starting with a letter (at most 40)"


def set_user_presets_dir(path: str | Path | None) -> None:
    """Set where :func:`save_user_preset` writes and :func:`load_preset` also looks.

    Parameters
    ----------
    path : str, Path or None
        The folder (None: only ``$MIE_SKY_USER_PRESETS``, if set).
    """
    global _USER_PRESETS_DIR
    _USER_PRESETS_DIR = Path(path) if path is not None else None


def user_presets_dir() -> Path | None:
    """The user's preset folder: ``$MIE_SKY_USER_PRESETS``, else the one set by
    :func:`set_user_presets_dir`, else None."""
    import os

    env = os.environ.get("MIE_SKY_USER_PRESETS")
    return Path(env) if env else _USER_PRESETS_DIR


def list_presets() -> list[str]:
    """Names of the presets shipped in ``presets/`` (file stems of ``*.toml``), then the
    user's own (:func:`user_presets_dir`)."""
    shipped = sorted(p.stem for p in PRESETS_DIR.glob("*.toml") if p.stem != "sites")
    folder = user_presets_dir()
    user = sorted(p.stem for p in folder.glob("*.toml") if p.stem not in shipped) \
        if folder is not None and folder.is_dir() else []
    return shipped + user


def preset_path(name: str) -> Path:
    """The file of preset ``name``: shipped first, then the user's folder.

    Parameters
    ----------
    name : str
        The preset's name.

    Returns
    -------
    Path
        The preset file.

    Raises
    ------
    PresetError
        An unknown name (the message lists the available ones).
    """
    path = PRESETS_DIR / f"{name}.toml"
    if path.is_file():
        return path
    folder = user_presets_dir()
    if folder is not None and (folder / f"{name}.toml").is_file():
        return folder / f"{name}.toml"
    raise PresetError(f"unknown preset {str(name)!r}; available presets: "
                      f"{', '.join(list_presets())} (or give a path to a .toml file)")


def save_user_preset(name: str, base: str, overrides: dict | None = None,
                     description: str = "", overwrite: bool = False) -> Path:
    """Save a user preset: the preset ``base`` with the artist's knobs ``overrides`` (see
    :func:`apply_overrides`), as a small TOML data file ``<user presets>/<name>.toml``::

        name = "my-dusty-mars"
        base = "mars-dust"
        description = "..."
        [overrides]
        particle_amount = 2.5

    Written atomically (temporary file, then renamed).

    Parameters
    ----------
    name : str
        The user preset's name (not one of a shipped preset).
    base : str
        The preset it is based on.
    overrides : dict, optional
        The artist's knobs (see :func:`apply_overrides`).
    description : str
        A description.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    PresetError
        A bad name (or one of a shipped preset), no user preset folder, an existing file
        without ``overwrite``, or knobs the base does not accept.
    """
    import os
    import re
    import uuid

    folder = user_presets_dir()
    if folder is None:
        raise PresetError("no folder for user presets: set $MIE_SKY_USER_PRESETS (the "
                          "Blender add-on uses its user directory)")
    if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_-]{0,39}", name):
        raise PresetError(f"user preset name {name!r}: allowed {_USER_NAME}")
    if (PRESETS_DIR / f"{name}.toml").is_file():
        raise PresetError(f"user preset name {name!r} is a shipped preset's: choose another")
    spec = apply_overrides(load_preset(base), overrides)  # validates base and knobs
    path = folder / f"{name}.toml"
    if path.exists() and not overwrite:
        raise PresetError(f"user preset {name!r} exists ({path}); pass overwrite=True")
    lines = [f"name = {json.dumps(name)}", f"base = {json.dumps(base)}",
             f"description = {json.dumps(description or f'{spec.description or base} (custom)')}"]
    if overrides:
        lines.append("\n[overrides]")
        lines += [f"{k} = {float(v)!r}" for k, v in sorted(overrides.items())]
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f".{name}.toml.tmp-{uuid.uuid4().hex[:8]}"
    try:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
        load_preset(tmp, _suffix_ok=True)  # what was written loads back
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def load_preset(name_or_path: str | Path = DEFAULT_PRESET, _suffix_ok: bool = False,
                _depth: int = 0) -> AtmosphereSpec:
    """Load and validate a preset by name (``presets/NAME.toml``, then the user's presets)
    or by file path.

    A user preset (``base`` plus ``[overrides]``, see :func:`save_user_preset`) loads as
    its base with the knobs applied, under its own name.

    Parameters
    ----------
    name_or_path : str or Path
        A preset name or a ``.toml`` path.
    _suffix_ok, _depth
        Internal (the nesting of base presets).

    Returns
    -------
    AtmosphereSpec
        The validated atmosphere.

    Raises
    ------
    PresetError
        For an unknown preset, a TOML syntax error, an unknown or missing key, or a value
        out of range; the message names the file, the key and what is allowed.
    """
    if not isinstance(name_or_path, (str, Path)) or not str(name_or_path):
        raise PresetError(f"preset {name_or_path!r}: give a preset name or a .toml path")
    path = Path(name_or_path)
    if path.suffix != ".toml" and not _suffix_ok:
        path = preset_path(str(name_or_path))
    if path.is_dir():
        raise PresetError(f"preset file {str(path)!r} is a folder, not a .toml file")
    if not path.is_file():
        raise PresetError(f"preset file {str(path)!r} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise PresetError(f"{path}: not valid TOML: {str(exc).splitlines()[0]}") from None
    except UnicodeDecodeError:
        raise PresetError(f"{path}: not a text file (TOML is UTF-8 text)") from None
    except OSError as exc:
        raise PresetError(f"{path}: cannot be read: {exc.strerror or exc}") from None
    try:
        if "base" in data:
            return _derived_spec(data, str(path), _depth)
        return parse_spec(data, str(path))
    except PresetError:
        raise
    except (TypeError, ValueError, KeyError, AttributeError, IndexError) as exc:
        # a value of a type no check above expected: still one clear line, naming the file
        raise PresetError(f"{path}: malformed preset ({type(exc).__name__}: {exc}); see "
                          "presets/*.toml for the format") from None


def _derived_spec(data: dict, where: str, depth: int) -> AtmosphereSpec:
    """A user preset: its base preset with ``[overrides]`` applied, renamed."""
    import dataclasses

    allowed = {"name": str, "base": str, "description": str, "overrides": dict}
    _check_keys(data, allowed, ("name", "base"), where, "top level")
    for key, typ in allowed.items():
        if key in data and not isinstance(data[key], typ):
            raise PresetError(f"{where}: {key!r} must be a {typ.__name__}, got {data[key]!r}")
    check_name(data["name"], where)
    if depth > 8:
        raise PresetError(f"{where}: base presets nest deeper than 8 (a cycle?)")
    try:
        base = load_preset(data["base"], _depth=depth + 1)
    except PresetError as exc:
        raise PresetError(f"{where}: base = {data['base']!r}: {exc}") from None
    try:
        spec = apply_overrides(base, data.get("overrides"))
    except PresetError as exc:
        raise PresetError(f"{where}: {exc}") from None
    return dataclasses.replace(spec, name=data["name"],
                               description=data.get("description", spec.description),
                               source=where)


def parse_spec(data: dict, where: str = "<preset>") -> AtmosphereSpec:
    """Validate a preset's parsed TOML (a dict) into an :class:`AtmosphereSpec`.

    Parameters
    ----------
    data : dict
        The parsed TOML.
    where : str
        Where it comes from, named in errors.

    Returns
    -------
    AtmosphereSpec

    Raises
    ------
    PresetError
        An unknown or missing key, or a value out of range.
    """
    _check_keys(data, _TOP_KEYS, _TOP_REQUIRED, where, "top level")
    for key, typ in _TOP_KEYS.items():
        if key in data and not isinstance(data[key], typ):
            raise PresetError(f"{where}: {key!r} must be a {typ.__name__}, got {data[key]!r}")
    check_name(data["name"], where)
    if data["body"] not in _BODIES:
        raise PresetError(f"{where}: body = {data['body']!r} is not allowed; allowed: {_BODIES}")
    planet = _parse_planet(data["planet"], where)
    if not data["constituents"]:
        raise PresetError(f"{where}: [[constituents]] is empty; give at least one constituent")
    constituents = tuple(_parse_constituent(c, i, where) for i, c in enumerate(data["constituents"]))
    names = [c.name for c in constituents]
    if len(set(names)) != len(names):
        raise PresetError(f"{where}: constituent names must be unique, got {names}")
    return AtmosphereSpec(name=data["name"], body=data["body"], planet=planet,
                          constituents=constituents, description=data.get("description", ""),
                          source=where)


def _check_keys(table: dict, allowed, required, where: str, section: str) -> None:
    for key in table:
        if key not in allowed:
            raise PresetError(f"{where}: unknown key {key!r} in {section}; allowed keys: "
                              f"{', '.join(sorted(allowed))}")
    for key in required:
        if key not in table:
            raise PresetError(f"{where}: missing key {key!r} in {section}; required keys: "
                              f"{', '.join(required)}")


def _number(value, where: str, key: str, *, low=None, high=None, low_open=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise PresetError(f"{where}: {key} must be a finite number, got {value!r}")
    value = float(value)
    bad_low = low is not None and (value <= low if low_open else value < low)
    if bad_low or (high is not None and value > high):
        lo = "" if low is None else (f"> {low}" if low_open else f">= {low}")
        hi = "" if high is None else f"<= {high}"
        raise PresetError(f"{where}: {key} = {value!r} is out of range; allowed: "
                          f"{' and '.join(s for s in (lo, hi) if s)}")
    return value


def _parse_planet(table: dict, where: str) -> Planet:
    required = tuple(k for k, v in _PLANET_KEYS.items() if v is None)
    _check_keys(table, _PLANET_KEYS, required, where, "[planet]")
    values = {k: table.get(k, default) for k, default in _PLANET_KEYS.items()}
    bottom = _number(values["bottom_radius"], where, "planet.bottom_radius",
                     low=BOTTOM_RADIUS_M[0], high=BOTTOM_RADIUS_M[1])
    top = _number(values["top_radius"], where, "planet.top_radius", low=0, low_open=True,
                  high=BOTTOM_RADIUS_M[1] + ATMOSPHERE_THICKNESS_M[1])
    if top <= bottom:
        raise PresetError(f"{where}: planet.top_radius = {top} must be greater than "
                          f"planet.bottom_radius = {bottom}")
    if not ATMOSPHERE_THICKNESS_M[0] <= top - bottom <= ATMOSPHERE_THICKNESS_M[1]:
        raise PresetError(f"{where}: the atmosphere's thickness planet.top_radius − "
                          f"planet.bottom_radius = {top - bottom:g} m is out of range; allowed: "
                          f"{ATMOSPHERE_THICKNESS_M[0]:g} to {ATMOSPHERE_THICKNESS_M[1]:g} m")
    solar = values["solar_irradiance"]
    if isinstance(solar, str):
        if Path(solar).name != solar or not (PRESETS_DIR / "data" / solar).is_file():
            raise PresetError(f"{where}: planet.solar_irradiance file {solar!r} not found in "
                              f"{PRESETS_DIR / 'data'}")
    else:
        solar = _number(solar, where, "planet.solar_irradiance", low=0, low_open=True, high=1e6)
    return Planet(
        bottom_radius=bottom, top_radius=top,
        ground_albedo=_number(values["ground_albedo"], where, "planet.ground_albedo", low=0, high=1),
        sun_angular_radius=_number(values["sun_angular_radius"], where, "planet.sun_angular_radius",
                                   low=0, high=0.5, low_open=True),
        solar_irradiance=solar,
        sun_distance_au=_number(values["sun_distance_au"], where, "planet.sun_distance_au",
                                low=SUN_DISTANCE_AU[0], high=SUN_DISTANCE_AU[1]),
        max_sun_zenith=_number(values["max_sun_zenith"], where, "planet.max_sun_zenith",
                               low=math.pi / 2, high=math.pi),
    )


def _parse_constituent(table, index: int, where: str) -> Constituent:
    section = f"[[constituents]] #{index + 1}"
    if not isinstance(table, dict):
        raise PresetError(f"{where}: {section} must be a table, got {table!r}")
    _check_keys(table, _CONSTITUENT_KEYS, ("name", "optics", "density"), where, section)
    name = check_name(table["name"], where, f"{section} name")
    section = f"constituent {name!r}"
    if not isinstance(table["optics"], dict):
        raise PresetError(f"{where}: {section}: optics must be a table (with a model key), "
                          f"got {table['optics']!r}")
    optics = dict(table["optics"])
    model = optics.pop("model", None)
    if not isinstance(model, str):
        raise PresetError(f"{where}: {section}: optics.model = {model!r} is not known; allowed: "
                          f"{', '.join(sorted(MODELS))}")
    if model not in MODELS:
        raise PresetError(f"{where}: {section}: optics.model = {model!r} is not known; allowed: "
                          f"{', '.join(sorted(MODELS))}")
    spec = MODELS[model]
    _check_keys(optics, set(spec.required) | set(spec.optional), spec.required, where,
                f"{section} optics (model {model!r})")
    _check_finite_params(optics, where, f"{section} optics")
    modes = table["density"]
    if isinstance(modes, dict):
        modes = [modes]
    if not isinstance(modes, list) or not modes:
        raise PresetError(f"{where}: {section}: density must be a table or a list of tables")
    for i, m in enumerate(modes):
        if not isinstance(m, dict):
            raise PresetError(f"{where}: {section}: density #{i + 1} must be a table (with a "
                              f"kind key), got {m!r}")
    profile = DensityProfile(tuple(_parse_mode(m, f"{section} density #{i + 1}", where)
                                   for i, m in enumerate(modes)))
    amount = _number(table.get("amount", 1.0), where, f"{section} amount", low=0,
                     high=AMOUNT_MAX)
    return Constituent(name=name, model=model, params=optics, density=profile, amount=amount)


def _parse_mode(table: dict, section: str, where: str) -> DensityMode:
    kind = table.get("kind")
    if not isinstance(kind, str) or kind not in KINDS:
        raise PresetError(f"{where}: {section}: kind = {kind!r} is not known; allowed: "
                          f"{', '.join(sorted(KINDS))}")
    needed = KINDS[kind]
    _check_keys(table, {"kind", "weight", *needed}, ("kind", *needed), where, section)
    values = {"kind": kind, "weight": _number(table.get("weight", 1.0), where,
                                              f"{section} weight", low=0, high=WEIGHT_MAX)}
    for key in needed:
        if key in ("altitudes", "values"):
            arr = table[key]
            if not isinstance(arr, list) or not 2 <= len(arr) <= 10000:
                raise PresetError(f"{where}: {section}: {key} must be a list of 2 to 10000 "
                                  "numbers")
            high = LENGTH_MAX_M if key == "altitudes" else WEIGHT_MAX
            values[key] = tuple(_number(v, where, f"{section} {key}", low=0, high=high)
                                for v in arr)
        elif key == "peak_altitude" or key == "top":
            values[key] = _number(table[key], where, f"{section} {key}", low=0, high=LENGTH_MAX_M)
        else:
            values[key] = _number(table[key], where, f"{section} {key}", low=LENGTH_MIN_M,
                                  high=LENGTH_MAX_M)
    if kind == "tabulated" and len(values["altitudes"]) != len(values["values"]):
        raise PresetError(f"{where}: {section}: altitudes and values must have the same length")
    if kind == "tabulated" and any(b <= a for a, b in zip(values["altitudes"],
                                                          values["altitudes"][1:])):
        raise PresetError(f"{where}: {section}: altitudes must increase")
    return DensityMode(**values)


#: The artist's knobs :func:`apply_overrides` understands.
OVERRIDES = ("ground_albedo", "particle_amount", "inclusion_fraction", "layer_top",
             "optical_depth")


def apply_overrides(spec: AtmosphereSpec, overrides: dict | None) -> AtmosphereSpec:
    """A copy of ``spec`` with the artist's knobs applied.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere.
    overrides : dict or None
        The knobs (each optional, see below); None or empty: ``spec`` itself.

    Other Parameters
    ----------------
    ground_albedo : float in [0, 1]
        Replaces the planet's ground albedo.
    particle_amount : float ≥ 0
        Multiplies the amount of every scattering particle constituent (haze, dust, fog,
        rain), leaving molecules and pure absorbers (ozone) as they are.
    inclusion_fraction : float in [0, 1]
        Volume fraction of the inclusion (hematite in Martian dust) of every Mie constituent
        that has one (Maxwell-Garnett mixing).
    layer_top : float ≥ 0 [m]
        Top of every constant-then-exponential density layer (the fog's height).
    optical_depth : float ≥ 0
        Vertical optical depth τ of the particles (those ``particle_amount`` scales) at the
        body's reference wavelength, 880 nm on Mars (dust, as Pancam/Mastcam report it),
        550 nm on Earth (AOD); applied after the other knobs and instead of
        ``particle_amount`` (:mod:`mie_core.atmosphere.optical_depth`).

    Returns
    -------
    AtmosphereSpec
        The copy.

    Raises
    ------
    PresetError
        An unknown knob or a value out of range.
    """
    import dataclasses

    if not overrides:
        return spec
    where = f"override of preset {spec.name!r}"
    if not isinstance(overrides, dict):
        raise PresetError(f"{where}: the knobs must be a table (dict), got {overrides!r}")
    for key in overrides:
        if key not in OVERRIDES:
            raise PresetError(f"{where}: unknown knob {key!r}; allowed: {', '.join(OVERRIDES)}")
    planet = spec.planet
    if overrides.get("ground_albedo") is not None:
        planet = dataclasses.replace(planet, ground_albedo=_number(
            overrides["ground_albedo"], where, "ground_albedo", low=0, high=1))
    constituents = []
    for c in spec.constituents:
        model = MODELS[c.model]
        amount = c.amount
        if overrides.get("particle_amount") is not None and not model.molecular \
                and c.model != "gas_absorption":
            amount *= _number(overrides["particle_amount"], where, "particle_amount", low=0,
                              high=AMOUNT_MAX)
        params = c.params
        if overrides.get("inclusion_fraction") is not None and isinstance(params.get("inclusion"), dict):
            fraction = _number(overrides["inclusion_fraction"], where, "inclusion_fraction",
                               low=0, high=1)
            params = {**params, "inclusion": {**params["inclusion"], "fraction": fraction}}
        density = c.density
        if overrides.get("layer_top") is not None:
            top = _number(overrides["layer_top"], where, "layer_top", low=0, high=LENGTH_MAX_M)
            density = DensityProfile(tuple(dataclasses.replace(m, top=top)
                                           if m.kind == "constant_exponential" else m
                                           for m in density.modes))
        constituents.append(dataclasses.replace(c, amount=amount, params=params, density=density))
    spec = dataclasses.replace(spec, planet=planet, constituents=tuple(constituents))
    if overrides.get("optical_depth") is not None:
        from mie_core.atmosphere.optical_depth import with_optical_depth

        spec = with_optical_depth(spec, _number(overrides["optical_depth"], where,
                                                "optical_depth", low=0, high=100))
    return spec
