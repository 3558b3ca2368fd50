"""closedchain: modelling, simulation and control of closed kinematic chains.

The approach of the paper "Modelling, simulation and control of a redundant
parallel robot using invariant manifolds": subsystems by Lagrange, closure
constraints kept as algebraic equations, the constraint forces read as
fictitious inputs, the constraint dynamics algorithm for the manifold N of
admissible states and a feedback that makes N invariant and attractive.
"""

__version__ = "0.1.0"
