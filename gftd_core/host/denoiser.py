"""The denoiser contract: an ε-prediction network ``(z_t, t, cond) -> ε``.

Shapes: ``z_t`` is ``(B, N, D)`` with ``B = windows × samples`` (window-major:
row ``b`` is window ``b // samples``, sample ``b % samples``), ``N`` agents
(padded) and ``D`` the latent size; ``t`` is ``(B,)`` long trained timesteps.
``cond`` is whatever :meth:`Denoiser.prepare` returned for the batch: work
that depends only on the scene (edge features E, masks) is done there once
per window, never once per step. Rows must not interact: the output of row
``b`` depends only on ``z_t[b]``, ``t[b]`` and its window's context.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from torch import Tensor, nn


@dataclass
class SceneContext:
    """Per-window conditioning of the denoiser (paper: E is the only condition).

    ``edges``: ``(W, N, N, F)`` edge features at the current frame;
    ``mask``: ``(W, N)`` bool, ``True`` for real (non-padding) agents.
    """

    edges: Tensor
    mask: Tensor
    extras: dict[str, Tensor] = field(default_factory=dict)

    @property
    def windows(self) -> int:
        return int(self.mask.shape[0])


class Denoiser(nn.Module, ABC):
    """Abstract ε-prediction denoiser; plugins subclass it and register a factory."""

    latent_dim: int

    @property
    def interaction_radius(self) -> float | None:
        """Metres beyond which agents do not see each other (None: every pair does)."""
        return None

    def prepare(self, context: SceneContext, samples: int) -> Any:
        """Step-independent work for ``samples`` rows per window (default: none)."""
        return (context, samples)

    @abstractmethod
    def forward(self, z_t: Tensor, t: Tensor, cond: Any) -> Tensor:
        """Predict the noise ε in ``z_t`` at timesteps ``t``; same shape as ``z_t``."""

    def forward_fast_jacobian(self, z_t: Tensor, t: Tensor, cond: Any) -> Tensor:
        """:meth:`forward`'s values through a graph whose Jacobian ∂ε/∂z_t may be a cheaper approximation.

        The guided sampler calls it where guidance differentiates through the denoiser (Alg. 1 line 6)
        and ``SamplerOptions.fast_jacobian`` is on. Default: :meth:`forward` itself (the exact Jacobian).
        """
        return self(z_t, t, cond)
