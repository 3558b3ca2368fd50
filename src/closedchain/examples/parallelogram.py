"""A parallelogram linkage with a third parallel crank: a redundant closure.

Three identical cranks (slender rods of length ``L`` and mass ``m``) are
pinned to the ground at ``A1 = (0, 0)``, ``A2 = (d, 0)`` and
``A3 = (d/2, h)``, with the absolute angles ``q1, q2, q3`` (speeds
``u1, u2, u3``).  A coupler -- a uniform triangular plate of mass ``M`` whose
vertices sit at the same offsets as the pivots, ``(0, 0), (d, 0), (d/2, h)``
-- is pinned by its first vertex to the tip of crank 1, at the angle ``q4``
*relative to crank 1* (speed ``u4``).  The loops are closed by four holonomic
equations, "coupler vertex ``i`` = tip of crank ``i``" in ``N.x`` and
``N.y`` for ``i = 2`` (``h1, h2``) and ``i = 3`` (``h3, h4``).  Gravity acts
along ``-N.y``; a drive torque ``T(t)`` acts between the ground and crank 1.

Only three of the four closure equations are independent: on the manifold N
every crank keeps one angle ``theta`` and the coupler translates
(``q1 = q2 = q3 = theta``, ``q4 = -theta``), and the closures' Jacobian has
rank 3 there.  closedchain reports one redundant equation, dim N = 2 in 8 and
one degree of freedom; the constraint forces are statically indeterminate,
and the ones it reports are the minimum-norm solution.

The third pivot is deliberately off the line ``A1 A2`` (``h != 0``): at the
dead centre ``theta = 0 (mod pi)`` cranks 1, 2 and the coupler are collinear
and the plain parallelogram's closure loses rank (it may fold into an
anti-parallelogram); crank 3 carries the linkage through it, and the rank of
the closures stays 3 at every angle.

Independent check (``tests/test_example_parallelogram.py``): on N the motion
obeys the one-degree-of-freedom equation

    J theta'' = -g (3 m L / 2 + M L) cos(theta) + T,   J = 3 m L^2 / 3 + M L^2

(each crank turns about its pivot, inertia ``m L^2 / 3``; the coupler
translates with the tip of crank 1, so only its mass enters).  The simulated
angles agree with it through both dead centres to about 1e-8 rad at the
default rtol 1e-9 (4e-10 rad at rtol 1e-10); the minimum-norm constraint forces
agree with a sympy saddle-point solve (numpy's minimum-norm least squares) to
about 1e-11 relative, and are orthogonal to the null space of ``G^T``.

Near a dead centre (within about 0.1 rad) :func:`closedchain.analyze`, and so
a run *started* there, currently reports the state as not regular (the
algorithm's fixed choice of independent closure equations includes the one
that is redundant at the dead centre); runs that pass through it are fine,
the feedback choosing the independent equations at every evaluation.

Default values: ``L`` = 0.43 m, ``d`` = 0.31 m, ``h`` = 0.17 m,
``m`` = 0.83 kg, ``M`` = 1.27 kg, ``g`` = 9.81 m/s^2; the default run starts
at rest at ``theta = 0.61`` rad and swings through both dead centres.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NAME = "parallelogram"
DESCRIPTION = ("a parallelogram with a third parallel crank: a redundant closure, "
               "minimum-norm forces")
DEFAULTS = {"L": 0.43, "d": 0.31, "h": 0.17, "m": 0.83, "M": 1.27, "g": 9.81}
#: the default run: start angle of the cranks (rad, from rest), torque amplitude (N m)
#: and frequency (Hz) of T(t) = A sin(2 pi f t), duration (s)
THETA0, TORQUE_AMPLITUDE, TORQUE_FREQUENCY, DURATION = 0.61, 0.15, 0.4, 3.0


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: three cranks, the coupler, the four closures.

    Parameters
    ----------
    **values : float
        Any of :data:`DEFAULTS` (``L, d, h, m, M, g``).
    """
    import sympy as sp
    from sympy.physics import mechanics as me

    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"parallelogram.system: unknown parameters {sorted(unknown)}")
    q1, q2, q3, q4, u1, u2, u3, u4 = me.dynamicsymbols("q1:5, u1:5")
    torque = me.dynamicsymbols("T")
    L, d, h, m, M, g = sp.symbols("L d h m M g")
    N = me.ReferenceFrame("N")
    ground = me.RigidBody("ground", frame=N)
    offsets = [(0, 0), (d, 0), (d / 2, h)]  # the pivots, and the coupler's vertices
    cranks = []
    for i in range(3):
        frame, centre = me.ReferenceFrame(f"C{i + 1}"), me.Point(f"c{i + 1}")
        cranks.append(me.RigidBody(f"crank{i + 1}", centre, frame, m,
                                   (me.inertia(frame, 0, 0, m * L**2 / 12), centre)))
    # a uniform triangular plate: I_G = M (a^2 + b^2 + c^2) / 36 over its sides
    frame_c, centre_c = me.ReferenceFrame("K"), me.Point("k")
    coupler = me.RigidBody("coupler", centre_c, frame_c, M,
                           (me.inertia(frame_c, 0, 0, M * (3 * d**2 + 4 * h**2) / 72), centre_c))
    cx = sum(o[0] for o in offsets) / 3
    cy = sum(o[1] for o in offsets) / 3
    system = me.System.from_newtonian(ground)
    for crank, (ox, oy), q, u in zip(cranks, offsets, (q1, q2, q3), (u1, u2, u3), strict=True):
        system.add_joints(me.PinJoint(f"A{crank.name[-1]}", ground, crank, coordinates=q,
                                      speeds=u, parent_point=ox * N.x + oy * N.y,
                                      child_point=-L / 2 * crank.x, joint_axis=N.z))
    system.add_joints(me.PinJoint("B1", cranks[0], coupler, coordinates=q4, speeds=u4,
                                  parent_point=L / 2 * cranks[0].x,
                                  child_point=-cx * coupler.x - cy * coupler.y,
                                  joint_axis=cranks[0].z))
    closures = []
    for i in (1, 2):
        tip = cranks[i].masscenter.locatenew(f"tip{i + 1}", L / 2 * cranks[i].x)
        vertex = centre_c.locatenew(f"vertex{i + 1}", (offsets[i][0] - cx) * coupler.x
                                    + (offsets[i][1] - cy) * coupler.y)
        loop = vertex.pos_from(tip)
        closures += [loop.dot(N.x), loop.dot(N.y)]
    system.add_holonomic_constraints(*closures)
    system.apply_uniform_gravity(-g * N.y)
    system.add_loads(me.Torque(cranks[0], torque * N.z), me.Torque(ground, -torque * N.z))
    vals = {**DEFAULTS, **values}
    constants = {L: vals["L"], d: vals["d"], h: vals["h"], m: vals["m"], M: vals["M"],
                 g: vals["g"]}
    return system, [torque], constants


def mechanism(**values: float) -> Any:
    """The redundant parallelogram as a closedchain Mechanism (all four angles kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = system(**values)
    return Mechanism.from_system(sys_, inputs, constants, name="parallelogram, third crank")


def on_manifold(theta: float, omega: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """The state on N with every crank at ``theta`` turning at ``omega`` (coupler translating)."""
    return (np.array([theta, theta, theta, -theta]),
            np.array([omega, omega, omega, -omega]))


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """At rest with every crank at :data:`THETA0` (the coupler level), Newton-polished onto N."""
    from closedchain.mechanics.consistent import consistent_state

    q0, u0 = on_manifold(THETA0)
    return consistent_state(mech, q=q0, u=u0, keep=["q1", "u1"])


def crank_torque(t: float) -> float:
    """The default run's drive torque T(t) (N m)."""
    return TORQUE_AMPLITUDE * np.sin(2.0 * np.pi * TORQUE_FREQUENCY * t)  # numpy: traceable


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-3, duration: float = DURATION) -> Any:
    """The default run: from :func:`start`, under gravity and the sinusoidal torque, 3 s.

    The cranks swing down through the dead centre ``theta = 0``, round the
    bottom, through ``theta = -pi`` and back.
    """
    from closedchain.simulation.core import simulate_mechanism

    mech = mech or mechanism()
    q0, u0 = start(mech)
    return simulate_mechanism(mech, duration, q0, u0, inputs={"T": crank_torque},
                              method=method, rtol=rtol, atol=atol, dt=dt)


def main(out: str | None = None) -> Any:
    """Run the default simulation, print its figures, write the files into ``out``."""
    from closedchain.examples._report import report

    traj = run()
    theta = traj.q[:, 0]
    return report(traj, out, f"crank angle from {theta.min():.3f} to {theta.max():.3f} rad "
                  f"(dead centres at 0 and -pi); max |lambda| "
                  f"{np.max(np.abs(traj.constraint_forces)):.3g} N (minimum-norm)")


if __name__ == "__main__":  # pragma: no cover
    main()
