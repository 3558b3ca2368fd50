"""Independent peer implementations of the robot, for ``benchmarks/work_precision.py``.

* :mod:`.kane` -- sympy.physics.mechanics ``KanesMethod`` with dependent
  coordinates, integrated with scipy's ``solve_ivp`` (RK45, DOP853).
* :mod:`.ida` -- the same robot as an index-1 DAE, solved with SUNDIALS IDA
  through scikit-sundae.
* :mod:`.mujoco_robot` -- the same robot as an MJCF model in MuJoCo.

None of them uses closedchain's model, CDA, feedback or code generation; only
:mod:`closedchain.params` (the numbers) and the scenario's start state
(:func:`closedchain.simulation.simulate._prepare_run`) come from closedchain, so
that every side starts from the identical state.
"""
