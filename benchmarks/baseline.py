"""A straightforward implementation of the S3 closed loop, for comparison.

This is the "obvious" way to simulate scenario S3 (robot.md, paper §3.3-3.5,
§4), written independently of closedchain's CDA, feedback and code generation:

* the arm's equations come from :func:`closedchain.model.arm.derive_arm`
  (sympy, the same Lagrange derivation), each arm's numeric parameters are
  substituted, and the full robot matrices ``M(q)``, ``C(q, dq)``, ``G_F(q)``,
  ``G_tau(q)``, the constraint ``c(q)``, its Jacobian ``J(q)``, ``dJ/dt dq``,
  arm 1's tip ``y(q)``, its Jacobian ``J1(q)`` and ``dJ1/dt dq`` are built
  with sympy and turned into numpy functions by :func:`sympy.lambdify`;
* at every right-hand-side call: ``Minv = inv(M)``, ``A = J Minv G_F``,
  the coupling feedback ``F = r11 + f1 tau`` with
  ``r11 = solve(A, -50 c' - 625 c - dJ dq - J Minv (-C))`` and
  ``f1 = -solve(A, J Minv G_tau)`` (so ``c'' + 50 c' + 625 c = 0``), then
  the I/O-linearizing controller of §3.5: ``y = arm-1 tip`` (relative degree
  2, poles -5, -5), ``y3 = tau1 + tau2 + tau3`` (relative degree 0), the 3x3
  decoupling matrix ``D = [J1 Minv (G_F f1 + G_tau); 1 1 1]`` and
  ``tau = solve(D, [v; y3] - [J1 qdd_a + dJ1 dq; 0])``;
* the reference is :func:`closedchain.simulation.reference.s3_reference`
  from ``P_s = home + (-0.06, -0.05)``; the prestress is ``y3 = 0`` before
  2 s and ``-10`` N m after;
* S3 is integrated piecewise over the same breakpoints as closedchain with
  ``solve_ivp(method="DOP853")``.

The start state is computed here too (closed-form inverse kinematics of
``P_s`` plus the angle offsets), not taken from closedchain.

Run on its own::

    cd /work/main && PYTHONPATH=src .venv/bin/python benchmarks/baseline.py
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
import sympy as sp
from scipy.integrate import solve_ivp

from closedchain.model.arm import derive_arm
from closedchain.params import RobotParameters, default_parameters
from closedchain.simulation.reference import Reference, s3_reference

#: S3 (robot.md)
S3_OFFSET = (-0.06, -0.05)
S3_ANGLE_OFFSETS_DEG = (5.0, -4.0, -3.0, 2.0, 4.0, -3.0)
S3_DURATION = 4.0
S3_PRESTRESS = ((2.0, -10.0),)


def char_poly(poles: tuple[float, ...], order: int = 2) -> np.ndarray:
    """``[a0, a1, ...]`` of ``prod (s - p) = s^n + ... + a1 s + a0`` (one pole repeated)."""
    poles = tuple(poles)
    if len(poles) != order:
        poles = (poles[0],) * order
    return np.real(np.poly(poles))[1:][::-1].copy()


@dataclass
class BaselineModel:
    """Lambdified robot matrices of one robot (3 arms)."""

    params: RobotParameters
    funcs: dict[str, Any]
    build_time_s: float
    alpha: np.ndarray  # coupling: c'' + alpha[1] c' + alpha[0] c = 0
    kappa: np.ndarray  # tracking: e'' + kappa[1] e' + kappa[0] e = 0


def build_baseline(params: RobotParameters | None = None, *, cse: bool = False) -> BaselineModel:
    """Substitute each arm's numbers into the sympy arm and lambdify the full matrices."""
    params = params or default_parameters()
    t0 = time.perf_counter()
    eq = derive_arm()
    n = params.n_arms
    if n != 3:
        raise ValueError("the baseline implements the 3-arm S3 controller only")
    q = sp.symbols(" ".join(f"q{i}{j}" for i in range(1, n + 1) for j in (1, 2)), real=True)
    dq = sp.symbols(" ".join(f"dq{i}{j}" for i in range(1, n + 1) for j in (1, 2)), real=True)
    pv = params.vector().reshape(n, -1)
    Ms, Cs, GFs, Gts, tips = [], [], [], [], []
    for i in range(n):
        sub = {eq.q[0]: q[2 * i], eq.q[1]: q[2 * i + 1],
               eq.dq[0]: dq[2 * i], eq.dq[1]: dq[2 * i + 1]}
        sub.update({s: sp.Float(float(v)) for s, v in zip(eq.params, pv[i], strict=True)})
        Ms.append(eq.M.subs(sub))
        Cs.append(eq.C.subs(sub))
        GFs.append(eq.G_F.subs(sub))
        Gts.append(eq.G_tau.subs(sub))
        tips.append(eq.tip.subs(sub))
    M = sp.diag(*Ms)
    C = sp.Matrix.vstack(*Cs)
    # F_i acts on tip i (i < n), F_n = -(F_1 + ... + F_{n-1}) on tip n (Newton's third law)
    G_F = sp.zeros(2 * n, 2 * (n - 1))
    for i in range(n - 1):
        G_F[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = GFs[i]
        G_F[2 * n - 2 :, 2 * i : 2 * i + 2] = -GFs[n - 1]
    G_tau = sp.zeros(2 * n, n)
    for i in range(n):
        G_tau[2 * i : 2 * i + 2, i] = Gts[i]
    c = sp.Matrix.vstack(*[tips[i] - tips[n - 1] for i in range(n - 1)])
    qv, dqv = sp.Matrix(q), sp.Matrix(dq)
    J = c.jacobian(qv)
    dJdq = (J * dqv).jacobian(qv) * dqv
    y = tips[0]
    J1 = y.jacobian(qv)
    dJ1dq = (J1 * dqv).jacobian(qv) * dqv
    exprs = {"M": M, "C": C, "G_F": G_F, "G_tau": G_tau, "c": c, "J": J, "dJdq": dJdq,
             "y": y, "J1": J1, "dJ1dq": dJ1dq}
    args = (list(q), list(dq))
    funcs = {k: sp.lambdify(args, v, modules="numpy", cse=cse) for k, v in exprs.items()}
    alpha = char_poly(params.controller.coupling_poles)
    kappa = char_poly(params.controller.tracking_poles)
    return BaselineModel(params, funcs, time.perf_counter() - t0, alpha, kappa)


def start_state(params: RobotParameters) -> tuple[np.ndarray, np.ndarray]:
    """S3's inconsistent start: closed-form IK of ``P_s`` plus the angle offsets."""
    home = np.array(params.home_position)
    p_s = home + np.array(S3_OFFSET)
    q = []
    for arm in params.arms:
        (bx, by), (l1, l2) = arm.base, arm.lengths
        dx, dy = p_s[0] - bx, p_s[1] - by
        rho = math.hypot(dx, dy)
        alpha = math.acos((l1 * l1 + rho * rho - l2 * l2) / (2 * l1 * rho))
        q1 = math.atan2(dy, dx) - arm.elbow * alpha
        q2 = math.atan2(dy - l1 * math.sin(q1), dx - l1 * math.cos(q1))
        q += [q1, q2]
    q = np.array(q) + np.deg2rad(S3_ANGLE_OFFSETS_DEG)
    return np.r_[q, np.zeros(6)], p_s


class BaselineLoop:
    """The S3 closed loop evaluated with numpy at every call."""

    def __init__(self, model: BaselineModel, reference: Reference) -> None:
        self.m = model
        self.ref = reference
        self.ones = np.ones((1, model.params.n_arms))

    def evaluate(self, t: float, x: np.ndarray, y3: float):
        """``(xdot, tau, F, c)`` at ``t, x`` with the prestress command ``y3``."""
        f = self.m.funcs
        a0, a1 = self.m.alpha
        k0, k1 = self.m.kappa
        q, dq = x[:6], x[6:]
        M = f["M"](q, dq)
        C = f["C"](q, dq).ravel()
        GF = f["G_F"](q, dq)
        Gt = f["G_tau"](q, dq)
        c = f["c"](q, dq).ravel()
        J = f["J"](q, dq)
        dJdq = f["dJdq"](q, dq).ravel()
        y = f["y"](q, dq).ravel()
        J1 = f["J1"](q, dq)
        dJ1dq = f["dJ1dq"](q, dq).ravel()
        # coupling feedback: c'' + a1 c' + a0 c = 0, F = r11 + f1 tau
        Minv = np.linalg.inv(M)
        JMi = J @ Minv
        A = JMi @ GF
        cd = J @ dq
        r11 = np.linalg.solve(A, -a1 * cd - a0 * c - dJdq - JMi @ (-C))
        f1 = -np.linalg.solve(A, JMi @ Gt)
        Bq = GF @ f1 + Gt  # q'' = qdd_a + Minv Bq tau
        qdd_a = Minv @ (-C + GF @ r11)
        # I/O linearization on N (§3.5): y'' = J1 q'' + dJ1 dq
        J1Mi = J1 @ Minv
        D = np.vstack([J1Mi @ Bq, self.ones])
        b = np.r_[J1 @ qdd_a + dJ1dq, 0.0]
        yr, dyr, ddyr = self.ref(t)
        v = ddyr - k1 * (J1 @ dq - dyr) - k0 * (y - yr)
        tau = np.linalg.solve(D, np.r_[v, y3] - b)
        qdd = qdd_a + Minv @ (Bq @ tau)
        return np.r_[dq, qdd], tau, r11 + f1 @ tau, c

    def rhs(self, t: float, x: np.ndarray, y3: float) -> np.ndarray:
        return self.evaluate(t, x, y3)[0]


def breakpoints(reference: Reference, duration: float = S3_DURATION) -> list[float]:
    bk = {0.0, duration}
    bk |= {b for b in reference.breakpoints if 0 < b < duration}
    bk |= {t for t, _ in S3_PRESTRESS if 0 < t < duration}
    return sorted(bk)


def y3_at(t: float) -> float:
    val = 0.0
    for ts, v in S3_PRESTRESS:
        if t >= ts:
            val = v
    return val


def simulate_s3(
    model: BaselineModel | None = None,
    *,
    rtol: float = 1e-9,
    atol: float = 1e-11,
    dt: float = 1e-3,
    method: str = "DOP853",
) -> dict[str, Any]:
    """Integrate S3 piecewise; returns samples and statistics."""
    model = model or build_baseline()
    x0, p_s = start_state(model.params)
    ref = s3_reference(tuple(p_s))
    loop = BaselineLoop(model, ref)
    bk = breakpoints(ref)
    n_s = int(math.floor(S3_DURATION / dt + 1e-9)) + 1
    ts = np.arange(n_s) * dt
    all_t, all_x = [], []
    nfev = 0
    wall = 0.0
    x = x0.copy()
    for ia in range(len(bk) - 1):
        ta, tb = bk[ia], bk[ia + 1]
        last = ia == len(bk) - 2
        y3 = y3_at(0.5 * (ta + tb))
        mask = (ts >= ta - 1e-12) & ((ts < tb - 1e-12) | last)
        keep = np.clip(ts[mask], ta, tb)
        t_eval = keep if (keep.size and keep[-1] == tb) else np.r_[keep, tb]
        tw = time.perf_counter()
        sol = solve_ivp(loop.rhs, (ta, tb), x, method=method, t_eval=t_eval,
                        rtol=rtol, atol=atol, args=(y3,))
        wall += time.perf_counter() - tw
        if sol.status != 0:
            raise RuntimeError(f"baseline integration failed in [{ta}, {tb}]: {sol.message}")
        nfev += sol.nfev
        all_t.append(sol.t[: keep.size])
        all_x.append(sol.y[:, : keep.size].T)
        x = sol.y[:, -1].copy()
    t = np.concatenate(all_t)
    xx = np.vstack(all_x)
    outs = [loop.evaluate(tk, xk, y3_at(tk)) for tk, xk in zip(t, xx, strict=True)]
    return {
        "t": t,
        "x": xx,
        "tau": np.array([o[1] for o in outs]),
        "F": np.array([o[2] for o in outs]),
        "c": np.array([o[3] for o in outs]),
        "nfev": nfev,
        "wall_time_s": wall,
        "us_per_rhs": 1e6 * wall / max(nfev, 1),
        "breakpoints": bk,
        "x0": x0,
        "loop": loop,
    }


def main() -> None:
    model = build_baseline()
    print(f"baseline build (sympy substitute + lambdify): {model.build_time_s:.2f} s")
    res = simulate_s3(model)
    print(f"S3 baseline: wall {res['wall_time_s']:.3f} s, nfev {res['nfev']}, "
          f"{res['us_per_rhs']:.1f} us per RHS evaluation")
    y3 = np.array([y3_at(t) for t in res["t"]])
    print(f"max |sum tau - y3| = {np.max(np.abs(res['tau'].sum(1) - y3)):.2e} N m")
    print(f"max |c| after 0.5 s = {np.max(np.abs(res['c'][res['t'] >= 0.5])):.2e} m")


if __name__ == "__main__":
    main()
