"""Prediction as posterior sampling: a trained model + guidance -> K joint futures.

:class:`DiffusionPredictor` implements the evaluation ``Predictor`` protocol:
it samples full trajectories with the guided sampler (Alg. 1) conditioned on
each batch's observed history and returns the future part φ_fut(x0) in metres.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from torch import Tensor

from gftd_core.data.batching import Batch
from gftd_core.data.windows import OBS_LEN
from gftd_core.guidance import ConditionOperator, StepContext, Term
from gftd_core.model import TrajectoryModel
from gftd_core.sampler import GuidedSampler, SampleOutput, SamplerOptions


class DiffusionPredictor:
    """Guided sampling of K joint futures per window with a :class:`TrajectoryModel`."""

    def __init__(
        self,
        model: TrajectoryModel,
        guidance: Term | Callable[[StepContext], Tensor] | Sequence[Any] | None = None,
        conditioners: Sequence[ConditionOperator] = (),
        steps: int | None = None,
        options: SamplerOptions | None = None,
    ) -> None:
        self.model = model
        schedule = model.schedule
        if steps is not None and steps != schedule.steps:
            schedule = schedule.respaced(steps)
        self.sampler = GuidedSampler(
            model.denoiser, schedule, guidance, conditioners, options, trained_steps=model.schedule.steps
        )
        self.last: SampleOutput | None = None

    def sample(
        self,
        batch: Batch,
        samples: int,
        generator: torch.Generator | None = None,
        goals: Tensor | None = None,
        goal_mask: Tensor | None = None,
        progress: Callable[[int], None] | None = None,
    ) -> tuple[Tensor, SampleOutput]:
        """World trajectories ``(W, K, N, 20, 2)`` and the raw sampler output."""
        problem = self.model.problem(batch, goals, goal_mask)
        out = self.sampler.sample(self.model.context(batch), problem, samples, generator, progress)
        with torch.no_grad():
            world = self.model.decode(out.z0, problem.expand(samples))
        return out.per_window(world), out

    def predict(self, batch: Batch, samples: int, generator: torch.Generator | None = None) -> Tensor:
        """Futures ``(W, K, N, 12, 2)`` in metres (the evaluation protocol)."""
        world, self.last = self.sample(batch, samples, generator)
        return world[:, :, :, OBS_LEN:]
