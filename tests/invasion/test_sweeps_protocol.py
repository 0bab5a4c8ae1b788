"""The `sweeps` protocol (the update scheme of the paper's own code).

* hand-made networks whose answer is worked out by hand below (units of 1 m^3 void, radii in
  micrometres, gamma = 0.072, paper preset: drainage Pc >= 2 gamma / r_ij, imbibition throat
  test Pc <= 2 gamma / r_ij and body test Pc <= 2 gamma / r_i);
* every switch combination tested against the plain reference (reference.naive_sweeps) on
  random networks, unit for unit;
* all switches off = the step protocol, unit for unit;
* scene keys, cache key and the command line.
"""

import dataclasses
import itertools
import subprocess
import sys

import numpy as np
import pytest

from granpore.invasion import (
    SWITCHES,
    Curve,
    State,
    SweepSwitches,
    drainage,
    imbibition,
    run_processes,
)
from granpore.invasion.reference import naive_sweeps
from granpore.invasion.testing import delaunay_network, network_from_lists

G = 0.072
U = 1e-6
ON = SweepSwitches()
OFF = SweepSwitches.all_off()


def pc(r_um):
    return 2 * G / (r_um * U)


# --------------------------------------------------------------------------- by hand
def flag_then_cut_off():
    """0 bottom (water) - 1 (A) and 0 - 2 (C); A - C; C - 3 top. A's only air path to the top
    runs through C."""
    return network_from_lists([(0, 1), (0, 2), (1, 2), (2, 3)], np.array([2, 3, 1, 1]) * U,
                              n_pores=4, top=[3], bottom=[0],
                              pore_radius=np.array([9, 8, 4, 9]) * U)


def test_flagged_unit_cut_off_before_its_body_criterion_still_fills():
    # level 1 = 30 kPa: A flagged through throat 0-1 (30k <= 2g/2um = 72k), its body fails
    # (2g/8um = 18k); C flagged (30k <= 2g/3um = 48k) and filled (30k <= 2g/4um = 36k): A's air
    # is now cut off. Level 2 = 10 kPa: A's body holds; its flag is still set -> it fills.
    net = flag_then_cut_off()
    lv = [30e3, 10e3]
    c = imbibition(net, pc=lv, protocol="sweeps")
    np.testing.assert_allclose(c.saturation, [0.5, 1.0])
    assert c.pore_pc.tolist()[1:3] == [10e3, 30e3]
    assert not c.interface.any()
    # flag living one sweep: A is trapped air, as in the event curve (C at 36 kPa first)
    off = imbibition(net, pc=lv, protocol="sweeps", sweeps=ON.off("persistent_flag"))
    np.testing.assert_allclose(off.saturation, [0.5, 0.5])
    assert off.trapped_air.tolist() == [False, True, False, False]
    ev = imbibition(net)
    assert ev.s_max == pytest.approx(0.5) and ev.trapped_air[1]
    # the flag left after level 1 is carried to a later process
    one = imbibition(net, pc=[30e3], protocol="sweeps")
    assert one.interface.tolist() == [False, True, False, False]
    assert one.interface_pc[1] == 30e3
    again = imbibition(net, pc=[10e3], protocol="sweeps", initial=one.final_state())
    assert again.s_final == 1.0
    st = c.state_at(20e3)                         # between the levels: A air and flagged
    assert st.phase_water.tolist() == [True, False, True, False]
    assert st.interface.tolist() == [False, True, False, False]


def test_two_units_filled_in_one_sweep_both_fill():
    # 0 bottom - A (1) and 0 - B (2), A - B, A - 3 top: B reaches the top only through A.
    # Thresholds: A 2g/max(3, 2)um = 48 kPa, B 2g/max(4, 2)um = 36 kPa. One level at 30 kPa:
    # both are connected at the start of the sweep, both fill. One by one (event order) A
    # fills first and traps B.
    net = network_from_lists([(0, 1), (0, 2), (1, 2), (1, 3)], np.array([2, 2, 1, 1]) * U,
                             n_pores=4, top=[3], bottom=[0],
                             pore_radius=np.array([9, 3, 4, 9]) * U)
    c = imbibition(net, pc=[30e3], protocol="sweeps")
    assert c.s_final == 1.0 and c.stats["sweeps"] == 2        # one sweep changes, one checks
    ev = imbibition(net)
    np.testing.assert_allclose(ev.pc, [pc(3)])
    assert ev.s_max == pytest.approx(0.5) and ev.trapped_air.tolist() == [False, False, True,
                                                                           False]


def chain(order: str):
    """top - a - b - c - bottom with wide throats (r = 5 um: 28.8 kPa), numbered along the
    path from the top ("down") or from the bottom ("up")."""
    if order == "down":
        thr, top, bot = [(0, 1), (1, 2), (2, 3), (3, 4)], [0], [4]
    else:
        thr, top, bot = [(4, 3), (3, 2), (2, 1), (1, 0)], [4], [0]
    return network_from_lists(thr, np.full(4, 5.0) * U, n_pores=5, top=top, bottom=bot)


def test_in_place_drainage_follows_the_unit_order():
    # one sweep per level (cap 1) at 50 kPa: in place in index order, units numbered from the
    # top drain one after the other within the sweep (S = 0); numbered from the bottom, each
    # unit is visited before its upper neighbour drained: one unit per sweep (S = 2/3). The
    # synchronous update drains one unit per sweep in both numberings.
    one = dataclasses.replace(ON, max_sweeps=1)
    down = drainage(chain("down"), pc=[50e3], protocol="sweeps", sweeps=one)
    up = drainage(chain("up"), pc=[50e3], protocol="sweeps", sweeps=one)
    assert down.s_final == 0.0 and up.s_final == pytest.approx(2 / 3)
    assert down.stats["capped_levels"] == 1
    sync = one.off("in_place_drainage")
    for o in ("down", "up"):
        assert drainage(chain(o), pc=[50e3], protocol="sweeps", sweeps=sync).s_final == \
            pytest.approx(2 / 3)
    # without a cap every variant drains the chain: 2 sweeps in place from the top, 4 sweeps
    # synchronously (3 changing + 1 that checks)
    assert drainage(chain("down"), pc=[50e3], protocol="sweeps").stats["sweeps"] == 2
    assert drainage(chain("down"), pc=[50e3], protocol="sweeps",
                    sweeps=ON.off("in_place_drainage")).stats["sweeps"] == 4


def test_trapped_air_is_a_drainage_source():
    # top 0 -(1 um)- 1 -(2 um)- 2 - bottom 4; unit 3 hangs on 2 through a 5 um throat and holds
    # trapped air (main drainage after an imbibition). At 50 kPa the top cannot enter (needs
    # 2g/1um = 144 kPa) but the trapped air drains 2 (28.8 kPa); 1 keeps its water.
    net = network_from_lists([(0, 1), (1, 2), (2, 4), (2, 3)], np.array([1, 2, 3, 5]) * U,
                             n_pores=5, top=[0], bottom=[4])
    start = State(np.array([False, True, True, False, True]))
    c = drainage(net, pc=[50e3], protocol="sweeps", initial=start)
    assert c.s_initial == pytest.approx(2 / 3) and c.s_final == pytest.approx(1 / 3)
    assert c.phase_water.tolist() == [False, True, False, False, True]
    assert c.trapped_water[1]                      # 1 is cut off from the bottom now
    off = drainage(net, pc=[50e3], protocol="sweeps", initial=start,
                   sweeps=ON.off("unconnected_air_sources"))
    assert off.s_final == pytest.approx(2 / 3)
    ev = drainage(net, initial=start)               # the event curve at 50 kPa: no change
    assert ev.sampled([50e3])[1][0] == pytest.approx(2 / 3)


def test_wall_faces_and_closed_throats():
    # bottom 0 - 1 - top 2, throat 0-1 a wall face (a wall vertex) of radius 10 um, r_1 = 5 um.
    # Imbibition at 20 kPa: throat test 2g/10um = 14.4 kPa fails, unless wall faces always pass
    # (then the body 2g/5um = 28.8 kPa fills it). Drainage at 20 kPa from the top through 1-2
    # (r = 10 um) into 1 passes, but air never crosses a wall face (0-1 joins a reservoir).
    net = network_from_lists([(0, 1), (1, 2)], np.array([10, 10]) * U, n_pores=3, top=[2],
                             bottom=[0], pore_radius=np.array([9, 5, 9]) * U)
    ts = net.throat_spheres.copy()
    ts[0, 0] = -1
    wall = dataclasses.replace(net, throat_spheres=ts)
    assert imbibition(wall, pc=[20e3], protocol="sweeps").s_final == 1.0
    assert imbibition(wall, pc=[20e3], protocol="sweeps",
                      sweeps=ON.off("wall_faces_wet")).s_final == 0.0
    # a closed throat (r = 0) between the bottom and 1: only with closed_throats_wet
    shut = network_from_lists([(0, 1), (1, 2)], np.array([0, 10]) * U, n_pores=3, top=[2],
                              bottom=[0], pore_radius=np.array([9, 5, 9]) * U)
    assert imbibition(shut, pc=[20e3], protocol="sweeps").s_final == 1.0
    assert imbibition(shut, pc=[20e3], protocol="sweeps",
                      sweeps=ON.off("closed_throats_wet")).s_final == 0.0
    # drainage into 1 through the face to the top (no wall vertex) is unaffected
    assert drainage(wall, pc=[20e3], protocol="sweeps").s_final == 0.0


def test_walls_outside_saturation():
    # unit 2 has a wall vertex; the network counts it (pore_internal), the authors' rule not
    net = network_from_lists([(0, 1), (1, 2), (2, 3)], np.array([3, 3, 3]) * U, n_pores=4,
                             top=[3], bottom=[0], internal=[1, 2],
                             pore_radius=np.array([9, 4, 2, 9]) * U)
    ps = net.pore_spheres.copy()
    ps[2, 0] = -3
    net = dataclasses.replace(net, pore_spheres=ps)
    # 30 kPa: 1 fills (throat 2g/3um = 48 kPa, body 2g/4um = 36 kPa), then 2 (48 and 72 kPa)
    on = imbibition(net, pc=[30e3], protocol="sweeps")
    assert on.stats["counted_units"] == 1 and on.s_final == 1.0
    off = imbibition(net, pc=[30e3], protocol="sweeps", sweeps=ON.off("walls_outside_saturation"))
    assert off.stats["counted_units"] == 2 and off.s_final == 1.0
    part = imbibition(net, pc=[50e3], protocol="sweeps", sweeps=ON.off("walls_outside_saturation"))
    assert part.s_final == 0.0       # 1 (36 kPa) blocks the path: nothing fills at 50 kPa


# --------------------------------------------------------------------------- oracle
def walled(net):
    """Mark the units with a centroid at x < 0.12 mm as lateral wall units (a wall vertex,
    not counted) and their throats as wall faces; one unit in six counted only by the
    authors' rule (so walls_outside_saturation has an effect)."""
    lat = (net.pore_centre[:, 0] < 0.12e-3) & ~net.pore_top & ~net.pore_bottom
    ps = net.pore_spheres.copy()
    ps[lat, 0] = -1
    ts = net.throat_spheres.copy()
    ts[lat[net.throat_pores].any(axis=1), 0] = -1
    internal = net.pore_internal & ~lat
    internal[np.flatnonzero(internal)[::6]] = False
    return dataclasses.replace(net, pore_spheres=ps, throat_spheres=ts, pore_internal=internal)


NETS = {"plain": lambda: delaunay_network(120, seed=21),
        "ties": lambda: delaunay_network(110, seed=22, quantize=6),
        "walls": lambda: walled(delaunay_network(130, seed=23))}
COMBOS = [ON, OFF] + [ON.off(s) for s in SWITCHES] + [
    dataclasses.replace(ON, max_sweeps=2), dataclasses.replace(OFF, sweep_cap=True,
                                                               max_sweeps=1)]
rng = np.random.default_rng(5)
COMBOS += [SweepSwitches(**{s: bool(rng.random() < 0.5) for s in SWITCHES}, max_sweeps=3)
           for _ in range(4)]


def assert_same(c, ref):
    np.testing.assert_array_equal(c.pc, ref["pc"])
    np.testing.assert_allclose(c.saturation, ref["saturation"], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(c.phase_water, ref["water"])
    np.testing.assert_array_equal(c.interface, ref["flags"])
    np.testing.assert_array_equal(np.nan_to_num(c.pore_pc, nan=-1.0),
                                  np.nan_to_num(ref["pore_pc"], nan=-1.0))


def levels_of(curve, n):
    p = curve.pc[np.isfinite(curve.pc) & (curve.pc > 0)]
    return np.geomspace(p.min(), p.max(), n)


@pytest.mark.parametrize("net_name", list(NETS))
@pytest.mark.parametrize("k", range(len(COMBOS)))
def test_fast_equals_reference(net_name, k):
    sw = COMBOS[k]
    net = NETS[net_name]()
    preset = "yade" if k % 3 == 2 else "paper"
    kw = dict(preset=preset, protocol="sweeps", sweeps=sw)
    ev_d = drainage(net, preset=preset)
    lv_d = levels_of(ev_d, 9)
    pd = drainage(net, pc=lv_d, **kw)
    ref_pd = naive_sweeps(net, "drainage", lv_d, preset=preset, switches=sw)
    assert_same(pd, ref_pd)
    lv_i = levels_of(imbibition(net, preset=preset, initial=ev_d), 8)
    mi = imbibition(net, pc=lv_i, initial=pd, **kw)
    assert_same(mi, naive_sweeps(net, "imbibition", lv_i, preset=preset, switches=sw,
                                 initial_water=pd.phase_water))
    pi = imbibition(net, pc=lv_i, **kw)
    ref_pi = naive_sweeps(net, "imbibition", lv_i, preset=preset, switches=sw)
    assert_same(pi, ref_pi)
    md = drainage(net, pc=lv_d, initial=pi, **kw)
    assert_same(md, naive_sweeps(net, "drainage", lv_d, preset=preset, switches=sw,
                                 initial_water=pi.phase_water, initial_flags=pi.interface))
    # a scanning imbibition from the end of the main drainage carries the flags left
    sc = imbibition(net, pc=lv_i[len(lv_i) // 2:], initial=md, **kw)
    assert_same(sc, naive_sweeps(net, "imbibition", lv_i[len(lv_i) // 2:], preset=preset,
                                 switches=sw, initial_water=md.phase_water,
                                 initial_flags=md.interface))


# --------------------------------------------------------------------------- = steps
def assert_equal_curves(a, b):
    np.testing.assert_array_equal(a.pc, b.pc)
    np.testing.assert_allclose(a.saturation, b.saturation, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(a.phase_water, b.phase_water)
    np.testing.assert_array_equal(a.trapped_water, b.trapped_water)
    np.testing.assert_array_equal(a.trapped_air, b.trapped_air)
    np.testing.assert_array_equal(np.nan_to_num(a.pore_pc, nan=-1.0),
                                  np.nan_to_num(b.pore_pc, nan=-1.0))
    np.testing.assert_array_equal(a.pore_event, b.pore_event)


@pytest.mark.parametrize("net_name,seed", [("plain", 31), ("ties", 32), ("walls", 33),
                                           ("plain", 34)])
@pytest.mark.parametrize("preset", ["paper", "yade"])
def test_all_switches_off_equals_steps(net_name, seed, preset):
    net = {"plain": lambda: delaunay_network(400, seed=seed),
           "ties": lambda: delaunay_network(400, seed=seed, quantize=5),
           "walls": lambda: walled(delaunay_network(400, seed=seed))}[net_name]()
    procs = ["primary_drainage", "main_imbibition", "primary_imbibition", "main_drainage"]
    for n in (7, 40):
        st = run_processes(net, procs, preset=preset, protocol="steps", pc_steps=n)
        sw = run_processes(net, procs, preset=preset, protocol="sweeps", pc_steps=n,
                           sweeps=OFF)
        for p in procs:
            assert sw[p].protocol == "sweeps" and st[p].protocol == "steps"
            assert_equal_curves(sw[p], st[p])
    # and a scanning curve from a reversal point
    st_d = drainage(net, preset=preset, pc=levels_of(drainage(net, preset=preset), 12))
    rev = st_d.state_at(float(np.median(st_d.pc)))
    lv = levels_of(imbibition(net, preset=preset, initial=rev), 9)
    assert_equal_curves(imbibition(net, preset=preset, initial=rev, pc=lv, protocol="sweeps",
                                   sweeps=OFF),
                        imbibition(net, preset=preset, initial=rev, pc=lv))


def test_all_on_differs_from_steps_and_curve_round_trip(tmp_path):
    net = walled(delaunay_network(400, seed=35))
    procs = ["primary_drainage", "main_imbibition"]
    st = run_processes(net, procs, protocol="steps", pc_steps=30)
    sw = run_processes(net, procs, protocol="sweeps", pc_steps=30)
    assert sw["main_imbibition"].s_max != st["main_imbibition"].s_max
    assert sw["main_imbibition"].stats["switches"] == ON.as_dict()
    c = sw["main_imbibition"]
    back = Curve.load(c.save(tmp_path / "c.npz"), net)
    np.testing.assert_array_equal(back.interface, c.interface)
    np.testing.assert_array_equal(back.interface_pc, c.interface_pc)
    assert back.protocol == "sweeps"
    r = c.rescaled(0.036)
    np.testing.assert_allclose(r.pc, c.pc / 2)


def test_bad_input():
    net = delaunay_network(120, seed=1)
    with pytest.raises(ValueError, match="sweeps protocol needs Pc levels"):
        drainage(net, protocol="sweeps")
    with pytest.raises(ValueError, match="protocol: 'sweep'"):
        drainage(net, pc=[1e3], protocol="sweep")
    with pytest.raises(ValueError, match="sweeps.persistent_fag: unknown switch"):
        drainage(net, pc=[1e3], protocol="sweeps", sweeps={"persistent_fag": False})
    with pytest.raises(ValueError, match="sweeps.max_sweeps: 0"):
        SweepSwitches(max_sweeps=0)
    with pytest.raises(ValueError, match="sweeps switch: 'x'"):
        ON.off("x")
    bad = State(~net.pore_top, interface=~net.pore_top)
    with pytest.raises(ValueError, match="is water but flagged"):
        imbibition(net, pc=[1e3], protocol="sweeps", initial=bad)


# --------------------------------------------------------------------------- scene, CLI
def test_scene_keys_and_cache_key():
    from granpore.scene import DATA_DIR, SceneError, load_scene

    s = load_scene(DATA_DIR / "scenes" / "tiny.toml")
    assert s.invasion["sweeps"] == {**{k: True for k in SWITCHES}, "max_sweeps": 200}
    # the switches do not enter the hashes of event and steps scenes
    assert s.replace(**{"invasion.sweeps.persistent_flag": False}).hash() == s.hash()
    st = s.replace(**{"invasion.protocol": "steps"})
    assert st.replace(**{"invasion.sweeps.sweep_cap": False}).stage_hash("invasion") == \
        st.stage_hash("invasion")
    sw = s.replace(**{"invasion.protocol": "sweeps"})
    assert sw.stage_hash("invasion") != st.stage_hash("invasion")
    assert sw.replace(**{"invasion.sweeps.sweep_cap": False}).stage_hash("invasion") != \
        sw.stage_hash("invasion")
    assert sw.stage_hash("network") == s.stage_hash("network")
    with pytest.raises(SceneError, match="invasion.sweeps.persistent_flag: 1 .* true or false"):
        s.replace(**{"invasion.sweeps.persistent_flag": 1})
    with pytest.raises(SceneError, match="invasion.protocol: 'sweep', allowed"):
        s.replace(**{"invasion.protocol": "sweep"})


def granpore(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "granpore.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def test_cli_curves_protocol_sweeps(tmp_path):
    from granpore.network.testing import random_packing
    from granpore.packing.io import write_dump

    for periodic in (True, False):
        pk = random_packing(150, seed=3, periodic=(periodic,) * 3)
        f = write_dump(pk, tmp_path / f"p{int(periodic)}.dump")
        out = {}
        runs = (("sweeps", ["--protocol", "sweeps"]),
                ("off", ["--protocol", "sweeps", "--sweeps-off", "all"]),
                ("steps", ["--protocol", "steps"]))
        for name, extra in runs if periodic else runs[:1]:
            out[name] = tmp_path / f"{name}{int(periodic)}"
            r = granpore("curves", str(f), "--out", str(out[name]), "--no-figure", "-q",
                         "--no-cache", "--pc-steps", "30", *extra)
            assert r.returncode == 0, r.stderr
        import pandas as pd

        for proc in ("primary_drainage", "main_imbibition"):
            assert len(pd.read_csv(out["sweeps"] / f"{proc}.csv")) == 30
            if not periodic:
                continue
            a = pd.read_csv(out["off"] / f"{proc}.csv")
            b = pd.read_csv(out["steps"] / f"{proc}.csv")
            np.testing.assert_allclose(a.values, b.values, rtol=0, atol=1e-12)
        c = Curve.load(out["sweeps"] / "curves" / "main_imbibition.npz")
        assert c.protocol == "sweeps" and c.stats["switches"]["persistent_flag"]
    r = granpore("curves", str(f), "--out", str(tmp_path / "x"), "--protocol", "sweeps",
                 "--sweeps-off", "persistent,cap")
    assert r.returncode == 2 and "--sweeps-off: 'persistent'" in r.stderr
    assert "Traceback" not in r.stderr


def test_switch_names_cover_the_dataclass():
    names = [f.name for f in dataclasses.fields(SweepSwitches)]
    assert names == [*SWITCHES, "max_sweeps"]
    assert set(itertools.chain(SWITCHES)) == set(OFF.as_dict()) - {"max_sweeps"}
