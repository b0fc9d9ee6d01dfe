"""The package's layout (issue 24): folders that say what the house is, and the old module
names still importable as the very modules they moved to."""

import importlib
import importlib.util
import pkgutil
import sys
import warnings
from pathlib import Path

import pytest

import handctl
from handctl._moved import MOVED

#: what handctl/ holds at its top: the folders (data: the shipped grasps) and the few modules
#: every layer shares
TOP_MODULES = {"errors", "plant", "resources", "validation", "_moved"}
FOLDERS = {
    "model",
    "forces",
    "controller",
    "planning",
    "run",
    "cli",
    "sim",
    "benchmarks",
    "urdf",
    "data",
}


#: the package's own folder (in a checkout ``handctl.__path__`` also holds the checkout's root,
#: where sim/ and benchmarks/ are found)
HERE = [str(Path(handctl.__file__).parent)]


def test_the_top_level_holds_folders_and_the_shared_modules_only():
    found = {m.name: m.ispkg for m in pkgutil.iter_modules(HERE)}
    assert {n for n, pkg in found.items() if not pkg} == TOP_MODULES
    assert {n for n, pkg in found.items() if pkg} <= FOLDERS


@pytest.mark.parametrize("old", sorted(MOVED))
def test_an_old_module_name_is_the_moved_module_with_a_warning(old):
    new = importlib.import_module(MOVED[old])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sys.modules.pop(old, None)
        module = importlib.import_module(old)
    assert module is new
    assert any(
        issubclass(w.category, DeprecationWarning) and MOVED[old] in str(w.message) for w in caught
    )


def test_every_moved_module_exists_and_no_old_file_is_left():
    for old, new in MOVED.items():
        assert importlib.util.find_spec(new) is not None, new
        parent, leaf = old.rsplit(".", 1)
        assert not any(m.name == leaf and not m.ispkg for m in pkgutil.iter_modules(HERE)), (
            f"{old} still has a file of its own"
        )
