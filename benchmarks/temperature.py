"""MinJADE against sampling temperature, per agent-count bucket: results/<name>.{json,md}.

Best-of-K joint metrics reward diversity when a window has few agents (one of K samples can
be right for all of them) and per-sample accuracy in crowds (no single sample is right for
30 agents at once). This script measures that trade-off on ``val`` windows, stratified by
agent count, for each temperature (``SamplerOptions.temperature``), so the predictor's
crowd temperature is chosen on val. With ``--part test --checkpoint`` and a pseudo data root
it scores a scene held out of training (``benchmarks/holdout.py``). ``--policy default`` samples
that policy (its guidance, steps and frames) with every window at T instead of ``rec``.

    python benchmarks/temperature.py [--splits eth,zara1] [--per-bucket 24] [--temperatures 1,0.75,0.5]
    GFTD_DATA_ROOT=runs/holdout/eth-hotel/data python benchmarks/temperature.py --splits eth --part test \
        --checkpoint runs/holdout/eth-hotel/model/best --name holdout_eth-hotel_temperature
"""

from __future__ import annotations

import argparse

import _record
import numpy as np
import torch

from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.build import build_predictor
from gftd_core.predict.policy import resolve_policy
from gftd_core.predict.predictor import DiffusionPredictor

BUCKETS = ((1, 1), (2, 3), (4, 6), (7, 14), (15, 10_000))
"""Agent-count buckets, inclusive bounds."""


def stratified(windows: list, per_bucket: int, seed: int = 0) -> tuple[list, np.ndarray]:
    """Up to ``per_bucket`` random windows of each :data:`BUCKETS` entry, and each one's bucket index."""
    rng = np.random.default_rng(seed)
    counts = np.array([w.n_agents for w in windows])
    chosen, labels = [], []
    for b, (lo, hi) in enumerate(BUCKETS):
        index = np.flatnonzero((counts >= lo) & (counts <= hi))
        keep = np.sort(rng.choice(index, min(per_bucket, len(index)), replace=False))
        chosen += [windows[i] for i in keep]
        labels += [b] * len(keep)
    return chosen, np.array(labels)


def _predictor(model, temperature: float, args, regs) -> DiffusionPredictor:
    """``rec`` at ``temperature`` (the original study), or, with ``--policy``, that policy with every window's
    temperature rule (crowd, single agent, noisy) set to ``temperature`` and everything else as the policy has it."""
    if args.policy is None:
        options = SamplerOptions(temperature=temperature)
        return DiffusionPredictor(model, [regs.guidance.create("rec")], options=options, agent_frame=args.agent_frame)
    rules = {key: temperature for key in ("temperature", "solo_temperature", "noisy_temperature")}
    policy = resolve_policy(args.policy).with_overrides(rules)
    return build_predictor(model, policy.guidance, registries=regs, policy=policy)


def run_split(split: str, args, regs) -> list[dict]:
    model, _ = load_model(args.checkpoint.format(split=split), regs)
    source = regs.dataset.create("eth_ucy", root=_record.data_root(), split=split)
    windows, labels = stratified(source.windows(args.part), args.per_bucket)
    rows = []
    for temperature in (float(t) for t in args.temperatures.split(",")):
        predictor = _predictor(model, temperature, args, regs)
        result = evaluate(predictor, windows, samples=20, seed=args.seed)
        for b, (lo, hi) in enumerate(BUCKETS):
            mask = labels == b
            if mask.any():
                jade = float(result.per_window["min_jade"][mask].mean())
                jfde = float(result.per_window["min_jfde"][mask].mean())
                rows.append({"split": split, "temperature": temperature, "agents": [lo, hi],
                             "windows": int(mask.sum()), "min_jade": jade, "min_jfde": jfde})  # fmt: skip
                print(f"{split:>6} T={temperature:<5g} N {lo}-{hi}: {jade:.3f}/{jfde:.3f} ({mask.sum()})", flush=True)
    return rows


def _sampled(rec: dict) -> str:
    """How the rows were sampled, in words."""
    if rec.get("policy"):
        return f"the `{rec['policy']}` policy with every temperature rule set to T"
    return f"`rec`, default steps, agent frame `{rec.get('agent_frame', 'auto')}`"


def markdown(rec: dict) -> str:
    temps = sorted({r["temperature"] for r in rec["rows"]}, reverse=True)
    part = rec.get("part", "val")
    lines = [
        f"# {part.capitalize()} minJADE / minJFDE against temperature, by agent count\n\n`{rec['command']}` at "
        f"{rec['commit']} on {rec['date']}; K=20, {_sampled(rec)};"
        f" up to {rec['per_bucket']} {part} windows per bucket and split.\n",
        "| split | agents | windows | " + " | ".join(f"T={t:g}" for t in temps) + " |",
        "|---|---|---|" + "---|" * len(temps),
    ]
    keys = sorted({(r["split"], tuple(r["agents"])) for r in rec["rows"]}, key=lambda k: (k[0], k[1][0]))
    for split, agents in keys:
        cells = {r["temperature"]: r for r in rec["rows"] if r["split"] == split and tuple(r["agents"]) == agents}
        count = next(iter(cells.values()))["windows"]
        vals = " | ".join(
            f"{cells[t]['min_jade']:.3f} / {cells[t]['min_jfde']:.3f}" if t in cells else "-" for t in temps
        )
        lines.append(f"| {split} | {agents[0]}-{agents[1]} | {count} | {vals} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--splits", default="eth,zara1")
    parser.add_argument("--per-bucket", type=int, default=24)
    parser.add_argument("--temperatures", default="1,0.75,0.5")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--part", default="val", choices=["val", "test"])
    parser.add_argument("--checkpoint", default="{split}", help="checkpoint name/path pattern")
    parser.add_argument("--agent-frame", default="auto", choices=["auto", "observed", "fitted"])
    parser.add_argument("--policy", default=None, help="score this sampling policy (default: `rec`, no policy)")
    parser.add_argument("--name", default="temperature_by_n")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    record = {**_record.header(), "per_bucket": args.per_bucket, "part": args.part, "agent_frame": args.agent_frame,
              "checkpoint": args.checkpoint, "policy": args.policy, "rows": []}  # fmt: skip
    for split in args.splits.split(","):
        record["rows"] += run_split(split, args, regs)
        _record.write(args.name, record, markdown(record))


if __name__ == "__main__":
    main()
