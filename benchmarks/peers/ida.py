"""The robot as a DAE, solved with SUNDIALS IDA through scikit-sundae.

Derivation (sympy, independent of closedchain's model code and of
:mod:`peers.kane`): each arm's kinetic energy in its absolute link angles
(links with the centre of mass at mid-link and central inertia ``Theta``, the
tip particle ``m_e / n``), Lagrange's equations without constraints give
``M(q) q'' = h(q, q') + B tau``; the closure ``c(q) = [r_ie - r_ne]_{i<n} = 0``
enters with multipliers ``lambda`` through ``J(q)^T lambda``, ``J = dc/dq``.

Formulation: **index 1** (the closure at acceleration level), unknowns
``y = [q, v, lambda]`` (``2n + 2n + 2(n - 1)``)::

    0 = q' - v
    0 = M(q) v' - h(q, v) - B tau - J(q)^T lambda
    0 = J(q) v' + (dJ/dt)(q, v) v

``lambda`` is algebraic (``algebraic_idx``), ``q`` and ``v`` differential;
``[[M, -J^T], [J, 0]]`` is regular away from singular poses, so the DAE has
index 1 and IDA's BDF handles it directly.  The user's ``rtol``/``atol`` apply
to ``q`` and ``v``; ``lambda`` is kept out of the error test by an absolute
tolerance of :data:`LAMBDA_ATOL` (1e6 N), which is what ``IDASetSuppressAlg``
would do (scikit-sundae 1.2 does not expose it).  In index 1 this loses
nothing, ``lambda`` is a function of ``(q, v)``; with ``lambda`` in the error
test at the user's ``atol`` IDA's step size collapsed on the round-off in
``lambda`` at tight settings (measured: 3 arms, S1, rtol 1e-11: 5.1 s and
7.8e-9 m instead of 0.03 s and 4.6e-12 m; 4 arms, S1, rtol 1e-12: 61 s).
The position and velocity closures are not enforced (no stabilisation, as
with the plain Kane ODE): they hold at the start and drift with the
integration error.  An index-2 or index-3 form (``J v = 0`` or ``c = 0`` as the
algebraic rows) has no drift but needs the multipliers (and in index 3 the
velocities) out of the error test and a consistent ``lambda`` there is harder
to start; index 1 is the plain, sound choice.

Start: ``q0, v0`` from closedchain's start state exactly; ``v'0`` and
``lambda0`` solve the linear system above, so ``(y0, y'0)`` is consistent and no
``calc_initcond`` is needed.  Numeric ``M, h, J, (dJ/dt) v`` come from one
``sympy.lambdify(..., cse=True)`` built once per arm count.  IDA's Jacobian is
its internal finite-difference one with the dense linear solver.

Run on its own for a sanity check against closedchain (S1)::

    PYTHONPATH=src .venv/bin/python benchmarks/peers/ida.py
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make ``peers`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from closedchain.params import RobotParameters  # noqa: E402
from peers._common import Start, param_vector, tcp_of_q  # noqa: E402

try:
    import sksundae  # noqa: F401

    AVAILABLE = True
except ImportError:  # pragma: no cover - the peer is skipped
    AVAILABLE = False

_DERIVED: dict[int, tuple[dict[str, Any], float]] = {}
#: absolute tolerance of the multipliers (N): keeps them out of IDA's error test
LAMBDA_ATOL = 1e6


def derive(n: int) -> tuple[dict[str, Any], float]:
    """Lagrange's equations and the closure of an ``n``-arm robot, lambdified."""
    if n in _DERIVED:
        return _DERIVED[n]
    t0 = time.perf_counter()
    import sympy as sp

    q = sp.symbols(" ".join(f"q{k}" for k in range(2 * n)), real=True)
    v = sp.symbols(" ".join(f"v{k}" for k in range(2 * n)), real=True)
    par = [sp.symbols(f"bx{i} by{i} l{i}1 l{i}2 m{i}1 m{i}2 I{i}1 I{i}2", real=True)
           for i in range(1, n + 1)]
    m_tip = sp.Symbol("m_tip", real=True)
    qv, vv = sp.Matrix(q), sp.Matrix(v)
    T = sp.Integer(0)
    tips = []
    for i in range(n):
        bx, by, l1, l2, m1, m2, I1, I2 = par[i]
        a, b = q[2 * i], q[2 * i + 1]
        e1 = sp.Matrix([sp.cos(a), sp.sin(a)])
        e2 = sp.Matrix([sp.cos(b), sp.sin(b)])
        base = sp.Matrix([bx, by])
        pts = {"g1": base + l1 / 2 * e1, "g2": base + l1 * e1 + l2 / 2 * e2,
               "tip": base + l1 * e1 + l2 * e2}
        vel = {k: p.jacobian(qv) * vv for k, p in pts.items()}
        T += (m1 * vel["g1"].dot(vel["g1"]) + I1 * v[2 * i] ** 2
              + m2 * vel["g2"].dot(vel["g2"]) + I2 * v[2 * i + 1] ** 2
              + m_tip * vel["tip"].dot(vel["tip"])) / 2
        tips.append(pts["tip"])
    dTdv = sp.Matrix([T]).jacobian(vv).T
    M = dTdv.jacobian(vv)
    h = sp.Matrix([T]).jacobian(qv).T - dTdv.jacobian(qv) * vv  # M q'' = h + B tau
    c = sp.Matrix.vstack(*[tips[i] - tips[-1] for i in range(n - 1)])
    J = c.jacobian(qv)
    Jdv = (J * vv).jacobian(qv) * vv
    params_flat = [s for p in par for s in p] + [m_tip]
    args = (list(q), list(v), params_flat)
    funcs = {
        "MhJ": sp.lambdify(args, (M, h, J, Jdv), modules="numpy", cse=True),
        "T": sp.lambdify(args, T, modules="numpy", cse=True),
        "c": sp.lambdify([list(q), params_flat], c, modules="numpy", cse=True),
    }
    _DERIVED[n] = (funcs, time.perf_counter() - t0)
    return _DERIVED[n]


@dataclass
class IDAModel:
    """A built IDA peer for one robot."""

    params: RobotParameters
    funcs: dict[str, Any]
    p: list[float]
    build_time_s: float

    @property
    def sizes(self) -> tuple[int, int]:
        n = self.params.n_arms
        return 2 * n, 2 * (n - 1)

    def consistent(self, x0: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y0, y'0)`` from ``[q0, v0]``: ``v'0`` and ``lambda0`` from the linear system."""
        nq, nc = self.sizes
        q0, v0 = x0[:nq], x0[nq:]
        M, h, J, Jdv = self.funcs["MhJ"](q0, v0, self.p)
        h, Jdv = np.ravel(h), np.ravel(Jdv)
        f = h.copy()
        f[0::2] += tau
        K = np.block([[M, -J.T], [J, np.zeros((nc, nc))]])
        sol = np.linalg.solve(K, np.r_[f, -Jdv])
        y0 = np.r_[q0, v0, sol[nq:]]
        yp0 = np.r_[v0, sol[:nq], np.zeros(nc)]
        return y0, yp0

    def solver(self, tau: np.ndarray, rtol: float, atol: float) -> Any:
        from sksundae.ida import IDA

        nq, nc = self.sizes
        mhj, p = self.funcs["MhJ"], self.p
        tau = np.asarray(tau, float)

        def resfn(t: float, y: np.ndarray, yp: np.ndarray, res: np.ndarray) -> None:
            q, v, lam = y[:nq], y[nq : 2 * nq], y[2 * nq :]
            a = yp[nq : 2 * nq]
            M, h, J, Jdv = mhj(q, v, p)
            res[:nq] = yp[:nq] - v
            r = M @ a - np.ravel(h) - J.T @ lam
            r[0::2] -= tau
            res[nq : 2 * nq] = r
            res[2 * nq :] = J @ a + np.ravel(Jdv)

        atols = np.full(2 * nq + nc, float(atol))
        atols[2 * nq :] = LAMBDA_ATOL
        return IDA(resfn, rtol=rtol, atol=atols,
                   algebraic_idx=list(range(2 * nq, 2 * nq + nc)), max_num_steps=100000)

    def kinetic_energy(self, y: np.ndarray) -> np.ndarray:
        nq, _ = self.sizes
        return np.array([float(self.funcs["T"](r[:nq], r[nq : 2 * nq], self.p)) for r in y])

    def residuals(self, y: np.ndarray) -> np.ndarray:
        nq, _ = self.sizes
        return np.array([np.ravel(self.funcs["c"](r[:nq], self.p)) for r in y])


def build(params: RobotParameters) -> IDAModel:
    funcs, t_build = derive(params.n_arms)
    return IDAModel(params, funcs, param_vector(params), t_build)


def simulate(model: IDAModel, st: Start, *, rtol: float = 1e-9, atol: float = 1e-11,
             full: bool = False) -> Any:
    """IDA from the scenario's start; ``(t, tcp)`` on ``st.t`` (``full``: also y, stats)."""
    y0, yp0 = model.consistent(st.x0, st.torques)
    sol = model.solver(st.torques, rtol, atol).solve(st.t, y0, yp0)
    if not sol.success:
        raise RuntimeError(f"IDA peer: {sol.message}")
    nq, _ = model.sizes
    tcp = tcp_of_q(model.params, sol.y[:, :nq])
    if full:
        return sol.t, tcp, sol.y, sol
    return sol.t, tcp


def main() -> None:
    from closedchain.params import default_parameters
    from peers._common import closedchain_reference, max_error, start

    if not AVAILABLE:
        print("scikit-sundae is not installed: IDA peer skipped")
        return
    params = default_parameters()
    model = build(params)
    print(f"IDA peer: derivation + lambdify {model.build_time_s:.2f} s")
    st = start(params, "S1")
    t_ref, tcp_ref = closedchain_reference(params, "S1")
    for rtol in (1e-12, 1e-9, 1e-6):
        atol = rtol * 1e-2
        t0 = time.perf_counter()
        t, tcp, y, sol = simulate(model, st, rtol=rtol, atol=atol, full=True)
        wall = time.perf_counter() - t0
        T = model.kinetic_energy(y)
        c = model.residuals(y)
        print(f"S1 IDA rtol {rtol:g}: max |tcp - closedchain tight| = "
              f"{max_error(tcp, tcp_ref):.2e} m, energy drift (max-min)/T0 = "
              f"{(T.max() - T.min()) / T[0]:.2e}, max |c| = {np.abs(c).max():.2e} m, "
              f"{wall:.3f} s")


if __name__ == "__main__":
    main()
