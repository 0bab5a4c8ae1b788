"""LAMMPS driver: compact a scene's spheres to its target porosity (the only module importing
the `lammps` Python module).

    packing = make_packing(scene, progress=print, workdir="out/dem", nprocs=1)

The control loop is `dem_protocol` (its physics: docs/dem_protocol_notes.md); the LAMMPS
commands are in `lammps_inputs/*.in` (this module only sets their `${variables}`, includes
them, runs steps and reads the state). With a `workdir`, LAMMPS writes its full log there
(`log.lammps`: every command issued, a replayable record) next to the initial data file.

MPI (`nprocs > 1`): the same Python control loop runs on every rank of
`mpiexec -np K python -m granpore.packing.lammps_driver SPEC.json` (mpiexec from the mpich
wheel; the lammps module uses MPI_COMM_WORLD, no mpi4py needed); rank 0 writes the result,
the parent process reads it and forwards progress lines.
"""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .._atomic import jsonable
from ..periodic import wrap
from . import dem_protocol as _proto
from .core import Packing
from .dem_cloud import CloudError, cube_side, random_cloud
from .dem_protocol import (
    DEMError,
    DEMSettings,
    DEMState,
    TargetUnreachable,
    derive_settings,
    run_protocol,
)

__all__ = ["DEMError", "LammpsSimulation", "TargetUnreachable", "inputs_dir", "lammps_version",
           "make_packing", "static_state", "write_initial_cloud"]

log = logging.getLogger("granpore.dem")

_ERROR_HINTS = (
    ("Lost atoms", "atoms were lost: the time step is too large for E and the particle density "
                   "(lower packing.timestep_factor or raise packing.density_scaling)"),
    ("Out of range atoms", "atoms flew off: the time step is too large for E and the particle "
                           "density (lower packing.timestep_factor)"),
    ("Non-numeric", "NaN in the state: the time step is too large for E and the particle "
                    "density (lower packing.timestep_factor)"),
)


def inputs_dir() -> Path:
    """Folder with the LAMMPS input files (env GRANPORE_LAMMPS_INPUTS overrides)."""
    env = os.environ.get("GRANPORE_LAMMPS_INPUTS")
    if env:
        return Path(env)
    from .._resources import resource_dir

    return resource_dir("lammps_inputs")


def _new_lammps(logfile: str | None = None):
    from .._mpi import preload_mpi

    preload_mpi()
    from lammps import lammps

    return lammps(cmdargs=["-log", logfile or "none", "-screen", "none", "-nocite"])


def lammps_version() -> int:
    """LAMMPS version number (e.g. 20250722) of the installed module."""
    lmp = _new_lammps()
    try:
        return int(lmp.version())
    finally:
        lmp.close()


def write_data(path: Path, positions: np.ndarray, radii: np.ndarray, density: float,
               lower: np.ndarray, upper: np.ndarray) -> None:
    """LAMMPS data file for atom_style sphere (id type diameter density x y z)."""
    n = radii.shape[0]
    lines = ["granpore DEM initial cloud (SI units)", "", f"{n} atoms", "1 atom types", ""]
    for a, name in enumerate("xyz"):
        lines.append(f"{lower[a]:.17g} {upper[a]:.17g} {name}lo {name}hi")
    lines += ["", "Atoms # sphere", ""]
    ids = np.arange(1, n + 1)
    body = np.column_stack([ids, np.ones(n), 2.0 * radii, np.full(n, density), positions])
    text = "\n".join(lines) + "\n" + "\n".join(
        f"{int(r[0])} 1 {r[2]:.17g} {r[3]:.17g} {r[4]:.17g} {r[5]:.17g} {r[6]:.17g}"
        for r in body) + "\n"
    path.write_text(text)


# ------------------------------------------------------------------------ the simulation
class LammpsSimulation:
    """One LAMMPS instance running the granpore input files (implements
    `dem_protocol.Simulation`)."""

    def __init__(self, settings: DEMSettings, datafile: Path, workdir: Path,
                 logfile: str | None, rank: int = 0):
        self.settings = st = settings
        self.workdir = workdir
        self.rank = rank
        self.lmp = _new_lammps(logfile)
        self.steps = 0
        self.loop_time = 0.0      # seconds LAMMPS spent time-stepping (its "Loop time")
        self.pre = True
        self.vsolid = float(4.0 / 3.0 * math.pi * np.sum(st.radii**3))
        self.control = (st.pressure, st.gain_settle, st.rate_settle)
        self.mu = st.friction0
        self.halt_expr = "0"
        self._vars(inputs=str(inputs_dir()), bnd="p" if st.boundary == "periodic" else "f",
                   datafile=str(datafile))
        self._cmd("include ${inputs}/granpore_box.in")
        self._cmd("read_data ${datafile}")
        self._setup()

    # -- plumbing
    def _cmd(self, c: str) -> None:
        try:
            self.lmp.command(c)
        except Exception as exc:  # LAMMPS errors come as plain Exception
            raise _translate(exc, self.settings) from None

    def _vars(self, **kv: Any) -> None:
        for k, v in kv.items():
            text = v if isinstance(v, str) else f"{v:.17g}"
            self._cmd(f'variable {k} string "{text}"')

    def _setup(self) -> None:
        st = self.settings
        self._vars(skin=st.skin, dt=st.timestep, E=st.youngs_modulus, nu=st.poisson_ratio,
                   restitution=st.restitution, mu=self.mu, rolling=st.rolling,
                   cundall=_proto.CUNDALL, vsolid=self.vsolid,
                   walls="granpore_walls.in" if st.boundary == "walls" else "granpore_nowalls.in",
                   ptarget=self.control[0], gain=self.control[1], maxrate=self.control[2])
        # also after read_restart: the restored pair style has a zero cutoff (no ghosts across
        # the periodic faces); a new pair_style granular picks up the contact history
        self._cmd("include ${inputs}/granpore_contact.in")
        self._cmd("include ${inputs}/granpore_setup.in")
        self._cmd(f"variable halt equal {self.halt_expr}")
        self._cmd(f"fix halt all halt {_proto.HALT_EVERY} v_halt > 0.5 error continue message no")
        self._cmd(f"thermo {_proto.CHECK_STEPS}")
        self.pre = True

    # -- the interface dem_protocol uses
    def set_friction(self, mu: float) -> None:
        """Reissue pair_coeff with friction mu (contact history kept)."""
        self.mu = mu
        self._vars(mu=mu)
        self._cmd("include ${inputs}/granpore_friction.in")
        self.pre = True

    def set_control(self, pressure: float, gain: float, maxrate: float) -> None:
        """Re-include granpore_compress.in with the new target, gain and rate limit."""
        self.control = (pressure, gain, maxrate)
        self._vars(ptarget=pressure, gain=gain, maxrate=maxrate, dt=self.settings.timestep)
        self._cmd("timestep ${dt}")     # the contact-period cap depends on the pressure
        self._cmd("unfix press")
        self._cmd("include ${inputs}/granpore_compress.in")
        self.pre = True

    def set_pressure_offset(self, c: float) -> None:
        """Integral term: the controller aims at ptarget x (1 + c)."""
        self._cmd(f"variable pfix equal {self.control[0] * (1.0 + c):.12g}")

    def _set_halt(self, halt: tuple | None) -> None:
        """fix halt condition (evaluated every HALT_EVERY steps inside LAMMPS)."""
        if halt is None:
            expr = "0"
        else:
            kind, *v = halt
            g = [f"{float(x):.12g}" for x in v]
            # only cheap quantities here (checked every few steps): the coordination number
            # needs a neighbour list build each time
            if kind == "gas":          # porosity < phi or P > p
                expr = f"(v_porosity<{g[0]})+(v_pconf>{g[1]})"
            elif kind == "pressure":   # P > p
                expr = f"v_pconf>{g[0]}"
            elif kind == "porosity":   # porosity corrected to the target pressure < phi
                expr = (f"(v_pconf>0)*(1-(1-v_porosity)*({g[1]}/(v_pconf+(v_pconf<=0)))^{g[2]}"
                        f"<{g[0]})")
            else:
                raise ValueError(f"halt condition {halt!r}")
        if expr != self.halt_expr:
            self.halt_expr = expr
            self._cmd(f"variable halt equal {expr}")

    def run(self, nsteps: int, halt: tuple | None = None) -> DEMState:
        """Run nsteps (fix halt may stop it early) and read the state from thermo."""
        self._set_halt(halt)
        before = int(self.lmp.extract_global("ntimestep"))
        t_run = time.perf_counter()
        self._cmd(f"run {int(nsteps)} pre {'yes' if self.pre else 'no'} post no")
        t_run = time.perf_counter() - t_run
        self.pre = False
        after = int(self.lmp.extract_global("ntimestep"))
        self.steps += after - before
        halted = (after - before) < int(nsteps)
        if halted:  # fix halt stops without thermo output: evaluate the state here
            self.loop_time += t_run      # (thermo cpu is not available after fix halt)
            self._cmd("run 0 pre yes post no")
        th = self.lmp.last_thermo()
        if not th or int(th.get("Step", -1)) != after:
            raise DEMError(f"no thermo output at step {after} (LAMMPS state unknown)")
        if not halted:
            self.loop_time += float(th["CPU"])
        return DEMState(step=self.steps, porosity_nominal=float(th["v_porosity"]),
                     pressure=float(th["v_pconf"]), pressure_virial=float(th["c_pvir"]),
                     coordination=float(th["v_coordination"]),
                     coordination_bearing=float(th["v_zmech"]),
                     bearing_fraction=float(th["v_bearing_fraction"]),
                     bearing_volume_fraction=float(th["v_bearing_volume_fraction"]),
                     unbalanced=float(th["v_unbalanced"]), kinetic_energy=float(th["KinEng"]),
                     volume=float(th["Volume"]), halted=halted)

    def packing(self) -> Packing:
        """The current state as a Packing (positions wrapped into the box)."""
        n = self.settings.n
        x = np.ctypeslib.as_array(self.lmp.gather_atoms("x", 1, 3)).reshape(n, 3).copy()
        r = np.ctypeslib.as_array(self.lmp.gather_atoms("radius", 1, 1)).reshape(n).copy()
        lo, hi, *_ = self.lmp.extract_box()
        lo, hi = np.array(lo, float), np.array(hi, float)
        per = self.settings.boundary == "periodic"
        if per:  # atoms may sit outside the box between re-neighbourings
            x = wrap(x, lo, hi, True)
        else:    # walls: centres are inside up to round-off
            x = np.clip(x, lo, hi)
        return Packing(x, r, lo, hi, (per, per, per))

    def void_porosity(self) -> float:
        """True void fraction of the current packing (porosity.void_porosity)."""
        return self.packing().void_porosity()

    def mean_overlap_ratio(self) -> float:
        """Mean overlap / radius, delta / ((r_i + r_j)/2), over contacts."""
        from .contacts import contacts

        p = self.packing()
        c = contacts(p)
        if len(c) == 0:
            return float("nan")
        return float(np.mean(c.overlap / (0.5 * (p.radii[c.i] + p.radii[c.j]))))

    def contact_period_min(self) -> float:
        """Shortest Hertz contact period 2 pi sqrt(m*/k) [s] over the current contacts, k =
        2 E* sqrt(R* delta) at each contact's overlap (nan without contacts)."""
        from .contacts import contacts

        p = self.packing()
        c = contacts(p)
        if len(c) == 0:
            return float("nan")
        st = self.settings
        r1, r2 = p.radii[c.i], p.radii[c.j]
        e_star = st.youngs_modulus / (2.0 * (1.0 - st.poisson_ratio**2))
        k = 2.0 * e_star * np.sqrt(r1 * r2 / (r1 + r2) * c.overlap)
        m1, m2 = (st.density * 4.0 / 3.0 * math.pi * x**3 for x in (r1, r2))
        return float(np.min(2.0 * math.pi * np.sqrt(m1 * m2 / (m1 + m2) / k)))

    def quench(self) -> None:
        """Set all velocities and angular velocities to zero (stops inertial sliding)."""
        self._cmd("velocity all set 0.0 0.0 0.0")
        self._cmd("set group all omega 0.0 0.0 0.0")

    def checkpoint(self, name: str) -> None:
        """Save the state (with the contact history) to a restart file. The pressure fix is
        left out: its restart data would reset the box rates on restore."""
        self._cmd("unfix press")
        self._cmd(f"write_restart {self.workdir / (name + '.restart')}")
        self._cmd("include ${inputs}/granpore_compress.in")
        self.pre = True

    def restore(self, name: str) -> None:
        """clear, read_restart, set everything up again."""
        self._cmd("clear")
        self._cmd(f"read_restart {self.workdir / (name + '.restart')}")
        self._setup()

    def time_plain_run(self, nsteps: int) -> float:
        """Wall time [s] of one uninterrupted `run nsteps` (benchmarks)."""
        self._set_halt(None)
        t = time.perf_counter()
        self._cmd(f"run {int(nsteps)} pre yes post no")
        return time.perf_counter() - t

    def close(self) -> None:
        """Close the LAMMPS instance."""
        self.lmp.close()


def _translate(exc: Exception, st: DEMSettings) -> DEMError:
    msg = str(exc).strip()
    for key, hint in _ERROR_HINTS:
        if key in msg:
            return DEMError(f"LAMMPS: {msg.splitlines()[0]} -- {hint} "
                            f"(time step {st.timestep:.3g} s, E {st.youngs_modulus:.3g} Pa, "
                            f"density {st.density:.3g} kg/m^3)")
    return DEMError(f"LAMMPS: {msg}")


# ------------------------------------------------------------------------ static evaluation
def static_state(packing: Packing, youngs_modulus: float, poisson_ratio: float, *,
                 restitution: float = 0.9, friction: float = 0.5,
                 density: float = 1000.0) -> dict[str, Any]:
    """Contact forces and stress of a packing as granpore's LAMMPS input files compute them.

    Runs 0 steps (periodic axes from the packing; bounded axes get frictionless walls only
    when all three are bounded). Returns {"forces": (N, 3) [N], "pressure": contact-virial
    pressure [Pa], "pressure_tensor": (6,) [Pa], "coordination": contacts per sphere}.
    For tests and for checking packings made elsewhere.
    """
    n = packing.n
    per = packing.periodic
    if any(per) and not all(per):
        raise DEMError("static_state: mixed periodic and bounded axes are not supported")
    with tempfile.TemporaryDirectory(prefix="granpore_static_") as tmp:
        data = Path(tmp) / "static.data"
        write_data(data, packing.positions, packing.radii, density, packing.lower,
                   packing.upper)
        lmp = _new_lammps()
        try:
            def cmd(c):
                try:
                    lmp.command(c)
                except Exception as exc:
                    raise DEMError(f"LAMMPS: {exc}") from None

            vals = {"inputs": str(inputs_dir()), "bnd": "p" if all(per) else "f",
                    "datafile": str(data), "skin": f"{0.1 * float(packing.radii.min()):.17g}",
                    "dt": "1e-9", "E": f"{youngs_modulus:.17g}", "nu": f"{poisson_ratio:.17g}",
                    "restitution": f"{restitution:.17g}", "mu": f"{friction:.17g}",
                    "rolling": "", "cundall": "0", "vsolid": f"{packing.sphere_volume:.17g}",
                    "walls": "granpore_nowalls.in" if all(per) else "granpore_walls.in",
                    "ptarget": "1", "gain": "1", "maxrate": "1"}
            for k, v in vals.items():
                cmd(f'variable {k} string "{v}"')
            cmd("include ${inputs}/granpore_box.in")
            cmd("read_data ${datafile}")
            cmd("include ${inputs}/granpore_contact.in")
            cmd("include ${inputs}/granpore_setup.in")
            cmd("unfix press")
            cmd("run 0 post no")
            f = np.ctypeslib.as_array(lmp.gather_atoms("f", 1, 3)).reshape(n, 3).copy()
            th = lmp.last_thermo()
            ptensor = np.array(lmp.numpy.extract_compute("pvir", 0, 1), dtype=float).copy()
            return {"forces": f, "pressure": float(th["c_pvir"]),
                    "pressure_confining": float(th["v_pconf"]),
                    "pressure_tensor": ptensor, "coordination": float(th["v_coordination"])}
        finally:
            lmp.close()


# ------------------------------------------------------------------------ benchmarks
def pair_style_cost(packing: Packing, settings: DEMSettings,
                    nsteps: int = 2000) -> dict[str, float]:
    """Wall time per step [s] of `pair granular` (granpore's contact law) and of the legacy
    `pair gran/hertz/history` on the same packing (fixed periodic box, nve/sphere, Cundall
    damping), for the benchmark. The legacy style gets the same Hertz normal stiffness
    (kn = 4/3 E*), a Mindlin-like tangential stiffness, the same friction coefficient."""
    e_star = settings.youngs_modulus / (2.0 * (1.0 - settings.poisson_ratio**2))
    kn = 4.0 / 3.0 * e_star
    kt = kn * 2.0 * (1.0 - settings.poisson_ratio) / (2.0 - settings.poisson_ratio)
    # viscous damping rate [1/s] of the legacy style, of the order of the contact frequency
    gamman = 2.0 * dem_damping_rate(settings)
    styles = {
        "granular": ("pair_style granular\n"
                     f"pair_coeff * * hertz/material {settings.youngs_modulus:.10g} "
                     f"{settings.restitution:.10g} {settings.poisson_ratio:.10g} tangential "
                     f"mindlin NULL 1.0 {settings.friction0:.10g} damping coeff_restitution"),
        "gran/hertz/history": (f"pair_style gran/hertz/history {kn:.10g} {kt:.10g} "
                               f"{gamman:.10g} {0.5 * gamman:.10g} {settings.friction0:.10g} 1\n"
                               "pair_coeff * *"),
    }
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory(prefix="granpore_pairs_") as tmp:
        data = Path(tmp) / "p.data"
        write_data(data, packing.positions, packing.radii, settings.density, packing.lower,
                   packing.upper)
        for name, pair in styles.items():
            lmp = _new_lammps()
            try:
                lmp.commands_string(f"""
units si
atom_style sphere
atom_modify map array
boundary p p p
newton on
comm_modify vel yes
read_data {data}
neighbor {settings.skin:.10g} bin
neigh_modify delay 0 every 1 check yes
timestep {settings.timestep:.10g}
{pair}
fix 1 all nve/sphere
fix 2 all damping/cundall {_proto.CUNDALL} {_proto.CUNDALL}
thermo {nsteps}
run 100
""")
                t = time.perf_counter()
                lmp.command(f"run {int(nsteps)} pre yes post no")
                out[name] = (time.perf_counter() - t) / nsteps
            finally:
                lmp.close()
    return out


def dem_damping_rate(settings: DEMSettings) -> float:
    """Contact frequency 2 pi / contact period [1/s] at the estimated overlap."""
    return 2.0 * math.pi / settings.contact_period


def plain_run_time(packing: Packing, settings: DEMSettings, nsteps: int, workdir: str | Path, *,
                   compress: bool = False) -> tuple[float, float]:
    """The raw-LAMMPS baseline of the benchmark: granpore's input files on a packing, one
    uninterrupted `run nsteps` at friction mu0 under pressure control. compress=False: the
    settling controller; compress=True: the fast controller of the loose cloud (compress to
    the target pressure at the gas rate, then hold it), as the protocol's trajectory does.
    Returns (wall time including LAMMPS start-up and reading the data, time of the run) [s].
    """
    wd = Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    data = wd / "plain.data"
    write_data(data, packing.positions, packing.radii, settings.density, packing.lower,
               packing.upper)
    t0 = time.perf_counter()
    sim = LammpsSimulation(settings, data, wd, None)
    try:
        if compress:
            sim.set_control(settings.pressure, 20.0 * settings.rate_gas, settings.rate_gas)
        else:
            sim.set_control(settings.pressure, settings.gain_settle, settings.rate_settle)
        sim._cmd(f"thermo {int(nsteps)}")
        t_run = sim.time_plain_run(nsteps)
        return time.perf_counter() - t0, t_run
    finally:
        sim.close()


# ------------------------------------------------------------------------ public API
def initial_cloud(settings: DEMSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Deterministic loose cloud for the settings: (positions, lower, upper)."""
    rng = np.random.default_rng([settings.seed, 0xC10D])
    side = cube_side(settings.radii, settings.initial_solid_fraction)
    try:
        x = random_cloud(settings.radii, side, rng, periodic=settings.boundary == "periodic")
    except CloudError as exc:
        raise DEMError(f"initial cloud: {exc} (now {settings.initial_solid_fraction})") from None
    return x, np.zeros(3), np.full(3, side)


def write_initial_cloud(scene, path: str | Path) -> DEMSettings:
    """The DEM set-up of a scene: its radii (`Scene.sample_radii`), the derived settings
    (`dem_protocol.derive_settings`) and the deterministic loose cloud (`initial_cloud`),
    written to `path` as a LAMMPS data file. Returns the settings (SI units)."""
    radii = scene.sample_radii()
    st = derive_settings(scene, radii)
    x, lo, hi = initial_cloud(st)
    write_data(Path(path), x, radii, st.density, lo, hi)
    return st


def make_packing(scene, *, progress: Callable[[dict], None] | None = None,
                 workdir: str | Path | None = None, nprocs: int = 1) -> Packing:
    """Compact the scene's spheres in LAMMPS to its target porosity, in equilibrium under
    its confining pressure (DEM, Hertz-Mindlin contacts with Coulomb friction).

    A loose random cloud is compressed isotropically to the target pressure at the initial
    friction, then the friction is lowered step by step until the porosity reaches the
    target (Chareyre et al. 2002), and the packing is settled to a strict equilibrium
    (controller: `dem_protocol.CompactionController`; physics notes in
    docs/dem_protocol_notes.md).

    Parameters
    ----------
    scene : granpore.scene.Scene
        Radii (PSD and swelling), material (E [Pa], Poisson ratio, friction [deg],
        restitution, densities [kg/m^3]) and packing (target porosity and its definition,
        tolerances, pressure [Pa], boundary 'periodic' or 'walls', step budget, seed).
    progress : callable, optional
        Called with {"phase", "step", "porosity", "pressure" [Pa], "friction_deg",
        "unbalanced"} every CHECK_STEPS steps.
    workdir : path-like, optional
        Keep LAMMPS's log (log.lammps), the initial data file and granpore_variables.in
        (for ``lmp -in lammps_inputs/granpore_pack.in``) there; a temporary folder otherwise.
    nprocs : int, default 1
        MPI ranks (mpiexec from the mpich wheel) for large packings.

    Returns
    -------
    Packing
        Positions [m] wrapped into the box; `metadata` is the run report (porosities nominal
        and void, pressure [Pa], unbalanced force, coordination, steps, time step [s],
        friction schedule stages, LAMMPS version, wall time [s], ...), with the controller's
        final state (``final_state``: pressure [Pa], unbalanced force, kinetic energy [J],
        box volume [m^3], ...) and every derived DEM setting (``dem_settings``,
        `dem_protocol.DEMSettings.report`).

    Raises
    ------
    TargetUnreachable
        The target cannot be reached with the scene's pressure and friction (structured
        fields: reason, porosity_reached, suggested_pressure, ...).
    DEMError
        The compaction failed (step budget, unstable time step, LAMMPS error); the message
        names what was reached and the scene key to change.

    References
    ----------
    Sweijen et al. (2016), Transport in Porous Media 113:207-226 (section 3.1); Chareyre,
    Briancon & Villard (2002), Geosynthetics International 9(2):97-123 (friction reduction
    to a target porosity); Thompson et al. (2022), Computer Physics Communications
    271:108171 (LAMMPS).
    """
    t0 = time.perf_counter()
    if not isinstance(nprocs, int) or nprocs < 1:
        raise ValueError(f"nprocs: {nprocs!r}, allowed an integer >= 1")
    tmp = None
    if workdir is None:
        tmp = tempfile.TemporaryDirectory(prefix="granpore_dem_")
        wd = Path(tmp.name)
    else:
        wd = Path(workdir)
        wd.mkdir(parents=True, exist_ok=True)
    try:
        datafile = wd / "initial.data"
        st = write_initial_cloud(scene, datafile)
        write_variables(wd / "granpore_variables.in", st, datafile)
        logfile = str(wd / "log.lammps") if workdir is not None else None
        if nprocs == 1:
            packing, rep = _run_serial(st, datafile, wd, logfile, progress)
        else:
            packing, rep = _run_mpi(st, datafile, wd, logfile, progress, nprocs)
    finally:
        if tmp is not None:
            tmp.cleanup()
    packing.metadata = _report(scene, st, packing, rep, time.perf_counter() - t0, nprocs)
    return packing


def write_variables(path: Path, settings: DEMSettings, datafile: Path) -> None:
    """granpore_variables.in: every variable of lammps_inputs/granpore_pack.in, as LAMMPS
    index variables (a command-line -var overrides them), with the controller's friction
    schedule as the index variable friction_levels."""
    tol, target = settings.porosity_tolerance, settings.porosity_target
    v = {
        "inputs": str(inputs_dir()), "datafile": str(datafile),
        "dumpfile": str(path.parent / "granpore_pack.dump"),
        "bnd": "p" if settings.boundary == "periodic" else "f",
        "walls": "granpore_walls.in" if settings.boundary == "walls" else "granpore_nowalls.in",
        "skin": settings.skin, "dt": settings.timestep, "E": settings.youngs_modulus,
        "nu": settings.poisson_ratio,
        "restitution": settings.restitution, "rolling": settings.rolling, "cundall": _proto.CUNDALL,
        "vsolid": float(4.0 / 3.0 * math.pi * np.sum(settings.radii**3)),
        "ptarget": settings.pressure, "mu0": settings.friction0,
        "rate_gas": settings.rate_gas, "rate_settle": settings.rate_settle,
        "gain_settle": settings.gain_settle,
        "phi_gas_end": _proto.PHI_GAS_END, "z_bearing": _proto.Z_BEARING,
        "porosity_target": target, "porosity_stop": target + _proto.STOP_SHIFT * tol,
        "check_steps": _proto.CHECK_STEPS, "stage_steps": 20 * _proto.CHECK_STEPS,
    }
    lines = ["# granpore DEM variables for lammps_inputs/granpore_pack.in (SI units)"]
    for k, val in v.items():
        text = val if isinstance(val, str) else f"{val:.17g}"
        lines.append(f'variable {k} index "{text}"')
    # the controller's friction schedule (dem_protocol.friction_schedule), one value per stage
    levels = _proto.friction_schedule(settings.friction0, settings.friction_factor)
    lines.append("variable friction_levels index " + " ".join(f"{m:.17g}" for m in levels))
    path.write_text("\n".join(lines) + "\n")


def _final_state(state: DEMState) -> dict[str, float]:
    """The controller's last DEMState for the run report (SI units)."""
    return {"pressure": state.pressure, "unbalanced": state.unbalanced,
            "porosity_nominal": state.porosity_nominal,
            "pressure_virial": state.pressure_virial,
            "coordination_lammps": state.coordination,
            "kinetic_energy": state.kinetic_energy, "volume": state.volume}


def _run_serial(st, datafile, wd, logfile, progress, rank: int = 0):
    sim = LammpsSimulation(st, datafile, wd, logfile, rank)
    try:
        state, rep = run_protocol(sim, st, progress)
        packing = sim.packing()
        rep["lammps_version"] = int(sim.lmp.version())
        rep["lammps_loop_time_s"] = sim.loop_time
        rep["final_state"] = _final_state(state)
    finally:
        sim.close()
        (wd / "stage.restart").unlink(missing_ok=True)
    return packing, rep


def _report(scene, st: DEMSettings, packing: Packing, rep: dict, wall: float,
            nprocs: int) -> dict[str, Any]:
    from .contacts import bearing_coordination, contacts, coordination_number, overlap_ratios
    from .porosity import solid_volume

    c = contacts(packing)
    phi_nom = packing.nominal_porosity
    v_solid = solid_volume(packing, c)
    phi_void = 1.0 - v_solid / packing.volume
    ov = overlap_ratios(packing, c)
    # effective absorption ratio: the overlaps delete swollen volume. The kept volume per dry
    # volume, f(Q)^3 V_solid / sum V_sphere = 1 + (rho_s/rho_w)(Q_eff - 1), gives Q_eff
    m = scene.material
    rs, rw = m["solid_density"], m["water_density"]
    f3 = v_solid / packing.sphere_volume              # volume kept / swollen volume
    swollen3 = scene.swelling_factor() ** 3           # V_swollen / V_dry
    q_eff = 1.0 + (swollen3 * f3 - 1.0) * rw / rs
    final = rep.get("final_state", {})
    meta = {
        "porosity_nominal": phi_nom,
        "porosity_void": phi_void,
        "porosity_target": st.porosity_target,
        "porosity_definition": st.porosity_definition,
        "pressure": final.get("pressure"),
        "pressure_target": rep.get("pressure_target", st.pressure),
        "pressure_virial": final.get("pressure_virial"),
        "pressure_initial": rep.get("pressure_initial"),
        "unbalanced_force": final.get("unbalanced"),
        # translational kinetic energy [J] of the final state (LAMMPS 'ke', scaled density)
        "kinetic_energy": final.get("kinetic_energy"),
        "coordination_number": coordination_number(packing, c),
        **bearing_coordination(packing, c),
        **ov,
        "effective_absorption_ratio": q_eff,
        "absorption_ratio": float(m["absorption_ratio"]),
        "friction_initial_deg": float(m["friction_deg"]),
        "friction_final_deg": rep.get("friction_final_deg"),
        "friction_sliding_deg": rep.get("friction_sliding_deg"),
        "steps": rep.get("steps"),
        "timestep": st.timestep,
        "rayleigh_time": st.rayleigh_time,
        "timestep_factor": st.timestep_factor,
        "timestep_capped": st.timestep_capped,
        "timestep_contact_ratio": st.timestep_contact_ratio,
        "contact_period_min": st.contact_period_min,
        "damping_timestep_factor": st.damping_timestep_factor,
        "density_scaling": st.density_scaling,
        "particle_density": st.density,
        "particle_density_material": st.density_material,
        "inertial_number": I_effective(st),
        "cundall_damping": _proto.CUNDALL,
        "restitution": st.restitution,
        "boundary": st.boundary,
        "wall_time_s": wall,
        "lammps_loop_time_s": rep.get("lammps_loop_time_s"),
        "lammps_version": rep.get("lammps_version"),
        "n_particles": packing.n,
        "nprocs": nprocs,
        "seed": int(scene.seed),
        "scene_hash": scene.hash(),
        "converged": bool(rep.get("converged")),
        "stages": rep.get("stages", []),
        # the controller's last DEMState (SI; volume [m^3] of the box) and its DEMSettings
        "final_state": final,
        "dem_settings": st.report(),
    }
    return jsonable(meta)


def I_effective(settings: DEMSettings) -> float:  # noqa: N802 (physics symbol)
    """Inertial number of the settling controller in the simulated (scaled) dynamics."""
    d = 2.0 * float(settings.radii.mean())
    return settings.rate_settle * d * math.sqrt(settings.density / settings.pressure)


# ------------------------------------------------------------------------ MPI
def _run_mpi(st, datafile, wd, logfile, progress, nprocs):
    from .._mpi import lammps_env, mpiexec_path

    spec = {"settings": st.report(), "datafile": str(datafile), "workdir": str(wd),
            "logfile": logfile}
    np.save(wd / "radii.npy", st.radii)
    spec_path = wd / "dem_spec.json"
    spec_path.write_text(json.dumps(jsonable(spec)))
    result = wd / "dem_result.json"
    result.unlink(missing_ok=True)
    cmd = [mpiexec_path(), "-np", str(nprocs), sys.executable, "-m",
           "granpore.packing.lammps_driver", str(spec_path)]
    env = lammps_env()
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env=env) as proc:
        assert proc.stdout is not None
        for line in proc.stdout:
            if line.startswith("GRANPORE_PROGRESS ") and progress is not None:
                progress(json.loads(line[len("GRANPORE_PROGRESS "):]))
        err = proc.stderr.read() if proc.stderr else ""
        rc = proc.wait()
    if not result.is_file():
        raise DEMError(f"MPI run ({' '.join(cmd)}) failed with exit code {rc}: "
                       f"{err.strip()[-2000:]}")
    res = json.loads(result.read_text())
    if "error" in res:
        raise error_from_dict(res)
    z = np.load(wd / "dem_result.npz")
    per = st.boundary == "periodic"
    packing = Packing(z["positions"], z["radii"], z["lower"], z["upper"], (per, per, per))
    return packing, res["report"]


_ERROR_FIELDS = ("phase", "step", "reason", "porosity_reached", "porosity_target", "pressure",
                 "friction_deg", "suggested_pressure")


def error_to_dict(exc: DEMError) -> dict[str, Any]:
    """A DEMError / TargetUnreachable as JSON-able data (class name, message, structured
    fields): how an MPI rank hands its error to the parent process."""
    fields = {k: getattr(exc, k) for k in _ERROR_FIELDS if hasattr(exc, k)}
    return {"error": type(exc).__name__, "message": str(exc), "fields": jsonable(fields)}


def error_from_dict(d: dict[str, Any]) -> DEMError:
    """The exception `error_to_dict` described, structured fields included."""
    cls = TargetUnreachable if d["error"] == "TargetUnreachable" else DEMError
    fields = d.get("fields", {})
    if cls is DEMError:
        fields = {k: v for k, v in fields.items() if k in ("phase", "step")}
    return cls(d["message"], **fields)


def _settings_from_report(d: dict, radii: np.ndarray) -> DEMSettings:
    d = dict(d)
    d["radii"] = radii
    return DEMSettings(**d)


def _worker(spec_path: str) -> int:
    """Entry point of every MPI rank: run the protocol, rank 0 writes the result."""
    spec = json.loads(Path(spec_path).read_text())
    wd = Path(spec["workdir"])
    st = _settings_from_report(spec["settings"], np.load(wd / "radii.npy"))
    sim = None
    rank = int(os.environ.get("PMI_RANK", os.environ.get("OMPI_COMM_WORLD_RANK", "0")))

    def progress(d):
        if rank == 0:
            print("GRANPORE_PROGRESS " + json.dumps(jsonable(d)), flush=True)

    out: dict[str, Any]
    try:
        sim = LammpsSimulation(st, Path(spec["datafile"]), wd, spec["logfile"], rank)
        state, rep = run_protocol(sim, st, progress)
        packing = sim.packing()
        rep["lammps_version"] = int(sim.lmp.version())
        rep["lammps_loop_time_s"] = sim.loop_time
        rep["final_state"] = _final_state(state)
        if rank == 0:
            np.savez(wd / "dem_result.npz", positions=packing.positions, radii=packing.radii,
                     lower=packing.lower, upper=packing.upper)
        out = {"report": jsonable(rep)}
    except DEMError as exc:
        out = error_to_dict(exc)
    finally:
        if sim is not None:
            sim.close()
    if rank == 0:
        (wd / "stage.restart").unlink(missing_ok=True)
        tmp = wd / "dem_result.json.tmp"
        tmp.write_text(json.dumps(out))
        tmp.replace(wd / "dem_result.json")
    return 0


if __name__ == "__main__":  # pragma: no cover - run by mpiexec
    sys.exit(_worker(sys.argv[1]))
