"""``repaint``: hard conditioning of the observed history (paper Alg. 1 lines 8–12).

In the PCA latent the history is not a subset of coordinates but a linear
function of all of them: per agent, local history = A z + b with A the PCA
history operator, and world = R(θ) local + o. RePaint's replacement
"φ_his(x_{t-1}) = c_{t-1}" therefore becomes the exact least-squares
projection of z_{t-1} onto { z : A_m z = c_{t-1} } over the observed rows m
(missing frames impose nothing), with the observation noised to the level
z_{t-1} sits at:

    c_{t-1} = √ᾱ_{t-1} (R(-θ)(c - o) - b) + √(1 - ᾱ_{t-1}) A ε',   ε' ~ N(0, I)

using ᾱ_{t-1} (the paper's line 10 writes β; the level of x_{t-1} is ᾱ_{t-1}).
After the last step ᾱ = 1 and the projection is exact: a history inside the
PCA subspace is reproduced to float precision. ``mix`` < 1 applies only
that fraction of the correction (a softer, DDNM-style partial projection).

With k ≤ 2H latent coordinates the history pins the whole latent, and some
latent directions move the history by millimetres but the future by metres:
the exact pseudo-inverse amplifies them (docs/choices.md, "Guidance terms and
the selector"). ``ridge`` δ (metres) replaces A⁺ by the ridge
inverse Aᵀ(A Aᵀ + δ² I)⁻¹, which treats the observation as exact only up to
δ (about the PCA truncation error) and leaves ill-conditioned directions to
the prior; ``ridge=0`` is the exact projection.
"""

from __future__ import annotations

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.plugin import ParameterError, Problem, StepContext, check_params, to_local


class RepaintParams(BaseModel):
    """Parameters of ``repaint``."""

    model_config = ConfigDict(extra="forbid")
    mix: float = Field(1.0, gt=0, le=1, description="fraction of the projection applied (1: exact)")
    ridge: float = Field(0.5, ge=0, allow_inf_nan=False, description="ridge δ in metres (0: exact pseudo-inverse)")
    start: float = Field(1.0, ge=0, le=1, description="apply from this progress (1 = first step)")
    stop: float = Field(0.0, ge=0, le=1, description="apply down to this progress (0 = last step)")


class Repaint:
    """RePaint in the PCA latent: ridge projection of z_{t-1} onto the history noised to its level."""

    name = "repaint"
    params: type[RepaintParams] = RepaintParams

    def __init__(self, mix: float = 1.0, ridge: float = 0.5, start: float = 1.0, stop: float = 0.0) -> None:
        check_params(self.params, f"guidance '{self.name}'", mix=mix, ridge=ridge, start=start, stop=stop)
        self.mix, self.ridge, self.start, self.stop = mix, ridge, start, stop
        self._cache: tuple[Problem, Tensor, Tensor, Tensor] | None = None

    def _setup(self, prob: Problem) -> tuple[Tensor, Tensor, Tensor]:
        """Per-agent masked operator, its pseudo-inverse and the clean local target (cached)."""
        if self._cache is not None and self._cache[0] is prob:  # holding prob: its id cannot be reused
            return self._cache[1:]
        masked, target = self._observation(prob)
        self._cache = (prob, masked, self._inverse(masked), target)
        return masked, self._cache[2], target

    def _observation(self, prob: Problem) -> tuple[Tensor, Tensor]:
        """The observed history: masked operator ``(B, N, 2H, k)`` and local target ``(B, N, 2H)``."""
        if prob.history is None or prob.history_mask is None or prob.history_operator is None:
            raise ParameterError("repaint needs an observed history and a model with a PCA history operator")
        op, offset = (x.to(prob.history.dtype) for x in prob.history_operator)
        rows = (prob.history_mask & prob.agent_mask.unsqueeze(-1)).repeat_interleave(2, dim=-1)  # (B, N, 2H)
        masked = op * rows.unsqueeze(-1).to(op.dtype)  # (B, N, 2H, k)
        local = to_local(prob.history, prob.extras["origin"], prob.extras["angle"]).flatten(-2)
        return masked, torch.where(rows, local - offset, torch.zeros_like(local))  # NaN-safe where missing

    def _inverse(self, masked: Tensor) -> Tensor:
        """A⁺ (``ridge`` = 0) or the ridge inverse Aᵀ (A Aᵀ + δ² I)⁻¹, per agent."""
        if self.ridge == 0:
            return torch.linalg.pinv(masked)
        gram = masked @ masked.transpose(-1, -2)
        eye = torch.eye(gram.shape[-1], dtype=gram.dtype, device=gram.device)
        return masked.transpose(-1, -2) @ torch.linalg.inv(gram + self.ridge**2 * eye)

    def apply(self, z_prev: Tensor, ctx: StepContext) -> Tensor:
        if not self.stop <= ctx.progress <= self.start:
            return z_prev
        masked, pinv, target = self._setup(ctx.problem)
        a_bar = ctx.schedule.alpha_bars_prev[ctx.i]
        where = ctx.generator.device if ctx.generator is not None else z_prev.device  # the same draws on any device
        noise = torch.randn(z_prev.shape, generator=ctx.generator, dtype=z_prev.dtype, device=where).to(z_prev.device)
        noised = a_bar.sqrt() * target + (1 - a_bar).sqrt() * (masked @ noise.unsqueeze(-1)).squeeze(-1)
        residual = noised - (masked @ z_prev.unsqueeze(-1)).squeeze(-1)
        return z_prev + self.mix * (pinv @ residual.unsqueeze(-1)).squeeze(-1)
