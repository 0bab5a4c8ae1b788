"""Stage cache: each pipeline stage's output stored under the hash of exactly its inputs.

Key = sha256 of (stage name, the scene's stage hash, extra flags, granpore version, LAMMPS
version). Entries live in ``<cache_dir>/<stage>/<key>/``. The default folder is
``$GRANPORE_CACHE`` or ``~/.cache/granpore``.

Integrity. An entry is written into a temporary folder ``<stage>/.<key>.*``, then a
``MANIFEST.json`` recording the size and the BLAKE2b checksum of every file of the entry is
added, and the folder is renamed into place: an interrupted run never leaves a half-written
entry. On every read the manifest is checked (each file present, of its size and checksum)
before the entry is loaded; an entry that fails the check, or whose files cannot be loaded,
is a *miss*: one warning names its path and the reason, the entry is moved aside into
``<cache_dir>/corrupt/<stage>-<key>-<UTC time>`` (kept for inspection, removed by
``granpore cache --clear``) and the stage is recomputed. ``granpore plan`` reports such an
entry as "corrupt, will recompute".

Legacy entries (written by granpore before checksums existed: a ``DONE`` marker and no
manifest) cannot be verified, so they are never trusted: they are a miss, moved aside like a
corrupt entry (with the reason "written before checksums") and recomputed once.

Concurrency. Dask workers share one cache. Every entry has a lock file
``<cache_dir>/.locks/<stage>-<key>`` (``fcntl.flock``): readers hold it shared while they
verify and load, and whoever moves a bad entry aside or renames a new entry into place holds
it exclusively and verifies again under the lock, so a healthy entry that another worker has
just written is never moved aside, and an entry is never moved while it is being read. Two
writers of one key: the first rename wins, the second discards its copy.

Failures of the cache itself never lose finished work: a cache folder that cannot be created
or written (permissions, a full disk, a path under a regular file) gives one warning and the
run goes on without storing the entry; a temporary folder left by the failure is removed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any

from . import __version__

try:
    import fcntl
except ImportError:  # pragma: no cover - not on Linux/macOS: no cross-process locks
    fcntl = None

log = logging.getLogger("granpore")

MANIFEST = "MANIFEST.json"
QUARANTINE = "corrupt"
LOCKS = ".locks"
_MISS = object()


@cache
def lammps_version() -> str:
    """Version of the installed lammps wheel (read from its metadata, LAMMPS not started)."""
    try:
        from importlib import metadata

        return metadata.version("lammps")
    except Exception:
        return "unknown"


def default_cache_dir() -> Path:
    """The cache folder: $GRANPORE_CACHE, else ~/.cache/granpore."""
    return Path(os.environ.get("GRANPORE_CACHE", Path.home() / ".cache" / "granpore"))


def stage_key(stage: str, stage_hash: str, **extra: Any) -> str:
    """Cache key of one stage: a digest of the stage, its scene hash, `extra` and the granpore
    and LAMMPS versions (20 hex digits)."""
    payload = {"stage": stage, "hash": stage_hash, "extra": extra,
               "granpore": __version__, "lammps": lammps_version()}
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


# ----------------------------------------------------------------------------- manifest
def file_digest(path: str | os.PathLike) -> str:
    """BLAKE2b (32-byte) hex digest of a file's content."""
    h = hashlib.blake2b(digest_size=32)
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _entry_files(d: Path) -> list[str]:
    return sorted(str(p.relative_to(d)) for p in d.rglob("*")
                  if p.is_file() and p.name != MANIFEST)


def write_manifest(d: str | os.PathLike) -> dict[str, Any]:
    """Record size and checksum of every file under `d` in ``d/MANIFEST.json``."""
    d = Path(d)
    files = {rel: {"size": (d / rel).stat().st_size, "blake2b": file_digest(d / rel)}
             for rel in _entry_files(d)}
    man = {"format": 1, "granpore": __version__, "created": time.time(), "files": files}
    with open(d / MANIFEST, "w") as fh:
        fh.write(json.dumps(man, indent=1, sort_keys=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())
    return man


def verify_entry(d: str | os.PathLike) -> str | None:
    """None if the entry folder `d` matches its manifest, else the reason (one phrase);
    "missing" when there is no entry at all."""
    d = Path(d)
    if not d.is_dir():
        return "missing"
    man_path = d / MANIFEST
    if not man_path.is_file():
        if (d / "DONE").is_file():
            return "written before checksums (legacy entry, cannot be verified)"
        return "incomplete (no manifest)"
    try:
        man = json.loads(man_path.read_text())
        files = man["files"]
        if not isinstance(files, dict) or not files:
            return "manifest lists no files"
    except (OSError, ValueError, KeyError, TypeError):
        return "manifest unreadable"
    for rel, rec in files.items():
        p = d / rel
        try:
            size = p.stat().st_size
        except OSError:
            return f"{rel} missing"
        try:
            if size != rec["size"]:
                return f"{rel} has {size} bytes, {rec['size']} written"
            if file_digest(p) != rec["blake2b"]:
                return f"{rel} checksum differs from the one written"
        except (OSError, KeyError, TypeError):
            return f"{rel} unreadable"
    return None


# ----------------------------------------------------------------------------- cache
class StageCache:
    """Folder-per-entry cache with checksummed entries. `get_or_run(stage, key, compute, save,
    load)`; `status(stage, key)` says whether an entry is usable without loading it."""

    def __init__(self, root: str | os.PathLike | None = None, enabled: bool = True):
        self.root = Path(root) if root is not None else default_cache_dir()
        self.enabled = enabled
        self.hits: list[str] = []
        self.misses: list[str] = []
        self.healed: list[Path] = []
        self._warned_write = False

    def path(self, stage: str, key: str) -> Path:
        """The folder of one entry: <root>/<stage>/<key>."""
        return self.root / stage / key

    def status(self, stage: str, key: str) -> str:
        """"cached", "missing" or "corrupt: <reason>" (checks sizes and checksums)."""
        if not self.enabled or not self.path(stage, key).exists():
            return "missing"
        with self._lock(stage, key, shared=True):
            why = verify_entry(self.path(stage, key))
        if why is None:
            return "cached"
        return "missing" if why == "missing" else f"corrupt: {why}"

    def has(self, stage: str, key: str) -> bool:
        """True if a verified entry is there."""
        return self.status(stage, key) == "cached"

    # ------------------------------------------------------------------ locking
    @contextmanager
    def _lock(self, stage: str, key: str, shared: bool = False) -> Iterator[None]:
        """flock on <root>/.locks/<stage>-<key>; no lock where the file cannot be made
        (a read-only cache: nobody can move or write entries there either)."""
        fh = None
        if fcntl is not None:
            lock = self.root / LOCKS / f"{stage}-{key}"
            try:
                lock.parent.mkdir(parents=True, exist_ok=True)
                fh = open(lock, "a+")
            except OSError:
                fh = None
        try:
            if fh is not None:
                fcntl.flock(fh.fileno(), fcntl.LOCK_SH if shared else fcntl.LOCK_EX)
            yield
        finally:
            if fh is not None:
                fh.close()  # releases the lock

    # ------------------------------------------------------------------ reading
    def _load_verified(self, stage: str, key: str, load: Callable[[Path], Any]):
        """(value or _MISS, reason when bad, the entry folder's inode when it verified but
        could not be loaded). Holds the entry's lock shared."""
        d = self.path(stage, key)
        if not d.exists():
            return _MISS, "missing", None
        with self._lock(stage, key, shared=True):
            why = verify_entry(d)
            if why is None:
                try:
                    value = load(d)
                except Exception as exc:  # verified but unloadable (e.g. an old format)
                    why = f"cannot be loaded ({type(exc).__name__}: {exc})"
                    return _MISS, why, _inode(d)
                else:
                    try:  # last use, for `granpore cache --older-than`
                        os.utime(d / MANIFEST)
                    except OSError:
                        pass
                    return value, None, None
        return _MISS, why, None

    def _heal(self, stage: str, key: str, why: str, unloadable: int | None = None) -> None:
        """Move a bad entry aside, under the exclusive lock and checked again there: an entry
        that fails verification, or the very folder (`unloadable`: its inode) that verified
        but could not be loaded. Another worker's fresh entry is left alone."""
        d = self.path(stage, key)
        with self._lock(stage, key):
            now = verify_entry(d)
            if now == "missing":  # another worker healed it
                return
            if now is None:
                if unloadable is None or _inode(d) != unloadable:
                    return        # another worker rewrote it
                now = why
            self._quarantine(stage, key, now)

    def _quarantine(self, stage: str, key: str, why: str) -> None:
        """Caller holds the exclusive lock."""
        d = self.path(stage, key)
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime())
        dest = self.root / QUARANTINE / f"{stage}-{key}-{stamp}-{os.getpid()}"
        try:
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.rename(d, dest)
        except OSError as exc:
            log.warning("cache: bad entry %s (%s), and it cannot be moved aside (%s); "
                        "recomputing", d, why, exc.strerror or exc)
            return
        self.healed.append(dest)
        log.warning("cache: bad entry %s (%s): moved to %s, recomputing", d, why, dest)

    # ------------------------------------------------------------------ writing
    def _store(self, stage: str, key: str, value: Any, save: Callable[[Any, Path], None]) -> None:
        final = self.path(stage, key)
        tmp = None
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=final.parent))
            save(value, tmp)
            write_manifest(tmp)
            with self._lock(stage, key):
                why = verify_entry(final)
                if why is None:
                    return  # a concurrent writer won: keep theirs
                if why != "missing":
                    self._quarantine(stage, key, why)
                os.rename(tmp, final)
                tmp = None
        except Exception as exc:  # the cache failing must never lose the finished work
            if not self._warned_write:
                self._warned_write = True
                reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
                log.warning("cache: cannot store the %s stage in %s (%s); going on without "
                            "caching", stage, final.parent, reason)
        finally:
            if tmp is not None:
                shutil.rmtree(tmp, ignore_errors=True)

    def get_or_run(self, stage: str, key: str, compute: Callable[[], Any],
                   save: Callable[[Any, Path], None], load: Callable[[Path], Any]) -> Any:
        """Load the entry if it is there and verified, else compute, store it atomically
        (never raising for a cache that cannot be written) and return it."""
        if self.enabled:
            value, why, unloadable = self._load_verified(stage, key, load)
            if value is not _MISS:
                self.hits.append(stage)
                return value
            if why != "missing":
                self._heal(stage, key, why, unloadable)
        self.misses.append(stage)
        value = compute()
        if self.enabled:
            self._store(stage, key, value, save)
        return value


def _inode(p: Path) -> int | None:
    try:
        return p.stat().st_ino
    except OSError:
        return None


# ----------------------------------------------------------------------------- management
def _tree_size(p: Path) -> int:
    if p.is_file():
        return p.stat().st_size
    total = 0
    for q in p.rglob("*"):
        try:
            if q.is_file() and not q.is_symlink():
                total += q.stat().st_size
        except OSError:
            pass
    return total


def _last_used(d: Path) -> float:
    for p in (d / MANIFEST, d / "DONE", d):
        try:
            return p.stat().st_mtime
        except OSError:
            continue
    return 0.0


def cache_entries(root: str | os.PathLike) -> list[dict[str, Any]]:
    """Every folder under the cache: {"stage", "key", "path", "kind", "bytes", "last_used"};
    kind is "entry", "temporary" (a `.<key>.*` folder left by a killed writer) or
    "corrupt" (moved aside)."""
    root = Path(root)
    out: list[dict[str, Any]] = []
    if not root.is_dir():
        return out
    for stage_dir in sorted(p for p in root.iterdir() if p.is_dir() and p.name != LOCKS):
        kind_stage = stage_dir.name == QUARANTINE
        for d in sorted(p for p in stage_dir.iterdir() if p.is_dir()):
            if kind_stage:
                stage, kind = d.name.split("-", 1)[0], "corrupt"
            else:
                stage, kind = stage_dir.name, "temporary" if d.name.startswith(".") else "entry"
            out.append({"stage": stage, "key": d.name, "path": d, "kind": kind,
                        "bytes": _tree_size(d), "last_used": _last_used(d)})
    return out


def clear_cache(root: str | os.PathLike, stages: list[str] | None = None,
                older_than_days: float | None = None, dry_run: bool = False
                ) -> list[dict[str, Any]]:
    """Remove entries (all, of `stages`, and/or unused for `older_than_days`), their moved-aside
    and temporary folders included; returns what was (or, dry_run, would be) removed. Each
    entry is removed under its exclusive lock (moved away first, then deleted)."""
    root = Path(root)
    sc = StageCache(root)
    cut = None if older_than_days is None else time.time() - older_than_days * 86400.0
    gone = []
    for e in cache_entries(root):
        if stages and e["stage"] not in stages:
            continue
        if cut is not None and e["last_used"] > cut:
            continue
        gone.append(e)
        if dry_run:
            continue
        d = e["path"]
        if e["kind"] == "entry":
            with sc._lock(e["stage"], e["key"]):
                trash = d.parent / f".{d.name}.removing-{os.getpid()}"
                try:
                    os.rename(d, trash)
                except OSError:
                    continue
            shutil.rmtree(trash, ignore_errors=True)
        else:
            shutil.rmtree(d, ignore_errors=True)
    return gone
