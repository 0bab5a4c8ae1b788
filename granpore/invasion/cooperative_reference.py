"""Naive oracle of cooperative imbibition (the rules of `granpore.invasion.cooperative`), for
tests: the fast engine (`cooperative_engine`, `_coop_engine`) must agree with it.

After every round every threshold is recomputed from the state in plain loops and both
phases are re-labelled (scipy connected components). Protocol as `invasion.reference.naive`
(imbibition): take the largest threshold p among eligible events, apply every event at exactly
p round by round (the air's eligibility, and the air a snap-off needs on both sides, frozen at
the start of the level), record (running minimum of p, S). With no mechanism on the
thresholds are today's and the result equals `reference.naive(network, "imbibition")` bit for
bit.

Events (kappa = Pc / gamma [1/m]; geometry from a `CooperativeGeometry`):
  pore p (air, its air reaching the top reservoir) has the candidates below; it fills in
  the level of any candidate equal to the level's p (so at its largest one at the latest):
    body  the preset's threshold through an open throat whose other side is connected water
          (a water pore linked to the bottom reservoir) or that is filled;
    "c"   kc[u, f, m] of a unit u of p whose face f is a water face (an open throat, filled or
          with connected water behind) and whose ring edge (FACES[f][m], f) is wet;
    "b"   kb[u, e] where both faces of u through edge e are water faces;
  throat t (open, not filled, both pores air at the level's start) fills ("d", snap-off) at
    the largest corner kd[u, f, m] of its face whose two face edges are wet.
Wet edges: the starting rings (`wet0`), every edge of a water pore's units, every edge of a
filled throat.
"""

from __future__ import annotations

import numpy as np

from ..network.core import PoreNetwork
from . import ring_geometry as rg
from .conventions import get_convention
from .cooperative import CooperativeGeometry, parse_mechanisms
from .reference import _thresholds, reservoir_connected

FACE_EDGES = [[rg.EDGE_INDEX[frozenset((f_[i], f_[j]))] for i, j in ((0, 1), (0, 2), (1, 2))]
              for f_ in rg.FACES]


def _air_connected(network: PoreNetwork, air: np.ndarray, open_t: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = network.n_pores
    a, b = network.throat_pores.T
    keep = open_t & air[a] & air[b]
    g = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    good = np.unique(lab[network.pore_top & air])
    return air & np.isin(lab, good)


class _Oracle:
    """State and plain-loop thresholds of one naive cooperative imbibition."""

    def __init__(self, network, geometry, mech, conv, water0, wet0):
        self.net, self.g, self.mech = network, geometry, set(mech)
        self.tp = network.throat_pores
        self.open_t = network.throat_radius > 0
        src, dst, thr = _thresholds(network, conv, "imbibition")
        self.body = list(zip(src.tolist(), dst.tolist(),
                             np.concatenate([np.flatnonzero(self.open_t)] * 2).tolist(),
                             thr.tolist(), strict=True))
        self.water = water0.copy()
        self.filled = np.zeros(network.n_throats, bool)
        self.wet0 = wet0.copy()
        self.units = [[] for _ in range(network.n_pores)]
        for u, p in enumerate(geometry.unit_pore):
            self.units[p].append(u)

    def wet(self) -> np.ndarray:
        g = self.g
        w = self.wet0.copy()
        w[g.edge_id[self.water[g.unit_pore]].ravel()] = True
        for t in np.flatnonzero(self.filled):
            u, f = g.throat_unit[t], g.throat_face[t]
            if u >= 0:
                w[g.edge_id[u, FACE_EDGES[f]]] = True
        return w

    def water_face(self, p, u, f, conn) -> bool:
        t = self.g.unit_throat[u, f]
        if t < 0 or not self.open_t[t]:
            return False
        if self.filled[t]:
            return True
        a, b = self.tp[t]
        q = b if a == p else a
        return q != p and bool(conn[q])

    def pore_candidates(self, conn) -> tuple[np.ndarray, np.ndarray]:
        """(pores, values): every threshold some pore has in the current state."""
        g, m = self.g, self.net.n_pores
        ps, vs = [], []
        for s, d, t, v in self.body:
            if conn[s] or self.filled[t]:
                ps.append(d)
                vs.append(v)
        if self.mech & {"b", "c"}:
            w = self.wet()
            for p in range(m):
                for u in self.units[p]:
                    wf = [self.water_face(p, u, f, conn) for f in range(4)]
                    for f, face in enumerate(rg.FACES):
                        if "c" not in self.mech or not wf[f]:
                            continue
                        for mm, k in enumerate(face):
                            e = rg.EDGE_INDEX[frozenset((k, f))]
                            if w[g.edge_id[u, e]] and np.isfinite(g.kc[u, f, mm]):
                                ps.append(p)
                                vs.append(g.kc[u, f, mm])
                    if "b" in self.mech:
                        for e, (i, j) in enumerate(rg.EDGES):
                            f, h = [x for x in range(4) if x not in (i, j)]
                            if wf[f] and wf[h] and np.isfinite(g.kb[u, e]):
                                ps.append(p)
                                vs.append(g.kb[u, e])
        return np.array(ps, np.int64), np.array(vs, float)

    def throat_values(self, air) -> np.ndarray:
        g, nt = self.g, self.net.n_throats
        best = np.full(nt, -np.inf)
        if "d" not in self.mech:
            return best
        w = self.wet()
        for t in range(nt):
            a, b = self.tp[t]
            u, f = g.throat_unit[t], g.throat_face[t]
            if self.filled[t] or not self.open_t[t] or not (air[a] and air[b]) or u < 0:
                continue
            face = rg.FACES[f]
            for mm, c in enumerate(face):
                o1, o2 = [x for x in face if x != c]
                e1 = rg.EDGE_INDEX[frozenset((c, o1))]
                e2 = rg.EDGE_INDEX[frozenset((c, o2))]
                if w[g.edge_id[u, e1]] and w[g.edge_id[u, e2]] and g.kd[u, f, mm] > best[t]:
                    best[t] = g.kd[u, f, mm]
        return best      # a throat closes by its largest corner (ties: any equal one)

    def conn(self) -> np.ndarray:
        return reservoir_connected(self.net, self.water, self.net.pore_bottom)

    def eligible(self) -> np.ndarray:
        return _air_connected(self.net, ~self.water, self.open_t & ~self.filled) \
            & ~self.net.pore_top

    def level(self, p, eligible, air) -> None:
        """Apply every event at exactly p, round by round (closure at p)."""
        while True:
            cu, cv = self.pore_candidates(self.conn())
            keep = (cv == p) & eligible[cu] & ~self.water[cu]
            new_u = np.unique(cu[keep])
            tv = self.throat_values(air)
            new_t = np.flatnonzero(tv == p)
            if not (new_u.size or new_t.size):
                return
            self.water[new_u] = True
            self.filled[new_t] = True


def naive_cooperative_imbibition(network: PoreNetwork, geometry: CooperativeGeometry, *,
                                 mechanisms="all", preset="paper", gamma: float = 0.072,
                                 advancing_angle_deg: float = 0.0, initial_water=None,
                                 wet0=None, pc_start=None) -> dict:
    """Cooperative imbibition, naively. `initial_water` (M,) start phases (None: primary, the
    bottom reservoir only); `wet0` (E,) edges with a ring at the start (None: none);
    `pc_start` [Pa] the running minimum's start. Returns pc [Pa], saturation (one point per
    level), water (M,), throat_filled (T,), trapped_air (M,), trapped_water (M,)."""
    mech = parse_mechanisms(mechanisms)
    conv = get_convention(preset).with_angles(None, advancing_angle_deg)
    water0 = network.pore_bottom.copy() if initial_water is None else initial_water.copy()
    wet0 = np.zeros(geometry.edge_kappa_max.size, bool) if wet0 is None else wet0
    o = _Oracle(network, geometry, mech, conv, water0, wet0)
    vol, intl = network.pore_volume, network.pore_internal
    vint = vol[intl].sum()
    pcs, ss = [], []
    run = np.inf if pc_start is None else pc_start / gamma
    while True:
        air = ~o.water
        eligible = o.eligible()
        cu, cv = o.pore_candidates(o.conn())
        tv = o.throat_values(air)
        p = max(cv[eligible[cu]].max(initial=-np.inf), tv.max(initial=-np.inf))
        if not (p > 0):
            break
        o.level(p, eligible, air)
        run = min(run, p)
        pcs.append(run * gamma)
        ss.append(vol[intl & o.water].sum() / vint)
    air = ~o.water
    return {"pc": np.array(pcs), "saturation": np.array(ss), "water": o.water,
            "throat_filled": o.filled,
            "trapped_air": air & ~_air_connected(network, air, o.open_t & ~o.filled),
            "trapped_water": o.water & ~o.conn()}
