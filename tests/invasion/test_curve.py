"""`Curve` and `State` (granpore.invasion.curve): the saturation of a state recomputed from
its phases and the unit volumes, the step-function reading of a curve from its definition,
Young-Laplace scaling (Pc proportional to gamma) against a fresh run, and exact round trips
through .npz and CSV.

Network: the regular-triangulation network of a random periodic packing (300 spheres)."""

import numpy as np
import pytest

from granpore.invasion import Curve, drainage, imbibition
from granpore.network import build_network
from granpore.network.testing import random_packing

GAMMA = 0.072


@pytest.fixture(scope="module")
def net():
    return build_network(random_packing(300, porosity=0.40, mean_radius=1e-4, seed=4))


@pytest.fixture(scope="module")
def curves(net):
    dr = drainage(net, gamma=GAMMA)
    return {"dr": dr, "pi": imbibition(net, gamma=GAMMA), "mi": imbibition(net, gamma=GAMMA,
                                                                           initial=dr)}


def _saturation(net, water):
    """S = water volume of the internal units / their void volume (the module's definition)."""
    v = net.pore_volume * net.pore_internal
    return float(v[water].sum() / v.sum())


def _read_step(curve, level):
    """S after every event reached at `level`: the last point with Pc <= level (drainage) or
    Pc >= level (imbibition), s_initial before the first (written from the definition)."""
    hit = curve.pc <= level if curve.direction == "drainage" else curve.pc >= level
    idx = np.flatnonzero(hit)
    return curve.s_initial if idx.size == 0 else curve.saturation[idx.max()]


@pytest.mark.parametrize("name", ["dr", "pi", "mi"])
def test_sampled_reads_the_step_function(curves, name):
    c = curves[name]
    pts = np.unique(c.pc)
    levels = np.concatenate([pts, np.sqrt(pts[1:] * pts[:-1]), [pts[0] / 2, pts[-1] * 2]])
    lv, s = c.sampled(levels)
    np.testing.assert_array_equal(lv, levels)
    np.testing.assert_array_equal(s, [_read_step(c, x) for x in levels])
    with pytest.raises(ValueError, match="pc_levels"):
        c.sampled([1.0, np.nan])


@pytest.mark.parametrize("name", ["dr", "pi", "mi"])
def test_state_at_holds_the_curve_saturation(net, curves, name):
    """The phases of `state_at(pc)` give back, through the unit volumes, the saturation the
    curve reads at that pc; trapped units of the displaced phase stay so at later states; at
    the far end the state is the final one, trapping included."""
    c = curves[name]
    pts = np.unique(c.pc)
    levels = np.quantile(pts, [0.0, 0.25, 0.5, 0.75, 1.0])
    states = [c.state_at(x) for x in (levels if c.direction == "drainage" else levels[::-1])]
    for st in states:
        assert st.source == c.process
        assert _saturation(net, st.phase_water) == pytest.approx(c.sampled([st.pc])[1][0],
                                                                 abs=1e-12)
    # the displaced phase, once trapped, keeps its units for the rest of the process
    assert states[-1].trapped.any()
    for a, b in zip(states, states[1:]):
        if c.direction == "drainage":
            assert np.all(b.phase_water[a.trapped & a.phase_water])
        else:
            assert not np.any(b.phase_water[a.trapped & ~a.phase_water])
    end = c.state_at(pts[-1] if c.direction == "drainage" else pts[0])
    fin = c.final_state()
    np.testing.assert_array_equal(end.phase_water, fin.phase_water)
    np.testing.assert_array_equal(end.trapped, fin.trapped)
    assert _saturation(net, fin.phase_water) == pytest.approx(c.s_final, abs=1e-12)
    with pytest.raises(ValueError, match="pc: nan"):
        c.state_at(float("nan"))


def test_end_points_of_primary_and_main_curves(curves):
    """Primary drainage starts saturated and ends at its residual S_r; primary imbibition
    starts at 0 (S_r = 0, as the paper sets) and ends at S_max = 1 - trapped air; the main
    imbibition starts where the drainage ended."""
    dr, pi, mi = curves["dr"], curves["pi"], curves["mi"]
    assert dr.s_initial == 1.0 and dr.s_max == 1.0 and dr.s_r == dr.s_final < 0.5
    assert pi.s_initial == 0.0 and pi.s_r == 0.0 and pi.s_max == pi.s_final > 0.5
    assert mi.s_initial == pytest.approx(dr.s_final, abs=1e-12) and mi.s_r == mi.s_initial
    assert len(dr) == dr.pc.size == dr.saturation.size > 10
    assert np.all(np.diff(dr.saturation) <= 0) and np.all(np.diff(pi.saturation) >= 0)


def test_rescaled_equals_a_run_at_the_other_surface_tension(net, curves):
    """Young-Laplace: every entry pressure is proportional to gamma, so the curve for another
    gamma has the same saturations at Pc scaled by gamma'/gamma."""
    g2 = 0.031
    for c, fresh in ((curves["dr"], drainage(net, gamma=g2)),
                     (curves["pi"], imbibition(net, gamma=g2))):
        r = c.rescaled(g2)
        assert r.gamma == g2
        np.testing.assert_allclose(r.pc, fresh.pc, rtol=1e-12)
        np.testing.assert_array_equal(r.saturation, fresh.saturation)
        np.testing.assert_allclose(r.pore_pc, fresh.pore_pc, rtol=1e-12)
        u = np.unique(r.pc)
        mid = np.sqrt(u[len(u) // 2] * u[len(u) // 2 + 1])    # between two events
        np.testing.assert_array_equal(r.state_at(mid).phase_water,
                                      fresh.state_at(mid).phase_water)
    for bad in (0.0, -1.0, "x", float("inf")):
        with pytest.raises(ValueError, match="gamma"):
            curves["dr"].rescaled(bad)


def test_save_load_round_trip_is_exact(tmp_path, net, curves):
    c = curves["mi"]
    back = Curve.load(c.save(tmp_path / "mi.npz"))
    for f in ("pc", "saturation", "phase_water", "trapped_water", "trapped_air", "pore_pc",
              "pore_event", "initial_water"):
        np.testing.assert_array_equal(getattr(back, f), getattr(c, f), err_msg=f)
    assert (back.process, back.direction, back.protocol, back.gamma, back.s_initial) == \
        (c.process, c.direction, c.protocol, c.gamma, c.s_initial)
    assert back.convention == c.convention
    with pytest.raises(ValueError, match="with_network"):
        back.state_at(float(np.median(c.pc)))
    lv = float(np.median(c.pc))
    again = Curve.load(tmp_path / "mi.npz", network=net).state_at(lv)
    np.testing.assert_array_equal(again.trapped, c.state_at(lv).trapped)
    other = build_network(random_packing(100, porosity=0.40, mean_radius=1e-4, seed=1))
    with pytest.raises(ValueError, match="units"):
        back.with_network(other)


def test_csv_round_trip_is_exact(tmp_path, curves):
    c = curves["dr"]
    path = c.to_csv(tmp_path / "dr.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "pc_pa,saturation" and len(lines) == len(c) + 1
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    np.testing.assert_array_equal(back[:, 0], c.pc)
    np.testing.assert_array_equal(back[:, 1], c.saturation)
    df = c.to_frame()
    assert list(df.columns) == ["pc_pa", "saturation"] and len(df) == len(c)
