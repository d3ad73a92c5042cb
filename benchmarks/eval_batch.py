"""Evaluation speed against batch size in padded agent slots, written to results/<name>.{json,md}.

Times :func:`gftd_core.eval.evaluation.evaluate` of the ``pred`` condition under the ``default`` policy
(K = 20, one process) on one fixed set of val windows with at least ``--min-agents`` agents, for several
``max_agents`` values (padded agent slots per batch), the values taking turns round by round so that the
machine's drift falls on all of them alike; ``EVAL_MAX_AGENTS`` is chosen from this table.

    python benchmarks/eval_batch.py [--checkpoint univ] [--splits eth,hotel,zara1,zara2] [--min-agents 20]
        [--limit 40] [--slots 64,128,256] [--rounds 2] [--threads 1] [--name eval_batch_val]
"""

from __future__ import annotations

import argparse

import _record
from edge_width import crowd_fields, crowd_text, crowded_windows, interleaved

from gftd_core import bench
from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries
from gftd_core.host.runtime import set_threads
from gftd_core.predict.policy import SamplingPolicy


def time_slots(predictor, windows: list, slots: list[int], rounds: int) -> list[dict]:
    """Per slot count: best seconds per window over ``rounds`` interleaved passes, and the metrics."""
    runs = {n: (lambda n=n: evaluate(predictor, windows, samples=20, seed=0, max_agents=n).metrics) for n in slots}
    timed = interleaved(runs, windows, rounds)
    return [{"max_agents": n, **timed[n]} for n in slots]


def markdown(rec: dict) -> str:
    base = rec["rows"][0]["s_per_window"]
    lines = [
        f"# Evaluation speed against batch size\n\n`{rec['command']}` at {rec['commit']} on {rec['date']}; "
        f"{rec['machine']['cpu_count']} cores, torch threads {rec['machine']['torch_threads']}; model "
        f"`{rec['checkpoint']}` (edge width {rec['edge_width']}); " + crowd_text(rec),
        "| padded agents per batch | s/window | time against the first | minJADE |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['max_agents']} | {r['s_per_window']:.3f} | {r['s_per_window'] / base:.2f} × | {r['min_jade']:.4f} |"
        for r in rec["rows"]
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="univ")
    parser.add_argument("--splits", default="eth,hotel,zara1,zara2")
    parser.add_argument("--min-agents", type=int, default=20)
    parser.add_argument("--limit", type=int, default=40)
    parser.add_argument("--slots", default="64,128,256")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--name", default="eval_batch_val")
    args = parser.parse_args()
    set_threads(args.threads)
    regs = load_registries()
    splits = args.splits.split(",")
    windows = crowded_windows(regs, splits, args.min_agents, args.limit)
    policy = SamplingPolicy.preset("default")
    predictor = bench.make_predictor(bench.CONDITIONS["pred"], args.checkpoint, policy, regs)
    record = {
        **_record.header(),
        "checkpoint": args.checkpoint,
        "edge_width": predictor.model.denoiser.params.edge_width,
        **crowd_fields(splits, args.min_agents, windows, args.rounds),
        "rows": time_slots(predictor, windows, [int(s) for s in args.slots.split(",")], args.rounds),
    }
    _record.write(args.name, record, markdown(record))


if __name__ == "__main__":
    main()
