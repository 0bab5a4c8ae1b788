"""Curve-against-curve helpers of granpore.compare (pc_grid, mean_curve, curve_distance) on a
hand-made chain whose drainage curve is known: top 0 - 1 - 2 - 3 - bottom 4, throat radii
4, 2, 3, 1 um, units of equal volume; unit 1 drains at 2g/4um (S = 2/3), units 2 and 3 at
2g/2um (S = 0)."""

from __future__ import annotations

import numpy as np
import pytest

from granpore.compare import (
    StepCurve,
    curve_distance,
    event_difference,
    max_step_difference,
    mean_curve,
    pc_grid,
)
from granpore.invasion import drainage, imbibition
from granpore.invasion.testing import network_from_lists

G, U = 0.072, 1e-6


def pc(r_um):
    return 2 * G / (r_um * U)


@pytest.fixture(scope="module")
def chain():
    net = network_from_lists([(0, 1), (1, 2), (2, 3), (3, 4)], np.array([4, 2, 3, 1]) * U,
                             n_pores=5, top=[0], bottom=[4],
                             pore_radius=np.array([9, 7, 6, 5, 9]) * U)
    dr = drainage(net)
    return dr, imbibition(net, initial=dr)


def test_pc_grid_spans_the_events_in_process_order(chain):
    dr, im = chain
    lv = pc_grid([dr], 7)
    assert lv[0] == pytest.approx(pc(4)) and lv[-1] == pytest.approx(pc(2))
    assert np.all(np.diff(lv) > 0) and lv.size == 7
    np.testing.assert_allclose(np.diff(np.log(lv)), np.log(2) / 6)   # geometric: 2x in 6
    lvi = pc_grid([im], 5)
    assert np.all(np.diff(lvi) < 0)


def test_mean_curve_by_hand(chain):
    dr, _ = chain
    doubled = dr.rescaled(2 * G)                 # the same curve at twice the Pc
    lv = [pc(5), pc(3), pc(1.5), pc(0.5)]        # S: (1, 1), (2/3, 1), (0, 2/3), (0, 0)
    got_lv, m, sd = mean_curve([dr, doubled], lv)
    np.testing.assert_array_equal(got_lv, lv)
    np.testing.assert_allclose(m, [1, 5 / 6, 1 / 3, 0])
    np.testing.assert_allclose(sd, np.array([0, 1 / 3, 2 / 3, 0]) / np.sqrt(2))
    _, m1, sd1 = mean_curve([dr], lv)
    np.testing.assert_allclose(m1, [1, 2 / 3, 0, 0])
    assert not sd1.any()
    with pytest.raises(ValueError, match="at least one"):
        mean_curve([], lv)


def test_curve_distance_by_hand(chain):
    dr, _ = chain
    doubled = dr.rescaled(2 * G)
    # between 2g/2um and 2 x 2g/2um one curve is empty, the other still holds 2/3
    assert curve_distance(dr, doubled) == pytest.approx(2 / 3)
    assert curve_distance(doubled, dr) == pytest.approx(2 / 3)
    assert curve_distance(dr, dr) == 0.0


def test_event_difference_by_hand(chain):
    dr, im = chain
    d = event_difference(dr, dr.rescaled(2 * G))
    assert d["same_events"] and d["same_final_phase"]
    assert d["max_rel_dPc"] == pytest.approx(0.5) and d["max_dS"] == 0.0
    # imbibition fills 3, 2, 1 at 2g/5um, 2g/6um, 2g/7um: S 1/3, 2/3, 1 against 2/3, 1/3, 0
    d = event_difference(dr, im)
    assert d["same_events"] and not d["same_final_phase"]
    assert d["max_dS"] == pytest.approx(1.0)
    assert d["max_rel_dPc"] == pytest.approx(pc(2) / pc(7) - 1)


def test_step_curve_reads_a_step_function():
    """Drainage: S after every point with Pc <= level; imbibition: Pc >= level."""
    d = StepCurve(np.array([1.0, 2.0, 3.0]), np.array([0.8, 0.5, 0.2]), 1.0, "drainage")
    np.testing.assert_array_equal(d(np.array([0.5, 1.0, 1.5, 3.0, 4.0])),
                                  [1.0, 0.8, 0.8, 0.2, 0.2])
    i = StepCurve(np.array([3.0, 2.0]), np.array([0.4, 0.9]), 0.0, "imbibition")
    np.testing.assert_array_equal(i(np.array([4.0, 3.0, 2.5, 2.0, 1.0])),
                                  [0.0, 0.4, 0.4, 0.9, 0.9])


def test_max_step_difference_is_the_sup_of_two_step_functions():
    # a: 1 | 0.5 from Pc 1 | 0 from 3;  b: 1 | 0.3 from 2.  |a - b|: 0, 0.5, 0.2, 0.3
    a = StepCurve(np.array([1.0, 3.0]), np.array([0.5, 0.0]), 1.0, "drainage")
    b = StepCurve(np.array([2.0]), np.array([0.3]), 1.0, "drainage")
    assert max_step_difference([a], [b]) == pytest.approx(0.5)
    # against the mean of two curves: mean(a, b) = 1, 0.75, 0.4, 0.15 -> |b - mean| max 0.25
    assert max_step_difference([b], [a, b]) == pytest.approx(0.25)
