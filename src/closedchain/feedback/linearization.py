"""Exact input-output linearization on the manifold N (paper §3.5, eqs. 27-28).

The closed loop of the coupling feedback, ``x1' = a_cl(x1) + B_cl(x1) u``
(eq. 25 with ``u~ = u``), is controlled through outputs

* ``h(x1)`` with relative degree ``rho >= 1`` (e.g. the tip of arm 1, eq. 27,
  ``rho = 2``): ``y^(rho) = L_a^rho h + L_B L_a^(rho-1) h u``;
* ``k^T u`` with relative degree 0 (e.g. the prestress ``y3 = tau1 + tau2 +
  tau3``, eq. 28).

Stacking the rows gives the decoupling matrix ``D(x1)`` and ``D u = v - b``
with ``v_i = y_ref^(rho) - sum_j kappa_j (y^(j) - y_ref^(j))``, so every
tracking error obeys ``e^(rho) + kappa_(rho-1) e^(rho-1) + ... + kappa_0 e = 0``
(poles chosen by the user, default -5, robot.md).  Relative degrees are
computed, not assumed: Lie derivatives by algorithmic differentiation, tested
for being identically zero at the algorithm's sample points.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import cast

import casadi as ca
import numpy as np

from closedchain.errors import ModelError
from closedchain.feedback.coupling import (
    CouplingFeedback,
    _split_poles,
    characteristic_coefficients,
)


@dataclass(frozen=True)
class Output:
    """One controlled output: ``h(x1)``, or ``k^T u`` (relative degree 0).

    ``feedthrough`` gives constant weights ``k`` (the paper's
    ``y3 = tau1 + tau2 + tau3``); ``row`` and ``offset`` a state-dependent
    one, ``y = row(x1) u + offset(x1)``.
    """

    name: str
    h: ca.SX | None = field(default=None, repr=False)
    feedthrough: tuple[float, ...] | None = None
    row: ca.SX | None = field(default=None, repr=False)
    offset: ca.SX | None = field(default=None, repr=False)

    @property
    def direct(self) -> bool:
        """Whether the output depends on the inputs directly (relative degree 0)."""
        return self.feedthrough is not None or self.row is not None


@dataclass(frozen=True, eq=False)
class IOLinearization:
    """The linearizing controller ``u = D^-1 (v - b)`` on the closed loop (25).

    ``w`` is the reference vector: for each output ``y_ref, y_ref', ...,
    y_ref^(rho)`` (just ``y_ref`` for relative degree 0); ``kappa`` the
    tracking coefficients (a function input; ``kappa_value`` their values).
    """

    feedback: CouplingFeedback
    outputs: tuple[Output, ...]
    relative_degrees: tuple[int, ...]
    poles: tuple[tuple[float, ...], ...]
    w: ca.SX = field(repr=False)
    kappa: ca.SX = field(repr=False)
    kappa_value: np.ndarray
    u: ca.SX = field(repr=False)
    D: ca.SX = field(repr=False)
    y: ca.SX = field(repr=False)  # the outputs' values (x-part for rho >= 1)

    @property
    def n_reference(self) -> int:
        return self.w.numel()

    @property
    def zero_dynamics_dim(self) -> int:
        """``dim N - sum rho``: 0 means no zero dynamics on N."""
        return self.feedback.cda.manifold_dim - sum(self.relative_degrees)

    @cached_property
    def decoupling_function(self) -> ca.Function:
        """``(x, w, p, alpha, kappa) -> D``, the decoupling matrix (made once)."""
        fb = self.feedback
        s = fb.system
        return ca.Function("d", [s.x, self.w, s.p, fb.alpha, self.kappa], [self.D])


def _is_zero(expr: ca.SX, x: ca.SX, p: ca.SX, p_value: np.ndarray, points: np.ndarray) -> bool:
    if expr.is_zero() or ca.SX(ca.simplify(expr)).is_zero():
        return True
    f = ca.Function("z", [x, p], [expr])
    vals = [np.max(np.abs(np.array(f(pt, p_value)))) for pt in points]
    scale = max(1.0, max(vals))
    return max(vals) <= 1e-10 * scale


def io_linearization(
    feedback: CouplingFeedback,
    outputs: Sequence[Output],
    poles: Sequence[float] = (-5.0, -5.0),
) -> IOLinearization:
    """Design the exact input-output linearization (paper §3.5).

    Raises
    ------
    ModelError
        If the number of outputs differs from the number of inputs, or an
        output has no finite relative degree.
    """
    s = feedback.system
    x, p = s.x, s.p
    pts = feedback.cda.points
    if len(outputs) != s.n_inputs:
        raise ModelError(
            f"the controller needs as many outputs as inputs: {len(outputs)} outputs "
            f"({', '.join(o.name for o in outputs)}) for {s.n_inputs} inputs"
        )
    rows: list[ca.SX] = []
    bs: list[list[ca.SX]] = []
    rhos: list[int] = []
    ys: list[ca.SX] = []
    for out in outputs:
        if out.feedthrough is not None:
            k = ca.DM(np.asarray(out.feedthrough, float)).T
            if k.numel() != s.n_inputs:
                raise ModelError(f"output {out.name}: {k.numel()} weights for {s.n_inputs} inputs")
            rows.append(ca.SX(k))
            bs.append([])
            rhos.append(0)
            ys.append(ca.SX(0))
            continue
        if out.row is not None:
            row = ca.reshape(out.row, 1, out.row.numel())
            if row.numel() != s.n_inputs:
                raise ModelError(f"output {out.name}: {row.numel()} weights for {s.n_inputs} "
                                 "inputs")
            rows.append(row)
            bs.append([out.offset if out.offset is not None else ca.SX(0)])
            rhos.append(0)
            ys.append(ca.SX(0))
            continue
        # h is None only for an output never bound to an expression: casadi rejects it below
        h = cast(ca.SX, out.h)
        lie = [h]
        for _ in range(s.state_dim):
            grad = ca.jacobian(lie[-1], x)
            lb = ca.mtimes(grad, feedback.B_cl)
            if not _is_zero(lb, x, p, s.p_value, pts):
                rows.append(lb)
                lie.append(ca.mtimes(grad, feedback.a_cl))
                break
            lie.append(ca.mtimes(grad, feedback.a_cl))
        else:
            raise ModelError(f"output {out.name} has no finite relative degree")
        rhos.append(len(lie) - 1)
        bs.append(lie)
        ys.append(h)
    split = _split_poles(poles, [r for r in rhos if r], "tracking")
    chain_poles = [split.pop(0) if r else () for r in rhos]
    kappa_value = np.concatenate(
        [characteristic_coefficients(pl) for pl in chain_poles if pl] or [np.zeros(0)]
    )
    kappa = ca.SX.sym("kappa", len(kappa_value))
    w = ca.SX.sym("w", sum(r + 1 for r in rhos))
    v, b = [], []
    iw = ik = 0
    for rho, lie in zip(rhos, bs, strict=True):
        if rho == 0:
            v.append(w[iw])
            b.append(lie[0] if lie else ca.SX(0))
            iw += 1
            continue
        acc = w[iw + rho]
        for j in range(rho):
            acc = acc - kappa[ik + j] * (lie[j] - w[iw + j])
        v.append(acc)
        b.append(lie[rho])
        iw += rho + 1
        ik += rho
    D = ca.vertcat(*rows)
    u = ca.solve(D, ca.vertcat(*v) - ca.vertcat(*b))
    return IOLinearization(
        feedback=feedback,
        outputs=tuple(outputs),
        relative_degrees=tuple(rhos),
        poles=tuple(chain_poles),
        w=w,
        kappa=kappa,
        kappa_value=kappa_value,
        u=u,
        D=D,
        y=ca.vertcat(*ys),
    )


def hadamard_ratio(m: ca.SX) -> ca.SX:
    """``|det m| / prod ||row_i||`` in [0, 1]: 0 for a singular matrix (a cheap health check)."""
    norms = [ca.norm_2(m[i, :]) for i in range(m.shape[0])]
    prod = norms[0]
    for nrm in norms[1:]:
        prod = prod * nrm
    return ca.fabs(ca.det(m)) / ca.fmax(prod, 1e-300)
