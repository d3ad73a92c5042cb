"""Scene windows: 20-frame slices of a Social-GAN file (paper §V-A "Datasets").

A window is 20 consecutive distinct frame ids of one file (8 observed, the 8th
being the current frame, then 12 future frames), taken at stride 1 over the
file's sorted distinct frame ids. A window is only formed where the 19 gaps
between its frame ids all equal the file's frame step (the most common gap
between distinct frame ids, 10 on ETH/UCY): no window spans a jump over empty
frames. Its agents are the pedestrians present in all 20 frames, ordered by
id; windows with at least one such agent are kept (single-agent windows count).
This reproduces the paper's test windows (253/445/947/705/998) and agents per
window (1.44/2.69/25.70/3.34/5.92; Table I of the paper prints them to one decimal),
checked by ``tests/test_data_real.py``.
"""

from __future__ import annotations

from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np

from gftd_core.data.root import part_files
from gftd_core.data.sgan import read_sgan_file

OBS_LEN = 8
"""Observed frames per window, the current frame included (index ``CURRENT``)."""
PRED_LEN = 12
"""Predicted (future) frames per window."""
SEQ_LEN = OBS_LEN + PRED_LEN
CURRENT = OBS_LEN - 1
"""Index of the current frame within a window."""


@dataclass(eq=False)
class Window:
    """One scene window: ``traj`` ``(N, 20, 2)`` world metres of its ``N`` agents.

    ``scene`` is the source file name (``biwi_eth.txt``), ``frame`` the current
    frame id (the 8th of the window), ``frames`` the window's 20 frame ids and
    ``agent_ids`` ``(N,)`` the pedestrian ids, ascending. ``observed`` ``(N, 8)`` bool: the history
    frames a scene file gave (None: all of them, as in every ETH/UCY window).
    """

    scene: str
    frame: int
    agent_ids: np.ndarray
    traj: np.ndarray
    frames: np.ndarray
    observed: np.ndarray | None = None

    @property
    def n_agents(self) -> int:
        return int(self.agent_ids.shape[0])

    @property
    def seq(self) -> str:
        """The scene file's stem (``biwi_eth``), the harness's sequence name."""
        return Path(self.scene).stem

    @property
    def history(self) -> np.ndarray:
        """``(N, 8, 2)`` observed positions, the current frame last."""
        return self.traj[:, :OBS_LEN]

    @property
    def future(self) -> np.ndarray:
        """``(N, 12, 2)`` ground-truth future positions."""
        return self.traj[:, OBS_LEN:]


def frame_step(frames: np.ndarray) -> int:
    """The most common gap between sorted distinct frame ids (the smallest on ties)."""
    gaps = np.diff(frames)
    if gaps.size == 0:
        return 0
    values, counts = np.unique(gaps, return_counts=True)
    return int(values[np.argmax(counts)])


def windows_from_array(data: np.ndarray, scene: str) -> list[Window]:
    """Cut one file's ``(M, 4)`` rows ``frame ped x y`` into windows (see module doc).

    ``data`` must be free of duplicate ``(frame, ped)`` rows, as
    :func:`~gftd_core.data.sgan.read_sgan_file` guarantees.
    """
    frame_ids = np.round(data[:, 0]).astype(np.int64)
    frames = np.unique(frame_ids)
    if frames.size < SEQ_LEN:
        return []
    uneven = np.concatenate([[0], np.cumsum(np.diff(frames) != frame_step(frames))])
    even_start = (uneven[SEQ_LEN - 1 :] - uneven[: frames.size - SEQ_LEN + 1]) == 0
    starts, peds, rows = _full_tracks(np.searchsorted(frames, frame_ids), np.round(data[:, 1]).astype(np.int64))
    keep = even_start[starts]
    starts, peds, rows = starts[keep], peds[keep], rows[keep]
    order = np.lexsort((peds, starts))
    starts, peds, rows = starts[order], peds[order], rows[order]
    traj = data[:, 2:4][rows]
    firsts, bounds = np.unique(starts, return_index=True)
    bounds = np.append(bounds, starts.size)
    return [
        Window(
            scene=scene,
            frame=int(frames[s + CURRENT]),
            agent_ids=peds[a:b],
            traj=traj[a:b],
            frames=frames[s : s + SEQ_LEN],
        )
        for s, a, b in zip(firsts.tolist(), bounds[:-1].tolist(), bounds[1:].tolist(), strict=True)
    ]


def _full_tracks(frame_index: np.ndarray, peds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every (window start, ped) whose ped is seen at 20 consecutive frame indices.

    Returns the start frame indices, ped ids and ``(count, 20)`` row indices.
    """
    order = np.lexsort((frame_index, peds))
    fi, pi = frame_index[order], peds[order]
    if order.size < SEQ_LEN:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, np.zeros((0, SEQ_LEN), dtype=np.int64)
    head = np.arange(order.size - SEQ_LEN + 1)
    tail = head + SEQ_LEN - 1
    full = (pi[tail] == pi[head]) & (fi[tail] - fi[head] == SEQ_LEN - 1)
    head = head[full]
    rows = order[head[:, None] + np.arange(SEQ_LEN)]
    return fi[head], pi[head], rows


def load_file(path: str | PathLike[str]) -> list[Window]:
    """Read one Social-GAN file and cut it into windows named after the file."""
    path = Path(path)
    return windows_from_array(read_sgan_file(path), path.name)


def load_part(root: str | PathLike[str], split: str, part: str) -> list[Window]:
    """All windows of ``root/split/part/*.txt``, files in name order (:func:`part_files`)."""
    windows: list[Window] = []
    for path in part_files(root, split, part):
        windows.extend(load_file(path))
    return windows
