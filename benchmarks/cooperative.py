"""Cost of cooperative imbibition against today's imbibition on the same network (prints).

    python benchmarks/cooperative.py              # 4000 spheres (the project's reference size)
    python benchmarks/cooperative.py --n 1000
    python benchmarks/cooperative.py --quick      # 300 spheres

Random polydisperse packing (network.testing.random_packing, porosity 0.40), measured in
this run: build_network (baseline of the geometry), the cooperative geometry
(`cooperative_geometry`, once per network and angle; and the merged network's from it),
today's imbibition (primary, and main after primary drainage; exact event curves) and the
cooperative engine on the same start states per mechanism set, unmerged and merged
(overlap:1). Every timed call follows a warm-up call (numba kernels compiled or loaded).
Ratios: engine / today's imbibition (the issue's target: within 2x), geometry / build. Per
cooperative run also its levels and trapping steps (pores the trapping examined), the
counts its cost follows.
The engine rows of one network and process are timed in rounds (today's, c, today's, d,
..., then again), and the best of --repeat rounds is reported: a slow spell of the machine
hits them alike, and every engine run follows today's (a run that follows another on the
same tables would find them in the cache). The engine keeps the start's support tree per
start (a primary imbibition always starts from the same phases), so the rounds after the
first reuse it; the column "1st" gives the ratio of a run that has to grow it (timed in
the same rounds, the kept trees dropped before each). The engine also builds its tables
(adjacency, per-half-edge thresholds, ring-merger records and sweep rows, the trees' keys)
once per network on the first run with a geometry, and keeps them with it: the line
"first run on a geometry" gives that run's time (a fresh copy of the geometry, best of 3,
ring merger on), a one-off beside the geometry's own cost.
"""

from __future__ import annotations

import argparse
import os
import pickle
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from granpore.invasion import cooperative_geometry, drainage, imbibition  # noqa: E402
from granpore.invasion.cooperative_engine import _drop_kept_starts  # noqa: E402
from granpore.network import build_network  # noqa: E402
from granpore.network.merge import merge_pores  # noqa: E402
from granpore.network.testing import random_packing  # noqa: E402


def best(fun, repeat):
    t = np.inf
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fun()
        t = min(t, time.perf_counter() - t0)
    return out, t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--repeat", type=int, default=9)
    a = ap.parse_args()
    n = 300 if a.quick else a.n
    small = random_packing(60, porosity=0.40, mean_radius=1e-4, seed=2)
    wnet = build_network(small, pore_radius=True)                      # warm-up: compile
    wg = cooperative_geometry(wnet, small)
    imbibition(wnet, cooperative="all", geometry=wg, initial=drainage(wnet))
    pk = random_packing(n, porosity=0.40, mean_radius=1e-4, seed=1)
    net, t_build = best(lambda: build_network(pk, pore_radius=True), 1)
    geo, t_geo = best(lambda: cooperative_geometry(net, pk), 1)
    merged = merge_pores(net, "overlap:1", packing=pk)
    geo_m, t_geo_m = best(lambda: cooperative_geometry(merged, pk, unit_geometry=geo), a.repeat)
    print(f"{n} spheres: {net.n_pores} units, {net.n_throats} throats; merged "
          f"{merged.n_pores} pores")
    print(f"build_network            {t_build:8.3f} s")
    print(f"cooperative geometry     {t_geo:8.3f} s  = {t_geo / t_build:6.1f} x build  "
          f"(parts: " + ", ".join(f"{k} {v:.2f}" for k, v in geo.timings.items()) + ")")
    print(f"  merged, reused         {t_geo_m:8.4f} s")
    print(f"{'network':9s} {'process':9s} {'mechanisms':10s} {'time [s]':>9s} "
          f"{'x today':>8s} {'S_max':>7s} {'snap-off':>8s} {'by (c)':>6s} {'levels':>7s} "
          f"{'trap steps':>10s} {'1st':>6s}")
    for label, nw, g in (("unit", net, geo), ("merged", merged, geo_m)):
        t_first = np.inf
        for _ in range(3):                   # a fresh copy carries no engine tables
            g_new = pickle.loads(pickle.dumps(g))
            t_first = min(t_first, best(lambda nw=nw, g_new=g_new: imbibition(
                nw, cooperative="all", geometry=g_new), 1)[1])
        dr = drainage(nw)
        for proc, init in (("primary", None), ("main", dr)):
            runs = {"today": lambda nw=nw, init=init: imbibition(nw, initial=init)}
            for mech in ("c", "d", "all"):
                runs[mech] = lambda nw=nw, init=init, g=g, mech=mech: imbibition(
                    nw, initial=init, cooperative=mech, geometry=g)
            for mech in ("c", "d", "all"):             # a run that grows its start's tree
                runs[mech + " 1st"] = lambda run=runs[mech], g=g: fresh(run, g)
            t, out = rounds(runs, a.repeat)
            if proc == "primary":
                print(f"{label}: first run on a geometry (engine tables built) {t_first:.4f} s "
                      f"= {t_first / t['today']:.0f} x today's primary imbibition, "
                      f"{t_first / (t_geo if label == 'unit' else t_geo_m):.2f} x the geometry")
            print(f"{label:9s} {proc:9s} {'today':10s} {t['today']:9.4f} {1.0:8.2f} "
                  f"{out['today'].s_max:7.3f}")
            for mech in ("c", "d", "all"):
                c = out[mech]
                print(f"{label:9s} {proc:9s} {mech:10s} {t[mech]:9.4f} "
                      f"{t[mech] / t['today']:8.2f} {c.s_max:7.3f} {c.stats['snap_off']:8d} "
                      f"{c.stats['filled_by_c']:6d} {c.stats['n_events']:7d} "
                      f"{c.stats['trap_search_steps']:10d} "
                      f"{t[mech + ' 1st'] / t['today']:6.2f}")


def fresh(run, geometry):
    """run() after dropping the start support trees the engine keeps with `geometry`'s
    tables (so that it grows its start's tree, as a first run on that start does)."""
    _drop_kept_starts(geometry)
    return run()


def rounds(runs: dict, repeat: int):
    """Best wall time [s] of each run over `repeat` rounds, every round timing each run once
    in turn (so that a slow spell of the machine hits them all alike), and each's result.
    The first run ("today") is timed again before every other one, so that each follows
    the same run (a run that follows one on the same tables finds them in the cache)."""
    t = dict.fromkeys(runs, np.inf)
    out = {}
    first = next(iter(runs))
    order = [n for name in runs if name != first for n in (first, name)]
    for _ in range(repeat):
        for name in order:
            t0 = time.perf_counter()
            out[name] = runs[name]()
            t[name] = min(t[name], time.perf_counter() - t0)
    return t, out

if __name__ == "__main__":
    main()
