"""The paths a command writes: checked before the work starts, and a failed write an error.

Each output option's type (:mod:`handctl.cli.args`) checks its path where the option is parsed,
so a path that cannot be written ends the command with one line ``handctl: error: ...`` (exit
status 2) before anything is built or run. The writers write through :func:`writing`, so a
write that fails later (a full disk, a folder removed meanwhile) is an :class:`OutputError`
naming the path, never a traceback or a silent success.

"Can be written" is tried, not read from permission bits (which do not stop root):

- the folder the output goes in exists and is a folder, except ``runs/`` in the current folder
  (where the default run folders ``runs/demo``, ``runs/fig5``, ... go), which is made on the way;
  a path below a missing folder is refused, so a typo does not make a tree of folders;
- a file can be created in that folder (a temporary file is made and removed: ``/proc``,
  ``/sys`` and a read-only mount refuse);
- an existing output is of the kind that is written (a regular file for a file, a folder for
  a folder).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from handctl.errors import OutputError

#: the folder of the default run folders, made in the current folder if missing
RUNS = Path("runs")


def check_file(path: str | os.PathLike[str]) -> Path:
    """``path`` as a Path if a command can write the file there: a new file, or a regular file it
    replaces, in a folder it can write. Else an OutputError."""
    text = _text(path)
    target = Path(text)
    if text.endswith(("/", os.sep)) or target.is_dir():
        raise OutputError(f"{text!r} is a folder; give a file name")
    if target.exists() and not target.is_file():
        raise OutputError(f"{text!r} exists and is not a regular file")
    _check_can_create_in(target.parent, text)
    return target


def check_folder(path: str | os.PathLike[str], *, written_beside: bool = False) -> Path:
    """``path`` as a Path if a command can write into that folder (new or existing). Else an
    OutputError.

    written_beside: the folder is written under a temporary name beside it and renamed when
        complete (a run folder), so its parent must take new entries even if it exists.
    """
    text = _text(path)
    target = Path(text)
    if target.exists() and not target.is_dir():
        raise OutputError(f"{text!r} exists and is not a folder")
    if target.exists() and not written_beside:
        _check_can_create_in(target, text)
    else:
        _check_can_create_in(target.parent, text)
    return target


@contextlib.contextmanager
def writing(path: str | os.PathLike[str]) -> Iterator[None]:
    """Turn an OSError of the block, which writes ``path``, into an OutputError naming it."""
    try:
        yield
    except OSError as exc:
        raise OutputError(f"writing {str(path)!r} failed: {exc}") from exc


def _text(path: str | os.PathLike[str]) -> str:
    text = os.fspath(path)
    if not text.strip() or "\0" in text:
        raise OutputError(f"an output path must be a non-empty path, got {text!r}")
    return text


def _check_can_create_in(folder: Path, text: str) -> None:
    """A file can be created in ``folder`` (or, for ``runs/``, in the folder it is made in)."""
    nearest = next(p for p in (folder, *folder.parents) if p.exists())  # at worst "." or "/"
    if not nearest.is_dir():
        raise OutputError(f"{text!r}: {str(nearest)!r} is a file, not a folder")
    if nearest != folder and not (folder == RUNS and nearest == Path(".")):
        raise OutputError(f"{text!r}: the folder {str(folder)!r} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=".handctl-write-test-", dir=nearest)
    except OSError as exc:
        raise OutputError(f"{text!r}: cannot write in {str(nearest)!r} ({exc.strerror})") from None
    os.close(fd)
    os.unlink(probe)
