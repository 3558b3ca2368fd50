"""Property-based tests (Hypothesis): random documents and random robots.

* random parameter and scenario documents, valid-looking or not: the loaders either
  return a value or raise their one named error (ParameterError / ScenarioError), never
  anything else;
* random valid robots (2 to 6 arms, random bases on a circle, lengths, masses, inertias,
  elbows) from random inconsistent starts near home: every constraint residual follows
  the designed law ``e'' + 50 e' + 625 e = 0`` (paper eq. 25 with poles -25), and the
  motion agrees with an independent numpy Lagrange implementation of the same robot
  (tests/conftest: ``numpy_robot_rhs``); from a consistent start with a random TCP
  velocity the torque-free motion keeps its kinetic energy (no potential, no input).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import closedchain as cc
from closedchain.errors import ParameterError, ScenarioError
from closedchain.params import ArmParameters, RobotParameters, parameters_from_dict
from closedchain.simulation.scenario import scenario_from_dict

# --------------------------------------------------------------------------- documents
_leaf = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                  st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
_values = st.recursive(_leaf, lambda kids: st.one_of(
    st.lists(kids, max_size=4), st.dictionaries(st.text(max_size=8), kids, max_size=4)),
    max_leaves=12)
_arm_keys = st.sampled_from(["base", "lengths", "masses", "inertias", "elbow", "bases"])
_arm = st.dictionaries(_arm_keys, _values, max_size=5)
_robot_doc = st.fixed_dictionaries({"robot": st.fixed_dictionaries(
    {}, optional={"tcp_mass": _values, "home": _values,
                  "arms": st.lists(_arm, max_size=4)})})


@settings(max_examples=150, deadline=None)
@given(_robot_doc)
def test_any_parameter_document_gives_parameters_or_one_named_error(doc):
    try:
        parameters_from_dict(doc, source="fuzz.toml")
    except ParameterError as exc:
        assert str(exc).startswith("fuzz.toml")


_scenario_doc = st.fixed_dictionaries({
    "scenario": st.fixed_dictionaries({}, optional={"name": _values, "duration": _values}),
}, optional={
    "start": st.dictionaries(st.sampled_from(["tcp_offset", "tcp_velocity", "q", "dq",
                                              "angle_offsets_deg"]), _values, max_size=3),
    "input": st.dictionaries(st.just("torques"), _values, max_size=1),
    "controller": st.dictionaries(st.sampled_from(["path", "timing", "prestress",
                                                   "tracking_poles", "coupling_poles"]),
                                  _values, max_size=3),
})


@settings(max_examples=150, deadline=None)
@given(_scenario_doc)
def test_any_scenario_document_gives_a_scenario_or_one_named_error(doc):
    try:
        scenario_from_dict(doc, source="fuzz.toml")
    except ScenarioError as exc:
        assert "fuzz.toml" in str(exc) or str(exc).startswith(("Scenario", "ControllerSpec"))


# --------------------------------------------------------------------------- robots
@st.composite
def robots(draw) -> RobotParameters:
    """A robot whose arms all reach the centre with margin: bases on a circle of radius
    R around it (random angles), each arm's lengths with l1 + l2 > R + margin and
    |l1 - l2| < R - margin."""
    n = draw(st.integers(2, 6))
    radius = draw(st.floats(0.25, 0.5))
    gaps = draw(st.lists(st.floats(0.4, 1.0), min_size=n, max_size=n))
    total = sum(gaps)
    angles = np.cumsum([0.0, *gaps[:-1]]) * 2 * math.pi / total
    arms = []
    for a in angles:
        l1 = draw(st.floats(0.55 * radius, 0.9 * radius))
        l2 = draw(st.floats(max(radius - l1, 0.0) + 0.2 * radius, l1 + 0.6 * radius))
        m1, m2 = draw(st.floats(0.2, 3.0)), draw(st.floats(0.1, 2.0))
        k1, k2 = draw(st.floats(0.5, 2.0)), draw(st.floats(0.5, 2.0))
        arms.append(ArmParameters(
            base=(radius * math.cos(a), radius * math.sin(a)), lengths=(l1, l2),
            masses=(m1, m2), inertias=(k1 * m1 * l1 * l1 / 12, k2 * m2 * l2 * l2 / 12),
            elbow=draw(st.sampled_from([1, -1]))))
    base = cc.default_parameters(n)
    return RobotParameters(arms=tuple(arms), tcp_mass=draw(st.floats(0.05, 1.0)),
                           home=(0.0, 0.0), controller=base.controller)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(robots(), st.integers(0, 2**31 - 1))
def test_random_robots_follow_the_residual_law_an_independent_model_and_keep_energy(params,
                                                                                   seed):
    from conftest import constraint_jacobian, double_pole_law, numpy_robot_rhs, residuals_from_q
    from scipy.integrate import solve_ivp

    from closedchain.simulation.scenario import Scenario, Start

    rng = np.random.default_rng(seed)
    n = params.n_arms
    offsets = tuple(float(v) for v in rng.uniform(-2.0, 2.0, 2 * n))  # degrees
    velocity = tuple(float(v) for v in rng.uniform(-0.05, 0.05, 2))
    sc = Scenario(name="random", duration=0.4, source="random",
                  start=Start(tcp_velocity=velocity, angle_offsets_deg=offsets))
    try:
        res = cc.simulate(sc, params, dt=0.01)
    except cc.errors.SimulationError:  # a start too close to a singularity: no claim
        event("stopped: near-singular start")
        return
    event(f"{n} arms checked")
    # the designed law for every residual from the start's c(0), c'(0) (numpy kinematics)
    q0, dq0 = res.q[0], res.dq[0]
    c0 = residuals_from_q(params, q0)[0]
    dc0 = constraint_jacobian(params, q0) @ dq0
    law = double_pole_law(res.t, c0, dc0, 25.0)
    # |c0| up to ~0.02 m: the law to 1e-8 of it (the integrator's relative error)
    assert np.max(np.abs(residuals_from_q(params, res.q) - law)) <= 1e-8 * max(
        1e-3, np.max(np.abs(c0)))
    # an independent numpy implementation (Lagrange by hand, index-1 with the same
    # Baumgarte-type stabilisation c'' + 50 c' + 625 c = 0) gives the same motion
    rhs = numpy_robot_rhs(params, poles=(-25.0, -25.0))
    ref = solve_ivp(rhs, (0.0, res.t[-1]), res.x[0], method="DOP853", rtol=1e-11,
                    atol=1e-13, t_eval=res.t)
    assert ref.success
    assert np.max(np.abs(ref.y.T - res.x)) <= 1e-7
    # energy: a consistent start (the TCP velocity only) keeps T constant; CVODES' error
    # at rtol 1e-12 over 0.4 s leaves a drift ~1e-12 (bound 1e-9)
    free = Scenario(name="random free", duration=0.4, source="random",
                    start=Start(tcp_velocity=velocity))
    try:
        run = cc.simulate(free, params, dt=0.01)
    except cc.errors.SimulationError:
        event("stopped: near-singular consistent start")
        return
    assert run.consistent_start and run.energy[0] > 0
    assert run.energy_drift_rel is not None and run.energy_drift_rel <= 1e-9
