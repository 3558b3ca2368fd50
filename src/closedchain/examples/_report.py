"""What every gallery module's ``main()`` does with its run: print it, write it."""

from __future__ import annotations

from typing import Any

import numpy as np


def report(traj: Any, out: str | None = None, extra: str = "") -> Any:
    """Print one line of the run's figures (and ``extra``); with ``out``, write
    ``trajectory.csv``, ``summary.json`` and the figures there."""
    s = traj.summary()
    line = (f"{traj.mechanism.name}: {s['n_samples']} samples to t = {s['t_end']:g} s, "
            f"{s['n_rhs_evaluations']} rhs evaluations, max |c| "
            f"{s['max_constraint_residual']:.2e}")
    if traj.tracking_error is not None and traj.t.size:
        line += f", final tracking error {np.max(np.abs(traj.tracking_error[-1])):.2e}"
    print(line + (f"\n  {extra}" if extra else ""))
    if out is not None:
        traj.save(out)
        traj.plot(out)
    return traj
