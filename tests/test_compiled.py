"""The compiled integration path (CVODES on the compiled closed loop) and what feeds it.

Each check compares against an independent computation: the Python drives that the
solve_ivp path evaluates (the compiled drives are a second implementation of the same
formulas), solve_ivp's DOP853 at tight tolerance, closed-form invariants (energy, the
residuals of a consistent start), or CasADi's own virtual machine for the bulk loops.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest

import closedchain as cc
from closedchain.errors import SimulationError
from closedchain.simulation import compiled, loop_cache
from closedchain.simulation import integrate as integrate_mod
from closedchain.simulation import segments as seg_mod
from closedchain.simulation.drive import InputDrive, ReferenceDrive
from closedchain.simulation.scenario import get_scenario
from closedchain.simulation.simulate import RobotReferenceDrive, _prepare_run


# --------------------------------------------------------------------------- drives
def test_the_compiled_s3_reference_equals_the_python_one_in_every_segment():
    """w(t) of S3 (path of lines and an arc, quintic law, prestress step) from the CasADi
    expressions against RobotReferenceDrive's Python, inside and at both ends (left
    limit) of every segment."""
    params = cc.default_parameters()
    prep = _prepare_run(params, get_scenario("paper"), 1e-3, True)
    py = RobotReferenceDrive(prep.reference, prep.steps, 7)
    comp = py.compiled()
    breaks = [*prep.reference.breakpoints, *(t for t, _ in prep.steps)]
    segs = seg_mod.segments(4.0, 1e-3, breaks)
    assert len(segs) >= 6  # 0.5, two kinks, 2.0 (prestress), 3.0
    rng = np.random.default_rng(3)
    for seg in segs:
        times = np.r_[seg.ta + 1e-9, rng.uniform(seg.ta, seg.tb, 20), seg.tb]
        theta = comp.theta(seg)
        got = comp.values(times, np.repeat(theta[:, None], times.size, axis=1))
        want = np.array([py(seg.inside(t)).copy() for t in times])
        # positions ~0.3 m, speeds ~0.1 m/s, accelerations ~0.1 m/s^2: a few ulp
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
        # many samples at once: the drive's compiled C loop instead of CasADi's VM
        many = rng.uniform(seg.ta, seg.tb, compiled.NATIVE_DRIVE_MIN + 1)
        got_c = comp.values(many, np.repeat(theta[:, None], many.size, axis=1))
        want_c = np.array([py(seg.inside(t)).copy() for t in many])
        np.testing.assert_allclose(got_c, want_c, rtol=0, atol=1e-14)
    assert np.any(np.abs(got[:, 6]) == 10.0)  # the prestress step is in the last pieces


def test_a_traced_input_function_equals_the_function_and_branches_fall_back():
    smooth = [0.3, lambda t: 0.2 * np.sin(3.0 * t) + 0.1 * t**2]
    drive = InputDrive(smooth, ("a", "b"))
    comp = drive.compiled(seg_mod.segments(2.0, 0.1, [1.0]))
    assert comp is not None
    times = np.linspace(0.0, 2.0, 41)
    got = comp.values(times, np.zeros((0, times.size)))
    want = np.array([[0.3, 0.2 * math.sin(3.0 * t) + 0.1 * t * t] for t in times])
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=1e-15)
    # math.sin on a CasADi symbol gives nan, a branch on t raises: both stay Python
    for fn in (lambda t: math.sin(t), lambda t: 1.0 if t < 1.0 else 0.0):
        assert InputDrive([fn], ("a",)).compiled(seg_mod.segments(2.0, 0.1, [])) is None


def test_a_path_reference_of_a_tracking_law_compiles_like_its_python():
    """A general Tracking of the five-bar's TCP whose reference is a closedchain.Reference
    (path and quintic law): the law's reference vector w(t) from the CasADi expressions
    against TrackingLaw.reference_vector inside every segment; a set point is constant."""
    from closedchain.simulation.core import build_closed_loop_for

    p3 = cc.default_parameters()
    params = p3.with_changes(arms=p3.arms[:2])
    mech = cc.robot_mechanism(params)
    prep = _prepare_run(params, get_scenario("paper"), 1e-3, True)
    ctrl = cc.Tracking(outputs=["x_tcp", "y_tcp"], reference=[0.3, 0.2])
    cl = build_closed_loop_for(mech, prep.x0, controller=ctrl)
    law = cl.tracking.with_reference(prep.reference)
    comp = ReferenceDrive(law).compiled()
    segs = seg_mod.segments(4.0, 1e-3, prep.reference.breakpoints)
    for seg in segs:
        times = np.linspace(seg.ta, seg.tb, 9)[1:-1]
        got = comp.values(times, np.repeat(comp.theta(seg)[:, None], times.size, axis=1))
        want = np.array([law.reference_vector(t).copy() for t in times])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-14)
    sp = ReferenceDrive(cl.tracking).compiled()
    np.testing.assert_array_equal(sp.theta(segs[0]), cl.tracking.reference_vector(0.0))


# --------------------------------------------------------------------------- runs
@pytest.mark.parametrize("scenario", ["free", "torque", "paper"])
def test_cvodes_agrees_with_tight_dop853_on_s1_to_s3(scenario):
    """The default (CVODES, rtol 1e-12) against solve_ivp DOP853 at rtol 1e-12: the two
    integrators' errors are ~1e-12 on states of order 1 (the error dynamics are stable)."""
    res = cc.simulate(scenario)
    ref = cc.simulate(scenario, method="DOP853", rtol=1e-12, atol=1e-14)
    assert "SUNDIALS" in res.settings["integrator"] and not res.settings["notes"]
    np.testing.assert_array_equal(res.t, ref.t)
    assert np.max(np.abs(res.q - ref.q)) <= 1e-9
    assert np.max(np.abs(res.tcp - ref.tcp)) <= 1e-10
    assert np.max(np.abs(res.tau - ref.tau)) <= 1e-7 * max(1.0, np.max(np.abs(ref.tau)))
    assert np.max(np.abs(res.F - ref.F)) <= 1e-7 * max(1.0, np.max(np.abs(ref.F)))


@pytest.mark.parametrize("method,rtol", [("CVODES", 1e-13), ("DOP853", 1e-12)])
def test_s1_energy_drift_at_tight_tolerance(method, rtol):
    """S1 conserves the kinetic energy: drift <= 1e-12 (observed: CVODES 7.9e-13, DOP853
    ~2e-15) and the residuals stay below 1e-13 m."""
    res = cc.simulate("free", method=method, rtol=rtol, atol=rtol * 1e-2)
    assert res.energy_drift_rel <= 1e-12
    assert res.max_constraint_residual <= 1e-13


def test_a_1000_s_free_run_keeps_the_residuals_at_round_off():
    """1000 s of S1 (about 300 000 evaluations) at the default tolerances: the coupling
    poles keep |c| at the integrator's error level (observed 3.5e-13 m) for the whole run."""
    s1 = get_scenario("free")
    res = cc.simulate(dataclasses.replace(s1, duration=1000.0), dt=0.5)
    assert res.t[-1] == 1000.0 and res.t.size == 2001
    assert np.max(np.abs(res.c)) <= 1e-12
    assert res.energy_drift_rel <= 1e-7  # 1000 s of Adams' error, observed 1.4e-9


def test_long_segments_in_chunks_give_the_same_run(monkeypatch):
    ref = cc.simulate("torque")
    monkeypatch.setattr(compiled, "CHUNK_SAMPLES", 97)
    loop_cache.clear()
    res = cc.simulate("torque")
    np.testing.assert_array_equal(res.t, ref.t)
    # each chunk restarts CVODES (order 1, small steps): agreement to the tolerance
    assert np.max(np.abs(res.q - ref.q)) <= 1e-10


def test_repeated_calls_reuse_the_closed_loop_and_give_identical_runs():
    loop_cache.clear()
    first = cc.simulate("torque")
    again = cc.simulate("torque")
    assert first.settings["closed_loop"] == "built" and again.settings["closed_loop"] == "reused"
    assert again.stats["build_time_s"] < first.stats["build_time_s"]
    np.testing.assert_array_equal(first.q, again.q)
    np.testing.assert_array_equal(first.F, again.F)
    other = cc.default_parameters().with_changes(tcp_mass=0.8)
    third = cc.simulate("torque", other)
    assert third.settings["closed_loop"] == "built"
    assert np.max(np.abs(third.q - first.q)) > 1e-4  # another robot moves otherwise


def test_near_singular_hands_the_segment_to_solve_ivp(monkeypatch):
    """The health quadrature sees the threshold crossed: solve_ivp's terminal event then
    gives the exact stop time, the partial run and the note."""
    monkeypatch.setattr(integrate_mod, "HEALTH_MIN", 0.22)  # S3 dips to 0.212
    with pytest.raises(SimulationError, match="near-singular configuration") as err:
        cc.simulate("paper")
    part = err.value.partial
    assert any("handed" in n for n in part.settings["notes"])
    assert "solve_ivp DOP853" in part.settings["integrator"]
    assert 0.0 < part.t[-1] < 4.0
    assert np.all(part.health >= 0.22 - 1e-12)  # every kept sample is before the stop


def test_the_evaluation_cap_stops_a_cvodes_run_with_the_total_cap_in_the_message():
    with pytest.raises(SimulationError, match="after 300 right-hand-side evaluations") as err:
        cc.simulate("paper", max_rhs_evaluations=300)
    assert err.value.partial is not None and err.value.partial.t[-1] < 4.0
    # the chunk CVODES finished stays; no second integrator re-runs it up to the cap
    assert err.value.partial.t[-1] > 0.45
    assert "solve_ivp" not in err.value.partial.settings["integrator"]


def test_without_a_compiler_cvodes_runs_on_casadis_vm(monkeypatch):
    """CLOSEDCHAIN_NO_COMPILE: every function is CasADi's VM; the same run results."""
    ref = cc.simulate("torque")
    monkeypatch.setenv("CLOSEDCHAIN_NO_COMPILE", "1")
    loop_cache.clear()
    res = cc.simulate("torque")
    assert res.trajectory.samples.cl.library is None
    np.testing.assert_allclose(res.q, ref.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.F, ref.F, rtol=0, atol=1e-9)
    loop_cache.clear()


def test_the_bulk_loop_equals_casadis_own_evaluation():
    """<name>_bulk over random points, parameters given once (stride 0), against CasADi's VM
    evaluation of the same SX function point by point."""
    res = cc.simulate("torque")
    cl = res.trajectory.samples.cl
    fun = cl.compiled["cc_drive_out"]
    rng = np.random.default_rng(0)
    x = res.x[::50] + 1e-3 * rng.standard_normal(res.x[::50].shape)
    u = rng.standard_normal((x.shape[0], cl.drive_size))
    got = fun.many([x, u, *([None] * len(cl.fixed))], dict(cl.fixed))
    sx = fun.function
    fixed = [np.asarray(cl.fixed[i], float) for i in sorted(cl.fixed)]
    want = np.array([np.array(sx(xk, uk, *fixed)).ravel() for xk, uk in zip(x, u, strict=True)])
    np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-13)


def test_python_inputs_on_cvodes_run_on_solve_ivp_with_a_note():
    from closedchain.examples import four_bar

    mech = four_bar.mechanism()
    q0, u0 = four_bar.start(mech)

    def torque(t):
        return 0.1 if t < 0.5 else -0.1  # branches on t: not traceable

    run = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"T": torque}, breakpoints=[0.5])
    assert "DOP853" in run.settings["integrator"] and run.settings["notes"]
    same = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"T": torque}, breakpoints=[0.5],
                       method="DOP853", rtol=run.settings["rtol"], atol=run.settings["atol"])
    np.testing.assert_array_equal(run.x, same.x)
    # CVODES-BDF's stand-in is implicit too: Radau, on the compiled Jacobian
    stiff = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"T": torque},
                        breakpoints=[0.5], method="CVODES-BDF", rtol=1e-9, atol=1e-11)
    assert "Radau" in stiff.settings["integrator"]
    np.testing.assert_allclose(stiff.x, same.x, rtol=0, atol=1e-6)
    # the traceable form of a smooth torque does run on CVODES
    smooth = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"T": lambda t: np.sin(t)})
    assert "SUNDIALS" in smooth.settings["integrator"]
    np.testing.assert_allclose(smooth.inputs[:, 0], np.sin(smooth.t), rtol=0, atol=1e-15)


def test_compiled_drive_functions_are_shared_by_kind():
    a = compiled.constant_drive(np.array([1.0, 2.0]))
    b = compiled.constant_drive(np.array([3.0, 4.0]))
    assert a.fn is b.fn and a.key == b.key
    t = ca.SX.sym("t")
    assert compiled.traced_drive([ca.sin(t)]).key != compiled.traced_drive([ca.cos(t)]).key


@pytest.mark.parametrize("scenario", ["torque", "paper"])
def test_other_parameter_values_reuse_the_compiled_library(scenario):
    """The parameters (and the rows' sizes on N of the health watch) are inputs of the
    compiled code, not constants in it: a study over the robot's values compiles once.
    Each closed loop still uses its own values: its health at home is 1 and its start
    residual small, and the two runs differ."""
    from closedchain.simulation.simulate import build_closed_loop, robot_outputs

    p1 = cc.default_parameters()
    arms = tuple(dataclasses.replace(a, lengths=(a.lengths[0] * 1.03, a.lengths[1]))
                 for a in p1.arms)
    p2 = p1.with_changes(tcp_mass=0.77, arms=arms)
    outs = [robot_outputs(p, None) if scenario == "paper" else None for p in (p1, p2)]
    cl1 = build_closed_loop(p1, controller_outputs=outs[0])
    cl2 = build_closed_loop(p2, controller_outputs=outs[1])
    assert cl1.library is not None and cl1.library == cl2.library
    assert not np.array_equal(cl1.fixed[2], cl2.fixed[2])  # p: the values differ
    r1, r2 = cc.simulate(scenario, p1, dt=0.01), cc.simulate(scenario, p2, dt=0.01)
    assert not np.allclose(r1.F, r2.F)
    assert r2.max_constraint_residual < 1e-5
