"""Ring water in S (`ring_water=True`) on the cooperative study's packings: S_r and S_max with
the pendular water of the contacts counted.

    python workflows/ring_water_check.py --cache CACHE      # cached packings of cooperative_study

Hostun periodic seeds 1-2 and the equal-sphere pack seed 1 (4000 spheres; the packings of
workflows/cooperative_study.py through the stage cache); the unit network without
mechanisms, the `grains` preset (merged overlap:1, every mechanism) and `grains` at an
advancing angle of 30 degrees; primary drainage then main imbibition, exact event curves,
ring water on. The same variants without ring water are in results/cooperative/rows.csv.
Writes <out>/ring_water.csv (ring_final_imb / ring_final_dr: the ring water's share of S at
the end of each curve).
"""

from __future__ import annotations

import pandas as pd
from _common import base_parser, output_dir, packing_and_network, stage_cache
from cooperative_study import groups

from granpore.invasion import cooperative_geometry, run_processes
from granpore.network.merge import merge_pores


def main(argv=None) -> int:
    a = base_parser(__doc__.split("\n\n")[0], "results/cooperative").parse_args(argv)
    out = output_dir(a.out)
    cache = stage_cache(out, a.cache)
    gs = [g for g in groups() if (g["group"] == "Hostun periodic" and g["seed"] <= 2)
          or (g["group"] == "beads periodic" and g["seed"] == 1)]
    rows = []
    for g in gs:
        _, pk, net, _ = packing_and_network(g["scene"], cache, retry_walls=False)
        geo = cooperative_geometry(net, pk)
        m = merge_pores(net, "overlap:1", packing=pk)
        gm = cooperative_geometry(m, pk, unit_geometry=geo)
        ga = cooperative_geometry(m, pk, advancing_angle_deg=30.0)
        for name, nw, gg, mech, preset, th in (
                ("unit none", net, geo, "none", "paper", 0.0),
                ("grains", m, gm, "all", "grains", 0.0),
                ("grains θa 30", m, ga, "all", "grains", 30.0)):
            c = run_processes(nw, list(g["chain"]), preset=preset, cooperative=mech,
                              geometry=gg, advancing_angle_deg=th, ring_water=True)
            dr, im = c["primary_drainage"], c["main_imbibition"]
            rows.append((g["group"], g["seed"], name, True, dr.s_r, im.s_max,
                         im.stats.get("ring_water_final", 0.0),
                         dr.stats.get("ring_water_final", 0.0)))
            print(rows[-1], flush=True)
    df = pd.DataFrame(rows, columns=["group", "seed", "variant", "ring_water", "s_r", "s_max",
                                     "ring_final_imb", "ring_final_dr"])
    df.to_csv(out / "ring_water.csv", index=False)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
