"""DEM compaction protocol: settings from a scene and the friction-reduction controller.

This module does not import LAMMPS: `CompactionController` drives a `Simulation` (the
LAMMPS one is `lammps_driver.LammpsSimulation`; tests use a fake) that runs steps of the
input files in lammps_inputs/ and reports a `DEMState`. SI units.

* `derive_settings(scene, radii)` -> `DEMSettings`: contact law (Hertz normal, Mindlin
  tangential, Coulomb friction mu = tan(friction angle)), density scaling, and through
  `update_rates` the time step dt = min(timestep_factor x Rayleigh time of the smallest
  sphere, DT_CONTACT x period of the stiffest expected contact) x the damping factor
  g = sqrt(1 + z_t^2) - z_t, the neighbour skin and the pressure controller's rates and gain.
* `run_protocol(sim, settings)`: compress the loose cloud to the confining pressure at the
  initial friction, lower the friction (`friction_schedule`: mu <- mu x friction_factor, 0
  below MU_ZERO; Chareyre et al. 2002) with a porosity stop and lock, undo and redo a stage
  that overshoots, raise the pressure at friction 0 when packing.auto_pressure asks, and
  settle to the final equilibrium (pressure, unbalanced force, porosity in tolerance).
* Errors: `DEMError` (phase, step) and `TargetUnreachable` (reason, porosity_reached,
  suggested_pressure, ...), each naming the scene key to change.

The physics behind each constant and the measurements that set them (damping, time step cap,
stall windows, step counts) are in docs/dem_protocol_notes.md.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np

from ..errors import GranporeError

log = logging.getLogger("granpore.dem")

# ----------------------------------------------------------------- protocol constants
CUNDALL = 0.2          # local damping coefficient (forces and torques)
I_GAS = 0.3            # inertial number of the fast compression of the loose cloud
U_GAS = 1.0e-3         # ... but at most this strain per time step
I_SETTLE = 0.03        # inertial number limit of the pressure controller
C_GAIN = 0.05          # proportional gain x affine d ln P / d strain x time step
K_INTEGRAL = 0.3       # integral gain of the outer loop, per check interval
C_INTEGRAL_MAX = 0.5   # bound of the integral term (fraction of the target pressure)
PHI_GAS_END = 0.50     # the fast compression stops at this porosity ...
F_JAM = 0.3            # ... or when the pressure exceeds F_JAM x target
F_APPROACH = 0.8       # ... and F_APPROACH x target pressure (approach at I_SETTLE)
Z_SOLID = 2.5          # a settled packing has at least this coordination number
Z_BEARING = 3.0        # ... and its non-rattlers (>= 2 contacts) at least this one
BEARING_FRACTION = 0.25  # ... which hold at least this share of the solid volume
I_MAX_SIM = 0.3        # largest inertial number of the simulated (scaled) dynamics
STOP_SHIFT = 0.25      # stop a friction stage at porosity target + STOP_SHIFT x tolerance
SETTLE_FACTOR = 3.0    # intermediate stages: looser equilibrium criterion
MU_ZERO = 2.0e-3       # friction below this is set to 0
CHECK_STEPS = 200      # steps between equilibrium checks (also the progress interval)
HALT_EVERY = 10        # fix halt check interval [steps]
SKIN_FACTOR = 0.3      # neighbour skin = SKIN_FACTOR x mean radius
AUTO_MAX_FACTOR = 4.0  # auto_pressure: largest pressure increase per step
AUTO_MAX_PRESSURE_RATIO = 0.5   # auto_pressure: never above this x E
MAX_OVERSHOOTS = 4     # restores after an overshoot below target - tolerance
STALL_CHECKS = 5       # a stage ends when the porosity moved less than ...
STALL_FRACTION = 0.2   # ... this x tolerance over STALL_CHECKS check intervals
AUTO_MAX_STEPS = 12    # auto_pressure: pressure adjustments at most
LOCK_INTEGRAL_OFF = True
MAX_ITERATIONS = 60    # friction stages, restores and pressure changes at most
OVERLAP_MAX_COEFF = 15.0   # largest contact overlap delta/R* ~ this x (P/E*)^(2/3) (measured)
DT_CONTACT = 0.12      # time step <= DT_CONTACT x damping factor x stiffest contact period
UNB_STALL_CHECKS = 40  # no progress of the unbalanced force over this many checks ...
UNB_STALL_CYCLES = 4.0  # ... and this many slowest-mode periods (N^(1/3) contact periods)
UNB_STALL_INERTIAL = 10.0  # ... and this many inertial times d sqrt(rho/P) (rearrangements)
UNB_PROGRESS = 0.1     # progress: a new minimum this fraction below the best so far


class DEMError(GranporeError, RuntimeError):
    """The DEM compaction failed; the message says what was reached and what to change.

    Attributes (None where unknown): phase, the controller phase it failed in ('compress',
    'settle', 'friction', 'lock', 'equilibrium', 'auto_pressure', ...); step, the steps run.
    """

    def __init__(self, message: str, *, phase: str | None = None, step: int | None = None):
        super().__init__(message)
        self.phase = phase
        self.step = step


class TargetUnreachable(DEMError):
    """The target porosity cannot be reached with the scene's pressure and friction.

    Attributes (None where unknown): reason, one of 'loose_at_zero_friction' (above target
    at friction 0), 'dense_at_initial_friction' (below target before any friction change),
    'too_stiff' (auto_pressure would need more than AUTO_MAX_PRESSURE_RATIO x E),
    'auto_pressure_diverged'; porosity_reached, porosity_target; pressure [Pa] at the end;
    friction_deg, the friction then; suggested_pressure [Pa], the elastic estimate of the
    pressure that would reach the target (loose_at_zero_friction only).
    """

    def __init__(self, message: str, *, reason: str | None = None,
                 porosity_reached: float | None = None, porosity_target: float | None = None,
                 pressure: float | None = None, friction_deg: float | None = None,
                 suggested_pressure: float | None = None, phase: str | None = None,
                 step: int | None = None):
        super().__init__(message, phase=phase, step=step)
        self.reason = reason
        self.porosity_reached = porosity_reached
        self.porosity_target = porosity_target
        self.pressure = pressure
        self.friction_deg = friction_deg
        self.suggested_pressure = suggested_pressure


# ----------------------------------------------------------------- settings
@dataclass
class DEMSettings:
    """Everything the driver needs, derived from a scene (SI units)."""

    n: int
    radii: np.ndarray
    density: float              # simulated particle density [kg/m^3] (scaled)
    density_material: float     # unscaled particle density [kg/m^3]
    density_scaling: float
    youngs_modulus: float
    poisson_ratio: float
    restitution: float
    friction0: float            # initial friction coefficient mu0
    rolling_friction: float
    boundary: str               # "periodic" or "walls"
    pressure: float             # target confining pressure [Pa]
    porosity_target: float
    porosity_definition: str
    porosity_tolerance: float
    pressure_tolerance: float
    unbalanced_force: float
    friction_factor: float
    auto_pressure: bool
    max_steps: int
    initial_solid_fraction: float
    seed: int
    timestep_factor: float
    rayleigh_time: float = 0.0
    damping_timestep_factor: float = 1.0
    timestep: float = 0.0
    skin: float = 0.0
    overlap_ratio_estimate: float = 0.0    # delta / r at the target pressure (Hertz estimate)
    contact_period: float = 0.0             # at that overlap, mean sphere [s]
    rate_gas: float = 0.0                   # [1/s]
    rate_settle: float = 0.0                # [1/s]
    gain_settle: float = 0.0                # [1/s]
    rolling: str = ""                       # the LAMMPS 'rolling ...' words
    overlap_ratio_max_estimate: float = 0.0  # largest delta / R* expected at the pressure
    contact_period_min: float = 0.0         # of the stiffest expected contact [s]
    timestep_contact_ratio: float = 0.0     # timestep / contact_period_min
    timestep_capped: bool = False           # the contact-period cap set the time step
    extra: dict[str, Any] = field(default_factory=dict)

    def report(self) -> dict[str, Any]:
        """The settings as a JSON-able dict (radii and extra left out)."""
        d = asdict(self)
        d.pop("radii")
        d.pop("extra")
        return d


def damping_ratio(restitution: float) -> float:
    """Damping ratio z of a linear oscillator with coefficient of restitution e."""
    le = math.log(restitution)
    return -le / math.sqrt(math.pi**2 + le**2)


def tangential_damping_ratio(restitution: float, nu: float) -> float:
    """Damping ratio of the tangential contact mode with rotations (equal spheres).

    Same damping coefficient as the normal mode (LAMMPS x_gammat = 1), stiffness ratio
    k_t/k_n = 2 (1 - nu)/(2 - nu) (Mindlin/Hertz), inverse effective mass 7/m instead of 2/m
    (translation + rotation of two solid spheres): z_t = z_n sqrt(3.5 k_n / k_t).
    """
    kt_kn = 2.0 * (1.0 - nu) / (2.0 - nu)
    return damping_ratio(restitution) * math.sqrt(3.5 / kt_kn)


def rayleigh_time(radius: float, density: float, youngs_modulus: float, nu: float) -> float:
    """Rayleigh time pi r sqrt(rho/G) / (0.1631 nu + 0.8766) [s]."""
    g = youngs_modulus / (2.0 * (1.0 + nu))
    return math.pi * radius * math.sqrt(density / g) / (0.1631 * nu + 0.8766)


def contact_period(r1: float, r2: float, density: float, youngs_modulus: float, nu: float,
                   overlap_ratio: float) -> float:
    """Period 2 pi sqrt(m*/k) [s] of a Hertz contact between spheres r1, r2 at the overlap
    delta = overlap_ratio x R* (R* = r1 r2 / (r1 + r2), m* = m1 m2 / (m1 + m2)), with the
    tangent stiffness k = dF/d delta = 2 E* sqrt(R* delta), E* = E / (2 (1 - nu^2))."""
    e_star = youngs_modulus / (2.0 * (1.0 - nu**2))
    rs = r1 * r2 / (r1 + r2)
    k = 2.0 * e_star * rs * math.sqrt(max(overlap_ratio, 1e-12))
    m1, m2 = (density * 4.0 / 3.0 * math.pi * x**3 for x in (r1, r2))
    return 2.0 * math.pi * math.sqrt(m1 * m2 / (m1 + m2) / k)


def hertz_overlap_ratio(pressure: float, youngs_modulus: float, nu: float,
                        z: float = 6.0, solid_fraction: float = 0.6) -> float:
    """Estimated overlap delta/r of equal spheres under isotropic pressure P.

    P = Z phi <F> / (pi d^2) (Love-Weber) and F = 4/3 E* sqrt(r/2) delta^1.5 give
    delta/r = (3 pi sqrt(2) P / (Z phi E*))^(2/3).
    """
    e_star = youngs_modulus / (2.0 * (1.0 - nu**2))
    return (3.0 * math.pi * math.sqrt(2.0) * pressure / (z * solid_fraction * e_star)) ** (2 / 3)


def derive_settings(scene, radii: np.ndarray) -> DEMSettings:
    """DEM settings for a scene and its (swollen) radii."""
    m, p = scene.material, scene.packing
    s = float(p["density_scaling"])
    rho_mat = float(scene.particle_density())
    st = DEMSettings(
        n=int(radii.shape[0]), radii=np.ascontiguousarray(radii, float),
        density=rho_mat * s, density_material=rho_mat, density_scaling=s,
        youngs_modulus=float(m["youngs_modulus"]), poisson_ratio=float(m["poisson_ratio"]),
        restitution=float(m["restitution"]),
        friction0=math.tan(math.radians(float(m["friction_deg"]))),
        rolling_friction=float(m["rolling_friction"]), boundary=p["boundary"],
        pressure=float(p["pressure"]), porosity_target=float(p["porosity"]),
        porosity_definition=p["porosity_definition"],
        porosity_tolerance=float(p["porosity_tolerance"]),
        pressure_tolerance=float(p["pressure_tolerance"]),
        unbalanced_force=float(p["unbalanced_force"]),
        friction_factor=float(p["friction_factor"]), auto_pressure=bool(p["auto_pressure"]),
        max_steps=int(p["max_steps"]), initial_solid_fraction=float(p["initial_solid_fraction"]),
        seed=int(scene.seed), timestep_factor=float(p["timestep_factor"]))
    check_periodic_box(st)
    update_rates(st)
    return st


def check_periodic_box(settings: DEMSettings) -> None:
    """A periodic box must stay wider than 2 (r_1 + r_2), r_1, r_2 the two largest radii:
    else a sphere can touch two images of another, which LAMMPS handles but the minimum-image
    contacts, stresses and pore network downstream do not. The final side is estimated from
    the target porosity, (sum V_sphere / (1 - phi))^(1/3). Raises DEMError naming
    packing.n_particles (a few huge spheres in a small sample)."""
    if settings.boundary != "periodic":
        return
    r = np.sort(settings.radii)[::-1]
    need = 2.0 * (r[0] + r[1])
    vs = 4.0 / 3.0 * math.pi * float(np.sum(r**3))
    side = (vs / (1.0 - settings.porosity_target)) ** (1.0 / 3.0)
    if side <= need:
        n_min = math.ceil(settings.n * (need / side) ** 3 * 1.2)
        raise DEMError(
            f"packing.n_particles = {settings.n}: the periodic box would end at side {side:.3g} m "
            f"(porosity {settings.porosity_target}), not wider than the sum of the two largest "
            f"diameters, 2 (r1 + r2) = {need:.3g} m: a sphere would touch two images of "
            f"another; raise packing.n_particles (to ~{n_min} or more for this size "
            "distribution) or use packing.boundary = 'walls'")


def update_rates(settings: DEMSettings) -> None:
    """(Re)compute time step, skin and controller rates (after a pressure change)."""
    r = settings.radii
    e, nu, rho = settings.youngs_modulus, settings.poisson_ratio, settings.density
    settings.rayleigh_time = rayleigh_time(float(r.min()), rho, e, nu)
    zt = tangential_damping_ratio(settings.restitution, nu)
    g = math.sqrt(1.0 + zt * zt) - zt
    settings.damping_timestep_factor = g
    # the stiffest expected contact: two of the smallest spheres at the largest overlap
    settings.overlap_ratio_max_estimate = OVERLAP_MAX_COEFF * (
        settings.pressure / (e / (2.0 * (1.0 - nu**2)))) ** (2.0 / 3.0)
    settings.contact_period_min = contact_period(float(r.min()), float(r.min()), rho, e, nu,
                                                 settings.overlap_ratio_max_estimate)
    dt_rayleigh = settings.timestep_factor * settings.rayleigh_time * g
    dt_contact = DT_CONTACT * g * settings.contact_period_min
    settings.timestep_capped = dt_contact < dt_rayleigh
    settings.timestep = min(dt_rayleigh, dt_contact)
    settings.timestep_contact_ratio = settings.timestep / settings.contact_period_min
    r_mean = float(r.mean())
    d_mean = 2.0 * r_mean
    settings.skin = SKIN_FACTOR * r_mean
    settings.overlap_ratio_estimate = hertz_overlap_ratio(settings.pressure, e, nu)
    # contact period of a mean sphere on one contact at that overlap (tangent stiffness)
    e_star = e / (2.0 * (1.0 - nu**2))
    delta = settings.overlap_ratio_estimate * r_mean
    k_n = 2.0 * e_star * math.sqrt(0.5 * r_mean * delta)
    mass = rho * 4.0 / 3.0 * math.pi * r_mean**3
    settings.contact_period = 2.0 * math.pi * math.sqrt(0.5 * mass / k_n)
    # physical rates from the unscaled density (density scaling makes them cheaper), capped
    # at I_MAX_SIM in the simulated dynamics (a hotter cloud would hold the pressure as a gas)
    t_inertial = d_mean * math.sqrt(settings.density_material / settings.pressure)
    t_sim = d_mean * math.sqrt(settings.density / settings.pressure)
    settings.rate_gas = min(I_GAS / t_inertial, I_MAX_SIM / t_sim, U_GAS / settings.timestep)
    settings.rate_settle = min(I_SETTLE / t_inertial, I_MAX_SIM / t_sim)
    # proportional gain: an affine strain step changes ln P by 3/(delta/r) x strain (Hertz);
    # the relative pressure error shrinks by C_GAIN per step in the affine response
    dlnp = 3.0 / settings.overlap_ratio_estimate
    settings.gain_settle = C_GAIN / (settings.timestep * dlnp)
    if settings.rolling_friction > 0:
        # rolling spring: the normal tangent stiffness at the estimated overlap [N/m],
        # no rolling viscosity (the Cundall damping covers torques)
        settings.rolling = f"rolling sds {k_n:.10g} 0.0 {settings.rolling_friction:.10g}"
    else:
        settings.rolling = ""


# ----------------------------------------------------------------- the simulation interface
@dataclass
class DEMState:
    """What the control loop reads after a run (step = steps done in this compaction)."""

    step: int
    porosity_nominal: float
    pressure: float                 # confining pressure: virial (periodic), walls (walls)
    coordination: float
    unbalanced: float
    kinetic_energy: float
    volume: float
    pressure_virial: float = float("nan")   # contact virial (= pressure when periodic)
    halted: bool = False
    coordination_bearing: float = float("nan")  # mean Z of spheres with >= 2 contacts
    bearing_fraction: float = float("nan")      # share of spheres with >= 2 contacts
    bearing_volume_fraction: float = float("nan")   # their share of the solid volume

    def load_bearing(self) -> bool:
        """A contact network carries the load: enough non-rattlers, well connected. (The mean
        Z over all spheres is not enough: wide size distributions at low pressure leave half
        the spheres as rattlers while the rest carry the load with Z ~ 4.) 'Enough' is a share
        of the solid volume, not of the number: 17 huge spheres among 2000 tiny ones carry the
        load with Z ~ 34 each while 87 % of the tiny ones are rattlers (an equilibrium with
        unbalanced force 1e-5 that a number share of 0.14 never accepted)."""
        if self.coordination_bearing != self.coordination_bearing:  # NaN: not measured
            return self.coordination >= Z_SOLID
        share = (self.bearing_volume_fraction
                 if self.bearing_volume_fraction == self.bearing_volume_fraction
                 else self.bearing_fraction)
        return self.coordination_bearing >= Z_BEARING and share >= BEARING_FRACTION


class Simulation(Protocol):
    """What the controller needs from a simulation (implemented by
    `lammps_driver.LammpsSimulation`; the tests use a fake)."""

    def set_friction(self, mu: float) -> None:
        """Set the sliding friction coefficient mu of every contact (history kept)."""

    def set_control(self, pressure: float, gain: float, maxrate: float) -> None:
        """Isotropic pressure control: target [Pa], proportional gain [1/s], largest strain
        rate [1/s]; resets the integral offset to 0."""

    def set_pressure_offset(self, c: float) -> None:
        """Integral term: the control aims at pressure x (1 + c)."""

    def run(self, nsteps: int, halt: tuple | None = None) -> DEMState:
        """Run nsteps steps, or fewer when the halt condition holds at a check (every
        HALT_EVERY steps; then DEMState.halted): ('gas', phi, p) porosity < phi or pressure
        > p; ('pressure', p) pressure > p; ('porosity', phi, p_target, b) the porosity
        corrected to p_target, 1 - (1 - phi_now)(p_target/P)^b, below phi."""

    def void_porosity(self) -> float:
        """True void fraction of the current packing."""

    def mean_overlap_ratio(self) -> float:
        """Mean delta / ((r_i + r_j) / 2) over the current contacts (nan without)."""

    def contact_period_min(self) -> float:
        """Shortest Hertz contact period [s] over the current contacts (nan without)."""

    def quench(self) -> None:
        """Set all (angular) velocities to zero."""

    def checkpoint(self, name: str) -> None:
        """Save the full state (contact history included) under `name`."""

    def restore(self, name: str) -> None:
        """Go back to the state saved under `name`."""


# ----------------------------------------------------------------- the control loop
@dataclass
class CompactionController:
    """The protocol state machine (one instance per compaction): compress, friction stages,
    restores, pressure changes, final equilibrium, on a `Simulation`."""

    sim: Simulation
    settings: DEMSettings
    progress: Callable[[dict], None] | None = None
    steps: int = 0
    mu: float = 0.0
    phase: str = "compress"
    history: list[dict[str, Any]] = field(default_factory=list)
    last: DEMState | None = None
    t0: float = field(default_factory=time.perf_counter)
    void_offset: float = 0.0     # void - nominal porosity at the last exact evaluation
    elastic_b: float = 0.0       # d ln(1 - phi) / d ln P at fixed structure (measured)
    integral_on: bool = False    # PI controller: integral term active
    integral: float = 0.0        # its value (fraction of the target pressure)
    pressure_adjusted: bool = False   # auto_pressure changed the pressure

    # ------------------------------------------------------------ helpers
    def deg(self, mu: float | None = None) -> float:
        """Friction angle [deg] of mu (default: the current friction)."""
        return math.degrees(math.atan(self.mu if mu is None else mu))

    def porosity_of(self, s: DEMState) -> float:
        """Porosity in the scene's definition (void: nominal + last measured offset)."""
        if self.settings.porosity_definition == "nominal":
            return s.porosity_nominal
        return s.porosity_nominal + self.void_offset

    def exact_porosity(self, s: DEMState) -> float:
        """Porosity in the scene's definition, void fraction computed from the positions."""
        if self.settings.porosity_definition == "nominal":
            return s.porosity_nominal
        v = self.sim.void_porosity()
        self.void_offset = v - s.porosity_nominal
        return v

    def _run(self, n: int, halt: tuple | None = None) -> DEMState:
        if self.steps + n > self.settings.max_steps:
            n = self.settings.max_steps - self.steps
            if n <= 0:
                raise DEMError(self._budget_message(), phase=self.phase, step=self.steps)
        s = self.sim.run(n, halt)
        self.steps = s.step
        self.last = s
        if not (math.isfinite(s.pressure) and math.isfinite(s.porosity_nominal)
                and math.isfinite(s.unbalanced)):
            raise DEMError(
                f"non-finite state at step {s.step} (pressure {s.pressure}, porosity "
                f"{s.porosity_nominal}): the time step {self.settings.timestep:.3g} s is too large "
                f"for E = {self.settings.youngs_modulus:.3g} Pa and density "
                f"{self.settings.density:.3g} "
                "kg/m^3; lower packing.timestep_factor", phase=self.phase, step=s.step)
        if self.progress is not None:
            self.progress({"phase": self.phase, "step": s.step,
                           "porosity": self.porosity_of(s), "pressure": s.pressure,
                           "friction_deg": self.deg(), "unbalanced": s.unbalanced})
        if self.integral_on:
            err = s.pressure / self.settings.pressure - 1.0
            self.integral = min(max(self.integral - K_INTEGRAL * err, -C_INTEGRAL_MAX),
                                C_INTEGRAL_MAX)
            self.sim.set_pressure_offset(self.integral)
        return s

    def _budget_message(self) -> str:
        s = self.last
        what = (f"porosity {self.porosity_of(s):.4f}, pressure {s.pressure:.4g} Pa, unbalanced "
                f"force {s.unbalanced:.3g}, friction {self.deg():.3g} deg" if s else "nothing")
        return (f"DEM step budget packing.max_steps = {self.settings.max_steps} used up in phase "
                f"'{self.phase}' ({what}); raise packing.max_steps (stiff particles need "
                "~sqrt(E/P) times more steps), or, if the unbalanced force does not fall, "
                "lower packing.timestep_factor "
                f"(now {self.settings.timestep_factor}: the time step "
                f"is {self.settings.timestep_contact_ratio:.3g} x the stiffest contact period)")

    def settled(self, s: DEMState, strict: bool) -> bool:
        """Pressure on target and forces balanced, in a load-bearing packing (a hot gas of
        colliding spheres can show the target pressure too: it has Z ~ 0)."""
        f = 1.0 if strict else SETTLE_FACTOR
        st = self.settings
        return (abs(s.pressure / st.pressure - 1.0) < f * st.pressure_tolerance
                and s.unbalanced < f * self.settings.unbalanced_force
                and s.load_bearing())

    def settle(self, strict: bool, halt: tuple | None = None, stall: bool = False) -> DEMState:
        """Run check intervals until settled (strict or loose criterion).

        Returns early when the halt condition fires, or (stall=True) when the pressure is on
        target and the porosity has changed by less than STALL_FRACTION x tolerance over the
        last STALL_CHECKS intervals (slow creep: not worth waiting for at this friction).
        """
        noisy = 0
        trace: list[float] = []
        best, since = math.inf, 0
        window = self.unbalanced_stall_checks()
        while True:
            s = self._run(CHECK_STEPS, halt)
            if s.halted or self.settled(s, strict):
                return s
            trace.append(self.porosity_of(s))
            if s.unbalanced < (1.0 - UNB_PROGRESS) * best:
                best, since = s.unbalanced, 0
            else:
                since += 1
            at_rest = (len(trace) > STALL_CHECKS and s.load_bearing()
                       and abs(trace[-1] - trace[-1 - STALL_CHECKS])
                       < STALL_FRACTION * self.settings.porosity_tolerance
                       and abs(s.pressure / self.settings.pressure - 1.0)
                       < SETTLE_FACTOR * self.settings.pressure_tolerance)
            if stall and at_rest:
                return s
            # pressure and porosity on target, the unbalanced force stuck: the integration
            # noise of a too large time step (checked on the actual contacts) or a slow creep
            if at_rest and since >= window:
                tc = self.sim.contact_period_min()
                limit = DT_CONTACT * self.settings.damping_timestep_factor
                if tc == tc and self.settings.timestep / tc > limit:
                    raise DEMError(self._stalled_message(s, best, since, tc), phase=self.phase,
                                   step=self.steps)
                # the time step is small against every contact: a slow creep, keep going
                since, window = 0, 2 * window
            # boiling: spheres at rest whose forces never balance (unstable integration)
            if s.unbalanced > 0.2 and s.kinetic_energy < 1e-12 * self._elastic_scale(s):
                noisy += 1
                if noisy > 20:
                    raise DEMError(
                        f"the forces do not balance (unbalanced {s.unbalanced:.3g}) although "
                        "the spheres barely move: the integration is unstable at time step "
                        f"{self.settings.timestep:.3g} s; lower packing.timestep_factor or raise "
                        "material.restitution", phase=self.phase, step=self.steps)
            else:
                noisy = 0

    def unbalanced_stall_checks(self) -> int:
        """Checks without progress of the unbalanced force that mean a stall: at least
        UNB_STALL_CHECKS, UNB_STALL_CYCLES periods of the slowest elastic mode of the packing
        (~ N^(1/3) contact periods of a mean sphere) and UNB_STALL_INERTIAL inertial times
        d sqrt(rho/P) (the time scale of rearrangements: sqrt(E/P) steps, long for stiff
        particles at low pressure)."""
        st = self.settings
        cycle = st.n ** (1.0 / 3.0) * st.contact_period / st.timestep
        t_inertial = 2.0 * float(st.radii.mean()) * math.sqrt(st.density / st.pressure)
        steps = max(UNB_STALL_CYCLES * cycle, UNB_STALL_INERTIAL * t_inertial / st.timestep)
        return max(UNB_STALL_CHECKS, math.ceil(steps / CHECK_STEPS))

    def _stalled_message(self, s: DEMState, best: float, since: int, tc: float) -> str:
        st = self.settings
        g = st.damping_timestep_factor
        factor = DT_CONTACT * tc / st.rayleigh_time     # dt = DT_CONTACT g tc
        return (
            f"the forces do not balance: unbalanced force {s.unbalanced:.3g} (best "
            f"{best:.3g}, criterion {st.unbalanced_force}) without progress over "
            f"{since * CHECK_STEPS} steps while the pressure ({s.pressure:.4g} Pa) and the "
            f"porosity ({self.porosity_of(s):.4f}) are at rest, in phase '{self.phase}': the "
            f"time step {st.timestep:.3g} s is {st.timestep / tc:.3g} x the period of the "
            f"stiffest contact ({tc:.3g} s; expected {st.contact_period_min:.3g} s, stable "
            f"up to {DT_CONTACT * g:.3g} x) and {st.timestep / st.rayleigh_time:.3g} x the "
            "Rayleigh time: too large for a quiet equilibrium; lower "
            f"packing.timestep_factor (now {st.timestep_factor}; below ~{factor:.2g})")

    def _fields(self, s: DEMState, phi: float) -> dict[str, Any]:
        """The structured fields of a TargetUnreachable raised now."""
        return {"porosity_reached": phi, "porosity_target": self.settings.porosity_target,
                "pressure": s.pressure, "friction_deg": self.deg(), "phase": self.phase,
                "step": self.steps}

    def _elastic_scale(self, s: DEMState) -> float:
        return abs(s.pressure) * s.volume * self.settings.overlap_ratio_estimate

    def record(self, s: DEMState, kind: str, porosity: float,
               sliding_mu: float | None = None) -> None:
        """Append a stage record to the history (the run report's 'stages') and log it."""
        self.history.append({
            "phase": kind, "step": s.step, "friction_deg": self.deg(),
            "friction_sliding_deg": self.deg(self.mu if sliding_mu is None else sliding_mu),
            "porosity": porosity, "porosity_nominal": s.porosity_nominal,
            "pressure": s.pressure, "pressure_target": self.settings.pressure,
            "coordination_number": s.coordination, "unbalanced_force": s.unbalanced,
        })
        log.info("%s: step %d friction %.3g deg porosity %.4f P %.4g Pa Z %.2f unbalanced %.3g",
                 kind, s.step, self.deg(), porosity, s.pressure, s.coordination, s.unbalanced)

    def _update_elastic(self) -> None:
        """b of (1 - phi) ~ P^b at fixed structure: affine Hertz gives b = mean delta / r."""
        b = self.sim.mean_overlap_ratio()
        if math.isfinite(b) and b > 0:
            self.elastic_b = b

    def stop_condition(self, phi_stop: float) -> tuple:
        """fix halt condition: the porosity, corrected to the target pressure, below phi_stop.

        At fixed structure the solid fraction grows like P^b, so the porosity the packing will
        have at the target pressure is 1 - (1 - phi)(P_target/P)^b; stopping on it (rather
        than on phi) makes the lock land on the target although the pressure sags while the
        spheres slide.
        """
        off = self.void_offset if self.settings.porosity_definition == "void" else 0.0
        b = self.elastic_b or self.settings.overlap_ratio_estimate
        return ("porosity", phi_stop - off, self.settings.pressure, b)

    # ------------------------------------------------------------ phases
    def compress(self) -> DEMState:
        """Loose cloud -> load-bearing packing at the target pressure, friction mu0."""
        st = self.settings
        self.mu = st.friction0
        self.sim.set_friction(self.mu)
        # A: fast, always compressing (target far above), until nearly dense or loaded
        self.phase = "compress"
        self.sim.set_control(st.pressure, st.rate_gas, st.rate_gas)
        self.sim.set_pressure_offset(1e6)
        halt = ("gas", PHI_GAS_END, F_JAM * st.pressure)
        s = self._run(CHECK_STEPS * 5, halt)
        while not s.halted:
            s = self._run(CHECK_STEPS * 5, halt)
        log.info("compress: step %d, porosity %.4f, P %.4g Pa, Z %.2f", s.step,
                 s.porosity_nominal, s.pressure, s.coordination)
        # B: at the settling inertial number until the pressure nears the target
        self.phase = "approach"
        self.sim.set_control(st.pressure, 10.0 * st.rate_settle, st.rate_settle)
        while s.pressure < F_APPROACH * st.pressure or not s.load_bearing():
            if s.pressure < F_APPROACH * st.pressure:
                s = self._run(CHECK_STEPS * 5, ("pressure", F_APPROACH * st.pressure))
            else:   # pressure there but no network yet (colliding spheres): keep going
                s = self._run(CHECK_STEPS)
        log.info("approach: step %d, porosity %.4f, P %.4g Pa, Z %.2f", s.step,
                 s.porosity_nominal, s.pressure, s.coordination)
        # C: PI pressure control at the stable gain
        self.phase = "settle"
        self.sim.set_control(st.pressure, st.gain_settle, st.rate_settle)
        self.integral_on, self.integral = True, 0.0
        s = self.settle(strict=False, stall=True)
        self.record(s, "settle", self.exact_porosity(s))
        self._update_elastic()
        return s

    def reach_target(self, s: DEMState) -> DEMState:
        """Friction stages (and the pressure, with auto_pressure) until the packing is in
        strict equilibrium with its porosity within tolerance.

        Before each stage the state is saved; a stage that ends below target - tolerance
        (the lock came too late) is undone and redone with a gentler friction step and an
        earlier stop.
        """
        st = self.settings
        tol, target = st.porosity_tolerance, st.porosity_target
        shift, factor = STOP_SHIFT, st.friction_factor
        level = self.mu                     # the lowest friction the packing has slid at
        saved: dict[str, Any] | None = None
        overshoots = 0
        for _ in range(MAX_ITERATIONS):
            phi = self.history[-1]["porosity"]
            if phi < target - tol and level == 0.0 and self.pressure_adjusted:
                s = self.raise_pressure(s, phi)     # frictionless: the pressure goes back
                continue
            if phi < target - tol:
                if saved is None and not self.settled(s, strict=False):
                    # stopped as 'at rest' with unbalanced forces: make sure it is an
                    # equilibrium (an unstable integration compacts a packing at any friction)
                    s = self.settle(strict=False)
                    self.record(s, "settle", self.exact_porosity(s))
                    continue
                if saved is None:
                    raise TargetUnreachable(
                        f"porosity {phi:.4f} already at the initial friction "
                        f"{self.deg(st.friction0):.3g} deg and {st.pressure:.4g} Pa, below the "
                        f"target {target}: lower packing.pressure, or raise "
                        "material.friction_deg or material.rolling_friction (targets above "
                        "~0.42 need rolling resistance, or walls: packing.boundary = 'walls')",
                        reason="dense_at_initial_friction", **self._fields(s, phi))
                overshoots += 1
                if overshoots > MAX_OVERSHOOTS:
                    raise DEMError(
                        f"porosity {phi:.4f} overshoots the target {target} +- {tol} below "
                        f"friction {self.deg(saved['level']):.3g} deg however small the "
                        "friction step; raise packing.porosity_tolerance",
                        phase=self.phase, step=self.steps)
                log.info("overshoot to %.4f: back to friction %.3g deg, smaller step", phi,
                         self.deg(saved["level"]))
                shift = min(0.9, shift + 0.5 * (1.0 - shift))
                factor = math.sqrt(factor)
                s, level = self._undo_stage(saved)
                continue
            if phi > target + tol:
                if level == 0.0:
                    if not st.auto_pressure:
                        raise TargetUnreachable(
                            f"porosity {phi:.4f} reached with friction 0 at {st.pressure:.4g} "
                            f"Pa; target {target} needs a higher packing.pressure (try "
                            f"{_guess_pressure(self)}) or packing.auto_pressure = true",
                            reason="loose_at_zero_friction",
                            suggested_pressure=_suggested_pressure(self),
                            **self._fields(s, phi))
                    s = self.raise_pressure(s, phi)
                    continue
                self.sim.checkpoint("stage")
                saved = {"mu": self.mu, "level": level, "integral": self.integral,
                         "integral_on": self.integral_on, "record": self.history[-1],
                         "state": s}
                level = next_friction(level, factor)
                s, phi = self._stage(level, target + shift * tol)
                continue
            s = self.final(s)
            if abs(self.history[-1]["porosity"] - target) <= tol:
                return s
        raise DEMError(f"no equilibrium at the target porosity {target} +- {tol} after "
                       f"{MAX_ITERATIONS} stages (last {self.history[-1]['porosity']:.4f}); "
                       "raise packing.porosity_tolerance", phase=self.phase, step=self.steps)

    def _undo_stage(self, saved: dict[str, Any]) -> tuple[DEMState, float]:
        """Go back to the state saved before the last stage (simulation restored, friction
        and integral term as they were, a 'restore' record); returns (state, level)."""
        self.sim.restore("stage")
        self.mu = saved["mu"]
        self.integral_on, self.integral = saved["integral_on"], saved["integral"]
        self.sim.set_friction(self.mu)
        self.sim.set_pressure_offset(self.integral if self.integral_on else 0.0)
        self.history.append(dict(saved["record"], phase="restore", step=self.steps))
        return saved["state"], saved["level"]

    def _stage(self, mu: float, phi_stop: float) -> tuple[DEMState, float]:
        """One friction level. Lock (friction back to mu0, velocities zeroed) when the
        porosity corrected to the target pressure falls below phi_stop, or when the stage
        ends inside the tolerance band (a settled-looking packing still creeps at low
        friction)."""
        self.phase = "friction"
        self.mu = mu
        self.sim.set_friction(mu)
        # at friction 0 wait for the packing to settle: it is the last chance to reach the target
        s = self.settle(strict=False, halt=self.stop_condition(phi_stop), stall=mu > 0.0)
        st = self.settings
        if s.halted or self.porosity_of(s) <= st.porosity_target + st.porosity_tolerance:
            self.phase = "lock"
            self.mu = self.settings.friction0
            self.sim.set_friction(self.mu)
            self.sim.quench()
            self._integral_off() if LOCK_INTEGRAL_OFF else None
            s = self.settle(strict=False)
        phi = self.exact_porosity(s)
        self.record(s, self.phase, phi, sliding_mu=mu)
        self._update_elastic()
        return s, phi

    def raise_pressure(self, s: DEMState, phi: float) -> DEMState:
        """Friction 0 and still too loose: raise the pressure (secant in log P)."""
        st = self.settings
        tol, target = st.porosity_tolerance, st.porosity_target
        pts: list[tuple[float, float]] = [(math.log(st.pressure), phi)]
        while abs(phi - target) > tol:
            (l2, p2) = pts[-1]
            if len(pts) >= 2 and pts[-1][1] != pts[-2][1]:
                (l1, p1) = pts[-2]
                lnew = l2 + (target - p2) * (l2 - l1) / (p2 - p1)
            else:   # first step: the elastic estimate d ln(1 - phi) = b d ln P
                b = self.elastic_b or st.overlap_ratio_estimate
                lnew = l2 + math.log((1 - target) / (1 - p2)) / max(b, 1e-6)
            lnew = min(max(lnew, l2 - math.log(AUTO_MAX_FACTOR)), l2 + math.log(AUTO_MAX_FACTOR))
            pnew = math.exp(lnew)
            if pnew > AUTO_MAX_PRESSURE_RATIO * st.youngs_modulus:
                raise TargetUnreachable(
                    f"porosity {phi:.4f} at friction 0 and pressure {st.pressure:.4g} Pa; "
                    f"target {target} would need more than {AUTO_MAX_PRESSURE_RATIO} x E: the "
                    "particles are too stiff for this target; lower material.youngs_modulus "
                    "or raise packing.porosity", reason="too_stiff", **self._fields(s, phi))
            if len(pts) > AUTO_MAX_STEPS:
                raise TargetUnreachable(
                    f"auto_pressure did not converge: porosity {phi:.4f} at {st.pressure:.4g}"
                    f" Pa (target {target} +- {tol}); set packing.pressure by hand",
                    reason="auto_pressure_diverged", **self._fields(s, phi))
            log.info("auto_pressure: %.4g Pa -> %.4g Pa (porosity %.4f)", st.pressure, pnew, phi)
            st.pressure = pnew
            update_rates(st)
            self.phase = "auto_pressure"
            self.pressure_adjusted = True
            self.sim.set_control(st.pressure, st.gain_settle, st.rate_settle)
            self.integral_on, self.integral = True, 0.0
            s = self.settle(strict=False)
            phi = self.exact_porosity(s)
            self.record(s, "auto_pressure", phi)
            self._update_elastic()
            pts.append((math.log(pnew), phi))
        return s

    def _integral_off(self) -> None:
        """Periodic box: the controller's pressure is the confining pressure, drop the
        integral term. Walls: the confining pressure is the wall pressure, which differs from
        the contact virial the controller sees by the wall contacts: keep it."""
        if self.settings.boundary == "walls":
            return
        self.integral_on, self.integral = False, 0.0
        self.sim.set_pressure_offset(0.0)

    def final(self, s: DEMState) -> DEMState:
        """Settle to the strict equilibrium (pressure and unbalanced force criteria)."""
        self.phase = "equilibrium"
        self._integral_off()
        if not self.settled(s, strict=True):
            s = self.settle(strict=True)
        phi = self.exact_porosity(s)
        self.record(s, "equilibrium", phi)
        return s


def next_friction(mu: float, factor: float) -> float:
    """The friction schedule (Chareyre et al. 2002): the next sliding friction coefficient
    after mu is mu x factor, or 0 once that falls below MU_ZERO."""
    return mu * factor if mu * factor >= MU_ZERO else 0.0


def friction_schedule(mu0: float, factor: float) -> list[float]:
    """The friction levels the controller steps through from mu0 while no stage overshoots:
    next_friction applied until 0 (mu0 f, mu0 f^2, ..., 0). An overshoot restarts the
    schedule from the restored level with sqrt(factor); lammps_inputs/granpore_pack.in
    replays this list (written by lammps_driver.write_variables)."""
    levels, mu = [], mu0
    while mu > 0.0:
        mu = next_friction(mu, factor)
        levels.append(mu)
    return levels


def run_protocol(sim: Simulation, settings: DEMSettings,
                 progress: Callable[[dict], None] | None = None) -> tuple[DEMState, dict[str, Any]]:
    """Run the whole compaction; returns the final state and the run report."""
    loop = CompactionController(sim, settings, progress)
    p0 = settings.pressure
    s = loop.compress()
    s = loop.reach_target(s)
    rep = {
        "steps": loop.steps, "converged": True,
        "friction_final_deg": loop.deg(),
        "friction_sliding_deg": min(h["friction_sliding_deg"] for h in loop.history),
        "pressure_initial": p0, "pressure_target": settings.pressure,
        "stages": loop.history,
        "wall_time_protocol_s": time.perf_counter() - loop.t0,
    }
    return s, rep


def _suggested_pressure(loop: CompactionController) -> float | None:
    """Pressure [Pa] that would bring the porosity to the target at friction 0, from the
    elastic scaling (1 - phi) ~ P^b measured on the last stage (b ~ mean overlap / radius);
    None where it exceeds AUTO_MAX_PRESSURE_RATIO x E (too stiff for the target)."""
    st = loop.settings
    phi = loop.history[-1]["porosity"]
    b = loop.elastic_b or st.overlap_ratio_estimate
    p = st.pressure * ((1 - st.porosity_target) / (1 - phi)) ** (1.0 / max(b, 1e-6))
    return p if p < AUTO_MAX_PRESSURE_RATIO * st.youngs_modulus else None


def _guess_pressure(loop: CompactionController) -> str:
    """`_suggested_pressure` as the words of the TargetUnreachable message."""
    st = loop.settings
    p = _suggested_pressure(loop)
    if p is None:
        return (f"more than {AUTO_MAX_PRESSURE_RATIO} x E = "
                f"{AUTO_MAX_PRESSURE_RATIO * st.youngs_modulus:.3g} Pa: too stiff for this "
                "target")
    return f"~{p:.3g} Pa"
