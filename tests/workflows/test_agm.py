"""The AGM workflows: agm_sweep.py (calibration, sweep, closed forms, collapse) and
similarity_check.py; the shipped sweep files and the 'your own material' examples.

Fast tests check the analysis code against analytic oracles (known laws recovered from
synthetic data, the swelling law in closed form, a sieve table reproduced by sampling). The
slow ones run each script's --quick mode end to end (LAMMPS, ~10-30 s each) and assert what a
small run can honestly show: exact invariances of the similarity derivation, targets reached,
saturations and fits in range.
"""

import math
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "workflows"))

import agm_sweep as agm  # noqa: E402
import similarity_check as simc  # noqa: E402

from granpore.psd import swelling_factor  # noqa: E402
from granpore.scene import load_scene  # noqa: E402
from granpore.sweep import load_sweep  # noqa: E402


# ----------------------------------------------------------------------------- f(Q) law
def test_swelling_factor_over_cube_root_closed_form():
    # f(Q)^3 / Q = 1.6 - 0.6 / Q exactly (rho_s / rho_w = 1.6)
    for q in (5.0, 10.0, 20.0, 40.0):
        assert simc.fq_over_cuberoot(q) == pytest.approx((1.6 - 0.6 / q) ** (1 / 3), rel=1e-14)
    assert simc.fq_over_cuberoot(1e9) == pytest.approx(1.6 ** (1 / 3), rel=1e-9)
    rows, s = simc.fq_law_table()
    assert s["f_over_Q13_min"] == pytest.approx(1.48 ** (1 / 3), rel=1e-6)        # Q = 5
    assert s["f_over_Q13_max"] == pytest.approx((1.6 - 0.015) ** (1 / 3), rel=1e-6)  # Q = 40
    assert s["max_over_min_minus_1"] == pytest.approx(
        ((1.6 - 0.015) / 1.48) ** (1 / 3) - 1, rel=1e-6)
    assert s["exponent_between_5_and_40"] == pytest.approx(
        math.log(swelling_factor(40.0) / swelling_factor(5.0)) / math.log(8.0), rel=1e-12)
    # f grows a little faster than Q^(1/3) on [5, 40]
    assert 1 / 3 < s["best_exponent_5_40"] < 0.35


# ----------------------------------------------------------------------------- closed forms
def test_alpha_law_fit_recovers_eq12():
    rng = np.random.default_rng(0)
    phi = np.repeat([0.10, 0.20, 0.30, 0.35, 0.43], 5)
    q = np.tile([5.0, 10.0, 20.0, 30.0, 40.0], 5)
    alpha = agm.paper_alpha(agm.DR, phi, q)
    f = agm.fit_alpha_law(phi, q, alpha)
    assert (f["a"], f["b"], f["r2"]) == pytest.approx((3.50, -8.9, 1.0), abs=1e-10)
    g = agm.fit_alpha_law(phi, q, alpha * np.exp(rng.normal(0, 0.01, phi.size)),
                          q_exponent=None)
    assert g["c"] == pytest.approx(1 / 3, abs=0.02)
    assert g["a"] == pytest.approx(3.50, abs=0.1)
    # exact similarity: alpha ~ f(Q) gives the exponent of f, not 1/3
    h = agm.fit_alpha_law(phi, q, np.exp(2.0 * phi - 8.0) * np.array(
        [swelling_factor(x) for x in q]), q_exponent=None)
    assert h["c"] == pytest.approx(simc.fq_law_table()[1]["best_exponent_sweep_Q"], rel=1e-9)


def test_polynomial_fits_recover_eqs13_to_17():
    phi = np.linspace(0.10, 0.43, 12)
    for key, intercept in (("n_imb", True), ("n_dr", True), ("s_max", True), ("s_r", False)):
        y = agm.PAPER[key][2](phi, None)
        f = agm.fit_poly(phi, y, intercept)
        assert f["coef"] == pytest.approx(list(agm.PAPER[key][1]), abs=1e-8)
        assert f["r2"] == pytest.approx(1.0)
    assert agm.r_squared([1, 2, 3], [2, 2, 2]) == pytest.approx(0.0)
    assert agm.r_squared([1, 2, 3], [3, 2, 1]) == pytest.approx(-3.0)
    # the paper's slip: Eq. 12 gives alpha_dr / alpha_imb = exp(1.36 phi - 0.9) = 0.466 at 0.10
    r = agm.paper_alpha(agm.DR, 0.10, 20.0) / agm.paper_alpha(agm.IMB, 0.10, 20.0)
    assert r == pytest.approx(math.exp(1.36 * 0.10 - 0.9)) and round(float(r), 3) == 0.466


def test_master_curve_collapses_vg_curves_of_any_alpha():
    from granpore.vangenuchten import van_genuchten

    pts = []
    for alpha, s_r, s_max in ((1e-3, 0.1, 0.9), (3e-4, 0.2, 0.6), (2e-3, 0.0, 0.5)):
        pc = np.geomspace(0.2 / alpha, 5 / alpha, 60)
        s = van_genuchten(pc, alpha, 9.0, s_r, s_max)
        pts.append((alpha * pc, (s - s_r) / (s_max - s_r)))
    m = agm.master_curve(pts)
    assert m["n"] == pytest.approx(9.0, rel=1e-6)
    assert m["alpha"] == pytest.approx(1.0, rel=1e-6)


def test_schedule_table_brackets_the_target():
    # phi_50 = 0.6 - 0.05 ln P, phi_0 = 0.5 - 0.05 ln P (linear in log P, as the oracle)
    p = np.array([10.0, 100.0, 1000.0, 10000.0])
    cal = pd.DataFrame({"boundary": "periodic", "pressure_pa": p, "seed": 1,
                        "phi50_nominal": 0.6 - 0.05 * np.log(p),
                        "phi0_nominal": 0.5 - 0.05 * np.log(p)})
    t = agm.schedule_table(cal, [(0.30, 150.0), (0.30, 10.0), (0.30, 10000.0)], "periodic",
                           0.005)
    # 0.30 = 0.5 - 0.05 ln P_lo  and  0.30 = 0.6 - 0.05 ln P_hi
    assert t.P_lo_pa.iloc[0] == pytest.approx(math.exp(4.0), rel=1e-9)
    assert t.P_hi_pa.iloc[0] == pytest.approx(math.exp(6.0), rel=1e-9)
    assert t.phi50_at_P.iloc[0] == pytest.approx(0.6 - 0.05 * math.log(150.0))
    assert t.phi0_at_P.iloc[0] == pytest.approx(0.5 - 0.05 * math.log(150.0))
    assert t.verdict.iloc[0] == "ok"
    assert t.verdict.iloc[1].startswith("target below phi_0")     # P too low: too loose at 0
    assert t.verdict.iloc[2].startswith("too loose")              # P too high: too dense at 50


# ----------------------------------------------------------------------------- input files
def test_agm_sweep_files():
    for f, n_min in ((agm.SWEEP_FULL, 25), (agm.SWEEP_QUICK, 4)):
        sw = load_sweep(f)
        assert len(sw.scenes) >= n_min and sw.similarity
        by_phi: dict[float, set] = {}
        for s in sw.scenes:
            by_phi.setdefault(s.packing["porosity"], set()).add(s.packing["pressure"])
            assert s.invasion["processes"] == [agm.IMB, agm.DR]
            assert s.material["youngs_modulus"] == 1e5 and s.material["poisson_ratio"] == 0.5
        assert all(len(v) == 1 for v in by_phi.values())        # P(phi) the same for every Q
        qs = sorted({s.material["absorption_ratio"] for s in sw.scenes})
        for members in sw.groups.values():                       # one DEM per (phi, seed)
            assert sorted(sw.scenes[i].material["absorption_ratio"] for i in members) == qs
    full = load_sweep(agm.SWEEP_FULL)
    phis = {s.packing["porosity"] for s in full.scenes}
    assert {0.10, 0.20, 0.30, 0.35, 0.43} <= phis
    assert {5.0, 10.0, 20.0, 30.0, 40.0} == {s.material["absorption_ratio"] for s in full.scenes}
    assert full.base.material["psd"]["mean"] == 150e-6 and full.base.material["psd"]["sd"] == 30e-6


def test_variants_share_the_dem_where_they_should():
    from granpore.pipeline import stage_keys

    sws = {v: agm.variant_sweep(agm.SWEEP_QUICK, v) for v in agm.VARIANTS}
    names = [s.name for sw in sws.values() for s in sw.scenes]
    assert len(names) == len(set(names))
    for i, s in enumerate(sws["paper"].scenes):
        y, w = sws["yade"].scenes[i], sws["walls"].scenes[i]
        assert y.invasion["preset"] == "yade" and w.packing["boundary"] == "walls"
        assert sws["steps"].scenes[i].invasion["protocol"] == "steps"
        assert stage_keys(s)["packing"] == stage_keys(y)["packing"]        # DEM shared
        assert stage_keys(s)["packing"] != stage_keys(w)["packing"]
        assert s.hash() != y.hash()
    assert len(sws["yade"].groups) == len(sws["paper"].groups)


def _mass_passing(d, sizes):
    m = d**3
    return np.array([m[d <= x].sum() / m.sum() for x in sizes])


@pytest.mark.parametrize("name, csv, unit", [("my_sap_example", "my_sap_psd.csv", 1e-6),
                                             ("my_sand_example", "my_sand_psd.csv", 1e-3)])
def test_own_material_examples_reproduce_their_sieve_table(name, csv, unit):
    s = load_scene(ROOT / "data" / "scenes" / f"{name}.toml")
    table = np.loadtxt(ROOT / "data" / csv, delimiter=",", comments="#", skiprows=4)
    d = 2.0 * s.sample_radii(20000) / s.swelling_factor()          # dry diameters [m]
    got = _mass_passing(d, table[:, 0] * unit)
    assert got == pytest.approx(table[:, 1], abs=0.03)
    assert d.min() >= table[0, 0] * unit * (1 - 1e-9)
    assert d.max() <= table[-1, 0] * unit * (1 + 1e-9)


def test_readme_snippet_sweep_file_loads(tmp_path):
    text = (ROOT / "results" / "agm" / "README_snippet.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", text, re.S)
    sweeps = [b for b in blocks if "[axes]" in b]
    assert sweeps, "the snippet shows a sweep file"
    for b in sweeps:
        f = tmp_path / "data" / "sweeps" / "mine.toml"
        f.parent.mkdir(parents=True, exist_ok=True)
        # the snippet's base path is relative to data/sweeps/ of the checkout
        f.write_text(b.replace('"../scenes/', f'"{ROOT}/data/scenes/'))
        sw = load_sweep(f)
        assert len(sw.scenes) >= 4
        assert all(sc.material["psd"]["kind"] == "sieve" for sc in sw.scenes)


# ----------------------------------------------------------------------------- end to end
@pytest.mark.workflow
def test_agm_sweep_quick_end_to_end(tmp_path):
    runs, out = tmp_path / "runs", tmp_path / "res"
    assert agm.main(["--quick", "--runs", str(runs), "--out", str(out)]) == 0
    for f in ("calibration.csv", "schedule.csv", "scenes.csv", "closed_forms.csv", "collapse.csv",
              "table_mean.md", "variants.md", "run_metadata.json", "fig5_curves_phi030.png",
              "fig6_alpha.png", "fig7_n.png", "fig8_saturations.png", "fig9_collapse.png",
              "calibration.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0, f
    df = pd.read_csv(out / "scenes.csv")
    assert len(df) == 4 and set(df.status) == {"done"}
    tol = 0.01
    assert np.all(np.abs(df.porosity_nominal - df.porosity_target) <= tol + 1e-9)
    assert np.all((df.s_max > 0) & (df.s_max <= 1) & (df.s_r >= 0) & (df.s_r < df.s_max))
    assert np.all(df.n_imb > 1) and np.all(df.n_dr > 1)
    s = swelling_factor(40.0) / swelling_factor(5.0)
    for _phi, g in df.groupby("porosity_target"):
        g = g.set_index("Q")
        # the Q = 40 scene is derived from Q = 5: alpha x s, shape unchanged (the points are
        # exactly scaled; the least-squares optimum only to its tolerance, ~1e-6)
        assert g.loc[40.0, "alpha_imb"] / g.loc[5.0, "alpha_imb"] == pytest.approx(s, rel=1e-4)
        assert g.loc[40.0, "alpha_dr"] / g.loc[5.0, "alpha_dr"] == pytest.approx(s, rel=1e-4)
        assert g.loc[40.0, "n_imb"] == pytest.approx(g.loc[5.0, "n_imb"], rel=1e-4)
        assert g.loc[40.0, "s_max"] == pytest.approx(g.loc[5.0, "s_max"], rel=1e-12)
        assert bool(g.loc[40.0, "derived"]) and not bool(g.loc[5.0, "derived"])
    cf = pd.read_csv(out / "closed_forms.csv")
    assert set(cf.quantity) == {"alpha_imb", "alpha_dr", "n_imb", "n_dr", "s_max", "s_r",
                                "s_r_with_intercept"}
    ex = cf.set_index("quantity").free_q_exponent
    for k in ("alpha_imb", "alpha_dr"):     # alpha ~ f(Q) exactly: the 5-40 exponent of f
        c = float(re.search(r"Q\^([0-9.]+)", ex[k]).group(1))
        assert c == pytest.approx(math.log(s) / math.log(8.0), abs=6e-4)
    ms = pd.read_csv(out / "collapse.csv")
    assert np.all(np.abs(ms.alpha_star - 1) < 0.1) and np.all(ms.n_master > 1)
    # the library's law read straight from the sweep catalog gives the workflow's closed forms
    from granpore.material_law import DR, IMB, fit_material_law

    law = fit_material_law(runs, variant="paper")
    p, alt = law.processes, law.alternatives
    mine = {"alpha_imb": p[IMB]["alpha"], "alpha_dr": p[DR]["alpha"], "n_imb": p[IMB]["n"],
            "n_dr": p[DR]["n"], "s_max": p[IMB]["s_max"], "s_r": alt[DR]["s_r"],
            "s_r_with_intercept": p[DR]["s_r"]}
    for _, r in cf.iterrows():
        assert mine[r.quantity].text() == r.ours
        assert mine[r.quantity].r2 == pytest.approx(r.ours_r2, rel=1e-5, abs=1e-6)
    # resumable: a second run recomputes no scene
    before = pd.read_csv(out / "scenes.csv")
    assert agm.main(["sweep", "--quick", "--runs", str(runs), "--out", str(out)]) == 0
    assert agm.main(["analyse", "--quick", "--runs", str(runs), "--out", str(out)]) == 0
    pd.testing.assert_frame_equal(before, pd.read_csv(out / "scenes.csv"))


@pytest.mark.workflow
def test_similarity_check_quick(tmp_path):
    out = tmp_path / "sim"
    assert simc.main(["--quick", "--out", str(out), "--cache", str(tmp_path / "cache")]) == 0
    for f in ("per_seed.csv", "summary.csv", "summary.md", "curve_distances.csv",
              "exactness.csv", "fq_law.csv", "similarity.png", "run_metadata.json"):
        assert (out / f).is_file(), f
    s = swelling_factor(40.0) / swelling_factor(5.0)
    ps = pd.read_csv(out / "per_seed.csv")
    q0 = ps[ps.case == "direct_Q0"].set_index("seed")
    der = ps[ps.case == "derived_from_Q0"].set_index("seed")
    dq = ps[ps.case == "direct_Q"].set_index("seed")
    # scaling is an exact invariance of porosity, coordination and overlap ratio
    for k in ("porosity_nominal", "porosity_void", "mean_overlap_ratio", "coordination"):
        assert np.allclose(der[k], q0[k], rtol=1e-9, atol=1e-12), k
    # ... and of every Pc by 1/s: alpha x s (to the fit's tolerance), n and end points unchanged
    assert np.allclose(der.alpha_imb / q0.alpha_imb, s, rtol=1e-4)
    assert np.allclose(der.alpha_dr / q0.alpha_dr, s, rtol=1e-4)
    assert np.allclose(der.n_imb, q0.n_imb, rtol=1e-4)
    assert np.allclose(der.s_max, q0.s_max, atol=1e-12)
    assert np.allclose(der.box_side / q0.box_side, s, rtol=1e-10)
    # the separate DEM at Q = 40 reaches the same target porosity (within its tolerance)
    assert np.all(np.abs(dq.porosity_nominal - 0.30) <= 0.01 + 1e-9)
    assert np.allclose(dq.mean_radius / q0.mean_radius, s, rtol=1e-10)   # same dry radii
    # the derivation equals a recomputation on the scaled packing, event by event
    ex = pd.read_csv(out / "exactness.csv")
    assert ex.network_same_topology.all()
    assert (ex[["network_throat_radius", "network_pore_radius", "network_pore_volume"]]
            < 1e-9).all().all()
    for p in ("imbibition", "drainage"):
        assert ex[f"{p}_same_events"].all() and ex[f"{p}_same_final_phase"].all()
        assert (ex[f"{p}_max_rel_dPc"] < 1e-8).all() and (ex[f"{p}_max_dS"] < 1e-12).all()
