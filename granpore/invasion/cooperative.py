"""Cooperative imbibition: pendular rings, meniscus merger and snap-off -- the specification.

Status. This module is the specification the engine will implement. What is built and
tested today is the geometry it needs (`granpore.invasion.ring_geometry`: rings in the
toroidal approximation, their gap limit and volume, the face menisci and the critical
curvatures (a)-(d) below, vectorised over all units). The event engine that applies these
rules (thresholds that depend on the neighbours' phases, with exact trapping) is NOT built
yet; nothing in the drainage/imbibition engines, the scene or the CLI uses this module, so
every curve is today's curve. Work in progress: `cooperative_reference` is a naive oracle of
these rules for primary imbibition (no ring water in S, no main imbibition), tested only
against today's naive imbibition with every mechanism off.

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
  connected water body (a water unit, a bottom reservoir unit, or a filled throat) and (ii)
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
  water body reaches the edge again, as in primary imbibition). These residual rings are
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

2. Ring water in the saturation
-------------------------------
Decision: ring water counts in S (switchable, off = today). The toroidal volume V(e, kappa)
of each existing ring is taken from the void of the units around its edge in proportion to
their dihedral angles at e (exact for a toroid: a unit's two faces through e are planes
through the ring's axis); the shares of a ring around an interior edge sum to V. Only air
units count ring shares (a water unit already counts its whole void); a unit's ring water
is capped at its void (the cap should never bind: (a), (c) or (d) act first). The caps of
face menisci bulging into air units are not counted (as today). Reservoir units do not
count (as today). Drainage then also ends with ring water in its drained units, so with the
switch on the drainage curve's low-S end rises by the ring water of the contacts.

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

4. Engine (to be built)
-----------------------
Thresholds that depend on neighbours' phases enter one max-heap of unit events (fill by
(a)-(c)) and throat events (close by (d)), keyed by kappa; lazy invalidation: an entry
carries the version of its unit/throat and is dropped when popped stale; a phase change of
a unit or throat re-pushes the thresholds of the units and throats sharing its edges and
faces. The geometry is computed once per network and contact angle (the critical kappa of
every criterion assumes its preconditions hold); the engine only decides which
preconditions hold. Map throats to unit faces with `ring_geometry.throat_faces`, and give
edges a global identity by (sphere ids, relative periodic shift).

Trapping. The present engine's invasion-percolation run ignores the trapping it creates and
repairs it by a reverse-time union-find (Sheppard et al. 1999): exact because a trapped
defender unit, enclosed by the invader, changes nobody else's threshold. With cooperation
that is no longer true: a unit that would have filled puts rings on its edges and water on
its faces, raising its neighbours' thresholds, and snap-off cuts air paths. So the run must
know trapping when each event happens: either forward (after each fill or throat closure,
a bounded bidirectional search decides whether the air neighbours still reach the top
reservoir; exact fall-back by relabelling) or the present engine's verify-and-restart loop
(replay, find the first event whose unit was trapped, block it, restart from there). Either
keeps the reverse-time union-find as the final exact check. A naive relabelling oracle (a
new module beside `invasion/reference.py`) recomputes every threshold and every air cluster
after each event; the two must agree on random small networks with every switch on, with
ties resolved as today (equal thresholds form one level). Every switch off dispatches to
today's engine, so the curves are today's bit for bit. Target O(N log N); within 2x today's
imbibition time.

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

__all__: list[str] = []
