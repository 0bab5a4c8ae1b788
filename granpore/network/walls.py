"""Walled (non-periodic) axes: wall units between the tetrahedra and the flat walls.

Method (equivalent to mirror images across each wall, done without building them): mirror
images never change a tetrahedron whose orthocentre is inside the box, so those are kept from
the triangulation of the real spheres (plus periodic images on periodic axes). In the mirrored
triangulation the rest of the box is filled by cells centred on the walls; their halves inside
the box are the wall units, with a wall as a fourth 'vertex', as in Yade's pore-unit code:
  prism  (p, q, r, W):     region between triangle pqr and its projection on wall W,
  edge   (p, q, W1, W2):   where two walls meet (p, q and their projections on both walls),
  corner (p, W1, W2, W3):  the box corner cuboid between sphere centre p and the corner.
A prism sits on every face of a kept tetrahedron whose dual power edge leaves the box through
a wall; prisms sharing (p, q, W) are neighbours, unmatched ones meet an edge unit, unmatched
edge faces a corner unit. In `pore_spheres` a wall is coded -1 - w with w = 2 axis + (0 lower,
1 upper). Geometry: each wall unit (convex) is fanned from its centroid into tetrahedra over
its boundary triangles, and the solid of every unit comes from the same exact per-tetrahedron
kernel as the interior units (volumes.py: every ball and lens meeting it, nothing handed
between units; solid beyond a wall lies in no unit, i.e. outside the box); throat
circles tangent to two circles and the wall line (or one circle and two lines, closed form);
inscribed spheres tangent to the spheres and the walls (same light-cone solver). Units on the
z walls are the reservoirs (bottom water, top air); units on lateral walls are boundary units
(not counted in saturation; lateral walls are no-flow: they have no throat).
MS-P radius of a throat with a wall: r_ij / 2 (same entry pressure as the inscribed circle).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..packing.core import Packing
from . import geometry as geo
from . import volumes as vol
from .assembly import (
    FACE_VERTS,
    base_metadata,
    check_saturation_region,
    face_pairs,
    final_roles,
    piece_voids,
    timed,
)
from .core import NetworkError, PoreNetwork
from .triangulation import Triangulation, regular_triangulation

# triangle templates into each unit type's point list, with the face label (omitted vertex
# index, or -1 for a wall face)
_PRISM = ([(0, 1, 2), (1, 2, 5), (1, 5, 4), (0, 2, 5), (0, 5, 3), (0, 1, 4), (0, 4, 3),
           (3, 4, 5)], [3, 0, 0, 1, 1, 2, 2, -1])
_EDGE = ([(0, 1, 5), (0, 5, 4), (0, 1, 3), (0, 3, 2), (1, 3, 7), (1, 7, 5), (0, 2, 6),
          (0, 6, 4), (2, 3, 7), (2, 7, 6), (4, 5, 7), (4, 7, 6)],
         [2, 2, 3, 3, 0, 0, 1, 1, -1, -1, -1, -1])
_CORNER = ([(0, 1, 4), (0, 4, 2), (0, 1, 5), (0, 5, 3), (0, 2, 6), (0, 6, 3), (1, 4, 7),
            (1, 7, 5), (2, 4, 7), (2, 7, 6), (3, 5, 7), (3, 7, 6)],
           [3, 3, 2, 2, 1, 1, -1, -1, -1, -1, -1, -1])


def _wall_plane(pk: Packing, w: np.ndarray):
    """Inward unit normal and a point's coordinate for wall codes w (0..5)."""
    axis = w // 2
    upper = w % 2 == 1
    n = np.zeros((len(w), 3))
    n[np.arange(len(w)), axis] = np.where(upper, -1.0, 1.0)
    off = np.where(upper, pk.upper[axis], pk.lower[axis])
    return n, axis, off


def _project(x: np.ndarray, walls: list[np.ndarray], pk: Packing) -> np.ndarray:
    y = x.copy()
    for w in walls:
        axis = w // 2
        val = np.where(w % 2 == 1, pk.upper[axis], pk.lower[axis])
        y[np.arange(len(y)), axis] = val
    return y


def _dist_to_wall(x, w, pk):
    n, axis, off = _wall_plane(pk, w)
    return np.abs(x[np.arange(len(x)), axis] - off)


def _match(keys: np.ndarray):
    """Group identical rows: returns (pairs (K,2), singles (S,)) of row indices."""
    if len(keys) == 0:
        return np.empty((0, 2), np.int64), np.empty(0, np.int64)
    o = np.lexsort(keys.T[::-1])
    K = keys[o]
    same = np.all(K[1:] == K[:-1], axis=1)
    starts = np.flatnonzero(np.concatenate([[True], ~same]))
    sizes = np.diff(np.concatenate([starts, [len(o)]]))
    if np.any(sizes > 2):
        raise NetworkError("inconsistent wall units: a face shared by more than two units")
    pairs = np.column_stack([o[starts[sizes == 2]], o[starts[sizes == 2] + 1]])
    return pairs, o[starts[sizes == 1]]


@dataclass
class _WallUnits:
    """All units of a walled build: M tetrahedra, then P prisms, E edge units, C corner
    units (unit index ranges in that order). ids (U,4) sphere ids (wall -1 - w), sh (U,4,3)
    image shifts, nb/nsh the neighbour table, groups the wall units' geometry:
    (units, points (G,V,3), triangle template, sphere slots, wall codes)."""

    M: int
    P: int = 0
    E: int = 0
    C: int = 0
    ids: np.ndarray | None = None
    sh: np.ndarray | None = None
    nb: np.ndarray | None = None
    nsh: np.ndarray | None = None
    groups: list = field(default_factory=list)

    @property
    def U(self) -> int:
        return self.M + self.P + self.E + self.C


def _two_sphere_keys(rank, ids, shs, extra):
    """Canonical key (rank a, rank b, shift b - shift a, extra) of two-sphere faces (lower
    rank first), with the first sphere and its shift."""
    ra = rank[ids]
    sw = ra[:, 0] > ra[:, 1]
    a_ = np.where(sw, ids[:, 1], ids[:, 0])
    b_ = np.where(sw, ids[:, 0], ids[:, 1])
    sa = np.where(sw[:, None], shs[:, 1], shs[:, 0]).astype(np.int64)
    sb = np.where(sw[:, None], shs[:, 0], shs[:, 1]).astype(np.int64)
    return np.column_stack([rank[a_], rank[b_], sb - sa, extra]), a_, sa


def _prisms(tri: Triangulation, X: np.ndarray):
    """A prism on every boundary face of a kept tetrahedron: (tet, face, sphere ids (P,3),
    shifts (P,3,3), vertices (P,3,3), wall code (P,)); the wall is the first one the dual
    power edge (from the orthocentre along the outward face normal) meets."""
    pk = tri.packing
    tb, fb = np.nonzero(tri.neighbours < 0)
    fv = FACE_VERTS[fb]
    pid = np.take_along_axis(tri.tets[tb], fv, 1)
    psh = np.take_along_axis(tri.shifts[tb], fv[..., None], 1)
    px = np.take_along_axis(X[tb], fv[..., None], 1)
    opp = X[tb, fb]
    nrm = np.cross(px[:, 1] - px[:, 0], px[:, 2] - px[:, 0])
    nrm *= np.where(np.einsum("ij,ij->i", nrm, opp - px[:, 0]) > 0, -1.0, 1.0)[:, None]
    c = tri.orthocentre[tb]
    tmin = np.full(len(tb), np.inf)
    wcode = np.full(len(tb), -1)
    for a in range(3):
        if pk.periodic[a]:
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            tu = np.where(nrm[:, a] > 0, (pk.upper[a] - c[:, a]) / nrm[:, a],
                          np.where(nrm[:, a] < 0, (pk.lower[a] - c[:, a]) / nrm[:, a], np.inf))
        better = tu < tmin
        tmin = np.where(better, tu, tmin)
        wcode = np.where(better, 2 * a + (nrm[:, a] > 0), wcode)
    if np.any(wcode < 0):
        raise NetworkError("a boundary face of the triangulation meets no wall")
    return tb, fb, pid, psh, px, wcode


def _prism_faces(prism_units, pid, psh, wcode):
    """The three side faces of every prism (face k omits sphere k: the other two + W):
    (unit, face, sphere ids (F,2), shifts (F,2,3), wall (F,))."""
    P = len(prism_units)
    rows_u, rows_f, rows_ids, rows_sh, rows_w = [], [], [], [], []
    for k in range(3):
        o = [i for i in range(3) if i != k]
        rows_u.append(prism_units)
        rows_f.append(np.full(P, k))
        rows_ids.append(pid[:, o])
        rows_sh.append(psh[:, o])
        rows_w.append(wcode)
    return (np.concatenate(rows_u), np.concatenate(rows_f), np.concatenate(rows_ids),
            np.concatenate(rows_sh), np.concatenate(rows_w))


def _edge_units(rank, wu, fu, ff, fids, fsh, fw, ksa, singles, links):
    """Edge units (a, b, W1, W2) where two unmatched prism faces on two walls meet; links
    to the two prisms appended to `links`. Returns the edge units' open faces (unit, face,
    sphere id, shift, walls) that corner units or other edge units close."""
    sk, _, _ = _two_sphere_keys(rank, fids[singles], fsh[singles],
                                np.zeros((len(singles), 1), int))
    epairs, eleft = _match(sk[:, :5])
    if len(eleft):
        raise NetworkError("inconsistent wall units: unmatched prism face (box too small?)")
    E = len(epairs)
    e1, e2 = singles[epairs[:, 0]], singles[epairs[:, 1]]
    edge_units = wu.M + wu.P + np.arange(E)
    # edge unit vertices: (a, b, W1, W2) with a, b in the frame of the first prism face
    eids = fids[e1]
    esh = fsh[e1]
    ew1, ew2 = fw[e1], fw[e2]
    if np.any(ew1 // 2 == ew2 // 2):
        raise NetworkError("box too small: a pore unit touches two opposite walls")
    # face omitting W1 (index 2) is (a, b, W2) -> the prism of e2; omitting W2 -> prism of e1
    links.append((edge_units, np.full(E, 3), fu[e1], ff[e1], np.zeros((E, 3), np.int64)))
    tr2 = ksa[e2] - ksa[e1]
    links.append((edge_units, np.full(E, 2), fu[e2], ff[e2], tr2))
    wu.E = E
    wu.ids[edge_units, :2], wu.sh[edge_units, :2] = eids, esh
    wu.ids[edge_units, 2], wu.ids[edge_units, 3] = -1 - ew1, -1 - ew2
    # faces omitting a (0) -> (b, W1, W2) and omitting b (1) -> (a, W1, W2)
    wlo, whi = np.minimum(ew1, ew2), np.maximum(ew1, ew2)
    cu, cf, cid, csh, cw = [], [], [], [], []
    for k in range(2):
        cu.append(edge_units)
        cf.append(np.full(E, k))
        cid.append(eids[:, 1 - k])
        csh.append(esh[:, 1 - k])
        cw.append(np.column_stack([wlo, whi]))
    cu, cf = np.concatenate(cu), np.concatenate(cf)
    cid, csh, cw = np.concatenate(cid), np.concatenate(csh).astype(np.int64), np.concatenate(cw)
    ckeys = np.column_stack([rank[cid], cw])
    cpairs, cleft = _match(ckeys)
    links.append((cu[cpairs[:, 0]], cf[cpairs[:, 0]], cu[cpairs[:, 1]], cf[cpairs[:, 1]],
                  csh[cpairs[:, 1]] - csh[cpairs[:, 0]]))
    return edge_units, (eids, esh, ew1, ew2), (cu, cf, cid, csh, cw, cleft)


def _corner_units(rank, wu, open_faces, links):
    """Corner units (p, W1, W2, W3): three unmatched edge faces of one sphere image close a
    box corner; links appended to `links`. Returns (units, sphere id, shift, walls (C,3))."""
    cu, cf, cid, csh, cw, cleft = open_faces
    kc = np.column_stack([rank[cid[cleft]], csh[cleft]])
    o = np.lexsort(kc.T[::-1])
    kco = kc[o]
    newgrp = np.concatenate([[True], np.any(kco[1:] != kco[:-1], axis=1)])[:len(kco)]
    gid = np.cumsum(newgrp) - 1
    C = int(gid.max() + 1) if len(gid) else 0
    corner_units = wu.M + wu.P + wu.E + np.arange(C)
    cl = cleft[o]
    if C and np.any(np.bincount(gid, minlength=C) != 3):
        raise NetworkError("inconsistent wall units at a box corner")
    corner_id = np.zeros(C, np.int64)
    corner_sh = np.zeros((C, 3), np.int64)
    corner_w = np.zeros((C, 3), np.int64)
    if C:
        corner_id[gid] = cid[cl]
        corner_sh[gid] = csh[cl]
        allw = cw[cl]
        wsets = np.zeros((C, 6), bool)
        wsets[gid, allw[:, 0]] = True
        wsets[gid, allw[:, 1]] = True
        corner_w = np.stack([np.flatnonzero(row) for row in wsets])
        # face of the corner omitting wall k (index 1 + k) is (p, other two walls)
        for j, e in enumerate(cl):
            pair = cw[e]
            miss = [k for k in range(3) if corner_w[gid[j], k] not in pair][0]
            links.append((np.array([corner_units[gid[j]]]), np.array([1 + miss]),
                          np.array([cu[e]]), np.array([cf[e]]),
                          (csh[e] - corner_sh[gid[j]])[None]))
    wu.C = C
    return corner_units, corner_id, corner_sh, corner_w


def _neighbour_table(tri, wu, tb, fb, prism_units, links):
    """nb (U,4), nsh (U,4,3): the triangulation's table, prisms on the boundary faces and
    every link (unit, face, unit, face, translation) both ways."""
    U, M = wu.U, wu.M
    nb = np.full((U, 4), -1, np.int64)
    nsh = np.zeros((U, 4, 3), np.int8)
    nb[:M] = tri.neighbours
    nsh[:M] = tri.nshift
    nb[tb, fb] = prism_units
    nb[prism_units, 3] = tb
    for (ua, fa, ub, fb_, t) in links:
        nb[ua, fa] = ub
        nb[ub, fb_] = ua
        nsh[ua, fa] = t
        nsh[ub, fb_] = -t
    wu.nb, wu.nsh = nb, nsh


def _wall_units(tri: Triangulation, X: np.ndarray) -> _WallUnits:
    """Prisms, edge and corner units between the kept tetrahedra and the walls, with their
    vertices (ids, shifts), the neighbour table and their geometry groups."""
    pk, rank, M = tri.packing, tri.rank, len(tri.tets)
    tb, fb, pid, psh, px, wcode = _prisms(tri, X)
    P = len(tb)
    wu = _WallUnits(M=M, P=P)
    prism_units = M + np.arange(P)
    fu, ff, fids, fsh, fw = _prism_faces(prism_units, pid, psh, wcode)
    keys, _, ksa = _two_sphere_keys(rank, fids, fsh, fw[:, None])
    pairs, singles = _match(keys)
    # faces (unit, face, unit, face, translation) collected here
    links = [(fu[pairs[:, 0]], ff[pairs[:, 0]], fu[pairs[:, 1]], ff[pairs[:, 1]],
              ksa[pairs[:, 1]] - ksa[pairs[:, 0]])]
    nmax = M + P + 2 * len(singles) + 1          # upper bound of U for the vertex tables
    wu.ids = np.full((nmax, 4), -1, np.int64)
    wu.sh = np.zeros((nmax, 4, 3), np.int8)
    wu.ids[:M], wu.sh[:M] = tri.tets, tri.shifts
    wu.ids[M:M + P, :3], wu.sh[M:M + P, :3] = pid, psh
    wu.ids[M:M + P, 3] = -1 - wcode
    edge_units, edges, open_faces = _edge_units(rank, wu, fu, ff, fids, fsh, fw, ksa, singles,
                                                links)
    corner_units, corner_id, corner_sh, corner_w = _corner_units(rank, wu, open_faces, links)
    if wu.C:
        wu.ids[corner_units, 0] = corner_id
        wu.sh[corner_units, 0] = corner_sh
        wu.ids[corner_units, 1:] = -1 - corner_w
    wu.ids, wu.sh = wu.ids[:wu.U].copy(), wu.sh[:wu.U].copy()
    _neighbour_table(tri, wu, tb, fb, prism_units, links)
    wu.groups = _geometry_groups(pk, wu, prism_units, px, wcode, edge_units, edges,
                                 corner_units, corner_id, corner_sh, corner_w)
    return wu


def _geometry_groups(pk, wu, prism_units, px, wcode, edge_units, edges, corner_units,
                     corner_id, corner_sh, corner_w):
    """Points of every wall unit (sphere centres and their projections on the walls), with
    the unit type's triangle template and which points are spheres."""
    x, L = pk.positions, pk.lengths
    pos = lambda i, s: x[i] + s * L  # noqa: E731
    groups = []
    if wu.P:
        pts = np.stack([px[:, 0], px[:, 1], px[:, 2]] + [_project(px[:, k], [wcode], pk)
                                                         for k in range(3)], 1)
        groups.append((prism_units, pts, _PRISM, [0, 1, 2], [wu.ids[prism_units, 3]]))
    if wu.E:
        eids, esh, ew1, ew2 = edges
        a, b = pos(eids[:, 0], esh[:, 0]), pos(eids[:, 1], esh[:, 1])
        pts = np.stack([a, b, _project(a, [ew1], pk), _project(b, [ew1], pk),
                        _project(a, [ew2], pk), _project(b, [ew2], pk),
                        _project(a, [ew1, ew2], pk), _project(b, [ew1, ew2], pk)], 1)
        groups.append((edge_units, pts, _EDGE, [0, 1], None))
    if wu.C:
        p0 = pos(corner_id, corner_sh)
        w1, w2, w3 = corner_w[:, 0], corner_w[:, 1], corner_w[:, 2]
        pts = np.stack([p0, _project(p0, [w1], pk), _project(p0, [w2], pk),
                        _project(p0, [w3], pk), _project(p0, [w1, w2], pk),
                        _project(p0, [w1, w3], pk), _project(p0, [w2, w3], pk),
                        _project(p0, [w1, w2, w3], pk)], 1)
        groups.append((corner_units, pts, _CORNER, [0], None))
    return groups


def _unit_voids(tri: Triangulation, X: np.ndarray, R: np.ndarray, wu: _WallUnits):
    """Void [m^3] of every unit and the volume info: the kept tetrahedra themselves and each
    wall unit fanned from its centroid over its boundary triangles (convex regions), all
    through one exact solid kernel."""
    M = wu.M
    pieces = [X]
    owner = [np.arange(M)]
    for units, pts, (tris, _), _, _ in wu.groups:
        tris = np.array(tris)
        o_ = pts.mean(1)
        T = pts[:, tris]                                        # (G, K, 3, 3)
        G, Kt = T.shape[:2]
        pieces.append(np.concatenate([np.broadcast_to(o_[:, None, None, :], (G, Kt, 1, 3)), T],
                                     axis=2).reshape(G * Kt, 4, 3))
        owner.append(np.repeat(units, Kt))
    Xp = np.ascontiguousarray(np.concatenate(pieces))
    owner = np.concatenate(owner)
    nW = len(Xp) - M
    vid = np.concatenate([tri.tets, np.full((nW, 4), -1, np.int64)])
    vsh = np.concatenate([tri.shifts, np.zeros((nW, 4, 3), np.int8)])      # int8, as tri
    VR = np.concatenate([R, np.zeros((nW, 4))])
    void, vt_u, corr_u, vinfo = piece_voids(tri.packing, tri.hidden, Xp, vid, vsh, VR, owner,
                                            wu.U)
    return vol.check_void(void, vt_u, corr_u, vinfo), vinfo


def _sorted_by_walls(tids, tshf, sel):
    """Vertices of the throats sel with the spheres first (walls last)."""
    o_ = np.argsort(tids[sel] < 0, axis=1, kind="stable")
    return np.take_along_axis(tids[sel], o_, 1), np.take_along_axis(tshf[sel], o_[..., None], 1)


def _sphere_two_walls(pk, ii, ss):
    """Throat between one sphere and two walls: the circle in the corner tangent to the
    sphere's cross-section and both wall lines, and the void area of the corner rectangle."""
    x, L, rad = pk.positions, pk.lengths, pk.radii
    a_ = x[ii[:, 0]] + ss[:, 0] * L
    da = _dist_to_wall(a_, -1 - ii[:, 1], pk)
    db = _dist_to_wall(a_, -1 - ii[:, 2], pk)
    rr = rad[ii[:, 0]]
    sm = da + db + rr
    q = da * da + db * db - rr * rr
    r = np.where(q > 0, sm - np.sqrt(np.maximum(sm * sm - q, 0.0)), 0.0)
    rect = np.stack([np.zeros_like(da), -da, -da, np.zeros_like(da)], 1)
    rect = np.stack([rect, np.stack([np.zeros_like(db), np.zeros_like(db), -db, -db],
                                    1)], -1)
    ar, _ = geo.disc_polygon(rect, rr)
    return r, np.maximum(da * db - ar, 0.0), a_


def _wall_throats(pk: Packing, wu: _WallUnits, msp: bool, receding_angle_deg: float = 0.0):
    """Throats of all units (faces shared by two units), by the number of walls in the face:
    three spheres (the interior solver), two spheres + wall, one sphere + two walls.
    Returns A, B, sphere ids (T,3), r_ij, void area, centre, MS-P radius (or None; a face
    with a wall takes r_ij / 2, over cos(theta_r) at a receding angle theta_r)."""
    x, rad, L = pk.positions, pk.radii, pk.lengths
    A, fA, B, _ = face_pairs(wu.nb, wu.nsh)
    fvA = FACE_VERTS[fA]
    tids = wu.ids[A[:, None], fvA]
    tshf = wu.sh[A[:, None], fvA]
    nwall = (tids < 0).sum(1)
    rij = np.zeros(len(A))
    tarea = np.zeros(len(A))
    tcen = np.zeros((len(A), 3))
    s0 = np.flatnonzero(nwall == 0)
    if s0.size:
        txx = x[tids[s0]] + tshf[s0] * L
        rij[s0], tarea[s0], _ = geo.throat_geometry(txx, rad[tids[s0]])
        tcen[s0] = txx.mean(1)
    s1 = np.flatnonzero(nwall == 1)
    if s1.size:
        ii, ss = _sorted_by_walls(tids, tshf, s1)
        w = -1 - ii[:, 2]
        a_, b_ = x[ii[:, 0]] + ss[:, 0] * L, x[ii[:, 1]] + ss[:, 1] * L
        rij[s1], tarea[s1] = _circle_two_spheres_wall(a_, b_, rad[ii[:, 0]], rad[ii[:, 1]],
                                                      w, pk)
        tcen[s1] = 0.5 * (a_ + b_)
    s2 = np.flatnonzero(nwall == 2)
    if s2.size:
        rij[s2], tarea[s2], tcen[s2] = _sphere_two_walls(pk, *_sorted_by_walls(tids, tshf, s2))
    rmsp = None
    if msp:
        rmsp = rij / 2.0
        if receding_angle_deg != 0:
            rmsp = rmsp / np.cos(np.radians(receding_angle_deg))
        if s0.size:
            txx = x[tids[s0]] + tshf[s0] * L
            p2, _ = geo.to_plane(txx)
            rmsp[s0] = geo.msp_radius(p2, rad[tids[s0]], rij[s0],
                                      contact_angle_deg=receding_angle_deg)
    ordr = np.lexsort((B, A))
    return (A[ordr], B[ordr], tids[ordr], rij[ordr], tarea[ordr], tcen[ordr],
            rmsp[ordr] if rmsp is not None else None)


def _reservoirs(pk: Packing, ids: np.ndarray):
    """bottom, top, lateral masks of the units from their wall vertices (z walls are the
    reservoirs; lateral walls make boundary units)."""
    U = len(ids)
    wallmask = ids < 0
    wc = np.where(wallmask, -1 - ids, -1)
    bottom = np.any(wc == 4, axis=1) if not pk.periodic[2] else np.zeros(U, bool)
    top = np.any(wc == 5, axis=1) if not pk.periodic[2] else np.zeros(U, bool)
    if np.any(bottom & top):
        raise NetworkError("box too small along z: a unit touches both reservoir walls")
    lateral = np.any(wallmask, axis=1) & ~bottom & ~top
    return bottom, top, lateral


def build_walled(packing: Packing, *, pore_radius: bool = True, msp: bool = False,
                 saturation_region: str = "internal",
                 receding_angle_deg: float = 0.0) -> PoreNetwork:
    """Network of a packing with walls on its non-periodic axes (see module docstring);
    the arguments and the result are those of `build.build_network`."""
    check_saturation_region(saturation_region)
    if packing.periodic[2] and not (packing.periodic[0] and packing.periodic[1]):
        raise NetworkError("periodic: z periodic with lateral walls is not supported; "
                           "use walls on z (reservoir faces) or a fully periodic box")
    t_all = time.perf_counter()
    times: dict[str, float] = {}
    with timed(times, "triangulation"):
        tri = regular_triangulation(packing)
    pk = tri.packing
    with timed(times, "wall_units"):
        X = tri.vertices()
        wu = _wall_units(tri, X)
    M, U = wu.M, wu.U
    with timed(times, "volumes"):
        R = pk.radii[tri.tets]
        void, vinfo = _unit_voids(tri, X, R, wu)
    with timed(times, "throats"):
        A, B, tids, rij, tarea, tcen, rmsp = _wall_throats(pk, wu, msp, receding_angle_deg)
    with timed(times, "pore_radius"):
        rpore = None
        if pore_radius:
            rpore = np.zeros(U)
            rpore[:M], _ = geo.pore_radii(X, R)
            for units, pts, _, sph, _ in wu.groups:
                rpore[units] = _wall_pore_radius(units, pts, sph, wu.ids, pk.radii, pk)
    with timed(times, "flags"):
        bottom, top, lateral = _reservoirs(pk, wu.ids)
        internal, isolated = final_roles(~(bottom | top | lateral), wu.ids, pk.n,
                                         saturation_region, A, B, rij > 0, bottom | top)
        centre = np.zeros((U, 3))
        centre[:M] = X.mean(1)
        for units, pts, _, _, _ in wu.groups:
            centre[units] = pts.mean(1)
    meta = base_metadata(tri, times, t_all, porosity_network=float(void.sum()) / pk.volume,
                         saturation_region=saturation_region, volume_info=vinfo)
    meta.update({
        "n_units": int(U), "n_tetrahedra": int(M), "n_wall_units": int(U - M),
        "n_prisms": int(wu.P), "n_edge_units": int(wu.E), "n_corner_units": int(wu.C),
        "n_throats": int(len(A)),
        "n_boundary_units": int((~internal & (bottom | top | lateral)).sum()),
        "n_bottom_units": int(bottom.sum()), "n_top_units": int(top.sum()),
        "n_lateral_wall_units": int(lateral.sum()),
        "n_internal_units": int(internal.sum()), "n_isolated_units": int(isolated.sum()),
        "n_zero_volume_units": int(np.sum(void <= 0)),
        "n_closed_throats": int(np.sum(rij <= 0)),
        "wall_code": "pore_spheres < 0 is a wall: -1 - (2*axis + (0 lower, 1 upper))",
    })
    return PoreNetwork(
        pore_spheres=wu.ids, pore_volume=void, pore_internal=internal, pore_top=top,
        pore_bottom=bottom, throat_pores=np.column_stack([A, B]), throat_spheres=tids,
        throat_radius=rij, pore_radius=rpore, throat_radius_msp=rmsp, pore_isolated=isolated,
        pore_centre=centre, throat_centre=tcen, throat_area=tarea, metadata=meta,
        pore_shift=wu.sh, hidden_spheres=tri.hidden.copy())


def _circle_two_spheres_wall(a, b, ra, rb, w, pk):
    """Circle in the plane through a, b normal to wall w, tangent to both great circles and
    to the wall line; 0 if none exists. Also an estimate of the facet's void area."""
    n, axis, off = _wall_plane(pk, w)
    za = np.abs(a[np.arange(len(a)), axis] - off)
    zb = np.abs(b[np.arange(len(b)), axis] - off)
    d = b - a
    dt = d - np.einsum("ij,ij->i", d, n)[:, None] * n
    tq = geo._norm(dt)
    # 2-D: a = (0, za), b = (tq, zb), wall z = 0; unknowns y relative to a, rho
    ell = np.maximum(ra + rb, 1e-300)
    rows = np.zeros((len(a), 2, 3))
    rows[:, 0] = np.column_stack([2 * tq, 2 * (zb - za), 2 * (rb - ra)])
    rows[:, 1] = np.column_stack([np.zeros_like(tq), ell, -ell])       # y_z - rho = -za
    beta = np.column_stack([tq * tq + (zb - za) ** 2 - rb * rb + ra * ra, -ell * za])
    y, rho = geo.light_cone_roots(rows, beta, ra)
    t = y[..., 0]
    score = np.maximum(np.maximum(-t, t - tq[:, None]), 0.0) / np.maximum(tq, 1e-300)[:, None]
    valid = np.isfinite(rho) & (rho > 0)
    score = np.where(valid, score, np.inf)
    j = np.argmin(score, 1)
    i = np.arange(len(a))
    r = np.where(np.isfinite(score[i, j]), rho[i, j], 0.0)
    # void area of the trapezoid (0,0)-(tq,0)-(tq,zb)-(0,za) minus the two half-discs parts
    quad = 0.5 * tq * (za + zb)
    poly_a = np.stack([np.stack([np.zeros_like(tq), -za], -1), np.stack([tq, -za], -1),
                       np.stack([tq, zb - za], -1), np.stack([np.zeros_like(tq),
                                                              np.zeros_like(tq)], -1)], 1)
    poly_b = poly_a - np.stack([tq, zb - za], -1)[:, None, :]
    sa, _ = geo.disc_polygon(poly_a, ra)
    sb, _ = geo.disc_polygon(poly_b, rb)
    area = np.maximum(quad - sa - sb + 0.5 * geo.lens_area(ra, rb, geo._norm(d)), 0.0)
    return r, area


def _wall_pore_radius(units, pts, sph, ids, rad, pk):
    """Sphere tangent to the unit's spheres and walls (light-cone solver), root nearest the
    region centroid with rho > 0."""
    G = len(units)
    c0 = pts[:, 0]
    r0 = rad[ids[units, 0]]
    rows, beta = [], []
    for k in sph[1:]:
        dk = pts[:, k] - c0
        rk = rad[ids[units, k]]
        rows.append(np.column_stack([2 * dk, 2 * (rk - r0)]))
        beta.append(np.einsum("ij,ij->i", dk, dk) - rk * rk + r0 * r0)
    ell = float(rad.mean())
    for k in range(len(sph), 4):
        w = -1 - ids[units, k]
        n, axis, off = _wall_plane(pk, w)
        dist = np.abs(c0[np.arange(G), axis] - off)
        rows.append(np.column_stack([ell * n, -ell * np.ones(G)]))
        beta.append(-ell * dist)
    A = np.stack(rows, 1)
    bb = np.stack(beta, 1)
    y, rho = geo.light_cone_roots(A, bb, r0)
    cen = c0[:, None, :] + y
    target = pts.mean(1)
    dist = geo._norm(cen - target[:, None, :])
    valid = np.isfinite(rho) & (rho > 0)
    dist = np.where(valid, dist, np.inf)
    j = np.argmin(dist, 1)
    i = np.arange(G)
    return np.where(np.isfinite(dist[i, j]), rho[i, j], 0.0)
