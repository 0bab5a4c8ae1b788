"""Small helpers shared by the workflow scripts (argument parsing, output folders, stage cache,
mean curves, tables as CSV + Markdown, run metadata). Nothing workflow-specific lives here.

    from _common import base_parser, output_dir, stage_cache, mean_curve, write_table
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from collections.abc import Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]

import numpy as np  # noqa: E402

from granpore.compare import mean_curve, pc_grid  # noqa: E402, F401 (the scripts' names)
from granpore.outputs import atomic_path, write_json  # noqa: E402

DPI = 110  # committed figures: small PNGs


# ----------------------------------------------------------------------- arguments, folders
def base_parser(description: str, out_default: str) -> argparse.ArgumentParser:
    """Parser with the options every workflow has: --quick, --out, --cache."""
    p = argparse.ArgumentParser(description=description,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="small CI-sized run (seconds to a minute)")
    p.add_argument("--out", default=out_default, help=f"output folder (default {out_default})")
    p.add_argument("--cache", default=None,
                   help="stage-cache folder for packings and networks (default: "
                        "<out>/../.granpore_cache, shared by the workflows; git-ignored)")
    return p


def output_dir(path: str | os.PathLike) -> Path:
    """Create (if needed) and return the output folder."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    return out


def stage_cache(out: Path, cache: str | os.PathLike | None = None):
    """The StageCache of a workflow: `cache` if given, else <out>/../.granpore_cache."""
    from granpore.cache import StageCache

    root = Path(cache) if cache is not None else Path(out).resolve().parent / ".granpore_cache"
    return StageCache(root)


# ----------------------------------------------------------------------- packing + network
WALLS_RETRY_MARGIN = 0.003   # retry target above the friction-0 porosity of a walled box


def packing_and_network(scene, cache, *, region: str = "internal", retry_walls: bool = True,
                        log=print):
    """DEM packing and pore network of a scene through the stage cache (network with pore
    radii and MS-P throat radii, so every preset runs on it).

    A walled box loosens near its walls, so a target below the porosity reached at friction 0
    is unreachable (small boxes at 0.39); with `retry_walls` it is retried once at that
    porosity + WALLS_RETRY_MARGIN, and the outcome is remembered in the cache folder
    (walls_targets.json) so a rerun does not repeat the failed DEM. Returns (scene actually
    packed, packing, network, info) with info: cached flags, wall times, target note.
    """
    import json

    from granpore.packing.dem_protocol import TargetUnreachable
    from granpore.pipeline import get_network, get_packing

    info: dict[str, Any] = {"porosity_requested": scene.packing["porosity"], "retargeted": False}
    memo_path = Path(cache.root) / "walls_targets.json"
    memo = json.loads(memo_path.read_text()) if memo_path.exists() else {}
    key = scene.stage_hash("packing")
    if key in memo:
        scene = scene.replace(**{"packing.porosity": memo[key]})
        info["retargeted"] = True
    t = time.perf_counter()
    try:
        pk, hit = get_packing(scene, cache)
    except TargetUnreachable as exc:
        loose = exc.reason == "loose_at_zero_friction" and exc.porosity_reached is not None
        if not (retry_walls and loose and scene.packing["boundary"] == "walls"):
            raise
        target = round(round(exc.porosity_reached, 4) + WALLS_RETRY_MARGIN, 4)
        log(f"    walls: {exc}; retrying at porosity {target}")
        memo[key] = target
        memo_path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(memo_path) as tmp:
            tmp.write_text(json.dumps(memo, indent=1, sort_keys=True))
        scene = scene.replace(**{"packing.porosity": target})
        info["retargeted"] = True
        pk, hit = get_packing(scene, cache)
    info["packing_cached"], info["packing_s"] = hit, time.perf_counter() - t
    t = time.perf_counter()
    nscene = scene.replace(**{"invasion.preset": "yade", "network.saturation_region": region,
                              "invasion.processes": ["primary_drainage", "main_imbibition"]})
    net, hit = get_network(nscene, pk, cache)
    info["network_cached"], info["network_s"] = hit, time.perf_counter() - t
    info["porosity_target"] = scene.packing["porosity"]
    return scene, pk, net, info


# ----------------------------------------------------------------------- timing, metadata
class Timer:
    """Wall-time stopwatch per named section: ``with timer("dem"): ...``; ``timer.times``."""

    def __init__(self) -> None:
        self.t0 = time.perf_counter()
        self.times: dict[str, float] = {}

    @contextmanager
    def __call__(self, name: str):
        t = time.perf_counter()
        try:
            yield
        finally:
            self.times[name] = self.times.get(name, 0.0) + time.perf_counter() - t

    def total(self) -> float:
        return time.perf_counter() - self.t0


def cost_summary(packings, timer: Timer) -> dict[str, float]:
    """Wall times that do not depend on the cache: the DEM and network times recorded when
    each packing/network was made (summed over the rows of `packings`, columns dem_wall_s and
    network_s), and this run's time outside packing+network, giving an estimate of a run
    from an empty cache."""
    dem = float(packings["dem_wall_s"].fillna(0).sum()) if len(packings) else 0.0
    net = float(packings["network_s"].fillna(0).sum()) if len(packings) else 0.0
    other = sum(v for k, v in timer.times.items() if not k.startswith("packing+network"))
    return {"dem_wall_s_sum": dem, "network_wall_s_sum": net,
            "uncached_wall_s_estimate": dem + net + other}


def run_info() -> dict[str, Any]:
    """Versions and machine facts for a run's metadata JSON."""
    import granpore
    from granpore.cache import lammps_version

    return {"granpore": granpore.__version__, "lammps": lammps_version(),
            "python": platform.python_version(), "machine": platform.machine(),
            "cpu_count": os.cpu_count(), "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
            "date": time.strftime("%Y-%m-%d %H:%M:%S")}


def write_metadata(path: str | os.PathLike, meta: dict[str, Any]) -> Path:
    """JSON (atomic) of a run's metadata; numpy scalars and arrays become plain JSON."""
    path = Path(path)
    write_json(path, meta)
    return path


# ----------------------------------------------------------------------- curves
def mean_curves_frame(groups: dict, names: Sequence[str], n: int = 100):
    """Long DataFrame of mean curves: groups maps a label tuple (one value per `names`) to a
    list of Curves of one process; columns names..., pc_pa, s_mean, s_sd, realisations."""
    import pandas as pd

    frames = []
    for label, curves in groups.items():
        lv, m, sd = mean_curve(curves, pc_grid(curves, n))
        d = pd.DataFrame({"pc_pa": lv, "s_mean": m, "s_sd": sd, "realisations": len(curves)})
        for k, v in reversed(list(zip(names, label, strict=True))):
            d.insert(0, k, v)
        frames.append(d)
    return pd.concat(frames, ignore_index=True)


def mean_sd(values) -> tuple[float, float]:
    """Mean and sample sd (0 for one value; NaN-free input expected)."""
    v = np.asarray(values, dtype=np.float64)
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def fmt_pm(mean: float, sd: float | None = None, digits: int = 3) -> str:
    """'m ± s' with `digits` significant digits on the mean (s in the mean's exponent for
    values written in scientific notation)."""
    if mean is None or not np.isfinite(mean):
        return "—"
    if abs(mean) != 0 and (abs(mean) < 1e-2 or abs(mean) >= 1e4):
        e = int(math.floor(math.log10(abs(mean))))
        m = mean / 10**e
        if sd is None:
            return f"{m:.{digits - 1}f}e{e}"
        return f"({m:.{digits - 1}f} ± {sd / 10**e:.{digits - 1}f})e{e}"
    dec = max(digits - 1 - int(math.floor(math.log10(abs(mean)))) if mean else digits, 0)
    if sd is None:
        return f"{mean:.{dec}f}"
    return f"{mean:.{dec}f} ± {sd:.{dec}f}"


# ----------------------------------------------------------------------- tables
def markdown_table(df, floatfmt: str = ".4g", index: bool = False) -> str:
    """A pandas DataFrame as a GitHub Markdown table (floats with `floatfmt`)."""
    d = df.reset_index() if index else df
    cols = [str(c).replace("|", "\\|") for c in d.columns]

    def cell(v):
        if isinstance(v, float | np.floating):
            return "—" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v).replace("|", "\\|")

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for row in d.itertuples(index=False):
        lines.append("| " + " | ".join(cell(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def write_table(df, out: Path, stem: str, title: str | None = None,
                floatfmt: str = ".4g") -> tuple[Path, Path, str]:
    """Write `df` as <out>/<stem>.csv (full precision) and <out>/<stem>.md; returns the two
    paths and the Markdown text (with `title` as a heading if given)."""
    out = Path(out)
    csv = out / f"{stem}.csv"
    with atomic_path(csv) as tmp:
        df.to_csv(tmp, index=False, float_format="%.10g")
    md_text = (f"### {title}\n\n" if title else "") + markdown_table(df, floatfmt)
    md = out / f"{stem}.md"
    with atomic_path(md) as tmp:
        tmp.write_text(md_text)
    return csv, md, md_text


def write_csv(df, path: str | os.PathLike, float_format: str = "%.10g") -> Path:
    """A DataFrame as CSV (atomic; 10 significant digits unless told)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        df.to_csv(tmp, index=False, float_format=float_format)
    return path


def write_markdown(path: str | os.PathLike, text: str) -> Path:
    """Write a Markdown report atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text)
    return path


def pyplot():
    """matplotlib.pyplot on the Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | os.PathLike, dpi: int = DPI) -> Path:
    """Save a figure as PNG atomically at the workflows' dpi, then close it."""
    plt = pyplot()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")
    plt.close(fig)
    return path
