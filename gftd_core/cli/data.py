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
from gftd_core.data.folder import load_folder, window_stats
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


FpsOption = Annotated[
    float | None,
    typer.Option("--fps", help="frame ids per second of --data files (default: ETH/UCY's, a step of 10 = 2.5 fps)"),
]
ScaleOption = Annotated[
    float | None, typer.Option("--scale", help="metres per coordinate unit of --data files (default 1)")
]


@data_app.command("stats")
def stats_command(
    folder: Annotated[
        Path | None, typer.Argument(help="a folder (or file) of your own .txt / .ndjson tracks", show_default=False)
    ] = None,
    split: Annotated[str | None, typer.Option("--split", help=f"held-out scene: {', '.join(SPLITS)} or 'all'")] = None,
    data_root: DataRootOption = None,
    fps: FpsOption = None,
    scale: ScaleOption = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the rows as JSON (FOLDER only)")] = False,
) -> None:
    """Windows per part, mean and max agents per window; with FOLDER, per-file rows of your own data."""
    if folder is not None:
        if split is not None:
            raise ParameterError("gftd data stats: give FOLDER or --split, not both")
        folder_stats(folder, fps, scale, as_json)
        return
    if split is None:
        raise ParameterError("gftd data stats: give a folder (gftd data stats DIR) or --split NAME")
    if fps is not None or scale is not None:
        raise ParameterError("--fps and --scale apply to a FOLDER of your own data (ETH/UCY is 2.5 fps, metres)")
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


def folder_stats(folder: Path, fps: float | None, scale: float | None, as_json: bool) -> None:
    """Per-file rows of a folder of track files (:mod:`gftd_core.data.folder`), then the total."""
    data = load_folder(folder, fps=fps, scale=scale)
    rows = []
    for item in data.files:
        stats = window_stats(item.windows)
        rows.append(
            {"file": item.name, "format": item.format, "pedestrians": item.pedestrians, "frame_step": item.rate.step,
             "fps": item.rate.fps, "fps_from": item.rate.source, "resampled": item.rate.resampled, **stats}
        )  # fmt: skip
    total = {"file": "all", "pedestrians": sum(f.pedestrians for f in data.files), **window_stats(data.windows)}
    if as_json:
        typer.echo(json.dumps({"folder": str(folder), "files": rows, "total": total}, sort_keys=True))
        return
    for note in data.notes:
        typer.echo(f"note: {note}", err=True)
    width = max(12, *(len(r["file"]) for r in rows))
    head = f"{'file':<{width}} {'windows':>7} {'peds':>5} {'agents/win':>10} {'step':>5} {'fps':>5} "
    typer.echo(head + f"{'extent m':>8} {'standing':>8}")
    for r in [*rows, total]:
        step, rate = (f"{r['frame_step']:>5d}", f"{r['fps']:>5.3g}") if "fps" in r else (f"{'':>5}", f"{'':>5}")
        typer.echo(
            f"{r['file']:<{width}} {int(r['windows']):>7d} {r['pedestrians']:>5d} {r['mean_agents']:>10.2f} "
            f"{step} {rate} {r['extent_median']:>8.1f} {r['standing']:>8.1%}"
        )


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
    "min_col_pred": "collision (best sample)",
}


def print_metrics(
    metrics: dict[str, float],
    info: dict[str, Any],
    as_json: bool,
    files: dict[str, dict[str, float]] | None = None,
) -> None:
    """An evaluation's metrics as a table (or one JSON object with ``info``), as ``gftd eval`` prints them.

    ``files`` (per-file metrics) adds a row a file under the totals, and a ``files`` key to the JSON.
    """
    if as_json:
        typer.echo(json.dumps({**info, **metrics, **({"files": files} if files is not None else {})}, sort_keys=True))
        return
    corruption = ", ".join(info["corruption"]) or "none"
    where = info["data"] if "data" in info else f"{info['split']}/{info['part']}"
    typer.echo(
        f"{info['method']} on {where}: {int(metrics['windows'])} windows, "
        f"{int(metrics['agents'])} agents, corruption: {corruption}"
    )
    for key, label in LABELS.items():
        typer.echo(f"  {label:<24} {metrics[key]:.4f}")
    if files:
        width = max(12, *(len(name) for name in files))
        columns = {"min_jade": "minJADE", "min_jfde": "minJFDE", "min_ade": "minADE", "min_fde": "minFDE"}
        columns["col_mean"] = "coll."
        typer.echo(f"  {'file':<{width}} {'windows':>7} {'agents':>6} " + " ".join(f"{h:>8}" for h in columns.values()))
        for name, row in files.items():
            values = " ".join(f"{row[c]:>8.4f}" for c in columns)
            typer.echo(f"  {name:<{width}} {int(row['windows']):>7d} {int(row['agents']):>6d} {values}")
