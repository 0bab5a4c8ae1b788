"""Numerical stability of the DEM driver: the matrix of the issue, as a table.

    python workflows/dem_stability.py            # N = 200 spheres per case
    python workflows/dem_stability.py --n 100    # smaller
    python workflows/dem_stability.py --quick    # N = 60, fewer moduli

Every case must either converge (porosity within tolerance, pressure on target, unbalanced
force below threshold, no lost atoms) or stop with a named granpore error. Anything else (a
LAMMPS crash, NaN, a porosity outside tolerance without an error) is a FAILURE.

Cases: Young's modulus 1e5 ... 1e10 Pa without and with density scaling (s = E / 1e5, so the
Rayleigh time step stays that of E = 1e5), Q = 40 (radii x 4), porosity 0.10 (large overlaps
of soft swollen spheres, pressure raised automatically from 2500 Pa), sd/mean = 0.5, N = 50,
frictionless walls; and inputs that must give a clear error (unreachable targets, a time step
far too large, a too dense initial cloud). Prints a markdown table; the README takes it.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

from granpore.packing.lammps_driver import DEMError, make_packing  # noqa: E402
from granpore.scene import from_dict  # noqa: E402


def scene(n: int, **kw):
    d = {"name": "stability", "seed": 5,
         "material": {"absorption_ratio": 5.0, "youngs_modulus": 1e5, "poisson_ratio": 0.5,
                      "friction_deg": 50.0,
                      "psd": {"kind": "normal", "mean": 150e-6, "sd": 30e-6,
                              "min_radius": 60e-6}},
         "packing": {"n_particles": n, "porosity": 0.38, "pressure": 200.0,
                     "porosity_tolerance": 0.005}}
    for k, v in kw.items():
        node = d
        *path, last = k.split(".")
        for part in path:
            node = node.setdefault(part, {})
        node[last] = v
    return from_dict(d)


def cases(n: int, quick: bool):
    moduli = [1e5, 1e7, 1e9] if quick else [1e5, 1e6, 1e7, 1e8, 1e9, 1e10]
    out = []
    for e in moduli:
        # 0.38 at 200 Pa: reachable for every modulus (soft: 0.41 at 50 deg, 0.30 at 0 deg;
        # rigid limit: ~0.46 at 50 deg, ~0.365 at 0 deg)
        for s in ([1.0] if e == 1e5 else [1.0, e / 1e5]):
            out.append((f"E={e:.0e} s={s:.0e}", "converge",
                        {"material.youngs_modulus": e, "packing.density_scaling": s}))
    out += [
        ("Q=40 (radii x4)", "converge", {"material.absorption_ratio": 40.0}),
        ("porosity 0.10, auto P", "converge",
         {"packing.porosity": 0.10, "packing.pressure": 2500.0, "packing.auto_pressure": True}),
        ("sd/mean=0.5, porosity 0.34", "converge",
         {"material.psd.sd": 75e-6, "material.psd.min_radius": 30e-6,
          "packing.porosity": 0.34}),
        ("N=50", "converge", {"packing.n_particles": 50}),
        ("walls, porosity 0.42", "converge",
         {"packing.boundary": "walls", "packing.porosity": 0.42}),
        ("void porosity 0.30 at 1000 Pa", "converge",
         {"packing.porosity": 0.30, "packing.pressure": 1000.0,
          "packing.porosity_definition": "void", "packing.auto_pressure": True}),
        ("target 0.25 at 100 Pa", "error", {"packing.porosity": 0.25, "packing.pressure": 100.0}),
        ("target 0.48 (too loose)", "error", {"packing.porosity": 0.48}),
        ("E=1e9, target 0.33", "error",
         {"material.youngs_modulus": 1e9, "packing.porosity": 0.33,
          "packing.density_scaling": 1e4}),
        ("timestep_factor 1.0, e=0.3", "error or converge", {"packing.timestep_factor": 1.0}),
        ("initial solid fraction 0.5", "error", {"packing.initial_solid_fraction": 0.5}),
    ]
    return out


def run_case(name: str, expect: str, changes: dict, n: int) -> dict:
    ch = dict(changes)
    nn = ch.pop("packing.n_particles", n)
    s = scene(nn, **ch)
    t = time.perf_counter()
    row = {"case": name, "N": nn, "expect": expect}
    try:
        p = make_packing(s)
    except DEMError as exc:
        row.update(outcome=f"clear error ({type(exc).__name__})",
                   wall=time.perf_counter() - t, message=str(exc)[:140],
                   lost="LAMMPS" in str(exc) and "Lost" in str(exc))
        row["ok"] = "error" in expect
        return row
    except Exception as exc:  # anything else is a failure of the driver
        row.update(outcome="FAILURE", wall=time.perf_counter() - t,
                   message=f"{type(exc).__name__}: {str(exc)[:120]}", ok=False)
        return row
    m = p.metadata
    pk = s.packing
    phi = m["porosity_nominal"] if pk["porosity_definition"] == "nominal" else m["porosity_void"]
    err = phi - pk["porosity"]
    good = (abs(err) <= pk["porosity_tolerance"] and m["converged"]
            and abs(m["pressure"] / m["pressure_target"] - 1) < pk["pressure_tolerance"]
            and m["unbalanced_force"] < pk["unbalanced_force"]
            and all(math.isfinite(v) for v in p.positions.ravel()))
    row.update(outcome="converged" if good else "FAILURE", wall=time.perf_counter() - t,
               porosity_error=err, mean_overlap=m["mean_overlap_ratio"],
               max_overlap=m["max_overlap_ratio"], steps=m["steps"], z=m["coordination_number"],
               void=m["porosity_void"], pressure=m["pressure"], lost=False,
               scaling=m["density_scaling"], timestep=m["timestep"],
               ok=good and "converge" in expect)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=200)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    n = 60 if args.quick else args.n
    rows = []
    for name, expect, ch in cases(n, args.quick):
        r = run_case(name, expect, ch, n)
        rows.append(r)
        print(f"  {name}: {r['outcome']} ({r['wall']:.1f} s)", file=sys.stderr, flush=True)
    print(f"\nDEM stability matrix (N = {n} unless stated; target porosity 0.38 +- 0.005 at "
          "200 Pa unless stated; nominal porosity)\n")
    print("| case | N | outcome | lost atoms | porosity error | mean / max overlap | Z "
          "| steps | wall [s] |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if r["outcome"] == "converged" or "steps" in r:
            print(f"| {r['case']} | {r['N']} | {r['outcome']} | no | {r['porosity_error']:+.4f} "
                  f"| {r['mean_overlap']:.2e} / {r['max_overlap']:.2e} | {r['z']:.2f} "
                  f"| {r['steps']} | {r['wall']:.1f} |")
        else:
            lost = "yes" if r.get("lost") else "no"
            print(f"| {r['case']} | {r['N']} | {r['outcome']} | {lost} | - | - | - | - "
                  f"| {r['wall']:.1f} |")
    print("\nErrors raised (message start):")
    for r in rows:
        if "message" in r:
            print(f"- {r['case']}: {r['message']}")
    print("\nCost vs Young's modulus (same target; s = density scaling):\n")
    print("| E [Pa] | s | steps | wall [s] | steps / steps(E=1e5) |")
    print("|---|---|---|---|---|")
    base = next((r["steps"] for r in rows if r["case"].startswith("E=1e+05") and "steps" in r),
                None)
    for r in rows:
        if r["case"].startswith("E=") and "steps" in r:
            e, s = (float(t.split("=")[1]) for t in r["case"].split())
            rel = f"{r['steps'] / base:.1f}" if base else "-"
            print(f"| {e:.0e} | {s:.0e} | {r['steps']} | {r['wall']:.1f} | {rel} |")
    bad = [r["case"] for r in rows if not r["ok"]]
    print(f"\n{len(rows) - len(bad)}/{len(rows)} cases as expected"
          + (f"; unexpected: {', '.join(bad)}" if bad else ""))


if __name__ == "__main__":
    main()
