"""The OpenPNM and VTK exports (granpore.network.export, PoreNetwork.to_openpnm / to_vtk):
fields carried over, cells that tile the box, OpenPNM's own Drainage on the export against
granpore's step protocol, periodic throats marked."""

import numpy as np
import pytest

from granpore.network import build_network
from granpore.network.testing import lattice_packing


def test_openpnm_export():
    p = lattice_packing("bcc", 2, jitter=0.05, seed=1)
    net = build_network(p)
    pn = net.to_openpnm()
    assert pn.Np == net.n_pores and pn.Nt == net.n_throats
    np.testing.assert_allclose(pn["pore.volume"], net.pore_volume)
    np.testing.assert_allclose(pn["throat.diameter"], 2 * net.throat_radius)
    assert pn["pore.top"].sum() == net.pore_top.sum()


@pytest.mark.parametrize("periodic", [(True, True, True), (False, False, False)])
def test_vtk_export(tmp_path, periodic):
    p = lattice_packing("bcc", 2, jitter=0.05, seed=1, periodic=periodic)
    net = build_network(p)
    path = net.to_vtk(tmp_path / "units.vtk", p)
    text = path.read_text().splitlines()
    i = next(k for k, ln in enumerate(text) if ln.startswith("CELLS"))
    assert int(text[i].split()[1]) == net.n_pores
    from granpore.network.export import unit_cells

    pts, cells = unit_cells(net, p)
    tets = [c for c in cells if c[0] == 10][0]
    x = pts[tets[2]]
    vol = np.abs(np.einsum("mi,mi->m", x[:, 1] - x[:, 0], np.cross(x[:, 2] - x[:, 0],
                                                                   x[:, 3] - x[:, 0]))) / 6
    if all(periodic):                  # the tetrahedra tile the periodic box
        keep = ~net.pore_top[tets[1]]     # each cut unit once (its bottom copy)
        assert vol[keep].sum() == pytest.approx(p.volume, rel=1e-9)


def test_openpnm_drainage_runs_unpatched_and_matches_our_steps(caplog):
    """What a user of OpenPNM does with the export, nothing added: a phase with a surface
    tension and contact angle, Washburn entry pressures from throat.diameter, Drainage from
    the top units, pc_curve. Then, with the bottom reservoir closed to air as in granpore,
    their per-unit invasion pressures must equal our step protocol (paper preset: entry
    2 gamma / r_ij) wherever ours is not trapped (OpenPNM runs without trapping here)."""
    op = pytest.importorskip("openpnm")
    from granpore.invasion import drainage
    from granpore.network.testing import random_packing

    net = build_network(random_packing(300, porosity=0.40, seed=2))
    with caplog.at_level("WARNING"):
        pn = net.to_openpnm()
    assert not [r for r in caplog.records if "conns" in r.getMessage().lower()]
    conns = pn["throat.conns"]
    assert np.all(conns[:, 0] < conns[:, 1])                         # upper triangular
    gamma = 0.072
    air = op.phase.Phase(network=pn)
    air["pore.surface_tension"] = gamma
    air["pore.contact_angle"] = 180.0
    with np.errstate(divide="ignore"):
        air.add_model(propname="throat.entry_pressure",
                      model=op.models.physics.capillary_pressure.washburn)
    levels = np.geomspace(500.0, 2e4, 30)
    d = op.algorithms.Drainage(network=pn, phase=air)
    d.set_inlet_BC(pores=pn.pores("top"))
    d.run(levels)
    curve = d.pc_curve()
    snwp = np.asarray(curve.snwp)
    assert np.all(np.diff(snwp) >= 0) and 0 < snwp[-1] <= 1
    # physics check: granpore's bottom units are a water reservoir that air never crosses;
    # in OpenPNM they are ordinary pores, so close the throats into them (phase data only)
    # and compare again
    bottom = pn["pore.bottom"]
    entry = np.array(air["throat.entry_pressure"])
    entry[bottom[conns[:, 0]] | bottom[conns[:, 1]]] = np.inf
    air["throat.entry_pressure"] = entry
    d = op.algorithms.Drainage(network=pn, phase=air)
    d.set_inlet_BC(pores=pn.pores("top"))
    d.run(levels)
    ours = drainage(net, gamma=gamma, pc=levels)
    free = net.pore_internal & ~ours.trapped_water
    theirs = np.asarray(d["pore.invasion_pressure"])
    np.testing.assert_array_equal(np.nan_to_num(ours.pore_pc, nan=np.inf)[free], theirs[free])
    assert np.isfinite(theirs[free]).sum() > 100


@pytest.mark.parametrize("kind,periodic", [("bcc", (True, True, True)),
                                           ("sc", (True, False, False)),
                                           ("fcc", (False, False, False))])
def test_openpnm_periodic_throats_marked(kind, periodic):
    """throat.periodic marks exactly the throats whose two units are neighbours only through
    a periodic face: with image_shift applied every throat joins two units a tetrahedron
    apart; without it the marked ones are more than half a box apart, along a periodic axis
    only, and their facet lies within a tetrahedron of that face."""
    pytest.importorskip("openpnm")
    p = lattice_packing(kind, 3, spacing=1.02, jitter=0.03, seed=4, periodic=periodic)
    net = build_network(p)
    pn = net.to_openpnm()
    a, b = pn["throat.conns"].T
    shift, marked = pn["throat.image_shift"], pn["throat.periodic"]
    d = net.pore_centre[b] - net.pore_centre[a]
    L = p.lengths
    reach = 2 * (p.lengths / 3).max()            # a few cell edges: any tetrahedron is smaller
    assert np.all(np.linalg.norm(d + shift * L, axis=1) < reach)
    assert np.array_equal(marked, np.any(np.abs(d) > L / 2, axis=1))
    per = np.array(periodic)
    per[2] = False                               # the column is cut at the bottom face
    assert not np.any(shift[:, ~per])
    assert marked.sum() > 0 if per.any() else marked.sum() == 0
    tc = net.throat_centre
    for k in np.flatnonzero(per):
        on_k = shift[:, k] != 0
        face_dist = np.minimum(np.abs(tc[on_k, k] - p.lower[k]), np.abs(tc[on_k, k] - p.upper[k]))
        assert np.all(face_dist < reach)
