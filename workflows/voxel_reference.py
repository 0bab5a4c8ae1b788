"""Voxel pore morphology (PoreSpy) beside granpore's unit network on one walled packing.

One 1000-sphere walled Hostun packing (the shipped hostun_phi039 scene at n = 1000, walls on
every face; one DEM through the stage cache), voxelised at several resolutions (voxels per mean
diameter); on each image PoreSpy's morphological primary drainage and main imbibition with
trapping (granpore.voxel), saturation over the void of the network's internal units; beside
them granpore's unit network (preset paper, exact event curves) on the same packing. Writes
results/voxel/: voxel_reference.csv/.md (S_max, S_r, entry Pc, Pc at S = 0.5 per method),
curves.csv (every curve), voxel_curves.png, run.json. Each resolution is kept in
results/voxel/per_resolution/ and reused, so resolutions can be added in later runs.

    python workflows/voxel_reference.py                   # 10, 20, 30 per diameter, 20 26-connected
    python workflows/voxel_reference.py --resolutions 40      # add 40 (about 1 GB per 1e7 voxels)
    python workflows/voxel_reference.py --quick               # 6 and 8 voxels per diameter

Needs PoreSpy: pip install "granpore[voxel]".
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    base_parser,
    output_dir,
    packing_and_network,
    stage_cache,
    write_json,
    write_table,
)

GAMMA = 0.072   # N/m


def metrics(dr_pc, dr_s, im_pc, im_s, im_s0) -> dict:
    """S_max, S_r, drainage entry Pc, Pc at S = 0.5 (drainage; imbibition where reached) and
    the imbibition Pc half-way between S_r and S_max, read the same way for every curve."""
    from granpore.voxel import entry_pc, pc_at_saturation

    s_r, s_max = float(dr_s[-1]), float(im_s[-1])
    return {"s_max": s_max, "s_r": s_r, "entry_pc_pa": entry_pc(dr_pc, dr_s, 1.0),
            "pc50_drainage_pa": pc_at_saturation(dr_pc, dr_s, 0.5, "drainage"),
            "pc50_imbibition_pa": pc_at_saturation(im_pc, im_s, 0.5, "imbibition", im_s0),
            "pc_mid_imbibition_pa": pc_at_saturation(im_pc, im_s, 0.5 * (s_r + s_max),
                                                     "imbibition", im_s0)}


def granpore_row(net, log=print) -> tuple[dict, list]:
    """granpore's unit network, preset paper: primary drainage, main imbibition."""
    import granpore as gp

    t = time.perf_counter()
    dr = gp.drainage(net, gamma=GAMMA, preset="paper")
    im = gp.imbibition(net, initial=dr)
    wall = time.perf_counter() - t
    row = {"method": "granpore unit network (paper)", "resolution": np.nan,
           **metrics(dr.pc, dr.saturation, im.pc, im.saturation, im.s_initial),
           "n_units_or_voxels": int(net.pore_internal.sum()), "wall_s": wall,
           "peak_rss_gb": np.nan}
    curves = [("granpore", "primary_drainage", dr.pc, dr.saturation),
              ("granpore", "main_imbibition", im.pc, im.saturation)]
    log(f"  granpore: S_r {dr.s_r:.3f}, S_max {im.s_max:.3f}, {wall:.1f} s")
    return row, curves


def voxel_run(pk, net, res: float, runs, conn: str = "min", log=print) -> dict:
    """One resolution (cached in per_resolution/res<R>.json + .npz; conn 'max': 26-connected
    phases, res<R>_conn26)."""
    from granpore.voxel import entry_pc, pc_at_saturation, voxel_curves

    tag = f"res{res:g}" + ("_conn26" if conn == "max" else "")
    jpath, npath = runs / f"{tag}.json", runs / f"{tag}.npz"
    if jpath.exists() and npath.exists():
        log(f"  {tag}: reused")
        return json.loads(jpath.read_text())
    t = time.perf_counter()
    dr, im, img = voxel_curves(pk, res, net, gamma=GAMMA, conn=conn)
    wall = time.perf_counter() - t
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6    # kB -> GB
    region_void = float(img.counted().sum()) * img.voxel_size ** 3
    label = f"voxel {res:g}/d" + (", 26-connected" if conn == "max" else "")
    row = {"method": label, "resolution": res, "conn": conn, "s_max": im.s_max, "s_r": dr.s_r,
           "entry_pc_pa": entry_pc(dr.pc, dr.saturation),
           "pc50_drainage_pa": pc_at_saturation(dr.pc, dr.saturation, 0.5, "drainage"),
           "pc50_imbibition_pa": pc_at_saturation(im.pc, im.saturation, 0.5, "imbibition"),
           "n_units_or_voxels": int(img.void.size), "wall_s": wall, "peak_rss_gb": rss,
           "s_r_box": float(dr.saturation_box[-1]), "s_max_box": float(im.saturation_box[-1]),
           "voxel_size_m": img.voxel_size, "porosity_image": img.porosity(),
           "region_void_m3": region_void,
           "network_internal_void_m3": float(net.pore_volume[net.pore_internal].sum()),
           "drainage_s": dr.stats["wall_s"], "imbibition_s": im.stats["wall_s"]}
    write_json(jpath, row)
    np.savez_compressed(npath, dr_pc=dr.pc, dr_s=dr.saturation, im_pc=im.pc,
                        im_s=im.saturation, dr_s_box=dr.saturation_box,
                        im_s_box=im.saturation_box)
    log(f"  {tag}: {img.shape} voxels, S_r {dr.s_r:.3f}, S_max {im.s_max:.3f}, "
        f"{wall:.0f} s, peak RSS {rss:.2f} GB")
    return row


def ball_vs_inscribed(pk, net, res: float = 20.0) -> dict:
    """The imbibition radius of each internal unit (r_i, the sphere tangent to its four
    spheres) against the largest ball centred in its voxels (the image's 2 gamma / r)."""
    from scipy.ndimage import maximum

    from granpore.voxel import distance_transform, network_region, voxelize

    img = voxelize(pk, res)
    lab = network_region(img, net, pk, labels=True)
    dt = distance_transform(img)
    units = np.flatnonzero(net.pore_internal)
    sel = img.void & (lab >= 0)
    ball = np.zeros(net.n_pores)
    ball[units] = maximum(dt[sel], lab[sel], index=units)
    ratio = ball[units] / net.pore_radius[units]
    vol = net.pore_volume[units]
    big = vol > 200 * img.voxel_size ** 3            # units resolved by >= 200 voxels
    return {"resolution": res, "n_units": int(big.sum()),
            "median_ball_over_r_i": float(np.median(ratio[big])),
            "void_share_ball_below_0.9_r_i": float(vol[big & (ratio < 0.9)].sum() / vol.sum()),
            "void_share_ball_above_1.1_r_i": float(vol[big & (ratio > 1.1)].sum() / vol.sum())}


def plot(curves, path) -> None:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    cmap = plt.get_cmap("viridis")
    vox = sorted({c[0] for c in curves if c[0] != "granpore"}, key=lambda s: float(s))
    for label, proc, pc, s in curves:
        if label == "granpore":
            kw = {"color": "k", "lw": 1.8, "drawstyle": "steps-post"}
            name = f"granpore network, {proc.replace('_', ' ')}"
        else:
            c = cmap(0.15 + 0.7 * vox.index(label) / max(len(vox) - 1, 1))
            kw = {"color": c, "lw": 1.1, "marker": ".", "ms": 3}
            name = f"voxel {label}/d, {proc.replace('_', ' ')}"
        kw["ls"] = "-" if "drainage" in proc else "--"
        ax.plot(s, pc, label=name, **kw)
    ax.set_yscale("log")
    ax.set_xlabel("water saturation S (internal units' void)")
    ax.set_ylabel("Pc [Pa]")
    ax.set_xlim(0, 1)
    ax.set_ylim(500, 2.5e4)
    ax.legend(fontsize=6.5, ncol=2, loc="upper center", bbox_to_anchor=(0.5, -0.13))
    ax.set_title("Walled Hostun packing, 1000 spheres: network vs pore morphology", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main(argv=None) -> int:
    p = base_parser(__doc__, "results/voxel")
    p.add_argument("--resolutions", default="10,20,30",
                   help="voxels per mean diameter, comma-separated (default 10,20,30)")
    p.add_argument("--n", type=int, default=1000, help="spheres (default 1000)")
    a = p.parse_args(argv)
    import pandas as pd

    import granpore as gp

    out = output_dir(a.out)
    runs = output_dir(out / "per_resolution")
    res_list = [6.0, 8.0] if a.quick else [float(x) for x in a.resolutions.split(",")]
    cache = stage_cache(out, a.cache)
    scene = gp.load_scene("hostun_phi039").replace(
        **{"packing.n_particles": int(a.n), "packing.boundary": "walls"})
    t0 = time.perf_counter()
    scene, pk, net, info = packing_and_network(scene, cache)
    print(f"packing {pk.n} spheres, box {pk.lengths[0] * 1e3:.3f} mm, "
          f"{int(net.pore_internal.sum())} internal units")
    g_row, curves = granpore_row(net)
    rows = [g_row]
    for res in res_list:
        voxel_run(pk, net, res, runs)
    if not a.quick:     # connectivity: the same image at 20 per d with 26-connected phases
        voxel_run(pk, net, 20.0, runs, conn="max")
    found = [json.loads(q.read_text()) | {"_path": q} for q in runs.glob("res*.json")]
    for row in sorted(found, key=lambda r: (r.get("conn", "min") == "max", r["resolution"])):
        jp = row.pop("_path")
        if a.quick != (row["resolution"] in (6.0, 8.0)):
            continue
        z = np.load(jp.with_suffix(".npz"))
        rows.append({**row, **metrics(z["dr_pc"], z["dr_s"], z["im_pc"], z["im_s"],
                                      float(z["dr_s"][-1]))})
        if row.get("conn", "min") == "max":
            continue            # in the table, not in the figure
        lab = f"{row['resolution']:g}"
        curves += [(lab, "primary_drainage", z["dr_pc"], z["dr_s"]),
                   (lab, "main_imbibition", z["im_pc"], z["im_s"])]
    diag = ball_vs_inscribed(pk, net, 8.0 if a.quick else 20.0)
    write_json(out / "ball_vs_inscribed.json", diag)
    print("largest voxel ball in each unit vs its r_i:", diag)
    df = pd.DataFrame(rows)
    cols = ["method", "s_max", "s_r", "entry_pc_pa", "pc50_drainage_pa", "pc50_imbibition_pa",
            "pc_mid_imbibition_pa", "s_max_box", "s_r_box", "n_units_or_voxels", "wall_s",
            "peak_rss_gb"]
    write_table(df[cols], out, "voxel_reference",
                title="Voxel pore morphology vs the unit network (walled, 1000 spheres)")
    long = pd.concat([pd.DataFrame({"method": lab, "process": proc, "pc_pa": pc,
                                    "saturation": s}) for lab, proc, pc, s in curves])
    long.to_csv(out / "curves.csv", index=False)
    plot(curves, out / "voxel_curves.png")
    write_json(out / "run.json", {"scene": scene.data, "packing_porosity_nominal":
                                  pk.nominal_porosity, "network_info": info,
                                  "gamma": GAMMA, "wall_s": time.perf_counter() - t0,
                                  "command": " ".join(["python"] + sys.argv)})
    print((out / "voxel_reference.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
