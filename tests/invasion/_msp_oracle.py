"""An independent Mayer-Stowe-Princen (MS-P) oracle for tests: one throat, plain Python.

Written from the geometry, not from granpore.network.geometry: the non-wetting region of the
throat cross-section is traced along its boundary (corner menisci of radius R, bare grain
arcs, open edge segments), its area integrated by Green's theorem, A = 1/2 closed-integral
of (x dy - y dx), and its interface lengths summed arc by arc. The corner meniscus of corner
(k, l) is the circle of radius R that crosses both grain circles at the contact angle theta
(checked at each contact point from the two normals). The MS-P balance (Princen 1969; Mason &
Morrow 1991) A_nw = R (L_nw + cos(theta) L_ns) is solved for R with scipy's brentq.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import brentq


def _circle_cross(c1, r1, c2, r2):
    """The two crossing points of circles (c1, r1), (c2, r2), or None."""
    d = math.dist(c1, c2)
    if abs(d - (r1 + r2)) <= 1e-12 * (r1 + r2):            # tangent (zero contact angle)
        t = (c1[0] + r1 * (c2[0] - c1[0]) / d, c1[1] + r1 * (c2[1] - c1[1]) / d)
        return (t, t)
    if d >= r1 + r2 or d <= abs(r1 - r2):
        return None
    x = (d * d + r1 * r1 - r2 * r2) / (2 * d)
    h = math.sqrt(max(r1 * r1 - x * x, 0.0))
    ex = ((c2[0] - c1[0]) / d, (c2[1] - c1[1]) / d)
    m = (c1[0] + x * ex[0], c1[1] + x * ex[1])
    return ((m[0] - h * ex[1], m[1] + h * ex[0]), (m[0] + h * ex[1], m[1] - h * ex[0]))


def _left(a, b, p):
    """Signed distance of p from the line a -> b (positive on the left)."""
    return ((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) / math.dist(a, b)


def _ang(c, p):
    return math.atan2(p[1] - c[1], p[0] - c[0])


def _arc(c, rho, ta, tb):
    """Green's-theorem term 1/2 int (x dy - y dx) along the arc of circle (c, rho) from
    parameter ta to tb (either direction)."""
    return 0.5 * (rho * c[0] * (math.sin(tb) - math.sin(ta))
                  - rho * c[1] * (math.cos(tb) - math.cos(ta)) + rho * rho * (tb - ta))


def corner(ck, rk, cl, rl, R, theta):
    """The meniscus of corner (k, l) (pore on the left of k -> l): (O, P_k, P_l), or None
    when a circle of radius R crossing both grains at angle theta does not close the corner
    on the pore side of the edge."""
    ak = math.sqrt(rk * rk + R * R + 2 * rk * R * math.cos(theta))
    al = math.sqrt(rl * rl + R * R + 2 * rl * R * math.cos(theta))
    pts = _circle_cross(ck, ak, cl, al)
    if pts is None:
        return None
    o = max(pts, key=lambda p: _left(ck, cl, p))          # centre on the pore side
    cross_k = _circle_cross(ck, rk, o, R)
    cross_l = _circle_cross(cl, rl, o, R)
    # first crossing met from the edge along each grain: the one nearest to the edge line
    pk = min(cross_k, key=lambda p: _left(ck, cl, p))
    pl = min(cross_l, key=lambda p: _left(ck, cl, p))
    for c, r, p in ((ck, rk, pk), (cl, rl, pl)):             # the contact angle holds
        ns = ((p[0] - c[0]) / r, (p[1] - c[1]) / r)         # solid normal into the fluid
        nw = ((p[0] - o[0]) / R, (p[1] - o[1]) / R)         # interface normal into water
        assert abs(-(ns[0] * nw[0] + ns[1] * nw[1]) - math.cos(theta)) < 1e-9
    if _left(ck, cl, pk) < 0 or _left(ck, cl, pl) < 0:
        return None
    # the wetting arc runs counter-clockwise about O from P_k to P_l and must not pass the
    # directions of the grain centres (that part of the circle lies inside the grains)
    t1 = _ang(o, pk)
    span = (_ang(o, pl) - t1) % (2 * math.pi)
    for c in (ck, cl):                                      # (its end points: theta = 0)
        if 1e-9 < (_ang(o, c) - t1) % (2 * math.pi) < span - 1e-9:
            return None
    return o, pk, pl, t1, t1 + span


def balance(centres, radii, R, theta):
    """(A_nw, L_nw, L_ns) of the non-wetting region at meniscus radius R."""
    c = [tuple(map(float, p)) for p in centres]
    r = [float(x) for x in radii]
    if _left(c[0], c[1], c[2]) < 0:                         # counter-clockwise triangle
        c, r = [c[0], c[2], c[1]], [r[0], r[2], r[1]]
    edges = ((0, 1), (1, 2), (2, 0))
    corners = [corner(c[k], r[k], c[l], r[l], R, theta) for k, l in edges]
    area = l_nw = l_ns = 0.0
    # where the boundary leaves / reaches each grain: per corner (k, l), a point on k and on l
    ends = []
    for (k, l), m in zip(edges, corners, strict=True):
        if m is None:
            d = math.dist(c[k], c[l])
            if d < r[k] + r[l]:
                raise AssertionError("overlapping grains without a corner meniscus")
            u = ((c[l][0] - c[k][0]) / d, (c[l][1] - c[k][1]) / d)
            ek = (c[k][0] + r[k] * u[0], c[k][1] + r[k] * u[1])
            el = (c[l][0] - r[l] * u[0], c[l][1] - r[l] * u[1])
            area += 0.5 * (ek[0] * el[1] - el[0] * ek[1])    # open edge segment
            ends.append((ek, el))
        else:
            o, pk, pl, ta, tb = m
            area += _arc(o, R, ta, tb)
            l_nw += R * (tb - ta)
            ends.append((pk, pl))
    for j, (_, l) in enumerate(edges):                      # bare arc of grain l, clockwise
        a = ends[j][1]                                      # reached from corner (k, l)
        b = ends[(j + 1) % 3][0]                            # left into corner (l, next)
        ta = _ang(c[l], a)
        span = (ta - _ang(c[l], b)) % (2 * math.pi)
        area += _arc(c[l], r[l], ta, ta - span)
        l_ns += r[l] * span
    return area, l_nw, l_ns


def msp_oracle(centres, radii, theta_deg: float, r_max: float) -> float:
    """MS-P meniscus radius: the first root in (0, r_max] of A_nw - R (L_nw + cos L_ns)."""
    theta = math.radians(theta_deg)

    def f(R):
        a, lnw, lns = balance(centres, radii, R, theta)
        return a - R * (lnw + math.cos(theta) * lns)

    grid = np.linspace(r_max * 1e-3, r_max, 400)
    vals = [f(x) for x in grid]
    for i in range(len(grid) - 1):
        if vals[i] > 0 >= vals[i + 1]:
            return brentq(f, grid[i], grid[i + 1], xtol=1e-15, rtol=1e-14)
    raise AssertionError("no MS-P root below r_max")
