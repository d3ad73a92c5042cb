"""A one-file local plugin: the ``corridor`` guidance term, loaded with ``--plugins-dir``.

    gftd --plugins-dir examples/local_plugins sample --guidance rec,corridor:y_max=1.5

Keeps every agent's future between two walls ``y_min <= y <= y_max`` (metres): the loss is the
distance by which future positions leave the band (``examples/custom_term.py`` builds the same term
in Python, without a plugin). Copy the file into a folder of your own to start a term of yours.
"""

from __future__ import annotations

import torch
from pydantic import Field

from gftd_core.plugin import StepContext, Term, TermParams, check_params, hookimpl


class CorridorParams(TermParams):
    """Parameters of ``corridor``."""

    y_min: float = Field(-2.5, allow_inf_nan=False, description="lower wall, metres")
    y_max: float = Field(1.5, allow_inf_nan=False, description="upper wall, metres")


class Corridor(Term):
    """Σ over agents and future frames of how far (m) each position lies outside ``y_min..y_max``."""

    name = "corridor"

    def __init__(self, y_min: float = -2.5, y_max: float = 1.5, **window: float) -> None:
        check_params(CorridorParams, "guidance 'corridor'", y_min=y_min, y_max=y_max, **window)
        super().__init__(**window)
        self.y_min, self.y_max = y_min, y_max

    def raw_loss(self, ctx: StepContext) -> torch.Tensor:
        y = ctx.world[:, :, ctx.problem.history_steps :, 1]  # (B, N, 12) future y in metres
        outside = torch.relu(y - self.y_max) + torch.relu(self.y_min - y)
        return (outside * ctx.problem.agent_mask.unsqueeze(-1)).sum((1, 2))


@hookimpl
def register_guidance(register) -> None:
    register("corridor", Corridor, CorridorParams, "keep futures between two walls y_min <= y <= y_max (m)")
