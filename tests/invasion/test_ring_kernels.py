"""The compiled ring geometry (`granpore.invasion._ring_kernels`) against the vectorised numpy
reference it replaces, on the units of a random polydisperse packing: the same NaN pattern
(where a criterion does not occur) and the same curvatures.

Agreement is limited by the reference's own stopping rule, not by the kernels: the numpy
Illinois steps stop a batch once every element is within 1e-12 in asinh(kappa R) (or its
residual below 1e-13 rad), while the kernels step each element to full convergence; so the
curvatures agree to ~1e-11 relative, not bit for bit. numpy's vectorised exp/atan2/asinh
differ from the C library's (which the kernels use) in the last bit for a few per cent of
arguments, so even fixed-count loops agree only to rounding; where a quantity is the
position of a flat maximum (the start of a gapped edge's branch, log r1 at kappa_max) that
rounding moves it by ~sqrt(eps) ~ 1e-8 while the maximum itself agrees to ~1e-12."""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import ring_geometry as rg
from granpore.network import build_network
from granpore.network.testing import random_packing

RTOL = 2e-11


@pytest.fixture(scope="module")
def units300():
    pk = random_packing(300, porosity=0.40, mean_radius=1e-4, seed=1)
    net = build_network(pk)
    X, R, ok = rg.unit_spheres(net, pk)
    return X[ok], R[ok]


def _agree(new, ref):
    nn, nr = np.isnan(new), np.isnan(ref)
    np.testing.assert_array_equal(nn, nr)
    assert np.all(np.isfinite(ref[~nr])) and np.any(~nr)
    np.testing.assert_allclose(new[~nn], ref[~nr], rtol=RTOL, atol=0.0)


@pytest.mark.parametrize("theta_deg", [0.0, 20.0])
def test_ring_families_match_numpy_reference(units300, theta_deg):
    X, R = units300
    th = np.radians(theta_deg)
    new = rg.UnitRings(X, R, th)
    ref = rg.UnitRings(X, R, th, reference=True)
    for en, er in zip(new.edges, ref.edges):
        np.testing.assert_array_equal(en.gapped, er.gapped)
        for name, rtol in (("kappa_max", 1e-11), ("kappa_inf", 1e-11), ("log_hi", 1e-11),
                           ("log_lo", 1e-6)):
            a, b = getattr(en, name), getattr(er, name)
            np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
            np.testing.assert_array_equal(a[np.isinf(a)], b[np.isinf(b)])
            f = np.isfinite(b)
            np.testing.assert_allclose(a[f], b[f], rtol=rtol, atol=0.0, err_msg=name)
    assert np.any(new.edges[0].gapped) and np.any(~new.edges[0].gapped)


@pytest.mark.parametrize("theta_deg", [0.0, 20.0])
def test_ring_merger_all_compiled_matches_all_reference(units300, theta_deg):
    """Families, inversion and root all compiled against all numpy."""
    X, R = units300
    X, R = X[:250], R[:250]
    th = np.radians(theta_deg)
    new = rg.ring_merger_curvature(X, R, th)
    ref = rg.ring_merger_curvature_reference(X, R, th, rings=rg.UnitRings(X, R, th,
                                                                         reference=True))
    _agree(new, ref)
    assert 0.1 < np.mean(np.isnan(ref)) < 0.9      # both patterns occur


@pytest.mark.slow
@pytest.mark.parametrize("theta_deg", [0.0, 20.0])
def test_ring_merger_kernel_matches_numpy_reference_all_units(units300, theta_deg):
    X, R = units300
    th = np.radians(theta_deg)
    rings = rg.UnitRings(X, R, th)
    _agree(rg.ring_merger_curvature(X, R, th, rings=rings),
           rg.ring_merger_curvature_reference(X, R, th, rings=rings))


@pytest.mark.parametrize("theta_deg", [0.0, 20.0])
def test_meniscus_ring_kernel_matches_numpy_reference(units300, theta_deg):
    X, R = units300
    X, R = X[:600], R[:600]
    th = np.radians(theta_deg)
    rings = rg.UnitRings(X, R, th)
    new = rg.meniscus_ring_curvature(X, R, th, rings=rings)
    ref = rg.meniscus_ring_curvature_reference(X, R, th, rings=rings)
    _agree(new, ref)
    assert np.any(np.isfinite(ref)) and np.any(np.isnan(ref))


@pytest.mark.slow
@pytest.mark.parametrize("theta_deg", [0.0, 20.0])
def test_meniscus_ring_kernel_matches_numpy_reference_all_units(units300, theta_deg):
    X, R = units300
    th = np.radians(theta_deg)
    rings = rg.UnitRings(X, R, th, reference=True)
    _agree(rg.meniscus_ring_curvature(X, R, th),
           rg.meniscus_ring_curvature_reference(X, R, th, rings=rings))


@pytest.mark.parametrize("theta_deg", [20.0, 45.0])
def test_two_menisci_kernel_matches_numpy_reference(units300, theta_deg):
    """(b) compiled against its numpy original (at theta = 0 both are all NaN, tested in
    test_ring_geometry)."""
    X, R = units300
    X, R = X[:600], R[:600]
    th = np.radians(theta_deg)
    new = rg.meniscus_meniscus_curvature(X, R, th)
    ref = rg.meniscus_meniscus_curvature_reference(X, R, th)
    _agree(new, ref)
    assert np.any(np.isnan(ref))


def _random_edges(n, seed):
    """Edges of every kind: overlapping, touching and gapped, equal and unequal spheres."""
    rng = np.random.default_rng(seed)
    R1 = rng.uniform(0.3e-4, 1.5e-4, n)
    R2 = R1 * np.where(rng.random(n) < 0.2, 1.0, rng.uniform(0.3, 3.0, n))
    rel = np.where(rng.random(n) < 0.15, 1.0, rng.uniform(0.8, 1.25, n))
    return R1, R2, (R1 + R2) * rel


@pytest.mark.parametrize("theta_deg", [0.0, 30.0, 70.0])
def test_coarse_edge_scan_is_the_whole_grid_scan(theta_deg):
    """The scan from every STRIDE-th grid point gives bit for bit the families of the scan
    of every grid point (stride 1), on random edges of every kind: the valid run is one
    interval and kappa has one maximum along it, so the coarse points miss nothing."""
    from granpore.invasion._ring_kernels import edge_scan_kernel

    R1, R2, d = _random_edges(4000, seed=int(theta_deg) + 3)
    th = np.full(R1.shape, np.radians(theta_deg))
    c = np.cos(th)
    sn = np.sqrt(np.maximum(1.0 - c * c, 0.0))
    g = np.linspace(np.log(1e-13), np.log(rg._R1_SPAN), rg._EdgeRings.GRID)
    fine = edge_scan_kernel(R1, R2, d, th, c, sn, g, rg._CONTACT_TOL, 1)
    coarse = edge_scan_kernel(R1, R2, d, th, c, sn, g, rg._CONTACT_TOL,
                              rg._EdgeRings.STRIDE)
    gapped = fine[4]
    assert np.any(gapped) and np.any(~gapped) and np.any(np.isfinite(fine[2]))
    for a, b in zip(coarse, fine):
        np.testing.assert_array_equal(a, b)


def test_analytic_slopes_match_finite_differences():
    """dbeta/dkappa of `ring_beta_slopes` (the Newton steps of (c), (d)) against central
    differences along the family, on random rings."""
    from granpore.invasion._ring_kernels import ring_beta_slopes, ring_state_scalar

    R1, R2, d = _random_edges(300, seed=11)
    rng = np.random.default_rng(12)
    n = 0
    for a1, a2, dd in zip(R1, R2, d):
        th = rng.uniform(0.0, 1.2)
        c, sn = np.cos(th), np.sin(th)
        r1 = (a1 + a2) * np.exp(rng.uniform(-4.0, 1.0))
        r2, _, b1, b2 = ring_state_scalar(a1, a2, dd, r1, c, sn)
        if not (r2 > 0 and b1 + th < np.pi / 2 and b2 + th < np.pi / 2):
            continue
        h = 1e-6 * r1
        p = ring_state_scalar(a1, a2, dd, r1 + h, c, sn)
        m = ring_state_scalar(a1, a2, dd, r1 - h, c, sn)
        s1, s2 = ring_beta_slopes(a1, a2, dd, r1, c, sn)
        np.testing.assert_allclose([s1, s2], [(p[2] - m[2]) / (p[1] - m[1]),
                                              (p[3] - m[3]) / (p[1] - m[1])], rtol=1e-5)
        n += 1
    assert n > 100
