"""Pendular-ring water in the saturation (switch ``ring_water``; the rule of section 2 of
`granpore.invasion.cooperative`).

A ring on edge e (a sphere pair) at curvature kappa = Pc / gamma [1/m] holds the toroidal
volume V_e(kappa) (`ring_geometry.UnitRings.volume`; zero where the ring cannot exist: a gap
beyond its limit); a unit around e holds the share of it given by its dihedral angle at e
over 2 pi (exact for a toroid: the unit's faces through e are planes through the ring's
axis). Ring water counts only in air units that count in S (internal ones): a water unit
already counts its whole void. Which rings exist:

* imbibition (the cooperative engine): the edges of water bodies (water units, filled
  throats) from the point they got water, and the residual rings of the start state; in a
  unit whose air is trapped the ring water stays what it was at the trapping point (the
  trapped air is incompressible: the water around it cannot grow);
* drainage: every edge of a drained unit (the unit was water, so its contacts keep their
  wedge water; a gapped ring ruptures where kappa passes its limit, V = 0 beyond).

Contact angles: a drainage's rings are taken at its receding angle, an imbibition's at its
advancing angle. The rings of a main imbibition's start formed at the receding angle; at
the reversal their contact lines stay pinned while the angle passes from receding to
advancing (contact-angle hysteresis), so each keeps at least its volume at the reversal
until the advancing-angle ring at the falling kappa outgrows it: max(V_r(kappa_0), V_a(kappa)).
S is then continuous at the reversal. With equal angles nothing of this changes a value.

S at point k is then (V_water_units + sum of active ring shares at kappa_k) / V_internal.
The sum over points uses one table of V_e on a log grid of kappa spanning the curve's points
(its ends are grid nodes) and linear interpolation between nodes: the shares active at a
point are accumulated per node by one cumulative sum over the points, so the cost is one
ring evaluation per node and unit edge plus O(units x nodes).

Cap. A pore's ring water cannot exceed its void (the rings are taken from it): at every
point, each pore counts min(its ring water, its void). Only pores whose ring water could
exceed the void (a bound from the table nodes) are evaluated point by point, so the cap
costs tens of ms at 4000 spheres. It rarely binds: on a random packing of 4000 spheres
(main imbibition, every mechanism) the 8,109 air units left at the end hold a median 3.5 %
of their void as ring water (99th percentile 26 %), one unit exceeded its void, by 10 %,
and the cap lowers S by 2.6e-7; on the cooperative study's Hostun and equal-sphere packings
it changes no value. The ring water's share of the void of the air units left at the end
is reported (``stats["ring_water_air_fill"]``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from .cooperative import CooperativeGeometry

GRID = 32      # nodes of the kappa table (log-spaced; linear interpolation between them)


def _table(geometry: CooperativeGeometry, kappas: np.ndarray,
           angle_deg: float | None = None) -> np.ndarray:
    """(U, 6, G) ring share [m^3] of every unit edge at each kappa (0: no ring) at contact
    angle `angle_deg` (the geometry's if None): the ring inversions compiled
    (`_ring_kernels.ring_r1_table`), the toroidal volume closed form
    (`ring_geometry.ring_volume`) vectorised."""
    from ._ring_kernels import ring_r1_table
    from .ring_geometry import dihedral_fractions, ring_volume

    if angle_deg is None:
        angle_deg = geometry.theta_deg
    rings = geometry.unit_rings(angle_deg)
    E, UT, AT = rings.packed()
    # one ring per edge: evaluate each edge once (at its first unit) and share it
    ids = geometry.edge_id.ravel()
    first = np.full(geometry.edge_kappa_max.size, -1, np.int64)
    first[ids[::-1]] = np.arange(ids.size)[::-1]
    have = first >= 0
    sel = first[have]
    G = UT.shape[-1]
    r1 = ring_r1_table(np.ascontiguousarray(E.reshape(-1, 7)[sel]),
                       np.ascontiguousarray(UT.reshape(-1, G)[sel]),
                       np.ascontiguousarray(AT.reshape(-1, G)[sel]),
                       np.ascontiguousarray(kappas, np.float64))        # (E', K)
    th = float(np.radians(angle_deg))
    Es = E.reshape(-1, 7)[sel]
    with np.errstate(invalid="ignore", divide="ignore"):
        v_edge = ring_volume(Es[:, 0, None], Es[:, 1, None], Es[:, 2, None], r1, th)
    table = np.zeros((geometry.edge_kappa_max.size, kappas.size))
    table[have] = np.nan_to_num(v_edge, nan=0.0)
    frac = dihedral_fractions(geometry.unit_x)
    return np.nan_to_num(table[geometry.edge_id] * frac[..., None], nan=0.0)


def _grid(kap: np.ndarray, n: int) -> np.ndarray:
    lo, hi = float(np.min(kap)), float(np.max(kap))
    if not (lo > 0) or lo == hi:
        return np.unique(np.clip(kap, 1e-300, None))
    return np.geomspace(lo, hi, n)


def ring_saturation(geometry: CooperativeGeometry, kap: np.ndarray, unit_start: np.ndarray,
                    unit_end: np.ndarray, edge_level: np.ndarray, internal_units: np.ndarray,
                    v_internal: float, unit_frozen=None, angle_deg: float | None = None,
                    pinned=None, pore_void=None) -> np.ndarray:
    """(P,) ring water / V_internal at each point k (curvature kap[k] [1/m]): unit u counts
    at points unit_start[u] <= k < unit_end[u], the ring on its edge e from point
    max(edge_level[e], 0) on (edge_level -1: from the start); from point unit_frozen[u] on
    (its air trapped; None: never) its rings keep their value at that point. Rings at
    contact angle `angle_deg` (the geometry's if None); `pinned` (U, 6), optional: the
    shares of the rings of the start (edge_level -1), which keep at least that volume (their
    contact lines pinned, until the ring at `angle_deg` outgrows them). `pore_void` (M,)
    [m^3], optional: the ring water of each pore (the units of ``geometry.unit_pore``) is
    capped at its void (`_cap_correction`)."""
    npts = kap.size
    if npts == 0 or v_internal <= 0:
        return np.zeros(npts)
    g = _grid(kap, GRID)
    tab = _table(geometry, g, angle_deg)                         # (U, 6, G)
    if pinned is not None:
        start_ring = (edge_level[geometry.edge_id] < 0)[..., None]
        tab = np.where(start_ring, np.maximum(tab, pinned[..., None]), tab)
    u = np.flatnonzero(internal_units)
    start = np.maximum(unit_start[u, None], np.maximum(edge_level[geometry.edge_id[u]], 0))
    end = np.broadcast_to(unit_end[u, None], start.shape).copy()
    frozen = np.full(start.shape, npts) if unit_frozen is None else \
        np.broadcast_to(np.minimum(unit_frozen[u, None], npts), start.shape)
    # the value at the trapping point stays until the unit ends (it never fills, trapped)
    hold = (frozen < end) & (start <= frozen)
    end = np.where(frozen < end, np.minimum(end, frozen + 1), end)
    keep = start < end
    uu = np.broadcast_to(u[:, None], start.shape)
    ee = np.broadcast_to(np.arange(6)[None, :], start.shape)
    acc = np.zeros((npts + 1, g.size))
    np.add.at(acc, start[keep], tab[uu[keep], ee[keep]])
    np.add.at(acc, end[keep], -tab[uu[keep], ee[keep]])
    acc = np.cumsum(acc, axis=0)[:npts]                          # active shares per node
    rows = np.arange(npts)
    if g.size == 1:
        s = acc[:, 0].copy()
        wts = None
    else:
        j = np.clip(np.searchsorted(g, kap, side="right") - 1, 0, g.size - 2)
        w = np.clip((kap - g[j]) / (g[j + 1] - g[j]), 0.0, 1.0)
        s = (1.0 - w) * acc[rows, j] + w * acc[rows, j + 1]
        wts = (j, w)
    if hold.any():                                               # frozen rings
        fk = frozen[hold]
        v = tab[uu[hold], ee[hold]]
        if wts is None:
            val = v[:, 0]
        else:
            j, w = wts
            val = (1.0 - w[fk]) * v[np.arange(fk.size), j[fk]] \
                + w[fk] * v[np.arange(fk.size), j[fk] + 1]
        const = np.zeros(npts + 1)
        np.add.at(const, fk + 1, val)
        s = s + np.cumsum(const)[:npts]
    if pore_void is not None:
        rows = (uu[keep], ee[keep], start[keep], end[keep], np.where(hold, frozen, npts)[keep])
        s = s + _cap_correction(geometry.unit_pore, np.asarray(pore_void, float), tab, rows,
                                npts, wts)
    return s / v_internal


def _cap_correction(unit_pore: np.ndarray, pore_void: np.ndarray, tab: np.ndarray, rows,
                    npts: int, wts, chunk: int = 1_000_000) -> np.ndarray:
    """(P,) the change [m^3] of the summed ring water when each pore's ring water is capped
    at its void: sum over pores of min(r_p(k), V_p) - r_p(k) (<= 0). rows = (unit, edge
    slot, first point, end point, frozen point) of every active ring share, as in
    `ring_saturation`: the share is interpolated in `tab` at points first <= k < end, and
    holds its value at the frozen point after it (frozen = P: never). Only pores whose
    largest possible ring water exceeds the void are evaluated point by point, whole pores
    per chunk of about `chunk` values; the bound sums, per share, its largest table value
    over the nodes that bracket its active points (all nodes if the curve's kappa is not
    monotone)."""
    u, e, st, en, fr = rows
    out = np.zeros(npts)
    if u.size == 0:
        return out
    p = unit_pore[u]
    vmax = tab[u, e]                          # (rows, G): interpolated values lie between
    if wts is not None:                       # the nodes that bracket them
        j = wts[0]
        if np.all(np.diff(j) <= 0) or np.all(np.diff(j) >= 0):   # monotone curve: the
            a, b = j[st], j[np.maximum(en - 1, st)]                 # ends of each range
            lo, hi = np.minimum(a, b), np.maximum(a, b) + 1
            g = np.arange(vmax.shape[1])
            vmax = np.where((g >= lo[:, None]) & (g <= hi[:, None]), vmax, 0.0)
    bound = np.bincount(p, weights=vmax.max(axis=1), minlength=pore_void.size)
    risk = np.flatnonzero(bound > pore_void)
    if risk.size == 0:
        return out
    sel = np.isin(p, risk)
    order = np.argsort(p[sel], kind="stable")
    u, e, st, en, fr, p = (a[sel][order] for a in (u, e, st, en, fr, p))
    k = np.arange(npts)
    if wts is None:
        def at(t):
            return np.broadcast_to(t[:, :1], (t.shape[0], npts))
    else:
        j, w = wts

        def at(t):
            return (1.0 - w) * t[:, j] + w * t[:, j + 1]
    bounds = np.flatnonzero(np.r_[True, p[1:] != p[:-1], True])        # pore groups
    lo = 0
    while lo < bounds.size - 1:
        hi = lo + 1                        # whole pores per chunk, at least one
        while hi < bounds.size - 1 and (bounds[hi + 1] - bounds[lo]) * npts <= chunk:
            hi += 1
        a, b = bounds[lo], bounds[hi]
        v = at(tab[u[a:b], e[a:b]])                                    # (rows, P)
        active = (k >= st[a:b, None]) & (k < en[a:b, None])
        frz = np.minimum(fr[a:b], npts - 1)
        held = v[np.arange(b - a), frz][:, None] * (k > fr[a:b, None])
        r = np.where(active, v, 0.0) + held
        grp = np.searchsorted(bounds[lo:hi + 1], np.arange(a, b), side="right") - 1
        rp = np.zeros((hi - lo, npts))
        np.add.at(rp, grp, r)
        vp = pore_void[p[bounds[lo:hi]]][:, None]
        out += (np.minimum(rp, vp) - rp).sum(axis=0)
        lo = hi
    return out


def direct_ring_water(geometry: CooperativeGeometry, kappa: float, unit_air: np.ndarray,
                      edge_wet: np.ndarray, internal_units: np.ndarray,
                      angle_deg: float | None = None) -> np.ndarray:
    """(U,) ring water [m^3] in each internal air unit at kappa and contact angle
    `angle_deg` (the geometry's if None), evaluated exactly (no table): the reference of
    `ring_saturation` and the start state of a main imbibition."""
    from .ring_geometry import ring_water_in_units

    if angle_deg is None:
        angle_deg = geometry.theta_deg
    wet = np.asarray(edge_wet, bool)[geometry.edge_id]
    v = ring_water_in_units(geometry.unit_x, geometry.unit_r, float(kappa), wet,
                            float(np.radians(angle_deg)),
                            rings=geometry.unit_rings(angle_deg))
    return np.where(unit_air & internal_units, np.nan_to_num(v, nan=0.0), 0.0)


def with_ring_water(curve, network, geometry: CooperativeGeometry, *, edge_level=None,
                    kappa_initial: float | None = None, initial_wet=None, trap_point=None,
                    angle_deg: float | None = None, initial_angle_deg: float | None = None):
    """The Curve with ring water added to its saturation (and s_initial), see the module
    docstring. Imbibition: `edge_level` (E,) the point from which each edge holds a ring (-1
    from the start, >= P never), `initial_wet` (E,) the start state's rings and
    `kappa_initial` their curvature, `trap_point` (M,) the point at which each pore's air
    was trapped (-1 at the start, -2 never), `initial_angle_deg` the receding angle the
    start's rings formed at; drainage: every edge of a drained unit. `angle_deg`: the
    curve's contact angle [degrees] (the receding one of a drainage; None: the
    geometry's)."""
    up = geometry.unit_pore
    intl = network.pore_internal[up]
    vint = float(network.pore_volume[network.pore_internal].sum())
    kap = curve.pc / curve.gamma
    npts = kap.size
    ev = curve.pore_event[up]
    air0 = ~curve.initial_water[up]
    if curve.direction == "imbibition":
        start = np.where(air0, 0, npts)
        end = np.where(ev >= 0, ev, npts)
        lev = np.asarray(edge_level, np.int64)
    else:
        start = np.where(air0, 0, np.where(ev >= 0, ev, npts))
        end = np.full(up.size, npts)
        lev = np.full(geometry.edge_kappa_max.size, -1, np.int64)
    frozen = None
    if trap_point is not None:
        tpu = np.asarray(trap_point, np.int64)[up]
        frozen = np.where(tpu == -2, npts, np.maximum(tpu, 0))
    theta = geometry.theta_deg if angle_deg is None else float(angle_deg)
    start_rings = curve.direction == "imbibition" and initial_wet is not None \
        and bool(kappa_initial) and np.isfinite(kappa_initial) and vint > 0
    theta0 = theta if initial_angle_deg is None else float(initial_angle_deg)
    pinned = None
    if start_rings and theta0 != theta:
        # the start's rings formed at the receding angle: their contact lines stay pinned
        # (the angle passes from receding to advancing) until the ring at the advancing
        # angle outgrows them, so they keep at least their volume at the reversal
        pinned = _table(geometry, np.array([float(kappa_initial)]), theta0)[..., 0]
    s_ring = ring_saturation(geometry, kap, start, end, lev, intl, vint, frozen, theta,
                             pinned, pore_void=network.pore_volume)
    s0 = 0.0
    if start_rings:
        v0 = np.bincount(up, weights=direct_ring_water(geometry, kappa_initial, air0,
                                                       initial_wet, intl, theta0),
                         minlength=network.n_pores)
        s0 = float(np.minimum(v0, network.pore_volume).sum() / vint)   # capped at the void
    fill = 0.0
    if npts:                     # ring water against the void of the air units at the end
        air_end = intl & ((start < npts) & (end >= npts))
        pores = np.unique(up[air_end])
        v_air = float(network.pore_volume[pores].sum())
        fill = float(s_ring[-1] * vint / v_air) if v_air > 0 else 0.0
    stats = {**curve.stats, "ring_water": True,
             "ring_water_final": float(s_ring[-1]) if npts else s0,
             "ring_water_air_fill": fill}
    return replace(curve, saturation=curve.saturation + s_ring, s_initial=curve.s_initial + s0,
                   stats=stats, graph=curve._graph)


def imbibition_edge_levels(geometry: CooperativeGeometry, water0: np.ndarray,
                           pore_event: np.ndarray, wet0: np.ndarray, throat_event=None,
                           never: int = 2**62) -> np.ndarray:
    """(E,) the point from which each edge holds a ring in an imbibition: -1 for the start
    state's rings (`wet0`) and the edges of units water at the start, else the first point
    at which a unit around it filled (pore_event) or a throat on it closed (throat_event,
    (T,) point index or -1), `never` otherwise."""
    from ._coop_engine import EIDX, FACES

    up = geometry.unit_pore
    lev = np.full(geometry.edge_kappa_max.size, never, np.int64)
    lev[np.asarray(wet0, bool)] = -1
    ev = np.where(water0[up], -1, np.where(pore_event[up] >= 0, pore_event[up], never))
    np.minimum.at(lev, geometry.edge_id.ravel(), np.repeat(ev, 6))
    if throat_event is not None:
        t = np.flatnonzero((np.asarray(throat_event) >= 0) & (geometry.throat_unit >= 0))
        u, f = geometry.throat_unit[t], geometry.throat_face[t]
        for i, j in ((0, 1), (0, 2), (1, 2)):
            e = geometry.edge_id[u, EIDX[FACES[f, i], FACES[f, j]]]
            np.minimum.at(lev, e, np.asarray(throat_event)[t])
    return lev
