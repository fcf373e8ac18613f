"""Mie theory for a homogeneous sphere, vectorised over size parameters and angles.

Conventions follow Bohren & Huffman (1983), *Absorption and Scattering of Light by Small
Particles* (BH), chapter 4: time dependence exp(-iωt), complex refractive index relative
to the medium ``m = n + ik`` with ``k >= 0`` for absorption, size parameter ``x = 2πr/λ``
(``r`` the radius and ``λ`` the wavelength in the medium, both in metres; ``x`` itself is
dimensionless), scattering angle ``θ`` in radians with ``θ = 0`` forward.

Definitions (BH eqs. 4.56, 4.61, 4.62, 4.74):

- Q_ext = 2/x² Σ (2n+1) Re(a_n + b_n)
- Q_sca = 2/x² Σ (2n+1) (|a_n|² + |b_n|²)
- Q_abs = Q_ext − Q_sca
- Q_back = 1/x² |Σ (2n+1) (−1)^n (a_n − b_n)|²  (so that Q_back = 4|S1(π)|²/x²)
- g = 4/(x² Q_sca) Σ [n(n+2)/(n+1) Re(a_n a*_{n+1} + b_n b*_{n+1})
  + (2n+1)/(n(n+1)) Re(a_n b*_n)]
- S1(θ) = Σ (2n+1)/(n(n+1)) (a_n π_n + b_n τ_n), S2(θ) = Σ (2n+1)/(n(n+1)) (a_n τ_n + b_n π_n)
  (BH eq. 4.74), with Re S(0) = x² Q_ext / 4 (optical theorem, BH eq. 4.76).
- unpolarised intensity i(θ) = (|S1|² + |S2|²)/2 with ∫ i dΩ = π x² Q_sca, so
  ``i/(π x² Q_sca)`` is a phase function [1/sr] normalised to 1 over the sphere.

Numerics (what keeps it exact and stable from x = 1e-6 to 2e4 and m up to 10+10i):

- Term count ``N = x + 6 x^(1/3) + 4``, a little above Wiscombe's (1980, "Improved Mie
  scattering algorithms", Appl. Opt. 19, 1505) ``x + 4.05 x^(1/3) + 2``: measured here,
  Wiscombe's count leaves Q_back of a rain drop (x = 1000, m = 1.33) wrong by 1.7e-6
  relative (the terms just above x carry the glory/surface-wave part of backscatter);
  about 20 more terms converge it to round-off. Q_ext and Q_sca are unaffected.
- Logarithmic derivative D_n(mx) by downward recurrence (BH eq. 4.89; Wiscombe 1980
  eq. 20), started at ``max(N, |mx|) + 16 + 15|mx|^(1/3)``. The classic start
  ``max(N, |mx|) + 15`` of BHMIE leaves the error of the arbitrary starting value undamped
  for weakly absorbing spheres with |mx| >> 1 (rain drops): below n ≈ |mx| the recurrence
  neither grows nor damps errors, so they must already be at round-off when n reaches
  |mx|, which needs a start about c·|mx|^(1/3) above it (the width of the turning-point
  region of the Bessel functions).
- ψ_n(x) by upward recurrence (stable up to N for x ≳ 1), but by its power series for
  x < 1, where upward recurrence loses about ε/x² (Wiscombe 1980, Sec. III); χ_n(x) by
  upward recurrence (always stable, it grows).
- The coefficients are written as ``a_n = 1/(1 − i u_n)`` with
  ``u_n = (Aχ_n − χ_{n−1})/(Aψ_n − ψ_{n−1})`` (from BH eq. 4.88 with ξ_n = ψ_n − iχ_n).
  Then Re a_n = (1 + Im u_n)|a_n|², |a_n|² = 1/|1 − iu_n|² and the absorbed part
  Re a_n − |a_n|² = Im u_n |a_n|² come out without cancellation: tiny particles keep full
  relative precision in Q_ext (≈ x⁴ for real m, where Re a_1 ≈ |a_1|² ≈ x⁶) and Q_abs is
  summed directly instead of as a difference Q_ext − Q_sca. They are formed in real
  arithmetic as a = Q/R, R = Q − iP (Q = Aψ_n − ψ_{n−1}, P = Aχ_n − χ_{n−1}), in blocks
  of term rows that stay in cache: the same quantities without a complex division.
- Amplitudes S1, S2 by matrix products of the coefficient table with the angular
  functions π_n(cos θ), τ_n(cos θ) (BH eqs. 4.46–4.47); sums/differences
  S1 ± S2 = Σ c_n (a_n ± b_n)(π_n ± τ_n) halve the work. The angular functions are made
  once per call, or once for several calls on the same angles, and shared by all spheres
  (:class:`AngularFunctions`); the spheres go through in groups of similar term count,
  each reduced to its results before the next is made, so memory stays bounded (rain's
  30 000 drops at 1 270 angles: ~190 MB) whatever the count.
- Size-distribution tables (``weights=`` with an ``AngularFunctions(single=True)``, as
  :mod:`mie_core.optics.particles` makes) form those sums in float32: BLAS runs them 2.5×
  faster (146 against 58 GFLOP/s on the 2-core VM), and the rounding they add (|S|²
  within ~4e-6 of miepython's float64 per drop, the presets' phase tables within 7e-7 of
  the float64 sums) is far below the radius quadrature's tolerance (2e-3 in β, 1e-2 in
  ∫|ΔP| dΩ). The coefficients, the weighted sum over radii and single spheres' amplitudes
  stay float64 (8+ digits against Wiscombe's tables and miepython).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mie_core.errors import MieSkyError

__all__ = [
    "MieResult",
    "term_count",
    "mie_coefficients",
    "mie_efficiencies",
    "mie_amplitudes",
    "mie_sphere",
    "mie_batch",
    "AngularFunctions",
]

#: Largest size parameter accepted (the validated range ends at 2e4; a little headroom).
X_MAX = 1.0e5
#: Smallest size parameter: below it x² and the series' 1/xⁿ terms leave the float range
#: (Q_ext would silently underflow to 0 or become NaN).
X_MIN = 1.0e-30
#: Largest |m|·x: the downward recurrence of D_n(mx) starts at n ≈ |m|x, so its cost grows
#: linearly with |m|·x (about 1 s at 1e6 on one core); beyond this no physical sphere of
#: the presets' materials lies (water at x = 1e5 is 1.3e5).
MX_MAX = 1.0e6
#: Below this size parameter ψ_n(x) comes from its power series (upward recurrence loses
#: about ε/x² there).
_X_SERIES = 1.0
#: Terms per block of the angular functions π_n, τ_n.
_BLOCK = 1024
#: Bytes of angular functions kept for reuse by every group (see AngularFunctions): rain's
#: 7 200 terms at ~1 270 angles fit.
_TABLE_BYTES = 160_000_000
#: Upper bound on (elements × terms) in one coefficient group: a group's working arrays are
#: about 100 bytes per cell, so this bounds them to ~80 MB, small enough to stay cached.
_GROUP_CELLS = 800_000
#: Elements per block of term rows in which a group's coefficients are formed (~256 KB
#: per temporary array).
_ROW_CELLS = 32_768


@dataclass(frozen=True)
class MieResult:
    """Results of :func:`mie_sphere` (arrays broadcast over the inputs' shape ``S``).

    Attributes
    ----------
    qext, qsca, qabs, qback : ndarray, shape S
        Efficiencies for extinction, scattering, absorption and backscattering
        (dimensionless, cross-section over πr²; Q_back per BH eq. 4.82 convention
        ``4|S1(π)|²/x²``).
    g : ndarray, shape S
        Asymmetry parameter <cos θ> (dimensionless).
    theta : ndarray, shape (T,) or None
        Scattering angles [rad] of the amplitudes.
    s1, s2 : ndarray, shape S + (T,), complex, or None
        Amplitude functions (dimensionless, BH normalisation).
    """

    qext: np.ndarray
    qsca: np.ndarray
    qabs: np.ndarray
    qback: np.ndarray
    g: np.ndarray
    theta: np.ndarray | None = None
    s1: np.ndarray | None = None
    s2: np.ndarray | None = None

    @property
    def intensity(self) -> np.ndarray | None:
        """Unpolarised intensity i(θ) = (|S1|² + |S2|²)/2 (dimensionless)."""
        if self.s1 is None:
            return None
        return 0.5 * (np.abs(self.s1) ** 2 + np.abs(self.s2) ** 2)


# ------------------------------------------------------------------------------------------
# input checks
# ------------------------------------------------------------------------------------------

def _check_m_x(m, x):
    try:
        m = np.asarray(m, dtype=complex)
        x = np.asarray(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise MieSkyError(f"refractive index m and size parameter x must be numbers, got "
                          f"m={m!r}, x={x!r}") from exc
    if x.size == 0 or m.size == 0:
        raise MieSkyError("size parameter x and refractive index m must not be empty")
    if not np.all(np.isfinite(x)) or np.any(x < X_MIN) or np.any(x > X_MAX):
        bad = x[~(np.isfinite(x) & (x >= X_MIN) & (x <= X_MAX))].ravel()[0]
        raise MieSkyError(f"size parameter x = {float(bad)!r} is not allowed: it must be a "
                          f"finite number with {X_MIN:g} <= x <= {X_MAX:g} (x = 2πr/λ)")
    ok = np.isfinite(m.real) & np.isfinite(m.imag) & (m.real > 0) & (m.imag >= 0)
    if not np.all(ok):
        bad = m[~ok].ravel()[0]
        raise MieSkyError(f"refractive index m = {bad!r} is not allowed: it must be finite "
                          f"with real part > 0 and imaginary part >= 0 (m = n + ik, k >= 0 "
                          f"absorbs)")
    try:
        m, x = np.broadcast_arrays(m, x)
    except ValueError as exc:
        raise MieSkyError(f"shapes of m {m.shape} and x {x.shape} do not broadcast") from exc
    mx = np.abs(m) * x
    if np.any(mx > MX_MAX):
        i = int(np.argmax(mx))
        raise MieSkyError(f"|m|·x = {float(mx.ravel()[i]):.3g} (m = {complex(m.ravel()[i])}, "
                          f"x = {float(x.ravel()[i]):g}) is beyond the admissible {MX_MAX:g}: "
                          "the Mie series' cost grows with |m|·x")
    return m, x


def _check_theta(theta):
    try:
        theta = np.atleast_1d(np.asarray(theta, dtype=float))
    except (TypeError, ValueError) as exc:
        raise MieSkyError(f"scattering angles must be numbers in radians, got {theta!r}") from exc
    if theta.ndim != 1 or theta.size == 0:
        raise MieSkyError("scattering angles must be a non-empty 1-D list [rad]")
    if not np.all(np.isfinite(theta)) or np.any(theta < 0) or np.any(theta > np.pi + 1e-12):
        raise MieSkyError(f"scattering angles must lie in [0, π] rad, got values from "
                          f"{np.nanmin(theta)!r} to {np.nanmax(theta)!r}")
    return np.clip(theta, 0.0, np.pi)


def term_count(x) -> np.ndarray:
    """Number of terms of the Mie series: ``floor(x + 6 x^(1/3) + 4)``.

    Wiscombe's (1980) ``x + 4.05 x^(1/3) + 2`` with a margin that makes Q_back and the
    backward amplitudes converge to round-off (see module notes).

    Parameters
    ----------
    x : array_like
        Size parameter 2πr/λ (dimensionless).

    Returns
    -------
    ndarray of int
        Terms N ≥ 2 (dimensionless).
    """
    x = np.asarray(x, dtype=float)
    return np.floor(x + 6.0 * np.cbrt(x) + 4.0).astype(np.int64)


# ------------------------------------------------------------------------------------------
# coefficients
# ------------------------------------------------------------------------------------------

def _psi_series(x: np.ndarray, nmax: int) -> np.ndarray:
    """ψ_n(x) = x j_n(x) for n = 0..nmax by the power series of j_n (x < ~1).

    j_n(x) = x^n/(2n+1)!! Σ_k (−x²/2)^k / (k! (2n+3)(2n+5)...(2n+2k+1))
    (Abramowitz & Stegun 10.1.2). Returns shape (nmax+1, K).
    """
    out = np.empty((nmax + 1, x.size))
    z = -0.5 * x * x
    lead = x.copy()  # x^(n+1)/(2n+1)!!, n = 0
    for n in range(nmax + 1):
        if n > 0:
            lead = lead * x / (2 * n + 1)
        term = np.ones_like(x)
        total = np.ones_like(x)
        for k in range(1, 30):  # x < 1: |term| < (1/2)^k / k!, 30 terms is far below ε
            term = term * z / (k * (2 * n + 2 * k + 1))
            total += term
        out[n] = lead * total
    return out


def _e_downward(z: np.ndarray, nstart: int, nmax: int) -> np.ndarray:
    """E_n(z) = D_n(z) - (n+1)/z for n = 1..nmax by downward recurrence from E_nstart = 0.

    E_{n-1} = -z / (2n + 1 + z E_n) (BH eq. 4.89 rewritten). Returns (nmax, K) complex.
    Real z (a non-absorbing sphere) recur in real arithmetic: the same values (a complex
    operation with zero imaginary parts is exact in its real part), a quarter of the work.
    """
    K = z.size
    kind = float if not np.any(np.asarray(z).imag) else complex
    z = np.asarray(z).real if kind is float else z
    out = np.empty((nmax + 1, K), dtype=kind)
    mz = -z
    t = np.empty(K, dtype=kind)
    e = np.zeros(K, dtype=kind)
    # in place, three array operations a step: the loop runs ~1.4 N times per group, on
    # rows of a few hundred spheres, so it costs its per-call overhead more than
    # arithmetic; 2n + 1 is added as a one-element array (numpy's scalar path costs a
    # microsecond more per call)
    top = max(nstart, nmax + 1)
    odd = list((2.0 * np.arange(top + 1) + 1.0).astype(kind).reshape(-1, 1))
    for n in range(top, 0, -1):
        np.multiply(z, e, out=t)
        t += odd[n]
        e = out[n - 1] if n - 1 <= nmax else e
        np.divide(mz, t, out=e)
    return out[1:].astype(complex, copy=False)


def _products(a, b, c, d, scale, sign):
    """(a·b + sign·c·d)·scale, element-wise, with one temporary besides the result."""
    out = a * b
    cd = c * d
    if sign < 0:
        out -= cd
    else:
        out += cd
    out *= scale
    return out


def _coefficient_group(m: np.ndarray, x: np.ndarray, nmax: int):
    """Mie coefficients and per-term sums for one group of spheres, n = 1..nmax.

    Returns (a, b, ext, sca, absn), each (nmax, K): a, b complex; ext, sca, absn real
    per-term contributions Re(a)+Re(b), |a|²+|b|², (Re a − |a|²)+(Re b − |b|²). Terms
    beyond each sphere's own term count are exactly zero. Terms run along the first axis
    (the recurrences' order), so every row is contiguous.
    """
    K = x.size
    mx = m * x
    amx = np.abs(mx)
    nst = term_count(x)
    nstart = int(np.max(np.maximum(nst, amx) + 16 + 15 * np.cbrt(amx)))
    nstart = max(nstart, nmax + 1)

    # D_n(mx) by downward recurrence (BH 4.89), written for E_n(z) = D_n(z) - (n+1)/z:
    # D_{n-1} = n/z - 1/(D_n + n/z)  <=>  E_{n-1} = -z / (2n + 1 + z E_n),  E_nstart = 0.
    # Same recurrence, but the singular part (n+1)/z is kept out, so that for small x
    # the differences D_n(mx)/m - D_n(x) and m D_n(mx) - D_n(x) below are formed
    # without the cancellation of two ~n/x terms (a relative loss of about 1/x²).
    D = _e_downward(mx, nstart, nmax)                 # E_1 .. E_nmax (nmax, K)
    small = x < _X_SERIES
    Em = D[:, small].copy() if np.any(small) else None
    n_col = np.arange(1, nmax + 1)[:, None].astype(float)
    D += (n_col + 1) * (1.0 / mx)[None, :]            # now D_n(mx)

    # ψ_n(x), χ_n(x), n = 0..nmax (BH 4.92 recurrences; χ_n = -x y_n), side by side in one
    # array (the same recurrence: three array operations a step instead of five).
    # rows n = -1..nmax (row 0 holds n = -1), filled in place
    pc = np.empty((nmax + 2, 2 * K))
    with np.errstate(over="ignore", invalid="ignore"):
        pc[0, :K], pc[1, :K] = np.cos(x), np.sin(x)    # ψ_{-1}, ψ_0
        pc[0, K:], pc[1, K:] = -np.sin(x), np.cos(x)   # χ_{-1}, χ_0
        xinv = 1.0 / x
        xinv2 = np.concatenate([xinv, xinv])
        f = np.empty(2 * K)
        odd = list((2.0 * np.arange(nmax + 1) - 1.0).reshape(-1, 1))   # 2n − 1 (see above)
        for n in range(1, nmax + 1):
            np.multiply(xinv2, odd[n], out=f)
            np.multiply(f, pc[n], out=pc[n + 1])
            pc[n + 1] -= pc[n - 1]
    psi, chi = pc[1:, :K], pc[1:, K:]
    if Em is not None:
        psi[:, small] = _psi_series(x[small], nmax)

    if Em is not None:
        xs, ms = x[small], m[small]
        Ex = _e_downward(xs.astype(complex), int(np.max(term_count(xs))) + 40, nmax)
    a = np.empty((nmax, K), dtype=complex)
    b = np.empty((nmax, K), dtype=complex)
    sca = np.empty((nmax, K))
    absn = np.empty((nmax, K))
    # rows of terms in blocks of ~_ROW_CELLS elements: the dozen temporaries of one block
    # stay in cache instead of each streaming the whole (nmax, K) table through memory
    rows = max(1, _ROW_CELLS // K)
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        for n0 in range(0, nmax, rows):
            n1 = min(nmax, n0 + rows)
            nc = n_col[n0:n1]
            Dr, Di = D.real[n0:n1], D.imag[n0:n1]
            ps, ps1 = psi[n0 + 1:n1 + 1], psi[n0:n1]      # ψ_n, ψ_{n−1}
            ch, ch1 = chi[n0 + 1:n1 + 1], chi[n0:n1]      # χ_n, χ_{n−1}
            keep = nc <= nst[None, :]
            for factor, out in ((1.0 / m, a), (m, b)):
                # A = D_n(mx)/m + n/x for a_n, m D_n(mx) + n/x for b_n (BH 4.88)
                Ar = Dr * factor.real
                Ar -= Di * factor.imag
                Ar += nc * xinv
                Ai = Dr * factor.imag
                Ai += Di * factor.real
                # numerator Q = A ψ_n − ψ_{n−1} and P = A χ_n − χ_{n−1}, real and imaginary
                # parts apart (ψ, χ are real): u = P/Q and a = 1/(1 − iu) = Q/R with
                # R = Q − iP, so no complex division is formed
                Qr = Ar * ps
                Qr -= ps1
                Qi = Ai * ps
                if Em is not None:
                    # small x: Q = ψ_n (m E_n(mx) − E_n(x)) for b_n,
                    # ψ_n ((n+1)(1−m²)/(m² x) + E_n(mx)/m − E_n(x)) for a_n, formed without
                    # the cancellation of two ~n/x terms
                    pss, Ems, Exs = ps[:, small], Em[n0:n1], Ex[n0:n1]
                    if factor is m:
                        qs = pss * (ms * Ems - Exs)
                    else:
                        qs = pss * ((nc + 1) * (1 - ms * ms) / (ms * ms * xs) + Ems / ms - Exs)
                    Qr[:, small] = qs.real
                    Qi[:, small] = qs.imag
                Pr = Ar * ch
                Pr -= ch1
                Pi = Ai * ch
                Rr = Qr + Pi
                Ri = Qi - Pr
                inv = Rr * Rr
                inv += Ri * Ri
                np.divide(1.0, inv, out=inv)
                # a = Q conj(R)/|R|²; |a|² = |Q|²/|R|²; the absorbed part
                # Re a − |a|² = Im u |a|² = (P_i Q_r − P_r Q_i)/|R|², formed directly
                re = _products(Qr, Rr, Qi, Ri, inv, 1.0)
                im = _products(Qi, Rr, Qr, Ri, inv, -1.0)
                a2 = _products(Qr, Qr, Qi, Qi, inv, 1.0)
                ab = _products(Pi, Qr, Pr, Qi, inv, -1.0)
                # terms beyond the sphere's count, and non-finite ones (overflowed ψ, χ
                # far beyond x; their a, b are 0 to round-off), give exact zeros
                bad = re + im
                bad += a2
                bad += ab
                bad = ~(keep & np.isfinite(bad))
                for arr in (re, im, a2, ab):
                    arr[bad] = 0.0
                out.real[n0:n1] = re
                out.imag[n0:n1] = im
                if factor is m:
                    sca[n0:n1] += a2
                    absn[n0:n1] = ab_a + ab
                else:
                    sca[n0:n1] = a2
                    ab_a = ab
    return a, b, sca + absn, sca, absn


def _groups(nst: np.ndarray, max_k: int | None = None):
    """Split element indices into groups of similar term count (sorted ascending).

    Each group holds at most :data:`_GROUP_CELLS` (elements × terms) and, if given,
    ``max_k`` elements.
    """
    order = np.argsort(nst, kind="stable")
    groups = []
    start = 0
    K = order.size
    while start < K:
        n0 = nst[order[start]]
        limit = max(int(n0 * 1.25) + 8, n0 + 8)
        stop = start + 1
        while stop < K and nst[order[stop]] <= limit:
            stop += 1
        # bound the memory of one group
        gmax = int(nst[order[stop - 1]])
        cap = max(1, _GROUP_CELLS // max(gmax, 1))
        if max_k is not None:
            cap = max(1, min(cap, max_k))
        for s in range(start, stop, cap):
            idx = order[s:min(stop, s + cap)]
            groups.append((idx, int(nst[idx].max())))
        start = stop
    return groups


def mie_coefficients(m, x, n_terms: int | None = None):
    """Mie coefficients a_n, b_n (BH eq. 4.88) for n = 1..N.

    Parameters
    ----------
    m : complex or array_like
        Relative refractive index n + ik (k ≥ 0), dimensionless.
    x : float or array_like
        Size parameter 2πr/λ (dimensionless), broadcast with ``m``.
    n_terms : int, optional
        Number of terms; default the largest Wiscombe count of the inputs. Terms beyond a
        sphere's own Wiscombe count are returned as 0.

    Returns
    -------
    a, b : ndarray, complex, shape S + (N,)
        Dimensionless coefficients; index 0 holds n = 1.
    """
    m, x = _check_m_x(m, x)
    shape = x.shape
    mf, xf = m.ravel(), x.ravel()
    N = int(term_count(xf).max()) if n_terms is None else int(n_terms)
    a = np.zeros((xf.size, N), dtype=complex)
    b = np.zeros((xf.size, N), dtype=complex)
    for idx, nmax in _groups(term_count(xf)):
        ga, gb, *_ = _coefficient_group(mf[idx], xf[idx], nmax)
        k = min(N, nmax)
        a[idx, :k] = ga[:k].T
        b[idx, :k] = gb[:k].T
    return a.reshape(shape + (N,)), b.reshape(shape + (N,))


# ------------------------------------------------------------------------------------------
# efficiencies and amplitudes
# ------------------------------------------------------------------------------------------

def _efficiencies_from(a, b, ext, sca, absn, x):
    """Q's and g for one group from per-term arrays (N, K).

    The sums over n are row products of (K, N) copies, so that each sphere's result does
    not depend on which other spheres share its group (a column product's round-off may).
    """
    N = a.shape[0]
    n = np.arange(1, N + 1, dtype=float)
    w = 2 * n + 1
    x2 = x * x
    qext = 2.0 / x2 * (np.ascontiguousarray(ext.T) @ w)
    qsca = 2.0 / x2 * (np.ascontiguousarray(sca.T) @ w)
    qabs = 2.0 / x2 * (np.ascontiguousarray(absn.T) @ w)
    sign = np.where(n % 2 == 0, 1.0, -1.0)  # (−1)^n
    back = np.ascontiguousarray((a - b).T) @ (w * sign)
    qback = np.abs(back) ** 2 / x2
    # asymmetry (BH 4.80 / Wiscombe 1980 eq. 11)
    c1 = n[:-1] * (n[:-1] + 2) / (n[:-1] + 1)
    # Re(a_n a*_{n+1}) = Re a_n Re a_{n+1} + Im a_n Im a_{n+1}: real products, no complex
    # temporaries
    ar, ai, br, bi = a.real, a.imag, b.real, b.imag
    cr = ar[:-1] * ar[1:]
    cr += ai[:-1] * ai[1:]
    cr += br[:-1] * br[1:]
    cr += bi[:-1] * bi[1:]
    cross = np.ascontiguousarray(cr.T) @ c1
    ab = ar * br
    ab += ai * bi
    self_ = np.ascontiguousarray(ab.T) @ (w / (n * (n + 1)))
    with np.errstate(invalid="ignore", divide="ignore"):
        g = 4.0 / (x2 * qsca) * (cross + self_)
    g = np.where(qsca > 0, g, 0.0)
    return qext, qsca, qabs, qback, g


class AngularFunctions:
    """p_n = π_n + τ_n and q_n = π_n − τ_n (BH 4.46–4.47) at fixed angles, n = 1, 2, ...

    Made in blocks of :data:`_BLOCK` terms as the spheres need them and kept while they fit
    in :data:`_TABLE_BYTES` (every group of spheres reuses them: the upward recurrence
    costs about as much per (n, θ) as 80 spheres' share of the angular sums); blocks
    beyond that budget are recomputed per group from the recurrence state saved at their
    start. One instance may serve several :func:`mie_batch` calls on the same angles
    (``angular=``): a size distribution's refinement levels share it.

    Parameters
    ----------
    theta : array_like, shape (T,)
        Scattering angles [rad] in [0, π].
    single : bool
        Keep p_n, q_n in float32 (recurred in float64, rounded once): the angular sums of
        :func:`mie_batch` then run as float32 BLAS products, 2.5× the float64 throughput.
        For size-distribution tables only (``weights=``), whose radius quadrature is
        converged to ~1e-3 while the rounding leaves ~1e-6 (module notes); single spheres'
        amplitudes need float64 and refuse such a table.
    """

    def __init__(self, theta, single: bool = False):
        self.theta = _check_theta(theta)
        mu = np.cos(self.theta)
        self.mu = mu
        T = mu.size
        self.dtype = np.dtype(np.float32 if single else np.float64)
        self.keep_blocks = max(1, _TABLE_BYTES // (2 * self.dtype.itemsize * _BLOCK * T))
        self.blocks = []                      # (p, q) of the kept blocks
        self.states = [(np.zeros(T), np.zeros(T))]   # (π_{n0-1}, π_{n0-2}) at block starts
        self.ready = 0                        # blocks computed so far (in order)

    def _compute(self, j, state):
        n0 = 1 + j * _BLOCK
        n1 = n0 + _BLOCK                      # whole blocks: valid for any term count
        mu = self.mu
        pim1, pim2 = state
        p = np.empty((n1 - n0, mu.size), self.dtype)
        q = np.empty((n1 - n0, mu.size), self.dtype)
        for i, n in enumerate(range(n0, n1)):
            if n == 1:
                pi = np.ones_like(mu)
            else:
                pi = ((2 * n - 1) / (n - 1)) * mu * pim1 - (n / (n - 1)) * pim2
            tau = n * mu * pi - (n + 1) * pim1
            np.add(pi, tau, out=p[i])             # rounded once into the table's dtype
            np.subtract(pi, tau, out=q[i])
            pim2, pim1 = pim1, pi
        return p, q, (pim1, pim2)

    def block(self, j):
        """(p, q) of block j, terms 1 + j·B .. (j + 1)·B, each (terms, T)."""
        while self.ready <= j:                # blocks are first made in order
            p, q, state = self._compute(self.ready, self.states[self.ready])
            self.states.append(state)
            if self.ready < self.keep_blocks:
                self.blocks.append((p, q))
            self.ready += 1
            if self.ready > j:
                return p, q
        if j < len(self.blocks):
            return self.blocks[j]
        p, q, _ = self._compute(j, self.states[j])
        return p, q


def _amplitude_sums(a, b, table: AngularFunctions):
    """[Re | Im] of S1 + S2 and S1 − S2, each (2K, T) real in the table's precision, for
    one group from its coefficients (N, K)."""
    N, K = a.shape
    n = np.arange(1, N + 1, dtype=float)[:, None]
    c = (2 * n + 1) / (n * (n + 1))
    # [Re | Im] side by side: one real BLAS product per sum, no complex upcast
    cp = np.empty((N, 2 * K), table.dtype)
    cm = np.empty((N, 2 * K), table.dtype)
    np.multiply(a.real + b.real, c, out=cp[:, :K])
    np.multiply(a.imag + b.imag, c, out=cp[:, K:])
    np.multiply(a.real - b.real, c, out=cm[:, :K])
    np.multiply(a.imag - b.imag, c, out=cm[:, K:])
    T = table.mu.size
    sp = np.zeros((2 * K, T), table.dtype)
    sm = np.zeros((2 * K, T), table.dtype)
    for j in range(0, (N + _BLOCK - 1) // _BLOCK):
        p, q = table.block(j)
        n0 = j * _BLOCK
        k = min(N - n0, p.shape[0])
        sp += cp[n0:n0 + k].T @ p[:k]
        sm += cm[n0:n0 + k].T @ q[:k]
    return sp, sm


def mie_batch(m, x, theta=None, weights=None, amplitudes=False, angular=None):
    """Mie optics of many spheres at once (the workhorse behind the other functions).

    Spheres are taken in groups of similar term count; each group's coefficients are
    computed, reduced to its results and dropped before the next, so memory stays bounded
    (about :data:`_TABLE_BYTES` for the angular functions plus one group's arrays).

    Parameters
    ----------
    m : array_like, complex, shape (K,)
        Relative refractive index n + ik per sphere (dimensionless); broadcast with ``x``.
    x : array_like, shape (K,)
        Size parameters 2πr/λ (dimensionless).
    theta : array_like, shape (T,), optional
        Scattering angles [rad] in [0, π].
    weights : array_like, shape (L, K), optional
        With ``theta``: return the weighted sums ``Σ_k weights[l, k] i_k(θ)`` of the
        unpolarised intensities (dimensionless) instead of per-sphere amplitudes; this is
        how size distributions are averaged without holding all amplitudes.
    amplitudes : bool
        With ``theta``: return S1, S2 per sphere.
    angular : AngularFunctions, optional
        The angular functions at ``theta``, to reuse from an earlier call (made here, in
        float64, if None); a ``single=True`` one makes the ``weights`` sums in float32
        (size-distribution tables) and is refused with ``amplitudes``.

    Returns
    -------
    dict
        ``qext, qsca, qabs, qback, g`` (K,); with ``amplitudes``: ``s1, s2`` (K, T)
        complex; with ``weights``: ``intensity_sums`` (L, T).
    """
    m, x = _check_m_x(m, x)
    mf, xf = m.ravel(), x.ravel()
    K = xf.size
    res = {k: np.empty(K) for k in ("qext", "qsca", "qabs", "qback", "g")}
    nst = term_count(xf)
    table = W = None
    max_k = None
    if theta is not None:
        theta = _check_theta(theta)
        T = theta.size
        if angular is None:
            table = AngularFunctions(theta)
        elif angular.theta.shape != theta.shape or np.any(angular.theta != theta):
            raise MieSkyError("angular was made for other angles than theta")
        else:
            table = angular
        if amplitudes and table.dtype != np.float64:
            raise MieSkyError("amplitudes need float64 angular functions: pass an "
                              "AngularFunctions made with single=False")
        # a group's angular sums (two (2K, T) real arrays) hold at most ~48 MB
        max_k = max(1, 48_000_000 // (32 * T))
        if weights is not None:
            W = np.asarray(weights, dtype=float)
            if W.ndim == 1:
                W = W[None, :]
            if W.shape[1] != K:
                raise MieSkyError(f"weights must have shape (L, {K}), got {W.shape}")
            res["intensity_sums"] = np.zeros((W.shape[0], T))
        if amplitudes:
            res["s1"] = np.empty((K, T), dtype=complex)
            res["s2"] = np.empty((K, T), dtype=complex)
    for idx, nmax in _groups(nst, max_k):
        a, b, ext, sca, absn = _coefficient_group(mf[idx], xf[idx], nmax)
        for key, val in zip(("qext", "qsca", "qabs", "qback", "g"),
                            _efficiencies_from(a, b, ext, sca, absn, xf[idx])):
            res[key][idx] = val
        del ext, sca, absn
        if table is None or (W is None and not amplitudes):
            continue
        sp, sm = _amplitude_sums(a, b, table)
        del a, b
        k = idx.size
        if W is not None:
            # the sum over radii in float64 (thousands of terms), whatever the sums' precision
            inten = np.square(sp, dtype=np.float64)
            inten += np.square(sm, dtype=np.float64)
            # |S+|² + |S-|² = Re² + Im² of both; i = (|S1|² + |S2|²)/2 = (|S+|² + |S-|²)/4
            res["intensity_sums"] += W[:, idx] @ (0.25 * (inten[:k] + inten[k:]))
            del inten
        if amplitudes:
            res["s1"][idx] = 0.5 * ((sp[:k] + sm[:k]) + 1j * (sp[k:] + sm[k:]))
            res["s2"][idx] = 0.5 * ((sp[:k] - sm[:k]) + 1j * (sp[k:] - sm[k:]))
    return res


def mie_efficiencies(m, x):
    """Efficiencies and asymmetry parameter of homogeneous spheres.

    Parameters
    ----------
    m : complex or array_like
        Relative refractive index n + ik, k ≥ 0 (dimensionless).
    x : float or array_like
        Size parameter 2πr/λ (dimensionless), 0 < x ≤ 1e5, broadcast with ``m``.

    Returns
    -------
    qext, qsca, qabs, qback, g : ndarray
        Dimensionless, shaped like the broadcast inputs (BH definitions, see module notes).

    Examples
    --------
    >>> qext, qsca, qabs, qback, g = mie_efficiencies(1.55, 5.213)   # BH Appendix A
    >>> print(f"Qext {float(qext):.4f}, Qback {float(qback):.4f}, g {float(g):.4f}")
    Qext 3.1050, Qback 2.9242, g 0.6331
    """
    r = mie_sphere(m, x)
    return r.qext, r.qsca, r.qabs, r.qback, r.g


def mie_amplitudes(m, x, theta):
    """Amplitude functions S1(θ), S2(θ) (BH eq. 4.74), dimensionless complex.

    Parameters
    ----------
    m : complex or array_like
        Relative refractive index n + ik (dimensionless).
    x : float or array_like
        Size parameter (dimensionless).
    theta : array_like, shape (T,)
        Scattering angles [rad], 0 (forward) to π.

    Returns
    -------
    s1, s2 : ndarray, complex, shape S + (T,)
    """
    r = mie_sphere(m, x, theta)
    return r.s1, r.s2


def mie_sphere(m, x, theta=None) -> MieResult:
    """All single-sphere results: Q_ext, Q_sca, Q_abs, Q_back, g and optionally S1, S2.

    Parameters
    ----------
    m : complex or array_like
        Relative refractive index n + ik, k ≥ 0 (dimensionless).
    x : float or array_like
        Size parameter 2πr/λ (dimensionless), broadcast with ``m``.
    theta : array_like, shape (T,), optional
        Scattering angles [rad] for the amplitudes.

    Returns
    -------
    MieResult
        Arrays shaped like the broadcast inputs (scalars give 0-d arrays); amplitudes
        shaped ``S + (T,)``.
    """
    m, x = _check_m_x(m, x)
    shape = x.shape
    res = mie_batch(m.ravel(), x.ravel(), theta, amplitudes=theta is not None)
    out = {k: res[k].reshape(shape) for k in ("qext", "qsca", "qabs", "qback", "g")}
    if theta is None:
        return MieResult(**out)
    th = _check_theta(theta)
    return MieResult(**out, theta=th, s1=res["s1"].reshape(shape + (th.size,)),
                     s2=res["s2"].reshape(shape + (th.size,)))
