"""Pressure calibration: the porosity range a confining pressure allows.

A packing compacted at pressure P with the initial friction mu0 ends at its loosest
porosity phi(mu0, P); lowering the friction to 0 at the same pressure gives its densest,
phi(0, P). The friction-reduction protocol of `make_packing` (Chareyre et al. 2002) reaches
a target porosity at P only between the two, so a sweep over porosities first measures this
bracket over a range of pressures (workflows/agm_sweep.py) and then picks, for each target,
a pressure whose bracket holds it.

    from granpore.packing.calibration import calibrate_pressure
    cal = calibrate_pressure(scene.replace(**{"packing.pressure": 1000.0}))
    cal.initial.porosity_nominal, cal.frictionless.porosity_nominal

`calibrate` runs the two stages on any `dem_protocol.Simulation` (LAMMPS, or a fake in the
tests); `calibrate_pressure` sets a scene up as `make_packing` does and runs it in LAMMPS.
"""

from __future__ import annotations

import dataclasses
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .dem_protocol import CompactionController, DEMSettings, DEMState, Simulation

__all__ = ["CalibrationPoint", "PressureCalibration", "calibrate", "calibrate_pressure"]


@dataclass(frozen=True)
class CalibrationPoint:
    """A packing in strict equilibrium at one friction (SI units).

    Attributes
    ----------
    friction_deg : float
        Sliding friction angle [deg].
    porosity_nominal : float
        1 - (sum of sphere volumes) / box volume [-].
    porosity_void : float
        Box minus the union of the spheres (pair lenses and wall caps removed) [-].
    coordination : float
        Mean contacts per sphere (LAMMPS).
    mean_overlap_ratio : float
        Mean overlap over contacts, delta / ((r_i + r_j) / 2) [-].
    pressure : float
        Confining pressure reached [Pa].
    unbalanced : float
        Unbalanced force ratio [-].
    """

    friction_deg: float
    porosity_nominal: float
    porosity_void: float
    coordination: float
    mean_overlap_ratio: float
    pressure: float
    unbalanced: float


@dataclass(frozen=True)
class PressureCalibration:
    """The porosity bracket of one pressure: `initial` (friction mu0, the loosest) and
    `frictionless` (friction 0, the densest); `pressure` the confining pressure [Pa], `steps`
    the DEM steps of both stages, `wall_time_s` [s]."""

    pressure: float
    initial: CalibrationPoint
    frictionless: CalibrationPoint
    steps: int
    wall_time_s: float

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (JSON-able)."""
        return asdict(self)


def _point(loop: CompactionController, s: DEMState) -> CalibrationPoint:
    sim = loop.sim
    return CalibrationPoint(friction_deg=loop.deg(), porosity_nominal=s.porosity_nominal,
                            porosity_void=sim.void_porosity(), coordination=s.coordination,
                            mean_overlap_ratio=sim.mean_overlap_ratio(), pressure=s.pressure,
                            unbalanced=s.unbalanced)


def calibrate(sim: Simulation, settings: DEMSettings,
              progress: Callable[[dict], None] | None = None) -> PressureCalibration:
    """Compact at the settings' pressure with the initial friction, then lower it to 0.

    The controller's own phases (`dem_protocol.CompactionController`): compression of the
    loose cloud to a load-bearing packing at friction mu0 and its strict equilibrium; then
    friction 0 at the same pressure, settled (loose criterion, then strict equilibrium).

    Parameters
    ----------
    sim : dem_protocol.Simulation
        The simulation, holding the initial cloud.
    settings : dem_protocol.DEMSettings
        The derived DEM settings (pressure [Pa], friction0, step budget, tolerances).
    progress : callable, optional
        As for `make_packing`.

    Returns
    -------
    PressureCalibration

    Raises
    ------
    DEMError
        A stage did not settle within settings.max_steps (counted over both stages), or the
        integration became unstable.
    """
    t0 = time.perf_counter()
    loop = CompactionController(sim, settings, progress)
    initial = _point(loop, loop.final(loop.compress()))
    loop.mu = 0.0
    sim.set_friction(0.0)
    frictionless = _point(loop, loop.final(loop.settle(strict=False)))
    return PressureCalibration(settings.pressure, initial, frictionless, loop.steps,
                               time.perf_counter() - t0)


def calibrate_pressure(scene, *, workdir: str | Path | None = None,
                       progress: Callable[[dict], None] | None = None,
                       simulation: Callable[[DEMSettings, Path, Path], Simulation] | None = None,
                       ) -> PressureCalibration:
    """The porosity bracket [phi(0, P), phi(mu0, P)] of a scene's confining pressure P.

    The scene is set up exactly as `make_packing` sets it up (radii, settings, the same
    deterministic loose cloud: `lammps_driver.write_initial_cloud`) and compacted at
    ``packing.pressure`` with the initial friction ``material.friction_deg``, then brought to
    equilibrium at friction 0 (`calibrate`). The target porosity and its tolerance play no
    part.

    Parameters
    ----------
    scene : granpore.scene.Scene
        Radii, material, ``packing.pressure`` [Pa], boundary, seed and step budget
        ``packing.max_steps`` (for both stages together).
    workdir : path-like, optional
        Folder for the initial data file (and LAMMPS's scratch files); a temporary folder
        otherwise.
    progress : callable, optional
        As for `make_packing`.
    simulation : callable, optional
        ``simulation(settings, datafile, workdir)`` returns the `dem_protocol.Simulation` to
        run (default `lammps_driver.LammpsSimulation`, no log file); closed afterwards if it
        has a ``close`` method.

    Returns
    -------
    PressureCalibration
        ``initial`` (friction mu0) and ``frictionless`` (friction 0): nominal and void
        porosity [-], coordination, mean overlap ratio, pressure [Pa]; DEM steps and wall
        time [s].

    Raises
    ------
    DEMError
        A stage did not settle within ``packing.max_steps`` (raise it), or LAMMPS failed.

    References
    ----------
    Chareyre, Briancon & Villard (2002), Geosynthetics International 9(2):97-123;
    Sweijen et al. (2016), Transport in Porous Media 113:207-226 (section 3.1).
    """
    from .lammps_driver import LammpsSimulation, write_initial_cloud

    if simulation is None:
        def simulation(settings, datafile, wd):
            return LammpsSimulation(settings, datafile, wd, None)

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="granpore_cal_") as tmp:
        wd = Path(workdir) if workdir is not None else Path(tmp)
        wd.mkdir(parents=True, exist_ok=True)
        datafile = wd / "initial.data"
        st = write_initial_cloud(scene, datafile)
        sim = simulation(st, datafile, wd)
        try:
            cal = calibrate(sim, st, progress)
        finally:
            close = getattr(sim, "close", None)
            if close is not None:
                close()
    return dataclasses.replace(cal, wall_time_s=time.perf_counter() - t0)
