"""Evaluation time against the GAT's edge hidden width, written to results/edge_width*.{json,md}.

Times :func:`gftd_core.eval.evaluation.evaluate` of the ``pred`` condition under the ``default``
policy (K = 20, one process) for each checkpoint given, on one fixed set of crowded val windows
(at least ``--min-agents`` agents, the sizes that dominate the UNIV test evaluation), the
checkpoints taking turns round by round so that the machine's drift falls on all of them alike.
The edge hidden layer's work grows with the agents squared, so its width (``edge_hidden``,
else ``hidden``) sets most of the cost there.

    python benchmarks/edge_width.py --checkpoints univ=univ,univ32=PATH [--splits eth,hotel]
        [--min-agents 25] [--limit 40] [--rounds 2] [--threads 1] [--name edge_width]
"""

from __future__ import annotations

import argparse
import time

import _record
from paper import subset

from gftd_core import bench
from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries
from gftd_core.host.runtime import set_threads
from gftd_core.predict.policy import SamplingPolicy


def crowded_windows(regs, splits: list[str], min_agents: int, limit: int) -> list:
    """The val windows of ``splits`` with at least ``min_agents`` agents, a fixed subset of ``limit``."""
    root = _record.data_root()
    windows = [
        w for split in splits for w in bench.split_windows(regs, split, "val", None, min_agents=min_agents, root=root)
    ]
    return subset(windows, limit)


def interleaved(runs: dict, windows: list, rounds: int) -> dict:
    """Per key of ``runs`` (each a call that evaluates ``windows`` and returns the metrics): the best
    seconds per window over ``rounds`` passes, the runs taking turns, each round's seconds and the metrics."""
    seconds: dict = {key: [] for key in runs}
    metrics: dict = {}
    for r in range(rounds):
        for key, run in runs.items():
            start = time.perf_counter()
            metrics[key] = run()
            seconds[key].append((time.perf_counter() - start) / len(windows))
            print(f"round {r}: {key!s:>10} {seconds[key][-1]:.3f} s/window", flush=True)
    return {
        key: {"s_per_window": min(seconds[key]), "s_per_window_rounds": seconds[key], **metrics[key]} for key in runs
    }


def crowd_fields(splits: list[str], min_agents: int, windows: list, rounds: int) -> dict:
    """The record fields that say which windows were timed, and how often."""
    mean = sum(w.n_agents for w in windows) / len(windows)
    return {"splits": splits, "min_agents": min_agents, "windows": len(windows), "mean_agents": mean, "rounds": rounds}


def crowd_text(rec: dict) -> str:
    """The record's windows and protocol in words (:func:`crowd_fields`)."""
    return (
        f"{rec['windows']} val windows of {', '.join(rec['splits'])} with at least {rec['min_agents']} agents "
        f"(mean {rec['mean_agents']:.1f}), `pred`, `default` policy, K = 20; best of {rec['rounds']} interleaved "
        "rounds.\n"
    )


def time_rounds(checkpoints: dict[str, str], windows: list, rounds: int, regs) -> list[dict]:
    """Per checkpoint: best seconds per window over ``rounds`` interleaved passes, and the metrics."""
    policy = SamplingPolicy.preset("default")
    predictors = {
        label: bench.make_predictor(bench.CONDITIONS["pred"], label, policy, regs, checkpoint=path)
        for label, path in checkpoints.items()
    }
    runs = {label: (lambda p=p: evaluate(p, windows, samples=20, seed=0).metrics) for label, p in predictors.items()}
    timed = interleaved(runs, windows, rounds)
    return [
        {
            "checkpoint": label,
            "path": checkpoints[label],
            "edge_hidden": predictors[label].model.denoiser.params.edge_width,
            **timed[label],
        }
        for label in checkpoints
    ]


def markdown(rec: dict) -> str:
    base = rec["rows"][0]["s_per_window"]
    lines = [
        f"# Evaluation time against the edge hidden width\n\n`{rec['command']}` at {rec['commit']} on "
        f"{rec['date']}; {rec['machine']['cpu_count']} cores, torch threads {rec['machine']['torch_threads']}; "
        + crowd_text(rec),
        "| checkpoint | edge width | s/window | time against the first | minJADE |",
        "|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['checkpoint']} | {r['edge_hidden']} | {r['s_per_window']:.3f} | {r['s_per_window'] / base:.2f} × "
        f"| {r['min_jade']:.4f} |"
        for r in rec["rows"]
    ]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoints", required=True, help="LABEL=PATH,...: a bundled name or a checkpoint folder")
    parser.add_argument("--splits", default="eth,hotel")
    parser.add_argument("--min-agents", type=int, default=25)
    parser.add_argument("--limit", type=int, default=40)
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--name", default="edge_width")
    args = parser.parse_args()
    set_threads(args.threads)
    checkpoints = dict(item.split("=", 1) for item in args.checkpoints.split(","))
    regs = load_registries()
    splits = args.splits.split(",")
    windows = crowded_windows(regs, splits, args.min_agents, args.limit)
    record = {
        **_record.header(),
        **crowd_fields(splits, args.min_agents, windows, args.rounds),
        "rows": time_rounds(checkpoints, windows, args.rounds, regs),
    }
    _record.write(args.name, record, markdown(record))


if __name__ == "__main__":
    main()
