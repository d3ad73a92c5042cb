"""Summarise many joint samples by a few: K of M candidates per window (a ``selector`` plugin).

A selector is called with the candidates of a batch, ``(W, M, N, T, 2)`` world trajectories, the
``(W, N)`` agent mask and the number ``k`` to return, and returns ``(W, k, N, T, 2)``. Its attribute
``candidates`` is the M it wants drawn. Selectors are not part of the paper's Alg. 1, which returns
the K samples themselves; they trade M/K times the sampling cost for a set of K that covers the
posterior better, which is what a best-of-K metric (and a planner that gets K hypotheses) rewards.

:class:`KMeansModes` is the built-in ``kmeans``: Lloyd's k-means over the joint futures of a window
(all agents of one sample form one point), started from farthest-point seeds, returning the cluster
means. The distance is the Euclidean norm over the stacked future coordinates of every real agent,
so one cluster collects samples that move the whole scene alike; a mean is the minimiser of the
cluster's summed squared error, the usual summary of a mode (as in MTR's and Wayformer's
aggregation of many predictions into a few).
"""

from __future__ import annotations

from typing import Protocol

import torch
import torch.nn.functional as F
from pydantic import BaseModel, ConfigDict, Field
from torch import Tensor

from gftd_core.data.windows import OBS_LEN
from gftd_core.host.errors import ParameterError

DEFAULT_CANDIDATES = 60
"""Candidates of ``kmeans`` when none are given: samples drawn per window before K are selected (docs/choices.md,
"Guidance terms and the selector")."""


class Selector(Protocol):
    """What a ``selector`` plugin builds (module doc)."""

    candidates: int

    def __call__(self, samples: Tensor, agent_mask: Tensor, k: int) -> Tensor:
        """``(W, k, N, T, 2)`` from ``samples`` ``(W, M, N, T, 2)``."""
        ...


class KMeansParams(BaseModel):
    """Parameters of the ``kmeans`` selector."""

    model_config = ConfigDict(extra="forbid")
    candidates: int = Field(DEFAULT_CANDIDATES, ge=2, description="joint samples drawn per window before clustering")
    iterations: int = Field(10, ge=0, description="Lloyd iterations after the farthest-point seeds")


def farthest_points(x: Tensor, k: int) -> Tensor:
    """``(W, k)`` indices into ``x`` ``(W, M, D)``: each window's medoid, then greedily the point
    farthest from those already chosen (a deterministic k-means seeding)."""
    d = torch.cdist(x, x)  # (W, M, M)
    chosen = [d.sum(-1).argmin(-1)]
    nearest = _row(d, chosen[0])
    for _ in range(k - 1):
        chosen.append(nearest.argmax(-1))
        nearest = torch.minimum(nearest, _row(d, chosen[-1]))
    return torch.stack(chosen, 1)


def _row(d: Tensor, index: Tensor) -> Tensor:
    """``d[w, index[w], :]`` for every window ``w``."""
    return d.gather(1, index[:, None, None].expand(-1, 1, d.shape[-1])).squeeze(1)


def _means(assign: Tensor, values: Tensor, fallback: Tensor, k: int) -> Tensor:
    """Per-window cluster means of ``values`` ``(W, M, D)`` under ``assign`` ``(W, M)``; an empty
    cluster keeps its ``fallback`` ``(W, k, D)``."""
    onehot = F.one_hot(assign, k).to(values.dtype)  # (W, M, k)
    count = onehot.sum(1)[..., None]  # (W, k, 1)
    mean = onehot.transpose(1, 2) @ values / count.clamp_min(1)
    return torch.where(count > 0, mean, fallback)


class KMeansModes:
    """The ``kmeans`` selector: k-means cluster means of ``candidates`` joint samples (module doc)."""

    def __init__(self, candidates: int = DEFAULT_CANDIDATES, iterations: int = 10) -> None:
        self.candidates = candidates
        self.iterations = iterations

    def __call__(self, samples: Tensor, agent_mask: Tensor, k: int) -> Tensor:
        """``(W, k, N, T, 2)`` cluster means of ``samples`` ``(W, M, N, T, 2)``, clustered on the future."""
        w, m = samples.shape[:2]
        if k > m:
            raise ParameterError(f"selector 'kmeans': {k} samples asked of {m} candidates (raise candidates)")
        masked = samples.double() * agent_mask[:, None, :, None, None]
        full, future = masked.reshape(w, m, -1), masked[:, :, :, OBS_LEN:].reshape(w, m, -1)
        seeds = farthest_points(future, k)
        centres = future.gather(1, seeds[..., None].expand(-1, -1, future.shape[-1]))
        for _ in range(self.iterations):
            centres = _means(torch.cdist(future, centres).argmin(-1), future, centres, k)
        assign = torch.cdist(future, centres).argmin(-1)
        start = full.gather(1, seeds[..., None].expand(-1, -1, full.shape[-1]))
        return _means(assign, full, start, k).to(samples.dtype).reshape(w, k, *samples.shape[2:])
