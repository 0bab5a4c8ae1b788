"""Closed-form pore geometry against analytic values and slow reference oracles."""

import numpy as np
import pytest

from granpore.network import geometry as geo
from granpore.network import reference as ref

S3 = np.sqrt(3.0)


def regular_tet(edge):
    return edge / 2.0 * np.array([[0, 0, 0], [2, 0, 0], [1, S3, 0],
                                  [1, S3 / 3, np.sqrt(8 / 3)]], float)


def test_four_touching_unit_spheres():
    x = regular_tet(2.0)[None]
    r = np.ones((1, 4))
    ri, _ = geo.apollonius_3d(x, r)
    assert ri[0] == pytest.approx(np.sqrt(6) / 2 - 1, abs=1e-12)  # 0.2247448714
    p2, _ = geo.to_plane(x[:, :3])
    rij, _ = geo.apollonius_2d(p2, r[:, :3])
    assert rij[0] == pytest.approx(2 / S3 - 1, abs=1e-12)           # 0.1547005384


def test_three_circles_1_2_3():
    p2 = np.array([[[0, 0], [3, 0], [0, 4]]], float)
    r = np.array([[1.0, 2.0, 3.0]])
    rij, _ = geo.apollonius_2d(p2, r)
    assert rij[0] == pytest.approx(6 / 23, abs=1e-13)
    cen, rho = geo._tangent_roots(p2, r)
    j = np.nanargmax(rho[0])
    assert cen[0, j] == pytest.approx([21 / 23, 20 / 23], abs=1e-13)


def test_non_touching_regular_tet():
    x = regular_tet(2.5)[None]
    r = np.ones((1, 4))
    assert geo.apollonius_3d(x, r)[0][0] == pytest.approx(2.5 * np.sqrt(6) / 4 - 1, abs=1e-12)
    p2, _ = geo.to_plane(x[:, 1:])
    assert geo.apollonius_2d(p2, r[:, :3])[0][0] == pytest.approx(2.5 / S3 - 1, abs=1e-12)


def test_msp_three_touching_spheres():
    p2 = np.array([[[0, 0], [2, 0], [1, S3]]], float)
    r = np.ones((1, 3))
    rij, _ = geo.apollonius_2d(p2, r)
    rm = geo.msp_radius(p2, r, rij)
    assert rm[0] == pytest.approx(0.0883408, abs=5e-7)
    # entry pressures: MS-P gamma/r = 11.32 gamma/R, inscribed circle 2 gamma/r = 12.93 gamma/R
    assert 1 / rm[0] == pytest.approx(11.32, abs=0.01)
    assert 2 / rij[0] == pytest.approx(12.93, abs=0.01)


def test_msp_scales_and_is_below_inscribed():
    rng = np.random.default_rng(3)
    p2 = np.array([[[0, 0], [2.1, 0], [1.0, 1.9]]]) + rng.normal(0, 0.05, (20, 3, 2))
    r = rng.uniform(0.9, 1.1, (20, 3))
    rij, _ = geo.apollonius_2d(p2, r)
    rm = geo.msp_radius(p2, r, rij)
    assert np.all((rm > 0) & (rm < rij))
    rm2 = geo.msp_radius(p2 * 3, r * 3, rij * 3)
    np.testing.assert_allclose(rm2, 3 * rm, rtol=1e-9)


def test_solid_angle_beyond_half_pi_and_octant():
    # octant: triangle on the three axes -> pi/2
    om = geo.solid_angle(np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0]))
    assert om == pytest.approx(np.pi / 2, abs=1e-14)
    # a large triangle seen from just above its centre -> close to 2 pi
    a, b, c = (np.array([1.0, 0, -1e-6]), np.array([-0.5, 0.8660254, -1e-6]),
               np.array([-0.5, -0.8660254, -1e-6]))
    om = abs(geo.solid_angle(a, b, c))
    assert 2 * np.pi - 1e-4 < om < 2 * np.pi
    # cube seen from its centre: each face 4 pi / 6, split into two triangles
    f = [np.array(v, float) for v in ([1, -1, -1], [1, 1, -1], [1, 1, 1], [1, -1, 1])]
    om = geo.solid_angle(f[0], f[1], f[2]) + geo.solid_angle(f[0], f[2], f[3])
    assert abs(om) == pytest.approx(4 * np.pi / 6, abs=1e-13)


def test_ball_tet_parts_vs_monte_carlo_including_poke_through():
    rng = np.random.default_rng(0)
    x = regular_tet(2.0) + rng.normal(0, 0.2, (4, 3))
    n = 400_000
    lam = rng.dirichlet(np.ones(4), n)
    pts = lam @ x
    V = abs(geo.tet_volume(x[None]))[0]
    for rad in (0.6, 1.4, 1.9):   # 1.9 reaches across the opposite faces
        inside, excess, _ = geo.ball_tet_parts(x[None], np.full((1, 4), rad))
        for k in range(4):
            mc = V * np.mean(np.sum((pts - x[k]) ** 2, 1) < rad**2)
            assert inside[0, k] == pytest.approx(mc, abs=4 * V / np.sqrt(n) + 1e-12)
        if rad == 1.9:
            assert np.sum(excess > 0) >= 2


def test_disc_polygon_area_vs_sampling():
    rng = np.random.default_rng(5)
    for _ in range(5):
        tri = rng.normal(0, 1, (3, 2))
        a = rng.uniform(0.3, 1.5)
        area, _ = geo.disc_polygon(tri[None], np.array([a]))
        lo, hi = tri.min(0), tri.max(0)
        n = 1_000_000
        pts = lo + rng.random((n, 2)) * (hi - lo)
        lam = np.linalg.solve(np.column_stack([tri[1] - tri[0], tri[2] - tri[0]]),
                              (pts - tri[0]).T)
        inside = (lam[0] >= 0) & (lam[1] >= 0) & (lam.sum(0) <= 1)
        box = np.prod(hi - lo)
        mc = box * np.mean(inside & (np.sum(pts**2, 1) < a * a))
        assert area[0] == pytest.approx(mc, abs=5 * box * 0.5 / np.sqrt(n))


def test_apollonius_vs_reference_roots():
    rng = np.random.default_rng(11)
    x = regular_tet(2.3)[None] + rng.normal(0, 0.25, (25, 4, 3))
    r = rng.uniform(0.8, 1.2, (25, 4))
    fast, _ = geo.apollonius_3d(x, r)
    for m in range(25):
        slow, _ = ref.tangent_sphere(x[m], r[m])
        if np.isfinite(slow):
            assert fast[m] == pytest.approx(slow, rel=1e-8)
    p2, _ = geo.to_plane(x[:, :3])
    fast2, _ = geo.apollonius_2d(p2, r[:, :3])
    for m in range(25):
        slow, _ = ref.tangent_sphere(p2[m], r[m, :3])
        if np.isfinite(slow):
            assert fast2[m] == pytest.approx(slow, rel=1e-8)


def test_inscribed_sphere_equals_largest_sphere_when_centre_inside():
    """The closed form is the true largest sphere whenever its centre lies in the unit (no
    scan-for-a-sign-change underestimate)."""
    rng = np.random.default_rng(2)
    x = regular_tet(2.2)[None] + rng.normal(0, 0.15, (15, 4, 3))
    r = rng.uniform(0.85, 1.15, (15, 4))
    cen, rho = geo._tangent_roots(x, r)
    _, _, found, score = geo._pick_root(cen, rho, x)
    fast, _ = geo.apollonius_3d(x, r)
    checked = 0
    for m in np.flatnonzero(found & (score == 0))[:8]:
        assert fast[m] == pytest.approx(ref.largest_sphere_in_unit(x[m], r[m]), rel=1e-6)
        checked += 1
    assert checked >= 4


def test_closed_throat_detection_vs_sampling():
    rng = np.random.default_rng(7)
    p2 = np.array([[0, 0], [2, 0], [1, S3]], float)[None] + rng.normal(0, 0.1, (40, 3, 2))
    r = rng.uniform(1.05, 1.3, (40, 3))      # all pairs overlap; centre hole or not
    closed, _ = geo.throat_closed(p2, r)
    slow = np.array([ref.facet_closed(p2[i], r[i]) for i in range(40)])
    assert closed.any() and (~closed).any()
    np.testing.assert_array_equal(closed, slow)
    rij, _ = geo.apollonius_2d(p2, r)
    assert np.all(rij[closed] == 0) and np.all(rij[~closed] > 0)


def test_invariance_rotation_translation_scaling():
    rng = np.random.default_rng(4)
    x = regular_tet(2.4)[None] + rng.normal(0, 0.2, (10, 4, 3))
    r = rng.uniform(0.8, 1.2, (10, 4))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    base = geo.apollonius_3d(x, r)[0]
    moved = geo.apollonius_3d(x @ q.T + np.array([1e3, -5.0, 7.0]), r)[0]
    np.testing.assert_allclose(moved, base, rtol=1e-8)
    np.testing.assert_allclose(geo.apollonius_3d(4e-5 * x, 4e-5 * r)[0], 4e-5 * base,
                               rtol=1e-10)
    perm = [2, 0, 3, 1]
    np.testing.assert_allclose(geo.apollonius_3d(x[:, perm], r[:, perm])[0], base,
                               rtol=1e-10)
    ins = geo.ball_tet_parts(x, r)[0].sum(1)
    ins2 = geo.ball_tet_parts(x @ q.T, r)[0].sum(1)
    np.testing.assert_allclose(ins2, ins, rtol=1e-10)
