"""Benchmark: merging pores (granpore.network.merge) against the network build it follows.

    python benchmarks/merge.py                      # 4k, 40k, 100k particles
    python benchmarks/merge.py --sizes 4000,400000  # any sizes
    python benchmarks/merge.py --dump packing.dump  # a real DEM packing as well

For each size, in the same process: build_network (with pore radii, without MS-P radii: the
least a merge needs, so the strictest baseline) of a synthetic
polydisperse packing (granpore.network.testing.random_packing, porosity 0.38: no DEM), then
merge_pores with the throat criterion (0.85) and the overlap criterion (1.0, which also
computes every inscribed-sphere centre). Prints CPU seconds (the machine is shared) of each,
the ratio merge / build (the target: <= 0.5 at 4000 particles) and the merge time per unit
against the smallest size (flat per unit = O(N); the sort makes it O(N log N) at worst).
The first merge of the process compiles (or loads) the union-find kernel: it is run once on
a small network before timing.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from granpore.network.build import build_network  # noqa: E402
from granpore.network.merge import merge_pores  # noqa: E402
from granpore.network.testing import random_packing  # noqa: E402


def cpu(f):
    t0 = time.process_time()
    out = f()
    return out, time.process_time() - t0


def one(pk, label: str) -> dict:
    # the smallest build merging needs (pore radii, no MS-P radii): the strictest baseline
    net, t_build = cpu(lambda: build_network(pk, pore_radius=True))
    row = {"case": label, "particles": pk.n, "units": net.n_pores, "build_s": t_build}
    for crit in ("throat", "overlap"):
        m, t = cpu(lambda c=crit: merge_pores(net, c, packing=pk))
        md = m.metadata["merge"]
        row[f"{crit}_s"] = t
        row[f"{crit}_ratio"] = t / t_build
        row[f"{crit}_units_per_pore"] = md["units_per_internal_pore_mean"]
        row[f"{crit}_largest_share"] = md["largest_pore_share"]
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="4000,40000,100000")
    p.add_argument("--dump", default=None, help="a packing file (LAMMPS dump or x y z r)")
    p.add_argument("--json", default=None, help="also write the rows here")
    a = p.parse_args(argv)
    warm = random_packing(300, porosity=0.38, seed=1)
    wn = build_network(warm, pore_radius=True)
    merge_pores(wn, "throat")
    merge_pores(wn, "overlap", packing=warm)
    rows = []
    if a.dump:
        from granpore.packing.io import read_packing

        rows.append(one(read_packing(a.dump), os.path.basename(a.dump)))
    for n in (int(x) for x in a.sizes.split(",")):
        rows.append(one(random_packing(n, porosity=0.38, seed=2), "random_packing"))
    base = next((r for r in rows if r["case"] == "random_packing"), rows[0])
    print(f"{'case':16s} {'N':>8s} {'units':>9s} {'build s':>8s} {'throat s':>9s} "
          f"{'ratio':>6s} {'overlap s':>9s} {'ratio':>6s} {'us/unit':>8s} {'rel':>5s} "
          f"{'u/pore':>6s} {'largest':>8s}")
    for r in rows:
        per = r["throat_s"] / r["units"] * 1e6
        rel = per / (base["throat_s"] / base["units"] * 1e6)
        print(f"{r['case']:16s} {r['particles']:8d} {r['units']:9d} {r['build_s']:8.2f} "
              f"{r['throat_s']:9.3f} {r['throat_ratio']:6.3f} {r['overlap_s']:9.3f} "
              f"{r['overlap_ratio']:6.3f} {per:8.2f} {rel:5.2f} "
              f"{r['throat_units_per_pore']:6.2f} {r['throat_largest_share']:8.2e}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
