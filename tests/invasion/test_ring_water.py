"""Ring water in the saturation (`granpore.invasion.ring_water`): the tabulated sum against
the exact ring volumes of `ring_geometry` point by point, the drainage end equal to the start
of the main imbibition, the switch off giving today's curves, the scene key and its checks."""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import cooperative_geometry, drainage, imbibition, run_processes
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
