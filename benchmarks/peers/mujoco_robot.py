"""The robot as an MJCF model in MuJoCo.

The model string is generated from :class:`closedchain.params.RobotParameters`:

* each arm is a chain world -> link 1 -> link 2 -> tip body; both joints are
  hinges about ``z`` at the link's start; in the zero configuration every link
  points along ``+x`` of the world, so MuJoCo's hinge angles are
  ``theta_i1 = q_i1`` (absolute) and ``theta_i2 = q_i2 - q_i1`` (relative);
* each link has an ``<inertial>`` at mid-link with its mass and central
  inertia ``Theta`` about ``z`` (the ``x``/``y`` entries, ``Theta/2`` each, do
  not enter a planar motion); the tip body carries ``m_e / n`` as a point mass
  (``diaginertia`` 1e-12, which MuJoCo requires positive; it does not enter
  either: the tip body is welded to link 2 and its inertia about z adds
  1e-12 kg m^2 to the 6e-3 of link 2);
* the loops are closed by ``<connect site1=tip_i site2=tip_n>`` equality
  constraints (i < n); gravity 0, contact off, no damping, armature or
  friction loss, one ``<motor>`` on each active joint (``ctrl = tau_i``).

Constraint softness: MuJoCo's equality constraints are soft.  Each behaves
like a damped spring of time constant ``timeconst`` (``solref``) on the
residual, and only the fraction ``d`` (impedance, ``solimp``) of the constraint
force is applied at once.  Chosen here (:data:`SOLIMP`, :func:`solref_for`):
``solimp = (0.9999, 0.9999, 0.001, 0.5, 2)``, a constant impedance at MuJoCo's
maximum 0.9999, and ``solref = (3 dt, 1)``, critically damped with a time
constant of three steps (MuJoCo's ``refsafe`` floor is two).  Measured against
the tight Kane solution (``--tune`` prints the scan), RK4 at 1 ms: MuJoCo's
defaults (``solimp (0.9, 0.95, 0.001)``, ``solref (0.02, 1)``) give 1.2e-6 m
on S1 and 1.7e-5 m on S2 whatever ``dt``; impedance 0.9999 with the default
time constant 1.1e-9 / 1.5e-8 m (a floor, the same at any ``dt``); the choice
here 7.9e-11 / 5.4e-10 m.  For a time constant proportional to ``dt`` the error
is second order in ``dt``: the soft constraint's lag, not RK4's fourth-order
error, dominates.  2-4 steps with damping ratios 0.7-2 are within a factor 5
of each other (8 steps lose more); three steps at ratio 1 was the best or near
it on S1 and S2.  The solver (Newton, default tolerance 1e-8) is left alone:
tolerances down to 1e-14 gave the same errors to three digits.  The
``connect`` constraint has three rows; the ``z`` row's Jacobian is zero in
this planar model and carries no force.

Start: ``qpos``/``qvel`` from closedchain's start state exactly (the mapping
above; rates likewise).  Samples: with ``dt`` dividing 1 ms the state is read
after every ``1 ms / dt`` steps; with ``dt`` above 1 ms (10, 5, 2 ms) the joint
angles at the 1 ms samples are **interpolated** with a cubic Hermite spline
through the steps' ``qpos`` and ``qvel`` (this adds at most 3 % to the error at
the step points themselves, measured at 10, 5 and 2 ms).  The TCP is computed from the
absolute angles in numpy (the model's own forward kinematics gives the same to
round-off; :func:`main` checks it).

Run on its own for a sanity check against closedchain (S1)::

    PYTHONPATH=src .venv/bin/python benchmarks/peers/mujoco_robot.py
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if __package__ in (None, ""):  # run as a script: make ``peers`` importable
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from closedchain.params import RobotParameters  # noqa: E402
from peers._common import Start, tcp_of_q  # noqa: E402

try:
    import mujoco

    AVAILABLE = True
except ImportError:  # pragma: no cover - the peer is skipped
    mujoco = None
    AVAILABLE = False

#: constant impedance at MuJoCo's maximum (dmin, dmax, width, midpoint, power)
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: solref time constant in steps (MuJoCo's refsafe floor is 2) and damping ratio
TIMECONST_STEPS = 3.0
DAMPRATIO = 1.0
INTEGRATORS = {"RK4": "RK4", "Euler": "Euler", "implicitfast": "implicitfast"}


def _f(x: float) -> str:
    return repr(float(x))


def mjcf(params: RobotParameters, *, dt: float = 1e-3, integrator: str = "RK4",
         solimp: tuple[float, ...] = SOLIMP,
         solref: tuple[float, float] | None = None) -> str:
    """The MJCF text of the robot."""
    n = params.n_arms
    m_tip = params.tcp_mass / n
    solref = solref or solref_for(dt)
    arms = []
    for i, a in enumerate(params.arms, start=1):
        (bx, by), (l1, l2), (m1, m2) = a.base, a.lengths, a.masses
        th1, th2 = a.inertias  # type: ignore[misc]
        tip_inertial = (f'<inertial pos="0 0 0" mass="{_f(m_tip)}" '
                        f'diaginertia="1e-12 1e-12 1e-12"/>' if m_tip > 0 else "")
        arms.append(f"""
    <body name="a{i}l1" pos="{_f(bx)} {_f(by)} 0">
      <joint name="a{i}j1" type="hinge" axis="0 0 1" pos="0 0 0"/>
      <inertial pos="{_f(l1 / 2)} 0 0" mass="{_f(m1)}"
                diaginertia="{_f(th1 / 2)} {_f(th1 / 2)} {_f(th1)}"/>
      <body name="a{i}l2" pos="{_f(l1)} 0 0">
        <joint name="a{i}j2" type="hinge" axis="0 0 1" pos="0 0 0"/>
        <inertial pos="{_f(l2 / 2)} 0 0" mass="{_f(m2)}"
                  diaginertia="{_f(th2 / 2)} {_f(th2 / 2)} {_f(th2)}"/>
        <body name="a{i}tip" pos="{_f(l2)} 0 0">
          {tip_inertial}
          <site name="tip{i}" pos="0 0 0"/>
        </body>
      </body>
    </body>""")
    sr = f'solref="{_f(solref[0])} {_f(solref[1])}"'
    si = 'solimp="' + " ".join(_f(v) for v in solimp) + '"'
    eqs = "\n".join(f'    <connect site1="tip{i}" site2="tip{n}" {sr} {si}/>'
                    for i in range(1, n))
    motors = "\n".join(f'    <motor joint="a{i}j1" gear="1" ctrllimited="false"/>'
                       for i in range(1, n + 1))
    return f"""<mujoco model="closedchain-robot-{n}">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="{_f(dt)}" integrator="{INTEGRATORS[integrator]}" gravity="0 0 0"
          solver="Newton">
    <flag contact="disable" energy="enable"/>
  </option>
  <default>
    <joint damping="0" armature="0" frictionloss="0"/>
  </default>
  <worldbody>{"".join(arms)}
  </worldbody>
  <equality>
{eqs}
  </equality>
  <actuator>
{motors}
  </actuator>
</mujoco>
"""


def solref_for(dt: float) -> tuple[float, float]:
    """``(timeconst, dampratio)`` for a step ``dt``."""
    return (TIMECONST_STEPS * dt, DAMPRATIO)


@dataclass
class MujocoModel:
    """A compiled MuJoCo model of one robot and its data."""

    params: RobotParameters
    model: Any
    data: Any
    build_time_s: float

    def configure(self, dt: float, integrator: str = "RK4",
                  solref: tuple[float, float] | None = None,
                  solimp: tuple[float, ...] | None = None) -> None:
        """Step size, integrator and constraint softness (fields of the compiled model)."""
        m = self.model
        m.opt.timestep = dt
        m.opt.integrator = getattr(mujoco.mjtIntegrator, {
            "RK4": "mjINT_RK4", "Euler": "mjINT_EULER",
            "implicitfast": "mjINT_IMPLICITFAST"}[integrator])
        m.eq_solref[:] = solref or solref_for(dt)
        if solimp is not None:
            m.eq_solimp[:] = solimp

    def set_state(self, st: Start) -> None:
        d = self.data
        mujoco.mj_resetData(self.model, d)
        q, dq = to_mujoco(st.x0, self.params.n_arms)
        d.qpos[:] = q
        d.qvel[:] = dq
        d.ctrl[:] = st.torques

    def kinetic_energy(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """MuJoCo's own kinetic energy at each (qpos, qvel) row (``energy[1]``)."""
        m, d = self.model, self.data
        out = np.empty(len(qpos))
        for k, (a, b) in enumerate(zip(qpos, qvel, strict=True)):
            d.qpos[:] = a
            d.qvel[:] = b
            mujoco.mj_forward(m, d)
            out[k] = d.energy[1]
        return out

    def tip_xpos(self, qpos: np.ndarray) -> np.ndarray:
        """Arm 1's tip from MuJoCo's forward kinematics (for the check)."""
        m, d = self.model, self.data
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tip1")
        out = np.empty((len(qpos), 2))
        for k, a in enumerate(qpos):
            d.qpos[:] = a
            mujoco.mj_kinematics(m, d)
            out[k] = d.site_xpos[sid, :2]
        return out


def to_mujoco(x0: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """robot.md ``[q, dq]`` (absolute) -> MuJoCo ``qpos, qvel`` (relative elbows)."""
    q, dq = np.asarray(x0[: 2 * n], float), np.asarray(x0[2 * n :], float)
    qp, qv = q.copy(), dq.copy()
    qp[1::2] = q[1::2] - q[0::2]
    qv[1::2] = dq[1::2] - dq[0::2]
    return qp, qv


def to_absolute(qpos: np.ndarray) -> np.ndarray:
    """MuJoCo ``qpos`` rows -> absolute angles (robot.md order)."""
    q = np.array(qpos, float, copy=True)
    q[:, 1::2] += q[:, 0::2]
    return q


def build(params: RobotParameters, *, dt: float = 1e-3, integrator: str = "RK4") -> MujocoModel:
    """Compile the model once (step size and integrator can be changed later)."""
    t0 = time.perf_counter()
    model = mujoco.MjModel.from_xml_string(mjcf(params, dt=dt, integrator=integrator))
    data = mujoco.MjData(model)
    return MujocoModel(params, model, data, time.perf_counter() - t0)


def simulate(mm: MujocoModel, st: Start, *, dt: float = 1e-3, integrator: str = "RK4",
             solref: tuple[float, float] | None = None,
             solimp: tuple[float, ...] | None = None, full: bool = False) -> Any:
    """Step from the scenario's start; ``(t, tcp)`` on ``st.t`` (``full``: also qpos, qvel)."""
    mm.configure(dt, integrator, solref, solimp)
    mm.set_state(st)
    m, d = mm.model, mm.data
    t = st.t
    sample = float(t[1] - t[0])
    ratio = sample / dt
    step = mujoco.mj_step
    if abs(ratio - round(ratio)) < 1e-9 and round(ratio) >= 1:  # dt divides the sample time
        k = int(round(ratio))
        qpos = np.empty((t.size, m.nq))
        qvel = np.empty((t.size, m.nv))
        qpos[0], qvel[0] = d.qpos, d.qvel
        for j in range(1, t.size):
            step(m, d, k)
            qpos[j], qvel[j] = d.qpos, d.qvel
    else:  # dt above the sample time: Hermite interpolation through the steps
        from scipy.interpolate import CubicHermiteSpline

        n_steps = int(math.ceil(st.duration / dt - 1e-9))
        qp = np.empty((n_steps + 1, m.nq))
        qv = np.empty((n_steps + 1, m.nv))
        qp[0], qv[0] = d.qpos, d.qvel
        for j in range(1, n_steps + 1):
            step(m, d)
            qp[j], qv[j] = d.qpos, d.qvel
        ts = np.arange(n_steps + 1) * dt
        spl = CubicHermiteSpline(ts, qp, qv, axis=0)
        qpos, qvel = spl(t), spl(t, 1)
    tcp = tcp_of_q(mm.params, to_absolute(qpos))
    if full:
        return t, tcp, qpos, qvel
    return t, tcp


def tune(params: RobotParameters) -> None:
    """Scan the constraint softness against the tight Kane solution (S1 and S2)."""
    from peers import kane
    from peers._common import max_error, start

    km = kane.build(params)
    mm = build(params)
    dts = (1e-2, 2e-3, 1e-3, 5e-4)
    imps = {"default 0.9-0.95": (0.9, 0.95, 0.001, 0.5, 2.0),
            "0.99": (0.99, 0.99, 0.001, 0.5, 2.0), "0.9999": SOLIMP}
    refs: dict[str, tuple[float, float] | Any] = {
        "(0.02, 1) default": lambda dt: (0.02, 1.0),
        "(0.005, 1)": lambda dt: (0.005, 1.0),
    }
    for k in (2, 3, 4, 8):
        for z in (0.7, 1.0, 2.0):
            refs[f"({k} dt, {z:g})"] = (lambda k, z: lambda dt: (k * dt, z))(k, z)
    for sc in ("S1", "S2"):
        st = start(params, sc)
        _, ref = kane.simulate(km, st, method="DOP853", rtol=1e-13, atol=1e-15)
        print(f"{sc}: RK4 max |tcp - Kane tight| [m] at dt = "
              + ", ".join(f"{dt * 1e3:g}" for dt in dts) + " ms")
        for iname, si in imps.items():
            for rname, rf in refs.items():
                if iname != "0.9999" and rname.startswith(("(2", "(4", "(8")):
                    continue
                errs = [max_error(simulate(mm, st, dt=dt, solref=rf(dt), solimp=si)[1], ref)
                        for dt in dts]
                print(f"  solimp {iname:17s} solref {rname:18s} "
                      + " ".join(f"{e:8.1e}" for e in errs))


def main() -> None:
    from closedchain.params import default_parameters
    from peers._common import closedchain_reference, max_error, residuals_of_q, start

    if not AVAILABLE:
        print("mujoco is not installed: MuJoCo peer skipped")
        return
    params = default_parameters()
    if "--tune" in sys.argv[1:]:
        tune(params)
        return
    mm = build(params)
    print(f"MuJoCo peer: model compiled in {mm.build_time_s * 1e3:.1f} ms")
    st = start(params, "S1")
    t_ref, tcp_ref = closedchain_reference(params, "S1")
    for integrator, dt in (("RK4", 1e-2), ("RK4", 2e-3), ("RK4", 1e-3), ("RK4", 1e-4),
                           ("Euler", 1e-3), ("implicitfast", 1e-3)):
        t0 = time.perf_counter()
        t, tcp, qpos, qvel = simulate(mm, st, dt=dt, integrator=integrator, full=True)
        wall = time.perf_counter() - t0
        T = mm.kinetic_energy(qpos, qvel)
        c = residuals_of_q(params, to_absolute(qpos))
        fk = max_error(mm.tip_xpos(qpos), tcp)
        print(f"S1 {integrator} dt {dt * 1e3:g} ms: max |tcp - closedchain tight| = "
              f"{max_error(tcp, tcp_ref):.2e} m, energy drift (max-min)/T0 = "
              f"{(T.max() - T.min()) / T[0]:.2e}, max |c| = {np.abs(c).max():.2e} m, "
              f"{wall:.3f} s (|numpy tcp - MuJoCo site| = {fk:.1e} m)")


if __name__ == "__main__":
    main()
