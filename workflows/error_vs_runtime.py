"""Error against run time: what each accuracy knob of the pipeline costs and buys.

    python workflows/error_vs_runtime.py                 # full study -> results/error_vs_runtime
    python workflows/error_vs_runtime.py --quick --out /tmp/evr     # smoke version (~1 min)

Base case: the AGM scene data/scenes/agm_phi030_q20.toml (nominal porosity 0.30 at 1000 Pa,
Q = 20, E = 1e5 Pa, normal dry radii 150 +- 30 um) with its own processes, primary imbibition
followed by main drainage (the paper's AGM curves), event protocol, fits sampled at 100 Pc
steps. N = 4000 spheres unless N is the knob.

Knobs (one at a time from the base case; values from coarse/cheap to fine, the reference
last):
  n_particles            N; reference the largest feasible N
  pc_steps (protocol)    the paper's fixed-Pc-step invasion with n levels; reference the exact
                         event curve on the same network (S compared at the levels; trapping
                         depends on the grid)
  pc_steps (fit)         event curve, Van Genuchten fit to n geometric Pc samples; reference a
                         fit to REF_FIT_SAMPLES samples (the continuous event curve)
  unbalanced_force, pressure_tolerance, porosity_tolerance, timestep_factor,
  friction_factor, density_scaling
                         DEM knobs (packing.*); reference the finest value
  restitution            material.restitution (contact damping): no setting is 'finer', the
                         reference is the default 0.3
Every DEM run has a step budget of MAX_STEPS (packing.max_steps; ~20 x the base case): a
setting that needs more fails with the driver's step-budget error and counts as not
acceptable. Changing a DEM knob gives a new realisation, so every setting runs for several
seeds and the errors are statistics. Reference = the ensemble of the reference setting: its
mean curve (the mean of the seeds' step functions S(Pc)) and mean alpha, n, S_r, S_max.
Per run, per process:
  dS     max |S(Pc) - S_ref(Pc)| over every Pc (exact: at the union of all breakpoints)
  alpha  |alpha / alpha_ref - 1|,  n  |n / n_ref - 1|,  dSr |S_r - S_r,ref|,
  dSmax  |S_max - S_max,ref|
reported as mean and standard deviation over seeds (worst of the two processes, and per
process in the CSV). The noise floor is the same statistic for each reference run against the
mean of the other reference runs (the realisation-to-realisation spread); 'bias' compares the
setting's ensemble mean with the reference mean.

Porosity. alpha moves with the porosity a packing lands at inside its tolerance band (d ln
alpha / d phi ~ 3.5 here: +-0.005 is +-1.7 % in alpha). The slope is fitted over every run at
the base N; for every knob but porosity_tolerance (added to the study for this reason) the
alpha errors compare alpha moved to the target porosity, alpha exp(-b (phi - target)).

Recommended default (the knee). The yardstick is the realisation noise of the base case,
measured the way the knobs' errors are: NOISE_SEEDS runs of the base scene, each against the
mean of 5 others (the same statistic as a run against a 5-seed reference ensemble).
  DEM knobs      the cheapest setting (mean DEM steps, load-independent; within COST_TIE the
                 reference if it is among them, else the finer one) whose every seed converged
                 and whose every mean error is within NOISE_RATIO x the base noise
  n_particles    the smallest N from which on (that N and every larger one) the finite-size
                 bias of the fitted curve (the ensemble mean against the largest N) is within
                 N_TOLERANCE: |dalpha|/alpha 1 %, |dn|/n 5 %, |dS_r| and |dS_max| 0.01 -- the
                 accuracy a Van Genuchten user can use. A bias does not average out over
                 seeds, so it is judged against fixed tolerances, not against the spread at
                 that N (small N have large spreads that would hide any bias). max|dS| between
                 two 5-seed mean curves is reported, not judged: on the steep plateaus it is
                 the realisation noise (0.03 between two reference ensembles).
  pc_steps       the smallest n whose errors are within PC_RATIO x the base noise (the cost
                 does not depend on n within timing noise); the step protocol never matches
                 the exact curve in S_r (no trapping inside a burst), so 'event' is kept.
Times: wall and CPU seconds per stage (packing = DEM, network, invasion, fit), measured around
the pipeline's own stage functions (`granpore.pipeline.get_packing`, ...) with the cache off;
CPU time is what the figure uses (the 2 cores are shared). Every run is kept in --work
(default out/error_vs_runtime_work) so an interrupted study resumes where it stopped.
Outputs in --out: error_vs_runtime.csv (per knob, value, process), error_vs_runtime.md,
error_vs_runtime.png, runs.json (every run: seed, settings, times, steps, fits, errors).
"""

from __future__ import annotations

import argparse
import math
import os
import pickle
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from granpore.compare import StepCurve, max_step_difference  # noqa: E402
from granpore.outputs import atomic_path, write_json, write_text  # noqa: E402
from granpore.scene import Scene, load_scene  # noqa: E402

BASE_SCENE = ROOT / "data" / "scenes" / "agm_phi030_q20.toml"
METRICS = ("dS", "alpha", "n", "dSr", "dSmax")
METRIC_LABEL = {"dS": "max|ΔS|", "alpha": "|Δα|/α", "n": "|Δn|/n", "dSr": "|ΔS_r|",
                "dSmax": "|ΔS_max|"}
REF_FIT_SAMPLES = 10_000
# pc_steps knobs acceptable below this fraction of the realisation noise: the step protocol
# no worse than the noise, the fit sampling adding at most 4 % to the noise variance
PC_RATIO = {"pc_steps (protocol)": 1.0, "pc_steps (fit)": 0.2}
NOISE_SEEDS = 15           # base-case runs of the noise yardstick
N_TOLERANCE = {"alpha": 0.01, "n": 0.05, "dSr": 0.01, "dSmax": 0.01}   # n_particles rule
MAX_STEPS = 30_000         # DEM step budget of every run of the study
NOISE_RATIO = 1.5          # DEM knob acceptable: every mean error <= this x the noise floor
COST_TIE = 1.10            # within 10 % of the cheapest acceptable cost: take the finer one


@dataclass
class Knob:
    name: str
    key: str | None            # dotted scene key (None: pc_steps knobs, not a scene change)
    values: list               # coarse -> fine
    reference: Any
    kind: str                  # "dem", "n" or "pc"
    doc: str = ""
    porosity_corrected: bool = True   # compare alpha at the target porosity (see study)


def knobs(quick: bool) -> list[Knob]:
    if quick:
        return [
            Knob("n_particles", "packing.n_particles", [100, 200, 400], 400, "n"),
            Knob("pc_steps (protocol)", None, [5, 20, 100], "event", "pc"),
            Knob("pc_steps (fit)", None, [5, 20, 100], REF_FIT_SAMPLES, "pc"),
            Knob("unbalanced_force", "packing.unbalanced_force", [0.05, 0.01, 0.002], 0.002,
                 "dem"),
            Knob("pressure_tolerance", "packing.pressure_tolerance", [0.1, 0.02, 0.005], 0.005,
                 "dem"),
            Knob("porosity_tolerance", "packing.porosity_tolerance", [0.02, 0.005], 0.005,
                 "dem", porosity_corrected=False),
            Knob("timestep_factor", "packing.timestep_factor", [0.4, 0.2, 0.1], 0.1, "dem"),
            Knob("friction_factor", "packing.friction_factor", [0.3, 0.5, 0.8], 0.8, "dem"),
            Knob("density_scaling", "packing.density_scaling", [100.0, 1.0], 1.0, "dem"),
            Knob("restitution", "material.restitution", [0.7, 0.3], 0.3, "dem"),
        ]
    return [
        Knob("n_particles", "packing.n_particles",
             [250, 500, 1000, 2000, 4000, 8000, 16000, 32000], 32000, "n"),
        Knob("pc_steps (protocol)", None, [5, 10, 20, 50, 100, 200, 500, 1000], "event", "pc"),
        Knob("pc_steps (fit)", None, [5, 10, 20, 50, 100, 200, 500, 1000], REF_FIT_SAMPLES,
             "pc"),
        Knob("unbalanced_force", "packing.unbalanced_force", [0.1, 0.03, 0.01, 0.003, 0.001],
             0.001, "dem"),
        Knob("pressure_tolerance", "packing.pressure_tolerance",
             [0.1, 0.05, 0.02, 0.01, 0.005], 0.005, "dem"),
        Knob("porosity_tolerance", "packing.porosity_tolerance", [0.02, 0.01, 0.005, 0.002],
             0.002, "dem", porosity_corrected=False),
        Knob("timestep_factor", "packing.timestep_factor", [0.8, 0.6, 0.4, 0.2, 0.1, 0.05],
             0.05, "dem"),
        Knob("friction_factor", "packing.friction_factor", [0.2, 0.35, 0.5, 0.7, 0.9], 0.9,
             "dem"),
        Knob("density_scaling", "packing.density_scaling", [1e4, 1e3, 1e2, 10.0, 1.0], 1.0,
             "dem"),
        Knob("restitution", "material.restitution", [0.9, 0.7, 0.5, 0.3, 0.1], 0.3, "dem"),
    ]


# ------------------------------------------------------------------------ one run
def _stage(fn, *args):
    t, c = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - t, time.process_time() - c


def run_one(scene: Scene, pc_study: tuple[list, list] | None = None) -> dict[str, Any]:
    """scene -> packing -> network -> curves -> fits through the pipeline's stage functions,
    timing each stage (wall and CPU). pc_study = (protocol step counts, fit sample counts):
    also run the step protocol and the sampled fits on this run's network."""
    from granpore.cache import StageCache
    from granpore.packing.lammps_driver import DEMError
    from granpore.pipeline import fit_curves, get_curves, get_network, get_packing

    cache = StageCache(enabled=False)
    rec: dict[str, Any] = {"seed": scene.seed, "hash": scene.hash(), "status": "ok",
                           "wall": {}, "cpu": {}}
    t, c = time.perf_counter(), time.process_time()
    try:
        (pk, _), rec["wall"]["packing"], rec["cpu"]["packing"] = _stage(get_packing, scene,
                                                                        cache)
    except DEMError as exc:
        rec.update(status="error", message=f"{type(exc).__name__}: {exc}"[:400])
        rec["wall"]["packing"] = time.perf_counter() - t     # what the failure cost
        rec["cpu"]["packing"] = time.process_time() - c
        return rec
    m = pk.metadata
    rec.update(steps=m["steps"], porosity_nominal=m["porosity_nominal"],
               porosity_void=m["porosity_void"], pressure=m["pressure"],
               pressure_target=m["pressure_target"], unbalanced=m["unbalanced_force"],
               coordination=m["coordination_number"], timestep=m["timestep"],
               n_particles=pk.n)
    (net, _), rec["wall"]["network"], rec["cpu"]["network"] = _stage(get_network, scene, pk,
                                                                     cache)
    rec["n_units"] = net.n_pores
    (curves, _), rec["wall"]["invasion"], rec["cpu"]["invasion"] = _stage(
        get_curves, scene, net, cache)
    fits, rec["wall"]["fit"], rec["cpu"]["fit"] = _stage(fit_curves, scene, curves)
    procs = scene.invasion["processes"]
    rec["curves"] = {p: StepCurve.of(curves[p]) for p in procs}
    rec["fits"] = {p: _fit_dict(fits.get(p), curves[p]) for p in procs}
    if pc_study is not None:
        rec["pc_study"] = _pc_study(scene, net, curves, *pc_study)
    return rec


def _fit_dict(fit, curve) -> dict[str, float]:
    if fit is None:
        return {"alpha": math.nan, "n": math.nan, "s_r": curve.s_r, "s_max": curve.s_max,
                "r2": math.nan}
    return {"alpha": fit.alpha, "n": fit.n, "s_r": fit.s_r, "s_max": fit.s_max, "r2": fit.r2}


def _pc_study(scene: Scene, net, event_curves: dict, protocol_steps: list,
              fit_samples: list) -> dict[str, Any]:
    """Step protocol with n levels and fits with n samples, on one network."""
    from granpore.invasion import run_processes
    from granpore.pipeline import convention
    from granpore.vangenuchten import fit_van_genuchten

    inv, procs = scene.invasion, scene.invasion["processes"]
    out: dict[str, Any] = {"protocol": {}, "fit": {}, "reference": {}}
    for p in procs:
        f = fit_van_genuchten(event_curves[p], sampling="steps", pc_steps=REF_FIT_SAMPLES,
                              process=p)
        out["reference"][p] = _fit_dict(f, event_curves[p])
    for n in protocol_steps:
        t, c = time.perf_counter(), time.process_time()
        cs = run_processes(net, procs, gamma=inv["surface_tension"],
                           preset=convention(scene), protocol="steps", pc_steps=int(n))
        ti, ci = time.perf_counter() - t, time.process_time() - c
        t, c = time.perf_counter(), time.process_time()
        fits = {p: fit_van_genuchten(cs[p], sampling="steps", process=p) for p in procs}
        tf, cf = time.perf_counter() - t, time.process_time() - c
        rows = {}
        for p in procs:
            lv = cs[p].pc
            s_event = StepCurve.of(event_curves[p])(lv)
            rows[p] = {"dS_levels": float(np.max(np.abs(cs[p].saturation - s_event))),
                       **_fit_dict(fits[p], cs[p])}
        out["protocol"][n] = {"wall": {"invasion": ti, "fit": tf},
                              "cpu": {"invasion": ci, "fit": cf}, "procs": rows}
    for n in fit_samples:
        t, c = time.perf_counter(), time.process_time()
        fits = {p: fit_van_genuchten(event_curves[p], sampling="steps", pc_steps=int(n),
                                     process=p) for p in procs}
        tf, cf = time.perf_counter() - t, time.process_time() - c
        out["fit"][n] = {"wall": {"fit": tf}, "cpu": {"fit": cf},
                         "procs": {p: {"dS_levels": 0.0, **_fit_dict(fits[p], event_curves[p])}
                                   for p in procs}}
    return out


class RunStore:
    """Runs kept on disk by scene hash (pickles written atomically): resumable studies."""

    def __init__(self, work: Path):
        self.work = work
        work.mkdir(parents=True, exist_ok=True)
        self.mem: dict[str, dict] = {}

    @staticmethod
    def key(scene: Scene) -> str:
        """The scene hash with the DEM step budget at its default: a run that converged within
        its budget is the same run under any larger budget."""
        from granpore.scene import SCHEMA

        return scene.replace(**{"packing.max_steps": SCHEMA["packing"]["max_steps"].default}
                             ).hash()

    def _usable(self, rec: dict, scene: Scene, pc_study) -> bool:
        if pc_study is not None and "pc_study" not in rec and rec["status"] == "ok":
            return False
        if rec["status"] != "ok" and rec.get("max_steps") != scene.packing["max_steps"]:
            return False       # failed under another step budget: run again
        return True

    def get(self, scene: Scene, pc_study=None, log=print) -> dict[str, Any]:
        h = self.key(scene)
        if h in self.mem and self._usable(self.mem[h], scene, pc_study):
            return self.mem[h]
        f = self.work / f"{h}.pkl"
        if f.is_file():
            with open(f, "rb") as fh:
                rec = pickle.load(fh)
            if self._usable(rec, scene, pc_study):
                self.mem[h] = rec
                return rec
        rec = run_one(scene, pc_study)
        rec["max_steps"] = scene.packing["max_steps"]
        with atomic_path(f) as tmp, open(tmp, "wb") as fh:
            pickle.dump(rec, fh)
        self.mem[h] = rec
        tot = sum(rec["cpu"].values())
        log(f"    seed {scene.seed}: {rec['status']} cpu {tot:.1f} s"
            + (f" steps {rec['steps']}" if "steps" in rec else "")
            + (f" ({rec.get('message', '')[:100]})" if rec["status"] != "ok" else ""))
        return rec


# ------------------------------------------------------------------------ statistics
def _errors(rec_curves: list[StepCurve], rec_fit: dict, ref_curves: list[StepCurve],
            ref_fit: dict) -> dict[str, float]:
    return {"dS": max_step_difference(rec_curves, ref_curves),
            "alpha": abs(rec_fit["alpha"] / ref_fit["alpha"] - 1.0),
            "n": abs(rec_fit["n"] / ref_fit["n"] - 1.0),
            "dSr": abs(rec_fit["s_r"] - ref_fit["s_r"]),
            "dSmax": abs(rec_fit["s_max"] - ref_fit["s_max"])}


def _mean_fit(fits: list[dict]) -> dict[str, float]:
    return {k: float(np.mean([f[k] for f in fits])) for k in ("alpha", "n", "s_r", "s_max")}


def ensemble_errors(runs: list[dict], refs: list[dict], procs: list[str],
                    leave_one_out: bool = False) -> dict[str, Any]:
    """Per-process errors of each run against the mean of the reference runs (for the noise
    floor, leave_one_out: each reference run against the mean of the others), their mean/sd
    over runs, and the bias of the runs' ensemble mean."""
    ok = [r for r in runs if r["status"] == "ok"]
    refs = [r for r in refs if r["status"] == "ok"]
    out: dict[str, Any] = {"n_ok": len(ok), "n_runs": len(runs), "per_run": [], "procs": {}}
    if not ok or len(refs) < (2 if leave_one_out else 1):
        return out
    per_run = []
    for r in ok:
        pool = [q for q in refs if q is not r] if leave_one_out else refs
        e = {}
        for p in procs:
            e[p] = _errors([r["curves"][p]], r["fits"][p], [q["curves"][p] for q in pool],
                           _mean_fit([q["fits"][p] for q in pool]))
        per_run.append(e)
    out["per_run"] = per_run
    for p in procs:
        d = {}
        for m in METRICS:
            v = np.array([e[p][m] for e in per_run])
            d[m] = (float(np.mean(v)), float(np.std(v, ddof=1)) if v.size > 1 else 0.0)
        if not leave_one_out:
            mf, mr = _mean_fit([r["fits"][p] for r in ok]), _mean_fit([q["fits"][p] for q in refs])
            b = _errors([r["curves"][p] for r in ok], mf, [q["curves"][p] for q in refs], mr)
            d["bias"] = b
            d["shift"] = {"alpha": mf["alpha"] / mr["alpha"] - 1.0, "n": mf["n"] / mr["n"] - 1.0,
                          "s_r": mf["s_r"] - mr["s_r"], "s_max": mf["s_max"] - mr["s_max"]}
        out["procs"][p] = d
    # worst process per run
    d = {}
    for m in METRICS:
        v = np.array([max(e[p][m] for p in procs) for e in per_run])
        d[m] = (float(np.mean(v)), float(np.std(v, ddof=1)) if v.size > 1 else 0.0)
    if not leave_one_out:
        d["bias"] = {m: max(out["procs"][p]["bias"][m] for p in procs) for m in METRICS}
    out["procs"]["worst"] = d
    return out


def porosity_slopes(runs: list[dict], procs: list[str]) -> dict[str, dict[str, float]]:
    """Least-squares slope d ln(alpha) / d phi (nominal porosity) per process over runs of one
    material and N that differ only in DEM settings and seeds; with its standard error."""
    ok = [r for r in runs if r["status"] == "ok"]
    phi = np.array([r["porosity_nominal"] for r in ok])
    out = {}
    for p in procs:
        y = np.log([r["fits"][p]["alpha"] for r in ok])
        x = phi - phi.mean()
        sxx = float(x @ x)
        if len(ok) < 3 or sxx <= 0:
            out[p] = {"slope": 0.0, "se": math.inf, "n_runs": len(ok)}
            continue
        b = float(x @ (y - y.mean()) / sxx)
        res = y - y.mean() - b * x
        out[p] = {"slope": b, "se": float(math.sqrt(res @ res / (len(ok) - 2) / sxx)),
                  "n_runs": len(ok)}
    return out


def at_porosity(r: dict, slopes: dict | None, target: float) -> dict:
    """The run with alpha moved to the target porosity, alpha exp(-b (phi - target)) (a copy;
    slopes None: unchanged)."""
    if slopes is None or r["status"] != "ok":
        return r
    out = dict(r)
    out["fits"] = {p: dict(f, alpha=f["alpha"] * math.exp(
        -slopes[p]["slope"] * (r["porosity_nominal"] - target))) if p in slopes else f
        for p, f in r["fits"].items()}
    return out


def _cost(runs: list[dict], stages=("packing", "network", "invasion", "fit")) -> dict:
    ok = [r for r in runs if r["status"] == "ok"]
    out = {}
    for kind in ("cpu", "wall"):
        for s in stages:
            v = [r[kind].get(s, 0.0) for r in ok]
            out[f"{kind}_{s}"] = float(np.mean(v)) if v else math.nan
        tot = [sum(r[kind].get(s, 0.0) for s in stages) for r in ok]
        out[f"{kind}_total"] = float(np.mean(tot)) if tot else math.nan
        out[f"{kind}_total_sd"] = float(np.std(tot, ddof=1)) if len(tot) > 1 else 0.0
    st = [r["steps"] for r in ok if "steps" in r]
    out["steps"] = float(np.mean(st)) if st else math.nan
    return out


# ------------------------------------------------------------------------ the study
def log(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def study(args) -> dict[str, Any]:
    base = load_scene(BASE_SCENE)
    n_base = 300 if args.quick else 4000
    seeds = list(range(1, 1 + (args.seeds or (2 if args.quick else 5))))
    # DEM step budget: ~20 x the base case's ~1650 steps (a setting that needs more is no
    # trade-off worth having; its runs end with the driver's step-budget error)
    base = base.replace(**{"packing.n_particles": n_base, "packing.max_steps": MAX_STEPS})
    procs = list(base.invasion["processes"])
    store = RunStore(Path(args.work))
    ks = knobs(args.quick)
    if args.only:
        ks = [k for k in ks if k.name in args.only or k.name.split()[0] in args.only]
    pcs = next(k for k in knobs(args.quick) if k.name == "pc_steps (protocol)").values
    pcf = next(k for k in knobs(args.quick) if k.name == "pc_steps (fit)").values
    _warm_up()
    results: dict[str, Any] = {"knobs": {}, "n_base": n_base, "seeds": seeds,
                               "processes": procs}
    t_all = time.perf_counter()
    # the base runs first: reference spread at the default N, and the pc_steps study
    log(f"base case N = {n_base}, seeds {seeds}")
    base_runs = [store.get(base.replace(seed=s), (pcs, pcf), log) for s in seeds]
    all_runs: dict[str, dict] = {}
    for k in ks:                      # 1. every run
        log(f"knob {k.name}: {k.values}")
        if k.kind == "pc":
            continue
        all_runs[k.name] = {}
        for v in k.values:
            log(f"  {k.key} = {v}")
            all_runs[k.name][v] = [store.get(base.replace(**{k.key: v, "seed": s}), None, log)
                                   for s in seeds]
    n_noise = 6 if args.quick else NOISE_SEEDS
    log(f"noise yardstick: {n_noise} base runs")
    noise_runs = base_runs + [store.get(base.replace(seed=s), None, log)
                              for s in range(len(seeds) + 1, n_noise + 1)]
    # 2. alpha depends on the porosity a packing lands at inside the tolerance band: the slope
    # d ln(alpha) / d phi over every run at the base N
    pool = {r["hash"]: r for runs in all_runs.values() for rs in runs.values() for r in rs
            if r.get("n_particles") == n_base}
    pool.update({r["hash"]: r for r in noise_runs})
    target = float(base.packing["porosity"])
    results["porosity_slope"] = porosity_slopes(list(pool.values()), procs)
    results["porosity_target"] = target
    # 3. errors
    for k in ks:
        if k.kind == "pc":
            results["knobs"][k.name] = pc_knob(k, base_runs, procs)
            continue
        slope = results["porosity_slope"] if k.porosity_corrected else None
        runs_of = {v: [at_porosity(r, slope, target) for r in rs]
                   for v, rs in all_runs[k.name].items()}
        refs = runs_of[k.reference]
        noise = ensemble_errors(refs, refs, procs, leave_one_out=True)
        rows = {}
        for v in k.values:
            e = ensemble_errors(runs_of[v], refs, procs)
            if v == k.reference:   # its own spread (each run against the others' mean)
                e = dict(noise, procs={p: dict(d, bias={m: 0.0 for m in METRICS})
                                       for p, d in noise["procs"].items()})
            rows[v] = {"errors": e, "cost": _cost(runs_of[v]),
                       "messages": [r.get("message") for r in runs_of[v]
                                    if r["status"] != "ok"],
                       "runs": [_run_summary(r) for r in all_runs[k.name][v]]}
            phis = [r["porosity_nominal"] for r in runs_of[v] if r["status"] == "ok"]
            rows[v]["porosity_error"] = (float(np.mean(phis)) - target if phis else math.nan,
                                         float(np.std(phis)) if phis else math.nan)
            if k.kind == "n":      # the realisation spread at this N
                rows[v]["spread"] = ensemble_errors(runs_of[v], runs_of[v], procs,
                                                    leave_one_out=True)
        results["knobs"][k.name] = {"knob": k, "rows": rows, "noise": noise}
    results["base_noise"] = base_noise([at_porosity(r, results["porosity_slope"], target)
                                        for r in noise_runs], procs)
    every = {r["hash"]: r for rs in all_runs.values() for v in rs.values() for r in v}
    every.update({r["hash"]: r for r in noise_runs})
    results["compute"] = {"runs": len(every),   # what the study cost (cached runs included)
                          "wall_s": float(sum(sum(r["wall"].values()) for r in every.values())),
                          "cpu_s": float(sum(sum(r["cpu"].values()) for r in every.values()))}
    okp = [r for r in pool.values() if r["status"] == "ok"]
    results["cost_model"] = {   # CPU per DEM step and of the other stages, base N (medians)
        "cpu_per_step": float(np.median([r["cpu"]["packing"] / r["steps"] for r in okp])),
        "cpu_other": float(np.median([sum(r["cpu"][s] for s in ("network", "invasion", "fit"))
                                      for r in okp])), "n_runs": len(okp)}
    for kd in results["knobs"].values():
        kd["knee"] = knee(kd["knob"], kd["rows"], results["base_noise"])
    results["study_wall_s"] = time.perf_counter() - t_all
    return results


def pc_knob(k: Knob, base_runs: list[dict], procs: list[str]) -> dict[str, Any]:
    """pc_steps knobs: deterministic on each base network; statistics over the base seeds."""
    which = "protocol" if "protocol" in k.name else "fit"
    ok = [r for r in base_runs if r["status"] == "ok"]
    rows = {}
    for v in k.values:
        per_run = []
        costs = []
        for r in ok:
            st = r["pc_study"]
            e = {}
            for p in procs:
                ref = st["reference"][p]
                got = st[which][v]["procs"][p]
                e[p] = {"dS": got["dS_levels"],
                        "alpha": abs(got["alpha"] / ref["alpha"] - 1.0),
                        "n": abs(got["n"] / ref["n"] - 1.0),
                        "dSr": abs(got["s_r"] - ref["s_r"]),
                        "dSmax": abs(got["s_max"] - ref["s_max"])}
            per_run.append(e)
            costs.append(st[which][v])
        d: dict[str, Any] = {}
        for p in [*procs, "worst"]:
            dd = {}
            for m in METRICS:
                vals = np.array([max(e[q][m] for q in procs) if p == "worst" else e[p][m]
                                 for e in per_run])
                dd[m] = (float(np.mean(vals)), float(np.std(vals, ddof=1))
                         if vals.size > 1 else 0.0)
            d[p] = dd
        cost = {}
        for kind in ("cpu", "wall"):
            for s in ("invasion", "fit"):
                cost[f"{kind}_{s}"] = float(np.mean([c[kind].get(s, 0.0) for c in costs]))
            tot = [sum(c[kind].values()) for c in costs]
            cost[f"{kind}_total"] = float(np.mean(tot))
            cost[f"{kind}_total_sd"] = float(np.std(tot, ddof=1)) if len(tot) > 1 else 0.0
        if which == "fit":      # event invasion is part of every fit's pipeline
            inv_c = float(np.mean([r["cpu"]["invasion"] for r in ok]))
            inv_w = float(np.mean([r["wall"]["invasion"] for r in ok]))
            cost.update(cpu_invasion=inv_c, wall_invasion=inv_w)
            cost["cpu_total"] += inv_c
            cost["wall_total"] += inv_w
        rows[v] = {"errors": {"n_ok": len(ok), "n_runs": len(base_runs), "procs": d,
                              "per_run": per_run}, "cost": cost, "messages": []}
    return {"knob": k, "rows": rows, "noise": None}


def base_noise(runs: list[dict], procs: list[str], k: int = 5) -> dict[str, Any]:
    """Realisation noise of the base case, matched to the knobs' statistic: each run against
    the mean of the k runs after it (cyclically), mean over runs (worst process)."""
    ok = [r for r in runs if r["status"] == "ok"]
    if len(ok) < k + 1:
        return {}
    vals = {m: [] for m in METRICS}
    for j, r in enumerate(ok):
        pool = [ok[(j + 1 + i) % len(ok)] for i in range(k)]
        e = ensemble_errors([r], pool, procs)["per_run"][0]
        for m in METRICS:
            vals[m].append(max(e[p][m] for p in procs))
    return {m: float(np.mean(v)) for m, v in vals.items()} | {
        f"{m}_sd": float(np.std(v, ddof=1)) for m, v in vals.items()} | {"n_runs": len(ok)}


def knee(k: Knob, rows: dict, noise: dict[str, float]) -> dict[str, Any]:
    """The recommended setting and why (rules in the module docstring)."""
    ok, why = {}, {}
    for v in k.values:
        r = rows[v]
        e = r["errors"]
        if e["n_ok"] < e["n_runs"] or not e["procs"]:
            ok[v] = False
            why[v] = f"{e['n_runs'] - e['n_ok']} of {e['n_runs']} runs failed"
            r.update(acceptable=False, why=why[v])
            continue
        worst = e["procs"]["worst"]
        if k.kind == "n":          # finite-size bias within fixed tolerances
            bias = worst["bias"]
            bad = {m: (bias[m], tol) for m, tol in N_TOLERANCE.items() if bias[m] > tol}
            ok[v] = not bad
            why[v] = ("bias within tolerance" if not bad else "bias above tolerance: "
                      + ", ".join(f"{METRIC_LABEL[m]} {b:.2g} > {t:.2g}"
                                  for m, (b, t) in bad.items()))
        else:
            factor = NOISE_RATIO if k.kind == "dem" else PC_RATIO[k.name]
            ratios = {}
            for m in METRICS:
                floor, err = noise.get(m, 0.0), worst[m][0]
                ratios[m] = err / floor if floor > 1e-12 else (0.0 if err <= 1e-12 else
                                                                math.inf)
            r["noise_ratio"] = ratios
            bad = {m: x for m, x in ratios.items() if x > factor}
            ok[v] = not bad
            why[v] = (f"within {factor:g} x noise" if not bad else
                      f"above {factor:g} x noise: " + ", ".join(
                          f"{METRIC_LABEL[m]} x{x:.2g}" for m, x in bad.items()))
        r["acceptable"] = ok[v]
        r["why"] = why[v]
    good = [v for v in k.values if ok[v]]
    if k.kind == "n":          # from the knee on, every larger N must be acceptable too
        bad_at = [i for i, v in enumerate(k.values) if not ok[v]]
        good = list(k.values[bad_at[-1] + 1:]) if bad_at else list(k.values)
        if good:
            return {"value": good[0], "why": why[good[0]] + " (and at every larger N)"}
    if not good:
        return {"value": k.reference, "why": "no cheaper setting is acceptable: the reference"}
    if k.kind == "pc":         # cost flat within timing noise: the smallest acceptable value
        best = good[0]
        return {"value": best, "why": why[best]}
    what = "steps" if k.kind == "dem" else "cpu_total"
    cost = {v: rows[v]["cost"][what] for v in good}
    cmin = min(cost.values())
    tied = [v for v in good if cost[v] <= COST_TIE * cmin]
    # values run coarse -> fine: the reference if tied (restitution has no 'finer'), else the
    # finest of the tied
    best = k.reference if k.reference in tied else tied[-1]
    return {"value": best, "why": why[best], what: cost[best]}


def _run_summary(r: dict) -> dict[str, Any]:
    keys = ("seed", "status", "message", "steps", "porosity_nominal", "porosity_void",
            "pressure", "pressure_target", "unbalanced", "coordination", "n_units",
            "n_particles", "timestep")
    d = {k: r[k] for k in keys if k in r}
    d["wall"] = r["wall"]
    d["cpu"] = r["cpu"]
    if "fits" in r:
        d["fits"] = r["fits"]
    return d


def _warm_up() -> None:
    """Compile the numba kernels and start LAMMPS once before anything is timed."""
    from granpore.pipeline import run_scene

    s = load_scene(BASE_SCENE).replace(**{"packing.n_particles": 60, "seed": 99})
    try:
        run_scene(s, None, cache=False, figure=False)
    except Exception as exc:  # pragma: no cover - warm-up only
        print(f"warm-up failed: {exc}", file=sys.stderr)


# ------------------------------------------------------------------------ outputs
def _fmt(x: float, sd: float | None = None) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    s = f"{x:.2g}" if abs(x) < 0.01 or abs(x) >= 100 else f"{x:.3f}"
    if sd is not None and math.isfinite(sd):
        s += f" ± {sd:.1g}"
    return s


def _val(v) -> str:
    if isinstance(v, float) and (v >= 1e3 or v < 1e-2):
        return f"{v:.0e}"
    return str(v)


def csv_rows(res: dict) -> list[dict[str, Any]]:
    rows = []
    for name, kd in res["knobs"].items():
        k = kd["knob"]
        for v, r in kd["rows"].items():
            e = r["errors"]
            for p, d in e["procs"].items():
                row = {"knob": name, "key": k.key or "invasion.pc_steps", "value": v,
                       "reference": v == k.reference, "process": p, "n_ok": e["n_ok"],
                       "n_runs": e["n_runs"], **{f"{c}": r["cost"].get(c, math.nan)
                                                 for c in ("cpu_total", "cpu_total_sd",
                                                           "cpu_packing", "cpu_network",
                                                           "cpu_invasion", "cpu_fit",
                                                           "wall_total", "wall_packing",
                                                           "wall_network", "wall_invasion",
                                                           "wall_fit", "steps")}}
                for m in METRICS:
                    row[f"{m}_mean"], row[f"{m}_sd"] = d[m]
                    if "bias" in d:
                        row[f"{m}_bias"] = d["bias"][m]
                    nz = kd["noise"]["procs"].get(p) if kd["noise"] and kd["noise"].get(
                        "procs") else None
                    row[f"{m}_noise"] = nz[m][0] if nz else math.nan
                for m, x in d.get("shift", {}).items():
                    row[f"{m}_shift"] = x
                sp = r.get("spread", {}).get("procs", {}).get(p)
                if sp:
                    for m in METRICS:
                        row[f"{m}_spread"] = sp[m][0]
                row["acceptable"] = r.get("acceptable")
                row["recommended"] = v == kd["knee"]["value"]
                rows.append(row)
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    import pandas as pd

    with atomic_path(path) as tmp:
        pd.DataFrame(rows).to_csv(tmp, index=False, float_format="%.6g")


def markdown(res: dict, args) -> str:
    out = [f"# Error against run time ({'quick' if args.quick else 'full'} study)", "",
           f"Base case: `{BASE_SCENE.relative_to(ROOT)}` at N = {res['n_base']} "
           f"(nominal porosity 0.30, Q = 20, E = 1e5 Pa, 1000 Pa), processes "
           f"{' + '.join(res['processes'])}; seeds {res['seeds']}. Errors: mean ± sd over "
           "seeds of the worse of the two processes, against the reference ensemble's mean "
           "(per process in the CSV). Noise = the same statistic for each reference run "
           "against the mean of the other reference runs. CPU = mean CPU seconds per run "
           "(all stages; for pc_steps: invasion + fit).", ""]
    pn = res.get("base_noise") or {}
    if pn:
        out += [f"Realisation noise of the base case ({pn['n_runs']} seeds at N = "
                f"{res['n_base']}, each against the mean of 5 others; the yardstick of the DEM "
                "and pc_steps knobs): " + ", ".join(
                    f"{METRIC_LABEL[m]} {_fmt(pn[m], pn[m + '_sd'])}" for m in METRICS), ""]
    sl = res.get("porosity_slope") or {}
    if sl:
        out += ["α depends on the porosity a packing lands at inside its tolerance band: d ln α "
                "/ d φ = " + ", ".join(f"{v['slope']:.2f} ± {v['se']:.2f} ({p})"
                                       for p, v in sl.items())
                + f" over {next(iter(sl.values()))['n_runs']} runs at N = {res['n_base']}. "
                "Except for porosity_tolerance itself, α errors compare α moved to the target "
                "porosity, α exp(−b (φ − φ_target)): a knob is judged by its own effect, not by "
                "where in the ±tolerance band its packings land.", ""]
    out += ["## Recommended defaults", "", "| knob | recommended | why |", "|---|---|---|"]
    for name, kd in res["knobs"].items():
        kn = kd["knee"]
        out.append(f"| {name} | {_val(kn['value'])} | {kn['why']} |")
    for name, kd in res["knobs"].items():
        k = kd["knob"]
        out += ["", f"## {name}" + (f" (`{k.key}`)" if k.key else ""), ""]
        if kd["noise"] and kd["noise"].get("procs"):
            nz = kd["noise"]["procs"]["worst"]
            out.append("Noise floor (reference spread): " + ", ".join(
                f"{METRIC_LABEL[m]} {_fmt(nz[m][0])}" for m in METRICS))
            out.append("")
        out.append("| value | ok runs | CPU [s] | wall [s] | DEM steps | φ − target | "
                   + " | ".join(METRIC_LABEL[m] for m in METRICS)
                   + " | bias max|ΔS|, |Δα|/α | verdict |")
        out.append("|---" * (8 + len(METRICS)) + "|")
        for v, r in kd["rows"].items():
            e, c = r["errors"], r["cost"]
            mark = (" (ref)" if v == k.reference else "") + (" **←**" if v == kd["knee"][
                "value"] else "")
            if e["procs"]:
                w = e["procs"]["worst"]
                errs = " | ".join(_fmt(*w[m]) for m in METRICS)
            else:
                errs = " | ".join("-" for _ in METRICS)
            b = e["procs"].get("worst", {}).get("bias") if e["procs"] else None
            bias = f"{_fmt(b['dS'])}, {_fmt(b['alpha'])}" if b else "-"
            verdict = r.get("why", "")
            if r["messages"]:
                verdict += "; " + r["messages"][0][:120]
            pe = r.get("porosity_error")
            phi = (f"{pe[0]:+.4f} ± {pe[1]:.1g}" if pe and math.isfinite(pe[0]) else "-")
            out.append(f"| {_val(v)}{mark} | {e['n_ok']}/{e['n_runs']} | "
                       f"{_fmt(c['cpu_total'])} | {_fmt(c['wall_total'])} | "
                       f"{_fmt(c.get('steps', math.nan))} | {phi} | {errs} | {bias} "
                       f"| {verdict} |")
    c = res.get("compute", {})
    out += ["", f"{c.get('runs', 0)} pipeline runs, {c.get('wall_s', 0):.0f} s wall / "
            f"{c.get('cpu_s', 0):.0f} s CPU in their stages (timed when each ran; runs kept in "
            f"--work are reused); this invocation {res['study_wall_s']:.0f} s.", ""]
    return "\n".join(out)


def figure(res: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401

    names = list(res["knobs"])
    ncol = 3
    nrow = math.ceil(len(names) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.4 * nrow), squeeze=False)
    colours = dict(zip(METRICS, ("C0", "C1", "C2", "C3", "C4")))
    floor = 1e-5
    for ax, name in zip(axes.ravel(), names):
        kd = res["knobs"][name]
        k = kd["knob"]
        vals = [v for v in k.values if kd["rows"][v]["errors"]["procs"]]
        if k.kind == "dem":     # modelled from the DEM steps (load-independent)
            cm = res["cost_model"]
            x = np.array([kd["rows"][v]["cost"]["steps"] * cm["cpu_per_step"] + cm["cpu_other"]
                          for v in vals])
            xlabel = (f"CPU s per run (DEM steps x {1e3 * cm['cpu_per_step']:.2f} ms + "
                      f"{cm['cpu_other']:.2f} s)")
        elif k.kind == "pc":    # the cost does not depend on n
            x = np.array(vals, float)
            cost = [kd["rows"][v]["cost"]["cpu_total"] for v in vals]
            xlabel = f"Pc levels n (CPU {np.mean(cost):.2f} ± {np.std(cost):.2f} s at any n)"
        else:
            x = np.array([kd["rows"][v]["cost"]["cpu_total"] for v in vals])
            xlabel = "CPU s per run"
        for m in METRICS:
            y = np.array([kd["rows"][v]["errors"]["procs"]["worst"][m][0] for v in vals])
            sd = np.array([kd["rows"][v]["errors"]["procs"]["worst"][m][1] for v in vals])
            yy = np.maximum(y, floor)
            ax.errorbar(x, yy, yerr=np.minimum(sd, yy * 0.95), color=colours[m], marker="o",
                        ms=3, lw=1, capsize=2, label=METRIC_LABEL[m])
            if k.kind == "n" and kd["noise"] and kd["noise"].get("procs"):
                level = kd["noise"]["procs"]["worst"][m][0]
            else:
                level = res.get("base_noise", {}).get(m)
            if level:
                ax.axhline(max(level, floor), color=colours[m], ls=":", lw=0.8)
        for v, xi in zip(vals, x):
            ax.annotate(_val(v), (xi, floor), textcoords="offset points", xytext=(0, 2),
                        fontsize=6, ha="center", rotation=90)
        kv = kd["knee"]["value"]
        if kv in vals:
            ax.axvline(x[vals.index(kv)], color="k", lw=0.8, ls="--")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_ylim(floor * 0.7, 1.5)
        if len(x) and np.all(np.isfinite(x)) and x.min() > 0:
            ax.set_xlim(x.min() / 1.15, x.max() * 1.15)   # also when every x is the same
        ax.set_title(f"{name} (→ {_val(kv)})", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=7)
        narrow = len(x) and x.max() / max(x.min(), 1e-300) < 20
        ax.xaxis.set_minor_formatter(matplotlib.ticker.FormatStrFormatter("%.3g") if narrow
                                     else matplotlib.ticker.NullFormatter())
        ax.tick_params(axis="x", which="minor", labelsize=6)
        ax.set_ylabel("error", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.suptitle("Error vs CPU time per knob (dotted: realisation noise at N = "
                 f"{res['n_base']}, for N the spread at the largest N; dashed: recommended)",
                 fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)


def write_outputs(res: dict, args) -> dict[str, Path]:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"csv": out / "error_vs_runtime.csv", "md": out / "error_vs_runtime.md",
             "png": out / "error_vs_runtime.png", "json": out / "runs.json"}
    write_csv(csv_rows(res), paths["csv"])
    write_text(paths["md"], markdown(res, args))
    figure(res, paths["png"])
    from granpore import __version__
    from granpore.cache import lammps_version

    meta = {"command": " ".join(sys.argv), "quick": args.quick, "base_scene": str(
        BASE_SCENE.relative_to(ROOT)), "n_base": res["n_base"], "seeds": res["seeds"],
        "processes": res["processes"], "study_wall_s": res["study_wall_s"],
        "granpore": __version__, "lammps": lammps_version(), "python": platform.python_version(),
        "machine": platform.machine(), "cpu_count": os.cpu_count(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "noise_ratio": NOISE_RATIO, "pc_ratio": PC_RATIO,
        "porosity_slope": res.get("porosity_slope"), "cost_model": res.get("cost_model"),
        "compute": res.get("compute"),
        "base_noise": res.get("base_noise"), "ref_fit_samples": REF_FIT_SAMPLES,
        "recommended": {n: kd["knee"] for n, kd in res["knobs"].items()},
        "knobs": {n: {"knob": kd["knob"], "rows": {str(v): {"cost": r["cost"],
                                                            "runs": r.get("runs", []),
                                                            "messages": r["messages"]}
                                                   for v, r in kd["rows"].items()}}
                  for n, kd in res["knobs"].items()}}
    write_json(paths["json"], meta)
    return paths


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small N, 2 seeds, 3 values per knob")
    ap.add_argument("--out", default=None, help="output folder (default results/"
                    "error_vs_runtime, quick: results/error_vs_runtime_quick)")
    ap.add_argument("--work", default=None, help="folder keeping every run (resume)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per setting")
    ap.add_argument("--only", nargs="*", help="only these knobs (names as in the table)")
    args = ap.parse_args(argv)
    tag = "error_vs_runtime" + ("_quick" if args.quick else "")
    args.out = args.out or str(ROOT / "results" / tag)
    args.work = args.work or str(ROOT / "out" / f"{tag}_work")
    res = study(args)
    paths = write_outputs(res, args)
    print(markdown(res, args))
    print("wrote " + ", ".join(str(p) for p in paths.values()), file=sys.stderr)
    res["paths"] = paths
    return res


if __name__ == "__main__":
    main()
