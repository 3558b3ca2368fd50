"""The robot's constraint dynamics analysis in one call (paper §3.2-3.4)."""

from __future__ import annotations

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
