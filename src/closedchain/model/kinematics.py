"""Numerical kinematics of the planar parallel robot (paper eq. 1).

Pure numpy, no sympy: these functions are used at run time (initial states,
workspace checks, drawing) and by the tests as an independent second path.

Conventions (robot.md): ``q_i1``, ``q_i2`` are absolute angles of the active and
passive link of arm ``i`` against ``e_x``; the elbow sign is
``sigma_i = sign(sin(q_i2 - q_i1))``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from closedchain.errors import KinematicsError


class ArmLike(Protocol):
    """What the kinematics reads of an arm (read-only, so frozen dataclasses qualify)."""

    @property
    def base(self) -> tuple[float, float]: ...

    @property
    def lengths(self) -> tuple[float, float]: ...

    @property
    def elbow(self) -> int: ...


def tip_position(arm: ArmLike, q1: float, q2: float) -> np.ndarray:
    """Tip ``r_ie`` of one arm for absolute link angles (paper eq. 1, third line)."""
    l1, l2 = arm.lengths
    return np.array(
        [
            arm.base[0] + l1 * np.cos(q1) + l2 * np.cos(q2),
            arm.base[1] + l1 * np.sin(q1) + l2 * np.sin(q2),
        ]
    )


def elbow_position(arm: ArmLike, q1: float) -> np.ndarray:
    """Position of the passive joint (the elbow) of one arm."""
    l1 = arm.lengths[0]
    return np.array([arm.base[0] + l1 * np.cos(q1), arm.base[1] + l1 * np.sin(q1)])


def tips(arms: Sequence[ArmLike], q: np.ndarray) -> np.ndarray:
    """All tips, shape ``(n_arms, 2)``, for ``q = [q11 q12 q21 q22 ...]``."""
    q = np.asarray(q, dtype=float)
    return np.array([tip_position(a, q[2 * i], q[2 * i + 1]) for i, a in enumerate(arms)])


def reach_margin(arm: ArmLike, point: Sequence[float]) -> float:
    """Signed distance of ``point`` to the boundary of the arm's annular workspace.

    Positive inside ``|l1 - l2| < |p - base| < l1 + l2``, zero on the boundary
    (a stretched or folded, i.e. singular, arm), negative outside.
    """
    l1, l2 = arm.lengths
    rho = float(np.hypot(point[0] - arm.base[0], point[1] - arm.base[1]))
    return min(l1 + l2 - rho, rho - abs(l1 - l2))


def arm_inverse_kinematics(
    arm: ArmLike, point: Sequence[float], *, where: str = "", tol: float = 1e-12
) -> tuple[float, float]:
    """Absolute angles ``(q_i1, q_i2)`` that put the arm's tip at ``point``.

    The elbow sign ``arm.elbow`` selects the branch: with
    ``cos(alpha) = (l1^2 + rho^2 - l2^2) / (2 l1 rho)`` the active link is at
    ``theta - sigma*alpha`` where ``theta`` is the direction of ``point - base``.

    Raises
    ------
    KinematicsError
        If the point is outside the arm's workspace or on its boundary (where
        the arm is stretched or folded: a singular configuration).
    """
    l1, l2 = arm.lengths
    dx, dy = float(point[0]) - arm.base[0], float(point[1]) - arm.base[1]
    rho = float(np.hypot(dx, dy))
    margin = reach_margin(arm, point)
    if margin < -tol or rho == 0.0:
        raise KinematicsError(
            f"point ({point[0]:.6g}, {point[1]:.6g}){where} is out of reach of the arm "
            f"with base ({arm.base[0]:.6g}, {arm.base[1]:.6g}) and lengths "
            f"({l1:.6g}, {l2:.6g}): its distance {rho:.6g} m must lie in "
            f"({abs(l1 - l2):.6g}, {l1 + l2:.6g}) m"
        )
    if margin <= tol:
        raise KinematicsError(
            f"point ({point[0]:.6g}, {point[1]:.6g}){where} puts the arm with base "
            f"({arm.base[0]:.6g}, {arm.base[1]:.6g}) at its workspace boundary "
            f"(stretched or folded): a singular configuration"
        )
    cos_a = np.clip((l1 * l1 + rho * rho - l2 * l2) / (2.0 * l1 * rho), -1.0, 1.0)
    alpha = float(np.arccos(cos_a))
    theta = float(np.arctan2(dy, dx))
    q1 = theta - arm.elbow * alpha
    ex = dx - l1 * np.cos(q1)
    ey = dy - l1 * np.sin(q1)
    q2 = float(np.arctan2(ey, ex))
    return q1, q2


def inverse_kinematics(
    arms: Sequence[ArmLike], point: Sequence[float], *, where: str = ""
) -> np.ndarray:
    """Stacked angles ``q`` of all arms with every tip at ``point`` (one TCP)."""
    q: list[float] = []
    for i, arm in enumerate(arms):
        q.extend(arm_inverse_kinematics(arm, point, where=f"{where} (arm {i + 1})"))
    return np.array(q)


def arm_jacobian(arm: ArmLike, q1: float, q2: float) -> np.ndarray:
    """``d r_ie / d(q_i1, q_i2)``, a 2x2 matrix."""
    l1, l2 = arm.lengths
    return np.array(
        [[-l1 * np.sin(q1), -l2 * np.sin(q2)], [l1 * np.cos(q1), l2 * np.cos(q2)]]
    )


def consistent_velocities(
    arms: Sequence[ArmLike], q: np.ndarray, tcp_velocity: Sequence[float]
) -> np.ndarray:
    """Joint velocities ``dq`` such that every tip moves with ``tcp_velocity``."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(tcp_velocity, dtype=float)
    dq: list[float] = []
    for i, arm in enumerate(arms):
        jac = arm_jacobian(arm, q[2 * i], q[2 * i + 1])
        if abs(np.linalg.det(jac)) < 1e-12 * max(arm.lengths) ** 2:
            raise KinematicsError(f"arm {i + 1} is singular (stretched or folded)")
        dq.extend(np.linalg.solve(jac, v))
    return np.array(dq)


def forward_kinematics(
    arms: Sequence[ArmLike], q_active: Sequence[float], *, guess: Sequence[float] | None = None
) -> np.ndarray:
    """TCP position from the active angles ``q_i1`` of all arms (the closed chain).

    Solves, by Gauss-Newton from ``guess`` (default the centroid of the bases),
    for the point whose distance to every elbow equals the arm's passive link
    length.  With more than two arms the problem is over-determined and the
    active angles must be compatible; the residual is checked.
    """
    elbows = np.array([elbow_position(a, qa) for a, qa in zip(arms, q_active, strict=True)])
    l2 = np.array([a.lengths[1] for a in arms])
    p = np.mean([a.base for a in arms], axis=0) if guess is None else np.array(guess, float)
    for _ in range(100):
        d = p - elbows
        rho = np.linalg.norm(d, axis=1)
        res = rho - l2
        jac = d / rho[:, None]
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        p = p + step
        if np.linalg.norm(step) < 1e-15:
            break
    res = np.linalg.norm(p - elbows, axis=1) - l2
    if np.max(np.abs(res)) > 1e-9:
        raise KinematicsError(
            "forward kinematics: the active angles are not compatible with one TCP "
            f"(residual {np.max(np.abs(res)):.3g} m)"
        )
    return p
