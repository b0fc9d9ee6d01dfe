"""What a run needs to be reproduced: the numerical stack, the BLAS kernel, the CPU.

A run is reproducible from its seed on one machine; across machines the last bits differ (BLAS
kernels, instruction sets). Every ``summary.json`` records :func:`numerical_stack` so that a
figure can be traced to the arithmetic that gave it.
"""

from __future__ import annotations

import os
import platform
from importlib import metadata

#: the distributions whose versions a run records
PACKAGES = (
    "handctl",
    "numpy",
    "scipy",
    "pin",
    "mujoco",
    "osqp",
    "qpsolvers",
    "numba",
    "daqp",
    "quadprog",
    "example-robot-data",
)
#: the OpenBLAS settings of the environment a run records
BLAS_ENV = ("OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE", "OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")


def numerical_stack() -> dict:
    """Versions of every numerical package, the BLAS libraries loaded (with their core type and
    threads, from threadpoolctl), the OpenBLAS environment and the CPU (model and flags)."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": versions,
        "blas": blas_info(),
        "blas_env": {k: os.environ.get(k) for k in BLAS_ENV},
        "cpu": cpu_info(),
    }


def blas_info() -> list[dict]:
    """The BLAS and OpenMP libraries loaded in this process (threadpoolctl's view): for each its
    ``internal_api`` (openblas, mkl, ...), version, ``architecture`` (the kernel OpenBLAS chose,
    e.g. ``Haswell``, ``Zen``, ``Prescott``), threading layer and threads, and the file (from
    the package folder on) that ships it."""
    import numpy  # noqa: F401 - load numpy's and scipy's BLAS before looking
    import scipy.linalg  # noqa: F401
    from threadpoolctl import threadpool_info

    out = []
    for lib in threadpool_info():
        item = {k: v for k, v in lib.items() if k != "prefix" and v is not None}
        if "filepath" in item:
            item["filepath"] = _short_path(item["filepath"])
        out.append(item)
    return out


def cpu_info() -> dict:
    """The CPU's model name and flags (Linux ``/proc/cpuinfo``; elsewhere the processor name)."""
    info = {"machine": platform.machine(), "model": platform.processor() or None, "flags": None}
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition(":")
                key = key.strip()
                if key == "model name" and info["model"] in (None, "", platform.machine()):
                    info["model"] = value.strip()
                elif key in ("flags", "Features"):
                    info["flags"] = value.split()
                    break
    except OSError:
        pass
    return info


def _short_path(path: str) -> str:
    """``.../site-packages/numpy.libs/libscipy_openblas...so`` -> from the package folder on."""
    parts = path.replace("\\", "/").split("/")
    for marker in ("site-packages", "dist-packages"):
        if marker in parts:
            return "/".join(parts[parts.index(marker) + 1 :])
    return parts[-1]
