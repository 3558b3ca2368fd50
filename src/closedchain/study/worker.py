"""One run of a sweep, on a Dask worker: documents in, the row of ``runs.csv`` out."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import Any, cast

import numpy as np

METRICS = ("wall_time_s", "max_constraint_residual", "max_abs_tau", "max_abs_F",
           "max_tracking_error", "min_health")
"""The numbers of a row (issue 11): the integration's wall time, the run's peaks and
``min_health``, the smallest singularity measure along the run (in [0, 1]: 0 where the
coupling matrix or the TCP controller's decoupling matrix is singular)."""


MESSAGE_CHARS = 500
"""A row's message: the error's lines joined into one, at most this long."""


def one_line(message: str) -> str:
    """An error's text as one line of ``runs.csv`` (its lines joined)."""
    text = " ".join(ln.strip() for ln in str(message).splitlines() if ln.strip())
    return text if len(text) <= MESSAGE_CHARS else text[: MESSAGE_CHARS - 3] + "..."


def closedchain_version() -> str:
    """The closedchain a worker imports (checked before a sweep on a cluster)."""
    import closedchain

    return closedchain.__version__


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):  # not on a Dask worker
        return "local"


def _numbers(res: Any, summary: dict[str, Any]) -> dict[str, float | None]:
    """The row's numbers of a result (partial ones included): those of its summary,
    the peaks of the torques and joint forces, and the smallest health."""
    def peak(a: np.ndarray) -> float | None:
        return float(np.max(np.abs(a))) if a.size else None

    return {"wall_time_s": summary["wall_time_s"],
            "max_constraint_residual": summary["max_constraint_residual"],
            "max_abs_tau": peak(res.tau), "max_abs_F": peak(res.F),
            "max_tracking_error": summary["max_tracking_error"],
            "min_health": float(np.min(res.health)) if res.t.size else None}


def run_one(sdoc: Mapping[str, Any], pdoc: Mapping[str, Any], run: int,
            settings: Mapping[str, Any], keep: bool = False,
            builtin: bool = False) -> dict[str, Any]:
    """The documents to a scenario and parameters, one ``simulate`` with ``settings``
    (``method``, ``rtol``, ``atol``, ``dt``), and the row: ``status`` ``ok`` or ``error``
    with the first line of the message; ``wall_time_s`` the integration's, as in
    summary.json (the whole run's where it failed before integrating).  The row
    carries ``summary`` (summary.json) and, with ``keep``, ``trajectory`` (column names
    and samples; a stopped run's partial samples too) for the client to write.
    ``builtin``: the scenario is a built-in one (its rules, e.g. torques cycled to the
    number of arms, apply as in a single ``simulate``)."""
    import closedchain as cc
    from closedchain.errors import ClosedChainError, SimulationError
    from closedchain.params import parameters_from_dict
    from closedchain.simulation.results import SimulationResult
    from closedchain.simulation.scenario import scenario_from_dict

    row: dict[str, Any] = {"run": run, "worker": _worker_name(), "status": "ok",
                           "message": ""}
    t0 = time.perf_counter()
    res: SimulationResult | None = None
    try:
        params = parameters_from_dict(pdoc, source=f"run {run}")
        sc = scenario_from_dict(sdoc, source=f"run {run}")
        if builtin:
            sc = dataclasses.replace(sc, source=None)
        res = cast(SimulationResult, cc.simulate(sc, params, **dict(settings)))
        if res.error:
            row.update(status="error", message=one_line(res.error))
    except SimulationError as exc:
        row.update(status="error", message=one_line(str(exc)))
        res = exc.partial if isinstance(exc.partial, SimulationResult) else None
    except (ClosedChainError, ArithmeticError, np.linalg.LinAlgError) as exc:
        row.update(status="error", message=one_line(str(exc)))
    except Exception as exc:  # noqa: BLE001 - one run's failure of any kind is its row's
        row.update(status="error", message=one_line(f"{type(exc).__name__}: {exc}"))
    row["wall_time_s"] = time.perf_counter() - t0  # the integration's own where it ran
    if res is not None:
        summary = res.summary()
        row.update({k: v for k, v in _numbers(res, summary).items() if v is not None})
        row["summary"] = summary
        if keep:
            row["trajectory"] = res.columns()
    return row


def run_chunk(items: list[tuple[int, Mapping[str, Any], Mapping[str, Any]]],
              settings: Mapping[str, Any], keep: bool = False,
              builtin: bool = False) -> dict[str, Any]:
    """Several runs in one task (``(run, scenario document, parameter document)`` each):
    ``rows``, one per run as :func:`run_one` gives it, and ``seconds``, the chunk's time
    on the worker.  Dask's cost per task (a few ms) is then shared by the chunk, while
    each run keeps its own row and failure."""
    t0 = time.perf_counter()
    rows = [run_one(sdoc, pdoc, run, settings, keep, builtin) for run, sdoc, pdoc in items]
    return {"rows": rows, "seconds": time.perf_counter() - t0}
