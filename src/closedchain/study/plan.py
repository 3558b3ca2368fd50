"""The plan of a sweep: its documents, axes and runs (issue 11).

A sweep file names a scenario (built in or a file), optionally a base parameter file,
and axes; each axis sets one key of the parameter file (``robot.…``) or of the scenario
file (``scenario.…``, ``start.…``, ``input.…``, ``controller.…``) exactly as their TOML
layouts name it, ``[i]`` the i-th element or table, ``[*]`` all of them::

    [sweep]
    scenario = "torque"
    # params = "robot.toml"        # relative to this file
    # mode = "grid"                # or "random" with samples = N and seed = S
    # plot = "max_abs_F"           # the number sweep.png shows
    [[sweep.axis]]
    path = "input.torques[0]"
    values = [0.2, 0.4]            # or: range = [lo, hi], n = 5
    [[sweep.axis]]
    path = "robot.tcp_mass"
    values = [0.5, 0.8]

A built-in scenario is addressed through its file form (``closedchain scenario show
NAME``); a scenario with a controller has its poles there (the parameter file's where
it names none, as in the run).  ``params.…`` addresses the whole parameter file, e.g.
``params.controller.coupling_poles[*]``.  Every path is checked against the documents
before any run starts.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import itertools
import json
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from closedchain.cache import read_input
from closedchain.errors import ClosedChainError, ScenarioError

if TYPE_CHECKING:
    from closedchain.params import RobotParameters
    from closedchain.simulation.scenario import Scenario

Value = float | int | bool | str
"""An axis value: what a TOML key of the two layouts can hold (numbers mostly)."""

SWEEP_KEYS = ("scenario", "params", "mode", "samples", "seed", "plot", "axis")


@dataclass(frozen=True)
class Axis:
    """One swept key: its ``path`` and the values it takes."""

    path: str
    values: tuple[Value, ...]


@dataclass(frozen=True)
class Sweep:
    """A checked sweep: the documents to vary and the axes."""

    scenario_doc: dict[str, Any] = field(hash=False)
    params_doc: dict[str, Any] = field(hash=False)
    axes: tuple[Axis, ...]
    mode: str = "grid"
    samples: int = 0
    seed: int = 0
    source: str = "<sweep>"
    plot: str = "max_abs_F"
    #: keys of the scenario's controller table put in from the parameter file (its
    #: poles), so that a path can address them; a run without such an axis leaves them
    #: to the parameter file again (where ``params.controller.…`` may be swept)
    filled: tuple[str, ...] = ()
    #: the scenario is a built-in one: its runs keep the built-in rules (torques cycled
    #: to the robot's number of arms, as ``closedchain simulate torque`` does)
    builtin: bool = False

    def runs(self) -> list[dict[str, Value]]:
        """The axis values of every run, in order: the grid's product (the last axis
        fastest), or ``samples`` draws, each axis one of its values (seeded)."""
        if self.mode == "grid":
            return [dict(zip((a.path for a in self.axes), combo, strict=True))
                    for combo in itertools.product(*(a.values for a in self.axes))]
        rng = np.random.default_rng(self.seed)
        return [{a.path: a.values[int(rng.integers(len(a.values)))] for a in self.axes}
                for _ in range(self.samples)]

    def documents(self, values: Mapping[str, Value]) -> tuple[dict[str, Any], dict[str, Any]]:
        """The scenario and parameter documents of one run (copies, values put in)."""
        sdoc, pdoc = copy.deepcopy(self.scenario_doc), copy.deepcopy(self.params_doc)
        for path, value in values.items():
            doc, parts = _document(path, pdoc, sdoc, self.source)
            for container, key in _targets(doc, parts, path, self.source):
                container[key] = value
        for key in self.filled:
            if not any(_parts(p, self.source)[:2] == ["controller", key] for p in values):
                del sdoc["controller"][key]
        return sdoc, pdoc

    def fingerprint(self, settings: Mapping[str, Any]) -> str:
        """SHA-256 of what decides every run's result besides its axis values: the base
        documents (built in or not), the axis paths, the integrator settings and the
        version (a rerun into the same folder reuses rows only under the same
        fingerprint)."""
        from closedchain import __version__

        text = json.dumps([self.scenario_doc, self.params_doc, [a.path for a in self.axes],
                           dict(settings), self.builtin, __version__], sort_keys=True,
                          default=str)
        return hashlib.sha256(text.encode()).hexdigest()


def _document(path: str, pdoc: dict[str, Any], sdoc: dict[str, Any], where: str
              ) -> tuple[dict[str, Any], list[str | int]]:
    """The document a path addresses and its parts in it: ``robot.…`` the parameter
    file's robot, ``params.…`` the whole parameter file (its ``[controller]`` poles too),
    anything else the scenario file."""
    parts = _parts(path, where)
    if parts[0] == "params":
        if len(parts) < 2:
            raise ScenarioError(f"{where}: path {path!r}: params. is followed by a key of "
                                "the parameter file, e.g. params.controller.coupling_poles[0]")
        return pdoc, parts[1:]
    return (pdoc if parts[0] == "robot" else sdoc), parts


def _parts(path: str, where: str) -> list[str | int]:
    """``input.torques[0]`` -> ``["input", "torques", 0]`` (``[*]`` -> ``"*"``)."""
    tokens = re.findall(r"(\.?)([A-Za-z_][A-Za-z0-9_]*)|\[(\d+|\*)\]", path)
    rebuilt = "".join(f"{dot}{key}" if key else f"[{idx}]" for dot, key, idx in tokens)
    if not tokens or rebuilt != path or path.startswith("."):
        raise ScenarioError(f"{where}: path {path!r}: write keys with dots and [i] or [*], "
                            "e.g. input.torques[0] or robot.arms[*].masses[1]")
    return [key if key else ("*" if idx == "*" else int(idx)) for _, key, idx in tokens]


def _targets(doc: Any, parts: list[str | int], path: str, where: str) -> list[tuple[Any, Any]]:
    """The (container, key) pairs a path addresses (``[*]`` expands); refused with a close
    match where a key does not exist."""
    nodes: list[tuple[Any, Any]] = [(None, doc)]
    done: list[str] = []
    last: list[tuple[Any, Any]] = []
    for part in parts:
        nxt: list[tuple[Any, Any]] = []
        for _, node in nodes:
            if part == "*" or isinstance(part, int):
                if not isinstance(node, list):
                    raise ScenarioError(f"{where}: path {path!r}: "
                                        f"{'.'.join(done) or 'the document'} is not a list")
                idx = range(len(node)) if part == "*" else [int(part)]
                for i in idx:
                    if i >= len(node):
                        raise ScenarioError(f"{where}: path {path!r}: {'.'.join(done)} has "
                                            f"{len(node)} entries, no [{i}]")
                    nxt.append((node, i))
            else:
                if not isinstance(node, dict) or part not in node:
                    keys = sorted(node) if isinstance(node, dict) else []
                    close = difflib.get_close_matches(str(part), keys, n=1)
                    hint = f" (did you mean '{close[0]}'?)" if close else ""
                    raise ScenarioError(f"{where}: path {path!r}: no key '{part}' in "
                                        f"{'.'.join(done) or 'the document'}{hint}")
                nxt.append((node, part))
        nodes = [(c, c[k]) for c, k in nxt]
        done.append(str(part))
        last = nxt
    return last


def load_sweep(path: str | Path, params: str | Path | None = None) -> Sweep:
    """Read and check a sweep file (every path is checked before any run starts);
    ``params``, a base parameter file given apart from it (``--params``), where the file
    names none."""
    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(read_input(path, "sweep file").decode("utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{src}: sweep file not found") from None
    except (ValueError, OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{src}: {exc}") from None
    if not isinstance(data.get("sweep"), dict):
        raise ScenarioError(f"{src}: needs a [sweep] table")
    unknown = set(data) - {"sweep"}
    if unknown:
        raise ScenarioError(f"{src}: unknown table(s) {sorted(unknown)}: a sweep file has "
                            "[sweep] and [[sweep.axis]]")
    table = data["sweep"]
    if params is not None:
        if "params" in table:
            raise ScenarioError(f"{src}: names sweep.params = {table['params']!r}, and "
                                f"--params {params} is given too: give one of the two")
        table = {**table, "params": str(Path(params).resolve())}
    return sweep_from_dict(table, base=path.parent, source=src)


def sweep_from_dict(table: Mapping[str, Any], *, base: str | Path = ".",
                    source: str = "<sweep>") -> Sweep:
    """A :class:`Sweep` from the ``[sweep]`` table of a sweep file (as parsed TOML).

    In Python, ``scenario`` may also be a :class:`~closedchain.Scenario` and ``params``
    a :class:`~closedchain.RobotParameters` or a dict in the parameter-file layout; file
    names are relative to ``base``.
    """
    from closedchain.params import (
        RobotParameters,
        default_inertias,
        default_parameters,
        load_parameters,
        parameters_from_dict,
        parameters_to_dict,
    )
    from closedchain.simulation.scenario import Scenario, get_scenario, scenario_file_dict

    src, base = source, Path(base)
    if not isinstance(table, Mapping):
        raise ScenarioError(f"{src}: a sweep is a table of {', '.join(SWEEP_KEYS)}")
    unknown = set(table) - set(SWEEP_KEYS)
    if unknown:
        close = difflib.get_close_matches(str(sorted(unknown)[0]), SWEEP_KEYS, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ScenarioError(f"{src}: unknown key(s) in [sweep]: {sorted(unknown)}{hint}")
    scenario: Scenario
    given = table.get("scenario")
    if isinstance(given, Scenario):
        scenario = given
    elif isinstance(given, str):
        scen_path = base / given
        try:
            scenario = get_scenario(str(scen_path) if scen_path.suffix == ".toml" else given)
        except ClosedChainError as exc:
            raise ScenarioError(f"{src}: sweep.scenario: {exc}") from None
    else:
        raise ScenarioError(f"{src}: sweep.scenario: a built-in name or a scenario file")
    params: RobotParameters
    given_p = table.get("params")
    if given_p is None:
        params = default_parameters()
    elif isinstance(given_p, RobotParameters):
        params = given_p
    elif isinstance(given_p, Mapping):
        params = parameters_from_dict(given_p, source=f"{src}: sweep.params")
    elif isinstance(given_p, str | Path):
        try:
            params = load_parameters(base / str(given_p))
        except ClosedChainError as exc:
            raise ScenarioError(f"{src}: sweep.params: {exc}") from None
    else:
        raise ScenarioError(f"{src}: sweep.params: a parameter file")
    pdoc = parameters_to_dict(params)
    for arm, gv in zip(pdoc["robot"]["arms"], params.arms, strict=True):
        if tuple(gv.inertias or ()) == default_inertias(gv.masses, gv.lengths):
            arm.pop("inertias")  # default inertias follow swept masses and lengths
    mode = table.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise ScenarioError(f"{src}: sweep.mode {mode!r}: grid or random")
    axes = tuple(_axis(ax, f"{src}: sweep.axis[{i + 1}]")
                 for i, ax in enumerate(table.get("axis", [])))
    if not axes:
        raise ScenarioError(f"{src}: give at least one [[sweep.axis]]")
    paths = [a.path for a in axes]
    if len(set(paths)) != len(paths):
        raise ScenarioError(f"{src}: an axis path appears twice: "
                            f"{sorted({p for p in paths if paths.count(p) > 1})}")
    for key in ("samples", "seed"):
        if not isinstance(table.get(key, 0), int) or isinstance(table.get(key, 0), bool):
            raise ScenarioError(f"{src}: sweep.{key}: a whole number")
    from closedchain.study.worker import METRICS

    plot = table.get("plot", "max_abs_F")
    if plot not in METRICS:
        raise ScenarioError(f"{src}: sweep.plot {plot!r}: one of {', '.join(METRICS)}")
    sdoc = scenario_file_dict(scenario)
    ctrl = sdoc.get("controller")
    filled = []
    if isinstance(ctrl, dict):  # the poles the run uses, so that they can be swept there
        for key in ("tracking_poles", "coupling_poles"):
            if key not in ctrl:
                ctrl[key] = list(pdoc["controller"][key])
                filled.append(key)
    sweep = Sweep(sdoc, pdoc, axes, mode, int(table.get("samples", 0)),
                  int(table.get("seed", 0)), src, plot, tuple(filled),
                  builtin=scenario.source is None)
    if mode == "random" and sweep.samples <= 0:
        raise ScenarioError(f"{src}: sweep.samples: a positive number of runs for "
                            "mode = \"random\"")
    for ax in axes:  # every path exists, before any run
        doc, parts = _document(ax.path, sweep.params_doc, sweep.scenario_doc, src)
        _targets(doc, parts, ax.path, src)
    return sweep


def _axis(ax: Any, where: str) -> Axis:
    """One ``[[sweep.axis]]``: ``path`` and ``values = [...]`` or ``range = [lo, hi]``
    with ``n`` points (default 5, both ends included)."""
    if not isinstance(ax, Mapping) or not isinstance(ax.get("path"), str):
        raise ScenarioError(f"{where}: give path = \"...\" and values or range/n")
    unknown = set(ax) - {"path", "values", "range", "n"}
    if unknown:
        raise ScenarioError(f"{where}: unknown key(s) {sorted(unknown)}: path, values, "
                            "range, n")
    if "values" in ax:
        vals = ax["values"]
        if not isinstance(vals, list | tuple) or not vals or not all(
                isinstance(v, int | float | str) for v in vals):
            raise ScenarioError(f"{where}.values: a non-empty list of numbers (or strings)")
        vals = [float(v) if isinstance(v, float) else v for v in vals]
    elif "range" in ax:
        rng, n = ax["range"], ax.get("n", 5)
        if (not isinstance(rng, list | tuple) or len(rng) != 2
                or not all(isinstance(v, int | float) and not isinstance(v, bool)
                           for v in rng) or not all(np.isfinite(rng))):
            raise ScenarioError(f"{where}.range: [lo, hi], two finite numbers")
        if not isinstance(n, int) or isinstance(n, bool) or n < 1:
            raise ScenarioError(f"{where}.n: a whole number of points, at least 1")
        vals = [float(v) for v in np.linspace(float(rng[0]), float(rng[1]), n)]
    else:
        raise ScenarioError(f"{where}: give values = [...] or range = [lo, hi], n = N")
    return Axis(ax["path"], tuple(vals))
