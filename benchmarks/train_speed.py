"""Training throughput: windows/s and seconds per epoch for each split's train part.

    python benchmarks/train_speed.py [--threads 1] [--batches 40]

Times ``--batches`` optimizer steps of the bundled configuration
(configs/bundled.toml) on each split and extrapolates to one epoch; writes
``benchmarks/results/train_speed.{json,md}``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _record
import torch

from gftd_core.data.batching import collate
from gftd_core.host.loading import load_registries
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "bundled.toml"


def measure(split: str, batches: int, regs) -> dict:
    cfg = load_config(CONFIG, [], split=split, data_root=_record.data_root())
    source = regs.dataset.create("eth_ucy", root=cfg.data_root, split=split)
    train = source.windows("train")
    trainer = Trainer(cfg, train, source.windows("val")[:8], regs, Path("/tmp/gftd_train_speed"))
    chunks = trainer.batches(0)
    gen = torch.Generator().manual_seed(0)
    used = chunks[:batches]
    start = time.perf_counter()
    for chunk in used:
        trainer.train_step(collate([train[i] for i in chunk]), gen, 0.5)
    seconds = time.perf_counter() - start
    windows = sum(len(c) for c in used)
    per_epoch = seconds / windows * len(train)
    return {
        "split": split,
        "train_windows": len(train),
        "batches_per_epoch": len(chunks),
        "windows_per_s": windows / seconds,
        "seconds_per_epoch": per_epoch,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batches", type=int, default=40)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    rows = [measure(s, args.batches, regs) for s in ("eth", "hotel", "univ", "zara1", "zara2")]
    record = {**_record.header(), "rows": rows}
    md = [
        "# Training throughput",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}, torch threads {args.threads}.",
        "",
        "| split | train windows | windows/s | s/epoch |",
        "|---|---|---|---|",
    ]
    md += [
        f"| {r['split']} | {r['train_windows']} | {r['windows_per_s']:.0f} | {r['seconds_per_epoch']:.1f} |"
        for r in rows
    ]
    print(_record.write("train_speed", record, "\n".join(md) + "\n"))


if __name__ == "__main__":
    main()
