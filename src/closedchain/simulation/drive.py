"""What drives the closed loop at time ``t``: the inputs, or the tracking reference.

The compiled functions take ``(x, drive)``; ``drive`` is the input vector
(simulation of the mechanism under given inputs) or the reference vector
``w(t)`` of the tracking law (control on N).  A drive is evaluated in Python
once per right-hand side call of solve_ivp; constants cost nothing.  Where it
can, a drive gives itself as CasADi expressions of ``t`` (:meth:`compiled`), for
the compiled integrator (:mod:`~closedchain.simulation.compiled`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol, cast

import casadi as ca
import numpy as np

from closedchain.errors import ModelError
from closedchain.feedback.tracking import SetPoint, TrackingLaw
from closedchain.simulation.compiled import (
    CompiledDrive,
    constant_drive,
    path_drive,
    traced_drive,
)
from closedchain.simulation.integrate import InputFunctionError
from closedchain.simulation.reference import Reference
from closedchain.simulation.segments import Segment


class _SymbolicReference(Protocol):
    """A reference that gives itself as CasADi expressions of ``t`` (see
    :meth:`ReferenceDrive.compiled`)."""

    def symbolic(self, t: Any, at: float) -> Sequence[Any]: ...


class ConstantDrive:
    """A constant vector (constant inputs)."""

    def __init__(self, value: np.ndarray) -> None:
        self.value = np.asarray(value, float)

    def __call__(self, t: float) -> np.ndarray:
        return self.value

    @property
    def size(self) -> int:
        return self.value.size

    def compiled(self, segs: Sequence[Segment] | None = None) -> CompiledDrive:
        return constant_drive(self.value)


class InputDrive:
    """Inputs given as constants or callables of ``t`` (one per input)."""

    def __init__(self, parts: list[float | Callable[[float], float]], names: tuple[str, ...]
                 ) -> None:
        self.parts = parts
        self.names = names
        self.buf = np.zeros(len(parts))
        self.const = np.array([0.0 if callable(p) else float(p) for p in parts])
        self.calls = [(i, p) for i, p in enumerate(parts) if callable(p)]

    def __call__(self, t: float) -> np.ndarray:
        buf = self.buf
        buf[:] = self.const
        for i, fn in self.calls:
            try:
                v = fn(t)
            except Exception as exc:  # noqa: BLE001 - the user's function: say which and when
                raise InputFunctionError(f"input {self.names[i]}: its function raised "
                                         f"{type(exc).__name__}: {exc} at t = {t:.6g} s",
                                         t) from None
            try:
                buf[i] = v
            except (TypeError, ValueError):
                raise InputFunctionError(f"input {self.names[i]}: its function returned {v!r} "
                                         f"at t = {t:.6g} s, not a number", t) from None
        return buf

    @property
    def size(self) -> int:
        return self.buf.size

    def compiled(self, segs: Sequence[Segment] | None = None) -> CompiledDrive | None:
        """The inputs as CasADi expressions of t, where each function can be traced.

        A function is called once with a CasADi symbol ``t`` (numpy's functions and
        arithmetic build the expression); the trace counts only where it reproduces the
        function at the segments' ends and midpoints to 1e-13 relative.  A function that branches on
        ``t``, calls :mod:`math` or returns something else gives None: its inputs stay
        Python functions, for solve_ivp.
        """
        exprs = _traced(self.parts, probe_times(segs))
        if exprs is None:
            return None
        return traced_drive(exprs)


class ReferenceDrive:
    """The reference vector ``w(t)`` of a tracking law."""

    def __init__(self, law: TrackingLaw) -> None:
        self.law = law
        self.buf = np.zeros(law.n_reference)

    def __call__(self, t: float) -> np.ndarray:
        try:
            return self.law.reference_vector(t, self.buf)
        except Exception as exc:  # noqa: BLE001 - the user's reference: say what and when
            raise InputFunctionError(f"the tracking reference raised {type(exc).__name__}: "
                                     f"{exc} at t = {t:.6g} s", t) from None

    @property
    def size(self) -> int:
        return self.buf.size

    def compiled(self, segs: Sequence[Segment] | None = None) -> CompiledDrive | None:
        """The reference as CasADi expressions of t, or None (solve_ivp then runs).

        A set point, a :class:`~closedchain.simulation.reference.Reference` (path and
        quintic law), or any reference with a method ``symbolic(t, at)`` that returns
        ``(y, y', ...)`` as CasADi expressions of the symbol ``t``, valid on the piece
        of the reference that holds at time ``at`` (so branches are chosen per
        segment); such a form counts where it reproduces the reference inside every
        segment (at a quarter, half and three quarters) to 1e-12 relative.
        """
        law = self.law
        ref = law.reference
        if isinstance(ref, SetPoint):
            return constant_drive(law.reference_vector(0.0))
        if isinstance(ref, Reference) and law.order <= 2:
            return path_drive(ref, law._layout, law.n_reference)
        if callable(getattr(ref, "symbolic", None)) and segs:
            return _symbolic_reference(law, list(segs))
        return None


def probe_times(segs: Sequence[Segment] | None) -> np.ndarray | None:
    """The times at which a traced or symbolic drive is checked: segment ends, midpoints."""
    if not segs:
        return None
    return np.unique(np.r_[[sg.ta for sg in segs], [sg.midpoint for sg in segs],
                           segs[-1].tb])


def _symbolic_reference(law: TrackingLaw, segs: list[Segment]) -> CompiledDrive | None:
    """The reference vector from the reference's own ``symbolic(t, at)``, per segment."""
    t = ca.SX.sym("t")
    theta = ca.SX.sym("theta", 0)
    fns: dict[int, tuple[ca.Function, tuple[Any, ...]]] = {}
    buf = np.empty(law.n_reference)
    ref = cast(_SymbolicReference, law.reference)  # the caller checked for symbolic()
    for seg in segs:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                parts = ref.symbolic(t, seg.midpoint)
            w = ca.SX.zeros(law.n_reference)
            for k, (positions, outputs) in enumerate(law._layout):
                values = parts[k]
                for pos, out in zip(positions, outputs, strict=True):
                    w[int(pos)] = ca.SX(values[int(out)])
            fn = ca.Function("cc_drive", [t, theta], [w])
        except Exception:  # noqa: BLE001 - a symbolic form that does not build: Python
            return None
        for frac in (0.25, 0.5, 0.75):  # inside: at a kink the two pieces differ
            tk = seg.ta + frac * (seg.tb - seg.ta)
            got = np.array(fn(tk, np.zeros(0))).ravel()
            want = law.reference_vector(tk, buf)
            if not np.all(np.abs(got - want) <= 1e-12 * (1.0 + np.abs(want))):
                return None
        fns[seg.index] = (fn, ("symbolic", fn.serialize()))
    first = fns[segs[0].index]
    return CompiledDrive(first[0], lambda seg: np.zeros(0), law.n_reference, first[1],
                         per_segment=lambda seg: fns[seg.index])


def _traced(parts: list[Any], probe: np.ndarray | None) -> list[ca.SX] | None:
    t = ca.SX.sym("t")
    exprs = []
    for part in parts:
        if not callable(part):
            exprs.append(ca.SX(float(part)))
            continue
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                value = part(t)
        except Exception:  # noqa: BLE001 - any failure to trace: stay in Python
            return None
        if isinstance(value, ca.SX) and value.numel() == 1:
            exprs.append(value)
        elif isinstance(value, int | float | np.floating | np.integer):
            exprs.append(ca.SX(float(value)))
        else:
            return None
    fn = ca.Function("trace", [t], [ca.vertcat(*exprs)])
    times = np.linspace(0.0, 1.0, 5) if probe is None else np.asarray(probe, float)
    for tk in times:
        got = np.array(fn(tk)).ravel()
        for i, part in enumerate(parts):
            if not callable(part):
                continue
            try:
                want = float(part(float(tk)))
            except Exception:  # noqa: BLE001 - it fails in Python: the run will say so
                return None
            if not (math.isfinite(got[i]) and abs(got[i] - want) <= 1e-13 * (1 + abs(want))):
                return None
    return exprs


def input_drive(mech: Any, inputs: Any) -> ConstantDrive | InputDrive:
    """The drive of ``simulate(mech, inputs=...)``: a mapping (names or symbols) or a sequence."""
    n = mech.n_inputs
    if inputs is None:
        return ConstantDrive(np.zeros(n))
    if isinstance(inputs, Mapping):
        parts: list[Any] = [0.0] * n
        for key, value in inputs.items():
            parts[mech.input_index(key)] = value
    else:
        parts = list(np.atleast_1d(np.asarray(inputs, dtype=object)))
        if len(parts) != n:
            raise ModelError(f"{mech.name}: {len(parts)} inputs given, the mechanism has {n} "
                             f"({', '.join(mech.inputs)})")
    for i, part in enumerate(parts):
        if callable(part):
            continue
        try:
            v = float(part)
        except (TypeError, ValueError):
            raise ModelError(f"{mech.name}: input {mech.inputs[i]} = {part!r}: give a number "
                             "or a function of t") from None
        if not math.isfinite(v):
            raise ModelError(f"{mech.name}: input {mech.inputs[i]} = {part!r} is not finite")
        parts[i] = v
    if not any(callable(p) for p in parts):
        return ConstantDrive(np.array(parts, float))
    drive = InputDrive(parts, mech.inputs)
    try:
        drive(0.0)  # a callable that fails says so before the run
    except InputFunctionError as exc:
        raise ModelError(f"{mech.name}: {exc}") from None
    return drive
