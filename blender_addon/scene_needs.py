"""Simulate only what the scene calls for: narrow the bake to the scene before baking.

What the scene is read for, and what follows:

- the observer altitude of the sky (the panel's altitude plus the site's elevation) and
  whether any material uses the aerial perspective: without it the render only ever looks
  the 4D tables up at the observer's altitude, so their r axis is baked as two slices
  around it instead of the tier's full set (the multiple-scattering grid still covers every
  altitude, as the light there needs);
- which constituents have a non-zero amount: the bake already skips the scattering tables of
  constituents that do not scatter (zero amount, pure absorbers);
- how sharp the sharpest phase function is: an atmosphere of molecules only (a smooth Rayleigh
  phase, applied analytically at render time) needs no fine θ grid;
- the sun's lowest elevation over the shot (the frame range, where the sun is keyframed):
  the 4D tables' μ_s axis keeps only the full axis's texels that suns down to it need (less
  a margin for the light gathered along long rays, :func:`mie_core.atmosphere.precompute.sun_elevation_margin`);
  Bruneton's μ_s mapping gives most of its texels to twilight, so a daytime shot keeps a
  few of them. The kept texels are the full bake's own: the same light there. A sun moved
  below the covered range later marks the bake stale (:func:`covers_sun`).

No bpy-free logic lives here beyond reading the scene: the settings it returns are ordinary
:class:`mie_core.atmosphere.settings.BakeSettings` overrides, hashed like any other setting.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere.precompute import sun_elevation_margin, table_shape
from mie_core.atmosphere.settings import resolve_settings
from mie_core.atmosphere.spec import apply_overrides, load_preset
from mie_core.optics.registry import MODELS
from shader_nodes.aerial import AERIAL_GROUP

#: θ samples for atmospheres whose only scatterers are molecules.
MOLECULAR_THETA_SAMPLES = 64


@dataclass
class SceneNeeds:
    """Settings overrides for the bake and a human-readable account of what they skip."""

    settings: dict = field(default_factory=dict)
    skipped: list = field(default_factory=list)
    full_r_slices: int = 0
    full_mu_s: int = 0  # μ_s texels of the full bake, when cropped

    def describe(self) -> str:
        return "; ".join(self.skipped) if self.skipped else "nothing skipped: full bake"


def uses_aerial_perspective(scene) -> bool:
    """Whether any material of the scene contains the aerial-perspective node group."""
    for obj in scene.objects:
        for slot in getattr(obj, "material_slots", []):
            mat = slot.material
            if mat is not None and mat.node_tree is not None and any(
                    n.type == "GROUP" and n.node_tree is not None and n.node_tree.name == AERIAL_GROUP
                    for n in mat.node_tree.nodes):
                return True
    return False


def sun_crop(spec, settings, lowest_elevation_deg: float):
    """(min_sun_elevation [rad], μ_s texels kept) of a bake whose sun stays at or
    above ``lowest_elevation_deg``, or None when cropping would keep every texel. The
    elevation is the one the kept texels start at (plus the margin), not the sun's own: a
    sun moved within the same texel interval bakes (and caches) the same tables. The crop
    itself is :func:`mie_core.atmosphere.precompute.table_shape`'s."""
    shape = table_shape(spec, dataclasses.replace(
        settings, min_sun_elevation=math.radians(lowest_elevation_deg)))
    if shape.mu_s_start == 0.0:
        return None
    margin = sun_elevation_margin(spec.planet.bottom_radius, spec.planet.top_radius)
    return math.asin(float(geo.mu_s_from_unit(shape, 0.0))) + margin, shape.scattering[2]


def covers_sun(metadata: dict, elevations_deg) -> bool:
    """Whether a bundle (its ``metadata``) holds the light of suns at ``elevations_deg``:
    always, unless its bake was cropped to suns above some elevation."""
    low = metadata.get("settings", {}).get("min_sun_elevation")
    return low is None or all(e >= math.degrees(low) - 1e-6 for e in elevations_deg)


def scene_needs(scene, preset: str, tier: str, overrides: dict, observer_altitude: float,
                aerial_perspective: bool, sun_elevations_deg=()) -> SceneNeeds:
    """What the bake of ``preset``/``tier`` can leave out for this scene, whose sun takes
    the elevations ``sun_elevations_deg`` [deg] (none given: no narrowing by the sun)."""
    base = resolve_settings(tier)
    needs = SceneNeeds()
    spec = apply_overrides(load_preset(preset), overrides)
    if len(sun_elevations_deg):
        crop = sun_crop(spec, base, min(sun_elevations_deg))
        if crop is not None:
            elevation, n = crop
            needs.settings["min_sun_elevation"] = elevation
            needs.full_mu_s = base.scattering_size[2]
            needs.skipped.append(
                f"{base.scattering_size[2] - n} of {base.scattering_size[2]} sun-angle texels "
                f"(the sun stays above {min(sun_elevations_deg):.1f}°: tables for suns down to "
                f"{math.degrees(elevation):.1f}°)")
    if not (aerial_perspective or uses_aerial_perspective(scene)):
        n_r, n_mu, n_mu_s, n_nu = base.scattering_size
        if n_r > 2:
            needs.settings["observer_altitude_range"] = (observer_altitude, observer_altitude)
            needs.settings["scattering_size"] = (2, n_mu, n_mu_s, n_nu)
            needs.full_r_slices = n_r
            needs.skipped.append(f"{n_r - 2} of {n_r} altitude slices of the scattering tables "
                                 f"(no aerial perspective: only {observer_altitude:g} m is seen)")
    scatterers = [c for c in spec.constituents if c.amount > 0 and c.model != "gas_absorption"]
    if scatterers and all(MODELS[c.model].molecular for c in scatterers) \
            and base.theta_samples > MOLECULAR_THETA_SAMPLES:
        needs.settings["theta_samples"] = MOLECULAR_THETA_SAMPLES
        needs.skipped.append(f"phase functions at {MOLECULAR_THETA_SAMPLES} instead of "
                             f"{base.theta_samples} angles (molecules only)")
    off = [c.name for c in spec.constituents if c.amount == 0]
    if off:
        needs.skipped.append(f"no scattering tables for {', '.join(off)} (amount 0)")
    return needs


def saved_seconds(bundle, needs: SceneNeeds) -> float:
    """At least how long the full bake would have taken longer: this bake's own
    single-scattering time scaled by the texels left out (that stage is proportional to the
    4D grid's r slices and μ_s texels). Multiple scattering also got faster with fewer sun
    angles, but not in proportion (earth-haze production: 27.2 s → 18.0 s for a quarter of
    the texels), so it is not counted. 0 when nothing was narrowed or the stage came from
    the cache."""
    meta = bundle.metadata
    if meta.get("stages_cached", {}).get("single_scattering"):
        return 0.0
    n_r, _, n_mu_s, _ = meta["shape"]["scattering"]
    factor = 1.0
    if needs.full_r_slices:
        factor *= needs.full_r_slices / n_r
    if needs.full_mu_s:
        factor *= needs.full_mu_s / n_mu_s
    return float(meta["timings_s"].get("single_scattering", 0.0)) * (factor - 1.0)
