"""The component listing ``gftd plugins`` prints, kept on disk so that listing imports no plugin (and no torch).

A listing is a list of rows (kind, name, description, provider, version, parameter defaults) in their JSON
form. :func:`cached_rows` returns the stored rows when the :func:`fingerprint` of the installation still
matches the one they were stored under, else None; :func:`store_rows` writes them, best effort (a cache
folder that cannot be written only costs the next call its plugin imports).

The fingerprint covers what could change a row without a new gftd: gftd's version; every installed
distribution's name and version (a plugin's dependencies too); the ``gftd`` entry points; the path, size
and modification time of every ``.py`` file of each entry point's top-level module or package and of
each plugin folder; and ``GFTD_BLOCK_PLUGINS``. Finding a module's files uses
:func:`importlib.util.find_spec` on its top-level name, which imports nothing.
"""

from __future__ import annotations

import hashlib
import importlib.metadata as md
import importlib.util
import json
import os
import sys
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from gftd_core import __version__
from gftd_core.host.loading import BLOCK_ENV, ENTRY_POINT_GROUP, PLUGINS_DIR_ENV
from gftd_core.host.runtime import cache_dir


def cache_file() -> Path:
    """The listing's file in :func:`~gftd_core.host.runtime.cache_dir`, one per Python environment (two
    virtual environments sharing a cache folder do not overwrite each other's listing)."""
    where = hashlib.sha256(f"{sys.prefix}\0{sys.executable}".encode()).hexdigest()[:16]
    return cache_dir() / f"plugins-{where}.json"


def fingerprint(plugins_dirs: Iterable[Path] = ()) -> str:
    """A hash of everything the listing depends on (see the module docstring)."""
    digest = hashlib.sha256()
    for part in _fingerprint_parts(list(plugins_dirs)):
        digest.update(part.encode("utf-8", "surrogateescape") + b"\0")
    return digest.hexdigest()


def _fingerprint_parts(plugins_dirs: list[Path]) -> Iterator[str]:
    yield f"gftd {__version__}"
    yield f"block {os.environ.get(BLOCK_ENV, '')}"
    yield from sorted(f"dist {d.metadata['Name']} {d.version}" for d in md.distributions())
    entry_points = sorted(md.entry_points(group=ENTRY_POINT_GROUP), key=lambda ep: (ep.name, ep.value))
    for ep in entry_points:
        yield f"entry point {ep.name} = {ep.value}"
        yield from _file_stamps(_module_files(ep.value.split(":")[0].split(".")[0]))
    if os.environ.get(PLUGINS_DIR_ENV):
        plugins_dirs = [*plugins_dirs, Path(os.environ[PLUGINS_DIR_ENV])]
    for folder in plugins_dirs:
        yield f"folder {Path(folder).resolve()}"
        yield from _file_stamps(sorted(Path(folder).glob("*.py")) if Path(folder).is_dir() else [])


def _module_files(top: str) -> list[Path]:
    """The ``.py`` files of top-level module or package ``top`` (none where it cannot be found)."""
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return []
    if spec is None:
        return []
    if spec.submodule_search_locations:
        return sorted(p for loc in spec.submodule_search_locations for p in Path(loc).rglob("*.py"))
    return [Path(spec.origin)] if spec.origin and spec.origin not in ("built-in", "frozen") else []


def _file_stamps(paths: Iterable[Path]) -> Iterator[str]:
    for path in paths:
        try:
            stat = path.stat()
        except OSError:
            yield f"file {path} missing"
            continue
        yield f"file {path} {stat.st_size} {stat.st_mtime_ns}"


def cached_rows(key: str) -> list[dict[str, Any]] | None:
    """The rows stored under fingerprint ``key``, or None (no cache, another fingerprint, an unreadable file)."""
    try:
        stored = json.loads(cache_file().read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(stored, dict) or stored.get("fingerprint") != key or not isinstance(stored.get("rows"), list):
        return None
    return stored["rows"]


def store_rows(key: str, rows: list[dict[str, Any]]) -> None:
    """Keep ``rows`` under fingerprint ``key`` (written to a temporary file, then renamed into place)."""
    path = cache_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_name(f"{path.name}.{os.getpid()}.tmp")
        partial.write_text(json.dumps({"fingerprint": key, "rows": rows}))
        partial.replace(path)
    except OSError:
        return


def json_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """``rows`` as they read back from JSON (paths and other objects as strings, tuples as lists), so that a
    listing prints the same from the plugins and from the cache."""
    return json.loads(json.dumps(rows, default=str))
