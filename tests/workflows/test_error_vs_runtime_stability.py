"""The error-vs-run-time and stability workflows (workflows/error_vs_runtime.py,
workflows/stability.py) in --quick mode and their analysis helpers, and regression tests for
the failures the stability matrix found (lattice porosity and drainage windows, unit void
volumes at extreme overlaps and size ratios, single-jump fits, hidden spheres).

Oracles from outside the code: hand-built step functions with known sup-differences,
lattice geometry (porosity of overlapping lattices from the lens formula, the drainage window
radius 2 gamma / r_w of SC, BCC and FCC), Monte Carlo void fractions per pore unit (points
located in the tetrahedra by their own barycentric test here, solid = inside any ball).
"""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from granpore import GranporeError
from granpore.compare import StepCurve

ROOT = Path(__file__).resolve().parents[2]
GAMMA = 0.072


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "workflows" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


evr = _load("error_vs_runtime")
stab = _load("stability")


# ============================================================ error_vs_runtime: statistics
def _rec(level: float, alpha: float = 1e-3, n: float = 5.0):
    """A synthetic run: drainage from S = 1 to `level` at Pc = 100 Pa."""
    c = StepCurve(np.array([100.0]), np.array([level]), 1.0, "drainage")
    return {"status": "ok", "curves": {"p": c},
            "fits": {"p": {"alpha": alpha, "n": n, "s_r": level, "s_max": 1.0}}}


def test_ensemble_errors_leave_one_out_and_bias():
    refs = [_rec(0.5), _rec(0.6), _rec(0.7)]
    noise = evr.ensemble_errors(refs, refs, ["p"], leave_one_out=True)
    # each against the mean of the other two: |0.5 - 0.65|, |0.6 - 0.6|, |0.7 - 0.55|
    assert noise["procs"]["p"]["dS"][0] == pytest.approx(0.1)
    assert noise["procs"]["p"]["dSr"][0] == pytest.approx(0.1)
    assert noise["procs"]["p"]["alpha"][0] == pytest.approx(0.0)
    runs = [_rec(0.7, alpha=1.1e-3), _rec(0.8, alpha=1.1e-3)]
    e = evr.ensemble_errors(runs, refs, ["p"])
    assert e["procs"]["p"]["dS"][0] == pytest.approx(0.15)          # 0.1 and 0.2
    assert e["procs"]["p"]["alpha"][0] == pytest.approx(0.1)
    assert e["procs"]["p"]["bias"]["dS"] == pytest.approx(0.15)     # mean 0.75 vs 0.6
    failed = evr.ensemble_errors([{"status": "error"}, *runs], refs, ["p"])
    assert (failed["n_ok"], failed["n_runs"]) == (2, 3)


def _rows(costs, errs, fails=(), bias=None, spread=None):
    rows = {}
    for v, c, e in zip(range(len(costs)), costs, errs):
        w = {m: (e, 0.0) for m in evr.METRICS}
        if bias is not None:
            w["bias"] = {m: bias[v] for m in evr.METRICS}
        rows[v] = {"cost": {"cpu_total": c, "steps": 1000 * c}, "messages": [],
                   "errors": {"n_ok": 1 if v in fails else 2, "n_runs": 2,
                              "procs": {"worst": w}}}
        if spread is not None:
            rows[v]["spread"] = {"procs": {"worst": {m: (spread[v], 0.0)
                                                    for m in evr.METRICS}}}
    return rows


def test_knee_dem_cheapest_within_noise_then_finer_on_ties():
    k = evr.Knob("x", "packing.x", [0, 1, 2, 3], 3, "dem")
    noise = {m: 0.01 for m in evr.METRICS}
    # 0 too inaccurate (> 1.5 x noise), 1 and 2 within and equally cheap (-> the finer, 2)
    rows = _rows([1.0, 2.0, 2.1, 5.0], [0.05, 0.012, 0.011, 0.01])
    assert evr.knee(k, rows, noise)["value"] == 2
    assert rows[0]["acceptable"] is False and rows[1]["acceptable"] is True
    # a setting with a failed seed is never recommended
    rows = _rows([1.0, 2.0, 2.1, 5.0], [0.005, 0.005, 0.011, 0.01], fails={0, 1})
    assert evr.knee(k, rows, noise)["value"] == 2
    # a knob without 'finer' (restitution): the reference wins a tie
    kr = evr.Knob("r", "material.restitution", [0, 1, 2], 1, "dem")
    assert evr.knee(kr, _rows([2.0, 2.05, 2.1], [0.01] * 3), noise)["value"] == 1


def test_knee_n_from_where_the_bias_stays_within_tolerance():
    """The smallest N from which on every N has its bias within the fixed tolerances (1 % in
    alpha, 5 % in n, 0.01 in S_r and S_max); a small N whose bias happens to be small (or whose
    spread is large) before a larger N fails is not the knee."""
    k = evr.Knob("n_particles", "packing.n_particles", [0, 1, 2, 3, 4], 4, "n")
    rows = _rows([1.0, 2.0, 4.0, 8.0, 16.0], [0.1] * 5,
                 bias=[0.004, 0.03, 0.008, 0.002, 0.0])
    assert evr.knee(k, rows, {})["value"] == 2
    assert rows[0]["acceptable"] is True and rows[1]["acceptable"] is False
    rows = _rows([1.0, 2.0], [0.1] * 2, bias=[0.2, 0.0])
    assert evr.knee(evr.Knob("n_particles", "packing.n_particles", [0, 1], 1, "n"), rows,
                    {})["value"] == 1


def test_knee_pc_smallest_value_within_its_share_of_the_noise():
    k = evr.Knob("pc_steps (fit)", None, [5, 50, 500], evr.REF_FIT_SAMPLES, "pc")
    noise = {m: 0.01 for m in evr.METRICS}
    rows = _rows([1.0, 1.0, 1.0], [0.05, 0.001, 1e-4])
    rows = {v: rows[i] for i, v in enumerate([5, 50, 500])}
    assert evr.knee(k, rows, noise)["value"] == 50      # 0.001 <= 0.2 x 0.01


def test_porosity_slope_and_correction():
    """alpha = a exp(b phi) exactly: the fitted slope is b, and moving every run to the target
    porosity makes their alphas equal."""
    b, target = 3.0, 0.30
    runs = [{"status": "ok", "porosity_nominal": phi,
             "fits": {"p": {"alpha": 1e-3 * math.exp(b * phi), "n": 5.0, "s_r": 0.0,
                            "s_max": 1.0}}} for phi in (0.296, 0.299, 0.302, 0.305)]
    sl = evr.porosity_slopes(runs, ["p"])
    assert sl["p"]["slope"] == pytest.approx(b, rel=1e-9)
    moved = [evr.at_porosity(r, sl, target)["fits"]["p"]["alpha"] for r in runs]
    np.testing.assert_allclose(moved, 1e-3 * math.exp(b * target), rtol=1e-9)
    assert runs[0]["fits"]["p"]["alpha"] == pytest.approx(1e-3 * math.exp(b * 0.296))


# ============================================================ error_vs_runtime: quick run
@pytest.fixture(scope="module")
def evr_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("evr")
    res = evr.main(["--quick", "--out", str(out / "res"), "--work", str(out / "work")])
    return res, out / "res"


@pytest.mark.workflow
def test_error_vs_runtime_quick_outputs(evr_quick):
    import pandas as pd

    res, out = evr_quick
    for name in ("error_vs_runtime.csv", "error_vs_runtime.md", "error_vs_runtime.png",
                 "runs.json"):
        assert (out / name).stat().st_size > 0
    meta = json.loads((out / "runs.json").read_text())        # strict JSON (no NaN)
    df = pd.read_csv(out / "error_vs_runtime.csv")
    assert set(df["knob"]) == {k.name for k in evr.knobs(True)}
    for name, kd in res["knobs"].items():
        k = kd["knob"]
        assert kd["knee"]["value"] in [*k.values, k.reference]
        assert name in meta["recommended"]
    # every run of the base case converged and its stage times are positive
    base = res["knobs"]["unbalanced_force"]["rows"][0.01]
    assert base["errors"]["n_ok"] == base["errors"]["n_runs"] == 2
    assert all(base["cost"][f"cpu_{s}"] > 0 for s in ("packing", "network", "invasion", "fit"))


@pytest.mark.workflow
def test_error_vs_runtime_quick_converges_with_pc_steps(evr_quick):
    """Finer Pc grids converge to the exact event curve / to the densely sampled fit."""
    res, _ = evr_quick
    prot = res["knobs"]["pc_steps (protocol)"]["rows"]
    fit = res["knobs"]["pc_steps (fit)"]["rows"]
    w = {v: r["errors"]["procs"]["worst"] for v, r in prot.items()}
    assert w[100]["dS"][0] < w[20]["dS"][0] < w[5]["dS"][0]
    wf = {v: r["errors"]["procs"]["worst"] for v, r in fit.items()}
    assert wf[100]["alpha"][0] < wf[5]["alpha"][0]
    assert wf[100]["dS"][0] == 0.0           # same event curve, only the fit samples differ
    # the DEM reference spread is real (different realisations differ) and finite
    nz = res["knobs"]["timestep_factor"]["noise"]["procs"]["worst"]
    assert all(0 < nz[m][0] < 1 for m in ("dS", "alpha", "n"))


# ============================================================ stability: quick run
def _error_names(cls) -> set[str]:
    return {cls.__name__}.union(*(_error_names(c) for c in cls.__subclasses__()))



@pytest.fixture(scope="module")
def stab_quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("stab")
    rows = stab.main(["--quick", "--out", str(out)])
    return {r["case"]: r for r in rows}, out


@pytest.mark.workflow
def test_stability_quick_all_converged_or_clear_errors(stab_quick):
    rows, out = stab_quick
    assert (out / "stability.md").stat().st_size > 0
    json.loads((out / "runs.json").read_text())
    for name, r in rows.items():
        assert r["outcome"] in ("converged", "clear error"), (name, r.get("message"))
        if r["outcome"] == "clear error":   # the message names a granpore error class
            assert r["message"].split(":")[0] in _error_names(GranporeError)
    # the DEM cases: nothing lost, at rest, on target, consistent network, monotone curves
    for r in rows.values():
        if "steps" in r and r["outcome"] == "converged":
            assert r["checks"]["lost atoms"]["ok"]
            assert 0 <= r["kinetic_energy_rel"] < 1e-2
            assert abs(r["porosity_error"]) <= 0.005 + 1e-12
            assert abs(r["dphi_network_mc"]) < 5 * r["porosity_mc_se"] + 0.003
            assert r["monotone"]
    assert rows["porosity 0.45"]["message"].startswith("TargetUnreachable")
    for kind in ("SC", "BCC", "FCC"):
        r = rows[f"{kind} lattice, spacing 1.0"]
        assert r["checks"]["lattice: drainage breakthrough at 2 gamma / r_w"]["ok"]
        assert r["checks"]["lattice porosity analytic"]["ok"]
        assert r["checks"]["network porosity = exact pair void fraction"]["ok"]
    # SC and BCC curves are single jumps: the fit says so; FCC has a shape to fit
    for kind in ("SC", "BCC"):
        r = rows[f"{kind} lattice, spacing 1.0"]
        assert r["outcome"] == "clear error" and "every event at one Pc" in r["message"]
    assert set(rows["FCC lattice, spacing 1.0"]["fits"]) == set(stab.ALL_PROCESSES)


@pytest.mark.workflow
def test_stability_quick_extreme_overlap_case(stab_quick):
    """Radii x1.6 (true void 0.001): the volume model refuses, naming the cause."""
    rows, _ = stab_quick
    r = rows["radii x1.6 (nominal porosity < 0)"]
    assert r["outcome"] == "clear error"
    assert r["message"].startswith("NetworkError: volume model")


# ============================================================ lattices (analytic)
WINDOW = {"sc": math.sqrt(2.0) - 1.0, "bcc": math.sqrt(1.5) - 1.0,
          "fcc": 2.0 / math.sqrt(3.0) - 1.0}
# spheres and nearest-neighbour pairs per cubic cell, touching cell edge / R
CELL = {"sc": (1, 3, 2.0), "bcc": (2, 8, 4.0 / math.sqrt(3.0)),
        "fcc": (4, 24, 2.0 * math.sqrt(2.0))}


def _lens(r: float, d: float) -> float:
    """Volume of the intersection of two balls of radius r at centre distance d < 2r."""
    return math.pi * (4.0 * r + d) * (2.0 * r - d) ** 2 / 12.0 if d < 2 * r else 0.0


def lattice_porosity(kind: str, spacing: float, r: float = 1.0) -> float:
    """Void fraction of a lattice whose only overlaps are nearest-neighbour pairs."""
    n, pairs, edge = CELL[kind]
    a = edge * spacing * r
    nn = {"sc": a, "bcc": a * math.sqrt(3.0) / 2.0, "fcc": a / math.sqrt(2.0)}[kind]
    return 1.0 - (n * 4.0 / 3.0 * math.pi * r**3 - pairs * _lens(r, nn)) / a**3


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
@pytest.mark.parametrize("spacing", [1.0, 0.95])
def test_lattice_network_porosity_is_exact(kind, spacing):
    """Degenerate triangulations (cospherical points): the unit volumes still sum to the exact
    void fraction (only pairs overlap at these spacings, no triple overlaps)."""
    from granpore.network.build import build_network
    from granpore.network.testing import lattice_packing

    net = build_network(lattice_packing(kind, 3, radius=1.0, spacing=spacing))
    assert net.metadata["porosity_network"] == pytest.approx(lattice_porosity(kind, spacing),
                                                             abs=1e-12)
    assert net.metadata["hidden_spheres"] == 0
    assert np.all(net.pore_volume >= 0)


@pytest.mark.parametrize("kind", ["sc", "bcc", "fcc"])
def test_lattice_drainage_breaks_through_at_the_window(kind):
    """Touching spheres of radius R: every path through an SC / BCC / FCC lattice crosses a
    window of radius r_w = (sqrt2 - 1) R / (sqrt(3/2) - 1) R / (2/sqrt3 - 1) R. No air passes
    below 2 gamma / r_w; at that pressure the interior drains (up to water trapped inside the
    burst); nothing happens above it. BCC: every throat is a window, one event empties all."""
    from granpore.invasion import drainage
    from granpore.network.build import build_network
    from granpore.network.testing import lattice_packing

    r = 4.7e-4
    net = build_network(lattice_packing(kind, 4, radius=r), pore_radius=False)
    dr = drainage(net, gamma=GAMMA)
    pc_w = 2.0 * GAMMA / (WINDOW[kind] * r)
    _, (below, above) = dr.sampled([pc_w * (1 - 1e-6), pc_w * (1 + 1e-6)])
    assert below > 0.5 and above < 0.1
    assert dr.pc.max() <= pc_w * (1 + 1e-9)
    assert np.all(np.diff(dr.saturation) <= 0)
    if kind == "bcc":
        assert above < 1e-12 and np.unique(dr.pc).size == 1


@pytest.mark.parametrize("sampling", ["steps", "events"])
def test_fit_of_a_single_jump_says_so(sampling):
    """BCC lattice: every throat is a window, the drainage curve is one jump at 2 gamma / r_w.
    The fit must say that (it used to report 'flat curve: S spans only [0, 0]', the samples
    all lying after the jump), naming the pressure of the jump."""
    from granpore.invasion import drainage
    from granpore.network.build import build_network
    from granpore.network.testing import lattice_packing
    from granpore.vangenuchten import FitError, fit_van_genuchten

    r = 4.7e-4
    dr = drainage(build_network(lattice_packing("bcc", 3, radius=r), pore_radius=False),
                  gamma=GAMMA)
    pc_w = 2.0 * GAMMA / (WINDOW["bcc"] * r)
    with pytest.raises(FitError, match="every event at one Pc") as err:
        fit_van_genuchten(dr, sampling=sampling)
    assert f"{pc_w:.6g}"[:5] in str(err.value)


# ============================================================ unit volumes vs Monte Carlo
def unit_void_mc(packing, n_points: int, seed: int = 0):
    """Void volume [m^3] of each tetrahedron of the regular triangulation by Monte Carlo:
    random points in the box, located in the units by a barycentric test (each unit tested
    with the points of a periodic ball around its centroid), solid if inside any ball.
    Returns (network void per unit, MC void per unit, MC standard error per unit)."""
    from scipy.spatial import cKDTree

    from granpore.network.build import unit_void_volumes
    from granpore.network.triangulation import regular_triangulation

    tri = regular_triangulation(packing)
    X = tri.vertices()
    void, _ = unit_void_volumes(tri, X, packing.radii[tri.tets])
    L = packing.lengths
    rng = np.random.default_rng(seed)
    y = rng.random((n_points, 3)) * L
    tree = cKDTree(y, boxsize=L)
    x = np.mod(packing.positions - packing.lower, L)
    solid = np.zeros(n_points, bool)
    for idx in tree.query_ball_point(np.where(x >= L, 0.0, x), packing.radii):
        solid[idx] = True
    cen = X.mean(axis=1)
    rad = np.sqrt(((X - cen[:, None]) ** 2).sum(-1)).max(1)
    host = np.full(n_points, -1)
    c0 = np.mod(cen - packing.lower, L)
    for m, cand in enumerate(tree.query_ball_point(np.where(c0 >= L, 0.0, c0), rad * 1.0001)):
        cand = np.asarray(cand, int)
        d = y[cand] - c0[m]
        p = cen[m] + d - L * np.round(d / L)              # the images next to unit m
        T = (X[m, 1:] - X[m, 0]).T
        lam = np.linalg.solve(T, (p - X[m, 0]).T).T
        inside = (lam >= 0).all(1) & (lam.sum(1) <= 1)
        host[cand[inside]] = m
    assert np.all(host >= 0), "a point in no unit: the units do not tile the box"
    cnt = np.bincount(host[~solid], minlength=len(void))
    vol = packing.volume / n_points
    return void, cnt * vol, np.sqrt(np.maximum(cnt, 1)) * vol


def _chi2(packing, n_points=300_000):
    v, mc, se = unit_void_mc(packing, n_points)
    z = (v - mc) / se
    return float(np.mean(z**2)), float(np.abs(z).max())


def test_unit_volumes_match_monte_carlo_at_dem_like_overlaps():
    """Random packing with radii x 1.1 (void fraction 0.20, mean overlap ~0.2 R, like the DEM
    at nominal porosity 0.13): every unit's void agrees with Monte Carlo within its noise."""
    chi2, zmax = _chi2(stab._blown_up(1.0, 300, 1.1))
    assert chi2 < 1.5 and zmax < 6.0


def test_unit_volumes_match_monte_carlo_at_extreme_overlaps():
    """SC lattice at spacing 0.76 (overlap 0.48 R), jittered: the total is right, but the lens
    parts that leave their edge's tetrahedra are subtracted in the wrong units."""
    from granpore.network.testing import lattice_packing

    chi2, zmax = _chi2(lattice_packing("sc", 3, radius=1.0, spacing=0.76, jitter=0.02,
                                       seed=1))
    assert chi2 < 1.5 and zmax < 6.0


def test_network_porosity_exact_lattice_extreme_overlap():
    """SC lattice at spacing 0.72 (overlap 0.56 R, still only pair overlaps: the lens formula is
    exact): network porosity 0.0554 against the exact 0.0459."""
    from granpore.network.build import build_network
    from granpore.network.testing import lattice_packing

    net = build_network(lattice_packing("sc", 3, radius=1.0, spacing=0.72))
    assert net.metadata["porosity_network"] == pytest.approx(lattice_porosity("sc", 0.72),
                                                             abs=1e-9)


def test_network_porosity_size_ratio_10_without_overlaps():
    """6 spheres of radius 10 and 300 of radius 1 placed by random sequential addition, no two
    overlapping: the void is exactly the box minus the spheres, no unit is negative or clipped
    (a big ball reaches through several units), and every unit agrees with Monte Carlo."""
    from granpore.network.build import build_network
    from granpore.network.testing import rsa_packing

    r = np.concatenate([np.full(6, 10.0), np.full(300, 1.0)])
    side = (4.0 / 3.0 * math.pi * np.sum(r**3) / 0.3) ** (1 / 3)
    pk = rsa_packing(len(r), r, side, seed=3)
    net = build_network(pk, pore_radius=False)
    vi = net.metadata["volume_info"]
    assert vi["clipped_units"] == 0 and np.all(net.pore_volume >= 0)
    assert vi["foreign_ball_parts"] > 0            # balls meeting units they are no vertex of
    assert net.metadata["porosity_network"] == pytest.approx(pk.nominal_porosity, abs=1e-12)
    chi2, zmax = _chi2(pk, 300_000)
    assert chi2 < 1.5 and zmax < 6.0


def test_size_ratio_10_with_small_overlaps_matches_monte_carlo():
    """The stability case: huge spheres placed apart, tiny ones overlapping each other."""
    from granpore.network.build import build_network

    pk = stab._bimodal_rsa(1.0, 600, 6)
    net = build_network(pk, pore_radius=False)
    assert net.metadata["volume_info"]["clipped_units"] == 0
    phi, se = stab.mc_void_fraction(pk, 400_000, seed=2)
    assert abs(net.metadata["porosity_network"] - phi) < 4 * se


# ============================================================ stability helpers
def test_mc_void_fraction_of_a_lattice():
    from granpore.network.testing import lattice_packing

    phi, se = stab.mc_void_fraction(lattice_packing("bcc", 3, radius=1.0), 200_000, seed=2)
    assert abs(phi - lattice_porosity("bcc", 1.0)) < 4 * se


def test_hidden_sphere_builder_hides_spheres():
    """The 'hidden spheres' case: every small sphere lies inside its host; the network counts
    (most of) them as hidden and its porosity equals the packing's without them."""
    from granpore.network.build import build_network

    pk = stab._hidden(1.0, 300, 15)
    net = build_network(pk, pore_radius=False)
    assert 0 < net.metadata["hidden_spheres"] <= 15
    phi, se = stab.mc_void_fraction(pk, 200_000, seed=3)
    assert abs(net.metadata["porosity_network"] - phi) < 4 * se
