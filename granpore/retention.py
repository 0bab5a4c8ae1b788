"""Retention models and one least-squares fit for all of them: `fit_retention`.

Every model is theta(h) = theta_r + (theta_s - theta_r) S_e(h), with h >= 0 the suction
(capillary pressure) in Pa and S_e in [0, 1] (S_e(0) = 1). The same functions fit saturations
S (then theta_s, theta_r are S_max, S_r).

==========================  ========================================================  ==========
model                       S_e(h)                                                    reference
==========================  ========================================================  ==========
``van_genuchten``           [1 + (alpha h)^n]^-(1 - 1/n)                              [vG80]_
``van_genuchten_free_m``    [1 + (alpha h)^n]^-m                                      [vG80]_
``brooks_corey``            (h / h_b)^-lambda for h > h_b, else 1                     [BC64]_
``kosugi``                  Q(ln(h / h_m) / sigma), Q the standard normal tail        [Ko96]_
``fredlund_xing``           {ln[e + (h / a)^n]}^-m (theta_r form, no C(h) factor)     [FX94]_
``durner``                  w [1 + (alpha1 h)^n1]^-(1-1/n1)                           [Du94]_
                            + (1 - w) [1 + (alpha2 h)^n2]^-(1-1/n2)
==========================  ========================================================  ==========

alpha, alpha1, alpha2 in 1/Pa; h_b, h_m, a in Pa; n, m, lambda, sigma, w dimensionless. These
are the models of SWRC Fit [Se07]_ (its Fredlund-Xing form is the one without the correction
factor C(h), with theta_r).

Fit. Least squares in theta (unweighted, as SWRC Fit). The end points are free within the
physical bounds 0 <= theta_r < theta_s <= upper (upper = 1, or the porosity when it is given),
not bounded by the data: with scattered points the optimum often has theta_s below the
highest point. theta_s and theta_r enter linearly: every start of a grid over the shape
parameters gets its best end points in closed form (bounded two-parameter linear least
squares), the best few starts are then refined by a bounded trust-region least squares
(`scipy.optimize.least_squares`, method "trf") over all parameters. Scale parameters (alpha,
h_b, h_m, a) are fitted as logarithms. Standard errors from the Jacobian at the optimum,
s^2 (J^T J)^-1 with s^2 = SSE / (N - k) (inf where singular); a parameter at a bound is listed
in `at_bounds`. R^2 = 1 - SSE / SS_tot; AIC = N ln(SSE / N) + 2k; AICc = AIC + 2k(k + 1) /
(N - k - 1) (k = number of fitted parameters).

References
----------
.. [vG80] van Genuchten, M. Th. (1980) A closed-form equation for predicting the hydraulic
   conductivity of unsaturated soils. Soil Sci. Soc. Am. J. 44:892-898.
.. [BC64] Brooks, R. H., Corey, A. T. (1964) Hydraulic properties of porous media. Hydrology
   Paper 3, Colorado State University, Fort Collins.
.. [Ko96] Kosugi, K. (1996) Lognormal distribution model for unsaturated soil hydraulic
   properties. Water Resour. Res. 32:2697-2703.
.. [FX94] Fredlund, D. G., Xing, A. (1994) Equations for the soil-water characteristic curve.
   Can. Geotech. J. 31:521-532.
.. [Du94] Durner, W. (1994) Hydraulic conductivity estimation for soils with heterogeneous
   pore structure. Water Resour. Res. 30:211-223.
.. [Se07] Seki, K. (2007) SWRC fit - a nonlinear fitting program with a water retention curve
   for soils having unimodal and bimodal pore structure. Hydrol. Earth Syst. Sci. Discuss.
   4:407-437.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .vangenuchten import FitError

N_MAX = 200.0


# --------------------------------------------------------------------------- S_e of each model
def _se_vg(h, alpha, n):
    return (1.0 + (alpha * h) ** n) ** (-(1.0 - 1.0 / n))


def _se_vgm(h, alpha, n, m):
    return (1.0 + (alpha * h) ** n) ** (-m)


def _se_bc(h, h_b, lam):
    with np.errstate(divide="ignore", over="ignore"):
        return np.where(h > h_b, (np.maximum(h, 1e-300) / h_b) ** (-lam), 1.0)


def _se_ln(h, h_m, sigma):
    from scipy.special import ndtr

    with np.errstate(divide="ignore"):
        x = np.log(np.maximum(h, 0.0) / h_m) / sigma
    return ndtr(-x)            # Q(x) = 1 - Phi(x); Q(-inf) = 1 at h = 0


def _se_fx(h, a, n, m):
    return np.log(math.e + (h / a) ** n) ** (-m)


def _se_db(h, w, alpha1, n1, alpha2, n2):
    return w * _se_vg(h, alpha1, n1) + (1.0 - w) * _se_vg(h, alpha2, n2)


@dataclass(frozen=True)
class Model:
    """A retention model: its shape parameters (native units), how they are fitted (log for
    scale parameters), their bounds, S_e(h, *shape) and a start grid."""

    name: str
    shape: tuple[str, ...]
    log: tuple[bool, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    se: Callable
    starts: Callable          # (h_chars) -> iterable of native shape tuples
    equation: str
    reference: str

    @property
    def params(self) -> tuple[str, ...]:
        """Parameter names: theta_s, theta_r, then the shape parameters."""
        return ("theta_s", "theta_r", *self.shape)


def _grid_vg(hc):
    return itertools.product(1.0 / hc, (1.1, 1.5, 2.5, 4.0, 8.0, 16.0, 40.0))


def _grid_vgm(hc):
    return itertools.product(1.0 / hc, (1.5, 3.0, 8.0, 20.0), (0.2, 0.6, 1.5))


def _grid_bc(hc):
    return itertools.product(0.9 * hc, (0.3, 1.0, 3.0, 8.0))


def _grid_ln(hc):
    return itertools.product(hc, (0.1, 0.3, 0.8, 2.0))


def _grid_fx(hc):
    return itertools.product(hc, (1.5, 4.0, 15.0, 40.0), (0.3, 1.0, 3.0))


def _grid_db(hc):
    sub = hc[:: max(1, len(hc) // 5)]
    for w, (h1, h2), n1, n2 in itertools.product((0.3, 0.7), itertools.combinations(sub, 2),
                                                 (1.5, 5.0), (1.5, 5.0)):
        yield (w, 1.0 / h1, n1, 1.0 / h2, n2)


_A = (1e-12, 1e6)       # 1/Pa
_H = (1e-6, 1e12)       # Pa
MODELS: dict[str, Model] = {m.name: m for m in (
    Model("van_genuchten", ("alpha", "n"), (True, False), (_A[0], 1.0 + 1e-6), (_A[1], N_MAX),
          _se_vg, _grid_vg, "S_e = [1 + (alpha h)^n]^-(1 - 1/n)", "van Genuchten (1980)"),
    Model("van_genuchten_free_m", ("alpha", "n", "m"), (True, False, False),
          (_A[0], 0.05, 1e-3), (_A[1], N_MAX, 50.0), _se_vgm, _grid_vgm,
          "S_e = [1 + (alpha h)^n]^-m", "van Genuchten (1980)"),
    Model("brooks_corey", ("h_b", "lambda"), (True, False), (_H[0], 1e-3), (_H[1], 100.0),
          _se_bc, _grid_bc, "S_e = (h / h_b)^-lambda (h > h_b), 1 (h <= h_b)",
          "Brooks and Corey (1964)"),
    Model("kosugi", ("h_m", "sigma"), (True, False), (_H[0], 1e-3), (_H[1], 20.0),
          _se_ln, _grid_ln, "S_e = Q(ln(h / h_m) / sigma)", "Kosugi (1996)"),
    Model("fredlund_xing", ("a", "n", "m"), (True, False, False), (_H[0], 0.05, 1e-3),
          (_H[1], N_MAX, 50.0), _se_fx, _grid_fx, "S_e = {ln[e + (h / a)^n]}^-m",
          "Fredlund and Xing (1994)"),
    Model("durner", ("w1", "alpha1", "n1", "alpha2", "n2"), (False, True, False, True, False),
          (0.0, _A[0], 1.0 + 1e-6, _A[0], 1.0 + 1e-6), (1.0, _A[1], N_MAX, _A[1], N_MAX),
          _se_db, _grid_db, "S_e = w1 [1 + (alpha1 h)^n1]^-(1 - 1/n1) + (1 - w1) "
          "[1 + (alpha2 h)^n2]^-(1 - 1/n2)", "Durner (1994)"),
)}
UNITS = {"theta_s": "-", "theta_r": "-", "alpha": "1/Pa", "alpha1": "1/Pa", "alpha2": "1/Pa",
         "h_b": "Pa", "h_m": "Pa", "a": "Pa"}


def retention(model: str, h, params: dict[str, float]):
    """theta (or S) at suction h [Pa] of `model` with `params` (theta_s, theta_r and the
    model's shape parameters; see the module table)."""
    m = _model(model)
    h = np.asarray(h, dtype=np.float64)
    se = m.se(np.maximum(h, 0.0), *(float(params[k]) for k in m.shape))
    return params["theta_r"] + (params["theta_s"] - params["theta_r"]) * se


# --------------------------------------------------------------------------- the fit result
@dataclass
class RetentionFit:
    """A fitted retention curve.

    params: every parameter (fitted or fixed), native units (see `units`); stderr: one
    standard error per fitted parameter; fixed: the parameters held fixed; at_bounds: fitted
    parameters that ended on a bound (their standard error means little); sse: sum of squared
    residuals; n_params: number of fitted parameters.
    """

    model: str
    params: dict[str, float]
    stderr: dict[str, float]
    r2: float
    sse: float
    aic: float
    aicc: float
    n_points: int
    n_params: int
    quantity: str = "theta"
    upper: float = 1.0
    fixed: list[str] = field(default_factory=list)
    at_bounds: list[str] = field(default_factory=list)

    @property
    def rmse(self) -> float:
        """Root mean square residual, in the fitted quantity's units."""
        return math.sqrt(self.sse / self.n_points) if self.n_points else float("nan")

    @property
    def units(self) -> dict[str, str]:
        """Unit of each parameter (e.g. alpha: 1/Pa; '-' for dimensionless)."""
        return {k: UNITS.get(k, "-") for k in self.params}

    def predict(self, h):
        """theta (or S) at suction h [Pa]."""
        return retention(self.model, h, self.params)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (model, equation, reference, parameters, standard errors,
        units, ...)."""
        def num(v):
            return float(v) if np.isfinite(v) else None

        return {"model": self.model, "equation": MODELS[self.model].equation,
                "reference": MODELS[self.model].reference, "quantity": self.quantity,
                "params": {k: float(v) for k, v in self.params.items()},
                "stderr": {k: num(v) for k, v in self.stderr.items()}, "units": self.units,
                "r2": num(self.r2), "sse": num(self.sse), "rmse": num(self.rmse),
                "aic": num(self.aic), "aicc": num(self.aicc), "n_points": self.n_points,
                "n_params": self.n_params, "upper": self.upper, "fixed": list(self.fixed),
                "at_bounds": list(self.at_bounds)}


# --------------------------------------------------------------------------- the fit
def fit_retention(pc, s_or_theta, model: str = "van_genuchten", *, upper: float | None = None,
                  porosity: float | None = None, theta_s: float | None = None,
                  theta_r: float | None = None, quantity: str = "theta",
                  n_refine: int = 6) -> RetentionFit:
    """Least-squares fit of a retention model to (suction, water content) points.

    Parameters
    ----------
    pc : array_like
        Suction (capillary pressure) h >= 0 [Pa]. Points at h = 0 count (S_e(0) = 1).
    s_or_theta : array_like
        Volumetric water content theta [-] or saturation S [-] at `pc`.
    model : str
        One of `MODELS`: "van_genuchten" (m = 1 - 1/n), "van_genuchten_free_m",
        "brooks_corey", "kosugi", "fredlund_xing", "durner".
    upper : float, optional
        Upper bound of theta_s (default `porosity` if given, else 1).
    porosity : float, optional
        The sample's porosity [-]: theta_s <= porosity.
    theta_s, theta_r : float, optional
        Hold this end point fixed instead of fitting it.
    quantity : {"theta", "saturation"}
        What `s_or_theta` is (recorded; the fit is the same).
    n_refine : int
        How many of the best grid starts are refined by the nonlinear least squares.

    Returns
    -------
    RetentionFit

    Raises
    ------
    FitError
        Too few points, non-finite or negative suction, a flat curve, no convergence.
    """
    m = _model(model)
    h, y, upper = _checked_points(pc, s_or_theta, quantity, upper, porosity)
    prob = _Problem(m, h, y, upper, theta_s, theta_r)
    k = prob.n_params
    if h.size < k + 1:
        raise FitError(f"{h.size} points: too few to fit {k} parameters of {model}")
    if float(np.ptp(y)) < 1e-9:
        raise FitError(f"flat curve: {quantity} spans only [{y.min():.6g}, {y.max():.6g}]")
    hpos = h[h > 0]
    if hpos.size < 2 or hpos.min() == hpos.max():
        raise FitError("pc: fewer than two distinct suctions > 0")
    hc = np.geomspace(hpos.min(), hpos.max(), 7)
    best = prob.refine(prob.grid_starts(hc, model), n_refine, model)
    return prob.result(model, best, quantity)


def _checked_points(pc, s_or_theta, quantity, upper, porosity):
    """(h, y, upper) as float arrays and the theta_s bound, FitError for bad points."""
    h = np.asarray(pc, dtype=np.float64).ravel()
    y = np.asarray(s_or_theta, dtype=np.float64).ravel()
    if h.shape != y.shape:
        raise FitError(f"pc, {quantity}: shapes {h.shape} and {y.shape} differ")
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(y))):
        raise FitError(f"pc, {quantity}: non-finite values")
    if np.any(h < 0):
        raise FitError(f"pc: {float(h.min()):.6g} Pa, allowed suction >= 0")
    if upper is None:
        upper = float(porosity) if porosity is not None else 1.0
    if not (0 < upper <= 1):
        raise FitError(f"upper (porosity): {upper!r}, allowed in (0, 1]")
    return h, y, upper


class _Problem:
    """One fit: the model, the points, the end points (fixed or free) and the bounds of the
    parameter vector p = (free end points, shape parameters, log-transformed where the model
    says)."""

    def __init__(self, m: Model, h, y, upper, theta_s, theta_r):
        self.m, self.h, self.y, self.upper = m, h, y, upper
        self.theta_s, self.theta_r = theta_s, theta_r
        self.free_ends = [k for k, v in (("theta_s", theta_s), ("theta_r", theta_r))
                          if v is None]
        self.n_params = len(m.shape) + len(self.free_ends)
        self.lo_sh = np.array([math.log(v) if lg else v for v, lg in zip(m.lower, m.log)])
        self.hi_sh = np.array([math.log(v) if lg else v for v, lg in zip(m.upper, m.log)])
        eps = 1e-12
        lb = [0.0 if e == "theta_s" else 0.0 for e in self.free_ends] + list(self.lo_sh)
        ub = [upper if e == "theta_s" else upper - eps for e in self.free_ends] + \
            list(self.hi_sh)
        self.lb, self.ub = np.asarray(lb, float), np.asarray(ub, float)

    def to_x(self, shape):
        return np.array([math.log(v) if lg else v for v, lg in zip(shape, self.m.log)])

    def to_shape(self, x):
        return [math.exp(v) if lg else v for v, lg in zip(x, self.m.log)]

    def unpack(self, p):
        nf = len(self.free_ends)
        ends = dict(zip(self.free_ends, p[:nf]))
        ts = ends.get("theta_s", self.theta_s)
        tr = ends.get("theta_r", self.theta_r)
        return ts, tr, self.to_shape(p[nf:])

    def resid(self, p):
        ts, tr, shape = self.unpack(p)
        with np.errstate(all="ignore"):
            r = tr + (ts - tr) * self.m.se(self.h, *shape) - self.y
        return np.where(np.isfinite(r), r, 1e3)

    def grid_starts(self, hc, model):
        """Step 1: the model's grid of shape starts, each with its best end points in closed
        form, sorted by their sum of squares."""
        cands = []
        for shape in self.m.starts(hc):
            x = np.clip(self.to_x(shape), self.lo_sh, self.hi_sh)
            with np.errstate(all="ignore"):
                se = self.m.se(self.h, *self.to_shape(x))
            if not np.all(np.isfinite(se)):
                continue
            ts, tr = _linear_ends(se, self.y, self.upper, self.theta_s, self.theta_r)
            r = tr + (ts - tr) * se - self.y
            cands.append((float(r @ r), x, ts, tr))
        if not cands:
            raise FitError(f"{model}: no start gives finite values")
        cands.sort(key=lambda c: c[0])
        return cands

    def refine(self, cands, n_refine, model):
        """Steps 2-3: bounded least squares over all parameters from the best `n_refine`
        distinct starts, then the best polished to tight tolerances."""
        from scipy.optimize import least_squares

        lb, ub = self.lb, self.ub
        best = None
        seen: list[np.ndarray] = []
        for _cost, x, ts, tr in cands:
            if len(seen) >= n_refine:
                break
            if any(np.allclose(x, s, rtol=0, atol=1e-3) for s in seen):
                continue
            seen.append(x)
            ends0 = [ts if e == "theta_s" else tr for e in self.free_ends]
            p0 = np.clip(np.r_[ends0, x], lb + 1e-12, ub - 1e-12)
            try:
                r = least_squares(self.resid, p0, bounds=(lb, ub), method="trf",
                                  x_scale="jac", ftol=1e-10, xtol=1e-10, gtol=1e-10,
                                  max_nfev=100 * p0.size)
            except (ValueError, FloatingPointError):    # pragma: no cover - scipy guard
                continue
            if best is None or r.cost < best.cost:
                best = r
        if best is None or not np.all(np.isfinite(best.x)):
            raise FitError(f"{model}: least squares did not converge")
        r = least_squares(self.resid, np.clip(best.x, lb, ub), bounds=(lb, ub), method="trf",
                          x_scale="jac", ftol=1e-15, xtol=1e-15, gtol=1e-15,
                          max_nfev=100 * best.x.size)
        if r.cost <= best.cost and np.all(np.isfinite(r.x)):
            best = r
        return best

    def result(self, model, best, quantity) -> RetentionFit:
        """The RetentionFit of the optimum `best`: parameters (Durner's modes ordered),
        standard errors, R^2, AIC / AICc, parameters at their bounds."""
        ts, tr, shape = self.unpack(best.x)
        if not ts > tr:
            raise FitError(f"{model}: end points theta_s = {ts:.6g} <= theta_r = {tr:.6g}")
        params = {"theta_s": float(ts), "theta_r": float(tr),
                  **{n: float(v) for n, v in zip(self.m.shape, shape)}}
        swap = model == "durner" and params["alpha1"] < params["alpha2"]
        if swap:                                    # mode 1: the coarse pores (larger alpha)
            params.update(w1=1.0 - params["w1"], alpha1=params["alpha2"], n1=params["n2"],
                          alpha2=params["alpha1"], n2=params["n1"])
        h, y, k = self.h, self.y, self.n_params
        res = self.resid(best.x)
        sse = float(res @ res)
        ss_tot = float(((y - y.mean()) ** 2).sum())
        r2 = 1.0 - sse / ss_tot
        names = list(self.free_ends) + list(self.m.shape)
        logs = [False] * len(self.free_ends) + list(self.m.log)
        err = _stderr(best.jac, sse, h.size, k)
        rename = {"alpha1": "alpha2", "alpha2": "alpha1", "n1": "n2", "n2": "n1"} if swap \
            else {}
        names = [rename.get(nm, nm) for nm in names]
        stderr = {}
        for name, e, lg in zip(names, err, logs):
            stderr[name] = float(e * params[name]) if lg else float(e)
        tol = 1e-6 * np.maximum(1.0, np.abs(self.ub - self.lb))
        at_b = [nm for nm, v, lo, hi, t in zip(names, best.x, self.lb, self.ub, tol)
                if v - lo < t or hi - v < t]
        n = h.size
        aic = n * math.log(max(sse, 1e-300) / n) + 2 * k
        aicc = aic + 2 * k * (k + 1) / (n - k - 1) if n - k - 1 > 0 else float("inf")
        fixed = [e for e, v in (("theta_s", self.theta_s), ("theta_r", self.theta_r))
                 if v is not None]
        return RetentionFit(model=model, params=params, stderr=stderr, r2=float(r2),
                            sse=sse, aic=float(aic), aicc=float(aicc), n_points=int(n),
                            n_params=int(k), quantity=quantity, upper=float(self.upper),
                            fixed=fixed, at_bounds=at_b)


def fit_models(pc, s_or_theta, models: Sequence[str] | None = None, **kw) -> dict[str, Any]:
    """Fit several models (default all of `MODELS`) to the same points.

    Returns {"fits": {model: RetentionFit}, "failed": {model: message}, "best": the model
    with the lowest AICc (None if none fitted)}. Keyword arguments go to `fit_retention`.
    """
    fits, failed = {}, {}
    for name in models or list(MODELS):
        try:
            fits[name] = fit_retention(pc, s_or_theta, name, **kw)
        except FitError as exc:
            failed[name] = str(exc)
    best = min(fits, key=lambda k: fits[k].aicc) if fits else None
    return {"fits": fits, "failed": failed, "best": best}


# --------------------------------------------------------------------------- internals
def _model(name: str) -> Model:
    if name not in MODELS:
        raise ValueError(f"model: {name!r}, allowed {', '.join(MODELS)}")
    return MODELS[name]


def _linear_ends(se, y, upper, ts_fix, tr_fix) -> tuple[float, float]:
    """Best (theta_s, theta_r) for fixed S_e values: y ~ tr (1 - se) + ts se, with
    0 <= tr <= ts <= upper (the optimum of a convex quadratic on a triangle: interior
    solution, else the best point on each edge)."""
    a, b = 1.0 - se, se
    if ts_fix is not None and tr_fix is not None:
        return ts_fix, tr_fix
    if ts_fix is not None:
        d = a @ a
        tr = float(a @ (y - ts_fix * b) / d) if d > 0 else 0.0
        return ts_fix, float(np.clip(tr, 0.0, ts_fix))
    if tr_fix is not None:
        d = b @ b
        ts = float(b @ (y - tr_fix * a) / d) if d > 0 else upper
        return float(np.clip(ts, tr_fix, upper)), tr_fix

    def sse(ts, tr):
        r = tr * a + ts * b - y
        return float(r @ r)

    cand = []
    A = np.column_stack([b, a])
    (ts, tr), *_ = np.linalg.lstsq(A, y, rcond=None)
    if 0 <= tr <= ts <= upper:
        return float(ts), float(tr)
    # edges: tr = 0; ts = upper; ts = tr (S_e ignored: constant)
    if b @ b > 0:
        cand.append((float(np.clip(b @ y / (b @ b), 0.0, upper)), 0.0))
        d = a @ a
        tr_u = float(np.clip(a @ (y - upper * b) / d, 0.0, upper)) if d > 0 else 0.0
        cand.append((upper, tr_u))
    c = float(np.clip(y.mean(), 0.0, upper))
    cand.append((c, c))
    return min(cand, key=lambda t: sse(*t))


def _stderr(jac, sse, n, k) -> np.ndarray:
    dof = n - k
    try:
        cov = np.linalg.inv(jac.T @ jac) * (sse / dof if dof > 0 else np.inf)
        var = np.diag(cov)
        err = np.where(var >= 0, np.sqrt(np.abs(var)), np.inf)
    except np.linalg.LinAlgError:
        err = np.full(k, np.inf)
    return np.where(np.isfinite(err), err, np.inf)
