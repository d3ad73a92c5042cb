"""History corruptions for the robustness studies (paper §V-C noisy history, §V-D incomplete history).

A corruption is called as ``corruption(history, mask, generator) -> (history, mask)``
with ``history`` ``(W, N, 8, 2)`` observed positions in metres and ``mask``
``(W, N, 8)`` (True where observed; padding agents are all False). It only
ever sees the observed history, so it cannot touch the future. Results are
deterministic given the generator's state; inputs are not modified in place.

- :class:`Noise`: i.i.d. Gaussian ``N(0, sigma^2)`` noise in metres on both
  coordinates of every observed frame, the current frame (index 7) included,
  so the origin and heading a model derives are noisy too (the paper perturbs
  "the observed history trajectories"; we read that as all of them).
- :class:`MissingFrames`: for every agent, ``round(ratio * 8)`` (half rounded
  up) of its observed frames are removed uniformly at random, the current
  frame never (paper: "ensuring that the current frame is always retained").
  With 8 frames at most 7 can go; 25/50/75 % remove 2/4/6 frames. If an agent
  has fewer removable observed frames, all of them are removed. Removed frames
  are zeroed as well as masked, so a model that ignores the mask cannot
  read the true positions.
"""

from __future__ import annotations

import math

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.plugin import check_params

HISTORY_FRAMES = 8
CURRENT = HISTORY_FRAMES - 1


class NoiseParams(BaseModel):
    """Parameters of ``noise``: standard deviation in metres."""

    model_config = ConfigDict(extra="forbid")

    sigma: float = Field(default=0.05, ge=0.0, le=10.0, description="noise std in metres")


class MissingParams(BaseModel):
    """Parameters of ``missing``: fraction of the 8 history frames to remove (current kept)."""

    model_config = ConfigDict(extra="forbid")

    ratio: float = Field(default=0.25, ge=0.0, le=0.875, description="fraction of 8 frames removed; at most 7/8")


def _draw(shape: torch.Size, generator: torch.Generator, kind: str, device: torch.device) -> Tensor:
    gen_device = generator.device
    fn = torch.randn if kind == "normal" else torch.rand
    return fn(shape, generator=generator, device=gen_device, dtype=torch.float64).to(device)


class Noise:
    """Add i.i.d. Gaussian noise of ``sigma`` metres to every observed history frame."""

    name = "noise"

    def __init__(self, sigma: float = 0.05) -> None:
        self.sigma = float(check_params(NoiseParams, "corruption 'noise'", sigma=sigma).sigma)

    def __call__(self, history: Tensor, mask: Tensor, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        noise = _draw(history.shape, generator, "normal", history.device).to(history.dtype)
        noisy = history + self.sigma * noise * mask.unsqueeze(-1).to(history.dtype)
        return noisy, mask.clone()

    def __repr__(self) -> str:
        return f"Noise(sigma={self.sigma})"


class MissingFrames:
    """Remove ``round(ratio * 8)`` random observed frames per agent, never the current one."""

    name = "missing"

    def __init__(self, ratio: float = 0.25) -> None:
        self.ratio = float(check_params(MissingParams, "corruption 'missing'", ratio=ratio).ratio)
        self.count = math.floor(self.ratio * HISTORY_FRAMES + 0.5)

    def __call__(self, history: Tensor, mask: Tensor, generator: torch.Generator) -> tuple[Tensor, Tensor]:
        if history.shape[-2] != HISTORY_FRAMES:
            raise ValueError(f"missing: expected {HISTORY_FRAMES} history frames, got {history.shape[-2]}")
        mask = mask.bool()
        score = _draw(mask.shape, generator, "uniform", mask.device)
        removable = mask.clone()
        removable[..., CURRENT] = False
        score = torch.where(removable, score, torch.full_like(score, 2.0))
        rank = score.argsort(dim=-1).argsort(dim=-1)  # 0 = smallest score
        drop = removable & (rank < self.count)
        kept = mask & ~drop
        return history * kept.unsqueeze(-1).to(history.dtype), kept

    def __repr__(self) -> str:
        return f"MissingFrames(ratio={self.ratio})"
