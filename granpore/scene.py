"""Scenes: one TOML file that fully determines a run.

A scene names the material (size distribution, absorption ratio, elastic constants,
friction), how to pack it (number of particles, target porosity, confining pressure,
tolerances), how to cut the pore network and which invasion processes to run. Every key has a
type, a default and an allowed range below (`SCHEMA`); loading a scene rejects unknown keys,
wrong types and out-of-range values with one message naming the key, the value and what is
allowed. `Scene.hash()` is a stable content hash (name and description excluded) and
`Scene.stage_hash(stage)` hashes exactly the inputs one pipeline stage depends on.

Example (see data/scenes/):

    name = "agm_phi030_q20"
    seed = 1
    [material]
    absorption_ratio = 20.0
    youngs_modulus = 1e5
    [material.psd]
    kind = "normal"
    mean = 150e-6
    sd = 30e-6
    min_radius = 60e-6
    [packing]
    n_particles = 4000
    porosity = 0.30
    pressure = 500.0
    [invasion]
    processes = ["primary_imbibition", "main_drainage"]
"""

from __future__ import annotations

import copy
import functools
import hashlib
import json
import math
import os
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import psd as _psd
from ._resources import resource_dir, shipped
from .errors import GranporeError
from .names import PROCESSES, PROTOCOLS

DATA_DIR = resource_dir("data")   # data/ of the checkout, or granpore/data in a wheel
# material keys that only the invasion uses (and the network's MS-P radii): not in the
# packing's hash, and in the others only when not 0
CONTACT_ANGLES = ("receding_angle_deg", "advancing_angle_deg")


class SceneError(GranporeError, ValueError):
    """Invalid scene (names the key, the value and what is allowed)."""


# ------------------------------------------------------------------------ schema
@dataclass(frozen=True)
class Key:
    """One scene key: its type(s), default (None = optional / derived), a check and its meaning."""

    types: tuple[type, ...]
    default: Any
    check: Callable[[Any], bool] | None = None
    allowed: str = ""
    doc: str = ""


def _merge_ok(v: str) -> bool:
    from .network.merge import MergeSpec

    if v == "preset":
        return True
    try:
        MergeSpec.parse(v)
    except ValueError:
        return False
    return True


GRAINS_MERGE = "overlap:1"


def _cooperative_ok(v: str) -> bool:
    from .invasion.cooperative import parse_mechanisms

    try:
        parse_mechanisms(v, "paper")
    except ValueError:
        return False
    return True


def cooperative_mechanisms(scene: Scene) -> tuple[str, ...]:
    """The cooperative mechanisms the scene's imbibition uses ("preset" resolved)."""
    from .invasion.cooperative import parse_mechanisms

    inv = scene.invasion
    return parse_mechanisms(inv.get("cooperative", "preset"), inv["preset"])


def merge_label(scene: Scene) -> str:
    """The scene's merge criterion in canonical form ("none", "throat:0.85", ...)."""

    return resolved_merge(scene.network.get("merge", "preset"), scene.invasion["preset"])


def resolved_merge(value: str, preset: str) -> str:
    """The merge criterion of a [network] merge value in canonical form: "preset" is the
    preset's (grains: GRAINS_MERGE, the others: none)."""
    from .network.merge import MergeSpec

    if value == "preset":
        value = GRAINS_MERGE if preset == "grains" else "none"
    return MergeSpec.parse(value).label


def _num(lo=-math.inf, hi=math.inf, lo_open=False, hi_open=False):
    def ok(v):
        if not math.isfinite(v):
            return False
        a = v > lo if lo_open else v >= lo
        b = v < hi if hi_open else v <= hi
        return a and b
    return ok


F = (float, int)
POS = _num(0, lo_open=True)

SCHEMA: dict[str, dict[str, Key]] = {
    "": {
        "name": Key((str,), "scene", None, "", "scene name (not part of the hash)"),
        "description": Key((str,), "", None, "", "free text (not part of the hash)"),
        "seed": Key((int,), 0, _num(0, 2**31 - 1), "an integer in [0, 2^31 - 1]",
                    "random seed: same scene + seed -> same packing and curves"),
    },
    "material": {
        "absorption_ratio": Key(F, 1.0, _num(1.0), ">= 1 (1 = no swelling)",
                                "Q = (M_w + M_s)/M_s [g/g]"),
        "solid_density": Key(F, _psd.RHO_SOLID, POS, "> 0", "dry solid density rho_s [kg/m^3]"),
        "water_density": Key(F, _psd.RHO_WATER, POS, "> 0", "water density rho_w [kg/m^3]"),
        "youngs_modulus": Key(F, 1e5, POS, "> 0", "Young's modulus E [Pa]"),
        "poisson_ratio": Key(F, 0.5, _num(-1, 0.5, lo_open=True), "in (-1, 0.5]",
                             "Poisson ratio nu (0.5 = incompressible, the paper's value)"),
        "friction_deg": Key(F, 50.0, _num(0, 90, hi_open=True), "in [0, 90)",
                            "initial inter-particle friction angle [deg] of the compaction"),
        "particle_density": Key(F, None, POS, "> 0",
                                "particle mass density for the DEM [kg/m^3]; default: the "
                                "swollen density Q rho_s / f(Q)^3"),
        "restitution": Key(F, 0.3, _num(0, 1, lo_open=True), "in (0, 1]",
                           "normal coefficient of restitution (viscous damping of contacts)"),
        "rolling_friction": Key(F, 0.0, _num(0), ">= 0",
                                "rolling resistance coefficient (0 = off; 'rolling sds')"),
        "receding_angle_deg": Key(F, 0.0, _num(0, 90, hi_open=True), "in [0, 90)",
                                  "receding contact angle theta_r [deg] through the water, of "
                                  "drainage (2 gamma cos theta_r / r_ij; MS-P at theta_r)"),
        "advancing_angle_deg": Key(F, 0.0, _num(0, 90, hi_open=True), "in [0, 90)",
                                   "advancing contact angle theta_a [deg] through the water, "
                                   "of imbibition (criteria times cos theta_a)"),
    },
    "material.psd": {
        "kind": Key((str,), "normal", lambda v: v in ("normal", "lognormal", "sieve",
                                                       "monodisperse"),
                    "one of normal, lognormal, sieve, monodisperse", "distribution of dry radii"),
        "mean": Key(F, None, POS, "> 0", "normal: mean dry radius [m]"),
        "sd": Key(F, None, POS, "> 0 (one size: kind = 'monodisperse')",
                  "normal: standard deviation [m]"),
        "median": Key(F, None, POS, "> 0", "lognormal: median dry radius [m]"),
        "sigma": Key(F, None, POS, "> 0 (one size: kind = 'monodisperse')",
                     "lognormal: standard deviation of ln R"),
        "radius": Key(F, None, POS, "> 0", "monodisperse: dry radius [m]"),
        "min_radius": Key(F, None, POS, "> 0", "lower cut-off of dry radii [m] (normal: required)"),
        "max_radius": Key(F, None, POS, "> 0", "upper cut-off of dry radii [m]"),
        "file": Key((str,), None, None, "", "sieve: CSV of diameter, cumulative mass fraction "
                    "passing (relative to the scene file, or to data/)"),
        "diameter_unit": Key((str,), "mm", lambda v: v in ("mm", "m", "um"), "mm, m or um",
                             "sieve: unit of the diameter column"),
        "scale": Key(F, 1.0, POS, "> 0", "sieve: factor applied to every diameter"),
    },
    "packing": {
        "file": Key((str,), None, None, "",
                    "an existing packing (LAMMPS dump or x y z r): skips the DEM"),
        "n_particles": Key((int,), 8000, _num(20, 50_000_000), "an integer >= 20",
                           "number of particles"),
        "porosity": Key(F, 0.40, _num(0, 1, True, True), "in (0, 1)", "target porosity"),
        "porosity_definition": Key((str,), "nominal", lambda v: v in ("nominal", "void"),
                                   "nominal or void",
                                   "nominal = 1 - sum V_sphere / V_box (paper, Yade); "
                                   "void = true void fraction"),
        "pressure": Key(F, 500.0, POS, "> 0", "isotropic confining pressure [Pa]"),
        "auto_pressure": Key((bool,), False, None, "true or false",
                             "raise the pressure when the target is below what friction 0 gives"),
        "boundary": Key((str,), "periodic", lambda v: v in ("periodic", "walls"),
                        "periodic or walls", "periodic cube, or frictionless walls on all faces"),
        "porosity_tolerance": Key(F, 0.002, _num(0, 0.2, True), "in (0, 0.2]",
                                  "accepted |porosity - target|"),
        "pressure_tolerance": Key(F, 0.005, _num(0, 1, True), "in (0, 1]",
                                  "accepted relative deviation of the mean pressure"),
        "unbalanced_force": Key(F, 0.03, _num(0, 1, True), "in (0, 1]",
                                "equilibrium: mean |net force| / mean contact force below this"),
        "timestep_factor": Key(F, 0.2, _num(0, 1, True), "in (0, 1]",
                               "time step = factor x Rayleigh time of the smallest particle"),
        "density_scaling": Key(F, 1.0, _num(1e-6, 1e12), "in [1e-6, 1e12]",
                               "multiply the particle density (quasi-static: same equilibrium, "
                               "fewer steps for stiff particles)"),
        "initial_solid_fraction": Key(F, 0.10, _num(0.001, 0.5), "in [0.001, 0.5]",
                                      "solid fraction of the loose initial cloud"),
        "friction_factor": Key(F, 0.35, _num(0, 1, True, True), "in (0, 1)",
                               "each friction-reduction step multiplies tan(friction) by this"),
        "max_steps": Key((int,), 2_000_000, _num(1000), ">= 1000", "DEM step budget"),
    },
    "network": {
        "saturation_region": Key((str,), "internal", lambda v: v in ("internal", "layer"),
                                 "internal or layer",
                                 "which units count in S: all non-boundary units, or the "
                                 "paper's stricter choice excluding one layer at each face"),
        "merge": Key((str,), "preset", lambda v: _merge_ok(v),
                     "preset, none, throat or overlap, optionally with :CONSTANT > 0 (e.g. "
                     "'throat:0.85', 'overlap:1')",
                     "merge the units that split one pore (granpore.network.merge): "
                     "r_ij >= c min(r_i, r_j) (throat, c = 0.85) or inscribed spheres "
                     "overlapping (overlap, f = 1); at most 20 units per pore; preset: "
                     "overlap:1 for grains, none for paper and yade"),
    },
    "invasion": {
        "surface_tension": Key(F, 0.072, POS, "> 0", "gamma [N/m]"),
        "preset": Key((str,), "paper", lambda v: v in ("paper", "yade", "grains"),
                      "paper, yade or grains",
                      "entry-pressure conventions (granpore.invasion.conventions); grains "
                      "also merges pores (overlap:1 unless [network] merge is set) and fills "
                      "cooperatively"),
        "ring_water": Key((bool,), False, None, "true or false",
                          "count the pendular-ring water at the grain contacts in S "
                          "(granpore.invasion.ring_water; exact event curves)"),
        "cooperative": Key((str,), "preset", lambda v: _cooperative_ok(v),
                           "preset, none, all, or a comma list of b, c, d",
                           "cooperative imbibition (granpore.invasion.cooperative): b two "
                           "menisci, c meniscus meets a pendular ring, d ring merger "
                           "(snap-off); preset: none for paper and yade, all for grains"),
        "processes": Key((list,), ["primary_drainage", "main_imbibition"],
                         lambda v: len(v) > 0 and all(p in PROCESSES for p in v),
                         "a non-empty list of " + ", ".join(PROCESSES),
                         "which processes to run (main_* chain from the primary of the other "
                         "kind)"),
        "throat_radius": Key((str,), "preset", lambda v: v in ("preset", "inscribed", "msp"),
                             "preset, inscribed or msp",
                             "throat radius of the drainage criterion: the preset's choice, or "
                             "the inscribed circle / MS-P meniscus radius"),
        "protocol": Key((str,), "event", lambda v: v in PROTOCOLS,
                        "event, steps or sweeps",
                        "exact event curve, the paper's fixed Pc increments, or the update "
                        "scheme of the paper's code on those increments ([invasion.sweeps])"),
        "pc_steps": Key((int,), 100, _num(2, 1_000_000), "an integer >= 2",
                        "number of Pc levels (step protocol; also the fitted sample)"),
    },
    "invasion.sweeps": {
        "per_sweep_connectivity": Key((bool,), True, None, "true or false",
                                      "sweeps: the displaced phase must reach its reservoir at "
                                      "the start of each sweep (off: of each level)"),
        "persistent_flag": Key((bool,), True, None, "true or false",
                               "sweeps: imbibition interface flags kept until the unit fills "
                               "(off: throat and body tests in one sweep)"),
        "in_place_drainage": Key((bool,), True, None, "true or false",
                                 "sweeps: drainage updates in place in unit order (off: "
                                 "synchronous)"),
        "unconnected_air_sources": Key((bool,), True, None, "true or false",
                                       "sweeps: trapped air invades too (off: only air "
                                       "connected to the top)"),
        "walls_outside_saturation": Key((bool,), True, None, "true or false",
                                        "sweeps: S over units with no wall vertex (off: the "
                                        "network's saturation region)"),
        "wall_faces_wet": Key((bool,), True, None, "true or false",
                              "sweeps: throats with a wall vertex always pass the imbibition "
                              "throat test, never drainage"),
        "closed_throats_wet": Key((bool,), True, None, "true or false",
                                  "sweeps: closed throats (r_ij = 0) link phases and pass the "
                                  "imbibition throat test"),
        "sweep_cap": Key((bool,), True, None, "true or false",
                         "sweeps: stop a level after max_sweeps sweeps (off: until nothing "
                         "changes)"),
        "max_sweeps": Key((int,), 200, _num(1, 1e9), "an integer >= 1",
                          "sweeps: the cap on sweeps per Pc level"),
    },
    "fit": {
        "endpoints": Key((str,), "simulated", lambda v: v in ("simulated", "fitted"),
                         "simulated or fitted",
                         "take S_r, S_max from the simulation (paper) or fit all four"),
        "sampling": Key((str,), "steps", lambda v: v in ("steps", "events"), "steps or events",
                        "fit the Pc-step samples (paper) or every event point"),
    },
}


# ------------------------------------------------------------------------ scene
@dataclass
class Scene:
    """A validated scene: `data` holds every key, defaults filled in; `path` the TOML file."""

    data: dict[str, Any]
    path: Path | None = None
    _psd: Any = field(default=None, repr=False, compare=False)

    # convenient accessors
    @property
    def name(self) -> str:
        """The scene's name (not hashed)."""
        return self.data["name"]

    @property
    def seed(self) -> int:
        """Random seed of the packing (same scene and seed: same packing and curve)."""
        return self.data["seed"]

    @property
    def material(self) -> dict[str, Any]:
        """The [material] section (SI units), [material.psd] included."""
        return self.data["material"]

    @property
    def packing(self) -> dict[str, Any]:
        """The [packing] section (SI units)."""
        return self.data["packing"]

    @property
    def network(self) -> dict[str, Any]:
        """The [network] section."""
        return self.data["network"]

    @property
    def invasion(self) -> dict[str, Any]:
        """The [invasion] section (surface tension in N/m, Pc in Pa)."""
        return self.data["invasion"]

    @property
    def fit(self) -> dict[str, Any]:
        """The [fit] section."""
        return self.data["fit"]

    def get(self, dotted: str) -> Any:
        """Value at a dotted key, e.g. 'material.psd.mean'."""
        node: Any = self.data
        for part in dotted.split("."):
            node = node[part]
        return node

    def replace(self, **changes: Any) -> Scene:
        """A new validated scene with dotted keys changed: replace(**{'packing.porosity': 0.3})."""
        raw = copy.deepcopy(self.data)
        for dotted, value in changes.items():
            parts = dotted.split(".")
            node = raw
            for part in parts[:-1]:
                node = node.setdefault(part, {})
            node[parts[-1]] = value
        if raw["material"]["psd"].get("kind") == "sieve":
            raw["material"]["psd"].pop("_table", None)
        return from_dict(_strip_derived(raw), self.path)

    # derived quantities
    def size_distribution(self) -> _psd.PSD:
        """The dry-radius distribution."""
        if self._psd is None:
            self._psd = _build_psd(self.data["material"]["psd"], self.path)
        return self._psd

    def swelling_factor(self) -> float:
        """Radius ratio R/R0 of swollen to dry particles at the scene's absorption ratio."""
        m = self.material
        return _psd.swelling_factor(m["absorption_ratio"], m["solid_density"], m["water_density"])

    def particle_density(self) -> float:
        """DEM particle density [kg/m^3] before density scaling."""
        m = self.material
        if m["particle_density"] is not None:
            return float(m["particle_density"])
        return _psd.swollen_density(m["absorption_ratio"], m["solid_density"],
                                    m["water_density"])

    def sample_radii(self, n: int | None = None) -> np.ndarray:
        """Swollen radii [m] for this scene's seed (dry radii from the PSD, then Eq. 8)."""
        rng = np.random.default_rng([self.seed, 0x5EED])
        n = self.packing["n_particles"] if n is None else n
        return self.size_distribution().sample(n, rng) * self.swelling_factor()

    # hashing
    def canonical(self) -> dict[str, Any]:
        """The hashed content: everything except name, description and file paths (sieve files
        and packing files enter by their content)."""
        d = copy.deepcopy(self.data)
        d.pop("name", None)
        d.pop("description", None)
        p = d["material"]["psd"]
        if p.get("file") is not None:
            p["file"] = _file_digest(_resolve(p["file"], self.path))
        if d["packing"].get("file") is not None:
            d["packing"]["file"] = _file_digest(_resolve(d["packing"]["file"], self.path))
        if d["invasion"].get("protocol") != "sweeps":   # the switches matter to sweeps only
            d["invasion"].pop("sweeps", None)
        for k in CONTACT_ANGLES:                  # zero angles: the hashes of before
            if d["material"].get(k) == 0:
                d["material"].pop(k, None)
        if not d["invasion"].get("ring_water", False):   # off: the hashes of before the key
            d["invasion"].pop("ring_water", None)
        if "cooperative" in d["invasion"]:   # no cooperation: the hashes of before the key
            from .invasion.cooperative import mechanisms_label, parse_mechanisms

            mech = parse_mechanisms(d["invasion"].pop("cooperative"), d["invasion"]["preset"])
            if mech:
                d["invasion"]["cooperative"] = mechanisms_label(mech)
        if "merge" in d["network"]:      # unmerged scenes hash as before the key existed
            label = resolved_merge(d["network"].pop("merge"), d["invasion"]["preset"])
            if label != "none":
                d["merge"] = label
        return d

    def hash(self) -> str:
        """Stable content hash (hex, 16 chars) of the whole scene."""
        return _digest(self.canonical())

    def stage_hash(self, stage: str) -> str:
        """Hash of exactly what one stage depends on: 'packing', 'network' or 'invasion'."""
        c = self.canonical()
        if stage == "packing":
            if c["packing"]["file"] is not None:
                return _digest({"file": c["packing"]["file"]})
            material = {k: v for k, v in c["material"].items() if k not in CONTACT_ANGLES}
            return _digest({"seed": c["seed"], "material": material,
                            "packing": c["packing"]})
        if stage == "network":   # the unit network: the merge is a stage of its own
            return _digest({"packing": self.stage_hash("packing"), "network": c["network"]})
        if stage == "invasion":
            # gamma only rescales Pc; with the exact event curve the Pc grid only samples it
            drop = {"surface_tension"} | ({"pc_steps"} if c["invasion"]["protocol"] == "event"
                                          else set())
            inv = {k: v for k, v in c["invasion"].items() if k not in drop}
            angles = {k: c["material"][k] for k in CONTACT_ANGLES if k in c["material"]}
            merged = {"merge": c["merge"]} if "merge" in c else {}
            return _digest({"network": self.stage_hash("network"), "invasion": inv, **merged,
                            **({"contact_angles": angles} if angles else {})})
        raise SceneError(f"stage: {stage!r}, allowed packing, network, invasion")

    def to_toml(self) -> str:
        """The scene as TOML text (every key, defaults included)."""
        return dumps_toml(_strip_derived(copy.deepcopy(self.data)))


# ------------------------------------------------------------------------ loading
def scene_path(name: str | Path) -> Path:
    """`name` itself if it is a file, else the shipped scene of that bare name (no folder, no
    suffix); an unknown bare name raises SceneError listing the shipped scenes."""
    path = Path(name)
    if path.exists() or path.suffix or len(path.parts) != 1:
        return path
    scenes = shipped("scenes")
    if str(path) in scenes:
        return scenes[str(path)]
    raise SceneError(f"{path}: no such scene file, and no shipped scene of that name "
                     f"(shipped: {', '.join(scenes)})")


def read_toml(path: Path, what: str = "scene", error: type[SceneError] = SceneError
              ) -> dict[str, Any]:
    """Parse a TOML file; a missing file or a syntax error raises `error` naming the file."""
    try:
        return tomllib.loads(path.read_text())
    except (FileNotFoundError, IsADirectoryError):
        raise error(f"{path}: no such {what} file") from None
    except tomllib.TOMLDecodeError as exc:
        raise error(f"{path}: not valid TOML: {exc}") from None


def load_scene(path: str | Path) -> Scene:
    """Read and validate a scene TOML file.

    Parameters
    ----------
    path : str or Path
        The TOML file; a bare name that is not a file (``tiny``, ``hostun_phi039``) names a
        scene shipped with granpore (`granpore examples` lists them). Relative file names
        inside the scene (a sieve table, a packing file) resolve against its folder.

    Returns
    -------
    Scene
        The validated scene, every default filled in (SI units; docs/scene_reference.md).

    Raises
    ------
    SceneError
        No such file, invalid TOML, or a value out of range (the message names the key, the
        value and what is allowed).
    """
    path = scene_path(path)
    raw = read_toml(path)
    try:
        return from_dict(raw, path)
    except SceneError as exc:
        raise SceneError(f"{path}: {exc}") from None


def from_dict(raw: dict[str, Any], path: str | Path | None = None) -> Scene:
    """Validate a nested dict (as read from TOML) and fill in defaults.

    Parameters
    ----------
    raw : dict
        Sections ``material``, ``material.psd``, ``packing``, ``network``, ``invasion``,
        ``fit`` and the top-level keys, as in a scene file (SI units).
    path : str or Path, optional
        Where the scene came from: relative file names resolve against its folder.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        An unknown key, a missing one or a value out of range, naming the key, the value
        and what is allowed.
    """
    path = Path(path) if path is not None else None
    out: dict[str, Any] = {}
    _check_section(raw, "", out)
    sections = [s for s in SCHEMA if s]
    for sec in sections:
        node: Any = raw
        for part in sec.split("."):
            node = node.get(part, {}) if isinstance(node, dict) else {}
        if not isinstance(node, dict):
            raise SceneError(f"{sec}: {node!r} is not a table")
        target = out
        for part in sec.split("."):
            target = target.setdefault(part, {})
        _check_section(node, sec, target)
    _cross_checks(out, path)
    scene = Scene(out, path)
    scene.size_distribution()  # builds and checks the PSD (sieve files are read here)
    return scene


def _check_section(node: dict[str, Any], sec: str, out: dict[str, Any]) -> None:
    schema = SCHEMA[sec]
    depth = sec.count(".") + 1 if sec else 0
    children = {s.split(".")[-1] for s in SCHEMA
                if s and s.count(".") == depth and (not sec or s.startswith(sec + "."))}
    prefix = f"{sec}." if sec else ""
    for key, value in node.items():
        if key in children:
            continue
        if key not in schema:
            raise SceneError(f"{prefix}{key}: unknown key, allowed: "
                             f"{', '.join([*schema, *sorted(children)])}")
        spec = schema[key]
        ok_type = isinstance(value, spec.types) and not (
            isinstance(value, bool) and bool not in spec.types)
        if not ok_type:
            names = " or ".join(t.__name__ for t in spec.types)
            raise SceneError(f"{prefix}{key}: {value!r} ({type(value).__name__}), "
                             f"allowed: {spec.allowed or names}")
        if spec.check is not None and not spec.check(value):
            raise SceneError(f"{prefix}{key}: {value!r}, allowed: {spec.allowed}")
        out[key] = float(value) if float in spec.types and not isinstance(value, bool) else value
    for key, spec in schema.items():
        if key not in out:
            out[key] = copy.deepcopy(spec.default)


def _cross_checks(d: dict[str, Any], path: Path | None) -> None:
    p = d["material"]["psd"]
    kind = p["kind"]
    need = {"normal": ("mean", "sd", "min_radius"), "lognormal": ("median", "sigma", "min_radius"),
            "monodisperse": ("radius",), "sieve": ("file",)}[kind]
    for k in need:
        if p[k] is None:
            extra = (" (a lower cut-off is required: a tail of tiny particles drives the DEM "
                     "time step to zero)") if k == "min_radius" else ""
            raise SceneError(f"material.psd.{k}: missing, required for kind = '{kind}'{extra}")
    if p["min_radius"] is not None and p["max_radius"] is not None \
            and p["max_radius"] <= p["min_radius"]:
        raise SceneError(f"material.psd.max_radius: {p['max_radius']!r}, allowed > min_radius "
                         f"({p['min_radius']!r})")
    if kind == "normal" and p["min_radius"] >= p["mean"] + 3 * p["sd"]:
        raise SceneError(f"material.psd.min_radius: {p['min_radius']!r}, allowed below "
                         f"mean + 3 sd = {p['mean'] + 3 * p['sd']!r}")
    from .invasion.cooperative import mechanisms_label, parse_mechanisms

    mech = parse_mechanisms(d["invasion"]["cooperative"], d["invasion"]["preset"])
    if mech and d["invasion"]["protocol"] != "event":
        raise SceneError(f"invasion.cooperative: {mechanisms_label(mech)!r} (preset "
                         f"{d['invasion']['preset']!r}) with protocol "
                         f"{d['invasion']['protocol']!r}: cooperative filling runs the exact "
                         "event protocol only (protocol = 'event', or cooperative = 'none')")
    if d["invasion"]["ring_water"] and d["invasion"]["protocol"] != "event":
        raise SceneError(f"invasion.ring_water: true with protocol "
                         f"{d['invasion']['protocol']!r}: ring water is counted on the exact "
                         "event curves only (protocol = 'event')")
    inv = d["invasion"]["processes"]
    if len(set(inv)) != len(inv):
        raise SceneError(f"invasion.processes: {inv!r} lists a process twice")
    pf = d["packing"]["file"]
    if pf is not None and not _resolve(pf, path).is_file():
        raise SceneError(f"packing.file: {pf!r}: no such file")


def _build_psd(p: dict[str, Any], path: Path | None) -> _psd.PSD:
    kind = p["kind"]
    if kind == "sieve":
        f = _resolve(p["file"], path)
        if not f.is_file():
            raise SceneError(f"material.psd.file: {p['file']!r}: no such file")
        try:
            curve = _psd.SieveCurve.from_csv(f, p["diameter_unit"])
        except _psd.PSDError as exc:
            raise SceneError(f"material.psd.file: {exc}") from None
        if p["scale"] != 1.0:
            curve = _psd.SieveCurve(curve.diameter * p["scale"], curve.passing)
        return _psd.PSD("sieve", sieve=curve)
    args = {k: p[k] for k in ("mean", "sd", "median", "sigma", "radius", "min_radius",
                              "max_radius")}
    return _psd.PSD(kind, **args)


def _resolve(name: str, path: Path | None) -> Path:
    cand = Path(name).expanduser()
    if cand.is_absolute():
        return cand
    if path is not None and (path.parent / cand).exists():
        return path.parent / cand
    if (DATA_DIR / cand).exists():
        return DATA_DIR / cand
    return (path.parent / cand) if path is not None else cand


def resolve_path(scene: Scene, name: str) -> Path:
    """Resolve a file named in a scene: relative to the scene file, then to data/."""
    return _resolve(name, scene.path)


def _file_digest(p: Path) -> str:
    """sha256 of a file's bytes, computed once per process for the same file state (path,
    inode, size, modification time): a scene's stage hashes ask for it many times."""
    st = os.stat(p)
    return _file_digest_of(str(Path(p).resolve()), st.st_ino, st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=64)
def _file_digest_of(path: str, inode: int, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return "sha256:" + h.hexdigest()


def _digest(obj: Any) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _strip_derived(d: dict[str, Any]) -> dict[str, Any]:
    def strip(node):
        if isinstance(node, dict):
            return {k: strip(v) for k, v in node.items() if v is not None}
        return node
    return strip(d)


def dumps_toml(d: dict[str, Any]) -> str:
    """Minimal TOML writer for scene dicts (tables, scalars, lists of scalars)."""
    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, float):
            return repr(v)
        if isinstance(v, int):
            return str(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        raise TypeError(f"cannot write {type(v).__name__} to TOML")

    lines: list[str] = []

    def table(node, name):
        scalars = {k: v for k, v in node.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in node.items() if isinstance(v, dict)}
        if name:
            lines.append(f"\n[{name}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {val(v)}")
        for k, v in subs.items():
            table(v, f"{name}.{k}" if name else k)

    table(d, "")
    return "\n".join(lines).lstrip() + "\n"


def schema_markdown() -> str:
    """The scene reference (every key, type, default, allowed values, meaning) as Markdown."""
    out = ["# Scene reference", "",
           "Generated from `granpore.scene.SCHEMA` (`python -m granpore.scene > "
           "docs/scene_reference.md`). Units SI.", ""]
    for sec, keys in SCHEMA.items():
        out += [f"## `[{sec}]`" if sec else "## top level", "",
                "| key | type | default | allowed | meaning |", "|---|---|---|---|---|"]
        for k, spec in keys.items():
            typ = " or ".join(t.__name__ for t in spec.types)
            default = "—" if spec.default is None else f"`{spec.default!r}`"
            out.append(f"| `{k}` | {typ} | {default} | {spec.allowed or 'any'} | {spec.doc} |")
        out.append("")
    return "\n".join(out)


if __name__ == "__main__":
    print(schema_markdown(), end="")
