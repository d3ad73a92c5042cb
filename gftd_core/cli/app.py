"""The ``gftd`` command line (typer). Errors become one line and exit code 2.

Sub-commands live in the modules beside this one and reach plugins through
:func:`gftd_core.cli.state.registries`, which reads the global ``--plugins-dir`` option from the
typer context.
"""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Annotated

import typer
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

from gftd_core import __version__
from gftd_core.cli.state import CliState, registries
from gftd_core.host.errors import GftdError
from gftd_core.host.registry import Component, format_validation_error
from gftd_core.model.edge_kernels import check_compile_env

app = typer.Typer(
    name="gftd",
    help="Guided full-trajectory diffusion: joint pedestrian trajectory prediction.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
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
) -> None:
    """List every component by kind with its provider, version and parameters."""
    with contextlib.redirect_stdout(sys.stderr):  # a plugin's print() must not corrupt --json
        regs = registries(ctx)
    rows = [_component_row(c) for kind in regs.by_kind.values() for c in kind]
    if as_json:
        typer.echo(json.dumps(rows, indent=2, default=str))
        return
    table = Table("kind", "name", "provider", "version", "parameters (defaults)", "description")
    for r in rows:
        params = ", ".join(f"{k}={v!r}" for k, v in r["parameters"].items())
        table.add_row(r["kind"], r["name"], r["distribution"], r["version"], params, r["description"])
    Console(width=200).print(table)


def _mount_subcommands() -> None:
    from gftd_core.cli.data import data_app
    from gftd_core.cli.eval import eval_command
    from gftd_core.cli.sample import sample_command
    from gftd_core.cli.scene import scene_app
    from gftd_core.cli.train import train_command

    app.add_typer(data_app, name="data")
    app.add_typer(scene_app, name="scene")
    app.command("eval")(eval_command)
    app.command("train")(train_command)
    app.command("sample")(sample_command)


_mount_subcommands()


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


def main(argv: list[str] | None = None) -> None:
    """Console entry point: run the app, turning user errors (usage errors too) into one line."""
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
