"""The input-affine coupling control problem (paper §2.3, eqs. 15-18).

A descriptor system ``x1' = a11 + A12 x2 + B1 u``, ``0 = a21(x1)`` (eqs. 13-14)
is read as a control problem: the constraint forces ``x2`` become fictitious
inputs and the residuals ``y_c = c(x1) = a21(x1)`` fictitious outputs, so that

    x1' = a(x1) + B(x1) u_e,   u_e = [x2; u],   B = [A12  B1]     (17)
    y_c = c(x1)                                                   (18)

:class:`InputAffineSystem` holds ``a``, ``B`` and ``c`` as CasADi ``SX``
expressions of the state and of a parameter vector, so that Lie derivatives are
exact (algorithmic differentiation) and every derived quantity compiles into a
fast numerical function.  The robot is one producer of such a system; a user
builds one from their own sympy expressions with :meth:`InputAffineSystem.from_sympy`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from closedchain.errors import ModelError


@dataclass(frozen=True, eq=False)
class InputAffineSystem:
    """``x1' = a(x1) + B(x1) [x2; u]``, ``y_c = c(x1)`` (paper eqs. 17-18).

    Attributes
    ----------
    x : casadi.SX
        The state ``x1`` (column, dimension ``r = dim M``).
    a, B, c : casadi.SX
        Drift (``r``), input matrix (``r x (p_c + p)``, fictitious inputs first)
        and constraint outputs (``q_c``), functions of ``x`` and ``p``.
    n_fictitious : int
        ``p_c``, the number of fictitious inputs ``x2`` (the first columns of B).
    p : casadi.SX
        Parameter symbols; ``p_value`` their numerical values.
    n_coordinates : int or None
        For a mechanical system with ``x1 = [q; q']``, the number of coordinates
        (so that ``dof = dim N / 2``); ``None`` otherwise.
    extras : dict of casadi.SX
        Further named functions of ``x`` and ``p`` (energy, tips, ...).
    """

    x: ca.SX
    a: ca.SX
    B: ca.SX
    c: ca.SX
    n_fictitious: int
    p: ca.SX = field(default_factory=lambda: ca.SX(0, 1))
    p_value: np.ndarray = field(default_factory=lambda: np.zeros(0))
    state_names: tuple[str, ...] = ()
    fictitious_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    n_coordinates: int | None = None
    extras: Mapping[str, ca.SX] = field(default_factory=dict)
    name: str = "system"

    def __post_init__(self) -> None:
        n = self.x.numel()
        problems = []
        if self.a.shape != (n, 1):
            problems.append(f"a has shape {self.a.shape}, expected ({n}, 1)")
        if self.B.shape[0] != n:
            problems.append(f"B has {self.B.shape[0]} rows, expected {n}")
        if not 0 <= self.n_fictitious <= self.B.shape[1]:
            problems.append(f"n_fictitious={self.n_fictitious} outside 0..{self.B.shape[1]}")
        if self.c.shape[1] != 1:
            problems.append("c must be a column")
        if len(self.p_value) != self.p.numel():
            problems.append(f"{self.p.numel()} parameters but {len(self.p_value)} values")
        if problems:
            raise ModelError(f"invalid input-affine system '{self.name}': " + "; ".join(problems))
        defaults = {
            "state_names": tuple(f"x{i + 1}" for i in range(n)),
            "fictitious_names": tuple(f"x2_{i + 1}" for i in range(self.n_fictitious)),
            "input_names": tuple(f"u{i + 1}" for i in range(self.n_inputs)),
            "output_names": tuple(f"c{i + 1}" for i in range(self.n_constraints)),
        }
        for key, value in defaults.items():
            if not getattr(self, key):
                object.__setattr__(self, key, value)

    # --- dimensions -------------------------------------------------------
    @property
    def state_dim(self) -> int:
        """``r = dim M``."""
        return self.x.numel()

    @property
    def n_constraints(self) -> int:
        """``q_c``, the number of constraint outputs."""
        return self.c.numel()

    @property
    def n_inputs(self) -> int:
        """``p``, the number of true inputs ``u``."""
        return self.B.shape[1] - self.n_fictitious

    @property
    def A12(self) -> ca.SX:
        """Columns of ``B`` that belong to the fictitious inputs ``x2``."""
        return self.B[:, : self.n_fictitious]

    @property
    def B1(self) -> ca.SX:
        """Columns of ``B`` that belong to the true inputs ``u``."""
        return self.B[:, self.n_fictitious :]

    # --- numerics ---------------------------------------------------------
    def function(self, name: str, outputs: Sequence[ca.SX]) -> ca.Function:
        """A CasADi function ``(x, p) -> outputs``."""
        return ca.Function(name, [self.x, self.p], list(outputs))

    def evaluate(self, x: Any) -> dict[str, np.ndarray]:
        """``a``, ``B`` and ``c`` at a state (for inspection and tests, not hot paths)."""
        f = self.function("abc", [self.a, self.B, self.c])
        a, b, c = f(np.asarray(x, float), self.p_value)
        return {"a": np.array(a).ravel(), "B": np.array(b), "c": np.array(c).ravel()}

    # --- producers ----------------------------------------------------------
    @classmethod
    def from_sympy(
        cls,
        state: Sequence[Any],
        a: Any,
        A12: Any,
        B1: Any,
        c: Any,
        *,
        params: Mapping[Any, float] | None = None,
        n_coordinates: int | None = None,
        name: str = "system",
        extras: Mapping[str, Any] | None = None,
        input_names: Sequence[str] = (),
        fictitious_names: Sequence[str] = (),
        output_names: Sequence[str] = (),
    ) -> InputAffineSystem:
        """Build the coupling problem from sympy expressions (eqs. 13-18).

        ``a`` (r), ``A12`` (r x p_c), ``B1`` (r x p) and ``c`` (q_c) are sympy
        matrices in the symbols ``state`` and the keys of ``params`` (whose
        values become ``p_value``).  Any other free symbol is an error.
        """
        import sympy as sp

        from closedchain.descriptor.compile import sympy_to_casadi

        state = list(state)
        psyms = list(params or {})
        mats = [sp.Matrix(m) for m in (a, A12, B1, c)]
        r = len(state)
        mats[1] = mats[1] if mats[1].shape[0] else sp.zeros(r, 0)
        mats[2] = mats[2] if mats[2].shape[0] else sp.zeros(r, 0)
        allowed = set(state) | set(psyms)
        extra_items = {k: sp.Matrix([v]) if not hasattr(v, "shape") else sp.Matrix(v)
                       for k, v in (extras or {}).items()}
        from closedchain.mechanics.smooth import check_smooth

        for label, m in [("a", mats[0]), ("A12", mats[1]), ("B1", mats[2]), ("c", mats[3]),
                         *extra_items.items()]:
            check_smooth(m, f"{name}: {label}")
            free = m.free_symbols - allowed
            if free:
                raise ModelError(
                    f"{name}: {label} contains symbols {sorted(map(str, free))} that are "
                    "neither states nor parameters"
                )
        x = ca.SX.sym("x", r)
        p = ca.SX.sym("p", len(psyms))
        syms = state + psyms
        vals = ca.vertcat(x, p)
        conv = [sympy_to_casadi(m, syms, vals) for m in (*mats, *extra_items.values())]
        a_sx, a12_sx, b1_sx, c_sx = conv[:4]
        return cls(
            x=x,
            a=a_sx,
            B=ca.horzcat(a12_sx, b1_sx) if (a12_sx.numel() + b1_sx.numel()) else ca.SX(r, 0),
            c=c_sx,
            n_fictitious=mats[1].shape[1],
            p=p,
            p_value=np.array([float(v) for v in (params or {}).values()]),
            state_names=tuple(str(s) for s in state),
            n_coordinates=n_coordinates,
            extras=dict(zip(extra_items, conv[4:], strict=True)),
            name=name,
            input_names=tuple(input_names),
            fictitious_names=tuple(fictitious_names),
            output_names=tuple(output_names),
        )

    @classmethod
    def mechanical(
        cls,
        q: ca.SX,
        dq: ca.SX,
        mass_blocks: Sequence[tuple[slice, ca.SX]],
        C: ca.SX,
        G_F: ca.SX,
        G_tau: ca.SX,
        c: ca.SX,
        **kw: Any,
    ) -> InputAffineSystem:
        """The state-space form (11)-(12) of ``M q'' + C = G_F F + G_tau tau``, ``0 = c(q)``.

        ``M`` is given block-diagonally as ``(rows, M_block)`` pairs; ``M^-1`` is
        never formed: each block's linear solve is part of the expression graph
        (a QR solve evaluated numerically at run time).
        """
        rhs = ca.horzcat(-C, G_F, G_tau)
        parts = [ca.solve(block, rhs[rows, :]) for rows, block in mass_blocks]
        sol = ca.vertcat(*parts)
        n = q.numel()
        zero = ca.SX(n, rhs.shape[1] - 1)
        a = ca.vertcat(dq, sol[:, 0])
        B = ca.vertcat(zero, sol[:, 1:])
        return cls(
            x=ca.vertcat(q, dq), a=a, B=B, c=c, n_fictitious=G_F.shape[1],
            n_coordinates=n, **kw,
        )
