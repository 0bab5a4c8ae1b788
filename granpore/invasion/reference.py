"""Naive forward oracle of the invasion rules, for tests only (O(N^2): re-labels every event).

Written from the rules, independently of the heap / union-find engine: after every single
event both phases are re-labelled from scratch (scipy connected_components) and the frontier
is searched by brute force over all throats. Thresholds are recomputed here from the radii.

Event protocol: find the extreme threshold p among half-edges from reservoir-connected
invader into reservoir-connected defender; invade every such target at exactly p, repeat
(closure at p, invader connectivity re-labelled after each round, defender eligibility frozen
at the start of the event); record (running extreme of p, S); re-label. Step protocol: for
each level, the same closure with every threshold reached at that level, then re-label.

Also here: `yade_steps`, an emulator of the step loop of Yade's TwoPhaseFlowEngine (the code
of Sweijen et al. 2016), built from scipy graph searches (`reachable`, `reservoir_connected`);
the oracle of the step protocol and the tool of the workflows' S_max study.
"""

from __future__ import annotations

import numpy as np

from ..network.core import PoreNetwork
from .conventions import Convention, get_convention, snap


def reservoir_connected(network: PoreNetwork, phase: np.ndarray,
                        reservoir: np.ndarray) -> np.ndarray:
    """Units of a phase linked to its reservoir through units of that phase.

    Parameters
    ----------
    network : PoreNetwork
        Only its throats with radius r_ij > 0 link units (a closed throat links nothing).
    phase : (M,) bool
        Units holding the phase.
    reservoir : (M,) bool
        The phase's reservoir units (``network.pore_top`` for air, ``pore_bottom`` for
        water).

    Returns
    -------
    (M,) bool
        `phase` units in a connected component (scipy ``connected_components``) of the phase
        that holds a `reservoir` unit of the phase.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    m = network.n_pores
    a, b = network.throat_pores.T
    keep = (network.throat_radius > 0) & phase[a] & phase[b]
    g = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(m, m))
    _, lab = connected_components(g, directed=False)
    good = np.unique(lab[reservoir & phase])
    return phase & np.isin(lab, good)


def _thresholds(network: PoreNetwork, conv: Convention, direction: str):
    """(src, dst, Pc threshold / gamma) for every half-edge of an open throat; radii rounded
    by the shared definition of equal thresholds (conventions.snap)."""
    a, b = network.throat_pores.T
    t = np.flatnonzero(network.throat_radius > 0)
    src = np.concatenate([a[t], b[t]])
    dst = np.concatenate([b[t], a[t]])
    tt = np.concatenate([t, t])
    rij = snap(network.throat_radius)[tt]
    rmsp = None if network.throat_radius_msp is None else snap(network.throat_radius_msp)
    rp = None if network.pore_radius is None else snap(network.pore_radius)
    out = np.empty(src.size)
    cr, ca = _cosines(conv)
    for k in range(src.size):                      # deliberately plain
        j = dst[k]
        if direction == "drainage":
            # tube rule cos(theta_r) on the inscribed circle and the body; MS-P carries it
            if conv.drainage_radius == "inscribed":
                p = conv.drainage_factor * cr / rij[k] if rij[k] > 0 else np.inf
            else:
                p = conv.drainage_factor / rmsp[tt[k]] if rmsp[tt[k]] > 0 else np.inf
            if conv.drainage_body:
                p = max(p, conv.drainage_factor * cr / rp[j] if rp[j] > 0 else np.inf)
            out[k] = p
        else:
            r = rp[j]
            if conv.imbibition_body == "max" or r <= 0:
                r = max(r, rij[k])
            out[k] = conv.imbibition_factor * ca / r
    return src, dst, out


def _cosines(conv: Convention) -> tuple[float, float]:
    """(cos theta_r, cos theta_a) of the convention's contact angles, from the degrees."""
    return (float(np.cos(np.radians(conv.receding_angle_deg))),
            float(np.cos(np.radians(conv.advancing_angle_deg))))


def naive(network: PoreNetwork, direction: str, *, preset="paper", gamma: float = 0.072,
          initial_water: np.ndarray | None = None, levels=None) -> dict:
    """Run one process naively. Returns pc, saturation (points), water (final), pore_pc."""
    conv = get_convention(preset)
    m = network.n_pores
    top, bottom = network.pore_top, network.pore_bottom
    if initial_water is None:
        water = ~top if direction == "drainage" else bottom.copy()
    else:
        water = initial_water.copy()
    drain = direction == "drainage"
    inv_res, def_res = (top, bottom) if drain else (bottom, top)
    src, dst, thr = _thresholds(network, conv, direction)
    vol, intl = network.pore_volume, network.pore_internal
    vint = vol[intl].sum()
    pore_pc = np.full(m, np.nan)
    pcs, ss = [], []

    def invader(w):
        return ~w if drain else w

    def closure(eligible, reach):
        """Invade, round by round, every eligible target reachable under `reach(thr)`."""
        nonlocal water
        hit = np.zeros(m, dtype=bool)
        while True:
            conn = reservoir_connected(network, invader(water), inv_res)
            cand = conn[src] & eligible[dst] & ~hit[dst] & reach(thr)
            if not cand.any():
                return hit
            new = np.unique(dst[cand])
            hit[new] = True
            water[new] = not drain

    if levels is None:
        run = -np.inf if drain else np.inf
        while True:
            defender = ~invader(water)
            eligible = reservoir_connected(network, defender, def_res) & ~def_res
            conn = reservoir_connected(network, invader(water), inv_res)
            cand = conn[src] & eligible[dst] & np.isfinite(thr)
            if not cand.any():
                break
            p = thr[cand].min() if drain else thr[cand].max()
            hit = closure(eligible, lambda t, p=p: t == p)
            run = max(run, p) if drain else min(run, p)
            pcs.append(run * gamma)
            ss.append(vol[intl & water].sum() / vint)
            pore_pc[hit] = run * gamma
    else:
        lv = np.unique(np.asarray(levels, dtype=float))
        lv = lv if drain else lv[::-1]
        for level in lv:
            p = level / gamma
            defender = ~invader(water)
            eligible = reservoir_connected(network, defender, def_res) & ~def_res
            hit = closure(eligible, (lambda t, p=p: t <= p) if drain else (lambda t, p=p: t >= p))
            pcs.append(level)
            ss.append(vol[intl & water].sum() / vint)
            pore_pc[hit] = level
    air = ~water
    return {"pc": np.array(pcs), "saturation": np.array(ss), "water": water,
            "pore_pc": pore_pc,
            "trapped_water": water & ~reservoir_connected(network, water, bottom),
            "trapped_air": air & ~reservoir_connected(network, air, top)}


# --------------------------------------------------------------------------- sweeps protocol
def _components(m: int, a: np.ndarray, b: np.ndarray, keep: np.ndarray) -> np.ndarray:
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    g = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(m, m))
    return connected_components(g, directed=False)[1]


class _SweepsOracle:
    """The state of one naive sweeps run: the network's arrays, the switches, the phases
    (water, interface flags) and the rules of one sweep, unit by unit."""

    def __init__(self, network: PoreNetwork, direction: str, preset, initial_water,
                 initial_flags, switches):
        from .sweeps import SweepSwitches

        self.sw = sw = SweepSwitches.coerce(switches)
        self.conv = get_convention(preset)
        self.drain = direction == "drainage"
        self.m = m = network.n_pores
        self.top, self.bottom = network.pore_top, network.pore_bottom
        if initial_water is None:
            self.water = ~self.top if self.drain else self.bottom.copy()
        else:
            self.water = np.asarray(initial_water, dtype=bool).copy()
        self.flags = np.zeros(m, dtype=bool)
        if sw.persistent_flag and initial_flags is not None:
            self.flags = np.asarray(initial_flags, dtype=bool).copy()
        tp = network.throat_pores
        self.a, self.b = tp[:, 0], tp[:, 1]
        self.r_t = snap(network.throat_radius)
        self.wall_t = (np.asarray(network.throat_spheres) < 0).any(axis=1)
        wall_u = (np.asarray(network.pore_spheres) < 0).any(axis=1)
        self.closed = ~(network.throat_radius > 0)
        self.link = ~self.closed | sw.closed_throats_wet
        self.rp = None if network.pore_radius is None else snap(network.pore_radius)
        self.r_msp = (None if network.throat_radius_msp is None
                      else snap(network.throat_radius_msp))
        # neighbour lists in throat order (the order of the loops does not matter except
        # for the in-place drainage, which visits *units* in index order)
        self.nbrs: list[list[tuple[int, int]]] = [[] for _ in range(m)]
        for t in range(tp.shape[0]):
            self.nbrs[self.a[t]].append((int(self.b[t]), t))
            self.nbrs[self.b[t]].append((int(self.a[t]), t))
        self.cr, self.ca = _cosines(self.conv)
        self.counted = (~self.top & ~self.bottom & ~wall_u) if sw.walls_outside_saturation \
            else network.pore_internal
        self.vol = network.pore_volume
        self.pore_pc = np.full(m, np.nan)

    def drain_ok(self, t, j, p):            # air enters unit j through throat t at Pc/gamma p
        conv = self.conv
        if self.closed[t] or (self.sw.wall_faces_wet and self.wall_t[t]):
            return False
        if conv.drainage_radius == "inscribed":
            ok = self.r_t[t] > 0 and conv.drainage_factor * self.cr / self.r_t[t] <= p
        else:
            ok = self.r_msp[t] > 0 and conv.drainage_factor / self.r_msp[t] <= p
        if conv.drainage_body:
            ok = ok and self.rp[j] > 0 and conv.drainage_factor * self.cr / self.rp[j] <= p
        return ok

    def throat_ok(self, t, j, p):           # imbibition throat (flag) test into unit j
        if self.closed[t]:
            return self.sw.closed_throats_wet
        if self.sw.wall_faces_wet and self.wall_t[t]:
            return True
        if self.conv.imbibition_body == "pore" and self.rp[j] > 0:
            return True
        return self.conv.imbibition_factor * self.ca / self.r_t[t] >= p

    def body_ok(self, j, p):
        return self.rp[j] <= 0 or self.conv.imbibition_factor * self.ca / self.rp[j] >= p

    def connected(self, phase_water: bool, reservoir):
        ph = self.water if phase_water else ~self.water
        lab = _components(self.m, self.a, self.b, self.link & ph[self.a] & ph[self.b])
        good = set(lab[ph & reservoir].tolist())
        return np.array([bool(ph[u]) and lab[u] in good for u in range(self.m)])

    def drainage_sweep(self, p, level, elig, ac) -> bool:
        """One drainage sweep at Pc/gamma p; True if a unit drained."""
        sw, water, bottom = self.sw, self.water, self.bottom
        now: set[int] = set()
        changed = False
        for u in range(self.m):
            if water[u] or not (sw.unconnected_air_sources or ac[u]
                                or (sw.in_place_drainage and u in now)):
                continue
            for j, t in self.nbrs[u]:
                if water[j] and not bottom[j] and elig[j] and self.drain_ok(t, j, p):
                    if sw.in_place_drainage:
                        water[j] = False
                        self.pore_pc[j] = level
                        changed = True
                    now.add(j)
        if not sw.in_place_drainage:
            for j in now:
                water[j] = False
                self.pore_pc[j] = level
                changed = True
        return changed

    def imbibition_sweep(self, p, level, elig, wc) -> bool:
        """One imbibition sweep at Pc/gamma p (flag, then fill); True if anything changed."""
        sw, water, flags = self.sw, self.water, self.flags
        new = set()
        for u in range(self.m):
            if not (water[u] and wc[u]):
                continue
            for j, t in self.nbrs[u]:
                if (not water[j] and not self.top[j] and elig[j] and self.throat_ok(t, j, p)
                        and not flags[j]):
                    flags[j] = True
                    new.add(j)
        changed = False
        if sw.persistent_flag:
            changed = bool(new)
            cand = [j for j in range(self.m) if flags[j]]
        else:
            cand = sorted(new)
        for j in cand:
            if self.body_ok(j, p):
                flags[j] = False
                water[j] = True
                self.pore_pc[j] = level
                changed = True
        if not sw.persistent_flag:
            flags[:] = False
        return changed

    def level(self, level, gamma) -> float:
        """Sweep at one Pc level until nothing changes (or the cap); the saturation after."""
        p = level / gamma
        nsweep = 0
        at_start = None
        while True:
            nsweep += 1
            wc, ac = self.connected(True, self.bottom), self.connected(False, self.top)
            if at_start is None:
                at_start = (wc if self.drain else ac).copy()
            elig = (wc if self.drain else ac) if self.sw.per_sweep_connectivity else at_start
            if self.drain:
                changed = self.drainage_sweep(p, level, elig, ac)
            else:
                changed = self.imbibition_sweep(p, level, elig, wc)
            if not changed or (self.sw.sweep_cap and nsweep >= self.sw.max_sweeps):
                break
        c = self.counted
        return self.vol[c & self.water].sum() / self.vol[c].sum()


def naive_sweeps(network: PoreNetwork, direction: str, levels, *, preset="paper",
                 gamma: float = 0.072, initial_water: np.ndarray | None = None,
                 initial_flags: np.ndarray | None = None, switches=None) -> dict:
    """The sweeps protocol (granpore.invasion.sweeps) written plainly: one Python loop per
    sweep over the units in index order, connectivity by scipy connected components over the
    throat list, thresholds from the radii unit by unit. Slow; for tests.

    Returns pc (levels in process order), saturation, water, flags, pore_pc."""
    run = _SweepsOracle(network, direction, preset, initial_water, initial_flags, switches)
    lv = np.unique(np.asarray(levels, dtype=float))
    lv = lv if run.drain else lv[::-1]
    ss = [run.level(level, gamma) for level in lv]
    return {"pc": lv, "saturation": np.array(ss), "water": run.water, "flags": run.flags,
            "pore_pc": run.pore_pc}


def reachable(n_units: int, sources: np.ndarray, edge_src: np.ndarray, edge_dst: np.ndarray,
              edge_mask: np.ndarray) -> np.ndarray:
    """Units reachable from `sources` along directed edges (scipy breadth-first search).

    Parameters
    ----------
    n_units : int
        Number of units M.
    sources : (M,) bool
        Start units (reachable themselves).
    edge_src, edge_dst : (E,) int
        Directed edges edge_src[k] -> edge_dst[k] (unit indices).
    edge_mask : (E,) bool
        The edges that may be followed.

    Returns
    -------
    (M,) bool
        Every unit joined to a source by a path of followed edges, the sources included.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import breadth_first_order

    m = int(n_units)
    sources = np.asarray(sources, dtype=bool)
    edge_mask = np.asarray(edge_mask, dtype=bool)
    # one extra node m, linked to every source: one search from it finds them all
    u = np.concatenate([np.full(int(sources.sum()), m), np.asarray(edge_src)[edge_mask]])
    v = np.concatenate([np.flatnonzero(sources), np.asarray(edge_dst)[edge_mask]])
    g = coo_matrix((np.ones(u.size, np.int8), (u, v)), shape=(m + 1, m + 1)).tocsr()
    order = breadth_first_order(g, m, directed=True, return_predecessors=False)
    out = np.zeros(m + 1, dtype=bool)
    out[order] = True
    return out[:m]


def yade_steps(network: PoreNetwork, levels_drainage, levels_imbibition,
               preset: str | Convention = "paper", *, gamma: float = 0.072,
               closed: np.ndarray | None = None,
               air_trapping: bool = True) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Primary drainage then main imbibition as Yade's TwoPhaseFlowEngine runs them.

    An emulator of ``TwoPhaseFlowEngine::invasion1`` (Yade, pkg/pfv/TwoPhaseFlowEngine.cpp,
    2014-2016; the code of Sweijen et al. 2016), written with scipy graph searches,
    independently of the heap / union-find engine of `granpore.invasion`. At each Pc level
    every unit reachable from the invading phase's reservoir-connected units through
    invadable throats is invaded at once (``invasionSingleCell``, recursive; trapped clusters
    of the invading phase merge when reached); then reservoir connectivity is recomputed
    through every open throat, whatever its entry pressure (``WResRecursion`` /
    ``NWResRecursion``), and the rest is trapped (``checkTrap``); a trapped cluster is never
    invaded again. Zero-radius throats neither invade nor link (as in `granpore.invasion`).
    With nothing closed and air trapping on, this is the step protocol
    (``drainage(net, pc=levels)`` then ``imbibition(..., pc=levels)``) and must give the same
    saturations.

    Parameters
    ----------
    network : PoreNetwork
        The network; reservoirs ``pore_top`` (air) and ``pore_bottom`` (water).
    levels_drainage, levels_imbibition : array_like of float
        Capillary pressures [Pa] of the drainage levels (in the order run, normally
        ascending) and of the imbibition levels (normally descending).
    preset : str or Convention, default 'paper'
        Entry criteria (`granpore.invasion.conventions.directed_thresholds`).
    gamma : float, default 0.072
        Surface tension [N/m]; levels are compared with thresholds in Pc / gamma [1/m].
    closed : (T,) bool, optional
        Throats closed to invasion that still link a phase in the trapping check (Yade's
        negative radii of facets with a wall vertex).
    air_trapping : bool, default True
        False: air is never trapped (all air counts as connected to its reservoir).

    Returns
    -------
    dict
        ``{"drainage": (levels [Pa], S), "imbibition": (levels [Pa], S)}``, S the water
        saturation [-] of the internal units (``pore_internal``, volume-weighted) after each
        level.

    References
    ----------
    Sweijen, Nikooee, Hassanizadeh & Chareyre (2016), Transport in Porous Media
    113:207-226; Yade, TwoPhaseFlowEngine (Chareyre et al.), https://yade-dem.org.
    """
    from .conventions import directed_thresholds

    conv = get_convention(preset)
    m, tp = network.n_pores, network.throat_pores
    top, bottom = network.pore_top, network.pore_bottom
    fixed = top | bottom
    nt = len(tp)
    eu = np.concatenate([tp[:, 0], tp[:, 1]])
    ev = np.concatenate([tp[:, 1], tp[:, 0]])
    et = np.concatenate([np.arange(nt), np.arange(nt)])
    thr_d = directed_thresholds(network, conv, "drainage", ev, et)     # Pc / gamma [1/m]
    thr_i = directed_thresholds(network, conv, "imbibition", ev, et)
    shut = np.zeros(nt, dtype=bool) if closed is None else np.asarray(closed, dtype=bool)
    ok = ~shut[et] & (network.throat_radius[et] > 0)
    inside, vol = network.pore_internal, network.pore_volume

    def sat(w):
        return float(vol[inside & w].sum() / vol[inside].sum())

    def connected(w):
        res_a = reservoir_connected(network, ~w, top) if air_trapping else ~w
        return reservoir_connected(network, w, bottom), res_a

    water = ~top
    out = {}
    for proc, levels in (("drainage", levels_drainage), ("imbibition", levels_imbibition)):
        res_w, res_a = connected(water)
        s = []
        for pc in levels:
            k = pc / gamma          # compared in Pc / gamma, as granpore.invasion does
            if proc == "drainage":
                target = water & res_w & ~fixed           # untrapped water
                merge = ~water & ~res_a & ~fixed          # trapped air rejoins
                em = ok & ((target[ev] & (thr_d <= k)) | merge[ev])
                water = water & ~reachable(m, res_a, eu, ev, em)
            else:
                target = ~water & res_a & ~fixed          # untrapped air
                merge = water & ~res_w & ~fixed           # trapped water rejoins
                em = ok & ((target[ev] & (thr_i >= k)) | merge[ev])
                water = water | reachable(m, res_w, eu, ev, em)
            res_w, res_a = connected(water)
            s.append(sat(water))
        out[proc] = (np.asarray(levels, dtype=float), np.asarray(s))
    return out
