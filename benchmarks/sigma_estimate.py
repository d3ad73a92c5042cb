"""Auto-σ of ``gauss``: how well :func:`estimate_noise_std` recovers the sensor noise on real inputs.

The inputs are the noisy-history benchmark inputs of paper §V-C: the ``val``
windows of all five ETH/UCY leave-one-out splits, corrupted through
``collate(windows, corruption, seeds=...)`` with the registered ``noise``
corruption (i.i.d. N(0, σ²) on every observed frame) at each true σ. For each
window the estimator gives one σ̂; we report the mean and median over windows,
per split and pooled, both raw (``motion_std=0``: the residual of the
quadratic fits alone) and as the ``gauss`` term uses it (the default
``motion_std``, removed in quadrature). No floor is applied here, so a raw
estimate at σ = 0 shows the natural non-quadratic motion.

Writes ``benchmarks/results/sigma_estimate.json`` and ``sigma_estimate.md``.
Usage: ``python benchmarks/sigma_estimate.py [--data-root DIR] [--sigmas 0 0.05 0.1 0.15]``.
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

from gftd_core.data.batching import Corruption, collate
from gftd_core.data.frames import MOTION_STD, estimate_noise_std
from gftd_core.data.root import SPLITS, resolve_data_root
from gftd_core.data.windows import Window, load_part
from gftd_core.host.loading import load_registries

HERE = Path(__file__).resolve().parent
DEFAULT_ROOT = HERE.parent.parent / "shared" / "data" / "eth_ucy"
VARIANTS = {"raw": 0.0, "corrected": MOTION_STD}


def estimates(windows: list[Window], corruption: Corruption) -> dict[str, torch.Tensor]:
    """Per-window σ̂ ``(W,)`` of each variant for ``windows`` corrupted (seed = window index)."""
    batch = collate(windows, corruption, seeds=list(range(len(windows))), dtype=torch.float64)
    return {
        name: estimate_noise_std(batch.history, batch.history_mask, floor=0.0, motion_std=motion)
        for name, motion in VARIANTS.items()
    }


def summary(values: torch.Tensor) -> dict[str, float]:
    """Mean, median and window count of per-window estimates."""
    return {"mean": float(values.mean()), "median": float(values.median()), "windows": int(values.numel())}


def run(root: Path, sigmas: list[float], part: str) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """``results[variant][sigma][split or "pooled"]`` -> summary."""
    per: dict[str, dict[str, dict[str, torch.Tensor]]] = {v: {} for v in VARIANTS}
    parts = {split: load_part(root, split, part) for split in SPLITS}
    registry = load_registries().corruption
    for sigma in sigmas:
        corruption = registry.create("noise", sigma=sigma)
        for split, windows in parts.items():
            for variant, values in estimates(windows, corruption).items():
                per[variant].setdefault(f"{sigma:g}", {})[split] = values
    return {
        variant: {sigma: _summaries(by_split) for sigma, by_split in by_sigma.items()}
        for variant, by_sigma in per.items()
    }


def _summaries(by_split: dict[str, torch.Tensor]) -> dict[str, dict[str, float]]:
    pooled = torch.cat(list(by_split.values()))
    return {**{split: summary(v) for split, v in by_split.items()}, "pooled": summary(pooled)}


def markdown(record: dict) -> str:
    """The results as Markdown tables (pooled, then per-split medians)."""
    res = record["results"]
    lines = [
        "# gauss auto-σ: estimate_noise_std on noisy ETH/UCY val histories",
        "",
        f"Command: `{record['command']}`  ",
        f"Machine: {record['machine']['platform']}, {record['machine']['cpu_count']} CPUs  ",
        f"Date: {record['date']} ({record['seconds']:.1f} s); data root: {record['data_root']}",
        "",
        f"Val windows of all five splits corrupted by `noise` at each true σ; one σ̂ per window, no floor. "
        f"Raw: quadratic-fit residual only; corrected: minus MOTION_STD = {MOTION_STD} m in quadrature "
        "(what `gauss` uses).",
        "",
        "| true σ (m) | raw mean | raw median | corrected mean | corrected median | corrected median / σ |",
        "|---|---|---|---|---|---|",
    ]
    for sigma in res["raw"]:
        raw, cor = res["raw"][sigma]["pooled"], res["corrected"][sigma]["pooled"]
        ratio = f"{cor['median'] / float(sigma):.3f}" if float(sigma) > 0 else "n/a"
        cells = [raw["mean"], raw["median"], cor["mean"], cor["median"]]
        lines.append(f"| {sigma} | " + " | ".join(f"{c:.4f}" for c in cells) + f" | {ratio} |")
    lines += [
        "",
        "Per split, raw / corrected median (m):",
        "",
        "| true σ | " + " | ".join(SPLITS) + " |",
        "|---|" + "---|" * len(SPLITS),
    ]
    for sigma in res["raw"]:
        raw, cor = res["raw"][sigma], res["corrected"][sigma]
        cells = [f"{raw[s]['median']:.4f} / {cor[s]['median']:.4f}" for s in SPLITS]
        lines.append(f"| {sigma} | " + " | ".join(cells) + " |")
    windows = {s: res["raw"][next(iter(res["raw"]))][s]["windows"] for s in SPLITS}
    lines += ["", "Windows: " + ", ".join(f"{s} {n}" for s, n in windows.items())]
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data-root", default=None, help="ETH/UCY root (else GFTD_DATA_ROOT)")
    parser.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.05, 0.10, 0.15])
    parser.add_argument("--part", default="val", choices=["train", "val", "test"])
    parser.add_argument("--out-dir", default=str(HERE / "results"))
    args = parser.parse_args()
    explicit = args.data_root or (None if os.environ.get("GFTD_DATA_ROOT") else DEFAULT_ROOT)
    root = resolve_data_root(explicit)
    start = time.perf_counter()
    results = run(root, args.sigmas, args.part)
    record = {
        "command": " ".join([Path(sys.executable).name, *sys.argv]),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "torch": torch.__version__},
        "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "seconds": time.perf_counter() - start,
        "data_root": str(root),
        "part": args.part,
        "motion_std": MOTION_STD,
        "metrics": "results[variant][true sigma][split or pooled]: mean, median, count of window sigma-hats",
        "results": results,
    }
    out = Path(args.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sigma_estimate.json").write_text(json.dumps(record, indent=2) + "\n")
    text = markdown(record)
    (out / "sigma_estimate.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
