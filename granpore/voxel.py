"""Voxel pore morphology on a granpore packing: an independent reference for the network.

The packing is voxelised (cubic voxels, ``resolution`` voxels per number-mean sphere
diameter) and PoreSpy's morphological drainage and imbibition (Hilpert & Miller 2001;
PoreSpy 3, Gostick et al. 2019) run on the void image, with trapping of the defending phase.
It is a Haines-only method with the curvature 2/r everywhere: a voxel turns to air when a
ball of radius r, whose centre is reachable from the air inlet through centres at least r from
the solid, covers it; Pc = 2 gamma / r with r in metres. Nothing of the network (throats,
units, conventions) enters it, so it checks the non-cooperative network model from outside.

Boundaries, as granpore's walled networks define them (``granpore.network.walls``):

* Lateral (x, y) walls are solid: one solid voxel layer beyond each lateral face, and spheres
  that cross a lateral wall are clipped to the box. Lateral walls are no-flow.
* The z faces are the reservoirs, open (the distance transform sees no solid beyond them, as
  a reservoir holds no grains): drainage takes air in at the top face and lets water out at the
  bottom face; imbibition takes water in at the bottom face and lets air out at the top face.
  Defending phase not linked to its outlet face is trapped (6-connected voxels; `conn`).

Saturation: the water fraction of the void voxels of a *region*. `network_region` gives the
region that granpore's curves use on a walled network: the voxels inside its internal units
(the tetrahedra of sphere centres; the wall units next to the reservoir and lateral walls are
left out), so the two curves count the same void. Without a region every void voxel of the box
counts.

Main imbibition starts from the end state of the drainage: the water trapped at the end of
drainage is PoreSpy's residual wetting phase. The drainage ends where every reachable voxel is
air (the ball of one voxel), as granpore's drainage ends at Pc -> infinity with only trapped
water left. Pc levels: one grid (`pc_levels`: geometric in the resolved range, the same at
every resolution, down to the ball of one voxel) serves both processes; the curves are the
saturation after each level.

References
----------
Hilpert M, Miller CT (2001) Pore-morphology-based simulation of drainage in totally wetting
porous media. Adv Water Resour 24:243-255.
Gostick JT et al. (2019) PoreSpy: a Python toolkit for quantitative analysis of porous media
images. J Open Source Softw 4(37):1296.

PoreSpy is an optional dependency: ``pip install "granpore[voxel]"``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._numba import njit
from .errors import GranporeError
from .invasion.curve import CurveEnds
from .packing.core import Packing

__all__ = ["GAMMA_WATER", "VoxelCurve", "VoxelImage", "network_region", "pc_at_saturation",
           "voxel_curves", "voxel_drainage", "voxel_imbibition", "voxelize"]

GAMMA_WATER = 0.072   # N/m, surface tension of water (granpore's default)


class VoxelError(GranporeError, ValueError):
    """Invalid input to the voxel reference (names the field, the value and what is allowed)."""


# ----------------------------------------------------------------------- image
@dataclass(eq=False)
class VoxelImage:
    """Void image of a packing.

    Attributes
    ----------
    void : ndarray of bool, (nx, ny, nz)
        True where the voxel centre lies in no sphere; axis 2 is z (index 0 the bottom face).
        The first and last layers along x and y are the solid lateral walls.
    voxel_size : float
        Edge of a cubic voxel [m].
    origin : ndarray, (3,)
        Centre of voxel (0, 0, 0) [m] (a wall voxel on x and y).
    resolution : float
        Voxels per number-mean sphere diameter.
    region : ndarray of bool or None
        Voxels whose void counts in the saturation (None: every void voxel).
    """

    void: np.ndarray
    voxel_size: float
    origin: np.ndarray
    resolution: float
    region: np.ndarray | None = None

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(int(s) for s in self.void.shape)

    def counted(self) -> np.ndarray:
        """Void voxels that count in the saturation (bool image)."""
        return self.void if self.region is None else self.void & self.region

    def porosity(self) -> float:
        """Void fraction of the box (wall layers excluded) [-]."""
        return float(self.void[1:-1, 1:-1].mean())

    def centres(self, axis: int) -> np.ndarray:
        """Voxel-centre coordinates along one axis [m]."""
        return self.origin[axis] + self.voxel_size * np.arange(self.void.shape[axis])


@njit(cache=True)
def _paint_spheres(solid, x0, h, pos, rad):
    nx, ny, nz = solid.shape
    for s in range(pos.shape[0]):
        c0, c1, c2, r = pos[s, 0], pos[s, 1], pos[s, 2], rad[s]
        i0 = max(int(np.ceil((c0 - r - x0[0]) / h)), 0)
        i1 = min(int(np.floor((c0 + r - x0[0]) / h)), nx - 1)
        j0 = max(int(np.ceil((c1 - r - x0[1]) / h)), 0)
        j1 = min(int(np.floor((c1 + r - x0[1]) / h)), ny - 1)
        k0 = max(int(np.ceil((c2 - r - x0[2]) / h)), 0)
        k1 = min(int(np.floor((c2 + r - x0[2]) / h)), nz - 1)
        r2 = r * r
        for i in range(i0, i1 + 1):
            dx = x0[0] + i * h - c0
            for j in range(j0, j1 + 1):
                dy = x0[1] + j * h - c1
                dxy = dx * dx + dy * dy
                if dxy > r2:
                    continue
                for k in range(k0, k1 + 1):
                    dz = x0[2] + k * h - c2
                    if dxy + dz * dz <= r2:
                        solid[i, j, k] = True


def voxelize(packing: Packing, resolution: float, *, diameter: float | None = None
             ) -> VoxelImage:
    """Void image of a walled packing at `resolution` voxels per mean sphere diameter.

    Parameters
    ----------
    packing : Packing
        Walled on every axis (``periodic == (False, False, False)``): the box faces are the
        natural image boundary.
    resolution : float
        Voxels per number-mean sphere diameter (or per `diameter`), > 1.
    diameter : float, optional
        Length the resolution refers to [m] (default: the mean of 2 r).

    Returns
    -------
    VoxelImage
        Cubic voxels of edge h = diameter / resolution; n_a = round(L_a / h) voxels on each
        axis, centred on the box (the image edge lies within h/2 of each face), plus one solid
        layer beyond each lateral (x, y) face. A voxel is solid when its centre lies in a
        sphere; spheres crossing a face are clipped by it.
    """
    if any(packing.periodic):
        raise VoxelError(f"packing.periodic: {list(packing.periodic)}, allowed: a walled box "
                         "[False, False, False] (PoreSpy has no periodic connectivity)")
    try:
        res = float(resolution)
    except (TypeError, ValueError):
        raise VoxelError(f"resolution: {resolution!r}, allowed a number > 1 "
                         "(voxels per mean diameter)") from None
    if not (np.isfinite(res) and res > 1):
        raise VoxelError(f"resolution: {resolution!r}, allowed a number > 1 "
                         "(voxels per mean diameter)")
    d = float(2.0 * packing.radii.mean()) if diameter is None else float(diameter)
    if not (np.isfinite(d) and d > 0):
        raise VoxelError(f"diameter: {diameter!r}, allowed a length > 0 [m]")
    h = d / res
    L = packing.upper - packing.lower
    n = np.maximum(np.rint(L / h).astype(np.int64), 1)
    n_vox = int(np.prod(n + np.array([2, 2, 0])))
    if n_vox > 2_000_000_000:
        raise VoxelError(f"resolution: {res} gives {n_vox} voxels, allowed at most 2e9")
    x0 = packing.lower + 0.5 * (L - n * h) + 0.5 * h       # first in-box voxel centre
    x0 = x0 - np.array([h, h, 0.0])                          # lateral wall layers
    solid = np.zeros((n[0] + 2, n[1] + 2, n[2]), dtype=np.bool_)
    _paint_spheres(solid, np.ascontiguousarray(x0), h, packing.positions, packing.radii)
    solid[[0, -1], :, :] = True
    solid[:, [0, -1], :] = True
    return VoxelImage(~solid, h, x0, res)


@njit(cache=True)
def _paint_tetrahedra(label, x0, h, verts):
    nx, ny, nz = label.shape
    eps = 1e-12
    for t in range(verts.shape[0]):
        a = verts[t, 0]
        m = np.empty((3, 3))
        for c in range(3):
            for r in range(3):
                m[r, c] = verts[t, c + 1, r] - a[r]
        det = np.linalg.det(m)
        if abs(det) <= 0.0:
            continue
        inv = np.linalg.inv(m)
        lo = np.empty(3, np.int64)
        hi = np.empty(3, np.int64)
        dims = (nx, ny, nz)
        for ax in range(3):
            vmin = min(verts[t, 0, ax], verts[t, 1, ax], verts[t, 2, ax], verts[t, 3, ax])
            vmax = max(verts[t, 0, ax], verts[t, 1, ax], verts[t, 2, ax], verts[t, 3, ax])
            lo[ax] = max(int(np.ceil((vmin - x0[ax]) / h)), 0)
            hi[ax] = min(int(np.floor((vmax - x0[ax]) / h)), dims[ax] - 1)
        for i in range(lo[0], hi[0] + 1):
            px = x0[0] + i * h - a[0]
            for j in range(lo[1], hi[1] + 1):
                py = x0[1] + j * h - a[1]
                for k in range(lo[2], hi[2] + 1):
                    pz = x0[2] + k * h - a[2]
                    b1 = inv[0, 0] * px + inv[0, 1] * py + inv[0, 2] * pz
                    b2 = inv[1, 0] * px + inv[1, 1] * py + inv[1, 2] * pz
                    b3 = inv[2, 0] * px + inv[2, 1] * py + inv[2, 2] * pz
                    if (b1 >= -eps and b2 >= -eps and b3 >= -eps and b1 + b2 + b3 <= 1 + eps
                            and label[i, j, k] < 0):
                        label[i, j, k] = t


def network_region(image: VoxelImage, network, packing: Packing, labels: bool = False
                   ) -> np.ndarray:
    """Voxels inside the internal units of a walled granpore network (bool image).

    Parameters
    ----------
    image : VoxelImage
        From `voxelize` of the same packing.
    network : PoreNetwork
        A walled network of `packing` (``granpore.build_network``); its internal units are
        tetrahedra of sphere centres (``pore_spheres`` all >= 0).
    packing : Packing
        The packing the network was built on.
    labels : bool
        Return the unit of each voxel instead of the mask.

    Returns
    -------
    ndarray of bool, or of int64 with `labels`
        True for voxels whose centre lies in an internal unit: the void granpore's saturation
        counts (the wall units next to the reservoir and lateral walls are left out). With
        `labels`: the index of that unit in the network (-1: none; a voxel centre on a face
        shared by two units goes to the first).
    """
    internal = np.asarray(network.pore_internal, bool)
    ids = np.asarray(network.pore_spheres)[internal]
    if np.any(ids < 0):
        raise VoxelError("network: an internal unit has a wall vertex; allowed: a walled "
                         "network whose internal units are tetrahedra of sphere centres")
    if int(ids.max()) >= packing.n:
        raise VoxelError(f"network: sphere id {int(ids.max())} for a packing of {packing.n} "
                         "spheres; allowed: the network of this packing")
    verts = np.ascontiguousarray(packing.positions[ids], dtype=np.float64)
    lab = np.full(image.shape, -1, dtype=np.int32)
    _paint_tetrahedra(lab, np.ascontiguousarray(image.origin), image.voxel_size, verts)
    lab[[0, -1], :, :] = -1
    lab[:, [0, -1], :] = -1
    if not labels:
        return lab >= 0
    units = np.flatnonzero(internal)
    return np.where(lab >= 0, units[np.maximum(lab, 0)], -1)


# ----------------------------------------------------------------------- curves
@dataclass(eq=False)
class VoxelCurve(CurveEnds):
    """One morphological process on a voxel image, in the form of granpore's `Curve`.

    Attributes
    ----------
    process : str
        "primary_drainage" or "main_imbibition".
    pc, saturation : ndarray
        Applied Pc levels [Pa] in process order and the water saturation after each [-].
    direction : str
        "drainage" or "imbibition".
    s_initial : float
        Saturation before the first level.
    gamma : float
        Surface tension [N/m].
    resolution, voxel_size : float
        Voxels per mean diameter, and the voxel edge [m].
    water : ndarray of bool
        Final water voxels (the void image's shape).
    trapped : ndarray of bool
        Final trapped defending-phase voxels (water in drainage, air in imbibition).
    stats : dict
        Voxel counts and wall time [s].
    saturation_box : ndarray
        The same curve over every void voxel of the box (reservoir and wall layers included).
    """

    process: str
    pc: np.ndarray
    saturation: np.ndarray
    direction: str
    s_initial: float
    gamma: float
    resolution: float
    voxel_size: float
    water: np.ndarray
    trapped: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    saturation_box: np.ndarray | None = None


def _porespy():
    try:
        import porespy
    except ImportError:
        raise ImportError("the voxel reference needs PoreSpy: pip install "
                          "'granpore[voxel]' (porespy>=3)") from None
    porespy.settings.tqdm["disable"] = True
    porespy.settings.ncores = 1
    return porespy


def distance_transform(image: VoxelImage) -> np.ndarray:
    """Distance of each void voxel centre to the nearest solid voxel centre [m]; the z faces
    open (the reservoirs), the lateral walls solid. Needs the `edt` package (PoreSpy's)."""
    return _dt(image) * image.voxel_size


def _dt(image: VoxelImage) -> np.ndarray:
    """Distance of each void voxel to the nearest solid voxel [voxels]; the z faces open."""
    import edt

    return edt.edt(image.void, black_border=False, parallel=1).astype(np.float64)


def pc_levels(image: VoxelImage, gamma: float = GAMMA_WATER, ratio: float = 1.05,
              dt: np.ndarray | None = None) -> np.ndarray:
    """The Pc grid [Pa] of both processes.

    Resolved balls (radius >= 3 voxels): the geometric levels 2 gamma / d x ratio^k
    (d = resolution x voxel size, the mean diameter; integer k), from just below the largest
    ball's Pc; so every resolution shares the same levels there. Then one level per distinct
    distance-transform value below 3 voxels (sqrt of 8, 6, 5, 4, 3, 2, 1), the last at
    1.05 x 2 gamma / h: every reachable voxel is air at the end of drainage.
    """
    q = float(ratio)
    if not (np.isfinite(q) and q > 1.0):
        raise VoxelError(f"ratio: {ratio!r}, allowed a number > 1 (Pc step ratio)")
    dt = _dt(image) if dt is None else dt
    h = image.voxel_size
    anchor = 2.0 * gamma / (image.resolution * h)
    lo = 2.0 * gamma / (float(dt.max()) * h)
    hi = 2.0 * gamma / (3.0 * h)
    k0 = int(np.floor(np.log(lo / anchor) / np.log(q)))
    k1 = int(np.floor(np.log(hi / anchor) / np.log(q)))
    resolved = anchor * q ** np.arange(k0, k1 + 1, dtype=float)
    small = 2.0 * gamma / (np.sqrt(np.array([8.0, 6, 5, 4, 3, 2])) * h)
    return np.concatenate([resolved, small[small > resolved[-1]], [2.1 * gamma / h]])


def _faces(image: VoxelImage):
    void = image.void
    bottom = np.zeros_like(void)
    top = np.zeros_like(void)
    bottom[:, :, 0] = void[:, :, 0]
    top[:, :, -1] = void[:, :, -1]
    return bottom, top


def _check_conn(conn) -> str:
    if conn not in ("min", "max"):
        raise VoxelError(f"conn: {conn!r}, allowed 'min' (6 neighbours) or 'max' (26)")
    return conn


def _check_gamma(gamma) -> float:
    g = float(gamma)
    if not (np.isfinite(g) and g > 0):
        raise VoxelError(f"gamma: {gamma!r}, allowed a surface tension > 0 [N/m]")
    return g


def voxel_drainage(image: VoxelImage, gamma: float = GAMMA_WATER, ratio: float = 1.05,
                   conn: str = "min") -> VoxelCurve:
    """Primary drainage by pore morphology with trapping of water (PoreSpy ``drainage``).

    Parameters
    ----------
    image : VoxelImage
        Void image (`voxelize`), with the saturation region set or not.
    gamma : float
        Surface tension [N/m]; Pc = 2 gamma / r, r the ball radius [m].
    ratio : float
        Pc step ratio of the grid (`pc_levels`).
    conn : {"min", "max"}
        Voxel connectivity of the phases: 6 (faces, default) or 26 neighbours.

    Returns
    -------
    VoxelCurve
        Air enters at the top face, water leaves at the bottom face; S over the region.
    """
    import time

    gamma = _check_gamma(gamma)
    conn = _check_conn(conn)
    ps = _porespy()
    t = time.perf_counter()
    dt = _dt(image)
    levels = pc_levels(image, gamma, ratio, dt)
    with np.errstate(divide="ignore"):
        pc = 2.0 * gamma / (dt * image.voxel_size)
    bottom, top = _faces(image)
    r = ps.simulations.drainage(im=image.void, pc=pc, dt=dt, inlets=top, outlets=bottom,
                                steps=levels, conn=conn)
    sat = _drained(r.im_pc, image.counted(), levels)
    sat_box = _drained(r.im_pc, image.void, levels)
    n = int(image.counted().sum())
    water = image.void & ~np.isfinite(r.im_pc)
    trapped = np.asarray(r.im_trapped, bool) & image.void
    return VoxelCurve("primary_drainage", levels, sat, "drainage", 1.0, gamma,
                      image.resolution, image.voxel_size, water, trapped,
                      {"n_counted_voxels": int(n), "n_void_voxels": int(image.void.sum()),
                       "wall_s": time.perf_counter() - t}, sat_box)


def _drained(im_pc, counted, levels):
    """Water saturation of the `counted` voxels after each drainage level."""
    vals = np.sort(im_pc[counted])              # Pc at which each voxel drained (inf: never)
    return 1.0 - np.searchsorted(vals, levels, side="right") / vals.size


def _filled(im_pc, counted, levels):
    """Water saturation of the `counted` voxels after each imbibition level."""
    vals = np.sort(im_pc[counted])              # Pc at which each voxel filled (-inf: never)
    return (vals.size - np.searchsorted(vals, levels, side="left")) / vals.size


def voxel_imbibition(image: VoxelImage, initial: VoxelCurve | np.ndarray | None = None,
                     gamma: float = GAMMA_WATER, ratio: float = 1.05, conn: str = "min"
                     ) -> VoxelCurve:
    """Imbibition by pore morphology with trapping of air (PoreSpy ``imbibition``).

    Parameters
    ----------
    image : VoxelImage
        Void image (`voxelize`).
    initial : VoxelCurve or ndarray of bool, optional
        Water in place at the start: a drainage curve (its final water, i.e. main imbibition)
        or a water mask; None: dry (primary imbibition).
    gamma : float
        Surface tension [N/m].
    ratio : float
        Pc step ratio (`pc_levels`; the same grid as `voxel_drainage`).
    conn : {"min", "max"}
        Voxel connectivity of the phases: 6 (faces, default) or 26 neighbours.

    Returns
    -------
    VoxelCurve
        Water enters at the bottom face, air leaves at the top face; S over the region.
    """
    import time

    gamma = _check_gamma(gamma)
    conn = _check_conn(conn)
    ps = _porespy()
    t = time.perf_counter()
    if isinstance(initial, VoxelCurve):
        residual = initial.water & image.void
        process = "main_imbibition"
    elif initial is None:
        residual = None
        process = "primary_imbibition"
    else:
        residual = np.asarray(initial, bool)
        if residual.shape != image.shape:
            raise VoxelError(f"initial: shape {residual.shape}, allowed the image shape "
                             f"{image.shape}")
        residual = residual & image.void
        process = "main_imbibition" if residual.any() else "primary_imbibition"
    if residual is not None and not residual.any():
        residual = None
    dt = _dt(image)
    levels = pc_levels(image, gamma, ratio, dt)
    with np.errstate(divide="ignore"):
        pc = 2.0 * gamma / (dt * image.voxel_size)
    bottom, top = _faces(image)
    if residual is not None:
        bottom = bottom & ~residual
        top = top & ~residual
    r = ps.simulations.imbibition(im=image.void, pc=pc, dt=dt, inlets=bottom, outlets=top,
                                  residual=residual, steps=levels, conn=conn)
    counted = image.counted()
    n = int(counted.sum())
    lv = levels[::-1]
    sat = _filled(r.im_pc, counted, lv)
    sat_box = _filled(r.im_pc, image.void, lv)
    s0 = float((residual & counted).sum()) / n if residual is not None else 0.0
    water = image.void & (r.im_pc > -np.inf)
    trapped = np.asarray(r.im_trapped, bool) & image.void if r.im_trapped is not None \
        else np.zeros(image.shape, bool)
    return VoxelCurve(process, lv, sat, "imbibition", s0, gamma, image.resolution,
                      image.voxel_size, water, trapped,
                      {"n_counted_voxels": n, "n_void_voxels": int(image.void.sum()),
                       "wall_s": time.perf_counter() - t}, sat_box)


def voxel_curves(packing: Packing, resolution: float, network=None,
                 gamma: float = GAMMA_WATER, ratio: float = 1.05, conn: str = "min"
                 ) -> tuple[VoxelCurve, VoxelCurve, VoxelImage]:
    """Primary drainage and main imbibition of a walled packing on its voxel image.

    Parameters
    ----------
    packing : Packing
        Walled on every axis.
    resolution : float
        Voxels per mean sphere diameter.
    network : PoreNetwork, optional
        Walled network of `packing`: saturation over its internal units (`network_region`),
        as granpore's curves count it; None: over every void voxel of the box.
    gamma : float
        Surface tension [N/m].
    ratio : float
        Pc step ratio of the grid.
    conn : {"min", "max"}
        Voxel connectivity: 6 (default) or 26 neighbours.

    Returns
    -------
    (drainage, imbibition, image)
    """
    image = voxelize(packing, resolution)
    if network is not None:
        image.region = network_region(image, network, packing)
    dr = voxel_drainage(image, gamma, ratio, conn)
    im = voxel_imbibition(image, dr, gamma, ratio, conn)
    return dr, im, image


# ----------------------------------------------------------------------- read-outs
def pc_at_saturation(pc, saturation, target: float, direction: str,
                     s_initial: float | None = None) -> float:
    """Pc [Pa] at which a curve first reaches `target` saturation.

    Drainage: the lowest Pc with S <= target; imbibition: the highest Pc with S >= target
    (a step read, the same for event curves and voxel curves). NaN if never reached.
    """
    pc = np.asarray(pc, float)
    s = np.asarray(saturation, float)
    if direction not in ("drainage", "imbibition"):
        raise VoxelError(f"direction: {direction!r}, allowed 'drainage' or 'imbibition'")
    hit = s <= target if direction == "drainage" else s >= target
    if s_initial is not None and (s_initial <= target if direction == "drainage"
                                  else s_initial >= target):
        return float("nan")
    idx = np.flatnonzero(hit)
    return float(pc[idx[0]]) if idx.size else float("nan")


def entry_pc(pc, saturation, s_initial: float = 1.0, tol: float = 1e-9) -> float:
    """Drainage entry Pc [Pa]: the first level (event) at which S falls below its start."""
    s = np.asarray(saturation, float)
    idx = np.flatnonzero(s < s_initial - tol)
    return float(np.asarray(pc, float)[idx[0]]) if idx.size else float("nan")


__all__ += ["VoxelError", "distance_transform", "entry_pc", "pc_levels"]
