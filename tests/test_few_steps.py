"""Few sampling steps (issue 23): x̂0 clamped in the ancestral step keeps short runs in the data's range,
changes nothing where it does not bind, and a short run without it is warned about."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
import torch

from gftd_core.api import Sampler
from gftd_core.host.errors import GftdWarning
from gftd_core.predict.policy import SamplingPolicy

DT = 0.4


PLAUSIBLE = 5.0
"""m/s: faster than pedestrians run (the scene loader's bound on goals, ``GOAL_MAX_SPEED``). Unclamped,
``--steps 2`` on this scene put futures 223 m away (49 m/s, issue 23)."""


def top_speed(world: np.ndarray) -> float:
    """The fastest future step (from the current frame on) of any sample and agent, m/s."""
    return float(np.linalg.norm(np.diff(world[..., 7:, :], axis=-2), axis=-1).max() / DT)


@pytest.mark.parametrize("preset", ["fast", "default"])
@pytest.mark.parametrize("steps", [2, 3, 5, 10])
def test_clamped_few_step_samples_move_at_walking_speeds(steps: int, preset: str) -> None:
    """``fast`` clamps x̂0 at every step, ``default`` only at the steps with α_t below 1e-4 (the first)."""
    sampler = Sampler("eth", policy=SamplingPolicy.preset(preset).with_overrides([f"steps={steps}"]))
    world = sampler.sample("gftd_core/assets/demo_scene.json", samples=8, seed=0).world
    assert np.isfinite(world).all() and top_speed(world) < PLAUSIBLE


@pytest.mark.parametrize(("steps", "clamped"), [(100, []), (50, []), (25, [24]), (10, [9]), (2, [1])])
def test_the_alpha_rule_clamps_only_the_steps_that_amplify(steps: int, clamped: list[int]) -> None:
    """At ``x0_clip_alpha = 1e-4`` only the first reverse step of a respaced 100-step cosine schedule of
    25 steps or fewer is clamped (its α_t is 6e-5 at 25 steps, 2.5e-4 at 50): runs of 50 and 100 steps
    are those without the clamp."""
    predictor = Sampler("eth", policy=SamplingPolicy.preset("default").with_overrides([f"steps={steps}"])).predictor
    bounds = [predictor.sampler._x0_bound(i) for i in range(predictor.sampler.schedule.steps)]
    assert [i for i, b in enumerate(bounds) if b is not None] == clamped


def test_without_the_clamp_few_steps_are_warned_about() -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=5", "x0_clip=null"])
    with pytest.warns(GftdWarning, match="x0_clip"):
        unclamped = Sampler("eth", policy=policy.with_overrides(["steps=2"]))
    assert top_speed(unclamped.sample("gftd_core/assets/demo_scene.json", samples=8, seed=0).world) > PLAUSIBLE
    with warnings.catch_warnings():
        warnings.simplefilter("error", GftdWarning)
        Sampler("eth", policy=policy.with_overrides(["x0_clip=5"]))


def test_a_clamp_that_never_binds_changes_no_sample() -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=5", "x0_clip=null", "x0_clip_alpha=null"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GftdWarning)
        plain = Sampler("eth", policy=policy).sample("gftd_core/assets/demo_scene.json", samples=4, seed=1).world
        wide = Sampler("eth", policy=policy.with_overrides(["x0_clip=1e9"]))
        clamped = wide.sample("gftd_core/assets/demo_scene.json", samples=4, seed=1).world
    assert torch.equal(torch.from_numpy(plain), torch.from_numpy(clamped))
