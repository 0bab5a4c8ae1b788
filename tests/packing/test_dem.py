"""LAMMPS DEM driver: contact law, contact stress, pressure control, compaction protocol.

Independent checks: the textbook Hertz force, the analytic stress of a compressed lattice,
the confining pressure and force balance recomputed from the returned packing's overlaps with
Hertz forces (numpy, not LAMMPS), frictionless jamming. Fast by default; `-m slow` for the
long ones.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")

from _scenes import make_scene  # noqa: E402

from granpore.packing import dem_protocol as dp  # noqa: E402
from granpore.packing.contacts import contacts  # noqa: E402
from granpore.packing.core import Packing  # noqa: E402
from granpore.packing.lammps_driver import (  # noqa: E402
    DEMError,
    TargetUnreachable,
    make_packing,
    static_state,
)
from granpore.scene import from_dict  # noqa: E402


# ----------------------------------------------------------------------------- helpers
def e_star(e: float, nu: float) -> float:
    """Effective modulus of two spheres of one material."""
    return 1.0 / (2.0 * (1.0 - nu**2) / e)


def hertz_force(r1, r2, delta, e, nu):
    """(4/3) E* sqrt(R*) delta^1.5, the textbook Hertz normal force."""
    rs = r1 * r2 / (r1 + r2)
    return 4.0 / 3.0 * e_star(e, nu) * np.sqrt(rs) * np.asarray(delta) ** 1.5


def hertz_pressure(p: Packing, e: float, nu: float) -> float:
    """Contact stress (1/3V) sum_c f_n d from the overlaps (periodic packings)."""
    c = contacts(p)
    f = hertz_force(p.radii[c.i], p.radii[c.j], c.overlap, e, nu)
    return float(np.sum(f * c.distance) / (3.0 * p.volume))


def wall_pressure(p: Packing, e: float, nu: float) -> float:
    """Mean pressure on the six walls from sphere-wall Hertz forces (R* = r)."""
    es = e_star(e, nu)
    x, r = p.positions, p.radii
    force = 0.0
    for a in range(3):
        for gap in (x[:, a] - p.lower[a], p.upper[a] - x[:, a]):
            d = np.clip(r - gap, 0.0, None)
            force += float(np.sum(4.0 / 3.0 * es * np.sqrt(r) * d**1.5))
    L = p.lengths
    return force / (2.0 * (L[0] * L[1] + L[1] * L[2] + L[0] * L[2]))


# the equilibrium these tests were designed at (the defaults are looser since the
# error-vs-run-time study; the virial check below needs the stricter state)
DEM_STATE = {"name": "t", "invasion": {},
             "material.youngs_modulus": 1e5, "material.poisson_ratio": 0.5,
             "material.friction_deg": 50.0, "packing.pressure_tolerance": 0.02,
             "packing.unbalanced_force": 0.01, "packing.friction_factor": 0.5}


def scene(n=200, porosity=0.40, pressure=200.0, tol=0.01, seed=3, **kw):
    """The shared mini scene (tests/_scenes.py) at DEM_STATE with the size, target and seed
    given; `kw` are further overrides (`packing__max_steps=1000`)."""
    return make_scene(**DEM_STATE, seed=seed, **{
        "packing.n_particles": n, "packing.porosity": porosity, "packing.pressure": pressure,
        "packing.porosity_tolerance": tol}, **kw)


# ----------------------------------------------------------------------------- contact law
@pytest.mark.parametrize("nu", [0.5, 0.3])
def test_two_spheres_hertz_force(nu):
    """Two spheres pressed together: (4/3) E* sqrt(R*) delta^1.5, equal and opposite."""
    r1, r2, e = 1.0e-3, 0.6e-3, 1e5
    for squeeze in (0.999, 0.99, 0.95, 0.8):
        d = (r1 + r2) * squeeze
        p = Packing(np.array([[5e-3, 5e-3, 5e-3], [5e-3 + d, 5e-3, 5e-3]]),
                    np.array([r1, r2]), np.zeros(3), np.full(3, 0.02))
        f = static_state(p, e, nu)["forces"]
        expect = hertz_force(r1, r2, r1 + r2 - d, e, nu)
        assert f[1, 0] == pytest.approx(expect, rel=1e-9)
        assert f[0, 0] == pytest.approx(-expect, rel=1e-9)
        assert np.abs(f[:, 1:]).max() < 1e-12 * expect


def test_no_force_without_overlap():
    p = Packing(np.array([[5e-3, 5e-3, 5e-3], [7.001e-3, 5e-3, 5e-3]]), np.array([1e-3, 1e-3]),
                np.zeros(3), np.full(3, 0.02))
    assert np.abs(static_state(p, 1e5, 0.5)["forces"]).max() == 0.0


@pytest.mark.parametrize("lattice", ["sc", "fcc"])
def test_lattice_contact_stress(lattice):
    """Compressed simple-cubic / FCC lattices: the contact virial LAMMPS gives (the pressure
    the controller sees) equals the analytic stress: SC P = f/a^2 (6 contacts at distance a),
    FCC P = 4 * 12 * f * b / (6 a^3) with b = a/sqrt(2)."""
    r, e, nu, m = 1.0e-3, 1e6, 0.5, 4
    if lattice == "sc":
        b = 2.0 * r * 0.97                        # contact distance
        a = b
        basis = np.zeros((1, 3))
    else:
        b = 2.0 * r * 0.98
        a = b * math.sqrt(2.0)
        basis = 0.5 * np.array([[0, 0, 0], [1, 1, 0], [1, 0, 1], [0, 1, 1]], float)
    cells = np.array([[i, j, k] for i in range(m) for j in range(m) for k in range(m)], float)
    x = ((cells[:, None, :] + basis[None]) * a).reshape(-1, 3) + 0.1 * a
    n = x.shape[0]
    p = Packing(x, np.full(n, r), np.zeros(3), np.full(3, m * a))
    out = static_state(p, e, nu)
    f = float(hertz_force(r, r, 2 * r - b, e, nu))
    z = 6 if lattice == "sc" else 12
    expect = n * z / 2 * f * b / (3.0 * m**3 * a**3)
    assert out["pressure"] == pytest.approx(expect, rel=1e-9)
    assert out["coordination"] == pytest.approx(z)
    assert np.allclose(out["pressure_tensor"][:3], expect, rtol=1e-9)   # isotropic
    assert np.abs(out["forces"]).max() < 1e-9 * f                      # balanced
    assert hertz_pressure(p, e, nu) == pytest.approx(expect, rel=1e-9)  # the test's oracle


# ----------------------------------------------------------------------------- settings
def test_timestep_rayleigh_and_damping():
    s = scene()
    st = dp.derive_settings(s, s.sample_radii())
    r, rho, e, nu = st.radii.min(), st.density, 1e5, 0.5
    g = e / (2 * (1 + nu))
    t_r = math.pi * r * math.sqrt(rho / g) / (0.1631 * nu + 0.8766)
    assert st.rayleigh_time == pytest.approx(t_r, rel=1e-12)
    # damping ratio of a linear oscillator with restitution e: e = exp(-pi z / sqrt(1 - z^2))
    z = dp.damping_ratio(0.3)
    assert math.exp(-math.pi * z / math.sqrt(1 - z * z)) == pytest.approx(0.3, rel=1e-12)
    zt = dp.tangential_damping_ratio(0.3, 0.5)
    assert st.timestep == pytest.approx(0.2 * t_r * (math.sqrt(1 + zt**2) - zt), rel=1e-12)
    # density scaling: dt grows like sqrt(s), the physical rates do not change
    s2 = s.replace(**{"packing.density_scaling": 100.0})
    st2 = dp.derive_settings(s2, s2.sample_radii())
    assert st2.timestep == pytest.approx(10 * st.timestep, rel=1e-12)
    assert st2.rate_settle == pytest.approx(st.rate_settle, rel=1e-12)
    # neighbour skin from the radii, not the SI default of 1 mm
    assert st.skin == pytest.approx(dp.SKIN_FACTOR * st.radii.mean()) and st.skin < 1e-3 / 5


def test_timestep_capped_by_stiffest_contact_period():
    """dt <= DT_CONTACT x g x T_c: T_c = 2 pi sqrt(m*/k) of two of the smallest spheres at the
    largest expected overlap delta/R* = OVERLAP_MAX_COEFF (P/E*)^(2/3), k the Hertz tangent
    stiffness (here a finite difference of the textbook force), g the damping factor."""
    e, nu, pressure = 1e5, 0.5, 1000.0
    s = scene(pressure=pressure, packing__timestep_factor=0.6)
    st = dp.derive_settings(s, s.sample_radii())
    r = float(st.radii.min())
    ov = dp.OVERLAP_MAX_COEFF * (pressure / e_star(e, nu)) ** (2 / 3)
    assert st.overlap_ratio_max_estimate == pytest.approx(ov, rel=1e-12)
    delta, h = ov * r / 2, 1e-6 * ov * r / 2
    k = float(hertz_force(r, r, delta + h, e, nu) - hertz_force(r, r, delta - h, e, nu)) / (2 * h)
    m = st.density * 4.0 / 3.0 * math.pi * r**3
    tc = 2 * math.pi * math.sqrt(0.5 * m / k)
    assert st.contact_period_min == pytest.approx(tc, rel=1e-6)
    zt = dp.tangential_damping_ratio(st.restitution, nu)
    g = math.sqrt(1 + zt**2) - zt
    assert st.timestep_capped
    assert st.timestep == pytest.approx(dp.DT_CONTACT * g * tc, rel=1e-6)
    assert st.timestep < 0.6 * st.rayleigh_time * g
    assert st.timestep_contact_ratio == pytest.approx(st.timestep / tc, rel=1e-6)
    # Hertz: k ~ delta^1/2 ~ P^1/3, so the capped dt ~ P^(-1/6)
    s8 = scene(pressure=8 * pressure, packing__timestep_factor=0.6)
    st8 = dp.derive_settings(s8, s8.sample_radii())
    assert st8.timestep == pytest.approx(st.timestep * 8 ** (-1 / 6), rel=1e-9)
    # the default factor at 200 Pa is below the cap: the Rayleigh time rules
    s2 = scene(pressure=200.0)
    st2 = dp.derive_settings(s2, s2.sample_radii())
    assert not st2.timestep_capped
    assert st2.timestep == pytest.approx(0.2 * st2.rayleigh_time * g, rel=1e-12)


def test_hertz_overlap_estimate_matches_lattice():
    """The overlap estimate the controller uses inverts the Love-Weber stress of a Z = 6,
    solid-fraction-0.6 packing of equal spheres."""
    e, nu, p = 1e5, 0.5, 500.0
    dr = dp.hertz_overlap_ratio(p, e, nu, z=6.0, solid_fraction=0.6)
    r = 1e-3
    f = hertz_force(r, r, dr * r, e, nu)
    assert 6.0 * 0.6 * f / (math.pi * (2 * r) ** 2) == pytest.approx(p, rel=1e-9)


# ----------------------------------------------------------------------------- compaction
def _check_packing(p: Packing, s, e=1e5, nu=0.5):
    m = p.metadata
    pk = s.packing
    assert m["converged"] is True
    phi = p.nominal_porosity if pk["porosity_definition"] == "nominal" else p.void_porosity()
    assert abs(phi - pk["porosity"]) <= pk["porosity_tolerance"]
    assert m["porosity_nominal"] == pytest.approx(p.nominal_porosity, abs=1e-12)
    # the pressure recomputed from the overlaps (numpy Hertz, not LAMMPS) is on target
    if all(p.periodic):
        p_ind = hertz_pressure(p, e, nu)
    else:
        p_ind = wall_pressure(p, e, nu)
    assert abs(p_ind / m["pressure_target"] - 1) < pk["pressure_tolerance"]
    assert m["pressure"] == pytest.approx(p_ind, rel=2e-3)
    assert m["unbalanced_force"] < pk["unbalanced_force"]
    assert np.all((p.positions >= p.lower) & (p.positions < p.upper))
    return p_ind


def test_compaction_300_reaches_target_in_equilibrium():
    s = scene(n=300, porosity=0.36, pressure=200.0, tol=0.005)
    seen = []
    p = make_packing(s, progress=seen.append)
    _check_packing(p, s)
    m = p.metadata
    assert m["n_particles"] == 300 and m["lammps_version"] >= 20250722
    assert m["friction_final_deg"] == pytest.approx(50.0)       # locked at mu0
    assert m["stages"][-1]["phase"] == "equilibrium"
    assert {"phase", "step", "porosity", "pressure", "friction_deg", "unbalanced"} <= set(seen[0])
    assert any(d["friction_deg"] < 50 for d in seen)             # friction was lowered
    assert 1.0 < m["effective_absorption_ratio"] <= 5.0
    assert 0 < m["mean_overlap_ratio"] < m["max_overlap_ratio"]
    # at rest: kinetic energy far below the elastic energy scale P V delta/R*
    assert 0.0 <= m["kinetic_energy"] < 1e-2 * m["pressure"] * p.volume * m["mean_overlap_ratio"]
    # the radii are the scene's, in order; the report is JSON
    np.testing.assert_array_equal(p.radii, s.sample_radii())
    import json

    back = json.loads(json.dumps(m))
    for key in ("porosity_nominal", "porosity_void", "porosity_target", "porosity_definition",
                "pressure", "pressure_target", "unbalanced_force", "coordination_number",
                "mean_overlap_ratio", "max_overlap_ratio", "effective_absorption_ratio",
                "friction_final_deg", "steps", "timestep", "density_scaling", "wall_time_s",
                "kinetic_energy", "timestep_capped", "timestep_contact_ratio",
                "lammps_version", "n_particles", "seed", "scene_hash", "converged"):
        assert key in back
    assert back["scene_hash"] == s.hash() and back["seed"] == s.seed


def test_large_timestep_factor_is_capped_and_converges():
    """timestep_factor 0.6 at 1000 Pa (0.3 x the stiffest contact period with the damping
    factor: forces never balanced, the packing 'compacted' to an unphysical porosity at 50 deg
    and was reported as TargetUnreachable): the contact-period cap brings it to equilibrium."""
    s = scene(n=300, porosity=0.30, pressure=1000.0, tol=0.005,
              packing__timestep_factor=0.6, packing__max_steps=30_000)
    p = make_packing(s)
    _check_packing(p, s)
    m = p.metadata
    assert m["timestep_capped"] is True
    assert m["timestep_contact_ratio"] <= dp.DT_CONTACT * m["damping_timestep_factor"] * 1.000001
    assert m["steps"] < 20_000
    assert 0.0 <= m["kinetic_energy"] < 1e-2 * m["pressure"] * p.volume * m["mean_overlap_ratio"]


def test_stalled_unbalanced_force_names_the_timestep(monkeypatch):
    """When the cap misses (here: the expected overlap made 1e7 x too small, so dt is the old
    one, from the Rayleigh time alone) the same scene's forces never balance while pressure
    and porosity are at rest: the stall check measures the stiffest actual contact and stops
    with a DEMError naming packing.timestep_factor and the ratio to the contact period, after
    a bounded number of steps (it used to run the step budget out or blame the pressure and
    friction with a TargetUnreachable)."""
    monkeypatch.setattr(dp, "OVERLAP_MAX_COEFF", dp.OVERLAP_MAX_COEFF * 1e-7)
    s = scene(n=300, porosity=0.30, pressure=1000.0, tol=0.005,
              packing__timestep_factor=0.6, packing__max_steps=200_000)
    st = dp.derive_settings(s, s.sample_radii())
    assert not st.timestep_capped
    seen: list[dict] = []
    with pytest.raises(DEMError, match=r"forces do not balance.*period of the stiffest contact"
                                       r".*packing\.timestep_factor \(now 0\.6; below") as err:
        make_packing(s, progress=seen.append)
    assert not isinstance(err.value, TargetUnreachable)
    assert seen[-1]["step"] < 40_000


def test_few_huge_many_tiny_spheres_settle(tmp_path):
    """Size ratio 7.5 through the DEM (a sieve curve with two narrow classes, 94 % of the mass
    in 18 spheres of dry radius ~1.5 mm, the rest in 582 of ~0.2 mm): the cloud is placed
    (largest class first) and the huge spheres carry the load while most tiny ones are
    rattlers; the packing settles, the pressure recomputed from the overlaps on target (the
    load-bearing test counts the solid volume, not the number, of non-rattlers: the number
    share is 0.10 here, and with it the run never settled)."""
    from granpore.packing.contacts import bearing_coordination

    csv = tmp_path / "bimodal.csv"
    csv.write_text("# diameter_mm,passing\n0.38,0.0\n0.42,0.06\n2.9,0.06\n3.1,1.0\n")
    s = scene(n=600, porosity=0.27, pressure=200.0, tol=0.01, packing__max_steps=30_000,
              material__psd={"kind": "sieve", "file": str(csv), "diameter_unit": "mm"})
    r = s.sample_radii()
    assert r.max() / r.min() > 6.5 and 10 <= np.sum(r > 3 * r.min()) <= 40
    p = make_packing(s)
    _check_packing(p, s)
    b = bearing_coordination(p)
    assert b["bearing_fraction"] < dp.BEARING_FRACTION            # most spheres are rattlers
    assert p.metadata["steps"] < 20_000


def test_same_scene_same_positions(tmp_path):
    s = scene(n=60, porosity=0.40)
    a = make_packing(s, workdir=tmp_path / "a")
    b = make_packing(s)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.upper, b.upper)
    assert (tmp_path / "a" / "log.lammps").is_file()
    c = make_packing(s.replace(seed=4))
    assert not np.array_equal(a.positions, c.positions)


def test_void_porosity_target():
    s = scene(n=150, porosity=0.36, tol=0.005, packing__porosity_definition="void")
    p = make_packing(s)
    _check_packing(p, s)
    assert p.metadata["porosity_void"] == pytest.approx(p.void_porosity(), abs=1e-12)


def test_walls_wall_pressure():
    """Frictionless walls: the mean wall pressure (recomputed from sphere-wall overlaps) is
    the confining pressure; porosity includes the wall layering."""
    s = scene(n=200, porosity=0.42, tol=0.01, packing__boundary="walls")
    p = make_packing(s)
    assert p.periodic == (False, False, False)
    _check_packing(p, s)


def test_overshoot_restores_saved_state(monkeypatch):
    """Force overshoots (lock far below the target): the state saved before the stage is
    restored (contact history included) and the stage redone with a gentler step."""
    monkeypatch.setattr(dp, "STOP_SHIFT", -3.0)
    s = scene(n=150, porosity=0.36, tol=0.005, seed=5)
    p = make_packing(s)
    _check_packing(p, s)
    phases = [h["phase"] for h in p.metadata["stages"]]
    assert "restore" in phases
    i = phases.index("restore")
    before = p.metadata["stages"][i - 2]        # the saved stage the restore goes back to
    assert p.metadata["stages"][i]["porosity"] == before["porosity"]
    assert p.metadata["stages"][i]["pressure"] == before["pressure"]


def test_lmp_binary_reruns_the_input_files(tmp_path):
    """The input files run without granpore: `lmp -in granpore_pack.in -var setfile ...` on
    the variables and initial cloud make_packing wrote."""
    import shutil
    import subprocess
    import sys

    from granpore._mpi import lammps_env
    from granpore.packing.io import read_dump

    lmp = shutil.which("lmp", path=str(Path(sys.executable).parent)) or shutil.which("lmp")
    if lmp is None:
        pytest.skip("no lmp binary")
    s = scene(n=100, porosity=0.40)
    make_packing(s, workdir=tmp_path)
    assert not (tmp_path / "stage.restart").exists()
    r = subprocess.run([lmp, "-in", str(dp_inputs() / "granpore_pack.in"), "-var", "setfile",
                        str(tmp_path / "granpore_variables.in"), "-log", "none", "-screen",
                        "none"], env=lammps_env(), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    p = read_dump(tmp_path / "granpore_pack.dump")
    assert p.n == 100
    assert abs(p.nominal_porosity - 0.40) < 0.03
    assert abs(hertz_pressure(p, 1e5, 0.5) / 200.0 - 1) < 0.1


def dp_inputs():
    from granpore.packing.lammps_driver import inputs_dir

    return inputs_dir()


def test_rolling_resistance_reaches_loose_target():
    """Rolling resistance ('rolling sds') makes loose periodic packings reachable (0.44 at
    200 Pa: without it 50 deg friction stops near 0.41, see the loose-target test)."""
    s = scene(n=150, porosity=0.44, tol=0.01, seed=5, material__rolling_friction=0.2)
    p = make_packing(s)
    _check_packing(p, s)


# ----------------------------------------------------------------------------- bad input
def test_unreachable_dense_target_names_pressure():
    s = scene(n=80, porosity=0.25, pressure=100.0, tol=0.005)
    with pytest.raises(TargetUnreachable, match=r"friction 0 at 100 Pa.*packing\.pressure"):
        make_packing(s)


def test_unreachable_loose_target_names_friction():
    s = scene(n=80, porosity=0.48, pressure=200.0, tol=0.005)
    with pytest.raises(TargetUnreachable, match=r"initial friction.*packing\.pressure"):
        make_packing(s)


def test_auto_pressure_reaches_dense_target():
    s = scene(n=100, porosity=0.25, pressure=100.0, tol=0.01, packing__auto_pressure=True)
    p = make_packing(s)
    _check_packing(p, s)
    assert p.metadata["pressure_target"] > 100.0
    assert p.metadata["pressure_initial"] == 100.0


def test_step_budget_error():
    s = scene(n=60, packing__max_steps=1000)
    with pytest.raises(DEMError, match=r"max_steps = 1000"):
        make_packing(s)


def test_dense_initial_cloud_error():
    s = scene(n=60, packing__initial_solid_fraction=0.5)
    with pytest.raises(DEMError, match=r"initial_solid_fraction"):
        make_packing(s)


def test_periodic_box_too_small_for_the_largest_spheres(tmp_path):
    """3 huge spheres (size ratio 10) among 600: the periodic box would end narrower than the
    sum of the two largest diameters (a sphere would touch two images of another, which the
    minimum-image contacts and network cannot see): DEMError naming packing.n_particles,
    before any LAMMPS run; the same distribution with 2400 spheres fits."""
    csv = tmp_path / "bimodal.csv"
    csv.write_text("# diameter_mm,passing\n0.29,0.0\n0.31,0.09\n2.9,0.09\n3.1,1.0\n")
    psd = {"kind": "sieve", "file": str(csv), "diameter_unit": "mm"}
    s = scene(n=600, porosity=0.25, material__psd=psd)
    with pytest.raises(DEMError, match=r"packing\.n_particles = 600.*two images.*raise "
                                       r"packing\.n_particles"):
        make_packing(s)
    r = s.sample_radii()
    r2 = np.sort(r)[-2:]
    side = (4 / 3 * math.pi * np.sum(r**3) / 0.75) ** (1 / 3)
    assert side < 2 * r2.sum()                                  # the test's own geometry
    big = scene(n=2400, porosity=0.25, material__psd=psd)
    st = dp.derive_settings(big, big.sample_radii())            # no error
    assert st.n == 2400


def test_nprocs_validated():
    with pytest.raises(ValueError, match="nprocs"):
        make_packing(scene(n=30), nprocs=0)


# ----------------------------------------------------------------------------- stability
@pytest.mark.parametrize("case", [
    {"n": 50},                                                              # N = 50
    {"n": 100, "material__absorption_ratio": 40.0},                        # radii x4
    {"n": 100, "material__psd__sd": 75e-6, "material__psd__min_radius": 30e-6},  # sd/mean 0.5
    {"n": 100, "porosity": 0.10, "pressure": 2500.0, "packing__auto_pressure": True},
    {"n": 60, "material__youngs_modulus": 1e7, "porosity": 0.40},
    {"n": 60, "material__youngs_modulus": 1e9, "porosity": 0.42,
     "packing__density_scaling": 1e4},
], ids=["N50", "Q40", "sd0.5", "phi0.10", "E1e7", "E1e9-scaled"])
def test_stability_subset(case):
    kw = dict(case)
    n = kw.pop("n")
    porosity = kw.pop("porosity", 0.36)
    pressure = kw.pop("pressure", 200.0)
    s = scene(n=n, porosity=porosity, pressure=pressure, tol=0.01, **kw)
    p = make_packing(s)
    _check_packing(p, s, e=s.material["youngs_modulus"])
    m = p.metadata
    assert np.all(np.isfinite(p.positions))
    assert m["max_overlap_ratio"] < 1.0
    if porosity == 0.10:      # soft swollen particles: large overlaps, reported
        assert m["mean_overlap_ratio"] > 0.2
        assert m["porosity_void"] > m["porosity_nominal"] + 0.02


@pytest.mark.slow
def test_frictionless_monodisperse_jams_at_rcp():
    """Frictionless equal spheres at small P/E jam near solid fraction 0.64 with Z ~ 6
    (isostatic, rattlers excluded); normal forces alone balance on every sphere."""
    e, nu, pressure = 1e5, 0.5, 2.0
    d = {"seed": 11,
         "material": {"youngs_modulus": e, "poisson_ratio": nu, "friction_deg": 0.0,
                      "psd": {"kind": "monodisperse", "radius": 150e-6}},
         "packing": {"n_particles": 800, "porosity": 0.36, "pressure": pressure,
                     "porosity_tolerance": 0.03, "unbalanced_force": 0.01,
                     "pressure_tolerance": 0.02}}
    s = from_dict(d)
    p = make_packing(s)
    solid = 1.0 - p.nominal_porosity
    assert 0.625 < solid < 0.655
    c = contacts(p)
    deg = np.bincount(np.r_[c.i, c.j], minlength=p.n)
    rattler = deg < 4
    # isostatic: Z = 6 among the non-rattlers (contacts between non-rattlers only)
    keep = ~rattler[c.i] & ~rattler[c.j]
    z = 2.0 * keep.sum() / (~rattler).sum()
    assert 5.8 < z < 6.4
    # normal-force balance (frictionless: the whole contact force)
    f = hertz_force(p.radii[c.i], p.radii[c.j], c.overlap, e, nu)
    dvec = p.positions[c.i] - p.positions[c.j]
    dvec -= p.lengths * np.round(dvec / p.lengths)
    fvec = (f / c.distance)[:, None] * dvec
    net = np.zeros((p.n, 3))
    np.add.at(net, c.i, fvec)
    np.add.at(net, c.j, -fvec)
    assert np.linalg.norm(net, axis=1).mean() / f.mean() < 0.01
    assert abs(hertz_pressure(p, e, nu) / pressure - 1) < 0.02


@pytest.mark.slow
def test_density_scaling_keeps_statistics():
    """Density scaling changes the dynamics, not the static end state: same target porosity
    and pressure, similar coordination and overlaps (the overlaps are set by P/E alone)."""
    base = scene(n=200, porosity=0.38, tol=0.005, material__youngs_modulus=1e7)
    a = make_packing(base)
    b = make_packing(base.replace(**{"packing.density_scaling": 100.0}))
    for p in (a, b):
        _check_packing(p, base, e=1e7)
    ma, mb = a.metadata, b.metadata
    assert mb["density_scaling"] == 100.0 and mb["timestep"] == pytest.approx(10 * ma["timestep"])
    assert mb["coordination_number"] == pytest.approx(ma["coordination_number"], rel=0.15)
    assert mb["mean_overlap_ratio"] == pytest.approx(ma["mean_overlap_ratio"], rel=0.15)


@pytest.mark.slow
def test_mpi_two_ranks_same_protocol(tmp_path):
    s = scene(n=300, porosity=0.38, tol=0.005)
    seen = []
    p = make_packing(s, nprocs=2, workdir=tmp_path, progress=seen.append)
    _check_packing(p, s)
    assert p.metadata["nprocs"] == 2
    assert {"compress", "settle"} <= {d["phase"] for d in seen}


def test_wide_sieve_curve_at_low_pressure_settles_with_many_rattlers():
    # regression: the settling test used the mean Z over all spheres (>= 2.5); a wide sieve
    # curve at 30 Pa leaves about half the spheres as rattlers (mean Z ~ 2.2) while the others
    # carry the load, and the compaction never settled (2e6 steps at N = 4000)
    from granpore.packing.contacts import bearing_coordination
    from granpore.packing.lammps_driver import make_packing
    from granpore.scene import DATA_DIR, load_scene

    s = load_scene(DATA_DIR / "scenes" / "my_sap_example.toml").replace(**{
        "packing.n_particles": 600, "packing.pressure": 30.0, "packing.porosity": 0.40,
        "packing.auto_pressure": False, "packing.max_steps": 200_000})
    p = make_packing(s)
    m = p.metadata
    assert m["converged"] and abs(m["porosity_nominal"] - 0.40) <= 0.005
    assert m["coordination_number"] < 2.5                  # the old criterion would not pass
    b = bearing_coordination(p)
    assert b["coordination_bearing"] >= 3.0 and b["bearing_fraction"] > 0.25
    assert m["steps"] < 100_000
