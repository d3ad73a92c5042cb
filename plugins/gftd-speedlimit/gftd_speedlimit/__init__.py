"""``speed``: penalise future speeds above ``v_max`` and accelerations above ``a_max``.

L_speed = (1/N_a) Σ_i Σ_k [ relu(‖v_k^i‖ - v_max)² + relu(‖a_k^i‖ - a_max)² ]

with v_k = (p_{k} - p_{k-1}) / dt over the generated future (starting from
the current frame) and a_k = (v_k - v_{k-1}) / dt, in m/s and m/s².
"""

from __future__ import annotations

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.guidance import StepContext, Term
from gftd_core.hookspecs import hookimpl
from gftd_core.registry import Registrar

__version__ = "0.1.0"


class SpeedParams(BaseModel):
    """Parameters of the ``speed`` term."""

    model_config = ConfigDict(extra="forbid")
    v_max: float = Field(2.5, gt=0, description="speed limit, m/s")
    a_max: float = Field(3.0, gt=0, description="acceleration limit, m/s²")
    weight: float = Field(1.0, ge=0)
    start: float = Field(1.0, ge=0, le=1)
    stop: float = Field(0.0, ge=0, le=1)


def _norm(x: Tensor) -> Tensor:
    """‖x‖ over the last axis with a finite gradient at zero."""
    return torch.sqrt((x * x).sum(-1) + 1e-12)


class SpeedLimit(Term):
    """Penalise future speeds above v_max and accelerations above a_max."""

    name = "speed"

    def __init__(self, v_max: float = 2.5, a_max: float = 3.0, **window: float) -> None:
        super().__init__(**window)
        self.v_max = v_max
        self.a_max = a_max

    def raw_loss(self, ctx: StepContext) -> Tensor:
        world, prob = ctx.world, ctx.problem
        future = world[:, :, prob.history_steps - 1 :]
        vel = torch.diff(future, dim=2) / prob.dt
        acc = torch.diff(vel, dim=2) / prob.dt
        over_v = torch.relu(_norm(vel) - self.v_max).pow(2).sum(-1)
        over_a = torch.relu(_norm(acc) - self.a_max).pow(2).sum(-1)
        mask = prob.agent_mask.to(world.dtype)
        return ((over_v + over_a) * mask).sum(-1) / mask.sum(-1).clamp_min(1)


@hookimpl
def register_guidance(register: Registrar) -> None:
    register("speed", SpeedLimit, SpeedParams)
