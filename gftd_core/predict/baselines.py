"""Reference predictors that need no training (context for paper §V-B tables).

:class:`ConstantVelocity` extrapolates each agent with the velocity between
its last two *available* observed frames (honouring the missing-frame mask),
from its last available position; an agent with one available frame stands
still. It is deterministic: the K samples are identical copies.
"""

from __future__ import annotations

import torch
from torch import Tensor

from gftd_core.data.batching import Batch
from gftd_core.data.windows import CURRENT, PRED_LEN


def constant_velocity(history: Tensor, mask: Tensor, steps: int = PRED_LEN) -> Tensor:
    """``(..., steps, 2)`` constant-velocity future from ``(..., H, 2)`` history and ``(..., H)`` mask.

    Future step ``s`` (1-based) lies ``H - 1 - last + s`` frames after the last
    available frame ``last``.
    """
    mask = mask.bool()
    frames = history.shape[-2]
    index = torch.arange(frames, device=history.device).expand(mask.shape)
    none = torch.full_like(index, -1)
    last = torch.where(mask, index, none).max(dim=-1).values
    prev = torch.where(mask & (index < last.unsqueeze(-1)), index, none).max(dim=-1).values

    def at(i: Tensor) -> Tensor:
        return torch.gather(history, -2, i.clamp_min(0)[..., None, None].expand(*i.shape, 1, 2)).squeeze(-2)

    p_last, p_prev = at(last), at(prev)
    gap = (last - prev).clamp_min(1).unsqueeze(-1).to(history.dtype)
    velocity = torch.where((prev >= 0).unsqueeze(-1), (p_last - p_prev) / gap, torch.zeros_like(p_last))
    ahead = (frames - 1 - last).unsqueeze(-1) + torch.arange(1, steps + 1, device=history.device)
    return p_last.unsqueeze(-2) + ahead.unsqueeze(-1).to(history.dtype) * velocity.unsqueeze(-2)


class ConstantVelocity:
    """Constant-velocity baseline: velocity from the last two available observed frames."""

    name = "cv"

    def predict(self, batch: Batch, samples: int, generator: torch.Generator | None = None) -> Tensor:
        """``(W, K, N, 12, 2)`` world-metre futures (K identical copies)."""
        assert batch.history.shape[-2] == CURRENT + 1
        future = constant_velocity(batch.history, batch.history_mask, PRED_LEN)
        future = future * batch.agent_mask[..., None, None].to(future.dtype)
        w, n = batch.agent_mask.shape
        return future.unsqueeze(1).expand(w, samples, n, PRED_LEN, 2).clone()
