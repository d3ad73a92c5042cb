"""``gftd eval``: score a predictor on a split with the joint metrics (paper §V-A, docs: BENCHMARKS.md).

Under ``torchrun --nproc-per-node N`` the batches are sharded across the
processes and the per-window values gathered: the printed metrics equal a
single process's with the same seed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import torch
import torch.distributed as dist
import typer

from gftd_core.cli.data import DataRootOption, print_metrics
from gftd_core.cli.sample import (
    AgentFrameOption,
    FastJacobianOption,
    JacobianOption,
    PolicyOption,
    SelectOption,
    SetOption,
    StepsOption,
    TemperatureOption,
    cli_policy,
    sampler_options,
)
from gftd_core.cli.state import registries as cli_registries
from gftd_core.data.root import SPLITS
from gftd_core.eval.evaluation import Predictor, evaluate, export_harness, save_predictions
from gftd_core.host.errors import ParameterError, UnknownComponentError
from gftd_core.host.loading import Registries
from gftd_core.host.spec import build_corruptions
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
) -> Predictor:
    """``cv`` (constant velocity) or ``gftd`` (a checkpoint sampled with ``guidance`` under ``policy``)."""
    if method == "cv":
        return ConstantVelocity()
    if method != "gftd":
        raise UnknownComponentError(f"unknown method '{method}'; available: {', '.join(METHODS)}")
    from gftd_core.predict.build import build_predictor

    options = sampler_options(temperature=temperature, jacobian_snr=jacobian_snr, fast_jacobian=fast_jacobian)
    settings = {} if agent_frame is None else {"agent_frame": agent_frame}
    return build_predictor(
        checkpoint, guidance, steps=steps, options=options, select=select, registries=registries, policy=policy,
        **settings,
    )  # fmt: skip


def eval_command(
    ctx: typer.Context,
    split: Annotated[str, typer.Option("--split", help=f"held-out scene: {', '.join(SPLITS)}")] = "eth",
    method: Annotated[str, typer.Option("--method", help="gftd (a checkpoint) or cv (constant velocity)")] = "cv",
    checkpoint: Annotated[
        str | None, typer.Option(help="bundled model name or folder (default: the split's bundled model)")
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
    limit: Annotated[int | None, typer.Option(min=1, help="evaluate only the first N windows")] = None,
    threads: Annotated[int | None, typer.Option(min=1, help="torch threads")] = None,
    save_npz: Annotated[Path | None, typer.Option("--save-npz", help="write predictions (.npz)")] = None,
    harness_dir: Annotated[
        Path | None, typer.Option("--export-harness", help="write the joint-metrics harness layout here")
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the metrics as JSON")] = False,
) -> None:
    """Evaluate a predictor with minJADE/minJFDE (K samples), minADE/minFDE and collision rate."""
    if split not in SPLITS:
        raise ParameterError(f"--split '{split}': expected one of {', '.join(SPLITS)}")
    if threads:
        torch.set_num_threads(threads)
    regs = cli_registries(ctx)
    chosen = None
    if method == "gftd":
        chosen = cli_policy(
            checkpoint or split, policy, set_, guidance=guidance, agent_frame=agent_frame, temperature=temperature,
            jacobian_snr=jacobian_snr, fast_jacobian=fast_jacobian, select=select,
        )  # fmt: skip
    predictor = make_predictor(
        method, checkpoint or split, chosen.guidance if chosen else "", steps, regs,
        select=chosen.select if chosen else None, policy=chosen,
    )  # fmt: skip
    corruption = [c for spec in corrupt or [] for c in build_corruptions(spec, regs)] or None
    source = regs.dataset.create("eth_ucy", root=str(data_root) if data_root else None, split=split)
    windows = source.windows(part)[:limit]
    keep = save_npz is not None or harness_dir is not None
    distributed = setup_distributed()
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
    info = dict(method=method, split=split, part=part, corruption=list(corrupt or []))
    if method == "gftd":
        settings = {**predictor.policy.model_dump(), "steps": predictor.sampler.schedule.steps}
        info.update(checkpoint=checkpoint or split, policy=policy or "checkpoint's or default", **settings)
    result.info.update(info)
    if save_npz is not None:
        save_predictions(result, save_npz)
    if harness_dir is not None:
        export_harness(result, harness_dir, method)
    print_metrics(result.metrics, result.info, as_json)
