"""Particle size distributions (dry radii) and the swelling law.

All radii in metres. A size distribution draws *dry* radii R0; swelling by the absorption ratio
Q = (M_w + M_s)/M_s gives R = R0 (1 + (rho_s/rho_w)(Q - 1))^(1/3) (Sweijen et al. 2016, Eq. 8).

Distributions
-------------
normal      mean, sd [m], truncated to [min_radius, max_radius] (min_radius > 0 is required:
            a tail of tiny particles drives the DEM time step to zero). The truncated mass
            fraction is reported by `truncation_report`.
lognormal   median [m] and sigma (standard deviation of ln R), truncated likewise.
sieve       a sieve curve: diameter [m] vs cumulative *mass* fraction passing. The mass CDF is
            taken piecewise linear in d between sieves; within a sieve interval the mass density
            is then uniform in d, so the number density is proportional to d^-3 there. Intervals
            are drawn with number weights  dm_k (a^-2 - b^-2) / (2 (b - a)) and d inside by
            inverting the d^-3 CDF. (A sieve curve is not a number CDF: using it as one would
            over-represent the coarse grains by orders of magnitude.)
monodisperse radius [m].
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import GranporeError

RHO_SOLID = 1600.0  # dry AGM [kg/m^3] (Mirnyy et al. 2012)
RHO_WATER = 1000.0  # [kg/m^3]


class PSDError(GranporeError, ValueError):
    """Invalid size distribution parameters."""


def swelling_factor(q: float, rho_s: float = RHO_SOLID, rho_w: float = RHO_WATER) -> float:
    """Radius ratio R/R0 = (1 + (rho_s/rho_w)(Q - 1))^(1/3) for absorption ratio Q >= 1."""
    if not q >= 1.0:
        raise PSDError(f"absorption_ratio: {q!r}, allowed >= 1 (Q = 1 means no swelling)")
    return float((1.0 + rho_s / rho_w * (q - 1.0)) ** (1.0 / 3.0))


def swell(r0: np.ndarray, q: float, rho_s: float = RHO_SOLID,
          rho_w: float = RHO_WATER) -> np.ndarray:
    """Swollen radii R = R0 (1 + (rho_s / rho_w)(Q - 1))^(1/3) (Sweijen et al. 2016, Eqs. 7-8).

    Parameters
    ----------
    r0 : array_like
        Dry radii [m].
    q : float
        Absorption ratio Q = swollen mass / dry mass [-], >= 1.
    rho_s, rho_w : float
        Dry solid and water densities [kg/m^3].

    Returns
    -------
    numpy.ndarray
        Swollen radii [m]: the dry volume plus the absorbed water's, (Q - 1) M_s / rho_w.
    """
    return np.asarray(r0, dtype=float) * swelling_factor(q, rho_s, rho_w)


def swollen_density(q: float, rho_s: float = RHO_SOLID, rho_w: float = RHO_WATER) -> float:
    """Mass density of a swollen particle [kg/m^3]: Q M_s / V = Q rho_s / f(Q)^3."""
    return float(q * rho_s / swelling_factor(q, rho_s, rho_w) ** 3)


@dataclass(frozen=True)
class SieveCurve:
    """Sieve diameters [m] (increasing) and cumulative mass fractions passing (0 ... 1)."""

    diameter: np.ndarray
    passing: np.ndarray

    def __post_init__(self):
        d, f = np.asarray(self.diameter, float), np.asarray(self.passing, float)
        if d.ndim != 1 or d.size < 2 or d.size != f.size:
            raise PSDError(f"sieve curve: need >= 2 (diameter, passing) rows, got {d.size}")
        if np.any(d <= 0) or np.any(np.diff(d) <= 0):
            raise PSDError(f"sieve curve diameter: {d.tolist()}, allowed > 0 and increasing")
        if np.any(np.diff(f) < 0) or f[0] < 0 or f[-1] > 1 + 1e-9:
            raise PSDError(f"sieve curve passing: {f.tolist()}, allowed non-decreasing in [0, 1]")
        if abs(f[-1] - 1.0) > 1e-6 or abs(f[0]) > 1e-6:
            raise PSDError(f"sieve curve passing: must start at 0 and end at 1, "
                           f"got {f[0]} ... {f[-1]}")
        object.__setattr__(self, "diameter", d)
        object.__setattr__(self, "passing", f)

    @classmethod
    def from_csv(cls, path: str | Path, diameter_unit: str = "mm") -> SieveCurve:
        """Read ``diameter,fraction_passing`` rows (``#`` comments allowed); unit mm or m."""
        scale = {"mm": 1e-3, "m": 1.0, "um": 1e-6}[diameter_unit]
        rows = []
        with open(path) as fh:
            for row in csv.reader(line for line in fh if not line.lstrip().startswith("#")):
                if not row:
                    continue
                try:
                    rows.append((float(row[0]), float(row[1])))
                except (ValueError, IndexError):
                    continue  # header
        if not rows:
            raise PSDError(f"{path}: no numeric (diameter, passing) rows")
        a = np.array(rows)
        return cls(a[:, 0] * scale, a[:, 1])

    def number_weights(self) -> np.ndarray:
        """Number fraction of grains per sieve interval (sums to 1)."""
        a, b = self.diameter[:-1], self.diameter[1:]
        dm = np.diff(self.passing)
        w = dm * (a**-2 - b**-2) / (2.0 * (b - a))
        return w / w.sum()

    def sample_diameters(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n diameters [m]: a sieve class by number weight, then a diameter within it with
        number density proportional to d^-3 (equal mass per diameter)."""
        k = rng.choice(self.diameter.size - 1, size=n, p=self.number_weights())
        a, b = self.diameter[k], self.diameter[k + 1]
        u = rng.random(n)
        return (a**-2 - u * (a**-2 - b**-2)) ** -0.5

    def mass_cdf(self, d: np.ndarray) -> np.ndarray:
        """Cumulative mass fraction passing at diameters d (piecewise linear)."""
        return np.interp(d, self.diameter, self.passing)


class _Parametric:
    """cdf, sf and ppf of the two parametric radius distributions, from the standard normal
    CDF Phi (scipy.special.ndtr) and its inverse (ndtri): the same operations, in the same
    order, as scipy.stats.norm / scipy.stats.lognorm (so the same numbers, bit for bit),
    without importing scipy.stats (about a second of start-up)."""

    def cdf(self, x):
        raise NotImplementedError

    def sf(self, x):
        raise NotImplementedError

    def ppf(self, q):
        raise NotImplementedError


class _Normal(_Parametric):
    """Normal distribution N(mean, sd^2) [m]."""

    def __init__(self, mean: float, sd: float):
        self.mean, self.sd = mean, sd

    def cdf(self, x):
        from scipy.special import ndtr

        return ndtr(np.asarray((np.asarray(x) - self.mean) / self.sd, dtype=np.float64))

    def sf(self, x):
        from scipy.special import ndtr

        return ndtr(-np.asarray((np.asarray(x) - self.mean) / self.sd, dtype=np.float64))

    def ppf(self, q):
        from scipy.special import ndtri

        return ndtri(np.asarray(q, dtype=np.float64)) * self.sd + self.mean


class _LogNormal(_Parametric):
    """Log-normal distribution: ln R ~ N(ln median, sigma^2) [m]."""

    def __init__(self, median: float, sigma: float):
        self.median, self.sigma = median, sigma

    def _z(self, x):
        x = np.asarray(np.asarray(x) / self.median, dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.log(np.where(x > 0, x, 0.0)) / self.sigma   # x <= 0: z = -inf

    def cdf(self, x):
        from scipy.special import ndtr

        return ndtr(self._z(x))

    def sf(self, x):
        from scipy.special import ndtr

        return ndtr(-self._z(x))

    def ppf(self, q):
        from scipy.special import ndtri

        return np.exp(self.sigma * ndtri(np.asarray(q, dtype=np.float64))) * self.median


@dataclass(frozen=True)
class PSD:
    """A dry-radius distribution. kind: normal, lognormal, sieve, monodisperse."""

    kind: str
    mean: float | None = None
    sd: float | None = None
    median: float | None = None
    sigma: float | None = None
    radius: float | None = None
    min_radius: float | None = None
    max_radius: float | None = None
    sieve: SieveCurve | None = None

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n dry radii [m]."""
        if self.kind == "monodisperse":
            return np.full(n, float(self.radius))
        if self.kind == "sieve":
            r = 0.5 * self.sieve.sample_diameters(n, rng)
            return r
        dist = self._frozen()
        lo, hi = self._bounds()
        u = rng.uniform(dist.cdf(lo), dist.cdf(hi), size=n)
        return np.clip(dist.ppf(u), lo, hi)

    def _frozen(self) -> _Parametric:
        if self.kind == "normal":
            return _Normal(self.mean, self.sd)
        if self.kind == "lognormal":
            return _LogNormal(self.median, self.sigma)
        raise PSDError(f"psd.kind: {self.kind!r} has no parametric form")

    def _bounds(self) -> tuple[float, float]:
        lo = self.min_radius if self.min_radius is not None else 0.0
        hi = self.max_radius if self.max_radius is not None else np.inf
        return float(lo), float(hi)

    def truncation_report(self) -> dict[str, float]:
        """Number fraction of the untruncated distribution cut off below/above the bounds."""
        if self.kind in ("monodisperse", "sieve"):
            return {"cut_below": 0.0, "cut_above": 0.0}
        dist = self._frozen()
        lo, hi = self._bounds()
        return {"cut_below": float(dist.cdf(lo)), "cut_above": float(dist.sf(hi)),
                "min_radius": lo, "max_radius": hi}

    def cdf(self, r: np.ndarray) -> np.ndarray:
        """Number CDF of the (truncated) dry radius distribution."""
        r = np.asarray(r, float)
        if self.kind == "monodisperse":
            return (r >= self.radius).astype(float)
        if self.kind == "sieve":
            raise PSDError("a sieve curve has a mass CDF: use psd.sieve.mass_cdf")
        dist = self._frozen()
        lo, hi = self._bounds()
        c = (dist.cdf(np.clip(r, lo, hi)) - dist.cdf(lo)) / (dist.cdf(hi) - dist.cdf(lo))
        return c

    def smallest(self) -> float:
        """The smallest radius the distribution can give [m] (it sets the DEM time step)."""
        if self.kind == "monodisperse":
            return float(self.radius)
        if self.kind == "sieve":
            return float(0.5 * self.sieve.diameter[0])
        return self._bounds()[0]
