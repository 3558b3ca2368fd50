"""The slider-crank example against independent computations.

Hand derivation (the test's own, from the geometry in the module docstring):
crank angle ``q1``, rod angle relative to the crank ``q2`` (absolute rod angle
``a = q1 + q2``, rate ``w = u1 + u2``), slider position ``x`` (speed ``v``).

* closures (rod end minus slider pin)::

      c1 = r cos q1 + l cos a - x,            c2 = r sin q1 + l sin a
      c1' = -r sin q1 u1 - l sin a w - v,     c2' = r cos q1 u1 + l cos a w

* energy (slender links, centroidal inertia ``m L^2 / 12``; the slider's
  height is 0)::

      crank centre (r/2)(cos q1, sin q1), speed (r/2)|u1|
      rod centre   r(cos q1, sin q1) + (l/2)(cos a, sin a)
      T = 1/2 m_c (r u1 / 2)^2 + 1/2 (m_c r^2 / 12) u1^2
        + 1/2 m_r |v_rod|^2 + 1/2 (m_r l^2 / 12) w^2 + 1/2 m_s v^2
      V = g (m_c y_crank + m_r y_rod)

* counting: 3 coordinates, 2 holonomic closures, so 2 + 2 restrictions
  (``c`` and ``c'``) and dim N = 6 - 4 = 2, one degree of freedom.

The parameters of most tests are *not* the example's defaults.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from conftest import double_pole_law, sympy_reduced_ode, sympy_saddle_point
from scipy.integrate import solve_ivp

import closedchain as cc
from closedchain.examples import slider_crank as sc

PARAMS = {"r": 0.19, "l": 0.53, "m_crank": 0.71, "m_rod": 1.13, "m_slider": 0.37, "g": 9.79}
RTOL, ATOL = 1e-10, 1e-12
POLE = 25.0


def closure(p: dict, q: np.ndarray) -> np.ndarray:
    """``(c1, c2)`` of the hand derivation; ``q`` of shape (3,) or (n, 3)."""
    q = np.atleast_2d(q)
    q1, a, x = q[:, 0], q[:, 0] + q[:, 1], q[:, 2]
    return np.c_[p["r"] * np.cos(q1) + p["l"] * np.cos(a) - x,
                 p["r"] * np.sin(q1) + p["l"] * np.sin(a)]


def closure_rate(p: dict, q: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``(c1', c2')`` of the hand derivation."""
    q, u = np.atleast_2d(q), np.atleast_2d(u)
    q1, a = q[:, 0], q[:, 0] + q[:, 1]
    u1, w, v = u[:, 0], u[:, 0] + u[:, 1], u[:, 2]
    return np.c_[-p["r"] * np.sin(q1) * u1 - p["l"] * np.sin(a) * w - v,
                 p["r"] * np.cos(q1) * u1 + p["l"] * np.cos(a) * w]


def energy(p: dict, q: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(E, T)`` of the hand derivation, one value per row."""
    q, u = np.atleast_2d(q), np.atleast_2d(u)
    r, ell, mc, mr, ms, g = (p[k] for k in ("r", "l", "m_crank", "m_rod", "m_slider", "g"))
    q1, a = q[:, 0], q[:, 0] + q[:, 1]
    u1, w, v = u[:, 0], u[:, 0] + u[:, 1], u[:, 2]
    vrx = -r * np.sin(q1) * u1 - 0.5 * ell * np.sin(a) * w
    vry = r * np.cos(q1) * u1 + 0.5 * ell * np.cos(a) * w
    kinetic = (0.5 * mc * (0.5 * r * u1) ** 2 + 0.5 * mc * r**2 / 12 * u1**2
               + 0.5 * mr * (vrx**2 + vry**2) + 0.5 * mr * ell**2 / 12 * w**2 + 0.5 * ms * v**2)
    potential = g * (mc * 0.5 * r * np.sin(q1) + mr * (r * np.sin(q1) + 0.5 * ell * np.sin(a)))
    return kinetic + potential, kinetic


def global_error_bound(run, scale: float) -> float:
    """A bound on the global error of a quantity ``scale``-Lipschitz in ``|x|``-sized states.

    An adaptive Runge-Kutta step keeps its local error estimate below
    ``rtol |x| + atol``; over ``n`` steps (DOP853: 12 rhs evaluations each) the
    errors add up to at most ``n`` times that, and a factor 10 covers the estimate
    being an estimate rather than a bound.
    """
    n_steps = run.summary()["n_rhs_evaluations"] / 12
    return 10.0 * n_steps * (RTOL * scale + ATOL)


def torque(t: float) -> float:
    """The time-varying drive torque of the motion test (N m)."""
    return 0.25 + 0.6 * math.sin(3.1 * t)


@pytest.fixture(scope="module")
def mech():
    return sc.mechanism(**PARAMS)


@pytest.fixture(scope="module")
def driven(mech):
    """A consistent start (crank held at 0.77 rad, -1.9 rad/s) under ``torque(t)``, 1.2 s."""
    q0, u0 = cc.consistent_state(mech, q=sc.closure_guess(mech, 0.77), u=[-1.9, 0.0, 0.0],
                                 keep=["q1", "u1"])
    return cc.simulate(mech, duration=1.2, q=q0, u=u0, inputs={"T": torque}, rtol=RTOL,
                       atol=ATOL, dt=1e-2)


def test_structure_and_analysis(mech):
    assert mech.coordinates == ("q1", "q2", "x")
    assert mech.speeds == ("u1", "u2", "v")
    assert mech.constraints == ("h1", "h2")
    assert mech.inputs == ("T",)
    q0, u0 = sc.start(mech)
    # the start is on the hand closure (consistent_state's Newton tolerance is 1e-12)
    assert np.max(np.abs(closure(PARAMS, q0))) < 1e-11
    assert np.max(np.abs(closure_rate(PARAMS, q0, u0))) < 1e-11
    assert q0[0] == sc.START_ANGLE and u0[0] == sc.START_SPEED
    rep = cc.analyze(mech, q0, u0)
    d = rep.to_dict()
    assert rep.regular
    assert (rep.cda.manifold_dim, rep.cda.dof, rep.cda.n_redundant_constraints) == (2, 1, 0)
    assert (d["manifold_dim"], d["dof"], d["configuration_dim"]) == (2, 1, 1)
    assert d["state_dim"] == 6 and d["n_restrictions"] == 4


def test_motion_matches_sympy_reduced_equations(mech, driven):
    sys_, inputs, constants = sc.system(**PARAMS)
    q1, q2, x = sys_.q
    u1, u2, v = sys_.u
    rhs, states = sympy_reduced_ode(sys_, [q1], [q2, x], [u1], [u2, v], constants, inputs)
    assert [str(s) for s in states] == ["q1(t)", "q2(t)", "x(t)", "u1(t)", "u2(t)", "v(t)"]
    x0 = driven.x[0]
    ref = solve_ivp(lambda t, y: rhs(t, y, [torque(t)]), (0.0, driven.t[-1]), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12, t_eval=driven.t)
    assert ref.success
    # closedchain at rtol 1e-10 vs the reference at 1e-12 over 1.2 s: the global error
    # of DOP853 is a few rtol times the state scale (~1), measured 3e-10 rad for the
    # angles and 1e-8 for the speeds (their error is a derivative's, ~ the motion's
    # frequency times larger); 1e-7 is the brief's bound and keeps a 10x margin.
    assert np.max(np.abs(ref.y[:3].T - driven.q)) < 1e-7
    assert np.max(np.abs(ref.y[3:].T - driven.u)) < 1e-7
    # and it moved: the crank turned through more than a radian
    assert np.ptp(driven.q[:, 0]) > 1.0
    # the torque column is the given function
    np.testing.assert_allclose(driven.inputs[:, 0], [torque(t) for t in driven.t], rtol=0,
                               atol=1e-15)


def test_multipliers_match_saddle_point(mech, driven):
    sys_, inputs, constants = sc.system(**PARAMS)
    kkt = sympy_saddle_point(sys_, constants, inputs)
    samples = []
    # exact states on N at crank angles around a full turn, various speeds and torques:
    # row 0 of a one-step run is the multiplier at the start state itself
    for angle, speed, tq in [(0.3, 2.1, 0.4), (1.9, -3.3, -0.7), (3.4, 0.6, 1.3),
                             (-2.2, 5.1, 0.0), (4.9, -0.8, 2.2)]:
        q, u = cc.consistent_state(mech, q=sc.closure_guess(mech, angle), u=[speed, 0, 0],
                                   keep=["q1", "u1"])
        one = cc.simulate(mech, duration=1e-3, q=q, u=u, inputs={"T": tq}, dt=1e-3)
        samples.append((q, u, tq, one.constraint_forces[0]))
    # and samples along the driven run (on N up to the integration error)
    for k in (10, 40, 80, 120):
        samples.append((driven.q[k], driven.u[k], driven.inputs[k, 0],
                        driven.constraint_forces[k]))
    for q, u, tq, lam_cc in samples:
        _, lam_ref = kkt(q, u, [tq])
        # off N the coupling feedback adds (G M^-1 G^T)^-1 (50 c' + 625 c) to the KKT
        # multipliers; the effective mass (G M^-1 G^T)^-1 is below the 2.21 kg of all the
        # moving masses, bounded here by 10 kg; the rest is rounding of two different
        # solves (|lambda| ~ 10 N, condition of the KKT matrix ~ 1e4: ~1e-11 N) -> 1e-10.
        c = np.abs(closure(PARAMS, q)).max()
        dc = np.abs(closure_rate(PARAMS, q, u)).max()
        tol = 1e-10 + 10.0 * (2 * POLE * dc + POLE**2 * c)
        assert np.max(np.abs(lam_cc - lam_ref)) < tol, (q, u, lam_cc, lam_ref, tol)
    # the pin force is not trivially small: it carries the rod's weight share
    assert max(np.abs(s[3]).max() for s in samples) > 1.0


def test_residuals_follow_double_pole_law(mech):
    q_guess = np.array(sc.closure_guess(mech, 0.77))
    q0 = q_guess + [0.05, -0.06, 0.0]      # crank +2.9 deg, rod -3.4 deg off the closure
    u0 = np.array([1.3, 0.4, -0.2])
    e0, de0 = closure(PARAMS, q0)[0], closure_rate(PARAMS, q0, u0)[0]
    assert np.min(np.abs(e0)) > 1e-3        # genuinely inconsistent, both components
    run = cc.simulate(mech, duration=0.6, q=q0, u=u0, inputs={"T": 0.4}, rtol=RTOL, atol=ATOL,
                      dt=1e-3)
    assert not run.consistent_start
    # the reported residuals are the hand closure of the integrated coordinates
    np.testing.assert_allclose(run.residuals, closure(PARAMS, run.q), rtol=0, atol=1e-14)
    law = double_pole_law(run.t, e0, de0, POLE)
    # the law is exact; the residual is a function of the coordinates with gradient
    # |dc/dq| <= 1 + r + l, so its error is that times the coordinates' global error
    # (about 2e-7 m here; measured 8e-11 m).  A wrong pole would show: the law with -24
    # instead of -25 is ~1e-4 m away (checked below).
    tol = global_error_bound(run, (1 + PARAMS["r"] + PARAMS["l"]) * np.abs(run.q).max())
    assert np.max(np.abs(run.residuals - law)) < tol
    wrong = double_pole_law(run.t, e0, de0, POLE - 1.0)
    assert np.max(np.abs(run.residuals - wrong)) > 100 * tol
    # settled: after 0.6 s (15 time constants) the residual is ~e0 * 16 e^-15 ~ 4e-8
    assert np.max(np.abs(run.residuals[-1])) < 1e-6


def test_energy_conserved_without_torque(mech):
    q0, u0 = cc.consistent_state(mech, q=sc.closure_guess(mech, -1.1), u=[4.3, 0.0, 0.0],
                                 keep=["q1", "u1"])
    run = cc.simulate(mech, duration=2.0, q=q0, u=u0, rtol=RTOL, atol=ATOL, dt=1e-2)
    e, kin = energy(PARAMS, run.q, run.u)
    # the declared energy is the hand formula (both from the same state)
    np.testing.assert_allclose(run.declared["energy"][:, 0], e, rtol=0, atol=1e-12)
    # a non-symplectic integrator's energy error grows at most like the global error
    # (global_error_bound) of a quantity of the size of the energies involved (max T);
    # the bound is ~2e-7 J here, measured drift 3e-11 J
    scale = float(kin.max())
    drift = float(np.ptp(e))
    assert drift < global_error_bound(run, scale), (drift, scale)
    # not a trivial run: the energy moved between T and V by a good fraction
    assert np.ptp(kin) > 0.1 * scale


def test_main_writes_files(tmp_path, capsys):
    traj = sc.main(out=tmp_path)
    assert "slider-crank" in capsys.readouterr().out
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["n_samples"] == len(rows) == int(round(sc.DURATION / 1e-3)) + 1
    col = {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}
    t = col["t"]
    q = np.c_[col["q1"], col["q2"], col["x"]]
    u = np.c_[col["u1"], col["u2"], col["v"]]
    p = dict(sc.DEFAULTS)
    # the written states close the loop (hand closure, default geometry); the default run
    # is at rtol 1e-9: residuals of order 1e-10 m
    assert np.max(np.abs(closure(p, q))) < 1e-8
    assert summary["max_constraint_residual"] < 1e-8
    # the torque column is T(t) = 0.8 sin(2 pi 0.7 t), written by hand
    np.testing.assert_allclose(col["T"], 0.8 * np.sin(2 * np.pi * 0.7 * t), atol=1e-14)
    # the start turns the crank full circles (11.3 rad/s at 0.42 rad), and it keeps turning
    assert q[0, 0] == pytest.approx(0.42) and u[0, 0] == pytest.approx(11.3)
    assert np.min(u[:, 0]) > 0 and q[-1, 0] - q[0, 0] > 4 * np.pi
    # work-energy: E(t) - E(0) = int_0^t T u1 dt.  The trapezoid rule on the samples errs
    # by at most dt^2/12 int |P''| dt (P = T u1; P'' from second differences of the
    # samples); the integration error of E (rtol 1e-9 on ~10 J) adds < 1e-6 J.
    # Measured 2e-5 J, bound ~3e-4 J, against energy swings of 5 J.
    e, _ = energy(p, q, u)
    power = col["T"] * col["u1"]
    dt = np.diff(t)
    work = np.r_[0.0, np.cumsum(0.5 * (power[1:] + power[:-1]) * dt)]
    p2 = np.diff(power, 2) / dt[1:] ** 2
    tol = dt.max() ** 2 / 12 * np.sum(np.abs(p2) * dt[1:]) + 1e-6
    assert np.ptp(e) > 1.0
    assert np.max(np.abs((e - e[0]) - work)) < tol, tol
    assert traj.t[-1] == pytest.approx(sc.DURATION)
