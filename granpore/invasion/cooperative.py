"""Cooperative imbibition: pendular rings, meniscus merger and snap-off -- the specification.

Layout. This module states the rules and holds the public pieces: `parse_mechanisms`,
`cooperative_geometry` (the per-unit critical curvatures from `ring_geometry`, computed once
per network and contact angle) and `CooperativeGeometry`. The event engine is
`_coop_engine` (numba), driven by `cooperative_engine.cooperative_imbibition`, which
``imbibition(..., cooperative=..., geometry=...)`` calls; `cooperative_reference` is its
naive oracle (every threshold and both phases' clusters recomputed after every round).
Every mechanism off dispatches to today's engine, so those curves are today's bit for bit.

Notation. kappa = Pc / gamma [1/m] is the curvature the capillary pressure imposes (Pc =
P_air - P_water); theta [rad] is the contact angle through the water (in imbibition the
advancing angle; 0 <= theta < 90 degrees); an edge is a pair of spheres of a unit (its
6 edges), a face a throat (3 spheres), a unit a tetrahedron (4 spheres). A water body is a
water-filled unit or a water-filled throat; it is connected when a chain of water bodies
links it to the water reservoir.

1. Where rings exist
--------------------
Decision: on smooth spheres a ring is fed only through water it touches; there are no
films on dry grains and no condensation.

* Primary imbibition (from dry). A ring exists on edge e at kappa iff (i) e is an edge of a
  water body (a water unit or bottom reservoir unit, linked to the reservoir or not, or a
  filled throat) and (ii)
  kappa <= kappa_max(e), the ring's existence limit. Its curvature is the reservoir's kappa
  (quasi-static). A ring wraps its edge, so it lies in every unit around e: water entering
  one unit puts rings on its 6 edges, and so into every unit sharing one of them -- this is
  the whole mechanism of cooperation. Rings do not spread along the grains by themselves:
  a ring appears on an edge only when a water body reaches that edge.
  Why: the only water in a dry pack is the water that has invaded; a contact wetted by a
  filled unit carries that unit's water round the contact (the ring is the part of the same
  water body that lies in the neighbouring units' wedges).
* Gapped edges (d > R1 + R2). A toroidal ring between separated spheres exists only on the
  stable branch of its family, where its volume grows as kappa falls; along the family
  kappa rises from -inf (neck radius r2 -> 0) to a maximum kappa_max and falls beyond, so
  a ring needs kappa <= kappa_max(d, R1, R2, theta): the curvature-dependent gap limit.
  Touching and overlapping pairs have kappa_max = +inf (DEM overlaps: the ring starts at the
  overlap circle). Decision: a gapped edge of a water body holds a ring only below its gap
  limit; when kappa falls through kappa_max the ring forms then (it is already in contact
  with the water body at the edge). Measured with the geometry: for equal spheres at
  theta = 0, kappa_max = 0 exactly at d = 4R/sqrt(3) (a gap of 0.309 R, the BCC cube edge),
  so wider gaps hold no ring at any Pc > 0; a gap of 0.3 R has kappa_max = 0.0764 / R.
* Main imbibition (after primary drainage). Decision: every edge that carried water at the
  end of the drainage keeps a ring: the edges of the remaining water units, every touching
  or overlapping edge (a contact's wedge never empties at finite Pc), and the gapped edges
  whose gap limit was never exceeded during the drainage (a ring on a gapped edge ruptures
  when kappa rises above kappa_max and does not re-form from films; it re-forms only when a
  water body reaches the edge again, as in primary imbibition; the gap limit is taken at
  the drainage's receding angle (the initial Curve's, else the convention's), where the
  rings formed, the drainage's largest Pc from the initial Curve or a State's pc; with
  neither, only the contacts keep rings). These residual rings are
  held at the current kappa through the wetting films (the capillary-equilibrium limit of
  ring-based pore-scale models: over the equilibration times of measured curves, hours to
  days, film flow equalises the rings' pressure), so they grow as Pc falls and
  cooperative filling and snap-off act throughout the sample. Trapped-water units keep
  today's rule (not a source for (a) until the water front reaches them); their edges carry
  rings like any other. Rejected alternative (kept for a possible switch): isolated rings at
  frozen volume -- it makes main imbibition non-cooperative away from the front, against
  the film-connected equilibrium the experiments approach.
* Walls. Rings between a sphere and a flat wall are the R2 -> inf limit of the same
  construction; not built: units with a wall vertex take no ring and no cooperative event.
  Those units are reservoirs or boundary units (in no saturation) and an interior unit has
  no wall edge, so this acts only through how boundary units fill; a throat between an
  interior and a wall unit takes its ring merger (d) from the interior side.

2. Ring water in the saturation
-------------------------------
Decision: ring water counts in S when asked (switch ``ring_water``, off = today's S; built
in `granpore.invasion.ring_water`). The toroidal volume V(e, kappa) of each existing ring is
taken from the void of the units around its edge in proportion to their dihedral angles at
e (exact for a toroid: a unit's two faces through e are planes through the ring's axis);
only air units count ring shares (a water unit already counts its whole void); reservoir
units do not count (as today). In a unit whose air is trapped the ring water keeps its
value at the trapping point: trapped air is incompressible, so the water around it cannot
grow as Pc falls. Drainage counts the rings of every drained unit (a gapped ring ruptures
where kappa passes its limit), so with the switch on the drainage curve's low-S end rises
by the ring water of the contacts, and the main imbibition starts from the same S. The
caps of face menisci bulging into air units are not counted (as today). The per-unit cap at
the void is not imposed; the ring water's share of the void of the air units left at the
end is reported.

3. The filling criteria and what each fills
-------------------------------------------
Geometry: the face meniscus is a sphere of radius rho = 2 / kappa meeting the face's three
spheres at theta, centred on the air side (Mason & Mellor 1995; Gladkikh & Bryant 2005);
two interfaces touch where their contact zones on a sphere they share meet (for rings: the
ring on edge (a, b) lies in the cone at S_a of half-angle beta_a, so two rings at a touch
exactly when their filling angles sum to the angle between their edges).

(a) Haines: a face meniscus touches the opposite sphere -- the ball meeting all four
    spheres at theta (theta = 0: the inscribed sphere, kappa = 2 / r_i). Fills the UNIT,
    from any face with connected water behind it (a water unit or a filled throat).
    Decision: with cooperation on, (a) stays the preset's body criterion (paper:
    2 / max(r_i, r_ij)), so switching cooperation on adds mechanisms and changes nothing
    else; the geometric (a) of `ring_geometry` is its contact-angle form.
(b) Two face menisci of one unit touch (the two faces through an edge both have water
    behind them). Fills the UNIT (Blunt's I2: the air between two advancing menisci has no
    stable position). Found with the geometry: at theta = 0 the contact zones are points
    and two menisci meet only where both meet all four spheres, i.e. (b) coincides with (a)
    in a tetrahedron; it adds filling only at theta > 0 (and on merged pores).
(c) A face meniscus touches an edge ring: the meniscus of face f (water behind f) reaches,
    on sphere k of f, the ring on edge (k, l), l the unit's fourth vertex (that ring exists
    only if a water body holds edge (k, l): cooperation). Fills the UNIT (Gladkikh & Bryant
    2005: the meniscus and the ring coalesce and the air is displaced). Example: simple
    cubic lattice, (c) occurs in some units at kappa R = 3.1505, above their (a) at 2.7321.
(d) The rings on a face's edges touch (merger at a corner of the face). Fills the THROAT
    only: the merged rings span the window (their curvature at the merger, e.g. 0.707 / R
    on a square SC face, is far below the throat's own 2 / r_ij, so no air passage can stand
    in it). Between two air units this is SNAP-OFF: the air is cut in that throat. The
    filled throat is a water body: its three edges carry rings and it is a water face for
    both units (so (a)-(c) can follow from it). Between an air unit and a water body nothing
    changes (the face already holds the meniscus). Decision: the first merger of a face
    (its largest corner kappa) closes it; for faces of equal rings all corners agree.
Precedence: a unit fills at the largest threshold among the enabled criteria whose
preconditions hold (they depend on the neighbours' phases, so thresholds change when a
neighbour fills or a throat closes).

Trapping: a unit fills only while its air is connected to the air reservoir through open
throats of air units (today's rule); a filled throat is closed to air. After a snap-off
the air clusters are relabelled; a cluster cut off from the top reservoir is trapped for
the rest of the process (incompressible, not dissolving: its volume stays air, 1 - S_max).
Snap-off can therefore only add trapping; (a)-(c) remove it by filling units earlier.

4. Engine
---------
`_coop_engine` (numba), driven by `cooperative_engine.cooperative_imbibition`:
* Candidates. Every threshold a pore or throat can have (body through each water face;
  (c) per face corner; (b) per edge; (d) per face corner of a throat) enters one max-heap
  once, when the change that makes it available happens: a pore filling (its edges get
  rings, its faces become water faces once its water is connected), a throat closing, a
  trapped-water cluster reconnecting. The geometry is computed once per network and contact
  angle (`cooperative_geometry`: the critical kappa of every criterion assuming its
  preconditions); the engine only decides which preconditions hold. Lazy invalidation: a
  popped entry whose pore is water or trapped, or whose throat is closed or has water on a
  side, is dropped (thresholds only become available, never change, so no decrease-key).
* Levels, as today's engine: the largest available threshold p opens a level; every event
  at exactly p is applied, also those that become available during the level; a pore fills
  in the level if any of its candidates equals p; entries above p that appear during the
  level (their Pc has passed) fire in the next level at the running minimum.
* Trapping, forward. The reverse-time union-find of today's engine is exact only because a
  trapped defender changes nobody's threshold; with cooperation a unit that would have
  filled puts rings on its edges and water on its faces, so the run must know trapping when
  each event happens. Every air pore linked to the top keeps a support level (a neighbour
  of lower level, down to a top pore); after every level only the pores whose support the
  changes took are checked, and those left unsupported are searched through: a piece that
  meets a supported pore is relinked, one that does not is cut off from the top reservoir
  (`_coop_engine`). A trapped piece stays trapped.
* Exactness is checked against the naive oracle `cooperative_reference` (every threshold
  and both phases' clusters recomputed after every round) on random networks, unit and
  merged, periodic and walled, primary and main imbibition, with every mechanism on and at
  theta = 0 and 30 degrees: the same points, phases and trapped masks.
* Every switch off dispatches to today's engine, so the curves are today's bit for bit;
  the kernel with every mechanism off also gives today's Pc points and phases bit for bit.
* Cost (benchmarks/cooperative.py, 4000 spheres): the geometry 6-8 network builds (once
  per network and angle; a merged network reuses its unit network's), the engine's tables
  a few tens of ms on its first run with a geometry; then the engine 0.55-0.9 times
  today's main imbibition (every mechanism set, unit and merged), 1.0-1.6 times its
  primary imbibition with (c), 1.4-1.8 times in primary imbibition with ring merger
  (1.7-2.0 for a run that grows its start's support tree) and 1.6-1.9 times there on
  merged pores (1.75-2.0), about 0.5 us per level, nearly all of it waiting on loads from
  tables larger than the cache, where today's reverse-time union-find spends about 0.3 us
  per unit; the aim was 2x.

References
----------
The mechanisms are named as in these works; the papers were not re-read for this module and
its geometry (`ring_geometry`) is derived independently, so where a choice above differs
from theirs it is this module's decision, stated with its reason.
Melrose, J. C. (1965). Wettability as related to capillary action in porous media. SPE
Journal 5:259-271 (pendular rings and their merger in regular packings).
Mason, G. & Mellor, D. W. (1995). Simulation of drainage and imbibition in a random packing
of equal spheres. J. Colloid Interface Sci. 176:214-225.
Gladkikh, M. & Bryant, S. (2005). Prediction of imbibition in unconsolidated granular
materials. J. Colloid Interface Sci. 288:526-539.
Blunt, M. J. (2017). Multiphase Flow in Permeable Media: A Pore-Scale Perspective.
Cambridge University Press (ch. 4: snap-off and cooperative pore filling I_n).
"""

from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from ..network.core import NetworkError, PoreNetwork  # noqa: E402

MECHANISMS = ("b", "c", "d")
# the mechanisms each preset switches on ("preset" in the scene / API)
PRESET_MECHANISMS = {"paper": (), "yade": (), "grains": MECHANISMS}

__all__ = ["MECHANISMS", "PRESET_MECHANISMS", "CooperativeGeometry", "cooperative_geometry",
           "mechanisms_label", "parse_mechanisms"]


def parse_mechanisms(value, preset: str | None = None) -> tuple[str, ...]:
    """The cooperative mechanisms named by `value`, in MECHANISMS order.

    ``None``, ``"none"`` or ``""``: none (today's imbibition); ``"all"``: (b), (c), (d);
    ``"c,d"`` or an iterable of letters: those; ``"preset"``: the preset's
    (`PRESET_MECHANISMS`, needs `preset`). ValueError naming the value otherwise.
    """
    if value is None:
        return ()
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "preset":       # a custom Convention: none
            return PRESET_MECHANISMS.get(getattr(preset, "name", preset), ())
        if text in ("", "none"):
            return ()
        if text == "all":
            return MECHANISMS
        items = [x.strip() for x in text.split(",")]
    else:
        items = [str(x).strip().lower() for x in value]
        if not items:
            return ()
    bad = [x for x in items if x not in MECHANISMS]
    if bad or not items:
        raise ValueError(f"cooperative: {value!r}, allowed 'none', 'all', 'preset' or a comma "
                         "list of b (two menisci), c (meniscus meets ring), d (ring merger, "
                         "snap-off)")
    return tuple(m for m in MECHANISMS if m in items)


def mechanisms_label(mech) -> str:
    """Canonical text of a mechanism tuple: "none" or e.g. "b,c,d"."""
    return ",".join(mech) if mech else "none"


@dataclass(eq=False)
class CooperativeGeometry:
    """The sphere geometry cooperative imbibition needs on one network, at one contact angle.

    Units are the tetrahedra of the unit network (a merged network's ``unit_pore`` groups them
    into its pores); edges are sphere pairs with a global id (sphere ids and their relative
    periodic image), so a ring is one object shared by every unit around its edge.

    theta_deg         advancing contact angle [degrees] the criteria were computed at
    unit_pore (U,)    pore of each unit
    edge_id (U, 6)    global edge id of each unit edge (``ring_geometry.EDGES`` order)
    edge_kappa_max (E,) gap limit kappa_max [1/m] of the ring on each edge (+inf touching)
    unit_throat (U, 4) throat at each unit face (FACES order), -1 none (hull, wall, inside a
                      merged pore)
    throat_unit, throat_face (T,) the unit and its face whose geometry each throat uses
    kb (U, 6), kc (U, 4, 3), kd (U, 4, 3)  critical kappa [1/m] of criteria (b), (c), (d)
                      (`ring_geometry`; NaN where the criterion does not occur)
    timings           seconds per part
    """

    theta_deg: float
    mechanisms: tuple[str, ...]
    n_pores: int
    n_throats: int
    unit_pore: np.ndarray
    edge_id: np.ndarray
    edge_kappa_max: np.ndarray
    unit_throat: np.ndarray
    throat_unit: np.ndarray
    throat_face: np.ndarray
    kb: np.ndarray
    kc: np.ndarray
    kd: np.ndarray
    timings: dict = field(default_factory=dict)
    unit_x: np.ndarray | None = None      # (U, 4, 3) sphere centres [m] of each unit
    unit_r: np.ndarray | None = None      # (U, 4) sphere radii [m]
    rings: object = None                  # ring_geometry.UnitRings (ring water), lazily

    def unit_rings(self, theta_deg: float | None = None):
        """The ring families of every unit edge (`ring_geometry.UnitRings`, one per sphere
        pair) at the geometry's contact angle, or at `theta_deg` [degrees] (the receding
        angle of a drainage); each computed once."""
        from .ring_geometry import UnitRings

        if theta_deg is None or theta_deg == self.theta_deg:
            if self.rings is None:
                self.rings = UnitRings(self.unit_x, self.unit_r,
                                       float(np.radians(self.theta_deg)), edge_id=self.edge_id)
            return self.rings
        other = self.__dict__.setdefault("_rings_at", {})
        if theta_deg not in other:
            other[theta_deg] = UnitRings(self.unit_x, self.unit_r, float(np.radians(theta_deg)),
                                         edge_id=self.edge_id)
        return other[theta_deg]

    def edge_kappa_max_at(self, theta_deg: float) -> np.ndarray:
        """(E,) gap limit kappa_max [1/m] of every edge's ring at contact angle `theta_deg`
        (`edge_kappa_max` at the geometry's own angle)."""
        if theta_deg == self.theta_deg:
            return self.edge_kappa_max
        return _edge_limits(self.unit_rings(theta_deg), self.edge_id,
                            self.edge_kappa_max.size)

    _ARRAYS = ("unit_pore", "edge_id", "edge_kappa_max", "unit_throat", "throat_unit",
               "throat_face", "kb", "kc", "kd", "unit_x", "unit_r")

    def __getstate__(self) -> dict:
        """Pickled (to a dask worker, say) without the engine's cached tables: they are
        per network, rebuilt where the geometry is used."""
        state = self.__dict__.copy()
        state.pop("_engine_tables", None)
        return state

    def save(self, path) -> Path:
        """Write to an .npz (the arrays and, as JSON text, the angle, the mechanisms, the
        network's size and the timings), through a temporary name; the ring families are
        not stored (recomputed when ring water asks for them)."""
        import json

        from .._atomic import write_npz

        arrays = {k: getattr(self, k) for k in self._ARRAYS if getattr(self, k) is not None}
        arrays["meta_json"] = np.array(json.dumps({
            "theta_deg": self.theta_deg, "mechanisms": list(self.mechanisms),
            "n_pores": self.n_pores, "n_throats": self.n_throats,
            "timings": self.timings, "layout": 1}))
        return write_npz(path, **arrays)

    @classmethod
    def load(cls, path) -> "CooperativeGeometry":
        """Read a geometry written by `save` (NetworkError if the file is not one)."""
        import json

        with np.load(path, allow_pickle=False) as z:
            missing = [k for k in (*cls._ARRAYS, "meta_json") if k not in z.files]
            if missing:
                raise NetworkError(f"{path}: not a cooperative geometry (missing {missing})")
            kw = {k: z[k] for k in cls._ARRAYS}
            meta = json.loads(str(z["meta_json"]))
        return cls(float(meta["theta_deg"]), tuple(meta["mechanisms"]), int(meta["n_pores"]),
                   int(meta["n_throats"]), **kw, timings=dict(meta["timings"]))

    def check(self, network: PoreNetwork, theta_deg: float, mech) -> None:
        """NetworkError/ValueError if this geometry was not computed for `network`, the
        contact angle `theta_deg` and (at least) the mechanisms `mech`."""
        if (self.n_pores, self.n_throats) != (network.n_pores, network.n_throats):
            raise NetworkError(f"geometry: computed for {self.n_pores} pores / "
                               f"{self.n_throats} throats, the network has "
                               f"{network.n_pores} / {network.n_throats}")
        if self.theta_deg != theta_deg:
            raise ValueError(f"geometry: computed at advancing angle {self.theta_deg} deg, "
                             f"the imbibition runs at {theta_deg} deg")
        missing = [m for m in mech if m not in self.mechanisms]
        if missing:
            raise ValueError(f"geometry: has no criterion {', '.join(missing)} (computed for "
                             f"{mechanisms_label(self.mechanisms)})")


def unit_edge_ids(spheres: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, int]:
    """(U, 6) global id of every unit edge and the number of edges: the sphere pair and its
    relative periodic image identify an edge; an edge with a wall vertex (negative id) is
    its unit's own. Vectorised (one np.unique)."""
    from .ring_geometry import EDGES

    spheres = np.asarray(spheres, np.int64)
    shift = np.asarray(shift, np.int64)
    u = spheres.shape[0]
    a = np.array([e[0] for e in EDGES])
    b = np.array([e[1] for e in EDGES])
    i, j = spheres[:, a], spheres[:, b]                       # (U, 6)
    rel = shift[:, b] - shift[:, a]                           # (U, 6, 3)
    # canonical orientation: smaller id first; equal ids (two images): the larger shift first
    flip = (i > j) | ((i == j) & _lex_less(rel))
    lo, hi = np.where(flip, j, i), np.where(flip, i, j)
    rel = np.where(flip[..., None], -rel, rel)
    wall = (i < 0) | (j < 0)
    own = -1 - np.arange(u * 6, dtype=np.int64).reshape(u, 6)
    lo = np.where(wall, own, lo)
    hi = np.where(wall, 0, hi)
    rel = np.where(wall[..., None], 0, rel)
    keys = np.concatenate([lo[..., None], hi[..., None], rel], axis=2).reshape(-1, 5)
    if not keys.size:
        return np.zeros((0, 6), np.int64), 0
    uniq, inv = np.unique(keys, axis=0, return_inverse=True)
    return inv.reshape(u, 6).astype(np.int64), int(uniq.shape[0])


def _lex_less(rel: np.ndarray) -> np.ndarray:
    """rel < -rel lexicographically over the last axis (so each pair picks one sign)."""
    neg = -rel
    out = np.zeros(rel.shape[:-1], bool)
    decided = np.zeros(rel.shape[:-1], bool)
    for k in range(rel.shape[-1]):
        lt, gt = rel[..., k] < neg[..., k], rel[..., k] > neg[..., k]
        out |= ~decided & lt
        decided |= lt | gt
    return out


def _units(network: PoreNetwork) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(unit spheres (U,4), unit shifts (U,4,3), unit_pore (U,), throat_units (T,2))."""
    if network.merged:
        if network.throat_units is None or network.unit_shift is None:
            raise NetworkError("merged network without throat_units/unit_shift (saved by an "
                               "older granpore): merge its unit network again")
        return (network.unit_spheres, network.unit_shift, network.unit_pore,
                network.throat_units)
    return (network.pore_spheres, network.require("pore_shift"),
            np.arange(network.n_pores, dtype=np.int64), network.throat_pores)


def _edge_limits(rings, eid: np.ndarray, n_edges: int) -> np.ndarray:
    """(E,) gap limit kappa_max [1/m] of each global edge from the unit edges' ring families
    (-inf where no ring exists)."""
    km = np.where(np.isnan(rings.kappa_max), -np.inf, rings.kappa_max)
    out = np.full(n_edges, -np.inf)
    np.maximum.at(out, eid.ravel(), km.ravel())
    return out


def _ring_mergers(X, R, th, rings, spheres, tunits, tf, side, good, throat_unit,
                  throat_face) -> np.ndarray:
    """(d) on the throat faces only, each computed once: on the throat's chosen side
    (throat_unit / throat_face), then copied to the same face of the interior unit on the
    other side, corner by corner (matched by sphere id). The merger of a face depends on its
    three spheres alone."""
    from .ring_geometry import FACES, ring_merger_curvature

    rows = np.flatnonzero(throat_unit >= 0)
    u0, f0 = throat_unit[rows], throat_face[rows]
    need = np.zeros((X.shape[0], 4), bool)
    need[u0, f0] = True
    kd = ring_merger_curvature(X, R, th, rings, faces=need)
    other = good[rows, 1 - side[rows]]
    rows, u0, f0 = rows[other], u0[other], f0[other]
    u1, f1 = tunits[rows, 1 - side[rows]], tf[rows, 1 - side[rows]]
    fv = np.asarray(FACES)
    s0 = np.asarray(spheres)[u0[:, None], fv[f0]]          # (n, 3) sphere ids at the corners
    s1 = np.asarray(spheres)[u1[:, None], fv[f1]]
    m0 = np.argmax(s1[:, :, None] == s0[:, None, :], axis=2)   # corner of side 0 per corner
    kd[u1[:, None], f1[:, None], np.arange(3)] = kd[u0[:, None], f0[:, None], m0]
    return kd


def cooperative_geometry(network: PoreNetwork, packing, *, advancing_angle_deg: float = 0.0,
                         mechanisms="all",
                         unit_geometry: CooperativeGeometry | None = None
                         ) -> CooperativeGeometry:
    """Compute the geometry of cooperative imbibition for `network` (unit or merged).

    Parameters
    ----------
    network : PoreNetwork
        Built from `packing` (``build_network``), merged or not (``merge_pores``).
    packing : Packing
        The sphere packing (centres [m], radii [m], box).
    advancing_angle_deg : float
        Advancing contact angle theta_a [degrees], 0 <= theta_a < 90.
    mechanisms : str or iterable
        The criteria to compute (`parse_mechanisms`). The ring families and their gap
        limits are computed whatever the criteria (ring water and the rings a main
        imbibition starts with need them).
    unit_geometry : CooperativeGeometry, optional
        The geometry of the same units at the same angle (e.g. of the unit network this
        merged network was merged from): its per-unit criteria are reused and only the
        throat-face maps are built (milliseconds instead of the ring geometry).

    Returns
    -------
    CooperativeGeometry
        Criteria (b)-(d) per unit, edge ids and gap limits, the throat-face maps.

    Notes
    -----
    The cost is that of `ring_geometry` (about 0.4 ms per unit on one core at 4000 spheres,
    some 12 network builds); it is computed once per network and angle and reused by every
    imbibition run on it.
    """
    import time

    from . import ring_geometry as rg
    from .contact_angle import check_angle

    theta_deg = check_angle("advancing_angle_deg", advancing_angle_deg)
    mech = parse_mechanisms(mechanisms)
    th = float(np.radians(theta_deg))
    t0 = time.perf_counter()
    spheres, shift, unit_pore, tunits = _units(network)
    X, R, _ = rg.unit_sphere_positions(spheres, shift, packing)
    tf = rg.match_throat_faces(spheres, tunits, network.throat_spheres)
    eid, n_edges = unit_edge_ids(spheres, shift)
    u = spheres.shape[0]
    # the side whose unit holds the throat's face, an interior unit (no wall vertex) first:
    # the face's ring merger (d) needs its three spheres only
    good = (tf >= 0) & np.all(np.asarray(spheres) >= 0, axis=1)[tunits]
    side = np.where(good[:, 0], 0, np.where(good[:, 1], 1, np.where(tf[:, 0] >= 0, 0, 1)))
    rows = np.arange(tf.shape[0])
    throat_unit = np.where(tf[rows, side] >= 0, tunits[rows, side], -1)
    throat_face = tf[rows, side]
    unit_throat = np.full((u, 4), -1, np.int64)
    for s in (0, 1):
        ok = tf[:, s] >= 0
        unit_throat[tunits[ok, s], tf[ok, s]] = np.flatnonzero(ok)
    timings = {"topology_s": time.perf_counter() - t0}
    if unit_geometry is not None:
        ug = unit_geometry
        if ug.edge_id.shape != eid.shape or not np.array_equal(ug.edge_id, eid) \
                or ug.theta_deg != theta_deg or not set(mech) <= set(ug.mechanisms):
            raise ValueError("unit_geometry: computed for other units, another angle or "
                             "fewer mechanisms than asked")
        return CooperativeGeometry(theta_deg, mech, network.n_pores, network.n_throats,
                                   np.ascontiguousarray(unit_pore, np.int64), eid,
                                   ug.edge_kappa_max, unit_throat,
                                   throat_unit.astype(np.int64), throat_face.astype(np.int64),
                                   ug.kb, ug.kc, ug.kd, {**timings, "reused": True},
                                   ug.unit_x, ug.unit_r, ug.rings)
    t = time.perf_counter()
    # the ring families always: besides (c) and (d), the gap limits decide which rings the
    # start of a main imbibition keeps, also for ring water without any mechanism
    rings = rg.UnitRings(X, R, th, edge_id=eid)
    kmax = _edge_limits(rings, eid, n_edges)
    timings["rings_s"] = time.perf_counter() - t
    nan3 = np.full((u, 4, 3), np.nan)
    parts = {}
    for name, fun, empty in (("b", lambda: rg.meniscus_meniscus_curvature(X, R, th),
                              np.full((u, 6), np.nan)),
                             ("c", lambda: rg.meniscus_ring_curvature(X, R, th, rings), nan3),
                             ("d", lambda: _ring_mergers(X, R, th, rings, spheres, tunits, tf,
                                                         side, good, throat_unit,
                                                         throat_face), nan3)):
        t = time.perf_counter()
        parts[name] = np.ascontiguousarray(fun() if name in mech else empty, np.float64)
        timings[f"{name}_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t0
    return CooperativeGeometry(theta_deg, mech, network.n_pores, network.n_throats,
                               np.ascontiguousarray(unit_pore, np.int64), eid, kmax,
                               unit_throat, throat_unit.astype(np.int64),
                               throat_face.astype(np.int64), parts["b"], parts["c"],
                               parts["d"], timings, X, R, rings)
