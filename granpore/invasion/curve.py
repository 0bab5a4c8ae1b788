"""`State` (a phase field) and `Curve` (one process: Pc-S points and the phase of every unit).

Saturation S = water volume of the internal units / their void volume (reservoir and other
non-internal units excluded). Pc in Pa, event order: non-decreasing in drainage,
non-increasing in imbibition; several events may share one Pc (a burst at constant Pc).
"""

from __future__ import annotations

import os
from dataclasses import InitVar, asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .conventions import Convention
from .graph import Topology, labels


class CurveEnds:
    """What every Pc-S curve derives from its points (`Curve`, `granpore.voxel.VoxelCurve`):
    the end saturations S_r and S_max, a DataFrame and the CSV file. Needs the attributes
    pc [Pa], saturation [-], s_initial [-] and direction ("drainage" or "imbibition")."""

    @property
    def s_final(self) -> float:
        """Saturation [-] at the last point (s_initial for a curve without points)."""
        return float(self.saturation[-1]) if self.saturation.size else self.s_initial

    @property
    def s_r(self) -> float:
        """Residual water saturation of this process: its final S in drainage, its initial S
        in imbibition (0 for a primary imbibition, as the paper sets)."""
        return self.s_final if self.direction == "drainage" else self.s_initial

    @property
    def s_max(self) -> float:
        """Maximum water saturation: initial S in drainage (1 for a primary drainage), final S
        in imbibition (1 - trapped air)."""
        return self.s_initial if self.direction == "drainage" else self.s_final

    def to_frame(self):
        """pandas DataFrame with columns pc_pa, saturation (one row per point)."""
        import pandas as pd

        return pd.DataFrame({"pc_pa": self.pc, "saturation": self.saturation})

    def to_csv(self, path: str | os.PathLike) -> Path:
        """Write pc_pa,saturation (atomically; full float precision)."""
        from .._atomic import atomic_path

        path = Path(path)
        with atomic_path(path) as tmp:
            tmp.write_text(_csv_text(self.pc, self.saturation))
        return path

    def __len__(self) -> int:
        return int(self.pc.size)


@dataclass(eq=False)
class State:
    """Phase of every unit. trapped (derived from the phases; checked if given): units cut
    off from their own reservoir (water from the bottom one, air from the top one).
    pc: the capillary pressure of the state when it is a reversal point of a scanning curve
    [Pa]; source: the process it came from."""

    phase_water: np.ndarray
    trapped: np.ndarray | None = None
    pc: float | None = None
    source: str | None = None
    interface: np.ndarray | None = None   # (M,) interface flags of the sweeps protocol


@dataclass(eq=False)
class Curve(CurveEnds):
    """One quasi-static process on one network.

    pc, saturation   event (or step-level) points [Pa], [-], in process order
    phase_water      (M,) final phase; trapped_water / trapped_air (M,) final trapped masks
    pore_pc          (M,) Pc at which each unit changed phase [Pa] (NaN: never)
    pore_event       (M,) index of that point in pc/saturation (-1: never)
    initial_water    (M,) phase at the start; s_initial its saturation
    direction        "drainage" or "imbibition"; protocol "event", "steps" or "sweeps"
    pc_levels        the step protocol's Pc grid (None for event curves)
    stats            n_events, restarts (see algorithm.py), ...
    interface        (M,) interface flags left at the end (sweeps protocol; None otherwise);
                     interface_pc (M,) the Pc at which each was set (+-inf: carried in, NaN:
                     none)
    convention_spec  the Convention's fields (plain dict; `.convention` rebuilds it)
    throat_water     (T,) throats closed by water between two air pores (snap-off, ring
                     merger) in cooperative imbibition; None otherwise
    Every field is an array or JSON-able, so ``Curve(**fields)`` rebuilds a saved curve; the
    network graph (needed by `state_at` only) is passed as ``graph`` and not a field.
    """

    process: str
    pc: np.ndarray
    saturation: np.ndarray
    phase_water: np.ndarray
    trapped_water: np.ndarray
    trapped_air: np.ndarray
    gamma: float
    preset: str
    convention_spec: dict[str, Any]
    direction: str
    protocol: str
    pore_pc: np.ndarray
    pore_event: np.ndarray
    initial_water: np.ndarray
    s_initial: float
    pc_start: float | None = None
    pc_levels: np.ndarray | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    interface: np.ndarray | None = None
    interface_pc: np.ndarray | None = None
    throat_water: np.ndarray | None = None
    graph: InitVar[tuple[Topology, np.ndarray] | None] = None

    def __post_init__(self, graph) -> None:
        self._graph = graph
        if isinstance(self.convention_spec, Convention):
            self.convention_spec = asdict(self.convention_spec)

    @property
    def convention(self) -> Convention:
        """The entry-pressure `Convention` the curve was computed with."""
        return Convention(**self.convention_spec)

    # ------------------------------------------------------------------ end points

    # ------------------------------------------------------------------ states
    def final_state(self) -> State:
        """The state at the end of the process (phases, trapped units, interface flags): the
        start of a main curve."""
        return State(self.phase_water.copy(), self.trapped_water | self.trapped_air,
                     None, self.process,
                     None if self.interface is None else self.interface.copy())

    def state_at(self, pc: float) -> State:
        """The quasi-static state at capillary pressure `pc` [Pa] on this curve (every event
        with Pc <= pc in drainage, >= pc in imbibition, has happened): the reversal point of
        a scanning curve."""
        pc = float(pc)
        if not np.isfinite(pc):
            raise ValueError(f"pc: {pc!r}, allowed a finite pressure [Pa]")
        with np.errstate(invalid="ignore"):
            done = self.pore_pc <= pc if self.direction == "drainage" else self.pore_pc >= pc
        water = self.initial_water.copy()
        water[done] = self.direction == "imbibition"
        flags = None
        if self.interface_pc is not None:       # sweeps protocol: flags set by then
            with np.errstate(invalid="ignore"):
                flags = (self.interface_pc <= pc if self.direction == "drainage"
                         else self.interface_pc >= pc) & ~water
        return State(water, self._trapped(water), pc, self.process, flags)

    def with_network(self, network) -> Curve:
        """Attach the network graph (after loading a saved curve) so `state_at` works."""
        from .conventions import throat_open
        from .graph import topology

        if network.n_pores != self.phase_water.size:
            raise ValueError(f"network: {network.n_pores} units, this curve has "
                             f"{self.phase_water.size}")
        topo = topology(network)
        self._graph = (topo, throat_open(network)[topo.throat])
        return self

    def _trapped(self, water: np.ndarray) -> np.ndarray:
        if self._graph is None:
            raise ValueError("this Curve carries no network graph (loaded from disk?): "
                             "call curve.with_network(network) first")
        topo, edge_open = self._graph
        _, air_conn, water_conn = labels(topo, edge_open, ~water, topo.top, topo.bottom)
        return (water & ~water_conn) | (~water & ~air_conn)

    # ------------------------------------------------------------------ Pc-S access
    def sampled(self, pc_levels) -> tuple[np.ndarray, np.ndarray]:
        """The curve read at given Pc levels [Pa]: S after every event reached at that level
        (s_initial before the first). Returns (pc_levels, S) as float64 arrays."""
        lv = np.ascontiguousarray(pc_levels, dtype=np.float64).ravel()
        if not np.all(np.isfinite(lv)):
            raise ValueError("pc_levels: every level must be a finite pressure [Pa]")
        if self.direction == "drainage":
            idx = np.searchsorted(self.pc, lv, side="right")
        else:
            idx = np.searchsorted(-self.pc, -lv, side="right")
        s = np.concatenate([[self.s_initial], self.saturation])[idx]
        return lv, s

    def rescaled(self, gamma: float) -> Curve:
        """The same curve for another surface tension [N/m]: Pc scales with gamma."""
        gamma = _check_gamma(gamma)
        f = gamma / self.gamma
        return replace(self, pc=self.pc * f, pore_pc=self.pore_pc * f, gamma=gamma,
                       pc_start=None if self.pc_start is None else self.pc_start * f,
                       pc_levels=None if self.pc_levels is None else self.pc_levels * f,
                       interface_pc=None if self.interface_pc is None
                       else self.interface_pc * f,
                       stats=dict(self.stats), graph=self._graph)

    def save(self, path: str | os.PathLike) -> Path:
        """Save every field to one .npz (arrays as arrays, the rest as JSON text)."""
        import json

        from .._atomic import _default, write_npz

        arrays, scalars = {}, {}
        for f in fields(self):
            v = getattr(self, f.name)
            (arrays if isinstance(v, np.ndarray) else scalars)[f.name] = v
        arrays["_scalars_json"] = np.array(json.dumps(scalars, default=_default))
        return write_npz(path, **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike, network=None) -> Curve:
        """Read a curve written by `save` (give `network` to enable `state_at`)."""
        import json

        with np.load(path, allow_pickle=False) as z:
            kw = {k: z[k] for k in z.files if k != "_scalars_json"}
            kw.update(json.loads(str(z["_scalars_json"])))
        c = cls(**kw)
        return c if network is None else c.with_network(network)


def _csv_text(pc: np.ndarray, saturation: np.ndarray) -> str:
    """``pc_pa,saturation`` rows, each number as ``%.17g`` (round-trips exactly), NaN as an
    empty field: the text pandas' ``to_csv(index=False, float_format="%.17g")`` writes, at a
    fraction of its cost (and without importing pandas)."""
    def col(a):
        a = np.asarray(a, dtype=np.float64).ravel()
        out = ["%.17g" % v for v in a.tolist()]  # noqa: UP031 (pandas float_format)
        for i in np.flatnonzero(np.isnan(a)).tolist():
            out[i] = ""
        return out

    rows = map(",".join, zip(col(pc), col(saturation)))
    return "pc_pa,saturation\n" + "".join(r + "\n" for r in rows)


def _check_gamma(gamma) -> float:
    try:
        g = float(gamma)
    except (TypeError, ValueError):
        raise ValueError(f"gamma: {gamma!r}, allowed a surface tension > 0 [N/m]") from None
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"gamma: {gamma!r}, allowed a finite surface tension > 0 [N/m]")
    return g
