"""Fast paths of the network build that must not change its results: the direct Qhull call
(same facets as scipy's ConvexHull), the candidate-ball prefilter of the volume stage (the
same solid per unit as with every ball offered to the kernel) and the cell-list contacts of
the porosity report (the k-d tree contacts, bit for bit)."""

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from granpore.network import volumes as vol
from granpore.network._pairs import overlap_contacts
from granpore.network.testing import lattice_packing, random_packing, rsa_packing
from granpore.network.triangulation import QHULL_OPTIONS, _hull_facets, regular_triangulation
from granpore.packing.contacts import contacts
from granpore.periodic import images_within


def _facet_set(simplices):
    return {tuple(sorted(s)) for s in np.asarray(simplices).tolist()}


def test_direct_qhull_call_gives_the_convexhull_facets():
    rng = np.random.default_rng(4)
    x = rng.random((400, 3)) - 0.5
    pts = np.column_stack([x, (x * x).sum(1) - rng.uniform(0, 0.01, 400)])
    simp, nbr, eq = _hull_facets(pts)
    hull = ConvexHull(pts, qhull_options=QHULL_OPTIONS)
    assert _facet_set(simp) == _facet_set(hull.simplices)
    # every facet plane passes through its 4 points and has every point on its inner side
    d = np.einsum("fk,fvk->fv", eq[:, :4], pts[simp]) + eq[:, 4:5]
    assert np.abs(d).max() < 1e-12
    assert (pts @ eq[:, :4].T + eq[:, 4]).max() < 1e-12
    assert nbr.shape == simp.shape and nbr.min() >= 0


def _all_balls(X, vid, vsh, pos, rad, lower, L, per):
    """Every image ball within reach of each tetrahedron except its vertex balls (CSR), no
    prefilter: the brute-force candidate set."""
    g = X.mean(axis=1)
    brad = np.sqrt(((X - g[:, None]) ** 2).sum(-1)).max(1)
    skin = float((brad + rad.max()).max())
    ids, shs = images_within(pos, lower, L, per, skin)
    ipos = pos[ids] - lower + shs * L
    t = np.where(per, np.floor((g - lower) / L), 0).astype(np.int64)
    cnt, cp, cr = [], [], []
    for m in range(len(X)):
        frame = lower + ipos + t[m] * L
        near = np.linalg.norm(frame - g[m], axis=1) < brad[m] + rad[ids] + 1e-9
        isv = np.zeros(len(ids), bool)
        for i in range(4):
            isv |= (ids == vid[m, i]) & np.all(shs + t[m] == vsh[m, i], axis=1)
        sel = near & ~isv
        cnt.append(int(sel.sum()))
        cp.append(frame[sel])
        cr.append(rad[ids][sel])
    cptr = np.concatenate([[0], np.cumsum(cnt)]).astype(np.int64)
    return cptr, np.concatenate(cp), np.concatenate(cr)


def _check_prefilter(pk):
    tri = regular_triangulation(pk)
    p = tri.packing
    X = np.ascontiguousarray(tri.vertices())
    VR = np.ascontiguousarray(p.radii[tri.tets], float)
    vsh = tri.shifts.astype(np.int64)
    per = np.asarray(p.periodic)
    active = np.ones(p.n, bool)
    active[tri.hidden] = False
    cptr, cpos, crad, _ = vol.candidate_balls(X, tri.tets, vsh, p.positions, p.radii,
                                              p.lower, p.lengths, per, active)
    fast = vol.solid_kernel(X, VR, cptr, cpos, crad, vol.TRIPLE_GRID)
    bptr, bpos, brad = _all_balls(X, tri.tets, vsh, p.positions, p.radii, p.lower, p.lengths,
                                  per)
    brute = vol.solid_kernel(X, VR, bptr, bpos, brad, vol.TRIPLE_GRID)
    # the prefilter keeps exactly the balls the kernel counts, so the solids agree
    assert np.array_equal(np.diff(cptr), fast[2])
    assert np.array_equal(fast[2], brute[2])
    np.testing.assert_allclose(fast[1], brute[1], rtol=1e-12, atol=1e-12 * VR.max() ** 3)
    assert fast[2].sum() > 0          # foreign balls do occur: the test is not vacuous


def test_candidate_prefilter_keeps_every_ball_the_kernel_counts_size_ratio_10():
    r = np.concatenate([np.full(3, 3.0), np.full(150, 0.3)])
    _check_prefilter(rsa_packing(len(r), r, 10.0, seed=5))


def test_candidate_prefilter_polydisperse_with_overlaps():
    _check_prefilter(random_packing(300, 0.33, sd_fraction=0.3, seed=2, sweeps=3))


@pytest.mark.parametrize("make", [
    lambda: random_packing(1500, 0.3, sd_fraction=0.3, seed=4, sweeps=2),
    lambda: random_packing(800, 0.3, seed=5, sweeps=2, periodic=(False, True, False)),
    lambda: lattice_packing("fcc", 3, radius=1.0, spacing=0.9, jitter=0.02, seed=1),
    lambda: lattice_packing("sc", 2, radius=1.0, spacing=0.9),     # < 3 cells: fallback
])
def test_cell_list_contacts_are_the_kd_tree_contacts(make):
    pk = make()
    a, b = contacts(pk), overlap_contacts(pk)
    assert len(a) > 0
    for f in ("i", "j", "distance", "overlap"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    # and an independent brute-force count of overlapping pairs (minimum image)
    d = pk.positions[:, None] - pk.positions[None]
    per = np.asarray(pk.periodic)
    d -= np.where(per, pk.lengths * np.round(d / pk.lengths), 0.0)
    dist = np.sqrt((d ** 2).sum(-1))
    iu = np.triu_indices(pk.n, 1)
    assert len(b) == int(np.sum(dist[iu] < (pk.radii[:, None] + pk.radii[None])[iu]))
