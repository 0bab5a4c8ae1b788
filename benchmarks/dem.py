"""Benchmark of the LAMMPS DEM driver (prints; not a test).

    python benchmarks/dem.py            # full: 4000 AGM spheres, MPI on 16000
    python benchmarks/dem.py --quick    # small version (1000 spheres, MPI on 4000)

1. 4000 AGM particles (normal, mean 150 um, sd 30 um, Q = 5, E = 1e5 Pa, nu = 0.5) packed to
   porosity 0.40 (200 Pa) and 0.30 (1000 Pa) in equilibrium: wall time, steps, and the ratio
   wall time / raw LAMMPS time for the same number of steps of the same input files, both
   measured in this run (goal <= 1.2). Raw LAMMPS = LAMMPS start-up, reading the same initial
   cloud, one uninterrupted `run N` that compresses it at the protocol's gas rate to the target
   pressure and holds it there (the protocol's trajectory without the friction stages); also
   printed: the same run from the final, dense packing (the costliest steps).
2. Cost per step of `pair granular` (Hertz/Mindlin from E, nu) vs the legacy
   `pair gran/hertz/history` on the final packing.
3. MPI: make_packing on 16000 spheres with 1 and with 2 ranks (mpiexec from the mpich wheel).
Reference from the issue: a trial of this protocol reached porosity 0.397 in 42k steps and
~40 s for 4000 particles on one core of this machine.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from granpore.packing import lammps_driver as ld  # noqa: E402
from granpore.packing.dem_protocol import derive_settings  # noqa: E402
from granpore.scene import from_dict  # noqa: E402


def agm_scene(n: int, porosity: float, pressure: float, seed: int = 1):
    return from_dict({
        "name": f"bench_agm_{n}_{porosity}", "seed": seed,
        "material": {"absorption_ratio": 5.0, "youngs_modulus": 1e5, "poisson_ratio": 0.5,
                     "friction_deg": 50.0,
                     "psd": {"kind": "normal", "mean": 150e-6, "sd": 30e-6,
                             "min_radius": 60e-6}},
        "packing": {"n_particles": n, "porosity": porosity, "pressure": pressure}})


def load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return ""


def case(n: int, porosity: float, pressure: float, tmp: Path) -> ld.Packing:
    s = agm_scene(n, porosity, pressure)
    t = time.perf_counter()
    p = ld.make_packing(s)
    wall = time.perf_counter() - t
    m = p.metadata
    st = derive_settings(s, s.sample_radii())
    x, lo, hi = ld.initial_cloud(st)
    cloud = ld.Packing(x, st.radii, lo, hi)
    raw, raw_run = ld.plain_run_time(cloud, st, m["steps"], tmp / f"c{porosity}", compress=True)
    fin, fin_run = ld.plain_run_time(p, st, m["steps"], tmp / f"f{porosity}")
    print(f"\n== {n} AGM spheres -> porosity {porosity} at {pressure:g} Pa ({load()})")
    print(f"  reached: porosity {m['porosity_nominal']:.4f} (nominal), "
          f"{m['porosity_void']:.4f} (void), pressure {m['pressure']:.4g} Pa, unbalanced "
          f"force {m['unbalanced_force']:.2g}, Z {m['coordination_number']:.2f}, overlap "
          f"mean/max {m['mean_overlap_ratio']:.3f}/{m['max_overlap_ratio']:.3f}")
    print(f"  steps {m['steps']}, wall {wall:.2f} s ({1e3 * wall / m['steps']:.3f} ms/step), "
          f"time step {m['timestep']:.3g} s, friction lowered to "
          f"{m['friction_sliding_deg']:.3g} deg (locked at {m['friction_final_deg']:.3g})")
    print("  stages: " + ", ".join(f"{h['phase']}@{h['step']}({h['friction_sliding_deg']:.3g} deg, "
                                    f"{h['porosity']:.4f})" for h in m["stages"]))
    print(f"  raw LAMMPS, same input files, one run of the same {m['steps']} steps from the "
          f"same cloud (compressed and held at {pressure:g} Pa): {raw:.2f} s "
          f"(run {raw_run:.2f} s + start-up)")
    print(f"  ... from the final packing instead (dense all along): {fin:.2f} s")
    loop = m["lammps_loop_time_s"]
    print(f"  LAMMPS time-stepping inside make_packing (sum of its runs' loop times): "
          f"{loop:.2f} s -> wall / loop = {wall / loop:.2f}")
    print(f"  wall / raw = {wall / raw:.2f}  [goal <= 1.2]   (vs the dense run: "
          f"{wall / fin:.2f})")
    return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small version")
    args = ap.parse_args()
    n = 1000 if args.quick else 4000
    n_mpi = 4000 if args.quick else 16000
    print(f"granpore DEM benchmark, LAMMPS {ld.lammps_version()}, "
          f"{os.cpu_count()} cores, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS')}")
    print("reference (issue): porosity 0.397 in 42k steps, ~40 s, 4000 spheres, one core")
    with tempfile.TemporaryDirectory(prefix="granpore_bench_") as tmpname:
        tmp = Path(tmpname)
        p40 = case(n, 0.40, 200.0, tmp)
        case(n, 0.30, 1000.0, tmp)

        s = agm_scene(n, 0.40, 200.0)
        st = derive_settings(s, s.sample_radii())
        cost = ld.pair_style_cost(p40, st, nsteps=1000 if args.quick else 2000)
        g, h = cost["granular"], cost["gran/hertz/history"]
        print(f"\n== pair style cost on the final 0.40 packing ({p40.n} spheres, {load()})")
        print(f"  pair granular (hertz/material + mindlin): {1e3 * g:.3f} ms/step")
        print(f"  pair gran/hertz/history (legacy):        {1e3 * h:.3f} ms/step")
        print(f"  granular / legacy = {g / h:.2f}  (granpore uses pair granular: Hertz from E "
              "and nu with nu = 0.5 allowed, Mindlin stiffness from the material, rolling "
              "resistance and restitution-based damping)")

        print(f"\n== MPI: make_packing, {n_mpi} spheres to porosity 0.40 at 200 Pa")
        s = agm_scene(n_mpi, 0.40, 200.0)
        walls = {}
        for k in (1, 2):
            t = time.perf_counter()
            p = ld.make_packing(s, nprocs=k)
            walls[k] = time.perf_counter() - t
            m = p.metadata
            print(f"  {k} rank(s): wall {walls[k]:.2f} s, steps {m['steps']}, porosity "
                  f"{m['porosity_nominal']:.4f}, pressure {m['pressure']:.4g} Pa ({load()})")
        print(f"  speed-up with 2 ranks: {walls[1] / walls[2]:.2f}")


if __name__ == "__main__":
    main()
