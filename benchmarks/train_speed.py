"""Training throughput: windows/s and seconds per epoch for each split's train part.

    python benchmarks/train_speed.py [--threads 1] [--batches 40] [--dense] [--compile] [--repeats 1]

Times ``--batches`` optimizer steps of the bundled configuration
(configs/bundled.toml) on each split and extrapolates to one epoch; writes
``benchmarks/results/train_speed.{json,md}`` (``--name``). With ``--dense``, the same steps
again through the plain dense denoiser (:class:`~gftd_core.testing.gat_reference.DenseGAT`:
every edge embedding materialised, the same weights), and the ratio of the two rates. With
``--compile``, the same steps again with ``compile = true``: once untimed (the warm-up: every batch
shape class traced anew, ``torch._dynamo.reset()`` first, and compiled or read from inductor's disk
cache; its seconds include the pass's own steps), then timed. ``--repeats R`` times every mode R
times, the modes' passes interleaved, and keeps each one's best (this VM drifts within minutes).
"""

from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass
from pathlib import Path

import _record
import torch

from gftd_core.data.batching import collate
from gftd_core.host.loading import load_registries
from gftd_core.testing.gat_reference import DenseGAT
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "bundled.toml"


@dataclass
class Run:
    """One way of training a split, warmed up: its trainer, the timed batches and the warm-up's seconds."""

    trainer: Trainer
    used: list[list[int]]
    warmup_s: float


def start(split: str, batches: int, regs, mode: str) -> Run:
    """``mode``: ``gftd`` (the shipped denoiser), ``dense`` (:class:`DenseGAT`) or ``compiled``
    (``compile = true``). One untimed step on another batch first (first-call allocations go to no side);
    ``compiled`` then takes an untimed pass over the timed batches, whose seconds are ``warmup_s``."""
    cfg = load_config(
        CONFIG, ["compile=true"] if mode == "compiled" else [], split=split, data_root=_record.data_root()
    )
    torch._dynamo.reset()  # every split's warm-up traces anew, as a new process would
    source = regs.dataset.create("eth_ucy", root=cfg.data_root, split=split)
    trainer = Trainer(cfg, source.windows("train"), source.windows("val")[:8], regs, Path("/tmp/gftd_train_speed"))
    if mode == "dense":
        trainer.loss.denoiser = DenseGAT(trainer.loss.denoiser)
    chunks = trainer.batches(0)
    timed_pass(trainer, chunks[-1:], seed=1)
    run = Run(trainer, chunks[:batches], 0.0)
    if mode == "compiled":
        run.warmup_s = timed_pass(trainer, run.used, seed=2)
    return run


def timed_pass(trainer: Trainer, chunks: list[list[int]], seed: int = 0) -> float:
    """Seconds of one optimizer step per chunk of window indices."""
    gen = torch.Generator().manual_seed(seed)
    begin = time.perf_counter()
    for chunk in chunks:
        trainer.train_step(collate([trainer.train[i] for i in chunk]), gen, 0.5)
    return time.perf_counter() - begin


def measure(split: str, batches: int, regs, modes: list[str], repeats: int) -> dict:
    """Windows per second of each mode, the best of ``repeats`` passes, the modes' passes interleaved."""
    runs = {mode: start(split, batches, regs, mode) for mode in modes}
    best = dict.fromkeys(modes, math.inf)
    for _ in range(repeats):
        for mode, run in runs.items():
            best[mode] = min(best[mode], timed_pass(run.trainer, run.used))
    ours = runs["gftd"]
    windows = sum(len(c) for c in ours.used)
    rate = {mode: windows / seconds for mode, seconds in best.items()}
    row = {
        "split": split,
        "train_windows": len(ours.trainer.train),
        "batches_per_epoch": len(ours.trainer.batches(0)),
        "windows_per_s": rate["gftd"],
        "seconds_per_epoch": len(ours.trainer.train) / rate["gftd"],
    }
    if "dense" in rate:
        row["dense_windows_per_s"] = rate["dense"]
    if "compiled" in rate:
        row["compiled_windows_per_s"], row["compile_warmup_s"] = rate["compiled"], runs["compiled"].warmup_s
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batches", type=int, default=40)
    parser.add_argument("--dense", action="store_true", help="also time the plain dense denoiser")
    parser.add_argument("--compile", action="store_true", help="also time training with compile = true")
    parser.add_argument("--repeats", type=int, default=1, help="timed passes per mode, interleaved; the best counts")
    parser.add_argument("--splits", default="eth,hotel,univ,zara1,zara2")
    parser.add_argument("--name", default="train_speed")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    modes = ["gftd"] + ["dense"] * args.dense + ["compiled"] * args.compile
    rows = [measure(split, args.batches, regs, modes, args.repeats) for split in args.splits.split(",")]
    denoiser = load_config(CONFIG).denoiser.model_dump(mode="json")  # what the model cards compare with
    record = {**_record.header(), "threads": args.threads, "repeats": args.repeats, "denoiser": denoiser, "rows": rows}
    md = [
        "# Training throughput",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}, torch threads {args.threads}, "
        f"best of {args.repeats} interleaved passes.",
        "",
        "| split | train windows | windows/s | s/epoch | dense windows/s | × dense "
        "| compiled windows/s | compiled × dense | compile warm-up s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    md += [_md_row(r) for r in rows]
    print(_record.write(args.name, record, "\n".join(md) + "\n"))


def _md_row(r: dict) -> str:
    dense, fast = r.get("dense_windows_per_s"), r.get("compiled_windows_per_s")
    tail = f"{dense:.0f} | {r['windows_per_s'] / dense:.2f}" if dense else "- | -"
    if fast:
        tail += f" | {fast:.0f} | {fast / dense:.2f}" if dense else f" | {fast:.0f} | -"
        tail += f" | {r['compile_warmup_s']:.0f}"
    else:
        tail += " | - | - | -"
    return f"| {r['split']} | {r['train_windows']} | {r['windows_per_s']:.0f} | {r['seconds_per_epoch']:.1f} | {tail} |"


if __name__ == "__main__":
    main()
