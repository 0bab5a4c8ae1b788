"""Physics of the invasion on networks of real sphere packings (regular triangulation).

Analytic limits (BCC lattice), invariances (gamma, packing scale), hysteresis order, and the
step protocol approaching the event curve.
"""

import numpy as np
import pytest

from granpore.invasion import drainage, imbibition, step_levels

build = pytest.importorskip("granpore.network.build")
testing = pytest.importorskip("granpore.network.testing")

G = 0.072
R = 1e-4


@pytest.fixture(scope="module")
def bcc():
    return build.build_network(testing.lattice_packing("bcc", cells=4, radius=R), msp=True)


@pytest.fixture(scope="module")
def packing_net():
    pk = testing.random_packing(1500, porosity=0.38, seed=5)
    return build.build_network(pk, msp=True), pk


def test_bcc_drainage_is_one_step(bcc):
    # every throat is the inscribed circle of three touching spheres on a BCC {110}-type
    # face: r_ij = (sqrt(1.5) - 1) R; all cells congruent -> one level, nothing trapped
    d = drainage(bcc)
    np.testing.assert_allclose(d.pc, [2 * G / ((np.sqrt(1.5) - 1) * R)], rtol=1e-9)
    assert d.pc[0] * R / G == pytest.approx(8.899, abs=5e-4)
    assert d.saturation.tolist() == [0.0]
    assert not d.trapped_water.any()


def test_bcc_imbibition_is_one_step(bcc):
    # inscribed sphere of a BCC tetrahedron: r_i = (sqrt(5/3) - 1) R > r_ij
    i = imbibition(bcc)
    np.testing.assert_allclose(i.pc, [2 * G / ((np.sqrt(5 / 3) - 1) * R)], rtol=1e-9)
    assert i.pc[0] * R / G == pytest.approx(6.873, abs=5e-4)
    assert i.saturation.tolist() == [1.0]
    y = imbibition(bcc, preset="yade")                       # gamma / r_i
    np.testing.assert_allclose(y.pc, [G / ((np.sqrt(5 / 3) - 1) * R)], rtol=1e-9)
    mi = imbibition(bcc, initial=drainage(bcc))
    np.testing.assert_allclose(mi.pc, i.pc)


def test_packing_scale_only_rescales_pc(packing_net):
    net, pk = packing_net
    big = build.build_network(pk.scaled(2.0), msp=True)     # every length doubled
    for fn in (drainage, imbibition):
        a, b = fn(net), fn(big)
        np.testing.assert_allclose(b.pc, a.pc / 2, rtol=1e-9)
        np.testing.assert_allclose(b.saturation, a.saturation, atol=1e-12)


@pytest.mark.parametrize("preset", ["paper", "yade"])
def test_imbibition_never_above_drainage(packing_net, preset):
    net, _ = packing_net
    pd = drainage(net, preset=preset)
    mi = imbibition(net, preset=preset, initial=pd)
    pi = imbibition(net, preset=preset)
    md = drainage(net, preset=preset, initial=pi)
    grid = np.unique(np.concatenate([pd.pc, mi.pc, pi.pc, md.pc]))
    grid = np.concatenate([grid * (1 - 1e-9), grid, grid * (1 + 1e-9)])
    for imb, dr in ((mi, pd), (pi, md), (pi, pd)):
        _, s_i = imb.sampled(grid)
        _, s_d = dr.sampled(grid)
        assert np.all(s_i <= s_d + 1e-12), (imb.process, dr.process)
    # end points: main imbibition starts at S_r; nothing leaves the trapped water
    assert mi.s_initial == pytest.approx(pd.s_r)
    assert np.all(mi.phase_water[pd.trapped_water])
    assert 0 < pd.s_r < 0.4 and 0.3 < pi.s_max < 1


def test_step_protocol_approaches_event_curve(packing_net):
    net, _ = packing_net
    for ev, run in ((drainage(net), lambda lv: drainage(net, pc=lv)),
                    (imbibition(net), lambda lv: imbibition(net, pc=lv))):
        gaps, finals = [], []
        for n in (10, 30, 100, 300, 1000):
            st = run(step_levels(ev, n))
            _, s_ev = ev.sampled(st.pc)
            gaps.append(np.abs(st.saturation - s_ev).max())
            finals.append(st.s_final)
        # every distinct event Pc as a level: the limit of the step protocol
        lim = run(np.unique(ev.pc))
        _, s_ev = ev.sampled(lim.pc)
        gap_lim = np.abs(lim.saturation - s_ev).max()
        assert np.all(np.diff(gaps) <= 1e-9), gaps
        assert abs(finals[-1] - lim.s_final) < 0.01
        assert gaps[-1] - gap_lim < 0.01
        # within one Pc level the step protocol does not trap: it drains more water than the
        # exact curve (the burst-trapping gap that no step size removes), a few per cent
        if ev.direction == "drainage":
            assert lim.s_final <= ev.s_final + 1e-12
        assert gap_lim < 0.06
