"""Make the PyPI ``lammps`` wheel loadable without LD_LIBRARY_PATH.

The wheel's ``liblammps.so`` links against ``libmpi.so.12``, which the ``mpich`` wheel installs
into ``<prefix>/lib``, a directory the dynamic loader does not search. We locate it through the
installed ``mpich`` distribution (falling back to ``sys.prefix/lib``) and ``dlopen`` it with
``RTLD_GLOBAL`` before ``lammps`` is imported, so the later ``dlopen`` of ``liblammps.so``
finds the symbol provider already loaded. Nothing happens at ``import granpore``: this runs only
when a LAMMPS instance is created.
"""

from __future__ import annotations

import ctypes
import os
import sys
from functools import cache
from pathlib import Path

SONAME = "libmpi.so.12"


def _candidates() -> list[Path]:
    out: list[Path] = []
    try:
        from importlib import metadata

        dist = metadata.distribution("mpich")
        for f in dist.files or []:
            if f.name == SONAME:
                out.append(Path(dist.locate_file(f)).resolve())
    except Exception:  # mpich wheel not installed: fall back to prefix paths
        pass
    for prefix in {sys.prefix, sys.base_prefix, os.environ.get("CONDA_PREFIX", "")}:
        if prefix:
            out.append(Path(prefix) / "lib" / SONAME)
    return out


@cache
def preload_mpi() -> str | None:
    """dlopen ``libmpi.so.12`` globally; return the path used, or None if the system has it."""
    for path in _candidates():
        if path.is_file():
            ctypes.CDLL(str(path), mode=ctypes.RTLD_GLOBAL)
            return str(path)
    try:  # maybe it is on the default search path already
        ctypes.CDLL(SONAME, mode=ctypes.RTLD_GLOBAL)
        return None
    except OSError as exc:
        raise ImportError(
            f"granpore could not find {SONAME}, needed by the PyPI lammps wheel. "
            "Install it with `pip install mpich` (granpore's dependencies include it)."
        ) from exc


def mpiexec_path() -> str:
    """Path of the ``mpiexec`` shipped with the mpich wheel (for ``mpiexec -np K``)."""
    cand = Path(sys.prefix) / "bin" / "mpiexec"
    if cand.exists():
        return str(cand)
    import shutil

    found = shutil.which("mpiexec")
    if not found:
        raise FileNotFoundError("mpiexec not found; install the mpich wheel (pip install mpich)")
    return found


def lammps_env() -> dict[str, str]:
    """Environment for a child process running the ``lmp`` binary or ``mpiexec``.

    Adds the mpich library directory to LD_LIBRARY_PATH for that child only.
    """
    env = dict(os.environ)
    libdirs = {str(p.parent) for p in _candidates() if p.is_file()}
    if libdirs:
        env["LD_LIBRARY_PATH"] = os.pathsep.join(
            [*sorted(libdirs), *filter(None, [env.get("LD_LIBRARY_PATH", "")])]
        )
    env.setdefault("OMP_NUM_THREADS", "1")
    env.setdefault("OMP_WAIT_POLICY", "passive")
    return env
