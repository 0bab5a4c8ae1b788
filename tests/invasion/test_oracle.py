"""The exact engine against independent oracles on random tetrahedral networks.

* granpore.invasion.reference.naive: a forward simulation re-labelling both phases after
  every single event (written from the rules, no heap, no union-find);
* OpenPNM 3 `Drainage` + `apply_trapping` (the step protocol) and `InvasionPercolation` +
  `apply_trapping` (Masson's reverse algorithm: the event curve), pore for pore.
"""

import numpy as np
import pytest

from granpore.invasion import algorithm, drainage, imbibition
from granpore.invasion.conventions import PRESETS, directed_thresholds
from granpore.invasion.graph import topology
from granpore.invasion.reference import naive
from granpore.invasion.testing import delaunay_network
from granpore.network.core import PoreNetwork

G = 0.072


def assert_same(curve, ref):
    np.testing.assert_array_equal(curve.pc, ref["pc"])
    np.testing.assert_allclose(curve.saturation, ref["saturation"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(curve.phase_water, ref["water"])
    np.testing.assert_array_equal(curve.trapped_water, ref["trapped_water"])
    np.testing.assert_array_equal(curve.trapped_air, ref["trapped_air"])
    np.testing.assert_array_equal(np.nan_to_num(curve.pore_pc, nan=-1.0),
                                  np.nan_to_num(ref["pore_pc"], nan=-1.0))


CASES = [dict(n_points=110, seed=1), dict(n_points=130, seed=2, quantize=5),
         dict(n_points=100, seed=3, layer=0.15), dict(n_points=120, seed=4, quantize=12)]


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("preset", ["paper", "yade"])
def test_primary_and_main_equal_naive(case, preset):
    net = delaunay_network(**case)
    pd = drainage(net, preset=preset)
    assert_same(pd, naive(net, "drainage", preset=preset))
    mi = imbibition(net, preset=preset, initial=pd)
    assert_same(mi, naive(net, "imbibition", preset=preset, initial_water=pd.phase_water))
    pi = imbibition(net, preset=preset)
    assert_same(pi, naive(net, "imbibition", preset=preset))
    md = drainage(net, preset=preset, initial=pi)
    assert_same(md, naive(net, "drainage", preset=preset, initial_water=pi.phase_water))


@pytest.mark.parametrize("seed", [5, 6, 7])
def test_restarts_stay_exact(seed, monkeypatch):
    """A tiny local-search limit forces wrong guesses; verification + restart repairs them."""
    monkeypatch.setattr(algorithm, "SEARCH_LIMIT", 4)
    net = delaunay_network(140, seed=seed, quantize=8 if seed == 6 else None)
    restarts = 0
    pi = imbibition(net)
    md = drainage(net, initial=pi)
    assert_same(md, naive(net, "drainage", initial_water=pi.phase_water))
    pd = drainage(net)
    mi = imbibition(net, initial=pd)
    assert_same(mi, naive(net, "imbibition", initial_water=pd.phase_water))
    restarts = md.stats["restarts"] + mi.stats["restarts"]
    assert restarts > 0           # the repair path was exercised


def test_scanning_curves_equal_naive():
    net = delaunay_network(120, seed=8)
    pd = drainage(net)
    st = pd.state_at(float(np.median(pd.pc)))
    sc = imbibition(net, initial=st)
    ref = naive(net, "imbibition", initial_water=st.phase_water)
    # the reversal Pc caps the running minimum from above
    ref["pc"] = np.minimum(ref["pc"], st.pc)
    ref["pore_pc"] = np.minimum(ref["pore_pc"], st.pc)
    assert_same(sc, ref)
    st2 = sc.state_at(float(np.median(sc.pc)))
    sc2 = drainage(net, initial=st2)
    ref = naive(net, "drainage", initial_water=st2.phase_water)
    # the reversal Pc caps the running maximum from below
    ref["pc"] = np.maximum(ref["pc"], st2.pc)
    ref["pore_pc"] = np.maximum(ref["pore_pc"], st2.pc)
    assert_same(sc2, ref)


@pytest.mark.parametrize("case", CASES[:3])
def test_step_protocol_equals_naive(case):
    net = delaunay_network(**case)
    ev = drainage(net)
    lv = np.geomspace(ev.pc[0] * 0.9, ev.pc[-1], 9)
    st = drainage(net, pc=lv)
    assert_same(st, naive(net, "drainage", levels=lv))
    ev_i = imbibition(net, initial=st)
    lvi = np.geomspace(ev_i.pc[0], ev_i.pc[-1] * 0.9, 7)
    sti = imbibition(net, initial=st, pc=lvi)
    assert_same(sti, naive(net, "imbibition", levels=lvi, initial_water=st.phase_water))


def permuted(net: PoreNetwork, seed: int):
    rng = np.random.default_rng(seed)
    m, t = net.n_pores, net.n_throats
    pu = rng.permutation(m)          # new index of old unit i is inv[i]
    inv = np.empty(m, dtype=np.int64)
    inv[pu] = np.arange(m)
    pt = rng.permutation(t)
    tp = inv[net.throat_pores[pt]]
    flip = rng.random(t) < 0.5
    tp[flip] = tp[flip][:, ::-1]
    new = PoreNetwork(
        pore_spheres=net.pore_spheres[pu], pore_volume=net.pore_volume[pu],
        pore_internal=net.pore_internal[pu], pore_top=net.pore_top[pu],
        pore_bottom=net.pore_bottom[pu], throat_pores=tp, throat_spheres=net.throat_spheres[pt],
        throat_radius=net.throat_radius[pt], pore_radius=net.pore_radius[pu],
        throat_radius_msp=net.throat_radius_msp[pt])
    return new, pu


@pytest.mark.parametrize("quantize", [3, 6])
def test_ties_do_not_depend_on_input_order(quantize):
    net = delaunay_network(400, seed=9, quantize=quantize)
    new, pu = permuted(net, 1)
    for fn, kw in ((drainage, {}), (imbibition, {})):
        a, b = fn(net, **kw), fn(new, **kw)
        np.testing.assert_array_equal(a.pc, b.pc)
        np.testing.assert_allclose(a.saturation, b.saturation, atol=1e-12)
        np.testing.assert_array_equal(np.nan_to_num(a.pore_pc[pu], nan=-1),
                                      np.nan_to_num(b.pore_pc, nan=-1))
        np.testing.assert_array_equal(a.trapped_water[pu], b.trapped_water)
        np.testing.assert_array_equal(a.trapped_air[pu], b.trapped_air)
    # and chained
    a = imbibition(net, initial=drainage(net))
    b = imbibition(new, initial=drainage(new))
    np.testing.assert_array_equal(a.pc, b.pc)
    np.testing.assert_array_equal(a.phase_water[pu], b.phase_water)
    assert len(a) < np.count_nonzero(~np.isnan(a.pore_pc))   # ties grouped several units


# --------------------------------------------------------------------------- OpenPNM
def openpnm_setup(net):
    """OpenPNM network of the open throats, with the same entry pressures.

    Making the two trapping definitions agree: our top units are air from the start and our
    bottom units are a water reservoir that is never invaded. In OpenPNM the inlets are the
    top units, the outlets the bottom units; throats into a bottom unit get an infinite entry
    pressure (never invaded, so outlets stay water), and before `apply_trapping` the inlets
    are marked invaded at -inf (OpenPNM otherwise counts an inlet as water until one of its
    throats is invaded, which would let it link water clusters). Closed throats (r = 0) are
    left out of the OpenPNM network, since its site percolation would connect across them.
    """
    op = pytest.importorskip("openpnm")
    keep = net.throat_radius > 0
    conns = net.throat_pores[keep]
    assert np.unique(conns).size == net.n_pores, "every unit needs an open throat here"
    topo = topology(net)
    thr = directed_thresholds(net, PRESETS["paper"], "drainage", topo.nbr, topo.throat)
    per_throat = np.empty(net.n_throats)
    per_throat[topo.throat] = thr
    entry = per_throat[keep] * G
    bottom = net.pore_bottom
    entry[bottom[conns[:, 0]] | bottom[conns[:, 1]]] = np.inf
    pn = op.network.Network(coords=net.pore_centre, conns=conns)
    pn["pore.volume"] = net.pore_volume.copy()
    pn["throat.volume"] = np.zeros(conns.shape[0])
    ph = op.phase.Phase(network=pn)
    ph["throat.entry_pressure"] = entry
    return op, pn, ph


def test_step_protocol_equals_openpnm_drainage():
    net = delaunay_network(900, seed=11)
    op, pn, ph = openpnm_setup(net)
    ev = drainage(net)
    levels = np.geomspace(ev.pc[0] * 0.95, ev.pc[-1] * 1.05, 40)
    d = op.algorithms.Drainage(network=pn, phase=ph)
    d.set_inlet_BC(pores=np.flatnonzero(net.pore_top))
    d.run(levels)
    d.set_outlet_BC(pores=np.flatnonzero(net.pore_bottom))
    d["pore.invasion_pressure"][net.pore_top] = -np.inf
    d.apply_trapping()
    ours = drainage(net, pc=levels)
    intl = net.pore_internal
    theirs_pc = np.asarray(d["pore.invasion_pressure"])
    np.testing.assert_array_equal(np.nan_to_num(ours.pore_pc, nan=np.inf)[intl], theirs_pc[intl])
    np.testing.assert_array_equal(ours.trapped_water[intl], np.asarray(d["pore.trapped"])[intl])
    assert ours.trapped_water[intl].sum() > 5          # trapping was really tested
    # saturation per level from OpenPNM's invasion pressures
    vol, vint = net.pore_volume, net.pore_volume[intl].sum()
    s = [vol[intl & ~(theirs_pc <= p)].sum() / vint for p in levels]
    np.testing.assert_allclose(ours.saturation, s, atol=1e-12)


def test_event_curve_equals_openpnm_invasion_percolation():
    net = delaunay_network(900, seed=12)
    op, pn, ph = openpnm_setup(net)
    ip = op.algorithms.InvasionPercolation(network=pn, phase=ph)
    ip.set_inlet_BC(pores=np.flatnonzero(net.pore_top))
    ip.run()
    ip.set_outlet_BC(pores=np.flatnonzero(net.pore_bottom))
    ip.apply_trapping()
    seq = np.asarray(ip["pore.invasion_sequence"], dtype=float)
    # OpenPNM invades everything in the end, also through the infinite-entry throats into the
    # outlets and from there on: those late invasions are not drainage events here
    late = ~np.isfinite(np.asarray(ip["pore.invasion_pressure"], dtype=float))
    seq[late] = np.inf
    ours = drainage(net)
    intl = net.pore_internal
    invaded = ~np.isnan(ours.pore_pc)
    np.testing.assert_array_equal(invaded[intl], np.isfinite(seq)[intl])
    np.testing.assert_array_equal(ours.trapped_water[intl], np.asarray(ip["pore.trapped"])[intl])
    # same order of invasion (no exact ties in this network: one unit per event)
    idx = np.flatnonzero(invaded & intl)
    np.testing.assert_array_equal(np.argsort(ours.pore_event[idx], kind="stable"),
                                  np.argsort(seq[idx], kind="stable"))


def test_step_protocol_restarts_stay_exact(monkeypatch):
    monkeypatch.setattr(algorithm, "SEARCH_LIMIT", 4)
    net = delaunay_network(140, seed=13)
    ev = drainage(net)
    st = drainage(net, pc=np.geomspace(ev.pc[0], ev.pc[-1], 15))
    ev_i = imbibition(net, initial=st)
    lvi = np.geomspace(ev_i.pc[0], ev_i.pc[-1] * 0.9, 25)
    sti = imbibition(net, initial=st, pc=lvi)
    assert_same(sti, naive(net, "imbibition", levels=lvi, initial_water=st.phase_water))


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20, 32))
def test_many_random_networks_equal_naive(seed):
    net = delaunay_network(250, seed=seed, quantize=7 if seed % 3 == 0 else None)
    for preset in ("paper", "yade"):
        pd = drainage(net, preset=preset)
        assert_same(pd, naive(net, "drainage", preset=preset))
        mi = imbibition(net, preset=preset, initial=pd)
        assert_same(mi, naive(net, "imbibition", preset=preset, initial_water=pd.phase_water))
        pi = imbibition(net, preset=preset)
        md = drainage(net, preset=preset, initial=pi)
        assert_same(md, naive(net, "drainage", preset=preset, initial_water=pi.phase_water))
