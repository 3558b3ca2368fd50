"""The compiled integration path: SUNDIALS CVODES through CasADi, no Python per step.

CVODES (the variable-order Adams-Moulton method by default, BDF with Newton
iterations on request) steps the closed loop of paper eq. (25) and calls its
right-hand side ``cc_rhs(x, w, p, alpha[, kappa])`` as compiled C
(:func:`casadi.external` on the closed loop's library).  What drives it comes
in as CasADi expressions of ``t`` too, so that nothing calls Python per
evaluation:

* constant inputs: ``w = theta``;
* the reference of a tracking law -- a path of lines and arcs traversed with
  the quintic time law, and the prestress steps (robot.md S3) -- as
  ``w(t, theta)`` with ``theta`` the segment's path piece, time-law branch and
  prestress value: within a segment (between breakpoints) it is one smooth
  expression, extended smoothly past the segment's end, so a step of CVODES
  that overshoots the end does not see the next piece.

The singularity watch is one more state ``z' = max(0, HEALTH_MIN - health)``,
evaluated with every right-hand side in the same compiled function: ``z``
stays exactly 0 while the coupling and decoupling matrices are healthy.  Where it does not,
or where CVODES fails (a non-finite right-hand side, too much work), the
segment is integrated again by :func:`~closedchain.simulation.integrate.integrate`
(``solve_ivp`` with its terminal health event), which stops at the exact time
with the condition numbers and keeps the samples so far.
"""

from __future__ import annotations

import ctypes
import time
from bisect import bisect_right
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from closedchain.descriptor.compile import sink_library
from closedchain.errors import SimulationError
from closedchain.simulation import integrate as integrate_mod
from closedchain.simulation.closed_loop import ClosedLoop
from closedchain.simulation.integrate import (
    Integration,
    Progress,
    deferred_signals,
    integrate,
    singularity_message,
)
from closedchain.simulation.segments import Segment
from closedchain.simulation.settings import COMPILED_METHODS  # noqa: F401 - re-exported

#: solve_ivp's method for what CVODES hands back (failures, near-singularity, drives
#: of Python functions): explicit for Adams, implicit (with the compiled Jacobian) for BDF
FALLBACK_METHODS = {"CVODES": "DOP853", "CVODES-BDF": "Radau"}
FALLBACK_METHOD = FALLBACK_METHODS["CVODES"]


def fallback_method(method: str) -> str:
    """The solve_ivp method that stands in for the CVODES ``method``."""
    return FALLBACK_METHODS.get(method, FALLBACK_METHOD)
#: most samples one CVODES call produces (longer segments are cut into chunks, which
#: bounds the memory of one call, lets the progress bar move and a signal act between)
CHUNK_SAMPLES = 5_000


@dataclass(frozen=True)
class CompiledDrive:
    """``w(t)`` as a CasADi function ``fn(t, theta)`` with ``theta`` fixed per segment."""

    fn: ca.Function
    theta: Callable[[Segment], np.ndarray]
    size: int
    #: what ``fn`` is (equal keys: the same function, so integrators are reused)
    key: tuple[Any, ...] = ()
    #: ``seg -> (fn, key)`` where the function differs from segment to segment
    per_segment: Callable[[Segment], tuple[ca.Function, tuple[Any, ...]]] | None = None

    def function(self, seg: Segment) -> tuple[ca.Function, tuple[Any, ...]]:
        """The drive's function on ``seg`` and its key."""
        return (self.fn, self.key) if self.per_segment is None else self.per_segment(seg)

    def values(self, t: np.ndarray, thetas: np.ndarray, fn: ca.Function | None = None
               ) -> np.ndarray:
        """``w`` at many times (one row each), ``thetas`` one column per time."""
        if not t.size:
            return np.zeros((0, self.size))
        if self.key[:1] == ("constant",) and fn in (None, self.fn):  # w = theta
            return np.array(thetas, float).reshape(self.size, t.size).T.copy()
        fun = fn or self.fn
        if t.size >= NATIVE_DRIVE_MIN:  # many samples: the drive's own compiled loop
            return _native_drive(fun).many([t[:, None], np.asarray(thetas, float).T], {})
        out = _mapped(fun, t.size)(t[None, :], thetas)
        return np.array(out).reshape(self.size, t.size).T


def constant_drive(value: np.ndarray) -> CompiledDrive:
    """Constant inputs (or a constant reference vector): ``w = theta``."""
    value = np.asarray(value, float).ravel()
    key = ("constant", value.size)

    def build() -> ca.Function:
        t = ca.SX.sym("t")
        theta = ca.SX.sym("theta", value.size)
        return ca.Function("cc_drive", [t, theta], [theta])

    return CompiledDrive(_drive_function(key, build), lambda seg: value, value.size, key)


_DRIVE_FUNCTIONS: dict[tuple[Any, ...], ca.Function] = {}

_MAPS: dict[tuple[int, int], tuple[ca.Function, ca.Function]] = {}


NATIVE_DRIVE_MIN = 256
"""From this many samples on, the drive at the samples (for the joint forces, inputs and
references of a result) is computed by the drive's compiled C loop, not CasADi's VM."""

_NATIVE: dict[int, tuple[ca.Function, Any]] = {}


def _native_drive(fn: ca.Function) -> Any:
    """The drive function compiled to C (one library per kind, cached on disk like the
    closed loop's), with its bulk loop; CasADi's VM without a compiler."""
    from closedchain.descriptor.compile import compile_functions

    hit = _NATIVE.get(id(fn))
    if hit is None or hit[0] is not fn:
        if len(_NATIVE) > 64:
            _NATIVE.clear()
        hit = _NATIVE[id(fn)] = (fn, compile_functions([fn], "cc_drive")[0][0])
    return hit[1]


def _mapped(fn: ca.Function, n: int) -> ca.Function:
    """``fn.map(n)``, built once per function and size (it keeps ``fn`` alive)."""
    hit = _MAPS.get((id(fn), n))
    if hit is None or hit[0] is not fn:
        if len(_MAPS) > 256:
            _MAPS.clear()
        hit = _MAPS[(id(fn), n)] = (fn, fn.map(n))
    return hit[1]


def _drive_function(key: tuple[Any, ...], build: Callable[[], ca.Function]) -> ca.Function:
    """One CasADi function per kind of drive and layout in this process."""
    fn = _DRIVE_FUNCTIONS.get(key)
    if fn is None:
        if len(_DRIVE_FUNCTIONS) > 256:
            _DRIVE_FUNCTIONS.clear()
        fn = _DRIVE_FUNCTIONS[key] = build()
    return fn


def traced_drive(exprs: Sequence[ca.SX]) -> CompiledDrive:
    """Inputs given as CasADi expressions of one symbol ``t`` each (traced functions)."""
    t = ca.SX.sym("t")
    theta = ca.SX.sym("theta", 0)
    parts = []
    for e in exprs:
        free = ca.symvar(e)
        parts.append(ca.substitute(e, free[0], t) if free else e)
    w = ca.vertcat(*parts)
    fn = ca.Function("cc_drive", [t, theta], [w])
    key = ("traced", fn.serialize())
    return CompiledDrive(_drive_function(key, lambda: fn), lambda seg: np.zeros(0),
                         len(parts), key)


#: theta of a path reference: piece (x0, y0, cos, sin, k, cx, cy, rs, h0, s_start,
#: is_arc) and time law (length, a, b) with tau = a t + b
N_PATH_THETA = 14


def _path_expr(t: ca.SX, th: ca.SX | np.ndarray) -> tuple[ca.SX, ca.SX, ca.SX]:
    """``(y, y', y'')`` of a path reference on one piece and one time-law branch.

    Paper §4 / robot.md S3: ``y = p(s(t))``, ``y' = p'(s) s'``, ``y'' = p''(s) s'^2 +
    p'(s) s''`` with ``s = L (10 tau^3 - 15 tau^4 + 6 tau^5)``, ``tau = a t + b``
    (``a = 0`` on the rests before and after the motion).
    """
    x0, y0, c, sn, k, cx, cy, rs, h0, s0, is_arc, length, a, b = ca.vertsplit(th)
    tau = a * t + b
    w = 1 - tau
    s = length * tau**3 * (10 + tau * (6 * tau - 15))
    ds = length * a * 30 * tau**2 * w**2
    dds = length * a**2 * 60 * tau * w * (1 - 2 * tau)
    u = s - s0
    h = h0 + k * u
    ch, sh = ca.cos(h), ca.sin(h)
    px = ca.if_else(is_arc, cx + rs * sh, x0 + u * c)
    py = ca.if_else(is_arc, cy - rs * ch, y0 + u * sn)
    tx = ca.if_else(is_arc, ch, c)
    ty = ca.if_else(is_arc, sh, sn)
    ax = ca.if_else(is_arc, -k * sh, 0)
    ay = ca.if_else(is_arc, k * ch, 0)
    ds2 = ds * ds
    return (ca.vertcat(px, py), ca.vertcat(tx * ds, ty * ds),
            ca.vertcat(ax * ds2 + tx * dds, ay * ds2 + ty * dds))


def path_theta(reference: Any, at: float) -> np.ndarray:
    """The piece and time-law branch of ``reference`` that hold at the time ``at``."""
    law, path = reference.law, reference.path
    tm = at
    tau = (tm - law.t0) / law.duration
    if tau <= 0.0:
        a, b = 0.0, 0.0
    elif tau >= 1.0:
        a, b = 0.0, 1.0
    else:
        a, b = 1.0 / law.duration, -law.t0 / law.duration
    s_mid = min(max(law(tm)[0], 0.0), path.length)
    i = min(max(bisect_right(path._starts, s_mid) - 1, 0), path._last)
    x0, y0, c, sn, k, cx, cy, rs, h0 = path._data[i]
    return np.array([x0, y0, c, sn, k, cx, cy, rs, h0, path._starts[i], float(k != 0.0),
                     law.length, a, b])


def path_drive(reference: Any, layout: Sequence[tuple[np.ndarray, np.ndarray]], size: int,
               steps: Sequence[tuple[float, float]] = (), step_index: int | None = None
               ) -> CompiledDrive:
    """The reference vector of a path reference (and prestress steps), compiled.

    ``layout[k] = (positions, outputs)``: where in ``w`` the ``k``-th derivative of
    which outputs goes (:attr:`TrackingLaw._layout`); ``steps`` set ``w[step_index]``
    (right-continuous, the later step wins, as robot.md S3's prestress).
    """
    places = tuple(tuple((int(p), int(o)) for p, o in zip(pos, outs, strict=True))
                   for pos, outs in layout)
    key = ("path", places, size, step_index)

    def build() -> ca.Function:
        t = ca.SX.sym("t")
        th = ca.SX.sym("theta", N_PATH_THETA + 1)
        derivs = _path_expr(t, th[:N_PATH_THETA])
        w = ca.SX.zeros(size)
        for k, pairs in enumerate(places):
            for pos, out in pairs:
                w[pos] = derivs[k][out]
        if step_index is not None:
            w[step_index] = th[N_PATH_THETA]
        return ca.Function("cc_drive", [t, th], [w])

    fn = _drive_function(key, build)
    steps = tuple(steps)

    def theta(seg: Segment) -> np.ndarray:
        value = 0.0
        for ts, v in steps:
            if seg.midpoint >= ts:
                value = v
        return np.r_[path_theta(reference, seg.midpoint), value]

    return CompiledDrive(fn, theta, size, key)


# ---------------------------------------------------------------------- integration
@dataclass
class _Runner:
    """CVODES on one output grid: with a sink (the samples go straight into a numpy array,
    the evaluations are counted in the compiled code) or plain (CasADi's DM and stats).

    The state is ``[x; z]`` with ``z' = max(0, HEALTH_MIN - health)``: ``z`` stays exactly
    0 while the coupling and decoupling matrices are healthy.
    """

    integrator: ca.Function
    run: ca.Function | None = None
    set_base: Any = None
    ode_calls: Any = None

    def __call__(self, x: np.ndarray, par: np.ndarray, n: int, m: int
                 ) -> tuple[np.ndarray, float, dict[str, int]]:
        """``(states (n, m), z at the end, counts)``."""
        xz = np.r_[x, 0.0]
        if self.run is None:
            out = self.integrator(x0=xz, p=par)
            st = self.integrator.stats()
            xf = np.array(out["xf"]).reshape(n + 1, -1)
            nfev = int(st.get("nfevals", 0))
            return xf[:n], float(xf[n, -1]), {
                "nfev": nfev, "njev": int(st.get("n_call_jacF", 0)),
                "nlu": int(st.get("nlinsetups", 0)), "n_health": nfev}
        buf = np.empty((m, n + 1))
        self.ode_calls(1)
        self.set_base(buf.ctypes.data)
        try:
            self.run(xz, par)
        finally:
            self.set_base(None)
        nfev = int(self.ode_calls(1))
        return buf[:, :n].T, float(buf[-1, n]), {"nfev": nfev, "njev": 0, "nlu": 0,
                                                 "n_health": nfev}


def _runner(cl: ClosedLoop, drive_fn: ca.Function, method: str, rtol: float, atol: float,
            grid: np.ndarray, max_steps: int) -> _Runner:
    integ = _integrator(cl, drive_fn, method, rtol, atol, grid, max_steps)
    counter = _ode_counter(cl)
    n = cl.feedback.system.state_dim + 1
    sink = _sink(n) if counter is not None and method == "CVODES" else None
    if sink is None:
        return _Runner(integ)
    ext, set_base = sink
    x0 = ca.MX.sym("x0", n)
    par = ca.MX.sym("p", integ.size1_in(2))
    out = integ(x0=x0, p=par)
    m = grid.size
    rows = ext.map(m)(out["xf"], ca.DM(np.arange(m, dtype=float)).T)
    run = ca.Function("cc_run", [x0, par], [ca.sum2(rows)])
    return _Runner(integ, run, set_base, counter)


def _ode_counter(cl: ClosedLoop) -> Any:
    """The call counter of ``cc_ode`` in the closed loop's library (None: no library)."""
    if cl.library is None:
        return None

    def build() -> Any:
        lib = ctypes.CDLL(str(cl.library))
        try:
            fn = lib.cc_ode_calls
        except AttributeError:
            return None
        fn.restype, fn.argtypes = ctypes.c_longlong, [ctypes.c_int]
        return (fn, lib)

    handle = cl.memo("counter", build)
    return None if handle is None else handle[0]


_SINKS: dict[int, tuple[ca.Function, Any, Any] | None] = {}


def _sink(n: int) -> tuple[ca.Function, Any] | None:
    """``cc_sink{n}`` as a CasADi external and its pointer setter (None: no compiler)."""
    if n not in _SINKS:
        path = sink_library(n)
        if path is None:
            _SINKS[n] = None
        else:
            lib = ctypes.CDLL(str(path))
            setter = getattr(lib, f"cc_sink{n}_set")
            setter.restype, setter.argtypes = None, [ctypes.c_void_p]
            _SINKS[n] = (ca.external(f"cc_sink{n}", str(path)), setter, lib)
    hit = _SINKS[n]
    return None if hit is None else hit[:2]


def _integrator(cl: ClosedLoop, drive_fn: ca.Function, method: str, rtol: float,
                atol: float, grid: np.ndarray, max_steps: int) -> ca.Function:
    n = cl.feedback.system.state_dim
    xz = ca.MX.sym("x", n + 1)  # the state and the health watch z
    t = ca.MX.sym("t")
    n_theta = drive_fn.size1_in(1)
    par = ca.MX.sym("p", n_theta + 2)  # theta, the segment's start time, HEALTH_MIN
    w = drive_fn(t + par[n_theta], par[:n_theta])
    consts = [ca.DM(np.asarray(cl.fixed[i], float)) for i in sorted(cl.fixed)]
    ode = cl.function("cc_ode")(xz[:n], w, *consts, par[n_theta + 1])
    opts: dict[str, Any] = {"abstol": atol, "reltol": rtol, "max_num_steps": max_steps,
                            "disable_internal_warnings": True, "show_eval_warnings": False}
    if method == "CVODES":
        opts.update(linear_multistep_method="adams", nonlinear_solver_iteration="functional")
    else:
        opts.update(linear_multistep_method="bdf", nonlinear_solver_iteration="newton")
    return ca.integrator("cc_cvodes", "cvodes", {"t": t, "x": xz, "p": par, "ode": ode}, 0.0,
                         grid, opts)


def _chunks(seg: Segment) -> list[np.ndarray]:
    """The output grid of a segment (its kept samples and its end), cut into chunks."""
    grid = seg.t_eval
    if grid.size <= CHUNK_SAMPLES:
        return [grid]
    cuts = list(range(0, grid.size, CHUNK_SAMPLES))
    return [grid[max(i - 1, 0) if i else 0: i + CHUNK_SAMPLES] for i in cuts]


@dataclass
class _Stop:
    """Why CVODES handed a segment back, and from where."""

    reason: str
    t: float


def integrate_compiled(
    cl: ClosedLoop,
    segs: list[Segment],
    x0: np.ndarray,
    drive: CompiledDrive,
    drive_at: Callable[[float], np.ndarray],
    *,
    method: str,
    rtol: float,
    atol: float,
    max_rhs: int,
    progress: Progress,
    subject: str = "mechanism",
) -> Integration:
    """Integrate every segment with CVODES; hand a segment back to solve_ivp where it must.

    ``drive_at`` is the same drive in Python (for the segments handed back and the
    messages).  The result's ``segment_of`` gives each sample's segment (its ``theta``).
    """
    res = Integration(integrator=f"{method} (SUNDIALS, compiled right-hand side)")
    try:
        with deferred_signals() as signals:
            return _integrate_segments(cl, segs, x0, drive, drive_at, res, method=method,
                                       rtol=rtol, atol=atol, max_rhs=max_rhs,
                                       progress=progress, subject=subject, signals=signals)
    except KeyboardInterrupt as exc:  # SIGINT / SIGTERM: keep the samples so far
        res.interrupt(exc)
        return res


def _integrate_segments(cl: ClosedLoop, segs: list[Segment], x0: np.ndarray,
                        drive: CompiledDrive, drive_at: Callable[[float], np.ndarray],
                        res: Integration, *, method: str, rtol: float, atol: float,
                        max_rhs: int, progress: Progress, subject: str,
                        signals: Any = None) -> Integration:
    x = np.array(x0, float)
    max_steps = int(min(max(max_rhs, 1000), 10**9))  # per output interval (CVODES' count)
    for k, seg in enumerate(segs):
        health_min = integrate_mod.HEALTH_MIN
        w_start = drive_at(seg.inside(seg.ta))
        if cl.health(x, w_start)[0] < health_min:
            res.failure = SimulationError(singularity_message(cl, x, seg.ta, w_start, subject),
                                          t=seg.ta)
            return res
        theta = drive.theta(seg)
        drive_fn, drive_key = drive.function(seg)
        kept = seg.t_keep.size
        spent = res.nfev
        columns: list[np.ndarray] = []
        stop: _Stop | None = None
        x_seg = x
        try:
            chunks = _chunks(seg)
            for c, grid in enumerate(chunks):
                t_a = float(grid[0]) if columns else seg.ta
                rel = grid[grid > t_a] - t_a
                if not rel.size:
                    continue
                # chunks of one length share an integrator: their relative grids differ
                # in the last bits only (t_k - t_a rounded), far below any tolerance
                key = ("cvodes", method, rtol, atol, max_steps, drive_key,
                       _grid_key(rel))

                def build(rel: np.ndarray = rel) -> _Runner:
                    return _runner(cl, drive_fn, method, rtol, atol, rel, max_steps)

                runner = cl.memo(key, build, limit=32)
                if signals is not None:
                    signals.check()  # a signal during the chunk before: stop here
                tw = time.perf_counter()
                try:
                    xf, qf, counts = runner(x_seg, np.r_[theta, t_a, health_min], x.size, rel.size)
                except RuntimeError as exc:
                    res.wall += time.perf_counter() - tw
                    if signals is not None and signals.pending is not None:
                        signals.check()  # CasADi turned the signal into a failure: stop
                    stop = _Stop(_cvodes_message(exc), t_a)
                    break
                res.wall += time.perf_counter() - tw
                res.nfev += counts["nfev"]
                res.njev += counts["njev"]
                res.nlu += counts["nlu"]
                res.n_health += counts["n_health"]
                if qf != 0.0:  # the matrices came near-singular: solve_ivp finds where
                    stop = _Stop("near-singular", t_a)
                    break
                if not columns and grid[0] <= seg.ta:
                    columns.append(x_seg[:, None])
                columns.append(xf)
                x_seg = xf[:, -1].copy()
                done = k == len(segs) - 1 and c == len(chunks) - 1  # the run's end
                if res.nfev > max_rhs and not done:  # checked between chunks
                    stop = _Stop("cap", float(grid[-1]))
                    break
        except KeyboardInterrupt:  # keep the chunks of this segment done so far
            _keep(res, seg, columns, kept, theta)
            raise
        progress.update(seg.tb)
        if stop is not None and stop.reason == "cap":  # the chunks done stay; the run ends
            _keep(res, seg, columns, kept, theta)
            res.failure = SimulationError(integrate_mod.cap_message(stop.t, max_rhs),
                                          t=stop.t)
            return res
        if stop is not None:  # this segment and the rest: solve_ivp, from the segment start
            return _hand_back(cl, segs[k:], x, drive_at, res, stop, spent, method=method,
                              rtol=rtol, atol=atol, max_rhs=max_rhs, progress=progress,
                              subject=subject)
        _keep(res, seg, columns, kept, theta)
        x = columns[-1][:, -1].copy()  # the state at the segment's end
    return res


def _grid_key(rel: np.ndarray) -> bytes:
    """A relative output grid, to 1e-12 of its span: equal-length chunks of one sample
    period give one key whatever their start (no integrator is built per chunk)."""
    span = float(rel[-1]) if rel.size else 1.0
    return np.round(rel / span, 12).tobytes() + np.float64(span).round(12).tobytes()


def _keep(res: Integration, seg: Segment, columns: list[np.ndarray], n: int,
          theta: np.ndarray) -> None:
    """The first ``n`` samples of ``seg`` from the integrated ``columns``."""
    xs = np.hstack(columns) if columns else np.zeros((0, 0))
    n = min(n, xs.shape[1]) if xs.size else 0
    if not n:
        return
    res.t.append(seg.t_keep[:n])
    res.x.append(xs[:, :n].T)
    res.segment_index.append(np.full(n, seg.index))
    res.thetas[seg.index] = theta


def _cvodes_message(exc: RuntimeError) -> str:
    text = str(exc)
    for flag in ("CV_TOO_MUCH_WORK", "CV_ERR_FAILURE", "CV_CONV_FAILURE", "CV_RHSFUNC_FAIL",
                 "CV_TOO_MUCH_ACC", "CV_REPTD_RHSFUNC_ERR", "CV_UNREC_RHSFUNC_ERR"):
        if flag in text:
            return flag
    return text.strip().splitlines()[-1][:200] if text.strip() else "CVODES failed"


def _hand_back(cl: ClosedLoop, segs: list[Segment], x: np.ndarray,
               drive_at: Callable[[float], np.ndarray], res: Integration, stop: _Stop,
               spent: int, *,
               method: str, rtol: float, atol: float, max_rhs: int, progress: Progress,
               subject: str) -> Integration:
    """Integrate ``segs`` from ``x`` with solve_ivp (its events, caps and messages).

    The evaluations CVODES ``spent`` before these segments count against ``max_rhs``.
    """
    why = {"near-singular": "the health watch fell below its threshold"}.get(stop.reason,
                                                                          stop.reason)
    fallback = fallback_method(method)
    res.notes.append(f"{method} handed the segment from t = {segs[0].ta:.6g} s to "
                     f"solve_ivp {fallback} ({why})")
    rest = integrate(cl, segs, x, drive_at, method=fallback, rtol=rtol, atol=atol,
                     max_rhs=max_rhs, progress=progress, subject=subject, spent=spent)
    res.t += rest.t
    res.x += rest.x
    res.segment_index += rest.segment_index
    res.nfev += rest.nfev
    res.njev += rest.njev
    res.nlu += rest.nlu
    res.wall += rest.wall
    res.failure = rest.failure
    res.integrator += f"; from t = {segs[0].ta:.6g} s solve_ivp {fallback}"
    return res

