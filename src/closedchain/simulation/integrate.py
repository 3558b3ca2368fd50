"""Integrating the closed loop segment by segment (:func:`scipy.integrate.solve_ivp`).

One segment is one ``solve_ivp`` call from the state where the previous one
ended.  A terminal event watches the health of the coupling and decoupling
matrices (a near-singular configuration stops the run with the time and the
condition numbers); a non-finite right-hand side, an integrator failure and
the evaluation cap stop it too.  Whatever stops a run, the samples integrated
so far are kept.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from closedchain.errors import ModelError, SimulationError
from closedchain.simulation.closed_loop import ClosedLoop, conditions
from closedchain.simulation.segments import Segment

#: the run stops when |det D| / prod ||D_i|| of the decoupling matrix, or of
#: M_B1 (the coupling matrix J M^-1 J^T), falls below this (near-singular).
HEALTH_MIN = 1e-6


class InputFunctionError(ModelError):
    """A user's input or reference function raised during the run (converted to a stop)."""

    def __init__(self, message: str, t: float) -> None:
        super().__init__(message)
        self.t = t


class _NonFinite(ArithmeticError):
    def __init__(self, t: float) -> None:
        super().__init__(t)
        self.t = t


class Progress:
    """A progress bar over simulated time (tqdm, shown after one second)."""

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


@dataclass
class Integration:
    """What integrating all segments produced (samples, statistics, why it stopped)."""

    t: list[np.ndarray] = field(default_factory=list)
    x: list[np.ndarray] = field(default_factory=list)
    nfev: int = 0
    njev: int = 0
    nlu: int = 0
    wall: float = 0.0
    failure: SimulationError | None = None
    #: which integrator ran (for the summary), and what it had to hand over
    integrator: str = ""
    notes: list[str] = field(default_factory=list)
    #: each sample's segment (one array per integrated segment), and the compiled drive
    #: parameters of the segments that CVODES integrated (by segment index)
    segment_index: list[np.ndarray] = field(default_factory=list)
    thetas: dict[int, np.ndarray] = field(default_factory=dict)
    n_health: int = 0

    def interrupt(self, exc: BaseException) -> None:
        """Record SIGINT/SIGTERM as the reason the run stopped (the samples stay)."""
        from closedchain.errors import InterruptedRun

        signal = getattr(exc, "signal", "SIGINT")
        t_end = float(self.t[-1][-1]) if self.t and self.t[-1].size else 0.0
        self.failure = InterruptedRun(signal, t_end)

    def samples(self, n_state: int) -> tuple[np.ndarray, np.ndarray]:
        tt = np.concatenate(self.t) if self.t else np.zeros(0)
        xx = np.vstack(self.x) if self.x else np.zeros((0, n_state))
        return tt, xx


def singularity_message(cl: ClosedLoop, x: np.ndarray, t: float, drive: np.ndarray,
                        subject: str = "mechanism") -> str:
    parts = _condition_parts(conditions(cl, x, drive))
    return (f"near-singular configuration at t = {t:.6g} s: " + ", ".join(parts)
            + f" (the {subject} approaches a singularity; change the path or the start)")


def _condition_parts(cond: dict[str, float]) -> list[str]:
    """The condition numbers of :func:`~closedchain.simulation.closed_loop.conditions`, in words."""
    parts = [f"coupling matrix J M^-1 J^T condition number {cond['coupling']:.3g}"]
    if cond.get("row_size", 1.0) < 1e-3:
        parts.append(f"a closure's row of it at {cond['row_size']:.2g} of its size on N "
                     "(its Jacobian vanishes)")
    if "decoupling" in cond:
        parts.insert(0, f"decoupling matrix condition number {cond['decoupling']:.3g}")
    return parts


class _Counter:
    def __init__(self, cap: int, progress: Progress) -> None:
        self.n = 0
        self.cap = cap
        self.capped = False
        self.mark: float | None = None
        self.progress = progress


def _segment_functions(cl: ClosedLoop, seg: Segment, drive_at: Callable[[float], np.ndarray],
                       count: _Counter) -> tuple[Any, Any, Any]:
    rhs_f, jac_f, health_f = cl.rhs, cl.jac, cl.health
    inside = seg.inside

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        count.n += 1
        if count.n & 255 == 0:
            count.progress.update(t)
        v = rhs_f(x, drive_at(inside(t)))
        if not math.isfinite(v.sum()):  # else scipy's step loop may never end
            raise _NonFinite(t)
        if count.n > count.cap:
            count.capped = True  # the event below ends the segment at the last step
        return v

    def event(t: float, x: np.ndarray) -> float:  # terminal: a near-singular matrix
        if count.capped:  # a sign change just before this step's end: stop there
            if count.mark is None:
                count.mark = t - 1e-14 * (1.0 + abs(t))
            return count.mark - t
        return health_f(x, drive_at(inside(t)))[0] - HEALTH_MIN

    event.terminal = True  # type: ignore[attr-defined]
    jac = None
    if jac_f is not None:
        n = cl.feedback.system.state_dim

        def jac(t: float, x: np.ndarray) -> np.ndarray:
            return jac_f(x, drive_at(inside(t))).reshape(n, n, order="F")

    return rhs, event, jac


def integrate(
    cl: ClosedLoop,
    segs: list[Segment],
    x0: np.ndarray,
    drive_at: Callable[[float], np.ndarray],
    *,
    method: str,
    rtol: float,
    atol: float,
    max_rhs: int,
    progress: Progress,
    subject: str = "mechanism",
    spent: int = 0,
) -> Integration:
    """Integrate every segment in turn; stop (keeping the samples so far) on a failure.

    ``spent`` evaluations count against ``max_rhs`` already (used before, elsewhere).
    """
    res = Integration(integrator=f"{method} (scipy.integrate.solve_ivp)")
    segs = [piece for seg in segs for piece in _pieces(seg)]
    try:
        with deferred_signals() as signals:
            _integrate_segments(cl, segs, x0, drive_at, res, method=method, rtol=rtol,
                                atol=atol, max_rhs=max_rhs, progress=progress,
                                subject=subject, spent=spent, signals=signals)
    except KeyboardInterrupt as exc:  # SIGINT / SIGTERM: the segments done so far stay
        res.interrupt(exc)
    return res


class _Signals:
    """The first SIGINT/SIGTERM during a run, recorded (``pending``) to be acted on at
    the next check point (the end of a piece or a chunk); a second one acts at once."""

    def __init__(self) -> None:
        self.pending: str | None = None

    def check(self) -> None:
        if self.pending is not None:
            from closedchain.errors import Interrupted

            raise Interrupted(self.pending)


@contextlib.contextmanager
def deferred_signals() -> Iterator[_Signals]:
    """Within: SIGINT and SIGTERM (where Python handles them: the CLI, or SIGINT's default
    KeyboardInterrupt) are recorded, so that compiled code and the integrator finish the
    step they are in and the run stops with its samples at the next check point."""
    import signal

    from closedchain.errors import Interrupted

    state = _Signals()
    previous: dict[signal.Signals, Any] = {}

    def handler(signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if state.pending is None:
            state.pending = name
            return
        raise Interrupted(name)  # a second signal: stop now

    try:
        for signum in (signal.SIGINT, signal.SIGTERM):
            if callable(signal.getsignal(signum)):
                previous[signum] = signal.signal(signum, handler)
    except ValueError:  # not the main thread: signals stay as they are
        previous.clear()
    try:
        yield state
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


#: most samples of one solve_ivp call: a longer segment is integrated in pieces (growing
#: from a sixteenth of this), so that an interrupted run keeps the pieces done
PIECE_SAMPLES = 5_000


def _pieces(seg: Segment) -> list[Segment]:
    """``seg`` cut at samples into pieces of at most :data:`PIECE_SAMPLES` samples (the
    drive is smooth inside a segment, so a cut changes the run by the tolerance only)."""
    n = seg.t_keep.size
    if n <= PIECE_SAMPLES:
        return [seg]
    out = []
    a, size = 0, PIECE_SAMPLES // 16  # small pieces first: a signal soon after the start
    while a < n:                      # still finds one done
        b = min(a + size, n)
        size = min(2 * size, PIECE_SAMPLES)
        tb = seg.tb if b == n else float(seg.t_keep[b])
        out.append(Segment(seg.index, float(seg.t_keep[a]) if a else seg.ta, tb,
                           seg.t_keep[a:b], seg.last and b == n))
        a = b
    return out


def _integrate_segments(cl: ClosedLoop, segs: list[Segment], x0: np.ndarray,
                        drive_at: Callable[[float], np.ndarray], res: Integration, *,
                        method: str, rtol: float, atol: float, max_rhs: int,
                        progress: Progress, subject: str, spent: int,
                        signals: _Signals | None = None) -> None:
    count = _Counter(max_rhs, progress)
    count.n = spent
    x = np.array(x0, float)
    for seg in segs:
        if signals is not None:
            signals.check()
        rhs, event, jac = _segment_functions(cl, seg, drive_at, count)
        if event(seg.ta, x) < 0:  # events only see sign changes: check the segment's start
            res.failure = SimulationError(singularity_message(
                cl, x, seg.ta, drive_at(seg.inside(seg.ta)), subject), t=seg.ta)
            break
        kw: dict[str, Any] = {"rtol": rtol, "atol": atol, "events": event}
        if jac is not None:
            kw["jac"] = jac
        tw = time.perf_counter()
        try:
            sol = solve_ivp(rhs, (seg.ta, seg.tb), x, method=method, t_eval=seg.t_eval, **kw)
        except (_NonFinite, InputFunctionError) as exc:
            res.wall += time.perf_counter() - tw
            kept = _up_to(rhs, seg, x, exc.t, method, kw)
            if kept is not None:
                res.t.append(kept.t)
                res.x.append(kept.y.T)
                res.segment_index.append(np.full(kept.t.size, seg.index))
                res.nfev += kept.nfev
            t_kept = float(kept.t[-1]) if kept is not None and kept.t.size else seg.ta
            if isinstance(exc, _NonFinite):
                msg = (f"the right-hand side became non-finite at t = {exc.t:.6g} s (a "
                       "singular configuration or a diverging state)")
            else:
                msg = str(exc)
            res.failure = SimulationError(f"{msg}; results up to t = {t_kept:.6g} s are kept",
                                          t=exc.t)
            break
        res.wall += time.perf_counter() - tw
        res.nfev += sol.nfev
        res.njev += sol.njev
        res.nlu += sol.nlu
        # solve_ivp leaves lists where it fails before the first sample
        sol.t = np.atleast_1d(np.asarray(sol.t, float))
        sol.y = np.asarray(sol.y, float).reshape(x.size, sol.t.size)
        keep = min(sol.t.size, seg.t_keep.size)
        res.t.append(sol.t[:keep])
        res.x.append(sol.y[:, :keep].T)
        res.segment_index.append(np.full(keep, seg.index))
        failure = _stop_reason(cl, sol, seg, count, drive_at, method, subject)
        if failure is not None:
            res.failure = failure
            break
        x = sol.y[:, -1].copy()
    return


def _up_to(rhs: Any, seg: Segment, x: np.ndarray, t_fail: float, method: str,
           kw: dict[str, Any]) -> Any:
    """The samples of a segment before a failure at ``t_fail``: integrated once more, to
    the last sample before it (and, if a stage of that run fails too, to the sample before
    that failure, which is earlier), so that no failing evaluation is reached."""
    for _ in range(20):
        before = seg.t_keep[seg.t_keep < t_fail]
        if not before.size:
            return None
        if before.size == 1:  # the failure is before the second sample: keep the start
            return SimpleNamespace(t=before, y=np.asarray(x, float)[:, None], nfev=0)
        t_end = float(before[-1])
        t_eval = before
        try:
            sol = solve_ivp(rhs, (seg.ta, t_end), x, method=method, t_eval=t_eval, **kw)
        except (_NonFinite, InputFunctionError) as exc:
            t_fail = exc.t
            continue
        return sol if sol.status >= 0 else None
    return None


def cap_message(t: float, cap: int) -> str:
    """Why a run stopped at the evaluation cap, and what to try."""
    return (f"stopped at t = {t:.6g} s after {cap} right-hand-side evaluations (very fast "
            "or stiff dynamics, e.g. huge torques): try the Radau method, a looser rtol, "
            "or a shorter duration; the results so far are kept")


def _stop_reason(cl: ClosedLoop, sol: Any, seg: Segment, count: _Counter,
                 drive_at: Callable[[float], np.ndarray], method: str,
                 subject: str) -> SimulationError | None:
    if count.capped:
        te = float(sol.t_events[0][0]) if sol.t_events[0].size else float(sol.t[-1])
        return SimulationError(cap_message(te, count.cap), t=te)
    if sol.status == 1 and sol.t_events[0].size:
        te = float(sol.t_events[0][0])
        msg = singularity_message(cl, sol.y_events[0][0], te, drive_at(seg.inside(te)),
                                  subject)
        return SimulationError(msg, t=te)
    if sol.status < 0:
        t_fail = float(sol.t[-1]) if sol.t.size else seg.ta
        return SimulationError(
            f"the integrator {method} failed at t = {t_fail:.6g} s: "
            f"{str(sol.message).rstrip('.')}"
            + _state_report(cl, sol, seg, drive_at)
            + " (a singular configuration, or a reference the mechanism cannot follow? "
            "otherwise try tighter tolerances or the Radau method)", t=t_fail)
    return None


def _state_report(cl: ClosedLoop, sol: Any, seg: Segment,
                  drive_at: Callable[[float], np.ndarray]) -> str:
    """Condition numbers and the largest input at the last state a failed run reached."""
    if not sol.y.size:
        return ""
    x, t = sol.y[:, -1], float(sol.t[-1])
    drive = drive_at(seg.inside(t))
    try:
        cond = conditions(cl, x, drive)
        out = cl.outputs(x, drive)
    except (RuntimeError, np.linalg.LinAlgError, FloatingPointError):
        return ""
    parts = _condition_parts(cond)
    n_in = cl.drive_layout.get("u", 0)
    if n_in:
        parts.append(f"largest input {np.max(np.abs(out[:n_in])):.3g}")
    return "; there: " + ", ".join(parts)
