"""The DEM's initial cloud (granpore.packing.dem_cloud): random sequential addition by size
class places every sphere without overlap, inside the walls, deterministically in the seed.

Oracle: the brute-force distance matrix of all pairs (minimum image in a periodic box)."""

import numpy as np
import pytest


@pytest.mark.parametrize("periodic", [True, False])
def test_initial_cloud_few_huge_many_tiny(periodic):
    """17 spheres of radius 10 and 2000 of radius 1 at solid fraction 0.1 (the huge ones fill
    9 %): random addition by size class, largest first, places them all without overlap
    (batches over all sizes found no hole for a late huge sphere), in the same order of the
    radii as given, deterministically in the seed; with walls every sphere lies inside."""
    from granpore.packing.dem_cloud import cube_side, random_cloud

    rng0 = np.random.default_rng(7)
    r = rng0.permutation(np.concatenate([np.full(17, 10.0), np.full(2000, 1.0)]))
    side = cube_side(r, 0.1)
    x = random_cloud(r, side, np.random.default_rng(1), periodic=periodic)
    d = x[:, None, :] - x[None]
    if periodic:
        d -= side * np.round(d / side)
    dist = np.sqrt((d**2).sum(-1)) + np.eye(len(r)) * 1e9
    assert np.all(dist >= r[:, None] + r[None] - 1e-9)
    if periodic:
        assert np.all((x >= 0) & (x < side))
    else:
        assert np.all((x - r[:, None] >= 0) & (x + r[:, None] <= side))
    np.testing.assert_array_equal(x, random_cloud(r, side, np.random.default_rng(1),
                                                  periodic=periodic))
