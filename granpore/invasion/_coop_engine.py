"""Numba kernel of cooperative imbibition: an event heap with lazy invalidation and exact
trapping kept by support levels (rules in `granpore.invasion.cooperative`).

Terms. Pores p (units, or merged groups of units), throats t, units u (tetrahedra: the
geometry of the mechanisms is per unit), edges e (global ids of sphere pairs). kappa =
Pc / gamma [1/m]. A pore's candidates are the critical kappa of every enabled criterion whose
preconditions hold (body through each water face; (c) meniscus-ring per face corner; (b) two
menisci per edge); a throat's are its ring-merger corners (d). Preconditions only become true
as water spreads, so each candidate is offered once, when the change that makes it
available happens (the pores and throats around the edges and faces that changed are
re-examined); a popped entry is dropped when its pore is no longer air or is trapped, or its
throat is filled or has water on a side (lazy invalidation). The heap is indexed: it holds
each pore and throat once, at its largest candidate offered so far (an offer above it
raises it in place), so it pops exactly the entries a heap of every candidate would pop
first, the others being invalid by then (a pore or throat, once invalid, stays so). The
ring-merger corners (d), whose kd are fixed, are not offered: the loop sweeps them in falling
kd beside the heap (a level opens at the larger of the two), testing each corner itself when
it reaches it, and only a corner that becomes available after the sweep has passed it goes
to the heap, where it fires at once as any late candidate does (each edge lists its corners
in sweep order, so a new ring reads only the passed ones). A pore fills at its first valid
entry, i.e. at its largest available candidate, and within a level by any candidate equal
to the level (as today's engine does with its per-throat thresholds).

Levels. The largest valid threshold p opens a level; every event at exactly p is applied,
also those that become available during the level (closure at p); entries above p that
appear during the level wait for the next one (their Pc has passed: they fire at once, at
the running minimum). Eligibility of the air (trapping) is frozen for the level, and a
throat's snap-off needs both its pores air at the level's start: the naive oracle
`cooperative_reference` applies the same rule round by round.

Trapping. Every air pore linked to the top reservoir keeps a support level: a top pore is
supported; any other is supported by an air neighbour (open link, no filled throat between)
of lower level that is itself supported, so following supports downhill reaches the top.
The levels start as the order in which the air joins a widest-path tree grown from the top
pores (level 0), always from the pore expected to stay air longest (smallest body
threshold, in 1024 log-spaced classes): the pores expected to fill early join last, and
filling them takes nobody's support. With ring merger (d), whose snap-offs cut links
inside the air, the tree is grown over the links instead, always adding the link expected
to stay open longest (until its far pore fills or its throat closes, whichever comes
first), so that snap-offs too tend to cut the links it added last (trapping steps at
40,000 spheres, main imbibition: 2.5 M -> 0.49 M). A level is a place in the joining
order, not a depth in the tree, so every neighbour that joined before a pore supports it,
not only its parent (trapping steps at 4000 spheres, merged primary imbibition: 5.1k ->
3.2k with (c), 7.2k -> 4.6k with (d)). The trees' keys (log classes per pore and per
link) are fixed per network and convention (`support_classes`, computed once with the body
thresholds). After each level, the air neighbours of what changed are checked, only those
of higher level than the pore that filled (or, for a closed throat, its higher-level side):
a pore is supported only from below, so no other can have lost its support there (trapping
steps in primary imbibition with (c) at 4000 spheres, with depths for levels: 66k -> 40k).
Water and trapped air carry level NO_LEVEL, so the support test reads one table. A pore that
has lost its support passes the check on to its neighbours of higher level (a worklist),
and the pores left unsupported are resolved exactly: each of their pieces is searched
breadth first through unsupported pores only, until it meets a supported pore (its pores
get new levels, breadth first from there) or runs out (a trapped piece). Cost: a few checks
per event plus the unsupported pores, so the run is O(N log N) in practice (the heap).

Implementation. `cooperative_run` allocates every buffer at its final size (the heap holds
each candidate once, so nothing grows in the loop) and `_run` works on borrowed views of
them (`granpore._numba.borrowed`): the helpers below take many arrays, and numba's atomic
reference counting of those arguments took a third of the run before. The run is bound by
the latency of loads from tables larger than the core's cache, so what one event reads is
kept together: a pore's phase is one byte (WATER, TRAPPED, TOP, CONNW: one read where
three or four tables were), an edge's byte tells whether it has a ring, whether it has a
(c) list at all (most edges have none, and their list headers are not read) and whether
the sweep has passed one of its (d) corners (else its (d) list is not read),
each pore lists the edges of its units once (a merged pore's units share most of theirs),
everything about a throat side is stored by half-edge, in the order of the pore CSR (the
body threshold, the state byte: body offered, has a finite kc, each corner's (c) offered;
the (c) kc and ring edges of the face's corners), so the faces a filling opens are read
from a few contiguous lines, and the water volume after each level is summed once after
the loop. The per-edge (c) lists carry what their tests read (pore, threshold), the (d)
lists are records (rank, corner, partner edge, the throat's two pores: the phases are
tested before any per-throat table is read), read only for an edge one of whose corners
the sweep has passed (the sweep marks both face edges of each corner it passes, in their
bytes, which it reads anyway), and the trapping walks the same half-edges. The sweep's
stream has one 32-byte row per corner with all its test and a closure read (face edges,
pores, the throat's half-edges, the face's third edge, the throat), and a late corner's
throat has one row of its half-edges and face edges. Every index array is 32-bit
(`cooperative_engine.IDX`; the driver checks the sizes), and the loop divides by nothing
(a pore item's pore from its heap value by two compares). The heap is 4-ary, one
16-byte row (key, value) per entry, each slot's four children in one 64-byte line, and
an entry's item follows from its value (no item table). A candidate offered above the
level goes to the stash (rows after the heap's) unless its item is in the heap, and the
next level, which the stash's best entry opens (every stash entry is above every heap
entry), takes that entry as its first event and puts the rest in the heap: an entry above
its level no longer rises to the heap's top twice and is popped twice (0.92-0.95 of the
time with ring merger on merged pores). Laid out so, the runs at 4000
spheres take 0.75-0.9 of the time they took with one table per quantity and
per-throat-side indexing. The loop also asks the CPU to fetch (`granpore._numba.prefetch`)
what the next event will most likely read, while other work runs: at the end of each
level, the heap top's pore (its half-edges, body thresholds, side states, edges and
level); a filling pore, the (d) records of each edge it wets (read after its neighbours'
offers); and the next level's start sweep is run before the trapping (which changes no
corner's availability), down to the heap top as it stands, so that the corner it finds has
its closure's lines (levels, heap slots, body thresholds, side states, cut flags, throat
level) fetched while the trapping runs. Each: 0.88-0.97 of the time before it with ring
merger (prefetching a filled pore's neighbours' lines as well gained nothing).
"""

from __future__ import annotations

import numpy as np

from .._numba import borrowed, njit, prefetch

FACES = np.array([[1, 2, 3], [0, 2, 3], [0, 1, 3], [0, 1, 2]], dtype=np.int64)
EDGES = np.array([[0, 1], [0, 2], [0, 3], [1, 2], [1, 3], [2, 3]], dtype=np.int64)
EIDX = np.full((4, 4), -1, dtype=np.int64)
for _n, (_a, _b) in enumerate(EDGES):
    EIDX[_a, _b] = EIDX[_b, _a] = _n
EFACES = np.array([[f for f in range(4) if f not in e] for e in EDGES], dtype=np.int64)

BODY, KIND_B, KIND_C = 0, 1, 2      # heap items: kind * M + pore; 3 M + throat
NO_LEVEL = np.iinfo(np.int32).max   # the support level of water and trapped air
UNSEEN = NO_LEVEL - 1               # air the support tree has not reached (yet)
PENDING = NO_LEVEL - 2              # air the pore tree has reached but not joined (yet)
N_CLASSES = 1024                    # log-spaced key classes of the support trees
# the bits of a pore's phase byte (one read tells what three or four bool tables would)
WATER, TRAPPED, TOP, CONNW = 1, 2, 4, 8   # water, trapped air, a top pore, connected water
# the bits of an edge's byte: it has a ring; it is the ring edge of some (c) corner; the
# sweep in falling kd has passed one of the ring-merger (d) corners it is a face edge of
# (else its lists need not be read when it gets wet)
WET, HAS_C, PASSED_D = 1, 2, 4


@njit(cache=True, inline="always")
def _pore_of(v, m):
    """The pore of a pore item's heap value v = kind * m + pore (kind 0, 1, 2), by two
    compares (a division would take tens of cycles, several times per event)."""
    if v >= m:
        v -= m
        if v >= m:
            v -= m
    return v


@njit(cache=True, inline="always")
def _wrap(i, m):
    """i modulo m for 0 <= i < 2 m (a circular queue's slot)."""
    return i - m if i >= m else i


@njit(cache=True, inline="always")
def _item(v, m):
    """The heap item of value v: pore v % m for a pore's candidate (v < 3 m), m + throat for
    a throat's (v = 3 m + throat)."""
    return _pore_of(v, m) if v < 3 * m else v - 2 * m


@njit(cache=True, inline="always")
def _sift_up(hq, hpos, i, k, v, it, m):
    """Place (key k, value v, item it) at heap slot i or above it (4-ary min-heap on (k, v),
    hq[slot] = (k, v): the parent of slot i is (i - 1) >> 2)."""
    while i > 0:
        p = (i - 1) >> 2
        kp = hq[p, 0]
        vp = hq[p, 1]
        if kp < k or (kp == k and vp <= v):
            break
        hq[i, 0] = kp
        hq[i, 1] = vp
        hpos[_item(np.int64(vp), m)] = i
        i = p
    hq[i, 0] = k
    hq[i, 1] = v
    hpos[it] = i


@njit(cache=True, inline="always")
def _sift_down(hq, hpos, n, i, k, v, it, m):
    """Place (key k, value v, item it) at heap slot i or below it (the children of slot i:
    4 i + 1 to 4 i + 4, one cache line)."""
    while True:
        c = 4 * i + 1
        if c >= n:
            break
        bk = hq[c, 0]
        bv = hq[c, 1]
        for j in range(c + 1, min(c + 4, n)):
            kj = hq[j, 0]
            vj = hq[j, 1]
            if kj < bk or (kj == bk and vj < bv):
                c = j
                bk = kj
                bv = vj
        if k < bk or (k == bk and v <= bv):
            break
        hq[i, 0] = bk
        hq[i, 1] = bv
        hpos[_item(np.int64(bv), m)] = i
        i = c
    hq[i, 0] = k
    hq[i, 1] = v
    hpos[it] = i


@njit(cache=True, inline="always")
def _stash(hq, hpos, k, fv, it):
    """Put (k, fv) of item it, not in the heap, in the stash (the rows from the heap's end,
    up to the count in the last row's second column; hpos[it] = -2 - its row)."""
    last = hq.shape[0] - 1
    j = np.int64(hq[last, 1])
    hq[j, 0] = k
    hq[j, 1] = fv
    hq[last, 1] = j + 1
    hpos[it] = -2 - j


@njit(cache=True, inline="always")
def _stash_min(hq, s0, s1):
    """The stash row (from s0 to s1) of the smallest live (k, v), -1: none (dead rows: NaN)."""
    j = -1
    for i in range(s0, s1):
        k = hq[i, 0]
        if k == k and (j < 0 or k < hq[j, 0] or (k == hq[j, 0] and hq[i, 1] < hq[j, 1])):
            j = i
    return j


@njit(cache=True, inline="always")
def _offer(hq, hpos, n, k, v, m):
    """Offer candidate (key k, value v) to the indexed min-heap hq (rows (key, value), the
    value exact as a float; hpos: each item's slot, -1 out; the last element of hpos counts
    the offers, the last row of hq holds the key of the level being applied, NaN outside a
    level, and the end of the stash). Items (`_item`): pore v % m for v < 3 m (v = kind *
    m + pore), throat v - 3 m as item m + throat. An item in the heap keeps its smallest
    (k, v), except at the level's own key: an entry there stays, and an offer there
    replaces a better one (a candidate equal to the level fills in the level; a better one
    could only fire at the next level), so the heap applies exactly what a heap of every
    candidate would; (k, v) order every item, so the pops do not depend on the heap's
    shape. An item not in the heap offered above the level (k below its key) goes to the
    stash, where the loop would put it when it popped it (`_stash`; the next level takes
    the stash's best entry as its first event and puts the rest in the heap), and an item
    in the stash follows the same rules there. Returns the new size."""
    hpos[hpos.size - 1] += 1
    it = _item(v, m)
    i = hpos[it]
    fv = np.float64(v)
    lev = hq[hq.shape[0] - 1, 0]
    if i < -1:                             # in the stash, at row j
        j = -2 - i
        kj = hq[j, 0]
        if k == kj:
            if fv < hq[j, 1]:
                hq[j, 1] = fv
        elif k < kj:
            hq[j, 0] = k
            hq[j, 1] = fv
        elif k == lev:                     # replaces it, at the level's key: fills now
            hq[j, 0] = np.nan              # (a dead stash row)
            _sift_up(hq, hpos, n, k, fv, it, m)
            return n + 1
        return n
    if i >= 0:
        ki = hq[i, 0]
        if k == ki:
            if fv < hq[i, 1]:
                _sift_up(hq, hpos, i, k, fv, it, m)
        elif k < ki:
            if ki != lev:                  # an entry at the level's key stays: it fills now
                _sift_up(hq, hpos, i, k, fv, it, m)
        elif k == lev:
            _sift_down(hq, hpos, n, i, k, fv, it, m)
        return n
    if k < lev:                            # above the level: the next level's
        _stash(hq, hpos, k, fv, it)
        return n
    _sift_up(hq, hpos, n, k, fv, it, m)
    return n + 1


@njit(cache=True, inline="always")
def _heap_pop(hq, hpos, n, m):
    """Remove the top (read `_top_key`, `_top_value` first); return the new size."""
    hpos[_item(_top_value(hq), m)] = -1
    n -= 1
    if n == 0:
        return 0
    vn = hq[n, 1]
    _sift_down(hq, hpos, n, 0, hq[n, 0], vn, _item(np.int64(vn), m), m)
    return n


@njit(cache=True, inline="always")
def _throat_row(t, tp, t_row):
    """What a closing throat t reads: its pores, its two half-edges and its face's three
    edges (`t_row`)."""
    return (tp[t, 0], tp[t, 1], t_row[t, 0], t_row[t, 1], t_row[t, 2], t_row[t, 3],
            t_row[t, 4])


@njit(cache=True, inline="always")
def _top_key(hq):
    return hq[0, 0]


@njit(cache=True, inline="always")
def _top_value(hq):
    return np.int64(hq[0, 1])


@njit(cache=True, inline="always")
def _face_water(u, f, p, uthroat, tp, t_open, filled, ph):
    """Whether face f of unit u (in pore p) has water behind it: its throat is open and
    filled, or its other pore holds connected water (ph: the phase bytes)."""
    return _throat_water(uthroat[u, f], p, tp, t_open, filled, ph)


@njit(cache=True, inline="always")
def _throat_water(t, p, tp, t_open, filled, ph):
    """`_face_water` of the face whose throat is t (-1: none)."""
    if t < 0 or not t_open[t]:
        return False
    if filled[t]:
        return True
    q = tp[t, 1] if tp[t, 0] == p else tp[t, 0]
    return q != p and ph[q] & CONNW != 0


@njit(cache=True, inline="always")
def _air_at_start(q, ph, fill_level, level):
    return ph[q] & WATER == 0 or fill_level[q] == level


@njit(cache=True, inline="always")
def _throat_can_close(t, q0, q1, filled, ph, fill_level, level):
    """Whether throat t, between pores q0 and q1, can still close by ring merger: not
    filled, and air on both sides at the level's start."""
    return (not filled[t]) and _air_at_start(q0, ph, fill_level, level) \
        and _air_at_start(q1, ph, fill_level, level)


@njit(cache=True, inline="always")
def _valid(x, m, ph, filled, tp, fill_level, level):
    """Whether heap item x can still happen: its pore air and not trapped, or its throat
    able to close (`_throat_can_close`)."""
    if x < 3 * m:
        return ph[_pore_of(x, m)] & (WATER | TRAPPED) == 0
    t = x - 3 * m
    return _throat_can_close(t, tp[t, 0], tp[t, 1], filled, ph, fill_level, level)


@njit(cache=True, inline="always")
def _on_face_water(h, p, pt_t, pt_s, tp, t_open, pt_b, tu2, tf2, uthroat, kc_h, ce_h, wet,
                   filled, ph, kb, use_b, use_c, side_st, done_b, m, hq, hpos, nh):
    """The throat of half-edge h (`pt_t[h]`, into pore p = `pt_y[h]`, its side `pt_s[h]`) has
    just become a water face of p (the other side's water got connected, or the throat filled;
    it is open and no self-loop): push p's body candidate through it (pt_b) and the (c) and
    (b) candidates of the face ((c): kc_h and the ring edges ce_h of the face's corners, by
    half-edge)."""
    if ph[p] & (WATER | TRAPPED | TOP):
        return nh
    st = side_st[h]
    if not st & 1:
        st |= 1
        side_st[h] = st
        nh = _offer(hq, hpos, nh, -pt_b[h], BODY * m + p, m)
    if use_c and st & 2:
        for mm in range(3):
            v = kc_h[h, mm]
            if v == v and not st & (4 << mm) and wet[ce_h[h, mm]] & WET:
                st |= 4 << mm
                side_st[h] = st
                nh = _offer(hq, hpos, nh, -v, KIND_C * m + p, m)
    if use_b:
        t, s = pt_t[h], pt_s[h]
        u, f = tu2[t, s], tf2[t, s]
        if u < 0 or f < 0:
            return nh
        for j in range(3):
            e = EIDX[FACES[f, j], FACES[f, (j + 1) % 3]]
            g = EFACES[e, 0] if EFACES[e, 0] != f else EFACES[e, 1]
            v = kb[u, e]
            if v == v and not done_b[u, e] and _face_water(u, g, p, uthroat, tp, t_open,
                                                           filled, ph):
                done_b[u, e] = True
                nh = _offer(hq, hpos, nh, -v, KIND_B * m + p, m)
    return nh


@njit(cache=True, inline="always")
def _on_water_pore(y0, pt_ptr, pt_y, pt_t, pt_s, tp, t_open, pt_b, tu2, tf2, uthroat, kc_h,
                   ce_h, wet, filled, ph, kb, use_b, use_c, side_st, done_b, m, hq,
                   hpos, nh):
    """Pore y0 holds connected water (at the start, or newly): each of its throats is a water
    face of the pore across (`_on_face_water` through each half-edge of y0)."""
    for k in range(pt_ptr[y0], pt_ptr[y0 + 1]):
        nh = _on_face_water(k, pt_y[k], pt_t, pt_s, tp, t_open, pt_b, tu2, tf2, uthroat,
                            kc_h, ce_h, wet, filled, ph, kb, use_b, use_c, side_st, done_b,
                            m, hq, hpos, nh)
    return nh


@njit(cache=True, inline="always")
def _on_edge_wet(g, ec_ptr, ec, ec_p, ec_k, pt_t, tp, t_open, filled, ph, side_st, m, hq,
                 hpos, nh):
    """Edge g has just got a ring: push the (c) candidates whose ring edge it is (listed in
    ec as h * 3 + corner: the corner of the face of half-edge h's throat on the side of its
    pore, finite kc only, with that pore and kc) where that face already has water behind
    it."""
    for k in range(ec_ptr[g], ec_ptr[g + 1]):
        p = ec_p[k]
        if ph[p] & (WATER | TRAPPED | TOP):
            continue
        code = ec[k]
        h = code // 3
        mm = code % 3
        st = side_st[h]
        if not st & (4 << mm) and _throat_water(pt_t[h], p, tp, t_open, filled, ph):
            side_st[h] = st | (4 << mm)
            nh = _offer(hq, hpos, nh, -ec_k[k], KIND_C * m + p, m)
    return nh


@njit(cache=True, inline="always")
def _prefetch_records(g, ed_ptr, ed_flat, w):
    """Ask for every cache line of edge g's (d) records (rows of w int32 in ed_flat)."""
    for i in range(ed_ptr[g] * w, ed_ptr[g + 1] * w, 16):
        prefetch(ed_flat, i)


@njit(cache=True, inline="always")
def _on_edge_wet_d(g, ed_ptr, ed, dsk, filled, ph, fill_level, level, wet, done_d,
                   dptr, r_lo, m, hq, hpos, nh):
    """Edge g has just got a ring and the sweep in falling kd has passed one of its corners
    (PASSED_D): offer to the heap (item 3 m + t) the ring-merger corners it makes available
    that the sweep has passed (ed: records (sweep rank, t * 3 + corner, the corner's other
    face edge, the throat's two pores) of open throats and finite kd, by edge (CSR ed_ptr)
    in rising rank, so the passed ones, rank below dptr, come first; the kd: dsk[rank]).
    Available: both face edges at the corner wet, both pores air at the level's start, the
    throat not filled. The sweep tests the corners it has not passed itself, when it
    reaches them. r_lo: the first rank at the level's kappa (the passed corners below it
    have a larger kd; `_level_rank`)."""
    for k in range(ed_ptr[g], ed_ptr[g + 1]):
        r = ed[k, 0]
        if r >= dptr:
            break
        if not wet[ed[k, 2]] & WET:
            continue
        q0, q1 = ed[k, 3], ed[k, 4]
        if (ph[q0] | ph[q1]) & WATER:
            # air at the level's start only if filled in it, and then the throat can close
            # only at the level's own kappa (a passed corner's kd is at or above it; above,
            # it would wait for the next level and be invalid there)
            if r < r_lo or not (
                    _air_at_start(q0, ph, fill_level, level)
                    and _air_at_start(q1, ph, fill_level, level)):
                continue
        code = ed[k, 1]
        t = code // 3
        mm = code % 3
        if done_d[t, mm] or filled[t]:
            continue
        done_d[t, mm] = True              # both its edges may get wet in one event: once
        nh = _offer(hq, hpos, nh, -dsk[r], 3 * m + t, m)
    return nh


@njit(cache=True, inline="always")
def _level_rank(dptr, dsk, kap):
    """The first rank of the corners at kappa kap, the level's (every corner the sweep has
    passed, below dptr, has kd at or above it, and so does every one it passes in the
    level): ranks from it have kd == kap, so a record's rank tells it without reading
    its kd."""
    r = dptr
    while r > 0 and dsk[r - 1] == kap:
        r -= 1
    return r


@njit(cache=True, inline="always")
def _sweep(dptr, nd, kb, dsk, dse, wet, ph, filled):
    """Pass the ring-merger corners in falling kd (dsk, from dptr) down to kappa kb, marking
    both face edges of each corner passed (PASSED_D), until one is available: both face
    edges wet, both pores air (at a level's start, air at its start is air: dse carries
    each corner's face edges, its throat's pores and the throat, column 7), the throat not
    filled. Returns (the new dptr, that corner's kd or -inf)."""
    while dptr < nd and dsk[dptr] >= kb:
        e0, e1 = dse[dptr, 0], dse[dptr, 1]
        if wet[e0] & wet[e1] & WET and \
                (ph[dse[dptr, 2]] | ph[dse[dptr, 3]]) & WATER == 0 and \
                not filled[dse[dptr, 7]]:
            return dptr, dsk[dptr]
        wet[e0] |= PASSED_D
        wet[e1] |= PASSED_D
        dptr += 1
    return dptr, -np.inf


@njit(cache=True, inline="always")
def _supported(x, lvl, umark, stamp, pt_ptr, pt_y, air_cut):
    """Whether air pore x keeps its support: it is a top pore, or an open air link leads to
    an air pore of lower support level that has not lost its own support this level."""
    lx = lvl[x]
    if lx == 0:                   # a top pore (every other level is above 0)
        return True
    for k in range(pt_ptr[x], pt_ptr[x + 1]):
        if air_cut[k]:
            continue
        y = pt_y[k]
        if lvl[y] < lx and umark[y] != stamp:        # (water and trapped air: NO_LEVEL)
            return True
    return False


@njit(cache=True, inline="always")
def _trap_repair(seeds, ns, lvl, ph, pt_ptr, pt_y, air_cut, umark, vmark,
                 res, inq, wq, uq, bq, stamp, trap_level, level):
    """Mark the air pieces that this level's changes cut off from the top reservoir (TRAPPED
    in the phase bytes ph, level NO_LEVEL), keeping the support levels (see the module
    docstring). seeds: the air pores whose support the changes may have taken; umark/vmark
    per-pore stamps, res/inq/wq/uq/bq per-pore scratch. Returns the number of pores
    examined."""
    m = lvl.size
    # 1. the pores that lost their support: a worklist (circular, each pore once at a time)
    head = 0
    cnt = 0
    for i in range(ns):
        x = seeds[i]
        if not inq[x]:
            inq[x] = True
            wq[_wrap(head + cnt, m)] = x
            cnt += 1
    nu = 0
    steps = 0
    while cnt > 0:
        x = wq[head]
        head = _wrap(head + 1, m)
        cnt -= 1
        inq[x] = False
        if ph[x] & (WATER | TRAPPED) or umark[x] == stamp:
            continue
        steps += 1
        if _supported(x, lvl, umark, stamp, pt_ptr, pt_y, air_cut):
            continue
        umark[x] = stamp
        uq[nu] = x
        nu += 1
        lx = lvl[x]
        for k in range(pt_ptr[x], pt_ptr[x + 1]):      # the pores x may have supported
            if air_cut[k]:
                continue
            z = pt_y[k]
            if lvl[z] > lx and not inq[z] and ph[z] & (WATER | TRAPPED) == 0 \
                    and umark[z] != stamp:
                inq[z] = True
                wq[_wrap(head + cnt, m)] = z
                cnt += 1
    if nu == 0:
        return steps
    # 2. each piece of unsupported pores: linked to a supported pore (connected) or not
    # (trapped); every unsupported pore is expanded once
    for i in range(nu):
        s = uq[i]
        if vmark[s] == stamp:
            continue
        vmark[s] = stamp
        res[s] = 0
        bq[0] = s
        nb = 1
        j = 0
        conn = False
        while j < nb and not conn:
            x = bq[j]
            j += 1
            steps += 1
            for k in range(pt_ptr[x], pt_ptr[x + 1]):
                if air_cut[k]:
                    continue
                y = pt_y[k]
                if ph[y] & (WATER | TRAPPED):
                    continue
                if umark[y] != stamp or (vmark[y] == stamp and res[y] == 1):
                    conn = True                      # a supported or connected pore
                    break
                if vmark[y] != stamp:
                    vmark[y] = stamp
                    res[y] = 0
                    bq[nb] = y
                    nb += 1
        for j in range(nb):
            x = bq[j]
            if conn:
                res[x] = 1
            else:
                res[x] = 2
                ph[x] |= TRAPPED
                lvl[x] = NO_LEVEL
                trap_level[x] = level
    # 3. new support levels for the connected ones: breadth first from the supported pores
    nb = 0
    for i in range(nu):
        x = uq[i]
        if res[x] != 1:
            continue
        best = -1
        for k in range(pt_ptr[x], pt_ptr[x + 1]):
            if air_cut[k]:
                continue
            y = pt_y[k]
            if umark[y] != stamp and ph[y] & (WATER | TRAPPED) == 0 and (best < 0 or
                                                                          lvl[y] < best):
                best = lvl[y]
        if best >= 0:
            lvl[x] = best + 1
            umark[x] = 0
            bq[nb] = x
            nb += 1
    j = 0
    while j < nb:
        x = bq[j]
        j += 1
        for k in range(pt_ptr[x], pt_ptr[x + 1]):
            if air_cut[k]:
                continue
            z = pt_y[k]
            if umark[z] == stamp and res[z] == 1 and ph[z] & WATER == 0:
                lvl[z] = lvl[x] + 1
                umark[z] = 0
                bq[nb] = z
                nb += 1
    return steps


@njit(cache=True, inline="always")
def _largest_body_threshold(m, tp, t_open, bthr):
    """Each pore's largest body threshold over its open throats (-inf: none), read throat by
    throat (in memory order)."""
    key = np.full(m, -np.inf)
    for t in range(tp.shape[0]):
        if t_open[t] and tp[t, 0] != tp[t, 1]:
            for s in range(2):
                if bthr[t, s] > key[tp[t, s]]:
                    key[tp[t, s]] = bthr[t, s]
    return key


@njit(cache=True, inline="always")
def _log_range(v, lo, hi):
    """log(v) where v > 0, else -inf, in place; returns (lo, hi) widened to the finite
    logs."""
    for i in range(v.size):
        if v[i] > 0:
            v[i] = np.log(v[i])
            lo = min(lo, v[i])
            hi = max(hi, v[i])
        else:
            v[i] = -np.inf
    return lo, hi


@njit(cache=True, inline="always")
def _log_class(lv, lo, span, n_buckets):
    """The bucket of log value lv in n_buckets classes over [lo, lo + span] (-inf, i.e. no
    finite threshold: the first)."""
    f = (lv - lo) / span if lv > -np.inf else 0.0
    return min(n_buckets - 1, max(0, np.int64(f * (n_buckets - 1))))


@njit(cache=True, inline="always")
def _bucket_push(head, nxt, item, b):
    """Put item first in bucket b of a bucket queue (linked lists: head per bucket, nxt per
    item)."""
    nxt[item] = head[b]
    head[b] = item


@njit(cache=True, inline="always")
def _unseen_air(lvl, water):
    """The support trees' start: water at NO_LEVEL, air UNSEEN (one read tells both)."""
    for x in range(water.size):
        lvl[x] = NO_LEVEL if water[x] else UNSEEN


@njit(cache=True, inline="always")
def _unreached_air(trapped, lvl):
    """The start's trapped air: the air the support tree did not reach (still UNSEEN; its
    level becomes NO_LEVEL)."""
    for x in range(lvl.size):
        trapped[x] = lvl[x] == UNSEEN
        if trapped[x]:
            lvl[x] = NO_LEVEL


@njit(cache=True)
def stable_order(keys, n):
    """The stable order of keys (integers in [0, n)) by a counting sort, and the CSR pointer
    of the groups (n + 1, int32): what np.argsort(keys, kind="stable") gives, in O(len + n)
    (the engine's tables group a few hundred thousand half-edges, corners and edges)."""
    ptr = np.zeros(n + 1, np.int32)
    for i in range(keys.size):
        ptr[keys[i] + 1] += 1
    for b in range(n):
        ptr[b + 1] += ptr[b]
    nxt = ptr[:n].copy()
    order = np.empty(keys.size, np.int64)
    for i in range(keys.size):
        k = keys[i]
        order[nxt[k]] = i
        nxt[k] += 1
    return ptr, order


@njit(cache=True)
def support_classes(m, tp, t_open, bthr, t_kd, pt_t, pt_y, n_buckets=N_CLASSES):
    """The fixed keys of the two support trees, per network and convention (int16 classes,
    log-spaced, n_buckets of them; -inf, i.e. no finite threshold: the first): per pore its
    largest body threshold over its open throats (the pore tree), and per link (pt_y) the
    larger kappa of its far pore's key and its throat's largest ring-merger kd (the link
    tree: the link ends when the far pore fills or the throat closes, whichever comes
    first), and the first row of each link class's stack in the link tree (`_support_links`:
    each class gets a row per link in it and one spare; the last entry: the rows in all).
    Returns (pore classes, link classes, link rows)."""
    key = _largest_body_threshold(m, tp, t_open, bthr)
    lo, hi = _log_range(key, np.inf, -np.inf)           # the logs, each once
    span = hi - lo if hi > lo else 1.0
    pc = np.empty(m, np.int16)
    for x in range(m):
        pc[x] = _log_class(key[x], lo, span, n_buckets)
    lkd = t_kd.copy()
    lo, hi = _log_range(lkd, lo, hi)
    span = hi - lo if hi > lo else 1.0
    lc = np.empty(pt_y.size, np.int16)
    for k in range(pt_y.size):
        lc[k] = _log_class(max(key[pt_y[k]], lkd[pt_t[k]]), lo, span, n_buckets)
    lrow = np.zeros(n_buckets + 1, np.int32)
    for k in range(pt_y.size):
        lrow[lc[k] + 1] += 1
    for b in range(n_buckets):
        lrow[b + 1] += lrow[b] + 1
    return pc, lc, lrow


@njit(cache=True)
def _support_levels(lvl, trapped, water, top, pt_ptr, pt_y, bucket, nxt, n_buckets=N_CLASSES):
    """Initial support levels: the order in which the air joins a tree grown from the top
    pores (level 0) that always extends, next, from the discovered pore expected to stay
    air longest (smallest body threshold over its faces: its class `bucket`,
    `support_classes`; a widest-path tree), so that the pores expected to fill early join
    last and filling them takes no other pore's support. A pore's level is its place in
    that order (from 1), not its depth: every neighbour that joined before it supports it,
    not only the one it joined from, so fewer pores lose their support when one fills.
    The air the tree does not reach is the start's trapped air (written to trapped). nxt:
    per-pore scratch."""
    m = lvl.size
    _unseen_air(lvl, water)
    head = np.full(n_buckets, -1, np.int32)
    cur = n_buckets
    cnt = 0
    order = 1
    for x in range(m):
        if top[x] and not water[x]:
            lvl[x] = 0
            b = bucket[x]
            _bucket_push(head, nxt, x, b)
            cur = min(cur, b)
            cnt += 1
    while cnt > 0:
        while head[cur] < 0:
            cur += 1
        x = head[cur]
        head[cur] = nxt[x]
        cnt -= 1
        if lvl[x] == PENDING:                   # joins now (a top pore: level 0)
            lvl[x] = order
            order += 1
        for k in range(pt_ptr[x], pt_ptr[x + 1]):
            y = pt_y[k]
            if lvl[y] != UNSEEN:
                continue
            lvl[y] = PENDING
            b = bucket[y]
            _bucket_push(head, nxt, y, b)
            cur = min(cur, b)
            cnt += 1
    _unreached_air(trapped, lvl)


@njit(cache=True)
def _support_links(lvl, trapped, water, top, pt_ptr, pt_y, lclass, lstart,
                   n_buckets=N_CLASSES):
    """Initial support levels when throats can close (ring merger, (d)): the order in which
    the air joins a tree grown from the top pores (level 0) that always adds, next, the
    link expected to stay open longest (its class `lclass`, `support_classes`: a
    widest-path tree over the links). So the snap-offs, like the fillings, tend to cut what
    joined last, and take no other pore's support. A pore's level is its place in
    that order (from 1), not its depth, so every neighbour that joined before it supports
    it (trapping steps in merged primary imbibition at 4000 spheres: 7.2k -> 4.6k). The air
    it does not reach is the start's trapped air (written to trapped).

    The links waiting are kept per bucket as a stack (the last pushed is taken first) of
    their far pores in the bucket's own rows, from lstart[b]
    (each link is pushed at most once, so a bucket holds at most its links: lstart gives
    each that many rows and one spare, `support_classes`). A link is written to its
    bucket's top row whether or not its far pore is still unseen, and the top moves up
    only if it is (no branch to mispredict on the pores seen before): 0.67-0.72 of the
    time of chunked stacks of (far pore, level) entries, with the same tree."""
    m = lvl.size
    _unseen_air(lvl, water)
    ent = np.empty(lstart[n_buckets], np.int32)  # the far pore per entry
    sp = lstart[:n_buckets].copy()              # bucket -> its first free row
    cur = n_buckets                             # the lowest bucket that may hold one
    cnt = 0
    order = 1
    for x0 in range(m + 1):
        # x0 < m: a top air pore joins at level 0; x0 == m: grow the tree from the links
        if x0 < m:
            if not top[x0] or water[x0]:
                continue
            lvl[x0] = 0
            todo = x0
        else:
            todo = -1
        while True:
            if todo < 0:
                if cnt == 0 or x0 < m:
                    break
                while sp[cur] == lstart[cur]:
                    cur += 1
                i = sp[cur] - 1
                sp[cur] = i
                cnt -= 1
                y = ent[i]
                if lvl[y] != UNSEEN:
                    continue
                lvl[y] = order
                order += 1
                todo = y
            x = todo
            todo = -1
            for k in range(pt_ptr[x], pt_ptr[x + 1]):    # x's links to air not yet joined
                y = pt_y[k]
                b = lclass[k]
                i = sp[b]
                ent[i] = y                      # (a spare row if y is not pushed)
                new = np.int32(lvl[y] == UNSEEN)
                sp[b] = i + new
                cnt += new
                cur = min(cur, b if new else n_buckets)
    _unreached_air(trapped, lvl)


@njit(cache=True, inline="always")
def _connect_water(p, ph, pt_ptr, pt_y, out, nout):
    """Make p connected water and spread it over the water pores it links (trapped water
    reconnecting); appends every newly connected pore to out. Returns the new count."""
    ph[p] |= CONNW
    start = nout
    out[nout] = p
    nout += 1
    i = start
    while i < nout:                          # out[start:nout] doubles as the queue
        x = out[i]
        i += 1
        for k in range(pt_ptr[x], pt_ptr[x + 1]):
            y = pt_y[k]
            if ph[y] & (WATER | CONNW) == WATER:
                ph[y] |= CONNW
                out[nout] = y
                nout += 1
    return nout


@njit(cache=True)
def _start_water(ph, bottom, pt_ptr, pt_y, queue):
    """The start: CONNW the water linked to the bottom reservoir (through water pores and
    open throats; queue: per-pore scratch)."""
    n = 0
    for x in range(ph.size):
        if bottom[x] and ph[x] & (WATER | CONNW) == WATER:
            n = _connect_water(x, ph, pt_ptr, pt_y, queue, n)


@njit(cache=True)
def support_start(water0, top, pt_ptr, pt_y, s_pore, s_link, s_rows, use_d):
    """The start's support levels and its trapped air (the air the tree does not reach): the
    pore tree, or with ring merger (d) the link tree (`_support_levels`, `_support_links`).
    Fixed by the network, the convention (the trees' keys s_pore, s_link and the link
    tree's stack rows s_rows, `support_classes`), whether (d) is on
    and the start's phases, so the driver keeps them for a start it has seen. Returns
    (levels, trapped)."""
    m = water0.size
    lvl = np.empty(m, np.int32)
    trapped = np.empty(m, np.bool_)
    if use_d:
        _support_links(lvl, trapped, water0, top, pt_ptr, pt_y, s_link, s_rows)
    else:
        _support_levels(lvl, trapped, water0, top, pt_ptr, pt_y, s_pore,
                        np.empty(m, np.int32))
    return lvl, trapped


@njit(cache=True)
def cooperative_run(tp, t_open, pt_b, pt_ptr, pt_t, pt_y, pt_s, t_row, pe_ptr, pe,
                    uthroat, tu2, tf2, ec_ptr, ec, ec_p, ec_k,
                    ed_ptr, ed, dsk, dse, lvl0, trapped0, kc_h, ce_h,
                    c_side, kb, use_b, use_c, use_d, water0, bottom, wet0, top, vol, intl):
    """Run the cooperative imbibition from phases water0 and rings wet0, with the start's
    support levels lvl0 and trapped air trapped0 (`support_start`); see the module
    docstring.

    Returns (level_kappa, level_s_vol, water, filled, trapped, connw, pore_level, pore_kind,
    throat_level, trap_level, n_pushes, n_expanded): per level the threshold and the
    internal water volume after it; final phases; per pore the level that filled it (-1) and
    the criterion (0 body, 1 (b), 2 (c)); per throat the level that filled it by (d) (-1);
    per pore the level after which its air was trapped (-1 trapped at the start, -2 never).
    """
    m = water0.size
    nt = tp.shape[0]
    filled = np.zeros(nt, np.bool_)
    wet = np.empty(wet0.size, np.uint8)        # edge bytes (WET, HAS_C, PASSED_D)
    for g in range(wet.size):
        wet[g] = (WET if wet0[g] else 0) | (HAS_C if ec_ptr[g + 1] > ec_ptr[g] else 0)
    ph = np.empty(m, np.uint8)                 # phase bytes (WATER, TRAPPED, TOP, CONNW)
    for x in range(m):
        ph[x] = (WATER if water0[x] else 0) | (TOP if top[x] else 0) \
            | (TRAPPED if trapped0[x] else 0)
    per_pore = np.empty((9, m), np.int32)      # support levels, lost-support and visit
    #                                            stamps, piece states, three queues,
    #                                            changed pores, newly connected pores
    _start_water(ph, bottom, pt_ptr, pt_y, per_pore[4])
    per_pore[0] = lvl0
    per_pore[1] = 0
    per_pore[2] = 0
    trap_level = np.where(trapped0, -1, -2)    # level after which each air pore was trapped
    fill_level = np.full(m, -1, np.int32)
    pore_kind = np.full(m, -1, np.int32)
    throat_level = np.full(nt, -1, np.int32)
    side_st = c_side.copy()      # per half-edge (throat side): 1 body offered, 2 has (c),
    #                               4 << corner: that corner's (c) offered
    done_b = np.zeros(kb.shape if use_b else (1, 6), np.bool_)
    done_d = np.zeros((nt, 3), np.bool_)
    # fixed capacities (no buffer grows in the loop): the heap holds each pore and throat
    # once; the stash holds a level's entries above it, at most one per candidate offered
    # (each is offered once); a level's trap seeds are at most two per throat side; every
    # level fills a pore or a throat
    cap = 2 * nt + 1
    if use_c:
        cap += kc_h.size
    if use_b:
        cap += kb.size
    if use_d:
        cap += 3 * nt
    ns_cap = 4 * nt + 2
    # the heap: one row (key, value) per pore and throat at most, 4-ary, laid so that each
    # slot's four children share one 64-byte line; then the stash (a level's entries above
    # it); a last row holds the key of the level being applied and the stash's end
    hq_buf = np.empty((m + nt + cap + 4, 2), np.float64)
    lines = np.int64(hq_buf.ctypes.data) // 16 + 1
    o = (4 - lines % 4) % 4                    # slot 1 (the root's children) line-aligned
    hq = hq_buf[o:o + m + nt + cap + 1]
    hq[m + nt + cap, 0] = np.nan
    hq[m + nt + cap, 1] = m + nt
    hpos = np.full(m + nt + 1, -1, np.int32)   # each item's slot (-2 - row: in the stash);
    hpos[m + nt] = 0                           # the last: offers counted
    lev_k = np.empty(m + nt + 1, np.float64)
    in_queue = np.zeros(m, np.bool_)
    seeds = np.empty(ns_cap, np.int32)
    changed_t = np.empty(nt, np.int32)
    touched = np.empty(wet0.size, np.int32)
    air_cut = np.zeros(pt_y.size, np.bool_)    # half-edges closed to air by a filled throat
    nlev, n_pushes, n_expanded = _run(
        tp, t_open, pt_b, pt_ptr, pt_t, pt_y, pt_s, t_row, pe_ptr, pe, uthroat,
        tu2, tf2, ec_ptr, ec, ec_p, ec_k, ed_ptr, ed, dsk,
        dse, kc_h, ce_h, kb,
        use_b, use_c, use_d, ph, filled, wet, trap_level, fill_level, pore_kind, throat_level,
        side_st, done_b, done_d, hq, hpos, lev_k,
        per_pore, in_queue, seeds, changed_t, touched, air_cut)
    water = (ph & WATER) != 0
    trapped = (ph & TRAPPED) != 0
    connw = (ph & CONNW) != 0
    # the internal water volume after each level: the start's, then each level's fillings
    lev_s = np.zeros(nlev, np.float64)
    s_vol = 0.0
    for p in range(m):
        if intl[p]:
            if water0[p]:
                s_vol += vol[p]
            elif fill_level[p] >= 0:
                lev_s[fill_level[p]] += vol[p]
    for i in range(nlev):
        s_vol += lev_s[i]
        lev_s[i] = s_vol
    return (lev_k[:nlev].copy(), lev_s, water, filled, trapped, connw,
            fill_level, pore_kind, throat_level, trap_level, n_pushes, n_expanded)


@njit(cache=True)
def curve_parts(lev_k, kappa_start, gamma, fill_level, kind, throat_level, water, tp):
    """The Curve's arrays from a run's levels, in one pass each: Pc [Pa] per level (the
    running minimum of the level kappas from kappa_start, times gamma), per pore the Pc
    that filled it (NaN: never) and its level as int64, the pores filled per criterion
    (body, (b), (c)), per throat whether (d) closed it with air on both sides at the end
    (snap-off), the number of throats closed and the throat levels as int64."""
    n = lev_k.size
    pc = np.empty(n)
    run = kappa_start
    for i in range(n):
        run = min(run, lev_k[i])
        pc[i] = run * gamma
    m = fill_level.size
    pore_pc = np.empty(m)
    pore_event = np.empty(m, np.int64)
    kinds = np.zeros(3, np.int64)
    for p in range(m):
        lv = fill_level[p]
        pore_event[p] = lv
        pore_pc[p] = pc[lv] if lv >= 0 else np.nan
        if kind[p] >= 0:
            kinds[kind[p]] += 1
    nt = throat_level.size
    snap = np.zeros(nt, np.bool_)
    t_event = np.empty(nt, np.int64)
    n_closed = 0
    for t in range(nt):
        t_event[t] = throat_level[t]
        if throat_level[t] >= 0:
            n_closed += 1
            snap[t] = not water[tp[t, 0]] and not water[tp[t, 1]]
    return pc, pore_pc, pore_event, kinds, snap, n_closed, t_event


@njit(cache=True)
def _run(tp, t_open, pt_b, pt_ptr, pt_t, pt_y, pt_s, t_row, pe_ptr, pe, uthroat,
         tu2, tf2, ec_ptr, ec, ec_p, ec_k, ed_ptr, ed, dsk,
         dse, kc_h, ce_h, kb,
         use_b, use_c, use_d, ph, filled, wet, trap_level, fill_level, pore_kind, throat_level,
         side_st, done_b, done_d, hq, hpos, lev_k,
         per_pore, in_queue, seeds, changed_t, touched, air_cut):
    """The event loop of `cooperative_run` on its arrays (state updated in place; returns
    (number of levels, candidates offered, pores examined by the trapping)). Every array
    is used through a borrowed view (`granpore._numba.borrowed`): the helpers take many
    arrays, and counting their references cost more than the events themselves."""
    tp, t_open, pt_b = borrowed(tp), borrowed(t_open), borrowed(pt_b)
    pt_ptr, pt_t, pt_y, pt_s = borrowed(pt_ptr), borrowed(pt_t), borrowed(pt_y), \
        borrowed(pt_s)
    t_row, pe_ptr, pe = borrowed(t_row), borrowed(pe_ptr), borrowed(pe)
    uthroat, tu2, tf2 = borrowed(uthroat), borrowed(tu2), borrowed(tf2)
    ec_ptr, ec, ec_p, ec_k = borrowed(ec_ptr), borrowed(ec), borrowed(ec_p), borrowed(ec_k)
    ed_ptr, ed = borrowed(ed_ptr), borrowed(ed)
    dsk, dse = borrowed(dsk), borrowed(dse)
    kc_h, ce_h, kb = borrowed(kc_h), borrowed(ce_h), borrowed(kb)
    ph = borrowed(ph)
    filled, wet = borrowed(filled), borrowed(wet)
    trap_level, fill_level = borrowed(trap_level), borrowed(fill_level)
    pore_kind, throat_level = borrowed(pore_kind), borrowed(throat_level)
    side_st, done_b, done_d = borrowed(side_st), borrowed(done_b), borrowed(done_d)
    hq, hpos = borrowed(hq), borrowed(hpos)
    lev_k = borrowed(lev_k)
    per_pore, in_queue, seeds = borrowed(per_pore), borrowed(in_queue), borrowed(seeds)
    changed_t, touched, air_cut = borrowed(changed_t), borrowed(touched), borrowed(air_cut)
    lvl, umark, vmark, res, wq, uq, bq, changed_p, newly = per_pore[0], per_pore[1], \
        per_pore[2], per_pore[3], per_pore[4], per_pore[5], per_pore[6], per_pore[7], \
        per_pore[8]
    m = ph.size
    nt = tp.shape[0]
    ed_flat = ed.reshape(ed.size)                   # (for prefetch: 1-D)
    for p in range(m):
        if ph[p] & WATER:
            for k in range(pe_ptr[p], pe_ptr[p + 1]):
                wet[pe[k]] |= WET
    nh = 0
    level = 0
    nd = dsk.size if use_d else 0
    dptr = 0              # the ring-merger corners in falling kd (dsk): those before dptr
    #                       have been passed (one that becomes available later: the heap)
    for y0 in range(m):              # the start: every face with connected water behind it
        if ph[y0] & CONNW:
            nh = _on_water_pore(y0, pt_ptr, pt_y, pt_t, pt_s, tp, t_open, pt_b, tu2, tf2,
                                uthroat, kc_h, ce_h, wet, filled, ph, kb, use_b, use_c,
                                side_st, done_b, m, hq, hpos, nh)
    q0 = q1 = h0 = h1 = e0 = e1 = g3 = np.int32(0)   # a closing throat's pores, half-edges
    #                                                  and face edges
    nlev = 0
    stamp = 0
    n_expanded = 0
    last = hq.shape[0] - 1
    s0 = m + nt                      # the stash's first row
    jb = -1                          # the stash's best row (found at the level's end)
    while True:
        # the last level's stash is above every heap entry: its best valid entry opens the
        # level and is its first event (the invalid ones before it dropped, as the heap
        # would pop them); the rest join the heap
        first = -1
        kh = -np.inf
        s1 = np.int64(hq[last, 1])
        if s1 > s0:
            j = jb
            while j >= 0:
                x = np.int64(hq[j, 1])
                kx = hq[j, 0]
                hpos[_item(x, m)] = -1
                hq[j, 0] = np.nan
                if _valid(x, m, ph, filled, tp, fill_level, level):
                    first = x
                    kh = -kx
                    break
                j = _stash_min(hq, s0, s1)
            for j in range(s0, s1):
                kx = hq[j, 0]
                if kx == kx:
                    _sift_up(hq, hpos, nh, kx, hq[j, 1], _item(np.int64(hq[j, 1]), m), m)
                    nh += 1
            hq[last, 1] = s0
        if first < 0:
            while nh > 0 and not _valid(_top_value(hq), m, ph, filled, tp, fill_level,
                                        level):
                nh = _heap_pop(hq, hpos, nh, m)
            kh = -_top_key(hq) if nh > 0 else -np.inf
        dptr, ks = _sweep(dptr, nd, kh, dsk, dse, wet, ph, filled)
        kap = max(kh, ks)
        if not (kap > 0):
            break
        r_lo = _level_rank(dptr, dsk, kap)
        hq[last, 0] = -kap                 # the level's key (`_offer`)
        # ---- one level at kappa = kap: every event at exactly kap, also those that
        # become available during the level; those above kap wait for the next level
        ncp = 0
        nct = 0
        while True:
            if first >= 0:                             # the stash's best (valid)
                x = first
                first = -1
                if x >= 3 * m:
                    t = x - 3 * m
                    q0, q1, h0, h1, e0, e1, g3 = _throat_row(t, tp, t_row)
            elif nh > 0 and -_top_key(hq) >= kap:
                pend_k = _top_key(hq)
                x = _top_value(hq)
                nh = _heap_pop(hq, hpos, nh, m)
                if -pend_k > kap:                      # above the level: next level
                    _stash(hq, hpos, pend_k, np.float64(x), _item(x, m))
                    continue
                if x < 3 * m:
                    if ph[_pore_of(x, m)] & (WATER | TRAPPED):  # (`_valid`)
                        continue
                else:                                  # (a late ring-merger corner)
                    t = x - 3 * m
                    q0, q1, h0, h1, e0, e1, g3 = _throat_row(t, tp, t_row)
            elif dptr < nd and dsk[dptr] == kap:       # a ring-merger corner at the level
                e0, e1, q0, q1 = dse[dptr, 0], dse[dptr, 1], dse[dptr, 2], dse[dptr, 3]
                h0, h1, g3, t = dse[dptr, 4], dse[dptr, 5], dse[dptr, 6], dse[dptr, 7]
                wet[e0] |= PASSED_D
                wet[e1] |= PASSED_D
                dptr += 1
                if not wet[e0] & wet[e1] & WET:
                    continue
                x = 3 * m + t
            else:
                break
            if x >= 3 * m and not _throat_can_close(t, q0, q1, filled, ph, fill_level, level):
                continue                               # (`_valid`, with the pores at hand)
            nnew = 0
            nw = 0
            if x < 3 * m:
                p = _pore_of(x, m)
                ph[p] |= WATER
                fill_level[p] = level
                pore_kind[p] = (x - p) // m if x >= m else 0      # (b, c: rare)
                changed_p[ncp] = p
                ncp += 1
                linked = False
                for k in range(pt_ptr[p], pt_ptr[p + 1]):
                    if ph[pt_y[k]] & CONNW:
                        linked = True
                        break
                if linked:
                    nnew = _connect_water(p, ph, pt_ptr, pt_y, newly, 0)
                for k in range(pe_ptr[p], pe_ptr[p + 1]):    # the edges of its units
                    g = pe[k]
                    if not wet[g] & WET:
                        wet[g] |= WET
                        touched[nw] = g
                        nw += 1
                        if use_d and wet[g] & PASSED_D:        # its (d) records: read below
                            _prefetch_records(g, ed_ptr, ed_flat, ed.shape[1])
            else:
                filled[t] = True                    # (t, its pores, half-edges, face
                if h0 >= 0:                         # edges: from the sweep's row or the
                    air_cut[h0] = True              # throat's)
                if h1 >= 0:                         # its half-edges no longer link air
                    air_cut[h1] = True
                throat_level[t] = level
                changed_t[nct] = t
                nct += 1
                newly[0] = q0
                newly[1] = q1
                nnew = -2                           # re-evaluate both pores, no spreading
                for mm in range(3):                 # the edges of its face
                    g = e0 if mm == 0 else (e1 if mm == 1 else g3)
                    if not wet[g] & WET:
                        wet[g] |= WET
                        touched[nw] = g
                        nw += 1
                        if wet[g] & PASSED_D:
                            _prefetch_records(g, ed_ptr, ed_flat, ed.shape[1])
            # ---- push the candidates the change made available
            if nnew == -2:
                if q0 != q1:
                    for side in range(2):
                        nh = _on_face_water(h1 if side == 0 else h0, newly[side], pt_t, pt_s,
                                            tp, t_open, pt_b, tu2, tf2, uthroat, kc_h, ce_h,
                                            wet, filled, ph, kb, use_b, use_c, side_st,
                                            done_b, m, hq, hpos, nh)
            else:
                for i in range(nnew):
                    nh = _on_water_pore(newly[i], pt_ptr, pt_y, pt_t, pt_s, tp, t_open, pt_b,
                                        tu2, tf2, uthroat, kc_h, ce_h, wet, filled, ph, kb,
                                        use_b, use_c, side_st, done_b, m, hq, hpos,
                                        nh)
            for i in range(nw):
                g = touched[i]
                if use_c and wet[g] & HAS_C:
                    nh = _on_edge_wet(g, ec_ptr, ec, ec_p, ec_k, pt_t, tp, t_open, filled,
                                      ph, side_st, m, hq, hpos, nh)
                if use_d and wet[g] & PASSED_D:
                    nh = _on_edge_wet_d(g, ed_ptr, ed, dsk, filled, ph, fill_level,
                                        level, wet, done_d, dptr, r_lo, m, hq, hpos,
                                        nh)
        hq[last, 0] = np.nan
        if nh > 0 and _top_value(hq) < 3 * m:    # the next event's pore, most likely: its lines
            q = _pore_of(_top_value(hq), m)
            k0 = pt_ptr[q]
            prefetch(pt_y, k0)
            prefetch(pt_b, k0)
            prefetch(side_st, k0)
            prefetch(pe, pe_ptr[q])
            prefetch(lvl, q)
        jb = _stash_min(hq, s0, np.int64(hq[last, 1]))    # (the next level's, if any)
        if nd:
            # the sweep of the next level's start, down to the heap top as it is (the next
            # level's heap threshold is at most that): the trapping below changes no
            # corner's availability, and a corner found now has its throat's row fetched
            # while the trapping runs
            k_next = -hq[jb, 0] if jb >= 0 else (-_top_key(hq) if nh > 0 else -np.inf)
            dptr, ks = _sweep(dptr, nd, k_next, dsk, dse, wet, ph, filled)
            if ks > -np.inf:             # what its closure will read first
                for j in range(2):
                    q = dse[dptr, 2 + j]
                    h = dse[dptr, 4 + j]
                    prefetch(lvl, q)
                    prefetch(hpos, q)
                    if h >= 0:
                        prefetch(pt_b, h)
                        prefetch(side_st, h)
                        prefetch(air_cut, h)
                prefetch(throat_level, dse[dptr, 7])
        # ---- trapping after the level: only an air neighbour of higher level can have
        # had its support through what changed (a filled pore, a closed link)
        ns = 0
        for i in range(ncp):
            p = changed_p[i]
            lp = lvl[p]
            lvl[p] = NO_LEVEL
            for k in range(pt_ptr[p], pt_ptr[p + 1]):
                y = pt_y[k]
                ly = lvl[y]
                if ly <= lp or ly == NO_LEVEL:          # (water and trapped air: NO_LEVEL)
                    continue
                if air_cut[k] and throat_level[pt_t[k]] != level:   # closed before
                    continue
                if ph[y] & WATER:                       # filled in this level
                    continue
                seeds[ns] = y
                ns += 1
        for i in range(nct):
            t = changed_t[i]
            y, z = tp[t, 0], tp[t, 1]
            if lvl[y] == NO_LEVEL or lvl[z] == NO_LEVEL:
                continue        # water or trapped air (a pore filled in this level: above)
            if lvl[y] < lvl[z]:
                y = z
            elif lvl[y] == lvl[z]:
                continue
            seeds[ns] = y
            ns += 1
        if ns:
            stamp += 1
            n_expanded += _trap_repair(seeds, ns, lvl, ph, pt_ptr, pt_y,
                                       air_cut, umark, vmark, res, in_queue, wq, uq, bq,
                                       stamp, trap_level, level)
        lev_k[nlev] = kap
        nlev += 1
        level += 1
    return nlev, hpos[hpos.size - 1], n_expanded
