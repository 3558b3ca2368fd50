"""The coupling feedback of a redundant (overconstrained) closure (paper §3.3-3.4).

With redundant closures -- a parallelogram with a third parallel link, a
parallel robot with more closures than it needs -- the constraint Jacobian has
constant rank ``r < q_c`` on N: ``q_c - r`` closure equations hold wherever the
others do.  Which ones are independent changes along the motion (in the
parallelogram, the redundant direction follows the cranks), so no fixed subset
serves a whole run.  The feedback therefore keeps every closure's chain
``c_j, c_j', ..., c_j^(rho_j - 1)`` and chooses, at every evaluation, ``r``
independent chain tops by a pivoted Cholesky factorisation of ``A A^T``
(``A = M_B1`` over all tops; each pivot the row farthest from the span of the
rows chosen before, measured scale-free).  With ``W`` the 0/1 selection:

    (W A A^T W + I - W) y = W (v - M_a - M_B2 u),    x2 = A^T W y

which is the minimum-norm solution of the selected rows of eq. (24).  On N the
closures are consistent, so the selected rows have the same solutions as all
rows: the constraint forces are the minimum-norm ones whatever the selection,
and the vector field does not depend on it.  Off N the selected residuals obey
their placed poles.  The smallest pivot ratio is the coupling's health.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from closedchain.cda.algorithm import ConstraintDynamicsResult, _rank
from closedchain.errors import RankConditionError


def all_chains(cda: ConstraintDynamicsResult) -> list[list[ca.SX]]:
    """For every constraint output ``c_j``: ``[c_j, L_a c_j, ...]`` up to its chain top.

    The independent constraints' chains are the algorithm's restrictions; a
    redundant constraint's chain is differentiated along ``a`` until the
    fictitious inputs reach it (its relative degree), checked at the
    algorithm's sample points.
    """
    s = cda.system
    pc = s.n_fictitious
    by_constraint: dict[int, list[ca.SX]] = {}
    for r in cda.restrictions:
        by_constraint.setdefault(r.constraint, []).append(r.expr)
    longest = max((len(v) for v in by_constraint.values()), default=1)
    chains = []
    for j in range(s.n_constraints):
        if j in by_constraint:
            chains.append(by_constraint[j])
            continue
        chain = [s.c[j]]
        for _ in range(longest + 1):
            row = ca.mtimes(ca.jacobian(chain[-1], s.x), s.B[:, :pc])
            f = ca.Function("row", [s.x, s.p], [row])
            if any(np.max(np.abs(np.array(f(pt, s.p_value))), initial=0.0) > 0.0
                   for pt in cda.points):
                break
            chain.append(ca.mtimes(ca.jacobian(chain[-1], s.x), s.a))
        else:
            raise RankConditionError(
                f"the redundant constraint {s.output_names[j]} is not reached by the "
                "constraint forces", step=cda.k_star, what="redundant chain")
        chains.append(chain)
    return chains


def pivot_selection(gram: ca.SX, r: int, scale: np.ndarray) -> tuple[list[ca.SX], ca.SX]:
    """0/1 weights of ``r`` pivots of the PSD matrix ``gram`` and the smallest pivot ratio.

    Each step picks the row with the largest Schur-complement diagonal in the
    fixed units ``scale`` (typical row norms: rows that are small only because
    their terms cancel are not chosen, their right-hand side would carry the
    cancellation's round-off), then eliminates it.  The health is the smallest
    chosen Schur diagonal relative to the row's own diagonal: 0 when a chosen
    row lies in the span of the rows chosen before it.
    """
    n = gram.shape[0]
    diag0 = [ca.fmax(gram[i, i], 1e-300) for i in range(n)]
    units = [max(float(v) ** 2, 1e-300) for v in scale]
    schur = ca.SX(gram)
    weights = [ca.SX(0) for _ in range(n)]
    health = ca.SX(1)
    for _ in range(r):
        scores = [ca.if_else(weights[i] > 0.5, -1.0, schur[i, i] / units[i]) for i in range(n)]
        onehot = []
        for i in range(n):
            e = ca.SX(1)
            for j in range(n):
                if j < i:
                    e = e * (scores[i] > scores[j])
                elif j > i:
                    e = e * (scores[i] >= scores[j])
            onehot.append(e)
        ratio = sum((onehot[i] * schur[i, i] / diag0[i] for i in range(n)), ca.SX(0))
        health = ca.fmin(health, ratio)
        d = ca.fmax(sum((onehot[i] * schur[i, i] for i in range(n)), ca.SX(0)), 1e-300)
        col = sum((onehot[i] * schur[:, i] for i in range(n)), ca.SX(n, 1))
        schur = schur - ca.mtimes(col, col.T) / d
        weights = [weights[i] + onehot[i] for i in range(n)]
    return weights, health


def redundant_feedback(cda: ConstraintDynamicsResult, chain_poles: list[tuple[float, ...]],
                       chains: list[list[ca.SX]]) -> dict[str, Any]:
    """``r11``, ``f1``, the selection health and the pieces (see the module text)."""
    from closedchain.feedback.coupling import characteristic_coefficients

    s = cda.system
    pc = s.n_fictitious
    tops = ca.vertcat(*[ch[-1] for ch in chains])
    jt = ca.jacobian(tops, s.x)
    ma = ca.mtimes(jt, s.a)
    mb = ca.mtimes(jt, s.B)
    a_mat, mb2 = mb[:, :pc], mb[:, pc:]
    r = s.n_constraints - cda.n_redundant_constraints
    check = ca.Function("a", [s.x, s.p], [a_mat])
    norms = []
    assert cda.on_points is not None  # constraint_dynamics always records the points on N
    for pt in cda.on_points:  # on N: off it the closures are not redundant
        val = np.array(check(pt, s.p_value))
        norms.append(np.linalg.norm(val, axis=1))
        rk = _rank(val, cda.rank_tol)
        if rk != r:
            raise RankConditionError(
                f"M_B1 over all constraint chains has rank {rk} on N, expected {r} (the "
                "independent constraints) at a checked point (paper §3.4)",
                step=cda.k_star, what="rank M_B1", rank=rk, expected=r, point=pt)
    alpha = ca.SX.sym("alpha", sum(len(ch) for ch in chains))
    alpha_value = np.concatenate([characteristic_coefficients(pl) for pl in chain_poles])
    v, pos = [], 0
    for ch in chains:
        v.append(-ca.sum1(ca.vertcat(*[alpha[pos + lvl] * e for lvl, e in enumerate(ch)])))
        pos += len(ch)
    rhs = ca.horzcat(ca.vertcat(*v) - ma, -mb2)
    gram = ca.mtimes(a_mat, a_mat.T)
    scale = np.mean(norms, axis=0)
    weights, health = pivot_selection(gram, r, np.where(scale > 0, scale, 1.0))
    w = ca.vertcat(*weights)
    sel = ca.diag(w)
    system = ca.mtimes(ca.mtimes(sel, gram), sel) + ca.diag(1 - w)
    y = ca.solve(system, ca.mtimes(sel, rhs))
    sol = ca.mtimes(a_mat.T, ca.mtimes(sel, y))
    return {"r11": sol[:, 0], "f1": sol[:, 1:], "alpha": alpha, "alpha_value": alpha_value,
            "MB1": a_mat, "health": health}
