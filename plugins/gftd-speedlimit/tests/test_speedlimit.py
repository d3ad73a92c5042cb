"""The speed term penalises only what exceeds the limits, per row, and is found by gftd."""

from __future__ import annotations

import pytest
import torch

pytest.importorskip("gftd_speedlimit", reason="pip install -e plugins/gftd-speedlimit")

from gftd_core.plugin import NoiseSchedule, Problem, StepContext, check_guidance_term, load_registries


def _ctx(world: torch.Tensor) -> StepContext:
    b, n = world.shape[:2]
    problem = Problem(agent_mask=torch.ones(b, n, dtype=torch.bool), decoder=lambda z, p: z)
    sched = NoiseSchedule.named("cosine", 10)
    return StepContext(0, 0, 0.0, sched, world, world, world, problem, b, 1)


def _straight(speed: float, frames: int = 20) -> torch.Tensor:
    x = torch.arange(frames, dtype=torch.float32) * speed * 0.4
    return torch.stack([x, torch.zeros_like(x)], -1)


def test_speed_term_is_registered_and_scores_rows_independently():
    term = load_registries().guidance.create("speed", v_max=2.0)
    world = torch.stack([_straight(1.0), _straight(4.0)]).unsqueeze(1).requires_grad_(True)
    loss = term.loss(_ctx(world))
    assert loss.shape == (2,)
    assert loss[0] == 0 and loss[1] > 0
    loss.sum().backward()
    assert world.grad[0].abs().max() == 0
    # the gradient slows the fast agent: it pulls the last position back
    assert world.grad[1, 0, -1, 0] > 0


def test_speed_term_meets_the_guidance_contract():
    check_guidance_term(load_registries().guidance.get("speed"))
