"""``gftd data ...`` and ``gftd eval``: data statistics, verification, download, evaluation (paper §V-A).

Mounted by :mod:`gftd_core.cli.app` as ``app.add_typer(data_app, name="data")`` and
``app.command("eval")(eval_command)``. Errors are :class:`~gftd_core.host.errors.GftdError`
subclasses; the main CLI prints them as ``error: ...`` one-liners.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer

from gftd_core.data.fetch import fetch, verify
from gftd_core.data.root import ENV_VAR, PARTS, SPLITS, default_data_root, resolve_data_root
from gftd_core.data.windows import load_part
from gftd_core.host.errors import ParameterError

data_app = typer.Typer(
    help="Inspect, verify and fetch the ETH/UCY data (Social-GAN leave-one-out split).",
    no_args_is_help=True,
)

"""Predictors ``gftd eval --method`` knows; the core adds its diffusion methods here."""

DataRootOption = Annotated[
    Path | None,
    typer.Option("--data-root", help=f"ETH/UCY data root (default: ${ENV_VAR}, else {default_data_root()})"),
]


@data_app.command("stats")
def stats_command(
    split: Annotated[str, typer.Option("--split", help=f"held-out scene: {', '.join(SPLITS)} or 'all'")],
    data_root: DataRootOption = None,
) -> None:
    """Windows per part, mean and max agents per window."""
    if split != "all" and split not in SPLITS:
        raise ParameterError(f"--split '{split}': expected one of {', '.join(SPLITS)} or all")
    root = resolve_data_root(data_root)
    splits = SPLITS if split == "all" else (split,)
    typer.echo(f"{'split':<6} {'part':<5} {'windows':>7} {'mean agents':>11} {'max agents':>10}")
    for name in splits:
        for part in PARTS:
            counts = np.array([w.n_agents for w in load_part(root, name, part)])
            mean = counts.mean() if counts.size else 0.0
            top = counts.max() if counts.size else 0
            typer.echo(f"{name:<6} {part:<5} {counts.size:>7d} {mean:>11.2f} {top:>10d}")


@data_app.command("verify")
def verify_command(
    data_root: DataRootOption = None,
    sums: Annotated[Path | None, typer.Option("--sums", help="checksum list (default: ROOT/SHA256SUMS)")] = None,
) -> None:
    """Check the data files against SHA256SUMS."""
    root = resolve_data_root(data_root)
    typer.echo(verify(root, sums).summary())


@data_app.command("fetch")
def fetch_command(
    sha256: Annotated[str, typer.Option("--sha256", help="expected SHA-256 of the archive (hex)")],
    url: Annotated[str | None, typer.Option("--url", help="archive URL (tar or zip)")] = None,
    archive: Annotated[Path | None, typer.Option("--archive", help="local archive instead of --url")] = None,
    dest: Annotated[Path | None, typer.Option("--dest", help="where to unpack (default: the data root)")] = None,
) -> None:
    """Download (or take) an archive, check its hash, unpack safely, verify SHA256SUMS."""
    if archive is None and url is None:
        raise ParameterError("data fetch needs --url URL or --archive PATH")
    if dest is None:
        dest = Path(os.environ[ENV_VAR]) if os.environ.get(ENV_VAR) else default_data_root()
    root = fetch(str(archive) if archive is not None else str(url), sha256, dest)
    typer.echo(f"data ready in {root}")


LABELS = {
    "min_jade": "minJADE",
    "min_jfde": "minJFDE",
    "min_ade": "minADE",
    "min_fde": "minFDE",
    "col_mean": "collision (mean over K)",
    "col_max": "collision (max over K)",
}


def print_metrics(metrics: dict[str, float], info: dict[str, Any], as_json: bool) -> None:
    """An evaluation's metrics as a table (or one JSON object with ``info``), as ``gftd eval`` prints them."""
    if as_json:
        typer.echo(json.dumps({**info, **metrics}, sort_keys=True))
        return
    corruption = ", ".join(info["corruption"]) or "none"
    typer.echo(
        f"{info['method']} on {info['split']}/{info['part']}: {int(metrics['windows'])} windows, "
        f"{int(metrics['agents'])} agents, corruption: {corruption}"
    )
    for key, label in LABELS.items():
        typer.echo(f"  {label:<24} {metrics[key]:.4f}")
