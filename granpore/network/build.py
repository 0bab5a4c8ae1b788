"""`build_network`: packing -> regular triangulation -> pore-unit network with exact geometry.

Void volume of a unit (m^3): its tetrahedron's volume minus the solid inside it, computed from
that tetrahedron alone (volumes.py): every ball meeting it (its 4 vertex balls and any other
ball or periodic image within reach, e.g. a large sphere reaching through several units)
by the exact ball ∩ tetrahedron of the signed cone decomposition, minus every overlapping
pair's lens ∩ tetrahedron (exact), plus the volume shared by three or more balls (a column
quadrature). Nothing is handed between units, so the units sum to the box volume minus the
solid, and each is right by itself (tests: per-unit Monte Carlo). Hidden spheres (empty power
cell) get no unit and are left out of the solid: every point of a hidden ball lies in another
ball. Rounding-level negative voids are set to 0 and counted (metadata['volume_info']);
where the overlaps are too large for the model (volume shared by three or more spheres above
volumes.TRIPLE_LIMIT of the void, or a unit clearly negative) build_network raises
NetworkError naming the cause instead of returning volumes that cannot be trusted.

Column: top face z = upper[2] is the air reservoir, bottom face z = lower[2] the water
reservoir. z-periodic packings are cut at z = lower[2]: every unit crossing that plane is
duplicated, one row at the bottom (pore_bottom) and one at the top (pore_top), and each throat
is attached to the copy it touches, so no unit links both reservoirs. The void of a cut unit is
split between its two rows in proportion to the tetrahedron volume on each side of the plane
(reservoir volumes do not enter the saturation). Walls: see walls.py.
Units: metres, m^2, m^3. Geometry per unit/throat runs in compiled kernels (_kernels.py), the
vectorised numpy forms in geometry.py are their cross-checked reference.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..packing.core import Packing, PackingError
from ..periodic import image_index
from . import geometry as geo
from . import volumes as vol
from ._kernels import face_gather
from .assembly import (
    base_metadata,
    centroid,
    check_saturation_region,
    face_pairs,
    final_roles,
    piece_voids,
    timed,
)
from .core import NetworkError, PoreNetwork
from .triangulation import Triangulation, regular_triangulation
from .walls import build_walled


# ---------------------------------------------------------------------------- cut
def _fraction_above(X: np.ndarray, z0: np.ndarray) -> np.ndarray:
    """Fraction of each tetrahedron's volume with z > z0 (exact, by decomposition)."""
    h = X[..., 2] - z0[:, None]
    V = np.abs(geo.tet_volume(X))
    out = np.where(h.min(1) >= 0, 1.0, 0.0)
    na = (h > 0).sum(1)
    order = np.argsort(-h, axis=1)
    Xs = np.take_along_axis(X, order[..., None], 1)
    hs = np.take_along_axis(h, order, 1)

    def cut(i, j):  # point on edge i-j at the plane
        s = hs[:, i] / (hs[:, i] - hs[:, j])
        return Xs[:, i] + s[:, None] * (Xs[:, j] - Xs[:, i])

    def vol(*pts):
        return np.abs(geo.tet_volume(np.stack(pts, 1)))

    with np.errstate(divide="ignore", invalid="ignore"):
        one = na == 1
        if np.any(one):
            a = Xs[:, 0]
            v1 = vol(a, cut(0, 1), cut(0, 2), cut(0, 3))
            out = np.where(one, v1 / V, out)
        three = na == 3
        if np.any(three):
            d = Xs[:, 3]
            v3 = vol(d, cut(3, 0), cut(3, 1), cut(3, 2))
            out = np.where(three, 1.0 - v3 / V, out)
        two = na == 2
        if np.any(two):
            a, b = Xs[:, 0], Xs[:, 1]
            pac, pad, pbc, pbd = cut(0, 2), cut(0, 3), cut(1, 2), cut(1, 3)
            v2 = vol(a, pac, pad, pbd) + vol(a, pac, pbc, pbd) + vol(a, b, pbc, pbd)
            out = np.where(two, v2 / V, out)
    return np.clip(np.nan_to_num(out, nan=0.5), 0.0, 1.0)


def _rows(tri: Triangulation, X: np.ndarray, zc: np.ndarray | None = None):
    """Rows (copies) of the units: unit index, z placement (box lengths), role
    (0 interior, 1 bottom reservoir, 2 top reservoir), volume fraction of the unit.
    zc: the units' centroid z (X[..., 2].mean(1)) where the caller has it."""
    M = len(X)
    pk = tri.packing
    if not pk.periodic[2]:
        return (np.arange(M), np.zeros(M, np.int64), np.zeros(M, np.int8), np.ones(M))
    lo, up = pk.lower[2], pk.upper[2]
    Lz = pk.lengths[2]
    # base placement: centroid inside [lo, up) (the orthocentre may lie outside its unit)
    zc = centroid(X[..., 2]) if zc is None else zc
    kz = -image_index(zc, lo, Lz)
    dz = kz * Lz
    Z = X[..., 2] + dz[:, None]                  # placed z of the vertices (M,4)
    zmin, zmax = Z.min(1), Z.max(1)

    def placed(sel):                             # the placed vertices of units sel only
        Xs = X[sel]
        Xs[..., 2] = Z[sel]
        return Xs

    clo = (zmin < lo) & (zmax > lo)
    chi = (zmin < up) & (zmax > up)
    if np.any(clo & chi):
        raise NetworkError("a pore unit spans the whole box height: the box is too small "
                           "along z for a column")
    frac_lo = np.ones(M)
    frac_hi = np.ones(M)
    if np.any(clo):
        s = np.flatnonzero(clo)
        frac_lo[s] = _fraction_above(placed(s), np.full(len(s), lo))
    if np.any(chi):
        s = np.flatnonzero(chi)
        frac_hi[s] = _fraction_above(placed(s), np.full(len(s), up))
    unit = [np.arange(M)]
    m = [kz.copy()]
    role = [np.where(clo, 1, np.where(chi, 2, 0)).astype(np.int8)]
    frac = [np.where(clo, frac_lo, np.where(chi, 1.0 - frac_hi, 1.0))]
    s = np.flatnonzero(clo)
    unit.append(s)
    m.append(kz[s] + 1)
    role.append(np.full(len(s), 2, np.int8))
    frac.append(1.0 - frac_lo[s])
    s = np.flatnonzero(chi)
    unit.append(s)
    m.append(kz[s] - 1)
    role.append(np.full(len(s), 1, np.int8))
    frac.append(frac_hi[s])
    return (np.concatenate(unit), np.concatenate(m), np.concatenate(role),
            np.concatenate(frac))


def _row_throats(row_unit, row_m, A, B, tz, M):
    """Attach each unit-level throat to the pair of rows that touch: mA == tz + mB."""
    slots = np.full((M, 2), -1, np.int64)
    # vectorised slot filling: first occurrence -> slot 0, second -> slot 1
    order = np.argsort(row_unit, kind="stable")
    u = row_unit[order]
    isfirst = np.concatenate([[True], u[1:] != u[:-1]])
    slots[u[isfirst], 0] = order[isfirst]
    slots[u[~isfirst], 1] = order[~isfirst]
    outA, outB, outT = [], [], []
    for i in range(2):
        for j in range(2):
            ra = slots[A, i]
            rb = slots[B, j]
            ok = (ra >= 0) & (rb >= 0)
            ok &= np.where(ok, row_m[np.maximum(ra, 0)] == tz + row_m[np.maximum(rb, 0)],
                           False)
            idx = np.flatnonzero(ok)
            outA.append(ra[idx])
            outB.append(rb[idx])
            outT.append(idx)
    return np.concatenate(outA), np.concatenate(outB), np.concatenate(outT)


def _flag_cut_plane_faces(tri, X, row_unit, row_m, role, A, B, dropped):
    """Faces lying exactly on the cut plane (attached to no pair of rows): flag both sides
    as reservoir units (bottom or top by the nearer face), in place."""
    pk = tri.packing
    lo, up = pk.lower[2], pk.upper[2]
    slots_first = np.full(len(X), -1)
    slots_first[row_unit[::-1]] = np.arange(len(row_unit))[::-1]
    for side_unit in (A[dropped], B[dropped]):
        rows_ = slots_first[side_unit]
        zc = X[side_unit].mean(1)[:, 2] + row_m[rows_] * pk.lengths[2]
        role[rows_] = np.where(np.abs(zc - lo) < np.abs(zc - up), 1, 2)


def _column_rows(tri: Triangulation, X: np.ndarray, G: np.ndarray, th: _Throats):
    """The z cut: rows of the units (unit, z placement, role, volume fraction), the row
    throats (tA, tB, index into th) in (tA, tB) order, and the number of faces on the plane."""
    row_unit, row_m, role, frac = _rows(tri, X, G[:, 2])
    tA, tB, tidx = _row_throats(row_unit, row_m, th.A, th.B, th.shift[:, 2].astype(np.int64),
                                len(X))
    attached = np.zeros(len(th.A), bool)
    attached[tidx] = True
    dropped = np.flatnonzero(~attached)
    role = role.copy()
    if len(dropped):
        _flag_cut_plane_faces(tri, X, row_unit, row_m, role, th.A, th.B, dropped)
    ordr = np.lexsort((tB, tA))
    return row_unit, row_m, role, frac, tA[ordr], tB[ordr], tidx[ordr], len(dropped)


def assemble(tri: Triangulation, *, pore_radius: bool, msp: bool, saturation_region: str,
             times: dict[str, float], t_all: float,
             receding_angle_deg: float = 0.0) -> PoreNetwork:
    """The network of a periodic triangulation: volumes, throats, pore radii, the z cut and
    the roles, each stage timed into `times` (t_all: perf_counter at the start)."""
    pk = tri.packing
    with timed(times, "volumes"):
        X = tri.vertices()
        G = centroid(X)                             # (M,3) centroids, == X.mean(1)
        R = pk.radii[tri.tets]
        void, vinfo = unit_void_volumes(tri, X, R, centroids=G)
    with timed(times, "throats"):
        th = _unit_throats(tri, X, msp, receding_angle_deg)
    with timed(times, "pore_radius"):
        rpore, pinfo = geo.pore_radii(X, R) if pore_radius else (None, {})
    with timed(times, "flags"):
        row_unit, row_m, role, frac, tA, tB, tidx, n_cut = _column_rows(tri, X, G, th)
        pore_spheres = tri.tets[row_unit]
        pore_volume = void[row_unit] * frac
        bottom, top = role == 1, role == 2
        rad = th.radius[tidx]
        internal, isolated = final_roles(~(bottom | top), pore_spheres, pk.n, saturation_region,
                                         tA, tB, rad > 0, bottom | top)
        ez = np.array([0.0, 0.0, pk.lengths[2]])
        centre = G[row_unit] + row_m[:, None] * ez
        tcen = th.centre[tidx] + row_m[tA][:, None] * ez
    meta = base_metadata(tri, times, t_all, porosity_network=float(pore_volume.sum()) / pk.volume,
                         saturation_region=saturation_region, volume_info=vinfo)
    meta.update({
        "n_units": int(len(row_unit)),
        "n_tetrahedra": int(len(X)),
        "n_throats": int(len(tA)),
        "n_boundary_units": int((bottom | top).sum()),
        "n_bottom_units": int(bottom.sum()),
        "n_top_units": int(top.sum()),
        "n_internal_units": int(internal.sum()),
        "n_isolated_units": int(isolated.sum()),
        "n_zero_volume_units": int(np.sum(pore_volume <= 0)),
        "n_closed_throats": int(np.sum(rad <= 0)),
        "n_faces_on_cut_plane": int(n_cut),
        "throat_fallbacks": th.fallback,
        "pore_radius_outside_unit": pinfo.get("outside"),
        "pore_radius_none": pinfo.get("none"),
    })
    return PoreNetwork(
        pore_spheres=pore_spheres, pore_volume=pore_volume, pore_internal=internal,
        pore_top=top, pore_bottom=bottom, throat_pores=np.column_stack([tA, tB]),
        throat_spheres=th.spheres[tidx], throat_radius=rad,
        pore_radius=rpore[row_unit] if rpore is not None else None,
        throat_radius_msp=th.msp[tidx] if th.msp is not None else None,
        pore_isolated=isolated, pore_centre=centre, throat_centre=tcen,
        throat_area=th.area[tidx], metadata=meta,
        pore_shift=(tri.shifts[row_unit] + np.array([0, 0, 1], np.int8)
                    * row_m[:, None, None].astype(np.int8)),
        hidden_spheres=tri.hidden.copy())


# --------------------------------------------------------------------------- build
def build_network(packing: Packing, *, pore_radius: bool = True, msp: bool = False,
                  saturation_region: str = "internal",
                  receding_angle_deg: float = 0.0) -> PoreNetwork:
    """Pore-unit network of a sphere packing (Sweijen et al. 2016, section 2.2).

    Regular (weighted Delaunay) triangulation of the sphere centres (weights r^2), one pore
    unit per tetrahedron, one throat per face shared by two units; on walled axes wall units
    fill the space between the tetrahedra and the walls (`walls.py`). The column's top face
    z = upper is the air reservoir, the bottom face z = lower the water reservoir.

    Parameters
    ----------
    packing : Packing
        Spheres in their box [m]; periodic axes wrap, bounded axes have flat walls.
    pore_radius : bool, default True
        Compute the inscribed-sphere radius r_i of every unit [m] (imbibition's pore-body
        criterion needs it; primary drainage does not).
    msp : bool, default False
        Also compute the MS-P (Mayer-Stowe-Princen) meniscus radius of every throat [m].
    saturation_region : {'internal', 'layer'}
        'internal' counts every non-reservoir unit in the saturation; 'layer' also leaves
        out units sharing a sphere with a boundary unit (the paper's stricter choice).
    receding_angle_deg : float, default 0
        Receding contact angle theta_r [degrees, 0 <= theta_r < 90] of the MS-P radii (used
        only with msp=True): the MS-P balance A_nw = R (L_nw + cos(theta_r) L_ns)
        (`geometry.msp_radius`). Recorded as metadata["msp_receding_angle_deg"] when not 0;
        an MS-P drainage at another angle is refused (`invasion.contact_angle`).

    Returns
    -------
    PoreNetwork
        Plain arrays (see its docstring for every field, shape and unit); metadata holds
        counts, porosities (network, nominal, void), the volume model's info and the
        timings of each stage [s].

    Raises
    ------
    NetworkError
        Bad arguments, a triangulation that cannot be made consistent, a box too small for a
        column, or overlaps too large for the volume model (the message says what to change).

    References
    ----------
    Sweijen, Nikooee, Hassanizadeh & Chareyre (2016), Transport in Porous Media 113:207-226;
    Chareyre, Cortis, Catalano & Barthelemy (2012), Transport in Porous Media 94:595-615 (the
    regular triangulation of a sphere packing as pore units).
    """
    if not isinstance(packing, Packing):
        raise NetworkError(f"packing: expected a Packing, got {type(packing).__name__}")
    check_saturation_region(saturation_region)
    theta = _msp_angle(receding_angle_deg)
    if not all(packing.periodic):
        net = build_walled(packing, pore_radius=pore_radius, msp=msp,
                           saturation_region=saturation_region, receding_angle_deg=theta)
    else:
        t_all = time.perf_counter()
        times: dict[str, float] = {}
        with timed(times, "triangulation"):
            tri = regular_triangulation(packing)
        net = assemble(tri, pore_radius=pore_radius, msp=msp,
                       saturation_region=saturation_region, times=times, t_all=t_all,
                       receding_angle_deg=theta)
    if msp and theta != 0:                  # absent: 0 (zero-angle networks unchanged)
        net.metadata["msp_receding_angle_deg"] = theta
    return net


def _msp_angle(value) -> float:
    """A receding angle [degrees] in [0, 90), or NetworkError naming it."""
    from ..invasion.contact_angle import check_angle

    try:
        return check_angle("receding_angle_deg", value)
    except ValueError as exc:
        raise NetworkError(str(exc)) from None


def unit_void_volumes(tri: Triangulation, X: np.ndarray, R: np.ndarray, check: bool = True,
                      centroids: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """Void volume [m^3] of every unit of the triangulation, exact per unit (volumes.py):
    tetrahedron volume minus the balls and pair lenses inside it plus the multiple-overlap
    correction. X (M,4,3) the units' vertices [m], R (M,4) their radii [m]. check=False
    skips the trust checks (NetworkError) and returns the raw voids (possibly negative where
    the overlaps are too large for the model)."""
    M = len(X)
    void, vt, corr, info = piece_voids(tri.packing, tri.hidden, X, tri.tets, tri.shifts, R,
                                       np.arange(M), M, centroids)
    if not check:
        return void, info
    return vol.check_void(void, vt, corr, info), info


@dataclass
class _Throats:
    """Unit-level throats of the periodic triangulation (before the z cut)."""

    A: np.ndarray           # (T,) unit on one side
    face: np.ndarray        # (T,) its face (omitted vertex)
    B: np.ndarray           # (T,) unit on the other side
    shift: np.ndarray       # (T,3) frame translation A -> B [box lengths]
    spheres: np.ndarray     # (T,3) sphere ids
    radius: np.ndarray      # (T,) inscribed circle r_ij [m]
    area: np.ndarray        # (T,) void area [m^2]
    centre: np.ndarray      # (T,3) centroid of the face in A's frame [m]
    msp: np.ndarray | None  # (T,) MS-P radius [m]
    fallback: int           # throats solved by the fallback path


def _unit_throats(tri: Triangulation, X: np.ndarray, msp: bool,
                  receding_angle_deg: float = 0.0) -> _Throats:
    A, fA, B, tsh = face_pairs(tri.neighbours, tri.nshift)
    # (T,3) sphere ids, (T,3,3) vertices, (T,3) radii, (T,3) centroids in one compiled pass
    tsph, tx, tr, tcen = face_gather(tri.tets, X, tri.packing.radii, A, fA)
    rij, tarea, nfb = geo.throat_geometry(tx, tr)
    rmsp = None
    if msp:
        p2, _ = geo.to_plane(tx)
        rmsp = geo.msp_radius(p2, tr, rij, contact_angle_deg=receding_angle_deg)
    return _Throats(A, fA, B, tsh, tsph, rij, tarea, tcen, rmsp, nfb)


def network_summary(network: PoreNetwork, packing: Packing | None = None) -> dict:
    """Short summary for the CLI: counts, hidden spheres, porosity network vs packing."""
    md = network.metadata
    out = {
        "units": network.n_pores,
        "throats": network.n_throats,
        "internal_units": int(network.pore_internal.sum()),
        "top_units": int(network.pore_top.sum()),
        "bottom_units": int(network.pore_bottom.sum()),
        "isolated_units": int(network.pore_isolated.sum()) if network.pore_isolated is not None
        else None,
        "closed_throats": int(np.sum(network.throat_radius <= 0)),
        "hidden_spheres": md.get("hidden_spheres"),
        "porosity_network": md.get("porosity_network"),
        "porosity_nominal": md.get("porosity_nominal"),
        "porosity_void": md.get("porosity_void"),
        "build_time_s": md.get("timings", {}).get("total"),
    }
    if packing is not None:
        try:
            out["porosity_nominal"] = packing.nominal_porosity
            out["porosity_void"] = packing.void_porosity()
        except PackingError:
            pass
    return out
