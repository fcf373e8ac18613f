"""Texture sampling and packing, exactly as the renderer sees the tables.

Arrays are stored ``[row, column, channel]`` with row 0 at texture coordinate v = 0 (the
bottom of the image, Blender's convention; :mod:`mie_core.lut.bundle` flips rows when writing
OpenEXR, whose first scanline is the top). :func:`sample_bilinear` reproduces Cycles' "Linear"
interpolation with "Extend" extension, so the numpy evaluator reads the same values as the
world shader's Image Texture nodes.
"""
from __future__ import annotations

import numpy as np


def sample_bilinear(image: np.ndarray, u, v) -> np.ndarray:
    """Bilinearly filtered lookup at texture coordinates (u, v) in [0, 1].

    Parameters
    ----------
    image : ndarray, shape (H, W, C)
        Table, row 0 at v = 0.
    u, v : array_like
        Texture coordinates (broadcast together); texel i spans [i/W, (i+1)/W], its centre
        at (i + 0.5)/W; outside the centres the edge texel is held (Extend).

    Returns
    -------
    ndarray, shape (..., C)
        The filtered values, ``...`` the broadcast shape of ``u`` and ``v``.
    """
    height, width = image.shape[:2]
    u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
    x = u * width - 0.5
    y = v * height - 0.5
    x0 = np.floor(x)
    y0 = np.floor(y)
    fx = (x - x0).astype(image.dtype)[..., None]
    fy = (y - y0).astype(image.dtype)[..., None]
    x0 = x0.astype(np.intp)
    y0 = y0.astype(np.intp)
    xa, xb = np.clip(x0, 0, width - 1), np.clip(x0 + 1, 0, width - 1)
    ya, yb = np.clip(y0, 0, height - 1) * width, np.clip(y0 + 1, 0, height - 1) * width
    flat = image.reshape(height * width, -1)
    # One flat gather per corner (np.take on rows is much faster than 2D fancy indexing).
    top = np.take(flat, ya + xa, axis=0) * (1 - fx) + np.take(flat, ya + xb, axis=0) * fx
    bottom = np.take(flat, yb + xa, axis=0) * (1 - fx) + np.take(flat, yb + xb, axis=0) * fx
    return top * (1 - fy) + bottom * fy


def lerp_in_place(a, b, w):
    """a + (b − a) w, written into ``b`` (a temporary of the caller's: a gathered corner).

    The bake's filters run over tens of millions of values per call, where every
    temporary array costs a pass over memory; this one allocates none.

    Parameters
    ----------
    a : ndarray
        The values at the lower texel.
    b : ndarray
        The values at the upper texel, overwritten.
    w : ndarray
        The weight of ``b``, in [0, 1] (broadcast to ``b``'s shape).

    Returns
    -------
    ndarray
        ``b``, now the interpolated values.
    """
    b -= a
    b *= w
    b += a
    return b


def lerp_geometric(lo, hi, w):
    """Log-linear interpolation lo^(1−w) · hi^w where both ends are positive, linear where
    either is not.

    The light of twilight falls exponentially as the sun sinks (the sunlit layer above the
    planet's shadow thins and its sunlight crosses ever more air), by a factor of 2 to 10
    per μ_s texel of the coarse multiple-scattering grid at 440 nm; a linear interpolation
    of an exponential overestimates it between the texels (the midpoint of e^{-x} over
    [0, x₁] by (cosh(x₁/2) − 1)), by up to +44 % in the Earth's twilight sky against the
    Monte Carlo truth (issue 13). A geometric mean is exact for an exponential and differs
    from the linear one by a relative w(1 − w)(ln hi/lo)²/2 only: 0.1 % at a ratio of 1.1,
    where daylight is.

    Parameters
    ----------
    lo, hi : ndarray
        The values at the lower and upper texel (broadcast together), any unit.
    w : ndarray
        The weight of ``hi``, in [0, 1] (broadcast with ``lo`` and ``hi``).

    Returns
    -------
    ndarray
        The interpolated values, in the unit of ``lo`` and ``hi``.
    """
    lo, hi = np.asarray(lo), np.asarray(hi)
    ok = (lo > 0) & (hi > 0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = np.asarray(hi / lo)
        if out.ndim and out.shape == np.broadcast_shapes(out.shape, np.shape(w)):
            # In place: this runs over the bake's multiple-scattering samples (tens of
            # millions of values per order), where each temporary costs a pass.
            np.log(out, out=out)
            out *= w
            np.exp(out, out=out)
            out *= lo
        else:
            out = lo * np.exp(np.log(out) * w)
    if ok.all():
        return out
    return np.where(ok, out, lo * (1 - w) + hi * w)


#: ε of :func:`log_cubic_blend`, as a fraction of the largest of its four values.
LOG_FLOOR = 0.01


def log_cubic_blend(values, w, floor: float = LOG_FLOOR):
    """Monotone cubic interpolation of ln(x + ε) between the middle two of four values at
    equally spaced texels (PCHIP: Fritsch & Carlson 1980, the slopes the harmonic mean of
    the neighbouring differences, 0 at an extremum), clipped to the middle two.

    The run time's blend of the 4D tables' μ_s texels (:func:`sample_4d_log_mu_s`,
    :func:`mie_core.runtime.evaluate.lookup_4d`). The twilight sky falls exponentially as
    the sun sinks, and ever faster (the planet's shadow rises under the sunlit layer): ln L
    is smooth and concave in μ_s. Against the direct single-scattering integral between the
    production tier's μ_s texels (Earth 5.5° after sunset, zenith / 60° away from the sun;
    Mars 4.7°): the linear blend +23 % / +52 %, Mars +12 % / +29 %; log-linear −4 % / −8 %,
    Mars −5 % / −8 %; this −0.3 % / −3 %, Mars +0.6 % / −0.8 %. ε = ``floor`` × the
    largest value keeps it continuous where a texel is 0 (a point in the shadow at one
    texel, lit at the next: a pure log jumps there, by 30 % between neighbouring directions
    of a Martian twilight sky); values with x + ε ≤ 0 (a negative RGB channel) blend
    linearly.

    Parameters
    ----------
    values : sequence of 4 ndarray
        The values at texels i − 1, i, i + 1, i + 2 (broadcast together), any unit.
    w : ndarray
        The weight of texel i + 1, in [0, 1] (broadcast with the values).
    floor : float, optional
        ε as a fraction of the largest |value|.

    Returns
    -------
    ndarray
        The interpolated values, in the unit of ``values``.
    """
    v = [np.asarray(x, float) for x in values]
    eps = floor * np.maximum.reduce([np.abs(x) for x in v])
    ok = np.logical_and.reduce([x + eps > 0 for x in v])
    y = [np.log(np.where(ok, x + eps, 1.0)) for x in v]
    d0, d1, d2 = y[1] - y[0], y[2] - y[1], y[3] - y[2]

    def slope(a, b):
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(a * b > 0, 2.0 * a * b / (a + b), 0.0)

    t = np.asarray(w, float)
    t2 = t * t
    t3 = t2 * t
    # Cubic Hermite basis on [i, i + 1], unit spacing.
    ln = ((2 * t3 - 3 * t2 + 1) * y[1] + (t3 - 2 * t2 + t) * slope(d0, d1)
          + (3 * t2 - 2 * t3) * y[2] + (t3 - t2) * slope(d1, d2))
    out = np.clip(np.exp(ln) - eps, np.minimum(v[1], v[2]), np.maximum(v[1], v[2]))
    return np.where(ok, out, v[1] * (1 - t) + v[2] * t)


def cubic_stencil(u, n: int):
    """The four texel-centre coordinates around texel-centred coordinate u on an axis of n
    texels (texels i − 1 … i + 2, clamped to the axis) and the weight of texel i + 1: the
    stencil of :func:`log_cubic_blend`, shared by :func:`sample_4d_log_mu_s` and
    :func:`mie_core.runtime.evaluate.lookup_4d`.

    Parameters
    ----------
    u : array_like
        Texture coordinate in [0, 1].
    n : int
        Texels on the axis (at least 2).

    Returns
    -------
    coords : list of 4 ndarray
        Texel-centre coordinates (at each the axis filter returns that texel alone).
    w : ndarray
        The weight of the third, in [0, 1].
    """
    i, w = axis_index(u, n)
    return [(np.clip(i + k, 0, n - 1) + 0.5) / n for k in (-1, 0, 1, 2)], w


def sample_4d_log_mu_s(table: np.ndarray, uvwz) -> np.ndarray:
    """:func:`sample_4d` with the μ_s axis blended by :func:`log_cubic_blend` of the four
    texels around the coordinate (the others linear).

    Parameters
    ----------
    table : ndarray, shape (n_r, n_μ, n_μs, n_ν, C)
        The unpacked 4D table.
    uvwz : sequence of 4 array_like
        ``(u_ν, u_μs, u_μ, u_r)`` as for :func:`sample_4d`.

    Returns
    -------
    ndarray, shape (..., C)
        The interpolated values.
    """
    u_nu, u_mu_s, u_mu, u_r = uvwz
    coords, w = cubic_stencil(u_mu_s, table.shape[2])
    values = [sample_4d(table, (u_nu, c, u_mu, u_r)) for c in coords]
    return log_cubic_blend(values, w[..., None])


def blend_r_slices(values, i0, w, n: int) -> np.ndarray:
    """The run time's blend of four r slices of a 4D table (texels i0 − 1 … i0 + 2 of n,
    clamped): :func:`log_cubic_blend`, but linear in the interval below the top slice.

    The sky's light falls exponentially with altitude, and Bruneton's r axis (uniform in
    ρ = √(r² − R²)) spaces its texels ever wider upwards, so the log blends it; at the top
    of the atmosphere, though, the light of an upward ray falls *linearly* to 0 with the
    ray's length, and a log there underestimates it (Mars 4.5 km below the top −73 %;
    linear +54 %, a faint sky against space).

    Parameters
    ----------
    values : sequence of 4 ndarray, shape (..., C)
        The values on the four slices, any unit.
    i0 : ndarray of int, shape (...)
        The lower slice (:func:`axis_index`).
    w : ndarray, shape (...)
        The weight of slice i0 + 1, in [0, 1].
    n : int
        Slices on the axis.

    Returns
    -------
    ndarray, shape (..., C)
        The blended values, in the unit of ``values``.
    """
    w = np.asarray(w, float)[..., None]
    out = log_cubic_blend(values, w)
    top = np.asarray(i0)[..., None] + 1 >= n - 1
    if np.any(top):
        out = np.where(top, values[1] * (1.0 - w) + values[2] * w, out)
    return out


def sample_4d_log_cubic(table: np.ndarray, uvwz) -> np.ndarray:
    """:func:`sample_4d_log_mu_s` with the four r slices around the coordinate blended by
    :func:`blend_r_slices`: the run time's lookup of the spectral reference
    (:mod:`mie_core.runtime.spectral_sky`), as :func:`mie_core.runtime.evaluate.lookup_4d`
    with ``log_cubic`` (why: there). On an r texel (an observer on the ground) one slice.
    Parameters and result as :func:`sample_4d_log_mu_s`'s.
    """
    u_nu, u_mu_s, u_mu, u_r = uvwz
    n = table.shape[0]
    i0, w = axis_index(u_r, n)
    if not np.any(w):
        return sample_4d_log_mu_s(table, (u_nu, u_mu_s, u_mu, (i0 + 0.5) / n))
    values = [sample_4d_log_mu_s(table, (u_nu, u_mu_s, u_mu, (np.clip(i0 + k, 0, n - 1) + 0.5) / n))
              for k in (-1, 0, 1, 2)]
    return blend_r_slices(values, i0, w, n)


def sample_4d_directions(table: np.ndarray, uvwz, chunk: int = 64) -> np.ndarray:
    """:func:`sample_4d` at many directions (μ, ν) from each of a set of points (r, μ_s).

    The lookup of a scattering order's radiance over a sphere of directions, at the points
    where the multiple-scattering iteration gathers it: each point's (r, μ_s) filter is done
    once, on its whole (μ, ν) slice, and shared by all its directions, which leaves 4
    gathered corners per direction instead of 16. Same values as :func:`sample_4d`.

    Parameters
    ----------
    table : ndarray, shape (n_r, n_μ, n_μs, n_ν, C)
        The unpacked 4D table.
    uvwz : sequence of 4 array_like
        ``(u_ν, u_μs, u_μ, u_r)`` in [0, 1]: u_ν and u_μ of shape (P, Q) (Q directions
        from each of P points), u_μs and u_r of shape (P, 1) or (P,).
    chunk : int, optional
        Points filtered at a time (memory: chunk · n_μ · n_ν · C values).

    Returns
    -------
    ndarray, shape (P, Q, C)
        The interpolated values.
    """
    n_r, n_mu, n_mu_s, n_nu, c = table.shape
    u_nu, u_mu_s, u_mu, u_r = (np.asarray(a, float) for a in uvwz)
    n_p = u_mu.shape[0]
    i_r, f_r = axis_index(u_r.reshape(n_p), n_r)
    i_s, f_s = axis_index(u_mu_s.reshape(n_p), n_mu_s)
    i_m, f_m = axis_index(u_mu, n_mu)
    i_n, f_n = axis_index(u_nu, n_nu, centred=False)
    f_m = f_m.astype(table.dtype)
    f_n = f_n.astype(table.dtype)
    by_r_mu_s = np.moveaxis(table, 2, 1)                     # (n_r, n_μs, n_μ, n_ν, C)
    out = np.empty(u_mu.shape + (c,), table.dtype)
    for p0 in range(0, n_p, chunk):
        ps = slice(p0, min(p0 + chunk, n_p))
        a, b = i_r[ps], i_s[ps]
        wr = f_r[ps].astype(table.dtype)[:, None, None, None]
        ws = f_s[ps].astype(table.dtype)[:, None, None, None]
        slab = lerp_in_place(lerp_in_place(by_r_mu_s[a, b], by_r_mu_s[a, b + 1], ws),
                             lerp_in_place(by_r_mu_s[a + 1, b], by_r_mu_s[a + 1, b + 1], ws), wr)
        flat = slab.reshape(-1, c)
        base = (np.arange(slab.shape[0])[:, None] * n_mu + i_m[ps]) * n_nu + i_n[ps]
        # The weights repeated over C: a product with a weight broadcast along the
        # innermost axis runs numpy's loop C values at a time, 2.6× slower (C = 15).
        fm = np.repeat(f_m[ps][..., None], c, axis=-1)
        fn = np.repeat(f_n[ps][..., None], c, axis=-1)
        lo = lerp_in_place(np.take(flat, base, axis=0), np.take(flat, base + 1, axis=0), fn)
        hi = lerp_in_place(np.take(flat, base + n_nu, axis=0),
                           np.take(flat, base + n_nu + 1, axis=0), fn)
        out[ps] = lerp_in_place(lo, hi, fm)
    return out


def pack_4d(table: np.ndarray) -> np.ndarray:
    """Pack a 4D table ``[r, μ, μ_s, ν, C]`` into a 2D image ``[r·μ, ν·μ_s, C]``.

    Tile (i_ν, i_r) holds the (μ_s across, μ up) slice; see
    :func:`mie_core.atmosphere.parametrisation.packed_scattering_coords` for the lookup.

    Parameters
    ----------
    table : ndarray, shape (n_r, n_μ, n_μs, n_ν, C)
        The 4D table.

    Returns
    -------
    ndarray, shape (n_r·n_μ, n_ν·n_μs, C)
        The packed image.
    """
    n_r, n_mu, n_mu_s, n_nu, c = table.shape
    return table.transpose(0, 1, 3, 2, 4).reshape(n_r * n_mu, n_nu * n_mu_s, c)


def unpack_4d(image: np.ndarray, n_r: int, n_mu: int, n_mu_s: int, n_nu: int) -> np.ndarray:
    """Inverse of :func:`pack_4d`.

    Parameters
    ----------
    image : ndarray, shape (n_r·n_μ, n_ν·n_μs, C)
        The packed image.
    n_r, n_mu, n_mu_s, n_nu : int
        The table sizes in r, μ, μ_s and ν.

    Returns
    -------
    ndarray, shape (n_r, n_μ, n_μs, n_ν, C)
        The 4D table.
    """
    c = image.shape[-1]
    return image.reshape(n_r, n_mu, n_nu, n_mu_s, c).transpose(0, 1, 3, 2, 4)


def axis_index(u, n: int, centred: bool = True):
    """Lower texel index and interpolation weight of texture coordinate u on one axis.

    The axis filter of :func:`sample_4d`, for callers that interpolate some axes of a 4D
    table once and share the result (the multiple-scattering ray march).

    Parameters
    ----------
    u : array_like
        Texture coordinate in [0, 1].
    n : int
        Texels on the axis (at least 2).
    centred : bool, optional
        Texel-centred coordinates (r, μ, μ_s: texel i at (i + 0.5)/n); otherwise the
        samples lie at both ends (ν: sample i at i/(n − 1)).

    Returns
    -------
    i0 : ndarray of intp
        The lower texel, in [0, n − 2].
    frac : ndarray
        The weight of texel i0 + 1, in [0, 1].
    """
    u = np.asarray(u, float)
    x = np.clip(u * n - 0.5 if centred else u * (n - 1), 0.0, n - 1.0)
    # A coordinate within round-off of a texel is that texel (weight exactly 0), so a
    # lookup at the grid's own texels filters nothing on that axis.
    x = np.where(np.abs(x - np.round(x)) < 1e-9, np.round(x), x)
    i0 = np.minimum(np.floor(x).astype(np.intp), n - 2)
    return i0, x - i0


def sample_4d(table: np.ndarray, uvwz, geometric_mu_s: bool = False) -> np.ndarray:
    """Quadrilinear lookup in an unpacked 4D table ``[r, μ, μ_s, ν, C]`` at Bruneton texture
    coordinates.

    The μ coordinate of a ray stays inside its half of the table (ground or sky), because the
    parametrisation maps each half onto its own texel centres, so the filter never blends
    light from below the horizon with light from above it.

    Parameters
    ----------
    table : ndarray, shape (n_r, n_μ, n_μs, n_ν, C)
        The unpacked 4D table.
    uvwz : sequence of 4 array_like
        ``(u_ν, u_μs, u_μ, u_r)`` in [0, 1] (as
        :func:`mie_core.atmosphere.parametrisation.scattering_uvwz` returns them: texel
        centres for r, μ, μ_s; ν samples at both ends), broadcast together.
    geometric_mu_s : bool, optional
        Interpolate between the two μ_s texels with :func:`lerp_geometric` (the others
        linearly): for the bake's orders ≥ 2, whose twilight falls exponentially with μ_s.
        The renderer's lookups stay linear (the hardware filter).

    Returns
    -------
    ndarray, shape (..., C)
        The interpolated values.
    """
    n_r, n_mu, n_mu_s, n_nu, c = table.shape
    u_nu, u_mu_s, u_mu, u_r = uvwz
    idx, frac = zip(axis_index(u_r, n_r), axis_index(u_mu, n_mu), axis_index(u_mu_s, n_mu_s),
                    axis_index(u_nu, n_nu, centred=False))
    # An axis whose every coordinate sits on a texel (the multiple-scattering gather looks
    # up at the grid's own r and μ_s; the full grid's resampling of the orders ≥ 2 at the
    # same r and ν texels) needs only one corner: 4 or 8 gathers, not 16. The last texel
    # of an axis comes as the one below it with weight 1: that corner is taken instead
    # (the resampling's sky rays, ν on its texels: 8 → 4 gathers).
    idx, frac = list(idx), list(frac)
    on_texel = []
    for axis, f in enumerate(frac):
        top = f == 1.0
        on = bool(np.all((f == 0.0) | top))
        if on and top.any():
            idx[axis] = idx[axis] + top
            frac[axis] = np.zeros_like(f)
        on_texel.append(on)
    strides = (n_mu * n_mu_s * n_nu, n_mu_s * n_nu, n_nu, 1)
    flat = table.reshape(-1, c)
    base = sum(i * s for i, s in zip(idx, strides))
    geometric = geometric_mu_s and not on_texel[2]
    # With geometric_mu_s the two μ_s faces are filtered apart (out[0] lower, out[1] upper)
    # and then combined; otherwise both accumulate into out[0] with the μ_s weight.
    out = np.zeros((2 if geometric else 1,) + base.shape + (c,), dtype=table.dtype)
    frac = [f.astype(table.dtype) for f in frac]
    for corner in range(16):
        if any((corner >> axis) & 1 and on_texel[axis] for axis in range(4)):
            continue
        offset = 0
        weight = 1.0
        for axis in range(4):
            if on_texel[axis]:
                continue
            bit = (corner >> axis) & 1
            offset = offset + bit * strides[axis]
            if axis == 2 and geometric:
                continue
            weight = weight * (frac[axis] if bit else 1.0 - frac[axis])
        face = (corner >> 2) & 1 if geometric else 0
        out[face] += (np.take(flat, base + offset, axis=0)
                      * np.asarray(weight, table.dtype)[..., None])
    if geometric:
        return lerp_geometric(out[0], out[1], frac[2][..., None])
    return out[0]
