"""Benchmarks, each a module ``benchmarks.bench_NAME`` with ``run(argv) -> dict`` (the JSON report).

They are reachable as ``handctl bench NAME [--json FILE]`` or ``python -m benchmarks.bench_NAME``.
"""

BENCHMARKS = ("kinematics", "forces", "sim", "cycle")

#: Paper reproductions, modules ``benchmarks.exp_NAME``: ``handctl experiment NAME [options]``.
EXPERIMENTS = ("fig5", "fig6", "trials", "fig7")
