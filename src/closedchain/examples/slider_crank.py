"""A slider-crank in a vertical plane, built from sympy's joints.

The ground is the Newtonian body (frame ``N``, origin ``O``), gravity acts
along ``-N.y``.  Three bodies hang on it as an open tree:

* the crank, a slender link of length ``r`` and mass ``m_crank``: a
  ``PinJoint`` at ``O`` about ``N.z``, coordinate ``q1`` (the crank angle from
  ``N.x``), speed ``u1``;
* the connecting rod, a slender link of length ``l`` and mass ``m_rod``: a
  ``PinJoint`` at the crank tip, coordinate ``q2`` (the rod angle *relative*
  to the crank), speed ``u2``;
* the slider, a particle of mass ``m_slider`` on a horizontal guide through
  ``O``: a ``PrismaticJoint`` along ``N.x``, coordinate ``x`` (its position),
  speed ``v``.

The loop is closed by two holonomic constraints, "rod end = slider pin"::

    r cos q1 + l cos(q1 + q2) - x = 0
    r sin q1 + l sin(q1 + q2)     = 0

and a drive torque ``T(t)`` acts between the ground and the crank.  sympy
would reduce the system to ``q1`` with ``q2, x`` dependent; closedchain keeps
all three coordinates, the two closures as equations and their constraint
forces (the pin force between rod and slider, in ``N.x`` and ``N.y``) as
fictitious inputs: 3 coordinates, 2 constraints, dim N = 6 - 2 - 2 = 2 in 6,
one degree of freedom.  With ``l > r`` the closures' Jacobian in ``(q2, x)``
has determinant ``l cos(q1 + q2) != 0`` everywhere, so the crank may turn
full circles without a singular point.

Independent checks (``tests/test_example_slider_crank.py``): under a
time-varying torque the motion agrees with sympy's own reduced Kane equations
(``q1`` independent) to 3e-10 rad over 1.2 s at rtol 1e-10; the multipliers
agree with a saddle-point (KKT) solve of sympy's unconstrained equations to
1e-13 N on N; from an inconsistent start the residuals follow the designed
double-pole law ``(s + 25)^2`` to 8e-11 m; without a torque ``T + V`` (written
out by hand) drifts by 3e-11 J in 2 s; and in the default run the energy
gained equals the work of the torque, ``int T u1 dt``, to 2e-5 J (the
trapezoid rule on the 1 ms samples) while the crank turns six times.

Default values: crank 0.23 m / 0.87 kg, rod 0.61 m / 1.34 kg, slider
0.52 kg, ``g`` = 9.81 m/s^2.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

NAME = "slider_crank"
DESCRIPTION = "a slider-crank (pin and prismatic joints), a torque on the crank"
DEFAULTS = {"r": 0.23, "l": 0.61, "m_crank": 0.87, "m_rod": 1.34, "m_slider": 0.52,
            "g": 9.81}
#: the default run: torque amplitude (N m) and frequency (Hz) of T(t) = A sin(2 pi f t)
TORQUE_AMPLITUDE, TORQUE_FREQUENCY, DURATION = 0.8, 0.7, 3.0
#: the default start: crank angle (rad) and crank speed (rad/s)
START_ANGLE, START_SPEED = 0.42, 11.3


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: the slider-crank under gravity with a crank torque."""
    import sympy as sp
    from sympy.physics import mechanics as me

    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"slider_crank.system: unknown parameters {sorted(unknown)}")
    q1, q2, x, u1, u2, v = me.dynamicsymbols("q1 q2 x u1 u2 v")
    torque = me.dynamicsymbols("T")
    r, ell, m_c, m_r, m_s, g = sp.symbols("r l m_crank m_rod m_slider g")
    ground = me.RigidBody("Ground")
    N = ground.frame
    crank = me.RigidBody("Crank", mass=m_c)
    crank.inertia = (me.inertia(crank.frame, 0, 0, m_c * r**2 / 12), crank.masscenter)
    rod = me.RigidBody("Rod", mass=m_r)
    rod.inertia = (me.inertia(rod.frame, 0, 0, m_r * ell**2 / 12), rod.masscenter)
    slider = me.Particle("Slider", mass=m_s)
    system = me.System.from_newtonian(ground)
    crank_pin = me.PinJoint("Pin", ground, crank, coordinates=q1, speeds=u1,
                            child_point=-r / 2 * crank.x, joint_axis=N.z)
    rod_pin = me.PinJoint("Wrist", crank, rod, coordinates=q2, speeds=u2,
                          parent_point=r / 2 * crank.x, child_point=-ell / 2 * rod.x,
                          joint_axis=crank.z)
    guide = me.PrismaticJoint("Guide", ground, slider, coordinates=x, speeds=v,
                              joint_axis=N.x)
    system.add_joints(crank_pin, rod_pin, guide)
    rod_end = rod.masscenter.locatenew("RodEnd", ell / 2 * rod.x)
    loop = rod_end.pos_from(slider.masscenter)
    system.add_holonomic_constraints(loop.dot(N.x), loop.dot(N.y))
    system.apply_uniform_gravity(-g * N.y)
    system.add_loads(me.Torque(crank, torque * N.z), me.Torque(ground, -torque * N.z))
    vals = {**DEFAULTS, **values}
    constants = {r: vals["r"], ell: vals["l"], m_c: vals["m_crank"], m_r: vals["m_rod"],
                 m_s: vals["m_slider"], g: vals["g"]}
    return system, [torque], constants


def mechanism(**values: float) -> Any:
    """The slider-crank as a closedchain Mechanism (``q1, q2, x`` all kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = system(**values)
    return Mechanism.from_system(sys_, inputs, constants, name="slider-crank")


def closure_guess(mech: Any, crank_angle: float) -> list[float]:
    """``[q1, q2, x]`` on the closure for a crank angle (slider on the +x side)."""
    r, ell = mech.parameters["r"], mech.parameters["l"]
    rod_angle = -math.asin(r * math.sin(crank_angle) / ell)
    return [crank_angle, rod_angle - crank_angle,
            r * math.cos(crank_angle) + ell * math.cos(rod_angle)]


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """Crank at 0.42 rad turning at 11.3 rad/s, rod and slider on the closure."""
    from closedchain.mechanics.consistent import consistent_state

    return consistent_state(mech, q=closure_guess(mech, START_ANGLE),
                            u=[START_SPEED, 0.0, 0.0], keep=["q1", "u1"])


def crank_torque(t: float) -> float:
    """The default run's drive torque T(t) (N m)."""
    return TORQUE_AMPLITUDE * np.sin(2.0 * np.pi * TORQUE_FREQUENCY * t)  # numpy: traceable


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-3, duration: float = DURATION) -> Any:
    """The default run: from :func:`start` (the crank turns full circles), the drive torque
    :func:`crank_torque`, 3 s."""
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
