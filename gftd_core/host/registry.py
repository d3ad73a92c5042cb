"""One generic registry type behind every kind of component.

A :class:`Component` records a name, the factory, its pydantic parameter
model, a one-line description and the distribution it came from. A
:class:`Registry` holds the components of one kind; :class:`Registrar` is the
``register`` callback handed to plugin hooks.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from gftd_core.host.errors import (
    DuplicateComponentError,
    ParameterError,
    PluginError,
    UnknownComponentError,
)

NAME_PATTERN = re.compile(r"^[a-z][a-z0-9_]*$")


class NoParams(BaseModel):
    """Parameter model of components that take no parameters."""

    model_config = ConfigDict(extra="forbid")


@dataclass(frozen=True)
class Provider:
    """Where a component came from: plugin name, distribution and version."""

    plugin: str
    distribution: str
    version: str

    def __str__(self) -> str:
        return f"{self.distribution} {self.version} (plugin '{self.plugin}')"


@dataclass(frozen=True)
class Component:
    """One registered component of some kind."""

    kind: str
    name: str
    factory: Callable[..., Any]
    params: type[BaseModel]
    description: str
    provider: Provider

    def validate(self, values: dict[str, Any]) -> BaseModel:
        """Validate ``values`` against the parameter model, one-line errors."""
        return check_params(self.params, f"{self.kind} '{self.name}'", **values)

    def create(self, **values: Any) -> Any:
        """Validate ``values`` and build the component."""
        return self.factory(**self.validate(values).model_dump())

    def parameter_table(self) -> dict[str, Any]:
        """Parameter name -> default (``None`` for required ones)."""
        return {
            name: (None if field.is_required() else field.get_default(call_default_factory=True))
            for name, field in self.params.model_fields.items()
        }


def check_params(params: type[BaseModel], owner: str, **values: Any) -> BaseModel:
    """``values`` validated against the parameter model ``params``, or a one-line :class:`ParameterError`
    naming ``owner`` (``"guidance 'rep'"``). A component built in Python calls it in its constructor, so
    that ``Repeller(radius=-1)`` is refused as ``--guidance rep:radius=-1`` is."""
    try:
        return params.model_validate(values)
    except ValidationError as exc:
        raise ParameterError(
            f"{owner}: {format_validation_error(exc)}; valid parameters: {', '.join(params.model_fields) or 'none'}"
        ) from None


def format_validation_error(exc: ValidationError) -> str:
    """Collapse a pydantic error into one line: ``field: message; ...``."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "value"
        parts.append(f"{loc}: {err['msg']}")
    return "; ".join(parts)


class Registry:
    """Components of one kind, keyed by name."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, Component] = {}

    def add(self, component: Component) -> None:
        """Add a component; a second provider of the same name is an error."""
        old = self._items.get(component.name)
        if old is not None:
            raise DuplicateComponentError(
                f"{self.kind} '{component.name}' is registered twice: by {old.provider} "
                f"and by {component.provider}; block one with GFTD_BLOCK_PLUGINS"
            )
        self._items[component.name] = component

    def get(self, name: str) -> Component:
        """The component called ``name``; unknown names list the available ones."""
        try:
            return self._items[name]
        except KeyError:
            available = ", ".join(sorted(self._items)) or "none installed"
            raise UnknownComponentError(f"unknown {self.kind} '{name}'; available: {available}") from None

    def create(self, name: str, **values: Any) -> Any:
        """Build the component ``name`` from validated parameters."""
        return self.get(name).create(**values)

    def names(self) -> list[str]:
        return sorted(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[Component]:
        return iter(self._items[n] for n in self.names())

    def __len__(self) -> int:
        return len(self._items)


class Registrar:
    """The ``register`` callback handed to one plugin's hook for one kind."""

    def __init__(self, registry: Registry, provider: Provider) -> None:
        self._registry = registry
        self._provider = provider

    def __call__(
        self,
        name: str,
        factory: Callable[..., Any],
        params: type[BaseModel] | None = None,
        description: str | None = None,
    ) -> None:
        kind = self._registry.kind
        where = f"plugin '{self._provider.plugin}' registered {kind} '{name}'"
        if not isinstance(name, str) or not NAME_PATTERN.match(name):
            raise PluginError(f"{where}: names must match {NAME_PATTERN.pattern}")
        if not callable(factory):
            raise PluginError(f"{where}: factory is not callable")
        params = params or NoParams
        if not (isinstance(params, type) and issubclass(params, BaseModel)):
            raise PluginError(f"{where}: params must be a pydantic model class")
        if description is None:
            doc = (factory.__doc__ or "").strip()
            description = doc.splitlines()[0] if doc else ""
        comp = Component(kind, name, factory, params, description.strip(), self._provider)
        self._registry.add(comp)
