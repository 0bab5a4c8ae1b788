"""Output folders: checked before any work, written all at once, and cleaned of exactly what
an earlier run of granpore wrote there. Single files are written atomically with
`atomic_path`, `write_text` and `write_json` (a temporary name in the same folder, then a
rename), the helpers every part of granpore and its workflow scripts use.

`check_output_dir` refuses an ``--out`` that is a file, lies under a file or cannot be written,
before anything is computed. `staged_output` gives a hidden staging folder inside the output
folder; the command writes every file there, and only when all of them are written are they
renamed into place (renames need no disk space), so a failure half-way (a full disk, an error,
Ctrl-C) leaves the output folder as it was.

Manifest. ``OUT/.granpore_manifest.json`` lists the files (relative paths) that the last
granpore command wrote into OUT. The next command into the same OUT removes the files of the
previous manifest that it does not write itself, and nothing else: files a user put there,
and files of a run before manifests existed, are never touched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path, PurePosixPath

from ._atomic import atomic_path, jsonable, write_json, write_text
from .errors import GranporeError

# the atomic writers (temporary name in the same folder, then rename) are public here
__all__ = ["MANIFEST_NAME", "STAGING_PREFIX", "OutputError", "atomic_path", "check_output_dir",
           "commit", "jsonable", "read_manifest", "remove_stale_staging", "staged_output",
           "write_json", "write_text"]

MANIFEST_NAME = ".granpore_manifest.json"
STAGING_PREFIX = ".granpore-staging."


class OutputError(GranporeError):
    """An output folder that cannot be used (a file, under a file, not writable)."""


def check_output_dir(out: str | os.PathLike, option: str = "--out") -> Path:
    """Create `out` if needed and prove it writable (a probe file); OutputError otherwise."""
    out = Path(out)
    for p in (out, *out.parents):
        if p.exists() or p.is_symlink():
            if not p.is_dir():
                where = "is a file" if p == out else f"lies under the file {p}"
                raise OutputError(f"{option}: {str(out)!r} {where}, allowed: a folder")
            break
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".granpore-probe.", dir=out)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(f"{option}: {str(out)!r} cannot be written "
                          f"({exc.strerror or exc}), allowed: a writable folder") from None
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_staging(out: Path) -> None:
    """Staging folders of killed runs (their process no longer exists)."""
    for d in out.glob(STAGING_PREFIX + "*"):
        try:
            pid = int(d.name[len(STAGING_PREFIX):].split(".", 1)[0])
        except ValueError:
            continue
        if d.is_dir() and not _pid_alive(pid):
            shutil.rmtree(d, ignore_errors=True)


def read_manifest(out: Path) -> list[str]:
    """The file names granpore wrote to `out` last time (its manifest; [] if none or
    unreadable)."""
    try:
        files = json.loads((out / MANIFEST_NAME).read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    return [f for f in files if isinstance(f, str)]


def _safe_relative(rel: str) -> bool:
    p = PurePosixPath(rel)
    return bool(rel) and not p.is_absolute() and ".." not in p.parts and rel != MANIFEST_NAME


def commit(staging: Path, out: Path) -> list[str]:
    """Rename every file of `staging` into `out`, remove the previous manifest's files that
    were not rewritten, write the new manifest; returns the relative paths written."""
    new = sorted(p.relative_to(staging).as_posix() for p in staging.rglob("*") if p.is_file())
    for rel in new:
        dest = out / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / rel, dest)
    for rel in sorted(set(read_manifest(out)) - set(new)):
        p = out / rel
        if _safe_relative(rel) and p.is_file() and not p.is_symlink():
            p.unlink()

    write_json(out / MANIFEST_NAME, {"written_by": "granpore", "time": time.time(),
                                     "files": new})
    return new


@contextmanager
def staged_output(out: str | os.PathLike) -> Iterator[Path]:
    """Yield a staging folder inside `out`; on success its files replace those in `out`
    (see `commit`); on any error `out` is left as it was."""
    out = check_output_dir(out)
    remove_stale_staging(out)
    staging = Path(tempfile.mkdtemp(prefix=f"{STAGING_PREFIX}{os.getpid()}.", dir=out))
    try:
        yield staging
        commit(staging, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
