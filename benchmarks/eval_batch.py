"""Evaluation speed against batch size in padded agent slots, written to results/eval_batch.{json,md}.

Times :func:`gftd_core.eval.evaluation.evaluate` (K=20, ``rec``, default steps, one process) on a
fixed subset of a split's test windows for several ``max_agents`` values; the default
``EVAL_MAX_AGENTS`` is chosen from this table.

    python benchmarks/eval_batch.py [--splits univ,zara2] [--limit 40] [--slots 512,128,64,32] [--threads 1]
"""

from __future__ import annotations

import argparse
import time

import _record
import torch
from paper import subset

from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.predictor import DiffusionPredictor


def time_split(split: str, limit: int, slots: list[int], regs) -> list[dict]:
    """Seconds per window and minJADE of ``evaluate`` on ``limit`` test windows for each slot count."""
    model, _ = load_model(split, regs)
    predictor = DiffusionPredictor(model, [regs.guidance.create("rec")])
    source = regs.dataset.create("eth_ucy", root=_record.data_root(), split=split)
    windows = subset(source.windows("test"), limit)
    rows = []
    for max_agents in slots:
        start = time.perf_counter()
        result = evaluate(predictor, windows, samples=20, seed=0, max_agents=max_agents)
        seconds = (time.perf_counter() - start) / len(windows)
        rows.append({"split": split, "max_agents": max_agents, "s_per_window": seconds, **result.metrics})
        print(f"{split:>6} {max_agents:>4} slots: {seconds:.3f} s/window", flush=True)
    return rows


def markdown(rec: dict) -> str:
    lines = [
        f"# Evaluation speed against batch size\n\n`{rec['command']}` at {rec['commit']} on {rec['date']}; "
        f"{rec['machine']['cpu_count']} cores, torch threads {rec['machine']['torch_threads']}, "
        f"{rec['limit']} test windows a split, K=20, `rec`.\n",
        "| split | padded agents per batch | s/window | minJADE |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['split']} | {r['max_agents']} | {r['s_per_window']:.3f} | {r['min_jade']:.3f} |" for r in rec["rows"]
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splits", default="univ,zara2")
    parser.add_argument("--limit", type=int, default=40)
    parser.add_argument("--slots", default="512,128,64,32")
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    slots = [int(s) for s in args.slots.split(",")]
    record = {**_record.header(), "limit": args.limit, "rows": []}
    for split in args.splits.split(","):
        record["rows"] += time_split(split, args.limit, slots, regs)
    _record.write("eval_batch", record, markdown(record))


if __name__ == "__main__":
    main()
