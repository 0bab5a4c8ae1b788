"""The loose initial cloud of the DEM compaction: non-overlapping spheres placed at random.

Random sequential addition by size class, largest class first. The spheres are split into
classes of a factor CLASS_RATIO = 2 in radius, counted down from the largest sphere
(class k: r_max / 2^(k+1) < r <= r_max / 2^k); a class is placed only when every sphere of
the larger classes is. A sphere never has to find a hole among smaller spheres placed before
it (with batches over all sizes at once, small spheres accepted in an early round can leave
no hole of radius R + r for a late large one: 17 spheres of 10 r among 2000 of r at solid
fraction 0.1 found no place). Within a class: batched random addition, every sphere of the
batch gets a uniform random centre in the cube (side from the requested solid fraction
sum(4/3 pi r^3) / L^3); a candidate that overlaps an accepted sphere, or a larger (then
lower-index) candidate of the same batch, draws again. Overlaps are found with scipy's cKDTree
(periodic box when periodic), so a round costs O(N log N); after a few rounds the last few
spheres of the class are placed one by one, each trying many random places at once (the same
random addition, only not batched). Deterministic in the numpy Generator it is given (one
stream, classes in order). With walls (non-periodic) every sphere lies wholly inside the cube.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ..errors import GranporeError
from ..periodic import minimum_image, wrap

CLASS_RATIO = 2.0     # radius ratio spanned by one size class


class CloudError(GranporeError, RuntimeError):
    """The cloud could not be placed (solid fraction too high for random addition)."""


def cube_side(radii: np.ndarray, solid_fraction: float) -> float:
    """Side [m] of the cube in which the spheres fill `solid_fraction` of the volume."""
    vs = 4.0 / 3.0 * math.pi * float(np.sum(np.asarray(radii, float) ** 3))
    return (vs / solid_fraction) ** (1.0 / 3.0)


def _overlapping(xa, ra, xb, rb, side, periodic, reach):
    """Pairs (i in a, j in b) with |x_i - x_j| < r_i + r_j (minimum image when periodic);
    `reach` >= max(ra) + max(rb)."""
    box = side if periodic else None
    ta = cKDTree(xa, boxsize=box)
    tb = cKDTree(xb, boxsize=box)
    m = ta.sparse_distance_matrix(tb, reach, output_type="ndarray")
    if m.size == 0:
        return np.empty(0, int), np.empty(0, int)
    hit = m["v"] < ra[m["i"]] + rb[m["j"]]
    return m["i"][hit], m["j"][hit]


def size_classes(radii: np.ndarray) -> np.ndarray:
    """Size class of every sphere: 0 for r_max / CLASS_RATIO < r <= r_max, 1 below, ..."""
    r = np.asarray(radii, dtype=float)
    k = np.floor(np.log(r.max() / r) / math.log(CLASS_RATIO)).astype(int)
    return np.maximum(k, 0)


def random_cloud(radii: np.ndarray, side: float, rng: np.random.Generator, *,
                 periodic: bool = True, batch_rounds: int = 30,
                 max_tries: int = 20_000) -> np.ndarray:
    """Centres (N, 3) in [0, side)^3 of non-overlapping spheres with the given radii.

    Raises CloudError when a sphere finds no free place in `max_tries` random trials (the
    solid fraction is too high for random addition) or does not fit the box.
    """
    r = np.asarray(radii, dtype=float)
    n = r.shape[0]
    rmax = float(r.max())
    if not periodic and 2.0 * rmax >= side:
        raise CloudError(f"largest sphere (diameter {2 * rmax:.3g} m) does not fit the box "
                         f"(side {side:.3g} m)")
    if periodic and 2.0 * rmax >= 0.5 * side:
        raise CloudError(f"largest sphere (diameter {2 * rmax:.3g} m) is too large for the "
                         f"periodic box (side {side:.3g} m)")
    lo = np.zeros(n) if periodic else r
    span = np.full(n, side) if periodic else side - 2.0 * r
    # priority within a class: larger spheres first, then lower index
    rank = np.empty(n, int)
    rank[np.lexsort((np.arange(n), -r))] = np.arange(n)
    cls = size_classes(r)
    pos = np.empty((n, 3))
    accepted = np.zeros(n, bool)
    for k in np.unique(cls):
        members = np.flatnonzero(cls == k)
        _place_class(members, r, lo, span, rank, pos, accepted, side, periodic, rng,
                     batch_rounds, max_tries, n)
    return pos


def _place_class(members, r, lo, span, rank, pos, accepted, side, periodic, rng,
                 batch_rounds, max_tries, n) -> None:
    """Place the spheres `members` (one size class) among the accepted ones (in place)."""
    rmax_c = float(r[members].max())
    todo = members
    for _ in range(batch_rounds):
        if todo.size == 0 or todo.size < 0.002 * n:
            break
        x = lo[todo, None] + rng.random((todo.size, 3)) * span[todo, None]
        if periodic:
            x = wrap(x, 0.0, side, True)
        bad = np.zeros(todo.size, bool)
        if accepted.any():
            acc = np.flatnonzero(accepted)
            reach = rmax_c + float(r[acc].max())
            i, _ = _overlapping(x, r[todo], pos[acc], r[acc], side, periodic, reach)
            bad[i] = True
        # within the batch: of two overlapping candidates the lower-priority one redraws
        i, j = _overlapping(x, r[todo], x, r[todo], side, periodic, 2.0 * rmax_c)
        keep = i != j
        i, j = i[keep], j[keep]
        loser = np.where(rank[todo[i]] > rank[todo[j]], i, j)
        bad[loser] = True
        ok = ~bad
        pos[todo[ok]] = x[ok]
        accepted[todo[ok]] = True
        todo = todo[bad]
    if todo.size == 0:
        return
    # the rest one by one, by priority, many trials at once
    box = side if periodic else None
    acc = np.flatnonzero(accepted)
    tree = cKDTree(pos[acc], boxsize=box) if acc.size else None
    reach = rmax_c + (float(r[acc].max()) if acc.size else 0.0)
    new: list[int] = []
    batch = 64
    for k in todo[np.argsort(rank[todo])]:
        for _ in range(max(1, max_tries // batch)):
            x = lo[k] + rng.random((batch, 3)) * span[k]
            if periodic:
                x = wrap(x, 0.0, side, True)
            free = np.ones(batch, bool)
            if tree is not None:
                for c, nb in enumerate(tree.query_ball_point(x, reach)):
                    if nb:
                        d = pos[acc[nb]] - x[c]
                        if periodic:
                            d = minimum_image(d, side, True)
                        free[c] = not np.any(np.einsum("ij,ij->i", d, d) < (r[acc[nb]] + r[k])**2)
            if new:
                d = pos[new][None, :, :] - x[:, None, :]
                if periodic:
                    d = minimum_image(d, side, True)
                free &= ~np.any(np.einsum("cij,cij->ci", d, d) < (r[new] + r[k]) ** 2, axis=1)
            if free.any():
                pos[k] = x[np.flatnonzero(free)[0]]
                new.append(int(k))
                break
        else:
            raise CloudError(
                f"no free place for sphere {int(accepted.sum()) + len(new) + 1} of {n} "
                f"(radius {r[k]:.3g} m) after {max_tries} trials: lower "
                "packing.initial_solid_fraction")
    accepted[new] = True
