"""``gftd bench paper``: the paper's tables (I–IV) over a sampling policy, as result records.

One command per preset: ``gftd bench paper --policy default --part val --name paper_val_default`` runs
every condition of :data:`gftd_core.bench.TABLES` (or ``--conditions``) on every split (or
``--splits``) with the split's bundled model and writes ``OUT/NAME.json`` after each row, in the
schema ``benchmarks/paper.py`` writes and ``benchmarks/report.py`` reads (it merges the
``paper_<part>*.json`` records of ``benchmarks/results/``). ``OUT`` is ``--out``, by default
``benchmarks/results`` where the current folder has one (a checkout of this repository), else
``./results``. Rows are named by condition; the record and each row carry the policy's name, which the
report turns into the row's ``@policy=NAME`` tag for any policy but ``default``. On ``--part test``
each row counts its ``test_runs``.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import torch.distributed as dist
import typer

from gftd_core.cli.data import DataRootOption
from gftd_core.cli.sample import CompileOption, SelectOption, SetOption, ThreadsOption
from gftd_core.cli.state import registries as cli_registries
from gftd_core.data.root import SPLITS
from gftd_core.host.errors import ParameterError
from gftd_core.host.runtime import set_threads

if TYPE_CHECKING:
    from gftd_core.predict.policy import SamplingPolicy

bench_app = typer.Typer(
    help="Run the paper's tables over a sampling policy and write the result records the report reads.",
    no_args_is_help=True,
)


@bench_app.callback()
def bench_group() -> None:
    """Run the paper's tables over a sampling policy and write the result records the report reads.

    A group (``gftd bench paper``), so that further benchmarks join as commands of their own.
    """


RESULTS = Path("benchmarks") / "results"
"""Where ``--out`` defaults to when the current folder has it (else :data:`FALLBACK_OUT`)."""
FALLBACK_OUT = Path("results")


def default_out() -> Path:
    """``benchmarks/results`` if the current folder has that folder, else ``./results``."""
    return RESULTS if RESULTS.is_dir() else FALLBACK_OUT


def _names(text: str, known: list[str] | tuple[str, ...], what: str) -> list[str]:
    """A comma-separated list, each name checked against ``known`` (one-line error otherwise)."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise ParameterError(f"--{what} '{text}': expected names from {', '.join(known)}")
    return names


@bench_app.command("paper")
def paper_command(
    ctx: typer.Context,
    name: Annotated[str, typer.Option("--name", help="record name: OUT/NAME.json (the report reads paper_<part>*)")],
    policy: Annotated[
        str, typer.Option("--policy", help="sampling policy: default, paper, fast or a TOML file")
    ] = "default",
    set_: SetOption = None,
    select: SelectOption = None,
    part: Annotated[str, typer.Option("--part", help="val or test (test: once per preset, from committed code)")] = (
        "val"
    ),
    splits: Annotated[str, typer.Option("--splits", help="comma-separated splits")] = ",".join(SPLITS),
    conditions: Annotated[
        str | None, typer.Option("--conditions", help="comma-separated conditions (default: Tables I-IV)")
    ] = None,
    limit: Annotated[
        int | None, typer.Option("--limit", min=1, help="a fixed random subset of N windows per split")
    ] = None,
    samples: Annotated[int, typer.Option("--samples", min=1, help="K, samples per window")] = 20,
    seed: Annotated[int, typer.Option("--seed", help="seed of sampling, corruption and the subset")] = 0,
    checkpoint: Annotated[
        str, typer.Option("--checkpoint", help="model name or folder; {split} is the split's name")
    ] = "{split}",
    out: Annotated[
        Path | None,
        typer.Option("--out", help="folder of the record (default: benchmarks/results if present, else ./results)"),
    ] = None,
    data_root: DataRootOption = None,
    threads: ThreadsOption = None,
    compile_: CompileOption = False,
    shard: Annotated[
        str | None,
        typer.Option(
            "--shard",
            help="I/N: sample every N-th batch from I into the rows' journals and write no record; "
            "run again without --shard to write the rows",
        ),
    ] = None,
) -> None:
    """Run the paper's tables over a sampling policy and write the result records the report reads.

    Each condition is a guidance spec plus an optional corruption of the observed history (Table II:
    goals at the true endpoints); every row is scored with K joint samples beside constant velocity
    under the same corruption. Under ``--policy paper`` each condition samples the paper's own guidance
    (``rec``, ``rec,repaint``, ...), under any other policy the val-chosen one.

    Each row keeps its finished batches in ``OUT/journal/NAME/`` until the row is written, so that a
    stopped run, started again with the same options, resumes within the row; ``--shard I/N`` splits
    the batches between independent processes (any number of cores, no ``torchrun``).
    """
    from gftd_core import bench
    from gftd_core.train.trainer import setup_distributed

    if part not in ("val", "test"):
        raise ParameterError(f"--part '{part}': expected val or test")
    own_share = _shard(shard)
    chosen_splits = _names(splits, SPLITS, "splits")
    chosen = _names(conditions, tuple(bench.CONDITIONS), "conditions") if conditions else list(bench.TABLES)
    sampling = bench_policy(policy, set_ or [], select)
    set_threads(threads)
    regs = cli_registries(ctx)
    path = (out or default_out()) / f"{name}.json"
    if not name.startswith(f"paper_{part}"):
        typer.echo(f"note: benchmarks/report.py reads records named paper_{part}*; this one is {name}", err=True)
    distributed = setup_distributed()
    if distributed and own_share is not None:
        raise ParameterError("--shard: under torchrun the processes share the batches already; drop --shard")
    ranks = (dist.get_rank(), dist.get_world_size()) if distributed else (0, 1)
    journal = path.parent / "journal" / name
    tags = "".join(f"@{item}" for item in set_ or [])
    rows = [(c, c + tags, bench.condition_guidance(bench.CONDITIONS[c], policy)) for c in chosen]  # a row of its own
    root = str(data_root) if data_root else None

    def predictor_for(cond: bench.Condition, split: str) -> bench.DiffusionPredictor:
        return bench.make_predictor(
            cond, split, sampling, regs, checkpoint=checkpoint, select=sampling.select, compile=compile_
        )

    def windows_for(split: str) -> list[bench.Window]:
        return bench.split_windows(regs, split, part, limit, root=root)

    record = bench.load_record(path)
    record.update(
        bench.header(
            _command(
                name, policy, set_ or [], select, part, splits, conditions, limit, samples, seed, checkpoint, compile_
            )
        ),
        part=part,
        steps=sampling.steps, samples=samples, limit=limit, min_agents=1, agent_frame=sampling.agent_frame,
        policy=policy, settings=sampling.model_dump(),
    )  # fmt: skip
    bench.run_tables(
        rows,
        chosen_splits,
        predictor_for,
        windows_for,
        path,
        record,
        regs,
        part=part,
        samples=samples,
        seed=seed,
        select=sampling.select,
        shard=own_share or ranks,
        journal=journal,
        extra={"policy": policy},
        echo=typer.echo,
    )
    if distributed:
        dist.destroy_process_group()
    if own_share is not None:
        typer.echo(f"shard {shard} done; run again without --shard to write {path}")
    elif ranks[0] == 0:
        typer.echo(f"wrote {path}")


def _shard(text: str | None) -> tuple[int, int] | None:
    """``--shard I/N`` as ``(I, N)`` with ``0 <= I < N`` (one-line error otherwise)."""
    if text is None:
        return None
    first, _, second = text.partition("/")
    if not (first.strip().isdigit() and second.strip().isdigit()) or not 0 <= int(first) < int(second):
        raise ParameterError(f"--shard '{text}': expected I/N with 0 <= I < N, e.g. 0/2")
    return int(first), int(second)


def bench_policy(policy: str, sets: list[str], select: str | None) -> SamplingPolicy:
    """``--policy`` with each ``--set`` and ``--select`` applied; ``guidance`` is refused, since every
    condition names its own (choose rows with ``--conditions``)."""
    from gftd_core.predict.policy import resolve_policy

    if any(item.split("=", 1)[0].strip() == "guidance" for item in sets):
        raise ParameterError("--set guidance: each table condition samples its own guidance; choose --conditions")
    chosen = resolve_policy(policy).with_overrides(sets)
    return chosen if select is None else chosen.with_overrides({"select": select})


def _command(
    name: str,
    policy: str,
    sets: list[str],
    select: str | None,
    part: str,
    splits: str,
    conditions: str | None,
    limit: int | None,
    samples: int,
    seed: int,
    checkpoint: str,
    compile_: bool = False,
) -> list[str]:
    """The command line that reproduces this run's rows (the record's ``command``): the options that
    choose rows and their values, without folders of this machine (``--out``, ``--data-root``)."""
    words = ["gftd", "bench", "paper", "--policy", policy, *[w for s in sets for w in ("--set", s)]]
    words += ([] if select is None else ["--select", select]) + ["--part", part]
    words += [] if splits == ",".join(SPLITS) else ["--splits", splits]
    words += [] if conditions is None else ["--conditions", conditions]
    words += [] if limit is None else ["--limit", str(limit)]
    words += [] if samples == 20 else ["--samples", str(samples)]
    words += [] if seed == 0 else ["--seed", str(seed)]
    words += [] if checkpoint == "{split}" else ["--checkpoint", checkpoint]
    words += ["--compile"] if compile_ else []
    return [*words, "--name", name]
