"""Benchmarks and paper reproductions, reachable through the ``handctl`` command.

A benchmark is a module ``bench_NAME`` and an experiment ``exp_NAME``; each has
``add_arguments(parser)`` (its options, each checked where it is parsed), ``main(args)`` and
``run(argv)`` (parse and run, also ``python -m``). ``handctl bench NAME`` / ``handctl experiment
NAME`` list them with the one line below, the first line of the module's docstring (a test keeps
the two equal).
"""

#: name -> one line, ``handctl bench NAME [--json FILE]``
BENCHMARKS = {
    "kinematics": "Kinematics benchmark: one ``update(q)`` plus the contact Jacobians and "
    "manipulabilities.",
    "forces": "Force planners: timing of the solver paths, and the centroid vs friction-cone "
    "comparison.",
    "sim": "Simulation benchmark: the MuJoCo plant alone, hand and object in contact.",
    "cycle": "Control-cycle benchmark: one full controller cycle on realistic observations; the "
    "closed loop.",
}

#: name -> one line, ``handctl experiment NAME [options]``
EXPERIMENTS = {
    "fig5": "Paper Fig. 5: grasp, release, relax the ring finger, rotate the sphere with three "
    "fingers.",
    "fig6": "Paper Fig. 6: the ring finger explores the unknown surface (Algorithm 1).",
    "trials": "The random-start study of section V-b: N random initial gradients, Algorithm 1 vs "
    "the faster one.",
    "fig7": "Paper Fig. 7: one cycle of the finger gait, every finger exploring in turn (R, M, F, "
    "T).",
}
