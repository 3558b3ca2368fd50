"""The coupling feedback ``u_e = r(x1) + f(x1) u~`` (paper eqs. 19-26).

From the result of the constraint dynamics algorithm:

* **invariance and attraction** (eqs. 22, 24): each constraint ``c_j`` with its
  chain of restrictions ``c_j, c_j', ..., c_j^(rho_j - 1)`` gets ``rho_j`` poles;
  the rows ``I`` of ``M_B^{k*}`` (the chain tops) are solved for
  ``M_a[I] + M_B[I] r = -sum_l alpha_jl c_j^(l)``, so every residual obeys
  ``c_j^(rho) + alpha_j,rho-1 c_j^(rho-1) + ... + alpha_j0 c_j = 0`` exactly,
  everywhere in the state space (the restrictions are pure time derivatives);
* **recovery of the original dynamics on N** (§3.4, eq. 26): ``r21 = 0`` (the
  true inputs are not used to keep N), which needs ``M_B1[I]`` (the fictitious
  inputs' columns) square and regular; then ``r11 = M_B1[I]^-1 (v - M_a[I])``;
* **feedforward** (eq. 23): ``f = [f1; I]`` with ``M_B1[I] f1 + M_B2[I] = 0``,
  so ``u~ = u`` on N;
* the **joint forces** are the fictitious inputs ``x2 = r11(x1) + f1(x1) u``.

No inverse is formed: the small linear solve with ``M_B1[I]`` is part of the
expression graph, compiled and evaluated numerically at run time.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from closedchain.cda.algorithm import ConstraintDynamicsResult, _fmt_point, _rank
from closedchain.errors import RankConditionError, SettingsError


def characteristic_coefficients(poles: Sequence[float]) -> np.ndarray:
    """``alpha`` with ``prod (s - lambda_i) = s^n + alpha[n-1] s^(n-1) + ... + alpha[0]``."""
    coeffs = np.real(np.poly(np.asarray(poles, dtype=complex)))  # [1, a_{n-1}, ..., a_0]
    return coeffs[1:][::-1].copy()


def expand_poles(poles: Sequence[float], order: int, what: str = "coupling") -> tuple[float, ...]:
    """``order`` poles from a user's list: one value repeated, or exactly ``order`` values."""
    poles = check_poles(poles, f"{what}_poles")
    if len(poles) == order:
        return poles
    if len(set(poles)) == 1:
        return (poles[0],) * order
    raise SettingsError(
        f"{what}_poles = {list(poles)} does not fit a chain of order {order}: give one "
        f"value (used for all), {order} values (one per level) or one per level of every "
        "chain"
    )


def check_poles(poles: Any, name: str) -> tuple[float, ...]:
    """Poles as floats: a non-empty sequence of finite negative numbers (stable), else a
    :class:`SettingsError` naming ``name``."""
    import math

    try:
        values = tuple(float(p) for p in poles)
    except (TypeError, ValueError):
        raise SettingsError(f"{name} = {poles!r}: give a list of negative numbers") from None
    if not values or not all(math.isfinite(p) and p < 0 for p in values):
        raise SettingsError(f"{name} = {list(values)}: every pole must be a finite negative "
                            "number (the residuals must decay)")
    return values


def _split_poles(poles: Sequence[float], orders: Sequence[int], what: str) -> list[tuple]:
    """Poles per chain: one list for every chain, or all of them in chain order.

    ``poles`` may hold one value (all poles there), one value per level of the
    longest chain (a shorter chain, e.g. a velocity-level constraint's, takes
    the first ones), or ``sum(orders)`` values (e.g. "all eight coupling poles",
    chain after chain).
    """
    poles = check_poles(poles, f"{what}_poles")  # every form: finite, negative
    if len(poles) == sum(orders) and len(set(orders)) > 0 and len(poles) != max(orders):
        out, pos = [], 0
        for order in orders:
            out.append(poles[pos : pos + order])
            pos += order
        return out
    longest = max(orders, default=0)
    if len(poles) == longest and len(set(poles)) > 1:
        return [poles[:order] for order in orders]
    return [expand_poles(poles, order, what) for order in orders]


@dataclass(frozen=True, eq=False)
class CouplingFeedback:
    """``u_e = r(x1) + f(x1) u~`` for simulation on the attractive manifold N.

    Attributes
    ----------
    cda : ConstraintDynamicsResult
    chains : tuple of tuple of int
        Restriction indices of each constraint's chain, lowest derivative first.
    poles : tuple of tuple of float
        The poles placed on each chain.
    alpha : casadi.SX
        Symbols of the characteristic coefficients (a function input, so that
        compiled code serves any poles); ``alpha_value`` their values.
    r11, f1 : casadi.SX
        ``x2 = r11 + f1 u`` (the joint forces).
    MB1 : casadi.SX
        ``M_B1`` on the chain tops, the matrix solved for ``r11`` (``J M^-1 J^T``
        for the robot); its conditioning is the coupling's health.
    a_cl, B_cl : casadi.SX
        The closed loop ``x1' = a_cl + B_cl u`` (eq. 25 with ``u~ = u``).
    """

    cda: ConstraintDynamicsResult
    chains: tuple[tuple[int, ...], ...]
    poles: tuple[tuple[float, ...], ...]
    alpha: ca.SX = field(repr=False)
    alpha_value: np.ndarray
    r11: ca.SX = field(repr=False)
    f1: ca.SX = field(repr=False)
    a_cl: ca.SX = field(repr=False)
    B_cl: ca.SX = field(repr=False)
    MB1: ca.SX = field(repr=False)  # the chain tops' fictitious-input block (J M^-1 J^T)
    #: redundant closures: the smallest pivot ratio of the run-time selection of the
    #: independent chain tops (closedchain.feedback.redundant); None otherwise
    selection_health: ca.SX | None = field(default=None, repr=False)

    @property
    def redundant(self) -> bool:
        """Whether the constraint forces are the minimum-norm ones of a redundant closure."""
        return self.selection_health is not None

    @property
    def system(self):
        return self.cda.system

    @cached_property
    def mb1_function(self) -> ca.Function:
        """``(x, p) -> M_B1`` (``J M^-1 J^T`` at the chain tops): conditions, health, atlas."""
        s = self.system
        return ca.Function("mb1", [s.x, s.p], [self.MB1])

    @cached_property
    def _forces(self) -> ca.Function:
        s = self.system
        u = ca.SX.sym("u", s.n_inputs)
        return ca.Function("joint_forces", [s.x, u, s.p, self.alpha],
                           [self.r11 + ca.mtimes(self.f1, u)])

    @cached_property
    def _vector_field(self) -> ca.Function:
        s = self.system
        u = ca.SX.sym("u", s.n_inputs)
        return ca.Function("closed_loop", [s.x, u, s.p, self.alpha],
                           [self.a_cl + ca.mtimes(self.B_cl, u)])

    def joint_forces(self, x: Any, u: Any) -> np.ndarray:
        """``x2 = r11(x1) + f1(x1) u``: the constraint (joint) forces."""
        s = self.system
        out = self._forces(np.asarray(x, float), np.asarray(u, float), s.p_value,
                           self.alpha_value)
        return np.array(out).ravel()

    def vector_field(self, x: Any, u: Any) -> np.ndarray:
        """The closed loop ``x1' = a + B r + B f u`` (eq. 25), for inspection and tests."""
        s = self.system
        out = self._vector_field(np.asarray(x, float), np.asarray(u, float), s.p_value,
                                 self.alpha_value)
        return np.array(out).ravel()


def coupling_feedback(
    cda: ConstraintDynamicsResult, poles: Sequence[float] = (-25.0, -25.0)
) -> CouplingFeedback:
    """Design the coupling feedback (eqs. 19-26) from the algorithm's result.

    Parameters
    ----------
    cda : ConstraintDynamicsResult
    poles : sequence of float
        Poles of every constraint's error dynamics: one value (used for every
        derivative level), one per level of the chains (default ``-25, -25``:
        ``c'' + 50 c' + 625 c = 0``, robot.md) or all of them, chain after chain
        (eight for the default robot).

    For a redundant closure (``cda.n_redundant_constraints > 0``) every closure
    keeps its chain and the independent chain tops are chosen at run time; the
    forces are the minimum-norm solution (:mod:`closedchain.feedback.redundant`).
    Every other solution differs from it by forces with ``G^T dlambda = 0`` that
    do no work and leave the motion unchanged (statically indeterminate).

    Raises
    ------
    RankConditionError
        If the structure of §3.3-3.4 is not there: a restriction that is not a
        pure time derivative of its constraint (pole placement impossible by
        this construction), a chain top whose row of ``M_B^{k*}`` is not among
        the independent ones, or ``M_B1`` (fictitious-input columns) not square
        and regular at the checked points.
    """
    s = cda.system
    restr = cda.restrictions
    for r in restr:
        if not r.pure:
            raise RankConditionError(
                f"restriction '{r.name}' (step {r.level}) is not a pure time derivative of "
                "its constraint: attractivity by pole placement (paper §3.3) is not possible "
                "with this construction", step=r.level, what="chain structure",
            )
    chains = []
    for root in (r for r in restr if r.level == 0):
        chain = [root.index]
        while True:
            children = [r.index for r in restr if r.parent == chain[-1]]
            if not children:
                break
            chain.append(children[0])
        chains.append(tuple(chain))
    tops = sorted(ch[-1] for ch in chains)
    if tops != sorted(cda.top_rows):
        raise RankConditionError(
            "the independent rows of M_B^{k*} are not the tops of the constraint chains: "
            "some constraint's highest restriction is not reached independently by the "
            "inputs (paper §3.3)", step=cda.k_star, what="rows of M_B",
        )
    pc = s.n_fictitious
    if cda.n_redundant_constraints > 0:
        return _redundant(cda, poles, chains)
    if len(tops) != pc:
        raise RankConditionError(
            f"r_k* = {len(tops)} independent rows but {pc} fictitious inputs: M_B1 is not "
            "square, the original dynamics cannot be recovered on N (paper §3.4)",
            step=cda.k_star, what="rank M_B1", rank=len(tops), expected=pc,
        )
    top_idx = [ch[-1] for ch in chains]  # rows of the solve, in chain order
    mb1 = cda.MB[top_idx, :pc]
    mb2 = cda.MB[top_idx, pc:]
    ma = cda.Ma[top_idx]
    check = ca.Function("mb1", [s.x, s.p], [mb1])
    for pt in cda.points:
        rk = _rank(np.array(check(pt, s.p_value)), cda.rank_tol)
        if rk != pc:
            raise RankConditionError(
                f"M_B1 (the fictitious inputs' columns of M_B^{cda.k_star}) is singular: "
                f"rank {rk} < {pc} at x = {_fmt_point(pt)} (paper §3.4)",
                step=cda.k_star, what="rank M_B1", rank=rk, expected=pc, point=pt,
            )
    # attraction: v_top = -sum_l alpha_l phi_l over each chain (eq. 24)
    chain_poles = _split_poles(poles, [len(ch) for ch in chains], "coupling")
    n_alpha = sum(len(ch) for ch in chains)
    alpha = ca.SX.sym("alpha", n_alpha)
    alpha_value = np.concatenate([characteristic_coefficients(pl) for pl in chain_poles])
    v_rows = []
    pos = 0
    for ch in chains:
        terms = [alpha[pos + lvl] * restr[idx].expr for lvl, idx in enumerate(ch)]
        v_rows.append(-ca.sum1(ca.vertcat(*terms)))
        pos += len(ch)
    v = ca.vertcat(*v_rows)
    sol = ca.solve(mb1, ca.horzcat(v - ma, -mb2))
    r11 = sol[:, 0]
    f1 = sol[:, 1:]
    a_cl = s.a + ca.mtimes(s.A12, r11)
    b_cl = ca.mtimes(s.A12, f1) + s.B1
    return CouplingFeedback(
        cda=cda,
        chains=tuple(chains),
        poles=tuple(chain_poles),
        alpha=alpha,
        alpha_value=alpha_value,
        r11=r11,
        f1=f1,
        a_cl=a_cl,
        B_cl=b_cl,
        MB1=mb1,
    )


def _redundant(cda: ConstraintDynamicsResult, poles: Sequence[float],
               chains: list[tuple[int, ...]]) -> CouplingFeedback:
    """Minimum-norm forces with the independent chain tops chosen at run time."""
    from closedchain.feedback.redundant import all_chains, redundant_feedback

    s = cda.system
    every = all_chains(cda)
    chain_poles = _split_poles(poles, [len(ch) for ch in every], "coupling")
    parts = redundant_feedback(cda, chain_poles, every)
    a_cl = s.a + ca.mtimes(s.A12, parts["r11"])
    b_cl = ca.mtimes(s.A12, parts["f1"]) + s.B1
    return CouplingFeedback(
        cda=cda, chains=tuple(chains), poles=tuple(chain_poles), alpha=parts["alpha"],
        alpha_value=parts["alpha_value"], r11=parts["r11"], f1=parts["f1"], a_cl=a_cl,
        B_cl=b_cl, MB1=parts["MB1"], selection_health=parts["health"],
    )
