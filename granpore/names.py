"""The names of granpore's processes and invasion protocols: one source for the scene schema
(`granpore.scene`) and the invasion engine (`granpore.invasion`), which both check input
against them. Imports nothing, so reading a scene stays light.

PROCESSES
    primary_drainage (air into a water-saturated network), primary_imbibition (water into a
    dry one), main_drainage (from the end of primary_imbibition), main_imbibition (from the
    end of primary_drainage).
PROTOCOLS
    event (the exact quasi-static curve, one point per invasion event), steps (fixed Pc
    levels, the paper's protocol), sweeps (the update scheme of the paper's code).
"""

from __future__ import annotations

__all__ = ["PROCESSES", "PROTOCOLS"]

PROCESSES = ("primary_drainage", "primary_imbibition", "main_drainage", "main_imbibition")
PROTOCOLS = ("event", "steps", "sweeps")
