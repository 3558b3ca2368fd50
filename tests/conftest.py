"""Shared independent computations for the tests (never closedchain's own pipeline).

* the robot by hand: :func:`residuals_from_q`, :func:`constraint_jacobian`,
  :func:`velocity_product` (numpy kinematics) and :func:`numpy_robot_rhs` (Lagrange
  by hand, the closures made attractive);

* :func:`double_pole_law`, :func:`single_pole_law`: closed-form solutions of the
  designed error dynamics ``e'' + 2a e' + a^2 e = 0`` and ``e' + a e = 0``;
* :func:`sympy_reduced_ode`: sympy's own *reduced* Kane equations (dependent
  coordinates and speeds, ``System.form_eoms`` with ``q_dep``/``u_dep``),
  lambdified and solved with numpy -- the reference motion of a mechanism;
* :func:`sympy_saddle_point`: the index-1 saddle-point (KKT) solve of the
  cut-open tree, ``[M G^T; G 0] [u'; -lambda] = [f + B tau; -G' u]``, with
  ``M, f`` from sympy's unconstrained Kane equations and ``G, G' u`` from sympy
  differentiation of the closures -- the reference multipliers.

None of these touch CasADi, the constraint dynamics algorithm or the feedback.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np


def double_pole_law(t: np.ndarray, e0: np.ndarray, de0: np.ndarray, a: float) -> np.ndarray:
    """Solution of e'' + 2a e' + a^2 e = 0, one column per component of e0."""
    t = np.asarray(t)[:, None]
    e0 = np.atleast_1d(e0)[None, :]
    de0 = np.atleast_1d(de0)[None, :]
    return (e0 + (de0 + a * e0) * t) * np.exp(-a * t)


def single_pole_law(t: np.ndarray, e0: np.ndarray, a: float) -> np.ndarray:
    """Solution of e' + a e = 0, one column per component of e0."""
    return np.atleast_1d(e0)[None, :] * np.exp(-a * np.asarray(t)[:, None])


def _subs_constants(expr: Any, constants: dict) -> Any:
    import sympy as sp

    table = {}
    for key, value in constants.items():
        table[sp.Symbol(key) if isinstance(key, str) else key] = value
    free = getattr(expr, "free_symbols", set())
    by_name = {str(k): v for k, v in table.items()}
    table.update({s: by_name[str(s)] for s in free if str(s) in by_name and s not in table})
    return expr.xreplace({k: sp.Float(v) for k, v in table.items()})


def sympy_reduced_ode(system: Any, q_ind: Sequence[Any], q_dep: Sequence[Any],
                      u_ind: Sequence[Any], u_dep: Sequence[Any], constants: dict,
                      inputs: Sequence[Any] = ()) -> tuple[Callable, list[Any]]:
    """``(rhs, states)``: ``x' = rhs(t, x, tau)`` from sympy's reduced Kane equations.

    ``states`` is ``[*q_ind, *q_dep, *u_ind, *u_dep]`` (sympy's ``mass_matrix_full``
    order).  The dependent coordinates are integrated too (no stabilisation):
    they drift with the integration error only, which at rtol 1e-12 stays far
    below the 1e-7 rad the comparisons need.
    """
    import sympy as sp

    system.q_ind, system.q_dep = list(q_ind), list(q_dep)
    system.u_ind, system.u_dep = list(u_ind), list(u_dep)
    system.form_eoms()
    mm = _subs_constants(system.mass_matrix_full, constants)
    ff = _subs_constants(system.forcing_full, constants)
    states = [*q_ind, *q_dep, *u_ind, *u_dep]
    f_m = sp.lambdify([states, list(inputs)], mm, cse=True, modules="numpy")
    f_f = sp.lambdify([states, list(inputs)], ff, cse=True, modules="numpy")

    def rhs(t: float, x: np.ndarray, tau: Sequence[float] = ()) -> np.ndarray:
        m = np.array(f_m(x, list(tau)), dtype=float)
        f = np.array(f_f(x, list(tau)), dtype=float).ravel()
        return np.linalg.solve(m, f)

    return rhs, states


def sympy_saddle_point(system: Any, constants: dict, inputs: Sequence[Any] = ()
                       ) -> Callable[[np.ndarray, np.ndarray, Sequence[float]],
                                     tuple[np.ndarray, np.ndarray]]:
    """``(u', lambda) = solve(q, u, tau)`` of the KKT system of the cut-open tree.

    Convention (closedchain's): ``M u' = f + B tau + G^T lambda`` with ``G`` the
    closures' Jacobian in the speeds (``c' = G u + g0`` for holonomic ones, the
    constraint itself for velocity-level ones); ``c'' = 0`` closes the system.
    Assumes the kinematic equations ``q' = u`` (joints) or any other linear
    ones, solved by sympy.  Redundant closures: the minimum-norm multipliers
    (``numpy.linalg.lstsq``).
    """
    import sympy as sp
    from sympy.physics import mechanics as me

    t = me.dynamicsymbols._t
    q, u = list(system.q), list(system.u)
    loads = list(system.loads) + [ld for a in system.actuators for ld in a.to_loads()]
    km = me.KanesMethod(system.frame, q_ind=q, u_ind=u, kd_eqs=list(system.kdes),
                        bodies=list(system.bodies), forcelist=loads or None)
    km.kanes_equations(list(system.bodies), loads or None)
    qdot_map = km.kindiffdict()
    mass = km.mass_matrix
    forcing = km.forcing.xreplace(qdot_map)
    hol = list(system.holonomic_constraints)
    nonhol = [e.xreplace(qdot_map) for e in system.nonholonomic_constraints]
    vel = sp.Matrix([e.diff(t).xreplace(qdot_map) for e in hol] + nonhol)
    g_mat = vel.jacobian(u)
    # c'' = G u' + (d/dt of the rest), with u' set to zero in the rest
    udot = [sp.Derivative(v, t) for v in u]
    acc = vel.diff(t).xreplace(qdot_map)
    rest = acc.xreplace({d: 0 for d in udot}).xreplace(qdot_map)
    args = [q, u, list(inputs)]
    f_m = sp.lambdify(args, _subs_constants(mass, constants), cse=True, modules="numpy")
    f_f = sp.lambdify(args, _subs_constants(forcing, constants), cse=True, modules="numpy")
    f_g = sp.lambdify(args, _subs_constants(g_mat, constants), cse=True, modules="numpy")
    f_r = sp.lambdify(args, _subs_constants(rest, constants), cse=True, modules="numpy")

    def solve(qv: np.ndarray, uv: np.ndarray, tau: Sequence[float] = ()
              ) -> tuple[np.ndarray, np.ndarray]:
        a = [list(map(float, qv)), list(map(float, uv)), list(map(float, tau))]
        m = np.array(f_m(*a), float)
        f = np.array(f_f(*a), float).ravel()
        g = np.array(f_g(*a), float).reshape(-1, len(u))
        r = np.array(f_r(*a), float).ravel()
        n, k = m.shape[0], g.shape[0]
        kkt = np.block([[m, -g.T], [g, np.zeros((k, k))]])
        rhs = np.r_[f, -r]
        sol = np.linalg.lstsq(kkt, rhs, rcond=None)[0]
        if np.linalg.matrix_rank(g) < k:  # redundant: the minimum-norm multipliers
            udot_v = sol[:n]
            lam = np.linalg.lstsq(g.T, m @ udot_v - f, rcond=None)[0]
            return udot_v, lam
        return sol[:n], sol[n:]

    return solve


def numpy_robot_rhs(params: Any, poles: Sequence[float] = (-25.0, -25.0)) -> Callable:
    """``x' = rhs(t, x)`` of the torque-free robot with the closures made attractive, by
    hand in numpy (no sympy, no CasADi, no closedchain model code).

    Each arm (absolute angles ``q1, q2``, centres of mass at mid-link, the arm's share
    ``m_e / n`` of the TCP mass at its tip) has, by Lagrange,
    ``M = [[m1 l1^2/4 + Th1 + (m2 + me) l1^2, a cos(q1 - q2)], [., m2 l2^2/4 + Th2 +
    me l2^2]]`` with ``a = l1 l2 (m2/2 + me)`` and ``C = a sin(q1 - q2) [q2'^2, -q1'^2]``.
    The tips are tied by ``c_i = r_i - r_n`` (i < n) with the joint forces ``F_i`` on tip
    ``i`` and ``-sum F_i`` on tip ``n``: ``M q'' + C = J_c^T F``, and ``F`` is chosen so
    that ``c'' + (a1) c' + (a0) c = 0`` for the characteristic polynomial of ``poles``.
    """
    arms = params.arms
    n = len(arms)
    me = params.tcp_mass / n
    p1, p2 = poles[0], poles[-1]
    a1, a0 = -(p1 + p2), p1 * p2

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        q, dq = x[: 2 * n], x[2 * n:]
        mass = np.zeros((2 * n, 2 * n))
        cor = np.zeros(2 * n)
        tips, jacs, acc = [], [], []
        for i, arm in enumerate(arms):
            (l1, l2), (m1, m2), (th1, th2) = arm.lengths, arm.masses, arm.inertias
            q1, q2 = q[2 * i], q[2 * i + 1]
            w1, w2 = dq[2 * i], dq[2 * i + 1]
            a = l1 * l2 * (m2 / 2 + me)
            s = slice(2 * i, 2 * i + 2)
            mass[s, s] = [[m1 * l1**2 / 4 + th1 + (m2 + me) * l1**2, a * np.cos(q1 - q2)],
                          [a * np.cos(q1 - q2), m2 * l2**2 / 4 + th2 + me * l2**2]]
            cor[s] = a * np.sin(q1 - q2) * np.array([w2**2, -w1**2])
            tips.append(np.array(arm.base) + l1 * np.array([np.cos(q1), np.sin(q1)])
                        + l2 * np.array([np.cos(q2), np.sin(q2)]))
            jacs.append(np.array([[-l1 * np.sin(q1), -l2 * np.sin(q2)],
                                  [l1 * np.cos(q1), l2 * np.cos(q2)]]))
            acc.append(-l1 * w1**2 * np.array([np.cos(q1), np.sin(q1)])
                       - l2 * w2**2 * np.array([np.cos(q2), np.sin(q2)]))
        m_c = 2 * (n - 1)
        jc = np.zeros((m_c, 2 * n))
        for i in range(n - 1):
            jc[2 * i: 2 * i + 2, 2 * i: 2 * i + 2] = jacs[i]
            jc[2 * i: 2 * i + 2, 2 * n - 2:] = -jacs[-1]
        c = np.concatenate([tips[i] - tips[-1] for i in range(n - 1)])
        dc = jc @ dq
        jdq = np.concatenate([acc[i] - acc[-1] for i in range(n - 1)])
        minv_jt = np.linalg.solve(mass, jc.T)
        minv_c = np.linalg.solve(mass, cor)
        forces = np.linalg.solve(jc @ minv_jt, jc @ minv_c - jdq - a1 * dc - a0 * c)
        ddq = minv_jt @ forces - minv_c
        return np.concatenate([dq, ddq])

    return rhs


# ----------------------------------------------------------------- the robot by hand
def residuals_from_q(params: Any, q: np.ndarray) -> np.ndarray:
    """c = [r_1e - r_ne; ...] (robot.md) from the numpy kinematics, one row per sample."""
    from closedchain.model import kinematics

    n = params.n_arms
    tips = np.array([kinematics.tips(params.arms, qk) for qk in np.atleast_2d(q)])
    return np.hstack([tips[:, i] - tips[:, n - 1] for i in range(n - 1)])


def constraint_jacobian(params: Any, q: np.ndarray) -> np.ndarray:
    """dc/dq from the numpy arm Jacobians (independent of the model's J)."""
    from closedchain.model import kinematics

    n = params.n_arms
    blocks = [kinematics.arm_jacobian(a, q[2 * i], q[2 * i + 1])
              for i, a in enumerate(params.arms)]
    jac = np.zeros((2 * (n - 1), 2 * n))
    for i in range(n - 1):
        jac[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = blocks[i]
        jac[2 * i : 2 * i + 2, 2 * n - 2 :] = -blocks[n - 1]
    return jac


def velocity_product(params: Any, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
    """(dJ/dt) dq in closed form: the centripetal part of each tip's acceleration."""
    import math

    n = params.n_arms
    acc = []
    for i, arm in enumerate(params.arms):
        l1, l2 = arm.lengths
        q1, q2, w1, w2 = q[2 * i], q[2 * i + 1], dq[2 * i], dq[2 * i + 1]
        acc.append(np.array([-l1 * math.cos(q1) * w1**2 - l2 * math.cos(q2) * w2**2,
                             -l1 * math.sin(q1) * w1**2 - l2 * math.sin(q2) * w2**2]))
    return np.concatenate([acc[i] - acc[n - 1] for i in range(n - 1)])


def numpy_mass_matrix(params: Any, q: np.ndarray) -> np.ndarray:
    """The robot's block-diagonal mass matrix at ``q`` by hand (see numpy_robot_rhs)."""
    n = params.n_arms
    me = params.tcp_mass / n
    mass = np.zeros((2 * n, 2 * n))
    for i, arm in enumerate(params.arms):
        (l1, l2), (m1, m2), (th1, th2) = arm.lengths, arm.masses, arm.inertias
        a = l1 * l2 * (m2 / 2 + me) * np.cos(q[2 * i] - q[2 * i + 1])
        mass[2 * i: 2 * i + 2, 2 * i: 2 * i + 2] = [
            [m1 * l1**2 / 4 + th1 + (m2 + me) * l1**2, a],
            [a, m2 * l2**2 / 4 + th2 + me * l2**2]]
    return mass
