"""Closed-form pore geometry, vectorised over arrays of units/throats (SI units).

* `solid_angle`: Van Oosterom-Strackee, 2 atan2(num, den): exact beyond pi/2, signed.
* `disc_polygon`: area of (convex polygon ∩ disc) and its solid angle seen from a point on the
  disc axis -- the building block of the exact ball ∩ tetrahedron volume.
* `ball_tet_parts`: per vertex k of a tetrahedron, the exact volume of ball_k ∩ tet (sector
  minus the part that pokes through the opposite face) and that excess.
* `apollonius_2d` / `apollonius_3d`: the circle/sphere externally tangent to 3 circles /
  4 spheres. Tangency |y - c_k| = r_k + rho is linear in (y, rho) after subtracting one
  equation; the 1-D solution line meets the light cone |y - c_0| = r_0 + rho in at most two
  points (a quadratic). Flat configurations stay well posed in this form.
* `throat_closed`: whether the three cross-section discs cover the facet triangle (exact,
  from the power diagram of the three discs).
* `msp_radius`: Mayer-Stowe-Princen meniscus radius of a throat formed by three circles,
  at zero or a given receding contact angle (`_msp_balance_angle`, derivation there).
"""

from __future__ import annotations

import numpy as np

TWO_PI = 2.0 * np.pi


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _norm(a):
    return np.sqrt(_dot(a, a))


def solid_angle(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Signed solid angle [sr] of triangle (a, b, c) seen from the origin (vectors (..., 3)).

    Positive when (a, b, c) is counter-clockwise seen from the origin. Van Oosterom & Strackee
    (1983) with atan2, so values beyond pi/2 (up to 2 pi) come out right.
    """
    la, lb, lc = _norm(a), _norm(b), _norm(c)
    num = _dot(a, np.cross(b, c))
    den = la * lb * lc + _dot(a, b) * lc + _dot(a, c) * lb + _dot(b, c) * la
    return 2.0 * np.arctan2(num, den)


def tet_volume(x: np.ndarray) -> np.ndarray:
    """Signed volume of tetrahedra x (..., 4, 3)."""
    e = x[..., 1:, :] - x[..., :1, :]
    return _dot(e[..., 0, :], np.cross(e[..., 1, :], e[..., 2, :])) / 6.0


def dihedral_angles(x: np.ndarray) -> np.ndarray:
    """Interior dihedral angles [rad] at the 6 edges of tetrahedra x (..., 4, 3).

    Edge order EDGES = (0,1),(0,2),(0,3),(1,2),(1,3),(2,3).
    """
    out = []
    for (k, l) in EDGES:
        m, n = [i for i in range(4) if i not in (k, l)]
        e = x[..., l, :] - x[..., k, :]
        e = e / np.maximum(_norm(e), 1e-300)[..., None]
        u = x[..., m, :] - x[..., k, :]
        v = x[..., n, :] - x[..., k, :]
        u = u - _dot(u, e)[..., None] * e
        v = v - _dot(v, e)[..., None] * e
        out.append(np.arctan2(_norm(np.cross(u, v)), _dot(u, v)))
    return np.stack(out, axis=-1)


EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))


# ------------------------------------------------------------------ polygon ∩ disc
def disc_polygon(p: np.ndarray, a: np.ndarray, h: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Area of (polygon ∩ disc) and its solid angle seen from height h on the disc axis.

    p: (B, n, 2) polygon vertices relative to the disc centre (either orientation);
    a: (B,) disc radius; h: (B,) height of the viewpoint above the disc centre (>= 0).
    Fan decomposition from the disc centre: each edge contributes triangles (inside the
    disc) and circular sectors (outside it). Returns (area, solid angle), both >= 0.
    """
    p = np.asarray(p, float)
    a = np.asarray(a, float)
    hh = np.zeros_like(a) if h is None else np.asarray(h, float)
    rr = np.sqrt(a * a + hh * hh)
    cos_alpha = np.divide(hh, rr, out=np.ones_like(rr), where=rr > 0)
    area = np.zeros(p.shape[0])
    omega = np.zeros(p.shape[0])
    a2 = (a * a)[:, None]
    n = p.shape[1]

    def sector(u, v):
        phi = np.arctan2(u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0], _dot(u, v))
        return phi * a2[..., 0] / 2.0, phi * (1.0 - cos_alpha)

    def triangle(u, v):
        cr = u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]
        ar = cr / 2.0
        if h is None:
            return ar, np.zeros_like(ar)
        # VOS with apex at height h: vectors (u,-h), (v,-h), (0,0,-h)
        h_ = hh
        lu = np.sqrt(_dot(u, u) + h_ * h_)
        lv = np.sqrt(_dot(v, v) + h_ * h_)
        num = h_ * cr
        den = lu * lv * h_ + h_ * h_ * lv + h_ * h_ * lu + (_dot(u, v) + h_ * h_) * h_
        return ar, 2.0 * np.arctan2(num, den)

    for i in range(n):
        P = p[:, i, :]
        Q = p[:, (i + 1) % n, :]
        d = Q - P
        A = _dot(d, d)
        Bq = _dot(P, d)
        C = _dot(P, P) - a2[:, 0]
        disc = Bq * Bq - A * C
        hit = (disc > 0) & (A > 0)
        sq = np.sqrt(np.where(hit, disc, 0.0))
        Asafe = np.where(A > 0, A, 1.0)
        t1 = np.clip((-Bq - sq) / Asafe, 0.0, 1.0)
        t2 = np.clip((-Bq + sq) / Asafe, 0.0, 1.0)
        hit &= t2 > t1
        S = P + t1[:, None] * d
        E = P + t2[:, None] * d
        # no hit: one sector P->Q
        sa, so = sector(P, Q)
        # hit: sector P->S, triangle S->E, sector E->Q
        s1a, s1o = sector(P, S)
        ta, to = triangle(S, E)
        s2a, s2o = sector(E, Q)
        area += np.where(hit, s1a + ta + s2a, sa)
        omega += np.where(hit, s1o + to + s2o, so)
    sgn = np.where(area < 0, -1.0, 1.0)
    return np.abs(area), np.maximum(omega * sgn, 0.0)


def _plane_frame(a, b, c):
    """Orthonormal in-plane basis (e1, e2) and unit normal of triangles (a, b, c)."""
    n = np.cross(b - a, c - a)
    n = n / np.maximum(_norm(n), 1e-300)[..., None]
    e1 = b - a
    e1 = e1 / np.maximum(_norm(e1), 1e-300)[..., None]
    e2 = np.cross(n, e1)
    return e1, e2, n


def ball_face_excess(centre, radius, tri) -> tuple[np.ndarray, np.ndarray]:
    """For balls (B,3)/(B,) and triangles (B,3,3): volume of the ball inside the cone from
    the centre over the triangle but beyond the triangle's plane, and the area of the
    triangle ∩ ball (the 'window'). Zero where the ball does not reach the plane.

    excess = (r^3 Omega(F∩D) - h Area(F∩D)) / 3, D the disc cut from the ball by the plane.
    """
    B = centre.shape[0]
    ex = np.zeros(B)
    win = np.zeros(B)
    if B == 0:
        return ex, win
    e1, e2, n = _plane_frame(tri[:, 0], tri[:, 1], tri[:, 2])
    h = np.abs(_dot(centre - tri[:, 0], n))
    m = radius > h
    if not np.any(m):
        return ex, win
    cen, r, hm = centre[m], radius[m], h[m]
    foot = cen + (_dot(tri[m, 0] - cen, n[m]))[:, None] * n[m]
    rel = tri[m] - foot[:, None, :]
    p2 = np.stack([_dot(rel, e1[m][:, None, :]), _dot(rel, e2[m][:, None, :])], -1)
    aa = np.sqrt(np.maximum(r * r - hm * hm, 0.0))
    area, om = disc_polygon(p2, aa, hm)
    ex[m] = np.maximum((r**3 * om - hm * area) / 3.0, 0.0)
    win[m] = area
    return ex, win


def ball_tet_parts(x: np.ndarray, r: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact ball_k ∩ tet for the 4 vertex balls of tetrahedra x (M,4,3), radii r (M,4).

    Returns (inside (M,4), excess (M,4), solid_angle (M,4)): inside = sector - excess,
    sector = Omega r^3 / 3, excess = the part of the sector beyond the face opposite k
    (it lies in the neighbouring unit across that face).
    """
    M = x.shape[0]
    omega = np.empty((M, 4))
    for k in range(4):
        o = [i for i in range(4) if i != k]
        omega[:, k] = np.abs(solid_angle(x[:, o[0]] - x[:, k], x[:, o[1]] - x[:, k],
                                         x[:, o[2]] - x[:, k]))
    sector = omega * r**3 / 3.0
    excess = np.zeros((M, 4))
    for k in range(4):
        o = [i for i in range(4) if i != k]
        tri = x[:, o, :]
        # cheap prefilter: distance to the opposite plane
        e1, e2, n = _plane_frame(tri[:, 0], tri[:, 1], tri[:, 2])
        h = np.abs(_dot(x[:, k] - tri[:, 0], n))
        sel = np.flatnonzero(r[:, k] > h)
        if sel.size:
            ex, _ = ball_face_excess(x[sel, k], r[sel, k], tri[sel])
            excess[sel, k] = np.minimum(ex, sector[sel, k])
    return sector - excess, excess, omega


# --------------------------------------------------------------------- Apollonius
def _det3(a, b, c):
    """det of the 3x3 matrix with rows a, b, c (..., 3)."""
    return (a[..., 0] * (b[..., 1] * c[..., 2] - b[..., 2] * c[..., 1])
            - a[..., 1] * (b[..., 0] * c[..., 2] - b[..., 2] * c[..., 0])
            + a[..., 2] * (b[..., 0] * c[..., 1] - b[..., 1] * c[..., 0]))


def _solve_sym(G: np.ndarray, beta: np.ndarray):
    """Solve G z = beta for small (2x2 or 3x3) matrices by the adjugate; ok = non-singular."""
    m = G.shape[1]
    if m == 2:
        det = G[:, 0, 0] * G[:, 1, 1] - G[:, 0, 1] * G[:, 1, 0]
        ok = np.abs(det) > 0
        d = np.where(ok, det, 1.0)
        z0 = (G[:, 1, 1] * beta[:, 0] - G[:, 0, 1] * beta[:, 1]) / d
        z1 = (G[:, 0, 0] * beta[:, 1] - G[:, 1, 0] * beta[:, 0]) / d
        return np.stack([z0, z1], -1), ok
    c0 = np.cross(G[:, 1], G[:, 2])
    c1 = np.cross(G[:, 2], G[:, 0])
    c2 = np.cross(G[:, 0], G[:, 1])
    det = _dot(G[:, 0], c0)
    ok = np.abs(det) > 0
    d = np.where(ok, det, 1.0)
    # inverse = [c0 c1 c2] / det (columns); z = inv @ beta
    z = (c0 * beta[:, 0, None] + c1 * beta[:, 1, None] + c2 * beta[:, 2, None]) / d[:, None]
    return z, ok


def _null_and_particular(A: np.ndarray, beta: np.ndarray):
    """For A (B, m, m+1) of rank m, a null vector q and the min-norm p with A p = beta."""
    m = A.shape[1]
    if m == 2:
        q = np.cross(A[:, 0], A[:, 1])
    else:
        cols = []
        for i in range(4):
            keep = [j for j in range(4) if j != i]
            sub = A[:, :, keep]
            cols.append(((-1) ** i) * _det3(sub[:, 0], sub[:, 1], sub[:, 2]))
        q = np.stack(cols, -1)
    G = np.einsum("bik,bjk->bij", A, A)
    z, ok = _solve_sym(G, beta)
    p = np.einsum("bik,bi->bk", A, z)
    return q, p, ok


def light_cone_roots(A: np.ndarray, beta: np.ndarray, r0: np.ndarray):
    """Solutions (y, rho) of the linear tangency rows A (B, d, d+1) (y, rho) = beta plus
    |y| = r0 + rho (y relative to the reference sphere's centre, radius r0).

    Rows come from subtracting the reference sphere's equation from another sphere's
    (2 (c_k - c_0) . y + 2 (r_k - r_0) rho = |c_k - c_0|^2 - r_k^2 + r_0^2) or from a plane
    (n . y - rho = -dist(c_0, plane), n the unit normal into the pore). Returns y (B, 2, d),
    rho (B, 2), NaN where a root does not exist.
    """
    d = A.shape[1]
    sc = np.maximum(np.abs(A[..., :d]).max(axis=(1, 2)), 1e-300)      # conditioning
    q, p, ok = _null_and_particular(A / sc[:, None, None], beta / (sc * sc)[:, None])
    p = p * sc[:, None]          # particular solution in physical units (y, rho)
    qn = q / np.maximum(_norm(q), 1e-300)[:, None]
    py, pr = p[:, :d], p[:, d] + r0
    qy, qr = qn[:, :d], qn[:, d]
    a = _dot(qy, qy) - qr * qr
    b = _dot(py, qy) - pr * qr
    c = _dot(py, py) - pr * pr
    disc = b * b - a * c
    lin = np.abs(a) < 1e-12
    sq = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        qq = -(b + np.copysign(sq, b))            # numerically stable quadratic roots
        t1 = np.where(lin, -c / (2.0 * b), qq / np.where(lin, 1.0, a))
        t2 = np.where(lin, np.nan, c / qq)
    bad = (~ok) | ((disc < 0) & ~lin)
    t = np.stack([t1, t2], -1)
    t[bad] = np.nan
    rho = p[:, d][:, None] + t * qr[:, None]
    y = py[:, None, :] + t[..., None] * qy[:, None, :]
    return y, rho


def _tangent_roots(pos: np.ndarray, rad: np.ndarray):
    """Both solutions (centre, rho) of |y - c_k| = r_k + rho, k = 0..d (d = 2 or 3).

    pos (B, d+1, d) centres, rad (B, d+1). Returns centres (B, 2, d), rho (B, 2) with NaN
    where a root does not exist.
    """
    rel = pos - pos[:, :1, :]
    dr = rad - rad[:, :1]
    A = np.concatenate([2.0 * rel[:, 1:, :], 2.0 * dr[:, 1:, None]], axis=2)  # (B,d,d+1)
    beta = _dot(rel[:, 1:, :], rel[:, 1:, :]) - rad[:, 1:] ** 2 + rad[:, :1] ** 2
    y, rho = light_cone_roots(A, beta, rad[:, 0])
    return pos[:, :1, :] + y, rho


def _bary(pts: np.ndarray, simplex: np.ndarray) -> np.ndarray:
    """Barycentric coordinates of points (B, K, d) in simplices (B, d+1, d) (NaN if flat)."""
    d = simplex.shape[2]
    T = simplex[:, 1:, :] - simplex[:, :1, :]            # rows: edge vectors (B, d, d)
    rhs = pts - simplex[:, None, 0, :]                    # (B, K, d)
    if d == 2:
        det = T[:, 0, 0] * T[:, 1, 1] - T[:, 0, 1] * T[:, 1, 0]
        ok = np.abs(det) > 0
        dd = np.where(ok, det, 1.0)[:, None]
        l1 = (rhs[..., 0] * T[:, 1, 1, None] - rhs[..., 1] * T[:, 1, 0, None]) / dd
        l2 = (rhs[..., 1] * T[:, 0, 0, None] - rhs[..., 0] * T[:, 0, 1, None]) / dd
        lam = np.stack([l1, l2], -1)
    else:
        c0 = np.cross(T[:, 1], T[:, 2])
        c1 = np.cross(T[:, 2], T[:, 0])
        c2 = np.cross(T[:, 0], T[:, 1])
        det = _dot(T[:, 0], c0)
        ok = np.abs(det) > 0
        dd = np.where(ok, det, 1.0)[:, None]
        lam = np.stack([_dot(rhs, c0[:, None]) / dd, _dot(rhs, c1[:, None]) / dd,
                        _dot(rhs, c2[:, None]) / dd], -1)
    lam0 = 1.0 - lam.sum(-1)
    out = np.concatenate([lam0[..., None], lam], -1)
    out[~ok] = np.nan
    return out


def _pick_root(cen, rho, simplex):
    """Root with rho > 0 whose centre is inside the simplex, else the one nearest to it."""
    lam = _bary(cen, simplex)                              # (B, 2, d+1)
    outside = np.nan_to_num(np.maximum(-lam.min(-1), 0.0), nan=np.inf)
    valid = np.isfinite(rho) & (rho > 0)
    score = np.where(valid, outside, np.inf)
    j = np.argmin(score, axis=1)
    idx = np.arange(rho.shape[0])
    best = rho[idx, j]
    found = np.isfinite(score[idx, j])
    return np.where(found, best, np.nan), cen[idx, j], found, score[idx, j]


def to_plane(x3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (B,3,3) -> in-plane 2-D coordinates (B,3,2) (origin at vertex 0), and area."""
    e1, e2, n = _plane_frame(x3[:, 0], x3[:, 1], x3[:, 2])
    rel = x3 - x3[:, :1, :]
    p2 = np.stack([_dot(rel, e1[:, None, :]), _dot(rel, e2[:, None, :])], -1)
    area = 0.5 * _norm(np.cross(x3[:, 1] - x3[:, 0], x3[:, 2] - x3[:, 0]))
    return p2, area


def throat_closed(p2: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Whether the discs (centres p2 (B,3,2) = triangle vertices, radii r (B,3)) cover the
    triangle. Exact: the max over the triangle of min_k power_k(y) is attained at a vertex of
    the discs' power diagram clipped to the triangle. Returns (closed, best point (B,2)).
    """
    B = p2.shape[0]
    cands = []

    def F(y):
        pw = _dot(y[:, None, :] - p2, y[:, None, :] - p2) - r * r
        return pw.min(axis=1)

    # radical centre
    A = 2.0 * np.stack([p2[:, 1] - p2[:, 0], p2[:, 2] - p2[:, 0]], 1)
    bb = (_dot(p2[:, 1:], p2[:, 1:]) - r[:, 1:] ** 2) - (_dot(p2[:, 0], p2[:, 0])
                                                         - r[:, 0] ** 2)[:, None]
    ok = np.abs(np.linalg.det(A)) > 0
    As = np.where(ok[:, None, None], A, np.eye(2)[None])
    yc = np.linalg.solve(As, bb[..., None])[..., 0]
    lam = _bary(yc[:, None, :], p2)[:, 0]
    inside = ok & np.all(lam >= 0, axis=1)
    cands.append((yc, inside))
    # radical axes ∩ edges
    for (k, l) in ((0, 1), (1, 2), (0, 2)):
        nvec = 2.0 * (p2[:, l] - p2[:, k])
        off = (_dot(p2[:, l], p2[:, l]) - r[:, l] ** 2) - (_dot(p2[:, k], p2[:, k])
                                                           - r[:, k] ** 2)
        for (i, j) in ((0, 1), (1, 2), (2, 0)):
            d = p2[:, j] - p2[:, i]
            den = _dot(nvec, d)
            with np.errstate(divide="ignore", invalid="ignore"):
                s = (off - _dot(nvec, p2[:, i])) / den
            good = np.isfinite(s) & (s >= 0) & (s <= 1)
            y = p2[:, i] + np.where(good, s, 0.0)[:, None] * d
            cands.append((y, good))
    best = np.full(B, -np.inf)
    bestp = np.zeros((B, 2))
    for y, g in cands:
        f = np.where(g, F(y), -np.inf)
        better = f > best
        best = np.where(better, f, best)
        bestp = np.where(better[:, None], y, bestp)
    return best <= 0.0, bestp


def apollonius_2d(p2: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, dict]:
    """Throat radius [m]: circle in the facet plane externally tangent to the three
    cross-section circles (centres p2 (B,3,2), radii r (B,3)); 0 where the discs cover the
    facet (closed throat). Root choice: centre inside the triangle, else nearest to it.
    """
    B = p2.shape[0]
    out = np.zeros(B)
    info = {"fallback": 0}
    if B == 0:
        return out, info
    closed = np.zeros(B, bool)
    ybest = np.zeros((B, 2))
    allov = np.ones(B, bool)
    for (k, l) in ((0, 1), (1, 2), (0, 2)):
        allov &= _norm(p2[:, l] - p2[:, k]) < r[:, k] + r[:, l]
    if np.any(allov):
        closed[allov], ybest[allov] = throat_closed(p2[allov], r[allov])
    cen, rho = _tangent_roots(p2, r)
    val, _, found, _ = _pick_root(cen, rho, p2)
    openm = ~closed
    good = openm & found
    out[good] = val[good]
    fb = openm & ~found
    if np.any(fb & ~allov):
        _, ybest[fb & ~allov] = throat_closed(p2[fb & ~allov], r[fb & ~allov])
    if np.any(fb):
        # open facet without a tangent circle: largest circle centred at the best point
        d = np.sqrt(_dot(ybest[fb][:, None, :] - p2[fb], ybest[fb][:, None, :] - p2[fb]))
        out[fb] = np.maximum((d - r[fb]).min(axis=1), 0.0)
        info["fallback"] = int(fb.sum())
    return out, info


def apollonius_3d(x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, dict]:
    """Pore radius [m]: sphere externally tangent to the four vertex spheres of tetrahedra
    x (M,4,3), radii r (M,4) (the Apollonius / Cayley-Menger sphere). Root with rho > 0 whose
    centre is inside the tetrahedron, else the one nearest to it (its centre may then lie in a
    neighbouring unit, as for any obtuse or flat tetrahedron). Where no tangent sphere exists
    (complex roots) the radius is that of the largest sphere centred at one of the four face
    inscribed-circle centres that touches no vertex sphere (0 if the faces are closed).
    """
    M = x.shape[0]
    out = np.zeros(M)
    info = {"outside": 0, "none": 0}
    if M == 0:
        return out, info
    cen, rho = _tangent_roots(x, r)
    val, _, found, score = _pick_root(cen, rho, x)
    out[found] = val[found]
    nf = np.flatnonzero(~found)
    info["none"] = int(nf.size)
    info["outside"] = int((found & (score > 1e-9)).sum())
    if nf.size:
        best = np.zeros(nf.size)
        for f in range(4):
            o = [i for i in range(4) if i != f]
            tri = x[nf][:, o, :]
            p2, _ = to_plane(tri)
            c2, rh = _tangent_roots(p2, r[nf][:, o])
            _, cc, ok, _ = _pick_root(c2, rh, p2)
            e1, e2, _ = _plane_frame(tri[:, 0], tri[:, 1], tri[:, 2])
            y = tri[:, 0] + cc[:, :1] * e1 + cc[:, 1:2] * e2
            dist = np.sqrt(_dot(y[:, None, :] - x[nf], y[:, None, :] - x[nf])) - r[nf]
            best = np.maximum(best, np.where(ok, np.maximum(dist.min(1), 0.0), 0.0))
        out[nf] = best
    return out, info


def triangle_void_area(p2: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Void area [m^2] of facets: triangle minus the three vertex discs (exact disc ∩
    triangle), pair lenses added back (half of each overlapping pair's lens lies in the
    facet). Clipped at 0.
    """
    B = p2.shape[0]
    tri_area = 0.5 * np.abs((p2[:, 1, 0] - p2[:, 0, 0]) * (p2[:, 2, 1] - p2[:, 0, 1])
                            - (p2[:, 1, 1] - p2[:, 0, 1]) * (p2[:, 2, 0] - p2[:, 0, 0]))
    solid = np.zeros(B)
    for k in range(3):
        u = p2[:, (k + 1) % 3] - p2[:, k]
        v = p2[:, (k + 2) % 3] - p2[:, k]
        cr = np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
        th = np.arctan2(cr, _dot(u, v))
        a = 0.5 * th * r[:, k] ** 2
        hk = cr / np.maximum(_norm(v - u), 1e-300)       # distance to the opposite edge
        x = np.flatnonzero(r[:, k] > hk)
        if x.size:
            a[x], _ = disc_polygon(p2[x] - p2[x, k:k + 1, :], r[x, k])
        solid += a
    for (k, l) in ((0, 1), (1, 2), (0, 2)):
        d = _norm(p2[:, l] - p2[:, k])
        solid -= 0.5 * lens_area(r[:, k], r[:, l], d)
    return np.maximum(tri_area - solid, 0.0)


def lens_area(r1, r2, d):
    """Area of the intersection of two discs."""
    r1, r2, d = np.broadcast_arrays(r1, r2, d)
    out = np.zeros(d.shape)
    part = (d < r1 + r2) & (d > np.abs(r1 - r2))
    if np.any(part):
        a, b, dd = r1[part], r2[part], d[part]
        c1 = np.clip((dd * dd + a * a - b * b) / (2 * dd * a), -1, 1)
        c2 = np.clip((dd * dd + b * b - a * a) / (2 * dd * b), -1, 1)
        k = np.sqrt(np.maximum((-dd + a + b) * (dd + a - b) * (dd - a + b) * (dd + a + b), 0))
        out[part] = a * a * np.arccos(c1) + b * b * np.arccos(c2) - 0.5 * k
    inside = d <= np.abs(r1 - r2)
    out[inside] = np.pi * np.minimum(r1, r2)[inside] ** 2
    return out


# ------------------------------------------------------------------------- MS-P
def _msp_prepare(p2, r):
    tri_area = 0.5 * np.abs((p2[:, 1, 0] - p2[:, 0, 0]) * (p2[:, 2, 1] - p2[:, 0, 1])
                            - (p2[:, 1, 1] - p2[:, 0, 1]) * (p2[:, 2, 0] - p2[:, 0, 0]))
    theta = np.empty(r.shape)
    for k in range(3):
        u = p2[:, (k + 1) % 3] - p2[:, k]
        v = p2[:, (k + 2) % 3] - p2[:, k]
        theta[:, k] = np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), _dot(u, v))
    d = np.stack([_norm(p2[:, l] - p2[:, k]) for (k, l) in ((0, 1), (1, 2), (2, 0))], -1)
    return tri_area - 0.5 * np.sum(theta * r * r, axis=1), theta, d


def _msp_balance(prep, r, R):
    """f(R) = A_nw - R (L_ns + L_nw) for meniscus radius R (B,): A_nw the non-wetting area
    (void minus the three wetting corners bounded by menisci of radius R), L_ns the grain
    perimeter it touches, L_nw the meniscus length."""
    a_nw, theta, dd = prep
    a_nw = a_nw.copy()
    used = np.zeros(r.shape)
    l_nw = np.zeros(R.shape)
    for c, (k, l) in enumerate(((0, 1), (1, 2), (2, 0))):
        d = dd[:, c]
        ak, al = r[:, k] + R, r[:, l] + R
        has = ak + al > d                       # the meniscus circle touches both grains
        xk = (d * d + ak * ak - al * al) / (2 * d)
        yk = np.sqrt(np.maximum(ak * ak - xk * xk, 0.0))
        phik = np.arctan2(yk, xk)
        phil = np.arctan2(yk, d - xk)
        alpha = np.pi - phik - phil             # angle at the meniscus centre
        corner = 0.5 * (d * yk - r[:, k] ** 2 * phik - r[:, l] ** 2 * phil - R * R * alpha)
        a_nw -= np.where(has, corner, 0.0)
        used[:, k] += np.where(has, phik, 0.0)
        used[:, l] += np.where(has, phil, 0.0)
        l_nw += np.where(has, R * alpha, 0.0)
    l_ns = np.sum(r * np.maximum(theta - used, 0.0), axis=1)
    return a_nw - R * (l_ns + l_nw)


def _msp_balance_angle(prep, r, R, angle):
    """The MS-P balance at receding contact angle `angle` [rad], 0 < angle < pi/2:
    f(R) = A_nw - R (L_nw + cos(angle) L_ns).

    Derivation (Princen 1969; Mason & Morrow 1991, their Eq. for a uniform tube of any
    cross-section): when the non-wetting meniscus advances by dx along the throat axis, the
    work Pc A_nw dx equals the new interfacial energy, gamma L_nw dx of non-wetting/wetting
    interface plus (gamma_ns - gamma_ws) L_ns dx = gamma cos(angle) L_ns dx of solid that
    changes from wetted to non-wetted (Young). The corner menisci are arcs of radius R in the
    cross-section (no curvature along the axis), Pc = gamma / R, hence A_nw = R (L_nw +
    cos(angle) L_ns); angle = 0 is `_msp_balance`.

    Corner geometry: the arc of radius R meets grain circle k (radius r_k) at the contact
    angle, measured through the wetting corner, so its centre O is at distance a_k with
    a_k^2 = r_k^2 + R^2 + 2 r_k R cos(angle) from the grain centre (r_k + R when the angle is
    0: tangency). In the triangle (grain centre k, contact point P_k, O) the angles are
    delta_k at the grain centre, pi - angle at P_k and eps_k = angle - delta_k at O, with
    tan delta_k = R sin(angle) / (r_k + R cos(angle)). The contact point lies delta_k closer
    to the edge than the line k-O, so the wetting corner is the triangle (k, O, l) minus the
    two triangles (k, P_k, O) (area r_k R sin(angle) / 2 each), the grain sectors of angle
    phi_k - delta_k and the meniscus sector of angle alpha - eps_k - eps_l (alpha the angle
    at O); the meniscus length is R (alpha - eps_k - eps_l). A corner has a meniscus when
    the circle of radius R reaches both grains (a_k + a_l > d) with both contact points on
    the pore side of the edge (phi_k >= delta_k, phi_l >= delta_l) and a positive arc
    between them; otherwise it stays open (as at zero angle when a_k + a_l <= d). Every
    extra condition holds identically at angle 0, and every term tends to its zero-angle
    form, so R is continuous as the angle tends to 0.
    """
    a_nw, vertex, dd = prep
    a_nw = a_nw.copy()
    c, s = np.cos(angle), np.sin(angle)
    used = np.zeros(r.shape)
    l_nw = np.zeros(R.shape)
    for j, (k, l) in enumerate(((0, 1), (1, 2), (2, 0))):
        d = dd[:, j]
        rk, rl = r[:, k], r[:, l]
        ak = np.sqrt(rk * rk + R * R + 2.0 * rk * R * c)
        al = np.sqrt(rl * rl + R * R + 2.0 * rl * R * c)
        xk = (d * d + ak * ak - al * al) / (2 * d)
        yk = np.sqrt(np.maximum(ak * ak - xk * xk, 0.0))
        phik = np.arctan2(yk, xk)
        phil = np.arctan2(yk, d - xk)
        alpha = np.pi - phik - phil
        dk = np.arctan2(R * s, rk + R * c)
        dl = np.arctan2(R * s, rl + R * c)
        ek, el = angle - dk, angle - dl
        arc = alpha - ek - el
        has = (ak + al > d) & (phik >= dk) & (phil >= dl) & (arc >= 0)
        corner = 0.5 * (d * yk - (rk + rl) * R * s - rk * rk * (phik - dk)
                        - rl * rl * (phil - dl) - R * R * arc)
        a_nw -= np.where(has, corner, 0.0)
        used[:, k] += np.where(has, phik - dk, 0.0)
        used[:, l] += np.where(has, phil - dl, 0.0)
        l_nw += np.where(has, R * arc, 0.0)
    l_ns = np.sum(r * np.maximum(vertex - used, 0.0), axis=1)
    return a_nw - R * (l_nw + c * l_ns)


def msp_radius(p2: np.ndarray, r: np.ndarray, r_inscribed: np.ndarray,
               iterations: int = 45, contact_angle_deg: float = 0.0) -> np.ndarray:
    """Mayer-Stowe-Princen entry radius [m] of facets p2 (B,3,2) with cross-section radii
    r (B,3): the meniscus radius R with A_nw(R) = R (L_nw + cos(theta) L_ns), theta the
    receding contact angle `contact_angle_deg` [degrees, 0 <= theta < 90]. Found by bisection
    on (0, r_inscribed / cos(theta)] (relative precision 2^-45); closed throats give 0.
    Corners whose grains are too far apart for a meniscus of radius R stay open (no corner).
    The entry pressure of the throat is gamma / R (a prismatic meniscus), not 2 gamma / R:
    the contact angle is inside R (it grows with theta), not a cos(theta) factor on top.
    theta = 0 runs the zero-angle balance `_msp_balance` (the same numbers bit for bit as
    before contact angles existed); theta > 0 `_msp_balance_angle`, which tends to it.

    References: Mayer & Stowe (1965), J. Colloid Sci. 20:893-911; Princen (1969), J. Colloid
    Interface Sci. 30:69-75 and 359-371; Mason & Morrow (1991), J. Colloid Interface Sci.
    141:262-274.
    """
    theta = float(contact_angle_deg)
    if not (np.isfinite(theta) and 0.0 <= theta < 90.0):
        raise ValueError(f"contact_angle_deg: {contact_angle_deg!r}, allowed an angle in "
                         "[0, 90) degrees")
    B = p2.shape[0]
    out = np.zeros(B)
    sel = np.flatnonzero(r_inscribed > 0)
    if sel.size == 0:
        return out
    P, rr, hi = p2[sel], r[sel], r_inscribed[sel].copy()
    prep = _msp_prepare(P, rr)
    if theta == 0.0:
        def balance(R):
            return _msp_balance(prep, rr, R)
    else:
        rad = np.radians(theta)
        hi = hi / np.cos(rad)      # the tube analogue r / (2 cos theta) lies below this

        def balance(R):
            return _msp_balance_angle(prep, rr, R, rad)
    top = hi.copy()
    lo = np.zeros(sel.size)
    capped = balance(hi) >= 0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        pos = balance(mid) > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    res = 0.5 * (lo + hi)
    res[capped] = top[capped]
    out[sel] = res
    return out


# ------------------------------------------------------------- compiled fast paths
def tet_solids(x: np.ndarray, r: np.ndarray):
    """(volume, inside (M,4), excess (M,4), lens (M,)) of tetrahedra via the compiled kernel
    (same closed forms as ball_tet_parts / dihedral_angles + lens_volume)."""
    from ._kernels import tet_kernel

    return tet_kernel(np.ascontiguousarray(x, float), np.ascontiguousarray(r, float))


def throat_geometry(tx: np.ndarray, tr: np.ndarray):
    """(inscribed radius, void area, n fallbacks) of facets (T,3,3)/(T,3) via the kernel
    (same as apollonius_2d(to_plane(...)) and triangle_void_area)."""
    from ._kernels import throat_kernel

    rij, area, fb = throat_kernel(np.ascontiguousarray(tx, float),
                                  np.ascontiguousarray(tr, float))
    return rij, area, int(fb.sum())


def pore_radii(x: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, dict]:
    """apollonius_3d via the compiled kernel (fallback for units without a tangent sphere
    computed by apollonius_3d itself)."""
    from ._kernels import pore_kernel

    val, found, score = pore_kernel(np.ascontiguousarray(x, float),
                                    np.ascontiguousarray(r, float))
    info = {"none": int((~found).sum()), "outside": int((found & (score > 1e-9)).sum())}
    nf = np.flatnonzero(~found)
    if nf.size:
        val[nf], _ = apollonius_3d(x[nf], r[nf])
    return val, info
