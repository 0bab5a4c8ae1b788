"""Pendular rings, face menisci and the cooperative-filling criteria (ring_geometry) checked
against values derived here by hand: the textbook toroid for equal touching spheres, ring
merger on SC / FCC / BCC faces, the lattice body thresholds from the real network build,
small-ring limits, a brute-force quadrature of the toroid, symmetries, and a hand-built
pair of units whose filling order cooperation reverses. Curvatures kappa = Pc / gamma."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from granpore.invasion import ring_geometry as rg
from granpore.network import build_network
from granpore.network.testing import lattice_packing

SQ3 = np.sqrt(3.0)


# ---------------------------------------------------------------- independent formulas
def textbook_ring(beta, theta=0.0, R=1.0):
    """Equal touching spheres: r1, r2, kappa of the toroid (the issue's formulas)."""
    r1 = R * (1 - np.cos(beta)) / np.cos(beta + theta)
    r2 = R * np.sin(beta) - r1 * (1 - np.sin(beta + theta))
    return r1, r2, 1 / r1 - 1 / r2


def touching_ring_theta0(Ra, Rb, r1):
    """Unequal touching spheres at theta = 0 by the law of cosines in the triangle
    (S_a, S_b, meridian centre), sides Ra + Rb, Ra + r1, Rb + r1: beta on sphere a, kappa."""
    A, B, Cs = Ra + r1, Ra + Rb, Rb + r1
    beta_a = np.arccos((A * A + B * B - Cs * Cs) / (2 * A * B))
    r2 = A * np.sin(beta_a) - r1
    return beta_a, 1 / r1 - 1 / r2


def beta_touching_at(Ra, Rb, kappa):
    """beta_a at kappa on the valid branch: r1 from 0 up to where the filling angle on
    either sphere reaches 90 degrees (beyond it the toroid is not a ring)."""
    def worst(r):
        return max(touching_ring_theta0(Ra, Rb, r)[0],
                   touching_ring_theta0(Rb, Ra, r)[0]) - np.pi / 2
    r_end = brentq(worst, 1e-9, 1e6, xtol=1e-15)
    r1 = brentq(lambda r: touching_ring_theta0(Ra, Rb, r)[1] - kappa, 1e-12, r_end,
                xtol=1e-15)
    return touching_ring_theta0(Ra, Rb, r1)[0]


# ------------------------------------------------------------------------- the toroid
@pytest.mark.parametrize("beta,theta", [(0.2, 0.0), (np.pi / 4, 0.0), (0.6, 0.3),
                                        (0.3, 1.0), (1.2, 0.2)])
def test_equal_touching_ring_matches_textbook(beta, theta):
    st = rg.ring_from_filling_angle(1.0, 1.0, 2.0, beta, theta)
    r1, r2, k = textbook_ring(beta, theta)
    assert st["r1"] == pytest.approx(r1, rel=1e-10)
    assert st["r2"] == pytest.approx(r2, rel=1e-10)
    assert st["kappa"] == pytest.approx(k, rel=1e-10)
    assert st["beta2"] == pytest.approx(beta, abs=1e-12)       # symmetric ring
    back = rg.ring_from_curvature(1.0, 1.0, 2.0, k, theta)
    assert back["beta1"] == pytest.approx(beta, abs=1e-10)


def test_small_ring_limits_theta0():
    """beta -> 0: r1 ~ R beta^2 / 2 << r2 ~ R beta, so Pc ~ gamma / r1, and the volume
    tends to the gap integral int 2 pi rho (rho^2 / R) d rho = pi R^3 beta^4 / 2."""
    R = 1.0
    for beta in (1e-2, 1e-3):
        st = rg.ring_from_filling_angle(R, R, 2 * R, beta, 0.0)
        assert st["kappa"] * st["r1"] == pytest.approx(1.0, abs=3 * beta)
        assert st["r1"] == pytest.approx(R * beta ** 2 / 2, rel=3 * beta)
        v = rg.ring_volume(R, R, 2 * R, st["r1"], 0.0)
        assert v == pytest.approx(np.pi * R ** 3 * beta ** 4 / 2, rel=5 * beta)


def _brute_volume(R1, R2, d, r1, theta, n=3000):
    """Midpoint quadrature of 2 pi rho over the ring's meridian region, defined by its
    inequalities only: outside both spheres, outside the meridian circle, below its centre,
    between the contact planes."""
    st = rg.ring_state(R1, R2, d, r1, theta)
    xc, q, b1, b2 = st["xc"], st["q"], st["beta1"], st["beta2"]
    x1, x2 = R1 * np.cos(b1), d - R2 * np.cos(b2)
    xs = x1 + (np.arange(n) + 0.5) / n * (x2 - x1)
    top = q
    total = 0.0
    for chunk in np.array_split(xs, 10):
        ys = (np.arange(n) + 0.5) / n * top
        x, y = np.meshgrid(chunk, ys, indexing="ij")
        inside = ((x * x + y * y > R1 * R1) & ((x - d) ** 2 + y * y > R2 * R2)
                  & ((x - xc) ** 2 + (y - q) ** 2 > r1 * r1) & (y < q))
        total += np.sum(2 * np.pi * y * inside)
    return total * (x2 - x1) / n * top / n


@pytest.mark.parametrize("R1,R2,d,r1,theta", [
    (1.0, 1.0, 2.0, 0.3, 0.0),       # equal touching
    (1.0, 1.0, 2.0, 0.2, 0.5),       # contact angle
    (1.0, 2.0, 2.9, 0.25, 0.2),      # unequal, overlapping
    (1.0, 1.5, 2.6, 0.6, 0.1),       # unequal, gapped
])
def test_ring_volume_against_quadrature(R1, R2, d, r1, theta):
    v = rg.ring_volume(R1, R2, d, r1, theta)
    assert v == pytest.approx(_brute_volume(R1, R2, d, r1, theta), rel=2e-3)


def test_unequal_rings_symmetric_under_swap():
    for R1, R2, d, th in [(1.0, 2.0, 3.0, 0.0), (0.5, 1.7, 2.1, 0.4), (1.0, 1.3, 2.45, 0.2)]:
        kmax = rg.ring_curvature_limits(R1, R2, d, th)[0]
        k = 0.3 if not np.isfinite(kmax) else kmax - 0.2
        a = rg.ring_from_curvature(R1, R2, d, k, th)
        b = rg.ring_from_curvature(R2, R1, d, k, th)
        assert a["r1"] == pytest.approx(b["r1"], rel=1e-9)
        assert a["r2"] == pytest.approx(b["r2"], rel=1e-9)
        assert a["beta1"] == pytest.approx(b["beta2"], rel=1e-9)
        assert a["beta2"] == pytest.approx(b["beta1"], rel=1e-9)
        assert rg.ring_volume(R1, R2, d, a["r1"], th) == pytest.approx(
            rg.ring_volume(R2, R1, d, b["r1"], th), rel=1e-9)


def test_unequal_touching_ring_theta0_by_law_of_cosines():
    for Ra, Rb, k in [(1.0, 2.0, 3.0), (1.0, 0.5, 1.0), (2.0, 1.0, -0.2)]:
        st = rg.ring_from_curvature(Ra, Rb, Ra + Rb, k, 0.0)
        assert st["beta1"] == pytest.approx(beta_touching_at(Ra, Rb, k), abs=1e-10)
        assert st["beta2"] == pytest.approx(beta_touching_at(Rb, Ra, k), abs=1e-10)


def test_gap_limit_equal_spheres_theta0():
    """Equal spheres at centre distance 2a, theta = 0: the meridian centre is at distance
    R + r1 from both, so q^2 = (R + r1)^2 - a^2 and kappa = 1/r1 - 1/(q - r1). kappa = 0
    (r1 = r2, q = 2 r1) needs 3 r1^2 - 2 R r1 - (R^2 - a^2) = 0 to have a root: a <= 2R/sqrt3.
    So the gap limit kappa_max is 0 at d = 4R/sqrt3, > 0 below, < 0 above."""
    def kappa(r1, a):
        q = np.sqrt((1 + r1) ** 2 - a * a)
        return 1 / r1 - 1 / (q - r1)

    for d in (2.1, 2.3, 4 / SQ3, 2.5):
        a = d / 2
        # independent maximum over the r2 > 0 part of the family
        r0 = brentq(lambda r, a=a: (1 + r) ** 2 - a * a - r * r, 1e-12, 100)   # r2 = 0
        res = minimize_scalar(lambda u, a=a, r0=r0: -kappa(r0 + np.exp(u), a),
                              bounds=(-25, 8),
                              method="bounded", options={"xatol": 1e-12})
        kmax_ref = -res.fun
        kmax = float(rg.ring_curvature_limits(1.0, 1.0, d, 0.0)[0])
        assert kmax == pytest.approx(kmax_ref, abs=1e-7), d
    assert abs(float(rg.ring_curvature_limits(1.0, 1.0, 4 / SQ3, 0.0)[0])) < 1e-6
    assert float(rg.ring_curvature_limits(1.0, 1.0, 2.3, 0.0)[0]) > 0.07
    assert float(rg.ring_curvature_limits(1.0, 1.0, 2.4, 0.0)[0]) < 0
    assert np.isinf(rg.ring_curvature_limits(1.0, 1.0, 2.0, 0.0)[0])
    # above the limit: no ring (NaN), not an error
    assert np.isnan(rg.ring_from_curvature(1.0, 1.0, 2.3, 0.5, 0.0)["r1"])


def test_stable_branch_is_monotone():
    for R1, R2, d, th in [(1.0, 1.0, 2.0, 0.0), (1.0, 1.0, 2.2, 0.3), (1.0, 2.0, 2.8, 0.1)]:
        ks = np.linspace(-0.5, 5.0, 40)
        kmax = float(rg.ring_curvature_limits(R1, R2, d, th)[0])
        ks = ks[ks < kmax]
        st = rg.ring_from_curvature(R1, R2, d, ks, th)
        assert np.allclose(st["kappa"], ks, rtol=1e-9, atol=1e-10)
        assert np.all(np.diff(st["r1"]) < 0) and np.all(np.diff(st["beta1"]) < 0)
        assert np.all(np.diff(rg.ring_volume(R1, R2, d, st["r1"], th)) < 0)


def test_bad_input_messages():
    with pytest.raises(ValueError, match="beta1 \\+ theta < pi/2"):
        rg.ring_from_filling_angle(1.0, 1.0, 2.0, 1.2, 0.5)
    with pytest.raises(ValueError, match="ring limit"):
        rg.ring_from_curvature(1.0, 1.0, 2.0, -1.5, 0.0)
    with pytest.raises(ValueError, match="theta"):
        rg.ring_state(1.0, 1.0, 2.0, 0.1, np.pi / 2)


# --------------------------------------------------------------------- lattice networks
_NETS: dict = {}


def lattice(kind, cells):
    key = (kind, cells)
    if key not in _NETS:
        pk = lattice_packing(kind, cells=cells)
        net = build_network(pk)
        X, R, ok = rg.unit_spheres(net, pk)
        _NETS[key] = (net, X, R)
    return _NETS[key]


def merger_expected(alpha):
    """Equal touching spheres: the rings at a corner of angle alpha merge at beta = alpha/2."""
    return textbook_ring(alpha / 2)[2]


def test_merger_closed_forms():
    # SC square face: beta = 45 deg, kappa R = sqrt2/2
    assert merger_expected(np.pi / 2) == pytest.approx(np.sqrt(2) / 2, rel=1e-14)
    # FCC triangular face: beta = 30 deg: 1/r1 = 3 + 2 sqrt3, 1/r2 = (3 + sqrt3)/2, so
    # kappa R = 3(1 + sqrt3)/2 = 4.0981 (the number is right)
    assert merger_expected(np.pi / 3) == pytest.approx(3 * (1 + SQ3) / 2, rel=1e-14)
    # BCC face: apex angle arccos(1/3) between its two touching edges
    b = np.arccos(1 / 3) / 2
    r1 = (1 - np.cos(b)) / np.cos(b)
    assert merger_expected(2 * b) == pytest.approx(1 / r1 - 1 / (np.sin(b) - r1 * (1 - np.sin(b))))


@pytest.mark.parametrize("kind,cells,alpha,kappa", [
    ("sc", 3, np.pi / 2, np.sqrt(2) / 2),
    ("fcc", 2, np.pi / 3, 3 * (1 + SQ3) / 2),
    ("bcc", 3, np.arccos(1 / 3), None),
])
def test_ring_merger_on_lattice_faces(kind, cells, alpha, kappa):
    """Every face corner of the built network whose two edges are touching pairs: the code's
    merger curvature equals the hand value at beta = (corner angle)/2 to 1e-9; the lattice's
    own face type (angle alpha) is present."""
    net, X, R = lattice(kind, cells)
    sel = np.arange(min(24, len(X)))                 # the lattice repeats: a subset suffices
    Xs, Rs = X[sel], R[sel]
    kd = rg.ring_merger_curvature(Xs, Rs, 0.0)
    found = 0
    for f, face in enumerate(rg.FACES):
        for m, a in enumerate(face):
            b, c = [v for v in face if v != a]
            dab = np.linalg.norm(Xs[:, b] - Xs[:, a], axis=1)
            dac = np.linalg.norm(Xs[:, c] - Xs[:, a], axis=1)
            touch = (np.abs(dab - 2) < 1e-9) & (np.abs(dac - 2) < 1e-9)
            u, v = Xs[:, b] - Xs[:, a], Xs[:, c] - Xs[:, a]
            ang = np.arccos(np.einsum("ij,ij->i", u, v) / (dab * dac))
            exp = np.array([merger_expected(t) for t in ang[touch]])
            assert np.allclose(kd[touch, f, m], exp, rtol=1e-9, atol=0)
            found += int(np.sum(touch & (np.abs(ang - alpha) < 1e-9)))
    assert found > 0
    if kappa is not None:
        assert merger_expected(alpha) == pytest.approx(kappa, rel=1e-12)


@pytest.mark.parametrize("kind,cells,expected,alpha", [
    ("sc", 3, [2 / (SQ3 - 1)], np.pi / 2),                                    # 2.7321
    ("fcc", 2, [2 / (np.sqrt(2) - 1), 2 / (np.sqrt(1.5) - 1)], np.pi / 3),    # 4.8284, 8.8990
    ("bcc", 3, [2 / (np.sqrt(5 / 3) - 1)], np.arccos(1 / 3)),                 # 6.8730
])
def test_body_thresholds_on_lattices(kind, cells, expected, alpha):
    """(a) at theta = 0 on the real network build: 2 / r with r the hole between the
    lattice spheres (SC cube sqrt3 - 1, FCC octahedral sqrt2 - 1, tetrahedral
    sqrt(3/2) - 1, BCC tetrahedral sqrt(5/3) - 1, in R), for every unit; and the same as
    2 / network.pore_radius. The merger curvatures lie below them (they test geometry)."""
    net, X, R = lattice(kind, cells)
    ka = rg.haines_curvature(X, R, 0.0)
    near = np.min(np.abs(ka[:, None] - np.array(expected)[None, :]), axis=1)
    assert np.all(near < 1e-9 * max(expected))
    assert {int(np.argmin(np.abs(k - np.array(expected)))) for k in ka} == set(
        range(len(expected)))
    assert np.allclose(ka, 2 / net.pore_radius, rtol=1e-9)
    assert merger_expected(alpha) < min(expected)


def test_scale_invariance():
    """kappa scales as 1/length: every criterion times the scale factor is unchanged."""
    net, X, R = lattice("sc", 3)
    sel = np.arange(4)
    X, R = X[sel], R[sel]
    rng = np.random.default_rng(3)
    X = X + rng.uniform(-0.02, 0.02, X.shape)     # break the lattice's symmetry a little
    for lam in (1e-4, 37.0):
        for fun in (rg.haines_curvature, rg.ring_merger_curvature, rg.meniscus_ring_curvature):
            a = fun(X, R, 0.2)
            b = fun(lam * X, lam * R, 0.2)
            assert np.array_equal(np.isnan(a), np.isnan(b))
            assert np.allclose(lam * b[np.isfinite(b)], a[np.isfinite(a)], rtol=1e-8)


def test_two_menisci_coincide_with_haines_at_theta0():
    net, X, R = lattice("fcc", 2)
    X, R = X[:24], R[:24]
    assert np.all(np.isnan(rg.meniscus_meniscus_curvature(X, R, 0.0)))
    kb = rg.meniscus_meniscus_curvature(X, R, 0.5)
    ka = rg.haines_curvature(X, R, 0.5)
    fin = np.isfinite(kb)
    assert fin.any()
    assert np.all(kb[fin] > np.broadcast_to(ka[:, None], kb.shape)[fin])


def test_two_menisci_never_precede_haines_at_theta0_on_random_units():
    """The theorem the compiled (b) uses to skip theta = 0: two spherical menisci tangent to
    the same sphere at the same point are one sphere tangent to all four, the inscribed one
    (a). The numpy reference still searches: on random polydisperse units it finds no (b)
    at theta = 0, and finds some at theta = 0.5 rad."""
    from granpore.network.testing import random_packing

    pk = random_packing(60, porosity=0.40, mean_radius=1e-4, seed=11)
    net = build_network(pk, pore_radius=True)
    X, R, ok = rg.unit_spheres(net, pk)
    X, R = X[ok][:200], R[ok][:200]
    assert np.all(np.isnan(rg.meniscus_meniscus_curvature_reference(X, R, 0.0)))
    assert np.all(np.isnan(rg.meniscus_meniscus_curvature(X, R, 0.0)))
    assert np.isfinite(rg.meniscus_meniscus_curvature_reference(X, R, 0.5)).any()


def test_ring_shares_sum_to_one_around_every_edge():
    """The dihedral shares of a ring (its volume taken from the units around its edge) add
    up to the whole ring around every edge of a periodic lattice's interior."""
    for kind, cells in (("sc", 3), ("bcc", 3)):
        net, X, R = lattice(kind, cells)
        frac = rg.dihedral_fractions(X)
        ids, sh = net.pore_spheres, net.pore_shift.astype(int)
        inner = ~(net.pore_top | net.pore_bottom)
        tot: dict = {}
        bad: set = set()
        for e, (a, b) in enumerate(rg.EDGES):
            for u in range(len(X)):
                i, j = ids[u, a], ids[u, b]
                rel = sh[u, b] - sh[u, a]
                key = (i, j, *rel) if i < j else (j, i, *(-rel))
                tot[key] = tot.get(key, 0.0) + frac[u, e]
                if not inner[u]:
                    bad.add(key)
        vals = np.array([v for k, v in tot.items() if k not in bad])
        assert len(vals) > 10
        assert np.allclose(vals, 1.0, rtol=1e-9)
    # ring water of a unit: the shares of its wet edges' toroids
    net, X, R = lattice("sc", 3)
    wet = np.zeros((3, 6), bool)
    wet[0, :] = True
    wet[1, 2] = True
    w = rg.ring_water_in_units(X[:3], R[:3], 1.0, wet, 0.0)
    rings = rg.UnitRings(X[:3], R[:3], 0.0)
    v = np.nan_to_num(rings.volume(1.0))
    fr = rg.dihedral_fractions(X[:3])
    assert w[0] == pytest.approx(np.sum(v[0] * fr[0]))
    assert w[1] == pytest.approx(v[1, 2] * fr[1, 2])
    assert w[2] == 0.0


# ------------------------------------------------------ cooperation changes the order
def axisymmetric_unit(R4, s, R=1.0):
    """Three equal spheres R on a circle of radius s in z = 0 (gapped for s > 2R/sqrt3),
    a fourth sphere R4 on the axis touching all three. Vertex 0 is the fourth sphere."""
    P = [[s * np.cos(t), s * np.sin(t), 0.0] for t in (0, 2 * np.pi / 3, 4 * np.pi / 3)]
    H = np.sqrt((R + R4) ** 2 - s * s)
    return np.array([[[0.0, 0.0, H]] + P]), np.array([[R4, R, R, R]]), H


def test_cooperation_changes_the_filling_order():
    """Worked by hand (theta = 0, R = 1, everything in the meridian plane through a base
    sphere S_k = (s, 0) and the axis, S_4 = (0, H), H = sqrt((1 + R4)^2 - s^2)):

    * Haines (a): the inscribed ball on the axis at height z with radius rho solves
      (1 + rho)^2 = s^2 + z^2 and (R4 + rho)^2 = (H - z)^2; subtracting them makes z linear
      in rho, leaving one equation in rho; kappa_a = 2 / rho. (P is a flat unit: its ball's
      centre lies just below the base plane, z < 0, as in the flat units of real packings.)
    * The base face's meniscus at kappa is the ball of radius rho = 2/kappa centred on the
      axis at h = sqrt((1 + rho)^2 - s^2); it exists for rho >= s - 1 (kappa <= 2/(s - 1)).
    * The ring on the touching edge (k, 4) (radii 1 and R4): meridian centre at distances
      1 + r1 and R4 + r1 from S_k and S_4, so cos beta_k = ((1 + r1)^2 + (1 + R4)^2 -
      (R4 + r1)^2) / (2 (1 + r1)(1 + R4)), r2 = (1 + r1) sin beta_k - r1.
    * (c): the meniscus's tangent point on S_k (direction (-s, h)) meets the ring's
      contact circle (half-angle beta_k about (-s, H)):
      atan(H/s) - atan(h/s) = beta_k(kappa), one root in kappa between (a) and the meniscus's
      existence.

    Unit P (R4 = 0.6, s = 1.4): kappa_a = 4.7435, kappa_c = 4.9231. Unit Q (R4 = 2, s = 1.4):
    kappa_a = 4.7687, no (c) before its (a). Imbibition lowers kappa: by Haines alone Q fills
    before P (4.7687 > 4.7435); with a ring on an edge (k, 4) of P (water in a unit around
    that edge), P fills first (4.9231 > 4.7687). The code must give the same numbers.
    """
    def haines(R4, s):
        H = np.sqrt((1 + R4) ** 2 - s * s)

        def z_of(rho):          # subtracting the two tangency equations: z is linear
            return (H * H - s * s - (R4 + rho) ** 2 + (1 + rho) ** 2) / (2 * H)

        rho = brentq(lambda r: z_of(r) ** 2 + s * s - (1 + r) ** 2, 1e-6, 5.0, xtol=1e-15)
        return 2 / rho, z_of(rho)

    def coop(R4, s):
        H = np.sqrt((1 + R4) ** 2 - s * s)

        def F(kap):
            rho = 2 / kap
            h = np.sqrt((1 + rho) ** 2 - s * s)
            return np.arctan(H / s) - np.arctan(h / s) - beta_touching_at(1.0, R4, kap)
        lo, hi = haines(R4, s)[0], 2 / (s - 1) * (1 - 1e-12)
        if F(lo) > 0:
            return np.nan
        return brentq(F, lo, hi, xtol=1e-14)

    (kaP, zP), kcP = haines(0.6, 1.4), coop(0.6, 1.4)
    (kaQ, zQ), kcQ = haines(2.0, 1.4), coop(2.0, 1.4)
    assert zP < 0 < zQ          # P is flat: its inscribed ball's centre lies beyond the base
    assert kaP == pytest.approx(4.7435, abs=1e-4) and kcP == pytest.approx(4.9231, abs=1e-4)
    assert kaQ == pytest.approx(4.7687, abs=1e-4) and np.isnan(kcQ)
    assert kaQ > kaP and kcP > kaQ                      # the order is reversed

    XP, RP, _ = axisymmetric_unit(0.6, 1.4)
    XQ, RQ, _ = axisymmetric_unit(2.0, 1.4)
    assert rg.haines_curvature(XP, RP)[0] == pytest.approx(kaP, rel=1e-9)
    assert rg.haines_curvature(XQ, RQ)[0] == pytest.approx(kaQ, rel=1e-9)
    kc = rg.meniscus_ring_curvature(XP, RP)[0, 0]       # face 0 = the base, 3 base spheres
    assert np.allclose(kc, kcP, rtol=1e-9)
    assert np.all(np.isnan(rg.meniscus_ring_curvature(XQ, RQ)[0, 0]))


# ------------------------------------------------------------- menisci at theta > 0
@pytest.mark.parametrize("theta", [0.0, 0.3, 0.9])
def test_meniscus_and_unit_ball_equal_spheres_closed_form(theta):
    """Equal spheres R: a sphere meeting them at theta has |C - S_k|^2 = R^2 + rho^2 +
    2 R rho cos(theta), equal for all k, so C is the circumcentre (distance D) and
    rho = -R cos(theta) + sqrt(R^2 cos^2(theta) + D^2 - R^2). Face: in-plane (Z = 0)
    smallest meniscus with D the face circumradius; unit: D the tetrahedron's."""
    c = np.cos(theta)

    def rho(D, R=1.0):
        return -R * c + np.sqrt(R * R * c * c + D * D - R * R)

    s = 1.3                                               # gapped equilateral face
    S = np.array([[s * np.cos(t), s * np.sin(t), 0.0] for t in (0.3, 2.4, 4.5)])
    assert rg.face_meniscus_min_radius(S, np.ones(3), theta) == pytest.approx(rho(s), rel=1e-12)
    net, X, R = lattice("fcc", 2)
    D = {4.828: np.sqrt(2.0), 8.899: np.sqrt(1.5)}        # octahedral / tetrahedral holes
    r0 = rg.unit_ball_radius(X, R, 0.0)
    r = rg.unit_ball_radius(X, R, theta)
    for k0, Dk in D.items():
        sel = np.abs(2 / r0 - k0) < 1e-3
        assert sel.any()
        assert np.allclose(r[sel], rho(Dk), rtol=1e-9)
    # theta = 0: the face meniscus is the throat's inscribed circle of the network build
    tf = rg.throat_faces(net)
    ok = tf[:, 0] >= 0
    u, f = net.throat_pores[ok, 0], tf[ok, 0]
    faces = np.array(rg.FACES)[f]
    Sx = np.take_along_axis(X[u], faces[:, :, None], 1)
    Rx = np.take_along_axis(R[u], faces, 1)
    assert np.allclose(rg.face_meniscus_min_radius(Sx, Rx, 0.0), net.throat_radius[ok],
                       rtol=1e-9)


def test_face_criteria_agree_from_both_units_of_a_throat():
    """Ring merger is a property of the face: computed from either unit holding the
    throat (with its own periodic images) it is the same number."""
    net, X, R = lattice("sc", 3)
    tf = rg.throat_faces(net)
    sel = np.flatnonzero((tf >= 0).all(1))[:8]
    A, B = net.throat_pores[sel, 0], net.throat_pores[sel, 1]
    units = np.unique(np.concatenate([A, B]))
    kd = rg.ring_merger_curvature(X[units], R[units], 0.0)
    pos = {u: i for i, u in enumerate(units)}
    ida = net.pore_spheres
    for t, a, b in zip(sel, A, B):
        fa, fb = tf[t]
        ka = {ida[a, v]: kd[pos[a], fa, m] for m, v in enumerate(rg.FACES[fa])}
        kb = {ida[b, v]: kd[pos[b], fb, m] for m, v in enumerate(rg.FACES[fb])}
        for sid in ka:
            x, y = ka[sid], kb[sid]
            assert (np.isnan(x) and np.isnan(y)) or x == pytest.approx(y, rel=1e-9)


def test_walled_network_units_with_a_wall_vertex_get_nan():
    import warnings

    from granpore.network.testing import random_packing

    pk = random_packing(60, porosity=0.40, mean_radius=1e-4, seed=2,
                        periodic=(True, True, False))
    net = build_network(pk)
    X, R, ok = rg.unit_spheres(net, pk)
    assert (~ok).any() and ok.any()
    sel = np.concatenate([np.flatnonzero(~ok)[:6], np.flatnonzero(ok)[:6]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = [rg.haines_curvature(X[sel], R[sel], 0.2),
               rg.ring_merger_curvature(X[sel], R[sel], 0.2),
               rg.meniscus_ring_curvature(X[sel], R[sel], 0.2),
               rg.meniscus_meniscus_curvature(X[sel], R[sel], 0.2)]
    for v in out:
        assert np.all(np.isnan(v[:6]))
    assert np.all(np.isfinite(out[0][6:]))
    assert np.all(R[sel][6:] > 0) and np.all(np.isfinite(X[sel][6:]))


def test_root_bracket_top_lies_below_the_limit_for_either_sign():
    """The top of every root bracket is a relative 1e-12 below the curvature where an
    interface ceases to exist, towards -inf, for negative limits (wide gaps) as for
    positive ones; positive limits keep the bracket they always had."""
    from granpore.invasion.ring_geometry import _just_below

    k = np.array([-3.0e5, -1.0, 2.5, 4.0e4])
    top = _just_below(k)
    assert np.all(top < k)
    np.testing.assert_allclose((k - top) / np.abs(k), 1e-12, rtol=1e-3)
    assert np.array_equal(top[k > 0], k[k > 0] * (1.0 - 1e-12))
