"""Simulation on the attractive manifold N (paper §3.3-3.5, eq. 25).

The closed loop ``x1' = a + B r + B f u`` of the coupling feedback is an
ordinary ODE, integrated with :func:`scipy.integrate.solve_ivp` from
consistent or inconsistent states.  The input ``u`` is constant torques or the
input-output linearizing controller on N (§3.5).  Integration proceeds
piecewise between the times where an input or the reference is not smooth.

Hot path: one compiled function (C via CasADi, :mod:`closedchain.descriptor.compile`)
per right-hand-side call gives ``x1'`` from the state (and, with the
controller, the reference vector); the joint forces, residuals and torques are
evaluated by a second compiled function at the output samples only.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp

from closedchain import __version__
from closedchain.analysis import analyze_robot
from closedchain.descriptor.compile import compile_function
from closedchain.errors import KinematicsError, ModelError, ScenarioError, SimulationError
from closedchain.feedback.coupling import CouplingFeedback
from closedchain.feedback.linearization import (
    IOLinearization,
    Output,
    hadamard_ratio,
    io_linearization,
)
from closedchain.model import kinematics
from closedchain.model.robot import RobotModel
from closedchain.params import RobotParameters, default_parameters, parameters_to_dict
from closedchain.simulation.reference import Path, QuinticTimeLaw, Reference
from closedchain.simulation.results import SimulationResult
from closedchain.simulation.scenario import Scenario, get_scenario, scenario_to_dict

METHODS = ("RK45", "DOP853", "Radau", "BDF", "LSODA")
#: defaults: DOP853 at rtol 1e-9 / atol 1e-11 keeps the coupling errors on their
#: analytic decay law to ~1e-8 relative and the residual at ~1e-12 m (robot.md).
DEFAULT_METHOD = "DOP853"
DEFAULT_RTOL = 1e-9
DEFAULT_ATOL = 1e-11
DEFAULT_DT = 1e-3
#: the run stops when |det D| / prod ||D_i|| of the decoupling matrix, or of
#: M_B1 (the coupling matrix J M^-1 J^T), falls below this (near-singular).
HEALTH_MIN = 1e-6
#: most output samples a run may write (10 million rows is about 3 GB of CSV)
MAX_SAMPLES = 10_000_000
#: most right-hand-side evaluations a run may use before it stops (stiff or
#: diverging dynamics; about a minute of integration at 10 us each)
MAX_RHS_EVALUATIONS = 5_000_000
#: a start is consistent when |c| and |c'| are below this (m, m/s)
CONSISTENT_TOL = 1e-10


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """The compiled closed loop of one robot and one input mode."""

    model: RobotModel
    feedback: CouplingFeedback
    controller: IOLinearization | None
    rhs: Callable[..., np.ndarray]
    jac: Callable[..., np.ndarray] | None
    outputs: Callable[..., np.ndarray]
    health: Callable[..., np.ndarray]
    n_out: dict[str, int]
    build_time_s: float


def _health_expr(fb: CouplingFeedback, lin: IOLinearization | None) -> ca.SX:
    mb1 = fb.MB1
    parts = []
    if mb1.shape[0] <= 6:
        parts.append(hadamard_ratio(mb1))
    if lin is not None and lin.D.shape[0] <= 6:
        parts.append(hadamard_ratio(lin.D))
    return ca.mmin(ca.vertcat(*parts)) if parts else ca.SX(1.0)


def build_closed_loop(
    params: RobotParameters,
    *,
    controller_outputs: list[Output] | None = None,
    coupling_poles: tuple[float, ...] | None = None,
    tracking_poles: tuple[float, ...] | None = None,
    jacobian: bool = False,
) -> ClosedLoop:
    """Model, algorithm, feedback (and controller), compiled for simulation."""
    t0 = time.perf_counter()
    if coupling_poles is not None:
        from closedchain.params import ControllerParameters

        params = params.with_changes(controller=ControllerParameters(
            coupling_poles=tuple(coupling_poles),
            tracking_poles=params.controller.tracking_poles,
        ))
    model, _cda, fb = analyze_robot(params)
    s = fb.system
    x, p, alpha = s.x, s.p, fb.alpha
    tips = s.extras["tips"]
    health = None
    if controller_outputs is None:
        u = ca.SX.sym("u", s.n_inputs)
        lin = None
        xdot = fb.a_cl + ca.mtimes(fb.B_cl, u)
        ins = [x, u, p, alpha]
        fixed = {2: s.p_value, 3: fb.alpha_value}
        u_expr = u
        health = _health_expr(fb, None)
    else:
        poles = tracking_poles or params.controller.tracking_poles
        lin = io_linearization(fb, _bind_tip_outputs(controller_outputs, s), poles)
        if lin.relative_degrees[:2] != (2, 2) or any(lin.relative_degrees[2:]):
            raise ModelError(  # the reference vector below is laid out for exactly this
                f"the TCP controller expects relative degrees (2, 2, 0, ...), found "
                f"{lin.relative_degrees}"
            )
        xdot = fb.a_cl + ca.mtimes(fb.B_cl, lin.u)
        ins = [x, lin.w, p, alpha, lin.kappa]
        fixed = {2: s.p_value, 3: fb.alpha_value, 4: lin.kappa_value}
        u_expr = lin.u
        health = _health_expr(fb, lin)
    forces = fb.r11 + ca.mtimes(fb.f1, u_expr)
    outs = [u_expr, forces, s.c, tips, s.extras["T"], health]
    n_out = {"u": s.n_inputs, "F": s.n_fictitious, "c": s.n_constraints,
             "tips": tips.numel(), "T": 1, "health": 1}
    f_rhs = compile_function(ca.Function("cc_rhs", ins, [xdot]))
    f_out = compile_function(ca.Function("cc_outputs", ins, [ca.vertcat(*outs)]))
    f_health = compile_function(ca.Function("cc_health", ins, [health]))
    f_jac = None
    if jacobian:
        f_jac = compile_function(ca.Function("cc_jac", ins, [ca.jacobian(xdot, x)])).bind(fixed)
    return ClosedLoop(
        model=model,
        feedback=fb,
        controller=lin,
        rhs=f_rhs.bind(fixed),
        jac=f_jac,
        outputs=f_out.bind(fixed),
        health=f_health.bind(fixed),
        n_out=n_out,
        build_time_s=time.perf_counter() - t0,
    )


def robot_outputs(params: RobotParameters, extra: Any = None, *,
                  where: str = "scenario") -> list[Output]:
    """Outputs of the TCP controller: arm 1's tip (eq. 27) and ``n - 2`` prestress outputs.

    Three arms: ``y3 = tau1 + tau2 + tau3`` (eq. 28).  Two arms: the square case
    without y3.  More arms: the user's ``extra`` weight rows (``n - 2`` of them).
    """
    n = params.n_arms
    outs = [Output("x_tcp"), Output("y_tcp")]  # bound to the model's tip expressions later
    if extra is None:
        if n == 3:
            extra = [(1.0, 1.0, 1.0)]
        elif n == 2:
            extra = []
        else:
            raise ScenarioError(
                f"{where}: the TCP controller of a {n}-arm robot needs {n - 2} extra outputs "
                "of relative degree 0 (weights on the torques; the first carries the "
                "prestress): write a scenario file with controller.extra_outputs, "
                f"{n - 2} rows of {n} weights (see the README's scenario layout)"
            )
    extra = [tuple(float(v) for v in row) for row in extra]
    if len(extra) != n - 2 or any(len(r) != n for r in extra):
        raise ScenarioError(
            f"{where}: controller.extra_outputs: a {n}-arm robot needs {n - 2} rows of "
            f"{n} weights, got {len(extra)} rows of {sorted({len(r) for r in extra})} weights"
        )
    if extra and np.linalg.matrix_rank(np.array(extra), tol=1e-12) < len(extra):
        raise ScenarioError(
            f"{where}: controller.extra_outputs: the weight rows are zero or linearly "
            "dependent, so the decoupling matrix is singular everywhere"
        )
    names = ["y3"] + [f"y{k}" for k in range(4, n + 1)]
    outs += [Output(names[i], feedthrough=row) for i, row in enumerate(extra)]
    return outs


def _bind_tip_outputs(outs: list[Output], model_sys) -> list[Output]:
    tips = model_sys.extras["tips"]
    res = []
    for o in outs:
        if o.name == "x_tcp":
            res.append(Output("x_tcp", h=tips[0]))
        elif o.name == "y_tcp":
            res.append(Output("y_tcp", h=tips[1]))
        else:
            res.append(o)
    return res


def start_state(params: RobotParameters, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """``(x0, P_s)``: the start state and the start TCP target of a scenario."""
    n = params.n_arms
    st = scenario.start
    src = scenario.source or f"scenario '{scenario.name}'"
    home = np.array(params.home_position)
    p_s = home + np.array(st.tcp_offset)
    if st.q is not None:
        if len(st.q) != 2 * n or len(st.dq or ()) != 2 * n:
            raise ScenarioError(f"{src}: start.q and start.dq need {2 * n} entries each "
                                f"for a {n}-arm robot")
        x0 = np.r_[st.q, st.dq]
        p_s = kinematics.tip_position(params.arms[0], x0[0], x0[1])
        return x0, p_s
    q = kinematics.inverse_kinematics(params.arms, p_s, where=f" (start TCP of {src})")
    dq = kinematics.consistent_velocities(params.arms, q, st.tcp_velocity)
    if st.angle_offsets_deg is not None:
        off = np.asarray(st.angle_offsets_deg, float)
        if off.size != 2 * n:
            if scenario.source is None:  # built-in pattern, cycled to the robot's size
                off = np.resize(off, 2 * n)
            else:
                raise ScenarioError(f"{src}: start.angle_offsets_deg needs {2 * n} entries "
                                    f"for a {n}-arm robot, got {off.size}")
        q = q + np.deg2rad(off)
    return np.r_[q, dq], p_s


class _NonFinite(ArithmeticError):
    def __init__(self, t: float) -> None:
        super().__init__(t)
        self.t = t


class _Progress:
    def __init__(self, enabled: bool, total: float) -> None:
        self.bar = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=round(total, 6), unit="s", delay=1.0, leave=False,
                            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s simulated "
                            "[{elapsed}<{remaining}]")
        self.last = 0.0

    def update(self, t: float) -> None:
        if self.bar is not None and t > self.last:
            self.bar.update(round(t - self.last, 6))
            self.last = t

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


@dataclass(frozen=True)
class _Run:
    """A scenario made concrete for one robot (start state, reference, input steps)."""

    x0: np.ndarray
    p_s: np.ndarray
    reference: Reference | None
    steps: list[tuple[float, float]]
    notes: list[str]
    torques: tuple[float, ...] | None
    n_samples: int


def _prepare_run(params: RobotParameters, sc: Scenario, dt: float, prestress: bool) -> _Run:
    """Check the scenario against the robot and build what the run needs (no integration)."""
    n = params.n_arms
    ctrl = sc.controller
    src = sc.source or f"built-in scenario '{sc.name}'"
    notes: list[str] = []
    torques = sc.torques
    if torques is not None and len(torques) != n:
        if sc.source is not None:
            raise ScenarioError(f"{src}: input.torques has {len(torques)} entries for a "
                                f"{n}-arm robot")
        torques = tuple(np.resize(np.asarray(torques, float), n))
        notes.append(f"built-in torques cycled to {n} arms: {list(torques)}")
    n_samples = int(math.floor(sc.duration / dt + 1e-9)) + 1
    if n_samples > MAX_SAMPLES:
        raise ScenarioError(
            f"{src}: duration {sc.duration:g} s at --dt {dt:g} s gives {n_samples:.3g} output "
            f"samples, more than {MAX_SAMPLES:.0e}: increase --dt or shorten the duration"
        )
    x0, p_s = start_state(params, sc)
    if (sc.source is None and sc.start.angle_offsets_deg is not None
            and len(sc.start.angle_offsets_deg) != 2 * n):
        notes.append(f"built-in angle offsets cycled to the {2 * n} joint angles")
    reference = None
    steps: list[tuple[float, float]] = []
    if ctrl is not None:
        path = Path.from_spec(tuple(p_s), list(ctrl.path), where=f"{sc.source or sc.name}")
        law = QuinticTimeLaw(ctrl.timing[0], ctrl.timing[1], path.length)
        reference = Reference(path, law)
        try:
            reference.check_workspace(params.arms)
        except KinematicsError as exc:  # keep its attributes (arm, segment, s, point)
            exc.args = (f"{src}: controller.path: {exc}", *exc.args[1:])
            raise
        t_end = ctrl.timing[0] + ctrl.timing[1]
        if t_end > sc.duration:
            notes.append(f"the time law ends at {t_end:g} s, after the run ({sc.duration:g} s)")
        late = [t for t, _ in ctrl.prestress if t >= sc.duration]
        if late:
            notes.append(f"prestress steps at {late} s lie after the run and do nothing")
        steps = list(ctrl.prestress) if prestress else []
        if steps and n == 2:
            steps = []  # the five-bar has no redundant drive to prestress
            notes.append("prestress steps ignored: a 2-arm robot has no redundant drive")
    return _Run(x0, p_s, reference, steps, notes, torques, n_samples)


def simulate(
    scenario: Scenario | str = "paper",
    params: RobotParameters | None = None,
    *,
    method: str = DEFAULT_METHOD,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    dt: float = DEFAULT_DT,
    prestress: bool = True,
    progress: bool = False,
    closed_loop: ClosedLoop | None = None,
    max_rhs_evaluations: int | None = None,
) -> SimulationResult:
    """Simulate a scenario on the attractive manifold (paper eq. 25, §3.5, §4).

    Parameters
    ----------
    scenario : Scenario or str
        A built-in name (``free``, ``torque``, ``paper``) or file, or a Scenario.
    params : RobotParameters, optional
        The robot (default: robot.md's).
    method, rtol, atol : str, float, float
        The :func:`scipy.integrate.solve_ivp` method and tolerances.
    dt : float
        Output sample period (s).
    prestress : bool
        False drops the prestress steps (to compare the TCP path with and without).
    progress : bool
        Show a progress bar (after one second) on the terminal.
    closed_loop : ClosedLoop, optional
        A closed loop built before (skips the build; ``build_time_s`` is then 0).
    max_rhs_evaluations : int, optional
        Stop (SimulationError, partial result kept) after this many right-hand-side
        evaluations; default :data:`MAX_RHS_EVALUATIONS`.

    Raises
    ------
    ScenarioError, KinematicsError, ParameterError
        For bad input, before any integration.
    SimulationError
        When the run must stop (near-singular matrix, integrator failure); its
        ``partial`` attribute holds the result up to that time.
    """
    params = params or default_parameters()
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    _check_settings(method, rtol, atol, dt, sc)
    n = params.n_arms
    ctrl = sc.controller
    src = sc.source or f"built-in scenario '{sc.name}'"
    prep = _prepare_run(params, sc, dt, prestress)
    x0, p_s, reference, steps, notes = prep.x0, prep.p_s, prep.reference, prep.steps, prep.notes
    torques, n_samples = prep.torques, prep.n_samples
    if closed_loop is None:
        outs = None
        if ctrl is not None:
            outs = robot_outputs(params, ctrl.extra_outputs, where=src)
        t_b = time.perf_counter()
        closed_loop = build_closed_loop(
            params,
            controller_outputs=outs,
            coupling_poles=(ctrl.coupling_poles if ctrl else None),
            tracking_poles=(ctrl.tracking_poles if ctrl else None),
            jacobian=method in ("Radau", "BDF", "LSODA"),
        )
        build_time = time.perf_counter() - t_b
    else:
        build_time = 0.0
    cl = closed_loop
    n_extra = (n - 2) if ctrl is not None else 0

    u_const = np.asarray(torques if torques is not None else np.zeros(n), float)
    T = sc.duration
    breaks = {0.0, T}
    if reference is not None:
        breaks |= {b for b in reference.breakpoints if 0 < b < T}
    breaks |= {t for t, _ in steps if 0 < t < T}
    breaks = sorted(breaks)
    t_samples = np.arange(n_samples) * dt
    if t_samples[-1] < T - 1e-12:
        t_samples = np.r_[t_samples, T]

    def y3_at(t: float) -> float:
        val = 0.0
        for ts, v in steps:
            if t >= ts:
                val = v
        return val

    w = np.zeros(cl.controller.n_reference) if cl.controller is not None else None

    def fill_w(t: float, y3: float) -> np.ndarray:
        y, dy, ddy = reference(t)
        w[0], w[1], w[2] = y[0], dy[0], ddy[0]
        w[3], w[4], w[5] = y[1], dy[1], ddy[1]
        if n_extra:
            w[6] = y3
        return w

    def drive(t: float, y3: float) -> np.ndarray:
        """The second input of the compiled functions: torques or the reference vector."""
        return u_const if w is None else fill_w(t, y3)

    max_rhs = MAX_RHS_EVALUATIONS if max_rhs_evaluations is None else int(max_rhs_evaluations)
    prog = _Progress(progress, T)
    rhs_f, jac_f, health_f = cl.rhs, cl.jac, cl.health
    n_state = x0.size
    counter = [0]
    capped, cap_mark = [False], [None]
    all_t, all_x = [], []
    stats = {"nfev": 0, "njev": 0, "nlu": 0}
    wall = 0.0
    x = x0.copy()
    failure: SimulationError | None = None
    for ia in range(len(breaks) - 1):
        ta, tb = breaks[ia], breaks[ia + 1]
        y3 = y3_at(0.5 * (ta + tb))
        last = ia == len(breaks) - 2
        mask = (t_samples >= ta - 1e-12) & ((t_samples < tb - 1e-12) | last)
        t_keep = np.clip(t_samples[mask], ta, tb)
        # tb is always evaluated (the next segment starts there), kept only if a sample
        t_eval = t_keep if (t_keep.size and t_keep[-1] == tb) else np.r_[t_keep, tb]

        def rhs(t, x, _y3=y3):
            counter[0] += 1
            if counter[0] & 255 == 0:
                prog.update(t)
            v = rhs_f(x, drive(t, _y3))
            if not math.isfinite(v.sum()):  # else scipy's step loop may never end
                raise _NonFinite(t)
            if counter[0] > max_rhs:
                capped[0] = True  # the event below ends the segment at the last step
            return v

        def ev(t, x, _y3=y3):  # terminal: a near-singular coupling or decoupling matrix
            if capped[0]:  # a sign change just before this step's end: stop there
                if cap_mark[0] is None:
                    cap_mark[0] = t - 1e-14 * (1.0 + abs(t))
                return cap_mark[0] - t
            return health_f(x, drive(t, _y3))[0] - HEALTH_MIN

        ev.terminal = True
        jac = None
        if jac_f is not None:
            def jac(t, x, _y3=y3):
                return jac_f(x, drive(t, _y3)).reshape(n_state, n_state, order="F")
        if ev(ta, x) < 0:  # events only see sign changes: check the segment's start
            failure = SimulationError(_singularity_message(cl, x, ta, drive(ta, y3)), t=ta)
            break
        kw: dict[str, Any] = {"rtol": rtol, "atol": atol, "events": ev}
        if jac is not None:
            kw["jac"] = jac
        tw = time.perf_counter()
        try:
            sol = solve_ivp(rhs, (ta, tb), x, method=method, t_eval=t_eval, **kw)
        except _NonFinite as exc:
            wall += time.perf_counter() - tw
            failure = SimulationError(
                f"the right-hand side became non-finite at t = {exc.t:.6g} s (a singular "
                "configuration or a diverging state); results up to t = "
                f"{ta:.6g} s are kept", t=exc.t)
            break
        wall += time.perf_counter() - tw
        stats["nfev"] += sol.nfev
        stats["njev"] += sol.njev
        stats["nlu"] += sol.nlu
        keep = min(sol.t.size, t_keep.size)
        all_t.append(sol.t[:keep])
        all_x.append(sol.y[:, :keep].T)
        if capped[0]:
            te = float(sol.t_events[0][0]) if sol.t_events[0].size else float(sol.t[-1])
            failure = SimulationError(
                f"stopped at t = {te:.6g} s after {max_rhs} right-hand-side evaluations "
                "(very fast or stiff dynamics, e.g. huge torques): try --method Radau, a "
                "looser --rtol, or a shorter duration; the results so far are kept", t=te)
            break
        if sol.status == 1 and sol.t_events[0].size:
            te = float(sol.t_events[0][0])
            xe = sol.y_events[0][0]
            msg = _singularity_message(cl, xe, te, drive(te, y3))
            failure = SimulationError(msg, t=te)
            break
        if sol.status < 0:
            failure = SimulationError(
                f"the integrator {method} failed at t = {sol.t[-1] if sol.t.size else ta:.6g} s: "
                f"{sol.message} (try a smaller --rtol/--atol or --method Radau)",
                t=float(sol.t[-1]) if sol.t.size else ta,
            )
            break
        x = sol.y[:, -1].copy()
    prog.close()
    tt = np.concatenate(all_t) if all_t else np.zeros(0)
    xx = np.vstack(all_x) if all_x else np.zeros((0, n_state))
    # outputs at the samples: prestress value right-continuous at its step times
    y3s = np.array([y3_at(t) for t in tt])
    nout = sum(cl.n_out.values())
    out = np.zeros((tt.size, nout))
    refs = np.zeros((tt.size, 2)) if reference is not None else None
    for k in range(tt.size):
        out[k] = cl.outputs(xx[k], drive(tt[k], y3s[k]))
        if refs is not None:
            refs[k] = w[[0, 3]]
    settings = {
        "method": method, "rtol": rtol, "atol": atol, "dt": dt,
        "prestress": prestress, "health_min": HEALTH_MIN,
        "coupling_poles": [list(pl) for pl in cl.feedback.poles],
        "tracking_poles": [list(pl) for pl in cl.controller.poles] if cl.controller else None,
        "relative_degrees": list(cl.controller.relative_degrees) if cl.controller else None,
        "breakpoints": breaks,
        "notes": notes,
    }
    consistent, c0 = _start_residual(cl, x0)
    result = SimulationResult.from_outputs(
        params=params,
        scenario=sc,
        t=tt,
        x=xx,
        out=out,
        n_out=cl.n_out,
        reference=refs,
        y3=y3s if n_extra else None,
        settings=settings,
        stats={
            "wall_time_s": wall,
            "build_time_s": build_time,
            "n_rhs_evaluations": int(stats["nfev"]),
            "n_jacobian_evaluations": int(stats["njev"]),
            "n_lu_decompositions": int(stats["nlu"]),
            "us_per_rhs_evaluation": 1e6 * wall / max(stats["nfev"], 1),
        },
        consistent_start=consistent,
        torque_free=(cl.controller is None and not np.any(u_const)),
        meta={"version": __version__, "parameters": parameters_to_dict(params),
              "scenario": scenario_to_dict(sc), "start_tcp_target": list(map(float, p_s)),
              "initial_residual": c0},
        error=str(failure) if failure else None,
    )
    if failure is not None:
        failure.partial = result
        raise failure
    return result


def _start_residual(cl: ClosedLoop, x0: np.ndarray) -> tuple[bool, float]:
    """Whether the start is consistent (|c|, |c'| below CONSISTENT_TOL) and max |c(x0)|."""
    s = cl.feedback.system
    n = cl.model.n_coordinates
    f = ca.Function("cons", [s.x, s.p], [s.c, ca.mtimes(ca.jacobian(s.c, s.x[:n]), s.x[n:])])
    c, cd = (np.abs(np.array(v)).max() for v in f(x0, s.p_value))
    return bool(c < CONSISTENT_TOL and cd < CONSISTENT_TOL), float(c)


def _singularity_message(cl: ClosedLoop, x: np.ndarray, t: float, w: np.ndarray) -> str:
    fb = cl.feedback
    s = fb.system
    f = ca.Function("m", [s.x, s.p], [fb.MB1])
    cond_mb1 = float(np.linalg.cond(np.array(f(x, s.p_value))))
    parts = [f"coupling matrix J M^-1 J^T condition number {cond_mb1:.3g}"]
    if cl.controller is not None:
        lin = cl.controller
        g = ca.Function("d", [s.x, lin.w, s.p, fb.alpha, lin.kappa], [lin.D])
        d = np.array(g(x, w, s.p_value, fb.alpha_value, lin.kappa_value))
        parts.insert(0, f"decoupling matrix condition number {np.linalg.cond(d):.3g}")
    return (f"near-singular configuration at t = {t:.6g} s: " + ", ".join(parts)
            + " (the robot approaches a singularity; change the path or the start)")


def _check_settings(method: str, rtol: float, atol: float, dt: float, sc: Scenario) -> None:
    if method not in METHODS:
        raise ScenarioError(f"--method {method!r}: choose one of {', '.join(METHODS)}")
    for name, v in (("--rtol", rtol), ("--atol", atol)):
        if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v < 1):
            raise ScenarioError(f"{name} {v!r}: must be a number in (0, 1)")
    if rtol < 100 * np.finfo(float).eps:
        raise ScenarioError(f"--rtol {rtol:g}: below 100 machine epsilons, the integrator "
                            "cannot reach it")
    if not (math.isfinite(dt) and 0 < dt <= sc.duration):
        raise ScenarioError(f"--dt {dt!r}: must be in (0, duration = {sc.duration:g} s]")
