"""DDPM variance schedules and forward noising (paper Eq. "diffuse", Ho et al. 2020).

Schedules are small pure functions returning betas in float64; a
:class:`NoiseSchedule` derives every quantity once in float64 and stores it
as float32. Index ``t`` runs ``0..T-1`` (``t=0`` is the least noisy step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from gftd_core.host.errors import ParameterError

ScheduleName = Literal["linear", "cosine"]


def linear_betas(steps: int, beta_start: float = 1e-4, beta_end: float = 0.02, max_beta: float = 0.999) -> Tensor:
    """Ho et al. (2020) linear schedule, rescaled so any ``steps`` spans the same noise.

    Below 21 steps the rescaled end would exceed 1; betas are capped at ``max_beta``.
    """
    scale = 1000.0 / steps
    betas = torch.linspace(beta_start * scale, beta_end * scale, steps, dtype=torch.float64)
    return betas.clamp(max=max_beta)


def cosine_betas(steps: int, offset: float = 0.008, max_beta: float = 0.999) -> Tensor:
    """Nichol & Dhariwal (2021) cosine schedule: ᾱ(t) = cos²((t/T + s)/(1 + s)·π/2)."""
    t = torch.arange(steps + 1, dtype=torch.float64) / steps
    f = torch.cos((t + offset) / (1 + offset) * math.pi / 2) ** 2
    alpha_bar = f / f[0]
    return (1 - alpha_bar[1:] / alpha_bar[:-1]).clamp(max=max_beta)


def check_steps(steps: object, upper: int | None = None) -> int:
    """``steps`` as a step count (an int from 1, at most ``upper``), or a one-line :class:`ParameterError`."""
    top = "" if upper is None else f" to {upper}"
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1 or (upper is not None and steps > upper):
        raise ParameterError(f"steps {steps!r:.40}: expected a whole number from 1{top}")
    return steps


def make_betas(name: ScheduleName, steps: int) -> Tensor:
    """Betas of the named schedule."""
    check_steps(steps)
    if name == "linear":
        return linear_betas(steps)
    if name == "cosine":
        return cosine_betas(steps)
    raise ParameterError(f"unknown schedule {name!r:.40}; available: linear, cosine")


@dataclass(frozen=True)
class NoiseSchedule:
    """All per-step quantities of a DDPM, float32, derived in float64.

    ``timesteps`` maps each step index of this schedule to the timestep the
    denoiser was trained on (identity for a full schedule, a subset for a
    respaced one), and ``stride`` is how many trained steps each step covers.
    """

    betas: Tensor
    alphas: Tensor
    alpha_bars: Tensor
    alpha_bars_prev: Tensor
    sqrt_alpha_bars: Tensor
    sqrt_one_minus_alpha_bars: Tensor
    posterior_variance: Tensor
    posterior_mean_coef_x0: Tensor
    posterior_mean_coef_xt: Tensor
    snr: Tensor
    timesteps: Tensor
    stride: Tensor

    @property
    def steps(self) -> int:
        return int(self.betas.shape[0])

    @classmethod
    def from_betas(cls, betas: Tensor, timesteps: Tensor | None = None) -> NoiseSchedule:
        """Derive every quantity from ``betas`` (float64 math, float32 storage)."""
        b = betas.to(torch.float64)
        if b.ndim != 1 or not bool(((b > 0) & (b < 1)).all()):
            raise ValueError("betas must be a 1-D tensor with values in (0, 1)")
        a = 1 - b
        ab = torch.cumprod(a, 0)
        ab_prev = torch.cat([torch.ones(1, dtype=torch.float64), ab[:-1]])
        ts = torch.arange(len(b)) if timesteps is None else timesteps.to(torch.long)
        stride = torch.diff(ts, prepend=torch.tensor([-1])).to(torch.float64)
        values = dict(
            betas=b,
            alphas=a,
            alpha_bars=ab,
            alpha_bars_prev=ab_prev,
            sqrt_alpha_bars=ab.sqrt(),
            sqrt_one_minus_alpha_bars=(1 - ab).sqrt(),
            posterior_variance=b * (1 - ab_prev) / (1 - ab),
            posterior_mean_coef_x0=b * ab_prev.sqrt() / (1 - ab),
            posterior_mean_coef_xt=(1 - ab_prev) * a.sqrt() / (1 - ab),
            snr=ab / (1 - ab),
            stride=stride,
        )
        return cls(**{k: v.to(torch.float32) for k, v in values.items()}, timesteps=ts)

    @classmethod
    def named(cls, name: ScheduleName, steps: int) -> NoiseSchedule:
        return cls.from_betas(make_betas(name, steps))

    def respaced(self, steps: int) -> NoiseSchedule:
        """A schedule over ``steps`` evenly spaced trained timesteps (Nichol & Dhariwal).

        New betas are ``1 - ᾱ_{t_i} / ᾱ_{t_{i-1}}`` so that ᾱ at every kept
        step equals the trained one; ``timesteps`` keeps the trained indices.
        """
        check_steps(steps, self.steps)
        keep = torch.linspace(0, self.steps - 1, steps).round().to(torch.long).unique()
        ab = self.alpha_bars.to(torch.float64)[keep]
        ab_prev = torch.cat([torch.ones(1, dtype=torch.float64), ab[:-1]])
        trained = self.timesteps[keep]
        return NoiseSchedule.from_betas(1 - ab / ab_prev, timesteps=trained)

    def to(self, device: torch.device | str) -> NoiseSchedule:
        """The same schedule with every tensor on ``device`` (training indexes it with device timesteps;
        the sampler keeps it on the CPU, whose 0-d values combine with tensors on any device)."""
        moved = {f: getattr(self, f).to(device) for f in self.__dataclass_fields__}
        return NoiseSchedule(**moved)

    def q_sample(self, x0: Tensor, t: Tensor, noise: Tensor) -> Tensor:
        """Forward noising q(x_t | x_0) = N(√ᾱ_t x_0, (1-ᾱ_t) I); ``t`` per batch row."""
        shape = (-1,) + (1,) * (x0.ndim - 1)
        return self.sqrt_alpha_bars[t].view(shape) * x0 + self.sqrt_one_minus_alpha_bars[t].view(shape) * noise

    def predict_x0(self, x_t: Tensor, i: int, eps: Tensor) -> Tensor:
        """Tweedie estimate x̂0 = (x_t - √(1-ᾱ_t) ε) / √ᾱ_t (Algorithm 1 line 5)."""
        return (x_t - self.sqrt_one_minus_alpha_bars[i] * eps) / self.sqrt_alpha_bars[i]
