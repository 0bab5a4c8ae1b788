"""A material law from a sweep: the closed forms of Sweijen et al. (2016), Eqs. 12-17, fitted to
per-scene Van Genuchten fits, evaluated at any (phi, Q) inside the sweep's range.

Per process (e.g. primary imbibition, main drainage), over the scenes of a finished sweep:

    alpha(phi, Q) = exp(a phi + b) Q^c       c = 1/3 (Eq. 12; also reported with c free)
    n(phi)        = n2 phi^2 + n1 phi + n0   (Eqs. 13-14)
    S_max(phi), S_r(phi): quadratics in phi  (Eqs. 16-17; S_r also through the origin, as
                                              Eq. 17 is written)

alpha [1/Pa], Q [g/g] the absorption ratio, phi the porosity the packing reached (nominal:
1 - sum V_sphere / V_box, as the paper). The alpha law is a linear least squares of ln alpha;
the quadratics are linear least squares of the values. Each closed form keeps its R^2 (on
alpha itself for alpha, also on ln alpha) and its per-scene residuals. A quantity constant
over the sweep (S_r = 0 of a primary imbibition, S_max = 1 of a primary drainage) is a
constant.

`MaterialLaw` evaluates alpha, n, S_r, S_max and the full curve S(Pc) or Pc(S) at (phi, Q),
refuses points outside the sweep's range unless ``extrapolate=True``, and exports Van Genuchten
parameters on a (phi, Q) grid in the column layout of Richards-equation solvers (HYDRUS-style
theta_r, theta_s, alpha, n per material; theta = phi S with phi the porosity of the swollen
bed; alpha in the solver's inverse length unit, alpha [1/cm] = 98.0665 alpha [1/Pa]). The
conductivity parameters K_s and l are not computed by granpore: the table leaves them empty.

Sources read by `per_scene_table`: a sweep output folder (``catalog.sqlite``, or
``catalog.parquet``, written by `granpore.sweep`) or a folder with a per-scene table
``scenes.csv`` (the AGM workflow's layout, or a long layout with columns process, phi, Q,
alpha, n, s_r, s_max).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import GranporeError

IMB, DR = "primary_imbibition", "main_drainage"
QUANTITIES = ("alpha", "n", "s_r", "s_max")
LENGTH_UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}     # metres per unit
RHO_W_G = 9806.65                                      # Pa per m of water


class LawError(GranporeError, ValueError):
    """Bad input to the law (too few scenes, unknown process, a point outside the range)."""


# --------------------------------------------------------------------------- the fits
def r_squared(y, yhat) -> float:
    """1 - SS_res / SS_tot (negative when the model is worse than the mean; NaN if y is
    constant)."""
    y, yhat = np.asarray(y, float), np.asarray(yhat, float)
    ss_tot = float(((y - y.mean()) ** 2).sum())
    return 1.0 - float(((y - yhat) ** 2).sum()) / ss_tot if ss_tot > 0 else float("nan")


def fit_alpha_law(phi, q, alpha, q_exponent: float | None = 1.0 / 3.0) -> dict:
    """Least squares of ln alpha = a phi + b + c ln Q (c fixed, 1/3 as Eq. 12, unless
    q_exponent is None). Returns a, b, c, R^2 on alpha ("r2") and on ln alpha ("r2_log")."""
    phi, q, alpha = (np.asarray(v, float) for v in (phi, q, alpha))
    y = np.log(alpha)
    if q_exponent is None:
        A = np.column_stack([phi, np.ones_like(phi), np.log(q)])
        (a, b, c), *_ = np.linalg.lstsq(A, y, rcond=None)
    else:
        c = float(q_exponent)
        A = np.column_stack([phi, np.ones_like(phi)])
        (a, b), *_ = np.linalg.lstsq(A, y - c * np.log(q), rcond=None)
    pred = a * phi + b + c * np.log(q)
    return {"a": float(a), "b": float(b), "c": float(c), "r2": r_squared(alpha, np.exp(pred)),
            "r2_log": r_squared(y, pred)}


def fit_quadratic(phi, y, intercept: bool = True) -> dict:
    """y = c0 phi^2 + c1 phi (+ c2): least squares; returns coef (highest power first, as
    numpy.polyval without the missing intercept) and R^2."""
    phi, y = np.asarray(phi, float), np.asarray(y, float)
    cols = [phi**2, phi] + ([np.ones_like(phi)] if intercept else [])
    A = np.column_stack(cols)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    return {"coef": [float(c) for c in coef], "r2": r_squared(y, A @ coef)}


@dataclass
class ClosedForm:
    """One closed form. form: "alpha" (exp(a phi + b) Q^c, coef = [a, b, c]), "quadratic"
    (coef = [c2, c1, c0]), "quadratic_origin" ([c2, c1]) or "constant" ([c0])."""

    form: str
    coef: list[float]
    r2: float
    n_scenes: int
    residuals: list[float] = field(default_factory=list)
    r2_log: float | None = None

    def __call__(self, phi, q=None):
        phi = np.asarray(phi, float)
        c = self.coef
        if self.form == "alpha":
            return np.exp(c[0] * phi + c[1]) * np.asarray(q, float) ** c[2]
        if self.form == "quadratic":
            return np.polyval(c, phi)
        if self.form == "quadratic_origin":
            return np.polyval([*c, 0.0], phi)
        return np.full(np.shape(phi), c[0])

    def text(self) -> str:
        """The closed form as text, e.g. 'exp(-9.87 phi -5.43) Q^(1/3)' (alpha in 1/Pa)."""
        c = self.coef
        if self.form == "alpha":
            q = "Q^(1/3)" if abs(c[2] - 1 / 3) < 1e-12 else f"Q^{c[2]:.3f}"
            return f"exp({c[0]:.2f} phi {c[1]:+.2f}) {q}"
        if self.form == "quadratic":
            return f"{c[0]:.3g} phi^2 {c[1]:+.3g} phi {c[2]:+.3g}"
        if self.form == "quadratic_origin":
            return f"{c[0]:.3g} phi^2 {c[1]:+.3g} phi"
        return f"{c[0]:.6g}"

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict: form, text, coefficients, R^2 and the per-scene residuals."""
        r = self.residuals
        return {"form": self.form, "text": self.text(), "coef": list(self.coef),
                "r2": _num(self.r2), "r2_log": _num(self.r2_log), "n_scenes": self.n_scenes,
                "residual_rms": _num(float(np.sqrt(np.mean(np.square(r)))) if r else None),
                "residual_max_abs": _num(float(np.max(np.abs(r))) if r else None),
                "residuals": [float(x) for x in r]}

    @classmethod
    def from_dict(cls, d: dict) -> ClosedForm:
        """Rebuild a ClosedForm written by `to_dict`."""
        return cls(d["form"], list(d["coef"]), _nan(d.get("r2")), int(d["n_scenes"]),
                   list(d.get("residuals", [])), d.get("r2_log"))


# --------------------------------------------------------------------------- per-scene fits
def per_scene_table(source: str | Path, variant: str | None = None):
    """The per-scene Van Genuchten fits of a sweep as a long table: one row per (scene,
    process) with columns scene, process, phi, Q, alpha [1/Pa], n, s_r, s_max.

    source: a sweep output folder (catalog.sqlite or catalog.parquet), a folder with
    scenes.csv, or such a file. variant: keep the rows of this variant (tables with a
    ``variant`` column; default the first one listed). Returns (table, info).
    """
    import pandas as pd

    src = Path(source)
    if src.is_dir():
        for name in ("catalog.sqlite", "catalog.parquet", "scenes.csv"):
            if (src / name).is_file():
                src = src / name
                break
        else:
            raise LawError(f"{source}: no catalog.sqlite, catalog.parquet or scenes.csv in it "
                           "(a sweep output folder or a per-scene fits table)")
    if not src.is_file():
        raise FileNotFoundError(f"{src}: no such file")
    if src.suffix == ".csv":
        df = pd.read_csv(src)
        kind = "table"
    else:
        if src.suffix == ".sqlite":
            from .sweep import Catalog

            cat = Catalog(src)
            df = cat.frame()
            cat.close()
        else:
            df = pd.read_parquet(src)
        df = _catalog_frame(df, src.parent)
        kind = "catalog"
    info: dict[str, Any] = {"source": str(src), "kind": kind}
    if "variant" in df.columns:
        variants = list(dict.fromkeys(df.variant.astype(str)))
        v = variant or variants[0]
        if v not in variants:
            raise LawError(f"variant: {v!r}, allowed {', '.join(variants)}")
        df = df[df.variant.astype(str) == v]
        info["variant"], info["variants"] = v, variants
    elif variant is not None:
        raise LawError(f"variant: {variant!r}: the table has no variant column")
    if "status" in df.columns:
        df = df[df.status == "done"]
    if "phi_source" in df.columns:      # scenes whose packing report had no porosity
        info["scenes_with_target_porosity"] = int(df[df.phi_source == "target"].scene.nunique())
    if "process" not in df.columns:                    # the AGM workflow's wide layout
        df = wide_table_to_long(df)
    need = {"process", "phi", "Q", "alpha", "n", "s_r", "s_max"}
    if not need <= set(df.columns):
        raise LawError(f"{src}: columns {sorted(need - set(df.columns))} missing")
    if df.empty:
        raise LawError(f"{src}: no finished scene")
    return df.reset_index(drop=True), info


def wide_table_to_long(df):
    """The per-scene table of the AGM workflow (its scenes.csv: alpha_imb, n_imb, s_max of the
    primary imbibition, alpha_dr, n_dr, s_r of the main drainage; phi = porosity_nominal, else
    porosity_target) as the long table of `per_scene_table`. By construction S_r of the
    primary imbibition is 0 and S_max of the main drainage (its initial state) is the
    imbibition's S_max."""
    import pandas as pd

    need = {"alpha_imb", "n_imb", "s_max", "alpha_dr", "n_dr", "s_r"}
    if not need <= set(df.columns):
        raise LawError(f"per-scene table: needs a 'process' column or the columns "
                       f"{', '.join(sorted(need))}")
    phi = df["porosity_nominal"] if "porosity_nominal" in df.columns else df["phi"]
    if "porosity_target" in df.columns:
        phi = phi.fillna(df["porosity_target"])
    scene = df["name"] if "name" in df.columns else pd.Series(range(len(df)), index=df.index)
    imb = pd.DataFrame({"scene": scene, "process": IMB, "phi": phi, "Q": df["Q"],
                        "alpha": df["alpha_imb"], "n": df["n_imb"], "s_r": 0.0,
                        "s_max": df["s_max"]})
    dr = pd.DataFrame({"scene": scene, "process": DR, "phi": phi, "Q": df["Q"],
                       "alpha": df["alpha_dr"], "n": df["n_dr"], "s_r": df["s_r"],
                       "s_max": df["s_max"]})
    imb.loc[~np.isfinite(imb.alpha.astype(float)), "s_r"] = np.nan
    return pd.concat([imb, dr], ignore_index=True)


def _catalog_frame(cat, root: Path):
    """Catalog rows (granpore.sweep) -> long table. phi: the porosity reached (the packing
    report in the catalog, else the scene folder's packing.json), else the target."""
    import pandas as pd

    rows = []
    for _, r in cat.iterrows():
        p = _loads(r.get("params"))
        fits = _loads(r.get("fits"))
        pk = _loads(r.get("packing"))
        if "porosity_nominal" not in pk and isinstance(r.get("out_dir"), str):
            f = Path(r["out_dir"]) / "packing.json"
            if f.is_file():
                pk = json.loads(f.read_text())
        phi = pk.get("porosity_nominal", p.get("packing.porosity"))
        src = "reached" if "porosity_nominal" in pk else "target"
        for proc, f in fits.items():
            rows.append({"scene": r["name"], "phi_source": src,
                         "variant": p.get("variant", None),
                         "status": r["status"], "process": proc, "phi": phi,
                         "Q": p.get("material.absorption_ratio", np.nan),
                         "alpha": f.get("alpha"), "n": f.get("n"), "s_r": f.get("s_r"),
                         "s_max": f.get("s_max")})
    df = pd.DataFrame(rows)
    if df.empty:
        return pd.DataFrame(columns=["scene", "status", "process", "phi", "Q", "alpha", "n",
                                     "s_r", "s_max"])
    if df.variant.isna().all():
        df = df.drop(columns="variant")
    for c in ("phi", "Q", "alpha", "n", "s_r", "s_max"):
        df[c] = pd.to_numeric(df[c], errors="coerce")
    return df


def _loads(v) -> dict:
    if isinstance(v, dict):
        return v
    if isinstance(v, str) and v:
        try:
            out = json.loads(v)
            return out if isinstance(out, dict) else {}
        except json.JSONDecodeError:
            return {}
    return {}


# --------------------------------------------------------------------------- the law
@dataclass
class MaterialLaw:
    """Closed forms per process and quantity, with the sweep's range of validity.

    processes: {process: {"alpha", "n", "s_r", "s_max": ClosedForm}}; alternatives: the same
    layout for the other forms reported (alpha with a free Q exponent, S_r through the
    origin); phi_range, q_range: the sweep's [min, max].
    """

    processes: dict[str, dict[str, ClosedForm]]
    phi_range: tuple[float, float]
    q_range: tuple[float, float]
    alternatives: dict[str, dict[str, ClosedForm]] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)

    # ---------------------------------------------------------------- evaluation
    def check(self, phi, q, extrapolate: bool = False) -> None:
        """LawError if any (phi, Q) is outside the sweep's range (unless extrapolate)."""
        if extrapolate:
            return
        for name, v, (lo, hi) in (("phi", phi, self.phi_range), ("Q", q, self.q_range)):
            v = np.asarray(v, float)
            tol = 1e-9 * max(1.0, abs(hi))
            bad = (v < lo - tol) | (v > hi + tol) | ~np.isfinite(v)
            if np.any(bad):
                x = float(np.asarray(v)[bad].flat[0]) if v.ndim else float(v)
                raise LawError(f"{name}: {x:g}, outside the law's range [{lo:g}, {hi:g}] "
                               "(the sweep's; extrapolate=True to evaluate anyway)")

    def _form(self, process: str, quantity: str) -> ClosedForm:
        if process not in self.processes:
            raise LawError(f"process: {process!r}, allowed {', '.join(self.processes)}")
        if quantity not in self.processes[process]:
            raise LawError(f"{process}: no closed form for {quantity} (too few scenes)")
        return self.processes[process][quantity]

    def parameters(self, process: str, phi, q, *, extrapolate: bool = False) -> dict:
        """alpha [1/Pa], n, s_r, s_max of `process` at (phi, Q) (arrays broadcast)."""
        self.check(phi, q, extrapolate)
        phi, q = np.broadcast_arrays(np.asarray(phi, float), np.asarray(q, float))
        return {k: self._form(process, k)(phi, q) for k in QUANTITIES}

    def alpha(self, process, phi, q, *, extrapolate=False):
        """Van Genuchten alpha [1/Pa] of `process` at porosity phi [-] and absorption ratio q
        [-]."""
        return self.parameters(process, phi, q, extrapolate=extrapolate)["alpha"]

    def n(self, process, phi, q=None, *, extrapolate=False):
        """Van Genuchten n [-] of `process` at porosity phi (q: default the lowest of the
        range)."""
        q = self.q_range[0] if q is None else q
        return self.parameters(process, phi, q, extrapolate=extrapolate)["n"]

    def s_r(self, process, phi, q=None, *, extrapolate=False):
        """Residual saturation S_r [-] of `process` at porosity phi."""
        q = self.q_range[0] if q is None else q
        return self.parameters(process, phi, q, extrapolate=extrapolate)["s_r"]

    def s_max(self, process, phi, q=None, *, extrapolate=False):
        """Maximum saturation S_max [-] of `process` at porosity phi."""
        q = self.q_range[0] if q is None else q
        return self.parameters(process, phi, q, extrapolate=extrapolate)["s_max"]

    def saturation(self, process: str, pc, phi: float, q: float, *,
                   extrapolate: bool = False):
        """S(Pc) [-] at (phi, Q): the Van Genuchten curve of the law's parameters."""
        from .vangenuchten import van_genuchten

        p = self._scalar(process, phi, q, extrapolate)
        return van_genuchten(pc, p["alpha"], p["n"], p["s_r"], p["s_max"])

    def capillary_pressure(self, process: str, s, phi: float, q: float, *,
                           extrapolate: bool = False):
        """Pc(S) [Pa] at (phi, Q), the inverse of `saturation` (inf at S <= S_r, 0 at
        S >= S_max)."""
        p = self._scalar(process, phi, q, extrapolate)
        s = np.asarray(s, float)
        se = np.clip((s - p["s_r"]) / (p["s_max"] - p["s_r"]), 0.0, 1.0)
        m = 1.0 - 1.0 / p["n"]
        with np.errstate(divide="ignore"):
            return (se ** (-1.0 / m) - 1.0) ** (1.0 / p["n"]) / p["alpha"]

    def _scalar(self, process, phi, q, extrapolate) -> dict:
        p = {k: float(v) for k, v in self.parameters(process, float(phi), float(q),
                                                      extrapolate=extrapolate).items()}
        if not p["n"] > 1:
            raise LawError(f"n: {p['n']:.4g} at phi = {phi:g}: the law gives no Van Genuchten "
                           "curve (n must be > 1)")
        if not p["s_max"] > p["s_r"]:
            raise LawError(f"s_r, s_max: {p['s_r']:.4g}, {p['s_max']:.4g} at phi = {phi:g}: "
                           "need s_max > s_r")
        return p

    # ---------------------------------------------------------------- export
    def richards_table(self, process: str, phi, q, *, length_unit: str = "cm",
                       extrapolate: bool = False):
        """Van Genuchten parameters on the grid phi x Q as a Richards-solver material table.

        Columns: material (1, 2, ...), phi, Q, theta_r = phi S_r, theta_s = phi S_max,
        alpha [1/length_unit] = alpha [1/Pa] x rho_w g x (metres per unit), n, Ks, l. phi is
        the porosity of the swollen bed (the law's variable). Ks and l (the conductivity
        parameters) are not computed by granpore: they are left empty for the user.
        """
        import pandas as pd

        if length_unit not in LENGTH_UNITS:
            raise LawError(f"length_unit: {length_unit!r}, allowed {', '.join(LENGTH_UNITS)}")
        pp, qq = np.meshgrid(np.atleast_1d(np.asarray(phi, float)),
                             np.atleast_1d(np.asarray(q, float)), indexing="ij")
        pp, qq = pp.ravel(), qq.ravel()
        p = self.parameters(process, pp, qq, extrapolate=extrapolate)
        scale = RHO_W_G * LENGTH_UNITS[length_unit]
        return pd.DataFrame({"material": np.arange(1, pp.size + 1), "phi": pp, "Q": qq,
                             "theta_r": pp * p["s_r"], "theta_s": pp * p["s_max"],
                             f"alpha_per_{length_unit}": p["alpha"] * scale, "n": p["n"],
                             "Ks": np.nan, "l": np.nan})

    def write_richards_table(self, path: str | Path, process: str, phi, q, *,
                             length_unit: str = "cm", extrapolate: bool = False) -> Path:
        """`richards_table` as CSV, with a comment header saying what Ks and l are."""
        from ._atomic import atomic_path

        t = self.richards_table(process, phi, q, length_unit=length_unit,
                                extrapolate=extrapolate)
        head = (f"# granpore material law: Van Genuchten (m = 1 - 1/n) parameters of "
                f"{process} per material\n# theta = phi S (phi: porosity of the swollen bed); "
                f"alpha in 1/{length_unit} (water, rho_w g = 9806.65 Pa/m)\n"
                "# Ks and l (saturated conductivity, pore-connectivity) are NOT computed by "
                "granpore: fill them in\n")
        path = Path(path)
        with atomic_path(path) as tmp:
            tmp.write_text(head + t.to_csv(index=False, float_format="%.6g", na_rep=""))
        return path

    # ---------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        """The law as the plain dict written to law.json (units, validity ranges, closed
        forms)."""
        return {"kind": "granpore.material_law", "version": 1,
                "model": "van_genuchten (m = 1 - 1/n)", "units": {"alpha": "1/Pa",
                "phi": "porosity reached (nominal)", "Q": "absorption ratio [g/g]"},
                "validity": {"phi": list(self.phi_range), "Q": list(self.q_range)},
                "source": self.source,
                "processes": {p: {k: f.to_dict() for k, f in d.items()}
                              for p, d in self.processes.items()},
                "alternatives": {p: {k: f.to_dict() for k, f in d.items()}
                                 for p, d in self.alternatives.items()}}

    def save(self, path: str | Path) -> Path:
        """Write law.json (atomically)."""
        from ._atomic import write_json

        write_json(path, self.to_dict())
        return Path(path)

    @classmethod
    def from_dict(cls, d: dict) -> MaterialLaw:
        """Rebuild a law from the dict of `to_dict` (law.json); LawError if it is not one."""
        if d.get("kind") != "granpore.material_law":
            raise LawError("not a granpore material law (kind != 'granpore.material_law')")

        def forms(x):
            return {p: {k: ClosedForm.from_dict(f) for k, f in v.items()} for p, v in x.items()}

        return cls(forms(d["processes"]), tuple(d["validity"]["phi"]),
                   tuple(d["validity"]["Q"]), forms(d.get("alternatives", {})),
                   d.get("source", {}))

    @classmethod
    def load(cls, path: str | Path) -> MaterialLaw:
        """Read a law.json written by `save`."""
        path = Path(path)
        try:
            d = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise LawError(f"{path}: cannot read a law ({exc})") from exc
        return cls.from_dict(d)


def fit_material_law(source, *, variant: str | None = None,
                     q_exponent: float = 1.0 / 3.0, min_scenes: int = 4) -> MaterialLaw:
    """Fit the closed forms to a sweep's per-scene fits.

    Parameters
    ----------
    source : str, Path or pandas.DataFrame
        A sweep output folder or per-scene table (see `per_scene_table`), or its long table.
    variant : str, optional
        Rows of this variant only (tables with a variant column).
    q_exponent : float
        The exponent of Q in the alpha law (1/3 as Eq. 12; the free-exponent fit is reported
        in `alternatives`).
    min_scenes : int
        Fewest scenes with finite values for a quadratic (3 for the alpha law).

    Returns
    -------
    MaterialLaw
    """
    import pandas as pd

    if isinstance(source, pd.DataFrame):
        df, info = source, {"source": "DataFrame"}
    else:
        df, info = per_scene_table(source, variant)
    procs: dict[str, dict[str, ClosedForm]] = {}
    alts: dict[str, dict[str, ClosedForm]] = {}
    for proc in dict.fromkeys(df.process):
        d = df[df.process == proc]
        ok = d[np.isfinite(d.alpha.astype(float))]
        if len(ok) < 3:
            continue
        phi, q, a = ok.phi.to_numpy(float), ok.Q.to_numpy(float), ok.alpha.to_numpy(float)
        f = fit_alpha_law(phi, q, a, q_exponent)
        g = fit_alpha_law(phi, q, a, None)
        forms = {"alpha": ClosedForm("alpha", [f["a"], f["b"], f["c"]], f["r2"], len(ok),
                                     _resid(a, np.exp(f["a"] * phi + f["b"]) * q ** f["c"]),
                                     f["r2_log"])}
        alt = {"alpha": ClosedForm("alpha", [g["a"], g["b"], g["c"]], g["r2"], len(ok),
                                   _resid(a, np.exp(g["a"] * phi + g["b"]) * q ** g["c"]),
                                   g["r2_log"])}
        for key in ("n", "s_r", "s_max"):
            ok = d[np.isfinite(d[key].astype(float))]
            x, y = ok.phi.to_numpy(float), ok[key].to_numpy(float)
            if len(ok) and float(np.ptp(y)) == 0.0:
                forms[key] = ClosedForm("constant", [float(y[0])], float("nan"), len(ok),
                                        [0.0] * len(ok))
                continue
            if len(ok) < min_scenes:          # too few: no closed form for this quantity
                continue
            p = fit_quadratic(x, y, True)
            forms[key] = ClosedForm("quadratic", p["coef"], p["r2"], len(ok),
                                    _resid(y, np.polyval(p["coef"], x)))
            if key == "s_r":                       # Eq. 17 as written: no intercept
                p0 = fit_quadratic(x, y, False)
                alt[key] = ClosedForm("quadratic_origin", p0["coef"], p0["r2"], len(ok),
                                      _resid(y, np.polyval([*p0["coef"], 0.0], x)))
        procs[proc], alts[proc] = forms, alt
    if not procs:
        raise LawError("no process with at least 3 fitted scenes")
    phis, qs = df.phi.to_numpy(float), df.Q.to_numpy(float)
    ok = np.isfinite(phis) & np.isfinite(qs)
    info = dict(info, n_scenes=int(df.scene.nunique()) if "scene" in df else int(ok.sum()))
    return MaterialLaw(procs, (float(phis[ok].min()), float(phis[ok].max())),
                       (float(qs[ok].min()), float(qs[ok].max())), alts, info)


def _resid(y, yhat) -> list[float]:
    return [float(v) for v in np.asarray(y, float) - np.asarray(yhat, float)]


def _num(v):
    return None if v is None or not np.isfinite(v) else float(v)


def _nan(v):
    return float("nan") if v is None else float(v)
