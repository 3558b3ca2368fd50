"""The planar 3-RRR robot with a fourth arm: redundantly actuated, prestressed.

The model is :mod:`~closedchain.examples.planar_3rrr`'s, built by the same
:func:`~closedchain.examples.planar_3rrr.rrr_system` with ``n_arms = 4``: the
bases and the platform's joint points at the azimuths 90, 180, 270, 360
degrees, 11 coordinates (8 arm angles, the platform's ``phi, x, y``), 8
holonomic closures; dim N = 6 in 22, still three degrees of freedom, but four
torques ``T1 .. T4``.

Control on N (paper §3.5 with the prestress of eq. 28): the platform's
``x, y, phi`` are tracked along the 3-RRR's path (relative degree 2 each),
and a fourth output of relative degree 0, the prestress
``T1 + T2 + T3 + T4``, follows a reference that steps from 0 to
:data:`PRESTRESS` at :data:`T_STEP` (a breakpoint of the run).  The torques
that change the prestress lie in the null space of the map from the torques
to the platform's motion, so the step changes the torques and nothing else.

The start and the path's orientation are chosen away from the prestress
singularity.  Statics: a torque ``T_i`` pushes the platform along arm
``i``'s passive link (unit vector ``e_i``) with the force ``T_i / h_i``,
``h_i = (C_i - B_i) x e_i``; the platform's generalised force is
``sum_i T_i (e_i, (C_i - p) x e_i) / h_i``.  The prestress is an independent
output (the decoupling matrix regular) iff ``(1, 1, 1, 1)`` is no combination
of these three rows, i.e. iff no ``(w, k)`` solves ``(w + k (C_i - p) - (C_i -
B_i)) x e_i = 0`` for every arm.  At ``phi = 0`` the joint points are a scaled
copy of the bases, ``C_i - p = (rp / R) B_i``: ``w = p``, ``k = 1 - R / rp``
solves it for *every* position and elbow choice, so ``phi = 0`` is a
prestress singularity; with four equal elbows a centred platform is
C4-symmetric and singular at every ``phi``.  The 4-arm run therefore starts
at the orientation :data:`PHI0` (40 degrees) with the elbows ``+ - - +``
(:data:`ELBOWS`): along the path the internal-torque direction keeps at
least about 0.55 of its norm along ``(1, 1, 1, 1) / 2``.

What an independent check finds (``tests/test_example_planar_rrr.py``): the
sum of the torques equals the commanded prestress to ~1e-14 N m at every
sample; the platform and arm motion with and without the step agree to
~1.5e-9, while the torques change by ~2 N m after the step, by the internal
torque ``PRESTRESS v / sum(v)`` of the hand-derived statics (``v`` the null
vector of the torque-to-platform map) to ~3e-10 N m; the constraint forces
agree with the saddle-point solve of sympy's equations to ~7e-11 N (forces up
to 10 N); started at ``phi = 0`` the run stops at once, the decoupling
matrix's condition number ~1e17.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from closedchain.examples import planar_3rrr as base

NAME = "planar_4rrr"
DESCRIPTION = ("the 3-RRR with a fourth arm: redundantly actuated, prestressed (sum of the "
               "torques)")
DEFAULTS = dict(base.DEFAULTS)
N_ARMS = 4
#: elbow signs of the default start and the platform's start orientation (rad): see the
#: module text (away from the prestress singularity at phi = 0)
ELBOWS, PHI0 = (1, -1, -1, 1), 0.7
#: the prestress reference: 0 N m until T_STEP (s), then PRESTRESS (N m)
PRESTRESS, T_STEP = -3.7, 1.3
DURATION = base.DURATION


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: the 4-arm robot (see ``planar_3rrr.rrr_system``)."""
    return base.rrr_system(N_ARMS, **values)


def mechanism(**values: float) -> Any:
    """The 4-RRR robot as a closedchain Mechanism (all 11 coordinates kept)."""
    return base.rrr_mechanism(N_ARMS, **values)


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """At rest, at the path's start, orientation PHI0, plus START_OFFSET; elbows ELBOWS."""
    pose = np.r_[base.PATH_START, PHI0] + np.asarray(base.START_OFFSET)
    return base.pose_state(mech, pose, velocity=(0.0, 0.0, 0.0), elbows=ELBOWS,
                           **base._values_of(mech))


def prestress_output(mech: Any) -> Any:
    """``T1 + T2 + T3 + T4``: a sympy expression of the inputs (relative degree 0)."""
    return sum((mech.symbol(name) for name in mech.inputs), start=0)


def prestress_reference(prestress: float = PRESTRESS, t_step: float = T_STEP) -> Any:
    """``t -> 0`` before ``t_step``, ``prestress`` from then on (N m)."""
    from closedchain.simulation.reference import Step

    return Step(t_step, prestress)


def controller(mech: Any, *, prestress: float = PRESTRESS, t_step: float = T_STEP) -> Any:
    """Tracking of ``x, y, phi`` (as the 3-RRR) and of the prestress step."""
    from closedchain.feedback.tracking import Tracking

    ref = base.PoseReference(phi0=PHI0, extra=prestress_reference(prestress, t_step),
                             extra_breakpoints=[t_step])
    return Tracking(outputs=[*base.pose_outputs(mech), prestress_output(mech)], reference=ref,
                    poles=base.TRACKING_POLES, names=["x", "y", "phi", "prestress"],
                    breakpoints=ref.breakpoints)


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-2, duration: float = DURATION, prestress: float = PRESTRESS) -> Any:
    """The default run: the 3-RRR's tracking run, the prestress stepping at T_STEP."""
    from closedchain.simulation.core import simulate_mechanism

    mech = mech or mechanism()
    q0, u0 = start(mech)
    return simulate_mechanism(mech, duration, q0, u0,
                              controller=controller(mech, prestress=prestress),
                              method=method, rtol=rtol, atol=atol, dt=dt)


def main(out: str | None = None) -> Any:
    """Run the default simulation, print its figures, write the files into ``out``."""
    from closedchain.examples._report import report

    return report(run(), out)


if __name__ == "__main__":  # pragma: no cover
    main()
