"""Multiple scattering and ground irradiance: Bruneton's iteration over scattering orders.

For each order n ≥ 2 (Bruneton & Neyret 2008, Sec. 4; Bruneton 2017, "Multiple
scattering"):

1. the *scattering density* J_n(r, μ, μ_s, ν) = Σ_c β_sca,c ρ_c(r) ∫ P_c(ω·ω') L_{n−1}(ω') dω',
   where L_{n−1} is the radiance of order n−1 arriving from ω' (for n = 2 the single
   scattering with its phase functions) plus, for directions that hit the ground, the light
   the ground reflects (albedo/π × irradiance of order n−2 there);
2. the *indirect irradiance* ΔE_{n−1}(r, μ_s) = ∫_{up} L_{n−1}(ω) ω_z dω;
3. the *radiance* ΔS_n(r, μ, μ_s, ν) = ∫ T(x, x_s) J_n(x_s) ds along the view ray.

How the work is shared (what makes it fast in numpy):

- Orders ≥ 2 are smooth, so they are computed on a coarser 4D grid of the same
  parametrisation (``settings.multiple_scattering_size``) and interpolated to the full grid
  at the end; the single scattering that renders the sharp detail keeps the full grid.
  Where a layer thinner than that grid's lowest r interval lives (Earth's haze), the
  orders are also computed at the midpoints of the intervals it lives in (:func:`split_intervals`,
  :func:`density_rows`); J has its own r axis in the view-ray integral (``j_r``).
- J is computed by a fixed quadrature centred on the sun (:func:`sun_quadrature`:
  θ'(t) crowded towards the sun at even t nodes, even azimuths ψ about the sun), where the light of the
  previous order has its aureole. The directions are the same in the sun's frame at every
  point, so the phase-function kernel K_c[λ, p, q] = P_c,λ(ω_p·ω_q) w_q is built once per
  bake; it is invariant under a rotation about the sun, so J at all quadrature directions
  is a circular correlation in ψ, done as small products per azimuthal frequency
  (:func:`phase_kernel_spectra`) for all (r, μ_s) at once. J stays in
  that frame: along the view rays J/σ_s is looked up at (r, μ_s, θ', ψ) (smooth in r
  where J falls like the density; no edge, see :func:`_integrate_density`). Each row of
  K is normalised to sum to 1, so the quadrature
  conserves energy even for phase functions whose forward peak is narrower than the
  quadrature spacing: the unresolved part of the peak stays in its own direction, which is
  what the δ-M method of Wiscombe (1977) does on purpose. The light L_q of a cell is
  its node's, but near the horizon (where it changes much within a cell) the mean over the
  cell's 3 × 3 sub-directions (:data:`CELL_MEAN_NEAR_HORIZON`), and for forward-peaked
  particles those sub-directions' light enters J one by one (a second correlation in ψ,
  :func:`phase_kernel_spectra`).
- All wavelengths go through every step at once (the last array axis).

Units: radiance W·m⁻²·sr⁻¹·nm⁻¹, irradiance W·m⁻²·nm⁻¹, lengths m.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from mie_core.atmosphere import parametrisation as geo
from mie_core.atmosphere.parametrisation import (TableShape, irradiance_coordinates, irradiance_uv,
                                                 scattering_coordinates, sun_visibility)
from mie_core.atmosphere.precompute import AtmosphereOptics
from mie_core.atmosphere.workers import run_chunks
from mie_core.lut.texture import (axis_index, lerp_in_place, sample_4d,
                                  sample_4d_directions, sample_bilinear)
from mie_core.ops import NUMPY


# --- helpers over the optical-length table ---------------------------------------------

def transmittance_to_top(atm: AtmosphereOptics, optical_length, r, mu):
    """T(λ) from (r, μ) to the top of the atmosphere.

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's geometry, spectra and optics.
    optical_length : ndarray
        The transmittance table as optical lengths [m].
    r : array_like
        Radius [m].
    mu : array_like
        Cosine of the view zenith angle [unitless].

    Returns
    -------
    ndarray
        Transmittance [unitless], shape (..., L).
    """
    u, v = geo.transmittance_uv(atm.shape, r, mu)
    return np.exp(-(sample_bilinear(optical_length, u, v) @ atm.beta_ext))


def transmittance_to_ground(atm: AtmosphereOptics, optical_length, r, mu, d):
    """T(λ) from (r, μ) over the distance d to the ground.

    Bruneton's GetTransmittance for rays that hit the ground: the reversed ray's optical
    length difference.

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's geometry, spectra and optics.
    optical_length : ndarray
        The transmittance table as optical lengths [m].
    r : array_like
        Radius [m].
    mu : array_like
        Cosine of the view zenith angle [unitless].
    d : array_like
        Distance to the ground [m].

    Returns
    -------
    ndarray
        Transmittance [unitless], shape (..., L).
    """
    shape = atm.shape
    r_d = np.clip(np.sqrt(d * d + 2.0 * r * mu * d + r * r), shape.bottom_radius, shape.top_radius)
    mu_d = np.clip(NUMPY.div(r * mu + d, r_d), -1.0, 1.0)
    u1, v1 = geo.transmittance_uv(shape, r_d, -mu_d)
    u0, v0 = geo.transmittance_uv(shape, r, -mu)
    ell = np.maximum(sample_bilinear(optical_length, u1, v1) - sample_bilinear(optical_length, u0, v0), 0.0)
    return np.exp(-(ell @ atm.beta_ext))


def direct_irradiance(atm: AtmosphereOptics, optical_length, r, mu_s):
    """Direct solar irradiance on a horizontal surface at radius r.

    With the fraction of the sun's disc above the horizon (Bruneton's
    ComputeDirectIrradiance).

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's geometry, spectra and optics.
    optical_length : ndarray
        The transmittance table as optical lengths [m].
    r : array_like
        Radius [m].
    mu_s : array_like
        Cosine of the sun zenith angle [unitless].

    Returns
    -------
    ndarray
        Irradiance [W·m⁻²·nm⁻¹], shape (..., L).
    """
    alpha = atm.spec.planet.sun_angular_radius
    mu_s = np.asarray(mu_s, float)
    avg_cos = np.where(mu_s < -alpha, 0.0, np.where(mu_s > alpha, mu_s,
                                                    (mu_s + alpha) ** 2 / (4.0 * alpha)))
    return atm.solar * transmittance_to_top(atm, optical_length, r, mu_s) * avg_cos[..., None]


# --- quadrature ---------------------------------------------------------------------------

@dataclass(frozen=True)
class SphereQuadrature:
    """Directions ω_q = (sinθ cos φ, sinθ sin φ, μ) with weights w_q [sr] summing to 4π.

    Attributes
    ----------
    mu : ndarray
        Cosine μ of each direction's polar angle θ, (Q,).
    phi : ndarray
        Azimuth φ of each direction [rad], (Q,).
    weight : ndarray
        Weight w_q of each direction [sr], (Q,).
    """

    mu: np.ndarray
    phi: np.ndarray
    weight: np.ndarray

    @property
    def vectors(self) -> np.ndarray:
        s = np.sqrt(1.0 - self.mu ** 2)
        return np.stack([s * np.cos(self.phi), s * np.sin(self.phi), self.mu], axis=-1)


def sphere_quadrature(n_mu: int, n_phi: int, hemisphere: bool = False) -> SphereQuadrature:
    """Gauss-Legendre in μ times ``n_phi`` even azimuths (midpoints), flattened.

    μ over [−1, 1], or [0, 1] for the upper hemisphere.

    Parameters
    ----------
    n_mu : int
        Number of Gauss-Legendre nodes in μ.
    n_phi : int
        Number of azimuths.
    hemisphere : bool, optional
        The upper hemisphere only (μ in [0, 1]).

    Returns
    -------
    SphereQuadrature
        The n_mu · n_phi directions and weights [sr].
    """
    x, w = np.polynomial.legendre.leggauss(n_mu)
    if hemisphere:
        x, w = 0.5 * (x + 1.0), 0.5 * w
    phi = (np.arange(n_phi) + 0.5) * (2.0 * np.pi / n_phi)
    mu2, phi2 = np.meshgrid(x, phi, indexing="ij")
    w2 = np.broadcast_to(w[:, None] * (2.0 * np.pi / n_phi), mu2.shape)
    return SphereQuadrature(mu2.ravel(), phi2.ravel(), w2.ravel().copy())


#: Share of :func:`sun_quadrature`'s t nodes on the sun's side of the θ' mapping
#: (:func:`theta_of_t`): θ' = π t²/a there, mirrored near the antisolar point.
SUN_SIDE_SHARE = 0.8


def theta_of_t(t):
    """θ' [rad] (angle from the sun) of :func:`sun_quadrature`'s coordinate t in [0, 1].

    Two quadratics meeting with one slope at t = a (:data:`SUN_SIDE_SHARE`): θ' = π t²/a
    below, π (1 − (1 − t)²/(1 − a)) above (a = 0.8: θ' = 0.8π = 144° there). Even nodes in t
    then crowd quadratically towards the sun, where the light of forward-peaked particles
    has its aureole, and towards the antisolar point, and are even in between, where the
    horizon crosses the sun's frame. Why not θ' = π t² with Gauss-Legendre nodes (the first
    layout): Gauss-Legendre nodes lie π/2 times farther apart in the middle than even ones,
    and there, across the horizon's kink, the truth's own J (the order-2 quadrature's
    scattering density, Mars dust, sun 30° high, ground) interpolated from its values at
    the 24 nodes erred by up to 3.9 % (1.1 % now), 2.5° above the horizon −2.9 % (−0.3 %);
    without the mirrored end, even nodes leave the antisolar 15° to one node (Earth haze,
    sun 10°: 13.7 %; now 1.5 %, Gauss-Legendre 1.3 %).
    """
    t = np.asarray(t, float)
    a = SUN_SIDE_SHARE
    return np.pi * np.where(t < a, t * t / a, 1.0 - (1.0 - t) ** 2 / (1.0 - a))


def t_of_theta(theta):
    """The inverse of :func:`theta_of_t`: t in [0, 1] of θ' [rad] in [0, π]."""
    x = np.clip(np.asarray(theta, float) / np.pi, 0.0, 1.0)
    a = SUN_SIDE_SHARE
    return np.where(x < a, np.sqrt(a * x), 1.0 - np.sqrt((1.0 - a) * (1.0 - x)))


def _dtheta_dt(t):
    """dθ'/dt of :func:`theta_of_t` [rad]."""
    t = np.asarray(t, float)
    a = SUN_SIDE_SHARE
    return 2.0 * np.pi * np.where(t < a, t / a, (1.0 - t) / (1.0 - a))


def _sun_t_nodes(n_theta: int):
    """The t nodes of :func:`sun_quadrature`, the midpoints of ``n_theta`` even cells of
    [0, 1], and the cells' edges."""
    edges = np.arange(n_theta + 1) / n_theta
    return 0.5 * (edges[1:] + edges[:-1]), edges


def sun_quadrature(n_theta: int, n_psi: int) -> SphereQuadrature:
    """Directions around the sun: θ'(t) at even t nodes, times even azimuths ψ.

    θ' (angle from the sun) = :func:`theta_of_t` at the midpoints of ``n_theta`` even cells
    of t in [0, 1], times ``n_psi`` even azimuths ψ about the sun (midpoints), flattened. In
    this frame ``mu`` holds cos θ' and ``phi`` holds ψ; each weight [sr] is its cell's solid
    angle (bounded by the t cell's edges and ±Δψ/2), so they sum to 4π exactly and match
    the cells the kernels average over (:func:`_sun_cell_subsamples`).

    Why around the sun: the light of order n − 1 (the single scattering above all) of
    forward-peaked particles has a sharp aureole centred on the sun, a few degrees wide for
    Martian dust; a quadrature in the local vertical frame samples it with nodes ~5° apart
    and misses it by tens of per cent. Crowding the nodes towards the sun (dΩ = sin θ' ·
    2πt dt dψ) resolves it, and J interpolated in (θ', ψ) keeps its sharp shape too.

    Parameters
    ----------
    n_theta : int
        Number of Gauss-Legendre nodes in t.
    n_psi : int
        Number of azimuths ψ about the sun.

    Returns
    -------
    SphereQuadrature
        The n_theta · n_psi directions (cos θ', ψ) and weights [sr].
    """
    t, edges = _sun_t_nodes(n_theta)
    theta = theta_of_t(t)
    band = -np.diff(np.cos(theta_of_t(edges)))                 # ∫ sin θ' dθ' over each cell
    psi = (np.arange(n_psi) + 0.5) * (2.0 * np.pi / n_psi)
    th2, psi2 = np.meshgrid(theta, psi, indexing="ij")
    w2 = np.broadcast_to(band[:, None] * (2.0 * np.pi / n_psi), th2.shape)
    return SphereQuadrature(np.cos(th2).ravel(), psi2.ravel(), w2.ravel().copy())


def _sun_cell_subsamples(n_theta: int, n_psi: int, sub: int = 3):
    """``sub`` × ``sub`` sub-directions inside each cell of :func:`sun_quadrature` (bounded by
    its t cell's edges and by ±Δψ/2) and their solid-angle weights normalised
    per cell: (Q, sub², 3) vectors, (Q, sub²) weights."""
    _, edges = _sun_t_nodes(n_theta)
    frac = (np.arange(sub) + 0.5) / sub
    t_sub = edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * frac            # (M, sub)
    th_sub = theta_of_t(t_sub)
    area = np.sin(th_sub) * _dtheta_dt(t_sub)                                       # dΩ ∝ sin θ' dθ'/dt dt
    area = area / area.sum(axis=1, keepdims=True)
    dpsi = 2.0 * np.pi / n_psi
    psi = (np.arange(n_psi) + 0.5) * dpsi
    psi_sub = psi[:, None] + (frac - 0.5) * dpsi                                    # (F, sub)
    th = np.broadcast_to(th_sub[:, None, :, None], (n_theta, n_psi, sub, sub))
    ps = np.broadcast_to(psi_sub[None, :, None, :], (n_theta, n_psi, sub, sub))
    vec = np.stack([np.sin(th) * np.cos(ps), np.sin(th) * np.sin(ps), np.cos(th)], axis=-1)
    wts = np.broadcast_to(area[:, None, :, None] / sub, (n_theta, n_psi, sub, sub))
    return vec.reshape(n_theta * n_psi, sub * sub, 3), wts.reshape(n_theta * n_psi, sub * sub)


def sun_frame_directions(quad: SphereQuadrature, mu_s):
    """(μ, ν) in the local vertical frame of the directions of :func:`sun_quadrature`.

    The sun-frame axes are the sun s, e1 = the horizontal-ward unit vector in the sun's
    vertical plane (away from the zenith) and e2 = s × e1; μ = cos θ' μ_s − sin θ' cos ψ
    sin θ_s.

    Parameters
    ----------
    quad : SphereQuadrature
        Directions of :func:`sun_quadrature`.
    mu_s : array_like
        Zenith cosines of the suns, (S,).

    Returns
    -------
    mu, nu : ndarray
        View-zenith and view–sun cosines [unitless], each (S, Q).
    """
    mu_s = np.asarray(mu_s, float)[:, None]
    sin_s = np.sqrt(np.maximum(1.0 - mu_s * mu_s, 0.0))
    sin_t = np.sqrt(np.maximum(1.0 - quad.mu * quad.mu, 0.0))[None, :]
    mu = quad.mu[None, :] * mu_s - sin_t * np.cos(quad.phi)[None, :] * sin_s
    return np.clip(mu, -1.0, 1.0), np.broadcast_to(quad.mu[None, :], mu.shape)


#: A constituent's J takes the near-horizon cells' sub-directions one by one
#: (:func:`phase_kernel_spectra`) where its phase function at 0° is more than this times its
#: value at 90°.
SUB_CORRECTION_PEAK = 4.0


def phase_kernel_spectra(atm: AtmosphereOptics, directions, cells) -> tuple:
    """The phase kernels of J, as spectra in the azimuth ψ about the sun.

    K_c[λ, p, q] is the share of the light scattered towards ω_p that comes from the cell
    of ω_q: the phase function *averaged over the quadrature cell* of ω_q (its 3 × 3
    sub-directions) times its solid angle, each row normalised to sum to 1 (see the module
    doc). Averaging over the cell, instead of sampling at its centre, gives a forward peak
    narrower than a cell its true weight whatever the quadrature's resolution.

    The quadrature and its cells (:func:`sun_quadrature`) are invariant under a rotation
    about the sun by one azimuth step, so for p = (a, j) and q = (b, k) (θ' nodes a, b; ψ
    indices j, k, mod n_ψ) K[(a, j), (b, k)] = B[a, b, k − j], with B the rows of the
    first azimuth: J is a circular correlation in ψ, J[a, j] = Σ_b Σ_c B[a, b, c]
    L[b, j + c], and per frequency m of the discrete Fourier transform in ψ a small
    product, Ĵ[a, m] = Σ_b conj(B̂[a, b, m]) L̂[b, m] (n_ψ/2 + 1 products of n_t × n_t
    matrices instead of one of Q × Q: the full kernel was 80 MB for a spectral constituent
    at the production tier's Q = 1152, and its product 23 ms of each (r, order)'s J).

    The same for the kernel's rows *before* the sum over a cell's sub-directions s,
    B[a, b, c, s] (rotation-invariant too): J's correction for the cells whose light varies
    much within them (the near-horizon cells, :data:`CELL_MEAN_NEAR_HORIZON`), Σ_{b,s}
    conj(B̂[a, b, m, s]) δL̂[b, m, s] with δL the sub-directions' light minus the cell's mean
    — the sub-directions' own light under the phase function, where the cell's mean alone
    at its node smeared the horizon's step over the cell (13.6° in θ' at production).

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere's optics (phase functions on the bake's θ grid).
    directions : (int, int)
        (n_t, n_ψ) of :func:`sun_quadrature`.
    cells : (ndarray, ndarray)
        Sub-sample vectors (Q, sub², 3) and weights (Q, sub²) of each cell
        (:func:`_sun_cell_subsamples`).

    Returns
    -------
    spectra : list
        conj(B̂) per constituent, complex128 (n_ψ//2 + 1, L, n_t, n_t) — (…, 1, n_t, n_t)
        where its phase function is the same at every wavelength (molecules, a fixed-g
        Henyey-Greenstein) — or None where it does not scatter (ozone).
    sub_spectra : list
        conj(B̂[a, b, m, s]) per constituent as its real and imaginary parts, float32
        (n_ψ//2 + 1, L, n_t, n_t · n_sub) each, for forward-peaked ones
        (:data:`SUB_CORRECTION_PEAK`), else None.
    """
    n_t, n_psi = directions
    quad = sun_quadrature(n_t, n_psi)
    vec = quad.vectors
    sub, sub_w = cells
    sub_w = sub_w.astype(np.float32)
    n_q = vec.shape[0]
    n_grid = atm.optics[0].theta.size  # every constituent shares the bake's θ grid
    tables = [None if not np.any(o.beta_sca > 0) else
              (o.phase[:1] if np.allclose(o.phase, o.phase[:1]) else o.phase).astype(np.float32)
              for o in atm.optics]
    # Forward-peaked: the phase function at 0° more than SUB_CORRECTION_PEAK times its value
    # at 90° at some wavelength (haze, dust; not the molecules' Rayleigh phase, ratio 2).
    peaked = [t is not None and bool(np.any(t[:, 0] > SUB_CORRECTION_PEAK * t[:, (n_grid - 1) // 2]))
              for t in tables]
    first = np.arange(0, n_q, n_psi)                                 # the rows (a, 0)
    n_sub = sub.shape[1]
    base = [None if t is None else np.zeros((t.shape[0], n_t, n_q, n_sub), np.float32)
            for t in tables]
    rows = max(1, 2_000_000 // (n_q * n_sub))
    for i in range(0, n_t, rows):
        # Where each (p, sub-sample of q) angle falls on the θ grid: shared by all constituents.
        cos = np.clip(np.einsum("pk,qsk->pqs", vec[first[i:i + rows]], sub), -1.0, 1.0)
        t = np.arccos(cos) * ((n_grid - 1) / np.pi)
        i0 = np.minimum(t.astype(np.intp), n_grid - 2)
        w = (t - i0).astype(np.float32)
        for c, table in enumerate(tables):
            if table is None:
                continue
            p = np.take(table, i0, axis=1) * (1 - w) + np.take(table, i0 + 1, axis=1) * w
            base[c][:, i:i + rows] = p * sub_w * quad.weight[None, None, :, None]
    spectra, sub_spectra = [], []
    for b_c, peaked_c in zip(base, peaked):
        if b_c is None:
            spectra.append(None)
            sub_spectra.append(None)
            continue
        b_c = b_c.astype(np.float64)
        norm = b_c.sum(axis=(-1, -2))[..., None, None]
        np.divide(b_c, norm, out=b_c, where=norm > 0)
        b5 = b_c.reshape(b_c.shape[0], n_t, n_t, n_psi, n_sub)
        hat = np.fft.rfft(b5.sum(axis=-1), axis=-1)  # (L, a, b, m)
        spectra.append(np.ascontiguousarray(np.conj(hat).transpose(3, 0, 1, 2)))
        if not peaked_c:
            sub_spectra.append(None)
            continue
        hs = np.conj(np.fft.rfft(b5, axis=3)).transpose(3, 0, 1, 2, 4).reshape(
            n_psi // 2 + 1, b5.shape[0], n_t, n_t * n_sub)               # (m, L, a, (b, s))
        sub_spectra.append((np.ascontiguousarray(hs.real, np.float32),
                            np.ascontiguousarray(hs.imag, np.float32)))
    return spectra, sub_spectra


# --- radiance of an order at arbitrary rays ----------------------------------------------

@dataclass
class OrderTables:
    """What the radiance of one order is looked up from (on the coarse grid).

    Attributes
    ----------
    shape : TableShape
        The coarse grid's shape.
    order : int
        The scattering order.
    single_molecular : ndarray or None
        Order 1: molecular single scattering per unit phase function.
    single_particles : tuple of ndarray
        Order 1: each particle constituent's single scattering per unit phase function.
    particle_optics : tuple of ConstituentOptics
        Order 1: the particles' optics (their phase functions).
    delta_scattering : ndarray or None
        Order ≥ 2: radiance.
    """

    shape: TableShape
    order: int
    single_molecular: np.ndarray | None = None   # order 1: per unit phase function
    single_particles: tuple = ()
    particle_optics: tuple = ()
    delta_scattering: np.ndarray | None = None    # order ≥ 2: radiance


def order_radiance(t: OrderTables, r, mu, mu_s, nu):
    """Radiance of order ``t.order`` arriving along rays (r, μ, μ_s, ν).

    Parameters
    ----------
    t : OrderTables
        The order's tables.
    r : array_like
        Radius [m].
    mu, mu_s, nu : array_like
        Cosines of the view zenith, sun zenith and view–sun angles [unitless].

    Returns
    -------
    ndarray
        Radiance [W·m⁻²·sr⁻¹·nm⁻¹], shape (..., L).
    """
    ground = geo.ray_hits_ground(t.shape, r, mu)
    return _radiance(t, geo.scattering_uvwz(t.shape, r, mu, mu_s, nu, ground), nu, sample_4d)


def _radiance(t: OrderTables, uvwz, nu, sample):
    """The order's radiance from its tables by ``sample`` at coordinates ``uvwz`` (order 1:
    each table times its phase function at ν)."""
    if t.order >= 2:
        return sample(t.delta_scattering, uvwz)
    out = sample(t.single_molecular, uvwz) * geo.rayleigh_phase(nu)[..., None]
    for table, optics in zip(t.single_particles, t.particle_optics):
        out = out + sample(table, uvwz) * np.moveaxis(optics.phase_at(nu), 0, -1)
    return out


def order_radiance_directions(t: OrderTables, r, mu_s, mu, nu):
    """:func:`order_radiance` at Q directions (μ, ν) from each of P points (r, μ_s).

    With :func:`~mie_core.lut.texture.sample_4d_directions`: the same values, a quarter of
    the gathers (J's incident light and the irradiance integral look the order up this way).

    Parameters
    ----------
    t : OrderTables
        The order's tables.
    r, mu_s : array_like
        Radius [m] and sun zenith cosine [unitless] of each point, (P,).
    mu, nu : array_like
        View zenith and view–sun cosines [unitless] of each direction, (P, Q).

    Returns
    -------
    ndarray
        Radiance [W·m⁻²·sr⁻¹·nm⁻¹], shape (P, Q, L).
    """
    r = np.asarray(r, float)[:, None]
    mu_s = np.asarray(mu_s, float)[:, None]
    ground = geo.ray_hits_ground(t.shape, r, mu)
    return _radiance(t, geo.scattering_uvwz(t.shape, r, mu, mu_s, nu, ground), nu,
                     sample_4d_directions)


# --- the iteration -----------------------------------------------------------------------

@dataclass
class MultipleScatteringResult:
    """Sum of the orders ≥ 2 (coarse 4D grid), indirect ground irradiance and diagnostics.

    Attributes
    ----------
    shape : TableShape
        The shape of ``scattering``: :func:`result_shape`.
    scattering : ndarray
        (n_r, n_μ, n_μs, n_ν, L) radiance of orders 2..N on :func:`result_shape` (the coarse
        grid with the full grid's r and ν axes).
    irradiance : ndarray
        (n_r, n_μs, L) indirect irradiance of orders 1..N−1 on the irradiance grid.
    order_energy : list
        The mean radiance added by each order n ≥ 2 (all wavelengths); the last order's is
        estimated from the ratio of its J to the previous order's (its own radiance is not
        computed: nothing needs it).
    orders : int
        The last order computed.
    """

    shape: TableShape
    scattering: np.ndarray
    irradiance: np.ndarray
    order_energy: list
    orders: int


#: Largest ratio of successive orders the geometric tail assumes, per texel (its sum is
#: then 0.54× the last order): see :func:`compute_multiple_scattering`.
MAX_TAIL_RATIO = 0.35
THICK_RATIO = 0.5              # a whole-grid order ratio above this: optically thick
MAX_GLOBAL_TAIL_RATIO = 0.95   # the cap's largest value there (a tail of 19 times the last order)
MAX_THICK_ORDERS = 12          # orders computed at most where the atmosphere is optically thick


def _tail_cap(global_ratio):
    """The geometric tail's cap per wavelength: MAX_TAIL_RATIO, or in an optically thick
    atmosphere (a whole-grid ratio above THICK_RATIO at some wavelength) that ratio."""
    if np.max(global_ratio) <= THICK_RATIO:
        return MAX_TAIL_RATIO
    return np.clip(global_ratio, MAX_TAIL_RATIO, MAX_GLOBAL_TAIL_RATIO)


def _still_thickening(j_mean) -> bool:
    """Whether the orders' whole-grid ratio (:func:`_global_ratio` of the last two entries
    of ``j_mean``, each order's J) is above THICK_RATIO at some wavelength where it is
    still growing from the previous pair's (any ratio above it when there is no previous
    pair).

    Earth's 360 nm, the production tier's bluest wavelength, has ratios just above 0.5
    (0.506, 0.503, 0.500 over orders 4–6, earth-haze; earth-bruneton 0.531, 0.523, 0.520):
    falling, the tail's geometric series fits them, and the sixth order it used to add
    cost ~3 s of a 25 s bake for a wavelength that hardly shows (CIE z̄ at 360 nm is 0.4 %
    of its peak). A dust storm's rise (red 0.73, 0.78, 0.81, … 0.85 at the tenth) does not
    fit a tail from the fifth."""
    now = _global_ratio(j_mean[-1], j_mean[-2])
    before = _global_ratio(j_mean[-2], j_mean[-3]) if len(j_mean) >= 3 else np.zeros_like(now)
    return bool(np.any((now > THICK_RATIO) & (now > before)))


def _global_ratio(last, prev):
    """The ratio of two orders' sums over the whole grid, per wavelength (last axis)."""
    axes = tuple(range(last.ndim - 1))
    return (np.sum(last, axis=axes, dtype=np.float64)
            / np.maximum(np.sum(prev, axis=axes, dtype=np.float64), 1e-300))


def compute_multiple_scattering(atm: AtmosphereOptics, optical_length, single_coarse,
                                settings, luminance_weights=None, progress=None):
    """Iterate scattering orders 2..``settings.orders`` on the coarse grid, then add the
    orders beyond as a geometric tail (``settings.geometric_tail``).

    Parameters
    ----------
    atm : AtmosphereOptics
        Whose ``shape`` is the coarse grid (``settings.multiple_scattering_size``).
    optical_length : ndarray
        The transmittance table as optical lengths.
    single_coarse : (ndarray, list)
        :func:`mie_core.atmosphere.precompute.compute_single_scattering` on the coarse grid.
    settings : BakeSettings
    luminance_weights : ndarray (L,), optional
        ȳ weights for the early stop (``settings.order_threshold``); without them the mean
        over wavelengths is used.
    progress : callable(fraction), optional
    """
    shape = atm.shape
    R0 = shape.bottom_radius
    albedo = atm.spec.planet.ground_albedo
    n_lambda = atm.wavelengths_nm.size
    lum = np.full(n_lambda, 1.0 / n_lambda) if luminance_weights is None else luminance_weights
    prev = OrderTables(shape, 1, single_coarse[0], tuple(single_coarse[1]), atm.particles)

    r4, mu4, mu_s4, nu4, ground4 = scattering_coordinates(shape)
    # J and each order's radiance at the coarse grid's r rows ``rows`` (all but where the
    # lowest intervals are split: density_rows); the rows between are blended (_fill_rows).
    n_r = shape.scattering[0]
    rows = density_rows(atm, settings)
    j_r = r4[rows, 0, 0, 0].copy()
    n_j = j_r.size
    coarse_rows = tuple(a[rows] for a in (r4, mu4, mu_s4, nu4, ground4))
    mu_s_axis = mu_s4[0, 0, :, 0]                                          # (S,)
    # J is gathered and interpolated on a quadrature centred on the sun (see
    # :func:`sun_quadrature`), and the irradiance integrated on the same directions.
    quad = sun_quadrature(*settings.directions)
    n_t, n_psi = settings.directions
    n_half = n_psi // 2 + n_psi % 2          # J is even in ψ: kept at ψ ∈ [0, π] only
    t_nodes, _ = _sun_t_nodes(n_t)
    cell_vec, cell_w = _sun_cell_subsamples(*settings.directions)
    spectra, sub_spectra = phase_kernel_spectra(atm, settings.directions, (cell_vec, cell_w))
    # The DFT over ψ of the near cells' deviations (below) as one float32 product: numpy's
    # rfft works in float64 and on a strided axis.
    n_freq = n_psi // 2 + 1
    ang = 2.0 * np.pi * np.outer(np.arange(n_freq), np.arange(n_psi)) / n_psi
    dft = np.concatenate([np.cos(ang), -np.sin(ang)]).astype(np.float32)
    correct = any(s is not None for s in sub_spectra)
    far_from_sun = (quad.mu < np.cos(CELL_MEAN_FROM_SUN))[None, :]  # cells whose light is a mean
    # The cells' sub-directions as sun-frame directions (cos θ', ψ), for sun_frame_directions.
    cell_dirs = SphereQuadrature(cell_vec[..., 2].ravel(),
                                 np.arctan2(cell_vec[..., 1], cell_vec[..., 0]).ravel(),
                                 cell_w.ravel())
    beta_sca = np.array([o.beta_sca for o in atm.optics])      # (C, L)
    r_irr, mu_s_irr = irradiance_coordinates(shape)
    # An optically thick atmosphere (a dust storm) takes more steps along the view rays:
    # its segments are up to several optical depths thick, and the light each order passed
    # on came out a little low, which compounds over the storm's many orders — against the
    # Monte Carlo's orders, (orders 6–12) / (orders 1–5) at the storm's zenith under a sun
    # 60° high (680 nm) −4.4 % with 24 steps, −2.2 % with 48, −2.1 % with 96 (issue 13).
    thick = optically_thick(atm, settings)
    steps = settings.multiple_scattering_steps * (THICK_STEPS_FACTOR if thick else 1)

    # Irradiance at the ground that the ground reflects into order n: direct for n = 2.
    def ground_irradiance_direct(mu_s_g):
        return direct_irradiance(atm, optical_length, np.full_like(mu_s_g, R0), mu_s_g)

    ground_irradiance = ground_irradiance_direct
    J_total = np.zeros((n_j, mu_s_axis.size, n_t, n_half, n_lambda), np.float32)
    total_e = np.zeros(r_irr.shape + (n_lambda,))
    single_energy = float(np.mean(single_coarse[0] @ lum))
    energies = []
    j_mean = []                  # mean J of each order over directions, (n_j, n_μs, L)
    e_prev = e_last = None       # the last two orders' irradiance, for the tail's ratio
    n_orders = settings.orders
    steps_total = max(n_orders - 1, 1)
    order = 1
    while order < n_orders:
        order += 1
        # 1. scattering density J_n at J's r levels and the coarse μ_s texels.
        J = np.zeros((n_j, mu_s_axis.size, n_t, n_half, n_lambda), np.float32)
        def density(i, prev=prev, ground_irradiance=ground_irradiance):
            # J at the r level i, one per thread (lookups and BLAS release the GIL).
            r = j_r[i]
            mu_q, nu_q = sun_frame_directions(quad, mu_s_axis)             # (S, Q)

            def add_ground(light, mu, mu_s, nu):
                """The ground's reflected light added to the rays (μ, μ_s, ν) that hit it."""
                hits = geo.ray_hits_ground(shape, r, mu) > 0.5
                if albedo > 0 and hits.any():
                    d = geo.distance_to_bottom(shape, r, mu[hits])
                    mu_s_g = np.clip((r * mu_s[hits] + d * nu[hits]) / R0, -1.0, 1.0)
                    light[hits] += (transmittance_to_ground(atm, optical_length,
                                                            np.full(d.shape, r), mu[hits], d)
                                    * ground_irradiance(mu_s_g) * (albedo / np.pi))

            # Near the horizon the light changes much within a cell (the sky brightens
            # towards it, the ground below is darker or brighter), and its node's light
            # missed the cell's mean by −12…+13 % (Earth haze, 6.6 km, sun 30°, against the
            # truth's order 1 over 15 × 15 sub-directions; +4 to +5 % in the cells across the
            # horizon, weighted by their light): those cells take the mean of their 3 × 3
            # sub-directions (within 1.7 %). Not within CELL_MEAN_FROM_SUN of the sun, where
            # the cells are small and the forward-peaked aureole is better served by the node.
            n_s, n_q = mu_q.shape
            mu_sub = sun_frame_directions(cell_dirs, mu_s_axis)[0].reshape(
                n_s, *cell_w.shape)                                              # (S, Q, n)
            mu_h = -np.sqrt(max(1.0 - (R0 / r) ** 2, 0.0))                   # the horizon
            near = (np.abs(mu_sub - mu_h).min(axis=-1) < CELL_MEAN_NEAR_HORIZON) & far_from_sun
            # The near cells of each μ_s, padded to the same count M with its first one (the
            # band holds about the same number of cells at every μ_s), so that the nodes and
            # all the sub-directions are one lookup: each (r, μ_s) slab is filtered once
            # (the lookup's cost per point), not once more per μ_s for the cells.
            count = near.sum(axis=1)
            n_m = int(count.max())
            order_q = np.argsort(~near, axis=1, kind="stable")[:, :n_m]          # near first
            slot = np.arange(order_q.shape[1])[None, :] < count[:, None]         # (S, M)
            q_pad = np.where(slot, order_q, order_q[:, :1])
            n_sub = cell_w.shape[1]
            mu_c = np.take_along_axis(mu_sub, q_pad[..., None], axis=1).reshape(n_s, -1)
            nu_c = cell_vec[q_pad, :, 2].reshape(n_s, -1)                        # (S, M·n)
            mu_all = np.concatenate([mu_q, mu_c], axis=1)
            nu_all = np.concatenate([nu_q, nu_c], axis=1)
            light = order_radiance_directions(prev, np.full(n_s, r), mu_s_axis, mu_all, nu_all)
            add_ground(light, mu_all, np.broadcast_to(mu_s_axis[:, None], mu_all.shape), nu_all)
            incident = light[:, :n_q]
            sub_light = light[:, n_q:].reshape(n_s, n_m, n_sub, n_lambda)
            cell_light = np.einsum("smk,smkl->sml", cell_w[q_pad], sub_light)
            s_near, m_near = np.nonzero(slot)
            incident[s_near, q_pad[s_near, m_near]] = cell_light[s_near, m_near]
            # The near cells' sub-directions, one by one, for the forward-peaked
            # constituents (phase_kernel_spectra's sub_spectra): their light minus the
            # cell's mean, transformed over ψ. The cell's mean alone at
            # its node smeared the horizon's step over the cell, and each order's light near
            # the horizon came out low and fed the next order (earth-haze, 440 nm, antisolar
            # 80°: orders 2–5 −1.9, −4.3, −5.1, −6.6 % against the Monte Carlo's orders).
            # All orders, daytime mean / max: mars-dust 0.64 / 3.67 → 0.56 / 2.59 %,
            # earth-haze 0.25 / 1.18 → 0.23 / 1.10 %.
            d_hat = None
            if correct and s_near.size:
                # (ψ, L, n_t, sub, S): after the DFT over ψ (one float32 product) already the
                # (m, L, (b, s), S) operand of the products, with no transpose.
                dev = np.zeros((n_psi, n_lambda, n_t, n_sub, n_s), np.float32)
                q_b, q_k = np.divmod(q_pad[s_near, m_near], n_psi)
                dev[q_k, :, q_b, :, s_near] = (sub_light[s_near, m_near]
                                               - cell_light[s_near, m_near][:, None, :]
                                               ).transpose(0, 2, 1)
                d_hat = (dft @ dev.reshape(n_psi, -1)).reshape(
                    2, n_freq, n_lambda, n_t * n_sub, n_s)                 # real, imaginary
                del dev
            h = r - R0
            coef = np.array([dens(h) for dens in atm.densities])[:, None] * beta_sca  # (C, L)
            # J at the quadrature directions: Σ_c coef_c(λ) Σ_b conj(B̂_c[a, b, m]) L̂[b, m]
            # per azimuthal frequency m (phase_kernel_spectra), one batched product over
            # (m, λ) per constituent, then back to ψ ∈ [0, π]. In float64: the transform's
            # round-off is relative to a ψ ring's largest value.
            l_hat = np.fft.rfft(incident.reshape(n_s, n_t, n_psi, n_lambda), axis=2)
            l_hat = np.ascontiguousarray(l_hat.transpose(2, 3, 1, 0))       # (m, L, n_t, S)
            j_hat = 0.0
            for c, b_hat in enumerate(spectra):
                if b_hat is not None and np.any(coef[c]):
                    part = np.matmul(b_hat, l_hat)
                    if d_hat is not None and sub_spectra[c] is not None:
                        # conj(B̂) δL̂ in real arithmetic (float32: a correction of a few %)
                        c_re, c_im = sub_spectra[c]
                        part = part + ((c_re @ d_hat[0] - c_im @ d_hat[1])
                                       + 1j * (c_re @ d_hat[1] + c_im @ d_hat[0]))
                    j_hat = j_hat + part * coef[c][None, :, None, None]
            if np.ndim(j_hat):
                J[i] = np.fft.irfft(j_hat, n=n_psi, axis=0)[:n_half].transpose(3, 2, 0, 1)

        run_chunks(density, range(n_j))
        J_total += J
        J_prev, J_last = (None, J) if order == 2 else (J_last, J)
        j_mean.append(J.mean(axis=(2, 3), dtype=np.float64))                # (R, S, L)
        if (order == n_orders and settings.geometric_tail and n_orders < MAX_THICK_ORDERS
                and order > 2 and _still_thickening(j_mean)):
            # Optically thick (a dust storm): each order still a large part of the last
            # one, and the ratio still growing order by order (the storm's red: 0.73, 0.78,
            # 0.81 at the fourth to sixth, 0.85 at the tenth), so a tail from here would be
            # too small. One more order, up to MAX_THICK_ORDERS; thin atmospheres (ratios
            # 0.12–0.36 on Earth and Mars in the visible) stop at the tier's count.
            n_orders += 1
            steps_total += 1
        # 2. indirect irradiance of order n − 1 on the irradiance grid.
        # ΔE = ∫ L max(μ, 0) dω over the sun-centred directions: μ L vanishes at the
        # horizon, so the quadrature needs no node on it, and the aureole is resolved.
        # In chunks of points: the radiance at every direction of every point would be
        # (P, Q, L) — 100 MB and more at the production tier, times the temporaries.
        mu_h, nu_h = sun_frame_directions(quad, mu_s_irr.ravel())          # (P, Q)
        r_p, mu_s_p = r_irr.ravel(), mu_s_irr.ravel()
        delta_e = np.empty((r_p.size, n_lambda))

        def irradiance(ps, prev=prev):
            l_h = order_radiance_directions(prev, r_p[ps], mu_s_p[ps], mu_h[ps], nu_h[ps])
            delta_e[ps] = np.einsum("pq,pql->pl", quad.weight * np.maximum(mu_h[ps], 0.0), l_h)

        run_chunks(irradiance, [slice(p0, p0 + 128) for p0 in range(0, r_p.size, 128)])
        delta_e = delta_e.reshape(mu_s_irr.shape + (n_lambda,))
        total_e += delta_e
        e_prev, e_last = (None, delta_e) if order == 2 else (e_last, delta_e)
        # 3. radiance of order n (the next order's incident light): integrate J along the
        # view rays of the coarse grid. The last order's own radiance feeds no further order
        # and the result integrates the sum of the J once (below), so it is not computed: its
        # energy is the previous order's scaled by the ratio of their J (an estimate, for
        # ``order_energy`` only).
        if order == n_orders and order > 2:
            energies.append(energies[-1] * float(np.sum(j_mean[-1] @ lum))
                            / float(np.sum(j_mean[-2] @ lum)))
            if progress is not None:
                progress(1.0)
            break
        delta_s = _fill_rows(_integrate_density(atm, J, j_r, t_nodes, n_psi, *coarse_rows,
                                                steps, rows=rows),
                             rows, n_r)
        energies.append(float(np.mean(delta_s @ lum)))
        # The next order reflects this order's irradiance at the ground.
        ground_irradiance = _ground_lookup(shape, r_irr, mu_s_irr, delta_e)
        prev = OrderTables(shape, order, delta_scattering=delta_s)
        if progress is not None:
            progress((order - 1) / steps_total)
        accumulated = single_energy + sum(energies)
        if settings.order_threshold > 0 and energies[-1] < settings.order_threshold * accumulated:
            break
    if settings.geometric_tail and len(j_mean) >= 2:
        # The orders beyond the last one, n, as a geometric series: each order's scattering
        # density takes the shape of the previous one ever more closely (it converges to the
        # dominant eigenfunction of the scattering operator) and shrinks by a nearly
        # constant ratio (in the mean over the grid 0.21 → 0.25 over orders 2–6 for Earth,
        # 0.23 → 0.27 for the Martian dust, production tier), so Σ_{k≥1} J_n q^k = J_n q/(1 − q),
        # and the same for the irradiance of orders ≥ n. The same idea as Hillaire's (2020)
        # 1/(1 − f_ms), applied to the last computed order instead of an isotropic second one.
        # q is the ratio of the last two orders per texel (the horizon and the aureole keep
        # their own), capped at MAX_TAIL_RATIO: where it is larger the light is still
        # diffusing into the texel (the planet's shadow at twilight) and the ratio falls with
        # later orders. Measured against 14 orders without tail (53 directions, 3 λ,
        # production): 5 orders + tail within 0.51 % (0.10 % in daylight), 6 orders without
        # it (the former production) within 1.9 %, 4 orders + tail within 3.2 %.
        # In an optically thick atmosphere the whole grid's ratio is itself larger (a dust
        # storm, τ ≈ 5: 0.6–0.8 in red, where the dust hardly absorbs; a whole-grid ratio
        # above THICK_RATIO at some wavelength), and capped at MAX_TAIL_RATIO the orders
        # beyond the fifth, half of the storm's red zenith sky in the Monte Carlo, would be
        # left out. There the orders have not reached their limit by the last one either
        # (the storm's red ratio still rises, 0.73, 0.78, 0.81 … over the orders), and
        # every texel's light falls towards the same limit ratio (the scattering
        # operator's dominant eigenvalue): so the whole grid's ratio per wavelength, raised
        # by its last rise, at every texel (it was each texel's own ratio capped by it).
        # Against the Monte Carlo (mars-storm, 8 directions, production, 48 steps): all
        # orders mean 4.0 → 3.4 %, the red zenith under a sun 30° high −7.9 → −5.9 %. Only
        # where the atmosphere is optically thick (optically_thick): Earth's 360 nm has a
        # whole-grid ratio just above THICK_RATIO too (0.50–0.53), and there each texel
        # keeps its own ratio capped by the whole grid's, as before.
        ratio = _global_ratio(J_last, J_prev)
        if thick:
            rise = (np.maximum(ratio - _global_ratio(j_mean[-2], j_mean[-3]), 0.0)
                    if len(j_mean) >= 3 else 0.0)
            q = np.clip(ratio + rise, MAX_TAIL_RATIO, MAX_GLOBAL_TAIL_RATIO).astype(np.float32)
        else:
            q = np.minimum(J_last / np.maximum(J_prev, 1e-30), _tail_cap(ratio))
        J_total += J_last * (q / (1.0 - q))
        cap_e = _tail_cap(_global_ratio(e_last, e_prev))
        q_e = np.minimum(e_last / np.maximum(e_prev, 1e-30), cap_e)
        total_e += e_last * (q_e / (1.0 - q_e))
    # The sum of orders ≥ 2 is the view-ray integral of the sum of their J (the integral is
    # linear): done once, for the observers of the result grid, whose r and ν axes are the
    # full grid's (:func:`result_shape`), from J on its own r axis.
    out_atm = dataclasses.replace(atm, shape=result_shape(shape, settings))
    total_s = _integrate_density(out_atm, J_total, j_r, t_nodes, n_psi,
                                 *scattering_coordinates(out_atm.shape), steps)
    return MultipleScatteringResult(out_atm.shape, total_s, total_e, energies, order)


def compute_hillaire(atm: AtmosphereOptics, optical_length, single_coarse, settings,
                     progress=None):
    """All orders ≥ 2 at once after Hillaire (2020), Sec. 5.5.

    Hillaire (2020, "A Scalable and Production Ready Sky and Atmosphere Rendering
    Technique", Sec. 5.5). At each (r, μ_s) of a 2D grid, with isotropic scattering
    assumed for every order ≥ 2: L₂(x) = (1/4π) ∮ [∫ T σ_s (E_sun T_sun /4π) dt + ground
    light] dω is the mean radiance of order 2, f_ms(x) = (1/4π) ∮ ∫ T σ_s dt dω the
    fraction of it scattered back to x, and Ψ_ms = L₂ / (1 − f_ms) sums the geometric
    series of the higher orders. The radiance of orders ≥ 2 along a view ray is then ∫ T σ_s(x) Ψ_ms(x) ds,
    integrated like the Bruneton orders (same coarse grid) with J = σ_s Ψ_ms. The ground
    irradiance is the hemispherical integral of single plus multiple scattering.

    Parameters
    ----------
    atm : AtmosphereOptics
        Whose ``shape`` is the coarse grid (``settings.multiple_scattering_size``).
    optical_length : ndarray
        The transmittance table as optical lengths [m].
    single_coarse : (ndarray, list)
        :func:`mie_core.atmosphere.precompute.compute_single_scattering` on the coarse grid.
    settings : BakeSettings
        The bake's settings (``directions``, ``multiple_scattering_steps``).
    progress : callable(fraction), optional
        Progress callback.

    Returns
    -------
    MultipleScatteringResult
        Radiance of orders ≥ 2 on the coarse grid and the ground irradiance (no per-order
        energies, ``orders`` 0).
    """
    from mie_core.atmosphere.precompute import (geometric_middles, march, segment_transmittance,
                                                segment_weights)

    shape = atm.shape
    R0 = shape.bottom_radius
    albedo = atm.spec.planet.ground_albedo
    n_lambda = atm.wavelengths_nm.size
    beta_sca = np.array([o.beta_sca for o in atm.optics])
    r4, _, mu_s4, _, _ = scattering_coordinates(shape)
    r_axis = r4[:, 0, 0, 0]
    mu_s_axis = mu_s4[0, 0, :, 0]
    quad = sphere_quadrature(*settings.directions)
    steps = settings.multiple_scattering_steps
    sun_radius = atm.spec.planet.sun_angular_radius
    # Rays from every (r, μ_s) grid point along every quadrature direction.
    R = r_axis[:, None, None, None]
    MS = mu_s_axis[None, :, None, None]
    MU = quad.mu[None, None, :, None]
    NU = (quad.mu * 0 + MS[..., 0] * quad.mu[None, None, :]
          + np.sqrt((1 - MS[..., 0] ** 2) * (1 - quad.mu[None, None, :] ** 2)) * np.cos(quad.phi))[..., None]
    NU = np.clip(NU, -1.0, 1.0)
    shp = np.broadcast_shapes(R.shape, MS.shape, MU.shape)
    R, MS, MU = (np.broadcast_to(a, shp) for a in (R, MS, MU))
    G = geo.ray_hits_ground(shape, R, MU) > 0.5
    m = march(shape, atm.densities, R, MU, MS, NU, G, steps)
    t_view, f = segment_transmittance(m.ell, atm.beta_ext)             # (..., S, L)
    sigma_len = m.ell @ beta_sca                                         # (..., S, L): ∫σ_s ds per segment
    transfer = sigma_len * t_view * f
    u, v = geo.transmittance_uv(shape, m.r, m.mu_s)
    t_sun = np.exp(-(sample_bilinear(optical_length, u, v) @ atm.beta_ext))
    vis = sun_visibility(shape, m.r, m.mu_s, sun_radius)[..., None]
    # The sun's transmittance at each segment's ends and middle (the geometric mean of the
    # ends', the visible fraction their mean), against the exact e^{−τ_view}: as the
    # single scattering (precompute.compute_single_scattering).
    w0, wm, w1 = segment_weights(m.ell @ atm.beta_ext)
    t_mid = geometric_middles(t_sun, axis=-2) * (0.5 * (vis[..., :-1, :] + vis[..., 1:, :]))
    t_sun = t_sun * vis
    t_sun_seg = w0 * t_sun[..., :-1, :] + wm * t_mid + w1 * t_sun[..., 1:, :]
    l2 = (sigma_len * t_view * t_sun_seg).sum(axis=-2) * atm.solar / (4.0 * np.pi)   # (..., Q, L)
    if albedo > 0:
        # Sunlight reflected by the ground where the ray ends on it (direct light only).
        t_ground = np.exp(-(m.ell.sum(axis=-2) @ atm.beta_ext))
        mu_s_g = m.mu_s[..., -1]
        e_direct = direct_irradiance(atm, optical_length, np.full_like(mu_s_g, R0), mu_s_g)
        l2 = l2 + np.where(G[..., 0, None], t_ground * e_direct * (albedo / np.pi), 0.0)
    w = quad.weight / (4.0 * np.pi)
    l2_mean = np.einsum("q,...ql->...l", w, l2)                          # (n_r, n_μs, L)
    f_ms = np.einsum("q,...ql->...l", w, transfer.sum(axis=-2))
    psi = l2_mean / np.maximum(1.0 - f_ms, 1e-3)
    if progress is not None:
        progress(0.5)
    # J = σ_s(r) Ψ_ms(r, μ_s): isotropic, so the same for every μ and ν.
    h = r_axis - R0
    sigma = np.einsum("cr,cl->rl", np.array([dens(h) for dens in atm.densities]), beta_sca)
    # Isotropic: one value per (r, μ_s), the sun's frame with one node in t and in ψ.
    J = (sigma[:, None, :] * psi)[:, :, None, None, :]
    out_atm = dataclasses.replace(atm, shape=result_shape(shape, settings))
    total_s = _integrate_density(out_atm, J, r_axis, np.zeros(1), 1,
                                 *scattering_coordinates(out_atm.shape),
                                 steps)
    # Ground and sky irradiance: hemisphere of single + multiple scattering.
    single = OrderTables(shape, 1, single_coarse[0], tuple(single_coarse[1]), atm.particles)
    multi = OrderTables(out_atm.shape, 2, delta_scattering=total_s)
    hemi = sphere_quadrature(max(settings.directions[0] // 2, 2), settings.directions[1], True)
    r_irr, mu_s_irr = irradiance_coordinates(shape)
    s_irr = np.sqrt(1.0 - mu_s_irr ** 2)[..., None]
    nu_h = hemi.mu * mu_s_irr[..., None] + np.sqrt(1.0 - hemi.mu ** 2) * s_irr * np.cos(hemi.phi)
    args = (np.broadcast_to(r_irr[..., None], nu_h.shape), np.broadcast_to(hemi.mu, nu_h.shape),
            np.broadcast_to(mu_s_irr[..., None], nu_h.shape), nu_h)
    l_h = order_radiance(single, *args) + order_radiance(multi, *args)
    irradiance = np.einsum("...q,...ql->...l", hemi.weight * hemi.mu, l_h)
    if progress is not None:
        progress(1.0)
    return MultipleScatteringResult(out_atm.shape, total_s, irradiance, [], 0)


def _ground_lookup(shape, r_irr, mu_s_irr, table):
    """A function μ_s → irradiance at the ground from an irradiance-grid table."""
    def lookup(mu_s_g):
        u, v = irradiance_uv(shape, shape.bottom_radius, mu_s_g)
        return sample_bilinear(table, u, v)
    return lookup


#: Rays of coarse texels outside the (μ, ν) band whose own ν is within this angle of the
#: sun are marched at that ν (a smooth extension, see :func:`_integrate_density`); farther
#: out at the clamped ν (the band's edge). Chosen by measurement against the order-2
#: quadrature: mars-dust mean |error| 5.2 % with the clamp everywhere, 4.6 % with 10°
#: (5° below a sun 30° high −9/−14/−20 % → −2/−2/+1 %), 4.8 % with 30°; Earth unchanged.
NOMINAL_NU_WITHIN = np.radians(10.0)
TINY_RADIANCE = 1e-30   # floor of J/σ_s before its logarithm (no light: the night side)
#: J's incident light in the quadrature cells within this μ of the horizon and at least
#: CELL_MEAN_FROM_SUN from the sun is the mean over the cell's 3 × 3 sub-directions
#: (:func:`compute_multiple_scattering`). Chosen against the Monte Carlo (production, daytime
#: mean / max %): within 0.26 (≈ 15°) and 20° mars-dust 0.86 / 7.21 → 0.69 / 3.10,
#: earth-haze 0.45 / 3.43 → 0.47 / 3.42; every cell 20° from the sun 0.68 / 3.10, 0.46 / 3.09
#: at twice the cost; every cell 0.95 / 4.56 with the Martian twilight 1.6 → 3.2 % mean.
CELL_MEAN_NEAR_HORIZON = 0.26
CELL_MEAN_FROM_SUN = np.radians(20.0)
RAY_BLOCK_VALUES = 200_000   # values per array of a block of rays in _integrate_density
SUB = 4   # θ' samples per ν texel of the J lookup (:func:`_integrate_density`)


def _integrate_density(atm, J, j_r, t_nodes, n_psi, r4, mu4, mu_s4, nu4, ground4, steps,
                       rows=None):
    """ΔS_n at every coarse texel: ∫ T(observer → x) J(x) ds along the view ray, segment by
    segment with the energy-conserving factor of :func:`mie_core.atmosphere.precompute.segment_transmittance`.

    J is looked up where it was computed, in the *sun's frame*: at the coarse grid's r and
    μ_s texels, the angle θ' from the sun and the azimuth ψ about it of
    :func:`sun_quadrature`. Every (r, μ_s, θ', ψ) is a real direction, so this lookup has
    no edge, unlike one in (μ, μ_s, ν): ν is only valid in [cos(θ_v + θ_s), cos(θ_v −
    θ_s)], the texels outside hold a direction farther from the sun, and a lookup just
    above or below the sun (on the band's edge, where the μ and μ_s neighbours lie
    outside) mixed them in — the Martian dust's second order came out 15–27 % low 5°
    above the sun against the deterministic order-2 quadrature (issue 13).

    θ' is constant along a ray (the angle between the view and the sun does not change),
    so J is first interpolated to each ν texel's θ' (:func:`_log_interpolate_t`, a monotone
    cubic of ln J in t: between the t nodes the dust's J is convex, and a linear
    interpolation overestimated it by up to 13 %). Each texel's ray is marched at the
    clamped ν outside the band (the edge's direction; J there linear in ln J between the two
    of the ``SUB`` θ' samples per ν texel around its θ') — or, within ``NOMINAL_NU_WITHIN``
    of the sun, at its own ν, where that is no direction but a smooth extension (the sun at
    angle θ' in its own vertical plane, ψ clamped). The first texel beyond each end of the band
    in ν is then refitted so that the filter reads the edge's light on the edge
    (:func:`~mie_core.atmosphere.parametrisation.fit_nu_edge`), and the texels near the
    sun outside the band are replaced by a linear extrapolation along μ from inside it
    (:func:`_extend_beyond_band`).

    The view path depends on (r, μ) only, so it is marched once and shared over (μ_s, ν);
    r, μ_s and ψ vary per sample. J is proportional to the local scattering coefficient
    σ_s(r), which falls exponentially with altitude (Martian dust: H = 4 km, the coarse
    grid's r texels lie 2 to 12 km apart), and a linear interpolation of an exponential
    between texels overestimates it (by 10 % and more on Mars): J/σ_s — the
    phase-weighted mean radiance — is smoother in r, so that is interpolated and multiplied
    by σ_s at each sample; geometrically, as a linear interpolation of its logarithm, in
    every axis (in a thick atmosphere it changes exponentially with altitude, and in
    twilight with μ_s), on an r axis refined by a monotone cubic of the logarithm
    (:func:`_r_refinement`) and, where the sun is low, a μ_s axis refined the same way
    (:func:`_mu_s_levels`). Along each segment J/σ_s is taken at both ends and the
    middle (:func:`~mie_core.atmosphere.precompute.geometric_middles`,
    :func:`~mie_core.atmosphere.precompute.segment_weights`).

    Parameters
    ----------
    atm : AtmosphereOptics
        On the coarse grid.
    J : ndarray
        (n_j, n_μs, n_t, n_ψ//2 + n_ψ%2, L) scattering density [W·m⁻³·sr⁻¹·nm⁻¹] in the
        sun's frame, on the μ_s texels of ``atm``'s grid, at the azimuths ψ ∈ [0, π] of
        :func:`sun_quadrature` (J is even in ψ).
    j_r : ndarray
        (n_j,) increasing radii [m] of J's first axis (:func:`density_rows`), from the
        ground to the top: J's own r axis, not necessarily the observers' (``r4``).
    t_nodes : ndarray
        (n_t,) increasing t (:func:`t_of_theta`) of J's third axis (held constant beyond
        the ends).
    n_psi : int
        The quadrature's azimuths ψ in all (J holds the first half).
    r4, mu4, mu_s4, nu4, ground4 : ndarray
        The observers' texels (:func:`~mie_core.atmosphere.parametrisation.scattering_coordinates`
        of ``atm``'s grid, or its r rows ``rows``).
    steps : int
        Integration steps along each view ray.
    rows : ndarray, optional
        The texel indices along r of ``r4`` … in ``atm``'s grid (default: all).

    Returns
    -------
    ndarray
        (n_r, n_μ, n_μs, n_ν, L) radiance [W·m⁻²·sr⁻¹·nm⁻¹].
    """
    from mie_core.atmosphere.precompute import (distinct_ray_count, distinct_rays,
                                                fit_nu_edge_rows, geometric_middles, march,
                                                segment_transmittance, segment_weights)

    shape = atm.shape
    n_r, n_mu, n_mu_s, n_nu = r4.shape
    n_lambda = J.shape[-1]
    beta_sca = np.array([o.beta_sca for o in atm.optics])             # (C, L)

    # J at the θ' of each ν texel and of SUB − 1 more between two (_log_interpolate_t), per
    # unit σ_s: (n_r, n_μs, n_θ, n_ψ, L). A ray inside the band is at its texel's ν; one
    # outside (clamped, see below) takes the nearest of these.
    n_theta = SUB * (n_nu - 1) + 1
    theta_axis = np.arccos(np.clip(geo.nu_from_unit(np.arange(n_theta) / (n_theta - 1)), -1.0, 1.0))
    t_theta = t_of_theta(theta_axis)
    # Interpolated in ln(J/σ_s): geometric in ψ and μ_s, and in r on a finer axis. J/σ_s,
    # the phase-weighted mean radiance, changes exponentially with altitude where the air
    # is optically thick (the sunlight that reaches down into a dust storm, τ ≈ 5, falls
    # 100-fold between the coarse r texels at 0 and 7 km) and with μ_s in twilight; a
    # linear interpolation of an exponential overestimates it between the texels: the
    # storm's second order 20 % high at the zenith. A geometric one is exact for an
    # exponential but underestimates where ln(J/σ_s) is concave in r (thin dust: the
    # Martian second order 5° from the sun 2 % lower than with 32 r texels, where the
    # linear one was 0.5 % higher). So ln(J/σ_s) is first resampled in r onto ``refine``
    # times as many levels (:func:`_r_refinement`) by a monotone cubic (:func:`pchip`),
    # between which the lookup's linear interpolation of the logarithm errs by 1/refine²
    # as much.
    # The same on the μ_s axis where the sun is low (MU_S_REFINE_BELOW): twilight falls
    # ever faster as the sun sinks (ln(J/σ_s) concave in μ_s), and the geometric lookup
    # between the coarse μ_s texels, 1.5–2.5° apart there, underestimated it — the Martian
    # twilight's second order 6–14 % low towards the sun against the Monte Carlo; on
    # MU_S_REFINE levels per interval, by a monotone cubic, 3–4 points of that are gone.
    mu_s_axis = mu_s4[0, 0, :, 0]                         # (n_μs,)
    x_s_fine = _mu_s_levels(mu_s_axis)                    # coarse texel index of each level
    n_sf = x_s_fine.size
    level_map = _mu_s_level_map(shape, x_s_fine)
    # Only the azimuths ψ ∈ [0, π] about the sun: J is even in ψ (the sun's vertical plane is
    # a mirror, sun_quadrature's ψ_i and ψ_{n−1−i} are mirror images), half the table.
    n_half = n_psi // 2 + n_psi % 2
    if J.shape[3] != n_half:
        raise ValueError(f"J holds {J.shape[3]} azimuths; ψ ∈ [0, π] of {n_psi} are {n_half}")
    n_j = j_r.size
    refine = _r_refinement(n_j, n_j * n_sf * n_theta * n_half * n_lambda)
    n_rf = (n_j - 1) * refine + 1
    # The refined levels: ``refine`` per interval of J's r axis, equally spaced in
    # ρ = √(r² − R²) (the grid's own r coordinate) within each.
    R0 = shape.bottom_radius
    rho_j = np.sqrt(np.maximum(j_r * j_r - R0 * R0, 0.0))
    rho_fine = np.interp(np.arange(n_rf) / refine, np.arange(n_j, dtype=float), rho_j)
    log_sig = np.log(_scattering_coefficient(atm, j_r))                  # (n_j, L)
    # One J level at a time, then one μ_s level at a time, into the float32 table:
    # the float64 temporaries stay small. On the worker threads: serial, this was a third
    # of the view-ray integral's time (earth-haze production: 0.5–0.75 s of each call's
    # 1.4–3.2 s).
    log_ratio = np.empty((n_j, n_sf, n_theta, n_half, n_lambda), np.float32)

    def level(i):
        part = _log_interpolate_t(J[i], t_nodes, t_theta) - log_sig[i]
        np.maximum(part, np.log(TINY_RADIANCE), out=part)
        log_ratio[i] = (part if n_sf == n_mu_s
                        else pchip(np.arange(n_mu_s, dtype=float), part, x_s_fine))

    run_chunks(level, range(n_j))
    table = np.empty((n_rf,) + log_ratio.shape[1:], np.float32)

    def refine_r(j):
        table[:, j] = (log_ratio[:, j] if refine == 1
                       else pchip(rho_j, log_ratio[:, j], rho_fine))

    run_chunks(refine_r, range(n_sf))
    del log_ratio
    flat = table.reshape(-1, n_lambda)
    # float32, as the sums it receives and the single scattering's tables: float64 held the
    # same values at twice the memory (the result grid's, 16 r: 94 MB) and the next order's
    # lookups of it ran on float64 slabs. Bundles within 2.2e-6 relative; the bake's peak
    # 815–822 → 754–771 MiB, its multiple scattering 11.5–15.4 → 9.9–14.2 s (×2 interleaved,
    # mars-dust and earth-haze at production).
    out = np.zeros(r4.shape + (n_lambda,), np.float32)
    n_samples = steps + 1
    dpsi = 2.0 * np.pi / n_psi
    nominal = geo.nominal_scattering_coordinates(shape)[3]
    if rows is not None:
        nominal = nominal[rows]
    nu_rays = np.where(nominal > np.cos(NOMINAL_NU_WITHIN), nominal, nu4)    # each texel's ray
    per_mu = max(1, int(1_000_000 * n_r * n_mu
                        // (distinct_ray_count(nu_rays) * n_samples * n_lambda)))

    def chunk(kj):
        k, js = kj
        r = r4[k, js, 0, 0][:, None, None, None]
        mu = mu4[k, js, 0, 0][:, None, None, None]
        ground = ground4[k, js, 0, 0][:, None, None, None]
        m = march(shape, atm.densities, r, mu, 0.0, 0.0, ground, steps)
        t_view, _ = segment_transmittance(m.ell, atm.beta_ext)       # (m, 1, 1, S, L)
        # Each segment's ∫ σ_s e^{−τ} (J/σ_s) ds from its optical lengths (the log-mean
        # density of its ends, exact for an exponential profile) and J/σ_s at its ends and
        # middle (segment_weights: exact e^{−τ_view}, J/σ_s quadratic in between). The
        # trapezoid of σ_s at the ends overestimated the dust's (H ≈ 11 km, 3–4 km
        # segments) by Δh²/(12 H²): the Martian second order 4–5 % high at the zenith. In
        # a storm (τ ≈ 5) J/σ_s grows exponentially up the ray as much as e^{−τ_view} falls:
        # the middle is their geometric mean (exact for an exponential), where a chord
        # between the ends made the second order 7–20 % high at 24 steps.
        g = (m.ell @ beta_sca) * t_view                              # (m, 1, 1, S, L)
        w0, wm, w1 = segment_weights(m.ell @ atm.beta_ext)
        ends = np.zeros(g.shape[:-2] + (n_samples, n_lambda), np.float32)
        ends[..., :-1, :] += w0 * g
        ends[..., 1:, :] += w1 * g
        middles = (wm * g).astype(np.float32)
        # r filter of each sample (shared by all its (μ_s, ν)): its refined level, linear
        # in ρ between them.
        rho = np.sqrt(np.maximum(m.r * m.r - R0 * R0, 0.0))
        x_r = np.interp(rho, rho_fine, np.arange(n_rf, dtype=float))
        i_r = np.minimum(np.floor(x_r), n_rf - 2).astype(np.intp)       # (m, 1, 1, S+1)
        f_r = x_r - i_r
        # Only each μ row's distinct rays (precompute.distinct_rays): outside the band and
        # away from the sun ν is clamped to the band's edge, so about half the texels
        # repeat its two edge rays (near the sun, where the light changes fastest with the
        # angle from it, each texel keeps its own ν: nu_rays).
        rays, mus_u, nu_u = distinct_rays(nu_rays[k, js], mu_s_axis)
        n_m, n_u = mus_u.shape
        f_r = f_r.astype(np.float32)
        up = n_sf * n_theta * n_half                                      # the next r level

        def lookup(i_r, i_s, k_nu, j0, j1, f_p, f_r, f_s):
            """ln(J/σ_s) at the samples: linear in r, μ_s and ψ at one θ' sample."""
            # The weights repeated over λ: a product with a weight broadcast along the
            # innermost axis runs numpy's loop 15 values at a time, 2.6× slower than with
            # a full array; each weight serves several lerps (same values).
            f_p, fr, fs = (np.repeat(f[..., None], n_lambda, axis=-1) for f in (f_p, f_r, f_s))
            # This is most of the multiple-scattering time: each temporary costs a pass.
            sides = []
            row = ((i_r * n_sf + i_s) * n_theta + k_nu) * n_half
            a0, a1 = row + j0, row + j1
            for ds in (0, n_theta * n_half):                            # μ_s level, next
                lo = lerp_in_place(np.take(flat, a0 + ds, axis=0),
                                   np.take(flat, a1 + ds, axis=0), f_p)
                hi = lerp_in_place(np.take(flat, a0 + (ds + up), axis=0),
                                   np.take(flat, a1 + (ds + up), axis=0), f_p)
                sides.append(lerp_in_place(lo, hi, fr))
            return lerp_in_place(sides[0], sides[1], fs)

        # The rays in blocks of about RAY_BLOCK_VALUES values per array: the lookup's
        # temporaries (8 gathers and 7 blends of each sample's L values) then stay in the
        # cache; over the whole chunk (~1e6 values each) they streamed through memory.
        sums = np.empty((n_m, 1, n_u, n_lambda), np.float32)
        block = max(1, RAY_BLOCK_VALUES // (n_m * n_samples * n_lambda))
        for u0 in range(0, n_u, block):
            us = slice(u0, min(u0 + block, n_u))
            # μ_s and ψ at every sample of every distinct ray of the block: (m, 1, N, S+1).
            nu = nu_u[:, None, us, None]
            # The θ' sample of each ray: a texel's own ν is one of them (SUB per ν
            # texel); an edge ray's ν (the clamped band edge, any θ') lies between two,
            # and is interpolated between them below (the nearest one put the Earth's
            # order 2 at the horizon away from a sun 1.2° high 4 % high at 440 nm: θ'
            # 1.8° off there, where J changes by 3.5 % per degree of elevation).
            x_nu = geo.nu_unit(nu) * (n_theta - 1)
            k_nu = np.floor(x_nu + 1e-6).astype(np.intp)
            f_nu = x_nu - k_nu
            between = np.nonzero(f_nu[:, 0, :, 0] > 1e-6)           # (m, u) of edge rays
            sin_theta = np.sqrt(np.maximum(1.0 - nu * nu, 0.0))
            mu_s = np.clip((r * mus_u[:, None, us, None] + m.d * nu) / m.r, -1.0, 1.0)
            # The μ_s level (refined where the sun is low) from the sun's zenith angle, on
            # which the axis's mapping is smooth (_mu_s_level_map).
            x = np.arccos(mu_s) * (MU_S_LEVEL_MAP_NODES / np.pi)
            k_s = np.minimum(x.astype(np.intp), MU_S_LEVEL_MAP_NODES - 1)
            x -= k_s
            x_sf = level_map[k_s]
            x_sf += x * (level_map[k_s + 1] - x_sf)
            i_s = np.minimum(x_sf.astype(np.intp), n_sf - 2)
            f_s = x_sf - i_s
            # The azimuth about the sun (sun_frame_directions: μ = cos θ' μ_s − sin θ'
            # cos ψ sin θ_s); J is even in ψ (the sun's vertical plane is a mirror), so
            # ψ ∈ [0, π].
            sin_s = np.sqrt(np.maximum(1.0 - mu_s * mu_s, 0.0))
            cos_psi = NUMPY.div(nu * mu_s - m.mu, sin_theta * sin_s)
            y = np.arccos(np.clip(cos_psi, -1.0, 1.0)) / dpsi - 0.5
            j0 = np.floor(y).astype(np.intp)
            f_p = (y - j0).astype(np.float32)
            # The table holds ψ ∈ [0, π] (J even in ψ): the azimuth beyond either end is
            # its mirror, the end's own (y ∈ [−½, n_half − ½]; with n_ψ odd the last
            # azimuth is π itself, where the weight beyond it is 0).
            j1 = np.minimum(j0 + 1, n_half - 1)
            np.maximum(j0, 0, out=j0)
            f_s = f_s.astype(np.float32)
            value = lookup(i_r, i_s, k_nu, j0, j1, f_p, f_r, f_s)
            if between[0].size:
                # the edge rays also at the next θ' sample, and linear in ln J between
                m_i, u_i = between
                nxt = lookup(i_r[m_i, 0, 0], i_s[m_i, 0, u_i], k_nu[m_i, 0, u_i] + 1,
                             j0[m_i, 0, u_i], j1[m_i, 0, u_i], f_p[m_i, 0, u_i],
                             f_r[m_i, 0, 0], f_s[m_i, 0, u_i])
                f = f_nu[m_i, 0, u_i, 0].astype(np.float32)[:, None, None]
                value[m_i, 0, u_i] = lerp_in_place(value[m_i, 0, u_i], nxt, f)
            np.exp(value, out=value)                                   # J/σ_s
            sums[:, :, us] = (np.einsum("...il,...il->...l", value, ends)
                              + np.einsum("...il,...il->...l",
                                          geometric_middles(value, axis=-2), middles))
        out[k, js] = np.take(sums.reshape(n_m * n_u, n_lambda),
                             (rays + n_u * np.arange(n_m)[:, None]).ravel(),
                             axis=0).reshape(n_m, n_mu_s, n_nu, n_lambda)

    run_chunks(chunk, [(k, slice(j0, min(j0 + per_mu, n_mu)))
                       for k in range(n_r) for j0 in range(0, n_mu, per_mu)])
    valid = np.abs(nu4 - nominal) < 1e-9
    # The texels marched at their band edge (all outside but those near the sun, marched at
    # their own ν): the first beyond each end refitted along ν so that the filter reads the
    # edge's light on the edge (parametrisation.fit_nu_edge); the extrapolation along μ
    # then fills only the texels near the sun (over the edge texels too it undid the ν fit:
    # mars-dust twilight mean 1.57 → 1.76 %, earth-haze daytime max 3.43 → 4.21 %).
    edge = ~valid & (nu_rays == nu4)
    fit_nu_edge_rows(out, mu4, mu_s4, valid, edge)
    return _extend_beyond_band(out, valid | edge)


R_REFINE_LEVELS = 24        # r intervals the J lookup of _integrate_density aims at
R_REFINE_BYTES = 160e6      # at most this much for its refined table (float32)


MU_S_REFINE = 2             # levels per coarse μ_s interval of the J lookup where the sun is low
MU_S_REFINE_BELOW = 0.18    # the intervals whose upper texel's μ_s is below this (sun 10.4°)


def _mu_s_levels(mu_s_axis: np.ndarray) -> np.ndarray:
    """The μ_s levels of the view-ray integral's J table, as (fractional) indices of the
    coarse μ_s texels ``mu_s_axis`` (increasing cosines): MU_S_REFINE levels per interval
    whose upper texel lies below MU_S_REFINE_BELOW, the texels themselves above."""
    n = mu_s_axis.size
    k = int(np.count_nonzero(mu_s_axis[1:] < MU_S_REFINE_BELOW))   # intervals refined
    return np.concatenate([np.arange(k * MU_S_REFINE) / MU_S_REFINE,
                           np.arange(k, n, dtype=float)])


MU_S_LEVEL_MAP_NODES = 65536  # even intervals of θ_s in [0, π] of _mu_s_level_map's table


def _mu_s_level_map(shape: TableShape, x_s_fine: np.ndarray) -> np.ndarray:
    """The J table's μ_s level (fractional index into the levels ``x_s_fine``) at
    MU_S_LEVEL_MAP_NODES + 1 even nodes of the sun's zenith angle θ_s in [0, π], for a
    linear interpolation at a sample's θ_s.

    The level of a sample's μ_s is the composite of the axis mapping
    (:func:`~mie_core.atmosphere.parametrisation.mu_s_unit`), the texel filter and the
    refined levels: ~25 array operations per sample, of which the view-ray integral has
    ~10⁷ per call; from even nodes it is an index, two gathers and a blend (and np.interp's
    binary search over uneven nodes was as slow as the composite). In θ_s the composite is
    smooth but for kinks (the horizon, where the day term starts; the axis's lowest sun;
    the coarse texels, where the refined levels change their density): within a node
    interval (4.8e-5 rad) of a kink the level is off by at most 3.4e-4 (tested), a weight
    of J between two levels 1–2° of the sun apart; elsewhere by ~1e-8."""
    theta = np.linspace(0.0, np.pi, MU_S_LEVEL_MAP_NODES + 1)
    n_mu_s = shape.scattering[2]
    i_s, f_s = axis_index(geo.tex_coord(geo.mu_s_unit(shape, np.cos(theta)), n_mu_s), n_mu_s)
    return np.interp(i_s + f_s, x_s_fine, np.arange(x_s_fine.size, dtype=float))


def _r_refinement(n_r: int, size: int) -> int:
    """Levels per interval of J's r axis (n_r levels) in the view-ray integral's J table:
    enough for about R_REFINE_LEVELS intervals in all (production's 8: 4 per interval, 29
    levels, for the coarse orders and the result grid's sum alike), within R_REFINE_BYTES
    for a table of ``size`` values on the n_r levels (the reference tier's larger table
    gets fewer)."""
    want = max(1, -(-R_REFINE_LEVELS // max(n_r - 1, 1)))
    afford = int(R_REFINE_BYTES // (4.0 * size / n_r) - 1) // max(n_r - 1, 1)
    return max(1, min(want, afford))


def split_intervals(atm: AtmosphereOptics, n_r: int) -> int:
    """How many of the lowest intervals of the orders ≥ 2's r axis (``n_r`` texels, uniform
    in ρ = √(r² − R²)) are split in two: none, unless some constituent's density falls by
    more than a factor e within the lowest one (a haze of scale height 1.2 km under
    Earth's first interval, 0–1.6 km at production; no Martian dust or gas, H ≥ 3.2 km);
    then every interval whose bottom that layer's density still reaches e⁻² of its ground
    value at (for an exponential: below 2H — Earth's haze: 0–1.6 and 1.6–6.6 km). Also
    in an optically thick atmosphere: the lowest intervals up to the last one whose
    vertical optical depth exceeds :data:`THICK_INTERVAL_TAU` at some wavelength (a dust
    storm, τ ≈ 5: 1.5, 1.8, 1.1 over its lowest three at production; no other preset has
    an interval above 0.26 but Earth's fog, whose layer the density rule splits already).

    Why: J changes its shape with the altitude within such a layer in a way no
    interpolation between the interval's ends follows — against the order-2 quadrature's
    J, earth-haze (sun 1°, 175° from it) +7…+9 % at 0.1–0.6 km, J at the texels within
    0.3 %. With J and each order's radiance also at the midpoints, the Earth presets'
    daytime maxima against the Monte Carlo 1.27 / 1.66 / 3.42 → 0.87 / 0.94 / 2.15 %
    (earth-bruneton, -clear, -haze; the lowest interval alone: 0.88 / 1.03 / 2.30). On
    Mars the same split took mars-dust's maximum 3.10 → 5.12 % and its twilight mean
    1.53 → 1.95 %: its horizon's J errs at the θ' nodes themselves (+4.5 % 13° above the
    horizon away from a sun 60° high), which the interval's interpolation had partly
    offset — and no Martian layer calls for the split.

    Why the thick rule: where an interval is more than about half an optical depth thick
    the diffuse light changes its shape within it, and each order the iteration passes on
    lost a few per cent against the Monte Carlo (the storm's orders 4 and 5 at the zenith,
    sun 60° high: −7 / −3 / −4 % and −12 / −9 / −7 % at 680 / 550 / 440 nm, compounding
    over its 12 orders); with its lowest three intervals split −2 / +2 / +1 % and
    −4 / −1 / +1 % (16 r texels instead: −2 / +3 / +2 %, −3 / +1 / +2 %). All orders at
    the benchmark's 8 quick directions: mean 10.2 → 4.7 %, worst −23.7 → −15.6 % (issue 13).

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere (its densities and radii [m]).
    n_r : int
        r texels of the orders ≥ 2's grid (``settings.multiple_scattering_size[0]``).

    Returns
    -------
    int
        The number of intervals split, from the ground up (0: none).
    """
    if n_r < 2:
        return 0
    h = _r_axis_altitudes(atm, n_r)
    count = 0
    for dens in atm.densities:
        d = np.ravel(dens(h))
        if d[0] > 0.0 and d[1] < d[0] / np.e:                  # thinner than the lowest interval
            count = max(count, int(np.count_nonzero(d[:-1] >= d[0] / np.e ** 2)))
    thick = np.nonzero(interval_optical_depths(atm, n_r) > THICK_INTERVAL_TAU)[0]
    if thick.size:
        count = max(count, int(thick[-1]) + 1)
    return count


def _r_axis_altitudes(atm: AtmosphereOptics, n_r: int) -> np.ndarray:
    """The altitudes [m] of the ``n_r`` texels (n_r ≥ 2) of an r axis uniform in
    ρ = √(r² − R²) from the ground to the top (the orders ≥ 2's grid)."""
    R0, R1 = atm.shape.bottom_radius, atm.shape.top_radius
    rho = np.sqrt(R1 * R1 - R0 * R0) * np.arange(n_r) / (n_r - 1)
    return np.sqrt(rho * rho + R0 * R0) - R0


#: The vertical optical depth above which an interval of the orders ≥ 2's r axis is split
#: (:func:`split_intervals`) and the atmosphere counts as optically thick
#: (:func:`optically_thick`).
THICK_INTERVAL_TAU = 0.5
#: How many times the tier's view-ray steps the orders ≥ 2 take in an optically thick
#: atmosphere (:func:`compute_multiple_scattering`).
THICK_STEPS_FACTOR = 2


def interval_optical_depths(atm: AtmosphereOptics, n_r: int) -> np.ndarray:
    """The vertical optical depth of each interval of an r axis of ``n_r`` texels uniform
    in ρ = √(r² − R²) (the orders ≥ 2's grid), at its most opaque wavelength:
    Σ_c β_ext,c(λ) ∫ ρ_c dh over the interval (the trapezoid rule on 64 heights).

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere (densities, extinction coefficients [1/m] per unit density, radii
        [m]); without optics (``atm.optics`` empty) every depth is 0.
    n_r : int
        Texels of the r axis.

    Returns
    -------
    ndarray
        (n_r − 1,) optical depths [unitless], from the ground up.
    """
    if n_r < 2 or not atm.optics:
        return np.zeros(max(n_r - 1, 0))
    h = _r_axis_altitudes(atm, n_r)
    hh = h[:-1, None] + (h[1:] - h[:-1])[:, None] * np.linspace(0.0, 1.0, 64)[None, :]
    dh = np.diff(hh, axis=1)
    density = [np.broadcast_to(dens(hh), hh.shape) for dens in atm.densities]
    column = np.array([np.sum(0.5 * (d[:, 1:] + d[:, :-1]) * dh, axis=1)
                       for d in density])                                # (C, n_r − 1) [m]
    return (column.T @ atm.beta_ext).max(axis=1)


def optically_thick(atm: AtmosphereOptics, settings) -> bool:
    """Whether some interval of the orders ≥ 2's r axis (``settings.multiple_scattering_size``)
    is more than :data:`THICK_INTERVAL_TAU` optical depths thick (:func:`interval_optical_depths`):
    of the presets the dust storm (τ ≈ 5) and Earth's fog."""
    n_r = int(settings.multiple_scattering_size[0])
    return bool(np.any(interval_optical_depths(atm, n_r) > THICK_INTERVAL_TAU))


def density_rows(atm: AtmosphereOptics, settings) -> np.ndarray:
    """The texel indices along r of ``atm``'s (coarse) grid where the orders ≥ 2 compute J
    and their own radiance: every one, or — on a grid doubled by :func:`coarse_optics` for
    split intervals (:func:`split_intervals`) — each split interval's ends and midpoint and
    every other texel above."""
    n_r = atm.shape.scattering[0]
    n_set = int(settings.multiple_scattering_size[0])
    if n_r == n_set:
        return np.arange(n_r)
    k = split_intervals(atm, n_set)
    return np.concatenate([np.arange(2 * k + 1), np.arange(2 * k + 2, n_r, 2)])


def _fill_rows(table: np.ndarray, rows: np.ndarray, n_r: int) -> np.ndarray:
    """(n_r, ...) from ``table`` (any unit) on the texel rows ``rows`` along r (increasing,
    the first and the last included): each row between two computed ones their linear
    blend in the texel index — what the lookup's own linear r filter gives there on the
    grid of the computed rows alone (:func:`density_rows`)."""
    if rows.size == n_r:
        return table
    out = np.empty((n_r,) + table.shape[1:], table.dtype)
    out[rows] = table
    for i in np.setdiff1d(np.arange(n_r), rows):
        k = int(np.searchsorted(rows, i))
        f = (i - rows[k - 1]) / (rows[k] - rows[k - 1])
        out[i] = (1.0 - f) * table[k - 1] + f * table[k]
    return out


def _scattering_coefficient(atm: AtmosphereOptics, r) -> np.ndarray:
    """σ_s (n, L) [1/m] of all constituents at radii ``r`` (n,) [m], at least 1e-30 (its
    logarithm is taken: J/σ_s is what the view-ray integral interpolates)."""
    rho = np.stack([dens(np.asarray(r) - atm.shape.bottom_radius) for dens in atm.densities],
                   axis=-1)                                                  # (n, C)
    return np.maximum(rho @ np.array([o.beta_sca for o in atm.optics]), 1e-30)


def resampling_coordinates(shape):
    """(r, μ, μ_s, ν, hits_ground) at which the full grid samples the coarse grid's orders ≥ 2.

    Sky rays at each texel's own ν, outside the (μ, ν) band too
    (:func:`~mie_core.atmosphere.parametrisation.nominal_scattering_coordinates`): there
    the coarse grid's filter is a smooth extension beyond the band, and the full grid's
    filter reproduces the coarse one on the band's edge (sampled at the clamped ν, a
    texel just above or below the sun held a direction farther from it, and the Martian
    second order came out 9–17 % low 5° above the sun, issue 13). Ground rays at the
    clamped ν (a real direction): they end on the ground within a short distance, no
    aureole to keep, and the nominal ν left a kink 6° below the horizon (the sky view
    missed it by 1.2 %).

    Parameters
    ----------
    shape : TableShape
        The full grid's shape.

    Returns
    -------
    r, mu, mu_s, nu, hits_ground : ndarray
        Each (n_r, n_μ, n_μs, n_ν).
    """
    r4, mu4, mu_s4, nu4, ground4 = scattering_coordinates(shape)
    nominal = geo.nominal_scattering_coordinates(shape)[3]
    return r4, mu4, mu_s4, np.where(ground4, nu4, nominal), ground4


def _log_interpolate_t(J, t_nodes, t):
    """ln J at t (:func:`t_of_theta`) from J (..., n_t, n_ψ, L) on the t nodes (axis −3): a monotone
    cubic (PCHIP, Fritsch & Carlson 1980, :func:`pchip`) of ln J, float64.

    Between the quadrature's t nodes the Martian dust's J is strongly convex (its forward
    peak convolved with the aureole): 17.5° from the sun, between nodes 14° and 21°, a
    linear interpolation of J was 6–13 % high and a linear one of ln J 3–7 %, against the
    truth's angular quadrature of the order-1 light; a PCHIP of ln J 2–3 %, what J has at
    the nodes themselves. Monotone, so it never overshoots between nodes; held constant
    beyond the end nodes; J ≤ 0 (no light) is floored at 1e-300 first."""
    log_j = np.log(np.maximum(J.astype(np.float64), 1e-300))
    if J.shape[-3] == 1:
        return np.repeat(log_j, t.size, axis=-3)
    out = pchip(t_nodes, np.moveaxis(log_j, -3, 0), np.clip(t, t_nodes[0], t_nodes[-1]))
    return np.moveaxis(out, 0, -3)


def pchip(x, y, xi):
    """The monotone piecewise cubic Hermite interpolant of y(x) along axis 0 at xi
    (Fritsch & Carlson 1980; the derivatives of
    :class:`scipy.interpolate.PchipInterpolator`: weighted harmonic means of the adjacent
    slopes, 0 at a local extremum, one-sided three-point estimates at the ends, shape
    preserving).

    Written out (numpy) because scipy's generic spline object cost 0.3 s per call of the
    bake's view-ray integral, serial, for what is one small stencil at fixed abscissae.

    Parameters
    ----------
    x : ndarray
        (n,) increasing abscissae, n >= 2.
    y : ndarray
        (n, ...) values.
    xi : ndarray
        (m,) where to interpolate, within [x[0], x[-1]].

    Returns
    -------
    ndarray
        (m, ...) float64 values.
    """
    x = np.asarray(x, float)
    h = np.diff(x)
    hb = h.reshape((-1,) + (1,) * (y.ndim - 1))
    m = np.diff(y, axis=0) / hb                                           # slopes (n−1, ...)
    d = np.empty(y.shape, float)
    if x.size == 2:
        d[:] = m
    else:
        w1 = (2.0 * hb[1:] + hb[:-1])
        w2 = (hb[1:] + 2.0 * hb[:-1])
        flat = (np.sign(m[1:]) != np.sign(m[:-1])) | (m[1:] == 0) | (m[:-1] == 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            inner = (w1 + w2) / (w1 / m[:-1] + w2 / m[1:])
        d[1:-1] = np.where(flat, 0.0, inner)
        for end, (h0, h1, m0, m1) in ((0, (h[0], h[1], m[0], m[1])),
                                      (-1, (h[-1], h[-2], m[-1], m[-2]))):
            e = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
            e = np.where(np.sign(e) != np.sign(m0), 0.0,
                         np.where((np.sign(m0) != np.sign(m1)) & (np.abs(e) > 3.0 * np.abs(m0)),
                                  3.0 * m0, e))
            d[end] = e
    # The Hermite basis at each xi as two (m, n) matrices on the values and derivatives:
    # the evaluation is then two matrix products (BLAS) over the trailing axes.
    xi = np.asarray(xi, float)
    k = np.clip(np.searchsorted(x, xi, side="right") - 1, 0, x.size - 2)
    s = (xi - x[k]) / h[k]
    s2, s3 = s * s, s * s * s
    rows = np.arange(xi.size)
    on_y = np.zeros((xi.size, x.size))
    on_d = np.zeros((xi.size, x.size))
    on_y[rows, k] = 2.0 * s3 - 3.0 * s2 + 1.0
    on_y[rows, k + 1] = 3.0 * s2 - 2.0 * s3
    on_d[rows, k] = (s3 - 2.0 * s2 + s) * h[k]
    on_d[rows, k + 1] = (s3 - s2) * h[k]
    n = x.size
    out = on_y @ np.reshape(y, (n, -1)) + on_d @ d.reshape(n, -1)
    return out.reshape((xi.size,) + y.shape[1:])


def _extend_beyond_band(table, valid, passes: int = 2):
    """The texels outside the valid (μ, ν) band, ``passes`` deep, by linear extrapolation
    along μ from the two texels inside.

    At fixed (r, μ_s, ν) a table is linear in μ near the band's edge: there μ − μ_edge ∝ ψ²
    (ψ the azimuth about the sun) and the light is even in ψ. So the texel just outside
    should hold 2 f₁ − f₂ from the two next to it, and the filter then reads the right
    value on the edge; held within [½, 2] × f₁. Each half of the μ axis (ground, sky) on
    its own, as the filter never blends them.

    Parameters
    ----------
    table : ndarray
        (n_r, n_μ, n_μs, n_ν, L), any unit.
    valid : ndarray of bool
        (n_r, n_μ, n_μs, n_ν): texels inside the band.
    passes : int, optional
        How many texels deep to extend.

    Returns
    -------
    ndarray
        A copy of ``table`` with the extended texels replaced.
    """
    n_mu = table.shape[1]
    half = n_mu // 2
    out = table.copy()
    known = valid.copy()
    for _ in range(passes):
        before = known.copy()
        for i in range(n_mu):
            for step in (1, -1):
                i1, i2 = i + step, i + 2 * step
                if not (0 <= i2 < n_mu) or (i < half) != (i2 < half):
                    continue
                fill = ~known[:, i] & before[:, i1] & before[:, i2]
                if not fill.any():
                    continue
                f1, f2 = out[:, i1][fill], out[:, i2][fill]
                out[:, i][fill] = np.clip(2.0 * f1 - f2, 0.5 * f1, 2.0 * f1)
                known[:, i] |= fill
    return out


def result_shape(shape, settings):
    """The grid of the multiple-scattering result: the coarse grid (``shape``) with as many
    r and ν texels as the full grid (or as the orders' own grid, if it has more: in r
    ``settings.multiple_scattering_size``, not a grid doubled for split intervals).

    Why ν: the orders ≥ 2 of forward-peaked particles keep an aureole and the dust's
    backscatter lobe, both sharper than the coarse ν axis; the full grid resampled from 16
    coarse ν texels is piecewise linear between them whatever its own ν count (the horizon
    away from a Martian sun 4° high, in the 157–180° texel: order 2 18 % low; 17° from a sun
    30° high 6–16 % high, against the order-2 quadrature). Why r: the sky's light falls
    about exponentially with the observer's altitude, and the full grid blended it linearly
    between the coarse r texels (production: 8, at 6.6 and 14.8 km around 10 km on Earth):
    the order 2 seen from 10 km +7 % (Earth haze) and +10 % (Mars dust) at the zenith
    against the order-2 quadrature; on the full grid's 16 within 2.2 %. The iteration itself
    stays on the coarse grid (the next order's incident light is integrated over the
    sphere, which smooths it); only the sum of J over the orders is integrated for this
    grid's observers, from J on its own r axis (:func:`density_rows`), refined in r by the
    integral as every order's.

    Parameters
    ----------
    shape : TableShape
        The coarse grid's shape.
    settings : BakeSettings
        The bake's settings (``scattering_size``).

    Returns
    -------
    TableShape
    """
    _, n_mu, n_mu_s, n_nu = shape.scattering
    n_r = max(int(settings.multiple_scattering_size[0]), int(settings.scattering_size[0]))
    n_nu = max(n_nu, int(settings.scattering_size[3]))
    return dataclasses.replace(shape, scattering=(n_r, n_mu, n_mu_s, n_nu))


def coarse_optics(atm: AtmosphereOptics, settings) -> AtmosphereOptics:
    """The same atmosphere on the coarse multiple-scattering grid.

    Parameters
    ----------
    atm : AtmosphereOptics
        The atmosphere on the full grid.
    settings : BakeSettings
        The bake's settings (``multiple_scattering_size``).

    Returns
    -------
    AtmosphereOptics
        ``atm`` with the coarse grid's :class:`TableShape` (every altitude, the μ_s axis
        cropped like the full grid's).
    """
    # Orders ≥ 2 need the light at every altitude, whatever band the observer stays in.
    size = tuple(settings.multiple_scattering_size)
    if settings.split_ground_interval and split_intervals(atm, size[0]):
        # The lowest r intervals split (split_intervals): the grid doubled in r, its
        # orders computed at density_rows only.
        size = (2 * size[0] - 1,) + size[1:]
    shape = dataclasses.replace(atm.shape, scattering=size, rho_range=None, mu_s_start=0.0,
                                mu_s_horizon_weight=0.0)
    if atm.shape.mu_s_start > 0.0:
        # A cropped μ_s axis: the coarse grid's own texels from the last one at or below the
        # fine axis's start, so they are the full bake's coarse texels (same light there).
        start_mu_s = float(geo.mu_s_from_unit(atm.shape, 0.0))
        start, n = geo.crop_mu_s(shape, start_mu_s, size[2])
        shape = dataclasses.replace(shape, scattering=(size[0], size[1], n, size[3]),
                                    mu_s_start=start)
    return dataclasses.replace(atm, shape=shape)
