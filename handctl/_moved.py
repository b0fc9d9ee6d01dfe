"""The modules' names before the layout of issue 24, as aliases of where they live now.

``import handctl.control`` (and ``from handctl.control import ...``) still works and gives the
very module ``handctl.controller.control`` (one module object, so isinstance checks and
monkeypatches agree), with a DeprecationWarning naming the new path.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings

#: old module name -> new module name
MOVED = {
    "handctl.cliargs": "handctl.cli.args",
    "handctl.closing": "handctl.planning.closing",
    "handctl.control": "handctl.controller.control",
    "handctl.cycles": "handctl.planning.cycles",
    "handctl.episode": "handctl.run.episode",
    "handctl.estimation": "handctl.controller.estimation",
    "handctl.exploration": "handctl.planning.exploration",
    "handctl.gait": "handctl.planning.gait",
    "handctl.grasp": "handctl.model.grasp",
    "handctl.hand": "handctl.model.hand",
    "handctl.kernels": "handctl.controller.kernels",
    "handctl.outputs": "handctl.run.outputs",
    "handctl.prediction": "handctl.planning.prediction",
    "handctl.provenance": "handctl.run.provenance",
    "handctl.regrasp": "handctl.planning.regrasp",
    "handctl.replay": "handctl.run.replay",
    "handctl.scenarios": "handctl.run.scenarios",
    "handctl.shape": "handctl.model.shape",
    "handctl.slip": "handctl.controller.slip",
    "handctl.surface": "handctl.planning.surface",
    "handctl.sweep": "handctl.run.sweep",
    "handctl.synthesis": "handctl.model.synthesis",
}


class _Alias(importlib.abc.Loader):
    def __init__(self, new: str):
        self.new = new

    def create_module(self, spec):
        warnings.warn(
            f"{spec.name} moved to {self.new}; the old name is an alias",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.new)

    def exec_module(self, module) -> None:
        pass  # the module is the new one, already executed


class _MovedFinder(importlib.abc.MetaPathFinder):
    def find_spec(self, fullname, path, target=None):
        new = MOVED.get(fullname)
        if new is None:
            return None
        return importlib.machinery.ModuleSpec(fullname, _Alias(new))


if not any(isinstance(f, _MovedFinder) for f in sys.meta_path):
    sys.meta_path.append(_MovedFinder())
