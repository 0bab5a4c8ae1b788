"""The root of granpore's errors.

Every error granpore raises on purpose derives from `GranporeError`, so a caller can catch
all of them at once (``except granpore.GranporeError``), as ASE's calculators do with
``CalculatorError``. Each one also derives from the builtin it has always been (``ValueError``
for bad input, ``RuntimeError`` for a run that failed), so existing ``except ValueError``
blocks keep working.

=====================  ==============================  ===============================
class                  module                          also a
=====================  ==============================  ===============================
SceneError             granpore.scene                  ValueError
SweepError             granpore.sweep                  SceneError
SchedulerError         granpore.sweep                  SweepError
PSDError               granpore.psd                    ValueError
PackingError           granpore.packing.core           ValueError
PackingFileError       granpore.packing.io             PackingError
CloudError             granpore.packing.dem_cloud      RuntimeError
DEMError               granpore.packing.dem_protocol   RuntimeError
TargetUnreachable      granpore.packing.dem_protocol   DEMError
NetworkError           granpore.network.core           ValueError
FitError               granpore.vangenuchten           ValueError
LawError               granpore.material_law           ValueError
MeasuredDataError      granpore.measured               ValueError
OutputError            granpore.outputs                --
UsageError             granpore.cli                    --
=====================  ==============================  ===============================

This module imports nothing, so ``import granpore`` stays light.
"""

from __future__ import annotations

__all__ = ["GranporeError"]


class GranporeError(Exception):
    """Base class of every error granpore raises on purpose (bad input, failed run).

    Messages are one line naming the field, the value and what is allowed; subclasses add
    structured fields where a caller can act on them (e.g.
    `granpore.packing.dem_protocol.TargetUnreachable.porosity_reached`).
    """
