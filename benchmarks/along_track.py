"""Where the best-of-K error lies: along each agent's heading (speed) or across it (direction).

For every agent of the evaluated windows, at the joint sample with the lowest minJADE of its window:
the final-step error split into its component along the agent's observed heading (positive: the
sample went too far) and across it; and how the true final displacement from the current position
sits against the K samples' displacements (below every one of them: all samples overshoot). A
diagnostic for a table that falls short, never a source of choices.

Takes paper.py's options (the condition defaults to ``pred``) and writes
``benchmarks/results/<name>.json`` and ``<name>.md``::

    python benchmarks/along_track.py --part test --splits eth,zara1 --limit 200 --name along_track_test
"""

from __future__ import annotations

import sys

import _record
import numpy as np
import torch
from paper import CONDITIONS, make_predictor, parse_args, split_windows

from gftd_core.data.windows import OBS_LEN
from gftd_core.eval.evaluation import evaluate
from gftd_core.host.loading import load_registries

FIELDS = {
    "along": "mean along-heading final error of the best sample (m, + overshoot)",
    "abs_along": "mean |along| (m)",
    "abs_cross": "mean |across| (m)",
    "true_disp": "mean true final displacement (m)",
    "sample_disp": "mean sample final displacement (m)",
    "true_vs_history": "median true displacement / (12 x mean observed step)",
    "below_all": "share of agents whose true displacement is below every sample's",
    "above_all": "share above every sample's",
}


def agent_rows(prediction: np.ndarray, traj: np.ndarray) -> np.ndarray:
    """``(N, 7)`` per agent: along, cross, true and mean sample displacement, min and max sample one, ratio."""
    future, current = traj[:, OBS_LEN:], traj[:, OBS_LEN - 1]
    step = traj[:, OBS_LEN - 1] - traj[:, OBS_LEN - 2]
    heading = step / np.maximum(np.linalg.norm(step, axis=-1, keepdims=True), 1e-9)
    best = np.linalg.norm(prediction - future[None], axis=-1).mean((1, 2)).argmin()
    error = prediction[best, :, -1] - future[:, -1]
    along = (error * heading).sum(-1)
    cross = heading[:, 0] * error[:, 1] - heading[:, 1] * error[:, 0]
    true = np.linalg.norm(future[:, -1] - current, axis=-1)
    samples = np.linalg.norm(prediction[:, :, -1] - current[None], axis=-1)
    history = np.linalg.norm(np.diff(traj[:, :OBS_LEN], axis=1), axis=-1).mean(1) * (traj.shape[1] - OBS_LEN)
    ratio = true / np.maximum(history, 1e-9)
    return np.stack([along, cross, true, samples.mean(0), samples.min(0), samples.max(0), ratio], -1)


def summarise(rows: np.ndarray) -> dict[str, float]:
    """The :data:`FIELDS` over all agents' :func:`agent_rows`."""
    along, cross, true, mean, low, high, ratio = rows.T
    values = [along.mean(), np.abs(along).mean(), np.abs(cross).mean(), true.mean(), mean.mean()]
    values += [np.median(ratio), (true < low).mean(), (true > high).mean()]
    return {key: float(v) for key, v in zip(FIELDS, values, strict=True)} | {"agents": len(rows)}


def main() -> None:
    argv = sys.argv[1:] if "--conditions" in sys.argv else ["--conditions", "pred", *sys.argv[1:]]
    args = parse_args(argv)
    torch.set_num_threads(args.threads or 1)
    regs = load_registries()
    out = []
    for name in args.conditions.split(","):
        for split in args.splits.split(","):
            windows = split_windows(split, args, regs)
            predictor = make_predictor(CONDITIONS[name], split, args, regs)
            result = evaluate(predictor, windows, samples=args.samples, seed=args.seed, keep_predictions=True)
            rows = np.concatenate([agent_rows(p, w.traj) for p, w in zip(result.predictions, windows, strict=True)])
            out.append({"condition": name, "split": split, "windows": len(windows), **summarise(rows)})
            print(out[-1], flush=True)
    record = {**_record.header(), "split_part": args.part, "rows": out}
    lines = [
        f"# Along- and across-heading error of the best sample ({args.part})",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}; K = {args.samples}.",
        "",
        "| condition | split | windows | " + " | ".join(FIELDS) + " |",
        "|---|---|---|" + "---|" * len(FIELDS),
        *[
            f"| {r['condition']} | {r['split']} | {r['windows']} | " + " | ".join(f"{r[k]:.3f}" for k in FIELDS) + " |"
            for r in out
        ],
        "",
        *[f"- `{key}`: {text}" for key, text in FIELDS.items()],
    ]
    _record.write(args.name, record, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
