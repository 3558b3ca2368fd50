"""A spatial Delta (Clavel) robot: three closed loops, the platform tracking a helix.

The model (the common lumped model of the Delta):

* a fixed base (the Newtonian body, frame ``N``, ``N.z`` up) carries three
  revolute drives at radius ``R`` and azimuths ``phi_i = 0, 120, 240`` degrees;
  drive ``i`` turns upper arm ``i`` (a slender rigid rod of length ``La`` and
  mass ``ma``) through a :class:`~sympy.physics.mechanics.PinJoint` about the
  horizontal axis ``A_i.y`` tangent to the base circle (``A_i`` is ``N``
  turned by ``phi_i`` about ``N.z``; ``A_i.x`` points radially out).  The arm
  angle ``theta_i`` is measured from the horizontal, positive downwards:
  the elbow is at ``E_i = R A_i.x + La (cos theta_i A_i.x - sin theta_i N.z)``;
* each forearm is a spatial parallelogram, modelled as a rigid distance
  ``Lb`` between the elbow ``E_i`` and the platform joint point ``P_i``; its
  mass ``mb`` is split, half to a particle at the elbow (attached to the upper
  arm), half to the platform;
* the travelling platform only translates: a particle of mass
  ``mp + 3 mb / 2`` at ``(x, y, z)``, given *hand-written* kinematics
  (``add_coordinates``, ``add_speeds``, ``add_kdes`` with ``x' = vx`` ...,
  and its velocity set by hand), so the example mixes joints and hand-written
  kinematics; its joint points are ``P_i = (x, y, z) + r A_i.x``;
* the three loops are closed by the holonomic constraints
  ``|E_i - P_i|^2 - Lb^2 = 0`` (the squared form is smooth everywhere);
* gravity ``g`` acts along ``-N.z``; the inputs are the drive torques
  ``T1, T2, T3`` (about ``A_i.y`` on arm ``i``, reacting on the base).

closedchain keeps all six coordinates ``theta1..3, x, y, z`` and the three
closures as equations: dim N = 6 in 12, three degrees of freedom.

The default run tracks a helix with the platform: a circle of radius
``RHO = 0.05`` m about the base axis, starting at ``(RHO, 0, Z0)``, rising by
``RISE`` while it turns once, the turning angle following a quintic
rest-to-rest time law over ``T_MOVE`` s.  The platform starts at rest at an
offset ``OFFSET`` from the helix start (the arm angles from :func:`inverse_kinematics`),
and ``cc.Tracking(outputs=[x, y, z], poles=[-5, -5])`` pulls it onto the path.

What an independent check finds (``tests/test_example_delta.py``): the
algorithm reports dim N = 6, 3 dof, no redundant closure; free motion agrees
with sympy's own reduced Kane equations (platform independent, arm angles
dependent) to about 1e-10 and conserves the hand-written energy; the
multipliers agree with sympy's saddle-point solve; residuals of a perturbed
start follow ``(s + 25)^2``; the tracking error follows ``(s + 5)^2`` to
the integration error and the platform ends at the helix's end point.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

NAME = "delta"
DESCRIPTION = "a spatial Delta robot: three closed loops, the platform tracking a path"
#: base and platform radii, arm and forearm lengths (m), masses (kg), gravity (m/s^2)
DEFAULTS = {"R": 0.2, "r": 0.05, "La": 0.23, "Lb": 0.47, "ma": 0.27, "mb": 0.11,
            "mp": 0.38, "g": 9.81}
#: the drives' azimuths (rad)
AZIMUTHS = (0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0)
#: the default path: helix radius (m), start height (m), rise over one turn (m), move time (s)
RHO, Z0, RISE, T_MOVE = 0.05, -0.41, 0.03, 2.0
#: the platform's start: this offset (m) from the helix's start point, at rest
OFFSET = (0.012, -0.009, 0.007)
DURATION = 3.0


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: the Delta robot as a sympy System (see the module)."""
    import sympy as sp
    from sympy.physics import mechanics as me

    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"delta.system: unknown parameters {sorted(unknown)}")
    theta = me.dynamicsymbols("theta1:4")
    omega = me.dynamicsymbols("w1:4")
    x, y, z, vx, vy, vz = me.dynamicsymbols("x y z vx vy vz")
    torques = me.dynamicsymbols("T1:4")
    R, r, La, Lb, ma, mb, mp, g = sp.symbols("R r La Lb ma mb mp g")
    N = me.ReferenceFrame("N")
    ground = me.RigidBody("base", frame=N)
    system = me.System.from_newtonian(ground)
    origin = ground.masscenter
    # the platform: hand-written kinematics of a translating particle
    P = me.Point("platform")
    P.set_pos(origin, x * N.x + y * N.y + z * N.z)
    P.set_vel(N, vx * N.x + vy * N.y + vz * N.z)
    platform = me.Particle("Platform", P, mp + 3 * mb / 2)
    closures = []
    for i in range(3):
        A = me.ReferenceFrame(f"A{i + 1}")
        A.orient_axis(N, N.z, 2 * sp.pi * i / 3)  # exact: cos and sin are surds
        F, G = me.ReferenceFrame(f"arm{i + 1}_frame"), me.Point(f"arm{i + 1}_masscenter")
        rod = me.inertia(F, 0, ma * La**2 / 12, ma * La**2 / 12)  # slender rod along F.x
        arm = me.RigidBody(f"arm{i + 1}", masscenter=G, frame=F, mass=ma, inertia=(rod, G))
        joint = me.PinJoint(f"drive{i + 1}", ground, arm, coordinates=theta[i],
                            speeds=omega[i], parent_point=R * A.x, child_point=-La / 2 * arm.x,
                            parent_interframe=A, joint_axis=A.y)
        system.add_joints(joint)
        E = arm.masscenter.locatenew(f"elbow{i + 1}", La / 2 * arm.x)
        E.v2pt_theory(arm.masscenter, N, arm.frame)
        system.add_bodies(me.Particle(f"elbow_mass{i + 1}", E, mb / 2))
        Pi = P.locatenew(f"P{i + 1}", r * A.x)
        Pi.set_vel(N, P.vel(N))
        d = E.pos_from(Pi).to_matrix(N)
        closures.append((d.T * d)[0] - Lb**2)
        system.add_loads(me.Torque(arm, torques[i] * A.y), me.Torque(ground, -torques[i] * A.y))
    # after the joints: the coordinates are theta1, theta2, theta3, x, y, z
    system.add_coordinates(x, y, z)
    system.add_speeds(vx, vy, vz)
    system.add_kdes(x.diff() - vx, y.diff() - vy, z.diff() - vz)
    system.add_bodies(platform)
    system.add_holonomic_constraints(*closures)
    system.apply_uniform_gravity(-g * N.z)
    vals = {**DEFAULTS, **values}
    constants = {R: vals["R"], r: vals["r"], La: vals["La"], Lb: vals["Lb"], ma: vals["ma"],
                 mb: vals["mb"], mp: vals["mp"], g: vals["g"]}
    return system, list(torques), constants


def mechanism(**values: float) -> Any:
    """The Delta robot as a closedchain Mechanism (all six coordinates kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = system(**values)
    return Mechanism.from_system(sys_, inputs, constants, name="Delta robot")


def inverse_kinematics(p: Any, **values: float) -> np.ndarray:
    """The arm angles ``theta_i`` (rad) that put the platform at ``p = (x, y, z)``.

    Arm ``i`` in its own vertical plane: with ``d`` the platform joint point
    relative to the drive axis, ``d_x = p . A_i.x + r - R``, ``d_y = p . A_i.y``,
    ``d_z = z``, the closure ``|E_i - P_i|^2 = Lb^2`` reads
    ``a cos(theta) + b sin(theta) = c`` with ``a = 2 La d_x``, ``b = -2 La d_z``,
    ``c = La^2 + |d|^2 - Lb^2``; the elbow-out branch is
    ``theta = atan2(b, a) - acos(c / hypot(a, b))``.
    """
    v = {**DEFAULTS, **values}
    p = np.asarray(p, float)
    out = np.empty(3)
    for i, phi in enumerate(AZIMUTHS):
        ex, ey = np.array([math.cos(phi), math.sin(phi), 0.0]), \
            np.array([-math.sin(phi), math.cos(phi), 0.0])
        d = np.array([p @ ex + v["r"] - v["R"], p @ ey, p[2]])
        a, b = 2.0 * v["La"] * d[0], -2.0 * v["La"] * d[2]
        c = v["La"] ** 2 + d @ d - v["Lb"] ** 2
        ratio = c / math.hypot(a, b)
        if abs(ratio) > 1.0:
            raise ValueError(f"delta.inverse_kinematics: {p.tolist()} is out of reach of arm "
                             f"{i + 1}")
        out[i] = math.atan2(b, a) - math.acos(ratio)
    return out


def _time_law(t: float, duration: float) -> tuple[float, float, float]:
    """Quintic rest-to-rest ``s(t)`` from 0 to 1 over ``[0, duration]`` and its derivatives."""
    if t <= 0.0:
        return 0.0, 0.0, 0.0
    if t >= duration:
        return 1.0, 0.0, 0.0
    tau = t / duration
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    ds = 30.0 * tau**2 * (1.0 - tau) ** 2 / duration
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / duration**2
    return s, ds, dds


class HelixReference:
    """The helix ``p(t) = (rho cos a, rho sin a, z0 + rise a / 2 pi)``, ``a = 2 pi s(t)``.

    ``s`` is the quintic rest-to-rest law over ``[0, duration]`` (constant
    afterwards); ``ref(t)`` returns ``(p, p', p'')`` in closed form, and
    :meth:`symbolic` the same as CasADi expressions (for the compiled integrator).
    """

    def __init__(self, rho: float, z0: float, rise: float, duration: float) -> None:
        self.rho, self.z0, self.rise, self.duration = rho, z0, rise, duration
        self.breakpoints = (float(duration),)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, ds, dds = _time_law(float(t), self.duration)
        return self._helix(s, ds, dds, math.cos, math.sin, np.array)

    def symbolic(self, t: Any, at: float) -> tuple[Any, Any, Any]:
        import casadi as ca

        from closedchain.simulation.reference import quintic_symbolic

        s, ds, dds = quintic_symbolic(t, at, 0.0, self.duration)
        return self._helix(s, ds, dds, ca.cos, ca.sin, lambda v: ca.vertcat(*v))

    def _helix(self, s: Any, ds: Any, dds: Any, cos: Any, sin: Any, vec: Any) -> Any:
        rho = self.rho
        a, da, dda = 2.0 * math.pi * s, 2.0 * math.pi * ds, 2.0 * math.pi * dds
        ca_, sa = cos(a), sin(a)
        k = self.rise / (2.0 * math.pi)
        y = vec([rho * ca_, rho * sa, self.z0 + k * a])
        dy = vec([-rho * sa * da, rho * ca_ * da, k * da])
        ddy = vec([-rho * (ca_ * da**2 + sa * dda), rho * (-sa * da**2 + ca_ * dda), k * dda])
        return y, dy, ddy


def reference(rho: float = RHO, z0: float = Z0, rise: float = RISE,
              duration: float = T_MOVE) -> HelixReference:
    """The helix reference (:class:`HelixReference`) with the example's defaults."""
    return HelixReference(rho, z0, rise, duration)


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """At rest, the platform at ``OFFSET`` from the helix start, the arms elbow-out."""
    from closedchain.mechanics.consistent import consistent_state

    values = {k: v for k, v in mech.parameters.items() if k in DEFAULTS}
    p0 = np.asarray(reference()(0.0)[0]) + np.asarray(OFFSET)
    q = dict(zip(("theta1", "theta2", "theta3", "x", "y", "z"),
                 np.r_[inverse_kinematics(p0, **values), p0], strict=True))
    return consistent_state(mech, q=q, u=np.zeros(6), keep=["x", "y", "z", *mech.speeds])


def controller(mech: Any) -> Any:
    """The tracking law of the default run: the platform ``(x, y, z)`` on the helix."""
    from closedchain.feedback.tracking import Tracking

    outputs = [mech.symbol(n) for n in ("x", "y", "z")]
    return Tracking(outputs=outputs, reference=reference(), poles=[-5.0, -5.0],
                    names=["x", "y", "z"], breakpoints=[0.0, T_MOVE])


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-3, duration: float = DURATION) -> Any:
    """The default run: from :func:`start`, the platform tracking the helix, 3 s."""
    from closedchain.simulation.core import simulate_mechanism

    mech = mech or mechanism()
    q0, u0 = start(mech)
    return simulate_mechanism(mech, duration, q0, u0, controller=controller(mech),
                              method=method, rtol=rtol, atol=atol, dt=dt)


def main(out: str | None = None) -> Any:
    """Run the default simulation, print its figures, write the files into ``out``."""
    from closedchain.examples._report import report

    return report(run(), out)


if __name__ == "__main__":  # pragma: no cover
    main()
