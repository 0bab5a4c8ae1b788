"""Pore-unit network: lattices with known answers, conservation, invariances, the column cut."""

import numpy as np
import pytest

from granpore.network import NetworkError, PoreNetwork, build_network, geometry, network_summary
from granpore.network import reference as ref
from granpore.network.build import unit_void_volumes
from granpore.network.reference import void_fraction_mc as monte_carlo_void_porosity
from granpore.network.testing import lattice_packing, random_packing
from granpore.network.triangulation import regular_triangulation
from granpore.packing.core import Packing


@pytest.fixture(scope="module")
def rand():
    return random_packing(1200, 0.38, mean_radius=1e-4, seed=5, sweeps=60)


@pytest.fixture(scope="module")
def rand_net(rand):
    return build_network(rand, msp=True)


def test_bcc_analytic_radii_and_porosity():
    p = lattice_packing("bcc", 3, radius=1.0)
    net = build_network(p)
    np.testing.assert_allclose(net.pore_radius, np.sqrt(5 / 3) - 1, atol=1e-12)
    np.testing.assert_allclose(net.throat_radius, np.sqrt(3 / 2) - 1, atol=1e-12)
    assert net.metadata["porosity_network"] == pytest.approx(1 - np.pi * np.sqrt(3) / 8,
                                                             abs=1e-12)
    # 6 Delaunay tetrahedra per lattice point, all congruent
    assert net.metadata["n_tetrahedra"] == 6 * p.n
    assert net.metadata["hidden_spheres"] == 0


@pytest.mark.parametrize("kind,phi", [("sc", 1 - np.pi / 6),
                                      ("fcc", 1 - np.pi / (3 * np.sqrt(2)))])
def test_degenerate_lattices(kind, phi):
    p = lattice_packing(kind, 3, radius=1.0)
    net = build_network(p)
    md = net.metadata
    assert md["porosity_network"] == pytest.approx(phi, abs=1e-12)
    assert np.all(net.pore_volume >= 0) and np.all(np.isfinite(net.pore_volume))
    assert np.all(np.isfinite(net.pore_radius)) and np.all(np.isfinite(net.throat_radius))
    if kind == "sc":   # every unit lies in a cube whose inscribed sphere is sqrt(3) - 1
        np.testing.assert_allclose(net.pore_radius, np.sqrt(3) - 1, atol=1e-9)
    else:              # octahedral holes sqrt(2) - 1, tetrahedral holes sqrt(6)/2 - 1
        assert set(np.round(net.pore_radius, 9)) == {round(np.sqrt(2) - 1, 9),
                                                     round(np.sqrt(6) / 2 - 1, 9)}
    # ties do not depend on the input order
    perm = np.random.default_rng(1).permutation(p.n)
    q = Packing(p.positions[perm], p.radii[perm], p.lower, p.upper, p.periodic)
    net2 = build_network(q)
    np.testing.assert_array_equal(perm[net2.pore_spheres], net.pore_spheres)
    np.testing.assert_array_equal(net2.throat_pores, net.throat_pores)
    np.testing.assert_allclose(net2.pore_volume, net.pore_volume, rtol=1e-12, atol=0)


def test_euler_characteristic_and_regularity(rand):
    tri = regular_triangulation(rand)
    assert ref.check_regular(tri) == 0
    T = len(tri.tets)
    V = len(np.unique(tri.tets))
    edges = []
    for k in range(4):
        for l in range(k + 1, 4):
            a, b = tri.tets[:, k], tri.tets[:, l]
            ds = tri.shifts[:, l].astype(int) - tri.shifts[:, k]
            swap = a > b
            lo_, hi_ = np.where(swap, b, a), np.where(swap, a, b)
            ds = np.where(swap[:, None], -ds, ds)
            edges.append(np.column_stack([lo_, hi_, ds]))
    E = len(np.unique(np.concatenate(edges), axis=0))
    F = 2 * T                                     # every face shared by exactly two units
    assert np.all(tri.neighbours >= 0)
    assert V - E + F - T == 0                     # 3-torus
    vol = np.abs(np.einsum("mi,mi->m", tri.vertices()[:, 1] - tri.vertices()[:, 0], np.cross(
        tri.vertices()[:, 2] - tri.vertices()[:, 0], tri.vertices()[:, 3] - tri.vertices()[:, 0])))
    assert vol.sum() / 6 == pytest.approx(rand.volume, rel=1e-10)


def test_volumes_add_up(rand, rand_net):
    md = rand_net.metadata
    assert np.all(rand_net.pore_volume >= 0)
    # 'tetrahedron minus sectors plus edge lenses' sums to the pair-corrected void exactly
    assert md["porosity_network"] == pytest.approx(rand.void_porosity(), rel=1e-9)
    mc, se = monte_carlo_void_porosity(rand, 2_000_000, seed=3)
    assert md["porosity_network"] == pytest.approx(mc, rel=0.005, abs=4 * se)


def test_per_unit_volume_vs_monte_carlo(rand):
    tri = regular_triangulation(rand)
    pk = tri.packing
    X = tri.vertices()
    void, _ = unit_void_volumes(tri, X, pk.radii[tri.tets])
    shifts = np.array([[i, j, k] for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)])
    allpos = (pk.positions[None] + shifts[:, None, :] * pk.lengths).reshape(-1, 3)
    allr = np.tile(pk.radii, 27)
    rng = np.random.default_rng(0)
    # a random sample plus the units whose spheres poke through a face (the hard cases)
    _, excess, _ = geometry.ball_tet_parts(X, pk.radii[tri.tets])
    hard = np.flatnonzero(excess.max(1) > 0)
    sample = np.concatenate([rng.choice(len(X), 15, replace=False), hard[:10]])
    z = []
    for m in sample:
        c = X[m].mean(0)
        near = np.linalg.norm(allpos - c, axis=1) < np.abs(X[m] - c).max() + 2 * allr.max()
        v, s = ref.void_volume_mc(X[m], allpos[near], allr[near], 60_000, seed=int(m))
        z.append((void[m] - v) / max(s, 1e-3 * abs(v)))
    assert np.max(np.abs(z)) < 5


def test_column_cut(rand_net):
    net = rand_net
    assert net.pore_top.sum() == net.pore_bottom.sum() > 0
    assert not np.any(net.pore_top & net.pore_bottom)
    # no throat joins a top unit and a bottom unit
    t, b = net.pore_top, net.pore_bottom
    a, c = net.throat_pores.T
    assert not np.any((t[a] & b[c]) | (b[a] & t[c]))
    # every cut unit appears twice (same spheres), once per reservoir
    key = lambda m: set(map(tuple, np.sort(net.pore_spheres[m], 1).tolist()))  # noqa: E731
    assert key(t) == key(b)
    # top units are at the top face, bottom units at the bottom face
    lo, up = net.metadata["box_lower"][2], net.metadata["box_upper"][2]
    assert np.all(np.abs(net.pore_centre[t, 2] - up) < np.abs(net.pore_centre[t, 2] - lo))
    # internal units are connected to both reservoirs through internal paths only
    assert net.pore_internal.sum() == net.n_pores - t.sum() - b.sum()
    assert not np.any(net.pore_isolated)


def test_layer_region_is_stricter(rand):
    a = build_network(rand, pore_radius=False)
    b = build_network(rand, pore_radius=False, saturation_region="layer")
    assert b.pore_internal.sum() < a.pore_internal.sum()
    assert not np.any(b.pore_internal & ~a.pore_internal)
    assert a.pore_radius is None and a.throat_radius_msp is None
    with pytest.raises(NetworkError, match="saturation_region"):
        build_network(rand, saturation_region="all")


def test_msp_radius_filled(rand_net):
    net = rand_net
    open_ = net.throat_radius > 0
    assert np.all(net.throat_radius_msp[open_] > 0)
    assert np.all(net.throat_radius_msp <= net.throat_radius + 1e-18)


def test_invariances(rand, rand_net):
    base = rand_net
    # translation of everything (box included): same network
    t = np.array([3.3e-3, -1.7e-3, 5e-4])
    moved = Packing(rand.positions + t, rand.radii, rand.lower + t, rand.upper + t)
    nm = build_network(moved)
    np.testing.assert_array_equal(nm.pore_spheres, base.pore_spheres)
    np.testing.assert_allclose(nm.pore_volume, base.pore_volume, rtol=1e-7, atol=1e-22)
    np.testing.assert_allclose(nm.throat_radius, base.throat_radius, rtol=1e-7, atol=1e-15)
    # uniform scaling: radii scale linearly, volumes cubically
    ns = build_network(rand.scaled(7.0))
    np.testing.assert_array_equal(ns.pore_spheres, base.pore_spheres)
    np.testing.assert_allclose(ns.pore_radius, 7 * base.pore_radius, rtol=1e-8)
    np.testing.assert_allclose(ns.pore_volume, 343 * base.pore_volume, rtol=1e-7, atol=1e-22)
    # rotation by 90 degrees about z (maps the box onto itself): same multiset of units
    L = rand.lengths
    p = rand.positions
    rot = Packing(np.column_stack([L[1] - p[:, 1], p[:, 0], p[:, 2]]), rand.radii,
                  rand.lower, rand.upper)
    nr = build_network(rot)
    assert nr.n_pores == base.n_pores and nr.n_throats == base.n_throats
    np.testing.assert_allclose(np.sort(nr.pore_volume), np.sort(base.pore_volume), rtol=1e-7)
    np.testing.assert_allclose(np.sort(nr.pore_radius), np.sort(base.pore_radius), rtol=1e-7)
    # relabelling
    perm = np.random.default_rng(2).permutation(rand.n)
    nl = build_network(Packing(rand.positions[perm], rand.radii[perm], rand.lower,
                               rand.upper))
    np.testing.assert_array_equal(perm[nl.pore_spheres], base.pore_spheres)
    np.testing.assert_allclose(nl.pore_volume, base.pore_volume, rtol=1e-12)


def test_hidden_spheres_counted_and_subtracted():
    """A small sphere at the middle of two overlapping ones has an empty power cell. A hidden
    ball always lies inside the union of the others, so the void must not change; the pair
    approximation of the packing (which adds its two lenses back) would overestimate it."""
    p = lattice_packing("bcc", 3, radius=1.0, spacing=0.92, jitter=0.01, seed=4)
    from granpore.packing.contacts import contacts

    c = contacts(p)
    pick = np.random.default_rng(0).choice(len(c), 6, replace=False)
    d = p.positions[c.j[pick]] - p.positions[c.i[pick]]
    d -= p.lengths * np.round(d / p.lengths)
    mid = p.lower + np.mod(p.positions[c.i[pick]] + d / 2 - p.lower, p.lengths)
    q = Packing(np.vstack([p.positions, mid]), np.concatenate([p.radii, np.full(6, 0.3)]),
                p.lower, p.upper)
    net = build_network(q)
    base = build_network(p)
    md = net.metadata
    assert md["hidden_spheres"] == 6
    np.testing.assert_array_equal(np.sort(net.hidden_spheres), np.arange(p.n, p.n + 6))
    mc, se = monte_carlo_void_porosity(q, 300_000, seed=1)
    assert md["porosity_network"] == pytest.approx(mc, abs=4 * se + 1e-3)
    assert md["porosity_network"] == pytest.approx(base.metadata["porosity_network"],
                                                   rel=1e-9)
    # the packing's pair approximation adds both lenses of each hidden ball back (more than
    # its volume): it overestimates the void, the network does not
    assert q.void_porosity() > md["porosity_network"] + 1e-4


def test_save_load_roundtrip(tmp_path, rand_net):
    path = rand_net.save(tmp_path / "network.npz")
    back = PoreNetwork.load(path)
    for name in ("pore_spheres", "pore_volume", "throat_pores", "throat_radius", "pore_radius",
                 "pore_shift", "pore_internal"):
        np.testing.assert_array_equal(getattr(back, name), getattr(rand_net, name))
    s = network_summary(back)
    assert s["units"] == rand_net.n_pores and s["hidden_spheres"] == 0


def test_bad_input():
    with pytest.raises(NetworkError, match="packing"):
        build_network("not a packing")
    p = lattice_packing("bcc", 1)
    with pytest.raises(NetworkError, match="too small|at least"):
        build_network(Packing(p.positions[:3], p.radii[:3], p.lower, p.upper))


@pytest.mark.parametrize("kind", ["sc", "fcc"])
def test_cut_with_centres_on_the_cut_plane(kind):
    """Lattice planes exactly at z = lower: faces lying on the cut plane are dropped and both
    sides become reservoir units; still no top-bottom link and the void adds up."""
    a = {"sc": 2.0, "fcc": 2 * np.sqrt(2)}[kind]
    p0 = lattice_packing(kind, 3)
    p = Packing(p0.positions - 0.25 * a, p0.radii, p0.lower, p0.upper).wrapped()
    assert np.any(p.positions[:, 2] == p.lower[2])
    net = build_network(p)
    t, b = net.pore_top, net.pore_bottom
    A, B = net.throat_pores.T
    assert not np.any((t[A] & b[B]) | (b[A] & t[B]))
    assert net.metadata["n_faces_on_cut_plane"] > 0
    phi = {"sc": 1 - np.pi / 6, "fcc": 1 - np.pi / (3 * np.sqrt(2))}[kind]
    assert net.metadata["porosity_network"] == pytest.approx(phi, abs=1e-12)
    assert not np.any(net.pore_isolated)


def test_deterministic(rand):
    a = build_network(rand, msp=True)
    b = build_network(rand, msp=True)
    for name in ("pore_spheres", "pore_volume", "pore_radius", "throat_pores", "throat_radius",
                 "throat_radius_msp", "pore_top", "pore_bottom", "pore_internal"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


def test_skin_is_enlarged_when_too_small(rand):
    """The skin is a correctness condition: a too-thin skin is detected after the fact and the
    hull rebuilt, giving the same exact triangulation."""
    good = regular_triangulation(rand)
    thin = regular_triangulation(rand, skin=0.3 * float(rand.radii.mean()))
    assert thin.info["skin_retries"] >= 1
    assert thin.skin >= thin.info["skin_required"]
    np.testing.assert_array_equal(thin.tets, good.tets)
    assert ref.check_regular(thin) == 0


def test_drainage_build_never_computes_pore_radii(rand, monkeypatch):
    def boom(*a, **k):
        raise AssertionError("pore radii computed")

    monkeypatch.setattr(geometry, "pore_radii", boom)
    monkeypatch.setattr(geometry, "apollonius_3d", boom)
    net = build_network(rand, pore_radius=False)
    assert net.pore_radius is None
    with pytest.raises(NetworkError, match="pore_radius"):
        net.require("pore_radius")
