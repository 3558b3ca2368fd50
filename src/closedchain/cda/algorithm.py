"""The constraint dynamics algorithm (paper §3.2) for input-affine systems.

Given ``x1' = a(x1) + B(x1) u_e``, ``y_c = c(x1)`` (eqs. 17-18) the algorithm
nests submanifolds ``M ⊃ N^0 ⊃ N^1 ⊃ ... ⊃ N^{k*} = N``:

* step 0: restrictions ``phi_i = c_i`` (``n_0 = rank dc`` on ``N^0``); a
  closure whose Jacobian is rank-deficient on all of ``N^0`` (a redundant,
  overconstrained closure) keeps its independent equations only, the others
  are *redundant* (they vanish wherever the independent ones do);
* step k: ``M_a^k = L_a phi``, ``M_B^k = L_B phi`` over all restrictions so far;
  with ``r_k = rank M_B^k`` the feedback can cancel ``r_k`` rows, the rest
  ``psi_k`` (rows of ``M_a^k`` in the left kernel of ``M_B^k``) must vanish on
  ``N^{k-1}``; its ``n_k`` independent elements are new restrictions;
* step k*: ``psi_{k*} = 0`` on ``N`` (eq. 22); ``dim N = dim M - sum n_l``.

Lie derivatives are exact (CasADi algorithmic differentiation of ``SX``
graphs).  Ranks are numerical: singular values below ``rank_tol`` times the
largest one count as zero.  The constant-rank assumptions of §3.2 are tested,
not assumed:

* *around* the given state ``x0``: at random states near it and at the same
  states projected onto ``N^{k-1}`` (Gauss-Newton); these fix the generic
  ranks, and a disagreement among them raises :class:`RankConditionError`;
* *at* ``x0`` itself and at its projection onto ``N^{k-1}``: a rank there that
  differs from the generic one makes ``x0`` an irregular point of the
  algorithm ("a point is called regular if both rank assumptions are
  satisfied", §3.2).  The first such step is the failing step; by default it
  raises, with ``strict=False`` it is recorded and the result says
  ``regular = False``.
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


@dataclass(frozen=True)
class Irregularity:
    """A rank assumption that fails at the given state (not around it)."""

    step: int
    what: str
    rank: int | None
    expected: int | None
    point: np.ndarray = field(repr=False)
    message: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"message": self.message, "step": self.step, "what": self.what,
                "rank": self.rank, "expected": self.expected,
                "point": [float(v) for v in np.ravel(self.point)]}


@dataclass(frozen=True, eq=False)
class ConstraintDynamicsResult:
    """What the constraint dynamics algorithm found (paper §3.2).

    ``top_rows`` are the ``r_{k*}`` independent rows of ``M_B^{k*}`` that the
    coupling feedback uses; ``phi``, ``Ma``, ``MB`` the final restriction vector
    and its Lie derivatives as CasADi expressions.  ``redundant`` are the
    indices of constraint outputs dropped at step 0 because they depend on the
    others on ``N^0`` (an overconstrained closure); ``irregularities`` the rank
    assumptions that failed at the given state ``x0`` (empty: ``x0`` is a
    regular point).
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
    redundant: tuple[int, ...] = ()
    irregularities: tuple[Irregularity, ...] = ()
    x0: np.ndarray | None = field(default=None, repr=False)
    speed_dependent: tuple[bool, ...] = ()
    on_points: np.ndarray | None = field(default=None, repr=False)  # the points on N

    @property
    def n_restrictions(self) -> int:
        return len(self.restrictions)

    @property
    def manifold_dim(self) -> int:
        """``dim N = dim M - sum_l n_l``."""
        return self.system.state_dim - self.n_restrictions

    @property
    def n_redundant_constraints(self) -> int:
        """Constraint equations that depend on the others on ``N^0`` (statically indeterminate)."""
        return len(self.redundant)

    @property
    def constraint_forces_unique(self) -> bool:
        """False for a redundant closure: the forces are then the minimum-norm solution."""
        return not self.redundant

    @property
    def n_position_restrictions(self) -> int:
        """Restrictions that depend on the coordinates only (holonomic level)."""
        return sum(1 for dep in self.speed_dependent if not dep)

    @property
    def dof(self) -> int | None:
        """Degrees of freedom on N: independent speeds, ``n_u - (restrictions on speeds)``.

        A position-level closure removes a coordinate *and* a speed (``c`` and
        ``c'``), a velocity-level one a speed only; ``None`` where the system is
        not mechanical (no coordinate/speed split).
        """
        if self.system.n_coordinates is None:
            return None
        n_speeds = self.system.state_dim - self.system.n_coordinates
        return n_speeds - sum(1 for dep in self.speed_dependent if dep)

    @property
    def configuration_dim(self) -> int | None:
        """Dimension of the admissible configurations (coordinates minus position restrictions)."""
        if self.system.n_coordinates is None:
            return None
        return self.system.n_coordinates - self.n_position_restrictions

    @property
    def regular(self) -> bool:
        """Every rank assumption held at ``x0`` and at the points around it."""
        return not self.irregularities

    @property
    def failing_step(self) -> int | None:
        """The step where a rank first dropped at ``x0`` (None where regular)."""
        return self.irregularities[0].step if self.irregularities else None

    @property
    def free_inputs(self) -> int:
        """``dim ker M_B^{k*}``: the number of independent inputs on N (eq. 23).

        A redundant closure's forces along ``ker G^T`` (self-stress that does no
        work) are not inputs: they are not counted.
        """
        return self.system.B.shape[1] - len(self.top_rows) - len(self.redundant)

    def report(self) -> dict[str, Any]:
        """The ``analyze`` JSON report (robot.md output contract, plus redundancy)."""
        s = self.system
        first = self.irregularities[0] if self.irregularities else None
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
            "dof": self.dof,
            "configuration_dim": self.configuration_dim,
            "n_redundant_constraints": self.n_redundant_constraints,
            "redundant_constraints": [s.output_names[i] for i in self.redundant],
            "constraint_forces_unique": self.constraint_forces_unique,
            "free_inputs": self.free_inputs,
            "regular": self.regular,
            "failing_step": self.failing_step,
            "error": None if first is None else first.as_dict(),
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
        if self.redundant:
            names = ", ".join(s.output_names[i] for i in self.redundant)
            lines.append(
                f"  {len(self.redundant)} redundant constraint equation"
                f"{'s' if len(self.redundant) != 1 else ''} ({names}): they hold wherever the "
                "others do; N uses the independent ones, and the constraint forces are the "
                "minimum-norm solution (not unique: statically indeterminate)"
            )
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
        dof = self.dof
        lines.append(
            f"  k* = {self.k_star}; {self.n_restrictions} restrictions; dim N = "
            f"{self.manifold_dim} in {s.state_dim}"
            + (f"; {dof} degree{'s' if dof != 1 else ''} of freedom" if dof is not None else "")
            + f"; {self.free_inputs} free input{'s' if self.free_inputs != 1 else ''}"
        )
        if self.regular:
            lines.append(
                f"  regular at the given state and at all {self.n_points} points around it "
                f"(rank tolerance {self.rank_tol:g})"
            )
        else:
            first = self.irregularities[0]
            lines.append(f"  NOT regular at the given state: {first.message}")
        return "\n".join(lines)


def _rank(m: np.ndarray, tol: float) -> int:
    if m.size == 0:
        return 0
    if not np.all(np.isfinite(m)):
        return -1  # the model is not defined there (e.g. a singular mass matrix)
    sv = np.linalg.svd(m, compute_uv=False)
    if sv[0] == 0.0:
        return 0
    return int(np.sum(sv > tol * sv[0]))


def _fmt_point(x: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def _project(phi_fun: ca.Function, jac_fun: ca.Function, x: np.ndarray, p: np.ndarray,
             step: int) -> np.ndarray:
    """Gauss-Newton (minimum-norm steps) from ``x`` onto ``{phi = 0}``."""
    (x_end,), (residual,), (ok,) = _gauss_newton(phi_fun, jac_fun, [x], p)
    if not ok:
        raise RankConditionError(
            f"step {step}: could not find points on N^{step - 1} near the sample point "
            f"(Gauss-Newton residual {residual:.2e}); the restrictions may have "
            "no common zero there or be irregular",
            step=step,
            what="projection",
            point=x_end,
        )
    return x_end


def _project_many(phi_fun: ca.Function, jac_fun: ca.Function, xs: list[np.ndarray],
                  p: np.ndarray) -> list[np.ndarray | None]:
    """:func:`_project` from each of ``xs`` at once; None where it would raise."""
    if not xs:
        return []
    x_end, _, ok = _gauss_newton(phi_fun, jac_fun, xs, p)
    return [x_end[c].copy() if ok[c] else None for c in range(len(xs))]


def _gauss_newton(phi_fun: ca.Function, jac_fun: ca.Function, xs: list[np.ndarray],
                  p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Newton from each of ``xs`` onto ``{phi = 0}``, point by point (each stops
    where its residual is below ``1e-14 (1 + |x|)`` or it breaks down, at most 60 steps),
    with ``phi`` and its Jacobian evaluated at all points in one mapped call per step.
    Returns the end points, their largest residuals, and whether each is on the set
    (residual finite and below ``1e-10 (1 + |x|)``)."""
    k = len(xs)
    x = np.array(xs, float)  # (k, n)
    phi_k, jac_k = phi_fun.map(k), jac_fun.map(k)
    pk = np.tile(np.asarray(p, float).reshape(-1, 1), (1, k))
    active = np.ones(k, bool)  # still iterating
    for _ in range(60):
        r_all = np.array(phi_k(x.T, pk)).reshape(-1, k)
        conv = [i for i in np.flatnonzero(active)
                if np.max(np.abs(r_all[:, i]), initial=0.0) < 1e-14 * (1 + np.max(np.abs(x[i])))]
        active[conv] = False
        if not active.any():
            break
        j_all = np.array(jac_k(x.T, pk))  # (m, n * k), blocks side by side
        m, n = r_all.shape[0], x.shape[1]
        for i in np.flatnonzero(active):
            r, jac = r_all[:, i], j_all[:, i * n:(i + 1) * n].reshape(m, n)
            if not (np.all(np.isfinite(r)) and np.all(np.isfinite(jac))):
                active[i] = False  # broken down: the final check decides
                continue
            x[i] = x[i] + np.linalg.lstsq(jac, -r, rcond=None)[0]
            if not np.all(np.isfinite(x[i])):
                active[i] = False
    r_all = np.array(phi_k(x.T, pk)).reshape(-1, k)
    residual = np.array([np.max(np.abs(r_all[:, c]), initial=0.0) for c in range(k)])
    ok = np.array([bool(np.all(np.isfinite(r_all[:, c])))
                   and residual[c] <= 1e-10 * (1 + np.max(np.abs(x[c]))) for c in range(k)])
    return x, residual, ok


def _independent_rows(mats: list[np.ndarray], rank: int, tol: float,
                      order: list[int] | None = None) -> list[int]:
    """Greedy choice of ``rank`` rows that are independent at every point (in ``order``)."""
    chosen: list[int] = []
    n_rows = mats[0].shape[0]
    for i in (range(n_rows) if order is None else order):
        trial = chosen + [i]
        if all(_rank(m[trial], tol) == len(trial) for m in mats):
            chosen = trial
        if len(chosen) == rank:
            break
    return chosen


def _pivot_order(ck: _Checker, phi_f: ca.Function, jphi_f: ca.Function,
                 jac_on: list[np.ndarray]) -> list[int]:
    """Rows of ``dc/dx`` from the most to the least independent at the given state.

    A column-pivoted QR of ``dc/dx^T`` at ``x0`` projected onto ``N^0``: which equations of
    a redundant closure are independent depends on the configuration (at a parallelogram's
    dead centre one of them has a zero row), so the choice is made where the analysis is.
    """
    import scipy.linalg

    fallback = jac_on[0]
    try:
        at = _project(phi_f, jphi_f, ck.x0, ck.p, 0)
        jac = np.array(jphi_f(at, ck.p))
    except RankConditionError:
        jac = fallback
    if not np.all(np.isfinite(jac)):
        jac = fallback
    # rows in fixed units (their typical size around x0): a row that is small at x0 only
    # because its terms cancel (the redundant equation there) must not look independent
    norms = np.mean([np.linalg.norm(m, axis=1) for m in jac_on], axis=0)
    scaled = jac / np.where(norms > 0, norms, 1.0)[:, None]
    _, _, perm = scipy.linalg.qr(scaled.T, pivoting=True, mode="economic")
    return [int(i) for i in perm]


def _derivative_name(base: str, order: int) -> str:
    if order == 0:
        return base
    if order == 1:
        return f"d/dt {base}"
    return f"d^{order}/dt^{order} {base}"


class _Checker:
    """The sample points of one run and the bookkeeping of the rank checks."""

    def __init__(self, system: InputAffineSystem, x0: np.ndarray, near: list[np.ndarray],
                 rank_tol: float, strict: bool) -> None:
        self.s = system
        self.p = system.p_value
        self.x0 = x0
        self.near = near
        self.tol = rank_tol
        self.strict = strict
        self.irregular: list[Irregularity] = []
        self.x0_points: list[np.ndarray] = []

    def projected(self, phi_f: ca.Function, jphi_f: ca.Function, step: int) -> list[np.ndarray]:
        """The around points projected onto ``N^{step-1}``.

        Gauss-Newton from a random point may stall far from the manifold (a
        local minimum of |phi|); such a point is moved halfway towards ``x0``
        and tried again (for this and every later step), up to four times.
        """
        out: list[np.ndarray] = []
        first = _project_many(phi_f, jphi_f, self.near, self.p)  # all at once, attempt 0
        for i, xn in enumerate(self.near):
            done = first[i]
            if done is not None:
                out.append(done)
                continue
            for attempt in range(1, 5):  # four more tries, each halfway to x0
                xn = 0.5 * (xn + self.x0)
                self.near[i] = xn
                try:
                    out.append(_project(phi_f, jphi_f, xn, self.p, step))
                    break
                except RankConditionError:
                    if attempt == 4:
                        raise
        return out

    def at_x0(self, phi_f: ca.Function, jphi_f: ca.Function, step: int) -> list[np.ndarray]:
        """``x0`` and its projection onto ``N^{step-1}`` (the "at x0" points)."""
        try:
            proj = _project(phi_f, jphi_f, self.x0, self.p, step)
        except RankConditionError as exc:
            self.fail(step, "projection", None, None, self.x0,
                      f"step {step}: the given state is not near N^{step - 1} ({exc})")
            self.x0_points = [self.x0]
            return [self.x0]
        pts = [self.x0] if np.array_equal(proj, self.x0) else [self.x0, proj]
        self.x0_points = pts
        return pts

    def fail(self, step: int, what: str, rank: int | None, expected: int | None,
             point: np.ndarray, message: str) -> None:
        """An assumption failed at the given state: raise, or record (``strict=False``)."""
        if self.strict:
            raise RankConditionError(message, step=step, what=what, rank=rank,
                                     expected=expected, point=point)
        self.irregular.append(Irregularity(step, what, rank, expected, np.array(point), message))


def _sample_points(x0: np.ndarray, n_points: int, spread: Any, seed: int) -> list[np.ndarray]:
    n = x0.size
    rng = np.random.default_rng(seed)
    spread = np.broadcast_to(np.asarray(spread, float), (n,))
    return [x0 + spread * rng.standard_normal(n) for _ in range(n_points)]


def _step_zero(ck: _Checker) -> tuple[list[Restriction], tuple[int, ...], CDAStep]:
    """Step 0: the independent constraint outputs (redundant ones set aside)."""
    s = ck.s
    x, nc = s.x, s.n_constraints
    jc = ca.jacobian(s.c, x)
    phi_f = ca.Function("phi", [x, s.p], [s.c])
    jphi_f = ca.Function("jphi", [x, s.p], [jc])
    on = ck.projected(phi_f, jphi_f, 0)
    jac_on = [np.array(jphi_f(pt, ck.p)) for pt in on]
    ranks = [_rank(m, ck.tol) for m in jac_on]
    r0 = max(set(ranks), key=ranks.count)
    for pt, rk in zip(on, ranks, strict=True):
        if rk != r0:
            raise RankConditionError(
                f"step 0: rank dc/dx is not constant on N^0 near the given state: {rk} at "
                f"x = {_fmt_point(pt)} but {r0} elsewhere (a singular configuration?)",
                step=0, what="rank dc/dx", rank=rk, expected=r0, point=pt)
    scale = max(float(np.max(np.abs(m), initial=0.0)) for m in jac_on) or 1.0
    distinct = any(np.max(np.abs(m - jac_on[0]), initial=0.0) > 1e-9 * scale for m in jac_on)
    chosen = list(range(nc))
    if r0 < nc and not distinct:  # no point around x0 to tell redundancy from singularity
        raise RankConditionError(
            f"step 0: the constraint outputs are not independent: rank dc/dx = {r0} "
            f"< {nc} at x = {_fmt_point(on[0])} (a singular configuration?)",
            step=0, what="rank dc/dx", rank=r0, expected=nc, point=on[0])
    if r0 < nc:  # rank-deficient on all of N^0 around x0: a redundant closure
        chosen = _independent_rows(jac_on, r0, ck.tol,
                                   order=_pivot_order(ck, phi_f, jphi_f, jac_on))
        if len(chosen) != r0:
            raise RankConditionError(
                f"step 0: no {r0} of the {nc} constraint equations are independent at every "
                "checked point of N^0", step=0, what="rows of dc/dx", rank=len(chosen),
                expected=r0)
    else:
        for pt in ck.near:
            rk = _rank(np.array(jphi_f(pt, ck.p)), ck.tol)
            if rk != nc:
                raise RankConditionError(
                    f"step 0: the constraint outputs are not independent: rank dc/dx = {rk} "
                    f"< {nc} at x = {_fmt_point(pt)} (a singular configuration?)",
                    step=0, what="rank dc/dx", rank=rk, expected=nc, point=pt)
    sub = s.c[chosen]
    sub_phi = ca.Function("phi", [x, s.p], [sub])
    sub_jac = ca.Function("jphi", [x, s.p], [ca.jacobian(sub, x)])
    for pt in ck.at_x0(sub_phi, sub_jac, 0):
        rk = _rank(np.array(sub_jac(pt, ck.p)), ck.tol)
        if rk != r0:
            ck.fail(0, "rank dc/dx", rk, r0, pt,
                    f"step 0: the constraint outputs are not independent at the given state: "
                    f"rank dc/dx = {rk} < {r0} at x = {_fmt_point(pt)} (a singular "
                    "configuration: the constraint forces cannot hold the closures there)")
            break
    restrictions = [Restriction(k, 0, i, None, True, s.output_names[i], s.c[i])
                    for k, i in enumerate(chosen)]
    redundant = tuple(i for i in range(nc) if i not in chosen)
    step = CDAStep(0, 0, None, len(chosen), tuple(r.name for r in restrictions), None)
    return restrictions, redundant, step


@dataclass
class _StepData:
    phi: ca.SX
    jphi: ca.SX
    ma: ca.SX
    mb: ca.SX
    phi_f: ca.Function
    jphi_f: ca.Function
    on: list[np.ndarray]
    pts: list[np.ndarray]
    mb_vals: list[np.ndarray]
    r_k: int
    top: list[int]


def _lie_and_ranks(ck: _Checker, restrictions: list[Restriction], k: int) -> _StepData:
    """``M_a^k``, ``M_B^k`` and their generic rank (around ``x0``), checked at ``x0``."""
    s = ck.s
    x = s.x
    phi = ca.vertcat(*[r.expr for r in restrictions])
    jphi = ca.jacobian(phi, x)
    ma = ca.mtimes(jphi, s.a)
    mb = ca.mtimes(jphi, s.B)
    mb_f = ca.Function("mb", [x, s.p], [mb])
    phi_f = ca.Function("phi", [x, s.p], [phi])
    jphi_f = ca.Function("jphi", [x, s.p], [jphi])
    on = ck.projected(phi_f, jphi_f, k)
    pts = ck.near + on
    mb_vals = [np.array(mb_f(pt, ck.p)) for pt in pts]
    ranks = [_rank(m, ck.tol) for m in mb_vals]
    r_k = ranks[-1]
    for pt, rk in zip(pts, ranks, strict=True):
        if rk != r_k:
            raise RankConditionError(
                f"step {k}: rank M_B^{k} is not constant near N^{k - 1}: {rk} at "
                f"x = {_fmt_point(pt)} but {r_k} elsewhere",
                step=k, what="rank M_B", rank=rk, expected=r_k, point=pt,
            )
    if not ck.irregular:
        for pt in ck.at_x0(phi_f, jphi_f, k):
            rk = _rank(np.array(mb_f(pt, ck.p)), ck.tol)
            if rk != r_k:
                ck.fail(k, "rank M_B", rk, r_k, pt,
                        f"step {k}: rank M_B^{k} = {rk} at the given state x = "
                        f"{_fmt_point(pt)} but {r_k} around it (a singular configuration)")
                break
    if r_k < 0:
        raise RankConditionError(
            f"step {k}: M_B^{k} is not finite at the checked points (a singular mass matrix, "
            "or a model that divides by zero there)", step=k, what="rank M_B")
    top = _independent_rows(mb_vals, r_k, ck.tol)
    if len(top) != r_k:
        raise RankConditionError(
            f"step {k}: no {r_k} rows of M_B^{k} are independent at every checked point",
            step=k, what="rows of M_B", rank=len(top), expected=r_k,
        )
    return _StepData(phi, jphi, ma, mb, phi_f, jphi_f, on, pts, mb_vals, r_k, top)


def _psi_rows(d: _StepData, rank_tol: float) -> list[tuple[int, ca.SX, bool]]:
    """Rows of ``M_a^k`` in the left kernel of ``M_B^k`` (what the feedback cannot cancel)."""
    scale_b = max(float(np.max(np.abs(m), initial=0.0)) for m in d.mb_vals) or 1.0
    mb_top = d.mb[d.top, :]
    gram = ca.mtimes(mb_top, mb_top.T)
    rows: list[tuple[int, ca.SX, bool]] = []
    for i in range(d.phi.numel()):
        if i in d.top:
            continue
        zero_row = all(np.max(np.abs(m[i]), initial=0.0) <= rank_tol * scale_b
                       for m in d.mb_vals)
        if zero_row:
            rows.append((i, d.ma[i], True))
        else:
            coeff = ca.solve(gram, ca.mtimes(mb_top, d.mb[i, :].T))
            rows.append((i, d.ma[i] - ca.mtimes(coeff.T, d.ma[d.top]), False))
    return rows


def _new_restrictions(ck: _Checker, d: _StepData, rows: list[tuple[int, ca.SX, bool]],
                      k: int, zero_tol: float) -> tuple[list[int], float]:
    """Indices into ``rows`` of the independent elements of ``psi_k`` that do not vanish.

    psi_i vanishes on N^{k-1} only if it is zero at the points on it *and* its
    differential lies in the span of dphi there (a function that vanishes on a
    submanifold has no tangential derivative).  The second, first-order test catches
    sample points where psi_i happens to be zero (e.g. states at rest, where c' = J dq
    is zero at every point of a zero rate spread).
    """
    s = ck.s
    psi = ca.vertcat(*[e for _, e, _ in rows])
    psi_f = ca.Function("psi", [s.x, s.p], [psi, ca.jacobian(psi, s.x)])
    psi_on = [np.array(psi_f(pt, ck.p)[0]).ravel() for pt in d.on]
    psi_near = [np.array(psi_f(pt, ck.p)[0]).ravel() for pt in ck.near]
    scale = max(1.0, max(float(np.max(np.abs(v), initial=0.0)) for v in psi_near))
    psi_max = max(float(np.max(np.abs(v), initial=0.0)) for v in psi_on)
    jac_on = [np.array(d.jphi_f(pt, ck.p)) for pt in d.on]
    jpsi_on = [np.array(psi_f(pt, ck.p)[1]) for pt in d.on]
    base = d.phi.numel()
    nonzero = [i for i in range(len(rows))
               if max(abs(v[i]) for v in psi_on) > zero_tol * scale
               or any(_rank(np.vstack([jp, jq[[i]]]), ck.tol) > base
                      for jp, jq in zip(jac_on, jpsi_on, strict=True))]
    chosen: list[int] = []
    for i in nonzero:
        trial = chosen + [i]
        if all(_rank(np.vstack([jp, jq[trial]]), ck.tol) == base + len(trial)
               for jp, jq in zip(jac_on, jpsi_on, strict=True)):
            chosen = trial
    if nonzero and not chosen:
        raise RankConditionError(
            f"step {k}: psi_{k} does not vanish on N^{k - 1} (|psi| up to {psi_max:.3g}) "
            "but adds no independent restriction: the constraints have no admissible "
            "state there",
            step=k, what="rank psi", rank=0, expected=1, point=d.on[0],
        )
    return chosen, psi_max


def _speed_dependent(system: InputAffineSystem, restrictions: list[Restriction],
                     points: list[np.ndarray]) -> tuple[bool, ...]:
    """Whether each restriction depends on the speeds ``x[n_q:]`` (velocity level)."""
    nq = system.n_coordinates
    if nq is None:
        return tuple(True for _ in restrictions)
    speeds = system.x[nq:]
    out = []
    for r in restrictions:
        grad = ca.jacobian(r.expr, speeds)
        if grad.nnz() == 0 or ca.SX(ca.simplify(grad)).is_zero():
            out.append(False)
            continue
        f = ca.Function("g", [system.x, system.p], [grad])
        vals = [np.abs(np.array(f(pt, system.p_value))).max(initial=0.0) for pt in points]
        out.append(bool(max(vals, default=0.0) > 0.0))
    return tuple(out)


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
    strict: bool = True,
) -> ConstraintDynamicsResult:
    """Run the constraint dynamics algorithm (paper §3.2) on ``system``.

    Parameters
    ----------
    system : InputAffineSystem
        The coupling control problem (eqs. 17-18).
    x0 : array_like
        The state where the rank assumptions are checked (and around which).
    n_points : int
        Number of random sample points around ``x0`` (each checked *near*
        ``N^{k-1}`` and, after projection, *on* it).
    spread : float or array_like
        Standard deviation of the random perturbation of ``x0`` (per state).
    rank_tol, zero_tol : float
        Relative tolerances of numerical ranks and of "psi vanishes on N".
    seed : int
        Seed of the sample points (results are reproducible).
    strict : bool
        True (default): a rank assumption that fails at ``x0`` raises.  False:
        it is recorded (``result.regular`` is False, ``result.failing_step``
        the first step where a rank dropped) and the algorithm goes on with the
        ranks found around ``x0``.

    Returns
    -------
    ConstraintDynamicsResult

    Raises
    ------
    RankConditionError
        When a constant-rank assumption fails around ``x0`` (step, rank and
        point named), the restrictions have no common zero near ``x0``, or
        (``strict``) an assumption fails at ``x0``.
    """
    s = system
    n = s.state_dim
    x0 = np.asarray(x0, float).ravel()
    if x0.shape != (n,):
        raise RankConditionError(f"x0 has {x0.size} entries, the state has {n}", step=0)
    ck = _Checker(s, x0, _sample_points(x0, n_points, spread, seed), rank_tol, strict)
    max_steps = n + 1 if max_steps is None else max_steps
    restrictions, redundant, step0 = _step_zero(ck)
    steps = [step0]
    for k in range(1, max_steps + 1):
        d = _lie_and_ranks(ck, restrictions, k)
        rows = _psi_rows(d, rank_tol)
        chosen, psi_max = _new_restrictions(ck, d, rows, k, zero_tol) if rows else ([], 0.0)
        if not chosen:
            steps.append(CDAStep(k, d.phi.numel(), d.r_k, 0, (), psi_max))
            pts = d.pts + (ck.x0_points if not ck.irregular else [])
            return ConstraintDynamicsResult(
                system=s, steps=tuple(steps), restrictions=tuple(restrictions), k_star=k,
                top_rows=tuple(d.top), phi=d.phi, Ma=d.ma, MB=d.mb, rank_tol=rank_tol,
                n_points=len(d.pts), points=np.array(pts), redundant=redundant,
                irregularities=tuple(ck.irregular), x0=x0,
                speed_dependent=_speed_dependent(s, restrictions, d.pts),
                on_points=np.array(d.on),
            )
        new_names = []
        for i in chosen:
            idx, expr, pure = rows[i]
            parent = restrictions[idx]
            name = _derivative_name(s.output_names[parent.constraint], parent.level + 1)
            if not pure:
                name += " (combined)"
            restrictions.append(
                Restriction(len(restrictions), k, parent.constraint, idx, pure, name, expr)
            )
            new_names.append(name)
        steps.append(CDAStep(k, d.phi.numel(), d.r_k, len(chosen), tuple(new_names), psi_max))
    raise RankConditionError(
        f"the algorithm did not terminate within {max_steps} steps", step=max_steps
    )
