"""Entry-pressure conventions (presets) and the per-throat invasion thresholds.

Capillary pressure Pc = P_air - P_water [Pa]; gamma the surface tension [N/m].

``paper`` (Sweijen et al. 2016, Sect. 2.2, Eqs. 1-2):
    drainage    air enters water unit j through throat ij when Pc >= 2 gamma / r_ij, r_ij the
                inscribed circle of the throat (the spherical-cap meniscus of Gladkikh & Bryant
                2005);
    imbibition  water fills air unit i through throat ij when Pc <= 2 gamma / max(r_i, r_ij),
                r_i the inscribed sphere of unit i: a throat wider than the inscribed sphere (a
                triangulation artefact splitting one pore) sets the threshold (paper Sect. 2.2).
``grains`` (granular materials; see `cooperative` and the README's "Cooperative filling"):
    drainage    Pc >= gamma / R_msp, the MS-P meniscus of the throat (the exact entry
                curvature of a meniscus in a triangular window of spheres);
    imbibition  the paper's body criterion 2 gamma / max(r_i, r_ij) plus cooperative filling
                by pendular rings and snap-off (mechanisms b, c, d), on merged pores in a
                scene (``[network] merge = "overlap:1"`` unless the scene sets it).
``yade`` (what Yade's TwoPhaseFlowEngine does; measured values in docs/method.md):
    drainage    Pc >= gamma / r_ij with the MS-P throat radius (network.throat_radius_msp);
    imbibition  Pc <= gamma / r_i (pore body only).
    Note: the TwoPhaseFlowEngine source read for this module (functions getMinDrainagePc /
    getMaxImbibitionPc) uses max(gamma/r_ij, gamma/r_j) for drainage and
    min(gamma/r_i, gamma/r_ij) = gamma/max(r_i, r_ij) for imbibition; both variants can be
    expressed with :class:`Convention` (``drainage_body=True``, ``imbibition_body="max"``).

Contact angles (`contact_angle`): ``receding_angle_deg`` theta_r multiplies the inscribed
drainage criterion (and a body criterion) by cos(theta_r) and enters the MS-P radius itself
(computed at theta_r by the network build); ``advancing_angle_deg`` theta_a multiplies every
imbibition criterion by cos(theta_a). Both default to 0 (the numbers above bit for bit).

Thresholds are kept in units of 1/m (Pc / gamma): gamma only rescales them, so one invasion
order serves every gamma. Ties: radii are first rounded to 32 significant bits (relative
2.3e-10, see `snap`), so radii that a lattice makes equal up to floating-point noise give
bit-identical thresholds and are invaded as one level, whatever the input order.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..network.core import NetworkError, PoreNetwork
from .contact_angle import ANGLE_FIELDS, check_angle, cos_deg


@dataclass(frozen=True)
class Convention:
    """Invasion criteria.

    drainage_factor  c_d in Pc = c_d gamma / r (2 for a spherical cap, 1 in Yade's code)
    drainage_radius  "inscribed" (network.throat_radius) or "msp" (network.throat_radius_msp)
    drainage_body    also require Pc >= c_d gamma / r_j of the invaded unit (Yade's code)
    imbibition_factor c_i in Pc = c_i gamma / R
    imbibition_body  "max": R = max(r_i, r_ij) (paper); "pore": R = r_i (Yade preset; a
                     degenerate unit without inscribed sphere, r_i = 0, takes R = r_ij)
    receding_angle_deg  theta_r [degrees, 0 <= theta_r < 90] of drainage: Pc = c_d gamma
                     cos(theta_r) / r_ij (inscribed) or c_d gamma / R_msp(theta_r) (MS-P, the
                     network's radii must be built at theta_r); see `contact_angle`
    advancing_angle_deg  theta_a [degrees, 0 <= theta_a < 90] of imbibition: Pc = c_i gamma
                     cos(theta_a) / R
    """

    name: str
    drainage_factor: float
    drainage_radius: str
    imbibition_factor: float
    imbibition_body: str
    drainage_body: bool = False
    receding_angle_deg: float = 0.0
    advancing_angle_deg: float = 0.0

    def __post_init__(self) -> None:
        for f in ("drainage_factor", "imbibition_factor"):
            v = getattr(self, f)
            if not (isinstance(v, int | float) and np.isfinite(v) and v > 0):
                raise ValueError(f"Convention.{f}: {v!r}, allowed a finite number > 0")
        if self.drainage_radius not in ("inscribed", "msp"):
            raise ValueError(f"Convention.drainage_radius: {self.drainage_radius!r}, "
                             "allowed 'inscribed' or 'msp'")
        if self.imbibition_body not in ("max", "pore"):
            raise ValueError(f"Convention.imbibition_body: {self.imbibition_body!r}, "
                             "allowed 'max' or 'pore'")
        for f in ANGLE_FIELDS:
            object.__setattr__(self, f, check_angle(f"Convention.{f}", getattr(self, f)))

    def with_angles(self, receding_angle_deg=None, advancing_angle_deg=None) -> Convention:
        """This convention with the contact angles [degrees] that are not None replaced."""
        ch = {k: v for k, v in zip(ANGLE_FIELDS, (receding_angle_deg, advancing_angle_deg),
                                   strict=True) if v is not None}
        return replace(self, **ch) if ch else self


PRESETS: dict[str, Convention] = {
    "paper": Convention("paper", 2.0, "inscribed", 2.0, "max"),
    "yade": Convention("yade", 1.0, "msp", 1.0, "pore"),
    "grains": Convention("grains", 1.0, "msp", 2.0, "max"),
}


def get_convention(preset: str | Convention) -> Convention:
    """The Convention for a preset name (or the Convention itself)."""
    if isinstance(preset, Convention):
        return preset
    if preset not in PRESETS:
        raise ValueError(f"preset: {preset!r}, allowed {', '.join(map(repr, PRESETS))} "
                         "or a Convention")
    return PRESETS[preset]


SNAP_BITS = 32


def snap(r: np.ndarray) -> np.ndarray:
    """Round to SNAP_BITS significant bits: the resolution below which two radii (and so two
    thresholds) count as equal."""
    m, e = np.frexp(np.asarray(r, dtype=np.float64))
    return np.ldexp(np.round(m * 2.0**SNAP_BITS) / 2.0**SNAP_BITS, e)


def _finite_nonneg(name: str, a: np.ndarray) -> None:
    bad = ~np.isfinite(a) | (a < 0)
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        raise NetworkError(f"{name}[{i}] = {a[i]!r}: radii must be finite and >= 0 "
                           f"({int(bad.sum())} bad values)")


def throat_open(network: PoreNetwork) -> np.ndarray:
    """(T,) bool: throats that connect their units (inscribed radius > 0); closed throats
    (r_ij = 0) are never invaded and never connect a phase."""
    r = network.throat_radius
    _finite_nonneg("throat_radius", r)
    return r > 0


def directed_thresholds(network: PoreNetwork, conv: Convention, process: str,
                        target: np.ndarray, throat: np.ndarray) -> np.ndarray:
    """Threshold Pc / gamma [1/m] for invading unit ``target[e]`` through ``throat[e]``.

    process "drainage" (air invades, Pc must rise above it) or "imbibition" (water invades,
    Pc must fall below it). Infinite where a zero radius allows no finite Pc (closed throats
    are left to the caller: they are never invaded).
    """
    if process == "drainage" and conv.receding_angle_deg != 0:
        return _drainage_at_angle(network, conv, target, throat)
    if process == "imbibition" and conv.advancing_angle_deg != 0:
        flat = replace(conv, advancing_angle_deg=0.0)
        return cos_deg(conv.advancing_angle_deg) * directed_thresholds(
            network, flat, process, target, throat)
    with np.errstate(divide="ignore"):
        if process == "drainage":
            if conv.drainage_radius == "inscribed":
                rt = snap(network.throat_radius)
            else:
                msp = network.require("throat_radius_msp")
                _finite_nonneg("throat_radius_msp", msp)
                _check_msp_angle(network, conv.receding_angle_deg)
                rt = snap(msp)
            if not conv.drainage_body:
                thr_t = np.where(rt > 0, conv.drainage_factor / np.where(rt > 0, rt, 1.0), np.inf)
                return thr_t[throat]
            r = np.minimum(rt[throat], snap(_pore_radius(network))[target])
            return np.where(r > 0, conv.drainage_factor / np.where(r > 0, r, 1.0), np.inf)
        if process == "imbibition":
            rp = snap(_pore_radius(network))[target]
            rt = snap(network.throat_radius)[throat]
            if conv.imbibition_body == "max":
                big = np.maximum(rp, rt)
            else:   # a degenerate unit without inscribed sphere (r_i = 0) takes the throat's
                big = np.where(rp > 0, rp, rt)
            return conv.imbibition_factor / big   # > 0 on every open throat (r_ij > 0)
    raise ValueError(f"process: {process!r}, allowed 'drainage' or 'imbibition'")


def msp_angle(network: PoreNetwork) -> float:
    """The receding angle [degrees] the network's MS-P radii were computed at (0 if not
    recorded: every network built before contact angles existed)."""
    return float(network.metadata.get("msp_receding_angle_deg", 0.0))


def _check_msp_angle(network: PoreNetwork, theta: float) -> None:
    built = msp_angle(network)
    if built != theta:
        raise NetworkError(f"receding_angle_deg: {theta!r}, but this network's MS-P throat "
                           f"radii were computed at {built!r} degrees; build it with "
                           f"build_network(..., msp=True, receding_angle_deg={theta!r})")


def _drainage_at_angle(network: PoreNetwork, conv: Convention, target: np.ndarray,
                       throat: np.ndarray) -> np.ndarray:
    """Drainage thresholds at theta_r > 0: c_d cos(theta_r) / r_ij (inscribed) or
    c_d / R_msp(theta_r) (MS-P), a body criterion c_d cos(theta_r) / r_j on top."""
    c = cos_deg(conv.receding_angle_deg)
    if conv.drainage_radius == "inscribed":
        rt, k = snap(network.throat_radius), c
    else:
        msp = network.require("throat_radius_msp")
        _finite_nonneg("throat_radius_msp", msp)
        _check_msp_angle(network, conv.receding_angle_deg)
        rt, k = snap(msp), 1.0           # theta_r is inside R_msp
    with np.errstate(divide="ignore"):
        thr = np.where(rt > 0, conv.drainage_factor * k / np.where(rt > 0, rt, 1.0),
                       np.inf)[throat]
    if conv.drainage_body:
        rj = snap(_pore_radius(network))[target]
        with np.errstate(divide="ignore"):
            body = np.where(rj > 0, conv.drainage_factor * c / np.where(rj > 0, rj, 1.0),
                            np.inf)
        thr = np.maximum(thr, body)
    return thr


def _pore_radius(network: PoreNetwork) -> np.ndarray:
    rp = network.require("pore_radius")
    _finite_nonneg("pore_radius", rp)
    return rp
