"""The knife-edge (sled) example against hand derivations and sympy.

Hand derivation.  Write the velocity of the contact (= mass centre) ``P`` in
the body frame, ``u = v b_x + s b_y`` with ``b_x = (cos th, sin th)``,
``b_y = (-sin th, cos th)``; the closure is ``s = -u_x sin th + u_y cos th = 0``,
its Jacobian in the speeds ``G = [-sin th, cos th, 0]`` (so ``G^T lambda`` is a
force ``lambda b_y`` at ``P``).  On N (``s = 0``) the acceleration of ``P`` is
``v' b_x + v omega b_y``, so Newton and Euler give

    m v' = F,        m v omega = lambda,        I omega' = T

(the blade force acts at the mass centre: no moment).  Hence

* F = T = 0: ``v, omega`` constant, ``th = th0 + omega t`` and ``P`` runs on a
  circle of radius ``R = v / omega``::

      x = x0 + R (sin th - sin th0),   y = y0 - R (cos th - cos th0)

  with the kinetic energy ``m v^2 / 2 + I omega^2 / 2`` constant;
* constant F, T: ``omega = omega0 + T t / I``, ``th = th0 + omega0 t + T t^2 / (2 I)``,
  ``v = v0 + F t / m``, and ``x' = v cos th, y' = v sin th`` (integrated here
  with scipy: the Fresnel-type integrals have no elementary form);
* counting: 6 states, one velocity-level closure whose force enters its first
  derivative: one restriction, dim N = 5, 3 - 1 = 2 independent speeds, and the
  configuration space keeps its 3 dimensions.

The parameters of most tests are *not* the example's defaults.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import single_pole_law, sympy_reduced_ode, sympy_saddle_point
from scipy.integrate import solve_ivp

import closedchain as cc
from closedchain.examples import knife_edge as ke

PARAMS = {"m": 1.13, "I": 0.057}
RTOL, ATOL = 1e-10, 1e-12
POLE = 25.0


def on_n(theta: float, v: float, omega: float, x: float = 0.0, y: float = 0.0
         ) -> tuple[list[float], list[float]]:
    """``(q, u)`` of a state on N: forward speed ``v`` along the heading, no slip."""
    return [x, y, theta], [v * math.cos(theta), v * math.sin(theta), omega]


def slip(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The closure ``-u_x sin th + u_y cos th``, one value per row."""
    q, u = np.atleast_2d(q), np.atleast_2d(u)
    return -u[:, 0] * np.sin(q[:, 2]) + u[:, 1] * np.cos(q[:, 2])


def forward(q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The forward speed ``v = u_x cos th + u_y sin th``."""
    q, u = np.atleast_2d(q), np.atleast_2d(u)
    return u[:, 0] * np.cos(q[:, 2]) + u[:, 1] * np.sin(q[:, 2])


def kinetic(p: dict, u: np.ndarray) -> np.ndarray:
    u = np.atleast_2d(u)
    return 0.5 * p["m"] * (u[:, 0] ** 2 + u[:, 1] ** 2) + 0.5 * p["I"] * u[:, 2] ** 2


def global_error_bound(run, scale: float) -> float:
    """A bound on the global error of a quantity ``scale``-Lipschitz in ``|x|``-sized states.

    An adaptive Runge-Kutta step keeps its local error estimate below
    ``rtol |x| + atol``; over ``n`` steps (DOP853: 12 rhs evaluations each) the
    errors add up to at most ``n`` times that, and a factor 10 covers the estimate
    being an estimate rather than a bound.
    """
    n_steps = run.summary()["n_rhs_evaluations"] / 12
    return 10.0 * n_steps * (RTOL * scale + ATOL)


@pytest.fixture(scope="module")
def mech():
    return ke.mechanism(**PARAMS)


@pytest.fixture(scope="module")
def free_run(mech):
    """F = T = 0 from a consistent start: 0.83 m/s forward, turning at 1.37 rad/s, 2 s."""
    q0, u0 = on_n(0.52, 0.83, 1.37, x=0.21, y=-0.14)
    q0, u0 = cc.consistent_state(mech, q=q0, u=u0, keep=["x", "y", "theta", "omega"])
    return cc.simulate(mech, duration=2.0, q=q0, u=u0, rtol=RTOL, atol=ATOL, dt=1e-2)


@pytest.fixture(scope="module")
def pushed_run(mech):
    """Constant F = 0.47 N and T = 0.031 N m from a consistent start, 1.5 s."""
    q0, u0 = on_n(-0.38, 0.61, -0.72, x=-0.09, y=0.33)
    return cc.simulate(mech, duration=1.5, q=q0, u=u0, inputs={"F": 0.47, "T": 0.031},
                       rtol=RTOL, atol=ATOL, dt=1e-2)


def test_structure_and_analysis(mech):
    assert mech.coordinates == ("x", "y", "theta")
    assert mech.speeds == ("u_x", "u_y", "omega")
    assert mech.constraints == ("nh1",)
    assert mech.constraint_levels == ("velocity",)
    assert mech.inputs == ("F", "T")
    q0, u0 = ke.start(mech)
    assert abs(slip(q0, u0)[0]) < 1e-12
    assert forward(q0, u0)[0] == pytest.approx(ke.START_SPEED, abs=1e-12)
    assert u0[2] == ke.START_TURN_RATE and q0[2] == ke.START_HEADING
    rep = cc.analyze(mech, q0, u0)
    d = rep.to_dict()
    assert rep.regular
    assert d["dof"] == 2
    assert d["configuration_dim"] == 3
    assert (d["manifold_dim"], d["state_dim"], d["n_restrictions"]) == (5, 6, 1)
    assert d["n_redundant_constraints"] == 0


def test_free_motion_is_a_circle(free_run):
    run = free_run
    t = run.t
    th0, v, om = 0.52, 0.83, 1.37
    radius = v / om
    th = th0 + om * t
    x = 0.21 + radius * (np.sin(th) - math.sin(th0))
    y = -0.14 - radius * (np.cos(th) - math.cos(th0))
    # DOP853 at rtol 1e-10 over 2 s (2.7 rad of heading): the global error is a few rtol
    # times the state scale (~1); 1e-7 m (the brief's bound) leaves a wide margin
    assert np.max(np.abs(run.q[:, 0] - x)) < 1e-7
    assert np.max(np.abs(run.q[:, 1] - y)) < 1e-7
    assert np.max(np.abs(run.q[:, 2] - th)) < 1e-7
    assert np.max(np.abs(forward(run.q, run.u) - v)) < 1e-7
    assert np.max(np.abs(run.u[:, 2] - om)) < 1e-7
    # the distance to the circle's centre stays R (a direct look at the circle)
    cx, cy = 0.21 - radius * math.sin(th0), -0.14 + radius * math.cos(th0)
    assert np.max(np.abs(np.hypot(run.q[:, 0] - cx, run.q[:, 1] - cy) - radius)) < 1e-7
    # the blade's lateral force is the centripetal force m v omega; along the run the
    # coupling adds m 25 c with the slip c ~ 1e-10 m/s (integration error): ~3e-9 N
    assert np.max(np.abs(run.constraint_forces[:, 0] - PARAMS["m"] * v * om)) < 1e-7


def test_kinetic_energy_conserved_without_inputs(free_run):
    run = free_run
    kin = kinetic(PARAMS, run.u)
    np.testing.assert_allclose(run.declared["kinetic_energy"][:, 0], kin, rtol=0, atol=1e-14)
    # the blade force (along b_y, perpendicular to the velocity on N) does no work; what
    # is left is the integrator's global error on a quantity of the size of the energy
    # (global_error_bound: ~4e-8 J here; measured 1e-12 J)
    assert np.ptp(kin) < global_error_bound(run, kin[0]), np.ptp(kin)
    # the energy split between translation and rotation is fixed too (v, omega constant),
    # while the velocity components swing: the energy is not conserved trivially
    assert np.ptp(run.u[:, 0]) > 0.5


def test_constant_force_and_torque_minimal_ode(mech, pushed_run):
    run = pushed_run
    m, inertia = PARAMS["m"], PARAMS["I"]
    f, tq = 0.47, 0.031
    th0, v0, om0, x0, y0 = -0.38, 0.61, -0.72, -0.09, 0.33

    def minimal(t, z):  # z = (x, y, theta, v, omega): the hand-derived reduced ODE
        return [z[3] * math.cos(z[2]), z[3] * math.sin(z[2]), z[4], f / m, tq / inertia]

    ref = solve_ivp(minimal, (0.0, run.t[-1]), [x0, y0, th0, v0, om0], method="DOP853",
                    rtol=1e-12, atol=1e-12, t_eval=run.t)
    assert ref.success
    t = run.t
    # closed forms of theta, omega and v; the quadrature for x, y.  Tolerance: rtol 1e-10
    # over 1.5 s, states ~1, global error a few rtol: 1e-7 (the brief's bound)
    np.testing.assert_allclose(run.q[:, 2], th0 + om0 * t + tq * t**2 / (2 * inertia),
                               rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.u[:, 2], om0 + tq * t / inertia, rtol=0, atol=1e-7)
    np.testing.assert_allclose(forward(run.q, run.u), v0 + f * t / m, rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.q[:, 0], ref.y[0], rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.q[:, 1], ref.y[1], rtol=0, atol=1e-7)
    # the heading turned from -0.38 rad through a minimum and back up (omega changes sign)
    assert run.u[0, 2] < 0 < run.u[-1, 2]
    # the multiplier is the centripetal force m v omega (the same 1e-7 on v, omega ~ 1;
    # the coupling's m 25 c adds ~1e-9 N for the slip c ~ 3e-11 m/s along the run)
    lam = m * (v0 + f * t / m) * (om0 + tq * t / inertia)
    np.testing.assert_allclose(run.constraint_forces[:, 0], lam, rtol=0, atol=1e-7)


def test_multiplier_matches_saddle_point(mech, pushed_run):
    sys_, inputs, constants = ke.system(**PARAMS)
    kkt = sympy_saddle_point(sys_, constants, inputs)
    samples = []
    for theta, v, om, f, tq in [(0.2, 0.9, 1.1, 0.0, 0.0), (2.7, -0.4, 0.35, 1.2, -0.05),
                                (-1.9, 1.6, -2.2, -0.3, 0.4), (4.1, 0.05, 3.3, 0.8, 0.0)]:
        q, u = on_n(theta, v, om)
        one = cc.simulate(mech, duration=1e-3, q=q, u=u, inputs={"F": f, "T": tq}, dt=1e-3)
        samples.append((np.array(q), np.array(u), [f, tq], one.constraint_forces[0, 0]))
    for k in (0, 50, 149):
        samples.append((pushed_run.q[k], pushed_run.u[k], pushed_run.inputs[k],
                        pushed_run.constraint_forces[k, 0]))
    for q, u, tau, lam_cc in samples:
        udot, lam_ref = kkt(q, u, tau)
        # off N the coupling adds (G M^-1 G^T)^-1 25 s = m 25 s to the KKT multiplier;
        # the rest is rounding (|lambda| ~ 5 N, a 4x4 KKT solve: ~1e-14 N) -> 1e-12
        tol = 1e-12 + PARAMS["m"] * POLE * abs(slip(q, u)[0])
        assert abs(lam_cc - lam_ref[0]) < tol, (q, u, lam_cc, lam_ref)
        # and both are m v omega on N
        v, om = forward(q, u)[0], u[2]
        assert abs(lam_ref[0] - PARAMS["m"] * v * om) < 1e-12 + tol
        # the accelerations of the KKT solve obey the hand laws v' = F/m, omega' = T/I
        assert udot[2] == pytest.approx(tau[1] / PARAMS["I"], abs=1e-12)


def test_reduced_equations_time_varying_inputs(mech):
    """sympy's reduced Kane equations (u_y dependent) under time-varying F and T."""
    def f_in(t):
        return 0.4 * math.sin(2.3 * t)

    def t_in(t):
        return 0.02 * math.cos(1.7 * t)

    q0, u0 = on_n(0.44, 0.57, -0.61, x=0.13, y=0.08)
    run = cc.simulate(mech, duration=1.0, q=q0, u=u0, inputs={"F": f_in, "T": t_in},
                      rtol=RTOL, atol=ATOL, dt=1e-2)
    sys_, inputs, constants = ke.system(**PARAMS)
    x, y, th = sys_.q
    u_x, u_y, om = sys_.u
    rhs, states = sympy_reduced_ode(sys_, [x, y, th], [], [u_x, om], [u_y], constants, inputs)
    assert [str(s) for s in states] == ["x(t)", "y(t)", "theta(t)", "u_x(t)", "omega(t)",
                                        "u_y(t)"]
    z0 = np.r_[q0, u0[0], u0[2], u0[1]]
    ref = solve_ivp(lambda t, z: rhs(t, z, [f_in(t), t_in(t)]), (0.0, 1.0), z0,
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=run.t)
    assert ref.success
    # the heading stays in (-pi/2, pi/2), where sympy's u_y = u_x tan(theta) is regular
    assert np.max(np.abs(run.q[:, 2])) < 1.2
    # rtol 1e-10 vs 1e-12 over 1 s: a few rtol on states ~1; the brief's 1e-7
    np.testing.assert_allclose(run.q, ref.y[:3].T, rtol=0, atol=1e-7)
    np.testing.assert_allclose(run.u, ref.y[[3, 5, 4]].T, rtol=0, atol=1e-7)


def test_slip_follows_single_pole_law(mech):
    th0, v0, lateral = 0.66, 0.74, 0.071
    q0 = np.array([0.05, -0.02, th0])
    u0 = np.array([v0 * math.cos(th0) - lateral * math.sin(th0),
                   v0 * math.sin(th0) + lateral * math.cos(th0), 0.93])
    e0 = slip(q0, u0)
    assert e0[0] == pytest.approx(lateral, abs=1e-15)
    run = cc.simulate(mech, duration=0.5, q=q0, u=u0, inputs={"F": 0.2, "T": -0.01},
                      rtol=RTOL, atol=ATOL, dt=1e-3)
    assert not run.consistent_start
    np.testing.assert_allclose(run.residuals[:, 0], slip(run.q, run.u), rtol=0, atol=1e-15)
    law = single_pole_law(run.t, e0, POLE)
    # the law is exact; the residual is a function of the integrated state with gradient
    # |dc/du| <= 1 per component, |dc/dtheta| = |v|: its error is at most
    # (2 + |v|) times the state's global error (global_error_bound, ~4e-8 m/s here;
    # measured 1.6e-9 m/s).  A pole of -24 would be ~1e-3 m/s away (checked below).
    scale = (2 + np.abs(forward(run.q, run.u)).max()) * np.abs(run.x).max()
    tol = global_error_bound(run, scale)
    assert np.max(np.abs(run.residuals - law)) < tol
    assert np.max(np.abs(run.residuals - single_pole_law(run.t, e0, POLE - 1.0))) > 100 * tol


def test_main_writes_files(tmp_path, capsys):
    traj = ke.main(out=tmp_path)
    assert "knife edge" in capsys.readouterr().out
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n_samples"] == len(rows) == int(round(ke.DURATION / 1e-3)) + 1
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    t = col["t"]
    q = np.c_[col["x"], col["y"], col["theta"]]
    u = np.c_[col["u_x"], col["u_y"], col["omega"]]
    m, inertia = ke.DEFAULTS["m"], ke.DEFAULTS["I"]
    a, fr, tq = 0.9, 0.45, -0.013          # F = 0.9 sin(2 pi 0.45 t), T = -0.013, by hand
    np.testing.assert_allclose(col["F"], a * np.sin(2 * np.pi * fr * t), rtol=0, atol=1e-14)
    np.testing.assert_allclose(col["T"], tq, rtol=0, atol=0)
    # closed forms at the default start (heading 0.31, 0.74 m/s, 1.15 rad/s):
    # v = v0 + a (1 - cos(2 pi fr t)) / (2 pi fr m), omega = omega0 + T t / I.
    # The default run is at rtol 1e-9 over 4 s: errors of a few 1e-9 on states ~1 (1e-6
    # leaves a wide margin); lambda carries in addition the coupling's m 25 c, with the
    # slip |c| < 1e-8 m/s (checked): < 3.5e-7 N
    v = 0.74 + a * (1 - np.cos(2 * np.pi * fr * t)) / (2 * np.pi * fr * m)
    om = 1.15 + tq * t / inertia
    th = 0.31 + 1.15 * t + tq * t**2 / (2 * inertia)
    np.testing.assert_allclose(forward(q, u), v, rtol=0, atol=1e-6)
    np.testing.assert_allclose(col["omega"], om, rtol=0, atol=1e-6)
    np.testing.assert_allclose(col["theta"], th, rtol=0, atol=1e-6)
    np.testing.assert_allclose(col["lambda_nh1"], m * v * om, rtol=0, atol=1e-6)
    assert np.max(np.abs(slip(q, u))) < 1e-8
    assert summary["max_constraint_residual"] < 1e-8
    assert traj.t[-1] == pytest.approx(ke.DURATION)
