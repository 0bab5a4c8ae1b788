"""Hostun sand validation (Sweijen et al. 2016, Sect. 4.1, Table 1, Fig. 4b) and the S_max study.

    python workflows/hostun_validation.py                 # full: 4000 spheres, 6 realisations
    python workflows/hostun_validation.py --quick         # CI size (300 spheres, 2 realisations)
    python workflows/hostun_validation.py --realisations 3 --out /tmp/hostun

Hostun sand, porosity 0.39 (nominal), sieve PSD data/hostun_psd.csv. NOTE: that PSD is digitised
from Azeiteiro et al. (2017), a different sample from the Lins & Schanz (2005) sand the paper
used; the box holds only ~6 of the largest diameters across (reported). Per realisation (seed):
one LAMMPS packing, one network (pore radii and MS-P throat radii), primary drainage then main
imbibition under both presets (`paper`, `yade`) with the exact event protocol and the paper's
Pc-step protocol (100 levels), Van Genuchten fits. Periodic packings and the paper's walled box
(frictionless walls, lateral wall units not counted in S). Stiffness: E = 1e9 Pa at 10 kPa (mean
overlap delta/R* ~ 0.4 %, i.e. ~0.2 % of the radius), checked against E = 1e8 Pa (4-5 x larger
overlaps) on the same seeds.

The S_max study (the paper's S_max = 0.90 against ~0.58 here) measures, on the same networks:
the Pc-step count (geometric and fixed-increment grids, fine drainage with coarse imbibition),
walls and the paper's one-layer saturation region, Yade's closed wall facets (an emulator of
Yade's TwoPhaseFlowEngine step loop, granpore.invasion.reference.yade_steps, checked against
our step protocol), air escaping through the lateral walls, imbibition controlled by throats
only, and imbibition without air trapping; plus the air-cluster diagnostics that explain the level.

Writes to --out: table1.{csv,md} and table1_steps.{csv,md} (Table 1: experiment, paper, ours
with the event / step protocol), fits.csv (every fit), packings.{csv,md} (+ packings_all.csv),
modulus.{csv,md}, modulus_curves.{csv,md}, smax_study.{csv,md} (+ smax_study_all.csv),
mean_curves.csv (mean Pc-S curves over realisations),
report.md, run.json (metadata and wall times), hostun_curves.png, hostun_modulus.png,
smax_steps.png. Packings and networks are
cached (--cache, default <out>/../.granpore_cache), so a rerun redoes only the cheap parts.
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from _common import (
    ROOT,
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

from granpore.invasion.reference import yade_steps

SCENE_FILE = ROOT / "data" / "scenes" / "hostun_phi039.toml"
GAMMA = 0.072
PRESETS = ("paper", "yade")
PROCS = ("primary_drainage", "main_imbibition")
PC_STEPS = 100
E_MAIN, E_CHECK, PRESSURE = 1.0e9, 1.0e8, 1.0e4

# Table 1 of the paper: the experiment of Lins & Schanz (2005) as fitted there, and the
# paper's simulation (S_r, S_max from the text of Sect. 4.1)
EXPERIMENT = {"alpha_imb": 8.76e-4, "n_imb": 3.8, "alpha_dr": 3.95e-4, "n_dr": 7.9,
              "s_r": 0.11, "s_max": 0.98}
PAPER_SIM = {"alpha_imb": 6.8e-4, "n_imb": 6.6, "alpha_dr": 4.5e-4, "n_dr": 21.0,
             "s_r": 0.14, "s_max": 0.90}
PARAMS = ("alpha_imb", "n_imb", "alpha_dr", "n_dr", "s_r", "s_max")
LABELS = {"alpha_imb": "α_imb [1/Pa]", "n_imb": "n_imb", "alpha_dr": "α_dr [1/Pa]",
          "n_dr": "n_dr", "s_r": "S_r", "s_max": "S_max"}
DIAMOND_SITE_PC = 0.430  # site percolation threshold of the diamond lattice (z = 4)
# S_max study variant names (rows of smax_study.csv)
V_EVENT = "event (exact)"
V_THROATS = "imbibition by throats only (event)"
V_NOTRAP = "no air trapping (emulator, 100 steps)"
V_YADE_WALLS = "Yade closed wall facets (emulator, 100 steps)"


def v_coarse(n: int) -> str:
    return f"drainage {PC_STEPS} steps, imbibition {n} steps"


def v_layer(protocol: str) -> str:
    return f"saturation region 'layer' ({protocol})"


def v_escape(protocol: str) -> str:
    return f"lateral walls = air reservoir ({protocol})"


# ----------------------------------------------------------------------------- scenes
def hostun_scene(n: int, seed: int, modulus: float = E_MAIN, boundary: str = "periodic",
                 porosity: float = 0.39, pressure: float = PRESSURE):
    """The Hostun scene of data/scenes/ with N, seed, Young's modulus [Pa], boundary."""
    from granpore.scene import load_scene

    return load_scene(SCENE_FILE).replace(**{
        "seed": int(seed), "packing.n_particles": int(n), "material.youngs_modulus": modulus,
        "packing.pressure": pressure, "packing.boundary": boundary,
        "packing.porosity": porosity})


def box_facts(pk) -> dict:
    """Box size against the grain sizes (L / d_max, L / d50 by number)."""
    L = float(pk.lengths[0])
    d = 2.0 * pk.radii
    return {"box_m": L, "d_max_m": float(d.max()), "d50_m": float(np.median(d)),
            "box_over_dmax": L / float(d.max()), "box_over_d50": L / float(np.median(d))}


# ----------------------------------------------------------------------------- curves, fits
def run_curves(net, preset: str, protocol: str = "event", pc_steps=PC_STEPS) -> dict:
    """Primary drainage + main imbibition (dict by process)."""
    from granpore.invasion import run_processes

    return run_processes(net, list(PROCS), gamma=GAMMA, preset=preset, protocol=protocol,
                         pc_steps=pc_steps if protocol == "steps" else None)


def fit(curve_or_pc, s=None, s_r=None, s_max=None) -> tuple[float, float, float]:
    """(alpha, n, R^2) of a Van Genuchten fit (NaN when the points cannot be fitted)."""
    from granpore.vangenuchten import FitError, fit_van_genuchten

    try:
        if s is None:
            f = fit_van_genuchten(curve_or_pc)
        else:
            f = fit_van_genuchten(curve_or_pc, s, s_r=s_r, s_max=s_max)
        return f.alpha, f.n, f.r2
    except (FitError, ValueError):
        return np.nan, np.nan, np.nan


def curve_params(curves: dict) -> dict:
    """alpha, n per process, S_r (end of drainage), S_max (end of imbibition)."""
    dr, im = curves["primary_drainage"], curves["main_imbibition"]
    a_dr, n_dr, r2_dr = fit(dr)
    a_im, n_im, r2_im = fit(im)
    return {"alpha_dr": a_dr, "n_dr": n_dr, "r2_dr": r2_dr, "alpha_imb": a_im, "n_imb": n_im,
            "r2_imb": r2_im, "s_r": dr.s_r, "s_max": im.s_max}


# ----------------------------------------------------------------------------- Yade emulator
def emulator_params(em: dict) -> dict:
    pd_, sd_ = em["drainage"]
    pi_, si_ = em["imbibition"]
    s_r, s_max = float(sd_[-1]), float(si_[-1])
    a_dr, n_dr, _ = fit(pd_, sd_, s_r=s_r, s_max=1.0)
    a_im, n_im, _ = fit(pi_, si_, s_r=s_r, s_max=s_max)
    return {"alpha_dr": a_dr, "n_dr": n_dr, "alpha_imb": a_im, "n_imb": n_im, "s_r": s_r,
            "s_max": s_max}


# ----------------------------------------------------------------------------- S_max study
def air_diagnostics(net, curve) -> dict:
    """Air left after imbibition: number fraction of internal units, clusters (trapped)."""
    from granpore.invasion.conventions import throat_open
    from granpore.invasion.graph import labels, topology

    topo = topology(net)
    air = ~curve.phase_water
    lab, _, _ = labels(topo, throat_open(net)[topo.throat], air, topo.top, topo.bottom)
    trapped = curve.trapped_air & net.pore_internal
    sizes = np.unique(lab[trapped], return_counts=True)[1]
    return {"air_number_fraction": float(air[net.pore_internal].mean()),
            "air_volume_fraction": 1.0 - curve.s_max,
            "trapped_clusters": int(sizes.size),
            "median_cluster_units": float(np.median(sizes)) if sizes.size else 0.0}


def lateral_units(net) -> np.ndarray:
    return (net.pore_spheres < 0).any(axis=1) & ~net.pore_top & ~net.pore_bottom


def smax_variants(net, net_layer, boundary: str, preset: str, quick: bool) -> list[dict]:
    """S_r, S_max, alpha, n of every protocol / boundary variant on one network."""
    from granpore.invasion import imbibition, step_levels

    rows = []

    def add(variant, group, params, **extra):
        rows.append({"variant": variant, "group": group, "boundary": boundary,
                     "preset": preset, **params, **extra})

    ev = run_curves(net, preset, "event")
    im_pc = ev["main_imbibition"].pc[np.isfinite(ev["main_imbibition"].pc)]
    add(V_EVENT, "protocol", curve_params(ev), **air_diagnostics(net, ev["main_imbibition"]),
        pc_imb_first=float(im_pc.max()), pc_imb_last=float(im_pc.min()))
    steps = (5, 20, 100) if quick else (3, 5, 10, 20, 50, 100, 300, 1000)
    for n in steps:
        st = run_curves(net, preset, "steps", n)
        add(f"steps n={n}", "steps", curve_params(st), n_levels=n)
    pmax = float(ev["primary_drainage"].pc.max())
    for dpc in ((200,) if quick else (50, 100, 200, 500)):
        lv = np.arange(dpc, pmax + dpc, dpc, dtype=float)
        c = run_curves(net, preset, "steps", lv)
        add(f"fixed ΔPc={dpc} Pa", "increments", curve_params(c), n_levels=lv.size, dpc=dpc)
    dr = run_curves(net, preset, "steps", PC_STEPS)["primary_drainage"]
    im_ev = imbibition(net, gamma=GAMMA, preset=preset, initial=dr)
    for n in ((3,) if quick else (3, 5, 10)):
        im = imbibition(net, gamma=GAMMA, preset=preset, initial=dr, pc=step_levels(im_ev, n))
        add(v_coarse(n), "coarse imbibition",
            curve_params({"primary_drainage": dr, "main_imbibition": im}), n_levels=n)
    # imbibition through throats only (r_i not used): R = r_ij
    thr_net = dataclasses.replace(net, pore_radius=np.zeros_like(net.pore_radius))
    add(V_THROATS, "criterion", curve_params(run_curves(
        thr_net, preset, "event")))
    # no air trapping at all (emulator, 100 steps)
    lv_dr = dr.pc_levels
    lv_im = step_levels(im_ev, PC_STEPS)
    add(V_NOTRAP, "trapping", emulator_params(yade_steps(
        net, lv_dr, lv_im, preset, gamma=GAMMA, air_trapping=False)))
    if boundary == "walls":
        for prot in ("event", "steps"):
            c = run_curves(net_layer, preset, prot)
            add(v_layer(prot), "walls", curve_params(c))
        lat = lateral_units(net)
        esc = dataclasses.replace(net, pore_top=net.pore_top | lat)
        for prot in ("event", "steps"):
            add(v_escape(prot), "walls",
                curve_params(run_curves(esc, preset, prot)))
        wall_t = (net.throat_spheres < 0).any(axis=1)
        add(V_YADE_WALLS, "walls", emulator_params(
            yade_steps(net, lv_dr, lv_im, preset, gamma=GAMMA, closed=wall_t)))
    return rows


def emulator_check(net, preset: str) -> float:
    """Max |S difference| between the Yade emulator and our step protocol (100 levels)."""
    st = run_curves(net, preset, "steps", PC_STEPS)
    dr, im = st["primary_drainage"], st["main_imbibition"]
    em = yade_steps(net, dr.pc_levels, im.pc_levels, preset, gamma=GAMMA)
    return float(max(np.abs(em["drainage"][1] - dr.saturation).max(),
                     np.abs(em["imbibition"][1] - im.saturation).max()))


# ----------------------------------------------------------------------------- figures
def vg(pc, alpha, n, s_r, s_max):
    from granpore.vangenuchten import van_genuchten

    return van_genuchten(pc, alpha, n, s_r, s_max)


def draw_paper_curves(ax, pc_hi: float) -> None:
    """The paper's VG curves: simulation (to pc_hi) and experiment (to 4 kPa). Drainage is a
    primary drainage (S from 1 to S_r), imbibition goes from S_r to S_max."""
    for ref, ls, name, top in ((PAPER_SIM, "--", "paper, simulation", pc_hi),
                               (EXPERIMENT, ":", "Lins & Schanz 2005 (paper's fit)", 4000.0)):
        p = np.geomspace(30.0, top, 300)
        ax.plot(vg(p, ref["alpha_dr"], ref["n_dr"], ref["s_r"], 1.0), p, ls, color="k",
                lw=1.3, label=f"{name}: drainage")
        ax.plot(vg(p, ref["alpha_imb"], ref["n_imb"], ref["s_r"], ref["s_max"]), p, ls,
                color="0.45", lw=1.3, label=f"{name}: imbibition")


def plot_curves(results: dict, path: Path, boundaries, title: str, e_main: float) -> Path:
    """Rows: boundaries; columns: presets. Thin: realisations, thick: mean, black/grey: paper."""
    plt = pyplot()
    fig, axes = plt.subplots(len(boundaries), len(PRESETS), figsize=(10, 4.2 * len(boundaries)),
                             squeeze=False)
    for i, bnd in enumerate(boundaries):
        for j, preset in enumerate(PRESETS):
            ax = axes[i, j]
            cs = results[(bnd, e_main, preset, "event")]
            hi = 0.0
            for proc, col in zip(PROCS, ("#c0392b", "#2471a3"), strict=True):
                curves = [c[proc] for c in cs]
                for c in curves:
                    ok = np.isfinite(c.pc) & (c.pc > 0)
                    ax.step(c.saturation[ok], c.pc[ok], where="post", color=col, lw=0.5,
                            alpha=0.5)
                    hi = max(hi, float(c.pc[ok].max()))
                lv, m, _ = mean_curve(curves, pc_grid(curves))
                ax.plot(m, lv, color=col, lw=2.4, label=f"ours: {proc.replace('_', ' ')} "
                        f"(mean of {len(curves)})")
            draw_paper_curves(ax, hi * 1.5)
            ax.set_yscale("log")
            ax.set_xlim(0, 1)
            ax.set_ylim(100, hi * 2)
            ax.set_xlabel("water saturation S [-]")
            ax.set_ylabel("capillary pressure $P_c$ [Pa]")
            ax.set_title(f"{bnd}, preset '{preset}'", fontsize=10)
            ax.grid(True, which="both", alpha=0.25)
            if i == 0 and j == 0:
                ax.legend(fontsize=6.5, loc="upper right")
    fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_modulus(results: dict, path: Path, e_main: float, e_check: float) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, len(PRESETS), figsize=(10, 4.2), squeeze=False)
    for j, preset in enumerate(PRESETS):
        ax = axes[0, j]
        for e, ls in ((e_main, "-"), (e_check, "--")):
            key = ("periodic", e, preset, "event")
            if key not in results:
                continue
            for proc, col in zip(PROCS, ("#c0392b", "#2471a3"), strict=True):
                curves = [c[proc] for c in results[key]]
                lv, m, sd = mean_curve(curves, pc_grid(curves))
                ax.plot(m, lv, ls, color=col, lw=1.6,
                        label=f"E = {e:.0e} Pa: {proc.replace('_', ' ')}")
                if e == e_main:
                    ax.fill_betweenx(lv, m - sd, m + sd, color=col, alpha=0.15, lw=0)
        ax.set_yscale("log")
        ax.set_xlim(0, 1)
        ax.set_xlabel("water saturation S [-]")
        ax.set_ylabel("capillary pressure $P_c$ [Pa]")
        ax.set_title(f"periodic, preset '{preset}': mean ± sd (band) per modulus", fontsize=10)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_smax(study: pd.DataFrame, path: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.0))
    st = study[study.group == "steps"]
    ev = study[study.variant == V_EVENT]
    for (bnd, preset), g in st.groupby(["boundary", "preset"]):
        g = g.groupby("n_levels")[["s_max", "s_r"]].agg(["mean", "std"])
        ls = "-" if bnd == "periodic" else "--"
        mk = "o" if preset == "paper" else "s"
        for ax, q in zip(axes, ("s_max", "s_r"), strict=True):
            ax.errorbar(g.index, g[(q, "mean")], yerr=g[(q, "std")].fillna(0), ls=ls,
                        marker=mk, ms=4, capsize=2, label=f"{bnd}, {preset}")
    for ax, q, ref, name in ((axes[0], "s_max", PAPER_SIM["s_max"], "S_max"),
                             (axes[1], "s_r", PAPER_SIM["s_r"], "S_r")):
        ax.axhline(ref, color="k", lw=1, ls=":", label=f"paper {name} = {ref}")
        e = ev[q].mean() if len(ev) else np.nan
        ax.axhline(e, color="0.5", lw=1, ls="-.", label=f"event curve (mean) {e:.3f}")
        ax.set_xscale("log")
        ax.set_xlabel("number of Pc levels of the step protocol")
        ax.set_ylabel(name)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7)
    axes[0].set_title("S_max after main imbibition vs Pc levels", fontsize=10)
    axes[1].set_title("S_r after primary drainage vs Pc levels", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


# ----------------------------------------------------------------------------- tables
def table1(fits: pd.DataFrame, protocol: str, boundaries, e_main: float) -> pd.DataFrame:
    cols = {"parameter": [LABELS[p] for p in PARAMS],
            "Lins & Schanz 2005 (paper's fit)": [fmt_pm(EXPERIMENT[p]) for p in PARAMS],
            "paper, simulation": [fmt_pm(PAPER_SIM[p]) for p in PARAMS]}
    for bnd in boundaries:
        for preset in PRESETS:
            g = fits[(fits.boundary == bnd) & (fits.preset == preset) & (fits.modulus == e_main)
                     & (fits.protocol == protocol)]
            if g.empty:
                continue
            cols[f"ours, {preset}, {bnd} (n={len(g)})"] = [fmt_pm(*mean_sd(g[p].dropna()))
                                                           for p in PARAMS]
    return pd.DataFrame(cols)


def modulus_tables(fits: pd.DataFrame, results: dict, e_main: float, e_check: float):
    """(parameters at both moduli, gaps between the mean curves) on the periodic packings."""
    rows, gaps = [], []
    for preset in PRESETS:
        for protocol in ("event", "steps"):
            a = fits[(fits.boundary == "periodic") & (fits.preset == preset)
                     & (fits.protocol == protocol)]
            ga, gb = a[a.modulus == e_main], a[a.modulus == e_check]
            if ga.empty or gb.empty:
                continue
            for q in PARAMS:
                rows.append({"preset": preset, "protocol": protocol, "quantity": LABELS[q],
                             f"E = {e_main:.0e} Pa": fmt_pm(*mean_sd(ga[q].dropna())),
                             f"E = {e_check:.0e} Pa": fmt_pm(*mean_sd(gb[q].dropna()))})
            for proc in PROCS:
                ca = [c[proc] for c in results[("periodic", e_main, preset, protocol)]]
                cb = [c[proc] for c in results[("periodic", e_check, preset, protocol)]]
                lv = pc_grid(ca + cb, 300)
                _, ma, sa = mean_curve(ca, lv)
                _, mb, _ = mean_curve(cb, lv)
                d = np.abs(ma - mb)
                gaps.append({"preset": preset, "protocol": protocol, "process": proc,
                             "max |ΔS| of the mean curves": float(d.max()),
                             "mean |ΔS| of the mean curves": float(d.mean()),
                             f"max sd(S) over realisations (E = {e_main:.0e})": float(sa.max())})
    return pd.DataFrame(rows), pd.DataFrame(gaps)


def smax_table(study: pd.DataFrame) -> pd.DataFrame:
    """One row per variant; 'S_r / S_max ± sd(S_max)' over realisations per boundary and
    preset, and the yade preset's walled-box fit (the paper's set-up)."""
    order = list(dict.fromkeys(study.variant))
    out = []
    for v in order:
        g = study[study.variant == v]
        row = {"variant": v}
        for bnd in ("periodic", "walls"):
            for preset in PRESETS:
                h = g[(g.boundary == bnd) & (g.preset == preset)]
                sd = h.s_max.std(ddof=1) if len(h) > 1 else 0.0
                row[f"{bnd}, {preset}: S_r / S_max ± sd"] = (
                    f"{h.s_r.mean():.3f} / {h.s_max.mean():.3f} ± {sd:.3f}" if len(h) else "—")
        h = g[(g.preset == "yade") & (g.boundary == "walls")]
        if h.empty:
            h = g[g.preset == "yade"]
        row["yade (walls if run): α_dr, n_dr / α_imb, n_imb"] = (
            f"{h.alpha_dr.mean():.3g}, {h.n_dr.mean():.3g} / {h.alpha_imb.mean():.3g}, "
            f"{h.n_imb.mean():.3g}" if len(h) else "—")
        out.append(row)
    return pd.DataFrame(out)


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    p = base_parser(__doc__.split("\n\n")[0], "results/hostun")
    p.add_argument("--realisations", type=int, default=None,
                   help="number of seeds (default 6; --quick 2, walls 1)")
    p.add_argument("--n-particles", type=int, default=None, help="default 4000; --quick 300")
    p.add_argument("--modulus", type=float, default=None,
                   help=f"Young's modulus [Pa] (default {E_MAIN:.0e}; --quick 1e8)")
    p.add_argument("--check-modulus", type=float, default=None,
                   help=f"second modulus [Pa] (default {E_CHECK:.0e}; --quick 3e7)")
    p.add_argument("--walls-porosity", type=float, default=None,
                   help="target of the walled boxes (default 0.39; --quick 0.43: a tiny "
                        "walled box cannot reach 0.39)")
    p.add_argument("--no-walls", action="store_true", help="periodic packings only")
    p.add_argument("--no-modulus-check", action="store_true", help="skip the second modulus")
    a = p.parse_args(argv)
    quick = a.quick
    n = a.n_particles or (300 if quick else 4000)
    nreal = a.realisations or (2 if quick else 6)
    seeds = list(range(1, nreal + 1))
    e_main = a.modulus or (1e8 if quick else E_MAIN)
    e_check = a.check_modulus or (3e7 if quick else E_CHECK)
    walls_phi = a.walls_porosity or (0.43 if quick else 0.39)
    out = output_dir(a.out)
    cache = stage_cache(out, a.cache)
    timer = Timer()
    boundaries = ["periodic"] + ([] if a.no_walls else ["walls"])
    moduli = [e_main] + ([] if a.no_modulus_check else [e_check])
    print(f"Hostun validation: N = {n}, seeds {seeds}, boundaries {boundaries}, moduli "
          f"{moduli}; cache {cache.root}", flush=True)
    print("  PSD data/hostun_psd.csv (Azeiteiro et al. 2017): NOT the Lins & Schanz (2005) "
          "sample of the paper", flush=True)

    results: dict = {}        # (boundary, modulus, preset, protocol) -> [curves dict per seed]
    fit_rows, pk_rows, study_rows, emu_dev = [], [], [], []
    for bnd in boundaries:
        for e in (moduli if bnd == "periodic" else [e_main]):
            for seed in (seeds if bnd == "periodic" or not quick else seeds[:1]):
                sc = hostun_scene(n, seed, e, bnd,
                                  porosity=walls_phi if bnd == "walls" else 0.39)
                with timer(f"packing+network {bnd} E={e:.0e}"):
                    sc, pk, net, info = packing_and_network(sc, cache)
                md = pk.metadata
                pk_rows.append({"boundary": bnd, "modulus": e, "seed": seed, "n": pk.n,
                                "porosity_target": sc.packing["porosity"],
                                "porosity_nominal": md.get("porosity_nominal"),
                                "porosity_void": md.get("porosity_void"),
                                "pressure_pa": md.get("pressure"),
                                "mean_overlap_ratio": md.get("mean_overlap_ratio"),
                                "max_overlap_ratio": md.get("max_overlap_ratio"),
                                "coordination": md.get("coordination_number"),
                                "dem_steps": md.get("steps"),
                                "dem_wall_s": md.get("wall_time_s"),
                                "units": net.n_pores, "internal_units": int(
                                    net.pore_internal.sum()), "throats": len(net.throat_pores),
                                "internal_throats": int(net.pore_internal[
                                    net.throat_pores].all(axis=1).sum()),
                                "network_s": net.metadata.get("timings", {}).get("total"),
                                **box_facts(pk), **{k: info[k] for k in (
                                    "packing_cached", "network_cached", "retargeted")}})
                print(f"  {bnd:8s} E={e:.0e} seed {seed}: porosity "
                      f"{md.get('porosity_nominal'):.4f}, {net.n_pores} units, DEM "
                      f"{md.get('wall_time_s', 0):.0f} s"
                      f"{' (cached)' if info['packing_cached'] else ''}", flush=True)
                with timer("invasion+fits"):
                    for preset in PRESETS:
                        for protocol in ("event", "steps"):
                            cs = run_curves(net, preset, protocol)
                            results.setdefault((bnd, e, preset, protocol), []).append(cs)
                            fit_rows.append({"boundary": bnd, "modulus": e, "seed": seed,
                                             "preset": preset, "protocol": protocol,
                                             **curve_params(cs)})
                if e != e_main:
                    continue
                with timer("S_max study"):
                    net_layer = None
                    if bnd == "walls":
                        _, _, net_layer, _ = packing_and_network(sc, cache, region="layer")
                    for preset in PRESETS:
                        for r in smax_variants(net, net_layer, bnd, preset, quick):
                            study_rows.append({"seed": seed, **r})
                        emu_dev.append(emulator_check(net, preset))

    fits = pd.DataFrame(fit_rows)
    pks = pd.DataFrame(pk_rows)
    study = pd.DataFrame(study_rows)
    write_csv(fits, out / "fits.csv")
    with timer("report"):
        md = {}
        md["t1e"] = write_table(table1(fits, "event", boundaries, e_main), out, "table1",
                                "Table 1, ours with the exact event curves")[2]
        md["t1s"] = write_table(table1(fits, "steps", boundaries, e_main), out,
                                "table1_steps", "Table 1, ours with the paper's Pc-step "
                                f"protocol ({PC_STEPS} levels)")[2]
        pk_summary = pks.groupby(["boundary", "modulus"]).agg(
            realisations=("seed", "count"), porosity_target=("porosity_target", "mean"),
            porosity_nominal=("porosity_nominal", "mean"),
            porosity_void=("porosity_void", "mean"),
            mean_overlap_ratio=("mean_overlap_ratio", "mean"),
            max_overlap_ratio=("max_overlap_ratio", "max"),
            coordination=("coordination", "mean"), box_over_dmax=("box_over_dmax", "mean"),
            box_over_d50=("box_over_d50", "mean"), internal_units=("internal_units", "mean"),
            throats=("throats", "mean"), internal_throats=("internal_throats", "mean"),
            dem_wall_s=("dem_wall_s", "mean")).reset_index()
        write_csv(pks, out / "packings_all.csv")
        md["pk"] = write_table(pk_summary, out, "packings", "Packings (means over "
                               "realisations; overlap ratio = δ/R*, R* = r_i r_j/(r_i + r_j))")[2]
        md["mod"] = md["gap"] = ""
        if e_check in moduli:
            t_par, t_gap = modulus_tables(fits, results, e_main, e_check)
            md["mod"] = write_table(t_par, out, "modulus", f"Modulus check: E = {e_main:.0e} "
                                    f"vs {e_check:.0e} Pa, same seeds (periodic)")[2]
            md["gap"] = write_table(t_gap, out, "modulus_curves", "Modulus check: gap "
                                    "between the mean curves vs the realisation spread")[2]
        write_csv(study, out / "smax_study_all.csv", "%.6g")
        write_csv(mean_curves_frame(
            {(b, e, pr, pt, proc): [c[proc] for c in cs]
             for (b, e, pr, pt), cs in results.items() for proc in PROCS},
            ["boundary", "modulus", "preset", "protocol", "process"]),
            out / "mean_curves.csv", "%.6g")
        md["smax"] = write_table(smax_table(study), out, "smax_study", "S_max study: S_r / "
                                 "S_max (means over realisations)")[2]
        figs = [plot_curves(results, out / "hostun_curves.png", boundaries,
                            f"Hostun sand, porosity 0.39, N = {n}, E = {e_main:.0e} Pa "
                            "(event curves)", e_main),
                plot_smax(study, out / "smax_steps.png")]
        if e_check in moduli:
            figs.append(plot_modulus(results, out / "hostun_modulus.png", e_main, e_check))
    meta = {"workflow": "hostun_validation", "quick": quick, "n_particles": n, "seeds": seeds,
            "boundaries": boundaries, "moduli": moduli, "pressure_pa": PRESSURE,
            "walls_porosity_requested": walls_phi, "presets": PRESETS, "pc_steps": PC_STEPS,
            "gamma": GAMMA, "wall_time_s": timer.total(),
            **cost_summary(pks, timer), "section_wall_time_s": timer.times,
            "emulator_max_abs_dS": max(emu_dev) if emu_dev else None,
            "figures": [f.name for f in figs], "run": run_info(),
            "psd_note": "data/hostun_psd.csv: Azeiteiro et al. 2017, not the Lins & Schanz "
                        "(2005) sample of the paper"}
    write_metadata(out / "run.json", meta)
    report = render_report(n, seeds, e_main, e_check, pk_summary, md, study, meta)
    write_markdown(out / "report.md", report)
    print(report)
    print(f"wrote {out} in {timer.total():.0f} s")
    return 0


def unit_counts(pk_summary: pd.DataFrame) -> str:
    """Our counted (internal) units and throats beside the paper's counts for 4000 spheres."""
    parts = [f"{r.boundary} {r.internal_units:.0f} internal units, {r.internal_throats:.0f} "
             f"throats between them ({r.throats:.0f} in all)" for r in pk_summary.itertuples()
             if r.modulus == pk_summary.modulus.max()]
    return ("Network size: " + "; ".join(parts) + ". The paper: ~19,000 pore units and ~38,000 "
            "throats for 4000 particles, not counting the boundary units.")


def render_report(n, seeds, e_main, e_check, pk_summary, md, study, meta) -> str:
    per = pk_summary[pk_summary.boundary == "periodic"]
    ratio = float(per.box_over_dmax.iloc[0]) if len(per) else float("nan")
    ev = study[study.variant == V_EVENT]
    lines = [
        "# Hostun sand validation (Sweijen et al. 2016, Sect. 4.1)", "",
        f"N = {n} spheres, realisations (seeds) {seeds}, porosity 0.39 (nominal), "
        f"E = {e_main:.0e} Pa at {PRESSURE:.0e} Pa confining pressure (second modulus "
        f"{e_check:.0e} Pa on the same seeds), ν = 0.3, γ = {GAMMA} N/m.",
        "PSD: data/hostun_psd.csv, digitised from Azeiteiro et al. (2017) — **a different "
        "sample from the Lins & Schanz (2005) sand of the paper**. The box is only "
        f"{ratio:.1f} largest diameters wide.", "",
        "Drainage fits take S_max = 1 (primary drainage); imbibition fits S_r = start of the "
        "main imbibition and S_max = its end (the simulated end points, as the paper). "
        "Experiment VG curves drawn up to 4 kPa. Figures: hostun_curves.png, "
        "hostun_modulus.png, smax_steps.png.", "",
        md["t1e"], "", md["t1s"], "", md["pk"], "", unit_counts(pk_summary), "",
        md["mod"], "", md["gap"], "",
        "## The S_max question", "", md["smax"], "", smax_findings(study, ev), "",
        f"Emulator of Yade's step loop vs our step protocol: max |ΔS| = "
        f"{meta['emulator_max_abs_dS']:.2g} over every realisation and preset.", "",
        f"Wall time from an empty cache (DEM + networks as recorded when they were made, plus "
        f"the rest of this run): ~{meta['uncached_wall_s_estimate']:.0f} s, of which DEM "
        f"{meta['dem_wall_s_sum']:.0f} s (on 2 cores shared with other jobs).",
        f"Wall time of this run: {meta['wall_time_s']:.0f} s "
        f"({', '.join(f'{k}: {v:.0f} s' for k, v in meta['section_wall_time_s'].items())}).",
    ]
    return "\n".join(lines) + "\n"


def _sd(x) -> float:
    return float(x.std(ddof=1)) if len(x) > 1 else 0.0


def smax_findings(study: pd.DataFrame, ev: pd.DataFrame) -> str:
    """The measured answers, written from the numbers of this run."""
    def m(variant, q, bnd=None):
        g = study[study.variant == variant]
        if bnd:
            g = g[g.boundary == bnd]
        return float(g[q].mean()) if len(g) else float("nan")

    steps = study[study.group == "steps"].groupby("n_levels")[["s_r", "s_max"]].mean()
    coarse = study[study.group == "coarse imbibition"].groupby("n_levels")[
        ["s_r", "s_max"]].mean()
    hit = steps[steps.s_max >= 0.85]
    first = int(hit.index.max()) if len(hit) else None
    txt = [
        f"- Exact event curve: S_r = {ev.s_r.mean():.3f}, S_max = {ev.s_max.mean():.3f} "
        f"(all boundaries and presets); the air left is {ev.air_number_fraction.mean():.2f} "
        f"of the internal units by number, in {ev.trapped_clusters.mean():.0f} trapped "
        f"clusters of median size {ev.median_cluster_units.median():.0f} units. Each unit "
        "has 4 neighbours (a diamond-like graph whose site percolation threshold is "
        f"{DIAMOND_SITE_PC}): a weakly correlated invasion order disconnects the air once its "
        "share of units falls near that threshold, which is where the air stops here.",
        "- Pc steps (i), levels: S_r / S_max = " + ", ".join(
            f"{int(k)}: {r.s_r:.3f} / {r.s_max:.3f}" for k, r in steps.iterrows())
        + ". Coarser levels raise S_max but lower S_r with it (no trapping inside a level). "
        + (f"S_max >= 0.85 needs {first} levels or fewer." if first else
           "No step count reaches S_max = 0.85."),
        "- Coarse imbibition after a 100-level drainage, imbibition levels: S_r / S_max = "
        + ", ".join(f"{int(k)}: {r.s_r:.3f} / {r.s_max:.3f}" for k, r in coarse.iterrows())
        + ". The n levels are geometric over the event range, from the first to the last "
        "imbibition event (median over realisations: " + ", ".join(
            f"{b}/{pr} {g.pc_imb_first.median():.0f} to {g.pc_imb_last.median():.0f} Pa"
            for (b, pr), g in ev.groupby(["boundary", "preset"])) + "); a far last event (one "
        "very large unit) "
        "makes the same n coarser.",
        f"- Walls (ii): walled box, event curve S_max = {m(V_EVENT, 's_max', 'walls'):.3f} vs "
        f"periodic {m(V_EVENT, 's_max', 'periodic'):.3f}; the paper's one-layer region "
        f"{m(v_layer('event'), 's_max'):.3f}; Yade's closed wall facets (air still linked "
        f"through the wall units in the trapping check) S_r / S_max = "
        f"{m(V_YADE_WALLS, 's_r'):.3f} / {m(V_YADE_WALLS, 's_max'):.3f}; air escaping "
        f"through the lateral walls S_max = {m(v_escape('event'), 's_max'):.3f}.",
        f"- Imbibition through throats only (no pore-body criterion): S_max = "
        f"{m(V_THROATS, 's_max'):.3f}; without any air trapping: {m(V_NOTRAP, 's_max'):.3f}.",
    ]
    wy = study[(study.boundary == "walls") & (study.preset == "yade")]
    if len(wy):
        def d(v):
            h = wy[wy.variant == v]
            return (f"S_r {h.s_r.mean():.3f}, S_max {h.s_max.mean():.3f} ± "
                    f"{h.s_max.std(ddof=1) if len(h) > 1 else 0:.3f}, α_imb "
                    f"{h.alpha_imb.mean():.2e}, n_imb {h.n_imb.mean():.3g}") if len(h) else "—"
        txt.append(
            "- Closest to the paper (walled box, yade preset): a fine drainage and a coarse "
            f"imbibition — 5 imbibition levels: {d(v_coarse(5))}; 10 levels: {d(v_coarse(10))}"
            f"; against the paper's S_r 0.14, S_max 0.90, α_imb 6.8e-4, n_imb 6.6. With so few "
            "levels S_max depends on where the levels fall, and its realisation scatter is "
            "large, whereas the paper reports main imbibition curves that 'varied very little' "
            "between realisations; the exact curve (event, or >= 100 levels) has a scatter of "
            f"{_sd(wy[wy.variant == V_EVENT].s_max):.3f}.")
    agg = study.groupby(["variant", "boundary", "preset"]).agg(
        s_r=("s_r", "mean"), s_max=("s_max", "mean"),
        sd=("s_max", lambda x: x.std(ddof=1) if len(x) > 1 else 0.0)).reset_index()
    agg = agg[agg.variant != V_NOTRAP]
    match = agg[agg.s_max.between(0.85, 0.95) & agg.s_r.between(0.12, 0.16) & (agg.sd < 0.03)]
    if len(match):
        found = "; ".join(f"{r.variant} ({r.boundary}, {r.preset}): S_r {r.s_r:.3f}, S_max "
                          f"{r.s_max:.3f} ± {r.sd:.3f}" for r in match.itertuples())
        txt.append(f"- Variants giving S_max in 0.85-0.95 with S_r in 0.12-0.16 and sd(S_max) "
                   f"< 0.03: {found}.")
    else:
        txt.append(
            "- Conclusion: no variant measured here gives S_max in 0.85-0.95 together with S_r in "
            "0.12-0.16 and a realisation scatter of S_max below 0.03 (the paper: 0.90, 0.14, "
            "imbibition curves that varied very little); only a coarse Pc grid in imbibition "
            "raises S_max that far. The exact quasi-static answer of the pore-unit model on "
            f"these packings is the event curve (S_max = {ev.s_max.mean():.3f}); granpore keeps "
            "it as the default and reports the step protocol beside it.")
    return "\n".join(txt)


if __name__ == "__main__":
    sys.exit(main())
