"""The Yade step-loop emulator (granpore.invasion.reference.yade_steps) and its graph searches.

yade_steps is written from Yade's TwoPhaseFlowEngine loop with scipy searches, independently of
granpore's heap / union-find engine; with nothing closed it is the step protocol and must give
the same saturations (an oracle in both directions). Hand-made networks check its answers
against values worked out by hand (units of 1 m^3 void, radii in micrometres, gamma = 0.072,
paper preset: drainage 2 gamma / r_ij, imbibition 2 gamma / max(r_i, r_ij)).
"""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import PRESETS, drainage, imbibition, run_processes
from granpore.invasion.reference import reachable, reservoir_connected, yade_steps
from granpore.invasion.testing import delaunay_network, network_from_lists

G = 0.072
U = 1e-6


def pc(r_um: float) -> float:
    return 2.0 * G / (r_um * U)


# ----------------------------------------------------------------------------- graph searches
def test_reachable_follows_only_masked_directed_edges():
    # 0 -> 1 -> 2 -> 3, 3 -> 4 masked off, 4 -> 0 (against the search), 5 alone
    src, dst = np.array([0, 1, 2, 3, 4]), np.array([1, 2, 3, 4, 0])
    mask = np.array([True, True, True, False, True])
    start = np.zeros(6, bool)
    start[1] = True
    assert reachable(6, start, src, dst, mask).tolist() == [False, True, True, True, False, False]
    start[5] = True
    assert reachable(6, start, src, dst, mask).tolist() == [False, True, True, True, False, True]


def test_reservoir_connected_ignores_closed_throats():
    # 0 (reservoir) - 1 - 2, throat 1-2 closed (r = 0); 3 - 4 with no reservoir
    net = network_from_lists([(0, 1), (1, 2), (3, 4)], np.array([1, 0, 1]) * U, n_pores=5,
                             top=[0], bottom=[4])
    phase = np.ones(5, bool)
    got = reservoir_connected(net, phase, net.pore_top)
    assert got.tolist() == [True, True, False, False, False]
    phase[1] = False   # the other phase in 1 cuts 0 from 2
    assert reservoir_connected(net, phase, net.pore_top).tolist() == [True, False, False,
                                                                       False, False]


# ----------------------------------------------------------------------------- by hand
def chain():
    # top 0 - 1 - 2 - 3 - bottom 4; throat radii 4, 2, 3, 1 um; pore radii 9, 7, 6, 5, 9 um
    return network_from_lists([(0, 1), (1, 2), (2, 3), (3, 4)], np.array([4, 2, 3, 1]) * U,
                              n_pores=5, top=[0], bottom=[4],
                              pore_radius=np.array([9, 7, 6, 5, 9]) * U)


def test_chain_by_hand():
    lv_dr, lv_im = [pc(3.5), pc(2.5), pc(1.5)], [pc(4.5), pc(5.5), pc(6.5), pc(7.5)]
    em = yade_steps(chain(), lv_dr, lv_im)
    # drainage: 1 enters through 4 um; 2 needs 2g/2um, then 3 follows through 3 um
    np.testing.assert_allclose(em["drainage"][1], [2 / 3, 2 / 3, 0.0], atol=1e-15)
    # imbibition (R = r_i > r_ij here): 3 fills below 2g/5um, 2 below 2g/6um, 1 below 2g/7um
    np.testing.assert_allclose(em["imbibition"][1], [0.0, 1 / 3, 2 / 3, 1.0], atol=1e-15)
    np.testing.assert_array_equal(em["drainage"][0], lv_dr)
    np.testing.assert_array_equal(em["imbibition"][0], lv_im)


def test_dead_end_traps_water_by_hand():
    # 0 top - 1 - 2 - 4 bottom; 3 hangs on 1 only (throat 3 um): cut off when 1 drains first
    net = network_from_lists([(0, 1), (1, 2), (2, 4), (1, 3)], np.array([5, 2, 1, 3]) * U,
                             n_pores=5, top=[0], bottom=[4], pore_radius=np.full(5, 9 * U))
    em = yade_steps(net, [pc(4), pc(1.5)], [pc(100)])
    np.testing.assert_allclose(em["drainage"][1], [2 / 3, 1 / 3], atol=1e-15)
    # in one coarse level 3 follows 1 before the trapping check: nothing trapped
    em1 = yade_steps(net, [pc(1.5)], [pc(100)])
    np.testing.assert_allclose(em1["drainage"][1], [0.0], atol=1e-15)


def side_loop(with_t3: bool):
    # top 0 -t0- 1 -t1- 2 -t2- bottom 3, and 0 -t3- 4 -t4- 2 (t3 closed to invasion);
    # throat radii 5, 4, 3, 4.5, (5) um; pore radii: 2 is narrow (3.5 um), 1 and 4 are 6 um
    thr = [(0, 1), (1, 2), (2, 3), (4, 2)] + ([(0, 4)] if with_t3 else [])
    r = [5, 4, 3, 4.5] + ([5] if with_t3 else [])
    return network_from_lists(thr, np.array(r) * U, n_pores=5, top=[0], bottom=[3],
                              pore_radius=np.array([9, 6, 3.5, 9, 6]) * U)


def test_closed_throat_links_the_air_in_the_trapping_check():
    """Imbibition at 2g/4um fills the narrow unit 2 only (R = max(3.5, 3) um); the air of 4
    then reaches the top only through the closed throat t3. Closed for invasion but linking
    (Yade's wall facets), it keeps that air untrapped, so 4 fills below 2g/6um with 1:
    S = 1/3, 1. Without t3 the air of 4 is trapped: S = 1/3, 2/3."""
    lv_dr, lv_im = [pc(0.5)], [pc(4), pc(7)]
    net = side_loop(True)
    closed = np.zeros(net.n_throats, bool)
    closed[4] = True
    em = yade_steps(net, lv_dr, lv_im, closed=closed)
    np.testing.assert_allclose(em["drainage"][1], [0.0], atol=1e-15)
    np.testing.assert_allclose(em["imbibition"][1], [1 / 3, 1.0], atol=1e-15)
    net = side_loop(False)
    em = yade_steps(net, lv_dr, lv_im)
    np.testing.assert_allclose(em["imbibition"][1], [1 / 3, 2 / 3], atol=1e-15)
    im = imbibition(net, initial=drainage(net, pc=lv_dr), pc=lv_im)    # the engine agrees
    np.testing.assert_allclose(im.saturation, [1 / 3, 2 / 3], atol=1e-15)


def test_no_air_trapping_by_hand():
    em = yade_steps(side_loop(False), [pc(0.5)], [pc(4), pc(7)], air_trapping=False)
    np.testing.assert_allclose(em["imbibition"][1], [1 / 3, 1.0], atol=1e-15)


# ----------------------------------------------------------------------------- vs the engine
@pytest.mark.parametrize("seed", [0, 5, 11])
@pytest.mark.parametrize("preset", ["paper", "yade"])
@pytest.mark.parametrize("quantize", [None, 6])
def test_equals_the_step_protocol_on_random_networks(seed, preset, quantize):
    """Same saturation after every level as drainage / imbibition with pc=levels (quantize:
    radii on 6 values, many exact ties)."""
    net = delaunay_network(350, seed=seed, quantize=quantize)
    st = run_processes(net, ["primary_drainage", "main_imbibition"], preset=preset,
                       protocol="steps", pc_steps=25)
    dr, im = st["primary_drainage"], st["main_imbibition"]
    em = yade_steps(net, dr.pc_levels, im.pc_levels, preset)
    np.testing.assert_allclose(em["drainage"][1], dr.saturation, rtol=0, atol=1e-12)
    np.testing.assert_allclose(em["imbibition"][1], im.saturation, rtol=0, atol=1e-12)


def test_gamma_and_a_convention_object():
    """Only Pc / gamma matters: levels and gamma scaled together give the same curve; a
    Convention works as the preset's name does."""
    net = delaunay_network(300, seed=2)
    dr = drainage(net, pc=np.geomspace(100, 5000, 12))
    im = imbibition(net, initial=dr, pc=np.geomspace(5000, 100, 12))
    a = yade_steps(net, dr.pc_levels, im.pc_levels, "paper")
    b = yade_steps(net, dr.pc_levels * 3, im.pc_levels * 3, PRESETS["paper"], gamma=3 * G)
    np.testing.assert_array_equal(a["drainage"][1], b["drainage"][1])
    np.testing.assert_array_equal(a["imbibition"][1], b["imbibition"][1])
    np.testing.assert_allclose(a["drainage"][1], dr.saturation, atol=1e-12)
    np.testing.assert_allclose(a["imbibition"][1], im.saturation, atol=1e-12)


def test_without_air_trapping_water_fills_all_it_is_linked_to():
    """air_trapping=False ends a main imbibition below every threshold with water in every
    internal unit that open throats link to the water reservoir (connected components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    net = delaunay_network(400, seed=3)
    st = run_processes(net, ["primary_drainage", "main_imbibition"], protocol="steps",
                       pc_steps=20)
    lv_im = np.append(st["main_imbibition"].pc_levels, 1e-3)
    em = yade_steps(net, st["primary_drainage"].pc_levels, lv_im, air_trapping=False)
    tp = net.throat_pores[net.throat_radius > 0]
    _, lab = connected_components(coo_matrix((np.ones(len(tp)), (tp[:, 0], tp[:, 1])),
                                             shape=(net.n_pores,) * 2), directed=False)
    linked = np.isin(lab, np.unique(lab[net.pore_bottom]))
    v, inside = net.pore_volume, net.pore_internal
    assert em["imbibition"][1][-1] == pytest.approx(v[inside & linked].sum() / v[inside].sum(),
                                                    abs=1e-12)
