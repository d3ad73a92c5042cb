"""``gftd eval``: score a predictor on a split with the joint metrics (paper §V-A, docs: BENCHMARKS.md).

Under ``torchrun --nproc-per-node N`` the batches are sharded across the
processes and the per-window values gathered: the printed metrics equal a
single process's with the same seed.

``--data DIR`` scores a folder of the user's own recordings instead of a split
(:mod:`gftd_core.data.folder`): every file, a row per file, ``--limit`` drawn evenly across files
under ``--seed``. With ``--split``, ``--limit N`` stays the first N windows in file then frame
order: ``benchmarks/behaviour.py`` and ``benchmarks/headline_check.py`` compare against that.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import torch.distributed as dist
import typer

from gftd_core.cli.data import DataRootOption, FpsOption, ScaleOption, print_metrics
from gftd_core.cli.sample import (
    AgentFrameOption,
    CompileOption,
    DeviceOption,
    FastJacobianOption,
    JacobianOption,
    PolicyOption,
    SelectOption,
    SetOption,
    StepsOption,
    TemperatureOption,
    ThreadsOption,
    cli_policy,
    prepare_folder,
    sampler_options,
)
from gftd_core.cli.state import registries as cli_registries
from gftd_core.data.folder import draw_even, load_folder, require_windows
from gftd_core.data.root import SPLITS
from gftd_core.eval.breakdown import metrics_by_file
from gftd_core.eval.evaluation import Predictor, evaluate, export_harness, save_predictions
from gftd_core.host.errors import ParameterError, UnknownComponentError
from gftd_core.host.loading import Registries
from gftd_core.host.runtime import resolve_device, set_threads
from gftd_core.host.spec import build_corruptions
from gftd_core.model.checkpoint import bundled_names
from gftd_core.predict.baselines import ConstantVelocity
from gftd_core.predict.policy import SamplingPolicy
from gftd_core.train.trainer import setup_distributed

METHODS = ("gftd", "cv")


def make_predictor(
    method: str,
    checkpoint: str,
    guidance: str,
    steps: int | None,
    registries: Registries | None = None,
    agent_frame: str | None = None,
    temperature: float | None = None,
    jacobian_snr: float | None = None,
    fast_jacobian: bool | None = None,
    select: str | None = None,
    policy: SamplingPolicy | None = None,
    device: Any = None,
    compile: bool = False,
) -> Predictor:
    """``cv`` (constant velocity) or ``gftd`` (a checkpoint sampled with ``guidance`` under ``policy``, on
    ``device``: a name or :class:`torch.device`, None the CPU; through ``torch.compile`` with ``compile``)."""
    if method == "cv":
        return ConstantVelocity()
    if method != "gftd":
        raise UnknownComponentError(f"unknown method '{method}'; available: {', '.join(METHODS)}")
    from gftd_core.predict.build import build_predictor

    options = sampler_options(temperature=temperature, jacobian_snr=jacobian_snr, fast_jacobian=fast_jacobian)
    settings = {} if agent_frame is None else {"agent_frame": agent_frame}
    return build_predictor(
        checkpoint, guidance, steps=steps, options=options, select=select, registries=registries, policy=policy,
        device=device, compile=compile, **settings,
    )  # fmt: skip


def eval_command(
    ctx: typer.Context,
    split: Annotated[
        str | None, typer.Option("--split", help=f"held-out scene: {', '.join(SPLITS)} (default eth)")
    ] = None,
    data: Annotated[
        Path | None,
        typer.Option("--data", help="a folder (searched recursively) or file of your own .txt / .ndjson tracks"),
    ] = None,
    fps: FpsOption = None,
    scale: ScaleOption = None,
    method: Annotated[str, typer.Option("--method", help="gftd (a checkpoint) or cv (constant velocity)")] = "cv",
    checkpoint: Annotated[
        str | None,
        typer.Option(help="bundled model name or folder (default: the split's model; with --data the 'all' model)"),
    ] = None,
    guidance: Annotated[
        str | None, typer.Option(help="guidance for --method gftd, e.g. rec,repaint (default: the policy's)")
    ] = None,
    steps: StepsOption = None,
    agent_frame: AgentFrameOption = None,
    temperature: TemperatureOption = None,
    jacobian_snr: JacobianOption = None,
    fast_jacobian: FastJacobianOption = None,
    select: SelectOption = None,
    policy: PolicyOption = None,
    set_: SetOption = None,
    part: Annotated[str, typer.Option("--part", help="train, val or test")] = "test",
    samples: Annotated[int, typer.Option("--samples", min=1, help="K, samples per window")] = 20,
    seed: Annotated[int, typer.Option("--seed", help="seed of sampling and corruption")] = 0,
    data_root: DataRootOption = None,
    corrupt: Annotated[
        list[str] | None, typer.Option("--corrupt", help="corruption, e.g. noise:sigma=0.15 (repeatable)")
    ] = None,
    batch_size: Annotated[int, typer.Option("--batch-size", min=1, help="windows per batch")] = 64,
    limit: Annotated[
        int | None,
        typer.Option(min=1, help="N windows: the first N of --split; with --data drawn evenly across files (--seed)"),
    ] = None,
    threads: ThreadsOption = None,
    device: DeviceOption = "cpu",
    compile_: CompileOption = False,
    save_npz: Annotated[Path | None, typer.Option("--save-npz", help="write predictions (.npz)")] = None,
    harness_dir: Annotated[
        Path | None, typer.Option("--export-harness", help="write the joint-metrics harness layout here")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the metrics as JSON")] = False,
    by_file: Annotated[
        bool | None, typer.Option("--by-file/--no-by-file", help="per-file rows (default: on with --data)")
    ] = None,
) -> None:
    """Evaluate a predictor with minJADE/minJFDE (K samples), minADE/minFDE and collision rate."""
    if data is not None and split is not None:
        raise ParameterError("--data and --split: choose one (--data evaluates every file of a folder)")
    if data is None and (fps is not None or scale is not None):
        raise ParameterError("--fps and --scale apply to --data (ETH/UCY is 2.5 fps, in metres)")
    split = split or "eth"
    check_eval_outputs(save_npz, harness_dir)
    if data is None and split not in SPLITS:
        raise ParameterError(f"--split '{split}': expected one of {', '.join(SPLITS)}")
    if data is not None and method == "gftd" and checkpoint is None:
        checkpoint = default_data_checkpoint()
    set_threads(threads)
    where = resolve_device(device)  # a device this machine lacks: one line, before any work
    regs = cli_registries(ctx)
    chosen = None
    if method == "gftd":
        chosen = cli_policy(
            checkpoint or split, policy, set_, guidance=guidance, agent_frame=agent_frame, temperature=temperature,
            jacobian_snr=jacobian_snr, fast_jacobian=fast_jacobian, select=select,
        )  # fmt: skip
    predictor = make_predictor(
        method, checkpoint or split, chosen.guidance if chosen else "", steps, regs,
        select=chosen.select if chosen else None, policy=chosen, device=where, compile=compile_,
    )  # fmt: skip
    corruption = [c for spec in corrupt or [] for c in build_corruptions(spec, regs)] or None
    if data is None:
        source = regs.dataset.create("eth_ucy", root=str(data_root) if data_root else None, split=split)
        windows = source.windows(part)[:limit]  # first N: the benchmark scripts' subsets rely on it
    else:
        folder = load_folder(data, fps=fps, scale=scale)
        require_windows(folder)
        for note in folder.notes:
            typer.echo(f"note: {note}", err=True)
        windows = draw_even([f.windows for f in folder.files], limit, seed)
    keep = save_npz is not None or harness_dir is not None
    distributed = setup_distributed(where)
    shard = (dist.get_rank(), dist.get_world_size()) if distributed else (0, 1)
    result = evaluate(
        predictor,
        windows,
        samples=samples,
        seed=seed,
        batch_size=batch_size,
        corruption=corruption,
        keep_predictions=keep,
        shard=shard,
    )
    if distributed:
        dist.destroy_process_group()
        if shard[0] != 0:
            return
    if data is None:
        info: dict[str, Any] = dict(method=method, split=split, part=part, corruption=list(corrupt or []))
    else:
        info = dict(method=method, data=str(data), fps=fps, scale=scale, limit=limit, corruption=list(corrupt or []))
    if method == "gftd":
        settings = {**predictor.policy.model_dump(), "steps": predictor.sampler.schedule.steps}
        info.update(
            checkpoint=checkpoint or split,
            policy=policy or "checkpoint's or default",
            compile=predictor.compiled,
            **settings,
        )
    result.info.update(info)
    if save_npz is not None:
        save_predictions(result, save_npz)
    if harness_dir is not None:
        export_harness(result, harness_dir, method)
    files = metrics_by_file(result) if (by_file if by_file is not None else data is not None) else None
    print_metrics(result.metrics, result.info, as_json, files)


def check_eval_outputs(save_npz: Path | None, harness_dir: Path | None) -> None:
    """Refuse, before any evaluation, outputs that would fail: ``--save-npz`` names a file (not a folder,
    not under a regular file), ``--export-harness`` a folder (not a file). Missing folders are created."""
    if save_npz is not None:
        if str(save_npz) in ("", ".") or save_npz.name in ("", ".."):
            raise ParameterError("--save-npz: give a file name")
        if save_npz.is_dir():
            raise ParameterError(f"--save-npz {save_npz} is a folder; give a file name inside it")
        prepare_folder(save_npz.parent)
    if harness_dir is not None:
        if harness_dir.exists() and not harness_dir.is_dir():
            raise ParameterError(f"--export-harness {harness_dir} is a file; the harness layout is a folder")
        prepare_folder(harness_dir)


DATA_CHECKPOINT = "all"
"""The model ``--data`` evaluates by default: trained on every ETH/UCY recording's train and val parts."""
DATA_FALLBACK = "univ"
"""The bundled model taken while ``all`` is not installed (the best zero-shot one on other sites, issue 22)."""


def default_data_checkpoint() -> str:
    """``all`` when bundled, else :data:`DATA_FALLBACK` with a one-line note on stderr."""
    if DATA_CHECKPOINT in bundled_names():
        return DATA_CHECKPOINT
    typer.echo(
        f"note: the bundled '{DATA_CHECKPOINT}' model is not installed; using '{DATA_FALLBACK}' "
        "(pass --checkpoint NAME_OR_FOLDER to choose)",
        err=True,
    )
    return DATA_FALLBACK
