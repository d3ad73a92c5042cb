"""Matplotlib figures of a scene: history, sampled futures, goals, ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_scene(
    path: Path,
    history: np.ndarray,
    mask: np.ndarray,
    futures: np.ndarray,
    agent_ids: np.ndarray,
    goals: dict[int, tuple[float, float]] | None = None,
    truth: np.ndarray | None = None,
    title: str = "",
) -> Path:
    """Write a PNG of ``history`` (N, 8, 2), ``futures`` (K, N, 12, 2) and ``truth`` (N, 12, 2)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    colours = plt.get_cmap("tab10")
    for i, agent in enumerate(agent_ids):
        c = colours(i % 10)
        obs = history[i][mask[i]]
        start = obs[-1]
        for k in range(futures.shape[0]):
            path_k = np.vstack([start, futures[k, i]])
            ax.plot(path_k[:, 0], path_k[:, 1], color=c, alpha=0.25, lw=0.8)
        ax.plot(obs[:, 0], obs[:, 1], "o-", color=c, ms=3, lw=2, label=f"agent {agent}")
        if truth is not None:
            gt = np.vstack([start, truth[i]])
            ax.plot(gt[:, 0], gt[:, 1], "--", color="red", lw=1.2)
        if goals and int(agent) in goals:
            ax.plot(*goals[int(agent)], marker="*", color=c, ms=16, mec="black")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(
        title or "history (dots), sampled futures (thin), ground truth (red dashed), goals (stars)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path)
    plt.close(fig)
    return path
