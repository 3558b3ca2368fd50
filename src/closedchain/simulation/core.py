"""One simulation core for any mechanism (paper eq. 25 on the attractive manifold N).

:func:`simulate_mechanism` is ``cc.simulate(mech, ...)`` (mechanism.md): the
constraint dynamics algorithm at the start state, the coupling feedback with
its poles, optionally the tracking law on N, the compiled closed loop, then
segments (:mod:`~closedchain.simulation.segments`), integration
(:mod:`~closedchain.simulation.integrate`), samples and the
:class:`~closedchain.simulation.trajectory.Trajectory`.  The robot's
scenarios (:mod:`closedchain.simulation.simulate`) are an adapter on the same
parts.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from closedchain.cda.algorithm import ConstraintDynamicsResult, constraint_dynamics
from closedchain.errors import ModelError, RankConditionError, ScenarioError, SettingsError
from closedchain.feedback.coupling import CouplingFeedback, check_poles, coupling_feedback
from closedchain.feedback.tracking import Tracking, tracking_law
from closedchain.simulation import segments as seg_mod
from closedchain.simulation.closed_loop import ClosedLoop, build_closed_loop_of
from closedchain.simulation.compiled import (
    COMPILED_METHODS,
    CompiledDrive,
    fallback_method,
    integrate_compiled,
)
from closedchain.simulation.drive import ReferenceDrive, input_drive
from closedchain.simulation.integrate import HEALTH_MIN, Integration, Progress, integrate
from closedchain.simulation.loop_cache import cached_closed_loop
from closedchain.simulation.samples import Samples
from closedchain.simulation.settings import (  # noqa: F401 - re-exported
    COMPILED_ATOL,
    COMPILED_RTOL,
    CONSISTENT_TOL,
    DEFAULT_ATOL,
    DEFAULT_COUPLING_POLES,
    DEFAULT_DT,
    DEFAULT_METHOD,
    DEFAULT_RTOL,
    IMPLICIT_METHODS,
    MAX_RHS_EVALUATIONS,
    MAX_SAMPLES,
    METHODS,
    SETTLE_TIME_CONSTANTS,
)
from closedchain.simulation.trajectory import Trajectory


def default_tolerances(method: str, rtol: float | None = None, atol: float | None = None
                       ) -> tuple[float, float]:
    """``(rtol, atol)``: the given ones, or the method's defaults."""
    compiled = method in COMPILED_METHODS
    return (rtol if rtol is not None else (COMPILED_RTOL if compiled else DEFAULT_RTOL),
            atol if atol is not None else (COMPILED_ATOL if compiled else DEFAULT_ATOL))


def check_settings(method: str, rtol: float | None, atol: float | None, dt: float,
                   duration: float, *, cli: bool = True) -> None:
    """The integrator settings, refused (:class:`SettingsError`) in the caller's words
    (a tolerance of None, not filled in by :func:`default_tolerances`, is refused)."""
    name = (lambda k: f"--{k}") if cli else (lambda k: f"{k}=")
    if method not in METHODS:
        raise SettingsError(f"{name('method')}{'' if not cli else ' '}{method!r}: choose one "
                            f"of {', '.join(METHODS)}")
    for key, v in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(v, int | float) and math.isfinite(v) and 0 < v < 1):
            raise SettingsError(f"{name(key)}{'' if not cli else ' '}{v!r}: must be a number "
                                "in (0, 1)")
    assert rtol is not None  # refused just above
    if rtol < 100 * np.finfo(float).eps:
        raise SettingsError(f"{name('rtol')}{'' if not cli else ' '}{rtol:g}: below 100 "
                            "machine epsilons, the integrator cannot reach it")
    if not (isinstance(dt, int | float) and math.isfinite(dt) and 0 < dt <= duration):
        raise SettingsError(f"{name('dt')}{'' if not cli else ' '}{dt!r}: must be in "
                            f"(0, duration = {duration:g} s]")


#: peak memory of one output sample over a run (states, outputs, the CSV rows being
#: written): measured 660-800 B for the robot (benchmarks/README.md), with a margin
BYTES_PER_SAMPLE = 1000


def available_memory() -> int | None:
    """Bytes of memory available to this process now (Linux: MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import os

        return int(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return None


def check_samples(n_samples: int, where: str, dt_name: str) -> None:
    """Refuse a run with more samples than :data:`MAX_SAMPLES` or than the available memory
    holds (at :data:`BYTES_PER_SAMPLE` each, leaving a fifth free), before integrating."""
    if n_samples > MAX_SAMPLES:
        raise SettingsError(f"{where}{n_samples:.3g} output samples, more than "
                            f"{MAX_SAMPLES:.0e}: increase {dt_name} or shorten the duration")
    avail = available_memory()
    need = n_samples * BYTES_PER_SAMPLE
    if avail is not None and need > 0.8 * avail:
        raise SettingsError(f"{where}{n_samples:.3g} output samples need about "
                            f"{need / 1e9:.2g} GB of memory, {avail / 1e9:.2g} GB are "
                            f"available: increase {dt_name} or shorten the duration")


def analyze_at(mech: Any, x0: np.ndarray, *, n_points: int = 6, spread: Any = 0.05,
               seed: int = 0) -> ConstraintDynamicsResult:
    """The constraint dynamics algorithm at (and around) a state, irregularities recorded."""
    return constraint_dynamics(mech.system, x0, n_points=n_points, spread=spread, seed=seed,
                               strict=False)


def build_closed_loop_for(
    mech: Any,
    x0: np.ndarray,
    *,
    controller: Tracking | None = None,
    coupling_poles: Sequence[float] = DEFAULT_COUPLING_POLES,
    jacobian: bool = False,
) -> ClosedLoop:
    """Algorithm, feedback (and tracking law) at ``x0``, compiled: the closed loop of a run."""
    t0 = time.perf_counter()
    cda = analyze_at(mech, x0)
    if not cda.regular:
        first = cda.irregularities[0]
        raise RankConditionError(
            f"{mech.name}: the start state is not a regular point of the constraint "
            f"dynamics algorithm: {first.message}", step=first.step, what=first.what,
            rank=first.rank, expected=first.expected, point=first.point)
    fb = coupling_feedback(cda, coupling_poles)
    law = tracking_law(controller, mech, fb) if controller is not None else None
    cl = build_closed_loop_of(mech, fb, law, jacobian=jacobian)
    object.__setattr__(cl, "build_time_s", time.perf_counter() - t0)
    return cl


def start_residual(feedback: CouplingFeedback, x0: np.ndarray,
                   cl: ClosedLoop | None = None) -> tuple[bool, float]:
    """Whether every restriction vanishes at ``x0`` (to CONSISTENT_TOL), and max |c(x0)|."""
    cda = feedback.cda
    s = feedback.system

    def build() -> ca.Function:
        return ca.Function("cons", [s.x, s.p], [cda.phi, s.c])

    def evaluate() -> tuple[np.ndarray, np.ndarray]:
        f = build() if cl is None else cl.memo("consistency", build)
        return tuple(np.abs(np.array(v)).ravel() for v in f(x0, s.p_value))

    x0 = np.asarray(x0, float)
    phi, c = evaluate() if cl is None else cl.memo(("start", x0.tobytes()), evaluate)
    return bool(phi.max(initial=0.0) < CONSISTENT_TOL), float(c.max(initial=0.0))


def settle_time(feedback: CouplingFeedback) -> float:
    slowest = min((abs(p) for chain in feedback.poles for p in chain), default=25.0)
    return SETTLE_TIME_CONSTANTS / slowest


def run_integration(cl: ClosedLoop, segs: list[seg_mod.Segment], x0: np.ndarray,
                    drive: Any, *, method: str, rtol: float, atol: float, max_rhs: int,
                    progress: Progress, subject: str = "mechanism"
                    ) -> tuple[Integration, CompiledDrive | None]:
    """Integrate the segments with ``method``: CVODES on the compiled drive where there is
    one (a drive of Python functions runs on solve_ivp instead, and the note says so)."""
    compiled = drive.compiled(segs) if method in COMPILED_METHODS else None
    if compiled is not None:
        return integrate_compiled(cl, segs, x0, compiled, drive, method=method, rtol=rtol,
                                  atol=atol, max_rhs=max_rhs, progress=progress,
                                  subject=subject), compiled
    if method in COMPILED_METHODS:
        fallback = fallback_method(method)
        integ = integrate(cl, segs, x0, drive, method=fallback, rtol=rtol, atol=atol,
                          max_rhs=max_rhs, progress=progress, subject=subject)
        integ.notes.append(f"{method} needs the inputs as constants, functions of t that "
                           "trace to CasADi expressions (numpy, no branches on t) or paths; "
                           f"these ran on solve_ivp {fallback}")
        return integ, None
    return integrate(cl, segs, x0, drive, method=method, rtol=rtol, atol=atol,
                     max_rhs=max_rhs, progress=progress, subject=subject), None


def _check_closed_loop(cl: ClosedLoop, mech: Any, controller: Tracking | None) -> None:
    if cl.mechanism is not mech:
        raise ModelError("closed_loop= was built for another mechanism")
    if (cl.tracking is None) != (controller is None):
        raise ModelError("closed_loop= was built " + ("without" if cl.tracking is None else
                         "with") + " a controller, this run is the other way round")


def simulate_mechanism(
    mech: Any,
    duration: float | None = None,
    q: Any = None,
    u: Any = None,
    *,
    inputs: Any = None,
    controller: Tracking | None = None,
    coupling_poles: Sequence[float] | None = None,
    method: str = DEFAULT_METHOD,
    rtol: float | None = None,
    atol: float | None = None,
    dt: float = DEFAULT_DT,
    breakpoints: Sequence[float] = (),
    progress: bool = False,
    closed_loop: ClosedLoop | None = None,
    max_rhs_evaluations: int | None = None,
) -> Trajectory:
    """Simulate a mechanism on the attractive manifold N (mechanism.md, paper eq. 25).

    Parameters
    ----------
    mech : Mechanism
    duration : float
        End time (s); the run starts at ``t = 0``.
    q, u : sequence or mapping
        Start coordinates and speeds (mechanism order, or by name); ``u``
        defaults to zero.  An inconsistent start is pulled onto N by the
        coupling poles.
    inputs : mapping or sequence, optional
        Constants or callables of ``t`` per input (default 0); not with a controller.
    controller : Tracking, optional
        The tracking law on N; it computes the inputs.
    coupling_poles : sequence of float
        Poles of every constraint residual (default ``-25, -25``).
    method, rtol, atol, dt
        The integrator (``CVODES``, the default, or ``CVODES-BDF``: SUNDIALS with the
        compiled right-hand side; or a :func:`scipy.integrate.solve_ivp` method), its
        tolerances (default: the method's, see :func:`default_tolerances`), and the
        output sample period.
    breakpoints : sequence of float
        Times where an input is not smooth: the run is integrated piecewise.
    closed_loop : ClosedLoop, optional
        One built before for this mechanism and controller (``build_time_s`` 0).

    Raises
    ------
    ModelError, ScenarioError
        Bad arguments, before any integration.
    RankConditionError
        The start state is not a regular point of the algorithm.
    SimulationError
        The run had to stop; ``partial`` holds the trajectory so far.
    """
    if duration is None:
        raise ScenarioError(f"simulate({mech.name}): give duration= (s)")
    try:
        duration = float(duration)
    except (TypeError, ValueError):
        raise ScenarioError(f"duration={duration!r}: must be a number of seconds") from None
    if not (math.isfinite(duration) and duration > 0):
        raise ScenarioError(f"duration={duration!r}: must be a positive number of seconds")
    if method in METHODS:
        rtol, atol = default_tolerances(method, rtol, atol)
    check_settings(method, rtol, atol, dt, duration, cli=False)
    assert rtol is not None and atol is not None  # check_settings refuses None
    check_samples(seg_mod.n_samples(duration, dt),
                  f"duration {duration:g} s at dt={dt:g} gives ", "dt")
    if controller is not None and inputs is not None:
        raise ScenarioError("give inputs= or controller=, not both: the controller computes "
                            "the inputs")
    if controller is not None and not isinstance(controller, Tracking):
        raise ScenarioError(f"controller= must be a closedchain.Tracking, got "
                            f"{type(controller).__name__}")
    x0 = mech.state(q, u)
    drive_in = input_drive(mech, inputs) if controller is None else None
    t_b = time.perf_counter()
    reused = False
    if closed_loop is None:
        poles = DEFAULT_COUPLING_POLES if coupling_poles is None else check_poles(
            coupling_poles, "coupling_poles")
        jac = method in IMPLICIT_METHODS
        key = ("mechanism", id(mech), x0.tobytes(), _controller_key(controller), poles, jac)
        cl, reused = cached_closed_loop(key, lambda: build_closed_loop_for(
            mech, x0, controller=controller, coupling_poles=poles, jacobian=jac))
        if reused and controller is not None and cl.tracking.spec is not controller:
            cl = _with_reference(cl, controller)
        build_time = (0.0 if reused else mech.build_time_s) + (time.perf_counter() - t_b)
    else:
        _check_closed_loop(closed_loop, mech, controller)
        cl, build_time = closed_loop, 0.0
    drive = ReferenceDrive(cl.tracking) if cl.tracking is not None else drive_in
    # no tracking law only without a controller (checked above), and then drive_in is set
    assert drive is not None
    breaks = [*breakpoints, *(controller.all_breakpoints() if controller else ())]
    segs = seg_mod.segments(duration, dt, breaks)
    prog = Progress(progress, duration)
    max_rhs = MAX_RHS_EVALUATIONS if max_rhs_evaluations is None else int(max_rhs_evaluations)
    integ, compiled = run_integration(cl, segs, x0, drive, method=method, rtol=rtol,
                                      atol=atol, max_rhs=max_rhs, progress=prog)
    prog.close()
    traj = _trajectory(mech, cl, integ, x0, drive, compiled, build_time, {
        "closed_loop": "reused" if reused or closed_loop is not None else "built",
        "method": method, "rtol": rtol, "atol": atol, "dt": dt, "duration": duration,
        "breakpoints": [0.0] + [s.tb for s in segs], "health_min": HEALTH_MIN,
    }, driven=controller is not None or _driven(drive_in), segs=segs)
    if integ.failure is not None:
        integ.failure.partial = traj
        raise integ.failure
    return traj


def _controller_key(controller: Tracking | None) -> Any:
    """What the closed loop depends on in a controller: its outputs, poles and names (the
    reference enters as the drive, so another reference reuses the closed loop)."""
    if controller is None:
        return None
    return (repr(list(controller.outputs)), tuple(float(p) for p in controller.poles),
            None if controller.names is None else tuple(controller.names))


def _with_reference(cl: ClosedLoop, controller: Tracking) -> ClosedLoop:
    """The closed loop ``cl`` tracking ``controller``'s reference (its compiled code, its
    integrators and the rest shared)."""
    import dataclasses

    assert cl.tracking is not None  # a closed loop built with a controller
    law = cl.tracking.with_reference(controller.reference, controller.all_breakpoints())
    law = dataclasses.replace(law, spec=controller)
    return dataclasses.replace(cl, tracking=law, _memo=cl._memo)


def _driven(drive: Any) -> bool:
    if drive is None:
        return True
    const = getattr(drive, "value", None)
    return const is None or bool(np.any(const))


def _trajectory(mech: Any, cl: ClosedLoop, integ: Integration, x0: np.ndarray,
                drive: Callable[[float], np.ndarray], compiled: CompiledDrive | None,
                build_time: float, settings: dict[str, Any], *, driven: bool,
                segs: Sequence[seg_mod.Segment] | None = None) -> Trajectory:
    n_state = x0.size
    tt, xx = integ.samples(n_state)
    seg_index = (np.concatenate(integ.segment_index) if integ.segment_index
                 else np.zeros(0, int))
    samples = Samples(cl, tt, xx, seg_index, integ.thetas, compiled, drive, segs)
    fb = cl.feedback
    cda = fb.cda
    consistent, c0 = start_residual(fb, x0, cl)
    from closedchain.errors import InterruptedRun

    status = ("ok" if integ.failure is None else
              "interrupted" if isinstance(integ.failure, InterruptedRun) else "failed")
    settings = {**settings,
                "status": status,
                "integrator": integ.integrator,
                "notes": [*settings.get("notes", ()), *integ.notes],
                "coupling_poles": [list(pl) for pl in fb.poles],
                "tracking_poles": ([list(pl) for pl in cl.controller.poles]
                                   if cl.controller else None),
                "relative_degrees": (list(cl.controller.relative_degrees)
                                     if cl.controller else None),
                "manifold_dim": cda.manifold_dim, "dof": cda.dof,
                "n_redundant_constraints": cda.n_redundant_constraints,
                "constraint_forces_unique": cda.constraint_forces_unique}
    stats = {
        "wall_time_s": integ.wall,
        "build_time_s": build_time,
        "n_rhs_evaluations": int(integ.nfev),
        "n_jacobian_evaluations": int(integ.njev),
        "n_lu_decompositions": int(integ.nlu),
        "n_health_evaluations": int(integ.n_health),
        "us_per_rhs_evaluation": 1e6 * integ.wall / max(integ.nfev, 1),
    }
    return Trajectory(
        mechanism=mech, t=tt, x=xx, samples=samples,
        output_names=cl.tracking.names if cl.tracking is not None else (),
        settings=settings, stats=stats,
        consistent_start=consistent, initial_residual=c0, settle_time_s=settle_time(fb),
        driven=driven, error=str(integ.failure) if integ.failure else None,
    )
