"""Noise and missing-frame corruptions (paper §V-C, §V-D): deterministic, history only."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydantic import ValidationError

from gftd_core.data.batching import collate
from gftd_core.data.windows import Window
from gftd_core.host.registry import Provider, Registrar, Registry
from gftd_guidance.corruptions import MissingFrames, MissingParams, Noise, NoiseParams
from gftd_guidance.plugin import register_corruptions


def history(w: int = 4, n: int = 5) -> tuple[torch.Tensor, torch.Tensor]:
    t = torch.arange(8, dtype=torch.float64)
    h = torch.stack((t * 0.5, t * 0.1), dim=-1).expand(w, n, 8, 2).clone()
    mask = torch.ones(w, n, 8, dtype=torch.bool)
    mask[0, -1] = False  # a padding agent
    h[0, -1] = 0.0
    return h, mask


def gen(seed: int) -> torch.Generator:
    return torch.Generator().manual_seed(seed)


def test_noise_is_deterministic_and_scaled() -> None:
    h, m = history(50, 20)
    before = h.clone()
    a, ma = Noise(0.15)(h, m, gen(1))
    b, _ = Noise(0.15)(h, m, gen(1))
    c, _ = Noise(0.15)(h, m, gen(2))
    torch.testing.assert_close(a, b)
    assert not torch.equal(a, c)
    torch.testing.assert_close(h, before)  # input untouched
    assert torch.equal(ma, m)
    diff = (a - h)[m]
    assert float(diff.std()) == pytest.approx(0.15, rel=0.05)
    assert torch.all(a[0, -1] == 0)  # padding agent untouched
    assert torch.all(diff[..., :] != 0)  # the current frame is noisy too
    assert torch.any((a - h)[:, :, 7] != 0)


def test_noise_zero_is_identity() -> None:
    h, m = history()
    out, _ = Noise(0.0)(h, m, gen(0))
    torch.testing.assert_close(out, h)


@pytest.mark.parametrize(("ratio", "removed"), [(0.25, 2), (0.5, 4), (0.75, 6), (0.875, 7), (0.0, 0)])
def test_missing_removes_exact_count_and_keeps_current(ratio: float, removed: int) -> None:
    h, m = history(10, 6)
    out, kept = MissingFrames(ratio)(h, m, gen(0))
    real = m.any(dim=-1)
    assert torch.all((~kept[real]).sum(dim=-1) == removed)
    assert torch.all(kept[..., 7] == real)
    assert torch.all(out[~kept] == 0)  # removed frames are zeroed
    torch.testing.assert_close(out[kept], h[kept])
    assert not kept[0, -1].any()  # padding stays unobserved


def test_missing_is_deterministic_and_random_per_agent() -> None:
    h, m = history(10, 6)
    _, a = MissingFrames(0.5)(h, m, gen(5))
    _, b = MissingFrames(0.5)(h, m, gen(5))
    _, c = MissingFrames(0.5)(h, m, gen(6))
    assert torch.equal(a, b) and not torch.equal(a, c)
    patterns = {tuple(row.tolist()) for row in a.reshape(-1, 8)}
    assert len(patterns) > 10


def test_missing_on_already_sparse_history() -> None:
    h, m = history(1, 2)
    m[0, 0, :5] = False  # agent 0 has frames 5, 6, 7 only
    _, kept = MissingFrames(0.75)(h, m, gen(0))
    assert kept[0, 0].tolist() == [False] * 7 + [True]


def test_params_validate_ranges() -> None:
    assert NoiseParams(sigma=0.05).sigma == 0.05
    for bad in ({"sigma": -0.1}, {"sigma": 0.1, "mu": 1}):
        with pytest.raises(ValidationError):
            NoiseParams(**bad)
    assert MissingParams(ratio=0.75).ratio == 0.75
    for bad in ({"ratio": 0.9}, {"ratio": -0.1}, {"ratio": 0.5, "seed": 1}):
        with pytest.raises(ValidationError):
            MissingParams(**bad)


def test_registered_through_the_plugin_hook() -> None:
    registry = Registry("corruption")
    register_corruptions(register=Registrar(registry, Provider("guidance", "gftd", "test")))
    assert registry.names() == ["missing", "noise"]
    noise = registry.create("noise", sigma="0.15")
    assert isinstance(noise, Noise) and noise.sigma == 0.15
    assert isinstance(registry.create("missing", ratio=0.5), MissingFrames)


def test_collate_never_corrupts_the_future() -> None:
    traj = np.cumsum(np.ones((3, 20, 2)) * 0.4, axis=1)
    window = Window("s.txt", 70, np.arange(3), traj, np.arange(20))
    clean = collate([window])
    noisy = collate([window], corruption=[Noise(0.5), MissingFrames(0.5)], generator=gen(0))
    torch.testing.assert_close(noisy.world, clean.world)
    assert not torch.equal(noisy.history, clean.history)
    assert (~noisy.history_mask).sum() == 3 * 4
    torch.testing.assert_close(noisy.origin, noisy.history[:, :, 7])
    per_window = collate([window, window], corruption=Noise(0.5), seeds=[11, 11])
    torch.testing.assert_close(per_window.history[0], per_window.history[1])
