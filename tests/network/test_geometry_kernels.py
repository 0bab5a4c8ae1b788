"""The compiled kernels agree with the vectorised numpy closed forms."""

import numpy as np

from granpore.network import geometry as geo
from granpore.network.assembly import FACE_VERTS, face_pairs
from granpore.network.testing import random_packing
from granpore.network.triangulation import regular_triangulation


def test_kernels_match_numpy_versions():
    p = random_packing(600, 0.25, seed=9, sweeps=5)     # sizeable overlaps: closed throats
    tri = regular_triangulation(p)
    X = tri.vertices()
    R = tri.packing.radii[tri.tets]
    vt, inside, excess, lens = geo.tet_solids(X, R)
    ins2, ex2, _ = geo.ball_tet_parts(X, R)
    np.testing.assert_allclose(vt, np.abs(geo.tet_volume(X)), rtol=1e-12)
    np.testing.assert_allclose(inside, ins2, rtol=1e-9, atol=1e-25)
    np.testing.assert_allclose(excess, ex2, rtol=1e-9, atol=1e-25)
    assert excess.max() > 0
    dih = geo.dihedral_angles(X)
    lens2 = np.zeros(len(X))
    from granpore.packing.contacts import lens_volume

    for e, (k, l) in enumerate(geo.EDGES):
        d = np.linalg.norm(X[:, k] - X[:, l], axis=1)
        lens2 += lens_volume(R[:, k], R[:, l], d) * dih[:, e] / (2 * np.pi)
    np.testing.assert_allclose(lens, lens2, rtol=1e-9, atol=1e-25)
    rp, info = geo.pore_radii(X, R)
    rp2, info2 = geo.apollonius_3d(X, R)
    np.testing.assert_allclose(rp, rp2, rtol=1e-8, atol=1e-16)
    assert info == info2
    A, fA, _, _ = face_pairs(tri.neighbours, tri.nshift)
    fv = FACE_VERTS[fA]
    tx = np.take_along_axis(X[A], fv[..., None], 1)
    tr = np.take_along_axis(R[A], fv, 1)
    rij, area, nfb = geo.throat_geometry(tx, tr)
    p2, _ = geo.to_plane(tx)
    rij2, inf2 = geo.apollonius_2d(p2, tr)
    np.testing.assert_allclose(rij, rij2, rtol=1e-8, atol=1e-16)
    np.testing.assert_allclose(area, geo.triangle_void_area(p2, tr), rtol=1e-8, atol=1e-20)
    assert nfb == inf2["fallback"]
    assert np.sum(rij == 0) > 0          # the test does exercise closed throats
