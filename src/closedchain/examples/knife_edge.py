"""A knife edge (a sled, a Chaplygin sleigh with the contact at its centre) on a plane.

A rigid body of mass ``m`` and central moment of inertia ``I`` (about the
vertical) slides on the horizontal plane of the Newtonian frame ``N``; its
frame ``B`` is turned by the heading ``theta`` about ``N.z``, and its blade,
along ``B.x``, touches the plane at the mass centre ``P``.  The kinematics are
written by hand: coordinates ``x, y`` (the position of ``P``) and ``theta``,
speeds ``u_x, u_y`` (the velocity of ``P`` in ``N``) and ``omega`` (the turn
rate), the kinematic equations ``x' = u_x, y' = u_y, theta' = omega``.  The
blade cannot slip sideways, a velocity-level (nonholonomic) closure::

    -u_x sin(theta) + u_y cos(theta) = 0        (P's velocity along B.y)

The inputs are a forward force ``F`` along ``B.x`` at ``P`` and a steering
torque ``T`` about ``N.z``.  Gravity is normal to the plane and balanced by
the contact, so it is left out.

closedchain keeps all three speeds; the closure's force (the lateral force of
the blade on the sled, along ``B.y``) is a fictitious input.  A velocity-level
closure removes a speed but no coordinate: dim N = 6 - 1 = 5 in 6, 2 degrees
of freedom (independent speeds), and the configuration space stays
3-dimensional (the sled reaches every ``x, y, theta``).

By hand, with ``v`` the forward speed (``u = v B.x`` on N) and the contact at
the mass centre: ``m v' = F``, ``I omega' = T``, and the blade supplies the
centripetal force, ``lambda = m v omega`` (``M u' = f + G^T lambda`` with
``G = [-sin theta, cos theta, 0]``).  Without inputs the sled runs on a circle
of radius ``v / omega`` at constant speed, and its kinetic energy is
conserved.  ``tests/test_example_knife_edge.py`` checks all of this at rtol
1e-10: the circle to 2e-12 m over 2 s, the kinetic energy to 1e-12 J, the
constant-F-and-T motion against the hand-derived minimal ODE to 1e-12 m and
sympy's reduced equations (``u_y`` dependent), ``lambda = m v omega`` to 1e-9 N
and sympy's saddle-point multiplier, and the single-pole decay
``c' + 25 c = 0`` of a lateral slip to 2e-9 m/s.

Default values: ``m`` = 1.37 kg, ``I`` = 0.083 kg m^2.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

NAME = "knife_edge"
DESCRIPTION = "a knife edge (sled) on a plane: a velocity-level (nonholonomic) closure"
DEFAULTS = {"m": 1.37, "I": 0.083}
#: the default run: forward force F(t) = FORCE_AMPLITUDE sin(2 pi FORCE_FREQUENCY t) (N, Hz),
#: constant steering torque (N m), duration (s)
FORCE_AMPLITUDE, FORCE_FREQUENCY, STEERING_TORQUE, DURATION = 0.9, 0.45, -0.013, 4.0
#: the default start: heading (rad), forward speed (m/s), turn rate (rad/s)
START_HEADING, START_SPEED, START_TURN_RATE = 0.31, 0.74, 1.15


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: the sled, hand-written kinematics, F and T."""
    import sympy as sp
    from sympy.physics import mechanics as me

    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"knife_edge.system: unknown parameters {sorted(unknown)}")
    x, y, theta = me.dynamicsymbols("x y theta")
    u_x, u_y, omega = me.dynamicsymbols("u_x u_y omega")
    force, torque = me.dynamicsymbols("F T")
    m, inertia = sp.symbols("m I")
    N = me.ReferenceFrame("N")
    origin = me.Point("O")
    origin.set_vel(N, 0)
    B = me.ReferenceFrame("B")
    B.orient_axis(N, N.z, theta)
    B.set_ang_vel(N, omega * N.z)
    P = origin.locatenew("P", x * N.x + y * N.y)
    P.set_vel(N, u_x * N.x + u_y * N.y)
    sled = me.RigidBody("Sled", P, B, m, (me.inertia(B, 0, 0, inertia), P))
    system = me.System(N, origin)
    system.add_coordinates(x, y, theta)
    system.add_speeds(u_x, u_y, omega)
    system.add_kdes(x.diff() - u_x, y.diff() - u_y, theta.diff() - omega)
    system.add_bodies(sled)
    system.add_nonholonomic_constraints(-u_x * sp.sin(theta) + u_y * sp.cos(theta))
    system.add_loads(me.Force(P, force * B.x), me.Torque(B, torque * N.z))
    vals = {**DEFAULTS, **values}
    return system, [force, torque], {m: vals["m"], inertia: vals["I"]}


def mechanism(**values: float) -> Any:
    """The knife edge as a closedchain Mechanism (``u_x, u_y, omega`` all kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = system(**values)
    return Mechanism.from_system(sys_, inputs, constants, name="knife edge")


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """At the origin, heading 0.31 rad, 0.74 m/s forward, turning at 1.15 rad/s."""
    from closedchain.mechanics.consistent import consistent_state

    c, s = math.cos(START_HEADING), math.sin(START_HEADING)
    return consistent_state(mech, q=[0.0, 0.0, START_HEADING],
                            u=[START_SPEED * c, START_SPEED * s, START_TURN_RATE],
                            keep=["x", "y", "theta", "omega"])


def forward_force(t: float) -> float:
    """The default run's forward force F(t) (N)."""
    return FORCE_AMPLITUDE * np.sin(2.0 * np.pi * FORCE_FREQUENCY * t)  # numpy: traceable


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-3, duration: float = DURATION) -> Any:
    """The default run: from :func:`start`, the force :func:`forward_force`, a steady torque."""
    from closedchain.simulation.core import simulate_mechanism

    mech = mech or mechanism()
    q0, u0 = start(mech)
    return simulate_mechanism(mech, duration, q0, u0,
                              inputs={"F": forward_force, "T": STEERING_TORQUE},
                              method=method, rtol=rtol, atol=atol, dt=dt)


def main(out: str | None = None) -> Any:
    """Run the default simulation, print its figures, write the files into ``out``."""
    from closedchain.examples._report import report

    return report(run(), out)


if __name__ == "__main__":  # pragma: no cover
    main()
