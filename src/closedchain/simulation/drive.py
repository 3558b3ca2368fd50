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
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from closedchain.errors import ModelError
from closedchain.feedback.tracking import SetPoint, TrackingLaw
from closedchain.simulation.compiled import CompiledDrive, constant_drive, path_drive
from closedchain.simulation.integrate import InputFunctionError
from closedchain.simulation.reference import Reference


class ConstantDrive:
    """A constant vector (constant inputs)."""

    def __init__(self, value: np.ndarray) -> None:
        self.value = np.asarray(value, float)

    def __call__(self, t: float) -> np.ndarray:
        return self.value

    @property
    def size(self) -> int:
        return self.value.size

    def compiled(self) -> CompiledDrive:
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

    def compiled(self) -> None:
        """Python functions of t: compiled code cannot call them (solve_ivp runs)."""
        return None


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

    def compiled(self) -> CompiledDrive | None:
        """The reference as CasADi expressions of t: a set point or a path; else None."""
        law = self.law
        ref = law.reference
        if isinstance(ref, SetPoint):
            return constant_drive(law.reference_vector(0.0))
        if isinstance(ref, Reference) and law.order <= 2:
            return path_drive(ref, law._layout, law.n_reference)
        return None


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
