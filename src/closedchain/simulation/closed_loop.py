"""The compiled closed loop of any mechanism (paper eq. 25, with a controller of §3.5).

``x1' = a + B r + B f u`` with ``u`` either the true inputs (simulation of the
mechanism) or the output of the tracking law (control on N).  Everything the
integrator and the samples need is generated once as CasADi functions of
``(x, drive, p, alpha[, kappa][, row_scale])`` -- ``drive`` the input vector or the
reference vector ``w`` -- compiled to C and bound to the mechanism's
parameters and the gains:

* ``rhs``: the closed-loop vector field (the hot path);
* ``outputs``: inputs, constraint forces ``x2 = r11 + f1 u``, tracked outputs
  and the health (``drive_layout`` names the pieces); ``cc_state_<key>``: the
  residuals ``c`` and each declared output (``state_layout``), functions of the state;
* ``health``: the smallest ``|det| / prod ||row||`` of the coupling matrix
  ``M_B1`` and of the decoupling matrix: 0 where either is singular;
* ``jac``: ``d rhs / dx`` for the implicit integrators;
* ``cc_ode``: CVODES' right-hand side, ``x'`` and the health watch as one more state.

All of them live in one compiled library, so that the compiled integrator
(:mod:`~closedchain.simulation.compiled`) and the bulk evaluation of the
samples call them as :func:`casadi.external` functions, with no Python per step.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from closedchain.descriptor.compile import compile_functions
from closedchain.errors import ModelError
from closedchain.feedback.coupling import CouplingFeedback
from closedchain.feedback.linearization import IOLinearization, hadamard_ratio
from closedchain.feedback.tracking import TrackingLaw

#: matrices above this size get the Gram-Schmidt health instead of |det| (which grows as n!)
HEALTH_MAX_ROWS = 6


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The compiled closed loop of one mechanism and one input mode.

    ``drive_size`` is the length of the second argument of the compiled
    functions: the number of inputs, or of the reference vector ``w``.
    """

    mechanism: Any
    feedback: CouplingFeedback
    tracking: TrackingLaw | None
    rhs: Callable[..., np.ndarray] = field(repr=False)
    jac: Callable[..., np.ndarray] | None = field(repr=False)
    outputs: Callable[..., np.ndarray] = field(repr=False)
    health: Callable[..., np.ndarray] = field(repr=False)
    declared: tuple[str, ...] = ()
    build_time_s: float = 0.0
    drive_size: int = 0
    model: Any = None  # the producer's own model (the robot's RobotModel), if any
    #: the compiled functions of ``(x, drive, p, alpha[, kappa][, row_scale])`` by name
    compiled: Mapping[str, Any] = field(default_factory=dict, repr=False)
    #: the values of the bound inputs, by input position (``p``, ``alpha``, ``kappa``)
    fixed: Mapping[int, Any] = field(default_factory=dict, repr=False)
    #: the shared library holding the compiled functions (None: CasADi's VM)
    library: Any = None
    #: pieces of ``cc_drive_out`` (``u, F[, y], health``) and of ``cc_state_out``
    #: (``c`` and the declared outputs)
    drive_layout: Mapping[str, int] = field(default_factory=dict)
    state_layout: Mapping[str, int] = field(default_factory=dict)
    #: what this process built on top (integrators per grid, maps): see :meth:`memo`
    _memo: dict[Any, Any] = field(default_factory=dict, repr=False)

    def memo(self, key: Any, build: Callable[[], Any], limit: int = 64) -> Any:
        """``build()`` once per ``key`` for this closed loop (at most ``limit`` kept)."""
        hit = self._memo.get(key)
        if hit is None:
            if len(self._memo) >= limit:
                self._memo.pop(next(iter(self._memo)))
            hit = self._memo[key] = build()
        return hit

    def function(self, name: str) -> ca.Function:
        """The compiled function ``name`` as a CasADi function (native where compiled).

        Derivatives come from the library where it holds them (``jac_cc_rhs``), else by
        finite differences (which the explicit integrators never ask for).
        """
        def build() -> ca.Function:
            if self.library is not None:
                return ca.external(name, str(self.library), {"enable_fd": True})
            return self.compiled[name].function
        return self.memo(("function", name), build)

    @property
    def controller(self) -> IOLinearization | None:
        """The I/O linearization on N, or None for simulation of the inputs."""
        return None if self.tracking is None else self.tracking.linearization


def gram_health(m: ca.SX) -> ca.SX:
    """Smallest ``Schur_kk / K_kk`` of the Gram matrix ``K = m m^T`` (in [0, 1], any size).

    The elimination of row ``k`` leaves the part of row ``k`` of ``m`` that is not in the
    span of the rows before it; relative to the row's own size this is 0 exactly when the
    rows are dependent.  Cost O(n^3) operations, unlike ``|det|`` (n! terms).
    """
    gram = ca.mtimes(m, m.T)
    n = gram.shape[0]
    diag0 = [ca.fmax(gram[i, i], 1e-300) for i in range(n)]
    schur = ca.SX(gram)
    ratios = []
    for k in range(n):
        d = schur[k, k]
        ratios.append(d / diag0[k])
        if k + 1 < n:
            col = schur[k + 1 :, k]
            schur[k + 1 :, k + 1 :] = schur[k + 1 :, k + 1 :] - ca.mtimes(col, col.T) / \
                ca.fmax(d, 1e-300)
    return ca.mmin(ca.vertcat(*ratios))


def row_norms_on_N(feedback: CouplingFeedback) -> np.ndarray | None:
    """The mean size of each row of ``M_B1`` at the analysis points on N."""
    fb = feedback
    s = fb.system
    points = fb.cda.on_points
    if points is None or not len(points):
        return None
    f = fb.mb1_function
    return np.mean([np.linalg.norm(np.array(f(pt, s.p_value)), axis=1) for pt in points],
                   axis=0)


def _row_sizes(feedback: CouplingFeedback, scale: ca.SX) -> ca.SX:
    """``min_i ||row_i|| / scale_i``: a row of ``M_B1`` that vanishes (a closure whose
    Jacobian goes to zero) against its size on N at the analysis points (``scale``, an
    input bound to :func:`row_norms_on_N`, so that the compiled code is the same for any
    parameter values; a row of size 0 there is left out)."""
    mb1 = feedback.MB1
    parts = [ca.if_else(scale[i] > 0, ca.fmin(1.0, ca.norm_2(mb1[i, :]) / scale[i]), 1.0)
             for i in range(mb1.shape[0])]
    return ca.mmin(ca.vertcat(*parts))


def health_expr(feedback: CouplingFeedback, lin: IOLinearization | None,
                scale: ca.SX | None = None) -> ca.SX:
    """Singularity measure in [0, 1] of ``M_B1`` (the coupling matrix) and of the decoupling
    matrix: dependent rows (``|det| / prod ||row||`` up to 6 rows, the Gram-Schmidt ratio
    :func:`gram_health` beyond) and, with ``scale`` (the rows' sizes on N), vanishing rows
    of ``M_B1``."""
    mb1 = feedback.MB1
    parts = []
    if feedback.selection_health is not None:  # redundant: the run-time pivots' health
        parts.append(feedback.selection_health)
    elif mb1.shape[0] <= HEALTH_MAX_ROWS:
        parts.append(hadamard_ratio(mb1))
    else:
        parts.append(gram_health(mb1))
    if scale is not None:
        parts.append(_row_sizes(feedback, scale))
    if lin is not None:
        parts.append(hadamard_ratio(lin.D) if lin.D.shape[0] <= HEALTH_MAX_ROWS
                     else gram_health(lin.D))
    return ca.mmin(ca.vertcat(*parts)) if parts else ca.SX(1.0)


def state_function(key: str) -> str:
    """The C name of the compiled function of the state output ``key``."""
    return "cc_state_" + "".join(ch if ch.isalnum() else "_" for ch in key)


def scalar_declared(mech: Any) -> tuple[str, ...]:
    """The declared outputs sampled along a run: all but the model's matrices."""
    skip = {"mass_matrix", "forcing", "constraint_jacobian", "input_matrix"}
    return tuple(k for k, v in mech.declared_outputs.items()
                 if k not in skip and v.shape[1] == 1)


def build_closed_loop_of(
    mech: Any,
    feedback: CouplingFeedback,
    tracking: TrackingLaw | None = None,
    *,
    declared: Sequence[str] | None = None,
    jacobian: bool = False,
    model: Any = None,
    prestress_policy: Any = None,
) -> ClosedLoop:
    """Generate and compile the closed loop of ``mech`` under ``feedback`` (and ``tracking``).

    ``prestress_policy`` (a :class:`~closedchain.feedback.prestress.PrestressPolicy`)
    replaces the reference of the first relative-degree-0 output (the prestress ``y3``)
    by the policy's value, a function of the state: the drive outputs then also hold
    ``prestress`` (the value), ``margin`` (the smallest ``s_i tau_i``), ``tau0`` and
    ``dtau_dy3`` (``tau = tau0 + dtau_dy3 * y3``).

    One C library (one compiler run, cached on disk) holds every function: ``cc_rhs``
    (and ``jac_cc_rhs`` with ``jacobian``), ``cc_health``, ``cc_drive_out`` (inputs,
    constraint forces, tracked outputs, health: they need the drive) and
    ``cc_state_<key>`` (the residuals and each declared output: functions of the state).
    """
    t0 = time.perf_counter()
    s = feedback.system
    x, p, alpha = s.x, s.p, feedback.alpha
    if tracking is None:
        lin = None
        drive = ca.SX.sym("u", s.n_inputs)
        u_expr = drive
        ins = [x, drive, p, alpha]
        fixed: dict[int, Any] = {2: s.p_value, 3: feedback.alpha_value}
        tracked: list[ca.SX] = []
    else:
        lin = tracking.linearization
        drive = lin.w
        u_expr = lin.u
        ins = [x, lin.w, p, alpha, lin.kappa]
        fixed = {2: s.p_value, 3: feedback.alpha_value, 4: lin.kappa_value}
        tracked = [_tracked_value(lin, u_expr)]
    policy_parts: list[tuple[str, ca.SX]] = []
    if prestress_policy is not None:
        if lin is None:
            raise ModelError("a prestress policy needs the tracking controller")
        u_expr, policy_parts = _with_policy(lin, u_expr, prestress_policy)
        tracked = [_tracked_value(lin, u_expr)]
    xdot = feedback.a_cl + ca.mtimes(feedback.B_cl, u_expr)
    # the rows' sizes on N, a bound input (not constants): the same C for any values
    norms = None if feedback.redundant else row_norms_on_N(feedback)
    scale = None
    if norms is not None:
        scale = ca.SX.sym("row_scale", norms.size)
        fixed[len(ins)] = np.asarray(norms, float)
        ins = [*ins, scale]
    health = health_expr(feedback, lin, scale)
    forces = feedback.r11 + ca.mtimes(feedback.f1, u_expr)
    names = tuple(scalar_declared(mech) if declared is None else declared)
    declared_exprs = [mech.declared_outputs[k] for k in names]
    drive_layout = {"u": s.n_inputs, "F": s.n_fictitious}
    if tracked:
        drive_layout["y"] = tracked[0].numel()
    for key, e in policy_parts:
        drive_layout[key] = e.numel()
    drive_layout["health"] = 1
    state_layout = {"c": s.n_constraints}
    for k, e in zip(names, declared_exprs, strict=True):
        state_layout[k] = e.numel()
    flat = [ca.reshape(e, e.numel(), 1) for e in declared_exprs]
    f_rhs_sx = ca.Function("cc_rhs", ins, [xdot])
    # CVODES' right-hand side: x' and the health watch z' = max(0, health_min - health),
    # one more state that stays exactly 0 while the matrices are healthy
    health_min = ca.SX.sym("health_min")
    f_ode_sx = ca.Function("cc_ode", [*ins, health_min],
                           [ca.vertcat(xdot, ca.fmax(0, health_min - health))])
    funs = [
        f_rhs_sx,
        ca.Function("cc_health", ins, [health]),
        ca.Function("cc_drive_out", ins, [ca.vertcat(u_expr, forces, *tracked,
                                                     *(e for _, e in policy_parts), health)]),
        # one function per state output, each evaluated only when asked for
        *(ca.Function(state_function(k), [x, p], [e])
          for k, e in zip(state_layout, [s.c, *flat], strict=True)),
        f_ode_sx,
    ]
    if jacobian:  # dense for solve_ivp; jac_cc_ode (CasADi's naming) for CVODES' Newton
        funs += [ca.Function("cc_jac", ins, [ca.jacobian(xdot, x)]), f_ode_sx.jacobian()]
    compiled, library = compile_functions(funs, "cc_loop" + ("_jac" if jacobian else ""))
    f_rhs, f_health, f_drive = compiled[:3]
    return ClosedLoop(
        mechanism=mech, feedback=feedback, tracking=tracking,
        rhs=f_rhs.bind(fixed), jac=compiled[-2].bind(fixed) if jacobian else None,
        outputs=f_drive.bind(fixed), health=f_health.bind(fixed),
        declared=names, build_time_s=time.perf_counter() - t0,
        drive_size=int(drive.numel()), model=model,
        compiled={f.name: f for f in compiled}, fixed=fixed, library=library,
        drive_layout=drive_layout, state_layout=state_layout,
    )


def _with_policy(lin: IOLinearization, u_expr: ca.SX, policy: Any
                 ) -> tuple[ca.SX, list[tuple[str, ca.SX]]]:
    """The inputs with the prestress reference replaced by the policy's value.

    The torques are affine in the prestress reference ``w_p`` (the linearizing control
    solves a linear system with ``w_p`` on its right-hand side): ``tau0`` is ``u`` at
    ``w_p = 0``, ``g = du/dw_p`` (exact).
    """
    from closedchain.feedback.prestress import backlash_free, backlash_free_many

    rhos = list(lin.relative_degrees)
    zero = [j for j, r in enumerate(rhos) if r == 0]
    if not zero:
        raise ModelError("a prestress policy needs an output of relative degree 0 (such as "
                         "y3 = tau1 + tau2 + tau3)")
    starts = np.cumsum([0, *(r + 1 for r in rhos)])
    n_u = u_expr.numel()
    if len(policy.signs) != n_u:
        raise ModelError(f"prestress_policy.signs: {len(policy.signs)} signs for {n_u} "
                         "drives")
    wp = ca.vertcat(*[lin.w[int(starts[j])] for j in zero])
    tau0 = ca.substitute(u_expr, wp, ca.SX.zeros(wp.numel()))
    g = ca.substitute(ca.jacobian(u_expr, wp), wp, ca.SX.zeros(wp.numel()))
    if len(zero) == 1:  # one redundant drive: the clipped scalar in closed form
        y, margin = backlash_free(tau0, g, policy.signs, policy.margin)
    else:  # several: the exact active-set solution of the small QP
        y, margin = backlash_free_many(tau0, g, policy.signs, policy.margin)
    u_pol = ca.substitute(u_expr, wp, y)
    return u_pol, [("prestress", y), ("margin", margin), ("tau0", tau0),
                   ("dtau_dy3", ca.reshape(g, g.numel(), 1))]


def _tracked_value(lin: IOLinearization, u_expr: ca.SX) -> ca.SX:
    """The tracked outputs' values: ``h(x)``, or ``k^T u (+ offset)`` at relative degree 0."""
    vals = []
    for out, y in zip(lin.outputs, ca.vertsplit(lin.y), strict=True):
        if out.feedthrough is not None:
            vals.append(ca.mtimes(ca.DM(np.asarray(out.feedthrough, float)).T, u_expr))
        elif out.row is not None:
            row = ca.reshape(out.row, 1, out.row.numel())
            off = out.offset if out.offset is not None else ca.SX(0)
            vals.append(ca.mtimes(row, u_expr) + off)
        else:
            vals.append(y)
    return ca.vertcat(*vals)


def conditions(cl: ClosedLoop, x: np.ndarray, drive: np.ndarray) -> dict[str, float]:
    """Condition numbers of the coupling matrix and of the decoupling matrix at a state."""
    fb = cl.feedback
    s = fb.system
    mb1 = np.array(fb.mb1_function(x, s.p_value))
    sv = np.linalg.svd(mb1, compute_uv=False)
    rank = sv.size - fb.cda.n_redundant_constraints  # redundant: the independent part
    out = {"coupling": float(sv[0] / sv[rank - 1]) if rank > 0 and sv[rank - 1] > 0
           else float("inf")}
    norms = row_norms_on_N(fb)
    if norms is not None and np.all(norms > 0):
        out["row_size"] = float(np.min(np.linalg.norm(mb1, axis=1) / norms))
    lin = cl.controller
    if lin is not None:
        d = np.array(lin.decoupling_function(x, drive, s.p_value, fb.alpha_value,
                                                 lin.kappa_value))
        out["decoupling"] = float(np.linalg.cond(d))
    return out
