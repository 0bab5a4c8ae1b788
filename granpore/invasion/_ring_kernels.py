"""Compiled (numba) scalar kernels of the ring geometry: the same closed forms and the same
root finders as the numpy code in `granpore.invasion.ring_geometry`, one scalar loop per
element with early termination instead of array passes of fixed length (tests check they
agree with the numpy reference). Compiled once and cached on disk (numba cache=True).

Edge data of a ring family is passed packed: ``E[..., :]`` = (R1, R2, d, cos theta,
sin theta, kappa_max, kappa_inf), with the tables ``UT`` (log r1) and ``AT``
(asinh(kappa (R1 + R2))) of `ring_geometry._EdgeRings`.
"""

from __future__ import annotations

import math

import numpy as np

from .._numba import njit

NAN = np.nan
HALF_PI = np.pi / 2
# stopping rules of the Illinois steps (the numpy reference: 1e-14/1e-13 in log r1, 1e-12/1e-13
# in asinh(kappa R), but it keeps stepping until every element of the batch has converged)
TOL_U, FTOL_U = 2e-16, 0.0
TOL_K, FTOL_K = 2e-16, 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _sign(x):
    if x > 0:
        return 1.0
    if x < 0:
        return -1.0
    if x == 0:
        return 0.0
    return NAN


@njit(cache=True, error_model="numpy")
def ring_state_scalar(R1, R2, d, r1, c, sn):
    """(r2, kappa, beta1, beta2) of `ring_geometry.ring_state` for one ring."""
    diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)
    xc = (d * d + diff) / (2.0 * d)
    qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
    qsq = r1 * r1 + qr
    q = math.sqrt(qsq) if qsq >= 0 else NAN
    r2 = qr / (q + r1)
    kappa = 1.0 / r1 - 1.0 / r2
    om1 = math.atan2(r1 * sn, R1 + r1 * c)
    om2 = math.atan2(r1 * sn, R2 + r1 * c)
    beta1 = math.atan2(q, xc) - om1
    beta2 = math.atan2(q, d - xc) - om2
    return r2, kappa, beta1, beta2


@njit(cache=True, error_model="numpy", inline="always")
def _at_f(u, R1, R2, d, c, sn, sc, ks):
    r2, k, _, _ = ring_state_scalar(R1, R2, d, math.exp(u), c, sn)
    if not r2 > 0:
        k = -np.inf
    return math.asinh(k * sc) - ks


@njit(cache=True, error_model="numpy")
def ring_at_scalar(kappa, E, ut, at):
    """(r1, beta1, beta2) of the ring at curvature kappa on one edge (`_EdgeRings.at` with
    strict=False: NaN where kappa > kappa_max, kappa <= kappa_inf or kappa is NaN)."""
    R1, R2, d, c, sn, kmax, kinf = E[0], E[1], E[2], E[3], E[4], E[5], E[6]
    if math.isnan(kappa) or not kappa > kinf or kappa > kmax:
        return NAN, NAN, NAN
    sc = R1 + R2
    ks = math.asinh(kappa * sc)
    G = at.shape[0]
    cnt = 0
    for i in range(G):
        if at[i] >= ks:
            cnt += 1
    j = min(max(cnt - 1, 0), G - 2)
    a = ut[j]
    b = ut[j + 1]
    # Illinois, as ring_geometry._illinois (n=100, tol=1e-14, ftol=1e-13)
    fa = _at_f(a, R1, R2, d, c, sn, sc, ks)
    fb = _at_f(b, R1, R2, d, c, sn, sc, ks)
    side = 0
    hopeless = not (_sign(fa) * _sign(fb) < 0)
    for _ in range(100):
        den = fb - fa
        x = b - fb * (b - a) / den if den != 0 else 0.5 * (a + b)
        if not (math.isfinite(x) and x >= min(a, b) and x <= max(a, b)):
            x = 0.5 * (a + b)
        fx = _at_f(x, R1, R2, d, c, sn, sc, ks)
        if _sign(fx) == _sign(fb):
            if side == 1:
                fa = 0.5 * fa
            side = 1
        else:
            a, fa = b, fb
            side = -1
        b, fb = x, fx
        if not hopeless and (abs(b - a) <= TOL_U * (1.0 + abs(b)) or abs(fx) <= FTOL_U):
            break
    r1 = math.exp(b)
    _, _, beta1, beta2 = ring_state_scalar(R1, R2, d, r1, c, sn)
    return r1, beta1, beta2


@njit(cache=True, error_model="numpy", inline="always")
def _merger_gg(s, scale, alpha, Eb, utb, atb, first_b, Ec, utc, atc, first_c):
    k = scale * math.sinh(s)
    _, b1, b2 = ring_at_scalar(k, Eb, utb, atb)
    beta_b = b1 if first_b else b2
    _, c1, c2 = ring_at_scalar(k, Ec, utc, atc)
    beta_c = c1 if first_c else c2
    g = alpha - beta_b - beta_c
    if math.isnan(g) or g == np.inf:
        return 1.0
    if g == -np.inf:
        return -1.0
    return g


@njit(cache=True, error_model="numpy")
def ring_merger_kernel(E, UT, AT, eb, ec, first_b, first_c, alpha, scale, k_lo, k_hi, t):
    """(M,) merger curvature of one (face, corner) of M units: `ring_geometry._root_in_kappa`
    of alpha - beta_a^(ab) - beta_a^(ac), the rings on edges eb, ec (E (M, 6, 7), UT, AT
    (M, 6, G)); first_b / first_c: the corner is the edge's first sphere; t the scan grid."""
    M = alpha.shape[0]
    out = np.empty(M)
    n_scan = t.shape[0]
    for m in range(M):
        sc_ = scale[m]
        al = alpha[m]
        Eb, utb, atb = E[m, eb], UT[m, eb], AT[m, eb]
        Ec, utc, atc = E[m, ec], UT[m, ec], AT[m, ec]
        s_hi = math.asinh(k_hi[m] / sc_)
        s_lo = math.asinh(k_lo[m] / sc_)
        first = -1
        for i in range(n_scan):
            x = s_hi + (s_lo - s_hi) * t[i]
            if _merger_gg(x, sc_, al, Eb, utb, atb, first_b, Ec, utc, atc, first_c) <= 0:
                first = i
                break
        if first < 0:
            out[m] = NAN
            continue
        if first == 0:
            out[m] = k_hi[m]
            continue
        a = s_hi + (s_lo - s_hi) * t[first - 1]
        b = s_hi + (s_lo - s_hi) * t[first]
        # Illinois, as ring_geometry._illinois (n=60, tol=1e-12, ftol=1e-13)
        fa = _merger_gg(a, sc_, al, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        fb = _merger_gg(b, sc_, al, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        side = 0
        hopeless = not (_sign(fa) * _sign(fb) < 0)
        for _ in range(60):
            den = fb - fa
            x = b - fb * (b - a) / den if den != 0 else 0.5 * (a + b)
            if not (math.isfinite(x) and x >= min(a, b) and x <= max(a, b)):
                x = 0.5 * (a + b)
            fx = _merger_gg(x, sc_, al, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
            if _sign(fx) == _sign(fb):
                if side == 1:
                    fa = 0.5 * fa
                side = 1
            else:
                a, fa = b, fb
                side = -1
            b, fb = x, fx
            if not hopeless and (abs(b - a) <= TOL_K * (1.0 + abs(b)) or abs(fx) <= FTOL_K):
                break
        out[m] = sc_ * math.sinh(b)
    return out
