"""How much of the paper's S_max ~ 0.90 and S_r ~ 0.14 its code's update scheme explains.

    python workflows/sweeps_study.py                   # Hostun + AGM (needs the packings: cache)
    python workflows/sweeps_study.py --quick           # CI size (300 spheres, 1 seed)
    python workflows/sweeps_study.py --parts agm       # one part; rows are kept per network
    python workflows/sweeps_study.py --analyse-only    # tables, figure, report from the rows

Materials, as the paper made them: Hostun sand (the scene of workflows/hostun_validation.py:
4000 spheres, porosity 0.39, E = 1 GPa; primary drainage then main imbibition, Table 1) and AGM
beds at porosity 0.20, 0.30, 0.40 (data/scenes/agm_phi030_q20.toml with the pressure of
data/sweeps/agm_sweep.toml's schedule; primary imbibition then main drainage, as Eqs. 16-17),
periodic and walled. Packings and networks come from the stage cache (--cache), built with the
same scene builder and keys as the Hostun workflow, so nothing is recomputed.

On every network: the exact event curve, the step protocol and the `sweeps` protocol (the
phase-update scheme of the paper's code, granpore.invasion.sweeps) with all switches on and
with each switch off in turn. Criteria: the code's (gamma/r_ij with the inscribed throat,
gamma/max(r_i, r_ij) for imbibition as a throat test then a body test); the factor only rescales
Pc, so S_r and S_max are those of granpore's `paper` preset. Grid: --switch-levels (default 100)
for the switch table on every realisation; --levels (20, 50, 100, 300) for all-on and steps on
every realisation, and for every switch on the first realisation of each group. A switch whose
off state gives the same kernel inputs as all-on (no wall face, no closed throat, the same
counted units, or no level reaching the cap) is not rerun: its row is all-on's, marked.

Writes to --out: rows.csv (every run), switch_table.{csv,md}, levels_table.{csv,md},
table1_sweeps.{csv,md} (Hostun), agm_phi.{csv,md} (AGM S_max(phi), S_r(phi)), sweeps_levels.png,
report.md, run.json; per-network rows in <out>/rows/ (a rerun skips networks done).
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
from _common import (
    ROOT,
    Timer,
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
    write_markdown,
    write_metadata,
    write_table,
)

from granpore.invasion import SWITCHES, Convention, SweepSwitches, run_processes
from granpore.invasion.conventions import get_convention
from granpore.invasion.sweeps import counted_units, edge_arrays
from granpore.pipeline import stage_keys

# the paper code's criteria: gamma / r, inscribed throat radius, throat test then body test
CODE = Convention("code", 1.0, "inscribed", 1.0, "max")
HOSTUN = ("primary_drainage", "main_imbibition")
AGM = ("primary_imbibition", "main_drainage")
AGM_SCENE = ROOT / "data" / "scenes" / "agm_phi030_q20.toml"
AGM_SWEEP = ROOT / "data" / "sweeps" / "agm_sweep.toml"
PAPER_HOSTUN = {"s_r": 0.14, "s_max": 0.90}           # Sect. 4.1 (simulation)
PAPER_SMAX = (-1.0, 0.31, 0.92)                       # Eq. 16: S_max(phi)
PAPER_SR = (-1.7, 1.0, 0.0)                           # Eq. 17: S_r^w(phi)
LABEL_ON = "sweeps, all on"


def variant_name(off: str | None) -> str:
    return LABEL_ON if off is None else f"sweeps, {off} off"


# ----------------------------------------------------------------------------- scenes
def agm_schedule() -> dict[float, float]:
    sw = tomllib.loads(AGM_SWEEP.read_text())
    phis = sw["axes"]["packing.porosity"]
    return dict(zip(phis, sw["linked"]["packing.pressure"]["values"], strict=True))


def groups(quick: bool, parts: list[str], seeds_h: int, seeds_a: int, phis) -> list[dict]:
    """One entry per network to measure: material, boundary, porosity, seed, scene, chain."""
    from granpore.scene import load_scene

    out = []
    if "hostun" in parts:
        import hostun_validation as hv

        n, e = (300, 1e7) if quick else (4000, hv.E_MAIN)    # quick: soft, few DEM steps
        for bnd in ("periodic", "walls"):
            for seed in range(1, seeds_h + 1):
                phi = 0.43 if (quick and bnd == "walls") else 0.39
                out.append({"material": "hostun", "boundary": bnd, "phi": 0.39, "seed": seed,
                            "chain": HOSTUN,
                            "scene": hv.hostun_scene(n, seed, e, bnd, porosity=phi)})
    if "agm" in parts:
        sched = agm_schedule()
        base = load_scene(AGM_SCENE)
        for phi in phis:
            for bnd in ("periodic", "walls"):
                for seed in range(1, seeds_a + 1):
                    sc = base.replace(**{"seed": seed, "packing.porosity": phi,
                                         "packing.pressure": sched[phi],
                                         "packing.boundary": bnd,
                                         **({"packing.n_particles": 300} if quick else {})})
                    out.append({"material": "agm", "boundary": bnd, "phi": phi, "seed": seed,
                                "chain": AGM, "scene": sc})
    out.sort(key=lambda g: g["seed"])        # every group's first realisation first
    return out


def packing_cached(scene, cache) -> bool:
    """Is the packing of `scene` (or of its walled retarget, see _common) in the cache?"""
    memo_path = Path(cache.root) / "walls_targets.json"
    memo = json.loads(memo_path.read_text()) if memo_path.exists() else {}
    key = scene.stage_hash("packing")
    if key in memo:
        scene = scene.replace(**{"packing.porosity": memo[key]})
    return cache.has("packing", stage_keys(scene)["packing"])


# ----------------------------------------------------------------------------- one network
def same_as_all_on(net, off: str, on_curves: dict) -> bool:
    """True when switching `off` off cannot change anything on this network (the kernel gets
    the same inputs, or the cap never bound)."""
    on, other = SweepSwitches(), SweepSwitches().off(off)
    if off == "sweep_cap":
        return all(c.stats["capped_levels"] == 0 for c in on_curves.values())
    if off == "walls_outside_saturation":
        return bool(np.array_equal(counted_units(net, on), counted_units(net, other)))
    if off in ("wall_faces_wet", "closed_throats_wet"):
        for d in ("drainage", "imbibition"):
            a, b = edge_arrays(net, CODE, d, on)[1:], edge_arrays(net, CODE, d, other)[1:]
            if not all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)):
                return False
        return True
    return False


def params(curves: dict, chain) -> dict:
    from hostun_validation import fit

    dr = curves[[p for p in chain if p.endswith("drainage")][0]]
    im = curves[[p for p in chain if p.endswith("imbibition")][0]]
    a_dr, n_dr, _ = fit(dr)
    a_im, n_im, _ = fit(im)
    return {"s_r": dr.s_r, "s_max": im.s_max, "alpha_dr": a_dr, "n_dr": n_dr,
            "alpha_imb": a_im, "n_imb": n_im,
            "sweeps": sum(c.stats.get("sweeps", 0) for c in curves.values()),
            "capped_levels": sum(c.stats.get("capped_levels", 0) for c in curves.values())}


def measure(g: dict, net, levels: list[int], switch_levels: list[int], all_switches: bool,
            log=print) -> list[dict]:
    chain = list(g["chain"])
    key = {k: g[k] for k in ("material", "boundary", "phi", "seed")}
    rows = []

    def run(variant, protocol, n, sw=None):
        t = time.perf_counter()
        cs = run_processes(net, chain, preset=CODE, protocol=protocol,
                           pc_steps=n if protocol != "event" else None, sweeps=sw)
        rows.append({**key, "variant": variant, "protocol": protocol, "n_levels": n,
                     "same_by_construction": False, **params(cs, chain),
                     "wall_s": time.perf_counter() - t})
        return cs

    run("event (exact)", "event", 0)
    for n in sorted(set(levels) | set(switch_levels)):
        run("steps", "steps", n)
        on = run(LABEL_ON, "sweeps", n)
        if n not in switch_levels and not all_switches:
            continue
        for s in SWITCHES:
            if same_as_all_on(net, s, on):
                on_row = next(r for r in reversed(rows) if r["variant"] == LABEL_ON
                              and r["n_levels"] == n)
                rows.append({**on_row, "variant": variant_name(s),
                             "same_by_construction": True, "wall_s": 0.0})
            else:
                run(variant_name(s), "sweeps", n, SweepSwitches().off(s))
    ev = rows[0]
    log(f"    {g['material']} {g['boundary']} phi {g['phi']} seed {g['seed']}: event S_r "
        f"{ev['s_r']:.3f} S_max {ev['s_max']:.3f}; sweeps all on "
        + ", ".join(f"{r['n_levels']}: {r['s_r']:.3f}/{r['s_max']:.3f}" for r in rows
                    if r["variant"] == LABEL_ON), flush=True)
    return rows


# ----------------------------------------------------------------------------- tables
def group_label(material: str, boundary: str, phi: float) -> str:
    return f"Hostun {boundary}" if material == "hostun" else f"AGM {phi:.2f} {boundary}"


def cell(h: pd.DataFrame) -> str:
    if h.empty:
        return "—"
    sr, sr_sd = mean_sd(h.s_r)
    sm, sm_sd = mean_sd(h.s_max)
    mark = " =" if h.same_by_construction.all() else ""
    return f"{sr:.3f} ± {sr_sd:.3f} / {sm:.3f} ± {sm_sd:.3f} ({len(h)}){mark}"


def variant_order(rows: pd.DataFrame) -> list[str]:
    first = ["event (exact)", "steps", LABEL_ON]
    return first + [variant_name(s) for s in SWITCHES if variant_name(s) in set(rows.variant)]


def switch_table(rows: pd.DataFrame, n: int) -> pd.DataFrame:
    out = []
    labels = list(dict.fromkeys(group_label(*k) for k in rows[["material", "boundary", "phi"]]
                                .itertuples(index=False)))
    for v in variant_order(rows):
        r = {"variant": v}
        for lab in labels:
            h = rows[(rows.variant == v) & (rows.label == lab)
                     & ((rows.n_levels == n) | (rows.protocol == "event"))]
            r[lab] = cell(h)
        out.append(r)
    return pd.DataFrame(out)


def levels_table(rows: pd.DataFrame) -> pd.DataFrame:
    out = []
    labels = list(dict.fromkeys(rows.label))
    for v in variant_order(rows):
        for n in sorted(rows[rows.variant == v].n_levels.unique()):
            r = {"variant": v, "levels": "—" if v.startswith("event") else int(n)}
            for lab in labels:
                h = rows[(rows.variant == v) & (rows.label == lab) & (rows.n_levels == n)]
                r[lab] = cell(h)
            out.append(r)
    return pd.DataFrame(out)


def table1(rows: pd.DataFrame, n: int) -> pd.DataFrame:
    import hostun_validation as hv

    h = rows[rows.material == "hostun"]
    cols = {"parameter": [hv.LABELS[p] for p in hv.PARAMS],
            "Lins & Schanz 2005 (paper's fit)": [fmt_pm(hv.EXPERIMENT[p]) for p in hv.PARAMS],
            "paper, simulation": [fmt_pm(hv.PAPER_SIM[p]) for p in hv.PARAMS]}
    for bnd in ("periodic", "walls"):
        for v, lab in (("event (exact)", "event"), ("steps", f"steps {n}"),
                       (LABEL_ON, f"sweeps {n}")):
            g = h[(h.boundary == bnd) & (h.variant == v)
                  & ((h.n_levels == n) | (h.protocol == "event"))]
            if len(g):
                cols[f"ours {lab}, {bnd} (n={len(g)})"] = [fmt_pm(*mean_sd(g[p].dropna()))
                                                          for p in hv.PARAMS]
    return pd.DataFrame(cols)


def agm_phi_table(rows: pd.DataFrame, n: int) -> pd.DataFrame:
    a = rows[rows.material == "agm"]
    out = []
    for (phi, bnd), g in a.groupby(["phi", "boundary"]):
        r = {"phi": phi, "boundary": bnd,
             "paper Eq. 16 S_max": np.polyval(PAPER_SMAX, phi),
             "paper Eq. 17 S_r": np.polyval(PAPER_SR, phi)}
        for v, lab in (("event (exact)", "event"), ("steps", f"steps {n}"),
                       (LABEL_ON, f"sweeps {n}")):
            h = g[(g.variant == v) & ((g.n_levels == n) | (g.protocol == "event"))]
            r[f"S_max {lab}"] = fmt_pm(*mean_sd(h.s_max)) if len(h) else "—"
            r[f"S_r {lab}"] = fmt_pm(*mean_sd(h.s_r)) if len(h) else "—"
        out.append(r)
    return pd.DataFrame(out)


def gap_closed(rows: pd.DataFrame, n: int) -> pd.DataFrame:
    """Per group and switch: how much of the gap between the event curve and the paper the
    all-on scheme closes, and how much of that is lost with the switch off."""
    out = []
    for lab, g in rows.groupby("label", sort=False):
        ev = g[g.variant == "event (exact)"]
        mat, phi = g.material.iloc[0], g.phi.iloc[0]
        ref_max = PAPER_HOSTUN["s_max"] if mat == "hostun" else np.polyval(PAPER_SMAX, phi)
        ref_r = PAPER_HOSTUN["s_r"] if mat == "hostun" else np.polyval(PAPER_SR, phi)
        e_max, e_r = ev.s_max.mean(), ev.s_r.mean()
        on = g[(g.variant == LABEL_ON) & (g.n_levels == n)]
        for v in variant_order(g)[1:]:
            h = g[(g.variant == v) & (g.n_levels == n)]
            if h.empty:
                continue
            out.append({"group": lab, "variant": v, "realisations": len(h),
                        "S_max": h.s_max.mean(), "S_r": h.s_r.mean(),
                        "S_max - paper": h.s_max.mean() - ref_max,
                        "S_r - paper": h.s_r.mean() - ref_r,
                        "S_max gap closed": (h.s_max.mean() - e_max) / (ref_max - e_max),
                        "S_r gap closed": (h.s_r.mean() - e_r) / (ref_r - e_r),
                        "dS_max vs all on": h.s_max.mean() - on.s_max.mean(),
                        "dS_r vs all on": h.s_r.mean() - on.s_r.mean()})
    return pd.DataFrame(out)


def plot_levels(rows: pd.DataFrame, path: Path) -> Path:
    plt = pyplot()
    mats = sorted(dict.fromkeys((r.material, r.phi) for r in rows.itertuples()),
                  key=lambda k: (k[0] != "hostun", k[1]))
    fig, axes = plt.subplots(2, len(mats), figsize=(3.6 * len(mats), 7.0), squeeze=False)
    show = ["steps", LABEL_ON] + [variant_name(s) for s in ("per_sweep_connectivity",
                                                            "persistent_flag",
                                                            "in_place_drainage",
                                                            "unconnected_air_sources",
                                                            "wall_faces_wet")]
    colors = dict(zip(show, ("0.4", "k", "#1f77b4", "#d62728", "#2ca02c", "#9467bd",
                             "#ff7f0e"), strict=True))
    for j, (mat, phi) in enumerate(mats):
        g = rows[(rows.material == mat) & (rows.phi == phi)]
        for i, q in enumerate(("s_max", "s_r")):
            ax = axes[i, j]
            for bnd, ls in (("periodic", "-"), ("walls", "--")):
                h = g[g.boundary == bnd]
                ev = h[h.variant == "event (exact)"][q]
                if len(ev):
                    ax.axhline(ev.mean(), color="0.6", lw=1, ls=ls)
                for v in show:
                    s = h[h.variant == v].groupby("n_levels")[q].agg(["mean", "std"])
                    if len(s) < 2:
                        continue
                    ax.errorbar(s.index, s["mean"], yerr=s["std"].fillna(0), ls=ls, marker="o",
                                ms=3, capsize=2, color=colors[v],
                                label=f"{v.replace('sweeps, ', '')} ({bnd})"
                                if j == 0 and i == 0 else None)
            ref = (PAPER_HOSTUN[q] if mat == "hostun" else
                   np.polyval(PAPER_SMAX if q == "s_max" else PAPER_SR, phi))
            ax.axhline(ref, color="k", lw=1, ls=":")
            ax.set_xscale("log")
            lv = sorted(rows[rows.protocol != "event"].n_levels.unique())
            ax.set_xticks(lv, [str(int(v)) for v in lv])
            ax.xaxis.set_minor_formatter(plt.NullFormatter())
            ax.set_xlabel("Pc levels")
            ax.set_ylabel("S_max" if q == "s_max" else "S_r")
            ax.set_title(("Hostun" if mat == "hostun" else f"AGM φ = {phi:.2f}")
                         + (" (paper dotted, event grey)" if j == 0 else ""), fontsize=9)
            ax.grid(True, which="both", alpha=0.25)
    fig.legend(loc="lower center", ncol=7, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    return save_figure(fig, path)


# ----------------------------------------------------------------------------- report
def findings(rows: pd.DataFrame, gap: pd.DataFrame, n: int) -> str:
    lines = []
    for lab, g in gap.groupby("group", sort=False):
        ev = rows[(rows.label == lab) & (rows.variant == "event (exact)")]
        on = g[g.variant == LABEL_ON].iloc[0]
        st = g[g.variant == "steps"].iloc[0]
        big = g[(g.variant.str.endswith(" off")) & ((g["dS_max vs all on"].abs() > 0.02)
                                                     | (g["dS_r vs all on"].abs() > 0.01))]
        parts = [f"{r['variant'].replace('sweeps, ', '')}: S_r {r['S_r']:.3f} "
                 f"({r['dS_r vs all on']:+.3f}), S_max {r['S_max']:.3f} "
                 f"({r['dS_max vs all on']:+.3f})" for _, r in big.iterrows()]
        lines.append(
            f"- {lab}: exact S_r {ev.s_r.mean():.3f}, S_max {ev.s_max.mean():.3f}; steps "
            f"{st.S_r:.3f}, {st.S_max:.3f}; sweeps all on S_r {on.S_r:.3f}, S_max "
            f"{on.S_max:.3f}, which closes {on['S_max gap closed']:.0%} of the S_max gap "
            f"between the exact curve and the paper (S_max - paper {on['S_max - paper']:+.3f}, "
            f"S_r - paper {on['S_r - paper']:+.3f}). Turned off alone, these move it by more "
            "than 0.02 in S_max or 0.01 in S_r: " + ("; ".join(parts) if parts else "none")
            + ".")
    return "\n".join(lines)


def render(rows, md, gap, n, meta) -> str:
    return "\n".join([
        "# The paper code's update scheme (`sweeps`) against the exact curves", "",
        "Which numbers are which: **'paper'** = the numerics of Sweijen et al. (2016) (Hostun "
        "S_r 0.14, S_max 0.90; AGM Eqs. 16-17), computed with their code's update scheme; "
        "**'event (exact)'** = the exact quasi-static answer of the same pore-unit model on our "
        "packings; **'steps'** = the paper's fixed Pc increments with trapping between levels; "
        "**'sweeps'** = the paper code's own scheme as read from its source "
        "(granpore.invasion.sweeps), all switches on, then each switch off in turn. Criteria: "
        "the code's (γ/r, inscribed throat, throat then body test); S does not depend on the "
        "factor. Cells: S_r ± sd / S_max ± sd over realisations (count); '=' marks a switch "
        "that cannot change anything on these networks (same kernel inputs, or the cap never "
        "reached), not rerun.", "",
        "Note: the persistent interface flag lets air cut off from its reservoir be displaced "
        "by water at a later level; this contradicts step (5) of the paper's Sect. 3.3 (\"no "
        "displacement of disconnected blobs\").", "",
        md["switch"], "", "## How much of the gap each variant closes "
        f"({n} levels)", "", md["gap"], "", findings(rows, gap, n), "",
        md["table1"], "", md["agm"], "", md["levels"], "",
        f"Invasion wall time summed over the {meta['runs']} process chains run on "
        f"{meta['networks']} networks: {meta['invasion_cpu_wall_s']:.0f} s (on 2 cores shared "
        f"with other jobs); this call {meta['wall_time_s']:.0f} s. Figure: sweeps_levels.png.",
        ""])


# ----------------------------------------------------------------------------- main
def main(argv=None) -> int:
    p = base_parser(__doc__.split("\n\n")[0], "results/sweeps")
    p.add_argument("--parts", default="hostun,agm", help="hostun, agm or both (default)")
    p.add_argument("--levels", default=None, help="Pc level counts (default 20,50,100,300; "
                   "--quick 20,50)")
    p.add_argument("--switch-levels", default=None,
                   help="levels of the switch table on every realisation (default 100; "
                        "--quick 20)")
    p.add_argument("--hostun-realisations", type=int, default=None, help="default 6 (quick 1)")
    p.add_argument("--agm-realisations", type=int, default=None, help="default 3 (quick 1)")
    p.add_argument("--agm-porosities", default=None, help="default 0.20,0.30,0.40 (quick 0.30)")
    p.add_argument("--analyse-only", action="store_true", help="tables from the kept rows")
    p.add_argument("--cached-only", action="store_true",
                   help="skip networks whose packing is not in the cache yet (no DEM here)")
    a = p.parse_args(argv)
    quick = a.quick
    out = output_dir(a.out)
    levels = [int(x) for x in (a.levels or ("20,50" if quick else "20,50,100,300")).split(",")]
    sw_levels = [int(x) for x in (a.switch_levels or ("20" if quick else "100")).split(",")]
    nh = a.hostun_realisations or (1 if quick else 6)
    na = a.agm_realisations or (1 if quick else 3)
    phis = [float(x) for x in (a.agm_porosities or ("0.30" if quick else "0.20,0.30,0.40"))
            .split(",")]
    parts = [x.strip() for x in a.parts.split(",")]
    timer = Timer()
    rows_dir = out / "rows"
    rows_dir.mkdir(exist_ok=True)
    if not a.analyse_only:
        cache = stage_cache(out, a.cache)
        todo = groups(quick, parts, nh, na, phis)
        print(f"sweeps study: {len(todo)} networks, levels {levels}, switch table at "
              f"{sw_levels}; cache {cache.root}", flush=True)
        first = set()
        for g in todo:
            gk = (g["material"], g["boundary"], g["phi"])
            f = rows_dir / (f"{g['material']}_{g['boundary']}_{g['phi']:.2f}_s{g['seed']}"
                            f"{'_quick' if quick else ''}.json")
            all_sw = gk not in first
            first.add(gk)
            if f.exists():
                continue
            if a.cached_only and not packing_cached(g["scene"], cache):
                print(f"  {f.stem}: packing not cached yet, skipped", flush=True)
                continue
            with timer("packing+network"):
                _, _, net, info = packing_and_network(g["scene"], cache)
            print(f"  {f.stem}: {net.n_pores} units (packing "
                  f"{'cached' if info['packing_cached'] else 'computed'}, network "
                  f"{'cached' if info['network_cached'] else 'computed'})", flush=True)
            with timer("invasion"):
                rows = measure(g, net, levels, sw_levels, all_sw)
            for r in rows:
                r["units"] = net.n_pores
                r["closed_throats"] = int((net.throat_radius <= 0).sum())
            f.write_text(json.dumps(rows))
    rows = pd.DataFrame([r for f in sorted(rows_dir.glob("*.json"))
                         if f.stem.endswith("_quick") == quick
                         for r in json.loads(f.read_text())])
    if rows.empty:
        print("no rows to analyse")
        return 1
    rows["label"] = [group_label(*k) for k in rows[["material", "boundary", "phi"]]
                     .itertuples(index=False)]
    write_csv(rows, out / "rows.csv")
    n = sw_levels[0]
    md = {"switch": write_table(switch_table(rows, n), out, "switch_table",
                                f"Switch table: S_r / S_max at {n} Pc levels")[2],
          "levels": write_table(levels_table(rows), out, "levels_table",
                                "S_r / S_max against the number of Pc levels")[2]}
    gap = gap_closed(rows, n)
    md["gap"] = write_table(gap, out, "gap_closed", None, ".3g")[2]
    md["table1"] = write_table(table1(rows, n), out, "table1_sweeps",
                               f"Table 1 (Hostun) with the code's criteria: event, steps and "
                               f"sweeps ({n} levels)")[2] if (rows.material == "hostun").any() \
        else ""
    md["agm"] = write_table(agm_phi_table(rows, n), out, "agm_phi",
                            f"AGM S_max(φ), S_r(φ): paper's Eqs. 16-17, event, steps and "
                            f"sweeps ({n} levels)")[2] if (rows.material == "agm").any() else ""
    fig = plot_levels(rows, out / "sweeps_levels.png")
    meta = {"workflow": "sweeps_study", "quick": quick, "levels": levels,
            "switch_levels": sw_levels, "parts": parts, "convention": dataclasses.asdict(CODE),
            "networks": int(rows.groupby(["material", "boundary", "phi", "seed"]).ngroups),
            "runs": int((~rows.same_by_construction).sum()),
            "invasion_cpu_wall_s": float(rows.wall_s.sum()), "wall_time_s": timer.total(),
            "section_wall_time_s": timer.times, "figure": fig.name, "run": run_info(),
            "paper_convention_note": "S identical to the paper preset "
                                     f"({get_convention('paper').name}): factor only"}
    write_metadata(out / "run.json", meta)
    report = render(rows, md, gap, n, meta)
    write_markdown(out / "report.md", report)
    print(report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
