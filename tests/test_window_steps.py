"""Step counts per window (``clean_steps``): the plan's rule, and a batch sampled as groups of one step count."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from gftd_core.data.batching import Batch, collate
from gftd_core.data.windows import Window
from gftd_core.host.errors import GftdWarning, ParameterError
from gftd_core.host.sampler import SamplerOptions
from gftd_core.predict.build import build_predictor
from gftd_core.predict.policy import SamplingPolicy, WindowStats, plan

RULE = ["steps=6", "clean_steps=3", "sparse_observed=0.5"]
"""A rule for the tiny model (10 trained steps): clean windows at 3 steps, the others at 6."""


def _stats(noise: list[float], observed: list[float]) -> WindowStats:
    n = len(noise)
    alone = torch.zeros(n, dtype=torch.bool)
    return WindowStats(torch.tensor(noise), torch.full((n,), 3), torch.tensor(observed), alone)


def test_clean_windows_take_clean_steps_noisy_and_sparse_ones_keep_steps() -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=50", "clean_steps=20", "sparse_observed=0.5"])
    stats = _stats([0.02, 0.3, 0.02, 0.02], [1.0, 1.0, 0.25, 0.5])
    assert plan(policy, stats).steps.tolist() == [20, 50, 50, 20]


@pytest.mark.parametrize("change", ["clean_steps=null", "clean_steps=50", "clean_steps=80"])
def test_the_rule_is_off_unset_or_where_it_would_not_cut_steps(change: str) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["steps=50", "clean_steps=20", change])
    assert plan(policy, _stats([0.02, 0.3], [1.0, 1.0])).steps is None


def _mixed_batch() -> Batch:
    """Window 0 clean, window 1 sparse (a quarter of its history observed)."""
    walks = [np.cumsum(np.full((3, 20, 2), step), 1) for step in (0.4, 0.3)]
    batch = collate([Window("s", f, np.arange(3), walk, np.arange(20)) for f, walk in enumerate(walks)])
    mask = batch.history_mask.clone()
    mask[1, :, :6] = False
    return replace(batch, history_mask=mask, history=batch.history * mask[..., None])


def test_each_group_samples_as_its_windows_would_alone(tiny_checkpoint) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(RULE)
    predictor = build_predictor(tiny_checkpoint, "rec", policy=policy, options=SamplerOptions(record_traces=True))
    batch = _mixed_batch()
    assert [steps for steps, _ in predictor.step_groups(predictor.plan(batch))] == [3, 6]
    assert predictor.step_count(batch) == 9
    world, out = predictor.sample(batch, 3, torch.Generator().manual_seed(0))
    generator = torch.Generator().manual_seed(0)  # the groups draw from it in turn, fewest steps first
    clean, clean_out = predictor.sample(batch.take(torch.tensor([0])), 3, generator)
    sparse, sparse_out = predictor.sample(batch.take(torch.tensor([1])), 3, generator)
    assert torch.equal(world[0], clean[0]) and torch.equal(world[1], sparse[0])
    assert torch.equal(out.z0, torch.cat([clean_out.z0, sparse_out.z0]))
    trace, short, long = out.traces["rec"], clean_out.traces["rec"], sparse_out.traces["rec"]
    assert trace.shape == (long.shape[0], 6) and short.shape[0] < long.shape[0]
    assert torch.equal(trace[:, 3:], long) and torch.equal(trace[-short.shape[0] :, :3], short)
    assert torch.isnan(trace[: -short.shape[0], :3]).all()


def test_an_explicit_step_count_is_every_windows(tiny_checkpoint) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(RULE)
    predictor = build_predictor(tiny_checkpoint, "rec", policy=policy, steps=3)
    assert predictor.step_groups(predictor.plan(_mixed_batch())) == [(3, None)]


def test_a_run_with_a_condition_operator_samples_every_window_at_steps(tiny_checkpoint) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(RULE)
    predictor = build_predictor(tiny_checkpoint, "rec,repaint", policy=policy)
    batch = _mixed_batch()
    assert predictor.step_counts == [6] and predictor.step_groups(predictor.plan(batch)) == [(6, None)]
    off = build_predictor(tiny_checkpoint, "rec,repaint", policy=policy.with_overrides(["clean_steps=null"]))
    world = predictor.sample(batch, 2, torch.Generator().manual_seed(0))[0]
    assert torch.equal(world, off.sample(batch, 2, torch.Generator().manual_seed(0))[0])
    assert build_predictor(tiny_checkpoint, "rec", policy=policy).step_counts == [3, 6]


def test_recording_x0_of_windows_of_two_step_counts_is_a_one_line_error(tiny_checkpoint) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(RULE)
    predictor = build_predictor(tiny_checkpoint, "rec", policy=policy, options=SamplerOptions(record_x0=1))
    with pytest.raises(ParameterError, match="record_x0.*clean_steps"):
        predictor.sample(_mixed_batch(), 2, torch.Generator().manual_seed(0))


def test_few_clean_steps_without_the_clamp_are_warned_about(tiny_checkpoint) -> None:
    policy = SamplingPolicy.preset("default").with_overrides(["x0_clip=null", "steps=10", "clean_steps=3"])
    with pytest.warns(GftdWarning, match="3 sampling steps without x0_clip"):
        build_predictor(tiny_checkpoint, "rec", policy=policy)
