"""Built-in guidance terms (paper §IV "Guided Generation"), one loss per (window, sample) row.

All losses are computed on ``ctx.world``, the predicted clean sample x̂0
decoded to world metres through the PCA and every agent's rotation and
translation with the autograd graph intact.
"""

from __future__ import annotations

import math
from typing import Any

import torch
from pydantic import Field
from torch import Tensor

from gftd_core.plugin import (
    AgentResiduals,
    ParameterError,
    Problem,
    StepContext,
    Term,
    TermParams,
    check_params,
    gaussian_energy,
)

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

    weight: float = Field(0.1, ge=0, allow_inf_nan=False, description="multiplier of the loss (docs/choices.md)")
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
        check_params(RecParams, "guidance 'rec'", per_agent=per_agent, weight=weight, **window)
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
    tolerance: float = Field(
        0.1, gt=0, allow_inf_nan=False, description="accepted distance to the goal, metres (the energy's σ)"
    )
    max_speed: float = Field(
        3.0, gt=0, allow_inf_nan=False, description="goals beyond reach at this speed: aim on the way, m/s"
    )
    clearance: float = Field(
        0.4, ge=0, allow_inf_nan=False, description="distance a goal agent keeps from the others, metres (0: off)"
    )


def future_frame(step: int, history_steps: int, frames: int) -> int:
    """The trajectory frame of future ``step`` (-1: the last), or a one-line error naming it."""
    future = frames - history_steps
    if not -future <= step < future:
        raise ParameterError(f"goal step {step}: expected 0..{future - 1} or -1..-{future} (future steps)")
    return history_steps + step if step >= 0 else frames + step


def reachable_goals(prob: Problem, frame: int, max_speed: float) -> Tensor:
    """Goals ``(W, N, 2)``, each moved onto the disc its agent can reach by ``frame`` at ``max_speed``."""
    if prob.goals is None or prob.goal_mask is None:
        raise ParameterError("goal guidance needs goals: give --goal AGENT:X,Y or goals in the scene JSON")
    current = prob.extras.get("origin", None if prob.history is None else prob.history[:, :, -1])
    if current is None:  # nothing to measure the reach from: the goals as given
        return prob.goals
    reach = max_speed * prob.dt * (frame - prob.history_steps + 1)
    offset = torch.where(prob.goal_mask.unsqueeze(-1), prob.goals - current, torch.zeros_like(prob.goals))
    dist = safe_norm(offset, (-1,))
    far = (dist > reach) & prob.goal_mask & prob.agent_mask
    scale = torch.where(far, reach / dist, torch.ones_like(dist))
    return current + offset * scale.unsqueeze(-1)


def draw_goals(ax: Any, view: Any, label: str) -> None:
    """Stars at the goals of the agents in ``view`` (a ``SceneView``), each in its agent's colour."""
    shown = {int(a) for a in view.agent_ids}
    goals = [(agent, xy) for agent, xy in view.goals.items() if int(agent) in shown]
    if not goals:
        return
    xs, ys = zip(*(xy for _, xy in goals), strict=True)
    colours = [view.colour(agent) for agent, _ in goals]
    ax.scatter(xs, ys, s=220, marker="*", c=colours, edgecolors="black", linewidths=0.8, zorder=6, label=label)


class Goal(Term):
    """L_goal = Σ_i ‖p_i(step) - g_i‖² / (2(s² + (1-ᾱ_t) C_ff)) over agents with a goal (paper Table II).

    The paper's attraction term as an energy: a Gaussian likelihood of the goal g_i with tolerance
    s metres around the agent's position at ``step`` (-1: the final one, frame f), C_ff that frame's
    prior variance (:func:`~gftd_core.plugin.gaussian_energy`). A goal further from the agent's current position
    than ``max_speed`` can cover by then is aimed at the reachable point on the way to it. With
    ``clearance`` c > 0 (not in the paper) the goal agents also pay the repeller's energy for every other
    agent closer than c at a future frame (:func:`pair_intrusion_energy`), so that a goal does not drag
    its agent through the others.
    """

    name = "goal"
    step_rule = "energy"
    uses_goals = True

    def __init__(
        self, step: int = -1, tolerance: float = 0.1, max_speed: float = 3.0, clearance: float = 0.4, **window: float
    ) -> None:
        check_params(
            GoalParams, "guidance 'goal'", step=step, tolerance=tolerance, max_speed=max_speed, clearance=clearance,
            **window,
        )  # fmt: skip
        super().__init__(**window)
        self.step, self.tolerance, self.max_speed, self.clearance = step, tolerance, max_speed, clearance

    def _offsets(self, ctx: StepContext) -> tuple[Tensor, Tensor, Tensor]:
        """Each agent's position at ``step`` minus its goal ``(B, N, 2)``, the goal agents ``(B, N)`` and the
        one-hot row of that frame ``(1, T)``."""
        prob, world = ctx.problem, ctx.world
        frame = future_frame(self.step, prob.history_steps, world.shape[2])
        target = reachable_goals(prob, frame, self.max_speed)
        rows = torch.eye(world.shape[2], dtype=world.dtype, device=world.device)[frame : frame + 1]
        return world[:, :, frame] - target, prob.goal_mask & prob.agent_mask, rows

    def raw_loss(self, ctx: StepContext) -> Tensor:
        offset, goal_agents, rows = self._offsets(ctx)
        energy = gaussian_energy(offset.unsqueeze(-2), self.tolerance, ctx, rows, goal_agents[..., None]).sum(-1)
        pair = self.pair_energy(ctx)
        return energy if pair is None else energy + pair

    def agent_residuals(self, ctx: StepContext) -> AgentResiduals:
        """The two coordinates of the offset from the goal, along e_x and e_y."""
        offset, goal_agents, rows = self._offsets(ctx)
        axes = torch.eye(2, dtype=offset.dtype, device=offset.device).expand(*offset.shape[:2], 2, 2)
        return AgentResiduals(
            offset, rows.expand(2, -1), axes, self.tolerance, goal_agents[..., None].expand_as(offset)
        )

    def pair_energy(self, ctx: StepContext) -> Tensor | None:
        """The clearance's repeller energy (None with ``clearance=0``)."""
        if self.clearance <= 0:
            return None
        return pair_intrusion_energy(ctx, self.clearance, self.tolerance, ctx.problem.goal_mask)

    def draw(self, ax: Any, view: Any) -> None:
        """The goals the term pulls towards, as stars."""
        draw_goals(ax, view, f"goal ({self.name} term)")


def pair_intrusion_energy(ctx: StepContext, radius: float, tolerance: float, involved: Tensor) -> Tensor:
    """``(B,)`` Σ_{i<j} ½ ρ_ijᵀ (s² I + (1-ᾱ_t) 2C)⁻¹ ρ_ij, ρ_ij,k = relu(r - d^{ij}_k), over pairs of real agents
    at least one of which is ``involved`` ``(B, N)`` (all of them: the repeller), at the future frames k."""
    world, mask, h = ctx.world, ctx.problem.agent_mask, ctx.problem.history_steps
    future = world[:, :, h:]
    dist = safe_norm(future.unsqueeze(2) - future.unsqueeze(1), (-1,))  # (B, N, N, F)
    n = mask.shape[1]
    upper = torch.ones(n, n, dtype=torch.bool, device=mask.device).triu(1)
    involved = involved & mask
    pair = mask.unsqueeze(2) & mask.unsqueeze(1) & upper & (involved.unsqueeze(2) | involved.unsqueeze(1))
    rows = math.sqrt(2) * torch.eye(world.shape[2], dtype=world.dtype, device=world.device)[h:]  # a difference
    intrusion = torch.relu(radius - dist)
    energy = gaussian_energy(intrusion.unsqueeze(-1), tolerance, ctx, rows, (intrusion > 0) & pair[..., None])
    return energy.sum((1, 2))


class RepParams(TermParams):
    """Parameters of ``rep``."""

    radius: float = Field(0.5, gt=0, allow_inf_nan=False, description="repeller threshold r, metres")
    tolerance: float = Field(
        0.1, gt=0, allow_inf_nan=False, description="accepted intrusion inside r, metres (the energy's σ)"
    )


class Repeller(Term):
    """L_rep = Σ_{i<j} ½ ρ_ijᵀ (s² I + (1-ᾱ_t) 2C)⁻¹ ρ_ij, ρ_ij,k = relu(r - d^{ij}_k) (paper Eq. L_rep as an energy).

    Pairs of real agents closer than r at future frames k pay a Gaussian energy of their intrusions
    with tolerance s metres; 2C (over the intruding future frames) is the prior covariance of the
    difference of two agents' positions (:func:`~gftd_core.plugin.gaussian_energy`). The observed
    history is the history terms' business, so it is not repelled.
    """

    name = "rep"
    step_rule = "energy"

    def __init__(self, radius: float = 0.5, tolerance: float = 0.1, **window: float) -> None:
        check_params(RepParams, "guidance 'rep'", radius=radius, tolerance=tolerance, **window)
        super().__init__(**window)
        self.radius, self.tolerance = radius, tolerance

    def raw_loss(self, ctx: StepContext) -> Tensor:
        return pair_intrusion_energy(ctx, self.radius, self.tolerance, ctx.problem.agent_mask)
