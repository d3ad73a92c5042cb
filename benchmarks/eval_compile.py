"""Evaluation time with the denoiser compiled (``gftd eval --compile``), written to results/<name>.{json,md}.

Times :func:`gftd_core.eval.evaluation.evaluate` of the ``pred`` condition under the ``default`` policy
(K = 20, one process) on one fixed set of val windows, eager and through ``torch.compile``
(:class:`~gftd_core.host.compiling.CompiledDenoiser`), the two taking turns round by round so that the
machine's drift falls on both alike. The compiled predictor's first round carries its warm-up (tracing
each shape class, then inductor's build or a read of its cache); later rounds are the steady cost. An
evaluation of ``W`` windows in one process costs about ``warm-up + W × steady``.

    python benchmarks/eval_compile.py [--checkpoint univ] [--splits eth,hotel,zara1,zara2] [--min-agents 25]
        [--limit 30] [--rounds 3] [--threads 1] [--name eval_compile]

``GFTD_CACHE_DIR=$(mktemp -d)`` in front times a cold compile cache (the record names the folder used).
"""

from __future__ import annotations

import argparse

import _record
from edge_width import crowd_fields, crowd_text, crowded_windows, interleaved

from gftd_core import bench
from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries
from gftd_core.host.runtime import configure_compile_cache, set_threads
from gftd_core.predict.policy import SamplingPolicy

MODES = {"eager": False, "compiled": True}


def time_modes(checkpoint: str, windows: list, rounds: int, regs) -> list[dict]:
    """Per mode: each round's seconds per window, the best (steady) one, the first round's excess over it
    times the windows (the warm-up), and the metrics."""
    policy = SamplingPolicy.preset("default")
    cond = bench.CONDITIONS["pred"]
    predictors = {
        mode: bench.make_predictor(cond, checkpoint, policy, regs, checkpoint=checkpoint, compile=flag)
        for mode, flag in MODES.items()
    }
    runs = {mode: (lambda p=p: evaluate(p, windows, samples=20, seed=0).metrics) for mode, p in predictors.items()}
    timed = interleaved(runs, windows, rounds)
    rows = []
    for mode in MODES:
        row = timed[mode]
        warmup = (row["s_per_window_rounds"][0] - row["s_per_window"]) * len(windows)
        rows.append({"mode": mode, "warmup_s": warmup, **row})
    return rows


def markdown(rec: dict) -> str:
    eager, compiled = rec["rows"]
    lines = [
        f"# Evaluation time with the denoiser compiled\n\n`{rec['command']}` at {rec['commit']} on {rec['date']}; "
        f"{rec['machine']['cpu_count']} cores, torch threads {rec['machine']['torch_threads']}; model "
        f"`{rec['checkpoint']}`; compile cache `{rec['compile_cache']}`; " + crowd_text(rec),
        "| mode | steady s/window | first round s/window | warm-up s | steady time against eager | minJADE |",
        "|---|---|---|---|---|---|",
    ]
    for r in (eager, compiled):
        lines.append(
            f"| {r['mode']} | {r['s_per_window']:.3f} | {r['s_per_window_rounds'][0]:.3f} | {r['warmup_s']:.1f} "
            f"| {r['s_per_window'] / eager['s_per_window']:.2f} × | {r['min_jade']:.4f} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", default="univ")
    parser.add_argument("--splits", default="eth,hotel,zara1,zara2")
    parser.add_argument("--min-agents", type=int, default=25)
    parser.add_argument("--limit", type=int, default=30)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--name", default="eval_compile")
    args = parser.parse_args()
    set_threads(args.threads)
    regs = load_registries()
    splits = args.splits.split(",")
    windows = crowded_windows(regs, splits, args.min_agents, args.limit)
    record = {
        **_record.header(),
        "checkpoint": args.checkpoint,
        "compile_cache": str(configure_compile_cache()),
        **crowd_fields(splits, args.min_agents, windows, args.rounds),
        "rows": time_modes(args.checkpoint, windows, args.rounds, regs),
    }
    _record.write(args.name, record, markdown(record))


if __name__ == "__main__":
    main()
