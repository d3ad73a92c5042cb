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


@pytest.mark.parametrize("steps", [2, 3, 5, 10])
def test_clamped_few_step_samples_move_at_walking_speeds(steps: int) -> None:
    sampler = Sampler("eth", policy=SamplingPolicy.preset("fast").with_overrides([f"steps={steps}"]))
    world = sampler.sample("gftd_core/assets/demo_scene.json", samples=8, seed=0).world
    assert np.isfinite(world).all() and top_speed(world) < PLAUSIBLE


def test_without_the_clamp_few_steps_are_warned_about() -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=5"])
    with pytest.warns(GftdWarning, match="x0_clip"):
        unclamped = Sampler("eth", policy=policy.with_overrides(["steps=2"]))
    assert top_speed(unclamped.sample("gftd_core/assets/demo_scene.json", samples=8, seed=0).world) > PLAUSIBLE
    with warnings.catch_warnings():
        warnings.simplefilter("error", GftdWarning)
        Sampler("eth", policy=policy.with_overrides(["x0_clip=5"]))


def test_a_clamp_that_never_binds_changes_no_sample() -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=5"])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GftdWarning)
        plain = Sampler("eth", policy=policy).sample("gftd_core/assets/demo_scene.json", samples=4, seed=1).world
        wide = Sampler("eth", policy=policy.with_overrides(["x0_clip=1e9"]))
        clamped = wide.sample("gftd_core/assets/demo_scene.json", samples=4, seed=1).world
    assert torch.equal(torch.from_numpy(plain), torch.from_numpy(clamped))
