"""Sphere packings made without LAMMPS, for tests and benchmarks (SI units, metres).

* `lattice_packing`: simple cubic, BCC or FCC lattices (optionally jittered), periodic box.
* `rsa_packing`: random sequential addition of non-overlapping spheres.
* `random_packing`: polydisperse spheres relaxed by a few sweeps of pairwise overlap removal,
  a cheap stand-in for a DEM packing (moderate overlaps remain, like a soft-sphere packing).

All generators are deterministic for a given seed.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..packing.core import Packing, PackingError
from ..periodic import minimum_image

_BASIS = {
    "sc": np.array([[0.0, 0.0, 0.0]]),
    "bcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.5]]),
    "fcc": np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [0.5, 0.0, 0.5], [0.0, 0.5, 0.5]]),
}
# cubic cell edge for touching spheres of radius 1
_TOUCH_EDGE = {"sc": 2.0, "bcc": 4.0 / np.sqrt(3.0), "fcc": 2.0 * np.sqrt(2.0)}


def lattice_packing(kind: str = "bcc", cells: int | tuple[int, int, int] = 3,
                    radius: float = 1.0, spacing: float = 1.0, jitter: float = 0.0,
                    seed: int = 0, origin: float | tuple = 0.0,
                    periodic: tuple[bool, bool, bool] = (True, True, True)) -> Packing:
    """Cubic lattice of equal spheres in a box of `cells` unit cells per axis.

    kind: 'sc', 'bcc' or 'fcc'. The cell edge is `spacing` times the edge at which
    neighbours touch (spacing 1: touching, > 1: gaps). `jitter` displaces each centre by a
    uniform random vector of that many radii per component. The lattice is offset by a
    quarter cell so that no centre lies on a box face (unless `origin` moves it there).
    """
    kind = kind.lower()
    if kind not in _BASIS:
        raise PackingError(f"kind: {kind!r}, allowed: {sorted(_BASIS)}")
    n = np.broadcast_to(np.asarray(cells, int), (3,))
    if np.any(n < 1):
        raise PackingError(f"cells: {cells!r}, allowed: >= 1 per axis")
    a = _TOUCH_EDGE[kind] * radius * spacing
    grid = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).reshape(-1, 3)
    frac = (grid[:, None, :] + _BASIS[kind][None, :, :]).reshape(-1, 3) + 0.25
    pos = frac * a
    if jitter:
        rng = np.random.default_rng(seed)
        pos = pos + rng.uniform(-jitter, jitter, pos.shape) * radius
    lower = np.asarray(np.broadcast_to(origin, (3,)), float)
    upper = lower + n * a
    pos = pos + lower
    box = Packing(pos, np.full(len(pos), radius), lower, upper, periodic,
                  {"source": f"lattice:{kind}", "spacing": spacing, "jitter": jitter})
    return box.wrapped() if any(periodic) else box


def rsa_packing(n: int, radius: float | np.ndarray = 1.0, box: float | tuple = 10.0,
                seed: int = 0, periodic: tuple[bool, bool, bool] = (True, True, True),
                max_tries: int = 200_000) -> Packing:
    """Random sequential addition: place spheres one by one at random, rejecting overlaps.

    radius: scalar or (n,) array. Non-periodic axes keep spheres fully inside the box.
    """
    rng = np.random.default_rng(seed)
    radii = np.broadcast_to(np.asarray(radius, float), (n,)).copy()
    lengths = np.broadcast_to(np.asarray(box, float), (3,)).copy()
    per = np.broadcast_to(periodic, (3,))
    order = np.argsort(-radii, kind="stable")
    pos = np.zeros((n, 3))
    placed_x = np.zeros((n, 3))            # the placed centres and radii, in placing order
    placed_r = np.zeros(n)
    tries = 0
    for k, i in enumerate(order):
        r = radii[i]
        lo = np.where(per, 0.0, r)
        hi = np.where(per, lengths, lengths - r)
        while True:
            tries += 1
            if tries > max_tries:
                raise PackingError(f"n: {n} spheres do not fit by RSA in box {lengths.tolist()}")
            p = lo + rng.random(3) * (hi - lo)
            d = minimum_image(placed_x[:k] - p, lengths, per)
            if not np.any(np.einsum("ij,ij->i", d, d) < (r + placed_r[:k]) ** 2):
                pos[i] = placed_x[k] = p
                placed_r[k] = r
                break
    return Packing(pos, radii, np.zeros(3), lengths, tuple(bool(b) for b in per),
                   {"source": "rsa", "seed": seed})


def random_packing(n: int, porosity: float = 0.40, mean_radius: float = 1e-4,
                   sd_fraction: float = 0.2, seed: int = 0, sweeps: int = 30,
                   periodic: tuple[bool, bool, bool] = (True, True, True)) -> Packing:
    """Polydisperse normal radii (truncated at 0.3 mean) in a periodic cube of the given
    nominal porosity, relaxed by `sweeps` rounds of pairwise overlap removal (each pair
    pushed apart by half its overlap, weighted by inverse volume). A cheap DEM stand-in.
    """
    if not 0.0 < porosity < 1.0:
        raise PackingError(f"porosity: {porosity!r}, allowed: 0 < porosity < 1")
    rng = np.random.default_rng(seed)
    radii = rng.normal(mean_radius, sd_fraction * mean_radius, n)
    radii = np.clip(radii, 0.3 * mean_radius, None)
    vol = 4.0 / 3.0 * np.pi * np.sum(radii**3) / (1.0 - porosity)
    side = vol ** (1.0 / 3.0)
    lengths = np.full(3, side)
    per = np.broadcast_to(periodic, (3,))
    pos = rng.random((n, 3)) * side
    w = 1.0 / radii**3
    for _ in range(sweeps):
        pos = np.where(per, np.mod(pos, side), np.clip(pos, radii[:, None],
                                                       side - radii[:, None]))
        tree = cKDTree(np.mod(pos, side) if all(per) else pos,
                       boxsize=side if all(per) else None)
        pairs = tree.query_pairs(2.0 * radii.max(), output_type="ndarray")
        if len(pairs) == 0:
            break
        i, j = pairs[:, 0], pairs[:, 1]
        d = pos[j] - pos[i]
        d = minimum_image(d, side, per)
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        ov = radii[i] + radii[j] - dist
        m = ov > 0
        if not np.any(m):
            break
        i, j, d, dist, ov = i[m], j[m], d[m], np.maximum(dist[m], 1e-30), ov[m]
        u = d / dist[:, None]
        wi, wj = w[i] / (w[i] + w[j]), w[j] / (w[i] + w[j])
        push = 0.6 * ov
        disp = np.zeros_like(pos)
        np.add.at(disp, i, -(push * wi)[:, None] * u)
        np.add.at(disp, j, (push * wj)[:, None] * u)
        pos = pos + disp
    pos = np.where(per, np.mod(pos, side), np.clip(pos, radii[:, None], side - radii[:, None]))
    pos = np.where(pos >= side, 0.0, pos)
    return Packing(pos, radii, np.zeros(3), lengths, tuple(bool(b) for b in per),
                   {"source": "random_packing", "seed": seed, "porosity_target": porosity})
