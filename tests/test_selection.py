"""The ``kmeans`` selector: K cluster means of M joint samples, and its plumbing into a predictor."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from gftd_core.data.batching import collate
from gftd_core.data.windows import Window
from gftd_core.host.errors import ParameterError, PluginError, UnknownComponentError
from gftd_core.host.loading import load_registries
from gftd_core.host.spec import build_selector
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.predictor import DiffusionPredictor
from gftd_core.predict.selection import DEFAULT_CANDIDATES, KMeansModes, farthest_points


def modes_and_samples(per_mode: int = 10, spread: float = 0.01) -> tuple[torch.Tensor, torch.Tensor]:
    """Three well-separated joint modes of a 2-agent window and samples scattered tightly around them."""
    gen = torch.Generator().manual_seed(0)
    modes = torch.randn(3, 2, 20, 2, generator=gen) * 5
    samples = modes.repeat_interleave(per_mode, 0) + spread * torch.randn(3 * per_mode, 2, 20, 2, generator=gen)
    return modes, samples[torch.randperm(len(samples), generator=gen)]


def test_kmeans_returns_the_means_of_well_separated_modes() -> None:
    modes, samples = modes_and_samples()
    out = KMeansModes(candidates=30)(samples[None], torch.ones(1, 2, dtype=torch.bool), 3)[0]
    gap = torch.linalg.vector_norm(out[:, None] - modes[None], dim=-1).mean((-1, -2))  # (3 found, 3 true)
    assert sorted(gap.argmin(1).tolist()) == [0, 1, 2]
    assert float(gap.min(1).values.max()) < 0.01


def test_kmeans_ignores_padded_agents() -> None:
    _, samples = modes_and_samples()
    mask = torch.tensor([[True, False]])
    garbage = samples.clone()
    garbage[:, 1] = torch.randn_like(garbage[:, 1]) * 100
    sel = KMeansModes(candidates=30)
    assert torch.allclose(sel(samples[None], mask, 3)[0, :, 0], sel(garbage[None], mask, 3)[0, :, 0])


def test_farthest_points_start_at_the_medoid_and_never_repeat() -> None:
    x = torch.tensor([[[0.0], [1.0], [2.0], [10.0]]])
    picks = farthest_points(x, 3)[0].tolist()
    assert picks[0] in (1, 2) and picks[1] == 3 and len(set(picks)) == 3


def test_k_equal_to_the_candidates_returns_them_all() -> None:
    _, samples = modes_and_samples(per_mode=2, spread=1.0)
    out = KMeansModes(candidates=6)(samples[None], torch.ones(1, 2, dtype=torch.bool), 6)[0]
    gap = torch.cdist(out.flatten(1), samples.flatten(1))
    assert torch.allclose(gap.min(1).values, torch.zeros(6), atol=1e-4)


def test_more_samples_than_candidates_is_a_one_line_error() -> None:
    _, samples = modes_and_samples(per_mode=1)
    with pytest.raises(ParameterError, match="kmeans.*candidates"):
        KMeansModes(candidates=3)(samples[None], torch.ones(1, 2, dtype=torch.bool), 4)


def test_the_selector_is_a_registered_plugin_with_checked_parameters() -> None:
    regs = load_registries()
    assert build_selector(None, regs) is None
    assert build_selector("kmeans:candidates=7", regs).candidates == 7
    assert build_selector("kmeans", regs).candidates == DEFAULT_CANDIDATES
    with pytest.raises(ParameterError, match="kmeans"):
        build_selector("kmeans:candidates=1", regs)
    with pytest.raises(UnknownComponentError, match="selector 'nope'"):
        build_selector("nope", regs)
    with pytest.raises(ParameterError, match="one selector"):
        build_selector("kmeans,kmeans", regs)


def test_a_predictor_with_a_selector_draws_the_candidates_and_returns_k(tiny_checkpoint) -> None:
    model, _ = load_model(tiny_checkpoint, load_registries())
    traj = np.cumsum(np.full((3, 20, 2), 0.4), 1)
    batch = collate([Window("s", 0, np.arange(3), traj, np.arange(20))])
    predictor = DiffusionPredictor(model, None, steps=2, selector=KMeansModes(candidates=9))
    world, out = predictor.sample(batch, 4, torch.Generator().manual_seed(0))
    assert world.shape == (1, 4, 3, 20, 2) and out.samples == 9
    assert torch.isfinite(world).all()


def as_set(means: torch.Tensor) -> list[float]:
    """A fingerprint of a set of means that ignores their order."""
    return sorted(means.flatten(1).sum(1).tolist())


def test_kmeans_is_blind_to_the_candidates_order_and_moves_with_the_scene() -> None:
    _, samples = modes_and_samples(spread=0.5)
    mask = torch.ones(1, 2, dtype=torch.bool)
    sel = KMeansModes(candidates=30)
    out = sel(samples[None], mask, 5)[0]
    shuffled = sel(samples[torch.randperm(30, generator=torch.Generator().manual_seed(1))][None], mask, 5)[0]
    shifted = sel(samples[None] + torch.tensor([3.0, -2.0]), mask, 5)[0]
    assert as_set(out) == pytest.approx(as_set(shuffled), abs=1e-4)
    assert torch.allclose(shifted, out + torch.tensor([3.0, -2.0]), atol=1e-4)


def test_a_misshapen_selector_is_refused_naming_it(tiny_checkpoint) -> None:
    class FirstOnly:
        candidates = 5

        def __call__(self, samples, agent_mask, k):
            return samples[:, :1]

    model, _ = load_model(tiny_checkpoint, load_registries())
    batch = collate([Window("s", 0, np.arange(2), np.cumsum(np.full((2, 20, 2), 0.4), 1), np.arange(20))])
    predictor = DiffusionPredictor(model, None, steps=2, selector=FirstOnly())
    with pytest.raises(PluginError, match=r"selector FirstOnly returned shape \(1, 1, 2, 20, 2\)"):
        predictor.sample(batch, 3, torch.Generator().manual_seed(0))
