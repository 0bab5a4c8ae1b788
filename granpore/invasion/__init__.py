"""Quasi-static drainage and imbibition with trapping of both phases (pore-unit assembly).

    from granpore.invasion import drainage, imbibition
    dr = drainage(net)                       # primary drainage, exact event curve
    im = imbibition(net, initial=dr)         # main imbibition (trapped water kept)
    sc = drainage(net, initial=im.state_at(800.0))   # a scanning curve
    st = drainage(net, pc=np.linspace(100, 3000, 50))  # the paper's Pc-step protocol
    sw = drainage(net, pc=np.linspace(100, 3000, 50), protocol="sweeps")  # its code's scheme

Modules: conventions (presets, thresholds), graph (adjacency, cluster labels), algorithm +
_engine (exact O(N log N) event algorithm, numba, imported on first use), process (initial
states, chaining, protocols), sweeps + _sweeps_engine (the sweeps protocol: the update scheme
of the paper's code), curve (State, Curve), reference (naive oracles for tests, and the Yade
step-loop emulator `yade_steps`), testing (synthetic networks); cooperative (rules of
cooperative imbibition, `cooperative_geometry`) + ring_geometry / _ring_kernels (pendular
rings and menisci) + cooperative_engine / _coop_engine (its event engine) +
cooperative_reference (its naive oracle).
"""

from .conventions import PRESETS, Convention, get_convention
from .cooperative import MECHANISMS, CooperativeGeometry, cooperative_geometry
from .curve import Curve, State
from .process import PROCESSES, PROTOCOLS, drainage, imbibition, run_processes, step_levels
from .sweeps import SWITCHES, SweepSwitches

__all__ = ["MECHANISMS", "PRESETS", "PROCESSES", "PROTOCOLS", "SWITCHES", "Convention",
           "CooperativeGeometry", "Curve", "State", "SweepSwitches", "cooperative_geometry",
           "drainage", "get_convention", "imbibition", "run_processes", "step_levels"]
