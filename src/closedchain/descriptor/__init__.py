"""Descriptor systems and the input-affine coupling control problem (paper §2.2-2.3)."""

from closedchain.descriptor.system import InputAffineSystem

__all__ = ["InputAffineSystem"]
