"""``speed``: penalise future speeds above ``v_max`` and accelerations above ``a_max``.

L_speed = Σ_i E([relu(‖v^i_k‖ - v_max)]_k, [relu(‖a^i_k‖ - a_max)]_k; s, s/dt)

with v_k = (p_{k} - p_{k-1}) / dt over the generated future (starting from
the current frame) and a_k = (v_k - v_{k-1}) / dt, in m/s and m/s², and E
the Gaussian energy of all of an agent's excesses together, tolerance s for a
speed and s/dt for an acceleration (:func:`gftd_core.plugin.joint_energy`:
the rows are the frame differences that make a velocity and an acceleration,
each read along its own direction). The term gives these residuals to the
sampler (``agent_residuals``), so beside a goal or a keep-out they are solved
in one system with theirs.
"""

from __future__ import annotations

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.plugin import AgentResiduals, Registrar, StepContext, Term, check_params, hookimpl, joint_energy

__version__ = "0.1.0"


class SpeedParams(BaseModel):
    """Parameters of the ``speed`` term."""

    model_config = ConfigDict(extra="forbid")
    v_max: float = Field(2.5, gt=0, description="speed limit, m/s")
    a_max: float = Field(3.0, gt=0, description="acceleration limit, m/s²")
    tolerance: float = Field(0.1, gt=0, description="accepted speed excess, m/s (the acceleration's: /dt)")
    weight: float = Field(1.0, ge=0)
    start: float = Field(1.0, ge=0, le=1)
    stop: float = Field(0.0, ge=0, le=1)


def _norm(x: Tensor) -> Tensor:
    """‖x‖ over the last axis with a finite gradient at zero."""
    return torch.sqrt((x * x).sum(-1) + 1e-12)


class SpeedLimit(Term):
    """Penalise future speeds above v_max and accelerations above a_max."""

    name = "speed"
    step_rule = "energy"

    def __init__(self, v_max: float = 2.5, a_max: float = 3.0, tolerance: float = 0.1, **window: float) -> None:
        check_params(SpeedParams, "guidance 'speed'", v_max=v_max, a_max=a_max, tolerance=tolerance, **window)
        super().__init__(**window)
        self.v_max, self.a_max, self.tolerance = v_max, a_max, tolerance

    def agent_residuals(self, ctx: StepContext) -> AgentResiduals:
        """The speed excesses (tolerance s) then the acceleration excesses (s/dt) of each agent's future, each
        growing along its velocity's (acceleration's) direction."""
        world, prob = ctx.world, ctx.problem
        first = prob.history_steps - 1
        future = world[:, :, first:]
        vel = torch.diff(future, dim=2) / prob.dt
        acc = torch.diff(vel, dim=2) / prob.dt
        eye = torch.eye(world.shape[2], dtype=world.dtype, device=world.device)[first:]
        d1 = torch.diff(eye, dim=0) / prob.dt  # rows: the velocities as frame combinations
        d2 = torch.diff(d1, dim=0) / prob.dt
        speed, rate = _norm(vel), _norm(acc)
        excess = torch.cat([torch.relu(speed - self.v_max), torch.relu(rate - self.a_max)], -1)
        direction = torch.cat([vel / speed.unsqueeze(-1), acc / rate.unsqueeze(-1)], -2).detach()
        tolerance = torch.cat(
            [torch.full((d1.shape[0],), self.tolerance), torch.full((d2.shape[0],), self.tolerance / prob.dt)]
        )
        mask = (excess > 0) & prob.agent_mask[..., None]
        return AgentResiduals(excess, torch.cat([d1, d2]), direction, tolerance.to(world), mask)

    def raw_loss(self, ctx: StepContext) -> Tensor:
        return joint_energy([(self.agent_residuals(ctx), 1.0)], ctx)


@hookimpl
def register_guidance(register: Registrar) -> None:
    register("speed", SpeedLimit, SpeedParams)
