"""The DEM controller (granpore.packing.dem_protocol) on a fake simulation, in milliseconds.

`FakeSimulation` implements the `Simulation` protocol with just enough of a packing to drive
each of the controller's paths: a structural porosity that relaxes (exponentially in steps)
down towards a friction-dependent equilibrium and never dilates (friction lowering compacts,
raising it locks), an optional reversible elastic part -b ln(P/P_ref), a lag of the lock (the
packing keeps sliding by a fraction of its remaining way after a porosity halt), a pressure
that relaxes towards the controller's set point, and an unbalanced force that decays after
every friction change towards a floor, plus a part proportional to the
porosity still to slide. The tests assert the controller's decisions (which
error with which fields, what it restored, which friction it chose next), not the fake's
own numbers. The physics of the protocol is tested on LAMMPS in test_dem.py."""

import json
import math
import time

import numpy as np
import pytest

from granpore.packing import dem_protocol as dp
from granpore.packing.dem_protocol import (
    DEMError,
    DEMSettings,
    DEMState,
    TargetUnreachable,
    run_protocol,
    update_rates,
)
from granpore.packing.lammps_driver import error_from_dict, error_to_dict, write_variables

MU0 = math.tan(math.radians(50.0))
P_REF = 200.0


def settings(**kw) -> DEMSettings:
    base = dict(n=100, radii=np.full(100, 1e-4), density=1000.0, density_material=1000.0,
                density_scaling=1.0, youngs_modulus=1e5, poisson_ratio=0.5, restitution=0.9,
                friction0=MU0, rolling_friction=0.0, boundary="periodic", pressure=P_REF,
                porosity_target=0.40, porosity_definition="nominal",
                porosity_tolerance=0.005, pressure_tolerance=0.02, unbalanced_force=0.01,
                friction_factor=0.5, auto_pressure=False, max_steps=200_000,
                initial_solid_fraction=0.1, seed=1, timestep_factor=0.2)
    base.update(kw)
    st = DEMSettings(**base)
    update_rates(st)
    return st


def linear_in_friction(phi_frictionless: float, phi_initial: float):
    """Equilibrium structural porosity, linear in the friction coefficient."""
    return lambda mu: phi_frictionless + (phi_initial - phi_frictionless) * mu / MU0


class FakeSimulation:
    """A packing in a box reduced to porosity, pressure and unbalanced force."""

    def __init__(self, st, phi_eq, *, elastic_b=0.0, lock_lag=0.0, unbalanced_floor=0.0,
                 contact_period=None, tau_phi=2000.0, tau_p=300.0, tau_u=400.0):
        self.settings = st
        self.phi_eq, self.elastic_b, self.lock_lag = phi_eq, elastic_b, lock_lag
        self.unbalanced_floor = unbalanced_floor
        self.tc = contact_period
        self.tau_phi, self.tau_p, self.tau_u = tau_phi, tau_p, tau_u
        self.mu = st.friction0
        self.control_pressure, self.offset = st.pressure, 0.0
        self.state = {"step": 0, "phi": 0.9, "p": 0.0, "unb": 1.0, "drift": 0.0}
        self.saved: dict[str, dict] = {}
        self.frictions: list[float] = []     # every friction the controller set
        self.checkpoints = self.restores = self.quenches = self.tc_calls = 0

    # -- the fake physics
    def porosity(self) -> float:
        p = max(self.state["p"], 1e-3 * P_REF)
        return self.state["phi"] - self.elastic_b * math.log(p / P_REF)

    def _advance(self, n: int) -> None:
        s = self.state
        target = self.phi_eq(self.mu)
        if s["phi"] > target:
            s["phi"] = target + (s["phi"] - target) * math.exp(-n / self.tau_phi)
        drop = s["drift"] * (1.0 - math.exp(-n / 100.0))
        s["phi"] -= drop
        s["drift"] -= drop
        p_set = self.control_pressure * (1.0 + min(self.offset, 1.0))
        s["p"] = p_set + (s["p"] - p_set) * math.exp(-n / self.tau_p)
        f = self.unbalanced_floor
        s["unb"] = f + (s["unb"] - f) * math.exp(-n / self.tau_u)
        s["step"] += n

    def _halts(self, halt) -> bool:
        kind, *v = halt
        phi, p = self.porosity(), self.state["p"]
        if kind == "gas":
            return phi < v[0] or p > v[1]
        if kind == "pressure":
            return p > v[0]
        phi_stop, p_target, b = v
        return p > 0 and 1 - (1 - phi) * (p_target / p) ** b < phi_stop

    # -- the Simulation protocol
    def set_friction(self, mu: float) -> None:
        self.frictions.append(mu)
        self.mu = mu
        self.state["unb"] = max(self.state["unb"], 0.5)

    def set_control(self, pressure: float, gain: float, maxrate: float) -> None:
        self.control_pressure, self.offset = pressure, 0.0

    def set_pressure_offset(self, c: float) -> None:
        self.offset = c

    def run(self, nsteps: int, halt: tuple | None = None) -> DEMState:
        halted = False
        done = 0
        while done < nsteps:
            k = min(dp.HALT_EVERY, nsteps - done)
            self._advance(k)
            done += k
            if halt is not None and done < nsteps and self._halts(halt):
                halted = True                  # as fix halt: fewer steps than asked
                if halt[0] == "porosity":      # the lock comes late: it keeps sliding
                    s = self.state
                    s["drift"] += self.lock_lag * max(s["phi"] - self.phi_eq(self.mu), 0.0)
                break
        s = self.state
        # a sliding packing is out of balance: its way to equilibrium shows in the forces
        sliding = 10.0 * max(s["phi"] - self.phi_eq(self.mu), 0.0) + 10.0 * s["drift"]
        return DEMState(step=s["step"], porosity_nominal=self.porosity(), pressure=s["p"],
                        coordination=6.0, unbalanced=s["unb"] + sliding, kinetic_energy=1.0,
                        volume=1e-9, pressure_virial=s["p"], halted=halted)

    def void_porosity(self) -> float:
        return self.porosity() + 0.01

    def mean_overlap_ratio(self) -> float:
        return 0.05

    def contact_period_min(self) -> float:
        self.tc_calls += 1
        return float("nan") if self.tc is None else self.tc

    def quench(self) -> None:
        self.quenches += 1

    def checkpoint(self, name: str) -> None:
        self.checkpoints += 1
        self.saved[name] = dict(self.state, mu=self.mu)

    def restore(self, name: str) -> None:
        self.restores += 1
        saved = dict(self.saved[name])
        self.mu = saved.pop("mu")
        self.state = saved


def phases(rep):
    return [h["phase"] for h in rep["stages"]]


def deg(mu):
    return math.degrees(math.atan(mu))


def test_reaches_target_in_tolerance_and_equilibrium():
    st = settings()
    sim = FakeSimulation(st, linear_in_friction(0.36, 0.44))
    t0 = time.perf_counter()
    s, rep = run_protocol(sim, st)
    assert time.perf_counter() - t0 < 1.0
    last = rep["stages"][-1]
    assert last["phase"] == "equilibrium"
    assert abs(last["porosity"] - st.porosity_target) <= st.porosity_tolerance
    assert abs(s.pressure / st.pressure - 1) < st.pressure_tolerance
    assert s.unbalanced < st.unbalanced_force
    # friction schedule: mu0, then mu0 f^k until the lock puts mu0 back
    assert sim.frictions[0] == MU0
    lowered = [m for m in sim.frictions if m < MU0]
    assert lowered == [MU0 * st.friction_factor ** k for k in range(1, len(lowered) + 1)]
    assert sim.frictions[-1] == MU0 and sim.quenches >= 1 and sim.restores == 0


def test_overshoot_restores_the_saved_stage_and_takes_a_gentler_step():
    """A late lock (the packing slides on by half its remaining way) overshoots below
    target - tolerance: the state saved before the stage is restored and the stage redone
    with the square root of the friction factor and an earlier stop."""
    st = settings(friction_factor=0.2)
    sim = FakeSimulation(st, linear_in_friction(0.36, 0.44), lock_lag=0.5)
    s, rep = run_protocol(sim, st)
    ph = phases(rep)
    assert sim.restores == 1 and "restore" in ph
    i = ph.index("restore")
    # the restore goes back to the record before the overshooting stage, and the simulation
    # got the saved state back (friction and all)
    assert rep["stages"][i]["porosity"] == rep["stages"][i - 2]["porosity"]
    assert rep["stages"][i - 1]["porosity"] < st.porosity_target - st.porosity_tolerance
    assert rep["stages"][i - 1]["friction_sliding_deg"] == pytest.approx(deg(MU0 * 0.2))
    # the redone stage slides at mu0 sqrt(0.2), not mu0 0.2
    assert rep["stages"][i + 1]["friction_sliding_deg"] == pytest.approx(deg(MU0 * 0.2 ** 0.5))
    assert abs(rep["stages"][-1]["porosity"] - st.porosity_target) <= st.porosity_tolerance


def test_overshooting_however_gentle_raises_after_max_overshoots():
    st = settings(friction_factor=0.2)
    sim = FakeSimulation(st, linear_in_friction(0.36, 0.44), lock_lag=5.0)
    with pytest.raises(DEMError, match="overshoots the target") as exc:
        run_protocol(sim, st)
    assert not isinstance(exc.value, TargetUnreachable)
    assert sim.restores == dp.MAX_OVERSHOOTS
    assert exc.value.phase in {"lock", "friction"} and exc.value.step > 0


def test_loose_at_zero_friction_names_a_pressure():
    st = settings()
    sim = FakeSimulation(st, linear_in_friction(0.42, 0.46))
    with pytest.raises(TargetUnreachable, match="friction 0") as exc:
        run_protocol(sim, st)
    e = exc.value
    assert e.reason == "loose_at_zero_friction"
    assert sim.mu == 0.0 and 0 in sim.frictions
    assert e.porosity_reached == pytest.approx(0.42, abs=st.porosity_tolerance)
    assert e.porosity_target == st.porosity_target and e.friction_deg == 0.0
    # the suggestion follows the elastic law (1 - phi) ~ P^b with the measured b
    b = sim.mean_overlap_ratio()
    want = st.pressure * ((1 - st.porosity_target) / (1 - e.porosity_reached)) ** (1 / b)
    assert e.suggested_pressure == pytest.approx(want, rel=1e-9)
    assert f"{e.suggested_pressure:.3g}" in str(e)


def test_dense_at_initial_friction_never_lowers_the_friction():
    st = settings()
    sim = FakeSimulation(st, linear_in_friction(0.30, 0.37))
    with pytest.raises(TargetUnreachable, match="initial friction") as exc:
        run_protocol(sim, st)
    assert exc.value.reason == "dense_at_initial_friction"
    assert exc.value.porosity_reached < st.porosity_target - st.porosity_tolerance
    assert set(sim.frictions) == {MU0} and sim.checkpoints == 0
    assert exc.value.friction_deg == pytest.approx(50.0)


def test_auto_pressure_raises_the_pressure_to_the_target():
    """Frictionless and still too loose: the secant on log P finds a pressure at which the
    fake's porosity is on target (its elastic law -0.05 ln(P/P_ref) gives ~300 Pa)."""
    st = settings(porosity_target=0.36, auto_pressure=True)
    sim = FakeSimulation(st, linear_in_friction(0.38, 0.44), elastic_b=0.05)
    s, rep = run_protocol(sim, st)
    assert "auto_pressure" in phases(rep)
    assert rep["pressure_initial"] == P_REF and st.pressure > P_REF
    assert abs(0.38 - 0.05 * math.log(st.pressure / P_REF) - 0.36) <= st.porosity_tolerance
    assert abs(rep["stages"][-1]["porosity"] - 0.36) <= st.porosity_tolerance
    assert sim.control_pressure == st.pressure


def test_auto_pressure_refuses_pressures_above_the_modulus_limit():
    st = settings(porosity_target=0.30, auto_pressure=True)
    sim = FakeSimulation(st, linear_in_friction(0.38, 0.44), elastic_b=0.001)
    with pytest.raises(TargetUnreachable, match="too stiff") as exc:
        run_protocol(sim, st)
    assert exc.value.reason == "too_stiff"
    assert st.pressure <= dp.AUTO_MAX_PRESSURE_RATIO * st.youngs_modulus


def test_stalled_forces_with_a_too_large_time_step_name_the_timestep_factor():
    """Pressure and porosity at rest, the unbalanced force stuck above the criterion: the
    stiffest actual contact is measured, and a time step above DT_CONTACT x g x its period
    is reported at once instead of running the budget out."""
    st = settings()
    limit = dp.DT_CONTACT * st.damping_timestep_factor
    sim = FakeSimulation(st, linear_in_friction(0.40, 0.40), unbalanced_floor=0.05,
                         contact_period=st.timestep / (2.0 * limit))
    with pytest.raises(DEMError, match="packing.timestep_factor") as exc:
        run_protocol(sim, st)
    assert not isinstance(exc.value, TargetUnreachable)
    assert "do not balance" in str(exc.value)
    assert sim.tc_calls == 1 and exc.value.step < st.max_steps
    assert exc.value.phase == "equilibrium"


def test_stalled_forces_with_a_small_time_step_wait_then_report_the_budget():
    """Same stall with a time step well inside the contact limit: a slow creep, so the
    controller keeps waiting (window doubling: more contact checks) until max_steps."""
    st = settings(max_steps=60_000)
    limit = dp.DT_CONTACT * st.damping_timestep_factor
    sim = FakeSimulation(st, linear_in_friction(0.40, 0.40), unbalanced_floor=0.05,
                         contact_period=st.timestep / (0.5 * limit))
    with pytest.raises(DEMError, match="step budget packing.max_steps = 60000") as exc:
        run_protocol(sim, st)
    assert sim.tc_calls >= 2 and exc.value.step == st.max_steps
    assert exc.value.phase == "equilibrium"


def test_lammps_script_gets_the_controllers_friction_schedule(tmp_path):
    """granpore_pack.in replays the friction levels write_variables writes: the controller's
    own schedule (the levels it stepped through on the fake are a prefix of it)."""
    st = settings(friction_factor=0.5)
    sim = FakeSimulation(st, linear_in_friction(0.39, 0.44))
    run_protocol(sim, st)
    lowered = [m for m in sim.frictions if m < MU0]
    write_variables(tmp_path / "v.in", st, tmp_path / "initial.data")
    line = [x for x in (tmp_path / "v.in").read_text().splitlines()
            if x.startswith("variable friction_levels index ")]
    levels = [float(v) for v in line[0].split()[3:]]
    assert levels[-1] == 0.0 and all(a > b for a, b in zip(levels, levels[1:]))
    assert len(lowered) >= 2 and lowered == levels[:len(lowered)]
    assert levels == dp.friction_schedule(MU0, 0.5)


def test_errors_keep_their_fields_across_the_mpi_hand_over():
    """An MPI rank writes its error as JSON; the parent raises it again with every field."""
    st = settings()
    sim = FakeSimulation(st, linear_in_friction(0.42, 0.46))
    with pytest.raises(TargetUnreachable) as exc:
        run_protocol(sim, st)
    back = error_from_dict(json.loads(json.dumps(error_to_dict(exc.value))))
    assert type(back) is TargetUnreachable and str(back) == str(exc.value)
    for k in ("reason", "porosity_reached", "porosity_target", "pressure", "friction_deg",
              "suggested_pressure", "phase", "step"):
        assert getattr(back, k) == getattr(exc.value, k), k
    plain = error_from_dict(json.loads(json.dumps(error_to_dict(DEMError("x", phase="lock",
                                                                         step=7)))))
    assert type(plain) is DEMError and (plain.phase, plain.step) == ("lock", 7)
