"""Per-agent normalisation (paper §IV "Data Representation").

Each agent's trajectory is expressed in its own frame: translated so that its
current position (frame index 7) is the origin and rotated so that +x points
along its current heading. The heading is computed from the observed history
only (frames 0..7, honouring a missing-frame mask), never from the future:

1. Walk back over the displacements between consecutive *available* history
   frames, most recent first; the first whose length exceeds
   :data:`HEADING_THRESHOLD` (0.05 m, i.e. 0.125 m/s over one 0.4 s step, well
   below walking speed and above annotation jitter) gives the heading.
2. Standing agents (no such displacement): the longest available displacement.
3. No displacement at all (one available frame, or exactly still): angle 0 here;
   :func:`facing_nearest` gives such an agent in a scene the direction of its nearest
   neighbour instead, so that no heading is tied to the world frame's +x (a rotated scene
   then gives rotated predictions).

:func:`to_local` and :func:`to_world` are exact inverses, differentiable in
every argument and broadcast over leading dimensions.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from gftd_core.host.errors import ParameterError

HEADING_THRESHOLD = 0.05
"""Minimum displacement length (metres) that defines a heading."""


def rotate(vectors: Tensor, angle: Tensor) -> Tensor:
    """Rotate ``(..., 2)`` vectors counter-clockwise by ``angle`` ``(...)`` radians."""
    c, s = torch.cos(angle), torch.sin(angle)
    x, y = vectors[..., 0], vectors[..., 1]
    return torch.stack((c * x - s * y, s * x + c * y), dim=-1)


def _check_frame_args(fn: str, points: object, origin: object, angle: object) -> None:
    """A one-line :class:`ParameterError` for arguments not shaped ``(..., T, 2)``, ``(..., 2)``, ``(...)``."""
    for label, value, ndim in (("points", points, 2), ("origin", origin, 1), ("angle", angle, 0)):
        if not isinstance(value, Tensor) or value.ndim < ndim or (ndim and value.shape[-1] != 2):
            shape = tuple(value.shape) if isinstance(value, Tensor) else type(value).__name__
            want = {2: "(..., T, 2)", 1: "(..., 2)", 0: "(...)"}[ndim]
            raise ParameterError(f"{fn}: {label} must be a tensor {want}, got {shape}")


def to_local(world: Tensor, origin: Tensor, angle: Tensor) -> Tensor:
    """World ``(..., T, 2)`` -> agent frame: ``R(-angle) (world - origin)``.

    ``origin`` is ``(..., 2)`` and ``angle`` ``(...)``, one per trajectory.
    """
    _check_frame_args("to_local", world, origin, angle)
    return rotate(world - origin.unsqueeze(-2), -angle.unsqueeze(-1))


def to_world(local: Tensor, origin: Tensor, angle: Tensor) -> Tensor:
    """Agent frame ``(..., T, 2)`` -> world: ``R(angle) local + origin`` (inverse of :func:`to_local`)."""
    _check_frame_args("to_world", local, origin, angle)
    return rotate(local, angle.unsqueeze(-1)) + origin.unsqueeze(-2)


def wrap_angle(angle: Tensor) -> Tensor:
    """Wrap angles to ``[-pi, pi)``."""
    return torch.remainder(angle + math.pi, 2 * math.pi) - math.pi


def _previous_available(mask: Tensor) -> Tensor:
    """Index of the latest available frame strictly before each frame (-1 if none)."""
    steps = mask.shape[-1]
    index = torch.arange(steps, device=mask.device).expand(mask.shape)
    latest = torch.cummax(torch.where(mask, index, torch.full_like(index, -1)), dim=-1).values
    none = torch.full_like(latest[..., :1], -1)
    return torch.cat((none, latest[..., :-1]), dim=-1)


def _steps(history: Tensor, mask: Tensor) -> tuple[Tensor, Tensor]:
    """Each frame's displacement from the previous available frame, and where it is defined."""
    prev = _previous_available(mask)
    prev_pos = torch.gather(history, -2, prev.clamp_min(0).unsqueeze(-1).expand(history.shape))
    return history - prev_pos, mask & (prev >= 0)


def heading_from_history(history: Tensor, mask: Tensor | None = None, threshold: float = HEADING_THRESHOLD) -> Tensor:
    """Heading angle ``(...)`` of each agent from its observed ``(..., H, 2)`` history.

    ``mask`` ``(..., H)`` is ``True`` where a frame is observed (default: all).
    See the module docstring for the rule; the last frame is the current one.
    """
    if mask is None:
        mask = torch.ones(history.shape[:-1], dtype=torch.bool, device=history.device)
    mask = mask.bool()
    disp, valid = _steps(history, mask)
    length = torch.linalg.vector_norm(disp.detach(), dim=-1)
    index = torch.arange(mask.shape[-1], device=mask.device).expand(mask.shape)
    recent = torch.where(valid & (length > threshold), index, torch.full_like(index, -1)).max(dim=-1).values
    longest_len, longest = torch.where(valid, length, torch.full_like(length, -1.0)).max(dim=-1)
    chosen = torch.where(recent >= 0, recent, longest)
    usable = (recent >= 0) | (longest_len > 0)
    d = torch.gather(disp, -2, chosen[..., None, None].expand(*chosen.shape, 1, 2)).squeeze(-2)
    d = torch.where(usable.unsqueeze(-1), d, torch.tensor([1.0, 0.0], dtype=d.dtype, device=d.device))
    return torch.atan2(d[..., 1], d[..., 0])


def still(history: Tensor, mask: Tensor) -> Tensor:
    """``(...)`` bool: agents with no nonzero displacement between available history frames."""
    disp, valid = _steps(history, mask)
    return ~(valid & (disp.detach().abs().sum(-1) > 0)).any(dim=-1)


def facing_nearest(angle: Tensor, history: Tensor, mask: Tensor, agent_mask: Tensor) -> Tensor:
    """``angle`` ``(W, N)`` with each :func:`still` agent turned towards its nearest other agent.

    ``history`` ``(W, N, H, 2)``, ``mask`` ``(W, N, H)``, ``agent_mask`` ``(W, N)``; the current
    position is the last frame. A still agent alone in its window keeps its angle.
    """
    origin = history[..., -1, :].detach()
    rel = origin.unsqueeze(-3) - origin.unsqueeze(-2)  # [w, i, j] = p_j - p_i
    dist = torch.linalg.vector_norm(rel, dim=-1)
    others = agent_mask.unsqueeze(-2) & ~torch.eye(dist.shape[-1], dtype=torch.bool, device=dist.device)
    dist = torch.where(others, dist, torch.full_like(dist, math.inf))
    nearest = dist.argmin(dim=-1, keepdim=True)
    d = torch.gather(rel, -2, nearest.unsqueeze(-1).expand(*nearest.shape, 2)).squeeze(-2)
    turn = still(history, mask) & agent_mask & torch.isfinite(dist.min(dim=-1).values)
    return torch.where(turn, torch.atan2(d[..., 1], d[..., 0]), angle)
