"""The `sweeps` protocol: the phase-update scheme of the paper's own code, switch by switch.

Sweijen et al. (2016) computed their curves with a Yade fork (github.com/ThomasSweijen/TPF,
``pkg/pfv/SoluteFlowEngine.cpp``: ``TPFaction``, ``drainageFunction``, ``imbibitionFunction``,
``imbibitionPoreFunction``, ``checkConnectivityNetwork``, ``getBulkSaturation``; throat radii
from ``computeEffectiveRadius`` in ``lib/triangulation/FlowBoundingSphere.ipp``). What that code
does, as read here (version read: commit 3d81d0e of SoluteFlowEngine.cpp and 2892779 of
FlowBoundingSphere.ipp, the versions the public index serves; see "Versions" below):

* At one Pc level it repeats *sweeps* until nothing changes. Reservoir connectivity of both
  phases is computed once, at the start of a sweep (``checkConnectivityNetwork``: a relaxation
  over all cells through *every* facet, whatever its radius).
* Imbibition is two passes per sweep. ``imbibitionFunction``: a water unit connected to the
  water reservoir gives an air neighbour connected to the air reservoir an *interface flag*
  (``hasInterface``) when the shared throat passes the throat test r_ij <= gamma/Pc.
  ``imbibitionPoreFunction``: every flagged unit whose body test r_i < gamma/Pc holds fills.
  The flag is cleared only when its unit fills: not when its air is cut off, not by drainage,
  not when the process changes. A flagged unit can therefore fill at a later (lower) Pc with
  no connectivity check at all. This contradicts step (5) of the paper's own Sect. 3.3 ("no
  displacement of disconnected blobs").
* Drainage (``drainageFunction``) loops over the cells in their storage order and drains a
  water neighbour that is connected to the water reservoir (flag from the sweep start) through
  a throat with r_ij > gamma/Pc *in place*: a unit drained earlier in the loop is already a
  source for later ones. The air side is tested only as "not water", so trapped air invades
  too (it matters for a main drainage that starts with trapped air: the paper's AGM curves).
* ``getBulkSaturation`` sums units with no wall vertex; wall units still carry connectivity.
  ``computeEffectiveRadius`` returns the inscribed throat radius with a minus sign when the face
  has a wall ("fictitious") vertex, so such faces always pass the imbibition flag test and
  never the drainage test. The test reads ``vertex(facetVertices[j][2]) ||
  vertex(facetVertices[j][1]) || vertex(facetVertices[j][2])``: slot 0 is never tested, so a
  wall vertex in the face's first slot keeps a positive radius. A face whose radius solves
  negative ("very rarely") gets radius 0: it passes the imbibition flag test (0 <= gamma/Pc),
  never drainage, and links phases like every facet.
* Radii are compared with ``surfaceTension / Pc``; the throat radius is the inscribed circle:
  in granpore's terms drainage gamma/r_ij and imbibition gamma/max(r_i, r_ij) (a throat test,
  then a body test). granpore's ``paper`` preset is the same up to the factor 2, which only
  rescales Pc (the saturations of a curve on levels taken from its own event range do not
  change); the ``yade`` preset uses the MS-P throat in drainage and r_i alone in imbibition.

Versions. The issue that asked for this protocol reports two stored versions: one of 15 Oct
2014 that sets a flag again every sweep (so a level never ends while a flagged unit waits for
its body test), and a head of 17 Nov 2014 that only flags units without a flag and stops a
level after 200 sweeps. The version the index serves here (3d81d0e) is the first kind: in
``imbibitionFunction`` the test ``hasInterface == false`` is on the *water* cell, not on the
neighbour being flagged, so an already flagged neighbour is flagged again and ``active`` set
again; ``TPFaction`` has no sweep cap (only the connectivity relaxation stops after 10,000
passes), and ``imbibitionPoreFunction`` does not set ``active`` (commented out). Three older
stored versions double-buffer the saturation (``saturationTEMP``: synchronous updates). A
version with a 200-sweep cap could not be opened here. This module follows the head as the
issue describes it: a sweep changes something when a unit changes phase or a unit without a
flag gets one; a level ends after a sweep that changes nothing, or at the cap. Re-flagging
changes no state, so the two readings end every level in the same state whenever that state
is reached within the cap (3d81d0e would then loop for ever: it cannot run as stored).

Where this reading differs from the one in the issue that asked for the protocol: (i) the
stored version that can be read is the re-flagging, uncapped kind (above); (ii) the
connectivity check links phases through every facet, closed ones included, and a facet whose
radius solves negative gets 0 and so always passes the imbibition flag test: a behaviour the
issue does not list, added here as ``closed_throats_wet`` (it changes nothing on networks
without closed throats); (iii) the reservoir cells are reset to their phase only at the start
of each level, so within a level the code can fill an air-reservoir cell or drain a
water-reservoir cell (not emulated: reservoirs are fixed here); (iv) ``resetNetwork`` (called
when ``isPhaseTrapped`` is false) is overwritten by the connectivity check at the start of the
first sweep, so that option changes nothing; (v) the wall-vertex sign test misses slot 0 (above).

Switches (`SweepSwitches`; all on in this protocol; each off state is defined, and with all
off the protocol is granpore's step protocol unit for unit, `drainage(net, pc=levels)`):

========================== ==================================================================
``per_sweep_connectivity`` on: the displaced phase must reach its reservoir at the start of
                           the sweep. off: at the start of the level (steps: trapping only
                           between levels). The invading phase is always taken as connected
                           at the sweep start.
``persistent_flag``        on: two passes, the flag kept until its unit fills (across levels
                           and processes; carried in ``Curve.interface``). off: the flag lives
                           one sweep, i.e. a unit fills only when throat and body tests pass
                           in the same sweep (the preset's threshold).
``in_place_drainage``      on: drainage visits units in index order and updates in place.
                           off: synchronous (sources are the air units of the sweep start).
``unconnected_air_sources`` on: every air unit is a drainage source, trapped air too.
                           off: only air connected to the top reservoir at the sweep start
                           (and units drained in this sweep, connected by construction).
``walls_outside_saturation`` on: S over the units with no wall vertex (and not a reservoir);
                           wall units still carry the phases. off: the network's own
                           ``pore_internal`` (granpore's walled networks already count the
                           same units, so this switch changes nothing on them).
``wall_faces_wet``         on: a throat with a wall vertex always passes the imbibition
                           throat test and never the drainage test (every wall face, the
                           slot-0 exception above is not emulated). off: its own radius.
``closed_throats_wet``     on: a closed throat (r_ij = 0) links both phases in the
                           connectivity check and passes the imbibition throat test.
                           off: it neither links nor passes (granpore's rule).
``sweep_cap``              on: a level stops after ``max_sweeps`` sweeps (200) even if the
                           last one changed something. off: sweeps until nothing changes.
========================== ==================================================================

Throat and body tests per preset: ``imbibition_body = "max"`` (paper): throat c gamma/r_ij,
body c gamma/r_i; ``"pore"`` (yade): no throat test, body c gamma/r_i (a unit with r_i = 0
takes the throat's radius, as the event engine does). Equal to the event engine's
threshold c gamma/max(r_i, r_ij) (or c gamma/r_i) when both pass in one sweep.
Reservoir units are fixed (as in the other protocols); the authors' code resets them only at
the start of each level (``InsertBoundaryConditions``). Strict and non-strict comparisons
(r_ij > gamma/Pc, r_i < gamma/Pc there) are taken inclusive as in the other protocols.
The result depends on the unit order through the in-place drainage (the authors' cell order
is CGAL's; here the network's unit index order).

Cost: one breadth-first search of each phase per sweep plus one pass over the half-edges,
O(E) per sweep, compiled with numba (``_sweeps_engine``); sweeps per level are reported in
``Curve.stats``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from ..network.core import PoreNetwork
from .contact_angle import cos_deg
from .conventions import Convention, directed_thresholds, snap, throat_open
from .curve import Curve, State
from .graph import labels, topology

SWITCHES = ("per_sweep_connectivity", "persistent_flag", "in_place_drainage",
            "unconnected_air_sources", "walls_outside_saturation", "wall_faces_wet",
            "closed_throats_wet", "sweep_cap")


@dataclass(frozen=True)
class SweepSwitches:
    """The behaviours of the sweeps protocol (see the module docstring); all on by default."""

    per_sweep_connectivity: bool = True
    persistent_flag: bool = True
    in_place_drainage: bool = True
    unconnected_air_sources: bool = True
    walls_outside_saturation: bool = True
    wall_faces_wet: bool = True
    closed_throats_wet: bool = True
    sweep_cap: bool = True
    max_sweeps: int = 200

    def __post_init__(self) -> None:
        for f in SWITCHES:
            if not isinstance(getattr(self, f), bool | np.bool_):
                raise ValueError(f"sweeps.{f}: {getattr(self, f)!r}, allowed true or false")
        m = self.max_sweeps
        if isinstance(m, bool) or not isinstance(m, int | np.integer) or m < 1:
            raise ValueError(f"sweeps.max_sweeps: {m!r}, allowed an integer >= 1")

    @classmethod
    def all_off(cls) -> SweepSwitches:
        """Every switch off: the step protocol."""
        return cls(**dict.fromkeys(SWITCHES, False))

    def off(self, *names: str) -> SweepSwitches:
        """A copy with the named switches off."""
        bad = [n for n in names if n not in SWITCHES]
        if bad:
            raise ValueError(f"sweeps switch: {bad[0]!r}, allowed {', '.join(SWITCHES)}")
        return replace(self, **dict.fromkeys(names, False))

    @classmethod
    def coerce(cls, value) -> SweepSwitches:
        """None (all on), a SweepSwitches, or a dict of switch -> bool (and max_sweeps)."""
        if value is None:
            return cls()
        if isinstance(value, cls):
            return value
        if isinstance(value, dict):
            known = {f.name for f in fields(cls)}
            bad = [k for k in value if k not in known]
            if bad:
                raise ValueError(f"sweeps.{bad[0]}: unknown switch, allowed "
                                 f"{', '.join(sorted(known))}")
            return cls(**value)
        raise ValueError(f"sweeps: {type(value).__name__}, allowed None, a dict or "
                         "SweepSwitches")

    def as_dict(self) -> dict:
        """The switches as a plain dict (switch name: bool)."""
        return asdict(self)


def wall_masks(network: PoreNetwork) -> tuple[np.ndarray, np.ndarray]:
    """(units with a wall vertex, throats with a wall vertex): walls are coded < 0."""
    return ((np.asarray(network.pore_spheres) < 0).any(axis=1),
            (np.asarray(network.throat_spheres) < 0).any(axis=1))


def counted_units(network: PoreNetwork, sw: SweepSwitches) -> np.ndarray:
    """Units whose water counts in S."""
    if not sw.walls_outside_saturation:
        return network.pore_internal
    wall_unit, _ = wall_masks(network)
    return ~network.pore_top & ~network.pore_bottom & ~wall_unit


def edge_arrays(network: PoreNetwork, conv: Convention, direction: str, sw: SweepSwitches):
    """Per half-edge arrays of the kernel: (topology, link, d_thr, i_ok, i_thr, body)."""
    topo = topology(network)
    ne = topo.nbr.size
    edge_open = throat_open(network)[topo.throat]
    _, wall_t = wall_masks(network)
    wall_e = wall_t[topo.throat]
    link = edge_open | sw.closed_throats_wet
    d_thr = np.full(ne, np.inf)
    i_ok = np.zeros(ne, dtype=bool)
    i_thr = np.full(ne, -np.inf)
    body = np.full(topo.n_pores, np.inf)
    if direction == "drainage":
        d_thr = directed_thresholds(network, conv, "drainage", topo.nbr, topo.throat)
        d_thr[~edge_open] = np.inf
        if sw.wall_faces_wet:
            d_thr[wall_e] = np.inf
    else:
        c = conv.imbibition_factor * cos_deg(conv.advancing_angle_deg)   # 1.0 at theta_a = 0
        rp = snap(network.require("pore_radius"))
        rt = snap(network.throat_radius)[topo.throat]
        tgt = rp[topo.nbr]
        with np.errstate(divide="ignore"):
            t_throat = np.where(rt > 0, c / np.where(rt > 0, rt, 1.0), np.inf)
            body = np.where(rp > 0, c / np.where(rp > 0, rp, 1.0), np.inf)
        if conv.imbibition_body == "max":
            i_thr = t_throat
        else:                                 # "pore": only a unit without r_i uses r_ij
            i_thr = np.where(tgt > 0, np.inf, t_throat)
        i_ok = edge_open.copy()
        if sw.closed_throats_wet:
            i_ok[:] = True
            i_thr = np.where(edge_open, i_thr, np.inf)
        if sw.wall_faces_wet:
            i_thr = np.where(wall_e & i_ok, np.inf, i_thr)
    return topo, link, np.ascontiguousarray(d_thr), i_ok, np.ascontiguousarray(i_thr), body


def run_sweeps(network: PoreNetwork, direction: str, gamma: float, conv: Convention,
               water0: np.ndarray, flag0: np.ndarray | None, levels: np.ndarray,
               sw: SweepSwitches, name: str, pc_start: float | None) -> Curve:
    """One process of the sweeps protocol (levels sorted in the process direction)."""
    from . import _sweeps_engine

    topo, link, d_thr, i_ok, i_thr, body = edge_arrays(network, conv, direction, sw)
    m = topo.n_pores
    flag0 = np.zeros(m, dtype=bool) if flag0 is None else np.asarray(flag0, dtype=bool)
    if flag0.shape != (m,):
        raise ValueError(f"initial.interface: shape {flag0.shape}, allowed ({m},)")
    if np.any(flag0 & water0):
        i = int(np.flatnonzero(flag0 & water0)[0])
        raise ValueError(f"initial.interface: unit {i} is water but flagged; an interface flag "
                         "sits on an air unit")
    lv_p = np.ascontiguousarray(levels / gamma)
    cap = int(sw.max_sweeps) if sw.sweep_cap else 0
    water, flag, ulev, flev, nsw, capped = _sweeps_engine.sweep_process(
        topo.indptr, topo.nbr, link, d_thr, i_ok, i_thr, body, lv_p, water0, flag0,
        topo.top, topo.bottom, direction == "drainage", sw.per_sweep_connectivity,
        sw.persistent_flag, sw.in_place_drainage, sw.unconnected_air_sources, cap)

    counted = counted_units(network, sw)
    vol = topo.volume
    vint = float(vol[counted].sum())
    if vint <= 0:
        raise ValueError("sweeps: no counted unit with void volume > 0")
    w0 = float(vol[counted & water0].sum())
    ch = ulev >= 0
    dv = np.bincount(ulev[ch & counted], weights=vol[ch & counted], minlength=levels.size)
    sign = -1.0 if direction == "drainage" else 1.0
    s_pts = np.clip((w0 + sign * np.cumsum(dv)) / vint, 0.0, 1.0)
    s0 = min(max(w0 / vint, 0.0), 1.0)
    pore_pc = np.full(m, np.nan)
    pore_pc[ch] = levels[ulev[ch]]
    edge_open = throat_open(network)[topo.throat]
    _, air_conn, water_conn = labels(topo, edge_open, ~water, topo.top, topo.bottom)
    carried = np.inf if direction == "imbibition" else -np.inf
    flag_pc = np.full(m, np.nan)
    flag_pc[flev == -1] = carried
    fl = flev >= 0
    flag_pc[fl] = levels[flev[fl]]
    return Curve(
        process=name, pc=np.ascontiguousarray(levels.copy()), saturation=s_pts,
        phase_water=water, trapped_water=water & ~water_conn, trapped_air=~water & ~air_conn,
        gamma=gamma, preset=conv.name, convention_spec=asdict(conv), direction=direction,
        protocol="sweeps", pore_pc=pore_pc, pore_event=ulev, initial_water=water0,
        s_initial=s0, pc_start=pc_start, pc_levels=levels.copy(),
        stats={"sweeps": int(nsw.sum()), "max_sweeps_per_level": int(nsw.max(initial=0)),
               "capped_levels": int(capped.sum()), "n_invaded": int(ch.sum()),
               "flags_left": int(flag.sum()), "switches": sw.as_dict(),
               "counted_units": int(counted.sum())},
        interface=flag, interface_pc=flag_pc, graph=(topo, edge_open))


def initial_flags(initial) -> np.ndarray | None:
    """Interface flags carried by an initial Curve or State (None: none)."""
    if isinstance(initial, Curve | State):
        f = initial.interface
        return None if f is None else np.asarray(f, dtype=bool).copy()
    return None
