"""Agent frames from a noisy history: the noise level it shows and a line-fit origin and heading.

Each agent's trajectory is modelled in its own frame (:mod:`gftd_core.data.transforms`): the
observed current position is the origin and the latest displacement the heading. Both come
from single frames, so sensor noise on the history moves the whole frame: at σ = 0.15 m the
heading of a pedestrian (0.5 m per step) is off by about 20° and the prior, which puts the
current position exactly at the origin, inherits the position error. :func:`fitted_frame`
takes both from a least-squares line through the agent's observed frames instead, and
:func:`estimate_noise_std` tells whether a window's history is noisy enough for that to pay
(the predictor's ``agent_frame="auto"``, with the policy's ``noisy_std``: docs/choices.md).
"""

from __future__ import annotations

import torch
from torch import Tensor

MOTION_STD = 0.02
"""Metres the raw estimate reports on noise-free histories (walking that is not quadratic), subtracted in
quadrature by :func:`estimate_noise_std` (evidence: docs/choices.md, "Constants of the noise estimate")."""

NOISE_FLOOR = 0.01
"""The smallest σ̂ :func:`estimate_noise_std` returns by default (what the agent-frame rules read)."""
MIN_SPEED = 0.05
"""Fitted metres per step below which the line gives no heading (the observed one is kept)."""


def _poly_fit(history: Tensor, mask: Tensor, degree: int) -> tuple[Tensor, Tensor]:
    """Per-agent weighted polynomial fit in float64 over frame offsets ``s = f - (H - 1)``.

    Returns the coefficients ``(..., degree + 1, 2)`` (constant first: the value at the current
    frame) and the residual sum of squares ``(...)``. Unobserved frames are never read.
    """
    h = history.shape[-2]
    s = torch.arange(h, dtype=torch.float64, device=history.device) - (h - 1)
    basis = torch.stack([s**p for p in range(degree + 1)], -1)  # (H, degree + 1)
    m = mask.to(torch.float64)
    x = torch.where(mask.unsqueeze(-1), history, torch.zeros_like(history)).to(torch.float64)
    weighted = basis * m.unsqueeze(-1)
    gram = weighted.transpose(-1, -2) @ basis + 1e-9 * torch.eye(degree + 1, dtype=torch.float64, device=history.device)
    coef = torch.linalg.solve(gram, weighted.transpose(-1, -2) @ x)
    rss = (((basis @ coef) - x) ** 2).sum(-1).mul(m).sum(-1)
    return coef, rss


def estimate_noise_std(
    history: Tensor, mask: Tensor, floor: float = NOISE_FLOOR, motion_std: float = MOTION_STD
) -> Tensor:
    """Per-window σ̂ ``(W,)`` from the residual of per-agent quadratic fits to the history.

    σ̂² = Σ_i RSS_i / Σ_i 2 (n_i - 3) - motion_std² over agents with n_i ≥ 4
    observed frames (3 coefficients per coordinate), then ``max(σ̂, floor)``;
    windows with no such agent get ``floor``. Values at unobserved frames are
    never read (they may be NaN). ``motion_std=0`` gives the raw estimate.
    """
    mask = mask.bool()
    _, rss = _poly_fit(history, mask, degree=2)
    count = mask.to(torch.float64).sum(-1)
    usable = count >= 4
    dof = (2 * (count - 3)).clamp_min(0) * usable
    var = (rss * usable).sum(-1) / dof.sum(-1).clamp_min(1) - motion_std**2
    sigma = var.clamp_min(0).sqrt().clamp_min(floor)
    return torch.where(dof.sum(-1) > 0, sigma, torch.full_like(sigma, floor)).to(history.dtype)


def fitted_frame(
    history: Tensor, mask: Tensor, origin: Tensor, angle: Tensor, degree: int = 1
) -> tuple[Tensor, Tensor]:
    """Origin and heading of each agent from a polynomial (1: a line) through its observed frames.

    ``history`` ``(..., H, 2)`` with ``mask`` ``(..., H)``; ``origin`` ``(..., 2)`` and ``angle``
    ``(...)`` are the observed frame, kept for agents with fewer than ``degree + 2`` observed frames
    (a line through 2 points is no smoother) and, for the heading, below :data:`MIN_SPEED`. The fitted
    origin is the polynomial's value at the current frame, the heading its direction of motion there.
    """
    mask = mask.bool()
    coef, _ = _poly_fit(history, mask, degree=degree)
    fit_origin, velocity = coef[..., 0, :].to(origin.dtype), coef[..., 1, :].to(origin.dtype)
    enough = mask.sum(-1) >= degree + 2
    moving = enough & (torch.linalg.vector_norm(velocity, dim=-1) > MIN_SPEED)
    new_origin = torch.where(enough.unsqueeze(-1), fit_origin, origin)
    new_angle = torch.where(moving, torch.atan2(velocity[..., 1], velocity[..., 0]), angle)
    return new_origin, new_angle
