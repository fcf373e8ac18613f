"""The atmosphere and its precomputed scattering tables (the bake).

``spec`` (presets: planet and constituents), ``density`` (ρ(h) profiles), ``parametrisation``
(Bruneton's table layout: forward and inverse maps, the sun's visibility), ``precompute``
(optical length = transmittance, single scattering), ``multiple_scattering`` (orders ≥ 2,
ground irradiance, Hillaire's approximation), ``settings`` (quality tiers), ``bake`` (the
stages, their cache, the bundle). Imports :mod:`mie_core.optics`, :mod:`mie_core.color`,
:mod:`mie_core.lut` and :mod:`mie_core.ops`.
"""
