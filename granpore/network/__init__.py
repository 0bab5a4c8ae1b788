"""Pore-unit network: regular triangulation of a sphere packing and its pore geometry.

`build_network(packing, ...)` builds a `PoreNetwork`; `network_summary` gives the CLI summary;
`merge_pores(network, criterion)` merges the units that split one pore (network/merge.py).
Both load their module on first use (numba kernels compile or load from cache then), so
`import granpore.network` stays light; they are the functions themselves, with their own
signature and docstring.
"""

from .core import NetworkError, PoreNetwork

_LAZY = {"build_network": "build", "network_summary": "build", "merge_pores": "merge"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + list(_LAZY))


__all__ = ["NetworkError", "PoreNetwork", "build_network", "merge_pores", "network_summary"]
