"""How many candidates a K = 20 selector should draw: one sampling run of M samples, several selections.

Draws ``--candidates`` (M) joint samples per val window with a condition's predictor (the
``paper.py`` settings, no selector), keeps them, and scores from the same samples: the plain K of
Alg. 1 (the mean over the M/K disjoint sets of K), the ``kmeans`` selector on the first m of them
for each ``--subsets`` m, farthest-point selection (a diversity baseline) and best-of-M (a bound no
selector of K can pass). Same samples, so the columns differ by the selection alone. Writes
``benchmarks/results/<name>.json`` and ``.md``.

    python benchmarks/selection.py --part val --limit 60 --candidates 100 --subsets 40 60 100
"""

from __future__ import annotations

import argparse

import _record
import numpy as np
import torch
from paper import CONDITIONS, make_predictor, parse_args, split_windows

from gftd_core.data.windows import OBS_LEN
from gftd_core.eval.evaluation import evaluate
from gftd_core.eval.metrics import joint_errors
from gftd_core.host.loading import load_registries
from gftd_core.predict.selection import KMeansModes, farthest_points

K = 20


def _scores(futures: torch.Tensor, gt: torch.Tensor) -> tuple[float, float]:
    """minJADE / minJFDE of one window's ``(k, N, 12, 2)`` futures."""
    jade, jfde = joint_errors(futures[None], gt[None], torch.ones(1, gt.shape[0], dtype=torch.bool))
    return float(jade[0]), float(jfde[0])


def selections(pred: np.ndarray, history: np.ndarray, future: np.ndarray, subsets: list[int]) -> dict:
    """Every column's (minJADE, minJFDE) for one window: ``pred`` ``(M, N, 12, 2)``, ``history`` ``(N, 8, 2)``."""
    p, gt = torch.from_numpy(pred).double(), torch.from_numpy(future).double()
    full = torch.cat([torch.from_numpy(history).double().expand(len(p), -1, -1, -1), p], 2)[None]
    mask = torch.ones(1, gt.shape[0], dtype=torch.bool)
    out = {"alg1": tuple(np.mean([_scores(p[s : s + K], gt) for s in range(0, len(p) - K + 1, K)], 0))}
    for m in subsets:
        out[f"kmeans{m}"] = _scores(KMeansModes(m)(full[:, :m], mask, K)[0, :, :, OBS_LEN:], gt)
    out[f"fps{len(p)}"] = _scores(p[farthest_points(p.flatten(1)[None], K)[0]], gt)
    out[f"best_of_{len(p)}"] = _scores(p, gt)
    return out


def run_split(split: str, args: argparse.Namespace, regs) -> dict:
    run = parse_args(["--part", args.part, "--limit", str(args.limit), "--name", args.name])
    predictor = make_predictor(CONDITIONS[args.condition], split, run, regs)
    windows = split_windows(split, run, regs)
    result = evaluate(predictor, windows, samples=args.candidates, seed=0, keep_predictions=True)
    assert result.predictions is not None and result.histories is not None
    kept = zip(result.predictions, result.histories, windows, strict=True)
    per = [selections(p, h, w.future, args.subsets) for p, h, w in kept]
    metrics = {c: list(np.mean([r[c] for r in per], 0)) for c in per[0]}
    return {"split": split, "windows": len(windows), "metrics": metrics}


def markdown(record: dict) -> str:
    columns = list(record["rows"][0]["metrics"])
    lines = [
        f"# K = 20 of M: selection on `{record['part']}` ({record['condition']}, {record['limit']} windows a split)",
        "",
        f"`{record['command']}` at {record['commit']} on {record['date']}. minJADE / minJFDE; `alg1`: the K",
        "samples themselves (mean of the M/K disjoint sets), `kmeansm`: the kmeans selector on the first m",
        "samples, `fpsM`: farthest-point selection, `best_of_M`: the bound.",
        "",
        "| split | " + " | ".join(columns) + " |",
        "|---" * (len(columns) + 1) + "|",
    ]
    for row in [*record["rows"], {"split": "AVG", "metrics": record["average"]}]:
        cells = " | ".join(f"{a:.4f} / {b:.4f}" for a, b in row["metrics"].values())
        lines.append(f"| {row['split']} | {cells} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", default="val", choices=["val", "test"])
    parser.add_argument("--condition", default="pred", choices=["pred", "repaint"])
    parser.add_argument("--splits", default="eth,hotel,univ,zara1,zara2")
    parser.add_argument("--limit", type=int, default=60)
    parser.add_argument("--candidates", type=int, default=100)
    parser.add_argument("--subsets", type=int, nargs="+", default=[40, 60, 100])
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--name", default="selection_val")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    regs = load_registries()
    record = {**_record.header(), "part": args.part, "condition": args.condition, "limit": args.limit, "rows": []}
    for split in args.splits.split(","):
        record["rows"].append(run_split(split, args, regs))
        print(split, {c: round(float(v[0]), 4) for c, v in record["rows"][-1]["metrics"].items()}, flush=True)
    columns = record["rows"][0]["metrics"]
    record["average"] = {c: list(np.mean([r["metrics"][c] for r in record["rows"]], 0)) for c in columns}
    _record.write(args.name, record, markdown(record))


if __name__ == "__main__":
    main()
