"""closedchain: modelling, simulation and control of closed kinematic chains.

The approach of the paper "Modelling, simulation and control of a redundant
parallel robot using invariant manifolds": subsystems by Lagrange, closure
constraints kept as algebraic equations, the constraint forces read as
fictitious inputs, the constraint dynamics algorithm for the manifold N of
admissible states and a feedback that makes N invariant and attractive.

Public API (imported lazily, so ``import closedchain`` is cheap)::

    closedchain.Mechanism.from_system(system, inputs, constants) -> Mechanism
    closedchain.robot_mechanism(params) -> Mechanism
    closedchain.analyze(mech, q, u) -> AnalysisReport
    closedchain.consistent_state(mech, q, u, keep=[...]) -> (q, u)
    closedchain.simulate(mech, duration=..., q=..., u=..., inputs=..., controller=...)
    closedchain.Tracking(outputs=[...], reference=..., poles=...)
    closedchain.simulate(scenario, params, method=..., rtol=..., atol=..., dt=...)
    closedchain.analyze_robot(params) -> (model, cda_result, coupling_feedback)
    closedchain.build_robot(params) -> RobotModel
    closedchain.constraint_dynamics(system, x0) -> ConstraintDynamicsResult
    closedchain.coupling_feedback(cda_result, poles) -> CouplingFeedback
    closedchain.InputAffineSystem.from_sympy(...)
    closedchain.default_parameters(n_arms), load_parameters(path), save_parameters(p, path)
    closedchain.get_scenario(name_or_file), load_scenario(path)
    closedchain.workspace_atlas(params) -> Atlas
    closedchain.sweep(sweep_file_or_dict, out, workers=..., scheduler=...) -> SweepResult
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:  # the real types for checkers and editors; loaded lazily at run time
    from closedchain.analysis import AnalysisReport, analyze, analyze_robot
    from closedchain.cda.algorithm import ConstraintDynamicsResult, constraint_dynamics
    from closedchain.descriptor.system import InputAffineSystem
    from closedchain.feedback.coupling import CouplingFeedback, coupling_feedback
    from closedchain.feedback.linearization import io_linearization
    from closedchain.feedback.tracking import Tracking
    from closedchain.mechanics.consistent import consistent_state
    from closedchain.mechanics.mechanism import Mechanism
    from closedchain.model.robot import RobotModel, build_robot, robot_mechanism
    from closedchain.params import (
        ArmParameters,
        RobotParameters,
        default_parameters,
        load_parameters,
        save_parameters,
    )
    from closedchain.simulation.core import simulate_mechanism
    from closedchain.simulation.reference import Arc, Line, Path, QuinticTimeLaw, Reference
    from closedchain.simulation.results import SimulationResult
    from closedchain.simulation.scenario import Scenario, get_scenario, load_scenario
    from closedchain.simulation.simulate import build_closed_loop, simulate
    from closedchain.simulation.trajectory import Trajectory
    from closedchain.study import SweepResult, sweep
    from closedchain.workspace import Atlas, workspace_atlas

_API = {
    "simulate": "closedchain.simulation.simulate",
    "Mechanism": "closedchain.mechanics.mechanism",
    "robot_mechanism": "closedchain.model.robot",
    "analyze": "closedchain.analysis",
    "AnalysisReport": "closedchain.analysis",
    "consistent_state": "closedchain.mechanics.consistent",
    "Tracking": "closedchain.feedback.tracking",
    "Trajectory": "closedchain.simulation.trajectory",
    "simulate_mechanism": "closedchain.simulation.core",
    "Path": "closedchain.simulation.reference",
    "Line": "closedchain.simulation.reference",
    "Arc": "closedchain.simulation.reference",
    "QuinticTimeLaw": "closedchain.simulation.reference",
    "Reference": "closedchain.simulation.reference",
    "build_closed_loop": "closedchain.simulation.simulate",
    "SimulationResult": "closedchain.simulation.results",
    "analyze_robot": "closedchain.analysis",
    "build_robot": "closedchain.model.robot",
    "RobotModel": "closedchain.model.robot",
    "constraint_dynamics": "closedchain.cda.algorithm",
    "ConstraintDynamicsResult": "closedchain.cda.algorithm",
    "coupling_feedback": "closedchain.feedback.coupling",
    "CouplingFeedback": "closedchain.feedback.coupling",
    "io_linearization": "closedchain.feedback.linearization",
    "InputAffineSystem": "closedchain.descriptor.system",
    "RobotParameters": "closedchain.params",
    "ArmParameters": "closedchain.params",
    "default_parameters": "closedchain.params",
    "load_parameters": "closedchain.params",
    "save_parameters": "closedchain.params",
    "Scenario": "closedchain.simulation.scenario",
    "get_scenario": "closedchain.simulation.scenario",
    "load_scenario": "closedchain.simulation.scenario",
    "workspace_atlas": "closedchain.workspace",
    "Atlas": "closedchain.workspace",
    "sweep": "closedchain.study",
    "SweepResult": "closedchain.study",
}

__all__ = ["__version__", *_API]


def __getattr__(name: str) -> Any:
    """The public API, imported on first use (``import closedchain`` stays light)."""
    if name in _API:
        return getattr(import_module(_API[name]), name)
    raise AttributeError(f"module 'closedchain' has no attribute {name!r}")
