"""The result of a simulation: arrays, the CSV/JSON output contract, plots.

``trajectory.csv`` and ``summary.json`` follow robot.md's output contract;
both are written atomically.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from closedchain.params import RobotParameters
    from closedchain.simulation.scenario import Scenario


@dataclass(frozen=True, eq=False)
class SimulationResult:
    """A simulation run: samples, settings and statistics.

    Attributes (arrays have one row per output sample)
    ----------
    t : (N,) time in s
    q, dq : (N, 2n) joint angles (rad) and rates (rad/s)
    tau : (N, n) drive torques (N m)
    F : (N, 2(n-1)) joint forces F_1 ... F_(n-1) (N), the fictitious inputs x2
    c : (N, 2(n-1)) constraint residuals (m)
    tips : (N, n, 2) arm tips (m); ``tcp`` is arm 1's tip
    energy : (N,) kinetic energy (J)
    reference : (N, 2) or None, desired TCP position
    y3 : (N,) or None, commanded prestress output (N m)
    """

    params: RobotParameters
    scenario: Scenario
    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    settings: dict[str, Any]
    stats: dict[str, Any]
    consistent_start: bool
    torque_free: bool
    meta: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    n_extra: int = 0

    trajectory: Any = field(default=None, repr=False)

    @classmethod
    def from_trajectory(cls, traj: Any, *, params: Any, scenario: Any, n_extra: int,
                        torque_free: bool, meta: dict[str, Any]) -> SimulationResult:
        """The robot's view of a run of its mechanism (robot.md's columns and keys).

        The arrays other than ``t, q, dq`` are the trajectory's, computed in bulk when
        first read.
        """
        return cls(
            params=params, scenario=scenario, t=traj.t, q=traj.q, dq=traj.u,
            settings=traj.settings, stats=traj.stats,
            consistent_start=traj.consistent_start, torque_free=torque_free, meta=meta,
            error=traj.error, n_extra=n_extra, trajectory=traj,
        )

    # ------------------------------------------------------ bulk outputs (lazy)
    @property
    def tau(self) -> np.ndarray:
        """Drive torques (N m)."""
        return self.trajectory.inputs

    @property
    def F(self) -> np.ndarray:  # noqa: N802 - robot.md's name
        """Joint forces F_1 ... F_(n-1) (N), the fictitious inputs x2."""
        return self.trajectory.constraint_forces

    @property
    def c(self) -> np.ndarray:
        """Constraint residuals (m)."""
        return self.trajectory.residuals

    @property
    def tips(self) -> np.ndarray:
        """Arm tips (N, n, 2) in m."""
        return self.trajectory.declared["tips"].reshape(-1, self.params.n_arms, 2)

    @property
    def energy(self) -> np.ndarray:
        """Kinetic energy (J)."""
        return self.trajectory.declared["kinetic_energy"][:, 0]

    @property
    def health(self) -> np.ndarray:
        return self.trajectory.health

    @property
    def reference(self) -> np.ndarray | None:
        """Desired TCP position (N, 2), or None."""
        refs = self.trajectory.references
        return None if refs is None else refs[:, :2]

    @property
    def y3(self) -> np.ndarray | None:
        """Commanded prestress output (N m), or None (the policy's value where one runs)."""
        driven = self.trajectory.samples.driven
        if "prestress" in driven:
            return driven["prestress"][:, 0]
        refs = self.trajectory.references
        return None if (refs is None or not self.n_extra) else refs[:, 2]

    # ---------------------------------------------------------------- views
    @property
    def n_arms(self) -> int:
        return self.params.n_arms

    # the general names of mechanism.md (the robot's arrays under them)
    @property
    def u(self) -> np.ndarray:
        """Speeds (the joint rates ``dq``)."""
        return self.dq

    @property
    def inputs(self) -> np.ndarray:
        """True inputs (the drive torques ``tau``)."""
        return self.tau

    @property
    def constraint_forces(self) -> np.ndarray:
        """Constraint forces (the joint forces ``F``)."""
        return self.F

    @property
    def residuals(self) -> np.ndarray:
        """Constraint residuals ``c``."""
        return self.c

    @property
    def x(self) -> np.ndarray:
        """The state ``x1 = [q, dq]`` per sample."""
        return np.hstack([self.q, self.dq])

    @property
    def tcp(self) -> np.ndarray:
        """Arm 1's tip, the controlled TCP position (N, 2) (computed alone: the other tips
        only when asked for)."""
        d = self.trajectory.declared
        if "x_tcp" in d and "y_tcp" in d:
            return np.hstack([d["x_tcp"], d["y_tcp"]])
        return self.tips[:, 0, :]

    @property
    def tracking_error(self) -> np.ndarray | None:
        """``tcp - reference`` (N, 2), or None without a reference."""
        return None if self.reference is None else self.tcp - self.reference

    @property
    def max_constraint_residual(self) -> float:
        """Largest |c| after the first 0.5 s (the whole run for a consistent start)."""
        if self.t.size == 0:
            return math.nan
        mask = np.ones_like(self.t, bool) if self.consistent_start else self.t >= 0.5
        if not mask.any():
            return math.nan
        return float(np.max(np.abs(self.c[mask])))

    @property
    def energy_drift_rel(self) -> float | None:
        """(max T - min T) / T(0) where no torque acts, else None."""
        if not self.torque_free or self.energy.size == 0 or self.energy[0] <= 0:
            return None
        return float((self.energy.max() - self.energy.min()) / self.energy[0])

    def columns(self) -> tuple[list[str], np.ndarray]:
        """The CSV columns of robot.md's output contract and their values."""
        n = self.n_arms
        qn = [f"q{i}{j}" for i in range(1, n + 1) for j in (1, 2)]
        names = ["t", *qn, *("d" + s for s in qn), *(f"tau{i}" for i in range(1, n + 1)),
                 *(f"F{i}{a}" for i in range(1, n) for a in "xy"), "x_tcp", "y_tcp",
                 *(f"c{k}" for k in range(1, 2 * n - 1))]
        data = [self.t[:, None], self.q, self.dq, self.tau, self.F, self.tcp, self.c]
        if self.reference is not None:
            names += ["x_ref", "y_ref"]
            data.append(self.reference)
        if self.y3 is not None:
            names += ["y3_ref"]
            data.append(self.y3[:, None])
        names += ["kinetic_energy"]
        data.append(self.energy[:, None])
        return names, np.hstack(data)

    def to_dict(self) -> dict[str, np.ndarray]:
        """Column name -> array."""
        names, data = self.columns()
        return {nm: data[:, i] for i, nm in enumerate(names)}

    def summary(self) -> dict[str, Any]:
        """The summary.json content (robot.md's keys first)."""
        return {
            "wall_time_s": self.stats.get("wall_time_s"),
            "build_time_s": self.stats.get("build_time_s"),
            "n_rhs_evaluations": self.stats.get("n_rhs_evaluations"),
            "max_constraint_residual": _finite_or_none(self.max_constraint_residual),
            "energy_drift_rel": self.energy_drift_rel,
            "status": self.settings.get("status") or ("failed" if self.error else "ok"),
            "error": self.error,
            "version": self.meta.get("version"),
            "scenario": self.meta.get("scenario"),
            # the scenario in the scenario-file layout (what a sweep's paths address)
            "scenario_file": self.meta.get("scenario_file"),
            "parameters": self.meta.get("parameters"),
            "solver": {k: self.settings.get(k) for k in ("method", "rtol", "atol", "dt")},
            "settings": self.settings,
            "statistics": self.stats,
            "n_samples": int(self.t.size),
            "t_end": float(self.t[-1]) if self.t.size else None,
            "consistent_start": self.consistent_start,
            "initial_residual": self.meta.get("initial_residual"),
            "start_tcp_target": self.meta.get("start_tcp_target"),
            "prestress_policy": self.meta.get("prestress_policy"),
            "max_tracking_error": (None if self.tracking_error is None or not self.t.size
                                   else float(np.max(np.linalg.norm(self.tracking_error,
                                                                    axis=1)))),
        }

    def save(self, out_dir: str | Path, format: str = "csv") -> dict[str, Path]:  # noqa: A002
        """Write ``trajectory.csv`` (or ``.npz``) and ``summary.json`` into ``out_dir``, as
        a pair (see :func:`save_run`)."""
        names, data = self.columns()
        return save_run(out_dir, names, data, self.summary(), format)

    def plot(self, out_dir: str | Path | None = None, **kw: Any) -> dict[str, Any]:
        """The paper's figures (see :mod:`closedchain.plotting`)."""
        from closedchain.plotting import plot_all

        return plot_all(self, out_dir, **kw)


#: the trajectory file formats: CSV (the contract) and numpy's npz (big runs: binary,
#: one named float64 array per column, about 20 times faster to write)
FORMATS = ("csv", "npz")


def save_run(out_dir: str | Path, names: list[str], data: np.ndarray,
             summary: dict[str, Any], fmt: str = "csv") -> dict[str, Path]:
    """``trajectory.csv`` (a header row, then one row per sample, every float exact; or
    ``trajectory.npz`` with ``fmt="npz"``) and ``summary.json`` in ``out_dir``, written
    as a pair.

    Both are written in full to temporary files beside their places first; only then
    are they moved in, the trajectory first and the summary last (each move atomic).
    A failure at any point leaves the previous pair as it was and removes the temporary
    files.
    """
    if fmt not in FORMATS:
        raise ValueError(f"format={fmt!r}: choose one of {', '.join(FORMATS)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"trajectory": out / f"trajectory.{fmt}", "summary": out / "summary.json"}
    temps: list[Path] = []
    try:
        if fmt == "csv":
            temps.append(_write_temp(paths["trajectory"],
                                     lambda fh: _write_csv(fh, names, data)))
        else:
            # numpy's stub types **kwds so that they may collide with allow_pickle: bool
            temps.append(_write_temp(paths["trajectory"], lambda fh: np.savez(
                fh, **{nm: np.ascontiguousarray(data[:, i])  # type: ignore[arg-type]
                       for i, nm in enumerate(names)}),
                binary=True))
        text = json.dumps(summary, indent=2) + "\n"
        temps.append(_write_temp(paths["summary"], lambda fh: fh.write(text)))
        _move_pair(temps[0], paths["trajectory"], temps[1], paths["summary"])
    finally:
        for tmp in temps:
            if tmp.exists():
                tmp.unlink()
    return paths


def _move_pair(traj_tmp: Path, traj: Path, summ_tmp: Path, summ: Path) -> None:
    """Move both files in; where the second move fails, the previous trajectory is put
    back (it was kept aside), so the old pair stays as it was."""
    backup = None
    if traj.exists():
        backup = traj.with_name(f".{traj.name}.{os.getpid()}.previous")
        os.replace(traj, backup)
    try:
        os.replace(traj_tmp, traj)
        os.replace(summ_tmp, summ)
    except BaseException:
        if backup is not None:
            os.replace(backup, traj)
        elif traj.exists():
            traj.unlink()
        raise
    if backup is not None:
        backup.unlink()


def _write_csv(fh: Any, names: list[str], data: np.ndarray) -> None:
    """The header, then the rows in chunks (``repr`` of every float: the shortest text
    that reads back to the same double)."""
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(names)
    fh.write(buf.getvalue())
    for a in range(0, data.shape[0], 20_000):
        rows = data[a:a + 20_000].tolist()
        fh.write("\n".join([",".join(map(repr, row)) for row in rows]))
        fh.write("\n")


def _write_temp(path: Path, write: Any, binary: bool = False) -> Path:
    """``write(file)`` into a new temporary file beside ``path`` (flushed to disk)."""
    from closedchain.cache import write_temp

    return write_temp(path, write, binary=binary, sync=True)


def _finite_or_none(v: float) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)
