"""Nominal and void porosity, lens volumes, checked against closed forms and Monte Carlo."""

import numpy as np
import pytest

from granpore.packing import Packing
from granpore.packing.contacts import contacts, lens_volume
from granpore.packing.porosity import monte_carlo_void_porosity, void_porosity


def test_lens_volume_closed_forms():
    # two unit spheres at distance d: V = pi (4 + d)(2 - d)^2 / 12
    for d in (0.2, 1.0, 1.7):
        assert lens_volume(1.0, 1.0, d) == pytest.approx(np.pi * (4 + d) * (2 - d) ** 2 / 12)
    assert lens_volume(1.0, 1.0, 2.0) == 0.0
    assert lens_volume(1.0, 0.5, 0.2) == pytest.approx(4 / 3 * np.pi * 0.125)  # inside
    # symmetric in the radii
    assert lens_volume(1.0, 0.6, 1.2) == pytest.approx(lens_volume(0.6, 1.0, 1.2))


def test_lens_volume_vs_monte_carlo():
    rng = np.random.default_rng(1)
    r1, r2, d = 1.0, 0.7, 1.1
    pts = rng.uniform(-1, 1, (400_000, 3)) * np.array([1.0, 1.0, 1.0])
    inside = (np.sum(pts**2, 1) < r1**2) & (np.sum((pts - [d, 0, 0]) ** 2, 1) < r2**2)
    mc = inside.mean() * 8.0
    assert lens_volume(r1, r2, d) == pytest.approx(mc, rel=0.02)


def test_contacts_use_minimum_image():
    p = Packing([[0.05, 0.5, 0.5], [0.95, 0.5, 0.5]], [0.06, 0.06], [0, 0, 0], [1, 1, 1])
    c = contacts(p)
    assert len(c) == 1 and c.distance[0] == pytest.approx(0.1)
    q = Packing(p.positions, p.radii, p.lower, p.upper, (False, True, True))
    assert len(contacts(q)) == 0


def jittered_cubic(periodic, k=6, seed=2):
    """Simple-cubic lattice (spacing 1) of radii 0.52-0.56, jittered: only pair overlaps."""
    rng = np.random.default_rng(seed)
    g = np.arange(k) + 0.5
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    pos += rng.uniform(-0.02, 0.02, pos.shape)
    r = rng.uniform(0.52, 0.56, len(pos))
    return Packing(pos, r, [0, 0, 0], [k, k, k], periodic)


@pytest.mark.parametrize("periodic", [(True, True, True), (False, False, False)])
def test_void_porosity_vs_monte_carlo(periodic):
    # walls cut spheres at the faces in the non-periodic case: the caps are removed too
    p = jittered_cubic(periodic)
    mc, err = monte_carlo_void_porosity(p, 200_000, seed=3)
    phi = void_porosity(p)
    assert phi == pytest.approx(mc, abs=4 * err)
    assert p.nominal_porosity < phi  # overlaps counted twice in the nominal one


def test_pair_approximation_bounds_void_from_above():
    # random heavily overlapping spheres (triple overlaps): the pair inclusion-exclusion
    # over-subtracts, so it over-estimates the void, but stays within a few hundredths here
    rng = np.random.default_rng(2)
    p = Packing(rng.random((300, 3)), rng.uniform(0.05, 0.09, 300), [0, 0, 0], [1, 1, 1])
    mc, err = monte_carlo_void_porosity(p, 200_000, seed=3)
    phi = void_porosity(p)
    assert mc - 3 * err < phi < mc + 0.03


def test_nominal_porosity_of_a_lattice():
    # simple cubic, touching spheres: 1 - pi/6
    g = (np.arange(4) + 0.5)
    pos = np.array(np.meshgrid(g, g, g, indexing="ij")).reshape(3, -1).T
    p = Packing(pos, np.full(64, 0.5), [0, 0, 0], [4, 4, 4])
    assert p.nominal_porosity == pytest.approx(1 - np.pi / 6)
    assert void_porosity(p) == pytest.approx(1 - np.pi / 6)
