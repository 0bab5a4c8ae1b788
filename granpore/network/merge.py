"""Merged pores: group the pore units (tetrahedra) that split one pore into a single pore.

The regular triangulation subdivides a large pore into several units (Sweijen et al. 2016,
Sect. 2.2.2): the four tetrahedra of an FCC octahedral hole, the five or six of a simple-cubic
cell. Treating each unit as a pore traps air in clusters of a few units that are, physically,
parts of one pore. `merge_pores` joins neighbouring units under a geometric criterion and
returns a `PoreNetwork` whose pores are the merged groups; every invasion process and protocol
runs on it unchanged.

Criteria (one constant each; ``MergeSpec.parse("throat:0.85")``):

``throat`` (default constant 0.85)
    merge units i and j across throat ij when r_ij >= c min(r_i, r_j): the throat is nearly as
    wide as the smaller body, so no capillary barrier separates them (Al-Raoush, Thompson &
    Willson 2003 merge on the same idea; Yade's ``mergeCells`` on r_ij / (chi V^(1/3))).
    On lattices of equal touching spheres the ratios are (R the sphere radius, independent
    check in tests/network/test_merge.py): BCC every throat 0.772 (r_ij = 0.2247 R, r_i =
    0.2910 R); FCC tetrahedral-to-octahedral face 0.689 and the faces inside an octahedral hole
    1; simple cubic the faces inside a cube 0.865 and 1, the cube faces 0.566. Any
    0.772 < c <= 0.865 merges each SC cube into one pore and each FCC octahedron into one
    pore, keeps FCC tetrahedral holes single and BCC unmerged. The default 0.85 is the
    most conservative round value of that interval (fewest merges that the lattices demand,
    1.7 % below the SC bound so that rounding of a lattice cannot split a cube).
``overlap`` (default constant 1.0)
    merge when the inscribed spheres overlap: |c_i - c_j| < f (r_i + r_j), f the constant.
    SC cubes and FCC octahedra: their units share one tangent sphere (distance 0); FCC
    tetrahedral-octahedral neighbours are 1.22 R apart with r_i + r_j = 0.64 R, BCC
    neighbours 0.354 a = 0.816 R apart with r_i + r_j = 0.582 R (ratio 1.40): every
    0 < f < 1.40 gives the lattice answers; f = 1 is the plain geometric statement (the
    spheres overlap). Needs the packing (the sphere centres); units with a wall vertex have no
    centre here and are not merged by this criterion.
``none``
    no merging: the unit network itself (`merge_pores` returns it unchanged).

Guards against percolating merges:
  * only units of the same class merge: internal with internal, and units that are neither
    reservoir nor internal (lateral wall units, the 'layer' exclusion) among themselves; a
    unit with a wall vertex only with another such unit. Reservoir units never merge, so a
    merged pore never holds a reservoir unit and never joins the two reservoirs, and the
    saturation keeps its denominator (the same internal void).
  * a pore has at most ``max_units`` units (default 20, Yade's cap): the accepted throats are
    joined strongest first (largest ratio r_ij / min(r_i, r_j), or (r_i + r_j) / |c_i - c_j|),
    a join that would exceed the cap is refused (Kruskal-style union-find). The largest
    single void of an equal-sphere packing, the SC cube, is 5-6 units; 20 leaves room for the
    irregular pores of random packs and stops a chain of wide throats from growing a
    sample-spanning pore (the probe of issue 11 found 55-99 % of the void in one pore without
    a cap at c <= 0.8). ``metadata["merge"]`` reports the largest pore's share of the internal
    void and the units-per-pore statistics.

A merged pore: its units (``unit_pore``, the pore of every unit; ``pore_units()`` as CSR),
volume = the sum of its units' void, role and isolation of its units (all equal), any number
of neighbours, its imbibition radius ``body_radius``: "max" (default) the largest inscribed
sphere of its units, or "sphere" the radius of the sphere of its void volume (3V/4 pi)^(1/3)
(an upper bound in the spirit of Yade's chi V^(1/3)). Internal throats disappear; the other
throats are kept with their own radii. Two pores that share several faces keep them all as
parallel throats (``parallel="all"``, default): every threshold is per throat, and the
invasion takes the easiest, so this equals keeping only the widest face for the ``paper``
preset (tested) while losing nothing for presets that rank faces differently (MS-P);
``parallel="widest"`` keeps one throat per pair (largest r_ij).

pore_spheres / pore_shift / pore_centre of a merged pore are those of its representative unit
(the member with the largest r_i, ties to the lowest unit index), pore_centre moved to the
volume-weighted centre of its units (minimum image); the unit network's pore_spheres and
pore_shift are kept as ``unit_spheres`` / ``unit_shift`` for the VTK export (one cell per
unit, tagged with its pore), and ``throat_units`` names the unit on each side of every kept
throat (the face geometry of cooperative imbibition).

Units: metres, m^3. Vectorised: the candidate scores are numpy; the capped union-find is one
compiled pass over the accepted throats in score order (O(T log T) for the sort).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from .core import NetworkError, PoreNetwork

CRITERIA = {"throat": 0.85, "overlap": 1.0, "none": None}
MAX_UNITS = 20
BODY_RADII = ("max", "sphere")
PARALLEL = ("all", "widest")


@dataclass(frozen=True)
class MergeSpec:
    """A merge criterion with its constant (``"throat:0.85"``, ``"overlap"``, ``"none"``)."""

    criterion: str = "none"
    constant: float | None = None
    max_units: int = MAX_UNITS
    body_radius: str = "max"
    parallel: str = "all"

    def __post_init__(self) -> None:
        if self.criterion not in CRITERIA:
            raise ValueError(f"merge: {self.criterion!r}, allowed "
                             f"{', '.join(CRITERIA)} (optionally CRITERION:CONSTANT)")
        if self.criterion == "none":
            if self.constant is not None:
                raise ValueError(f"merge: 'none:{self.constant}', allowed 'none' without a "
                                 "constant")
        else:
            c = CRITERIA[self.criterion] if self.constant is None else self.constant
            if isinstance(c, bool) or not isinstance(c, int | float) or not np.isfinite(c) \
                    or c <= 0:
                raise ValueError(f"merge: {self.criterion}:{c!r}, allowed a constant > 0")
            object.__setattr__(self, "constant", float(c))
        if isinstance(self.max_units, bool) or not isinstance(self.max_units, int | np.integer) \
                or self.max_units < 1:
            raise ValueError(f"merge max_units: {self.max_units!r}, allowed an integer >= 1")
        if self.body_radius not in BODY_RADII:
            raise ValueError(f"merge body_radius: {self.body_radius!r}, allowed "
                             f"{', '.join(BODY_RADII)}")
        if self.parallel not in PARALLEL:
            raise ValueError(f"merge parallel: {self.parallel!r}, allowed "
                             f"{', '.join(PARALLEL)}")

    @classmethod
    def parse(cls, text: str | MergeSpec | None, **kw) -> MergeSpec:
        """``"throat"``, ``"throat:0.9"``, ``"overlap:1"``, ``"none"`` (None: none)."""
        if isinstance(text, MergeSpec):
            return text
        if text is None:
            return cls("none", **kw)
        if not isinstance(text, str):
            raise ValueError(f"merge: {text!r}, allowed a string CRITERION[:CONSTANT] with "
                             f"CRITERION one of {', '.join(CRITERIA)}")
        name, _, const = text.strip().partition(":")
        name = name.strip().lower()
        if name not in CRITERIA:
            raise ValueError(f"merge: {text!r}, allowed {', '.join(CRITERIA)} "
                             "(optionally CRITERION:CONSTANT, e.g. 'throat:0.85')")
        if const.strip() == "":
            return cls(name, **kw)
        try:
            c = float(const)
        except ValueError:
            raise ValueError(f"merge: {text!r}: constant {const!r} is not a number") from None
        return cls(name, c, **kw)

    @property
    def active(self) -> bool:
        return self.criterion != "none"

    @property
    def label(self) -> str:
        """Canonical text ("none", "throat:0.85", ...): the cache key and the scene value."""
        return "none" if not self.active else f"{self.criterion}:{self.constant:g}"

    def key(self) -> dict:
        """Everything the merged network depends on (for the stage cache key)."""
        return {"criterion": self.criterion, "constant": self.constant,
                "max_units": int(self.max_units), "body_radius": self.body_radius,
                "parallel": self.parallel}


# ----------------------------------------------------------------------------- geometry
def inscribed_centres(network: PoreNetwork, packing) -> np.ndarray:
    """(M, 3) [m] centre of each unit's inscribed (tangent) sphere, in the unit's own frame
    (wrapped packing position + pore_shift x box lengths); NaN for units with a wall vertex or
    without a tangent sphere. The root is chosen as in the network build (centre inside the
    tetrahedron, else nearest to it), so its radius is the unit's r_i."""
    from . import geometry as geo

    ids = network.pore_spheres
    m = network.n_pores
    out = np.full((m, 3), np.nan)
    pk = packing.wrapped()
    if ids.size and ids.max() >= pk.n:
        raise NetworkError(f"packing: {pk.n} spheres, but the network uses sphere id "
                           f"{int(ids.max())}: not the packing it was built from")
    rows = np.flatnonzero((ids >= 0).all(1))
    if rows.size == 0:
        return out
    sh = network.pore_shift
    sh = np.zeros(ids.shape + (3,), np.int8) if sh is None else sh
    x = pk.positions[ids[rows]] + sh[rows] * pk.lengths
    r = pk.radii[ids[rows]]
    cen, rho = geo._tangent_roots(x, r)
    _, c, found, _ = geo._pick_root(cen, rho, x)
    c[~found] = np.nan
    out[rows] = c
    return out


def _candidates(network: PoreNetwork, spec: MergeSpec, packing):
    """(throat ids, score) of the throats the criterion accepts, strongest first."""
    a, b = network.throat_pores[:, 0], network.throat_pores[:, 1]
    wall = (network.pore_spheres < 0).any(1)
    res = network.pore_top | network.pore_bottom
    ok = ((network.throat_radius > 0) & ~res[a] & ~res[b]
          & (network.pore_internal[a] == network.pore_internal[b]) & (wall[a] == wall[b]))
    t = np.flatnonzero(ok)
    if spec.criterion == "throat":
        rp = network.require("pore_radius")
        small = np.minimum(rp[a[t]], rp[b[t]])
        rt = network.throat_radius[t]
        with np.errstate(divide="ignore"):
            score = np.where(small > 0, rt / np.where(small > 0, small, 1.0), np.inf)
        keep = score >= spec.constant * (1.0 - 1e-12)
    else:
        if packing is None:
            raise NetworkError("merge 'overlap': needs the packing the network was built from "
                               "(merge_pores(network, 'overlap', packing=packing))")
        from ..periodic import minimum_image

        rp = network.require("pore_radius")
        c = inscribed_centres(network, packing)
        meta = network.metadata
        lengths = np.asarray(meta["box_upper"], float) - np.asarray(meta["box_lower"], float)
        d = minimum_image(c[b[t]] - c[a[t]], lengths, np.asarray(meta["periodic"], bool))
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        rsum = rp[a[t]] + rp[b[t]]
        with np.errstate(divide="ignore", invalid="ignore"):
            score = np.where(dist > 0, rsum / dist, np.inf)
        keep = np.isfinite(dist) & (dist < spec.constant * rsum)
    t, score = t[keep], score[keep]
    order = np.lexsort((t, -score))            # strongest first; ties by throat index
    return t[order], score[order]


def _kruskal_kernel():
    from .._numba import njit

    @njit(cache=True)
    def capped_union(n, ea, eb, cap):
        parent = np.arange(n)
        size = np.ones(n, np.int64)
        refused = 0
        for k in range(ea.size):
            x = ea[k]
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            y = eb[k]
            while parent[y] != y:
                parent[y] = parent[parent[y]]
                y = parent[y]
            if x == y:
                continue
            if size[x] + size[y] > cap:
                refused += 1
                continue
            if size[x] < size[y] or (size[x] == size[y] and y < x):
                x, y = y, x
            parent[y] = x
            size[x] += size[y]
        for i in range(n):
            x = i
            while parent[x] != x:
                x = parent[x]
            parent[i] = x
        return parent, refused

    return capped_union


_KERNEL = None


def unit_labels(network: PoreNetwork, spec: MergeSpec, packing=None) -> tuple[np.ndarray, dict]:
    """(M,) pore of each unit (pores numbered by their lowest unit index, so an unmerged
    network maps unit i to pore i) and a dict of counts (accepted, refused by the cap)."""
    global _KERNEL
    m = network.n_pores
    t, _ = _candidates(network, spec, packing)
    a = network.throat_pores[t, 0].astype(np.int64)
    b = network.throat_pores[t, 1].astype(np.int64)
    if t.size == 0:
        return np.arange(m, dtype=np.int64), {"accepted": 0, "refused_by_cap": 0}
    if _KERNEL is None:
        _KERNEL = _kruskal_kernel()
    root, refused = _KERNEL(m, a, b, int(spec.max_units))
    # number pores by their lowest member: first occurrence of each root in unit order
    first = np.full(m, m, dtype=np.int64)
    np.minimum.at(first, root, np.arange(m))
    is_first = first[root] == np.arange(m)
    new_id = np.cumsum(is_first) - 1
    labels = new_id[first[root]]
    return labels.astype(np.int64), {"accepted": int(t.size), "refused_by_cap": int(refused)}


# ----------------------------------------------------------------------------- merge
def merge_pores(network: PoreNetwork, criterion: str | MergeSpec = "throat",
                constant: float | None = None, *, packing=None, max_units: int = MAX_UNITS,
                body_radius: str = "max", parallel: str = "all") -> PoreNetwork:
    """The network whose pores are groups of units merged under `criterion`.

    Parameters
    ----------
    network : PoreNetwork
        A unit network (`build_network`, with pore_radius=True).
    criterion : str or MergeSpec
        "throat" (r_ij >= c min(r_i, r_j), default c = 0.85), "overlap" (inscribed spheres
        overlap, |c_i - c_j| < f (r_i + r_j), default f = 1; needs `packing`) or "none";
        "throat:0.9" sets the constant in the text.
    constant : float, optional
        The criterion's constant (overrides one given in the text).
    packing : Packing, optional
        The packing the network was built from (the overlap criterion only).
    max_units : int
        Cap on the units of one pore (default 20).
    body_radius : {"max", "sphere"}
        Imbibition radius of a merged pore: the largest member r_i, or (3V/4 pi)^(1/3).
    parallel : {"all", "widest"}
        Keep every face two pores share as a parallel throat, or only the widest.

    Returns
    -------
    PoreNetwork
        `network` itself for criterion "none"; otherwise a new network with ``unit_pore`` set
        (the identity when no throat is accepted: then every array equals the unit network's)
        and ``metadata["merge"]`` (criterion, constant, counts, units per pore, largest
        pore's share of the internal void, time [s]).

    References
    ----------
    Al-Raoush, Thompson & Willson (2003), Soil Sci. Soc. Am. J. 67:1687-1700; Sweijen et al.
    (2016), Transport in Porous Media 113:207-226 (Sect. 2.2.2).
    """
    t0 = time.perf_counter()
    if isinstance(criterion, MergeSpec):
        spec = criterion
    else:
        spec = MergeSpec.parse(criterion, max_units=max_units, body_radius=body_radius,
                               parallel=parallel)
        if constant is not None:
            spec = MergeSpec(spec.criterion, constant, spec.max_units, spec.body_radius,
                             spec.parallel)
    if not isinstance(network, PoreNetwork):
        raise ValueError(f"network: {type(network).__name__}, allowed a PoreNetwork")
    if network.merged:
        raise NetworkError("merge_pores: the network is merged already; merge its unit "
                           "network")
    if not spec.active:
        return network
    labels, counts = unit_labels(network, spec, packing)
    n = int(labels.max()) + 1 if labels.size else 0
    return _assemble(network, labels, n, spec, counts, t0)


def _assemble(net: PoreNetwork, labels: np.ndarray, n: int, spec: MergeSpec, counts: dict,
              t0: float) -> PoreNetwork:
    m = net.n_pores
    rp = net.pore_radius
    vol = np.bincount(labels, weights=net.pore_volume, minlength=n)
    # representative: largest r_i, ties to the lowest unit index
    key_r = rp if rp is not None else net.pore_volume
    order = np.lexsort((np.arange(m), -key_r, labels))
    first_in = np.r_[True, labels[order][1:] != labels[order][:-1]]
    rep = order[first_in]                       # rep[p] is pore p's representative unit
    if rp is None:
        radius = None
    elif spec.body_radius == "max":
        radius = rp[rep].copy()
    else:
        radius = (3.0 * vol / (4.0 * np.pi)) ** (1.0 / 3.0)
        single = np.bincount(labels, minlength=n) == 1
        radius[single] = rp[rep[single]]
    centre = None
    if net.pore_centre is not None:
        centre = _volume_centres(net, labels, rep, n)

    a, b = labels[net.throat_pores[:, 0]], labels[net.throat_pores[:, 1]]
    keep = a != b
    if spec.parallel == "widest":
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        idx = np.flatnonzero(keep)
        o = np.lexsort((idx, -net.throat_radius[idx], hi[idx], lo[idx]))
        idx = idx[o]
        firsts = np.r_[True, (lo[idx][1:] != lo[idx][:-1]) | (hi[idx][1:] != hi[idx][:-1])]
        keep = np.zeros_like(keep)
        keep[idx[firsts]] = True
    tk = np.flatnonzero(keep)

    def sub(v):
        return None if v is None else v[tk]

    per = np.bincount(labels, minlength=n)
    internal = net.pore_internal[rep]
    ivol = vol[internal]
    tot = float(net.pore_volume[net.pore_internal].sum())
    big = int(np.argmax(np.where(internal, vol, -1.0))) if internal.any() else 0
    meta = dict(net.metadata)
    merge_meta = {
        **spec.key(), "label": spec.label, "n_units": m, "n_pores": n,
        "n_throats_unit": net.n_throats, "n_throats": int(tk.size),
        "n_internal_pores": int(internal.sum()),
        "units_per_pore_mean": float(m / n),
        "units_per_internal_pore_mean": float(net.pore_internal.sum() / max(internal.sum(), 1)),
        "units_per_pore_max": int(per.max()),
        "units_per_pore_hist": np.bincount(per).tolist(),
        "merged_pores": int((per > 1).sum()),
        "pores_at_cap": int((per >= spec.max_units).sum()) if spec.max_units > 1 else 0,
        "units_in_pores_at_cap": float(per[per >= spec.max_units].sum() / m)
        if spec.max_units > 1 else 0.0,
        "units_in_merged_pores": int(per[per > 1].sum()),
        "largest_pore_share": float(ivol.max() / tot) if ivol.size and tot > 0 else 0.0,
        "largest_pore_units": int(per[big]),
        "accepted_throats": counts["accepted"], "refused_by_cap": counts["refused_by_cap"],
        "internal_void": tot,
        "volume_error": float(abs(vol.sum() - net.pore_volume.sum())
                              / max(net.pore_volume.sum(), 1e-300)),
        "time_s": time.perf_counter() - t0,
    }
    meta["merge"] = merge_meta
    return PoreNetwork(
        pore_spheres=net.pore_spheres[rep], pore_volume=vol, pore_internal=internal,
        pore_top=net.pore_top[rep], pore_bottom=net.pore_bottom[rep],
        throat_pores=np.column_stack([a[tk], b[tk]]), throat_spheres=net.throat_spheres[tk],
        throat_radius=net.throat_radius[tk], pore_radius=radius,
        throat_radius_msp=sub(net.throat_radius_msp),
        pore_isolated=None if net.pore_isolated is None else net.pore_isolated[rep],
        pore_centre=centre, throat_centre=sub(net.throat_centre),
        throat_area=sub(net.throat_area),
        pore_shift=None if net.pore_shift is None else net.pore_shift[rep],
        hidden_spheres=net.hidden_spheres, unit_pore=labels, unit_spheres=net.pore_spheres,
        unit_shift=net.pore_shift, throat_units=net.throat_pores[tk], metadata=meta)


def _volume_centres(net: PoreNetwork, labels, rep, n) -> np.ndarray:
    """Volume-weighted centre of each pore's units, each unit taken at its minimum image
    from the pore's representative (a pore may straddle a periodic face)."""
    from ..periodic import minimum_image

    c = net.pore_centre
    meta = net.metadata
    d = c - c[rep[labels]]
    if "box_lower" in meta and "periodic" in meta:
        lengths = np.asarray(meta["box_upper"], float) - np.asarray(meta["box_lower"], float)
        per = np.asarray(meta["periodic"], bool).copy()
        per[2] = False          # the z column is cut: units of one pore never cross it
        d = minimum_image(d, lengths, per)
    w = np.where(net.pore_volume > 0, net.pore_volume, 0.0)
    wsum = np.bincount(labels, weights=w, minlength=n)
    out = c[rep].copy()
    for k in range(3):
        s = np.bincount(labels, weights=w * d[:, k], minlength=n)
        out[:, k] += np.where(wsum > 0, s / np.where(wsum > 0, wsum, 1.0), 0.0)
    return out


def merge_summary(network: PoreNetwork) -> dict:
    """The merge statistics of a merged network (``metadata["merge"]``), {} for a unit one."""
    return dict(network.metadata.get("merge", {})) if network.merged else {}
