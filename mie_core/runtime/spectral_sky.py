"""Spectral run-time functions from the bake's stage arrays (no RGB conversion): sky
radiance, transmittance, sun and sky irradiance at a point, radiance to a point.

These are the reference values of the ``sky`` command. The world shader uses the RGB
tables of the bundle instead (:mod:`mie_core.runtime.evaluate`); both read the same stages.

Units: radiance W·m⁻²·sr⁻¹·nm⁻¹, irradiance W·m⁻²·nm⁻¹ on a horizontal surface, lengths m.
"""
from __future__ import annotations

import numpy as np

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere import multiple_scattering as ms
from mie_core.atmosphere.bake import compute_stages, fine_multiple_scattering
from mie_core.lut.texture import sample_4d_log_cubic, sample_bilinear


class SpectralSky:
    """The run-time functions of one bake, evaluated per wavelength.

    Parameters
    ----------
    spec : AtmosphereSpec
        The atmosphere to bake.
    settings : Settings
        How to bake it (the stages are computed, or loaded from ``cache_dir``).
    cache_dir : str or Path, optional
        The stage cache.
    progress : callable, optional
        Progress callback, passed to :func:`mie_core.atmosphere.bake.compute_stages`.
    """

    def __init__(self, spec, settings, cache_dir=None, progress=None):
        self.stages = stages = compute_stages(spec, settings, cache_dir, progress)
        self.atm = atm = stages["atm"]
        self.shape = atm.shape
        combined = stages["single_molecular"]
        multiple = fine_multiple_scattering(stages, settings)
        if multiple is not None:
            _, _, _, nu, _ = ms.resampling_coordinates(self.shape)
            combined = combined + multiple / geo.rayleigh_phase(nu)[..., None]
        self.combined = combined
        self.xyz_weights = stages["xyz_weights"]
        from mie_core.color.spectrum import spectral_to_rgb_weights

        planet = spec.planet
        self.rgb_weights = spectral_to_rgb_weights(atm.wavelengths_nm, planet.solar_irradiance,
                                                   planet.sun_distance_au)

    # --- pieces ---------------------------------------------------------------------------
    def _radiance_inside(self, r, mu, mu_s, nu):
        shape = self.shape
        hits = geo.ray_hits_ground(shape, r, mu)
        uvwz = geo.scattering_uvwz(shape, r, mu, mu_s, nu, hits)
        # μ_s and r by the monotone cubic of the log, as the sky view's images are made
        # (:func:`mie_core.runtime.evaluate.lookup_4d`).
        out = sample_4d_log_cubic(self.combined, uvwz) * geo.rayleigh_phase(nu)[..., None]
        for table, optics in zip(self.stages["single_particles"], self.atm.particles):
            out = out + (sample_4d_log_cubic(table, uvwz)
                         * np.moveaxis(optics.phase_at(nu), 0, -1))
        return out

    def _enter(self, r, mu, mu_s, nu):
        """Move observers above the atmosphere to where their rays enter it."""
        R1 = self.shape.top_radius
        r_mu = r * mu
        disc = r_mu * r_mu - r * r + R1 * R1
        d_in = np.maximum(-r_mu - np.sqrt(np.maximum(disc, 0.0)), 0.0)
        outside = r > R1
        visible = np.where(outside, (disc >= 0) & (-r_mu - np.sqrt(np.maximum(disc, 0)) >= 0), True)
        mu2 = np.where(outside, np.clip((r_mu + d_in) / R1, -1, 1), mu)
        mu_s2 = np.where(outside, np.clip((r * mu_s + d_in * nu) / R1, -1, 1), mu_s)
        return np.where(outside, R1, r), mu2, mu_s2, visible

    def sky_radiance(self, r, mu, mu_s, nu):
        """Spectral radiance along view rays, without the sun's disc.

        For rays that hit the ground, the light scattered between the observer and the
        ground only.

        Parameters
        ----------
        r : array_like
            Radius of the observer [m] (above the atmosphere: moved to where the ray enters).
        mu, mu_s, nu : array_like
            Cosines of the view zenith angle, of the sun zenith angle and of the angle
            between view and sun, broadcast with ``r``.

        Returns
        -------
        ndarray, shape (..., L)
            Radiance [W·m⁻²·sr⁻¹·nm⁻¹].
        """
        r, mu, mu_s, nu = np.broadcast_arrays(*(np.asarray(a, float) for a in (r, mu, mu_s, nu)))
        r2, mu2, mu_s2, visible = self._enter(r, mu, mu_s, nu)
        return self._radiance_inside(r2, mu2, mu_s2, nu) * visible[..., None]

    def transmittance(self, r, mu):
        """Transmittance along view rays to the top of the atmosphere.

        Parameters
        ----------
        r : array_like
            Radius of the observer [m].
        mu : array_like
            Cosine of the view zenith angle.

        Returns
        -------
        ndarray, shape (..., L)
            Transmittance (dimensionless); 0 for rays that hit the ground, 1 for rays from
            space that miss the atmosphere.
        """
        r, mu = np.broadcast_arrays(np.asarray(r, float), np.asarray(mu, float))
        r2, mu2, _, visible = self._enter(r, mu, mu, np.ones_like(mu))
        t = ms.transmittance_to_top(self.atm, self.stages["optical_length"], r2, mu2)
        open_sky = geo.ray_hits_ground(self.shape, r2, mu2) < 0.5
        t = np.where(open_sky[..., None], t, 0.0)
        return np.where(visible[..., None], t, 1.0)

    def sun_irradiance(self, r, mu_s):
        """Direct solar irradiance on a horizontal surface at radius r.

        Parameters
        ----------
        r : array_like
            Radius [m] (clamped to the top of the atmosphere).
        mu_s : array_like
            Cosine of the sun zenith angle.

        Returns
        -------
        ndarray, shape (..., L)
            Irradiance [W·m⁻²·nm⁻¹].
        """
        r = np.minimum(np.asarray(r, float), self.shape.top_radius)
        return ms.direct_irradiance(self.atm, self.stages["optical_length"], r, np.asarray(mu_s, float))

    def sky_irradiance(self, r, mu_s):
        """Irradiance from the sky (all orders but the last) on a horizontal surface at
        radius r (Bruneton's GetSkyIrradiance).

        Parameters
        ----------
        r : array_like
            Radius [m] (clamped to the top of the atmosphere).
        mu_s : array_like
            Cosine of the sun zenith angle.

        Returns
        -------
        ndarray, shape (..., L)
            Irradiance [W·m⁻²·nm⁻¹].
        """
        r = np.minimum(np.asarray(r, float), self.shape.top_radius)
        u, v = geo.irradiance_uv(self.shape, r, np.asarray(mu_s, float))
        return sample_bilinear(self.stages["irradiance"], u, v)

    def radiance_to_point(self, r, mu, mu_s, nu, d):
        """In-scattered radiance between the observer and a point at distance d [m] along
        the view ray, and the transmittance to it (Bruneton's GetSkyRadianceToPoint: the
        difference of two table lookups).

        Parameters
        ----------
        r : array_like
            Radius of the observer [m].
        mu, mu_s, nu : array_like
            Cosines of the view zenith angle, of the sun zenith angle and of the angle
            between view and sun.
        d : array_like
            Distance to the point [m].

        Returns
        -------
        radiance : ndarray, shape (..., L)
            In-scattered radiance [W·m⁻²·sr⁻¹·nm⁻¹].
        transmittance : ndarray, shape (..., L)
            Transmittance to the point (dimensionless).
        """
        r, mu, mu_s, nu, d = np.broadcast_arrays(*(np.asarray(a, float) for a in (r, mu, mu_s, nu, d)))
        shape = self.shape
        r_p = np.clip(np.sqrt(d * d + 2 * r * mu * d + r * r), shape.bottom_radius, shape.top_radius)
        mu_p = np.clip((r * mu + d) / r_p, -1, 1)
        mu_s_p = np.clip((r * mu_s + d * nu) / r_p, -1, 1)
        hits = geo.ray_hits_ground(shape, r, mu) > 0.5
        ol = self.stages["optical_length"]
        t_top = ms.transmittance_to_top(self.atm, ol, r, mu)
        t_top_p = ms.transmittance_to_top(self.atm, ol, r_p, mu_p)
        t_sky = np.minimum(t_top / np.maximum(t_top_p, 1e-30), 1.0)
        t_gnd = ms.transmittance_to_ground(self.atm, ol, r, mu, d)
        t = np.where(hits[..., None], t_gnd, t_sky)
        l0 = self._radiance_inside(r, mu, mu_s, nu)
        lp = self._radiance_inside(r_p, mu_p, mu_s_p, nu)
        return np.maximum(l0 - t * lp, 0.0), t

    def rgb(self, radiance):
        """Blender RGB of spectral radiance.

        Parameters
        ----------
        radiance : ndarray, shape (..., L)
            Spectral radiance [W·m⁻²·sr⁻¹·nm⁻¹] (last axis wavelengths).

        Returns
        -------
        ndarray, shape (..., 3)
            Blender RGB.
        """
        return radiance @ self.rgb_weights.T

    def luminance(self, radiance):
        """Luminance [cd/m²] of spectral radiance.

        Parameters
        ----------
        radiance : ndarray, shape (..., L)
            Spectral radiance [W·m⁻²·sr⁻¹·nm⁻¹].

        Returns
        -------
        ndarray, shape (...)
            Luminance [cd/m²].
        """
        return radiance @ self.xyz_weights[1]
