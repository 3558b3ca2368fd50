"""Smoothness of model expressions: what the algorithm can differentiate.

The constraint dynamics algorithm takes Lie derivatives of the model's
functions (paper §3.2); a non-smooth function (``sign``, ``Abs``,
``Piecewise``, ...) has no derivative at its kinks, and CasADi cannot take
some of them at all.  Each is refused with one :class:`ModelError` that names
the expression.
"""

from __future__ import annotations

from typing import Any

from closedchain.errors import ModelError


def _non_smooth_classes() -> tuple[type, ...]:
    import sympy as sp

    return (sp.Abs, sp.sign, sp.Piecewise, sp.Heaviside, sp.DiracDelta, sp.Min, sp.Max,
            sp.floor, sp.ceiling, sp.frac, sp.Mod, sp.re, sp.im, sp.arg, sp.conjugate)


def non_smooth_part(expr: Any) -> Any | None:
    """The first non-smooth sub-expression of a sympy expression, or None."""
    atoms = getattr(expr, "atoms", None)
    if atoms is None:
        return None
    found = atoms(*_non_smooth_classes())
    if not found:
        return None
    return sorted(found, key=lambda e: (len(str(e)), str(e)))[0]


def check_smooth(expr: Any, where: str) -> None:
    """Raise ModelError naming the first non-smooth part of ``expr`` (``where`` says whose)."""
    bad = non_smooth_part(expr)
    if bad is not None:
        raise ModelError(
            f"{where}: the non-smooth expression {bad} cannot be used: the constraint dynamics "
            "algorithm differentiates the model (write a smooth approximation, e.g. "
            "tanh(v/eps) instead of sign(v), sqrt(v**2 + eps**2) instead of Abs(v))"
        )
