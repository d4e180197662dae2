"""The planner's stages, one module each, every one returning a typed result.

- :mod:`planner.stages.milp`: stage 1, the MILP on HiGHS (contacts, surfaces, yaw segments);
- :mod:`planner.stages.conic`: stage 2, Clarabel with the integers fixed (exact cones,
  sequential linearization of the angular dynamics, force polish);
- :mod:`planner.stages.recompile`: stage 2's problem compiled once, its linearization's rows
  compiled again for each later solve;
- :mod:`planner.stages.extract`: a solved stage becomes a :class:`planner.plan.Plan`
  (swing arcs, footsteps, exact margins);
- :mod:`planner.stages.torque_repair`: verification, and stage 2 again with exact
  Jacobians when only the joint torques fail.

:func:`planner.solve.plan` chains them.
"""
