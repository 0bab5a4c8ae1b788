"""Hostun validation and REV workflows: helpers and both scripts in --quick mode (as CI runs them).

Fast: the Yade step-loop emulator of hostun_validation (an independent scipy BFS per Pc level)
against granpore's step protocol on synthetic networks, its no-trapping limit against a
connected-components count, table and formatting helpers. Then the two scripts end to end
(LAMMPS packings included) with a shared stage cache; outputs exist and are sane.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
WF = ROOT / "workflows"
sys.path.insert(0, str(WF))

import _common  # noqa: E402
import hostun_validation as hv  # noqa: E402
import rev_study as rv  # noqa: E402

from granpore.invasion import run_processes  # noqa: E402
from granpore.invasion.testing import delaunay_network  # noqa: E402


# ----------------------------------------------------------------------------- emulator
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("preset", ["paper", "yade"])
@pytest.mark.parametrize("steps", [7, 40])
def test_yade_emulator_equals_step_protocol(seed, preset, steps):
    """Two implementations of 'invade all invadable at a level, then trap' agree exactly."""
    net = delaunay_network(400, seed=seed)
    st = run_processes(net, ["primary_drainage", "main_imbibition"], preset=preset,
                       protocol="steps", pc_steps=steps)
    dr, im = st["primary_drainage"], st["main_imbibition"]
    em = hv.yade_steps(net, dr.pc_levels, im.pc_levels, preset)
    np.testing.assert_allclose(em["drainage"][1], dr.saturation, rtol=0, atol=1e-12)
    np.testing.assert_allclose(em["imbibition"][1], im.saturation, rtol=0, atol=1e-12)


def test_emulator_without_air_trapping_fills_everything_reachable():
    """No air trapping: the main imbibition ends with water in every internal unit that open
    throats link to the water reservoir (counted independently with connected components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    net = delaunay_network(500, seed=3)
    st = run_processes(net, ["primary_drainage", "main_imbibition"], preset="paper",
                       protocol="steps", pc_steps=30)
    lv_im = np.append(st["main_imbibition"].pc_levels, 1e-3)   # end below every threshold
    em = hv.yade_steps(net, st["primary_drainage"].pc_levels, lv_im, "paper",
                       air_trapping=False)
    tp = net.throat_pores[net.throat_radius > 0]
    g = coo_matrix((np.ones(len(tp)), (tp[:, 0], tp[:, 1])), shape=(net.n_pores,) * 2)
    _, lab = connected_components(g, directed=False)
    linked = np.isin(lab, np.unique(lab[net.pore_bottom]))
    v, inside = net.pore_volume, net.pore_internal
    expected = v[inside & linked].sum() / v[inside].sum()
    assert em["imbibition"][1][-1] == pytest.approx(expected, abs=1e-12)
    assert em["imbibition"][1][-1] >= st["main_imbibition"].s_max - 1e-12


def test_emulator_all_throats_closed_invades_nothing():
    net = delaunay_network(200, seed=4)
    em = hv.yade_steps(net, [1e2, 1e4, 1e6], [1e6, 1e4, 1e2], "paper",
                       closed=np.ones(len(net.throat_pores), bool))
    assert np.all(em["drainage"][1] == 1.0)
    assert np.all(em["imbibition"][1] == 1.0)


# ----------------------------------------------------------------------------- helpers
def test_fmt_pm():
    assert _common.fmt_pm(0.1234, 0.0111) == "0.123 ± 0.011"
    assert _common.fmt_pm(4.5e-4, 0.3e-4) == "(4.50 ± 0.30)e-4"
    assert _common.fmt_pm(21.0) == "21.0"
    assert _common.fmt_pm(float("nan")) == "—"


def test_markdown_table_shape():
    df = pd.DataFrame({"a": [1.0, np.nan], "b|c": ["x", "y|z"]})
    md = _common.markdown_table(df).splitlines()
    assert md[0] == "| a | b\\|c |"
    assert md[1] == "|---|---|"
    assert md[3] == "| — | y\\|z |"
    assert len(md) == 4


def test_mean_curve_of_identical_curves_is_the_curve():
    net = delaunay_network(300, seed=5)
    c = run_processes(net, ["primary_drainage"])["primary_drainage"]
    lv = _common.pc_grid([c], 50)
    _, m, sd = _common.mean_curve([c, c], lv)
    np.testing.assert_array_equal(m, c.sampled(lv)[1])
    assert np.all(sd == 0)
    assert np.all(np.diff(lv) > 0)            # drainage grid ascends


def test_crossing_brackets_the_target():
    net = delaunay_network(400, seed=6)
    c = run_processes(net, ["primary_drainage"])["primary_drainage"]
    pc = rv.crossing([c], lambda m: 0.5)
    lv = _common.pc_grid([c], 400)            # the grid crossing() reads the curve on
    k = int(np.flatnonzero(lv == pc)[0])
    s = c.sampled(lv[[k - 1, k]])[1]
    assert s[0] > 0.5 >= s[1]                 # first level at or below S = 0.5


def test_table1_rows_and_reference_columns():
    rows = []
    for seed in (1, 2):
        for preset in hv.PRESETS:
            rows.append({"boundary": "periodic", "modulus": 1e9, "seed": seed,
                         "preset": preset, "protocol": "event", "alpha_imb": 5e-4,
                         "n_imb": 10.0, "alpha_dr": 4e-4, "n_dr": 20.0, "s_r": 0.15,
                         "s_max": 0.6})
    t = hv.table1(pd.DataFrame(rows), "event", ["periodic"], 1e9)
    assert list(t.parameter) == [hv.LABELS[p] for p in hv.PARAMS]
    assert t.iloc[:, 1].tolist() == [_common.fmt_pm(hv.EXPERIMENT[p]) for p in hv.PARAMS]
    assert t.iloc[:, 2].tolist() == [_common.fmt_pm(hv.PAPER_SIM[p]) for p in hv.PARAMS]
    assert "ours, paper, periodic (n=2)" in t.columns
    assert t["ours, yade, periodic (n=2)"].iloc[4] == "0.150 ± 0.000"


# ----------------------------------------------------------------------------- scripts
def _run(script: str, out: Path, cache: Path) -> None:
    r = subprocess.run([sys.executable, str(WF / script), "--quick", "--out", str(out),
                        "--cache", str(cache)], capture_output=True, text=True, timeout=600,
                       cwd=ROOT, env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]


def _check_mean_curves(df: pd.DataFrame, keys: list[str]) -> None:
    assert not df[["pc_pa", "s_mean", "s_sd"]].isna().any().any()
    assert df.s_mean.between(0, 1).all()
    for label, g in df.groupby(keys + ["process"]):
        ds = np.diff(g.s_mean.to_numpy())
        dp = np.diff(g.pc_pa.to_numpy())
        if label[-1].endswith("drainage"):
            assert np.all(dp > 0) and np.all(ds <= 1e-12), label
        else:
            assert np.all(dp < 0) and np.all(ds >= -1e-12), label


@pytest.fixture(scope="module")
def quick_runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("wf")
    cache = base / "cache"
    _run("hostun_validation.py", base / "hostun", cache)
    _run("rev_study.py", base / "rev", cache)
    return base


@pytest.mark.workflow
def test_hostun_quick_outputs(quick_runs):
    out = quick_runs / "hostun"
    for f in ("table1.csv", "table1.md", "table1_steps.csv", "fits.csv", "packings.csv",
              "modulus.csv", "smax_study.csv", "smax_study_all.csv", "mean_curves.csv",
              "report.md", "run.json", "hostun_curves.png", "hostun_modulus.png",
              "smax_steps.png"):
        assert (out / f).stat().st_size > 0, f
    t1 = pd.read_csv(out / "table1.csv")
    assert len(t1) == 6 and t1.shape[1] == 3 + 2 * 2      # 2 refs + 2 presets x 2 boundaries
    fits = pd.read_csv(out / "fits.csv")
    core = fits[["alpha_dr", "n_dr", "alpha_imb", "n_imb", "s_r", "s_max"]]
    assert not core.isna().any().any()
    assert fits.s_r.between(0, 1, inclusive="neither").all()
    assert (fits.s_max > fits.s_r).all() and (fits.s_max < 1).all()
    assert (fits.alpha_dr > 0).all() and (fits.n_dr > 1).all()
    # 2 presets x 2 protocols x (2 seeds x 2 moduli periodic + 1 seed walls)
    assert len(fits) == 4 * 5
    study = pd.read_csv(out / "smax_study_all.csv")
    assert not study[["s_r", "s_max"]].isna().any().any()
    assert {"event (exact)", hv.V_NOTRAP, hv.V_YADE_WALLS} <= set(study.variant)
    # without air trapping nearly every internal unit fills (the quick networks are small:
    # a few units near the faces are cut off from the water reservoir)
    notrap = study[study.variant == hv.V_NOTRAP].s_max
    event = study[study.variant == "event (exact)"].s_max
    assert (notrap > 0.9).all() and notrap.min() > event.max() + 0.2
    _check_mean_curves(pd.read_csv(out / "mean_curves.csv"),
                       ["boundary", "modulus", "preset", "protocol"])
    meta = json.loads((out / "run.json").read_text())
    assert meta["wall_time_s"] > 0 and meta["emulator_max_abs_dS"] < 1e-9
    assert "Lins & Schanz" in (out / "report.md").read_text()


@pytest.mark.workflow
def test_rev_quick_outputs(quick_runs):
    out = quick_runs / "rev"
    for f in ("rev_table.csv", "rev_table.md", "rev_fits.csv", "rev_packings.csv",
              "rev_mean_curves.csv", "report.md", "run.json", "rev_fig3.png", "rev_fig4.png",
              "rev_convergence.png"):
        assert (out / f).stat().st_size > 0, f
    tab = pd.read_csv(out / "rev_table.csv")
    assert len(tab) == 2 * 2 * 2                             # boundaries x sizes x presets
    assert set(tab.N) == {150, 300}
    ref = tab[tab.N == 300]
    assert (ref.bias_dr == 0).all() and (ref.bias_imb == 0).all()   # the reference itself
    fits = pd.read_csv(out / "rev_fits.csv")
    assert not fits[["alpha_dr", "n_dr", "alpha_imb", "n_imb", "s_r", "s_max"]].isna().any().any()
    assert fits.s_r.between(0, 1, inclusive="neither").all()
    _check_mean_curves(pd.read_csv(out / "rev_mean_curves.csv"), ["boundary", "n", "preset"])
    meta = json.loads((out / "run.json").read_text())
    assert meta["sizes"] == [150, 300] and meta["wall_time_s"] > 0
