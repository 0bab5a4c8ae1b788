"""Naive oracle of cooperative primary imbibition (`cooperative` rules), for tests only.

WORK IN PROGRESS -- the first piece of the engine of `granpore.invasion.cooperative`: this
module is the slow, plain reference the fast engine will be checked against; the fast engine
itself does not exist yet, and nothing outside the tests uses this module.

After every event every threshold is recomputed from the state and both phases are
re-labelled (scipy connected components). Event protocol exactly as
`invasion.reference.naive` (imbibition): take the largest threshold p among eligible events,
apply every event at exactly p round by round (eligibility of the air frozen at the start
of the event), record (running minimum of p, S). With no mechanism switched on the thresholds
are today's and the result equals `reference.naive(network, "imbibition")` bit for bit.

Events (kappa = Pc / gamma [1/m], geometry from `ring_geometry` at contact angle theta [rad]):
  unit u (air, its air reaching the top reservoir) fills at the largest of
    body  the preset's threshold through any throat whose other side is water (a water
          unit connected to the bottom reservoir, or a filled throat);
    "c"   kappa_c(u, f, k) for a water face f and a vertex k of f whose ring edge (k, l) is
          wet (an edge of a water unit or of a filled throat);
    "b"   kappa_b(u, e) where both faces of u through edge e are water faces;
  throat t (open, not filled, both units air) fills ("d", snap-off) at the largest corner
    kappa_d whose two face edges are wet. A filled throat is closed to air and is a water
    face for both its units.
Ring water is not counted in S here (the spec's switch; not built).
"""

from __future__ import annotations

import numpy as np

from ..network.core import PoreNetwork
from . import ring_geometry as rg
from .conventions import get_convention
from .reference import _thresholds

MECHANISMS = ("b", "c", "d")


def unit_edge_ids(network: PoreNetwork) -> np.ndarray:
    """(M, 6) global id of each unit edge (EDGES order): the sphere pair and its relative
    periodic shift (wall vertices give ids of their own, never shared with spheres)."""
    ids = network.pore_spheres
    sh = network.require("pore_shift").astype(np.int64)
    keys = {}
    out = np.empty((network.n_pores, 6), np.int64)
    for e, (a, b) in enumerate(rg.EDGES):
        i, j = ids[:, a], ids[:, b]
        rel = sh[:, b] - sh[:, a]
        for u in range(network.n_pores):
            if i[u] < j[u] or (i[u] == j[u] and tuple(rel[u]) > (0, 0, 0)):
                k = (int(i[u]), int(j[u]), *map(int, rel[u]))
            else:
                k = (int(j[u]), int(i[u]), *map(int, -rel[u]))
            out[u, e] = keys.setdefault(k, len(keys))
    return out


def _air_connected(network, air, open_t):
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = network.n_pores
    a, b = network.throat_pores.T
    keep = open_t & air[a] & air[b]
    g = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    good = np.unique(lab[network.pore_top & air])
    return air & np.isin(lab, good)


def naive_cooperative_imbibition(network: PoreNetwork, packing, *, theta: float = 0.0,
                                 mechanisms=(), preset="paper", gamma: float = 0.072) -> dict:
    """Primary imbibition (from the bottom reservoir only) with the cooperative mechanisms
    named in `mechanisms` (subset of MECHANISMS). Returns pc [Pa], saturation (points in event
    order), water (M,) final, throat_filled (T,), trapped_air (M,)."""
    mech = set(mechanisms)
    if not mech <= set(MECHANISMS):
        raise ValueError(f"mechanisms: {sorted(mech)!r}, allowed a subset of {MECHANISMS}")
    m, T = network.n_pores, network.n_throats
    tp = network.throat_pores
    top, bottom = network.pore_top, network.pore_bottom
    vol, intl = network.pore_volume, network.pore_internal
    vint = vol[intl].sum()
    src, dst, thr = _thresholds(network, get_convention(preset), "imbibition")
    tt = np.concatenate([np.flatnonzero(network.throat_radius > 0)] * 2)
    open_t = network.throat_radius > 0
    if mech:
        X, R, _ = rg.unit_spheres(network, packing)
        tf = rg.throat_faces(network)
        eid = unit_edge_ids(network)
        kc = rg.meniscus_ring_curvature(X, R, theta) if "c" in mech else None
        kb = rg.meniscus_meniscus_curvature(X, R, theta) if "b" in mech else None
        kd = rg.ring_merger_curvature(X, R, theta) if "d" in mech else None
        face_edge = np.array([[rg.EDGE_INDEX[frozenset((f_[i], f_[j]))]
                               for i, j in ((0, 1), (0, 2), (1, 2))] for f_ in rg.FACES])
    water = bottom.copy()
    filled = np.zeros(T, bool)

    def wet_edges(conn):
        w = np.zeros(int(eid.max()) + 1, bool)
        w[eid[conn].ravel()] = True
        for t in np.flatnonzero(filled):
            u, f = tp[t, 0], tf[t, 0]
            if f >= 0:
                w[eid[u, face_edge[f]]] = True
        return w

    def unit_candidates(conn):
        """(units, values): every threshold some unit has from the current state."""
        us, vs = [], []
        for k in range(src.size):            # body through throats from water / filled
            if conn[src[k]] or filled[tt[k]]:
                us.append(dst[k])
                vs.append(thr[k])
        if mech:
            wface = np.zeros((m, 4), bool)   # face f of unit u has water behind it
            for t in range(T):
                for side in range(2):
                    u, v = tp[t, side], tp[t, 1 - side]
                    if (conn[v] or filled[t]) and tf[t, side] >= 0:
                        wface[u, tf[t, side]] = True
            w = wet_edges(conn)
            for u in range(m):
                for f, face in enumerate(rg.FACES):
                    if kc is None or not wface[u, f]:
                        continue
                    for mm, k in enumerate(face):
                        e = rg.EDGE_INDEX[frozenset((k, f))]
                        if w[eid[u, e]] and np.isfinite(kc[u, f, mm]):
                            us.append(u)
                            vs.append(kc[u, f, mm])
                if kb is not None:
                    for e, (i, j) in enumerate(rg.EDGES):
                        f, g = [x for x in range(4) if x not in (i, j)]
                        if wface[u, f] and wface[u, g] and np.isfinite(kb[u, e]):
                            us.append(u)
                            vs.append(kb[u, e])
        return np.array(us, np.int64), np.array(vs, float)

    def throat_candidates(conn, air):
        ts, vs = [], []
        if not mech or kd is None:
            return np.array(ts, np.int64), np.array(vs, float)
        w = wet_edges(conn)
        for t in range(T):
            a, b = tp[t]
            u, f = a, tf[t, 0]
            if filled[t] or not open_t[t] or not (air[a] and air[b]) or f < 0:
                continue
            face = rg.FACES[f]
            for mm, c in enumerate(face):
                o1, o2 = [x for x in face if x != c]
                e1 = rg.EDGE_INDEX[frozenset((c, o1))]
                e2 = rg.EDGE_INDEX[frozenset((c, o2))]
                if w[eid[u, e1]] and w[eid[u, e2]] and np.isfinite(kd[u, f, mm]):
                    ts.append(t)
                    vs.append(kd[u, f, mm])
        return np.array(ts, np.int64), np.array(vs, float)

    pcs, ss = [], []
    run = np.inf
    while True:
        air = ~water
        eligible = _air_connected(network, air, open_t & ~filled) & ~top
        cu, vu = unit_candidates(water)                  # primary imbibition: all connected
        keep = eligible[cu]
        cu, vu = cu[keep], vu[keep]
        ct, vt = throat_candidates(water, air)
        p = max(vu.max(initial=-np.inf), vt.max(initial=-np.inf))
        if not (p > 0):
            break
        hit = np.zeros(m, bool)
        while True:                                      # closure at exactly p
            cu, vu = unit_candidates(water)
            new_u = np.unique(cu[(vu == p) & eligible[cu] & ~hit[cu]])
            ct, vt = throat_candidates(water, ~water)
            new_t = np.unique(ct[vt == p])
            if not (new_u.size or new_t.size):
                break
            hit[new_u] = True
            water[new_u] = True
            filled[new_t] = True
        run = min(run, p)
        pcs.append(run * gamma)
        ss.append(vol[intl & water].sum() / vint)
    air = ~water
    return {"pc": np.array(pcs), "saturation": np.array(ss), "water": water,
            "throat_filled": filled,
            "trapped_air": air & ~_air_connected(network, air, open_t & ~filled)}
