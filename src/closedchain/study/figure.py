"""``sweep.png``: one number of the runs over the axes — a line for one axis, a heat
map for two, small multiples beyond (issue 11)."""

from __future__ import annotations

import io
import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from closedchain.cache import write_atomic
from closedchain.study.plan import Axis, Sweep, Value
from closedchain.study.tables import Rows, cell

UNITS = {"wall_time_s": "s", "max_constraint_residual": "m", "max_abs_tau": "N m",
         "max_abs_F": "N", "max_tracking_error": "m", "min_health": "1"}
"""SI units of the numbers of a row (robot.md's conventions)."""

MAX_PANELS = 12
"""Small multiples shown at most; beyond, the figure says how many it left out."""


def _numeric(axis: Axis) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in axis.values)


def _ticks(ax: Any, which: str, axis: Axis) -> None:
    """Heat-map cells at 0 … n-1 (any spacing, any type), labelled with the values."""
    n = len(axis.values)
    step = max(1, math.ceil(n / 8))
    idx = list(range(0, n, step))
    getattr(ax, f"set_{which}ticks")(idx, [cell(axis.values[i]) for i in idx])


def _label(metric: str) -> str:
    return f"{metric} ({UNITS[metric]})" if metric in UNITS else metric


def _heat(fig: Any, ax: Any, a: Axis, b: Axis, z: np.ndarray, vmin: float, vmax: float,
          metric: str, title: str | None = None) -> None:
    mesh = ax.pcolormesh(np.arange(len(a.values)), np.arange(len(b.values)), z,
                         shading="nearest", vmin=vmin, vmax=vmax)
    _ticks(ax, "x", a)
    _ticks(ax, "y", b)
    ax.set_xlabel(a.path, fontsize=8)
    ax.set_ylabel(b.path, fontsize=8)
    if title:
        ax.set_title(title, fontsize=8)
    fig.colorbar(mesh, ax=ax, label=_label(metric))


def sweep_figure(path: Path, sweep: Sweep, plan: Sequence[Mapping[str, Value]], rows: Rows,
                 metric: str = "max_abs_F") -> Path:
    """Write ``sweep.png``: ``metric`` of the ``ok`` runs (failed runs are gaps).

    - one axis: ``metric`` against its values;
    - two axes of a grid: a heat map;
    - more axes of a grid: heat maps of the first two, one per combination of the
      others (at most ``MAX_PANELS``);
    - a random sweep: ``metric`` against each axis, a panel per axis.
    """
    from closedchain.plotting import _plt

    val = {i: (r.get(metric) if r.get("status") == "ok" else None) for i, r in rows.items()}
    ok = [v for v in val.values() if v is not None]
    lo, hi = (min(ok), max(ok)) if ok else (0.0, 1.0)
    axes, plt = sweep.axes, _plt()
    note = f"{metric} over the sweep ({len(ok)} of {len(plan)} runs ok)"
    if len(axes) == 2 and sweep.mode == "grid":
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        _heat(fig, ax, axes[0], axes[1], _grid(axes[0], axes[1], plan, val, {}), lo, hi,
              metric)
        fig.suptitle(note, fontsize=10)
    elif len(axes) > 2 and sweep.mode == "grid":
        rest = axes[2:]
        combos = list(itertools.product(*(a.values for a in rest)))
        shown = combos[:MAX_PANELS]
        ncol = min(4, len(shown))
        nrow = math.ceil(len(shown) / ncol)
        fig, grid = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
        for k, combo in enumerate(shown):
            fixed = dict(zip((a.path for a in rest), combo, strict=True))
            title = ", ".join(f"{p} = {cell(v)}" for p, v in fixed.items())
            _heat(fig, grid.flat[k], axes[0], axes[1],
                  _grid(axes[0], axes[1], plan, val, fixed), lo, hi, metric, title)
        for k in range(len(shown), nrow * ncol):
            grid.flat[k].set_visible(False)
        left = len(combos) - len(shown)
        fig.suptitle(note + (f"; {left} panels not shown" if left else ""), fontsize=10)
        fig.tight_layout()
    else:
        ncol = min(3, len(axes))
        nrow = math.ceil(len(axes) / ncol)
        fig, grid = plt.subplots(nrow, ncol, figsize=(4.5 * ncol, 3.5 * nrow), squeeze=False)
        for k, a in enumerate(axes):
            ax = grid.flat[k]
            pts = sorted(((plan[i][a.path], v) for i, v in val.items() if v is not None),
                         key=lambda p: a.values.index(p[0]))
            xs = ([float(x) for x, _ in pts] if _numeric(a)
                  else [a.values.index(x) for x, _ in pts])
            ax.plot(xs, [y for _, y in pts], "o-" if sweep.mode == "grid" else "o", ms=4)
            if not _numeric(a):
                _ticks(ax, "x", a)
            ax.set_xlabel(a.path, fontsize=8)
            ax.set_ylabel(_label(metric), fontsize=8)
        for k in range(len(axes), nrow * ncol):
            grid.flat[k].set_visible(False)
        fig.suptitle(note, fontsize=10)
        fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    write_atomic(path, buf.getvalue())
    return path


def _grid(a: Axis, b: Axis, plan: Sequence[Mapping[str, Value]],
          val: Mapping[int, float | None], fixed: Mapping[str, Value]) -> np.ndarray:
    """``metric`` on the (b, a) grid of the runs whose other axes take ``fixed``."""
    z = np.full((len(b.values), len(a.values)), np.nan)
    for i, v in val.items():
        if v is not None and all(plan[i][p] == x for p, x in fixed.items()):
            z[b.values.index(plan[i][b.path]), a.values.index(plan[i][a.path])] = v
    return z
