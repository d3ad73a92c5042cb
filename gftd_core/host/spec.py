"""The one spec grammar of ``--guidance``, ``--select`` and ``--corrupt``.

Comma-separated entries, each ``name[:param=value[:param=value...]]``, for example
``rec,rep:radius=0.4:weight=0.2,goal`` or ``noise:sigma=0.1``; values are read as YAML scalars
(:func:`scalar`: ``0.4``, ``true``, ``null``). A guidance name resolves to a guidance term or, failing that, a
condition operator (``repaint``); each entry's parameters are validated by that plugin's
parameter model. Options that add to a spec (``--noise-std``) merge into the parsed entries
(:func:`merge_entry`), never into the string.
"""

from __future__ import annotations

from typing import Any

from gftd_core.host.errors import ParameterError, UnknownComponentError
from gftd_core.host.loading import Registries
from gftd_core.host.registry import Component

Spec = list[tuple[str, dict[str, Any]]]
"""Parsed entries: ``[(name, params), ...]``."""


def parse_spec(text: str, option: str = "--guidance") -> Spec:
    """``"a,b:x=1"`` -> ``[("a", {}), ("b", {"x": 1})]`` (syntax only); errors name ``option``."""
    entries = []
    for raw in text.split(","):
        raw = raw.strip()
        if not raw:
            raise ParameterError(f"{option} '{text}': empty entry (two commas or a trailing comma?)")
        name, *pairs = raw.split(":")
        if "=" in name:
            raise ParameterError(
                f"{option} '{text}': entry '{raw}' has no name (parameters are separated by ':', as in name:a=1:b=2)"
            )
        params: dict[str, Any] = {}
        for pair in pairs:
            key, eq, value = pair.partition("=")
            if not eq or not key.strip():
                raise ParameterError(f"{option} entry '{raw}': '{pair}' must look like param=value")
            if key.strip() in params:
                raise ParameterError(f"{option} entry '{raw}': '{key.strip()}' given twice")
            params[key.strip()] = scalar(value)
        entries.append((name.strip(), params))
    return entries


def scalar(text: str) -> Any:
    """A spec value: ``null``, ``true``/``false``, a decimal integer or float (YAML's ``.inf``/``.nan``
    spellings too), else the text itself.

    Stricter than YAML on purpose: ``0x10`` or ``1e`` stay text, so a parameter model refuses them.
    """
    value = text.strip()
    words = {"null": None, "none": None, "~": None, "true": True, "false": False}
    if value.lower() in words:
        return words[value.lower()]
    for kind in (int, float):
        try:
            return kind(value.replace(".inf", "inf").replace(".nan", "nan") if kind is float else value)
        except ValueError:
            pass
    return value


def merge_entry(spec: Spec, name: str, **params: Any) -> Spec:
    """``spec`` with ``params`` set on every entry called ``name``, or a new entry appended if none is."""
    if not any(entry == name for entry, _ in spec):
        return [*spec, (name, dict(params))]
    return [(entry, {**values, **params} if entry == name else values) for entry, values in spec]


def _entries(spec: str | Spec | None, option: str) -> Spec:
    if not spec:
        return []
    if isinstance(spec, str):
        return parse_spec(spec, option)
    if not isinstance(spec, list) or not all(isinstance(e, tuple) and len(e) == 2 for e in spec):
        raise ParameterError(f"{option}: expected a spec string or (name, params) entries, got {spec!r:.60}")
    return spec


def _named(component: Any, name: str) -> Any:
    """``component`` called by the name the spec gave it (in losses, traces, warnings and errors)."""
    if getattr(component, "name", None) != name:
        try:
            component.name = name
        except AttributeError:  # a read-only or slotted object keeps its own name
            pass
    return component


def _guidance_component(name: str, registries: Registries) -> Component:
    """The guidance term or condition operator called ``name``, or a one-line error listing both kinds."""
    for registry in (registries.guidance, registries.conditioner):
        if name in registry:
            return registry.get(name)
    known = registries.guidance.names() + registries.conditioner.names()
    raise UnknownComponentError(f"unknown guidance '{name}'; available: {', '.join(sorted(known))}")


def build_guidance(spec: str | Spec | None, registries: Registries) -> tuple[list[Any], list[Any]]:
    """Terms and condition operators named by a ``--guidance`` spec."""
    terms: list[Any] = []
    conditioners: list[Any] = []
    for name, params in _entries(spec, "--guidance"):
        component = _guidance_component(name, registries)
        built = _named(component.create(**params), name)
        (terms if component.kind == registries.guidance.kind else conditioners).append(built)
    return terms, conditioners


def resolved_guidance(spec: str | Spec | None, registries: Registries) -> list[list[Any]]:
    """Each ``[name, params]`` of a ``--guidance`` spec with every parameter, defaults filled in (what a result
    record stores, so that a later change of a default does not change what the record says it ran)."""
    entries = _entries(spec, "--guidance")
    return [[name, _guidance_component(name, registries).validate(params).model_dump()] for name, params in entries]


def build_selector(spec: str | Spec | None, registries: Registries) -> Any:
    """The selector named by a ``--select`` spec such as ``kmeans:candidates=100`` (None: no selector)."""
    entries = _entries(spec, "--select")
    if not entries:
        return None
    if len(entries) != 1:
        raise ParameterError(f"--select '{spec}': name one selector")
    name, params = entries[0]
    return registries.selector.create(name, **params)


def build_corruptions(spec: str | Spec | None, registries: Registries) -> list[Any]:
    """The corruptions named by a ``--corrupt`` spec, in order (``missing:ratio=0.5,noise:sigma=0.1``)."""
    return [registries.corruption.create(name, **params) for name, params in _entries(spec, "--corrupt")]
