"""`run_scene`: scene -> packing -> network -> invasion processes -> Van Genuchten fits.

Each stage runs only when the scene needs its output, and its output is cached under the hash
of exactly the inputs it depends on (`Scene.stage_hash`) plus the granpore and LAMMPS versions:

  packing   seed, material, packing section; skipped when `packing.file` is given (then keyed
            by the file content)
  network   packing key + network section + which optional geometry is needed: pore-body
            radii r_i only when a process other than primary drainage is asked; MS-P throat
            radii only for presets that use them (with the receding angle when it is not 0)
  merge     network key + the merge criterion, its constant and options (only when
            [network] merge is not "none"; granpore.network.merge)
  geometry  the (merged) network's key + the mechanisms + the advancing angle: the sphere
            geometry of cooperative imbibition and ring water (`cooperative_geometry`),
            computed only when the invasion stage runs and needs it
  invasion  network key (+ merge criterion) + preset, processes, protocol, Pc steps (and the
            [invasion.sweeps] switches with the sweeps protocol; the contact angles when not
            0). The surface tension is not in the key: gamma only rescales Pc, so a cached
            curve is rescaled to the scene's gamma.
  fit       always recomputed (milliseconds).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic import atomic_path, write_json
from .cache import StageCache, stage_key
from .scene import Scene, resolve_path

log = logging.getLogger("granpore")


@dataclass
class SceneResult:
    """What `run_scene` produced; `paths` lists the files written to the output folder."""

    scene: Scene
    packing: Any = None
    network: Any = None
    curves: dict[str, Any] = field(default_factory=dict)
    fits: dict[str, Any] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)
    cached: dict[str, bool] = field(default_factory=dict)
    paths: dict[str, Path] = field(default_factory=dict)
    comparison: dict[str, Any] | None = None     # measured data (run_scene(compare=...))

    def summary_rows(self) -> list[dict[str, Any]]:
        """One dict per fitted process (the fit's fields and "process"), for tables."""
        rows = []
        for proc, fit in self.fits.items():
            d = fit.to_dict()
            d["process"] = proc
            rows.append(d)
        return rows


# ----------------------------------------------------------------------- what is needed
def needs_pore_radius(processes: list[str]) -> bool:
    """Every process but primary drainage needs r_i (imbibition, or a main drainage that
    starts from an imbibition)."""
    return any(p != "primary_drainage" for p in processes)


def convention(scene: Scene):
    """The scene's invasion Convention: its preset, with the throat-radius override applied."""
    import dataclasses

    from .invasion import PRESETS

    conv = PRESETS[scene.invasion["preset"]]
    if scene.invasion["throat_radius"] != "preset":
        conv = dataclasses.replace(conv, drainage_radius=scene.invasion["throat_radius"])
    return conv.with_angles(scene.material["receding_angle_deg"],
                            scene.material["advancing_angle_deg"])


def needs_msp(scene: Scene) -> bool:
    """Whether the scene's preset enters drainage through the MS-P throat radius."""
    return convention(scene).drainage_radius == "msp"


def network_flags(scene: Scene) -> tuple[bool, bool]:
    """(pore radii needed, MS-P radii needed) for this scene's processes and preset (merging
    pores needs the pore radii)."""
    return (needs_pore_radius(scene.invasion["processes"]) or merge_spec(scene).active,
            needs_msp(scene))


def merge_spec(scene: Scene):
    """The scene's MergeSpec ([network] merge, "preset" resolved)."""
    from .network.merge import MergeSpec
    from .scene import merge_label

    return MergeSpec.parse(merge_label(scene))


def network_key(scene: Scene, pore_radius: bool, msp: bool) -> str:
    # MS-P radii depend on the receding angle: in the key only when built and not 0
    theta = scene.material["receding_angle_deg"]
    extra = {"msp_receding_angle_deg": theta} if msp and theta != 0 else {}
    return stage_key("network", scene.stage_hash("network"), pore_radius=pore_radius, msp=msp,
                     **extra)


def cached_network_key(scene: Scene, cache: StageCache, verify: bool = True) -> str | None:
    """Key of a cached network with at least the geometry this scene needs (a network built
    with MS-P and pore radii serves every preset and process), or None. verify=False only
    looks for a written entry (its manifest): for a caller that loads it through
    `get_or_run`, which verifies it anyway and heals it if it is bad."""
    from .cache import MANIFEST

    r, m = network_flags(scene)
    for rr, mm in ((r, m), (True, m), (r, True), (True, True)):
        key = network_key(scene, rr, mm)
        if (cache.has("network", key) if verify
                else cache.enabled and (cache.path("network", key) / MANIFEST).is_file()):
            return key
    return None


def stage_keys(scene: Scene) -> dict[str, str]:
    """Cache keys of every stage of this scene (the network's for exactly the needed geometry).
    The invasion key does not depend on which optional geometry the network carries."""
    return {"packing": stage_key("packing", scene.stage_hash("packing")),
            "network": network_key(scene, *network_flags(scene)),
            "invasion": stage_key("invasion", scene.stage_hash("invasion"))}


def plan(scene: Scene, cache: StageCache | None = None) -> list[dict[str, str]]:
    """The stages `run_scene` would run, and which of them are cached. Runs nothing."""
    cache = cache or StageCache()
    keys = stage_keys(scene)
    rows = []
    if scene.packing["file"] is not None:
        rows.append({"stage": "packing", "status": "skip",
                     "why": f"read from {scene.packing['file']} (no DEM)"})
    else:
        rows.append(_plan_row("packing", cache.status("packing", keys["packing"]),
                              f"LAMMPS, {scene.packing['n_particles']} particles to porosity "
                              f"{scene.packing['porosity']} "
                              f"({scene.packing['porosity_definition']})"))
    procs = scene.invasion["processes"]
    geo = ["throat radii", "volumes"] + (["pore radii"] if needs_pore_radius(procs) else []) \
        + (["MS-P radii"] if needs_msp(scene) else [])
    rows.append(_plan_row("network", "cached" if cached_network_key(scene, cache)
                          else cache.status("network", keys["network"]), ", ".join(geo)))
    spec = merge_spec(scene)
    if spec.active:
        nkey = cached_network_key(scene, cache) or keys["network"]
        rows.append(_plan_row("merge", cache.status("merge", merge_key(nkey, spec)),
                              f"merged pores, {spec.label} (at most {spec.max_units} units)"))
    inv_status = cache.status("invasion", keys["invasion"])
    if needs_geometry(scene):
        from .invasion.cooperative import mechanisms_label
        from .scene import cooperative_mechanisms

        what = (f"cooperative geometry ({mechanisms_label(cooperative_mechanisms(scene))}, "
                f"advancing angle {convention(scene).advancing_angle_deg} deg)")
        if inv_status == "cached":
            rows.append({"stage": "geometry", "status": "skip",
                         "why": f"the curves are cached; {what}"})
        else:
            rows.append(_plan_row("geometry",
                                  cache.status("geometry", geometry_key(scene, cache)), what))
    rows.append(_plan_row("invasion", inv_status,
                          f"{', '.join(_expanded(procs))} ({scene.invasion['protocol']}, "
                          f"preset {scene.invasion['preset']})"))
    rows.append(_plan_row("fit", cache.status("fit", fit_key(scene)), "Van Genuchten per process"))
    return rows


def _plan_row(stage: str, status: str, why: str) -> dict[str, str]:
    """A plan row from a cache status ("cached", "missing" or "corrupt: <reason>")."""
    if status.startswith("corrupt"):
        return {"stage": stage, "status": "run",
                "why": f"corrupt, will recompute ({status.split(': ', 1)[-1]}); {why}"}
    return {"stage": stage, "status": "cached" if status == "cached" else "run", "why": why}


def _expanded(procs: list[str]) -> list[str]:
    """Processes to compute: main curves need their primary of the other kind first."""
    out = []
    for p in procs:
        pre = {"main_drainage": "primary_imbibition", "main_imbibition": "primary_drainage"}.get(p)
        if pre and pre not in out:
            out.append(pre)
        if p not in out:
            out.append(p)
    return out


# ----------------------------------------------------------------------------- stages
def get_packing(scene: Scene, cache: StageCache, progress: Callable | None = None):
    """The scene's packing and whether it came from the cache: read from its file, else from
    the cache, else made by LAMMPS DEM (then cached)."""
    from .packing.io import read_dump, read_packing, write_dump

    if scene.packing["file"] is not None:
        return read_packing(resolve_path(scene, scene.packing["file"])), False

    def compute():
        from .packing.lammps_driver import make_packing

        return make_packing(scene, progress=progress)

    def save(pk, d: Path):
        write_dump(pk, d / "packing.dump")
        write_json(d / "packing.json", pk.metadata)

    key = stage_keys(scene)["packing"]
    n_hits = len(cache.hits)
    packing = cache.get_or_run("packing", key, compute, save,
                               lambda d: read_dump(d / "packing.dump"))
    return packing, len(cache.hits) > n_hits


def get_network(scene: Scene, packing, cache: StageCache):
    """The scene's pore-unit network and whether it came from the cache (a cached one with at
    least the geometry needed serves)."""
    from .network.core import PoreNetwork

    r, m = network_flags(scene)
    key = cached_network_key(scene, cache, verify=False)
    if key is not None:  # compute what that key stands for, should its entry fail to load
        r, m = next(f for f in ((r, m), (True, m), (r, True), (True, True))
                    if network_key(scene, *f) == key)

    def compute():
        from .network.build import build_network  # scipy.spatial, numba: only when building

        return build_network(packing, pore_radius=r, msp=m,
                             saturation_region=scene.network["saturation_region"],
                             receding_angle_deg=scene.material["receding_angle_deg"])

    n_hits = len(cache.hits)
    net = cache.get_or_run("network", key or network_key(scene, r, m), compute,
                           lambda n, d: n.save(d / "network.npz"),
                           lambda d: _from_file(PoreNetwork.load(d / "network.npz"),
                                                d / "network.npz"))
    return net, len(cache.hits) > n_hits


def merge_key(network_key: str, spec) -> str:
    # layout 2: merged networks carry throat_units (older cached ones lack it)
    return stage_key("merge", network_key, layout=2, **spec.key())


def get_merged(scene: Scene, packing, network, cache: StageCache):
    """(the merged network of the scene's [network] merge, cache hit). The unit network
    itself when merge = "none"."""
    from .network.core import PoreNetwork
    from .network.merge import merge_pores

    spec = merge_spec(scene)
    if not spec.active:
        return network, False
    nkey = cached_network_key(scene, cache, verify=False) or stage_keys(scene)["network"]
    n_hits = len(cache.hits)
    net = cache.get_or_run("merge", merge_key(nkey, spec),
                           lambda: merge_pores(network, spec, packing=packing),
                           lambda n, d: n.save(d / "network.npz"),
                           lambda d: _from_file(PoreNetwork.load(d / "network.npz"),
                                                d / "network.npz"))
    return net, len(cache.hits) > n_hits


def needs_geometry(scene: Scene) -> bool:
    """Whether the scene's invasion needs the cooperative sphere geometry: a cooperative
    mechanism with an imbibition among its processes, or ring water."""
    from .invasion.process import needs_cooperative_geometry
    from .scene import cooperative_mechanisms

    return needs_cooperative_geometry(cooperative_mechanisms(scene),
                                      scene.invasion.get("ring_water", False),
                                      _expanded(scene.invasion["processes"]))


def geometry_key(scene: Scene, cache: StageCache) -> str:
    """Cache key of the scene's cooperative geometry: the key of the network it is computed
    on (the merged one's when [network] merge is on), the mechanisms, the advancing angle."""
    from .invasion.cooperative import mechanisms_label
    from .scene import cooperative_mechanisms

    nkey = cached_network_key(scene, cache, verify=False) or stage_keys(scene)["network"]
    spec = merge_spec(scene)
    base = merge_key(nkey, spec) if spec.active else nkey
    return stage_key("geometry", base, layout=1,
                     mechanisms=mechanisms_label(cooperative_mechanisms(scene)),
                     advancing_angle_deg=float(convention(scene).advancing_angle_deg))


def get_geometry(scene: Scene, packing, network, cache: StageCache):
    """(the cooperative geometry of the scene's network, cache hit): `cooperative_geometry`
    of the network the invasion runs on, at the scene's advancing angle, for its
    mechanisms."""
    from .invasion.cooperative import CooperativeGeometry, cooperative_geometry
    from .scene import cooperative_mechanisms

    def compute():
        return cooperative_geometry(network, packing, mechanisms=cooperative_mechanisms(scene),
                                    advancing_angle_deg=convention(scene).advancing_angle_deg)

    n_hits = len(cache.hits)
    geo = cache.get_or_run("geometry", geometry_key(scene, cache), compute,
                           lambda g, d: g.save(d / "geometry.npz"),
                           lambda d: CooperativeGeometry.load(d / "geometry.npz"))
    return geo, len(cache.hits) > n_hits


def get_curves(scene: Scene, network, cache: StageCache, packing=None,
               progress: Callable | None = None):
    """The scene's curves by process and whether they came from the cache (a cached run at
    another surface tension is rescaled). Cooperative imbibition and ring water need
    `packing` (their sphere geometry, the geometry stage: computed, or read from the cache,
    only when the curves are computed)."""
    from .invasion import run_processes
    from .scene import cooperative_mechanisms

    inv = scene.invasion
    gamma = inv["surface_tension"]

    def compute():
        geometry = None
        if packing is not None and needs_geometry(scene):
            if progress is not None:
                progress({"stage": "geometry"})
            geometry, _ = get_geometry(scene, packing, network, cache)
        return run_processes(network, _expanded(inv["processes"]), gamma=gamma,
                             preset=convention(scene), protocol=inv["protocol"],
                             pc_steps=inv["pc_steps"],
                             sweeps=inv["sweeps"] if inv["protocol"] == "sweeps" else None,
                             cooperative=cooperative_mechanisms(scene), packing=packing,
                             geometry=geometry, ring_water=inv.get("ring_water", False))

    key = stage_keys(scene)["invasion"]
    n_hits = len(cache.hits)
    curves = cache.get_or_run("invasion", key, compute, _save_curves, _load_curves)
    hit = "invasion" in cache.hits[n_hits:]         # (the geometry stage may hit inside)
    curves = {p: (c if np.isclose(c.gamma, gamma, rtol=1e-15) else c.rescaled(gamma))
              for p, c in curves.items()}
    return curves, hit


def _from_file(obj, path: Path):
    """Remember the verified cache file `obj` was loaded from, so that writing the outputs can
    copy its bytes instead of compressing the same arrays again (`_save_or_copy`)."""
    obj._granpore_source = Path(path)
    return obj


def _save_or_copy(obj, path: Path) -> Path:
    """obj.save(path), or a copy of the cache file it was loaded from (the same bytes; most of
    a cached run's output time is zlib otherwise). Falls back to saving if that file is gone
    (a cache entry healed or cleared meanwhile)."""
    import shutil

    src = getattr(obj, "_granpore_source", None)
    if src is not None:
        try:
            with atomic_path(path) as tmp:
                shutil.copyfile(src, tmp)
            return path
        except OSError:
            pass
    return obj.save(path)


def _save_curves(curves: dict, d: Path) -> None:
    """Each Curve to <process>.npz (`Curve.save`), plus processes.json listing them."""
    import json

    for proc, c in curves.items():
        _save_or_copy(c, d / f"{proc}.npz")
    with atomic_path(d / "processes.json") as tmp:
        tmp.write_text(json.dumps(list(curves)))


def _load_curves(d: Path) -> dict:
    import json

    from .invasion import Curve

    return {proc: _from_file(Curve.load(d / f"{proc}.npz"), d / f"{proc}.npz")
            for proc in json.loads((d / "processes.json").read_text())}


def fit_curves(scene: Scene, curves: dict) -> dict:
    """Van Genuchten fits of the curves by process, with the scene's fit settings; a process
    that cannot be fitted is logged and left out."""
    fits, errors = _fit_all(scene, curves)
    for proc, msg in errors.items():
        log.warning("%s: no Van Genuchten fit: %s", proc, msg)
    return fits


def _fit_all(scene: Scene, curves: dict) -> tuple[dict, dict[str, str]]:
    """(fits per process, the FitError message of each process that has none)."""
    from .vangenuchten import FitError, fit_van_genuchten

    fits, errors = {}, {}
    for proc in scene.invasion["processes"]:
        try:
            fits[proc] = fit_van_genuchten(curves[proc], endpoints=scene.fit["endpoints"],
                                           sampling=scene.fit["sampling"],
                                           pc_steps=scene.invasion["pc_steps"], process=proc)
        except FitError as exc:
            errors[proc] = str(exc)
    return fits, errors


def fit_key(scene: Scene) -> str:
    """Cache key of the fits: the invasion key plus everything the fits add (surface tension,
    fit settings, Pc levels, processes)."""
    inv = scene.invasion
    return stage_key("fit", stage_keys(scene)["invasion"], gamma=float(inv["surface_tension"]),
                     fit=scene.fit, pc_steps=inv["pc_steps"], processes=list(inv["processes"]))


def get_fits(scene: Scene, curves: dict, cache: StageCache) -> dict:
    """`fit_curves` through the stage cache: the fits are milliseconds of work, but a cached
    run then needs no scipy.optimize (most of a cached run's start-up). Floats are stored as
    JSON reprs, so a cached fit equals a fresh one bit for bit."""
    import dataclasses
    import json

    from .vangenuchten import VGFit

    def save(value, d: Path) -> None:
        fits, errors = value
        text = json.dumps({"fits": {p: dataclasses.asdict(f) for p, f in fits.items()},
                           "errors": errors})
        with atomic_path(d / "fits.json") as tmp:
            tmp.write_text(text)

    def load(d: Path):
        raw = json.loads((d / "fits.json").read_text())
        return {p: VGFit(**f) for p, f in raw["fits"].items()}, raw["errors"]

    fits, errors = cache.get_or_run("fit", fit_key(scene), lambda: _fit_all(scene, curves),
                                    save, load)
    for proc, msg in errors.items():
        log.warning("%s: no Van Genuchten fit: %s", proc, msg)
    return fits


# ----------------------------------------------------------------------------- driver
def run_scene(scene: Scene | str | Path, out_dir: str | Path | None = None, *,
              cache: StageCache | bool | None = None,
              progress: Callable[[dict], None] | None = None, figure: bool = True,
              compare: str | Path | None = None,
              compare_porosity: float | None = None) -> SceneResult:
    """Run a scene end to end: packing, network, curves, fits; write them to `out_dir`.

    Each stage runs only when the scene needs its output and the cache has no valid entry
    (the packing by LAMMPS DEM, `granpore.packing.make_packing`; the network by
    `granpore.network.build_network`; the curves by `granpore.invasion.run_processes`; the
    Van Genuchten fits by `granpore.vangenuchten.fit_van_genuchten`), following Sweijen et
    al. (2016), Transport in Porous Media 113, 207-226.

    Parameters
    ----------
    scene : Scene, str or Path
        A validated scene, a scene TOML file, or the bare name of a shipped scene.
    out_dir : str or Path, optional
        Output folder (packing.dump, network.npz, one CSV per process with Pc [Pa] and S
        [-], fits.json, pcs.png, ...); refused before any work if it cannot be written.
        None writes nothing.
    cache : StageCache, bool or None
        A StageCache, True/None for the default one, False to recompute everything.
    progress : callable, optional
        Called with DEM progress dicts (see `make_packing`) and {"stage": name}.
    figure : bool
        Draw pcs.png (with `out_dir`).
    compare : str or Path, optional
        A measured retention CSV (`granpore.measured`): its points and Van Genuchten fits go
        on pcs.png, and fits.json gets a simulated-vs-measured table ("measured").
    compare_porosity : float, optional
        Porosity [-] turning the measured theta into S (default: the file's, else the
        packing's void porosity).

    Returns
    -------
    SceneResult
        The packing, network, curves and fits, the stage timings [s], which stages came from
        the cache, and the paths written.
    """
    from .scene import load_scene

    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    if cache is False:
        cache = StageCache(enabled=False)
    elif cache is None or cache is True:
        cache = StageCache()
    if out_dir is not None:  # a file, under a file, read-only: refused before any work
        from .outputs import check_output_dir

        check_output_dir(out_dir)
    res = SceneResult(scene)
    say = progress or (lambda d: None)

    t = time.perf_counter()
    say({"stage": "packing"})
    res.packing, res.cached["packing"] = get_packing(scene, cache, progress)
    res.timings["packing_s"] = time.perf_counter() - t

    t = time.perf_counter()
    say({"stage": "network"})
    res.network, res.cached["network"] = get_network(scene, res.packing, cache)
    res.timings["network_s"] = time.perf_counter() - t
    if merge_spec(scene).active:
        t = time.perf_counter()
        say({"stage": "merge"})
        res.network, res.cached["merge"] = get_merged(scene, res.packing, res.network, cache)
        res.timings["merge_s"] = time.perf_counter() - t

    t = time.perf_counter()
    say({"stage": "invasion"})
    n0 = len(cache.hits), len(cache.misses)
    res.curves, res.cached["invasion"] = get_curves(scene, res.network, cache, res.packing,
                                                    progress=say)
    if "geometry" in cache.hits[n0[0]:] + cache.misses[n0[1]:]:
        res.cached["geometry"] = "geometry" in cache.hits[n0[0]:]
    res.timings["invasion_s"] = time.perf_counter() - t

    t = time.perf_counter()
    res.fits = get_fits(scene, res.curves, cache)
    res.timings["fit_s"] = time.perf_counter() - t
    if compare is not None:
        from .compare import compare_scene

        res.comparison = compare_scene(res, compare, porosity=compare_porosity)

    if out_dir is not None:
        write_outputs(res, Path(out_dir), figure=figure, cache=cache)
    return res


def write_outputs(res: SceneResult, out: Path, figure: bool = True,
                  cache: StageCache | None = None) -> None:
    """Curves as CSV (pc_pa,saturation), fits.json, the packing and network, pcs.png.

    All files are written into a staging folder first and renamed into `out` together
    (`granpore.outputs.staged_output`): a failure leaves `out` as it was, and files that the
    previous granpore run wrote there and this one does not are removed. cache: where
    `run_scene` keeps a rendered pcs.png under the fits' key (so a cached run needs no
    matplotlib); only for results `run_scene` made from that cache."""
    from .outputs import staged_output

    out = Path(out)
    with staged_output(out) as staging:
        _write_outputs(res, staging, figure, cache)
    res.paths = {k: out / p.relative_to(staging) for k, p in res.paths.items()}


def _write_outputs(res: SceneResult, out: Path, figure: bool,
                   cache: StageCache | None) -> None:
    from .packing.io import write_dump

    scene = res.scene
    asked = scene.invasion["processes"]
    if scene.packing["file"] is None:
        res.paths["packing"] = write_dump(res.packing, out / "packing.dump")
        write_json(out / "packing.json", res.packing.metadata)
    res.paths["network"] = _save_or_copy(res.network, out / "network.npz")
    (out / "curves").mkdir(exist_ok=True)
    _save_curves(res.curves, out / "curves")  # full Curve objects (phase per unit, ...)
    for proc in asked:
        res.paths[proc] = _write_curve_csv(res.curves[proc], out / f"{proc}.csv")
    fits = {p: f.to_dict() for p, f in res.fits.items()}
    write_json(out / "fits.json", {"scene": scene.name, "scene_hash": scene.hash(),
                                   "surface_tension": scene.invasion["surface_tension"],
                                   "preset": scene.invasion["preset"], "fits": fits,
                                   "network": _jsonable(res.network.metadata),
                                   "timings": res.timings, **_measured_json(res)})
    res.paths["fits"] = out / "fits.json"
    with atomic_path(out / "scene.toml") as tmp:
        tmp.write_text(scene.to_toml())
    if figure:
        res.paths["figure"] = _figure(res, out / "pcs.png", cache)



def _measured_json(res: SceneResult) -> dict:
    if res.comparison is None:
        return {}
    from .compare import comparison_json

    return {"measured": comparison_json(res.comparison)}

def _figure(res: SceneResult, path: Path, cache: StageCache | None) -> Path:
    """pcs.png: rendered with matplotlib, or copied from the cache entry of the same curves,
    fits, title and matplotlib version."""
    from .plots import plot_curves

    scene = res.scene
    asked = scene.invasion["processes"]

    def render() -> Path:
        return plot_curves(res.curves, res.fits, path, title=scene.name, processes=asked,
                           measured=res.comparison)

    if cache is None or not cache.enabled or res.comparison is not None:
        return render()
    from importlib import metadata

    key = stage_key("figure", fit_key(scene), title=scene.name, processes=list(asked),
                    matplotlib=metadata.version("matplotlib"))
    n_hits = len(cache.hits)
    png = cache.get_or_run("figure", key, lambda: render().read_bytes(),
                           lambda b, d: (d / "pcs.png").write_bytes(b),
                           lambda d: (d / "pcs.png").read_bytes())
    if len(cache.hits) > n_hits:  # from the cache: the PNG is not in `path` yet
        with atomic_path(path) as tmp:
            tmp.write_bytes(png)
    return path


def _write_curve_csv(curve, path: Path) -> Path:
    with atomic_path(path) as tmp:
        curve.to_csv(tmp)
    return path


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in d.items():
        if isinstance(v, np.ndarray):
            if v.size <= 16:
                out[k] = v.tolist()
        elif isinstance(v, np.generic):
            out[k] = v.item()
        elif isinstance(v, dict):
            out[k] = _jsonable(v)
        elif isinstance(v, str | int | float | bool | list) or v is None:
            out[k] = v
    return out
