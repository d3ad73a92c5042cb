"""Gaussian measurement noise c = φ(X) + n, n ~ N(0, σ²I) (paper §IV "Guided Generation").

:class:`GaussianNoise` is the noise model and :class:`GaussianLikelihood` (``gauss``) the guidance
term built on it:

    L_gauss = Σ_f r_f² / (2 (σ² + (1 - ᾱ_t) v_f))

where r = c - φ_his(X̂0) in metres and v_f is the variance in metres² that
one unit of every latent coordinate puts on history coordinate f. The
(1 - ᾱ_t) v_f term is the ΠGDM approximation Cov(x0 | x_t) ≈ (1 - ᾱ_t) I of
the standardised latent, which keeps early, uncertain steps from
over-fitting. The term is a true -log p(c | z_t), so the sampler scales it
by β_t/√α_t (``likelihood = True``): σ alone sets the guidance strength.

With ``noise_std`` unset, σ is estimated per window from the observed
history itself (:func:`gftd_core.data.frames.estimate_noise_std`): the residual of a quadratic
fit through each agent's observed frames, pooled over agents with enough
frames, with the degrees of freedom of the fit taken out. Walking is not
exactly quadratic over 8 frames: on clean ETH/UCY histories the raw estimate
is about 0.02 m (:data:`gftd_core.data.frames.MOTION_STD`), which is removed in quadrature
(``benchmarks/sigma_estimate.py`` measures both).
"""

from __future__ import annotations

import torch
from pydantic import Field
from torch import Tensor

from gftd_core.plugin import StepContext, Term, TermParams, check_params, estimate_noise_std
from gftd_guidance.terms import history_residual


class GaussianNoise:
    """-log N(r; 0, diag(variance)) summed over the observed entries of a row (constants dropped)."""

    def nll(self, residual: Tensor, mask: Tensor, variance: Tensor) -> Tensor:
        """``residual`` ``(B, N, H, 2)``; ``mask`` and ``variance`` broadcastable to ``(B, N, H)``."""
        sq = (residual**2).sum(-1) * mask.to(residual.dtype)
        return (sq / (2 * variance)).sum((1, 2))


GAUSS_WEIGHT = 0.1
"""Default multiplier of ``gauss``: the likelihood is tempered by it (docs/choices.md, "Guidance terms and the
selector")."""


class GaussParams(TermParams):
    """Parameters of ``gauss``."""

    weight: float = Field(
        GAUSS_WEIGHT, ge=0, allow_inf_nan=False, description="multiplier of the loss (docs/choices.md)"
    )
    noise_std: float | None = Field(
        None,
        gt=0,
        allow_inf_nan=False,
        description="sensor noise σ in metres; unset: estimate from the history",
    )
    floor: float = Field(0.02, gt=0, description="smallest σ used, metres (model and PCA error)")


class GaussianLikelihood(Term):
    """L = Σ r²/(2(σ² + (1-ᾱ)v)): Gaussian likelihood of the observed history, σ given or estimated."""

    name = "gauss"
    likelihood = True

    def __init__(
        self, noise_std: float | None = None, floor: float = 0.02, weight: float = GAUSS_WEIGHT, **window: float
    ) -> None:
        check_params(GaussParams, "guidance 'gauss'", noise_std=noise_std, floor=floor, weight=weight, **window)
        super().__init__(weight=weight, **window)
        self.noise_std = noise_std
        self.floor = floor
        self.noise = GaussianNoise()

    def sigma(self, ctx: StepContext) -> Tensor:
        """σ per row ``(B,)``: the given value, else the predictor's per-window estimate
        (``Problem.noise_std``), at least ``floor``; a problem without an estimate gets one here."""
        prob = ctx.problem
        if self.noise_std is not None:
            rows = prob.agent_mask.shape[0]
            return torch.full((rows,), max(self.noise_std, self.floor), device=prob.agent_mask.device)
        if prob.noise_std is not None:
            return prob.noise_std.clamp_min(self.floor)
        mask = prob.history_mask & prob.agent_mask.unsqueeze(-1)
        return estimate_noise_std(prob.history, mask, self.floor)

    def raw_loss(self, ctx: StepContext) -> Tensor:
        prob = ctx.problem
        sigma = self.sigma(ctx).view(-1, 1, 1)
        spread = prob.extras.get("history_var")
        a_bar = ctx.schedule.alpha_bars[ctx.i]
        variance = sigma**2 + (0 if spread is None else (1 - a_bar) * spread)
        mask = prob.history_mask & prob.agent_mask.unsqueeze(-1)
        return self.noise.nll(history_residual(ctx), mask, variance)
