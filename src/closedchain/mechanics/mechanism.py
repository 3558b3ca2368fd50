"""A mechanism with closed kinematic chains, as the algorithm and the simulation see it.

Whatever produced it -- the paper's robot (:func:`closedchain.robot_mechanism`)
or a user's :class:`sympy.physics.mechanics.System`
(:meth:`Mechanism.from_system`) -- a mechanism is the descriptor system of
paper §2 cut open into a tree, with

* the state ``x1 = [q; u]`` (coordinates, then speeds),
* the constraint forces ``x2`` (one per constraint equation) as fictitious
  inputs and the true inputs ``u`` (drive torques, forces) as inputs,
* the closures ``0 = c(x1)`` as fictitious outputs (eqs. 13-18),

held as an :class:`~closedchain.descriptor.system.InputAffineSystem`, plus
names and *declared outputs*: further named functions of the state that an
adapter or a user wants sampled (kinetic energy, tip positions, ...).  Nothing
downstream of the producers looks at anything else.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from closedchain.descriptor.system import InputAffineSystem
from closedchain.errors import ModelError, StartStateError

#: the two kinds of constraint equation
POSITION, VELOCITY = "position", "velocity"


@dataclass(frozen=True)
class SymbolTable:
    """How sympy expressions of a mechanism map to CasADi: ``values[sym]`` for the
    coordinates, speeds, coordinate rates ``q'`` and constants, ``inputs`` the
    sympy objects of the true inputs in input order."""

    values: Mapping[Any, ca.SX]
    inputs: tuple[Any, ...] = ()


@dataclass(frozen=True, eq=False)
class Mechanism:
    """The coupling control problem of a mechanism (paper eqs. 13-18), with names.

    Attributes
    ----------
    system : InputAffineSystem
        ``x1' = a + A12 x2 + B1 u``, ``0 = c(x1)`` with ``x1 = [q; u]``.
    coordinates, speeds : tuple of str
        Names of ``q`` and of the speeds ``u``, in state order.
    constraints : tuple of str
        One name per constraint equation (and constraint force).
    inputs : tuple of str
        Names of the true inputs.
    constraint_levels : tuple of str
        ``"position"`` (holonomic) or ``"velocity"`` (nonholonomic) per constraint.
    declared_outputs : mapping of str to casadi.SX
        Named functions of ``(x, p)`` sampled along a run (``kinetic_energy``,
        ``energy``, ...).
    conservative : bool
        Whether ``declared_outputs["energy"]`` is conserved when no input acts.
    name : str
    build_time_s : float
        Time the producer took in this process.
    cache_hit : bool
        Whether the producer found its derivation in the on-disk cache.
    """

    system: InputAffineSystem
    coordinates: tuple[str, ...]
    speeds: tuple[str, ...]
    constraints: tuple[str, ...]
    inputs: tuple[str, ...]
    constraint_levels: tuple[str, ...]
    declared_outputs: Mapping[str, ca.SX] = field(default_factory=dict)
    conservative: bool = False
    name: str = "mechanism"
    build_time_s: float = 0.0
    cache_hit: bool = False
    parameters: Mapping[str, float] = field(default_factory=dict)
    qdot: ca.SX | None = field(default=None, repr=False)
    symbol_table: Callable[[], SymbolTable] | None = field(default=None, repr=False)
    drawing: Mapping[str, Any] = field(default_factory=dict, repr=False)
    producer: Any = field(default=None, repr=False)
    default_state: np.ndarray | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        s = self.system
        nq, nu = len(self.coordinates), len(self.speeds)
        problems = []
        if nq + nu != s.state_dim:
            problems.append(f"{nq} coordinates and {nu} speeds for a state of {s.state_dim}")
        if len(self.constraints) != s.n_constraints:
            problems.append(f"{len(self.constraints)} constraint names for {s.n_constraints}")
        if len(self.inputs) != s.n_inputs:
            problems.append(f"{len(self.inputs)} input names for {s.n_inputs} inputs")
        if len(self.constraint_levels) != s.n_constraints:
            problems.append("one constraint level per constraint is needed")
        names = [*self.coordinates, *self.speeds, *self.inputs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            problems.append(f"names used twice: {dup}")
        if problems:
            raise ModelError(f"mechanism '{self.name}': " + "; ".join(problems))
        if self.qdot is None:
            object.__setattr__(self, "qdot", s.x[nq:] if nq == nu else None)

    # ------------------------------------------------------------ producers
    @classmethod
    def from_system(
        cls,
        system: Any,
        inputs: Sequence[Any] = (),
        constants: Mapping[Any, float] | None = None,
        *,
        name: str | None = None,
        constraint_names: Sequence[str] | None = None,
    ) -> Mechanism:
        """A mechanism from a :class:`sympy.physics.mechanics.System`.

        Every coordinate of ``system.q`` stays a state (the tree is cut open;
        a ``q_ind``/``q_dep`` split is ignored), every closure
        (``system.holonomic_constraints``, ``system.nonholonomic_constraints``)
        stays an equation whose constraint force is a fictitious input.  The
        tree's equations come from :class:`sympy.physics.mechanics.KanesMethod`;
        ``M^-1`` is never formed symbolically.  See
        :func:`closedchain.mechanics.from_system.mechanism_from_system`.

        Parameters
        ----------
        system : sympy.physics.mechanics.System
        inputs : sequence of sympy dynamicsymbols
            The true inputs, as they appear in the loads.
        constants : mapping
            A value for every other free symbol (keys: symbols or their names).
        name : str, optional
        constraint_names : sequence of str, optional
            Names of the constraint equations (default ``h1, h2, ...`` for the
            holonomic ones, ``nh1, ...`` for the nonholonomic ones).

        Raises
        ------
        ModelError
            A symbol without a value, an input that appears in no load, a
            non-smooth expression (``sign``, ``Abs``, ``Piecewise``, ...),
            explicit time dependence, or an unsupported system.
        """
        from closedchain.mechanics.from_system import mechanism_from_system

        return mechanism_from_system(system, inputs, constants, name=name,
                                     constraint_names=constraint_names)

    # ------------------------------------------------------------ sizes
    @property
    def n_coordinates(self) -> int:
        return len(self.coordinates)

    @property
    def n_speeds(self) -> int:
        return len(self.speeds)

    @property
    def n_constraints(self) -> int:
        return len(self.constraints)

    @property
    def n_inputs(self) -> int:
        return len(self.inputs)

    @property
    def state_names(self) -> tuple[str, ...]:
        return (*self.coordinates, *self.speeds)

    # ------------------------------------------------------------ states
    def _vector(self, value: Any, names: Sequence[str], what: str,
                default_zero: bool) -> np.ndarray:
        n = len(names)
        if value is None:
            if default_zero:
                return np.zeros(n)
            raise StartStateError(f"{self.name}: give the {what} ({', '.join(names)})")
        if isinstance(value, Mapping):
            out = np.zeros(n)
            index = {nm: i for i, nm in enumerate(names)}
            for key, v in value.items():
                k = self._key_name(key)
                if k not in index:
                    raise StartStateError(f"{self.name}: '{k}' is not one of the {what} "
                                     f"({', '.join(names)})")
                out[index[k]] = _finite(v, f"{what} '{k}'", self.name)
            return out
        arr = np.asarray(value, dtype=float).ravel()
        if arr.size != n:
            raise StartStateError(f"{self.name}: {arr.size} {what} given, the mechanism has {n} "
                             f"({', '.join(names)})")
        if not np.all(np.isfinite(arr)):
            raise StartStateError(f"{self.name}: the {what} must be finite numbers")
        return arr

    @staticmethod
    def _key_name(key: Any) -> str:
        if isinstance(key, str):
            return key
        name = getattr(key, "name", None)
        if name is None and hasattr(key, "func"):
            name = getattr(key.func, "__name__", None)
        return str(name if name is not None else key)

    def state(self, q: Any = None, u: Any = None, *, default_q: bool = False) -> np.ndarray:
        """``x1 = [q; u]`` from sequences (mechanism order) or mappings by name."""
        return np.r_[self._vector(q, self.coordinates, "coordinates", default_q),
                     self._vector(u, self.speeds, "speeds", True)]

    def split(self, x: Any) -> tuple[np.ndarray, np.ndarray]:
        """``(q, u)`` from ``x1``."""
        x = np.asarray(x, float)
        nq = self.n_coordinates
        return x[..., :nq], x[..., nq:]

    def input_vector(self, values: Any) -> np.ndarray:
        """Constant inputs from a sequence or a mapping by name (default 0)."""
        return self._vector(values, self.inputs, "inputs", True)

    def input_index(self, key: Any) -> int:
        """Position of an input given by name or by its sympy symbol."""
        name = self._key_name(key)
        if name not in self.inputs:
            raise ModelError(f"{self.name}: '{name}' is not an input of the mechanism "
                             f"(inputs: {', '.join(self.inputs) or 'none'})")
        return self.inputs.index(name)

    # ------------------------------------------------------------ evaluation
    def evaluate(self, name: str, q: Any, u: Any = None) -> np.ndarray:
        """A declared output (or ``c``, the residuals) at one state."""
        expr = self.system.c if name == "c" else self.declared_outputs.get(name)
        if expr is None:
            raise ModelError(f"{self.name}: no output '{name}' (declared: "
                             f"{', '.join(self.declared_outputs) or 'none'})")
        f = ca.Function(name, [self.system.x, self.system.p], [expr])
        out = np.array(f(self.state(q, u), self.system.p_value))
        return out.ravel() if out.shape[1] == 1 else out

    def to_casadi(self, expr: Any, inputs: ca.SX | None = None, *, what: str = "output") -> ca.SX:
        """A CasADi expression of ``x`` (and ``inputs``) from a sympy expression.

        The symbols are this mechanism's coordinates, speeds (and their time
        derivatives), constants and inputs; anything else is a ModelError.
        """
        import sympy as sp

        from closedchain.descriptor.compile import sympy_to_casadi
        from closedchain.mechanics.smooth import check_smooth

        table = self.symbol_table() if self.symbol_table else SymbolTable({})
        expr = sp.sympify(expr)
        check_smooth(expr, f"{self.name}: {what} {expr}")
        dummies: dict[Any, Any] = {}
        values = []
        for key, val in table.values.items():
            dummies[key] = sp.Dummy()
            values.append(val)
        input_dummies = []
        for k, sym in enumerate(table.inputs):
            d = sp.Dummy()
            dummies[sym] = d
            input_dummies.append(d)
            values.append(inputs[k] if inputs is not None else ca.SX(0))
        replaced = expr.xreplace(dummies)
        free = replaced.free_symbols - set(dummies.values())
        undefined = replaced.atoms(sp.core.function.AppliedUndef) | replaced.atoms(sp.Derivative)
        if free or undefined:
            names = sorted(str(v) for v in (free | undefined))
            raise ModelError(f"{self.name}: {what} {expr} contains {names}, which are not "
                             "coordinates, speeds, inputs or constants of the mechanism")
        if inputs is None and any(replaced.has(d) for d in input_dummies):
            raise ModelError(f"{self.name}: {what} {expr} may not depend on the inputs")
        syms = list(dummies.values())
        vals = ca.vertcat(*values) if values else ca.SX(0, 1)
        return sympy_to_casadi(sp.Matrix([replaced]), syms, vals)[0]

    def depends_on_inputs(self, expr: Any) -> bool:
        """Whether a sympy expression contains one of the inputs."""
        table = self.symbol_table() if self.symbol_table else SymbolTable({})
        return any(getattr(expr, "has", lambda _s: False)(sym) for sym in table.inputs)

    def symbol(self, name: str) -> Any:
        """The sympy object of a coordinate, speed, input or constant, by name."""
        table = self.symbol_table() if self.symbol_table else SymbolTable({})
        for key in [*table.values, *table.inputs]:
            if self._key_name(key) == name:
                return key
        raise ModelError(f"{self.name}: no coordinate, speed, input or constant named '{name}'")

    def __repr__(self) -> str:
        return (f"Mechanism({self.name!r}: {self.n_coordinates} coordinates, {self.n_speeds} "
                f"speeds, {self.n_constraints} constraints, {self.n_inputs} inputs)")


def _finite(value: Any, what: str, where: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ModelError(f"{where}: {what} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ModelError(f"{where}: {what} must be finite, got {value!r}")
    return v
