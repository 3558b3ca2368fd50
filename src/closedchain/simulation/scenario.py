"""Scenarios: what to simulate (robot.md S1-S3, or a TOML scenario file).

A scenario gives the start (a TCP point with joint-angle offsets and a TCP
velocity, or explicit joint states), the duration and the input: constant
torques, or the tracking controller on N (paper §3.5) with a path, a time law
and prestress steps.  Built-in: ``free`` (S1), ``torque`` (S2), ``paper`` (S3).

Scenario file layout (all keys optional unless said otherwise)::

    [scenario]
    name = "my run"
    duration = 4.0                  # s, required
    [start]
    tcp_offset = [-0.06, -0.05]     # m, start TCP = home + offset (default [0, 0])
    tcp_velocity = [0.0, 0.0]       # m/s, consistent joint velocities
    angle_offsets_deg = [5, -4, -3, 2, 4, -3]   # added to the joint angles
    # q = [...]; dq = [...]          # or explicit joint angles/rates (rad, rad/s)
    # either constant torques ...
    # [input]
    # torques = [0.2, -0.1, 0.05]   # N m, constant (default: all zero)
    # ... or the controller (the two exclude each other)
    [controller]                    # present: track the path with arm 1's tip
    tracking_poles = [-5.0, -5.0]
    coupling_poles = [-25.0, -25.0]
    extra_outputs = [[1, 1, 1, 1], [1, -1, 1, -1]]  # > 3 arms: n-2 rows of weights on
                                    # tau (relative degree 0); prestress acts on the first
    [[controller.path]]             # segments from the start TCP
    line = 0.06                     # m (optional heading_deg)
    [[controller.path]]
    arc = 0.04                      # m radius, angle_deg > 0 turns left
    angle_deg = 90
    [controller.timing]
    start = 0.5                     # s
    duration = 2.5                  # s
    [[controller.prestress]]        # y3 = value from t on (a step)
    t = 2.0
    value = -10.0
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FsPath
from typing import Any

from closedchain.errors import ScenarioError


class FrozenMapping(Mapping[str, Any]):
    """A read-only, hashable mapping (a path segment of a scenario: ``{"line": 0.06}``)."""

    def __init__(self, items: Mapping[str, Any]) -> None:
        self._items = dict(items)
        self._key = tuple(sorted((str(k), _frozen(v)) for k, v in self._items.items()))

    def __getitem__(self, key: str) -> Any:
        return self._items[key]

    def __iter__(self) -> Any:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)

    def __hash__(self) -> int:
        return hash(self._key)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Mapping) and dict(self) == dict(other)

    def __repr__(self) -> str:
        return repr(self._items)


def _frozen(value: Any) -> Any:
    """Lists to tuples and mappings to FrozenMapping, all the way down."""
    if isinstance(value, Mapping):
        return value if isinstance(value, FrozenMapping) else FrozenMapping(value)
    if isinstance(value, list | tuple):
        return tuple(_frozen(v) for v in value)
    return value


def _finite_number(value: Any) -> bool:
    return (isinstance(value, int | float) and not isinstance(value, bool)
            and math.isfinite(value))


@dataclass(frozen=True)
class Start:
    """Start state: TCP offset from home plus angle offsets, or explicit ``q, dq``."""

    tcp_offset: tuple[float, float] = (0.0, 0.0)
    tcp_velocity: tuple[float, float] = (0.0, 0.0)
    angle_offsets_deg: tuple[float, ...] | None = None
    q: tuple[float, ...] | None = None
    dq: tuple[float, ...] | None = None


@dataclass(frozen=True)
class ControllerSpec:
    """The tracking controller on N (paper §3.5)."""

    path: tuple[Mapping[str, Any], ...] = ()
    timing: tuple[float, float] = (0.5, 2.5)
    prestress: tuple[tuple[float, float], ...] = ()
    tracking_poles: tuple[float, ...] | None = None
    coupling_poles: tuple[float, ...] | None = None
    extra_outputs: tuple[tuple[float, ...], ...] | None = None
    #: the backlash-free prestress policy (replaces the prestress steps), or None
    prestress_policy: Any = None

    def __post_init__(self) -> None:
        """Frozen all the way down (a built-in scenario cannot be changed by a caller) and
        checked where it is built in Python, naming the field."""
        for name in ("path", "timing", "prestress", "tracking_poles", "coupling_poles",
                     "extra_outputs"):
            object.__setattr__(self, name, _frozen(getattr(self, name)))
        if not all(isinstance(seg, Mapping) for seg in self.path):
            raise ScenarioError("ControllerSpec.path: give one mapping per segment, e.g. "
                                '{"line": 0.06} or {"arc": 0.04, "angle_deg": 90}')
        if len(self.timing) != 2 or not all(_finite_number(v) for v in self.timing) \
                or self.timing[1] <= 0:
            raise ScenarioError(f"ControllerSpec.timing {self.timing!r}: give (start, "
                                "duration) in s, duration > 0")
        for step in self.prestress:
            if len(step) != 2 or not all(_finite_number(v) for v in step):
                raise ScenarioError(f"ControllerSpec.prestress {self.prestress!r}: give "
                                    "(t, value) pairs of numbers")
        for name in ("tracking_poles", "coupling_poles"):
            poles = getattr(self, name)
            if poles is not None and not (poles and all(_finite_number(v) and v < 0
                                                        for v in poles)):
                raise ScenarioError(f"ControllerSpec.{name} {poles!r}: give negative "
                                    "numbers")


@dataclass(frozen=True)
class Scenario:
    """What to simulate.  ``torques`` None and ``controller`` None: tau = 0."""

    name: str
    duration: float
    start: Start = field(default_factory=Start)
    torques: tuple[float, ...] | None = None
    controller: ControllerSpec | None = None
    description: str = ""
    source: str | None = None

    def __post_init__(self) -> None:
        """Checked where it is built in Python (a file is checked with its own names)."""
        if not _finite_number(self.duration) or self.duration <= 0:
            raise ScenarioError(f"Scenario {self.name!r}: duration={self.duration!r} must be "
                                "a positive number of seconds")
        if self.torques is not None:
            object.__setattr__(self, "torques", _frozen(self.torques))
            if not all(_finite_number(v) for v in self.torques):
                raise ScenarioError(f"Scenario {self.name!r}: torques={self.torques!r} must "
                                    "be finite numbers (N m)")
        if self.torques is not None and self.controller is not None:
            raise ScenarioError(f"Scenario {self.name!r}: give torques or a controller, not "
                                "both")


S1 = Scenario(
    name="free",
    duration=1.0,
    start=Start(tcp_velocity=(0.10, 0.05)),
    description="S1: no control, tau = 0, consistent start at home with TCP velocity "
    "(0.10, 0.05) m/s; kinetic energy constant",
)
S2 = Scenario(
    name="torque",
    duration=0.6,
    torques=(0.2, -0.1, 0.05),
    description="S2: constant torques (0.2, -0.1, 0.05) N m from rest at home",
)
S3 = Scenario(
    name="paper",
    duration=4.0,
    start=Start(tcp_offset=(-0.06, -0.05), angle_offsets_deg=(5, -4, -3, 2, 4, -3)),
    controller=ControllerSpec(
        path=({"line": 0.06}, {"arc": 0.04, "angle_deg": 90.0}, {"line": 0.06}),
        timing=(0.5, 2.5),
        prestress=((2.0, -10.0),),
    ),
    description="S3: the paper's section 4: inconsistent start, line-arc-line path with "
    "a quintic time law, prestress step y3 = -10 N m at t = 2 s",
)
BUILTIN = {"free": S1, "torque": S2, "paper": S3}
ALIASES = {"s1": "free", "s2": "torque", "s3": "paper"}


def get_scenario(name_or_file: str) -> Scenario:
    """A built-in scenario by name (``free``, ``torque``, ``paper``, or S1-S3) or a file."""
    key = ALIASES.get(name_or_file.lower(), name_or_file.lower())
    if key in BUILTIN:
        return BUILTIN[key]
    path = FsPath(name_or_file)
    if path.suffix == ".toml" or path.exists():
        return load_scenario(path)
    close = difflib.get_close_matches(key, list(BUILTIN) + list(ALIASES), n=1)
    hint = f" (did you mean '{close[0]}'?)" if close else ""
    raise ScenarioError(
        f"unknown scenario '{name_or_file}'{hint}: use one of {', '.join(BUILTIN)} "
        "or a .toml scenario file"
    )


_KEYS: dict[str, set[str]] = {
    "": {"scenario", "start", "input", "controller"},
    "scenario": {"name", "duration", "description"},
    "start": {"tcp_offset", "tcp_velocity", "angle_offsets_deg", "q", "dq"},
    "input": {"torques"},
    "controller": {"path", "timing", "prestress", "prestress_policy", "tracking_poles",
                   "coupling_poles",
                   "extra_outputs"},
    "controller.timing": {"start", "duration"},
    "controller.prestress": {"t", "value"},
}


class _Collector:
    def __init__(self, source: str) -> None:
        self.source = source
        self.problems: list[str] = []

    def add(self, msg: str) -> None:
        self.problems.append(msg)

    def unknown(self, table: Mapping[str, Any], where: str, allowed_key: str) -> None:
        allowed = _KEYS[allowed_key]
        for k in table:
            if k not in allowed:
                close = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = f" (did you mean '{close[0]}'?)" if close else ""
                full = f"{where}.{k}" if where else k
                self.add(f"unknown key '{full}'{hint}")

    def number(self, value: Any, where: str, *, positive: bool = False,
               nonneg: bool = False, negative: bool = False) -> float | None:
        if isinstance(value, bool) or not isinstance(value, int | float):
            self.add(f"{where}: must be a number, got {type(value).__name__} {value!r}")
            return None
        v = float(value)
        if not math.isfinite(v):
            self.add(f"{where}: must be finite, got {v}")
        elif positive and v <= 0:
            self.add(f"{where}: must be > 0, got {v:g}")
        elif nonneg and v < 0:
            self.add(f"{where}: must be >= 0, got {v:g}")
        elif negative and v >= 0:
            self.add(f"{where}: must be < 0 (a stable pole), got {v:g}")
        else:
            return v
        return None

    def vector(self, value: Any, where: str, length: int | None = None,
               negative: bool = False) -> tuple[float, ...] | None:
        if not isinstance(value, list) or not value:
            self.add(f"{where}: must be a non-empty list of numbers, got {value!r}")
            return None
        if length is not None and len(value) != length:
            self.add(f"{where}: must have {length} entries, got {len(value)}")
            return None
        out = [self.number(v, f"{where}[{i + 1}]", negative=negative) for i, v in enumerate(value)]
        return None if any(v is None for v in out) else tuple(out)  # type: ignore[arg-type]

    def table(self, data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
        value = data.get(key, {})
        if not isinstance(value, dict):
            self.add(f"{where}: must be a table, got {type(value).__name__}")
            return {}
        return value

    def done(self) -> None:
        if self.problems:
            n = len(self.problems)
            head = f"{self.source}: {n} problem{'s' if n != 1 else ''} in the scenario:"
            raise ScenarioError("\n".join([head, *(f"  - {p}" for p in self.problems)]))


def load_scenario(path: str | FsPath) -> Scenario:
    """Read and validate a scenario file (layout in the module docstring)."""
    from closedchain.cache import read_input

    path = FsPath(path)
    try:
        text = read_input(path, "scenario file").decode("utf-8")
    except ValueError as exc:  # not a regular file, too big (UnicodeDecodeError below)
        if isinstance(exc, UnicodeDecodeError):
            raise ScenarioError(f"{path}: cannot read the scenario file ({exc})") from None
        raise ScenarioError(str(exc)) from None
    except FileNotFoundError:
        raise ScenarioError(f"{path}: scenario file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{path}: cannot read the scenario file ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: TOML syntax error: {exc}") from None
    return scenario_from_dict(data, source=str(path))


def scenario_from_dict(data: Mapping[str, Any], *, source: str = "<dict>") -> Scenario:
    """Build a validated :class:`Scenario` from the parsed contents of a file."""
    col = _Collector(source)
    col.unknown(data, "", "")
    sc = col.table(data, "scenario", "scenario")
    col.unknown(sc, "scenario", "scenario")
    name = sc.get("name", FsPath(source).stem)
    if not isinstance(name, str):
        col.add(f"scenario.name: must be a string, got {name!r}")
        name = "scenario"
    duration = None
    if "duration" not in sc:
        col.add("scenario.duration: missing (the simulated time in s)")
    else:
        duration = col.number(sc["duration"], "scenario.duration", positive=True)

    st = col.table(data, "start", "start")
    col.unknown(st, "start", "start")
    start_kw: dict[str, Any] = {}
    for key, length in (("tcp_offset", 2), ("tcp_velocity", 2)):
        if key in st:
            start_kw[key] = col.vector(st[key], f"start.{key}", length)
    for key in ("angle_offsets_deg", "q", "dq"):
        if key in st:
            start_kw[key] = col.vector(st[key], f"start.{key}")
    if ("q" in st) != ("dq" in st):
        col.add("start: give both 'q' and 'dq' or neither")
    if "q" in st and ("tcp_offset" in st or "angle_offsets_deg" in st):
        col.add("start: 'q' excludes 'tcp_offset' and 'angle_offsets_deg'")

    inp = col.table(data, "input", "input")
    col.unknown(inp, "input", "input")
    torques = col.vector(inp["torques"], "input.torques") if "torques" in inp else None

    controller = None
    if "controller" in data:
        ct = col.table(data, "controller", "controller")
        col.unknown(ct, "controller", "controller")
        if torques is not None:
            col.add("input.torques and [controller] exclude each other: the controller "
                    "computes the torques")
        path = ct.get("path", [])
        if not isinstance(path, list) or not all(isinstance(p, dict) for p in path):
            col.add("controller.path: must be an array of tables ([[controller.path]])")
            path = []
        timing = col.table(ct, "timing", "controller.timing")
        col.unknown(timing, "controller.timing", "controller.timing")
        t0 = col.number(timing.get("start", 0.5), "controller.timing.start", nonneg=True)
        td = col.number(timing.get("duration", 2.5), "controller.timing.duration",
                        positive=True)
        pre = ct.get("prestress", [])
        steps: list[tuple[float, float]] = []
        if not isinstance(pre, list):
            col.add("controller.prestress: must be an array of tables ([[controller.prestress]])")
            pre = []
        for i, item in enumerate(pre):
            where = f"controller.prestress[{i + 1}]"
            if not isinstance(item, dict):
                col.add(f"{where}: must be a table with 't' and 'value'")
                continue
            col.unknown(item, where, "controller.prestress")
            if "t" not in item or "value" not in item:
                col.add(f"{where}: needs both 't' and 'value'")
                continue
            t = col.number(item["t"], f"{where}.t", nonneg=True)
            v = col.number(item["value"], f"{where}.value")
            if t is not None and v is not None:
                if any(t == t_prev for t_prev, _ in steps):
                    col.add(f"{where}.t: a second prestress step at t = {t:g} s (each time "
                            "at most once)")
                steps.append((t, v))
        poles = {}
        for key in ("tracking_poles", "coupling_poles"):
            if key in ct:
                raw = ct[key] if isinstance(ct[key], list) else [ct[key]]
                poles[key] = col.vector(raw, f"controller.{key}", negative=True)
        extra = None
        if "extra_outputs" in ct:
            eo = ct["extra_outputs"]
            if not isinstance(eo, list) or not all(isinstance(r, list) for r in eo):
                col.add("controller.extra_outputs: must be a list of weight lists")
            else:
                rows = [col.vector(r, f"controller.extra_outputs[{i + 1}]")
                        for i, r in enumerate(eo)]
                extra = tuple(r for r in rows if r is not None)
        if not col.problems:
            from closedchain.simulation.reference import Path

            try:
                Path.from_spec((0.0, 0.0), path, where=f"{source}: controller.path")
            except ScenarioError as exc:
                col.add(str(exc))
        policy = None
        if "prestress_policy" in ct:
            from closedchain.feedback.prestress import PrestressPolicy

            spec = ct["prestress_policy"]
            if not isinstance(spec, dict):
                col.add("controller.prestress_policy: must be a table "
                        "([controller.prestress_policy])")
            else:
                try:
                    policy = PrestressPolicy.from_spec(spec, "controller.prestress_policy")
                except ScenarioError as exc:
                    col.add(str(exc))
        controller = ControllerSpec(
            path=tuple(path),
            timing=(t0 or 0.0, td or 1.0),
            prestress=tuple(sorted(steps)),
            prestress_policy=policy,
            tracking_poles=poles.get("tracking_poles"),
            coupling_poles=poles.get("coupling_poles"),
            extra_outputs=extra,
        )
    col.done()
    return Scenario(
        name=name,
        duration=float(duration),  # type: ignore[arg-type]
        start=Start(**start_kw),
        torques=torques,
        controller=controller,
        description=str(sc.get("description", "")),
        source=source,
    )


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """The scenario as plain data (for summary.json)."""
    out: dict[str, Any] = {"name": sc.name, "duration": sc.duration,
                           "description": sc.description, "source": sc.source}
    st = sc.start
    out["start"] = {k: (list(v) if isinstance(v, tuple) else v)
                    for k, v in st.__dict__.items() if v is not None}
    out["torques"] = list(sc.torques) if sc.torques is not None else None
    if sc.controller is not None:
        c = sc.controller
        out["controller"] = {
            "path": [dict(p) for p in c.path],
            "timing": {"start": c.timing[0], "duration": c.timing[1]},
            "prestress": [{"t": t, "value": v} for t, v in c.prestress],
            "tracking_poles": list(c.tracking_poles) if c.tracking_poles else None,
            "coupling_poles": list(c.coupling_poles) if c.coupling_poles else None,
            "extra_outputs": [list(r) for r in c.extra_outputs] if c.extra_outputs else None,
            "prestress_policy": None if c.prestress_policy is None else {
                "kind": c.prestress_policy.kind, "margin": c.prestress_policy.margin,
                "signs": list(c.prestress_policy.signs), "strict": c.prestress_policy.strict},
        }
    return out



def scenario_file_dict(sc: Scenario) -> dict[str, Any]:
    """The scenario in the scenario-file layout (the module text): what
    ``scenario_from_dict`` reads back to an equal scenario, and what a file would say."""
    doc: dict[str, Any] = {"scenario": {"name": sc.name, "duration": sc.duration}}
    if sc.description:
        doc["scenario"]["description"] = sc.description
    start = {k: list(v) for k, v in sc.start.__dict__.items() if v is not None}
    if start:
        doc["start"] = start
    if sc.torques is not None:
        doc["input"] = {"torques": list(sc.torques)}
    c = sc.controller
    if c is not None:
        ct: dict[str, Any] = {
            "path": [dict(seg) for seg in c.path],
            "timing": {"start": c.timing[0], "duration": c.timing[1]},
        }
        if c.prestress:
            ct["prestress"] = [{"t": t, "value": v} for t, v in c.prestress]
        for key in ("tracking_poles", "coupling_poles"):
            if getattr(c, key) is not None:
                ct[key] = list(getattr(c, key))
        if c.extra_outputs is not None:
            ct["extra_outputs"] = [list(r) for r in c.extra_outputs]
        if c.prestress_policy is not None:
            pol = c.prestress_policy
            ct["prestress_policy"] = {"kind": pol.kind, "margin": pol.margin,
                                      "signs": list(pol.signs), "strict": pol.strict}
        doc["controller"] = ct
    return doc


def dumps_scenario(sc: Scenario) -> str:
    """The scenario as a TOML scenario file (``closedchain scenario show NAME``)."""
    import tomli_w

    head = (f"# scenario '{sc.name}' in the scenario-file layout"
            + (f" ({sc.source})" if sc.source else " (built in)") + "\n")
    return head + tomli_w.dumps(scenario_file_dict(sc))
