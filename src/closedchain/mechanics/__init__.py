"""Mechanisms: the currency between the producers and the algorithm (design.md)."""

from closedchain.mechanics.mechanism import POSITION, VELOCITY, Mechanism, SymbolTable

__all__ = ["POSITION", "VELOCITY", "Mechanism", "SymbolTable"]
