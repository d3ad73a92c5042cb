"""Joint vs marginal best-of-K metrics and the harness collision rate, hand-computed cases."""

from __future__ import annotations

import pytest
import torch

from gftd_core.eval.metrics import (
    MetricAccumulator,
    best_joint_sample,
    colliding_agents,
    collision_rates,
    joint_errors,
    marginal_errors,
)


def offsets(errors: list[list[list[float]]]) -> torch.Tensor:
    """pred ``(1, K, N, T, 2)`` displaced along x by ``errors[k][n][t]`` from a zero ground truth."""
    e = torch.tensor(errors, dtype=torch.float64)
    return torch.stack((e, torch.zeros_like(e)), dim=-1).unsqueeze(0)


def test_joint_and_marginal_selection_differ() -> None:
    # sample 0: agent A perfect, agent B 3 m off; sample 1: both 1 m off.
    pred = offsets([[[0.0, 0.0], [3.0, 3.0]], [[1.0, 1.0], [1.0, 1.0]]])
    gt = torch.zeros(1, 2, 2, 2, dtype=torch.float64)
    mask = torch.ones(1, 2, dtype=torch.bool)
    jade, jfde = joint_errors(pred, gt, mask)
    assert jade.tolist() == [1.0] and jfde.tolist() == [1.0]  # sample 1 jointly (1.0 < 1.5)
    ade, fde = marginal_errors(pred, gt, mask)
    assert ade.tolist() == [[0.0, 1.0]] and fde.tolist() == [[0.0, 1.0]]  # A from sample 0, B from 1


def test_ade_is_mean_over_steps_and_fde_the_last_step() -> None:
    pred = offsets([[[1.0, 2.0, 6.0]]])  # K=1, N=1, T=3
    gt = torch.zeros(1, 1, 3, 2, dtype=torch.float64)
    jade, jfde = joint_errors(pred, gt, torch.ones(1, 1, dtype=torch.bool))
    assert jade.item() == pytest.approx(3.0) and jfde.item() == pytest.approx(6.0)


def test_jfde_is_mean_over_agents_not_over_t_times_n() -> None:
    pred = offsets([[[0.0, 2.0], [0.0, 4.0]]])
    gt = torch.zeros(1, 2, 2, 2, dtype=torch.float64)
    _, jfde = joint_errors(pred, gt, torch.ones(1, 2, dtype=torch.bool))
    assert jfde.item() == pytest.approx(3.0)  # (2 + 4) / 2, not / (2 * 2)


def test_padding_is_ignored() -> None:
    pred = offsets([[[1.0, 1.0], [50.0, 50.0]]])
    gt = torch.zeros(1, 2, 2, 2, dtype=torch.float64)
    mask = torch.tensor([[True, False]])
    jade, _ = joint_errors(pred, gt, mask)
    ade, _ = marginal_errors(pred, gt, mask)
    assert jade.item() == 1.0 and ade.tolist() == [[1.0, 0.0]]


def test_accumulator_window_vs_agent_weighting_and_batches() -> None:
    # window 1: one agent 1 m off; window 2: three agents 3 m off.
    p1 = offsets([[[1.0, 1.0], [0.0, 0.0], [0.0, 0.0]]])
    p2 = offsets([[[3.0, 3.0], [3.0, 3.0], [3.0, 3.0]]])
    gt = torch.zeros(1, 3, 2, 2, dtype=torch.float64)
    m1, m2 = torch.tensor([[True, False, False]]), torch.ones(1, 3, dtype=torch.bool)
    split = MetricAccumulator()
    split.update(p1, gt, m1)
    split.update(p2, gt, m2)
    joint = MetricAccumulator()
    joint.update(torch.cat([p1, p2]), torch.cat([gt, gt]), torch.cat([m1, m2]))
    for acc in (split, joint):
        res = acc.result()
        assert res["min_jade"] == pytest.approx(2.0)  # (1 + 3) / 2 windows
        assert res["min_ade"] == pytest.approx(2.5)  # (1 + 3 * 3) / 4 agents
        assert res["windows"] == 2 and res["agents"] == 4
    with pytest.raises(ValueError):
        MetricAccumulator().result()


def paths(*points: list[tuple[float, float]]) -> torch.Tensor:
    """``(N, T, 2)`` from per-agent lists of points."""
    return torch.tensor(points, dtype=torch.float64)


def test_collision_between_steps_is_detected() -> None:
    # A and B swap places; at both steps they are 2 m apart, midway 0.1 m: a collision.
    crossing = paths([(-1.0, 0.0), (1.0, 0.0)], [(1.0, 0.1), (-1.0, 0.1)], [(0.0, 10.0), (0.0, 10.0)])
    parallel = paths([(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.25), (1.0, 0.25)], [(0.0, 10.0), (0.0, 10.0)])
    pred = torch.stack([crossing, parallel]).unsqueeze(0)  # (1, K=2, N=3, T=2, 2)
    rates = collision_rates(pred, torch.ones(1, 3, dtype=torch.bool))
    assert rates.tolist() == [[pytest.approx(2 / 3), 0.0]]


def test_colliding_agents_names_who_collides() -> None:
    crossing = paths([(-1.0, 0.0), (1.0, 0.0)], [(1.0, 0.1), (-1.0, 0.1)], [(0.0, 10.0), (0.0, 10.0)])
    flags = colliding_agents(crossing[None, None], torch.ones(1, 3, dtype=torch.bool))
    assert flags.tolist() == [[[True, True, False]]]
    assert colliding_agents(crossing[None, None], torch.tensor([[True, False, True]])).tolist() == [[[False] * 3]]


def test_collision_threshold_is_twice_the_radius() -> None:
    def rate(gap: float) -> float:
        two = paths([(0.0, 0.0), (1.0, 0.0)], [(0.0, gap), (1.0, gap)])
        return collision_rates(two[None, None], torch.ones(1, 2, dtype=torch.bool)).item()

    assert rate(0.19) == 1.0 and rate(0.21) == 0.0
    single = paths([(0.0, 0.0), (1.0, 0.0)])
    assert collision_rates(single[None, None], torch.ones(1, 1, dtype=torch.bool)).item() == 0.0


def test_collision_ignores_padding_and_reports_mean_and_max() -> None:
    near = paths([(0.0, 0.0), (0.0, 0.0)], [(0.0, 0.1), (0.0, 0.1)])
    far = paths([(0.0, 0.0), (0.0, 0.0)], [(0.0, 5.0), (0.0, 5.0)])
    pred = torch.stack([near, far, far, far]).unsqueeze(0)  # K = 4
    assert collision_rates(pred, torch.tensor([[True, False]])).tolist() == [[0.0] * 4]
    acc = MetricAccumulator()
    acc.update(pred, torch.zeros(1, 2, 2, 2, dtype=torch.float64), torch.ones(1, 2, dtype=torch.bool))
    res = acc.result()
    assert res["col_mean"] == pytest.approx(0.25) and res["col_max"] == 1.0


def test_collision_chunking_matches_unchunked() -> None:
    gen = torch.Generator().manual_seed(0)
    pred = torch.randn(5, 3, 6, 12, 2, generator=gen, dtype=torch.float64)
    mask = torch.rand(5, 6, generator=gen) > 0.3
    full = collision_rates(pred, mask, chunk_elements=10**9)
    torch.testing.assert_close(collision_rates(pred, mask, chunk_elements=1), full)
    assert full.max() > 0


def test_collision_matches_brute_force_sampling() -> None:
    gen = torch.Generator().manual_seed(1)
    start = torch.randn(2, 3, 5, 1, 2, generator=gen, dtype=torch.float64) * 1.0
    pred = start + (torch.randn(2, 3, 5, 6, 2, generator=gen, dtype=torch.float64) * 0.3).cumsum(dim=-2)
    mask = torch.ones(2, 5, dtype=torch.bool)
    s = torch.linspace(0, 1, 2001, dtype=torch.float64)
    rates = collision_rates(pred, mask)
    checked = 0
    for w in range(2):
        for k in range(3):
            p = pred[w, k]  # (N, T, 2)
            dense = p[:, :-1, None] + s[:, None] * (p[:, 1:, None] - p[:, :-1, None])  # (N, T-1, S, 2)
            d = (dense[:, None] - dense[None]).norm(dim=-1).flatten(2).min(dim=-1).values  # (N, N)
            d.fill_diagonal_(float("inf"))
            if ((d - 0.2).abs() < 1e-3).any():  # within the sampling error of the threshold
                continue
            expected = (d < 0.2).any(dim=1).double().mean()
            assert rates[w, k].item() == pytest.approx(expected.item())
            checked += 1
    assert checked >= 4 and 0 < rates.mean() < 1


def test_min_col_pred_is_the_collision_rate_of_the_best_jade_sample() -> None:
    # Two agents whose true paths run 0.1 m apart (a collision); sample 0 is the truth itself, sample 1
    # moves agent B 5 m away: worse jointly, and collision-free.
    gt = torch.stack([paths([(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.1), (1.0, 0.1)])]).double()  # (1, N, T, 2)
    apart = paths([(0.0, 0.0), (1.0, 0.0)], [(0.0, 5.1), (1.0, 5.1)]).double()
    mask = torch.ones(1, 2, dtype=torch.bool)
    acc = MetricAccumulator()
    per_window = acc.update(torch.stack([gt[0], apart]).unsqueeze(0), gt, mask)
    res = acc.result()
    assert best_joint_sample(torch.stack([gt[0], apart]).unsqueeze(0), gt, mask).tolist() == [0]
    assert per_window["min_col_pred"].tolist() == [1.0]
    assert res["min_col_pred"] == 1.0 and res["col_mean"] == pytest.approx(0.5)
    # The same samples in the other order: the best sample is still the colliding one.
    swapped = MetricAccumulator()
    swapped.update(torch.stack([apart, gt[0]]).unsqueeze(0), gt, mask)
    assert swapped.result()["min_col_pred"] == 1.0


def test_min_col_pred_takes_the_first_of_tied_samples_and_averages_over_windows() -> None:
    # Agent B is 0.875 m off the truth in both samples (exact in binary): 0.125 m from A (a collision)
    # or 1.875 m from it.
    gt = paths([(0.0, 0.0), (0.0, 0.0)], [(0.0, 1.0), (0.0, 1.0)])
    near = paths([(0.0, 0.0), (0.0, 0.0)], [(0.0, 0.125), (0.0, 0.125)])
    far = paths([(0.0, 0.0), (0.0, 0.0)], [(0.0, 1.875), (0.0, 1.875)])
    mask = torch.ones(2, 2, dtype=torch.bool)
    pred = torch.stack([torch.stack([far, near]), torch.stack([near, far])])  # (W=2, K=2, N, T, 2)
    truth = torch.stack([gt, gt])
    assert best_joint_sample(pred, truth, mask).tolist() == [0, 0]  # a tie: the first sample
    acc = MetricAccumulator()
    acc.update(pred, truth, mask)
    assert acc.result()["min_col_pred"] == pytest.approx(0.5)  # window 0: far (0), window 1: near (1)
