"""`PoreNetwork`: the pore-unit assembly as plain arrays.

Each pore unit is a tetrahedron of the regular triangulation of the sphere centres (4 sphere
ids); each throat is a facet shared by two units (2 unit ids, 3 sphere ids). Radii in metres,
volumes in m^3.

Unit roles (mutually consistent masks):
  pore_top      units of the non-wetting (air) reservoir at the top face: phase fixed (air)
  pore_bottom   units of the wetting (water) reservoir at the bottom face: phase fixed (water)
  pore_internal units counted in the saturation (never top/bottom)
Units that are neither reservoir nor internal (e.g. touching a lateral wall, or the paper's
stricter one-layer exclusion) take part in the invasion but are not counted in saturation.
pore_isolated marks units that no path of open throats (radius > 0) links to any reservoir:
they keep their initial phase for ever.

Sphere ids: `pore_spheres` / `throat_spheres` index the packing; a negative id is a wall
(walled packings only): -1 - (2 * axis + (0 lower, 1 upper)), e.g. -5 the bottom wall z = lower.
`pore_shift` gives each vertex's periodic image (position = wrapped position + shift * box
lengths); duplicated rows of a z-periodic column carry the extra +-1 along z.
Build with `granpore.network.build_network`; `network_summary` gives the CLI summary.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import GranporeError


class NetworkError(GranporeError, ValueError):
    """Invalid network data or a triangulation that cannot be built."""


ARRAYS_REQUIRED = ("pore_spheres", "pore_volume", "pore_internal", "pore_top", "pore_bottom",
                   "throat_pores", "throat_spheres", "throat_radius")


@dataclass
class PoreNetwork:
    """The pore-unit assembly of a sphere packing as plain arrays (SI units).

    M pore units (tetrahedra of the regular triangulation, plus wall units on walled axes),
    T throats (faces shared by two units). Built by `granpore.network.build_network`; saved
    and loaded as .npz (`save`, `load`); exported to OpenPNM and VTK. The geometry follows
    Sweijen et al. (2016), Transport in Porous Media 113:207-226, section 2.2.

    Attributes
    ----------
    pore_spheres : ndarray, (M, 4) int64
        Sphere ids of each unit's vertices (packing indices); a negative id is a wall,
        -1 - (2 axis + (0 lower, 1 upper)), e.g. -5 the bottom wall z = lower.
    pore_volume : ndarray, (M,) float64 [m^3]
        Void volume of each unit: tetrahedron minus the solid inside it (overlaps exact).
    pore_internal : ndarray, (M,) bool
        Units counted in the saturation (never a reservoir unit).
    pore_top : ndarray, (M,) bool
        Units of the non-wetting (air) reservoir at the top face; phase fixed (air).
    pore_bottom : ndarray, (M,) bool
        Units of the wetting (water) reservoir at the bottom face; phase fixed (water).
    throat_pores : ndarray, (T, 2) int64
        The two units each throat joins.
    throat_spheres : ndarray, (T, 3) int64
        Sphere ids of the throat's face (negative: a wall, as in pore_spheres).
    throat_radius : ndarray, (T,) float64 [m]
        r_ij, the radius of the largest circle in the face plane between the three sphere
        cross-sections (Apollonius problem); 0 for a closed throat.
    pore_radius : ndarray, (M,) float64 [m], optional
        r_i, the radius of the largest sphere between the unit's spheres (and walls).
    throat_radius_msp : ndarray, (T,) float64 [m], optional
        MS-P (Mayer-Stowe-Princen) meniscus radius of each throat (walls: r_ij / 2).
    pore_isolated : ndarray, (M,) bool, optional
        Units no path of open throats (radius > 0) links to any reservoir: they keep their
        initial phase for ever.
    pore_centre : ndarray, (M, 3) float64 [m], optional
        A point of each unit (the centroid of its vertices, placed in its row of the column).
    throat_centre : ndarray, (T, 3) float64 [m], optional
        A point of each throat (the centroid of its face's sphere centres).
    throat_area : ndarray, (T,) float64 [m^2], optional
        Void area of each throat's face (the face minus the sphere cross-sections).
    pore_shift : ndarray, (M, 4, 3) int8, optional
        Periodic image of each vertex: position = wrapped packing position + shift x box
        lengths (walls: 0); duplicated rows of a z-periodic column carry the extra +-1 on z.
    hidden_spheres : ndarray, (H,) int64, optional
        Ids of the spheres with an empty power cell (no unit; left out of the solid).
    unit_pore : ndarray, (U,) int64, optional
        Merged networks only (`granpore.network.merge.merge_pores`): the pore of each of the
        U pore units of the unit network it was merged from; None on a unit network (each
        unit its own pore). `pore_units` gives the members of each pore.
    unit_spheres : ndarray, (U, 4) int64, optional
        Merged networks only: the unit network's pore_spheres (for the VTK export); the
        merged pore_spheres row of a pore is that of its representative unit.
    unit_shift : ndarray, (U, 4, 3) int8, optional
        Merged networks only: the unit network's pore_shift.
    throat_units : ndarray, (T, 2) int64, optional
        Merged networks only: the unit on each side of each throat (the unit network's
        throat_pores row the throat was kept from), so that a throat maps to one face of one
        unit on each side (cooperative imbibition needs the face geometry).
    metadata : dict
        Counts, porosities (network, nominal, void), the volume model's checks, the
        skin, stage timings [s] and the box (JSON-serialisable).

    Notes
    -----
    Units that are neither reservoir nor internal (touching a lateral wall, or the 'layer'
    saturation region's exclusion) take part in the invasion but are not counted in the
    saturation. Optional arrays are None when the build did not compute them; `require`
    names the option that does.
    """

    pore_spheres: np.ndarray
    pore_volume: np.ndarray
    pore_internal: np.ndarray
    pore_top: np.ndarray
    pore_bottom: np.ndarray
    throat_pores: np.ndarray
    throat_spheres: np.ndarray
    throat_radius: np.ndarray
    pore_radius: np.ndarray | None = None
    throat_radius_msp: np.ndarray | None = None
    pore_isolated: np.ndarray | None = None
    pore_centre: np.ndarray | None = None
    throat_centre: np.ndarray | None = None
    throat_area: np.ndarray | None = None
    pore_shift: np.ndarray | None = None
    hidden_spheres: np.ndarray | None = None
    unit_pore: np.ndarray | None = None
    unit_spheres: np.ndarray | None = None
    unit_shift: np.ndarray | None = None
    throat_units: np.ndarray | None = None
    metadata: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ints = {"pore_spheres", "throat_pores", "throat_spheres", "hidden_spheres", "unit_pore",
                "unit_spheres", "throat_units"}
        bools = {"pore_internal", "pore_top", "pore_bottom", "pore_isolated"}
        for f in fields(self):
            if f.name == "metadata":
                continue
            v = getattr(self, f.name)
            if v is None:
                continue
            dtype = (np.int64 if f.name in ints else bool if f.name in bools
                     else np.int8 if f.name in ("pore_shift", "unit_shift") else np.float64)
            setattr(self, f.name, np.ascontiguousarray(v, dtype=dtype))
        m, t = self.n_pores, self.n_throats
        if self.pore_spheres.shape != (m, 4) or self.throat_pores.shape != (t, 2):
            raise NetworkError(f"pore_spheres {self.pore_spheres.shape} / throat_pores "
                               f"{self.throat_pores.shape}: expected (M, 4) / (T, 2)")
        for name in ("pore_volume", "pore_internal", "pore_top", "pore_bottom"):
            if getattr(self, name).shape != (m,):
                raise NetworkError(f"{name}: shape {getattr(self, name).shape}, expected ({m},)")
        if self.throat_radius.shape != (t,):
            raise NetworkError(f"throat_radius: shape {self.throat_radius.shape}, expected ({t},)")
        if t and (self.throat_pores.min() < 0 or self.throat_pores.max() >= m):
            raise NetworkError("throat_pores: unit index out of range")
        if np.any(self.pore_top & self.pore_bottom):
            raise NetworkError("a unit is both top and bottom reservoir")
        if np.any(self.pore_internal & (self.pore_top | self.pore_bottom)):
            raise NetworkError("a reservoir unit is marked internal")
        if self.unit_pore is not None and self.unit_pore.size and (
                self.unit_pore.min() < 0 or self.unit_pore.max() >= m
                or np.bincount(self.unit_pore, minlength=m).min() == 0):
            raise NetworkError("unit_pore: every pore needs at least one unit and every unit "
                               f"one pore in [0, {m})")

    @property
    def n_pores(self) -> int:
        """M, the number of pore units."""
        return int(self.pore_volume.shape[0])

    @property
    def n_throats(self) -> int:
        """T, the number of throats."""
        return int(self.throat_radius.shape[0])

    @property
    def merged(self) -> bool:
        """Whether the pores are merged groups of units (`unit_pore` is set)."""
        return self.unit_pore is not None

    def pore_units(self) -> tuple[np.ndarray, np.ndarray]:
        """Members of each pore as CSR (indptr (M+1,), units): the units of pore p are
        ``units[indptr[p]:indptr[p + 1]]`` (ascending). A unit network: each pore its own unit."""
        m = self.n_pores
        if self.unit_pore is None:
            return np.arange(m + 1, dtype=np.int64), np.arange(m, dtype=np.int64)
        units = np.argsort(self.unit_pore, kind="stable").astype(np.int64)
        indptr = np.zeros(m + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.unit_pore, minlength=m), out=indptr[1:])
        return indptr, units

    def require(self, name: str) -> np.ndarray:
        """The optional array `name`, or a NetworkError naming the build option."""
        v = getattr(self, name)
        if v is None:
            raise NetworkError(f"network has no {name}: build it with "
                               f"build_network(..., {name}=True)")
        return v

    # ------------------------------------------------------------------- exports
    def to_openpnm(self):
        """OpenPNM Network (optional dependency openpnm); see export.to_openpnm."""
        from .export import to_openpnm

        return to_openpnm(self)

    def to_vtk(self, path: str | os.PathLike, packing) -> Path:
        """Legacy VTK unstructured grid of the units (needs the packing it was built from)."""
        from .export import to_vtk

        return to_vtk(self, path, packing)

    # ---------------------------------------------------------------------- npz
    def save(self, path: str | os.PathLike) -> Path:
        """Save as .npz (array names as the attributes; metadata as JSON text)."""
        import json

        from .._atomic import _default, write_npz

        arrays = {f.name: getattr(self, f.name) for f in fields(self)
                  if f.name != "metadata" and getattr(self, f.name) is not None}
        arrays["metadata_json"] = np.array(json.dumps(self.metadata, default=_default))
        return write_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> PoreNetwork:
        """Load a network saved by `save` (NetworkError if the file is not one)."""
        import json

        with np.load(path, allow_pickle=False) as z:
            names = {f.name for f in fields(cls)}
            kw = {k: z[k] for k in z.files if k in names}
            missing = [k for k in ARRAYS_REQUIRED if k not in kw]
            if missing:
                raise NetworkError(f"{path}: not a granpore network (missing {missing})")
            meta = json.loads(str(z["metadata_json"])) if "metadata_json" in z.files else {}
        return cls(**kw, metadata=meta)
