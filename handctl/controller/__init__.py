"""The local manipulation controller (the paper's Fig. 2) and its stages, a module each.

- :mod:`.control`: :class:`~.control.LocalManipulationController`, whose ``step`` composes
  the stages below; :mod:`.params` its gains (``ControlParams``), :mod:`.roles` the fingers'
  roles, :mod:`.observation` the observation's check;
- contact estimation: :mod:`.estimation` (the contacts on the pads, ``EstimatorParams``) and
  :mod:`.contact_sets` (who holds, is engaged, is planned);
- pose tracking: :mod:`.tracking`, with the pose filters (:mod:`.pose`) and the fingertips'
  fit of the object's motion (:mod:`.held_motion`);
- force planning: :mod:`.force_plan` (the planner, the handoff, the slip answer of
  :mod:`.slip`);
- the composite position/force law: :mod:`.law`;
- inverse kinematics: :mod:`.ik`;
- the compiled kernels of every stage: :mod:`.kernels`.
"""
