"""Walled packings (granpore.network.walls): mirror-equivalent wall units.

Oracles: Monte Carlo void fractions, the sampled void of a corner cuboid, and a simple cubic
lattice of touching spheres touching the walls, whose wall units have closed-form radii
(circles and spheres tangent to spheres and planes); mirror invariance of a random packing."""

import numpy as np
import pytest

from granpore.network import build_network
from granpore.network.reference import void_fraction_mc
from granpore.network.testing import lattice_packing, rsa_packing


@pytest.mark.parametrize("periodic", [(True, True, False), (False, True, False),
                                      (False, False, False)])
def test_walled_volumes_add_up_and_flags(periodic):
    p = lattice_packing("bcc", 3, radius=1.0, spacing=1.03, jitter=0.06, seed=2,
                        periodic=periodic)
    net = build_network(p)
    md = net.metadata
    mc, se = void_fraction_mc(p, 600_000, seed=2)
    assert md["porosity_network"] == pytest.approx(mc, abs=4 * se + 5e-4)
    assert np.all(net.pore_volume >= 0) and md["volume_info"]["clipped_units"] == 0
    walls = net.pore_spheres < 0
    # reservoir units are the ones on the z walls, lateral-wall units are not counted
    code = np.where(walls, -1 - net.pore_spheres, -1)
    np.testing.assert_array_equal(net.pore_bottom, np.any(code == 4, axis=1))
    np.testing.assert_array_equal(net.pore_top, np.any(code == 5, axis=1))
    lateral = np.any(walls & (code < 4), axis=1) & ~net.pore_top & ~net.pore_bottom
    assert not np.any(net.pore_internal & (lateral | net.pore_top | net.pore_bottom))
    assert net.pore_bottom.any() and net.pore_top.any()
    if not periodic[0]:
        assert md["n_edge_units"] > 0
    if not any(periodic):
        assert md["n_corner_units"] == 8          # one per box corner
    assert np.all(np.isfinite(net.pore_radius)) and np.all(net.pore_radius >= 0)
    assert np.all(np.isfinite(net.throat_radius))
    assert not np.any(net.pore_isolated)


def test_corner_units_simple_cubic_vs_sampling():
    """SC lattice with walls: each corner unit is the cuboid between a sphere centre and the
    box corner; its void (cuboid minus the sphere) is checked by sampling the cuboid."""
    p = lattice_packing("sc", 3, radius=1.0, spacing=1.05, periodic=(False, False, False))
    net = build_network(p)
    corner = np.flatnonzero((net.pore_spheres < 0).sum(1) == 3)
    assert corner.size == 8
    rng = np.random.default_rng(0)
    for m in corner:
        c = p.positions[net.pore_spheres[m, 0]]
        walls = -1 - net.pore_spheres[m, 1:]
        far = c.copy()
        for w in walls:
            far[w // 2] = p.upper[w // 2] if w % 2 else p.lower[w // 2]
        lo, hi = np.minimum(c, far), np.maximum(c, far)
        pts = lo + rng.random((200_000, 3)) * (hi - lo)
        box = np.prod(hi - lo)
        void = box * np.mean(np.sum((pts - c) ** 2, 1) > 1.0)
        assert net.pore_volume[m] == pytest.approx(void, abs=4 * box / np.sqrt(200_000))


def test_walled_rsa_against_monte_carlo():
    p = rsa_packing(220, 1.0, 15.0, seed=3, periodic=(False, False, False))
    net = build_network(p)
    mc, se = void_fraction_mc(p, 600_000, seed=5)
    assert net.metadata["porosity_network"] == pytest.approx(mc, abs=4 * se)
    assert net.metadata["porosity_network"] == pytest.approx(p.void_porosity(), rel=1e-9)


# ---------------------------------------------------------------- closed forms on a lattice
def _sc_touching_walls(radius: float, n: int = 3):
    """n^3 touching spheres of one radius on a simple cubic lattice whose outer spheres touch
    the six walls (centres at (i + 1/2) 2R)."""
    from granpore.packing.core import Packing

    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3)
    return Packing((g + 0.5) * 2.0 * radius, np.full(n**3, radius), np.zeros(3),
                   np.full(3, 2.0 * radius * n), (False, False, False), {})


def _walls_of(codes):
    return -1 - codes[codes < 0]


@pytest.mark.parametrize("radius", [1.0, 2.5e-4])
def test_sc_lattice_touching_the_walls_has_closed_form_wall_units(radius):
    """Spheres of radius R touching each other and the walls. Void: 1 - pi/6 exactly (nothing
    overlaps). Units: 8 corners, 2 edge units on each of the 12 edges, 2 prisms on each of
    the 6 x 4 wall squares. Inscribed spheres, from tangency to the spheres and planes:
    corner (three walls, one sphere) (2 - sqrt3) R; edge (two walls, two spheres) (3 - sqrt7) R;
    prism (one wall, three spheres of a square) R/2; interior (cube centre) (sqrt3 - 1) R.
    Throat circles: one sphere and two walls (3 - 2 sqrt2) R; two spheres at distance d,
    both R above the wall: (d^2/4 + R^2 - R^2) / (2 (R + R)) = d^2 / (16 R) (R/4 for touching
    neighbours, R/2 across a square's diagonal)."""
    R = radius
    pk = _sc_touching_walls(R)
    net = build_network(pk)
    md = net.metadata
    assert md["porosity_network"] == pytest.approx(1.0 - np.pi / 6.0, abs=1e-12)
    assert (md["n_corner_units"], md["n_edge_units"], md["n_prisms"]) == (8, 24, 48)
    nwall = (net.pore_spheres < 0).sum(1)
    expect = {0: np.sqrt(3.0) - 1.0, 1: 0.5, 2: 3.0 - np.sqrt(7.0), 3: 2.0 - np.sqrt(3.0)}
    for k, r in expect.items():
        np.testing.assert_allclose(net.pore_radius[nwall == k], r * R, rtol=1e-9)
    tw = (net.throat_spheres < 0).sum(1)
    np.testing.assert_allclose(net.throat_radius[tw == 2], (3.0 - 2.0 * np.sqrt(2.0)) * R,
                               rtol=1e-9)
    one = net.throat_spheres[tw == 1]
    ab = np.sort(one, 1)[:, 1:]                     # the two spheres (the wall sorts first)
    d = np.linalg.norm(pk.positions[ab[:, 0]] - pk.positions[ab[:, 1]], axis=1)
    np.testing.assert_allclose(net.throat_radius[tw == 1], d**2 / (16.0 * R), rtol=1e-9)
    assert set(np.round(d / R, 9)) == {2.0, round(2.0 * np.sqrt(2.0), 9)}
    # reservoirs: every unit with the bottom (top) wall, 8 prisms + 8 edge units + 4 corners
    assert md["n_bottom_units"] == md["n_top_units"] == 20
    for m in np.flatnonzero(net.pore_bottom):
        assert 4 in _walls_of(net.pore_spheres[m])


def test_reflected_walled_packing_gives_the_same_network():
    """Reflecting a walled packing through the box centre (x -> lower + upper - x on every
    axis) swaps each lower wall with its upper one and changes nothing else: the same unit
    volumes, pore and throat radii and throat areas (as sets), the same porosity; the bottom
    and top reservoirs trade places."""
    from granpore.packing.core import Packing

    p = rsa_packing(100, np.linspace(0.7, 1.3, 100), 13.0, seed=6,
                    periodic=(False, False, False))
    q = Packing(p.lower + p.upper - p.positions, p.radii, p.lower, p.upper, p.periodic, {})
    a, b = build_network(p), build_network(q)
    assert a.n_pores == b.n_pores and a.n_throats == b.n_throats
    assert a.metadata["n_corner_units"] == 8 and a.metadata["n_edge_units"] > 0
    assert b.metadata["porosity_network"] == pytest.approx(a.metadata["porosity_network"],
                                                           abs=1e-12)
    for f in ("pore_volume", "pore_radius", "throat_radius", "throat_area"):
        np.testing.assert_allclose(np.sort(getattr(b, f)), np.sort(getattr(a, f)),
                                   rtol=1e-9, atol=1e-12, err_msg=f)
    np.testing.assert_allclose(np.sort(b.pore_volume[b.pore_bottom]),
                               np.sort(a.pore_volume[a.pore_top]), rtol=1e-9)
    assert b.pore_internal.sum() == a.pore_internal.sum()
