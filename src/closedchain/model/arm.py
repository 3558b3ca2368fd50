"""One arm of the parallel robot as its own subsystem (paper §2.1, eqs. 1-8).

The arm is a two-link planar chain: an active link (length ``l1``, mass ``m1``,
inertia ``Th1`` about its centre of mass) driven by the torque ``tau`` at the
base ``r0``, a passive link (``l2``, ``m2``, ``Th2``) and, at the tip, a
particle ``me`` (the arm's share of the TCP mass, eq. 4).  The force ``F`` that
the central joint exerts on the tip is an external load.

The equations of motion are derived with :mod:`sympy.physics.mechanics` by
Lagrange's method (eq. 6) from the kinetic energy (eq. 4) with the loads of
eq. (7); no Lagrangian derivative is written by hand.  The arm's parameters
are symbols, so one derivation serves every arm.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import sympy as sp

#: Names of one arm's parameters, in the order of ``RobotParameters.vector()``.
ARM_PARAMETER_NAMES = ("r0x", "r0y", "l1", "l2", "m1", "m2", "Th1", "Th2", "me")


@dataclass(frozen=True)
class ArmEquations:
    """Equations of motion of one arm (paper eq. 8).

    ``M(q) q'' + C(q', q) = G_F(q) F + G_tau(q) tau`` with ``q = (q1, q2)``
    absolute link angles, ``F = (Fx, Fy)`` the tip force and ``tau`` the drive
    torque.  ``tip`` is ``r_e(q)`` (eq. 1), ``energy`` the kinetic energy (eq. 4).
    """

    q: tuple[sp.Symbol, sp.Symbol]
    dq: tuple[sp.Symbol, sp.Symbol]
    F: tuple[sp.Symbol, sp.Symbol]
    tau: sp.Symbol
    params: tuple[sp.Symbol, ...]
    M: sp.Matrix
    C: sp.Matrix
    G_F: sp.Matrix
    G_tau: sp.Matrix
    tip: sp.Matrix
    energy: sp.Expr


def parameter_symbols() -> tuple[sp.Symbol, ...]:
    """The symbols of one arm's parameters (see :data:`ARM_PARAMETER_NAMES`)."""
    return tuple(sp.symbols(" ".join(ARM_PARAMETER_NAMES), real=True))


def _simplify(expr: sp.Expr) -> sp.Expr:
    """``cos q1 cos q2 + sin q1 sin q2 -> cos(q1 - q2)`` and common factors out: the arm's
    entries in the paper's form (eq. 8), at a third of :func:`sympy.simplify`'s cost."""
    return sp.factor_terms(sp.trigsimp(expr))


@lru_cache(maxsize=1)
def derive_arm() -> ArmEquations:
    """Derive one arm's equations of motion by Lagrange's method (eqs. 1-8).

    Frames, points, two rigid bodies and a particle are declared with
    :mod:`sympy.physics.mechanics`; :class:`~sympy.physics.mechanics.LagrangesMethod`
    forms eq. (6) with the tip force and the drive torque as loads (eq. 7).
    """
    from sympy.physics import mechanics as me

    q1, q2 = me.dynamicsymbols("q1 q2")
    dq1, dq2 = me.dynamicsymbols("q1 q2", 1)
    r0x, r0y, l1, l2, m1, m2, th1, th2, m_e = parameter_symbols()
    fx, fy, tau = sp.symbols("Fx Fy tau", real=True)

    frame_n = me.ReferenceFrame("N")
    link1 = frame_n.orientnew("A", "Axis", (q1, frame_n.z))  # absolute angle q_i1
    link2 = frame_n.orientnew("B", "Axis", (q2, frame_n.z))  # absolute angle q_i2
    link1.set_ang_vel(frame_n, dq1 * frame_n.z)  # eq. (3)
    link2.set_ang_vel(frame_n, dq2 * frame_n.z)

    base = me.Point("O")
    base.set_vel(frame_n, 0)
    g1 = base.locatenew("G1", l1 / 2 * link1.x)
    elbow = base.locatenew("E", l1 * link1.x)
    g2 = elbow.locatenew("G2", l2 / 2 * link2.x)
    tip = elbow.locatenew("P", l2 * link2.x)
    for point, frame, origin in ((g1, link1, base), (elbow, link1, base)):
        point.v2pt_theory(origin, frame_n, frame)
    g2.v2pt_theory(elbow, frame_n, link2)
    tip.v2pt_theory(elbow, frame_n, link2)

    body1 = me.RigidBody("link1", g1, link1, m1, (me.inertia(link1, 0, 0, th1), g1))
    body2 = me.RigidBody("link2", g2, link2, m2, (me.inertia(link2, 0, 0, th2), g2))
    tcp = me.Particle("tcp", tip, m_e)  # the arm's share m_ie of the TCP mass (eq. 4)

    lagrangian = me.Lagrangian(frame_n, body1, body2, tcp)  # eq. (5): U = 0
    loads = [(tip, fx * frame_n.x + fy * frame_n.y), (link1, tau * frame_n.z)]  # eq. (7)
    method = me.LagrangesMethod(lagrangian, [q1, q2], forcelist=loads, frame=frame_n)
    method.form_lagranges_equations()

    qs = sp.symbols("q1 q2", real=True)
    dqs = sp.symbols("dq1 dq2", real=True)
    plain = {dq1: dqs[0], dq2: dqs[1]}
    plain_q = {q1: qs[0], q2: qs[1]}

    def _plain(expr):
        return sp.expand(sp.sympify(expr).subs(plain).subs(plain_q))

    mass = method.mass_matrix.applyfunc(_plain)
    forcing = method.forcing.applyfunc(_plain)
    g_f = forcing.jacobian([fx, fy]).applyfunc(_simplify)
    g_tau = forcing.jacobian([tau]).applyfunc(_simplify)
    coriolis = (-(forcing - g_f * sp.Matrix([fx, fy]) - g_tau * tau)).applyfunc(_simplify)
    mass = mass.applyfunc(_simplify)
    tip_pos = sp.Matrix(
        [
            r0x + tip.pos_from(base).dot(frame_n.x),
            r0y + tip.pos_from(base).dot(frame_n.y),
        ]
    ).applyfunc(_plain)
    energy = _simplify(_plain(sum(b.kinetic_energy(frame_n) for b in (body1, body2, tcp))))
    return ArmEquations(
        q=qs,
        dq=dqs,
        F=(fx, fy),
        tau=tau,
        params=parameter_symbols(),
        M=mass,
        C=coriolis,
        G_F=g_f,
        G_tau=g_tau,
        tip=tip_pos,
        energy=energy,
    )
