"""Stage cache: each pipeline stage's output stored under the hash of exactly its inputs.

Key = sha256 of (stage name, the scene's stage hash, extra flags, granpore version, LAMMPS
version). Entries live in ``<cache_dir>/<stage>/<key>/`` and are written to a temporary folder
then renamed, so an interrupted run never leaves a half-written entry. The default folder is
``$GRANPORE_CACHE`` or ``~/.cache/granpore``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from typing import Any

from . import __version__


@cache
def lammps_version() -> str:
    """Version of the installed lammps wheel (read from its metadata, LAMMPS not started)."""
    try:
        from importlib import metadata

        return metadata.version("lammps")
    except Exception:
        return "unknown"


def default_cache_dir() -> Path:
    return Path(os.environ.get("GRANPORE_CACHE", Path.home() / ".cache" / "granpore"))


def stage_key(stage: str, stage_hash: str, **extra: Any) -> str:
    payload = {"stage": stage, "hash": stage_hash, "extra": extra,
               "granpore": __version__, "lammps": lammps_version()}
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


class StageCache:
    """Folder-per-entry cache. `get_or_run(stage, key, compute, save, load)`."""

    def __init__(self, root: str | os.PathLike | None = None, enabled: bool = True):
        self.root = Path(root) if root is not None else default_cache_dir()
        self.enabled = enabled
        self.hits: list[str] = []
        self.misses: list[str] = []

    def path(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def has(self, stage: str, key: str) -> bool:
        return self.enabled and (self.path(stage, key) / "DONE").is_file()

    def get_or_run(self, stage: str, key: str, compute: Callable[[], Any],
                   save: Callable[[Any, Path], None], load: Callable[[Path], Any]) -> Any:
        """Load the entry if present, else compute, store atomically and return it."""
        if self.has(stage, key):
            self.hits.append(stage)
            return load(self.path(stage, key))
        self.misses.append(stage)
        value = compute()
        if self.enabled:
            final = self.path(stage, key)
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=final.parent))
            try:
                save(value, tmp)
                (tmp / "DONE").write_text("ok\n")
                if final.exists():  # a concurrent writer won: keep theirs
                    shutil.rmtree(tmp)
                else:
                    os.replace(tmp, final)
            finally:
                if tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)
        return value
