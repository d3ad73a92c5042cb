"""Plugin discovery: entry points of the ``gftd`` group, local plugin files.

Built-in components are ordinary plugins found through the same entry-point
group as third-party ones, so this module never imports them by name.

Environment:

- ``GFTD_BLOCK_PLUGINS``: comma-separated plugin (entry-point) names to skip.
- ``GFTD_PLUGINS_DIR``: a folder whose ``*.py`` files are loaded as plugins.
"""

from __future__ import annotations

import importlib.metadata as md
import importlib.util
import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType

import pluggy

from gftd_core.host import hookspecs
from gftd_core.host.errors import GftdError, PluginError
from gftd_core.host.guard import PluginTimeout, plugin_timeout, time_limit
from gftd_core.host.registry import Provider, Registrar, Registry

ENTRY_POINT_GROUP = "gftd"
BLOCK_ENV = "GFTD_BLOCK_PLUGINS"
PLUGINS_DIR_ENV = "GFTD_PLUGINS_DIR"


@dataclass
class Registries:
    """One :class:`Registry` per component kind, plus the plugins they came from."""

    by_kind: dict[str, Registry]
    providers: dict[str, Provider] = field(default_factory=dict)

    def __getitem__(self, kind: str) -> Registry:
        return self.by_kind[kind]

    @property
    def guidance(self) -> Registry:
        return self.by_kind["guidance"]

    @property
    def conditioner(self) -> Registry:
        return self.by_kind["conditioner"]

    @property
    def noise_model(self) -> Registry:
        return self.by_kind["noise_model"]

    @property
    def denoiser(self) -> Registry:
        return self.by_kind["denoiser"]

    @property
    def dataset(self) -> Registry:
        return self.by_kind["dataset"]

    @property
    def corruption(self) -> Registry:
        return self.by_kind["corruption"]

    @property
    def selector(self) -> Registry:
        return self.by_kind["selector"]


def blocked_from_env() -> set[str]:
    """Plugin names listed in ``GFTD_BLOCK_PLUGINS``."""
    raw = os.environ.get(BLOCK_ENV, "")
    return {name.strip() for name in raw.split(",") if name.strip()}


def new_plugin_manager() -> pluggy.PluginManager:
    """A fresh plugin manager with the gftd hook specifications (no plugins)."""
    pm = pluggy.PluginManager(hookspecs.PROJECT)
    pm.add_hookspecs(hookspecs)
    return pm


def _load_entry_points(
    pm: pluggy.PluginManager, blocked: set[str], providers: dict[str, Provider], seen: set[str]
) -> None:
    for ep in md.entry_points(group=ENTRY_POINT_GROUP):
        seen.add(ep.name)
        if ep.name in blocked or pm.has_plugin(ep.name):
            continue
        dist = ep.dist
        dist_name = dist.metadata["Name"] if dist is not None else "unknown"
        version = dist.version if dist is not None else "unknown"
        try:
            with time_limit(f"plugin '{ep.name}' from {dist_name} {version}: its import", _skip_hint(ep.name)):
                module = ep.load()
        except PluginTimeout:
            raise
        except (Exception, SystemExit) as exc:  # any import-time failure of third-party code
            raise PluginError(
                f"plugin '{ep.name}' from {dist_name} {version} failed to import "
                f"({type(exc).__name__}: {exc}){_skip_hint(ep.name)}"
            ) from None
        _register(pm, module, ep.name, providers, Provider(ep.name, dist_name, version))


def _skip_hint(name: str) -> str:
    return f"; set {BLOCK_ENV}={name} to skip it"


def _register(
    pm: pluggy.PluginManager,
    module: object,
    name: str,
    providers: dict[str, Provider],
    provider: Provider,
) -> None:
    if pm.has_plugin(name):
        raise PluginError(
            f"plugin '{name}' ({provider.distribution}) clashes with an already loaded plugin of that name"
        )
    try:
        pm.register(module, name=name)
    except ValueError as exc:
        raise PluginError(f"plugin '{name}' could not be registered: {str(exc).splitlines()[0][:200]}") from None
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"plugin '{name}' is invalid: {exc}") from None
    providers[name] = provider


def load_plugin_file(path: Path) -> ModuleType:
    """Import one local ``.py`` plugin file as a module (``--plugins-dir``)."""
    spec = importlib.util.spec_from_file_location(f"gftd_local_{path.stem}", path)
    if spec is None or spec.loader is None:
        raise PluginError(f"plugin file {path} cannot be imported")
    module = importlib.util.module_from_spec(spec)
    try:
        with time_limit(f"plugin file {path}: its import"):
            spec.loader.exec_module(module)
    except PluginTimeout:
        raise
    except (Exception, SystemExit) as exc:  # a user's local file
        raise PluginError(f"plugin file {path} failed to import ({type(exc).__name__}: {exc})") from None
    return module


def _load_dirs(
    pm: pluggy.PluginManager,
    dirs: Iterable[Path],
    blocked: set[str],
    providers: dict[str, Provider],
    seen: set[str],
) -> None:
    for folder in dirs:
        if not folder.is_dir():
            what = "is not a folder" if folder.exists() else "does not exist"
            raise PluginError(f"plugins folder {folder} {what}")
        for path in sorted(folder.glob("*.py")):
            seen.add(path.stem)
            if path.stem in blocked or path.stem.startswith("_"):
                continue
            module = load_plugin_file(path)
            if not any(hasattr(value, f"{hookspecs.PROJECT}_impl") for value in vars(module).values()):
                warnings.warn(f"plugin file {path} defines no @hookimpl function: nothing registered", stacklevel=2)
            _register(pm, module, path.stem, providers, Provider(path.stem, str(path), "local"))


def get_plugin_manager(
    plugins_dirs: Iterable[Path] = (),
    blocked: set[str] | None = None,
    extra_plugins: Iterable[tuple[str, object]] = (),
) -> tuple[pluggy.PluginManager, dict[str, Provider]]:
    """Build a plugin manager with every installed and local plugin loaded.

    ``blocked`` defaults to ``GFTD_BLOCK_PLUGINS``; ``plugins_dirs`` adds to
    ``GFTD_PLUGINS_DIR``; ``extra_plugins`` registers in-process objects
    (tests, notebooks). Misspelt hook implementations raise :class:`PluginError`.
    """
    plugin_timeout()  # a bad GFTD_PLUGIN_TIMEOUT is named before any plugin is imported under it
    from_env = blocked is None
    blocked = blocked_from_env() if blocked is None else blocked
    pm = new_plugin_manager()
    providers: dict[str, Provider] = {}
    seen: set[str] = set()
    _load_entry_points(pm, blocked, providers, seen)
    dirs = list(plugins_dirs)
    if os.environ.get(PLUGINS_DIR_ENV):
        dirs.append(Path(os.environ[PLUGINS_DIR_ENV]))
    _load_dirs(pm, dirs, blocked, providers, seen)
    for name, obj in extra_plugins:
        seen.add(name)
        if name not in blocked:
            _register(pm, obj, name, providers, Provider(name, "in-process", "local"))
    unknown = sorted(blocked - seen) if from_env else []
    if unknown:
        names = ", ".join(sorted(seen))
        raise PluginError(f"{BLOCK_ENV} names no plugin called {', '.join(unknown)}; plugins: {names}")
    try:
        pm.check_pending()
    except pluggy.PluginValidationError as exc:
        raise PluginError(f"{exc}; valid hooks: {', '.join(hookspecs.KINDS.values())}") from None
    return pm, providers


def collect(pm: pluggy.PluginManager, providers: dict[str, Provider]) -> Registries:
    """Call every plugin's hooks with a per-plugin ``register`` callback."""
    registries = Registries({kind: Registry(kind) for kind in hookspecs.KINDS}, providers)
    for kind, hook_name in hookspecs.KINDS.items():
        hook = getattr(pm.hook, hook_name)
        for impl in reversed(hook.get_hookimpls()):
            provider = providers.get(impl.plugin_name, Provider(impl.plugin_name, "unknown", "unknown"))
            register = Registrar(registries[kind], provider)
            try:
                with time_limit(f"plugin '{impl.plugin_name}' in {hook_name}", _skip_hint(impl.plugin_name)):
                    impl.function(register=register)
            except GftdError:
                raise
            except (Exception, SystemExit) as exc:  # any failure inside a plugin's hook, sys.exit() too
                raise PluginError(
                    f"plugin '{impl.plugin_name}' raised in {hook_name} "
                    f"({type(exc).__name__}: {exc}){_skip_hint(impl.plugin_name)}"
                ) from None
    return registries


def load_registries(
    plugins_dirs: Iterable[Path] = (),
    blocked: set[str] | None = None,
    extra_plugins: Iterable[tuple[str, object]] = (),
) -> Registries:
    """Discover all plugins and return the filled registries (no global state)."""
    if isinstance(plugins_dirs, (str, bytes)) or not isinstance(plugins_dirs, Iterable):
        raise PluginError(f"plugins_dirs: expected a list of folders, got {plugins_dirs!r:.60}")
    pm, providers = get_plugin_manager(plugins_dirs, blocked, extra_plugins)
    return collect(pm, providers)
