"""Studies over many runs (issue 11): ``closedchain sweep SWEEP.toml`` and
:func:`closedchain.sweep` — the runs of a grid or random sample over keys of the
parameter and scenario files, on a Dask cluster, into ``runs.csv``.

- :mod:`closedchain.study.plan`: the sweep file, its paths and the runs;
- :mod:`closedchain.study.worker`: one run on a worker, to its row;
- :mod:`closedchain.study.execute`: the runs on Dask, interruption, resumption;
- :mod:`closedchain.study.tables`: ``runs.csv``, ``runs.parquet``, ``sweep.json``;
- :mod:`closedchain.study.figure`: ``sweep.png``.
"""

from closedchain.study.execute import InterruptedSweep, SweepResult, run_sweep, sweep
from closedchain.study.plan import Axis, Sweep, load_sweep, sweep_from_dict

__all__ = ["Axis", "InterruptedSweep", "Sweep", "SweepResult", "load_sweep", "run_sweep",
           "sweep", "sweep_from_dict"]
