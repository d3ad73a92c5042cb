"""Padded batches of windows with per-agent transforms and edge features (paper §IV).

:func:`collate` pads a list of windows to the largest agent count, applies an
optional corruption to the observed history (never to the ground truth), and
derives from the (possibly corrupted) observation what a model may use: the
current position (``origin``), the heading (``angle``, from history and mask
only) and the edge features E at the current frame. :func:`bucket_batches`
groups windows of similar agent counts so that one 57-agent UNIV window does
not pad 63 small ones.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np
import torch
from torch import Tensor

from gftd_core.data.edges import edge_features
from gftd_core.data.transforms import facing_nearest, heading_from_history, to_local
from gftd_core.data.windows import CURRENT, OBS_LEN, SEQ_LEN, Window

Corruption = Callable[[Tensor, Tensor, torch.Generator], tuple[Tensor, Tensor]]
"""``(history (W, N, 8, 2), mask (W, N, 8), generator) -> (history, mask)``."""


@dataclass
class Batch:
    """Padded tensors of ``W`` windows with up to ``N`` agents.

    ``world`` ``(W, N, 20, 2)``: clean ground truth in metres (zeros on padding);
    ``history`` ``(W, N, 8, 2)``: the observation given to a model (corrupted
    if a corruption was applied; zero where ``history_mask`` is False);
    ``history_mask`` ``(W, N, 8)``; ``agent_mask`` ``(W, N)``; ``origin``
    ``(W, N, 2)`` the observed current position; ``angle`` ``(W, N)`` the heading
    from history and mask; ``edges`` ``(W, N, N, 6)``, computed from the agent frames when first read
    (once, in the frames the model samples in). ``windows`` are the source windows, in batch order.
    """

    world: Tensor
    history: Tensor
    history_mask: Tensor
    agent_mask: Tensor
    origin: Tensor
    angle: Tensor
    windows: list[Window]

    @cached_property
    def edges(self) -> Tensor:
        """``(W, N, N, 6)`` relative edge features of the agent frames (zeros on padding)."""
        return edge_features(self.origin, self.angle, self.agent_mask)

    @property
    def size(self) -> int:
        return int(self.agent_mask.shape[0])

    @property
    def max_agents(self) -> int:
        return int(self.agent_mask.shape[1])

    @property
    def future(self) -> Tensor:
        """``(W, N, 12, 2)`` ground-truth future in metres."""
        return self.world[:, :, OBS_LEN:]

    @property
    def scenes(self) -> list[str]:
        return [w.scene for w in self.windows]

    @property
    def frames(self) -> list[int]:
        """Current frame id of each window."""
        return [w.frame for w in self.windows]

    @property
    def agent_ids(self) -> list[np.ndarray]:
        return [w.agent_ids for w in self.windows]

    def local_history(self) -> Tensor:
        """``(W, N, 8, 2)`` observed history in each agent's own frame."""
        return to_local(self.history, self.origin, self.angle)

    def local_world(self) -> Tensor:
        """``(W, N, 20, 2)`` ground truth in each agent's frame (training targets)."""
        return to_local(self.world, self.origin, self.angle)

    def take(self, index: Tensor) -> Batch:
        """The windows ``index`` (1-D indices), in that order; the edge features are recomputed when read."""
        picked = index.tolist()
        return Batch(
            self.world[index], self.history[index], self.history_mask[index], self.agent_mask[index],
            self.origin[index], self.angle[index], [self.windows[i] for i in picked] if self.windows else [],
        )  # fmt: skip

    def reframed(self, origin: Tensor, angle: Tensor) -> Batch:
        """The same windows in other agent frames ``origin`` ``(W, N, 2)``, ``angle`` ``(W, N)``.

        The edge features follow the new frames; padding agents keep zeros.
        """
        real = self.agent_mask
        origin = origin * real.unsqueeze(-1).to(origin.dtype)
        angle = angle * real.to(angle.dtype)
        return replace(self, origin=origin, angle=angle)


def pad_windows(windows: Sequence[Window], dtype: torch.dtype = torch.float32) -> tuple[Tensor, Tensor]:
    """``(W, N, 20, 2)`` trajectories (zero padded) and ``(W, N)`` agent mask."""
    n_max = max((w.n_agents for w in windows), default=0)
    world = np.zeros((len(windows), n_max, SEQ_LEN, 2))
    mask = np.zeros((len(windows), n_max), dtype=bool)
    for row, window in enumerate(windows):
        world[row, : window.n_agents] = window.traj
        mask[row, : window.n_agents] = True
    return torch.from_numpy(world).to(dtype), torch.from_numpy(mask)


def apply_corruption(
    history: Tensor,
    mask: Tensor,
    corruption: Corruption | Sequence[Corruption] | None,
    generator: torch.Generator | None,
) -> tuple[Tensor, Tensor]:
    """Apply one corruption or a sequence of them, in order, then zero unobserved frames."""
    if corruption is not None:
        chain = list(corruption) if isinstance(corruption, Sequence) else [corruption]
        generator = generator if generator is not None else torch.Generator().manual_seed(0)
        for corrupt in chain:
            history, mask = corrupt(history, mask, generator)
    return history * mask.unsqueeze(-1).to(history.dtype), mask


def collate(
    windows: Sequence[Window],
    corruption: Corruption | Sequence[Corruption] | None = None,
    generator: torch.Generator | None = None,
    seeds: Sequence[int] | None = None,
    dtype: torch.dtype = torch.float32,
) -> Batch:
    """Pad ``windows`` into a :class:`Batch`, corrupting the observed history if asked.

    With ``seeds`` (one per window) each window is corrupted with its own
    generator ``torch.Generator().manual_seed(seed)``, so its corruption does not
    depend on which other windows share the batch; otherwise the whole padded
    batch is corrupted with ``generator`` (seed 0 when None).
    """
    windows = list(windows)
    world, agent_mask = pad_windows(windows, dtype)
    clean = world[:, :, :OBS_LEN]
    hmask = observed_mask(windows, agent_mask)
    if corruption is not None and seeds is not None:
        history, hmask = _corrupt_per_window(clean, hmask, windows, corruption, seeds)
    else:
        history, hmask = apply_corruption(clean.clone(), hmask, corruption, generator)
    history, hmask = history * agent_mask[..., None, None], hmask & agent_mask.unsqueeze(-1)
    origin = history[:, :, CURRENT]
    angle = facing_nearest(heading_from_history(history, hmask), history, hmask, agent_mask) * agent_mask.to(dtype)
    return Batch(world, history, hmask, agent_mask, origin, angle, windows)


def observed_mask(windows: Sequence[Window], agent_mask: Tensor) -> Tensor:
    """``(W, N, 8)``: each window's ``observed`` frames (all of a real agent's where None), padding False."""
    hmask = agent_mask.unsqueeze(-1).expand(*agent_mask.shape, OBS_LEN).clone()
    for row, window in enumerate(windows):
        if window.observed is not None:
            hmask[row, : window.n_agents] = torch.from_numpy(np.asarray(window.observed, dtype=bool))
    return hmask


def _corrupt_per_window(
    clean: Tensor,
    hmask: Tensor,
    windows: list[Window],
    corruption: Corruption | Sequence[Corruption],
    seeds: Sequence[int],
) -> tuple[Tensor, Tensor]:
    if len(seeds) != len(windows):
        raise ValueError(f"collate: {len(seeds)} seeds for {len(windows)} windows")
    history, mask = clean.clone(), hmask.clone()
    for row, (window, seed) in enumerate(zip(windows, seeds, strict=True)):
        n = window.n_agents
        gen = torch.Generator().manual_seed(int(seed))
        h, m = apply_corruption(clean[row : row + 1, :n].clone(), hmask[row : row + 1, :n].clone(), corruption, gen)
        history[row, :n], mask[row, :n] = h[0], m[0]
    return history, mask


def bucket_batches(
    windows: Sequence[Window],
    batch_size: int,
    shuffle: bool = False,
    generator: torch.Generator | None = None,
    max_agents: int | None = None,
) -> list[list[int]]:
    """Group window indices into batches of similar agent count.

    Windows are sorted by agent count (stable; randomly permuted first when
    ``shuffle``) and cut into chunks of at most ``batch_size`` windows and, when
    ``max_agents`` is set, at most ``max_agents`` padded agent slots
    (``len(chunk) * largest N``; a single window always fits). With ``shuffle``
    the chunk order is permuted too. Returns lists of indices into ``windows``.
    """
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    order = np.arange(len(windows))
    if shuffle:
        order = torch.randperm(len(windows), generator=generator).numpy()
    counts = np.array([windows[i].n_agents for i in order], dtype=np.int64)
    order = order[np.argsort(counts, kind="stable")]
    chunks: list[list[int]] = []
    current: list[int] = []
    for index in order.tolist():
        n = windows[index].n_agents  # ascending, so n is the chunk's largest count
        if current and (len(current) >= batch_size or (max_agents is not None and (len(current) + 1) * n > max_agents)):
            chunks.append(current)
            current = []
        current.append(index)
    if current:
        chunks.append(current)
    if shuffle and len(chunks) > 1:
        chunks = [chunks[i] for i in torch.randperm(len(chunks), generator=generator).tolist()]
    return chunks
