"""Where handctl finds what it reads at run time, and where it keeps its caches.

Files read at run time ship inside the installed package (the Shadow Hand URDF is the package
data of :mod:`handctl.urdf`, the repository's ``urdf/`` folder) and are found with
:mod:`importlib.resources`, so a wheel works wherever it is installed. Caches go to the user's
cache folder (``$HANDCTL_CACHE``, else platformdirs' user cache folder, else
``$XDG_CACHE_HOME/handctl`` or ``~/.cache/handctl``), never into site-packages or the current
folder.
"""

from __future__ import annotations

import atexit
import contextlib
import hashlib
import os
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

from handctl.errors import HandModelError

#: the package whose data are the URDFs we author (the repository's ``urdf/`` folder)
URDF_PACKAGE = "handctl.urdf"

_files = contextlib.ExitStack()
atexit.register(_files.close)
_extracted: dict[str, Path] = {}


def urdf_dir() -> Path:
    """The folder of the URDFs we author (``$HANDCTL_URDF_DIR`` overrides it)."""
    env = os.environ.get("HANDCTL_URDF_DIR")
    if env:
        return Path(env)
    return urdf_path("shadow_hand.urdf").parent


def urdf_path(name: str) -> Path:
    """A real file path of the shipped URDF ``name`` (``$HANDCTL_URDF_DIR`` overrides the folder).

    Pinocchio and MuJoCo read files by path: a package installed as a zip is extracted once to a
    temporary file that lives until the process ends.
    """
    env = os.environ.get("HANDCTL_URDF_DIR")
    if env:
        return Path(env) / name
    if name not in _extracted:
        try:
            resource = resources.files(URDF_PACKAGE) / name
        except ModuleNotFoundError as exc:
            raise HandModelError(
                f"the package data {URDF_PACKAGE} is not installed: {exc}"
            ) from exc
        if not resource.is_file():
            shipped = sorted(
                p.name for p in resources.files(URDF_PACKAGE).iterdir() if p.name.endswith(".urdf")
            )
            raise HandModelError(f"no URDF {name!r} in {URDF_PACKAGE}; shipped: {shipped}")
        _extracted[name] = Path(_files.enter_context(resources.as_file(resource)))
    return _extracted[name]


def cache_dir(*parts: str) -> Path:
    """handctl's user cache folder (not created), joined with ``parts``.

    ``$HANDCTL_CACHE`` if set; else platformdirs' user cache folder for ``handctl`` (on Linux
    ``$XDG_CACHE_HOME/handctl``, by default ``~/.cache/handctl``); without platformdirs the XDG
    rule itself.
    """
    env = os.environ.get("HANDCTL_CACHE")
    if env:
        root = Path(env)
    else:
        try:
            import platformdirs
        except ImportError:  # pragma: no cover - platformdirs is a dependency
            xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
            root = Path(xdg) / "handctl"
        else:
            root = Path(platformdirs.user_cache_dir("handctl", appauthor=False))
    return root.joinpath(*parts)


def numba_cache_to_user_folder(sources: Sequence[Path] = ()):
    """Point numba's on-disk cache at :func:`cache_dir` ``("numba")`` for the kernels decorated
    from now on, instead of ``__pycache__`` next to their source (site-packages, for a wheel);
    returns the function that puts numba's setting back (call it after the decorators).

    numba picks a function's cache folder when ``@njit(cache=True)`` decorates it, so the setting
    is needed only while a module's kernels are defined, and other numba users in the process
    keep theirs. ``$NUMBA_CACHE_DIR``, if set, is left to decide.

    sources: the files of kernels that call each other across files. numba checks only the
    defining file of a cached kernel, so a kernel would keep the machine code of a helper from
    another file as it was when the kernel was cached; with ``sources`` the cache goes to a
    subfolder named by the hash of their contents (under ``$NUMBA_CACHE_DIR`` too), so that a
    change to any of them compiles them all afresh.
    """
    import numba

    env = os.environ.get("NUMBA_CACHE_DIR")
    if env and not sources:
        return lambda: None
    folder = Path(env) if env else cache_dir("numba")
    if sources:
        digest = hashlib.sha256()
        for path in sorted(sources):
            digest.update(path.name.encode() + b"\0" + path.read_bytes())
        folder = folder / f"sources-{digest.hexdigest()[:16]}"
    previous = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = str(folder)

    def restore() -> None:
        numba.config.CACHE_DIR = previous

    return restore
