"""Sphere packings: the `Packing` container, file I/O, contact statistics, porosity, the
LAMMPS driver (imported lazily: only `make_packing` starts LAMMPS) and the pressure
calibration (`calibration.calibrate_pressure`: the porosity range a pressure allows)."""

from .core import Packing, PackingError
from .io import PackingFileError, read_dump, read_packing, read_xyzr, write_dump, write_xyzr

__all__ = ["Packing", "PackingError", "PackingFileError", "read_dump", "read_packing",
           "read_xyzr", "write_dump", "write_xyzr"]
