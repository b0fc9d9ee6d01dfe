"""Benchmarks, each a module ``benchmarks.bench_NAME`` with ``run(argv) -> dict`` (the JSON report).

They are reachable as ``handctl bench NAME [--json FILE]`` or ``python -m benchmarks.bench_NAME``.
"""

BENCHMARKS = ("kinematics", "forces", "sim", "cycle")
