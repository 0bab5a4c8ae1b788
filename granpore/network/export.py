"""Exports of a PoreNetwork: OpenPNM network (optional dependency) and a legacy VTK file.

VTK: an unstructured grid (ASCII legacy format, readable by ParaView and meshio) with one cell
per pore unit: a tetrahedron (VTK_TETRA) for ordinary units, a wedge (VTK_WEDGE) for prisms
on a wall, a hexahedron (VTK_HEXAHEDRON) for edge and corner wall units. Cell data: volume,
inscribed radius, roles, isolation. Vertex coordinates come from the packing (wrapped, as the
network was built) plus each vertex's image shift; wall vertices are projected onto the wall.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._atomic import atomic_path
from .core import NetworkError


def throat_image_shift(network) -> np.ndarray:
    """(T, 3) int: the periodic translation (in box lengths) from the frame of a throat's
    first unit to that of its second (0 for a throat inside the box). Two adjacent units lie
    within a tetrahedron's size of each other, so a centre-to-centre step longer than half
    the box along a periodic axis is a crossing of that axis' boundary. The z-periodic column
    is cut at the bottom face (no throat links the two reservoirs), so z never crosses."""
    c = network.require("pore_centre")
    meta = network.metadata
    if "box_lower" not in meta or "periodic" not in meta:
        raise NetworkError("throat_image_shift: network metadata lacks box_lower/box_upper/"
                           "periodic (a network saved by an old granpore): rebuild it")
    lengths = np.asarray(meta["box_upper"], float) - np.asarray(meta["box_lower"], float)
    periodic = np.asarray(meta["periodic"], bool).copy()
    periodic[2] = False
    a, b = network.throat_pores[:, 0], network.throat_pores[:, 1]
    d = c[b] - c[a]
    shift = np.zeros(d.shape, np.int64)
    k = np.flatnonzero(periodic)
    shift[:, k] = -np.rint(d[:, k] / lengths[k]).astype(np.int64)
    return shift


def to_openpnm(network):
    """OpenPNM Network with what OpenPNM's own algorithms (e.g. ``Drainage`` and its
    ``pc_curve``) read: pore.coords (unit centres), throat.conns (upper triangular: first
    unit < second), pore.volume, throat.volume (0: in the pore-unit model every void volume
    belongs to a unit, a throat is a facet), pore/throat diameters (2 r_i, 2 r_ij),
    throat.area, throat.msp_radius (if built), labels pore.top / pore.bottom /
    pore.internal / pore.isolated and throat.periodic (the throats that cross a periodic
    boundary of the box; throat.image_shift (T, 3) gives the translation in box lengths from
    the first unit's frame to the second's). A merged network exports its pores (coords: the
    volume-weighted centre of each pore's units) and pore.n_units; parallel throats between
    two pores stay separate throats. Units: SI."""
    try:
        import openpnm as op
    except ImportError as exc:  # pragma: no cover - optional dependency
        raise NetworkError("to_openpnm: the optional dependency 'openpnm' is not installed "
                           "(pip install openpnm)") from exc
    if network.pore_centre is None:
        raise NetworkError("to_openpnm: network has no pore_centre")
    conns = np.asarray(network.throat_pores, np.int64)
    swap = conns[:, 0] > conns[:, 1]
    shift = throat_image_shift(network)
    shift[swap] *= -1                      # the translation is now from the new first unit
    conns = np.where(swap[:, None], conns[:, ::-1], conns)
    pn = op.network.Network(coords=network.pore_centre, conns=conns)
    pn["pore.volume"] = network.pore_volume
    pn["throat.volume"] = np.zeros(network.n_throats)
    if network.pore_radius is not None:
        pn["pore.diameter"] = 2.0 * network.pore_radius
    pn["throat.diameter"] = 2.0 * network.throat_radius
    if network.throat_radius_msp is not None:
        pn["throat.msp_radius"] = network.throat_radius_msp
    if network.throat_area is not None:
        pn["throat.area"] = network.throat_area
    for name in ("top", "bottom", "internal", "isolated"):
        v = getattr(network, f"pore_{name}")
        if v is not None:
            pn[f"pore.{name}"] = np.asarray(v, bool)
    if network.unit_pore is not None:
        pn["pore.n_units"] = np.bincount(network.unit_pore, minlength=network.n_pores)
    pn["throat.periodic"] = np.any(shift != 0, axis=1)
    pn["throat.image_shift"] = shift
    return pn


def unit_cells(network, packing):
    """Points (P,3) and cells (list of (vtk type, (K, n) point indices)) of the units (of a
    merged network: of its unit network's units, `unit_spheres` / `unit_shift`)."""
    pk = packing.wrapped()
    ids = network.pore_spheres if network.unit_spheres is None else network.unit_spheres
    shift = network.pore_shift if network.unit_spheres is None else network.unit_shift
    sh = shift if shift is not None else np.zeros(ids.shape + (3,), np.int8)
    if ids.size and ids.max() >= pk.n:
        raise NetworkError(f"packing: {pk.n} spheres, but the network uses sphere id "
                           f"{int(ids.max())}: not the packing it was built from")
    nwall = (ids < 0).sum(1)
    pts_all, cells = [], []
    base = 0

    def vpos(col, rows):
        i = ids[rows, col]
        return pk.positions[np.maximum(i, 0)] + sh[rows, col] * pk.lengths

    def proj(p, wcode):
        q = p.copy()
        axis = wcode // 2
        val = np.where(wcode % 2 == 1, pk.upper[axis], pk.lower[axis])
        q[np.arange(len(q)), axis] = val
        return q

    for kind, vtk_type in ((0, 10), (1, 13), (2, 12), (3, 12)):
        rows = np.flatnonzero(nwall == kind)
        if rows.size == 0:
            continue
        if kind == 0:
            pts = np.stack([vpos(k, rows) for k in range(4)], 1)
        elif kind == 1:
            w = -1 - ids[rows, 3]
            p = [vpos(k, rows) for k in range(3)]
            pts = np.stack(p + [proj(q, w) for q in p], 1)
        elif kind == 2:
            w1, w2 = -1 - ids[rows, 2], -1 - ids[rows, 3]
            a, b = vpos(0, rows), vpos(1, rows)
            # hexahedron: bottom quad (a, pi1 a, pi12 a, pi2 a), top the same for b
            pts = np.stack([a, proj(a, w1), proj(proj(a, w1), w2), proj(a, w2),
                            b, proj(b, w1), proj(proj(b, w1), w2), proj(b, w2)], 1)
        else:
            w1, w2, w3 = (-1 - ids[rows, k] for k in (1, 2, 3))
            a = vpos(0, rows)
            p1, p2 = proj(a, w1), proj(a, w2)
            p12 = proj(p1, w2)
            pts = np.stack([a, p1, p12, p2, proj(a, w3), proj(p1, w3), proj(p12, w3),
                            proj(p2, w3)], 1)
        n = pts.shape[1]
        pts_all.append(pts.reshape(-1, 3))
        cells.append((vtk_type, rows, base + np.arange(rows.size * n).reshape(rows.size, n)))
        base += rows.size * n
    return np.concatenate(pts_all) if pts_all else np.zeros((0, 3)), cells


def to_vtk(network, path: str | os.PathLike, packing) -> Path:
    """Write the units as a legacy ASCII VTK unstructured grid (atomic write). A merged
    network writes one cell per unit with its pore's data and the cell data ``pore`` (the pore
    id of the unit), so a filter on ``pore`` shows each merged pore."""
    path = Path(path)
    pts, cells = unit_cells(network, packing)
    order = np.concatenate([c[1] for c in cells]) if cells else np.zeros(0, int)
    if network.unit_pore is not None:      # unit rows -> their pore's row
        order = network.unit_pore[order]
    ncell = len(order)
    size = sum(c[2].shape[0] * (c[2].shape[1] + 1) for c in cells)
    data = {"volume": network.pore_volume, "internal": network.pore_internal.astype(int),
            "top": network.pore_top.astype(int), "bottom": network.pore_bottom.astype(int)}
    if network.pore_radius is not None:
        data["pore_radius"] = network.pore_radius
    if network.pore_isolated is not None:
        data["isolated"] = network.pore_isolated.astype(int)
    if network.unit_pore is not None:
        data["pore"] = np.arange(network.n_pores)
    with atomic_path(path) as tmp, open(tmp, "w") as fh:
        fh.write("# vtk DataFile Version 3.0\ngranpore pore units\nASCII\n"
                 "DATASET UNSTRUCTURED_GRID\n")
        fh.write(f"POINTS {len(pts)} double\n")
        np.savetxt(fh, pts, fmt="%.17g")
        fh.write(f"CELLS {ncell} {size}\n")
        for _, _, conn in cells:
            np.savetxt(fh, np.column_stack([np.full(len(conn), conn.shape[1]), conn]),
                       fmt="%d")
        fh.write(f"CELL_TYPES {ncell}\n")
        for t, rows, _ in cells:
            np.savetxt(fh, np.full(len(rows), t), fmt="%d")
        fh.write(f"CELL_DATA {ncell}\n")
        for name, v in data.items():
            fh.write(f"SCALARS {name} double 1\nLOOKUP_TABLE default\n")
            np.savetxt(fh, np.asarray(v, float)[order], fmt="%.17g")
    return path
