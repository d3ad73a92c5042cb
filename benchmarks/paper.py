"""Reproduce the paper's tables (I–IV) and Fig. 4 from the bundled checkpoints.

Each *condition* is a guidance string plus an optional corruption of the
observed history; every row is scored with K=20 joint samples and printed
beside the constant-velocity baseline under the same corruption. Results go
to ``benchmarks/results/<name>.json`` (command, commit, machine, date, one
record per condition and scene); ``benchmarks/report.py`` builds BENCHMARKS.md.

    python benchmarks/paper.py --part test --name paper_test
    python benchmarks/paper.py --part val --conditions pred --set pred=rec:weight=2 --limit 150 --name sweep
    torchrun --standalone --nproc-per-node 2 benchmarks/paper.py --part test --threads 1 --name paper_test

Under ``torchrun`` the windows' batches are sharded across the processes (the metrics equal
one process's with the same seed) and rank 0 writes the results.

Choices (guidance weights, steps) are made on ``val`` with this same script;
``test`` only reports.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace

import _record
import torch
import torch.distributed as dist

from gftd_core import bench
from gftd_core.bench import Condition
from gftd_core.data.root import SPLITS
from gftd_core.host.errors import GftdError
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import MIN_SNR, SamplerOptions
from gftd_core.predict.policy import SamplingPolicy
from gftd_core.predict.predictor import DiffusionPredictor
from gftd_core.train.trainer import setup_distributed

DEFAULT = SamplingPolicy.preset("default")
"""The policy whose values the rows' tags are measured against."""

CONDITIONS = bench.CONDITIONS
"""The tables' rows (``gftd_core.bench``: one implementation for this script and ``gftd bench paper``)."""
OracleGoals, subset = bench.OracleGoals, bench.subset  # the other study scripts import them from here


def make_predictor(cond: Condition, split: str, args, regs) -> DiffusionPredictor:
    """The split's bundled (or ``--checkpoint``) model with the condition's guidance and the sampler options.

    A condition or ``--temperature`` that sets a temperature samples every window at it (the rows
    tagged ``@T``): the noisy-window and single-agent rules are off there.
    """
    options = SamplerOptions(
        temperature=cond.temperature,
        jacobian_snr=args.jacobian_snr,
        min_snr=args.min_snr,
        fast_jacobian=args.fast_jacobian,
    )
    one_temperature = cond.temperature is not None
    return bench.make_predictor(
        cond, split, DEFAULT, regs, checkpoint=args.checkpoint, steps=args.steps, options=options,
        select=args.select, dense=args.dense, agent_frame=args.agent_frame,
        noisy_temperature=None if one_temperature else args.noisy_temperature,
        solo_temperature=None if one_temperature else args.solo_temperature,
        curve_std=args.curve_std, noisy_std=args.noisy_std,
    )  # fmt: skip


def split_windows(split: str, args, regs) -> list:
    """The windows of ``args.part`` with at least ``--min-agents`` agents, subset to ``--limit``."""
    return bench.split_windows(regs, split, args.part, args.limit, args.min_agents, root=_record.data_root())


def run_condition(name: str, cond: Condition, split: str, args, regs) -> dict:
    """One row (:func:`gftd_core.bench.score_condition`) of ``cond`` on ``split`` with this script's options."""
    shard = (dist.get_rank(), dist.get_world_size()) if dist.is_initialized() else (0, 1)
    predictor = make_predictor(cond, split, args, regs)
    windows = split_windows(split, args, regs)
    return bench.score_condition(
        name, cond, split, predictor, windows, regs, samples=args.samples, seed=args.seed, select=args.select,
        shard=shard,
    )  # fmt: skip


def _temperature_arg(text: str) -> float:
    """``--temperature``: a positive number, or ``default`` (0 here: the predictor's default)."""
    return 0.0 if text == "default" else float(text)


def _sampler_tag(args) -> str:
    """Label suffix of non-default sampler knobs: ``@exact`` (``--exact``), else ``@J<snr>``, ``@fullJ``, ``@S<snr>``"""
    if args.exact:
        return "@exact"
    tag = "" if args.jacobian_snr in (None, DEFAULT.jacobian_snr) else f"@J{args.jacobian_snr:g}"
    tag += "" if args.fast_jacobian in (None, DEFAULT.fast_jacobian) else ("@fastJ" if args.fast_jacobian else "@fullJ")
    return tag + ("" if args.min_snr in (None, DEFAULT.min_snr) else f"@S{args.min_snr:g}")


def _solo_tag(args) -> str:
    """``@solo-off`` (single-agent windows at the default temperature) or ``@solo<T>``."""
    return "@solo-off" if args.solo_temperature is None else f"@solo{args.solo_temperature:g}"


def _frame_tag(args) -> str:
    """``@curve<x>`` / ``@curve-off`` and ``@noisy<x>`` for the auto frame's thresholds off their defaults."""
    curve = "@curve-off" if args.curve_std is None else f"@curve{args.curve_std:g}"
    tag = "" if args.curve_std == DEFAULT.curve_std else curve
    return tag + ("" if args.noisy_std == DEFAULT.noisy_std else f"@noisy{args.noisy_std:g}")


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (also used by ``seeds.py`` for its defaults)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", default="val", choices=["val", "test"])
    parser.add_argument("--conditions", default=",".join(bench.TABLES))
    parser.add_argument("--splits", default=",".join(SPLITS))
    parser.add_argument("--set", action="append", default=[], help="override a guidance: CONDITION=GUIDANCE")
    parser.add_argument("--checkpoint", default="{split}", help="checkpoint name/path pattern")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--limit", type=int, default=None, help="a fixed random subset of windows per split")
    parser.add_argument("--min-agents", type=int, default=1, help="only windows with at least this many agents")
    parser.add_argument(
        "--temperature", type=_temperature_arg, default=None,
        help="sampling temperature, or 'default' for the predictor's (default: the condition's)",
    )  # fmt: skip
    parser.add_argument(
        "--noisy-temperature", type=float, default=DEFAULT.noisy_temperature,
        help="temperature of noisy-looking windows under the predictor's default temperature (0: off)",
    )  # fmt: skip
    parser.add_argument(
        "--solo-temperature", type=float, default=DEFAULT.solo_temperature,
        help="temperature of single-agent windows under the predictor's default temperature (0: off)",
    )  # fmt: skip
    parser.add_argument(
        "--jacobian-snr", type=float, default=None, help="SNR from which guidance skips the denoiser's Jacobian "
        "(inf: never; default: predictor's)",
    )  # fmt: skip
    parser.add_argument("--min-snr", type=float, default=None, help="no guidance below this SNR (default: predictor's)")
    parser.add_argument(
        "--fast-jacobian", type=lambda text: {"on": True, "off": False}[text], default=None, metavar="{on,off}",
        help="guidance through the denoiser's cheaper node-path Jacobian (default: predictor's)",
    )  # fmt: skip
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("--dense", action="store_true", help="the paper's dense graph (no interaction radius)")
    frames = ["auto", "observed", "fitted", "curve"]
    parser.add_argument("--agent-frame", default="auto", choices=frames, help="agent frames")
    parser.add_argument(
        "--curve-std", type=float, default=DEFAULT.curve_std,
        help="under --agent-frame auto, the curve frame for windows whose estimated noise exceeds this (0: off)",
    )  # fmt: skip
    parser.add_argument(
        "--noisy-std", type=float, default=DEFAULT.noisy_std,
        help="estimated history noise (m) above which a window counts as noisy (line frame, noisy temperature)",
    )  # fmt: skip
    parser.add_argument(
        "--select", default=None, help="a selector summarising more drawn samples by the K scored, e.g. "
        "kmeans:candidates=100 (default: none, the K samples of Alg. 1)",
    )  # fmt: skip
    parser.add_argument("--name", required=True)
    parser.add_argument(
        "--exact", action="store_true",
        help="the sampler of the rows before the speed options: guidance through the denoiser's exact Jacobian "
        "at every step down to SNR 1e-5, one temperature for all windows",
    )  # fmt: skip
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """Parsed arguments with ``--exact``, ``--noisy-temperature 0`` and ``--solo-temperature 0`` resolved."""
    args = build_parser().parse_args(argv)
    args.noisy_temperature = None if args.exact else args.noisy_temperature or None
    args.solo_temperature = None if args.exact else args.solo_temperature or None
    args.curve_std = args.curve_std or None
    if args.exact:
        args.jacobian_snr, args.min_snr, args.fast_jacobian = math.inf, MIN_SNR, False
    return args


def main() -> None:
    args = parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    distributed = setup_distributed()
    shard = (dist.get_rank(), dist.get_world_size()) if distributed else (0, 1)
    regs = load_registries()
    overrides = dict(item.split("=", 1) for item in args.set)
    path = _record.RESULTS / f"{args.name}.json"
    record = bench.load_record(path)
    record.update(
        _record.header(), part=args.part, steps=args.steps, samples=args.samples, limit=args.limit,
        min_agents=args.min_agents, agent_frame=args.agent_frame,
    )  # fmt: skip
    rows = []
    for name in args.conditions.split(","):
        base = CONDITIONS[name]
        temperature = base.temperature if args.temperature is None else args.temperature or None
        cond = replace(base, guidance=overrides.get(name, base.guidance), temperature=temperature)
        label = name if args.agent_frame == "auto" else f"{name}@{args.agent_frame}"  # a row of its own
        label += _frame_tag(args)
        label += "" if temperature in (None, DEFAULT.temperature) else f"@T{temperature:g}"
        label += _sampler_tag(args)
        solo_default = temperature or args.exact or args.solo_temperature == DEFAULT.solo_temperature
        label += "" if solo_default else _solo_tag(args)
        label += "" if cond.guidance == base.guidance else f"@{cond.guidance}"  # --set: a row of its own
        rows.append((name, label, cond))
    bench.run_tables(
        rows, args.splits.split(","), lambda cond, split: make_predictor(cond, split, args, regs),
        lambda split: split_windows(split, args, regs), path, record, regs, part=args.part, samples=args.samples,
        seed=args.seed, select=args.select, shard=shard, echo=lambda line: print(line, flush=True),
    )  # fmt: skip
    if distributed:
        dist.destroy_process_group()
    if shard[0] == 0:
        print(f"wrote {path}")


if __name__ == "__main__":
    try:
        main()
    except GftdError as exc:  # bad input: one line and the CLI's exit code, no traceback
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(exc.exit_code)
