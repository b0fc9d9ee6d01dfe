"""Shared machinery of the benchmarks: a timer (warm-up, median, p95), machine facts, JSON reports.

Every figure a benchmark prints is measured in that run. Comparisons are timed side by side in the
same process and reported as ratios of medians (DESIGN.md, "Outputs people and scripts read").
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from handctl.run.outputs import writing


@dataclass(frozen=True)
class Timing:
    """Timing of one benchmark row. Times in microseconds [us]."""

    name: str
    median_us: float
    p95_us: float
    n: int

    def as_dict(self) -> dict:
        return asdict(self)


def time_call(name: str, fn: Callable[[], object], n: int = 2000, warmup: int = 200) -> Timing:
    """Time ``fn()`` ``n`` times after ``warmup`` untimed calls; each call is timed on its own."""
    for _ in range(warmup):
        fn()
    samples = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn()
        samples[k] = clock() - t0
    samples *= 1e-3
    return Timing(name, float(np.median(samples)), float(np.percentile(samples, 95)), n)


def time_calls_interleaved(
    calls: dict[str, Callable[[], object]], n: int = 2000, warmup: int = 200
) -> list[Timing]:
    """Time several calls that a comparison sets side by side, taking turns call by call (each
    timed on its own), so that the machine's load and the simulated state are the same for
    all of them: ``{name: fn}`` -> one :class:`Timing` per name, in that order."""
    fns = list(calls.values())
    for _ in range(warmup):
        for fn in fns:
            fn()
    samples = np.empty((len(fns), n))
    clock = time.perf_counter_ns
    for k in range(n):
        for j, fn in enumerate(fns):
            t0 = clock()
            fn()
            samples[j, k] = clock() - t0
    samples *= 1e-3
    return [
        Timing(name, float(np.median(row)), float(np.percentile(row, 95)), n)
        for name, row in zip(calls, samples, strict=True)
    ]


def machine_info() -> dict:
    """Facts about the machine a report was measured on."""
    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
    }
    for mod in ("pinocchio", "osqp", "qpsolvers", "mujoco"):
        try:
            info[mod] = __import__(mod).__version__
        except Exception:  # noqa: BLE001 - a missing optional backend is just not reported
            pass
    return info


def report(benchmark: str, results: list[Timing], ratios: dict[str, float], **extra) -> dict:
    """The report dict of DESIGN.md's schema (extra keys go beside ``results``)."""
    out = {
        "benchmark": benchmark,
        "machine": machine_info(),
        "results": [r.as_dict() for r in results],
        "ratios": {k: float(v) for k, v in ratios.items()},
    }
    out.update(extra)
    return out


def write_json(data: dict, path: str | os.PathLike) -> Path:
    """Write ``data`` to ``path`` atomically (temporary name, then rename); a failed write is an
    OutputError naming ``path``."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with writing(path):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data, indent=2) + "\n")
        tmp.replace(path)
    return path


def print_table(results: list[Timing], ratios: dict[str, float] | None = None) -> None:
    """Print the rows (and ratios) as a Markdown table, ready for the README."""
    width = max(len(r.name) for r in results)
    print(f"| {'row'.ljust(width)} | median [us] | p95 [us] | n |")
    print(f"|{'-' * (width + 2)}|------------:|---------:|--:|")
    for r in results:
        print(f"| {r.name.ljust(width)} | {r.median_us:11.2f} | {r.p95_us:8.2f} | {r.n} |")
    for key, value in (ratios or {}).items():
        print(f"ratio {key}: {value:.2f}")
