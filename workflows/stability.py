"""Numerical stability of the whole pipeline (scene -> packing -> network -> curves -> fits).

    python workflows/stability.py                      # full matrix -> results/stability
    python workflows/stability.py --quick --out /tmp/st   # smoke version (< 1 min)

One axis at a time from the AGM base case (data/scenes/agm_phi030_q20.toml: nominal porosity
0.30 at 1000 Pa with auto_pressure, Q = 20, E = 1e5 Pa, dry radii 150 +- 30 um cut at 60 um),
N = N_BASE spheres unless the axis is N:
  E        1e5, 1e7, 1e9, 1e10 Pa at N = N_E, each without and with density scaling
           s = E / 1e5 (the cost table compares steps and wall time)
  Q        1, 5, 40;   porosity 0.10, 0.45;   sd/mean 0.05, 0.5 (lower cut-off kept at 60 um)
  N        50, 4000
  size     a few huge and many tiny spheres (diameter ratio 10) through the DEM (a sieve
           curve with two narrow classes) and without it (random sequential addition)
  lattice  exact SC, BCC, FCC lattices (degenerate triangulations), touching and 5 %
           overlapping, and SC at 0.72 of touching (pair lenses of 0.56 R reaching past their
           edges' units), built with granpore.network.testing (no DEM)
  timestep timestep_factor 0.4, 0.6, 1.0 (near and past the integrator's stability limit)
  overlap  heavily overlapping packings: radii of a random packing blown up (x1.25: true void
           0.06; x1.6: nominal porosity below 0; both expected to be refused by the network's
           volume model, NetworkError), and spheres hidden inside others (empty power cells)
Every case runs all four processes (primary drainage, main imbibition, primary imbibition,
main drainage) and fits each. Checks per case:
  lost atoms (N out = N in; LAMMPS errors on a lost atom), kinetic energy at the end (absolute
  and relative to the elastic energy scale P V delta/r), porosity error (scene definition),
  NaN/inf in the packing, network, curves and fits, negative / zero unit volumes, network
  porosity against an independent Monte Carlo void fraction and against the packing's pair
  approximation, curve monotonicity (drainage S non-increasing as Pc rises, imbibition
  non-decreasing as Pc falls, Pc in process order), 0 <= S <= 1, the final S equal to the
  water volume of the final phase field, and for lattices the analytic drainage entry
  pressure 2 gamma / r_w (r_w = (sqrt2 - 1) R SC, (sqrt(3/2) - 1) R BCC, (2/sqrt3 - 1) R FCC):
  S > 0.5 just below it, S < 0.1 just above it, no event above it (water trapped inside the
  burst at Pc_w stays: the event curve checks trapping after every event).
Outcome: 'converged' (every stage ran, every check passed), 'clear error' (a granpore error
with its message: any granpore.GranporeError, e.g. DEMError, TargetUnreachable, SceneError,
NetworkError, PackingError, FitError) or 'FAILURE' (a failed check, or any other exception).
Outputs in --out: stability.csv, stability.md, stability_cost.png (DEM cost against E with and
without density scaling), runs.json (every case, every number, the run metadata).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from granpore import GranporeError  # noqa: E402
from granpore.outputs import atomic_path, write_json, write_text  # noqa: E402
from granpore.scene import load_scene  # noqa: E402

BASE_SCENE = ROOT / "data" / "scenes" / "agm_phi030_q20.toml"
ALL_PROCESSES = ["primary_drainage", "main_imbibition", "primary_imbibition", "main_drainage"]
GAMMA = 0.072
MC_SAMPLES = 100_000
# tolerances of the checks
S_TOL = 1e-12              # monotonicity / bounds of S
PHI_MC_SIGMA = 5.0         # |phi_network - phi_MC| allowed: 5 standard errors ...
PHI_MC_ABS = 0.003         # ... plus this (the pair approximation at triple overlaps)
WINDOW = {"sc": math.sqrt(2.0) - 1.0, "bcc": math.sqrt(1.5) - 1.0,
          "fcc": 2.0 / math.sqrt(3.0) - 1.0}
LATTICE_POROSITY = {"sc": 1 - math.pi / 6, "bcc": 1 - math.pi * math.sqrt(3) / 8,
                    "fcc": 1 - math.pi / (3 * math.sqrt(2))}


@dataclass
class Case:
    name: str
    axis: str
    changes: dict[str, Any] = field(default_factory=dict)   # scene changes (DEM cases)
    build: Any = None          # callable -> Packing (no DEM), else DEM
    expect: str = "converge"   # documentation only; the outcome is judged by the checks
    lattice: str | None = None
    radius: float | None = None


# ------------------------------------------------------------------------ the cases
def swollen_mean_radius(scene) -> float:
    return float(scene.material["psd"]["mean"] * scene.swelling_factor())


def cases(quick: bool, work: Path) -> tuple[list[Case], int, int]:
    base = load_scene(BASE_SCENE)
    r = swollen_mean_radius(base)
    n_base, n_e = (150, 80) if quick else (1000, 300)
    out: list[Case] = []
    moduli = [1e5, 1e7] if quick else [1e5, 1e7, 1e9, 1e10]
    for e in moduli:
        for s in ([1.0] if e == 1e5 else ([e / 1e5] if quick else [1.0, e / 1e5])):
            out.append(Case(f"E={e:.0e} s={s:.0e}", "E",
                            {"material.youngs_modulus": e, "packing.density_scaling": s,
                             "packing.n_particles": n_e}))
    qs = [1.0, 40.0] if quick else [1.0, 5.0, 40.0]
    out += [Case(f"Q={q:g}", "Q", {"material.absorption_ratio": q}) for q in qs]
    if not quick:
        out.append(Case("porosity 0.10", "porosity", {"packing.porosity": 0.10}))
    out.append(Case("porosity 0.45", "porosity", {"packing.porosity": 0.45}, expect="error"))
    if not quick:   # the remedies the error names, at the paper's 50 Pa
        out.append(Case("porosity 0.45, 50 Pa", "porosity",
                        {"packing.porosity": 0.45, "packing.pressure": 50.0}, expect="error"))
        out.append(Case("porosity 0.45, 50 Pa, walls", "porosity",
                        {"packing.porosity": 0.45, "packing.pressure": 50.0,
                         "packing.boundary": "walls"}))
        out.append(Case("porosity 0.45, 50 Pa, rolling 0.2", "porosity",
                        {"packing.porosity": 0.45, "packing.pressure": 50.0,
                         "material.rolling_friction": 0.2}))
        out.append(Case("sd/mean=0.05", "psd", {"material.psd.sd": 7.5e-6}))
    out.append(Case("sd/mean=0.5", "psd", {"material.psd.sd": 75e-6}))
    if not quick:   # the DEM time step near its stability limit (error_vs_runtime found it)
        out += [Case(f"timestep_factor {f}", "timestep", {"packing.timestep_factor": f,
                                                          "packing.max_steps": 60_000})
                for f in (0.4, 0.6, 1.0)]
    out.append(Case("N=50", "N", {"packing.n_particles": 50}))
    if not quick:
        out.append(Case("N=4000", "N", {"packing.n_particles": 4000}))
        sieve = _bimodal_sieve(work / "bimodal_psd.csv")
        bimodal = {"material.psd": {"kind": "sieve", "file": str(sieve), "diameter_unit": "mm"},
                   "packing.n_particles": 2000}
        out.append(Case("size ratio 10 (DEM)", "size", dict(bimodal)))
        # the remedy the error names; the step budget bounds the (slow) run
        out.append(Case("size ratio 10 (DEM), initial solid fraction 0.05", "size",
                        {**bimodal, "packing.initial_solid_fraction": 0.05,
                         "packing.max_steps": 60_000}))
        # the small spheres fill the gaps: 0.30 is below what friction 50 deg gives (~0.29)
        out.append(Case("size ratio 10 (DEM), solid fraction 0.05, porosity 0.25", "size",
                        {**bimodal, "packing.initial_solid_fraction": 0.05,
                         "packing.porosity": 0.25, "packing.max_steps": 60_000}))
    out.append(Case("size ratio 10 (RSA)", "size",
                    build=lambda: _bimodal_rsa(r, 600 if quick else 3000,
                                               6 if quick else 24)))
    spacings = [1.0] if quick else [1.0, 0.95]
    for kind in ("sc", "bcc", "fcc"):
        for sp in spacings:
            cells = {"sc": 6, "bcc": 5, "fcc": 4}[kind] if not quick else 3
            out.append(Case(f"{kind.upper()} lattice, spacing {sp}", "lattice",
                            build=(lambda k=kind, c=cells, s=sp: _lattice(k, c, r, s)),
                            lattice=kind, radius=r if sp == 1.0 else None))
    out.append(Case("hidden spheres", "overlap",
                    build=lambda: _hidden(r, 300 if quick else 1500, 15 if quick else 60)))
    if not quick:   # pairs-only overlaps of 0.56 R, lenses leaving their edges' units
        out.append(Case("SC lattice, spacing 0.72", "lattice",
                        build=lambda: _lattice("sc", 6, r, 0.72), lattice="sc"))
    # three or more spheres sharing much of the solid: the network refuses (NetworkError)
    out.append(Case("radii x1.6 (nominal porosity < 0)", "overlap",
                    build=lambda: _blown_up(r, 300 if quick else 1500, 1.6), expect="error"))
    if not quick:
        out.append(Case("radii x1.25", "overlap", build=lambda: _blown_up(r, 1500, 1.25),
                        expect="error"))
    for c in out:
        if c.build is None:
            c.changes.setdefault("packing.n_particles", n_base)
    return out, n_base, n_e


def _bimodal_sieve(path: Path) -> Path:
    """Sieve curve with two narrow classes, diameters 0.29-0.31 mm and 2.9-3.1 mm (ratio 10):
    9 % of the mass tiny, 91 % huge -> about 1 huge sphere per 100 tiny ones."""
    text = ("# diameter_mm,passing (granpore stability: two classes, size ratio 10)\n"
            "0.29,0.0\n0.31,0.09\n2.9,0.09\n3.1,1.0\n")
    write_text(path, text)
    return path


def _bimodal_rsa(r: float, n_small: int, n_big: int):
    """n_big spheres of radius 10 r placed by random sequential addition (no overlaps) in a
    periodic cube of solid fraction ~0.4, then n_small spheres of radius r at random points
    outside the big ones (small-small overlaps allowed, as in a soft packing)."""
    from granpore.network.testing import rsa_packing
    from granpore.packing.core import Packing
    from granpore.periodic import minimum_image

    big = 10.0 * r
    vol = 4.0 / 3.0 * math.pi * (n_big * big**3 + n_small * r**3)
    side = (vol / 0.4) ** (1 / 3)
    p_big = rsa_packing(n_big, big, side, seed=3)
    rng = np.random.default_rng(4)
    small = np.empty((0, 3))
    while len(small) < n_small:
        cand = rng.random((4 * n_small, 3)) * side
        d = cand[:, None, :] - p_big.positions[None]
        d = minimum_image(d, np.full(3, side), True)
        free = np.all(np.einsum("ijk,ijk->ij", d, d) > (big + r) ** 2, axis=1)
        small = np.vstack([small, cand[free]])
    x = np.vstack([p_big.positions, small[:n_small]])
    radii = np.concatenate([np.full(n_big, big), np.full(n_small, r)])
    return Packing(x, radii, np.zeros(3), np.full(3, side), (True, True, True),
                   {"source": "stability:bimodal"})


def _lattice(kind: str, cells: int, r: float, spacing: float):
    from granpore.network.testing import lattice_packing

    return lattice_packing(kind, cells, radius=r, spacing=spacing)


def _hidden(r: float, n: int, n_hidden: int):
    """A random packing plus n_hidden small spheres inside big ones (centres 0.3 R off the big
    centre, radius 0.4 R): each is inside its host, its power cell is empty."""
    from granpore.network.testing import random_packing
    from granpore.packing.core import Packing
    from granpore.periodic import wrap

    p = random_packing(n, porosity=0.35, mean_radius=r, seed=11)
    rng = np.random.default_rng(12)
    host = rng.choice(n, n_hidden, replace=False)
    u = rng.normal(size=(n_hidden, 3))
    u /= np.linalg.norm(u, axis=1)[:, None]
    x = p.positions[host] + 0.3 * p.radii[host, None] * u
    x = wrap(x, p.lower, p.upper, p.periodic)
    return Packing(np.vstack([p.positions, x]), np.concatenate([p.radii, 0.4 * p.radii[host]]),
                   p.lower, p.upper, p.periodic, {"source": "stability:hidden"})


def _blown_up(r: float, n: int, factor: float):
    """A random packing (nominal porosity 0.35) with every radius multiplied by `factor` at
    fixed centres: triple and higher overlaps everywhere, many spheres hidden."""
    from granpore.network.testing import random_packing
    from granpore.packing.core import Packing

    p = random_packing(n, porosity=0.35, mean_radius=r, seed=13)
    return Packing(p.positions, p.radii * factor, p.lower, p.upper, p.periodic,
                   {"source": f"stability:radii x{factor}"})


def mc_void_fraction(pk, n: int, seed: int = 0) -> tuple[float, float]:
    """Independent Monte Carlo void fraction (value, standard error) of the box of a periodic
    or walled packing: random points in the box, each marked solid if inside any ball (a k-d
    tree of the points, periodic or not, one ball query per sphere with its own radius: exact
    for any radii)."""
    from scipy.spatial import cKDTree

    from granpore.periodic import tree_coords

    rng = np.random.default_rng(seed)
    L = pk.lengths
    y = rng.random((n, 3)) * L
    per = np.array(pk.periodic)
    x = pk.positions - pk.lower
    if per.all():
        x, box, _ = tree_coords(pk.positions, pk.lower, L, pk.periodic, 0.0)
        tree = cKDTree(y, boxsize=box)
    elif not per.any():
        tree = cKDTree(y)
    else:
        raise ValueError("mc_void_fraction: mixed periodic and bounded axes")
    solid = np.zeros(n, bool)
    for chunk in np.array_split(np.arange(pk.n), max(1, pk.n // 2000)):
        for idx in tree.query_ball_point(x[chunk], pk.radii[chunk]):
            solid[idx] = True
    phi = 1.0 - solid.mean()
    return float(phi), float(math.sqrt(max(phi * (1 - phi), 1.0 / n) / n))


def _finite(*arrays) -> bool:
    return all(a is None or bool(np.all(np.isfinite(np.asarray(a, float)))) for a in arrays)


# ------------------------------------------------------------------------ one case
def run_case(case: Case, base) -> dict[str, Any]:
    row: dict[str, Any] = {"case": case.name, "axis": case.axis, "expect": case.expect,
                           "checks": {}, "failed": [], "stage": "scene"}
    t0 = time.perf_counter()
    try:
        _run_case(case, base, row)
        row["outcome"] = "converged" if not row["failed"] else "FAILURE"
    except Exception as exc:
        name = type(exc).__name__
        row["message"] = f"{name}: {str(exc).splitlines()[0] if str(exc) else ''}"[:300]
        if isinstance(exc, GranporeError) and not row["failed"]:
            row["outcome"] = "clear error"
        else:
            row["outcome"] = "FAILURE"
            row["traceback"] = traceback.format_exc()[-1500:]
    row["wall_s"] = time.perf_counter() - t0
    if row["failed"] and "message" not in row:
        row["message"] = "; ".join(row["failed"])[:300]
    return row


def _check(row: dict, name: str, ok: bool, value: Any = None) -> None:
    row["checks"][name] = {"ok": bool(ok), "value": value}
    if not ok:
        row["failed"].append(f"{name} ({value})")


def _run_case(case: Case, base, row: dict) -> None:
    from granpore.invasion import run_processes
    from granpore.network.build import build_network
    from granpore.packing.lammps_driver import make_packing
    from granpore.vangenuchten import FitError, fit_van_genuchten

    # ---------------------------------------------------------------- packing
    if case.build is None:
        scene = base.replace(**case.changes)
        row["n_requested"] = scene.packing["n_particles"]
        row["stage"] = "packing"
        t = time.perf_counter()
        pk = make_packing(scene)
        row["packing_s"] = time.perf_counter() - t
        m = pk.metadata
        final = m.get("final_state") or None        # the DEM's last state and its settings
        overlap_estimate = (m.get("dem_settings") or {}).get("overlap_ratio_estimate")
        row.update(steps=m["steps"], timestep=m["timestep"], density_scaling=m["density_scaling"],
                   pressure=m["pressure"], pressure_target=m["pressure_target"],
                   unbalanced=m["unbalanced_force"], porosity_nominal=m["porosity_nominal"],
                   porosity_void=m["porosity_void"], converged_dem=m["converged"],
                   mean_overlap=m.get("mean_overlap_ratio"), max_overlap=m.get("max_overlap_ratio"),
                   lammps_loop_s=m.get("lammps_loop_time_s"))
        pdef = scene.packing["porosity_definition"]
        phi = m["porosity_nominal"] if pdef == "nominal" else m["porosity_void"]
        row["porosity_error"] = phi - scene.packing["porosity"]
        _check(row, "lost atoms", pk.n == row["n_requested"], row["n_requested"] - pk.n)
        _check(row, "porosity within tolerance",
               abs(row["porosity_error"]) <= scene.packing["porosity_tolerance"] + 1e-12,
               row["porosity_error"])
        _check(row, "pressure within tolerance",
               abs(m["pressure"] / m["pressure_target"] - 1) <= scene.packing[
                   "pressure_tolerance"], m["pressure"] / m["pressure_target"] - 1)
        _check(row, "unbalanced force below threshold",
               m["unbalanced_force"] <= scene.packing["unbalanced_force"], m["unbalanced_force"])
        if final is not None:
            ke = math.nan if final["kinetic_energy"] is None else float(final["kinetic_energy"])
            scale = (abs(final["pressure"]) * final["volume"]
                     * (overlap_estimate if overlap_estimate is not None else 1))
            row["kinetic_energy"] = ke
            row["kinetic_energy_rel"] = ke / scale if scale > 0 else math.nan
            _check(row, "kinetic energy finite", math.isfinite(ke), ke)
        processes = scene.invasion["processes"]
        row["scene_processes"] = processes
    else:
        row["stage"] = "packing"
        t = time.perf_counter()
        pk = case.build()
        row["packing_s"] = time.perf_counter() - t
        row["n_requested"] = pk.n
        row["porosity_nominal"] = pk.nominal_porosity
        row["porosity_void"] = pk.void_porosity()
        if case.lattice:   # pairs only overlap (no triple overlaps): the pair formula is exact
            row["pair_exact"] = True
        if case.lattice and case.radius:
            row["porosity_error"] = pk.nominal_porosity - LATTICE_POROSITY[case.lattice]
            _check(row, "lattice porosity analytic", abs(row["porosity_error"]) < 1e-12,
                   row["porosity_error"])
    row["N"] = pk.n
    _check(row, "packing finite", _finite(pk.positions, pk.radii), None)
    # ---------------------------------------------------------------- network
    row["stage"] = "network"
    t = time.perf_counter()
    net = build_network(pk, pore_radius=True)
    row["network_s"] = time.perf_counter() - t
    md = net.metadata
    row.update(n_units=net.n_pores, n_internal=int(net.pore_internal.sum()),
               n_throats=net.n_throats, hidden=md.get("hidden_spheres"),
               porosity_network=md["porosity_network"],
               clipped_units=md["volume_info"].get("clipped_units"),
               clipped_volume_rel=md["volume_info"].get("clipped_volume", 0.0) / pk.volume,
               negative_volumes=int(np.sum(net.pore_volume < 0)),
               zero_volumes=int(np.sum(net.pore_volume <= 0)),
               zero_volume_internal=int(np.sum((net.pore_volume <= 0) & net.pore_internal)),
               closed_throats=int(np.sum(net.throat_radius <= 0)),
               isolated=int(net.pore_isolated.sum()) if net.pore_isolated is not None else None)
    arrays = [net.pore_volume, net.throat_radius, net.pore_radius, net.throat_area,
              net.pore_centre, net.throat_centre]
    _check(row, "network finite", _finite(*arrays), None)
    _check(row, "no negative volumes", row["negative_volumes"] == 0, row["negative_volumes"])
    _check(row, "no negative radii", bool(np.all(net.throat_radius >= 0)
                                          and np.all(net.pore_radius >= 0)), None)
    phi_mc, se = mc_void_fraction(pk, MC_SAMPLES, seed=1)
    row["porosity_mc"], row["porosity_mc_se"] = phi_mc, se
    row["dphi_network_mc"] = md["porosity_network"] - phi_mc
    row["dphi_network_pair"] = md["porosity_network"] - row["porosity_void"]
    _check(row, "network porosity = Monte Carlo void fraction",
           abs(row["dphi_network_mc"]) <= PHI_MC_SIGMA * se + PHI_MC_ABS, row["dphi_network_mc"])
    if row.get("pair_exact"):
        _check(row, "network porosity = exact pair void fraction",
               abs(row["dphi_network_pair"]) < 1e-9, row["dphi_network_pair"])
    # ---------------------------------------------------------------- invasion
    row["stage"] = "invasion"
    t = time.perf_counter()
    curves = run_processes(net, ALL_PROCESSES, gamma=GAMMA, preset="paper")
    row["invasion_s"] = time.perf_counter() - t
    vint = float(net.pore_volume[net.pore_internal].sum())
    mono_bad = []
    for p, c in curves.items():
        pc, s = c.pc, c.saturation
        fin = _finite(pc, s)
        _check(row, f"{p}: finite", fin, None)
        if not fin:
            continue
        ds = np.diff(np.concatenate([[c.s_initial], s]))
        dp = np.diff(pc)
        if c.direction == "drainage":
            ok = bool(np.all(ds <= S_TOL) and np.all(dp >= 0))
        else:
            ok = bool(np.all(ds >= -S_TOL) and np.all(dp <= 0))
        if not ok:
            mono_bad.append(p)
        _check(row, f"{p}: monotone", ok, None)
        _check(row, f"{p}: 0 <= S <= 1", bool(np.all((s >= -S_TOL) & (s <= 1 + S_TOL))),
               (float(s.min()), float(s.max())) if s.size else None)
        s_phase = float(net.pore_volume[net.pore_internal & c.phase_water].sum()) / vint \
            if vint > 0 else math.nan
        _check(row, f"{p}: final S = water volume of the phases",
               abs(s_phase - c.s_final) < 1e-9, s_phase - c.s_final)
        row[f"{p}_events"] = int(c.pc.size)
        row[f"{p}_s_final"] = c.s_final
    row["monotone"] = not mono_bad
    if case.lattice and case.radius:
        # analytic drainage entry: nothing drains through the windows below 2 gamma / r_w, all
        # of the interior is air above it
        pc_w = 2.0 * GAMMA / (WINDOW[case.lattice] * case.radius)
        dr = curves["primary_drainage"]
        lv = np.array([pc_w * (1 - 1e-6), pc_w * (1 + 1e-6)])
        _, s_lv = dr.sampled(lv)
        row["lattice_pc_window"] = pc_w
        row["lattice_S_below_above"] = s_lv.tolist()
        # (the event curve traps water inside the burst at Pc_w: S above it need not be 0)
        _check(row, "lattice: drainage breakthrough at 2 gamma / r_w",
               s_lv[0] > 0.5 and s_lv[1] < 0.1 and dr.pc.max() <= pc_w * (1 + 1e-9),
               s_lv.tolist())
    # ---------------------------------------------------------------- fits
    row["stage"] = "fit"
    t = time.perf_counter()
    row["fits"] = {}
    fit_errors = []
    for p, c in curves.items():
        try:
            f = fit_van_genuchten(c, sampling="steps", pc_steps=100, process=p)
        except FitError as exc:      # the pipeline warns and goes on without this fit
            fit_errors.append(str(exc) if str(exc).startswith(p) else f"{p}: {exc}")
            continue
        row["fits"][p] = {"alpha": f.alpha, "n": f.n, "s_r": f.s_r, "s_max": f.s_max,
                          "r2": f.r2}
        _check(row, f"{p}: fit finite", _finite([f.alpha, f.n, f.r2, f.s_r, f.s_max]), None)
    row["fit_s"] = time.perf_counter() - t
    row["stage"] = "done"
    if fit_errors:
        row["fit_errors"] = fit_errors
        raise FitError("; ".join(fit_errors))


# ------------------------------------------------------------------------ outputs
def _g(x, fmt="{:.3g}") -> str:
    if x is None:
        return "-"
    if isinstance(x, float) and not math.isfinite(x):
        return "nan"
    return fmt.format(x)


def markdown(rows: list[dict], n_base: int, n_e: int, quick: bool, wall: float) -> str:
    out = [f"# Stability matrix ({'quick' if quick else 'full'})", "",
           f"AGM base case (`{BASE_SCENE.relative_to(ROOT)}`: nominal porosity 0.30 at 1000 Pa, "
           f"auto pressure, Q = 20, E = 1e5 Pa, dry radii 150 ± 30 µm cut at 60 µm), "
           f"N = {n_base} (E axis: N = {n_e}); one axis changed per case. Every case runs "
           "primary drainage, main imbibition, primary imbibition and main drainage and fits "
           "each. KE rel = final kinetic energy / (P V δ/r). φ_net − φ_MC: network porosity "
           f"minus an independent Monte Carlo void fraction ({MC_SAMPLES} points, σ ≈ 0.0015)."
           " φ_net − φ_pair: minus the packing's pair-approximated void fraction.", "",
           "| case | N | outcome | lost atoms | KE end [J] (rel) | porosity error | NaN/inf "
           "| neg / zero volumes | hidden | φ_net − φ_MC | φ_net − φ_pair | monotone | steps "
           "| wall [s] |", "|---" * 14 + "|"]
    for r in rows:
        ch = r["checks"]
        nan = any(not v["ok"] for k, v in ch.items() if "finite" in k)
        lost = ch.get("lost atoms")
        lost_s = ("-" if lost is None else ("no" if lost["ok"] else f"{lost['value']}"))
        if r.get("message", "").find("Lost atoms") >= 0:
            lost_s = "yes (error)"
        ke = (f"{_g(r.get('kinetic_energy'))} ({_g(r.get('kinetic_energy_rel'))})"
              if "kinetic_energy" in r else "-")
        vol = (f"{r['negative_volumes']} / {r['zero_volumes']}" if "negative_volumes" in r
               else "-")
        mono = "-" if "monotone" not in r else ("yes" if r["monotone"] else "**no**")
        out.append(
            f"| {r['case']} | {r.get('N', r.get('n_requested', '-'))} | {r['outcome']} "
            f"| {lost_s} | {ke} | {_g(r.get('porosity_error'), '{:+.4f}')} "
            f"| {'**yes**' if nan else ('no' if 'network_s' in r else '-')} | {vol} "
            f"| {_g(r.get('hidden'), '{}')} | {_g(r.get('dphi_network_mc'), '{:+.4f}')} "
            f"| {_g(r.get('dphi_network_pair'), '{:+.2e}')} | {mono} "
            f"| {_g(r.get('steps'), '{}')} | {r['wall_s']:.1f} |")
    msgs = [r for r in rows if r.get("message")]
    if msgs:
        out += ["", "Messages (clear errors and failures):", ""]
        for r in msgs:
            out.append(f"- {r['case']} ({r['outcome']}, stage {r['stage']}): {r['message']}")
    lat = [r for r in rows if "lattice_pc_window" in r]
    if lat:
        out += ["", "Lattices: primary drainage S just below / above the analytic window entry "
                "pressure 2γ/r_w:", ""]
        for r in lat:
            b, a = r["lattice_S_below_above"]
            out.append(f"- {r['case']}: Pc_w = {r['lattice_pc_window']:.4g} Pa, S = {b:.4f} / "
                       f"{a:.2e}")
    e_rows = [r for r in rows if r["axis"] == "E"]
    if e_rows:
        out += ["", "DEM cost against Young's modulus (s = density scaling; AGM target, "
                f"N = {n_e}):", "", "| E [Pa] | s | outcome | final P [Pa] | steps | DEM wall [s] "
                "| steps / steps(1e5) |", "|---|---|---|---|---|---|---|"]
        b = next((r.get("steps") for r in e_rows if r["case"].startswith("E=1e+05")), None)
        for r in e_rows:
            e, s = (float(t.split("=")[1]) for t in r["case"].split())
            rel = f"{r['steps'] / b:.1f}" if b and r.get("steps") else "-"
            out.append(f"| {e:.0e} | {s:.0e} | {r['outcome']} | {_g(r.get('pressure_target'))} "
                       f"| {_g(r.get('steps'), '{}')} | {_g(r.get('packing_s'), '{:.1f}')} "
                       f"| {rel} |")
    n_bad = sum(r["outcome"] == "FAILURE" for r in rows)
    out += ["", f"{len(rows)} cases: {sum(r['outcome'] == 'converged' for r in rows)} converged, "
            f"{sum(r['outcome'] == 'clear error' for r in rows)} clear errors, {n_bad} failures. "
            f"Matrix wall time {wall:.0f} s.", ""]
    return "\n".join(out)


def cost_figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    e_rows = [r for r in rows if r["axis"] == "E" and r.get("steps")]
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.2))
    for label, pick in (("s = 1", lambda s: s == 1.0), ("s = E / 1e5", lambda s: s != 1.0)):
        pts = []
        for r in e_rows:
            e, s = (float(t.split("=")[1]) for t in r["case"].split())
            if pick(s) or e == 1e5:
                pts.append((e, r["steps"], r["packing_s"]))
        if not pts:
            continue
        pts.sort()
        e, st, w = (np.array(v) for v in zip(*pts))
        axes[0].plot(e, st, "o-", label=label)
        axes[1].plot(e, w, "o-", label=label)
    for ax, yl in zip(axes, ("DEM steps", "DEM wall time [s]")):
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("Young's modulus E [Pa]")
        ax.set_ylabel(yl)
        ax.legend(fontsize=8)
    fig.suptitle("AGM target (porosity 0.30, auto pressure): DEM cost vs E", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_outputs(rows: list[dict], out: Path, n_base: int, n_e: int, quick: bool,
                  wall: float) -> dict[str, Path]:
    import pandas as pd

    from granpore import __version__
    from granpore.cache import lammps_version

    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "stability.csv", "md": out / "stability.md",
             "png": out / "stability_cost.png", "json": out / "runs.json"}
    flat = []
    for r in rows:
        d = {k: v for k, v in r.items() if k not in ("checks", "fits", "failed", "traceback",
                                                      "lattice_S_below_above",
                                                      "scene_processes")}
        d["failed_checks"] = "; ".join(r["failed"])
        for p, f in r.get("fits", {}).items():
            d[f"{p}_alpha"], d[f"{p}_n"] = f["alpha"], f["n"]
        flat.append(d)
    with atomic_path(paths["csv"]) as tmp:
        pd.DataFrame(flat).to_csv(tmp, index=False, float_format="%.6g")
    write_text(paths["md"], markdown(rows, n_base, n_e, quick, wall))
    cost_figure(rows, paths["png"])
    meta = {"command": " ".join(sys.argv), "quick": quick, "n_base": n_base, "n_E": n_e,
            "base_scene": str(BASE_SCENE.relative_to(ROOT)), "matrix_wall_s": wall,
            "granpore": __version__, "lammps": lammps_version(),
            "python": platform.python_version(), "cpu_count": os.cpu_count(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "mc_samples": MC_SAMPLES,
            "cases": rows}
    write_json(paths["json"], meta)
    return paths


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small N, fewer cases (< 1 min)")
    ap.add_argument("--out", default=None, help="output folder (default results/stability, "
                    "quick: results/stability_quick)")
    ap.add_argument("--only", nargs="*", help="only cases whose name contains one of these")
    args = ap.parse_args(argv)
    out = Path(args.out or ROOT / "results" / ("stability" + ("_quick" if args.quick else "")))
    work = ROOT / "out" / "stability_work"
    base = load_scene(BASE_SCENE)
    cs, n_base, n_e = cases(args.quick, work)
    if args.only:
        cs = [c for c in cs if any(o in c.name for o in args.only)]
    rows = []
    t0 = time.perf_counter()
    for c in cs:
        r = run_case(c, base)
        rows.append(r)
        print(f"  {c.name}: {r['outcome']} ({r['wall_s']:.1f} s)"
              + (f" -- {r['message'][:160]}" if r.get("message") else ""),
              file=sys.stderr, flush=True)
    wall = time.perf_counter() - t0
    paths = write_outputs(rows, out, n_base, n_e, args.quick, wall)
    print(markdown(rows, n_base, n_e, args.quick, wall))
    print("wrote " + ", ".join(str(p) for p in paths.values()), file=sys.stderr)
    return rows


if __name__ == "__main__":
    main()
