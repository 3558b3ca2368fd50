"""Studies over many runs: ``closedchain sweep SWEEP.toml`` on Dask (issue 11).

A sweep file names a scenario (built in or a file), optionally a base parameter file,
and axes; each axis sets one key of the parameter file (``robot.…``) or of the scenario
file (``scenario.…``, ``start.…``, ``input.…``, ``controller.…``) exactly as their TOML
layouts name it, ``[i]`` the i-th element or table, ``[*]`` all of them::

    [sweep]
    scenario = "torque"
    # params = "robot.toml"        # relative to this file
    # mode = "grid"                # or "random" with samples = N and seed = S
    [[sweep.axis]]
    path = "input.torques[0]"
    values = [0.2, 0.4]            # or: range = [lo, hi], n = 5
    [[sweep.axis]]
    path = "robot.tcp_mass"
    values = [0.5, 0.8]

Every run is one ``simulate`` of the documents with the axis values put in, on a Dask
cluster (a local one of processes by default, or ``--scheduler ADDRESS``).  A run that
fails fills its row with the message; the others go on.  ``runs.csv`` has one row per
run; a rerun into the same folder skips the runs already done.
"""

from __future__ import annotations

import csv
import difflib
import io
import itertools
import json
import math
import re
import time
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from closedchain.cache import read_input, write_atomic
from closedchain.errors import ScenarioError

if TYPE_CHECKING:
    from closedchain.simulation.results import SimulationResult

METRICS = ("wall_time_s", "max_constraint_residual", "max_abs_tau", "max_abs_F",
           "max_tracking_error")


@dataclass(frozen=True)
class Axis:
    path: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep file: the documents to vary and the axes."""

    scenario_doc: dict[str, Any] = field(hash=False)
    params_doc: dict[str, Any] = field(hash=False)
    axes: tuple[Axis, ...]
    mode: str = "grid"
    samples: int = 0
    seed: int = 0
    source: str = "<sweep>"

    def runs(self) -> list[dict[str, float]]:
        """The axis values of every run, in order."""
        if self.mode == "grid":
            return [dict(zip((a.path for a in self.axes), combo, strict=True))
                    for combo in itertools.product(*(a.values for a in self.axes))]
        rng = np.random.default_rng(self.seed)  # random: each axis draws one of its values
        return [{a.path: float(rng.choice(a.values)) for a in self.axes}
                for _ in range(self.samples)]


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


def _apply(sweep: Sweep, values: dict[str, float]) -> tuple[dict[str, Any], dict[str, Any]]:
    import copy

    sdoc, pdoc = copy.deepcopy(sweep.scenario_doc), copy.deepcopy(sweep.params_doc)
    for path, value in values.items():
        doc = pdoc if path.startswith("robot.") else sdoc
        for container, key in _targets(doc, _parts(path, sweep.source), path, sweep.source):
            container[key] = value
    return sdoc, pdoc


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file (every path is checked before any run starts)."""
    from closedchain.params import default_parameters, load_parameters, parameters_to_dict
    from closedchain.simulation.scenario import get_scenario, scenario_file_dict

    path = Path(path)
    src = str(path)
    try:
        data = tomllib.loads(read_input(path, "sweep file").decode("utf-8"))
    except FileNotFoundError:
        raise ScenarioError(f"{src}: sweep file not found") from None
    except (ValueError, OSError, tomllib.TOMLDecodeError) as exc:
        raise ScenarioError(f"{src}: {exc}") from None
    sw = data.get("sweep")
    if not isinstance(sw, dict):
        raise ScenarioError(f"{src}: needs a [sweep] table")
    unknown = set(sw) - {"scenario", "params", "mode", "samples", "seed", "axis"}
    if unknown:
        raise ScenarioError(f"{src}: unknown key(s) in [sweep]: {sorted(unknown)}")
    name = sw.get("scenario")
    if not isinstance(name, str):
        raise ScenarioError(f"{src}: sweep.scenario: a built-in name or a scenario file")
    scen_path = path.parent / name
    scenario = get_scenario(str(scen_path) if scen_path.suffix == ".toml" else name)
    if "params" in sw:
        params = load_parameters(path.parent / str(sw["params"]))
    else:
        params = default_parameters()
    pdoc = parameters_to_dict(params)
    for arm, given in zip(pdoc["robot"]["arms"], params.arms, strict=True):
        defaults = tuple(m * ln * ln / 12.0 for m, ln in zip(given.masses, given.lengths,
                                                             strict=True))
        if tuple(given.inertias or ()) == defaults:  # default inertias follow the sweep
            arm.pop("inertias")
    mode = sw.get("mode", "grid")
    if mode not in ("grid", "random"):
        raise ScenarioError(f"{src}: sweep.mode {mode!r}: grid or random")
    axes = []
    for i, ax in enumerate(sw.get("axis", [])):
        where = f"{src}: sweep.axis[{i + 1}]"
        if not isinstance(ax, dict) or not isinstance(ax.get("path"), str):
            raise ScenarioError(f"{where}: give path = \"...\" and values or range/n")
        if "values" in ax:
            vals = ax["values"]
        elif "range" in ax:
            lo, hi = ax["range"]
            vals = list(np.linspace(float(lo), float(hi), int(ax.get("n", 5))))
        else:
            raise ScenarioError(f"{where}: give values = [...] or range = [lo, hi], n = N")
        if not isinstance(vals, list) or not vals or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            raise ScenarioError(f"{where}.values: a non-empty list of numbers")
        axes.append(Axis(ax["path"], tuple(float(v) for v in vals)))
    if not axes:
        raise ScenarioError(f"{src}: give at least one [[sweep.axis]]")
    sweep = Sweep(scenario_file_dict(scenario), pdoc, tuple(axes), mode,
                  int(sw.get("samples", 0)), int(sw.get("seed", 0)), src)
    if mode == "random" and sweep.samples <= 0:
        raise ScenarioError(f"{src}: sweep.samples: a positive number of runs for "
                            "mode = \"random\"")
    for ax in axes:  # every path exists, before any run
        doc = sweep.params_doc if ax.path.startswith("robot.") else sweep.scenario_doc
        _targets(doc, _parts(ax.path, src), ax.path, src)
    return sweep


def run_one(sdoc: dict[str, Any], pdoc: dict[str, Any], run: int, dt: float) -> dict[str, Any]:
    """One run on a worker: the documents to a scenario and parameters, ``simulate``, the
    row of ``runs.csv`` (errors become the row's message)."""
    import closedchain as cc
    from closedchain.errors import ClosedChainError
    from closedchain.params import parameters_from_dict
    from closedchain.simulation.scenario import scenario_from_dict

    worker = "local"
    try:
        from distributed import get_worker

        worker = get_worker().address
    except (ImportError, ValueError):
        pass
    row: dict[str, Any] = {"run": run, "worker": worker, "status": "ok", "message": ""}
    t0 = time.perf_counter()
    try:
        params = parameters_from_dict(pdoc, source=f"run {run}")
        sc = scenario_from_dict(sdoc, source=f"run {run}")
        res = cast("SimulationResult", cc.simulate(sc, params, dt=dt))
        row["summary"] = res.summary()
        row.update(wall_time_s=res.stats["wall_time_s"],
                   max_constraint_residual=res.max_constraint_residual,
                   max_abs_tau=float(np.max(np.abs(res.tau))),
                   max_abs_F=float(np.max(np.abs(res.F))),
                   max_tracking_error=(None if res.tracking_error is None else
                                       float(np.max(np.linalg.norm(res.tracking_error,
                                                                   axis=1)))))
    except (ClosedChainError, ArithmeticError, np.linalg.LinAlgError) as exc:
        row.update(status="error", message=str(exc).splitlines()[0][:300],
                   wall_time_s=time.perf_counter() - t0)
    except Exception as exc:  # noqa: BLE001 - one run's failure of any kind is its row's
        row.update(status="error", message=f"{type(exc).__name__}: {exc}".splitlines()[0]
                   [:300], wall_time_s=time.perf_counter() - t0)
    return row


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, dt: float = 1e-3,
              progress: bool = False) -> list[dict[str, Any]]:
    """All runs of ``sweep`` on Dask; ``runs.csv`` in ``out`` (runs done before skipped)."""
    from distributed import Client, LocalCluster, as_completed

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = sweep.runs()
    done = _done(out / "runs.csv", plan)
    rows: dict[int, dict[str, Any]] = dict(done)
    todo = [i for i in range(len(plan)) if i not in rows]
    cluster = None
    if scheduler is None:
        import os

        n = workers or os.cpu_count() or 1
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               host="127.0.0.1", dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="30s")
    try:
        futures = []
        for i in todo:
            sdoc, pdoc = _apply(sweep, plan[i])
            futures.append(client.submit(run_one, sdoc, pdoc, i, dt, pure=False))
        try:
            index = {fut.key: i for fut, i in zip(futures, todo, strict=True)}
            bar = None
            if progress and futures:
                from tqdm import tqdm

                bar = tqdm(total=len(futures), unit="run", leave=False, delay=1.0)
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except Exception as exc:  # noqa: BLE001 - a worker lost, a pickling error
                    row = {"run": index[fut.key], "worker": "", "status": "error",
                           "message": f"{type(exc).__name__}: {exc}"[:300]}
                summary = row.pop("summary", None)
                if summary is not None:
                    write_atomic(out / "runs" / str(row["run"]) / "summary.json",
                                 json.dumps(summary, indent=2, default=str) + "\n")
                rows[row["run"]] = row
                if bar is not None:
                    bar.update(1)
            if bar is not None:
                bar.close()
        except KeyboardInterrupt:
            for fut in futures:
                fut.cancel()
            raise
        finally:
            _write(out / "runs.csv", sweep, plan, rows)
            _figure(out / "sweep.png", sweep, plan, rows)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return [rows[i] for i in sorted(rows)]


def _done(path: Path, plan: Sequence[dict[str, float]]) -> dict[int, dict[str, Any]]:
    """The rows of an earlier sweep into this folder whose axis values match the plan."""
    if not path.exists():
        return {}
    out = {}
    with path.open() as fh:
        for rec in csv.DictReader(fh):
            try:
                i = int(rec["run"])
            except (KeyError, ValueError):
                continue
            if i < len(plan) and rec.get("status") == "ok" and all(
                    math.isclose(float(rec.get(k, "nan")), v, rel_tol=0, abs_tol=0)
                    for k, v in plan[i].items()):
                row: dict[str, Any] = {"run": i, "worker": rec.get("worker", ""),
                                       "status": "ok", "message": rec.get("message", "")}
                for key in METRICS:
                    val = rec.get(key, "")
                    row[key] = None if val in ("", "None") else float(val)
                row["resumed"] = True
                out[i] = row
    return out


def _write(path: Path, sweep: Sweep, plan: Sequence[dict[str, float]],
           rows: dict[int, dict[str, Any]]) -> None:
    names = ["run", *(a.path for a in sweep.axes), "status", "message", "worker", *METRICS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(names)
    for i in sorted(rows):
        r = rows[i]
        w.writerow([i, *(repr(plan[i][a.path]) for a in sweep.axes), r["status"],
                    r.get("message", ""), r.get("worker", ""),
                    *("" if r.get(k) is None else repr(float(r[k])) for k in METRICS)])
    write_atomic(path, buf.getvalue())
    summary = {"runs": len(plan), "done": len(rows),
               "ok": sum(1 for r in rows.values() if r["status"] == "ok"),
               "failed": sum(1 for r in rows.values() if r["status"] != "ok")}
    write_atomic(path.with_name("sweep.json"), json.dumps(summary, indent=2) + "\n")


def _figure(path: Path, sweep: Sweep, plan: Sequence[dict[str, float]],
            rows: dict[int, dict[str, Any]], metric: str = "max_abs_F") -> None:
    """``sweep.png``: ``metric`` over the axes (a line for one axis, a heat map for two,
    against the run number beyond)."""
    from closedchain.plotting import _plt

    plt = _plt()
    val = {i: (r.get(metric) if r.get("status") == "ok" else None) for i, r in rows.items()}
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    axes = sweep.axes
    if len(axes) == 1 or len(axes) > 2 or sweep.mode != "grid":
        xs = ([plan[i][axes[0].path] for i in sorted(val)] if len(axes) == 1
              else sorted(val))
        ys = [np.nan if val[i] is None else val[i] for i in sorted(val)]
        ax.plot(xs, ys, "o-")
        ax.set_xlabel(axes[0].path if len(axes) == 1 else "run")
        ax.set_ylabel(metric)
    else:
        a, b = axes
        z = np.full((len(b.values), len(a.values)), np.nan)
        for i, v in val.items():
            if v is not None:
                z[b.values.index(plan[i][b.path]), a.values.index(plan[i][a.path])] = v
        mesh = ax.pcolormesh(np.array(a.values), np.array(b.values), z, shading="nearest")
        fig.colorbar(mesh, ax=ax, label=metric)
        ax.set_xlabel(a.path)
        ax.set_ylabel(b.path)
    ax.set_title(f"{metric} over the sweep ({len(val)} runs)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    write_atomic(path, buf.getvalue())
