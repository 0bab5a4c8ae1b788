"""Sphere geometry of pendular rings and face menisci: the critical curvatures of cooperative
imbibition (vectorised numpy; SI units; curvatures kappa = Pc / gamma in 1/m; the contact
angle ``theta`` in radians, measured through the water, 0 <= theta < pi/2).

The physics these functions serve (where rings exist, what each criterion fills) is specified
in `granpore.invasion.cooperative`; this module is only the geometry.

Pendular ring (toroidal approximation)
--------------------------------------
Two spheres, radii R1, R2, centres a distance d apart on the x axis (sphere 1 at x = 0,
sphere 2 at x = d; d < R1 + R2 overlapping, = touching, > gapped). The ring's meridian (its
section by a plane through the axis) is a circle of radius r1, centred at (x_c, q), q > 0.
It meets sphere k at the contact angle theta, so the two circles cross at theta:

    |C - S_k|^2 = D_k^2 = R_k^2 + r1^2 + 2 R_k r1 cos(theta)          (law of cosines)

(theta = 0: externally tangent, D_k = R_k + r1). Given r1, C is the intersection of two
circles about S_1 and S_2 (closed form):

    x_c = (d^2 + D_1^2 - D_2^2) / (2 d),   q = sqrt(D_1^2 - x_c^2),
    D_1^2 - D_2^2 = (R_1 - R_2)(R_1 + R_2 + 2 r1 cos theta).

The neck radius (the ring's azimuthal radius at its waist) is r2 = q - r1 and the toroidal
mean curvature gives Pc = gamma (1/r1 - 1/r2). The filling angle on sphere k (angle at S_k
between the axis and the contact circle) is beta_k = phi_k - omega_k, with phi_k the polar
angle of C seen from S_k (phi_1 = atan2(q, x_c), phi_2 = atan2(q, d - x_c)) and omega_k the
angle at S_k between C and the contact point, cos(omega_k) = (R_k + r1 cos theta) / D_k.
For equal touching spheres (d = 2R, x_c = R) this is the textbook form:

    r1 = R (1 - cos beta) / cos(beta + theta),   r2 = R sin beta - r1 (1 - sin(beta + theta)).

(Proof: the contact point P = (R - R cos beta, R sin beta) measured from the neck plane and
C - P = r1 (-cos(beta + theta), sin(beta + theta)); C on the neck plane gives r1, and
r2 = C_y - r1.) A gapped edge (d > R1 + R2) has a ring only while r2 > 0, and along that
family kappa(r1) rises from -inf (r2 -> 0) to a maximum kappa_max and then falls: the
branch beyond the maximum is the stable one under a set pressure (the ring's volume grows as
Pc falls), so a ring exists on a gapped edge only for kappa <= kappa_max -- the
curvature-dependent gap limit (touching and overlapping edges: kappa_max = +inf). The
branch ends at kappa_inf where beta_k + theta reaches 90 degrees on either sphere (equal
spheres: only as r1 -> inf, kappa_inf = -1/r2(inf) < 0) or, for unequal spheres, where the
neck closes first (kappa_inf = -inf); curvatures at or below kappa_inf raise ValueError.
The branch is found per edge by a scan of a log grid of r1 (384 points from 1e-13 to 1e7
times R1 + R2) and refined by bisection (its ends) and golden section (kappa_max); inverses
(kappa -> r1) use a tabulated bracket (48 points along the branch) and root steps in log r1.
The ring families, the inverses and the root searches of (b), (c) and (d) run as compiled
scalar loops (`granpore.invasion._ring_kernels`, numba): the grid is scanned from every 8th
point, with the fine points evaluated only where the coarse ones change (the same run as the
whole grid: the valid r1 form one interval, kappa has one maximum along it); an inverse
takes Newton steps with the analytic dkappa/dr1 from the table cell's secant point; the roots
of (c) and (d) take Newton steps with the analytic slopes of the filling angles and of the
meniscus in the scan cell (Illinois where they do not settle), (d) finds its cell by
bisection over the scan points (its gap falls monotonically as kappa falls: the filling
angles grow along the branch), and the scan of (c) inverts the ring only where the meniscus
part alone does not decide the sign. The vectorised numpy originals are kept as references
(``UnitRings(..., reference=True)``, `meniscus_meniscus_curvature_reference`,
`meniscus_ring_curvature_reference`, `ring_merger_curvature_reference`) and the tests
compare the two; they agree to the references' stopping tolerance (~1e-12 relative).

Ring volume: the water between the meniscus and the spheres, rotated about the axis
(cross-sections of both spheres are concentric discs, so the solid's section is the larger):

    V = pi [ int_{x1}^{x2} y(x)^2 dx - int (R1^2 - x^2) dx - int (R2^2 - (x - d)^2) dx ],
    y(x) = q - sqrt(r1^2 - (x - x_c)^2),

x1, x2 the contact planes, the sphere integrals over where each sphere is the outer one
(split at the plane of equal sections). Closed form below. The share of a ring inside a
tetrahedral unit is its dihedral angle at the edge over 2 pi (the unit's faces through the
edge are planes through the ring's axis).

Face meniscus (spherical cap) and the 4-sphere ball
---------------------------------------------------
The meniscus that water in a throat (face) presents to an air unit is a piece of a sphere of
radius rho = 2 / kappa (Gladkikh & Bryant 2005; Mason & Mellor 1995), its centre C on the air
side, meeting the three face spheres at theta: |C - S_k|^2 = R_k^2 + rho^2 + 2 R_k rho cos
theta. Subtracting pairs leaves two linear equations, so in the face frame C = (X, Y, Z) with
X, Y linear in rho and Z^2 = D_0^2 - X^2 - Y^2 quadratic in rho; the face's smallest meniscus
(Z = 0) is the contact-angle form of the throat's inscribed circle (theta = 0: r_ij). The
same construction with four spheres (three linear equations, one quadratic) gives the ball
that meets all four spheres of a unit at theta: for theta = 0 the inscribed sphere r_i.

Criteria (all critical curvatures kappa [1/m]; a unit at kappa > value does not fill by it)
-----------------------------------------------------------------------------------------
Two interfaces touch where their contact zones on a sphere they share meet. A ring on edge
(a, b) lies inside the cone at S_a of half-angle beta_a about the direction to S_b (its
meridian arc bends away from S_a), so two rings (a, b), (a, c) touch exactly when
beta_a^(ab) + beta_a^(ac) = angle(b, a, c); a face meniscus touches sphere k in the circle of
angular radius omega_k = arccos((R_k + rho cos theta) / D_k) about the direction to its
centre (theta = 0: the tangent point).

(a) `haines_curvature`: 2 / rho_4, rho_4 the ball meeting all four spheres at theta (the
    inscribed-sphere criterion; the air ball of the face meniscus no longer fits the unit).
(b) `meniscus_meniscus_curvature`: the menisci of the two faces sharing edge (i, j) touch on
    sphere i or j: angle(C_f - S_i, C_g - S_i) = omega_f + omega_g. At theta = 0 the contact
    zones are points and the two balls meet only when both meet all four spheres, so (b)
    coincides with (a) in a tetrahedron and is reported as NaN ("not before (a)").
(c) `meniscus_ring_curvature`: the meniscus of face f (opposite vertex l) touches the ring on
    edge (k, l), k in f, on sphere k: angle(C_f - S_k, S_l - S_k) = omega_k + beta_k^(kl).
(d) `ring_merger_curvature`: the rings on the two face edges at corner a of a face merge:
    beta_a^(ab) + beta_a^(ac) = angle(b, a, c).

Every criterion returns NaN where it does not occur before (a) (b, c), where the geometry
does not exist (walls, degenerate units), or where a ring cannot exist (gap limit).

References
----------
Melrose (1965), SPE Journal 5:259-271; Mason & Mellor (1995), J. Colloid Interface Sci.
176:214-225; Gladkikh & Bryant (2005), J. Colloid Interface Sci. 288:526-539; Blunt (2017),
Multiphase Flow in Permeable Media, Cambridge University Press, ch. 4.
"""

from __future__ import annotations

import functools

import numpy as np

# local index conventions of a tetrahedral unit (vertices 0..3)
EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
EDGE_INDEX = {frozenset(e): n for n, e in enumerate(EDGES)}
FACES = ((1, 2, 3), (0, 2, 3), (0, 1, 3), (0, 1, 2))   # face f is opposite vertex f

_BISECT = 80          # bisection steps (interval shrinks 2^-80 in log r1 or kappa)
_R1_SPAN = 1e7        # largest meridian radius tried, in units of (R1 + R2)
_AFTER_HAINES = 1e-6  # (b) counts only if it comes this much (relative) before (a)


def _quiet(fun):
    """Run fun with numpy's invalid/divide warnings off: NaN marks geometry that does not
    exist (walls, no root) by design."""
    @functools.wraps(fun)
    def wrapper(*args, **kwargs):
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            return fun(*args, **kwargs)
    return wrapper


def _dot(a, b):
    return np.einsum("...i,...i->...", a, b)


def _norm(a):
    return np.sqrt(_dot(a, a))


def _angle(u, v):
    """Angle [rad] between vectors u, v (..., 3), robust near 0 and pi."""
    return np.arctan2(_norm(np.cross(u, v)), _dot(u, v))


def _check_theta(theta) -> np.ndarray:
    t = np.asarray(theta, dtype=np.float64)
    if np.any(~np.isfinite(t)) or np.any(t < 0) or np.any(t >= np.pi / 2):
        raise ValueError(f"theta: {theta!r} rad, allowed 0 <= theta < pi/2 (rings need "
                         "beta + theta < 90 degrees)")
    return t


def _bisect(fun, lo, hi, n=_BISECT):
    """Vectorised bisection for a root of fun on [lo, hi] where fun(lo) >= 0 > fun(hi)
    (elementwise; callers make sure of the bracket). Returns the midpoint of the last bracket."""
    lo = np.array(lo, dtype=np.float64, copy=True)
    hi = np.array(hi, dtype=np.float64, copy=True)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        pos = fun(mid) >= 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    return 0.5 * (lo + hi)


def _illinois(fun, a, b, n=100, tol=1e-14, ftol=1e-13):
    """Vectorised Illinois (modified regula falsi) root of fun on brackets [a, b] with
    fun(a) and fun(b) of opposite signs (elementwise; elements without a sign change are
    left at their bisection midpoint and must be masked by the caller). Superlinear; stops
    when every bracket is below tol (relative) or |fun| <= ftol, or after n steps."""
    a = np.array(a, dtype=np.float64, copy=True)
    b = np.array(b, dtype=np.float64, copy=True)
    fa, fb = fun(a), fun(b)
    side = np.zeros(a.shape, np.int8)
    hopeless = ~(np.sign(fa) * np.sign(fb) < 0)      # no sign change (or NaN): not iterated
    for _ in range(n):
        den = fb - fa
        with np.errstate(invalid="ignore", divide="ignore"):
            c = np.where(den != 0, b - fb * (b - a) / den, 0.5 * (a + b))
        lo_, hi_ = np.minimum(a, b), np.maximum(a, b)
        c = np.where(np.isfinite(c) & (c >= lo_) & (c <= hi_), c, 0.5 * (a + b))
        fc = fun(c)
        same_b = np.sign(fc) == np.sign(fb)
        # replace the end with the same sign; halve the stale end's value (Illinois)
        a_new = np.where(same_b, a, b)
        fa_new = np.where(same_b, np.where(side == 1, 0.5 * fa, fa), fb)
        side = np.where(same_b, 1, -1).astype(np.int8)
        a, fa = a_new, fa_new
        b, fb = c, fc
        done = (np.abs(b - a) <= tol * (1.0 + np.abs(b))) | (np.abs(fc) <= ftol) | hopeless
        if np.all(done):
            break
    return b


# ------------------------------------------------------------------------------ rings
@_quiet
def ring_state(R1, R2, d, r1, theta=0.0) -> dict[str, np.ndarray]:
    """The toroidal pendular ring of meridian radius r1 between two spheres.

    Parameters
    ----------
    R1, R2 : array_like [m]
        Sphere radii.
    d : array_like [m]
        Centre distance (overlapping, touching or gapped).
    r1 : array_like [m]
        Meridian radius of the ring (> 0).
    theta : float or array_like [rad]
        Contact angle through the water, 0 <= theta < pi/2.

    Returns
    -------
    dict of ndarray
        r1, r2 (neck radius [m]), kappa = 1/r1 - 1/r2 [1/m], beta1, beta2 (filling angles on
        each sphere [rad]), xc, q (meridian centre: axial position from sphere 1, distance
        from the axis [m]). NaN where no meridian circle exists (the two loci do not meet).

    Notes
    -----
    Construction and proof in the module docstring; Pc = gamma * kappa.
    """
    th = _check_theta(theta)
    R1, R2, d, r1, c = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                             for v in (R1, R2, d, r1, np.cos(th))))
    with np.errstate(invalid="ignore", divide="ignore"):
        diff = (R1 - R2) * (R1 + R2 + 2.0 * r1 * c)          # D1^2 - D2^2, exact
        xc = (d * d + diff) / (2.0 * d)
        # q^2 - r1^2 without cancellation at large r1
        qr = R1 * R1 + 2.0 * R1 * r1 * c - xc * xc
        qsq = r1 * r1 + qr
        q = np.sqrt(np.where(qsq >= 0, qsq, np.nan))
        r2 = qr / (q + r1)
        kappa = 1.0 / r1 - 1.0 / r2
        # omega_k = arccos((R_k + r1 c) / D_k), written without the cancellation near 0:
        # sin(omega_k) = r1 sin(theta) / D_k
        sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        om1 = np.arctan2(r1 * sn, R1 + r1 * c)
        om2 = np.arctan2(r1 * sn, R2 + r1 * c)
        beta1 = np.arctan2(q, xc) - om1
        beta2 = np.arctan2(q, d - xc) - om2
    return {"r1": r1, "r2": r2, "kappa": kappa, "beta1": beta1, "beta2": beta2,
            "xc": xc, "q": q}


_CONTACT_TOL = 1e-12   # |gap| below this fraction of R1 + R2 counts as touching


def _kappa_valid(st):
    """kappa where the neck exists (r2 > 0), -inf elsewhere (the family's r2 -> 0 end)."""
    with np.errstate(invalid="ignore"):
        return np.where(st["r2"] > 0, st["kappa"], -np.inf)


def _golden_max(fun, lo, hi, n=100):
    """Vectorised golden-section search for the maximum of a unimodal fun on [lo, hi]."""
    gr = (np.sqrt(5.0) - 1.0) / 2.0
    lo = np.array(lo, dtype=np.float64, copy=True)
    hi = np.array(hi, dtype=np.float64, copy=True)
    x1 = hi - gr * (hi - lo)
    x2 = lo + gr * (hi - lo)
    f1, f2 = fun(x1), fun(x2)
    for _ in range(n):
        left = f1 > f2                        # the maximum lies in [lo, x2]
        hi = np.where(left, x2, hi)
        lo = np.where(left, lo, x1)
        xn = np.where(left, hi - gr * (hi - lo), lo + gr * (hi - lo))
        fn = fun(xn)
        x2, f2, x1, f1 = (np.where(left, x1, xn), np.where(left, f1, fn),
                          np.where(left, xn, x2), np.where(left, fn, f2))
    return 0.5 * (lo + hi)


class _EdgeRings:
    """The stable ring family of many edges at one contact angle, computed once per edge:
    the branch's meridian-radius range [r1_start, r1_end] (r1_start: 0 on touching or
    overlapping edges, the r1 of the largest curvature on gapped ones; r1_end: where
    beta + theta reaches 90 degrees on either sphere or the neck closes), kappa_max (the gap
    limit, +inf on touching/overlapping edges, -inf where no ring exists) and kappa_inf (the
    curvature at r1_end). Found by a scan of a log grid of r1 (GRID points; compiled: from
    every STRIDE-th point first), then refined."""

    GRID = 384
    STRIDE = 8      # the compiled scan evaluates every STRIDE-th grid point first
    TABLE = 48

    def __init__(self, R1, R2, d, theta, reference=False):
        th = _check_theta(theta)
        scan = self._scan_reference if reference else self._scan
        self.R1, self.R2, self.d, self.theta = np.broadcast_arrays(
            *(np.asarray(v, dtype=np.float64) for v in (R1, R2, d, th)))
        shape = self.R1.shape
        fl = [v.ravel() for v in (self.R1, self.R2, self.d, self.theta)]
        n = fl[0].size
        lo_o, hi_o, km_o, ki_o = (np.empty(n) for _ in range(4))
        gapped_o = np.empty(n, bool)
        for c0 in range(0, n, 2048):
            sl = slice(c0, min(n, c0 + 2048))
            res = scan(*(v[sl] for v in fl))
            lo_o[sl], hi_o[sl], km_o[sl], ki_o[sl], gapped_o[sl] = res
        self.log_lo, self.log_hi = lo_o.reshape(shape), hi_o.reshape(shape)
        self.kappa_max, self.kappa_inf = km_o.reshape(shape), ki_o.reshape(shape)
        self.gapped = gapped_o.reshape(shape)
        self.r1_start = np.where(self.gapped, np.exp(self.log_lo), 0.0)
        # table of asinh(kappa (R1 + R2)) along the branch: brackets for the inverse
        t = np.linspace(0.0, 1.0, self.TABLE)
        self.u_table = self.log_lo[..., None] + (self.log_hi - self.log_lo)[..., None] * t
        if reference:
            with np.errstate(invalid="ignore"):
                k = _kappa_valid(ring_state(self.R1[..., None], self.R2[..., None],
                                            self.d[..., None], np.exp(self.u_table),
                                            self.theta[..., None]))
            self.a_table = np.arcsinh(k * (self.R1 + self.R2)[..., None])
        else:
            from ._ring_kernels import branch_table_kernel

            self.a_table = branch_table_kernel(
                *(np.ascontiguousarray(v, dtype=np.float64).ravel()
                  for v in (self.R1, self.R2, self.d, np.cos(self.theta))),
                np.ascontiguousarray(self.u_table.reshape(n, self.TABLE))).reshape(
                    shape + (self.TABLE,))

    @classmethod
    def gathered(cls, rep: _EdgeRings, idx, R1, R2, d, theta) -> _EdgeRings:
        """The families of edges (R1, R2, d) equal to those of `rep` at rows `idx`: the same
        sphere pairs (one ring each, whichever sphere is first: the family is symmetric),
        computed once. R1, R2, d are the edges' own."""
        out = object.__new__(cls)
        out.R1, out.R2, out.d, out.theta = np.broadcast_arrays(
            *(np.asarray(v, dtype=np.float64) for v in (R1, R2, d, _check_theta(theta))))
        for name in ("log_lo", "log_hi", "kappa_max", "kappa_inf", "gapped", "r1_start",
                     "u_table", "a_table"):
            setattr(out, name, getattr(rep, name)[idx])
        return out

    @classmethod
    def _scan(cls, R1, R2, d, th):
        """(log_lo, log_hi, kappa_max, kappa_inf, gapped) per edge: compiled
        (`_ring_kernels.edge_scan_kernel`); `_scan_reference` is the numpy original."""
        from ._ring_kernels import edge_scan_kernel

        c = np.cos(th)
        sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
        g = np.linspace(np.log(1e-13), np.log(_R1_SPAN), cls.GRID)       # log(r1 / s)
        return edge_scan_kernel(*(np.ascontiguousarray(v, dtype=np.float64)
                                  for v in (R1, R2, d, th, c, sn)), g, _CONTACT_TOL,
                                cls.STRIDE)

    @classmethod
    def _scan_reference(cls, R1, R2, d, th):
        """`_scan` in vectorised numpy (the test oracle)."""
        s = R1 + R2
        gapped = d - s > _CONTACT_TOL * s
        g = np.linspace(np.log(1e-13), np.log(_R1_SPAN), cls.GRID)       # log(r1 / s)
        U = np.log(s)[:, None] + g[None, :]
        args = (R1[:, None], R2[:, None], d[:, None], np.exp(U), th[:, None])

        def valid_of(st, t):
            with np.errstate(invalid="ignore"):
                return ((st["r2"] > 0) & (st["beta1"] + t < np.pi / 2)
                        & (st["beta2"] + t < np.pi / 2) & np.isfinite(st["kappa"]))

        st = ring_state(*args)
        ok = valid_of(st, th[:, None])
        kap = np.where(ok, st["kappa"], -np.inf)
        anyok = ok.any(1)
        i0 = np.argmax(ok, 1)                                   # first valid grid point
        after = np.cumsum(~ok & (np.arange(cls.GRID)[None, :] > i0[:, None]), 1) > 0
        run = ok & ~after                                       # the first valid run
        i1 = cls.GRID - 1 - np.argmax(run[:, ::-1], 1)          # its last point
        rows = np.arange(len(s))

        def ind(a, b, c, t):
            def f(u):
                return np.where(valid_of(ring_state(a, b, c, np.exp(u), t), t), 1.0, -1.0)
            return f

        # start of the run (gapped edges: where the neck opens) and its end
        f_ok = ind(R1, R2, d, th)
        u_first = U[rows, i0]
        u_prev = U[rows, np.maximum(i0 - 1, 0)]
        u_start = np.where(i0 > 0, _bisect(lambda u: -f_ok(u), u_prev, u_first, 70), u_first)
        u_last = U[rows, i1]
        u_next = U[rows, np.minimum(i1 + 1, cls.GRID - 1)]
        u_end = np.where(i1 < cls.GRID - 1, _bisect(f_ok, u_last, u_next, 70), u_last)
        # gapped: the largest curvature of the run, refined by golden section
        j = np.argmax(np.where(run, kap, -np.inf), 1)
        ua = np.maximum(U[rows, np.maximum(j - 1, 0)], u_start)
        ub = np.minimum(U[rows, np.minimum(j + 1, cls.GRID - 1)], u_end)
        um = _golden_max(lambda u: _kappa_valid(ring_state(R1, R2, d, np.exp(u), th)),
                         ua, ub, 90)
        log_lo = np.where(gapped, um, np.where(i0 > 0, u_start, np.log(1e-13 * s)))
        with np.errstate(invalid="ignore"):
            kmax = np.where(gapped, _kappa_valid(ring_state(R1, R2, d, np.exp(um), th)),
                            np.inf)
            kinf = ring_state(R1, R2, d, np.exp(u_end), th)["kappa"]
        kmax = np.where(anyok, kmax, -np.inf)
        kinf = np.where(anyok, kinf, np.inf)
        return log_lo, u_end, kmax, kinf, gapped

    def at(self, kappa, strict=True):
        """ring_state at curvature kappa (NaN where kappa > kappa_max; strict: ValueError
        where kappa <= kappa_inf, else NaN there too)."""
        (kappa, R1, R2, d, th, kmax, kinf, lo, hi) = np.broadcast_arrays(
            np.asarray(kappa, dtype=np.float64), self.R1, self.R2, self.d, self.theta,
            self.kappa_max, self.kappa_inf, self.log_lo, self.log_hi)
        below = ~(kappa > kinf)
        if strict and np.any(below & ~np.isnan(kappa)):
            i = np.flatnonzero((below & ~np.isnan(kappa)).ravel())[0]
            raise ValueError(f"kappa: {kappa.ravel()[i]!r} 1/m, allowed > "
                             f"{kinf.ravel()[i]!r} (the ring limit beta + theta "
                             "= 90 degrees)")

        sc = R1 + R2
        ks = np.arcsinh(kappa * sc)
        # bracket from the table (asinh(kappa s) decreases along it), then Illinois
        G = self.TABLE
        A = np.broadcast_to(self.a_table, kappa.shape + (G,))
        Ut = np.broadcast_to(self.u_table, kappa.shape + (G,))
        j = np.clip(np.sum(A >= ks[..., None], axis=-1) - 1, 0, G - 2)
        lo = np.take_along_axis(Ut, j[..., None], -1)[..., 0]
        hi = np.take_along_axis(Ut, j[..., None] + 1, -1)[..., 0]

        def f(u):
            k = _kappa_valid(ring_state(R1, R2, d, np.exp(u), th))
            return np.arcsinh(k * sc) - ks
        u = _illinois(f, lo, hi)
        st = ring_state(R1, R2, d, np.exp(u), th)
        none = (kappa > kmax) | below | np.isnan(kappa)
        if np.any(none):
            st = {k: np.where(none, np.nan, v) for k, v in st.items()}
        return st


@_quiet
def ring_curvature_limits(R1, R2, d, theta=0.0) -> tuple[np.ndarray, np.ndarray]:
    """(kappa_max, kappa_inf) [1/m] of the stable ring family on each edge.

    kappa_max: the largest curvature at which a ring exists (+inf on touching or overlapping
    spheres; finite on a gapped edge: the curvature-dependent gap limit). kappa_inf: the
    limit beta + theta -> 90 degrees (r1 -> inf); a ring needs kappa > kappa_inf.
    """
    e = _EdgeRings(R1, R2, d, theta)
    return e.kappa_max, e.kappa_inf


@_quiet
def ring_from_curvature(R1, R2, d, kappa, theta=0.0) -> dict[str, np.ndarray]:
    """The ring at curvature kappa = Pc / gamma [1/m] (inverse of `ring_state`).

    A 1-D root in the meridian radius r1 on the stable branch, where kappa decreases
    monotonically with r1. Returns `ring_state`'s dict; NaN where kappa > kappa_max (a gapped
    edge holds no ring at that curvature).

    Raises
    ------
    ValueError
        theta outside [0, pi/2), or any kappa <= kappa_inf (beta + theta >= 90 degrees).
    """
    return _EdgeRings(R1, R2, d, theta).at(kappa, strict=True)


@_quiet
def ring_from_filling_angle(R1, R2, d, beta1, theta=0.0) -> dict[str, np.ndarray]:
    """The ring whose filling angle on sphere 1 is beta1 [rad] (a 1-D root in r1; beta1 grows
    with r1 on the stable branch). Returns `ring_state`'s dict.

    Raises
    ------
    ValueError
        beta1 + theta >= pi/2, or beta1 below the smallest filling angle of the stable branch
        (the overlap circle, or the gap limit on a gapped edge).
    """
    e = _EdgeRings(R1, R2, d, theta)
    beta1 = np.broadcast_to(np.asarray(beta1, dtype=np.float64), e.R1.shape)
    if np.any(~(beta1 + e.theta < np.pi / 2)):
        raise ValueError(f"beta1: {beta1!r} rad with theta {theta!r}: allowed "
                         "beta1 + theta < pi/2")
    bmin = ring_state(e.R1, e.R2, e.d, np.exp(e.log_lo), e.theta)["beta1"]
    if np.any(~(beta1 > bmin)):
        i = np.flatnonzero(~(beta1 > bmin).ravel())[0]
        raise ValueError(f"beta1: {beta1.ravel()[i]!r} rad, allowed > {bmin.ravel()[i]!r} "
                         "(the smallest ring of this edge)")
    u = _bisect(lambda v: beta1 - ring_state(e.R1, e.R2, e.d, np.exp(v), e.theta)["beta1"],
                e.log_lo, e.log_hi)
    return ring_state(e.R1, e.R2, e.d, np.exp(u), e.theta)


@_quiet
def ring_volume(R1, R2, d, r1, theta=0.0) -> np.ndarray:
    """Water volume [m^3] of the toroidal ring of meridian radius r1 (closed form).

    V = pi [int y^2 dx - int s1^2 dx - int s2^2 dx] between the two contact planes, y the
    meniscus, s_k the section radii of the spheres (each taken where it is the larger one).
    """
    st = ring_state(R1, R2, d, r1, theta)
    R1, R2, d, r1 = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64)
                                          for v in (R1, R2, d, r1)))
    xc, q, b1, b2 = st["xc"], st["q"], st["beta1"], st["beta2"]
    x1 = R1 * np.cos(b1)
    x2 = d - R2 * np.cos(b2)

    def prim_y2(x):     # antiderivative of (q - sqrt(r1^2 - u^2))^2, u = x - xc
        u = x - xc
        w = np.sqrt(np.maximum(r1 * r1 - u * u, 0.0))
        return ((q * q + r1 * r1) * u - u ** 3 / 3.0
                - q * (u * w + r1 * r1 * np.arcsin(np.clip(u / r1, -1.0, 1.0))))

    def cap(R, a, b):   # int_a^b (R^2 - t^2) dt over a <= t <= b clipped to |t| <= R
        a = np.clip(a, -R, R)
        b = np.clip(b, -R, R)
        b = np.maximum(a, b)
        return R * R * (b - a) - (b ** 3 - a ** 3) / 3.0

    xm = np.clip((d * d + R1 * R1 - R2 * R2) / (2.0 * d), x1, x2)   # equal-section plane
    v = prim_y2(x2) - prim_y2(x1) - cap(R1, x1, xm) - cap(R2, xm - d, x2 - d)
    return np.pi * v


# ---------------------------------------------------------------------- menisci / balls
def _frame(S):
    """Orthonormal frame of triangles S (..., 3, 3): origin S0, e1 along S1 - S0, e2 in plane,
    n normal; returns e1, e2, n and the in-plane coordinates x1, x2, y2."""
    a = S[..., 1, :] - S[..., 0, :]
    b = S[..., 2, :] - S[..., 0, :]
    x1 = _norm(a)
    e1 = a / x1[..., None]
    x2 = _dot(b, e1)
    p = b - x2[..., None] * e1
    y2 = _norm(p)
    e2 = p / y2[..., None]
    n = np.cross(e1, e2)
    return e1, e2, n, x1, x2, y2


def _face_linear(S, R, c):
    """X(rho) = X0 + rho X1, Y likewise, Z^2(rho) = z0 + z1 rho + z2 rho^2 of the meniscus
    sphere of radius rho meeting spheres S (..., 3, 3), R (..., 3) at cos(theta) = c."""
    e1, e2, n, x1, x2, y2 = _frame(S)
    R0, R1, R2 = R[..., 0], R[..., 1], R[..., 2]
    # D0^2 - Dk^2 = (R0^2 - Rk^2) + 2 rho c (R0 - Rk)
    X0 = (R0 * R0 - R1 * R1 + x1 * x1) / (2.0 * x1)
    X1 = c * (R0 - R1) / x1
    Y0 = (R0 * R0 - R2 * R2 + x2 * x2 + y2 * y2 - 2.0 * X0 * x2) / (2.0 * y2)
    Y1 = (2.0 * c * (R0 - R2) - 2.0 * X1 * x2) / (2.0 * y2)
    # Z^2 = D0^2 - X^2 - Y^2, D0^2 = R0^2 + rho^2 + 2 R0 rho c
    z0 = R0 * R0 - X0 * X0 - Y0 * Y0
    z1 = 2.0 * R0 * c - 2.0 * X0 * X1 - 2.0 * Y0 * Y1
    z2 = 1.0 - X1 * X1 - Y1 * Y1
    return e1, e2, n, X0, X1, Y0, Y1, z0, z1, z2


@_quiet
def face_meniscus_min_radius(S, R, theta=0.0) -> np.ndarray:
    """Smallest meniscus radius [m] that spans face S (..., 3, 3) of spheres R (..., 3) at
    contact angle theta (Z = 0 of the construction; theta = 0: the inscribed circle r_ij of
    the throat). NaN where the construction has no positive root."""
    c = np.cos(_check_theta(theta))
    *_, z0, z1, z2 = _face_linear(np.asarray(S, float), np.asarray(R, float), c)
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = z1 * z1 - 4.0 * z2 * z0
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        # z0 < 0 (the face's discs leave a window); Z^2 rises through 0 at the root
        ra = (-z1 + sq) / (2.0 * z2)
        rb = (-z1 - sq) / (2.0 * z2)
        roots = np.stack([ra, rb], -1)
        roots = np.where(roots > 0, roots, np.inf)
        r = roots.min(-1)
    return np.where(np.isfinite(r), r, np.nan)


@_quiet
def face_meniscus_centre(S, R, rho, side, theta=0.0) -> np.ndarray:
    """Centre (..., 3) [m] of the meniscus sphere of radius rho meeting the three face
    spheres at theta, on the side of the point `side` (..., 3) (the air unit's fourth
    vertex). NaN where rho is below the face's smallest meniscus."""
    c = np.cos(_check_theta(theta))
    S = np.asarray(S, float)
    e1, e2, n, X0, X1, Y0, Y1, z0, z1, z2 = _face_linear(S, np.asarray(R, float), c)
    rho = np.asarray(rho, float)
    X = X0 + rho * X1
    Y = Y0 + rho * Y1
    Z2 = z0 + z1 * rho + z2 * rho * rho
    with np.errstate(invalid="ignore"):
        Z = np.sqrt(np.where(Z2 >= 0, Z2, np.nan))
    sgn = np.where(_dot(np.asarray(side, float) - S[..., 0, :], n) >= 0, 1.0, -1.0)
    return (S[..., 0, :] + X[..., None] * e1 + Y[..., None] * e2
            + (sgn * Z)[..., None] * n)


@_quiet
def unit_ball_radius(X, R, theta=0.0) -> np.ndarray:
    """Radius rho_4 [m] of the ball meeting the four spheres of each unit X (M, 4, 3),
    R (M, 4) at contact angle theta (theta = 0: the inscribed sphere). Linear in (C, rho)
    after subtracting the first equation, then one quadratic; the smallest positive root.
    NaN for a flat unit or where no root exists."""
    c = np.cos(_check_theta(theta))
    X = np.asarray(X, float)
    R = np.asarray(R, float)
    S0 = X[:, 0, :]
    A = 2.0 * (X[:, 1:, :] - S0[:, None, :])                      # (M,3,3)
    b = (_dot(X[:, 1:, :], X[:, 1:, :]) - _dot(S0, S0)[:, None]
         - (R[:, 1:] ** 2 - R[:, :1] ** 2))                        # (M,3)
    e = -2.0 * c * (R[:, 1:] - R[:, :1])
    det = np.linalg.det(A)
    scale = np.max(np.abs(A), axis=(1, 2)) ** 3
    ok = np.abs(det) > 1e-12 * np.maximum(scale, 1e-300)
    out = np.full(len(X), np.nan)
    if not np.any(ok):
        return out
    Ai = np.linalg.inv(A[ok])
    p = np.einsum("mij,mj->mi", Ai, b[ok])
    w = np.einsum("mij,mj->mi", Ai, e[ok])
    u = p - S0[ok]
    R0 = R[ok, 0]
    qa = _dot(w, w) - 1.0
    qb = 2.0 * (_dot(w, u) - R0 * c)
    qc = _dot(u, u) - R0 * R0
    with np.errstate(invalid="ignore", divide="ignore"):
        disc = qb * qb - 4.0 * qa * qc
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        lin = np.abs(qa) < 1e-14
        r_lin = -qc / qb
        ra = (-qb + sq) / (2.0 * qa)
        rb = (-qb - sq) / (2.0 * qa)
        roots = np.where(lin[:, None], np.stack([r_lin, r_lin], -1), np.stack([ra, rb], -1))
        roots = np.where(roots > 0, roots, np.inf)
        r = roots.min(-1)
    out[ok] = np.where(np.isfinite(r), r, np.nan)
    return out


# ----------------------------------------------------------------------------- criteria
@_quiet
def haines_curvature(X, R, theta=0.0) -> np.ndarray:
    """(a) Haines imbibition of each unit: kappa_a = 2 / rho_4 [1/m], (M,).

    The face meniscus's ball meets the fourth sphere: the ball meeting all four spheres at
    theta (theta = 0: the inscribed sphere, kappa = 2 / r_i)."""
    return 2.0 / unit_ball_radius(X, R, theta)


def _omega(Rk, rho, th):
    """Angular radius [rad] of a meniscus sphere's contact circle on sphere k:
    arccos((R_k + rho cos theta) / D_k) = atan2(rho sin theta, R_k + rho cos theta)."""
    return np.arctan2(rho * np.sin(th), Rk + rho * np.cos(th))


def _face_exists_kappa(X, R, theta):
    """(M, 4): largest kappa at which each face's meniscus exists (2 / smallest radius)."""
    out = np.empty(X.shape[:1] + (4,))
    for f, face in enumerate(FACES):
        out[:, f] = 2.0 / face_meniscus_min_radius(X[:, list(face)], R[:, list(face)], theta)
    return out


class UnitRings:
    """The ring family on each of the 6 edges of M units (EDGES order) at contact angle
    theta [rad]: kappa_max (M, 6) (gap limit; +inf on touching/overlapping edges),
    kappa_inf (M, 6) (beta + theta -> 90 degrees), and `beta(e, vertex, kappa)`."""

    @_quiet
    def __init__(self, X, R, theta=0.0, reference=False, edge_id=None):
        X = np.asarray(X, float)
        R = np.asarray(R, float)
        self.edges = []
        if edge_id is not None:     # (M, 6) global edge ids: one family per sphere pair
            self._shared(X, R, theta, np.asarray(edge_id, np.int64))
        else:
            for a, b in EDGES:
                d = _norm(X[:, b] - X[:, a])
                self.edges.append(_EdgeRings(R[:, a], R[:, b], d, theta,
                                             reference=reference))
        self.kappa_max = np.stack([e.kappa_max for e in self.edges], 1)
        self.kappa_inf = np.stack([e.kappa_inf for e in self.edges], 1)
        self._packed = None

    def _shared(self, X, R, theta, edge_id):
        """The edges' families computed once per global edge id (at its first unit edge) and
        gathered to every unit edge; rows with a NaN sphere get their own (NaN) family."""
        cols = [(R[:, a], R[:, b], _norm(X[:, b] - X[:, a])) for a, b in EDGES]
        R1, R2, d = (np.stack([c[i] for c in cols], 1) for i in range(3))
        key = np.where(np.isfinite(d), edge_id, -1)     # NaN rows share one NaN family
        _, first, inv = np.unique(key.ravel(), return_index=True, return_inverse=True)
        rep = _EdgeRings(R1.ravel()[first], R2.ravel()[first], d.ravel()[first], theta)
        inv = inv.reshape(key.shape)
        for e in range(len(EDGES)):
            self.edges.append(_EdgeRings.gathered(rep, inv[:, e], R1[:, e], R2[:, e], d[:, e],
                                                  theta))

    def packed(self):
        """The edge data for the compiled kernels (`granpore.invasion._ring_kernels`):
        E (M, 6, 7) = (R1, R2, d, cos theta, sin theta, kappa_max, kappa_inf), the tables
        UT, AT (M, 6, G) (log r1, asinh(kappa (R1 + R2)))."""
        if self._packed is None:
            cols = []
            for e in self.edges:
                c = np.cos(e.theta)
                sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
                cols.append(np.stack([e.R1, e.R2, e.d, c, sn, e.kappa_max, e.kappa_inf], -1))
            self._packed = (np.ascontiguousarray(np.stack(cols, 1)),
                            np.ascontiguousarray(np.stack([e.u_table for e in self.edges], 1)),
                            np.ascontiguousarray(np.stack([e.a_table for e in self.edges], 1)))
        return self._packed

    def beta(self, a: int, b: int, kappa) -> np.ndarray:
        """Filling angle [rad] on sphere a of the ring on edge (a, b) at kappa (NaN where
        the edge holds no ring at kappa)."""
        e = EDGE_INDEX[frozenset((a, b))]
        st = self.edges[e].at(kappa, strict=False)
        return st["beta1"] if EDGES[e][0] == a else st["beta2"]

    def volume(self, kappa) -> np.ndarray:
        """(M, 6) toroidal water volume [m^3] of each edge's ring at kappa (NaN: no ring)."""
        out = []
        for e in self.edges:
            st = e.at(kappa, strict=False)
            out.append(ring_volume(e.R1, e.R2, e.d, st["r1"], e.theta))
        return np.stack(out, 1)


@_quiet
def edge_ring_limits(X, R, theta=0.0) -> np.ndarray:
    """(M, 6) kappa_max [1/m] of the ring on each unit edge (EDGES order): +inf on touching
    or overlapping spheres, the gap limit on gapped ones."""
    return UnitRings(X, R, theta).kappa_max


def _just_below(k):
    """A curvature a relative 1e-12 below k [1/m] (towards -inf, whatever the sign of k): the
    top of a root bracket, kept inside the range where both interfaces exist (k is where
    one of them ceases to)."""
    k = np.asarray(k, float)
    return np.where(k >= 0, k * (1.0 - 1e-12), k * (1.0 + 1e-12))


def _root_in_kappa(g, k_lo, k_hi, scale, n_scan=16):
    """The first curvature below k_hi (the largest kappa in [k_lo, k_hi]) where g, positive
    while the interfaces are apart, reaches 0: a scan of n_scan points in asinh(kappa/scale)
    from the top finds the first cell with a sign change, Illinois refines it. k_hi itself
    where g(k_hi) <= 0 (the interfaces touch as soon as both exist), NaN where g stays
    positive down to k_lo."""
    def gg(k):
        return np.nan_to_num(g(k), nan=1.0, posinf=1.0, neginf=-1.0)

    s_hi = np.arcsinh(k_hi / scale)
    s_lo = np.arcsinh(k_lo / scale)
    t = np.linspace(0.0, 1.0, n_scan)
    grid = s_hi[..., None] + (s_lo - s_hi)[..., None] * t           # top -> bottom
    vals = np.stack([gg(scale * np.sinh(grid[..., i])) for i in range(n_scan)], -1)
    neg = vals <= 0
    first = np.argmax(neg, -1)
    found = neg.any(-1)
    i1 = np.maximum(first, 1)
    a = np.take_along_axis(grid, (i1 - 1)[..., None], -1)[..., 0]
    b = np.take_along_axis(grid, i1[..., None], -1)[..., 0]
    root = scale * np.sinh(_illinois(lambda x: gg(scale * np.sinh(x)), a, b, n=60, tol=1e-12))
    out = np.where(found, root, np.nan)
    return np.where(found & (first == 0), k_hi, out)


def _merger_corners(X, R, rings):
    """Each face corner of every unit with its two edge rings: (face f, corner m, the corner
    sphere a and the other two b, cc, the apex angle alpha at a [rad], edge indices eb, ec,
    the curvature scale 1/R_a [1/m] and the bracket (k_lo, k_hi) [1/m] in which both rings
    exist): the common set-up of ring merger (d) and its numpy reference."""
    for f, face in enumerate(FACES):
        for m, a in enumerate(face):
            b, cc = [v for v in face if v != a]
            alpha = _angle(X[:, b] - X[:, a], X[:, cc] - X[:, a])
            eb, ec = EDGE_INDEX[frozenset((a, b))], EDGE_INDEX[frozenset((a, cc))]
            scale = 1.0 / R[:, a]
            k_hi = np.minimum(rings.kappa_max[:, eb], rings.kappa_max[:, ec])
            k_hi = np.where(np.isfinite(k_hi), _just_below(k_hi), 1e9 * scale)
            k_lo = np.maximum(rings.kappa_inf[:, eb], rings.kappa_inf[:, ec])
            k_lo = k_lo + 1e-9 * scale
            yield f, m, a, b, cc, alpha, eb, ec, scale, k_lo, k_hi


def _unit_input(X, R, theta, rings):
    """(theta checked, X, R as float arrays, the units' ring families: `rings`, or computed
    from X, R at theta): the common start of the ring criteria."""
    th = _check_theta(theta)
    X = np.asarray(X, float)
    R = np.asarray(R, float)
    return th, X, R, (UnitRings(X, R, th) if rings is None else rings)


@_quiet
def ring_merger_curvature(X, R, theta=0.0, rings: UnitRings | None = None,
                          faces=None) -> np.ndarray:
    """(d) Ring merger: (M, 4, 3) kappa [1/m] at which the rings on the two edges of face f
    (FACES[f]) at its corner a = FACES[f][m] touch on sphere a:
    beta_a^(ab)(kappa) + beta_a^(ac)(kappa) = angle(b, a, c). `faces` (M, 4) bool, optional:
    compute only those faces (NaN elsewhere; a face shared by two units needs one of them).

    A 1-D root in kappa (the filling angles grow as kappa falls), searched between the
    rings' existence (the gap limit of either edge) and the ring limit beta + theta = 90
    degrees (NaN if they do not meet before it). In a face between two air units the merged
    rings close the throat (snap-off; see `granpore.invasion.cooperative`).

    Compiled: per element the root of `_root_in_kappa` in scalar code, each evaluation
    inverting both rings; the cell with the sign change found by bisection over the scan
    points (the gap falls monotonically as kappa falls), then Newton steps with the
    analytic slope of the filling angles (`granpore.invasion._ring_kernels.root_kernel`);
    `ring_merger_curvature_reference` is the numpy original (the test oracle)."""
    from ._ring_kernels import MERGER, root_kernel

    th, X, R, rings = _unit_input(X, R, theta, rings)
    E, UT, AT = rings.packed()
    t = np.linspace(0.0, 1.0, 16)
    out = np.full((len(X), 4, 3), np.nan)
    use = np.ones((len(X), 4), bool) if faces is None else np.asarray(faces, bool)
    for f, m, a, _b, _cc, alpha, eb, ec, scale, k_lo, k_hi in _merger_corners(X, R, rings):
        out[:, f, m] = root_kernel(
            MERGER, np.ascontiguousarray(alpha[:, None]), E, UT, AT, eb, ec,
            EDGES[eb][0] == a, EDGES[ec][0] == a, np.ascontiguousarray(scale),
            np.ascontiguousarray(k_lo), np.ascontiguousarray(k_hi), t,
            np.ascontiguousarray(use[:, f]), True)
    return out


@_quiet
def ring_merger_curvature_reference(X, R, theta=0.0,
                                    rings: UnitRings | None = None) -> np.ndarray:
    """(d) Ring merger, `ring_merger_curvature` in vectorised numpy: the original
    implementation (fixed-length array passes of bisection and Illinois steps, the rings
    inverted for the whole batch at every step; slow), kept as the oracle the compiled
    version is tested against. Same arguments and result."""
    th, X, R, rings = _unit_input(X, R, theta, rings)
    out = np.full((len(X), 4, 3), np.nan)
    for f, m, a, b, cc, alpha, _eb, _ec, scale, k_lo, k_hi in _merger_corners(X, R, rings):

        def g(k, a=a, b=b, cc=cc, alpha=alpha):
            return alpha - rings.beta(a, b, k) - rings.beta(a, cc, k)   # > 0 apart

        out[:, f, m] = _root_in_kappa(g, k_lo, k_hi, scale)
    return out


@_quiet
def meniscus_ring_curvature(X, R, theta=0.0, rings: UnitRings | None = None) -> np.ndarray:
    """(c) Meniscus touches a ring: (M, 4, 3) kappa [1/m] at which the meniscus of face f
    (water beyond face f, air in the unit) touches, on sphere k = FACES[f][m], the ring on
    edge (k, f): angle(C_f - S_k, S_f - S_k) = omega_k + beta_k^(kf).

    Searched from the meniscus's (and the ring's) existence down to the unit's Haines
    curvature (a); NaN where it does not happen before (a).

    Compiled like `ring_merger_curvature` (the meniscus centre from the face's linear
    construction, computed once per face), but with the scan from the top of
    `_root_in_kappa` (this gap need not be monotone), which inverts the ring only where the
    meniscus part alone does not decide the sign; `meniscus_ring_curvature_reference` is the
    numpy original (the test oracle)."""
    from ._ring_kernels import MENISCUS_RING, root_kernel

    th, X, R, rings = _unit_input(X, R, theta, rings)
    E, UT, AT = rings.packed()
    t = np.linspace(0.0, 1.0, 16)
    c, sn = np.cos(th), np.sin(th)
    out = np.full((len(X), 4, 3), np.nan)
    ka = haines_curvature(X, R, th)
    kf = _face_exists_kappa(X, R, th)
    for f, face in enumerate(FACES):
        S, Rf = X[:, list(face)], R[:, list(face)]
        e1, e2, n, X0, X1, Y0, Y1, z0, z1, z2 = _face_linear(S, Rf, c)
        sgn = np.where(_dot(X[:, f] - S[:, 0, :], n) >= 0, 1.0, -1.0)
        lin = np.stack([X0, X1, Y0, Y1, z0, z1, z2, sgn], -1)
        for m, k in enumerate(face):
            e = EDGE_INDEX[frozenset((k, f))]
            k_hi = np.minimum(kf[:, f], rings.kappa_max[:, e])
            k_hi = _just_below(k_hi)
            ok = np.isfinite(k_hi) & np.isfinite(ka) & (k_hi > ka)
            if not np.any(ok):
                continue
            P = np.concatenate([S[:, 0, :], e1, e2, n, lin, X[:, k], X[:, f],
                                R[:, k, None], np.full((len(X), 2), (c, sn))], 1)
            out[:, f, m] = root_kernel(
                MENISCUS_RING, np.ascontiguousarray(P), E, UT, AT, e, e,
                EDGES[e][0] == k, EDGES[e][0] == k, np.ascontiguousarray(1.0 / R[:, k]),
                np.ascontiguousarray(np.where(ok, ka, 1.0)),
                np.ascontiguousarray(np.where(ok, k_hi, 2.0)), t, ok, False)
    return out


@_quiet
def meniscus_ring_curvature_reference(X, R, theta=0.0,
                                      rings: UnitRings | None = None) -> np.ndarray:
    """(c) Meniscus touches a ring, `meniscus_ring_curvature` in vectorised numpy: the
    original implementation (slow), kept as the oracle the compiled version is tested
    against. Same arguments and result."""
    th, X, R, rings = _unit_input(X, R, theta, rings)
    out = np.full((len(X), 4, 3), np.nan)
    ka = haines_curvature(X, R, th)
    kf = _face_exists_kappa(X, R, th)
    for f, face in enumerate(FACES):
        S, Rf = X[:, list(face)], R[:, list(face)]
        for m, k in enumerate(face):
            k_hi = np.minimum(kf[:, f], rings.kappa_max[:, EDGE_INDEX[frozenset((k, f))]])
            k_hi = _just_below(k_hi)
            ok = np.isfinite(k_hi) & np.isfinite(ka) & (k_hi > ka)
            if not np.any(ok):
                continue

            def g(kap, S=S, Rf=Rf, f=f, k=k):
                rho = 2.0 / kap
                C = face_meniscus_centre(S, Rf, rho, X[:, f], th)
                v = C - X[:, k]
                ang = _angle(v, X[:, f] - X[:, k])
                return ang - _omega(R[:, k], rho, th) - rings.beta(k, f, kap)

            res = _root_in_kappa(g, np.where(ok, ka, 1.0), np.where(ok, k_hi, 2.0),
                                 1.0 / R[:, k])
            out[:, f, m] = np.where(ok, res, np.nan)
    return out


@_quiet
def meniscus_meniscus_curvature(X, R, theta=0.0) -> np.ndarray:
    """(b) Two face menisci touch: (M, 6) kappa [1/m] for the two faces sharing each edge
    (i, j) = EDGES[e] (the faces opposite the other two vertices), water beyond both: their
    contact circles meet on sphere i or j, angle(C_f - S_i, C_g - S_i) = omega_f + omega_g.

    Searched from the menisci's existence down to the Haines curvature (a); NaN where it
    does not happen at least 1e-6 (relative) before (a) -- always at theta = 0, where (b)
    coincides with (a).

    Compiled: the scan from the top and the Illinois steps of `_root_in_kappa` in scalar
    code (both meniscus centres from the faces' linear constructions, computed once per
    face); `meniscus_meniscus_curvature_reference` is the numpy original (the test
    oracle)."""
    from ._ring_kernels import MENISCUS_MENISCUS, root_kernel

    th = _check_theta(theta)
    X = np.asarray(X, float)
    R = np.asarray(R, float)
    M = len(X)
    out = np.full((M, 6), np.nan)
    if th == 0.0:
        # at theta = 0 a face meniscus is a sphere of radius 2/kappa tangent to the face's
        # spheres (omega = 0); two of them touching on sphere i share its tangent point and
        # their radius, so they are one sphere tangent to all four: the unit's inscribed
        # sphere, which is (a). Nothing to search (the numpy reference still searches).
        return out
    ka = haines_curvature(X, R, th)
    kf = _face_exists_kappa(X, R, th)
    c, sn = np.cos(th), np.sin(th)
    lin = []
    for f, face in enumerate(FACES):
        S = X[:, list(face)]
        e1, e2, n, X0, X1, Y0, Y1, z0, z1, z2 = _face_linear(S, R[:, list(face)], c)
        sgn = np.where(_dot(X[:, f] - S[:, 0, :], n) >= 0, 1.0, -1.0)
        lin.append(np.concatenate([S[:, 0, :], e1, e2, n, np.stack(
            [X0, X1, Y0, Y1, z0, z1, z2, sgn], -1)], 1))
    t = np.linspace(0.0, 1.0, 16)
    E0, T0 = np.zeros((M, 1, 7)), np.zeros((M, 1, 2))      # no rings
    for e, (i, j) in enumerate(EDGES):
        f, h = [v for v in range(4) if v not in (i, j)]     # the faces opposite f and h
        k_hi = _just_below(np.minimum(kf[:, f], kf[:, h]))
        k_lo = ka * (1.0 + _AFTER_HAINES)
        ok = np.isfinite(k_hi) & np.isfinite(ka) & (k_hi > k_lo)
        if not np.any(ok):
            continue
        P = np.concatenate([lin[f], lin[h], X[:, i], X[:, j], R[:, i, None], R[:, j, None],
                            np.full((M, 2), (c, sn))], 1)
        out[:, e] = root_kernel(
            MENISCUS_MENISCUS, np.ascontiguousarray(P), E0, T0, T0, 0, 0, True, True,
            np.ascontiguousarray(1.0 / R[:, i]), np.ascontiguousarray(np.where(ok, k_lo, 1.0)),
            np.ascontiguousarray(np.where(ok, k_hi, 2.0)), t, ok, False)
    return out


@_quiet
def meniscus_meniscus_curvature_reference(X, R, theta=0.0) -> np.ndarray:
    """(b) Two face menisci touch, `meniscus_meniscus_curvature` in vectorised numpy: the
    original implementation, kept as the oracle the compiled version is tested against.
    Same arguments and result."""
    th = _check_theta(theta)
    X = np.asarray(X, float)
    R = np.asarray(R, float)
    out = np.full((len(X), 6), np.nan)
    ka = haines_curvature(X, R, th)
    kf = _face_exists_kappa(X, R, th)
    for e, (i, j) in enumerate(EDGES):
        f, h = [v for v in range(4) if v not in (i, j)]     # the faces opposite f and h
        Sf, Rf = X[:, list(FACES[f])], R[:, list(FACES[f])]
        Sh, Rh = X[:, list(FACES[h])], R[:, list(FACES[h])]
        k_hi = _just_below(np.minimum(kf[:, f], kf[:, h]))
        k_lo = ka * (1.0 + _AFTER_HAINES)
        ok = np.isfinite(k_hi) & np.isfinite(ka) & (k_hi > k_lo)
        if not np.any(ok):
            continue

        def gap(kap, Sf=Sf, Rf=Rf, Sh=Sh, Rh=Rh, f=f, h=h, i=i, j=j):
            rho = 2.0 / kap
            Cf = face_meniscus_centre(Sf, Rf, rho, X[:, f], th)
            Ch = face_meniscus_centre(Sh, Rh, rho, X[:, h], th)
            res = []
            for s in (i, j):
                vf, vh = Cf - X[:, s], Ch - X[:, s]
                om = 2.0 * _omega(R[:, s], rho, th)
                res.append(_angle(vf, vh) - om)
            return np.minimum(res[0], res[1])

        res = _root_in_kappa(gap, np.where(ok, k_lo, 1.0), np.where(ok, k_hi, 2.0),
                             1.0 / R[:, i])
        out[:, e] = np.where(ok, res, np.nan)
    return out


@_quiet
def ring_water_in_units(X, R, kappa, edge_wet, theta=0.0,
                        rings: UnitRings | None = None) -> np.ndarray:
    """(M,) ring water [m^3] inside each unit at curvature kappa [1/m]: the sum over its
    edges with a ring (edge_wet (M, 6) bool, EDGES order) of the toroidal ring volume times
    the unit's dihedral angle at that edge over 2 pi. Edges whose ring cannot exist at kappa
    (gap limit) contribute 0. Capping at the unit's void is left to the caller."""
    rings = UnitRings(X, R, theta) if rings is None else rings
    v = np.nan_to_num(rings.volume(kappa), nan=0.0)
    return np.sum(np.where(np.asarray(edge_wet, bool), v * dihedral_fractions(X), 0.0), 1)


# ------------------------------------------------------------------------ network input
def unit_spheres(network, packing) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sphere centres X (M, 4, 3) [m] and radii R (M, 4) [m] of every unit, periodic images
    placed by network.pore_shift, and a (M,) mask of units without a wall vertex (wall
    units get NaN rows)."""
    return unit_sphere_positions(network.pore_spheres, network.require("pore_shift"), packing)


def unit_sphere_positions(ids, shift, packing) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`unit_spheres` for explicit unit rows: sphere ids (U, 4) (negative: wall) and their
    periodic images (U, 4, 3) (e.g. a merged network's unit_spheres / unit_shift)."""
    ids = np.asarray(ids, np.int64)
    pk = packing.wrapped() if any(packing.periodic) else packing
    if ids.size and ids.max() >= pk.n:
        raise ValueError(f"packing: {pk.n} spheres, but the network uses sphere id "
                         f"{int(ids.max())}: not the packing it was built from")
    ok = np.all(ids >= 0, axis=1)
    safe = np.maximum(ids, 0)
    X = pk.positions[safe] + shift * pk.lengths
    R = pk.radii[safe].astype(np.float64)
    X = np.where(ok[:, None, None], X, np.nan)
    R = np.where(ok[:, None], R, np.nan)
    return np.ascontiguousarray(X), np.ascontiguousarray(R), ok


def dihedral_fractions(X) -> np.ndarray:
    """(M, 6): each unit's share of a ring around each of its edges (EDGES order), the
    interior dihedral angle at the edge over 2 pi."""
    from ..network.geometry import EDGES as GEO_EDGES
    from ..network.geometry import dihedral_angles

    assert tuple(map(tuple, GEO_EDGES)) == EDGES
    return dihedral_angles(np.asarray(X, float)) / (2.0 * np.pi)


def throat_faces(network) -> np.ndarray:
    """(T, 2) local face index (FACES order) of each throat in each of its two units, found
    by matching sphere ids; -1 where the unit has no face with exactly those ids (a wall
    throat of a walled unit, or a unit holding two images of one sphere)."""
    return match_throat_faces(network.pore_spheres, network.throat_pores,
                              network.throat_spheres)


def match_throat_faces(unit_spheres, throat_units, throat_spheres) -> np.ndarray:
    """`throat_faces` for explicit rows: the units (U, 4) sphere ids, the unit on each side
    of each throat (T, 2) and the throats' sphere ids (T, 3)."""
    unit_spheres = np.asarray(unit_spheres, np.int64)
    tp = np.asarray(throat_units, np.int64)
    ts = np.sort(np.asarray(throat_spheres, np.int64), axis=1)
    out = np.full(tp.shape, -1, np.int64)
    for side in range(2):
        ids = unit_spheres[tp[:, side]]
        for f, face in enumerate(FACES):
            fs = np.sort(ids[:, list(face)], axis=1)
            hit = np.all(fs == ts, axis=1) & (out[:, side] < 0)
            out[hit, side] = f
    return out
