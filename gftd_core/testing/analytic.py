"""An exact ε-denoiser for a Gaussian prior: the reference for sampler tests.

For data x0 ~ N(μ, Σ) the noisy marginal is x_t ~ N(√ᾱ_t μ, Σ_t) with
Σ_t = ᾱ_t Σ + (1-ᾱ_t) I, so the ε-optimal predictor is closed-form:
ε*(x_t, t) = √(1-ᾱ_t) Σ_t⁻¹ (x_t - √ᾱ_t μ). The posterior of x0 given x_t is
Gaussian with mean x̂0 (Tweedie) and covariance (Σ⁻¹ + ᾱ_t/(1-ᾱ_t) I)⁻¹.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from gftd_core.host.denoiser import Denoiser, SceneContext
from gftd_core.host.schedule import NoiseSchedule


class GaussianDenoiser(Denoiser):
    """ε*(x_t, t) for x0 ~ N(mean, cov) in D dims; every agent is independent."""

    def __init__(self, mean: Tensor, cov: Tensor, schedule: NoiseSchedule) -> None:
        super().__init__()
        self.latent_dim = int(mean.shape[0])
        self.register_buffer("mean", mean.to(torch.float64))
        self.register_buffer("cov", cov.to(torch.float64))
        ab = schedule.alpha_bars.to(torch.float64)
        eye = torch.eye(self.latent_dim, dtype=torch.float64)
        sigma_t = ab.view(-1, 1, 1) * self.cov + (1 - ab).view(-1, 1, 1) * eye
        self.register_buffer("precision_t", torch.linalg.inv(sigma_t))
        self.register_buffer("alpha_bars", ab)

    def prepare(self, context: SceneContext, samples: int) -> Any:
        return None

    def forward(self, z_t: Tensor, t: Tensor, cond: Any) -> Tensor:
        ab = self.alpha_bars[t].view(-1, 1, 1)
        centred = z_t.to(torch.float64) - ab.sqrt() * self.mean
        eps = (1 - ab).sqrt() * torch.einsum("bij,bnj->bni", self.precision_t[t], centred)
        return eps.to(z_t.dtype)

    def x0_covariance(self, t: int) -> Tensor:
        """Cov(x0 | x_t) = (Σ⁻¹ + ᾱ_t/(1-ᾱ_t) I)⁻¹."""
        ab = self.alpha_bars[t]
        eye = torch.eye(self.latent_dim, dtype=torch.float64)
        return torch.linalg.inv(torch.linalg.inv(self.cov) + ab / (1 - ab) * eye)


def gaussian_posterior(
    mean: Tensor, cov: Tensor, operator: Tensor, observation: Tensor, noise_std: float
) -> tuple[Tensor, Tensor]:
    """Exact posterior N(m, S) of x given c = A x + n, n ~ N(0, σ² I)."""
    a, mean, cov = (x.to(torch.float64) for x in (operator, mean, cov))
    noise = noise_std**2 * torch.eye(a.shape[0], dtype=torch.float64)
    gain = cov @ a.T @ torch.linalg.inv(a @ cov @ a.T + noise)
    post_mean = mean + gain @ (observation.to(torch.float64) - a @ mean)
    post_cov = cov - gain @ a @ cov
    return post_mean, post_cov
