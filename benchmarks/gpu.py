"""GPU benchmark in one command: sampling latency, evaluation throughput, training windows per second,
and CPU against GPU metrics within float tolerance.

    python benchmarks/gpu.py                      # on a CUDA machine: writes benchmarks/results/gpu.json
    python benchmarks/gpu.py --device cpu --dry-run   # any machine: the same code paths, small sizes

What it measures on ``--device`` (default ``cuda``):

- **sampling latency**: a kept :class:`~gftd_core.api.Sampler` (default policy, K = 20) on new scenes of
  N = 6 and 26 agents, best and median of ``--repeats`` calls (``torch.cuda.synchronize`` inside the
  call: the results come back to the host); with ``--compile`` (the default on a GPU, off in a dry run)
  also a kept ``Sampler(compile=True)``, whose first call at each N traces and compiles;
- **evaluation throughput**: :func:`~gftd_core.eval.evaluation.evaluate` over the first ``--windows``
  val windows of ``--split`` (val, not test: a timing and agreement check has no reason to read the test
  part), windows per second;
- **training**: ``--train-batches`` optimiser steps of the bundled configuration (``configs/bundled.toml``),
  windows per second;
- **agreement**: the same evaluation and training steps on the CPU, compared with the device's:
  the metrics (minJADE, minJFDE, minADE, minFDE) and the mean training loss must agree within
  ``--rtol``. The noise comes from CPU generators on both (``gftd_core.host.runtime.generator_for``),
  so the two runs sample the same draws and differ by float rounding only (GPU matmuls reduce in
  another order; over 50 guided steps a line search can then pick another step length for a row,
  hence a relative tolerance on the window means, not on single samples).

Without CUDA, ``--device cuda`` says so and runs the dry run on the CPU instead (``dry_run: true`` in
the record, written to ``gpu_dryrun.json``), so the script is checked wherever it runs. The record
holds the command, machine, date, device name and every number; the exit code is 1 when an
agreement check fails.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _record import RESULTS, data_root, machine  # noqa: E402
from latency import new_scene  # noqa: E402

from gftd_core.api import Sampler  # noqa: E402
from gftd_core.data.batching import collate  # noqa: E402
from gftd_core.eval.evaluation import evaluate  # noqa: E402
from gftd_core.host.loading import load_registries  # noqa: E402
from gftd_core.host.runtime import resolve_device, set_threads  # noqa: E402
from gftd_core.predict.build import build_predictor  # noqa: E402
from gftd_core.train.config import load_config  # noqa: E402
from gftd_core.train.trainer import Trainer  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
METRICS = ("min_jade", "min_jfde", "min_ade", "min_fde")


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def sampling_latency(
    checkpoint: str, device: torch.device, agents: list[int], repeats: int, steps: int | None, compile: bool = False
) -> list:
    fixed = {"steps": steps} if steps else {}
    sampler = Sampler.from_policy(checkpoint, None, device=device, compile=compile, **fixed)
    rows = []
    for n in agents:
        times = []
        for call in range(repeats + 1):  # the first call warms up (CUDA context, kernels, caches)
            scene = new_scene(n, 100 * n + call)
            start = time.perf_counter()
            sampler.sample(scene, samples=20, seed=call)
            sync(device)
            if call:
                times.append(time.perf_counter() - start)
        rows.append({"agents": n, "samples": 20, "best_s": min(times), "median_s": statistics.median(times)})
        print(json.dumps({"sampling_compiled" if compile else "sampling": rows[-1]}), flush=True)
    return rows


def evaluation(checkpoint: str, windows: list, device: torch.device, steps: int | None) -> dict[str, Any]:
    predictor = build_predictor(checkpoint, "gauss:weight=0.05", steps=steps, device=device)
    sync(device)
    start = time.perf_counter()
    result = evaluate(predictor, windows, samples=20, seed=0)
    sync(device)
    seconds = time.perf_counter() - start
    out = {"windows": len(windows), "seconds": seconds, "windows_per_s": len(windows) / seconds}
    out.update({k: result.metrics[k] for k in METRICS})
    print(json.dumps({"evaluation": {"device": str(device), **out}}), flush=True)
    return out


def training(split: str, device: torch.device, batches: int, root: str | None) -> dict[str, Any]:
    regs = load_registries()
    cfg = load_config(ROOT / "configs" / "bundled.toml", ["epochs=1"], split=split, data_root=root)
    source = regs.dataset.create(cfg.dataset, root=cfg.data_root, split=cfg.split)
    trainer = Trainer(cfg, source.windows("train"), source.windows("val"), regs, Path("/nonexistent"), device=device)
    chunks = trainer.batches(0)[:batches]
    gen = torch.Generator().manual_seed(0)
    losses, count = [], 0
    sync(device)
    start = time.perf_counter()
    for j, chunk in enumerate(chunks):
        windows = [trainer.train[i] for i in chunk]
        losses.append(trainer.train_step(collate(windows), gen, j / max(len(chunks), 1)))
        count += len(windows)
    sync(device)
    seconds = time.perf_counter() - start
    out = {"batches": len(chunks), "windows": count, "seconds": seconds, "windows_per_s": count / seconds}
    out["mean_loss"] = sum(losses) / len(losses)
    print(json.dumps({"training": {"device": str(device), **out}}), flush=True)
    return out


def agree(cpu: float, dev: float, rtol: float) -> bool:
    return abs(cpu - dev) <= rtol * max(abs(cpu), 1e-12)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--dry-run", action="store_true", help="small sizes (a check of the script, not a benchmark)")
    parser.add_argument("--split", default="univ")
    parser.add_argument("--windows", type=int, default=None, help="evaluation windows (default 200; dry run 3)")
    parser.add_argument("--train-batches", type=int, default=None, help="training steps (default 50; dry run 2)")
    parser.add_argument("--repeats", type=int, default=None, help="sampling calls per N (default 10; dry run 1)")
    parser.add_argument("--steps", type=int, default=None, help="sampling steps (default: the policy's; dry run 5)")
    parser.add_argument("--rtol", type=float, default=0.02, help="relative tolerance of the CPU/device agreement")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument(
        "--compile",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="also time Sampler(compile=True) (default: on, off in a dry run)",
    )
    parser.add_argument("--name", default=None)
    args = parser.parse_args()
    set_threads(args.threads)
    note = ""
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        note = f"no CUDA on this machine (torch {torch.__version__}): ran the CPU-only dry run instead"
        print(f"gpu.py: {note}", file=sys.stderr)
        args.device, args.dry_run = "cpu", True
    device = resolve_device(args.device)
    small = args.dry_run
    windows_n = args.windows or (3 if small else 200)
    batches = args.train_batches or (2 if small else 50)
    repeats = args.repeats or (1 if small else 10)
    steps = args.steps or (5 if small else None)
    root = os.environ.get("GFTD_DATA_ROOT") or data_root()
    regs = load_registries()
    windows = regs.dataset.create("eth_ucy", root=root, split=args.split).windows("val")[:windows_n]

    record: dict[str, Any] = {
        "command": " ".join(["python", *sys.argv]),
        "machine": machine(),
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "device": str(device),
        "device_name": torch.cuda.get_device_name(device) if device.type == "cuda" else "cpu",
        "dry_run": small,
        "note": note,
        "split": args.split,
        "steps": steps or "policy's",
        "rtol": args.rtol,
    }
    record["sampling"] = sampling_latency(args.split, device, [6, 26], repeats, steps)
    compile_too = args.compile if args.compile is not None else not small  # default: on, off in a dry run
    if compile_too:
        record["sampling_compiled"] = sampling_latency(args.split, device, [6, 26], repeats, steps, compile=True)
    record["evaluation"] = {"device": evaluation(args.split, windows, device, steps)}
    record["evaluation"]["cpu"] = evaluation(args.split, windows, torch.device("cpu"), steps)
    record["training"] = {"device": training(args.split, device, batches, root)}
    record["training"]["cpu"] = training(args.split, torch.device("cpu"), batches, root)
    ev, tr = record["evaluation"], record["training"]
    checks = {k: agree(ev["cpu"][k], ev["device"][k], args.rtol) for k in METRICS}
    checks["train_loss"] = agree(tr["cpu"]["mean_loss"], tr["device"]["mean_loss"], args.rtol)
    record["agreement"] = {"ok": all(checks.values()), "checks": checks}
    name = args.name or ("gpu_dryrun" if small else "gpu")
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(record, indent=1) + "\n")
    status = "agree" if record["agreement"]["ok"] else "DISAGREE"
    print(f"wrote {path}: CPU and {device} metrics {status} within rtol {args.rtol}")
    return 0 if record["agreement"]["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
