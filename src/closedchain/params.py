"""Robot and controller parameters: data classes, defaults and the TOML parameter file.

The defaults are those of the project's reference robot (``spec/robot.md``);
every number can be overridden in a parameter file of this layout::

    [robot]
    tcp_mass = 0.5                 # m_e, split evenly over the arms
    home = [0.3, 0.17]             # optional; default the centroid of the bases

    [[robot.arms]]                 # one table per arm, in order 1, 2, 3, ...
    base = [0.0, 0.0]              # r_i0
    lengths = [0.25, 0.35]         # [l_i1, l_i2]
    masses = [1.2, 0.6]            # [m_i1, m_i2]
    inertias = [0.00625, 0.006125] # optional [Theta_i1, Theta_i2]; default m l^2 / 12
    elbow = 1                      # optional sigma_i, +1 or -1; default +1

    [controller]                   # optional
    coupling_poles = [-25.0, -25.0]  # or one number: all poles at that value
    tracking_poles = [-5.0, -5.0]

Invalid input is refused before any work is done: all problems found in one
file are collected into one :class:`~closedchain.errors.ParameterError` whose
message starts with the file name and names, one problem per line, the key
path (arms are numbered from 1, as in ``robot.arms[2].lengths``) and the rule
that was broken.  The same checks run when the data classes are constructed
directly or changed with :meth:`RobotParameters.with_changes`.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from closedchain.errors import ParameterError
from closedchain.model.kinematics import reach_margin

__all__ = [
    "ArmParameters",
    "ControllerParameters",
    "RobotParameters",
    "default_parameters",
    "dumps_parameters",
    "load_parameters",
    "parameters_from_dict",
    "parameters_to_dict",
    "save_parameters",
]

# Keys allowed in a parameter file, per table.
_TOP_KEYS = ("robot", "controller")
_ROBOT_KEYS = ("tcp_mass", "home", "arms")
_ARM_KEYS = ("base", "lengths", "masses", "inertias", "elbow")
_CONTROLLER_KEYS = ("coupling_poles", "tracking_poles")

_DEFAULT_TCP_MASS = 0.5
_DEFAULT_LENGTHS = (0.25, 0.35)
_DEFAULT_MASSES = (1.2, 0.6)
_DEFAULT_CENTROID = (0.3, 0.1 * math.sqrt(3.0))
_DEFAULT_CIRCUMRADIUS = 0.6 / math.sqrt(3.0)

_RULES = {
    "positive": "a positive number (> 0)",
    "nonnegative": "a non-negative number (>= 0)",
    "negative": "a negative real number (< 0)",
    "real": "a finite real number",
}

_ORDINALS = ("first", "second")
#: every length, mass and inertia is 0 (where 0 is allowed) or at least this: smaller
#: ones make M or J M^-1 J^T singular to round-off
MAGNITUDE_MIN = 1e-12


# --------------------------------------------------------------------------- checks


def _describe(value: Any) -> str:
    """A short, user-facing description of a (TOML) value of the wrong kind."""
    if isinstance(value, bool | np.bool_):
        return f"the boolean {str(bool(value)).lower()} (booleans are not numbers)"
    if isinstance(value, str):
        return f"the string {value!r}"
    if isinstance(value, Mapping):
        return "a table"
    if isinstance(value, list | tuple):
        return f"a list of {len(value)} item{'s' if len(value) != 1 else ''}"
    if isinstance(value, numbers.Number):
        return f"{value!r}"
    return f"a value of type {type(value).__name__} ({value!r})"


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _real(value: Any, rule: str) -> tuple[float | None, str | None]:
    """Check one number against ``rule``; return ``(float value, None)`` or ``(None, why)``."""
    text = _RULES[rule]
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        return None, f"must be {text}, got {_describe(value)}"
    x = float(value)
    if not math.isfinite(x):
        return None, f"must be {text}, got the non-finite value {x!r}"
    if (
        (rule == "positive" and not x > 0.0)
        or (rule == "nonnegative" and not x >= 0.0)
        or (rule == "negative" and not x < 0.0)
    ):
        return None, f"must be {text}, got {x!r}"
    if rule in ("positive", "nonnegative") and 0.0 < x < MAGNITUDE_MIN:  # sizes, not
        # coordinates (a base at 6e-17 is round-off of 0); the upper bound: _MAX_MAGNITUDE
        return None, (f"must be 0 or at least {MAGNITUDE_MIN:g} in size (SI units; smaller "
                      f"values make the model's matrices numerically singular), got {x!r}")
    return x, None


def _scalar(value: Any, path: str, rule: str, problems: list[str]) -> float | None:
    x, why = _real(value, rule)
    if why is not None:
        problems.append(f"{path}: {why}")
    return x


def _pair(
    value: Any, path: str, rule: str, symbols: str, problems: list[str]
) -> tuple[float, float] | None:
    """A list of exactly two numbers, each obeying ``rule``; ``symbols`` like ``[l_i1, l_i2]``."""
    if not isinstance(value, list | tuple | np.ndarray) or len(value) != 2:
        problems.append(f"{path}: must be a list of 2 numbers {symbols}, got {_describe(value)}")
        return None
    out: list[float] = []
    for k, item in enumerate(value):
        x, why = _real(item, rule)
        if why is not None:
            problems.append(f"{path}: {_ORDINALS[k]} entry {why}")
        else:
            out.append(x)  # type: ignore[arg-type]
    return (out[0], out[1]) if len(out) == 2 else None


def _elbow(value: Any, path: str, problems: list[str]) -> int | None:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        problems.append(f"{path}: must be the integer 1 or -1, got {_describe(value)}")
        return None
    if int(value) not in (1, -1):
        problems.append(f"{path}: must be the integer 1 or -1, got {int(value)}")
        return None
    return int(value)


def _poles(value: Any, path: str, problems: list[str]) -> tuple[float, ...] | None:
    """A negative real number or a non-empty list of them."""
    if isinstance(value, numbers.Number) and not isinstance(value, bool | np.bool_):
        value = [value]
    if not isinstance(value, list | tuple | np.ndarray):
        problems.append(
            f"{path}: must be a negative real number or a list of them, got {_describe(value)}"
        )
        return None
    if len(value) == 0:
        problems.append(f"{path}: must list at least one pole, got an empty list")
        return None
    out: list[float] = []
    n = len(value)
    for k, item in enumerate(value):
        x, why = _real(item, "negative")
        if why is not None:
            where = f"pole {k + 1} of {n} " if n > 1 else "the pole "
            problems.append(f"{path}: {where}{why}")
        else:
            out.append(x)  # type: ignore[arg-type]
    return tuple(out) if len(out) == n else None


def _unknown_keys(
    table: Mapping[str, Any], allowed: Sequence[str], prefix: str, problems: list[str]
) -> None:
    for key in table:
        if key in allowed:
            continue
        path = _join(prefix, str(key))
        close = difflib.get_close_matches(str(key), allowed, n=1, cutoff=0.6)
        hint = f"did you mean '{close[0]}'?" if close else f"allowed: {', '.join(allowed)}"
        problems.append(f"unknown key '{path}' ({hint})")


def _arm_fields(raw: Mapping[str, Any], prefix: str, problems: list[str]) -> dict[str, Any] | None:
    """Check and normalise one arm's fields (missing optional keys absent or ``None``)."""
    n_before = len(problems)
    for key in ("base", "lengths", "masses"):
        if raw.get(key) is None:
            problems.append(f"{_join(prefix, key)}: required key is missing")
    base = lengths = masses = inertias = None
    if raw.get("base") is not None:
        base = _pair(raw["base"], _join(prefix, "base"), "real", "[x, y]", problems)
    if raw.get("lengths") is not None:
        lengths = _pair(
            raw["lengths"], _join(prefix, "lengths"), "positive", "[l_i1, l_i2]", problems
        )
    if raw.get("masses") is not None:
        masses = _pair(raw["masses"], _join(prefix, "masses"), "positive", "[m_i1, m_i2]", problems)
    if raw.get("inertias") is not None:
        inertias = _pair(
            raw["inertias"],
            _join(prefix, "inertias"),
            "positive",
            "[Theta_i1, Theta_i2]",
            problems,
        )
    elbow = (
        1 if raw.get("elbow") is None else _elbow(raw["elbow"], _join(prefix, "elbow"), problems)
    )
    if len(problems) > n_before:
        return None
    assert lengths is not None and masses is not None
    if inertias is None:
        inertias = default_inertias(masses, lengths)
    return {
        "base": base,
        "lengths": lengths,
        "masses": masses,
        "inertias": inertias,
        "elbow": elbow,
    }


def _controller_fields(
    raw: Mapping[str, Any], prefix: str, problems: list[str]
) -> dict[str, tuple[float, ...]] | None:
    n_before = len(problems)
    out: dict[str, tuple[float, ...]] = {}
    for key in _CONTROLLER_KEYS:
        if key in raw:
            poles = _poles(raw[key], _join(prefix, key), problems)
            if poles is not None:
                out[key] = poles
    return None if len(problems) > n_before else out


#: largest magnitude of any parameter value (SI units): far beyond any mechanism,
#: far below where squares and products of the values overflow
_MAX_MAGNITUDE = 1e12


def _tcp_mass(value: Any, problems: list[str]) -> float | None:
    tcp_mass = _scalar(value, "robot.tcp_mass", "nonnegative", problems)
    if tcp_mass is not None and tcp_mass > _MAX_MAGNITUDE:
        problems.append(f"robot.tcp_mass: must not exceed {_MAX_MAGNITUDE:g} kg, got {tcp_mass!r}")
        return None
    return tcp_mass


def _robot_problems(
    arms: tuple[ArmParameters, ...] | None,
    n_arms: int,
    home: tuple[float, float] | None,
    home_given: bool,
    problems: list[str],
) -> None:
    """Robot-level rules: at least two arms, every arm reaches the home position."""
    if n_arms < 2:
        problems.append(
            f"robot.arms: at least 2 arms are required (one [[robot.arms]] table each), "
            f"got {n_arms}"
        )
        return
    if arms is None or (home_given and home is None):
        return  # the arms or the home position already have problems of their own
    for i in range(n_arms):
        for j in range(i + 1, n_arms):
            a, b = arms[i], arms[j]
            if a.base == b.base and a.lengths == b.lengths and a.elbow == b.elbow:
                problems.append(
                    f"robot.arms[{j + 1}]: identical in base, lengths and elbow to "
                    f"robot.arms[{i + 1}]: the two arms always coincide, so their closure "
                    "constraints are dependent (move a base or change a length)"
                )
    # every value in SI units of a desk-sized robot: the numerics assume |x| << 1e150
    for i, arm in enumerate(arms):
        for key in ("base", "lengths", "masses", "inertias"):
            values = getattr(arm, key)
            if values is not None and any(abs(v) > _MAX_MAGNITUDE for v in values):
                problems.append(f"robot.arms[{i + 1}].{key}: values must not exceed "
                                f"{_MAX_MAGNITUDE:g} in magnitude (SI units), got {values}")
    point = home if home is not None else _centroid(arms)
    what = (
        f"the home position ({point[0]!r}, {point[1]!r})"
        if home_given
        else f"the home position ({point[0]:.6g}, {point[1]:.6g}) (the centroid of the bases; "
        f"set robot.home to choose another)"
    )
    for i, arm in enumerate(arms):
        margin = reach_margin(arm, point)
        if not margin > 0.0:
            l1, l2 = arm.lengths
            rho = math.hypot(point[0] - arm.base[0], point[1] - arm.base[1])
            state = "out of reach of" if margin < 0.0 else "on the workspace boundary of"
            problems.append(
                f"robot.home: {what} is {state} arm {i + 1}: its distance {rho:.6g} m from "
                f"the base ({arm.base[0]:.6g}, {arm.base[1]:.6g}) must lie strictly between "
                f"|l_{i + 1}1 - l_{i + 1}2| = {abs(l1 - l2):.6g} m and "
                f"l_{i + 1}1 + l_{i + 1}2 = {l1 + l2:.6g} m"
            )


def _centroid(arms: Sequence[ArmParameters]) -> tuple[float, float]:
    n = len(arms)
    return (
        math.fsum(a.base[0] for a in arms) / n,
        math.fsum(a.base[1] for a in arms) / n,
    )


def _raise(source: str, problems: list[str]) -> None:
    if problems:
        n = len(problems)
        head = f"{source}: {n} problem{'s' if n != 1 else ''} in the parameters:"
        raise ParameterError("\n".join([head, *(f"  - {p}" for p in problems)]))


# --------------------------------------------------------------------------- data classes


@dataclass(frozen=True)
class ArmParameters:
    """Parameters of one arm ``i`` (paper §2.1).

    Attributes
    ----------
    base : tuple of float
        Drive (base) position ``r_i0``.
    lengths : tuple of float
        ``(l_i1, l_i2)``, active and passive link length, both > 0.
    masses : tuple of float
        ``(m_i1, m_i2)``, link masses, both > 0.
    inertias : tuple of float
        ``(Theta_i1, Theta_i2)``, link inertias about their centres of mass, both
        > 0.  ``None`` at construction means the slender-rod value ``m l^2 / 12``;
        after construction it is always a tuple.
    elbow : int
        Elbow configuration ``sigma_i = sign(sin(q_i2 - q_i1))``, ``+1`` or ``-1``.

    Raises
    ------
    ParameterError
        If any value breaks its rule (all problems in one message).
    """

    base: tuple[float, float]
    lengths: tuple[float, float]
    masses: tuple[float, float]
    inertias: tuple[float, float] | None = None
    elbow: int = 1

    def __post_init__(self) -> None:
        problems: list[str] = []
        raw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields = _arm_fields(raw, "", problems)
        _raise("<ArmParameters>", problems)
        assert fields is not None
        for key, value in fields.items():
            object.__setattr__(self, key, value)


def default_inertias(masses: Sequence[float], lengths: Sequence[float]) -> tuple[float, float]:
    """A slender rod's ``Theta = m l^2 / 12`` for each link (robot.md's default)."""
    return (masses[0] * lengths[0] ** 2 / 12.0, masses[1] * lengths[1] ** 2 / 12.0)


@dataclass(frozen=True)
class ControllerParameters:
    """Pole placement of the constraint and tracking controllers (paper §3.3, §3.5).

    Attributes
    ----------
    coupling_poles : tuple of float
        Poles of each constraint residual's error dynamics, one per derivative
        level of a constraint chain; the default ``(-25, -25)`` gives
        ``c'' + 50 c' + 625 c = 0``.  A single value means all poles at that
        value.  A plain number is accepted and stored as a 1-tuple.
    tracking_poles : tuple of float
        Poles of each TCP coordinate's tracking error; the default ``(-5, -5)``
        gives ``e'' + 10 e' + 25 e = 0``.

    Raises
    ------
    ParameterError
        If a pole is not a negative real number or a list is empty.
    """

    coupling_poles: tuple[float, ...] = (-25.0, -25.0)
    tracking_poles: tuple[float, ...] = (-5.0, -5.0)

    def __post_init__(self) -> None:
        problems: list[str] = []
        raw = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields = _controller_fields(raw, "controller", problems)
        _raise("<ControllerParameters>", problems)
        assert fields is not None
        for key, value in fields.items():
            object.__setattr__(self, key, value)


@dataclass(frozen=True)
class RobotParameters:
    """Parameters of the whole planar parallel robot.

    Attributes
    ----------
    arms : tuple of ArmParameters
        The arms in order ``1, 2, ...``; at least two.
    tcp_mass : float
        TCP particle mass ``m_e`` (>= 0), split evenly over the arms (paper eq. 4).
    home : tuple of float or None
        Home position of the TCP; ``None`` means the centroid of the bases (see
        :attr:`home_position`).  Every arm must reach it strictly inside its
        workspace.
    controller : ControllerParameters
        Controller poles.
    source : str or None
        The file the parameters were read from; not compared.

    Raises
    ------
    ParameterError
        If any value breaks its rule (all problems in one message).
    """

    arms: tuple[ArmParameters, ...]
    tcp_mass: float = _DEFAULT_TCP_MASS
    home: tuple[float, float] | None = None
    controller: ControllerParameters = ControllerParameters()
    source: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        problems: list[str] = []
        arms: tuple[ArmParameters, ...] | None
        if isinstance(self.arms, list | tuple):
            arms = tuple(self.arms)
            for i, arm in enumerate(arms):
                if not isinstance(arm, ArmParameters):
                    problems.append(
                        f"robot.arms[{i + 1}]: must be an ArmParameters, got {_describe(arm)}"
                    )
            n_arms = len(arms)
        else:
            problems.append(
                f"robot.arms: must be a tuple of ArmParameters, got {_describe(self.arms)}"
            )
            arms, n_arms = None, 0
        tcp_mass = _tcp_mass(self.tcp_mass, problems)
        home = None
        if self.home is not None:
            home = _pair(self.home, "robot.home", "real", "[x, y]", problems)
        if not isinstance(self.controller, ControllerParameters):
            problems.append(
                f"controller: must be a ControllerParameters, got {_describe(self.controller)}"
            )
        if not problems:
            _robot_problems(arms, n_arms, home, self.home is not None, problems)
        _raise(self.source or "<RobotParameters>", problems)
        object.__setattr__(self, "arms", arms)
        object.__setattr__(self, "tcp_mass", tcp_mass)
        object.__setattr__(self, "home", home)

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return len(self.arms)

    @property
    def home_position(self) -> tuple[float, float]:
        """The home position: :attr:`home` if given, else the centroid of the bases."""
        return self.home if self.home is not None else _centroid(self.arms)

    def arm_tcp_mass(self) -> float:
        """Each arm's share ``m_ie = m_e / n_arms`` of the TCP mass (paper eq. 4)."""
        return self.tcp_mass / self.n_arms

    def vector(self) -> np.ndarray:
        """Flat numeric parameter vector, 9 entries per arm, arm after arm.

        Returns
        -------
        numpy.ndarray
            ``[r0x, r0y, l1, l2, m1, m2, Th1, Th2, m_ie]`` for arm 1, then arm 2,
            ..., with ``m_ie = tcp_mass / n_arms``; shape ``(9 * n_arms,)``.
        """
        me = self.arm_tcp_mass()
        rows = [
            [*a.base, *a.lengths, *a.masses, *a.inertias, me]  # type: ignore[misc]
            for a in self.arms
        ]
        return np.asarray(rows, dtype=float).reshape(-1)

    def with_changes(self, **changes: Any) -> RobotParameters:
        """A copy with some fields replaced (:func:`dataclasses.replace`), validated again.

        Raises
        ------
        ParameterError
            If the changed parameters break a rule.
        """
        return dataclasses.replace(self, **changes)


# --------------------------------------------------------------------------- defaults


def default_parameters(n_arms: int = 3) -> RobotParameters:
    """The reference robot of ``spec/robot.md`` with ``n_arms`` arms.

    With 3 arms the bases are ``A1 = (0, 0)``, ``A2 = (0.6, 0)``,
    ``A3 = (0.3, 0.3 sqrt 3)`` and the home position is their centroid.  With 2
    arms (the five-bar) the bases are ``A1`` and ``A2`` and the home position is
    ``(0.3, 0.25)`` (the centroid would lie on the base line).  With 4 or more
    the bases lie evenly, counter-clockwise, on the circumcircle of the 3-arm
    triangle (centre ``(0.3, 0.1 sqrt 3)``, radius ``0.6 / sqrt 3``), starting at
    ``A1``; home is their centroid.  Every arm has ``l = (0.25, 0.35)``,
    ``m = (1.2, 0.6)``, ``Theta = m l^2 / 12`` and elbow ``+1``; ``m_e = 0.5``.

    Parameters
    ----------
    n_arms : int
        Number of arms, at least 2.

    Returns
    -------
    RobotParameters

    Raises
    ------
    ParameterError
        If ``n_arms`` is not an integer >= 2.
    """
    if isinstance(n_arms, bool) or not isinstance(n_arms, numbers.Integral) or n_arms < 2:
        raise ParameterError(
            f"default_parameters: n_arms must be an integer >= 2, got {_describe(n_arms)}"
        )
    n_arms = int(n_arms)
    home: tuple[float, float] | None = None
    if n_arms == 3:
        bases = [(0.0, 0.0), (0.6, 0.0), (0.3, 0.3 * math.sqrt(3.0))]
    elif n_arms == 2:
        bases = [(0.0, 0.0), (0.6, 0.0)]
        home = (0.3, 0.25)
    else:
        cx, cy = _DEFAULT_CENTROID
        phi0 = math.atan2(0.0 - cy, 0.0 - cx)
        bases = []
        for k in range(n_arms):
            phi = phi0 + 2.0 * math.pi * k / n_arms
            bases.append(
                (
                    cx + _DEFAULT_CIRCUMRADIUS * math.cos(phi),
                    cy + _DEFAULT_CIRCUMRADIUS * math.sin(phi),
                )
            )
        bases[0] = (0.0, 0.0)  # exactly A1, not A1 up to round-off
    arms = tuple(
        ArmParameters(base=b, lengths=_DEFAULT_LENGTHS, masses=_DEFAULT_MASSES) for b in bases
    )
    return RobotParameters(arms=arms, tcp_mass=_DEFAULT_TCP_MASS, home=home)


# --------------------------------------------------------------------------- files


def parameters_from_dict(data: Mapping[str, Any], *, source: str = "<dict>") -> RobotParameters:
    """Build validated parameters from the parsed contents of a parameter file.

    Parameters
    ----------
    data : mapping
        The TOML document as a dict (``[robot]``, ``[[robot.arms]]``, optional
        ``[controller]``).
    source : str
        Where the data came from; it starts every error message.

    Returns
    -------
    RobotParameters

    Raises
    ------
    ParameterError
        Listing every problem found (unknown keys, wrong types, broken rules).
    """
    problems: list[str] = []
    if not isinstance(data, Mapping):
        _raise(source, [f"the document must be a table, got {_describe(data)}"])
    robot = _robot_from_dict(data.get("robot"), problems)
    controller = _controller_from_dict(data.get("controller"), problems)
    _unknown_keys(data, _TOP_KEYS, "", problems)
    _raise(source, problems)
    assert robot is not None and controller is not None
    return RobotParameters(**robot, controller=controller, source=source)


def _robot_from_dict(robot: Any, problems: list[str]) -> dict[str, Any] | None:
    """Check the ``[robot]`` table; return the keyword arguments of :class:`RobotParameters`."""
    if robot is None:
        problems.append("robot: required table [robot] is missing")
        return None
    if not isinstance(robot, Mapping):
        problems.append(f"robot: must be a table ([robot]), got {_describe(robot)}")
        return None
    n_before = len(problems)
    _unknown_keys(robot, _ROBOT_KEYS, "robot", problems)
    tcp_mass: float | None = _DEFAULT_TCP_MASS
    if "tcp_mass" in robot:
        tcp_mass = _tcp_mass(robot["tcp_mass"], problems)
    home = None
    if "home" in robot:
        home = _pair(robot["home"], "robot.home", "real", "[x, y]", problems)

    raw_arms = robot.get("arms", [])
    arms: list[ArmParameters] | None = []
    if not isinstance(raw_arms, list) or not all(isinstance(a, Mapping) for a in raw_arms):
        problems.append(
            "robot.arms: must be an array of tables (one [[robot.arms]] per arm), "
            f"got {_describe(raw_arms)}"
        )
        return None
    for i, raw in enumerate(raw_arms):
        prefix = f"robot.arms[{i + 1}]"
        _unknown_keys(raw, _ARM_KEYS, prefix, problems)
        fields = _arm_fields(raw, prefix, problems)
        if fields is None:
            arms = None
        elif arms is not None:
            arms.append(ArmParameters(**fields))
    _robot_problems(
        tuple(arms) if arms is not None else None, len(raw_arms), home, "home" in robot, problems
    )
    if len(problems) > n_before:
        return None
    return {"arms": tuple(arms or ()), "tcp_mass": tcp_mass, "home": home}


def _controller_from_dict(raw: Any, problems: list[str]) -> ControllerParameters | None:
    """Check the optional ``[controller]`` table."""
    if raw is None:
        return ControllerParameters()
    if not isinstance(raw, Mapping):
        problems.append(f"controller: must be a table ([controller]), got {_describe(raw)}")
        return None
    _unknown_keys(raw, _CONTROLLER_KEYS, "controller", problems)
    fields = _controller_fields(raw, "controller", problems)
    return None if fields is None else ControllerParameters(**fields)


def load_parameters(path: str | os.PathLike[str]) -> RobotParameters:
    """Read and validate a TOML parameter file.

    Parameters
    ----------
    path : str or os.PathLike
        The file.

    Returns
    -------
    RobotParameters
        With ``source`` set to ``path``.

    Raises
    ------
    ParameterError
        If the file is missing or unreadable, is not valid TOML (the message
        carries tomllib's ``(at line N, column M)``) or breaks any rule; every
        message starts with the file name.
    """
    from closedchain.cache import read_input

    source = os.fspath(path)
    try:
        raw = read_input(source, "parameter file")
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    except FileNotFoundError:
        raise ParameterError(f"{source}: parameter file not found") from None
    except IsADirectoryError:
        raise ParameterError(f"{source}: is a directory, not a parameter file") from None
    except OSError as exc:
        raise ParameterError(
            f"{source}: cannot read parameter file: {exc.strerror or exc}"
        ) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(
            f"{source}: not a UTF-8 text file (invalid byte at offset {exc.start})"
        ) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: TOML syntax error: {exc}") from None
    return parameters_from_dict(data, source=source)


def parameters_to_dict(params: RobotParameters) -> dict[str, Any]:
    """The parameter-file contents of ``params`` as plain dicts, lists and floats.

    Inertias and elbows are written explicitly; ``home`` only where it is set.
    """
    robot: dict[str, Any] = {"tcp_mass": float(params.tcp_mass)}
    if params.home is not None:
        robot["home"] = [float(v) for v in params.home]
    robot["arms"] = [
        {
            "base": [float(v) for v in arm.base],
            "lengths": [float(v) for v in arm.lengths],
            "masses": [float(v) for v in arm.masses],
            "inertias": [float(v) for v in arm.inertias],  # type: ignore[union-attr]
            "elbow": int(arm.elbow),
        }
        for arm in params.arms
    ]
    controller = {
        "coupling_poles": [float(v) for v in params.controller.coupling_poles],
        "tracking_poles": [float(v) for v in params.controller.tracking_poles],
    }
    return {"robot": robot, "controller": controller}


def dumps_parameters(params: RobotParameters) -> str:
    """The TOML text of ``params`` (floats as ``repr``, so loading it back is exact)."""
    return tomli_w.dumps(parameters_to_dict(params))


def save_parameters(params: RobotParameters, path: str | os.PathLike[str]) -> None:
    """Write ``params`` as a TOML parameter file, atomically.

    The text is serialised first, then written to a temporary file in the
    target's directory and moved over ``path`` with :func:`os.replace`; on any
    failure the temporary file is removed and an existing ``path`` is left
    untouched.
    """
    from closedchain.cache import write_temp

    target = Path(os.fspath(path))
    text = dumps_parameters(params).encode("utf-8")
    tmp = write_temp(target, lambda fh: fh.write(text), sync=True)
    try:
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
