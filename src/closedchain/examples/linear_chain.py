"""A linear descriptor system whose inputs reach the constraint at its third derivative.

States ``x_1 ... x_n`` (``n >= 4``), one fictitious input ``lambda`` (``x2`` of
paper eq. 13), one true input ``u`` and the constraint ``0 = c = x_1``:

    x_1' = x_2
    x_2' = x_3
    x_3' = -x_1 - 2 x_2 - 3 x_3 + x_4 + lambda + u
    x_i' = x_{i+1}                                          (4 <= i < n)
    x_n' = x_1 - (x_4 + ... + x_n) + u

``lambda`` and ``u`` enter only ``x_3'``, so they first appear in ``c''' ``.
The constraint dynamics algorithm (paper §3.2) therefore runs

* step 0: ``phi = x_1``;
* step 1: ``M_B^1 = 0`` (rank 0), ``psi_1 = x_2``: new restriction ``c' = x_2``;
* step 2: ``M_B^2 = 0`` (rank 0), ``psi_2 = (x_2, x_3)``: ``x_2`` vanishes on
  ``N^1``, ``x_3`` does not: new restriction ``c'' = x_3``;
* step 3: ``M_B^3`` has the single non-zero row ``(1, 1)`` of ``c''`` (rank 1),
  the remaining rows of ``M_a^3`` are ``(x_2, x_3)``, zero on ``N^2``: done,

``k* = 3``, ranks ``0, 0, 1``, ``dim N = n - 3`` and one free input.  On N the
coupling feedback gives ``lambda = -x_4 - u``.

Run ``python -m closedchain.examples.linear_chain`` for the report.
"""

from __future__ import annotations

import numpy as np

from closedchain.descriptor.system import InputAffineSystem

__all__ = ["linear_chain_matrices", "linear_chain_system", "main"]


def linear_chain_matrices(n: int = 5) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(A, b_lambda, b_u, c)`` with ``x' = A x + b_lambda lambda + b_u u`` and ``c^T x = 0``."""
    if int(n) != n or n < 4:
        raise ValueError(f"linear_chain: n must be an integer >= 4, got {n!r}")
    n = int(n)
    A = np.zeros((n, n))
    A[0, 1] = 1.0
    A[1, 2] = 1.0
    A[2, :4] = [-1.0, -2.0, -3.0, 1.0]
    for i in range(3, n - 1):
        A[i, i + 1] = 1.0
    A[n - 1, 0] += 1.0
    A[n - 1, 3:] -= 1.0
    b_lam = np.zeros(n)
    b_lam[2] = 1.0
    b_u = np.zeros(n)
    b_u[2] = 1.0
    b_u[n - 1] = 1.0
    c = np.zeros(n)
    c[0] = 1.0
    return A, b_lam, b_u, c


def linear_chain_system(n: int = 5) -> InputAffineSystem:
    """The chain above as an input-affine coupling problem (state ``x_1 ... x_n``)."""
    import sympy as sp

    A, b_lam, b_u, c = linear_chain_matrices(n)
    x = sp.Matrix(sp.symbols(f"x1:{n + 1}", real=True))
    to_sym = sp.nsimplify  # exact small integers
    a = sp.Matrix(A.shape[0], A.shape[1], [to_sym(v) for v in A.ravel()]) * x
    return InputAffineSystem.from_sympy(
        list(x),
        a,
        sp.Matrix([to_sym(v) for v in b_lam]),
        sp.Matrix([to_sym(v) for v in b_u]),
        sp.Matrix([sum(to_sym(ci) * xi for ci, xi in zip(c, x, strict=True))]),
        name=f"linear chain (n = {n})",
        fictitious_names=("lambda",),
        input_names=("u",),
        output_names=("c",),
    )


def main() -> None:
    """Run the constraint dynamics algorithm on the chain and print the report."""
    from closedchain.cda.algorithm import constraint_dynamics

    system = linear_chain_system()
    result = constraint_dynamics(system, np.zeros(system.state_dim), spread=1.0)
    print(result.text())


if __name__ == "__main__":  # pragma: no cover
    main()
