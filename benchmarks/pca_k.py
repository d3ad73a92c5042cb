"""PCA latent size: reconstruction error on val for several k (paper §III-E; k is ours to choose).

For each split, fits :class:`~gftd_core.data.pca.TrajectoryPCA` on the train
part's normalised full trajectories (every agent of every window) and reports,
on the val part, the encode->decode error in metres: history ADE (frames 0..7),
history "FDE" (frame 0, the oldest observation), future ADE (frames 8..19),
future FDE (frame 19) and the 95th percentile of the per-agent future ADE.
Writes ``benchmarks/results/pca_k.json`` and ``pca_k.md``.

Usage: ``python benchmarks/pca_k.py [--data-root DIR] [--ks 4 6 8 10 12 16]``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import sys
import time
from pathlib import Path

import torch

from gftd_core.data.pca import TrajectoryPCA, local_trajectories
from gftd_core.data.root import SPLITS, resolve_data_root
from gftd_core.data.windows import OBS_LEN, load_part

HERE = Path(__file__).resolve().parent
DEFAULT_ROOT = HERE.parent.parent / "shared" / "data" / "eth_ucy"


def recon_errors(pca: TrajectoryPCA, local: torch.Tensor) -> dict[str, float]:
    err = torch.linalg.vector_norm(pca.decode(pca.encode(local)) - local, dim=-1)  # (M, 20)
    hist, fut = err[:, :OBS_LEN], err[:, OBS_LEN:]
    return {
        "hist_ade": float(hist.mean()),
        "hist_fde": float(hist[:, 0].mean()),
        "fut_ade": float(fut.mean()),
        "fut_fde": float(fut[:, -1].mean()),
        "fut_ade_p95": float(torch.quantile(fut.mean(dim=1), 0.95)),
    }


def run_split(root: Path, split: str, ks: list[int]) -> dict[str, dict[str, float]]:
    train = local_trajectories(load_part(root, split, "train"))
    val = local_trajectories(load_part(root, split, "val"))
    out = {}
    for k in ks:
        pca = TrajectoryPCA.fit(train, k)
        row = recon_errors(pca, val)
        row["explained"] = float(pca.explained.sum()) if pca.explained is not None else float("nan")
        out[str(k)] = row
    return out


def markdown(results: dict[str, dict[str, dict[str, float]]], ks: list[int]) -> str:
    lines = [
        "# PCA reconstruction error on val (metres), fit on train",
        "",
        "Each cell: history ADE / future ADE / future FDE. Trajectories normalised per agent (§IV).",
        "",
        "| k | " + " | ".join(SPLITS) + " | mean fut ADE | max fut FDE | explained var (eth) |",
        "|---|" + "---|" * (len(SPLITS) + 3),
    ]
    for k in ks:
        cells = [results[s][str(k)] for s in SPLITS]
        row = " | ".join(f"{c['hist_ade']:.4f} / {c['fut_ade']:.4f} / {c['fut_fde']:.4f}" for c in cells)
        mean_fut = sum(c["fut_ade"] for c in cells) / len(cells)
        max_fde = max(c["fut_fde"] for c in cells)
        lines.append(f"| {k} | {row} | {mean_fut:.4f} | {max_fde:.4f} | {cells[0]['explained']:.5f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", default=None)
    parser.add_argument("--ks", type=int, nargs="+", default=[4, 6, 8, 10, 12, 16])
    parser.add_argument("--out-dir", default=str(HERE / "results"))
    args = parser.parse_args()
    explicit = args.data_root or (None if os.environ.get("GFTD_DATA_ROOT") else DEFAULT_ROOT)
    root = resolve_data_root(explicit)
    start = time.perf_counter()
    results = {split: run_split(root, split, args.ks) for split in SPLITS}
    record = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "seconds": time.perf_counter() - start,
        "metrics": "per split, per k: hist_ade, hist_fde (frame 0), fut_ade, fut_fde, fut_ade_p95, explained",
        "results": results,
    }
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pca_k.json").write_text(json.dumps(record, indent=2) + "\n")
    (out / "pca_k.md").write_text(markdown(results, args.ks))
    print(markdown(results, args.ks))


if __name__ == "__main__":
    main()
