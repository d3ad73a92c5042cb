"""Parse ``--guidance`` strings such as ``rec,rep:radius=0.4:weight=0.2,goal:weight=2``.

Comma-separated entries, each ``name[:param=value[:param=value...]]``; values
are read as YAML scalars (``0.4``, ``true``, ``null``). Names resolve to a
guidance term or, failing that, a condition operator (``repaint``); each
entry's parameters are validated by that plugin's parameter model.
"""

from __future__ import annotations

from typing import Any

import yaml

from gftd_core.host.errors import ParameterError, UnknownComponentError
from gftd_core.host.loading import Registries


def parse_spec(text: str) -> list[tuple[str, dict[str, Any]]]:
    """``"a,b:x=1"`` -> ``[("a", {}), ("b", {"x": 1})]`` (syntax only)."""
    entries = []
    for raw in text.split(","):
        raw = raw.strip()
        if not raw:
            raise ParameterError(f"--guidance '{text}': empty entry (two commas or a trailing comma?)")
        name, *pairs = raw.split(":")
        params: dict[str, Any] = {}
        for pair in pairs:
            key, eq, value = pair.partition("=")
            if not eq or not key.strip():
                raise ParameterError(f"--guidance entry '{raw}': '{pair}' must look like param=value")
            try:
                params[key.strip()] = yaml.safe_load(value)
            except yaml.YAMLError:
                params[key.strip()] = value
        entries.append((name.strip(), params))
    return entries


def build_guidance(text: str | None, registries: Registries) -> tuple[list[Any], list[Any]]:
    """Terms and condition operators named by a ``--guidance`` string."""
    terms: list[Any] = []
    conditioners: list[Any] = []
    for name, params in parse_spec(text) if text else []:
        if name in registries.guidance:
            terms.append(registries.guidance.create(name, **params))
        elif name in registries.conditioner:
            conditioners.append(registries.conditioner.create(name, **params))
        else:
            known = registries.guidance.names() + registries.conditioner.names()
            raise UnknownComponentError(f"unknown guidance '{name}'; available: {', '.join(sorted(known))}")
    return terms, conditioners


def build_selector(text: str | None, registries: Registries) -> Any:
    """The selector named by a ``--select`` string such as ``kmeans:candidates=100`` (None: no selector)."""
    if not text:
        return None
    entries = parse_spec(text)
    if len(entries) != 1:
        raise ParameterError(f"--select '{text}': name one selector")
    name, params = entries[0]
    return registries.selector.create(name, **params)
