"""Benchmarks and paper reproductions, reachable through the ``handctl`` command.

A benchmark is a module ``bench_NAME`` and an experiment ``exp_NAME``; each has
``add_arguments(parser)`` (its options, each checked where it is parsed), ``main(args)`` and
``run(argv)`` (parse and run, also ``python -m``). ``handctl bench --help`` /
``handctl experiment --help`` list them with the first line of each module's docstring, read
without importing the module (:func:`summary`).
"""

from __future__ import annotations

import ast
import functools
from importlib import resources

#: ``handctl bench NAME [--json FILE]``: modules ``bench_NAME``
BENCHMARKS = ("kinematics", "forces", "sim", "cycle")

#: ``handctl experiment NAME [options]``: modules ``exp_NAME``
EXPERIMENTS = ("fig5", "fig6", "trials", "fig7", "grasps")


@functools.cache
def summary(module: str) -> str:
    """The first line of the docstring of this package's ``module`` (e.g. ``"exp_fig5"``),
    parsed from its source: importing an experiment costs ~1 s, parsing it ~1 ms."""
    source = (resources.files(__name__) / f"{module}.py").read_text(encoding="utf-8")
    doc = ast.get_docstring(ast.parse(source)) or ""
    return doc.splitlines()[0] if doc else module
