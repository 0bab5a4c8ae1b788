"""Exact solid per pore unit (granpore.network.volumes): analytic identities, Monte Carlo
oracles, heavy overlaps."""

import itertools
import math

import numpy as np
import pytest

from granpore.network import NetworkError, build_network
from granpore.network import volumes as vol
from granpore.network.reference import void_fraction_mc
from granpore.network.testing import lattice_packing, random_packing
from granpore.packing.core import Packing

BALL = 4.0 / 3.0 * math.pi


def kuhn_cube(a: float = 2.0) -> np.ndarray:
    """The cube [0, a]^3 as 6 tetrahedra (0, e_i, e_i + e_j, (1,1,1)), (6,4,3)."""
    e = np.eye(3) * a
    out = []
    for p in itertools.permutations(range(3)):
        out.append([np.zeros(3), e[p[0]], e[p[0]] + e[p[1]], np.full(3, a)])
    return np.array(out)


def solid(tets, centres, radii):
    """Solid of the balls in each tetrahedron, all balls given as candidates (no vertex
    balls): the general signed-cone path for every ball."""
    K = len(tets)
    centres = np.asarray(centres, float).reshape(-1, 3)
    radii = np.asarray(radii, float).ravel()
    cptr = np.arange(K + 1, dtype=np.int64) * len(radii)
    cpos = np.ascontiguousarray(np.tile(centres, (K, 1)))
    crad = np.ascontiguousarray(np.tile(radii, K))
    out = vol.solid_kernel(np.ascontiguousarray(tets, float), np.zeros((K, 4)), cptr, cpos,
                           crad, vol.TRIPLE_GRID)
    return out[1]


def lens(r1, r2, d):
    """Two-ball intersection volume (textbook formula)."""
    if d >= r1 + r2:
        return 0.0
    if d <= abs(r1 - r2):
        return BALL * min(r1, r2) ** 3
    return math.pi * (r1 + r2 - d) ** 2 * (d * d + 2 * d * (r1 + r2) - 3 * (r1 - r2) ** 2) / (
        12 * d)


def mc_union_in_tet(x, centres, radii, n=1_000_000, seed=0):
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(4), n) @ x
    hit = np.zeros(n, bool)
    for c, r in zip(centres, radii):
        hit |= ((p - c) ** 2).sum(1) < r * r
    e = x[1:] - x[0]
    vt = abs(np.dot(e[0], np.cross(e[1], e[2]))) / 6
    f = hit.mean()
    return vt * f, vt * math.sqrt(f * (1 - f) / n)


# ------------------------------------------------------------- one ball, anywhere
@pytest.mark.parametrize("centre,r,fraction", [
    ((0.9, 1.1, 0.8), 0.7, 1.0),        # inside the cube, across all 6 tetrahedra
    ((1.0, 1.0, 0.0), 0.6, 0.5),        # centred on a face: half a ball
    ((1.3, 0.0, 0.0), 0.5, 0.25),       # on an edge: a quarter
    ((0.0, 0.0, 0.0), 0.9, 0.125),      # at a corner: an eighth
    ((2.0, 2.0, 2.0), 1.3, 0.125),
])
def test_ball_parts_over_a_cube_add_up_to_the_ball(centre, r, fraction):
    """Signed cone decomposition: summed over the 6 tetrahedra of a cube, ball ∩ T is the part
    of the ball inside the cube, wherever the centre is (most tetrahedra do not contain it)."""
    s = solid(kuhn_cube(), centre, r)
    assert s.sum() == pytest.approx(fraction * BALL * r**3, rel=1e-12)
    assert np.all(s >= -1e-15)


def test_ball_meeting_a_tetrahedron_that_does_not_contain_its_centre():
    rng = np.random.default_rng(4)
    x = np.array([[0, 0, 0], [2, 0, 0], [0.3, 1.8, 0], [0.5, 0.6, 1.7]], float)
    done = 0
    while done < 6:
        c = rng.normal(size=3) * 1.2 + x.mean(0)
        lam = np.linalg.solve((x[1:] - x[0]).T, c - x[0])
        if np.all(lam >= 0) and lam.sum() <= 1:
            continue                     # centre inside: not the case under test
        r = 0.5 + rng.random()
        v = solid(x[None], c, r)[0]
        m, se = mc_union_in_tet(x, [c], [r], seed=done)
        if m == 0:
            continue
        assert abs(v - m) < 5 * se + 1e-12, (c, r, v, m, se)
        done += 1


def test_two_balls_in_a_cube_lens_counted_once():
    """Pairs inside the cube: sum over its tetrahedra = two balls minus the lens (textbook
    lens formula), including a nested pair."""
    T = kuhn_cube(4.0)
    for c1, r1, c2, r2 in [((1.5, 2.0, 2.1), 1.0, (2.4, 2.2, 1.7), 0.9),
                           ((2.0, 2.0, 2.0), 1.4, (2.3, 1.8, 2.1), 0.6),     # nested
                           ((1.2, 1.3, 1.4), 1.1, (2.6, 2.7, 2.5), 1.2)]:
        d = float(np.linalg.norm(np.subtract(c1, c2)))
        s = solid(T, [c1, c2], [r1, r2]).sum()
        assert s == pytest.approx(BALL * (r1**3 + r2**3) - lens(r1, r2, d), rel=1e-12)


def test_three_balls_sharing_volume_vs_monte_carlo():
    """Triple overlap inside one tetrahedron: solid = union of the three (the pair formula
    alone would subtract the common part once too often)."""
    x = np.array([[-4, -4, -4], [12, -4, -4], [-4, 12, -4], [-4, -4, 12]], float)
    c = np.array([[0.0, 0.0, 0.0], [1.3, 0.1, 0.0], [0.6, 1.1, 0.2]])
    r = np.array([1.0, 0.9, 1.1])
    s = solid(x[None], c, r)[0]
    pair = BALL * (r**3).sum() - sum(lens(r[i], r[j], np.linalg.norm(c[i] - c[j]))
                                     for i, j in ((0, 1), (0, 2), (1, 2)))
    rng = np.random.default_rng(1)
    n = 4_000_000
    lo, hi = c.min(0) - 1.2, c.max(0) + 1.2
    p = lo + rng.random((n, 3)) * (hi - lo)
    cnt = sum((((p - ci) ** 2).sum(1) < ri * ri).astype(int) for ci, ri in zip(c, r))
    box = np.prod(hi - lo)
    union, se = box * np.mean(cnt > 0), box * np.std(cnt > 0) / math.sqrt(n)
    triple = box * np.mean(cnt == 3)
    assert triple > 0.01 * union              # a real triple overlap
    assert abs(pair - union) > 10 * se        # that the pair formula gets wrong
    assert abs(s - union) < 5 * se + 0.01 * triple


# --------------------------------------------------------------------- networks
@pytest.mark.parametrize("spacing", [0.9, 0.8, 0.76, 0.72])
def test_sc_lattice_pair_overlaps_exact(spacing):
    """SC lattice with overlapping nearest neighbours only (diagonal 2 sqrt2 spacing > 2):
    void = 1 - (4/3 pi - 3 lens(2 spacing)) / (2 spacing)^3 exactly; no unit negative."""
    net = build_network(lattice_packing("sc", 3, radius=1.0, spacing=spacing),
                        pore_radius=False)
    a = 2.0 * spacing
    exact = 1.0 - (BALL - 3.0 * lens(1.0, 1.0, a)) / a**3
    assert net.metadata["porosity_network"] == pytest.approx(exact, abs=1e-12)
    assert np.all(net.pore_volume >= 0)
    assert net.metadata["volume_info"]["clipped_units"] == 0


def test_random_packing_network_equals_pair_void_without_triples():
    """No triple overlaps: the units sum to the pair-corrected void (every lens, edge or not,
    counted once), and the Monte Carlo void agrees."""
    pk = random_packing(800, 0.38, seed=5, sweeps=60)
    net = build_network(pk, pore_radius=False)
    vi = net.metadata["volume_info"]
    assert vi["triple_overlap_volume"] == 0.0
    assert net.metadata["porosity_network"] == pytest.approx(pk.void_porosity(), rel=1e-11)
    assert vi["clipped_lenses"] > 0 and vi["foreign_ball_parts"] > 0   # hard paths used


def test_fcc_with_triple_overlaps_matches_monte_carlo():
    """Jittered FCC at 0.86 of touching: nearest-neighbour triangles of side 1.72 R have a
    common part (circumradius 0.993 R < R). The pair-corrected void is biased, the network's
    (triples added back) agrees with Monte Carlo."""
    pk = lattice_packing("fcc", 3, radius=1.0, spacing=0.86, jitter=0.01, seed=2)
    net = build_network(pk, pore_radius=False)
    vi = net.metadata["volume_info"]
    mc, se = void_fraction_mc(pk, 3_000_000, seed=1)
    assert vi["n_triple_overlaps"] > 0 and 0 < vi["triple_overlap_share"] < vol.TRIPLE_LIMIT
    assert abs(net.metadata["porosity_network"] - mc) < 4 * se
    assert abs(pk.void_porosity() - mc) > 1.2 * abs(net.metadata["porosity_network"] - mc)
    assert np.all(net.pore_volume >= 0)


@pytest.mark.parametrize("factor", [1.25, 1.6])
def test_heavy_multiple_overlaps_are_a_clear_error(factor):
    """Radii x1.25 / x1.6 of a random packing (true void 0.06 / 0.001): three or more
    spheres share much of the solid; the network refuses, naming the cause and the fix."""
    p = random_packing(400, porosity=0.35, mean_radius=1.0, seed=13)
    pk = Packing(p.positions, p.radii * factor, p.lower, p.upper, p.periodic)
    with pytest.raises(NetworkError, match="volume model: .*three or more spheres.*"
                       "packing.pressure"):
        build_network(pk, pore_radius=False)


def test_volumes_are_deterministic_and_order_free():
    pk = lattice_packing("fcc", 2, radius=1.0, spacing=0.86, jitter=0.01, seed=5)
    a = build_network(pk, pore_radius=False)
    b = build_network(pk, pore_radius=False)
    np.testing.assert_array_equal(a.pore_volume, b.pore_volume)
    perm = np.random.default_rng(0).permutation(pk.n)
    c = build_network(Packing(pk.positions[perm], pk.radii[perm], pk.lower, pk.upper,
                              pk.periodic), pore_radius=False)
    np.testing.assert_allclose(np.sort(c.pore_volume), np.sort(a.pore_volume), rtol=1e-9,
                               atol=1e-15)


@pytest.mark.parametrize("periodic", [(True, True, False), (False, False, False)])
def test_walled_units_with_overlaps_vs_monte_carlo(periodic):
    """Walls: wall units are fanned into tetrahedra and use the same exact kernel; spheres cut
    by a wall and lenses reaching into wall units are counted inside the box only."""
    pk = lattice_packing("sc", 3, radius=1.0, spacing=0.8, jitter=0.03, seed=4,
                         periodic=periodic)
    net = build_network(pk, pore_radius=False)
    mc, se = void_fraction_mc(pk, 1_000_000, seed=3)
    assert abs(net.metadata["porosity_network"] - mc) < 4 * se
    assert np.all(net.pore_volume >= 0)
    # only rounding-level negatives (flat wall units) were set to zero
    assert net.metadata["volume_info"]["clipped_volume"] < 1e-14 * pk.volume
