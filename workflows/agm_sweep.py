"""AGM sweep of Sweijen et al. (2016) section 4.2: porosity x absorption ratio, primary
imbibition then main drainage, Van Genuchten fits, the paper's closed forms refitted, collapse.

    python workflows/agm_sweep.py                       # calibrate + sweep + analyse (full)
    python workflows/agm_sweep.py --quick               # CI size: small N, few scenes (~1 min)
    python workflows/agm_sweep.py calibrate|sweep|analyse [--out results/agm] [--runs runs/agm]
    python workflows/agm_sweep.py --variants paper,yade,steps,walls,walls_steps --workers 2

Stages
  calibrate  what porosity a confining pressure P gives with friction 50 deg (the loosest the
             protocol starts from) and with friction 0 (the densest it can slide to), per
             boundary, over a few seeds (the same LAMMPS protocol as the sweep: compress at
             50 deg, strict equilibrium, then friction 0 and strict equilibrium again). A target
             phi is reachable at P when phi_0(P) < phi < phi_50(P); the sweep file's schedule
             P(phi) is checked against it (schedule.csv: the bracket and the margins).
  sweep      the sweep file (data/sweeps/agm_sweep.toml; --quick: agm_quick.toml) on Dask via
             granpore.sweep.run_sweep, once per variant, all into one catalog under --runs
             (scene outputs are large: runs/ is not committed). Similarity in Q is on: one DEM
             + network + invasion per (phi, seed), the other Q by exact scaling (see
             workflows/similarity_check.py for the check). The DEM of a (phi, seed) is cached
             and shared by the variants with the same boundary.
  analyse    tables (per scene, mean +- sd over seeds), the closed forms of Eqs. 12-17 refitted
             beside the paper's with R^2, the collapse of Fig. 9 (one master VG per process),
             figures like Figs. 5-9, a comparison of the variants, run metadata (wall times).

Variants (invasion/boundary choices; the paper's AGM runs are 'paper' unless it says otherwise)
  paper        periodic cube, `paper` preset (2 gamma / r), exact event curve
  yade         periodic, `yade` preset (gamma / r, MS-P throats): alpha about doubles
  steps        periodic, `paper` preset, the paper's fixed Pc increments (100 levels)
  walls        frictionless walls on all faces (Yade's box), `paper` preset, event curve
  walls_steps  walls and Pc steps

Outputs (--out, default results/agm): calibration.csv/.png, schedule.csv/.md, scenes.csv/.md
(every scene of every variant, failures with their error), table_mean.md, closed_forms.csv/.md,
collapse.csv, variants.md, fig5_curves_phi030.png, fig6_alpha.png, fig7_n.png,
fig8_saturations.png, fig9_collapse.png, run_metadata.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "passive")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

import granpore.material_law as _law  # noqa: E402
from granpore.outputs import atomic_path, write_json  # noqa: E402
from granpore.scene import Scene  # noqa: E402

SWEEP_FULL = ROOT / "data" / "sweeps" / "agm_sweep.toml"
SWEEP_QUICK = ROOT / "data" / "sweeps" / "agm_quick.toml"
IMB, DR = "primary_imbibition", "main_drainage"
DPI = 110

VARIANTS: dict[str, dict[str, object]] = {
    "paper": {},
    "yade": {"invasion.preset": "yade"},
    "steps": {"invasion.protocol": "steps"},
    "walls": {"packing.boundary": "walls"},
    "walls_steps": {"packing.boundary": "walls", "invasion.protocol": "steps"},
}


# --------------------------------------------------------------------------- the paper
def paper_alpha(process: str, phi, q):
    """Eq. 12 [1/Pa]: alpha_dr = exp(3.50 phi - 8.9) Q^(1/3), alpha_imb = exp(2.14 phi - 8.0)
    Q^(1/3)."""
    a, b = (3.50, -8.9) if process == DR else (2.14, -8.0)
    return np.exp(a * np.asarray(phi) + b) * np.asarray(q, float) ** (1.0 / 3.0)


PAPER = {  # name: (formula text, coefficients, evaluator)
    "alpha_imb": ("exp(2.14 phi - 8.0) Q^(1/3)", (2.14, -8.0),
                  lambda phi, q: paper_alpha(IMB, phi, q)),
    "alpha_dr": ("exp(3.50 phi - 8.9) Q^(1/3)", (3.50, -8.9),
                 lambda phi, q: paper_alpha(DR, phi, q)),
    "n_imb": ("-25.5 phi^2 + 16.1 phi + 5.0", (-25.5, 16.1, 5.0),
              lambda phi, q: np.polyval([-25.5, 16.1, 5.0], phi)),
    "n_dr": ("-157 phi^2 + 83.3 phi + 7.3", (-157.0, 83.3, 7.3),
             lambda phi, q: np.polyval([-157.0, 83.3, 7.3], phi)),
    "s_max": ("-phi^2 + 0.31 phi + 0.92", (-1.0, 0.31, 0.92),
              lambda phi, q: np.polyval([-1.0, 0.31, 0.92], phi)),
    "s_r": ("-1.7 phi^2 + phi", (-1.7, 1.0),
            lambda phi, q: np.polyval([-1.7, 1.0, 0.0], phi)),
}
PAPER_R2 = {"alpha_imb": "> 0.98", "alpha_dr": "> 0.98", "n_imb": "0.82", "n_dr": "0.32",
            "s_max": "0.78", "s_r": "0.67"}
PAPER_MASTER_N = {IMB: 7.03, DR: 15.8}
PAPER_MEAN_N = {IMB: 7.24, DR: 16.3}


# --------------------------------------------------------------------------- fitting
# The closed-form fits live in the library (granpore.material_law); these names stay for the
# workflow's tests and figures.
r_squared = _law.r_squared
fit_alpha_law = _law.fit_alpha_law
fit_poly = _law.fit_quadratic


def master_curve(points: list[tuple[np.ndarray, np.ndarray]]) -> dict:
    """One Van Genuchten curve through pooled (P* = alpha Pc, S_e) points (S_r = 0, S_max = 1
    on these axes): alpha* (~1 if the collapse is exact) and the master n."""
    from granpore.vangenuchten import fit_van_genuchten

    p = np.concatenate([a for a, _ in points])
    s = np.concatenate([b for _, b in points])
    f = fit_van_genuchten(p, s, s_r=0.0, s_max=1.0)
    return {"alpha": f.alpha, "n": f.n, "r2": f.r2, "n_points": f.n_points,
            "n_stderr": f.stderr.get("n")}


# --------------------------------------------------------------------------- calibration
def calibrate_point(base: Scene, pressure: float, seed: int, boundary: str, n: int,
                    max_steps: int | None = None) -> dict:
    """Porosity at `pressure` with friction 50 deg and then 0 deg (one LAMMPS run,
    granpore.packing.calibration.calibrate_pressure; DEMError if it does not settle within
    max_steps, default the scene's packing.max_steps)."""
    from granpore.packing.calibration import calibrate_pressure

    ch = {"packing.pressure": float(pressure), "seed": int(seed),
          "packing.n_particles": int(n), "packing.boundary": boundary}
    if max_steps:
        ch["packing.max_steps"] = int(max_steps)
    cal = calibrate_pressure(base.replace(**ch))
    mu50, mu0 = cal.initial, cal.frictionless
    return {"boundary": boundary, "pressure_pa": float(pressure), "seed": int(seed), "n": int(n),
            "phi50_nominal": mu50.porosity_nominal, "phi50_void": mu50.porosity_void,
            "z50": mu50.coordination, "overlap50": mu50.mean_overlap_ratio,
            "phi0_nominal": mu0.porosity_nominal, "phi0_void": mu0.porosity_void,
            "z0": mu0.coordination, "overlap0": mu0.mean_overlap_ratio,
            "steps": cal.steps, "wall_s": cal.wall_time_s}


def interp_logp(cal, boundary: str, column: str, p) -> np.ndarray:
    """Mean over seeds of a calibration column, linear in log P (NaN outside the range)."""
    d = cal[cal.boundary == boundary].groupby("pressure_pa")[column].mean()
    if d.empty:
        return np.full(np.shape(p), np.nan)
    lp = np.log(d.index.to_numpy(float))
    return np.interp(np.log(np.asarray(p, float)), lp, d.to_numpy(float), left=np.nan,
                     right=np.nan)


def pressure_where(cal, boundary: str, column: str, phi: float) -> float:
    """Pressure at which the (decreasing) mean calibration curve crosses phi; NaN if it
    does not within the calibrated range."""
    d = cal[cal.boundary == boundary].groupby("pressure_pa")[column].mean().sort_index()
    p, y = d.index.to_numpy(float), d.to_numpy(float)
    for i in range(len(p) - 1):
        if (y[i] - phi) * (y[i + 1] - phi) <= 0 and y[i] != y[i + 1]:
            t = (y[i] - phi) / (y[i] - y[i + 1])
            return float(math.exp(math.log(p[i]) + t * (math.log(p[i + 1]) - math.log(p[i]))))
    return float("nan")


def schedule_table(cal, schedule: list[tuple[float, float]], boundary: str, tol: float):
    """For each (target phi, P): phi_0(P), phi_50(P), the bracket [P_lo, P_hi] of reachable
    pressures and the verdict."""
    import pandas as pd

    rows = []
    for phi, p in schedule:
        p50 = float(interp_logp(cal, boundary, "phi50_nominal", p))
        p0 = float(interp_logp(cal, boundary, "phi0_nominal", p))
        sd50 = float(cal[(cal.boundary == boundary)].groupby("pressure_pa")
                     ["phi50_nominal"].std().reindex([p]).fillna(np.nan).iloc[0]) \
            if p in set(cal.pressure_pa) else float("nan")
        if not (np.isfinite(p50) and np.isfinite(p0)):
            verdict = "outside calibrated range"
        elif phi > p50 + tol:
            verdict = "too loose: phi_50(P) below target (lower P or walls/rolling)"
        elif phi < p0 - tol:
            verdict = "target below phi_0(P): denser than friction 0 gives (auto_pressure raises P)"
        elif phi > p50:
            verdict = "edge: reached at friction 50 deg, no friction reduction"
        else:
            verdict = "ok"
        rows.append({"boundary": boundary, "porosity_target": phi, "pressure_pa": p,
                     "phi0_at_P": p0, "phi50_at_P": p50, "phi50_sd_seeds": sd50,
                     "margin_below_phi50": p50 - phi, "margin_above_phi0": phi - p0,
                     "P_lo_pa": pressure_where(cal, boundary, "phi0_nominal", phi),
                     "P_hi_pa": pressure_where(cal, boundary, "phi50_nominal", phi),
                     "verdict": verdict})
    return pd.DataFrame(rows)


def run_calibration(out: Path, quick: bool, sweep_file: Path, boundaries: list[str],
                    pressures: list[float] | None = None, n_seeds: int | None = None,
                    max_steps: int | None = 200_000) -> dict:
    """phi(P) at friction 50 and 0 on a pressure grid (resumable: calibration.csv keeps every
    point; a point that does not settle in max_steps is recorded with its error), then the
    sweep's schedule checked against it (schedule.csv/.md)."""
    import pandas as pd

    from granpore.packing.dem_protocol import DEMError
    from granpore.sweep import load_sweep

    sw = load_sweep(sweep_file)
    base = sw.base.replace(**{"material.absorption_ratio": 20.0})
    if quick:
        n, seeds = 300, [1]
        grid = {b: [100.0, 1000.0, 3000.0] for b in boundaries}
    else:
        n, seeds = int(base.packing["n_particles"]), [1, 2]
        grid = {"periodic": [20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 1500.0, 2000.0, 2500.0,
                             3000.0, 4000.0],
                "walls": [20.0, 50.0, 200.0, 500.0, 1000.0, 2000.0, 3000.0, 4000.0]}
    if pressures:
        grid = {b: sorted(pressures) for b in boundaries}
    if n_seeds:
        seeds = list(range(1, n_seeds + 1))
    path = out / "calibration.csv"
    old = pd.read_csv(path) if path.is_file() else pd.DataFrame()
    rows = [] if old.empty else old.to_dict("records")
    have = {(r["boundary"], float(r["pressure_pa"]), int(r["seed"]), int(r["n"])) for r in rows}
    t0 = time.perf_counter()
    for b in boundaries:
        for p in grid.get(b, []):
            for s in seeds:
                if (b, p, s, n) in have:
                    continue
                t = time.perf_counter()
                try:
                    r = calibrate_point(base, p, s, b, n, max_steps)
                except DEMError as exc:   # recorded (NaN porosities), the others go on
                    r = {"boundary": b, "pressure_pa": p, "seed": s, "n": n,
                         "phi50_nominal": np.nan, "phi0_nominal": np.nan,
                         "wall_s": time.perf_counter() - t, "error": str(exc)[:300]}
                print(f"calibrate {b:8s} P={p:7.1f} Pa seed {s}: phi50 {r['phi50_nominal']:.4f}"
                      f"  phi0 {r['phi0_nominal']:.4f}  ({r['wall_s']:.1f} s)"
                      + (f"  FAILED: {r['error']}" if "error" in r else ""), flush=True)
                rows.append(r)
                with atomic_path(path) as tmp:      # resumable: one row at a time
                    pd.DataFrame(rows).to_csv(tmp, index=False, float_format="%.6g")
    cal = pd.DataFrame(rows)
    cal = cal[(cal.n == n) & np.isfinite(cal.phi50_nominal.astype(float))]
    wall = time.perf_counter() - t0
    sched = sweep_schedule(sw)
    tol = float(sw.base.packing["porosity_tolerance"])
    tabs = [schedule_table(cal, sched, b, tol) for b in boundaries]
    st = pd.concat(tabs, ignore_index=True)
    with atomic_path(out / "schedule.csv") as tmp:
        st.to_csv(tmp, index=False, float_format="%.5g")
    _write_md(out / "schedule.md", st, "Pressure schedule P(phi) of the sweep, checked against "
              f"the calibration (N = {n}, seeds {seeds}, Q = 20; by the Q-similarity the "
              "porosity at a pressure does not depend on Q)")
    plot_calibration(cal, sched, out / "calibration.png")
    return {"calibration_wall_s_this_call": wall, "calibration_n": n, "calibration_seeds": seeds,
            "calibration_dem_s_total": float(cal.wall_s.sum()), "calibration_points": len(cal)}


def sweep_schedule(sw) -> list[tuple[float, float]]:
    seen = {}
    for s in sw.scenes:
        seen[float(s.packing["porosity"])] = float(s.packing["pressure"])
    return sorted(seen.items())


# --------------------------------------------------------------------------- sweep
def variant_sweep(sweep_file: Path, variant: str):
    """The sweep file's scenes with the variant's changes (names 'SWEEP-VARIANT_...')."""
    from granpore.sweep import Sweep, load_sweep, similarity_groups

    sw = load_sweep(sweep_file)
    if variant not in VARIANTS:
        raise SystemExit(f"--variants: {variant!r}, allowed {', '.join(VARIANTS)}")
    name = f"{sw.name}-{variant}"
    scenes, params = [], []
    for s, p in zip(sw.scenes, sw.params):
        scenes.append(s.replace(**VARIANTS[variant], name=name + s.name[len(sw.name):]))
        params.append(dict(p, variant=variant))
    out = Sweep(name, sw.base, scenes, params, sw.similarity, sw.retry_failed, sw.path)
    if out.similarity:
        out.groups = similarity_groups(scenes)
    return out


def run_variants(runs: Path, sweep_file: Path, variants: list[str], workers: int,
                 scheduler: str | None) -> dict:
    from granpore.sweep import run_sweep

    walls = {}
    for v in variants:
        sw = variant_sweep(sweep_file, v)
        t0 = time.perf_counter()
        print(f"sweep variant {v}: {len(sw.scenes)} scenes "
              f"({len(sw.groups) if sw.similarity else len(sw.scenes)} computed, the rest by "
              "similarity)", flush=True)
        t_start = time.time()
        cat = run_sweep(sw, runs, workers=workers, scheduler=scheduler,
                        progress=sys.stderr.isatty())
        names = {s.name for s in sw.scenes}
        ran = sum(1 for name, fin in cat.db.execute("SELECT name, finished FROM scenes")
                  if name in names and fin is not None and fin >= t_start)
        cat.close()
        wall = time.perf_counter() - t0
        print(f"sweep variant {v}: {ran} scenes run, {wall:.0f} s", flush=True)
        if ran:     # a resumed sweep with nothing to do keeps the recorded time
            walls[v] = {"wall_s": wall, "scenes_run": ran, "workers": workers}
    return walls


# --------------------------------------------------------------------------- analysis
def load_results(runs: Path, scenes: dict[str, Scene] | None = None):
    """The catalog as a flat DataFrame: one row per scene with its parameters, fits and DEM
    report. The DEM report is read from the stage cache entry of the scene's DEM (the
    similarity reference for derived scenes), which holds it even when the packing stage was
    a cache hit (the catalog's packing column is then empty)."""
    import pandas as pd

    from granpore.pipeline import stage_keys
    from granpore.sweep import Catalog

    cat = Catalog(runs / "catalog.sqlite")
    df = cat.frame()
    cat.close()
    if scenes is not None:
        df = df[df.name.isin(set(scenes))]
    by_hash = {s.hash(): s for s in (scenes or {}).values()}
    rows = []
    for _, r in df.iterrows():
        p = json.loads(r.params) if isinstance(r.params, str) else {}
        fits = json.loads(r.fits) if isinstance(r.fits, str) else {}
        tm = json.loads(r.timings) if isinstance(r.timings, str) else {}
        d = {"name": r["name"], "hash": r["hash"], "variant": p.get("variant", "paper"),
             "porosity_target": p.get("packing.porosity"), "Q": p.get("material.absorption_ratio"),
             "seed": p.get("seed"), "pressure_pa": p.get("packing.pressure"),
             "status": r.status, "error": r.error, "out_dir": r.out_dir,
             "reference": r.reference, "derived": isinstance(r.reference, str),
             "started": r.started, "finished": r.finished}
        for proc, tag in ((IMB, "imb"), (DR, "dr")):
            f = fits.get(proc) or {}
            d[f"alpha_{tag}"] = f.get("alpha")
            d[f"n_{tag}"] = f.get("n")
            d[f"r2_{tag}"] = f.get("r2")
            if tag == "imb":
                d["s_max"] = f.get("s_max")
            else:
                d["s_r"] = f.get("s_r")
        dem = by_hash.get(r.reference if d["derived"] else r["hash"])
        pk = {}
        if dem is not None:
            f = runs / "cache" / "packing" / stage_keys(dem)["packing"] / "packing.json"
            if f.is_file():
                pk = json.loads(f.read_text())
        for k in ("porosity_nominal", "porosity_void", "pressure", "friction_sliding_deg",
                  "mean_overlap_ratio", "coordination_number", "wall_time_s", "steps"):
            d[k] = pk.get(k, np.nan)
        for k in ("packing_s", "network_s", "invasion_s", "fit_s"):
            d[k] = tm.get(k, np.nan) if isinstance(tm, dict) else np.nan
        rows.append(d)
    res = pd.DataFrame(rows)
    if res.empty:
        return res
    for c in ("porosity_target", "Q", "seed", "pressure_pa", "porosity_nominal", "alpha_imb",
              "alpha_dr", "n_imb", "n_dr", "s_max", "s_r", "r2_imb", "r2_dr"):
        res[c] = pd.to_numeric(res[c], errors="coerce")
    res["phi"] = res.porosity_nominal.fillna(res.porosity_target)   # the porosity reached
    return res.sort_values(["variant", "porosity_target", "Q", "seed"]).reset_index(drop=True)


def variant_scenes(sweep_file: Path, variants: list[str]) -> dict[str, Scene]:
    out = {}
    for v in variants:
        out.update({s.name: s for s in variant_sweep(sweep_file, v).scenes})
    return out


def closed_forms(df):
    """Our fits of Eqs. 12-17 over the done scenes of one variant (granpore.material_law),
    beside the paper's."""
    import pandas as pd

    law = _law.fit_material_law(_law.wide_table_to_long(df))
    procs, alts = law.processes, law.alternatives
    rows = []
    for key, proc in (("alpha_imb", IMB), ("alpha_dr", DR)):
        f = procs.get(proc, {}).get("alpha")
        if f is None:
            continue
        g = alts[proc]["alpha"]
        ok = df[np.isfinite(df[key].astype(float))]
        rows.append({"quantity": key, "ours": f.text(), "ours_coef": f.coef[:2],
                     "ours_r2": f.r2, "ours_r2_log": f.r2_log, "free_q_exponent": g.text(),
                     "free_r2": g.r2, "paper": PAPER[key][0],
                     "paper_coef": list(PAPER[key][1]), "paper_r2": PAPER_R2[key],
                     "paper_law_r2_on_ours": r_squared(ok[key], PAPER[key][2](
                         ok.phi.to_numpy(float), ok.Q.to_numpy(float))),
                     "n_scenes": f.n_scenes})
    for key, col, proc, q, alt in (("n_imb", "n_imb", IMB, "n", False),
                                   ("n_dr", "n_dr", DR, "n", False),
                                   ("s_max", "s_max", IMB, "s_max", False),
                                   ("s_r", "s_r", DR, "s_r", True),
                                   ("s_r_with_intercept", "s_r", DR, "s_r", False)):
        pkey = key.split("_with")[0]
        f = (alts if alt else procs).get(proc, {}).get(q)
        if f is None:
            continue
        ok = df[np.isfinite(df[col].astype(float))]
        rows.append({"quantity": key, "ours": f.text(), "ours_coef": list(f.coef),
                     "ours_r2": f.r2, "ours_r2_log": None, "free_q_exponent": None,
                     "free_r2": None,
                     "paper": PAPER[pkey][0] if pkey == key else "(Eq. 17 has none)",
                     "paper_coef": list(PAPER[pkey][1]),
                     "paper_r2": PAPER_R2[pkey] if pkey == key else "",
                     "paper_law_r2_on_ours": r_squared(ok[col], PAPER[pkey][2](
                         ok.phi.to_numpy(float), None)),
                     "n_scenes": f.n_scenes})
    return pd.DataFrame(rows)


def collapse_points(df, pc_steps: int = 100):
    """Per process: list of (P*, S_e) arrays, one per done scene (the fitted Pc-step samples)."""
    from granpore.invasion import step_levels

    pts = {IMB: [], DR: []}
    for _, r in df.iterrows():
        if r.status != "done" or not isinstance(r.out_dir, str):
            continue
        for proc, tag in ((IMB, "imb"), (DR, "dr")):
            f = Path(r.out_dir) / "curves" / f"{proc}.npz"
            if not f.is_file() or not np.isfinite(float(r[f"alpha_{tag}"] or np.nan)):
                continue
            c = load_curve(f)
            pc, s = c.sampled(step_levels(c, pc_steps)) if c.protocol == "event" \
                else (c.pc, c.saturation)
            s_r, s_max = c.s_r, c.s_max
            ok = pc > 0
            pts[proc].append((float(r[f"alpha_{tag}"]) * pc[ok],
                              (s[ok] - s_r) / (s_max - s_r), r))
    return pts


def load_curve(path: Path):
    """A Curve saved by the pipeline (OUT/scenes/<hash>/curves/<process>.npz)."""
    from granpore.invasion import Curve

    return Curve.load(path)


def mean_table(df):
    """Mean +- sd over seeds per (phi, Q)."""
    cols = ["phi", "alpha_imb", "n_imb", "s_max", "alpha_dr", "n_dr", "s_r"]
    g = df[df.status == "done"].groupby(["porosity_target", "Q"])
    m, s, c = g[cols].mean(), g[cols].std(), g.size()
    lines = ["| phi target | P [Pa] | Q | seeds | phi reached | alpha_imb [1/Pa] | n_imb | "
             "S_max | alpha_dr [1/Pa] | n_dr | S_r^w | alpha_dr/alpha_imb |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    press = df.groupby("porosity_target").pressure_pa.first()
    for (phi, q), row in m.iterrows():
        sd = s.loc[(phi, q)]

        def f(k, fmt, row=row, sd=sd):
            v, e = row[k], sd[k]
            return f"{v:{fmt}} ± {e:{fmt}}" if np.isfinite(e) else f"{v:{fmt}}"

        lines.append(f"| {phi:.2f} | {press[phi]:.0f} | {q:.0f} | {c[(phi, q)]} | "
                     f"{f('phi', '.3f')} | {f('alpha_imb', '.3e')} | "
                     f"{f('n_imb', '.2f')} | {f('s_max', '.3f')} | {f('alpha_dr', '.3e')} | "
                     f"{f('n_dr', '.2f')} | {f('s_r', '.3f')} | "
                     f"{row['alpha_dr'] / row['alpha_imb']:.3f} |")
    return "\n".join(lines) + "\n"


def variants_table(res):
    """Per variant and porosity: means over Q and seeds beside the paper's closed forms."""
    import pandas as pd

    rows = []
    for (v, phi), g in res[res.status == "done"].groupby(["variant", "porosity_target"]):
        pn = float(g.phi.mean())
        q = g.Q.to_numpy(float)
        rows.append({
            "variant": v, "phi_target": phi, "scenes": len(g),
            "S_max": g.s_max.mean(), "S_max_paper": PAPER["s_max"][2](pn, None),
            "S_r": g.s_r.mean(), "S_r_paper": PAPER["s_r"][2](pn, None),
            "alpha_imb/paper": float(np.mean(g.alpha_imb / PAPER["alpha_imb"][2](
                g.phi.to_numpy(float), q))),
            "alpha_dr/paper": float(np.mean(g.alpha_dr / PAPER["alpha_dr"][2](
                g.phi.to_numpy(float), q))),
            "n_imb": g.n_imb.mean(), "n_imb_paper": PAPER["n_imb"][2](pn, None),
            "n_dr": g.n_dr.mean(), "n_dr_paper": PAPER["n_dr"][2](pn, None),
            "alpha_dr/alpha_imb": float(np.mean(g.alpha_dr / g.alpha_imb)),
            "ratio_paper": float(math.exp(1.36 * pn - 0.9)),
        })
    failed = res[res.status != "done"]
    return pd.DataFrame(rows), failed


def run_analysis(runs: Path, out: Path, sweep_file: Path, variants: list[str]) -> dict:
    import pandas as pd

    res = load_results(runs, variant_scenes(sweep_file, variants))
    if res.empty:
        raise SystemExit(f"{runs}: no scenes of this sweep in the catalog; run the sweep first")
    keep = ["variant", "porosity_target", "pressure_pa", "Q", "seed", "status",
            "porosity_nominal", "porosity_void", "pressure", "friction_sliding_deg",
            "mean_overlap_ratio", "alpha_imb", "n_imb", "s_max", "r2_imb", "alpha_dr", "n_dr",
            "s_r", "r2_dr", "derived", "error"]
    with atomic_path(out / "scenes.csv") as tmp:
        res[keep].to_csv(tmp, index=False, float_format="%.6g")
    _write_md(out / "scenes.md", res[keep[:-2]], "Every scene: Van Genuchten fits "
              "(S_max from the primary imbibition, S_r^w from the main drainage)")
    info: dict = {"variants": {}}
    vt, failed = variants_table(res)
    text = ["# Variants beside the paper's closed forms (means over Q and seeds)\n",
            _md(vt.round(4)), ""]
    if len(failed):
        text += ["## Scenes that did not finish\n",
                 _md(failed[["variant", "porosity_target", "Q", "seed", "status", "error"]])]
    with atomic_path(out / "variants.md") as tmp:
        tmp.write_text("\n".join(text))
    cfs, masters = [], []
    for v in variants:
        d = res[res.variant == v]
        done = d[d.status == "done"]
        if done.empty:
            continue
        cf = closed_forms(done)
        cf.insert(0, "variant", v)
        cfs.append(cf)
        pts = collapse_points(done)
        for proc in (IMB, DR):
            if pts[proc]:
                m = master_curve([(a, b) for a, b, _ in pts[proc]])
                tag = "imb" if proc == IMB else "dr"
                masters.append({"variant": v, "process": proc, "n_master": m["n"],
                                "alpha_star": m["alpha"], "r2": m["r2"],
                                "n_points": m["n_points"],
                                "mean_n_individual": float(done[f"n_{tag}"].mean()),
                                "paper_n_master": PAPER_MASTER_N[proc],
                                "paper_mean_n": PAPER_MEAN_N[proc]})
        if v == variants[0]:
            with atomic_path(out / "table_mean.md") as tmp:
                tmp.write_text(f"# Variant '{v}': mean ± sd over seeds\n\n" + mean_table(done))
            plot_fig5(done, out / "fig5_curves_phi030.png")
            plot_fig6(done, cf, out / "fig6_alpha.png")
            plot_fig7(done, cf, out / "fig7_n.png")
            plot_fig8(done, cf, out / "fig8_saturations.png")
            plot_fig9(pts, masters, out / "fig9_collapse.png", v)
        info["variants"][v] = {"scenes": int(len(d)), "done": int(len(done)),
                               "failed": int((d.status == "failed").sum())}
    cf_all = pd.concat(cfs, ignore_index=True) if cfs else pd.DataFrame()
    with atomic_path(out / "closed_forms.csv") as tmp:
        cf_all.to_csv(tmp, index=False, float_format="%.6g")
    ms = pd.DataFrame(masters)
    with atomic_path(out / "collapse.csv") as tmp:
        ms.to_csv(tmp, index=False, float_format="%.6g")
    lines = ["# Closed forms (Eqs. 12-17) refitted over the sweep, beside the paper's\n",
             "phi = the porosity reached (nominal); alpha in 1/Pa; R^2 on alpha (log: on ln "
             "alpha); 'paper law R^2' = the paper's equation evaluated on our scenes.\n"]
    for v, g in cf_all.groupby("variant", sort=False) if len(cf_all) else []:
        lines += [f"## {v}\n", "| quantity | ours | R² | paper (Eq.) | paper R² | paper law R² on "
                  "ours | free Q exponent |", "|---|---|---|---|---|---|---|"]
        for _, r in g.iterrows():
            fq = f"{r.free_q_exponent} (R² {r.free_r2:.3f})" if isinstance(
                r.free_q_exponent, str) else ""
            lines.append(f"| {r.quantity} | {r.ours} | {r.ours_r2:.3f} | {r.paper} | "
                         f"{r.paper_r2} | {r.paper_law_r2_on_ours:.3f} | {fq} |")
        lines.append("")
    lines += ["## Master curves (Fig. 9: one VG through all P* = alpha Pc, S_e points)\n",
              _md(ms.round(4)) if len(ms) else "(none)", ""]
    with atomic_path(out / "closed_forms.md") as tmp:
        tmp.write_text("\n".join(lines))
    info["closed_forms"] = json.loads(cf_all.to_json(orient="records")) if len(cf_all) else []
    info["master_curves"] = masters
    return info


# --------------------------------------------------------------------------- figures
def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    _plt().close(fig)


def plot_calibration(cal, sched, path: Path) -> None:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for b, mk in (("periodic", "o"), ("walls", "s")):
        d = cal[cal.boundary == b]
        if d.empty:
            continue
        g = d.groupby("pressure_pa")
        for col, colr, lab in (("phi50_nominal", "#c0392b", "friction 50°"),
                               ("phi0_nominal", "#2471a3", "friction 0")):
            ax.errorbar(g[col].mean().index, g[col].mean(), yerr=g[col].std().fillna(0),
                        marker=mk, color=colr, ls="-" if b == "periodic" else ":",
                        label=f"{lab}, {b}", ms=4, capsize=2)
    ax.plot([p for _, p in sched], [phi for phi, _ in sched], "k*", ms=10,
            label="sweep schedule P(φ)")
    ax.plot([50, 2500], [0.45, 0.10], "x", color="grey", ms=9, mew=2,
            label="paper: 50 Pa @ 0.45, 2500 Pa @ 0.10")
    ax.set_xscale("log")
    ax.set_xlabel("confining pressure P [Pa]")
    ax.set_ylabel("nominal porosity φ")
    ax.set_title("porosity reached at a pressure (AGM, E = 100 kPa)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def _qcolours(qs):
    plt = _plt()
    qs = sorted(set(qs))
    cm = plt.get_cmap("viridis")
    return {q: cm(i / max(1, len(qs) - 1)) for i, q in enumerate(qs)}


def plot_fig5(df, path: Path, phi: float = 0.30) -> None:
    """Fig. 5: drainage and imbibition curves at one porosity for every Q (first seed)."""
    plt = _plt()
    phis = df.porosity_target.unique()
    phi = float(phis[np.argmin(np.abs(phis - phi))])
    d = df[(df.porosity_target == phi)]
    d = d[d.seed == d.seed.min()]
    col = _qcolours(d.Q)
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    for _, r in d.iterrows():
        for proc, ls in ((IMB, "-"), (DR, "--")):
            f = Path(r.out_dir) / "curves" / f"{proc}.npz"
            if f.is_file():
                c = load_curve(f)
                ok = c.pc > 0
                ax.step(c.saturation[ok], c.pc[ok], where="post", color=col[r.Q], ls=ls,
                        lw=1.2, label=f"Q = {r.Q:g}" if proc == IMB else None)
    ax.plot([], [], "k-", label="primary imbibition")
    ax.plot([], [], "k--", label="main drainage")
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    ax.set_xlabel("water saturation S")
    ax.set_ylabel("capillary pressure $P_c$ [Pa]")
    ax.set_title(f"φ = {phi:.2f}: curves for every Q (cf. paper Fig. 5)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def _cf_row(cf, key):
    r = cf[cf.quantity == key]
    return None if r.empty else r.iloc[0]


def plot_fig6(df, cf, path: Path) -> None:
    """Fig. 6: alpha vs Q (per porosity) and vs phi (per Q), with our law and the paper's."""
    plt = _plt()
    fig, axs = plt.subplots(2, 2, figsize=(10, 7.6))
    phis = sorted(df.porosity_target.unique())
    cm = plt.get_cmap("plasma")
    pcol = {p: cm(i / max(1, len(phis) - 1) * 0.85) for i, p in enumerate(phis)}
    qcol = _qcolours(df.Q)
    qq = np.linspace(df.Q.min(), df.Q.max(), 50)
    for j, (key, proc) in enumerate((("alpha_imb", IMB), ("alpha_dr", DR))):
        ours = _cf_row(cf, key)
        ax = axs[0, j]
        for p in phis:
            d = df[df.porosity_target == p]
            ax.plot(d.Q, d[key], "o", color=pcol[p], ms=4, label=f"φ = {p:.2f}")
            pn = float(d.phi.mean())
            if ours is not None:
                a, b = ours.ours_coef
                ax.plot(qq, np.exp(a * pn + b) * qq ** (1 / 3), "-", color=pcol[p], lw=1)
            ax.plot(qq, PAPER[key][2](pn, qq), ":", color=pcol[p], lw=1)
        ax.set_xlabel("absorption ratio Q [g/g]")
        ax.set_ylabel(f"α {proc.replace('_', ' ')} [1/Pa]")
        ax.set_yscale("log")
        ax.set_title(f"{key}: dots ours, — our Eq. 12 fit, ··· paper Eq. 12", fontsize=9)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
        ax = axs[1, j]
        pp = np.linspace(min(phis) - 0.02, max(phis) + 0.02, 50)
        for q in sorted(df.Q.unique()):
            d = df[df.Q == q]
            ax.plot(d.phi, d[key], "o", color=qcol[q], ms=4, label=f"Q = {q:g}")
            if ours is not None:
                a, b = ours.ours_coef
                ax.plot(pp, np.exp(a * pp + b) * q ** (1 / 3), "-", color=qcol[q], lw=1)
            ax.plot(pp, PAPER[key][2](pp, q), ":", color=qcol[q], lw=1)
        ax.set_xlabel("porosity φ (nominal, reached)")
        ax.set_ylabel(f"α {proc.replace('_', ' ')} [1/Pa]")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle("Van Genuchten α vs Q and φ (cf. paper Fig. 6)")
    fig.tight_layout()
    _save(fig, path)


def _plot_vs_phi(df, cf, series, ylabel: str, title: str, path: Path, extra=None,
                 ylim=None) -> None:
    """Per quantity: our scenes' points, our polynomial closed form, the paper's law.
    series: (key, colour, label, paper equation number); extra: (cf key, label) drawn dash-dot
    in the last colour."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    pp = np.linspace(0.08, 0.45, 60)
    for key, colr, lab, eq in series:
        ax.plot(df.phi, df[key], "o", color=colr, ms=4, alpha=0.7, label=f"ours, {lab}")
        ours = _cf_row(cf, key)
        if ours is not None:     # S_r^w (Eq. 17) has no intercept
            c = list(ours.ours_coef) + ([0.0] if key == "s_r" else [])
            ax.plot(pp, np.polyval(c, pp), "-", color=colr,
                    label=f"our fit (R² {ours.ours_r2:.2f})")
        ax.plot(pp, PAPER[key][2](pp, None), ":", color=colr, lw=2, label=f"paper Eq. {eq}")
    row = _cf_row(cf, extra[0]) if extra else None
    if row is not None:
        ax.plot(pp, np.polyval(row.ours_coef, pp), "-.", color=series[-1][1], lw=1,
                label=f"{extra[1]} (R² {row.ours_r2:.2f})")
    if ylim:
        ax.set_ylim(*ylim)
    ax.set_xlabel("porosity φ (nominal, reached)")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    _save(fig, path)


def plot_fig7(df, cf, path: Path) -> None:
    _plot_vs_phi(df, cf, (("n_imb", "#2471a3", "imbibition", 13),
                          ("n_dr", "#e67e22", "drainage", 14)),
                 "Van Genuchten n", "n vs φ (cf. paper Fig. 7)", path)


def plot_fig8(df, cf, path: Path) -> None:
    _plot_vs_phi(df, cf, (("s_max", "#2471a3", "S_max (primary imbibition)", 16),
                          ("s_r", "#e67e22", "S_r^w (main drainage)", 17)),
                 "saturation", "S_max and S_r^w vs φ (cf. paper Fig. 8)", path,
                 extra=("s_r_with_intercept", "our fit with intercept"), ylim=(0, 1.02))


def plot_fig9(pts, masters, path: Path, variant: str) -> None:
    from granpore.vangenuchten import van_genuchten

    plt = _plt()
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.4))
    for ax, proc in zip(axs, (IMB, DR)):
        phis = sorted({float(r.porosity_target) for _, _, r in pts[proc]}) or [0.0]
        cm = plt.get_cmap("plasma")
        col = {p: cm(i / max(1, len(phis) - 1) * 0.85) for i, p in enumerate(phis)}
        for p_star, se, r in pts[proc]:
            ax.plot(se, p_star, "-", color=col[float(r.porosity_target)], lw=0.6, alpha=0.6)
        for p in phis:
            ax.plot([], [], "-", color=col[p], label=f"φ = {p:.2f}")
        m = [x for x in masters if x["process"] == proc and x["variant"] == variant]
        x = np.geomspace(0.2, 5, 300)
        if m:
            m = m[0]
            ax.plot(van_genuchten(x, m["alpha_star"], m["n_master"]), x, "k-", lw=2,
                    label=f"master VG: n = {m['n_master']:.2f}, α* = {m['alpha_star']:.3f}")
        ax.plot(van_genuchten(x, 1.0, PAPER_MASTER_N[proc]), x, "k:", lw=2,
                label=f"paper: n = {PAPER_MASTER_N[proc]}")
        ax.set_yscale("log")
        ax.set_ylim(0.2, 5)
        ax.set_xlim(-0.02, 1.02)
        ax.set_xlabel("effective saturation $S_e$")
        ax.set_ylabel("$P^* = α P_c$")
        ax.set_title(proc.replace("_", " "))
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    fig.suptitle(f"collapse of all scenes (variant {variant}; cf. paper Fig. 9b, d)")
    fig.tight_layout()
    _save(fig, path)


# --------------------------------------------------------------------------- helpers
def _md(df) -> str:
    cols = list(df.columns)
    out = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, float):
                cells.append("" if math.isnan(v) else f"{v:.4g}")
            else:
                cells.append(str(v).replace("|", "/").replace("\n", " ")[:160])
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _write_md(path: Path, df, title: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(f"# {title}\n\n" + _md(df))


def _versions() -> dict:
    import granpore

    v = {"python": platform.python_version(), "granpore": getattr(granpore, "__version__", "?"),
         "machine": platform.machine(), "cpus": os.cpu_count(),
         "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}
    try:
        from granpore.packing.lammps_driver import lammps_version

        v["lammps"] = lammps_version()
    except Exception as exc:  # pragma: no cover - no LAMMPS
        v["lammps"] = repr(exc)
    return v


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("stage", nargs="?", default="all",
                    choices=["all", "calibrate", "sweep", "analyse"])
    ap.add_argument("--quick", action="store_true", help="CI size (data/sweeps/agm_quick.toml)")
    ap.add_argument("--out", type=Path, default=None, help="tables and figures "
                    "(default results/agm; --quick: runs/agm_quick/results)")
    ap.add_argument("--runs", type=Path, default=None, help="sweep catalog and scene outputs "
                    "(default runs/agm; --quick: runs/agm_quick)")
    ap.add_argument("--sweep", type=Path, default=None, help="sweep file (default: "
                    "data/sweeps/agm_sweep.toml, --quick: agm_quick.toml)")
    ap.add_argument("--variants", default=None,
                    help=f"comma list of {', '.join(VARIANTS)} (default: paper; --quick: "
                         "paper; the first one gets the figures)")
    ap.add_argument("--boundaries", default="periodic,walls",
                    help="calibration boundaries (default periodic,walls)")
    ap.add_argument("--pressures", default=None,
                    help="calibration pressures [Pa], comma list (default: 11 from 20 to 4000)")
    ap.add_argument("--cal-seeds", type=int, default=None,
                    help="calibration seeds per pressure (default 2; --quick 1)")
    ap.add_argument("--workers", type=int, default=1, help="Dask workers (default 1)")
    ap.add_argument("--scheduler", default=None, help="existing Dask scheduler address")
    a = ap.parse_args(argv)
    sweep_file = a.sweep or (SWEEP_QUICK if a.quick else SWEEP_FULL)
    runs = a.runs or ROOT / ("runs/agm_quick" if a.quick else "runs/agm")
    out = a.out or (runs / "results" if a.quick else ROOT / "results" / "agm")
    out.mkdir(parents=True, exist_ok=True)
    variants = (a.variants or "paper").split(",")
    for v in variants:
        if v not in VARIANTS:
            ap.error(f"--variants: {v!r}, allowed {', '.join(VARIANTS)}")
    meta_path = out / "run_metadata.json"
    meta = json.loads(meta_path.read_text()) if meta_path.is_file() else {}
    meta.update({"command": " ".join([Path(sys.argv[0]).name] + (argv or sys.argv[1:])),
                 "sweep_file": str(sweep_file.relative_to(ROOT)) if sweep_file.is_relative_to(
                     ROOT) else str(sweep_file), "quick": a.quick, "versions": _versions()})
    t0 = time.perf_counter()
    if a.stage in ("all", "calibrate"):
        meta["calibration"] = run_calibration(
            out, a.quick, sweep_file, a.boundaries.split(","),
            [float(x) for x in a.pressures.split(",")] if a.pressures else None, a.cal_seeds)
    if a.stage in ("all", "sweep"):
        walls = run_variants(runs, sweep_file, variants, a.workers, a.scheduler)
        meta.setdefault("sweep_wall_s", {}).update(walls)
    if a.stage in ("all", "analyse"):
        t = time.perf_counter()
        info = run_analysis(runs, out, sweep_file, variants)
        meta["analysis"] = info
        meta["analysis_wall_s"] = time.perf_counter() - t
        _scene_timings(runs, sweep_file, variants, meta)
    meta.setdefault("stage_wall_s", {})[a.stage] = time.perf_counter() - t0
    write_json(meta_path, meta)
    print(f"wrote {out}")
    return 0


def _scene_timings(runs: Path, sweep_file: Path, variants: list[str], meta: dict) -> None:
    """Per-variant totals of the scene timings recorded in the catalog."""
    res = load_results(runs, variant_scenes(sweep_file, variants))
    out = {}
    for v, g in res[res.status == "done"].groupby("variant"):
        ref = g[~g.derived]
        der = g[g.derived]
        out[v] = {"computed_scenes": int(len(ref)), "derived_scenes": int(len(der)),
                  "dem_s_mean": float(ref.packing_s.astype(float).mean()),
                  "dem_s_total": float(ref.packing_s.astype(float).sum()),
                  "network_s_mean": float(ref.network_s.astype(float).mean()),
                  "invasion_s_mean": float(ref.invasion_s.astype(float).mean()),
                  "scene_wall_s_total": float((g.finished - g.started).sum())}
    meta["scene_timings"] = out


if __name__ == "__main__":
    sys.exit(main())
