"""`Packing`: sphere centres, radii and the box they live in (SI units, metres).

A packing is plain arrays plus a box; nothing here knows about LAMMPS. Periodic axes wrap, the
other axes are bounded by flat walls at the box faces.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import GranporeError


class PackingError(GranporeError, ValueError):
    """Invalid packing data (names the field, the value and what is allowed)."""


@dataclass
class Packing:
    """Spheres in a rectangular box (SI units).

    Built by the LAMMPS driver (`granpore.packing.lammps_driver.make_packing`) or read from a
    file (`granpore.packing.read_packing`); nothing downstream knows about LAMMPS. Arrays
    are converted to C-contiguous float64 and validated on construction (PackingError names
    the field, the value and what is allowed). Periodic-box arithmetic: `granpore.periodic`.

    Attributes
    ----------
    positions : ndarray, (N, 3) float64 [m]
        Sphere centres, inside the box (up to a relative 1e-9 of its lengths).
    radii : ndarray, (N,) float64 [m]
        Sphere radii, finite and > 0.
    lower, upper : ndarray, (3,) float64 [m]
        Box corners, upper > lower on every axis.
    periodic : tuple of 3 bool
        Periodic flag per axis (x, y, z); bounded axes have flat walls at the box faces.
    metadata : dict
        What produced the packing and what it reached (for DEM packings the run report:
        porosities, pressure, unbalanced force, coordination, steps, time step, ...).

    Notes
    -----
    Two porosities are reported: `nominal_porosity`, 1 - sum V_sphere / V_box (what Yade and
    Sweijen et al. 2016 report; overlaps counted twice), and `void_porosity()`, the true void
    fraction (pair lenses and wall caps removed).
    """

    positions: np.ndarray
    radii: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    periodic: tuple[bool, bool, bool] = (True, True, True)
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.positions = np.ascontiguousarray(self.positions, dtype=np.float64)
        self.radii = np.ascontiguousarray(self.radii, dtype=np.float64).reshape(-1)
        self.lower = np.ascontiguousarray(self.lower, dtype=np.float64).reshape(3)
        self.upper = np.ascontiguousarray(self.upper, dtype=np.float64).reshape(3)
        self.periodic = tuple(bool(p) for p in np.broadcast_to(self.periodic, (3,)))
        self.validate()

    # ------------------------------------------------------------------ checks
    def validate(self, wrap_tolerance: float = 1e-9) -> None:
        """Raise PackingError on NaN, non-positive radii, inverted box, centres outside the box."""
        p, r = self.positions, self.radii
        if p.ndim != 2 or p.shape[1] != 3:
            raise PackingError(f"positions: shape {p.shape}, allowed (N, 3)")
        if r.shape[0] != p.shape[0]:
            raise PackingError(f"radii: {r.shape[0]} values for {p.shape[0]} positions")
        if p.shape[0] == 0:
            raise PackingError("positions: empty packing, at least 1 sphere needed")
        if not np.all(np.isfinite(p)):
            i = int(np.argwhere(~np.isfinite(p))[0, 0])
            raise PackingError(f"positions[{i}]: {p[i].tolist()} is not finite")
        if not np.all(np.isfinite(r)) or np.any(r <= 0):
            i = int(np.flatnonzero(~(np.isfinite(r) & (r > 0)))[0])
            raise PackingError(f"radii[{i}]: {float(r[i])!r} (sphere {i + 1}), allowed: "
                               "finite and > 0")
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise PackingError(f"box: {self.lower.tolist()}..{self.upper.tolist()} is not finite")
        if np.any(self.upper <= self.lower):
            raise PackingError(
                f"box: upper {self.upper.tolist()} must exceed lower {self.lower.tolist()}"
            )
        tol = wrap_tolerance * self.lengths
        outside = np.any((p < self.lower - tol) | (p > self.upper + tol), axis=1)
        if np.any(outside):
            i = int(np.flatnonzero(outside)[0])
            raise PackingError(
                f"positions[{i}]: {p[i].tolist()} outside the box "
                f"{self.lower.tolist()}..{self.upper.tolist()} ({int(outside.sum())} spheres)"
            )

    # --------------------------------------------------------------- geometry
    @property
    def n(self) -> int:
        """N, the number of spheres."""
        return int(self.radii.shape[0])

    @property
    def lengths(self) -> np.ndarray:
        """Box lengths upper - lower [m]."""
        return self.upper - self.lower

    @property
    def volume(self) -> float:
        """Box volume [m^3]."""
        return float(np.prod(self.lengths))

    @property
    def sphere_volume(self) -> float:
        """Sum of sphere volumes [m^3], overlaps counted twice."""
        return float(4.0 / 3.0 * np.pi * np.sum(self.radii**3))

    @property
    def nominal_porosity(self) -> float:
        """1 - sum(V_sphere)/V_box: what Yade and the paper report (overlaps counted twice)."""
        return 1.0 - self.sphere_volume / self.volume

    def void_porosity(self) -> float:
        """True void fraction: pair overlap lenses and wall caps removed (see porosity.py)."""
        from .porosity import void_porosity

        return void_porosity(self)

    def wrapped(self) -> Packing:
        """Copy with centres wrapped into [lower, upper) along periodic axes (`periodic.wrap`)."""
        from ..periodic import wrap

        p = wrap(self.positions, self.lower, self.upper, self.periodic)
        return Packing(p, self.radii.copy(), self.lower, self.upper, self.periodic,
                       dict(self.metadata))

    def scaled(self, factor: float) -> Packing:
        """Uniformly scaled copy (centres about the origin, radii and box by `factor`)."""
        if not factor > 0:
            raise PackingError(f"factor: {factor!r}, allowed > 0")
        return Packing(self.positions * factor, self.radii * factor, self.lower * factor,
                       self.upper * factor, self.periodic, dict(self.metadata))

    # -------------------------------------------------------------------- ASE
    def to_ase(self):
        """ase.Atoms with positions [m], cell and pbc set, radii in ``atoms.arrays['radius']``.

        The box origin goes to ``atoms.get_celldisp()`` as ASE's lammps reader does.
        """
        from ase import Atoms

        atoms = Atoms(
            symbols=["H"] * self.n,
            positions=self.positions,
            cell=np.diag(self.lengths),
            pbc=self.periodic,
            celldisp=self.lower,
        )
        atoms.new_array("radius", self.radii.copy())
        atoms.info["granpore"] = {k: v for k, v in self.metadata.items()
                                  if isinstance(v, int | float | str | bool)}
        return atoms

    @classmethod
    def from_ase(cls, atoms, radii=None) -> Packing:
        """Packing from an orthorhombic ase.Atoms.

        Radii come from `radii` (array or scalar), else from an array named ``radius``
        (or ``v_radius``/``c_radius`` as ASE's lammps dump reader names them).
        """
        cell = np.asarray(atoms.get_cell())
        if np.any(np.abs(cell - np.diag(np.diag(cell))) > 1e-12 * np.abs(cell).max()):
            raise PackingError("atoms.cell: not orthorhombic; only rectangular boxes are allowed")
        if radii is None:
            for key in ("radius", "v_radius", "c_radius", "radii"):
                if key in atoms.arrays:
                    radii = atoms.arrays[key]
                    break
            else:
                raise PackingError("radii: not given and atoms has no 'radius' array")
        radii = np.broadcast_to(np.asarray(radii, dtype=float).reshape(-1) if np.ndim(radii)
                                else float(radii), (len(atoms),))
        lower = np.asarray(atoms.get_celldisp(), dtype=float).reshape(3)
        upper = lower + np.diag(cell)
        return cls(atoms.get_positions(), np.array(radii), lower, upper,
                   tuple(bool(b) for b in atoms.pbc), {"source": "ase"})
