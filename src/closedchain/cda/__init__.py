"""The constraint dynamics algorithm (paper §3.2)."""

from closedchain.cda.algorithm import (
    CDAStep,
    ConstraintDynamicsResult,
    Restriction,
    constraint_dynamics,
)

__all__ = ["CDAStep", "ConstraintDynamicsResult", "Restriction", "constraint_dynamics"]
