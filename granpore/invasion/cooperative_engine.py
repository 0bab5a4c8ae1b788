"""Drive the cooperative-imbibition kernel (`_coop_engine`) and turn its levels into a Curve.

The rules are those of `granpore.invasion.cooperative`; `imbibition(..., cooperative=...)`
calls `cooperative_imbibition` when a mechanism is on (every mechanism off runs today's
engine). Units: Pc [Pa], kappa = Pc / gamma [1/m], volumes [m^3].
"""

from __future__ import annotations

import weakref
from dataclasses import asdict

import numpy as np

from ..network.core import NetworkError, PoreNetwork
from .conventions import Convention, directed_thresholds, throat_open
from .cooperative import CooperativeGeometry, mechanisms_label
from .curve import Curve, State

IDX = np.int32          # the kernel's index type: half the memory traffic of int64


def _csr(keys: np.ndarray, values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR (indptr (n+1,), values grouped by key, stable) of pairs key -> value (keys
    integers in [0, n))."""
    from ._coop_engine import stable_order

    indptr, order = stable_order(np.ascontiguousarray(keys, np.int64), n)
    return indptr, np.ascontiguousarray(values[order], IDX)


def drainage_curvature(initial, gamma: float) -> float | None:
    """The largest kappa = Pc / gamma [1/m] the drainage before a main / scanning imbibition
    reached (the initial Curve's largest point, or a State's pc), or None."""
    if isinstance(initial, Curve) and initial.direction == "drainage" and initial.pc.size:
        return float(np.max(initial.pc)) / gamma
    if isinstance(initial, State) and initial.pc is not None:
        return float(initial.pc) / gamma
    return None


def drainage_angle(initial, conv: Convention) -> float:
    """The receding angle [degrees] of the drainage before an imbibition: the initial drainage
    Curve's, else the convention's."""
    if isinstance(initial, Curve) and initial.direction == "drainage":
        return float(initial.convention_spec.get("receding_angle_deg",
                                                 conv.receding_angle_deg))
    return float(conv.receding_angle_deg)


def residual_rings(geometry: CooperativeGeometry, initial, gamma: float,
                   receding_angle_deg: float | None = None) -> np.ndarray:
    """(E,) edges holding a ring at the start of a main / scanning imbibition: every edge
    whose gap limit kappa_max, at the drainage's receding angle (the geometry's angle if
    None), was never exceeded by the drainage before it (touching and overlapping contacts
    always). The drainage's largest Pc is the initial Curve's largest point (or a State's
    pc); without one (a plain state) only contacts keep a ring. Primary imbibition (initial
    None): no ring."""
    km = geometry.edge_kappa_max if receding_angle_deg is None else \
        geometry.edge_kappa_max_at(receding_angle_deg)
    if initial is None:
        return np.zeros(km.size, bool)
    kap = drainage_curvature(initial, gamma)
    if kap is None:
        return np.isposinf(km)
    return km >= kap


def cooperative_imbibition(network: PoreNetwork, geometry: CooperativeGeometry, mech,
                           conv: Convention, gamma: float, water0: np.ndarray,
                           pc_start: float | None, wet0: np.ndarray, name: str,
                           ring_water: bool = False,
                           kappa_initial: float | None = None,
                           receding_angle_deg: float | None = None) -> Curve:
    """One cooperative imbibition (exact event curve) from phases `water0` with rings on the
    edges `wet0` (at curvature `kappa_initial` [1/m], for the ring water of the start);
    `mech` the mechanisms on. See `granpore.invasion.cooperative` (ring water:
    `granpore.invasion.ring_water`)."""
    from ._coop_engine import cooperative_run, curve_parts
    from .graph import topology

    geometry.check(network, conv.advancing_angle_deg, mech)
    tab = _engine_tables(geometry, network)
    tp, t_open = tab["tp"], tab["t_open"]
    pt_b, s_pore, s_link, s_rows = _convention_tables(network, conv, tab)
    intl = network.pore_internal
    topo = topology(network)                 # (cached; checks the reservoirs and volumes)
    water0 = np.ascontiguousarray(water0, bool)
    lvl0, trapped0, s0_vol = _start_support(network, conv, tab, water0, "d" in mech, s_pore,
                                            s_link, s_rows)
    out = _call(cooperative_run, tp, t_open, pt_b, tab["pt_ptr"], tab["pt_t"],
                tab["pt_y"], tab["pt_s"], tab["t_row"], tab["pe_ptr"], tab["pe"],
                tab["uthroat"], tab["tu2"], tab["tf2"], tab["ec_ptr"], tab["ec"],
                tab["ec_p"], tab["ec_k"], tab["ed_ptr"], tab["ed"], tab["dsk"],
                tab["dse"], lvl0, trapped0, tab["kc_h"], tab["ce_h"],
                tab["c_side"], geometry.kb, "b" in mech and tab["any_b"],
                "c" in mech, "d" in mech, water0,
                network.pore_bottom, np.ascontiguousarray(wet0, bool), network.pore_top,
                network.pore_volume, intl)
    (lev_k, lev_s, water, filled, trapped, connw, fill_level, kind, throat_level,
     trap_level, n_push, n_exp) = out
    spec = _kept(tab, "specs", conv, lambda: asdict(conv))     # (numbers and strings)
    vint = _kept(tab, "once", "vint",                # the internal void volume [m^3]
                 lambda: float(network.pore_volume[intl].sum()))
    pc, pore_pc, fill_level, kinds, snap, n_closed, throat_level = curve_parts(
        lev_k, np.inf if pc_start is None else pc_start / gamma, gamma, fill_level, kind,
        throat_level, water, tp)
    sat = lev_s / vint if vint > 0 else np.zeros_like(lev_s)
    s0 = s0_vol / vint if vint > 0 else 0.0
    stats = {"n_events": int(lev_k.size), "n_invaded": int(kinds.sum()),
             "cooperative": mechanisms_label(mech), "filled_by_body": int(kinds[0]),
             "filled_by_b": int(kinds[1]), "filled_by_c": int(kinds[2]),
             "throats_closed": int(n_closed), "snap_off": int(snap.sum()),
             "heap_pushes": int(n_push), "trap_search_steps": int(n_exp),
             "restarts": 0}
    curve = Curve(
        process=name, pc=np.ascontiguousarray(pc), saturation=np.ascontiguousarray(sat),
        phase_water=water, trapped_water=water & ~connw, trapped_air=trapped & ~water,
        gamma=gamma, preset=conv.name, convention_spec=dict(spec), direction="imbibition",
        protocol="event", pore_pc=pore_pc, pore_event=fill_level,
        initial_water=np.ascontiguousarray(water0, bool).copy(), s_initial=s0,
        pc_start=pc_start, stats=stats, throat_water=snap,
        graph=(topo, _kept(tab, "once", "graph_open", lambda: t_open[topo.throat])))
    if not ring_water:
        return curve
    from .ring_water import imbibition_edge_levels, with_ring_water

    lev = imbibition_edge_levels(geometry, water0, curve.pore_event, wet0, throat_level)
    return with_ring_water(curve, network, geometry, edge_level=lev,
                           kappa_initial=kappa_initial, initial_wet=lev < 0,
                           initial_angle_deg=receding_angle_deg,
                           trap_point=trap_level)


def _kept(tab: dict, name: str, key, make, limit: int | None = None):
    """make() once per key, kept with the engine tables under `name` (at most `limit` keys,
    the oldest dropped first; None: all)."""
    kept = tab.setdefault(name, {})
    if key not in kept:
        if limit is not None and len(kept) >= limit:
            del kept[next(iter(kept))]
        kept[key] = make()
    return kept[key]


def _convention_tables(network: PoreNetwork, conv: Convention, tab: dict):
    """The kernel's tables of one network and convention, computed once per convention and
    kept with the engine tables: per half-edge (`pt_y`) the body threshold kappa [1/m] of
    filling its pore through its throat, and the fixed keys of the support trees
    (`_coop_engine.support_classes`: per pore and per link, and the link tree's stack rows
    per class)."""
    from ._coop_engine import support_classes

    def make():
        tp, t_open = network.throat_pores, tab["t_open"]
        ot = np.flatnonzero(t_open)
        bthr = np.full((network.n_throats, 2), -np.inf)
        for s in (0, 1):
            bthr[ot, s] = directed_thresholds(network, conv, "imbibition", tp[ot, s], ot)
        s_pore, s_link, s_rows = support_classes(network.n_pores, tab["tp"], t_open, bthr,
                                                 tab["t_kd"], tab["pt_t"], tab["pt_y"])
        return bthr[tab["pt_t"], tab["pt_s"]], s_pore, s_link, s_rows

    return _kept(tab, "by_convention", conv, make)


def _start_support(network: PoreNetwork, conv: Convention, tab: dict, water0: np.ndarray,
                   use_d: bool, s_pore: np.ndarray, s_link: np.ndarray,
                   s_rows: np.ndarray):
    """The start's support levels and trapped air (`_coop_engine.support_start`; the trees'
    keys s_pore, s_link and the link tree's stack rows s_rows, of the convention) and its
    internal water volume [m^3], kept with the engine tables for the last _N_STARTS starts
    (a start: the convention, whether ring merger is on, the start's phases): a primary
    imbibition always starts from the same phases, and a main one from those its drainage
    left."""
    from ._coop_engine import support_start

    def make():
        lvl, trapped = support_start(water0, network.pore_top, tab["pt_ptr"], tab["pt_y"],
                                     s_pore, s_link, s_rows, use_d)
        return lvl, trapped, float(network.pore_volume[network.pore_internal & water0].sum())

    return _kept(tab, "starts", (conv, use_d, water0.tobytes()), make, limit=_N_STARTS)


_N_STARTS = 4          # starts whose support trees are kept per network


def _drop_kept_starts(geometry: CooperativeGeometry) -> None:
    """Forget the start support trees kept with `geometry`'s engine tables (the next run
    grows its start's tree, as a first run does; benchmarks/cooperative.py)."""
    cached = getattr(geometry, "_engine_tables", None)
    if cached is not None:
        cached[1].pop("starts", None)


def _call(kernel, *args):
    """kernel(*args) with every array argument C-contiguous (the kernel works on borrowed
    views, `granpore._numba.borrowed`, which need it); no copy where it already is."""
    return kernel(*(np.ascontiguousarray(a) if isinstance(a, np.ndarray) else a for a in args))


def _throat_sides(geometry: CooperativeGeometry, tp: np.ndarray):
    """(T, 2) unit and (T, 2) face of each throat on each side (-1: no face geometry)."""
    nt = tp.shape[0]
    tu2 = np.full((nt, 2), -1, np.int64)
    tf2 = np.full((nt, 2), -1, np.int64)
    u, f = np.nonzero(geometry.unit_throat >= 0)
    t = geometry.unit_throat[u, f]
    side = np.where(geometry.unit_pore[u] == tp[t, 0], 0, 1)
    tu2[t, side] = u
    tf2[t, side] = f
    return tu2, tf2


def _engine_tables(geometry: CooperativeGeometry, network: PoreNetwork) -> dict:
    """The kernel's fixed tables of one network and geometry, built once and cached on the
    geometry: pore -> open throats (CSR of half-edges, each with the pore across, its side
    and its throat, and each throat's two half-edges), pore -> the edges of its units (CSR,
    each edge once), each throat's unit and face on each side, the (c) criteria by
    half-edge (kc of the corners of the face on its pore's side and their ring edges), and
    per global edge the finite candidates its ring completes (CSR): (c) as h * 3 + corner
    (the edge is the ring edge of that corner of half-edge h's face; with its pore and kc),
    (d) as t * 3 + corner of open throats (the edge is one of the two face edges at that
    corner of throat t's face; with the other one, the throat's two pores and the corner's
    rank in the sweep, in rising rank; the kd is the sweep's), and the corners in falling
    kd with their two face edges and pores; per throat one row of its two half-edges and
    its face's three edges. Kept for the network they were built for (the
    same object; another one rebuilds them)."""
    from ._coop_engine import EIDX, FACES, stable_order

    cached = getattr(geometry, "_engine_tables", None)
    if cached is not None and cached[0]() is network:
        return cached[1]
    m, nt = network.n_pores, network.n_throats
    big = np.iinfo(IDX).max
    nu = geometry.unit_pore.size
    # (the heap's stash rows, marked in the 32-bit item slots, reach pores + 12 x throats +
    # 6 x units)
    if max(3 * m + nt, m + 12 * nt + 6 * nu + 5) >= big:
        raise NetworkError(f"network: {m} pores, {nt} throats and {nu} units; the cooperative "
                         f"engine's 32-bit indices allow 3 x pores + throats and pores + 12 x "
                         f"throats + 6 x units below {big}")
    tp = np.ascontiguousarray(network.throat_pores, np.int64)
    out = {"tp": np.ascontiguousarray(tp, IDX), "t_open": throat_open(network)}
    out["uthroat"] = np.ascontiguousarray(geometry.unit_throat, IDX)
    # pore -> open throats to another pore (closed throats and self-loops never link a
    # phase): the throat, the pore across it and that pore's side of the throat
    ot = np.flatnonzero(throat_open(network) & (tp[:, 0] != tp[:, 1]))
    out["pt_ptr"], order = _csr(tp[ot].ravel(), np.arange(2 * ot.size), m)
    out["pt_t"] = np.ascontiguousarray(np.repeat(ot, 2)[order], IDX)
    out["pt_y"] = np.ascontiguousarray(tp[ot][:, ::-1].ravel()[order], IDX)
    out["pt_s"] = np.ascontiguousarray(np.tile([1, 0], ot.size)[order], IDX)
    # per throat one 32-byte row: its two CSR positions (-1: none), the three edges of its
    # face (-1: no face), so a closing throat reads one line
    t_row = np.full((nt, 8), -1, IDX)
    pos = np.empty(2 * ot.size, np.int64)
    pos[order] = np.arange(2 * ot.size)
    t_row[ot, :2] = pos.reshape(-1, 2)
    tu, tf = geometry.throat_unit, geometry.throat_face
    has = np.flatnonzero((tu >= 0) & (tf >= 0))
    for mm in range(3):                 # face edge mm: its corners mm and mm + 1
        t_row[has, 2 + mm] = geometry.edge_id[tu[has], EIDX[FACES[tf[has], mm],
                                                            FACES[tf[has], (mm + 1) % 3]]]
    out["t_row"] = t_row
    # pore -> the edges of its units, each once
    ne = geometry.edge_kappa_max.size
    pe = np.sort(np.repeat(geometry.unit_pore.astype(np.int64), 6) * ne
                 + geometry.edge_id.ravel())
    new = np.ones(pe.size, bool)                        # (np.unique, without its hashing)
    new[1:] = pe[1:] != pe[:-1]
    pe = pe[new]
    out["pe_ptr"], out["pe"] = _csr(pe // ne, pe % ne, m)
    tu2, tf2 = _throat_sides(geometry, tp)
    out["tu2"], out["tf2"] = tu2.astype(IDX), tf2.astype(IDX)
    out["any_b"] = bool(np.isfinite(geometry.kb).any())   # none at theta = 0
    # (c) by throat side: kc of the face's corners and their ring edges (the edge from the
    # corner to the unit's vertex opposite the face); the kernel reads them by half-edge
    kc_ts = np.full((nt, 2, 3), np.nan)
    ce_ts = np.zeros((nt, 2, 3), np.int64)
    for s in (0, 1):
        ok = np.flatnonzero(tu2[:, s] >= 0)
        u, f = tu2[ok, s], tf2[ok, s]
        kc_ts[ok, s] = geometry.kc[u, f]
        for mm in range(3):
            ce_ts[ok, s, mm] = geometry.edge_id[u, EIDX[FACES[f, mm], f]]
    pt, ps = out["pt_t"], out["pt_s"]
    kc_h = np.ascontiguousarray(kc_ts[pt, ps])
    out["kc_h"], out["ce_h"] = kc_h, np.ascontiguousarray(ce_ts[pt, ps], IDX)
    # per half-edge, 2 where a corner has a finite kc (most have none: the kernel reads
    # this byte, not the three kc), the kernel's per-run side state starts from it
    out["c_side"] = np.where(np.isfinite(kc_h).any(axis=1), 2, 0).astype(np.uint8)
    h, mm = np.nonzero(np.isfinite(kc_h))
    out["ec_ptr"], order = _csr(out["ce_h"][h, mm], np.arange(h.size), ne)
    h, mm = h[order], mm[order]
    out["ec"] = np.ascontiguousarray(h * 3 + mm, IDX)
    out["ec_p"] = np.ascontiguousarray(out["pt_y"][h], IDX)                 # its pore
    out["ec_k"] = np.ascontiguousarray(kc_h[h, mm], np.float64)
    t = np.flatnonzero((tu >= 0) & (tf >= 0) & throat_open(network))
    keys, codes, other, kval, thirds = [], [], [], [], []
    for k in range(3):
        fin = np.isfinite(geometry.kd[tu[t], tf[t], k])
        tt = t[fin]
        c = FACES[tf[tt], k]
        e1 = geometry.edge_id[tu[tt], EIDX[c, FACES[tf[tt], (k + 1) % 3]]]
        e2 = geometry.edge_id[tu[tt], EIDX[c, FACES[tf[tt], (k + 2) % 3]]]
        thirds.append(t_row[tt, 2 + (k + 1) % 3])       # the face edge not at the corner
        for e, o in ((e1, e2), (e2, e1)):
            keys.append(e)
            other.append(o)
            codes.append(tt * 3 + k)
            kval.append(geometry.kd[tu[tt], tf[tt], k])
    # every ring-merger corner in falling kd (the kernel sweeps them; rank: the position),
    # one 32-byte row each with what the sweep tests and a closure reads: its two face
    # edges, its throat's two pores, the throat's two half-edges (-1: none), the face's
    # third edge and the throat
    code = np.concatenate(codes[::2]).astype(np.int64)          # each corner once
    kd = np.concatenate(kval[::2]).astype(np.float64)
    order = np.argsort(-kd, kind="stable")
    out["dsk"] = np.ascontiguousarray(kd[order])
    ct = code[order] // 3
    out["dse"] = np.ascontiguousarray(np.column_stack(
        [np.concatenate(keys[::2])[order], np.concatenate(other[::2])[order], tp[ct],
         t_row[ct, :2], np.concatenate(thirds)[order], ct]), IDX)
    out["t_kd"] = np.full(nt, -np.inf)                 # each throat's largest kd
    np.maximum.at(out["t_kd"], ct, out["dsk"])
    rank = np.empty(order.size, np.int64)
    rank[order] = np.arange(order.size)
    # per edge, its corners in rising rank (those the sweep has passed come first); each
    # corner k has two entries in keys, (e1, other e2) then (e2, other e1)
    kpos = np.cumsum([0] + [c.size for c in codes[::2]])
    rank = np.concatenate([np.tile(rank[kpos[k]:kpos[k + 1]], 2) for k in range(3)])
    key = np.concatenate(keys).astype(np.int64)
    by_rank = stable_order(rank, order.size)[1]    # (_csr's stable sort keeps it per edge)
    ptr, order = _csr(key[by_rank], by_rank, ne)
    # records (rank, t * 3 + corner, other edge, the throat's two pores) in one row: the
    # kernel reads them together, and the pores first (the kd: dsk[rank])
    out["ed_ptr"] = ptr
    tcode = np.concatenate(codes)[order]
    out["ed"] = np.ascontiguousarray(np.column_stack(
        [rank[order], tcode, np.concatenate(other)[order], tp[tcode // 3]]), IDX)
    geometry._engine_tables = (weakref.ref(network), out)    # (another network: rebuilt)
    return out
