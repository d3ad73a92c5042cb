"""Import paths before the layered layout (0.1): each still imports, with a DeprecationWarning,
for one release. docs/architecture.md lists the new homes."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings
from importlib.machinery import ModuleSpec
from types import ModuleType

MOVED = {
    "analytic": "testing.analytic",
    "baselines": "predict.baselines",
    "checkpoint": "model.checkpoint",
    "cli_data": "cli.data",
    "cli_eval": "cli.eval",
    "cli_sample": "cli.sample",
    "cli_train": "cli.train",
    "config": "train.config",
    "denoiser": "host.denoiser",
    "edge_kernels": "model.edge_kernels",
    "errors": "host.errors",
    "evaluation": "eval.evaluation",
    "gat": "model.gat",
    "guidance": "host.guidance",
    "guidance_spec": "host.spec",
    "hookspecs": "host.hookspecs",
    "metrics": "eval.metrics",
    "plotting": "predict.plotting",
    "plugins": "host.loading",
    "predictor": "predict.predictor",
    "projection": "testing.projection",
    "registry": "host.registry",
    "sampler": "host.sampler",
    "scene": "data.scene",
    "schedule": "host.schedule",
    "selection": "predict.selection",
    "training": "train.trainer",
}
"""Old module name under ``gftd_core`` -> its new dotted path under ``gftd_core``."""


class _Alias(importlib.abc.Loader):
    """Loads an old name as the module at its new path (the same module object)."""

    def __init__(self, target: str) -> None:
        self.target = target

    def create_module(self, spec: ModuleSpec) -> ModuleType:
        warnings.warn(
            f"{spec.name} moved to {self.target}; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        return importlib.import_module(self.target)

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the target module is already executed."""


class MovedModules(importlib.abc.MetaPathFinder):
    """Finds ``gftd_core.<old>`` for every old name of :data:`MOVED`."""

    def find_spec(self, fullname: str, path: object = None, target: object = None) -> ModuleSpec | None:
        package, _, name = fullname.partition(".")
        if package != "gftd_core" or name not in MOVED:
            return None
        return importlib.util.spec_from_loader(fullname, _Alias(f"gftd_core.{MOVED[name]}"))


def install() -> None:
    """Put the finder on ``sys.meta_path`` once."""
    if not any(isinstance(f, MovedModules) for f in sys.meta_path):
        sys.meta_path.append(MovedModules())
