"""The kernels' numba cache, keyed by the sources of the whole package.

The kernels of this package call each other across its files (the helpers of :mod:`.linalg`
from every stage's module), and numba checks only a cached kernel's own file: a caller would
keep a changed helper's old machine code. So the package's cache folder is named by the hash of
all its files (:func:`handctl.resources.numba_cache_to_user_folder`): a change to any of them
compiles the package's kernels afresh.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from handctl.resources import numba_cache_to_user_folder

SOURCES = tuple(sorted(Path(__file__).parent.glob("*.py")))

#: the decorator options of every kernel of the package (``njit(**JIT)``)
JIT = {"cache": True, "nogil": True, "error_model": "numpy"}


def numba_cache_for_the_package() -> Callable[[], None]:
    """Set numba's cache folder for the package's kernels decorated from now on; returns the
    function that puts numba's setting back (call it after the decorators)."""
    return numba_cache_to_user_folder(SOURCES)
