"""Running a sweep on Dask (issue 11): a local cluster of processes by default, or an
existing cluster through its scheduler's address; rows as they finish, a progress bar,
Ctrl-C (or SIGTERM) cancelling cleanly with the finished rows kept, resumption."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from closedchain.cache import out_folder, write_atomic
from closedchain.errors import Interrupted, ScenarioError
from closedchain.simulation.integrate import deferred_signals
from closedchain.simulation.settings import DEFAULT_DT, DEFAULT_METHOD
from closedchain.study.figure import sweep_figure
from closedchain.study.plan import Sweep, load_sweep, sweep_from_dict
from closedchain.study.tables import (
    earlier_rows,
    renumber_runs,
    write_csv,
    write_parquet,
    write_state,
)
from closedchain.study.worker import METRICS

SCHEDULER_TIMEOUT_S = 30.0
"""How long ``--scheduler ADDRESS`` is tried before the sweep gives up on it."""

TASK_S = 0.2
MAX_CHUNK = 64
"""Runs go to the workers in chunks of about ``TASK_S`` seconds of work, at most
``MAX_CHUNK`` runs (:class:`_Chunks`): one task per run costs Dask a few ms, several
times a short run itself; a Ctrl-C loses at most the chunks in flight."""

FLUSH_S = 2.0
"""``runs.csv`` is rewritten at most this often while runs finish (and at the end), so
that a killed sweep keeps nearly all it did; a table that takes long to write is
written less often (its writing at most 5 % of the time)."""


class InterruptedSweep(Interrupted):
    """SIGINT/SIGTERM stopped a sweep; the finished rows are written (``signal``)."""

    def __init__(self, signal: str, done: int, total: int, out: Path) -> None:
        super().__init__(signal)
        self.message = (f"sweep interrupted by {signal}: {done} of {total} runs done, kept "
                        f"in {out / 'runs.csv'}; the same command again goes on from there")

    def __str__(self) -> str:
        return self.message


@dataclass(frozen=True)
class SweepResult:
    """The rows of a sweep, in run order (``runs.csv`` as dicts), and where they are."""

    rows: tuple[dict[str, Any], ...]
    axes: tuple[str, ...]
    out: Path

    @property
    def ok(self) -> int:
        return sum(1 for r in self.rows if r["status"] == "ok")

    @property
    def failed(self) -> int:
        return len(self.rows) - self.ok

    @property
    def resumed(self) -> int:
        """Rows taken from an earlier sweep into the same folder."""
        return sum(1 for r in self.rows if r.get("resumed"))

    def column(self, name: str) -> np.ndarray:
        """One column over the runs: an axis path or a number (NaN where a run has
        none), e.g. ``result.column("max_abs_F")``."""
        known = {"run", "status", "message", "worker", *self.axes, *METRICS}
        if name not in known:
            raise KeyError(f"{name!r}: no such column (columns: {', '.join(sorted(known))})")
        return np.array([np.nan if r.get(name) is None else r[name] for r in self.rows])

    def summary_line(self) -> str:
        """``3 of 4 runs ok, 1 failed: see DIR/runs.csv`` (the CLI's last line)."""
        line = f"{self.ok} of {len(self.rows)} runs ok"
        if self.resumed:
            line += f" ({self.resumed} from an earlier sweep)"
        where = self.out / "runs.csv"
        return line + (f", {self.failed} failed: see {where}" if self.failed
                       else f"; wrote {where}")


@contextmanager
def _client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: on a new local cluster of ``workers`` single-threaded processes on
    127.0.0.1, or on the cluster at ``scheduler``."""
    from distributed import Client, LocalCluster

    if scheduler is None:
        n = workers or _cores()
        with _sigint_ignored():
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address="127.0.0.1:0",
                                   silence_logs=logging.ERROR)
        with cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout=f"{SCHEDULER_TIMEOUT_S}s")
    except (OSError, ValueError, TypeError) as exc:
        raise ScenarioError(f"--scheduler {scheduler}: no Dask scheduler reached there "
                            f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                            ) from None
    with client:
        _check_workers(client, scheduler)
        yield client


def _check_workers(client: Any, scheduler: str) -> None:
    """Every worker of the cluster imports this closedchain (the same version), or one
    clear error before any run."""
    import closedchain
    from closedchain.study.worker import closedchain_version

    try:
        versions = client.run(closedchain_version)
    except Exception as exc:  # noqa: BLE001 - whatever the worker could not do
        raise ScenarioError(f"--scheduler {scheduler}: a worker cannot run closedchain "
                            f"({type(exc).__name__}: {str(exc).splitlines()[0][:200]}); "
                            "install it where the workers run") from None
    if not versions:
        raise ScenarioError(f"--scheduler {scheduler}: the cluster has no workers")
    other = {w: v for w, v in versions.items() if v != closedchain.__version__}
    if other:
        w, v = next(iter(other.items()))
        raise ScenarioError(f"--scheduler {scheduler}: worker {w} runs closedchain {v}, "
                            f"this is {closedchain.__version__}; install the same version")


def _cores() -> int:
    """The cores this process may use (the affinity mask where the system has one)."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the local cluster starts its worker processes: they inherit
    the disposition (Python and asyncio leave an ignored SIGINT ignored), so a Ctrl-C at
    the terminal, which reaches the whole process group, is acted on by this process
    alone: it cancels the runs and closes the cluster.  (A Ctrl-C in these seconds of
    start-up is lost.)"""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, method: str = DEFAULT_METHOD,
              rtol: float | None = None, atol: float | None = None, dt: float = DEFAULT_DT,
              keep_trajectories: bool = False, file_format: str = "csv",
              progress: bool = False) -> SweepResult:
    """Every run of ``sweep`` on Dask; ``runs.csv``, ``runs.parquet``, ``sweep.json``,
    ``sweep.png`` and ``runs/<run>/summary.json`` (with ``trajectory.csv``/``.npz`` where
    ``keep_trajectories``) in ``out``.  Runs an earlier sweep into ``out`` finished are
    skipped.  On SIGINT/SIGTERM the runs not finished are cancelled, the finished ones
    written, and :class:`InterruptedSweep` (a ``KeyboardInterrupt``) raised."""
    from closedchain.simulation.results import FORMATS, save_run

    if file_format not in FORMATS:
        raise ScenarioError(f"format={file_format!r}: choose one of {', '.join(FORMATS)}")
    if workers is not None and workers < 1:
        raise ScenarioError(f"--workers {workers}: at least 1")
    if workers is not None and scheduler is not None:
        raise ScenarioError(f"--workers {workers} with --scheduler {scheduler}: the workers "
                            "are the cluster's; give one of the two")
    out = out_folder(out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"method": method, "rtol": rtol, "atol": atol, "dt": dt}
    fingerprint = sweep.fingerprint(settings)
    plan = sweep.runs()
    rows, moves = earlier_rows(out, sweep, plan, fingerprint,
                               trajectory=file_format if keep_trajectories else None)
    todo = [i for i in range(len(plan)) if i not in rows]
    interrupted: str | None = None
    last_flush, flush_every = time.monotonic(), FLUSH_S

    def record(row: dict[str, Any]) -> None:
        nonlocal last_flush, flush_every
        summary, traj = row.pop("summary", None), row.pop("trajectory", None)
        where = out / "runs" / str(row["run"])
        for stale in where.glob("trajectory.*"):  # another run's, or another format's
            stale.unlink()
        if summary is None and (where / "summary.json").exists():
            (where / "summary.json").unlink()
        if traj is not None and summary is not None:
            save_run(where, traj[0], traj[1], summary, file_format)
        elif summary is not None:
            write_atomic(where / "summary.json", json.dumps(summary, indent=2) + "\n")
        rows[row["run"]] = row
        if time.monotonic() - last_flush > flush_every:
            t0 = time.monotonic()
            write_csv(out / "runs.csv", sweep, plan, rows)
            write_state(out / "sweep.json", plan, rows, fingerprint, "running")
            last_flush = time.monotonic()
            flush_every = max(FLUSH_S, 20 * (last_flush - t0))  # big tables: at most 5 %

    # the cluster first: one that cannot run the sweep is refused before anything is written
    with _client(scheduler, workers) if todo else nullcontext() as client:
        try:
            if moves:  # the folders and runs.csv renumbered together: a signal waits
                with deferred_signals() as signals:
                    renumber_runs(out / "runs", moves)
                    write_csv(out / "runs.csv", sweep, plan, rows)
                signals.check()
            if client is not None:
                _submit_and_collect(client, sweep, plan, todo, settings, keep_trajectories,
                                    record, progress)
        except KeyboardInterrupt as exc:  # the CLI's Interrupted, or Python's own Ctrl-C
            interrupted = getattr(exc, "signal", "SIGINT")
        finally:
            write_csv(out / "runs.csv", sweep, plan, rows)
            write_parquet(out / "runs.parquet", sweep, plan, rows)
            write_state(out / "sweep.json", plan, rows, fingerprint, interrupted)
            if rows:
                sweep_figure(out / "sweep.png", sweep, plan, rows, sweep.plot)
    if interrupted:
        raise InterruptedSweep(interrupted, len(rows), len(plan), out)
    result_rows = tuple({**{a.path: plan[i][a.path] for a in sweep.axes}, **rows[i]}
                        for i in sorted(rows))
    return SweepResult(result_rows, tuple(a.path for a in sweep.axes), out)


class _Chunks:
    """The runs still to submit, cut into chunks sized from the runs' measured time:
    single runs first (one per worker slot), then chunks of about ``TASK_S`` seconds of
    work, at most ``MAX_CHUNK`` runs, and small enough that every worker gets several."""

    def __init__(self, todo: list[int], slots: int) -> None:
        self.todo, self.slots, self.pos = todo, max(1, slots), 0
        self.run_s: float | None = None  # the mean time of one run on a worker
        self.warm: set[str] = set()  # workers whose first chunk (the model's build) is in

    def measured(self, seconds: float, runs: int, worker: str = "") -> None:
        """A chunk's time on ``worker``; a worker's first one, which builds its closed
        loop, does not count."""
        if worker not in self.warm:
            self.warm.add(worker)
            return
        per_run = seconds / max(1, runs)
        self.run_s = per_run if self.run_s is None else 0.7 * self.run_s + 0.3 * per_run

    def next(self) -> list[int]:
        left = len(self.todo) - self.pos
        if self.run_s is None or left <= 0:
            size = 1
        else:
            size = int(TASK_S / max(self.run_s, 1e-6))
            size = max(1, min(MAX_CHUNK, size, left // (self.slots * 2) or 1))
        runs = self.todo[self.pos: self.pos + size]
        self.pos += len(runs)
        return runs


def _submit_and_collect(client: Any, sweep: Sweep, plan: list[dict[str, Any]],
                        todo: list[int], settings: Mapping[str, Any], keep: bool,
                        record: Any, progress: bool) -> None:
    """Keep about two chunks per worker slot in flight and record each row as its chunk
    finishes (a chunk whose task itself failed, e.g. its worker lost, gives ``error``
    rows).  Only the chunks in flight are on the cluster: a sweep of any size submits
    its documents as it goes."""
    from distributed import as_completed

    from closedchain.study.worker import one_line, run_chunk

    slots = sum(client.nthreads().values()) or 1
    chunks = _Chunks(todo, slots)
    futures: dict[Any, list[int]] = {}

    def submit() -> Any:
        runs = chunks.next()
        if not runs:
            return None
        items = [(i, *sweep.documents(plan[i])) for i in runs]
        fut = client.submit(run_chunk, items, dict(settings), keep, sweep.builtin, pure=False,
                            key=f"closedchain-runs-{runs[0]}-{runs[-1]}-{time.time_ns()}")
        futures[fut] = runs
        return fut

    first = [f for f in (submit() for _ in range(slots)) if f is not None]
    pending = as_completed(first)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", leave=False, delay=1.0)
    try:
        for fut in pending:
            runs = futures.pop(fut)
            try:
                done = fut.result()
                chunks.measured(done["seconds"], len(runs),
                                str(done["rows"][0].get("worker", "")) if done["rows"] else "")
                rows = done["rows"]
            except Exception as exc:  # noqa: BLE001 - a worker lost, a pickling error
                msg = one_line(f"{type(exc).__name__}: {exc}")
                rows = [{"run": i, "worker": "", "status": "error", "message": msg}
                        for i in runs]
            for row in rows:
                record(row)
            if bar is not None:
                bar.update(len(rows))
            while len(futures) < 2 * slots:
                nxt = submit()
                if nxt is None:
                    break
                pending.add(nxt)
    except BaseException:
        client.cancel(list(futures), force=True)
        raise
    finally:
        if bar is not None:
            bar.close()


def describe(sweep: Sweep, out: str | Path, *, method: str = DEFAULT_METHOD,
             rtol: float | None = None, atol: float | None = None, dt: float = DEFAULT_DT,
             first: int = 10) -> str:
    """What :func:`run_sweep` would do, without running anything (``--dry-run``): the
    number of runs, the axes, how many ``out`` already has, and the first runs."""
    from closedchain.study.tables import cell

    plan = sweep.runs()
    out = Path(out)
    settings = {"method": method, "rtol": rtol, "atol": atol, "dt": dt}
    done, _ = earlier_rows(out, sweep, plan, sweep.fingerprint(settings))
    shape = (" x ".join(str(len(a.values)) for a in sweep.axes) if sweep.mode == "grid"
             else f"{sweep.samples} random draws (seed {sweep.seed})")
    lines = [f"{len(plan)} runs ({shape}) of scenario '{sweep.scenario_doc['scenario']['name']}'"
             f"; {len(done)} already in {out / 'runs.csv'}, {len(plan) - len(done)} to run"]
    for a in sweep.axes:
        vals = ", ".join(cell(v) for v in a.values[:8]) + (", ..." if len(a.values) > 8
                                                          else "")
        lines.append(f"  {a.path}: {len(a.values)} values ({vals})")
    lines.append("run  " + "  ".join(a.path for a in sweep.axes) + "  (first runs)")
    for i, values in enumerate(plan[:first]):
        mark = " (done)" if i in done else ""
        lines.append(f"{i:<4} " + "  ".join(cell(values[a.path]) for a in sweep.axes) + mark)
    return "\n".join(lines)


def sweep(spec: str | Path | Mapping[str, Any] | Sweep, out: str | Path = "out/sweep",
          **options: Any) -> SweepResult:
    """Run a sweep: ``spec`` a sweep file, its ``[sweep]`` table as a dict (``scenario``
    may then be a :class:`~closedchain.Scenario` and ``params`` a
    :class:`~closedchain.RobotParameters`), or a :class:`Sweep`.  ``options`` are
    :func:`run_sweep`'s (``workers``, ``scheduler``, ``method``, ``rtol``, ``atol``,
    ``dt``, ``keep_trajectories``, ``file_format``, ``progress``).

    Dask starts worker processes that import the caller's main module: call this from
    a script under ``if __name__ == "__main__":``, or from a notebook.
    """
    if isinstance(spec, Sweep):
        plan = spec
    elif isinstance(spec, Mapping):
        plan = sweep_from_dict(spec.get("sweep", spec), source="<sweep>")
    else:
        plan = load_sweep(spec)
    return run_sweep(plan, out, **options)
