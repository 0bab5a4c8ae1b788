"""Slow, obviously-correct reference implementations (test oracles, one unit at a time).

Nothing here is used by `build_network`; tests compare the fast closed forms against these.
* `tangent_sphere`: all solutions of |y - c_k| - r_k = rho by Newton root finding from many
  starts, then the same root rule as the fast code (centre inside, else nearest).
* `largest_sphere_in_unit`: max over y in the simplex of min_k(|y - c_k| - r_k) by SLSQP.
* `facet_closed`: whether the discs cover the triangle, by dense sampling.
* `void_volume_mc`: Monte Carlo void volume of a tetrahedron among any set of spheres.
* `check_regular`: brute force emptiness of every orthosphere (with periodic images).
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize, root


def _bary(y, simplex):
    T = (simplex[1:] - simplex[0]).T
    lam = np.linalg.solve(T, y - simplex[0])
    return np.concatenate([[1 - lam.sum()], lam])


def tangent_sphere(c: np.ndarray, r: np.ndarray, n_starts: int = 60, seed: int = 0):
    """Radius (and centre) of the sphere/circle tangent to all d+1 spheres/circles (c (d+1,d),
    r (d+1,)), chosen like the fast code; (nan, None) when there is no positive root."""
    c = np.asarray(c, float)
    r = np.asarray(r, float)
    d = c.shape[1]
    s = float(np.mean(r))
    cs, rs = c / s, r / s
    rng = np.random.default_rng(seed)
    lo, hi = cs.min(0) - 1, cs.max(0) + 1

    def f(z):
        y, rho = z[:d], z[d]
        return np.linalg.norm(cs - y, axis=1) - rs - rho

    roots = []
    for k in range(n_starts):
        y0 = cs.mean(0) if k == 0 else lo + rng.random(d) * (hi - lo)
        rho0 = np.min(np.linalg.norm(cs - y0, axis=1) - rs)
        sol = root(f, np.concatenate([y0, [rho0]]), method="hybr", options={"xtol": 1e-14})
        if sol.success and np.max(np.abs(f(sol.x))) < 1e-10 and sol.x[d] > 0:
            if not any(np.allclose(sol.x, q, atol=1e-8) for q in roots):
                roots.append(sol.x)
    if not roots:
        return np.nan, None
    scores = []
    for z in roots:
        lam = _bary(z[:d], cs)
        scores.append(max(-lam.min(), 0.0) if lam.min() < -1e-9 else 0.0)
    j = int(np.argmin(scores))
    return roots[j][d] * s, roots[j][:d] * s


def largest_sphere_in_unit(c: np.ndarray, r: np.ndarray) -> float:
    """max over y in the simplex spanned by c of min_k(|y - c_k| - r_k) (SLSQP, many starts)."""
    c = np.asarray(c, float)
    r = np.asarray(r, float)
    s = float(np.mean(r))
    cs, rs = c / s, r / s
    k1 = len(cs)
    best = -np.inf
    rng = np.random.default_rng(1)
    for k in range(12):
        lam0 = np.full(k1, 1.0 / k1) if k == 0 else rng.dirichlet(np.ones(k1))
        y0 = lam0 @ cs
        t0 = np.min(np.linalg.norm(cs - y0, axis=1) - rs)
        z0 = np.concatenate([lam0[:-1], [t0]])

        def pos(z):
            lam = np.concatenate([z[:-1], [1 - z[:-1].sum()]])
            return lam @ cs

        cons = [{"type": "ineq", "fun": (lambda z, i=i: np.linalg.norm(cs[i] - pos(z))
                                         - rs[i] - z[-1])} for i in range(k1)]
        cons.append({"type": "ineq", "fun": lambda z: np.concatenate(
            [z[:-1], [1 - z[:-1].sum()]])})
        res = minimize(lambda z: -z[-1], z0, method="SLSQP", constraints=cons,
                       options={"ftol": 1e-14, "maxiter": 500})
        if res.success:
            best = max(best, res.x[-1])
    return best * s


def facet_closed(p2: np.ndarray, r: np.ndarray, n: int = 400) -> bool:
    """True when the three discs cover the triangle p2 (3,2), checked on a dense grid."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    m = u + v <= 1
    pts = p2[0] + u[m, None] * (p2[1] - p2[0]) + v[m, None] * (p2[2] - p2[0])
    d = np.linalg.norm(pts[:, None, :] - p2[None], axis=2)
    return bool(np.all(np.any(d <= r[None], axis=1)))


def void_volume_mc(x: np.ndarray, centres: np.ndarray, radii: np.ndarray,
                   n: int = 200_000, seed: int = 0) -> tuple[float, float]:
    """Monte Carlo void volume of tetrahedron x (4,3) among spheres (centres (K,3), radii),
    with its standard error."""
    rng = np.random.default_rng(seed)
    lam = rng.dirichlet(np.ones(4), n)
    pts = lam @ x
    e = x[1:] - x[0]
    V = abs(np.dot(e[0], np.cross(e[1], e[2]))) / 6
    solid = np.zeros(n, bool)
    for c, rr in zip(centres, radii):
        solid |= np.einsum("ij,ij->i", pts - c, pts - c) < rr * rr
    f = 1 - solid.mean()
    return V * f, V * np.sqrt(f * (1 - f) / n)


def check_regular(tri, tol: float = 1e-6) -> int:
    """Number of kept tetrahedra whose orthosphere is not empty (power of some sphere image
    below the orthoradius^2 by more than tol * r^2): 0 for a correct regular triangulation."""
    from scipy.spatial import cKDTree

    pk = tri.packing
    L, per = pk.lengths, np.array(pk.periodic)
    x, r = pk.positions, pk.radii
    shifts = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
    shifts = shifts[np.all((shifts == 0) | per, axis=1)]
    pts = (x[None] + shifts[:, None, :] * L).reshape(-1, 3)
    rad = np.tile(r, len(shifts))
    tree = cKDTree(pts)
    c = tri.orthocentre
    R = np.sqrt(np.maximum(tri.ortho2, 0) + r.max() ** 2)
    bad = 0
    for m, nb in enumerate(tree.query_ball_point(c, R * 1.0001)):
        nb = np.asarray(nb)
        if nb.size == 0:
            continue
        pw = np.sum((pts[nb] - c[m]) ** 2, axis=1) - rad[nb] ** 2
        if np.any(pw < tri.ortho2[m] - tol * r.mean() ** 2):
            bad += 1
    return bad


def void_fraction_mc(packing, n: int = 1_000_000, seed: int = 0) -> tuple[float, float]:
    """Independent, vectorised Monte Carlo void fraction of a packing (true void: a point is
    solid when it lies in any ball; periodic axes wrap, walls bound the box). (value, s.e.)
    Balls are grouped in radius classes (factor 2 within a class), each with its own tree and
    query radius, so a large ball is never crowded out of the nearest-neighbour list by many
    small ones (size ratio 10)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    L, lo = packing.lengths, packing.lower
    per = np.array(packing.periodic)
    box = np.where(per, L, 1e3 * L.max())
    x = packing.positions - lo
    x = np.where(per, np.mod(x, L), x + 0.5 * box)
    x = np.where(x >= box, 0.0, x)
    r = packing.radii
    cls = np.floor(np.log2(r.max() / r)).astype(int)
    groups = []
    for c in np.unique(cls):
        idx = np.flatnonzero(cls == c)
        groups.append((cKDTree(x[idx], boxsize=box), r[idx], float(r[idx].max()),
                       min(32, len(idx))))
    solid = 0
    done = 0
    while done < n:
        m = min(200_000, n - done)
        pts = rng.random((m, 3)) * L
        pts = np.where(per, pts, pts + 0.5 * box)
        hit = np.zeros(m, bool)
        for tree, rr_, rmax, k in groups:
            d, idx = tree.query(pts, k=k, distance_upper_bound=rmax)
            d = d.reshape(m, -1)
            idx = idx.reshape(m, -1)
            ok = idx < len(rr_)
            rr = np.where(ok, rr_[np.minimum(idx, len(rr_) - 1)], 0.0)
            hit |= np.any(ok & (d < rr), axis=1)
        solid += int(np.sum(hit))
        done += m
    phi = 1.0 - solid / n
    return phi, float(np.sqrt(phi * (1 - phi) / n))
