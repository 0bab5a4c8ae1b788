"""Pressure calibration (granpore.packing.calibration) on the controller's fake simulation.

The fake (`FakeSimulation` of test_dem_protocol.py) relaxes towards an equilibrium porosity
that is linear in the friction coefficient: 0.44 at mu0 = tan 50 deg, 0.36 at 0. The
calibration must report both ends of that bracket, in equilibrium, with the friction it set,
in milliseconds; `calibrate_pressure` must set a scene up exactly as make_packing does.
LAMMPS runs of the calibration are the AGM workflow's (tests/workflows)."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pytest
from _scenes import mini_scene_toml
from test_dem_protocol import MU0, P_REF, FakeSimulation, linear_in_friction, settings

from granpore.packing.calibration import PressureCalibration, calibrate, calibrate_pressure
from granpore.packing.dem_protocol import DEMError, derive_settings
from granpore.packing.lammps_driver import initial_cloud, write_data, write_initial_cloud
from granpore.scene import from_dict

PHI_MU0, PHI_0 = 0.44, 0.36


def test_reports_both_ends_of_the_bracket_in_equilibrium():
    st = settings()
    sim = FakeSimulation(st, linear_in_friction(PHI_0, PHI_MU0))
    cal = calibrate(sim, st)
    assert isinstance(cal, PressureCalibration) and cal.pressure == P_REF
    a, b = cal.initial, cal.frictionless
    # the fake's equilibria, reached to within the sliding its unbalanced force allows
    assert a.porosity_nominal == pytest.approx(PHI_MU0, abs=st.unbalanced_force / 10)
    assert b.porosity_nominal == pytest.approx(PHI_0, abs=st.unbalanced_force / 10)
    assert a.friction_deg == pytest.approx(50.0) and b.friction_deg == 0.0
    assert sim.frictions == [MU0, 0.0]          # mu0 for the compaction, then 0
    for p in (a, b):
        assert abs(p.pressure / P_REF - 1) < st.pressure_tolerance
        assert p.unbalanced < st.unbalanced_force
        assert p.porosity_void == pytest.approx(p.porosity_nominal + 0.01)   # the fake's void
    assert cal.steps == sim.state["step"] and cal.wall_time_s >= 0.0


def test_friction_free_packing_has_an_empty_bracket():
    """A packing whose equilibrium does not depend on the friction: both ends coincide."""
    st = settings()
    cal = calibrate(FakeSimulation(st, lambda mu: 0.40), st)
    assert cal.initial.porosity_nominal == pytest.approx(0.40, abs=st.unbalanced_force / 10)
    assert cal.frictionless.porosity_nominal == pytest.approx(cal.initial.porosity_nominal,
                                                              abs=st.unbalanced_force / 10)


def test_step_budget_covers_both_stages():
    st = settings(max_steps=3000)
    with pytest.raises(DEMError, match="step budget packing.max_steps = 3000") as exc:
        calibrate(FakeSimulation(st, linear_in_friction(PHI_0, PHI_MU0)), st)
    assert exc.value.step == 3000


def mini_scene():
    return from_dict(tomllib.loads(mini_scene_toml()))


def test_scene_set_up_is_make_packings(tmp_path):
    """calibrate_pressure hands the simulation the settings and the initial cloud of
    make_packing (derive_settings + initial_cloud, written by write_data), and closes it."""
    scene = mini_scene()
    seen = {}

    class Closing(FakeSimulation):
        closed = 0

        def close(self):
            Closing.closed += 1

    def factory(st, datafile, wd):
        seen.update(st=st, data=datafile.read_text(), wd=wd)
        return Closing(st, linear_in_friction(PHI_0, PHI_MU0))

    cal = calibrate_pressure(scene, workdir=tmp_path, simulation=factory)
    st = derive_settings(scene, scene.sample_radii())
    x, lo, hi = initial_cloud(st)
    write_data(tmp_path / "expected.data", x, st.radii, st.density, lo, hi)
    assert seen["data"] == (tmp_path / "expected.data").read_text()
    assert seen["wd"] == tmp_path and Closing.closed == 1
    assert seen["st"].report() == st.report()
    assert np.array_equal(seen["st"].radii, st.radii)
    assert cal.pressure == scene.packing["pressure"]
    assert cal.initial.friction_deg == pytest.approx(scene.material["friction_deg"])
    assert cal.initial.porosity_nominal > cal.frictionless.porosity_nominal


def test_write_initial_cloud_is_deterministic(tmp_path):
    scene = mini_scene()
    a = write_initial_cloud(scene, tmp_path / "a.data")
    b = write_initial_cloud(scene, tmp_path / "b.data")
    assert (tmp_path / "a.data").read_bytes() == (tmp_path / "b.data").read_bytes()
    assert a.report() == b.report() and math.isclose(a.pressure, scene.packing["pressure"])


def test_closes_the_simulation_when_the_calibration_fails(tmp_path):
    scene = mini_scene().replace(**{"packing.max_steps": 2000})
    closed = []

    class Closing(FakeSimulation):
        def close(self):
            closed.append(1)

    with pytest.raises(DEMError):
        calibrate_pressure(scene, simulation=lambda st, d, w: Closing(
            st, linear_in_friction(PHI_0, PHI_MU0)))
    assert closed == [1]
