"""The robot with sympy.physics.mechanics ``KanesMethod`` and dependent coordinates.

Written as a sympy user would, independently of closedchain's model code:

* every absolute link angle ``q_i1, q_i2`` (robot.md) is a generalised
  coordinate, with the generalised speeds ``u_ij = q_ij'``;
* arm 1's two angles are the independent coordinates (they place the TCP);
  the other ``2(n - 1)`` angles are dependent, tied by the ``2(n - 1)`` closure
  equations ``r_ie - r_ne = 0`` (i < n) given as ``configuration_constraints``;
  their time derivatives are the ``velocity_constraints`` with the dependent
  speeds as ``u_dependent`` (KanesMethod differentiates them once more for the
  acceleration constraints);
* each link is a ``RigidBody`` (mass at mid-link, central inertia ``Theta`` about
  ``z``), each tip a ``Particle`` of ``m_e / n``; drive torque ``tau_i`` acts
  on link 1 of arm i; no gravity;
* the parameters and torques stay symbols, so one derivation serves any robot
  with the same number of arms; numbers come from
  :class:`closedchain.params.RobotParameters` at call time.

``KanesMethod.mass_matrix`` / ``forcing`` (all ``2n`` speeds, the dependent
ones through the acceleration constraints) are lambdified once with
``cse=True``; the state ``[q, u]`` (all ``4n``) is integrated with
:func:`scipy.integrate.solve_ivp` with ``q' = u``, ``u' = solve(M, f)``.  No
constraint stabilisation: the closure drifts as the integration error allows.

Run on its own for a sanity check against closedchain (S1)::

    PYTHONPATH=src .venv/bin/python benchmarks/peers/kane.py
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

if __package__ in (None, ""):  # run as a script: make ``peers`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from closedchain.params import RobotParameters  # noqa: E402
from peers._common import Start, param_vector, tcp_of_q  # noqa: E402

#: derivations by number of arms: (funcs, build time in s)
_DERIVED: dict[int, tuple[dict[str, Any], float]] = {}


def derive(n: int) -> tuple[dict[str, Any], float]:
    """Kane's equations of an ``n``-arm robot, lambdified (cached per ``n``)."""
    if n in _DERIVED:
        return _DERIVED[n]
    t0 = time.perf_counter()
    import sympy as sp
    from sympy.physics import mechanics as me

    q = [me.dynamicsymbols(f"q{i}{j}") for i in range(1, n + 1) for j in (1, 2)]
    u = [me.dynamicsymbols(f"u{i}{j}") for i in range(1, n + 1) for j in (1, 2)]
    # per arm: base x, y, lengths, masses, central inertias; the tip share m_e / n
    par = [sp.symbols(f"bx{i} by{i} l{i}1 l{i}2 m{i}1 m{i}2 I{i}1 I{i}2", real=True)
           for i in range(1, n + 1)]
    m_tip = sp.Symbol("m_tip", real=True)
    tau = sp.symbols(" ".join(f"tau{i}" for i in range(1, n + 1)), real=True)
    tau = tau if isinstance(tau, tuple) else (tau,)

    N = me.ReferenceFrame("N")
    origin = me.Point("O")
    origin.set_vel(N, 0)
    bodies: list[Any] = []
    loads: list[Any] = []
    tips = []
    for i in range(n):
        bx, by, l1, l2, m1, m2, I1, I2 = par[i]
        q1, q2, u1, u2 = q[2 * i], q[2 * i + 1], u[2 * i], u[2 * i + 1]
        A1 = N.orientnew(f"A{i + 1}1", "Axis", (q1, N.z))  # absolute angles against e_x
        A2 = N.orientnew(f"A{i + 1}2", "Axis", (q2, N.z))
        A1.set_ang_vel(N, u1 * N.z)
        A2.set_ang_vel(N, u2 * N.z)
        P0 = origin.locatenew(f"P{i + 1}0", bx * N.x + by * N.y)
        P0.set_vel(N, 0)
        G1 = P0.locatenew(f"G{i + 1}1", l1 / 2 * A1.x)
        P1 = P0.locatenew(f"P{i + 1}1", l1 * A1.x)
        G2 = P1.locatenew(f"G{i + 1}2", l2 / 2 * A2.x)
        Pe = P1.locatenew(f"P{i + 1}e", l2 * A2.x)
        G1.v2pt_theory(P0, N, A1)
        P1.v2pt_theory(P0, N, A1)
        G2.v2pt_theory(P1, N, A2)
        Pe.v2pt_theory(P1, N, A2)
        bodies.append(me.RigidBody(f"link{i + 1}1", G1, A1, m1, (me.inertia(A1, 0, 0, I1), G1)))
        bodies.append(me.RigidBody(f"link{i + 1}2", G2, A2, m2, (me.inertia(A2, 0, 0, I2), G2)))
        bodies.append(me.Particle(f"tip{i + 1}", Pe, m_tip))
        loads.append((A1, tau[i] * N.z))  # the drive torque on the active link
        tips.append(Pe)

    last = tips[-1]
    config, vel = [], []
    for i in range(n - 1):
        r = tips[i].pos_from(origin) - last.pos_from(origin)
        v = tips[i].vel(N) - last.vel(N)
        config += [r.dot(N.x), r.dot(N.y)]
        vel += [v.dot(N.x), v.dot(N.y)]
    kane = me.KanesMethod(
        N, q_ind=q[:2], u_ind=u[:2], kd_eqs=[qd.diff() - ud for qd, ud in zip(q, u, strict=True)],
        q_dependent=q[2:], configuration_constraints=config,
        u_dependent=u[2:], velocity_constraints=vel, bodies=bodies, forcelist=loads,
    )
    kane.kanes_equations()
    t_kane = time.perf_counter() - t0
    MM, F = kane.mass_matrix, kane.forcing
    # kinetic energy (for the energy check)
    T = sum(b.kinetic_energy(N) for b in bodies)
    params_flat = [s for p in par for s in p] + [m_tip]
    qs = sp.symbols(" ".join(f"x{k}" for k in range(2 * n)))
    us = sp.symbols(" ".join(f"v{k}" for k in range(2 * n)))
    sub = dict(zip(q + u, list(qs) + list(us), strict=True))
    MM, F, T = (me.msubs(e, sub) for e in (MM, F, T))
    args = (list(qs), list(us), params_flat, list(tau))
    funcs = {
        "MF": sp.lambdify(args, (MM, F), modules="numpy", cse=True),
        "T": sp.lambdify(args[:3], T, modules="numpy", cse=True),
        "config": sp.lambdify([list(qs), params_flat], me.msubs(sp.Matrix(config), sub),
                              modules="numpy", cse=True),
        "kane_s": t_kane,
    }
    # KanesMethod orders its coordinates as q_ind + q_dep; here that is robot.md order
    assert list(kane.q) == q and list(kane.u) == u
    _DERIVED[n] = (funcs, time.perf_counter() - t0)
    return _DERIVED[n]


@dataclass
class KaneModel:
    """A built Kane peer for one robot."""

    params: RobotParameters
    funcs: dict[str, Any]
    p: list[float]
    build_time_s: float

    def rhs_factory(self, tau: np.ndarray):
        mf, p, tau_l = self.funcs["MF"], self.p, list(map(float, tau))
        n2 = 2 * self.params.n_arms
        solve = np.linalg.solve

        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            q, u = x[:n2], x[n2:]
            M, f = mf(q, u, p, tau_l)
            return np.concatenate((u, solve(M, f).ravel()))

        return rhs

    def kinetic_energy(self, x: np.ndarray) -> np.ndarray:
        """T at each state row of ``x`` (N, 4n)."""
        n2 = 2 * self.params.n_arms
        return np.array([float(self.funcs["T"](r[:n2], r[n2:], self.p)) for r in x])

    def residuals(self, x: np.ndarray) -> np.ndarray:
        n2 = 2 * self.params.n_arms
        return np.array([np.ravel(self.funcs["config"](r[:n2], self.p)) for r in x])


def build(params: RobotParameters) -> KaneModel:
    """Derive (cached per arm count) and bind this robot's numbers."""
    funcs, t_build = derive(params.n_arms)
    return KaneModel(params, funcs, param_vector(params), t_build)


def simulate(model: KaneModel, st: Start, *, method: str = "DOP853", rtol: float = 1e-9,
             atol: float = 1e-11, full: bool = False) -> Any:
    """Integrate from the scenario's start; ``(t, tcp)`` on ``st.t`` (``full``: also x, nfev)."""
    sol = solve_ivp(model.rhs_factory(st.torques), (0.0, st.duration), st.x0, method=method,
                    t_eval=st.t, rtol=rtol, atol=atol)
    if sol.status != 0:
        raise RuntimeError(f"Kane peer: solve_ivp failed: {sol.message}")
    n2 = 2 * model.params.n_arms
    tcp = tcp_of_q(model.params, sol.y[:n2].T)
    if full:
        return sol.t, tcp, sol.y.T, sol.nfev
    return sol.t, tcp


def main() -> None:
    from closedchain.params import default_parameters
    from peers._common import closedchain_reference, max_error, start

    params = default_parameters()
    model = build(params)
    print(f"Kane peer: derivation + lambdify {model.build_time_s:.2f} s "
          f"(KanesMethod {model.funcs['kane_s']:.2f} s)")
    st = start(params, "S1")
    t_ref, tcp_ref = closedchain_reference(params, "S1")
    for method, rtol, atol in (("DOP853", 1e-13, 1e-15), ("DOP853", 1e-9, 1e-11),
                               ("RK45", 1e-9, 1e-11)):
        t0 = time.perf_counter()
        t, tcp, x, nfev = simulate(model, st, method=method, rtol=rtol, atol=atol, full=True)
        wall = time.perf_counter() - t0
        T = model.kinetic_energy(x)
        c = model.residuals(x)
        print(f"S1 {method} rtol {rtol:g}: max |tcp - closedchain tight| = "
              f"{max_error(tcp, tcp_ref):.2e} m, energy drift (max-min)/T0 = "
              f"{(T.max() - T.min()) / T[0]:.2e}, max |c| = {np.abs(c).max():.2e} m, "
              f"nfev {nfev}, {wall:.3f} s")


if __name__ == "__main__":
    main()
