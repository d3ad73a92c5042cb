"""The generic registry: names, duplicates, unknown names, parameter models."""

from __future__ import annotations

import pytest
from pydantic import BaseModel, ConfigDict

from gftd_core.host.errors import DuplicateComponentError, ParameterError, PluginError, UnknownComponentError
from gftd_core.host.registry import Provider, Registrar, Registry


class Params(BaseModel):
    model_config = ConfigDict(extra="forbid")
    radius: float = 0.5


def make(radius: float) -> tuple[str, float]:
    """Build a thing with a radius."""
    return ("thing", radius)


def _registrar(registry: Registry, plugin: str = "p1") -> Registrar:
    return Registrar(registry, Provider(plugin, f"dist-{plugin}", "1.0"))


def test_register_create_and_describe():
    reg = Registry("guidance")
    _registrar(reg)("thing", make, Params)
    comp = reg.get("thing")
    assert comp.description == "Build a thing with a radius."
    assert comp.provider.distribution == "dist-p1"
    assert reg.create("thing", radius=2.0) == ("thing", 2.0)
    assert comp.parameter_table() == {"radius": 0.5}


def test_duplicate_names_name_both_providers():
    reg = Registry("guidance")
    _registrar(reg, "p1")("thing", make, Params)
    with pytest.raises(DuplicateComponentError) as err:
        _registrar(reg, "p2")("thing", make, Params)
    assert "dist-p1" in str(err.value) and "dist-p2" in str(err.value)


def test_unknown_name_lists_available():
    reg = Registry("guidance")
    _registrar(reg)("thing", make, Params)
    _registrar(reg)("other", make, Params)
    with pytest.raises(UnknownComponentError, match="available: other, thing"):
        reg.get("nope")


@pytest.mark.parametrize("name", ["Thing", "1abc", "with-dash", "", "a b"])
def test_bad_names_are_refused(name):
    with pytest.raises(PluginError, match="names must match"):
        _registrar(Registry("guidance"))(name, make, Params)


def test_params_must_be_a_pydantic_model_and_factory_callable():
    reg = Registry("guidance")
    with pytest.raises(PluginError, match="pydantic"):
        _registrar(reg)("thing", make, dict)  # type: ignore[arg-type]
    with pytest.raises(PluginError, match="not callable"):
        _registrar(reg)("thing", 3, Params)  # type: ignore[arg-type]


def test_unknown_and_bad_parameters_are_one_line_errors():
    reg = Registry("guidance")
    _registrar(reg)("thing", make, Params)
    with pytest.raises(ParameterError) as err:
        reg.create("thing", radious=1.0)
    assert "radious" in str(err.value) and "valid parameters: radius" in str(err.value)
    assert "\n" not in str(err.value)
    with pytest.raises(ParameterError, match="radius"):
        reg.create("thing", radius="wide")
