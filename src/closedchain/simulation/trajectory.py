"""The result of simulating any mechanism: labelled samples, statistics, files.

``trajectory.csv`` has the columns ``t``, the coordinate names, the speed
names, the input names, ``lambda_<constraint>`` (the constraint forces),
``c_<constraint>`` (the residuals), then ``y_<output>`` and ``ref_<output>``
for tracked outputs and the mechanism's declared scalar outputs (kinetic and
potential energy, ...).  ``summary.json`` holds the settings and the figures.
Both are written atomically (mechanism.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A run of a mechanism: one row per output sample.

    Attributes
    ----------
    t : (n,) sample times (s)
    x : (n, n_q + n_u) the state ``[q, u]``
    inputs : (n, n_inputs) the true inputs (given, or computed by the controller)
    constraint_forces : (n, n_constraints) the multipliers ``x2 = lambda``
        (``M u' = f + B_u tau + G^T lambda``; for the robot the joint forces F)
    residuals : (n, n_constraints) the constraint residuals ``c(x)``
    outputs, references : (n, n_outputs) or None, tracked outputs and references
    declared : dict of name -> (n, k) the mechanism's declared outputs
    health : (n,) the singularity measure of the coupling (and decoupling) matrix

    Everything but ``t`` and ``x`` is computed from the states in bulk the first
    time it is read (:class:`~closedchain.simulation.samples.Samples`).
    """

    mechanism: Any
    t: np.ndarray
    x: np.ndarray
    samples: Any = field(repr=False)
    output_names: tuple[str, ...]
    settings: dict[str, Any]
    stats: dict[str, Any]
    consistent_start: bool
    initial_residual: float
    settle_time_s: float
    driven: bool
    error: str | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    # ------------------------------------------------------------- bulk outputs
    @property
    def inputs(self) -> np.ndarray:
        return self.samples.driven["u"]

    @property
    def constraint_forces(self) -> np.ndarray:
        return self.samples.driven["F"]

    @property
    def health(self) -> np.ndarray:
        return self.samples.driven["health"][:, 0]

    @property
    def outputs(self) -> np.ndarray | None:
        return self.samples.driven.get("y")

    @property
    def residuals(self) -> np.ndarray:
        return self.samples.state["c"]

    @property
    def references(self) -> np.ndarray | None:
        return self.samples.references

    @property
    def declared(self) -> dict[str, np.ndarray]:
        return self.samples.declared

    # ------------------------------------------------------------------ views
    @property
    def q(self) -> np.ndarray:
        """Coordinates, columns as ``mechanism.coordinates``."""
        return self.x[:, : self.mechanism.n_coordinates]

    @property
    def u(self) -> np.ndarray:
        """Speeds, columns as ``mechanism.speeds``."""
        return self.x[:, self.mechanism.n_coordinates :]

    @property
    def tracking_error(self) -> np.ndarray | None:
        """``outputs - references``, or None without a controller."""
        if self.outputs is None or self.references is None:
            return None
        return self.outputs - self.references

    @property
    def max_constraint_residual(self) -> float:
        """Largest |c| over the samples after the residuals have settled.

        The whole run for a consistent start; otherwise after ``settle_time_s``
        (12.5 time constants of the slowest coupling pole: 0.5 s at -25, as
        robot.md's contract for the robot).
        """
        if self.t.size == 0 or self.residuals.shape[1] == 0:
            return math.nan if self.t.size == 0 else 0.0
        mask = np.ones_like(self.t, bool) if self.consistent_start else (
            self.t >= self.settle_time_s)
        if not mask.any():
            return math.nan
        return float(np.max(np.abs(self.residuals[mask])))

    @property
    def energy_drift_rel(self) -> float | None:
        """(max E - min E) / max(|E(0)|, max T) where nothing drives a conservative mechanism."""
        if self.driven or not self.mechanism.conservative or self.t.size == 0:
            return None
        energy = self.declared.get("energy")
        kinetic = self.declared.get("kinetic_energy")
        if energy is None or kinetic is None:
            return None
        e = energy[:, 0]
        scale = max(abs(float(e[0])), float(np.max(kinetic)))
        if scale <= 0.0:
            return None
        return float((e.max() - e.min()) / scale)

    # ------------------------------------------------------------------ files
    def columns(self) -> tuple[list[str], np.ndarray]:
        """The CSV columns (see the module text) and their values."""
        m = self.mechanism
        names = ["t", *m.coordinates, *m.speeds, *m.inputs,
                 *(f"lambda_{c}" for c in m.constraints), *(f"c_{c}" for c in m.constraints)]
        data = [self.t[:, None], self.x, self.inputs, self.constraint_forces, self.residuals]
        if self.outputs is not None and self.references is not None:
            names += [f"y_{n}" for n in self.output_names]
            names += [f"ref_{n}" for n in self.output_names]
            data += [self.outputs, self.references]
        for key, arr in self.declared.items():
            if arr.shape[1] == 1:
                names.append(key)
                data.append(arr)
        return names, np.hstack(data) if data else np.zeros((0, 0))

    def to_dict(self) -> dict[str, np.ndarray]:
        """Column name -> array."""
        names, data = self.columns()
        return {nm: data[:, i] for i, nm in enumerate(names)}

    def summary(self) -> dict[str, Any]:
        """The summary.json content."""
        from closedchain import __version__
        from closedchain.simulation.results import _finite_or_none

        m = self.mechanism
        err = self.tracking_error
        return {
            "wall_time_s": self.stats.get("wall_time_s"),
            "build_time_s": self.stats.get("build_time_s"),
            "n_rhs_evaluations": self.stats.get("n_rhs_evaluations"),
            "max_constraint_residual": _finite_or_none(self.max_constraint_residual),
            "energy_drift_rel": self.energy_drift_rel,
            "status": self.settings.get("status") or ("failed" if self.error else "ok"),
            "error": self.error,
            "version": __version__,
            "mechanism": {
                "name": m.name, "coordinates": list(m.coordinates), "speeds": list(m.speeds),
                "constraints": list(m.constraints),
                "constraint_levels": list(m.constraint_levels),
                "inputs": list(m.inputs), "parameters": dict(m.parameters),
            },
            "solver": {k: self.settings.get(k) for k in ("method", "rtol", "atol", "dt")},
            "settings": self.settings,
            "statistics": self.stats,
            "n_samples": int(self.t.size),
            "t_end": float(self.t[-1]) if self.t.size else None,
            "consistent_start": self.consistent_start,
            "initial_residual": self.initial_residual,
            "residual_settle_time_s": self.settle_time_s,
            "max_tracking_error": (None if err is None or not self.t.size
                                   else float(np.max(np.abs(err)))),
            **self.meta,
        }

    def save(self, out_dir: str | Path, format: str = "csv") -> dict[str, Path]:  # noqa: A002
        """Write ``trajectory.csv`` (or ``.npz``) and ``summary.json`` into ``out_dir``, as
        a pair (:func:`~closedchain.simulation.results.save_run`)."""
        from closedchain.simulation.results import save_run

        names, data = self.columns()
        return save_run(out_dir, names, data, self.summary(), format)

    def plot(self, out_dir: str | Path | None = None, **kw: Any) -> dict[str, Any]:
        """Time histories (and a stick figure where the mechanism declares points)."""
        from closedchain.plotting import plot_mechanism

        return plot_mechanism(self, out_dir, **kw)
