"""Exact quasi-static invasion with trapping of both phases, in O(N log N) per pass.

Rule (one process; the *invader* enters from its reservoir, the *defender* leaves to its
own): an invader unit connected to the invader reservoir invades a defender unit w through
an open throat when the threshold of that half-edge is reached, provided w's defender cluster
still reaches the defender reservoir. Events are taken in invasion-percolation order (lowest
key first); all half-edges at exactly the same key, closed under further equal keys, form one
event (a *group*), with trapping frozen at the start of the group, so ties do not depend on
input order. A trapped invader cluster (from the initial state) rejoins as soon as an invaded
unit touches it. Defender clusters cut off from their reservoir are trapped for the rest of
the process.

Method:
1. ``nontrapping_invasion`` - heap invasion percolation that ignores defender trapping
   formed during the run. A trapped defender cluster is enclosed by invader (or closed
   throats), so invading it gives access to nothing new, and the true events are the
   non-trapping events restricted to units still connected when their group starts
   (Sheppard et al. 1999, J. Phys. A 32 L521). The one exception: a unit invaded only
   because trapping is ignored (in truth trapped) touching a trapped *invader* cluster
   (main drainage: air trapped by the preceding imbibition; main imbibition: residual water)
   must not reconnect it. So before an invaded unit activates such a cluster, the run decides
   whether that unit was really invaded: a certificate walk along a reservoir tree of the
   defender, else a depth-first search (nearest-to-reservoir first) over the defender at the
   start of the group. The search is exact when it ends within SEARCH_LIMIT units; past that
   it falls back on a hint from a previous pass (default: linked).
2. ``reverse_trapping`` - replays the groups backwards, adding defender units to a
   union-find, and marks which non-trapping invasions were real (exact, whatever step 1
   guessed).
3. Verification: every activation is compared with the rule using step 2's exact trapping.
   The first wrong one (possible only after an inconclusive search) restarts the run from the
   exact state before it, with the hints learnt; it cannot repeat, so the loop ends.
   Primary processes have no trapped invader cluster: no search, no restart. Restarts and
   search counts are reported in ``Curve.stats``.

Cost: heap O(E log E), union-finds O(E alpha(E)); a search either finds a trapped defender
cluster (each is found once and blocked: O(N) in all) or activates an invader cluster (once
each), and is bounded by SEARCH_LIMIT units.

Level mode (the paper's Pc-step protocol) is the same engine with keys quantised to level
indices and a group = everything invadable at one level, trapping evaluated after the level
(OpenPNM's ``Drainage`` + ``apply_trapping`` semantics).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import Topology

#: size of the local search deciding whether an invaded unit was trapped before it may
#: activate a trapped invader cluster; larger clusters fall back to hints + verification
SEARCH_LIMIT = 65536


@dataclass
class Groups:
    """Invasion events: group g invaded units[start[g]:start[g+1]] at key[g]."""

    key: np.ndarray           # (G,) float64
    start: np.ndarray         # (G+1,) int64
    units: np.ndarray         # (n,) int64, really invaded units, group by group
    trapped_defender: np.ndarray  # (M,) bool, defender cut off from its reservoir at the end
    trapped_invader: np.ndarray   # (M,) bool, invader cut off from its reservoir at the end
    restarts: int
    searches: dict


def solve(topo: Topology, key: np.ndarray, edge_open: np.ndarray, invader0: np.ndarray,
          inv_res: np.ndarray, def_res: np.ndarray, level_mode: bool) -> Groups:
    """Run one process from the phase field `invader0` (True = invading phase)."""
    from . import _engine

    invader = invader0.copy()
    hint = np.zeros(invader.size, dtype=bool)
    keys: list[np.ndarray] = []
    members: list[np.ndarray] = []
    counts: list[np.ndarray] = []
    restarts = 0
    counters = np.zeros(5, dtype=np.int64)
    while True:
        if np.array_equal(invader, inv_res):
            # primary process: the invader is its reservoir, all connected; defender units
            # already cut off need no blocking (the reverse pass finds them trapped)
            lab, inv_conn = None, invader
            blocked = def_res
            trapped_inv = np.zeros_like(invader)
        else:
            lab, inv_conn, def_conn = _engine.phase_labels(topo.indptr, topo.nbr, edge_open,
                                                           invader, inv_res, def_res)
            blocked = (~invader & ~def_conn) | def_res
            trapped_inv = invader & ~inv_conn
        clus = np.full(topo.n_pores, -1, dtype=np.int64)
        if trapped_inv.any():
            roots, ids = np.unique(lab[trapped_inv], return_inverse=True)
            clus[trapped_inv] = ids
            units = np.flatnonzero(trapped_inv)
            clus_units = units[np.argsort(ids, kind="stable")]
            clus_ptr = np.zeros(roots.size + 1, dtype=np.int64)
            np.cumsum(np.bincount(ids, minlength=roots.size), out=clus_ptr[1:])
        else:
            clus_units = np.zeros(0, dtype=np.int64)
            clus_ptr = np.zeros(1, dtype=np.int64)
        nclus = clus_ptr.size - 1
        order, gstart, gkey, act = _engine.nontrapping_invasion(
            topo.indptr, topo.nbr, key, edge_open, invader, inv_conn, blocked, def_res, clus,
            clus_ptr, clus_units, hint, level_mode, SEARCH_LIMIT, counters)
        ok, trapped_def, real = _engine.reverse_trapping(topo.indptr, topo.nbr, edge_open,
                                                         invader, def_res, order, gstart, clus,
                                                         nclus)
        bad = _engine.first_mismatch(act, real) if nclus else -1
        ng = gkey.size if bad < 0 else int(bad)
        cut = gstart[ng]
        gid = np.repeat(np.arange(ng), np.diff(gstart[:ng + 1]))
        really = ok[:cut]
        cnt = np.bincount(gid[really], minlength=ng)
        keep = cnt > 0
        keys.append(gkey[:ng][keep])
        counts.append(cnt[keep])
        members.append(order[:cut][really])
        if bad < 0:
            break
        restarts += 1
        hint[order] = ~ok
        invader = invader.copy()
        invader[order[:cut][really]] = True
    never = np.zeros(nclus + 1, dtype=bool)
    never[:nclus] = act < 0
    trapped_invader = trapped_inv & never[np.where(clus >= 0, clus, nclus)]
    k = np.concatenate(keys)
    c = np.concatenate(counts)
    start = np.zeros(c.size + 1, dtype=np.int64)
    np.cumsum(c, out=start[1:])
    return Groups(k, start, np.concatenate(members).astype(np.int64), trapped_def,
                  trapped_invader, restarts,
                  dict(zip(("trapped", "linked", "unknown", "visited", "certified"),
                           counters.tolist())))
