"""Cooperative imbibition: S_max, S_r, alpha and n per mechanism, unmerged and merged, against
the experiments.

    python workflows/cooperative_study.py --cache CACHE        # DEM for packings not cached
    python workflows/cooperative_study.py --cache CACHE --cached-only
    python workflows/cooperative_study.py --analyse-only       # tables and figure from rows.csv
    python workflows/cooperative_study.py --quick              # 300 spheres, minutes

Packings (through the stage cache; 4000 spheres each): Hostun sand at porosity 0.39 (the groups
of workflows/sweeps_study.py: periodic, 6 realisations, and walled, 2), AGM at phi = 0.20,
0.30, 0.40 (periodic, 1 realisation each: S_max against porosity) and a random pack of equal
spheres (glass beads, radius 0.5 mm, porosity 0.38, periodic, 3 realisations; DEM as Hostun's),
and the 1000-sphere walled Hostun packing of workflows/voxel_reference.py (the voxel pore-
morphology reference; its numbers are in results/voxel). Per network, the geometry of the
mechanisms is computed once (`granpore.invasion.cooperative_geometry`, advancing angle 0) and
reused by the merged network (`merge_pores`, overlap:1). Variants: mechanisms none / c / d /
all (b, c, d; b does not act at a zero contact angle), on the unit network and merged; and the
`grains` preset (MS-P drainage, merged overlap:1, all mechanisms), and at an advancing angle of
30 degrees the merged network without and with the grains preset (geometry recomputed at that
angle; (b) acts only there). Exact event curves: Hostun and beads primary drainage then main
imbibition, AGM primary imbibition. Van Genuchten alpha and n by
granpore.vangenuchten.fit_van_genuchten.

References compared with: Hostun, Table 1 of Sweijen et al. (2016) (the experiment of Lins &
Schanz 2005 as fitted there: S_r 0.11, S_max 0.98, alpha_dr 3.95e-4, n_dr 7.9, alpha_imb
8.76e-4 1/Pa, n_imb 3.8); beads, the residual air measured in bead packs after imbibition,
8-26 % (S_max 0.74-0.92).

Writes to --out (default results/cooperative): rows.csv, coop_table.{csv,md} (mean +- sd per
group and variant), coop_summary.{csv,md} (S_max per group and variant beside the measured
values), coop_hostun_curves.csv (mean Hostun curves per variant), coop_smax.png (S_max per
variant and group, with the bands), coop_hostun.png (Hostun mean curves per variant against the
experiment's fits), run.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
from _common import (
    base_parser,
    fmt_pm,
    mean_sd,
    output_dir,
    packing_and_network,
    pyplot,
    run_info,
    save_figure,
    stage_cache,
    write_csv,
    write_metadata,
    write_table,
)
from hostun_validation import EXPERIMENT, hostun_scene
from hostun_validation import fit as vg_fit
from sweeps_study import AGM_SCENE, agm_schedule, packing_cached

from granpore.compare import mean_curve, pc_grid
from granpore.invasion import cooperative_geometry, run_processes
from granpore.network.merge import merge_pores
from granpore.scene import load_scene
from granpore.vangenuchten import van_genuchten

E_MAIN = 1.0e9
BEAD_RADIUS = 0.5e-3
BEAD_POROSITY = 0.38
BEAD_AIR = (0.08, 0.26)        # measured residual air in bead packs (fraction of the void)
MECH = ("none", "c", "d", "all")
HOSTUN = ("primary_drainage", "main_imbibition")
VOXEL_GROUP = "Hostun 1000 walls (voxel packing)"
AGM = ("primary_imbibition",)


def bead_scene(seed: int, n: int = 4000, modulus: float = E_MAIN):
    """Equal spheres, radius 0.5 mm, porosity 0.38, periodic (Hostun's DEM settings)."""
    return hostun_scene(n, seed, modulus, "periodic", porosity=BEAD_POROSITY).replace(**{
        "material.psd.kind": "monodisperse", "material.psd.file": None,
        "material.psd.radius": BEAD_RADIUS})


def groups(quick: bool = False) -> list[dict]:
    """One entry per network: group, seed, chain, porosity, scene. quick: 300 soft spheres,
    one Hostun and one bead packing (minutes, for the workflow test)."""
    n, e = (300, 1e7) if quick else (4000, E_MAIN)
    hostun_periodic, hostun_walls, beads = (1, 0, 1) if quick else (6, 2, 3)
    phis = () if quick else (0.20, 0.30, 0.40)
    out = []
    for seed in range(1, hostun_periodic + 1):
        out.append({"group": "Hostun periodic", "seed": seed, "chain": HOSTUN, "phi": 0.39,
                    "scene": hostun_scene(n, seed, e, "periodic")})
    for seed in range(1, hostun_walls + 1):
        out.append({"group": "Hostun walls", "seed": seed, "chain": HOSTUN, "phi": 0.39,
                    "scene": hostun_scene(n, seed, e, "walls")})
    sched = agm_schedule() if phis else {}
    base = load_scene(AGM_SCENE)
    for phi in phis:
        sc = base.replace(**{"seed": 1, "packing.porosity": phi,
                             "packing.pressure": sched[phi], "packing.boundary": "periodic"})
        out.append({"group": f"AGM {phi:.2f} periodic", "seed": 1, "chain": AGM, "phi": phi,
                    "scene": sc})
    for seed in range(1, beads + 1):
        out.append({"group": "beads periodic", "seed": seed, "chain": HOSTUN,
                    "phi": BEAD_POROSITY, "scene": bead_scene(seed, n, e)})
    if not quick:   # the packing of workflows/voxel_reference.py (same scene and seed)
        out.append({"group": VOXEL_GROUP, "seed": 1, "chain": HOSTUN, "phi": 0.39,
                    "scene": load_scene("hostun_phi039").replace(
                        **{"packing.n_particles": 1000, "packing.boundary": "walls"})})
    return out


def fit(curve) -> tuple[float, float]:
    """(alpha, n) of the curve's Van Genuchten fit (NaN when it cannot be fitted)."""
    return vg_fit(curve)[:2]


THETA_A = 30.0                 # advancing angle of the contact-angle variants [deg]


def variants():
    """(name, merge, mechanisms, preset, advancing angle [deg])."""
    for merge in ("unit", "overlap:1"):
        for mech in MECH:
            yield f"{merge} {mech}", merge, mech, "paper", 0.0
    yield "grains", "overlap:1", "all", "grains", 0.0
    yield f"overlap:1 none θa {THETA_A:g}", "overlap:1", "none", "paper", THETA_A
    yield f"grains θa {THETA_A:g}", "overlap:1", "all", "grains", THETA_A


def measure(g: dict, pk, net, curves_out: dict) -> list[dict]:
    t = time.perf_counter()
    geo = cooperative_geometry(net, pk)
    t_geo = time.perf_counter() - t
    t = time.perf_counter()
    merged = merge_pores(net, "overlap:1", packing=pk)
    t_merge = time.perf_counter() - t
    geo_m = cooperative_geometry(merged, pk, unit_geometry=geo)
    geo_a = cooperative_geometry(merged, pk, advancing_angle_deg=THETA_A)
    t = time.perf_counter()
    run_processes(net, list(g["chain"]))
    t_base = time.perf_counter() - t
    rows = []
    for name, merge, mech, preset, theta in variants():
        m, gg = (net, geo) if merge == "unit" else (merged, geo_a if theta else geo_m)
        t = time.perf_counter()
        cs = run_processes(m, list(g["chain"]), preset=preset, cooperative=mech, geometry=gg,
                           advancing_angle_deg=theta)
        t_run = time.perf_counter() - t
        im = cs[[p for p in g["chain"] if p.endswith("imbibition")][0]]
        drs = [p for p in g["chain"] if p.endswith("drainage")]
        dr = cs[drs[0]] if drs else None
        a_im, n_im = fit(im)
        a_dr, n_dr = fit(dr) if dr is not None else (np.nan, np.nan)
        st = im.stats
        rows.append({"group": g["group"], "seed": g["seed"], "phi": g["phi"], "variant": name,
                     "s_max": im.s_max, "s_r": dr.s_r if dr is not None else np.nan,
                     "alpha_dr": a_dr, "n_dr": n_dr, "alpha_imb": a_im, "n_imb": n_im,
                     "filled_by_c": st.get("filled_by_c", 0),
                     "filled_by_b": st.get("filled_by_b", 0),
                     "snap_off": st.get("snap_off", 0), "pores": m.n_pores,
                     "run_s": t_run, "baseline_run_s": t_base, "geometry_s": t_geo,
                     "merge_s": t_merge,
                     "build_s": net.metadata.get("timings", {}).get("total", np.nan)})
        if g["group"] == "Hostun periodic":
            curves_out.setdefault(name, []).append((dr, im))
    r = {x["variant"]: x for x in rows}
    print(f"    {g['group']} seed {g['seed']}: S_max unit {r['unit none']['s_max']:.3f} -> all "
          f"{r['unit all']['s_max']:.3f}; merged {r['overlap:1 none']['s_max']:.3f} -> "
          f"{r['overlap:1 all']['s_max']:.3f}; grains {r['grains']['s_max']:.3f} "
          f"(geometry {t_geo:.1f} s)", flush=True)
    return rows


COLS = (("s_max", 3), ("s_r", 3), ("alpha_dr", 3), ("n_dr", 2), ("alpha_imb", 3),
        ("n_imb", 2), ("filled_by_b", 3), ("filled_by_c", 3), ("snap_off", 3))


def table(rows: pd.DataFrame) -> pd.DataFrame:
    out = []
    order = [v[0] for v in variants()]
    for lab in ordered(rows):
        for v in order:
            h = rows[(rows.group == lab) & (rows.variant == v)]
            if h.empty:
                continue
            r = {"group": lab, "variant": v, "n": len(h)}
            for c, d in COLS:
                vals = h[c].dropna()
                r[c] = fmt_pm(*mean_sd(vals), digits=d) if len(vals) else "—"
            out.append(r)
    return pd.DataFrame(out)


SUMMARY = ("unit none", "unit c", "unit d", "overlap:1 none", "overlap:1 d", "overlap:1 all",
           "grains", f"overlap:1 none θa {THETA_A:g}", f"grains θa {THETA_A:g}")
REFERENCE = {"Hostun": f"S_max {EXPERIMENT['s_max']:.2f} / S_r {EXPERIMENT['s_r']:.2f} "
                       "(experiment fit, Table 1)",
             "beads": f"S_max {1 - BEAD_AIR[1]:.2f}–{1 - BEAD_AIR[0]:.2f} (measured)"}


GROUP_ORDER = ("Hostun periodic", "Hostun walls", "beads periodic", "AGM 0.20 periodic",
               "AGM 0.30 periodic", "AGM 0.40 periodic", VOXEL_GROUP)
VOXEL_CSV = Path(__file__).resolve().parents[1] / "results" / "voxel" / "voxel_reference.csv"


def ordered(rows: pd.DataFrame) -> list[str]:
    """The groups present in rows, in GROUP_ORDER (others after them)."""
    have = list(dict.fromkeys(rows.group))
    return [g for g in GROUP_ORDER if g in have] + [g for g in have if g not in GROUP_ORDER]


def voxel_reference() -> str:
    """S_max of PoreSpy's voxel morphology on the voxel packing (results/voxel), or '—'."""
    if not VOXEL_CSV.exists():
        return "—"
    v = pd.read_csv(VOXEL_CSV)
    v = v[v.method.str.match(r"voxel \d+/d$")]
    return "voxel " + " / ".join(f"{x:.3f}" for x in v.s_max) + " (" + " / ".join(
        m.split()[1] for m in v.method) + ")"


def summary(rows: pd.DataFrame) -> pd.DataFrame:
    """S_max (mean ± sd) per group (rows) and variant (columns), with the reference."""
    out = []
    for lab in ordered(rows):
        r = {"group": lab, "n": int((rows.group == lab).sum() // len(list(variants())))}
        for v in SUMMARY:
            h = rows[(rows.group == lab) & (rows.variant == v)].s_max
            r[v] = fmt_pm(*mean_sd(h)) if len(h) else "—"
        r["measured"] = voxel_reference() if lab == VOXEL_GROUP else next(
            (t for k, t in REFERENCE.items() if lab.startswith(k)), "—")
        out.append(r)
    return pd.DataFrame(out)


def figure_smax(rows: pd.DataFrame, voxel: dict | None, path: Path) -> Path:
    plt = pyplot()
    order = [v[0] for v in variants()]
    fig, ax = plt.subplots(figsize=(10, 5.4))
    for k, lab in enumerate(ordered(rows)):
        m, s = [], []
        for v in order:
            h = rows[(rows.group == lab) & (rows.variant == v)].s_max
            m.append(h.mean())
            s.append(h.std(ddof=1) if len(h) > 1 else 0.0)
        ax.errorbar(np.arange(len(order)) + 0.06 * (k - 3), m, yerr=s, marker="o", capsize=3,
                    ls="none", label=lab)
    ax.axhspan(1 - BEAD_AIR[1], 1 - BEAD_AIR[0], color="0.85", zorder=0,
               label="bead packs, measured (residual air 8–26 %)")
    ax.axhline(EXPERIMENT["s_max"], color="k", ls="--", lw=1,
               label="Hostun, experiment fit (Table 1)")
    if voxel:
        ax.axhline(voxel["s_max"], color="tab:gray", ls=":", lw=1,
                   label=f"voxel morphology, Hostun 1000 walled ({voxel['label']})")
    ax.set_xticks(np.arange(len(order)), order, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("S_max (end of imbibition)")
    ax.set_ylim(0.3, 1.0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.3))
    fig.tight_layout()
    return save_figure(fig, path)


FIG_VARIANTS = {"unit none": "tab:blue", "unit all": "tab:cyan", "overlap:1 none": "tab:orange",
                "overlap:1 all": "tab:red", "grains": "tab:green",
                f"grains θa {THETA_A:g}": "tab:olive"}


def mean_curves(curves: dict) -> pd.DataFrame:
    """Mean (and sd) over realisations of each figure variant's drainage and imbibition."""
    parts = []
    for name in FIG_VARIANTS:
        for k, proc in ((0, "drainage"), (1, "imbibition")):
            cs = [pair[k] for pair in curves.get(name, []) if pair[k] is not None]
            if not cs:
                continue
            lv, mu, sd = mean_curve(cs, pc_grid(cs, 200))
            parts.append(pd.DataFrame({"variant": name, "process": proc, "n": len(cs),
                                       "pc_pa": lv, "s_mean": mu, "s_sd": sd}))
    return pd.concat(parts, ignore_index=True)


def figure_hostun(df: pd.DataFrame, path: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    e = EXPERIMENT
    pc = np.geomspace(200, 2e4, 300)
    ax.plot(van_genuchten(pc, e["alpha_dr"], e["n_dr"], e["s_r"], e["s_max"]), pc, "k-",
            lw=2, label="experiment fit, drainage (Table 1)")
    ax.plot(van_genuchten(pc, e["alpha_imb"], e["n_imb"], e["s_r"], e["s_max"]), pc, "k--",
            lw=2, label="experiment fit, imbibition (Table 1)")
    for name, col in FIG_VARIANTS.items():
        for proc, lw, ls in (("drainage", 1.0, ":"), ("imbibition", 1.6, "-")):
            h = df[(df.variant == name) & (df.process == proc)]
            if h.empty or (proc == "drainage" and name not in ("unit none", "grains")):
                continue
            lab = f"{name} ({proc}, mean of {int(h.n.iloc[0])})"
            ax.plot(h.s_mean, h.pc_pa, color=col, lw=lw, ls=ls, label=lab)
    ax.set_yscale("log")
    ax.set_ylim(200, 2e4)
    ax.set_xlabel("S")
    ax.set_ylabel("Pc [Pa]")
    ax.set_xlim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6.5, loc="lower left")
    ax.set_title("Hostun, 4000 spheres, periodic: primary drainage and main imbibition",
                 fontsize=9)
    fig.tight_layout()
    return save_figure(fig, path)


def main(argv=None) -> int:
    p = base_parser(__doc__.split("\n\n")[0], "results/cooperative")
    p.add_argument("--analyse-only", action="store_true", help="tables from rows.csv")
    p.add_argument("--cached-only", action="store_true",
                   help="skip networks whose packing is not in the cache (no DEM here)")
    p.add_argument("--limit", type=int, default=None, help="first N networks only")
    p.add_argument("--only", default=None, metavar="GROUP",
                   help="compute only the groups whose name starts with GROUP and replace "
                        "their rows in an existing rows.csv")
    a = p.parse_args(argv)
    out = output_dir(a.out)
    t0 = time.perf_counter()
    curves: dict = {}
    if not a.analyse_only:
        cache = stage_cache(out, a.cache)
        rows = []
        todo = groups(a.quick)[:a.limit]
        if a.only:
            todo = [g for g in todo if g["group"].startswith(a.only)]
            old = pd.read_csv(out / "rows.csv") if (out / "rows.csv").exists() else None
            if old is not None:
                keep = old[~old.group.isin({g["group"] for g in todo})]
                rows = keep.to_dict("records")
        for g in todo:
            cached = packing_cached(g["scene"], cache)
            if not cached and a.cached_only:
                print(f"    skip {g['group']} seed {g['seed']}: not cached", flush=True)
                continue
            _, pk, net, _ = packing_and_network(g["scene"], cache, retry_walls=not cached)
            rows.extend(measure(g, pk, net, curves))
            write_csv(pd.DataFrame(rows), out / "rows.csv")
        if curves:
            write_csv(mean_curves(curves), out / "coop_hostun_curves.csv")
    rows = pd.read_csv(out / "rows.csv")
    if (out / "coop_hostun_curves.csv").exists():
        figure_hostun(pd.read_csv(out / "coop_hostun_curves.csv"), out / "coop_hostun.png")
    write_table(table(rows), out, "coop_table",
                "Cooperative imbibition: mean ± sd over realisations")
    write_table(summary(rows), out, "coop_summary",
                "S_max at the end of imbibition per mechanism (mean ± sd over realisations)")
    figure_smax(rows, None, out / "coop_smax.png")
    write_metadata(out / "run.json", {**run_info(), "wall_s": time.perf_counter() - t0})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
