"""granpore: capillary pressure-saturation curves of (swelling) granular materials.

Pipeline (Sweijen et al. 2016, Transport in Porous Media 113:207-226):
scene -> radii (PSD + swelling) -> LAMMPS packing -> pore-unit network -> drainage/imbibition
with trapping -> Van Genuchten fits. SI units throughout.

    import granpore as gp
    scene = gp.load_scene("data/scenes/agm_phi030_q20.toml")
    packing = gp.make_packing(scene)            # LAMMPS, Hertz-Mindlin
    net = gp.build_network(packing)             # regular triangulation
    dr = gp.drainage(net)                       # primary drainage, exact event curve
    im = gp.imbibition(net, initial=dr)         # main imbibition
    fit = gp.fit_van_genuchten(dr)
    lab = gp.fit_retention(pc_pa, theta, model="brooks_corey")   # measured data, 6 models
    law = gp.fit_material_law("results/agm")    # a sweep's closed forms alpha(phi, Q), ...

Every error granpore raises derives from `granpore.GranporeError`.

`import granpore` is light: numpy only; LAMMPS, scipy, pandas load on first use.
"""

from __future__ import annotations

import importlib

__version__ = "0.1.0"

_LAZY = {
    "load_scene": ("granpore.scene", "load_scene"),
    "Scene": ("granpore.scene", "Scene"),
    "SceneError": ("granpore.scene", "SceneError"),
    "GranporeError": ("granpore.errors", "GranporeError"),
    "Packing": ("granpore.packing.core", "Packing"),
    "read_packing": ("granpore.packing.io", "read_packing"),
    "write_packing": ("granpore.packing.io", "write_packing"),
    "make_packing": ("granpore.packing.lammps_driver", "make_packing"),
    "PoreNetwork": ("granpore.network.core", "PoreNetwork"),
    "build_network": ("granpore.network.build", "build_network"),
    "merge_pores": ("granpore.network.merge", "merge_pores"),
    "drainage": ("granpore.invasion", "drainage"),
    "imbibition": ("granpore.invasion", "imbibition"),
    "Curve": ("granpore.invasion", "Curve"),
    "fit_van_genuchten": ("granpore.vangenuchten", "fit_van_genuchten"),
    "van_genuchten": ("granpore.vangenuchten", "van_genuchten"),
    "fit_retention": ("granpore.retention", "fit_retention"),
    "retention": ("granpore.retention", "retention"),
    "read_measured": ("granpore.measured", "read_measured"),
    "fit_measured": ("granpore.compare", "fit_measured"),
    "fit_material_law": ("granpore.material_law", "fit_material_law"),
    "MaterialLaw": ("granpore.material_law", "MaterialLaw"),
    "run_scene": ("granpore.pipeline", "run_scene"),
    "swelling_factor": ("granpore.psd", "swelling_factor"),
}

__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        mod, attr = _LAZY[name]
        value = getattr(importlib.import_module(mod), attr)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'granpore' has no attribute {name!r}")


def __dir__():
    return sorted(__all__)
