"""Shared helpers of the peers: the start state, the time grid, the TCP and a reference."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from closedchain.params import RobotParameters

#: robot.md's scenario names
SCENARIOS = {"S1": "free", "S2": "torque", "S3": "paper"}


@dataclass(frozen=True)
class Start:
    """Where and how a scenario starts: identical for every side."""

    name: str  # built-in scenario name ("free", "torque")
    x0: np.ndarray  # [q (2n, absolute angles, robot.md order), dq (2n)]
    torques: np.ndarray  # (n,) constant drive torques (zeros for S1)
    duration: float
    t: np.ndarray  # the output grid, every dt from 0 to duration


def start(params: RobotParameters, scenario: str, dt: float = 1e-3) -> Start:
    """The scenario's start state from closedchain (so all sides start identically)."""
    from closedchain.simulation.scenario import get_scenario
    from closedchain.simulation.simulate import _prepare_run

    name = SCENARIOS.get(scenario, scenario)
    sc = get_scenario(name)
    prep = _prepare_run(params, sc, dt, True)
    n = params.n_arms
    tau = np.zeros(n) if prep.torques is None else np.asarray(prep.torques, float)
    t = np.arange(prep.n_samples) * dt
    return Start(name, np.asarray(prep.x0, float).copy(), tau, float(sc.duration), t)


def tcp_of_q(params: RobotParameters, q: np.ndarray) -> np.ndarray:
    """Arm 1's tip for absolute angles; ``q`` has shape (N, 2n) (robot.md order)."""
    a = params.arms[0]
    l1, l2 = a.lengths
    q = np.atleast_2d(q)
    return np.column_stack((
        a.base[0] + l1 * np.cos(q[:, 0]) + l2 * np.cos(q[:, 1]),
        a.base[1] + l1 * np.sin(q[:, 0]) + l2 * np.sin(q[:, 1]),
    ))


def residuals_of_q(params: RobotParameters, q: np.ndarray) -> np.ndarray:
    """Closure residuals ``r_ie - r_ne`` (i < n), shape (N, 2(n-1)), robot.md order."""
    q = np.atleast_2d(q)
    tips = []
    for i, a in enumerate(params.arms):
        l1, l2 = a.lengths
        tips.append(np.column_stack((
            a.base[0] + l1 * np.cos(q[:, 2 * i]) + l2 * np.cos(q[:, 2 * i + 1]),
            a.base[1] + l1 * np.sin(q[:, 2 * i]) + l2 * np.sin(q[:, 2 * i + 1]),
        )))
    return np.hstack([tips[i] - tips[-1] for i in range(len(tips) - 1)])


def closedchain_reference(params: RobotParameters, scenario: str, *, rtol: float = 1e-13,
                          atol: float = 1e-15) -> tuple[np.ndarray, np.ndarray]:
    """closedchain's tight DOP853 run: ``(t, tcp)`` at the 1 ms samples."""
    import closedchain as cc

    r = cc.simulate(SCENARIOS.get(scenario, scenario), params, method="DOP853", rtol=rtol,
                    atol=atol)
    return np.asarray(r.t), np.asarray(r.tcp)


def max_error(tcp: np.ndarray, ref: np.ndarray) -> float:
    """Largest Euclidean distance over the samples."""
    return float(np.max(np.hypot(*(np.asarray(tcp) - np.asarray(ref)).T)))


def param_vector(params: RobotParameters) -> list[float]:
    """The numbers in the order of the peers' parameter symbols: per arm base, lengths,
    masses, inertias, then the TCP mass shared out over the arms."""
    out: list[float] = []
    for a in params.arms:
        out += [*a.base, *a.lengths, *a.masses, *a.inertias]  # type: ignore[misc]
    return out + [params.tcp_mass / params.n_arms]
