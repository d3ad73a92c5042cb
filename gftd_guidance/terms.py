"""Built-in guidance terms (paper §IV "Guided Generation"), one loss per (window, sample) row.

All losses are computed on ``ctx.world``, the predicted clean sample x̂0
decoded to world metres through the PCA and every agent's rotation and
translation with the autograd graph intact (field notes §3).
"""

from __future__ import annotations

import torch
from pydantic import Field
from torch import Tensor

from gftd_core.errors import ParameterError
from gftd_core.guidance import StepContext, Term, TermParams

TINY = 1e-12


def safe_norm(x: Tensor, dims: tuple[int, ...]) -> Tensor:
    """‖x‖₂ over ``dims`` with a finite gradient at zero."""
    return torch.sqrt((x * x).sum(dims) + TINY)


def history_residual(ctx: StepContext) -> Tensor:
    """c - φ_his(X̂0) in metres ``(B, N, H, 2)``, zero on missing frames and padding."""
    prob = ctx.problem
    if prob.history is None or prob.history_mask is None:
        raise ParameterError("rec/gauss guidance needs an observed history")
    pred = ctx.world[:, :, : prob.history_steps]
    mask = (prob.history_mask & prob.agent_mask.unsqueeze(-1)).unsqueeze(-1)
    return torch.where(mask, prob.history - pred, torch.zeros_like(pred))  # NaN-safe where missing


class RecParams(TermParams):
    """Parameters of ``rec``."""

    weight: float = Field(0.1, ge=0, allow_inf_nan=False, description="multiplier of the loss (chosen on val)")
    per_agent: bool = Field(False, description="sum per-agent norms instead of one joint norm")


class Reconstruction(Term):
    """L_rec = ‖c - φ_his(X̂0)‖₂ over all agents and observed frames of a row (paper Eq. L_rec).

    φ_his selects the observed history frames; the element-wise mask removes
    missing frames, so they get exactly zero gradient. The norm is not
    squared (as in DPS), so a step behaves like a normalised gradient. With
    ``per_agent`` the loss is Σ_i ‖c^i - φ_his(X̂0)^i‖₂: each agent gets a
    unit-size push whatever the crowd size (the joint norm spreads one unit
    over all agents, 1/√N each).
    """

    name = "rec"

    def __init__(self, per_agent: bool = False, weight: float = 0.1, **window: float) -> None:
        super().__init__(weight=weight, **window)
        self.per_agent = per_agent

    def raw_loss(self, ctx: StepContext) -> Tensor:
        residual = history_residual(ctx)
        if self.per_agent:
            norms = safe_norm(residual, (2, 3)) * ctx.problem.agent_mask.to(residual.dtype)
            return norms.sum(-1)
        return safe_norm(residual, (1, 2, 3))


class GoalParams(TermParams):
    """Parameters of ``goal``."""

    step: int = Field(-1, description="future step attracted to the goal (-1: the final one)")


class Goal(Term):
    """L_goal = Σ_i ‖p_i(step) - g_i‖₂ over agents with a goal (paper Table II, goal guidance).

    Goals are world positions in metres, ``problem.goals`` ``(W, N, 2)`` with
    ``problem.goal_mask``; ``step`` indexes the future (-1: final position).
    """

    name = "goal"

    def __init__(self, step: int = -1, **window: float) -> None:
        super().__init__(**window)
        self.step = step

    def raw_loss(self, ctx: StepContext) -> Tensor:
        prob = ctx.problem
        if prob.goals is None or prob.goal_mask is None:
            raise ParameterError(
                "goal guidance needs goals: give --goal AGENT:X,Y or goals in the scene JSON"
            )
        future = ctx.world[:, :, prob.history_steps :]
        dist = safe_norm(future[:, :, self.step] - prob.goals, (-1,))
        return (dist * (prob.goal_mask & prob.agent_mask).to(dist.dtype)).sum(-1)


class RepParams(TermParams):
    """Parameters of ``rep``."""

    radius: float = Field(0.5, gt=0, allow_inf_nan=False, description="repeller threshold r, metres")


class Repeller(Term):
    """L_rep = (1/N_a) Σ_{i≠j,k} max(1 - d^{ij}_k / r, 0) over all frames (paper Eq. L_rep)."""

    name = "rep"

    def __init__(self, radius: float = 0.5, **window: float) -> None:
        super().__init__(**window)
        self.radius = radius

    def raw_loss(self, ctx: StepContext) -> Tensor:
        world, mask = ctx.world, ctx.problem.agent_mask
        diff = world.unsqueeze(2) - world.unsqueeze(1)  # (B, N, N, T, 2)
        dist = safe_norm(diff, (-1,))
        pair = (mask.unsqueeze(2) & mask.unsqueeze(1)) & ~torch.eye(mask.shape[1], dtype=torch.bool)
        push = torch.relu(1 - dist / self.radius) * pair.unsqueeze(-1).to(dist.dtype)
        return push.sum((1, 2, 3)) / mask.sum(-1).clamp_min(1).to(dist.dtype)
