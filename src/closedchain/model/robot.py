"""Assembly of the planar parallel robot from its arms (paper §2.1-2.2, eqs. 9-14).

Each arm is one subsystem (:mod:`closedchain.model.arm`).  Newton's third law
eliminates the last arm's tip force, ``F_n = -(F_1 + ... + F_{n-1})``; the arms
are stacked to ``M q'' + C = G_F F + G_tau tau`` (eq. 9) with block-diagonal
``M``; the closure constraints are ``c = [r_1e - r_ne; ...; r_(n-1)e - r_ne]``
(eq. 10).  The state-space descriptor form (11)-(14) is returned as an
:class:`~closedchain.descriptor.system.InputAffineSystem` (eqs. 17-18).

The arm's derivation is cached on disk (keyed by the source of the modelling
modules), so a second start neither imports sympy nor re-derives anything.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np

from closedchain import cache
from closedchain.descriptor.system import InputAffineSystem
from closedchain.mechanics.mechanism import POSITION, Mechanism, SymbolTable
from closedchain.params import RobotParameters

N_ARM_PARAMS = 9
#: the entries of one arm's parameter vector (RobotParameters.vector)
ARM_PARAMETER_NAMES = ("r0x", "r0y", "l1", "l2", "m1", "m2", "Th1", "Th2", "me")


def _build_arm_function_text() -> str:
    """Derive one arm with sympy and serialise it as a CasADi function."""
    from closedchain.descriptor.compile import sympy_to_casadi
    from closedchain.model.arm import derive_arm

    eq = derive_arm()
    q = ca.SX.sym("q", 2)
    dq = ca.SX.sym("dq", 2)
    p = ca.SX.sym("p", N_ARM_PARAMS)
    syms = [*eq.q, *eq.dq, *eq.params]
    vals = ca.vertcat(q, dq, p)
    outs = [sympy_to_casadi(m, syms, vals) for m in (eq.M, eq.C, eq.G_F, eq.G_tau, eq.tip)]
    outs.append(sympy_to_casadi([eq.energy], syms, vals))
    fun = ca.Function(
        "arm", [q, dq, p], outs, ["q", "dq", "p"], ["M", "C", "G_F", "G_tau", "tip", "T"]
    )
    return fun.serialize()


def arm_function() -> tuple[ca.Function, bool]:
    """The arm's equations (eq. 8) as a CasADi function, and whether the cache had it."""
    key = cache.source_fingerprint("closedchain.model.arm", "closedchain.descriptor.compile")
    text, hit = cache.cached_text("arm", key, _build_arm_function_text)
    try:
        return ca.Function.deserialize(text), hit
    except RuntimeError:  # a damaged cache entry: derive again and overwrite it
        text = _build_arm_function_text()
        cache.store_text("arm", key, text)
        return ca.Function.deserialize(text), False


def state_names(n_arms: int) -> tuple[str, ...]:
    q = [f"q{i}{j}" for i in range(1, n_arms + 1) for j in (1, 2)]
    return tuple(q + ["d" + s for s in q])


def force_names(n_arms: int) -> tuple[str, ...]:
    return tuple(f"F{i}{ax}" for i in range(1, n_arms) for ax in ("x", "y"))


def torque_names(n_arms: int) -> tuple[str, ...]:
    return tuple(f"tau{i}" for i in range(1, n_arms + 1))


def constraint_names(n_arms: int) -> tuple[str, ...]:
    return tuple(f"c{k}" for k in range(1, 2 * (n_arms - 1) + 1))


@dataclass(frozen=True, eq=False)
class RobotModel:
    """The planar parallel robot as a descriptor system (eqs. 9-14).

    Build it with :func:`build_robot`.  ``system`` is the coupling control
    problem (eqs. 17-18) consumed by :func:`closedchain.cda.constraint_dynamics`.
    """

    params: RobotParameters
    system: InputAffineSystem
    build_time_s: float
    cache_hit: bool
    _arm: ca.Function = field(repr=False)

    @property
    def n_arms(self) -> int:
        return self.params.n_arms

    @property
    def n_coordinates(self) -> int:
        return 2 * self.n_arms

    @cached_property
    def numeric(self) -> dict[str, ca.Function]:
        """CasADi functions of ``(x, p)`` for M (dense), C, G_F, G_tau, c, J, tips, T."""
        s = self.system
        n = self.n_coordinates
        q = s.x[:n]
        ex = s.extras
        outs = {
            "M": ex["M"],
            "C": ex["C"],
            "G_F": ex["G_F"],
            "G_tau": ex["G_tau"],
            "c": s.c,
            "J": ca.jacobian(s.c, q),
            "tips": ex["tips"],
            "T": ex["T"],
        }
        return {k: ca.Function(k, [s.x, s.p], [v]) for k, v in outs.items()}

    def evaluate(self, name: str, x: Any) -> np.ndarray:
        """Evaluate one of :attr:`numeric` at ``x`` with this robot's parameters."""
        out = np.array(self.numeric[name](np.asarray(x, float), self.system.p_value))
        return out.ravel() if out.shape[1] == 1 else out

    def symbolic(self) -> dict[str, Any]:
        """The model in sympy: one arm (eq. 8), the assembly (eq. 9) and eq. (10).

        Keys: ``arm`` (:class:`~closedchain.model.arm.ArmEquations`), ``q``,
        ``dq``, ``F``, ``tau`` (symbol vectors), ``M`` (block diagonal), ``C``,
        ``G_F`` (with ``F_n = -(F_1 + ... + F_(n-1))``), ``G_tau``, ``constraints``
        and ``params`` (``{symbol: value}`` of every arm's parameters, arm ``i``'s
        symbols suffixed ``_i``).  For display and for users' own derivations;
        the numerics never go through sympy.
        """
        import sympy as sp

        from closedchain.model.arm import derive_arm

        eq = derive_arm()
        n = self.n_arms
        values = self.params.vector().reshape(n, N_ARM_PARAMS)
        q, dq, blocks, cs, gfs, gts, tips, pvals = [], [], [], [], [], [], [], {}
        for i in range(1, n + 1):
            sub = {s: sp.Symbol(f"{s}_{i}", real=True) for s in eq.params}
            pvals.update({sub[s]: float(v) for s, v in zip(eq.params, values[i - 1],
                                                              strict=True)})
            qi = [sp.Symbol(f"q{i}{j}", real=True) for j in (1, 2)]
            dqi = [sp.Symbol(f"dq{i}{j}", real=True) for j in (1, 2)]
            sub.update(dict(zip(eq.q, qi, strict=True)))
            sub.update(dict(zip(eq.dq, dqi, strict=True)))
            q += qi
            dq += dqi
            blocks.append(eq.M.subs(sub))
            cs.append(eq.C.subs(sub))
            gfs.append(eq.G_F.subs(sub))
            gts.append(eq.G_tau.subs(sub))
            tips.append(eq.tip.subs(sub))
        g_f = sp.zeros(2 * n, 2 * (n - 1))
        for i in range(n - 1):  # Newton's third law: F_n = -sum F_i
            g_f[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = gfs[i]
            g_f[2 * n - 2 :, 2 * i : 2 * i + 2] = -gfs[n - 1]
        return {
            "arm": eq,
            "q": sp.Matrix(q),
            "dq": sp.Matrix(dq),
            "F": sp.Matrix([sp.Symbol(nm, real=True) for nm in force_names(n)]),
            "tau": sp.Matrix([sp.Symbol(nm, real=True) for nm in torque_names(n)]),
            "M": sp.diag(*blocks),
            "C": sp.Matrix.vstack(*cs),
            "G_F": g_f,
            "G_tau": sp.diag(*gts),
            "constraints": sp.Matrix.vstack(*[tips[i] - tips[-1] for i in range(n - 1)]),
            "params": pvals,
        }


def build_robot(params: RobotParameters) -> RobotModel:
    """Assemble the robot of ``params`` (eqs. 9-14) into its coupling problem."""
    t0 = time.perf_counter()
    arm, hit = arm_function()
    n = params.n_arms
    q = ca.SX.sym("q", 2 * n)
    dq = ca.SX.sym("dq", 2 * n)
    p = ca.SX.sym("p", N_ARM_PARAMS * n)
    energy: ca.SX | int
    blocks, cs, gfs, gts, tips, energy = [], [], [], [], [], 0
    for i in range(n):
        rows = slice(2 * i, 2 * i + 2)
        m_i, c_i, gf_i, gt_i, tip_i, t_i = arm(
            q[rows], dq[rows], p[N_ARM_PARAMS * i : N_ARM_PARAMS * (i + 1)]
        )
        blocks.append((rows, m_i))
        cs.append(c_i)
        gfs.append(gf_i)
        gts.append(gt_i)
        tips.append(tip_i)
        energy = energy + t_i
    nf = 2 * (n - 1)
    g_f = ca.SX(2 * n, nf)
    g_tau = ca.SX(2 * n, n)
    for i in range(n):
        g_tau[2 * i : 2 * i + 2, i] = gts[i]
    for i in range(n - 1):  # F_i acts on tip i; F_n = -sum F_i acts on tip n
        g_f[2 * i : 2 * i + 2, 2 * i : 2 * i + 2] = gfs[i]
        g_f[2 * n - 2 :, 2 * i : 2 * i + 2] = -gfs[n - 1]
    c = ca.vertcat(*[tips[i] - tips[n - 1] for i in range(n - 1)])
    mass = ca.diagcat(*[b for _, b in blocks])
    C = ca.vertcat(*cs)
    system = InputAffineSystem.mechanical(
        q,
        dq,
        blocks,
        C,
        g_f,
        g_tau,
        c,
        p=p,
        p_value=params.vector(),
        state_names=state_names(n),
        fictitious_names=force_names(n),
        input_names=torque_names(n),
        output_names=constraint_names(n),
        extras={"M": mass, "C": C, "G_F": g_f, "G_tau": g_tau,
                "tips": ca.vertcat(*tips), "T": energy},
        name=f"{n}-arm parallel robot",
    )
    return RobotModel(
        params=params,
        system=system,
        build_time_s=time.perf_counter() - t0,
        cache_hit=hit,
        _arm=arm,
    )


def robot_mechanism(params: RobotParameters | None = None) -> Mechanism:
    """The paper's robot as a :class:`~closedchain.mechanics.Mechanism` (one producer of many).

    The per-arm Lagrange subsystems and their assembly (eqs. 8-14) are those of
    :func:`build_robot`; the mechanism adds names and declared outputs: ``tips``
    (every arm's tip, x then y), ``x_tcp``/``y_tcp`` (arm 1's tip, paper eq.
    27), ``kinetic_energy`` and ``energy`` (the same: the robot has no potential
    energy, paper eq. 5).  The constraint forces are the joint forces ``F``
    (``G_F = J^T``, so ``lambda = F``).
    """
    from closedchain.params import default_parameters

    params = params or default_parameters()
    model = build_robot(params)
    s = model.system
    n = params.n_arms
    names = state_names(n)
    tips = s.extras["tips"]
    declared = {"tips": tips, "x_tcp": tips[0], "y_tcp": tips[1],
                "kinetic_energy": s.extras["T"], "energy": s.extras["T"]}

    def table() -> SymbolTable:
        import sympy as sp

        vals = {sp.Symbol(nm, real=True): s.x[i] for i, nm in enumerate(names)}
        for i, nm in enumerate(names[: 2 * n]):  # q' = dq
            vals[sp.Symbol(f"{nm}_dot", real=True)] = s.x[2 * n + i]
        inputs = tuple(sp.Symbol(nm, real=True) for nm in torque_names(n))
        return SymbolTable(vals, inputs)

    return Mechanism(
        system=s, coordinates=names[: 2 * n], speeds=names[2 * n :],
        constraints=constraint_names(n), inputs=torque_names(n),
        constraint_levels=(POSITION,) * s.n_constraints, declared_outputs=declared,
        conservative=True, name=s.name, build_time_s=model.build_time_s,
        cache_hit=model.cache_hit,
        parameters={f"{k}_{i + 1}": float(v) for i, row in
                    enumerate(params.vector().reshape(n, N_ARM_PARAMS))
                    for k, v in zip(ARM_PARAMETER_NAMES, row, strict=True)},
        symbol_table=table, producer=model, default_state=_home_state(params),
    )


def _home_state(params: RobotParameters) -> np.ndarray:
    from closedchain.model.kinematics import inverse_kinematics

    q = inverse_kinematics(params.arms, params.home_position, where=" (home position)")
    return np.r_[q, np.zeros_like(q)]
