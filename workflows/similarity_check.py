"""Similarity in Q: is the packing at (phi, Q) the packing at (phi, Q0) scaled by f(Q)/f(Q0), with
Pc scaled by f(Q0)/f(Q)?

    python workflows/similarity_check.py                  # phi 0.30, Q 5 and 40, 6 seeds
    python workflows/similarity_check.py --quick          # 300 spheres, 2 seeds (CI)
    python workflows/similarity_check.py --seeds 10 --out results/similarity

Why it should hold. Every particle swells by the same factor f(Q) = (1 + (rho_s/rho_w)(Q -
1))^(1/3). Under the same confining pressure and modulus a Hertz packing scaled by s is again in
equilibrium (contact forces ~ E* sqrt(R) delta^1.5 scale as s^2, like the areas they act on), with
the same overlap ratios, so the porosity, the coordination and the pore geometry in units of the
radius do not depend on Q; every capillary entry pressure 2 gamma / r scales by 1/s. The DEM
trajectory is even scale-free in time-step units (time step, rates and controller gains all
follow the Rayleigh time), but the swollen density Q rho_s / f(Q)^3 changes slightly with Q and
floating-point round-off is amplified by the granular dynamics, so separate DEM runs give
different realisations: the check is statistical, against the seed-to-seed scatter.

What is compared, per seed, at Q (direct DEM) and at Q derived from Q0 (the Q0 packing scaled,
its network scaled, Pc / s: `granpore.sweep._derive_by_similarity`, what the sweep uses):
  porosity (nominal, void), coordination, mean overlap ratio, alpha, n, S_max, S_r per process,
  and the curve distance max |S_a(Pc) - S_b(Pc)| over a common Pc grid: derived vs direct at the
  same seed, against direct vs direct between different seeds (the realisation scatter).
Also: the network rebuilt from scratch on the scaled packing, and its curves, against the scaled
network (exactness of the derivation in floating point), and alpha(Q)/alpha(Q0) against s.
And the consequence for the paper's alpha ~ Q^(1/3) law: f(Q)/Q^(1/3) over Q = 5-40.

Outputs (--out, default results/similarity): per_seed.csv, summary.csv/.md, curve_distances.csv,
fq_law.csv, similarity.png, run_metadata.json.
"""

from __future__ import annotations

import argparse
import itertools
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

from granpore.compare import curve_distance, event_difference  # noqa: E402
from granpore.outputs import atomic_path, write_json  # noqa: E402
from granpore.periodic import minimum_image  # noqa: E402
from granpore.psd import swelling_factor  # noqa: E402
from granpore.scene import Scene, load_scene  # noqa: E402

IMB, DR = "primary_imbibition", "main_drainage"
PROCS = (IMB, DR)
DPI = 110


# --------------------------------------------------------------------------- f(Q) law
def fq_over_cuberoot(q, rho_s: float = 1600.0, rho_w: float = 1000.0):
    """f(Q) / Q^(1/3) = ((rho_s/rho_w) - (rho_s/rho_w - 1)/Q)^(1/3): -> (rho_s/rho_w)^(1/3) =
    1.1696 for large Q."""
    q = np.asarray(q, float)
    return (1.0 + rho_s / rho_w * (q - 1.0)) ** (1.0 / 3.0) / q ** (1.0 / 3.0)


def fq_law_table(qs=(5.0, 10.0, 20.0, 30.0, 40.0)) -> tuple[list[dict], dict]:
    """f(Q)/Q^(1/3) at the sweep's Q, its spread over [5, 40], and the power law Q^c that fits
    f(Q) best (log-log least squares) at the sweep's Q and on a fine grid."""
    rows = [{"Q": q, "f_Q": swelling_factor(q), "f_over_Q13": float(fq_over_cuberoot(q)),
             "rel_to_Q20": float(fq_over_cuberoot(q) / fq_over_cuberoot(20.0))} for q in qs]
    grid = np.linspace(5.0, 40.0, 701)
    r = fq_over_cuberoot(grid)
    qa = np.asarray(qs, float)
    c_pts = np.polyfit(np.log(qa), np.log([swelling_factor(q) for q in qa]), 1)[0]
    c_grid = np.polyfit(np.log(grid), np.log([swelling_factor(q) for q in grid]), 1)[0]
    summary = {"f_over_Q13_min": float(r.min()), "f_over_Q13_max": float(r.max()),
               "f_over_Q13_mean": float(r.mean()),
               "max_over_min_minus_1": float(r.max() / r.min() - 1.0),
               "max_rel_dev_from_mean": float(np.max(np.abs(r / r.mean() - 1.0))),
               "best_exponent_sweep_Q": float(c_pts), "best_exponent_5_40": float(c_grid),
               "exponent_between_5_and_40": float(math.log(swelling_factor(40.0)
                                                            / swelling_factor(5.0))
                                                  / math.log(8.0))}
    return rows, summary


# --------------------------------------------------------------------------- comparisons
def network_difference(a, b, s: float = 1.0) -> dict:
    """Largest relative differences between network b and network a scaled by s (same
    topology required)."""
    same = (a.pore_spheres.shape == b.pore_spheres.shape
            and np.array_equal(a.pore_spheres, b.pore_spheres)
            and np.array_equal(a.throat_pores, b.throat_pores))
    out = {"same_topology": bool(same)}
    if not same:
        return out

    def rel(x, y, p):
        scale = max(float(np.max(np.abs(x))) * s**p, 1e-300)
        return float(np.max(np.abs(x * s**p - y)) / scale) if x.size else 0.0

    out["throat_radius"] = rel(a.throat_radius, b.throat_radius, 1)
    out["pore_radius"] = rel(a.pore_radius, b.pore_radius, 1) if a.pore_radius is not None \
        else None
    out["pore_volume"] = rel(a.pore_volume, b.pore_volume, 3)
    return out


def scene_for(base: Scene, q: float, seed: int, n: int | None, phi: float,
              pressure: float, tol: float | None) -> Scene:
    ch = {"material.absorption_ratio": float(q), "seed": int(seed), "packing.porosity": phi,
          "packing.pressure": pressure, "invasion.processes": list(PROCS),
          "name": f"similarity_phi{phi:.2f}_q{q:g}_seed{seed}"}
    if n is not None:
        ch["packing.n_particles"] = int(n)
    if tol is not None:
        ch["packing.porosity_tolerance"] = tol
    return base.replace(**ch)


def scene_row(label: str, seed: int, res) -> dict:
    pk = res.packing
    from granpore.packing.contacts import contacts, coordination_number, overlap_ratios

    c = contacts(pk)
    ov = overlap_ratios(pk, c)
    d = {"case": label, "seed": seed, "porosity_nominal": pk.nominal_porosity,
         "porosity_void": pk.void_porosity(), "coordination": coordination_number(pk, c),
         "mean_overlap_ratio": ov.get("mean_overlap_ratio"), "box_side": float(pk.lengths[0]),
         "mean_radius": float(pk.radii.mean())}
    for proc, tag in ((IMB, "imb"), (DR, "dr")):
        f = res.fits.get(proc)
        d[f"alpha_{tag}"] = f.alpha if f else np.nan
        d[f"n_{tag}"] = f.n if f else np.nan
        d[f"r2_{tag}"] = f.r2 if f else np.nan
    d["s_max"] = res.curves[IMB].s_max
    d["s_r"] = res.curves[DR].s_r
    return d


def derive(ref, s: float):
    """The scene at Q from its reference at Q0, in memory, as the sweep does it: packing and
    network scaled by s, every Pc (curve points, unit thresholds) divided by s."""
    import dataclasses

    from granpore.pipeline import SceneResult, fit_curves
    from granpore.sweep import scale_network

    pk = ref.packing.scaled(s)
    net = scale_network(ref.network, s)
    curves = {p: dataclasses.replace(c.rescaled(c.gamma / s), gamma=c.gamma)
              for p, c in ref.curves.items()}
    res = SceneResult(ref.scene, pk, net, curves)
    res.fits = fit_curves(ref.scene, curves)
    return res


def rebuilt(ref, s: float, scene: Scene):
    """Network and curves computed from scratch on the scaled reference packing."""
    from granpore.invasion import run_processes
    from granpore.network.build import build_network
    from granpore.pipeline import convention

    pk = ref.packing.scaled(s)
    net = build_network(pk, pore_radius=True,
                        saturation_region=scene.network["saturation_region"])
    curves = run_processes(net, list(PROCS),
                           gamma=scene.invasion["surface_tension"], preset=convention(scene),
                           protocol=scene.invasion["protocol"],
                           pc_steps=scene.invasion["pc_steps"])
    return net, curves


NOTES = {
    "porosity_nominal": "controlled: each DEM run stops within +-tol of the target; compared "
                        "with tol",
    "porosity_void": "follows the nominal porosity reached",
    "mean_overlap_ratio": "follows the porosity reached (denser: larger overlaps)",
}


def summarise(per_seed, s: float, tol: float):
    """Direct-at-Q vs derived-from-Q0: means, sds over seeds, difference and its z-score
    (the nominal porosity, a controlled quantity, is compared with the tolerance instead)."""
    import pandas as pd

    rows = []
    qty = ["porosity_nominal", "porosity_void", "coordination", "mean_overlap_ratio",
           "alpha_imb", "n_imb", "s_max", "alpha_dr", "n_dr", "s_r"]
    d = per_seed[per_seed.case == "direct_Q"].set_index("seed")
    v = per_seed[per_seed.case == "derived_from_Q0"].set_index("seed")
    seeds = sorted(set(d.index) & set(v.index))
    d, v = d.loc[seeds], v.loc[seeds]
    n = len(seeds)
    for k in qty:
        a, b = d[k].to_numpy(float), v[k].to_numpy(float)
        diff = b - a
        # unpaired: the two are independent realisations (different DEM runs)
        se = math.sqrt((a.std(ddof=1) ** 2 + b.std(ddof=1) ** 2) / n) if n > 1 else float("nan")
        mdiff = float(diff.mean())
        rows.append({"quantity": k, "direct_mean": float(a.mean()),
                     "direct_sd": float(a.std(ddof=1)) if n > 1 else np.nan,
                     "derived_mean": float(b.mean()),
                     "derived_sd": float(b.std(ddof=1)) if n > 1 else np.nan,
                     "mean_difference": mdiff,
                     "relative_difference": mdiff / float(a.mean()) if a.mean() else np.nan,
                     "se_of_difference": se,
                     "z": mdiff / se if se and np.isfinite(se) and se > 0 else np.nan,
                     "within_scatter": (bool(abs(mdiff) <= tol) if k == "porosity_nominal"
                                        else bool(abs(mdiff) <= 2 * se) if np.isfinite(se)
                                        else None),
                     "seeds": n, "note": NOTES.get(k, "")})
    q0 = per_seed[per_seed.case == "direct_Q0"].set_index("seed").loc[seeds]
    for tag in ("imb", "dr"):
        ratio = d[f"alpha_{tag}"].to_numpy(float) / q0[f"alpha_{tag}"].to_numpy(float)
        rows.append({"quantity": f"alpha_{tag}(Q)/alpha_{tag}(Q0), direct runs",
                     "direct_mean": float(ratio.mean()),
                     "direct_sd": float(ratio.std(ddof=1)) if n > 1 else np.nan,
                     "derived_mean": s, "derived_sd": 0.0,
                     "mean_difference": s - float(ratio.mean()),
                     "relative_difference": (s - float(ratio.mean())) / s,
                     "se_of_difference": float(ratio.std(ddof=1) / math.sqrt(n))
                     if n > 1 else np.nan,
                     "z": (s - ratio.mean()) / (ratio.std(ddof=1) / math.sqrt(n))
                     if n > 1 and ratio.std(ddof=1) > 0 else np.nan,
                     "within_scatter": bool(abs(s - ratio.mean()) <= 2 * ratio.std(ddof=1)
                                            / math.sqrt(n)) if n > 1 else None,
                     "seeds": n, "note": "the Pc scale factor 1/s"})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- driver
def run(out: Path, quick: bool, seeds: list[int], phi: float, q0: float, q: float,
        cache_dir: Path) -> dict:
    import pandas as pd

    from granpore.cache import StageCache
    from granpore.pipeline import run_scene
    from granpore.sweep import load_sweep

    sw = load_sweep(ROOT / "data" / "sweeps" / "agm_sweep.toml")
    sched = {float(s.packing["porosity"]): float(s.packing["pressure"]) for s in sw.scenes}
    if phi not in sched:
        raise SystemExit(f"--phi: {phi} is not a porosity of agm_sweep.toml "
                         f"({sorted(sched)}): its pressure is taken from the schedule there")
    base = load_scene(ROOT / "data" / "scenes" / "agm_phi030_q20.toml")
    n, tol = (300, 0.01) if quick else (None, None)
    s = swelling_factor(q) / swelling_factor(q0)
    cache = StageCache(cache_dir)
    rows, dist_rows, exact_rows = [], [], []
    curves_direct, curves_derived, curves_q0 = {}, {}, {}
    t_dem = {q0: [], q: []}
    t0 = time.perf_counter()
    for seed in seeds:
        res = {}
        for qq in (q0, q):
            sc = scene_for(base, qq, seed, n, phi, sched[phi], tol)
            t = time.perf_counter()
            res[qq] = run_scene(sc, None, cache=cache, figure=False)
            t_dem[qq].append(res[qq].timings.get("packing_s", time.perf_counter() - t))
            print(f"seed {seed} Q {qq:g}: porosity {res[qq].packing.nominal_porosity:.4f}, "
                  f"alpha_imb {res[qq].fits[IMB].alpha:.4g}, packing "
                  f"{'cached' if res[qq].cached.get('packing') else 'DEM'} "
                  f"{res[qq].timings['packing_s']:.1f} s", flush=True)
        der = derive(res[q0], s)
        rows += [scene_row("direct_Q0", seed, res[q0]), scene_row("direct_Q", seed, res[q]),
                 scene_row("derived_from_Q0", seed, der)]
        curves_direct[seed], curves_derived[seed], curves_q0[seed] = \
            res[q].curves, der.curves, res[q0].curves
        # exactness of the derivation: rebuild the network on the scaled packing
        net_b, cur_b = rebuilt(res[q0], s, res[q].scene)
        nd = network_difference(res[q0].network, net_b, s)
        e = {"seed": seed, **{f"network_{k}": v for k, v in nd.items()}}
        for proc in PROCS:
            for k, v in event_difference(cur_b[proc], der.curves[proc]).items():
                e[f"{proc.split('_')[1]}_{k}"] = v
        # same-seed trajectory: is the direct packing the scaled reference packing?
        pa, pb = res[q0].packing.scaled(s), res[q].packing
        dx = minimum_image(pb.positions - pa.positions, pb.lengths, pb.periodic)
        e["same_seed_max_shift_over_mean_radius"] = float(np.max(np.linalg.norm(dx, axis=1))
                                                          / pb.radii.mean())
        e["same_seed_box_ratio_over_s"] = float(pb.lengths[0] / pa.lengths[0])
        exact_rows.append(e)
    for proc in PROCS:
        for seed in seeds:
            dist_rows.append({"process": proc, "pair": "derived vs direct, same seed",
                              "seed_a": seed, "seed_b": seed,
                              "max_dS": curve_distance(curves_derived[seed][proc],
                                                       curves_direct[seed][proc])})
        for a, b in itertools.combinations(seeds, 2):
            dist_rows.append({"process": proc, "pair": "direct vs direct, two seeds",
                              "seed_a": a, "seed_b": b,
                              "max_dS": curve_distance(curves_direct[a][proc],
                                                       curves_direct[b][proc])})
            dist_rows.append({"process": proc, "pair": "derived vs direct, two seeds",
                              "seed_a": a, "seed_b": b,
                              "max_dS": curve_distance(curves_derived[a][proc],
                                                       curves_direct[b][proc])})
    wall = time.perf_counter() - t0
    per_seed = pd.DataFrame(rows)
    dist = pd.DataFrame(dist_rows)
    exact = pd.DataFrame(exact_rows)
    tol_used = tol if tol is not None else float(base.packing["porosity_tolerance"])
    summ = summarise(per_seed, s, tol_used)
    fq_rows, fq_sum = fq_law_table()
    with atomic_path(out / "per_seed.csv") as tmp:
        per_seed.to_csv(tmp, index=False, float_format="%.12g")
    with atomic_path(out / "summary.csv") as tmp:
        summ.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out / "curve_distances.csv") as tmp:
        dist.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out / "exactness.csv") as tmp:
        exact.to_csv(tmp, index=False, float_format="%.6g")
    with atomic_path(out / "fq_law.csv") as tmp:
        pd.DataFrame(fq_rows).to_csv(tmp, index=False, float_format="%.6g")
    dsum = dist.groupby(["process", "pair"]).max_dS.agg(["mean", "std", "max", "count"])
    write_summary_md(out / "summary.md", summ, dsum, exact, fq_rows, fq_sum, phi, q0, q, s,
                     seeds, n or base.packing["n_particles"], sched[phi])
    plot(out / "similarity.png", curves_q0, curves_direct, curves_derived, per_seed, dist,
         phi, q0, q, s)
    return {"wall_s": wall, "dem_s_mean": {str(k): float(np.mean(v)) for k, v in t_dem.items()},
            "length_scale_s": s, "fq_law": fq_sum, "seeds": seeds,
            "n_particles": n or base.packing["n_particles"], "phi": phi, "pressure": sched[phi],
            "q0": q0, "q": q,
            "curve_distance_means": {f"{p} | {k}": float(v) for (p, k), v in
                                     dsum["mean"].items()}}


def write_summary_md(path, summ, dsum, exact, fq_rows, fq_sum, phi, q0, q, s, seeds, n, p):
    def md(df):
        cols = list(df.columns)
        lines = ["| " + " | ".join(map(str, cols)) + " |", "|" + "---|" * len(cols)]
        for _, r in df.iterrows():
            lines.append("| " + " | ".join(
                f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
        return "\n".join(lines)

    txt = [f"# Similarity in Q: phi = {phi}, Q0 = {q0:g} -> Q = {q:g}, {len(seeds)} seeds, "
           f"N = {n}, P = {p:g} Pa\n",
           f"Length scale s = f(Q)/f(Q0) = {s:.6f}; Pc of the derived scene = Pc(Q0) / s.\n",
           "## Direct DEM at Q vs derived from Q0 (mean over seeds; z = difference / its "
           "standard error; |z| <= 2: within the realisation scatter)\n",
           md(summ), "",
           "## Curve distances max |S_a(Pc) - S_b(Pc)|\n", md(dsum.reset_index()), "",
           "## Exactness of the derivation (network rebuilt on the scaled packing vs the "
           "scaled network; same-seed direct packing vs scaled reference)\n", md(exact), "",
           "## f(Q) / Q^(1/3) (the paper's alpha ~ Q^(1/3) law)\n",
           md(__import__("pandas").DataFrame(fq_rows)), "",
           "Over Q = 5-40: f(Q)/Q^(1/3) from {:.4f} to {:.4f} (max/min - 1 = {:.2%}; max "
           "deviation from its mean {:.2%}); the best power law through f(Q) on [5, 40] has "
           "exponent {:.4f} (at the sweep's Q: {:.4f}; between Q = 5 and 40: {:.4f}).".format(
               fq_sum["f_over_Q13_min"], fq_sum["f_over_Q13_max"],
               fq_sum["max_over_min_minus_1"], fq_sum["max_rel_dev_from_mean"],
               fq_sum["best_exponent_5_40"], fq_sum["best_exponent_sweep_Q"],
               fq_sum["exponent_between_5_and_40"]), ""]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(txt))


def plot(path, curves_q0, curves_direct, curves_derived, per_seed, dist, phi, q0, q, s):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axs = plt.subplots(1, 3, figsize=(14, 4.4))
    ax = axs[0]
    cols = {IMB: "#2471a3", DR: "#e67e22"}
    for i, seed in enumerate(sorted(curves_direct)):
        for proc in PROCS:
            for cur, ls, lab, alpha in ((curves_q0, ":", f"direct Q = {q0:g}", 0.5),
                                        (curves_direct, "-", f"direct Q = {q:g}", 0.9),
                                        (curves_derived, "--", f"Q = {q0:g} scaled (x{s:.3f})",
                                         0.9)):
                c = cur[seed][proc]
                ok = c.pc > 0
                ax.step(c.saturation[ok], c.pc[ok], where="post", ls=ls, color=cols[proc],
                        lw=0.9, alpha=alpha,
                        label=f"{lab}, {proc.split('_')[1]}" if i == 0 else None)
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    ax.set_xlabel("water saturation S")
    ax.set_ylabel("$P_c$ [Pa]")
    ax.set_title(f"φ = {phi}: all seeds", fontsize=9)
    ax.legend(fontsize=6)
    ax.grid(True, which="both", alpha=0.3)
    ax = axs[1]
    d = per_seed[per_seed.case == "direct_Q"].set_index("seed")
    v = per_seed[per_seed.case == "derived_from_Q0"].set_index("seed")
    for k, mk, lab in (("alpha_imb", "o", "α imbibition"), ("alpha_dr", "s", "α drainage")):
        ax.plot(d[k] * 1e3, v.loc[d.index, k] * 1e3, mk, label=lab)
    both = per_seed[per_seed.case != "direct_Q0"][["alpha_imb", "alpha_dr"]]
    lo, hi = float(both.min().min()) * 1e3 * 0.97, float(both.max().max()) * 1e3 * 1.03
    ax.plot([lo, hi], [lo, hi], "k-", lw=0.8)
    ax.set_xlabel(f"α, direct DEM at Q = {q:g} [1/kPa]")
    ax.set_ylabel(f"α, derived from Q = {q0:g} [1/kPa]")
    ax.set_title("per seed (1:1 line)", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(True, alpha=0.3)
    ax = axs[2]
    pairs = ["derived vs direct, same seed", "derived vs direct, two seeds",
             "direct vs direct, two seeds"]
    for j, proc in enumerate(PROCS):
        for i, pr in enumerate(pairs):
            x = dist[(dist.process == proc) & (dist.pair == pr)].max_dS
            pos = i + 4 * j
            ax.plot(np.full(len(x), pos), x, "o", color=cols[proc], alpha=0.6, ms=4)
            if len(x):
                ax.plot([pos - 0.3, pos + 0.3], [x.mean()] * 2, "k-")
    ax.set_xticks([i + 4 * j for j in range(2) for i in range(3)])
    short = ["derived/direct\nsame seed", "derived/direct\n2 seeds", "direct/direct\n2 seeds"]
    ax.set_xticklabels(short * 2, fontsize=6, rotation=30)
    ax.set_ylabel("max |ΔS| over Pc")
    ax.set_title("curve distances (left: imbibition, right: drainage)", fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Similarity in Q: packing at Q = {q:g} vs the Q = {q0:g} packing scaled by "
                 f"f(Q)/f(Q0) = {s:.3f}")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="300 spheres, 2 seeds (CI)")
    ap.add_argument("--out", type=Path, default=None,
                    help="default results/similarity (--quick: runs/similarity_quick)")
    ap.add_argument("--seeds", type=int, default=None, help="number of seeds (6; quick 2)")
    ap.add_argument("--phi", type=float, default=0.30)
    ap.add_argument("--q0", type=float, default=5.0)
    ap.add_argument("--q", type=float, default=40.0)
    ap.add_argument("--cache", type=Path, default=None,
                    help="stage cache (default runs/similarity_cache)")
    a = ap.parse_args(argv)
    out = a.out or ROOT / ("runs/similarity_quick" if a.quick else "results/similarity")
    out.mkdir(parents=True, exist_ok=True)
    seeds = list(range(1, 1 + (a.seeds or (2 if a.quick else 6))))
    cache = a.cache or ROOT / "runs" / ("similarity_quick_cache" if a.quick
                                        else "similarity_cache")
    t0 = time.perf_counter()
    info = run(out, a.quick, seeds, a.phi, a.q0, a.q, cache)
    info.update({"command": " ".join(["similarity_check.py"] + (argv or sys.argv[1:])),
                 "total_wall_s": time.perf_counter() - t0, "python": platform.python_version(),
                 "cpus": os.cpu_count(), "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
                 "quick": a.quick})
    write_json(out / "run_metadata.json", info)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
