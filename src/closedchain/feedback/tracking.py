"""Control on N for any mechanism: exact input-output linearization (paper §3.5).

:class:`Tracking` is what a user writes::

    cc.Tracking(outputs=[x, y, tau1 + tau2 + tau3],   # sympy expressions (or names)
                reference=ref,                        # t -> (y, y', y'', ...)
                poles=[-5.0, -5.0])

Outputs that depend on the state only get their relative degree computed (Lie
derivatives along the closed loop of the coupling feedback, eq. 25); outputs
that depend on the inputs directly are relative-degree-0 outputs such as the
paper's prestress ``y3 = tau1 + tau2 + tau3`` (eq. 28).  The tracking law owns
its reference layout: for each output ``y_ref, y_ref', ..., y_ref^(rho)``; the
integration loop only ever sees the vector ``w(t)`` it assembles.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from closedchain.errors import ModelError
from closedchain.feedback.coupling import CouplingFeedback
from closedchain.feedback.linearization import IOLinearization, Output, io_linearization


@dataclass(frozen=True)
class Tracking:
    """The tracking controller on N (paper §3.5), for any mechanism.

    Parameters
    ----------
    outputs : sequence
        One entry per true input: a sympy expression of the coordinates and
        speeds (relative degree computed), a sympy expression of the inputs
        (relative degree 0, e.g. a prestress ``tau1 + tau2 + tau3``), the name
        of a declared scalar output of the mechanism, or a
        :class:`~closedchain.feedback.linearization.Output`.
    reference : callable, sequence of float, or path
        ``reference(t)`` returns ``(y, y', y'', ...)``: arrays with one entry
        per output, as many derivatives as the highest relative degree (a
        relative-degree-0 output uses ``y`` only).  A sequence of numbers is a
        constant set point.  An object with a ``breakpoints`` attribute (such
        as :class:`~closedchain.simulation.reference.Reference`) adds its
        breakpoints to the run's segments.
    poles : sequence of float
        Tracking poles: one value, one per derivative level, or all of them
        output after output (default ``-5, -5``: ``e'' + 10 e' + 25 e = 0``).
    names : sequence of str, optional
        Output names (default ``y1, y2, ...``, or the declared output's name).
    breakpoints : sequence of float
        Times where the reference is not smooth (integrated piecewise).
    """

    outputs: Sequence[Any]
    reference: Any = None
    poles: Sequence[float] = (-5.0, -5.0)
    names: Sequence[str] | None = None
    breakpoints: Sequence[float] = ()

    def __post_init__(self) -> None:
        if isinstance(self.outputs, str) or not isinstance(self.outputs, Sequence):
            raise ModelError("Tracking: outputs must be a list (one entry per input)")
        if not self.outputs:
            raise ModelError("Tracking: give at least one output")
        if self.reference is None:
            raise ModelError("Tracking: give a reference (a callable t -> (y, dy, ddy), a "
                             "constant set point, or a path)")
        if self.names is not None and len(self.names) != len(self.outputs):
            raise ModelError(f"Tracking: {len(self.names)} names for {len(self.outputs)} "
                             "outputs")
        try:
            poles = [float(p) for p in self.poles]
        except (TypeError, ValueError):
            raise ModelError(f"Tracking: poles {self.poles!r} must be numbers") from None
        if not poles or not all(math.isfinite(p) and p < 0 for p in poles):
            raise ModelError(f"Tracking: poles {list(self.poles)} must be negative real "
                             "numbers (stable tracking error dynamics)")

    def all_breakpoints(self) -> tuple[float, ...]:
        extra = tuple(getattr(self.reference, "breakpoints", ()) or ())
        return tuple(float(b) for b in (*self.breakpoints, *extra))


def resolve_outputs(tracking: Tracking, mech: Any) -> list[Output]:
    """The tracking outputs as :class:`Output` objects of the mechanism's state and inputs."""
    outs = []
    for i, entry in enumerate(tracking.outputs):
        name = tracking.names[i] if tracking.names is not None else None
        if isinstance(entry, Output):
            outs.append(entry)
        elif isinstance(entry, str):
            expr = mech.declared_outputs.get(entry)
            if expr is None or expr.numel() != 1:
                known = [k for k, v in mech.declared_outputs.items() if v.numel() == 1]
                raise ModelError(f"Tracking: outputs[{i}] = '{entry}' is not a declared scalar "
                                 f"output of {mech.name} (declared: {', '.join(known)})")
            outs.append(Output(name or entry, h=expr))
        elif isinstance(entry, ca.SX):
            if entry.numel() != 1:
                raise ModelError(f"Tracking: outputs[{i}] must be a scalar expression")
            outs.append(Output(name or f"y{i + 1}", h=entry))
        else:
            outs.append(_sympy_output(entry, mech, name or f"y{i + 1}", i))
    return outs


def _sympy_output(expr: Any, mech: Any, name: str, i: int) -> Output:
    if not mech.depends_on_inputs(expr):
        return Output(name, h=mech.to_casadi(expr, what=f"Tracking output {i + 1}"))
    u = ca.SX.sym("u", mech.n_inputs)
    y = mech.to_casadi(expr, u, what=f"Tracking output {i + 1}")
    row = ca.jacobian(y, u)
    if ca.depends_on(row, u):
        raise ModelError(f"Tracking: output {i + 1} ({expr}) is not affine in the inputs")
    offset = ca.substitute(y, u, ca.SX.zeros(mech.n_inputs))
    s = mech.system
    if not ca.depends_on(ca.vertcat(row.T, offset), s.x):
        weights = np.array(ca.Function("k", [s.p], [row])(s.p_value)).ravel()
        off = float(ca.Function("o", [s.p], [offset])(s.p_value))
        if off == 0.0:
            return Output(name, feedthrough=tuple(float(w) for w in weights))
    return Output(name, row=row, offset=offset)


@dataclass(frozen=True, eq=False)
class TrackingLaw:  # (frozen, yet cached_property needs __dict__: dataclass keeps it)
    """A :class:`Tracking` made concrete for one mechanism: the linearization and ``w(t)``."""

    spec: Tracking
    linearization: IOLinearization
    names: tuple[str, ...]
    reference: Callable[[float], Any] = field(repr=False)
    order: int  # derivatives the reference must give (max relative degree)

    @property
    def relative_degrees(self) -> tuple[int, ...]:
        return self.linearization.relative_degrees

    @property
    def n_reference(self) -> int:
        return self.linearization.n_reference

    def with_reference(self, reference: Any, breakpoints: Sequence[float] = ()) -> TrackingLaw:
        """The same law tracking another reference (the compiled closed loop is reused)."""
        ref = _reference_callable(reference, len(self.names))
        _check_reference(ref, self.linearization, self.order, breakpoints)
        return dataclasses.replace(self, reference=ref)

    def reference_vector(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """``w(t)``: per output ``y_ref, y_ref', ..., y_ref^(rho)`` (just ``y_ref`` at rho 0)."""
        w = np.empty(self.n_reference) if out is None else out
        ref = self.reference(t)
        for k, (positions, outputs) in enumerate(self._layout):
            w[positions] = np.asarray(ref[k])[outputs]
        return w

    @cached_property
    def _layout(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """For each derivative order k: where in ``w`` it goes, and for which outputs."""
        starts = np.cumsum([0, *(r + 1 for r in self.relative_degrees)])[:-1]
        rho = np.array(self.relative_degrees)
        return [(starts[rho >= k] + k, np.flatnonzero(rho >= k)) for k in range(self.order + 1)]

    def reference_values(self, t: float) -> np.ndarray:
        """``y_ref(t)`` for each output."""
        return np.asarray(self.reference(t)[0], float)


def _reference_callable(reference: Any, n_out: int) -> Callable[[float], Any]:
    if callable(reference):
        return reference
    try:
        values = np.asarray(reference, float).ravel()
    except (TypeError, ValueError):
        raise ModelError("Tracking: the reference must be a callable t -> (y, dy, ddy), a "
                         "list of numbers (a set point) or a path") from None
    if values.size != n_out:
        raise ModelError(f"Tracking: the set point has {values.size} values for {n_out} "
                         "outputs")
    return SetPoint(values)


class SetPoint:
    """A constant reference: ``y_ref = values``, every derivative zero."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = values
        self._zeros = np.zeros(values.size)

    def __call__(self, t: float) -> tuple[np.ndarray, ...]:
        z = self._zeros
        return (self.values, z, z, z, z, z, z, z)


def tracking_law(tracking: Tracking, mech: Any, feedback: CouplingFeedback) -> TrackingLaw:
    """Design the linearizing controller and check the reference against it."""
    outputs = resolve_outputs(tracking, mech)
    if len(outputs) != mech.n_inputs:
        raise ModelError(
            f"Tracking: {len(outputs)} outputs for {mech.n_inputs} inputs "
            f"({', '.join(mech.inputs)}): the I/O linearization needs as many outputs as "
            "inputs; with more inputs add outputs of the inputs (e.g. a prestress "
            "sum of the torques, relative degree 0)"
        )
    lin = io_linearization(feedback, outputs, tuple(float(p) for p in tracking.poles))
    ref = _reference_callable(tracking.reference, len(outputs))
    order = max(lin.relative_degrees)
    _check_reference(ref, lin, order, tracking.all_breakpoints())
    return TrackingLaw(tracking, lin, tuple(o.name for o in outputs), ref, order)


def _check_reference(ref: Callable[[float], Any], lin: IOLinearization, order: int,
                     breakpoints: Sequence[float]) -> None:
    n = len(lin.outputs)
    t_probe = 0.0
    try:
        val = ref(t_probe)
    except Exception as exc:  # noqa: BLE001 - a user's callable: report what it raised
        raise ModelError(f"Tracking: the reference raised {type(exc).__name__}: {exc} at "
                         f"t = {t_probe}") from None
    try:
        parts = [np.asarray(v, float).ravel() for v in val]
    except (TypeError, ValueError):
        raise ModelError("Tracking: reference(t) must return (y, dy, ddy, ...), arrays of "
                         "numbers") from None
    if len(parts) < order + 1:
        raise ModelError(
            f"Tracking: the outputs have relative degrees {list(lin.relative_degrees)}, so "
            f"reference(t) must return y and its first {order} derivatives, got "
            f"{len(parts)} array{'s' if len(parts) != 1 else ''}")
    for k, part in enumerate(parts[: order + 1]):
        if part.size != n:
            raise ModelError(f"Tracking: reference(t)[{k}] has {part.size} entries for {n} "
                             "outputs")
        if not np.all(np.isfinite(part)):
            raise ModelError(f"Tracking: reference(t)[{k}] is not finite at t = {t_probe}")
