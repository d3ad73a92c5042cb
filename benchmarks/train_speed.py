"""Training throughput: windows/s and seconds per epoch for each split's train part.

    python benchmarks/train_speed.py [--threads 1] [--batches 40] [--dense] [--compile]

Times ``--batches`` optimizer steps of the bundled configuration
(configs/bundled.toml) on each split and extrapolates to one epoch; writes
``benchmarks/results/train_speed.{json,md}`` (``--name``). With ``--dense``, the same steps
again through the plain dense denoiser (:class:`~gftd_core.testing.gat_reference.DenseGAT`:
every edge embedding materialised, the same weights), and the ratio of the two rates. With
``--compile``, the same steps again with ``compile = true``: once untimed (the warm-up: every batch
shape class traced anew, ``torch._dynamo.reset()`` first, and compiled or read from inductor's disk
cache; its seconds include the pass's own steps), then timed.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import _record
import torch

from gftd_core.data.batching import collate
from gftd_core.host.loading import load_registries
from gftd_core.testing.gat_reference import DenseGAT
from gftd_core.train.config import load_config
from gftd_core.train.trainer import Trainer

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "bundled.toml"


def measure(split: str, batches: int, regs, dense: bool = False, compiled: bool = False) -> dict:
    """Windows per second over the first ``batches`` optimizer steps of epoch 0 (``dense``: the dense denoiser),
    after one untimed step on another batch (first-call allocations go to neither side); ``compiled``: through
    ``compile = true``, after an untimed pass over the same batches, whose seconds are ``warmup_s``."""
    cfg = load_config(CONFIG, ["compile=true"] if compiled else [], split=split, data_root=_record.data_root())
    torch._dynamo.reset()  # every split's warm-up traces anew, as a new process would
    source = regs.dataset.create("eth_ucy", root=cfg.data_root, split=split)
    train = source.windows("train")
    trainer = Trainer(cfg, train, source.windows("val")[:8], regs, Path("/tmp/gftd_train_speed"))
    if dense:
        trainer.loss.denoiser = DenseGAT(trainer.loss.denoiser)
    chunks = trainer.batches(0)
    gen = torch.Generator().manual_seed(0)
    used = chunks[:batches]
    trainer.train_step(collate([train[i] for i in chunks[-1]]), torch.Generator().manual_seed(1), 0.5)
    warmup = time.perf_counter()
    for chunk in used if compiled else []:
        trainer.train_step(collate([train[i] for i in chunk]), torch.Generator().manual_seed(2), 0.5)
    warmup = time.perf_counter() - warmup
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
        **({"warmup_s": warmup} if compiled else {}),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--batches", type=int, default=40)
    parser.add_argument("--dense", action="store_true", help="also time the plain dense denoiser")
    parser.add_argument("--compile", action="store_true", help="also time training with compile = true")
    parser.add_argument("--splits", default="eth,hotel,univ,zara1,zara2")
    parser.add_argument("--name", default="train_speed")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    rows = []
    for split in args.splits.split(","):
        row = measure(split, args.batches, regs)
        if args.dense:
            row["dense_windows_per_s"] = measure(split, args.batches, regs, dense=True)["windows_per_s"]
        if args.compile:
            timed = measure(split, args.batches, regs, compiled=True)
            row["compiled_windows_per_s"], row["compile_warmup_s"] = timed["windows_per_s"], timed["warmup_s"]
        rows.append(row)
    record = {**_record.header(), "threads": args.threads, "rows": rows}
    md = [
        "# Training throughput",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}, torch threads {args.threads}.",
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
