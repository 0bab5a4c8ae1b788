"""Compiled (numba) scalar kernels of the ring geometry: the same closed forms as the numpy
code in `granpore.invasion.ring_geometry`, one scalar loop per element with early
termination instead of array passes of fixed length (tests check they agree with the numpy
reference). Compiled once and cached on disk (numba cache=True); serial and deterministic.

Where the kernels do less work than the reference, they reach the same results:

- edge scan (`edge_scan_kernel`): the log grid of r1 from every stride-th point, the fine
  points only where the coarse ones change (`_grid_run`; the same run, bit for bit, as
  the whole grid, `_grid_run_fine`), the same bisections and golden section, skipped
  where their result is not used;
- inverse kappa -> r1 (`ring_at_scalar`): Newton steps in log r1 with the analytic
  derivative from the table cell's secant point, to rounding; the reference's Illinois
  steps (`_ring_at_illinois`) where kappa lies outside the table or Newton does not settle;
- roots in kappa (`root_kernel`): the first cell with a sign change found by a scan from the
  top ((b)), by the same scan that skips ring inversions the meniscus part alone decides
  ((c), `_first_cell_bounded`), or by bisection over the scan points ((d), whose gap falls
  monotonically, `_first_cell_bisect`); in the cell, Newton steps with analytic slopes
  ((c), (d), `_newton_root`) or Illinois steps ((b), and the fallback), to rounding; an
  interface that ends inside the cell is located by comparisons, not root steps.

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


@njit(cache=True, error_model="numpy", inline="always")
def _atan2_0(y, x):
    """atan2(y, x), with the exact +0 of y = 0, x > 0 (theta = 0: omega) without the call."""
    if y == 0.0 and x > 0.0:
        return y
    return math.atan2(y, x)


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
    om1 = _atan2_0(r1 * sn, R1 + r1 * c)
    om2 = _atan2_0(r1 * sn, R2 + r1 * c)
    beta1 = math.atan2(q, xc) - om1
    beta2 = math.atan2(q, d - xc) - om2
    return r2, kappa, beta1, beta2


@njit(cache=True, error_model="numpy", inline="always")
def _valid_k(R1, R2, d, r1, c, sn, th):
    """(valid, kappa) of the ring of meridian radius r1, valid: neck open, beta + theta < 90
    degrees on both spheres, finite curvature -- `ring_state_scalar`'s expressions, each
    filling angle computed only where the tests before it pass."""
    diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)
    xc = (d * d + diff) / (2.0 * d)
    qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
    qsq = r1 * r1 + qr
    q = math.sqrt(qsq) if qsq >= 0 else NAN
    r2 = qr / (q + r1)
    kappa = 1.0 / r1 - 1.0 / r2
    if not r2 > 0:
        return False, kappa
    if not math.atan2(q, xc) - _atan2_0(r1 * sn, R1 + r1 * c) + th < HALF_PI:
        return False, kappa
    if not math.atan2(q, d - xc) - _atan2_0(r1 * sn, R2 + r1 * c) + th < HALF_PI:
        return False, kappa
    return math.isfinite(kappa), kappa


@njit(cache=True, error_model="numpy", inline="always")
def _r2_kappa(R1, R2, d, r1, c):
    """(r2, kappa) of `ring_state_scalar` (the same expressions), without the filling
    angles."""
    diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)
    xc = (d * d + diff) / (2.0 * d)
    qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
    qsq = r1 * r1 + qr
    q = math.sqrt(qsq) if qsq >= 0 else NAN
    r2 = qr / (q + r1)
    return r2, 1.0 / r1 - 1.0 / r2


@njit(cache=True, error_model="numpy", inline="always")
def _at_f(u, R1, R2, d, c, sn, sc, ks):
    r2, k = _r2_kappa(R1, R2, d, math.exp(u), c)
    if not r2 > 0:
        k = -np.inf
    return math.asinh(k * sc) - ks


@njit(cache=True, error_model="numpy", inline="always")
def _h_dh(u, R1, R2, d, c, sc, ks):
    """h(u) = asinh(kappa(u) sc) - ks of `_at_f` (the same expressions, so the same value)
    and its derivative dh/du, u = log r1 (analytic: dkappa/dr1 = -1/r1^2 + r2'/r2^2 with
    r2 = qr / (q + r1) differentiated without cancellation)."""
    r1 = math.exp(u)
    diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)
    xc = (d * d + diff) / (2.0 * d)
    qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
    qsq = r1 * r1 + qr
    q = math.sqrt(qsq) if qsq >= 0 else NAN
    r2 = qr / (q + r1)
    k = 1.0 / r1 - 1.0 / r2
    if not r2 > 0:
        return -np.inf, NAN
    ksc = k * sc
    h = math.asinh(ksc) - ks
    dxc = (R1 - R2) * c / d
    dq = (r1 + R1 * c - xc * dxc) / q
    dqr = 2.0 * R1 * c - 2.0 * xc * dxc
    qp = q + r1
    dr2 = (dqr * qp - qr * (dq + 1.0)) / (qp * qp)
    dk = -1.0 / (r1 * r1) + dr2 / (r2 * r2)
    return h, sc * r1 * dk / math.hypot(1.0, ksc)


@njit(cache=True, error_model="numpy")
def _ring_at_illinois(kappa, E, ut, at):
    """`ring_at_scalar` by the Illinois steps of `ring_geometry._illinois` from the table's
    bracket (the former kernel): the fallback where the bracket has no sign change or the
    Newton steps do not settle."""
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



NEWTON_STEPS = 40      # safeguarded Newton steps of the inversion before falling back
NEWTON_TOL = 1e-11     # a step below this (relative to 1 + |u|) is the last one taken


@njit(cache=True, error_model="numpy")
def ring_at_scalar(kappa, E, ut, at):
    """(r1, beta1, beta2) of the ring at curvature kappa on one edge (`_EdgeRings.at` with
    strict=False: NaN where kappa > kappa_max, kappa <= kappa_inf or kappa is NaN).

    The root of asinh(kappa(u) (R1 + R2)) = asinh(kappa (R1 + R2)) in u = log r1, bracketed
    by the table cell (as the numpy reference), found by Newton steps with the analytic
    derivative (`_h_dh`) from the cell's secant point (from the table's values), kept inside
    the bracket (bisection where a step leaves it); once a step is below NEWTON_TOL it is
    taken and the iteration ends (quadratic convergence: the root to rounding). Where kappa
    lies outside the table, or the steps do not settle, `_ring_at_illinois` (the former
    kernel)."""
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
    if cnt == 0 or cnt == G:
        return _ring_at_illinois(kappa, E, ut, at)      # kappa outside the table
    j = min(cnt - 1, G - 2)
    a = ut[j]
    b = ut[j + 1]
    # the table's values as the cell's end values (at[j] >= ks > at[j + 1]): no evaluation
    fa = at[j] - ks
    fb = at[j + 1] - ks
    den = fb - fa
    x = b - fb * (b - a) / den if den != 0 else 0.5 * (a + b)
    if not (math.isfinite(x) and x >= min(a, b) and x <= max(a, b)):
        x = 0.5 * (a + b)
    done = False
    for _ in range(NEWTON_STEPS):
        fx, dfx = _h_dh(x, R1, R2, d, c, sc, ks)
        if fx == 0:
            done = True
            break
        if _sign(fx) == _sign(fa):
            a, fa = x, fx
        else:
            b, fb = x, fx
        xn = x - fx / dfx
        if not (math.isfinite(xn) and xn >= min(a, b) and xn <= max(a, b)):
            xn = 0.5 * (a + b)
        small = abs(xn - x) <= NEWTON_TOL * (1.0 + abs(x))
        x = xn
        if small:
            done = True
            break
    if not done:
        return _ring_at_illinois(kappa, E, ut, at)
    r1 = math.exp(x)
    _, _, beta1, beta2 = ring_state_scalar(R1, R2, d, r1, c, sn)
    return r1, beta1, beta2


@njit(cache=True, error_model="numpy")
def ring_beta_slopes(R1, R2, d, r1, c, sn):
    """(dbeta1/dkappa, dbeta2/dkappa) [m] of the ring of meridian radius r1 along its family
    (analytic: d/dr1 of `ring_state_scalar`'s filling angles over dkappa/dr1)."""
    diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)
    xc = (d * d + diff) / (2.0 * d)
    qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
    qsq = r1 * r1 + qr
    q = math.sqrt(qsq) if qsq >= 0 else NAN
    r2 = qr / (q + r1)
    dxc = (R1 - R2) * c / d
    dq = (r1 + R1 * c - xc * dxc) / q
    dqr = 2.0 * R1 * c - 2.0 * xc * dxc
    qp = q + r1
    dr2 = (dqr * qp - qr * (dq + 1.0)) / (qp * qp)
    dk = -1.0 / (r1 * r1) + dr2 / (r2 * r2)
    x2 = d - xc
    s1 = r1 * sn
    w1 = R1 + r1 * c
    w2 = R2 + r1 * c
    db1 = (xc * dq - q * dxc) / (xc * xc + q * q) - sn * R1 / (s1 * s1 + w1 * w1)
    db2 = (x2 * dq + q * dxc) / (x2 * x2 + q * q) - sn * R2 / (s1 * s1 + w2 * w2)
    return db1 / dk, db2 / dk


MERGER, MENISCUS_RING, MENISCUS_MENISCUS = 0, 1, 2   # the criterion a root kernel solves for


@njit(cache=True, error_model="numpy", inline="always")
def _centre(p, o, rho):
    """Centre of the face meniscus of radius rho (`ring_geometry.face_meniscus_centre`)
    from the face's parameters p[o:o + 20] = (S0, e1, e2, n (3 each), X0, X1, Y0, Y1, z0,
    z1, z2, side sign)."""
    X = p[o + 12] + rho * p[o + 13]
    Y = p[o + 14] + rho * p[o + 15]
    Z2 = p[o + 16] + p[o + 17] * rho + p[o + 18] * rho * rho
    Z = math.sqrt(Z2) if Z2 >= 0 else NAN
    sZ = p[o + 19] * Z
    return (p[o] + X * p[o + 3] + Y * p[o + 6] + sZ * p[o + 9],
            p[o + 1] + X * p[o + 4] + Y * p[o + 7] + sZ * p[o + 10],
            p[o + 2] + X * p[o + 5] + Y * p[o + 8] + sZ * p[o + 11])


@njit(cache=True, error_model="numpy", inline="always")
def _angle3(vx, vy, vz, wx, wy, wz):
    """Angle [rad] between two vectors, atan2(|v x w|, v . w) (`ring_geometry._angle`)."""
    cx = vy * wz - vz * wy
    cy = vz * wx - vx * wz
    cz = vx * wy - vy * wx
    return math.atan2(math.sqrt(cx * cx + cy * cy + cz * cz), vx * wx + vy * wy + vz * wz)


@njit(cache=True, error_model="numpy", inline="always")
def _meniscus_vectors(rho, p):
    """(v, w, Z) of the MENISCUS_RING gap at meniscus radius rho: v = C - X_k (the meniscus
    centre from the face's linear construction), w = X_f - X_k, Z the centre's height over
    the face (NaN where the meniscus does not exist)."""
    X = p[12] + rho * p[13]
    Y = p[14] + rho * p[15]
    Z2 = p[16] + p[17] * rho + p[18] * rho * rho
    Z = math.sqrt(Z2) if Z2 >= 0 else NAN
    sZ = p[19] * Z
    vx = p[0] + X * p[3] + Y * p[6] + sZ * p[9] - p[20]
    vy = p[1] + X * p[4] + Y * p[7] + sZ * p[10] - p[21]
    vz = p[2] + X * p[5] + Y * p[8] + sZ * p[11] - p[22]
    return vx, vy, vz, p[23] - p[20], p[24] - p[21], p[25] - p[22], Z


@njit(cache=True, error_model="numpy", inline="always")
def _meniscus_part(k, p):
    """angle(C - X_k, X_f - X_k) - omega_k of the MENISCUS_RING gap at kappa = k (the gap
    without the ring's filling angle; no inversion)."""
    rho = 2.0 / k
    vx, vy, vz, wx, wy, wz, _ = _meniscus_vectors(rho, p)
    ang = _angle3(vx, vy, vz, wx, wy, wz)
    om = _atan2_0(rho * p[28], p[26] + rho * p[27])
    return ang - om


@njit(cache=True, error_model="numpy", inline="always")
def _gap(mode, s, scale, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c):
    """The gap g(kappa), kappa = scale sinh(s), positive while the interfaces are apart,
    with `_root_in_kappa`'s nan_to_num (NaN, +inf -> 1; -inf -> -1).

    MERGER: p = (alpha,); g = alpha - beta_a^(ab) - beta_a^(ac) (rings on edges b, c).
    MENISCUS_RING: p = (S0, e1, e2, n (3 each), X0, X1, Y0, Y1, z0, z1, z2, side sign,
    X_k, X_f (3 each), R_k, cos theta, sin theta); g = angle(C - X_k, X_f - X_k) - omega_k
    - beta_k^(kf) (the ring on edge b).
    MENISCUS_MENISCUS: p = (the 20 of face f, the 20 of face h (`_centre`), X_i, X_j
    (3 each), R_i, R_j, cos theta, sin theta); g = min over s in (i, j) of
    angle(C_f - X_s, C_h - X_s) - 2 omega_s (no rings; E, UT, AT are not used)."""
    k = scale * math.sinh(s)
    if mode == MERGER:
        _, b1, b2 = ring_at_scalar(k, Eb, utb, atb)
        beta_b = b1 if first_b else b2
        _, c1, c2 = ring_at_scalar(k, Ec, utc, atc)
        beta_c = c1 if first_c else c2
        g = p[0] - beta_b - beta_c
    elif mode == MENISCUS_RING:
        _, b1, b2 = ring_at_scalar(k, Eb, utb, atb)
        g = _meniscus_part(k, p) - (b1 if first_b else b2)
    else:
        rho = 2.0 / k
        fx, fy, fz = _centre(p, 0, rho)
        hx, hy, hz = _centre(p, 20, rho)
        g = np.inf
        for q in range(2):
            o = 40 + 3 * q
            sx, sy, sz = p[o], p[o + 1], p[o + 2]
            ang = _angle3(fx - sx, fy - sy, fz - sz, hx - sx, hy - sy, hz - sz)
            om = _atan2_0(rho * p[49], p[46 + q] + rho * p[48])
            gq = ang - 2.0 * om
            g = gq if (math.isnan(gq) or gq < g or q == 0) else g
            if math.isnan(g):
                break
    if math.isnan(g) or g == np.inf:
        return 1.0
    if g == -np.inf:
        return -1.0
    return g


@njit(cache=True, error_model="numpy", inline="always")
def _gap_slope(mode, s, scale, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c):
    """(g, dg/ds): the gap of `_gap` (MERGER or MENISCUS_RING; the same g) and its slope in
    s, analytic: the filling angles' (`ring_beta_slopes`) and, for MENISCUS_RING, the
    meniscus's (its centre moves along X1 e1 + Y1 e2 + dZ/drho n as rho = 2 / kappa grows;
    d atan2(|v x w|, v . w); d omega / d rho = sin(theta) R_k / D_k^2). NaN slope where g is
    not finite (nan_to_num)."""
    k = scale * math.sinh(s)
    dk_ds = scale * math.cosh(s)
    if mode == MERGER:
        rb, b1, b2 = ring_at_scalar(k, Eb, utb, atb)
        beta_b = b1 if first_b else b2
        rc, c1, c2 = ring_at_scalar(k, Ec, utc, atc)
        beta_c = c1 if first_c else c2
        g = p[0] - beta_b - beta_c
        if not math.isfinite(g):
            return (1.0 if not g == -np.inf else -1.0), NAN
        sb1, sb2 = ring_beta_slopes(Eb[0], Eb[1], Eb[2], rb, Eb[3], Eb[4])
        sc1, sc2 = ring_beta_slopes(Ec[0], Ec[1], Ec[2], rc, Ec[3], Ec[4])
        return g, -((sb1 if first_b else sb2) + (sc1 if first_c else sc2)) * dk_ds
    rho = 2.0 / k
    vx, vy, vz, wx, wy, wz, Z = _meniscus_vectors(rho, p)
    cx = vy * wz - vz * wy
    cy = vz * wx - vx * wz
    cz = vx * wy - vy * wx
    cr = math.sqrt(cx * cx + cy * cy + cz * cz)
    dt = vx * wx + vy * wy + vz * wz
    ang = math.atan2(cr, dt)
    om = _atan2_0(rho * p[28], p[26] + rho * p[27])
    r1, b1, b2 = ring_at_scalar(k, Eb, utb, atb)
    g = ang - om - (b1 if first_b else b2)
    if not math.isfinite(g):
        return (1.0 if not g == -np.inf else -1.0), NAN
    # d/drho of the meniscus terms
    sdZ = p[19] * (p[17] + 2.0 * p[18] * rho) / (2.0 * Z)
    ux = p[13] * p[3] + p[15] * p[6] + sdZ * p[9]
    uy = p[13] * p[4] + p[15] * p[7] + sdZ * p[10]
    uz = p[13] * p[5] + p[15] * p[8] + sdZ * p[11]
    dcr = (cx * (uy * wz - uz * wy) + cy * (uz * wx - ux * wz) + cz * (ux * wy - uy * wx)) / cr
    ddt = ux * wx + uy * wy + uz * wz
    dang = (dt * dcr - cr * ddt) / (cr * cr + dt * dt)
    w = p[26] + rho * p[27]
    dom = p[28] * p[26] / (rho * p[28] * rho * p[28] + w * w)
    sb1, sb2 = ring_beta_slopes(Eb[0], Eb[1], Eb[2], r1, Eb[3], Eb[4])
    dg_dk = (dang - dom) * (-2.0 / (k * k)) - (sb1 if first_b else sb2)
    return g, dg_dk * dk_ds


@njit(cache=True, error_model="numpy", inline="always")
def _exists(mode, s, scale, p, Eb, Ec):
    """Whether the interfaces of the gap exist at s (else `_gap` is the nan_to_num 1): the
    rings (kappa_inf < kappa <= kappa_max) and, for MENISCUS_RING, the meniscus (Z^2 >= 0).
    A comparison, no ring inversion."""
    k = scale * math.sinh(s)
    if not (k > Eb[6] and k <= Eb[5]):
        return False
    if mode == MERGER:
        return k > Ec[6] and k <= Ec[5]
    rho = 2.0 / k
    return p[16] + p[17] * rho + p[18] * rho * rho >= 0


ROOT_NEWTON_STEPS = 30   # Newton steps of a root in kappa before falling back to Illinois
ROOT_NEWTON_TOL = 1e-9   # a step below this (relative to |s|, + 4e-16) is the last one


@njit(cache=True, error_model="numpy")
def _newton_root(mode, a, b, fa, fb, scale, p, Eb, utb, atb, first_b, Ec, utc, atc,
                 first_c):
    """(converged, s): the root of the gap (MERGER, MENISCUS_RING) in the scan cell [a, b]
    (g(a) > 0 >= g(b)) by Newton steps in s with the analytic slope (`_gap_slope`), from the
    cell's secant point, kept inside the bracket (bisection where a step leaves it); a
    Newton step below ROOT_NEWTON_TOL is taken and ends the iteration (quadratic
    convergence: the root to rounding). converged False (slow progress: a kink or a jump
    in the cell; or no convergence): use the Illinois steps instead."""
    den = fb - fa
    x = b - fb * (b - a) / den if den != 0 else 0.5 * (a + b)
    if not (math.isfinite(x) and x >= min(a, b) and x <= max(a, b)):
        x = 0.5 * (a + b)
    f_prev = np.inf
    slow = 0
    for _ in range(ROOT_NEWTON_STEPS):
        fx, dfx = _gap_slope(mode, x, scale, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        if fx == 0:
            return True, x
        if abs(fx) > 0.5 * f_prev:      # not converging quadratically
            slow += 1
            if slow == 3:
                return False, NAN
        f_prev = abs(fx)
        if _sign(fx) == _sign(fa):
            a, fa = x, fx
        else:
            b, fb = x, fx
        xn = x - fx / dfx
        if math.isfinite(xn) and xn >= min(a, b) and xn <= max(a, b):
            if abs(xn - x) <= ROOT_NEWTON_TOL * abs(x) + 4e-16:
                return True, xn
            x = xn
        else:
            x = 0.5 * (a + b)
    return False, NAN


@njit(cache=True, error_model="numpy", inline="always")
def _first_cell_scan(mode, s_hi, s_lo, t, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc,
                     first_c):
    """(first, g(first - 1), g(first)): the first scan point from the top (fractions t of
    [s_hi, s_lo]) where the gap is <= 0 (-1: none), and the gap at it and the one before."""
    g_prev = NAN
    for i in range(t.shape[0]):
        x = s_hi + (s_lo - s_hi) * t[i]
        gi = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        if gi <= 0:
            return i, g_prev, gi
        g_prev = gi
    return -1, NAN, NAN


BOUND_MARGIN = 1e-12   # [rad] a gap bound above this is taken as a positive gap


@njit(cache=True, error_model="numpy", inline="always")
def _first_cell_bounded(s_hi, s_lo, t, sc_, p, Eb, utb, atb, first_b):
    """`_first_cell_scan` for MENISCUS_RING with fewer ring inversions: the ring's filling
    angle grows as kappa falls along its family, so beta at the scan's bottom point bounds
    it on the whole scan, and where the meniscus part alone exceeds that bound by
    BOUND_MARGIN the gap is positive without inverting the ring (a missing meniscus gives
    the nan_to_num 1 directly). The gap is evaluated in full where the bound does not
    decide and at the point before the first one <= 0 (the cell's top value)."""
    n = t.shape[0]
    x = s_hi + (s_lo - s_hi) * t[n - 1]
    _, b1, b2 = ring_at_scalar(sc_ * math.sinh(x), Eb, utb, atb)
    beta_lo = b1 if first_b else b2
    g_prev = NAN
    exact_prev = True
    for i in range(n):
        x = s_hi + (s_lo - s_hi) * t[i]
        k = sc_ * math.sinh(x)
        part = _meniscus_part(k, p)
        if math.isnan(part):
            gi = 1.0                    # the nan_to_num of `_gap`
            exact = True
        elif part - beta_lo > BOUND_MARGIN:
            gi = 1.0                    # positive; its value is not needed unless it is the
            exact = False               # point before the first <= 0
        else:
            gi = _gap(MENISCUS_RING, x, sc_, p, Eb, utb, atb, first_b, Eb, utb, atb,
                      first_b)
            exact = True
        if gi <= 0:
            if i > 0 and not exact_prev:
                xp = s_hi + (s_lo - s_hi) * t[i - 1]
                g_prev = _gap(MENISCUS_RING, xp, sc_, p, Eb, utb, atb, first_b, Eb, utb,
                              atb, first_b)
            return i, g_prev, gi
        g_prev = gi
        exact_prev = exact
    return -1, NAN, NAN


@njit(cache=True, error_model="numpy", inline="always")
def _first_cell_bisect(mode, s_hi, s_lo, t, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc,
                       first_c):
    """`_first_cell_scan` for a gap that falls monotonically along the scan: the top point,
    the bottom point and the second point (where most roots lie: just below a gap limit),
    then bisection over the point indices."""
    n = t.shape[0]
    x = s_hi + (s_lo - s_hi) * t[0]
    g0 = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
    if g0 <= 0:
        return 0, NAN, g0
    x = s_hi + (s_lo - s_hi) * t[n - 1]
    g_hi = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
    if g_hi > 0:
        return -1, NAN, NAN
    lo, g_lo, hi = 0, g0, n - 1      # g(lo) > 0 >= g(hi)
    if n > 2:
        x = s_hi + (s_lo - s_hi) * t[1]
        g1 = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        if g1 <= 0:
            return 1, g0, g1
        lo, g_lo = 1, g1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        x = s_hi + (s_lo - s_hi) * t[mid]
        gm = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
        if gm <= 0:
            hi, g_hi = mid, gm
        else:
            lo, g_lo = mid, gm
    return hi, g_lo, g_hi


@njit(cache=True, error_model="numpy")
def root_kernel(mode, P, E, UT, AT, eb, ec, first_b, first_c, scale, k_lo, k_hi, t, ok,
                monotone):
    """(M,) `ring_geometry._root_in_kappa` of the gap `_gap(mode, ...)` for M elements: the
    first curvature below k_hi where the gap reaches 0 (scan of asinh(kappa/scale) at the
    fractions t from the top; in the first cell with a sign change, Newton steps
    (`_newton_root`; MERGER, MENISCUS_RING) or Illinois steps (MENISCUS_MENISCUS, and where
    Newton does not settle), to rounding); k_hi where the gap is <= 0 at k_hi, NaN where it
    stays positive down to k_lo or where not ok.
    P (M, K) the per-element parameters of `_gap`; E (M, 6, 7), UT, AT (M, 6, G) the ring
    families, eb, ec the edges of the rings, first_b / first_c whether the sphere is the
    edge's first. monotone: the gap falls monotonically along the scan (the ring merger:
    the filling angles grow as kappa falls), so the first cell with a sign change is the
    only one and is found by bisection over the scan points (`_first_cell_bisect`) instead
    of the scan from the top (`_first_cell_scan`); the same cell, fewer evaluations."""
    M = scale.shape[0]
    out = np.empty(M)
    for m in range(M):
        if not ok[m]:
            out[m] = NAN
            continue
        sc_ = scale[m]
        p = P[m]
        Eb, utb, atb = E[m, eb], UT[m, eb], AT[m, eb]
        Ec, utc, atc = E[m, ec], UT[m, ec], AT[m, ec]
        s_hi = math.asinh(k_hi[m] / sc_)
        s_lo = math.asinh(k_lo[m] / sc_)
        if monotone:
            first, fa, fb = _first_cell_bisect(mode, s_hi, s_lo, t, sc_, p, Eb, utb, atb,
                                               first_b, Ec, utc, atc, first_c)
        elif mode == MENISCUS_RING:
            first, fa, fb = _first_cell_bounded(s_hi, s_lo, t, sc_, p, Eb, utb, atb, first_b)
        else:
            first, fa, fb = _first_cell_scan(mode, s_hi, s_lo, t, sc_, p, Eb, utb, atb,
                                             first_b, Ec, utc, atc, first_c)
        if first < 0:
            out[m] = NAN
            continue
        if first == 0:
            out[m] = k_hi[m]
            continue
        a = s_hi + (s_lo - s_hi) * t[first - 1]
        b = s_hi + (s_lo - s_hi) * t[first]
        if mode != MENISCUS_MENISCUS:
            a0, fa0 = a, fa
            if not _exists(mode, a, sc_, p, Eb, Ec):
                # an interface ends inside the cell (a gap limit, the meniscus's
                # existence): the gap jumps there from the nan_to_num 1 to its value below;
                # bisect the jump in s (comparisons, no inversion), go on from just below
                lo, hi = a, b
                for _ in range(200):
                    mid = 0.5 * (lo + hi)
                    if mid == lo or mid == hi:
                        break
                    if _exists(mode, mid, sc_, p, Eb, Ec):
                        hi = mid
                    else:
                        lo = mid
                ge = _gap(mode, hi, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
                if ge <= 0:                 # the interfaces touch as soon as both exist
                    out[m] = sc_ * math.sinh(hi)
                    continue
                a, fa = hi, ge
            conv, x = _newton_root(mode, a, b, fa, fb, sc_, p, Eb, utb, atb, first_b, Ec,
                                   utc, atc, first_c)
            if conv:
                out[m] = sc_ * math.sinh(x)
                continue
            a, fa = a0, fa0
        # Illinois, as ring_geometry._illinois (n=60), to full convergence (fa, fb: the gap
        # at a and b, from the scan)
        side = 0
        hopeless = not (_sign(fa) * _sign(fb) < 0)
        for _ in range(60):
            den = fb - fa
            x = b - fb * (b - a) / den if den != 0 else 0.5 * (a + b)
            if not (math.isfinite(x) and x >= min(a, b) and x <= max(a, b)):
                x = 0.5 * (a + b)
            fx = _gap(mode, x, sc_, p, Eb, utb, atb, first_b, Ec, utc, atc, first_c)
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


@njit(cache=True, error_model="numpy", inline="always")
def _valid(R1, R2, d, u, c, sn, th):
    """Whether log r1 = u is on the ring family: neck open, beta + theta < 90 degrees on
    both spheres, finite curvature."""
    return _valid_k(R1, R2, d, math.exp(u), c, sn, th)[0]


@njit(cache=True, error_model="numpy", inline="always")
def _kappa_valid(R1, R2, d, u, c, sn):
    r2, k = _r2_kappa(R1, R2, d, math.exp(u), c)
    return k if r2 > 0 else -np.inf


@njit(cache=True, error_model="numpy", inline="always")
def _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i):
    """(valid, kappa) at grid point i (log r1 = ls + g[i]), as the scan of the numpy
    reference tests it."""
    return _valid_k(a1, a2, dd, math.exp(ls + g[i]), c_, s_, t_)


@njit(cache=True, error_model="numpy")
def _grid_run_fine(a1, a2, dd, t_, c_, s_, ls, g):
    """(i0, i1, j, anyok): the first valid run [i0, i1] of the whole grid, the first point
    of its largest curvature j, whether any point is valid (i0 = 0, i1 = G - 1, j = 0 if
    none): every point up to the run's end evaluated (the former scan)."""
    G = g.shape[0]
    i0 = -1
    i1 = G - 1
    j = 0
    kbest = -np.inf
    for i in range(G):
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if v:
            if i0 < 0:
                i0 = i
            if k > kbest:
                kbest = k
                j = i
        elif i0 >= 0:
            i1 = i - 1
            break
    if i0 < 0:
        return 0, G - 1, 0, False
    return i0, i1, j, True


@njit(cache=True, error_model="numpy")
def _grid_run(a1, a2, dd, t_, c_, s_, ls, g, stride, gapped):
    """`_grid_run_fine` from every stride-th grid point (and the last), the fine points
    evaluated only where the coarse ones change: between the last invalid and the first
    valid coarse point (the run's start i0), between the last valid and the next invalid
    one (its end i1), and, on a gapped edge, around the coarse point of the largest
    curvature (j; elsewhere j is not used and returned as i0). The same (i0, i1, j) as the
    whole grid where the valid points form one interval on the grid and the curvature has
    one maximum along it (the ring family: the neck opens once, beta + theta reaches 90
    degrees once; kappa rises to kappa_max and then falls); where no coarse point is
    valid, the whole grid (`_grid_run_fine`). stride = 1 is the whole grid."""
    G = g.shape[0]
    prev = -1                    # the last coarse point before the first valid one
    ic = -1
    i = 0
    kbest = -np.inf
    while True:
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if v:
            ic = i
            kbest = k
            break
        prev = i
        if i == G - 1:
            break
        i = min(i + stride, G - 1)
    if ic < 0:
        return _grid_run_fine(a1, a2, dd, t_, c_, s_, ls, g)
    # the run's start: the first valid fine point after prev
    i0 = ic
    for i in range(prev + 1, ic):
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if v:
            i0 = i
            break
    # the run's end: coarse points on from ic, then the fine ones after the last valid
    jc = ic
    last = ic
    nxt = -1
    i = ic
    while i < G - 1:
        i = min(i + stride, G - 1)
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if not v:
            nxt = i
            break
        last = i
        if k > kbest:
            kbest = k
            jc = i
    i1 = G - 1 if nxt < 0 else nxt - 1
    for i in range(last + 1, i1 + 1):
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if not v:
            i1 = i - 1
            break
    if not gapped:
        return i0, i1, i0, True
    # the largest curvature: the fine points around the best coarse one (and the ends)
    lo = max(i0, jc - stride)
    hi = min(i1, jc + stride)
    j = lo
    kbest = -np.inf
    for i in range(lo, hi + 1):
        v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
        if k > kbest:
            kbest = k
            j = i
    for i in (i0, i1):
        if i < lo or i > hi:
            v, k = _grid_point(a1, a2, dd, t_, c_, s_, ls, g, i)
            if k > kbest or (k == kbest and i < j):
                kbest = k
                j = i
    return i0, i1, j, True


@njit(cache=True, error_model="numpy")
def edge_scan_kernel(R1, R2, d, th, c, sn, g, contact_tol, stride):
    """`ring_geometry._EdgeRings._scan` per edge: the first valid run of the log grid
    log(r1 / (R1 + R2)) = g (`_grid_run`: every stride-th point, then the fine points where
    the coarse ones change), its ends refined by 70 bisection steps, the largest curvature
    by 90 golden-section steps (the counts of the numpy reference; a bisection stops early
    once its midpoint no longer moves, which leaves its result unchanged; a refinement
    whose result is not used -- the run's start on a gapped edge, the largest curvature on
    a touching or overlapping one -- is skipped). Returns log_lo, log_hi (= u_end),
    kappa_max, kappa_inf, gapped (arrays of len(R1))."""
    n = R1.shape[0]
    G = g.shape[0]
    log_lo = np.empty(n)
    u_end_o = np.empty(n)
    kmax_o = np.empty(n)
    kinf_o = np.empty(n)
    gapped_o = np.empty(n, np.bool_)
    gr = (math.sqrt(5.0) - 1.0) / 2.0
    for e in range(n):
        a1, a2, dd, t_, c_, s_ = R1[e], R2[e], d[e], th[e], c[e], sn[e]
        s = a1 + a2
        gapped = dd - s > contact_tol * s
        ls = math.log(s)
        i0, i1, j, anyok = _grid_run(a1, a2, dd, t_, c_, s_, ls, g, stride, gapped)
        # start of the run: bisection of "not valid" between U[i0-1] and U[i0] (used by a
        # gapped edge only where the largest curvature is at the run's first point)
        u_first = ls + g[i0]
        if i0 > 0 and (not gapped or j <= i0):
            lo = ls + g[i0 - 1]
            hi = u_first
            for _ in range(70):
                mid = 0.5 * (lo + hi)
                if mid == lo or mid == hi:      # no further step can change (lo, hi)
                    break
                if not _valid(a1, a2, dd, mid, c_, s_, t_):
                    lo = mid
                else:
                    hi = mid
            u_start = 0.5 * (lo + hi)
        else:
            u_start = u_first
        u_last = ls + g[i1]
        if i1 < G - 1:
            lo = u_last
            hi = ls + g[i1 + 1]
            for _ in range(70):
                mid = 0.5 * (lo + hi)
                if mid == lo or mid == hi:      # no further step can change (lo, hi)
                    break
                if _valid(a1, a2, dd, mid, c_, s_, t_):
                    lo = mid
                else:
                    hi = mid
            u_end = 0.5 * (lo + hi)
        else:
            u_end = u_last
        # golden section for the largest curvature around grid point j (gapped edges)
        um = NAN
        if gapped:
            lo = max(ls + g[max(j - 1, 0)], u_start)
            hi = min(ls + g[min(j + 1, G - 1)], u_end)
            x1 = hi - gr * (hi - lo)
            x2 = lo + gr * (hi - lo)
            f1 = _kappa_valid(a1, a2, dd, x1, c_, s_)
            f2 = _kappa_valid(a1, a2, dd, x2, c_, s_)
            for _ in range(90):
                if f1 > f2:
                    hi = x2
                    xn = hi - gr * (hi - lo)
                    fn = _kappa_valid(a1, a2, dd, xn, c_, s_)
                    x2, f2, x1, f1 = x1, f1, xn, fn
                else:
                    lo = x1
                    xn = lo + gr * (hi - lo)
                    fn = _kappa_valid(a1, a2, dd, xn, c_, s_)
                    x2, f2, x1, f1 = xn, fn, x2, f2
            um = 0.5 * (lo + hi)
        if gapped:
            log_lo[e] = um
        elif i0 > 0:
            log_lo[e] = u_start
        else:
            log_lo[e] = math.log(1e-13 * s)
        kmax = _kappa_valid(a1, a2, dd, um, c_, s_) if gapped else np.inf
        _, kinf, _, _ = ring_state_scalar(a1, a2, dd, math.exp(u_end), c_, s_)
        kmax_o[e] = kmax if anyok else -np.inf
        kinf_o[e] = kinf if anyok else np.inf
        u_end_o[e] = u_end
        gapped_o[e] = gapped
    return log_lo, u_end_o, kmax_o, kinf_o, gapped_o


@njit(cache=True, error_model="numpy")
def branch_table_kernel(R1, R2, d, c, u_table):
    """(n, G) asinh(kappa (R1 + R2)) of the ring family along the table u_table (n, G) of
    log r1, kappa -inf where the neck is closed (NaN for NaN radii, as the numpy
    reference): `_EdgeRings`'s table of inversion brackets."""
    n, G = u_table.shape
    out = np.empty((n, G))
    for e in range(n):
        sc = R1[e] + R2[e]
        for i in range(G):
            r2, k = _r2_kappa(R1[e], R2[e], d[e], math.exp(u_table[e, i]), c[e])
            out[e, i] = math.asinh((k if r2 > 0 else -np.inf) * sc)
    return out


@njit(cache=True, error_model="numpy")
def ring_r1_table(E, UT, AT, kappas):
    """(N, K) meridian radius r1 [m] of the ring on each of N edges (E (N, 7), tables UT, AT
    (N, G) as `UnitRings.packed` rows) at each curvature kappas[k] [1/m] (`ring_at_scalar`;
    NaN where no ring): the ring-water table."""
    n = E.shape[0]
    out = np.empty((n, kappas.size))
    for i in range(n):
        for k in range(kappas.size):
            out[i, k] = ring_at_scalar(kappas[k], E[i], UT[i], AT[i])[0]
    return out
