"""The shipped data of handctl: ``grasps.json``, the experiments' initial grasps
(:mod:`handctl.benchmarks.grasp_table` writes it; :mod:`handctl.model.synthesis` reads it)."""
