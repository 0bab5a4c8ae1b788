"""Measured retention data against models and simulations: `fit_measured` (every branch x model,
best by AICc, fits.json, figure) and `compare_scene` (a scene's simulated fits against the
measured points and their fits, for `run_scene(..., compare=...)`).

Simulated curves against each other (realisations, box sizes, protocols): `pc_grid` (common
Pc levels), `mean_curve` (mean and spread of several curves at those levels) and
`curve_distance` (the largest saturation gap between two curves), `event_difference` (two
curves of one network, event by event), and the exact step-function view `StepCurve` with
`max_step_difference` (the sup over Pc of the gap between two ensembles' mean curves).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .measured import MeasuredData, read_measured
from .retention import MODELS, fit_models

# measured branch -> the simulated processes it compares with (the last one asked wins)
BRANCH_PROCESSES = {"drainage": ("primary_drainage", "main_drainage"),
                    "imbibition": ("primary_imbibition", "main_imbibition")}
MARKERS = {"drainage": "o", "imbibition": "s"}


def fit_measured(data: MeasuredData | str | Path, models: list[str] | None = None, *,
                 porosity: float | None = None, saturation: bool = False,
                 **read_kw) -> dict[str, Any]:
    """Fit every branch of measured data with every model.

    Parameters
    ----------
    data : MeasuredData or path
        The points (`granpore.measured.read_measured` reads a path, with `read_kw`).
    models : list of str, optional
        Models of `granpore.retention.MODELS` (default all).
    porosity : float, optional
        Sample porosity [-]: bounds theta_s (default the file's, if any).
    saturation : bool
        Fit S = theta / porosity instead of theta (end points then S_r, S_max <= 1).

    Returns
    -------
    dict
        {"data": description, "branches": {branch: {"n_points", "fits": {model:
        RetentionFit}, "failed": {model: message}, "best_by_aicc": model}}}
    """
    if not isinstance(data, MeasuredData):
        data = read_measured(data, porosity=porosity, **read_kw)
    phi = porosity if porosity is not None else data.porosity
    out: dict[str, Any] = {"data": data.describe(), "branches": {}}
    for b in data.branches:
        k = data.branch == b
        pc = data.pc[k]
        if saturation:
            y, q, up = data.saturation(phi)[k], "saturation", 1.0
        else:
            y, q = data.value[k], data.quantity
            up = phi if (phi is not None and q == "theta") else 1.0
        r = fit_models(pc, y, models, upper=up, quantity=q)
        out["branches"][b] = {"n_points": int(k.sum()), "pc": pc, "value": y,
                              "fits": r["fits"], "failed": r["failed"],
                              "best_by_aicc": r["best"]}
    return out


def fits_json(result: dict) -> dict:
    """The JSON form of `fit_measured`'s result (points left out)."""
    br = {}
    for b, d in result["branches"].items():
        br[b] = {"n_points": d["n_points"], "best_by_aicc": d["best_by_aicc"],
                 "fits": {m: f.to_dict() for m, f in d["fits"].items()},
                 "failed": d["failed"]}
    return {"data": result["data"], "branches": br,
            "units": {"suction": "Pa", "alpha": "1/Pa", "h_b, h_m, a": "Pa"}}


def fit_table(result: dict) -> str:
    """A terminal table: branch, model, R^2, AICc, theta_s, theta_r and the shape parameters."""
    lines = [f"{'branch':11s} {'model':21s} {'R2':>8s} {'AICc':>9s} {'theta_s':>8s} "
             f"{'theta_r':>8s}  shape parameters (SI: 1/Pa, Pa)"]
    for b, d in result["branches"].items():
        for m, f in sorted(d["fits"].items(), key=lambda kv: kv[1].aicc):
            shape = ", ".join(f"{k} {v:.4g}" for k, v in f.params.items()
                              if k not in ("theta_s", "theta_r"))
            star = " *" if m == d["best_by_aicc"] else ""
            lines.append(f"{b:11s} {m:21s} {f.r2:8.5f} {f.aicc:9.2f} "
                         f"{f.params['theta_s']:8.4f} {f.params['theta_r']:8.4f}  {shape}{star}")
        for m, msg in d["failed"].items():
            lines.append(f"{b:11s} {m:21s} failed: {msg}")
    lines.append("* lowest AICc")
    return "\n".join(lines)


def plot_measured(result: dict, path: str | Path, title: str = "") -> Path:
    """Measured points (markers) and every fitted curve, water content (x) against suction
    (y, log axis) as the Pc-S figures. Saved atomically as PNG."""
    from matplotlib import colormaps

    from ._atomic import atomic_path
    from .plots import _figure

    fig = _figure((6.4, 4.6), 130)
    ax = fig.subplots()
    cm = colormaps["tab10"]
    col = {m: cm(i) for i, m in enumerate(MODELS)}
    allpc = []
    for b, d in result["branches"].items():
        pc, y = d["pc"], d["value"]
        pos = pc > 0
        allpc.append(pc[pos])
        ax.plot(y[pos], pc[pos], MARKERS.get(b, "o"), mfc="none", color="k", ms=4,
                label=f"measured, {b}")
        lo, hi = pc[pos].min() / 2, pc[pos].max() * 2
        p = np.geomspace(lo, hi, 400)
        for m, f in d["fits"].items():
            best = m == d["best_by_aicc"]
            ax.plot(f.predict(p), p, "-" if b == "drainage" else "--", color=col[m],
                    lw=1.8 if best else 0.9,
                    label=f"{m.replace('_', ' ')} ({b}), R² {f.r2:.4f}" + (" *" if best else ""))
    ax.set_yscale("log")
    if allpc:
        a = np.concatenate(allpc)
        ax.set_ylim(a.min() / 2, a.max() * 2)
    q = next(iter(result["branches"].values()))["fits"] if result["branches"] else {}
    quantity = next(iter(q.values())).quantity if q else "theta"
    ax.set_xlabel("volumetric water content θ [-]" if quantity == "theta"
                  else "water saturation S [-]")
    ax.set_ylabel("suction $P_c$ [Pa]")
    ax.set_title(title or "measured retention data and fits (* lowest AICc)", fontsize=9)
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


def compare_scene(res, measured: str | Path, *, porosity: float | None = None,
                  models: tuple[str, ...] = ("van_genuchten",)) -> dict[str, Any]:
    """Measured points against a scene's simulated curves.

    The measured theta becomes S = theta / phi with phi = `porosity`, else the file's
    porosity, else the void porosity the scene's packing reached (S given as saturation is
    used as it is). Each measured branch is fitted with `models` on S (end points free in
    [0, 1]) and set beside the simulated fit of the matching process (drainage: the scene's
    last drainage process, imbibition: its last imbibition process).

    Returns
    -------
    dict
        {"source", "porosity_used", "porosity_from", "points": {branch: (pc, S)},
        "fits": {branch: {model: RetentionFit}}, "table": [rows of parameter, process,
        simulated, measured, measured_stderr, ratio]}
    """
    data = read_measured(measured, porosity=porosity)
    phi, src = porosity, "argument"
    if phi is None and data.porosity is not None:
        phi, src = data.porosity, "file"
    if phi is None and data.quantity == "theta":
        meta = getattr(res.packing, "metadata", {}) or {}
        phi = meta.get("porosity_void", meta.get("porosity_nominal"))
        src = "scene packing (porosity_void)"
        if phi is None:
            phi, src = res.scene.packing["porosity"], "scene target porosity"
    s_all = data.saturation(phi)
    asked = list(res.scene.invasion["processes"])
    out: dict[str, Any] = {"source": data.source, "quantity": data.quantity,
                           "porosity_used": None if data.quantity == "saturation" else phi,
                           "porosity_from": None if data.quantity == "saturation" else src,
                           "points": {}, "fits": {}, "failed": {}, "table": []}
    for b in data.branches:
        k = data.branch == b
        pc, s = data.pc[k], s_all[k]
        out["points"][b] = (pc, s)
        r = fit_models(pc, s, list(models), upper=1.0, quantity="saturation")
        out["fits"][b], out["failed"][b] = r["fits"], r["failed"]
        procs = [p for p in asked if p in BRANCH_PROCESSES[b]]
        sim = res.fits.get(procs[-1]) if procs else None
        mf = r["fits"].get("van_genuchten")
        if mf is None:
            continue
        p, e = mf.params, mf.stderr
        for name, sv, mv, me in (
                ("alpha [1/Pa]", getattr(sim, "alpha", None), p["alpha"], e.get("alpha")),
                ("1/alpha [Pa]", 1 / sim.alpha if sim else None, 1 / p["alpha"],
                 e.get("alpha", np.nan) / p["alpha"] ** 2),
                ("n", getattr(sim, "n", None), p["n"], e.get("n")),
                ("S_r", getattr(sim, "s_r", None), p["theta_r"], e.get("theta_r")),
                ("S_max", getattr(sim, "s_max", None), p["theta_s"], e.get("theta_s")),
                ("R2", getattr(sim, "r2", None), mf.r2, None)):
            out["table"].append({"branch": b, "process": procs[-1] if procs else None,
                                 "parameter": name, "simulated": _f(sv), "measured": _f(mv),
                                 "measured_stderr": _f(me),
                                 "simulated_over_measured": _f(sv / mv) if sv is not None
                                 and mv else None})
    return out


def comparison_json(cmp: dict) -> dict:
    """The JSON form of `compare_scene`'s result (points as lists)."""
    return {"source": cmp["source"], "quantity": cmp["quantity"],
            "porosity_used": cmp["porosity_used"], "porosity_from": cmp["porosity_from"],
            "fits": {b: {m: f.to_dict() for m, f in d.items()} for b, d in cmp["fits"].items()},
            "failed": cmp["failed"], "simulated_vs_measured": cmp["table"],
            "points": {b: {"pc_pa": [float(x) for x in pc], "saturation": [float(x) for x in s]}
                       for b, (pc, s) in cmp["points"].items()}}


def comparison_table(cmp: dict) -> str:
    """simulated vs measured, for the terminal."""
    lines = [f"{'branch':11s} {'process':20s} {'parameter':13s} {'simulated':>11s} "
             f"{'measured':>11s} {'± SE':>10s} {'sim/meas':>8s}"]
    for r in cmp["table"]:
        def g(v, w=11):
            return f"{v:{w}.4g}" if v is not None else " " * (w - 1) + "-"

        lines.append(f"{r['branch']:11s} {str(r['process']):20s} {r['parameter']:13s} "
                     f"{g(r['simulated'])} {g(r['measured'])} {g(r['measured_stderr'], 10)} "
                     f"{g(r['simulated_over_measured'], 8)}")
    return "\n".join(lines)


def _f(v):
    if v is None:
        return None
    v = float(v)
    return v if np.isfinite(v) else None


# --------------------------------------------------------------------------- curve vs curve
def pc_grid(curves: Iterable, n: int = 200) -> np.ndarray:
    """Common capillary-pressure levels for several curves.

    Parameters
    ----------
    curves : iterable of Curve
        Curves of one process kind (drainage or imbibition).
    n : int, default 200
        Number of levels.

    Returns
    -------
    (n,) ndarray
        Pc [Pa], geometric, spanning every finite positive Pc of the curves; ascending for
        a drainage (the first curve's direction), descending for an imbibition.
    """
    curves = list(curves)
    pcs = np.concatenate([c.pc[np.isfinite(c.pc) & (c.pc > 0)] for c in curves])
    if pcs.size == 0:
        raise ValueError("curves: no event at a positive Pc")
    lo, hi = float(pcs.min()), float(pcs.max())
    lv = np.geomspace(lo, hi if hi > lo else lo * (1 + 1e-9), n)
    return lv if curves[0].direction == "drainage" else lv[::-1].copy()


def mean_curve(curves: Sequence, levels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and spread of several curves of one process read at common levels.

    Parameters
    ----------
    curves : sequence of Curve
        At least one; each is read with `Curve.sampled` (the saturation after every point
        reached at that Pc).
    levels : array_like
        Pc [Pa] in process order (e.g. `pc_grid`).

    Returns
    -------
    levels, mean, sd : ndarray
        The levels [Pa], the mean saturation [-] and its sample standard deviation (0 for a
        single curve).
    """
    lv = np.asarray(levels, dtype=np.float64)
    if not curves:
        raise ValueError("curves: need at least one Curve")
    s = np.array([c.sampled(lv)[1] for c in curves])
    sd = s.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(lv.size)
    return lv, s.mean(axis=0), sd


def curve_distance(a, b, n: int = 200) -> float:
    """The largest saturation gap max |S_a(Pc) - S_b(Pc)| [-] between two curves of the same
    direction, read (`Curve.sampled`) at n geometric Pc levels spanning both curves' positive
    Pc, each level between two nodes of a finer grid so that none sits on an event Pc."""
    pcs = np.concatenate([a.pc[a.pc > 0], b.pc[b.pc > 0]])
    lv = np.geomspace(pcs.min(), pcs.max(), n + 1)
    lv = np.sqrt(lv[1:] * lv[:-1])      # between grid nodes: no level sits on an event Pc
    if a.direction == "imbibition":
        lv = lv[::-1]
    return float(np.max(np.abs(a.sampled(lv)[1] - b.sampled(lv)[1])))


def event_difference(a, b) -> dict[str, Any]:
    """Two curves of the same network compared event by event.

    Returns
    -------
    dict
        ``same_events`` (the same number of points), ``same_final_phase`` (the same final
        phase in every unit) and, with the same number of points, ``max_rel_dPc`` (largest
        |Pc_a / Pc_b - 1| [-]) and ``max_dS`` (largest |S_a - S_b| [-]).
    """
    same = a.pc.size == b.pc.size
    out: dict[str, Any] = {"same_events": bool(same),
                           "same_final_phase": bool(np.array_equal(a.phase_water,
                                                                   b.phase_water))}
    if same and a.pc.size:
        out["max_rel_dPc"] = float(np.max(np.abs(a.pc / b.pc - 1.0)))
        out["max_dS"] = float(np.max(np.abs(a.saturation - b.saturation)))
    return out


# ----------------------------------------------------------------------------- step functions
@dataclass
class StepCurve:
    """A Pc-S curve as a step function: S(Pc) [-] after every point reached at Pc [Pa] (as
    `Curve.sampled` reads it); `s0` the saturation before the first point, `direction`
    "drainage" (Pc rising) or "imbibition" (Pc falling)."""

    pc: np.ndarray
    s: np.ndarray
    s0: float
    direction: str

    @classmethod
    def of(cls, curve) -> StepCurve:
        """The step function of a `granpore.invasion.Curve`."""
        return cls(np.asarray(curve.pc, float).copy(), np.asarray(curve.saturation, float).copy(),
                   float(curve.s_initial), curve.direction)

    def __call__(self, levels: np.ndarray) -> np.ndarray:
        """S [-] at the Pc levels [Pa]."""
        lv = np.asarray(levels, float)
        if self.direction == "drainage":
            idx = np.searchsorted(self.pc, lv, side="right")
        else:
            idx = np.searchsorted(-self.pc, -lv, side="right")
        return np.concatenate([[self.s0], self.s])[idx]


def step_breakpoints(curves: list[StepCurve]) -> np.ndarray:
    """Every Pc where one of the curves changes, plus a level before all of them."""
    d = curves[0].direction
    pts = np.unique(np.concatenate([c.pc for c in curves]))
    before = -np.inf if d == "drainage" else np.inf
    return np.concatenate([[before], pts])


def max_step_difference(a: list[StepCurve], b: list[StepCurve]) -> float:
    """max over Pc of |mean of curves a - mean of curves b| [-], exact for step functions
    (evaluated at the union of their breakpoints)."""
    lv = step_breakpoints(a + b)
    sa = np.mean([c(lv) for c in a], axis=0)
    sb = np.mean([c(lv) for c in b], axis=0)
    return float(np.max(np.abs(sa - sb)))
