"""Mechanisms other than the robot, entering through the same API.

Each module builds an :class:`~closedchain.descriptor.system.InputAffineSystem`
from its own sympy expressions and has a ``main()`` that runs the constraint
dynamics algorithm and prints the text report:

* :mod:`closedchain.examples.pendulum` -- a planar pendulum in Cartesian
  coordinates with the rod force as fictitious input (dim N = 2 in 4);
* :mod:`closedchain.examples.linear_chain` -- a linear descriptor system whose
  inputs reach the constraint only at its third derivative (k* = 3).
"""
