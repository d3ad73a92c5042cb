"""Unconditional samples of the bundled models, decoded to metres: do they look like walking?

    python benchmarks/unconditional.py

For each split, samples the model without guidance on the scene layouts
(edges) of 24 val windows, 4 samples each, and compares speed and
acceleration statistics with the ground truth of the same windows; writes
``benchmarks/results/unconditional.{json,md,png}``.
"""

from __future__ import annotations

import _record
import numpy as np
import torch

from gftd_core.data.batching import collate
from gftd_core.data.root import SPLITS
from gftd_core.host.loading import load_registries
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.predictor import DiffusionPredictor

DT = 0.4


def motion_stats(traj: torch.Tensor, mask: torch.Tensor) -> dict[str, float]:
    """Speed (m/s) and acceleration (m/s²) statistics of ``(..., N, 20, 2)`` trajectories."""
    vel = torch.diff(traj, dim=-2) / DT
    speed = vel.norm(dim=-1)[mask]
    acc = (torch.diff(vel, dim=-2) / DT).norm(dim=-1)[mask]
    return {
        "speed_mean": float(speed.mean()),
        "speed_p95": float(speed.quantile(0.95)),
        "acc_mean": float(acc.mean()),
        "acc_p95": float(acc.quantile(0.95)),
    }


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    torch.set_num_threads(1)
    regs = load_registries()
    fig, axes = plt.subplots(1, 5, figsize=(20, 4.4), dpi=100)
    rows = {}
    for ax, split in zip(axes, SPLITS, strict=True):
        model, _ = load_model(split, regs)
        windows = regs.dataset.create("eth_ucy", root=_record.data_root(), split=split).windows("val")
        chosen = [windows[i] for i in np.random.default_rng(0).choice(len(windows), 24, replace=False)]
        batch = collate(sorted(chosen, key=lambda w: w.n_agents)[:20])
        world, _ = DiffusionPredictor(model).sample(batch, 4, torch.Generator().manual_seed(0))
        mask = batch.agent_mask[:, None].expand(-1, 4, -1)
        rows[split] = {
            "samples": motion_stats(world, mask),
            "ground_truth": motion_stats(batch.world, batch.agent_mask),
        }
        for k in range(min(6, batch.size)):
            for n in range(int(batch.agent_mask[k].sum())):
                traj = world[k, 0, n] - world[k, 0, n, 7]
                ax.plot(traj[:8, 0], traj[:8, 1], color="tab:blue", lw=1)
                ax.plot(traj[7:, 0], traj[7:, 1], color="tab:orange", lw=1)
        s = rows[split]["samples"]
        ax.set_title(f"{split}: {s['speed_mean']:.2f} m/s mean, p95 {s['speed_p95']:.2f}", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
    fig.suptitle("Unconditional samples (centred at the current frame): past blue, future orange")
    fig.tight_layout()
    _record.RESULTS.mkdir(exist_ok=True)
    fig.savefig(_record.RESULTS / "unconditional.png")
    md = [
        "# Unconditional samples",
        "",
        "| split | speed mean / p95 (m/s) samples | ground truth | accel. mean / p95 (m/s²) samples | ground truth |",
        "|---|---|---|---|---|",
    ]
    for split, r in rows.items():
        s, g = r["samples"], r["ground_truth"]
        md.append(
            f"| {split} | {s['speed_mean']:.2f} / {s['speed_p95']:.2f} | {g['speed_mean']:.2f} / "
            f"{g['speed_p95']:.2f} | {s['acc_mean']:.2f} / {s['acc_p95']:.2f} | {g['acc_mean']:.2f} / "
            f"{g['acc_p95']:.2f} |"
        )
    print(_record.write("unconditional", {**_record.header(), "rows": rows}, "\n".join(md) + "\n"))
    print("\n".join(md))


if __name__ == "__main__":
    main()
