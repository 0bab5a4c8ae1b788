"""The one scene builder the tests share: the mini DEM scene (60 AGM spheres, a loose target,
seconds of LAMMPS) with any key overridden.

* `scene_dict(**overrides)`: the raw nested dict (not validated, so a test can build a bad one);
* `make_scene(**overrides)`: the validated `Scene` (also the `make_scene` fixture of conftest);
* `mini_scene_toml(processes, sd, **overrides)`: its TOML text, for tests that write a file.

Overrides are dotted keys (`**{"packing.porosity": 0.3}`) or, as keyword arguments, the same
path joined by double underscores (`packing__porosity=0.3`); a value replaces the key whole
(`material__psd={...}` replaces the size distribution)."""

from __future__ import annotations

import copy
from typing import Any

MINI: dict[str, Any] = {
    "name": "mini",
    "seed": 3,
    "material": {"absorption_ratio": 5.0,
                 "psd": {"kind": "normal", "mean": 150e-6, "sd": 30e-6,
                         "min_radius": 60e-6}},
    "packing": {"n_particles": 60, "porosity": 0.42, "pressure": 100.0,
                "porosity_tolerance": 0.03},
    "invasion": {"processes": ["primary_drainage"]},
}


def scene_dict(**overrides: Any) -> dict[str, Any]:
    """The mini scene as a nested dict with `overrides` applied (see the module doc)."""
    d = copy.deepcopy(MINI)
    for key, value in overrides.items():
        *path, last = key.replace("__", ".").split(".")
        node = d
        for part in path:
            node = node.setdefault(part, {})
        node[last] = copy.deepcopy(value)
    return d


def make_scene(**overrides: Any):
    """The mini scene, validated (`granpore.scene.from_dict`), with `overrides` applied."""
    from granpore.scene import from_dict

    return from_dict(scene_dict(**overrides))


def mini_scene_toml(processes=("primary_drainage",), sd: str | float = "30e-6",
                    **overrides: Any) -> str:
    """TOML text of the mini scene; `sd` may be a bad value (e.g. "0.0") since the text is not
    validated."""
    from granpore.scene import dumps_toml

    return dumps_toml(scene_dict(**{"invasion.processes": list(processes),
                                    "material.psd.sd": float(sd), **overrides}))
