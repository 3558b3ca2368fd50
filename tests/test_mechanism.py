"""Mechanism.from_system, analyze, consistent_state, simulate and Tracking for any mechanism.

Expected values come from sympy's own equations (lambdified with numpy, no
CasADi), hand derivations in the docstrings, analytic error laws and the
work-energy balance -- never from closedchain's own output.  Mechanisms: the
four-bar of sympy's documentation with non-default lengths, and small
hand-built systems for the error messages.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import sympy as sp
from conftest import double_pole_law
from scipy.integrate import cumulative_simpson
from sympy.physics import mechanics as me

import closedchain as cc
from closedchain.cda.algorithm import constraint_dynamics
from closedchain.descriptor.system import InputAffineSystem
from closedchain.errors import ModelError, RankConditionError, ScenarioError, SimulationError
from closedchain.examples import four_bar

VALUES = {"l1": 0.77, "l2": 0.29, "l3": 0.71, "l4": 0.58, "rho": 1.7, "g": 9.81}


@pytest.fixture(scope="module")
def fb():
    system, inputs, constants = four_bar.system(**VALUES)
    mech = cc.Mechanism.from_system(system, inputs, constants, name="test four-bar")
    q0, u0 = cc.consistent_state(mech, q=[1.1, 1.7, 1.3], u=[0.8, 0, 0], keep=["q1", "u1"])
    return system, inputs, constants, mech, q0, u0


def particle_on_circle(**kw):
    """A particle (x, y) on a circle of radius L: the smallest closed system by hand."""
    x, y, ux, uy = me.dynamicsymbols("x y u_x u_y")
    force = me.dynamicsymbols("F")
    m, length, g = sp.symbols("m L g", positive=True)
    N = me.ReferenceFrame("N")
    O = me.Point("O")  # noqa: E741 - sympy's naming
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y)
    P.set_vel(N, ux * N.x + uy * N.y)
    system = me.System(N, O)
    system.add_coordinates(x, y)
    system.add_speeds(ux, uy)
    system.add_kdes(ux - x.diff(), uy - y.diff())
    system.add_bodies(me.Particle("p", P, m))
    system.add_holonomic_constraints(x**2 + y**2 - length**2)
    loads = kw.get("loads", [me.Force(P, -m * g * N.y + force * N.x)])
    system.add_loads(*loads)
    return system, (x, y, ux, uy, force, m, length, g, N, P)


# ------------------------------------------------------------------ the mechanism itself
def test_names_levels_and_declared_outputs(fb):
    mech = fb[3]
    assert mech.coordinates == ("q1", "q2", "q3")
    assert mech.speeds == ("u1", "u2", "u3")
    assert mech.constraints == ("h1", "h2")
    assert mech.constraint_levels == ("position", "position")
    assert mech.inputs == ("T",)
    assert mech.conservative  # gravity and an input torque only
    assert {"kinetic_energy", "potential_energy", "energy", "points"} <= set(mech.declared_outputs)
    sys2, inputs, constants = four_bar.system(**VALUES)
    named = cc.Mechanism.from_system(sys2, inputs, constants, constraint_names=["gap_x", "gap_y"])
    assert named.constraints == ("gap_x", "gap_y")


def test_mass_matrix_and_forcing_equal_sympys_kane_equations(fb):
    """The tree's M and f from sympy's KanesMethod, lambdified with numpy (no CasADi)."""
    system, inputs, constants, mech, q0, u0 = fb
    km = me.KanesMethod(system.frame, q_ind=list(system.q), u_ind=list(system.u),
                        kd_eqs=list(system.kdes), bodies=list(system.bodies),
                        forcelist=list(system.loads))
    km.kanes_equations(list(system.bodies), list(system.loads))
    sub = {s: v for s, v in constants.items()}
    args = [list(system.q), list(system.u), inputs]
    f_m = sp.lambdify(args, km.mass_matrix.xreplace(sub), cse=True)
    f_f = sp.lambdify(args, km.forcing.xreplace(sub).xreplace(km.kindiffdict()), cse=True)
    rng = np.random.default_rng(7)
    for _ in range(3):
        q, u = rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3)
        m_ref = np.array(f_m(q, u, [0.0]), float)
        f_ref = np.array(f_f(q, u, [0.0]), float).ravel()
        # one evaluation of trigonometric sums of O(1): round-off
        np.testing.assert_allclose(mech.evaluate("mass_matrix", q, u), m_ref, atol=1e-13)
        np.testing.assert_allclose(mech.evaluate("forcing", q, u), f_ref, atol=1e-12)


def test_structure_cache_serves_other_values():
    """The cache key is the structure: other lengths reuse the derivation (and the C code)."""
    s1, i1, c1 = four_bar.system(l1=0.91, l2=0.33)
    cc.Mechanism.from_system(s1, i1, c1)
    s2, i2, c2 = four_bar.system(l1=0.87, l2=0.35)
    m2 = cc.Mechanism.from_system(s2, i2, c2)
    assert m2.cache_hit
    assert m2.parameters["l1"] == 0.87 and m2.parameters["l2"] == 0.35


# ------------------------------------------------------------------ clean refusals
def test_a_symbol_without_value_is_named():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    with pytest.raises(ModelError, match=r"no value for the symbol g\b"):
        cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7})


def test_a_misspelt_constant_name_gets_a_suggestion():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    with pytest.raises(ModelError, match=r"no value for the symbol g\b.*'gg': a typo"):
        cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, "gg": 9.8})


def test_an_input_missing_from_the_loads_is_named():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    other = me.dynamicsymbols("G")
    with pytest.raises(ModelError, match=r"input G appears in no load"):
        cc.Mechanism.from_system(system, [force, other], {m: 1.3, length: 0.7, g: 9.8})


def test_an_undeclared_dynamic_symbol_is_named():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    with pytest.raises(ModelError, match=r"F\(t\).*neither coordinates"):
        cc.Mechanism.from_system(system, [], {m: 1.3, length: 0.7, g: 9.8})


@pytest.mark.parametrize("bad", ["sign", "Abs", "Piecewise"])
def test_non_smooth_loads_are_refused_naming_the_expression(bad):
    x, y, ux, uy = me.dynamicsymbols("x y u_x u_y")
    N = me.ReferenceFrame("N")
    P = me.Point("P")
    friction = {"sign": -0.3 * sp.sign(ux), "Abs": -0.3 * sp.Abs(ux) * ux,
                "Piecewise": sp.Piecewise((-0.3, ux > 0), (0.3, True))}[bad]
    system, _ = particle_on_circle(loads=[])
    P = system.bodies[0].masscenter
    N = system.frame
    system.add_loads(me.Force(P, friction * N.x))
    m, length, g = sp.symbols("m L g", positive=True)
    with pytest.raises(ModelError, match=rf"non-smooth expression .*{bad}"):
        cc.Mechanism.from_system(system, [], {m: 1.0, length: 0.5, g: 9.8})


def test_explicit_time_is_refused_with_the_fix():
    t = me.dynamicsymbols._t
    system, _ = particle_on_circle(loads=[])
    P, N = system.bodies[0].masscenter, system.frame
    system.add_loads(me.Force(P, sp.sin(t) * N.x))
    m, length, g = sp.symbols("m L g", positive=True)
    with pytest.raises(ModelError, match=r"depends explicitly on the time t.*input"):
        cc.Mechanism.from_system(system, [], {m: 1.0, length: 0.5})


def test_a_holonomic_constraint_with_speeds_is_refused():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    system.add_holonomic_constraints(ux)
    with pytest.raises(ModelError, match=r"holonomic constraint 2 depends on speeds"):
        cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, g: 9.8})


def test_not_a_system_is_refused():
    with pytest.raises(ModelError, match=r"needs a sympy.physics.mechanics.System"):
        cc.Mechanism.from_system("four_bar.py")


# ------------------------------------------------------------------ analysis
def test_regular_is_computed_at_the_given_state_not_only_around_it():
    """c = x y at the origin: dc = (y, x, 0, 0) vanishes there (rank 0), while every point
    around the origin projected onto c = 0 lies on an axis where the rank is 1.  So the
    origin is irregular at step 0 and the points around it are regular."""
    x, y, vx, vy = sp.symbols("x y v_x v_y", real=True)
    system = InputAffineSystem.from_sympy(
        [x, y, vx, vy], sp.Matrix([vx, vy, 0, 0]), sp.Matrix([0, 0, y, x]), sp.zeros(4, 0),
        sp.Matrix([x * y]), n_coordinates=2, name="x y = 0")
    res = constraint_dynamics(system, np.zeros(4), spread=0.3, strict=False)
    assert not res.regular and res.failing_step == 0
    assert res.irregularities[0].what == "rank dc/dx"
    away = constraint_dynamics(system, [0.4, 0.0, 0.0, 0.3], spread=0.05)
    assert away.regular and away.manifold_dim == 2
    with pytest.raises(RankConditionError) as err:
        constraint_dynamics(system, np.zeros(4), spread=0.3)
    assert err.value.step == 0


def test_analyze_reports_irregular_states_instead_of_raising():
    """A four-bar with l4 = l1 - l2 + l3 can lie flat: crank back along the ground (theta2 =
    pi), coupler forward (theta3 = 0), rocker back (theta4 = pi) closes the loop, and there all
    three columns of dc/dq are parallel to e_y (rank 1 < 2): a singular configuration at
    step 0, while every state around it is regular."""
    flat = dict(VALUES, l4=VALUES["l1"] - VALUES["l2"] + VALUES["l3"])
    system, inputs, constants = four_bar.system(**flat)
    mech = cc.Mechanism.from_system(system, inputs, constants)
    q = [math.pi, -math.pi, math.pi]
    np.testing.assert_allclose(mech.evaluate("c", q), 0.0, atol=1e-15)
    rep = cc.analyze(mech, q, [0.0, 0.0, 0.0])
    d = rep.to_dict()
    assert d["regular"] is False and d["failing_step"] == 0
    assert d["error"]["rank"] == 1 and d["error"]["expected"] == 2
    assert "not independent" in d["error"]["message"]
    assert d["manifold_dim"] == 2  # generic structure around the point, still reported
    assert cc.analyze(mech, [math.pi - 0.4, -math.pi + 0.9, math.pi - 0.3]).cda is not None


def test_consistent_state_names_the_restriction_it_cannot_close(fb):
    mech = fb[3]
    with pytest.raises(ModelError, match=r"no consistent state near the guess with q1, q2, q3 "
                                         r"held: restriction 'h[12]'"):
        cc.consistent_state(mech, q=[1.0, 1.0, 1.0], keep=["q1", "q2", "q3"])
    with pytest.raises(ModelError, match=r"keep = \['q9'\]"):
        cc.consistent_state(mech, q=[1.0, 1.0, 1.0], keep=["q9"])


# ------------------------------------------------------------------ simulation
def test_work_of_the_input_equals_the_change_of_energy(fb):
    """A torque step at 0.37 s (a breakpoint): on N the constraint forces do no work, so
    E(t) - E(0) = integral of T u1 (the torque acts between ground and crank)."""
    mech, q0, u0 = fb[3], fb[4], fb[5]

    def step(t: float) -> float:
        return 0.0 if t < 0.37 else 0.23

    run = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"T": step}, breakpoints=[0.37],
                      rtol=1e-11, atol=1e-13, dt=2.5e-4)
    assert 0.37 in run.settings["breakpoints"]
    np.testing.assert_array_equal(run.inputs[:, 0], np.where(run.t < 0.37, 0.0, 0.23))
    energy = run.declared["energy"][:, 0]
    after = run.t >= 0.37  # T = 0 before the step: no work, the energy is constant
    work = np.zeros_like(run.t)
    work[after] = cumulative_simpson(run.inputs[after, 0] * run.u[after, 0], x=run.t[after],
                                     initial=0.0)
    # cumulative Simpson at 0.25 ms on a power of ~0.3 W varying on 0.1 s (the step sits on a
    # sample, each piece is smooth): quadrature error ~1e-11 J (~1e-9 at 1 ms); the
    # integration at rtol 1e-11 on rates up to ~5 rad/s: ~1e-10 J on E ~ 1 J (observed 3e-10)
    np.testing.assert_allclose(energy - energy[0], work, rtol=0, atol=1e-9)


def test_tracking_the_crank_angle_follows_its_poles(fb):
    """The crank angle q1 (relative degree 2, computed) tracks r(t) = 1.2 + 0.3 sin(2t):
    from a consistent start with e0 = q1(0) - r(0), de0 = u1(0) - r'(0) the error obeys
    e'' + 2a e' + a^2 e = 0 with a = 4.1 exactly (poles -4.1, -4.1)."""
    system, inputs, constants, mech, q0, u0 = fb
    q1 = system.q[0]

    def ref(t: float):
        return (np.array([1.2 + 0.3 * math.sin(2 * t)]), np.array([0.6 * math.cos(2 * t)]),
                np.array([-1.2 * math.sin(2 * t)]))

    ctrl = cc.Tracking(outputs=[q1], reference=ref, poles=[-4.1, -4.1])
    run = cc.simulate(mech, duration=1.5, q=q0, u=u0, controller=ctrl, rtol=1e-10, atol=1e-12)
    assert run.settings["relative_degrees"] == [2]
    e0 = q0[0] - 1.2
    de0 = u0[0] - 0.6
    law = double_pole_law(run.t, np.array([e0]), np.array([de0]), 4.1)
    # rtol 1e-10 on an angle ~1 rad: the tracking error is accurate to ~1e-9 rad
    np.testing.assert_allclose(run.tracking_error, law, rtol=0, atol=1e-8)
    np.testing.assert_allclose(run.outputs[:, 0], run.q[:, 0], atol=1e-15)


def test_tracking_refuses_a_mismatched_output_count(fb):
    system, inputs, constants, mech, q0, u0 = fb
    q1, q2, _ = system.q
    ctrl = cc.Tracking(outputs=[q1, q2], reference=[1.0, 1.0])
    with pytest.raises(ModelError, match=r"2 outputs for 1 inputs"):
        cc.simulate(mech, duration=0.1, q=q0, u=u0, controller=ctrl)


def test_tracking_refuses_a_reference_without_enough_derivatives(fb):
    system, inputs, constants, mech, q0, u0 = fb
    ctrl = cc.Tracking(outputs=[system.q[0]], reference=lambda t: ([1.0], [0.0]))
    with pytest.raises(ModelError, match=r"relative degrees \[2\].*first 2 derivatives"):
        cc.simulate(mech, duration=0.1, q=q0, u=u0, controller=ctrl)


@pytest.mark.parametrize(("kwargs", "pattern"), [
    ({}, r"give duration="),
    ({"duration": -1.0}, r"duration=-1.0"),
    ({"duration": 0.1, "method": "Euler"}, r"method='Euler'"),
    ({"duration": 0.1, "inputs": {"X": 1.0}}, r"'X' is not an input"),
    ({"duration": 0.1, "inputs": {"T": "a lot"}}, r"input T = 'a lot'"),
    ({"duration": 0.1, "inputs": {"T": 1.0}, "controller": "pid"}, r"not both"),
])
def test_simulate_refuses_bad_arguments_before_running(fb, kwargs, pattern):
    mech, q0, u0 = fb[3], fb[4], fb[5]
    with pytest.raises((ModelError, ScenarioError), match=pattern):
        cc.simulate(mech, q=q0, u=u0, **kwargs)


def test_wrong_state_length_is_refused(fb):
    mech = fb[3]
    with pytest.raises(ModelError, match=r"2 coordinates given, the mechanism has 3"):
        cc.simulate(mech, duration=0.1, q=[1.0, 2.0])


def test_a_closed_loop_of_another_mechanism_is_refused(fb):
    mech, q0, u0 = fb[3], fb[4], fb[5]
    from closedchain.simulation.core import build_closed_loop_for

    other = cc.robot_mechanism()
    robot_cl = build_closed_loop_for(other, other.default_state)
    with pytest.raises(ModelError, match=r"another mechanism"):
        cc.simulate(mech, duration=0.1, q=q0, u=u0, closed_loop=robot_cl)


def test_the_robot_through_the_general_core_is_its_scenario():
    """S2 as a scenario and as cc.simulate(robot_mechanism(), ...): the adapter only adds the
    robot's names, so the two runs agree to round-off."""
    mech = cc.robot_mechanism()
    scenario = cc.simulate("torque")
    q0, u0 = mech.split(mech.default_state)
    general = cc.simulate(mech, duration=0.6, q=q0, u=u0, inputs=[0.2, -0.1, 0.05])
    np.testing.assert_allclose(general.q, scenario.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(general.constraint_forces, scenario.F, rtol=0, atol=1e-10)
    assert general.stats["n_rhs_evaluations"] == scenario.stats["n_rhs_evaluations"]


def test_a_failed_run_keeps_its_partial_trajectory(fb):
    """The evaluation cap stops the run; what was integrated is kept."""
    mech, q0, u0 = fb[3], fb[4], fb[5]
    with pytest.raises(SimulationError) as err:  # CVODES checks the cap between pieces
        cc.simulate(mech, duration=2.0, q=q0, u=u0, max_rhs_evaluations=300,
                    breakpoints=[0.5, 1.0, 1.5])
    part = err.value.partial
    assert part is not None and 0 < part.t[-1] < 2.0
    assert part.summary()["status"] == "failed"


def test_a_closure_given_twice_is_refused():
    """The circle closure once holonomic and once as its own time derivative
    (x u_x + y u_y = 0, what sympy's velocity_constraints would hold): the Jacobian rows
    (x, y) and (x, y) are dependent at every state."""
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    system.add_nonholonomic_constraints(x * ux + y * uy)
    with pytest.raises(ModelError, match=r"repeat time derivatives of the holonomic ones"):
        cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, g: 9.8})


def test_a_hand_written_system_with_friction_sign_is_refused():
    """The issue's finding: sign() in a hand-written input-affine system gave a raw CasADi
    RuntimeError; it is a ModelError naming the expression."""
    x, v = sp.symbols("x v", real=True)
    with pytest.raises(ModelError, match=r"system: a: the non-smooth expression sign\(v\)"):
        InputAffineSystem.from_sympy([x, v], sp.Matrix([v, -0.3 * sp.sign(v)]),
                                     sp.Matrix([0, 1]), sp.zeros(2, 0), sp.Matrix([x]))


def test_the_papers_controller_is_one_instance_of_tracking():
    """S3 written with the general API on the robot's mechanism: outputs arm 1's tip and
    the sympy expression tau1 + tau2 + tau3 (relative degree 0, eq. 28), the same path
    and prestress step.  The tip's error law and the prestress are checked against their
    closed forms, and the run equals the scenario to integration round-off."""
    from closedchain.simulation.scenario import S3
    from closedchain.simulation.simulate import _prepare_run, robot_reference

    params = cc.default_parameters()
    mech = cc.robot_mechanism(params)
    prep = _prepare_run(params, S3, 1e-3, True)
    taus = [mech.symbol(f"tau{i}") for i in (1, 2, 3)]
    ctrl = cc.Tracking(outputs=["x_tcp", "y_tcp", taus[0] + taus[1] + taus[2]],
                       reference=robot_reference(prep.reference, prep.steps, 1),
                       breakpoints=[2.0, *prep.reference.breakpoints])
    q0, u0 = mech.split(prep.x0)
    # the reference is a Python function here: the default CVODES hands the run to
    # solve_ivp (a note says so); both runs below are DOP853 to compare to round-off
    run = cc.simulate(mech, duration=4.0, q=q0, u=u0, controller=ctrl, method="DOP853")
    assert run.settings["relative_degrees"] == [2, 2, 0]
    np.testing.assert_allclose(run.inputs.sum(axis=1), np.where(run.t >= 2.0, -10.0, 0.0),
                               atol=1e-9)
    e0 = run.outputs[0, :2] - prep.p_s
    law = double_pole_law(run.t, e0, np.zeros(2), 5.0)
    np.testing.assert_allclose(run.tracking_error[:, :2], law, atol=1e-8)
    scenario = cc.simulate("paper", params, method="DOP853")
    np.testing.assert_allclose(run.q, scenario.q, rtol=0, atol=1e-12)


def test_a_massless_body_is_refused_naming_its_speed():
    """The particle of the circle without mass: M = 0, no speed moves any mass."""
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    with pytest.raises(ModelError, match=r"mass matrix of the cut-open tree is singular "
                                         r"\(the speeds u_x, u_y move no mass\)"):
        cc.Mechanism.from_system(system, [force], {m: 0.0, length: 0.7, g: 9.8})


def test_unused_constants_are_ignored_repeated_ones_refused_a_single_input_accepted():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    zeta = sp.Symbol("zeta")  # one constants dict may serve several systems
    mech = cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, g: 9.8, zeta: 1.0,
                                                      "k_spring": 3.0})
    assert set(mech.parameters) == {"m", "L", "g"}
    with pytest.raises(ModelError, match=r"g is given twice"):
        cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, g: 9.8, "g": 1.0})
    mech = cc.Mechanism.from_system(system, force, {m: 1.3, length: 0.7, g: 9.8})
    assert mech.inputs == ("F",)


def test_an_input_function_that_fails_mid_run_stops_it_keeping_the_samples():
    system, (x, y, ux, uy, force, m, length, g, N, P) = particle_on_circle()
    mech = cc.Mechanism.from_system(system, [force], {m: 1.3, length: 0.7, g: 9.8})

    def push(t: float) -> float:
        if t > 0.2:
            raise RuntimeError("sensor lost")
        return 0.1

    with pytest.raises(SimulationError, match=r"input F: its function raised RuntimeError: "
                                              r"sensor lost at t = 0.2") as err:
        cc.simulate(mech, duration=0.5, q=[0.7, 0.0], u=[0.0, 0.3], inputs={force: push})
    assert err.value.partial is not None and 0.0 < err.value.partial.t[-1] <= 0.2


def test_consistent_state_from_a_guess_far_from_the_closure_stays_near_it(fb):
    """Damped Newton: from a guess 0.3 rad off in q2 and q3 the result closes the loop
    (numpy formula) and stays on the branch of the guess (within 0.5 rad)."""
    mech, q0 = fb[3], fb[4]
    guess = q0 + np.array([0.0, 0.3, -0.3])
    q, u = cc.consistent_state(mech, q=guess, keep=["q1"])
    l1, l2, l3, l4 = (VALUES[k] for k in ("l1", "l2", "l3", "l4"))
    th = np.cumsum(q)
    gap = (l1 + l2 * math.cos(th[0]) + l3 * math.cos(th[1]) + l4 * math.cos(th[2]),
           l2 * math.sin(th[0]) + l3 * math.sin(th[1]) + l4 * math.sin(th[2]))
    np.testing.assert_allclose(gap, 0.0, atol=1e-12)
    assert np.max(np.abs(q - guess)) < 0.5
    np.testing.assert_array_equal(u, 0.0)  # at rest: the speeds need no change


def test_the_robots_fast_reference_drive_fills_the_laws_layout():
    """The robot adapter fills w(t) in place (S3's hot path); it must equal the general
    tracking law's layout of the same reference (y, y', y'' per TCP coordinate, then y3)."""
    from closedchain.simulation.scenario import S3
    from closedchain.simulation.simulate import (
        RobotReferenceDrive,
        _prepare_run,
        build_closed_loop,
        robot_outputs,
        robot_reference,
    )

    params = cc.default_parameters()
    prep = _prepare_run(params, S3, 1e-3, True)
    cl = build_closed_loop(params, controller_outputs=robot_outputs(params))
    law = cl.tracking.with_reference(robot_reference(prep.reference, prep.steps, 1))
    fast = RobotReferenceDrive(prep.reference, prep.steps, cl.tracking.n_reference)
    for t in (0.0, 0.3, 1.1, 1.999, 2.0, 2.7, 3.5):
        np.testing.assert_array_equal(fast(t), law.reference_vector(t))
