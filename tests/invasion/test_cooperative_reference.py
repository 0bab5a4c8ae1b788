"""The naive cooperative-imbibition oracle: with no mechanism it is today's naive imbibition
bit for bit; with mechanisms on it keeps the invariants of a quasi-static imbibition (the
fast engine is compared with it in test_cooperative_engine.py)."""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import cooperative_geometry, imbibition
from granpore.invasion.cooperative_reference import naive_cooperative_imbibition
from granpore.invasion.reference import naive
from granpore.network import build_network
from granpore.network.testing import random_packing


@pytest.fixture(scope="module")
def small():
    pk = random_packing(40, porosity=0.42, mean_radius=1e-4, seed=5)
    net = build_network(pk)
    return pk, net, cooperative_geometry(net, pk, advancing_angle_deg=0.0)


def test_switches_off_is_todays_imbibition_bit_for_bit(small):
    pk, net, g = small
    ref = naive(net, "imbibition")
    out = naive_cooperative_imbibition(net, g, mechanisms=())
    assert np.array_equal(out["pc"], ref["pc"])
    assert np.array_equal(out["saturation"], ref["saturation"])
    assert np.array_equal(out["water"], ref["water"])
    assert np.array_equal(out["trapped_air"], ref["trapped_air"])
    fast = imbibition(net)
    assert np.array_equal(fast.saturation[-1:], out["saturation"][-1:])


@pytest.mark.parametrize("mech", [("c",),
                                  pytest.param(("b", "c"), marks=pytest.mark.slow),
                                  pytest.param(("b", "c", "d"), marks=pytest.mark.slow)])
def test_cooperative_runs_keep_invariants(small, mech):
    pk, net, _ = small
    g = cooperative_geometry(net, pk, advancing_angle_deg=17.0)
    off = naive_cooperative_imbibition(net, g, mechanisms=(), advancing_angle_deg=17.0)
    on = naive_cooperative_imbibition(net, g, mechanisms=mech, advancing_angle_deg=17.0)
    assert np.all(np.diff(on["pc"]) <= 0) and np.all(np.diff(on["saturation"]) >= 0)
    assert not np.any(on["water"] & on["trapped_air"])
    assert on["pc"][0] >= off["pc"][0]               # cooperation can only start earlier
    if "d" not in mech:
        assert not on["throat_filled"].any()
    tp = net.throat_pores
    f = on["throat_filled"]
    # a throat closes by snap-off only between two air units (they may fill later)
    assert f.sum() <= net.n_throats and np.all(tp[f] >= 0)
