"""Cooperative imbibition engine (`cooperative_engine`, `_coop_engine`) against its naive
oracle (`cooperative_reference`) with every mechanism on; mechanisms off against today's
engine; lattices; invariants of the curves; the API's checks."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest

from granpore.invasion import cooperative_geometry, drainage, imbibition, run_processes
from granpore.invasion.conventions import get_convention, throat_open
from granpore.invasion.cooperative import parse_mechanisms
from granpore.invasion.cooperative_engine import cooperative_imbibition, residual_rings
from granpore.invasion.cooperative_reference import naive_cooperative_imbibition
from granpore.invasion.process import _initial
from granpore.network import build_network
from granpore.network.merge import merge_pores
from granpore.network.testing import lattice_packing, random_packing


def _agree(c, o, net):
    """The engine's curve equals the oracle's: every point (Pc to rounding of cos theta, S to
    summation order) and every final mask."""
    assert c.pc.size == o["pc"].size
    np.testing.assert_allclose(c.pc, o["pc"], rtol=1e-13, atol=0)
    np.testing.assert_allclose(c.saturation, o["saturation"], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(c.phase_water, o["water"])
    np.testing.assert_array_equal(c.trapped_air, o["trapped_air"])
    np.testing.assert_array_equal(c.trapped_water, o["trapped_water"])
    tp = net.throat_pores
    np.testing.assert_array_equal(c.throat_water, o["throat_filled"] & ~o["water"][tp].any(1))


def _case(seed, n=30, periodic=(True, True, True)):
    pk = random_packing(n, porosity=0.42, mean_radius=1e-4, seed=seed, periodic=periodic)
    return pk, build_network(pk, pore_radius=True)


@pytest.fixture(scope="module")
def small():
    return _case(1)


def _compare(pk, net, theta, main, mech="all"):
    g = cooperative_geometry(net, pk, advancing_angle_deg=theta)
    dr = drainage(net) if main else None
    c = imbibition(net, cooperative=mech, geometry=g, initial=dr, advancing_angle_deg=theta)
    o = naive_cooperative_imbibition(
        net, g, mechanisms=mech, advancing_angle_deg=theta,
        initial_water=None if dr is None else dr.phase_water,
        wet0=residual_rings(g, dr, 0.072))
    _agree(c, o, net)
    return c


@pytest.mark.parametrize("merged", [False, True])
@pytest.mark.parametrize("main", [False, True])
def test_engine_equals_the_naive_oracle_with_every_mechanism_on(small, merged, main):
    pk, net = small
    if merged:
        net = merge_pores(net, "overlap:1", packing=pk)
    c = _compare(pk, net, 30.0, main)
    st = c.stats
    # the case exercises the mechanisms: (b) acts at theta > 0, (d) closes throats
    assert st["filled_by_b"] > 0 and st["snap_off"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [2, 3, 4])
@pytest.mark.parametrize("theta", [0.0, 30.0])
@pytest.mark.parametrize("merged", [False, True])
@pytest.mark.parametrize("main", [False, True])
def test_engine_equals_the_oracle_on_more_networks(seed, theta, merged, main):
    pk, net = _case(seed, 40)
    if merged:
        net = merge_pores(net, "overlap:1", packing=pk)
    _compare(pk, net, theta, main)
    for mech in ("c", "d", "b,d"):
        _compare(pk, net, theta, main, mech)


@pytest.mark.parametrize("periodic", [(True, True, False), (False, False, False)])
def test_walled_networks_agree_with_the_oracle(periodic):
    pk = lattice_packing("bcc", 2, radius=1.0, spacing=1.03, jitter=0.08, seed=2,
                         periodic=periodic)
    net = build_network(pk, pore_radius=True)
    wall = (net.pore_spheres < 0).any(1)
    assert wall.any()
    c = _compare(pk, net, 30.0, True)
    g = cooperative_geometry(net, pk)
    # units with a wall vertex take no ring and no cooperative event
    assert np.all(np.isnan(g.kc[wall])) and np.all(np.isnan(g.kd[wall]))
    assert 0 <= c.s_max <= 1


@pytest.mark.parametrize("main", [False, True])
def test_mechanisms_off_through_the_kernel_is_todays_curve(main):
    pk, net = _case(3, 200)
    # a geometry with every criterion: switched off in the kernel, none of them may act
    g = cooperative_geometry(net, pk)
    assert np.isfinite(g.kd).any() and np.isfinite(g.kc).any()
    dr = drainage(net) if main else None
    base = imbibition(net, initial=dr)
    w0, pc0, _ = _initial(net, "imbibition", dr)
    k = cooperative_imbibition(net, g, (), get_convention("paper"), 0.072, w0, pc0,
                               residual_rings(g, dr, 0.072), base.process)
    np.testing.assert_array_equal(k.pc, base.pc)
    np.testing.assert_allclose(k.saturation, base.saturation, rtol=0, atol=1e-14)
    for f in ("phase_water", "trapped_air", "trapped_water", "pore_event"):
        np.testing.assert_array_equal(getattr(k, f), getattr(base, f))
    # and the public switch: every mechanism off dispatches to today's engine, bit for bit
    off = imbibition(net, initial=dr, cooperative="none")
    np.testing.assert_array_equal(off.saturation, base.saturation)
    np.testing.assert_array_equal(off.pc, base.pc)


def test_engine_tables_follow_the_network_and_stay_out_of_pickles(small):
    # the engine keeps its tables (adjacency, body thresholds per convention, support keys)
    # with the geometry; another network of the same size, here with smaller pores (so
    # other body thresholds), must not run on them, and a pickled geometry carries none
    pk, net = small
    g = cooperative_geometry(net, pk)
    a = imbibition(net, cooperative="all", geometry=g)
    other = dataclasses.replace(net, pore_radius=0.8 * net.pore_radius)
    b = imbibition(other, cooperative="all", geometry=g)
    g2 = pickle.loads(pickle.dumps(g))
    assert "_engine_tables" in vars(g) and "_engine_tables" not in vars(g2)
    fresh = imbibition(other, cooperative="all", geometry=g2)
    assert not np.array_equal(a.pc, b.pc)
    np.testing.assert_array_equal(b.pc, fresh.pc)
    np.testing.assert_array_equal(b.saturation, fresh.saturation)
    np.testing.assert_array_equal(b.phase_water, fresh.phase_water)
    # and back on the first network: its own curve again
    np.testing.assert_array_equal(imbibition(net, cooperative="all", geometry=g).pc, a.pc)


@pytest.mark.parametrize("use_d", [False, True])
@pytest.mark.parametrize("start", ["primary", "main"])
def test_start_support_levels_lead_down_to_the_top(use_d, start):
    # the start's support levels (pore tree, or the link tree with ring merger): every top
    # air pore at level 0, every other air pore linked to the top has an air neighbour of
    # lower level (so following supports downhill reaches the top), and the air trapped at
    # the start is exactly the air with no path to a top pore through air (breadth first
    # search here, on the network's throats)
    from granpore.invasion._coop_engine import NO_LEVEL, support_start
    from granpore.invasion.cooperative_engine import _convention_tables, _engine_tables

    pk, net = _case(6, 150)
    g = cooperative_geometry(net, pk)
    conv = get_convention("paper")
    water0 = np.zeros(net.n_pores, bool) if start == "primary" else \
        np.asarray(drainage(net).phase_water, bool).copy()
    tab = _engine_tables(g, net)
    _, s_pore, s_link, s_rows = _convention_tables(net, conv, tab)
    lvl, trapped = support_start(water0, net.pore_top, tab["pt_ptr"], tab["pt_y"], s_pore,
                                 s_link, s_rows, use_d)
    air = ~water0
    tp = net.throat_pores[throat_open(net)]
    nb = [[] for _ in range(net.n_pores)]
    for a, b in tp:
        if a != b:
            nb[a].append(b)
            nb[b].append(a)
    linked = air & net.pore_top
    todo = list(np.flatnonzero(linked))
    while todo:
        x = todo.pop()
        for y in nb[x]:
            if air[y] and not linked[y]:
                linked[y] = True
                todo.append(y)
    assert linked.sum() > 10
    np.testing.assert_array_equal(trapped, air & ~linked)
    assert np.all(lvl[~linked] == NO_LEVEL)
    assert np.all(lvl[linked & net.pore_top] == 0)
    for x in np.flatnonzero(linked & ~net.pore_top):
        assert lvl[x] > 0 and any(air[y] and lvl[y] < lvl[x] for y in nb[x]), x


def test_kept_start_trees_are_per_start_convention_and_mechanisms():
    # the engine keeps the start's support tree (levels, trapped air) per convention, ring
    # merger on / off and start phases; runs of every start in turn on one geometry must
    # equal runs on fresh geometries: a tree kept for another start would carry its water
    # and trapped air into this one (primary's all-air tree has none of main's water). The
    # convention and (d) only shape the tree (which trees cut fewer supports), not the curve,
    # so what can fail here is the start's phases in the key (checked: dropped, it fails)
    pk, net = _case(4, 120)
    g = cooperative_geometry(net, pk)
    dr = drainage(net)
    scan = drainage(net, pc=[dr.pc[len(dr.pc) // 2]])     # another start: partly drained
    cases = [(ini, mech, preset) for ini in (None, dr, scan) for mech in ("c", "d", "all")
             for preset in ("paper", "yade")]
    fresh = {}
    for rnd in range(2):        # the second round reuses what the first one kept
        for i, (ini, mech, preset) in enumerate(cases):
            a = imbibition(net, initial=ini, cooperative=mech, geometry=g, preset=preset)
            if rnd == 0:
                fresh[i] = imbibition(net, initial=ini, cooperative=mech, preset=preset,
                                      geometry=cooperative_geometry(net, pk))
            b = fresh[i]
            np.testing.assert_array_equal(a.pc, b.pc)
            np.testing.assert_array_equal(a.saturation, b.saturation)
            np.testing.assert_array_equal(a.trapped_air, b.trapped_air)
            np.testing.assert_array_equal(a.pore_event, b.pore_event)
    assert len(g._engine_tables[1]["starts"]) <= 4          # only the last few are kept


@pytest.mark.parametrize("kind", ["sc", "fcc"])
def test_lattices_fill_one_level_per_pore_type_with_every_mechanism(kind):
    # equal touching spheres: ring merger lies below the body thresholds (SC 0.707 < 2.73,
    # FCC 4.10 < 4.83 < 8.90, in units of 1/R), so cooperation changes nothing here and
    # the curve keeps one level per pore type
    pk = lattice_packing(kind, 3, radius=1.0)
    net = build_network(pk, pore_radius=True)
    g = cooperative_geometry(net, pk)
    base = imbibition(net)
    c = imbibition(net, cooperative="all", geometry=g)
    np.testing.assert_array_equal(c.phase_water, base.phase_water)
    assert np.unique(base.pore_pc[np.isfinite(base.pore_pc)]).size == np.unique(
        c.pore_pc[np.isfinite(c.pore_pc)]).size
    kd = g.kd[np.isfinite(g.kd)]
    merger = {"sc": np.sqrt(2) / 2, "fcc": 3 * (1 + np.sqrt(3)) / 2}[kind]
    # the engine's critical curvature of the ring merger on the lattice faces
    assert kd.size and np.max(np.abs(kd[np.abs(kd - merger) < 0.05] - merger)) < 1e-9


def test_curves_are_quasi_static_and_snap_off_closes_air_throats():
    pk, net = _case(5, 200)
    g = cooperative_geometry(net, pk)
    dr = drainage(net)
    for mech in ("c", "d", "all"):
        c = imbibition(net, initial=dr, cooperative=mech, geometry=g)
        assert np.all(np.diff(c.pc) <= 0) and np.all(np.diff(c.saturation) >= -1e-15)
        assert not np.any(c.phase_water & c.trapped_air)
        assert c.s_initial == pytest.approx(dr.saturation[-1], abs=1e-12)
    d = imbibition(net, initial=dr, cooperative="d", geometry=g)
    assert d.stats["snap_off"] > 0 and d.stats["filled_by_c"] == 0
    # a closed throat separates two air units, and it is closed to air: no snapped-off
    # throat lies inside an air cluster that the curve calls connected through it
    tp = net.throat_pores[d.throat_water]
    assert not d.phase_water[tp].any()


def test_lateral_translation_gives_the_same_curve():
    pk, net = _case(6, 60)
    # lateral shift (the reservoirs are the top and bottom layers of the box)
    d = np.array([0.37, 0.21, 0.0]) * pk.lengths
    sh = pk.__class__(**{**pk.__dict__, "positions": (pk.positions + d) % pk.lengths})
    net2 = build_network(sh, pore_radius=True)
    a = imbibition(net, cooperative="all", packing=pk, initial=drainage(net))
    b = imbibition(net2, cooperative="all", packing=sh, initial=drainage(net2))
    np.testing.assert_allclose(np.sort(a.pc), np.sort(b.pc), rtol=1e-9)
    assert a.s_max == pytest.approx(b.s_max, abs=1e-9)
    assert a.stats["snap_off"] == b.stats["snap_off"]


def test_api_checks_and_chaining(small):
    pk, net = small
    with pytest.raises(ValueError, match="needs the sphere geometry"):
        imbibition(net, cooperative="all")
    with pytest.raises(ValueError, match="event protocol only"):
        imbibition(net, cooperative="c", packing=pk, pc=[100.0, 50.0])
    with pytest.raises(ValueError, match="cooperative: 'x'"):
        imbibition(net, cooperative="x", packing=pk)
    g = cooperative_geometry(net, pk)
    with pytest.raises(ValueError, match="advancing angle"):
        imbibition(net, cooperative="c", geometry=g, advancing_angle_deg=20.0)
    other = build_network(random_packing(30, seed=9), pore_radius=True)
    with pytest.raises(ValueError, match="computed for"):
        imbibition(other, cooperative="c", geometry=g)
    assert parse_mechanisms("preset", "grains") == ("b", "c", "d")
    assert parse_mechanisms("preset", "paper") == ()
    assert parse_mechanisms("d, c") == ("c", "d")
    # chained processes: the geometry from `packing` once, main drainage after it
    cs = run_processes(net, ["primary_imbibition", "main_drainage"], cooperative="all",
                       packing=pk)
    assert cs["primary_imbibition"].stats["cooperative"] == "b,c,d"
    assert 0 <= cs["main_drainage"].saturation[-1] <= 1
    assert cs["primary_imbibition"].state_at(cs["primary_imbibition"].pc[-1]) is not None


def test_wall_throats_take_their_ring_merger_from_the_interior_side():
    """A throat between an interior unit and a wall unit (a wall as fourth vertex, no ring
    geometry of its own) takes the face's ring merger (d), which needs its three spheres only,
    from the interior unit, on whichever side of throat_pores that unit is: swapping every
    throat's two sides changes no threshold."""
    import dataclasses

    pk = random_packing(150, porosity=0.40, mean_radius=1e-4, seed=5,
                        periodic=(False, False, False))
    net = build_network(pk, pore_radius=True)
    flipped = dataclasses.replace(net, throat_pores=np.ascontiguousarray(net.throat_pores[:, ::-1]))
    wall = np.any(net.pore_spheres < 0, axis=1)
    tp = net.throat_pores
    mixed = wall[tp[:, 0]] ^ wall[tp[:, 1]]
    assert mixed.sum() > 20
    kd = []
    for nw in (net, flipped):
        g = cooperative_geometry(nw, pk, mechanisms="d")
        u, f = g.throat_unit[mixed], g.throat_face[mixed]
        assert np.all(u >= 0) and not wall[u].any()              # the interior side
        kd.append(g.kd[u, f])
    assert np.isfinite(kd[0]).any()
    np.testing.assert_array_equal(kd[0], kd[1])


def _periodic_geometry(n=120, seed=7):
    pk = random_packing(n, porosity=0.40, mean_radius=1e-4, seed=seed)
    net = build_network(pk, pore_radius=True)
    return pk, net, cooperative_geometry(net, pk, advancing_angle_deg=20.0)


def test_one_ring_family_per_sphere_pair():
    """Every unit around an edge sees the same ring (one family per sphere pair and periodic
    image): the same gap limit exactly, equal to the per-unit computation to rounding of the
    gap d - R1 - R2 (ill-conditioned at near contacts)."""
    from granpore.invasion import ring_geometry as rg

    pk, net, g = _periodic_geometry()
    km = g.rings.kappa_max
    ids = g.edge_id
    fin = np.isfinite(km)
    lo = np.full(g.edge_kappa_max.size, np.inf)
    hi = np.full(g.edge_kappa_max.size, -np.inf)
    np.minimum.at(lo, ids[fin], km[fin])
    np.maximum.at(hi, ids[fin], km[fin])
    seen = np.isfinite(lo)
    assert seen.sum() > 50 and np.array_equal(lo[seen], hi[seen])
    own = rg.UnitRings(g.unit_x, g.unit_r, np.radians(20.0)).kappa_max
    assert np.array_equal(np.isfinite(own), fin)
    np.testing.assert_allclose(km[fin], own[fin], rtol=1e-8)


def test_ring_merger_once_per_throat_face():
    """(d) is computed once per throat face and copied to the unit on the other side: both
    sides equal the full per-unit computation (to the root's tolerance), corner by corner."""
    from granpore.invasion import ring_geometry as rg

    pk, net, g = _periodic_geometry()
    full = rg.ring_merger_curvature(g.unit_x, g.unit_r, np.radians(20.0), g.rings)
    tf = rg.throat_faces(net)
    both = np.all(tf >= 0, axis=1)
    assert both.sum() > 100
    for s in (0, 1):
        u, f = net.throat_pores[both, s], tf[both, s]
        a, b = g.kd[u, f], full[u, f]
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        np.testing.assert_allclose(a[np.isfinite(a)], b[np.isfinite(b)], rtol=1e-9)


def test_indexed_heap_pops_what_a_heap_of_every_candidate_would():
    """The engine's heap holds each pore and throat once, at its best candidate: popping it
    gives, item by item, the first entries of a plain heap of every candidate (heapq), ties
    (equal keys) included, with the heap's shape checked after every step (each slot's
    children, 4 i + 1 to 4 i + 4, not before it; every item's slot); and an entry at the
    level's own key stays there."""
    import heapq

    from granpore.invasion._coop_engine import _heap_pop, _offer

    rng = np.random.default_rng(3)
    m, nt = 12, 5

    def item(v):
        return v % m if v < 3 * m else v - 2 * m

    for _ in range(60):
        hq = np.empty((m + nt + 1, 2))
        hq[-1, 0] = np.nan
        hpos = np.full(m + nt + 1, -1, np.int64)
        hpos[-1] = 0
        n, plain, offers = 0, [], 0
        for _ in range(120):
            if rng.random() < 0.7:
                v = int(rng.integers(0, 3 * m + nt))        # kind * m + pore, or 3 m + throat
                k = -float(rng.integers(0, 5))             # few keys: many ties
                heapq.heappush(plain, (k, v))
                n = _offer(hq, hpos, n, k, v, m)
                offers += 1
            elif plain:
                want = heapq.heappop(plain)
                got = (hq[0, 0], int(hq[0, 1]))
                n = _heap_pop(hq, hpos, n, m)
                assert got == want
                # the popped item is applied or invalid: its other entries are dropped
                it = item(want[1])
                plain = [e for e in plain if item(e[1]) != it]
                heapq.heapify(plain)
                assert n == len({item(e[1]) for e in plain})
            else:
                assert n == 0
            rows = [tuple(r) for r in hq[:n]]
            assert all(rows[(i - 1) // 4] <= rows[i] for i in range(1, n))
            assert all(hpos[item(int(hq[i, 1]))] == i for i in range(n))
        assert hpos[-1] == offers
    # the level's key: an entry there stays, an offer there replaces a better one
    hq = np.empty((2 + 4 + 1, 2))       # heap rows (m = 2 items), stash rows, the last row
    hq[-1] = (-2.0, 2)                   # the level's key, the stash's end
    hpos = np.array([-1, -1, 0])
    n = _offer(hq, hpos, 0, -2.0, 0, 2)      # pore 0 at the level
    n = _offer(hq, hpos, n, -5.0, 2, 2)      # a better one: the level's stays
    n = _offer(hq, hpos, n, -5.0, 1, 2)      # pore 1, above the level: to the stash
    assert n == 1 and hpos[1] == -2 - 2 and tuple(hq[2]) == (-5.0, 1.0) and hq[-1, 1] == 3
    n = _offer(hq, hpos, n, -4.0, 1, 2)      # a worse one above the level: no change
    assert tuple(hq[2]) == (-5.0, 1.0)
    n = _offer(hq, hpos, n, -2.0, 3, 2)      # pore 1 at the level: replaces it
    assert n == 2 and sorted(hq[:2, 0]) == [-2.0, -2.0] and hpos[1] in (0, 1)
    assert np.isnan(hq[2, 0])                # (its stash row is dead)


@pytest.mark.parametrize("n, size", [(1, 0), (1, 7), (5, 100), (1000, 300), (64, 10_000)])
def test_stable_order_is_numpys_stable_argsort(n, size):
    # the engine's tables group half-edges, corners and edges with a counting sort: its
    # order and group pointer must be numpy's stable argsort and cumulative bincount
    from granpore.invasion._coop_engine import stable_order

    keys = np.random.default_rng(n + size).integers(0, n, size)
    ptr, order = stable_order(keys.astype(np.int64), n)
    np.testing.assert_array_equal(order, np.argsort(keys, kind="stable"))
    np.testing.assert_array_equal(ptr, np.r_[0, np.cumsum(np.bincount(keys, minlength=n))])
