"""Ring water in the saturation (`granpore.invasion.ring_water`): the tabulated sum against
the exact ring volumes of `ring_geometry` point by point, the drainage end equal to the start
of the main imbibition, the switch off giving today's curves, the scene key and its checks."""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import cooperative_geometry, drainage, imbibition, run_processes
from granpore.invasion.cooperative_engine import residual_rings
from granpore.invasion.ring_water import direct_ring_water
from granpore.network import build_network
from granpore.network.testing import random_packing
from granpore.scene import SceneError, from_dict, load_scene


@pytest.fixture(scope="module")
def case():
    pk = random_packing(150, porosity=0.40, mean_radius=1e-4, seed=4)
    net = build_network(pk, pore_radius=True)
    return pk, net, cooperative_geometry(net, pk)


def test_drainage_ring_water_equals_the_exact_ring_volumes(case):
    pk, net, g = case
    plain = drainage(net)
    wet = drainage(net, ring_water=True, geometry=g)
    np.testing.assert_array_equal(wet.pc, plain.pc)
    ring = wet.saturation - plain.saturation
    assert np.all(ring >= 0) and ring[-1] > 0
    up = g.unit_pore
    intl = net.pore_internal[up]
    vint = net.pore_volume[net.pore_internal].sum()
    n = wet.pc.size
    for k in (0, n // 4, n // 2, n - 1):
        air = (~plain.initial_water[up]) | ((plain.pore_event[up] >= 0)
                                             & (plain.pore_event[up] <= k))
        exact = direct_ring_water(g, wet.pc[k] / wet.gamma, air,
                                  np.ones(g.edge_kappa_max.size, bool), intl).sum() / vint
        # the table is exact at its end nodes, linear in kappa between 32 log nodes
        tol = 1e-12 if k in (0, n - 1) else 2e-3 * exact + 1e-15
        assert ring[k] == pytest.approx(exact, abs=tol)
    assert wet.stats["ring_water_air_fill"] < 1


def test_main_imbibition_starts_where_the_drainage_ended(case):
    pk, net, g = case
    a = run_processes(net, ["primary_drainage", "main_imbibition"], geometry=g,
                      ring_water=True)
    b = run_processes(net, ["primary_drainage", "main_imbibition"])
    dr, im = a["primary_drainage"], a["main_imbibition"]
    assert im.s_initial == pytest.approx(dr.saturation[-1], abs=1e-12)
    assert im.s_initial > b["main_imbibition"].s_initial
    # the phases are today's (ring water changes S only), and S never falls
    np.testing.assert_array_equal(im.phase_water, b["main_imbibition"].phase_water)
    np.testing.assert_array_equal(im.pc, b["main_imbibition"].pc)
    assert np.all(np.diff(im.saturation) >= -1e-12)
    assert np.all(im.saturation >= b["main_imbibition"].saturation - 1e-15)
    assert 0 < im.stats["ring_water_final"] < 0.2 and im.stats["ring_water_air_fill"] < 1
    # with the mechanisms on as well
    c = imbibition(net, initial=dr, cooperative="all", geometry=g, ring_water=True)
    assert c.s_initial == pytest.approx(dr.saturation[-1], abs=1e-12)


def test_primary_imbibition_starts_dry(case):
    pk, net, g = case
    im = imbibition(net, ring_water=True, geometry=g)
    assert im.s_initial == imbibition(net).s_initial
    with pytest.raises(ValueError, match="sphere geometry"):
        imbibition(net, ring_water=True)
    with pytest.raises(ValueError, match="exact event curves only"):
        run_processes(net, ["primary_drainage"], ring_water=True, geometry=g,
                      protocol="steps")


def test_scene_key():
    tiny = load_scene("tiny")
    off = tiny.replace(**{"invasion.ring_water": False})
    assert off.hash() == tiny.hash()
    on = tiny.replace(**{"invasion.ring_water": True})
    assert on.stage_hash("invasion") != tiny.stage_hash("invasion")
    raw = {"material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
           "invasion": {"ring_water": True, "protocol": "steps"}}
    with pytest.raises(SceneError, match="invasion.ring_water"):
        from_dict(raw)


@pytest.fixture(scope="module")
def hysteresis():
    """Contact-angle hysteresis: drainage at theta_r = 0, imbibition at theta_a = 30 deg."""
    pk = random_packing(150, porosity=0.40, mean_radius=1e-4, seed=4)
    net = build_network(pk, pore_radius=True)
    g = cooperative_geometry(net, pk, advancing_angle_deg=30.0)
    c = run_processes(net, ["primary_drainage", "main_imbibition"], geometry=g,
                      ring_water=True, receding_angle_deg=0.0, advancing_angle_deg=30.0)
    plain = run_processes(net, ["primary_drainage", "main_imbibition"],
                          receding_angle_deg=0.0, advancing_angle_deg=30.0)
    return net, g, c, plain


def test_drainage_rings_are_taken_at_the_receding_angle(hysteresis):
    net, g, c, plain = hysteresis
    dr, dr0 = c["primary_drainage"], plain["primary_drainage"]
    up = g.unit_pore
    intl = net.pore_internal[up]
    vint = net.pore_volume[net.pore_internal].sum()
    air = (~dr0.initial_water[up]) | (dr0.pore_event[up] >= 0)
    wet = np.ones(g.edge_kappa_max.size, bool)
    kap = dr.pc[-1] / dr.gamma
    at_r = direct_ring_water(g, kap, air, wet, intl, angle_deg=0.0).sum() / vint
    at_a = direct_ring_water(g, kap, air, wet, intl).sum() / vint       # 30 degrees
    ring = dr.saturation[-1] - dr0.saturation[-1]
    assert ring == pytest.approx(at_r, abs=1e-12)
    assert at_r > at_a * 1.05                      # the angles differ: the test can tell


def test_main_imbibition_keeps_the_pinned_rings_of_the_drainage(hysteresis):
    """The main imbibition's start rings are the drainage's end rings, at the receding
    angle: S starts where the drainage ended (their volume at the advancing angle would be
    smaller) and never falls."""
    net, g, c, plain = hysteresis
    dr, im, im0 = c["primary_drainage"], c["main_imbibition"], plain["main_imbibition"]
    assert im.s_initial == pytest.approx(dr.saturation[-1], abs=1e-12)
    assert im.saturation[0] >= im.s_initial - 1e-12
    assert np.all(np.diff(im.saturation) >= -1e-12)
    np.testing.assert_array_equal(im.pc, im0.pc)
    # the start's rings are those of the drainage's end, at the receding angle
    up = g.unit_pore
    intl = net.pore_internal[up]
    vint = net.pore_volume[net.pore_internal].sum()
    wet0 = residual_rings(g, dr, dr.gamma, 0.0)
    kap0 = dr.pc.max() / dr.gamma
    air0 = ~im0.initial_water[up]
    at_r = direct_ring_water(g, kap0, air0, wet0, intl, angle_deg=0.0).sum() / vint
    at_a = direct_ring_water(g, kap0, air0, wet0, intl).sum() / vint
    assert im.s_initial - im0.s_initial == pytest.approx(at_r, abs=1e-12)
    assert at_r > at_a * 1.05     # unpinned, the rings would shrink at the reversal


def test_pinned_rings_keep_their_volume_until_outgrown(hysteresis):
    """ring_saturation with pinned start rings: every start ring holds
    max(its receding-angle volume at the reversal, its advancing-angle volume now)."""
    from granpore.invasion.ring_water import _table, ring_saturation

    net, g, c, plain = hysteresis
    kap0 = c["primary_drainage"].pc.max() / c["primary_drainage"].gamma
    kap = np.array([kap0, kap0 / 1.3])            # both are nodes of the table: exact
    up = g.unit_pore
    intl = net.pore_internal[up]
    vint = float(net.pore_volume[net.pore_internal].sum())
    n_u = up.size
    lev = np.full(g.edge_kappa_max.size, -1, np.int64)
    pinned = _table(g, kap[:1], 0.0)[..., 0]
    args = (g, kap, np.zeros(n_u, np.int64), np.full(n_u, 2, np.int64), lev, intl, vint)
    got = ring_saturation(*args, None, 30.0, pinned)
    free = ring_saturation(*args, None, 30.0, None)
    for k in range(2):
        at_a = _table(g, kap[k:k + 1], 30.0)[..., 0]
        assert free[k] == pytest.approx(at_a[intl].sum() / vint, rel=1e-12)
        assert got[k] == pytest.approx(np.maximum(pinned, at_a)[intl].sum() / vint, rel=1e-12)
    assert got[0] > free[0] * 1.05               # at the reversal the pinning binds


def _imbibition_rows(case):
    """The ring_saturation arguments of a primary imbibition with every mechanism (the
    engine's own edge levels; the units left air hold their rings from mid-curve on, as a
    trapped unit does)."""
    from granpore.invasion.ring_water import imbibition_edge_levels

    pk, net, g = case
    im = imbibition(net, cooperative="all", geometry=g)
    up = g.unit_pore
    npts = im.pc.size
    ev = im.pore_event[up]
    start = np.zeros(up.size, np.int64)
    end = np.where(ev >= 0, ev, npts)
    lev = imbibition_edge_levels(g, np.zeros(net.n_pores, bool), im.pore_event,
                                 np.zeros(g.edge_kappa_max.size, bool))
    vint = float(net.pore_volume[net.pore_internal].sum())
    frozen = np.where(ev >= 0, npts, npts // 2)
    return net, g, im.pc / im.gamma, start, end, lev, net.pore_internal[up], vint, frozen


def test_ring_water_cap_limits(case):
    """The cap at each pore's void: an infinite void changes nothing, bit for bit; a zero
    void leaves no ring water; the real voids never raise it."""
    from granpore.invasion.ring_water import ring_saturation

    net, g, kap, start, end, lev, intl, vint, fz = _imbibition_rows(case)
    free = ring_saturation(g, kap, start, end, lev, intl, vint, fz)
    assert free[-1] > 0
    inf = ring_saturation(g, kap, start, end, lev, intl, vint, fz,
                          pore_void=np.full(net.n_pores, np.inf))
    np.testing.assert_array_equal(inf, free)
    zero = ring_saturation(g, kap, start, end, lev, intl, vint, fz,
                           pore_void=np.zeros(net.n_pores))
    np.testing.assert_allclose(zero, 0.0, atol=1e-12 * free.max())
    real = ring_saturation(g, kap, start, end, lev, intl, vint, fz, pore_void=net.pore_volume)
    assert np.all(real <= free + 1e-15)


def test_ring_water_cap_binds_pore_by_pore(case, monkeypatch):
    """Voids set below the largest ring water of a few pores: S loses, at every point, what
    those pores hold above their void, each pore's ring water taken alone (ring_saturation
    on that pore's units only, uncapped)."""
    from granpore.invasion.ring_water import ring_saturation

    net, g, kap, start, end, lev, intl, vint, fz = _imbibition_rows(case)
    up = g.unit_pore
    free = ring_saturation(g, kap, start, end, lev, intl, vint, fz)
    alone = {}
    held = np.bincount(up, weights=fz < kap.size, minlength=net.n_pores) > 0
    for want in (True, False):             # three pores whose rings are held, three filled
        n = 0
        for p in np.unique(up[intl & (held[up] == want)]):
            r = ring_saturation(g, kap, start, end, lev, intl & (up == p), vint, fz) * vint
            if r.max() > 0:
                alone[p] = r
                n += 1
            if n == 3:
                break
    assert len(alone) == 6
    void = np.full(net.n_pores, np.inf)
    expect = free * vint
    for i, (p, r) in enumerate(alone.items()):
        void[p] = r.max() * (0.2 + 0.15 * i)       # 0.2 ... 0.95 of its largest
        expect = expect + np.minimum(r, void[p]) - r
    got = ring_saturation(g, kap, start, end, lev, intl, vint, fz, pore_void=void) * vint
    assert np.any(expect < free * vint * (1 - 1e-9))           # the cap binds
    np.testing.assert_allclose(got, expect, rtol=1e-12, atol=1e-12 * expect.max())
    # in chunks of one pore at a time, the same
    import functools

    from granpore.invasion import ring_water as rw

    monkeypatch.setattr(rw, "_cap_correction", functools.partial(rw._cap_correction, chunk=1))
    got1 = ring_saturation(g, kap, start, end, lev, intl, vint, fz, pore_void=void) * vint
    np.testing.assert_allclose(got1, got, rtol=1e-13, atol=1e-13 * expect.max())


def test_ring_water_without_mechanisms_keeps_the_gap_limits(case):
    """Ring water alone (no mechanism; the geometry computed from the packing): the gapped
    rings rupture in the drainage as with every mechanism on, so the main imbibition's
    curve is the one computed with the full geometry. (The gap limits were +inf before,
    and every gapped ring survived the drainage.)"""
    pk, net, g = case
    none = cooperative_geometry(net, pk, mechanisms=())
    assert np.isfinite(g.edge_kappa_max).any()
    np.testing.assert_array_equal(none.edge_kappa_max, g.edge_kappa_max)
    a = run_processes(net, ["main_imbibition"], ring_water=True, packing=pk,
                      cooperative="none")["main_imbibition"]
    b = run_processes(net, ["main_imbibition"], ring_water=True, geometry=g,
                      cooperative="none")["main_imbibition"]
    np.testing.assert_array_equal(a.saturation, b.saturation)
    assert a.s_initial == b.s_initial
