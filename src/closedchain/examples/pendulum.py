"""A planar pendulum in Cartesian coordinates as a coupling control problem.

A particle of mass ``m`` at ``(x, y)`` hangs on a massless rod of length ``L``
from the origin, under gravity ``g`` along ``-e_y``.  The rod is not modelled
by an angle but kept as the holonomic constraint

    c(x1) = (x^2 + y^2 - L^2) / 2 = 0,

whose gradient is ``(x, y)``.  The rod force on the particle is
``-lambda * (x, y)``; ``lambda`` (force per unit length, ``lambda L`` is the
rod's tension) is the fictitious input ``x2`` (paper eqs. 13-18):

    x'  = dx,                 y'  = dy,
    dx' = -lambda x / m,      dy' = -lambda y / m - g.

There is no true input (``p = 0``).  The constraint dynamics algorithm finds
``k* = 2`` (restrictions ``c`` and ``c' = x dx + y dy``; ``lambda`` reaches
``c''``), so ``dim N = 4 - 2 = 2``: one mechanical degree of freedom.  On N the
rod force is ``lambda = m (dx^2 + dy^2 - g y) / L^2``.

Run ``python -m closedchain.examples.pendulum`` for the report.
"""

from __future__ import annotations

import numpy as np

from closedchain.descriptor.system import InputAffineSystem

__all__ = ["consistent_state", "main", "pendulum_system"]


def pendulum_system(m: float = 1.0, L: float = 1.0, g: float = 9.81) -> InputAffineSystem:
    """The Cartesian pendulum ``(x, y, dx, dy)`` with the rod force ``lambda`` as ``x2``.

    Parameters
    ----------
    m, L, g : float
        Mass, rod length and gravity (``g`` acts along ``-e_y``).

    Returns
    -------
    InputAffineSystem
        State ``(x, y, dx, dy)``, one fictitious input ``lambda``, no true
        input, one constraint output ``c = (x^2 + y^2 - L^2) / 2``.
    """
    import sympy as sp

    x, y, dx, dy = sp.symbols("x y dx dy", real=True)
    ms, ls, gs = sp.symbols("m L g", positive=True)
    a = sp.Matrix([dx, dy, 0, -gs])
    a12 = sp.Matrix([0, 0, -x / ms, -y / ms])
    b1 = sp.zeros(4, 0)
    c = sp.Matrix([(x**2 + y**2 - ls**2) / 2])
    energy = ms * (dx**2 + dy**2) / 2 + ms * gs * y
    return InputAffineSystem.from_sympy(
        [x, y, dx, dy],
        a,
        a12,
        b1,
        c,
        params={ms: float(m), ls: float(L), gs: float(g)},
        n_coordinates=2,
        name="Cartesian pendulum",
        extras={"E": energy},
        fictitious_names=("lambda",),
        output_names=("c",),
    )


def consistent_state(theta: float, omega: float, L: float = 1.0) -> np.ndarray:
    """The state on N for the angle ``theta`` from the downward vertical and rate ``omega``."""
    s, c = np.sin(theta), np.cos(theta)
    return np.array([L * s, -L * c, L * omega * c, L * omega * s])


def main() -> None:
    """Run the constraint dynamics algorithm on the pendulum and print the report."""
    from closedchain.cda.algorithm import constraint_dynamics

    system = pendulum_system()
    result = constraint_dynamics(system, consistent_state(0.3, 0.0), spread=0.1)
    print(result.text())


if __name__ == "__main__":  # pragma: no cover
    main()
