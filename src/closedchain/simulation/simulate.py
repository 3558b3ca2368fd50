"""The robot's scenarios on the simulation core (robot.md S1-S3 and scenario files).

A thin adapter: the scenario says where the robot starts, which torques act
or which path the TCP tracks with which prestress steps; the robot is a
mechanism (:func:`closedchain.model.robot.robot_mechanism`), its analysis at
the home state gives the coupling feedback, and the run goes through the same
segments, integration and samples as any mechanism
(:mod:`closedchain.simulation.core`).  The result keeps robot.md's output
contract (:class:`~closedchain.simulation.results.SimulationResult`).

:func:`simulate` is also the general entry point: a
:class:`~closedchain.mechanics.Mechanism` as its first argument runs
:func:`closedchain.simulation.core.simulate_mechanism` (mechanism.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from closedchain import __version__
from closedchain.analysis import analyze_robot
from closedchain.errors import KinematicsError, ScenarioError, SettingsError
from closedchain.feedback.linearization import Output
from closedchain.feedback.tracking import Tracking, tracking_law
from closedchain.mechanics.mechanism import Mechanism
from closedchain.model import kinematics
from closedchain.model.robot import robot_mechanism
from closedchain.params import RobotParameters, default_parameters, parameters_to_dict
from closedchain.simulation import core
from closedchain.simulation import segments as seg_mod
from closedchain.simulation.closed_loop import ClosedLoop, build_closed_loop_of
from closedchain.simulation.compiled import CompiledDrive, path_drive
from closedchain.simulation.core import (  # noqa: F401 - the robot's settings, re-exported
    CONSISTENT_TOL,
    DEFAULT_ATOL,
    DEFAULT_DT,
    DEFAULT_METHOD,
    DEFAULT_RTOL,
    MAX_RHS_EVALUATIONS,
    MAX_SAMPLES,
    METHODS,
)
from closedchain.simulation.drive import ConstantDrive
from closedchain.simulation.integrate import HEALTH_MIN, Progress
from closedchain.simulation.loop_cache import cached_closed_loop
from closedchain.simulation.reference import Path, QuinticTimeLaw, Reference
from closedchain.simulation.results import SimulationResult
from closedchain.simulation.scenario import (
    Scenario,
    get_scenario,
    scenario_file_dict,
    scenario_to_dict,
)
from closedchain.simulation.trajectory import Trajectory


def build_closed_loop(
    params: RobotParameters,
    *,
    controller_outputs: list[Output] | None = None,
    coupling_poles: tuple[float, ...] | None = None,
    tracking_poles: tuple[float, ...] | None = None,
    jacobian: bool = False,
    prestress_policy: Any = None,
) -> ClosedLoop:
    """The robot's compiled closed loop: analysis at home, feedback, controller on N.

    ``controller_outputs`` (from :func:`robot_outputs`) selects the TCP
    controller; the reference is the run's (any path fits the same closed loop).
    """
    t0 = time.perf_counter()
    if coupling_poles is not None:
        from closedchain.params import ControllerParameters

        params = params.with_changes(controller=ControllerParameters(
            coupling_poles=tuple(coupling_poles),
            tracking_poles=params.controller.tracking_poles,
        ))
    mech = robot_mechanism(params)
    model, _cda, fb = analyze_robot(params, model=mech.producer)
    law = None
    if controller_outputs is not None:
        outs = _bind_tip_outputs(controller_outputs, mech)
        poles = tracking_poles or params.controller.tracking_poles
        spec = Tracking(outputs=outs, reference=[0.0] * len(outs), poles=poles)
        law = tracking_law(spec, mech, fb)
        if law.relative_degrees[:2] != (2, 2) or any(law.relative_degrees[2:]):
            from closedchain.errors import ModelError

            raise ModelError(  # the robot's reference gives y, y', y'' of the TCP only
                f"the TCP controller expects relative degrees (2, 2, 0, ...), found "
                f"{law.relative_degrees}"
            )
    cl = build_closed_loop_of(mech, fb, law, declared=("tips", "x_tcp", "y_tcp",
                                                       "kinetic_energy"),
                              jacobian=jacobian, model=model,
                              prestress_policy=prestress_policy)
    object.__setattr__(cl, "build_time_s", time.perf_counter() - t0)
    return cl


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


def _bind_tip_outputs(outs: list[Output], mech: Mechanism) -> list[Output]:
    """``x_tcp``/``y_tcp`` bound to the mechanism's declared outputs (arm 1's tip, eq. 27)."""
    return [Output(o.name, h=mech.declared_outputs[o.name])
            if o.name in ("x_tcp", "y_tcp") and o.h is None else o for o in outs]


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
        notes.append(f"built-in torques cycled to {n} arms: {[float(v) for v in torques]}")
    n_samples = int(math.floor(sc.duration / dt + 1e-9)) + 1
    core.check_samples(n_samples, f"{src}: duration {sc.duration:g} s at --dt {dt:g} s gives ",
                       "--dt")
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




_PREPARED: dict[Any, _Run] = {}


def _prepared_run(params: RobotParameters, sc: Scenario, dt: float, prestress: bool) -> _Run:
    """:func:`_prepare_run`, once per process for equal arguments (a run does not change it:
    its arrays are only read)."""
    try:
        key = (params, sc, float(dt), bool(prestress))
        hash(key)
    except TypeError:  # an unhashable scenario (lists inside): prepare afresh
        return _prepare_run(params, sc, dt, prestress)
    hit = _PREPARED.get(key)
    if hit is None:
        if len(_PREPARED) >= 64:
            _PREPARED.pop(next(iter(_PREPARED)))
        hit = _PREPARED[key] = _prepare_run(params, sc, dt, prestress)
        hit.x0.setflags(write=False)
    return hit


def robot_reference(reference: Reference, steps: Sequence[tuple[float, float]],
                    n_extra: int) -> Callable[[float], tuple[np.ndarray, ...]]:
    """``(y, y', y'')`` of the TCP controller's outputs: the path, then the prestress.

    The first extra output follows the prestress steps (right-continuous, robot.md
    S3), the others are held at zero.
    """
    zeros = np.zeros(n_extra)

    def ref(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        y, dy, ddy = reference(t)
        if not n_extra:
            return y, dy, ddy
        extra = zeros.copy()
        for ts, value in steps:
            if t >= ts:
                extra[0] = value
        return (np.concatenate((y, extra)), np.concatenate((dy, zeros)),
                np.concatenate((ddy, zeros)))

    return ref


class RobotReferenceDrive:
    """``w(t)`` of the robot's TCP controller, filled in place (the hot path of S3).

    The same vector as ``TrackingLaw.reference_vector`` of :func:`robot_reference`
    (``y, y', y''`` of the TCP's x and y, then the extra outputs, the first stepping with
    the prestress), without building arrays at every right-hand-side evaluation; the
    layout is that of the relative degrees (2, 2, 0, ...) that :func:`build_closed_loop`
    checks.
    """

    def __init__(self, reference: Reference, steps: Sequence[tuple[float, float]],
                 size: int) -> None:
        self.reference = reference
        self.steps = tuple(steps)
        self.buf = np.zeros(size)

    def __call__(self, t: float) -> np.ndarray:
        y, dy, ddy = self.reference(t)
        w = self.buf
        w[0], w[1], w[2] = y[0], dy[0], ddy[0]
        w[3], w[4], w[5] = y[1], dy[1], ddy[1]
        if w.size > 6:
            value = 0.0
            for ts, v in self.steps:
                if t >= ts:
                    value = v
            w[6] = value
        return w

    def compiled(self, segs: Any = None) -> CompiledDrive:
        """The same ``w(t)`` as CasADi expressions of t (the compiled integrator's)."""
        layout = [(np.array([k, 3 + k]), np.array([0, 1])) for k in range(3)]
        return path_drive(self.reference, layout, self.buf.size, self.steps,
                          6 if self.buf.size > 6 else None)


def _check_robot_loop(cl: Any, params: RobotParameters, ctrl: Any) -> None:
    """A ``closed_loop=`` must be the robot's, for these parameters and this kind of run."""
    from closedchain.errors import SettingsError

    model = getattr(cl, "model", None)
    if not isinstance(cl, ClosedLoop) or model is None or getattr(model, "params", None) is None:
        raise SettingsError("closed_loop= must be a closed loop of the robot "
                            "(closedchain.simulation.simulate.build_closed_loop)")
    import dataclasses

    if dataclasses.replace(model.params, controller=params.controller) != params:
        raise SettingsError("closed_loop= was built for other robot parameters than this "
                            "run's: build it with the same parameters, or leave it out")
    if (cl.tracking is None) != (ctrl is None):
        raise SettingsError("closed_loop= was built " + ("without" if cl.tracking is None
                            else "with") + " the TCP controller; this scenario is the other "
                            "way round")


def simulate(
    target: Mechanism | Scenario | str = "paper",
    params: RobotParameters | None = None,
    *,
    duration: float | None = None,
    q: Any = None,
    u: Any = None,
    inputs: Any = None,
    controller: Tracking | None = None,
    coupling_poles: Sequence[float] | None = None,
    breakpoints: Sequence[float] = (),
    method: str = DEFAULT_METHOD,
    rtol: float | None = None,
    atol: float | None = None,
    dt: float = DEFAULT_DT,
    prestress: bool = True,
    progress: bool = False,
    closed_loop: ClosedLoop | None = None,
    max_rhs_evaluations: int | None = None,
    _cli: bool = False,
) -> SimulationResult | Trajectory:
    """Simulate on the attractive manifold (paper eq. 25, §3.5, §4).

    Two forms:

    * ``simulate(mech, duration=..., q=..., u=..., inputs=..., controller=...)``
      for any :class:`~closedchain.mechanics.Mechanism`: see
      :func:`closedchain.simulation.core.simulate_mechanism`; returns a
      :class:`~closedchain.simulation.trajectory.Trajectory`;
    * ``simulate(scenario, params)`` for the robot: a built-in name (``free``,
      ``torque``, ``paper``), a scenario file or a Scenario, on the robot of
      ``params`` (default: robot.md's); returns a
      :class:`~closedchain.simulation.results.SimulationResult`.

    Parameters
    ----------
    method, rtol, atol : str, float, float
        The integrator: ``CVODES`` (default; SUNDIALS' Adams method stepping the
        compiled closed loop, no Python per step), ``CVODES-BDF``, or a
        :func:`scipy.integrate.solve_ivp` method; its tolerances (default: the
        method's, :func:`closedchain.simulation.core.default_tolerances`).
    dt : float
        Output sample period (s).
    prestress : bool
        Robot only: False drops the prestress steps (to compare the TCP path
        with and without).
    progress : bool
        Show a progress bar (after one second) on the terminal.
    closed_loop : ClosedLoop, optional
        A closed loop built before (skips the build; ``build_time_s`` is then 0).
    max_rhs_evaluations : int, optional
        Stop (SimulationError, partial result kept) after this many right-hand-side
        evaluations; default :data:`MAX_RHS_EVALUATIONS`.

    Raises
    ------
    ScenarioError, KinematicsError, ParameterError, ModelError
        For bad input, before any integration.
    SimulationError
        When the run must stop (near-singular matrix, integrator failure); its
        ``partial`` attribute holds the result up to that time.
    """
    if isinstance(target, Mechanism):
        if params is not None:
            raise ScenarioError("simulate(mechanism, ...): robot parameters do not apply to a "
                                "mechanism; give duration=, q=, u= as keywords")
        if prestress is not True:
            raise ScenarioError("simulate(mechanism, ...): prestress= is for the robot's "
                                "scenarios; give the prestress as a Tracking output")
        return core.simulate_mechanism(
            target, duration, q, u, inputs=inputs, controller=controller,
            coupling_poles=coupling_poles, method=method, rtol=rtol, atol=atol, dt=dt,
            breakpoints=breakpoints, progress=progress, closed_loop=closed_loop,
            max_rhs_evaluations=max_rhs_evaluations)
    general = {"duration": duration, "q": q, "u": u, "inputs": inputs,
               "controller": controller, "coupling_poles": coupling_poles}
    given = [k for k, v in general.items() if v is not None] + (
        ["breakpoints"] if breakpoints else [])
    if given:
        raise ScenarioError(f"simulate(scenario): {', '.join(given)} apply to a Mechanism "
                            "(cc.robot_mechanism(params) or Mechanism.from_system); a "
                            "scenario sets them in its file")
    if isinstance(target, Mechanism | Scenario | str):
        return _simulate_robot(target, params, method=method, rtol=rtol, atol=atol, dt=dt,
                               prestress=prestress, progress=progress,
                               closed_loop=closed_loop,
                               max_rhs_evaluations=max_rhs_evaluations, cli=_cli)
    raise ScenarioError(f"simulate: the first argument must be a Mechanism, a Scenario or a "
                        f"scenario name, got {type(target).__name__}")


def _simulate_robot(
    scenario: Scenario | str,
    params: RobotParameters | None,
    *,
    method: str,
    rtol: float | None,
    atol: float | None,
    dt: float,
    prestress: bool,
    progress: bool,
    closed_loop: ClosedLoop | None,
    max_rhs_evaluations: int | None,
    cli: bool = False,
) -> SimulationResult:
    params = params or default_parameters()
    sc = get_scenario(scenario) if isinstance(scenario, str) else scenario
    if method in METHODS:
        rtol, atol = core.default_tolerances(method, rtol, atol)
    core.check_settings(method, rtol, atol, dt, sc.duration, cli=cli)
    assert rtol is not None and atol is not None  # check_settings refuses None
    n = params.n_arms
    ctrl = sc.controller
    src = sc.source or f"built-in scenario '{sc.name}'"
    prep = _prepared_run(params, sc, dt, prestress)
    reused = closed_loop is not None
    if closed_loop is None:
        outs = robot_outputs(params, ctrl.extra_outputs, where=src) if ctrl else None
        t_b = time.perf_counter()
        c_poles = tuple(ctrl.coupling_poles) if ctrl and ctrl.coupling_poles else None
        t_poles = tuple(ctrl.tracking_poles) if ctrl and ctrl.tracking_poles else None
        jac = method in core.IMPLICIT_METHODS
        policy = ctrl.prestress_policy if ctrl is not None else None
        key = ("robot", params, repr(outs), c_poles, t_poles, jac, policy)
        try:
            closed_loop, reused = cached_closed_loop(key, lambda: build_closed_loop(
                params, controller_outputs=outs, coupling_poles=c_poles,
                tracking_poles=t_poles, jacobian=jac, prestress_policy=policy))
        except SettingsError as exc:  # poles of the scenario: name its file and key
            if ctrl is None:
                raise
            raise SettingsError(f"{src}: controller.{exc}") from None
        build_time = time.perf_counter() - t_b
    else:
        _check_robot_loop(closed_loop, params, ctrl)
        build_time = 0.0
    cl = closed_loop
    n_extra = (n - 2) if ctrl is not None else 0
    u_const = np.asarray(prep.torques if prep.torques is not None else np.zeros(n), float)
    breaks: list[float] = [t for t, _ in prep.steps]
    notes = list(prep.notes)  # this run's (the prepared run is shared by equal calls)
    if cl.tracking is None:
        drive: Any = ConstantDrive(u_const)
    else:
        # a tracking law only with a controller (checked above), and then a reference
        assert prep.reference is not None
        drive = RobotReferenceDrive(prep.reference, prep.steps, cl.tracking.n_reference)
        breaks += list(prep.reference.breakpoints)
        notes += [f"{src}: {w}" for w in _path_warnings(cl, prep)]
    segs = seg_mod.segments(sc.duration, dt, breaks)
    prog = Progress(progress, sc.duration)
    max_rhs = MAX_RHS_EVALUATIONS if max_rhs_evaluations is None else int(max_rhs_evaluations)
    integ, compiled = core.run_integration(cl, segs, prep.x0, drive, method=method,
                                           rtol=rtol, atol=atol, max_rhs=max_rhs,
                                           progress=prog, subject="robot")
    prog.close()
    settings = {
        "method": method, "rtol": rtol, "atol": atol, "dt": dt,
        "closed_loop": "reused" if reused else "built",
        "prestress": prestress, "health_min": HEALTH_MIN,
        "breakpoints": [0.0] + [s.tb for s in segs],
        "notes": notes,
    }
    traj = core._trajectory(cl.mechanism, cl, integ, prep.x0, drive, compiled, build_time,
                            settings, driven=cl.tracking is not None or bool(np.any(u_const)),
                            segs=segs)
    result = SimulationResult.from_trajectory(
        traj, params=params, scenario=sc, n_extra=n_extra,
        torque_free=(cl.tracking is None and not np.any(u_const)),
        meta={"version": __version__, "parameters": parameters_to_dict(params),
              "scenario": scenario_to_dict(sc), "scenario_file": scenario_file_dict(sc),
              "start_tcp_target": list(map(float, prep.p_s)),
              "initial_residual": traj.initial_residual},
    )
    policy = ctrl.prestress_policy if ctrl is not None else None
    if policy is not None and traj.t.size:
        report = policy_report(traj, policy)
        result.meta["prestress_policy"] = report
        if report["infeasible_from_s"] is not None:
            msg = (f"{src}: no prestress keeps every drive at margin {policy.margin:g} N m "
                   f"from t = {report['infeasible_from_s']:.6g} s (best margin there "
                   f"{report['best_margin_there']:.3g} N m)")
            if policy.strict and integ.failure is None:
                from closedchain.errors import SimulationError

                integ.failure = SimulationError(msg, t=report["infeasible_from_s"])
                # the result (and its summary.json) says so, as for any stopped run
                traj.settings["status"] = "failed"
                object.__setattr__(result, "error", msg)
                object.__setattr__(traj, "error", msg)
            else:
                traj.settings["notes"].append(msg)
    if integ.failure is not None:
        integ.failure.partial = result
        raise integ.failure
    return result


def _path_warnings(cl: ClosedLoop, prep: _Run) -> list[str]:
    """:func:`~closedchain.workspace.path_warnings` of the run's reference, once per
    closed loop and prepared run (every run that uses them gets the warnings)."""
    from closedchain.workspace import path_warnings

    def build() -> tuple[_Run, list[str]]:
        return prep, path_warnings(cl, prep.reference)

    hit = cl.memo(("path_warnings", id(prep)), build)
    if hit[0] is not prep:  # another prepared run at a reused address
        hit = build()
        cl._memo[("path_warnings", id(prep))] = hit
    return hit[1]


def policy_report(traj: Trajectory, policy: Any) -> dict[str, Any]:
    """What the backlash-free policy achieved over a run, against the constant prestress
    that meets the same margin (from ``tau = tau0 + g y3`` at every sample)."""
    d = traj.samples.driven
    tau, margin = traj.inputs, d["margin"][:, 0]
    tau0, g = d["tau0"], d["dtau_dy3"]
    s = np.asarray(policy.signs)
    bad = np.flatnonzero(margin < policy.margin - 1e-9)
    common = {
        "kind": policy.kind, "margin": policy.margin, "signs": list(policy.signs),
        "min_signed_torque": float(np.min(tau * s)),
        "peak_abs_torque": float(np.max(np.abs(tau))),
        "infeasible_from_s": float(traj.t[bad[0]]) if bad.size else None,
        "best_margin_there": float(margin[bad[0]]) if bad.size else None,
    }
    if g.shape[1] != tau0.shape[1]:  # several redundant drives: no scalar comparison
        return {**common, "constant_prestress": None, "peak_abs_torque_constant": None}
    k, h = tau0 * s, g * s
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = (policy.margin - k) / h
    lo = np.max(np.where(h > 0, bound, -np.inf), axis=1)
    hi = np.min(np.where(h < 0, bound, np.inf), axis=1)
    lo_c, hi_c = float(np.max(lo)), float(np.min(hi))
    constant = None if lo_c > hi_c else float(min(max(0.0, lo_c), hi_c))
    peak_const = (None if constant is None
                  else float(np.max(np.abs(tau0 + g * constant))))
    return {**common, "constant_prestress": constant, "peak_abs_torque_constant": peak_const}
