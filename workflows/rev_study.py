"""REV study for Hostun sand (Sweijen et al. 2016, Sect. 4.1, Figs. 3 and 4).

    python workflows/rev_study.py                       # N = 1000 ... 32000, both boundaries
    python workflows/rev_study.py --sizes 1000,4000,32000 --boundaries periodic
    python workflows/rev_study.py --quick               # CI size

Packings of N spheres (Hostun PSD, porosity 0.39, E = 1e9 Pa at 10 kPa, the scene of
hostun_validation.py), periodic and in the paper's walled box side by side; 6 realisations
(seeds) at the sizes of --multi (1000 and 4000, as the paper's Fig. 4), one elsewhere.
Primary drainage and main imbibition (exact event curves) under both presets, Van Genuchten
fits. The saturation spread at fixed Pc (realisation sd) and the bias against the largest N
(Yuan et al. 2016 report > 20,000 spheres for a bias below 0.02) are measured at two Pc: where
the largest-N mean drainage curve crosses S = 0.5, and where its mean imbibition curve crosses
the middle of its S range. A walled box whose target porosity is below what friction 0 gives
is packed at that porosity + 0.003 (recorded; small boxes loosen near the walls).

Writes to --out: rev_table.{csv,md} (per boundary, N, preset), rev_fits.csv (every
realisation), rev_packings.csv, rev_convergence.csv, rev_mean_curves.csv, report.md,
run.json (metadata, wall time per size), rev_fig3.png (curves per N), rev_fig4.png
(realisations at the --multi sizes), rev_convergence.png (S at fixed Pc and bias vs N).
The packings and networks are shared with hostun_validation.py through the stage cache
(--cache, default <out>/../.granpore_cache).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
from _common import (
    Timer,
    base_parser,
    cost_summary,
    fmt_pm,
    mean_curve,
    mean_curves_frame,
    mean_sd,
    output_dir,
    packing_and_network,
    pc_grid,
    pyplot,
    run_info,
    save_figure,
    stage_cache,
    write_csv,
    write_markdown,
    write_metadata,
    write_table,
)
from hostun_validation import (
    E_MAIN,
    EXPERIMENT,
    PRESETS,
    PROCS,
    box_facts,
    curve_params,
    hostun_scene,
    run_curves,
    vg,
)

SIZES = (1000, 2000, 3000, 4000, 5000, 8000, 16000, 32000)
MULTI = (1000, 4000)
BIAS_LIMIT = 0.02   # Yuan et al. (2016): saturation bias below 0.02 needs > 20,000 spheres


def crossing(curves, target_fn) -> float:
    """Pc [Pa] where the mean curve of `curves` crosses the saturation target_fn(mean S)."""
    lv, m, _ = mean_curve(curves, pc_grid(curves, 400))
    target = target_fn(m)
    k = np.flatnonzero((m - target) <= 0)   # drainage: S falls with rising Pc (grid ascends)
    if curves[0].direction == "imbibition":
        k = np.flatnonzero((m - target) >= 0)   # imbibition: S rises as Pc falls
    return float(lv[k[0]]) if k.size else float("nan")


# the saturation whose crossing defines each process's fixed Pc (from the mean curve m)
TARGETS = {"primary_drainage": lambda m: 0.5,
           "main_imbibition": lambda m: 0.5 * (m.min() + m.max())}
SHORT = {"primary_drainage": "dr", "main_imbibition": "imb"}


def reference_pcs(results, boundary, preset, n_ref) -> dict:
    """The fixed Pc of the spread/bias measure per process, from the largest N."""
    return {proc: crossing([c[proc] for c in results[(boundary, n_ref, preset)]], fn)
            for proc, fn in TARGETS.items()}


def rev_table(results, fits, pks, conv: pd.DataFrame) -> pd.DataFrame:
    """Per (boundary, N, preset): fits (mean ± sd), S at the fixed Pc with its bias (from
    `convergence_frame`), each realisation's own crossing Pc, DEM time."""
    rows = []
    for (bnd, n, preset), g in conv.groupby(["boundary", "N", "preset"], sort=False):
        f = fits[(fits.boundary == bnd) & (fits.n == n) & (fits.preset == preset)]
        pk = pks[(pks.boundary == bnd) & (pks.n == n)]
        row = {"boundary": bnd, "N": n, "preset": preset, "realisations": len(f),
               "porosity": round(float(pk.porosity_nominal.mean()), 4),
               "box/d_max": round(float(pk.box_over_dmax.mean()), 2),
               "internal units": int(pk.internal_units.mean())}
        for q in ("alpha_dr", "n_dr", "alpha_imb", "n_imb", "s_r", "s_max"):
            row[q] = fmt_pm(*mean_sd(f[q].dropna()))
        for proc, short in SHORT.items():
            c = g[g.process == proc].iloc[0]
            row[f"Pc_{short} [Pa]"] = round(c.pc)
            row[f"S_{short} at Pc_{short}"] = fmt_pm(float(c.s_mean), float(c.s_sd))
            row[f"bias_{short}"] = round(float(c.bias), 4)
        for proc, short in SHORT.items():
            pcs = [crossing([c[proc]], TARGETS[proc]) for c in results[(bnd, n, preset)]]
            row[f"Pc50_{short} [Pa]"] = fmt_pm(*mean_sd(pcs))
        row["DEM s (mean)"] = round(float(pk.dem_wall_s.mean()), 1)
        rows.append(row)
    return pd.DataFrame(rows)


def convergence_frame(results, boundaries, sizes) -> pd.DataFrame:
    """Numeric S at the two fixed Pc per (boundary, N, preset): mean, sd, bias."""
    rows = []
    for bnd in boundaries:
        have = [n for n in sizes if (bnd, n, PRESETS[0]) in results]
        if not have:
            continue
        n_ref = max(have)
        for preset in PRESETS:
            ref = reference_pcs(results, bnd, preset, n_ref)
            for proc, pc in ref.items():
                s_ref = mean_curve([c[proc] for c in results[(bnd, n_ref, preset)]],
                                   [pc])[1][0]
                for n in have:
                    cs = [c[proc] for c in results[(bnd, n, preset)]]
                    _, m, sd = mean_curve(cs, [pc])
                    rows.append({"boundary": bnd, "preset": preset, "process": proc, "N": n,
                                 "pc": pc, "s_mean": float(m[0]), "s_sd": float(sd[0]),
                                 "realisations": len(cs), "bias": float(m[0] - s_ref),
                                 "n_ref": n_ref})
    return pd.DataFrame(rows)


# ----------------------------------------------------------------------------- figures
def _curve(ax, c, **kw):
    ok = np.isfinite(c.pc) & (c.pc > 0)
    ax.step(c.saturation[ok], c.pc[ok], where="post", **kw)
    return float(c.pc[ok].max()) if ok.any() else 0.0


def _axes_style(ax, hi, title):
    p = np.geomspace(30.0, 4000.0, 200)
    ax.plot(vg(p, EXPERIMENT["alpha_dr"], EXPERIMENT["n_dr"], EXPERIMENT["s_r"], 1.0), p,
            ":", color="k", lw=1.2, label="Lins & Schanz 2005 (paper's fit)")
    ax.plot(vg(p, EXPERIMENT["alpha_imb"], EXPERIMENT["n_imb"], EXPERIMENT["s_r"],
               EXPERIMENT["s_max"]), p, ":", color="k", lw=1.2)
    ax.set_yscale("log")
    ax.set_xlim(0, 1)
    ax.set_ylim(200, max(hi, 1e3) * 1.6)
    ax.set_xlabel("water saturation S [-]")
    ax.set_ylabel("capillary pressure $P_c$ [Pa]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, which="both", alpha=0.25)


def plot_fig3(results, boundaries, sizes, preset, path) -> Path:
    """Paper Fig. 3: the curves per N (first realisation), one panel per boundary."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(boundaries), figsize=(5.2 * len(boundaries), 4.3),
                             squeeze=False)
    cmap = plt.get_cmap("viridis")
    for j, bnd in enumerate(boundaries):
        ax = axes[0, j]
        have = [n for n in sizes if (bnd, n, preset) in results]
        hi = 0.0
        for k, n in enumerate(have):
            col = cmap(k / max(len(have) - 1, 1))
            cs = results[(bnd, n, preset)][0]
            for proc in PROCS:
                hi = max(hi, _curve(ax, cs[proc], color=col, lw=1.1,
                                    label=f"N = {n}" if proc == PROCS[0] else None))
        _axes_style(ax, hi, f"{bnd}, preset '{preset}': one realisation per N")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_fig4(results, boundaries, multi, preset, path) -> Path:
    """Paper Fig. 4: realisations (thin) and their mean (thick) at the --multi sizes."""
    plt = pyplot()
    fig, axes = plt.subplots(len(multi), len(boundaries),
                             figsize=(5.2 * len(boundaries), 4.0 * len(multi)), squeeze=False)
    for i, n in enumerate(multi):
        for j, bnd in enumerate(boundaries):
            ax = axes[i, j]
            runs = results.get((bnd, n, preset), [])
            hi = 0.0
            for proc, col in zip(PROCS, ("#c0392b", "#2471a3"), strict=True):
                curves = [c[proc] for c in runs]
                for c in curves:
                    hi = max(hi, _curve(ax, c, color=col, lw=0.5, alpha=0.6))
                if curves:
                    lv, m, _ = mean_curve(curves, pc_grid(curves))
                    ax.plot(m, lv, color=col, lw=2.2,
                            label=f"{proc.replace('_', ' ')}: mean of {len(curves)}")
            _axes_style(ax, hi, f"N = {n}, {bnd}, preset '{preset}'")
            ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_convergence(conv: pd.DataFrame, path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.0))
    for (bnd, preset, proc), g in conv.groupby(["boundary", "preset", "process"]):
        g = g.sort_values("N")
        ls = "-" if bnd == "periodic" else "--"
        mk = "o" if proc == "primary_drainage" else "s"
        lab = f"{bnd}, {preset}, {proc.split('_')[1]}"
        axes[0].errorbar(g.N, g.s_mean, yerr=g.s_sd, ls=ls, marker=mk, ms=4, capsize=2,
                         label=lab)
        h = g[g.N < g.n_ref]
        axes[1].plot(h.N, np.abs(h.bias), ls=ls, marker=mk, ms=4, label=lab)
        m = g[g.realisations > 1]
        axes[1].plot(m.N, m.s_sd, ls="none", marker="x", ms=6, color="k")
    axes[0].set_xscale("log")
    axes[0].set_xlabel("number of spheres N")
    axes[0].set_ylabel("S at the fixed Pc (mean ± sd)")
    axes[0].set_title("saturation at fixed Pc vs N", fontsize=10)
    axes[1].axhline(BIAS_LIMIT, color="k", ls=":", lw=1, label="0.02 (Yuan et al. 2016)")
    axes[1].set_xscale("log")
    axes[1].set_yscale("log")
    axes[1].set_xlabel("number of spheres N")
    axes[1].set_ylabel("|S(N) − S(N_max)| at fixed Pc; × = realisation sd")
    axes[1].set_title("bias against the largest N", fontsize=10)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=6)
    fig.tight_layout()
    return save_figure(fig, path)


# ----------------------------------------------------------------------------- main
def _ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x.strip()]


def main(argv=None) -> int:
    p = base_parser(__doc__.split("\n\n")[0], "results/rev")
    p.add_argument("--sizes", default=None,
                   help=f"comma-separated N (default {','.join(map(str, SIZES))}; --quick "
                        "150,300)")
    p.add_argument("--multi", default=None, help="sizes with several realisations "
                   "(default 1000,4000; --quick 150,300)")
    p.add_argument("--realisations", type=int, default=None, help="at the --multi sizes "
                   "(default 6; --quick 2)")
    p.add_argument("--boundaries", default="periodic,walls")
    p.add_argument("--modulus", type=float, default=None,
                   help=f"Young's modulus [Pa] (default {E_MAIN:.0e}; --quick 1e8)")
    p.add_argument("--walls-porosity", type=float, default=None,
                   help="target of the walled boxes (default 0.39; --quick 0.44)")
    a = p.parse_args(argv)
    quick = a.quick
    sizes = _ints(a.sizes) if a.sizes else ([150, 300] if quick else list(SIZES))
    multi = _ints(a.multi) if a.multi else ([150, 300] if quick else list(MULTI))
    nreal = a.realisations or (2 if quick else 6)
    e = a.modulus or (1e8 if quick else E_MAIN)
    walls_phi = a.walls_porosity or (0.44 if quick else 0.39)
    boundaries = [b for b in a.boundaries.split(",") if b]
    out = output_dir(a.out)
    cache = stage_cache(out, a.cache)
    timer = Timer()
    print(f"REV study: sizes {sizes}, {nreal} realisations at {multi}, boundaries "
          f"{boundaries}, E = {e:.0e} Pa; cache {cache.root}", flush=True)

    results: dict = {}       # (boundary, N, preset) -> [curves dict per seed]
    from granpore.packing.lammps_driver import DEMError

    fit_rows, pk_rows, failed = [], [], []
    for bnd in boundaries:
        for n in sizes:
            seeds = list(range(1, (nreal if n in multi else 1) + 1))
            for seed in seeds:
                sc = hostun_scene(n, seed, e, bnd,
                                  porosity=walls_phi if bnd == "walls" else 0.39)
                with timer(f"packing+network {bnd} N={n}"):
                    try:
                        sc, pk, net, info = packing_and_network(sc, cache)
                    except DEMError as exc:      # recorded; the other sizes go on
                        print(f"  {bnd} N={n} seed {seed}: FAILED: {exc}", flush=True)
                        failed.append({"boundary": bnd, "n": n, "seed": seed,
                                       "error": str(exc)})
                        continue
                md = pk.metadata
                pk_rows.append({"boundary": bnd, "n": n, "seed": seed,
                                "porosity_target": sc.packing["porosity"],
                                "porosity_nominal": md.get("porosity_nominal"),
                                "porosity_void": md.get("porosity_void"),
                                "mean_overlap_ratio": md.get("mean_overlap_ratio"),
                                "dem_steps": md.get("steps"), "dem_wall_s": md.get("wall_time_s"),
                                "units": net.n_pores,
                                "internal_units": int(net.pore_internal.sum()),
                                "throats": len(net.throat_pores),
                                "network_s": net.metadata.get("timings", {}).get("total"),
                                **box_facts(pk), "packing_cached": info["packing_cached"],
                                "retargeted": info["retargeted"]})
                print(f"  {bnd:8s} N={n:6d} seed {seed}: porosity "
                      f"{md.get('porosity_nominal'):.4f}, {net.n_pores} units, DEM "
                      f"{md.get('wall_time_s', 0):.0f} s"
                      f"{' (cached)' if info['packing_cached'] else ''}", flush=True)
                with timer(f"invasion+fits N={n}"):
                    for preset in PRESETS:
                        cs = run_curves(net, preset, "event")
                        results.setdefault((bnd, n, preset), []).append(cs)
                        fit_rows.append({"boundary": bnd, "n": n, "seed": seed,
                                         "preset": preset, **curve_params(cs)})
    fits = pd.DataFrame(fit_rows)
    pks = pd.DataFrame(pk_rows)
    write_csv(fits, out / "rev_fits.csv")
    write_csv(pks, out / "rev_packings.csv")
    with timer("report"):
        conv = convergence_frame(results, boundaries, sizes)
        tab = rev_table(results, fits, pks, conv)
        t_md = write_table(tab, out, "rev_table", "REV: fits, S at fixed Pc (mean ± sd over "
                           "realisations) and bias against the largest N; Pc_dr, Pc_imb: where "
                           "the largest-N mean curves cross S = 0.5 (drainage) and "
                           "mid-range (imbibition); Pc50: each realisation's own crossing "
                           "of those saturations")[2]
        write_csv(conv, out / "rev_convergence.csv")
        write_csv(mean_curves_frame(
            {(b, n, pr, proc): [c[proc] for c in cs]
             for (b, n, pr), cs in results.items() for proc in PROCS},
            ["boundary", "n", "preset", "process"], n=60), out / "rev_mean_curves.csv", "%.6g")
        figs = [plot_fig3(results, boundaries, sizes, "paper", out / "rev_fig3.png"),
                plot_fig4(results, boundaries, [n for n in multi if n in sizes], "paper",
                          out / "rev_fig4.png"),
                plot_convergence(conv, out / "rev_convergence.png")]
    dem_by_size = pks.groupby(["boundary", "n"]).dem_wall_s.mean().reset_index()
    meta = {"workflow": "rev_study", "quick": quick, "sizes": sizes, "multi": multi,
            "realisations": nreal, "boundaries": boundaries, "modulus": e,
            "walls_porosity_requested": walls_phi, "wall_time_s": timer.total(),
            **cost_summary(pks, timer),
            "section_wall_time_s": timer.times,
            "dem_wall_s_mean_by_size": dem_by_size.to_dict("records"),
            "figures": [f.name for f in figs], "failed": failed, "run": run_info()}
    write_metadata(out / "run.json", meta)
    report = "\n".join([
        "# REV study (Sweijen et al. 2016, Figs. 3-4)", "",
        f"Hostun sand, porosity 0.39, E = {e:.0e} Pa, sizes {sizes}; {nreal} realisations at "
        f"{multi}, one elsewhere. Event curves; presets {', '.join(PRESETS)}. Bias = mean S(N) "
        "- mean S(N_max) at the fixed Pc (N_max per boundary = the largest N run). Figures: "
        "rev_fig3.png, rev_fig4.png, rev_convergence.png.", "",
        t_md, "", rev_findings(conv, pks), "",
        *([("Failed packings: " + "; ".join(f"{f['boundary']} N={f['n']} seed {f['seed']}: "
                                              f"{f['error']}" for f in failed)), ""]
          if failed else []),
        f"Wall time from an empty cache (DEM + networks as recorded when they were made, plus "
        f"the rest of this run): ~{meta['uncached_wall_s_estimate']:.0f} s, of which DEM "
        f"{meta['dem_wall_s_sum']:.0f} s (2 cores shared with other jobs).",
        f"Wall time of this run: {timer.total():.0f} s; DEM wall time per packing (mean): "
        + ", ".join(f"{r['boundary']} N={r['n']}: {r['dem_wall_s']:.0f} s"
                    for r in meta["dem_wall_s_mean_by_size"]) + "."]) + "\n"
    write_markdown(out / "report.md", report)
    print(report)
    print(f"wrote {out} in {timer.total():.0f} s")
    return 0


def rev_findings(conv: pd.DataFrame, pks: pd.DataFrame) -> str:
    lines = []
    for (bnd, preset, proc), g in conv.groupby(["boundary", "preset", "process"]):
        g = g.sort_values("N")
        h = g[g.N < g.n_ref]
        bad = h.N[np.abs(h.bias) >= BIAS_LIMIT]
        ok = h[h.N > bad.max()] if len(bad) else h   # every larger N below the limit too
        spread = ", ".join(f"N={int(r.N)}: sd {r.s_sd:.3f}" for r in g.itertuples()
                           if r.realisations > 1)
        lines.append(f"- {bnd}, {preset}, {proc}: |bias| < {BIAS_LIMIT} for every N >= "
                     f"{int(ok.N.min()) if len(ok) else '—'} on (reference N = "
                     f"{int(g.n_ref.iloc[0])}); realisation spread {spread or '—'}.")
    rt = pks[pks.retargeted]
    if len(rt):
        lines.append("- Walled boxes packed above 0.39 (friction 0 could not reach it): "
                     + ", ".join(f"N={int(r.n)} seed {int(r.seed)}: {r.porosity_target:.4f}"
                                 for r in rt.itertuples()) + ".")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
