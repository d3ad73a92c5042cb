"""Agent frames from noisy histories: the line fit, re-framed batches, the predictor's choice."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gftd_core.data.batching import collate
from gftd_core.data.edges import edge_features
from gftd_core.data.frames import estimate_noise_std, fitted_frame
from gftd_core.data.transforms import heading_from_history
from gftd_core.data.windows import Window
from gftd_core.host.errors import ParameterError
from gftd_core.host.loading import load_registries
from gftd_core.host.sampler import SamplerOptions
from gftd_core.model.checkpoint import load_model
from gftd_core.predict.policy import SamplingPolicy
from gftd_core.predict.predictor import DiffusionPredictor, check_agent_frame

DEFAULT = SamplingPolicy.preset("default")


def walkers(count: int, seed: int = 0) -> torch.Tensor:
    """``(count, 8, 2)`` straight walks at 0.5 m per step in random directions."""
    rng = np.random.default_rng(seed)
    heading = rng.uniform(-math.pi, math.pi, count)
    step = 0.5 * np.stack([np.cos(heading), np.sin(heading)], -1)
    start = rng.uniform(-5, 5, (count, 1, 2))
    return torch.from_numpy(start + step[:, None] * np.arange(8)[None, :, None]).float()


def angle_error(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a - b), torch.cos(a - b)).abs()


def test_a_straight_walk_gives_its_own_frame() -> None:
    history, mask = walkers(16), torch.ones(16, 8, dtype=torch.bool)
    origin, angle = fitted_frame(history, mask, history[:, -1], heading_from_history(history, mask))
    torch.testing.assert_close(origin, history[:, -1], atol=1e-5, rtol=0)
    torch.testing.assert_close(angle, heading_from_history(history, mask), atol=1e-5, rtol=0)


def test_a_curve_frame_follows_a_turning_walk_where_a_line_lags() -> None:
    s = torch.arange(8, dtype=torch.float32) - 7
    turning = torch.stack([0.5 * s, 0.05 * s**2], -1)[None]  # heading at the current frame: along x
    mask = torch.ones(1, 8, dtype=torch.bool)
    origin, angle = fitted_frame(turning, mask, turning[:, -1], torch.zeros(1), degree=2)
    torch.testing.assert_close(origin, turning[:, -1], atol=1e-5, rtol=0)
    assert abs(float(angle)) < 1e-5
    line_origin, line_angle = fitted_frame(turning, mask, turning[:, -1], torch.zeros(1))
    assert (line_origin - turning[:, -1]).norm() > 0.1 and abs(float(line_angle)) > 0.1


def test_the_fit_is_robust_to_noise_where_the_latest_step_is_not() -> None:
    clean = walkers(400, seed=1)
    noisy = clean + 0.15 * torch.randn(clean.shape, generator=torch.Generator().manual_seed(2))
    mask = torch.ones(400, 8, dtype=torch.bool)
    observed = heading_from_history(noisy, mask)
    origin, angle = fitted_frame(noisy, mask, noisy[:, -1], observed)
    truth = heading_from_history(clean, mask)
    assert angle_error(angle, truth).mean() < 0.5 * angle_error(observed, truth).mean()
    assert (origin - clean[:, -1]).norm(dim=-1).mean() < 0.85 * (noisy[:, -1] - clean[:, -1]).norm(dim=-1).mean()


def test_short_or_still_agents_keep_the_observed_frame_and_missing_frames_are_not_read() -> None:
    history = walkers(3)
    mask = torch.ones(3, 8, dtype=torch.bool)
    mask[0, :6] = False  # two observed frames: no better than the observation
    history[1] = history[1, :1]  # standing still: no heading from the line
    garbage = history.clone()
    garbage[0, :6] = float("nan")
    origin, angle = torch.randn(3, 2), torch.randn(3)
    got_origin, got_angle = fitted_frame(garbage, mask, origin, angle)
    assert torch.equal(got_origin[0], origin[0]) and got_angle[0] == angle[0]
    assert got_angle[1] == angle[1] and torch.isfinite(got_origin).all()


def test_a_reframed_batch_recomputes_its_edges_and_keeps_padding_zero() -> None:
    batch = collate([Window("s", 0, np.arange(n), np.cumsum(np.ones((n, 20, 2)), 1), np.arange(20)) for n in (2, 3)])
    origin = torch.randn(2, 3, 2)
    angle = torch.randn(2, 3)
    moved = batch.reframed(origin, angle)
    assert torch.equal(moved.origin[0, 2], torch.zeros(2)) and moved.angle[0, 2] == 0
    assert torch.equal(moved.edges, edge_features(moved.origin, moved.angle, batch.agent_mask))
    assert torch.equal(moved.history, batch.history)


@pytest.fixture(scope="module")
def predictors(tiny_checkpoint):
    model, _ = load_model(tiny_checkpoint, load_registries())
    return {mode: DiffusionPredictor(model, None, steps=2, agent_frame=mode) for mode in ("auto", "observed", "fitted")}


def walk_windows(noise: float) -> list[Window]:
    traj = np.concatenate([walkers(4, seed=s).numpy() for s in (3, 4)])  # 8 walks of 8 frames
    full = np.concatenate([traj, traj[:, -1:] + (traj[:, -1:] - traj[:, -2:-1]) * np.arange(1, 13)[None, :, None]], 1)
    full[:, :8] += noise * np.random.default_rng(5).standard_normal((8, 8, 2))
    return [Window("s", f, np.arange(4), full[4 * f : 4 * f + 4], np.arange(20)) for f in (0, 1)]


def test_auto_frames_only_the_noisy_windows(predictors) -> None:
    clean, noisy = collate(walk_windows(0.0)), collate(walk_windows(0.15))
    assert (estimate_noise_std(noisy.history, noisy.history_mask) > DEFAULT.noisy_std).all()
    assert torch.equal(predictors["auto"].framed(clean).origin, clean.origin)
    assert torch.equal(predictors["observed"].framed(noisy).origin, noisy.origin)
    fitted = predictors["fitted"].framed(noisy)
    assert torch.equal(predictors["auto"].framed(noisy).origin, fitted.origin)
    assert not torch.allclose(fitted.origin, noisy.origin)


def test_curve_std_gives_the_curve_frame_between_it_and_the_noisy_threshold(tiny_checkpoint, predictors) -> None:
    model, _ = load_model(tiny_checkpoint, load_registries())
    batch = collate([walk_windows(0.05)[0], walk_windows(0.0)[1], walk_windows(0.15)[0]])
    sigma = estimate_noise_std(batch.history, batch.history_mask)
    assert sigma[0] > 0.03 >= sigma[1] and sigma[2] > DEFAULT.noisy_std >= sigma[0]
    banded = DiffusionPredictor(model, None, steps=2, curve_std=0.03).framed(batch)
    curve = DiffusionPredictor(model, None, steps=2, agent_frame="curve").framed(batch)
    torch.testing.assert_close(banded.origin[0], curve.origin[0])
    assert torch.equal(banded.origin[1], batch.origin[1])
    torch.testing.assert_close(banded.origin[2], predictors["fitted"].framed(batch).origin[2])
    assert not torch.allclose(curve.origin[0], batch.origin[0])


def test_noisy_std_moves_the_threshold_of_both_noisy_rules(tiny_checkpoint) -> None:
    model, _ = load_model(tiny_checkpoint, load_registries())
    batch = collate(walk_windows(0.15))
    sigma = estimate_noise_std(batch.history, batch.history_mask)
    high = DiffusionPredictor(model, None, steps=2, noisy_std=float(sigma.max()) + 0.01, curve_std=None)
    low = DiffusionPredictor(model, None, steps=2, noisy_std=float(sigma.min()) - 0.01)
    assert not high.plan(batch).fitted.any() and low.plan(batch).fitted.all()
    assert torch.equal(high.framed(batch).origin, batch.origin)
    assert not torch.allclose(low.framed(batch).origin, batch.origin)


def test_an_unknown_agent_frame_is_a_one_line_error() -> None:
    with pytest.raises(ParameterError, match="agent frame 'smooth': expected one of auto, observed, fitted, curve"):
        check_agent_frame("smooth")


def test_the_predictor_fills_in_the_policy_temperature_and_keeps_an_explicit_one(predictors) -> None:
    model = predictors["auto"].model
    assert predictors["auto"].sampler.options.tau == DEFAULT.temperature
    assert DiffusionPredictor(model, None, steps=2, options=SamplerOptions(clip=1.0)).sampler.options.tau == (
        DEFAULT.temperature
    )
    assert DiffusionPredictor(model, None, steps=2, options=SamplerOptions(temperature=1.0)).sampler.options.tau == 1


def test_the_predictor_fills_in_the_policy_jacobian_options_and_keeps_explicit_ones(predictors) -> None:
    model = predictors["auto"].model
    options = predictors["auto"].sampler.options
    assert options.jacobian_snr == DEFAULT.jacobian_snr and options.fast_jacobian is DEFAULT.fast_jacobian
    given = DiffusionPredictor(model, None, steps=2, options=SamplerOptions(jacobian_snr=4.0, fast_jacobian=False))
    assert given.sampler.options.jacobian_snr == 4.0 and given.sampler.options.fast_jacobian is False


def test_noisy_windows_sample_at_the_noisy_temperature_and_an_explicit_temperature_changes_only_the_base(
    predictors,
) -> None:
    model = predictors["auto"].model
    mixed = collate([walk_windows(0.0)[0], walk_windows(0.15)[1]])
    assert predictors["auto"].plan(collate(walk_windows(0.0))).temperature is None
    assert predictors["auto"].plan(mixed).temperature.tolist() == [DEFAULT.temperature, DEFAULT.noisy_temperature]
    given = DiffusionPredictor(model, None, steps=2, options=SamplerOptions(temperature=0.5))
    assert given.plan(mixed).temperature.tolist() == [0.5, DEFAULT.noisy_temperature]
    assert DiffusionPredictor(model, None, steps=2, noisy_temperature=None).plan(mixed).temperature is None


def test_single_agent_windows_sample_at_the_solo_temperature(predictors) -> None:
    model = predictors["auto"].model
    group, walk = walk_windows(0.0)
    solo = Window(walk.scene, walk.frame, walk.agent_ids[:1], walk.traj[:1], walk.frames)
    mixed = collate([group, solo])
    assert predictors["auto"].plan(mixed).temperature.tolist() == [DEFAULT.temperature, DEFAULT.solo_temperature]
    assert DiffusionPredictor(model, None, steps=2, solo_temperature=None).plan(mixed).temperature is None
    given = DiffusionPredictor(model, None, steps=2, temperature=0.5)
    assert given.plan(mixed).temperature.tolist() == [0.5, DEFAULT.solo_temperature]


def test_windows_with_missing_history_frames_take_the_exact_gradient(predictors) -> None:
    model = predictors["auto"].model
    batch = collate(walk_windows(0.0))
    assert predictors["auto"].plan(batch).exact.tolist() == [False, False]
    batch.history_mask[0, :, 2] = False  # window 0: one frame missing
    assert predictors["auto"].plan(batch).exact.tolist() == [True, False] and DEFAULT.exact_observed == 1.0
    half = DiffusionPredictor(model, None, steps=2, exact_observed=0.5)
    assert half.plan(batch).exact.tolist() == [False, False]
    batch.history_mask[0, :, :5] = False  # 3 of 8 frames seen (37.5 %)
    assert half.plan(batch).exact.tolist() == [True, False]
    assert DiffusionPredictor(model, None, steps=2, exact_observed=None).plan(batch).exact is None
