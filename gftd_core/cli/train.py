"""``gftd train``: train one model, with a progress bar, a log file and resume."""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
from pathlib import Path
from typing import Annotated, Any

import torch
import typer
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from gftd_core.cli.data import FpsOption, ScaleOption
from gftd_core.cli.sample import DeviceOption, ThreadsOption
from gftd_core.cli.state import registries
from gftd_core.data.root import resolve_data_root
from gftd_core.host.errors import ParameterError
from gftd_core.host.runtime import resolve_device, set_threads
from gftd_core.train.config import TrainConfig, load_config
from gftd_core.train.lock import run_lock
from gftd_core.train.resume import check_before_resume
from gftd_core.train.trainer import Trainer, setup_distributed

RUN_FILES = ("last", "best", "train.log")
"""What a run leaves in its folder."""

COMPILE_NOTE = (
    "compile=true: the first batch of each new batch shape traces and compiles the loss, "
    "a minute or two in all at the start of the run (less from inductor's cache)"
)
"""What ``gftd train --compile`` says before its first, slow, batches."""


def _logger(out: Path) -> logging.Logger:
    out.mkdir(parents=True, exist_ok=True)
    log = logging.getLogger("gftd.train")
    log.setLevel(logging.INFO)
    handler = logging.FileHandler(out / "train.log")
    handler.setFormatter(logging.Formatter("%(asctime)s %(message)s"))
    log.addHandler(handler)
    return log


def train_command(
    ctx: typer.Context,
    split: Annotated[str | None, typer.Option(help="Held-out scene: eth, hotel, univ, zara1, zara2.")] = None,
    config: Annotated[Path | None, typer.Option(help="TOML or YAML configuration file.")] = None,
    out: Annotated[Path, typer.Option(help="Run folder: last/, best/, train.log.")] = Path("runs/train"),
    epochs: Annotated[int | None, typer.Option(help="Override the number of epochs.")] = None,
    data_root: Annotated[str | None, typer.Option(help="ETH/UCY root (else GFTD_DATA_ROOT).")] = None,
    data: Annotated[
        Path | None, typer.Option("--data", help="your own data: a folder with train/ and val/ (.txt / .ndjson)")
    ] = None,
    fps: FpsOption = None,
    scale: ScaleOption = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override any setting: key=value.")] = None,
    resume: Annotated[bool, typer.Option(help="Continue from out/last if it exists.")] = False,
    overwrite: Annotated[bool, typer.Option(help="Replace a finished or interrupted run in --out.")] = False,
    progress: Annotated[bool, typer.Option(help="Show a progress bar.")] = True,
    device: DeviceOption = "cpu",
    threads: ThreadsOption = None,
    compile_: Annotated[
        bool | None,
        typer.Option(
            "--compile/--no-compile",
            help="Train through torch.compile: faster steps after a warm-up at the start (else the config's).",
        ),
    ] = None,
) -> None:
    """Train the full-trajectory diffusion model on one leave-one-out split, or on --data DIR/train."""
    resolve_device(device)  # a device this machine lacks: one line, before the run folder is looked at
    check_run_folder(out, resume, overwrite)
    fields = {"data_root": data_root, "compile": compile_, **data_fields(data, fps, scale, split, data_root)}
    cfg = with_data_root(load_config(config, set_ or [], split=split, epochs=epochs, **fields), data_root)
    if resume:
        check_before_resume(out, cfg)
    lead = int(os.environ.get("RANK", "0")) == 0
    with run_lock(out) if lead else contextlib.nullcontext():
        if overwrite and lead:
            clear_run(out)
        try:
            _train(ctx, cfg, out, resume, progress, device, threads)
        except KeyboardInterrupt:
            typer.echo(f"error: interrupted; continue with --resume --out {out}", err=True)
            raise typer.Exit(130) from None


def data_fields(
    data: Path | None, fps: float | None, scale: float | None, split: str | None, data_root: str | None
) -> dict[str, Any]:
    """The configuration fields of ``--data DIR`` (the ``folder`` dataset); checks the options fit."""
    if data is None:
        if fps is not None or scale is not None:
            raise ParameterError("--fps and --scale apply to --data (ETH/UCY is 2.5 fps, in metres)")
        return {}
    if split is not None or data_root is not None:
        raise ParameterError("--data DIR trains on DIR/train and DIR/val: drop --split and --data-root")
    params = {key: value for key, value in (("fps", fps), ("scale", scale)) if value is not None}
    return {"dataset": "folder", "data_root": str(data), "dataset_params": params}


def with_data_root(cfg: TrainConfig, option: str | None) -> TrainConfig:
    """``cfg`` with the ETH/UCY root it reads checked and recorded (from ``GFTD_DATA_ROOT`` or the default
    location when neither ``--data-root`` (``option``) nor the configuration gave one), so that the saved
    run names its data and a bad root is named with where it came from."""
    if cfg.dataset != "eth_ucy":
        return cfg
    origin = "--data-root" if option else "data_root in the configuration (--config or --set)"
    root = resolve_data_root(cfg.data_root or None, origin)
    return cfg if cfg.data_root else cfg.model_copy(update={"data_root": str(root.resolve())})


def check_run_folder(out: Path, resume: bool, overwrite: bool) -> None:
    """Refuse an ``--out`` that is a file, or holds a run unless ``--resume`` or ``--overwrite`` says what to do."""
    if resume and overwrite:
        raise ParameterError("--resume and --overwrite: choose one")
    if out.exists() and not out.is_dir():
        raise ParameterError(f"--out {out} is a file; a run folder is needed")
    if not resume and not overwrite and any((out / name).exists() for name in RUN_FILES):
        raise ParameterError(f"--out {out} holds a run; continue it with --resume or replace it with --overwrite")


def clear_run(out: Path) -> None:
    """Remove a previous run's checkpoints and log from ``out``."""
    for name in RUN_FILES:
        path = out / name
        if path.is_dir():
            shutil.rmtree(path)
        elif path.exists():
            path.unlink()


def _note_extension(trainer: Trainer, log: logging.Logger) -> None:
    """Say (stderr and the log) when a resumed run trains past its learning-rate decay."""
    planned, epochs = trainer.lr_epochs, trainer.config.epochs
    if planned < epochs and trainer.rank == 0:
        note = (
            f"the run's learning-rate decay spans {planned} epochs; epochs {planned + 1} to {epochs} "
            "train at its final rate"
        )
        log.info(note)
        typer.echo(f"note: {note}", err=True)


def _train(
    ctx: typer.Context,
    cfg: TrainConfig,
    out: Path,
    resume: bool,
    progress: bool,
    device: str = "cpu",
    threads: int | None = None,
) -> None:
    """The training loop with its log and progress bar, on ``device`` with ``threads`` (else the
    configuration's ``threads``, else the default) CPU threads."""
    where = resolve_device(device)  # under torchrun a bare cuda is cuda:LOCAL_RANK
    distributed = setup_distributed(where)
    set_threads(threads or cfg.threads)
    regs = registries(ctx)
    source = regs.dataset.create(cfg.dataset, root=cfg.data_root, split=cfg.split, **cfg.dataset_params)
    trainer = Trainer(cfg, source.windows("train"), source.windows("val"), regs, out, device=where)
    log = _logger(out) if trainer.rank == 0 else logging.getLogger("gftd.train.worker")
    if resume and trainer.resume():
        log.info("resumed at epoch %d", trainer.state.epoch)
        _note_extension(trainer, log)
    log.info("config %s", cfg.model_dump_json())
    if cfg.compile and trainer.rank == 0:
        typer.echo(f"note: {COMPILE_NOTE}", err=True)
    show = progress and trainer.rank == 0
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("loss {task.fields[loss]:.4f}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        disable=not show,
    ) as bar:
        per_epoch = len(trainer.batches(0))
        task = bar.add_task(f"train {cfg.split}", total=per_epoch * (cfg.epochs - trainer.state.epoch), loss=0.0)

        def on_epoch(record: dict[str, float]) -> None:
            log.info(" ".join(f"{k}={v:.5g}" for k, v in record.items()))

        trainer.fit(lambda v: bar.update(task, advance=1, loss=v), on_epoch)
    if trainer.rank == 0:
        typer.echo(f"best val loss {trainer.state.best_val:.5f}; checkpoints in {out}/best and {out}/last")
    if distributed:
        torch.distributed.destroy_process_group()
