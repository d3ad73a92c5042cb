"""The layers of docs/architecture.md, enforced on the source: what may import what."""

from __future__ import annotations

import ast
import importlib
import sys
import warnings
from pathlib import Path

import pytest

from gftd_core import _compat

PACKAGE = Path(__file__).resolve().parents[1] / "gftd_core"

LAYERS = {
    "host": 0,
    "data": 1,
    "model": 2,
    "testing": 3,
    "predict": 3,
    "eval": 3,
    "train": 3,
    "api": 4,
    "builtins": 4,
    "plugin": 4,
    "bench": 4,
    "cli": 5,
}
"""A unit (a sub-package or a top-level module) imports only units of a lower layer, and itself."""

PLUGINS = {"gftd_guidance", "gftd_keepout", "gftd_speedlimit"}
ONLY_IN = {"typer": {"cli"}, "rich": {"cli"}, "matplotlib": {"predict", "testing"}}


def unit_of(path: Path) -> str:
    rel = path.relative_to(PACKAGE).with_suffix("")
    return rel.parts[0]


def imported(path: Path) -> set[str]:
    """Top-level packages and ``gftd_core`` units a module imports anywhere (functions included)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            found.add(f"gftd_core.{parts[1]}" if parts[0] == "gftd_core" and len(parts) > 1 else parts[0])
    return found


MODULES = sorted(p for p in PACKAGE.rglob("*.py") if unit_of(p) not in {"__init__", "_compat"})


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_imports_follow_the_layers(path: Path) -> None:
    unit = unit_of(path)
    for name in imported(path):
        if name.startswith("gftd_core."):
            dep = name.split(".")[1]
            if dep in {"__init__", "_compat", unit}:
                continue
            assert LAYERS[dep] < LAYERS[unit], f"{unit} (layer {LAYERS[unit]}) imports {dep} (layer {LAYERS[dep]})"
        assert name not in PLUGINS, f"the core imports the plugin {name}"
        assert unit in ONLY_IN.get(name, {unit}), f"{name} is imported outside {ONLY_IN[name]}"


def test_every_unit_has_a_layer() -> None:
    units = {unit_of(p) for p in MODULES}
    assert units == set(LAYERS)


def test_old_paths_warn_and_give_the_same_module() -> None:
    for old, new in _compat.MOVED.items():
        sys.modules.pop(f"gftd_core.{old}", None)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            module = importlib.import_module(f"gftd_core.{old}")
        assert module is importlib.import_module(f"gftd_core.{new}")
        assert any(issubclass(w.category, DeprecationWarning) and new in str(w.message) for w in caught), old


def test_plugin_module_exports_what_the_builtins_use() -> None:
    """The built-in plugin package and the example plugins import from ``gftd_core.plugin`` only."""
    root = PACKAGE.parent
    sources = [*(root / "gftd_guidance").glob("*.py"), *(root / "plugins").glob("*/gftd_*/*.py")]
    for path in sources:
        for name in imported(path):
            if name.startswith("gftd_core"):
                assert name == "gftd_core.plugin", f"{path.relative_to(root)} imports {name}"
