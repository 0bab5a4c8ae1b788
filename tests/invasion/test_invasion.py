"""Invasion on hand-made networks with answers worked out by hand, plus API and bad input.

Units of 1 m^3 void each (so S counts water units), radii in micrometres, gamma = 0.072,
paper preset unless said: drainage threshold 2 gamma / r_ij, imbibition 2 gamma / max(r_i,
r_ij) for the unit being filled.
"""

import numpy as np
import pytest

from granpore.invasion import (
    PRESETS,
    Convention,
    State,
    drainage,
    imbibition,
    run_processes,
    step_levels,
)
from granpore.invasion.testing import network_from_lists
from granpore.network.core import NetworkError

G = 0.072
U = 1e-6


def pc(r_um, factor=2.0):
    return factor * G / (r_um * U)


def chain():
    # top 0 - 1 - 2 - 3 - bottom 4
    return network_from_lists([(0, 1), (1, 2), (2, 3), (3, 4)], np.array([4, 2, 3, 1]) * U,
                              n_pores=5, top=[0], bottom=[4],
                              pore_radius=np.array([9, 5, 6, 7, 9]) * U)


def test_chain_drainage_by_hand():
    c = drainage(chain())
    # 1 enters at 2g/4um; 2 at 2g/2um; 3 (r=3um) is then reached below the running max:
    # a separate event at the same Pc (a burst)
    np.testing.assert_allclose(c.pc, [pc(4), pc(2), pc(2)], rtol=1e-9)
    np.testing.assert_allclose(c.saturation, [2 / 3, 1 / 3, 0.0])
    assert c.phase_water.tolist() == [False, False, False, False, True]
    assert not c.trapped_water.any() and not c.trapped_air.any()
    assert c.process == "primary_drainage" and c.s_initial == 1.0 and c.s_r == 0.0
    assert c.pore_event.tolist() == [-1, 0, 1, 2, -1]


def test_chain_imbibition_by_hand():
    c = imbibition(chain())
    # water from 4 fills 3 at 2g/max(7, 1)um, then 2 at 2g/max(6, 3), then 1 at 2g/max(5, 2)
    # -> running minimum: 2g/7, 2g/7 (6 < 7 means higher Pc: reached below the minimum), ...
    np.testing.assert_allclose(c.pc, [pc(7), pc(7), pc(7)], rtol=1e-9)
    np.testing.assert_allclose(c.saturation, [1 / 3, 2 / 3, 1.0])
    assert c.s_r == 0.0 and c.s_max == 1.0


def test_dead_end_traps_water():
    # 0 top - 1 - 2 - 4 bottom; 3 hangs on 1 only: cut off when 1 drains
    net = network_from_lists([(0, 1), (1, 2), (2, 4), (1, 3)], np.array([5, 2, 1, 3]) * U,
                             n_pores=5, top=[0], bottom=[4])
    c = drainage(net)
    np.testing.assert_allclose(c.pc, [pc(5), pc(2)], rtol=1e-9)
    np.testing.assert_allclose(c.saturation, [2 / 3, 1 / 3])
    assert c.trapped_water.tolist() == [False, False, False, True, False]
    assert c.s_r == pytest.approx(1 / 3)


def ring():
    # top 0 - 1; ring 1-2-3-4-1 with bottom 6 under 3; unit 5 hangs between 2 and 4
    thr = [(0, 1), (1, 2), (2, 3), (1, 4), (4, 3), (3, 6), (5, 2), (5, 4)]
    r = np.array([5, 4, 3, 3.5, 2, 1, 0.5, 0.6]) * U
    return network_from_lists(thr, r, n_pores=7, top=[0], bottom=[6],
                              pore_radius=np.array([9, 6, 5, 4, 4.5, 8, 9]) * U)


def test_loop_that_traps():
    c = drainage(ring())
    # 1 (5um), 2 (4um), 4 (3.5um): now 5 only touches air -> trapped; 3 (3um) last
    np.testing.assert_allclose(c.pc, [pc(5), pc(4), pc(3.5), pc(3)], rtol=1e-9)
    np.testing.assert_allclose(c.saturation, [0.8, 0.6, 0.4, 0.2])
    assert np.flatnonzero(c.trapped_water).tolist() == [5]


def test_two_paths_keep_water_connected():
    # 2 can drain to the bottom through 3 or through 4: cutting one path traps nothing
    thr = [(0, 1), (1, 2), (2, 3), (2, 4), (3, 5), (4, 5), (0, 3)]
    r = np.array([5, 1, 0.5, 0.4, 0.3, 0.2, 4]) * U
    net = network_from_lists(thr, r, n_pores=6, top=[0], bottom=[5])
    c = drainage(net)
    # 1 (5um), 3 (4um); 2 still reaches 5 through 4; 2 at 1um; 4 at 0.4um
    np.testing.assert_allclose(c.pc, [pc(5), pc(4), pc(1), pc(0.4)], rtol=1e-9)
    assert not c.trapped_water.any()
    assert c.s_r == 0.0


def reconnect():
    # 1 and 3 touch both reservoirs, 2 sits between them only
    thr = [(4, 1), (4, 3), (0, 1), (0, 3), (1, 2), (2, 3)]
    r = np.array([1, 1, 3, 1, 2, 2.5]) * U
    return network_from_lists(thr, r, n_pores=5, top=[0], bottom=[4],
                              pore_radius=np.array([9, 1, 5, 1.2, 9]) * U)


def test_trapped_air_reconnects_in_main_drainage():
    net = reconnect()
    pi = imbibition(net)
    # water fills 1 (2g/1um) and 3 (2g/1.2um); the air in 2 is then cut off
    np.testing.assert_allclose(pi.pc, [pc(1), pc(1.2)], rtol=1e-9)
    assert pi.trapped_air.tolist() == [False, False, True, False, False]
    assert pi.s_max == pytest.approx(2 / 3)
    md = drainage(net, initial=pi)
    assert md.process == "main_drainage"
    # air enters 1 (3um); the trapped air of 2 rejoins and enters 3 through 2-3 (2.5um),
    # before the direct throat 0-3 (1um) would allow it
    np.testing.assert_allclose(md.pc, [pc(3), pc(2.5)], rtol=1e-9)
    np.testing.assert_allclose(md.saturation, [1 / 3, 0.0])
    assert not md.trapped_air.any()
    assert md.s_max == pytest.approx(2 / 3) and md.s_r == 0.0


def test_closed_and_isolated_units():
    # 1-2 closed (r = 0); unit 3 has only closed throats: keeps its initial phase for ever
    thr = [(0, 1), (1, 2), (2, 4), (1, 4), (3, 1), (3, 2)]
    r = np.array([2, 0, 1, 1, 0, 0]) * U
    net = network_from_lists(thr, r, n_pores=5, top=[0], bottom=[4],
                             pore_radius=np.array([9, 3, 3, 3, 9]) * U)
    d = drainage(net)
    np.testing.assert_allclose(d.pc, [pc(2)], rtol=1e-9)   # 2 is never reached by air
    assert d.phase_water.tolist() == [False, False, True, True, True]
    assert d.trapped_water.tolist() == [False, False, False, True, False]
    i = imbibition(net)
    assert i.phase_water[3] == np.False_ and i.trapped_air[3]


def test_state_at_and_scanning():
    net = ring()
    d = drainage(net)
    st = d.state_at(pc(3.9))                   # after 1 and 2 drained
    assert st.phase_water.tolist() == [False, False, False, True, True, True, True]
    assert not st.trapped.any()
    assert st.pc == pytest.approx(pc(3.9))
    sc = imbibition(net, initial=st)
    assert sc.process == "scanning_imbibition"
    assert sc.s_initial == pytest.approx(0.6) and sc.s_final <= 1.0
    s_pc, s_s = d.sampled([pc(6), pc(4.5), pc(3.9), pc(2)])
    np.testing.assert_allclose(s_s, [1.0, 0.8, 0.6, 0.2])


def test_rescaled_is_rerun_with_other_gamma():
    net = ring()
    a = drainage(net).rescaled(0.030)
    b = drainage(net, gamma=0.030)
    np.testing.assert_allclose(a.pc, b.pc, rtol=1e-12)
    np.testing.assert_array_equal(a.saturation, b.saturation)
    assert a.gamma == 0.030


def test_yade_preset_factors():
    net = reconnect()
    net.throat_radius_msp = net.throat_radius * 1.5
    d = drainage(net, preset="yade")
    assert d.pc[0] == pytest.approx(G / (4.5 * U))         # gamma / r_msp of throat 0-1
    i = imbibition(net, preset="yade")
    assert i.pc[0] == pytest.approx(G / (1.0 * U))          # gamma / r_i of unit 1
    assert PRESETS["paper"].drainage_factor == 2 and PRESETS["yade"].imbibition_body == "pore"
    custom = Convention("c", 2.0, "inscribed", 2.0, "max", drainage_body=True)
    dc = drainage(net, preset=custom)
    assert dc.pc[0] == pytest.approx(pc(1.0))               # min(r_01 = 3, r_1 = 1)


def test_step_protocol_by_hand():
    c = drainage(ring(), pc=[pc(4.5), pc(3.2), pc(1.5)])
    # level 1 (r >= 4.5um): 1; level 2 (r >= 3.2um): 2 and 4, then 5 is trapped; level 3
    # (r >= 1.5um): 3
    np.testing.assert_allclose(c.pc, [pc(4.5), pc(3.2), pc(1.5)])
    np.testing.assert_allclose(c.saturation, [0.8, 0.4, 0.2])
    assert c.trapped_water[5] and c.protocol == "steps"


def test_run_processes_chains():
    net = reconnect()
    out = run_processes(net, ["main_drainage"])
    assert list(out) == ["main_drainage"]
    ref = drainage(net, initial=imbibition(net))
    np.testing.assert_array_equal(out["main_drainage"].pc, ref.pc)
    both = run_processes(net, ["main_imbibition", "primary_drainage"], include_parents=True)
    assert list(both)[:2] == ["main_imbibition", "primary_drainage"]
    st = run_processes(net, ["primary_drainage", "main_imbibition"], protocol="steps",
                       pc_steps=7)
    assert st["primary_drainage"].protocol == "steps" and len(st["primary_drainage"]) == 7
    assert st["main_imbibition"].s_initial == pytest.approx(st["primary_drainage"].s_final)


def test_determinism_and_csv(tmp_path):
    net = ring()
    a, b = drainage(net), drainage(net)
    np.testing.assert_array_equal(a.pc, b.pc)
    np.testing.assert_array_equal(a.pore_pc, b.pore_pc)
    p = a.to_csv(tmp_path / "d.csv")
    lines = p.read_text().splitlines()
    assert lines[0] == "pc_pa,saturation" and len(lines) == 1 + len(a)
    np.testing.assert_allclose(a.to_frame()["pc_pa"], a.pc)
    np.testing.assert_allclose([float(v) for v in lines[1].split(",")], [a.pc[0], a.saturation[0]],
                               rtol=1e-15)


@pytest.mark.parametrize("kw, match", [
    ({"gamma": -1.0}, "gamma"),
    ({"gamma": float("nan")}, "gamma"),
    ({"preset": "paperr"}, "preset"),
    ({"pc": [1.0, float("nan")]}, "pc"),
    ({"pc": []}, "pc"),
    ({"initial": np.ones(3)}, "initial"),
])
def test_bad_arguments(kw, match):
    with pytest.raises(ValueError, match=match):
        drainage(ring(), **kw)


def test_bad_initial_states():
    net = ring()
    w = np.ones(7, dtype=bool)
    with pytest.raises(ValueError, match="top"):
        drainage(net, initial=State(w))
    w = np.zeros(7, dtype=bool)
    with pytest.raises(ValueError, match="bottom"):
        drainage(net, initial=State(w))
    w = np.ones(7, dtype=bool)
    w[0] = False
    with pytest.raises(ValueError, match="trapped"):
        drainage(net, initial=State(w, trapped=np.ones(7, dtype=bool)))
    with pytest.raises(ValueError, match="shape"):
        drainage(net, initial=State(np.ones(6, dtype=bool)))


def test_bad_networks():
    net = ring()
    net.pore_radius = None
    with pytest.raises(NetworkError, match="pore_radius"):
        imbibition(net)
    drainage(net)                                           # drainage needs no r_i
    with pytest.raises(NetworkError, match="throat_radius_msp"):
        drainage(net, preset="yade")
    bad = ring()
    bad.throat_radius[2] = np.nan
    with pytest.raises(NetworkError, match=r"throat_radius\[2\]"):
        drainage(bad)
    nobottom = network_from_lists([(0, 1)], [U], n_pores=2, top=[0], bottom=[])
    with pytest.raises(NetworkError, match="pore_bottom"):
        drainage(nobottom)


def test_step_levels():
    c = drainage(ring())
    lv = step_levels(c, 5)
    assert lv[0] == pytest.approx(c.pc[0]) and lv[-1] == pytest.approx(c.pc[-1])
    assert np.all(np.diff(lv) > 0)
    assert np.all(np.diff(step_levels(imbibition(ring()), 5)) < 0)
    with pytest.raises(ValueError, match="pc_steps"):
        step_levels(c, 1)


def test_curve_round_trips_through_plain_fields(tmp_path):
    import dataclasses
    import json

    from granpore.invasion import Curve

    net = ring()
    c = drainage(net)
    kw = {f.name: getattr(c, f.name) for f in dataclasses.fields(c)}
    json.dumps({k: v for k, v in kw.items() if not isinstance(v, np.ndarray)})
    back = Curve(**kw)
    np.testing.assert_array_equal(back.pc, c.pc)
    assert back.convention == PRESETS["paper"]
    with pytest.raises(ValueError, match="with_network"):
        back.state_at(pc(3.9))
    np.testing.assert_array_equal(back.with_network(net).state_at(pc(3.9)).phase_water,
                                  c.state_at(pc(3.9)).phase_water)
    p = c.save(tmp_path / "c.npz")
    loaded = Curve.load(p, net)
    np.testing.assert_array_equal(loaded.pore_pc, c.pore_pc)
    assert loaded.stats == c.stats and loaded.pc_levels is None
    im = imbibition(net, initial=loaded)
    assert im.process == "main_imbibition"
