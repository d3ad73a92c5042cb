"""``goalpin``: hard conditioning of each agent's final position on its goal (RePaint for goals).

The ``goal`` term pulls x̂0's endpoint towards the goal by gradient, which reaches it only up
to the last steps' step size. ``goalpin`` instead applies :class:`~gftd_guidance.repaint.Repaint`'s
projection to the final frame: after every step z_{t-1} is projected onto the latents whose
final position (the PCA's frame-19 operator) equals the goal noised to the level ᾱ_{t-1}, for
agents with a goal; after the last step the endpoint equals the goal up to the ridge δ.
"""

from __future__ import annotations

from typing import Any

import torch
from pydantic import Field
from torch import Tensor

from gftd_core.plugin import ParameterError, Problem, to_local
from gftd_guidance.repaint import Repaint, RepaintParams
from gftd_guidance.terms import draw_goals


class GoalPinParams(RepaintParams):
    """Parameters of ``goalpin``."""

    ridge: float = Field(0.05, ge=0, allow_inf_nan=False, description="ridge δ in metres (0: exact pseudo-inverse)")


class GoalPin(Repaint):
    """Ridge projection of z_{t-1} onto the agents' goals at the final frame, noised to its level."""

    name = "goalpin"
    params = GoalPinParams
    uses_goals = True

    def __init__(self, mix: float = 1.0, ridge: float = 0.05, start: float = 1.0, stop: float = 0.0) -> None:
        super().__init__(mix, ridge, start, stop)

    def _observation(self, prob: Problem) -> tuple[Tensor, Tensor]:
        """The goals: masked final-frame operator ``(B, N, 2, k)`` and local goal ``(B, N, 2)``."""
        if prob.goals is None or prob.goal_mask is None:
            raise ParameterError("goalpin needs goals: give --goal AGENT:X,Y or goals in the scene JSON")
        if prob.goal_operator is None:
            raise ParameterError("goalpin needs a model with a PCA final-frame operator")
        op, offset = (x.to(prob.goals.dtype) for x in prob.goal_operator)
        rows = (prob.goal_mask & prob.agent_mask).unsqueeze(-1).expand(*prob.goal_mask.shape, 2)  # (B, N, 2)
        masked = op * rows.unsqueeze(-1).to(op.dtype)  # (B, N, 2, k)
        goals = torch.where(rows, prob.goals, torch.zeros_like(prob.goals))  # NaN-safe without a goal
        local = to_local(goals.unsqueeze(-2), prob.extras["origin"], prob.extras["angle"]).squeeze(-2)
        return masked, torch.where(rows, local - offset, torch.zeros_like(local))

    def draw(self, ax: Any, view: Any) -> None:
        """The goals the final positions are pinned to, as stars."""
        draw_goals(ax, view, f"goal ({self.name})")
