"""``speed``: penalise future speeds above ``v_max`` and accelerations above ``a_max``.

L_speed = Σ_i [ E(relu(‖v^i‖ - v_max); s) + E(relu(‖a^i‖ - a_max); s/dt) ]

with v_k = (p_{k} - p_{k-1}) / dt over the generated future (starting from
the current frame) and a_k = (v_k - v_{k-1}) / dt, in m/s and m/s², and E
the Gaussian energy of the excesses over all frames of an agent with
tolerance s (:func:`gftd_core.plugin.gaussian_energy`, whose rows are the
frame differences that make a velocity and an acceleration).
"""

from __future__ import annotations

import torch
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.plugin import Registrar, StepContext, Term, check_params, gaussian_energy, hookimpl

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

    def raw_loss(self, ctx: StepContext) -> Tensor:
        world, prob = ctx.world, ctx.problem
        first = prob.history_steps - 1
        future = world[:, :, first:]
        vel = torch.diff(future, dim=2) / prob.dt
        acc = torch.diff(vel, dim=2) / prob.dt
        eye = torch.eye(world.shape[2], dtype=world.dtype, device=world.device)[first:]
        d1 = torch.diff(eye, dim=0) / prob.dt  # rows: the velocities as frame combinations
        d2 = torch.diff(d1, dim=0) / prob.dt
        real = prob.agent_mask[..., None]
        excess_v, excess_a = torch.relu(_norm(vel) - self.v_max), torch.relu(_norm(acc) - self.a_max)
        over_v = gaussian_energy(excess_v.unsqueeze(-1), self.tolerance, ctx, d1, (excess_v > 0) & real)
        over_a = gaussian_energy(excess_a.unsqueeze(-1), self.tolerance / prob.dt, ctx, d2, (excess_a > 0) & real)
        return (over_v + over_a).sum(-1)


@hookimpl
def register_guidance(register: Registrar) -> None:
    register("speed", SpeedLimit, SpeedParams)
