"""Sweeps: many scenes at once on Dask, into a resumable catalog.

A sweep file (TOML) names a base scene and the axes to vary:

    name = "agm"
    base = "scenes/agm_phi030_q20.toml"        # relative to the sweep file, or to data/
    [axes]                                     # full factorial over these dotted keys
    "packing.porosity" = [0.20, 0.30, 0.40]
    "material.absorption_ratio" = [5.0, 20.0, 40.0]
    seed = [1, 2]
    [linked."packing.pressure"]                # a key that follows another axis: P(phi)
    on = "packing.porosity"
    values = [1500.0, 700.0, 150.0]
    [options]
    similarity = true     # Q axis by exact Hertz similarity: one DEM + network per
                          # (everything but Q), curves for every Q by scaling Pc
    retry_failed = false

Execution: a Dask `LocalCluster` of process workers with one thread each (OMP_NUM_THREADS=1:
oversubscribed OpenMP threads made LAMMPS ~30x slower here), one worker per core by default, or
an existing cluster given by its scheduler address. Each scene writes its outputs to
``OUT/scenes/<scene hash>/`` (built in a temporary folder, then renamed: never half-written).

Catalog: ``OUT/catalog.sqlite``, one row per scene (hash, name, parameters, status, error,
fits, timings, output folder). SQLite because the driver updates rows one at a time as scenes
finish, and every update is an atomic, durable transaction: a kill -9 of the whole sweep loses
at most the scenes that were running, which the same command recomputes. Finished scenes are
never recomputed; failed ones are recorded with their error (and retried only with
retry_failed). ``OUT/catalog.parquet`` is rewritten at the end for pandas/Arrow users.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import shutil
import sqlite3
import tempfile
import time
import traceback
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .scene import DATA_DIR, Scene, SceneError, from_dict, load_scene, read_toml

log = logging.getLogger("granpore.sweep")

Q_KEY = "material.absorption_ratio"


class SweepError(SceneError):
    """Invalid sweep file."""


class SchedulerError(SweepError):
    """A --scheduler address where no Dask scheduler answers."""


SCHEDULER_TIMEOUT_S = 5.0


@dataclass
class Sweep:
    """A loaded sweep: its base scene, the expanded scenes and the varied values of each."""
    name: str
    base: Scene
    scenes: list[Scene]
    params: list[dict[str, Any]]
    similarity: bool = False
    retry_failed: bool = False
    path: Path | None = None
    groups: dict[str, list[int]] = field(default_factory=dict)  # reference hash -> members


def load_sweep(path: str | Path) -> Sweep:
    """Read a sweep file and expand it into validated scenes."""
    path = Path(path)
    raw = read_toml(path, "sweep", SweepError)
    allowed = {"name", "base", "axes", "linked", "options"}
    for k in raw:
        if k not in allowed:
            raise SweepError(f"{path}: {k}: unknown key, allowed: {', '.join(sorted(allowed))}")
    if "base" not in raw:
        raise SweepError(f"{path}: base: missing (the scene file the axes vary)")
    base_path = Path(raw["base"])
    for cand in (path.parent / base_path, DATA_DIR / base_path, base_path):
        if cand.is_file():
            base_path = cand
            break
    else:
        raise SweepError(f"{path}: base: {raw['base']!r}: no such scene file")
    base = load_scene(base_path)
    axes = raw.get("axes", {})
    if not isinstance(axes, dict) or not axes:
        raise SweepError(f"{path}: axes: need at least one 'dotted.key = [values]'")
    for k, v in axes.items():
        if not isinstance(v, list) or not v:
            raise SweepError(f"{path}: axes.{k}: {v!r}, allowed: a non-empty list")
    linked = raw.get("linked", {})
    for k, spec in linked.items():
        if not isinstance(spec, dict) or set(spec) != {"on", "values"}:
            raise SweepError(f"{path}: linked.{k}: needs 'on' (an axis) and 'values'")
        if spec["on"] not in axes or len(spec["values"]) != len(axes[spec["on"]]):
            raise SweepError(f"{path}: linked.{k}: 'on' = {spec['on']!r} must be an axis and "
                             f"'values' as long as it ({len(axes.get(spec['on'], []))})")
    opts = raw.get("options", {})
    for k in opts:
        if k not in ("similarity", "retry_failed"):
            raise SweepError(f"{path}: options.{k}: unknown, allowed: similarity, retry_failed")
    keys = list(axes)
    scenes, params = [], []
    for combo in itertools.product(*(axes[k] for k in keys)):
        change = dict(zip(keys, combo))
        for k, spec in linked.items():
            change[k] = spec["values"][axes[spec["on"]].index(change[spec["on"]])]
        label = "_".join(f"{k.split('.')[-1]}{v}" for k, v in zip(keys, combo))
        change["name"] = f"{raw.get('name', base.name)}_{label}"
        try:
            s = base.replace(**change)
        except SceneError as exc:
            raise SweepError(f"{path}: scene {label}: {exc}") from None
        scenes.append(s)
        params.append({k: v for k, v in change.items() if k != "name"})
    sw = Sweep(raw.get("name", base.name), base, scenes, params,
               bool(opts.get("similarity", False)), bool(opts.get("retry_failed", False)), path)
    if sw.similarity:
        sw.groups = similarity_groups(scenes)
    return sw


def similarity_groups(scenes: list[Scene]) -> dict[str, list[int]]:
    """Group scenes that differ only in Q; the first of each group is the reference."""
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(scenes):
        key = s.replace(**{Q_KEY: 1.0}).hash()
        groups.setdefault(key, []).append(i)
    return {scenes[idx[0]].hash(): idx for idx in groups.values()}


# ----------------------------------------------------------------------------- catalog
SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS scenes (
    hash TEXT PRIMARY KEY, name TEXT, params TEXT, status TEXT, error TEXT,
    fits TEXT, packing TEXT, timings TEXT, out_dir TEXT, reference TEXT,
    started REAL, finished REAL
)"""


class Catalog:
    """The sweep's SQLite catalog (written by the driver process only)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=30)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute(SCHEMA_SQL)
        self.db.commit()

    def status(self) -> dict[str, str]:
        """Status of every scene in the catalog, by scene hash."""
        return dict(self.db.execute("SELECT hash, status FROM scenes"))

    def upsert(self, **row: Any) -> None:
        """Insert or update one scene's row (keyed by hash); dict values stored as JSON."""
        for k in ("params", "fits", "packing", "timings"):
            if k in row and not isinstance(row[k], str | type(None)):
                row[k] = json.dumps(row[k], default=_json_default)
        cols = ", ".join(row)
        marks = ", ".join("?" for _ in row)
        upd = ", ".join(f"{k}=excluded.{k}" for k in row if k != "hash")
        with self.db:
            self.db.execute(f"INSERT INTO scenes ({cols}) VALUES ({marks}) "
                            f"ON CONFLICT(hash) DO UPDATE SET {upd}", list(row.values()))

    def frame(self):
        """The catalog as a pandas DataFrame, one row per scene, by name."""
        import pandas as pd

        df = pd.read_sql_query("SELECT * FROM scenes ORDER BY name", self.db)
        return df

    def close(self) -> None:
        """Close the sqlite connection."""
        self.db.close()


def _json_default(o):
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return repr(o)


# ----------------------------------------------------------------------------- tasks
def _scene_dir(out: Path, scene: Scene) -> Path:
    return out / "scenes" / scene.hash()


def run_one(scene_toml: str, scene_path: str | None, out: str, cache_dir: str,
            reference_dir: str | None = None, q_ref: float | None = None) -> dict[str, Any]:
    """Worker task: run one scene (or derive it from its similarity reference) into
    OUT/scenes/<hash>/ atomically; return its catalog row. Never raises: errors go in the row."""
    import tomllib as _t

    from .cache import StageCache
    from .pipeline import fit_curves, run_scene, write_outputs

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    t0 = time.time()
    scene = from_dict(_t.loads(scene_toml), scene_path)
    final = _scene_dir(Path(out), scene)
    row: dict[str, Any] = {"hash": scene.hash(), "name": scene.name, "started": t0}
    tmp = Path(tempfile.mkdtemp(prefix=f".{scene.hash()}.", dir=final.parent))
    try:
        cache = StageCache(cache_dir)
        if reference_dir is None:
            res = run_scene(scene, None, cache=cache)
        else:
            res = _derive_by_similarity(scene, Path(reference_dir), q_ref, cache)
            res.fits = fit_curves(scene, res.curves)
        write_outputs(res, tmp, figure=True)
        (tmp / "DONE").write_text("ok\n")
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        row.update(status="done", error=None, out_dir=str(final),
                   fits={p: f.to_dict() for p, f in res.fits.items()},
                   packing={k: v for k, v in res.packing.metadata.items()
                            if isinstance(v, int | float | str | bool)},
                   timings=res.timings, finished=time.time(),
                   reference=None if reference_dir is None else Path(reference_dir).name)
    except Exception as exc:  # recorded, the others go on
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   timings={"traceback": traceback.format_exc(limit=5)}, finished=time.time())
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return row


def _derive_by_similarity(scene: Scene, ref_dir: Path, q_ref: float, cache):
    """Scene at Q from the reference at Q_ref: lengths x s = f(Q)/f(Q_ref), Pc x 1/s.

    Under the same pressure and modulus a Hertz packing scaled by s is again in equilibrium with
    the same overlap ratios, so the packing, the network and the curves follow exactly.
    """
    import dataclasses
    import json

    from .network.core import PoreNetwork
    from .packing.io import read_dump
    from .pipeline import SceneResult, _load_curves
    from .psd import swelling_factor

    m = scene.material
    s = swelling_factor(m["absorption_ratio"], m["solid_density"], m["water_density"]) \
        / swelling_factor(q_ref, m["solid_density"], m["water_density"])
    pk = read_dump(ref_dir / "packing.dump").scaled(s)
    ref_meta = {}
    if (ref_dir / "packing.json").is_file():   # the reference's DEM report: porosities,
        # pressure, overlap ratios are scale-free
        ref_meta = json.loads((ref_dir / "packing.json").read_text())
        for k in ("effective_absorption_ratio", "timestep", "rayleigh_time", "particle_density",
                  "particle_density_material", "wall_time_s", "lammps_loop_time_s"):
            ref_meta.pop(k, None)              # depend on Q (or are the reference's run)
    meta = dict(ref_meta)
    meta.update(pk.metadata)
    meta.update(derived_by_similarity=True, length_scale=s, q_reference=q_ref,
                absorption_ratio=m["absorption_ratio"], scene_hash=scene.hash(),
                reference_scene_hash=ref_meta.get("scene_hash"))
    pk.metadata = meta
    net = PoreNetwork.load(ref_dir / "network.npz")
    net = scale_network(net, s)
    curves = _load_curves(ref_dir / "curves")
    curves = {p: dataclasses.replace(c.rescaled(c.gamma / s), gamma=c.gamma)
              for p, c in curves.items()}
    res = SceneResult(scene, pk, net, curves)
    res.cached = {"packing": True, "network": True, "invasion": True}
    return res


def scale_network(net, s: float):
    """The network of the packing scaled by s: lengths x s, areas x s^2, volumes x s^3."""
    import dataclasses

    import numpy as np

    ch = {}
    for f in dataclasses.fields(net):
        v = getattr(net, f.name)
        if not isinstance(v, np.ndarray) or v.dtype.kind != "f":
            continue
        if f.name.endswith("volume"):
            ch[f.name] = v * s**3
        elif f.name.endswith("area"):
            ch[f.name] = v * s**2
        else:
            ch[f.name] = v * s
    return dataclasses.replace(net, **ch)


# ----------------------------------------------------------------------------- driver
def run_sweep(sweep: str | Path | Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, progress: bool = True) -> Catalog:
    """Run every scene of a sweep not yet done, on a Dask cluster; resumable.

    Parameters
    ----------
    sweep : str, Path or Sweep
        A sweep TOML file (a base scene and the values to vary) or a loaded `Sweep`.
    out : str or Path
        Output folder: catalog.sqlite, one folder per scene under scenes/, the stage cache.
        Scenes already done there are skipped; a killed run resumes with the same call.
    scheduler : str, optional
        Address of a running Dask scheduler (default: a LocalCluster on this machine).
    workers : int, optional
        Worker processes of the LocalCluster, >= 1 (None: one per core).
    progress : bool
        Show a progress bar (tqdm) over the scenes.

    Returns
    -------
    Catalog
        The sqlite catalog: one row per scene with its status, fits and timings.

    Raises
    ------
    SweepError
        Bad `workers`; SchedulerError (a SweepError) for an unreachable scheduler.
    """
    sw = sweep if isinstance(sweep, Sweep) else load_sweep(sweep)
    if workers is not None and workers < 1:
        raise SweepError(f"workers: {workers!r}, allowed: an integer >= 1 (None: one per core)")
    out = Path(out)
    (out / "scenes").mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(out)
    cat = Catalog(out / "catalog.sqlite")
    todo, n_skip = _pending(sw, cat, out)
    if not todo:
        _export(cat, out)
        return cat

    os.environ["OMP_NUM_THREADS"] = "1"
    os.environ["OMP_WAIT_POLICY"] = "passive"
    if logging.getLogger("distributed").getEffectiveLevel() < logging.WARNING:
        logging.getLogger("distributed").setLevel(logging.WARNING)  # no scheduler chatter
    cluster = client = None
    try:
        cluster, client = _connect(scheduler, workers)
        futures = _submit(client, sw, todo, out, str(out / "cache"))
        for i in todo:
            cat.upsert(hash=sw.scenes[i].hash(), status="running", started=time.time())
        _collect(futures, sw, cat, progress, n_skip)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: stop quietly, the catalog stays resumable
        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        now = cat.status()
        for i in todo:   # what was running goes back to pending (the next run does it)
            if now.get(sw.scenes[i].hash()) == "running":
                cat.upsert(hash=sw.scenes[i].hash(), status="pending")
        raise
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    _export(cat, out)
    return cat


def _pending(sw: Sweep, cat: Catalog, out: Path) -> tuple[list[int], int]:
    """(indices of the scenes to run, how many are skipped): every scene not done (its row
    'done' and its DONE file there), failed ones only with retry_failed; their rows are
    (re)set to pending."""
    status = cat.status()

    def done(s: Scene) -> bool:
        return status.get(s.hash()) == "done" and (_scene_dir(out, s) / "DONE").is_file()

    todo = [i for i, s in enumerate(sw.scenes)
            if not done(s) and (sw.retry_failed or status.get(s.hash()) != "failed")]
    for i, s in enumerate(sw.scenes):
        if s.hash() not in status or i in todo:
            cat.upsert(hash=s.hash(), name=s.name, params=sw.params[i], status="pending",
                       error=None)
    n_skip = len(sw.scenes) - len(todo)
    log.info("sweep %s: %d scenes, %d to run, %d done or failed before", sw.name,
             len(sw.scenes), len(todo), n_skip)
    return todo, n_skip


def _connect(scheduler: str | None, workers: int | None):
    """(cluster or None, client): the running scheduler named, else a LocalCluster of
    `workers` single-threaded processes (default one per core)."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return None, Client(scheduler, timeout=SCHEDULER_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            raise SchedulerError(f"--scheduler: {scheduler!r}: no Dask scheduler answered "
                                 f"within {SCHEDULER_TIMEOUT_S:g} s ({type(exc).__name__}),"
                                 " allowed: the address of a running scheduler, e.g. "
                                 "tcp://host:8786") from None
    n = workers or os.cpu_count() or 1
    with _worker_start_guard():
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=logging.ERROR)
    return cluster, Client(cluster)


def _submit(client, sw: Sweep, todo: list[int], out: Path, cache_dir: str) -> dict:
    """Submit the scenes to run: {future: scene index}. With similarity groups, a derived
    scene waits for its group's reference (the scene it is derived from)."""
    ref_of: dict[int, int] = {}
    if sw.similarity:
        for idx in sw.groups.values():
            for j in idx[1:]:
                ref_of[j] = idx[0]

    def submit(i, ref_future=None):
        s = sw.scenes[i]
        args = [s.to_toml(), str(s.path) if s.path else None, str(out), cache_dir]
        if i in ref_of:
            r = sw.scenes[ref_of[i]]
            return client.submit(_run_derived, *args, ref_future, str(_scene_dir(out, r)),
                                 r.material["absorption_ratio"], key=f"scene-{s.hash()}",
                                 retries=1, pure=False)
        return client.submit(run_one, *args, key=f"scene-{s.hash()}", retries=1, pure=False)

    futures = {}
    ref_futures = {}
    for i in todo:
        if i in ref_of:
            continue
        futures[submit(i)] = i
        ref_futures[i] = next(f for f, k in futures.items() if k == i)
    for i in todo:
        if i in ref_of:
            rf = ref_futures.get(ref_of[i])
            futures[submit(i, rf)] = i
    return futures


def _collect(futures: dict, sw: Sweep, cat: Catalog, progress: bool, n_skip: int) -> None:
    """Write each scene's row to the catalog as it finishes (a worker that died twice: a
    failed row naming the error), with a progress bar if asked."""
    from dask.distributed import as_completed

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(sw.scenes), initial=n_skip, unit="scene", desc=sw.name)
    for fut in as_completed(list(futures)):
        i = futures[fut]
        s = sw.scenes[i]
        try:
            row = fut.result()
        except Exception as exc:  # worker died twice, cancelled, ...
            row = {"hash": s.hash(), "name": s.name, "status": "failed",
                   "error": f"{type(exc).__name__}: {exc}", "finished": time.time()}
        row["params"] = sw.params[i]
        cat.upsert(**row)
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{row['status']}: {s.name}")
        if row["status"] == "failed":
            log.warning("%s failed: %s", s.name, row.get("error"))
    if bar is not None:
        bar.close()


def failed_scenes(cat: Catalog, sw: Sweep) -> list[str]:
    """Names of the sweep's scenes whose catalog status is "failed"."""
    status = cat.status()
    return [s.name for s in sw.scenes if status.get(s.hash()) == "failed"]


def remove_stale_temporaries(out: Path) -> None:
    """Remove OUT/scenes/.<hash>.* folders: scene outputs that a killed sweep (kill -9) left
    half-built. Called by the driver before it starts any worker."""
    for d in (out / "scenes").glob(".*.*"):
        h = d.name.split(".")[1]
        if d.is_dir() and len(h) == 16 and all(c in "0123456789abcdef" for c in h):
            shutil.rmtree(d, ignore_errors=True)


@contextmanager
def _worker_start_guard():
    """Start the local worker processes with SIGINT ignored (a disposition they inherit): Ctrl-C
    in a terminal reaches the whole process group, and the driver alone handles it (it shuts
    the cluster down cleanly) instead of every worker printing a traceback. The driver ignores
    Ctrl-C while the workers start (a few seconds: press it again after); a SIGTERM in that
    window is held and delivered once they have started."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    old_term = signal.signal(signal.SIGTERM, lambda signum, frame: pending.append(signum))
    old_int = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old_int)
        signal.signal(signal.SIGTERM, old_term)
        if pending and callable(old_term):
            old_term(signal.SIGTERM, None)


def _run_derived(scene_toml, scene_path, out, cache_dir, ref_row, ref_dir, q_ref):
    """Derived-scene task: waits for its reference (passed as a future's result)."""
    if not isinstance(ref_row, dict) or ref_row.get("status") != "done":
        if not (Path(ref_dir) / "DONE").is_file():
            import tomllib as _t

            s = from_dict(_t.loads(scene_toml), scene_path)
            return {"hash": s.hash(), "name": s.name, "status": "failed",
                    "error": "similarity reference failed: "
                             f"{(ref_row or {}).get('error', 'no result')}",
                    "finished": time.time()}
    return run_one(scene_toml, scene_path, out, cache_dir, ref_dir, q_ref)


def _export(cat: Catalog, out: Path) -> None:
    from ._atomic import atomic_path

    df = cat.frame()
    with atomic_path(out / "catalog.parquet") as tmp:
        df.to_parquet(tmp, index=False)
