"""Constraint dynamics analysis in one call (paper §3.2-3.4): the robot's, and any mechanism's."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from closedchain.cda.algorithm import ConstraintDynamicsResult, constraint_dynamics
from closedchain.errors import RankConditionError
from closedchain.feedback.coupling import CouplingFeedback, coupling_feedback
from closedchain.model.kinematics import inverse_kinematics
from closedchain.model.robot import RobotModel, build_robot
from closedchain.params import RobotParameters, default_parameters

#: sample spread of the rank checks: angles (rad) and angular velocities (rad/s)
ANGLE_SPREAD = 0.05
RATE_SPREAD = 0.5


def nominal_state(params: RobotParameters) -> np.ndarray:
    """The consistent state at rest with the TCP at the home position."""
    q = inverse_kinematics(params.arms, params.home_position, where=" (home position)")
    return np.r_[q, np.zeros_like(q)]


def analyze_robot(
    params: RobotParameters | None = None,
    *,
    model: RobotModel | None = None,
    n_points: int = 6,
    seed: int = 0,
) -> tuple[RobotModel, ConstraintDynamicsResult, CouplingFeedback]:
    """Build the robot, run the constraint dynamics algorithm and design the feedback.

    The rank assumptions are checked at ``n_points`` random states around the
    home state (angles spread by ``ANGLE_SPREAD`` rad, rates by ``RATE_SPREAD``
    rad/s), each near and, projected, on the nested manifolds.
    """
    params = params or (model.params if model else default_parameters())
    model = model or build_robot(params)
    n = model.n_coordinates
    spread = np.r_[np.full(n, ANGLE_SPREAD), np.full(n, RATE_SPREAD)]
    try:
        cda = constraint_dynamics(
            model.system, nominal_state(params), n_points=n_points, spread=spread, seed=seed
        )
        fb = coupling_feedback(cda, params.controller.coupling_poles)
    except RankConditionError as exc:  # say which robot: the file the parameters came from
        where = params.source or f"the default {params.n_arms}-arm robot"
        raise RankConditionError(
            f"{where}: {exc} (checked at states around the home position)",
            step=exc.step, what=exc.what, rank=exc.rank, expected=exc.expected,
            point=exc.point,
        ) from None
    return model, cda, fb


@dataclass(frozen=True, eq=False)
class AnalysisReport:
    """The constraint dynamics algorithm's findings for a mechanism at one state.

    ``cda`` is None where a rank assumption failed around the state (then
    ``error`` says which); ``feedback`` is the coupling feedback for
    simulation (None, with ``feedback_error``, where it cannot be built).
    """

    mechanism: Any
    x0: np.ndarray
    cda: ConstraintDynamicsResult | None
    feedback: CouplingFeedback | None
    error: RankConditionError | None = None
    feedback_error: str | None = None

    @property
    def regular(self) -> bool:
        """Every rank assumption held at the state and around it (paper §3.2)."""
        return self.cda is not None and self.cda.regular

    def to_dict(self) -> dict[str, Any]:
        """robot.md's analyze JSON keys, plus redundancy, regularity and the feedback."""
        from closedchain import __version__

        s = self.mechanism.system
        if self.cda is not None:
            out = self.cda.report()
        else:
            exc = self.error
            out = {
                "system": s.name, "state_dim": s.state_dim, "n_constraints": s.n_constraints,
                "n_fictitious_inputs": s.n_fictitious, "n_inputs": s.n_inputs, "steps": [],
                "k_star": None, "n_restrictions": None, "manifold_dim": None, "dof": None,
                "n_redundant_constraints": None, "regular": False,
                "failing_step": None if exc is None else exc.step,
                "error": None if exc is None else {
                    "message": str(exc), "step": exc.step, "what": exc.what,
                    "rank": exc.rank, "expected": exc.expected,
                    "point": None if exc.point is None else [float(v) for v in exc.point]},
            }
        m = self.mechanism
        out.update({
            "coordinates": list(m.coordinates), "speeds": list(m.speeds),
            "constraints": list(m.constraints), "constraint_levels": list(m.constraint_levels),
            "inputs": list(m.inputs), "state": [float(v) for v in self.x0],
            "coupling_poles": (None if self.feedback is None
                               else [list(p) for p in self.feedback.poles]),
            "feedback_error": self.feedback_error, "version": __version__,
        })
        return out

    def text(self) -> str:
        if self.cda is None:
            return (f"constraint dynamics algorithm: {self.mechanism.name}\n"
                    f"  NOT regular around the given state: {self.error}")
        lines = [self.cda.text()]
        if self.feedback is not None:
            lines.append(f"  coupling feedback: poles {[list(p) for p in self.feedback.poles]} "
                         f"on {len(self.feedback.poles)} constraint chains; constraint forces "
                         "x2 = r11 + f1 u" + ("" if self.cda.constraint_forces_unique
                                              else " (minimum-norm)"))
        elif self.feedback_error:
            lines.append(f"  no coupling feedback for simulation: {self.feedback_error}")
        return "\n".join(lines)

    def __str__(self) -> str:
        return self.text()


def analyze(
    mech: Any,
    q: Any = None,
    u: Any = None,
    *,
    coupling_poles: Any = (-25.0, -25.0),
    n_points: int = 6,
    spread: Any = 0.05,
    seed: int = 0,
) -> AnalysisReport:
    """The constraint dynamics algorithm (paper §3.2-3.4) for a mechanism at ``(q, u)``.

    ``regular`` is computed at the given state and at ``n_points`` random states
    around it (spread ``spread`` per state), each near and, projected, on the
    nested manifolds.  A failed assumption is reported (``regular`` False, the
    failing step, rank and point), not raised; where only the given state is
    irregular, ``manifold_dim``, ``dof`` and the steps describe the structure
    around it.  The robot's mechanism defaults to its home state at rest.
    """
    if q is None and getattr(mech, "default_state", None) is not None:
        x0 = np.asarray(mech.default_state, float)
        if u is not None:
            x0 = mech.state(mech.split(x0)[0], u)
    else:
        x0 = mech.state(q, u)
    try:
        cda = constraint_dynamics(mech.system, x0, n_points=n_points, spread=spread, seed=seed,
                                  strict=False)
    except RankConditionError as exc:
        return AnalysisReport(mech, x0, None, None, error=exc)
    fb, fb_error = None, None
    try:
        fb = coupling_feedback(cda, coupling_poles)
    except RankConditionError as exc:
        fb_error = str(exc)
    return AnalysisReport(mech, x0, cda, fb, feedback_error=fb_error)
