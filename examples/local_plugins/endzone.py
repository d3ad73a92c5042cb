"""A one-file local plugin: the ``endzone`` guidance term, loaded with ``--plugins-dir``.

    gftd --plugins-dir examples/local_plugins sample --guidance rec,endzone:x_min=0:x_max=4

Asks every agent to end its future inside the box ``x_min <= x <= x_max``, ``y_min <= y <= y_max``
(metres): the loss is the distance by which each final position lies outside it (0 inside). Copy the
file into a folder of your own to start a term of yours (``examples/custom_term.py`` builds a term in
Python without a plugin).
"""

from __future__ import annotations

import math

import torch
from pydantic import Field

from gftd_core.plugin import StepContext, Term, TermParams, check_params, hookimpl


class EndzoneParams(TermParams):
    """Parameters of ``endzone`` (an unset side is open)."""

    x_min: float = Field(-math.inf, description="left side of the box, metres")
    x_max: float = Field(math.inf, description="right side of the box, metres")
    y_min: float = Field(-math.inf, description="lower side of the box, metres")
    y_max: float = Field(math.inf, description="upper side of the box, metres")


class Endzone(Term):
    """Σ over agents of the distance (m) from the final position to the box."""

    name = "endzone"

    def __init__(
        self,
        x_min: float = -math.inf,
        x_max: float = math.inf,
        y_min: float = -math.inf,
        y_max: float = math.inf,
        **window: float,
    ) -> None:
        check_params(EndzoneParams, "guidance 'endzone'", x_min=x_min, x_max=x_max, y_min=y_min, y_max=y_max, **window)
        super().__init__(**window)
        self.low = torch.tensor([x_min, y_min])
        self.high = torch.tensor([x_max, y_max])

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        end = ctx.world[:, :, -1]  # (B, N, 2) final positions in metres
        low, high = self.low.to(end), self.high.to(end)
        outside = torch.relu(low - end) + torch.relu(end - high)  # per coordinate, 0 inside
        distance = torch.sqrt((outside * outside).sum(-1) + 1e-12)
        return (distance * ctx.problem.agent_mask).sum(-1)


@hookimpl
def register_guidance(register) -> None:
    register("endzone", Endzone, EndzoneParams, "end every agent's future inside a box (x_min..x_max, y_min..y_max)")
