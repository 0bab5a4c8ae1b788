"""Naive forward oracle of the invasion rules, for tests only (O(N^2): re-labels every event).

Written from the rules, independently of the heap / union-find engine: after every single
event both phases are re-labelled from scratch (scipy connected_components) and the frontier
is searched by brute force over all throats. Thresholds are recomputed here from the radii.

Event protocol: find the extreme threshold p among half-edges from reservoir-connected
invader into reservoir-connected defender; invade every such target at exactly p, repeat
(closure at p, invader connectivity re-labelled after each round, defender eligibility frozen
at the start of the event); record (running extreme of p, S); re-label. Step protocol: for
each level, the same closure with every threshold reached at that level, then re-label.
"""

from __future__ import annotations

import numpy as np

from ..network.core import PoreNetwork
from .conventions import Convention, get_convention, snap


def _connected(network: PoreNetwork, phase: np.ndarray, reservoir: np.ndarray) -> np.ndarray:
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
    for k in range(src.size):                      # deliberately plain
        j = dst[k]
        if direction == "drainage":
            r = rij[k] if conv.drainage_radius == "inscribed" else rmsp[tt[k]]
            if conv.drainage_body:
                r = min(r, rp[j])
            out[k] = conv.drainage_factor / r if r > 0 else np.inf
        else:
            r = rp[j]
            if conv.imbibition_body == "max" or r <= 0:
                r = max(r, rij[k])
            out[k] = conv.imbibition_factor / r
    return src, dst, out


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
            conn = _connected(network, invader(water), inv_res)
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
            eligible = _connected(network, defender, def_res) & ~def_res
            conn = _connected(network, invader(water), inv_res)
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
            eligible = _connected(network, defender, def_res) & ~def_res
            hit = closure(eligible, (lambda t, p=p: t <= p) if drain else (lambda t, p=p: t >= p))
            pcs.append(level)
            ss.append(vol[intl & water].sum() / vint)
            pore_pc[hit] = level
    air = ~water
    return {"pc": np.array(pcs), "saturation": np.array(ss), "water": water,
            "pore_pc": pore_pc,
            "trapped_water": water & ~_connected(network, water, bottom),
            "trapped_air": air & ~_connected(network, air, top)}
