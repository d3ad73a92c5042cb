"""What the ``gftd`` callback hands every command on the typer context: the plugin folders and the
registries built from them (once per process)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import typer

from gftd_core.host.loading import Registries, load_registries
from gftd_core.host.runtime import collector_paused


@dataclass
class CliState:
    """The global options of ``gftd`` that commands read (``--plugins-dir``)."""

    plugins_dirs: list[Path] = field(default_factory=list)
    _registries: Registries | None = None

    def registries(self) -> Registries:
        """All installed plugins plus those in the ``--plugins-dir`` folders."""
        if self._registries is None:
            with collector_paused():  # the plugins' modules, torch too where nothing imported it yet
                self._registries = load_registries(plugins_dirs=self.plugins_dirs)
        return self._registries


def registries(ctx: typer.Context) -> Registries:
    """The registries of this invocation (a command run outside ``gftd``'s callback gets the installed ones)."""
    state = ctx.find_object(CliState)
    return (state or CliState()).registries()
