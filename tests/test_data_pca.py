"""PCA latent (paper §III-E): exact on low-rank data, standardised, linear operators, serialisable."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from gftd_core.data.pca import TrajectoryPCA, local_trajectories
from gftd_core.data.windows import Window
from gftd_core.host.errors import DataError


def low_rank(count: int, rank: int, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    basis = torch.randn(rank, 40, generator=gen, dtype=torch.float64)
    coeffs = torch.randn(count, rank, generator=gen, dtype=torch.float64) * torch.arange(rank, 0, -1)
    offset = torch.randn(40, generator=gen, dtype=torch.float64)
    return (coeffs @ basis + offset).reshape(count, 20, 2)


def test_exact_on_low_rank_data_and_standardised() -> None:
    data = low_rank(200, 3)
    pca = TrajectoryPCA.fit(data, 3)
    assert pca.k == 3
    z = pca.encode(data)
    assert z.shape == (200, 3)
    torch.testing.assert_close(pca.decode(z), data, atol=1e-9, rtol=0)
    torch.testing.assert_close(z.mean(dim=0), torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(z.std(dim=0), torch.ones(3, dtype=torch.float64))
    assert float(pca.explained.sum()) == pytest.approx(1.0)


def test_truncation_error_decreases_with_k() -> None:
    data = low_rank(300, 10, seed=1)
    errors = []
    for k in (2, 5, 10):
        pca = TrajectoryPCA.fit(data, k)
        errors.append(float((pca.decode(pca.encode(data)) - data).norm(dim=-1).mean()))
    assert errors[0] > errors[1] > errors[2] and errors[2] < 1e-9


def test_leading_dims_dtype_and_autograd() -> None:
    pca = TrajectoryPCA.fit(low_rank(100, 6), 4)
    z = torch.randn(2, 3, 5, 4, dtype=torch.float32, requires_grad=True)
    out = pca.decode(z)
    assert out.shape == (2, 3, 5, 20, 2) and out.dtype == torch.float32
    out.pow(2).sum().backward()
    assert z.grad is not None and torch.isfinite(z.grad).all() and z.grad.abs().sum() > 0
    zz = torch.randn(3, 4, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda v: pca.decode(v), (zz,))


def test_history_operator_matches_decode() -> None:
    pca = TrajectoryPCA.fit(low_rank(100, 8, seed=2), 6)
    matrix, offset = pca.history_operator()
    assert matrix.shape == (16, 6) and offset.shape == (16,)
    z = torch.randn(7, 6, dtype=torch.float64)
    hist = pca.decode(z)[:, :8].reshape(7, 16)
    torch.testing.assert_close(z @ matrix.T + offset, hist)
    fmat, foff = pca.future_operator()
    torch.testing.assert_close(z @ fmat.T + foff, pca.decode(z)[:, 8:].reshape(7, 24))


def test_dict_round_trip_through_json() -> None:
    pca = TrajectoryPCA.fit(low_rank(100, 8, seed=3), 5)
    again = TrajectoryPCA.from_dict(json.loads(json.dumps(pca.to_dict())))
    data = low_rank(10, 8, seed=4)
    torch.testing.assert_close(again.encode(data), pca.encode(data))
    assert again.k == 5
    bad = pca.to_dict()
    bad["k"] = 7
    with pytest.raises(DataError, match="k=7"):
        TrajectoryPCA.from_dict(bad)
    with pytest.raises(DataError, match="malformed"):
        TrajectoryPCA.from_dict({"mean": [0.0]})


def test_fit_rejects_bad_k() -> None:
    data = low_rank(20, 3)
    with pytest.raises(DataError, match="between 1 and 40"):
        TrajectoryPCA.fit(data, 0)
    with pytest.raises(DataError, match="more than k"):
        TrajectoryPCA.fit(data[:5], 5)


def test_local_trajectories_normalise_each_agent() -> None:
    t = np.arange(20) * 0.4
    traj = np.stack([np.stack([5 + t, 2 + 0 * t], -1), np.stack([1 + 0 * t, 3 - t], -1)])
    windows = [Window("s.txt", 70, np.array([1, 2]), traj, np.arange(20))]
    local = local_trajectories(windows)
    assert local.shape == (2, 20, 2)
    expected = torch.stack((torch.tensor(t - t[7]), torch.zeros(20, dtype=torch.float64)), -1)
    torch.testing.assert_close(local[0], expected)
    torch.testing.assert_close(local[1], expected, atol=1e-12, rtol=0)
