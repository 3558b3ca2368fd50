"""The four-bar linkage of sympy's documentation, built as sympy builds it.

sympy's own example ("A four bar linkage", ``sympy.physics.mechanics``
documentation): four slender links of density ``rho`` and lengths ``l1``
(the ground link, the Newtonian body) to ``l4``, three pin joints with the
*relative* angles ``q1, q2, q3`` and speeds ``u1, u2, u3``, and the loop
closed by two holonomic constraints (the far end of link 4 at the start of
link 1).  Here, in addition, gravity acts along ``-N.y`` and a drive torque
``T(t)`` acts between the ground and link 2 (the crank).

sympy would reduce the system to ``q1`` with ``q2, q3`` dependent; closedchain
keeps all three coordinates, the two closures as equations and their
constraint forces as fictitious inputs: dim N = 2 in 6, one degree of freedom.

Default lengths (m): ground 0.8, crank 0.3, coupler 0.7, rocker 0.6 (a
Grashof crank-rocker: 0.3 + 0.8 <= 0.7 + 0.6); ``rho`` = 2 kg/m, ``g`` = 9.81.
"""

from __future__ import annotations

from typing import Any

import numpy as np

NAME = "four_bar"
DESCRIPTION = "the four-bar linkage of sympy's documentation, under gravity, driven at the crank"
DEFAULTS = {"l1": 0.8, "l2": 0.3, "l3": 0.7, "l4": 0.6, "rho": 2.0, "g": 9.81}
#: the default run: torque amplitude (N m) and frequency (Hz) of T(t) = A sin(2 pi f t)
TORQUE_AMPLITUDE, TORQUE_FREQUENCY, DURATION = 0.2, 0.5, 3.0


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: sympy's four-bar, plus gravity and a crank torque."""
    import sympy as sp
    from sympy.physics import mechanics as me

    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"four_bar.system: unknown parameters {sorted(unknown)}")
    q1, q2, q3, u1, u2, u3 = me.dynamicsymbols("q1:4, u1:4")
    torque = me.dynamicsymbols("T")
    l1, l2, l3, l4, rho, g = sp.symbols("l1:5, rho g")
    N = me.ReferenceFrame("N")
    mass_centers = [me.Point(f"mc{i}") for i in range(1, 5)]
    inertias = [me.Inertia.from_inertia_scalars(P, N, 0, 0, rho * ln**3 / 12)
                for P, ln in zip(mass_centers, (l1, l2, l3, l4), strict=True)]
    link1 = me.RigidBody("Link1", frame=N, mass=rho * l1, masscenter=mass_centers[0],
                         inertia=inertias[0])
    link2 = me.RigidBody("Link2", mass=rho * l2, masscenter=mass_centers[1], inertia=inertias[1])
    link3 = me.RigidBody("Link3", mass=rho * l3, masscenter=mass_centers[2], inertia=inertias[2])
    link4 = me.RigidBody("Link4", mass=rho * l4, masscenter=mass_centers[3], inertia=inertias[3])
    system = me.System.from_newtonian(link1)
    joint1 = me.PinJoint("J1", link1, link2, coordinates=q1, speeds=u1,
                         parent_point=l1 / 2 * link1.x, child_point=-l2 / 2 * link2.x,
                         joint_axis=link1.z)
    joint2 = me.PinJoint("J2", link2, link3, coordinates=q2, speeds=u2,
                         parent_point=l2 / 2 * link2.x, child_point=-l3 / 2 * link3.x,
                         joint_axis=link2.z)
    joint3 = me.PinJoint("J3", link3, link4, coordinates=q3, speeds=u3,
                         parent_point=l3 / 2 * link3.x, child_point=-l4 / 2 * link4.x,
                         joint_axis=link3.z)
    system.add_joints(joint1, joint2, joint3)
    loop = link4.masscenter.pos_from(link1.masscenter) + l1 / 2 * link1.x + l4 / 2 * link4.x
    system.add_holonomic_constraints(loop.dot(link1.x), loop.dot(link1.y))
    system.apply_uniform_gravity(-g * N.y)
    system.add_loads(me.Torque(link2, torque * N.z), me.Torque(link1, -torque * N.z))
    vals = {**DEFAULTS, **values}
    constants = {l1: vals["l1"], l2: vals["l2"], l3: vals["l3"], l4: vals["l4"],
                 rho: vals["rho"], g: vals["g"]}
    return system, [torque], constants


def mechanism(**values: float) -> Any:
    """The four-bar as a closedchain Mechanism (all three angles kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = system(**values)
    return Mechanism.from_system(sys_, inputs, constants, name="four-bar linkage")


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """Crank at 1 rad turning at 1 rad/s, the other angles on the assembly branch near 1.5 rad."""
    from closedchain.mechanics.consistent import consistent_state

    return consistent_state(mech, q=[1.0, 1.5, 1.5], u=[1.0, 0.0, 0.0], keep=["q1", "u1"])


def crank_torque(t: float) -> float:
    """The default run's drive torque T(t) (N m)."""
    return TORQUE_AMPLITUDE * np.sin(2.0 * np.pi * TORQUE_FREQUENCY * t)  # numpy: traceable


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-3, duration: float = DURATION) -> Any:
    """The default run: from :func:`start`, the sinusoidal crank torque, 3 s."""
    from closedchain.simulation.core import simulate_mechanism

    mech = mech or mechanism()
    q0, u0 = start(mech)
    return simulate_mechanism(mech, duration, q0, u0, inputs={"T": crank_torque},
                              method=method, rtol=rtol, atol=atol, dt=dt)


def main(out: str | None = None) -> Any:
    """Run the default simulation, print its figures, write the files into ``out``."""
    from closedchain.examples._report import report

    return report(run(), out)


if __name__ == "__main__":  # pragma: no cover
    main()
