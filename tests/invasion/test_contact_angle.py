"""Contact angles: the MS-P radius at a receding angle, the tube rule 2 gamma cos(theta) / r,
zero angles bit for bit, validation, and the scene / CLI round trip.

Expected numbers come from outside the code: the MS-P radius from an independent oracle
(`_msp_oracle`: Green's theorem along the traced non-wetting boundary, brentq on the force
balance), the BCC radii in closed form ((sqrt(1.5) - 1) R throat, (sqrt(5/3) - 1) R body).
"""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from _msp_oracle import msp_oracle  # noqa: E402

from granpore.invasion import Convention, drainage, imbibition, run_processes  # noqa: E402
from granpore.invasion.reference import naive  # noqa: E402
from granpore.invasion.testing import delaunay_network  # noqa: E402
from granpore.network import geometry as geo  # noqa: E402
from granpore.network.core import NetworkError  # noqa: E402
from granpore.scene import SceneError, from_dict  # noqa: E402

build = pytest.importorskip("granpore.network.build")
testing = pytest.importorskip("granpore.network.testing")

G = 0.072
R = 1e-4
S3 = math.sqrt(3.0)
THREE = np.array([[0.0, 0.0], [2.0, 0.0], [1.0, S3]])          # three touching unit circles
BCC_EDGE = 4.0 / S3                                              # cube edge, touching R = 1
BCC_FACE = np.array([[0.0, 0.0], [BCC_EDGE, 0.0],                # two contacts and one gap
                     [BCC_EDGE / 2, math.sqrt(4.0 - BCC_EDGE**2 / 4)]])
R_THROAT = math.sqrt(1.5) - 1.0                                  # BCC r_ij / R
R_BODY = math.sqrt(5.0 / 3.0) - 1.0                              # BCC r_i / R


def code_msp(p2, theta):
    p2 = np.asarray(p2, float)[None]
    r = np.ones((1, 3))
    rij, _ = geo.apollonius_2d(p2, r)
    return geo.msp_radius(p2, r, rij, contact_angle_deg=theta)[0], rij[0]


# ------------------------------------------------------------------- MS-P at theta
def test_msp_three_touching_spheres_zero_angle():
    assert msp_oracle(THREE, np.ones(3), 0.0, r_max=0.5) == pytest.approx(0.0883408, abs=5e-7)
    assert code_msp(THREE, 0.0)[0] == pytest.approx(0.0883408, abs=5e-7)


@pytest.mark.parametrize("theta", [5.0, 20.0, 30.0, 45.0, 60.0, 80.0])
def test_msp_three_touching_spheres_at_angle(theta):
    got, rij = code_msp(THREE, theta)
    want = msp_oracle(THREE, np.ones(3), theta, r_max=3 * rij / math.cos(math.radians(theta)))
    assert got == pytest.approx(want, rel=1e-11)
    # the angle is inside R: it grows with theta, but less than 1 / cos(theta) (only the
    # grain perimeter carries cos theta in the balance)
    r0 = code_msp(THREE, 0.0)[0]
    assert r0 < got < r0 / math.cos(math.radians(theta))


@pytest.mark.parametrize("theta", [0.0, 10.0, 30.0, 60.0])
def test_msp_bcc_face_with_a_gap(theta):
    got, _ = code_msp(BCC_FACE, theta)
    assert got == pytest.approx(msp_oracle(BCC_FACE, np.ones(3), theta, r_max=1.0), rel=1e-11)


def test_msp_random_faces_against_oracle_and_monotone():
    rng = np.random.default_rng(3)
    p2 = np.array([[[0, 0], [2.1, 0], [1.0, 1.9]]]) + rng.normal(0, 0.05, (12, 3, 2))
    r = rng.uniform(0.9, 1.1, (12, 3))
    rij, _ = geo.apollonius_2d(p2, r)
    prev = geo.msp_radius(p2, r, rij)
    for theta in (15.0, 40.0, 70.0):
        got = geo.msp_radius(p2, r, rij, contact_angle_deg=theta)
        want = [msp_oracle(p2[i], r[i], theta, r_max=3 * rij[i] / math.cos(math.radians(theta)))
                for i in range(len(p2))]
        np.testing.assert_allclose(got, want, rtol=1e-10)
        assert np.all(got > prev)
        prev = got


def test_msp_continuous_as_theta_tends_to_zero():
    r0 = code_msp(THREE, 0.0)[0]
    gaps = [abs(code_msp(THREE, t)[0] - r0) for t in (1.0, 0.1, 0.01)]
    # smooth in theta with zero slope at 0 (the balance is even in theta to first order):
    # each tenfold smaller angle gives an about hundredfold smaller change
    assert gaps[0] < 1e-4 * r0
    assert gaps[1] < gaps[0] / 50 and gaps[2] < gaps[1] / 50
    assert code_msp(THREE, 1e-7)[0] == pytest.approx(r0, rel=1e-13)


# ----------------------------------------------------------------- BCC drainage step
@pytest.fixture(scope="module")
def bcc():
    pk = testing.lattice_packing("bcc", cells=3, radius=R)
    return pk, {0.0: build.build_network(pk, msp=True),
                30.0: build.build_network(pk, msp=True, receding_angle_deg=30.0)}


def test_bcc_drainage_step_scales_as_cos_inscribed(bcc):
    _, nets = bcc
    net = nets[0.0]                       # the inscribed rule needs no angle in the network
    base = drainage(net)
    np.testing.assert_allclose(base.pc, [2 * G / (R_THROAT * R)], rtol=1e-9)
    for theta in (15.0, 30.0, 60.0):
        d = drainage(net, receding_angle_deg=theta)
        c = math.cos(math.radians(theta))
        np.testing.assert_allclose(d.pc, [2 * G * c / (R_THROAT * R)], rtol=1e-9)
        assert d.pc[0] / base.pc[0] == pytest.approx(c, rel=1e-13)
        assert d.saturation.tolist() == [0.0] and not d.trapped_water.any()


def test_bcc_drainage_step_msp_at_angle(bcc):
    _, nets = bcc
    for theta, net in nets.items():
        d = drainage(net, preset="yade", receding_angle_deg=theta)
        rm = msp_oracle(BCC_FACE, np.ones(3), theta, r_max=1.0)
        np.testing.assert_allclose(d.pc, [G / (rm * R)], rtol=1e-9)
        assert d.saturation.tolist() == [0.0]
    ratio = (drainage(nets[30.0], preset="yade", receding_angle_deg=30.0).pc[0]
             / drainage(nets[0.0], preset="yade").pc[0])
    assert math.cos(math.radians(30.0)) < ratio < 1.0      # falls less than the tube rule


def test_bcc_imbibition_step_scales_as_cos(bcc):
    _, nets = bcc
    for theta in (20.0, 50.0):
        c = math.cos(math.radians(theta))
        i = imbibition(nets[0.0], advancing_angle_deg=theta)
        np.testing.assert_allclose(i.pc, [2 * G * c / (R_BODY * R)], rtol=1e-9)
        y = imbibition(nets[0.0], preset="yade", advancing_angle_deg=theta)
        np.testing.assert_allclose(y.pc, [G * c / (R_BODY * R)], rtol=1e-9)
        assert i.saturation.tolist() == [1.0]


def test_msp_network_at_another_angle_is_refused(bcc):
    _, nets = bcc
    assert "msp_receding_angle_deg" not in nets[0.0].metadata
    assert nets[30.0].metadata["msp_receding_angle_deg"] == 30.0
    with pytest.raises(NetworkError, match=r"receding_angle_deg: 30.0.*computed at 0.0"):
        drainage(nets[0.0], preset="yade", receding_angle_deg=30.0)
    with pytest.raises(NetworkError, match=r"computed at 30.0 degrees"):
        drainage(nets[30.0], preset="yade")


# --------------------------------------------------------------- zero angles, oracle
@pytest.mark.parametrize("preset", ["paper", "yade"])
@pytest.mark.parametrize("protocol", ["event", "sweeps"])
def test_zero_angles_reproduce_the_curves_bit_for_bit(preset, protocol):
    pk = testing.random_packing(300, porosity=0.38, seed=7)
    net = build.build_network(pk, msp=True)
    again = build.build_network(pk, msp=True, receding_angle_deg=0.0)
    np.testing.assert_array_equal(again.throat_radius_msp, net.throat_radius_msp)
    procs = ["primary_drainage", "main_imbibition", "primary_imbibition", "main_drainage"]
    kw = dict(preset=preset, protocol=protocol, pc_steps=20)
    a = run_processes(net, procs, **kw)
    b = run_processes(net, procs, receding_angle_deg=0.0, advancing_angle_deg=0, **kw)
    for p in procs:
        for f in ("pc", "saturation", "phase_water", "trapped_water", "trapped_air"):
            np.testing.assert_array_equal(getattr(a[p], f), getattr(b[p], f))
        np.testing.assert_array_equal(np.nan_to_num(a[p].pore_pc), np.nan_to_num(b[p].pore_pc))


@pytest.mark.parametrize("preset", ["paper", "yade"])
def test_engine_equals_naive_oracle_at_angles(preset):
    net = delaunay_network(n_points=110, seed=1)
    conv = Convention(preset, 2.0 if preset == "paper" else 1.0, "inscribed",
                      2.0 if preset == "paper" else 1.0, "max" if preset == "paper" else "pore",
                      receding_angle_deg=35.0, advancing_angle_deg=50.0)
    pd = drainage(net, preset=conv)
    ref = naive(net, "drainage", preset=conv)
    np.testing.assert_allclose(pd.pc, ref["pc"], rtol=1e-15)
    np.testing.assert_array_equal(pd.phase_water, ref["water"])
    mi = imbibition(net, preset=conv, initial=pd)
    ref = naive(net, "imbibition", preset=conv, initial_water=pd.phase_water)
    np.testing.assert_allclose(mi.pc, ref["pc"], rtol=1e-15)
    np.testing.assert_array_equal(mi.phase_water, ref["water"])
    # uniform factors: the order of invasion, hence every saturation, is that of theta = 0
    flat = conv.with_angles(0.0, 0.0)
    base = imbibition(net, preset=flat, initial=drainage(net, preset=flat))
    np.testing.assert_array_equal(mi.saturation, base.saturation)
    np.testing.assert_allclose(mi.pc, base.pc * math.cos(math.radians(50.0)), rtol=1e-13)


def test_sweeps_protocol_equals_naive_sweeps_at_angles():
    from granpore.invasion.reference import naive_sweeps

    net = delaunay_network(n_points=100, seed=3)
    conv = Convention("paper", 2.0, "inscribed", 2.0, "max", receding_angle_deg=25.0,
                      advancing_angle_deg=40.0)
    ev = drainage(net, preset=conv)
    p = ev.pc[np.isfinite(ev.pc) & (ev.pc > 0)]
    lv_d = np.geomspace(p.min(), p.max(), 9)
    pd = drainage(net, preset=conv, pc=lv_d, protocol="sweeps")
    ref = naive_sweeps(net, "drainage", lv_d, preset=conv)
    np.testing.assert_array_equal(pd.phase_water, ref["water"])
    np.testing.assert_allclose(pd.saturation, ref["saturation"], rtol=0, atol=1e-12)
    ev = imbibition(net, preset=conv, initial=ev)
    p = ev.pc[np.isfinite(ev.pc) & (ev.pc > 0)]
    lv_i = np.geomspace(p.min(), p.max(), 8)
    mi = imbibition(net, preset=conv, pc=lv_i, protocol="sweeps", initial=pd)
    ref = naive_sweeps(net, "imbibition", lv_i, preset=conv, initial_water=pd.phase_water)
    np.testing.assert_array_equal(mi.phase_water, ref["water"])
    np.testing.assert_array_equal(mi.interface, ref["flags"])
    np.testing.assert_allclose(mi.saturation, ref["saturation"], rtol=0, atol=1e-12)


def test_walled_network_msp_at_angle():
    pk = testing.lattice_packing("sc", cells=3, radius=R, spacing=1.05,
                                 periodic=(True, True, False))
    n0 = build.build_network(pk, msp=True)
    n30 = build.build_network(pk, msp=True, receding_angle_deg=30.0)
    wall = (n0.throat_spheres < 0).any(axis=1) & (n0.throat_radius > 0)
    assert wall.any() and (~wall & (n0.throat_radius > 0)).any()
    c = math.cos(math.radians(30.0))
    np.testing.assert_allclose(n0.throat_radius_msp[wall], n0.throat_radius[wall] / 2)
    np.testing.assert_allclose(n30.throat_radius_msp[wall], n0.throat_radius[wall] / (2 * c))
    inner = ~wall & (n0.throat_radius > 0)
    assert np.all(n30.throat_radius_msp[inner] > n0.throat_radius_msp[inner])
    d = drainage(n30, preset="yade", receding_angle_deg=30.0)
    assert d.s_r < 1.0 and np.all(np.diff(d.pc) >= 0)


# ----------------------------------------------------------------------- validation
@pytest.mark.parametrize("bad", [90.0, 120.0, -1.0, float("nan"), float("inf"), "30", True])
def test_bad_angles_name_field_and_range(bad):
    net = delaunay_network(n_points=60, seed=2)
    with pytest.raises(ValueError, match=r"receding_angle_deg: .*allowed an angle in \[0, 90\)"):
        drainage(net, receding_angle_deg=bad)
    with pytest.raises(ValueError, match=r"advancing_angle_deg: .*allowed an angle in \[0, 90\)"):
        imbibition(net, advancing_angle_deg=bad)
    with pytest.raises(ValueError, match=r"advancing_angle_deg: .*\[0, 90\)"):
        run_processes(net, ["primary_imbibition"], advancing_angle_deg=bad)
    with pytest.raises(ValueError, match=r"Convention.receding_angle_deg: .*\[0, 90\)"):
        Convention("x", 2.0, "inscribed", 2.0, "max", receding_angle_deg=bad)
    with pytest.raises(ValueError, match=r"contact_angle_deg: .*\[0, 90\)"):
        geo.msp_radius(THREE[None], np.ones((1, 3)), np.ones(1),
                       contact_angle_deg=bad if not isinstance(bad, str | bool) else 90.0)


@pytest.mark.parametrize("bad", [90.0, -5.0, float("nan")])
def test_bad_angles_in_scene_and_network_build(bad):
    psd = {"kind": "monodisperse", "radius": 1e-4}
    for key in ("receding_angle_deg", "advancing_angle_deg"):
        with pytest.raises(SceneError, match=rf"material\.{key}: .*allowed: in \[0, 90\)"):
            from_dict({"material": {"psd": psd, key: bad}})
    with pytest.raises(NetworkError, match=r"receding_angle_deg: .*\[0, 90\)"):
        build.build_network(testing.lattice_packing("sc", 2), msp=True, receding_angle_deg=bad)


# ---------------------------------------------------------------- scene, CLI, hashes
def test_scene_round_trip_and_hashes():
    base = from_dict({"material": {"psd": {"kind": "monodisperse", "radius": 1e-4}},
                      "invasion": {"preset": "yade"}})
    zero = from_dict({"material": {"psd": {"kind": "monodisperse", "radius": 1e-4},
                                   "receding_angle_deg": 0, "advancing_angle_deg": 0.0},
                      "invasion": {"preset": "yade"}})
    assert zero.hash() == base.hash()
    assert "receding_angle_deg" not in base.canonical()["material"]
    wet = base.replace(**{"material.receding_angle_deg": 30.0,
                          "material.advancing_angle_deg": 20})
    import tomllib

    back = from_dict(tomllib.loads(wet.to_toml()))
    assert back.material["receding_angle_deg"] == 30.0
    assert back.material["advancing_angle_deg"] == 20.0 and back.hash() == wet.hash()
    assert wet.hash() != base.hash()
    assert wet.stage_hash("packing") == base.stage_hash("packing")   # no DEM rerun
    assert wet.stage_hash("network") == base.stage_hash("network")
    assert wet.stage_hash("invasion") != base.stage_hash("invasion")
    from granpore.pipeline import convention, network_key, stage_keys

    assert stage_keys(zero) == stage_keys(base)
    assert network_key(wet, True, False) == network_key(base, True, False)
    assert network_key(wet, True, True) != network_key(base, True, True)  # MS-P at theta_r
    c = convention(wet)
    assert (c.receding_angle_deg, c.advancing_angle_deg) == (30.0, 20.0)


def test_cli_curves_with_angles(tmp_path):
    from granpore.cli import main
    from granpore.invasion import Curve
    from granpore.packing.io import write_xyzr
    from granpore.scene import load_scene

    pk = testing.lattice_packing("bcc", cells=3, radius=R)
    f = write_xyzr(pk, tmp_path / "bcc.txt")
    common = [str(f), "--process", "primary_drainage,main_imbibition", "--no-figure", "-q",
              "--cache-dir", str(tmp_path / "cache")]
    assert main(["curves", *common, "--out", str(tmp_path / "a")]) == 0
    assert main(["curves", *common, "--receding-angle", "30", "--advancing-angle", "45",
                 "--out", str(tmp_path / "b")]) == 0
    sc = load_scene(tmp_path / "b" / "scene.toml")
    assert (sc.material["receding_angle_deg"], sc.material["advancing_angle_deg"]) == (30, 45)
    a = Curve.load(tmp_path / "a" / "curves" / "primary_drainage.npz")
    b = Curve.load(tmp_path / "b" / "curves" / "primary_drainage.npz")
    np.testing.assert_allclose(b.pc, a.pc * math.cos(math.radians(30)), rtol=1e-12)
    assert b.convention.receding_angle_deg == 30.0
    a = Curve.load(tmp_path / "a" / "curves" / "main_imbibition.npz")
    b = Curve.load(tmp_path / "b" / "curves" / "main_imbibition.npz")
    np.testing.assert_allclose(b.pc, a.pc * math.cos(math.radians(45)), rtol=1e-12)


@pytest.mark.parametrize("cmd", ["curves", "network", "run"])
def test_cli_bad_angle_is_one_line_exit_2(tmp_path, capsys, cmd):
    from granpore.cli import main
    from granpore.packing.io import write_xyzr

    f = write_xyzr(testing.lattice_packing("sc", 2), tmp_path / "p.txt")
    target = str(f) if cmd != "run" else "tiny"
    extra = ["--packing", str(f)] if cmd == "run" else []
    rc = main([cmd, target, *extra, "--receding-angle", "90", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "Traceback" not in err[0]
    assert "--receding-angle: 90.0, allowed an angle in [0, 90) degrees" in err[0]
    assert not (tmp_path / "o").exists()
