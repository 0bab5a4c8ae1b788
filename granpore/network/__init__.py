"""Pore-unit network: regular triangulation of a sphere packing and its pore geometry."""

from .core import NetworkError, PoreNetwork


def build_network(packing, **kw):
    """See `granpore.network.build.build_network`."""
    from .build import build_network as _b

    return _b(packing, **kw)


def network_summary(network, packing=None):
    """See `granpore.network.build.network_summary`."""
    from .build import network_summary as _s

    return _s(network, packing)


__all__ = ["NetworkError", "PoreNetwork", "build_network", "network_summary"]
