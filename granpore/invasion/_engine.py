"""Numba kernels of the exact invasion: heap invasion percolation + reverse-time union-find.

Imported lazily (numba compile is cached on disk, ``cache=True``); see ``algorithm.py`` for
the method and the proof sketch.

Terms: the *invader* is the phase entering (air in drainage), the *defender* the phase
displaced. ``key[e]`` is the threshold for the invader to enter ``nbr[e]`` from the source
unit of half-edge ``e``; the smallest key is invaded first (drainage: +Pc/gamma, imbibition:
-Pc/gamma). Groups are maximal sets invaded at one key (exact ties, closed under ties); in
level mode (the step protocol) keys are level indices and a group is one whole level.
"""

from __future__ import annotations

import numpy as np

from .._numba import njit


@njit(cache=True)
def _push(h, n, k, v):
    """Push (key k, unit v) on the 4-ary min-heap stored interleaved in h; return new size."""
    i = n
    while i > 0:
        p = (i - 1) >> 2
        if h[2 * p] <= k:
            break
        h[2 * i] = h[2 * p]
        h[2 * i + 1] = h[2 * p + 1]
        i = p
    h[2 * i] = k
    h[2 * i + 1] = v
    return n + 1


@njit(cache=True)
def _pop(h, n):
    """Remove the top (read h[0], h[1] first); return the new size."""
    n -= 1
    if n == 0:
        return 0
    k = h[2 * n]
    v = h[2 * n + 1]
    i = 0
    while True:
        c = 4 * i + 1
        if c >= n:
            break
        b = c
        bk = h[2 * c]
        e = min(c + 4, n)
        for j in range(c + 1, e):
            if h[2 * j] < bk:
                bk = h[2 * j]
                b = j
        if k <= bk:
            break
        h[2 * i] = bk
        h[2 * i + 1] = h[2 * b + 1]
        i = b
    h[2 * i] = k
    h[2 * i + 1] = v
    return n


@njit(cache=True)
def _reservoir_tree(indptr, nbr, edge_open, invader0, def_res, queue):
    """Breadth-first tree of the defender phase grown from its reservoir at the start of a
    run: tree[u] = next unit towards the reservoir (-2 reservoir units, -1 not linked) and
    dist[u] = hops to the reservoir (a lower bound of it later, as the defender only shrinks)."""
    m = invader0.shape[0]
    tree = np.full(m, -1, dtype=np.int64)
    dist = np.full(m, np.iinfo(np.int64).max, dtype=np.int64)
    qn = 0
    for u in range(m):
        if def_res[u] and not invader0[u]:
            tree[u] = -2
            dist[u] = 0
            queue[qn] = u
            qn += 1
    qh = 0
    while qh < qn:
        x = queue[qh]
        qh += 1
        for e in range(indptr[x], indptr[x + 1]):
            y = nbr[e]
            if edge_open[e] and tree[y] == -1 and not invader0[y]:
                tree[y] = x
                dist[y] = dist[x] + 1
                queue[qn] = y
                qn += 1
    return tree, dist


@njit(cache=True)
def _tree_linked(y, g, tree, inv, inv_group, walked, stamp):
    """True if y's path in the reservoir tree is intact at the start of group g (no unit on
    it invaded before g). Units found on a broken path are marked walked[] = stamp, so one
    search walks every unit at most once."""
    x = y
    while True:
        p = tree[x]
        if p == -2:
            return True
        if p == -1 or walked[p] == stamp or (inv[p] and inv_group[p] != g):
            walked[x] = stamp
            return False
        walked[x] = stamp
        x = p


@njit(cache=True)
def _component_check(v, g, indptr, nbr, edge_open, inv, inv_group, def_res, tree, dist, mark,
                     walked, stamp, queue, pred, limit):
    """Is v's defender cluster at the start of group g linked to the defender reservoir?

    Depth-first search over defender units not invaded before g, trying the neighbour nearest
    to the reservoir first (`dist`), that stops at the first unit whose reservoir-tree path is
    still intact (a certificate; the path found is then written into the tree). Returns
    (answer, size): 0 trapped (the cluster is queue[:size]), 1 linked, 2 unknown (the search
    passed `limit` units).
    """
    if _tree_linked(v, g, tree, inv, inv_group, walked, stamp):
        return 1, 0
    stack = queue[limit:]
    queue[0] = v
    mark[v] = stamp
    qn = 1
    stack[0] = v
    sp = 1
    cand = np.empty(8, dtype=np.int64)
    while sp > 0:
        sp -= 1
        x = stack[sp]
        nc = 0
        for e in range(indptr[x], indptr[x + 1]):
            if not edge_open[e]:
                continue
            y = nbr[e]
            if mark[y] == stamp:
                continue
            if inv[y] and inv_group[y] != g:
                continue
            if def_res[y] or _tree_linked(y, g, tree, inv, inv_group, walked, stamp):
                nxt = y                       # repair the tree along v ... x -> y
                cur = x
                while True:
                    tree[cur] = nxt
                    if cur == v:
                        break
                    nxt = cur
                    cur = pred[cur]
                return 1, qn
            mark[y] = stamp
            pred[y] = x
            queue[qn] = y
            qn += 1
            if qn >= limit:
                return 2, qn
            if nc < 8:
                cand[nc] = y
                nc += 1
            else:
                stack[sp] = y
                sp += 1
        # push the candidates farthest first, so the nearest to the reservoir is tried next
        for a in range(1, nc):
            y = cand[a]
            b = a - 1
            while b >= 0 and dist[cand[b]] < dist[y]:
                cand[b + 1] = cand[b]
                b -= 1
            cand[b + 1] = y
        for a in range(nc):
            stack[sp] = cand[a]
            sp += 1
    return 0, qn


@njit(cache=True)
def nontrapping_invasion(indptr, nbr, key, edge_open, invader0, active0, blocked0, def_res, clus,
                         clus_ptr, clus_units, hint, level_mode, limit, counters):
    """Invasion percolation ignoring defender trapping formed during the run.

    invader0  (M,) initial invader phase;  active0 (M,) invader connected to its reservoir
    blocked0  (M,) defender units never invadable (already trapped, or defender reservoir)
    def_res   (M,) defender reservoir units
    clus      (M,) id of the inactive (trapped) invader cluster of a unit, else -1;
              clus_ptr / clus_units list the members of each cluster
    hint      (M,) units believed to be trapped when invaded (used when the local search
              below is inconclusive)
    limit     size limit of the local search that decides, before an invaded unit activates
              a trapped invader cluster, whether that unit was itself trapped
    counters  (5,) int64, incremented: checks found trapped / linked / unknown, units
              visited, linked by the tree certificate alone
    Returns (order, gstart, gkey, act_group): units in invasion order, group g = order[
    gstart[g]:gstart[g+1]] at key gkey[g]; act_group[c] = group at which inactive cluster c
    was activated (-1 never).
    """
    m = invader0.shape[0]
    ne = nbr.shape[0]
    inv = invader0.copy()
    blocked = blocked0.copy()
    inv_group = np.full(m, -1, dtype=np.int64)
    best = np.full(m, np.inf)
    h = np.empty(2 * (ne + 1), dtype=np.float64)   # unit ids stored exactly as float64
    stack = np.empty(ne + m + 1, dtype=np.int64)
    order = np.empty(m, dtype=np.int64)
    gstart = np.empty(m + 1, dtype=np.int64)
    gkey = np.empty(m, dtype=np.float64)
    mark = np.zeros(m, dtype=np.int64)
    walked = np.zeros(m, dtype=np.int64)
    queue = np.empty(max(m + 1, 2 * limit + 8), dtype=np.int64)
    pred = np.empty(1, dtype=np.int64)
    stamp = 0
    nclus = clus_ptr.shape[0] - 1
    tree = np.empty(1, dtype=np.int64)
    dist = np.empty(1, dtype=np.int64)
    if nclus > 0:
        tree, dist = _reservoir_tree(indptr, nbr, edge_open, invader0, def_res, queue)
        pred = np.empty(m, dtype=np.int64)
    act_group = np.full(nclus, -1, dtype=np.int64)
    n = 0
    for u in range(m):
        if active0[u]:
            for e in range(indptr[u], indptr[u + 1]):
                w = nbr[e]
                if edge_open[e] and not inv[w] and not blocked[w] and key[e] < best[w]:
                    best[w] = key[e]
                    n = _push(h, n, key[e], w)
    ninv = 0
    ng = 0
    while n > 0:
        k = h[0]
        sp = 0
        while n > 0 and h[0] == k:
            w = np.int64(h[1])
            n = _pop(h, n)
            if not inv[w] and not blocked[w]:
                stack[sp] = w
                sp += 1
        if sp == 0:
            continue
        gstart[ng] = ninv
        gkey[ng] = k
        while sp > 0:
            sp -= 1
            v = stack[sp]
            if inv[v] or blocked[v]:
                continue
            inv[v] = True
            inv_group[v] = ng
            order[ninv] = v
            ninv += 1
            # expand from v; a trapped invader cluster next to v joins the source if v was
            # really invaded (decided by a local search, else by the hint)
            decided = -1
            for e in range(indptr[v], indptr[v + 1]):
                w = nbr[e]
                if not edge_open[e]:
                    continue
                if inv[w]:
                    c = clus[w]
                    if c < 0 or act_group[c] >= 0:
                        continue
                    if decided < 0:
                        stamp += 1
                        decided, qn = _component_check(v, ng, indptr, nbr, edge_open, inv,
                                                       inv_group, def_res, tree, dist, mark,
                                                       walked, stamp, queue, pred, limit)
                        counters[decided] += 1
                        counters[3] += qn
                        if qn == 0:
                            counters[4] += 1
                        if decided == 0:
                            for j in range(qn):
                                if not inv[queue[j]]:
                                    blocked[queue[j]] = True
                        elif decided == 2:
                            decided = 0 if hint[v] else 1
                    if decided == 0:
                        continue
                    act_group[c] = ng
                    for j in range(clus_ptr[c], clus_ptr[c + 1]):
                        x = clus_units[j]
                        for f in range(indptr[x], indptr[x + 1]):
                            y = nbr[f]
                            if edge_open[f] and not inv[y] and not blocked[y]:
                                kf = key[f]
                                if kf == k or (level_mode and kf < k):
                                    stack[sp] = y
                                    sp += 1
                                elif kf < best[y]:
                                    best[y] = kf
                                    n = _push(h, n, kf, y)
                    continue
                if blocked[w]:
                    continue
                kf = key[e]
                if kf == k or (level_mode and kf < k):
                    stack[sp] = w
                    sp += 1
                elif kf < best[w]:
                    best[w] = kf
                    n = _push(h, n, kf, w)
        ng += 1
    gstart[ng] = ninv
    return order[:ninv], gstart[:ng + 1], gkey[:ng], act_group


@njit(cache=True)
def _find(parent, x):
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@njit(cache=True)
def _union(parent, size, a, b):
    a = _find(parent, a)
    b = _find(parent, b)
    if a == b:
        return
    if size[a] < size[b]:
        a, b = b, a
    parent[b] = a
    size[a] += size[b]


@njit(cache=True)
def reverse_trapping(indptr, nbr, edge_open, invader0, def_res, order, gstart, clus, nclus):
    """Replay the groups backwards with a union-find of defender units (Sheppard et al. 1999).

    Returns (ok, trapped_end, real): ok[i] True where order[i] was really invaded (its
    defender cluster at the start of its group reaches the defender reservoir); trapped_end
    (M,) defender units trapped at the end; real[c] the first group with a real invasion next
    to inactive invader cluster c (int64 max: none).
    """
    m = invader0.shape[0]
    res = m
    parent = np.arange(m + 1, dtype=np.int32)
    size = np.ones(m + 1, dtype=np.int32)
    present = ~invader0
    for i in range(order.shape[0]):
        present[order[i]] = False
    for u in range(m):
        if present[u]:
            if def_res[u]:
                _union(parent, size, u, res)
            for e in range(indptr[u], indptr[u + 1]):
                w = nbr[e]
                if w > u and edge_open[e] and present[w]:
                    _union(parent, size, u, w)
    trapped_end = np.zeros(m, dtype=np.bool_)
    r = _find(parent, res)
    for u in range(m):
        if present[u] and _find(parent, u) != r:
            trapped_end[u] = True
    ok = np.zeros(order.shape[0], dtype=np.bool_)
    real = np.full(nclus, np.iinfo(np.int64).max, dtype=np.int64)
    ng = gstart.shape[0] - 1
    for g in range(ng - 1, -1, -1):
        for i in range(gstart[g], gstart[g + 1]):
            present[order[i]] = True
        for i in range(gstart[g], gstart[g + 1]):
            u = order[i]
            for e in range(indptr[u], indptr[u + 1]):
                w = nbr[e]
                if edge_open[e] and present[w]:
                    _union(parent, size, u, w)
        r = _find(parent, res)
        for i in range(gstart[g], gstart[g + 1]):
            u = order[i]
            if _find(parent, u) == r:
                ok[i] = True
                if nclus > 0:
                    for e in range(indptr[u], indptr[u + 1]):
                        c = clus[nbr[e]]
                        if c >= 0 and edge_open[e]:
                            real[c] = g
            else:
                trapped_end[u] = True
    return ok, trapped_end, real


@njit(cache=True)
def first_mismatch(act_group, real):
    """First group where a trapped invader cluster was activated differently from the rule:
    only through units that were in fact trapped, or touched by a real invasion but left
    inactive (a wrong hint). -1 if every activation is right."""
    big = np.iinfo(np.int64).max
    bad = big
    for c in range(act_group.shape[0]):
        g = act_group[c] if act_group[c] >= 0 else big
        if real[c] != g:
            bad = min(bad, min(g, real[c]))
    return -1 if bad == big else bad


@njit(cache=True)
def phase_labels(indptr, nbr, edge_open, invader, inv_res, def_res):
    """Union-find labels of both phases over open throats; the reservoir units of each phase
    share one extra node (M: invader reservoir, M+1: defender reservoir).
    Returns (root (M,), inv_connected (M,), def_connected (M,))."""
    m = invader.shape[0]
    parent = np.arange(m + 2, dtype=np.int32)
    size = np.ones(m + 2, dtype=np.int32)
    for u in range(m):
        if inv_res[u] and invader[u]:
            _union(parent, size, u, m)
        if def_res[u] and not invader[u]:
            _union(parent, size, u, m + 1)
        for e in range(indptr[u], indptr[u + 1]):
            w = nbr[e]
            if w > u and edge_open[e] and invader[w] == invader[u]:
                _union(parent, size, u, w)
    ri = _find(parent, m)
    rd = _find(parent, m + 1)
    root = np.empty(m, dtype=np.int32)
    inv_conn = np.zeros(m, dtype=np.bool_)
    def_conn = np.zeros(m, dtype=np.bool_)
    for u in range(m):
        r = _find(parent, u)
        root[u] = r
        if invader[u]:
            inv_conn[u] = r == ri
        else:
            def_conn[u] = r == rd
    return root, inv_conn, def_conn
