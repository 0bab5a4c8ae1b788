"""The compiled ring geometry (`granpore.invasion._ring_kernels`) against the vectorised numpy
reference it replaces, on the units of a random polydisperse packing: the same NaN pattern
(where a criterion does not occur) and the same curvatures.

Agreement is limited by the reference's own stopping rule, not by the kernels: the numpy
Illinois steps stop a batch once every element is within 1e-12 in asinh(kappa R) (or its
residual below 1e-13 rad), while the kernels step each element to full convergence; so the
curvatures agree to ~1e-11 relative, not bit for bit."""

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
def test_ring_merger_kernel_matches_numpy_reference(units300, theta_deg):
    X, R = units300
    X, R = X[:250], R[:250]          # a subset keeps the numpy reference to seconds
    th = np.radians(theta_deg)
    rings = rg.UnitRings(X, R, th)
    new = rg.ring_merger_curvature(X, R, th, rings=rings)
    ref = rg.ring_merger_curvature_reference(X, R, th, rings=rings)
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
    th = np.radians(theta_deg)
    rings = rg.UnitRings(X, R, th)
    new = rg.meniscus_ring_curvature(X, R, th, rings=rings)
    ref = rg.meniscus_ring_curvature_reference(X, R, th, rings=rings)
    _agree(new, ref)
    assert np.any(np.isfinite(ref)) and np.any(np.isnan(ref))
