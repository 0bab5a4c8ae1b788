"""Merged pores: S_max, S_r, alpha and n, unmerged vs each merge criterion over its constant.

    python workflows/merge_study.py --cache CACHE      # cached packings; DEM for the missing ones
    python workflows/merge_study.py --cache CACHE --cached-only   # only those already cached
    python workflows/merge_study.py --analyse-only     # tables and figure from rows.csv

Packings and networks: the groups of workflows/sweeps_study.py (Hostun sand, 4000 spheres,
porosity 0.39, periodic and walled, 6 realisations; AGM phi = 0.20, 0.30, 0.40, periodic and
walled, 3 realisations), through the stage cache (a packing not cached is compacted first,
minutes each; --cached-only skips it).
On every network: the unit network and `granpore.network.merge.merge_pores` with the throat
criterion r_ij >= c min(r_i, r_j) (c = 0.75 ... 0.95; 0.85 the default from the lattices) and
the inscribed-sphere overlap criterion |c_i - c_j| < f (r_i + r_j) (f = 0.5 ... 1.25; 1 the
default), cap 20 units per pore, body radius = largest member r_i; at the defaults also the
body radius (3V/4 pi)^(1/3) ("sphere") and caps of 10, 40 and none ("uncapped": what the cap
prevents). at_cap: the share of the units that sit in pores of exactly the cap. Exact event
curves, preset `paper`: Hostun primary drainage then main imbibition, AGM primary imbibition
then main drainage; Van Genuchten alpha and n of both curves by
granpore.vangenuchten.fit_van_genuchten.

Writes to --out (default results/merge): rows.csv (one row per network and variant),
merge_table.{csv,md} (mean +- sd per group and variant), merge_defaults.{csv,md} (S_max and
S_r of every group at the default constants), merge_smax.png, run.json.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from _common import (  # noqa: E402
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
from hostun_validation import fit as vg_fit  # noqa: E402
from sweeps_study import groups, packing_cached  # noqa: E402

from granpore.invasion import run_processes  # noqa: E402
from granpore.network.merge import merge_pores  # noqa: E402

THROAT = (0.75, 0.80, 0.85, 0.90, 0.95)
OVERLAP = (0.5, 0.75, 1.0, 1.25)


def variants():
    yield "unmerged", None, {}
    for c in THROAT:
        yield f"throat:{c:g}", f"throat:{c:g}", {}
    for f in OVERLAP:
        yield f"overlap:{f:g}", f"overlap:{f:g}", {}
    yield "throat:0.85 sphere", "throat:0.85", {"body_radius": "sphere"}
    yield "overlap:1 sphere", "overlap:1", {"body_radius": "sphere"}
    for cap in (10, 40, 10**9):
        name = "uncapped" if cap == 10**9 else f"cap {cap}"
        yield f"throat:0.85 {name}", "throat:0.85", {"max_units": cap}
        yield f"overlap:1 {name}", "overlap:1", {"max_units": cap}


def fit(curve) -> tuple[float, float]:
    """(alpha, n) of the curve's Van Genuchten fit (NaN when it cannot be fitted)."""
    return vg_fit(curve)[:2]


def measure(g: dict, pk, net) -> list[dict]:
    chain = list(g["chain"])
    key = {k: g[k] for k in ("material", "boundary", "phi", "seed")}
    rows = []
    for name, crit, kw in variants():
        t = time.perf_counter()
        m = net if crit is None else merge_pores(net, crit, packing=pk, **kw)
        t_merge = time.perf_counter() - t
        md = m.metadata.get("merge", {})
        cs = run_processes(m, chain)
        dr = cs[[p for p in chain if p.endswith("drainage")][0]]
        im = cs[[p for p in chain if p.endswith("imbibition")][0]]
        a_dr, n_dr = fit(dr)
        a_im, n_im = fit(im)
        rows.append({**key, "variant": name, "units": net.n_pores, "pores": m.n_pores,
                     "units_per_pore": md.get("units_per_internal_pore_mean", 1.0),
                     "largest_share": md.get("largest_pore_share",
                                             float(net.pore_volume[net.pore_internal].max()
                                                   / net.pore_volume[net.pore_internal].sum())),
                     "max_units": md.get("units_per_pore_max", 1),
                     "refused_by_cap": md.get("refused_by_cap", 0),
                     "at_cap": md.get("units_in_pores_at_cap", 0.0),
                     "s_r": dr.s_r, "s_max": im.s_max, "alpha_dr": a_dr, "n_dr": n_dr,
                     "alpha_imb": a_im, "n_imb": n_im, "merge_s": t_merge,
                     "build_s": net.metadata.get("timings", {}).get("total", np.nan)})
    r = {x["variant"]: x for x in rows}
    print(f"    {g['material']} {g['boundary']} {g['phi']} seed {g['seed']}: S_max unmerged "
          f"{r['unmerged']['s_max']:.3f}, throat:0.85 {r['throat:0.85']['s_max']:.3f} "
          f"({r['throat:0.85']['units_per_pore']:.2f} u/p), overlap:1 "
          f"{r['overlap:1']['s_max']:.3f}", flush=True)
    return rows


def label(material, boundary, phi) -> str:
    return f"Hostun {boundary}" if material == "hostun" else f"AGM {phi:.2f} {boundary}"


COLS = (("units_per_pore", 2), ("largest_share", 4), ("at_cap", 2), ("s_max", 3), ("s_r", 3),
        ("alpha_dr", 3), ("n_dr", 2), ("alpha_imb", 3), ("n_imb", 2))


def table(rows: pd.DataFrame) -> pd.DataFrame:
    out = []
    order = [v for v, _, _ in variants()]
    for lab in dict.fromkeys(rows.label):
        for v in order:
            h = rows[(rows.label == lab) & (rows.variant == v)]
            if h.empty:
                continue
            r = {"group": lab, "variant": v, "n": len(h)}
            for c, d in COLS:
                vals = h[c].dropna()
                r[c] = fmt_pm(*mean_sd(vals), digits=d) if len(vals) else "—"
            out.append(r)
    return pd.DataFrame(out)


def defaults_table(rows: pd.DataFrame) -> pd.DataFrame:
    """S_max and S_r (mean ± sd) of every group at the default constants."""
    out = []
    for lab in dict.fromkeys(rows.label):
        r = {"group": lab, "n": int((rows[(rows.label == lab)].variant == "unmerged").sum())}
        for v in ("unmerged", "throat:0.85", "overlap:1", "throat:0.85 sphere",
                  "throat:0.85 uncapped", "overlap:1 uncapped"):
            h = rows[(rows.label == lab) & (rows.variant == v)]
            r[f"{v}: S_max / S_r"] = (f"{fmt_pm(*mean_sd(h.s_max))} / {fmt_pm(*mean_sd(h.s_r))}"
                                      if len(h) else "—")
        out.append(r)
    return pd.DataFrame(out)


def figure(rows: pd.DataFrame, path: Path) -> Path:
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, crit, consts in ((axes[0], "throat", THROAT), (axes[1], "overlap", OVERLAP)):
        for lab in dict.fromkeys(rows.label):
            base = rows[(rows.label == lab) & (rows.variant == "unmerged")].s_max
            m = [base.mean()]
            s = [base.std(ddof=1) if len(base) > 1 else 0.0]
            for c in consts:
                h = rows[(rows.label == lab) & (rows.variant == f"{crit}:{c:g}")].s_max
                m.append(h.mean())
                s.append(h.std(ddof=1) if len(h) > 1 else 0.0)
            x = np.arange(len(m))
            ax.errorbar(x, m, yerr=s, marker="o", capsize=3, label=lab)
        ax.set_xticks(np.arange(len(consts) + 1), ["unit"] + [f"{c:g}" for c in consts])
        ax.set_xlabel("c (r_ij >= c min(r_i, r_j))" if crit == "throat"
                      else "f (|c_i - c_j| < f (r_i + r_j))")
        ax.set_title(f"{crit} criterion (cap 20 units)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("S_max (end of imbibition)")
    axes[1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)


def main(argv=None) -> int:
    p = base_parser(__doc__.split("\n\n")[0], "results/merge")
    p.add_argument("--analyse-only", action="store_true", help="tables from rows.csv")
    p.add_argument("--limit", type=int, default=None, help="first N networks only")
    p.add_argument("--cached-only", action="store_true",
                   help="skip networks whose packing is not in the cache (no DEM here)")
    a = p.parse_args(argv)
    out = output_dir(a.out)
    t0 = time.perf_counter()
    if not a.analyse_only:
        cache = stage_cache(out, a.cache)
        gs = groups(False, ["hostun", "agm"], 6, 3, (0.20, 0.30, 0.40))
        rows = []
        for g in gs[:a.limit]:
            cached = packing_cached(g["scene"], cache)
            if not cached and a.cached_only:
                print(f"    skip {g['material']} {g['boundary']} {g['phi']} seed {g['seed']}: "
                      "packing not cached (--cached-only)", flush=True)
                continue
            _, pk, net, _ = packing_and_network(g["scene"], cache, retry_walls=not cached)
            rows.extend(measure(g, pk, net))
            write_csv(pd.DataFrame(rows), out / "rows.csv")
    rows = pd.read_csv(out / "rows.csv")
    rows["label"] = [label(*k) for k in rows[["material", "boundary", "phi"]]
                     .itertuples(index=False)]
    write_table(table(rows), out, "merge_table", "Merged pores: mean ± sd over realisations")
    write_table(defaults_table(rows), out, "merge_defaults",
                "S_max / S_r at the default constants (mean ± sd over realisations)")
    figure(rows, out / "merge_smax.png")
    ratio = rows[rows.variant != "unmerged"].merge_s / rows[rows.variant != "unmerged"].build_s
    write_metadata(out / "run.json", {**run_info(), "wall_s": time.perf_counter() - t0,
                                      "merge_over_build_mean": float(ratio.mean()),
                                      "merge_over_build_max": float(ratio.max())})
    print(f"wrote {out}; merge/build time ratio mean {ratio.mean():.3f} max {ratio.max():.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
