"""The `granpore` command line.

    granpore pack SCENE.toml --out DIR        DEM packing -> DIR/packing.dump, DIR/packing.json
    granpore network PACKING --out DIR        pore network -> DIR/network.npz, summary
    granpore run SCENE.toml --out DIR         everything: curves, fits.json, pcs.png
    granpore curves PACKING --out DIR         curves from an existing dump or x y z r file
                                              (--protocol event|steps|sweeps, --sweeps-off)
    granpore plan SCENE.toml                  the stages that would run, and which are cached
    granpore sweep SWEEP.toml --out DIR       many scenes on Dask, into a catalog
    granpore fit MEASURED.csv --out DIR       retention models fitted to measured data
    granpore law SWEEP_OUT --out law.json     the closed forms of a sweep as a material law
    granpore cache [--clear] [--older-than D] what the stage cache holds, and clearing it
    granpore examples                         the shipped scenes (SCENE may be their bare name)

Errors are reported in one line (no traceback; `--debug` shows it). Exit codes:

    0    success
    1    a computation or the system failed (DEM error, disk full, ...)
    2    bad input: scene, packing file, options, an unusable --out (before any work starts)
    3    `sweep` finished, but some scenes failed (see the catalog)
    130  interrupted (Ctrl-C); 143: terminated (SIGTERM). A sweep resumes where it stopped.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from .errors import GranporeError

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "passive")

log = logging.getLogger("granpore")


def _input_errors() -> tuple[type[BaseException], ...]:
    from .network.core import NetworkError
    from .outputs import OutputError
    from .packing.core import PackingError
    from .psd import PSDError
    from .scene import SceneError

    errs: list[type[BaseException]] = [SceneError, PackingError, PSDError, NetworkError,
                                       FileNotFoundError, OutputError, UsageError]
    try:
        from .vangenuchten import FitError

        errs.append(FitError)
    except ImportError:
        pass
    from .material_law import LawError
    from .measured import MeasuredDataError

    errs += [MeasuredDataError, LawError]
    return tuple(errs)


class UsageError(GranporeError):
    """A bad command-line value (one line naming the option, the value and what is allowed)."""


class Terminated(KeyboardInterrupt):
    """SIGTERM (what batch schedulers send), handled like Ctrl-C."""


def _on_sigterm(signum, frame):
    raise Terminated()


EXIT_SCENES_FAILED = 3


def _run_errors() -> tuple[type[BaseException], ...]:
    """Errors of a run that failed (a DEM that did not settle, ...): every GranporeError that
    is not bad input; one line, no traceback, exit 1."""
    return (GranporeError,)


# ----------------------------------------------------------------------------- progress
class Progress:
    """A tqdm status bar on a terminal (phase, porosity, pressure, friction); log lines
    every ~10 s otherwise. While a bar is drawn, log lines go through it (`tqdm.write`), so
    they get their own line; the bar starts counting at the first step it is given, so its
    rate is that of the steps actually run."""

    def __init__(self, enabled: bool | None = None):
        self.tty = sys.stderr.isatty() if enabled is None else enabled
        self.bar = None
        self._last = 0.0

    def __call__(self, d: dict) -> None:
        import time

        if "stage" in d:
            self.close()
            log.info("stage: %s", d["stage"])
            return
        text = _format_progress(d)
        if self.tty:
            step = int(d.get("step", 0))
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=None, unit=" steps", dynamic_ncols=True, leave=False,
                                file=sys.stderr, initial=step)
            elif step >= self.bar.n:
                self.bar.update(step - self.bar.n)
            else:  # the step counter went back (a new LAMMPS run): count from there
                self.bar.reset()
                self.bar.initial = self.bar.n = self.bar.last_print_n = step
            self.bar.set_postfix_str(text, refresh=True)
        elif time.monotonic() - self._last > 10:
            self._last = time.monotonic()
            log.info("%s", text)

    def close(self):
        if self.bar is not None:
            self.bar.close()
            self.bar = None


class _LogHandler(logging.StreamHandler):
    """Log lines on stderr; through tqdm while a progress bar (the DEM's, the sweep's) is
    drawn, so that a line never lands on the bar."""

    def emit(self, record: logging.LogRecord) -> None:
        tq = sys.modules.get("tqdm")  # no bar unless tqdm was imported: no import here
        if tq is None or not getattr(tq.tqdm, "_instances", None):
            return super().emit(record)
        try:
            tq.tqdm.write(self.format(record), file=self.stream)
        except Exception:
            self.handleError(record)


def _format_progress(d: dict) -> str:
    parts = [str(d.get("phase", ""))]
    if "porosity" in d:
        parts.append(f"porosity {d['porosity']:.4f}")
    if "pressure" in d:
        parts.append(f"P {d['pressure']:.4g} Pa")
    if "friction_deg" in d:
        parts.append(f"friction {d['friction_deg']:.3g}°")
    if "unbalanced" in d:
        parts.append(f"unbalanced {d['unbalanced']:.2g}")
    return " | ".join(p for p in parts if p)


# ----------------------------------------------------------------------------- commands
def cmd_pack(args) -> int:
    from ._atomic import write_json
    from .cache import StageCache
    from .outputs import check_output_dir, staged_output
    from .packing.io import write_dump
    from .pipeline import get_packing
    from .scene import load_scene

    scene = load_scene(args.scene)
    out = check_output_dir(args.out)
    prog = Progress(None if not args.quiet else False)
    try:
        cache = StageCache(args.cache_dir, enabled=not args.no_cache)
        packing, hit = get_packing(scene, cache, prog)
    finally:
        prog.close()
    with staged_output(out) as d:
        write_dump(packing, d / "packing.dump")
        write_json(d / "packing.json", packing.metadata)
    m = packing.metadata
    print(f"{'cached ' if hit else ''}packing: {packing.n} spheres -> {out / 'packing.dump'}")
    for k in ("porosity_nominal", "porosity_void", "pressure", "unbalanced_force",
              "coordination_number", "mean_overlap_ratio", "steps", "wall_time_s"):
        if k in m:
            v = m[k]
            print(f"  {k:22s} {v:.5g}" if isinstance(v, float) else f"  {k:22s} {v}")
    return 0


def cmd_network(args) -> int:
    from .outputs import check_output_dir, staged_output
    from .packing.io import read_packing

    theta = _angle_option("--receding-angle", args.receding_angle) or 0.0
    out = check_output_dir(args.out)
    packing = read_packing(args.packing)
    from .network.build import build_network, network_summary

    spec = _merge_option(args.merge)
    if spec.active and args.no_pore_radius:
        raise UsageError(f"--merge {args.merge}: merging needs the pore radii, allowed only "
                         "without --no-pore-radius")
    net = build_network(packing, pore_radius=not args.no_pore_radius, msp=args.msp,
                        saturation_region=args.saturation_region, receding_angle_deg=theta)
    if spec.active:
        from .network.merge import merge_pores

        net = merge_pores(net, spec, packing=packing)
    with staged_output(out) as d:
        net.save(d / "network.npz")
        if args.vtk:
            net.to_vtk(d / "network.vtk", packing)
    summary = network_summary(net, packing)
    if spec.active:
        summary.update(_merge_summary(net))
    print(f"network -> {out / 'network.npz'}")
    for k, v in summary.items():
        print(f"  {k:28s} {v:.6g}" if isinstance(v, float) else f"  {k:28s} {v}")
    return 0


def _merge_option(text):
    """The MergeSpec of a --merge option (UsageError naming the option otherwise)."""
    from .network.merge import MergeSpec

    try:
        return MergeSpec.parse(text)
    except ValueError as exc:
        raise UsageError(f"--merge {text}: {exc}".replace("merge: ", "", 1)) from None


def _merge_summary(net) -> dict:
    md = net.metadata.get("merge", {})
    return {"merge": md.get("label"), "pores": net.n_pores,
            "units_per_internal_pore": md.get("units_per_internal_pore_mean"),
            "units_per_pore_max": md.get("units_per_pore_max"),
            "largest_pore_share": md.get("largest_pore_share"),
            "merge_time_s": md.get("time_s")}


def _print_fits(res) -> None:
    rows = res.summary_rows()
    if not rows:
        print("no fits")
        return
    print(f"{'process':20s} {'alpha [1/Pa]':>12s} {'1/alpha [Pa]':>12s} {'n':>7s} {'S_r':>6s} "
          f"{'S_max':>6s} {'R2':>6s}")
    for r in rows:
        print(f"{r['process']:20s} {r['alpha']:12.4g} {1 / r['alpha']:12.4g} {r['n']:7.3g} "
              f"{r['s_r']:6.3f} {r['s_max']:6.3f} {r['r2']:6.3f}")


def _run_common(scene, args) -> int:
    from .cache import StageCache
    from .pipeline import run_scene

    prog = Progress(None if not args.quiet else False)
    try:
        res = run_scene(scene, args.out, cache=StageCache(args.cache_dir,
                                                            enabled=not args.no_cache),
                        progress=prog, figure=not args.no_figure,
                        compare=getattr(args, "compare", None),
                        compare_porosity=getattr(args, "compare_porosity", None))
    finally:
        prog.close()
    what = "pores (merged)" if res.network.merged else "pore units"
    print(f"{scene.name}: {res.network.n_pores} {what}, {res.network.n_throats} throats; "
          + ", ".join(f"{k} {'cached' if v else 'computed'}" for k, v in res.cached.items()))
    for name, c in res.curves.items():
        st = c.stats
        if "cooperative" in st:
            print(f"{name}: cooperative filling ({st['cooperative']}): {st['filled_by_b']} "
                  f"filled by two menisci (b), {st['filled_by_c']} by meniscus-ring (c), "
                  f"{st['snap_off']} throats snapped off (d)")
        if st.get("ring_water"):
            print(f"{name}: ring water {st['ring_water_final']:.4f} of S at the end")
    _print_fits(res)
    if res.comparison is not None:
        from .compare import comparison_table

        print(f"measured: {res.comparison['source']}")
        print(comparison_table(res.comparison))
    print(f"outputs in {args.out}: " + ", ".join(sorted(p.name for p in res.paths.values())))
    return 0


def cmd_run(args) -> int:
    from .scene import load_scene

    scene = load_scene(args.scene)
    if args.packing:
        scene = scene.replace(**{"packing.file": str(Path(args.packing).resolve())})
    angles = _angle_changes(args)
    if angles:
        scene = scene.replace(**angles)
    if args.merge is not None:
        scene = scene.replace(**{"network.merge": _merge_option(args.merge).label})
    coop = _cooperative_change(args)
    if coop:
        scene = scene.replace(**coop)
    return _run_common(scene, args)


def cmd_curves(args) -> int:
    from .scene import from_dict, load_scene

    packing = Path(args.packing).resolve()
    if args.scene:
        scene = load_scene(args.scene).replace(**{"packing.file": str(packing)})
    else:
        scene = from_dict({"name": packing.stem,
                           "material": {"psd": {"kind": "monodisperse", "radius": 1.0}},
                           "packing": {"file": str(packing)}})
    changes = {}
    if args.process:
        changes["invasion.processes"] = [p.strip() for p in args.process.split(",")]
    if args.preset:
        changes["invasion.preset"] = args.preset
    if args.surface_tension is not None:
        if not args.surface_tension > 0:
            raise UsageError(f"--surface-tension: {args.surface_tension!r} N/m, allowed: > 0 "
                             "(water-air: 0.072)")
        changes["invasion.surface_tension"] = args.surface_tension
    if args.protocol:
        changes["invasion.protocol"] = args.protocol
    if args.pc_steps:
        changes["invasion.pc_steps"] = args.pc_steps
    for name in _sweeps_off(args.sweeps_off):
        changes[f"invasion.sweeps.{name}"] = False
    changes.update(_angle_changes(args))
    if args.merge is not None:
        changes["network.merge"] = _merge_option(args.merge).label
    changes.update(_cooperative_change(args))
    if changes:
        scene = scene.replace(**changes)
    return _run_common(scene, args)


def _angle_option(option: str, value: float | None) -> float | None:
    """A contact angle [degrees] given on the command line, checked (UsageError: one line)."""
    if value is None:
        return None
    from .invasion.contact_angle import check_angle

    try:
        return check_angle(option, value)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _angle_changes(args) -> dict:
    """Scene changes of --receding-angle / --advancing-angle (material.*_angle_deg)."""
    out = {}
    for opt, key in (("receding_angle", "receding_angle_deg"),
                     ("advancing_angle", "advancing_angle_deg")):
        v = _angle_option("--" + opt.replace("_", "-"), getattr(args, opt, None))
        if v is not None:
            out[f"material.{key}"] = v
    return out


def _angle_arguments(sp, advancing: bool = True) -> None:
    """--receding-angle (drainage, MS-P radii) and --advancing-angle (imbibition) [deg]."""
    sp.add_argument("--receding-angle", type=float, metavar="DEG",
                    help="receding contact angle theta_r [deg] in [0, 90) of drainage "
                    "(2 gamma cos theta_r / r_ij; MS-P radii at theta_r); default 0")
    if advancing:
        sp.add_argument("--advancing-angle", type=float, metavar="DEG",
                        help="advancing contact angle theta_a [deg] in [0, 90) of imbibition "
                        "(criteria times cos theta_a); default 0")


def _sweeps_off(text: str | None) -> list[str]:
    """Switch names of --sweeps-off (comma-separated; 'all' for every switch)."""
    from .invasion.sweeps import SWITCHES
    from .scene import SceneError

    if not text:
        return []
    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return list(SWITCHES)
    bad = [n for n in names if n not in SWITCHES]
    if bad:
        raise SceneError(f"--sweeps-off: {bad[0]!r}, allowed 'all' or a comma-separated list "
                         f"of {', '.join(SWITCHES)}")
    return names


def cmd_plan(args) -> int:
    from .cache import StageCache
    from .pipeline import plan
    from .scene import load_scene

    scene = load_scene(args.scene)
    print(f"scene {scene.name} (hash {scene.hash()})")
    for row in plan(scene, StageCache(args.cache_dir)):
        print(f"  {row['stage']:9s} {row['status']:7s} {row['why']}")
    return 0


def cmd_examples(args) -> int:
    """List the scenes and sweeps shipped with granpore (usable by their bare name)."""
    import tomllib

    from ._resources import shipped

    for kind in ("scenes", "sweeps"):
        print(f"{kind} (granpore {'run NAME' if kind == 'scenes' else 'sweep PATH'}):")
        for name, path in shipped(kind).items():
            desc = tomllib.loads(path.read_text()).get("description", "")
            print(f"  {name:20s} {desc}")
            print(f"  {'':20s} {path}")
    return 0


def cmd_fit(args) -> int:
    from ._atomic import write_json
    from .compare import fit_measured, fit_table, fits_json, plot_measured
    from .measured import read_measured
    from .outputs import check_output_dir

    out = check_output_dir(args.out)
    models = [m.strip() for m in args.model.split(",")] if args.model else None
    from .retention import MODELS

    for m in models or []:
        if m not in MODELS:
            from .measured import MeasuredDataError

            raise MeasuredDataError(f"--model: {m!r}, allowed {', '.join(MODELS)}")
    data = read_measured(args.measured, porosity=args.porosity,
                         dry_bulk_density=args.dry_bulk_density,
                         water_density=args.water_density)
    res = fit_measured(data, models, porosity=args.porosity)
    write_json(out / "fits.json", fits_json(res))
    fig = plot_measured(res, out / "fits.png", title=Path(args.measured).name)
    print(fit_table(res))
    print(f"outputs in {out}: fits.json, {fig.name}")
    return 0


def cmd_law(args) -> int:
    from .material_law import fit_material_law

    law = fit_material_law(args.sweep_out, variant=args.variant)
    law.save(args.out)
    (p0, p1), (q0, q1) = law.phi_range, law.q_range
    src = law.source
    print(f"material law from {src.get('source')} ({src.get('n_scenes')} scenes"
          + (f", variant {src['variant']}" if "variant" in src else "")
          + f"): phi in [{p0:.4g}, {p1:.4g}], Q in [{q0:.4g}, {q1:.4g}]")
    for proc, forms in law.processes.items():
        for k, f in forms.items():
            r2 = f"R2 {f.r2:.3f}" if f.r2 == f.r2 else "constant"
            print(f"  {proc:20s} {k:6s} {f.text():40s} {r2}")
    print(f"wrote {args.out}")
    if args.richards:
        import numpy as np

        proc = args.process or next(iter(law.processes))
        phis = ([float(x) for x in args.phi.split(",")] if args.phi
                else np.linspace(p0, p1, 5))
        qs = [float(x) for x in args.q.split(",")] if args.q else np.linspace(q0, q1, 5)
        path = law.write_richards_table(args.richards, proc, phis, qs,
                                        length_unit=args.length_unit)
        print(f"wrote {path} ({proc}, alpha in 1/{args.length_unit}; Ks and l not computed)")
    return 0


def cmd_sweep(args) -> int:
    from .outputs import check_output_dir
    from .sweep import failed_scenes, load_sweep, run_sweep

    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers: {args.workers}, allowed: an integer >= 1 "
                         "(leave it out for one worker per core)")
    sw = load_sweep(args.sweep)
    out = check_output_dir(args.out)
    cat = run_sweep(sw, out, scheduler=args.scheduler, workers=args.workers,
                    progress=not args.quiet)
    failed = failed_scenes(cat, sw)
    cat.close()
    if failed:
        print(f"granpore: {len(failed)} of {len(sw.scenes)} scenes failed, see "
              f"{out / 'catalog.sqlite'}", file=sys.stderr)
        return EXIT_SCENES_FAILED
    return 0


def cmd_cache(args) -> int:
    """Sizes per stage; --clear (all, or --stage ...), --older-than DAYS."""
    from .cache import cache_entries, clear_cache, default_cache_dir

    root = Path(args.cache_dir) if args.cache_dir else default_cache_dir()
    if args.older_than is not None and not args.older_than >= 0:
        raise UsageError(f"--older-than: {args.older_than!r} days, allowed: >= 0")
    if args.clear or args.older_than is not None:
        gone = clear_cache(root, args.stage or None, args.older_than, dry_run=not args.clear)
        size = sum(e["bytes"] for e in gone)
        verb = "removed" if args.clear else "would remove (add --clear)"
        print(f"{verb} {len(gone)} entries, {_human(size)} from {root}")
        if args.clear:
            return 0
    entries = [e for e in cache_entries(root) if not args.stage or e["stage"] in args.stage]
    print(f"cache {root}")
    if not entries:
        print("  empty")
        return 0
    rows: dict[tuple[str, str], list[int]] = {}
    for e in entries:
        r = rows.setdefault((e["stage"], e["kind"]), [0, 0])
        r[0] += 1
        r[1] += e["bytes"]
    print(f"  {'stage':10s} {'kind':10s} {'entries':>8s} {'size':>10s}")
    for (stage, kind), (n, b) in sorted(rows.items()):
        print(f"  {stage:10s} {kind:10s} {n:8d} {_human(b):>10s}")
    print(f"  {'total':10s} {'':10s} {len(entries):8d} "
          f"{_human(sum(e['bytes'] for e in entries)):>10s}")
    return 0


def _human(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000.0
    return f"{n:.1f} TB"


# ----------------------------------------------------------------------------- main
SCENE_HELP = "scene TOML file, or the name of a shipped scene (see `granpore examples`)"


def _common(sp, out=True):
    """--out, --cache-dir, --no-cache and --quiet of the commands that compute stages."""
    if out:
        sp.add_argument("--out", required=True, help="output folder")
    sp.add_argument("--cache-dir", default=None, help="stage cache (default "
                    "$GRANPORE_CACHE or ~/.cache/granpore)")
    sp.add_argument("--no-cache", action="store_true", help="recompute every stage")
    sp.add_argument("-q", "--quiet", action="store_true", help="no progress bar")


def _cooperative_argument(sp):
    """--cooperative MECHANISMS (granpore.invasion.cooperative)."""
    sp.add_argument("--cooperative", metavar="MECHANISMS",
                    help="cooperative imbibition: none, all, or a comma list of b (two "
                         "menisci), c (meniscus meets a pendular ring), d (ring merger, "
                         "snap-off); default: the preset's (all for grains)")
    sp.add_argument("--ring-water", action="store_true",
                    help="count the pendular-ring water at the grain contacts in S")


def _cooperative_change(args) -> dict:
    """{'invasion.cooperative': label} of a --cooperative option (UsageError if bad), and
    'invasion.ring_water' for --ring-water."""
    ring = {"invasion.ring_water": True} if getattr(args, "ring_water", False) else {}
    if getattr(args, "cooperative", None) is None:
        return ring
    from .invasion.cooperative import mechanisms_label, parse_mechanisms

    try:
        mech = parse_mechanisms(args.cooperative)
    except ValueError as exc:
        raise UsageError(f"--cooperative {args.cooperative}: "
                         + str(exc).replace("cooperative: ", "", 1)) from None
    return {"invasion.cooperative": mechanisms_label(mech), **ring}


def _merge_argument(sp):
    """--merge CRITERION[:CONSTANT] (granpore.network.merge)."""
    sp.add_argument("--merge", metavar="CRITERION[:CONSTANT]",
                    help="merge the units that split one pore: throat (r_ij >= c min(r_i, r_j), "
                    "c = 0.85), overlap (inscribed spheres overlap, f = 1) or none")


def _add_pack(sub):
    """The `granpore pack` subcommand."""
    sp = sub.add_parser("pack", help="DEM packing of a scene")
    sp.add_argument("scene", help=SCENE_HELP)
    _common(sp)
    sp.set_defaults(func=cmd_pack)


def _add_network(sub):
    """The `granpore network` subcommand."""
    sp = sub.add_parser("network", help="pore-unit network of a packing file")
    sp.add_argument("packing", help="LAMMPS dump or x y z r file")
    sp.add_argument("--out", required=True)
    sp.add_argument("--no-pore-radius", action="store_true",
                    help="skip inscribed-sphere radii (enough for primary drainage)")
    sp.add_argument("--msp", action="store_true", help="also MS-P throat radii")
    sp.add_argument("--saturation-region", default="internal", choices=["internal", "layer"])
    sp.add_argument("--vtk", action="store_true", help="also write network.vtk for ParaView")
    _angle_arguments(sp, advancing=False)
    _merge_argument(sp)
    sp.set_defaults(func=cmd_network)


def _add_run(sub):
    """The `granpore run` subcommand."""
    sp = sub.add_parser("run", help="scene end to end: packing, network, curves, fits, figure")
    sp.add_argument("scene", help=SCENE_HELP)
    sp.add_argument("--packing", help="use this packing file instead of the DEM")
    sp.add_argument("--no-figure", action="store_true")
    sp.add_argument("--compare", metavar="MEASURED.csv",
                    help="measured retention data to draw and fit beside the simulation")
    sp.add_argument("--compare-porosity", type=float, help="porosity turning the measured "
                    "theta into S (default: the file's, else the packing's void porosity)")
    _angle_arguments(sp)
    _merge_argument(sp)
    _cooperative_argument(sp)
    _common(sp)
    sp.set_defaults(func=cmd_run)


def _add_curves(sub):
    """The `granpore curves` subcommand."""
    sp = sub.add_parser("curves", help="curves and fits from an existing packing file")
    sp.add_argument("packing")
    sp.add_argument("--scene", help="take invasion/fit settings from this scene")
    sp.add_argument("--process", help="comma-separated, e.g. primary_drainage,main_imbibition")
    sp.add_argument("--preset", choices=["paper", "yade", "grains"])
    sp.add_argument("--surface-tension", type=float, help="N/m (default 0.072)")
    sp.add_argument("--protocol", choices=["event", "steps", "sweeps"],
                    help="exact event curve (default), Pc steps, or the paper code's sweeps")
    sp.add_argument("--pc-steps", type=int, help="number of Pc levels (steps, sweeps)")
    sp.add_argument("--sweeps-off", metavar="SWITCH[,SWITCH]",
                    help="sweeps switches to turn off ('all' = the step protocol)")
    _angle_arguments(sp)
    sp.add_argument("--no-figure", action="store_true")
    _merge_argument(sp)
    _cooperative_argument(sp)
    _common(sp)
    sp.set_defaults(func=cmd_curves)


def _add_plan(sub):
    """The `granpore plan` subcommand."""
    sp = sub.add_parser("plan", help="show the stages a run would compute or take from cache")
    sp.add_argument("scene", help=SCENE_HELP)
    sp.add_argument("--cache-dir", default=None)
    sp.set_defaults(func=cmd_plan)


def _add_examples(sub):
    """The `granpore examples` subcommand."""
    sp = sub.add_parser("examples", help="list the shipped example scenes and sweeps")
    sp.set_defaults(func=cmd_examples)


def _add_sweep(sub):
    """The `granpore sweep` subcommand."""
    sp = sub.add_parser("sweep", help="many scenes on Dask into a catalog (resumable)")
    sp.add_argument("sweep", help="sweep TOML: a base scene and the axes to vary")
    sp.add_argument("--out", required=True)
    sp.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:port)")
    sp.add_argument("--workers", type=int, help="local workers, >= 1 (default: one per core)")
    sp.add_argument("-q", "--quiet", action="store_true")
    sp.epilog = (f"Exit codes: 0 all scenes done; {EXIT_SCENES_FAILED} the sweep finished but "
                 "some scenes failed (their errors are in OUT/catalog.sqlite); 2 bad input or "
                 "an unreachable --scheduler; 130 Ctrl-C, 143 SIGTERM (rerun the same command "
                 "to resume).")
    sp.set_defaults(func=cmd_sweep)


def _add_fit(sub):
    """The `granpore fit` subcommand."""
    sp = sub.add_parser("fit", help="fit retention models to measured data (CSV)")
    sp.add_argument("measured", help="CSV: suction_pa|suction_hpa|suction_kpa|suction_cm|"
                    "suction_m|pf, theta|saturation|w_g_per_g [, branch]")
    sp.add_argument("--out", required=True, help="output folder (fits.json, fits.png)")
    sp.add_argument("--model", help="comma list (default all): " + ", ".join(
        ("van_genuchten", "van_genuchten_free_m", "brooks_corey", "kosugi", "fredlund_xing",
         "durner")))
    sp.add_argument("--porosity", type=float, help="sample porosity: theta_s <= porosity")
    sp.add_argument("--dry-bulk-density", type=float, help="kg/m^3, for w_g_per_g")
    sp.add_argument("--water-density", type=float, help="kg/m^3 (default 1000)")
    sp.set_defaults(func=cmd_fit)


def _add_law(sub):
    """The `granpore law` subcommand."""
    sp = sub.add_parser("law", help="closed forms alpha(phi, Q), n, S_r, S_max of a sweep")
    sp.add_argument("sweep_out", help="sweep output folder (catalog) or folder with scenes.csv")
    sp.add_argument("--out", required=True, help="law.json to write")
    sp.add_argument("--variant", help="rows of this variant (tables with a variant column)")
    sp.add_argument("--richards", metavar="TABLE.csv",
                    help="also write Van Genuchten parameters per material for a "
                         "Richards solver")
    sp.add_argument("--process", help="process of the Richards table (default the first)")
    sp.add_argument("--phi", help="comma list of porosities (default 5 across the range)")
    sp.add_argument("--q", help="comma list of Q (default 5 across the range)")
    sp.add_argument("--length-unit", default="cm", choices=["m", "cm", "mm"])
    sp.set_defaults(func=cmd_law)


def _add_cache(sub):
    """The `granpore cache` subcommand."""
    sp = sub.add_parser("cache", help="what the stage cache holds; --clear, --older-than")
    sp.add_argument("--cache-dir", default=None, help="stage cache (default "
                    "$GRANPORE_CACHE or ~/.cache/granpore)")
    sp.add_argument("--clear", action="store_true", help="remove entries (all, or those "
                    "selected by --stage / --older-than)")
    sp.add_argument("--stage", action="append", choices=["packing", "network", "merge",
                                                          "geometry", "invasion", "fit",
                                                          "figure"],
                    help="only this stage (repeatable)")
    sp.add_argument("--older-than", type=float, metavar="DAYS", help="only entries not used "
                    "for DAYS days (without --clear: show what would go)")
    sp.set_defaults(func=cmd_cache)


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    p = argparse.ArgumentParser(prog="granpore", description=(
        "Capillary pressure-saturation curves of (swelling) granular materials "
        "(DEM + pore-unit assembly, Sweijen et al. 2016)."),
        epilog=("Exit codes: 0 success; 1 a computation or the system failed; 2 bad input "
                f"(scene, packing file, option, --out); {EXIT_SCENES_FAILED} sweep finished "
                "with failed scenes; 130 Ctrl-C; 143 SIGTERM."))
    p.add_argument("--version", action="version", version=f"granpore {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_add_pack, _add_network, _add_run, _add_curves, _add_plan, _add_examples,
                _add_sweep, _add_fit, _add_law, _add_cache):
        add(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if not getattr(args, "quiet", False)
                        else logging.WARNING, format="%(levelname)s %(name)s: %(message)s",
                        handlers=[_LogHandler(sys.stderr)])
    import signal

    try:
        signal.signal(signal.SIGTERM, _on_sigterm)
    except ValueError:  # not the main thread (main() called from a thread)
        pass
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        term = isinstance(exc, Terminated)
        print(f"granpore: {'terminated (SIGTERM)' if term else 'interrupted'}"
              + ("; rerun the same command to resume" if args.command == "sweep" else ""),
              file=sys.stderr)
        return 143 if term else 130
    except Exception as exc:  # one line for the user; --debug for the traceback
        if args.debug:
            raise
        if isinstance(exc, OSError) and not isinstance(exc, FileNotFoundError):
            # the system failed (a full disk, ...): no traceback needed, nothing was half-written
            where = f"{exc.filename}: " if exc.filename else ""
            print(f"granpore: error: {where}{exc.strerror or exc}", file=sys.stderr)
            return 1
        bad_input = isinstance(exc, _input_errors())
        kind = "error" if bad_input or isinstance(exc, _run_errors()) else \
            f"internal error ({type(exc).__name__})"
        print(f"granpore: {kind}: {exc}", file=sys.stderr)
        if not bad_input and not isinstance(exc, _run_errors()):
            print("granpore: rerun with --debug for the traceback", file=sys.stderr)
        return 2 if bad_input else 1


if __name__ == "__main__":
    sys.exit(main())
