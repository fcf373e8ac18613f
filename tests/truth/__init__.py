"""An independent truth for the sky: direct single-scattering quadrature, Monte Carlo path
tracing for all orders and a deterministic second-order quadrature.

Nothing here uses the project's precompute (tables, geometry, bake, evaluation). The only
shared input is the description of the atmosphere (radii, albedo, per-constituent β and
phase tables, density profiles), which :mod:`tests.truth.atmosphere` takes from the
project's optics layer; that module is the only one that imports ``mie_core``.

Conventions: lengths in metres, β in 1/m, phase functions in 1/sr (∫P dΩ = 1), solar
irradiance E_sun in W·m⁻²·nm⁻¹ (spectrum at the planet's distance, on a surface normal to
the beam), radiance in W·m⁻²·sr⁻¹·nm⁻¹. The sun is a point source at infinity (its disc
is not resolved: sun direction = disc centre); no refraction; spherical shell geometry.

Directions: the observer stands at (0, 0, R0 + h); the sun direction is
s = (sin θs, 0, cos θs); a view direction with zenith θv and azimuth φ relative to the sun
is v = (sin θv cos φ, sin θv sin φ, cos θv), so ν = cos(scattering angle) = v·s.
"""
