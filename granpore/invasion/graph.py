"""Unit adjacency (CSR over directed throat half-edges) and phase-cluster labelling.

A phase is connected across a throat only if the throat is open (r_ij > 0). Reservoir units
(network.pore_top: air, network.pore_bottom: water) all belong to one reservoir node each,
so any unit linked to any top unit by air is connected to the air reservoir.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..network.core import NetworkError, PoreNetwork


@dataclass(frozen=True)
class Topology:
    """Directed half-edges of all throats, grouped by source unit (CSR)."""

    n_pores: int
    indptr: np.ndarray   # (M+1,) int64
    nbr: np.ndarray      # (2T,) int32, unit on the other side
    throat: np.ndarray   # (2T,) int64, throat index
    top: np.ndarray      # (M,) bool, air reservoir units
    bottom: np.ndarray   # (M,) bool, water reservoir units
    internal: np.ndarray  # (M,) bool, counted in saturation
    volume: np.ndarray   # (M,) void volume [m^3]

    @property
    def internal_volume(self) -> float:
        """Void volume of the units counted in saturation [m^3]."""
        return float(self.volume[self.internal].sum())


_CACHE: dict[int, tuple[weakref.ref, np.ndarray, Topology]] = {}


def topology(network: PoreNetwork) -> Topology:
    """The (cached) adjacency of `network`, with its reservoir and saturation masks checked."""
    key = id(network)
    hit = _CACHE.get(key)
    if hit is not None and hit[0]() is network and hit[1] is network.throat_pores:
        topo = hit[2]
        if (topo.top is network.pore_top and topo.bottom is network.pore_bottom
                and topo.internal is network.pore_internal and topo.volume is network.pore_volume):
            return topo
    topo = _build(network)
    if len(_CACHE) > 8:
        _CACHE.clear()
    _CACHE[key] = (weakref.ref(network), network.throat_pores, topo)
    return topo


def _build(network: PoreNetwork) -> Topology:
    m, t = network.n_pores, network.n_throats
    vol = network.pore_volume
    bad = ~np.isfinite(vol) | (vol < 0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise NetworkError(f"pore_volume[{i}] = {vol[i]!r}: volumes must be finite and >= 0")
    if not network.pore_top.any():
        raise NetworkError("pore_top: no unit of the air reservoir (top face); invasion needs one")
    if not network.pore_bottom.any():
        raise NetworkError("pore_bottom: no unit of the water reservoir (bottom face); "
                           "invasion needs one")
    if not network.pore_internal.any() or vol[network.pore_internal].sum() <= 0:
        raise NetworkError("pore_internal: no internal unit with void volume > 0; "
                           "saturation is undefined")
    tp = network.throat_pores
    if t and np.any(tp[:, 0] == tp[:, 1]):
        i = int(np.flatnonzero(tp[:, 0] == tp[:, 1])[0])
        raise NetworkError(f"throat_pores[{i}] = {tp[i].tolist()}: a throat joins a unit to "
                           "itself")
    src = np.concatenate([tp[:, 0], tp[:, 1]])
    dst = np.concatenate([tp[:, 1], tp[:, 0]])
    thr = np.concatenate([np.arange(t, dtype=np.int64)] * 2)
    order = np.argsort(src, kind="stable")
    indptr = np.zeros(m + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=m), out=indptr[1:])
    if m >= 2**31 - 2:
        raise NetworkError(f"{m} units: more than this implementation's 2**31 - 2")
    return Topology(m, indptr, np.ascontiguousarray(dst[order], dtype=np.int32),
                    np.ascontiguousarray(thr[order]), network.pore_top, network.pore_bottom,
                    network.pore_internal, vol)


def labels(topo: Topology, edge_open: np.ndarray, invader: np.ndarray,
           inv_res: np.ndarray, def_res: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cluster labels of both phases.

    Returns (lab, inv_connected, def_connected): lab (M,) a component id shared by units of
    the same phase joined by open throats; inv_connected / def_connected (M,) bool: units of
    the invading / defending phase linked to their own reservoir.
    """
    from ._engine import phase_labels

    return phase_labels(topo.indptr, topo.nbr, edge_open, np.ascontiguousarray(invader),
                        np.ascontiguousarray(inv_res), np.ascontiguousarray(def_res))


def trapped_masks(network: PoreNetwork, phase_water: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(trapped_water, trapped_air): units of each phase cut off from their own reservoir."""
    from .conventions import throat_open

    topo = topology(network)
    edge_open = throat_open(network)[topo.throat]
    air = ~phase_water
    _, air_conn, water_conn = labels(topo, edge_open, air, topo.top, topo.bottom)
    return phase_water & ~water_conn, air & ~air_conn
