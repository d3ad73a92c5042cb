"""The ``gftd`` command line (typer). Errors become one line and exit code 2.

Sub-commands live in the modules beside this one and reach plugins through
:func:`gftd_core.cli.state.registries`, which reads the global ``--plugins-dir`` option from the
typer context.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table
from typer.core import TyperCommand, TyperGroup

from gftd_core import __version__
from gftd_core.cli.state import CliState
from gftd_core.host import listing
from gftd_core.host.errors import GftdError, GftdWarning
from gftd_core.host.registry import Component, format_validation_error
from gftd_core.host.runtime import check_compile_env, collector_paused, freeze_imports

LAZY_COMMANDS: dict[str, tuple[str, str, str]] = {
    "data": (
        "gftd_core.cli.data",
        "data_app",
        "Inspect, verify and fetch the ETH/UCY data (Social-GAN leave-one-out split).",
    ),
    "scene": (
        "gftd_core.cli.scene",
        "scene_app",
        "Write a JSON scene to stdout: the bundled demo, or one from Social-GAN text.",
    ),
    "eval": (
        "gftd_core.cli.eval",
        "eval_command",
        "Evaluate a predictor with minJADE/minJFDE (K samples), minADE/minFDE and collision rate.",
    ),
    "train": ("gftd_core.cli.train", "train_command", "Train the full-trajectory diffusion model."),
    "bench": (
        "gftd_core.cli.bench",
        "bench_app",
        "Run the paper's tables over a sampling policy and write the result records the report reads.",
    ),
    "sample": (
        "gftd_core.cli.sample",
        "sample_command",
        "Sample K joint futures of a scene under the chosen guidance.",
    ),
}
"""Sub-commands imported only when run (name -> module, attribute, the line ``gftd --help`` shows)."""


class LazyGroup(TyperGroup):
    """The ``gftd`` group with its sub-commands imported on first use.

    ``gftd eval`` imports :mod:`gftd_core.cli.eval` (and torch) when it runs; ``gftd --help`` lists
    every command from :data:`LAZY_COMMANDS` without importing any of them, and ``gftd plugins``
    imports none of them (nor, while its stored listing holds, any plugin or torch). A command's own
    ``--help`` imports its module, as running it does.
    """

    _listing = False

    def list_commands(self, ctx: Any) -> list[str]:
        return [*super().list_commands(ctx), *(n for n in LAZY_COMMANDS if n not in self.commands)]

    def get_command(self, ctx: Any, cmd_name: str) -> Any:
        if cmd_name in self.commands or cmd_name not in LAZY_COMMANDS:
            return super().get_command(ctx, cmd_name)
        module, attribute, short = LAZY_COMMANDS[cmd_name]
        if self._listing:  # the group's help: the short line, no import
            return TyperCommand(name=cmd_name, help=short, callback=lambda: None)
        with collector_paused():  # a cached import is not slowed; gftd's own process freezes once
            target = getattr(importlib.import_module(module), attribute)
        self.commands[cmd_name] = load_command(cmd_name, target)
        return self.commands[cmd_name]

    def format_help(self, ctx: Any, formatter: Any) -> None:
        self._listing = True
        try:
            super().format_help(ctx, formatter)
        finally:
            self._listing = False


def load_command(name: str, target: Any) -> Any:
    """The click command of a sub-command: a ``typer.Typer`` group, or a command function."""
    if not isinstance(target, typer.Typer):
        single = typer.Typer(pretty_exceptions_enable=False, add_completion=False)
        single.command(name)(target)
        target = single
    command = typer.main.get_command(target)
    command.name = name
    return command


app = typer.Typer(
    name="gftd",
    help="Guided full-trajectory diffusion: joint pedestrian trajectory prediction.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    cls=LazyGroup,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"gftd {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    ctx: typer.Context,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    plugins_dir: Annotated[
        list[Path] | None,
        typer.Option("--plugins-dir", help="Also load every *.py file in this folder as a plugin."),
    ] = None,
) -> None:
    check_compile_env()
    ctx.obj = CliState(list(plugins_dir or []))


def _component_row(comp: Component) -> dict:
    return {
        "kind": comp.kind,
        "name": comp.name,
        "description": comp.description,
        "plugin": comp.provider.plugin,
        "distribution": comp.provider.distribution,
        "version": comp.provider.version,
        "parameters": comp.parameter_table(),
    }


@app.command("plugins")
def plugins_command(
    ctx: typer.Context,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
    refresh: Annotated[
        bool, typer.Option("--refresh", help="Load every plugin again instead of reading the stored listing.")
    ] = False,
) -> None:
    """List every component by kind with its provider, version and parameters.

    The listing is stored in gftd's cache folder and read back while nothing it depends on has changed
    (gftd_core.host.listing), so a repeated call imports no plugin."""
    state = ctx.find_object(CliState) or CliState()
    key = listing.fingerprint(state.plugins_dirs)
    rows = None if refresh else listing.cached_rows(key)
    if rows is None:
        with contextlib.redirect_stdout(sys.stderr):  # a plugin's print() must not corrupt --json
            regs = state.registries()
        rows = listing.json_rows([_component_row(c) for kind in regs.by_kind.values() for c in kind])
        listing.store_rows(key, rows)
    if as_json:
        typer.echo(json.dumps(rows, indent=2))
        return
    table = Table("kind", "name", "provider", "version", "parameters (defaults)", "description")
    for r in rows:
        params = ", ".join(f"{k}={v!r}" for k, v in r["parameters"].items())
        table.add_row(r["kind"], r["name"], r["distribution"], r["version"], params, r["description"])
    Console(width=200).print(table)


# typer's usage errors: click's classes in older typer, a vendored copy in newer; found by name.
_USAGE_MRO = {cls.__name__: cls for cls in typer.BadParameter.__mro__}
ClickException, UsageError = _USAGE_MRO["ClickException"], _USAGE_MRO["UsageError"]


def _command_name(ctx: typer.Context | None) -> str:
    """``gftd sample`` for a usage error's context, whatever the program was called."""
    names = []
    while ctx is not None and ctx.parent is not None:
        names.append(ctx.info_name or "")
        ctx = ctx.parent
    return " ".join(["gftd", *reversed(names)])


def _usage_line(exc: Exception) -> str:
    """A typer usage error (bad option value, unknown option or command) as one line."""
    message = " ".join(exc.format_message().split())
    if isinstance(exc, UsageError):
        name = _command_name(exc.ctx)
        return f"{name}: {message} (see '{name} --help')"
    return message


def _one_line_warnings(show: Callable[..., None]) -> Callable[..., None]:
    """``warnings.showwarning`` printing a :class:`GftdWarning` as one ``warning: ...`` line on stderr and
    handing any other warning to ``show``."""

    def show_warning(message: Any, category: type[Warning], *rest: Any, **kw: Any) -> None:
        if issubclass(category, GftdWarning):
            typer.echo(f"warning: {message}", err=True)
        else:
            show(message, category, *rest, **kw)

    return show_warning


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the app, turning user errors (usage errors too) into one line and
    :class:`GftdWarning` into one ``warning:`` line each. Without ``argv`` (the ``gftd`` script,
    ``python -m``) the process is gftd's own: its imports are frozen once loaded (``freeze_imports``)."""
    if argv is None:
        freeze_imports()
    with warnings.catch_warnings():
        warnings.simplefilter("always", GftdWarning)
        warnings.showwarning = _one_line_warnings(warnings.showwarning)
        _run(argv)


def _run(argv: list[str] | None) -> None:
    try:
        code = app(args=argv, standalone_mode=False)
    except ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":  # `gftd`, `gftd data`: the help, as before
            app(args=argv, standalone_mode=True)
        typer.echo(f"error: {_usage_line(exc)}", err=True)
        sys.exit(exc.exit_code)
    except typer.Abort:
        typer.echo("error: aborted", err=True)
        sys.exit(1)
    except GftdError as exc:
        typer.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except ValidationError as exc:
        typer.echo(f"error: {format_validation_error(exc)}", err=True)
        sys.exit(2)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
