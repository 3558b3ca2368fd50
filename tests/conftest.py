"""Shared independent computations for the tests (never closedchain's own pipeline).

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
