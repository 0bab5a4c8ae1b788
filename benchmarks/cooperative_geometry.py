"""Cost of the cooperative-imbibition geometry (prints; not a test).

    python benchmarks/cooperative_geometry.py            # 1000 spheres
    python benchmarks/cooperative_geometry.py --n 4000   # the project's reference size
    python benchmarks/cooperative_geometry.py --quick    # 300 spheres
    python benchmarks/cooperative_geometry.py --n 4000 --no-reference   # compiled path only

On a random polydisperse packing (network.testing.random_packing, porosity 0.40), measured
in this run: build_network (the baseline), today's primary imbibition (exact event curve,
timed after a warm-up call that compiles it),
and each part of `invasion.ring_geometry` -- the ring families of all unit edges, (a) Haines,
(b) two menisci, (c) meniscus-ring, (d) ring merger -- with the ratio of each to the build
and to the imbibition; for the compiled parts (ring families, (b), (c), (d)) also the numpy
reference they replaced ("old"; its speed-up and the largest relative difference of the
results, which agree to the reference's stopping tolerance; benchmarks/geometry_agreement.py
compares two versions of the compiled code part by part). The compiled kernels are
loaded (or compiled) by a warm-up call on a few units before timing. Also prints how often
cooperation acts: the share of units where (c) comes before (a), and the median merger
curvature.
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
    ap.add_argument("--no-reference", action="store_true",
                    help="skip the numpy reference (old) timings")
    a = ap.parse_args()
    n = 300 if a.quick else a.n
    th = np.radians(a.theta)
    build_network(random_packing(60, porosity=0.40, mean_radius=1e-4, seed=2))   # warm-up
    pk = random_packing(n, porosity=0.40, mean_radius=1e-4, seed=1)
    net, t_build = timed(build_network, pk)
    imbibition(net)                       # compiles the engine (numba) on first use
    _, t_imb = timed(imbibition, net)
    X, R, ok = rg.unit_spheres(net, pk)
    X, R = X[ok], R[ok]
    w = slice(0, 8)                       # warm-up: load/compile the ring kernels
    rg.meniscus_meniscus_curvature(X[w], R[w], max(th, 0.3))
    rg.meniscus_ring_curvature(X[w], R[w], th)
    rg.ring_merger_curvature(X[w], R[w], th)
    rings, t_r = timed(rg.UnitRings, X, R, th)
    ka, t_a = timed(rg.haines_curvature, X, R, th)
    kb, t_b = timed(rg.meniscus_meniscus_curvature, X, R, th)
    kc, t_c = timed(rg.meniscus_ring_curvature, X, R, th, rings=rings)
    kd, t_d = timed(rg.ring_merger_curvature, X, R, th, rings=rings)
    old = {}
    if not a.no_reference:
        rings_o, old["ring families"] = timed(rg.UnitRings, X, R, th, reference=True)
        kb_o, old["(b) two menisci"] = timed(rg.meniscus_meniscus_curvature_reference, X, R,
                                             th)
        kc_o, old["(c) meniscus-ring"] = timed(rg.meniscus_ring_curvature_reference, X, R, th,
                                               rings=rings_o)
        kd_o, old["(d) ring merger"] = timed(rg.ring_merger_curvature_reference, X, R, th,
                                             rings=rings_o)
    print(f"{n} spheres, {len(X)} units without walls, theta {a.theta} deg")
    print(f"baseline build_network {t_build:.2f} s, imbibition {t_imb:.3f} s")
    print(f"{'part':20s} {'new':>8s}     {'/build':>8s} {'/imbibition':>12s}"
          + ("" if a.no_reference else f" {'old':>9s} {'/build':>8s} {'old/new':>8s}"))
    for name, t in (("ring families", t_r), ("(a) Haines", t_a), ("(b) two menisci", t_b),
                    ("(c) meniscus-ring", t_c), ("(d) ring merger", t_d)):
        line = f"{name:20s} {t:8.2f} s   x{t / t_build:7.2f}  x{t / t_imb:10.1f}"
        if name in old:
            line += f" {old[name]:8.2f} s x{old[name] / t_build:7.2f} x{old[name] / t:7.1f}"
        print(line)
    total = t_r + t_a + t_b + t_c + t_d
    line = f"{'all geometry':20s} {total:8.2f} s   x{total / t_build:7.2f}  x{total / t_imb:10.1f}"
    if old:
        tot_o = total - t_r - t_b - t_c - t_d + sum(old.values())
        line += f" {tot_o:8.2f} s x{tot_o / t_build:7.2f} x{tot_o / total:7.1f}"
    print(line)
    if old:
        for name, new_v, old_v in (("(b)", kb, kb_o), ("(c)", kc, kc_o), ("(d)", kd, kd_o)):
            same = np.array_equal(np.isnan(new_v), np.isnan(old_v))
            f = np.isfinite(old_v) & np.isfinite(new_v)
            rel = np.max(np.abs(new_v[f] - old_v[f]) / np.abs(old_v[f])) if f.any() else 0.0
            print(f"{name} new vs old: same NaN pattern {same}, largest relative difference "
                  f"{rel:.1e}")
    Rm = float(np.mean(R))
    kc_u = np.max(np.nan_to_num(kc.reshape(len(X), -1), nan=-np.inf), 1)
    print(f"units with (c) before (a): {np.mean(kc_u > ka):.3f}; with (b) before (a): "
          f"{np.mean(np.isfinite(kb).any(1)):.3f}")
    print(f"median kappa*Rmean: (a) {np.nanmedian(ka) * Rm:.3f}, (d) {np.nanmedian(kd) * Rm:.3f}")


if __name__ == "__main__":
    main()
