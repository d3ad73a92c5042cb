"""Per-agent normalisation (heading from history only) and edge features, paper §IV."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gftd_core.data.batching import collate
from gftd_core.data.edges import edge_features
from gftd_core.data.transforms import HEADING_THRESHOLD, heading_from_history, to_local, to_world, wrap_angle
from gftd_core.data.windows import Window


def line(angle: float, speed: float = 0.5, frames: int = 8) -> torch.Tensor:
    t = torch.arange(frames, dtype=torch.float64)
    return torch.stack((3 + speed * t * math.cos(angle), -1 + speed * t * math.sin(angle)), dim=-1)


def test_local_world_are_exact_inverses_and_broadcast() -> None:
    gen = torch.Generator().manual_seed(0)
    world = torch.randn(3, 4, 20, 2, generator=gen, dtype=torch.float64) * 5
    origin = torch.randn(3, 4, 2, generator=gen, dtype=torch.float64)
    angle = torch.rand(3, 4, generator=gen, dtype=torch.float64) * 10 - 5
    local = to_local(world, origin, angle)
    torch.testing.assert_close(to_world(local, origin, angle), world, rtol=0, atol=1e-12)
    torch.testing.assert_close(to_local(to_world(world, origin, angle), origin, angle), world, rtol=0, atol=1e-12)
    # distances are preserved (rotation + translation)
    torch.testing.assert_close(local.diff(dim=-2).norm(dim=-1), world.diff(dim=-2).norm(dim=-1))
    # a single (T, 2) trajectory with scalar angle works too
    assert to_local(world[0, 0], origin[0, 0], angle[0, 0]).shape == (20, 2)


def test_transforms_are_differentiable() -> None:
    gen = torch.Generator().manual_seed(1)
    local = torch.randn(2, 5, 2, generator=gen, dtype=torch.float64, requires_grad=True)
    origin = torch.randn(2, 2, generator=gen, dtype=torch.float64, requires_grad=True)
    angle = torch.randn(2, generator=gen, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(to_world, (local, origin, angle))
    assert torch.autograd.gradcheck(to_local, (local, origin, angle))


@pytest.mark.parametrize("angle", [0.0, 0.5, 2.5, -2.0, math.pi - 1e-3])
def test_heading_of_straight_walker_and_local_frame(angle: float) -> None:
    full = line(angle, frames=20)
    heading = heading_from_history(full[:8])
    assert float(wrap_angle(heading - angle)) == pytest.approx(0.0, abs=1e-9)
    local = to_local(full, full[7], heading)
    torch.testing.assert_close(local[7], torch.zeros(2, dtype=torch.float64))
    torch.testing.assert_close(local[:, 1], torch.zeros(20, dtype=torch.float64), atol=1e-12, rtol=0)
    assert torch.all(local[8:, 0] > 0)  # future ahead along +x


def test_heading_skips_small_recent_steps() -> None:
    hist = line(1.0)
    hist[7] = hist[6] + torch.tensor([0.0, -0.01], dtype=torch.float64)  # tiny jitter, below threshold
    assert float(heading_from_history(hist)) == pytest.approx(1.0)


def test_heading_of_standing_agent_uses_longest_step() -> None:
    hist = torch.zeros(8, 2, dtype=torch.float64)
    hist[3] = torch.tensor([0.0, 0.03])  # 0.03 m up, then back down
    hist[5:] = torch.tensor([-0.04, 0.0])  # the longest step (0.04 m, below the threshold) is 4 -> 5
    assert 0.04 < HEADING_THRESHOLD
    assert float(heading_from_history(hist)) == pytest.approx(math.pi)
    assert float(heading_from_history(torch.zeros(8, 2))) == 0.0


def test_heading_honours_mask() -> None:
    hist = line(0.3)
    hist[6] = torch.tensor([100.0, 100.0], dtype=torch.float64)  # garbage in a missing frame
    mask = torch.ones(8, dtype=torch.bool)
    mask[6] = False
    assert float(heading_from_history(hist, mask)) == pytest.approx(0.3)
    only_current = torch.zeros(8, dtype=torch.bool)
    only_current[7] = True
    assert float(heading_from_history(hist, only_current)) == 0.0


def test_heading_never_reads_the_future() -> None:
    traj = np.zeros((1, 20, 2))
    traj[0, :8, 0] = np.arange(8) * 0.5
    turned = traj.copy()
    turned[0, 8:, 1] = np.arange(1, 13) * 0.7  # future turns left
    a = collate([Window("s.txt", 70, np.array([1]), traj, np.arange(20))])
    b = collate([Window("s.txt", 70, np.array([1]), turned, np.arange(20))])
    torch.testing.assert_close(a.angle, b.angle)
    torch.testing.assert_close(a.edges, b.edges)


def test_heading_broadcasts() -> None:
    hist = torch.stack([line(a) for a in (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)]).reshape(2, 3, 8, 2)
    expected = torch.tensor([[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]], dtype=torch.float64)
    torch.testing.assert_close(heading_from_history(hist), expected)


def test_edge_features_hand_computed() -> None:
    origin = torch.tensor([[[0.0, 0.0], [0.0, 2.0]]])
    angle = torch.tensor([[0.0, math.pi / 2]])
    e = edge_features(origin, angle)
    assert e.shape == (1, 2, 2, 6)
    h = math.pi / 2
    torch.testing.assert_close(e[0, 0, 1], torch.tensor([2.0, 0.0, 1.0, h, 0.0, 1.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(e[0, 1, 0], torch.tensor([2.0, -1.0, 0.0, -h, 0.0, -1.0]), atol=1e-6, rtol=0)
    torch.testing.assert_close(e[0, 0, 0], torch.tensor([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]))


def test_edge_features_wrap_and_padding() -> None:
    origin = torch.tensor([[[1.0, 1.0], [1.0, 1.0], [5.0, 5.0]]], requires_grad=True)
    angle = torch.tensor([[3.0, -3.0, 0.0]])
    mask = torch.tensor([[True, True, False]])
    e = edge_features(origin, angle, mask)
    assert float(e[0, 0, 1, 3].detach()) == pytest.approx(2 * math.pi - 6.0, abs=1e-6)
    assert torch.all(e[0, 0, 1, :3] == 0)  # coincident agents: d = 0, direction 0
    assert torch.all(e[0, 2] == 0) and torch.all(e[0, :, 2] == 0)
    e.sum().backward()
    assert torch.isfinite(origin.grad).all()
