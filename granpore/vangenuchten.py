"""Van Genuchten (1980) retention function: closed form, bounded least-squares fit, collapse.

    S_e = (S - S_r) / (S_max - S_r) = [1 + (alpha Pc)^n]^(-(1 - 1/n)),   Pc >= 0 [Pa]

alpha [1/Pa] ~ inverse entry pressure, n > 1 the pore-size spread (m = 1 - 1/n, Mualem).

End points per process (``endpoints="simulated"``, as the paper; Sweijen et al. 2016 Sect. 3.4):
primary drainage (S_r = its final S, S_max = 1); main drainage (S_r, S_max = its initial S);
primary imbibition (S_r = 0, S_max = its final S); main imbibition (S_r = its initial S,
S_max = its final S), i.e. ``Curve.s_r`` / ``Curve.s_max``. ``endpoints="fitted"`` fits all
four parameters like SWRC Fit (Seki 2007), the end points free within the physical bounds
0 <= S_r < S_max <= 1 (not bounded by the data: the optimum may have S_max below the highest
point), by `granpore.retention.fit_retention` (grid of starts, end points in closed form,
bounded least squares).

Samples (``sampling``): "steps" (default) reads an event curve at ``pc_steps`` Pc levels
spaced geometrically between its first and last event (``invasion.step_levels``), like the
paper's Pc-step points; a step-protocol curve is used as it is. "events" fits every event
point unweighted (thousands, clustered where S drops). The residual is in S; R^2 = 1 -
SS_res / SS_tot over the fitted points; standard errors from the Jacobian at the optimum
(s^2 (J^T J)^-1, inf where singular). alpha is fitted as log(alpha) for conditioning.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .errors import GranporeError

N_MIN, N_MAX = 1.0 + 1e-6, 200.0


class FitError(GranporeError, ValueError):
    """The points cannot be fitted (too few, flat, non-finite, no convergence)."""


def van_genuchten(pc, alpha: float, n: float, s_r: float = 0.0, s_max: float = 1.0):
    """Van Genuchten saturation S(Pc) = S_r + (S_max - S_r) [1 + (alpha Pc)^n]^-(1 - 1/n).

    Parameters
    ----------
    pc : array_like
        Capillary pressure [Pa]; S = S_max for pc <= 0.
    alpha : float
        Inverse of a characteristic entry pressure [1/Pa], > 0.
    n : float
        Pore-size spread exponent [-], > 1 (m = 1 - 1/n, Mualem's restriction).
    s_r, s_max : float
        Residual and maximum saturation [-], 0 <= s_r < s_max <= 1.

    Returns
    -------
    numpy.ndarray
        Saturation [-], the shape of `pc`.

    References
    ----------
    van Genuchten, M. Th. (1980). A closed-form equation for predicting the hydraulic
    conductivity of unsaturated soils. Soil Sci. Soc. Am. J. 44, 892-898.
    """
    _check_params(alpha, n, s_r, s_max)
    pc = np.asarray(pc, dtype=np.float64)
    x = np.where(pc > 0, alpha * np.clip(pc, 0, None), 0.0)
    se = (1.0 + x ** n) ** (-(1.0 - 1.0 / n))
    return s_r + (s_max - s_r) * se


def effective_saturation(s, s_r: float, s_max: float):
    """S_e = (S - S_r) / (S_max - S_r)."""
    if not (np.isfinite(s_r) and np.isfinite(s_max) and s_max > s_r):
        raise ValueError(f"s_r, s_max: {s_r!r}, {s_max!r}, allowed finite with s_max > s_r")
    return (np.asarray(s, dtype=np.float64) - s_r) / (s_max - s_r)


@dataclass
class VGFit:
    """A fitted retention curve. stderr: one standard error per fitted parameter."""

    process: str | None
    alpha: float
    n: float
    s_r: float
    s_max: float
    r2: float
    stderr: dict[str, float] = field(default_factory=dict)
    n_points: int = 0
    sampling: str = "steps"
    endpoints: str = "simulated"

    @property
    def m(self) -> float:
        """Mualem's m = 1 - 1/n [-]."""
        return 1.0 - 1.0 / self.n

    def predict(self, pc):
        """Saturation [-] of the fitted curve at capillary pressures pc [Pa]."""
        return van_genuchten(pc, self.alpha, self.n, self.s_r, self.s_max)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able dict (non-finite standard errors as None)."""
        d = asdict(self)
        d["stderr"] = {k: (float(v) if np.isfinite(v) else None) for k, v in self.stderr.items()}
        return d


def fit_van_genuchten(curve_or_pc, saturation=None, *, s_r: float | None = None,
                      s_max: float | None = None, endpoints: str = "simulated",
                      sampling: str = "steps", pc_steps: int = 100,
                      process: str | None = None) -> VGFit:
    """Fit alpha, n (and S_r, S_max with endpoints="fitted") to a Curve or to (pc, S) arrays.

    Bounded least squares in S (alpha fitted as log alpha), n in (1, 200]; see the module
    doc for the samples and the end points of each process.

    Parameters
    ----------
    curve_or_pc : Curve or array_like
        A simulated `granpore.invasion.Curve`, or capillary pressures [Pa] (then
        `saturation` is required).
    saturation : array_like, optional
        Saturations [-] of the `curve_or_pc` pressures.
    s_r, s_max : float, optional
        Fixed end points [-] (not fitted). Default with endpoints="simulated": the curve's
        `s_r` / `s_max` (Sweijen et al. 2016, Sect. 3.4), or min(S) / max(S) for arrays.
    endpoints : {"simulated", "fitted"}
        "fitted": S_r and S_max free in 0 <= S_r < S_max <= 1 (as SWRC Fit, Seki 2007).
    sampling : {"steps", "events"}
        "steps": an event curve read at `pc_steps` geometric Pc levels (as the paper's
        Pc-step points); "events": every event point, unweighted.
    pc_steps : int
        Number of levels for sampling="steps".
    process : str, optional
        Name stored in the fit (default the curve's process).

    Returns
    -------
    VGFit
        alpha [1/Pa], n [-], s_r, s_max [-], R^2 over the fitted points, one standard error
        per fitted parameter (from the Jacobian at the optimum).

    Raises
    ------
    FitError
        Too few, flat or non-finite points, every event at one Pc, or no convergence.

    References
    ----------
    van Genuchten (1980), Soil Sci. Soc. Am. J. 44, 892-898; Seki, K. (2007). SWRC fit - a
    nonlinear fitting program with a water retention curve for soils having unimodal and
    bimodal pore structure. Hydrol. Earth Syst. Sci. Discuss. 4, 407-437.
    """
    if endpoints not in ("simulated", "fitted"):
        raise ValueError(f"endpoints: {endpoints!r}, allowed 'simulated' or 'fitted'")
    if sampling not in ("steps", "events"):
        raise ValueError(f"sampling: {sampling!r}, allowed 'steps' or 'events'")
    pc, s, proc, ends = _points(curve_or_pc, saturation, sampling, pc_steps)
    process = process or proc
    if endpoints == "fitted":
        return _fit_free_ends(pc, s, s_r, s_max, process, sampling)
    if s_r is None and endpoints == "simulated":
        s_r = ends[0] if ends is not None else float(s.min())
    if s_max is None and endpoints == "simulated":
        s_max = ends[1] if ends is not None else float(s.max())
    return _fit(pc, s, s_r, s_max, process, sampling, endpoints)


def normalise(curve, fit: VGFit) -> tuple[np.ndarray, np.ndarray]:
    """(P* = alpha Pc, S_e) of a Curve's points (or a (pc, S) pair) with the fit's end
    points: the axes on which curves of different porosity and swelling collapse."""
    if isinstance(curve, tuple):
        pc, s = (np.asarray(a, dtype=np.float64) for a in curve)
    else:
        pc, s = curve.pc, curve.saturation
    return fit.alpha * pc, effective_saturation(s, fit.s_r, fit.s_max)


# --------------------------------------------------------------------------- internals
def _check_params(alpha, n, s_r, s_max) -> None:
    if not (np.isfinite(alpha) and alpha > 0):
        raise ValueError(f"alpha: {alpha!r}, allowed a finite value > 0 [1/Pa]")
    if not (np.isfinite(n) and n > 1):
        raise ValueError(f"n: {n!r}, allowed a finite value > 1")
    if not (np.isfinite(s_r) and np.isfinite(s_max) and s_max >= s_r):
        raise ValueError(f"s_r, s_max: {s_r!r}, {s_max!r}, allowed finite with s_max >= s_r")


def _single_level(curve) -> None:
    """An event curve whose every event is at one Pc (an exact lattice: all throats alike) is
    a single jump: no Van Genuchten shape (its limit n -> inf, alpha = 1/Pc) to fit."""
    pc = curve.pc[np.isfinite(curve.pc) & (curve.pc > 0)]
    if pc.size and pc.min() == pc.max():
        raise FitError(f"{curve.process}: every event at one Pc = {pc[0]:.6g} Pa, a single jump "
                       f"from S = {curve.s_initial:.4g} to {curve.s_final:.4g}: no Van Genuchten "
                       "shape to fit (its limit is n -> inf, alpha = 1/Pc)")


def _points(obj, saturation, sampling, pc_steps):
    from .invasion.curve import Curve

    if isinstance(obj, Curve):
        if saturation is not None:
            raise ValueError("saturation: give it only with a Pc array, not with a Curve")
        if obj.protocol == "event":
            _single_level(obj)
        if sampling == "steps" and obj.protocol == "event":
            from .invasion.process import step_levels

            if obj.pc.size == 0:
                raise FitError(f"{obj.process}: the curve has no event to fit")
            pc, s = obj.sampled(step_levels(obj, pc_steps))
        else:
            pc, s = obj.pc, obj.saturation
        return pc, s, obj.process, (obj.s_r, obj.s_max)
    if saturation is None:
        raise ValueError("saturation: required with a Pc array")
    pc = np.asarray(obj, dtype=np.float64).ravel()
    s = np.asarray(saturation, dtype=np.float64).ravel()
    if pc.shape != s.shape:
        raise ValueError(f"pc, saturation: shapes {pc.shape} and {s.shape} differ")
    return pc, s, None, None


def _fit_free_ends(pc, s, s_r, s_max, process, sampling) -> VGFit:
    """endpoints="fitted": the retention fit with S_r, S_max free in [0, 1] (those given
    held fixed), on the points with Pc > 0 as the simulated-end-points fit."""
    from .retention import fit_retention

    if not (np.all(np.isfinite(pc)) and np.all(np.isfinite(s))):
        raise FitError("pc, saturation: non-finite values")
    good = pc > 0
    npar = 2 + (s_r is None) + (s_max is None)
    if good.sum() < npar + 1:
        raise FitError(f"{int(good.sum())} points with Pc > 0: too few to fit {npar} parameters")
    f = fit_retention(pc[good], s[good], "van_genuchten", upper=1.0, theta_s=s_max,
                      theta_r=s_r, quantity="saturation")
    p, e = f.params, f.stderr
    stderr = {"alpha": e["alpha"], "n": e["n"]}
    stderr.update({k: e[t] for k, t in (("s_r", "theta_r"), ("s_max", "theta_s")) if t in e})
    return VGFit(process=process, alpha=p["alpha"], n=p["n"], s_r=p["theta_r"],
                 s_max=p["theta_s"], r2=f.r2, stderr=stderr, n_points=f.n_points,
                 sampling=sampling, endpoints="fitted")


def _fit(pc, s, s_r, s_max, process, sampling, endpoints) -> VGFit:
    """Bounded least squares of (log alpha, n, free end points) on the points with Pc > 0,
    from four starts of n; the best optimum with its standard errors."""
    from scipy.optimize import least_squares

    if not (np.all(np.isfinite(pc)) and np.all(np.isfinite(s))):
        raise FitError("pc, saturation: non-finite values")
    good = pc > 0
    pc, s = pc[good], s[good]
    free_ends = [k for k, v in (("s_r", s_r), ("s_max", s_max)) if v is None]
    npar = 2 + len(free_ends)
    if pc.size < npar + 1:
        raise FitError(f"{pc.size} points with Pc > 0: too few to fit {npar} parameters")
    lo_s, hi_s = float(s.min()), float(s.max())
    if hi_s - lo_s < 1e-9:
        raise FitError(f"flat curve: S spans only [{lo_s:.6g}, {hi_s:.6g}]")
    if s_r is not None and s_max is not None and not s_max > s_r:
        raise FitError(f"end points s_r = {s_r:.6g}, s_max = {s_max:.6g}: need s_max > s_r")
    x0, lb, ub = _start(pc, s, s_r, s_max, free_ends)

    def unpack(x):
        a, n = np.exp(x[0]), x[1]
        i = 2
        sr = s_r
        sm = s_max
        if "s_r" in free_ends:
            sr = x[i]
            i += 1
        if "s_max" in free_ends:
            sm = x[i]
        return a, n, sr, sm

    def resid(x):
        a, n, sr, sm = unpack(x)
        se = (1.0 + (a * pc) ** n) ** (-(1.0 - 1.0 / n))
        return sr + (sm - sr) * se - s

    best = None
    for n0 in (x0[1], 2.0, 10.0, 30.0):
        xs = x0.copy()
        xs[1] = n0
        try:
            r = least_squares(resid, xs, bounds=(lb, ub), method="trf", x_scale="jac",
                              max_nfev=2000)
        except (ValueError, FloatingPointError) as exc:   # pragma: no cover - scipy guard
            raise FitError(f"least squares failed: {exc}") from exc
        if best is None or r.cost < best.cost:
            best = r
    if best is None or not best.success or not np.all(np.isfinite(best.x)):
        raise FitError(f"least squares did not converge ({getattr(best, 'message', '')})")
    a, n, sr, sm = unpack(best.x)
    r2, stderr = _quality(best, s, a, ["log_alpha", "n", *free_ends])
    return VGFit(process=process, alpha=float(a), n=float(n), s_r=float(sr), s_max=float(sm),
                 r2=float(r2), stderr=stderr, n_points=int(pc.size), sampling=sampling,
                 endpoints=endpoints)


def _start(pc, s, s_r, s_max, free_ends):
    """(x0, lower, upper) of (log alpha, n, free end points): alpha from the Pc at S_e ~ 1/2,
    n = 4, free end points just outside the data (S_r <= min S, S_max >= max S)."""
    lo_s, hi_s = float(s.min()), float(s.max())
    if s_r is not None and s_max is not None:
        se_pts = (s - s_r) / (s_max - s_r)
    else:
        se_pts = (s - lo_s) / (hi_s - lo_s)
    # start: alpha from Pc at S_e ~ 1/2 (geometric mean of the bracketing points)
    order = np.argsort(pc)
    mid = order[np.argmin(np.abs(se_pts[order] - 0.5))]
    x0 = [np.log(1.0 / pc[mid]), 4.0]
    lb, ub = [np.log(1e-12), N_MIN], [np.log(1e6), N_MAX]
    if "s_r" in free_ends:
        x0.append(max(0.0, lo_s - 1e-3))
        lb.append(0.0)
        ub.append(lo_s + 1e-12)
    if "s_max" in free_ends:
        x0.append(min(1.0, hi_s + 1e-3))
        lb.append(hi_s - 1e-12)
        ub.append(1.0)
    x0 = np.clip(np.asarray(x0, float), np.asarray(lb) + 1e-12, np.asarray(ub) - 1e-12)
    return x0, lb, ub


def _quality(best, s, a, names):
    """(R^2, standard errors by name) of a least-squares optimum: s^2 (J^T J)^-1, inf where
    singular; alpha's from log alpha's by the chain rule (`a` = alpha)."""
    npar = len(names)
    res = best.fun
    ss_res = float(res @ res)
    ss_tot = float(((s - s.mean()) ** 2).sum())
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0 else 0.0
    dof = s.size - npar
    try:
        cov = np.linalg.inv(best.jac.T @ best.jac) * (ss_res / dof if dof > 0 else np.inf)
        var = np.diag(cov)
        err = np.where(var >= 0, np.sqrt(np.abs(var)), np.inf)
    except np.linalg.LinAlgError:
        err = np.full(npar, np.inf)
    err = np.where(np.isfinite(err), err, np.inf)
    stderr = {k: float(v) for k, v in zip(names, err)}
    stderr["alpha"] = float(a * stderr.pop("log_alpha"))
    return r2, stderr
