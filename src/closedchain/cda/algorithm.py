"""The constraint dynamics algorithm (paper §3.2) for input-affine systems.

Given ``x1' = a(x1) + B(x1) u_e``, ``y_c = c(x1)`` (eqs. 17-18) the algorithm
nests submanifolds ``M ⊃ N^0 ⊃ N^1 ⊃ ... ⊃ N^{k*} = N``:

* step 0: restrictions ``phi_i = c_i`` (``n_0 = q_c``), independent;
* step k: ``M_a^k = L_a phi``, ``M_B^k = L_B phi`` over all restrictions so far;
  with ``r_k = rank M_B^k`` the feedback can cancel ``r_k`` rows, the rest
  ``psi_k`` (rows of ``M_a^k`` in the left kernel of ``M_B^k``) must vanish on
  ``N^{k-1}``; its ``n_k`` independent elements are new restrictions;
* step k*: ``psi_{k*} = 0`` on ``N`` (eq. 22); ``dim N = dim M - sum n_l``.

Lie derivatives are exact (CasADi algorithmic differentiation of ``SX``
graphs).  Ranks are numerical: singular values below ``rank_tol`` times the
largest one count as zero, at sample points *on* ``N^{k-1}`` (random states
projected onto it by Gauss-Newton) and *near* it (the same states before the
projection), so that the constant-rank assumptions of §3.2 are tested rather
than assumed.  A failing assumption raises :class:`RankConditionError` naming
the step, the rank and the point.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from closedchain.descriptor.system import InputAffineSystem
from closedchain.errors import RankConditionError

#: default relative tolerance of numerical ranks (singular values below
#: ``RANK_TOL * sigma_max`` count as zero); well above round-off (1e-16 times
#: the condition of the model's matrices) and far below any physical ratio.
RANK_TOL = 1e-9
#: default relative tolerance for "psi vanishes on N^{k-1}"
ZERO_TOL = 1e-8


@dataclass(frozen=True)
class Restriction:
    """One restriction ``phi_i`` (a scalar function whose zero set bounds N).

    ``level`` is the step that introduced it (0: a constraint output),
    ``constraint`` the output it stems from, ``parent`` the restriction whose
    derivative along ``a`` it is (``None`` at level 0), ``pure`` whether it is
    exactly that derivative (the chain structure of §3.3).
    """

    index: int
    level: int
    constraint: int
    parent: int | None
    pure: bool
    name: str
    expr: ca.SX = field(repr=False, compare=False)


@dataclass(frozen=True)
class CDAStep:
    """The record of one step ``k`` of the algorithm."""

    k: int
    n_restrictions_in: int
    rank_MB: int | None
    n_new_restrictions: int
    new_restrictions: tuple[str, ...]
    psi_max_on_N: float | None

    def as_dict(self) -> dict[str, Any]:
        return {
            "k": self.k,
            "n_restrictions_in": self.n_restrictions_in,
            "rank_MB": self.rank_MB,
            "n_new_restrictions": self.n_new_restrictions,
            "new_restrictions": list(self.new_restrictions),
            "psi_max_on_N": self.psi_max_on_N,
        }


@dataclass(frozen=True, eq=False)
class ConstraintDynamicsResult:
    """What the constraint dynamics algorithm found (paper §3.2).

    ``top_rows`` are the ``r_{k*}`` independent rows of ``M_B^{k*}`` that the
    coupling feedback uses; ``phi``, ``Ma``, ``MB`` the final restriction vector
    and its Lie derivatives as CasADi expressions.
    """

    system: InputAffineSystem
    steps: tuple[CDAStep, ...]
    restrictions: tuple[Restriction, ...]
    k_star: int
    top_rows: tuple[int, ...]
    phi: ca.SX = field(repr=False)
    Ma: ca.SX = field(repr=False)
    MB: ca.SX = field(repr=False)
    rank_tol: float
    n_points: int
    points: np.ndarray = field(repr=False)

    @property
    def n_restrictions(self) -> int:
        return len(self.restrictions)

    @property
    def manifold_dim(self) -> int:
        """``dim N = dim M - sum_l n_l``."""
        return self.system.state_dim - self.n_restrictions

    @property
    def dof(self) -> float | None:
        """Mechanical degrees of freedom ``dim N / 2`` (None if not mechanical)."""
        if self.system.n_coordinates is None:
            return None
        return self.manifold_dim / 2

    @property
    def regular(self) -> bool:
        """True: every rank assumption held at the checked points (else we raised)."""
        return True

    @property
    def free_inputs(self) -> int:
        """``dim ker M_B^{k*}``: the number of independent inputs on N (eq. 23)."""
        return self.system.B.shape[1] - len(self.top_rows)

    def report(self) -> dict[str, Any]:
        """The ``analyze`` JSON report (robot.md output contract)."""
        s = self.system
        dof = self.dof
        return {
            "system": s.name,
            "state_dim": s.state_dim,
            "n_constraints": s.n_constraints,
            "n_fictitious_inputs": s.n_fictitious,
            "n_inputs": s.n_inputs,
            "steps": [st.as_dict() for st in self.steps],
            "k_star": self.k_star,
            "n_restrictions": self.n_restrictions,
            "restrictions": [
                {"name": r.name, "level": r.level, "constraint": s.output_names[r.constraint]}
                for r in self.restrictions
            ],
            "manifold_dim": self.manifold_dim,
            "dof": int(dof) if dof is not None and float(dof).is_integer() else dof,
            "free_inputs": self.free_inputs,
            "regular": self.regular,
            "rank_tol": self.rank_tol,
            "points_checked": self.n_points,
        }

    def to_json(self) -> str:
        return json.dumps(self.report(), indent=2)

    def text(self) -> str:
        """A readable report, one line per step."""
        s = self.system
        lines = [
            f"constraint dynamics algorithm: {s.name}",
            f"  state dim {s.state_dim}, constraints {s.n_constraints}, "
            f"fictitious inputs {s.n_fictitious}, inputs {s.n_inputs}",
        ]
        for st in self.steps:
            rank = "-" if st.rank_MB is None else str(st.rank_MB)
            new = ", ".join(st.new_restrictions) if st.new_restrictions else "none"
            psi = (
                ""
                if st.psi_max_on_N is None
                else f", max|psi| on N^{st.k - 1} {st.psi_max_on_N:.1e}"
            )
            lines.append(
                f"  step {st.k}: restrictions in {st.n_restrictions_in}, rank M_B {rank}, "
                f"new {st.n_new_restrictions} ({new}){psi}"
            )
        lines.append(
            f"  k* = {self.k_star}; {self.n_restrictions} restrictions; dim N = "
            f"{self.manifold_dim} in {s.state_dim}"
            + (f"; {self.dof:g} degree{'s' if self.dof != 1 else ''} of freedom"
               if self.dof is not None else "")
            + f"; {self.free_inputs} free input{'s' if self.free_inputs != 1 else ''}"
        )
        lines.append(
            f"  regular at all {self.n_points} checked points (rank tolerance {self.rank_tol:g})"
        )
        return "\n".join(lines)


def _rank(m: np.ndarray, tol: float) -> int:
    if m.size == 0:
        return 0
    sv = np.linalg.svd(m, compute_uv=False)
    if sv[0] == 0.0:
        return 0
    return int(np.sum(sv > tol * sv[0]))


def _fmt_point(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def _project(phi_fun: ca.Function, jac_fun: ca.Function, x: np.ndarray, p: np.ndarray,
             step: int) -> np.ndarray:
    """Gauss-Newton (minimum-norm steps) from ``x`` onto ``{phi = 0}``."""
    x = np.array(x, float)
    for _ in range(60):
        r = np.array(phi_fun(x, p)).ravel()
        if np.max(np.abs(r), initial=0.0) < 1e-14 * (1 + np.max(np.abs(x))):
            return x
        j = np.array(jac_fun(x, p))
        dx = np.linalg.lstsq(j, -r, rcond=None)[0]
        x = x + dx
        if not np.all(np.isfinite(x)):
            break
    r = np.array(phi_fun(x, p)).ravel()
    if np.max(np.abs(r), initial=0.0) > 1e-10 * (1 + np.max(np.abs(x))):
        raise RankConditionError(
            f"step {step}: could not find points on N^{step - 1} near the sample point "
            f"(Gauss-Newton residual {np.max(np.abs(r)):.2e}); the restrictions may have "
            "no common zero there or be irregular",
            step=step,
            what="projection",
            point=x,
        )
    return x


def _independent_rows(mats: list[np.ndarray], rank: int, tol: float) -> list[int]:
    """Greedy choice of ``rank`` rows that are independent at every point."""
    chosen: list[int] = []
    n_rows = mats[0].shape[0]
    for i in range(n_rows):
        trial = chosen + [i]
        if all(_rank(m[trial], tol) == len(trial) for m in mats):
            chosen = trial
        if len(chosen) == rank:
            break
    return chosen


def _derivative_name(base: str, order: int) -> str:
    if order == 0:
        return base
    if order == 1:
        return f"d/dt {base}"
    return f"d^{order}/dt^{order} {base}"


def constraint_dynamics(
    system: InputAffineSystem,
    x0: Any,
    *,
    n_points: int = 6,
    spread: Any = 0.05,
    rank_tol: float = RANK_TOL,
    zero_tol: float = ZERO_TOL,
    seed: int = 0,
    max_steps: int | None = None,
) -> ConstraintDynamicsResult:
    """Run the constraint dynamics algorithm (paper §3.2) on ``system``.

    Parameters
    ----------
    system : InputAffineSystem
        The coupling control problem (eqs. 17-18).
    x0 : array_like
        A state near the manifold where the rank assumptions are to be checked.
    n_points : int
        Number of random sample points around ``x0`` (each checked *near*
        ``N^{k-1}`` and, after projection, *on* it).
    spread : float or array_like
        Standard deviation of the random perturbation of ``x0`` (per state).
    rank_tol, zero_tol : float
        Relative tolerances of numerical ranks and of "psi vanishes on N".
    seed : int
        Seed of the sample points (results are reproducible).

    Returns
    -------
    ConstraintDynamicsResult

    Raises
    ------
    RankConditionError
        When a constant-rank assumption fails at one of the points (step, rank
        and point named), or the restrictions have no common zero near ``x0``.
    """
    s = system
    x, p_val = s.x, s.p_value
    n = s.state_dim
    x0 = np.asarray(x0, float).ravel()
    if x0.shape != (n,):
        raise RankConditionError(f"x0 has {x0.size} entries, the state has {n}", step=0)
    rng = np.random.default_rng(seed)
    spread = np.broadcast_to(np.asarray(spread, float), (n,))
    near = [x0 + spread * rng.standard_normal(n) for _ in range(n_points)]
    max_steps = n + 1 if max_steps is None else max_steps

    # step 0: phi = c, independent
    restrictions: list[Restriction] = [
        Restriction(i, 0, i, None, True, s.output_names[i], s.c[i]) for i in range(s.n_constraints)
    ]
    phi = s.c
    jphi = ca.jacobian(phi, x)
    phi_f = ca.Function("phi", [x, s.p], [phi])
    jphi_f = ca.Function("jphi", [x, s.p], [jphi])
    on = [_project(phi_f, jphi_f, xn, p_val, 0) for xn in near]
    for pt in near + on:
        rk = _rank(np.array(jphi_f(pt, p_val)), rank_tol)
        if rk != s.n_constraints:
            raise RankConditionError(
                f"step 0: the constraint outputs are not independent: rank dc/dx = {rk} "
                f"< {s.n_constraints} at x = {_fmt_point(pt)} (a singular configuration?)",
                step=0, what="rank dc/dx", rank=rk, expected=s.n_constraints, point=pt,
            )
    steps = [CDAStep(0, 0, None, s.n_constraints, tuple(r.name for r in restrictions), None)]

    for k in range(1, max_steps + 1):
        phi = ca.vertcat(*[r.expr for r in restrictions])
        jphi = ca.jacobian(phi, x)
        ma = ca.mtimes(jphi, s.a)
        mb = ca.mtimes(jphi, s.B)
        f = ca.Function("step", [x, s.p], [phi, jphi, ma, mb])
        phi_f = ca.Function("phi", [x, s.p], [phi])
        jphi_f = ca.Function("jphi", [x, s.p], [jphi])
        on = [_project(phi_f, jphi_f, xn, p_val, k) for xn in near]
        pts = near + on
        mb_vals = [np.array(f(pt, p_val)[3]) for pt in pts]
        ranks = [_rank(m, rank_tol) for m in mb_vals]
        r_k = ranks[-1]
        for pt, rk in zip(pts, ranks, strict=True):
            if rk != r_k:
                raise RankConditionError(
                    f"step {k}: rank M_B^{k} is not constant near N^{k - 1}: {rk} at "
                    f"x = {_fmt_point(pt)} but {r_k} elsewhere",
                    step=k, what="rank M_B", rank=rk, expected=r_k, point=pt,
                )
        top = _independent_rows(mb_vals, r_k, rank_tol)
        if len(top) != r_k:
            raise RankConditionError(
                f"step {k}: no {r_k} rows of M_B^{k} are independent at every checked point",
                step=k, what="rows of M_B", rank=len(top), expected=r_k,
            )
        # psi: rows of M_a in the left kernel of M_B (eliminate what M_B can cancel)
        scale_b = max(float(np.max(np.abs(m))) for m in mb_vals) or 1.0
        mb_top = mb[top, :]
        gram = ca.mtimes(mb_top, mb_top.T)
        psi_rows: list[tuple[int, ca.SX, bool]] = []
        for d in range(phi.numel()):
            if d in top:
                continue
            zero_row = all(np.max(np.abs(m[d]), initial=0.0) <= rank_tol * scale_b
                           for m in mb_vals)
            if zero_row:
                psi_rows.append((d, ma[d], True))
            else:
                coeff = ca.solve(gram, ca.mtimes(mb_top, mb[d, :].T))
                psi_rows.append((d, ma[d] - ca.mtimes(coeff.T, ma[top]), False))
        if not psi_rows:
            steps.append(CDAStep(k, phi.numel(), r_k, 0, (), 0.0))
            return _finish(s, steps, restrictions, k, top, phi, ma, mb, rank_tol, pts)
        psi = ca.vertcat(*[e for _, e, _ in psi_rows])
        psi_f = ca.Function("psi", [x, s.p], [psi, ca.jacobian(psi, x)])
        psi_on = [np.array(psi_f(pt, p_val)[0]).ravel() for pt in on]
        psi_near = [np.array(psi_f(pt, p_val)[0]).ravel() for pt in near]
        scale = max(1.0, max(float(np.max(np.abs(v), initial=0.0)) for v in psi_near))
        psi_max = max(float(np.max(np.abs(v), initial=0.0)) for v in psi_on)
        jac_on = [np.array(jphi_f(pt, p_val)) for pt in on]
        jpsi_on = [np.array(psi_f(pt, p_val)[1]) for pt in on]
        base_rank = phi.numel()
        # psi_i vanishes on N^{k-1} only if it is zero at the points on it *and* its
        # differential lies in the span of dphi there (a function that vanishes on a
        # submanifold has no tangential derivative).  The second, first-order test catches
        # sample points where psi_i happens to be zero (e.g. states at rest, where
        # c' = J dq is zero at every point of a zero rate spread).
        nonzero = [i for i in range(len(psi_rows))
                   if max(abs(v[i]) for v in psi_on) > zero_tol * scale
                   or any(_rank(np.vstack([jp, jq[[i]]]), rank_tol) > base_rank
                          for jp, jq in zip(jac_on, jpsi_on, strict=True))]
        if not nonzero:
            steps.append(CDAStep(k, phi.numel(), r_k, 0, (), psi_max))
            return _finish(s, steps, restrictions, k, top, phi, ma, mb, rank_tol, pts)
        # new independent restrictions among the non-vanishing rows of psi
        chosen: list[int] = []
        for i in nonzero:
            trial = chosen + [i]
            if all(_rank(np.vstack([jp, jq[trial]]), rank_tol) == base_rank + len(trial)
                   for jp, jq in zip(jac_on, jpsi_on, strict=True)):
                chosen = trial
        if not chosen:
            i = nonzero[0]
            raise RankConditionError(
                f"step {k}: psi_{k} does not vanish on N^{k - 1} (|psi| up to {psi_max:.3g}) "
                "but adds no independent restriction: the constraints have no admissible "
                "state there",
                step=k, what="rank psi", rank=0, expected=1, point=on[0],
            )
        new_names = []
        for i in chosen:
            d, expr, pure = psi_rows[i]
            parent = restrictions[d]
            order = parent.level + 1
            name = _derivative_name(s.output_names[parent.constraint], order)
            if not pure:
                name += " (combined)"
            restrictions.append(
                Restriction(len(restrictions), k, parent.constraint, d, pure, name, expr)
            )
            new_names.append(name)
        steps.append(CDAStep(k, phi.numel(), r_k, len(chosen), tuple(new_names), psi_max))
    raise RankConditionError(
        f"the algorithm did not terminate within {max_steps} steps", step=max_steps
    )


def _finish(s, steps, restrictions, k, top, phi, ma, mb, rank_tol, pts) -> ConstraintDynamicsResult:
    return ConstraintDynamicsResult(
        system=s,
        steps=tuple(steps),
        restrictions=tuple(restrictions),
        k_star=k,
        top_rows=tuple(top),
        phi=phi,
        Ma=ma,
        MB=mb,
        rank_tol=rank_tol,
        n_points=len(pts),
        points=np.array(pts),
    )
