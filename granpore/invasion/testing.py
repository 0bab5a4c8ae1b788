"""Synthetic pore-unit networks for tests and benchmarks (no packing, no regular triangulation).

`delaunay_network` triangulates random points (scipy/Qhull Delaunay); every tetrahedron is a
unit, every shared facet a throat. Each point carries a sphere radius (0.3-0.45 of its nearest
neighbour distance); r_ij is the clearance of the facet centroid from the three spheres and
r_i that of the tetrahedron centroid from the four, so radii are geometry-correlated like a
real packing's (r_i mostly > r_ij, some closed throats). Volumes: tetrahedron volume minus a
crude solid share. Units whose centroid lies in the top / bottom `layer` of the box are the
air / water reservoirs. Good for algorithm tests and comparisons, not for physics.
"""

from __future__ import annotations

import numpy as np

from ..network.core import PoreNetwork


def delaunay_network(n_points: int = 300, *, seed: int = 0, size: float = 1e-3,
                     layer: float = 0.08, quantize: int | None = None,
                     msp: bool = True) -> PoreNetwork:
    """A tetrahedral network on `n_points` random points in a cube of edge `size` [m].

    quantize: round every radius to that many distinct values (creates exact ties).
    """
    from scipy.spatial import Delaunay, cKDTree

    rng = np.random.default_rng(seed)
    x = rng.random((n_points, 3)) * size
    tri = Delaunay(x)
    tets = np.sort(tri.simplices, axis=1).astype(np.int64)
    d, _ = cKDTree(x).query(x, k=2)
    rs = d[:, 1] * rng.uniform(0.3, 0.45, n_points)
    nb = tri.neighbors
    m = tets.shape[0]
    a = np.repeat(np.arange(m), 4)
    b = nb.ravel()
    keep = (b > a)
    ta, tb = a[keep], b[keep]
    face_local = np.tile(np.arange(4), m)[keep]
    # facet vertices: the tetrahedron's vertices without the one opposite the neighbour
    simp = tri.simplices[ta]
    mask = np.ones((ta.size, 4), dtype=bool)
    mask[np.arange(ta.size), face_local] = False
    fv = np.sort(simp[mask].reshape(-1, 3), axis=1).astype(np.int64)
    fc = x[fv].mean(axis=1)
    r_ij = np.min(np.linalg.norm(x[fv] - fc[:, None, :], axis=2) - rs[fv], axis=1)
    r_ij = np.clip(r_ij, 0.0, None)
    cc = x[tets].mean(axis=1)
    r_i = np.min(np.linalg.norm(x[tets] - cc[:, None, :], axis=2) - rs[tets], axis=1)
    r_i = np.maximum(r_i, 1e-3 * size)
    p0, p1, p2, p3 = (x[tets[:, k]] for k in range(4))
    vol = np.abs(np.einsum("ij,ij->i", p1 - p0, np.cross(p2 - p0, p3 - p0))) / 6.0
    vol = vol * rng.uniform(0.3, 0.6, m)
    msp_r = r_ij * rng.uniform(1.0, 1.3, r_ij.size) if msp else None
    if quantize:
        def q(v):
            hi = max(float(v.max()), 1e-30)
            return np.round(v / hi * quantize) / quantize * hi
        r_ij, r_i = q(r_ij), np.maximum(q(r_i), 1e-3 * size)
        if msp_r is not None:
            msp_r = q(msp_r)
    z = cc[:, 2] / size
    top = z > 1 - layer
    bottom = z < layer
    internal = ~top & ~bottom
    return PoreNetwork(
        pore_spheres=tets, pore_volume=vol, pore_internal=internal, pore_top=top,
        pore_bottom=bottom, throat_pores=np.stack([ta, tb], axis=1), throat_spheres=fv,
        throat_radius=r_ij, pore_radius=r_i, throat_radius_msp=msp_r, pore_centre=cc,
        throat_centre=fc, metadata={"synthetic": "delaunay", "seed": seed, "n_points": n_points})


def network_from_lists(throats, throat_radius, *, n_pores: int, top, bottom, internal=None,
                       volume=None, pore_radius=None, throat_radius_msp=None) -> PoreNetwork:
    """A hand-made network: throats [(i, j), ...] with radii [m]; top / bottom unit lists."""
    tp = np.asarray(throats, dtype=np.int64).reshape(-1, 2)
    t = tp.shape[0]
    topm = np.zeros(n_pores, dtype=bool)
    topm[list(top)] = True
    botm = np.zeros(n_pores, dtype=bool)
    botm[list(bottom)] = True
    if internal is None:
        intm = ~topm & ~botm
    else:
        intm = np.zeros(n_pores, dtype=bool)
        intm[list(internal)] = True
    vol = np.ones(n_pores) if volume is None else np.asarray(volume, dtype=float)
    return PoreNetwork(
        pore_spheres=np.zeros((n_pores, 4), dtype=np.int64), pore_volume=vol,
        pore_internal=intm, pore_top=topm, pore_bottom=botm, throat_pores=tp,
        throat_spheres=np.zeros((t, 3), dtype=np.int64),
        throat_radius=np.asarray(throat_radius, dtype=float),
        pore_radius=None if pore_radius is None else np.asarray(pore_radius, dtype=float),
        throat_radius_msp=None if throat_radius_msp is None
        else np.asarray(throat_radius_msp, dtype=float))
