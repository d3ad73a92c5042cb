"""An animated GIF of a scene: the history, then the K samples unrolling one future frame at a time.

The frames are :func:`~gftd_core.predict.plotting.scene_plot`'s figure (same convention, same
guidance drawings, the limits of the full futures) with the first ``j`` future frames shown,
``j = 0 .. F``: F + 1 frames, the first the history alone. Written with matplotlib's
``PillowWriter`` (Pillow is a matplotlib dependency).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from gftd_core.predict.export import atomic_write
from gftd_core.predict.plotting import scene_plot

FPS = 2.5
"""Animation frames per second: real time at the data's 0.4 s per frame."""


def animate(
    path: Path,
    history: np.ndarray,
    mask: np.ndarray,
    futures: np.ndarray,
    agent_ids: np.ndarray,
    goals: Mapping[int, tuple[float, float]] | None = None,
    truth: np.ndarray | None = None,
    title: str = "",
    guidance: Sequence[Any] = (),
    fps: float = FPS,
) -> Path:
    """Write the GIF of ``futures`` (K, N, F, 2) unrolling after ``history`` (N, H, 2) to ``path``: F + 1 frames.

    The arguments are :func:`~gftd_core.predict.plotting.plot_scene`'s, plus ``fps``.
    """
    from matplotlib.animation import FuncAnimation, PillowWriter

    plot = scene_plot(history, mask, futures, agent_ids, goals, truth, title, guidance)
    movie = FuncAnimation(plot.figure, plot.show, frames=range(plot.frames + 1), blit=False, repeat=False)
    return atomic_write(Path(path), lambda tmp: movie.save(tmp, writer=PillowWriter(fps=fps)))
