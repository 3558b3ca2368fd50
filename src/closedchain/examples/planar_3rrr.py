"""A planar 3-RRR parallel robot with a moving platform: position and orientation tracked.

The model (a horizontal plane, no gravity; the paper's robot with a rigid
moving platform instead of a point TCP).  ``n`` arms (3 here, 4 in
:mod:`~closedchain.examples.planar_4rrr`, built by the same
:func:`rrr_system`); arm ``i`` (``i = 1..n``) has its base ``B_i`` on a
circle of radius ``R`` at the azimuth ``a_i = 90 + 360 (i - 1) / n`` degrees,

* an *active* link (a slender rod: length ``l1``, mass ``m1``, central
  inertia ``m1 l1^2 / 12``), a ``PinJoint`` to the ground at ``B_i`` with the
  absolute angle ``th_i`` and speed ``dth_i``, driven by the torque ``T_i``;
* a *passive* link (``l2``, ``m2``, ``m2 l2^2 / 12``), a ``PinJoint`` at the
  active link's tip with the relative (elbow) angle ``be_i``, ``dbe_i``.

The platform (mass ``mp``, central inertia ``Ip`` about the plane's normal)
is a ``PlanarJoint`` to the ground: its coordinates ``phi`` (rotation), ``x``,
``y`` (its centre), speeds ``wp, vx, vy``.  Its joint points ``C_i`` lie at
the radius ``rp`` at the azimuths ``a_i + phi``.  The closures: the tip of
arm ``i``'s passive link is at ``C_i``, two holonomic equations per arm
(``2 n`` in all).  closedchain keeps all ``2 n + 3`` coordinates; the cut-open
tree has ``2 (2 n + 3)`` states and dim N = 6: three degrees of freedom, the
platform's ``x, y, phi``.

The default run (:func:`run`) tracks the platform pose on N (paper §3.5,
exact input-output linearization with the poles ``(s + 5)^2``): ``(x, y)``
along a line and then a circular arc
(:class:`~closedchain.simulation.reference.Path`) with a quintic time law
(breakpoints at its start, its end and where the curvature jumps), ``phi`` turned by
:data:`ROTATION` with the same quintic law; the robot starts at rest at a
pose offset from the path's start by :data:`START_OFFSET`.  Three torques,
three outputs: the square case.

What an independent check finds (``tests/test_example_planar_rrr.py``):
the free motion (zero torques, the platform moving; other parameters than
the defaults) agrees with sympy's own reduced Kane equations (``x, y, phi``
independent) to ~7e-13 and conserves the kinetic energy to ~4e-15 relative;
the constraint forces agree with the saddle-point (KKT) solve of sympy's
unconstrained equations to ~2e-10 N (forces ~0.15 N); from an inconsistent
start the residuals follow ``(s + 25)^2`` to ~5e-13 m; each tracking error
follows ``e(t) = (e0 + 5 e0 t) exp(-5 t)`` to ~2e-11; the numpy inverse
kinematics closes sympy's closure equations to round-off.

Default parameters (m, kg, kg m^2): ``R`` 0.29, ``rp`` 0.07, ``l1`` 0.17,
``l2`` 0.23, ``m1`` 0.43, ``m2`` 0.61, ``mp`` 0.87, ``Ip`` 0.0023.  At the
home pose the base-to-joint distance ``R - rp`` = 0.22 lies well inside the
reach interval ``[l2 - l1, l1 + l2]`` = [0.06, 0.40].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

NAME = "planar_3rrr"
DESCRIPTION = ("a planar 3-RRR robot with a triangular platform: position and orientation "
               "tracked")
DEFAULTS = {"R": 0.29, "rp": 0.07, "l1": 0.17, "l2": 0.23, "m1": 0.43, "m2": 0.61,
            "mp": 0.87, "Ip": 0.0023}
N_ARMS = 3
#: elbow sign of each arm for the default start (+1: the elbow angle be_i is positive)
ELBOWS = (1, 1, 1)
#: the path of (x, y): start (m), a line (length, heading in rad), then an arc (radius, angle)
PATH_START = (0.0, 0.0)
LINE = (0.031, math.radians(20.0))
ARC = (0.023, math.radians(100.0))
#: the platform's rotation along the path (rad), from phi = 0
ROTATION = math.radians(15.0)
#: the quintic time law: start time and duration (s); the default run's duration (s)
T0, T_MOVE, DURATION = 0.2, 2.0, 3.0
#: the default start: the path's start pose plus this offset (x m, y m, phi rad), at rest
START_OFFSET = (0.004, -0.003, 0.03)
#: the tracking poles: every tracking error obeys e'' + 10 e' + 25 e = 0
TRACKING_POLES = (-5.0, -5.0)


def azimuths(n_arms: int) -> np.ndarray:
    """The azimuths (rad) of the bases and of the platform points: 90 + 360 i / n degrees."""
    return np.radians(90.0 + 360.0 * np.arange(n_arms) / n_arms)


def _check(values: dict[str, float], where: str) -> dict[str, float]:
    unknown = set(values) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"{where}: unknown parameters {sorted(unknown)}")
    return {**DEFAULTS, **values}


def rrr_system(n_arms: int = N_ARMS, **values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)`` of the planar n-RRR robot (any ``n_arms >= 3``).

    The coordinates are, in this order, ``th1, be1, ..., thn, ben`` (arm
    angles), then the platform's ``phi, x, y`` (``PlanarJoint`` order); the
    inputs ``T1 .. Tn``; the closures ``2 n`` holonomic equations, the x and y
    components (ground frame) of ``tip_i - C_i`` arm after arm.
    """
    import sympy as sp
    from sympy.physics import mechanics as me

    if int(n_arms) != n_arms or n_arms < 3:
        raise ValueError(f"rrr_system: n_arms must be an integer >= 3, got {n_arms!r}")
    n_arms = int(n_arms)
    vals = _check(values, f"planar_{n_arms}rrr.system")
    R, rp, l1, l2, m1, m2, mp, Ip = sp.symbols("R r_p l1 l2 m1 m2 m_p I_p")
    N = me.ReferenceFrame("N")
    origin = me.Point("O")
    origin.set_vel(N, 0)
    ground = me.RigidBody("ground", masscenter=origin, frame=N, mass=sp.S.Zero,
                          inertia=(me.inertia(N, 0, 0, 0), origin))
    system = me.System.from_newtonian(ground)

    # the platform: a PlanarJoint whose rotation axis (the interframes' x) is N.z and whose
    # planar directions (the parent interframe's y, z) are N.x, N.y
    perm = sp.Matrix([[0, 0, 1], [1, 0, 0], [0, 1, 0]])  # rows: interframe x, y, z in N
    P = me.ReferenceFrame("P")
    plat = me.RigidBody("platform", frame=P, mass=mp)
    plat.inertia = (me.inertia(P, Ip / 2, Ip / 2, Ip), plat.masscenter)
    f_int = me.ReferenceFrame("Fint")
    f_int.orient_explicit(N, perm.T)
    p_int = me.ReferenceFrame("Pint")
    p_int.orient_explicit(P, perm.T)
    phi, x, y = me.dynamicsymbols("phi x y")
    wp, vx, vy = me.dynamicsymbols("wp vx vy")
    platform_joint = me.PlanarJoint("Jp", ground, plat, rotation_coordinate=phi,
                                    planar_coordinates=[x, y], rotation_speed=wp,
                                    planar_speeds=[vx, vy], parent_interframe=f_int,
                                    child_interframe=p_int)

    inputs, joints, closures = [], [], []
    for i in range(1, n_arms + 1):
        a = sp.pi / 2 + 2 * sp.pi * (i - 1) / n_arms  # exact: cos, sin are surds
        ca_, sa = sp.cos(a), sp.sin(a)
        th, be, dth, dbe = me.dynamicsymbols(f"th{i} be{i} dth{i} dbe{i}")
        torque = me.dynamicsymbols(f"T{i}")
        act = me.RigidBody(f"active{i}", mass=m1)
        act.inertia = (me.inertia(act.frame, 0, m1 * l1**2 / 12, m1 * l1**2 / 12),
                       act.masscenter)
        pas = me.RigidBody(f"passive{i}", mass=m2)
        pas.inertia = (me.inertia(pas.frame, 0, m2 * l2**2 / 12, m2 * l2**2 / 12),
                       pas.masscenter)
        j_act = me.PinJoint(f"A{i}", ground, act, coordinates=th, speeds=dth,
                            parent_point=R * (ca_ * N.x + sa * N.y),
                            child_point=-l1 / 2 * act.x, joint_axis=N.z)
        j_pas = me.PinJoint(f"E{i}", act, pas, coordinates=be, speeds=dbe,
                            parent_point=l1 / 2 * act.x, child_point=-l2 / 2 * pas.x,
                            joint_axis=act.z)
        joints += [j_act, j_pas]
        tip = pas.masscenter.locatenew(f"tip{i}", l2 / 2 * pas.x)
        c_i = plat.masscenter.locatenew(f"C{i}", rp * (ca_ * P.x + sa * P.y))
        gap = tip.pos_from(origin) - c_i.pos_from(origin)
        closures += [gap.dot(N.x), gap.dot(N.y)]
        inputs.append(torque)
        system.add_loads(me.Torque(act, torque * N.z))
    system.add_joints(*joints, platform_joint)
    system.add_holonomic_constraints(*closures)
    constants = {R: vals["R"], rp: vals["rp"], l1: vals["l1"], l2: vals["l2"],
                 m1: vals["m1"], m2: vals["m2"], mp: vals["mp"], Ip: vals["Ip"]}
    return system, inputs, constants


def system(**values: float) -> tuple[Any, list[Any], dict[Any, float]]:
    """``(system, inputs, constants)``: the 3-arm robot (see :func:`rrr_system`)."""
    return rrr_system(N_ARMS, **values)


def rrr_mechanism(n_arms: int = N_ARMS, **values: float) -> Any:
    """The planar n-RRR robot as a closedchain Mechanism (all ``2 n + 3`` coordinates kept)."""
    from closedchain.mechanics.mechanism import Mechanism

    sys_, inputs, constants = rrr_system(n_arms, **values)
    return Mechanism.from_system(sys_, inputs, constants, name=f"planar {n_arms}-RRR robot")


def mechanism(**values: float) -> Any:
    """The 3-RRR robot as a closedchain Mechanism."""
    return rrr_mechanism(N_ARMS, **values)


# ---------------------------------------------------------------- inverse kinematics
def inverse_kinematics(pose: Sequence[float], n_arms: int = N_ARMS,
                       elbows: Sequence[int] | None = None,
                       **values: float) -> np.ndarray:
    """The arm angles ``[th1, be1, ..., thn, ben]`` (rad) that put the platform at ``pose``.

    ``pose = (x, y, phi)``.  Per arm, with ``d = C_i - B_i`` and ``D = |d|``:
    the elbow angle ``be = s arccos((D^2 - l1^2 - l2^2) / (2 l1 l2))`` with the
    elbow sign ``s = elbows[i]`` and ``th = atan2(d) - atan2(l2 sin be,
    l1 + l2 cos be)`` (so that ``l1 e(th) + l2 e(th + be) = d``).

    Raises
    ------
    ValueError
        A joint point out of the arm's reach.
    """
    vals = _check(values, "inverse_kinematics")
    elbows = (1,) * n_arms if elbows is None else tuple(elbows)
    if len(elbows) != n_arms:
        raise ValueError(f"inverse_kinematics: {len(elbows)} elbow signs for {n_arms} arms")
    x, y, phi = (float(v) for v in pose)
    big_r, rp, l1, l2 = vals["R"], vals["rp"], vals["l1"], vals["l2"]
    angles = []
    for i, a in enumerate(azimuths(n_arms)):
        base = big_r * np.array([math.cos(a), math.sin(a)])
        joint = np.array([x, y]) + rp * np.array([math.cos(a + phi), math.sin(a + phi)])
        d = joint - base
        dist2 = float(d @ d)
        cos_be = (dist2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
        if not -1.0 < cos_be < 1.0:
            raise ValueError(f"inverse_kinematics: arm {i + 1} cannot reach the platform "
                             f"point at {joint.tolist()} (distance {math.sqrt(dist2):.4g} m, "
                             f"reach [{abs(l1 - l2):.4g}, {l1 + l2:.4g}] m)")
        be = math.copysign(math.acos(cos_be), elbows[i])
        th = math.atan2(d[1], d[0]) - math.atan2(l2 * math.sin(be), l1 + l2 * math.cos(be))
        angles += [th, be]
    return np.array(angles)


def pose_state(mech: Any, pose: Sequence[float], velocity: Sequence[float] = (0.0, 0.0, 0.0),
               elbows: Sequence[int] | None = None, **values: float
               ) -> tuple[np.ndarray, np.ndarray]:
    """``(q, u)`` on N with the platform at ``pose`` moving at ``velocity`` (vx, vy, wp).

    The arm angles come from :func:`inverse_kinematics`; the arm speeds from
    :func:`closedchain.consistent_state` with the platform's coordinates and
    speeds held (a linear solve: the closures' velocity equations).
    """
    from closedchain.mechanics.consistent import consistent_state

    n_arms = (mech.n_coordinates - 3) // 2
    arms = inverse_kinematics(pose, n_arms, elbows, **values)
    x, y, phi = (float(v) for v in pose)
    q = {**{f"th{i + 1}": arms[2 * i] for i in range(n_arms)},
         **{f"be{i + 1}": arms[2 * i + 1] for i in range(n_arms)}, "x": x, "y": y, "phi": phi}
    vx, vy, wp = (float(v) for v in velocity)
    u = {"vx": vx, "vy": vy, "wp": wp}
    return consistent_state(mech, q=q, u=u, keep=["x", "y", "phi", "vx", "vy", "wp"])


def _values_of(mech: Any) -> dict[str, float]:
    """The DEFAULTS keys' values of a mechanism built here (from its parameters)."""
    params = dict(getattr(mech, "parameters", {}) or {})
    names = {"R": "R", "rp": "r_p", "l1": "l1", "l2": "l2", "m1": "m1", "m2": "m2",
             "mp": "m_p", "Ip": "I_p"}
    return {k: float(params[v]) for k, v in names.items() if v in params}


def start(mech: Any) -> tuple[np.ndarray, np.ndarray]:
    """The default start: at rest, the platform at the path's start pose plus START_OFFSET."""
    n_arms = (mech.n_coordinates - 3) // 2
    pose = np.r_[PATH_START, 0.0] + np.asarray(START_OFFSET)
    elbows = ELBOWS if n_arms == N_ARMS else None
    return pose_state(mech, pose, velocity=(0.0, 0.0, 0.0), elbows=elbows, **_values_of(mech))


# ---------------------------------------------------------------- reference
class PoseReference:
    """The platform's reference ``(x, y, phi)(t)`` with two time derivatives.

    ``(x, y)`` follow a :class:`~closedchain.simulation.reference.Path` (a line,
    then an arc) with a :class:`~closedchain.simulation.reference.QuinticTimeLaw`;
    ``phi = phi0 + rotation * sigma(tau)`` with the same normalised quintic
    ``sigma`` (``tau = (t - t0) / T``).  ``extra(t)`` appends further reference
    values (relative-degree-0 outputs: only their value is used).

    Attributes
    ----------
    breakpoints : tuple of float
        The time law's start and end and the time the path's curvature jumps.
    """

    def __init__(self, *, start: Sequence[float] = PATH_START, line: Sequence[float] = LINE,
                 arc: Sequence[float] = ARC, rotation: float = ROTATION, phi0: float = 0.0,
                 t0: float = T0, duration: float = T_MOVE, extra: Any = None,
                 extra_breakpoints: Sequence[float] = ()) -> None:
        from closedchain.simulation.reference import Arc, Line, Path, QuinticTimeLaw, Reference

        self.path = Path(tuple(start), [Line(line[0], line[1]), Arc(arc[0], arc[1])],
                         heading=line[1])
        self.law = QuinticTimeLaw(t0, duration, self.path.length)
        self.xy = Reference(self.path, self.law)
        self.rotation, self.phi0 = float(rotation), float(phi0)
        self.extra = extra
        self.breakpoints = tuple(sorted({*self.xy.breakpoints, *map(float, extra_breakpoints)}))

    @property
    def end_pose(self) -> np.ndarray:
        """``(x, y, phi)`` at the end of the motion."""
        return np.r_[self.path.end, self.phi0 + self.rotation]

    def phi(self, t: float) -> tuple[float, float, float]:
        """``(phi, phi', phi'')`` at ``t``."""
        law = self.law
        tau = (float(t) - law.t0) / law.duration
        if tau <= 0.0:
            return self.phi0, 0.0, 0.0
        if tau >= 1.0:
            return self.phi0 + self.rotation, 0.0, 0.0
        w, big_t = 1.0 - tau, law.duration
        sig = tau**3 * (10.0 + tau * (6.0 * tau - 15.0))
        dsig = 30.0 * tau * tau * w * w / big_t
        ddsig = 60.0 * tau * w * (1.0 - 2.0 * tau) / (big_t * big_t)
        return (self.phi0 + self.rotation * sig, self.rotation * dsig, self.rotation * ddsig)

    def symbolic(self, t: Any, at: float) -> tuple[Any, Any, Any]:
        """The same ``(y, y', y'')`` as CasADi expressions of ``t`` on the pieces that hold
        at the time ``at`` (for the compiled integrator)."""
        import casadi as ca

        from closedchain.simulation.reference import quintic_symbolic

        p, dp, ddp = self.xy.symbolic(t, at)
        law = self.law
        sig, dsig, ddsig = quintic_symbolic(t, at, law.t0, law.duration)
        f = [self.phi0 + self.rotation * sig, self.rotation * dsig, self.rotation * ddsig]
        parts = [ca.vertcat(p, f[0]), ca.vertcat(dp, f[1]), ca.vertcat(ddp, f[2])]
        if self.extra is not None:
            extra = self.extra.symbolic(t, at)  # AttributeError: no symbolic form
            parts = [ca.vertcat(parts[0], extra), ca.vertcat(parts[1], 0.0 * extra),
                     ca.vertcat(parts[2], 0.0 * extra)]
        return tuple(parts)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, dp, ddp = self.xy(t)
        f, df, ddf = self.phi(t)
        if self.extra is None:  # (np.r_ would cost ~10 us per call: this runs at every rhs)
            return (np.array((p[0], p[1], f)), np.array((dp[0], dp[1], df)),
                    np.array((ddp[0], ddp[1], ddf)))
        e = np.atleast_1d(np.asarray(self.extra(t), float))
        z = np.zeros(e.size)
        return (np.concatenate(((p[0], p[1], f), e)), np.concatenate(((dp[0], dp[1], df), z)),
                np.concatenate(((ddp[0], ddp[1], ddf), z)))


def pose_outputs(mech: Any) -> list[Any]:
    """The sympy coordinates ``x, y, phi`` of the platform (the tracked outputs)."""
    return [mech.symbol("x"), mech.symbol("y"), mech.symbol("phi")]


def controller(mech: Any, reference: PoseReference | None = None) -> Any:
    """The tracking law of the default run: ``x, y, phi`` with the poles TRACKING_POLES."""
    from closedchain.feedback.tracking import Tracking

    ref = reference or PoseReference()
    return Tracking(outputs=pose_outputs(mech), reference=ref, poles=TRACKING_POLES,
                    names=["x", "y", "phi"], breakpoints=ref.breakpoints)


def run(mech: Any = None, *, method: str = "CVODES", rtol: float | None = None,
        atol: float | None = None,
        dt: float = 1e-2, duration: float = DURATION) -> Any:
    """The default run: from :func:`start`, the platform pose tracked along the path."""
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
