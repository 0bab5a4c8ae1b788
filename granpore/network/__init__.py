"""Pore-unit network: regular triangulation of a sphere packing and its pore geometry."""

from .core import NetworkError, PoreNetwork

__all__ = ["NetworkError", "PoreNetwork"]
