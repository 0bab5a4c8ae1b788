"""numba's ``njit`` with an on-disk cache that works wherever granpore is installed.

The compiled kernels are cached on disk (``cache=True``): the first run compiles them (tens of
seconds), every later run loads them (a fraction of a second). numba keeps that cache in the
``__pycache__`` folder beside the source, or else in a user-wide folder; in a system install
(read-only site-packages) with no writable home, both fail and numba refuses to import the
module ("cannot cache function ...: no locator available"). Here, when granpore's own folders
are not writable and ``NUMBA_CACHE_DIR`` is not set, numba is pointed at a folder we can write:
``$GRANPORE_CACHE/numba`` (default ``~/.cache/granpore/numba``), or a per-user folder in the
system temporary directory.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numba
import numba.extending
from numba import njit

__all__ = ["borrowed", "cache_dir", "njit", "prefetch"]

_PACKAGE = Path(__file__).resolve().parent


def _writable(folder: Path) -> bool:
    """Whether files can be created in `folder` (made if missing): the test numba applies."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
        return True
    except OSError:
        return False


def _choose() -> str | None:
    """The folder to give numba, or None to leave numba's own choice (in-tree __pycache__)."""
    if os.environ.get("NUMBA_CACHE_DIR") or numba.config.CACHE_DIR:
        return None
    if all(_writable(_PACKAGE / sub / "__pycache__") for sub in ("network", "invasion")):
        return None
    base = os.environ.get("GRANPORE_CACHE") or str(Path.home() / ".cache" / "granpore")
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    for cand in (Path(base) / "numba", Path(tempfile.gettempdir()) / f"granpore-numba-{uid}"):
        if _writable(cand):
            return str(cand)
    return None   # nothing writable: numba raises its own error naming the file


def cache_dir() -> str:
    """Where numba keeps granpore's compiled kernels ('' = beside the source)."""
    return numba.config.CACHE_DIR


_chosen = _choose()
if _chosen is not None:
    numba.config.CACHE_DIR = _chosen


@numba.extending.intrinsic
def _data_pointer(typingctx, arr):
    """The data pointer of a C-contiguous array (typed by its dtype)."""
    if not isinstance(arr, numba.types.Array):
        return None
    sig = numba.types.CPointer(arr.dtype)(arr)

    def codegen(context, builder, signature, args):
        return context.make_array(arr)(context, builder, args[0]).data

    return sig, codegen


@njit(cache=True, inline="always")
def borrowed(a):
    """A view of the C-contiguous array `a` that carries no reference count.

    numba increments and decrements an array's reference count (an atomic instruction)
    wherever the array is bound to a new name, which inside a hot loop that calls helpers
    with many arrays costs more than the work itself. A borrowed view has no owner to count:
    the caller must keep `a` alive while the view is used (pass `a` in from the caller and
    use the view only inside the callee)."""
    if not a.flags.c_contiguous:
        raise ValueError("borrowed: the array must be C-contiguous")
    return numba.carray(_data_pointer(a), a.shape)


@numba.extending.intrinsic
def prefetch(typingctx, arr, idx):
    """Hint the CPU to load the cache line of arr[idx] (1-D C-contiguous array, no bounds
    check; a hint only: nothing is read)."""
    if not isinstance(arr, numba.types.Array) or not isinstance(idx, numba.types.Integer):
        return None
    sig = numba.types.void(arr, idx)

    def codegen(context, builder, signature, args):
        from llvmlite import ir

        ary = context.make_array(signature.args[0])(context, builder, args[0])
        i8p = ir.IntType(8).as_pointer()     # (typed LLVM pointers: i8*; opaque: ptr)
        ptr = builder.bitcast(builder.gep(ary.data, [args[1]]), i8p)
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = builder.module.declare_intrinsic("llvm.prefetch", [i8p], fnty)
        # read, keep in every cache level, data cache
        builder.call(fn, [ptr, ir.Constant(i32, 0), ir.Constant(i32, 3), ir.Constant(i32, 1)])
        return context.get_dummy_value()

    return sig, codegen
