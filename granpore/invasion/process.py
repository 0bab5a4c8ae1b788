"""Drainage and imbibition processes: initial states, chaining, event or Pc-step protocol.

Processes (docs/method.md, "Processes"): primary drainage from S = 1 (every unit water but the air
reservoir), primary imbibition from S = 0 (every unit air but the water reservoir), main
drainage from the end state of a primary imbibition (trapped air included), main imbibition
from the end state of a primary drainage, scanning curves from ``Curve.state_at(pc)``.

Protocols:
``pc=None`` exact event curve: one point per event (a group of equal thresholds), Pc = the
    running maximum of the thresholds invaded (drainage) / running minimum (imbibition),
    trapping checked after every event.
``pc=levels`` the paper's Pc-step protocol: at each level invade everything invadable (Pc >=
    threshold in drainage, Pc <= threshold in imbibition), then trap; one point per level.
    Levels are sorted in the process direction (duplicates dropped). This is OpenPNM's
    ``Drainage`` + ``apply_trapping`` (tests compare pore for pore). Trapping only between
    levels traps less than the event curve: as levels get finer the step curve approaches the
    step protocol at every event Pc, which in drainage still keeps ~2 % less residual water
    than the event curve (no trapping inside a burst at one Pc); benchmarks/invasion.py prints
    the gap per step count.

``pc=levels, protocol="sweeps"`` the update scheme of the paper's own code on the same levels
    (repeated sweeps per level, interface flags, in-place drainage, ...), each behaviour a
    switch (``sweeps=``, see granpore.invasion.sweeps); all switches off is the step protocol.

A scanning curve starts from ``Curve.state_at(pc)``: its running extreme starts at that
reversal Pc, so units that the reversal makes unstable change phase at once (at Pc = pc).
A Curve as ``initial`` gives its final state (trapped clusters included); a State as
``initial`` carries its own ``pc`` (None: no cap).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import asdict

import numpy as np

from ..names import PROCESSES, PROTOCOLS
from ..network.core import PoreNetwork
from .algorithm import solve
from .contact_angle import check_angle
from .conventions import Convention, directed_thresholds, get_convention, throat_open
from .curve import Curve, State, _check_gamma
from .graph import labels, topology


def drainage(network: PoreNetwork, *, gamma: float = 0.072, preset: str | Convention = "paper",
             initial: Curve | State | None = None, pc=None, name: str | None = None,
             protocol: str | None = None, sweeps=None,
             receding_angle_deg: float | None = None, ring_water: bool = False,
             geometry=None, packing=None) -> Curve:
    """Air invades from the top reservoir as Pc rises.

    Parameters
    ----------
    network : PoreNetwork
        The pore-unit network (MS-P presets need ``throat_radius_msp``).
    gamma : float, default 0.072
        Surface tension [N/m].
    preset : str or Convention, default "paper"
        Entry-pressure convention (`conventions.PRESETS`).
    initial : Curve, State or None
        Start state (None: S = 1); see the module docstring.
    pc : array_like of float or None
        Pc levels [Pa] of the step / sweeps protocol (None: the exact event curve).
    name : str, optional
        Process name of the curve (default from `initial`).
    protocol : {"event", "steps", "sweeps"}, optional
        Default: "event" without `pc`, "steps" with it.
    sweeps : SweepSwitches, dict or None
        Switches of the sweeps protocol (`sweeps.SweepSwitches`).
    receding_angle_deg : float, optional
        Receding contact angle theta_r [degrees], 0 <= theta_r < 90, through the water:
        the inscribed criterion becomes c_d gamma cos(theta_r) / r_ij; the MS-P criterion
        uses the network's MS-P radii, which must have been built at theta_r
        (``build_network(..., msp=True, receding_angle_deg=theta_r)``). None: the
        convention's (0 for the presets). See `contact_angle` for what this tube rule
        ignores in sphere packings.

    ring_water : bool, default False
        Count the pendular-ring water of the drained units' contacts in S
        (`granpore.invasion.ring_water`; needs `geometry` or `packing`).
    geometry, packing
        The `cooperative_geometry` of the network (or the packing to compute it from).

    Returns
    -------
    Curve
        The drainage curve (Pc [Pa], S), phases, trapped masks, per-unit Pc.
    """
    conv = _with_angles(preset, receding_angle_deg, None)
    curve = _run(network, "drainage", gamma, conv, initial, pc, name, protocol, sweeps)
    if not ring_water:
        return curve
    from .ring_water import with_ring_water

    geometry = _ring_geometry(network, geometry, packing, conv.advancing_angle_deg, (),
                              "ring_water")
    return with_ring_water(curve, network, geometry, angle_deg=conv.receding_angle_deg)


def _ring_geometry(network, geometry, packing, theta, mech, what):
    """The given geometry, or one computed from `packing` (ValueError naming `what`, the
    option that needs it, without either)."""
    if geometry is not None:
        return geometry
    if packing is None:
        raise ValueError(f"{what} needs the sphere geometry: pass packing= (the packing the "
                         "network was built from) or geometry=cooperative_geometry(network, "
                         "packing), or cooperative='none'")
    from .cooperative import cooperative_geometry

    return cooperative_geometry(network, packing, mechanisms=mech, advancing_angle_deg=theta)


def imbibition(network: PoreNetwork, *, gamma: float = 0.072,
               preset: str | Convention = "paper", initial: Curve | State | None = None,
               pc=None, name: str | None = None, protocol: str | None = None,
               sweeps=None, advancing_angle_deg: float | None = None,
               cooperative="preset", geometry=None, packing=None,
               ring_water: bool = False) -> Curve:
    """Water invades from the bottom reservoir as Pc falls.

    Parameters are those of `drainage` (initial None: S = 0), except:

    advancing_angle_deg : float, optional
        Advancing contact angle theta_a [degrees], 0 <= theta_a < 90, through the water:
        every imbibition criterion c_i gamma / R becomes c_i gamma cos(theta_a) / R. None:
        the convention's (0 for the presets). See `contact_angle` (the tube rule ignores
        the wall slope, which in sphere pores makes filling harder than cos(theta_a) says).
    cooperative : str or iterable, default "preset"
        Cooperative filling mechanisms (`granpore.invasion.cooperative`): "none", "all", a
        comma list of "b" (two menisci), "c" (meniscus meets a pendular ring), "d" (ring
        merger: snap-off), or "preset" (none for paper and yade, all for grains). Any on:
        exact event curve only; needs `geometry` or `packing`.
    geometry : CooperativeGeometry, optional
        `cooperative_geometry(network, packing, ...)` at this advancing angle (reuse it
        across runs: it costs tens of network builds).
    packing : Packing, optional
        The packing the network was built from (to compute `geometry` when not given).
    ring_water : bool, default False
        Count the pendular-ring water in S (`granpore.invasion.ring_water`; exact event
        curve; needs `geometry` or `packing`).

    Returns
    -------
    Curve
        The imbibition curve (cooperative runs: ``throat_water`` and mechanism counts in
        ``stats``).
    """
    conv = _with_angles(preset, None, advancing_angle_deg)
    from .cooperative import parse_mechanisms

    mech = parse_mechanisms(cooperative, conv)
    if mech or ring_water:      # ring water needs the trapping time: the cooperative engine
        return _run_cooperative(network, gamma, conv, initial, pc, name, protocol, mech,
                                geometry, packing, ring_water)
    return _run(network, "imbibition", gamma, conv, initial, pc, name, protocol, sweeps)


def _run_cooperative(network, gamma, conv, initial, pc, name, protocol, mech, geometry,
                     packing, ring_water=False) -> Curve:
    """Checked arguments, the geometry, the start state and its rings, then the engine."""
    from .cooperative_engine import (
        cooperative_imbibition,
        drainage_angle,
        drainage_curvature,
        residual_rings,
    )

    if not isinstance(network, PoreNetwork):
        raise ValueError(f"network: {type(network).__name__}, allowed a PoreNetwork")
    gamma = _check_gamma(gamma)
    what = f"cooperative: {','.join(mech)!r}" if mech else "ring_water"
    if pc is not None or protocol not in (None, "event"):
        raise ValueError(f"{what} with protocol {protocol!r}: cooperative filling and ring "
                         "water run the exact event protocol only (pc=None)")
    geometry = _ring_geometry(network, geometry, packing, conv.advancing_angle_deg, mech, what)
    water0, pc_start, src = _initial(network, "imbibition", initial)
    theta_r = drainage_angle(initial, conv)         # the rings of the start formed at it
    wet0 = residual_rings(geometry, initial, gamma, theta_r)
    return cooperative_imbibition(network, geometry, mech, conv, gamma, water0, pc_start,
                                  wet0, name or _name("imbibition", initial, src),
                                  ring_water, drainage_curvature(initial, gamma), theta_r)


def _with_angles(preset, receding, advancing) -> Convention:
    """The preset's Convention with the contact angles given (ValueError naming a bad one)."""
    conv = get_convention(preset)
    if receding is not None:
        receding = check_angle("receding_angle_deg", receding)
    if advancing is not None:
        advancing = check_angle("advancing_angle_deg", advancing)
    return conv.with_angles(receding, advancing)


def step_levels(curve: Curve, n: int) -> np.ndarray:
    """Pc levels geometric from the first to the last event of an event curve.

    The default grid of the step protocol and of the Van Genuchten fit samples.

    Parameters
    ----------
    curve : Curve
        An event curve (Pc [Pa]; its points at Pc <= 0 or not finite are ignored).
    n : int
        Number of levels, >= 2.

    Returns
    -------
    numpy.ndarray
        (n,) levels [Pa] in the process direction (ascending for drainage, descending for
        imbibition), the end points exactly the curve's extreme event pressures.
    """
    if not isinstance(n, int | np.integer) or isinstance(n, bool) or n < 2:
        raise ValueError(f"pc_steps: {n!r}, allowed an integer >= 2")
    pc = curve.pc[np.isfinite(curve.pc) & (curve.pc > 0)]
    if pc.size == 0:
        raise ValueError(f"{curve.process}: the curve has no event at a positive Pc; "
                         "give the Pc levels explicitly")
    lo, hi = float(pc.min()), float(pc.max())
    if hi <= lo:
        hi = lo * (1 + 1e-9)
    lv = np.geomspace(lo, hi, int(n))
    lv[0], lv[-1] = lo, hi
    return lv if curve.direction == "drainage" else lv[::-1].copy()


def needs_cooperative_geometry(mech, ring_water: bool, processes: Iterable[str]) -> bool:
    """Whether running `processes` (their parents included) needs the cooperative sphere
    geometry: ring water, or a cooperative mechanism with an imbibition among them."""
    return bool(ring_water) or (bool(mech) and any(p.endswith("imbibition")
                                                   for p in processes))


def run_processes(network: PoreNetwork, processes: Iterable[str], *, gamma: float = 0.072,
                  preset: str | Convention = "paper", pc_steps=None, protocol: str = "event",
                  include_parents: bool = False, sweeps=None,
                  receding_angle_deg: float | None = None,
                  advancing_angle_deg: float | None = None, cooperative="preset",
                  geometry=None, packing=None, ring_water: bool = False) -> dict[str, Curve]:
    """Run the asked processes, chaining main curves from the primary of the other kind.

    main_drainage starts from the end of primary_imbibition, main_imbibition from the end of
    primary_drainage; the primary is computed even if not asked, and returned only if asked
    (or with include_parents=True). protocol "event" (exact), "steps" or "sweeps": pc_steps an
    int n (n levels from ``step_levels`` of the matching event curve, default 100) or an array
    of Pc levels [Pa] used for every process; `sweeps` the switches of the sweeps protocol
    (None: all on). Sweeps curves chain with their interface flags.

    Parameters
    ----------
    receding_angle_deg, advancing_angle_deg : float, optional
        Contact angles [degrees], each in [0, 90), through the water: theta_r for every
        drainage, theta_a for every imbibition (see `drainage`, `imbibition` and the
        `contact_angle` module). None: the convention's (0 for the presets, which gives the
        zero-angle curves bit for bit).
    cooperative, geometry, packing
        Cooperative filling of every imbibition (see `imbibition`); the geometry is
        computed once (from `packing`) and shared by the imbibition processes.
    ring_water : bool, default False
        Count the pendular-ring water in the S of every curve (drainage and imbibition;
        exact event curves; `granpore.invasion.ring_water`).
    """
    conv = _with_angles(preset, receding_angle_deg, advancing_angle_deg)
    from .cooperative import cooperative_geometry, parse_mechanisms

    mech = parse_mechanisms(cooperative, conv)
    procs = list(processes) if not isinstance(processes, str) else [processes]
    if not procs or any(p not in PROCESSES for p in procs):
        raise ValueError(f"processes: {procs!r}, allowed a non-empty list of "
                         + ", ".join(PROCESSES))
    if protocol not in PROTOCOLS:
        raise ValueError(f"protocol: {protocol!r}, allowed 'event', 'steps' or 'sweeps'")
    need = set(procs)
    if "main_drainage" in need:
        need.add("primary_imbibition")
    if "main_imbibition" in need:
        need.add("primary_drainage")
    if mech and protocol != "event":
        raise ValueError(f"cooperative: {','.join(mech)!r} with protocol {protocol!r}: "
                         "cooperative filling runs the exact event protocol only")
    if ring_water and protocol != "event":
        raise ValueError(f"ring_water: with protocol {protocol!r}: ring water is counted on "
                         "the exact event curves only")
    if geometry is None and packing is not None and needs_cooperative_geometry(
            mech, ring_water, need):
        geometry = cooperative_geometry(network, packing, mechanisms=mech,
                                        advancing_angle_deg=conv.advancing_angle_deg)
    kw = dict(gamma=gamma, preset=conv)
    ikw = dict(cooperative=mech, geometry=geometry, packing=packing, ring_water=ring_water)
    dkw = dict(geometry=geometry, packing=packing, ring_water=ring_water) if ring_water \
        else {}
    pkw = {} if protocol != "sweeps" else dict(protocol="sweeps", sweeps=sweeps)
    event: dict[str, Curve] = {}
    out: dict[str, Curve] = {}
    for p in ("primary_drainage", "primary_imbibition", "main_imbibition", "main_drainage"):
        if p not in need:
            continue
        fn = drainage if p.endswith("drainage") else imbibition
        parent = {"main_imbibition": "primary_drainage",
                  "main_drainage": "primary_imbibition"}.get(p)
        if protocol == "event":
            extra = ikw if fn is imbibition else dkw
            out[p] = fn(network, initial=out.get(parent), name=p, **kw, **extra)
            continue
        if pc_steps is None or isinstance(pc_steps, int | np.integer):
            event[p] = fn(network, initial=event.get(parent), name=p, **kw)
            if not np.any(event[p].pc > 0):       # nothing ever invades: no level to place
                out[p] = fn(network, initial=out.get(parent), pc=[1.0], name=p, **kw, **pkw)
                continue
            levels = step_levels(event[p], 100 if pc_steps is None else int(pc_steps))
        else:
            levels = pc_steps
        out[p] = fn(network, initial=out.get(parent), pc=levels, name=p, **kw, **pkw)
    res = {p: out[p] for p in procs}
    if include_parents:
        for p, c in out.items():
            res.setdefault(p, c)
    return res


# --------------------------------------------------------------------------- internals
def _initial(network: PoreNetwork, direction: str, initial) -> tuple[np.ndarray, float | None,
                                                                       str | None]:
    m = network.n_pores
    if initial is None:
        if direction == "drainage":
            return ~network.pore_top, None, None
        return network.pore_bottom.copy(), None, None
    if isinstance(initial, Curve):
        water, pc, src = initial.phase_water, None, initial.process
        if initial.direction == direction:
            pc = initial.pc[-1] if initial.pc.size else initial.pc_start
            pc = None if pc is None else float(pc)
    elif isinstance(initial, State):
        water, pc, src = initial.phase_water, initial.pc, initial.source
    else:
        raise ValueError(f"initial: {type(initial).__name__}, allowed None, a Curve or a State")
    water = np.asarray(water)
    if water.shape != (m,) or water.dtype != bool:
        raise ValueError(f"initial.phase_water: shape {water.shape} dtype {water.dtype}, "
                         f"allowed a ({m},) bool array")
    wrong = np.flatnonzero(water & network.pore_top)
    if wrong.size:
        raise ValueError(f"initial.phase_water: unit {int(wrong[0])} is a top (air reservoir) "
                         f"unit but water ({wrong.size} such units); reservoirs are fixed")
    wrong = np.flatnonzero(~water & network.pore_bottom)
    if wrong.size:
        raise ValueError(f"initial.phase_water: unit {int(wrong[0])} is a bottom (water "
                         f"reservoir) unit but air ({wrong.size} such units); reservoirs are "
                         "fixed")
    if pc is not None:
        pc = float(pc)
        if not np.isfinite(pc):
            raise ValueError(f"initial.pc: {pc!r}, allowed a finite pressure [Pa] or None")
    return np.ascontiguousarray(water, dtype=bool).copy(), pc, src


def _name(direction: str, initial, src: str | None) -> str:
    if initial is None:
        return f"primary_{direction}"
    other = "imbibition" if direction == "drainage" else "drainage"
    if isinstance(initial, State) and initial.pc is not None:
        return f"scanning_{direction}"
    if src is not None and src.endswith(other):
        return f"main_{direction}" if src.startswith(("primary_", "main_")) \
            else f"scanning_{direction}"
    return direction


def _levels(pc, direction: str, gamma: float) -> np.ndarray:
    lv = np.ascontiguousarray(pc, dtype=np.float64).ravel()
    if lv.size == 0 or not np.all(np.isfinite(lv)):
        raise ValueError("pc: the step protocol needs a non-empty array of finite Pc levels "
                         "[Pa]")
    lv = np.unique(lv)
    return lv if direction == "drainage" else lv[::-1].copy()


def _run(network: PoreNetwork, direction: str, gamma, preset, initial, pc, name,
         protocol=None, sweeps=None) -> Curve:
    """One process: checked arguments, then the sweeps protocol or the event / step solver
    (`algorithm.solve`), its invasion groups turned into Pc-S points and a Curve."""
    if not isinstance(network, PoreNetwork):
        raise ValueError(f"network: {type(network).__name__}, allowed a PoreNetwork")
    gamma = _check_gamma(gamma)
    conv = get_convention(preset)
    if protocol is not None and protocol not in PROTOCOLS:
        raise ValueError(f"protocol: {protocol!r}, allowed 'event', 'steps' or 'sweeps'")
    if protocol == "event" and pc is not None:
        raise ValueError("pc: Pc levels given with protocol 'event'; the event curve has no "
                         "levels (use protocol 'steps' or 'sweeps')")
    if protocol == "sweeps":
        return _run_sweeps(network, direction, gamma, conv, initial, pc, name, sweeps)
    topo = topology(network)
    edge_open = throat_open(network)[topo.throat]
    water0, pc_start, src = _initial(network, direction, initial)
    if isinstance(initial, State) and initial.trapped is not None:
        _check_trapped(topo, edge_open, water0, np.asarray(initial.trapped, dtype=bool))
    if direction == "drainage":
        invader0, inv_res, def_res = ~water0, topo.top, topo.bottom
    else:
        invader0, inv_res, def_res = water0, topo.bottom, topo.top
    levels, qkey = _queue_keys(network, conv, direction, topo, edge_open, pc, gamma)
    groups = solve(topo, np.ascontiguousarray(qkey), edge_open, invader0, inv_res, def_res,
                   levels is not None)
    s_groups, s0 = _group_saturations(topo, groups, water0, direction)
    pc_groups, pc_pts, s_pts, point_of_group = _points(groups, levels, pc_start, direction,
                                                       gamma, s_groups, s0)
    water = water0.copy()
    water[groups.units] = direction == "imbibition"
    if direction == "drainage":
        trapped_water, trapped_air = groups.trapped_defender, groups.trapped_invader
    else:
        trapped_water, trapped_air = groups.trapped_invader, groups.trapped_defender
    gid = np.repeat(np.arange(groups.key.size), np.diff(groups.start))
    pore_pc = np.full(topo.n_pores, np.nan)
    pore_pc[groups.units] = pc_groups[gid]
    pore_event = np.full(topo.n_pores, -1, dtype=np.int64)
    pore_event[groups.units] = point_of_group[gid]
    conv_name = conv.name
    return Curve(
        process=name or _name(direction, initial, src), pc=np.ascontiguousarray(pc_pts),
        saturation=np.ascontiguousarray(s_pts), phase_water=water,
        trapped_water=trapped_water, trapped_air=trapped_air, gamma=gamma,
        preset=conv_name, convention_spec=asdict(conv), direction=direction,
        protocol="event" if levels is None else "steps", pore_pc=pore_pc,
        pore_event=pore_event, initial_water=water0, s_initial=s0, pc_start=pc_start,
        pc_levels=levels, stats={"n_events": int(groups.key.size), "restarts": groups.restarts,
                                 "n_invaded": int(groups.units.size),
                                 "searches": groups.searches},
        graph=(topo, edge_open))


def _run_sweeps(network, direction, gamma, conv, initial, pc, name, sweeps) -> Curve:
    """The sweeps protocol (granpore.invasion.sweeps) on the levels `pc`."""
    from .sweeps import SweepSwitches, initial_flags, run_sweeps

    if pc is None:
        raise ValueError("pc: the sweeps protocol needs Pc levels [Pa] (pc=...; "
                         "run_processes(protocol='sweeps') places them)")
    sw = SweepSwitches.coerce(sweeps)
    water0, pc_start, src = _initial(network, direction, initial)
    return run_sweeps(network, direction, gamma, conv, water0, initial_flags(initial),
                      _levels(pc, direction, gamma), sw,
                      name or _name(direction, initial, src), pc_start)


def _queue_keys(network, conv, direction, topo, edge_open, pc, gamma):
    """(levels or None, the solver's key per directed throat): smallest first; the event
    protocol's key is sign x threshold (Pc / gamma, sign -1 in imbibition), the step
    protocol's the index of the first level that opens the throat (inf: none does)."""
    sign = 1.0 if direction == "drainage" else -1.0
    thr = directed_thresholds(network, conv, direction, topo.nbr, topo.throat)
    if not edge_open.all():
        thr[~edge_open] = np.inf
    key = sign * thr                       # smallest key first; drainage Pc/gamma, imb -Pc/gamma
    if pc is None:
        return None, key
    levels = _levels(pc, direction, gamma)
    lkeys = sign * levels / gamma          # ascending
    q = np.searchsorted(lkeys, key, side="left").astype(np.float64)
    q[q >= levels.size] = np.inf
    q[~np.isfinite(key)] = np.inf
    return levels, q


def _group_saturations(topo, groups, water0, direction):
    """(S after each invasion group, S at the start): water volume of the internal units over
    their void volume, clipped to [0, 1]."""
    ng = groups.key.size
    gid = np.repeat(np.arange(ng), np.diff(groups.start))
    vint = topo.internal_volume
    dvol = np.bincount(gid, weights=np.where(topo.internal[groups.units],
                                             topo.volume[groups.units], 0.0), minlength=ng)
    w0 = float(topo.volume[topo.internal & water0].sum())
    if direction == "drainage":
        s_groups = np.clip((w0 - np.cumsum(dvol)) / vint, 0.0, 1.0)
    else:
        s_groups = np.clip((w0 + np.cumsum(dvol)) / vint, 0.0, 1.0)
    return s_groups, min(max(w0 / vint, 0.0), 1.0)


def _points(groups, levels, pc_start, direction, gamma, s_groups, s0):
    """(Pc of each group, Pc of each point, S of each point, point of each group). Event
    curve: one point per group at the running extreme of the thresholds (from the reversal
    Pc of a scanning curve); step curve: one point per level."""
    sign = 1.0 if direction == "drainage" else -1.0
    if levels is None:
        k0 = -np.inf if pc_start is None else sign * pc_start / gamma
        run = np.maximum.accumulate(np.concatenate([[k0], groups.key]))[1:]
        pc_groups = sign * run * gamma
        if pc_start is not None:                 # exactly the reversal Pc, no round trip
            pc_groups[run == k0] = pc_start
        return pc_groups, pc_groups, s_groups, np.arange(groups.key.size)
    gl = groups.key.astype(np.int64)
    idx = np.searchsorted(gl, np.arange(levels.size), side="right")
    s_pts = np.concatenate([[s0], s_groups])[idx]
    return levels[gl], levels.copy(), s_pts, gl


def _check_trapped(topo, edge_open, water, trapped) -> None:
    _, air_conn, water_conn = labels(topo, edge_open, ~water, topo.top, topo.bottom)
    expect = (water & ~water_conn) | (~water & ~air_conn)
    if trapped.shape != expect.shape or np.any(trapped != expect):
        bad = np.flatnonzero(trapped != expect) if trapped.shape == expect.shape else [0]
        raise ValueError(f"initial.trapped: disagrees with the phases at unit {int(bad[0])} "
                         "(trapped = cut off from the own reservoir); pass trapped=None to "
                         "derive it")
