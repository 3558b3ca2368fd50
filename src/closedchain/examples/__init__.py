"""Mechanisms through the same API: a gallery, each a module with ``main()``.

Every gallery module builds its mechanism as a user would -- a
:class:`sympy.physics.mechanics.System` with joints or hand-written
kinematics, loads and closures -- and passes it to
:meth:`closedchain.Mechanism.from_system`.  Each exposes

* ``NAME`` and ``DESCRIPTION`` (one line, for ``closedchain examples``);
* ``system(**values) -> (System, inputs, constants)``: the sympy model;
* ``mechanism(**values) -> Mechanism``;
* ``start(mech) -> (q0, u0)``: the start of the default run;
* ``run(mech=None, *, method, rtol, atol, dt) -> Trajectory``: the default run;
* ``main(out=None) -> Trajectory``: the run, a printed summary, and with
  ``out`` the files (``trajectory.csv``, ``summary.json``, figures).

``closedchain simulate --example NAME --out DIR`` runs one.  Two older
examples build an :class:`~closedchain.descriptor.system.InputAffineSystem`
by hand and print the algorithm's report only:
:mod:`~closedchain.examples.pendulum` (a Cartesian pendulum, dim N = 2 in 4)
and :mod:`~closedchain.examples.linear_chain` (inputs reach the constraint at
its third derivative, k* = 3).
"""

from __future__ import annotations

import difflib
from importlib import import_module
from types import ModuleType

from closedchain.errors import ModelError

#: name -> (module, one-line description); the modules are imported on demand
GALLERY: dict[str, tuple[str, str]] = {
    "four_bar": ("closedchain.examples.four_bar",
                 "the four-bar linkage of sympy's documentation, under gravity, driven at "
                 "the crank"),
    "slider_crank": ("closedchain.examples.slider_crank",
                     "a slider-crank (pin and prismatic joints), a torque on the crank"),
    "knife_edge": ("closedchain.examples.knife_edge",
                   "a knife edge (sled) on a plane: a velocity-level (nonholonomic) closure"),
    "parallelogram": ("closedchain.examples.parallelogram",
                      "a parallelogram with a third parallel crank: a redundant closure, "
                      "minimum-norm forces"),
    "delta": ("closedchain.examples.delta",
              "a spatial Delta robot: three closed loops, the platform tracking a path"),
    "planar_3rrr": ("closedchain.examples.planar_3rrr",
                    "a planar 3-RRR robot with a triangular platform: position and "
                    "orientation tracked"),
    "planar_4rrr": ("closedchain.examples.planar_4rrr",
                    "the 3-RRR with a fourth arm: redundantly actuated, prestressed "
                    "(sum of the torques)"),
}


def example_names() -> tuple[str, ...]:
    return tuple(GALLERY)


def load_example(name: str) -> ModuleType:
    """The gallery module of ``name`` (a clear error with a suggestion otherwise)."""
    if name not in GALLERY:
        close = difflib.get_close_matches(name, list(GALLERY), n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        raise ModelError(f"--example {name!r}: no such example{hint}; "
                         f"`closedchain examples` lists them: {', '.join(GALLERY)}")
    return import_module(GALLERY[name][0])
