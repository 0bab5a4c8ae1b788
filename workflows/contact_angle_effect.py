"""The effect of contact angles on one cached Hostun network: S_r, S_max, alpha and n.

    python workflows/contact_angle_effect.py [--cache DIR] [--seed 1] [--angle 30]
        [--boundary periodic|walls]

Takes the Hostun scene of workflows/sweeps_study.py (4000 spheres, porosity 0.39) and its
packing and network from the stage cache (a packing not cached is compacted first, a few
minutes; --cached-only makes that an error), then runs primary drainage + main imbibition
(event curves) with
theta_r and theta_a in {0, ANGLE} under the `paper` preset (tube rule on the inscribed
radii: uniform factors) and the `yade` preset (MS-P radii, rebuilt at theta_r), and prints
one row per case. A thin user of the public API (run_processes, build_network).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from _common import packing_and_network, stage_cache  # noqa: E402
from hostun_validation import fit  # noqa: E402
from sweeps_study import HOSTUN, groups, packing_cached  # noqa: E402

from granpore.invasion import run_processes  # noqa: E402
from granpore.network.build import build_network  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache", default=None, help="stage cache holding the packing")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--angle", type=float, default=30.0, help="theta [deg] of the wet cases")
    ap.add_argument("--boundary", default="periodic", choices=["periodic", "walls"])
    ap.add_argument("--cached-only", action="store_true", help="never start the DEM")
    a = ap.parse_args(argv)
    g = next(x for x in groups(False, ["hostun"], a.seed, 0, [])
             if x["boundary"] == a.boundary and x["seed"] == a.seed)
    cache = stage_cache(Path("."), a.cache)
    if a.cached_only and not packing_cached(g["scene"], cache):
        print(f"no cached packing for the Hostun {a.boundary} seed {a.seed} scene in "
              f"{cache.root}; --cached-only: no DEM here", file=sys.stderr)
        return 2
    _, pk, net0, _ = packing_and_network(g["scene"], cache)
    t = time.perf_counter()
    net_t = build_network(pk, msp=True, receding_angle_deg=a.angle,
                          saturation_region="internal")
    print(f"Hostun {a.boundary} seed {a.seed}: {net0.n_pores} units; MS-P network at "
          f"theta_r = {a.angle:g} deg built in {time.perf_counter() - t:.1f} s")
    print(f"{'preset':7s} {'th_r':>5s} {'th_a':>5s} {'S_r':>7s} {'S_max':>7s} "
          f"{'alpha_dr':>10s} {'n_dr':>6s} {'alpha_im':>10s} {'n_im':>6s}")
    for preset in ("paper", "yade"):
        for th_r, th_a in ((0.0, 0.0), (a.angle, 0.0), (0.0, a.angle), (a.angle, a.angle)):
            net = net_t if (preset == "yade" and th_r) else net0
            cs = run_processes(net, HOSTUN, preset=preset, receding_angle_deg=th_r,
                               advancing_angle_deg=th_a)
            dr, im = cs["primary_drainage"], cs["main_imbibition"]
            a_d, n_d, _ = fit(dr)
            a_i, n_i, _ = fit(im)
            print(f"{preset:7s} {th_r:5g} {th_a:5g} {dr.s_r:7.4f} {im.s_max:7.4f} "
                  f"{a_d:10.4g} {n_d:6.3f} {a_i:10.4g} {n_i:6.3f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
