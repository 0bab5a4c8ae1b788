"""Cost of the cooperative-imbibition geometry (prints; not a test).

    python benchmarks/cooperative_geometry.py            # 1000 spheres
    python benchmarks/cooperative_geometry.py --n 4000   # the project's reference size
    python benchmarks/cooperative_geometry.py --quick    # 300 spheres

On a random polydisperse packing (network.testing.random_packing, porosity 0.40), measured
in this run: build_network (the baseline), today's primary imbibition (exact event curve,
timed after a warm-up call that compiles it),
and each part of `invasion.ring_geometry` -- the ring families of all unit edges, (a) Haines,
(b) two menisci, (c) meniscus-ring, (d) ring merger -- with the ratio of each to the build
and to the imbibition. Also prints how often cooperation acts: the share of units where (c)
comes before (a), and the median merger curvature.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from granpore.invasion import imbibition  # noqa: E402
from granpore.invasion import ring_geometry as rg  # noqa: E402
from granpore.network import build_network  # noqa: E402
from granpore.network.testing import random_packing  # noqa: E402


def timed(fun, *args, **kw):
    t = time.perf_counter()
    out = fun(*args, **kw)
    return out, time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--theta", type=float, default=0.0, help="contact angle [deg]")
    a = ap.parse_args()
    n = 300 if a.quick else a.n
    th = np.radians(a.theta)
    pk = random_packing(n, porosity=0.40, mean_radius=1e-4, seed=1)
    net, t_build = timed(build_network, pk)
    imbibition(net)                       # compiles the engine (numba) on first use
    _, t_imb = timed(imbibition, net)
    X, R, ok = rg.unit_spheres(net, pk)
    X, R = X[ok], R[ok]
    rings, t_r = timed(rg.UnitRings, X, R, th)
    ka, t_a = timed(rg.haines_curvature, X, R, th)
    kb, t_b = timed(rg.meniscus_meniscus_curvature, X, R, th)
    kc, t_c = timed(rg.meniscus_ring_curvature, X, R, th, rings=rings)
    kd, t_d = timed(rg.ring_merger_curvature, X, R, th, rings=rings)
    print(f"{n} spheres, {len(X)} units without walls, theta {a.theta} deg")
    print(f"baseline build_network {t_build:.2f} s, imbibition {t_imb:.2f} s")
    for name, t in (("ring families", t_r), ("(a) Haines", t_a), ("(b) two menisci", t_b),
                    ("(c) meniscus-ring", t_c), ("(d) ring merger", t_d)):
        print(f"{name:20s} {t:8.2f} s   x{t / t_build:7.1f} build   x{t / t_imb:8.1f} imbibition")
    total = t_r + t_a + t_b + t_c + t_d
    print(f"{'all geometry':20s} {total:8.2f} s   x{total / t_build:7.1f} build   "
          f"x{total / t_imb:8.1f} imbibition")
    Rm = float(np.mean(R))
    kc_u = np.max(np.nan_to_num(kc.reshape(len(X), -1), nan=-np.inf), 1)
    print(f"units with (c) before (a): {np.mean(kc_u > ka):.3f}; with (b) before (a): "
          f"{np.mean(np.isfinite(kb).any(1)):.3f}")
    print(f"median kappa*Rmean: (a) {np.nanmedian(ka) * Rm:.3f}, (d) {np.nanmedian(kd) * Rm:.3f}")


if __name__ == "__main__":
    main()
