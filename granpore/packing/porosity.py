"""Porosity of a sphere packing: nominal and void (overlap-corrected).

* nominal: 1 - sum(4/3 pi r^3) / V_box. Overlaps counted twice. What Yade and the paper report.
* void: 1 - V_solid / V_box with V_solid = sum(V_sphere) - sum(pair lens volumes) - (volume of
  spheres outside the walls, bounded axes only). Inclusion-exclusion is cut after pairs: regions
  shared by three or more spheres are subtracted too often, so at very large overlaps the void
  fraction is slightly overestimated (tests bound the error against Monte Carlo).
"""

from __future__ import annotations

import numpy as np

from .contacts import Contacts, contacts, lens_volume
from .core import Packing


def cap_volume(r: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Volume of a spherical cap of height h (0 <= h <= 2r) of a sphere of radius r."""
    h = np.clip(h, 0.0, 2.0 * r)
    return np.pi * h**2 * (3.0 * r - h) / 3.0


def wall_cut_volume(packing: Packing) -> float:
    """Sphere volume outside the box along bounded (non-periodic) axes [m^3] (single caps)."""
    out = 0.0
    r, x = packing.radii, packing.positions
    for a in range(3):
        if packing.periodic[a]:
            continue
        out += float(cap_volume(r, r - (x[:, a] - packing.lower[a])).sum())
        out += float(cap_volume(r, r - (packing.upper[a] - x[:, a])).sum())
    return out


def overlap_volume(packing: Packing, c: Contacts | None = None) -> float:
    """Sum of pair-lens volumes [m^3]."""
    c = contacts(packing) if c is None else c
    if len(c) == 0:
        return 0.0
    return float(lens_volume(packing.radii[c.i], packing.radii[c.j], c.distance).sum())


def solid_volume(packing: Packing, c: Contacts | None = None) -> float:
    """Solid volume inside the box, overlaps counted once (pair approximation) [m^3]."""
    return packing.sphere_volume - overlap_volume(packing, c) - wall_cut_volume(packing)


def nominal_porosity(packing: Packing) -> float:
    """1 - sum V_sphere / V_box (overlaps counted twice), as Yade and the paper report it."""
    return packing.nominal_porosity


def void_porosity(packing: Packing, c: Contacts | None = None) -> float:
    """True void fraction 1 - solid_volume / V_box (pair lenses and wall caps removed)."""
    return 1.0 - solid_volume(packing, c) / packing.volume


def monte_carlo_void_porosity(packing: Packing, n_samples: int = 200_000,
                              seed: int = 0) -> tuple[float, float]:
    """Independent estimate of the void fraction by random points; returns (value, std error)."""
    from scipy.spatial import cKDTree

    from ..periodic import minimum_image
    from .contacts import packing_tree_coords

    rng = np.random.default_rng(seed)
    rmax = float(packing.radii.max())
    x, box, offset = packing_tree_coords(packing, 4 * rmax)
    tree = cKDTree(x, boxsize=box)
    pts = packing.lower + rng.random((n_samples, 3)) * packing.lengths - offset
    for a in range(3):
        if packing.periodic[a]:
            pts[:, a] = np.mod(pts[:, a], box[a])
    inside = np.zeros(n_samples, bool)
    for lo in range(0, n_samples, 20_000):        # (point, ball) pairs, a chunk at a time
        near = tree.query_ball_point(pts[lo:lo + 20_000], rmax)
        k = lo + np.repeat(np.arange(len(near)), [len(nb) for nb in near])
        if k.size == 0:
            continue
        nb = np.concatenate([np.asarray(b, dtype=np.intp) for b in near])
        d = minimum_image(x[nb] - pts[k], box, packing.periodic)
        inside[k[np.einsum("ij,ij->i", d, d) < packing.radii[nb] ** 2]] = True
    phi = 1.0 - inside.mean()
    return float(phi), float(np.sqrt(phi * (1 - phi) / n_samples))
