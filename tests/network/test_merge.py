"""Merged pores (granpore.network.merge): lattices checked by independent geometry, and the
invariances of the merge (impossible criterion, unit relabelling, translation, walls).

Lattice numbers (equal touching spheres of radius R = 1) are derived here from the lattice
alone: the inscribed circle of a face of three equal spheres is its circumradius minus R, the
inscribed sphere of a hole its distance to the nearest centres minus R, and the void of a
polyhedral hole its volume minus the solid angles of its vertex spheres.
"""

from __future__ import annotations

import numpy as np
import pytest

from granpore.invasion import run_processes
from granpore.network import PoreNetwork, build_network
from granpore.network.merge import MergeSpec, merge_pores
from granpore.network.testing import lattice_packing, random_packing


def circum(a, b, c):
    """Circumradius of a triangle with sides a, b, c."""
    s = (a + b + c) / 2
    area = np.sqrt(s * (s - a) * (s - b) * (s - c))
    return a * b * c / (4 * area)


# --- the issue's numbers, from the lattice geometry alone -------------------------------
BCC_A = 4 / np.sqrt(3)                         # cell edge, spheres touch along the diagonal
BCC_RI = BCC_A * np.sqrt(5) / 4 - 1            # tetrahedral site (1/2, 1/4, 0) a
BCC_RIJ = circum(2.0, 2.0, BCC_A) - 1          # face: two touching pairs and one cell edge
FCC_RTET = np.sqrt(1.5) - 1                    # regular tetrahedron of edge 2
FCC_ROCT = np.sqrt(2) - 1                      # regular octahedron of edge 2
FCC_RFACE = circum(2.0, 2.0, 2.0) - 1          # equilateral face of touching spheres
SC_RI = np.sqrt(3) - 1                         # cube centre
SC_IN = (circum(2 * np.sqrt(2), 2 * np.sqrt(2), 2 * np.sqrt(2)) - 1,   # faces inside a cube
         circum(2.0, 2 * np.sqrt(2), 2 * np.sqrt(3)) - 1)
SC_FACE = circum(2.0, 2.0, 2 * np.sqrt(2)) - 1  # a cube face's half


def test_lattice_ratios_of_the_issue():
    assert BCC_RIJ / BCC_RI == pytest.approx(0.772, abs=5e-4)
    # the issue rounds it to 0.689; it is 0.68834
    assert FCC_RFACE / FCC_RTET == pytest.approx(0.6883, abs=1e-4)
    assert SC_IN[0] / SC_RI == pytest.approx(0.865, abs=5e-4)
    assert SC_IN[1] / SC_RI == pytest.approx(1.0, abs=1e-12)
    # BCC neighbouring tetrahedral holes: 0.354 a apart, radius 0.126 a
    assert np.sqrt(2) / 4 == pytest.approx(0.354, abs=5e-4)
    assert BCC_RI / BCC_A == pytest.approx(0.126, abs=5e-4)


# --- lattice networks built by the real network build ------------------------------------
@pytest.fixture(scope="module")
def lattices():
    out = {}
    for kind, cells in (("sc", 4), ("fcc", 3), ("bcc", 3)):
        pk = lattice_packing(kind, cells=cells)
        out[kind] = (pk, build_network(pk, pore_radius=True, msp=True))
    return out


def test_network_radii_match_the_lattice(lattices):
    _, sc = lattices["sc"]
    _, fcc = lattices["fcc"]
    _, bcc = lattices["bcc"]
    np.testing.assert_allclose(np.unique(np.round(bcc.pore_radius, 9)), [BCC_RI], atol=1e-8)
    np.testing.assert_allclose(np.unique(np.round(bcc.throat_radius, 9)), [BCC_RIJ], atol=1e-8)
    np.testing.assert_allclose(np.unique(np.round(fcc.pore_radius, 9)),
                               sorted([FCC_RTET, FCC_ROCT]), atol=1e-8)
    np.testing.assert_allclose(np.unique(np.round(fcc.throat_radius, 9)),
                               sorted([FCC_RFACE, FCC_ROCT]), atol=1e-8)
    np.testing.assert_allclose(np.unique(np.round(sc.throat_radius, 9)),
                               sorted([SC_FACE, *SC_IN]), atol=1e-8)


def away_from_boundary(net, merged):
    """Internal pores none of whose neighbours is a reservoir or non-internal unit."""
    a, b = merged.throat_pores.T
    bad = ~merged.pore_internal
    touch = np.zeros(merged.n_pores, bool)
    np.logical_or.at(touch, a, bad[b])
    np.logical_or.at(touch, b, bad[a])
    return merged.pore_internal & ~touch


SC_VOID = 8.0 - 4 / 3 * np.pi                  # cube a = 2 minus 8 corner eighths
OCT_VOID = np.sqrt(2) / 3 * 8 - 6 * (4 * np.arcsin(1 / 3)) / 3   # vertex solid angle Omega/3
TET_VOID = 8 / (6 * np.sqrt(2)) - 4 * np.arccos(23 / 27) / 3


@pytest.mark.parametrize("crit", ["throat", "throat:0.78", "throat:0.864", "overlap",
                                  "overlap:0.5", "overlap:1.35"])
def test_sc_cubes_merge_into_one_pore(lattices, crit):
    pk, net = lattices["sc"]
    m = merge_pores(net, crit, packing=pk)
    inner = away_from_boundary(net, m)
    assert inner.sum() >= 16                    # two full layers of 4 x 4 cubes
    np.testing.assert_allclose(m.pore_volume[inner], SC_VOID, rtol=1e-9)
    # every internal pore is a whole cube (or the internal part of one cut by the column)
    per = np.bincount(m.unit_pore, minlength=m.n_pores)
    assert set(per[inner]) <= {5, 6}
    for p in np.flatnonzero(inner):
        nb = np.concatenate([m.throat_pores[m.throat_pores[:, 0] == p, 1],
                             m.throat_pores[m.throat_pores[:, 1] == p, 0]])
        assert np.unique(nb).size == 6          # the six face-neighbouring cubes
        # each shared square face: two triangles, kept as two parallel throats
        assert nb.size == 12
    assert m.pore_radius[inner] == pytest.approx(SC_RI, rel=1e-9)


def test_sc_splits_above_the_internal_face_ratio(lattices):
    """A cube split into five tetrahedra (a central regular one and four corners) has only
    0.865 faces inside: above that ratio it falls apart; one split into six around a body
    diagonal has only ratio-1 faces and stays whole."""
    pk, net = lattices["sc"]
    m = merge_pores(net, "throat:0.866")
    inner = away_from_boundary(net, m)
    per = np.bincount(m.unit_pore, minlength=m.n_pores)
    whole = inner & np.isclose(m.pore_volume, SC_VOID, rtol=1e-9)
    assert whole.any() and set(per[whole]) == {6}
    assert np.any(inner & (m.pore_volume < SC_VOID * (1 - 1e-6)))


@pytest.mark.parametrize("crit", ["throat", "throat:0.7", "overlap", "overlap:1.35"])
def test_fcc_octahedra_merge_tetrahedra_stay_single(lattices, crit):
    pk, net = lattices["fcc"]
    m = merge_pores(net, crit, packing=pk)
    inner = away_from_boundary(net, m)
    per = np.bincount(m.unit_pore, minlength=m.n_pores)
    oct_ = inner & (per == 4)
    tet = inner & (per == 1)
    assert oct_.sum() >= 8 and tet.sum() >= 16 and np.all(oct_ | tet | ~inner)
    np.testing.assert_allclose(m.pore_volume[oct_], OCT_VOID, rtol=1e-9)
    np.testing.assert_allclose(m.pore_volume[tet], TET_VOID, rtol=1e-9)
    np.testing.assert_allclose(m.pore_radius[oct_], FCC_ROCT, rtol=1e-9)
    assert m.metadata["merge"]["units_per_pore_max"] == 4


def test_fcc_tetrahedra_join_octahedra_below_0689(lattices):
    _, net = lattices["fcc"]
    m = merge_pores(net, "throat:0.68", max_units=10**6)
    inner = away_from_boundary(net, m)
    assert not inner.any() or np.all(np.bincount(m.unit_pore)[inner] > 4)


@pytest.mark.parametrize("crit,merged", [("throat", False), ("throat:0.78", False),
                                         ("throat:0.864", False), ("overlap", False),
                                         ("overlap:1.35", False), ("throat:0.77", True),
                                         ("overlap:1.45", True)])
def test_bcc_stays_unmerged(lattices, crit, merged):
    pk, net = lattices["bcc"]
    m = merge_pores(net, crit, packing=pk)
    assert (m.n_pores < net.n_pores) == merged
    if merged:                                  # a criterion past the lattice: capped
        assert m.metadata["merge"]["units_per_pore_max"] <= 20


# --- invariances on a random packing ------------------------------------------------------
@pytest.fixture(scope="module")
def rnd():
    pk = random_packing(500, porosity=0.38, seed=4)
    return pk, build_network(pk, pore_radius=True, msp=True)


def curves(net, protocol="event"):
    return run_processes(net, ["primary_drainage", "main_imbibition", "main_drainage"],
                         protocol=protocol, pc_steps=40)


def test_impossible_criterion_is_the_unit_network(rnd):
    _, net = rnd
    m = merge_pores(net, "throat:1e9")
    np.testing.assert_array_equal(m.unit_pore, np.arange(net.n_pores))
    for name in ("pore_spheres", "pore_volume", "pore_internal", "pore_top", "pore_bottom",
                 "throat_pores", "throat_spheres", "throat_radius", "pore_radius",
                 "throat_radius_msp", "pore_isolated", "pore_centre", "pore_shift"):
        np.testing.assert_array_equal(getattr(m, name), getattr(net, name), err_msg=name)
    for protocol in ("event", "steps"):
        a, b = curves(net, protocol), curves(m, protocol)
        for p in a:
            np.testing.assert_array_equal(a[p].saturation, b[p].saturation)
            np.testing.assert_array_equal(a[p].pc, b[p].pc)
    assert merge_pores(net, "none") is net


def test_merge_guards_and_conservation(rnd):
    _, net = rnd
    for crit in ("throat", "throat:0.7", "throat:0.5", "overlap"):
        m = merge_pores(net, crit, packing=rnd[0])
        md = m.metadata["merge"]
        per = np.bincount(m.unit_pore)
        assert per.max() <= 20 and md["units_per_pore_max"] == per.max()
        # reservoir units never merge; roles constant inside a pore
        res = net.pore_top | net.pore_bottom
        assert np.all(per[m.unit_pore[res]] == 1)
        for name in ("pore_internal", "pore_top", "pore_bottom", "pore_isolated"):
            np.testing.assert_array_equal(getattr(m, name)[m.unit_pore], getattr(net, name))
        # volume conservation, same saturation denominator
        assert m.pore_volume.sum() == pytest.approx(net.pore_volume.sum(), rel=1e-13)
        assert m.pore_volume[m.pore_internal].sum() == pytest.approx(
            net.pore_volume[net.pore_internal].sum(), rel=1e-13)
        share = m.pore_volume[m.pore_internal].max() / net.pore_volume[net.pore_internal].sum()
        assert md["largest_pore_share"] == pytest.approx(share, rel=1e-12)
        assert md["units_in_pores_at_cap"] == pytest.approx(per[per == 20].sum() / per.sum())
        # no throat inside a pore, every other throat kept
        assert not np.any(m.throat_pores[:, 0] == m.throat_pores[:, 1])
        inside = m.unit_pore[net.throat_pores[:, 0]] == m.unit_pore[net.throat_pores[:, 1]]
        assert m.n_throats == int((~inside).sum())
        # the pore's imbibition radius: its largest member's r_i
        big = np.zeros(m.n_pores)
        np.maximum.at(big, m.unit_pore, net.pore_radius)
        np.testing.assert_array_equal(m.pore_radius, big)
    loose = merge_pores(net, "throat:0.3", max_units=6)
    assert np.bincount(loose.unit_pore).max() <= 6
    assert loose.metadata["merge"]["refused_by_cap"] > 0


def test_merging_raises_imbibition_saturation(rnd):
    _, net = rnd
    s0 = curves(net)["main_imbibition"].saturation[-1]
    s1 = curves(merge_pores(net, "throat"))["main_imbibition"].saturation[-1]
    assert s1 >= s0


def partition(net, m, perm=None):
    """The pores as sets of original unit ids."""
    units = np.arange(net.n_pores) if perm is None else perm
    groups = {}
    for u, p in zip(units, m.unit_pore, strict=True):
        groups.setdefault(int(p), []).append(int(u))
    return sorted(tuple(sorted(g)) for g in groups.values())


def permuted(net: PoreNetwork, seed: int) -> tuple[PoreNetwork, np.ndarray]:
    """The same network with units in a random order (perm[new] = old) and throats shuffled."""
    rng = np.random.default_rng(seed)
    perm = rng.permutation(net.n_pores)
    inv = np.argsort(perm)
    tp = rng.permutation(net.n_throats)
    kw = {}
    for name in ("pore_spheres", "pore_volume", "pore_internal", "pore_top", "pore_bottom",
                 "pore_radius", "pore_isolated", "pore_centre", "pore_shift"):
        kw[name] = getattr(net, name)[perm]
    for name in ("throat_spheres", "throat_radius", "throat_radius_msp", "throat_centre",
                 "throat_area"):
        kw[name] = getattr(net, name)[tp]
    return PoreNetwork(throat_pores=inv[net.throat_pores[tp]][:, ::-1], **kw,
                       metadata=net.metadata), perm


@pytest.mark.parametrize("crit", ["throat", "overlap", "throat:0.7", "throat:0.3"])
def test_unit_order_does_not_matter(rnd, crit):
    pk, net = rnd
    m = merge_pores(net, crit, packing=pk)
    pn, perm = permuted(net, 7)
    mp = merge_pores(pn, crit, packing=pk)
    # joins go strongest first and the cap looks at sizes only, so without ties in the
    # scores the partition is the same even where the cap binds
    assert partition(net, m) == partition(pn, mp, perm)
    a, b = curves(m), curves(mp)
    for p in a:
        np.testing.assert_allclose(a[p].saturation, b[p].saturation, atol=1e-12)
        np.testing.assert_allclose(a[p].pc, b[p].pc, rtol=1e-12)


def test_translation_does_not_matter(rnd):
    """A periodic packing shifted in x and y (not z: z sets the column) gives the same pores:
    same units-per-pore histogram, same merged void, same curves."""
    from granpore.periodic import wrap

    pk, net = rnd
    pos = wrap(pk.positions + np.array([0.31, 0.17, 0.0]) * pk.lengths, pk.lower, pk.upper,
               pk.periodic)
    shifted = type(pk)(pos, pk.radii, pk.lower, pk.upper, pk.periodic, dict(pk.metadata))
    net2 = build_network(shifted, pore_radius=True, msp=True)
    assert net2.n_pores == net.n_pores
    for crit in ("throat", "overlap"):
        m1 = merge_pores(net, crit, packing=pk)
        m2 = merge_pores(net2, crit, packing=shifted)
        assert m1.metadata["merge"]["units_per_pore_hist"] == \
            m2.metadata["merge"]["units_per_pore_hist"]
        np.testing.assert_allclose(np.sort(m1.pore_volume), np.sort(m2.pore_volume),
                                   rtol=1e-9, atol=1e-9 * m1.pore_volume.max())
        a, b = curves(m1), curves(m2)
        for p in a:
            np.testing.assert_allclose(a[p].saturation[-1], b[p].saturation[-1], atol=1e-9)


def test_parallel_throats_all_equals_widest(rnd):
    _, net = rnd
    m_all = merge_pores(net, "throat", parallel="all")
    m_w = merge_pores(net, "throat", parallel="widest")
    assert m_w.n_throats < m_all.n_throats
    a, b = curves(m_all), curves(m_w)
    for p in a:
        np.testing.assert_array_equal(a[p].saturation, b[p].saturation)


def test_sphere_body_radius_and_spec_parsing(rnd):
    _, net = rnd
    m = merge_pores(net, "throat", body_radius="sphere")
    per = np.bincount(m.unit_pore)
    many = per > 1
    np.testing.assert_allclose(m.pore_radius[many],
                               (3 * m.pore_volume[many] / (4 * np.pi)) ** (1 / 3))
    curves(m)
    assert MergeSpec.parse("throat:0.9").label == "throat:0.9"
    assert MergeSpec.parse("overlap").constant == 1.0
    assert MergeSpec.parse(None).label == "none"
    for bad in ("thraot", "throat:x", "throat:-1", "none:2"):
        with pytest.raises(ValueError, match="merge"):
            MergeSpec.parse(bad)


@pytest.mark.parametrize("periodic", [(True, True, False), (False, False, False),
                                      (True, True, True)])
def test_walled_and_periodic_work(periodic, tmp_path):
    pk = lattice_packing("bcc", 3, radius=1.0, spacing=1.03, jitter=0.08, seed=2,
                         periodic=periodic)
    net = build_network(pk, pore_radius=True, msp=True)
    m = merge_pores(net, "throat:0.6")
    assert m.n_pores < net.n_pores
    wall = (net.pore_spheres < 0).any(1)
    # no pore mixes units with and without a wall vertex
    np.testing.assert_array_equal((m.pore_spheres < 0).any(1)[m.unit_pore], wall)
    c = curves(m)
    c_sw = run_processes(m, ["primary_drainage", "main_imbibition"], protocol="sweeps",
                         pc_steps=20)
    for cc in (c, c_sw):
        assert 0 <= cc["main_imbibition"].saturation[-1] <= 1
    m.save(tmp_path / "m.npz")
    back = PoreNetwork.load(tmp_path / "m.npz")
    np.testing.assert_array_equal(back.unit_pore, m.unit_pore)
    np.testing.assert_array_equal(back.unit_spheres, net.pore_spheres)
    assert back.metadata["merge"]["label"] == "throat:0.6"
    vtk = m.to_vtk(tmp_path / "m.vtk", pk).read_text()
    assert f"CELL_DATA {net.n_pores}\n" in vtk and "SCALARS pore double" in vtk
    ind, units = m.pore_units()
    np.testing.assert_array_equal(np.repeat(np.arange(m.n_pores), np.diff(ind)),
                                  m.unit_pore[units])


def test_openpnm_export_of_a_merged_network(rnd):
    pytest.importorskip("openpnm")
    _, net = rnd
    m = merge_pores(net, "throat")
    pn = m.to_openpnm()
    assert pn.Np == m.n_pores and pn.Nt == m.n_throats
    np.testing.assert_array_equal(pn["pore.n_units"], np.bincount(m.unit_pore))
    assert pn["pore.volume"].sum() == pytest.approx(net.pore_volume.sum(), rel=1e-13)


def test_inscribed_centres_touch_the_four_spheres_at_r_i(rnd):
    """The overlap criterion's centres: each lies r_i from all four vertex spheres."""
    from granpore.network.merge import inscribed_centres

    pk, net = rnd
    c = inscribed_centres(net, pk)
    ok = np.isfinite(c[:, 0])
    assert ok.mean() > 0.99
    w = pk.wrapped()
    x = w.positions[net.pore_spheres] + net.pore_shift * w.lengths
    gap = np.linalg.norm(x - c[:, None, :], axis=2) - w.radii[net.pore_spheres]
    np.testing.assert_allclose(gap[ok], np.repeat(net.pore_radius[ok, None], 4, 1),
                               rtol=1e-9, atol=1e-9 * net.pore_radius.mean())
