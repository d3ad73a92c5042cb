"""Every hook is documented, reaches the right registry, and is in the guide."""

from __future__ import annotations

import inspect
from pathlib import Path

import pytest

from gftd_core.host import hookspecs
from gftd_core.host.loading import load_registries

DOCS = Path(__file__).resolve().parents[1] / "docs" / "plugins.md"

PLUGIN = """
from gftd_core.host.hookspecs import hookimpl

def make():
    '''A component for the hook test.'''
    return "made"

@hookimpl
def {hook}(register):
    register("hook_probe", make)
"""


def _hook(name: str):
    return getattr(hookspecs, name)


@pytest.mark.parametrize("kind,hook", sorted(hookspecs.KINDS.items()))
def test_each_hook_is_documented_with_its_signature(kind, hook):
    func = _hook(hook)
    assert (func.__doc__ or "").strip(), f"{hook} has no docstring"
    assert list(inspect.signature(func).parameters) == ["register"]
    assert f"`{hook}(register)`" in DOCS.read_text(), f"{hook} is not in docs/plugins.md"


@pytest.mark.parametrize("kind,hook", sorted(hookspecs.KINDS.items()))
def test_each_hook_registers_into_its_own_kind(kind, hook, install_fake_plugin):
    install_fake_plugin("probe", f"probe_{kind}", PLUGIN.format(hook=hook))
    regs = load_registries()
    assert regs[kind].create("hook_probe") == "made"
    others = [k for k in hookspecs.KINDS if k != kind]
    assert all("hook_probe" not in regs[k] for k in others)


def test_every_hookspec_is_listed_in_kinds():
    specs = {n for n, f in vars(hookspecs).items() if callable(f) and n.startswith("register_")}
    assert specs == set(hookspecs.KINDS.values())
