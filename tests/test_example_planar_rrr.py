"""The planar 3-RRR robot and its redundantly actuated 4-arm variant, checked independently.

References used (none of them is closedchain's own pipeline):

* sympy's closure expressions, lambdified, for the inverse kinematics and the
  residual law (``c' = (dc/dq) u`` since the kinematic equations are ``q' = u``);
* ``conftest.sympy_reduced_ode`` (sympy's reduced Kane equations, ``x, y, phi``
  independent) for the free motion, ``conftest.sympy_saddle_point`` (KKT solve
  of sympy's unconstrained equations) for the multipliers;
* closed-form error laws (``conftest.double_pole_law``);
* a hand derivation of the torque-to-platform statics (below), in numpy.

Statics of arm ``i`` (2-D cross product ``a x b = a_x b_y - a_y b_x``): with
the base ``B``, elbow ``E``, joint point ``C`` on the platform (centre ``p``)
and ``e = (C - E) / l2``, a virtual platform motion ``(dp, dphi)`` moves ``C`` by
``dC = dp + dphi z x (C - p)``; the passive link keeps its length, so
``e . dC = e . dE = dth (E - B) x e``.  Hence ``dth_i = W_i . (dp, dphi)`` with
``W_i = (e, (C - p) x e) / ((E - B) x e)``: the torques act on the platform's
coordinates through ``W^T tau``, and torques in the null space of ``W`` (3 x 4
for four arms) move nothing -- the prestress.
"""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from conftest import double_pole_law, sympy_reduced_ode, sympy_saddle_point
from scipy.integrate import solve_ivp

import closedchain as cc
from closedchain.errors import SimulationError
from closedchain.examples import planar_3rrr as ex3
from closedchain.examples import planar_4rrr as ex4

#: parameters other than the defaults (m, kg, kg m^2)
ALT = {"R": 0.31, "rp": 0.083, "l1": 0.19, "l2": 0.21, "m1": 0.57, "m2": 0.39,
       "mp": 1.13, "Ip": 0.0031}


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def mech3():
    return ex3.mechanism()


@pytest.fixture(scope="module")
def mech3_alt():
    return ex3.mechanism(**ALT)


@pytest.fixture(scope="module")
def mech4():
    return ex4.mechanism()


@pytest.fixture(scope="module")
def tracking3(mech3, tmp_path_factory):
    """The 3-arm default run (the tracking run), saved to files."""
    out = tmp_path_factory.mktemp("planar_3rrr")
    traj = ex3.run(mech3)
    traj.save(out)
    return traj, out


@pytest.fixture(scope="module")
def prestress_runs(mech4):
    """The 4-arm default run (prestress step) and the same run without the step."""
    return ex4.run(mech4), ex4.run(mech4, prestress=0.0)


def _closure_functions(n_arms: int, values: dict):
    """Lambdified sympy closures c(q) and their Jacobian dc/dq (mechanism coordinate order)."""
    import sympy as sp

    system, _, constants = ex3.rrr_system(n_arms, **values)
    c = sp.Matrix(system.holonomic_constraints).xreplace(constants)
    q = list(system.q)
    f_c = sp.lambdify([q], c, modules="numpy")
    f_j = sp.lambdify([q], c.jacobian(q), modules="numpy")
    return (lambda qv: np.asarray(f_c(list(qv)), float).ravel(),
            lambda qv: np.asarray(f_j(list(qv)), float))


def _statics(q: np.ndarray, n_arms: int, values: dict) -> np.ndarray:
    """``W`` (3 x n): row i of ``W^T`` maps (dx, dy, dphi) to dth_i (module docstring)."""
    v = {**ex3.DEFAULTS, **values}
    x, y, phi = q[2 * n_arms + 1], q[2 * n_arms + 2], q[2 * n_arms]
    p = np.array([x, y])
    cols = []
    for i, a in enumerate(ex3.azimuths(n_arms)):
        th = q[2 * i]
        b = v["R"] * np.array([math.cos(a), math.sin(a)])
        e_pt = b + v["l1"] * np.array([math.cos(th), math.sin(th)])
        c_pt = p + v["rp"] * np.array([math.cos(a + phi), math.sin(a + phi)])
        e = (c_pt - e_pt) / v["l2"]
        r = c_pt - p
        h = (e_pt - b)[0] * e[1] - (e_pt - b)[1] * e[0]
        cols.append(np.array([e[0], e[1], r[0] * e[1] - r[1] * e[0]]) / h)
    return np.array(cols).T


# ------------------------------------------------------------------ analysis
@pytest.mark.parametrize(("variant", "n_inputs"), [("mech3", 3), ("mech4", 4)])
def test_analyze(variant, n_inputs, request):
    mech = request.getfixturevalue(variant)
    module = ex3 if n_inputs == 3 else ex4
    n = n_inputs
    assert mech.n_coordinates == 2 * n + 3 and mech.n_constraints == 2 * n
    q0, u0 = module.start(mech)
    rep = cc.analyze(mech, q0, u0)
    assert rep.regular
    assert rep.cda.manifold_dim == 6 and rep.cda.dof == 3
    assert rep.cda.free_inputs == n_inputs
    assert rep.cda.n_redundant_constraints == 0
    assert rep.to_dict()["state_dim"] == 2 * (2 * n + 3)


# ------------------------------------------------------------------ inverse kinematics
@pytest.mark.parametrize(("n_arms", "values"), [(3, ALT), (4, {})])
def test_inverse_kinematics_closes_the_loops(n_arms, values):
    """sympy's closure expressions vanish at the numpy inverse kinematics, elbows as chosen."""
    c_of, _ = _closure_functions(n_arms, values)
    rng = np.random.default_rng(7)
    patterns = [(1,) * n_arms, (-1,) * n_arms, tuple(rng.choice([-1, 1], n_arms))]
    for elbows in patterns:
        for _ in range(3):
            pose = np.r_[rng.uniform(-0.03, 0.03, 2), rng.uniform(-0.4, 0.4)]
            arms = ex3.inverse_kinematics(pose, n_arms, elbows, **values)
            q = np.r_[arms, pose[2], pose[0], pose[1]]  # coordinate order: arms, phi, x, y
            # round-off: lengths ~0.3 m, a few trigonometric evaluations -> ~1e-16 m each
            assert np.max(np.abs(c_of(q))) < 1e-13
            assert np.all(np.sign(arms[1::2]) == np.sign(elbows))
    with pytest.raises(ValueError, match="cannot reach"):
        ex3.inverse_kinematics((0.5, 0.0, 0.0), n_arms, **values)


# ------------------------------------------------------------------ free motion
def test_free_motion_matches_sympy_reduced_kane(mech3_alt):
    """Zero torques from a moving consistent start (non-default parameters)."""
    mech = mech3_alt
    q0, u0 = ex3.pose_state(mech, (0.011, -0.007, 0.05), (0.08, -0.05, 0.9), **ALT)
    duration = 0.5
    run = cc.simulate(mech, duration=duration, q=q0, u=u0, dt=0.01)  # CVODES, rtol 1e-11
    # the residuals: a consistent start stays on N up to round-off of the closures
    # (lengths ~0.3 m: ~1e-16 m per evaluation) and the integrator's error, which the
    # coupling poles damp: a few atol = 1e-13 m; 1e-12 leaves a margin
    assert np.max(np.abs(run.residuals)) < 1e-12
    # kinetic energy: no gravity, no input, so it is the conserved energy; the integrator's
    # relative local error is <= rtol = 1e-11 per step over ~100 steps -> <= 1e-8
    ke = run.declared["kinetic_energy"][:, 0]
    assert ke[0] > 1e-3
    assert np.ptp(ke) / ke[0] < 1e-8

    system, inputs, constants = ex3.rrr_system(3, **ALT)
    q, u = list(system.q), list(system.u)
    rhs, states = sympy_reduced_ode(system, q[6:], q[:6], u[6:], u[:6], constants, inputs)
    names = [str(s).replace("(t)", "") for s in states]
    order = [mech.state_names.index(nm) for nm in names]
    x0 = np.r_[q0, u0][order]
    ref = solve_ivp(lambda t, x: rhs(t, x, [0.0, 0.0, 0.0]), (0.0, duration), x0,
                    method="DOP853", rtol=1e-12, atol=1e-14, t_eval=run.t)
    assert ref.success
    # the motion is non-trivial: the platform turns by > 0.4 rad and its speed changes
    assert np.ptp(run.q[:, mech.coordinates.index("phi")]) > 0.4
    assert np.ptp(run.u[:, mech.speeds.index("vx")]) > 1e-3
    # both integrations at rtol <= 1e-11 of states ~1 (rad, rad/s): agreement <= 1e-7 (brief)
    err = np.max(np.abs(ref.y.T - run.x[:, order]))
    assert err < 1e-7


# ------------------------------------------------------------------ multipliers
@pytest.mark.parametrize("variant", ["3", "4"])
def test_multipliers_match_saddle_point(variant, tracking3, prestress_runs):
    """lambda of the tracking runs (torques acting) vs the KKT solve of sympy's equations."""
    traj = tracking3[0] if variant == "3" else prestress_runs[0]
    n_arms = int(variant)
    system, inputs, constants = ex3.rrr_system(n_arms)
    solve = sympy_saddle_point(system, constants, inputs)
    picks = np.linspace(0, traj.t.size - 1, 7).astype(int)
    lam_max = np.max(np.abs(traj.constraint_forces[picks]))
    assert lam_max > 1e-2 and np.max(np.abs(traj.inputs[picks])) > 1e-2  # forces act
    for k in picks:
        _, lam = solve(traj.q[k], traj.u[k], traj.inputs[k])
        # same linear system at the same state up to the coupling feedback's share, which
        # vanishes on N: |c| ~ 1e-11 m times 625 s^-2 times effective masses ~1 kg -> ~1e-8 N;
        # 1e-7 N is that bound with margin (forces ~0.1-10 N)
        assert np.max(np.abs(lam - traj.constraint_forces[k])) < 1e-7


# ------------------------------------------------------------------ inconsistent start
def test_residuals_follow_the_coupling_law(mech3_alt):
    """Off N, every position residual obeys c'' + 50 c' + 625 c = 0."""
    mech = mech3_alt
    q0, u0 = ex3.pose_state(mech, (0.004, 0.009, -0.06), (-0.03, 0.02, 0.3), **ALT)
    rng = np.random.default_rng(3)
    q_bad = q0 + np.r_[rng.uniform(-0.02, 0.02, 6), 0.0, 0.0, 0.0]
    u_bad = u0 + np.r_[rng.uniform(-0.3, 0.3, 6), 0.0, 0.0, 0.0]
    run = cc.simulate(mech, duration=0.6, q=q_bad, u=u_bad, rtol=1e-10, atol=1e-12, dt=0.005,
                      inputs={"T1": 0.013, "T2": -0.021, "T3": 0.017})
    c_of, j_of = _closure_functions(3, ALT)
    c0 = c_of(q_bad)
    dc0 = j_of(q_bad) @ u_bad  # q' = u
    assert np.max(np.abs(c0)) > 1e-3
    law = double_pole_law(run.t, c0, dc0, 25.0)
    # the residual is a function of the integrated state: its error is |dc/dq| (<= ~0.4 m)
    # times the state error (~rtol * 1 rad accumulated over ~300 steps ~ 3e-8) -> 1e-8 m
    assert np.max(np.abs(run.residuals - law)) < 1e-8
    assert np.max(np.abs(run.residuals[-1])) < 1e-5  # and it has died out


# ------------------------------------------------------------------ tracking (3 arms)
def _path_end(start, line, arc):
    """The end point of a line (length, heading) followed by a left arc (radius, angle)."""
    (length, h), (r, ang) = line, arc
    p1 = np.asarray(start) + length * np.array([math.cos(h), math.sin(h)])
    centre = p1 + r * np.array([-math.sin(h), math.cos(h)])
    return centre + r * np.array([math.sin(h + ang), -math.cos(h + ang)])


def test_tracking_errors_follow_the_design_law(tracking3):
    traj, out = tracking3
    e = traj.tracking_error
    assert traj.output_names == ("x", "y", "phi")
    assert np.allclose(e[0], ex3.START_OFFSET, rtol=0, atol=1e-15)
    # the start is at rest and the reference rests until T0 > 0: e'(0) = 0
    law = double_pole_law(traj.t, e[0], np.zeros(3), 5.0)
    # integration at rtol 1e-9: local error ~1e-9 * |state| (<= 0.3 rad for phi, 0.05 m for
    # x, y) per step, ~300 steps -> <= 1e-7 accumulated; the law itself is exact on N
    assert np.max(np.abs(e - law)) < 1e-7
    # the reference really moves: the path is ~7 cm long, the rotation 15 degrees
    assert np.ptp(traj.references[:, 0]) > 0.03 and np.ptp(traj.references[:, 2]) > 0.25

    # end pose: hand-computed end of the path, the final orientation, the law's remainder
    end = np.r_[_path_end(ex3.PATH_START, ex3.LINE, ex3.ARC), ex3.ROTATION]
    t_end = traj.t[-1]
    remainder = law[-1]  # (e0 + 5 e0 t) exp(-5 t) at t = 3 s: ~1.5e-7 for phi
    assert np.max(np.abs(remainder)) < 2e-7
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    last = rows[-1]
    assert float(last["t"]) == pytest.approx(t_end, abs=1e-12)
    got = np.array([float(last["x"]), float(last["y"]), float(last["phi"])])
    assert np.max(np.abs(got - end - remainder)) < 1e-7  # the tolerance above
    assert np.max(np.abs(got - end)) < 1e-6  # the platform has arrived


# ------------------------------------------------------------------ prestress (4 arms)
def test_prestress_is_commanded_and_internal(prestress_runs, mech4):
    run, run0 = prestress_runs
    t = run.t
    assert run.output_names == ("x", "y", "phi", "prestress")
    total = run.inputs.sum(axis=1)
    step = np.where(t < ex4.T_STEP, 0.0, ex4.PRESTRESS)
    away = np.abs(t - ex4.T_STEP) > 1e-9  # the sample at the step itself may be either side
    # round-off: the controller solves a 4 x 4 system (condition ~1e2) for torques ~3 N m
    assert np.max(np.abs(total - run.references[:, 3])) < 1e-10
    assert np.max(np.abs(total[away] - step[away])) < 1e-10
    assert np.max(np.abs(run0.inputs.sum(axis=1))) < 1e-10

    # the motion (platform and arm angles, all speeds) is the same with and without the
    # step: each run's accumulated integration error is <= ~1e-8 (rtol 1e-9, ~300 steps,
    # states ~3 rad), so their difference <= 1e-7
    assert np.max(np.abs(run.x - run0.x)) < 1e-7
    # ... while the torques change markedly after the step (and not before it)
    d_tau = run.inputs - run0.inputs
    after = t > ex4.T_STEP + 1e-9
    assert np.max(np.abs(d_tau[t < ex4.T_STEP - 1e-9])) < 1e-9
    assert np.min(np.max(np.abs(d_tau[after]), axis=1)) > 0.5

    # the torque change is the internal torque of the hand-derived statics: in the null
    # space of W and summing to the prestress; the states of both runs agree to 1e-7, so the
    # exact null direction is met to ~cond(W) * 1e-7 -> 1e-5 N m
    for k in np.flatnonzero(after)[::40]:
        w = _statics(run.q[k], 4, {})
        null = np.linalg.svd(w)[2][-1]
        expected = ex4.PRESTRESS * null / null.sum()
        assert np.max(np.abs(d_tau[k] - expected)) < 1e-5


def test_prestress_singular_at_zero_orientation(mech4):
    """phi = 0 is a prestress singularity (planar_4rrr docstring): the run refuses it."""
    pose = (0.013, -0.006, 0.0)
    q0, u0 = ex3.pose_state(mech4, pose, elbows=ex4.ELBOWS)
    # the statics: the null vector of W is orthogonal to (1, 1, 1, 1) -> sum 0 (round-off)
    null = np.linalg.svd(_statics(q0, 4, {}))[2][-1]
    assert abs(null.sum()) < 1e-12
    ctrl = cc.Tracking(outputs=[*ex3.pose_outputs(mech4), ex4.prestress_output(mech4)],
                       reference=[*pose, -1.0])
    with pytest.raises(SimulationError, match="decoupling matrix"):
        cc.simulate(mech4, duration=0.2, q=q0, u=u0, controller=ctrl)
