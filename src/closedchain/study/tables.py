"""The tables of a sweep: ``runs.csv`` (and its Parquet copy ``runs.parquet``),
``sweep.json``, and the rows an earlier sweep into the same folder already has."""

from __future__ import annotations

import csv
import io
import json
import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from closedchain.cache import write_atomic
from closedchain.errors import ScenarioError
from closedchain.study.plan import Sweep, Value
from closedchain.study.worker import METRICS

Rows = Mapping[int, Mapping[str, Any]]


def columns(sweep: Sweep) -> list[str]:
    """The header of ``runs.csv``: ``run``, one column per axis (named by its path),
    ``status``, ``message``, ``worker``, then the numbers."""
    return ["run", *(a.path for a in sweep.axes), "status", "message", "worker", *METRICS]


def cell(value: Value | None) -> str:
    """A value as ``runs.csv`` writes it: floats exactly (``repr``), none as empty."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_csv(path: Path, sweep: Sweep, plan: Sequence[Mapping[str, Value]],
              rows: Rows) -> None:
    """``runs.csv``, one row per finished run in run order (written atomically)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns(sweep))
    for i in sorted(rows):
        r = rows[i]
        w.writerow([i, *(cell(plan[i][a.path]) for a in sweep.axes), r["status"],
                    r.get("message", ""), r.get("worker", ""),
                    *(cell(None if r.get(k) is None else float(r[k])) for k in METRICS)])
    write_atomic(path, buf.getvalue())


def write_parquet(path: Path, sweep: Sweep, plan: Sequence[Mapping[str, Value]],
                  rows: Rows) -> None:
    """``runs.parquet``: the same table with types (numbers as float64, none as null)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    order = sorted(rows)
    data: dict[str, Any] = {"run": pa.array(order, pa.int64())}
    for a in sweep.axes:
        data[a.path] = pa.array([plan[i][a.path] for i in order])
    for key in ("status", "message", "worker"):
        data[key] = pa.array([str(rows[i].get(key, "")) for i in order], pa.string())
    for key in METRICS:
        data[key] = pa.array([None if rows[i].get(key) is None else float(rows[i][key])
                              for i in order], pa.float64())
    sink = pa.BufferOutputStream()
    pq.write_table(pa.table(data), sink)
    write_atomic(path, sink.getvalue().to_pybytes())


def write_state(path: Path, plan: Sequence[Mapping[str, Value]], rows: Rows,
                fingerprint: str, interrupted: str | None = None) -> None:
    """``sweep.json``: how far the sweep is, and the fingerprint a rerun must match."""
    state = {"runs": len(plan), "done": len(rows),
             "ok": sum(1 for r in rows.values() if r["status"] == "ok"),
             "failed": sum(1 for r in rows.values() if r["status"] != "ok"),
             "interrupted": interrupted, "fingerprint": fingerprint}
    write_atomic(path, json.dumps(state, indent=2) + "\n")


def earlier_rows(out: Path, sweep: Sweep, plan: Sequence[Mapping[str, Value]],
                 fingerprint: str, trajectory: str | None = None
                 ) -> tuple[dict[int, dict[str, Any]], dict[int, int]]:
    """The ``ok`` rows of an earlier sweep into ``out``, by this plan's run numbers, and
    the renumbering ``{earlier run: run}`` they need: a row is reused where its axis
    values are those of a planned run (the grid may have grown or been reordered since:
    :func:`renumber_runs` moves the folders ``runs/<run>``); failed runs run again.
    With ``trajectory`` (a format), a row is reused only where its run kept the
    trajectory in it.  A folder holding another sweep's results (other documents, axis
    paths or integrator settings), or a renumbering cut short, is refused rather than
    overwritten."""
    runs_csv, state = out / "runs.csv", out / "sweep.json"
    if not runs_csv.exists():
        return {}, {}
    left = sorted(p.name for p in (out / "runs").glob(".renumber-*"))
    if left:
        raise ScenarioError(f"--out {out}: an earlier sweep was stopped while it renumbered "
                            f"runs/ ({', '.join(left[:3])} left): give another --out or "
                            "remove that folder")
    try:
        earlier = json.loads(state.read_text()).get("fingerprint")
    except (OSError, ValueError, AttributeError):
        earlier = None
    if earlier != fingerprint:
        raise ScenarioError(f"--out {out}: holds the results of another sweep (other "
                            "documents, axes or integrator settings); give another --out "
                            "or remove that folder")
    old: dict[tuple[str, ...], list[tuple[int, dict[str, Any]]]] = {}
    with runs_csv.open(newline="") as fh:
        for rec in csv.DictReader(fh):
            try:
                j = int(rec["run"])
            except (KeyError, TypeError, ValueError):
                continue
            if rec.get("status") != "ok":
                continue
            if trajectory and not (out / "runs" / str(j) / f"trajectory.{trajectory}").exists():
                continue  # kept no trajectory (another format): run again
            row: dict[str, Any] = {"worker": rec.get("worker", ""), "status": "ok",
                                   "message": rec.get("message", ""), "resumed": True}
            for key in METRICS:
                val = rec.get(key) or ""
                row[key] = float(val) if val else None
            old.setdefault(tuple(rec.get(a.path) or "" for a in sweep.axes), []).append(
                (j, row))
    found: dict[int, dict[str, Any]] = {}
    moves: dict[int, int] = {}
    for i, values in enumerate(plan):
        cands = old.get(tuple(cell(values[a.path]) for a in sweep.axes))
        if not cands:
            continue
        pick = next((k for k, (j, _) in enumerate(cands) if j == i), 0)
        j, row = cands.pop(pick)
        found[i] = {"run": i, **row}
        if j != i:
            moves[j] = i
    return found, moves


def renumber_runs(runs: Path, moves: Mapping[int, int]) -> None:
    """``runs/<old>`` to ``runs/<new>`` for each move, in two passes (through hidden
    names), so that numbers taken by one another do not collide."""
    if not moves or not runs.is_dir():
        return
    for j in moves:
        if (runs / str(j)).is_dir():
            (runs / str(j)).rename(runs / f".renumber-{j}")
    for j, i in moves.items():
        src, dst = runs / f".renumber-{j}", runs / str(i)
        if dst.is_dir():  # a run not reused (the moved ones are away): made again
            shutil.rmtree(dst)
        if src.is_dir():
            src.rename(dst)
