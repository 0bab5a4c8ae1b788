"""Old-vs-new agreement of the cooperative-imbibition geometry across code versions (prints;
not a test): dump every part of `invasion.ring_geometry` on the benchmark packing with one
version, compare with another.

    python benchmarks/geometry_agreement.py --save old.npz        # on the old version
    python benchmarks/geometry_agreement.py --compare old.npz     # on the new version

Parts: the ring families (kappa_max, kappa_inf, log_lo, log_hi, gapped), the inversion
(r1 and beta of every edge ring at a few curvatures), (a) Haines, (b) two menisci,
(c) meniscus-ring, (d) ring merger and the ring water, at theta = 0 and 20 degrees, on the
units of `benchmarks/cooperative_geometry.py`'s packing (random_packing, seed 1). Prints per
part whether the NaN (and inf) patterns are identical and the largest relative difference.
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

from granpore.invasion import ring_geometry as rg  # noqa: E402
from granpore.network import build_network  # noqa: E402
from granpore.network.testing import random_packing  # noqa: E402


def parts(n: int) -> dict[str, np.ndarray]:
    """Every result of the geometry on the n-sphere benchmark packing, by name."""
    pk = random_packing(n, porosity=0.40, mean_radius=1e-4, seed=1)
    net = build_network(pk)
    X, R, ok = rg.unit_spheres(net, pk)
    X, R = X[ok], R[ok]
    Rm = float(np.mean(R))
    out = {"kappa scale": np.array(1.0 / Rm)}
    for deg in (0.0, 20.0):
        th = np.radians(deg)
        tag = f"theta{deg:g}"
        t0 = time.perf_counter()
        rings = rg.UnitRings(X, R, th)
        for name in ("kappa_max", "kappa_inf", "log_lo", "log_hi", "gapped"):
            out[f"{tag} families {name}"] = np.stack(
                [getattr(e, name) for e in rings.edges], 1).astype(float)
        for kr in (-0.5, 0.3, 2.0):
            kap = np.full(len(X), kr / Rm)
            for j, e in enumerate(rings.edges):
                st = e.at(kap, strict=False)
                for q in ("r1", "beta1", "beta2"):
                    out[f"{tag} inversion k{kr:g} edge{j} {q}"] = st[q]
            out[f"{tag} ring water k{kr:g}"] = rg.ring_water_in_units(
                X, R, kap, np.ones((len(X), 6), bool), th, rings=rings)
        out[f"{tag} (a) Haines"] = rg.haines_curvature(X, R, th)
        out[f"{tag} (b) two menisci"] = rg.meniscus_meniscus_curvature(X, R, th)
        out[f"{tag} (c) meniscus-ring"] = rg.meniscus_ring_curvature(X, R, th, rings=rings)
        out[f"{tag} (d) ring merger"] = rg.ring_merger_curvature(X, R, th, rings=rings)
        out[f"{tag} edge_ring_limits"] = rg.edge_ring_limits(X, R, th)
        print(f"{tag}: {time.perf_counter() - t0:.1f} s", flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=1000)
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--save", type=Path)
    g.add_argument("--compare", type=Path)
    a = ap.parse_args()
    new = parts(a.n)
    if a.save:
        np.savez_compressed(a.save, **new)   # the file is written for comparison only
        print(f"saved {len(new)} arrays to {a.save}")
        return
    old = dict(np.load(a.compare))
    worst = 0.0
    groups: dict[str, tuple[bool, float]] = {}
    for name, v_old in old.items():
        if name == "kappa scale":
            continue
        v_new = new[name]
        same = (v_new.shape == v_old.shape
                and np.array_equal(np.isnan(v_new), np.isnan(v_old))
                and np.array_equal(v_new[np.isinf(v_new)], v_old[np.isinf(v_old)]))
        f = np.isfinite(v_old) & np.isfinite(v_new)
        d = np.abs(v_new[f] - v_old[f])
        s = np.abs(v_old[f])
        rel = float(np.max(np.where(d == 0, 0.0, d / np.maximum(s, 1e-300)))) if f.any() else 0.0
        # curvatures [1/m] also against the scale 1 / R (a root near kappa = 0 is fixed
        # only to rounding of asinh(kappa R), not relative to itself)
        cv = "(" in name or "families kappa" in name or "limits" in name
        rel_s = (float(np.max(d / np.maximum(s, old["kappa scale"]))) if cv and f.any()
                 else rel)
        key = " ".join(w for w in name.split()
                       if not (w.startswith("edge") and w[4:].isdigit())
                       and not (w.startswith("k") and w[1:2] in "-0123456789" and len(w) > 1))
        s0, r0, q0 = groups.get(key, (True, 0.0, 0.0))
        groups[key] = (s0 and same, max(r0, rel), max(q0, rel_s))
        worst = max(worst, rel)
    print(f"{'part':36s} {'same NaN/inf':>12s} {'largest rel. diff':>18s} "
          f"{'(kappa: vs max(|kappa|, 1/R))':>30s}")
    for key, (same, rel, rel_s) in groups.items():
        print(f"{key:36s} {same!s:>12s} {rel:18.1e} {rel_s:30.1e}")
    print(f"all parts: identical patterns {all(g[0] for g in groups.values())}, "
          f"largest relative difference {worst:.1e}")


if __name__ == "__main__":
    main()
