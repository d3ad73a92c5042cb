"""Joint and marginal best-of-K metrics (paper §V-A "Metrics", Eqs. JADE/JFDE).

Inputs are padded: ``pred`` ``(W, K, N, T, 2)``, ``gt`` ``(W, N, T, 2)`` in
metres, ``agent_mask`` ``(W, N)``. With ``e[w,k,n,t] = |pred - gt|``:

- minJADE: per window ``min_k mean_{n,t} e`` (one sample index for all agents),
  then the unweighted mean over windows.
- minJFDE: per window ``min_k mean_n e[..., T-1]`` (mean over agents, as the
  public harness of Weng et al. does, not the paper's printed 1/(TN)).
- minADE / minFDE (marginal): per agent ``min_k``, then the mean over all agents
  of all windows (agent-weighted).
- Collision rate between predicted agents, following the harness
  (ericaweng/joint-metrics-matter, ``compute_CR``, default radius 0.1 m): in one
  sample, agents ``i`` and ``j`` collide when their distance falls below
  ``2 * radius`` at the first predicted step or anywhere on the straight
  segments between consecutive predicted steps (both agents moving linearly);
  the sample's rate is the fraction of the window's agents that collide with
  at least one other; windows with one agent score 0. Per window the harness
  reports the mean over samples (``col_mean``) and the maximum (``col_max``);
  both are then averaged over windows, unweighted.
- ``min_col_pred``: the harness's collision rate of the sample that scores the
  window's minJADE (the first such sample on a tie, as ``np.argmin``), averaged
  over windows, unweighted: how often the best joint prediction itself has agents
  colliding, which ``col_mean`` (all K samples) cannot show.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import Tensor

COLLISION_RADIUS = 0.1
JOINT = ("min_jade", "min_jfde", "col_mean", "col_max", "min_col_pred")
"""The per-window metrics averaged over windows, unweighted (the marginal ones are agent-weighted)."""


def _errors(pred: Tensor, gt: Tensor) -> Tensor:
    """``(W, K, N, T)`` Euclidean errors."""
    return torch.linalg.vector_norm(pred - gt.unsqueeze(1), dim=-1)


def joint_sample_errors(pred: Tensor, gt: Tensor, agent_mask: Tensor) -> tuple[Tensor, Tensor]:
    """Per-sample joint ADE and FDE ``(W, K)``: each sample's error averaged over the window's agents."""
    err = _errors(pred, gt)
    m = agent_mask.unsqueeze(1).to(err.dtype)  # (W, 1, N)
    n = agent_mask.sum(dim=-1).clamp_min(1).to(err.dtype).unsqueeze(1)  # (W, 1)
    ade = (err.mean(dim=-1) * m).sum(dim=-1) / n  # (W, K)
    fde = (err[..., -1] * m).sum(dim=-1) / n
    return ade, fde


def joint_errors(pred: Tensor, gt: Tensor, agent_mask: Tensor) -> tuple[Tensor, Tensor]:
    """Per-window minJADE and minJFDE ``(W,)``: the best single sample for all agents."""
    ade, fde = joint_sample_errors(pred, gt, agent_mask)
    return ade.min(dim=1).values, fde.min(dim=1).values


def best_joint_sample(pred: Tensor, gt: Tensor, agent_mask: Tensor) -> Tensor:
    """``(W,)`` index of each window's minJADE sample (the first on a tie: ``argmin``, as the harness's
    ``np.argmin``)."""
    return _best(joint_sample_errors(pred, gt, agent_mask)[0])


def _best(sample_ade: Tensor) -> Tensor:
    """``(W,)`` the first sample of least joint ADE ``(W, K)`` in each window."""
    return sample_ade.argmin(dim=1)


def marginal_errors(pred: Tensor, gt: Tensor, agent_mask: Tensor) -> tuple[Tensor, Tensor]:
    """Per-agent minADE and minFDE ``(W, N)`` (best sample per agent); zero on padding."""
    err = _errors(pred, gt)
    m = agent_mask.to(err.dtype)
    return err.mean(dim=-1).min(dim=1).values * m, err[..., -1].min(dim=1).values * m


def collision_rates(
    pred: Tensor, agent_mask: Tensor, radius: float = COLLISION_RADIUS, chunk_elements: int = 2**22
) -> Tensor:
    """``(W, K)`` fraction of each window's agents colliding with another agent, per sample.

    Pairwise work is done a few windows at a time (about ``chunk_elements``
    pair-steps per chunk) to bound memory on UNIV-sized scenes.
    """
    return colliding_share(colliding_agents(pred, agent_mask, radius, chunk_elements), agent_mask)


def colliding_share(hit: Tensor, agent_mask: Tensor) -> Tensor:
    """``(W, K)`` the fraction of each window's real agents that :func:`colliding_agents` marks ``(W, K, N)``."""
    count = agent_mask.sum(dim=-1).clamp_min(1).unsqueeze(1).to(torch.float64)
    return hit.to(torch.float64).sum(dim=-1) / count


def colliding_agents(
    pred: Tensor, agent_mask: Tensor, radius: float = COLLISION_RADIUS, chunk_elements: int = 2**22
) -> Tensor:
    """``(W, K, N)`` bool: agent ``n`` of sample ``k`` collides with at least one other real agent (the
    harness's test, module docstring); padding is never colliding."""
    w, k, n, t = pred.shape[:4]
    step = max(1, chunk_elements // max(1, k * n * (n - 1) // 2 * t))
    parts = [_colliding(pred[i : i + step], agent_mask[i : i + step], radius) for i in range(0, w, step)]
    return torch.cat(parts, dim=0) if parts else torch.zeros(pred.shape[:3], dtype=torch.bool, device=pred.device)


def _segments_close(rel: Tensor, limit: float) -> Tensor:
    """``(..., T-1)``: the segment between relative positions ``t`` and ``t+1`` comes within ``limit``.

    ``rel`` is ``(..., T, 2)``; the closest point of segment ``a -> a + d`` to the
    origin is at ``s = clamp(-a.d / |d|^2, 0, 1)``.
    """
    ax, ay = rel[..., :-1, 0], rel[..., :-1, 1]
    dx, dy = rel[..., 1:, 0] - ax, rel[..., 1:, 1] - ay
    ad = ax * dx + ay * dy
    dd = dx * dx + dy * dy
    s = torch.where(dd > 0, -ad / torch.where(dd > 0, dd, torch.ones_like(dd)), torch.zeros_like(dd)).clamp(0, 1)
    dist2 = ax * ax + ay * ay + s * (2 * ad + s * dd)
    return dist2 < limit * limit


def _colliding(pred: Tensor, agent_mask: Tensor, radius: float) -> Tensor:
    n = pred.shape[2]
    i, j = torch.triu_indices(n, n, offset=1, device=pred.device)
    pred = pred.float()
    rel = pred[:, :, j] - pred[:, :, i]  # (W, K, P, T, 2), pairs i < j
    limit = 2 * radius
    # The relative path lies in the bounding box of its points: pairs whose box
    # misses the square [-limit, limit]^2 cannot collide; check the others exactly.
    low, high = rel.amin(dim=-2), rel.amax(dim=-2)
    maybe = ((low <= limit) & (high >= -limit)).all(dim=-1)
    maybe = maybe & (agent_mask[:, i] & agent_mask[:, j]).unsqueeze(1)  # (W, K, P)
    cand = rel[maybe]  # (C, T, 2)
    near = (cand[:, 0] ** 2).sum(dim=-1) < limit * limit
    if cand.shape[-2] > 1:
        near = near | _segments_close(cand, limit).any(dim=-1)
    close = torch.zeros_like(maybe)
    close[maybe] = near
    hit = torch.zeros(pred.shape[:3], dtype=torch.int32, device=pred.device)
    hit.index_add_(2, i, close.to(torch.int32))
    hit.index_add_(2, j, close.to(torch.int32))
    return hit > 0


@dataclass
class MetricAccumulator:
    """Accumulates per-window metrics across batches; :meth:`result` gives the means."""

    radius: float = COLLISION_RADIUS
    sums: dict[str, float] = field(default_factory=dict)
    windows: int = 0
    agents: int = 0

    def update(self, pred: Tensor, gt: Tensor, agent_mask: Tensor) -> dict[str, Tensor]:
        """Add one batch; returns the per-window values ``(W,)`` it added."""
        pred, gt = pred.detach().double(), gt.detach().double()
        keep = agent_mask.any(dim=-1)
        pred, gt, agent_mask = pred[keep], gt[keep], agent_mask[keep]
        sample_ade, sample_fde = joint_sample_errors(pred, gt, agent_mask)
        ade, fde = marginal_errors(pred, gt, agent_mask)
        col = collision_rates(pred, agent_mask, self.radius)
        best = _best(sample_ade).unsqueeze(1)
        per_window = {
            "min_jade": sample_ade.min(dim=1).values,
            "min_jfde": sample_fde.min(dim=1).values,
            "col_mean": col.mean(dim=1),
            "col_max": col.max(dim=1).values,
            "min_col_pred": col.gather(1, best).squeeze(1),
        }
        for key, value in per_window.items():
            self.sums[key] = self.sums.get(key, 0.0) + float(value.sum())
        self.sums["ade_sum"] = self.sums.get("ade_sum", 0.0) + float(ade.sum())
        self.sums["fde_sum"] = self.sums.get("fde_sum", 0.0) + float(fde.sum())
        self.windows += int(keep.sum())
        self.agents += int(agent_mask.sum())
        return per_window

    def result(self) -> dict[str, float]:
        """Means: ``min_jade``, ``min_jfde``, ``min_ade``, ``min_fde``, ``col_mean``, ``col_max``, ``min_col_pred``."""
        if self.windows == 0:
            raise ValueError("no windows were accumulated")
        out = {key: self.sums[key] / self.windows for key in JOINT}
        out["min_ade"] = self.sums["ade_sum"] / self.agents
        out["min_fde"] = self.sums["fde_sum"] / self.agents
        out["windows"] = float(self.windows)
        out["agents"] = float(self.agents)
        return out
